"""The plates of a plain ground-reaction file assigned to the feet (docs/outputs.md, "measured").

A plain ground-reaction ``.mot`` (force plates, no ExternalLoads document) does not say which foot
stands on which plate. Each plate's load is given, stance by stance
(:func:`cfmest.osim.grf.stances`: a contiguous run of frames with more than
:data:`cfmest.osim.grf.LOADED_N` vertical force), to the foot whose sole lies under the plate's
centre of pressure: the foot whose sole hull is nearest that CoP, in the median over the stance
(the support rule's own hulls, :func:`cfmest.app.flags.hull_distance`).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..osim.grf import LOADED_N, stances
from .flags import hull_distance

#: m; a stance whose CoP is farther than this from both soles is refused (it is under no foot)
MAX_ASSIGN_DISTANCE = 0.15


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
