"""A motion of an OpenSim gait model on the generic human (docs/exoskeleton.md §4).

:func:`opensim_to_human` maps the motion state of an OpenSim gait model (gait2354, gait10dof18musc,
...) onto the free-flyer human of :func:`cfmest.model.human.generic_human`: joint angles from the
segments' relative rotations (:data:`SEGMENT_MAP`, body-fixed Z-X-Y), the base from the pelvis, the
feet put on the ground; :data:`COORDINATE_MAP` states the same mapping coordinate by coordinate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from ..model.human import lowest_sole_heights
from ..model.model import Model
from .kinematics import FilterSpec, differentiate

#: Corresponding segments: (OpenSim body, human body, human joints from the proximal segment, in chain order).
#: The human joint angles are the Z-X-Y decomposition of the distal segment's rotation relative to the proximal
#: one (both models' segment frames are aligned with the world in their default poses: x forward, y up, z right).
SEGMENT_MAP = (
    ("femur_r", "right_upperleg", ("right_hip_Z", "right_hip_X", "right_hip_Y")),
    ("tibia_r", "right_lowerleg", ("right_knee_Z",)),
    ("calcn_r", "right_foot", ("right_ankle_Z", "right_ankle_X")),
    ("femur_l", "left_upperleg", ("left_hip_Z", "left_hip_X", "left_hip_Y")),
    ("tibia_l", "left_lowerleg", ("left_knee_Z",)),
    ("calcn_l", "left_foot", ("left_ankle_Z", "left_ankle_X")),
    ("torso", "middle_thorax", ("middle_lumbar_Z", "middle_lumbar_X", "middle_thoracic_Y")),
)
#: proximal OpenSim segment of each mapped one (the pelvis is the root of both models)
OSIM_PARENT = {"femur_r": "pelvis", "tibia_r": "femur_r", "calcn_r": "tibia_r", "femur_l": "pelvis",
               "tibia_l": "femur_l", "calcn_l": "tibia_l", "torso": "pelvis"}
OSIM_BASE, HUMAN_BASE = "pelvis", "middle_pelvis"
#: hip centres (joint origins below the pelvis) used to place the human's pelvis on the OpenSim one
HIP_JOINTS = {"osim": ("hip_flexion_r", "hip_flexion_l"), "human": ("right_hip_Z", "left_hip_Z")}

#: The same mapping as OpenSim coordinates (exact for the hips, knees and lumbar joint of gait2354;
#: the oblique ankle/subtalar axes make the ankle only approximately ``ankle_angle``). Signs follow the
#: human's joint axes (``left_hip_X`` is about +x, ``right_hip_X`` about −x, the knees about −z...).
COORDINATE_MAP = {
    "right_hip_Z": ("hip_flexion_r", 1.0), "right_hip_X": ("hip_adduction_r", -1.0),
    "right_hip_Y": ("hip_rotation_r", 1.0), "right_knee_Z": ("knee_angle_r", -1.0),
    "right_ankle_Z": ("ankle_angle_r", 1.0),
    "left_hip_Z": ("hip_flexion_l", 1.0), "left_hip_X": ("hip_adduction_l", -1.0),
    "left_hip_Y": ("hip_rotation_l", 1.0), "left_knee_Z": ("knee_angle_l", -1.0),
    "left_ankle_Z": ("ankle_angle_l", 1.0),
    "middle_lumbar_Z": ("lumbar_extension", -1.0), "middle_lumbar_X": ("lumbar_bending", 1.0),
    "middle_thoracic_Y": ("lumbar_rotation", 1.0),
}


def euler_zxy(R: np.ndarray) -> np.ndarray:
    """Angles ``(a, b, c)`` with ``R = Rz(a) Rx(b) Ry(c)`` (body-fixed Z-X-Y), ``|b| ≤ π/2``; batched over leading axes."""
    R = np.asarray(R, float)
    b = np.arcsin(np.clip(R[..., 2, 1], -1.0, 1.0))
    a = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
    c = np.arctan2(-R[..., 2, 0], R[..., 2, 2])
    return np.stack([a, b, c], axis=-1)


def joint_axis(model: pin.Model, name: str) -> np.ndarray:
    """Unit rotation axis of a 1-DoF revolute joint, in its parent body's frame."""
    j = model.getJointId(name)
    if j >= model.njoints:
        raise ModelError(f"no joint {name!r}")
    jm = model.joints[j]
    if jm.nv != 1:
        raise ModelError(f"joint {name!r} is not a 1-DoF joint")
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    S = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL)[:, jm.idx_v]
    if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-9:
        raise ModelError(f"joint {name!r} is not a revolute joint")
    return model.jointPlacements[j].rotation @ S[3:]


def chain_signs(model: pin.Model, joints) -> list[tuple[int, float]]:
    """For each human joint: (index in the Z-X-Y triple, sign of its axis)."""
    out = []
    for n in joints:
        ax = joint_axis(model, n)
        k = int(np.argmax(np.abs(ax)))
        if abs(abs(ax[k]) - 1.0) > 1e-9:
            raise ModelError(f"joint {n!r} axis {ax} is not a coordinate axis")
        out.append(({2: 0, 0: 1, 1: 2}[k], float(np.sign(ax[k]))))
    return out


@dataclass(frozen=True)
class HumanMotion:
    """A motion on a free-flyer model (``Estimator.estimate`` input): time (N,), q (N, nq), v, a (N, nv).

    ``base_offset`` is the constant vertical shift (m) applied to put the feet on the ground."""

    time: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    base_offset: float = 0.0

    def __len__(self):
        return len(self.time)


def opensim_to_human(osim: Model, state, human: Model, ground: str = "median") -> HumanMotion:
    """Map a motion of an OpenSim gait model onto the (generic) human.

    Mapping (docs/exoskeleton.md §4):

    * joint angles: for each pair of :data:`SEGMENT_MAP`, the rotation of the OpenSim distal segment
      relative to its proximal one, decomposed body-fixed Z-X-Y and given to the human's joints about
      those axes (sign of each human axis read from the model). Hips and knees and the lumbar joint
      are exact (the same Z-X-Y chains); the ankle takes the Z and X angles of the foot's rotation
      relative to the shank (gait2354's oblique ankle/subtalar axes leave a small twist out). The human's
      thoracic Z/X, neck and arm joints stay at zero. :data:`COORDINATE_MAP` gives the equivalent
      coordinate-by-coordinate rule.
    * base: the human's pelvis has the OpenSim pelvis' orientation, and its position puts the midpoint of
      its hip centres on the OpenSim one, then a constant vertical shift puts the feet on the ground:
      ``ground="median"`` (default) makes the median over frames of the lowest sole point zero.
    * velocities/accelerations: the base's from the OpenSim pelvis body (Pinocchio, exact, LOCAL), the
      joints' by the quintic spline of :func:`cfmest.motion.kinematics.differentiate` (no filter) on the angles.

    Args:
        osim: converted OpenSim model. state: its :class:`~cfmest.motion.MotionState`.
        human: free-flyer human model (``Model.human()`` or :func:`generic_human`).
    """
    if osim.cmap is None or not human.free_flyer:
        raise ModelError("opensim_to_human maps a converted OpenSim model onto a free-flyer human model")
    om, od, hm = osim.model, osim.data, human.model
    fo = {n: om.getFrameId(n) for n in {OSIM_BASE, *OSIM_PARENT, *OSIM_PARENT.values()}}
    for body, fid in fo.items():
        if fid >= len(om.frames):
            raise ModelError(f"the OpenSim model has no body {body!r}", osim.source)
    hd = hm.createData()
    pin.framesForwardKinematics(hm, hd, pin.neutral(hm))
    hb = hd.oMf[hm.getFrameId(HUMAN_BASE)]
    hip_h = np.mean([hb.actInv(hd.oMi[hm.getJointId(j)]).translation for j in HIP_JOINTS["human"]], axis=0)
    n = len(state.time)
    angles = {}
    signs = {pair[0]: chain_signs(hm, pair[2]) for pair in SEGMENT_MAP}
    rel = {pair[0]: np.empty((n, 3, 3)) for pair in SEGMENT_MAP}
    base_pos = np.empty((n, 3))
    base_R = np.empty((n, 3, 3))
    base_v = np.empty((n, 6))
    base_a = np.empty((n, 6))
    pelvis = om.frames[fo[OSIM_BASE]]
    pj = pelvis.parentJoint
    hip_o = None
    for i in range(n):
        pin.forwardKinematics(om, od, state.q[i], state.v[i], state.a[i])
        pin.updateFramePlacements(om, od)
        oMp = od.oMf[fo[OSIM_BASE]]
        if hip_o is None:
            hip_o = np.mean([oMp.actInv(od.oMi[om.getJointId(j)]).translation for j in HIP_JOINTS["osim"]], axis=0)
            point = hip_o - hip_h  # human base origin in the OpenSim pelvis frame
            M_jb = pelvis.placement * pin.SE3(np.eye(3), point)  # human base in the pelvis joint frame
        for o_name, _, _ in SEGMENT_MAP:
            rel[o_name][i] = od.oMf[fo[OSIM_PARENT[o_name]]].rotation.T @ od.oMf[fo[o_name]].rotation
        oMb = od.oMi[pj] * M_jb
        base_pos[i], base_R[i] = oMb.translation, oMb.rotation
        vb = M_jb.actInv(od.v[pj])
        ab = M_jb.actInv(od.a[pj])  # spatial acceleration of the body-fixed base frame, LOCAL
        base_v[i] = np.concatenate([vb.linear, vb.angular])
        base_a[i] = np.concatenate([ab.linear, ab.angular])
    for o_name, _, joints in SEGMENT_MAP:
        e = euler_zxy(rel[o_name])
        for name, (k, sgn) in zip(joints, signs[o_name]):
            angles[name] = sgn * e[:, k]
    names = list(angles)
    kin = differentiate(state.time, np.stack([angles[nm] for nm in names], axis=1), FilterSpec(None))
    q = np.tile(pin.neutral(hm), (n, 1))
    v = np.zeros((n, hm.nv))
    a = np.zeros((n, hm.nv))
    for k, nm in enumerate(names):
        j = hm.joints[hm.getJointId(nm)]
        q[:, j.idx_q], v[:, j.idx_v], a[:, j.idx_v] = kin.q[:, k], kin.qd[:, k], kin.qdd[:, k]
    # the human's free-flyer frame is its base body frame (identity placement in the human URDF)
    quat = np.array([pin.Quaternion(R).coeffs() for R in base_R])
    q[:, :3], q[:, 3:7] = base_pos, quat
    v[:, :6], a[:, :6] = base_v, base_a
    offset = 0.0
    if ground == "median":
        low = lowest_sole_heights(human, q).min(axis=1)
        offset = float(human.ground_height - np.median(low))
        q[:, :3] += offset * human.up
    elif ground != "none":
        raise InputError(f"ground must be 'median' or 'none', got {ground!r}")
    return HumanMotion(np.asarray(state.time, float), q, v, a, offset)
