"""Support state: flight, left, right or double support, per frame (docs/method.md §3), its
thresholds and the ground plane's axes, and the rule itself, compiled (:func:`support_state`, run per
frame by :func:`cfmest.method.solve.solve_frames`).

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

Polygons are convex hulls of the sole points projected on the ground (:func:`polygon`, Andrew's
monotone chain; :func:`hull_distance`). The NumPy statement of the same rule is the tests' oracle
(``tests/reference/support.py``).
"""
from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum
import math

import numpy as np

from .vec3 import add, cross, dot, jit, project, sub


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


def ground_basis(up) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the ground plane, ``(e1, e2)`` with ``e1 × e2 = u``: ``e1`` is world x
    (world z when ``u`` is near x) made orthogonal to ``u``."""
    u0, u1, u2 = (float(x) for x in np.asarray(up, float).ravel())
    r0, r1, r2 = (1.0, 0.0, 0.0) if abs(u0) < 0.9 else (0.0, 0.0, 1.0)
    d = r0 * u0 + r1 * u1 + r2 * u2
    e1 = np.array((r0 - d * u0, r1 - d * u1, r2 - d * u2))
    e1 /= np.linalg.norm(e1)
    a0, a1, a2 = e1.tolist()
    return e1, np.array((u1 * a2 - u2 * a1, u2 * a0 - u0 * a2, u0 * a1 - u1 * a0))


# ---------------------------------------------------------------------------- compiled: the rule per frame

#: support states in compiled code, as :class:`Support`
FLIGHT, SINGLE_LEFT, SINGLE_RIGHT, DOUBLE, INVALID = 0, 1, 2, 3, -1

#: the ground plane: up axis ``u`` and height ``h`` (``u·x = h``), basis ``e1, e2`` (:func:`ground_basis`)
Ground = namedtuple("Ground", ("up", "h", "e1", "e2"))
#: one foot in the world (3-tuples): its sole segment, heel and toe on the ground, and its joint's origin
Foot = namedtuple("Foot", ("heel", "toe", "origin"))
#: the sole points of both feet in ground-plane coordinates, ``x, y`` (2, K), and the rows each uses, ``n``
Soles = namedtuple("Soles", ("x", "y", "n"))
#: a convex polygon: vertices ``x[:m], y[:m]`` counter-clockwise
Polygon = namedtuple("Polygon", ("x", "y", "m"))


@jit
def convex_hull(px, py, n, out):
    """Counter-clockwise convex hull (Andrew's monotone chain) of ``n`` points; writes vertex indices
    into ``out`` and returns their number."""
    order = np.empty(n, np.int64)
    for i in range(n):  # insertion sort, lexicographic (x, y): stable, as Python's sorted
        j = i
        while j > 0 and (px[order[j - 1]] > px[i] or (px[order[j - 1]] == px[i] and py[order[j - 1]] > py[i])):
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    chain = np.empty(2 * n + 2, np.int64)
    m = 0
    for direction in range(2):
        start = m
        for t in range(n):
            p = order[t] if direction == 0 else order[n - 1 - t]
            while m - start >= 2:
                o, a = chain[m - 2], chain[m - 1]
                turn = (px[a] - px[o]) * (py[p] - py[o]) - (py[a] - py[o]) * (px[p] - px[o])
                if not turn <= 0.0:
                    break
                m -= 1
            chain[m] = p
            m += 1
        m -= 1  # the last point of each chain starts the other
    for i in range(m):
        out[i] = chain[i]
    return m


@jit
def polygon(px, py, n):
    """The convex hull of ``n`` points as a :data:`Polygon`."""
    idx = np.empty(2 * n + 2, np.int64)
    m = convex_hull(px, py, n, idx)
    hx, hy = np.empty(max(m, 1)), np.empty(max(m, 1))
    for i in range(m):
        hx[i], hy[i] = px[idx[i]], py[idx[i]]
    return Polygon(hx, hy, m)


@jit
def hull_distance(poly, sx, sy):
    """Distance from ``(sx, sy)`` to the convex :data:`Polygon` ``poly`` (0 inside)."""
    hx, hy, m = poly
    finite = math.isfinite(sx) and math.isfinite(sy)
    if finite and m >= 3:
        inside = True
        for i in range(m):
            j = (i + 1) % m
            ex, ey = hx[j] - hx[i], hy[j] - hy[i]
            if not ex * (sy - hy[i]) - ey * (sx - hx[i]) >= -1e-12:
                inside = False
                break
        if inside:
            return 0.0
    if not finite or m == 0:
        return math.inf
    best = math.inf
    for i in range(m):
        j = (i + 1) % m
        ex, ey = hx[j] - hx[i], hy[j] - hy[i]
        t = min(max(((sx - hx[i]) * ex + (sy - hy[i]) * ey) / max(ex * ex + ey * ey, 1e-24), 0.0), 1.0)
        dx, dy = hx[i] + t * ex - sx, hy[i] + t * ey - sy
        best = min(best, dx * dx + dy * dy)
    return math.sqrt(best)


@jit
def hull_distances(px, py, n, sx, sy, out):
    """Distance of the 2-D points ``(sx[i], sy[i])`` outside the convex hull of the first ``n[i]``
    points of ``(px[i], py[i])`` (0 inside, NaN for a non-finite point): the support rule's
    :func:`polygon` and :func:`hull_distance`, over frames (the plausibility flags)."""
    for i in range(sx.shape[0]):
        if not (math.isfinite(sx[i]) and math.isfinite(sy[i])):
            out[i] = math.nan
            continue
        out[i] = hull_distance(polygon(px[i], py[i], n[i]), sx[i], sy[i])


@jit
def foot_in_world(H, J, v, local, n_local, ground, max_height, px, py):
    """One foot in the world from its joint's placement ``H`` (4, 4) and Jacobian ``J`` (6, nv) at
    velocity ``v``, its points ``local`` (heel, toe, sole points; ``n_local`` rows) in the joint's
    frame: ``(Foot, low, velocity of the lowest sole point)``, the heel and toe projected on the
    ground, ``low`` when the lowest sole point is within ``max_height``; the sole points'
    ground-plane coordinates go to ``px, py``."""
    up, h, e1, e2 = ground
    o = (H[0, 3], H[1, 3], H[2, 3])
    heel = toe = lowest = o
    best_height = math.inf
    for r in range(n_local):
        x, y, z = local[r, 0], local[r, 1], local[r, 2]
        P = (H[0, 0] * x + H[0, 1] * y + H[0, 2] * z + o[0], H[1, 0] * x + H[1, 1] * y + H[1, 2] * z + o[1],
             H[2, 0] * x + H[2, 1] * y + H[2, 2] * z + o[2])
        if r == 0:
            heel = project(P, up, h)
        elif r == 1:
            toe = project(P, up, h)
        else:
            height = dot(P, up) - h
            if height < best_height or r == 2:  # the first lowest point
                lowest, best_height = P, height
            g = project(P, up, h)
            px[r - 2], py[r - 2] = dot(g, e1), dot(g, e2)
    # velocity of the lowest sole point: v_o + ω × (p − o), (v_o, ω) = J v
    t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    for col in range(v.shape[0]):
        vc = v[col]
        t0 += J[0, col] * vc
        t1 += J[1, col] * vc
        t2 += J[2, col] * vc
        t3 += J[3, col] * vc
        t4 += J[4, col] * vc
        t5 += J[5, col] * vc
    vel = add((t0, t1, t2), cross((t3, t4, t5), sub(lowest, o)))
    return Foot(heel, toe, o), best_height <= max_height, vel


@jit
def support_state(fz, flight, planted, low, soles, sx, sy):
    """The support rule (module docstring) of one frame: vertical total force ``fz``, flight
    threshold ``flight``, the feet planted together, each foot ``low`` (within the contact height),
    the sole points :data:`Soles` and the subpoint ``(sx, sy)``; returns a state code."""
    if not math.isfinite(fz):
        return INVALID
    if fz < flight:
        return FLIGHT
    if planted:
        return DOUBLE
    if low[0] != low[1]:  # one foot within the contact height: it carries the load
        return SINGLE_LEFT if low[0] else SINGLE_RIGHT
    dl = hull_distance(polygon(soles.x[0], soles.y[0], soles.n[0]), sx, sy)
    dr = hull_distance(polygon(soles.x[1], soles.y[1], soles.n[1]), sx, sy)
    if dl == 0.0 and dr == 0.0:
        return DOUBLE
    return SINGLE_RIGHT if dr < dl else SINGLE_LEFT  # a tie goes to the left


#: m; how far outside both soles the subpoint must lie for two skating feet to be in double support
#: (rule 0 of :func:`contact_support`): at a foot's lift-off or landing the kinematic centre of pressure
#: is off by several centimetres (as :data:`cfmest.method.flags.SUPPORT_TOLERANCE`)
SKATING_MARGIN = 0.05


@jit
def contact_support(fz, flight, speed, speeds, low, level, touch, soles, sx, sy, margin):
    """Mode "contact"'s support rule of one frame (docs/method.md §8), from each foot's own kinematics:
    ``low`` (lowest sole point within the contact height), ``level`` (least clearance within the height
    tolerance of the other foot's), ``touch`` (a sole point within the clearance of its rest height;
    all three from :func:`cfmest.method.contact.contact_feet`), the subpoint ``(sx, sy)`` and the sole
    points; ``speed`` is the feet's relative horizontal speed and ``speeds`` its bounds ``(max_speed,
    touch_speed)``.

    0. both feet touching the ground and level, moving relative to each other faster than
       ``max_speed`` but slower than ``touch_speed`` (soles on the ground do not slide: this is the
       kinematics' skating, or a foot lifting or landing): double support when the subpoint lies more
       than :data:`SKATING_MARGIN` outside both soles (neither foot alone can carry the wrench), else
       single support on the foot nearer to it;

    1. flight below ``flight`` (as :func:`support_state`);
    2. both feet low and slow relative to each other: **double support** when both are level (two
       soles on one ground, still relative to each other: standing, squatting, rising from a chair,
       landing on both feet, walking's double support); when one is held above the other, single
       support on the lower one, unless the subpoint lies more than ``margin`` outside that foot's
       sole polygon: one sole cannot carry a wrench whose centre of pressure is off it, so the
       higher foot bears on the ground too (double support);
    3. otherwise a foot that is not low, or not level while the other is, is off the ground and the
       other carries the load; both low and level but moving relative to each other (a swing foot
       passing the stance foot): :func:`support_state`'s subpoint rule.
    """
    if not math.isfinite(fz):
        return INVALID
    if fz < flight:
        return FLIGHT
    on0, on1 = low[0] and level[0], low[1] and level[1]
    if on0 and on1 and touch[0] and touch[1] and speeds[0] <= speed < speeds[1]:
        # both soles touch the ground, skating relative to each other: double support where neither
        # foot alone could carry the wrench, else the foot whose sole holds the subpoint
        dl = hull_distance(polygon(soles.x[0], soles.y[0], soles.n[0]), sx, sy)
        dr = hull_distance(polygon(soles.x[1], soles.y[1], soles.n[1]), sx, sy)
        if dl > SKATING_MARGIN and dr > SKATING_MARGIN:
            return DOUBLE
        return SINGLE_RIGHT if dr < dl else SINGLE_LEFT
    slow = speed < speeds[0]
    if low[0] and low[1] and slow:
        if on0 and on1:
            return DOUBLE
        k = 0 if on0 else 1
        d = hull_distance(polygon(soles.x[k], soles.y[k], soles.n[k]), sx, sy)
        if d > margin:
            return DOUBLE
        return SINGLE_LEFT if k == 0 else SINGLE_RIGHT
    if on0 != on1:
        return SINGLE_LEFT if on0 else SINGLE_RIGHT
    return support_state(fz, flight, False, low, soles, sx, sy)


@jit
def nearer_foot(soles, sx, sy):
    """The foot whose sole polygon's vertex mean is nearer the subpoint (a tie or NaN: the left, as
    ``np.argmin``)."""
    near, side_near = math.inf, 0
    for side in range(2):
        hx, hy, m = polygon(soles.x[side], soles.y[side], soles.n[side])
        cx, cy = hx[:m].mean() - sx, hy[:m].mean() - sy
        dc = math.sqrt(cx * cx + cy * cy)
        if dc < near or side == 0:
            near, side_near = dc, side
    return side_near
