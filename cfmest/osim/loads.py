"""External loads: OpenSim ExternalLoads documents and the measured loads they describe.

* :func:`read_external_loads`, :func:`write_external_loads`: the XML that tells which
  columns of a storage file are the force, point of application and torque acting on
  which body;
* :func:`load_measured_wrenches`: a document and its data as one :class:`MeasuredWrench`
  per ExternalForce;
* :func:`read_measured_loads`: any measured-loads file the commands accept (an
  ExternalLoads document, or a plain GRF ``.mot``/``.sto`` whose plates are not yet
  assigned to bodies, :mod:`cfmest.osim.grf`), read once into a :class:`MeasuredLoads`
  value that the commands pass on.

Every malformed input raises :class:`~cfmest.errors.InputError` with a one-line message
naming the file and, where known, the line.
"""
from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ..errors import InputError
from .measured import ExternalForce, ExternalLoads, MeasuredLoads, MeasuredWrench
from .storage import Table, atomic_write_text, read_storage

__all__ = ["ExternalForce", "ExternalLoads", "MeasuredLoads", "MeasuredWrench", "format_external_loads", "is_grf_storage", "read_grf_plates",
           "load_measured_wrenches", "read_external_loads", "read_measured_loads", "write_external_loads"]

PathLike = str | os.PathLike

# ---------------------------------------------------------------------------
# ExternalLoads
# ---------------------------------------------------------------------------


def _parse_xml(path: str) -> tuple[ET.Element, dict[ET.Element, int]]:
    """Parse an XML file into an ElementTree, recording each element's line."""
    builder = ET.TreeBuilder()
    lines: dict[ET.Element, int] = {}
    parser = expat.ParserCreate()
    parser.buffer_text = True

    def start(tag: str, attrs: dict[str, str]) -> None:
        lines[builder.start(tag, attrs)] = parser.CurrentLineNumber

    parser.StartElementHandler = start
    parser.EndElementHandler = builder.end
    parser.CharacterDataHandler = builder.data
    try:
        with open(path, "rb") as fh:
            parser.ParseFile(fh)
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", path=path) from None
    except expat.ExpatError as exc:
        raise InputError(f"malformed XML: {expat.ErrorString(exc.code)}", path=path, line=exc.lineno) from None
    return builder.close(), lines


def _text(el: ET.Element | None, default: str = "") -> str:
    if el is None:
        return default
    return (el.text or "").strip()


def _parse_bool(el: ET.Element, path: str, line: int | None) -> bool:
    value = _text(el).lower()
    if value not in ("true", "false"):
        raise InputError(f"<{el.tag}> must be true or false, got {_text(el)!r}", path=path, line=line)
    return value == "true"


def _parse_external_force(el: ET.Element, lines: dict[ET.Element, int], path: str) -> ExternalForce | None:
    """One ExternalForce, or None when it is disabled."""
    line = lines.get(el)
    for tag, disabled_when in (("isDisabled", True), ("appliesForce", False)):
        flag = el.find(tag)
        if flag is not None and _parse_bool(flag, path, lines.get(flag)) == disabled_when:
            return None
    name = el.get("name", "").strip()
    body = _text(el.find("applied_to_body"))
    if not body:
        raise InputError(f"ExternalForce {name!r} has no <applied_to_body>", path=path, line=line)
    return ExternalForce(
        name=name,
        applied_to_body=body,
        force_identifier=_text(el.find("force_identifier")),
        point_identifier=_text(el.find("point_identifier")),
        torque_identifier=_text(el.find("torque_identifier")),
        force_expressed_in_body=_text(el.find("force_expressed_in_body"), "ground") or "ground",
        point_expressed_in_body=_text(el.find("point_expressed_in_body"), "ground") or "ground",
        data_source_name=_text(el.find("data_source_name"), "Unassigned") or "Unassigned",
        line=line,
    )


def read_external_loads(path: PathLike) -> ExternalLoads:
    """Read an OpenSim ExternalLoads XML document.

    Accepts ``<OpenSimDocument><ExternalLoads>`` or a bare ``<ExternalLoads>``
    root. Forces with ``<isDisabled>true`` or ``<appliesForce>false`` are
    skipped. ``external_loads_model_kinematics_file`` is ignored.

    Raises:
        InputError: On malformed XML, a missing ``<ExternalLoads>``, an
            object other than ExternalForce, an ExternalForce without a body,
            duplicated force names or a bad number/flag.
    """
    spath = os.fspath(path)
    root, lines = _parse_xml(spath)
    el = root if root.tag == "ExternalLoads" else root.find("ExternalLoads")
    if el is None:
        raise InputError(f"no <ExternalLoads> element under <{root.tag}>", path=spath, line=lines.get(root))
    forces: list[ExternalForce] = []
    objects = el.find("objects")
    for child in [] if objects is None else list(objects):
        if child.tag != "ExternalForce":
            raise InputError(
                f"unsupported <{child.tag}> in <objects> (only ExternalForce)", path=spath, line=lines.get(child)
            )
        force = _parse_external_force(child, lines, spath)
        if force is None:
            continue
        if any(f.name == force.name for f in forces):
            raise InputError(f"ExternalForce name {force.name!r} used more than once", path=spath, line=force.line)
        forces.append(force)
    cutoff_el = el.find("lowpass_cutoff_frequency_for_load_kinematics")
    cutoff = -1.0
    if cutoff_el is not None and _text(cutoff_el):
        try:
            cutoff = float(_text(cutoff_el))
        except ValueError:
            raise InputError(
                f"lowpass cutoff {_text(cutoff_el)!r} is not a number", path=spath, line=lines.get(cutoff_el)
            ) from None
        if math.isnan(cutoff):
            raise InputError("lowpass cutoff is NaN", path=spath, line=lines.get(cutoff_el))
    return ExternalLoads(
        forces=tuple(forces),
        datafile=_text(el.find("datafile")),
        name=el.get("name", "ExternalLoads"),
        lowpass_cutoff=cutoff,
        path=spath,
    )


def format_external_loads(loads: ExternalLoads) -> str:
    """The XML text of an ExternalLoads document (see :func:`write_external_loads`)."""
    doc = ET.Element("OpenSimDocument", Version="40000")
    el = ET.SubElement(doc, "ExternalLoads", name=loads.name)
    objects = ET.SubElement(el, "objects")
    tags = (
        "applied_to_body",
        "force_expressed_in_body",
        "point_expressed_in_body",
        "force_identifier",
        "point_identifier",
        "torque_identifier",
        "data_source_name",
    )
    for force in loads.forces:
        fe = ET.SubElement(objects, "ExternalForce", name=force.name)
        for tag in tags:
            ET.SubElement(fe, tag).text = getattr(force, tag)
    ET.SubElement(el, "groups")
    ET.SubElement(el, "datafile").text = loads.datafile
    if loads.lowpass_cutoff != -1.0:
        ET.SubElement(el, "lowpass_cutoff_frequency_for_load_kinematics").text = repr(loads.lowpass_cutoff)
    ET.indent(doc, space="\t")
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(doc, encoding="unicode") + "\n"


def write_external_loads(path: PathLike, loads: ExternalLoads) -> None:
    """Write an ExternalLoads document that OpenSim 4 reads, atomically.

    All forces are written enabled; the lowpass cutoff is written only when
    set (OpenSim 4 ignores it).

    Raises:
        InputError: When the file cannot be created.
    """
    atomic_write_text(path, format_external_loads(loads))


# ---------------------------------------------------------------------------
# Measured wrenches
# ---------------------------------------------------------------------------


def _wrench_columns(table: Table, force: ExternalForce, xml_path: str) -> tuple[np.ndarray, ...]:
    """The force, point and torque arrays of one ExternalForce."""
    wanted = {"force": force.force_identifier, "point": force.point_identifier}
    for what, ident in wanted.items():
        if not ident:
            raise InputError(
                f"ExternalForce {force.name!r} has no {what}_identifier; it is required", path=xml_path, line=force.line
            )
    idents = [force.force_identifier, force.point_identifier] + (
        [force.torque_identifier] if force.torque_identifier else []
    )
    needed = [i + s for i in idents for s in "xyz"]
    missing = [n for n in needed if n not in table.columns]
    if missing:
        raise InputError(
            f"ExternalForce {force.name!r} of {os.path.basename(xml_path)} needs column(s) "
            f"{', '.join(missing)}, which are missing",
            path=table.path,
        )
    f = table.vec3(force.force_identifier)
    p = table.vec3(force.point_identifier)
    t = table.vec3(force.torque_identifier) if force.torque_identifier else np.zeros_like(f)
    return f, p, t


def _resolve_datafile(datafile: str, xml_path: str) -> Path:
    """``datafile`` relative to the XML document's folder (Windows separators tolerated)."""
    folder = Path(os.path.abspath(xml_path)).parent
    candidates = [Path(datafile)]
    if "\\" in datafile:
        candidates.append(Path(datafile.replace("\\", "/")))
    resolved = [c if c.is_absolute() else folder / c for c in candidates]
    return next((r for r in resolved if r.is_file()), resolved[0])


def load_measured_wrenches(xml_path: PathLike, document: ExternalLoads | None = None) -> dict[str, MeasuredWrench]:
    """Measured loads per ExternalForce, from an ExternalLoads document and its data.

    The document's ``<datafile>`` is resolved relative to the document's
    folder and read with :func:`read_storage`.

    Args:
        xml_path: The ExternalLoads XML file.
        document: its :func:`read_external_loads` when already read.

    Returns:
        ``{force name: MeasuredWrench}`` in document order, in the ground frame.

    Raises:
        InputError: When the document has no datafile, a force or point is
            not expressed in ground ("only ground-expressed loads are
            supported"), an identifier is empty, or columns are missing.
    """
    xpath = os.fspath(xml_path)
    loads = read_external_loads(xpath) if document is None else document
    if not loads.datafile:
        raise InputError("ExternalLoads has no <datafile>", path=xpath)
    for force in loads.forces:
        for what in ("force_expressed_in_body", "point_expressed_in_body"):
            frame = getattr(force, what)
            if frame != "ground":
                raise InputError(
                    f"ExternalForce {force.name!r} has {what}={frame!r}; only ground-expressed loads are supported",
                    path=xpath,
                    line=force.line,
                )
    datafile = _resolve_datafile(loads.datafile, xpath)
    if not datafile.is_file():
        raise InputError(f"datafile {loads.datafile!r} not found (looked at {datafile})", path=xpath)
    table = read_storage(datafile)
    out: dict[str, MeasuredWrench] = {}
    for force in loads.forces:
        f, p, t = _wrench_columns(table, force, xpath)
        out[force.name] = MeasuredWrench(body=force.applied_to_body, time=table.time, force=f, point=p, torque=t)
    return out



# --------------------------------------------------------------------------- plain GRF files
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


def read_measured_loads(path) -> MeasuredLoads:
    """Read an ExternalLoads document and its data, or a plain GRF ``.mot``/``.sto``, once."""
    if isinstance(path, MeasuredLoads):
        return path
    if Path(path).suffix.lower() == ".c3d":  # a C3D file's force plates (the ezc3d extra)
        from .c3d import read_c3d_loads

        return read_c3d_loads(path)
    if is_grf_storage(path):
        return MeasuredLoads(str(path), read_grf_plates(path), True)
    document = read_external_loads(path)
    return MeasuredLoads(str(path), load_measured_wrenches(path, document), False, document)
