"""Measured loads per foot: several plates on one foot summed, and plain GRF files assigned to the feet.

An ExternalLoads document says which body each ``ExternalForce`` acts on; several on one
body (a foot on two plates, or a three-plate drop jump) are summed, as OpenSim applies
them all. A plain ground-reaction ``.mot`` (force plates, no document) does not say it:
each plate's load is given, stance by stance (a contiguous run of frames with more than
:data:`LOADED_N` vertical force), to the foot whose sole lies under the plate's centre
of pressure — the foot whose sole hull is nearest that CoP, in the median over the stance.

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
#: m; a stance whose CoP is farther than this from both soles is refused (it is under no foot)
MAX_ASSIGN_DISTANCE = 0.15

_FORCE = re.compile(r"^(.*)v([xyz])$")


def is_grf_storage(path) -> bool:
    """Whether ``path`` holds plates on no named body (``.mot``/``.sto``/``.c3d``), not an ExternalLoads XML."""
    return Path(path).suffix.lower() in (".mot", ".sto", ".c3d")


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


def assign_plates(plates: dict, force: dict, point: dict, times, soles2: np.ndarray, up, path):
    """Each plate's stances to a foot (module docstring).

    Args:
        plates: plate names.
        force, point: ``{plate: (N, 3)}`` at the frame times.
        soles2: (N, 2, K, 2) sole points of the left and right foot on the ground plane.
        up: the model's up axis; points are projected with ``basis`` by the caller.

    Returns:
        ``({plate: (N,) side index, -1 when unloaded}, [text per stance])``.
    """
    from ..app.flags import hull_distance

    owner, lines = {}, []
    for name in plates:
        fz = force[name] @ up
        own = np.full(len(times), -1)
        for a, b in stances(fz > LOADED_N):
            p2 = point[name][a:b]
            d = np.stack([hull_distance(soles2[a:b, k], p2) for k in (0, 1)], axis=1)
            med = np.nanmedian(d, axis=0)
            if not np.isfinite(med).any():
                raise InputError(f"plate {name!r}: no finite centre of pressure from {times[a]:g} to "
                                 f"{times[b - 1]:g} s", path)
            k = int(np.nanargmin(med))
            if med[k] > MAX_ASSIGN_DISTANCE:
                raise InputError(f"plate {name!r} is loaded from {times[a]:g} to {times[b - 1]:g} s with its centre of "
                                 f"pressure {med[k]:.2f} m from the nearest sole: under neither foot (a plate and "
                                 "motion from different trials, or another contact?)", path)
            own[a:b] = k
            lines.append(f"{name} {times[a]:.3f}-{times[b - 1]:.3f} s -> {('left', 'right')[k]}")
        owner[name] = own
    return owner, lines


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
