"""Measured loads checked against the motion (issue 20, Must show 2): mixed-up loads refused with their reason,
the root residual reported, a few misfitting frames flagged rather than refused (cfmest.app.plate_fit)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import GAIT, need
from mixed_loads import make

from cfmest.app.cli import main
from cfmest.app.inverse_dynamics import (
    inverse_dynamics_report,
    measured_residual,
    root_residual,
)
from cfmest.app.plate_fit import check_direction, fit_distances
from cfmest.errors import InputError
from cfmest.method.dynamics import inverse_dynamics
from cfmest.model.model import Model
from cfmest.motion.kinematics import FilterSpec
from cfmest.motion.motion import motion_kinematics
from cfmest.osim.loads import read_measured_loads
from cfmest.osim.storage import Table, read_storage, write_storage

MODEL = f"{GAIT}/subject01_simbody.osim"
IK = f"{GAIT}/subject01_walk1_ik.mot"
XML = f"{GAIT}/subject01_walk1_grf.xml"
GRF = f"{GAIT}/subject01_walk1_grf.mot"

#: the reason each mixed-up file is refused with
REASONS = {
    "swapped": ("left and right swapped", "under the other foot"),
    "millimetres": ("in millimetres",),
    "z_up": ("point mostly along +z", "not up the model's +y axis"),
    "none": ("the loads carry nothing",),
    "elsewhere": ("do not match the feet of the motion",),
}


def _cli(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _errors(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("cfmest: error:")]


@pytest.fixture(scope="module")
def walk():
    model = Model.load(need(MODEL))
    state = motion_kinematics(model, read_storage(need(IK)), FilterSpec(6.0))
    return model, state


@pytest.mark.parametrize("kind", list(REASONS))
def test_mixed_up_loads_refused_by_id(kind, tmp_path, capsys):
    """Each mixed-up file (made from walk1's own loads) is refused by ``cfmest id`` in one line naming the file
    and the reason; nothing is written."""
    bad = make(need(XML), tmp_path / "loads", kind)
    out = tmp_path / "out"
    rc, stdout, err = _cli(["id", need(MODEL), need(IK), "--loads", bad, "-o", out], capsys)
    assert rc == 2, err
    lines = _errors(err)
    assert len(lines) == 1 and str(bad) in lines[0], err
    for words in REASONS[kind]:
        assert words in lines[0], lines[0]
    assert "Traceback" not in err and stdout == "" and not out.exists()


@pytest.mark.parametrize("kind", ["swapped", "millimetres", "z_up"])
def test_mixed_up_loads_refused_by_estimate(kind, tmp_path, capsys):
    """``estimate --measured`` refuses them too (it reported r = -0.96 and a 540 m CoP error before)."""
    bad = make(need(XML), tmp_path / "loads", kind)
    out = tmp_path / "out"
    rc, _, err = _cli(["-q", "estimate", need(MODEL), need(IK), "--measured", bad, "-o", out, "--no-plots"], capsys)
    assert rc == 2, err
    lines = _errors(err)
    assert len(lines) == 1 and str(bad) in lines[0] and REASONS[kind][0] in lines[0], err
    assert not out.exists()


def test_residual_with_and_without_loads(tmp_path, capsys):
    """walk1 with its measured loads: a small root residual, against about one body weight without loads (and a
    warning saying so); both in the json and the printed line."""
    ok, none = tmp_path / "ok", tmp_path / "none"
    rc, out, err = _cli(["id", need(MODEL), need(IK), "--loads", need(XML), "-o", ok], capsys)
    assert rc == 0 and "warning" not in err, err
    assert "pelvis residual: force mean" in out
    with_loads = json.loads((ok / "subject01_walk1_ik_inverse_dynamics.json").read_text())["residual"]
    rc, out_none, err = _cli(["id", need(MODEL), need(IK), "-o", none], capsys)
    assert rc == 0 and "no loads" in err and "whole ground reaction" in err, err
    without = json.loads((none / "subject01_walk1_ik_inverse_dynamics.json").read_text())["residual"]
    assert 0.95 < without["force_mean_bw"] < 1.1  # the whole weight, and the accelerations
    assert with_loads["force_mean_bw"] < 0.1 < without["force_mean_bw"] / 5
    assert with_loads["moment_mean_Nm"] < without["moment_mean_Nm"]
    assert f"{with_loads['force_mean_N']:.1f} N" in out and f"{without['force_mean_N']:.1f} N" in out_none


def test_residual_is_the_unbalanced_wrench(walk):
    """For a six-DoF root the residual force is ``m (c̈ − g)`` minus the measured forces, and its moment about
    the pelvis origin the rate of angular momentum minus gravity's and the loads' moments (Newton-Euler about a
    fixed point), frame by frame; putting every load on the pelvis gives the same residual."""
    model, state = walk
    loads = read_measured_loads(need(XML))
    report = inverse_dynamics_report(model, read_storage(need(IK)), loads, FilterSpec(6.0))
    res = report.residual
    pm, d = model.model, model.model.createData()
    m = model.total_mass
    g = pm.gravity.linear
    from cfmest.app.inverse_dynamics import measured_body_loads

    body = measured_body_loads(model, loads, state.time)
    pelvis = pm.frames[pm.getFrameId("pelvis")].parentJoint
    for i in range(0, len(state.time), 7):
        q, v, a = state.q[i], state.v[i], state.a[i]
        pin.centerOfMass(pm, d, q, v, a)
        F = sum(f[i] for f, _, _ in body.values())
        want = m * (d.acom[0] - g) - F
        assert np.allclose(res.force[i], want, atol=1e-6 * m * 9.81), (i, res.force[i], want)
        pin.computeCentroidalMomentumTimeVariation(pm, d, q, v, a)
        o = d.oMi[pelvis].translation.copy()  # the placements of the call above
        c = d.com[0]
        dh = d.dhg.angular + np.cross(c - o, d.dhg.linear)  # about the pelvis origin
        M = sum(np.cross(p[i] - o, f[i]) + t[i] for f, p, t in body.values())
        want_m = dh - np.cross(c - o, m * g) - M
        assert np.allclose(res.moment[i], want_m, atol=1e-6 * m * 9.81), (i, res.moment[i], want_m)
    same = measured_residual(model, state, loads)
    assert np.allclose(same.force, res.force, atol=1e-6) and np.allclose(same.moment, res.moment, atol=1e-6)
    # and without loads: the whole gravito-inertial wrench
    bare = root_residual(model, state.q, inverse_dynamics(model, state.q, state.v, state.a, {}), state.time)
    assert abs(np.mean(bare.force[:, 1]) / (m * 9.80665) - 1) < 0.1


def _shift_cop(table: Table, prefix: str, t0: float, t1: float, dz: float) -> Table:
    data = np.array(table.data, float)
    j = table.columns.index(f"{prefix}pz")
    on = (table.time >= t0) & (table.time <= t1)
    data[on, j] += dz
    return Table(time=table.time, columns=table.columns, data=data, name=table.name, in_degrees=False)


def test_short_misfitting_stance_flagged_not_refused(tmp_path, capsys):
    """One 0.1 s stretch of a plate 0.3 m beside its foot (beyond half a sole length): ``estimate --measured``
    writes everything, names the frames in one warning, and leaves them out of that foot's comparison."""
    table = read_storage(need(GRF))
    folder = tmp_path / "loads"
    folder.mkdir()
    write_storage(folder / "walk1_grf.mot", _shift_cop(table, "ground_force_", 0.90, 1.00, 0.3))
    xml = folder / "walk1_grf.xml"
    xml.write_text(need(XML).read_text().replace("subject01_walk1_grf.mot", "walk1_grf.mot"))
    out = tmp_path / "out"
    rc, _, err = _cli(["estimate", need(MODEL), need(IK), "--measured", xml, "-o", out, "--no-plots"], capsys)
    assert rc == 0, err
    warns = [line for line in err.splitlines() if "not under its foot" in line]
    assert len(warns) == 1 and str(xml) in warns[0] and "'right' 0.9" in warns[0] and "left out" in warns[0], err
    summary = json.loads((out / "subject01_walk1_ik_summary.json").read_text())
    n_right = summary["validation_raw"]["feet"]["right"]["components"]["vertical"]["n"]
    n_left = summary["validation_raw"]["feet"]["left"]["components"]["vertical"]["n"]
    assert n_left == summary["frames"] and summary["frames"] - 8 <= n_right <= summary["frames"] - 5
    residual = summary["validation_raw"]["measured_residual"]  # the measured loads' own residual, as given
    assert residual["body"] == "pelvis" and 0 < residual["force_mean_bw"] < 0.2
    # the same stretch in the plain GRF file: the stance is assigned, the stretch flagged (was: nothing written)
    write_storage(folder / "walk1_shifted.mot", _shift_cop(table, "ground_force_", 0.90, 1.00, 0.3))
    rc, _, err = _cli(["estimate", need(MODEL), need(IK), "--measured", folder / "walk1_shifted.mot",
                       "-o", tmp_path / "out_grf", "--no-plots"], capsys)
    assert rc == 0 and "not under its foot" in err, err


def test_two_low_frames_of_a_third_plate_flagged(tmp_path, capsys):
    """A third plate loaded with 39 N for two frames at the start, 1 m from both feet: flagged, not refused."""
    table = read_storage(need(GRF))
    extra = np.zeros((len(table.time), 6))
    on = (table.time >= 0.40) & (table.time <= 0.42)
    extra[on, 1] = 39.0
    extra[:, 3] = 2.0  # CoP x, 1 m and more ahead of the walkway's feet
    names = tuple(f"2_ground_force_{c}" for c in ("vx", "vy", "vz", "px", "py", "pz"))
    t3 = Table(time=table.time, columns=table.columns + names, data=np.hstack([table.data, extra]), name=table.name,
               in_degrees=False)
    path = tmp_path / "three_plates.mot"
    write_storage(path, t3)
    out = tmp_path / "out"
    rc, _, err = _cli(["estimate", need(MODEL), need(IK), "--measured", path, "-o", out, "--no-plots"], capsys)
    assert rc == 0, err
    assert any("'2_ground_force' 0.4" in line and "not under its foot" in line for line in err.splitlines()), err
    assert (out / "subject01_walk1_ik_summary.json").is_file()


def test_forces_pointing_down_refused():
    """A ground reaction pushes the foot up: forces along -up (the load on the plate) are refused."""
    f = np.tile([10.0, -700.0, 5.0], (20, 1))
    with pytest.raises(InputError, match="point down"):
        check_direction({"p": f}, [0, 1, 0], "x.mot")
    check_direction({"p": -f}, [0, 1, 0], "x.mot")  # upward: accepted
    check_direction({"p": np.tile([600.0, 700.0, 0.0], (20, 1))}, [0, 1, 0], "x.mot")  # 41° from up: inside


def test_fit_distance_is_half_the_sole(walk):
    model, _ = walk
    reach = fit_distances(model)
    sole = np.asarray(model.feet["left"].geometry.sole)
    length = max(np.linalg.norm(a - b) for a in sole for b in sole)
    assert reach[0] == pytest.approx(length / 2) and 0.1 < reach[0] < 0.2


def test_no_enabled_force_refused(tmp_path, walk):
    """An ExternalLoads whose forces are all disabled carries no load: refused, not run as if without loads."""
    model, _ = walk
    text = need(XML).read_text().replace("<isDisabled> false </isDisabled>", "<isDisabled> true </isDisabled>")
    text = text.replace("subject01_walk1_grf.mot", str(need(GRF)))
    xml = tmp_path / "disabled.xml"
    xml.write_text(text)
    with pytest.raises(InputError, match="no enabled force") as e:
        inverse_dynamics_report(model, read_storage(need(IK)), xml, FilterSpec(6.0))
    assert str(xml) in str(e.value)


def test_mixed_loads_maker_changes_only_its_mistake(tmp_path):
    """The test files are what they say: swapped only changes the bodies, millimetres only the points."""
    sw = read_measured_loads(make(need(XML), tmp_path, "swapped"))
    mm = read_measured_loads(make(need(XML), tmp_path, "millimetres"))
    ok = read_measured_loads(need(XML))
    assert [w.body for w in sw.wrenches.values()] == ["calcn_l", "calcn_r"]
    for name, w in ok.wrenches.items():
        assert np.array_equal(sw.wrenches[name].force, w.force)
        assert np.allclose(mm.wrenches[name].point, 1000 * w.point) and np.array_equal(mm.wrenches[name].force, w.force)
    assert Path(make(need(XML), tmp_path, "none")).is_file()


def test_residual_force_is_the_pelvis_translation_forces(walk):
    """gait2354's pelvis translations run along the ground axes, so the residual force is the vector of the
    ``pelvis_t*_force`` columns of the inverse dynamics, and close to those of OpenSim 4.6's own
    InverseDynamicsTool on the same trial (its filter differs slightly)."""
    model, _ = walk
    report = inverse_dynamics_report(model, read_storage(need(IK)), need(XML), FilterSpec(6.0))
    F = np.stack([report.table.column(f"pelvis_t{a}_force") for a in "xyz"], axis=1)
    assert np.allclose(report.residual.force, F, atol=1e-6)
    ref = read_storage(need(f"{GAIT}/inverse_dynamics_opensim46.sto"))
    G = np.stack([ref.column(f"pelvis_t{a}_force") for a in "xyz"], axis=1)
    assert len(G) == len(F)
    assert abs(np.linalg.norm(G, axis=1).mean() - report.residual.force_mean) < 2.0  # N (38.7 vs 38.8)
