"""Units of a model's inputs: radians, not degrees, and seconds, not milliseconds.

cfmest takes SI units everywhere (m, rad, s). Two unit errors are common and give numbers
that look like results; both are recognised from physics, never from one trial:

* **Degrees where radians are expected.** A joint angle in degrees, read as radians, lies
  tens of radians outside the joint's anatomical range. A rotational coordinate is refused
  when it lies more than :data:`DEGREES_EVIDENCE_RAD` (1 rad, 57°) outside its range in the
  model, for a joint with a bounded range (``0 < hi − lo ≤ 2π``), or beyond
  :data:`MAX_PLAUSIBLE_RADIANS` (4π, two turns) for the others (the pelvis' rotations, which
  have no anatomical limit). :class:`PlausibleBounds` holds these bounds per coordinate
  ``c`` and per Pinocchio joint ``q`` (joints that are their coordinate, ``q_j = c_k``), so
  that a controller's frame is checked by two vectorised comparisons
  (:meth:`PlausibleBounds.check_c`, :meth:`PlausibleBounds.check_q`).
* **Milliseconds where seconds are expected.** A motion sampled for this method resolves the
  stance phases of gait: double support lasts 0.1–0.2 s in walking, a running contact
  ~0.2 s, so frames :data:`MAX_FRAME_INTERVAL` (0.1 s, 10 Hz) or more apart cannot; a time
  column in milliseconds (0, 10, 20, ... for a 100 Hz motion) has intervals of 10 "s".
  :func:`check_sampling` refuses a median interval above it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import InputError
from ..osim.functions import Linear

#: A rotational coordinate beyond this (rad, two turns) is taken for degrees.
MAX_PLAUSIBLE_RADIANS = 4 * np.pi
#: A joint coordinate this far (rad, ~57 deg) outside its range in the model is taken for degrees
#: (or another model's coordinate, e.g. a knee angle of the opposite sign convention).
DEGREES_EVIDENCE_RAD = 1.0
#: s: the longest median interval between frames of a motion that resolves gait's support phases.
MAX_FRAME_INTERVAL = 0.1


def bounded_range(lo: float, hi: float) -> bool:
    """A joint's anatomical range: finite, non-empty and at most one turn."""
    return bool(np.isfinite(lo) and np.isfinite(hi) and 0 < hi - lo <= 2 * np.pi + 1e-9)


def root_coordinates(model) -> frozenset[str]:
    """Coordinates of the joint between ground and the first body (pelvis): they place the whole model.

    A joint belongs to that root chain when every joint before it in Pinocchio's depth-first order is its
    ancestor and every joint after it is in its subtree. Such coordinates (pelvis rotation, translations)
    have no anatomical limit: a subject may turn any amount.
    """
    if model.cmap is None:
        return frozenset()
    pm = model.model
    names = model.cmap.coordinates
    out = set()
    for j, jname in enumerate(model.cmap.joint_names):
        if not pm.existJointName(jname):
            continue
        jid = pm.getJointId(jname)
        # on the chain from ground to the first branch: every joint before it is its ancestor and
        # every joint after it is in its subtree (the last branch, e.g. the lumbar joints, is not)
        if len(pm.subtrees[jid]) == pm.njoints - jid and list(pm.supports[jid]) == list(range(jid + 1)):
            out.add(names[int(model.cmap.source[j])])
    return frozenset(out)


@njit(cache=True, nogil=True)
def first_outside(x, lo, hi) -> int:
    """Index of the first ``x[i]`` outside ``[lo[i], hi[i]]``, else −1 (NaN is never outside): the per-frame
    test of :class:`PlausibleBounds`, one compiled loop (a controller's tick; ~0.3 µs)."""
    for i in range(x.shape[0]):
        if x[i] < lo[i] or x[i] > hi[i]:
            return i
    return -1


@dataclass(frozen=True)
class PlausibleBounds:
    """Bounds outside which a coordinate value is not in radians (module docstring).

    Attributes:
        coordinates: the model's coordinate names (order of ``c``).
        lo, hi: (nc,) bounds of ``c`` (±inf for translations).
        ranges: (nc, 2) the model's ranges (NaN where there is none), for the message.
        q_lo, q_hi: (nq,) the same bounds for each joint that is its coordinate, ±inf for the others.
        q_source: (nq,) the coordinate of each joint.
    """

    coordinates: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    ranges: np.ndarray
    q_lo: np.ndarray
    q_hi: np.ndarray
    q_source: np.ndarray

    @classmethod
    def of(cls, model) -> PlausibleBounds:
        cm = model.cmap
        if cm is None:  # a free-flyer model's q holds a quaternion: no bounds
            n = model.nq
            inf = np.full(n, np.inf)
            return cls((), np.zeros(0), np.zeros(0), np.zeros((0, 2)), -inf, inf, np.zeros(n, np.int64))
        root = root_coordinates(model)
        nc = cm.nc
        lo, hi = np.full(nc, -np.inf), np.full(nc, np.inf)
        ranges = np.full((nc, 2), np.nan) if cm.ranges is None else np.asarray(cm.ranges, float)
        for k, (name, kind) in enumerate(zip(cm.coordinates, cm.motion_types)):
            if kind != "rotational":
                continue
            a, b = (float(x) for x in ranges[k])
            if name not in root and bounded_range(a, b):
                lo[k], hi[k] = a - DEGREES_EVIDENCE_RAD, b + DEGREES_EVIDENCE_RAD
            else:
                lo[k], hi[k] = -MAX_PLAUSIBLE_RADIANS, MAX_PLAUSIBLE_RADIANS
        q_lo, q_hi = np.full(cm.nq, -np.inf), np.full(cm.nq, np.inf)
        for j, (k, fn) in enumerate(zip(cm.source, cm.functions)):
            if cm.via[j] < 0 and isinstance(fn, Linear) and fn.is_identity:
                q_lo[j], q_hi[j] = lo[k], hi[k]
        return cls(tuple(cm.coordinates), lo, hi, ranges, q_lo, q_hi, np.asarray(cm.source, np.int64))

    def check_c(self, c: np.ndarray, where: str) -> None:
        """Refuse coordinates ``c`` (nc,) that are not radians (:func:`first_outside`; the message only on failure)."""
        k = first_outside(c, self.lo, self.hi)
        if k >= 0:
            raise InputError(self._message(k, float(c[k]), where))

    def check_q(self, q: np.ndarray, where: str) -> None:
        """Refuse Pinocchio ``q`` (nq,) whose joints that are coordinates are not radians."""
        j = first_outside(q, self.q_lo, self.q_hi)
        if j >= 0:
            raise InputError(self._message(int(self.q_source[j]), float(q[j]), where))

    def _message(self, k: int, value: float, where: str) -> str:
        lo, hi = self.ranges[k]
        name = self.coordinates[k]
        if np.isfinite(lo) and self.hi[k] - self.lo[k] < 2 * MAX_PLAUSIBLE_RADIANS:
            return (f"{where}: coordinate {name!r} is {value:.4g} rad, more than {DEGREES_EVIDENCE_RAD:g} rad outside "
                    f"its range [{lo:.3g}, {hi:.3g}] rad in the model: degrees? (radians are expected)")
        return (f"{where}: coordinate {name!r} is {value:.4g} rad, beyond {MAX_PLAUSIBLE_RADIANS:.3g} rad (two turns): "
                "degrees? (radians are expected)")


def check_sampling(time, where) -> None:
    """Refuse frame times whose median interval exceeds :data:`MAX_FRAME_INTERVAL` (module docstring).

    Args:
        time: (N,) frame times (s); fewer than two finite ones are not checked.
        where: the file or call named in the error.
    """
    t = np.asarray(time, float)
    t = t[np.isfinite(t)]
    if len(t) < 2:
        return
    dt = float(np.median(np.abs(np.diff(t))))
    if dt > MAX_FRAME_INTERVAL:
        hint = " (the time column looks like milliseconds: give seconds)" if dt >= 1.0 else ""
        raise InputError(f"frames are {dt:g} s apart (median): a motion sampled below {1 / MAX_FRAME_INTERVAL:g} Hz "
                         f"cannot resolve gait's support phases (double support lasts 0.1–0.2 s){hint}", where)
