"""OpenSim → URDF conversion, exact.

Each OpenSim joint ``J`` (parent body ``P``, child body ``C``) places its child at

    X_ground_C = X_ground_P · X_P_F · X_FM(q) · inverse(X_C_M)        (docs/method.md, eq. C1)

with ``F``/``M`` the joint's parent/child offset frames and, for a spatial
transform, ``X_FM(q) = Trans(Σ_i t_i(q) e_i) · R_1(θ_1(q)) R_2(θ_2(q)) R_3(θ_3(q))``:
translations along parent-frame axes ``e_i``, rotations body-fixed, each
amount a function of one coordinate. The URDF reproduces this as a chain:
a fixed origin, one prismatic joint per moving translation axis, one revolute
joint per moving rotation axis (constant axes fold into the origins), and a
fixed joint for ``inverse(X_C_M)`` when it is not the identity. Massless links
connect them.

The URDF's joints are more than the model's coordinates when an axis moves by a
function (the gait2354 knee translations are splines of the knee angle): the
sidecar ``<name>.cfmest.json`` holds the *coordinate map* ``q_j = f_j(c_k(j))``
that :class:`cfmest.model.coordinates.CoordinateMap` evaluates, together with the
coordinates, the feet and the up axis. The ground→pelvis joint becomes six
one-degree-of-freedom joints named after OpenSim's six coordinates.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..model.feet import FootGeometry, find_foot_bodies, geometry_from_markers
from ..osim.functions import Function
from ..osim.storage import atomic_write_text
from ..osim.model_file import GROUND, OsimModel, TransformAxis, homogeneous, invert, read_osim

SIDECAR_FORMAT = "cfmest-model/1"
SIDECAR_SUFFIX = ".cfmest.json"


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit ``axis`` by ``angle`` (Rodrigues)."""
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of the generated URDF chain."""

    name: str
    type: str  #: "revolute", "prismatic" or "fixed"
    parent: str
    child: str
    origin: np.ndarray  #: 4×4 pose of the joint frame in the parent link
    axis: np.ndarray | None = None
    coordinate: str | None = None
    function: Function | None = None
    limits: tuple[float, float] = (-np.pi, np.pi)
    #: the dependent coordinate (of a CoordinateCouplerConstraint) whose axis this joint is;
    #: then ``coordinate`` is its independent one and ``function`` the composition ``f_j ∘ g``
    via: str | None = None


@dataclass(frozen=True)
class Conversion:
    """The result of converting an OpenSim model: URDF chain plus sidecar content."""

    model: OsimModel
    joints: tuple[UrdfJoint, ...]
    links: tuple[str, ...]
    feet: dict[str, FootGeometry]
    #: why the model has no feet (empty when it has both): conversion and inverse dynamics need
    #: none, estimation refuses such a model with this reason.
    feet_note: str = ""
    #: foot bodies without heel and metatarsal markers, whose geometry came from the body itself
    feet_from_bodies: tuple[str, ...] = ()

    @property
    def moving_joints(self) -> tuple[UrdfJoint, ...]:
        return tuple(j for j in self.joints if j.type != "fixed")

    def sidecar(self) -> dict:
        m = self.model
        return {
            "format": SIDECAR_FORMAT,
            "source": {"path": os.path.basename(m.path), "sha256": _sha256(m.path), "model": m.name},
            "gravity": m.gravity.tolist(),
            "up": (-m.gravity / np.linalg.norm(m.gravity)).tolist(),
            "coordinates": [
                {"name": c.name, "default": c.default, "range": list(c.range), "locked": c.locked, "motion_type": c.motion_type}
                for c in m.coordinates
            ],
            "couplers": [
                {"name": c.name, "dependent": c.dependent, "independent": c.independent, "function": c.function.to_dict()}
                for c in m.couplers
            ],
            "joints": [
                {"name": j.name, "coordinate": j.coordinate, "function": j.function.to_dict(),  # type: ignore[union-attr]
                 **({"via": j.via} if j.via else {})}
                for j in self.moving_joints
            ],
            "multibody_order": list(m.multibody_order()),
            **({"spherical": [list(names) for names in sph]} if (sph := spherical_coordinates(m)) else {}),
            "feet": {side: g.to_dict() for side, g in self.feet.items()},
            **({"feet_note": self.feet_note} if self.feet_note else {}),
            **({"feet_from_bodies": list(self.feet_from_bodies)} if self.feet_from_bodies else {}),
        }


#: OpenSim joints whose rotational generalized speeds are the angular velocity in the parent frame
#: (Simbody's Free and Ball mobilizers), not the coordinates' derivatives (cfmest.model.coordinates, eq. C4).
SPHERICAL_JOINTS = ("FreeJoint", "BallJoint")


def spherical_coordinates(model: OsimModel) -> tuple[tuple[str, str, str], ...]:
    """The x, y, z rotation coordinates of each :data:`SPHERICAL_JOINTS` joint, in JointSet order.

    Raises:
        ModelError: When one of them is the dependent coordinate of a coupler constraint.
    """
    dependent = {c.dependent for c in model.couplers}
    out = []
    for j in model.joints:
        if j.type in SPHERICAL_JOINTS:
            names = (j.coordinates[0].name, j.coordinates[1].name, j.coordinates[2].name)
            if dependent & set(names):
                raise ModelError(f"{j.type} {j.name!r}: a rotation coordinate coupled by a CoordinateCouplerConstraint "
                                 f"({', '.join(sorted(dependent & set(names)))}) is not supported", model.path)
            out.append(names)
    return tuple(out)


def _sha256(path: str) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _function_limits(fn: Function, rng: tuple[float, float]) -> tuple[float, float]:
    lo, hi = rng
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = -np.pi, np.pi
    vals = fn(np.linspace(lo, hi, 201))[0]
    return float(vals.min()), float(vals.max())


def _chain(joint, coords: dict) -> tuple[list[UrdfJoint], list[str]]:
    """URDF joints and links for one OpenSim joint (eq. C1)."""
    parent_link = GROUND if joint.parent == GROUND else joint.parent
    pending = joint.X_parent_frame.copy()
    links: list[str] = []
    out: list[UrdfJoint] = []
    used_names: set[str] = set()

    trans = [a for a in joint.axes if a.kind == "translation"]
    rots = [a for a in joint.axes if a.kind == "rotation"]
    t_const = sum((a.function(0.0)[0] * a.axis for a in trans if a.is_constant), np.zeros(3))
    pending = pending @ homogeneous(None, t_const)

    def emit(a: TransformAxis, jtype: str):
        nonlocal parent_link, pending
        assert a.coordinate is not None  # emitted axes move with a coordinate (constant ones are folded above)
        name = a.coordinate if (a.is_identity and a.coordinate not in used_names) else f"{joint.name}_{a.name}"
        used_names.add(a.coordinate if a.is_identity else name)
        child = f"{joint.name}_{a.name}_link"
        c = coords[a.coordinate]
        out.append(UrdfJoint(name, jtype, parent_link, child, pending, a.axis.copy(), a.coordinate, a.function,
                             _function_limits(a.function, c.range)))
        links.append(child)
        parent_link, pending = child, np.eye(4)

    for a in trans:
        if not a.is_constant:
            emit(a, "prismatic")
    for a in rots:
        if a.is_constant:
            pending = pending @ homogeneous(axis_angle(a.axis, float(a.function(0.0)[0])))
        else:
            emit(a, "revolute")
    pending = pending @ invert(joint.X_child_frame)
    if out and np.allclose(pending, np.eye(4), rtol=0, atol=1e-15):
        last = out[-1]
        links.pop()
        out[-1] = UrdfJoint(last.name, last.type, last.parent, joint.child, last.origin, last.axis,
                            last.coordinate, last.function, last.limits)
    else:
        name = joint.name if not out else f"{joint.name}_offset"
        out.append(UrdfJoint(name, "fixed", parent_link, joint.child, pending))
    return out, links


#: What a user can give as feet: geometry per side, foot body names per side, or ``(left, right)`` body names.
FeetSpec = dict | tuple | list | str | None


def convert(model: OsimModel | str | Path, feet: FeetSpec = None) -> Conversion:
    """Convert an OpenSim model (or ``.osim`` path) to a URDF chain and coordinate map.

    Args:
        model: The model or its path.
        feet: The feet (see :func:`resolve_feet`); default: found by name and markers. A model
            whose feet cannot be found converts all the same, without feet (``Conversion.feet``
            empty, ``feet_note`` says why); only estimation needs feet.

    Raises:
        ModelError: Unsupported components, or feet that were named but cannot be built.
    """
    if not isinstance(model, OsimModel):
        model = read_osim(model)
    coords = {c.name: c for c in model.coordinates}
    dependent = {c.dependent: c for c in model.couplers}
    joints: list[UrdfJoint] = []
    links: list[str] = [GROUND] + [b.name for b in model.bodies]
    # order joints parent-first (OpenSim files usually are, but need not be)
    placed = {GROUND}
    remaining = list(model.joints)
    while remaining:
        ready = [j for j in remaining if j.parent in placed]
        if not ready:
            raise ModelError(f"joints not connected to ground: {', '.join(j.name for j in remaining)}", model.path)
        for oj in ready:  # OpenSim joints (j below: URDF joints)
            js, ls = _chain(oj, coords)
            joints += js
            links += ls
            placed.add(oj.child)
            remaining.remove(oj)
    # compose coupled coordinates: q_j = f_j(g(c_independent))
    if dependent:
        from ..osim.functions import Composite

        composed = []
        for j in joints:
            if j.coordinate in dependent:
                cp = dependent[j.coordinate]
                if cp.independent in dependent:
                    raise ModelError(f"CoordinateCouplerConstraint {cp.name!r}: its independent coordinate "
                                     f"{cp.independent!r} is itself dependent (chained couplers are not supported)",
                                     model.path)
                j = UrdfJoint(j.name, j.type, j.parent, j.child, j.origin, j.axis, cp.independent,
                              Composite(j.function, cp.function), j.limits, via=cp.dependent)
            composed.append(j)
        joints = composed
    spherical_coordinates(model)  # refuses what the coordinate map cannot represent
    bare: list[str] = []
    feet, note = resolve_feet(model, feet, from_bodies=bare)
    return Conversion(model, tuple(joints), tuple(links), feet, note, tuple(sorted(bare)))


def resolve_feet(model: OsimModel, feet: FeetSpec = None, *,
                 from_bodies: list | None = None) -> tuple[dict[str, FootGeometry], str]:
    """The feet of a model and, when it has none, why.

    Args:
        model: The OpenSim model.
        feet: ``None`` (find the foot bodies by name, :func:`cfmest.model.feet.find_foot_bodies`);
            ``"calcn_l,calcn_r"`` or ``("calcn_l", "calcn_r")`` (left and right foot bodies);
            ``{"left": "calcn_l", "right": "calcn_r"}``; or ``{"left": FootGeometry, ...}``.
            Named bodies get the default geometry (:mod:`cfmest.model.feet`) from their markers,
            else from their child (toes) body.
        from_bodies: when given, the foot bodies whose geometry came from the body (no markers) are
            appended to it.

    Returns:
        ``(feet, note)``: both feet, or ``{}`` and a one-line reason saying how to name them.

    Raises:
        ModelError: Feet that were named but are not bodies of the model, or cannot be built.
    """
    if feet is None:
        try:
            return default_feet(model, from_bodies=from_bodies), ""
        except ModelError as exc:
            return {}, f"{exc.message}; name them with --feet LEFT_BODY,RIGHT_BODY (Python: feet=('calcn_l', 'calcn_r'))"
    if isinstance(feet, str):
        feet = tuple(x.strip() for x in feet.split(","))
    if isinstance(feet, (tuple, list)):
        if len(feet) != 2 or not all(isinstance(x, str) and x for x in feet):
            raise ModelError(f"feet must be two body names, left and right (e.g. calcn_l,calcn_r), got {feet!r}",
                             model.path)
        feet = dict(zip(("left", "right"), feet))
    if not isinstance(feet, dict) or set(feet) != {"left", "right"}:
        raise ModelError(f"feet must name a left and a right foot, got {feet!r}", model.path)
    names = [b.name for b in model.bodies]
    out = {}
    for side, g in feet.items():
        if isinstance(g, FootGeometry):
            out[side] = g
            continue
        if g not in names:
            raise ModelError(f"the {side} foot {g!r} is not a body of the model (bodies: {', '.join(names)})", model.path)
        out[side] = _foot_geometry(model, side, g, from_bodies)
    return out, ""


def default_feet(model: OsimModel, *, from_bodies: list | None = None) -> dict[str, FootGeometry]:
    """Foot geometry from the model's foot markers, else from its foot bodies (see cfmest.model.feet).

    Raises:
        ModelError: When the left or the right foot body cannot be identified by name.
    """
    names = [b.name for b in model.bodies]
    bodies = find_foot_bodies(names)
    return {side: _foot_geometry(model, side, body, from_bodies) for side, body in bodies.items()}


def _foot_geometry(model: OsimModel, side: str, body: str, from_bodies: list | None = None) -> FootGeometry:
    """Default geometry of the foot ``body``: from its markers, else from its child body (then ``body`` is
    appended to ``from_bodies`` when given)."""
    markers = {m.name: m.location for m in model.markers if m.body == body}
    g = geometry_from_markers(body, side, markers)
    if g is not None:
        return g
    if from_bodies is not None:
        from_bodies.append(body)
    return _geometry_from_bodies(model, body)


def _geometry_from_bodies(model: OsimModel, body: str) -> FootGeometry:
    child = [j for j in model.joints if j.parent == body]
    if not child:
        raise ModelError(f"foot body {body!r} has no markers (heel, lateral and medial toe) and no toes body: "
                         "give the foot geometry explicitly", model.path)
    heel = np.zeros(3)
    toe = child[0].X_parent_frame[:3, 3].copy()
    length = np.linalg.norm(toe - heel)
    fwd = (toe - heel) / length
    up = -model.gravity / np.linalg.norm(model.gravity)
    side_dir = np.cross(fwd, up)
    w = 0.35 * length
    sole = np.array([heel + 0.25 * w * side_dir, toe + 0.5 * w * side_dir, toe + 0.3 * length * fwd,
                     toe - 0.5 * w * side_dir, heel + 0.5 * (toe - heel) - 0.45 * w * side_dir, heel - 0.25 * w * side_dir])
    return FootGeometry(body, heel, toe, sole)


def _inertial(model: OsimModel, link: str):
    from yourdfpy import Inertial

    try:
        b = model.body(link)
    except ModelError:
        return None
    return Inertial(origin=homogeneous(None, b.com), mass=float(b.mass), inertia=b.inertia.copy())


def to_urdf_string(conv: Conversion) -> str:
    """The URDF text of a conversion (written with yourdfpy)."""
    from yourdfpy import URDF, Joint, Limit, Link, Robot

    links = [Link(name=name, inertial=_inertial(conv.model, name)) for name in conv.links]
    joints = []
    for j in conv.joints:
        kw = {}
        if j.type != "fixed":
            kw = dict(axis=np.asarray(j.axis, float), limit=Limit(effort=1e4, velocity=1e3, lower=j.limits[0], upper=j.limits[1]))
        joints.append(Joint(name=j.name, type=j.type, parent=j.parent, child=j.child, origin=j.origin, **kw))
    robot = Robot(name=conv.model.name, links=links, joints=joints)
    urdf = URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    return urdf.write_xml_string().decode() if isinstance(urdf.write_xml_string(), bytes) else urdf.write_xml_string()


def sidecar_path(urdf_path: str | Path) -> Path:
    p = Path(urdf_path)
    return p.with_name(p.name[: -len(p.suffix)] + SIDECAR_SUFFIX) if p.suffix else p.with_name(p.name + SIDECAR_SUFFIX)


def write_urdf(model: OsimModel | str | Path, urdf_path: str | Path, feet: FeetSpec = None) -> Conversion:
    """Convert and write ``urdf_path`` plus its sidecar ``<stem>.cfmest.json`` (atomically)."""
    conv = convert(model, feet)
    urdf_path = Path(urdf_path)
    text = to_urdf_string(conv)
    side = json.dumps(conv.sidecar(), indent=1)
    urdf_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(urdf_path, text)
    atomic_write_text(sidecar_path(urdf_path), side + "\n")
    return conv
