"""AddBiomechanics subject files (``.b3d``): the model, coordinates and ground forces they hold.

A ``.b3d`` file (read with ``nimblephysics.biomechanics.SubjectOnDisk``, the
optional ``b3d`` extra) holds the subject's scaled OpenSim model as text, and per
trial and frame the coordinates ``pos`` with their velocities ``vel`` and
accelerations ``acc`` (named by the model's coordinates, SI units), the raw
force-plate forces, centres of pressure and torques (world frame), and the
residual norms the processing reported.

:func:`read_trial` returns one trial as a :class:`B3dTrial`: the cfmest
:class:`~cfmest.model.Model` of the file's own model, the
:class:`~cfmest.motion.MotionState` from the file's own ``pos, vel, acc`` (no
re-differentiation, no filter), and the measured loads per foot. ``cfmest estimate
SUBJECT.b3d`` estimates each trial as any other (:func:`cfmest.app.job.b3d_jobs`): its
coordinates (:meth:`B3dTrial.table`) filtered and differentiated like any motion (the
file's own accelerations only with ``--b3d-accelerations``), compared with the plates'
loads (:meth:`B3dTrial.measured_loads`) over the assigned frames.

Force plates are not feet: a plate may carry one foot, then the other. Each
plate's load is given, frame by frame, to the foot whose sole segment (heel to
toe, on the ground) is nearest to the plate's centre of pressure; a loaded plate
whose CoP is farther than :data:`MAX_PLATE_DISTANCE` from both feet, or two
plates assigned to the same foot while the other foot is near one of them, make
the frame *unassigned* (:attr:`B3dTrial.assigned` False): such frames are left
out of comparisons, never guessed.

The file's ``acc`` are second central differences of ``pos``, so the first and
last frames have none; they are dropped (:attr:`B3dTrial.dropped`).
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..osim.grf import LOADED_N
from ..extras import require
from ..model.feet import SIDES

if TYPE_CHECKING:
    from ..motion.motion import MotionState

#: m; a plate's centre of pressure farther than this from both sole segments is not assigned to a foot.
MAX_PLATE_DISTANCE = 0.10
#: N; a plate below this vertical force is unloaded (the force plates' noise floor of every measured-loads reader)
PLATE_THRESHOLD = LOADED_N


def _nimble():
    return require("nimblephysics", "reading AddBiomechanics .b3d files", "b3d", package="nimblephysics")


@dataclass(frozen=True)
class B3dTrial:
    """One trial of a ``.b3d`` file.

    Attributes:
        path, name: the file and the trial's name.
        model: the cfmest model of the file's OpenSim model.
        state: coordinates, their derivatives and Pinocchio ``q, v, a`` from the file.
        force, cop, torque: side → (N, 3) measured load per foot (world; CoP NaN when unloaded; torque
            about the world origin is ``cop × force + torque``).
        assigned: (N,) frames where every loaded plate was given to a foot.
        plate_force, plate_cop, plate_torque: (N, P, 3) the raw plates.
        linear_residual, angular_residual: (N,) the residual norms the file states (N, N·m).
        com_acc: (N, 3) the centre-of-mass acceleration the file states (m/s²).
        mass: the subject's mass in the file (kg).
        dropped: frame indices of the file left out (no central-difference acceleration).
    """

    path: str
    name: str
    model: object
    state: MotionState
    force: dict
    cop: dict
    torque: dict
    assigned: np.ndarray
    plate_force: np.ndarray
    plate_cop: np.ndarray
    plate_torque: np.ndarray
    linear_residual: np.ndarray
    angular_residual: np.ndarray
    com_acc: np.ndarray
    mass: float
    dropped: tuple[int, ...]

    def table(self):
        """The trial's coordinates as a motion table (SI units: radians and metres), to be filtered and
        differentiated like any motion (``cfmest estimate`` does, unless ``--b3d-accelerations``)."""
        from ..osim.storage import Table

        return Table(time=self.state.time, columns=tuple(self.model.coordinates), data=self.state.c,
                     name=f"{Path(self.path).stem}_{self.name}", in_degrees=False, path=f"{self.path}:{self.name}")

    def measured_loads(self):
        """The per-foot loads from the plates as :class:`~cfmest.osim.loads.MeasuredLoads`, one force on
        each foot body (the CoP held at the origin and the free torque zero while a foot is unloaded)."""
        from ..osim.loads import (
            ExternalForce,
            ExternalLoads,
            MeasuredLoads,
            MeasuredWrench,
        )

        wrenches, forces = {}, []
        for side in SIDES:
            body = self.model.feet[side].geometry.body
            f = np.asarray(self.force[side], float)
            loaded = np.isfinite(self.cop[side]).all(axis=1)
            p = np.where(loaded[:, None], self.cop[side], 0.0)
            name = f"b3d_{side}"
            wrenches[name] = MeasuredWrench(body, self.state.time, f, p, np.asarray(self.torque[side], float))
            forces.append(ExternalForce(name, body, f"{name}_force_v", f"{name}_force_p", f"{name}_torque_"))
        path = f"{self.path}:{self.name}"
        return MeasuredLoads(path, wrenches, False, ExternalLoads(tuple(forces), "", f"{self.name}_plates", path=path))


def _open(path):
    nimble = _nimble()
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", p)
    try:
        return nimble.biomechanics.SubjectOnDisk(str(p))
    except Exception as exc:  # noqa: BLE001 - nimblephysics raises RuntimeError on a bad file
        raise InputError(f"not a readable .b3d file ({' '.join(str(exc).split())})", p) from None


def trial_names(path) -> tuple[str, ...]:
    """Names of the trials of a ``.b3d`` file."""
    s = _open(path)
    return tuple(s.getTrialName(i) for i in range(s.getNumTrials()))


def model_of(path, feet=None):
    """The cfmest :class:`~cfmest.model.Model` of the OpenSim model stored in a ``.b3d`` file (its last
    processing pass)."""
    from ..model.model import Model

    s = _open(path)
    text = s.getOpensimFileText(s.getNumProcessingPasses() - 1)
    fd, tmp = tempfile.mkstemp(suffix=".osim", prefix=Path(path).stem + "_")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        model = Model.from_osim(tmp, feet=feet)
    finally:
        os.unlink(tmp)
    model.source = f"{path} (model)"
    return model


def read_trial(path, trial: str | int | None = None, model=None, feet=None) -> B3dTrial:
    """One trial of a ``.b3d`` file (module docstring).

    Args:
        path: the ``.b3d`` file.
        trial: trial name or index (default: the first).
        model: the file's model if already loaded (:func:`model_of`).
        feet: foot bodies, as for :meth:`cfmest.model.Model.from_osim`.
    """
    from ..motion.motion import MotionState

    s = _open(path)
    names = [s.getTrialName(i) for i in range(s.getNumTrials())]
    if trial is None:
        k = 0
    elif isinstance(trial, int):
        if not 0 <= trial < len(names):
            raise InputError(f"trial {trial} out of range (trials: {', '.join(names)})", path)
        k = trial
    elif trial in names:
        k = names.index(trial)
    else:
        raise InputError(f"no trial {trial!r} (trials: {', '.join(names)})", path)
    if model is None:
        model = model_of(path, feet)
    npass = s.getTrialNumProcessingPasses(k)
    if npass < 1:
        raise InputError(f"trial {names[k]!r} has no processing pass (no coordinates)", path)
    n = s.getTrialLength(k)
    frames = s.readFrames(k, 0, n, includeSensorData=True, includeProcessingPasses=True)
    P = [f.processingPasses[npass - 1] for f in frames]
    dofs = _dof_names(s, path)
    missing = [c for c in model.coordinates if c not in dofs]
    if missing:
        raise InputError(f"coordinates of the model missing from the file's degrees of freedom: "
                         f"{', '.join(missing)}", path)
    cols = [dofs.index(c) for c in model.coordinates]
    keep = np.arange(1, n - 1)
    dt = float(s.getTrialTimestep(k))
    time = np.array([f.t for f in frames], float)[keep] * dt if _frame_index_times(frames) else \
        np.array([f.t for f in frames], float)[keep]
    c = np.array([p.pos for p in P], float)[keep][:, cols]
    cd = np.array([p.vel for p in P], float)[keep][:, cols]
    cdd = np.array([p.acc for p in P], float)[keep][:, cols]
    q, v, a = model.state(c, cd, cdd)
    state = MotionState(time, c, cd, cdd, q, v, a)
    pf = np.array([np.asarray(f.rawForcePlateForces, float) for f in frames])[keep]
    pc = np.array([np.asarray(f.rawForcePlateCenterOfPressures, float) for f in frames])[keep]
    pt = np.array([np.asarray(f.rawForcePlateTorques, float) for f in frames])[keep]
    force, cop, torque, assigned = _assign_plates(model, q, pf, pc, pt)
    return B3dTrial(str(path), names[k], model, state, force, cop, torque, assigned, pf, pc, pt,
                    np.array([p.linearResidual for p in P], float)[keep],
                    np.array([p.angularResidual for p in P], float)[keep],
                    np.array([p.comAcc for p in P], float)[keep], float(s.getMassKg()), (0, n - 1))


def _frame_index_times(frames) -> bool:
    """nimblephysics' ``Frame.t`` is the frame index (an int), not seconds."""
    return all(isinstance(f.t, int) for f in frames)


class _QuietNative:
    """Silence the native library's own prints to stdout (nimblephysics warns about weld joints there)."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 1)
        return self

    def __exit__(self, *exc):
        os.dup2(self.saved, 1)
        os.close(self.saved)
        os.close(self.null)
        return False


def _dof_names(s, path) -> list[str]:
    try:
        with _QuietNative():
            osim = s.readOpenSimFile(s.getNumProcessingPasses() - 1, ignoreGeometry=True)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot read the file's model with nimblephysics ({exc})", path) from None
    return [d.getName() for d in osim.skeleton.getDofs()]


def _assign_plates(model, q, pf, pc, pt):
    """Per-foot loads from the plates (module docstring)."""
    import pinocchio as pin

    from ..method.central_axis import wrench_at_cop_frames

    n, nplates = pf.shape[:2]
    up = np.asarray(model.up, float)
    force = {s: np.zeros((n, 3)) for s in SIDES}
    moment = {s: np.zeros((n, 3)) for s in SIDES}
    assigned = np.ones(n, bool)
    for i in range(n):
        pin.framesForwardKinematics(model.model, model.data, q[i])
        seg = {}
        for s in SIDES:
            ft = model.feet[s]
            X = model.data.oMf[ft.frame_id]
            h, t = X.act(ft.geometry.heel), X.act(ft.geometry.toe)
            seg[s] = (h - (h @ up) * up, t - (t @ up) * up)
        for k in range(nplates):
            f = pf[i, k]
            if f @ up < PLATE_THRESHOLD:
                continue
            p = pc[i, k] - (pc[i, k] @ up) * up
            dist = {s: _segment_distance(p, *seg[s]) for s in SIDES}
            side = min(dist, key=lambda s: dist[s])
            if dist[side] > MAX_PLATE_DISTANCE:
                assigned[i] = False
                continue
            force[side][i] += f
            moment[side][i] += np.cross(pc[i, k], f) + pt[i, k]
    cop, torque = {}, {}
    for s in SIDES:
        cop[s], free = wrench_at_cop_frames(np.asarray(force[s], float), np.asarray(moment[s], float), np.zeros(3),
                                            np.asarray(up, float), 0.0)
        loaded = (force[s] @ up)[:, None] > 0
        cop[s] = np.where(loaded, cop[s], np.nan)
        torque[s] = np.where(loaded, free, 0.0)  # free torque about the CoP (the docstring's cop × force + torque)
    return force, cop, torque, assigned


def _segment_distance(p, a, b) -> float:
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))
