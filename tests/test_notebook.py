"""The notebook-friendly API (issue 23): DataFrames out (``Estimate.to_pandas``, ``to_polars``,
``moments_to_pandas``) and in (motions from a pandas DataFrame or an ``opensim.TimeSeriesTable``), the
public ``write_mot``/``write_sto``, the short and HTML reprs, the normalised joint moments (``_id_per_kg.sto``,
``_id_bwh.sto``), and docs/notebook.py run cell by cell as Jupyter would."""
from __future__ import annotations

import ast
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from conftest import GAIT, need

pd = pytest.importorskip("pandas")

ROOT = Path(__file__).resolve().parents[1]
MOTION = f"{GAIT}/subject01_walk1_ik.mot"
FIELDS = ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "joint_moments")


@pytest.fixture(scope="module")
def walk(gait_scaled):
    from cfmest import Estimator, motion_kinematics

    est = Estimator(gait_scaled)
    return est, est.estimate(motion_kinematics(gait_scaled, need(MOTION)))


def same_estimate(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in FIELDS)


# ---------------------------------------------------------------------- DataFrames out
def test_to_pandas_is_the_grf_csv_and_its_physics(walk, gait_scaled, tmp_path):
    from cfmest.app.grf_table import grf_csv
    from cfmest.method.tables import COLUMNS, Normalisation

    _, e = walk
    df = e.to_pandas()
    assert tuple(df.columns) == COLUMNS and len(df) == 2 * len(e)

    class Run:  # what grf_csv reads of a run
        estimate, model, flags = e, gait_scaled, e.flags

    (tmp_path / "grf.csv").write_text(grf_csv(Run))
    csv = pd.read_csv(tmp_path / "grf.csv", keep_default_na=False, na_values=[""], engine="python")
    for c in COLUMNS:
        if df[c].dtype.kind == "f":
            assert np.array_equal(df[c].to_numpy(), csv[c].to_numpy(float), equal_nan=True), c
        else:
            assert list(df[c]) == ["" if v != v else v for v in csv[c]], c  # an empty cell: ""
    # independent of the table code: the feet's forces sum to the total ground force, frame by frame
    fx = df[["force_x_N", "force_y_N", "force_z_N"]].to_numpy().reshape(len(e), 2, 3)
    np.testing.assert_allclose(fx.sum(1), e.total_force, atol=1e-9 * np.abs(e.total_force).max())
    assert list(df["foot"][:4]) == ["left", "right", "left", "right"]
    assert list(df["support"][::2]) == [{0: "flight", 1: "left", 2: "right", 3: "double"}[s] for s in e.state]
    # the normalisation: m g and m g h of the model, as the summary says
    norm = Normalisation.of(gait_scaled)
    bw = gait_scaled.total_mass * 9.80665
    assert df.attrs["normalisation"]["body_weight_N"] == pytest.approx(bw)
    np.testing.assert_allclose(df["force_y_BW"] * bw, df["force_y_N"], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(df["free_moment_BWh"] * bw * norm.height_m, df["free_moment_Nm"], rtol=1e-12, atol=1e-9)
    # a height given replaces the measured one
    tall = e.to_pandas(height_m=2.0)
    np.testing.assert_allclose(tall["free_moment_BWh"] * bw * 2.0, df["free_moment_Nm"], rtol=1e-12, atol=1e-9)
    assert tall.attrs["normalisation"]["height_from"] == "given"


def test_to_polars_equals_to_pandas(walk):
    pl = pytest.importorskip("polars")
    _, e = walk
    a, b = e.to_pandas(), e.to_polars()
    assert isinstance(b, pl.DataFrame) and b.columns == list(a.columns) and b.height == len(a)
    for c in a.columns:
        x = b[c].to_numpy()
        assert np.array_equal(a[c].to_numpy(), x, equal_nan=True) if x.dtype.kind == "f" else list(a[c]) == list(x), c


def test_without_pandas_or_polars_the_message_names_the_extra(walk, monkeypatch):
    from cfmest.app.batch import BatchResult
    from cfmest.extras import MissingExtraError

    _, e = walk
    monkeypatch.setitem(sys.modules, "pandas", None)
    monkeypatch.setitem(sys.modules, "polars", None)
    for call, extra in ((e.to_pandas, "pandas"), (e.moments_to_pandas, "pandas"), (e.to_polars, "polars"),
                        (BatchResult(("name",), ({"name": "a"},)).to_pandas, "pandas")):
        with pytest.raises(MissingExtraError, match=rf'pip install "cfmest\[{extra}\]"') as info:
            call()
        assert "\n" not in str(info.value) and isinstance(info.value, ImportError)


# ---------------------------------------------------------------------- motions in
def test_dataframe_and_time_series_table_give_the_files_estimate(walk, gait_scaled):
    """Must show 4: a DataFrame / TimeSeriesTable round trip gives the same estimate as the file, bit for bit."""
    from cfmest import motion_kinematics, read_storage
    from cfmest.osim.frames import table_to_pandas

    est, e = walk
    path = need(MOTION)
    table = read_storage(path)
    frames = {
        "Table.to_pandas": table_to_pandas(table),  # attrs say inDegrees
        "time index": pd.DataFrame(table.data, columns=list(table.columns),
                                   index=pd.Index(table.time, name="time")),
        "read_csv": pd.read_csv(path, sep="\t", skiprows=10, engine="python"),
    }
    for what, frame in frames.items():
        got = est.estimate(motion_kinematics(gait_scaled, frame, in_degrees=None if what == "Table.to_pandas" else True))
        assert same_estimate(e, got), what
    osim = pytest.importorskip("opensim")
    got = est.estimate(motion_kinematics(gait_scaled, osim.TimeSeriesTable(str(path))))
    assert same_estimate(e, got)
    # and back: the estimate's tables through OpenSim's own reader
    ts = osim.TimeSeriesTable(str(path))
    ts.removeTableMetaDataKey("inDegrees")
    got = est.estimate(motion_kinematics(gait_scaled, ts, in_degrees=True))
    assert same_estimate(e, got)


def test_motion_inputs_refused_in_one_line(gait_scaled):
    from cfmest import InputError, motion_kinematics, read_storage
    from cfmest.osim.frames import table_to_pandas

    table = read_storage(need(MOTION))
    frame = table_to_pandas(table)
    bare = pd.DataFrame(table.data, columns=list(table.columns)).assign(time=table.time)  # no attrs
    cases = [  # (message, motion, in_degrees)
        ("a motion must be a Table, a path", [[0.0, 1.0]], None),
        ("has no time", frame.drop(columns="time"), True),
        ("does not say whether its angles are in degrees", bare, None),
        ("says inDegrees=yes but in_degrees=False", frame, False),
        ("not numbers", bare.assign(pelvis_tilt="x"), True),
        ("look like degrees", bare, False),  # the unit checks of a file apply to a DataFrame too
        ("non-finite value nan in column 'knee_angle_r' at row 3", bare.assign(
            knee_angle_r=np.where(np.arange(len(bare)) == 3, np.nan, bare["knee_angle_r"])), True),
        ("decreasing time", bare.iloc[::-1], True),
    ]
    for message, motion, in_degrees in cases:
        with pytest.raises(InputError, match=message) as info:
            motion_kinematics(gait_scaled, motion, in_degrees=in_degrees)
        assert "\n" not in str(info.value)


# ---------------------------------------------------------------------- writing
def test_write_mot_and_sto(walk, tmp_path):
    import cfmest
    from cfmest import InputError, read_storage

    _, e = walk
    mot = cfmest.write_mot(tmp_path / "walk_cfm.mot", e)
    back = read_storage(mot)
    grf = e.grf_table()
    assert back.columns == grf.columns and np.array_equal(back.data, grf.data) and np.array_equal(back.time, e.time)
    # the columns are the estimate's, not a copy's: force and the free moment as estimated
    assert np.array_equal(back.column("ground_force_l_vy"), e.force[:, 0, 1])
    sto = cfmest.write_sto(tmp_path / "walk_id.sto", e)
    ids = read_storage(sto)
    assert ids.columns == e.moments_table().columns and np.array_equal(ids.data, e.moments_table().data)
    # a DataFrame, written and read back (the unit from its attrs)
    df = e.moments_to_pandas()
    cfmest.write_sto(tmp_path / "from_frame.sto", df)
    assert np.array_equal(read_storage(tmp_path / "from_frame.sto").data, ids.data)
    # OpenSim reads what we write
    osim = pytest.importorskip("opensim")
    ts = osim.TimeSeriesTable(str(mot))
    assert np.array_equal(ts.getMatrix().to_numpy(), grf.data)
    # the output rule: our own file may be written again, a user's file only with overwrite=True
    cfmest.write_mot(mot, e)
    user = tmp_path / "mine.mot"
    user.write_text("my data\n")
    with pytest.raises(InputError, match="cfmest did not write"):
        cfmest.write_mot(user, e)
    assert user.read_text() == "my data\n"
    cfmest.write_mot(user, e, overwrite=True)
    assert np.array_equal(read_storage(user).data, grf.data)
    with pytest.raises(InputError, match="not a path"):
        cfmest.write_mot(tmp_path / "x.mot", str(mot))
    with pytest.raises(InputError, match="does not say whether its angles are in degrees"):
        cfmest.write_mot(tmp_path / "y.mot", pd.DataFrame({"time": [0.0, 1.0], "a": [1.0, 2.0]}))
    assert not (tmp_path / "y.mot").exists()


# ---------------------------------------------------------------------- normalised moments
def test_normalised_moments(walk, gait_scaled):
    from cfmest import InputError
    from cfmest.method.tables import Normalisation

    _, e = walk
    nm = e.moments_table()
    m, bw, h = gait_scaled.total_mass, gait_scaled.total_mass * 9.80665, Normalisation.of(gait_scaled).height_m
    assert 1.6 < h < 2.0  # a standing adult (docs/outputs.md: 1.83 m)
    per_kg, bwh = e.moments_table("per_kg"), e.moments_table("bwh")
    assert per_kg.columns == bwh.columns == nm.columns
    np.testing.assert_allclose(per_kg.data * m, nm.data, rtol=1e-12, atol=1e-12)
    force = np.array([c.endswith("_force") for c in nm.columns])
    assert force.any() and (~force).any()  # pelvis translations, and moments
    np.testing.assert_allclose(bwh.data[:, ~force] * bw * h / 100, nm.data[:, ~force], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bwh.data[:, force] * bw / 100, nm.data[:, force], rtol=1e-12, atol=1e-12)
    assert bwh.header["units"] == "%BW*h(moments),%BW(forces)" and float(bwh.header["height_m"]) == h
    knee = bwh.column("knee_angle_r_moment")
    assert 0.5 < np.abs(knee).max() < 15  # % BW·h: walking's knee moments are a few per cent
    df = e.moments_to_pandas("bwh", height_m=1.7)
    np.testing.assert_allclose(df["knee_angle_r_moment"] * bw * 1.7 / 100, nm.column("knee_angle_r_moment"),
                               rtol=1e-12)
    with pytest.raises(InputError, match="normalise must be one of"):
        e.moments_table("percent")
    with pytest.raises(InputError, match="height_m must be a positive"):
        e.moments_table("bwh", height_m=-1)


def test_estimate_writes_the_normalised_companions(tmp_path):
    from cfmest import read_storage
    from cfmest.app.cli import main

    assert main(["-q", "estimate", str(need(f"{GAIT}/subject01_simbody.osim")), str(need(MOTION)), "-o",
                 str(tmp_path), "--no-plots"]) == 0
    stem = tmp_path / "subject01_walk1_ik"
    nm = read_storage(f"{stem}_id.sto")
    norm = json.loads(Path(f"{stem}_summary.json").read_text())["normalisation"]
    force = np.array([c.endswith("_force") for c in nm.columns])
    scale = {"per_kg": np.full(len(force), norm["mass_kg"]),
             "bwh": np.where(force, norm["body_weight_N"], norm["body_weight_N"] * norm["height_m"]) / 100}
    for how, s in scale.items():
        t = read_storage(f"{stem}_id_{how}.sto")
        assert t.columns == nm.columns and np.array_equal(t.time, nm.time)
        np.testing.assert_allclose(t.data * s, nm.data, rtol=1e-12, atol=1e-9)
    osim = pytest.importorskip("opensim")
    assert osim.TimeSeriesTable(f"{stem}_id_bwh.sto").getNumRows() == len(nm)


# ---------------------------------------------------------------------- repr
def test_reprs_are_short_with_the_headline_figures(walk, gait_scaled):
    est, e = walk
    text = repr(e)
    assert len(text) < 300 and "array" not in text and "\n" not in text, text
    assert f"{len(e)} frames" in text
    for s, label in ((1, "left"), (2, "right"), (3, "double")):
        assert f"{label} {int((e.state == s).sum())}" in text
    fz = e.force @ gait_scaled.up
    assert f"left {fz[:, 0].max():.0f} N" in text and f"right {fz[:, 1].max():.0f} N" in text
    assert f"{int(e.flags.any().sum())} flagged frames" in text
    page = e._repr_html_()
    assert page.startswith("<table>") and f"{fz[:, 1].max():.0f} N" in page and "array" not in page
    h = e.headline()
    assert h["frames"] == len(e) and sum(h["support"].values()) == len(e)
    from cfmest import motion_kinematics

    state = motion_kinematics(gait_scaled, need(MOTION))
    i = int(np.flatnonzero(e.state == 3)[0])
    frame = est.step(state.q[i], state.v[i], state.a[i], time=float(state.time[i]))
    text = repr(frame)
    assert text.startswith("FrameEstimate(t=") and "array" not in text and len(text) < 200 and "double" in text
    assert "a=" in text and "flags" in text


# ---------------------------------------------------------------------- the notebook
def cells(path: Path) -> list[str]:
    """The code cells of a jupytext "percent" notebook (markdown cells left out)."""
    out, current, kind = [], [], None
    for line in path.read_text().splitlines():
        if line.startswith("# %%"):
            if kind == "code":
                out.append("\n".join(current))
            current, kind = [], "markdown" if "[markdown]" in line else "code"
        elif kind is not None:
            current.append(line)
    if kind == "code":
        out.append("\n".join(current))
    return out


def test_the_notebook_runs_cell_by_cell():
    """docs/notebook.py, each cell run as Jupyter runs it: its last expression displayed (the HTML repr
    when there is one)."""
    pytest.importorskip("matplotlib")
    need(MOTION)
    code = cells(ROOT / "docs" / "notebook.py")
    assert len(code) >= 6
    scope: dict = {"__name__": "notebook"}
    shown = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the notebook runs clean
        for k, source in enumerate(code):
            tree = ast.parse(source)
            last = tree.body[-1] if tree.body and isinstance(tree.body[-1], ast.Expr) else None
            if last is not None:
                tree.body.pop()
            exec(compile(tree, f"notebook cell {k}", "exec"), scope)
            if last is not None:
                value = eval(compile(ast.Expression(last.value), f"notebook cell {k}", "eval"), scope)
                shown.append(value._repr_html_() if hasattr(value, "_repr_html_") else repr(value))
    assert shown[0].startswith("<table><caption><b>cfmest Estimate")  # the estimate's headline table
    assert isinstance(scope["grf"], pd.DataFrame) and scope["same"] is True
    assert scope["back"].columns[0] == "ground_force_r_vx"
