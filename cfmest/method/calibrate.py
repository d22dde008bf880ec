"""Joint factors from data (docs/method.md §7), by the linear-in-weights trick.

The energy ``E = Σ_j w_j τ_j²`` is linear in the weights, so per double-support
frame and candidate ``a`` the per-joint terms ``(δ_j², 2 c_j δ_j, c_j²)`` are
computed once; for every weight set ``W`` (S × nsel) one matrix product gives
``e0, e1, e2`` (G × S), hence ``k*``, ``E*`` and the chosen ``a`` for all sets at
once. Nothing else is rerun per weight set. The grid is the estimator's
(refinement is skipped: it changes ``E`` by < 1e-6 relative).

The paper's parametrisation: hip flexion 1, hip adduction ``q0`` (fixed at 1),
knee ``q1``, ankle ``q2``, both legs; ``q1, q2`` over ``(0, 5]`` step 0.1.
The objective is the sum over the chosen frames of the squared error of both
feet's force vectors against the measured ones.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

from ..method.energy import energy_coefficients_per_joint, torque_terms
from ..method.estimator import Estimator
from ..method.support import Support
from ..method.weights import role_coordinates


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
    names = est._energy_names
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
              q1=None, q2=None) -> Calibration:
    """Fit (q1, q2) on double-support frames (the only ones the weights affect).

    Args:
        est: an estimator on the model (its grid and support rules are used).
        state: motion state (``time, q, v, a, c``).
        measured_force: ``{"left": (N, 3), "right": (N, 3)}`` at the frame times.
        frames: optional (N,) mask of frames allowed for fitting (e.g. one half of the cycle).
        q0: hip-adduction factor (fixed). q1, q2: grids (default ``0.1 … 5.0`` step 0.1).
    """
    t0 = _time.perf_counter()
    q1 = np.round(np.arange(1, 51) * 0.1, 10) if q1 is None else np.asarray(q1, float)
    q2 = np.round(np.arange(1, 51) * 0.1, 10) if q2 is None else np.asarray(q2, float)
    W = weight_sets(est, q0, q1, q2)  # (S, nsel)
    sq = np.zeros(W.shape[0])
    count = 0
    n = len(state.time)
    mask = np.ones(n, bool) if frames is None else np.asarray(frames, bool)
    for i in np.flatnonzero(mask):
        c = None if state.c is None else state.c[i]
        fr = est._prepare(state.q[i], state.v[i], state.a[i], c)
        st = est.classify(fr)
        if st != Support.DOUBLE:
            continue
        grid, cand, _, _, _ = est._candidates(fr)
        if cand is None:
            continue
        (left, right), tau0s = est._jacobians(fr)
        cc, delta = torque_terms(cand, tau0s, left, right)
        feasible = np.flatnonzero(cand.feasible)  # only these can be chosen
        t_d2, t_cd, t_c2 = energy_coefficients_per_joint(cc[feasible], delta[feasible])
        e0, e1, e2 = t_d2 @ W.T, t_cd @ W.T, t_c2 @ W.T  # (G feasible, S)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(e0 > 1e-12 * np.maximum(np.abs(e2), 1.0), -e1 / (2 * e0), 0.5)
        E = e0 * k * k + e1 * k + e2
        pick = np.argmin(E, axis=0)  # (S,) chosen feasible candidate per weight set
        kj = k[pick, np.arange(W.shape[0])]
        j = feasible[pick]
        fL = cand.c_left[j] + kj[:, None] * cand.d[j]
        fR = cand.c_right[j] - kj[:, None] * cand.d[j]
        sq += ((fL - measured_force["left"][i]) ** 2).sum(1) + ((fR - measured_force["right"][i]) ** 2).sum(1)
        count += 1
    rmse = np.sqrt(sq / max(6 * count, 1)).reshape(len(q1), len(q2))
    b1, b2 = np.unravel_index(int(np.argmin(rmse)), rmse.shape)
    best = (float(q0), float(q1[b1]), float(q2[b2]))
    weights = dict(zip(est._energy_names, (W[b1 * len(q2) + b2]).tolist()))
    return Calibration(float(q0), q1, q2, rmse, best, weights, count, _time.perf_counter() - t0)
