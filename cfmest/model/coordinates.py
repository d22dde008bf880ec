"""The coordinate map between a model's coordinates and its URDF joints.

An OpenSim model's coordinates ``c`` (what motion files hold) drive the
converted URDF's joints ``q`` (what Pinocchio integrates) through

    q_j = f_j(c_k(j))                                           (method.md, eq. C2)
    v_j = f_j'(c_k) ċ_k
    a_j = f_j'(c_k) c̈_k + f_j''(c_k) ċ_k²

and generalised forces map back as ``τ_c = Φ'(c)ᵀ τ_q`` (eq. C3), i.e.
``τ_c,k = Σ_{j: k(j)=k} f_j'(c_k) τ_j``. Most joints are the identity
(``f_j(c) = c``); spline-driven axes (the gait2354 knee translations) and
coupled coordinates are not. Identity and linear joints are evaluated in one
vectorised step; only the few non-linear functions are looped over.

For one frame (a 1-D ``c``, the streaming estimator's case) :meth:`CoordinateMap.derivatives`
evaluates the non-linear functions on Python floats through :func:`scalar_kernel`,
the same arithmetic as their array evaluation in :mod:`cfmest.osim.functions` without
its per-call array overhead (~15 µs per spline, docs/performance.md).

Spherical joints (OpenSim's ``FreeJoint`` and ``BallJoint``, Simbody's ``Free`` and
``Ball`` mobilizers) have three rotational coordinates ``(α, β, γ)``, body-fixed
x-y-z angles, whose *generalized speeds* in OpenSim are not their time derivatives
but the angular velocity of the child frame M in the parent frame F, expressed in F:

    u = E(α, β) ċ,   E = [e_x,  R_x(α) e_y,  R_x(α) R_y(β) e_z]        (method.md, eq. C4)

(translations keep ``u = ċ``). OpenSim's generalized forces on those coordinates are
conjugate to ``u`` (the moment about M's origin, in F): with the converted chain's
revolute torques ``τ_q`` (conjugate to ``ċ``), power ``τ_qᵀ ċ = τ_uᵀ u`` gives
``τ_u = E⁻ᵀ τ_q`` (:meth:`CoordinateMap.mobility_forces`). :meth:`CoordinateMap.derivatives_from_speeds`
is the inverse map, ``ċ = E⁻¹ u`` and ``c̈ = E⁻¹ (u̇ − Ė ċ)``, for speeds given as OpenSim
defines them.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..osim.functions import Composite, Constant, Function, Linear, Multiplier, PiecewiseCubic, Polynomial


def spherical_basis(angles) -> np.ndarray:
    """``E(α, β)`` of eq. C4 for body-fixed x-y-z angles ``(..., 3)``: shape ``(..., 3, 3)``, ``u = E ċ``."""
    a = np.asarray(angles, float)
    ca, sa, cb, sb = np.cos(a[..., 0]), np.sin(a[..., 0]), np.cos(a[..., 1]), np.sin(a[..., 1])
    E = np.zeros(a.shape[:-1] + (3, 3))
    E[..., 0, 0] = 1.0
    E[..., 1, 1], E[..., 2, 1] = ca, sa  # R_x(α) e_y
    E[..., 0, 2], E[..., 1, 2], E[..., 2, 2] = sb, -sa * cb, ca * cb  # R_x(α) R_y(β) e_z
    return E


def spherical_basis_rate(angles, rates) -> np.ndarray:
    """``Ė`` (``(..., 3, 3)``) of :func:`spherical_basis` for angles and their time derivatives."""
    a, r = np.asarray(angles, float), np.asarray(rates, float)
    ca, sa, cb, sb = np.cos(a[..., 0]), np.sin(a[..., 0]), np.cos(a[..., 1]), np.sin(a[..., 1])
    ad, bd = r[..., 0], r[..., 1]
    Ed = np.zeros(a.shape[:-1] + (3, 3))
    Ed[..., 1, 1], Ed[..., 2, 1] = -sa * ad, ca * ad
    Ed[..., 0, 2] = cb * bd
    Ed[..., 1, 2] = -ca * cb * ad + sa * sb * bd
    Ed[..., 2, 2] = -sa * cb * ad - ca * sb * bd
    return Ed


def scalar_kernel(fn: Function):
    """``x ↦ (f(x), f'(x), f''(x))`` on a Python float, repeating ``fn``'s own arithmetic operation
    by operation (so the results are bit-identical); for a type without a kernel, ``fn`` itself is called."""
    if isinstance(fn, Linear):
        slope, icpt = fn.slope, fn.intercept
        return lambda x: (slope * x + icpt, slope, 0.0)
    if isinstance(fn, Constant):
        value = fn.value
        return lambda x: (0.0 + value, 0.0, 0.0)
    if isinstance(fn, Multiplier):
        inner, scale = scalar_kernel(fn.function), fn.scale

        def multiplier(x):
            f, df, ddf = inner(x)
            return scale * f, scale * df, scale * ddf
        return multiplier
    if isinstance(fn, Composite):
        inner, outer = scalar_kernel(fn.inner), scalar_kernel(fn.outer)

        def composite(x):
            g, dg, ddg = inner(x)
            f, df, ddf = outer(g)
            return f, df * dg, ddf * dg * dg + df * ddg
        return composite
    if isinstance(fn, PiecewiseCubic):
        xs, ys = fn.x.tolist(), fn.y.tolist()
        b, c, e = fn.b.tolist(), fn.c.tolist(), fn.e.tolist()
        last = len(xs) - 2

        def piecewise(x):
            if x < xs[0]:
                return ys[0] + (x - xs[0]) * b[0], b[0], 0.0
            if x > xs[-1]:
                return ys[-1] + (x - xs[-1]) * b[-1], b[-1], 0.0
            i = min(max(bisect_right(xs, x) - 1, 0), last)
            d = x - xs[i]
            return (ys[i] + d * (b[i] + d * (c[i] + d * e[i])), b[i] + d * (2 * c[i] + 3 * d * e[i]),
                    2 * c[i] + 6 * d * e[i])
        return piecewise

    if isinstance(fn, Polynomial):
        # numpy's own coefficients (np.poly1d trims leading zeros; np.polyder), evaluated as np.polyval does
        # (Horner from 0: y = y x + c), and the derivatives plus ``0 x`` as Polynomial.__call__ adds
        p = np.poly1d(fn.coefficients)
        c0, c1, c2 = (np.poly1d(p).coeffs.tolist(), np.polyder(p, 1).coeffs.tolist(), np.polyder(p, 2).coeffs.tolist())

        def polynomial(x):
            f = df = ddf = 0.0
            for c in c0:
                f = f * x + c
            for c in c1:
                df = df * x + c
            for c in c2:
                ddf = ddf * x + c
            return f, df + 0 * x, ddf + 0 * x
        return polynomial

    def generic(x):
        f, df, ddf = fn(x)
        return float(f), float(df), float(ddf)
    return generic


@dataclass(frozen=True)
class Dependent:
    """A dependent coordinate of a ``CoordinateCouplerConstraint``: ``d = function(c[independent])``."""

    name: str
    independent: int  #: index into ``c`` of its independent coordinate
    function: Function
    motion_type: str  #: as OpenSim derives it for the dependent coordinate's own joint


@dataclass(frozen=True)
class CoordinateMap:
    """``q = Φ(c)`` for a model without a free-flyer root.

    Attributes:
        coordinates: Names of the independent coordinates, in order of ``c``.
        joint_names: Names of the model's 1-DoF joints, in order of ``q``.
        source: For each joint, index into ``c`` of the coordinate that drives it.
        functions: For each joint, ``f_j`` (of ``c[source[j]]``; composed with the coupler's
            function for a joint of a dependent coordinate).
        defaults: Default value of each coordinate (used when a motion lacks it).
        motion_types: "rotational", "translational" or "coupled" per coordinate.
        dependents: The dependent coordinates of coupler constraints (they are not in ``c``).
        via: For each joint, the index into ``dependents`` of the dependent coordinate whose
            axis it is, or -1 for a joint of an independent coordinate.
        spherical: ``(k, 3)`` indices into ``c`` of the x, y, z rotation coordinates of each
            spherical joint (FreeJoint, BallJoint; eq. C4), empty when there is none.

    A joint's *own* coordinate is the one its OpenSim axis names: ``c[source[j]]``, or the
    dependent ``dependents[via[j]]``. OpenSim's generalised forces are per own coordinate
    (:meth:`mobility_forces`); the constrained system's force on an independent coordinate,
    which adds the dependents' through the chain rule, is :meth:`generalized_forces`.
    """

    coordinates: tuple[str, ...]
    joint_names: tuple[str, ...]
    source: np.ndarray
    functions: tuple[Function, ...]
    defaults: np.ndarray
    motion_types: tuple[str, ...]
    ranges: np.ndarray | None = None
    dependents: tuple[Dependent, ...] = ()
    via: np.ndarray | None = None
    spherical: np.ndarray | None = None
    if TYPE_CHECKING:  # derived in __post_init__ (not fields at run time): for the type checker only
        own_source: np.ndarray = field(init=False)
        _S_own: np.ndarray = field(init=False)
        _own_kernels: list = field(init=False)
        _lin: np.ndarray = field(init=False)
        _nonlin: np.ndarray = field(init=False)
        _slope: np.ndarray = field(init=False)
        _icpt: np.ndarray = field(init=False)
        _S: np.ndarray = field(init=False)
        _d_linear: np.ndarray = field(init=False)
        _kernels: list = field(init=False)

    def __post_init__(self):
        sph = np.zeros((0, 3), int) if self.spherical is None else np.asarray(self.spherical, dtype=int).reshape(-1, 3)
        object.__setattr__(self, "spherical", sph)
        src = np.asarray(self.source, dtype=int)
        object.__setattr__(self, "source", src)
        via = np.full(len(src), -1, int) if self.via is None else np.asarray(self.via, dtype=int)
        object.__setattr__(self, "via", via)
        nc = len(self.coordinates)
        own = np.where(via >= 0, nc + via, src)
        object.__setattr__(self, "own_source", own)
        S_own = np.zeros((len(self.functions), nc + len(self.dependents)))
        S_own[np.arange(len(self.functions)), own] = 1.0
        object.__setattr__(self, "_S_own", S_own)
        # joints of dependent coordinates: their own derivative is outer'(g(c)), without g'
        own_kernels = []
        for j in np.flatnonzero(via >= 0):
            fn = self.functions[j]
            if not isinstance(fn, Composite):
                raise InputError(f"joint {self.joint_names[j]!r} of a dependent coordinate has no composed function")
            own_kernels.append((int(j), int(src[j]), fn.inner, fn.outer, scalar_kernel(fn.inner), scalar_kernel(fn.outer)))
        object.__setattr__(self, "_own_kernels", own_kernels)
        lin = np.array([isinstance(f, Linear) for f in self.functions], dtype=bool)
        slope = np.array([f.slope if isinstance(f, Linear) else 0.0 for f in self.functions])
        icpt = np.array([f.intercept if isinstance(f, Linear) else 0.0 for f in self.functions])
        object.__setattr__(self, "_lin", np.flatnonzero(lin))
        object.__setattr__(self, "_nonlin", np.flatnonzero(~lin))
        object.__setattr__(self, "_slope", slope[lin])
        object.__setattr__(self, "_icpt", icpt[lin])
        S = np.zeros((len(self.functions), len(self.coordinates)))
        S[np.arange(len(self.functions)), src] = 1.0
        object.__setattr__(self, "_S", S)
        d = np.zeros(len(self.functions))
        d[self._lin] = self._slope
        object.__setattr__(self, "_d_linear", d)
        object.__setattr__(self, "_kernels", [(int(j), int(src[j]), scalar_kernel(self.functions[j]))
                                              for j in self._nonlin])
        # map_one_with_slopes: a dependent coordinate's joint (outer ∘ inner) evaluates inner and outer once,
        # for both its composite derivatives and its own (outer') derivative
        own = {j: (kin, kout) for j, _k, _i, _o, kin, kout in own_kernels}
        object.__setattr__(self, "_one_pass", [(j, k, kernel, *own.get(j, (None, None))) for j, k, kernel in self._kernels])

    def reordered(self, joint_names) -> "CoordinateMap":
        """The same map with joints in the order ``joint_names`` (e.g. Pinocchio's)."""
        joint_names = tuple(joint_names)
        if sorted(joint_names) != sorted(self.joint_names):
            extra = set(joint_names) ^ set(self.joint_names)
            raise InputError(f"joint names differ between model and coordinate map: {', '.join(sorted(extra))}")
        perm = [self.joint_names.index(n) for n in joint_names]
        assert self.via is not None  # made an array in __post_init__
        return CoordinateMap(self.coordinates, joint_names, self.source[perm], tuple(self.functions[i] for i in perm),
                             self.defaults, self.motion_types, self.ranges, self.dependents, self.via[perm],
                             self.spherical)

    @property
    def all_coordinates(self) -> tuple[str, ...]:
        """Independent then dependent coordinate names: the columns of :meth:`mobility_forces`."""
        return self.coordinates + tuple(d.name for d in self.dependents)

    @property
    def all_motion_types(self) -> tuple[str, ...]:
        """Motion type of each of :attr:`all_coordinates`."""
        return self.motion_types + tuple(d.motion_type for d in self.dependents)

    def own_joints_of(self, coordinate: str) -> list[int]:
        """Indices in ``q`` of the joints whose own coordinate (an independent or a dependent one) is ``coordinate``."""
        names = self.all_coordinates
        if coordinate not in names:
            raise InputError(f"no coordinate {coordinate!r} (coordinates: {', '.join(names)})")
        k = names.index(coordinate)
        return [int(j) for j in np.flatnonzero(self.own_source == k)]

    def dependent_values(self, c) -> np.ndarray:
        """Values of the dependent coordinates, ``d_i = g_i(c[independent_i])``, shape ``(..., nd)``."""
        c = np.asarray(c, dtype=float)
        out = np.empty(c.shape[:-1] + (len(self.dependents),))
        for i, d in enumerate(self.dependents):
            out[..., i] = d.function(c[..., d.independent])[0]
        return out

    def own_derivatives(self, c) -> np.ndarray:
        """``∂q_j/∂(own coordinate of j)`` for every joint, shape ``(..., nq)``: :meth:`derivatives`, except that a
        joint of a dependent coordinate ``d = g(c_k)`` gets ``f_j'(g(c_k))`` (without the factor ``g'``)."""
        d = self.derivatives(c)
        if not self._own_kernels:
            return d
        c = np.asarray(c, dtype=float)
        if c.ndim == 1:
            cl = c.tolist()
            for j, k, _inner, _outer, kin, kout in self._own_kernels:
                d[j] = kout(kin(cl[k])[0])[1]
            return d
        for j, k, inner, outer, _kin, _kout in self._own_kernels:
            d[..., j] = outer(inner(c[..., k])[0])[1]
        return d

    def mobility_forces(self, c, tau, own_derivatives=None) -> np.ndarray:
        """OpenSim's generalised forces, one per coordinate of :attr:`all_coordinates`, shape ``(..., nc + nd)``:
        ``τ_k = Σ_{j: own(j) = k} ∂q_j/∂x_k τ_j``, each coordinate's own force with constraints ignored
        (what OpenSim's inverse dynamics reports, dependent coordinates included)."""
        tau = np.asarray(tau, dtype=float)
        w = (self.own_derivatives(c) if own_derivatives is None else own_derivatives) * tau
        out = w @ self._S_own
        assert self.spherical is not None  # made an array in __post_init__
        if len(self.spherical):  # spherical joints: conjugate to the angular velocity (eq. C4)
            c = np.asarray(c, dtype=float)
            for idx in self.spherical:
                E = spherical_basis(c[..., idx])
                out[..., idx] = np.linalg.solve(np.swapaxes(E, -1, -2), out[..., idx][..., None])[..., 0]
        return out

    def derivatives_from_speeds(self, c, u, udot) -> tuple[np.ndarray, np.ndarray]:
        """Coordinate derivatives ``(ċ, c̈)`` from OpenSim's generalized speeds and their rates, ``(..., nc)``.

        The identity except on the rotations of spherical joints (eq. C4):
        ``ċ = E⁻¹ u``, ``c̈ = E⁻¹ (u̇ − Ė ċ)``. Near ``β = ±π/2`` (gimbal lock) ``E`` is singular.
        """
        c = np.asarray(c, dtype=float)
        cd, cdd = np.array(u, dtype=float), np.array(udot, dtype=float)
        assert self.spherical is not None  # made an array in __post_init__
        for idx in self.spherical:
            E = spherical_basis(c[..., idx])
            rates = np.linalg.solve(E, cd[..., idx][..., None])[..., 0]
            Ed = spherical_basis_rate(c[..., idx], rates)
            cdd[..., idx] = np.linalg.solve(E, (cdd[..., idx] - (Ed @ rates[..., None])[..., 0])[..., None])[..., 0]
            cd[..., idx] = rates
        return cd, cdd

    @property
    def nc(self) -> int:
        return len(self.coordinates)

    @property
    def nq(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        """Index of a coordinate in ``c``."""
        try:
            return self.coordinates.index(name)
        except ValueError:
            raise InputError(f"no coordinate {name!r} (coordinates: {', '.join(self.coordinates)})") from None

    def map(self, c, cd=None, cdd=None):
        """Joint positions, velocities, accelerations from coordinates (eq. C2).

        Args:
            c, cd, cdd: Arrays ``(..., nc)``; ``cd``/``cdd`` optional.

        Returns:
            ``q`` alone, or ``(q, v, a)`` when ``cd`` is given (``a`` needs ``cdd``).
        """
        c = np.asarray(c, dtype=float)
        if c.ndim == 1 and cd is not None and cdd is not None:  # one frame: Python floats (bit-identical)
            return self._map_one(c, np.asarray(cd, float), np.asarray(cdd, float))
        shape = c.shape[:-1] + (self.nq,)
        q = np.empty(shape)
        v = np.empty(shape) if cd is not None else None
        a = np.empty(shape) if cdd is not None else None
        L, N = self._lin, self._nonlin
        cs = c[..., self.source[L]]
        q[..., L] = self._slope * cs + self._icpt
        if v is not None:
            v[..., L] = self._slope * np.asarray(cd)[..., self.source[L]]
        if a is not None:
            a[..., L] = self._slope * np.asarray(cdd)[..., self.source[L]]
        for j in N:
            k = self.source[j]
            f, df, ddf = self.functions[j](c[..., k])
            q[..., j] = f
            if v is not None:
                v[..., j] = df * cd[..., k]
            if a is not None:
                a[..., j] = df * cdd[..., k] + ddf * cd[..., k] ** 2
        if v is None:
            return q
        return q, v, a

    def _map_one(self, c, cd, cdd):
        """:meth:`map` of one frame, the non-linear functions through :func:`scalar_kernel`."""
        L = self._lin
        q, v, a = np.empty(self.nq), np.empty(self.nq), np.empty(self.nq)
        src = self.source[L]
        q[L] = self._slope * c[src] + self._icpt
        v[L] = self._slope * cd[src]
        a[L] = self._slope * cdd[src]
        cl, cdl, cddl = c.tolist(), cd.tolist(), cdd.tolist()
        for j, k, kernel in self._kernels:
            f, df, ddf = kernel(cl[k])
            q[j], v[j], a[j] = f, df * cdl[k], df * cddl[k] + ddf * cdl[k] ** 2
        return q, v, a

    def map_one_with_slopes(self, c, cd, cdd):
        """:meth:`map` of one frame and :meth:`own_derivatives` at it, in one pass over the non-linear
        functions (a controller's step: each function evaluated once), bit for bit the two calls."""
        q, v, a = np.empty(self.nq), np.empty(self.nq), np.empty(self.nq)
        L = self._lin
        src = self.source[L]
        q[L] = self._slope * c[src] + self._icpt
        v[L] = self._slope * cd[src]
        a[L] = self._slope * cdd[src]
        d = self._d_linear.copy()
        cl, cdl, cddl = c.tolist(), cd.tolist(), cdd.tolist()
        for j, k, kernel, kin, kout in self._one_pass:
            if kin is None:
                f, df, ddf = kernel(cl[k])
                d[j] = df
            else:  # Composite's arithmetic (scalar_kernel), its outer derivative kept as the own one
                g, dg, ddg = kin(cl[k])
                f, dfo, ddfo = kout(g)
                df, ddf = dfo * dg, ddfo * dg * dg + dfo * ddg
                d[j] = dfo
            q[j], v[j], a[j] = f, df * cdl[k], df * cddl[k] + ddf * cdl[k] ** 2
        return q, v, a, d

    def jacobian(self, c) -> np.ndarray:
        """``Φ'(c)``, shape ``(..., nq, nc)``."""
        c = np.asarray(c, dtype=float)
        J = np.zeros(c.shape[:-1] + (self.nq, self.nc))
        d = self.derivatives(c)
        J[..., np.arange(self.nq), self.source] = d
        return J

    def derivatives(self, c) -> np.ndarray:
        """``f_j'(c_k(j))`` for every joint, shape ``(..., nq)``."""
        c = np.asarray(c, dtype=float)
        if c.ndim == 1:  # one frame: Python floats (bit-identical, see scalar_kernel)
            d = self._d_linear.copy()
            cl = c.tolist()
            for j, k, kernel in self._kernels:
                d[j] = kernel(cl[k])[1]
            return d
        d = np.empty(c.shape[:-1] + (self.nq,))
        d[..., self._lin] = self._slope
        for j in self._nonlin:
            d[..., j] = self.functions[j](c[..., self.source[j]])[1]
        return d

    def generalized_forces(self, c, tau, derivatives=None) -> np.ndarray:
        """Coordinate forces ``τ_c = Φ'(c)ᵀ τ_q`` (eq. C3), shape ``(..., nc)``
        (``derivatives``: :meth:`derivatives` at ``c`` when already computed)."""
        tau = np.asarray(tau, dtype=float)
        w = (self.derivatives(c) if derivatives is None else derivatives) * tau
        return w @ self._S  # sums the joints of each coordinate
