"""Optional MuJoCo back end: an independent cross-check of cfmest's Pinocchio dynamics.

:class:`MujocoModel` compiles the *same URDF* that Pinocchio reads with
MuJoCo's own URDF importer (via ``mujoco.MjSpec``) and evaluates inverse
dynamics (``mj_inverse``) and the total ground wrench there, with Pinocchio's
``q, v, a`` converted to MuJoCo's ``qpos, qvel, qacc``. Nothing in cfmest
needs MuJoCo: this module imports it under a guard (:data:`HAVE_MUJOCO`).

How the MuJoCo model is made to match Pinocchio exactly:

* **Geometry is dropped.** ``<visual>``/``<collision>`` (and any ``<mujoco>``
  extension) are removed from the URDF text before parsing: the dynamics only
  need the explicit ``<inertial>`` elements, and the meshes (often
  ``package://`` paths) need not be found. ``inertiafromgeom`` is off,
  ``balanceinertia`` off, ``boundmass``/``boundinertia`` 0, ``fusestatic`` off
  (every link stays a body; fusing would be exact too, but this keeps names).
* **Massless links stay massless.** The converter puts massless links between
  the 1-DoF joints of an OpenSim joint chain (and the example-robot-data human
  has ``*_virtual`` links). MuJoCo's compiler refuses any moving body with mass
  or inertia below ``mjMINVAL``, even when its descendants have mass. Such
  links are given a placeholder inertia for compilation only; the compiled
  ``body_mass``/``body_inertia`` of those bodies are then set back to exactly
  zero and ``mj_setConst`` refreshes the derived constants. MuJoCo's runtime
  (``mj_comPos``/RNE) takes masses from these arrays and has no objection to a
  massless body whose subtree has mass, so the masses and inertias are exactly
  Pinocchio's.
* **Free-flyer root**: a ``freejoint`` is added to the root link's body
  (``alignfree`` off, so the joint frame is the link frame, as in Pinocchio).
* **Nothing but rigid-body dynamics**: gravity ``opt.gravity`` = Pinocchio's
  (``-g·up``); contacts, limits, equality, friction loss, springs, dampers,
  actuation and all constraints disabled; damping, armature, friction loss and
  stiffness zeroed.

Free-flyer conventions (the base joint only; 1-DoF joints map one to one by name):

=============  ===============================================  ==========================================
               Pinocchio ``JointModelFreeFlyer``                MuJoCo free joint
=============  ===============================================  ==========================================
position       ``[p, (x, y, z, w)]``                            ``[p, (w, x, y, z)]``
velocity       ``[Rᵀ ṗ, ω_local]`` (body twist, local frame)     ``[ṗ (world), ω_local]``
acceleration   ``d/dt`` of the above (local spatial accel.)     ``[p̈ (world), ω̇_local]``
gen. force     ``[f_local, m_local(base origin)]``              ``[f_world, m_local(base origin)]``
=============  ===============================================  ==========================================

so ``qvel_lin = R v_lin``, and since ``d/dt(Rᵀ ṗ) = Rᵀ p̈ − ω × (Rᵀ ṗ)``,
``qacc_lin = R (a_lin + ω × v_lin)`` (the spatial/classical acceleration
difference); forces map back by duality, ``τ_pin,lin = Rᵀ τ_mj,lin``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import ModelError

try:  # optional dependency
    import mujoco

    HAVE_MUJOCO = hasattr(mujoco, "MjSpec")
except ImportError:  # pragma: no cover - depends on the environment
    mujoco = None
    HAVE_MUJOCO = False

#: Placeholder inertia given to massless links for compilation only (then reset to zero).
_PLACEHOLDER_MASS = 1.0
_PLACEHOLDER_INERTIA = (1.0, 1.0, 1.0)

#: Disable bits for everything that is not rigid-body dynamics (names that exist in the installed MuJoCo).
_DISABLE = ("mjDSBL_CONSTRAINT", "mjDSBL_CONTACT", "mjDSBL_LIMIT", "mjDSBL_EQUALITY", "mjDSBL_FRICTIONLOSS",
            "mjDSBL_SPRING", "mjDSBL_DAMPER", "mjDSBL_PASSIVE", "mjDSBL_ACTUATION")


def _require_mujoco():
    if not HAVE_MUJOCO:
        raise ImportError("the MuJoCo back end needs the mujoco package (>= 3.2): pip install 'cfmest[mujoco]'")


def _urdf_text(urdf: str | Path) -> str:
    """URDF text from a string or a path."""
    if isinstance(urdf, Path) or not str(urdf).lstrip().startswith("<"):
        p = Path(urdf)
        if not p.is_file():
            raise ModelError("URDF file not found", p)
        return p.read_text()
    return str(urdf)


def strip_geometry(urdf_text: str) -> str:
    """The URDF without ``<visual>``, ``<collision>`` and ``<mujoco>`` elements (dynamics only)."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as exc:
        raise ModelError(f"not a valid URDF: not XML ({exc})") from None
    if root.tag != "robot":
        raise ModelError(f"not a valid URDF: root element is <{root.tag}>, expected <robot>")
    for ext in root.findall("mujoco"):
        root.remove(ext)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    return ET.tostring(root, encoding="unicode")


def _rotation(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion given as (x, y, z, w)."""
    x, y, z, w = quat_xyzw
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


class MujocoModel:
    """A MuJoCo model of a URDF, with state and force maps to a Pinocchio model of the same URDF.

    Args:
        urdf: URDF text or path (the one the Pinocchio model was built from).
        pin_model: The ``pinocchio.Model``; gives gravity, the joint order and
            whether the root is a free flyer (its first joint is ``JointModelFreeFlyer``).

    Attributes:
        model, data: ``mujoco.MjModel``/``MjData``.
        free_flyer: True when the root is a free joint.
        massless_bodies: Names of the bodies kept massless (see the module notes).
        point_mass_bodies: Names of the bodies with mass but no rotational inertia (kept so).

    Build it for a :class:`cfmest.model.model.Model` with :meth:`for_model`.
    """

    def __init__(self, urdf: str | Path, pin_model):
        _require_mujoco()
        self.pin_model = pin_model
        self.free_flyer = pin_model.njoints > 1 and pin_model.joints[1].shortname() == "JointModelFreeFlyer"
        spec = mujoco.MjSpec.from_string(strip_geometry(_urdf_text(urdf)))
        c = spec.compiler
        c.fusestatic = False
        c.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        c.balanceinertia = False
        c.boundmass = 0.0
        c.boundinertia = 0.0
        c.discardvisual = True
        if hasattr(c, "alignfree"):
            c.alignfree = False
        roots = [b for b in spec.bodies[1:] if b.parent.name == spec.worldbody.name]
        if len(roots) != 1:
            raise ModelError(f"URDF should have one root link, MuJoCo found {[b.name for b in roots]}")
        self.root_body = roots[0].name
        if self.free_flyer:
            roots[0].add_freejoint(name="root_joint")
        massless: list = []
        pointlike: list = []
        for b in spec.bodies[1:]:
            if _has_inertia(b):
                continue
            # MuJoCo refuses moving bodies without mass or rotational inertia: placeholder now, zero after compiling
            (massless if b.mass < mujoco.mjMINVAL else pointlike).append(b.name)
            b.explicitinertial = True
            if b.mass < mujoco.mjMINVAL:
                b.mass = _PLACEHOLDER_MASS
                b.ipos = np.zeros(3)
                b.iquat = np.array([1.0, 0, 0, 0])
            b.fullinertia = np.array([np.nan, 0, 0, 0, 0, 0])
            b.inertia = np.array(_PLACEHOLDER_INERTIA)
        try:
            m = spec.compile()
        except ValueError as exc:
            raise ModelError(f"MuJoCo cannot compile the URDF: {str(exc).strip().splitlines()[0]}") from None
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in massless]
        m.body_mass[ids] = 0.0
        m.body_inertia[ids + [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in pointlike]] = 0.0
        m.dof_damping[:] = 0.0
        m.dof_armature[:] = 0.0
        m.dof_frictionloss[:] = 0.0
        m.jnt_stiffness[:] = 0.0
        m.body_gravcomp[:] = 0.0
        m.opt.gravity[:] = np.asarray(pin_model.gravity.linear, float)
        for name in _DISABLE:
            bit = getattr(mujoco.mjtDisableBit, name, None)
            if bit is not None:
                m.opt.disableflags |= int(bit)
        m.opt.wind[:] = 0.0
        m.opt.density = 0.0
        m.opt.viscosity = 0.0
        self.model = m
        self.data = mujoco.MjData(m)
        mujoco.mj_setConst(m, self.data)
        self.massless_bodies = tuple(massless)
        self.point_mass_bodies = tuple(pointlike)
        self._map_joints()

    @classmethod
    def for_model(cls, model, urdf: str | Path | None = None) -> "MujocoModel":
        """The MuJoCo twin of a :class:`cfmest.model.model.Model`.

        Args:
            model: The cfmest model.
            urdf: Its URDF text or path; default from ``model.source``
                (an ``.osim`` is converted again with :func:`cfmest.model.convert.convert`).
        """
        if urdf is None:
            src = Path(model.source)
            if src.suffix.lower() == ".osim":
                from ..model.convert import convert, to_urdf_string

                urdf = to_urdf_string(convert(src))
            elif src.is_file():
                urdf = src
            else:
                raise ModelError("cannot tell which URDF the model came from: pass urdf=", model.source)
        return cls(urdf, model.model)

    # ------------------------------------------------------------------ joint maps
    def _map_joints(self):
        pm, m = self.pin_model, self.model
        mj_names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in range(m.njnt)}
        iq, iv, jq, jv, unbounded = [], [], [], [], []
        self._ff = None
        for jid in range(1, pm.njoints):
            jm, name = pm.joints[jid], pm.names[jid]
            kind = jm.shortname()
            if jid == 1 and self.free_flyer:
                j = mj_names.pop("root_joint")
                self._ff = (jm.idx_q, jm.idx_v, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]))
                self._ff_body = int(m.jnt_bodyid[j])
                continue
            if name not in mj_names:
                raise ModelError(f"Pinocchio joint {name!r} is not a joint of the MuJoCo model")
            j = mj_names.pop(name)
            if jm.nv != 1 or int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ModelError(f"joint {name!r}: only 1-DoF joints (and a free-flyer root) are supported, got {kind}")
            iv.append(jm.idx_v)
            jq.append(int(m.jnt_qposadr[j]))
            jv.append(int(m.jnt_dofadr[j]))
            iq.append(jm.idx_q)
            unbounded.append(jm.nq == 2)  # continuous joint: Pinocchio stores (cos θ, sin θ)
        if mj_names:
            raise ModelError(f"MuJoCo joints without a Pinocchio twin: {', '.join(mj_names)}")
        self._iq, self._iv = np.array(iq, int), np.array(iv, int)
        self._jq, self._jv = np.array(jq, int), np.array(jv, int)
        self._unbounded = np.array(unbounded, bool)
        if m.nv != pm.nv:
            raise ModelError(f"MuJoCo model has nv={m.nv}, Pinocchio nv={pm.nv}")

    @property
    def total_mass(self) -> float:
        return float(self.model.body_mass.sum())

    # ------------------------------------------------------------------ state maps
    def to_mujoco(self, q, v=None, a=None):
        """MuJoCo ``(qpos, qvel, qacc)`` of one Pinocchio state (``None`` passes through)."""
        q = np.asarray(q, float)
        qpos = np.zeros(self.model.nq)
        qvel = None if v is None else np.zeros(self.model.nv)
        qacc = None if a is None else np.zeros(self.model.nv)
        th = q[self._iq].copy()
        if self._unbounded.any():
            k = self._iq[self._unbounded]
            th[self._unbounded] = np.arctan2(q[k + 1], q[k])
        qpos[self._jq] = th
        if v is not None:
            v = np.asarray(v, float)
            qvel[self._jv] = v[self._iv]
        if a is not None:
            a = np.asarray(a, float)
            qacc[self._jv] = a[self._iv]
        if self._ff is not None:
            pq, pv, mq, mv = self._ff
            quat = q[pq + 3:pq + 7] / np.linalg.norm(q[pq + 3:pq + 7])
            qpos[mq:mq + 3] = q[pq:pq + 3]
            qpos[mq + 3:mq + 7] = (quat[3], quat[0], quat[1], quat[2])
            R = _rotation(quat)
            if v is not None:
                vl, w = v[pv:pv + 3], v[pv + 3:pv + 6]
                qvel[mv:mv + 3] = R @ vl
                qvel[mv + 3:mv + 6] = w
                if a is not None:
                    qacc[mv:mv + 3] = R @ (a[pv:pv + 3] + np.cross(w, vl))
                    qacc[mv + 3:mv + 6] = a[pv + 3:pv + 6]
            elif a is not None:
                raise ValueError("a free-flyer acceleration needs the velocity too")
        return qpos, qvel, qacc

    def to_pinocchio_force(self, qfrc, q) -> np.ndarray:
        """Generalised forces (MuJoCo dof order/convention) as Pinocchio's ``τ`` at configuration ``q``."""
        qfrc = np.asarray(qfrc, float)
        tau = np.zeros(self.pin_model.nv)
        tau[self._iv] = qfrc[self._jv]
        if self._ff is not None:
            pq, pv, mq, mv = self._ff
            q = np.asarray(q, float)
            R = _rotation(q[pq + 3:pq + 7] / np.linalg.norm(q[pq + 3:pq + 7]))
            tau[pv:pv + 3] = R.T @ qfrc[mv:mv + 3]
            tau[pv + 3:pv + 6] = qfrc[mv + 3:mv + 6]
        return tau

    def _inverse1(self, q, v, a):
        d = self.data
        d.qpos[:], d.qvel[:], d.qacc[:] = self.to_mujoco(q, v, a)
        mujoco.mj_inverse(self.model, d)
        return d

    # ------------------------------------------------------------------ dynamics
    def inverse(self, q, v, a) -> np.ndarray:
        """Joint torques ``τ`` (Pinocchio order and convention) from ``mj_inverse``, no external loads.

        Args:
            q, v, a: Pinocchio states, (N, nq), (N, nv), (N, nv) or single frames.

        Returns:
            (N, nv), or (nv,) for a single frame.
        """
        single = np.ndim(q) == 1
        q, v, a = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
        out = np.empty((q.shape[0], self.pin_model.nv))
        for i in range(q.shape[0]):
            d = self._inverse1(q[i], v[i], a[i])
            out[i] = self.to_pinocchio_force(d.qfrc_inverse, q[i])
        return out[0] if single else out

    def total_wrench(self, q, v, a, method: str = "auto"):
        """Wrench the world must apply (gravito-inertial wrench), world frame, moment about the CoM.

        Args:
            q, v, a: Pinocchio states (N, nq), (N, nv), (N, nv) or single frames.
            method: ``"qfrc"`` (free-flyer only): from ``qfrc_inverse`` of the free
                joint, i.e. the generalised force the world applies on the base;
                ``"cfrc"``: from ``mj_rnePostConstraint``, the sum of ``cfrc_int`` of
                the bodies attached to the world (exact, any root); ``"auto"``: qfrc for
                free-flyer models, cfrc otherwise.

        Returns:
            ``(force, moment)``, each (N, 3) (or (3,) for a single frame).
        """
        if method == "auto":
            method = "qfrc" if self.free_flyer else "cfrc"
        if method not in ("qfrc", "cfrc"):
            raise ValueError(f"method must be 'auto', 'qfrc' or 'cfrc', not {method!r}")
        if method == "qfrc" and not self.free_flyer:
            raise ValueError("method 'qfrc' needs a free-flyer model")
        single = np.ndim(q) == 1
        q, v, a = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
        n = q.shape[0]
        f, tau = np.empty((n, 3)), np.empty((n, 3))
        m = self.model
        tops = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
        for i in range(n):
            d = self._inverse1(q[i], v[i], a[i])
            com = d.subtree_com[0]
            if method == "qfrc":
                mv = self._ff[3]
                b = self._ff_body
                fi = d.qfrc_inverse[mv:mv + 3].copy()
                m_origin = d.xmat[b].reshape(3, 3) @ d.qfrc_inverse[mv + 3:mv + 6]
                f[i] = fi
                tau[i] = m_origin + np.cross(d.xpos[b] - com, fi)
            else:
                mujoco.mj_rnePostConstraint(m, d)
                fi, ti = np.zeros(3), np.zeros(3)
                for b in tops:  # cfrc_int[b] = [moment, force] about subtree_com[b] (its c-frame origin)
                    fb = d.cfrc_int[b, 3:]
                    fi += fb
                    ti += d.cfrc_int[b, :3] + np.cross(d.subtree_com[b] - com, fb)
                f[i], tau[i] = fi, ti
        return (f[0], tau[0]) if single else (f, tau)


def _has_inertia(body) -> bool:
    full = np.asarray(body.fullinertia, float)
    if np.isfinite(full[0]) and np.any(np.abs(full) >= mujoco.mjMINVAL):
        return True
    return bool(np.any(np.asarray(body.inertia, float) >= mujoco.mjMINVAL))
