"""Inverse dynamics with measured ground loads (``cfmest id``), OpenSim-compatible output.

Pipeline: motion → coordinates (SI) → zero-lag low-pass → quintic-spline
derivatives → coordinate map → RNEA with every measured external force applied
at its point (world frame) → coordinate forces ``Φ'ᵀ τ`` → a table whose
columns are OpenSim's (``<coordinate>_moment`` for rotational coordinates,
``<coordinate>_force`` for translational and coupled ones), dependent coordinates
of coupler constraints included, each coordinate's own generalised force.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..method.dynamics import inverse_dynamics
from ..errors import InputError
from ..osim.loads import MeasuredWrench, read_external_loads, read_measured_loads
from ..osim.storage import Table
from ..motion.kinematics import FilterSpec
from ..model.model import Model
from ..motion.motion import MotionState, motion_kinematics


def generalized_force_labels(model: Model) -> tuple[str, ...]:
    """OpenSim's inverse-dynamics column names for :attr:`Model.output_coordinates`:
    ``<coordinate>_moment`` for rotational coordinates, ``<coordinate>_force`` for
    translational and coupled ones (as OpenSim's ``InverseDynamicsTool`` labels them)."""
    if model.cmap is None:
        return tuple(f"{n}_moment" for n in model.coordinates)
    return tuple(f"{n}_moment" if mt == "rotational" else f"{n}_force"
                 for n, mt in zip(model.cmap.all_coordinates, model.cmap.all_motion_types))


def generalized_force_table(model: Model, time, forces, name: str = "Inverse Dynamics Generalized Forces") -> Table:
    """A table of generalised forces on :attr:`Model.output_coordinates` (``forces``: (N, n)) with OpenSim's
    column names, in OpenSim's column order (its multibody-tree order) when the model knows it."""
    labels = generalized_force_labels(model)
    forces = np.asarray(forces, float)
    order = list(range(len(labels)))
    if model.multibody_order and sorted(model.multibody_order) == sorted(model.output_coordinates):
        index = {n: i for i, n in enumerate(model.output_coordinates)}
        order = [index[n] for n in model.multibody_order]
    return Table(time=time, columns=tuple(labels[i] for i in order), data=forces[:, order], name=name,
                 in_degrees=False)


def interpolate_wrench(w: MeasuredWrench, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured force, point and torque linearly interpolated to ``times`` (zero outside the record)."""
    def lerp(Y):
        return np.stack([np.interp(times, w.time, Y[:, i], left=0.0, right=0.0) for i in range(3)], axis=1)

    return lerp(w.force), lerp(w.point), lerp(w.torque)


def coordinate_forces_with_loads(model: Model, state: MotionState,
                                 loads: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> np.ndarray:
    """Generalised forces on the coordinates (N, nc) with world-frame loads per body."""
    tau = inverse_dynamics(model, state.q, state.v, state.a, loads)
    return model.coordinate_forces(state.c, tau)


def check_load_bodies(model: Model, loads_xml) -> None:
    """Raise unless every enabled ExternalForce of an ExternalLoads document (its path, or a
    :class:`~cfmest.osim.loads.MeasuredLoads`) acts on a body of the model.

    Raises:
        InputError: naming the document, the line of the force and the body.
    """
    document = getattr(loads_xml, "document", None)
    if document is None:
        document = read_external_loads(loads_xml)
    loads_xml = getattr(loads_xml, "path", loads_xml)
    for force in document.forces:
        if not model.model.existFrame(force.applied_to_body):
            feet = ", ".join(model.feet[s].geometry.body for s in ("left", "right")) if model.feet else "none"
            raise InputError(f"ExternalForce {force.name!r} is applied to body {force.applied_to_body!r}, which the "
                             f"model does not have (its feet are {feet})", loads_xml, force.line)


def measured_body_loads(model: Model, measured, times: np.ndarray) -> dict[str, tuple]:
    """World-frame loads per body, ``{body: (force, point, torque)}`` each (N, 3), of measured loads (an
    ExternalLoads path or :class:`~cfmest.osim.loads.MeasuredLoads`) at ``times``; several forces on one body
    are combined (OpenSim sums them). Warns when the loads do not cover the times."""
    measured = read_measured_loads(measured)  # read once (a MeasuredLoads is passed through)
    check_load_bodies(model, measured)
    wrenches, loads_xml = measured.wrenches, measured.path
    loads: dict[str, tuple] = {}
    t_lo = min((float(w.time[0]) for w in wrenches.values()), default=None)
    t_hi = max((float(w.time[-1]) for w in wrenches.values()), default=None)
    if t_lo is not None and t_hi is not None and len(times) and (times[0] < t_lo - 1e-9 or times[-1] > t_hi + 1e-9):
        warnings.warn(f"{loads_xml}: the loads cover {t_lo:g} to {t_hi:g} s but the motion runs from "
                      f"{times[0]:g} to {times[-1]:g} s; no load is applied outside", stacklevel=3)
    for w in wrenches.values():
        f, p, t = interpolate_wrench(w, times)
        if w.body in loads:
            f0, p0, t0 = loads[w.body]
            # two forces on one body: combine about the origin, report at the first point
            t = t0 + t + np.cross(p - p0, f)
            f, p = f0 + f, p0
        loads[w.body] = (f, p, t)
    return loads


def run_inverse_dynamics(model: Model, motion, loads_xml: str | Path | None = None,
                         spec: FilterSpec = FilterSpec()) -> Table:
    """``cfmest id``: inverse dynamics of a motion with the measured loads of an ExternalLoads XML
    (its path, or a :class:`~cfmest.osim.loads.MeasuredLoads`)."""
    state = motion_kinematics(model, motion, spec)
    loads = {} if loads_xml is None else measured_body_loads(model, loads_xml, state.time)
    return generalized_force_table(model, state.time, coordinate_forces_with_loads(model, state, loads))
