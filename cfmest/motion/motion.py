"""Motions: coordinate trajectories read from OpenSim files, in SI units, on a model.

:func:`coordinates_from_table` turns a motion table into the model's
coordinate array ``c`` (frames × coordinates), converting degrees to radians
for rotational coordinates only (never translations, never coupled
coordinates — OpenSim's rule), refusing a motion that lacks a coordinate of
the model (unless :func:`with_defaults` fills it) and values that are plainly
in the wrong unit.

:func:`motion_kinematics` then filters and differentiates them
(:mod:`cfmest.motion.kinematics`) and maps them onto the model's joints
(:mod:`cfmest.model.coordinates`): the Pinocchio ``q, v, a`` every later step uses.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..osim.frames import as_table
from ..osim.storage import Table
from ..motion.kinematics import FilterSpec, differentiate
from ..model.model import Model
from ..model.units import (DEGREES_EVIDENCE_RAD, MAX_PLAUSIBLE_RADIANS, bounded_range, check_sampling,
                           root_coordinates)

__all__ = ["DEGREES_EVIDENCE_RAD", "MAX_PLAUSIBLE_RADIANS", "root_coordinates"]  # re-exported (cfmest.model.units)

class ExtrapolationWarning(UserWarning):
    """A motion goes outside the model's coordinate ranges."""


@dataclass(frozen=True)
class MotionState:
    """Model state over a motion.

    Attributes:
        time: (N,) s.
        c, cd, cdd: coordinates and their derivatives (N, nc), SI.
        q, v, a: Pinocchio joint positions, velocities, accelerations (N, nq/nv).
    """

    time: np.ndarray
    c: np.ndarray
    cd: np.ndarray
    cdd: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def __len__(self):
        return self.time.shape[0]


def _check_units(model: Model, table: Table, present: list[str], warn: bool) -> None:
    """Refuse degrees in a file that says radians; warn about radians in a file that says degrees.

    Rules (rotational coordinates only):

    * file says radians and a value exceeds :data:`MAX_PLAUSIBLE_RADIANS` (4 pi): error;
    * file says radians and a joint coordinate (not of the ground-pelvis joint) with a
      bounded range lies more than :data:`DEGREES_EVIDENCE_RAD` outside that range,
      while the same values read as degrees lie inside it (+5 %) and they span more than the
      range (no offset or sign brings them inside it in radians): error, degrees;
    * the same, but the values with the opposite sign lie inside the range: error, a motion
      with another sign convention (another model's; e.g. OpenCap's knee flexion is positive,
      gait2354's negative);
    * file says degrees and every joint angle stays within +-pi (degrees, i.e. the
      joints hardly move): warning, as radians would look like that.

    Limit: degrees that are small numbers inside the model's ranges in radians
    (every |value| below about 2, e.g. a trial with little motion) cannot be told
    from radians, and a still trial in degrees cannot be told from radians.
    """
    cmap = model.cmap
    assert cmap is not None  # only models with OpenSim coordinates come here
    rot = [n for n in present if cmap.motion_types[cmap.index(n)] == "rotational"]
    if not rot:
        return
    root = root_coordinates(model)
    if not table.in_degrees:
        says = ("the file says inDegrees=no" if table.in_degrees is False
                else "the file has no inDegrees line, so it is read as radians")
        for name in rot:
            col = np.asarray(table.column(name), float)
            peak = float(np.max(np.abs(col)))
            if peak > MAX_PLAUSIBLE_RADIANS:
                raise InputError(f"column {name!r} reaches {peak:.1f}, implausible in radians: "
                                 f"{says} but the values look like degrees", table.path)
        for name in rot:
            if name in root or cmap.ranges is None:
                continue
            lo, hi = (float(x) for x in cmap.ranges[cmap.index(name)])
            if not bounded_range(lo, hi):
                continue
            col = np.asarray(table.column(name), float)
            excess = max(lo - float(col.min()), float(col.max()) - hi, 0.0)
            if excess <= DEGREES_EVIDENCE_RAD:
                continue
            tol = 1e-6 + 0.05 * (hi - lo)
            span = f"column {name!r} spans {col.min():.3g} to {col.max():.3g} rad, {excess:.2f} rad outside the " \
                   f"model's range [{lo:.3g}, {hi:.3g}] rad"
            as_deg = np.deg2rad(col)
            if (float(col.max() - col.min()) > hi - lo + tol and as_deg.min() >= lo - tol
                    and as_deg.max() <= hi + tol):
                raise InputError(f"{span} but inside it if read as degrees: {says} but the values look like degrees",
                                 table.path)
            if -float(col.max()) >= lo - tol and -float(col.min()) <= hi + tol:
                raise InputError(f"{span} but inside it with the opposite sign: a motion with another sign "
                                 "convention for this joint (made for another model?)", table.path)
        return
    joints = [n for n in rot if n not in root] or rot
    peak = max(float(np.max(np.abs(table.column(n)))) for n in joints)
    if warn and peak <= np.pi:
        warnings.warn(f"{table.path}: every joint angle stays within +-{peak:.2g} degrees (the file says inDegrees=yes); "
                      "if the values are radians, the header should say inDegrees=no", stacklevel=3)


#: A dependent coordinate's column may differ from its coupler's value by this much (rad or m)
#: before the motion is said not to satisfy the model's constraint (files hold ~8 digits;
#: OpenSim's assembly accuracy is 1e-5 or better).
COUPLING_TOLERANCE = 1e-4


def _locked(model: Model) -> frozenset[str]:
    """Coordinates the model locks (a motion need not hold them)."""
    return frozenset(model.locked_coordinates)


def with_defaults(model: Model, table: Table) -> Table:
    """The motion with every unlocked coordinate it lacks added as a column held at the model's default.

    This is what ``--allow-missing-coordinates`` does: without it a missing coordinate is an error
    (:func:`coordinates_from_table`). One warning names the coordinates held.
    """
    import dataclasses

    cmap = model.cmap
    if cmap is None:
        return table
    missing = [n for n in cmap.coordinates if n not in table.columns]
    if not missing:
        return table
    warnings.warn(f"{table.path}: coordinates not in the motion, held at their defaults: {', '.join(missing)}",
                  stacklevel=2)
    vals = []
    for n in missing:
        k = cmap.index(n)
        d = float(cmap.defaults[k])
        vals.append(np.rad2deg(d) if table.in_degrees and cmap.motion_types[k] == "rotational" else d)
    data = np.hstack([table.data, np.tile(vals, (len(table.time), 1))])
    return dataclasses.replace(table, columns=table.columns + tuple(missing), data=data)


def _check_dependents(model: Model, table: Table, c: np.ndarray) -> None:
    """Warn when a dependent coordinate's column disagrees with its coupler (the model's value is used)."""
    cmap = model.cmap
    assert cmap is not None  # only models with OpenSim coordinates come here
    present = [(i, d) for i, d in enumerate(cmap.dependents) if d.name in table.columns]
    if not present:
        return
    expected = cmap.dependent_values(c)
    for i, d in present:
        col = np.asarray(table.column(d.name), float)
        if table.in_degrees and d.motion_type == "rotational":  # OpenSim converts rotational columns only
            col = np.deg2rad(col)
        err = np.abs(col - expected[:, i])
        if table.in_degrees and d.motion_type != "translational":
            # a coupled angle (OpenSim keeps it as it is) may be written in degrees like the other angles
            # (OpenSim's own IK output does): either unit agrees
            err = np.minimum(err, np.abs(np.deg2rad(col) - expected[:, i]))
        worst = int(np.argmax(err)) if len(err) else 0
        if len(err) and not err[worst] <= COUPLING_TOLERANCE:
            warnings.warn(f"{table.path}: column {d.name!r} differs from its coupling to "
                          f"{cmap.coordinates[d.independent]!r} by up to {err[worst]:.3g} (at t = {table.time[worst]:g} s): "
                          "the motion does not satisfy the model's constraint; the model's coupling is used", stacklevel=3)


def coordinates_from_table(model: Model, table: Table, warn: bool = True) -> np.ndarray:
    """The model's coordinates over a motion table, SI units, shape (N, nc).

    Degrees are converted for rotational coordinates only, OpenSim's rule (translational and
    coupled columns are in their own units). Columns of dependent coordinates (coupler
    constraints) are checked against the coupling and otherwise not used: the dependent
    coordinates follow their independent ones. Columns that are not coordinates of the model
    are ignored (one warning names them).

    Raises:
        InputError: No model coordinate in the file; an unlocked coordinate of the model
            missing from it (:func:`with_defaults` holds such coordinates at their defaults,
            ``--allow-missing-coordinates`` on the command line); or rotational values that
            look like degrees in a file that says radians (naming file and column; see
            :func:`_check_units` for the rules and their limits).

    Warns:
        UserWarning: unknown columns, dependent columns that disagree with their coupling,
            or values that look like radians in a file that says degrees.
        ExtrapolationWarning: coordinates beyond the model's ranges by more than 5 %.
    """
    if model.cmap is None:
        raise InputError("motion files drive converted OpenSim models; free-flyer models take q, v, a arrays", table.path)
    cmap = model.cmap
    present = [n for n in cmap.coordinates if n in table.columns]
    if not present:
        raise InputError(f"none of the model's coordinates are columns of the motion (model: {_some(cmap.coordinates)}; "
                         f"file: {_some(table.columns)})", table.path)
    locked = _locked(model)
    missing = [n for n in cmap.coordinates if n not in table.columns and n not in locked]
    if missing:
        raise InputError(f"the motion lacks {len(missing)} coordinate(s) of the model: {_some(missing, 8)} "
                         "(--allow-missing-coordinates holds them at their defaults)", table.path)
    known = set(cmap.coordinates) | {d.name for d in cmap.dependents}
    unknown = [n for n in table.columns if n not in known]
    if unknown and warn:
        warnings.warn(f"{table.path}: columns that are not coordinates of the model, ignored: {_some(unknown, 8)}",
                      stacklevel=2)
    _check_units(model, table, present, warn)
    c = np.tile(cmap.defaults, (len(table.time), 1))
    in_deg = bool(table.in_degrees)
    for name in present:
        k = cmap.index(name)
        col = np.asarray(table.column(name), float)
        if cmap.motion_types[k] == "rotational" and in_deg:
            col = np.deg2rad(col)
        c[:, k] = col
    if warn:
        _check_dependents(model, table, c)
    if warn and cmap.ranges is not None:
        lo, hi = cmap.ranges[:, 0], cmap.ranges[:, 1]
        tol = 1e-6 + 0.05 * (hi - lo)
        out = [cmap.coordinates[k] for k in range(cmap.nc) if np.any(c[:, k] < lo[k] - tol[k]) or np.any(c[:, k] > hi[k] + tol[k])]
        if out:
            warnings.warn(f"{table.path}: motion leaves the model's coordinate ranges (by more than 5 % of the range) for: "
                          f"{', '.join(out)}", ExtrapolationWarning, stacklevel=2)
    return c


def _some(names, n: int = 6) -> str:
    """The first ``n`` names, comma-separated, with a count of the rest."""
    names = list(names)
    if not names:
        return "(none)"
    more = f", ... ({len(names) - n} more)" if len(names) > n else ""
    return ", ".join(names[:n]) + more


def _merge_coincident(t: np.ndarray):
    """Drop samples closer than 1e-6 of the median interval to the previous kept one
    (OpenSim's RRA writes its last frame twice, 6e-14 s apart)."""
    t = np.asarray(t, float)
    if len(t) < 3:
        return t, np.ones(len(t), bool)
    tol = 1e-6 * float(np.median(np.diff(t)))
    keep = np.ones(len(t), bool)
    keep[1:] = np.diff(t) > tol
    return t[keep], keep


def motion_kinematics(model: Model, motion, spec: FilterSpec = FilterSpec(),
                      times=None, in_degrees: bool | None = None) -> MotionState:
    """Filtered, differentiated model state over a motion (method.md §K).

    Args:
        model: A converted OpenSim model.
        motion: The coordinates over time: a :class:`~cfmest.osim.storage.Table`, the path of a
            ``.mot``/``.sto`` file, a pandas DataFrame (a ``time`` column or an index named ``time``,
            one column per coordinate) or an ``opensim.TimeSeriesTable``
            (:func:`cfmest.osim.frames.as_table`); the same numbers give the same state, bit for bit.
        spec: Low-pass filter applied to the coordinates before differentiation.
        times: Output times (default: the file's frames), inside the data's range.
        in_degrees: Whether the angles are in degrees: required for a DataFrame (unless its
            ``attrs["inDegrees"]`` says), otherwise checked against what the file or table says.

    Raises:
        InputError: A motion of another type (naming it), a DataFrame without time or unit, and
            every problem of the coordinates (:func:`coordinates_from_table`).
    """
    table = as_table(motion, in_degrees)
    check_sampling(table.time, table.path or None)
    c_raw = coordinates_from_table(model, table)
    t, keep = _merge_coincident(table.time)
    if not keep.all():
        warnings.warn(f"{table.path}: {int((~keep).sum())} frame(s) less than a millionth of the sampling "
                      "interval after the previous one were dropped", stacklevel=2)
        c_raw = c_raw[keep]
    if times is None and not keep.all():
        times = t
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            kin = differentiate(t, c_raw, spec, times)
    except InputError as exc:
        if exc.path is None:
            raise InputError(exc.message, table.path) from None
        raise
    for w in caught:  # name the file in the kinematics' warnings (uneven sampling...)
        msg = str(w.message)
        if table.path and not msg.startswith(table.path):
            msg = f"{table.path}: {msg}"
        warnings.warn(msg, w.category, stacklevel=2)
    q, v, a = model.state(kin.q, kin.qd, kin.qdd)
    return MotionState(kin.time, kin.q, kin.qd, kin.qdd, q, v, a)
