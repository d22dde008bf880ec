"""Reading OpenSim model files (``.osim``, 4.x, 3.x and 2.x) into plain dataclasses.

Only what the dynamics needs is read: bodies (mass, centre of mass, inertia),
joints (parent/child offset frames and their spatial transform), coordinates,
coordinate-coupler constraints and markers. Muscles, wrapping and geometry are
ignored (they do not change the rigid-body dynamics that cfmest computes).

OpenSim 2.x and 3.x files (``Version`` < 40000: joints nested inside bodies) are first
upgraded to the OpenSim 4 structure, as OpenSim 4 does on loading them
(:mod:`cfmest.osim.upgrade`). Element names OpenSim writes for nested classes
(``HuntCrossleyForce::ContactParametersSet``) are accepted.

Each coordinate's motion type (rotational, translational, coupled) is derived
as OpenSim derives it (:func:`_motion_types`); it decides which motion-file
columns are in degrees and how inverse-dynamics columns are named.

Joint types are reduced to one form, :class:`Joint` with an ordered list of
:class:`TransformAxis` (rotations first, then translations), which is how
OpenSim's ``CustomJoint`` defines motion. The other joint types map onto it:

========================  ==========================================================
``PinJoint``              rotation about the joint frames' Z
``SliderJoint``           translation along X
``UniversalJoint``        rotation about X, then about the new Y
``BallJoint``             body-fixed X, Y, Z rotations
``PlanarJoint``           rotation about Z; translations along X, Y (parent frame)
``FreeJoint``             body-fixed X, Y, Z rotations; translations X, Y, Z
``GimbalJoint``           body-fixed X, Y, Z rotations
``WeldJoint``             no motion
========================  ==========================================================
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..osim.functions import Constant, Function, Linear, Multiplier, function_from_xml, named_function, simplify

GROUND = "ground"


def rotation_xyz_body_fixed(angles) -> np.ndarray:
    """``R = Rx(a) Ry(b) Rz(c)``: OpenSim's frame-fixed x-y-z orientation sequence."""
    a, b, c = angles
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


def inertia_matrix(six) -> np.ndarray:
    """3×3 inertia from OpenSim's ``[Ixx Iyy Izz Ixy Ixz Iyz]``."""
    ixx, iyy, izz, ixy, ixz, iyz = (float(x) for x in six)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def homogeneous(rotation: np.ndarray | None = None, translation=None) -> np.ndarray:
    """4×4 homogeneous transform from a rotation and a translation."""
    X = np.eye(4)
    if rotation is not None:
        X[:3, :3] = rotation
    if translation is not None:
        X[:3, 3] = translation
    return X


def invert(X: np.ndarray) -> np.ndarray:
    """Inverse of a 4×4 rigid transform."""
    R, p = X[:3, :3], X[:3, 3]
    return homogeneous(R.T, -R.T @ p)


@dataclass(frozen=True)
class Body:
    """A rigid body: mass (kg), centre of mass (m, body frame), inertia about the CoM (kg·m², body axes)."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class Coordinate:
    """A generalised coordinate as OpenSim defines it (SI units: rad or m)."""

    name: str
    default: float = 0.0
    range: tuple[float, float] = (-np.inf, np.inf)
    locked: bool = False
    clamped: bool = False
    motion_type: str = "rotational"  #: "rotational", "translational" or "coupled"


@dataclass(frozen=True)
class TransformAxis:
    """One axis of a spatial transform: moves by ``function(coordinate)`` along/about ``axis``."""

    kind: str  #: "rotation" or "translation"
    axis: np.ndarray  #: unit vector (rotations: in the frame after the previous rotations; translations: parent frame)
    coordinate: str | None
    function: Function
    name: str = ""
    #: How OpenSim classifies this axis's function for the coordinate's motion type: "pure" (a
    #: ``LinearFunction`` of slope exactly +1 or -1), "other" (any other function) or "none" (no function).
    drive: str = "pure"

    @property
    def is_constant(self) -> bool:
        return self.coordinate is None or isinstance(self.function, Constant)

    @property
    def is_identity(self) -> bool:
        return isinstance(self.function, Linear) and self.function.is_identity


@dataclass(frozen=True)
class Joint:
    """A joint: child pose = parent body · X_parent_frame · X_FM(q) · inverse(X_child_frame)."""

    name: str
    type: str
    parent: str
    child: str
    X_parent_frame: np.ndarray  #: pose of the joint's parent frame F in the parent body
    X_child_frame: np.ndarray  #: pose of the joint's child frame M in the child body
    axes: tuple[TransformAxis, ...]
    coordinates: tuple[Coordinate, ...]


@dataclass(frozen=True)
class Coupler:
    """``CoordinateCouplerConstraint``: ``dependent = function(independent)``."""

    name: str
    dependent: str
    independent: str
    function: Function


@dataclass(frozen=True)
class Marker:
    name: str
    body: str
    location: np.ndarray


@dataclass(frozen=True)
class OsimModel:
    """An OpenSim model reduced to its multibody content."""

    name: str
    path: str
    gravity: np.ndarray
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    couplers: tuple[Coupler, ...] = ()
    markers: tuple[Marker, ...] = ()
    ignored: tuple[str, ...] = field(default=())

    @property
    def coordinates(self) -> tuple[Coordinate, ...]:
        return tuple(c for j in self.joints for c in j.coordinates)

    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise ModelError(f"no body {name!r} (bodies: {', '.join(b.name for b in self.bodies)})", self.path)

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    def multibody_order(self) -> tuple[str, ...]:
        """Coordinate names in OpenSim's multibody-tree order (``getCoordinatesInMultibodyTreeOrder``,
        the column order of its inverse dynamics): joints level by level from ground (breadth first),
        in JointSet order within a level, each joint's coordinates in their order."""
        order, level = [], [GROUND]
        while level:
            nxt = []
            for j in self.joints:
                if j.parent in level:
                    order += [c.name for c in j.coordinates]
                    nxt.append(j.child)
            level = nxt
        return tuple(order)


def _vec(elem: ET.Element | None, tag: str, n: int, default=None, path=None) -> np.ndarray:
    text = None if elem is None else elem.findtext(tag)
    if text is None or not text.strip():
        if default is None:
            raise ModelError(f"<{elem.tag if elem is not None else '?'} name={elem.get('name') if elem is not None else ''}> has no <{tag}>", path)
        return np.array(default, dtype=float)
    try:
        vals = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise ModelError(f"<{tag}> of {elem.get('name')!r} is not {n} numbers: {text.strip()!r}", path) from None
    if vals.size != n:
        raise ModelError(f"<{tag}> of {elem.get('name')!r} has {vals.size} numbers, expected {n}", path)
    if tag != "range" and not np.isfinite(vals).all():
        raise ModelError(f"<{tag}> of {elem.get('name')!r} is not finite: {text.strip()!r}", path)
    if tag == "range" and (np.isnan(vals).any() or vals[0] > vals[1]):
        raise ModelError(f"<range> of coordinate {elem.get('name')!r} is not 'low high': {text.strip()!r}", path)
    return vals


def _bool(text: str | None) -> bool:
    return (text or "").strip().lower() in ("true", "1", "yes")


def _last(path_text: str | None) -> str:
    """Last component of a component path ('/bodyset/femur_r' → 'femur_r')."""
    t = (path_text or "").strip().rstrip("/")
    return t.split("/")[-1] if t else ""


_SIMPLE_JOINTS = {
    # type: list of (kind, axis, coordinate index)
    "PinJoint": [("rotation", (0, 0, 1), 0)],
    "SliderJoint": [("translation", (1, 0, 0), 0)],
    "UniversalJoint": [("rotation", (1, 0, 0), 0), ("rotation", (0, 1, 0), 1)],
    "BallJoint": [("rotation", (1, 0, 0), 0), ("rotation", (0, 1, 0), 1), ("rotation", (0, 0, 1), 2)],
    "GimbalJoint": [("rotation", (1, 0, 0), 0), ("rotation", (0, 1, 0), 1), ("rotation", (0, 0, 1), 2)],
    "PlanarJoint": [("rotation", (0, 0, 1), 0), ("translation", (1, 0, 0), 1), ("translation", (0, 1, 0), 2)],
    "FreeJoint": [
        ("rotation", (1, 0, 0), 0), ("rotation", (0, 1, 0), 1), ("rotation", (0, 0, 1), 2),
        ("translation", (1, 0, 0), 3), ("translation", (0, 1, 0), 4), ("translation", (0, 0, 1), 5),
    ],
    "WeldJoint": [],
}
SUPPORTED_JOINTS = ("CustomJoint", *_SIMPLE_JOINTS)


def _number(text: str | None, what: str, path, default: float = 0.0) -> float:
    """A float from an element's text (``default`` when empty), or a ModelError naming ``what``."""
    if text is None or not text.strip():
        return default
    try:
        return float(text)
    except ValueError:
        raise ModelError(f"{what} is not a number: {text.strip()!r}", path) from None


def _finite(text: str | None, what: str, path, default: float = 0.0) -> float:
    x = _number(text, what, path, default)
    if not np.isfinite(x):
        raise ModelError(f"{what} is not finite: {text.strip()!r}", path)
    return x


def _coordinate(elem: ET.Element, path) -> Coordinate:
    name = elem.get("name")
    if not name:
        raise ModelError("a <Coordinate> has no name", path)
    rng = elem.findtext("range")
    lo, hi = (-np.inf, np.inf)
    if rng and rng.strip():
        vals = _vec(elem, "range", 2, path=path)
        lo, hi = float(vals[0]), float(vals[1])
    return Coordinate(
        name=name,
        default=_finite(elem.findtext("default_value"), f"default_value of coordinate {name!r}", path),
        range=(lo, hi),
        locked=_bool(elem.findtext("locked")),
        clamped=_bool(elem.findtext("clamped")),
    )


def _axes(joint: ET.Element, coords: list[Coordinate], path) -> list[TransformAxis]:
    jtype, jname = joint.tag, joint.get("name")
    out = []
    if jtype == "CustomJoint":
        st = joint.find("SpatialTransform")
        if st is None:
            raise ModelError(f"CustomJoint {jname!r} has no <SpatialTransform>", path)
        for ta in st.findall("TransformAxis"):
            name = ta.get("name", "")
            kind = "rotation" if name.startswith("rotation") else "translation"
            axis = _vec(ta, "axis", 3, path=path)
            norm = np.linalg.norm(axis)
            if norm == 0:
                raise ModelError(f"joint {jname!r} {name}: zero axis", path)
            cnames = (ta.findtext("coordinates") or "").split()
            if len(cnames) > 1:
                raise ModelError(f"joint {jname!r} {name}: functions of several coordinates ({' '.join(cnames)}) are not supported", path)
            fn_elems = [e for e in ta if e.tag not in ("coordinates", "axis")]
            if fn_elems:
                fn_elem = fn_elems[0][0] if fn_elems[0].tag == "function" and len(fn_elems[0]) else fn_elems[0]
                fn = simplify(function_from_xml(fn_elem))
                drive = "pure" if _unit_slope_linear(fn_elem) else "other"
            else:
                # OpenSim 4's default TransformAxis function is Constant(0), also for an
                # axis that names a coordinate: without a <function> the axis does not move.
                fn, drive = Constant(0.0), "none"
            coord = cnames[0] if cnames else None
            if coord is not None and coord not in {c.name for c in coords}:
                raise ModelError(f"joint {jname!r} {name}: coordinate {coord!r} is not one of the joint's", path)
            if coord is None and not isinstance(fn, Constant):
                fn = Constant(float(fn(0.0)[0]))
            out.append(TransformAxis(kind, axis / norm, coord, fn, name, drive))
        out.sort(key=lambda a: _AXIS_ORDER.get(a.name, len(_AXIS_ORDER)))
        rot = [a for a in out if a.kind == "rotation"]
        tra = [a for a in out if a.kind == "translation"]
        return rot + tra
    spec = _SIMPLE_JOINTS[jtype]
    if len(coords) != len(spec):
        raise ModelError(f"{jtype} {jname!r} has {len(coords)} coordinates, expected {len(spec)}", path)
    for i, (kind, unit, ci) in enumerate(spec):
        out.append(TransformAxis(kind, np.array(unit, float), coords[ci].name, Linear(), f"{kind}{i + 1}"))
    return out


_AXIS_ORDER = {n: i for i, n in enumerate(
    ("rotation1", "rotation2", "rotation3", "translation1", "translation2", "translation3"))}

#: Motion type of each coordinate of the joints other than CustomJoint, in coordinate order.
_SIMPLE_MOTION_TYPES = {
    "PinJoint": ("rotational",),
    "SliderJoint": ("translational",),
    "UniversalJoint": ("rotational",) * 2,
    "BallJoint": ("rotational",) * 3,
    "GimbalJoint": ("rotational",) * 3,
    "PlanarJoint": ("rotational", "translational", "translational"),
    "FreeJoint": ("rotational",) * 3 + ("translational",) * 3,
    "WeldJoint": (),
}


def _unit_slope_linear(fn_elem: ET.Element) -> bool:
    """Whether an XML function is a ``LinearFunction`` of slope exactly +1 or -1."""
    if fn_elem.tag != "LinearFunction":
        return False
    coefficients = (fn_elem.findtext("coefficients") or "").split()
    try:
        return bool(coefficients) and float(coefficients[0]) in (1.0, -1.0)
    except ValueError:
        return False


def _motion_types(joint_type: str, joint_axes: list[TransformAxis], coords: list[Coordinate]) -> list[Coordinate]:
    """Each coordinate's motion type, derived as OpenSim 4 derives it (``Coordinate::getMotionType``).

    A ``CustomJoint``'s spatial transform is scanned in its fixed order rotation1..3,
    translation1..3. Every axis with a function that uses the coordinate decides: a
    ``LinearFunction`` of slope exactly +-1 makes it rotational (rotation axes) or
    translational (translation axes), the later such axis winning; any other function
    makes it coupled unless a pure axis already decided. A coordinate no function uses
    stays undefined in OpenSim; cfmest calls it rotational (it moves nothing). The other
    joint types fix the motion type of each of their coordinates (``_SIMPLE_MOTION_TYPES``).
    """
    if joint_type != "CustomJoint":
        types = _SIMPLE_MOTION_TYPES[joint_type]
        return [replace(c, motion_type=t) for c, t in zip(coords, types)]
    out = []
    for c in coords:
        mt = None
        for a in joint_axes:  # already in OpenSim's order
            if a.coordinate != c.name or a.drive == "none":
                continue
            if a.drive == "pure":
                mt = "rotational" if a.kind == "rotation" else "translational"
            elif mt is None:
                mt = "coupled"
        out.append(replace(c, motion_type=mt or "rotational"))
    return out


_TAG = re.compile(rb"<(/?)([A-Za-z_][^\s>/]*::[^\s>/]*)")


def _xml_names(text: bytes) -> bytes:
    """The document with ``::`` in element names replaced by ``__``.

    OpenSim writes nested class names as element names (``HuntCrossleyForce::ContactParametersSet``)
    and reads them back; for an XML parser with namespaces ``a::b`` is not a valid name. Only
    such tags are touched (line numbers are kept); cfmest reads none of those elements.
    """
    if b"::" not in text:
        return text
    return _TAG.sub(lambda m: b"<" + m.group(1) + m.group(2).replace(b"::", b"__"), text)


def read_osim(path: str | Path) -> OsimModel:
    """Read an OpenSim 4 ``.osim`` model.

    Raises:
        ModelError: For a malformed file, an OpenSim 1.x file (Version < 20000) or an unsupported component.
    """
    path = str(path)
    try:
        return _read_osim(path)
    except ModelError as exc:
        if exc.path is None:
            raise ModelError(exc.message, path, exc.line) from None
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError) as exc:
        raise ModelError(f"malformed model file ({type(exc).__name__}: {exc})", path) from None


def _read_osim(path: str) -> OsimModel:
    try:
        root = ET.fromstring(_xml_names(Path(path).read_bytes()))
    except ET.ParseError as exc:
        line = exc.position[0] if hasattr(exc, "position") else None
        raise ModelError(f"not a valid XML model file ({exc})", path, line) from None
    except OSError as exc:
        raise ModelError(f"cannot read model file ({exc.strerror})", path) from None
    except (LookupError, UnicodeError) as exc:  # an XML declaration naming an unknown encoding
        raise ModelError(f"not a valid XML model file ({exc})", path, 1) from None
    if root.tag != "OpenSimDocument":
        raise ModelError(f"not an OpenSim model (root element <{root.tag}>)", path)
    version = int(_number(root.get("Version"), "the OpenSimDocument Version", path))
    model = root.find("Model")
    if model is None:
        raise ModelError("no <Model> element", path)
    if version < 40000:
        from ..osim.upgrade import upgrade_to_v4

        root = upgrade_to_v4(root, version, path)
        model = root.find("Model")
    if model.find("JointSet") is None:
        raise ModelError(f"no <JointSet> in the model (Version={version})", path)
    gravity = _vec(model, "gravity", 3, default=(0, -9.80665, 0), path=path)
    bodies = []
    for b in model.findall("BodySet/objects/Body"):
        I = inertia_matrix(_vec(b, "inertia", 6, default=(0,) * 6, path=path))
        if not b.get("name"):
            raise ModelError("a <Body> has no name", path)
        mass = _number(b.findtext("mass"), f"mass of body {b.get('name')!r}", path)
        if not np.isfinite(mass) or mass < 0:
            raise ModelError(f"mass of body {b.get('name')!r} is {mass!r}; it must be finite and not negative", path)
        bodies.append(Body(b.get("name"), mass, _vec(b, "mass_center", 3, default=(0, 0, 0), path=path), I))
    body_names = {b.name for b in bodies} | {GROUND}

    joints = []
    ignored: list = []
    joint_elems = list(model.find("JointSet/objects") or [])
    for j in joint_elems:
        if j.tag not in SUPPORTED_JOINTS:
            raise ModelError(f"unsupported joint type {j.tag} ({j.get('name')!r}); supported: {', '.join(SUPPORTED_JOINTS)}", path)
        frames = {}
        for f in j.findall("frames/PhysicalOffsetFrame"):
            frames[f.get("name")] = (
                _last(f.findtext("socket_parent")),
                homogeneous(rotation_xyz_body_fixed(_vec(f, "orientation", 3, default=(0, 0, 0), path=path)),
                            _vec(f, "translation", 3, default=(0, 0, 0), path=path)),
            )

        def resolve(name: str, _depth=0, frames=frames, j=j) -> tuple[str, np.ndarray]:
            if name in frames and _depth < 10:
                parent, X = frames[name]
                pb, Xp = resolve(parent, _depth + 1)
                return pb, Xp @ X
            if name in body_names:
                return name, np.eye(4)
            raise ModelError(f"joint {j.get('name')!r}: frame {name!r} is neither one of its offset frames nor a body", path)

        pbody, Xp = resolve(_last(j.findtext("socket_parent_frame")))
        cbody, Xc = resolve(_last(j.findtext("socket_child_frame")))
        coords = [_coordinate(c, path) for c in j.findall("coordinates/Coordinate")]
        axes = _axes(j, coords, path)
        coords = _motion_types(j.tag, axes, coords)
        joints.append(Joint(j.get("name"), j.tag, pbody, cbody, Xp, Xc, tuple(axes), tuple(coords)))

    couplers = []
    for c in list(model.find("ConstraintSet/objects") or []):
        if _bool(c.findtext("isEnforced", "true")) is False and c.findtext("isEnforced") is not None:
            continue
        if c.tag == "CoordinateCouplerConstraint":
            ind = (c.findtext("independent_coordinate_names") or "").split()
            if len(ind) != 1:
                raise ModelError(f"CoordinateCouplerConstraint {c.get('name')!r}: only one independent coordinate is supported", path)
            fe = named_function(c, "coupled_coordinates_function")
            if fe is None:
                raise ModelError(f"CoordinateCouplerConstraint {c.get('name')!r} has no function", path)
            fn = function_from_xml(fe)
            scale = _finite(c.findtext("scale_factor"), f"scale_factor of {c.get('name')!r}", path, default=1.0)
            if scale != 1.0:  # OpenSim: dependent = scale_factor * f(independent)
                fn = Multiplier(fn, scale)
            couplers.append(Coupler(c.get("name"), (c.findtext("dependent_coordinate_name") or "").strip(), ind[0],
                                    simplify(fn)))
        else:
            raise ModelError(f"unsupported constraint {c.tag} ({c.get('name')!r}); supported: CoordinateCouplerConstraint", path)

    markers = []
    for m in model.findall("MarkerSet/objects/Marker"):
        body = _last(m.findtext("socket_parent_frame") or m.findtext("body"))
        markers.append(Marker(m.get("name"), body, _vec(m, "location", 3, default=(0, 0, 0), path=path)))
    _check_tree(joints, bodies, path)
    return OsimModel(model.get("name", Path(path).stem), path, gravity, tuple(bodies), tuple(joints), tuple(couplers), tuple(markers), tuple(ignored))


def _check_tree(joints: list[Joint], bodies: list[Body], path) -> None:
    children = [j.child for j in joints]
    dup = {c for c in children if children.count(c) > 1}
    if dup:
        raise ModelError(f"bodies with more than one parent joint (closed loops are not supported): {', '.join(sorted(dup))}", path)
    orphans = [b.name for b in bodies if b.name not in children]
    if orphans:
        raise ModelError(f"bodies with no joint: {', '.join(orphans)}", path)
    for j in joints:
        if j.child == GROUND:
            raise ModelError(f"joint {j.name!r} has ground as its child (reversed joints are not supported)", path)
