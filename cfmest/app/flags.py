"""The plausibility flags of an estimate, for the command line's outputs: the method layer's
:mod:`cfmest.method.flags` (one implementation; :attr:`cfmest.method.estimator.Estimate.flags` in Python)."""
from __future__ import annotations

from ..method.flags import (COP_MAX_OUTSIDE, COP_MIN_LOAD, FLAGS, MAX_PULL, SUPPORT_TOLERANCE, FrameFlags,
                            foot_placements, frame_flags, hull_distance, sole_points)

__all__ = ["COP_MAX_OUTSIDE", "COP_MIN_LOAD", "FLAGS", "MAX_PULL", "SUPPORT_TOLERANCE", "FrameFlags", "foot_placements",
           "frame_flags", "hull_distance", "sole_points"]
