"""Contexts of the frames of a motion for the distributors, from the estimator's public path: the
total ground wrench from the kinematics (§1) or a given (measured) one, the feet, the energy
selection, the kernel's support state and DDCS, and the double-support phases."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..method.support import Ground, Support, foot_in_world, polygon
from .base import LEFT, RIGHT, Context, FootState, Phase


def _prepared(est, state, totals=None) -> list:
    """Contexts of every frame, from the estimator's public path: its Pinocchio calls of the valid
    frames (:meth:`~cfmest.method.estimator.Estimator.frame_inputs`), optionally with another total
    wrench (force, moment about the origin) in place of the kinematic one, and the kernel's support
    state and DDCS of each (:meth:`~cfmest.method.estimator.Estimator.solve`, all frames at once)."""
    import pinocchio as pin

    Q, V, A = (np.asarray(x, float) for x in (state.q, state.v, state.a))
    time = np.asarray(state.time, float)
    n = len(time)
    ok = np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(A).all(axis=1)
    if totals is not None:
        ok &= np.isfinite(totals[0]).all(axis=1) & np.isfinite(totals[1]).all(axis=1)
    valid = np.flatnonzero(ok)
    cfg = est.settings
    up, h, basis, weights = np.array(cfg.up), cfg.h, est.ground_axes, cfg.weights
    C = None
    if est.model.cmap is not None:
        c_all = getattr(state, "c", None)
        C = est.coordinates_from_q(Q[valid]) if c_all is None else np.asarray(c_all, float)[valid]
    out: list = [None] * n
    for i in np.flatnonzero(~ok):
        z = np.zeros(3)
        out[i] = Context(int(i), float(time[i]), Support.INVALID, z, z.copy(), np.full(3, np.nan), None, None, None,
                         weights, up, h, basis)
    if not len(valid):
        return out
    x = est.frame_inputs(Q[valid], V[valid], A[valid], C)
    if totals is not None:
        x = x._replace(wrench=np.ascontiguousarray(np.concatenate([totals[0][valid], totals[1][valid]], axis=1)))
    loads = est.solve(x)
    G = est.selection(x.slopes)
    model, data = est.model.model, est.model.model.createData()
    K = cfg.local.shape[1] - 2
    px, py = np.empty(K), np.empty(K)
    ground = Ground(cfg.up, cfg.h, cfg.e1, cfg.e2)
    for j, i in enumerate(valid):
        feet = []
        for k in range(2):
            H = x.placement[j, k]
            (heel, toe, o), low, _ = foot_in_world(H, x.jacobian[j, k], x.velocity[j], cfg.local[k], cfg.n_local[k],
                                                   ground, cfg.max_height, px, py)
            nsole = int(cfg.n_local[k]) - 2
            hx, hy, m = polygon(px[:nsole].copy(), py[:nsole].copy(), nsole)
            sole = cfg.local[k, 2:cfg.n_local[k]] @ H[:3, :3].T + H[:3, 3]
            feet.append(FootState(x.jacobian[j, k].copy(), np.array(o), np.array(heel), np.array(toe), sole,
                                  np.c_[hx[:m], hy[:m]], bool(low)))
        com = pin.centerOfMass(model, data, Q[i]).copy()
        out[i] = Context(int(i), float(time[i]), Support(int(loads.state[j])), x.wrench[j, :3].copy(),
                         x.wrench[j, 3:].copy(), com, tuple(feet), G[j], x.tau0[j].copy(), weights, up, h, basis,
                         None if C is None else C[j], None, (loads, j))
    return out


def contexts_from_kinematics(estimator, state) -> list[Context]:
    """Contexts of every frame of a motion, the total wrench from the kinematics (§1).

    Args:
        estimator: an :class:`~cfmest.method.estimator.Estimator` (model, energy weights, thresholds).
        state: a :class:`~cfmest.motion.MotionState` (or anything with ``time, q, v, a`` and
            optionally ``c``).
    """
    return mark_phases(_prepared(estimator, state))


def contexts_from_wrench(estimator, state, force, moment) -> list[Context]:
    """Contexts with a given total wrench per frame (split mode), the model state from the kinematics.

    The support state keeps the kinematic gating (feet low and planted together) and
    takes the subpoint and the flight test from the given wrench.

    Args:
        force: (N, 3) total ground force (N); moment: (N, 3) its moment about the world origin.
    """
    force, moment = np.asarray(force, float), np.asarray(moment, float)
    n = len(state.time)
    if force.shape != (n, 3) or moment.shape != (n, 3):
        raise InputError(f"total wrench must have shape ({n}, 3), got {force.shape} and {moment.shape}")
    return mark_phases(_prepared(estimator, state, (force, moment)))


def mark_phases(contexts: list[Context]) -> list[Context]:
    """Fill in :attr:`Context.phase` for every double-support frame (offline: whole record).

    A phase is a run of consecutive double-support frames. ``T_ds`` runs from its first
    frame to the first frame after it. A phase cut by the end of the record lasts at
    least what was seen, and the mean of the record's complete phases if that is longer;
    one cut by the start begins at the first frame. The trailing foot is the
    single-support foot before the phase; failing that, the foot not in single support
    after it; failing that, the foot whose ankle is further back along the feet's mean
    heel → toe direction.
    """
    n = len(contexts)
    states = [ctx.state for ctx in contexts]
    times = np.array([ctx.time for ctx in contexts])
    runs = []
    i = 0
    while i < n:
        if states[i] != Support.DOUBLE:
            i += 1
            continue
        j = i
        while j + 1 < n and states[j + 1] == Support.DOUBLE:
            j += 1
        runs.append((i, j))
        i = j + 1
    complete = [times[j + 1] - times[i] for i, j in runs if i > 0 and j + 1 < n]
    out = list(contexts)
    for i, j in runs:
        if j + 1 < n:
            T = times[j + 1] - times[i]
        else:
            dt = times[j] - times[j - 1] if j > 0 else 0.0
            T = max(times[j] + dt - times[i], float(np.mean(complete)) if complete else 0.0)
        before = states[i - 1] if i > 0 else None
        after = states[j + 1] if j + 1 < n else None
        if before in (Support.LEFT, Support.RIGHT):
            trailing = LEFT if before == Support.LEFT else RIGHT
        elif after in (Support.LEFT, Support.RIGHT):
            trailing = RIGHT if after == Support.LEFT else LEFT
        else:
            feet = contexts[i].feet
            assert feet is not None  # a double-support frame is valid
            fwd = sum((ft.toe - ft.heel) for ft in feet)
            trailing = int(np.argmin([ft.origin @ fwd for ft in feet]))
        ph = Phase(float(times[i]), float(max(T, 1e-9)), trailing, contexts[i].force.copy(),
                   complete=(i > 0 and j + 1 < n))
        for k in range(i, j + 1):
            out[k] = replace(contexts[k], phase=ph)
    return out
