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

:func:`cfmest.motion.retarget.opensim_to_human` maps a motion of an OpenSim gait model
(gait2354, gait10dof18musc, ...) onto the human: see its docstring and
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
    filename = filename.removeprefix("file://")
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
