"""MuJoCo model (MJCF) export: the converted OpenSim model with the same dynamics, sole contacts and a floor.

:func:`build_mjcf` turns the URDF chain of :func:`cfmest.model.convert.convert` into a
MuJoCo model that can be simulated (``cfmest convert MODEL.osim --mjcf OUT.xml``):

* **One MuJoCo body per OpenSim body, several joints per body.** The URDF chain
  of an OpenSim joint, ``X(q) = O₁ M₁(q₁) O₂ M₂(q₂) ⋯ Oₖ Mₖ(qₖ) O_f`` (origins
  ``Oᵢ``, joint motions ``Mᵢ`` about/along axis ``aᵢ`` through the joint frame's
  origin, an optional fixed offset ``O_f``), is rewritten exactly as MuJoCo's
  body-fixed sequence of joints in one body. With ``Sᵢ = O₁⋯Oᵢ`` and
  ``S = Sₖ O_f`` (the chain at ``q = 0``),

      X(q) = S · Π (Eᵢ Mᵢ(qᵢ) Eᵢ⁻¹),   Eᵢ = S⁻¹ Sᵢ,

  so the body sits at ``S`` in its parent and joint ``i`` has ``pos`` = the
  translation of ``Eᵢ`` and ``axis`` = ``rot(Eᵢ) aᵢ`` in the body frame (MuJoCo
  applies a body's joints in order, each in the frame moved by the previous
  ones). The massless links of the URDF disappear, so nothing needs a
  placeholder mass: the masses, centres of mass and inertias are exactly
  OpenSim's (``inertiafromgeom`` off, the sole geoms carry no mass).
* **Joint names are the URDF's**, so a state maps one to one by name onto the
  Pinocchio model of the same conversion (:meth:`MjcfModel.to_mujoco`). No joint
  limits (OpenSim's ranges are not enforced either), damping, armature or
  friction loss.
* **Coupled joints** (an axis moving by a function of its coordinate, e.g. the
  gait2354 knee translations; a coupler's dependent coordinate) are kept as
  joints and tied to their coordinate's joint by a MuJoCo joint equality, whose
  function is a quartic polynomial: the least-squares quartic of the joint's
  function over the coordinate's range. Its largest deviation from the exact
  function is reported (:attr:`MjcfExport.couplings`) and written in the XML as
  a comment: in simulation the coupled joints follow the quartic, while the
  dynamics in joint space (``mj_inverse`` on a given ``qpos, qvel, qacc``) are
  exact. Locked coordinates are held at their default by a joint equality.
* **Sole contact geometry**: one sphere (radius :attr:`ContactParams.radius`) per
  point of each foot's sole polygon (``model.feet[side].geometry.sole``), in
  the foot body's frame. The sole points of the default geometry are skin
  markers at different heights (and a scaled model's two feet need not stand
  at one height); each is moved along the vertical of the model's default pose
  onto the horizontal plane through the lowest sole point of both feet, and the
  sphere sits on that plane. So the default pose stands flat on both feet, and
  the spheres' ground projections in that pose are those of the sole polygons.
* **Floor**: a plane at ``ground_height`` with normal ``up``. Only foot–floor
  pairs collide (feet: ``contype 1, conaffinity 0``; floor: ``0, 1``).

MuJoCo is optional: this module imports it under a guard and
:func:`require_mujoco` raises with the install hint.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.convert import Conversion, convert
from ..errors import ModelError
from ..extras import require
from ..model.feet import SIDES
from ..osim import GROUND

try:  # optional dependency
    import mujoco

    HAVE_MUJOCO = hasattr(mujoco, "MjSpec")
except ImportError:  # pragma: no cover - depends on the environment
    mujoco = None
    HAVE_MUJOCO = False

def require_mujoco() -> None:
    """Raise :class:`cfmest.extras.MissingExtraError` with the install hint when MuJoCo is missing."""
    if not HAVE_MUJOCO:
        require("mujoco", "the MuJoCo export", "mujoco", attribute="MjSpec")


@dataclass(frozen=True)
class ContactParams:
    """Contact and simulation settings written into the MJCF.

    Attributes:
        radius: sphere radius of each sole point (m).
        friction: MuJoCo ``friction`` of the sole geoms (sliding, torsional, rolling).
        solref: ``(timeconst, dampratio)`` of the sole contacts.
        solimp: ``(dmin, dmax, width, midpoint, power)`` of the sole contacts.
        condim: contact dimensionality (3: normal + sliding friction).
        cone: ``"pyramidal"`` or ``"elliptic"`` friction cone.
        timestep: s.
        integrator: ``"Euler"``, ``"implicitfast"``, ``"implicit"`` or ``"RK4"``.
        tolerance, iterations, ls_tolerance: constraint solver (Newton) tolerance, iteration cap and
            line-search tolerance. With MuJoCo's defaults (1e-8, 100, 0.01) the solver may stop where
            ``M qacc + c − Jᵀ f`` is ~1e-5 of the contact force; these bring it to rounding.
        equality_solref, equality_solimp: ``solref`` and ``solimp`` of the joint equalities (coupled and
            locked joints): stiff, as these stand for kinematic functions.
    """

    radius: float = 0.01
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    solref: tuple[float, float] = (0.02, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    condim: int = 3
    cone: str = "pyramidal"
    timestep: float = 0.001
    integrator: str = "Euler"
    tolerance: float = 1e-14
    iterations: int = 1000
    ls_tolerance: float = 1e-8
    equality_solref: tuple[float, float] = (0.002, 1.0)
    equality_solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)

    def __post_init__(self):
        if not self.radius > 0:
            raise ValueError(f"sphere radius must be positive, got {self.radius}")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone must be 'pyramidal' or 'elliptic', got {self.cone!r}")
        if self.integrator not in ("Euler", "implicitfast", "implicit", "RK4"):
            raise ValueError(f"unknown integrator {self.integrator!r}")

    def describe(self) -> str:
        """One line with every setting (for reports)."""
        return (f"sole spheres r = {self.radius * 1000:g} mm, friction {self.friction}, condim {self.condim}, "
                f"{self.cone} cone, solref {self.solref}, solimp {self.solimp}, timestep {self.timestep * 1000:g} ms, "
                f"integrator {self.integrator}, solver tolerance {self.tolerance:g} (line search {self.ls_tolerance:g}, "
                f"{self.iterations} iterations), "
                f"joint equalities solref {self.equality_solref} "
                f"solimp {self.equality_solimp}")


@dataclass(frozen=True)
class Coupling:
    """A joint tied to its coordinate's joint by a MuJoCo joint equality (quartic polynomial)."""

    joint: str
    coordinate_joint: str | None  #: None for a locked coordinate (held at a constant)
    polycoef: tuple[float, ...]
    max_error: float  #: largest |quartic − exact function| over the coordinate's range (rad or m)


@dataclass(frozen=True)
class MjcfExport:
    """An exported MuJoCo model.

    Attributes:
        xml: the MJCF text.
        joints: joint names (those of the URDF's moving joints).
        foot_geoms: side → names of the sole spheres.
        foot_bodies: side → foot body name.
        floor: name of the floor geom.
        couplings: the joint equalities and their fit errors.
        contact: the contact settings used.
    """

    xml: str
    joints: tuple[str, ...]
    foot_geoms: dict
    foot_bodies: dict
    floor: str
    couplings: tuple[Coupling, ...]
    contact: ContactParams

    def compile(self):
        """``mujoco.MjModel`` of the XML."""
        require_mujoco()
        return mujoco.MjModel.from_xml_string(self.xml)


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def _inv(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ p
    return out


def _linear(j) -> tuple[float, float] | None:
    """``(slope, offset)`` when the joint's value is a linear function of its coordinate (nonzero slope)."""
    x = np.array([-1.0, 0.3, 1.7])
    y = np.asarray(j.function(x)[0], float)
    slope = (y[2] - y[0]) / (x[2] - x[0])
    offset = y[0] - slope * x[0]
    if abs(slope) < 1e-12 or not np.allclose(slope * x + offset, y, rtol=0, atol=1e-14):
        return None
    return float(slope), float(offset)


def _primary_joints(conv: Conversion) -> dict:
    """Coordinate → ``(joint, slope, offset)``: the joint that carries it in MuJoCo, its value
    ``slope · c + offset``. Preference: the joint named after the coordinate, moving as it does (the
    converter's usual case); else the first joint linear in it (e.g. a mirrored axis, slope −1)."""
    out: dict = {}
    for j in conv.moving_joints:
        if j.via:
            continue
        lin = _linear(j)
        if lin is None:
            continue
        best = j.name == j.coordinate and lin == (1.0, 0.0)
        if j.coordinate not in out or (best and not out[j.coordinate][3]):
            out[j.coordinate] = (j, lin[0], lin[1], best)
    return {c: v[:3] for c, v in out.items()}


def _chains(conv: Conversion) -> tuple[dict[str, list], list[tuple[str, str]]]:
    """Real body → the URDF joints from its parent body to it, in order (intermediate links skipped)."""
    bodies = {b.name for b in conv.model.bodies}
    by_parent: dict[str, list] = {}
    for j in conv.joints:
        by_parent.setdefault(j.parent, []).append(j)
    chains: dict[str, list] = {}
    order: list[tuple[str, str]] = []  # (parent body, child body) in tree order

    def walk(body: str):
        for j0 in by_parent.get(body, []):
            chain, j = [j0], j0
            while j.child not in bodies:
                nxt = by_parent.get(j.child, [])
                if len(nxt) != 1:
                    raise ModelError(f"link {j.child!r} of joint {j.name!r} has {len(nxt)} child joints, expected one")
                j = nxt[0]
                chain.append(j)
            chains[j.child] = chain
            order.append((body, j.child))
            walk(j.child)

    walk(GROUND)
    return chains, order


def _polyfit(fn, rng, slope: float = 1.0, offset: float = 0.0, deg: int = 4):
    """Least-squares quartic ``y(x)`` of a joint's function ``y = fn(c)`` in the primary joint's value
    ``x = slope · c + offset`` over the coordinate's range; returns the coefficients (ascending) and the
    largest deviation."""
    lo, hi = rng
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
        lo, hi = -np.pi, np.pi
    c = np.linspace(lo, hi, 401)
    x = slope * c + offset
    y = np.asarray(fn(c)[0], float)
    coef = np.polynomial.polynomial.polyfit(x, y, deg)
    err = float(np.abs(np.polynomial.polynomial.polyval(x, coef) - y).max())
    return tuple(float(v) for v in coef), err


def _contact_points(model, c0: np.ndarray) -> dict:
    """Side → ``(points, up)``: the sole points of each foot moved along the world vertical at coordinates
    ``c0`` (the model's default pose) onto the horizontal plane through the lowest sole point of both feet,
    in the foot frame, and that vertical in the foot frame."""
    import pinocchio as pin

    pin.framesForwardKinematics(model.model, model.data, model.state(c0))
    out, lowest = {}, np.inf
    for side in SIDES:
        X = model.data.oMf[model.feet[side].frame_id]
        world = np.array([X.act(p) for p in np.asarray(model.feet[side].geometry.sole, float)])
        lowest = min(lowest, float((world @ model.up).min()))
    for side in SIDES:
        X = model.data.oMf[model.feet[side].frame_id]
        up = X.rotation.T @ model.up
        P = np.asarray(model.feet[side].geometry.sole, float)
        h = np.array([X.act(p) for p in P]) @ model.up
        out[side] = (P - np.outer(h - lowest, up), up)
    return out


def build_mjcf(osim_path: str | Path, feet=None, contact: ContactParams = ContactParams(),
               ground_height: float = 0.0) -> MjcfExport:
    """The MuJoCo model of an OpenSim model (module docstring).

    Args:
        osim_path: the ``.osim`` file.
        feet: as for :func:`cfmest.model.convert.convert` (default: found by name).
        contact: contact and simulation settings.
        ground_height: floor height along the up axis (m).

    Raises:
        ModelError: a coordinate without a joint linear in it, a body MuJoCo refuses. A model without
            feet is exported without sole geometry (``foot_geoms`` empty).
        MissingExtraError: MuJoCo is not installed (with the install hint).
    """
    require_mujoco()
    from ..model.model import Model

    conv = convert(osim_path, feet)
    model = Model.from_osim(osim_path, feet=feet, ground_height=ground_height)
    return mjcf_from_conversion(conv, model, contact, ground_height)


def mjcf_from_conversion(conv: Conversion, model, contact: ContactParams = ContactParams(),
                         ground_height: float = 0.0) -> MjcfExport:
    """:func:`build_mjcf` from a conversion and the :class:`~cfmest.model.Model` loaded from it."""
    require_mujoco()
    om = conv.model
    coords = {c.name: c for c in om.coordinates}
    chains, order = _chains(conv)
    root = ET.Element("mujoco", model=om.name or "cfmest")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", balanceinertia="false",
                  boundmass="0", boundinertia="0", fusestatic="false", autolimits="false")
    ET.SubElement(root, "option", timestep=_f(contact.timestep), gravity=_v(om.gravity),
                  integrator=contact.integrator, cone=contact.cone, tolerance=_f(contact.tolerance),
                  ls_tolerance=_f(contact.ls_tolerance), iterations=str(contact.iterations))
    world = ET.SubElement(root, "worldbody")
    up = np.asarray(model.up, float)
    ET.SubElement(world, "geom", name="floor", type="plane", size="10 10 0.1", pos=_v(ground_height * up),
                  quat=_v(_z_to(up)), contype="0", conaffinity="1", condim=str(contact.condim),
                  friction=_v(contact.friction), solref=_v(contact.solref), solimp=_v(contact.solimp))

    mj_body = {GROUND: world}
    joint_names: list[str] = []
    for parent, child in order:
        chain = chains[child]
        S = np.eye(4)
        prefixes = []
        for j in chain:
            S = S @ np.asarray(j.origin, float)
            if j.type != "fixed":
                prefixes.append((j, S.copy()))
            elif j is not chain[-1]:
                raise ModelError(f"fixed joint {j.name!r} inside a joint chain (only a final offset is expected)",
                                 om.path)
        b = ET.SubElement(mj_body[parent], "body", name=child, pos=_v(S[:3, 3]), quat=_v(_quat(S[:3, :3])))
        body = om.body(child)
        mass, I = float(body.mass), np.asarray(body.inertia, float)
        moving = bool(prefixes) or _has_moving_ancestor(child, chains, order)
        if moving and (mass < mujoco.mjMINVAL or np.linalg.eigvalsh(I).min() < mujoco.mjMINVAL):
            raise ModelError(f"body {child!r} has mass {mass:g} kg and inertia eigenvalues "
                             f"{np.linalg.eigvalsh(I).round(12).tolist()}: MuJoCo refuses a moving body without "
                             "mass or rotational inertia", om.path)
        if mass > 0:
            ET.SubElement(b, "inertial", pos=_v(body.com), mass=_f(mass),
                          fullinertia=_v([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))
        Sinv = _inv(S)
        for j, Si in prefixes:
            E = Sinv @ Si
            ET.SubElement(b, "joint", name=j.name, type="hinge" if j.type == "revolute" else "slide",
                          pos=_v(E[:3, 3]), axis=_v(E[:3, :3] @ np.asarray(j.axis, float)), limited="false")
            joint_names.append(j.name)
        mj_body[child] = b

    # feet
    c0 = np.array([model_default(om, n) for n in model.coordinates])
    foot_geoms, foot_bodies = {}, {}
    soles = _contact_points(model, c0) if model.feet else {}
    for side in (SIDES if model.feet else ()):  # a model without feet gets no sole geometry
        g = model.feet[side].geometry
        if g.body not in mj_body:
            raise ModelError(f"{side} foot body {g.body!r} is not a body of the MJCF model", om.path)
        pts, up_foot = soles[side]
        names = []
        for k, p in enumerate(pts):
            name = f"sole_{side}_{k}"
            ET.SubElement(mj_body[g.body], "geom", name=name, type="sphere", size=_f(contact.radius),
                          pos=_v(p + contact.radius * up_foot), contype="1", conaffinity="0",
                          condim=str(contact.condim), friction=_v(contact.friction), solref=_v(contact.solref),
                          solimp=_v(contact.solimp), group="3")
            names.append(name)
        foot_geoms[side] = tuple(names)
        foot_bodies[side] = g.body

    # joint equalities: coupled joints follow their coordinate's primary joint; locked coordinates stay put
    primary = _primary_joints(conv)
    couplings: list[Coupling] = []
    for j in conv.moving_joints:
        assert j.coordinate is not None  # a moving joint has its coordinate
        if j.coordinate not in primary:
            raise ModelError(f"joint {j.name!r} moves with coordinate {j.coordinate!r}, none of whose joints is "
                             "linear in it: the MJCF export needs one such joint per coordinate", om.path)
        pj, slope, offset = primary[j.coordinate]
        if pj.name == j.name:
            if coords[j.coordinate].locked:
                value = slope * float(coords[j.coordinate].default) + offset
                couplings.append(Coupling(j.name, None, (value, 0.0, 0.0, 0.0, 0.0), 0.0))
            continue
        coef, err = _polyfit(j.function, coords[j.coordinate].range, slope, offset)
        couplings.append(Coupling(j.name, pj.name, coef, err))
    if couplings:
        eq = ET.SubElement(root, "equality")
        for cp in couplings:
            attrs = dict(name=f"{cp.joint}_coupling", joint1=cp.joint, polycoef=_v(cp.polycoef),
                         solref=_v(contact.equality_solref), solimp=_v(contact.equality_solimp))
            if cp.coordinate_joint is not None:
                attrs["joint2"] = cp.coordinate_joint
            ET.SubElement(eq, "joint", attrs)

    ET.indent(root)
    xml = _header(conv, contact, couplings) + ET.tostring(root, encoding="unicode") + "\n"
    try:
        mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot compile the exported model: {str(exc).strip().splitlines()[0]}",
                         om.path) from None
    return MjcfExport(xml, tuple(joint_names), foot_geoms, foot_bodies, "floor", tuple(couplings), contact)


def _f(x) -> str:
    return repr(float(x))


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _z_to(up: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of the rotation taking +z to ``up`` (a plane's normal)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, up)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.array([1.0, 0, 0, 0]) if up[2] > 0 else np.array([0.0, 1.0, 0, 0])
    half = np.arctan2(s, z @ up) / 2
    return np.r_[np.cos(half), np.sin(half) * axis / s]


def model_default(om, name: str) -> float:
    """Default value of coordinate ``name`` of an OpenSim model."""
    for c in om.coordinates:
        if c.name == name:
            return float(c.default)
    raise ModelError(f"no coordinate {name!r}", om.path)


def _has_moving_ancestor(body: str, chains: dict, order) -> bool:
    parent = {c: p for p, c in order}
    b = body
    while b in parent and parent[b] != GROUND:
        b = parent[b]
        if any(j.type != "fixed" for j in chains[b]):
            return True
    return False


def _header(conv: Conversion, contact: ContactParams, couplings) -> str:
    lines = [f"Made by cfmest from {Path(conv.model.path).name} (exact masses, inertias and kinematics in joint space).",
             f"Contact: {contact.describe()}."]
    for cp in couplings:
        if cp.coordinate_joint is None:
            lines.append(f"{cp.joint}: locked at {cp.polycoef[0]:g}.")
        else:
            lines.append(f"{cp.joint} = quartic({cp.coordinate_joint}), largest deviation from OpenSim's "
                         f"function {cp.max_error:.2e} over the coordinate's range.")
    body = "\n".join("  " + ln.replace("--", "- -") for ln in lines)
    return f"<!--\n{body}\n-->\n"


def write_mjcf(osim_path: str | Path, out: str | Path, feet=None, contact: ContactParams = ContactParams(),
               ground_height: float = 0.0) -> MjcfExport:
    """Build (:func:`build_mjcf`) and write the MJCF atomically; returns the export."""
    from ..osim.storage import atomic_write_text

    exp = build_mjcf(osim_path, feet, contact, ground_height)
    atomic_write_text(Path(out), exp.xml)
    return exp


class MjcfModel:
    """A compiled exported model with the state map to the Pinocchio model of the same conversion.

    The joints of both are the URDF's 1-DoF joints with the same names, so
    ``qpos[jnt_qposadr[j]] = q[idx_q(j)]`` (and likewise for velocities and
    accelerations: no free joint, no conversion).
    """

    def __init__(self, export: MjcfExport, model):
        require_mujoco()
        self.export = export
        self.cfmest_model = model
        self.model = export.compile()
        self.data = mujoco.MjData(self.model)
        pm = model.model
        iq, iv, jq, jv = [], [], [], []
        for name in export.joints:
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if not pm.existJointName(name):
                raise ModelError(f"MuJoCo joint {name!r} is not a joint of the Pinocchio model")
            pj = pm.joints[pm.getJointId(name)]
            iq.append(pj.idx_q)
            iv.append(pj.idx_v)
            jq.append(int(self.model.jnt_qposadr[jid]))
            jv.append(int(self.model.jnt_dofadr[jid]))
        if self.model.nv != pm.nv or len(jv) != pm.nv:
            raise ModelError(f"MuJoCo model has nv={self.model.nv}, Pinocchio nv={pm.nv}")
        self.iq, self.iv = np.array(iq), np.array(iv)
        self.jq, self.jv = np.array(jq), np.array(jv)

    def to_mujoco(self, q, v=None, a=None):
        """``(qpos, qvel, qacc)`` of one Pinocchio state (``None`` passes through)."""
        qpos = np.zeros(self.model.nq)
        qpos[self.jq] = np.asarray(q, float)[self.iq]
        out = [qpos]
        for x in (v, a):
            if x is None:
                out.append(None)
            else:
                y = np.zeros(self.model.nv)
                y[self.jv] = np.asarray(x, float)[self.iv]
                out.append(y)
        return tuple(out)

    def to_pinocchio(self, qpos, qvel=None, qacc=None):
        """Pinocchio ``(q, v, a)`` of MuJoCo ``(qpos, qvel, qacc)``, batched over a leading axis."""
        qpos = np.asarray(qpos, float)
        q = np.zeros(qpos.shape[:-1] + (self.cfmest_model.nq,))
        q[..., self.iq] = qpos[..., self.jq]
        out = [q]
        for x in (qvel, qacc):
            if x is None:
                out.append(None)
            else:
                x = np.asarray(x, float)
                y = np.zeros(x.shape[:-1] + (self.cfmest_model.nv,))
                y[..., self.iv] = x[..., self.jv]
                out.append(y)
        return tuple(out)

    def inverse(self, q, v, a) -> np.ndarray:
        """``qfrc_inverse`` (Pinocchio order) of each frame with contacts, constraints and limits off:
        the rigid-body joint torques, comparable with Pinocchio's RNEA."""
        m, d = self.model, self.data
        saved = m.opt.disableflags
        for name in ("mjDSBL_CONSTRAINT", "mjDSBL_CONTACT", "mjDSBL_EQUALITY", "mjDSBL_LIMIT"):
            m.opt.disableflags |= int(getattr(mujoco.mjtDisableBit, name))
        try:
            q, v, a = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
            out = np.empty((q.shape[0], self.cfmest_model.nv))
            for i in range(q.shape[0]):
                d.qpos[:], d.qvel[:], d.qacc[:] = self.to_mujoco(q[i], v[i], a[i])
                mujoco.mj_inverse(m, d)
                out[i, self.iv] = d.qfrc_inverse[self.jv]
        finally:
            m.opt.disableflags = saved
        return out
