"""cfmest batch (issue 15): a manifest of the shared trials, one broken, run serially, with two processes
and on a Dask LocalCluster; identical tables and files, the broken trial reported, reruns skip."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from conftest import GAIT, TENDOF, need

from cfmest.app.batch import RECORD, WORK, discover, read_manifest, read_table, run_batch
from cfmest.errors import InputError
from cfmest.osim.storage import LEDGER

ROWS = [  # name, model, motion, measured, grid (a per-row option)
    ("walk_ik", f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_ik.mot", f"{GAIT}/subject01_walk1_grf.xml", ""),
    ("walk_rra", f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto",
     f"{GAIT}/subject01_walk1_grf.xml", ""),
    ("tendof", f"{TENDOF}/subject01.osim", f"{TENDOF}/subject01_walk_IK.mot", f"{TENDOF}/subject01_walk_grf.xml", "100"),
]


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    d = tmp_path_factory.mktemp("manifest")
    (d / "broken.mot").write_text("garbage\nnot a motion file\n")
    lines = ["model,motion,measured,name,grid"]
    for name, model, motion, measured, grid in ROWS:
        lines.append(f"{need(model)},{need(motion)},{need(measured)},{name},{grid}")
    lines.append(f"{need(ROWS[0][1])},broken.mot,,broken,")  # relative to the manifest
    (d / "trials.csv").write_text("\n".join(lines) + "\n")
    return d / "trials.csv"


def _files(out: Path) -> dict:
    """Every output file below ``out`` (not the batch's work folder or timings), summaries without timings
    and without the job's command and time (its options kept)."""
    got = {}
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if p.is_dir() or rel.startswith(WORK) or rel == "timings.csv" or p.name == LEDGER:
            continue
        if p.name.endswith("_summary.json"):
            d = json.loads(p.read_text())
            assert d.pop("timings")
            d["job_options"] = d.pop("job")["options"]
            got[rel] = json.dumps(d, sort_keys=True).encode()
        else:
            got[rel] = p.read_bytes()
    return got


@pytest.fixture(scope="module")
def serial(manifest, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return out, run_batch(manifest, out, options={"no_plots": True})


def test_serial_reports_the_broken_trial_and_does_the_others(serial):
    out, res = serial
    assert res.counts() == {"done": 3, "failed": 1, "skipped": 0}
    rows = {r["name"]: r for r in read_table(out / "trials.csv")}
    assert list(rows) == ["walk_ik", "walk_rra", "tendof", "broken"]  # the manifest's order
    assert rows["broken"]["status"] == "failed" and "broken.mot" in rows["broken"]["error"]
    assert "\n" not in rows["broken"]["error"]
    for name in ("walk_ik", "walk_rra", "tendof"):
        r = rows[name]
        assert r["status"] == "done" and r["error"] == ""
        frames = int(r["frames"])
        states = sum(int(r[f"frames_{s}"]) for s in ("flight", "left", "right", "double", "invalid"))
        assert frames > 0 and states == frames
        assert 0 < float(r["right_vertical_rrmse_pct"]) < 100  # compared with the measured loads
        summ = json.loads(next((out / name).glob("*_summary.json")).read_text())
        assert int(r["frames"]) == summ["frames"]
        assert float(r["right_vertical_rmse_N"]) == summ["validation_raw"]["feet"]["right"]["components"]["vertical"]["rmse"]
        assert not list((out / name).glob("*.png"))  # --no-plots for every trial
    # the per-row option reached its trial, and only it
    assert json.loads(next((out / "tendof").glob("*_summary.json")).read_text())["estimator"]["grid_points"] == 100
    assert json.loads(next((out / "walk_ik").glob("*_summary.json")).read_text())["estimator"]["grid_points"] == 200
    # the failed trial's folder holds only its record; no staging is left
    assert sorted(p.name for p in (out / "broken").iterdir()) == [LEDGER, RECORD]
    assert not list((out / WORK / "tmp").glob("*")) if (out / WORK / "tmp").exists() else True
    # each model converted once: two gait2354 models and the 10-DoF one (the broken trial shares walk_ik's)
    assert len(list((out / WORK / "models").iterdir())) == 3


def test_batch_trial_equals_cfmest_estimate(serial, tmp_path):
    from cfmest.app.cli import main

    out, _ = serial
    _, model, motion, measured, _ = ROWS[0]
    assert main(["-q", "estimate", str(need(model)), str(need(motion)), "--measured", str(need(measured)),
                 "-o", str(tmp_path), "--no-plots"]) == 0
    mine = {k.split("/", 1)[1]: v for k, v in _files(out).items() if k.startswith("walk_ik/") and RECORD not in k}
    theirs = _files(tmp_path)
    assert mine == theirs
    assert sorted(k.rsplit("_", 1)[-1] for k in theirs) == sorted(
        ["cfm.mot", "cfm.xml", "id.sto", "kg.sto", "bwh.sto", "states.csv", "summary.json", "grf.csv", "events.csv"])


def test_two_processes_and_dask_give_the_same_tables_and_files(serial, manifest, tmp_path):
    out, res = serial
    ref = _files(out)
    j2 = run_batch(manifest, tmp_path / "j2", jobs=2, options={"no_plots": True})
    assert j2.rows == res.rows
    assert _files(tmp_path / "j2") == ref
    pytest.importorskip("distributed")
    dk = run_batch(manifest, tmp_path / "dask", jobs=2, local_cluster=True, options={"no_plots": True})
    assert dk.rows == res.rows
    assert _files(tmp_path / "dask") == ref


def test_rerun_skips_everything_and_a_changed_input_reruns_its_trial(manifest, tmp_path):
    m = tmp_path / "m.csv"
    motion = tmp_path / "walk.mot"
    shutil.copy(need(ROWS[0][2]), motion)
    m.write_text(f"model,motion,measured\n{need(ROWS[0][1])},walk.mot,{need(ROWS[0][3])}\n"
                 f"{need(ROWS[0][1])},{manifest.parent / 'broken.mot'},\n")
    out = tmp_path / "out"
    first = run_batch(m, out, options={"no_plots": True})
    assert first.counts() == {"done": 1, "failed": 1, "skipped": 0}
    stamp = {p: p.stat().st_mtime_ns for p in (out / "walk").iterdir()}
    again = run_batch(m, out, options={"no_plots": True})
    assert again.counts() == {"done": 0, "failed": 0, "skipped": 2}
    assert [r["result"] for r in again.rows] == ["done", "failed"]  # what the records say
    assert {p: p.stat().st_mtime_ns for p in (out / "walk").iterdir()} == stamp
    # the table's results are the same, only the status says they were skipped
    strip = [{k: v for k, v in r.items() if k != "status"} for r in first.rows]
    assert [{k: v for k, v in r.items() if k != "status"} for r in again.rows] == strip
    # other options: computed again
    other = run_batch(m, out, options={"no_plots": True, "flight_force": "30"})
    assert other.counts() == {"done": 1, "failed": 1, "skipped": 0}
    # a changed input file: only its trial runs again
    run_batch(m, out, options={"no_plots": True})
    motion.write_text(motion.read_text().replace("\n", "\r\n"))  # same numbers, other bytes
    changed = run_batch(m, out, options={"no_plots": True})
    assert [r["status"] for r in changed.rows] == ["done", "skipped"]
    assert changed.rows[0]["right_vertical_rmse_N"] == first.rows[0]["right_vertical_rmse_N"]


def test_interrupt_leaves_no_half_written_trial(manifest, tmp_path, monkeypatch):
    import cfmest.app.outputs as pipeline

    m = tmp_path / "m.csv"
    m.write_text(f"model,motion,name\n{need(ROWS[0][1])},{need(ROWS[0][2])},a\n{need(ROWS[0][1])},{need(ROWS[0][2])},b\n")
    real = pipeline.write_outputs
    calls = []

    def interrupted(run, outdir, **kw):
        calls.append(outdir)
        paths = real(run, outdir, **kw)
        if len(calls) == 2:  # the second trial: its files are written, then Ctrl-C
            raise KeyboardInterrupt
        return paths

    monkeypatch.setattr(pipeline, "write_outputs", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_batch(m, out, options={"no_plots": True})
    assert (out / "a" / RECORD).is_file() and not (out / "b").exists()
    # trials.csv says what finished and what was not run
    assert [(r["name"], r["status"]) for r in read_table(out / "trials.csv")] == [("a", "done"), ("b", "cancelled")]
    assert not (out / WORK / "tmp").exists() or not list((out / WORK / "tmp").iterdir())
    monkeypatch.setattr(pipeline, "write_outputs", real)
    res = run_batch(m, out, options={"no_plots": True})  # resumes
    assert [r["status"] for r in res.rows] == ["skipped", "done"]


def test_cli_batch_exit_status_and_dataset_figure(manifest, tmp_path, capsys):
    from cfmest.app.cli import main

    m = tmp_path / "m.csv"
    m.write_text(f"model,motion\n{need(ROWS[0][1])},{need(ROWS[0][2])}\n")
    assert main(["batch", str(m), "-o", str(tmp_path / "ok")]) == 0  # with figures
    assert (tmp_path / "ok" / "trials.png").is_file()
    assert list((tmp_path / "ok" / "subject01_walk1_ik").glob("*_cfm.png"))
    assert main(["-q", "batch", str(manifest), "-o", str(tmp_path / "some"), "--no-plots", "--grid", "100"]) == 1
    rows = read_table(tmp_path / "some" / "trials.csv")
    assert [r["status"] for r in rows] == ["done", "done", "done", "failed"]
    assert not (tmp_path / "some" / "trials.png").exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("model,motion,colour\na.osim,b.mot,red\n")
    capsys.readouterr()
    assert main(["batch", str(bad), "-o", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.csv:1" in err and "colour" in err
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("text, what", [
    ("model\na.osim\n", "no 'motion' column"),
    ("model,motion,model\na,b,c\n", "more than once"),
    ("model,motion\na.osim,b.mot,c\n", "3 cells for 2 columns"),
    ("model,motion\n,b.mot\n", "empty 'model'"),
    ("model,motion\na.osim,x/b.mot\nc.osim,y/b.mot\n", "output name 'b'"),
    ("model,motion,grid\na.osim,b.mot,2\n", "--grid"),
    ("model,motion,cutoff\na.osim,b.mot,fast\n", "--cutoff"),
    ("model,motion,no_plots\na.osim,b.mot,maybe\n", "not true or false"),
    ("model,motion,name\na.osim,b.mot,../up\n", "relative path"),
    ("model,motion\n", "no trial"),
])
def test_manifest_errors_name_the_line(tmp_path, text, what):
    m = tmp_path / "m.csv"
    m.write_text(text)
    with pytest.raises(InputError) as exc:
        read_manifest(m)
    assert what in str(exc.value) and str(m) in str(exc.value)
    if text.count("\n") > 1 and "no trial" not in what:
        assert exc.value.line is not None


def test_manifest_paths_and_options(tmp_path):
    (tmp_path / "sub").mkdir()
    m = tmp_path / "sub" / "m.csv"
    m.write_text("# a comment\nmodel,motion,Ground-Height,no-plots\n\nmodels/a.osim,b.mot,-0.01,\n"
                 "/abs/a.osim,c.mot,,false\n")
    a, b = read_manifest(m, options={"no-plots": True, "weights": "1,2,0.1"})
    assert a.model == str(tmp_path / "sub" / "models" / "a.osim") and b.model == "/abs/a.osim"
    assert a.where[1] == 4 and b.where[1] == 5
    assert dict(a.options) == {"ground_height": "-0.01", "no_plots": "true", "weights": "1,2,0.1"}
    assert dict(b.options) == {"weights": "1,2,0.1"}  # "false" turns the batch's switch off for the row


def test_discover_a_folder_of_subjects(tmp_path):
    for subject in ("s1", "s2"):
        d = tmp_path / subject
        (d / "IK").mkdir(parents=True)
        (d / "model.osim").symlink_to(need(ROWS[0][1]))
        for trial in ("walk1", "walk2"):
            (d / "IK" / f"{trial}_ik.mot").symlink_to(need(ROWS[0][2]))
        (d / "IK" / "walk1_grf.xml").symlink_to(need(ROWS[0][3]))
    trials = discover(tmp_path, motions="IK/*_ik.mot", measured="{trial}_grf.xml", options={"no_plots": True})
    assert [t.name for t in trials] == ["s1/IK/walk1_ik", "s1/IK/walk2_ik", "s2/IK/walk1_ik", "s2/IK/walk2_ik"]
    assert [bool(t.measured) for t in trials] == [True, False, True, False]
    assert all(dict(t.options) == {"no_plots": "true"} for t in trials)
    (tmp_path / "s1" / "other.osim").symlink_to(need(ROWS[0][1]))
    with pytest.raises(InputError, match="one model per subject"):
        discover(tmp_path, motions="IK/*_ik.mot")


def test_parquet_table_matches_csv(serial, manifest, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    out, res = serial
    again = run_batch(manifest, out, options={"no_plots": True}, parquet=True)  # all skipped: cheap
    assert again.counts()["skipped"] == 4
    table = pq.read_table(out / "trials.parquet").to_pylist()
    assert [r["name"] for r in table] == [r["name"] for r in again.rows]
    assert [r["right_vertical_rmse_N"] for r in table] == [r.get("right_vertical_rmse_N") for r in again.rows]


def test_dask_scheduler_address(tmp_path):
    distributed = pytest.importorskip("distributed")
    m = tmp_path / "m.csv"
    m.write_text(f"model,motion\n{need(ROWS[0][1])},{need(ROWS[0][2])}\n")
    ref = run_batch(m, tmp_path / "serial", options={"no_plots": True})
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, dashboard_address=None) as cluster:
        res = run_batch(m, tmp_path / "remote", scheduler=cluster.scheduler_address, options={"no_plots": True})
    assert res.rows == ref.rows and _files(tmp_path / "remote") == _files(tmp_path / "serial")
