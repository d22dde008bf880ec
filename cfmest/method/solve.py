"""The compiled method over frames: the per-frame inputs and outputs as named records, and the loops
that run the method's steps on them (Numba).

This is the one implementation of the method that runs. :class:`cfmest.method.estimator.Estimator`
makes the Pinocchio calls of each frame and turns them into :data:`FrameInputs`
(:func:`pinocchio_inputs`: the total ground wrench of §1, the foot joints' placements and
Jacobians, the RNEA without ground loads), holds its constant :data:`Settings`, and hands both to
:func:`solve_frames`, frame stacks of any length (``step``: one frame; ``estimate``: blocks), which
writes :data:`Outputs`. Per frame, the steps are the modules named after them:

* §2 the central axis, pitch moment and subpoint (:mod:`cfmest.method.central_axis`);
* §3 the feet in the world, *planted together* and the support rule (:mod:`cfmest.method.support`;
  mode "contact": each foot's contact region, :mod:`cfmest.method.contact`);
* §4 single support, the whole wrench at the foot's centre of pressure
  (:func:`cfmest.method.central_axis.wrench_at_cop`); double support, the DDCS of each candidate
  ``a`` (:mod:`cfmest.method.ddcs`);
* §5 the torques as ``c + k δ``, the closed-form ``k*`` and ``E*``, the grid and its refinement
  (:mod:`cfmest.method.energy`); mode "contact": continuity through double support
  (:mod:`cfmest.method.phases`);
* §6 the residual and the joint moments with the estimated loads (:mod:`cfmest.method.moments`).

:func:`phase_continuity` moves solved frames to whole-phase target shares, :func:`energy_profile`
gives ``E*(a)`` of one frame (Figure 7c) and :func:`weight_search` runs the same search under many
weight sets (§7, calibration).

Every quantity is a scalar or a 3-tuple inside one compiled loop, because the per-frame work is a
few thousand flops: as NumPy calls it costs ~100× more in call overhead than in arithmetic
(docs/performance.md). The NumPy statements of the same equations, vectorised over candidates,
live with the tests as oracles (``tests/reference``; ``tests/test_kernel.py``).

The first call compiles (~10–20 s); the result is cached on disk next to these files (or in the
user's cache directory) and reused by later processes
(:meth:`~cfmest.method.estimator.Estimator.warm_up` loads it and says how long it took).
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from .central_axis import central_axis, wrench_at_cop
from .contact import contact_feet
from .energy import (
    EnergyRows,
    Feet,
    Search,
    Selection,
    ddcs_table,
    energy_minimum,
    energy_rows,
    new_table,
    search,
)
from .moments import frame_moments
from .phases import continuous_share
from .support import (
    DOUBLE,
    INVALID,
    SINGLE_LEFT,
    SINGLE_RIGHT,
    Ground,
    contact_support,
    Soles,
    foot_in_world,
    nearer_foot,
    support_state,
)
from .vec3 import add, cross, dot, jit, norm, scale, sub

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
    "contact_options",  # (on, update rest, clearance, min_length, continuity kind, height tolerance,
                        #  CoP margin, whole sole left, whole sole right, touch speed)
    "contact_state",    # (2,) the previous frame's left share and DDCS share (updated in place)
))

#: per-frame outputs, written in place (the fields of :class:`cfmest.method.estimator.Estimate`)
Outputs = namedtuple("Outputs", ("state", "force", "cop", "free_moment", "a", "k", "energy", "projected", "shift",
                                 "residual", "total_force", "total_moment", "joint_moments"))

#: one frame's geometry (:func:`frame_geometry`): its total force ``f`` and moment ``tau_O`` about the
#: world origin, both feet (:data:`cfmest.method.support.Foot`), whether each is ``low`` (within the
#: contact height) and both are ``planted`` together, and the central axis about the left foot joint
#: (:data:`cfmest.method.central_axis.Axis`)
Geometry = namedtuple("Geometry", ("f", "tau_O", "left", "right", "low", "planted", "axis"))
#: what the frame loops allocate once: the sole points' ground-plane coordinates (2, K) each, the
#: energy rows, the grid table and two (nsel,) rows for the refinement
Scratch = namedtuple("Scratch", ("px", "py", "rows", "table", "c", "d"))


# ---------------------------------------------------------------------------- §1 from Pinocchio's results

@jit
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
            f = add(f, Rf)
            tau = add(tau, add(Rt, cross((H[0, 3], H[1, 3], H[2, 3]), Rf)))
        for c in range(3):
            wrench[i, c], wrench[i, 3 + c] = f[c], tau[c]
        J = joint_jacobians[i]
        for s in range(2):
            o = (placement[i, s, 0, 3], placement[i, s, 1, 3], placement[i, s, 2, 3])
            out = jacobian[i, s]
            for col in range(nv):
                if columns[s, col]:
                    w = (J[3, col], J[4, col], J[5, col])
                    lin = add((J[0, col], J[1, col], J[2, col]), cross(w, o))
                    for c in range(3):
                        out[c, col], out[3 + c, col] = lin[c], w[c]
                else:
                    for c in range(6):
                        out[c, col] = 0.0


# ---------------------------------------------------------------------------- the records of the steps

@jit
def ground_of(cfg):
    """The ground plane of the settings, a :data:`cfmest.method.support.Ground`."""
    return Ground(cfg.up, cfg.h, cfg.e1, cfg.e2)


@jit
def search_of(cfg):
    """How the settings search, a :data:`cfmest.method.energy.Search`."""
    return Search(cfg.unit_grid, cfg.unit_refine, cfg.rounds, cfg.project, cfg.shrink)


@jit
def selection_of(cfg):
    """The energy's selection of the settings, a :data:`cfmest.method.energy.Selection`."""
    return Selection(cfg.G_rows, cfg.G_cols, cfg.G_joints)


@jit
def scratch(cfg):
    """The frame loops' :data:`Scratch` for these settings."""
    K = cfg.local.shape[1] - 2
    nsel = cfg.weights.shape[0]
    return Scratch(np.empty((2, K)), np.empty((2, K)),
                   EnergyRows(np.empty((nsel, 6)), np.empty((nsel, 6)), np.empty(nsel)),
                   new_table(cfg.unit_grid.shape[0], nsel), np.empty(nsel), np.empty(nsel))


@jit
def frame_geometry(x, i, cfg, ground, px, py):
    """§1–2 of frame ``i``: its wrench, both feet in the world, *planted together*, and the central
    axis with the moment about the left foot joint (a :data:`Geometry`); the sole points'
    ground-plane coordinates go to ``px, py`` (2, K)."""
    f = (x.wrench[i, 0], x.wrench[i, 1], x.wrench[i, 2])
    tau_O = (x.wrench[i, 3], x.wrench[i, 4], x.wrench[i, 5])
    up = ground.up
    left, low0, vel0 = foot_in_world(x.placement[i, 0], x.jacobian[i, 0], x.velocity[i], cfg.local[0],
                                     cfg.n_local[0], ground, cfg.max_height, px[0], py[0])
    right, low1, vel1 = foot_in_world(x.placement[i, 1], x.jacobian[i, 1], x.velocity[i], cfg.local[1],
                                      cfg.n_local[1], ground, cfg.max_height, px[1], py[1])
    rel = sub(vel0, vel1)
    rel = sub(rel, scale(dot(rel, up), up))  # horizontal relative velocity of the lowest points
    planted = low0 and low1 and norm(rel) < cfg.max_speed
    axis = central_axis(f, tau_O, left.origin, up, ground.h, ground.e1, ground.e2)  # about the left foot joint
    return Geometry(f, tau_O, left, right, (low0, low1), planted, axis)


@jit
def _feet_record(g):
    """The :data:`cfmest.method.energy.Feet` of a :data:`Geometry`."""
    return Feet(g.left.heel, g.left.toe, g.right.heel, g.right.toe, g.left.origin, g.right.origin)


# ---------------------------------------------------------------------------- the frame loops

@jit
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
    ground, grids, selection = ground_of(cfg), search_of(cfg), selection_of(cfg)
    up, h = cfg.up, cfg.h
    sc = scratch(cfg)
    soles = Soles(sc.px, sc.py, (cfg.n_local[0] - 2, cfg.n_local[1] - 2))
    tau = np.empty(nv)
    force, cop, free, shift = out.force, out.cop, out.free_moment, out.shift
    contact = cfg.contact_options[0] != 0.0
    for i in range(n):
        # ---- §1–3: the feet, the central axis and the support state
        g = frame_geometry(x, i, cfg, ground, sc.px, sc.py)
        f, axis, o0 = g.f, g.axis, g.left.origin
        feet, planted, offset0 = _feet_record(g), g.planted, 0.0
        if contact:  # ---- mode "contact" (§8): soles shortened to their part on the ground
            A, B, C, D, speed, low, level, touch, offset0 = contact_feet(
                x.placement[i], x.jacobian[i], x.velocity[i], cfg.local, cfg.n_local, cfg.contact_rest,
                cfg.contact_options[1:], up, h, cfg.max_speed, cfg.max_height)
            feet = Feet(A, B, C, D, feet.oL, feet.oR)
            st = contact_support(dot(f, up), cfg.flight, speed, (cfg.max_speed, cfg.contact_options[9]), low, level,
                                 touch, soles, axis.sx, axis.sy, cfg.contact_options[6])
        else:
            st = support_state(dot(f, up), cfg.flight, planted, g.low, soles, axis.sx, axis.sy)
        # ---- §4–5: the loads
        force[i], cop[i], free[i] = 0.0, math.nan, 0.0
        out.a[i], out.k[i], out.energy[i] = math.nan, math.nan, math.nan
        out.projected[i], shift[i] = False, 0.0
        single = -1
        if st == SINGLE_LEFT or st == SINGLE_RIGHT:
            single = st - 1
        elif st == DOUBLE:
            energy_rows(x.slopes[i], x.tau0[i], x.jacobian[i], selection, sc.rows)
            table = ddcs_table(f, axis, feet, sc.rows, grids, ground, sc.table)
            best = search(sc.table, table.dd, feet, sc.rows, cfg.weights, grids, sc.c, sc.d)
            moved = table.moved
            out.projected[i] = table.projected
            if best.solved:
                a, k, cL, d = best.a, best.k, best.cL, best.d
                A, B, C, D = feet.A, feet.B, feet.C, feet.D
                AB = sub(B, A)
                M = add(A, scale(a / norm(AB), AB))
                N = add(C, scale(best.s, sub(D, C)))
                fL, fR = add(cL, scale(k, d)), sub(sub(f, cL), scale(k, d))
                if contact and cfg.contact_options[4] != 0.0:  # continuity (§9, cfmest.method.phases)
                    fL, fR, moved = continuous_share(fL, f, M, N, moved, up, x.continuity[i], cfg.contact_options[4],
                                                     cfg.contact_state)
                for c in range(3):
                    force[i, 0, c], force[i, 1, c] = fL[c], fR[c]
                    cop[i, 0, c], cop[i, 1, c] = M[c], N[c]
                    shift[i, c] = moved[c]
                out.a[i], out.k[i], out.energy[i] = a + offset0, k, best.E  # a from the heel (offset0: mode "contact")
            else:  # unsolved: flagged; the foot nearer the subpoint carries the wrench
                if not cfg.project:
                    st = INVALID
                single = nearer_foot(soles, axis.sx, axis.sy)
        if single >= 0:
            p_cop, m_free = wrench_at_cop(f, axis.tau_ref, o0, up, h)
            for c in range(3):
                force[i, single, c], cop[i, single, c], free[i, single, c] = f[c], p_cop[c], m_free[c]
        # ---- §6: residual and joint moments
        st = frame_moments(x, i, cfg, out, st, tau)
        if contact and st != DOUBLE:  # continuity: the share this frame ends with
            cfg.contact_state[0] = 1.0 if st == SINGLE_LEFT else 0.0 if st == SINGLE_RIGHT else math.nan
            cfg.contact_state[1] = math.nan


@jit
def phase_continuity(x, cfg, out):
    """Continuity "phase" (§9) on double-support frames already solved by :func:`solve_frames`:
    each solved frame's left force moved to its whole-phase target share ``x.continuity[i]``
    (:func:`cfmest.method.phases.continuous_share`, kind 2), then §6 again
    (:func:`cfmest.method.moments.frame_moments`). ``out`` holds those frames' outputs and is updated
    in place: the same numbers as :func:`solve_frames` with ``contact_options[4] = 2`` gives on these
    frames, without its search again (the search does not depend on the target)."""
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
        frame_moments(x, i, cfg, out, np.int64(DOUBLE), tau)  # int64, not the literal: one signature


@jit
def energy_profile(x, cfg, a_out, E_out):
    """``E*(a)`` of frame 0 of ``x`` treated as double support (Figure 7c), on the candidates the
    estimate searches first (the grid and the two boundary ones, after the move of the central axis
    when none is feasible), with the feet :func:`solve_frames` uses (mode "contact": the sole parts in
    contact, from ``cfg``'s rest heights, which are not changed): writes ``a`` (from the left heel, as
    ``Outputs.a``) and ``E`` (``inf`` where infeasible) into ``a_out``, ``E_out`` (G + 2,); returns
    whether some candidate is feasible."""
    ground = ground_of(cfg)
    sc = scratch(cfg)
    g = frame_geometry(x, np.int64(0), cfg, ground, sc.px, sc.py)  # int64, not the literal: one signature
    feet, offset0 = _feet_record(g), 0.0
    if cfg.contact_options[0] != 0.0:
        rest = cfg.contact_rest.copy()
        A, B, C, D, _, _, _, _, offset0 = contact_feet(
            x.placement[0], x.jacobian[0], x.velocity[0], cfg.local, cfg.n_local, rest,
            cfg.contact_options[1:], cfg.up, cfg.h, cfg.max_speed, cfg.max_height)
        feet = Feet(A, B, C, D, feet.oL, feet.oR)
    energy_rows(x.slopes[0], x.tau0[0], x.jacobian[0], selection_of(cfg), sc.rows)
    table = ddcs_table(g.f, g.axis, feet, sc.rows, search_of(cfg), ground, sc.table)
    tab = sc.table
    for i in range(tab.a.shape[0]):
        a_out[i] = tab.a[i] + offset0
        E_out[i] = energy_minimum(tab.c[i], tab.delta[i], cfg.weights)[1] if tab.ok[i] else math.inf
    return table.feasible


@jit
def weight_search(x, cfg, W, measured, sq):
    """§7: the loads of every frame of ``x`` (double-support frames) under each weight set ``W[s]``
    (S × nsel), by the estimate's own search (the same grid table, refinement and move of the
    central axis), against the measured forces ``measured`` (n, 2, 3): adds
    ``|F_L − F̂_L|² + |F_R − F̂_R|²`` to ``sq[s]``. The grid table is weight-independent and made
    once per frame. Returns the number of frames solved (the others are skipped)."""
    ground, grids, selection = ground_of(cfg), search_of(cfg), selection_of(cfg)
    sc = scratch(cfg)
    used = 0
    for i in range(x.wrench.shape[0]):
        g = frame_geometry(x, i, cfg, ground, sc.px, sc.py)
        f, feet = g.f, _feet_record(g)
        energy_rows(x.slopes[i], x.tau0[i], x.jacobian[i], selection, sc.rows)
        table = ddcs_table(f, g.axis, feet, sc.rows, grids, ground, sc.table)
        if not table.feasible:
            continue
        for s in range(W.shape[0]):
            best = search(sc.table, table.dd, feet, sc.rows, W[s], grids, sc.c, sc.d)
            cL, d, k = best.cL, best.d, best.k
            fL, fR = add(cL, scale(k, d)), sub(sub(f, cL), scale(k, d))
            err = 0.0
            for c in range(3):
                err += (fL[c] - measured[i, 0, c]) ** 2 + (fR[c] - measured[i, 1, c]) ** 2
            sq[s] += err
        used += 1
    return used
