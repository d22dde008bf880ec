"""The minimum-energy choice of ``(a, k)`` in double support (docs/method.md §5), compiled (Numba).

With the left foot carrying ``f_L = c_L + k d`` at ``M`` and the right ``f − f_L`` at ``N`` (the
DDCS of candidate ``a``, :mod:`cfmest.method.ddcs`), the selected joint torques are affine in
``k`` (eq. 10)::

    τ(a, k) = G (τ0 − J_Mᵀ f_L − J_Nᵀ f_R) = c(a) + k δ(a)

(``G`` the energy's selection, :func:`energy_rows`), so the weighted energy
``E = Σ_j w_j τ_j² = e0 k² + e1 k + e2`` has its minimum over ``k`` in closed form (eq. 11,
:func:`energy_minimum`): ``k* = −e1 / 2 e0``, ``E* = e2 − e1² / 4 e0``. ``E*(a)`` is minimised over
a uniform grid of ``a`` on the left sole segment plus the two candidates where ``N`` reaches an end
of the right segment (:func:`grid_table`, weight-independent, so that calibration reuses it under
many weight sets), then refined inside the best cell (:func:`search`). A frame with no feasible
candidate may have its central axis moved into the soles' quadrilateral (:func:`ddcs_table`).

The NumPy statement of the same equations is the tests' oracle (``tests/reference/energy.py``).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from .ddcs import boundary_candidate, ddcs_candidate, ddcs_frame, nearest_inside
from .support import polygon
from .vec3 import add, cross, dot, jit, row, scale, sub

#: both feet of a frame (3-tuples): the sole segments ``A → B`` (left) and ``C → D`` (right) on the
#: ground, and the foot joints' origins ``oL``, ``oR``
Feet = namedtuple("Feet", ("A", "B", "C", "D", "oL", "oR"))
#: the energy's selection of joint torques, ``G[row, col] = slopes[joint]`` (1 where ``joint < 0``),
#: as three index arrays of its non-zero entries
Selection = namedtuple("Selection", ("rows", "cols", "joints"))
#: one frame's energy rows: ``JL, JR = G J_footᵀ`` (nsel, 6) of each foot's world-aligned joint
#: Jacobian at its joint origin, and ``tau0s = G τ0`` (nsel,)
EnergyRows = namedtuple("EnergyRows", ("JL", "JR", "tau0s"))
#: how the candidates are searched: the grid on [0, 1] (G,), the refinement grid on [−1, 1] (R,), the
#: refinement rounds, whether to move the central axis of frames with no feasible candidate and how
#: far inside the soles' quadrilateral (m)
Search = namedtuple("Search", ("unit_grid", "unit_refine", "rounds", "project", "shrink"))
#: the DDCS and torque terms of one frame's grid candidates (the uniform grid on the left sole
#: segment, then the two boundary candidates), weight-independent: :func:`grid_table`
GridTable = namedtuple("GridTable", ("a", "ok", "s", "cL", "d", "c", "delta"))
#: the search's optimum: ``solved`` (False when no candidate is feasible), ``a``, ``k``, ``E`` and the
#: optimum's DDCS (``s``, ``c_L``, ``d``)
Minimum = namedtuple("Minimum", ("solved", "a", "k", "E", "s", "cL", "d"))
#: the table a frame was searched on: its DDCS frame (the axis point it was made with: ``dd.p``), the
#: move of the central axis (zero unless projected and feasible), whether the frame counts as projected,
#: and whether some candidate is feasible
Table = namedtuple("Table", ("dd", "moved", "projected", "feasible"))


@jit
def energy_rows(slopes, tau0, jacobian, selection, rows):
    """One frame's :data:`EnergyRows` into ``rows``: ``JL, JR = G J_footᵀ`` and ``tau0s = G τ0``, from
    its coordinate-map slopes, RNEA ``tau0`` (nv,) and foot Jacobians ``jacobian`` (2, 6, nv)."""
    JL, JR, tau0s = rows
    G_rows, G_cols, G_joints = selection
    JL[:, :], JR[:, :], tau0s[:] = 0.0, 0.0, 0.0
    for e in range(G_rows.shape[0]):
        r, col, jn = G_rows[e], G_cols[e], G_joints[e]
        g = slopes[jn] if jn >= 0 else 1.0
        tau0s[r] += g * tau0[col]
        for x in range(6):
            JL[r, x] += g * jacobian[0, x, col]
            JR[r, x] += g * jacobian[1, x, col]


@jit
def torque_terms(a, s, cL, d, dd, feet, rows, c_out, delta_out):
    """The selected joint torques of candidate ``a`` (its DDCS ``s, c_L, d`` in the frame ``dd``) as
    ``τ(k) = c + k δ`` (eq. 10): writes ``c_j`` and ``δ_j`` into ``c_out`` and ``delta_out``.

    The left foot carries ``c_L + k d`` at ``M = A + a u``, the right ``f − c_L − k d`` at
    ``N = C + s w``; a force ``F`` at ``P`` gives ``JL @ (F, (P − o) × F)`` (:data:`EnergyRows`).
    """
    JL, JR, tau0s = rows
    cR = sub(dd.f, cL)
    rM = sub(add(feet.A, scale(a, dd.u)), feet.oL)
    rN = sub(add(feet.C, scale(s, dd.w)), feet.oR)
    mL, mR = cross(rM, cL), cross(rN, cR)
    dL, dR = cross(rM, d), cross(rN, d)
    for j in range(tau0s.shape[0]):
        l0, l1, l2, l3, l4, l5 = JL[j, 0], JL[j, 1], JL[j, 2], JL[j, 3], JL[j, 4], JL[j, 5]
        r0, r1, r2, r3, r4, r5 = JR[j, 0], JR[j, 1], JR[j, 2], JR[j, 3], JR[j, 4], JR[j, 5]
        c_out[j] = (tau0s[j] - (l0 * cL[0] + l1 * cL[1] + l2 * cL[2] + l3 * mL[0] + l4 * mL[1] + l5 * mL[2])
                    - (r0 * cR[0] + r1 * cR[1] + r2 * cR[2] + r3 * mR[0] + r4 * mR[1] + r5 * mR[2]))
        delta_out[j] = ((r0 * d[0] + r1 * d[1] + r2 * d[2] + r3 * dR[0] + r4 * dR[1] + r5 * dR[2])
                        - (l0 * d[0] + l1 * d[1] + l2 * d[2] + l3 * dL[0] + l4 * dL[1] + l5 * dL[2]))


@jit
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


@jit
def new_table(n_grid, nsel):
    """An empty :data:`GridTable` for ``n_grid`` uniform candidates and ``nsel`` energy rows."""
    n = n_grid + 2
    return GridTable(np.empty(n), np.zeros(n, np.bool_), np.empty(n), np.empty((n, 3)), np.empty((n, 3)),
                     np.empty((n, nsel)), np.empty((n, nsel)))


@jit
def grid_table(dd, feet, rows, unit_grid, tab):
    """Fill ``tab`` with the DDCS (eqs. 5–9) and the torque terms (eq. 10) of every grid candidate;
    returns the number of feasible ones (NaN boundary candidates, off the segment, are never feasible)."""
    ng = unit_grid.shape[0]
    L = dd.L
    for i in range(ng):
        tab.a[i] = unit_grid[i] * L
    tab.a[ng] = boundary_candidate(dd.f, dd.p, feet.A, feet.B, feet.C, L)
    tab.a[ng + 1] = boundary_candidate(dd.f, dd.p, feet.A, feet.B, feet.D, L)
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
            torque_terms(a, s, cL, d, dd, feet, rows, tab.c[i], tab.delta[i])
            feasible += 1
    return feasible


@jit
def ddcs_table(f, axis, feet, rows, grids, ground, tab):
    """§4 for one frame of total force ``f`` and central axis ``axis``
    (:data:`cfmest.method.central_axis.Axis`): the grid table (:func:`grid_table`); when no candidate
    is feasible and ``grids.project``, again with the central axis moved parallel to itself, its
    subpoint to the nearest point of the soles' quadrilateral ``grids.shrink`` inside (the least
    change of the moment that makes the DDCS feasible). Returns a :data:`Table`."""
    A, B, C, D = feet.A, feet.B, feet.C, feet.D
    e1, e2 = ground.e1, ground.e2
    dd = ddcs_frame(f, axis.p, axis.T, A, B, C, D)
    zero = (0.0, 0.0, 0.0)
    n_ok = grid_table(dd, feet, rows, grids.unit_grid, tab)
    if n_ok > 0 or not grids.project:
        return Table(dd, zero, n_ok == 0, n_ok > 0)
    qx, qy = np.empty(4), np.empty(4)
    for c, P in enumerate((A, B, C, D)):
        qx[c], qy[c] = dot(P, e1), dot(P, e2)
    nx, ny = nearest_inside(polygon(qx, qy, np.int64(4)), axis.sx, axis.sy, grids.shrink)  # int64: polygon's one signature
    moved = add(scale(nx - axis.sx, e1), scale(ny - axis.sy, e2))
    dd = ddcs_frame(f, add(axis.p, moved), axis.T, A, B, C, D)
    n_ok = grid_table(dd, feet, rows, grids.unit_grid, tab)
    return Table(dd, (moved if n_ok > 0 else zero), True, n_ok > 0)


@jit
def search(tab, dd, feet, rows, weights, grids, c_tmp, d_tmp):
    """§5: the lowest ``E*`` over the grid table ``tab`` of the frame ``dd`` (ties: the first, as
    ``np.argmin``), refined ``grids.rounds`` times in the best cell by ``grids.unit_refine`` (each
    round shrinks the cell by ``(R − 1)/2``; the best so far is not a candidate of the next round);
    ``c_tmp``, ``d_tmp`` (nsel,) are scratch. Returns the :data:`Minimum`."""
    zero = (0.0, 0.0, 0.0)
    best_E, best_a, best_k, best_s, best_cL, best_d = math.inf, math.nan, math.nan, math.nan, zero, zero
    for i in range(tab.a.shape[0]):
        if tab.ok[i]:
            k, E = energy_minimum(tab.c[i], tab.delta[i], weights)
            if E < best_E:
                best_E, best_a, best_k, best_s = E, tab.a[i], k, tab.s[i]
                best_cL, best_d = row(tab.cL, i), row(tab.d, i)
    if not best_E < math.inf:
        return Minimum(False, math.nan, math.nan, math.nan, math.nan, zero, zero)
    L = dd.L
    unit_refine = grids.unit_refine
    nr = unit_refine.shape[0]
    da = L / (tab.a.shape[0] - 3)  # the uniform grid's step
    for _ in range(grids.rounds):
        centre = best_a
        r_E, r_a, r_k, r_s, r_cL, r_d = math.inf, math.nan, math.nan, math.nan, zero, zero
        for j in range(nr):
            a = min(max(centre + unit_refine[j] * da, 0.0), L)
            if a == centre:
                continue
            ok, s, cL, d = ddcs_candidate(a, dd)
            if ok:
                torque_terms(a, s, cL, d, dd, feet, rows, c_tmp, d_tmp)
                k, E = energy_minimum(c_tmp, d_tmp, weights)
                if E < r_E:
                    r_E, r_a, r_k, r_s, r_cL, r_d = E, a, k, s, cL, d
        if r_E < best_E:
            best_E, best_a, best_k, best_s, best_cL, best_d = r_E, r_a, r_k, r_s, r_cL, r_d
        da = da * (2.0 / (nr - 1))
    return Minimum(True, best_a, best_k, best_E, best_s, best_cL, best_d)
