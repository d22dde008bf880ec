"""Joint factors from data (docs/method.md §7), on the estimate's own search.

For every weight set ``W`` (S × nsel) the loads of each double-support frame are those
:meth:`~cfmest.method.estimator.Estimator.estimate` would give with ``W``: the kernel's
search (:func:`cfmest.method.solve.weight_search`), with the same candidates, the same
refinement rounds and the same move of the central axis for frames with no feasible
candidate. The DDCS of the grid candidates and the joint-torque terms ``c_j, δ_j`` do not
depend on the weights and are computed once per frame (the energy is linear in the
weights); the minimum over the grid and the refinement are redone per weight set.

The paper's parametrisation: hip flexion 1, hip adduction ``q0`` (fixed at 1),
knee ``q1``, ankle ``q2``, both legs; ``q1, q2`` over ``(0, 5]`` step 0.1.
The objective is the sum over the chosen frames of the squared error of both
feet's force vectors against the measured ones. The frames are those the estimate
calls double support (the weights do not change the support state).
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

from .estimator import Estimator
from .solve import FrameInputs, weight_search
from .support import Support
from .weights import role_coordinates


@dataclass(frozen=True)
class Calibration:
    """Error surface over (q1, q2) and the best factors.

    Attributes:
        q1, q2: grids (knee, ankle factors); q0 the fixed hip-adduction factor.
        rmse: (len(q1), len(q2)) RMS force error (N) over the frames and both feet's components.
        best: (q0, q1, q2).
        weights: the best factors as ``{coordinate: weight}``.
        frames: number of double-support frames used. seconds: time taken.
    """

    q0: float
    q1: np.ndarray
    q2: np.ndarray
    rmse: np.ndarray
    best: tuple[float, float, float]
    weights: dict
    frames: int
    seconds: float


def _role_matrix(est: Estimator) -> np.ndarray:
    """(nsel, 4): which role (hip flexion, hip adduction, knee, ankle) each energy coordinate plays."""
    names = est.energy_coordinates
    roles = ("hip_flexion", "hip_adduction", "knee", "ankle")
    R = np.zeros((len(names), 4))
    for r, role in enumerate(roles):
        for name in role_coordinates(names, role).values():
            R[names.index(name), r] = 1.0
    return R


def weight_sets(est: Estimator, q0: float, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """(len(q1)·len(q2), nsel) weights for every (q1, q2), row-major in (q1, q2)."""
    R = _role_matrix(est)
    Q1, Q2 = np.meshgrid(q1, q2, indexing="ij")
    factors = np.stack([np.ones(Q1.size), np.full(Q1.size, q0), Q1.ravel(), Q2.ravel()], axis=1)
    return factors @ R.T


def calibrate(est: Estimator, state, measured_force: dict, frames=None, q0: float = 1.0,
              q1=None, q2=None, estimate=None) -> Calibration:
    """Fit (q1, q2) on double-support frames (the only ones the weights affect).

    Args:
        est: an estimator on the model (its grid, refinement, infeasible-frame rule and support
            rules are used).
        state: motion state (``time, q, v, a, c``).
        measured_force: ``{"left": (N, 3), "right": (N, 3)}`` at the frame times.
        frames: optional (N,) mask of frames allowed for fitting (e.g. one half of the cycle).
        q0: hip-adduction factor (fixed). q1, q2: grids (default ``0.1 … 5.0`` step 0.1).
        estimate: ``est.estimate(state)`` if already computed (its support states are used).
    """
    t0 = _time.perf_counter()
    q1 = np.round(np.arange(1, 51) * 0.1, 10) if q1 is None else np.asarray(q1, float)
    q2 = np.round(np.arange(1, 51) * 0.1, 10) if q2 is None else np.asarray(q2, float)
    W = np.ascontiguousarray(weight_sets(est, q0, q1, q2))  # (S, nsel)
    n = len(state.time)
    mask = np.ones(n, bool) if frames is None else np.asarray(frames, bool)
    result = est.estimate(state) if estimate is None else estimate
    known = np.isfinite(np.asarray(measured_force["left"], float)).all(axis=1) & \
        np.isfinite(np.asarray(measured_force["right"], float)).all(axis=1)  # frames left out of the comparison: NaN
    rows = np.flatnonzero(mask & known & (result.state == int(Support.DOUBLE)))
    sq = np.zeros(W.shape[0])
    count = 0
    if len(rows):
        c = None if getattr(state, "c", None) is None else np.asarray(state.c, float)[rows]
        x = est.frame_inputs(np.asarray(state.q, float)[rows], np.asarray(state.v, float)[rows],
                             np.asarray(state.a, float)[rows], c)
        measured = np.ascontiguousarray(np.stack([np.asarray(measured_force["left"], float)[rows],
                                                  np.asarray(measured_force["right"], float)[rows]], axis=1))
        count = int(weight_search(FrameInputs(*x), est.settings, W, measured, sq))
    rmse = np.sqrt(sq / max(6 * count, 1)).reshape(len(q1), len(q2))
    b1, b2 = np.unravel_index(int(np.argmin(rmse)), rmse.shape)
    best = (float(q0), float(q1[b1]), float(q2[b2]))
    weights = dict(zip(est.energy_coordinates, (W[b1 * len(q2) + b2]).tolist()))
    return Calibration(float(q0), q1, q2, rmse, best, weights, count, _time.perf_counter() - t0)
