"""Support state: flight, left, right or double support, per frame (docs/method.md §3).

Rule, in order:

1. **flight** when the vertical total force ``f·u`` is below
   ``max(flight_force, flight_fraction · m g)``;
2. **double support** when both feet are *planted together*: the lowest sole
   point of each is within ``max_contact_height`` of the ground and the two
   lowest points move horizontally relative to each other slower than
   ``max_relative_speed``. Feet standing on the same ground share its
   velocity, so this holds on a treadmill as overground (the test is
   Galilean-invariant), whereas a swinging foot moves at one to several m/s
   relative to the stance foot;
3. otherwise **single support** on the foot whose sole polygon contains the
   subpoint ``S`` (or is nearest to it), among the feet within
   ``max_contact_height``; ``S`` inside both polygons (feet overlapping) is
   double support.

Step 2 moves the switches between single and double support to when the
second foot lands and the first lifts, where the paper's errors are largest
with the subpoint rule alone, and step 3 stops the subpoint rule from calling
double support when the central axis leaves the stance foot's polygon at heel
strike or toe-off of a run while the other foot is in the air.

Polygons are convex hulls of the sole points projected on the ground.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
import math

import numpy as np


class Support(IntEnum):
    """Support state of a frame."""

    FLIGHT = 0
    LEFT = 1
    RIGHT = 2
    DOUBLE = 3
    INVALID = -1  #: frame could not be estimated (non-finite input or degenerate geometry)

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True)
class SupportConfig:
    """Thresholds of the support-state rule.

    Attributes:
        flight_force: N; below this vertical total force the frame is flight.
        flight_fraction: fraction of body weight; the flight threshold is the larger of the two.
        max_contact_height: m; a foot whose lowest sole point is higher cannot be loaded.
        max_relative_speed: m/s; feet whose lowest points move relative to each other more slowly
            (horizontally) are planted together.
    """

    flight_force: float = 20.0
    flight_fraction: float = 0.0
    max_contact_height: float = 0.10
    max_relative_speed: float = 0.8

    def __post_init__(self):
        from ..errors import InputError

        limits = {"flight_force": (0.0, math.inf, "N"), "flight_fraction": (0.0, 1.0, "of body weight"),
                  "max_contact_height": (1e-4, 1.0, "m"), "max_relative_speed": (0.0, 20.0, "m/s")}
        for name, (lo, hi, unit) in limits.items():
            x = getattr(self, name)
            ok = isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and lo <= x <= hi
            if not ok:
                raise InputError(f"support threshold {name} = {x!r} is outside [{lo:g}, {hi:g}] {unit}")


def convex_hull_2d(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of a few 2-D points."""
    P = np.asarray(pts, float).tolist()
    return np.array(_hull(P) if len(P) > 2 else sorted(map(tuple, P)))


def _hull(P: list) -> list:
    """Andrew's monotone chain on Python floats (the same IEEE arithmetic as NumPy's, without its
    per-call overhead: ~10x faster for the six sole points of a foot), from the smallest point."""
    order = sorted(range(len(P)), key=P.__getitem__)
    chains = []
    for seq in (order, order[::-1]):
        chain = []
        for p in seq:
            bx, by = P[p]
            while len(chain) >= 2:
                (ox, oy), (ax, ay) = P[chain[-2]], P[chain[-1]]
                if not (ax - ox) * (by - oy) - (ay - oy) * (bx - ox) <= 0:
                    break
                chain.pop()
            chain.append(p)
        chains.append(chain[:-1])
    return [P[i] for i in chains[0] + chains[1]]


def _distance(hull: list, sx: float, sy: float) -> float:
    """:func:`distance_to_convex` on Python floats (``hull``: list of ``[x, y]``)."""
    edges = [(a[0], a[1], b[0] - a[0], b[1] - a[1]) for a, b in zip(hull, hull[1:] + hull[:1])]
    return _distance_edges(edges, sx, sy)


def _distance_edges(edges: list, sx: float, sy: float) -> float:
    """:func:`_distance` from the polygon's edges ``(ax, ay, ex, ey)``."""
    finite = math.isfinite(sx) and math.isfinite(sy)
    if finite and len(edges) >= 3:
        for ax, ay, ex, ey in edges:
            if not ex * (sy - ay) - ey * (sx - ax) >= -1e-12:
                break
        else:
            return 0.0
    if not finite or not edges:
        return math.inf
    best = math.inf
    for ax, ay, ex, ey in edges:
        t = min(max(((sx - ax) * ex + (sy - ay) * ey) / max(ex * ex + ey * ey, 1e-24), 0.0), 1.0)
        dx, dy = ax + t * ex - sx, ay + t * ey - sy
        best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


def inside_convex(hull: np.ndarray, s: np.ndarray) -> bool:
    """Whether 2-D point ``s`` lies inside (or on) a counter-clockwise convex polygon."""
    return _distance(np.asarray(hull, float).tolist(), float(s[0]), float(s[1])) == 0.0 if len(hull) >= 3 else False


def distance_to_convex(hull: np.ndarray, s: np.ndarray) -> float:
    """Distance from 2-D ``s`` to a convex polygon (0 inside)."""
    return _distance(np.asarray(hull, float).tolist(), float(s[0]), float(s[1]))


def classify(fz: float, threshold: float, s2: np.ndarray, hulls: dict[str, np.ndarray] | None,
             low: dict[str, bool], planted_together: bool, distances: dict[str, float] | None = None) -> Support:
    """The support state of one frame (rule in the module docstring).

    Args:
        fz: vertical total force (N).
        threshold: flight threshold (N).
        s2: subpoint in ground-plane coordinates (2,), may be NaN.
        hulls: left/right sole hulls in the same coordinates (looked up only when the rule reaches
            step 3, so a lazy mapping saves building them for flight and planted frames).
        low: left/right: lowest sole point within the contact height.
        planted_together: both low and slow relative to each other.
        distances: side → distance of ``s2`` to that sole polygon, instead of ``hulls`` (looked up
            only when needed, so a lazy mapping works).
    """
    if not math.isfinite(fz):
        return Support.INVALID
    if fz < threshold:
        return Support.FLIGHT
    if planted_together:
        return Support.DOUBLE
    if low["left"] != low["right"]:  # one foot within the contact height: it carries the load
        return Support.LEFT if low["left"] else Support.RIGHT
    if distances is None:
        distances = {s: distance_to_convex(hulls[s], s2) for s in ("left", "right")}
    dl, dr = distances["left"], distances["right"]
    if dl == 0.0 and dr == 0.0:
        return Support.DOUBLE
    return Support.RIGHT if dr < dl else Support.LEFT  # a tie goes to the left (the first side)
