"""Time series from and to the Python tools around cfmest: pandas and polars DataFrames and OpenSim's
own ``opensim.TimeSeriesTable``.

:func:`as_table` turns any of them into a :class:`~cfmest.osim.storage.Table` (what a ``.mot`` file
reads as), so that a motion given as a DataFrame or a ``TimeSeriesTable`` is checked and used exactly
as the same numbers in a file are:

* a pandas DataFrame: the time is its ``time`` column, or else its index when the index is named
  ``time`` (any case); every other column is a data column (numbers only). The unit of its angles
  is the ``in_degrees`` argument, else the frame's ``attrs["inDegrees"]`` (``"yes"``/``"no"`` or a
  bool; :func:`table_to_pandas` sets it), else an error: a DataFrame has no header to say it;
* an ``opensim.TimeSeriesTable``: its independent column is the time; its ``inDegrees`` metadata
  the unit (the ``in_degrees`` argument, if given, must agree with it);
* a Table: itself (its ``in_degrees`` must agree with an ``in_degrees`` given).

:func:`table_to_pandas` goes the other way (``time`` the first column), and
:func:`write_mot` / :func:`write_sto` write any of them, or an Estimate's tables, as OpenSim files
under cfmest's output rule.
pandas and polars are optional (the ``pandas`` and ``polars`` extras): without them these functions
raise a one-line :class:`~cfmest.extras.MissingExtraError` naming the extra.
"""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..extras import require
from .storage import PathLike, Table, claim_outputs, prepare_output_folder, read_storage, record_outputs, write_storage

#: the ``path`` of a table made from a DataFrame or a TimeSeriesTable (its messages name it so)
FRAME_PATH = "<DataFrame>"
OPENSIM_PATH = "<TimeSeriesTable>"
#: what :func:`as_table` accepts, for its error message
ACCEPTED = "a Table, a path of a .mot/.sto file, a pandas DataFrame or an opensim.TimeSeriesTable"


def pandas(feature: str):
    """The pandas module, or a :class:`~cfmest.extras.MissingExtraError` naming the ``pandas`` extra."""
    return require("pandas", feature, "pandas")


def polars(feature: str):
    """The polars module, or a :class:`~cfmest.extras.MissingExtraError` naming the ``polars`` extra."""
    return require("polars", feature, "polars")


def _is_pandas_frame(obj) -> bool:
    mod = type(obj).__module__ or ""
    return mod.startswith("pandas") and type(obj).__name__ == "DataFrame"


def _is_time_series_table(obj) -> bool:
    mod = type(obj).__module__ or ""
    return mod.startswith("opensim") and type(obj).__name__ == "TimeSeriesTable"


def _degrees_word(value, where: str) -> bool:
    """``inDegrees`` as a bool (``yes``/``no``, ``true``/``false``, a bool)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    word = str(value).strip().lower()
    if word in ("yes", "true"):
        return True
    if word in ("no", "false"):
        return False
    raise InputError(f"{where}: inDegrees is {value!r}; expected yes or no")


def _check_agrees(given: bool | None, found: bool | None, where: str) -> bool | None:
    if given is not None and found is not None and bool(given) != found:
        raise InputError(f"{where} says inDegrees={'yes' if found else 'no'} but in_degrees={bool(given)} was given")
    return found if found is not None else (None if given is None else bool(given))


def _checked(table: Table, where: str) -> Table:
    """``table``, after the checks the file reader makes of its data: every value finite, the time
    strictly increasing (rows counted from 0)."""
    values = np.column_stack([table.time, table.data])
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        r, c = (int(x) for x in bad[0])
        name = "time" if c == 0 else table.columns[c - 1]
        raise InputError(f"{where}: non-finite value {float(values[r, c])!r} in column {name!r} at row {r} "
                         "(NaN and infinity are not allowed)")
    steps = np.flatnonzero(~(np.diff(table.time) > 0))
    if steps.size:
        k = int(steps[0]) + 1
        kind = "duplicated" if table.time[k] == table.time[k - 1] else "decreasing"
        raise InputError(f"{where}: {kind} time {float(table.time[k])!r} at row {k} after "
                         f"{float(table.time[k - 1])!r} (time must be strictly increasing)")
    return table


def table_from_pandas(frame, in_degrees: bool | None = None, name: str = "") -> Table:
    """A pandas DataFrame as a :class:`Table` (see the module docstring for the time and the unit).

    Raises:
        InputError: No ``time`` column or index, a column that is not numbers, the unit not given,
            a non-finite value or time not strictly increasing (as the file reader refuses them).
    """
    where = "the DataFrame"
    attrs = dict(getattr(frame, "attrs", {}) or {})
    found = _degrees_word(attrs["inDegrees"], where) if "inDegrees" in attrs else None
    in_deg = _check_agrees(in_degrees, found, where)
    if in_deg is None:
        raise InputError("a DataFrame does not say whether its angles are in degrees: give in_degrees=True or False "
                         "(or set frame.attrs['inDegrees'] = 'yes' or 'no')")
    cols = [str(c) for c in frame.columns]
    times = [c for c in cols if c.lower() == "time"]
    if len(times) > 1:
        raise InputError(f"{where} has {len(times)} time columns ({', '.join(times)}); keep one")
    if times:
        k = cols.index(times[0])
        time = frame.iloc[:, k].to_numpy()
        data_cols = [c for j, c in enumerate(cols) if j != k]
        values = frame.drop(columns=frame.columns[k])
    elif str(frame.index.name or "").lower() == "time":
        time, data_cols, values = frame.index.to_numpy(), cols, frame
    else:
        raise InputError(f"{where} has no time: give a 'time' column or an index named 'time' "
                         f"(columns: {', '.join(cols[:6])}{' ...' if len(cols) > 6 else ''})")
    bad = [c for c, dt in zip(data_cols, values.dtypes) if dt.kind not in "fiub"]
    if bad or np.asarray(time).dtype.kind not in "fiu":
        what = ", ".join(bad[:4]) if bad else "time"
        raise InputError(f"{where}: column(s) {what} are not numbers")
    name = name or str(attrs.get("name", ""))
    return _checked(Table(time=np.asarray(time, float), columns=tuple(data_cols),
                          data=values.to_numpy(dtype=float, na_value=np.nan).reshape(len(time), len(data_cols)),
                          name=name, in_degrees=in_deg, path=FRAME_PATH), where)


def table_from_opensim(table, in_degrees: bool | None = None) -> Table:
    """An ``opensim.TimeSeriesTable`` as a :class:`Table` (the same numbers: the time its independent
    column, the unit its ``inDegrees`` metadata)."""
    where = "the TimeSeriesTable"
    found = None
    if table.hasTableMetaDataKey("inDegrees"):
        found = _degrees_word(table.getTableMetaDataAsString("inDegrees"), where)
    in_deg = _check_agrees(in_degrees, found, where)
    labels = tuple(str(c) for c in table.getColumnLabels())
    time = np.asarray(table.getIndependentColumn(), float)
    data = table.getMatrix().to_numpy() if len(time) and labels else np.zeros((len(time), len(labels)))
    name = table.getTableMetaDataAsString("header").strip() if table.hasTableMetaDataKey("header") else ""
    return _checked(Table(time=time, columns=labels, data=np.asarray(data, float),
                          name=name.splitlines()[0] if name else "", in_degrees=in_deg, path=OPENSIM_PATH), where)


def as_table(obj, in_degrees: bool | None = None) -> Table:
    """``obj`` (:data:`ACCEPTED`) as a :class:`Table`; a path is read (:func:`~cfmest.osim.storage.read_storage`).

    Raises:
        InputError: Anything else (naming its type), or a unit that is missing or disagrees.
    """
    if isinstance(obj, (str, os.PathLike)):
        obj = read_storage(obj)
    if isinstance(obj, Table):
        in_deg = _check_agrees(in_degrees, obj.in_degrees, obj.path or "the table")
        return obj if in_deg == obj.in_degrees else replace(obj, in_degrees=in_deg)
    if _is_pandas_frame(obj):
        return table_from_pandas(obj, in_degrees)
    if _is_time_series_table(obj):
        return table_from_opensim(obj, in_degrees)
    raise InputError(f"a motion must be {ACCEPTED}, got {type(obj).__module__}.{type(obj).__qualname__}")


def table_to_pandas(table: Table):
    """A :class:`Table` as a pandas DataFrame: ``time`` then the data columns; ``attrs`` holds the
    name and ``inDegrees`` (so that :func:`table_from_pandas` reads it back as it was)."""
    pd = pandas("Table.to_pandas")
    frame = pd.DataFrame(np.column_stack([table.time, table.data]) if len(table) else
                         np.zeros((0, len(table.columns) + 1)), columns=["time", *table.columns])
    frame.attrs.update({**dict(table.header), "name": table.name, "inDegrees": "yes" if table.in_degrees else "no"})
    return frame


def columns_to_pandas(columns: dict, feature: str, attrs: dict | None = None):
    """``{name: array}`` as a pandas DataFrame (text columns as strings)."""
    pd = pandas(feature)
    frame = pd.DataFrame(columns)
    frame.attrs.update(attrs or {})
    return frame


def columns_to_polars(columns: dict, feature: str):
    """``{name: array}`` as a polars DataFrame (object arrays as strings)."""
    pl = polars(feature)
    return pl.DataFrame({k: (v.astype(str) if v.dtype == object else v) for k, v in columns.items()})


# ---------------------------------------------------------------------------
# Public writers: a Table, a DataFrame, an OpenSim TimeSeriesTable or an Estimate as .mot / .sto
# ---------------------------------------------------------------------------


def _public_write(path: PathLike, table: Table, overwrite: bool, version: int) -> Path:
    """Write ``table`` to ``path`` under the output rule (:func:`claim_outputs`: nowhere but a free
    path or a file cfmest wrote there, unless ``overwrite``), atomically, and record it in the
    folder's ledger."""
    target = Path(path)
    if target.is_dir():
        raise InputError("this output path is a folder: nothing written", path=target)
    if not overwrite:
        claim_outputs(target.parent, [target.name])
    folder, _ = prepare_output_folder(target.parent)
    write_storage(target, table, version=version)  # checked (finite, time increasing), then atomic
    record_outputs(folder, [target.name])
    return target


def _table_of(data, estimate_table, in_degrees: bool | None) -> Table:
    if callable(getattr(type(data), estimate_table, None)):  # an Estimate (cfmest.method.estimator)
        return getattr(data, estimate_table)()
    if isinstance(data, (str, os.PathLike)):
        raise InputError("write_mot/write_sto write a table (a Table, a DataFrame, an opensim.TimeSeriesTable or "
                         f"an Estimate), not a path: got {os.fspath(data)!r}")
    return as_table(data, in_degrees)


def write_mot(path: PathLike, data, *, in_degrees: bool | None = None, overwrite: bool = False,
              version: int = 1) -> Path:
    """Write a motion file (``.mot``) that OpenSim reads: a :class:`Table`, a pandas DataFrame (a
    ``time`` column or index; ``in_degrees`` as :func:`cfmest.osim.frames.table_from_pandas` says),
    an ``opensim.TimeSeriesTable``, or an :class:`~cfmest.method.estimator.Estimate`, whose ground
    reaction forces are written (``Estimate.grf_table()``: the ``_cfm.mot`` columns).

    The file is written as ``cfmest estimate`` writes its outputs: only where no file is, or over a
    file cfmest wrote there and nobody changed since (the folder's ledger; docs/outputs.md, "What
    cfmest writes over"), unless ``overwrite=True``; atomically; values that read back bit for bit.

    Returns:
        The path written.

    Raises:
        InputError: A file that may not be replaced, a table with non-finite values or time not
            increasing, data of another type, or a DataFrame without time or unit.
    """
    return _public_write(path, _table_of(data, "grf_table", in_degrees), overwrite, version)


def write_sto(path: PathLike, data, *, in_degrees: bool | None = None, overwrite: bool = False,
              version: int = 1) -> Path:
    """Write a storage file (``.sto``): as :func:`write_mot`, except that of an
    :class:`~cfmest.method.estimator.Estimate` the joint moments are written
    (``Estimate.moments_table()``: the ``_id.sto`` columns; ``write_sto(path, estimate.moments_table("bwh"))``
    for the normalised ones)."""
    return _public_write(path, _table_of(data, "moments_table", in_degrees), overwrite, version)
