"""Minimum-energy choice of ``(a, k)`` (docs/method.md §5).

Joint torques with the two point forces applied are affine in ``k`` for each
candidate ``a``:

    τ(a, k) = G [rnea(q, v, a_acc) − J_Mᵀ f_L − J_Nᵀ f_R] = c(a) + k δ(a)     (eq. 10)

where ``G`` selects the energy coordinates (rows of ``Φ'ᵀ`` for converted
models) and the point Jacobians come from each foot joint's world-aligned
Jacobian by transport, ``J_Mᵀ f = J_vᵀ f + J_ωᵀ ((M − o) × f)``. Then

    E = Σ_i w_i τ_i² = e0 k² + e1 k + e2,   k* = −e1/(2 e0),   E*(a) = e2 − e1²/(4 e0)   (eq. 11)

This module computes ``c``, ``δ`` and the coefficients for all candidates at
once; :func:`energy_coefficients_per_joint` keeps them per joint so that any
set of weights is one matrix product away (§7, calibration).

Evaluation (docs/performance.md): the centres of pressure run along lines,
``M = A + a u`` and ``N = C + s w``, so the transported moment is affine in the
line parameter, ``(P − o) × F = (P0 − o) × F + t (u × F)``, and
``G J_Pᵀ F = F Π + t (F Ψ)`` with two constant 3 × nsel matrices per foot
(:meth:`FootJacobians.on_line`): one matrix product per force family and no
per-candidate cross product. All arrays may carry leading (frame) axes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reference.central_axis import cross
from reference.ddcs import DDCSCandidates, skew


def _T(x):
    return np.swapaxes(x, -1, -2)


@dataclass(frozen=True)
class FootJacobians:
    """Selected-coordinate images of one foot's joint Jacobian: ``G J_vᵀ``, ``G J_ωᵀ`` (nsel × 3) and origin ``o``."""

    Jv: np.ndarray
    Jw: np.ndarray
    origin: np.ndarray

    def apply(self, points: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """``G J_Pᵀ f`` for forces (G, 3) at points (G, 3) on the foot → (G, nsel)."""
        o = np.asarray(self.origin)[..., None, :]
        return forces @ _T(self.Jv) + cross(points - o, forces) @ _T(self.Jw)

    def on_line(self, P0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Π, Ψ)``, each (3, nsel): ``G J_Pᵀ F = F Π + t (F Ψ)`` for forces ``F`` at ``P = P0 + t u``.

        ``P0``, ``u``: (..., 1, 3) or (3,) (the line of :class:`~reference.ddcs.DDCSCandidates`).
        """
        P0 = np.asarray(P0, float).reshape(np.shape(self.origin))
        u = np.asarray(u, float).reshape(np.shape(self.origin))
        # (r × F) = F @ skew(r)ᵀ
        JwT = _T(self.Jw)
        return _T(self.Jv) + _T(skew(P0 - self.origin)) @ JwT, _T(skew(u)) @ JwT


class EnergyFrame:
    """The candidate-independent part of eq. 10 for one frame, or a stack of frames (leading axes):
    ``τ0`` and the stacked line matrices of both feet, built once per frame.

    Args:
        tau0: (..., nsel) ``G rnea``. left, right: the feet's :class:`FootJacobians`.
        A, u, C, w: (..., 1, 3) the centre-of-pressure lines ``M = A + a u``, ``N = C + s w``.
        weights: (nsel,) energy weights.
    """

    def __init__(self, tau0, left: FootJacobians, right: FootJacobians, A, u, C, w, weights=None):
        PL, QL = left.on_line(A, u)
        PR, QR = right.on_line(C, w)
        self.tau0 = np.asarray(tau0, float)[..., None, :]
        self.Kc = np.concatenate((PL, QL, PR, QR), axis=-2)  # (..., 12, nsel)
        self.Kd = np.concatenate((PR - PL, -QL, QR), axis=-2)  # (..., 9, nsel)
        self.weights = None if weights is None else np.asarray(weights, float)

    def torques(self, cand: DDCSCandidates):
        """``c(a)`` and ``δ(a)`` of eq. 10, each (..., G, nsel)."""
        a, s = cand.a[..., None], cand.s[..., None]
        cl, cr, d = cand.c_left, cand.c_right, cand.d
        # c = τ0 − (c_L Π_L + a c_L Ψ_L) − (c_R Π_R + s c_R Ψ_R);  δ = (d Π_R + s d Ψ_R) − (d Π_L + a d Ψ_L)
        c = self.tau0 - np.concatenate((cl, a * cl, cr, s * cr), axis=-1) @ self.Kc
        delta = np.concatenate((d, a * d, s * d), axis=-1) @ self.Kd
        return c, delta

    def minimum(self, cand: DDCSCandidates):
        """``(k*, E*)`` of each candidate (eq. 11), computed for the feasible ones only:
        ``k* = NaN``, ``E* = inf`` where infeasible."""
        sel = np.nonzero(cand.feasible)
        a, s = cand.a[sel][:, None], cand.s[sel][:, None]
        cl, cr, d = cand.c_left[sel], cand.c_right[sel], cand.d[sel]
        tau0 = np.broadcast_to(self.tau0, cand.a.shape + self.tau0.shape[-1:])[sel]
        Kc, Kd = self.Kc[sel[:-1]], self.Kd[sel[:-1]]  # each candidate's frame
        Gc, Gd = np.concatenate((cl, a * cl, cr, s * cr), axis=-1), np.concatenate((d, a * d, s * d), axis=-1)
        if sel[:-1]:
            c, delta = tau0 - (Gc[:, None, :] @ Kc)[:, 0], (Gd[:, None, :] @ Kd)[:, 0]
        else:
            c, delta = tau0 - Gc @ Kc, Gd @ Kd
        k_, E_ = minimise_k(*energy_coefficients(c, delta, self.weights))
        k, E = np.full(cand.a.shape, np.nan), np.full(cand.a.shape, np.inf)
        k[sel], E[sel] = k_, E_
        return k, E

    def take(self, rows) -> "EnergyFrame":
        """The frames ``rows`` of a stack."""
        out = object.__new__(EnergyFrame)
        out.tau0, out.Kc, out.Kd, out.weights = self.tau0[rows], self.Kc[rows], self.Kd[rows], self.weights
        return out


def torque_terms(cand: DDCSCandidates, tau0: np.ndarray, left: FootJacobians, right: FootJacobians):
    """``c(a)`` and ``δ(a)`` of eq. 10, each (G, nsel)."""
    return EnergyFrame(tau0, left, right, cand.A, cand.u, cand.C, cand.w).torques(cand)


def energy_coefficients(c: np.ndarray, delta: np.ndarray, w: np.ndarray):
    """``(e0, e1, e2)`` of eq. 11 for weights ``w`` (nsel,), each (G,)."""
    return (delta * delta) @ w, 2.0 * ((delta * c) @ w), (c * c) @ w


def energy_coefficients_per_joint(c: np.ndarray, delta: np.ndarray):
    """Per-joint terms ``(δ², 2 c δ, c²)``, each (G, nsel): ``e_j = terms_j @ w`` for any weights."""
    return delta * delta, 2.0 * c * delta, c * c


def minimise_k(e0, e1, e2):
    """Closed-form ``k*`` and ``E*`` (eq. 11); where ``e0 ≈ 0`` (``k`` has no effect) ``k* = 0.5``."""
    e0 = np.asarray(e0, float)
    tiny = e0 <= 1e-12 * np.maximum(np.abs(e2), 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(tiny, 0.5, -np.asarray(e1) / (2.0 * e0))
    E = e0 * k * k + e1 * k + e2
    return k, E
