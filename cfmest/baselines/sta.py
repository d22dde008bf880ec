"""``sta``: the smooth transition assumption (Ren, Jones & Howard 2008; Karatsidis et al. 2017), offline."""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .base import Context, FootWrenches, Method, complete_cops


def sta_vertical(t, T):
    """Trailing-foot transition of the vertical and ML components, ``exp(−(2t/T)³)`` (clipped to [0, 1])."""
    t = np.asarray(t, float)
    return np.clip(np.exp(-((2.0 * t / T) ** 3)), 0.0, 1.0)


_K1 = math.exp(4.0 / 9.0)
_K2 = _K1 * math.exp(-16.0 / 9.0) / 2.0


def sta_anterior(t, T):
    """Trailing-foot transition of the anterior–posterior component,
    ``k1 exp(−(2(t − T/3)/T)²) − 2 k2 t/T`` with ``k1 = e^{4/9}``, ``k2 = k1 e^{−16/9}/2``:
    1 at ``t = 0``, a bump to ≈1.5 near ``T/3`` (the trailing foot's push-off), 0 at ``t = T``."""
    t = np.asarray(t, float)
    return _K1 * np.exp(-((2.0 * (t - T / 3.0) / T) ** 2)) - 2.0 * _K2 * t / T


class SmoothTransitionDistributor(Method):
    """Smooth transition assumption (Ren, Jones & Howard 2008; Karatsidis et al. 2017).

    **Offline**: each double-support phase's duration ``T_ds`` (and which foot trails)
    must be known, i.e. the end of the phase must have been seen; both come from our
    support-state detection (:class:`Phase`, filled in by the context builders). At
    ``t`` seconds into a phase whose first frame had total force ``F⁰``, the trailing
    foot carries, per component,

        F_tr,c(t) = F⁰_c · φ_c(t),   φ_vertical = φ_ML = exp(−(2t/T_ds)³),
        φ_AP(t) = k1 exp(−(2(t − T_ds/3)/T_ds)²) − 2 k2 t/T_ds

    (:func:`sta_vertical`, :func:`sta_anterior`) and the leading foot the rest,
    ``F_ld = F(t) − F_tr`` (so the forces balance exactly). The forms are those of
    Ren et al. as implemented in OpenSimRT (a secondary source: the paper itself
    could not be consulted here); ``exp(−(2t/T)³)`` is 1 at ``t = 0`` and
    ``e^{−8} ≈ 3·10⁻⁴`` at ``T_ds``. With ``anterior="vertical"`` the AP component
    uses the vertical form too (OpenSimRT's later choice).

    Deviations, on purpose: the original splits the moments with the same
    functions (about the lab origin, which puts each foot's CoP wherever that
    origin is); here the centres of pressure are completed (:func:`complete_cops`)
    from the trailing foot's toe and the leading foot's heel (OpenSimRT's
    double-support CoPs). Phases cut by the start of the record start at its first
    frame. Axes: AP = the ground axis nearest world x, ML the other (OpenSim).
    """

    name = "sta"

    def __init__(self, anterior: str = "ren"):
        if anterior not in ("ren", "vertical"):
            raise ValueError("anterior must be 'ren' or 'vertical'")
        self.anterior = anterior

    def shares(self, ctx: Context) -> np.ndarray:
        """``(φ_AP, φ_vertical, φ_ML)`` of the trailing foot at this frame."""
        ph = ctx.phase
        assert ph is not None  # called in double support only
        t = ctx.time - ph.start
        T = max(ph.duration, 1e-9)
        v = float(sta_vertical(t, T))
        ap = v if self.anterior == "vertical" else float(sta_anterior(t, T))
        return np.array([ap, v, v])

    def _double(self, ctx: Context) -> FootWrenches:
        ph = ctx.phase
        if ph is None:  # a double-support frame without phase information (streaming use)
            raise InputError("the smooth-transition method is offline: build contexts with "
                             "contexts_from_kinematics / contexts_from_wrench, which mark the phases")
        ap, v, ml = self.shares(ctx)
        u = ctx.up
        e_ap, e_ml = _ap_ml_axes(ctx)
        F0 = ph.start_force
        trailing = ap * (F0 @ e_ap) * e_ap + v * (F0 @ u) * u + ml * (F0 @ e_ml) * e_ml
        force = np.zeros((2, 3))
        tr = ph.trailing
        force[tr] = trailing
        force[1 - tr] = ctx.force - trailing
        nominal = np.zeros((2, 3))
        assert ctx.feet is not None  # double support: a valid frame
        nominal[tr] = ctx.feet[tr].toe
        nominal[1 - tr] = ctx.feet[1 - tr].heel
        return complete_cops(ctx, force, nominal)


def _ap_ml_axes(ctx: Context):
    """Ground axes: AP nearest world x, ML = up × AP (OpenSim: x forward, z right with y up)."""
    e1, e2 = ctx.basis
    ap = e1 if abs(e1[0]) >= abs(e2[0]) else e2
    ap = ap if ap[0] >= 0 else -ap
    return ap, np.cross(ap, ctx.up)
