"""Inverse dynamics with measured ground loads (``cfmest id``), OpenSim-compatible output.

Pipeline: motion → coordinates (SI) → zero-lag low-pass → quintic-spline
derivatives → coordinate map → RNEA with every measured external force applied
at its point (world frame) → coordinate forces ``Φ'ᵀ τ`` → a table whose
columns are OpenSim's (``<coordinate>_moment`` for rotational coordinates,
``<coordinate>_force`` for translational and coupled ones), dependent coordinates
of coupler constraints included, each coordinate's own generalised force.

The root residual (:func:`root_residual`): the wrench the root joint (the pelvis of an OpenSim
model, a free flyer) must supply beyond the measured loads. Its generalised forces are
``τ_r = J_rᵀ W`` with ``J_r`` the root degrees of freedom's columns of the root body's Jacobian
(world-aligned, at the root body's origin), so the residual wrench is ``W = (J_rᵀ)⁺ τ_r``: for a
six-DoF root all of the wrench the loads leave unbalanced, ``m (c̈ − g)`` minus the measured
loads, about the root body's origin (for a root with fewer DoFs, the part along them). With the
right loads it is the kinematic and measurement error; without loads it is the whole ground
reaction, about the body weight.
"""
from __future__ import annotations

from typing import Any

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..method.dynamics import inverse_dynamics
from ..method.tables import generalized_force_labels, generalized_force_table  # noqa: F401 (the one builder)
from ..errors import InputError
from ..osim.loads import MeasuredWrench, read_external_loads, read_measured_loads
from ..osim.storage import Table
from ..motion.kinematics import FilterSpec
from ..model.model import Model
from ..motion.motion import MotionState, motion_kinematics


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
    return inverse_dynamics_report(model, motion, loads_xml, spec).table


# ---------------------------------------------------------------------------- root residual
def root_chain(model: Model) -> tuple[list[int], int]:
    """``(joints, root body joint)``: the joints from the ground to the first body with mass (an
    OpenSim root's chain of one-DoF joints through massless bodies, or one free flyer), and the
    last of them, which moves the root body. ``([], 0)`` when the model has no joint."""
    pm = model.model
    if pm.njoints < 2:
        return [], 0
    chain, j = [1], 1
    while pm.inertias[j].mass <= 1e-9:
        kids = [k for k in range(j + 1, pm.njoints) if pm.parents[k] == j]
        if len(kids) != 1:
            break
        j = kids[0]
        chain.append(j)
    return chain, j


@dataclass(frozen=True, eq=False)
class RootResidual:
    """The root's residual wrench over a motion (module docstring), ground-frame axes.

    Attributes:
        body: the root body (e.g. ``pelvis``).
        time: (N,) s.
        force: (N, 3) N. moment: (N, 3) N m, about the root body's origin.
        body_weight: N, the model's weight (for the fractions).
        loads: what was applied: the loads file, or "" for none.
    """

    body: str
    time: np.ndarray = field(repr=False)
    force: np.ndarray = field(repr=False)
    moment: np.ndarray = field(repr=False)
    body_weight: float
    loads: str = ""

    def _stat(self, x: np.ndarray, peak: bool) -> float:
        n = np.linalg.norm(x, axis=1)
        n = n[np.isfinite(n)]
        if not len(n):
            return math.nan
        return float(n.max() if peak else n.mean())

    @property
    def force_mean(self) -> float:
        """N, the mean over the frames of ``|F|``."""
        return self._stat(self.force, False)

    @property
    def force_peak(self) -> float:
        """N, the largest ``|F|``."""
        return self._stat(self.force, True)

    @property
    def moment_mean(self) -> float:
        """N m, the mean of ``|M|``."""
        return self._stat(self.moment, False)

    @property
    def moment_peak(self) -> float:
        """N m, the largest ``|M|``."""
        return self._stat(self.moment, True)

    def line(self) -> str:
        """One line: mean and peak of the residual force and moment, the force also in body weights."""
        bw = self.body_weight if self.body_weight > 0 else math.nan
        return (f"{self.body} residual: force mean {self.force_mean:.1f} N, peak {self.force_peak:.1f} N "
                f"({self.force_mean / bw:.2f} / {self.force_peak / bw:.2f} body weight); moment mean "
                f"{self.moment_mean:.1f} N·m, peak {self.moment_peak:.1f} N·m")

    def to_dict(self) -> dict:
        def num(x):
            return x if math.isfinite(x) else None

        bw = self.body_weight
        return {"body": self.body, "loads": self.loads or None, "frames": len(self.time),
                "force_mean_N": num(self.force_mean), "force_peak_N": num(self.force_peak),
                "moment_mean_Nm": num(self.moment_mean), "moment_peak_Nm": num(self.moment_peak),
                "force_mean_bw": num(self.force_mean / bw) if bw > 0 else None,
                "force_peak_bw": num(self.force_peak / bw) if bw > 0 else None}


def root_residual(model: Model, q: np.ndarray, tau: np.ndarray, time=None, loads: str = "") -> RootResidual | None:
    """The root's residual wrench ``W = (J_rᵀ)⁺ τ_r`` (module docstring) from the joint torques ``tau``
    (N, nv) of :func:`~cfmest.method.dynamics.inverse_dynamics` at configurations ``q`` (N, nq).
    None when the root has no degree of freedom (a model welded to the ground)."""
    chain, last = root_chain(model)
    pm = model.model
    cols = [i for j in chain for i in range(pm.joints[j].idx_v, pm.joints[j].idx_v + pm.joints[j].nv)]
    if not cols:
        return None
    q, tau = np.atleast_2d(np.asarray(q, float)), np.atleast_2d(np.asarray(tau, float))
    d = pm.createData()
    W = np.full((len(q), 6), np.nan)
    for i in np.flatnonzero(np.isfinite(q).all(axis=1) & np.isfinite(tau).all(axis=1)).tolist():
        pin.computeJointJacobians(pm, d, q[i])
        J = pin.getJointJacobian(pm, d, last, pin.LOCAL_WORLD_ALIGNED)[:, cols]
        W[i] = np.linalg.lstsq(J.T, tau[i, cols], rcond=None)[0]
    body = next((f.name for f in pm.frames if f.type == pin.FrameType.BODY and f.parentJoint == last), pm.names[last])
    weight = model.total_mass * float(np.linalg.norm(pm.gravity.linear))
    t = np.arange(len(q), dtype=float) if time is None else np.asarray(time, float)
    return RootResidual(body, t, W[:, :3], W[:, 3:], weight, str(loads or ""))


def root_body(model: Model) -> str:
    """The name of the root body (:func:`root_chain`)."""
    _, last = root_chain(model)
    pm = model.model
    return next((f.name for f in pm.frames if f.type == pin.FrameType.BODY and f.parentJoint == last), "")


def measured_residual(model: Model, state: MotionState, measured) -> RootResidual | None:
    """The root residual (:func:`root_residual`) of measured loads (a path or
    :class:`~cfmest.osim.loads.MeasuredLoads`, ExternalLoads or plain GRF) on a motion state: every load
    applied to the root body, as the root's residual does not depend on which body a load acts on
    (the root's degrees of freedom move the whole body rigidly: their Jacobian columns are the same
    for every body); zero load outside the file's record."""
    measured = read_measured_loads(measured)
    body = root_body(model)
    if not body:
        return None
    f = p = t = None
    for w in measured.wrenches.values():
        fi, pi, ti = interpolate_wrench(w, state.time)
        if f is None:
            f, p, t = fi, pi, ti
        else:  # about the first point
            f, t = f + fi, t + ti + np.cross(pi - p, fi)
    loads = {} if f is None or p is None or t is None else {body: (f, np.nan_to_num(p), np.nan_to_num(t))}
    tau = inverse_dynamics(model, state.q, state.v, state.a, loads)
    return root_residual(model, state.q, tau, state.time, measured.path)


@dataclass(frozen=True, eq=False)
class InverseDynamicsReport:
    """``cfmest id``'s result: the generalised forces, the root residual and how the loads fit the feet."""

    table: Table
    residual: RootResidual | None
    fit: Any = None  #: :class:`cfmest.app.plate_fit.LoadsFit` of the loads (None without loads)


def inverse_dynamics_report(model: Model, motion, loads=None, spec: FilterSpec | None = None) -> InverseDynamicsReport:
    """Inverse dynamics of a motion with measured loads (an ExternalLoads path or
    :class:`~cfmest.osim.loads.MeasuredLoads`, or None), the root residual and the loads' fit to the
    feet (:func:`cfmest.app.plate_fit.check_loads`: systematic mix-ups raise, a few misfitting frames
    warn).

    Warns:
        Without loads: the residual is the whole ground reaction (its mean in body weights).

    Raises:
        InputError: loads that do not fit the motion (swapped feet, millimetres, a wrong up axis, loads
            of another motion), naming the loads file.
    """
    from .plate_fit import check_loads

    state = motion_kinematics(model, motion, FilterSpec() if spec is None else spec)
    fit = None
    if loads is None:
        body = {}
    else:
        loads = read_measured_loads(loads)
        body = measured_body_loads(model, loads, state.time)
        fit = check_loads(model, loads, state.time, state.q, applied=True)
    tau = inverse_dynamics(model, state.q, state.v, state.a, body)
    table = generalized_force_table(model, state.time, model.coordinate_forces(state.c, tau))
    residual = root_residual(model, state.q, tau, state.time, "" if loads is None else loads.path)
    if loads is None and residual is not None and model.feet:
        name = getattr(motion, "path", None) or (motion if isinstance(motion, (str, Path)) else "motion")
        warnings.warn(f"{name}: no loads (--loads): the {residual.body} residual is the whole ground reaction, mean "
                      f"{residual.force_mean:.0f} N = {residual.force_mean / residual.body_weight:.2f} body weight; "
                      "the joint moments are those of a body held by its root, not of a movement on the ground",
                      stacklevel=2)
    return InverseDynamicsReport(table, residual, fit)



def id_summary(report: InverseDynamicsReport, model: Model, motion, spec: FilterSpec) -> dict:
    """``<stem>_inverse_dynamics.json``: the inputs, the root residual and the loads' fit to the feet."""
    from dataclasses import asdict

    return {"model": {"name": model.name, "source": model.source, "mass_kg": model.total_mass},
            "motion": str(motion), "loads": None if report.fit is None else report.fit.path,
            "frames": len(report.table.time), "filter": asdict(spec),
            "residual": None if report.residual is None else report.residual.to_dict(),
            "loads_fit": None if report.fit is None else report.fit.to_dict()}
