"""Generic models: the example-robot-data human scaled to a person's height and mass.

:func:`generic_human` writes (with yourdfpy) a URDF of the example-robot-data
human (``human_36dof_ISB_model``: 36 joints, free-flyer root, Y up, z to the
right as in OpenSim) scaled to a given height and mass, and loads it as a
:class:`~cfmest.model.Model` with its feet taken from the scaled foot meshes.
The URDF stays on disk for the user to inspect (its path is ``Model.source``).

**Scaling rule** (a uniform geometric scaling with a mass factor; the
segment proportions and mass fractions are those of the example-robot-data
model itself, which come from the ISB/Dumas et al. 2007 adult scaling
tables):

* length factor ``s = height / H0`` on every joint origin, centre of mass,
  visual/collision origin and mesh scale, hence on every segment length and
  on the foot geometry (heel, toe, sole polygon);
* mass factor ``k = mass / M0`` on every segment mass, so every segment keeps
  its fraction of the body mass;
* inertias by ``k s²`` (a body scaled by ``s`` in every direction with its mass
  scaled by ``k``).

``H0`` (:func:`human_reference`) is the model's standing height: the vertical
extent of its visual meshes in the neutral pose, from the bottom of the foot
meshes to the top of the head mesh (1.787 m); ``M0`` its total mass (74.712
kg). ``generic_human(H0, M0)`` is the original model (tested).

:func:`opensim_to_human` maps a motion of an OpenSim gait model (gait2354,
gait10dof18musc, ...) onto the human: see its docstring and
docs/exoskeleton.md for the mapping.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from ..model.feet import FootGeometry
from ..model.model import Model, human_urdf_path


@dataclass(frozen=True)
class HumanReference:
    """The unscaled example-robot-data human.

    Attributes:
        urdf: path of its URDF.
        height: standing height H0 (m): top of the head mesh above the bottom of the foot meshes, neutral pose.
        mass: total mass M0 (kg).
    """

    urdf: Path
    height: float
    mass: float


def _mesh_file(urdf_path: Path, filename: str) -> Path | None:
    """The mesh file a URDF names (``package://`` paths are looked up above the URDF)."""
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    if filename.startswith("package://"):
        rest = filename[len("package://"):].split("/", 1)[1]
        base = urdf_path.resolve().parent
        for d in (base, *base.parents):
            if (d / rest).is_file():
                return d / rest
        cand = base.parent / "meshes" / Path(rest).name
        return cand if cand.is_file() else None
    p = Path(filename)
    p = p if p.is_absolute() else urdf_path.parent / p
    return p if p.is_file() else None


def _visual_points(urdf_path: Path, link) -> np.ndarray | None:
    """Vertices of all of a link's visual meshes in the link frame (scaled), or None."""
    import trimesh

    out = []
    for vis in link.visuals:
        g = vis.geometry
        if g is None or g.mesh is None:
            continue
        f = _mesh_file(urdf_path, g.mesh.filename)
        if f is None:
            continue
        pts = np.asarray(trimesh.load(str(f), force="mesh").vertices, float)
        if g.mesh.scale is not None:
            pts = pts * np.asarray(g.mesh.scale, float)
        T = vis.origin if vis.origin is not None else np.eye(4)
        out.append(pts @ T[:3, :3].T + T[:3, 3])
    return np.concatenate(out) if out else None


def model_height(urdf_path: str | Path, up=(0.0, 1.0, 0.0)) -> float:
    """Standing height of a URDF: vertical extent of its visual meshes in the neutral pose (m)."""
    import yourdfpy

    urdf_path = Path(urdf_path)
    robot = yourdfpy.URDF.load(str(urdf_path), build_scene_graph=False, load_meshes=False)
    pm = pin.buildModelFromXML(urdf_path.read_text(), pin.JointModelFreeFlyer())
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, pin.neutral(pm))
    up = np.asarray(up, float) / np.linalg.norm(up)
    lo, hi = np.inf, -np.inf
    for link in robot.robot.links:
        pts = _visual_points(urdf_path, link)
        if pts is None or not pm.existFrame(link.name):
            continue
        M = data.oMf[pm.getFrameId(link.name)]
        h = (pts @ M.rotation.T + M.translation) @ up
        lo, hi = min(lo, h.min()), max(hi, h.max())
    if not np.isfinite(hi - lo):
        raise ModelError("no visual mesh found to measure the model's height", urdf_path)
    return float(hi - lo)


@lru_cache(maxsize=1)
def human_reference() -> HumanReference:
    """Height H0 and mass M0 of the unscaled example-robot-data human."""
    path = human_urdf_path()
    pm = pin.buildModelFromXML(path.read_text(), pin.JointModelFreeFlyer())
    return HumanReference(path, model_height(path), float(sum(I.mass for I in pm.inertias)))


def _scaled_origin(T, s: float):
    if T is None:
        return None
    T = np.array(T, float)
    T[:3, 3] *= s
    return T


def scale_urdf(src: str | Path, dst: str | Path, length_scale: float, mass_scale: float) -> Path:
    """Write ``src`` scaled (rule in the module docstring) to ``dst``, mesh paths made absolute.

    Args:
        length_scale: ``s``, on lengths. mass_scale: ``k``, on masses (inertias get ``k s²``).
    """
    import yourdfpy

    s, k = float(length_scale), float(mass_scale)
    if not (s > 0 and k > 0 and np.isfinite(s) and np.isfinite(k)):
        raise InputError(f"scale factors must be positive, got length {s!r}, mass {k!r}")
    src, dst = Path(src), Path(dst)
    urdf = yourdfpy.URDF.load(str(src), build_scene_graph=False, load_meshes=False)
    robot = urdf.robot
    for link in robot.links:
        if link.inertial is not None:
            link.inertial.origin = _scaled_origin(link.inertial.origin, s)
            if link.inertial.mass is not None:
                link.inertial.mass = float(link.inertial.mass) * k
            if link.inertial.inertia is not None:
                link.inertial.inertia = np.asarray(link.inertial.inertia, float) * (k * s * s)
        for item in list(link.visuals) + list(link.collisions):
            item.origin = _scaled_origin(item.origin, s)
            g = item.geometry
            if g is None:
                continue
            if g.mesh is not None:
                f = _mesh_file(src, g.mesh.filename)
                if f is not None:
                    g.mesh.filename = str(f.resolve())
                scale = np.ones(3) if g.mesh.scale is None else np.broadcast_to(np.asarray(g.mesh.scale, float), (3,))
                g.mesh.scale = scale * s
            if g.box is not None:
                g.box.size = np.asarray(g.box.size, float) * s
            if g.cylinder is not None:
                g.cylinder.radius *= s
                g.cylinder.length *= s
            if g.sphere is not None:
                g.sphere.radius *= s
    for joint in robot.joints:
        joint.origin = _scaled_origin(joint.origin, s)
        if joint.type == "prismatic" and joint.limit is not None:
            if joint.limit.lower is not None:
                joint.limit.lower *= s
            if joint.limit.upper is not None:
                joint.limit.upper *= s
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    urdf.write_xml_file(str(tmp))
    tmp.replace(dst)
    return dst


def default_generic_path(height: float, mass: float) -> Path:
    """Where :func:`generic_human` writes its URDF when not told (the system's temporary folder)."""
    return Path(tempfile.gettempdir()) / "cfmest-models" / f"human_{height:.4f}m_{mass:.3f}kg.urdf"


def write_generic_human(path: str | Path | None = None, height: float | None = None,
                        mass: float | None = None) -> Path:
    """Write the scaled human URDF (default height/mass: the unscaled model's); returns its path."""
    ref = human_reference()
    height = ref.height if height is None else float(height)
    mass = ref.mass if mass is None else float(mass)
    if not (0.5 <= height <= 2.5):
        raise InputError(f"height {height!r} m is outside 0.5–2.5 m")
    if not (10.0 <= mass <= 300.0):
        raise InputError(f"mass {mass!r} kg is outside 10–300 kg")
    path = default_generic_path(height, mass) if path is None else Path(path)
    return scale_urdf(ref.urdf, path, height / ref.height, mass / ref.mass)


def generic_human(height: float | None = None, mass: float | None = None, path: str | Path | None = None,
                  **kw) -> Model:
    """The example-robot-data human scaled to ``height`` (m) and ``mass`` (kg), as a :class:`Model`.

    The URDF is written to ``path`` (default :func:`default_generic_path`) and loaded with a
    free-flyer root, Y up; the feet come from the scaled foot meshes (so they scale by ``s``).
    Extra keywords go to :meth:`Model.from_urdf` (e.g. ``ground_height``).
    """
    ref = human_reference()
    p = write_generic_human(path, height, mass)
    scale = (ref.height if height is None else float(height)) / ref.height
    feet = {side: FootGeometry(g.body, scale * g.heel, scale * g.toe, scale * g.sole)
            for side, g in _reference_feet().items()}
    return Model.from_urdf(p, free_flyer=True, up=(0.0, 1.0, 0.0), feet=feet, **kw)


@lru_cache(maxsize=1)
def _reference_feet() -> dict[str, FootGeometry]:
    """The unscaled human's feet (from its foot meshes, :func:`cfmest.model.model.feet_from_urdf_geometry`)."""
    return {side: f.geometry for side, f in Model.human().feet.items()}


def subject_height(osim_path: str | Path, marker: str = "Top.Head") -> float:
    """Standing height of an OpenSim model with a head-top marker: the marker's height above the
    lowest sole point in the default pose (m)."""
    from ..osim.model_file import read_osim

    om = read_osim(osim_path)
    mk = [m for m in om.markers if m.name == marker]
    if not mk:
        raise InputError(f"no marker {marker!r} in the model (markers: {', '.join(m.name for m in om.markers)})", osim_path)
    model = Model.from_osim(osim_path)
    assert model.cmap is not None  # from_osim always maps coordinates
    q = model.state(model.cmap.defaults)
    pin.framesForwardKinematics(model.model, model.data, q)
    top = model.data.oMf[model.model.getFrameId(mk[0].body)].act(mk[0].location) @ model.up
    low = min(float(np.min((f.geometry.sole @ model.data.oMf[f.frame_id].rotation.T
                            + model.data.oMf[f.frame_id].translation) @ model.up)) for f in model.feet.values())
    return float(top - low)


# ----------------------------------------------------------------------------- OpenSim → human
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


def _chain_signs(model: pin.Model, joints) -> list[tuple[int, float]]:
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
    from ..motion.kinematics import FilterSpec, differentiate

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
    signs = {pair[0]: _chain_signs(hm, pair[2]) for pair in SEGMENT_MAP}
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


def lowest_sole_heights(model: Model, q) -> np.ndarray:
    """Height above the ground of each foot's lowest sole point, (N, 2) left/right."""
    q = np.atleast_2d(q)
    out = np.empty((len(q), 2))
    model.require_feet()
    feet = [model.feet["left"], model.feet["right"]]
    for i in range(len(q)):
        pin.forwardKinematics(model.model, model.data, q[i])
        for k, f in enumerate(feet):
            M = model.data.oMi[f.joint_id] * f.placement
            out[i, k] = np.min((f.geometry.sole @ M.rotation.T + M.translation) @ model.up) - model.ground_height
    return out
