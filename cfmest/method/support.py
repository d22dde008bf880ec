"""Support state: flight, left, right or double support, per frame (docs/method.md §3), its
thresholds and the ground plane's axes. The rule runs in the kernel (:func:`cfmest.method.kernel.support_state`).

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
