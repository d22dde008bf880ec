"""Force plates from a C3D file (the ``ezc3d`` extra), in the model's ground frame.

A C3D file holds the lab's force platforms as analog channels with their
``FORCE_PLATFORM`` parameters (``TYPE``, ``CORNERS``, ``ORIGIN``, ``CHANNEL``,
``CAL_MATRIX``). ``ezc3d``'s force-platform module turns them into each plate's
force ``F``, moment, centre of pressure ``P`` (on the plate surface) and free
moment ``T`` (about the vertical, at ``P``), all in the lab's global frame, for
the platform types it supports (1–4; others are refused with its message).
:func:`read_c3d_plates` takes those, as the file gives them (analog rate,
the file's units), and converts them:

* **Units**, from the plates' own unit strings (``FORCE_PLATFORM`` / ``POINT:UNITS``
  as ezc3d reports them): positions ``mm``/``cm``/``m`` → m, moments
  ``Nmm``/``Ncm``/``Nm`` → N·m, forces ``N``.
* **Frame**: the lab's vertical is ``POINT:Y_SCREEN`` (``+Z`` in most labs;
  when absent, the plates' normal, the side their loaded force points to). The
  rotation ``R`` (``x_model = R x_lab``) takes it to the model's up axis and
  keeps the axes' cyclic order: for a Z-up lab and a Y-up model
  ``(x, y, z)_model = (y, z, x)_lab``, the choice AddBiomechanics made on the
  sprint trial of the data folder. ``rotation=`` gives another ``R``.
* **Time**: ``k / analog rate`` from 0 at the file's first frame (the header's
  ``first_frame`` numbering is not added).
* Where ezc3d gives no centre of pressure (no vertical force: NaN), the point
  and the free moment are 0, as OpenSim's plate files hold them.

The plates become :class:`cfmest.osim.loads.MeasuredWrench` es named
``ground_force_<n>`` (n = 1, 2, ... in the file's order), on no body yet: they
are assigned to the feet stance by stance exactly as a plain ground-reaction
``.mot``'s plates are (:func:`cfmest.app.plate_fit.assign_plates`).
:func:`plates_table` / :func:`write_plates_mot` write them as such a ``.mot``
(OpenSim's column names, ``ground_force_<n>_vx`` ... ``_px`` ...,
``ground_torque_<n>_x`` ...).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..extras import require
from .measured import MeasuredLoads, MeasuredWrench
from .storage import Table, write_storage

#: metres per unit of length
_LENGTH = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
#: N·m per unit of moment
_MOMENT = {"nm": 1.0, "n.m": 1.0, "ncm": 1e-2, "n.cm": 1e-2, "nmm": 1e-3, "n.mm": 1e-3}
_AXES = {"x": 0, "y": 1, "z": 2}


def lab_to_model(lab_up, model_up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """``R`` (``x_model = R x_lab``): the signed axis permutation that takes the lab's up axis to the
    model's and keeps the axes' cyclic order (a rotation; module docstring).

    Args:
        lab_up, model_up: unit vectors along a coordinate axis (signed).

    Raises:
        InputError: when either is not along a coordinate axis.
    """
    vecs = []
    for name, v in (("lab", lab_up), ("model", model_up)):
        v = np.asarray(v, float)
        k = int(np.argmax(np.abs(v)))
        if v.shape != (3,) or not np.isclose(abs(v[k]), np.linalg.norm(v)) or v[k] == 0:
            raise InputError(f"the {name} up axis {v.tolist()} is not along x, y or z")
        vecs.append((k, float(np.sign(v[k]))))
    (a, sa), (b, sb) = vecs
    R = np.zeros((3, 3))
    for i in range(3):
        R[(b + i) % 3, (a + i) % 3] = 1.0
    if sa * sb < 0:  # turn half a revolution about the model's next axis: up flips, handedness kept
        flip = np.ones(3)
        flip[b] = flip[(b + 1) % 3] = -1.0
        R = flip[:, None] * R
    return R


def _unit(table: dict, unit: str, what: str, path) -> float:
    key = unit.strip().lower().replace("·", ".").replace(" ", "")
    if key not in table:
        raise InputError(f"force plates' {what} unit {unit!r} is not one of {', '.join(sorted(table))}", path)
    return table[key]


def _lab_up(c3d: dict, plates: list, path) -> tuple[np.ndarray, str]:
    """The lab's up axis and where it came from (``POINT:Y_SCREEN``, else the plates' normal)."""
    try:
        screen = str(c3d["parameters"]["POINT"]["Y_SCREEN"]["value"][0]).strip().upper()
    except (KeyError, IndexError, TypeError):
        screen = ""
    if len(screen) == 2 and screen[0] in "+-" and screen[1].lower() in _AXES:
        v = np.zeros(3)
        v[_AXES[screen[1].lower()]] = 1.0 if screen[0] == "+" else -1.0
        return v, f"POINT:Y_SCREEN {screen}"
    normals = []
    for pf in plates:
        C = np.asarray(pf["corners"], float)  # (3, 4)
        n = np.cross(C[:, 1] - C[:, 0], C[:, 2] - C[:, 1])
        F = np.asarray(pf["force"], float)
        load = float(np.sum(n @ F))
        if np.linalg.norm(n) > 0 and load != 0:
            normals.append(np.sign(load) * n / np.linalg.norm(n))
    if not normals:
        raise InputError("no POINT:Y_SCREEN and no loaded plate: the lab's vertical is unknown", path)
    n = np.mean(normals, axis=0)
    k = int(np.argmax(np.abs(n)))
    if abs(n[k]) < 0.99 * np.linalg.norm(n):
        raise InputError(f"no POINT:Y_SCREEN and the plates' normal {np.round(n, 3).tolist()} is not along an axis",
                         path)
    v = np.zeros(3)
    v[k] = np.sign(n[k])
    return v, "the plates' normal"


def read_c3d_plates(path, model_up=(0.0, 1.0, 0.0), rotation=None) -> dict[str, MeasuredWrench]:
    """The force plates of a C3D file in the model's frame: ``{ground_force_<n>: MeasuredWrench}``.

    Args:
        path: The ``.c3d`` file (read, never written).
        model_up: The model's up axis (OpenSim's default gravity is along -Y: up +Y).
        rotation: ``R`` with ``x_model = R x_lab`` instead of :func:`lab_to_model` of the lab's up axis.

    Returns:
        One wrench per plate, ``body`` empty (assigned to the feet later), at the analog rate:
        force (N), centre of pressure (m), free moment (N·m) at it.

    Raises:
        MissingExtraError: ezc3d is not installed (``pip install "cfmest[c3d]"``).
        InputError: an unreadable file, no plates, a platform type or unit ezc3d or cfmest does not know.
    """
    spath = os.fspath(path)
    ezc3d = require("ezc3d", "reading force plates from a C3D file", "c3d")
    if not Path(spath).is_file():
        raise InputError("no such C3D file", spath)
    try:
        c3d = ezc3d.c3d(spath, extract_forceplat_data=True)
    except Exception as exc:  # noqa: BLE001 - ezc3d raises RuntimeError, IOError... on a bad file or plate type
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"ezc3d cannot read its force plates ({msg})", spath) from None
    plates = list(c3d["data"].get("platform", []))
    if not plates:
        raise InputError("no force platforms in the C3D file (FORCE_PLATFORM:USED is 0)", spath)
    rate = float(c3d["header"]["analogs"]["frame_rate"])
    if not rate > 0:
        raise InputError(f"analog rate {rate!r} is not positive", spath)
    if rotation is None:
        lab_up, _ = _lab_up(c3d, plates, spath)
        R = lab_to_model(lab_up, model_up)
    else:
        R = np.asarray(rotation, float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError(f"rotation {R.tolist()} is not a 3x3 rotation matrix", spath)
    out = {}
    for n, pf in enumerate(plates, 1):
        to_m = _unit(_LENGTH, str(pf["unit_position"]), "position", spath)
        to_nm = _unit(_MOMENT, str(pf["unit_moment"]), "moment", spath)
        if str(pf["unit_force"]).strip().lower() != "n":
            raise InputError(f"force plate {n}: force unit {pf['unit_force']!r} is not N", spath)
        F = np.asarray(pf["force"], float).T
        P = np.asarray(pf["center_of_pressure"], float).T * to_m
        T = np.asarray(pf["Tz"], float).T * to_nm
        if not np.isfinite(F).all():
            raise InputError(f"force plate {n}: its force is not finite at {int(np.sum(~np.isfinite(F).all(1)))} "
                             "samples", spath)
        none = ~(np.isfinite(P).all(1) & np.isfinite(T).all(1))
        P[none], T[none] = 0.0, 0.0
        time = np.arange(F.shape[0]) / rate
        out[f"ground_force_{n}"] = MeasuredWrench(body="", time=time, force=F @ R.T, point=P @ R.T, torque=T @ R.T)
    return out


def read_c3d_loads(path, model_up=(0.0, 1.0, 0.0), rotation=None) -> MeasuredLoads:
    """:func:`read_c3d_plates` as measured loads: plates not yet assigned to a foot (as a plain GRF file's)."""
    return MeasuredLoads(os.fspath(path), read_c3d_plates(path, model_up, rotation), True)


def plates_table(plates: dict[str, MeasuredWrench], name: str = "grf") -> Table:
    """The plates as a ground-reaction table with OpenSim's column names (module docstring).

    Raises:
        InputError: plates on different time bases.
    """
    names = list(plates)
    if not names:
        raise InputError("no plates to write")
    time = plates[names[0]].time
    cols, data = [], []
    for p in names:
        w = plates[p]
        if w.time.shape != time.shape or not np.array_equal(w.time, time):
            raise InputError(f"plate {p!r} is not on the time base of {names[0]!r}")
        torque = p.replace("force", "torque") if "force" in p else f"{p}_torque"
        cols += [f"{p}_v{a}" for a in "xyz"] + [f"{p}_p{a}" for a in "xyz"] + [f"{torque}_{a}" for a in "xyz"]
        data += [w.force, w.point, w.torque]
    return Table(time, tuple(cols), np.hstack(data), name=name, in_degrees=False)


def write_plates_mot(path, plates: dict[str, MeasuredWrench]) -> None:
    """Write :func:`plates_table` as an OpenSim ``.mot`` (atomically, full precision)."""
    write_storage(path, plates_table(plates))
