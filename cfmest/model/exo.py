"""Exoskeletons: device parts strapped to the human's segments, merged into the model.

A spec (TOML, or the same content as a dict) lists the device's **links** —
each rigidly strapped to one segment (body) of the human model, with its mass,
centre of mass and inertia — and optionally its **joints**, each between two
of its links (strapped to two segments across a human joint), with an axis::

    name = "bilateral hip exoskeleton"

    [[link]]
    name = "hip_frame"
    body = "pelvis"                   # body (URDF link) of the human model it is strapped to
    mass = 2.4                        # kg
    com = [-0.12, 0.0, 0.0]           # m, in that body's frame
    inertia = [0.030, 0.020, 0.025]   # kg m² about the com: [ixx, iyy, izz] or + [ixy, ixz, iyz]
    rpy = [0, 0, 0]                   # optional: axes of the inertia in the body frame (fixed-axis roll-pitch-yaw)

    [[link]]
    name = "thigh_r"
    body = "femur_r"
    mass = 0.9
    com = [0.0, -0.15, 0.05]

    [[joint]]
    name = "hip_r"
    parent = "hip_frame"              # a link of the device
    child = "thigh_r"                 # a link strapped to a body distal to the parent's body
    origin = [-0.0724, -0.0677, 0.0856]   # joint centre, in the parent link's body frame (m)
    axis = [0, 0, 1]                  # rotation axis, in the parent link's body frame

The links' inertias are added to their bodies (:func:`apply_exo` on a
:class:`~cfmest.model.Model`, by Pinocchio's ``appendBodyToJoint``; or
:func:`apply_exo_to_urdf` on URDF text, as fixed-joint child links that the
URDF parser merges), so the total wrench, the support state and every joint
torque include the device. Device joints add no degree of freedom (their
links are strapped to the human segments, which move them); they are where
:class:`Exoskeleton` reports torques:

* ``joint_torques``: the moment, about the device axis through the device joint
  centre, of the wrench that the parent side transmits to the child side (the
  subtree below the parent body on the way to the child body), ground loads
  included: the torque the human and the device together must produce about
  that axis. A controller that assists with a fraction α of it commands α·τ.
  For an axis through a human joint centre along a human joint axis it is that
  joint's torque (tested).
* ``compensation_torques``: the part of that due to the device's own distal
  links (their weight and inertia): the torque that makes the device
  transparent.

The sign is that of a motor on the joint acting on the child about ``axis``.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from ..model.model import Model
from ..osim.model_file import inertia_matrix

LINK_PREFIX = "exo_"


def _vec(d: dict, key: str, n: int, where: str, default=None) -> np.ndarray:
    if key not in d:
        if default is None:
            raise InputError(f"{where}: missing {key!r}")
        return np.asarray(default, float)
    try:
        a = np.asarray(d[key], float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {key!r} must be {n} numbers, got {d[key]!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(f"{where}: {key!r} must be {n} finite numbers, got {d[key]!r}")
    return a



def _check_table(entry, where: str, allowed: set, required: tuple, src) -> None:
    """Raise unless a spec entry is a table with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(entry, dict):
        raise InputError(f"{where}: must be a table", src)
    bad = set(entry) - allowed
    if bad:
        raise InputError(f"{where}: unknown keys {', '.join(sorted(bad))}", src)
    for key in required:
        if key not in entry:
            raise InputError(f"{where}: missing {key!r}", src)


def _rpy(rpy) -> np.ndarray:
    return pin.rpy.rpyToMatrix(*np.asarray(rpy, float))


@dataclass(frozen=True)
class ExoLink:
    """A rigid device part strapped to ``body``: mass (kg), com (m, body frame), inertia (kg m², about the com, body axes)."""

    name: str
    body: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    @property
    def frame(self) -> str:
        """Name of its frame in the merged model / URDF link."""
        return LINK_PREFIX + self.name

    def spatial_inertia(self) -> pin.Inertia:
        """Pinocchio inertia in the body frame."""
        return pin.Inertia(float(self.mass), np.asarray(self.com, float), np.asarray(self.inertia, float))


@dataclass(frozen=True)
class ExoJoint:
    """A device joint between two device links: centre and unit axis in the parent link's body frame."""

    name: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray


@dataclass(frozen=True)
class ExoSpec:
    """A device: its links and joints (module docstring)."""

    name: str
    links: tuple[ExoLink, ...]
    joints: tuple[ExoJoint, ...] = ()
    source: str = ""

    @property
    def total_mass(self) -> float:
        return float(sum(link.mass for link in self.links))

    def link(self, name: str) -> ExoLink:
        for link in self.links:
            if link.name == name:
                return link
        raise InputError(f"no device link {name!r} (links: {', '.join(k.name for k in self.links)})", self.source or None)

    @classmethod
    def from_dict(cls, d: dict, source: str = "") -> "ExoSpec":
        src = source or None
        if not isinstance(d, dict):
            raise InputError("an exoskeleton spec must be a table", src)
        unknown = set(d) - {"name", "link", "joint", "links", "joints"}
        if unknown:
            raise InputError(f"unknown entries in the exoskeleton spec: {', '.join(sorted(unknown))} "
                             "(expected name, [[link]], [[joint]])", src)
        raw_links = d.get("link", d.get("links", []))
        raw_joints = d.get("joint", d.get("joints", []))
        if not raw_links:
            raise InputError("an exoskeleton spec needs at least one [[link]]", src)
        links = []
        for i, L in enumerate(raw_links):
            _check_table(L, f"link {i + 1}", {"name", "body", "mass", "com", "inertia", "rpy"},
                         ("name", "body", "mass"), src)
            where = f"link {L['name']!r}"
            try:
                mass = float(L["mass"])
            except (TypeError, ValueError):
                raise InputError(f"{where}: mass must be a number, got {L['mass']!r}", src) from None
            if not (np.isfinite(mass) and mass > 0):
                raise InputError(f"{where}: mass must be positive, got {mass!r}", src)
            com = _vec(L, "com", 3, where, (0.0, 0.0, 0.0))
            inertia = np.zeros((3, 3))
            if "inertia" in L:
                vals = np.asarray(L["inertia"], float).reshape(-1)
                if vals.shape == (3,):
                    inertia = np.diag(vals)
                elif vals.shape == (6,):
                    inertia = inertia_matrix(vals)
                else:
                    raise InputError(f"{where}: inertia must be [ixx, iyy, izz] or [ixx, iyy, izz, ixy, ixz, iyz]", src)
                R = _rpy(_vec(L, "rpy", 3, where, (0.0, 0.0, 0.0)))
                inertia = R @ inertia @ R.T
                ev = np.linalg.eigvalsh(inertia)
                if ev.min() < -1e-12 or ev.max() > ev.sum() - ev.max() + 1e-9 * max(1.0, ev.max()):
                    raise InputError(f"{where}: inertia is not physical (principal moments {ev.round(6).tolist()} "
                                     "must be >= 0 and satisfy the triangle inequality)", src)
            links.append(ExoLink(str(L["name"]), str(L["body"]), mass, com, inertia))
        names = [k.name for k in links]
        if len(set(names)) != len(names):
            raise InputError(f"device link names must be unique: {names}", src)
        joints = []
        for i, J in enumerate(raw_joints):
            _check_table(J, f"joint {i + 1}", {"name", "parent", "child", "origin", "axis", "type"},
                         ("name", "parent", "child", "axis"), src)
            where = f"joint {J['name']!r}"
            if J.get("type", "revolute") != "revolute":
                raise InputError(f"{where}: only revolute device joints are supported", src)
            for key in ("parent", "child"):
                if J[key] not in names:
                    raise InputError(f"{where}: {key} {J[key]!r} is not a device link ({', '.join(names)})", src)
            axis = _vec(J, "axis", 3, where)
            if np.linalg.norm(axis) < 1e-9:
                raise InputError(f"{where}: axis must be non-zero", src)
            joints.append(ExoJoint(str(J["name"]), str(J["parent"]), str(J["child"]),
                                   _vec(J, "origin", 3, where, (0.0, 0.0, 0.0)), axis / np.linalg.norm(axis)))
        jn = [j.name for j in joints]
        if len(set(jn)) != len(jn):
            raise InputError(f"device joint names must be unique: {jn}", src)
        return cls(str(d.get("name", "exoskeleton")), tuple(links), tuple(joints), source)

    def to_dict(self) -> dict:
        return {"name": self.name,
                "link": [{"name": k.name, "body": k.body, "mass": k.mass, "com": k.com.tolist(),
                          "inertia": [k.inertia[0, 0], k.inertia[1, 1], k.inertia[2, 2],
                                      k.inertia[0, 1], k.inertia[0, 2], k.inertia[1, 2]]} for k in self.links],
                "joint": [{"name": j.name, "parent": j.parent, "child": j.child, "origin": j.origin.tolist(),
                           "axis": j.axis.tolist()} for j in self.joints]}


def load_exo_spec(spec) -> ExoSpec:
    """An :class:`ExoSpec` from a TOML file (``.toml``), a JSON file (``.json``), a dict, or an ExoSpec."""
    if isinstance(spec, ExoSpec):
        return spec
    if isinstance(spec, dict):
        return ExoSpec.from_dict(spec)
    p = Path(spec)
    if not p.is_file():
        raise InputError("exoskeleton spec not found", p)
    try:
        if p.suffix.lower() == ".json":
            import json

            d = json.loads(p.read_text())
        else:
            with open(p, "rb") as fh:
                d = tomllib.load(fh)
    except (OSError, ValueError) as exc:  # tomllib.TOMLDecodeError and JSONDecodeError are ValueErrors
        raise InputError(f"cannot read the exoskeleton spec ({exc})", p) from None
    return ExoSpec.from_dict(d, str(p))


def _body_frame(pm: pin.Model, body: str, source: str) -> int:
    if not pm.existFrame(body):
        bodies = ", ".join(f.name for f in pm.frames if f.type == pin.FrameType.BODY and not f.name.startswith(LINK_PREFIX))
        raise ModelError(f"device strapped to {body!r}, which is not a body of the model (bodies: {bodies})", source)
    return pm.getFrameId(body)


def _applied(pm: pin.Model, spec: ExoSpec, source: str) -> bool:
    have = [pm.existFrame(k.frame) for k in spec.links]
    if all(have):
        return True
    if any(have):
        raise ModelError(f"the model already has some but not all links of device {spec.name!r}: "
                         f"{', '.join(k.frame for k, h in zip(spec.links, have) if h)}", source)
    return False


def apply_exo(model: Model, spec) -> Model:
    """A new :class:`Model` with the device's links merged into their bodies (the input is unchanged).

    A model that already has the device's link frames (e.g. a URDF written by :func:`apply_exo_to_urdf`)
    is returned as it is, so that applying a spec twice never counts its mass twice.
    """
    spec = load_exo_spec(spec)
    pm = pin.Model(model.model)
    if _applied(pm, spec, model.source):
        return model
    for link in spec.links:
        fid = _body_frame(pm, link.body, model.source)
        fr = pm.frames[fid]
        pm.appendBodyToJoint(fr.parentJoint, link.spatial_inertia(), fr.placement)
        pm.addBodyFrame(link.frame, fr.parentJoint, fr.placement, fid)
    feet = {s: f.geometry for s, f in model.feet.items()}
    g = float(np.linalg.norm(model.model.gravity.linear))
    out = Model(pm, model.cmap, feet, model.up, g, f"{model.name}+{spec.name}", model.source, model.ground_height)
    # what the human model knows of its coordinates and feet stays true with the device on
    for name in ("dependent_coordinates", "locked_coordinates", "multibody_order", "feet_from_bodies"):
        setattr(out, name, getattr(model, name))
    return out


def apply_exo_to_urdf(urdf_text: str, spec) -> str:
    """URDF text with one ``exo_<link>`` link per device link, fixed to its body (written with yourdfpy).

    Pinocchio (and most URDF tools) merge fixed-joint children into their parent body, so the
    result loads as the human plus the device. Device joints are not written (they add no degree of
    freedom); pass the spec again to :class:`Exoskeleton` for their torques.
    """
    import io

    import yourdfpy

    spec = load_exo_spec(spec)
    try:
        urdf = yourdfpy.URDF.load(io.BytesIO(urdf_text.encode()), build_scene_graph=False, load_meshes=False)
    except Exception as exc:  # yourdfpy raises assorted errors on bad XML
        raise ModelError(f"not a valid URDF ({exc})") from None
    robot = urdf.robot
    names = {link.name for link in robot.links}
    if all(k.frame in names for k in spec.links):
        return urdf_text
    for link in spec.links:
        if link.body not in names:
            raise ModelError(f"device strapped to {link.body!r}, which is not a link of the URDF "
                             f"(links: {', '.join(sorted(names))})")
        if link.frame in names:
            raise ModelError(f"the URDF already has a link {link.frame!r}")
        origin = np.eye(4)
        origin[:3, 3] = link.com
        robot.links.append(yourdfpy.Link(name=link.frame, inertial=yourdfpy.Inertial(
            origin=origin, mass=float(link.mass), inertia=np.asarray(link.inertia, float))))
        robot.joints.append(yourdfpy.Joint(name=link.frame + "_strap", type="fixed", parent=link.body,
                                           child=link.frame, origin=np.eye(4)))
    out = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False).write_xml_string()
    return out.decode() if isinstance(out, bytes) else out


def write_urdf_with_exo(urdf_path: str | Path, spec, output: str | Path | None = None) -> Path:
    """Rewrite a URDF file (default: in place) with the device merged; a sidecar beside it is copied along."""
    from ..model.convert import sidecar_path
    from ..osim.storage import atomic_write_text

    urdf_path = Path(urdf_path)
    output = urdf_path if output is None else Path(output)
    text = apply_exo_to_urdf(urdf_path.read_text(), spec)
    atomic_write_text(output, text)
    side_in, side_out = sidecar_path(urdf_path), sidecar_path(output)
    if side_in.is_file() and side_in != side_out:
        atomic_write_text(side_out, side_in.read_text())
    return output


@dataclass(frozen=True)
class _ResolvedJoint:
    name: str
    parent_frame: int  #: body frame of the parent link
    joint: int  #: Pinocchio joint whose transmitted wrench crosses the device joint
    origin: np.ndarray  #: in the parent body frame
    axis: np.ndarray
    subtree_links: tuple[int, ...]  #: indices of the device links distal to the device joint


class Exoskeleton:
    """A device on a model: merged model, device-joint torques.

    Args:
        model: the human model, with or without the device applied (applied here if not).
        spec: :class:`ExoSpec`, TOML path or dict.
    """

    def __init__(self, model: Model, spec):
        self.spec = load_exo_spec(spec)
        self.model = apply_exo(model, self.spec)
        pm = self.model.model
        self._link_frames = [_body_frame(pm, k.body, self.model.source) for k in self.spec.links]
        self._link_joints = [pm.frames[f].parentJoint for f in self._link_frames]
        self._link_inertia = [pm.frames[f].placement.act(k.spatial_inertia()) for f, k in zip(self._link_frames, self.spec.links)]
        self.joints = tuple(self._resolve(j) for j in self.spec.joints)
        self.data = pm.createData()
        m = self.model
        q0 = pin.neutral(pm) if m.cmap is None else m.state(m.cmap.defaults)
        self._R0 = self._relative_rotations(q0)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def _resolve(self, j: ExoJoint) -> _ResolvedJoint:
        pm = self.model.model
        ip = [k.name for k in self.spec.links].index(j.parent)
        ic = [k.name for k in self.spec.links].index(j.child)
        jp, jc = self._link_joints[ip], self._link_joints[ic]
        path = list(pm.supports[jc])
        if jp == jc or jp not in path:
            raise ModelError(f"device joint {j.name!r}: child link {j.child!r} (on {self.spec.links[ic].body!r}) "
                             f"must be strapped to a body distal to the parent's ({self.spec.links[ip].body!r})",
                             self.spec.source or None)
        k = path[path.index(jp) + 1]
        sub = set(pm.subtrees[k])
        links = tuple(i for i, lj in enumerate(self._link_joints) if lj in sub)
        return _ResolvedJoint(j.name, self._link_frames[ip], k, j.origin, j.axis, links)

    def _axes(self, j: _ResolvedJoint):
        oMf = self.data.oMf[j.parent_frame]
        return oMf.act(j.origin), oMf.rotation @ j.axis

    def _project(self, j: _ResolvedJoint, f_world: pin.Force) -> float:
        p, u = self._axes(j)
        return float(u @ (f_world.angular - np.cross(p, f_world.linear)))

    def joint_torques(self, q, v, a, frame=None) -> np.ndarray:
        """Torque about each device joint (module docstring), with the ground loads of ``frame``
        (a :class:`~cfmest.method.estimator.FrameEstimate`; None: no ground load)."""

        pm, data = self.model.model, self.data
        q, v, a = (np.asarray(x, float) for x in (q, v, a))
        pin.forwardKinematics(pm, data, q)
        pin.updateFramePlacements(pm, data)
        items = []
        if frame is not None:
            for i, side in enumerate(("left", "right")):
                f = np.asarray(frame.force[i], float)
                if np.any(f) and np.all(np.isfinite(frame.cop[i])):
                    items.append((self.model.feet[side].joint_id, f, np.asarray(frame.cop[i], float),
                                  np.asarray(frame.free_moment[i], float)))
        fext = _fext(pm, data, items)
        pin.rnea(pm, data, q, v, a, fext)
        return np.array([self._project(j, data.oMi[j.joint].act(data.f[j.joint])) for j in self.joints])

    def device_moments(self, state, estimate) -> dict[str, np.ndarray]:
        """:meth:`joint_torques` over a motion: ``{device joint: (N,)}`` with the ground loads of each frame
        of ``estimate`` (an :class:`~cfmest.method.estimator.Estimate` of ``state``); zero where the frame is invalid,
        as its joint moments are."""
        from types import SimpleNamespace

        out = np.zeros((len(estimate), len(self.joints)))
        for i in range(len(estimate)):
            if estimate.state[i] < 0 or not (np.isfinite(state.q[i]).all() and np.isfinite(state.a[i]).all()):
                continue
            frame = SimpleNamespace(force=estimate.force[i], cop=estimate.cop[i], free_moment=estimate.free_moment[i])
            out[i] = self.joint_torques(state.q[i], state.v[i], state.a[i], frame)
        return {name: out[:, k] for k, name in enumerate(self.joint_names)}

    def compensation_torques(self, q, v, a) -> np.ndarray:
        """Torque about each device joint that the device's own distal links need (weight and inertia)."""
        pm, data = self.model.model, self.data
        q, v, a = (np.asarray(x, float) for x in (q, v, a))
        pin.forwardKinematics(pm, data, q, v, a)
        pin.updateFramePlacements(pm, data)
        g = pin.Motion(pm.gravity.linear, np.zeros(3))
        out = []
        for j in self.joints:
            total = pin.Force.Zero()
            for i in j.subtree_links:
                jid = self._link_joints[i]
                Y = self._link_inertia[i]
                vi = data.v[jid]
                ai = data.a[jid] - data.oMi[jid].actInv(g)  # gravity as an upward acceleration of the frame
                f = Y * ai + vi.cross(Y * vi)
                total += data.oMi[jid].act(f)
            out.append(self._project(j, total))
        return np.array(out)

    def _relative_rotations(self, q) -> list[np.ndarray]:
        pm, data = self.model.model, self.data
        pin.framesForwardKinematics(pm, data, np.asarray(q, float))
        names = [k.name for k in self.spec.links]
        out = []
        for j, spec_j in zip(self.joints, self.spec.joints):
            child = self._link_frames[names.index(spec_j.child)]
            out.append(data.oMf[j.parent_frame].rotation.T @ data.oMf[child].rotation)
        return out

    def device_angles(self, q) -> np.ndarray:
        """Rotation of each device joint's child body relative to its parent body about the device axis,
        from the default pose (swing-twist: the twist angle, rad)."""
        out = []
        for j, R, R0 in zip(self.joints, self._relative_rotations(q), self._R0):
            quat = pin.Quaternion(R0.T @ R)
            w, xyz = quat.w, np.array([quat.x, quat.y, quat.z])
            out.append(2.0 * np.arctan2(xyz @ j.axis, w))
        return np.array(out)


def _fext(pm: pin.Model, data: pin.Data, items):
    """External forces per joint (LOCAL) from world wrenches ``(joint, f, point, free moment)``;
    needs ``data.oMi`` for the current ``q``."""
    fext = pin.StdVec_Force()
    for _ in range(pm.njoints):
        fext.append(pin.Force.Zero())
    for jid, f, p, tfree in items:
        fext[jid] += data.oMi[jid].actInv(pin.Force(f, np.cross(p, f) + tfree))
    return fext
