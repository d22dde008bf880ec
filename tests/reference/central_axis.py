"""Wrench geometry: central axis, subpoint, and any wrench reported at its centre of pressure.

All functions are pure and vectorised over leading axes (frames, grid points).
Notation of docs/method.md §2–3: ``f`` force, ``tau_P`` moment about point ``P``,
``u`` unit up vector, ground plane ``{x : u·x = h}``.

Evaluation (docs/performance.md): the formulas are written on components. For
a single 3-vector the components are Python floats, so one call costs a few
microseconds instead of the tens that ``np.cross``/``np.einsum`` spend on
argument handling; for stacked vectors they are arrays. The arithmetic, and so
the rounding, is the same either way (IEEE double, operation for operation).
"""
from __future__ import annotations

import numpy as np


def components(x):
    """``(x0, x1, x2)`` of 3-vectors along the last axis: floats for one vector (an array of shape
    (3,) or a tuple of floats), else arrays."""
    if isinstance(x, (tuple, list)):
        return x
    if x.ndim == 1:
        return x.tolist()
    return x[..., 0], x[..., 1], x[..., 2]


def stack3(x, y, z):
    """Components (floats, or arrays of one shape) back into vectors along a new last axis."""
    if isinstance(x, np.ndarray) and x.ndim:
        out = np.empty(np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z)) + (3,))
        out[..., 0], out[..., 1], out[..., 2] = x, y, z
        return out
    return np.array((x, y, z), float)


def divide(a, b):
    """``a / b`` with IEEE results (±inf, nan) also for Python floats, without warnings."""
    if isinstance(b, float) and isinstance(a, float):
        if b != 0.0:
            return a / b
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.divide(a, b)
    return float(out) if np.ndim(out) == 0 else out


def _as(x):
    return x if isinstance(x, (tuple, list)) else np.asarray(x, float)


def _single(a, b):
    """The leading shape when ``a`` and ``b`` are single vectors (maybe with unit leading axes), else None."""
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.size == 3 and b.size == 3:
        return a.shape[:-1] if a.ndim >= b.ndim else b.shape[:-1]
    return None


def dot(a, b):
    """``a·b`` over the last axis of 3-vectors (broadcast over leading axes)."""
    a, b = _as(a), _as(b)
    lead = _single(a, b)
    if lead is not None:  # one vector each: Python floats
        (a0, a1, a2), (b0, b1, b2) = a.ravel().tolist(), b.ravel().tolist()
        r = a0 * b0 + a1 * b1 + a2 * b2
        return np.float64(r) if not lead else np.full(lead, r)
    a0, a1, a2 = components(a)
    b0, b1, b2 = components(b)
    r = a0 * b0 + a1 * b1 + a2 * b2
    return np.float64(r) if isinstance(r, float) else r


def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def cross(a, b):
    """``a × b`` of 3-vectors along the last axis (broadcast over leading axes), as ``np.cross``."""
    a, b = _as(a), _as(b)
    lead = _single(a, b)
    if lead is not None:  # one vector each: Python floats
        return np.array(_cross(*a.ravel().tolist(), *b.ravel().tolist())).reshape(lead + (3,))
    return stack3(*_cross(*components(a), *components(b)))


def norm(a):
    """Euclidean norm over the last axis of 3-vectors."""
    return np.sqrt(dot(a, a))


def _central_axis(f, tau_P, P):
    """:func:`central_axis` on components: ``((p0, p1, p2), (T0, T1, T2))``."""
    f0, f1, f2 = components(_as(f))
    t0, t1, t2 = components(_as(tau_P))
    P0, P1, P2 = components(_as(P))
    ff = f0 * f0 + f1 * f1 + f2 * f2
    c0, c1, c2 = _cross(f0, f1, f2, t0, t1, t2)
    r = divide(f0 * t0 + f1 * t1 + f2 * t2, ff)
    return (P0 + divide(c0, ff), P1 + divide(c1, ff), P2 + divide(c2, ff)), (r * f0, r * f1, r * f2)


def central_axis(f, tau_P, P):
    """Point on the central axis and the pitch moment (eq. 2).

    ``p_axis = P + (f × τ_P)/|f|²``, ``T = ((f·τ_P)/|f|²) f``: the wrench equals
    ``f`` through ``p_axis`` plus the couple ``T`` parallel to ``f``.

    Returns:
        ``(p_axis, T)``, each (..., 3).
    """
    p, T = _central_axis(f, tau_P, P)
    return stack3(*p), stack3(*T)


def _subpoint(p_axis, f, up, h: float = 0.0):
    """:func:`subpoint` on components."""
    p0, p1, p2 = components(_as(p_axis))
    f0, f1, f2 = components(_as(f))
    u0, u1, u2 = components(_as(up))
    lam = divide(h - (p0 * u0 + p1 * u1 + p2 * u2), f0 * u0 + f1 * u1 + f2 * u2)
    return p0 + lam * f0, p1 + lam * f1, p2 + lam * f2


def subpoint(p_axis, f, up, h: float = 0.0):
    """Intersection ``S`` of the central axis with the ground plane (eq. 3).

    Returns:
        ``S`` (..., 3); NaN where the axis is parallel to the ground.
    """
    return stack3(*_subpoint(p_axis, f, up, h))


def _project(x0, x1, x2, u0, u1, u2, h):
    t = (x0 * u0 + x1 * u1 + x2 * u2) - h
    return x0 - t * u0, x1 - t * u1, x2 - t * u2


def project_to_ground(x, up, h: float = 0.0):
    """Orthogonal projection of points on the ground plane."""
    return stack3(*_project(*components(_as(x)), *components(_as(up)), h))


def _wrench_at_cop(f, tau_O, O, up, h: float = 0.0):
    """:func:`wrench_at_cop` on components: ``((p0, p1, p2), (m0, m1, m2))``."""
    f0, f1, f2 = components(_as(f))
    t0, t1, t2 = components(_as(tau_O))
    O0, O1, O2 = components(_as(O))
    u0, u1, u2 = components(_as(up))
    q0, q1, q2 = _project(O0, O1, O2, u0, u1, u2, h)
    c0, c1, c2 = _cross(q0 - O0, q1 - O1, q2 - O2, f0, f1, f2)
    t0, t1, t2 = t0 - c0, t1 - c1, t2 - c2
    c0, c1, c2 = _cross(u0, u1, u2, t0, t1, t2)
    fu = f0 * u0 + f1 * u1 + f2 * u2
    p0, p1, p2 = q0 + divide(c0, fu), q1 + divide(c1, fu), q2 + divide(c2, fu)
    c0, c1, c2 = _cross(p0 - q0, p1 - q1, p2 - q2, f0, f1, f2)
    m = (t0 - c0) * u0 + (t1 - c1) * u1 + (t2 - c2) * u2
    return (p0, p1, p2), (m * u0, m * u1, m * u2)


def wrench_at_cop(f, tau_O, O, up, h: float = 0.0):
    """A wrench as force at its centre of pressure plus a free moment about ``u`` (eq. 4).

    ``O' = proj(O)``, ``τ_O' = τ_O − (O' − O) × f``, ``p = O' + (u × τ_O')/(f·u)``,
    ``τ_free = ((τ_O' − (p − O') × f)·u) u``. Exact: force ``f`` at ``p`` plus
    ``τ_free`` reproduces the wrench with no residual.

    Returns:
        ``(p, tau_free)``, each (..., 3); NaN where ``f·u = 0``.
    """
    p, m = _wrench_at_cop(f, tau_O, O, up, h)
    return stack3(*p), stack3(*m)


def ground_basis(up) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the ground plane, ``(e1, e2)`` with ``e1 × e2 = u``."""
    up = np.asarray(up, float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - dot(ref, up) * up
    e1 /= np.linalg.norm(e1)
    return e1, cross(up, e1)
