"""Reading and writing OpenSim time series (storage files), and writing output files atomically.

* OpenSim storage files (``.sto`` / ``.mot``): a text header closed by an
  ``endheader`` line, a line of column labels whose first label is ``time``,
  then one line of numbers per time step. :func:`read_storage` accepts the
  header styles found in OpenSim's example data (``version=1`` with
  ``nRows``/``nColumns``/``inDegrees``; ``version=3`` with ``DataType`` and
  ``OpenSimVersion``; the older ``name``/``datacolumns``/``datarows``/``range``
  style) and :func:`write_storage` writes ``version=1`` files that OpenSim
  reads back.
  ExternalLoads documents and measured loads: :mod:`cfmest.osim.loads`.

Every malformed input raises :class:`~cfmest.errors.InputError` with a
one-line message and, where known, the 1-based line number at fault. Header
counts that disagree with the data only warn (:class:`HeaderMismatchWarning`);
the data is trusted.
"""
from __future__ import annotations

import contextlib
import os
import re
import secrets
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..errors import InputError

__all__ = [
    "LEDGER",
    "ColumnNotFoundError",
    "HeaderMismatchWarning",
    "Table",
    "atomic_write_text",
    "check_output_folder",
    "claim_outputs",
    "foreign_content",
    "format_storage",
    "load_compiled_reader",
    "prepare_output_folder",
    "read_storage",
    "record_outputs",
    "write_storage",
]

PathLike = str | os.PathLike

#: tables with at least this many values are formatted by the compiled writer (cfmest.osim.floats)
COMPILED_FORMAT_MIN = 20_000
#: data blocks of at least this many bytes (~20 000 numbers) are parsed by the compiled reader
#: (cfmest.osim.floats), smaller ones by float() cell by cell, without loading the compiler
COMPILED_PARSE_MIN = 400_000

#: Header keys that describe the file layout; they are not kept in ``Table.header``
#: because they would go stale (the writer recomputes them). Compared lower-case.
_RESERVED_KEYS = frozenset(
    {"name", "version", "nrows", "ncolumns", "indegrees", "datarows", "datacolumns", "range", "endheader"}
)
#: Canonical spelling of the keys that are recognised whatever their case.
_CANONICAL_KEYS = {
    "name": "name",
    "version": "version",
    "nrows": "nRows",
    "ncolumns": "nColumns",
    "indegrees": "inDegrees",
    "datatype": "DataType",
    "opensimversion": "OpenSimVersion",
}
_KEY_VALUE_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_.\-]*)\s*=(.*)$")
_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_LINE_BREAKS = ("\n", "\r", "\v", "\f", "\x1c", "\x1d", "\x1e", "\x85", "\u2028", "\u2029")


class HeaderMismatchWarning(UserWarning):
    """A header count (``nRows``, ``nColumns``, ``datarows``...) disagrees with the data."""


class ColumnNotFoundError(InputError, KeyError):
    """A column asked of a :class:`Table` is not there (also a :class:`KeyError`)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return Exception.__str__(self)


# ---------------------------------------------------------------------------
# Table
# ---------------------------------------------------------------------------


def readonly_float_array(values, ndim: int, what: str, path: str | None) -> np.ndarray:
    """A read-only float64 copy of ``values`` with ``ndim`` dimensions."""
    try:
        arr = np.array(values, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} is not numeric ({exc})", path=path) from None
    if arr.ndim != ndim:
        raise InputError(f"{what} must have {ndim} dimension(s), got shape {arr.shape}", path=path)
    arr.setflags(write=False)
    return arr


def has_line_break(text: str) -> bool:
    """Whether ``text`` has a line break or a control character other than tab."""
    return any(ch in _LINE_BREAKS or (ord(ch) < 32 and ch != "\t") or ord(ch) == 127 for ch in text)


def _check_label(label: object, path: str | None) -> str:
    """A valid data column label, or raise."""
    if not isinstance(label, str):
        raise InputError(f"column label {label!r} is not a string", path=path)
    if not label or any(ch.isspace() for ch in label):
        raise InputError(f"column label {label!r} is empty or contains whitespace", path=path)
    if label.lower() == "time":
        raise InputError(f"column label {label!r} is reserved for the time column", path=path)
    return label


@dataclass(frozen=True, eq=False)
class Table:
    """A time series as stored in an OpenSim ``.sto``/``.mot`` file.

    The arrays are read-only copies; build a new table (for instance with
    :func:`dataclasses.replace` or :meth:`select`) to change it. Equality is
    identity: compare arrays with :func:`numpy.array_equal`.

    Attributes:
        time: ``(N,)`` float64 time stamps in seconds.
        columns: Data column labels, excluding ``time``. Labels are non-empty,
            unique and contain no whitespace (OpenSim splits labels on
            whitespace).
        data: ``(N, len(columns))`` float64 values.
        name: First header line (or ``name`` entry); empty when absent.
        in_degrees: The ``inDegrees=yes|no`` header entry, None when absent.
        header: Other ``key=value`` header entries (such as ``DataType``),
            without the layout entries (``version``, ``nRows``, ``nColumns``,
            ``datarows``, ``datacolumns``, ``range``) that the writer recomputes.
        path: The file the table was read from, used in error messages.
    """

    time: np.ndarray
    columns: tuple[str, ...]
    data: np.ndarray
    name: str = ""
    in_degrees: bool | None = None
    header: Mapping[str, str] = field(default_factory=dict)
    path: str | None = None

    def __post_init__(self) -> None:
        path = None if self.path is None else os.fspath(self.path)
        object.__setattr__(self, "path", path)
        if isinstance(self.columns, str):
            raise InputError("columns must be a sequence of labels, not one string", path=path)
        columns = tuple(_check_label(c, path) for c in self.columns)
        seen: set[str] = set()
        for c in columns:
            if c in seen:
                raise InputError(f"duplicated column label {c!r}", path=path)
            seen.add(c)
        time = readonly_float_array(self.time, 1, "time", path)
        data = readonly_float_array(self.data, 2, "data", path)
        if data.shape != (time.shape[0], len(columns)):
            raise InputError(
                f"data has shape {data.shape}, expected ({time.shape[0]}, {len(columns)}) "
                "from the time and column labels",
                path=path,
            )
        if not isinstance(self.name, str) or has_line_break(self.name):
            raise InputError(f"table name {self.name!r} must be a one-line string", path=path)
        if self.in_degrees is not None and not isinstance(self.in_degrees, (bool, np.bool_)):
            raise InputError(f"in_degrees must be True, False or None, got {self.in_degrees!r}", path=path)
        header: dict[str, str] = {}
        for key, value in dict(self.header).items():
            if not isinstance(key, str) or not _KEY_RE.match(key) or key.lower() in _RESERVED_KEYS:
                raise InputError(f"header key {key!r} is not allowed", path=path)
            if not isinstance(value, str) or has_line_break(value):
                raise InputError(f"header value for {key!r} must be a one-line string", path=path)
            key = _CANONICAL_KEYS.get(key.lower(), key)
            if key in header:
                raise InputError(f"header key {key!r} given twice (keys are matched ignoring case)", path=path)
            if key == "DataType" and value.strip().lower() != "double":
                raise InputError(f"DataType={value.strip()} is not supported (only double columns)", path=path)
            header[key] = value.strip()
        object.__setattr__(self, "columns", columns)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "in_degrees", None if self.in_degrees is None else bool(self.in_degrees))
        object.__setattr__(self, "header", MappingProxyType(header))

    def __len__(self) -> int:
        """Number of rows (time steps)."""
        return int(self.time.shape[0])

    def _index(self, name: str) -> int:
        try:
            return self.columns.index(name)
        except ValueError:
            available = ", ".join(self.columns) if self.columns else "(none)"
            raise ColumnNotFoundError(f"no column {name!r}; available columns: {available}", path=self.path) from None

    def column(self, name: str) -> np.ndarray:
        """The values of one column.

        Args:
            name: A data column label, or ``"time"`` (any case) for the time.

        Returns:
            A read-only ``(N,)`` view.

        Raises:
            InputError: When there is no such column; the message lists the
                available ones.
        """
        if name.lower() == "time" and name not in self.columns:
            return self.time
        return self.data[:, self._index(name)]

    def columns_like(self, prefix: str) -> tuple[str, ...]:
        """The labels that start with ``prefix``, in file order."""
        return tuple(c for c in self.columns if c.startswith(prefix))

    def vec3(self, identifier: str, suffixes: tuple[str, str, str] = ("x", "y", "z")) -> np.ndarray:
        """Three columns ``identifier + suffix`` stacked into an ``(N, 3)`` array.

        Args:
            identifier: Common label prefix, e.g. ``"ground_force_v"``.
            suffixes: The three label endings.

        Raises:
            InputError: When any of the three columns is missing (all missing
                ones are named).
        """
        names = [identifier + s for s in suffixes]
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise ColumnNotFoundError(f"missing column(s) {', '.join(missing)}", path=self.path)
        return self.data[:, [self.columns.index(n) for n in names]]

    def select(self, names: Iterable[str]) -> Table:
        """A table with only the given data columns, in the given order.

        Raises:
            InputError: When a name is missing or given twice.
        """
        if isinstance(names, str):
            names = [names]
        names = tuple(names)
        idx = [self._index(n) for n in names]
        if len(set(names)) != len(names):
            raise InputError(f"column names given twice in {list(names)!r}", path=self.path)
        return Table(
            time=self.time,
            columns=names,
            data=self.data[:, idx],
            name=self.name,
            in_degrees=self.in_degrees,
            header=dict(self.header),
            path=self.path,
        )


# ---------------------------------------------------------------------------
# Storage reader
# ---------------------------------------------------------------------------


def _read_bytes(path: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", path=path) from None


def _decode(raw: bytes, path: str) -> str:
    """The text of ``raw`` with newlines normalised to ``\\n`` (UTF-8, Latin-1 fallback)."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    text = text.removeprefix("\ufeff")
    nul = text.find("\x00")
    if nul >= 0:
        raise InputError("binary data (NUL byte) in a text file", path=path, line=text.count("\n", 0, nul) + 1)
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return "_" not in text


def _classify_header_line(text: str, first: bool) -> tuple[str, str, str]:
    """Classify one header line.

    Returns:
        ``("kv", key, value)`` for ``key=value`` and old-style
        ``name X``/``datarows N``/``datacolumns N``/``range a b`` entries (key
        canonicalised), ``("title", "", text)`` for a bare first line,
        ``("text", "", text)`` for free text and ``("blank", "", "")``.
    """
    s = text.strip()
    if not s:
        return ("blank", "", "")
    m = _KEY_VALUE_RE.match(s)
    if m:
        key = m.group(1)
        return ("kv", _CANONICAL_KEYS.get(key.lower(), key), m.group(2).strip())
    tokens = s.split()
    head = tokens[0].lower()
    if first and head == "name" and len(tokens) >= 2:
        return ("kv", "name", s.split(None, 1)[1].strip())
    if head in ("datarows", "datacolumns") and len(tokens) == 2 and tokens[1].isdigit():
        return ("kv", head, tokens[1])
    if head == "range" and len(tokens) == 3 and all(_is_number(t) for t in tokens[1:]):
        return ("kv", "range", f"{tokens[1]} {tokens[2]}")
    return ("title" if first else "text", "", s)


@dataclass
class _Header:
    name: str = ""
    in_degrees: bool | None = None
    entries: dict[str, str] = field(default_factory=dict)
    #: declared counts: "rows"/"columns" -> (key as written, value, line)
    counts: dict[str, tuple[str, int, int]] = field(default_factory=dict)


def _parse_header(lines: list[str], path: str) -> _Header:
    """Parse the header lines (those before ``endheader``)."""
    hdr = _Header()
    first = True
    for i, line in enumerate(lines):
        kind, key, value = _classify_header_line(line, first)
        if kind == "blank":
            continue
        first = False
        lineno = i + 1
        if kind == "title":
            hdr.name = value
        elif kind == "kv":
            low = key.lower()
            if low == "name":
                hdr.name = value
            elif low == "indegrees":
                if value.lower() not in ("yes", "no"):
                    raise InputError(f"inDegrees must be 'yes' or 'no', got {value!r}", path=path, line=lineno)
                hdr.in_degrees = value.lower() == "yes"
            elif low in ("nrows", "ncolumns", "datarows", "datacolumns"):
                if not value.isdigit():
                    raise InputError(f"{key} must be a whole number, got {value!r}", path=path, line=lineno)
                which = "rows" if low in ("nrows", "datarows") else "columns"
                hdr.counts[which] = (key, int(value), lineno)
            elif low == "datatype" and value.lower() != "double":
                raise InputError(
                    f"DataType={value} is not supported (only double columns)", path=path, line=lineno
                )
            elif low not in _RESERVED_KEYS:
                hdr.entries[key] = value
    return hdr


def _endheader_index(lines: list[str]) -> int | None:
    return next((i for i, line in enumerate(lines) if line.strip().lower() == "endheader"), None)


def _labels_index(lines: list[str], end: int) -> int | None:
    """Index of the column labels: the first line after ``endheader`` that is not blank."""
    return next((i for i in range(end + 1, len(lines)) if lines[i].strip()), None)


def _find_endheader(lines: list[str], path: str) -> int:
    """Index of the ``endheader`` line, or raise naming where it was expected."""
    end = _endheader_index(lines)
    if end is not None:
        return end
    for i, line in enumerate(lines):
        tokens = line.split()
        if tokens and tokens[0].lower() == "time":
            raise InputError(
                "no 'endheader' line before the column labels", path=path, line=i + 1
            )
    last = max(i for i, line in enumerate(lines) if line.strip()) + 1
    raise InputError("no 'endheader' line (end of file reached)", path=path, line=last)


def _check_labels(labels: list[str], lineno: int, path: str) -> tuple[str, ...]:
    """Check the column-label line; returns the data labels (without time)."""
    if labels[0].lower() != "time":
        raise InputError(f"first column must be 'time', found {labels[0]!r}", path=path, line=lineno)
    seen: dict[str, int] = {}
    for k, label in enumerate(labels):
        if k > 0 and label.lower() == "time":
            raise InputError(f"column {k + 1} is called {label!r} too; only the first may be time", path=path, line=lineno)
        if label in seen:
            raise InputError(
                f"duplicated column label {label!r} (columns {seen[label] + 1} and {k + 1})", path=path, line=lineno
            )
        seen[label] = k
    return tuple(labels[1:])


def _strict_float(cell: str) -> float:
    if "_" in cell:
        raise ValueError(cell)
    return float(cell)


def _bad_cell(cells: list[str], linenos: list[int], labels: list[str], path: str) -> InputError:
    """The error for the first cell that is not a number."""
    ncols = len(labels)
    for k, cell in enumerate(cells):
        try:
            _strict_float(cell)
        except ValueError:
            r, c = divmod(k, ncols)
            return InputError(f"non-numeric value {cell!r} in column {labels[c]!r}", path=path, line=linenos[r])
    raise AssertionError("no bad cell found")  # pragma: no cover


def _parse_rows(
    lines: list[str], start: int, labels: list[str], path: str
) -> tuple[np.ndarray, np.ndarray]:
    """Parse the data lines from index ``start``, cell by cell with :func:`float`, and name
    the first fault.

    Returns:
        ``(values, linenos)``: an ``(N, len(labels))`` float array and the
        1-based line number of each row.
    """
    ncols = len(labels)
    cells: list[str] = []
    linenos: list[int] = []
    suspicious = False
    for i in range(start, len(lines)):
        line = lines[i]
        parts = line.split()
        if not parts:
            continue
        if len(parts) != ncols:
            raise InputError(
                f"row has {len(parts)} values but there are {ncols} column labels (truncated or malformed row)",
                path=path,
                line=i + 1,
            )
        suspicious = suspicious or "_" in line
        cells.extend(parts)
        linenos.append(i + 1)
    if suspicious:
        raise _bad_cell(cells, linenos, labels, path)
    try:
        flat = np.fromiter(map(float, cells), dtype=np.float64, count=len(cells))
    except ValueError:
        raise _bad_cell(cells, linenos, labels, path) from None
    values = flat.reshape(len(linenos), ncols)
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        cell = cells[r * ncols + c]
        raise InputError(
            f"non-finite value {cell!r} in column {labels[c]!r} (NaN and infinity are not allowed)",
            path=path,
            line=linenos[r],
        )
    return values, np.asarray(linenos, dtype=np.int64)


def _check_time(time: np.ndarray, linenos: np.ndarray, path: str) -> None:
    """Raise unless time is strictly increasing, naming the first offending line."""
    steps = np.diff(time)
    bad = np.flatnonzero(~(steps > 0))
    if bad.size == 0:
        return
    k = int(bad[0]) + 1
    prev, cur = repr(float(time[k - 1])), repr(float(time[k]))
    kind = "duplicated" if time[k] == time[k - 1] else "decreasing"
    raise InputError(
        f"{kind} time {cur} after {prev} on line {linenos[k - 1]} (time must be strictly increasing)",
        path=path,
        line=int(linenos[k]),
    )


def _count_mismatches(hdr: _Header, n_rows: int, n_labels: int, path: str) -> list[str]:
    """Messages for header counts that disagree with the data (nColumns includes time)."""
    actual = {"rows": (n_rows, "data rows"), "columns": (n_labels, "columns (with time)")}
    out = []
    for which, (key, declared, lineno) in hdr.counts.items():
        found, what = actual[which]
        if declared != found:
            out.append(f"{path}:{lineno}: header says {key}={declared} but the file has {found} {what}; using the data")
    return out


#: the bytes of the ``endheader`` line, the blank lines after it and the column labels' line
_HEAD_END = re.compile(
    rb"(?:\A|\n|\r)[ \t]*endheader[ \t]*(?:\r\n|\r|\n)(?:[ \t]*(?:\r\n|\r|\n))*"
    rb"[ \t]*[^ \t\r\n][^\r\n]*(?:\r\n|\r|\n)",
    re.IGNORECASE,
)


def _read_compiled(raw: bytes, path: str):
    """``(lines, rows)`` for a file whose data block is large and plainly well formed: the text
    lines up to the column labels and the rows parsed by the compiled reader
    (:func:`cfmest.osim.floats.parse_rows`, values bit for bit those of :func:`float`); None
    otherwise (a small block, or anything the compiled reader does not take), for the text
    reader.

    The data block is found in the bytes (line breaks are the same bytes in UTF-8 and Latin-1,
    and an ASCII block decodes alike in both), and the text reader's view of the lines before it
    must agree: the first ``endheader`` line, the labels on the last line. Every row must have as
    many cells as there are labels. Errors are those of the text reader: only a NUL byte before
    the data can be found here, and it is reported as the text reader reports it.
    """
    if len(raw) < COMPILED_PARSE_MIN:
        return None
    m = _HEAD_END.search(raw)
    if m is None or len(raw) - m.end() < COMPILED_PARSE_MIN:
        return None
    start = m.end()
    lines = _decode(raw[:start], path).split("\n")[:-1]  # the text ends with the labels' line break
    end = _endheader_index(lines)
    if end is None or _labels_index(lines, end) != len(lines) - 1:
        return None
    from .floats import parse_rows

    rows = parse_rows(raw, len(lines[-1].split()), start, first_line=len(lines) + 1)
    return None if rows is None else (lines, rows)


def load_compiled_reader(path: PathLike) -> float:
    """Load the compiled reader if ``path`` is large enough to be read by it; returns the seconds
    it took (0 for a smaller file, next to nothing once loaded). For callers that time the reading
    apart from the start-up: loading compiled code is once per process, not per file."""
    try:
        if os.path.getsize(path) < COMPILED_PARSE_MIN:
            return 0.0
    except OSError:
        return 0.0  # read_storage names the problem
    from .floats import load_reader

    return load_reader()


def read_storage(path: PathLike) -> Table:
    """Read an OpenSim storage file (``.sto``/``.mot``).

    Args:
        path: The file.

    Returns:
        The table; ``table.path`` is ``str(path)``.

    Raises:
        InputError: On a malformed file: empty, no ``endheader``, no column
            labels or no data rows, a row with the wrong number of values, a
            non-numeric, NaN or infinite value, duplicated labels, a first
            column not called ``time``, or time not strictly increasing.

    Warns:
        HeaderMismatchWarning: When ``nRows``/``datarows`` or
            ``nColumns``/``datacolumns`` disagree with the data.
    """
    spath = os.fspath(path)
    raw = _read_bytes(spath)
    compiled = _read_compiled(raw, spath)
    if compiled is None:
        lines = _decode(raw, spath).split("\n")
    else:
        lines, rows = compiled
    if not any(line.strip() for line in lines):
        raise InputError("empty file", path=spath, line=1)
    end = _find_endheader(lines, spath)
    hdr = _parse_header(lines[:end], spath)
    label_idx = _labels_index(lines, end)
    if label_idx is None:
        raise InputError("no column labels after 'endheader'", path=spath, line=end + 1)
    labels = lines[label_idx].split()
    columns = _check_labels(labels, label_idx + 1, spath)
    if compiled is None:
        values, linenos = _parse_rows(lines, label_idx + 1, labels, spath)
    else:
        values, linenos = rows.values, rows.lines
    if values.shape[0] == 0:
        raise InputError("no data rows after the column labels", path=spath, line=label_idx + 1)
    _check_time(values[:, 0], linenos, spath)
    for message in _count_mismatches(hdr, values.shape[0], len(labels), spath):
        warnings.warn(message, HeaderMismatchWarning, stacklevel=2)
    return Table(
        time=values[:, 0],
        columns=columns,
        data=values[:, 1:],
        name=hdr.name,
        in_degrees=hdr.in_degrees,
        header=hdr.entries,
        path=spath,
    )


# ---------------------------------------------------------------------------
# Storage writer
# ---------------------------------------------------------------------------


def _atomic_write_bytes(path: PathLike, payload: bytes) -> None:
    """Write ``payload`` to ``path`` through a temporary file in the same folder.

    The destination is either left untouched or fully replaced; the temporary
    file is removed on failure. Permissions follow the umask.
    """
    spath = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(spath))
    base = os.path.basename(spath)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    try:
        while True:
            tmp = os.path.join(folder, f".{base}.{secrets.token_hex(6)}.tmp")
            try:
                fd = os.open(tmp, flags, 0o666)
                break
            except FileExistsError:
                continue
    except OSError as exc:
        raise InputError(f"cannot write file: {exc.strerror or exc}", path=spath) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, spath)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write file: {exc.strerror or exc}", path=spath) from None
        raise


def check_output_folder(outdir) -> None:
    """Fail early, before any computing, when ``outdir`` clearly cannot receive the outputs.

    Raises:
        InputError: When it is an existing file, lies under a file, or its nearest existing
            folder is not writable. (Nothing is created; :func:`prepare_output_folder` does that.)
    """
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise InputError("the output folder is an existing file", outdir)
    probe = outdir
    while not probe.exists():
        if probe.parent == probe:
            return
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"cannot create the output folder: {probe} is a file", outdir)
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"cannot write in the output folder: {probe} is not writable", outdir)


def prepare_output_folder(outdir) -> tuple[Path, bool]:
    """Create the output folder if need be; returns it and whether it was created.

    Raises:
        InputError: When the path is an existing file, or the folder cannot be created.
    """
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise InputError("the output folder is an existing file", outdir)
    existed = outdir.is_dir()
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output folder: {exc.strerror or exc}", exc.filename or outdir) from None
    return outdir, not existed


# ---------------------------------------------------------------------------
# What cfmest may write over: the output rule (docs/outputs.md, "What cfmest writes over")
# ---------------------------------------------------------------------------

#: the hidden file in an output folder that lists the files cfmest wrote there, ``{name: sha256}``
LEDGER = ".cfmest-files.json"


def _sha256(path: PathLike) -> str | None:
    import hashlib

    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


def _ledger(folder: Path) -> dict:
    import json

    try:
        d = json.loads((folder / LEDGER).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeError):
        return {}
    files = d.get("files") if isinstance(d, dict) else None
    return {str(k): str(v) for k, v in files.items()} if isinstance(files, dict) else {}


def _same_file(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _input_stats(inputs: Iterable) -> list[tuple[str, os.stat_result]]:
    out = []
    for p in inputs:
        if p is None or p == "":
            continue
        try:
            out.append((os.fspath(p), os.stat(p)))
        except (OSError, TypeError, ValueError):
            continue
    return out


def _is_cfmest_file(path: Path, ledger: dict) -> bool:
    """``path`` is a regular file (not a link) that cfmest wrote and nobody changed since."""
    return (not path.is_symlink() and path.is_file() and path.name in ledger
            and _sha256(path) == ledger[path.name])


def claim_outputs(outdir, names: Iterable[str], inputs: Iterable = ()) -> Path:
    """The output rule, checked before anything is written: cfmest may write the files ``names``
    into ``outdir``. Returns ``outdir`` (not created: :func:`prepare_output_folder` does that).

    A file is written only where nothing exists, or over a file that cfmest wrote there itself and
    that nobody changed since: one listed in the folder's ledger (:data:`LEDGER`, written by
    :func:`record_outputs`) with the same SHA-256. Never over an input of the command (the same
    file, links and hard links included), a user's file, a link or a folder. New files beside the
    user's own are fine.

    Raises:
        InputError: Naming the first path that breaks the rule (nothing has been written).
    """
    outdir = Path(outdir)
    ins = _input_stats(inputs)
    if outdir.exists() and not outdir.is_dir():
        st_out = os.stat(outdir)
        if any(_same_file(st_out, s) for _, s in ins):
            raise InputError("the output folder is an input file of this command", outdir)
        raise InputError("the output folder is an existing file", outdir)
    if not outdir.is_dir():
        return outdir
    ledger = _ledger(outdir)
    for name in names:
        p = outdir / name
        if not (p.exists() or p.is_symlink()):
            continue
        st: os.stat_result | None
        try:
            st = os.stat(p)
        except OSError:
            st = None
        hit = next((q for q, s in ins if st is not None and _same_file(st, s)), None)
        if hit is not None:
            same = os.path.abspath(hit) == os.path.abspath(p)
            raise InputError(f"this output path is an input of the command{'' if same else f' (the file {hit})'}: "
                             "nothing written; choose another output", p)
        if not _is_cfmest_file(p, ledger):
            what = ("a folder" if p.is_dir() and not p.is_symlink() else "a link" if p.is_symlink()
                    else "a file cfmest did not write" if name not in ledger else "a file changed since cfmest wrote it")
            raise InputError(f"this output path holds {what}, and cfmest writes over nothing it did not make: "
                             "nothing written; move it or choose another output", p)
    return outdir


def record_outputs(outdir, names: Iterable[str]) -> None:
    """Add the files ``names`` (just written into ``outdir``) to the folder's ledger, with their SHA-256;
    files of the ledger that are gone are dropped from it."""
    import json

    outdir = Path(outdir)
    ledger = {k: v for k, v in _ledger(outdir).items() if (outdir / k).is_file()}
    for name in names:
        digest = _sha256(outdir / name)
        if digest is not None:
            ledger[name] = digest
    text = json.dumps({"written_by": "cfmest", "files": dict(sorted(ledger.items()))}, indent=1)
    _atomic_write_bytes(outdir / LEDGER, (text + "\n").encode("utf-8"))


def foreign_content(folder, inputs: Iterable = ()) -> str:
    """Why cfmest may not replace ``folder`` as a whole ("" when it may): it must be a real folder
    (not a link) whose every entry is a regular file listed in its ledger, unchanged since cfmest wrote
    it, and none of them an input (``inputs``); an empty folder holds nothing to lose. The first
    offending entry is named."""
    folder = Path(folder)
    if folder.is_symlink():
        return "it is a link"
    if not folder.is_dir():
        return "it is a file"
    ledger = _ledger(folder)
    ins = _input_stats(inputs)
    for p in sorted(folder.iterdir()):
        if p.name == LEDGER:
            continue
        try:
            st = os.stat(p)
        except OSError:
            st = None
        if st is not None and any(_same_file(st, s) for _, s in ins):
            return f"it holds an input, {p.name}"
        if not _is_cfmest_file(p, ledger):
            return f"it holds {p.name}, which cfmest did not write" + (" (or which changed since)" if p.name in ledger else "")
    return ""


def _check_writable(table: Table, path: str) -> None:
    """Raise unless the table's values can be written and read back."""
    finite = np.isfinite(table.data)
    if not finite.all():
        r, c = np.argwhere(~finite)[0]
        raise InputError(
            f"cannot write non-finite value {float(table.data[r, c])!r} in column {table.columns[c]!r} "
            f"at row {r} (time {float(table.time[r])!r})",
            path=path,
        )
    if not np.isfinite(table.time).all():
        r = int(np.flatnonzero(~np.isfinite(table.time))[0])
        raise InputError(f"cannot write non-finite time at row {r}", path=path)
    bad = np.flatnonzero(~(np.diff(table.time) > 0))
    if bad.size:
        r = int(bad[0]) + 1
        raise InputError(f"cannot write: time is not strictly increasing at row {r}", path=path)
    if len(table) == 0:
        raise InputError("cannot write a table without rows", path=path)


def _name_line(name: str) -> str | None:
    """The header line that reads back as ``name`` (None for no name)."""
    name = name.strip()
    if not name:
        return None
    if name.lower() != "endheader" and _classify_header_line(name, first=True) == ("title", "", name):
        return name
    return f"name={name}"


def format_storage(table: Table, *, version: int = 1) -> str:
    """The text of a storage file for ``table`` (see :func:`write_storage`)."""
    if version not in (1, 3):
        raise ValueError(f"version must be 1 or 3, got {version!r}")
    head = []
    name_line = _name_line(table.name)
    if name_line is not None:
        # the reader drops one byte-order mark at the start of a file: a name that starts with one
        # keeps it behind a BOM of its own
        head.append("\ufeff" + name_line if name_line.startswith("\ufeff") else name_line)
    head += [
        f"version={version}",
        f"nRows={len(table)}",
        f"nColumns={len(table.columns) + 1}",
        f"inDegrees={'yes' if table.in_degrees else 'no'}",
    ]
    entries = dict(table.header)
    if version == 3 and not any(k.lower() == "datatype" for k in entries):
        head.append("DataType=double")
    head += [f"{k}={v.strip()}" for k, v in entries.items()]
    head += ["endheader", "\t".join(("time", *table.columns))]
    # repr() of a Python float is the shortest text that parses back to the
    # same bits, so the round trip is lossless; large tables go through the
    # compiled equivalent (cfmest.osim.floats), small ones need no compiler.
    values = np.column_stack([table.time, table.data])
    if values.size >= COMPILED_FORMAT_MIN:
        from .floats import format_rows

        return format_rows(values, "\t", head="\n".join(head) + "\n")  # the header in the same buffer
    body = ["\t".join(map(repr, row)) for row in values.tolist()]
    return "\n".join(head + body) + "\n"


def atomic_write_text(path: PathLike, text: str) -> None:
    """Write text to ``path`` atomically (temporary file in the same folder, then rename)."""
    _atomic_write_bytes(path, text.encode("utf-8"))


def write_storage(path: PathLike, table: Table, *, version: int = 1) -> None:
    """Write a table as an OpenSim storage file, atomically.

    The header has the name line (omitted when the name is empty),
    ``version``, ``nRows``, ``nColumns`` (counting time), ``inDegrees``
    (``no`` when None), the table's other header entries and ``endheader``;
    then tab-separated labels and values. Values are written with the
    shortest repr that reads back bit for bit.

    Args:
        path: Destination; replaced only once the new file is complete.
        table: What to write. Its values must be finite and its time strictly
            increasing.
        version: 1 (default) or 3; version 3 adds ``DataType=double``.

    Raises:
        InputError: When the table cannot be written faithfully or the file
            cannot be created.
        ValueError: For an unsupported ``version``.
    """
    spath = os.fspath(path)
    _check_writable(table, spath)
    _atomic_write_bytes(spath, format_storage(table, version=version).encode("utf-8"))

