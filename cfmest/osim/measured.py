"""The records of measured external loads, shared by every reader of them (:mod:`cfmest.osim.loads`:
ExternalLoads documents and plain GRF files; :mod:`cfmest.osim.c3d`: C3D force plates).

* :class:`ExternalForce`, :class:`ExternalLoads`: an OpenSim ExternalLoads document;
* :class:`MeasuredWrench`: one measured load on one body, in the ground frame;
* :class:`MeasuredLoads`: a measured-loads file, read once.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .storage import has_line_break, readonly_float_array

__all__ = ["ExternalForce", "ExternalLoads", "MeasuredLoads", "MeasuredWrench"]


@dataclass(frozen=True)
class ExternalForce:
    """One ``<ExternalForce>`` of an ExternalLoads document.

    The data columns are ``force_identifier + "x"/"y"/"z"`` and likewise for
    the point and torque. ``line`` is where the element starts in the file it
    was read from (not compared).
    """

    name: str
    applied_to_body: str
    force_identifier: str
    point_identifier: str
    torque_identifier: str
    force_expressed_in_body: str = "ground"
    point_expressed_in_body: str = "ground"
    data_source_name: str = "Unassigned"
    line: int | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name == "line":
                continue
            value = getattr(self, f.name)
            if not isinstance(value, str) or has_line_break(value):
                raise InputError(f"ExternalForce {f.name} must be a one-line string, got {value!r}")
            object.__setattr__(self, f.name, value.strip())


@dataclass(frozen=True)
class ExternalLoads:
    """An OpenSim ExternalLoads document.

    Attributes:
        forces: The enabled external forces (disabled ones are dropped when
            reading).
        datafile: The storage file with the data, as written in the document
            (relative paths are relative to the document's folder).
        name: The ``name`` attribute.
        lowpass_cutoff: ``lowpass_cutoff_frequency_for_load_kinematics``
            (OpenSim 3 documents), -1 when absent.
        path: The file it was read from (not compared).
    """

    forces: tuple[ExternalForce, ...]
    datafile: str = ""
    name: str = "ExternalLoads"
    lowpass_cutoff: float = -1.0
    path: str | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        forces = tuple(self.forces)
        for f in forces:
            if not isinstance(f, ExternalForce):
                raise InputError(f"{f!r} is not an ExternalForce", path=self.path)
        names = [f.name for f in forces]
        for n in names:
            if names.count(n) > 1:
                raise InputError(f"ExternalForce name {n!r} used more than once", path=self.path)
        object.__setattr__(self, "forces", forces)
        object.__setattr__(self, "lowpass_cutoff", float(self.lowpass_cutoff))
        object.__setattr__(self, "path", None if self.path is None else os.fspath(self.path))


@dataclass(frozen=True, eq=False)
class MeasuredWrench:
    """A measured external load on one body, in the ground frame.

    Attributes:
        body: The body it acts on (e.g. ``calcn_l``).
        time: ``(N,)`` seconds.
        force: ``(N, 3)`` force, N.
        point: ``(N, 3)`` point of application, m.
        torque: ``(N, 3)`` free torque, N m (zeros when the document names
            no torque columns).
    """

    body: str
    time: np.ndarray
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray

    def __post_init__(self) -> None:
        time = readonly_float_array(self.time, 1, "time", None)
        object.__setattr__(self, "time", time)
        for name in ("force", "point", "torque"):
            arr = readonly_float_array(getattr(self, name), 2, name, None)
            if arr.shape != (time.shape[0], 3):
                raise InputError(f"{name} has shape {arr.shape}, expected ({time.shape[0]}, 3)")
            object.__setattr__(self, name, arr)


@dataclass(frozen=True)
class MeasuredLoads:
    """A measured-loads file, read once.

    Attributes:
        path: the file.
        wrenches: ``{name: MeasuredWrench}``: one per ExternalForce, or per plate of a plain GRF file.
        grf: a plain GRF file: its plates act on no named body yet (assigned to the feet stance by
            stance, :func:`cfmest.app.plate_fit.assign_plates`).
        document: the ExternalLoads document (None for a plain GRF file).
    """

    path: str
    wrenches: dict = field(repr=False)
    grf: bool = False
    document: ExternalLoads | None = field(default=None, repr=False)
