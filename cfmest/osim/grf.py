"""Measured loads per foot: several plates on one foot summed, and plain GRF files assigned to the feet.

An ExternalLoads document says which body each ``ExternalForce`` acts on; several on one
body (a foot on two plates, or a three-plate drop jump) are summed, as OpenSim applies
them all. A plain ground-reaction ``.mot`` (force plates, no document) does not say it:
each plate's load is given, stance by stance (a contiguous run of frames with more than
:data:`LOADED_N` vertical force, :func:`stances`), to the foot whose sole lies under the plate's
centre of pressure; that needs the motion's kinematics and is done, with the check that every
plate fits its foot, by :mod:`cfmest.app.plate_fit`.

Combining loads on one foot: the forces add; the centre of pressure is the vertical-force
weighted mean of the plates' CoPs. That is exact for plates in one ground plane: the
moment of the plates' forces about that mean point has no horizontal component.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from .loads import MeasuredWrench
from .storage import read_storage

#: N; a plate carries a stance while its vertical force exceeds this (force-plate noise floor)
LOADED_N = 20.0

_FORCE = re.compile(r"^(.*)v([xyz])$")


def is_grf_storage(path) -> bool:
    """Whether ``path`` is a plain storage file (``.mot``/``.sto``) rather than an ExternalLoads XML."""
    return Path(path).suffix.lower() in (".mot", ".sto")


def read_grf_plates(path) -> dict[str, MeasuredWrench]:
    """The plates of a GRF storage: ``{prefix: MeasuredWrench}`` (``body`` empty: not yet assigned).

    A plate is a column triple ``<p>vx, <p>vy, <p>vz`` (force) with ``<p>px, <p>py, <p>pz``
    (CoP); its torque is ``<p'>x, <p'>y, <p'>z`` with ``force`` → ``torque`` (or ``moment``)
    in ``<p>`` and the trailing ``v`` dropped, zero when absent (OpenSim's naming:
    ``ground_force_vx`` / ``ground_torque_x``, ``1_ground_force_vx`` ...).

    Raises:
        InputError: no plate, or a plate without its CoP columns.
    """
    table = read_storage(path)
    cols = {c: j for j, c in enumerate(table.columns)}
    prefixes = []
    for c in table.columns:
        m = _FORCE.match(c)
        if m and m.group(2) == "x" and all(f"{m.group(1)}v{a}" in cols for a in "yz") and m.group(1) not in prefixes:
            prefixes.append(m.group(1))
    if not prefixes:
        raise InputError("no force plate columns (expected <name>vx, <name>vy, <name>vz with <name>px, py, pz, "
                         "as OpenSim's ground_force_vx...)", path)
    out = {}
    for p in prefixes:
        point = [f"{p}p{a}" for a in "xyz"]
        missing = [c for c in point if c not in cols]
        if missing:
            raise InputError(f"plate {p!r} has force columns but not its CoP column(s) {', '.join(missing)}", path)
        stem = p[:-1] if p.endswith("_") else p
        torque = None
        for word in ("torque", "moment"):
            tp = stem.replace("force", word)
            names = [f"{tp}_{a}" for a in "xyz"]
            if tp != stem and all(n in cols for n in names):
                torque = names
                break
        f = table.data[:, [cols[f"{p}v{a}"] for a in "xyz"]]
        pt = table.data[:, [cols[c] for c in point]]
        tq = table.data[:, [cols[c] for c in torque]] if torque else np.zeros_like(f)
        out[stem] = MeasuredWrench(body="", time=table.time, force=f, point=pt, torque=tq)
    return out


def stances(loaded: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop)]`` of the runs of True in a boolean array (stop exclusive)."""
    x = np.concatenate([[False], np.asarray(loaded, bool), [False]])
    d = np.flatnonzero(np.diff(x.astype(np.int8)))
    return list(zip(d[::2].tolist(), d[1::2].tolist()))


def combine(forces: list, points: list, up) -> tuple[np.ndarray, np.ndarray]:
    """Sum of loads on one foot: ``(force, cop)`` (module docstring); CoP NaN where unloaded."""
    F = np.sum(forces, axis=0)
    w = [np.clip(f @ up, 0.0, None) for f in forces]
    W = np.sum(w, axis=0)
    num = np.sum([wi[:, None] * np.nan_to_num(p) for wi, p in zip(w, points)], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cop = np.where(W[:, None] > 0, num / np.where(W > 0, W, 1.0)[:, None], np.nan)
    if len(forces) == 1:  # one plate: its own CoP, as recorded
        cop = points[0]
    return F, cop
