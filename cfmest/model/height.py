"""The standing height of a model, for normalising moments by body weight × height.

The height is measured on the model itself, in its default pose (each coordinate at its
OpenSim default value; Pinocchio's neutral configuration for a free-flyer model), along the
model's up axis ``u``:

    h = max over bodies of top(body) − min over sole points of (p · u)

where ``top(body)`` is the highest of the body's joint origin and the top of its
*equivalent inertia ellipsoid*: the uniform solid ellipsoid with the body's mass ``m`` and
central inertia. With principal moments ``I₁, I₂, I₃`` (axes ``r₁, r₂, r₃``) its semi-axes are

    aₖ² = 5 (Iᵢ + Iⱼ − Iₖ) / (2 m)        ({i, j, k} = {1, 2, 3}),

and its highest point lies ``√(Σₖ (aₖ rₖ·u)²)`` above its centre of mass. A model's bodies
carry no surface (meshes are not read), so the ellipsoid stands in for the head end of the
highest segment; on OpenSim's gait2354 subject01 it gives 1.83 m, on Rajagopal2016 1.76 m.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin


def default_configuration(model) -> np.ndarray:
    """Pinocchio ``q`` of the model's default pose."""
    if model.cmap is None:
        return pin.neutral(model.model)
    return np.asarray(model.state(np.asarray(model.cmap.defaults, float)), float)


def ellipsoid_top(mass: float, inertia: np.ndarray, rotation: np.ndarray, up: np.ndarray) -> float:
    """Height above its centre of the equivalent inertia ellipsoid (central ``inertia`` in the body
    frame, body-to-world ``rotation``) along the unit vector ``up``; 0 for a massless body."""
    if not mass > 0:
        return 0.0
    moments, axes = np.linalg.eigh(np.asarray(inertia, float))
    semi2 = 5.0 * (moments.sum() - 2.0 * moments) / (2.0 * mass)
    semi = np.sqrt(np.clip(semi2, 0.0, None))
    along = (rotation @ axes).T @ up  # rₖ · u in the world
    return float(np.sqrt(np.sum((semi * along) ** 2)))


def model_height(model, q=None) -> float:
    """The model's height (m) in configuration ``q`` (default: its default pose); NaN when it cannot
    be measured (no feet, a non-finite pose)."""
    if not model.feet:
        return float("nan")
    q = default_configuration(model) if q is None else np.asarray(q, float)
    if not np.isfinite(q).all():
        return float("nan")
    pm, data = model.model, model.model.createData()
    pin.forwardKinematics(pm, data, q)
    up = np.asarray(model.up, float)
    top = -np.inf
    for j in range(1, pm.njoints):
        M, I = data.oMi[j], pm.inertias[j]
        top = max(top, float(M.translation @ up))
        com = M.act(I.lever)
        top = max(top, float(com @ up) + ellipsoid_top(I.mass, I.inertia, M.rotation, up))
    low = np.inf
    for foot in model.feet.values():
        M = data.oMi[foot.joint_id] * foot.placement
        sole = np.asarray(foot.geometry.sole, float) @ M.rotation.T + M.translation
        low = min(low, float(np.min(sole @ up)))
    h = top - low
    return float(h) if np.isfinite(h) and h > 0 else float("nan")
