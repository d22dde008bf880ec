"""The product: cfmest estimate / calibrate / demo, OpenSim-ready outputs, and bad input on the CLI."""
from __future__ import annotations

import numpy as np
import pytest

from cfmest.method.calibrate import calibrate
from cfmest.app.cli import main
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.osim.loads import read_external_loads
from cfmest.osim.storage import read_storage
from cfmest.motion.kinematics import FilterSpec
from cfmest.motion.motion import motion_kinematics
from cfmest.app.pipeline import measured_at_frames
from cfmest.method.support import Support
from cfmest.method.weights import factors_to_weights
from conftest import GAIT, need
from opensim_ref import inverse_dynamics, requires_opensim

RRA = f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"
STEM = "subject01_walk1_RRA_full_Kinematics_q"

COLUMNS = ["time"] + [f"{p}{s}{ax}" for s in "rl" for p, ax in
                      [("ground_force_", "_vx"), ("ground_force_", "_vy"), ("ground_force_", "_vz"),
                       ("ground_force_", "_px"), ("ground_force_", "_py"), ("ground_force_", "_pz"),
                       ("ground_torque_", "_x"), ("ground_torque_", "_y"), ("ground_torque_", "_z")]]


@pytest.fixture(scope="module")
def estimated(tmp_path_factory):
    out = tmp_path_factory.mktemp("est")
    rc = main(["--quiet", "estimate", str(need(f"{GAIT}/subject01_simbody_adjusted.osim")), str(need(RRA)),
               "-o", str(out), "--cutoff", "0", "--measured", str(need(f"{GAIT}/subject01_walk1_grf.xml"))])
    assert rc == 0
    return out


def test_outputs_written(estimated):
    names = sorted(p.name for p in estimated.iterdir() if p.name != ".cfmest-files.json")  # the ledger: outputs.md
    assert names == sorted(f"{STEM}{s}" for s in ("_cfm.mot", "_cfm.xml", "_id.sto", "_id_per_kg.sto", "_id_bwh.sto",
                                                  "_states.csv", "_grf.csv",
                                                  "_events.csv", "_summary.json", "_cfm.png", "_energy.png",
                                                  "_stance.png", "_cop.png", "_moments.png"))
    mot = (estimated / f"{STEM}_cfm.mot").read_text().splitlines()
    assert mot[1:5] == ["version=1", f"nRows={len(mot) - 7}", f"nColumns={len(COLUMNS)}", "inDegrees=no"]
    t = read_storage(estimated / f"{STEM}_cfm.mot")
    assert ["time", *t.columns] == COLUMNS
    # a foot in the air: zero force and torque, CoP held (finite)
    fy = t.column("ground_force_l_vy")
    air = fy == 0
    assert air.sum() > 100
    assert np.all(t.column("ground_torque_l_y")[air] == 0) and np.all(np.isfinite(t.column("ground_force_l_px")))
    # free moment about the vertical only
    assert np.all(t.column("ground_torque_r_x") == 0) and np.all(t.column("ground_torque_r_z") == 0)
    loads = read_external_loads(estimated / f"{STEM}_cfm.xml")
    assert {f.applied_to_body for f in loads.forces} == {"calcn_r", "calcn_l"}
    states = (estimated / f"{STEM}_states.csv").read_text().splitlines()
    assert states[0].startswith("time,state,a,k,energy") and len(states) == len(t.time) + 1
    import json

    summ = json.loads((estimated / f"{STEM}_summary.json").read_text())
    assert summ["frames"] == len(t.time) and "validation_raw" in summ and summ["support_frames"]["double"] > 100


@requires_opensim
def test_opensim_inverse_dynamics_consumes_our_loads(estimated, tmp_path):
    """Must show: OpenSim's InverseDynamicsTool fed <stem>_cfm.xml gives our <stem>_id.sto within 1 % of range."""
    ref = inverse_dynamics(need(f"{GAIT}/subject01_simbody_adjusted.osim"), need(RRA),
                           estimated / f"{STEM}_cfm.xml", lowpass_hz=None, t1=1.575, out_dir=tmp_path)
    theirs = read_storage(ref)
    ours = read_storage(estimated / f"{STEM}_id.sto")
    inner = (ours.time > ours.time[0] + 0.02) & (ours.time < ours.time[-1] - 0.02)  # spline end effects
    worst = 0.0
    for side in "rl":
        for c in ("hip_flexion", "hip_adduction", "knee_angle", "ankle_angle"):
            col = f"{c}_{side}_moment"
            b = np.interp(ours.time, theirs.time, theirs.column(col))
            a = ours.column(col)
            pct = 100 * np.sqrt(np.mean((a - b)[inner] ** 2)) / np.ptp(b[inner])
            worst = max(worst, pct)
    assert worst <= 1.0, worst


@pytest.mark.parametrize("refine", [False, True])
def test_calibration_trick_equals_rerunning_the_estimator(gait_adjusted, refine):
    """Calibration's loads per weight set (the kernel's search on a weight-independent grid table) are
    the estimator's, re-run with those weights: without and with the refinement rounds."""
    m = gait_adjusted
    state = motion_kinematics(m, need(RRA), FilterSpec(None))
    mf, _ = measured_at_frames(m, need(f"{GAIT}/subject01_walk1_grf.xml"), state.time)
    frames = np.zeros(len(state.time), bool)
    frames[190:260:7] = True
    frames[1240 - 420:1400 - 420:9] = True
    cfg = EstimatorConfig(mode="paper", refine=refine, joint_moments=False)
    est = Estimator(m, cfg)
    q1, q2 = np.array([0.5, 2.1, 4.0]), np.array([0.1, 1.0, 3.0])
    cal = calibrate(est, state, mf, frames, q1=q1, q2=q2)
    assert cal.frames > 10
    for a, x1 in enumerate(q1):
        for b, x2 in enumerate(q2):
            e = Estimator(m, EstimatorConfig(mode="paper", weights=factors_to_weights(m.coordinates, 1.0, x1, x2), refine=refine,
                                             joint_moments=False))
            sq, n = 0.0, 0
            for i in np.flatnonzero(frames):
                r = e.step(state.q[i], state.v[i], state.a[i], state.c[i])
                if r.state != Support.DOUBLE:
                    continue
                sq += ((r.force[0] - mf["left"][i]) ** 2).sum() + ((r.force[1] - mf["right"][i]) ** 2).sum()
                n += 1
            assert n == cal.frames
            assert cal.rmse[a, b] == pytest.approx(np.sqrt(sq / (6 * n)), rel=1e-9)


def test_calibrate_cli_full_grid(tmp_path, capsys):
    rc = main(["calibrate", str(need(f"{GAIT}/subject01_simbody_adjusted.osim")), str(need(RRA)),
               "--measured", str(need(f"{GAIT}/subject01_walk1_grf.xml")), "--cutoff", "0", "--train", "0:1.0",
               "-o", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "2500 weight sets" in out and "out of sample" in out
    import json

    res = json.loads((tmp_path / f"{STEM}_calibration.json").read_text())
    assert 0 < res["factors"]["q1"] <= 5 and 0 < res["factors"]["q2"] <= 5
    assert res["out_of_sample"]["frames"] > 100
    # the file is accepted back as --weights
    rc = main(["--quiet", "estimate", str(need(f"{GAIT}/subject01_simbody_adjusted.osim")), str(need(RRA)),
               "-o", str(tmp_path / "w"), "--cutoff", "0", "--no-plots", "--weights",
               str(tmp_path / f"{STEM}_calibration.json")])
    assert rc == 0


def test_demo_prints_table_beside_paper(tmp_path, capsys):
    for name in ("subject01_simbody_adjusted.osim", "subject01_walk1_RRA_full_Kinematics_q.sto",
                 "subject01_walk1_grf.xml", "subject01_walk1_grf.mot"):
        need(f"{GAIT}/{name}")  # skip, saying where data is looked for, when it is unavailable
    assert main(["demo", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "14.96 ± 28.17" in out and "vertical" in out and "left" in out


# ---------------------------------------------------------------- bad input
def _bad_cases(tmp_path):
    model = str(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    motion = str(need(RRA))
    empty = tmp_path / "empty.mot"
    empty.write_text("")
    notxml = tmp_path / "m.urdf"
    notxml.write_text("this is not xml")
    trunc = tmp_path / "trunc.mot"
    trunc.write_text("x\nversion=1\ninDegrees=no\nendheader\ntime\tpelvis_tx\n0.0\t1.0\n0.01\n")
    nocols = tmp_path / "nocols.mot"
    nocols.write_text("x\nversion=1\ninDegrees=no\nendheader\ntime\tfoo\n" + "".join(f"{i/100}\t0\n" for i in range(50)))
    degrees = tmp_path / "deg.mot"
    degrees.write_text("x\nversion=1\ninDegrees=no\nendheader\ntime\tknee_angle_r\n" +
                       "".join(f"{i/100}\t{-60 + i}\n" for i in range(50)))
    return [
        (["estimate", model, str(tmp_path / "missing.mot"), "-o"], "missing.mot"),
        (["estimate", model, str(empty), "-o"], "empty.mot"),
        (["estimate", str(notxml), motion, "-o"], "m.urdf"),
        (["estimate", model, str(trunc), "-o"], "trunc.mot"),
        (["estimate", model, str(nocols), "-o"], "nocols.mot"),
        (["estimate", model, str(degrees), "-o"], "deg.mot"),
        (["estimate", model, motion, "--measured", str(empty), "-o"], "empty.mot"),
    ]


def test_bad_input_one_line_no_traceback_no_output(tmp_path, capsys):
    for argv, name in _bad_cases(tmp_path):
        out = tmp_path / f"out_{name}"
        rc = main(argv + [str(out), "--no-plots"])
        err = capsys.readouterr().err.strip().splitlines()
        errors = [l for l in err if "error" in l]
        assert rc == 2, argv
        assert len(errors) == 1 and name in errors[0] and "Traceback" not in "\n".join(err), err
        assert not out.exists() or not any(out.iterdir()), f"partial output for {name}"


def test_cli_split_and_exo(tmp_path):
    """`cfmest split` balances the measured total exactly; `--exo` adds the device's mass to the dynamics."""
    import json
    from pathlib import Path

    model = str(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    loads = str(need(f"{GAIT}/subject01_walk1_grf.xml"))
    assert main(["--quiet", "split", model, str(need(RRA)), "--combined", loads, "-o", str(tmp_path / "s"),
                 "--cutoff", "0", "--no-plots"]) == 0
    est = read_storage(tmp_path / "s" / f"{STEM}_split_cfm.mot")
    mf, _ = measured_at_frames(__import__("cfmest.model.model", fromlist=["Model"]).Model.from_osim(model), loads, est.time)
    total = est.vec3("ground_force_r_v", ("x", "y", "z")) + est.vec3("ground_force_l_v", ("x", "y", "z"))
    np.testing.assert_allclose(total, mf["left"] + mf["right"], atol=1e-6)
    spec = Path(__file__).parents[1] / "examples" / "exo_example.toml"
    out = tmp_path / "e"
    assert main(["--quiet", "estimate", model, str(need(f"{GAIT}/subject01_walk1_ik.mot")), "-o", str(out),
                 "--no-plots", "--exo", str(spec)]) == 0
    summary = json.loads((out / "subject01_walk1_ik_summary.json").read_text())
    from cfmest.model.exo import load_exo_spec

    m_exo = sum(link.mass for link in load_exo_spec(spec).links)
    assert summary["model"]["mass_kg"] == pytest.approx(72.6 + m_exo, rel=1e-12)


def test_moments_beside_inverse_dynamics_use_cfmest_id(estimated, tmp_path):
    """The moments figure's measured-load curves are ``cfmest id`` with those loads on the same kinematics: one
    implementation (inverse_dynamics.measured_body_loads), checked here against the command's own file."""
    from cfmest.app.inverse_dynamics import coordinate_forces_with_loads, measured_body_loads
    from cfmest.model.model import Model
    from cfmest.motion.kinematics import FilterSpec
    from cfmest.motion.motion import motion_kinematics
    from cfmest.osim.storage import read_storage

    model = Model.from_osim(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    loads = need(f"{GAIT}/subject01_walk1_grf.xml")
    assert main(["-q", "id", str(need(f"{GAIT}/subject01_simbody_adjusted.osim")), str(need(RRA)), "--loads",
                 str(loads), "-o", str(tmp_path), "--cutoff", "0"]) == 0
    ref = read_storage(next(tmp_path.glob("*_inverse_dynamics.sto")))
    state = motion_kinematics(model, need(RRA), FilterSpec(None))
    tau = coordinate_forces_with_loads(model, state, measured_body_loads(model, loads, state.time))
    k = list(model.output_coordinates).index("knee_angle_r")
    np.testing.assert_allclose(tau[:, k], ref.column("knee_angle_r_moment"), rtol=0, atol=1e-6)
    assert (estimated / f"{STEM}_moments.png").stat().st_size > 10_000
