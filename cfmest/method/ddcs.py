"""The dynamic decoupled coordinate system of one candidate (docs/method.md §4), compiled (Numba).

The soles are segments, left heel ``A`` to toe ``B``, right heel ``C`` to toe ``D``; the centres
of pressure are ``M = A + a u`` (``u`` the unit vector ``A → B``) and ``N = C + s (D − C)``. With
``n = (M − p_axis) × f = n0 + a n1`` the normal of the plane through ``M`` and the central axis,

    s = n·(p_axis − C) / n·(D − C)                       (N on that plane, 0 ≤ s ≤ 1)

and ``O``, where line ``MN`` meets the central axis, must lie between ``M`` and ``N`` (``μ`` in
(0, 1) along ``MN``). The balance in the DDCS (eqs. 5–9) leaves the left foot's force affine in
``k``: ``f_L = c_L + k d`` with ``d = F_X X`` (the force along ``MN``) and ``c_L`` the rest of it;
the right foot carries ``f − f_L``. :func:`ddcs_frame` holds what does not depend on ``a``,
:func:`ddcs_candidate` the rest, :func:`boundary_candidate` the ``a`` at which ``N`` reaches ``C``
or ``D``. A frame with no feasible candidate may have its central axis moved, parallel to itself,
until its subpoint is inside the soles' quadrilateral (:func:`nearest_inside`; used by
:func:`cfmest.method.energy.ddcs_table`).

The NumPy statement of the same equations, vectorised over candidates, is the tests' oracle
(``tests/reference/ddcs.py``).
"""
from __future__ import annotations

import math
from collections import namedtuple

from .support import hull_distance
from .vec3 import add, cross, dot, jit, scale, sub

EPS = 1e-12
S_TOL = 1e-10  #: rounding allowance on 0 <= s <= 1 (the boundary candidates sit exactly on it)

#: the candidate-independent terms of one frame's DDCS (:func:`ddcs_frame`): the force ``f``, axis
#: point ``p`` and pitch moment ``T``; ``u`` (unit ``A → B``), ``w = D − C``, ``r0 = C − A``;
#: ``n = n0 + a n1``; ``den = den0 + a den1 = n·w``, ``num = num0 + a num1 = n·(p − C)``;
#: ``f_T = f·T``; ``L = |B − A|``
DDCSFrame = namedtuple("DDCSFrame", ("f", "p", "T", "u", "w", "r0", "n0", "n1", "den0", "den1", "num0", "num1",
                                     "f_T", "L"))
#: one candidate's DDCS: feasible, ``s`` of ``N``, and ``f_L = c_L + k d``
Candidate = namedtuple("Candidate", ("ok", "s", "cL", "d"))


@jit
def ddcs_frame(f, p, T, A, B, C, D):
    """Candidate-independent DDCS terms (a :data:`DDCSFrame`): with ``M = A + a u``,
    ``n = (M − p) × f = n0 + a n1``."""
    AB = sub(B, A)
    L = math.sqrt(dot(AB, AB))
    u = scale(1.0 / L, AB)
    w = sub(D, C)
    n0, n1 = cross(sub(A, p), f), cross(u, f)
    pC = sub(p, C)
    return DDCSFrame(f, p, T, u, w, sub(C, A), n0, n1, dot(n0, w), dot(n1, w), dot(n0, pC), dot(n1, pC), dot(f, T), L)


@jit
def ddcs_candidate(a, dd):
    """The DDCS of candidate ``a`` (eqs. 5–9) in the frame ``dd`` (:func:`ddcs_frame`): a :data:`Candidate`."""
    f, T, u, w, r0, n0, n1, f_T = dd.f, dd.T, dd.u, dd.w, dd.r0, dd.n0, dd.n1, dd.f_T
    den = dd.den0 + a * dd.den1
    s = (dd.num0 + a * dd.num1) / den
    if not (abs(den) > EPS and s >= -S_TOL and s <= 1.0 + S_TOL):  # N off the right segment
        return Candidate(False, s, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    MN = sub(add(r0, scale(s, w)), scale(a, u))
    m = cross(MN, f)
    mm = dot(m, m)
    mu = -(dot(n0, m) + a * dot(n1, m)) / mm
    ell2 = dot(MN, MN)
    ell = math.sqrt(ell2)
    feasible = mm > EPS and ell > 1e-9 and mu > 0.0 and mu < 1.0
    if not feasible:
        return Candidate(False, s, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    rm = math.sqrt(mm)
    g, tz = dot(MN, f), dot(MN, T)
    inv = 1.0 / (ell * rm)
    TZ = (tz * g - f_T * ell2) * inv  # Z·T
    FLZ = (1.0 - mu) * (-rm / ell)  # (1 − μ) Z·f
    cL = sub(sub(scale(FLZ * g * inv, MN), scale(TZ / ell * (1.0 / rm), m)), scale(FLZ * ell2 * inv, f))
    d = scale(g / ell2, MN)  # F_X X
    return Candidate(True, s, cL, d)


@jit
def boundary_candidate(f, p, A, B, P, L):
    """The ``a`` at which ``N`` reaches ``P`` (``C`` or ``D``), NaN outside ``[0, L]``."""
    AB = sub(B, A)
    w0 = cross(sub(A, p), f)
    w1 = cross(scale(1.0 / L, AB), f)
    r = sub(P, p)
    den = dot(w1, r)
    a = -dot(w0, r) / den
    if abs(den) > EPS and a >= 0.0 and a <= L:
        return a
    return math.nan


@jit
def nearest_inside(poly, sx, sy, shrink):
    """Nearest point of a convex polygon (:data:`cfmest.method.support.Polygon`) to ``(sx, sy)``,
    moved ``shrink`` towards the vertices' mean when outside."""
    hx, hy, m = poly
    if m >= 3 and hull_distance(poly, sx, sy) == 0.0:
        return sx, sy
    bx, by, best_d = math.nan, math.nan, math.inf
    found = False
    for i in range(m):
        j = (i + 1) % m
        ex, ey = hx[j] - hx[i], hy[j] - hy[i]
        t = min(max(((sx - hx[i]) * ex + (sy - hy[i]) * ey) / max(ex * ex + ey * ey, EPS), 0.0), 1.0)
        qx, qy = hx[i] + t * ex, hy[i] + t * ey
        d = (qx - sx) ** 2 + (qy - sy) ** 2
        if d < best_d or not found:
            bx, by, best_d, found = qx, qy, d, True
    cx, cy = 0.0, 0.0
    for i in range(m):
        cx += hx[i]
        cy += hy[i]
    vx, vy = cx / m - bx, cy / m - by
    dist = math.sqrt(vx * vx + vy * vy)
    if shrink > 0 and dist > 0:
        g = min(shrink, 0.5 * dist) / dist
        bx, by = bx + vx * g, by + vy * g
    return bx, by
