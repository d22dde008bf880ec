"""The method at run time, compiled (Numba): §1–7 of docs/method.md as named functions.

This is the one implementation of the method that runs. :class:`cfmest.method.estimator.Estimator`
makes the Pinocchio calls of each frame (:data:`FrameInputs`: the total ground wrench, the foot
joints' placements and Jacobians, the RNEA without ground loads) and its constant
:data:`Settings`, and hands both to :func:`solve_frames`, frame stacks of any length
(``step``: one frame; ``estimate``: blocks). Read top to bottom, the functions are the
method's steps:

* §2 the central axis, pitch moment and subpoint: :func:`central_axis`;
* §3 the feet (:func:`foot_in_world`), *planted together* and the support rule
  (:func:`support_state`, with the sole polygons :func:`polygon`, :func:`hull_distance`);
* §4 single support, the whole wrench at the foot's centre of pressure (:func:`wrench_at_cop`);
  double support, the DDCS of a candidate ``a`` (:func:`ddcs_frame`, :func:`ddcs_candidate`,
  eqs. 5–9) on the grid and the two boundary candidates (:func:`boundary_candidate`),
  tabulated by :func:`grid_table`, with the move of the central axis into the soles'
  quadrilateral for frames with no feasible candidate (:func:`ddcs_table`, :func:`nearest_inside`);
* §5 the joint torques as ``c + k δ`` (:func:`torque_terms`), the closed-form ``k*`` and
  ``E*`` (:func:`energy_minimum`), the minimum and its refinement (:func:`search`);
* §6 the residual and the joint moments with the estimated loads (in :func:`solve_frames`);
* §7 the same search under many weight sets, for calibration (:func:`weight_search`), and
  ``E*(a)`` of one frame (:func:`energy_profile`, Figure 7c).

Every quantity is a scalar or a 3-tuple inside one compiled loop, because the per-frame work
is a few thousand flops: as NumPy calls it costs ~100× more in call overhead than in arithmetic
(docs/performance.md). The NumPy statements of the same equations, vectorised over candidates,
live with the tests as oracles (``tests/reference``; ``tests/test_kernel.py``).

Arithmetic is IEEE double (``error_model="numpy"``: division by zero gives ±inf/NaN as in NumPy,
no ``fastmath``). The first call compiles the kernel (~10–20 s); the result is cached on disk next
to this file (or in the user's cache directory) and reused by later processes
(:meth:`~cfmest.method.estimator.Estimator.warm_up` loads it and says how long it took).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .contact import contact_feet
from .phases import continuous_share

_jit = njit(cache=True, error_model="numpy", nogil=True)
#: inlined where called (Numba IR): a call that passes the frame's named tuples costs ~1 µs a frame
_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: support states, as :class:`cfmest.method.support.Support`
FLIGHT, SINGLE_LEFT, SINGLE_RIGHT, DOUBLE, INVALID = 0, 1, 2, 3, -1

_EPS = 1e-12
_S_TOL = 1e-10  # rounding allowance on 0 <= s <= 1 (the boundary candidates sit exactly on it)

# ---------------------------------------------------------------------------- 3-vectors as tuples


@_jit
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@_jit
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@_jit
def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@_jit
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_jit
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@_jit
def _vec(x, i):
    """Row ``i`` of an (n, 3) array as a tuple."""
    return (x[i, 0], x[i, 1], x[i, 2])


@_jit
def _project(x, up, h):
    """Orthogonal projection on the ground plane ``u·x = h``."""
    return _sub(x, _scale(_dot(x, up) - h, up))


# ---------------------------------------------------------------------------- 2-D convex hulls


@_jit
def _hull(px, py, n, out):
    """Counter-clockwise convex hull (Andrew's monotone chain, as :func:`cfmest.method.support.convex_hull_2d`)
    of ``n`` points; writes vertex indices into ``out`` and returns their number."""
    order = np.empty(n, np.int64)
    for i in range(n):  # insertion sort, lexicographic (x, y): stable, as Python's sorted
        j = i
        while j > 0 and (px[order[j - 1]] > px[i] or (px[order[j - 1]] == px[i] and py[order[j - 1]] > py[i])):
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    chain = np.empty(2 * n + 2, np.int64)
    m = 0
    for direction in range(2):
        start = m
        for t in range(n):
            p = order[t] if direction == 0 else order[n - 1 - t]
            while m - start >= 2:
                o, a = chain[m - 2], chain[m - 1]
                turn = (px[a] - px[o]) * (py[p] - py[o]) - (py[a] - py[o]) * (px[p] - px[o])
                if not turn <= 0.0:
                    break
                m -= 1
            chain[m] = p
            m += 1
        m -= 1  # the last point of each chain starts the other
    for i in range(m):
        out[i] = chain[i]
    return m


@_jit
def hull_distance(hx, hy, m, sx, sy):
    """Distance from ``(sx, sy)`` to the convex polygon of ``m`` vertices (0 inside, as
    :func:`cfmest.method.support.distance_to_convex`)."""
    finite = math.isfinite(sx) and math.isfinite(sy)
    if finite and m >= 3:
        inside = True
        for i in range(m):
            j = (i + 1) % m
            ex, ey = hx[j] - hx[i], hy[j] - hy[i]
            if not ex * (sy - hy[i]) - ey * (sx - hx[i]) >= -1e-12:
                inside = False
                break
        if inside:
            return 0.0
    if not finite or m == 0:
        return math.inf
    best = math.inf
    for i in range(m):
        j = (i + 1) % m
        ex, ey = hx[j] - hx[i], hy[j] - hy[i]
        t = min(max(((sx - hx[i]) * ex + (sy - hy[i]) * ey) / max(ex * ex + ey * ey, 1e-24), 0.0), 1.0)
        dx, dy = hx[i] + t * ex - sx, hy[i] + t * ey - sy
        best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


@_jit
def polygon(px, py, n):
    """Hull vertices ``(hx, hy, m)`` of ``n`` points."""
    idx = np.empty(2 * n + 2, np.int64)
    m = _hull(px, py, n, idx)
    hx, hy = np.empty(max(m, 1)), np.empty(max(m, 1))
    for i in range(m):
        hx[i], hy[i] = px[idx[i]], py[idx[i]]
    return hx, hy, m


@_jit
def nearest_inside(hx, hy, m, sx, sy, shrink):
    """Nearest point of a convex polygon to ``(sx, sy)``, moved ``shrink`` towards the vertices' mean
    when outside (:func:`cfmest.method.ddcs.nearest_in_convex`)."""
    if m >= 3 and hull_distance(hx, hy, m, sx, sy) == 0.0:
        return sx, sy
    bx, by, best_d = math.nan, math.nan, math.inf
    found = False
    for i in range(m):
        j = (i + 1) % m
        ex, ey = hx[j] - hx[i], hy[j] - hy[i]
        t = min(max(((sx - hx[i]) * ex + (sy - hy[i]) * ey) / max(ex * ex + ey * ey, _EPS), 0.0), 1.0)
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


# ---------------------------------------------------------------------------- DDCS and energy of one candidate


@_jit
def ddcs_candidate(a, dd):
    """The DDCS of candidate ``a`` (eqs. 5–9, :class:`cfmest.method.ddcs.DDCSFrame`): ``(feasible, s, c_L, d)``.

    ``dd`` is the candidate-independent part of the frame (:func:`ddcs_frame`).
    """
    f, T, u, w, r0, n0, n1, den0, den1, num0, num1, f_T = dd
    den = den0 + a * den1
    s = (num0 + a * num1) / den
    if not (abs(den) > _EPS and s >= -_S_TOL and s <= 1.0 + _S_TOL):  # N off the right segment
        return False, s, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    MN = _sub(_add(r0, _scale(s, w)), _scale(a, u))
    m = _cross(MN, f)
    mm = _dot(m, m)
    mu = -(_dot(n0, m) + a * _dot(n1, m)) / mm
    ell2 = _dot(MN, MN)
    ell = math.sqrt(ell2)
    feasible = mm > _EPS and ell > 1e-9 and mu > 0.0 and mu < 1.0
    if not feasible:
        return False, s, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    rm = math.sqrt(mm)
    g, tz = _dot(MN, f), _dot(MN, T)
    inv = 1.0 / (ell * rm)
    TZ = (tz * g - f_T * ell2) * inv  # Z·T
    FLZ = (1.0 - mu) * (-rm / ell)  # (1 − μ) Z·f
    cL = _sub(_sub(_scale(FLZ * g * inv, MN), _scale(TZ / ell * (1.0 / rm), m)), _scale(FLZ * ell2 * inv, f))
    d = _scale(g / ell2, MN)  # F_X X
    return True, s, cL, d


@_jit
def ddcs_frame(f, p, T, A, B, C, D):
    """Candidate-independent DDCS terms: with ``M = A + a u``, ``n = (M − p) × f = n0 + a n1``."""
    AB = _sub(B, A)
    L = math.sqrt(_dot(AB, AB))
    u = _scale(1.0 / L, AB)
    w = _sub(D, C)
    n0, n1 = _cross(_sub(A, p), f), _cross(u, f)
    pC = _sub(p, C)
    return (f, T, u, w, _sub(C, A), n0, n1, _dot(n0, w), _dot(n1, w), _dot(n0, pC), _dot(n1, pC), _dot(f, T)), L


@_jit
def boundary_candidate(f, p, A, B, P, L):
    """The ``a`` at which ``N`` reaches ``P`` (``C`` or ``D``), NaN outside ``[0, L]``
    (:func:`cfmest.method.ddcs.boundary_points`)."""
    AB = _sub(B, A)
    w0 = _cross(_sub(A, p), f)
    w1 = _cross(_scale(1.0 / L, AB), f)
    r = _sub(P, p)
    den = _dot(w1, r)
    a = -_dot(w0, r) / den
    if abs(den) > _EPS and a >= 0.0 and a <= L:
        return a
    return math.nan


# ---------------------------------------------------------------------------- §5 energy of one candidate


@_jit
def torque_terms(a, s, cL, d, f, A, u, C, w, oL, oR, JL, JR, tau0s, c_out, delta_out):
    """The selected joint torques of candidate ``a`` as ``τ(k) = c + k δ`` (eq. 10): writes ``c_j``
    and ``δ_j`` into ``c_out`` and ``delta_out``.

    The left foot carries ``c_L + k d`` at ``M = A + a u``, the right ``f − c_L − k d`` at
    ``N = C + s w``. ``JL``, ``JR``: (nsel, 6) ``G J_footᵀ`` of each foot (its world-aligned joint
    Jacobian at the joint origin ``o``), so that a force ``F`` at ``P`` gives ``JL @ (F, (P − o) × F)``.
    """
    cR = _sub(f, cL)
    rM = _sub(_add(A, _scale(a, u)), oL)
    rN = _sub(_add(C, _scale(s, w)), oR)
    mL, mR = _cross(rM, cL), _cross(rN, cR)
    dL, dR = _cross(rM, d), _cross(rN, d)
    for j in range(tau0s.shape[0]):
        l0, l1, l2, l3, l4, l5 = JL[j, 0], JL[j, 1], JL[j, 2], JL[j, 3], JL[j, 4], JL[j, 5]
        r0, r1, r2, r3, r4, r5 = JR[j, 0], JR[j, 1], JR[j, 2], JR[j, 3], JR[j, 4], JR[j, 5]
        c_out[j] = (tau0s[j] - (l0 * cL[0] + l1 * cL[1] + l2 * cL[2] + l3 * mL[0] + l4 * mL[1] + l5 * mL[2])
                    - (r0 * cR[0] + r1 * cR[1] + r2 * cR[2] + r3 * mR[0] + r4 * mR[1] + r5 * mR[2]))
        delta_out[j] = ((r0 * d[0] + r1 * d[1] + r2 * d[2] + r3 * dR[0] + r4 * dR[1] + r5 * dR[2])
                        - (l0 * d[0] + l1 * d[1] + l2 * d[2] + l3 * dL[0] + l4 * dL[1] + l5 * dL[2]))


@_jit
def energy_minimum(c, delta, weights):
    """``(k*, E*)``: the minimum over ``k`` of ``E(k) = Σ_j w_j (c_j + k δ_j)²`` (eq. 11) in closed
    form, ``k* = −e1 / 2 e0``; ``k* = 1/2`` when ``k`` has no effect (``e0 ≈ 0``)."""
    e0 = e1 = e2 = 0.0
    for j in range(c.shape[0]):
        wj, cj, dj = weights[j], c[j], delta[j]
        e0 += wj * dj * dj
        e1 += wj * dj * cj
        e2 += wj * cj * cj
    e1 *= 2.0
    if e0 <= 1e-12 * max(abs(e2), 1.0):  # k has no effect
        k = 0.5
    else:
        k = -e1 / (2.0 * e0)
    return k, e0 * k * k + e1 * k + e2


# ---------------------------------------------------------------------------- §4–5 the double-support search

#: the DDCS and torque terms of one frame's grid candidates (the uniform grid on the left sole
#: segment, then the two boundary candidates), weight-independent: :func:`grid_table`
GridTable = namedtuple("GridTable", ("a", "ok", "s", "cL", "d", "c", "delta"))


@_jit
def new_table(n_grid, nsel):
    """An empty :data:`GridTable` for ``n_grid`` uniform candidates and ``nsel`` energy rows."""
    n = n_grid + 2
    return GridTable(np.empty(n), np.zeros(n, np.bool_), np.empty(n), np.empty((n, 3)), np.empty((n, 3)),
                     np.empty((n, nsel)), np.empty((n, nsel)))


@_jit
def grid_table(dd, L, f, p, A, B, C, D, oL, oR, JL, JR, tau0s, unit_grid, tab):
    """Fill ``tab`` with the DDCS (eqs. 5–9) and the torque terms (eq. 10) of every grid candidate;
    returns the number of feasible ones (NaN boundary candidates, off the segment, are never feasible)."""
    ng = unit_grid.shape[0]
    for i in range(ng):
        tab.a[i] = unit_grid[i] * L
    tab.a[ng] = boundary_candidate(f, p, A, B, C, L)
    tab.a[ng + 1] = boundary_candidate(f, p, A, B, D, L)
    u, w = dd[2], dd[3]
    feasible = 0
    for i in range(ng + 2):
        a = tab.a[i]
        tab.ok[i] = False
        if not math.isfinite(a):
            continue
        ok, s, cL, d = ddcs_candidate(a, dd)
        if ok:
            tab.ok[i] = True
            tab.s[i] = s
            for x in range(3):
                tab.cL[i, x], tab.d[i, x] = cL[x], d[x]
            torque_terms(a, s, cL, d, f, A, u, C, w, oL, oR, JL, JR, tau0s, tab.c[i], tab.delta[i])
            feasible += 1
    return feasible


@_jit
def ddcs_table(f, p_axis, T, A, B, C, D, oL, oR, JL, JR, tau0s, unit_grid, project, shrink, sx, sy, e1, e2, tab):
    """§4 for one frame: the grid table (:func:`grid_table`); when no candidate is feasible and
    ``project``, again with the central axis moved parallel to itself, its subpoint to the nearest
    point of the soles' quadrilateral ``shrink`` inside (the least change of the moment that makes
    the DDCS feasible).

    Returns:
        ``(dd, L, p_axis, moved, projected, feasible)``: the DDCS frame terms and the axis point
        the table was made with, the move (zero unless projected and feasible), whether the
        frame counts as projected, and whether some candidate is feasible.
    """
    dd, L = ddcs_frame(f, p_axis, T, A, B, C, D)
    zero = (0.0, 0.0, 0.0)
    n_ok = grid_table(dd, L, f, p_axis, A, B, C, D, oL, oR, JL, JR, tau0s, unit_grid, tab)
    if n_ok > 0 or not project:
        return dd, L, p_axis, zero, n_ok == 0, n_ok > 0
    qx, qy = np.empty(4), np.empty(4)
    for c, P in enumerate((A, B, C, D)):
        qx[c], qy[c] = _dot(P, e1), _dot(P, e2)
    hx, hy, m = polygon(qx, qy, 4)
    nx, ny = nearest_inside(hx, hy, m, sx, sy, shrink)
    moved = _add(_scale(nx - sx, e1), _scale(ny - sy, e2))
    p_moved = _add(p_axis, moved)
    dd, L = ddcs_frame(f, p_moved, T, A, B, C, D)
    n_ok = grid_table(dd, L, f, p_moved, A, B, C, D, oL, oR, JL, JR, tau0s, unit_grid, tab)
    return dd, L, p_moved, (moved if n_ok > 0 else zero), True, n_ok > 0


@_jit
def search(tab, dd, L, f, A, C, oL, oR, JL, JR, tau0s, weights, unit_refine, rounds, c_tmp, d_tmp):
    """§5: the lowest ``E*`` over the grid table (ties: the first, as ``np.argmin``), refined
    ``rounds`` times in the best cell by ``unit_refine`` (each round shrinks the cell by
    ``(R − 1)/2``; the best so far is not a candidate of the next round).

    Returns:
        ``(solved, a, k, E, s, c_L, d)`` at the optimum (``solved`` False when no candidate is feasible).
    """
    zero = (0.0, 0.0, 0.0)
    best_E, best_a, best_k, best_s, best_cL, best_d = math.inf, math.nan, math.nan, math.nan, zero, zero
    for i in range(tab.a.shape[0]):
        if tab.ok[i]:
            k, E = energy_minimum(tab.c[i], tab.delta[i], weights)
            if E < best_E:
                best_E, best_a, best_k, best_s = E, tab.a[i], k, tab.s[i]
                best_cL, best_d = _vec(tab.cL, i), _vec(tab.d, i)
    if not best_E < math.inf:
        return False, math.nan, math.nan, math.nan, math.nan, zero, zero
    u, w = dd[2], dd[3]
    nr = unit_refine.shape[0]
    da = L / (tab.a.shape[0] - 3)  # the uniform grid's step
    for _ in range(rounds):
        centre = best_a
        r_E, r_a, r_k, r_s, r_cL, r_d = math.inf, math.nan, math.nan, math.nan, zero, zero
        for j in range(nr):
            a = min(max(centre + unit_refine[j] * da, 0.0), L)
            if a == centre:
                continue
            ok, s, cL, d = ddcs_candidate(a, dd)
            if ok:
                torque_terms(a, s, cL, d, f, A, u, C, w, oL, oR, JL, JR, tau0s, c_tmp, d_tmp)
                k, E = energy_minimum(c_tmp, d_tmp, weights)
                if E < r_E:
                    r_E, r_a, r_k, r_s, r_cL, r_d = E, a, k, s, cL, d
        if r_E < best_E:
            best_E, best_a, best_k, best_s, best_cL, best_d = r_E, r_a, r_k, r_s, r_cL, r_d
        da = da * (2.0 / (nr - 1))
    return True, best_a, best_k, best_E, best_s, best_cL, best_d


# ---------------------------------------------------------------------------- §4 one foot carries the wrench


@_jit
def wrench_at_cop(f, tau_O, O, up, h):
    """Force ``f`` at its centre of pressure plus a free moment about ``u`` (eq. 4,
    :func:`cfmest.method.central_axis.wrench_at_cop`); ``tau_O`` is the moment about ``O``."""
    q = _project(O, up, h)
    t = _sub(tau_O, _cross(_sub(q, O), f))
    fu = _dot(f, up)
    p = _add(q, _scale(1.0 / fu, _cross(up, t)))
    m = _dot(_sub(t, _cross(_sub(p, q), f)), up)
    return p, _scale(m, up)


@_jit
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


# ---------------------------------------------------------------------------- §1 from Pinocchio's results

@_jit
def pinocchio_inputs(root_force, root_placement, joint_jacobians, placement, columns, wrench, jacobian):
    """The total ground wrench and the foot joints' Jacobians of ``n`` frames from Pinocchio's own
    results (:meth:`cfmest.method.estimator.Estimator.frame_inputs` fetches them, one array each).

    Wrench (eq. 1): with no ground load the root joints transmit what the ground must supply,
    ``ḣ − m g``; RNEA leaves it in ``data.f[r]``, in root ``r``'s frame. With ``oMr = (R, p)``
    (``root_placement[i, r]``), about the world origin:

        f = Σ_r R f_r,      τ_O = Σ_r (R τ_r + p × R f_r)

    (``f_r``: ``root_force[i, r]``, linear part first). Jacobians: ``data.J`` (``joint_jacobians[i]``,
    6 × nv) holds every joint's motion subspace in world coordinates, linear rows the velocity of the
    point at the world origin. A foot joint at origin ``o`` (``placement[i, s]``) moves with the
    columns of the joints that support it (``columns[s]``, True/False per column, zero elsewhere),
    and its world-aligned Jacobian there has linear rows ``v_O + ω × o``: what
    ``pinocchio.getJointJacobian(..., LOCAL_WORLD_ALIGNED)`` returns, to rounding.

    Writes ``wrench`` (n, 6) and ``jacobian`` (n, 2, 6, nv).
    """
    n, nr, nv = root_force.shape[0], root_force.shape[1], joint_jacobians.shape[2]
    for i in range(n):
        f = tau = (0.0, 0.0, 0.0)
        for r in range(nr):
            H, w = root_placement[i, r], root_force[i, r]
            Rf = (H[0, 0] * w[0] + H[0, 1] * w[1] + H[0, 2] * w[2], H[1, 0] * w[0] + H[1, 1] * w[1] + H[1, 2] * w[2],
                  H[2, 0] * w[0] + H[2, 1] * w[1] + H[2, 2] * w[2])
            Rt = (H[0, 0] * w[3] + H[0, 1] * w[4] + H[0, 2] * w[5], H[1, 0] * w[3] + H[1, 1] * w[4] + H[1, 2] * w[5],
                  H[2, 0] * w[3] + H[2, 1] * w[4] + H[2, 2] * w[5])
            f = _add(f, Rf)
            tau = _add(tau, _add(Rt, _cross((H[0, 3], H[1, 3], H[2, 3]), Rf)))
        for c in range(3):
            wrench[i, c], wrench[i, 3 + c] = f[c], tau[c]
        J = joint_jacobians[i]
        for s in range(2):
            o = (placement[i, s, 0, 3], placement[i, s, 1, 3], placement[i, s, 2, 3])
            out = jacobian[i, s]
            for col in range(nv):
                if columns[s, col]:
                    w = (J[3, col], J[4, col], J[5, col])
                    lin = _add((J[0, col], J[1, col], J[2, col]), _cross(w, o))
                    for c in range(3):
                        out[c, col], out[3 + c, col] = lin[c], w[c]
                else:
                    for c in range(6):
                        out[c, col] = 0.0


# ---------------------------------------------------------------------------- frames

@_jit
def foot_in_world(H, J, v, local, n_local, up, h, e1, e2, max_height, px, py):
    """One foot in the world: ``(heel, toe, origin, low, velocity of the lowest sole point)``, the
    heel and toe projected on the ground; the sole points' ground-plane coordinates go to ``px, py``."""
    o = (H[0, 3], H[1, 3], H[2, 3])
    heel = toe = lowest = o
    best_height = math.inf
    for r in range(n_local):
        x, y, z = local[r, 0], local[r, 1], local[r, 2]
        P = (H[0, 0] * x + H[0, 1] * y + H[0, 2] * z + o[0], H[1, 0] * x + H[1, 1] * y + H[1, 2] * z + o[1],
             H[2, 0] * x + H[2, 1] * y + H[2, 2] * z + o[2])
        if r == 0:
            heel = _project(P, up, h)
        elif r == 1:
            toe = _project(P, up, h)
        else:
            height = _dot(P, up) - h
            if height < best_height or r == 2:  # the first lowest point
                lowest, best_height = P, height
            g = _project(P, up, h)
            px[r - 2], py[r - 2] = _dot(g, e1), _dot(g, e2)
    # velocity of the lowest sole point: v_o + ω × (p − o), (v_o, ω) = J v
    t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    for col in range(v.shape[0]):
        vc = v[col]
        t0 += J[0, col] * vc
        t1 += J[1, col] * vc
        t2 += J[2, col] * vc
        t3 += J[3, col] * vc
        t4 += J[4, col] * vc
        t5 += J[5, col] * vc
    vel = _add((t0, t1, t2), _cross((t3, t4, t5), _sub(lowest, o)))
    return heel, toe, o, best_height <= max_height, vel



@_jit
def central_axis(f, tau_O, ref, up, h, e1, e2):
    """Central axis and pitch moment (eq. 2) from the moment about ``ref``, and the subpoint's
    ground-plane coordinates (eq. 3): ``(p_axis, T, τ_ref, sx, sy)``."""
    tau_ref = _sub(tau_O, _cross(ref, f))
    ff = _dot(f, f)
    if ff > 0:
        p_axis = _add(ref, _scale(1.0 / ff, _cross(f, tau_ref)))
        T = _scale(_dot(f, tau_ref) / ff, f)
    else:
        p_axis, T = ref, (0.0, 0.0, 0.0)
    S = _add(p_axis, _scale((h - _dot(p_axis, up)) / _dot(f, up), f))
    return p_axis, T, tau_ref, _dot(S, e1), _dot(S, e2)


@_jit
def support_state(fz, flight, planted, low0, low1, px, py, nsole, sx, sy):
    """The support rule (§3, docs/method.md); ``px, py`` (2, K): sole points in
    ground-plane coordinates, ``nsole`` used per foot."""
    if not math.isfinite(fz):
        return INVALID
    if fz < flight:
        return FLIGHT
    if planted:
        return DOUBLE
    if low0 != low1:  # one foot within the contact height: it carries the load
        return SINGLE_LEFT if low0 else SINGLE_RIGHT
    hx, hy, m = polygon(px[0], py[0], nsole[0])
    dl = hull_distance(hx, hy, m, sx, sy)
    hx, hy, m = polygon(px[1], py[1], nsole[1])
    dr = hull_distance(hx, hy, m, sx, sy)
    if dl == 0.0 and dr == 0.0:
        return DOUBLE
    return SINGLE_RIGHT if dr < dl else SINGLE_LEFT  # a tie goes to the left


@_jit
def energy_rows(slopes, tau0, jacobian, G_rows, G_cols, G_joints, JL, JR, tau0s):
    """One frame's energy rows (§5): ``JL, JR = G J_footᵀ`` (nsel × 6) and ``tau0s = G τ0``."""
    JL[:, :], JR[:, :], tau0s[:] = 0.0, 0.0, 0.0
    for e in range(G_rows.shape[0]):
        r, col, jn = G_rows[e], G_cols[e], G_joints[e]
        g = slopes[jn] if jn >= 0 else 1.0
        tau0s[r] += g * tau0[col]
        for x in range(6):
            JL[r, x] += g * jacobian[0, x, col]
            JR[r, x] += g * jacobian[1, x, col]


@_jit
def nearer_foot(px, py, nsole, sx, sy):
    """The foot whose sole polygon's vertex mean is nearer the subpoint (a tie or NaN: the left, as
    ``np.argmin``)."""
    near, side_near = math.inf, 0
    for side in range(2):
        hx, hy, m = polygon(px[side], py[side], nsole[side])
        cx, cy = hx[:m].mean() - sx, hy[:m].mean() - sy
        dc = math.sqrt(cx * cx + cy * cy)
        if dc < near or side == 0:
            near, side_near = dc, side
    return side_near


# ---------------------------------------------------------------------------- frames: named inputs

#: per-frame inputs (leading axis: frames), from the Pinocchio calls of
#: :meth:`cfmest.method.estimator.Estimator.frame_inputs`
FrameInputs = namedtuple("FrameInputs", (
    "wrench",     # (n, 6) total ground wrench (f, τ_O) about the world origin (eq. 1)
    "placement",  # (n, 2, 4, 4) world placements of the left and right foot joints
    "jacobian",   # (n, 2, 6, nv) their world-aligned joint Jacobians (linear rows first)
    "velocity",   # (n, nv) Pinocchio v
    "tau0",       # (n, nv) RNEA without ground loads
    "slopes",     # (n, nq) coordinate-map slopes f_j'(c) (converted models; (n, 0) otherwise)
    "continuity",  # (n,) mode "contact" with continuity (cfmest.method.phases): the frame's target left
                   # share (kind 2, "phase") or smoother gain (kind 1, "causal"); NaN: none
))

#: the estimator's constant inputs (model geometry, thresholds, energy, grids)
Settings = namedtuple("Settings", (
    "local",          # (2, 2 + K, 3) heel, toe and sole points of each foot in its joint's frame
    "n_local",        # (2,) rows of ``local`` used by each foot
    "up", "h",        # up axis (3-tuple), ground height (m)
    "e1", "e2",       # ground-plane basis (3-tuples)
    "flight",         # flight below this vertical force (N)
    "max_height",     # contact height (m)
    "max_speed",      # planted-together relative speed (m/s)
    "shrink",         # how far inside the soles' quadrilateral a moved subpoint goes (m)
    "rounds",         # refinement rounds
    "project",        # move the central axis of frames with no feasible candidate
    "joint_moments",  # compute the joint moments
    "weights",        # (nsel,) energy weights
    "G_rows", "G_cols", "G_joints",  # the energy's selection G[row, col] = slopes[joint] (1 where joint < 0)
    "source",         # (nq,) coordinate of each joint (joint moments τ_c = Φ'ᵀ τ); empty: τ itself
    "unit_grid",      # (G,) grid on [0, 1]
    "unit_refine",    # (R,) refinement grid on [−1, 1]
    # mode "contact" (cfmest.method.contact; with contact_options[0] = 0, mode "paper", none is read):
    "contact_rest",     # (2, 2 + K) rest heights of the foot points (lowered in place while streaming)
    "contact_options",  # (on, update rest, clearance, min_length, continuity kind)
    "contact_state",    # (2,) the previous frame's left share and DDCS share (updated in place)
))

#: per-frame outputs, written in place (the fields of :class:`cfmest.method.estimator.Estimate`)
Outputs = namedtuple("Outputs", ("state", "force", "cop", "free_moment", "a", "k", "energy", "projected", "shift",
                                 "residual", "total_force", "total_moment", "joint_moments"))


@_jit
def frame_geometry(x, i, cfg, px, py):
    """§1–2 of frame ``i``: its wrench, both feet in the world, *planted together*, and the central
    axis with the moment about the left foot joint; the sole points' ground-plane coordinates go to
    ``px, py`` (2, K).

    Returns:
        ``(f, τ_O, (heel, toe, origin) left, (heel, toe, origin) right, low_left, low_right, planted,
        p_axis, T, τ_ref, sx, sy)``.
    """
    f = (x.wrench[i, 0], x.wrench[i, 1], x.wrench[i, 2])
    tau_O = (x.wrench[i, 3], x.wrench[i, 4], x.wrench[i, 5])
    up, h = cfg.up, cfg.h
    heel0, toe0, o0, low0, vel0 = foot_in_world(x.placement[i, 0], x.jacobian[i, 0], x.velocity[i], cfg.local[0],
                                                cfg.n_local[0], up, h, cfg.e1, cfg.e2, cfg.max_height, px[0], py[0])
    heel1, toe1, o1, low1, vel1 = foot_in_world(x.placement[i, 1], x.jacobian[i, 1], x.velocity[i], cfg.local[1],
                                                cfg.n_local[1], up, h, cfg.e1, cfg.e2, cfg.max_height, px[1], py[1])
    rel = _sub(vel0, vel1)
    rel = _sub(rel, _scale(_dot(rel, up), up))  # horizontal relative velocity of the lowest points
    planted = low0 and low1 and math.sqrt(_dot(rel, rel)) < cfg.max_speed
    p_axis, T, tau_ref, sx, sy = central_axis(f, tau_O, o0, up, h, cfg.e1, cfg.e2)  # about the left foot joint
    return f, tau_O, (heel0, toe0, o0), (heel1, toe1, o1), low0, low1, planted, p_axis, T, tau_ref, sx, sy


@_inline
def frame_moments(x, i, cfg, out, st, tau):
    """§6 of frame ``i`` whose loads are in ``out`` (``force``, ``cop``, ``free_moment``, ``shift``):
    the residual ``τ_O − Σ (P × F + M_free)``, the joint moments ``τ0 − Σ J_footᵀ (F, (P − o) × F + M_free)``
    (mapped to the coordinates, ``τ_c = Φ'ᵀ τ``, on converted models), and the total wrench. A frame
    whose results are not all finite becomes ``INVALID`` with zero loads. Writes state ``st`` (or
    ``INVALID``) and returns it; ``tau`` (nv,) is scratch."""
    force, cop, free, shift, jm = out.force, out.cop, out.free_moment, out.shift, out.joint_moments
    nv = tau.shape[0]
    tau_O = (x.wrench[i, 3], x.wrench[i, 4], x.wrench[i, 5])
    o0 = (x.placement[i, 0, 0, 3], x.placement[i, 0, 1, 3], x.placement[i, 0, 2, 3])
    o1 = (x.placement[i, 1, 0, 3], x.placement[i, 1, 1, 3], x.placement[i, 1, 2, 3])
    feet_moment = (0.0, 0.0, 0.0)
    tau[:] = x.tau0[i]
    for side in range(2):
        F = (force[i, side, 0], force[i, side, 1], force[i, side, 2])
        if not (F[0] != 0.0 or F[1] != 0.0 or F[2] != 0.0):
            continue  # an unloaded foot: no force, no moment (its CoP is NaN)
        P = (cop[i, side, 0], cop[i, side, 1], cop[i, side, 2])
        Mf = (free[i, side, 0], free[i, side, 1], free[i, side, 2])
        feet_moment = _add(feet_moment, _add(_cross(P, F), Mf))
        if cfg.joint_moments:  # τ0 − J_footᵀ (F, (P − o) × F + M_free)
            mo = _add(_cross(_sub(P, o0 if side == 0 else o1), F), Mf)
            Jm = x.jacobian[i, side]
            for col in range(nv):
                tau[col] -= (F[0] * Jm[0, col] + F[1] * Jm[1, col] + F[2] * Jm[2, col]
                             + mo[0] * Jm[3, col] + mo[1] * Jm[4, col] + mo[2] * Jm[5, col])
    res = _sub(tau_O, feet_moment)
    out.residual[i, 0], out.residual[i, 1], out.residual[i, 2] = res
    if cfg.joint_moments:
        if cfg.source.shape[0] == 0:  # free-flyer models: generalised forces on v
            jm[i] = tau
        else:  # τ_c = Φ'ᵀ τ
            jm[i] = 0.0
            for j in range(cfg.source.shape[0]):
                jm[i, cfg.source[j]] += x.slopes[i, j] * tau[j]
    # ---- frames whose dynamics overflow: INVALID with zero loads
    finite = (np.isfinite(force[i]).all() and np.isfinite(free[i]).all() and np.isfinite(out.residual[i]).all()
              and np.isfinite(shift[i]).all() and np.isfinite(x.wrench[i]).all()
              and (not cfg.joint_moments or np.isfinite(jm[i]).all()))
    if not finite:
        st = INVALID
        force[i], cop[i], free[i] = 0.0, math.nan, 0.0
        out.residual[i], shift[i], out.projected[i] = 0.0, 0.0, False
        out.a[i], out.k[i], out.energy[i] = math.nan, math.nan, math.nan
        if cfg.joint_moments:
            jm[i] = 0.0
    for c in range(3):
        out.total_force[i, c] = x.wrench[i, c] if finite else 0.0
        out.total_moment[i, c] = x.wrench[i, 3 + c] if finite else 0.0
    out.state[i] = st
    return st


@_jit
def _scratch(cfg, nv):
    K = cfg.local.shape[1] - 2
    nsel = cfg.weights.shape[0]
    return (np.empty((2, K)), np.empty((2, K)), np.empty((nsel, 6)), np.empty((nsel, 6)), np.empty(nsel),
            new_table(cfg.unit_grid.shape[0], nsel), np.empty(nsel), np.empty(nsel))


@_jit
def solve_frames(x, cfg, out):
    """Support state, foot loads, residual and joint moments of every frame of ``x`` (§2–6).

    Args:
        x: :data:`FrameInputs` of ``n`` frames. cfg: :data:`Settings`.
        out: :data:`Outputs` for ``n`` frames, written in place: ``state``; ``force``, ``cop``,
            ``free_moment`` (n, 2, 3); ``a``, ``k``, ``energy`` (n,) the double-support optimum;
            ``projected``; ``shift``, ``residual``, ``total_force``, ``total_moment`` (n, 3);
            ``joint_moments`` (n, nc).

    A frame whose outputs are not all finite is ``INVALID`` with zero loads.
    """
    n, nv = x.wrench.shape[0], x.tau0.shape[1]
    up, h = cfg.up, cfg.h
    px, py, JL, JR, tau0s, tab, c_tmp, d_tmp = _scratch(cfg, nv)
    tau = np.empty(nv)
    nsole = (cfg.n_local[0] - 2, cfg.n_local[1] - 2)
    force, cop, free, shift = out.force, out.cop, out.free_moment, out.shift
    contact = cfg.contact_options[0] != 0.0
    for i in range(n):
        # ---- §1–3: the feet, the central axis and the support state
        f, tau_O, left, right, low0, low1, planted, p_axis, T, tau_ref, sx, sy = frame_geometry(x, i, cfg, px, py)
        (A, B, o0), (C, D, o1) = left, right
        offset0 = 0.0
        if contact:  # ---- mode "contact" (§8): soles shortened to their part on the ground
            A, B, C, D, planted, _, _, offset0 = contact_feet(
                x.placement[i], x.jacobian[i], x.velocity[i], cfg.local, cfg.n_local, cfg.contact_rest,
                cfg.contact_options[1:], up, h, cfg.max_speed)
        st = support_state(_dot(f, up), cfg.flight, planted, low0, low1, px, py, nsole, sx, sy)
        # ---- §4–5: the loads
        force[i], cop[i], free[i] = 0.0, math.nan, 0.0
        out.a[i], out.k[i], out.energy[i] = math.nan, math.nan, math.nan
        out.projected[i], shift[i] = False, 0.0
        single = -1
        if st == SINGLE_LEFT or st == SINGLE_RIGHT:
            single = st - 1
        elif st == DOUBLE:
            energy_rows(x.slopes[i], x.tau0[i], x.jacobian[i], cfg.G_rows, cfg.G_cols, cfg.G_joints, JL, JR, tau0s)
            dd, L, _, moved, projected, _ = ddcs_table(f, p_axis, T, A, B, C, D, o0, o1, JL, JR, tau0s, cfg.unit_grid,
                                                       cfg.project, cfg.shrink, sx, sy, cfg.e1, cfg.e2, tab)
            solved, a, k, E, s, cL, d = search(tab, dd, L, f, A, C, o0, o1, JL, JR, tau0s, cfg.weights,
                                               cfg.unit_refine, cfg.rounds, c_tmp, d_tmp)
            out.projected[i] = projected
            if solved:
                AB = _sub(B, A)
                M = _add(A, _scale(a / math.sqrt(_dot(AB, AB)), AB))
                N = _add(C, _scale(s, _sub(D, C)))
                fL, fR = _add(cL, _scale(k, d)), _sub(_sub(f, cL), _scale(k, d))
                if contact and cfg.contact_options[4] != 0.0:  # continuity (§9, cfmest.method.phases)
                    fL, fR, moved = continuous_share(fL, f, M, N, moved, up, x.continuity[i], cfg.contact_options[4],
                                                     cfg.contact_state)
                for c in range(3):
                    force[i, 0, c], force[i, 1, c] = fL[c], fR[c]
                    cop[i, 0, c], cop[i, 1, c] = M[c], N[c]
                    shift[i, c] = moved[c]
                out.a[i], out.k[i], out.energy[i] = a + offset0, k, E  # a from the heel (offset0: mode "contact")
            else:  # unsolved: flagged; the foot nearer the subpoint carries the wrench
                if not cfg.project:
                    st = INVALID
                single = nearer_foot(px, py, nsole, sx, sy)
        if single >= 0:
            p_cop, m_free = wrench_at_cop(f, tau_ref, o0, up, h)
            for c in range(3):
                force[i, single, c], cop[i, single, c], free[i, single, c] = f[c], p_cop[c], m_free[c]
        # ---- §6: residual and joint moments
        st = frame_moments(x, i, cfg, out, st, tau)
        if contact and st != DOUBLE:  # continuity: the share this frame ends with
            cfg.contact_state[0] = 1.0 if st == SINGLE_LEFT else 0.0 if st == SINGLE_RIGHT else math.nan
            cfg.contact_state[1] = math.nan


@_jit
def phase_continuity(x, cfg, out):
    """Continuity "phase" (§9) on double-support frames already solved by :func:`solve_frames`:
    each solved frame's left force moved to its whole-phase target share ``x.continuity[i]``
    (:func:`cfmest.method.phases.continuous_share`, kind 2), then §6 again (:func:`frame_moments`).
    ``out`` holds those frames' outputs and is updated in place: the same numbers as
    :func:`solve_frames` with ``contact_options[4] = 2`` gives on these frames, without its search
    again (the search does not depend on the target)."""
    tau = np.empty(x.tau0.shape[1])
    up = cfg.up
    for i in range(x.wrench.shape[0]):
        if out.state[i] != DOUBLE or not math.isfinite(out.a[i]):
            continue  # not double support, or unsolved: no share to move
        f = (x.wrench[i, 0], x.wrench[i, 1], x.wrench[i, 2])
        fL = (out.force[i, 0, 0], out.force[i, 0, 1], out.force[i, 0, 2])
        M = (out.cop[i, 0, 0], out.cop[i, 0, 1], out.cop[i, 0, 2])
        N = (out.cop[i, 1, 0], out.cop[i, 1, 1], out.cop[i, 1, 2])
        moved = (out.shift[i, 0], out.shift[i, 1], out.shift[i, 2])
        fL, fR, moved = continuous_share(fL, f, M, N, moved, up, x.continuity[i], 2.0, cfg.contact_state)
        for c in range(3):
            out.force[i, 0, c], out.force[i, 1, c], out.shift[i, c] = fL[c], fR[c], moved[c]
        frame_moments(x, i, cfg, out, DOUBLE, tau)


@_jit
def energy_profile(x, cfg, a_out, E_out):
    """``E*(a)`` of frame 0 of ``x`` treated as double support (Figure 7c), on the candidates the
    estimate searches first (the grid and the two boundary ones, after the move of the central axis
    when none is feasible): writes ``a`` and ``E`` (``inf`` where infeasible) into ``a_out``, ``E_out``
    (G + 2,); returns whether some candidate is feasible."""
    px, py, JL, JR, tau0s, tab, c_tmp, d_tmp = _scratch(cfg, x.tau0.shape[1])
    f, tau_O, left, right, low0, low1, planted, p_axis, T, tau_ref, sx, sy = frame_geometry(x, 0, cfg, px, py)
    (A, B, o0), (C, D, o1) = left, right
    energy_rows(x.slopes[0], x.tau0[0], x.jacobian[0], cfg.G_rows, cfg.G_cols, cfg.G_joints, JL, JR, tau0s)
    dd, L, _, moved, projected, feasible = ddcs_table(f, p_axis, T, A, B, C, D, o0, o1, JL, JR, tau0s, cfg.unit_grid,
                                                      cfg.project, cfg.shrink, sx, sy, cfg.e1, cfg.e2, tab)
    for i in range(tab.a.shape[0]):
        a_out[i] = tab.a[i]
        E_out[i] = energy_minimum(tab.c[i], tab.delta[i], cfg.weights)[1] if tab.ok[i] else math.inf
    return feasible


@_jit
def weight_search(x, cfg, W, measured, sq):
    """§7: the loads of every frame of ``x`` (double-support frames) under each weight set ``W[s]``
    (S × nsel), by the estimate's own search (the same grid table, refinement and move of the
    central axis), against the measured forces ``measured`` (n, 2, 3): adds
    ``|F_L − F̂_L|² + |F_R − F̂_R|²`` to ``sq[s]``. The grid table is weight-independent and made
    once per frame. Returns the number of frames solved (the others are skipped)."""
    px, py, JL, JR, tau0s, tab, c_tmp, d_tmp = _scratch(cfg, x.tau0.shape[1])
    used = 0
    for i in range(x.wrench.shape[0]):
        f, tau_O, left, right, low0, low1, planted, p_axis, T, tau_ref, sx, sy = frame_geometry(x, i, cfg, px, py)
        (A, B, o0), (C, D, o1) = left, right
        energy_rows(x.slopes[i], x.tau0[i], x.jacobian[i], cfg.G_rows, cfg.G_cols, cfg.G_joints, JL, JR, tau0s)
        dd, L, _, moved, projected, feasible = ddcs_table(f, p_axis, T, A, B, C, D, o0, o1, JL, JR, tau0s,
                                                          cfg.unit_grid, cfg.project, cfg.shrink, sx, sy, cfg.e1,
                                                          cfg.e2, tab)
        if not feasible:
            continue
        for s in range(W.shape[0]):
            solved, a, k, E, sa, cL, d = search(tab, dd, L, f, A, C, o0, o1, JL, JR, tau0s, W[s], cfg.unit_refine,
                                                cfg.rounds, c_tmp, d_tmp)
            fL, fR = _add(cL, _scale(k, d)), _sub(_sub(f, cL), _scale(k, d))
            err = 0.0
            for c in range(3):
                err += (fL[c] - measured[i, 0, c]) ** 2 + (fR[c] - measured[i, 1, c]) ** 2
            sq[s] += err
        used += 1
    return used


@_jit
def hull_distances(px, py, n, sx, sy, out):
    """Distance of the 2-D points ``(sx[i], sy[i])`` outside the convex hull of the first ``n[i]``
    points of ``(px[i], py[i])`` (0 inside, NaN for a non-finite point): the support rule's
    :func:`polygon` and :func:`hull_distance`, over frames (the plausibility flags)."""
    for i in range(sx.shape[0]):
        if not (math.isfinite(sx[i]) and math.isfinite(sy[i])):
            out[i] = math.nan
            continue
        hx, hy, m = polygon(px[i], py[i], n[i])
        out[i] = hull_distance(hx, hy, m, sx[i], sy[i])
