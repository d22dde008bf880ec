"""The support-state rule in NumPy (docs/method.md §3): the oracle of
:func:`cfmest.method.support.support_state` (tests/test_kernel.py)."""
from __future__ import annotations

import math

import numpy as np

from cfmest.method.support import Support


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
