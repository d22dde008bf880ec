"""Units (issue 20): degrees where radians are expected and milliseconds where seconds are expected are
refused by the library and the CLI alike, with messages that name the real cause."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from cfmest.app.cli import main
from cfmest.errors import InputError
from cfmest.model.units import DEGREES_EVIDENCE_RAD, MAX_FRAME_INTERVAL, PlausibleBounds, check_sampling
from cfmest.motion.motion import MotionState, coordinates_from_table, motion_kinematics
from cfmest.osim.storage import Table, read_storage
from conftest import GAIT, need

OPENCAP = "opencap-subject4-tasks"


@pytest.fixture(scope="module")
def walk(gait_scaled):
    return motion_kinematics(gait_scaled, need(f"{GAIT}/subject01_walk1_ik.mot"))


@pytest.fixture(scope="module")
def estimator(gait_scaled):
    from cfmest.method.estimator import Estimator

    return Estimator(gait_scaled)


def _degrees(model, c):
    """``c`` with its rotational coordinates in degrees (the unit error)."""
    rot = np.array([t == "rotational" for t in model.cmap.motion_types])
    out = np.array(c, float)
    out[..., rot] = np.rad2deg(out[..., rot])
    return out


def test_step_coordinates_refuses_degrees_and_takes_radians(gait_scaled, estimator, walk):
    i = len(walk) // 2
    r = estimator.step_coordinates(walk.c[i], walk.cd[i], walk.cdd[i])
    assert r.state.name != "INVALID"
    with pytest.raises(InputError, match=r"Estimator\.step_coordinates: coordinate '\w+' is -?\d.* rad, more than 1 "
                                         r"rad outside its range .* degrees\? \(radians are expected\)"):
        estimator.step_coordinates(_degrees(gait_scaled, walk.c[i]), walk.cd[i], walk.cdd[i])


def test_step_refuses_q_in_degrees(gait_scaled, estimator, walk):
    i = len(walk) // 2
    q = gait_scaled.state(_degrees(gait_scaled, walk.c[i]))
    with pytest.raises(InputError, match=r"Estimator\.step: coordinate .* degrees\?"):
        estimator.step(q, walk.v[i], walk.a[i])


def test_every_frame_of_a_real_walk_is_within_the_bounds(gait_scaled, walk):
    """The bounds are the model's ranges widened by 1 rad: a real motion never reaches them."""
    b = PlausibleBounds.of(gait_scaled)
    for c, q in zip(walk.c, walk.q):
        b.check_c(c, "walk")
        b.check_q(q, "walk")
    rot = np.array([t == "rotational" for t in gait_scaled.cmap.motion_types])
    finite = np.isfinite(b.lo) & rot
    assert finite.any() and np.all(b.hi[finite] - b.lo[finite] >= 2 * DEGREES_EVIDENCE_RAD)


def test_estimate_refuses_degrees_and_milliseconds(gait_scaled, estimator, walk):
    deg = dataclasses.replace(walk, q=gait_scaled.state(_degrees(gait_scaled, walk.c)), c=None)
    with pytest.raises(InputError, match=r"Estimator\.estimate, frame 0: coordinate .* degrees\?"):
        estimator.estimate(deg)
    ms = dataclasses.replace(walk, time=walk.time * 1000)
    with pytest.raises(InputError, match=r"Estimator\.estimate: frames are .* s apart .* milliseconds"):
        estimator.estimate(ms)


def test_sampling_rule_is_the_interval_limit():
    check_sampling(np.arange(20) * MAX_FRAME_INTERVAL, "ok")  # exactly 10 Hz: accepted
    with pytest.raises(InputError, match=r"frames are 0.2 s apart .*below 10 Hz"):
        check_sampling(np.arange(20) * 0.2, "slow")
    with pytest.raises(InputError, match="milliseconds"):
        check_sampling(np.arange(20) * 10.0, "ms")


def _ms_table(path, factor=1000.0):
    t = read_storage(path)
    return dataclasses.replace(t, time=t.time * factor, path="ms.mot")


def test_motion_in_milliseconds_is_refused_even_without_filter(gait_scaled, tmp_path, capsys):
    """The issue's case: a time column in milliseconds with ``--cutoff 0`` gave 1.000 BW on every frame."""
    from cfmest.motion.kinematics import FilterSpec

    with pytest.raises(InputError, match=r"ms\.mot: frames are 16.6667 s apart .* milliseconds"):
        motion_kinematics(gait_scaled, _ms_table(need(f"{GAIT}/subject01_walk1_ik.mot")), FilterSpec(None))
    src = need(f"{GAIT}/subject01_walk1_ik.mot")
    lines = src.read_text().splitlines()
    end = next(k for k, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    body = [ln.split("\t") for ln in lines[end + 2:] if ln.strip()]
    out = lines[:end + 2] + ["\t".join([repr(float(f[0]) * 1000)] + f[1:]) for f in body]
    (tmp_path / "ms.mot").write_text("\n".join(out) + "\n")
    rc = main(["estimate", str(need(f"{GAIT}/subject01_simbody.osim")), str(tmp_path / "ms.mot"), "-o",
               str(tmp_path / "out"), "--cutoff", "0", "--no-plots", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and "milliseconds" in err and err.count("cfmest: error:") == 1, err


def test_high_cutoff_is_not_called_millimetres(tmp_path, capsys):
    """``--cutoff 49`` on a 100 Hz motion: differentiated noise, not a unit error."""
    rc = main(["estimate", str(need(f"{OPENCAP}/model.osim")), str(need(f"{OPENCAP}/walkingTS1_ik.mot")), "-o",
               str(tmp_path / "out"), "--cutoff", "49", "--no-plots", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and "millimetres" not in err and "lower the low-pass cut-off" in err, err


def test_translations_in_millimetres_are_still_called_millimetres(gait_scaled):
    from cfmest.app.plausibility import check_motion_state

    t = read_storage(need(f"{GAIT}/subject01_walk1_ik.mot"))
    cols = [t.columns.index(n) for n in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    data = t.data.copy()
    data[:, cols] *= 1000
    mm = dataclasses.replace(t, data=data, path="mm.mot")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state = motion_kinematics(gait_scaled, mm)
    with pytest.raises(InputError, match="are the translations in millimetres"):
        check_motion_state(gait_scaled, state, "mm.mot")


def test_opencap_motion_on_gait2354_is_a_sign_convention_not_degrees(gait_scaled):
    t = read_storage(need(f"{OPENCAP}/walkingTS1_ik.mot"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InputError, match=r"column 'knee_angle_\w' spans .* inside it with the opposite sign: a "
                                             r"motion with another sign convention") as exc:
            coordinates_from_table(gait_scaled, t)
    assert "degrees" not in exc.value.message


def test_a_file_without_indegrees_is_not_said_to_say_no(gait_scaled):
    t = read_storage(need(f"{GAIT}/subject01_walk1_ik.mot"))
    assert t.in_degrees is True
    with pytest.raises(InputError, match=r"the file has no inDegrees line, so it is read as radians but the values "
                                         r"look like degrees") as exc:
        coordinates_from_table(gait_scaled, dataclasses.replace(t, in_degrees=None))
    assert "inDegrees=no" not in exc.value.message
    with pytest.raises(InputError, match=r"the file says inDegrees=no but"):
        coordinates_from_table(gait_scaled, dataclasses.replace(t, in_degrees=False))


def test_a_coupled_column_in_degrees_like_the_others_is_accepted():
    """Rajagopal's ``knee_angle_r_beta`` = ``knee_angle_r``: in a degrees file written in degrees (as OpenSim's IK
    writes it) it agrees with its coupling and draws no warning; off by 0.3 degrees it does."""
    from cfmest.model.model import Model

    raj = Model.from_osim(need("opensim-models-zoo/Rajagopal2016.osim"))
    cm = raj.cmap
    n = 30
    c = np.tile(cm.defaults, (n, 1))
    k = cm.index("knee_angle_r")
    c[:, k] = np.linspace(0.1, 1.0, n)
    deg = _degrees(raj, c)
    cols = cm.coordinates + ("knee_angle_r_beta",)
    good = Table(time=np.arange(n) * 0.01, columns=cols, data=np.column_stack([deg, np.rad2deg(c[:, k])]),
                 in_degrees=True, path="good.mot")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        coordinates_from_table(raj, good)
    bad = dataclasses.replace(good, data=np.column_stack([deg, np.rad2deg(c[:, k]) + 0.3]), path="bad.mot")
    with pytest.warns(UserWarning, match=r"bad\.mot: column 'knee_angle_r_beta' differs from its coupling"):
        coordinates_from_table(raj, bad)


def test_motion_state_import_is_unchanged():
    assert MotionState.__dataclass_fields__.keys() >= {"time", "c", "q"}
