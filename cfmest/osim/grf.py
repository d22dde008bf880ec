"""Measured loads per foot: several plates on one foot summed, and the stances of a plate (a plain GRF
file's plates are read by :func:`cfmest.osim.loads.read_grf_plates`).

An ExternalLoads document says which body each ``ExternalForce`` acts on; several on one
body (a foot on two plates, or a three-plate drop jump) are summed, as OpenSim applies
them all. A plain ground-reaction ``.mot`` (force plates, no document) does not say it:
each plate's load is given, stance by stance (:func:`stances`: a contiguous run of frames
with more than :data:`LOADED_N` vertical force), to the foot whose sole lies under the
plate's centre of pressure; that needs the motion's kinematics and is done, with the check that
every plate fits its foot, by :func:`cfmest.app.plate_fit.assign_plates`.

Combining loads on one foot: the forces add; the centre of pressure is the vertical-force
weighted mean of the plates' CoPs. That is exact for plates in one ground plane: the
moment of the plates' forces about that mean point has no horizontal component.
"""
from __future__ import annotations

import numpy as np

#: N; a plate carries a stance while its vertical force exceeds this (force-plate noise floor)
LOADED_N = 20.0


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
