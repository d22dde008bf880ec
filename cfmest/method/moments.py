"""The residual and the joint moments of a frame with its estimated loads (docs/method.md §6),
compiled (Numba).

With the feet's loads (force ``F`` at ``P``, free moment ``M_free``) the joint moments are

    τ = τ0 − Σ_feet J_footᵀ (F, (P − o) × F + M_free)

(``τ0`` the RNEA without ground loads, ``J_foot`` the foot joint's world-aligned Jacobian at its
origin ``o``), mapped to the coordinates on converted models (``τ_c = Φ'ᵀ τ``); the residual is
what the point forces do not balance of the total moment, ``τ_O − Σ (P × F + M_free)``. This is
the quantity OpenSim's inverse dynamics reports with measured ground reaction forces.
"""
from __future__ import annotations

import math

import numpy as np

from .support import INVALID
from .vec3 import add, cross, jit, sub


@jit
def frame_moments(x, i, cfg, out, st, tau):
    """§6 of frame ``i`` of the inputs ``x`` (:data:`cfmest.method.solve.FrameInputs`) whose loads
    are in ``out`` (:data:`cfmest.method.solve.Outputs`: ``force``, ``cop``, ``free_moment``,
    ``shift``): the residual, the joint moments (when ``cfg.joint_moments``) and the total wrench. A
    frame whose results are not all finite becomes ``INVALID`` with zero loads. Writes state ``st``
    (or ``INVALID``) and returns it; ``tau`` (nv,) is scratch."""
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
        feet_moment = add(feet_moment, add(cross(P, F), Mf))
        if cfg.joint_moments:  # τ0 − J_footᵀ (F, (P − o) × F + M_free)
            mo = add(cross(sub(P, o0 if side == 0 else o1), F), Mf)
            Jm = x.jacobian[i, side]
            for col in range(nv):
                tau[col] -= (F[0] * Jm[0, col] + F[1] * Jm[1, col] + F[2] * Jm[2, col]
                             + mo[0] * Jm[3, col] + mo[1] * Jm[4, col] + mo[2] * Jm[5, col])
    res = sub(tau_O, feet_moment)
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
