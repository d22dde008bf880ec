"""Plausibility flags on an estimate, per frame: loads the feet cannot be carrying (docs/flags.md).

The estimator always distributes the total gravito-inertial wrench over the two feet.
When part of it really goes through something else (a chair, a handrail, a box the
subject stands on while the ground plane is lower) or the kinematics are wrong, the
numbers are still written, but the frames are flagged. Each flag is a physical
impossibility for a body whose only contacts are its two soles on the ground:

``load_on_foot_in_air``
    a foot carries a vertical force above the flight threshold while its lowest sole point
    is higher than ``max_contact_height`` above the ground (the support rule's own bound:
    a sole that far up touches nothing).
``cop_outside_sole``
    a foot carrying at least :data:`COP_MIN_LOAD` of body weight has its centre of pressure
    more than :data:`COP_MAX_OUTSIDE` outside the convex hull of its sole points on the
    ground. A centre of pressure is a weighted mean of contact points, so it lies inside
    the contact area; the allowance covers the error of a CoP computed from kinematics
    (moment error / force: up to ~0.3 m at half the body weight in running IK trials).
``other_contact``
    the total wrench cannot come from the soles: with both feet planted on the ground
    (double support) and the total vertical force at least :data:`COP_MIN_LOAD` of body
    weight, the centre of pressure of the total wrench (the ground point about which its
    moment is vertical; with unilateral contacts it is a weighted mean of contact points)
    lies more than :data:`SUPPORT_TOLERANCE` outside the convex hull of both soles; or the
    ground would have to pull the body down with more than :data:`MAX_PULL` of its weight.
``not_estimated``
    the frame could not be estimated (state ``invalid``: non-finite input).

Everything is computed with NumPy over all frames at once, after the estimator's
compiled steps, from the foot placements the estimate carries (:attr:`Estimate.placement`).
This is the one implementation: :attr:`cfmest.method.estimator.Estimate.flags` and
:attr:`~cfmest.method.estimator.FrameEstimate.flags` (Python) and the ``flags`` column of
``_states.csv`` (:mod:`cfmest.app`) are all this function's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import foot_placements, foot_points
from .support import hull_distances
from .support import Support, ground_basis

__all__ = ["COP_MAX_OUTSIDE", "COP_MIN_LOAD", "FLAGS", "MAX_PULL", "SUPPORT_TOLERANCE", "FrameFlags", "foot_placements",
           "frame_flags", "hull_distance", "sole_points"]

#: fraction of body weight below which a centre of pressure is not checked: for small loads
#: it is dominated by the kinematic moment error (CoP error = moment error / force)
COP_MIN_LOAD = 0.5
#: m; a single foot's CoP this far outside its sole: two foot lengths
COP_MAX_OUTSIDE = 0.5
#: m; the total wrench's CoP this far outside both planted soles: the shoe and heel pad extend
#: 1-2 cm beyond the sole landmarks, and the quasi-static CoP of double support is known to
#: 1-2 cm from kinematics (walking trials: at most 1.7 cm outside)
SUPPORT_TOLERANCE = 0.05
#: fraction of body weight: a vertical total force below minus this needs something pulling
#: the body down (flight phases of running IK reach -0.33 from kinematic noise)
MAX_PULL = 0.5

FLAGS = ("load_on_foot_in_air", "cop_outside_sole", "other_contact", "not_estimated")


@dataclass(frozen=True)
class FrameFlags:
    """Flags of every frame.

    Attributes:
        masks: ``{flag: (N,) bool}`` for every flag in :data:`FLAGS`.
        sole_height: (N, 2) m, lowest sole point of the left and right foot above the ground
            (NaN for an invalid frame).
        cop_distance: (N, 2) m, each loaded foot's CoP distance outside its sole hull (0
            inside, NaN when unloaded).
        axis_distance: (N,) m, the total wrench's CoP distance outside the hull of both soles
            (NaN unless both feet are within contact height).
    """

    masks: dict
    sole_height: np.ndarray
    cop_distance: np.ndarray
    axis_distance: np.ndarray

    def __len__(self):
        return self.sole_height.shape[0]

    def labels(self) -> list[str]:
        """Per frame: the reasons separated by ``|`` ("" when none)."""
        codes, words = self.label_codes()
        return [words[c] for c in codes.tolist()]

    def label_codes(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """``(codes, words)``: frame ``i``'s :meth:`labels` entry is ``words[codes[i]]`` (one word
        per combination of flags that occurs)."""
        bits = np.zeros(len(self), np.int64)
        for j, name in enumerate(FLAGS):
            bits |= np.asarray(self.masks[name], bool).astype(np.int64) << j
        present = np.bincount(bits, minlength=1 << len(FLAGS)) > 0  # the combinations that occur
        index = np.cumsum(present) - 1
        words = tuple("|".join(name for j, name in enumerate(FLAGS) if b >> j & 1) for b in np.flatnonzero(present))
        return index[bits], words

    def counts(self) -> dict[str, int]:
        """``{flag: frames}`` for the flags raised at least once."""
        return {name: int(m.sum()) for name, m in self.masks.items() if m.any()}

    def any(self) -> np.ndarray:
        return np.logical_or.reduce([self.masks[n] for n in FLAGS])

    def summary_line(self) -> str:
        """One sentence for a warning ("" when no frame is flagged)."""
        c = self.counts()
        if not c:
            return ""
        n = int(self.any().sum())
        parts = ", ".join(f"{k} {v}" for k, v in c.items())
        return (f"{n} of {len(self)} frames flagged as implausible ({parts}); the estimate is written with a "
                "'flags' column in _states.csv (see docs/flags.md)")


def sole_points(model, placement: np.ndarray) -> np.ndarray:
    """World sole points (N, 2, K, 3) of both feet from foot joint placements (N, 2, 4, 4)."""
    pts = foot_points(model)[0][:, 2:]  # (2, K, 3): the sole rows (after heel and toe), padded as the kernel's
    R, t = placement[..., :3, :3], placement[..., :3, 3]
    return np.swapaxes(R @ np.swapaxes(pts, 1, 2), -1, -2) + t[:, :, None, :]  # R p + t


def hull_distance(points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Distance of 2-D points ``s`` (N, 2) outside the convex hulls of ``points`` (N, K, 2); 0 inside,
    NaN where ``s`` is not finite. The hulls and distances are the support rule's own
    (:func:`cfmest.method.support.polygon`, :func:`~cfmest.method.support.hull_distance`), compiled."""
    P = np.asarray(points, float)
    s = np.asarray(s, float)
    px, py = np.ascontiguousarray(P[..., 0]), np.ascontiguousarray(P[..., 1])
    out = np.empty(len(s))
    hull_distances(px, py, np.full(len(s), P.shape[1], np.int64), np.ascontiguousarray(s[:, 0]),
                   np.ascontiguousarray(s[:, 1]), out)
    return out


def frame_flags(model, estimate, support, placement: np.ndarray | None = None, q=None) -> FrameFlags:
    """The flags of every frame of an estimate (see the module docstring).

    Args:
        model: the :class:`~cfmest.model.Model` estimated on.
        estimate: an :class:`~cfmest.method.estimator.Estimate`.
        support: the :class:`~cfmest.method.support.SupportConfig` used (its ``max_contact_height``).
        placement: foot joint placements (N, 2, 4, 4); default ``estimate.placement``, else
            computed from ``q``.
    """
    e = estimate
    n = len(e)
    if placement is None:
        placement = e.placement if getattr(e, "placement", None) is not None else foot_placements(model, q)
    up = np.asarray(model.up, float)
    h = float(model.ground_height)
    e1, e2 = ground_basis(up)
    B = np.stack([e1, e2])
    weight = model.total_mass * float(np.linalg.norm(model.model.gravity.linear))
    threshold = max(support.flight_force, support.flight_fraction * weight)
    valid = e.state != int(Support.INVALID)
    with np.errstate(invalid="ignore", over="ignore"):
        soles = sole_points(model, placement)  # (N, 2, K, 3)
        height = soles @ up - h  # (N, 2, K)
        sole_height = np.min(height, axis=2)
        fz = e.force @ up  # (N, 2)
        loaded = valid[:, None] & (fz > threshold)
        low = sole_height <= support.max_contact_height
        in_air = (loaded & ~low).any(axis=1)

        soles2 = soles @ B.T  # (N, 2, K, 2) on the ground plane (projection along up)
        cop2 = e.cop @ B.T  # (N, 2, 2)
        cop_d = np.full((n, 2), np.nan)
        for k in (0, 1):
            rows = np.flatnonzero(loaded[:, k] & np.isfinite(cop2[:, k]).all(axis=1))
            if len(rows):
                cop_d[rows, k] = hull_distance(soles2[rows, k], cop2[rows, k])
        cop_out = (np.nan_to_num(cop_d, nan=0.0) > COP_MAX_OUTSIDE) & (fz >= COP_MIN_LOAD * weight)
        cop_out = cop_out.any(axis=1)

        F, M = e.total_force, e.total_moment
        Fz = F @ up
        # CoP of the total wrench: the ground point p with (M - p x F) along up; with p = h up + r,
        # r in the plane: r = up x (M - h up x F) / Fz
        axis_d = np.full(n, np.nan)
        rows = np.flatnonzero(valid & (Fz > threshold) & low.all(axis=1))
        if len(rows):
            p0 = h * up
            M0 = M[rows] - np.cross(p0, F[rows])
            sub2 = (p0 + np.cross(up, M0) / Fz[rows, None]) @ B.T
            axis_d[rows] = hull_distance(soles2[rows].reshape(len(rows), -1, 2), sub2)
        double = e.state == int(Support.DOUBLE)
        other = ((double & (Fz >= COP_MIN_LOAD * weight) & (np.nan_to_num(axis_d, nan=0.0) > SUPPORT_TOLERANCE))
                 | (valid & (Fz < -MAX_PULL * weight)))
    masks = {"load_on_foot_in_air": in_air & valid, "cop_outside_sole": cop_out & valid,
             "other_contact": other & valid, "not_estimated": ~valid}
    return FrameFlags(masks, np.where(valid[:, None], sole_height, np.nan), cop_d, axis_d)
