"""Mixed-up measured loads made from a trial's own loads, at test time (never committed, never copied).

Each maker writes, into a folder, an ExternalLoads document (and, where the data change, its storage
file) from a correct ExternalLoads document and its data, with one mistake a person makes.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cfmest.osim.loads import ExternalLoads, read_external_loads, write_external_loads
from cfmest.osim.storage import Table, read_storage, write_storage

KINDS = ("swapped", "millimetres", "z_up", "none", "elsewhere")


def _columns(loads: ExternalLoads, what: str) -> list[str]:
    ident = {"force": "force_identifier", "point": "point_identifier", "torque": "torque_identifier"}[what]
    return [getattr(f, ident) for f in loads.forces if getattr(f, ident)]


def _write(folder: Path, name: str, loads: ExternalLoads, table: Table) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    write_storage(folder / f"{name}.mot", table)
    out = folder / f"{name}.xml"
    write_external_loads(out, ExternalLoads(loads.forces, f"{name}.mot", loads.name))
    return out


def make(xml: Path, folder: Path, kind: str) -> Path:
    """The ExternalLoads document of ``kind`` (one of :data:`KINDS`) made from ``xml``; returns its path.

    * ``swapped``: every ExternalForce applied to the other foot's body (``_r`` <-> ``_l``);
    * ``millimetres``: the points of application in mm;
    * ``z_up``: forces, points and torques rotated from the Y-up lab frame into a Z-up one
      (x forward, y left, z up: ``(x, y, z) -> (x, -z, y)``);
    * ``none``: every force, point and torque zero (a file that records nothing);
    * ``elsewhere``: the points of application moved 1 m forward (loads of another trial or lab origin).
    """
    loads = read_external_loads(xml)
    table = read_storage(Path(xml).parent / loads.datafile.strip())
    data = np.array(table.data, float)
    col = {c: j for j, c in enumerate(table.columns)}

    def vec(ident):
        return [col[ident + a] for a in "xyz"]

    forces = loads.forces
    if kind == "swapped":
        from dataclasses import replace

        swap = {"_r": "_l", "_l": "_r"}
        forces = tuple(replace(f, applied_to_body=f.applied_to_body[:-2] + swap[f.applied_to_body[-2:]]) for f in forces)
    elif kind == "millimetres":
        for ident in _columns(loads, "point"):
            data[:, vec(ident)] *= 1000.0
    elif kind == "z_up":
        for what in ("force", "point", "torque"):
            for ident in _columns(loads, what):
                j = vec(ident)
                x, y, z = data[:, j[0]].copy(), data[:, j[1]].copy(), data[:, j[2]].copy()
                data[:, j[0]], data[:, j[1]], data[:, j[2]] = x, -z, y
    elif kind == "none":
        for what in ("force", "point", "torque"):
            for ident in _columns(loads, what):
                data[:, vec(ident)] = 0.0
    elif kind == "elsewhere":
        for ident in _columns(loads, "point"):
            data[:, vec(ident)[0]] += 1.0
    else:
        raise ValueError(kind)
    out = Table(time=table.time, columns=table.columns, data=data, name=table.name, in_degrees=False)
    return _write(Path(folder), kind, ExternalLoads(forces, "", loads.name), out)
