"""Tests of cfmest.osim.storage: OpenSim storage files and ExternalLoads documents."""
from __future__ import annotations

import dataclasses
import os
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cfmest.osim import storage as io
from cfmest.data import data_path, registry
from cfmest.errors import DataNotFoundError, InputError
from cfmest.osim.loads import ExternalForce, ExternalLoads, load_measured_wrenches, read_external_loads, write_external_loads
from cfmest.osim.storage import HeaderMismatchWarning, Table, read_storage, write_storage

G = 9.81
WALKER_MASS = 72.6  # kg, opensim-gait2354-subject01 (SOURCES.md)
RUNNER_MASS = 65.9  # kg, opensim-hamner-subject02-run

STORAGE_FILES = sorted(r for r in registry() if r.endswith((".mot", ".sto")))
XML_LOADS = [
    "opensim-gait2354-subject01/subject01_walk1_grf.xml",
    "opensim-gait10dof18musc-subject01/subject01_walk_grf.xml",
    "opensim-hamner-subject02-run/External_Loads.xml",
]


def _data(rel: str) -> Path:
    try:
        return data_path(rel)
    except DataNotFoundError as exc:
        from conftest import no_data  # skip, or fail under CFMEST_REQUIRE_DATA

        no_data(exc)


def _read_quiet(path) -> Table:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeaderMismatchWarning)
        return read_storage(path)


def _opensim():
    try:
        import opensim
    except Exception as exc:  # ImportError, or a broken native library
        pytest.skip(f"opensim not importable: {exc}")
    # OpenSim otherwise creates opensim.log in the current folder on its first message
    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString("warn")
    return opensim


def _raw_counts(path: Path) -> dict:
    """What the file says and holds, counted independently of cfmest.osim.storage."""
    lines = path.read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    header = "\n".join(lines[:end])
    body = [line for line in lines[end + 1 :] if line.strip()]
    out = {"labels": body[0].split(), "rows": len(body) - 1}
    for key in ("nRows", "nColumns"):
        m = re.search(rf"^{key}=(\d+)", header, re.M)
        out[key] = int(m.group(1)) if m else None
    for key in ("datarows", "datacolumns"):
        m = re.search(rf"^{key}\s+(\d+)", header, re.M)
        out[key] = int(m.group(1)) if m else None
    m = re.search(r"^inDegrees=(\w+)", header, re.M)
    out["inDegrees"] = None if m is None else m.group(1) == "yes"
    return out


# --------------------------------------------------------------------------
# Real files
# --------------------------------------------------------------------------


@pytest.mark.parametrize("rel", STORAGE_FILES)
def test_every_registry_storage_file_parses(rel):
    path = _data(rel)
    raw = _raw_counts(path)
    declared_rows = raw["nRows"] if raw["nRows"] is not None else raw["datarows"]
    declared_cols = raw["nColumns"] if raw["nColumns"] is not None else raw["datacolumns"]
    expect_warning = (declared_rows not in (None, raw["rows"])) or (declared_cols not in (None, len(raw["labels"])))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = read_storage(path)
    mismatch = [w for w in caught if issubclass(w.category, HeaderMismatchWarning)]
    assert bool(mismatch) == expect_warning, [str(w.message) for w in mismatch]

    assert table.data.shape == (raw["rows"], len(raw["labels"]) - 1)
    assert table.time.shape == (raw["rows"],)
    if raw["nRows"] is not None:
        assert len(table) == raw["nRows"]
    if raw["nColumns"] is not None:
        assert len(table.columns) + 1 == raw["nColumns"]
    assert ("time",) + table.columns == tuple(raw["labels"])
    assert np.all(np.diff(table.time) > 0)
    assert np.all(np.isfinite(table.data))
    assert table.in_degrees == raw["inDegrees"]
    assert table.path == str(path)
    assert table.data.dtype == np.float64 and not table.data.flags.writeable


def test_walk_grf_contents():
    table = read_storage(_data("opensim-gait2354-subject01/subject01_walk1_grf.mot"))
    assert table.name == "subject01_walk1_grf.mot"
    assert table.in_degrees is True
    assert len(table.columns) == 18
    assert table.time[0] == 0.0 and table.time[-1] == pytest.approx(2.5)
    # 600 Hz, rounded to 4 decimals in the file
    assert np.allclose(np.diff(table.time), 1 / 600, atol=1e-4)
    assert set(table.columns_like("1_ground_force_")) == {f"1_ground_force_{c}{a}" for c in "vp" for a in "xyz"}
    # first row as printed in the file
    assert table.column("ground_force_vy")[0] == 745.4661142
    assert table.column("ground_force_py")[0] == -0.0075


def test_ik_and_id_headers():
    ik = read_storage(_data("opensim-gait2354-subject01/subject01_walk1_ik.mot"))
    assert ik.name == "Coordinates" and ik.in_degrees is True
    assert ik.time[0] == pytest.approx(0.4) and ik.time[-1] == pytest.approx(1.6)
    ident = read_storage(_data("opensim-gait2354-subject01/inverse_dynamics.sto"))
    assert ident.name == "Inverse Dynamics Generalized Forces" and ident.in_degrees is False
    assert "knee_angle_r_moment" in ident.columns


def test_old_style_header_with_wrong_datarows():
    path = _data("opensim-hamner-subject02-run/subject02_running_grf.mot")
    with pytest.warns(HeaderMismatchWarning, match=r"datarows=901 .* 601 data rows"):
        table = read_storage(path)
    assert table.name == "subject02_running.mot"
    assert table.in_degrees is None
    assert len(table) == 601 and len(table.columns) == 41
    assert dict(table.header) == {}


def test_high_precision_values_are_exact():
    # the RRA output prints 20 significant digits
    path = _data("opensim-gait2354-subject01/subject01_walk1_RRA_full_Kinematics_q.sto")
    table = read_storage(path)
    first = path.read_text().splitlines()[11].split()
    assert table.time[0] == float(first[0])
    assert np.array_equal(table.data[0], [float(c) for c in first[1:]])


@pytest.mark.parametrize("rel", XML_LOADS)
def test_external_loads_documents_parse(rel):
    path = _data(rel)
    loads = read_external_loads(path)
    assert [f.applied_to_body for f in loads.forces] == ["calcn_r", "calcn_l"]
    assert all(f.force_expressed_in_body == "ground" == f.point_expressed_in_body for f in loads.forces)
    right, left = loads.forces
    assert (right.force_identifier, right.point_identifier, right.torque_identifier) == (
        "ground_force_v",
        "ground_force_p",
        "ground_torque_",
    )
    assert left.force_identifier == "1_ground_force_v"
    assert loads.datafile.endswith(".mot")
    assert (path.parent / loads.datafile).is_file()
    assert loads.lowpass_cutoff == -1.0


def test_measured_wrenches_walk():
    xml = _data("opensim-gait2354-subject01/subject01_walk1_grf.xml")
    wrenches = load_measured_wrenches(xml)
    assert list(wrenches) == ["right", "left"]
    table = read_storage(xml.parent / "subject01_walk1_grf.mot")
    body_weight = WALKER_MASS * G
    for name, wrench in wrenches.items():
        assert wrench.body == {"right": "calcn_r", "left": "calcn_l"}[name]
        assert wrench.force.shape == wrench.point.shape == wrench.torque.shape == (len(table), 3)
        assert np.array_equal(wrench.time, table.time)
        assert not wrench.force.flags.writeable
    left = wrenches["left"]
    peak = left.force[:, 1].max()  # y is up in OpenSim
    assert 600.0 < peak < 1000.0
    assert 0.9 * body_weight < peak < 1.4 * body_weight  # walking: about 1.1-1.2 body weights
    assert np.array_equal(left.force[:, 1], table.column("1_ground_force_vy"))
    # the centre of pressure lies on the plate surface while the foot is loaded
    stance = left.force[:, 1] > 50.0
    assert stance.sum() > 100
    assert np.ptp(left.point[stance, 1]) < 1e-9
    # the two feet together carry about the body weight on average during the loaded part
    total = wrenches["right"].force[:, 1] + left.force[:, 1]
    loaded = total > 0.5 * body_weight
    assert 0.85 * body_weight < total[loaded].mean() < 1.15 * body_weight


def test_measured_wrenches_run_warns_and_peaks():
    xml = _data("opensim-hamner-subject02-run/External_Loads.xml")
    with pytest.warns(HeaderMismatchWarning):
        wrenches = load_measured_wrenches(xml)
    for wrench in wrenches.values():
        peak_bw = wrench.force[:, 1].max() / (RUNNER_MASS * G)
        assert 1.8 < peak_bw < 3.5  # running: 2-3 body weights


# --------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------


def _assert_same(a: Table, b: Table) -> None:
    assert a.columns == b.columns
    assert a.time.tobytes() == b.time.tobytes()
    assert a.data.tobytes() == b.data.tobytes()
    assert np.array_equal(a.data, b.data) and np.array_equal(a.time, b.time)
    assert a.name == b.name
    assert dict(a.header) == dict(b.header)


@pytest.mark.parametrize(
    "rel",
    [
        "opensim-gait2354-subject01/subject01_walk1_grf.mot",
        "opensim-gait2354-subject01/subject01_walk1_RRA_full_Kinematics_q.sto",
        "opensim-hamner-subject02-run/subject02_running_grf.mot",
    ],
)
def test_round_trip_real_file(rel, tmp_path):
    original = _read_quiet(_data(rel))
    out = tmp_path / "copy.sto"
    write_storage(out, original)
    with warnings.catch_warnings():
        warnings.simplefilter("error", HeaderMismatchWarning)  # our own header is right
        again = read_storage(out)
    _assert_same(original, again)
    assert again.in_degrees == bool(original.in_degrees)


def test_round_trip_version_3(tmp_path):
    original = read_storage(_data("opensim-gait2354-subject01/subject01_walk1_ik.mot"))
    out = tmp_path / "v3.mot"
    write_storage(out, original, version=3)
    text = out.read_text()
    assert "version=3\n" in text and "DataType=double\n" in text
    again = read_storage(out)
    assert np.array_equal(again.data, original.data) and again.columns == original.columns
    assert again.header["DataType"] == "double"
    with pytest.raises(ValueError):
        write_storage(tmp_path / "v2.mot", original, version=2)


def test_written_header_layout(tmp_path):
    table = Table(time=[0.0, 0.5], columns=("a", "b"), data=[[1.0, 2.0], [3.0, 4.0]], name="trial")
    out = tmp_path / "t.sto"
    write_storage(out, table)
    lines = out.read_text().splitlines()
    assert lines[:6] == ["trial", "version=1", "nRows=2", "nColumns=3", "inDegrees=no", "endheader"]
    assert lines[6] == "time\ta\tb"
    assert lines[7].split("\t") == ["0.0", "1.0", "2.0"]


def test_opensim_reads_written_file(tmp_path):
    opensim = _opensim()
    original = read_storage(_data("opensim-gait2354-subject01/subject01_walk1_grf.mot"))
    out = tmp_path / "grf.mot"
    write_storage(out, original)
    storage = opensim.Storage(str(out))
    assert storage.getSize() == len(original)
    assert storage.getColumnLabels().getSize() == len(original.columns) + 1
    assert storage.getName() == original.name
    ts = opensim.TimeSeriesTable(str(out))
    assert ts.getNumRows() == len(original)
    assert list(ts.getColumnLabels()) == list(original.columns)
    assert np.array_equal(np.asarray(ts.getIndependentColumn()), original.time)
    assert np.array_equal(ts.getMatrix().to_numpy(), original.data)


def test_reads_file_written_by_opensim(tmp_path):
    opensim = _opensim()
    ts = opensim.TimeSeriesTable()
    ts.setColumnLabels(["q1", "q2"])
    for k in range(4):
        row = opensim.RowVector(2)
        row[0], row[1] = 0.1 * k, -2.5 * k
        ts.appendRow(0.01 * k, row)
    ts.addTableMetaDataString("inDegrees", "no")
    out = tmp_path / "from_opensim.sto"
    opensim.STOFileAdapter.write(ts, str(out))
    table = read_storage(out)  # version=3, no name line
    assert table.columns == ("q1", "q2") and len(table) == 4
    assert table.in_degrees is False and table.name == ""
    assert table.header["DataType"] == "double"
    assert "OpenSimVersion" in table.header
    assert np.allclose(table.column("q2"), -2.5 * np.arange(4))


_label = st.from_regex(r"[A-Za-z_][A-Za-z0-9_.\-]{0,8}", fullmatch=True).filter(lambda s: s.lower() != "time")
_text = st.text(
    alphabet=st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=20
).filter(lambda s: s == s.strip())
_header_key = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True).filter(
    lambda k: k.lower() not in io._RESERVED_KEYS and k.lower() != "datatype"
)
_finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def tables(draw) -> Table:
    n = draw(st.integers(1, 12))
    columns = draw(st.lists(_label, max_size=5, unique=True))
    time = sorted(draw(st.lists(_finite, min_size=n, max_size=n, unique=True)))
    data = draw(st.lists(st.lists(_finite, min_size=len(columns), max_size=len(columns)), min_size=n, max_size=n))
    header = draw(st.dictionaries(_header_key, _text, max_size=3))
    header = {k: v for k, v in header.items() if k.lower() not in {h.lower() for h in header if h != k}}
    return Table(
        time=np.array(time, dtype=float),
        columns=tuple(columns),
        data=np.array(data, dtype=float).reshape(n, len(columns)),
        name=draw(_text),
        in_degrees=draw(st.sampled_from([None, True, False])),
        header=header,
    )


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tables(), st.sampled_from([1, 3]))
def test_round_trip_generated_tables(table, version):
    with tempfile.TemporaryDirectory() as folder:
        out = os.path.join(folder, "t.sto")
        write_storage(out, table, version=version)
        with warnings.catch_warnings():
            warnings.simplefilter("error", HeaderMismatchWarning)
            again = read_storage(out)
    assert again.columns == table.columns
    assert again.time.tobytes() == table.time.tobytes()
    assert again.data.tobytes() == table.data.tobytes()
    assert again.name == table.name
    assert again.in_degrees == bool(table.in_degrees)
    expected_header = dict(table.header)
    if version == 3:
        expected_header.setdefault("DataType", "double")
    assert dict(again.header) == expected_header


# --------------------------------------------------------------------------
# Malformed files
# --------------------------------------------------------------------------

GOOD_HEAD = "trial\nversion=1\nnRows=3\nnColumns=3\ninDegrees=no\nendheader\n"  # endheader on line 6
LABELS = "time\ta\tb\n"  # line 7
ROWS = "0.0\t1\t2\n0.1\t3\t4\n0.2\t5\t6\n"  # lines 8-10

MALFORMED = {
    "empty": ("", 1, "empty file"),
    "blank": ("\n \n\t\n", 1, "empty file"),
    "header_only": (GOOD_HEAD, 6, "no column labels"),
    "labels_no_rows": (GOOD_HEAD + LABELS, 7, "no data rows"),
    "truncated_row": (GOOD_HEAD + LABELS + "0.0\t1\t2\n0.1\t3\n0.2\t5\t6\n", 9, "2 values but there are 3"),
    "long_row": (GOOD_HEAD + LABELS + "0.0\t1\t2\t9\n", 8, "4 values but there are 3"),
    "non_numeric": (GOOD_HEAD + LABELS + "0.0\t1\t2\n0.1\t3\tabc\n0.2\t5\t6\n", 9, "non-numeric value 'abc' in column 'b'"),
    "underscore_number": (GOOD_HEAD + LABELS + "0.0\t1_0\t2\n", 8, "column 'a'"),
    "nan": (GOOD_HEAD + LABELS + "0.0\t1\t2\n0.1\tnan\t4\n0.2\t5\t6\n", 9, "'nan' in column 'a'"),
    "inf": (GOOD_HEAD + LABELS + "0.0\t1\t2\n0.1\t3\t4\n0.2\t5\t-inf\n", 10, "'-inf' in column 'b'"),
    "nan_time": (GOOD_HEAD + LABELS + "0.0\t1\t2\nNaN\t3\t4\n", 9, "column 'time'"),
    "missing_endheader": ("trial\nversion=1\nnRows=1\n" + LABELS + "0.0\t1\t2\n", 4, "no 'endheader'"),
    "missing_endheader_no_labels": ("trial\nversion=1\nnRows=1\n\n", 3, "no 'endheader'"),
    "duplicated_time": (GOOD_HEAD + LABELS + "0.0\t1\t2\n0.1\t3\t4\n0.1\t5\t6\n", 10, "duplicated time"),
    "decreasing_time": (GOOD_HEAD + LABELS + "0.0\t1\t2\n0.2\t3\t4\n0.1\t5\t6\n", 10, "decreasing time"),
    "duplicated_column": (GOOD_HEAD + "time\ta\ta\n" + ROWS, 7, "duplicated column label 'a'"),
    "no_time_column": (GOOD_HEAD + "frame\ta\tb\n" + ROWS, 7, "first column must be 'time'"),
    "second_time_column": (GOOD_HEAD + "time\ta\tTime\n" + ROWS, 7, "only the first may be time"),
    "bad_in_degrees": (GOOD_HEAD.replace("inDegrees=no", "inDegrees=maybe") + LABELS + ROWS, 5, "inDegrees"),
    "bad_nrows": (GOOD_HEAD.replace("nRows=3", "nRows=three") + LABELS + ROWS, 3, "nRows"),
    "vec3_data": ("version=3\nDataType=Vec3\nendheader\n" + LABELS + ROWS, 2, "DataType=Vec3"),
    "nul_byte": (GOOD_HEAD + LABELS + "0.0\t1\x00\t2\n", 8, "NUL"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_raises_one_line_error(case, tmp_path):
    content, line, fragment = MALFORMED[case]
    path = tmp_path / f"{case}.mot"
    path.write_bytes(content.encode())
    with pytest.raises(InputError) as info:
        read_storage(path)
    err = info.value
    text = str(err)
    assert text.startswith(f"{path}:{line}: "), text
    assert err.path == str(path) and err.line == line
    assert "\n" not in text
    assert fragment in text, text


def test_missing_file_is_input_error(tmp_path):
    path = tmp_path / "nope.sto"
    with pytest.raises(InputError, match="cannot read") as info:
        read_storage(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("head", "match"),
    [
        (GOOD_HEAD.replace("nRows=3", "nRows=5"), r"nRows=5 but the file has 3 data rows"),
        (GOOD_HEAD.replace("nColumns=3", "nColumns=2"), r"nColumns=2 but the file has 3 columns"),
        ("name x\t\ndatacolumns 3\t\ndatarows 7\t\nrange 0 1\t\nendheader\t\n", r"datarows=7 but the file has 3"),
    ],
)
def test_header_count_mismatch_warns_and_reads(head, match, tmp_path):
    path = tmp_path / "mismatch.mot"
    path.write_text(head + LABELS + ROWS)
    with pytest.warns(HeaderMismatchWarning, match=match) as record:
        table = read_storage(path)
    assert str(path) in str(record[0].message)
    assert table.data.shape == (3, 2)
    assert np.array_equal(table.data, [[1, 2], [3, 4], [5, 6]])


def test_lenient_layouts(tmp_path):
    text = (
        "Coordinates\t\t\r\n"
        "version=1\t\r\n"
        "nRows=3 \r\n"
        "nColumns=3\r\n"
        "inDegrees=yes\r\n"
        "\r\n"
        "Units are S.I. units (second, meters, Newtons, ...)\r\n"
        "Free text: not a key = value line\r\n"
        "Subject=s01\r\n"
        "ENDHEADER\t\r\n"
        "\r\n"
        "  Time   ground_force_vx\t ground_force_vy  \t\r\n"
        "   0.0     1e1   -2.5\t\r\n"
        "0.001\t+3\t.5   \r\n"
        "\r\n"
        "0.5 4 5\r\n"  # uneven sampling is fine
        "\r\n"
    )
    path = tmp_path / "lenient.mot"
    path.write_bytes(text.encode())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        table = read_storage(path)
    assert table.name == "Coordinates"
    assert table.in_degrees is True
    assert table.columns == ("ground_force_vx", "ground_force_vy")
    assert np.array_equal(table.time, [0.0, 0.001, 0.5])
    assert np.array_equal(table.data, [[10.0, -2.5], [3.0, 0.5], [4.0, 5.0]])
    assert dict(table.header) == {"Subject": "s01"}


def test_version3_header_without_name(tmp_path):
    path = tmp_path / "v3.sto"
    path.write_text("inDegrees=no\nDataType=double\nversion=3\nOpenSimVersion=4.6\nendheader\n" + LABELS + ROWS)
    table = read_storage(path)
    assert table.name == ""
    assert table.in_degrees is False
    assert dict(table.header) == {"DataType": "double", "OpenSimVersion": "4.6"}


def test_awkward_names_round_trip(tmp_path):
    for name in ["a=b", "name x", "datarows 5", "endheader", "range 0 1", "Ünïcode title", ""]:
        table = Table(time=[0.0], columns=("a",), data=[[1.0]], name=name)
        out = tmp_path / "n.sto"
        write_storage(out, table)
        assert read_storage(out).name == name


# --------------------------------------------------------------------------
# Table behaviour
# --------------------------------------------------------------------------


def _small() -> Table:
    return Table(
        time=[0.0, 0.1, 0.2],
        columns=("fx", "fy", "fz", "m"),
        data=np.arange(12.0).reshape(3, 4),
        name="t",
        path="/x/t.sto",
    )


def test_table_column_and_errors():
    t = _small()
    assert np.array_equal(t.column("fy"), [1.0, 5.0, 9.0])
    assert t.column("time") is t.time
    with pytest.raises(InputError) as info:
        t.column("fw")
    text = str(info.value)
    assert text.startswith("/x/t.sto: ") and "'fw'" in text and "fx, fy, fz, m" in text and "\n" not in text
    assert isinstance(info.value, KeyError)  # also catchable as a missing key
    assert t.columns_like("f") == ("fx", "fy", "fz")
    assert np.array_equal(t.vec3("f"), t.data[:, :3])
    with pytest.raises(InputError, match="fw"):
        t.vec3("f", ("x", "w", "z"))


def test_table_select():
    t = _small()
    s = t.select(["m", "fx"])
    assert s.columns == ("m", "fx")
    assert np.array_equal(s.data, t.data[:, [3, 0]])
    assert s.name == t.name and s.path == t.path and s.time is not None
    with pytest.raises(InputError, match="'nope'"):
        t.select(["fx", "nope"])
    with pytest.raises(InputError, match="twice"):
        t.select(["fx", "fx"])


def test_table_is_read_only_copy():
    source = np.zeros((2, 1))
    t = Table(time=[0.0, 1.0], columns=("a",), data=source)
    source[0, 0] = 5.0
    assert t.data[0, 0] == 0.0
    with pytest.raises(ValueError):
        t.data[0, 0] = 1.0
    with pytest.raises(ValueError):
        t.time[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.name = "other"
    with pytest.raises(TypeError):
        t.header["k"] = "v"


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(time=[0.0, 1.0], columns=("a",), data=[[1.0]]),  # rows
        dict(time=[0.0], columns=("a", "b"), data=[[1.0]]),  # columns
        dict(time=[[0.0]], columns=("a",), data=[[1.0]]),  # time not 1-D
        dict(time=[0.0], columns=("a", "a"), data=[[1.0, 2.0]]),  # duplicate
        dict(time=[0.0], columns=("time",), data=[[1.0]]),  # reserved
        dict(time=[0.0], columns=("a b",), data=[[1.0]]),  # whitespace
        dict(time=[0.0], columns=("a",), data=[[1.0]], name="two\nlines"),
        dict(time=[0.0], columns=("a",), data=[[1.0]], header={"nRows": "1"}),
        dict(time=[0.0], columns=("a",), data=[[1.0]], header={"DataType": "Vec3"}),
    ],
)
def test_table_rejects_bad_construction(kwargs):
    with pytest.raises(InputError):
        Table(**kwargs)


# --------------------------------------------------------------------------
# Writer safety
# --------------------------------------------------------------------------


def test_writer_rejects_unreadable_tables(tmp_path):
    out = tmp_path / "bad.sto"
    nan_table = Table(time=[0.0, 1.0], columns=("a",), data=[[1.0], [np.nan]])
    with pytest.raises(InputError, match="non-finite value nan in column 'a'"):
        write_storage(out, nan_table)
    backwards = Table(time=[1.0, 0.0], columns=("a",), data=[[1.0], [2.0]])
    with pytest.raises(InputError, match="strictly increasing"):
        write_storage(out, backwards)
    assert list(tmp_path.iterdir()) == []


def test_writer_is_atomic(tmp_path, monkeypatch):
    out = tmp_path / "keep.sto"
    out.write_text("old content\n")

    def failing_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.os, "replace", failing_replace)
    with pytest.raises(InputError, match="No space left") as info:
        write_storage(out, _small())
    assert str(out) in str(info.value)
    assert out.read_text() == "old content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.sto"]
    loads = ExternalLoads(forces=())
    with pytest.raises(InputError):
        write_external_loads(tmp_path / "el.xml", loads)
    assert [p.name for p in tmp_path.iterdir()] == ["keep.sto"]


def test_writer_into_missing_folder(tmp_path):
    with pytest.raises(InputError, match="cannot write"):
        write_storage(tmp_path / "missing" / "t.sto", _small())


# --------------------------------------------------------------------------
# ExternalLoads writing, edge cases
# --------------------------------------------------------------------------


@pytest.mark.parametrize("rel", XML_LOADS)
def test_external_loads_round_trip_and_opensim(rel, tmp_path):
    loads = read_external_loads(_data(rel))
    out = tmp_path / "loads.xml"
    write_external_loads(out, loads)
    again = read_external_loads(out)
    assert again == loads
    opensim = _opensim()
    os_loads = opensim.ExternalLoads(str(out), True)
    assert os_loads.getSize() == len(loads.forces)
    assert os_loads.getDataFileName() == loads.datafile
    for k, force in enumerate(loads.forces):
        ef = opensim.ExternalForce.safeDownCast(os_loads.get(k))
        assert ef.getName() == force.name
        assert ef.get_applied_to_body() == force.applied_to_body
        assert ef.get_force_identifier() == force.force_identifier
        assert ef.get_point_identifier() == force.point_identifier
        assert ef.get_torque_identifier() == force.torque_identifier
        assert ef.get_force_expressed_in_body() == "ground"


def _loads_xml(forces_xml: str, datafile: str = "data.mot") -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n'
        '<OpenSimDocument Version="30000">\n'
        '  <ExternalLoads name="L">\n'
        "    <objects>\n"
        f"{forces_xml}"
        "    </objects>\n"
        f"    <datafile> {datafile} </datafile>\n"
        "    <lowpass_cutoff_frequency_for_load_kinematics> 6 </lowpass_cutoff_frequency_for_load_kinematics>\n"
        "  </ExternalLoads>\n"
        "</OpenSimDocument>\n"
    )


def _force_xml(name: str, body: str, ident: str, extra: str = "", point_in: str = "ground") -> str:
    return (
        f'      <ExternalForce name="{name}">\n'
        f"{extra}"
        f"        <applied_to_body> {body} </applied_to_body>\n"
        f"        <point_expressed_in_body>{point_in}</point_expressed_in_body>\n"
        f"        <force_identifier>{ident}force_v</force_identifier>\n"
        f"        <point_identifier>{ident}force_p</point_identifier>\n"
        f"        <torque_identifier></torque_identifier>\n"
        "      </ExternalForce>\n"
    )


def test_external_force_validation():
    force = ExternalForce(" right ", "calcn_r", "v", "p", "")
    assert force.name == "right"
    with pytest.raises(InputError):
        ExternalForce("r", "calcn_r\nx", "v", "p", "t")
    with pytest.raises(InputError):
        ExternalForce("r", None, "v", "p", "t")
    with pytest.raises(InputError, match="more than once"):
        ExternalLoads(forces=(force, force))


def test_disabled_forces_are_skipped(tmp_path):
    xml = _loads_xml(
        _force_xml("a", "calcn_r", "r_", "        <isDisabled> true </isDisabled>\n")
        + _force_xml("b", "calcn_l", "l_", "        <isDisabled>false</isDisabled>\n")
        + _force_xml("c", "calcn_l", "c_", "        <appliesForce>false</appliesForce>\n")
    )
    path = tmp_path / "l.xml"
    path.write_text(xml)
    loads = read_external_loads(path)
    assert [f.name for f in loads.forces] == ["b"]
    assert loads.forces[0].applied_to_body == "calcn_l"
    assert loads.forces[0].force_expressed_in_body == "ground"  # default
    assert loads.forces[0].data_source_name == "Unassigned"
    assert loads.datafile == "data.mot" and loads.name == "L" and loads.lowpass_cutoff == 6.0
    out = tmp_path / "w.xml"
    write_external_loads(out, loads)
    assert read_external_loads(out) == loads


def test_measured_wrenches_synthetic_exact(tmp_path):
    rng = np.random.default_rng(0)
    n = 7
    cols = [f"{p}force_{c}{a}" for p in ("r_", "l_") for c in "vp" for a in "xyz"]
    table = Table(time=np.linspace(0, 1, n), columns=tuple(cols), data=rng.normal(size=(n, len(cols))))
    write_storage(tmp_path / "data.mot", table)
    (tmp_path / "l.xml").write_text(_loads_xml(_force_xml("right", "calcn_r", "r_") + _force_xml("left", "calcn_l", "l_")))
    wrenches = load_measured_wrenches(tmp_path / "l.xml")
    assert list(wrenches) == ["right", "left"]
    assert np.array_equal(wrenches["left"].force, table.data[:, 6:9])
    assert np.array_equal(wrenches["left"].point, table.data[:, 9:12])
    assert np.array_equal(wrenches["right"].force, table.data[:, 0:3])
    assert np.array_equal(wrenches["right"].torque, np.zeros((n, 3)))  # no torque identifier
    assert np.array_equal(wrenches["right"].time, table.time)


def test_measured_wrenches_reject_body_expressed_point(tmp_path):
    table = Table(time=[0.0, 1.0], columns=tuple(f"r_force_{c}{a}" for c in "vp" for a in "xyz"), data=np.ones((2, 6)))
    write_storage(tmp_path / "data.mot", table)
    path = tmp_path / "l.xml"
    path.write_text(_loads_xml(_force_xml("right", "calcn_r", "r_", point_in="calcn_r")))
    with pytest.raises(InputError, match="only ground-expressed loads are supported") as info:
        load_measured_wrenches(path)
    assert str(info.value).startswith(f"{path}:5: ")  # the <ExternalForce> line
    assert "\n" not in str(info.value)


def test_measured_wrenches_missing_columns(tmp_path):
    table = Table(time=[0.0, 1.0], columns=("r_force_vx", "r_force_vy"), data=np.ones((2, 2)))
    write_storage(tmp_path / "data.mot", table)
    path = tmp_path / "l.xml"
    path.write_text(_loads_xml(_force_xml("right", "calcn_r", "r_")))
    with pytest.raises(InputError) as info:
        load_measured_wrenches(path)
    text = str(info.value)
    assert text.startswith(str(tmp_path / "data.mot"))
    assert "r_force_vz" in text and "r_force_px" in text and "'right'" in text and "\n" not in text


def test_measured_wrenches_missing_datafile(tmp_path):
    path = tmp_path / "l.xml"
    path.write_text(_loads_xml(_force_xml("right", "calcn_r", "r_"), datafile="absent.mot"))
    with pytest.raises(InputError, match="absent.mot"):
        load_measured_wrenches(path)


@pytest.mark.parametrize(
    ("content", "line", "fragment"),
    [
        ("", 1, "malformed XML"),
        ('<?xml version="1.0"?>\n<OpenSimDocument>\n  <ExternalLoads>\n</OpenSimDocument>\n', 4, "malformed XML"),
        ('<?xml version="1.0"?>\n<OpenSimDocument Version="1">\n  <Model/>\n</OpenSimDocument>\n', 2, "no <ExternalLoads>"),
        (_loads_xml('      <PrescribedForce name="p"/>\n'), 5, "unsupported <PrescribedForce>"),
        (_loads_xml('      <ExternalForce name="p">\n      </ExternalForce>\n'), 5, "no <applied_to_body>"),
        (_loads_xml(_force_xml("a", "calcn_r", "r_") + _force_xml("a", "calcn_l", "l_")), 12, "used more than once"),
        (_loads_xml(_force_xml("a", "calcn_r", "r_", "        <isDisabled>perhaps</isDisabled>\n")), 6, "true or false"),
    ],
)
def test_malformed_external_loads(content, line, fragment, tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text(content)
    with pytest.raises(InputError) as info:
        read_external_loads(path)
    text = str(info.value)
    assert text.startswith(f"{path}:{line}: "), text
    assert fragment in text and "\n" not in text


def test_a_name_that_starts_with_a_byte_order_mark_survives_the_round_trip(tmp_path):
    """The reader drops one BOM at the start of a file (an encoding mark); a table whose name starts with U+FEFF
    (found by Hypothesis) keeps it."""
    for name in ("\ufeff", "\ufefftrial"):
        out = tmp_path / "t.sto"
        write_storage(out, Table(time=[0.0], columns=("a",), data=[[1.0]], name=name))
        assert read_storage(out).name == name
