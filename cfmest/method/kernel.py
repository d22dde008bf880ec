"""The estimator's per-frame core, compiled (Numba): §2–6 of docs/method.md for a stack of frames.

:meth:`cfmest.method.estimator.Estimator.step` (a stack of one frame) and
:meth:`~cfmest.estimator.Estimator.estimate` (all frames of a motion) make the
Pinocchio calls and then run :func:`solve_frames` on what they return, so both
entry points share one implementation of everything after the dynamics:

* the feet (sole points in the world, the lowest point and its velocity), the
  *planted together* test and the support rule (§3, :mod:`cfmest.method.support`);
* the central axis, pitch moment and subpoint (§2, :mod:`cfmest.method.central_axis`);
* single support: the whole wrench at the foot's centre of pressure (eq. 4);
* double support: the DDCS of each candidate ``a`` (eqs. 5–9,
  :mod:`cfmest.method.ddcs`), the closed-form ``k*`` and ``E*(a)`` (eqs. 10–11,
  :mod:`cfmest.method.energy`) on the grid plus the two boundary candidates, the
  refinement rounds in the best cell, and the move of the central axis into the
  soles' quadrilateral for frames with no feasible candidate;
* the residual moment and the joint moments with the estimated loads (§6).

The NumPy modules named above state the same equations vectorised over
candidates and frames; they are the reference the tests hold this kernel to
(``tests/test_kernel.py``) and what the analysis tools (calibration, the energy
profile, the distributor comparison) use. Here every quantity is a scalar or a
3-tuple inside one compiled loop, because the per-frame work is a few thousand
flops: as NumPy calls it costs ~100× more in call overhead than in arithmetic
(docs/performance.md).

Arithmetic is IEEE double (``error_model="numpy"``: division by zero gives
±inf/NaN as in NumPy, no ``fastmath``). The first call compiles the kernel
(~10–20 s); the result is cached on disk next to this file (or in the user's
cache directory) and reused by later processes.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy", nogil=True)

#: support states, as :class:`cfmest.method.support.Support`
FLIGHT, LEFT, RIGHT, DOUBLE, INVALID = 0, 1, 2, 3, -1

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
def _distance(hx, hy, m, sx, sy):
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
def _polygon(px, py, n):
    """Hull vertices ``(hx, hy, m)`` of ``n`` points."""
    idx = np.empty(2 * n + 2, np.int64)
    m = _hull(px, py, n, idx)
    hx, hy = np.empty(max(m, 1)), np.empty(max(m, 1))
    for i in range(m):
        hx[i], hy[i] = px[idx[i]], py[idx[i]]
    return hx, hy, m


@_jit
def _nearest_inside(hx, hy, m, sx, sy, shrink):
    """Nearest point of a convex polygon to ``(sx, sy)``, moved ``shrink`` towards the vertices' mean
    when outside (:func:`cfmest.method.ddcs.nearest_in_convex`)."""
    if m >= 3 and _distance(hx, hy, m, sx, sy) == 0.0:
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
def _ddcs(a, dd):
    """The DDCS of candidate ``a`` (eqs. 5–9, :class:`cfmest.method.ddcs.DDCSFrame`): ``(feasible, s, c_L, d)``.

    ``dd`` is the candidate-independent part of the frame (:func:`_ddcs_frame`).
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
def _ddcs_frame(f, p, T, A, B, C, D):
    """Candidate-independent DDCS terms: with ``M = A + a u``, ``n = (M − p) × f = n0 + a n1``."""
    AB = _sub(B, A)
    L = math.sqrt(_dot(AB, AB))
    u = _scale(1.0 / L, AB)
    w = _sub(D, C)
    n0, n1 = _cross(_sub(A, p), f), _cross(u, f)
    pC = _sub(p, C)
    return (f, T, u, w, _sub(C, A), n0, n1, _dot(n0, w), _dot(n1, w), _dot(n0, pC), _dot(n1, pC), _dot(f, T)), L


@_jit
def _boundary(f, p, A, B, P, L):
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


@_jit
def _energy(a, s, cL, d, f, A, u, C, w, oL, oR, JL, JR, tau0s, weights):
    """``(k*, E*)`` of one candidate (eqs. 10–11, :class:`cfmest.method.energy.EnergyFrame`).

    ``JL``, ``JR``: (nsel, 6) ``G J_footᵀ`` of each foot (its world-aligned joint Jacobian at the
    joint origin ``o``), so that a force ``F`` at ``P`` gives ``JL @ (F, (P − o) × F)``.
    """
    cR = _sub(f, cL)
    rM = _sub(_add(A, _scale(a, u)), oL)
    rN = _sub(_add(C, _scale(s, w)), oR)
    mL, mR = _cross(rM, cL), _cross(rN, cR)
    dL, dR = _cross(rM, d), _cross(rN, d)
    e0 = e1 = e2 = 0.0
    for j in range(tau0s.shape[0]):
        l0, l1, l2, l3, l4, l5 = JL[j, 0], JL[j, 1], JL[j, 2], JL[j, 3], JL[j, 4], JL[j, 5]
        r0, r1, r2, r3, r4, r5 = JR[j, 0], JR[j, 1], JR[j, 2], JR[j, 3], JR[j, 4], JR[j, 5]
        c = (tau0s[j] - (l0 * cL[0] + l1 * cL[1] + l2 * cL[2] + l3 * mL[0] + l4 * mL[1] + l5 * mL[2])
             - (r0 * cR[0] + r1 * cR[1] + r2 * cR[2] + r3 * mR[0] + r4 * mR[1] + r5 * mR[2]))
        delta = ((r0 * d[0] + r1 * d[1] + r2 * d[2] + r3 * dR[0] + r4 * dR[1] + r5 * dR[2])
                 - (l0 * d[0] + l1 * d[1] + l2 * d[2] + l3 * dL[0] + l4 * dL[1] + l5 * dL[2]))
        wj = weights[j]
        e0 += wj * delta * delta
        e1 += wj * delta * c
        e2 += wj * c * c
    e1 *= 2.0
    if e0 <= 1e-12 * max(abs(e2), 1.0):  # k has no effect
        k = 0.5
    else:
        k = -e1 / (2.0 * e0)
    return k, e0 * k * k + e1 * k + e2


# ---------------------------------------------------------------------------- the double-support search


@_jit
def _best(candidates, n, dd, f, A, C, oL, oR, JL, JR, tau0s, weights):
    """The lowest ``E*`` among the first ``n`` candidate ``a`` (NaN ones skipped; ties go to the
    first, as ``np.argmin``): ``(E, a, k, s, c_L, d)``, ``E = inf`` when none is feasible."""
    u, w = dd[2], dd[3]
    zero = (0.0, 0.0, 0.0)
    best_E, best_a, best_k, best_s, best_cL, best_d = math.inf, math.nan, math.nan, math.nan, zero, zero
    for i in range(n):
        a = candidates[i]
        if not math.isfinite(a):
            continue
        ok, s, cL, d = _ddcs(a, dd)
        if ok:
            k, E = _energy(a, s, cL, d, f, A, u, C, w, oL, oR, JL, JR, tau0s, weights)
            if E < best_E:
                best_E, best_a, best_k, best_s, best_cL, best_d = E, a, k, s, cL, d
    return best_E, best_a, best_k, best_s, best_cL, best_d


@_jit
def _search(f, p, T, A, B, C, D, oL, oR, JL, JR, tau0s, weights, unit_grid, unit_refine, rounds):
    """Minimum of ``E*(a)`` over the grid on the left sole segment plus the two boundary candidates,
    refined ``rounds`` times in the best cell (§5).

    Returns:
        ``(solved, a, k, E, s, c_L, d)`` at the optimum.
    """
    dd, L = _ddcs_frame(f, p, T, A, B, C, D)
    ng, nr = unit_grid.shape[0], unit_refine.shape[0]
    candidates = np.empty(max(ng + 2, nr))
    for i in range(ng):
        candidates[i] = unit_grid[i] * L
    candidates[ng] = _boundary(f, p, A, B, C, L)
    candidates[ng + 1] = _boundary(f, p, A, B, D, L)
    best = _best(candidates, ng + 2, dd, f, A, C, oL, oR, JL, JR, tau0s, weights)
    if not best[0] < math.inf:
        zero = (0.0, 0.0, 0.0)
        return False, math.nan, math.nan, math.nan, math.nan, zero, zero
    da = L / (ng - 1)
    for _ in range(rounds):  # the best so far is not a candidate of the next round
        centre = best[1]
        for j in range(nr):
            a = min(max(centre + unit_refine[j] * da, 0.0), L)
            candidates[j] = a if a != centre else math.nan
        better = _best(candidates, nr, dd, f, A, C, oL, oR, JL, JR, tau0s, weights)
        if better[0] < best[0]:
            best = better
        da = da * (2.0 / (nr - 1))
    E, a, k, s, cL, d = best
    return True, a, k, E, s, cL, d


# ---------------------------------------------------------------------------- one foot carries the wrench


@_jit
def _wrench_at_cop(f, tau_O, O, up, h):
    """Force ``f`` at its centre of pressure plus a free moment about ``u`` (eq. 4,
    :func:`cfmest.method.central_axis.wrench_at_cop`); ``tau_O`` is the moment about ``O``."""
    q = _project(O, up, h)
    t = _sub(tau_O, _cross(_sub(q, O), f))
    fu = _dot(f, up)
    p = _add(q, _scale(1.0 / fu, _cross(up, t)))
    m = _dot(_sub(t, _cross(_sub(p, q), f)), up)
    return p, _scale(m, up)


# ---------------------------------------------------------------------------- frames

@_jit
def _foot(H, J, v, local, n_local, up, h, e1, e2, max_height, px, py):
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
def _axis(f, tau_O, ref, up, h, e1, e2):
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
def _support_state(fz, flight, planted, low0, low1, px, py, nsole, sx, sy):
    """The support rule (§3, :func:`cfmest.method.support.classify`); ``px, py`` (2, K): sole points in
    ground-plane coordinates, ``nsole`` used per foot."""
    if not math.isfinite(fz):
        return INVALID
    if fz < flight:
        return FLIGHT
    if planted:
        return DOUBLE
    if low0 != low1:  # one foot within the contact height: it carries the load
        return LEFT if low0 else RIGHT
    hx, hy, m = _polygon(px[0], py[0], nsole[0])
    dl = _distance(hx, hy, m, sx, sy)
    hx, hy, m = _polygon(px[1], py[1], nsole[1])
    dr = _distance(hx, hy, m, sx, sy)
    if dl == 0.0 and dr == 0.0:
        return DOUBLE
    return RIGHT if dr < dl else LEFT  # a tie goes to the left


@_jit
def _energy_rows(slopes, tau0, jacobian, G_rows, G_cols, G_joints, JL, JR, tau0s):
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
def _double_support(f, p_axis, T, A, B, C, D, o0, o1, JL, JR, tau0s, weights, unit_grid, unit_refine, rounds,
                    project, shrink, sx, sy, e1, e2):
    """The DDCS search of one frame (§4–5); when no candidate is feasible and ``project``, again with
    the central axis moved parallel to itself, its subpoint to the nearest point of the soles'
    quadrilateral ``shrink`` inside.

    Returns:
        ``(solved, a, k, E, s, c_L, d, shift, projected)``.
    """
    solved, a, k, E, s, cL, d = _search(f, p_axis, T, A, B, C, D, o0, o1, JL, JR, tau0s, weights,
                                        unit_grid, unit_refine, rounds)
    moved = (0.0, 0.0, 0.0)
    if solved or not project:
        return solved, a, k, E, s, cL, d, moved, not solved
    qx, qy = np.empty(4), np.empty(4)
    for c, P in enumerate((A, B, C, D)):
        qx[c], qy[c] = _dot(P, e1), _dot(P, e2)
    hx, hy, m = _polygon(qx, qy, 4)
    nx, ny = _nearest_inside(hx, hy, m, sx, sy, shrink)
    moved = _add(_scale(nx - sx, e1), _scale(ny - sy, e2))
    solved, a, k, E, s, cL, d = _search(f, _add(p_axis, moved), T, A, B, C, D, o0, o1, JL, JR, tau0s, weights,
                                        unit_grid, unit_refine, rounds)
    return solved, a, k, E, s, cL, d, (moved if solved else (0.0, 0.0, 0.0)), True


@_jit
def _nearer_foot(px, py, nsole, sx, sy):
    """The foot whose sole polygon's vertex mean is nearer the subpoint (a tie or NaN: the left, as
    ``np.argmin``)."""
    near, side_near = math.inf, 0
    for side in range(2):
        hx, hy, m = _polygon(px[side], py[side], nsole[side])
        cx, cy = hx[:m].mean() - sx, hy[:m].mean() - sy
        dc = math.sqrt(cx * cx + cy * cy)
        if dc < near or side == 0:
            near, side_near = dc, side
    return side_near


@_jit
def solve_frames(wrench, placement, jacobian, velocity, tau0, slopes,
                 local, n_local, geometry, thresholds, options, weights, G_rows, G_cols, G_joints,
                 source, unit_grid, unit_refine,
                 state, force, cop, free, a_opt, k_opt, E_opt, projected, shift, residual, total_force, total_moment,
                 joint_moments):
    """Support state, foot loads, residual and joint moments of ``n`` frames (§2–6).

    Args:
        wrench: (n, 6) total ground wrench ``(f, τ_O)`` about the world origin (eq. 1).
        placement: (n, 2, 4, 4) world placements of the left and right foot joints.
        jacobian: (n, 2, 6, nv) their world-aligned joint Jacobians (linear rows first).
        velocity: (n, nv) Pinocchio ``v``.
        tau0: (n, nv) RNEA without ground loads.
        slopes: (n, nq) coordinate-map slopes ``f_j'(c)`` (converted models; (n, 0) otherwise).
        local: (2, 2 + K, 3) heel, toe and sole points of each foot in its joint's frame.
        n_local: (2,) number of rows of ``local`` used by each foot.
        geometry: ``(u0, u1, u2, h, e1…, e2…)``: up axis, ground height, ground-plane basis.
        thresholds: ``(flight force, max contact height, max relative speed, shrink)``.
        options: ``(refine rounds, project infeasible, joint moments)``.
        weights: (nsel,) energy weights; ``G_rows``, ``G_cols``, ``G_joints``: the energy's selection
            ``G[row, col] = slopes[joint]`` (1 where ``joint < 0``).
        source: (nq,) coordinate of each joint (joint moments ``τ_c = Φ'ᵀ τ``), empty: ``τ`` itself.
        unit_grid: (G,) grid on [0, 1]; unit_refine: (R,) refinement grid on [−1, 1].

    Outputs (written in place, one row per frame): ``state``; ``force``, ``cop``, ``free``
    (n, 2, 3); ``a_opt``, ``k_opt``, ``E_opt`` (n,) the double-support optimum; ``projected``;
    ``shift``, ``residual``, ``total_force``, ``total_moment`` (n, 3); ``joint_moments`` (n, nc).
    A frame whose outputs are not all finite is ``INVALID`` with zero loads.
    """
    n = wrench.shape[0]
    up = (geometry[0], geometry[1], geometry[2])
    h = geometry[3]
    e1 = (geometry[4], geometry[5], geometry[6])
    e2 = (geometry[7], geometry[8], geometry[9])
    flight, max_height, max_speed, shrink = thresholds[0], thresholds[1], thresholds[2], thresholds[3]
    rounds, project, want_jm = options[0], options[1] != 0, options[2] != 0
    nsel, nv = weights.shape[0], tau0.shape[1]
    K = local.shape[1] - 2
    px, py = np.empty((2, K)), np.empty((2, K))
    JL, JR = np.empty((nsel, 6)), np.empty((nsel, 6))
    tau0s = np.empty(nsel)
    tau = np.empty(nv)
    nsole = (n_local[0] - 2, n_local[1] - 2)
    for i in range(n):
        f = (wrench[i, 0], wrench[i, 1], wrench[i, 2])
        tau_O = (wrench[i, 3], wrench[i, 4], wrench[i, 5])
        # ---- the feet, planted together or not, the central axis and the support state (§2–3)
        heel0, toe0, o0, low0, vel0 = _foot(placement[i, 0], jacobian[i, 0], velocity[i], local[0], n_local[0],
                                           up, h, e1, e2, max_height, px[0], py[0])
        heel1, toe1, o1, low1, vel1 = _foot(placement[i, 1], jacobian[i, 1], velocity[i], local[1], n_local[1],
                                           up, h, e1, e2, max_height, px[1], py[1])
        rel = _sub(vel0, vel1)
        rel = _sub(rel, _scale(_dot(rel, up), up))  # horizontal relative velocity of the lowest points
        planted = low0 and low1 and math.sqrt(_dot(rel, rel)) < max_speed
        p_axis, T, tau_ref, sx, sy = _axis(f, tau_O, o0, up, h, e1, e2)  # moments about the left foot joint
        st = _support_state(_dot(f, up), flight, planted, low0, low1, px, py, nsole, sx, sy)
        # ---- loads (§4–5)
        force[i], cop[i], free[i] = 0.0, math.nan, 0.0
        a_opt[i], k_opt[i], E_opt[i] = math.nan, math.nan, math.nan
        projected[i], shift[i] = False, 0.0
        single = -1
        if st == LEFT or st == RIGHT:
            single = st - 1
        elif st == DOUBLE:
            A, B, C, D = heel0, toe0, heel1, toe1
            _energy_rows(slopes[i], tau0[i], jacobian[i], G_rows, G_cols, G_joints, JL, JR, tau0s)
            solved, a, k, E, s, cL, d, moved, projected[i] = _double_support(
                f, p_axis, T, A, B, C, D, o0, o1, JL, JR, tau0s, weights, unit_grid, unit_refine, rounds,
                project, shrink, sx, sy, e1, e2)
            if solved:
                AB = _sub(B, A)
                M = _add(A, _scale(a / math.sqrt(_dot(AB, AB)), AB))
                N = _add(C, _scale(s, _sub(D, C)))
                fL, fR = _add(cL, _scale(k, d)), _sub(_sub(f, cL), _scale(k, d))
                for x in range(3):
                    force[i, 0, x], force[i, 1, x] = fL[x], fR[x]
                    cop[i, 0, x], cop[i, 1, x] = M[x], N[x]
                    shift[i, x] = moved[x]
                a_opt[i], k_opt[i], E_opt[i] = a, k, E
            else:  # unsolved: flagged; the foot nearer the subpoint carries the wrench
                if not project:
                    st = INVALID
                single = _nearer_foot(px, py, nsole, sx, sy)
        if single >= 0:
            p_cop, m_free = _wrench_at_cop(f, tau_ref, o0, up, h)
            for x in range(3):
                force[i, single, x], cop[i, single, x], free[i, single, x] = f[x], p_cop[x], m_free[x]
        # ---- residual and joint moments (§6)
        feet_moment = (0.0, 0.0, 0.0)
        tau[:] = tau0[i]
        for side in range(2):
            F = (force[i, side, 0], force[i, side, 1], force[i, side, 2])
            if not (F[0] != 0.0 or F[1] != 0.0 or F[2] != 0.0):
                continue  # an unloaded foot: no force, no moment (its CoP is NaN)
            P = (cop[i, side, 0], cop[i, side, 1], cop[i, side, 2])
            Mf = (free[i, side, 0], free[i, side, 1], free[i, side, 2])
            feet_moment = _add(feet_moment, _add(_cross(P, F), Mf))
            if want_jm:  # τ0 − J_footᵀ (F, (P − o) × F + M_free)
                mo = _add(_cross(_sub(P, o0 if side == 0 else o1), F), Mf)
                Jm = jacobian[i, side]
                for col in range(nv):
                    tau[col] -= (F[0] * Jm[0, col] + F[1] * Jm[1, col] + F[2] * Jm[2, col]
                                 + mo[0] * Jm[3, col] + mo[1] * Jm[4, col] + mo[2] * Jm[5, col])
        res = _sub(tau_O, feet_moment)
        residual[i, 0], residual[i, 1], residual[i, 2] = res
        if want_jm:
            if source.shape[0] == 0:  # free-flyer models: generalised forces on v
                joint_moments[i] = tau
            else:  # τ_c = Φ'ᵀ τ
                joint_moments[i] = 0.0
                for j in range(source.shape[0]):
                    joint_moments[i, source[j]] += slopes[i, j] * tau[j]
        # ---- frames whose dynamics overflow: INVALID with zero loads
        finite = (np.isfinite(force[i]).all() and np.isfinite(free[i]).all() and np.isfinite(residual[i]).all()
                  and np.isfinite(shift[i]).all() and np.isfinite(wrench[i]).all()
                  and (not want_jm or np.isfinite(joint_moments[i]).all()))
        if not finite:
            st = INVALID
            force[i], cop[i], free[i] = 0.0, math.nan, 0.0
            residual[i], shift[i], projected[i] = 0.0, 0.0, False
            a_opt[i], k_opt[i], E_opt[i] = math.nan, math.nan, math.nan
            if want_jm:
                joint_moments[i] = 0.0
        for x in range(3):
            total_force[i, x] = wrench[i, x] if finite else 0.0
            total_moment[i, x] = wrench[i, 3 + x] if finite else 0.0
        state[i] = st
