"""The central axis of a wrench and the wrench at a centre of pressure (docs/method.md §2 and §3's
"reporting any wrench at its centre of pressure"), compiled (Numba).

For a wrench ``(f, τ_P)`` about ``P`` with ``|f| > 0`` (eq. 2)::

    p_axis = P + (f × τ_P) / |f|²          a point of the central axis
    T      = ((f · τ_P) / |f|²) f          the pitch moment, parallel to f

and the subpoint ``S``, where the axis meets the ground plane ``u·x = h`` (eq. 3), in the plane's
coordinates ``(e1·S, e2·S)``. A wrench with ``f·u ≠ 0`` equals ``f`` at the ground point ``p`` plus
a couple about ``u`` (eq. 4)::

    O' = projection of O on the ground,  τ_O' = τ_O − (O' − O) × f
    p  = O' + (u × τ_O') / (f·u),        τ_free = ((τ_O' − (p − O') × f)·u) u

The NumPy statements of the same equations are the tests' oracles (``tests/reference/central_axis.py``).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .vec3 import add, cross, dot, jit, project, scale, sub

#: the central axis of a frame's wrench (3-tuples and floats): a point ``p`` of it, the pitch moment
#: ``T``, the moment ``tau_ref`` about the reference point it was made from, and the subpoint's
#: ground-plane coordinates ``(sx, sy)``
Axis = namedtuple("Axis", ("p", "T", "tau_ref", "sx", "sy"))


@jit
def central_axis(f, tau_O, ref, up, h, e1, e2):
    """Central axis and pitch moment (eq. 2) from the moment ``tau_O`` about the world origin, taken
    about ``ref``, and the subpoint's ground-plane coordinates (eq. 3): an :data:`Axis`."""
    tau_ref = sub(tau_O, cross(ref, f))
    ff = dot(f, f)
    if ff > 0:
        p_axis = add(ref, scale(1.0 / ff, cross(f, tau_ref)))
        T = scale(dot(f, tau_ref) / ff, f)
    else:
        p_axis, T = ref, (0.0, 0.0, 0.0)
    S = add(p_axis, scale((h - dot(p_axis, up)) / dot(f, up), f))
    return Axis(p_axis, T, tau_ref, dot(S, e1), dot(S, e2))


@jit
def wrench_at_cop(f, tau_O, O, up, h):
    """Force ``f`` at its centre of pressure plus a free moment about ``u`` (eq. 4); ``tau_O`` is the
    moment about ``O``. Returns ``(p, free moment)``."""
    q = project(O, up, h)
    t = sub(tau_O, cross(sub(q, O), f))
    fu = dot(f, up)
    p = add(q, scale(1.0 / fu, cross(up, t)))
    m = dot(sub(t, cross(sub(p, q), f)), up)
    return p, scale(m, up)


@jit
def wrench_at_cop_frames(F, tau_O, O, up, h):
    """:func:`wrench_at_cop` of every row of ``F``, ``tau_O`` (n, 3) about one point ``O`` (3,):
    ``(p, free moment)``, each (n, 3); NaN where ``f·u = 0`` (for analysis: measured and simulated loads)."""
    n = F.shape[0]
    p_out, m_out = np.empty((n, 3)), np.empty((n, 3))
    o, u = (O[0], O[1], O[2]), (up[0], up[1], up[2])
    for i in range(n):
        p, m = wrench_at_cop((F[i, 0], F[i, 1], F[i, 2]), (tau_O[i, 0], tau_O[i, 1], tau_O[i, 2]), o, u, h)
        for c in range(3):
            p_out[i, c], m_out[i, c] = p[c], m[c]
    return p_out, m_out
