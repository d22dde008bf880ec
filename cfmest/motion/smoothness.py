"""Is a motion already smooth? Choosing the low-pass filter instead of filtering twice.

OpenSim's residual reduction (RRA) and computed muscle control (CMC) write
coordinates that come out of a forward simulation: smooth and dynamically
consistent. Low-passing them again at the 6 Hz meant for inverse-kinematics
output removes real content (heel-strike transients) and breaks that
consistency: on subject01 walk1 the total vertical force error rises from 8.0
to 18.1 N, the per-foot vertical error to 19.6 / 13.1 N. So the motion is
inspected first (:func:`assess`):

1. **What it says it is.** OpenSim's Kinematics analysis (which RRA, CMC and
   the AnalyzeTool run) writes ``<name>_Kinematics_q.sto``; such a file is a
   simulation's output.
2. **What it is.** The fraction of the coordinates' acceleration power (second
   differences) above 12 Hz, median over the coordinates. Walking and running
   kinematics have next to no content there; differentiated measurement noise
   does. Measured: RRA walking 0.0000 (full cycle); IK walking at 60 Hz 0.36–0.49;
   IK running 0.82; the RRA files of the run (0.9 s) and of the short walk
   (0.5 s) are too short to measure and are found by rule 1. Below ``1 %`` the
   motion counts as smooth — two orders of magnitude from either group, not a
   fitted value. Records shorter than 1 s (about one gait cycle) get no
   measured verdict: their spectrum is too coarse.

``cfmest estimate`` / ``id`` / ``calibrate`` without ``--cutoff`` then skip the
filter for a smooth motion and say so on one line; ``--cutoff HZ`` (or 0) is
always obeyed.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: fraction of acceleration power above :data:`HIGH_HZ` below which a motion counts as smooth
SMOOTH_FRACTION = 0.01
HIGH_HZ = 12.0
#: s; shorter records get no measured verdict (a spectrum needs about one gait cycle)
MIN_DURATION = 1.0
_SIMULATION_OUTPUT = re.compile(r"_Kinematics_q\.sto$", re.I)


@dataclass(frozen=True)
class Smoothness:
    """Verdict on one motion.

    Attributes:
        smooth: already smooth: do not low-pass again.
        reason: one line saying why.
        high_fraction: median fraction of acceleration power above 12 Hz (NaN when not measurable).
    """

    smooth: bool
    reason: str
    high_fraction: float


def high_frequency_fraction(time, values) -> float:
    """Median over columns of the fraction of second-difference power above :data:`HIGH_HZ`
    (NaN when the record is shorter than :data:`MIN_DURATION` or sampled below ``2 · HIGH_HZ``)."""
    t = np.asarray(time, float)
    Y = np.asarray(values, float)
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    t, Y = t[keep], Y[keep]
    if len(t) < 16 or t[-1] - t[0] < MIN_DURATION:
        return math.nan
    dt = float(np.median(np.diff(t)))
    if not dt > 0 or 0.5 / dt <= HIGH_HZ:
        return math.nan
    A = np.diff(Y, 2, axis=0) / dt ** 2
    A = A - A.mean(axis=0)
    F = np.fft.rfftfreq(len(A), dt)
    P = np.abs(np.fft.rfft(A * np.hanning(len(A))[:, None], axis=0)) ** 2
    total = P[F > 0.5].sum(axis=0)
    ok = total > 0
    if not ok.any():
        return math.nan
    return float(np.median(P[F > HIGH_HZ][:, ok].sum(axis=0) / total[ok]))


def assess(table, path=None) -> Smoothness:
    """The verdict on a motion table (``path``: its file, for rule 1)."""
    name = Path(str(path if path is not None else getattr(table, "path", "") or "")).name
    frac = high_frequency_fraction(table.time, table.data)
    if _SIMULATION_OUTPUT.search(name):
        return Smoothness(True, f"{name} is the output of OpenSim's Kinematics analysis (RRA/CMC): already smooth",
                          frac)
    if math.isfinite(frac) and frac < SMOOTH_FRACTION:
        return Smoothness(True, f"{100 * frac:.2f} % of its acceleration power is above {HIGH_HZ:g} Hz: "
                                "already smooth", frac)
    return Smoothness(False, "", frac)
