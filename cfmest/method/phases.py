"""Continuity of the load transfer through a double-support phase (docs/method.md §9).

A foot's load is continuous in time: it grows from zero when the foot lands and
falls to zero when it lifts (the plantar soft tissue loads and unloads over tens
of milliseconds). The per-frame DDCS split is not: its vertical share is set by
where the subpoint ``S`` falls between the two centres of pressure, and ``S``
from kinematics carries the error of the total moment (on subject01 walk1 the
kinematic centre of pressure is 18–23 mm from the measured one even in single
support, where the split is exact). At the switches that error becomes a jump:
the landing foot takes 90 N in its first frame; the lifting foot is unloaded
while the plate still reads load.

Let ``s_t = f_L·u / f·u`` be the left foot's vertical share in double-support
frame ``t`` (``u`` up), as the DDCS gives it, and ``b₀, b₁`` the shares in the
single-support frames just before and after the phase (1 on the left foot, 0 on
the right). **Whole phase (offline, continuity "phase")**: the shares ``x_t``
minimise

    Σ_t (x_t − s_t)² + λ Σ_t (x_{t+1} − x_t)²,   x_{−1} = b₀, x_n = b₁,   λ = (τ/Δt)²

a tridiagonal linear system (:func:`smooth_shares`); a free end (flight or no
neighbour) drops its boundary term. Away from the ends ``x`` follows ``s``
(smoothed over ``τ``); at the ends it joins the neighbouring single support
continuously. **Streaming (continuity "causal")**: no look-ahead (0 frames).
A low-pass of the share itself would lag the transfer (the share falls from 1
to 0 in about 0.17 s, so a 20 ms lag costs ~0.1 of share; measured: worse than
none), so the causal rule keeps continuity only where the jump is, at landing:
the offset between the previous share and the DDCS share decays with time
constant ``τ``,

    x_t = s_t + (1 − g)(x_{t−1} − s_{t−1}),   g = Δt/(τ + Δt),

with ``x_{−1} = b₀`` and ``s_{−1} = s_0`` at the first frame of a phase. It
follows ``s`` without lag once the offset has decayed; it cannot see the end of
a phase coming (that needs the future), so the lift-off stays as per frame.

The share is realised by moving the fraction ``x_t − s_t`` of the total force
from the right foot's centre of pressure ``N`` to the left's ``M``
(:func:`cfmest.method.solve.solve_frames`): the forces still sum to the total force
exactly, the centres of pressure stay in their contact regions, and the moment
the two feet no longer carry is reported exactly, as a move of the central axis:
``shift += (x_t − s_t)(M − N)``, so ``residual = T_X X − shift × f`` still holds.
Single support and flight are untouched. The shares are scalars, so the rule is
invariant under rotations and translations of the world; under left/right
mirroring ``s ↦ 1 − s`` and ``b ↦ 1 − b`` map the solution onto itself.

``τ`` (:attr:`ContinuityConfig.time_constant`) is the one constant; how it was
chosen is in docs/method.md §9 (fitted on one trial, reported on the others).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .support import Support
from .vec3 import add, dot, scale, sub
from .vec3 import jit as _jit


@dataclass(frozen=True)
class ContinuityConfig:
    """Continuity of the shares in mode "contact" (module docstring).

    Attributes:
        kind: "phase" (whole double-support phases, offline: :meth:`Estimator.estimate`),
            "causal" (streaming, no look-ahead: what :meth:`Estimator.step` does frame by frame)
            or "none" (per frame).
        time_constant: s, ``τ``.
    """

    kind: str = "phase"
    time_constant: float = 0.05

    def __post_init__(self):
        if self.kind not in ("phase", "causal", "none"):
            raise ValueError(f"continuity must be 'phase', 'causal' or 'none', got {self.kind!r}")
        if not self.time_constant >= 0:
            raise ValueError(f"time_constant must be >= 0, got {self.time_constant}")


def boundary_share(state: int) -> float:
    """The left foot's share in a frame of the given support state outside double support (NaN: none)."""
    return 1.0 if state == Support.LEFT else 0.0 if state == Support.RIGHT else math.nan


def causal_gain(dt: float, time_constant: float) -> float:
    """``g = Δt/(τ + Δt)`` of the streaming smoother (1 when ``τ = 0`` or ``Δt`` is unknown)."""
    if not (math.isfinite(dt) and dt > 0) or time_constant <= 0:
        return 1.0
    return dt / (time_constant + dt)


def smooth_shares(s: np.ndarray, b0: float, b1: float, lam: float) -> np.ndarray:
    """Minimiser of ``Σ (x − s)² + λ Σ (Δx)²`` with ``x_{−1} = b0``, ``x_n = b1`` (NaN: free end)."""
    from scipy.linalg import solve_banded

    s = np.asarray(s, float)
    n = len(s)
    if n == 0 or lam <= 0:
        return s.copy()
    diag = np.full(n, 1.0 + 2.0 * lam)
    rhs = s.copy()
    if math.isfinite(b0):
        rhs[0] += lam * b0
    else:
        diag[0] -= lam
    if math.isfinite(b1):
        rhs[-1] += lam * b1
    else:
        diag[-1] -= lam
    ab = np.zeros((3, n))
    ab[0, 1:], ab[1], ab[2, :-1] = -lam, diag, -lam
    return solve_banded((1, 1), ab, rhs)


def phase_targets(time: np.ndarray, state: np.ndarray, share: np.ndarray, time_constant: float) -> np.ndarray:
    """Target left shares of every double-support phase (NaN elsewhere), by :func:`smooth_shares`
    with ``λ = (τ/Δt)²``, ``Δt`` the phase's median frame interval."""
    state = np.asarray(state)
    out = np.full(len(state), np.nan)
    ds = np.flatnonzero((state == Support.DOUBLE) & np.isfinite(share))
    if len(ds) == 0:
        return out
    for ph in np.split(ds, np.flatnonzero(np.diff(ds) > 1) + 1):
        b0 = boundary_share(int(state[ph[0] - 1])) if ph[0] > 0 else math.nan
        b1 = boundary_share(int(state[ph[-1] + 1])) if ph[-1] + 1 < len(state) else math.nan
        t = np.asarray(time, float)[max(ph[0] - 1, 0):ph[-1] + 2]
        dt = float(np.median(np.diff(t))) if len(t) > 1 else math.nan
        lam = (time_constant / dt) ** 2 if math.isfinite(dt) and dt > 0 else 0.0
        out[ph] = smooth_shares(share[ph], b0, b1, lam)
    return out


@_jit
def continuous_share(fL, f, M, N, shift, up, value, kind, previous):
    """The kernel's step (:func:`cfmest.method.solve.solve_frames`): the DDCS left force ``fL`` moved to
    the target share, ``(fL', fR', shift')``; ``previous`` becomes ``(x, s)`` of this frame.

    ``kind`` 1 ("causal"): ``x = s + (1 − g)(x_prev − s_prev)`` (``value`` the gain ``g``; after
    single support ``s_prev = s``; no previous share: ``x = s``); kind 2 ("phase"): ``value`` is the
    target (NaN: none).
    """
    fu = dot(f, up)
    s = dot(fL, up) / fu
    x = value
    if kind == 1.0:
        px, ps = previous[0], previous[1]
        if not math.isfinite(ps):
            ps = s
        x = s + (1.0 - value) * (px - ps) if math.isfinite(px) and math.isfinite(value) else s
    if not math.isfinite(x):
        x = s
    previous[0], previous[1] = x, s
    ds = x - s
    fL2 = add(fL, scale(ds, f))
    fR2 = sub(f, fL2)
    shift2 = add(shift, scale(ds, sub(M, N)))
    return fL2, fR2, shift2
