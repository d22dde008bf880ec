"""MuJoCo simulations of standing motions with known foot loads: the ground truth of docs/comparison.md.

The exported model (:mod:`cfmest.backends.mjcf`) stands on its sole spheres on the floor
and its joints track smooth coordinate targets; MuJoCo's own contact physics
decides how the weight and the inertial forces are shared between the feet. Every
step records the state and, from the same forward pass, the contact forces:

* the joints named after non-root coordinates are driven by a PD law applied as
  ``qfrc_applied``, ``τᵢ = kᵢ (cᵢ* − cᵢ) + dᵢ (ċᵢ* − ċᵢ)`` with
  ``kᵢ = mᵢ ω²``, ``dᵢ = 2 ζ mᵢ ω`` and ``mᵢ = 1 / (M⁻¹)ᵢᵢ`` the joint's effective
  inertia at the start (so every joint tracks with the same bandwidth ``ω``);
  the root (pelvis) joints are not driven: the floor holds the model up;
* joints tied by equalities (the knee translations) follow their coordinate;
* ``qpos, qvel`` are read before ``mj_step`` and ``qacc`` and the contacts after
  it: MuJoCo's forward pass at ``(qpos, qvel)`` computed them, so
  ``M qacc + c = qfrc_applied + Jᵀ f_contact + Jₑᵀ f_equality`` holds at each
  recorded frame to the constraint solver's tolerance;
* each contact's force (``mj_contactForce``, contact frame) is rotated to the
  world and summed per foot with its moment about the origin; each foot's centre
  of pressure and free moment on the floor follow from
  :func:`cfmest.method.central_axis.wrench_at_cop_frames`.

Since the kinematics are exact, the total ground wrench cfmest computes from the
recorded ``q, v, a`` must equal the sum of the two feet's contact wrenches: the
root joints carry no applied force, and the equality forces act inside the knee.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..method.central_axis import wrench_at_cop_frames
from ..errors import ModelError
from ..model.feet import SIDES
from .mjcf import MjcfModel, mujoco, require_mujoco


@dataclass(frozen=True)
class Recording:
    """A simulation, frame by frame (world frame, SI).

    Attributes:
        time: (N,) s.
        qpos, qvel, qacc: MuJoCo state and acceleration, (N, nq), (N, nv), (N, nv).
        q, v, a: the same as Pinocchio ``q, v, a`` of the cfmest model.
        force: side → (N, 3) contact force of the floor on the foot.
        moment: side → (N, 3) its moment about the world origin.
        cop: side → (N, 3) centre of pressure on the floor (NaN when unloaded).
        free_moment: side → (N, 3) free moment about the up axis.
        contacts: side → (N,) number of active sole contacts.
        ground_height: floor height along up (m).
    """

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    force: dict
    moment: dict
    cop: dict
    free_moment: dict
    contacts: dict
    ground_height: float = 0.0

    def __len__(self):
        return self.time.shape[0]

    @property
    def total_force(self) -> np.ndarray:
        return self.force["left"] + self.force["right"]

    @property
    def total_moment(self) -> np.ndarray:
        """About the world origin."""
        return self.moment["left"] + self.moment["right"]


#: A motion: time (s) → ``{coordinate: (value, rate)}`` offsets from the stance pose.
Targets = Callable[[float], dict]


def smooth_step(t: float, t0: float, t1: float) -> tuple[float, float]:
    """``(s, ds/dt)`` of a cosine ramp from 0 at ``t0`` to 1 at ``t1`` (zero slope at both ends)."""
    if t <= t0:
        return 0.0, 0.0
    if t >= t1:
        return 1.0, 0.0
    T = t1 - t0
    x = (t - t0) / T
    return 0.5 - 0.5 * np.cos(np.pi * x), 0.5 * np.pi * np.sin(np.pi * x) / T


def squat(depth: float = 0.35, t0: float = 0.0, period: float = 2.0) -> Targets:
    """Hips flex by ``θ``, knees by ``2θ``, ankles dorsiflex by ``θ``, ``θ`` from 0 to ``depth`` (rad) and
    back over ``period`` s (a cosine bump): the pelvis goes down and up with the trunk upright."""
    def f(t):
        x = (t - t0) / period
        if x <= 0 or x >= 1:
            th, dth = 0.0, 0.0
        else:
            th = depth * 0.5 * (1 - np.cos(2 * np.pi * x))
            dth = depth * np.pi * np.sin(2 * np.pi * x) / period
        out = {}
        for s in ("r", "l"):
            out[f"hip_flexion_{s}"] = (th, dth)
            out[f"knee_angle_{s}"] = (-2 * th, -2 * dth)
            out[f"ankle_angle_{s}"] = (th, dth)
        return out
    return f


def weight_shift(amplitude: float = 0.06, t0: float = 0.0, period: float = 2.0, cycles: int = 1) -> Targets:
    """Side-to-side sway: ``hip_adduction_r = φ``, ``hip_adduction_l = −φ`` (the pelvis moves over the right
    foot for ``φ > 0``), ``lumbar_bending = −φ`` to keep the trunk upright, ``φ = amplitude · sin`` over
    ``cycles`` periods, ramped in and out by a half-period cosine envelope."""
    T = period * cycles

    def f(t):
        x = t - t0
        if x <= 0 or x >= T:
            ph, dph = 0.0, 0.0
        else:
            env = np.sin(np.pi * x / T)
            denv = np.pi / T * np.cos(np.pi * x / T)
            w = 2 * np.pi / period
            ph = amplitude * env * np.sin(w * x)
            dph = amplitude * (denv * np.sin(w * x) + env * w * np.cos(w * x))
        return {"hip_adduction_r": (ph, dph), "hip_adduction_l": (-ph, -dph), "lumbar_bending": (-ph, -dph)}
    return f


def combine(*motions: Targets) -> Targets:
    """The sum of several motions' offsets."""
    def f(t):
        out: dict = {}
        for m in motions:
            for k, (x, dx) in m(t).items():
                x0, dx0 = out.get(k, (0.0, 0.0))
                out[k] = (x0 + x, dx0 + dx)
        return out
    return f


@dataclass(frozen=True)
class Tracking:
    """PD tracking settings.

    Attributes:
        frequency: bandwidth ``ω / 2π`` of every driven joint (Hz).
        damping_ratio: ``ζ``.
        settle: s of standing still before recording (the contacts settle).
        penetration: m; the stance pose puts the lowest sole sphere this far into the floor.
    """

    frequency: float = 40.0
    damping_ratio: float = 1.0
    settle: float = 0.5
    penetration: float = 0.001


def stance_qpos(mm: MjcfModel, stance: dict | None = None, penetration: float = 0.001,
                ground_height: float = 0.0) -> np.ndarray:
    """``qpos`` of the stance pose (coordinate defaults, overridden by ``stance``) with the lowest sole
    sphere ``penetration`` into the floor (by moving the root's vertical translation)."""
    m, d = mm.model, mm.data
    model = mm.cfmest_model
    up = np.asarray(model.up, float)
    qpos = np.zeros(m.nq)
    values = {**_defaults(model), **dict(stance or {})}
    for name in model.coordinates:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0:
            qpos[m.jnt_qposadr[jid]] = values.get(name, 0.0)
    _apply_equalities(m, qpos)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for s in SIDES for g in mm.export.foot_geoms[s]]
    low = min(float(d.geom_xpos[g] @ up) - float(m.geom_size[g, 0]) for g in geoms)
    vert = _vertical_root_joint(mm, up)
    qpos[m.jnt_qposadr[vert]] += ground_height - penetration - low
    return qpos


def _defaults(model) -> dict:
    """Coordinate defaults of the OpenSim model the cfmest model came from (empty for other sources)."""
    from pathlib import Path

    from ..osim import read_osim

    if Path(model.source).suffix.lower() != ".osim":
        return {}
    return {c.name: float(c.default) for c in read_osim(model.source).coordinates}


def _apply_equalities(m, qpos: np.ndarray) -> None:
    """Set joints tied by joint equalities to their polynomial of the other joint."""
    for e in range(m.neq):
        if m.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT:
            continue
        j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        c = m.eq_data[e, :5]
        x = 0.0 if j2 < 0 else qpos[m.jnt_qposadr[j2]] - m.qpos0[m.jnt_qposadr[j2]]
        qpos[m.jnt_qposadr[j1]] = m.qpos0[m.jnt_qposadr[j1]] + np.polynomial.polynomial.polyval(x, c)


def root_joints(m) -> frozenset[str]:
    """Names of the joints of the bodies attached to the world (the root, e.g. the pelvis's six)."""
    return frozenset(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)
                     if m.body_parentid[m.jnt_bodyid[j]] == 0)


def _vertical_root_joint(mm: MjcfModel, up: np.ndarray) -> int:
    m = mm.model
    for name in sorted(root_joints(m)):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0 and m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_SLIDE and m.jnt_bodyid[jid] > 0:
            mujoco.mj_kinematics(m, mm.data)
            axis = mm.data.xaxis[jid]
            if abs(axis @ up) > 0.999:
                return jid
    raise ModelError("no root translation along the up axis to stand the model on the floor")


def simulate(mm: MjcfModel, targets: Targets, duration: float, stance: dict | None = None,
             tracking: Tracking = Tracking(), ground_height: float = 0.0) -> Recording:
    """Stand the model on the floor, settle, then track ``stance + targets(t)`` for ``duration`` s.

    Returns the :class:`Recording` of the tracking phase (every time step).
    """
    require_mujoco()
    m, d = mm.model, mm.data
    model = mm.cfmest_model
    up = np.asarray(model.up, float)
    roots = root_joints(m)
    driven = [n for n in model.coordinates if n not in roots
              and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) >= 0]
    jids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in driven])
    qadr, vadr = m.jnt_qposadr[jids], m.jnt_dofadr[jids]
    mujoco.mj_resetData(m, d)
    d.qpos[:] = stance_qpos(mm, stance, tracking.penetration, ground_height)
    base = d.qpos[qadr].copy()
    mujoco.mj_forward(m, d)
    Minv = np.zeros((m.nv, m.nv))
    mujoco.mj_solveM(m, d, Minv, np.eye(m.nv))
    meff = 1.0 / np.diag(Minv)[vadr]
    w = 2 * np.pi * tracking.frequency
    kp, kd = meff * w * w, 2 * tracking.damping_ratio * meff * w
    index = {n: k for k, n in enumerate(driven)}
    geom_side = {}
    for s in SIDES:
        for g in mm.export.foot_geoms[s]:
            geom_side[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)] = s
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, mm.export.floor)

    n_settle = int(round(tracking.settle / m.opt.timestep))
    n = int(round(duration / m.opt.timestep))
    rec: dict[str, list] = {k: [] for k in ("time", "qpos", "qvel", "qacc")}
    F = {s: np.zeros((n, 3)) for s in SIDES}
    Mo = {s: np.zeros((n, 3)) for s in SIDES}
    K = {s: np.zeros(n, int) for s in SIDES}
    f6 = np.zeros(6)
    for step in range(n_settle + n):
        t = (step - n_settle) * m.opt.timestep
        target, rate = base.copy(), np.zeros(len(driven))
        if step >= n_settle:
            for name, (x, dx) in targets(t).items():
                k = index.get(name)
                if k is None:
                    raise ModelError(f"motion target {name!r} is not a driven joint (driven: {', '.join(driven)})")
                target[k] += x
                rate[k] = dx
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[vadr] = kp * (target - d.qpos[qadr]) + kd * (rate - d.qvel[vadr])
        k = step - n_settle
        if k >= 0:
            rec["time"].append(t)
            rec["qpos"].append(d.qpos.copy())
            rec["qvel"].append(d.qvel.copy())
        mujoco.mj_step(m, d)
        if k < 0:
            continue
        rec["qacc"].append(d.qacc.copy())
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 == floor and g2 in geom_side:
                side, sign = geom_side[g2], 1.0
            elif g2 == floor and g1 in geom_side:
                side, sign = geom_side[g1], -1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            frame = np.asarray(c.frame, float).reshape(3, 3)
            fw = sign * (frame.T @ f6[:3])  # the floor's force on the foot, world axes
            F[side][k] += fw
            Mo[side][k] += np.cross(np.asarray(c.pos, float), fw)
            K[side][k] += 1
    qpos, qvel, qacc = (np.array(rec[x]) for x in ("qpos", "qvel", "qacc"))
    q, v, a = mm.to_pinocchio(qpos, qvel, qacc)
    cop, free = {}, {}
    for s in SIDES:
        cop[s], free[s] = wrench_at_cop_frames(np.asarray(F[s], float), np.asarray(Mo[s], float), np.zeros(3),
                                               np.asarray(up, float), float(ground_height))
    return Recording(np.array(rec["time"]), qpos, qvel, qacc, q, v, a, F, Mo, cop, free, K, ground_height)
