"""Nothing silently wrong (issue 13): implausible inputs refused, implausible frames flagged.

Synthetic cases on the corpus biped (tests/corpus/tiny_biped.osim) with motions made here:
a sit-to-stand whose first part holds the centre of mass behind the heels (a chair carries
it), a jump whose flight is not quite ballistic (38-54 N of kinematic error), a trial whose
feet never reach the ground plane. Then zero flags on every shared walking and running trial,
and the rows of the issue's table that are not corpus files (tests/test_robustness.py runs those).
"""
from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from cfmest.app.cli import main
from cfmest.errors import DataNotFoundError, InputError, ModelError
from cfmest.osim.storage import Table, read_storage
from conftest import GAIT, HAMNER, TENDOF, need

CORPUS = Path(__file__).parent / "corpus"
BIPED = CORPUS / "tiny_biped.osim"
RATE = 100.0


@pytest.fixture(scope="module")
def biped():
    from cfmest.model.model import Model

    return Model.from_osim(BIPED)


def strict_json(text: str):
    """JSON as RFC 8259 defines it: NaN and Infinity are not tokens."""
    def refuse(name):
        raise ValueError(f"non-standard JSON token {name}")
    return json.loads(text, parse_constant=refuse)


def _lowest(model, c):
    from cfmest.app.flags import foot_placements, sole_points

    q = model.state(c)
    return float(np.min(sole_points(model, foot_placements(model, q)) @ model.up))


def synthetic(model, times, angles, lift=lambda t: 0.0) -> Table:
    """A motion of the biped: joint angles (rad) ``angles(t) -> dict``, the pelvis height chosen so
    that the soles touch the ground at height 0, raised by ``lift(t)``."""
    names = model.coordinates
    rows = []
    for t in times:
        c = np.zeros(len(names))
        for k, v in angles(t).items():
            c[names.index(k)] = v
        c[names.index("pelvis_ty")] -= _lowest(model, c)
        c[names.index("pelvis_ty")] += lift(t)
        rows.append(c)
    return Table(time=np.asarray(times, float), columns=tuple(names), data=np.array(rows), name="synthetic",
                 in_degrees=False)


def _legs(th):
    return {"hip_flexion_r": th, "hip_flexion_l": th, "knee_angle_r": -th, "knee_angle_l": -th}


def sit_to_stand(model):
    """Seated (hips and knees at 80 deg, shanks vertical, feet flat: the centre of mass 0.17 m behind
    the heels, carried by a chair), then rising to standing from 0.3 to 1.3 s, then standing."""
    def angles(t):
        s = min(max((t - 0.3) / 1.0, 0.0), 1.0)
        return _legs(math.radians(80) * 0.5 * (1 + math.cos(math.pi * s)))
    return synthetic(model, np.arange(0, 1.6, 1 / RATE), angles)


def jump(model):
    """Standing, a 0.53 s flight from 0.4 s whose pelvis falls at 0.85 g instead of g (so the kinematics
    imply ~15 % of body weight, ~54 N, on the feet in the air), then standing."""
    g, v0 = 0.85 * 9.80665, 2.2
    T = 2 * v0 / g

    def lift(t):
        tau = t - 0.4
        return v0 * tau - 0.5 * g * tau * tau if 0 < tau < T else 0.0
    return synthetic(model, np.arange(0, 1.6, 1 / RATE), lambda t: _legs(0.0), lift)


def _run(model, table, **kw):
    from cfmest.app.pipeline import run_estimation

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = run_estimation(model, table, **kw)
    return run, [str(w.message) for w in caught]


# ---------------------------------------------------------------------------------------------- flags
def test_sit_to_stand_flags_the_chair(biped):
    run, said = _run(biped, sit_to_stand(biped))
    t, f = run.state.time, run.flags
    chair = f.masks["other_contact"]
    assert chair[t < 0.3].all(), "seated frames: the weight is 0.17 m behind the heels"
    assert not f.any()[t > 1.35].any(), "standing after the rise: a false alarm"
    assert sum("flagged as implausible" in s and "other_contact" in s for s in said) == 1, said
    assert np.nanmin(f.axis_distance[t < 0.3]) > 0.1


def test_jump_flags_the_load_in_the_air(biped):
    run, said = _run(biped, jump(biped))
    t, f = run.state.time, run.flags
    up, e = biped.up, run.estimate
    total = e.total_force @ up
    flight = (t > 0.58) & (t < 0.76)  # mid-flight, clear of the filter's smoothing of take-off and landing
    assert (total[flight] > 30).all() and (total[flight] < 80).all()  # the 38-54 N kind of error
    assert f.masks["load_on_foot_in_air"][flight].all() and flight.sum() >= 15
    assert (f.sole_height[flight].min(axis=1) > 0.1).all()
    assert not f.any()[(t < 0.25) | (t > 1.35)].any(), "standing before and after: a false alarm"
    assert any("load_on_foot_in_air" in s for s in said)


def test_feet_above_the_ground_plane(biped):
    """A trial whose soles stay 0.34 m above the ground plane (a raised platform, a lab origin off the
    floor): the ground goes to the soles' lowest point, with a warning; --ground-height 0 keeps it and
    every loaded frame is flagged."""
    table = synthetic(biped, np.arange(0, 0.6, 1 / RATE), lambda t: _legs(0.0), lambda t: 0.34)
    run, said = _run(biped, table)
    assert run.ground["chosen"] == "automatic" and run.ground["height_m"] == pytest.approx(0.34, abs=1e-6)
    assert any("never come within" in s and "--ground-height" in s for s in said)
    assert not run.flags.any().any()
    kept, _ = _run(biped, table, ground_height=0.0)
    assert kept.ground == {"height_m": 0.0, "chosen": "given"}
    assert kept.flags.masks["load_on_foot_in_air"].all()


def test_flags_in_outputs_and_strict_json(biped, tmp_path):
    from cfmest.app.outputs import write_outputs

    run, _ = _run(biped, sit_to_stand(biped))
    write_outputs(run, tmp_path, plots=False)
    lines = (tmp_path / "synthetic_states.csv").read_text().splitlines()
    assert lines[0].split(",")[-1] == "flags"
    col = [ln.split(",")[-1] for ln in lines[1:]]
    assert col[0] == "other_contact" and col[-1] == ""
    summary = strict_json((tmp_path / "synthetic_summary.json").read_text())
    assert summary["flags"]["other_contact"] == sum(c == "other_contact" for c in col) > 0



def test_flag_labels_join_the_raised_flags_in_order():
    from cfmest.app.flags import FLAGS, FrameFlags

    rng = np.random.default_rng(0)
    n = 300
    masks = {name: rng.random(n) < 0.3 for name in FLAGS}
    flags = FrameFlags(masks, np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n))
    expected = ["|".join(name for name in FLAGS if masks[name][i]) for i in range(n)]
    assert flags.labels() == expected
    codes, words = flags.label_codes()
    assert [words[c] for c in codes] == expected and len(set(words)) == len(words)


def test_states_and_grf_rows_are_repr_of_the_estimate(biped):
    """_states.csv and _grf.csv of a flagged run, row by row from the estimate with Python's repr."""
    from cfmest.app.grf_table import COLUMNS, grf_csv, grf_rows
    from cfmest.app.outputs import states_csv

    run, _ = _run(biped, sit_to_stand(biped))
    e, labels = run.estimate, run.flags.labels()
    assert any(labels) and not all(labels)
    names = {0: "flight", 1: "left", 2: "right", 3: "double", -1: "invalid"}

    def cells(values):
        return ["" if math.isnan(v) else repr(v) for v in np.asarray(values, float).tolist()]

    states = ["time,state,a,k,energy,residual_x,residual_y,residual_z,projected,flags"] + [
        ",".join([repr(float(e.time[i])), names[int(e.state[i])], *cells([e.a[i], e.k[i], e.energy[i], *e.residual[i]]),
                  str(int(e.projected[i])), labels[i]]) for i in range(len(e))]
    assert states_csv(run).split("\n") == states + [""]
    rows = grf_rows(run)
    grf = [",".join(COLUMNS)] + [
        ",".join([repr(float(e.time[i])), foot, names[int(e.state[i])], *cells(rows[2 * i + k]), labels[i]])
        for i in range(len(e)) for k, foot in enumerate(("left", "right"))]
    assert grf_csv(run).split("\n") == grf + [""]

def test_hull_distance_against_a_square():
    from cfmest.app.flags import hull_distance

    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], float)
    pts = np.array([[0.5, 0.5], [2.0, 0.5], [2.0, 2.0], [-0.5, 0.2], [1.0, 0.3]])
    d = hull_distance(np.repeat(sq[None], len(pts), 0), pts)
    np.testing.assert_allclose(d, [0.0, 1.0, math.sqrt(2), 0.5, 0.0], atol=1e-12)


TRIALS = [  # (model, motion, cut-off: None = the default filter, 0 = none as for RRA output)
    (f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_ik.mot", None),
    (f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_ik.mot", None),
    (f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto", None),
    (f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto", 0),
    (f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto", None),
    (f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto", 0),
    (f"{TENDOF}/subject01.osim", f"{TENDOF}/subject01_walk_IK.mot", None),
    (f"{HAMNER}/subject02_scaled.osim", f"{HAMNER}/subject02_running_ik.mot", None),
    (f"{HAMNER}/subject02_RRA_Adjusted.osim", f"{HAMNER}/rra_run_1_Kinematics_q.sto", None),
    (f"{HAMNER}/subject02_RRA_Adjusted.osim", f"{HAMNER}/rra_run_1_Kinematics_q.sto", 0),
]


@pytest.mark.parametrize("model_path, motion_path, cutoff", TRIALS,
                         ids=[f"{Path(b).stem}-{Path(a).stem}-{c}" for a, b, c in TRIALS])
def test_no_false_alarm_on_shared_trials(model_path, motion_path, cutoff):
    """Normal walking and running: no flag, and the ground stays where the model has it."""
    from cfmest.method.estimator import EstimatorConfig
    from cfmest.motion.kinematics import DEFAULT_FILTER, FilterSpec
    from cfmest.model.model import Model
    from cfmest.method.weights import default_weights

    model = Model.from_osim(need(model_path))
    config = None
    if "hip_adduction_r" not in model.coordinates:  # gait10dof18musc: a planar hip
        config = EstimatorConfig(weights=default_weights(model.coordinates,
                                                         {"hip_flexion": 1.0, "knee": 2.1, "ankle": 0.1}))
    spec = DEFAULT_FILTER if cutoff is None else FilterSpec(None)
    run, said = _run(model, need(motion_path), config=config, spec=spec)
    assert run.flags.counts() == {}, run.flags.counts()
    assert run.ground["chosen"] == "model"
    # (mode "contact" on an RRA trial whose feet are never flat says it uses the paper's method: not a flag)
    assert not [s for s in said if ("flagged" in s or "ground" in s) and "is never flat" not in s]


# ---------------------------------------------------------------------------------------------- the table
def _cli(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _one_error(rc, out, err, *says):
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("cfmest: warning:")]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("cfmest: error: "), err
    assert "Traceback" not in err and out == ""
    for s in says:
        assert s.lower() in lines[0].lower(), (s, lines[0])
    return lines[0]


@pytest.mark.parametrize("weights, says", [
    ("1,-2,0.1", "q1 = -2"), ("1,0,0.1", "q1 = 0"), ("knee_angle_r=nan", "weight of 'knee_angle_r' is nan"),
    ("knee_angle_r=inf", "is inf"), ('{"knee_angle_r": "2"}', "'2', not a number"),
    ('{"knee_angle_r": -1}', "must be finite and > 0")])
def test_bad_weights_are_one_line_errors(weights, says, tmp_path, capsys):
    rc, out, err = _cli(["estimate", BIPED, CORPUS / "valid.mot", "-o", tmp_path / "o", "--no-plots",
                         "--weights", weights], capsys)
    _one_error(rc, out, err, "--weights", says)
    assert not (tmp_path / "o").exists()


def test_weights_in_the_python_api(biped):
    from cfmest.method.estimator import Estimator, EstimatorConfig

    for w in ({"knee_angle_r": float("nan")}, {"knee_angle_r": 0.0}, {"knee_angle_r": -1.0}, {"knee_angle_r": "x"}):
        with pytest.raises(InputError, match="weight of 'knee_angle_r'"):
            Estimator(biped, EstimatorConfig(weights=w))


def test_two_forces_on_one_foot_are_summed(biped):
    """A three-plate document (the right foot on two plates) gives the right foot's load of the
    two-plate one: force summed, CoP the vertical-force weighted mean."""
    from cfmest.app.pipeline import measured_at_frames

    times = read_storage(CORPUS / "valid.mot").time
    f1, p1 = measured_at_frames(biped, CORPUS / "loads.xml", times)
    f3, p3 = measured_at_frames(biped, CORPUS / "loads_two_plates.xml", times)
    for side in ("left", "right"):
        np.testing.assert_allclose(f3[side], f1[side], atol=1e-9)
        np.testing.assert_allclose(p3[side], p1[side], atol=1e-9)


def test_plain_grf_file_is_assigned_to_the_feet(biped, tmp_path, capsys):
    rc, out, err = _cli(["estimate", BIPED, CORPUS / "valid.mot", "-o", tmp_path / "g", "--no-plots",
                         "--measured", CORPUS / "grf.mot"], capsys)
    assert rc == 0, err
    assign = [ln for ln in err.splitlines() if "plates assigned" in ln]
    assert len(assign) == 1 and "ground_force_r 0.000-0.390 s -> right" in assign[0] and "-> left" in assign[0]
    rc, out2, _ = _cli(["estimate", BIPED, CORPUS / "valid.mot", "-o", tmp_path / "x", "--no-plots",
                        "--measured", CORPUS / "loads.xml"], capsys)
    g = strict_json((tmp_path / "g" / "valid_summary.json").read_text())["validation_raw"]
    x = strict_json((tmp_path / "x" / "valid_summary.json").read_text())["validation_raw"]
    def numbers(d):
        if isinstance(d, dict):
            return [v for k in sorted(d) for v in numbers(d[k])]
        return [float(d)] if isinstance(d, (int, float)) and not isinstance(d, bool) else []
    assert numbers(g) == pytest.approx(numbers(x), rel=1e-12, abs=1e-12)  # as with the document naming the bodies


def test_grf_file_for_id_is_refused(tmp_path, capsys):
    rc, out, err = _cli(["id", BIPED, CORPUS / "valid.mot", "--loads", CORPUS / "grf.mot", "-o", tmp_path / "o"], capsys)
    _one_error(rc, out, err, "grf.mot", "ExternalLoads XML")


def test_commands_do_not_overwrite_each_other(tmp_path, capsys):
    out = tmp_path / "o"
    assert _cli(["estimate", BIPED, CORPUS / "valid.mot", "-o", out, "--no-plots"], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".cfmest-files.json"}  # not the ledger
    assert _cli(["id", BIPED, CORPUS / "valid.mot", "--loads", CORPUS / "loads.xml", "-o", out], capsys)[0] == 0
    assert _cli(["split", BIPED, CORPUS / "valid.mot", "--combined", CORPUS / "loads.xml", "-o", out,
                 "--no-plots"], capsys)[0] == 0
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert all(after[k] == v for k, v in before.items()), "a file of cfmest estimate was overwritten"
    assert {"valid_inverse_dynamics.sto", "valid_split_cfm.mot", "valid_split_id.sto", "valid_split.json"} <= set(after)


def test_convert_with_a_bad_exo_leaves_nothing(tmp_path, capsys):
    rc, out, err = _cli(["convert", BIPED, "-o", tmp_path / "t.urdf", "--exo", CORPUS / "exo_bad_body.toml"], capsys)
    _one_error(rc, out, err, "exo_bad_body.toml", "'torso'")
    assert list(tmp_path.iterdir()) == []
    rc, out, err = _cli(["convert", BIPED, "-o", tmp_path / "t.urdf", "--exo", CORPUS / "exo_good.toml"], capsys)
    from cfmest.model.model import Model

    human = Model.from_osim(BIPED).total_mass
    assert rc == 0 and f"{human + 4.6:.3f} kg" in out, out


def test_calibrate_without_out_of_sample_frames(tmp_path, capsys):
    """A --train window holding every double-support frame: no out-of-sample score (not 0.00 N)."""
    model, motion = need(f"{GAIT}/subject01_simbody_adjusted.osim"), need(f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto")
    loads = need(f"{GAIT}/subject01_walk1_grf.xml")
    rc, out, err = _cli(["calibrate", model, motion, "--measured", loads, "--train", "0:10", "--q1", "0.5:2.5:1.0",
                         "--q2", "0.1:0.5:0.2", "--cutoff", "0", "-o", tmp_path], capsys)
    assert rc == 0, err
    assert "out of sample" not in out and "0.00 N" not in out
    assert any("no out-of-sample error" in ln for ln in err.splitlines()), err
    res = strict_json((tmp_path / f"{motion.stem}_calibration.json").read_text())
    assert res["out_of_sample"] == {"frames": 0, "rmse_N_calibrated": None, "rmse_N_paper_factors": None}
    if res["factors"]["q1"] in (0.5, 2.5) or res["factors"]["q2"] in (0.1, 0.5):
        assert any("edge of the grid" in ln for ln in err.splitlines()), err


def test_api_shapes_in_our_words(biped):
    from cfmest.method.estimator import Estimator
    from cfmest.motion.motion import MotionState

    est = Estimator(biped)
    nq, nv = biped.nq, biped.nv
    z = np.zeros(nq)
    with pytest.raises(InputError, match=rf"q has shape \({nq - 1},\), expected \({nq},\).*step_coordinates"):
        est.step(np.zeros(nq - 1), np.zeros(nv), np.zeros(nv))
    with pytest.raises(InputError, match=r"shape \(3, .*Estimator.estimate"):
        est.step(np.zeros((3, nq)), np.zeros(nv), np.zeros(nv))
    with pytest.raises(InputError, match="a is None"):
        est.step(z, np.zeros(nv), None)
    with pytest.raises(InputError, match="not an array of numbers"):
        est.step(z, np.zeros(nv), "fast")
    t = np.arange(3.0)
    with pytest.raises(InputError, match=r"state.v has shape"):
        est.estimate(MotionState(t, None, None, None, np.zeros((3, nq)), np.zeros((3, nv - 1)), np.zeros((3, nv))))
    # the documented way from OpenSim coordinates: the same frame as through Pinocchio's q
    c = np.zeros(len(biped.coordinates))
    c[biped.coordinates.index("pelvis_ty")] = -_lowest(biped, c)
    cd = np.zeros_like(c)
    a = est.step_coordinates(c, cd, cd)
    q, v, acc = biped.state(c, cd, cd)
    b = est.step(q, v, acc, c)
    np.testing.assert_array_equal(a.force, b.force)
    assert a.force[:, 1].sum() == pytest.approx(biped.total_mass * 9.80665, rel=1e-6)
    with pytest.raises(InputError, match=f"expected \\({len(c)},\\).*pelvis_list"):
        est.step_coordinates(c[:-1], cd, cd)


def test_zero_mass_model_in_the_api():
    from cfmest.method.estimator import Estimator
    from cfmest.model.model import Model

    with pytest.raises(ModelError, match="total mass 0 kg"):
        Estimator(Model.from_osim(CORPUS / "zero_mass.osim"))


def test_one_default_filter():
    import inspect

    from cfmest.app.inverse_dynamics import run_inverse_dynamics
    from cfmest.motion.kinematics import DEFAULT_FILTER, FilterSpec
    from cfmest.motion.motion import motion_kinematics
    from cfmest.app.pipeline import run_estimation

    assert FilterSpec() == DEFAULT_FILTER == FilterSpec(6.0, 3, "opensim")
    for fn in (motion_kinematics, run_estimation, run_inverse_dynamics):
        assert inspect.signature(fn).parameters["spec"].default == DEFAULT_FILTER, fn.__name__
    from cfmest.app.cli import build_parser

    args = build_parser().parse_args(["estimate", "m.osim", "x.mot", "-o", "o"])
    from cfmest.app.cli import filter_spec

    assert filter_spec(args) == DEFAULT_FILTER


def test_offline_data_error_says_where_and_how(monkeypatch, tmp_path, capsys):
    from cfmest import data
    from cfmest.app import demo

    monkeypatch.setenv(data.ENV_VAR, str(tmp_path / "nothing_here"))
    monkeypatch.setattr(data, "_local_roots", lambda: [tmp_path / "nothing_here"])  # no ../shared/data either
    with pytest.raises(DataNotFoundError) as info:
        data.data_path("opensim-gait2354-subject01/subject01_walk1_ik.mot", download=False)
    msg = str(info.value)
    assert data.ENV_VAR in msg and str(tmp_path / "nothing_here") in msg and "looked in" in msg

    def offline(relpath, download=True):
        raise DataNotFoundError(f"{relpath}: not found locally and the download failed (no network); set "
                                f"{data.ENV_VAR} to a folder holding it")
    monkeypatch.setattr(demo, "data_path", offline)
    rc, out, err = _cli(["demo", "-o", tmp_path / "d"], capsys)
    line = _one_error(rc, out, err, data.ENV_VAR)
    assert "gait2354" in line and not (tmp_path / "d").exists()
