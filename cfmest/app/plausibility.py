"""Physical plausibility of the inputs: a model and a motion no human (or human with exoskeleton) has.

Checked before anything is estimated; each failed check is one :class:`InputError` line
naming the file, the coordinate, the time and the limit (docs/flags.md). The limits are
physical, with a wide margin over the fastest human movement, so that they never fire on
real motion capture but always on a unit error or a corrupted cell:

* every coordinate value within :data:`MAX_ABS_VALUE` (a corrupted cell such as ``1e300``
  overflows the filter and the spline);
* translations (the pelvis' position) faster than :data:`MAX_SPEED` m/s: the fastest
  sprinters reach 12.4 m/s, and millimetres read as metres move the pelvis at ~1000 m/s;
* translational accelerations above :data:`MAX_ACCELERATION` (200 g): landing from a drop
  jump peaks near 10 g at the pelvis; differentiated noise of unfiltered running IK at 60 Hz
  reaches ~25 g;
* joint angular speeds above :data:`MAX_ANGULAR_SPEED`: a baseball pitcher's shoulder,
  the fastest human joint rotation, reaches ~130 rad/s (7500 deg/s);
* a model mass outside :data:`cfmest.model.model.MASS_RANGE` (error; a warning outside
  :data:`cfmest.model.model.HUMAN_MASS_RANGE`): :func:`cfmest.model.model.check_model_mass`, run
  once, by the estimator that the model is given to.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError

#: |value| of any coordinate (m or degrees/radians) beyond which a cell is corrupted
MAX_ABS_VALUE = 1e5
#: m/s, translational coordinates
MAX_SPEED = 15.0
#: m/s², translational coordinates (~200 g)
MAX_ACCELERATION = 2000.0
#: rad/s, rotational coordinates
MAX_ANGULAR_SPEED = 200.0
def check_motion_table(model, table) -> None:
    """Refuse coordinate values beyond :data:`MAX_ABS_VALUE` (before any arithmetic on them)."""
    coords = set(model.coordinates)
    with np.errstate(invalid="ignore"):
        big = np.abs(table.data) > MAX_ABS_VALUE
    for j, name in enumerate(table.columns):
        if name in coords and big[:, j].any():
            i = int(np.argmax(big[:, j]))
            raise InputError(f"coordinate {name!r} is {table.data[i, j]:g} at time {table.time[i]:g} s, beyond "
                             f"any physical value (limit {MAX_ABS_VALUE:g}): a corrupted cell?", table.path)


def check_motion_state(model, state, path) -> None:
    """Refuse non-finite kinematics and speeds or accelerations no human reaches (module docstring)."""
    cmap = model.cmap
    names = model.coordinates
    types = cmap.motion_types if cmap is not None else ("",) * len(names)
    where = path or None
    for label, arr in (("value", state.c), ("velocity", state.cd), ("acceleration", state.cdd)):
        bad = ~np.isfinite(arr)
        if bad.any():
            i, k = np.argwhere(bad)[0]
            raise InputError(f"coordinate {names[k]!r}: its {label} is not finite at time {state.time[i]:g} s "
                             "after filtering and differentiation (a corrupted or extreme cell?)", where)
    for k, (name, kind) in enumerate(zip(names, types)):
        if kind == "translational":
            _limit(state, k, name, np.abs(state.cd[:, k]), MAX_SPEED, "speed", "m/s",
                   "no human moves that fast" + _why_fast(state, k, MAX_SPEED, "are the translations in millimetres?"),
                   where)
            _limit(state, k, name, np.abs(state.cdd[:, k]), MAX_ACCELERATION, "acceleration", "m/s²",
                   "no human movement reaches that (about 200 g)", where)
        elif kind == "rotational":
            _limit(state, k, name, np.abs(state.cd[:, k]), MAX_ANGULAR_SPEED, "angular speed", "rad/s",
                   "faster than any human joint (a pitcher's shoulder: ~130 rad/s)"
                   + _why_fast(state, k, MAX_ANGULAR_SPEED, "wrong units?"), where)


def _why_fast(state, k, limit, units: str) -> str:
    """The likely cause of a speed above ``limit``: the unit (``units``) when the coordinate's whole excursion
    over the motion's duration is itself that fast; else the differentiation (noise or a jump in the values,
    amplified by a low-pass cut-off too high for the data, or no filter)."""
    c, t = state.c[:, k], state.time
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    mean = float(np.ptp(c)) / duration if duration > 0 else np.inf
    if mean > limit:
        return f"; {units}"
    return (f"; its values change by {np.ptp(c):.3g} over the {duration:.3g} s motion, so the peak comes from "
            "differentiating noise or a jump in them: lower the low-pass cut-off (--cutoff) or check the data "
            "near that time")


def _limit(state, k, name, values, limit, what, unit, why, where):
    if len(values) and float(values.max()) > limit:
        i = int(np.argmax(values))
        raise InputError(f"coordinate {name!r}: {what} {values[i]:.4g} {unit} at time {state.time[i]:g} s exceeds "
                         f"{limit:g} {unit}: {why}", where)
