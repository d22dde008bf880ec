"""Rigid-body dynamics on a :class:`~cfmest.model.Model`: total wrench and inverse dynamics.

Wrenches are ``(force, moment)`` pairs in the world frame; the moment point is
stated in every name (``moment_at_origin``, ``moment_at_com``).

Total ground wrench (docs/method.md §1, eq. 1):

    f_tot = m (c̈ − g) = ḣ_lin − m g,       τ_tot(CoM) = ḣ_ang(CoM)

from Pinocchio's centroidal momentum rate ``data.dhg`` (any root joint).
Inverse dynamics with ground loads (eq. 12):

    τ = rnea(q, v, a) − Σ_feet J_footᵀ w_foot

computed by RNEA with external forces, each wrench mapped to its joint frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.model import Model


@dataclass(frozen=True)
class Wrench:
    """World-frame wrenches over frames: ``force`` (N, 3) and ``moment`` (N, 3) about ``point`` (N, 3)."""

    force: np.ndarray
    moment: np.ndarray
    point: np.ndarray

    def moment_about(self, p) -> np.ndarray:
        """Moment about other points ``p`` (N, 3): ``τ_p = τ_point + (point − p) × f``."""
        return self.moment + np.cross(self.point - np.asarray(p, float), self.force)


def total_wrench(model: Model, q, v, a) -> Wrench:
    """Gravito-inertial wrench the ground must supply (eq. 1), per frame, about the CoM.

    Args:
        q, v, a: Pinocchio configuration, velocity, acceleration, shapes (N, nq), (N, nv), (N, nv)
            (or single frames).

    Returns:
        :class:`Wrench` with ``point`` = centre of mass.
    """
    q, v, a = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
    n = q.shape[0]
    f = np.empty((n, 3))
    tau = np.empty((n, 3))
    com = np.empty((n, 3))
    mg = model.total_mass * model.model.gravity.linear
    for i in range(n):
        pin.computeCentroidalMomentumTimeVariation(model.model, model.data, q[i], v[i], a[i])
        dh = model.data.dhg
        f[i] = dh.linear - mg
        tau[i] = dh.angular
        com[i] = model.data.com[0]
    return Wrench(f, tau, com)


def rnea_root_wrench(model: Model, q, v, a) -> Wrench:
    """For a free-flyer model: ``rnea(q, v, a)[:6]`` mapped to the world, about the base origin.

    The free-flyer's generalised force is the wrench on the base in the base frame;
    with no other external force this is the total ground wrench (eq. 1b).
    """
    q, v, a = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
    n = q.shape[0]
    f, m, p = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        tau = pin.rnea(model.model, model.data, q[i], v[i], a[i])
        pin.forwardKinematics(model.model, model.data, q[i])
        oMb = model.data.oMi[1]
        w = oMb.act(pin.Force(tau[:3], tau[3:6]))  # about the base origin, world axes... act maps to world origin
        f[i] = w.linear
        m[i] = w.angular
        p[i] = 0.0
    return Wrench(f, m, p)


def point_wrenches_to_fext(model: Model, bodies_forces: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]):
    """External forces for RNEA: per joint, the sum of world wrenches ``(f, p, τ_free)`` on it.

    Must be called after forward kinematics for the current ``q`` (uses ``data.oMi``).

    Args:
        bodies_forces: ``(joint_id, f, p, tau_free)`` with force f at world point p and free moment τ.
    """
    fext = pin.StdVec_Force()
    for _ in range(model.model.njoints):
        fext.append(pin.Force.Zero())
    for jid, f, p, tfree in bodies_forces:
        w0 = pin.Force(np.asarray(f, float), np.cross(p, f) + tfree)  # about the world origin
        fext[jid] += model.data.oMi[jid].actInv(w0)
    return fext


def inverse_dynamics(model: Model, q, v, a, loads: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
    """Joint torques with ground loads applied to named bodies (eq. 12).

    Args:
        q, v, a: (N, nq), (N, nv), (N, nv).
        loads: ``{body_frame_name: (force (N,3), point (N,3), free_moment (N,3))}``, world frame.

    Returns:
        ``τ`` (N, nv) in Pinocchio's joint space (map to coordinates with
        :meth:`Model.coordinate_forces`).
    """
    q, v, a = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
    loads = loads or {}
    jids = {}
    for name in loads:
        if not model.model.existFrame(name):
            bodies = ", ".join(f.name for f in model.model.frames if f.type == pin.FrameType.BODY)
            from ..errors import ModelError

            raise ModelError(f"loads applied to {name!r}, which is not a body of the model (bodies: {bodies})", model.source)
        jids[name] = model.model.frames[model.model.getFrameId(name)].parentJoint
    out = np.empty((q.shape[0], model.nv))
    for i in range(q.shape[0]):
        pin.forwardKinematics(model.model, model.data, q[i])
        items = [(jids[n], f[i], p[i], t[i]) for n, (f, p, t) in loads.items()]
        fext = point_wrenches_to_fext(model, items)
        out[i] = pin.rnea(model.model, model.data, q[i], v[i], a[i], fext)
    return out
