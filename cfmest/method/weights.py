"""Energy joints and weights (docs/method.md §5): which coordinates enter ``E`` and how much.

The paper's joint factors: hip flexion 1.0, hip adduction ``q0 = 1.0``, knee
``q1 = 2.1``, ankle ``q2 = 0.1``, both legs. They are resolved to a model's own
coordinate names by role; OpenSim gait models (``hip_flexion_r``...) and the
example-robot-data human (``right_hip_Z``...) are recognised, any other model
takes an explicit ``{coordinate: weight}`` mapping.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

from ..errors import InputError, ModelError

PAPER_FACTORS = {"hip_flexion": 1.0, "hip_adduction": 1.0, "knee": 2.1, "ankle": 0.1}
#: Roles a model may lack on both legs: a planar (sagittal) model has no hip adduction, and its
#: energy is then the sagittal terms alone (the summary's weights show which coordinates entered).
OPTIONAL_ROLES = frozenset({"hip_adduction"})

#: candidate coordinate names per role; ``{s}`` is r/l, ``{side}`` right/left
ROLE_NAMES = {
    "hip_flexion": ("hip_flexion_{s}", "{side}_hip_Z", "hip_flex_{s}"),
    "hip_adduction": ("hip_adduction_{s}", "{side}_hip_X", "hip_add_{s}"),
    "knee": ("knee_angle_{s}", "{side}_knee_Z", "knee_{s}"),
    "ankle": ("ankle_angle_{s}", "{side}_ankle_Z", "ankle_{s}"),
}


def role_coordinates(coordinates, role: str) -> dict[str, str]:
    """``{"left": name, "right": name}`` of the coordinates that play ``role``."""
    out = {}
    for side, s in (("left", "l"), ("right", "r")):
        for pattern in ROLE_NAMES[role]:
            name = pattern.format(s=s, side=side)
            if name in coordinates:
                out[side] = name
                break
    return out


def default_weights(coordinates, factors: Mapping[str, float] | None = None) -> dict[str, float]:
    """Weights per coordinate from role factors (default: the paper's).

    Args:
        coordinates: the model's coordinate names.
        factors: ``{role: factor}`` for roles hip_flexion, hip_adduction, knee, ankle.

    Raises:
        ModelError: when a role's coordinate is not found on both sides (roles of
            :data:`OPTIONAL_ROLES` may be absent on both).
    """
    factors = dict(PAPER_FACTORS if factors is None else factors)
    coordinates = tuple(coordinates)
    out = {}
    for role, w in factors.items():
        if role not in ROLE_NAMES:
            raise ModelError(f"unknown energy role {role!r} (roles: {', '.join(ROLE_NAMES)})")
        found = role_coordinates(coordinates, role)
        if not found and role in OPTIONAL_ROLES:
            continue
        if len(found) != 2:
            raise ModelError(f"cannot find the {role} coordinates of both legs among: {', '.join(coordinates)}; "
                             "give the energy weights explicitly as {coordinate: weight}")
        for name in found.values():
            out[name] = float(w)
    return out


def factors_to_weights(coordinates, q0: float, q1: float, q2: float) -> dict[str, float]:
    """The paper's parametrisation: hip flexion 1, hip adduction q0, knee q1, ankle q2."""
    return default_weights(coordinates, {"hip_flexion": 1.0, "hip_adduction": q0, "knee": q1, "ankle": q2})


def check_weights(weights, where: str = "energy weights") -> dict[str, float]:
    """``{coordinate: weight}`` as floats, each finite and > 0.

    The energy ``E = Σ w_i τ_i²`` is a weighted norm only for positive weights: a zero
    weight leaves that joint's torque free, a negative one rewards it (``E`` unbounded
    below, the minimum at the end of the sole), NaN or infinity propagate into every
    double-support frame.

    Raises:
        InputError: naming the offending entry and the accepted range.
    """
    if not isinstance(weights, Mapping):
        raise InputError(f"{where} must be a mapping {{coordinate: weight}}, got {type(weights).__name__}")
    if not weights:
        raise InputError(f"{where}: no weight given")
    out = {}
    for name, w in weights.items():
        if not isinstance(name, str):
            raise InputError(f"{where}: coordinate name {name!r} is not a string")
        if isinstance(w, bool) or not isinstance(w, (int, float)) and not hasattr(w, "__float__"):
            raise InputError(f"{where}: weight of {name!r} is {w!r}, not a number")
        try:
            x = float(w)
        except (TypeError, ValueError):
            raise InputError(f"{where}: weight of {name!r} is {w!r}, not a number") from None
        if not math.isfinite(x) or x <= 0:
            raise InputError(f"{where}: weight of {name!r} is {x:g}; weights must be finite and > 0")
        out[name] = x
    return out
