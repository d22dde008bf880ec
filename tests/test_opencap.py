"""OpenCap session folders as input (cfmest.app.opencap, ``cfmest estimate SESSION -o OUT``) and the tutorial
(docs/tutorial.md), whose Python code is run here on a session folder built in tmp_path from the public
gait2354 subject01 files (copied into tmp only)."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import GAIT, need

from cfmest.app.cli import main

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"


def _session(folder: Path, trials=("walk1",), models=("subject_scaled.osim",), strip_markers=False) -> Path:
    """An OpenCap-layout folder: OpenSimData/Model/<models>, OpenSimData/Kinematics/<trial>.mot (walk1's IK)."""
    model_dir = folder / "OpenSimData" / "Model"
    kin_dir = folder / "OpenSimData" / "Kinematics"
    model_dir.mkdir(parents=True)
    kin_dir.mkdir(parents=True)
    text = need(f"{GAIT}/subject01_simbody.osim").read_text()
    if strip_markers:
        text, n = re.subn(r"<MarkerSet\b.*?</MarkerSet>", "", text, flags=re.S)
        assert n == 1
    for name in models:
        (model_dir / name).write_text(text)
    for t in trials:
        shutil.copy(need(f"{GAIT}/subject01_walk1_ik.mot"), kin_dir / f"{t}.mot")
    return folder


def _rows(motion: Path) -> int:
    """The frames of a motion, counted from its text (independent of cfmest's reader)."""
    lines = motion.read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    return sum(1 for ln in lines[end + 2:] if ln.strip())


OUTPUTS = ("_cfm.mot", "_cfm.xml", "_id.sto", "_states.csv", "_summary.json", "_cfm.png", "_energy.png")


def test_every_trial_of_a_session_is_estimated_in_its_own_folder(tmp_path, capsys):
    """Two trials → OUT/walk1/ and OUT/walk2/, each with every file of cfmest estimate and the motion's frames;
    walk1's forces are those of ``cfmest estimate MODEL MOTION`` (the same pipeline, no difference in the bytes)."""
    s = _session(tmp_path / "sess", trials=("walk1", "walk2"))
    out = tmp_path / "out"
    assert main(["estimate", str(s), "-o", str(out), "-q"]) == 0
    n = _rows(s / "OpenSimData" / "Kinematics" / "walk1.mot")
    for t in ("walk1", "walk2"):
        for suffix in OUTPUTS:
            assert (out / t / f"{t}{suffix}").is_file(), (t, suffix)
        summary = json.loads((out / t / f"{t}_summary.json").read_text())
        assert summary["frames"] == n
        assert sum(summary["support_frames"].values()) == n
    assert sorted(p.name for p in out.iterdir()) == ["walk1", "walk2"]
    err = capsys.readouterr().err
    assert "feet from the body geometry" not in err  # gait2354's feet carry Heel / Toe.Lat / Toe.Med markers

    direct = tmp_path / "direct"
    assert main(["estimate", str(s / "OpenSimData" / "Model" / "subject_scaled.osim"),
                 str(s / "OpenSimData" / "Kinematics" / "walk1.mot"), "-o", str(direct), "-q", "--no-plots"]) == 0
    for suffix in ("_cfm.mot", "_id.sto", "_states.csv"):
        assert (direct / f"walk1{suffix}").read_bytes() == (out / "walk1" / f"walk1{suffix}").read_bytes(), suffix


def test_trial_option_picks_one_trial_and_an_unknown_one_lists_them(tmp_path, capsys):
    s = _session(tmp_path / "sess", trials=("walk1", "walk2"))
    out = tmp_path / "out"
    assert main(["estimate", str(s / "OpenSimData"), "-o", str(out), "--trial", "walk2", "-q", "--no-plots"]) == 0
    assert [p.name for p in out.iterdir()] == ["walk2"]
    capsys.readouterr()
    assert main(["estimate", str(s), "-o", str(tmp_path / "o2"), "--trial", "run3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run3" in err[0] and "walk1, walk2" in err[0], err
    assert not (tmp_path / "o2").exists()


@pytest.mark.parametrize("models, what", [((), "no .osim model"),
                                          (("a_scaled.osim", "b_scaled.osim"), "2 .osim models")])
def test_a_session_without_exactly_one_model_is_refused_in_one_line(tmp_path, capsys, models, what):
    s = _session(tmp_path / "sess", models=models)
    (s / "OpenSimData" / "Model" / "notes.txt").write_text("x")
    assert main(["estimate", str(s), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cfmest: error: "), err
    assert what in err[0] and str(s / "OpenSimData" / "Model") in err[0], err[0]
    for name in (*models, "notes.txt"):  # what was found is listed
        assert name in err[0]
    assert "Traceback" not in err[0] and not (tmp_path / "out").exists()


def test_a_folder_that_is_not_a_session_and_a_bad_trial_leave_no_output(tmp_path, capsys):
    """A folder without OpenSimData/ is refused naming what it holds; a bad second motion is found before the first
    trial is estimated, so nothing is written."""
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "walk.mot").write_text("x")
    assert main(["estimate", str(plain), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an OpenCap session folder" in err[0] and "walk.mot" in err[0], err

    s = _session(tmp_path / "sess", trials=("walk1",))
    bad = s / "OpenSimData" / "Kinematics" / "walk2.mot"
    bad.write_text("Coordinates\nendheader\ntime\tpelvis_tilt\n0.0\tnot-a-number\n")
    assert main(["estimate", str(s), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "walk2.mot" in err[0], err
    assert not (tmp_path / "out").exists()


def test_a_model_without_foot_markers_warns_where_the_feet_came_from(tmp_path, capsys):
    s = _session(tmp_path / "sess", strip_markers=True)
    out = tmp_path / "out"
    assert main(["estimate", str(s), "-o", str(out), "--no-plots"]) == 0  # not -q: it prints no warning
    warn = [ln for ln in capsys.readouterr().err.splitlines() if "feet from the body geometry" in ln]
    assert len(warn) == 1 and "calcn_l, calcn_r" in warn[0] and "subject_scaled.osim" in warn[0], warn
    assert warn[0].startswith("cfmest: warning: ")
    assert json.loads((out / "walk1" / "walk1_summary.json").read_text())["frames"] == _rows(
        s / "OpenSimData" / "Kinematics" / "walk1.mot")


def test_opencap_foot_marker_names_have_their_roles():
    """OpenCap's augmented markers (r_calc_study, r_5meta_study, r_toe_study; L_... on the left) and the video
    keypoints (RHeel, RSmallToe, RBigToe) give the heel, fifth metatarsal and toe roles, and so a foot geometry."""
    from cfmest.model.feet import geometry_from_markers, marker_roles

    heel, meta5, toe = np.array([-0.01, 0.01, 0.0]), np.array([0.18, 0.0, 0.04]), np.array([0.19, 0.0, -0.01])
    for side, s in (("right", "r"), ("left", "L")):
        markers = {f"{s}_calc_study": heel, f"{s}_5meta_study": meta5, f"{s}_toe_study": toe,
                   f"{s}_ankle_study": np.array([0.05, 0.06, 0.02])}
        roles = marker_roles(markers, side)
        assert roles.keys() == {"heel", "lateral", "toe"}
        assert np.array_equal(roles["heel"], heel) and np.array_equal(roles["lateral"], meta5)
        assert np.array_equal(roles["toe"], toe)
        g = geometry_from_markers("calcn", side, markers)
        assert g is not None and np.allclose(g.toe, 0.5 * (meta5 + toe))
        assert marker_roles({f"{s}_calc_study_offsetRemoved": heel}, side).keys() == {"heel"}
    roles = marker_roles({"RHeel": heel, "RSmallToe": meta5, "RBigToe": toe}, "right")
    assert roles.keys() == {"heel", "lateral", "medial"} and np.array_equal(roles["medial"], toe)


def _tutorial_code() -> list[str]:
    return re.findall(r"```python\n(.*?)```", TUTORIAL.read_text(), flags=re.S)


def test_the_tutorial_runs_on_a_session(tmp_path, monkeypatch, capsys):
    """docs/tutorial.md's Python code, with ``SESSION`` set to a tmp session, writes its figure; its per-foot
    vertical forces are those that ``cfmest estimate SESSION`` writes (the tutorial says: the same as the CLI)."""
    from cfmest import read_storage

    blocks = _tutorial_code()
    assert blocks, "the tutorial has no python code block"
    s = _session(tmp_path / "sess")
    code = "\n".join(blocks)
    code, n = re.subn(r"^SESSION = .*$", f"SESSION = Path({str(s)!r})", code, count=1, flags=re.M)
    assert n == 1, "the tutorial's code sets no SESSION"
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, str(TUTORIAL), "exec"), ns)
    assert (tmp_path / "walk1_vertical.png").stat().st_size > 1000
    assert len(ns["estimate"]) == _rows(s / "OpenSimData" / "Kinematics" / "walk1.mot")

    out = tmp_path / "out"
    assert main(["estimate", str(s), "-o", str(out), "-q", "--no-plots"]) == 0
    cfm = read_storage(out / "walk1" / "walk1_cfm.mot")
    est, up = ns["estimate"], ns["model"].up
    assert np.allclose(up, [0, 1, 0])
    for side, c in (("left", "l"), ("right", "r")):
        vertical = est.foot(side)[0] @ up
        assert np.allclose(cfm.column(f"ground_force_{c}_vy"), vertical, rtol=0, atol=1e-4), side
    assert max(np.max(est.foot(sd)[0] @ up) for sd in ("left", "right")) > 0.5 * ns["model"].total_mass * 9.81


@pytest.mark.parametrize("name, side", [
    ("calcn_r", "right"), ("toes_l", "left"), ("R.Heel", "right"), ("L_Toe", "left"), ("rHeel", "right"),
    ("RHeel", "right"), ("LFoot", "left"), ("RHEE", "right"), ("LHEE", "left"), ("RCAL", "right"),
    ("LTOE", "left"), ("LMT5", "left"), ("RANK", "right"), ("RightFoot", "right"), ("left_foot", "left"),
    ("LUMBAR", None), ("ROOT", None), ("RADIUS", None), ("Lumbar", None), ("ribs", None), ("Rajagopal", None),
    ("pelvis", None), ("LOWERBACK", None),
])
def test_side_of_names(name, side):
    """A body's or marker's side from its name: suffixes, separators, CamelCase and Plug-in-Gait capitals
    before a foot role; names that merely start with R or L name no side."""
    from cfmest.model.feet import side_of

    assert side_of(name) == side
