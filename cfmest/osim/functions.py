"""OpenSim scalar functions of one coordinate, with exact derivatives.

A ``TransformAxis`` of an OpenSim ``CustomJoint`` moves by ``f(c)``, a function
of one generalised coordinate ``c``. The converter turns each such axis into a
URDF joint whose value is ``q = f(c)``; the coordinate map then needs
``f``, ``f'`` and ``f''`` (docs/method.md, "Coordinate map"). Each class here
evaluates all three, vectorised over ``x``, and reproduces OpenSim's own
evaluation (including its linear extrapolation of splines outside their knots),
which ``tests/test_functions.py`` checks against the ``opensim`` package.

Every function can be written to and read from a plain ``dict`` (JSON), which is
how a converted model's sidecar file stores its coordinate map.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import ModelError


class Function(Protocol):
    """A scalar function ``f(x)`` with its first two derivatives."""

    def __call__(self, x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(f, df/dx, d2f/dx2)`` at ``x`` (same shape as ``x``)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable description, inverse of :func:`function_from_dict`."""
        ...


def _asarray(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


@dataclass(frozen=True)
class Constant:
    """``f(x) = value``."""

    value: float

    def __call__(self, x):
        x = _asarray(x)
        z = np.zeros_like(x)
        return z + self.value, z, z.copy()

    def to_dict(self):
        return {"type": "Constant", "value": self.value}


@dataclass(frozen=True)
class Linear:
    """``f(x) = slope * x + intercept`` (OpenSim ``LinearFunction``)."""

    slope: float = 1.0
    intercept: float = 0.0

    @property
    def is_identity(self) -> bool:
        return self.slope == 1.0 and self.intercept == 0.0

    def __call__(self, x):
        x = _asarray(x)
        z = np.zeros_like(x)
        return self.slope * x + self.intercept, z + self.slope, z

    def to_dict(self):
        return {"type": "Linear", "slope": self.slope, "intercept": self.intercept}


@dataclass(frozen=True)
class Polynomial:
    """``f(x) = sum_i c_i x^(n-i)``, coefficients highest power first (OpenSim ``PolynomialFunction``)."""

    coefficients: tuple[float, ...]

    def __call__(self, x):
        x = _asarray(x)
        p = np.poly1d(self.coefficients)
        return p(x), np.polyder(p, 1)(x) + 0 * x, np.polyder(p, 2)(x) + 0 * x

    def to_dict(self):
        return {"type": "Polynomial", "coefficients": list(self.coefficients)}


@dataclass(frozen=True)
class Multiplier:
    """``f(x) = scale * g(x)`` (OpenSim ``MultiplierFunction``)."""

    function: Any
    scale: float

    def __call__(self, x):
        f, df, ddf = self.function(x)
        return self.scale * f, self.scale * df, self.scale * ddf

    def to_dict(self):
        return {"type": "Multiplier", "scale": self.scale, "function": self.function.to_dict()}


class PiecewiseCubic:
    """Cubic pieces ``y_i + b_i d + c_i d^2 + e_i d^3`` with ``d = x - x_i``,
    extended linearly with the end slopes outside ``[x_0, x_n]`` (OpenSim's rule)."""

    kind = ""

    def __init__(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape or x.size < 2:
            raise ModelError(f"{self.kind}: x and y need the same length >= 2 (got {x.shape}, {y.shape})")
        if np.any(np.diff(x) <= 0):
            raise ModelError(f"{self.kind}: knots x must be strictly increasing")
        self.x, self.y = x, y
        self.b, self.c, self.e = self._coefficients(x, y)

    def _coefficients(self, x, y):  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, xq):
        xq = _asarray(xq)
        x, n = self.x, self.x.size
        i = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, n - 2)
        d = xq - x[i]
        b, c, e = self.b[i], self.c[i], self.e[i]
        f = self.y[i] + d * (b + d * (c + d * e))
        df = b + d * (2 * c + 3 * d * e)
        ddf = 2 * c + 6 * d * e
        lo, hi = xq < x[0], xq > x[-1]
        if np.any(lo) or np.any(hi):
            f = np.where(lo, self.y[0] + (xq - x[0]) * self.b[0], f)
            f = np.where(hi, self.y[-1] + (xq - x[-1]) * self.b[-1], f)
            df = np.where(lo, self.b[0], np.where(hi, self.b[-1], df))
            ddf = np.where(lo | hi, 0.0, ddf)
        return f, df, ddf

    def to_dict(self):
        return {"type": self.kind, "x": self.x.tolist(), "y": self.y.tolist()}

    def __eq__(self, other):
        return type(other) is type(self) and np.array_equal(self.x, other.x) and np.array_equal(self.y, other.y)

    def __hash__(self):
        return hash((self.kind, self.x.tobytes(), self.y.tobytes()))

    def __repr__(self):
        return f"{type(self).__name__}(x={self.x.tolist()}, y={self.y.tolist()})"


class SimmSpline(PiecewiseCubic):
    """OpenSim's ``SimmSpline``: the Forsythe–Malcolm–Moler interpolating cubic.

    End conditions: the third derivative at each end equals that of the cubic
    through the four end knots (with 3 knots, a parabola-free variant; with 2,
    the straight line). Outside the knots the spline is continued linearly
    with its end slopes, as OpenSim does.
    """

    kind = "SimmSpline"

    def _coefficients(self, x, y):
        n = x.size
        if n == 2:
            s = (y[1] - y[0]) / (x[1] - x[0])
            return np.array([s, s]), np.zeros(2), np.zeros(2)
        h = np.diff(x)
        delta = np.diff(y) / h
        # Tridiagonal system in sigma (= f''/6) with FMM end conditions.
        diag = np.empty(n)
        rhs = np.empty(n)
        diag[0], diag[-1] = -h[0], -h[-1]
        diag[1:-1] = 2.0 * (h[:-1] + h[1:])
        rhs[1:-1] = delta[1:] - delta[:-1]
        rhs[0] = rhs[-1] = 0.0
        if n > 3:
            rhs[0] = (rhs[2] / (x[3] - x[1]) - rhs[1] / (x[2] - x[0])) * h[0] ** 2 / (x[3] - x[0])
            rhs[-1] = -(rhs[-2] / (x[-1] - x[-3]) - rhs[-3] / (x[-2] - x[-4])) * h[-1] ** 2 / (x[-1] - x[-4])
        off = h  # off-diagonal: h_i couples sigma_i and sigma_{i+1}
        # Thomas algorithm (symmetric tridiagonal).
        dd, rr = diag.copy(), rhs.copy()
        for i in range(1, n):
            t = off[i - 1] / dd[i - 1]
            dd[i] -= t * off[i - 1]
            rr[i] -= t * rr[i - 1]
        sigma = np.empty(n)
        sigma[-1] = rr[-1] / dd[-1]
        for i in range(n - 2, -1, -1):
            sigma[i] = (rr[i] - off[i] * sigma[i + 1]) / dd[i]
        b = np.empty(n)
        c = 3.0 * sigma
        e = np.empty(n)
        b[:-1] = delta - h * (sigma[1:] + 2.0 * sigma[:-1])
        e[:-1] = (sigma[1:] - sigma[:-1]) / h
        b[-1] = delta[-1] + h[-1] * (sigma[-2] + 2.0 * sigma[-1])
        e[-1] = e[-2]
        return b, c, e


class NaturalCubicSpline(PiecewiseCubic):
    """OpenSim's ``NaturalCubicSpline``: zero second derivative at both ends,
    continued linearly with the end slopes outside the knots."""

    kind = "NaturalCubicSpline"

    def _coefficients(self, x, y):
        from scipy.interpolate import CubicSpline

        n = x.size
        if n == 2:
            s = (y[1] - y[0]) / (x[1] - x[0])
            return np.array([s, s]), np.zeros(2), np.zeros(2)
        cs = CubicSpline(x, y, bc_type="natural")
        e3, c2, b1, _ = cs.c  # highest power first, per interval
        b = np.append(b1, cs(x[-1], 1))
        c = np.append(c2, cs(x[-1], 2) / 2.0)
        e = np.append(e3, 0.0)
        return b, c, e


class PiecewiseLinear(PiecewiseCubic):
    """OpenSim's ``PiecewiseLinearFunction`` (linear between knots and beyond)."""

    kind = "PiecewiseLinear"

    def _coefficients(self, x, y):
        s = np.diff(y) / np.diff(x)
        b = np.append(s, s[-1])
        return b, np.zeros_like(b), np.zeros_like(b)


# OpenSim 4.6 builds a <NaturalCubicSpline> element as a SimmSpline (checked with the
# opensim package: identical values), so cfmest evaluates it the same way.
_XML_NAMES = {
    "SimmSpline": "SimmSpline",
    "NaturalCubicSpline": "SimmSpline",
    "PiecewiseLinearFunction": "PiecewiseLinear",
}


_FUNCTION_TAGS = frozenset(("Constant", "LinearFunction", "PolynomialFunction", "MultiplierFunction", *_XML_NAMES))


def _floats(elem: ET.Element, tag: str) -> list[float]:
    text = elem.findtext(tag)
    if text is None:
        raise ModelError(f"{elem.tag} {elem.get('name', '')!r} has no <{tag}>")
    return [float(v) for v in text.split()]


def named_function(parent: ET.Element, prop: str) -> ET.Element | None:
    """The function element of the property ``prop`` of ``parent``, in either form OpenSim writes:
    wrapped (``<prop><SimmSpline>...</SimmSpline></prop>``) or named (``<SimmSpline name="prop">``)."""
    wrapped = parent.find(prop)
    if wrapped is not None and len(wrapped):
        return wrapped[0]
    for child in parent:
        if child.get("name") == prop and child.tag in _FUNCTION_TAGS:
            return child
    return None


def function_from_xml(elem: ET.Element) -> Function:
    """Build a function from an OpenSim XML element (``<SimmSpline>``, ``<LinearFunction>``...).

    Raises:
        ModelError: For a function type cfmest does not evaluate (named in the message).
    """
    tag = elem.tag
    if tag == "Constant":
        return Constant(float(elem.findtext("value", "0")))
    if tag == "LinearFunction":
        c = _floats(elem, "coefficients")
        return Linear(c[0], c[1] if len(c) > 1 else 0.0)
    if tag == "PolynomialFunction":
        return Polynomial(tuple(_floats(elem, "coefficients")))
    if tag == "MultiplierFunction":
        inner = named_function(elem, "function")
        if inner is None:
            raise ModelError("MultiplierFunction without an inner <function>")
        return Multiplier(function_from_xml(inner), float(elem.findtext("scale", "1")))
    if tag in _XML_NAMES:
        return function_from_dict({"type": _XML_NAMES[tag], "x": _floats(elem, "x"), "y": _floats(elem, "y")})
    raise ModelError(
        f"unsupported OpenSim function {tag!r} (supported: Constant, LinearFunction, PolynomialFunction, "
        "MultiplierFunction, SimmSpline, NaturalCubicSpline, PiecewiseLinearFunction)"
    )


def function_from_dict(d: dict[str, Any]) -> Function:
    """Inverse of ``to_dict``."""
    kind = d["type"]
    if kind == "Constant":
        return Constant(float(d["value"]))
    if kind == "Linear":
        return Linear(float(d["slope"]), float(d["intercept"]))
    if kind == "Polynomial":
        return Polynomial(tuple(float(c) for c in d["coefficients"]))
    if kind == "Multiplier":
        return Multiplier(function_from_dict(d["function"]), float(d["scale"]))
    if kind == "Composite":
        return Composite(function_from_dict(d["outer"]), function_from_dict(d["inner"]))
    classes = {c.kind: c for c in (SimmSpline, NaturalCubicSpline, PiecewiseLinear)}
    if kind in classes:
        return classes[kind](d["x"], d["y"])
    raise ModelError(f"unknown function type {kind!r} in model sidecar")


def simplify(f: Function) -> Function:
    """Fold nested multipliers of constants/linear functions into one constant/linear."""
    if isinstance(f, Multiplier):
        g = simplify(f.function)
        if isinstance(g, Constant):
            return Constant(f.scale * g.value)
        if isinstance(g, Linear):
            return Linear(f.scale * g.slope, f.scale * g.intercept)
        return Multiplier(g, f.scale)
    return f


@dataclass(frozen=True)
class Composite:
    """``f(x) = outer(inner(x))`` (a joint axis driven by a coupled coordinate)."""

    outer: Any
    inner: Any

    def __call__(self, x):
        g, dg, ddg = self.inner(x)
        f, df, ddf = self.outer(g)
        return f, df * dg, ddf * dg * dg + df * ddg

    def to_dict(self):
        return {"type": "Composite", "outer": self.outer.to_dict(), "inner": self.inner.to_dict()}
