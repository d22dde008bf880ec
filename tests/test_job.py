"""One trial job (cfmest.app.job, issue 22): every entry point runs the same job with the same options.

Must show 1: gait2354 subject01 walk1 (IK), with its measured loads and ``--exo examples/exo_example.toml``,
through ``cfmest estimate``, an OpenCap-style session folder built in tmp_path from the same files,
``cfmest batch`` serially, with ``-j 2`` and on a Dask LocalCluster (a manifest row for the model and
motion, another for the session folder), gives bit-identical forces (read back from every ``_cfm.mot``),
byte-identical tables and the same set of files; ``split`` and ``compare`` take the same estimate options
and compute the same kinematics. A ``.b3d`` trial (when the b3d extra is installed) gives the same files
through ``cfmest estimate`` and ``cfmest batch``, filtered like any motion.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import GAIT, need

from cfmest.osim.storage import LEDGER
from cfmest.app.cli import build_parser, main
from cfmest.app.job import DEFAULTS, EstimateOptions, TrialJob, compute_job
from cfmest.app.pipeline import StageTimes
from cfmest.errors import InputError
from cfmest.osim.storage import read_storage

ROOT = Path(__file__).resolve().parents[1]
EXO = ROOT / "examples" / "exo_example.toml"
MODEL, MOTION, LOADS = (f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_ik.mot",
                        f"{GAIT}/subject01_walk1_grf.xml")
STEM = "subject01_walk1_ik"
#: the files of one trial, --no-plots (docs/outputs.md)
FILES = {f"{STEM}{s}" for s in ("_cfm.mot", "_cfm.xml", "_id.sto", "_id_per_kg.sto", "_id_bwh.sto", "_states.csv",
                                "_summary.json", "_grf.csv",
                                "_events.csv")}


def _session(folder: Path) -> Path:
    """An OpenCap-layout session (cfmest.app.opencap.read_session) of the shared files, copied into tmp only."""
    (folder / "OpenSimData" / "Model").mkdir(parents=True)
    (folder / "OpenSimData" / "Kinematics").mkdir(parents=True)
    shutil.copy(need(MODEL), folder / "OpenSimData" / "Model" / Path(MODEL).name)
    shutil.copy(need(MOTION), folder / "OpenSimData" / "Kinematics" / Path(MOTION).name)
    return folder


def _trial_files(folder: Path) -> dict[str, bytes]:
    """Every file of a trial folder; a summary without what differs by run (its timings, the job's command and
    time) and by input path (the model's and motion's file names)."""
    got = {}
    for p in sorted(folder.iterdir()):
        if p.name in ("batch_record.json", LEDGER):  # the batch's record, and the folder's ledger of cfmest's files
            continue
        if p.name.endswith("_summary.json"):
            d = json.loads(p.read_text())
            assert set(d.pop("timings")) == set(StageTimes().to_dict())
            job = d.pop("job")
            assert job["options"]["exo"] == str(EXO) and job["options"]["plots"] is False
            assert job["time_utc"].endswith("Z") and job["cfmest"]
            d["job_options"] = job["options"]
            d["model"].pop("source")
            d.pop("motion")
            got[p.name] = json.dumps(d, sort_keys=True).encode()
        else:
            got[p.name] = p.read_bytes()
    return got


def _forces(folder: Path) -> np.ndarray:
    t = read_storage(folder / f"{STEM}_cfm.mot")
    return np.column_stack([t.time, t.data])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The trial through every entry point: ``{entry point: its trial folder}``."""
    tmp = tmp_path_factory.mktemp("job")
    model, motion, loads = (str(need(x)) for x in (MODEL, MOTION, LOADS))
    opts = ["--measured", loads, "--exo", str(EXO), "--no-plots"]
    folders = {}
    assert main(["-q", "estimate", model, motion, "-o", str(tmp / "estimate"), *opts]) == 0
    folders["estimate"] = tmp / "estimate"
    session = _session(tmp / "session")
    assert main(["-q", "estimate", str(session), "-o", str(tmp / "session_out"), *opts]) == 0
    folders["session"] = tmp / "session_out" / STEM
    manifest = tmp / "trials.csv"
    manifest.write_text("name,model,motion,measured,exo,no_plots\n"
                        f"walk,{model},{motion},{loads},{EXO},true\n"
                        f"sess,{session},{STEM},{loads},{EXO},true\n")
    batches = [("batch", []), ("batch_j2", ["-j", "2"])]
    try:
        import distributed  # noqa: F401

        batches.append(("batch_dask", ["-j", "2", "--local-cluster"]))
    except ImportError:
        pass
    for label, extra in batches:
        assert main(["-q", "batch", str(manifest), "-o", str(tmp / label), *extra]) == 0
        folders[label] = tmp / label / "walk"
        folders[label + "_session"] = tmp / label / "sess"
    return tmp, folders


def test_every_entry_point_gives_the_same_forces_and_files(runs):
    _, folders = runs
    assert "batch_j2" in folders
    ref_forces = _forces(folders["estimate"])
    ref_files = _trial_files(folders["estimate"])
    assert set(ref_files) == FILES
    for label, folder in folders.items():
        assert np.array_equal(_forces(folder), ref_forces), label  # bit for bit
        files = _trial_files(folder)
        assert set(files) == FILES, label
        for name in FILES:
            assert files[name] == ref_files[name], (label, name)


def test_exo_device_moments_are_written_by_every_entry_point(runs):
    _, folders = runs
    for label, folder in folders.items():
        t = read_storage(folder / f"{STEM}_id.sto")
        exo = [c for c in t.columns if c.startswith("exo_")]
        assert exo == ["exo_hip_r_moment", "exo_hip_l_moment"] or sorted(exo) == ["exo_hip_l_moment",
                                                                                   "exo_hip_r_moment"], label
        assert np.abs(t.data[:, [t.columns.index(c) for c in exo]]).max() > 1.0, label  # a real torque, N m


def test_summary_records_every_option_version_command_and_time(runs):
    _, folders = runs
    d = json.loads((folders["estimate"] / f"{STEM}_summary.json").read_text())
    job = d["job"]
    assert set(job["options"]) == set(EstimateOptions().to_dict())
    assert job["options"]["mode"] == DEFAULTS.mode == d["estimator"]["mode"]
    from datetime import datetime

    datetime.fromisoformat(job["time_utc"])  # ISO 8601
    assert job["measured"].endswith("subject01_walk1_grf.xml")
    b = json.loads((folders["batch"] / f"{STEM}_summary.json").read_text())["job"]
    assert b["command"][:2] == ["cfmest", "estimate"] and "--exo" in " ".join(b["command"])
    assert set(d["timings"]) == {f.name for f in StageTimes.__dataclass_fields__.values()}


def test_timings_csv_holds_the_stage_times(runs):
    from cfmest.app.batch import read_table

    tmp, _ = runs
    rows = read_table(tmp / "batch" / "timings.csv")
    assert len(rows) == 2
    for r in rows:
        for k in ("reading_s", "setup_s", "filtering_s", "estimation_s", "flags_s", "writing_s", "files_s"):
            assert float(r[k]) >= 0.0, k
        assert float(r["estimation_s"]) > 0 and float(r["frames_per_s"]) > 0
        assert float(r["seconds"]) >= float(r["estimation_s"]) + float(r["filtering_s"])


def test_split_and_compare_take_the_estimate_options(runs, tmp_path):
    """split and compare: the same mode (here the paper's, not the default), filter and kinematics as the job."""
    from cfmest.app.compare import run_comparison

    model, motion, loads = (str(need(x)) for x in (MODEL, MOTION, LOADS))
    assert main(["-q", "split", model, motion, "--combined", loads, "-o", str(tmp_path / "split"), "--no-plots",
                 "--mode", "paper", "--grid", "150"]) == 0
    d = json.loads((tmp_path / "split" / f"{STEM}_split_summary.json").read_text())
    assert d["estimator"]["mode"] == "paper" and d["estimator"]["grid_points"] == 150
    assert d["job"]["options"]["mode"] == "paper"
    ref = json.loads((runs[1]["estimate"] / f"{STEM}_summary.json").read_text())
    assert d["filter"] == ref["filter"]
    assert main(["-q", "compare", model, motion, "--measured", loads, "-o", str(tmp_path / "cmp"), "--no-plots",
                 "--mode", "paper", "--methods", "ddcs", "--modes", "kinematics", "--window", "0.6:1.2"]) == 0
    assert json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    # the same kinematics as the job's (the compare path's state, by the API)
    job = TrialJob(model, motion, str(tmp_path / "unused"), options=EstimateOptions(mode="paper", plots=False))
    res = compute_job(job)
    from cfmest.app.job import estimator_config, filter_spec, load_model

    m = load_model(model)
    table = read_storage(motion)
    cmp = run_comparison(m, table, loads, methods="ddcs", modes=("kinematics",),
                         spec=filter_spec(job.options, table), config=estimator_config(job.options, m))
    for k in ("q", "v", "a"):
        assert np.array_equal(getattr(cmp.state, k), getattr(res.run.state, k)), k


def test_parser_defaults_are_the_options_defaults():
    """One default per option: estimate's, split's and compare's parsers take EstimateOptions' defaults."""
    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "command").choices
    d = DEFAULTS.to_dict()
    for cmd in ("estimate", "split", "compare"):
        for a in sub[cmd]._actions:
            if a.dest in d and a.dest != "plots":
                assert a.default == d[a.dest], (cmd, a.dest)
        names = {a.dest for a in sub[cmd]._actions}
        assert {"mode", "continuity", "weights", "grid", "flight_force", "cutoff", "filter", "filter_order",
                "feet"} <= names, cmd
    assert {a.dest for a in sub["estimate"]._actions} >= set(d) - {"plots"} | {"no_plots"}


def test_an_option_that_does_not_apply_is_refused(tmp_path, capsys):
    model, motion = (str(need(x)) for x in (MODEL, MOTION))
    assert main(["estimate", model, motion, "-o", str(tmp_path / "o"), "--b3d-accelerations"]) == 2
    assert "--b3d-accelerations applies to .b3d files" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    with pytest.raises(InputError, match="--cutoff does not apply with --b3d-accelerations"):
        compute_job(TrialJob("subject.b3d", options=EstimateOptions(b3d_accelerations=True, cutoff=6.0)))


def test_in_memory_table_job_equals_the_file_job(tmp_path):
    """A job on a motion table in memory (the API) estimates what the job on its file does."""
    model, motion = (str(need(x)) for x in (MODEL, MOTION))
    a = compute_job(TrialJob(model, motion, str(tmp_path), options=EstimateOptions(plots=False)))
    b = compute_job(TrialJob(model, read_storage(motion), str(tmp_path), name=STEM,
                             options=EstimateOptions(plots=False)))
    assert np.array_equal(a.run.estimate.force, b.run.estimate.force)
    assert a.run.stem == b.run.stem == STEM


# ---------------------------------------------------------------------- .b3d (the b3d extra)
B3D = "addbiomechanics-b3d/results.b3d"


def test_b3d_trial_same_files_through_estimate_and_batch(tmp_path):
    pytest.importorskip("nimblephysics", reason="the b3d extra (nimblephysics) is not installed")
    path = need(B3D)
    trial = "walking1_segment_0"
    assert main(["-q", "estimate", str(path), "--trial", trial, "-o", str(tmp_path / "est"), "--no-plots"]) == 0
    folder = tmp_path / "est" / trial
    files = {p.name for p in folder.iterdir()} - {LEDGER}
    assert files == {f"{trial}{s}" for s in ("_cfm.mot", "_cfm.xml", "_id.sto", "_id_per_kg.sto", "_id_bwh.sto",
                                             "_states.csv", "_summary.json",
                                             "_grf.csv", "_events.csv")}
    d = json.loads((folder / f"{trial}_summary.json").read_text())
    assert d["filter"]["cutoff_hz"] == 6.0  # filtered like any motion
    assert d["validation_raw"]["n_frames"] >= 129
    root = tmp_path / "data"
    root.mkdir()
    (root / "subject.b3d").symlink_to(path)  # discover() over a folder of .b3d files (a link, no copy)
    assert main(["-q", "batch", str(root), "--models", "*.b3d", "-o", str(tmp_path / "batch"), "--no-plots"]) == 0
    got = tmp_path / "batch" / "subject" / trial
    for name in files:
        a, b = (folder / name).read_bytes(), (got / name).read_bytes()
        if name.endswith("_summary.json"):
            a, b = (json.loads(x) for x in (a, b))
            for x in (a, b):
                x.pop("timings"), x.pop("job")
        assert a == b, name
    # the file's own accelerations on request: other kinematics, recorded
    assert main(["-q", "estimate", str(path), "--trial", trial, "-o", str(tmp_path / "acc"), "--no-plots",
                 "--b3d-accelerations", "--cutoff", "0"]) == 0
    e = json.loads((tmp_path / "acc" / trial / f"{trial}_summary.json").read_text())
    assert e["job"]["options"]["b3d_accelerations"] is True
    assert not np.array_equal(read_storage(folder / f"{trial}_cfm.mot").data,
                              read_storage(tmp_path / "acc" / trial / f"{trial}_cfm.mot").data)


def test_b3d_cutoff_changes_the_result(tmp_path):
    """--cutoff reaches a .b3d trial (it used to be ignored)."""
    pytest.importorskip("nimblephysics", reason="the b3d extra (nimblephysics) is not installed")
    path = need(B3D)
    trial = "walking2_segment_0"
    out = {}
    for cut in ("6", "3"):
        assert main(["-q", "estimate", str(path), "--trial", trial, "-o", str(tmp_path / cut), "--no-plots",
                     "--cutoff", cut]) == 0
        out[cut] = read_storage(tmp_path / cut / trial / f"{trial}_cfm.mot").data
        s = json.loads((tmp_path / cut / trial / f"{trial}_summary.json").read_text())
        assert s["filter"]["cutoff_hz"] == float(cut)
    assert not np.array_equal(out["6"], out["3"])


def test_batch_inputs_session_folders_by_manifest_and_discover(tmp_path):
    """A session folder as a manifest row (every trial, or the one named) and found by discover()."""
    from cfmest.app.batch import discover, read_manifest

    s = _session(tmp_path / "data" / "s01")
    shutil.copy(need(MOTION), s / "OpenSimData" / "Kinematics" / "walk2.mot")
    m = tmp_path / "m.csv"
    m.write_text(f"model,motion,name\n{s},,s01\n{s},walk2,only\n")
    trials = read_manifest(m)
    assert [t.name for t in trials] == ["s01/subject01_walk1_ik", "s01/walk2", "only"]
    assert all(t.model == str(s / "OpenSimData" / "Model" / Path(MODEL).name) for t in trials)
    assert trials[2].motion == str(s / "OpenSimData" / "Kinematics" / "walk2.mot")
    found = discover(tmp_path / "data", models="*")
    assert [t.name for t in found] == ["s01/subject01_walk1_ik", "s01/walk2"]
    m.write_text(f"model,motion,measured\n{s},,{need(LOADS)}\n")
    with pytest.raises(InputError, match="compares one trial"):
        read_manifest(m)
    m.write_text(f"model,motion\n{s},nope\n")
    with pytest.raises(InputError, match="no such trial"):
        read_manifest(m)


def test_a_non_default_option_reaches_the_trial_through_estimate_and_batch(tmp_path):
    """--continuity causal (mode contact): the same forces through estimate and a batch column, not phase's."""
    model, motion = (str(need(x)) for x in (MODEL, MOTION))
    assert main(["-q", "estimate", model, motion, "-o", str(tmp_path / "e"), "--no-plots",
                 "--continuity", "causal"]) == 0
    m = tmp_path / "m.csv"
    m.write_text(f"model,motion,name,continuity\n{model},{motion},walk,causal\n")
    assert main(["-q", "batch", str(m), "-o", str(tmp_path / "b"), "--no-plots"]) == 0
    causal = _forces(tmp_path / "e")
    assert np.array_equal(_forces(tmp_path / "b" / "walk"), causal)
    d = json.loads((tmp_path / "b" / "walk" / f"{STEM}_summary.json").read_text())
    assert d["estimator"]["continuity"]["kind"] == "causal" == d["job"]["options"]["continuity"]
    assert main(["-q", "estimate", model, motion, "-o", str(tmp_path / "p"), "--no-plots"]) == 0
    phase = _forces(tmp_path / "p")
    assert phase.shape == causal.shape and not np.array_equal(phase, causal)
