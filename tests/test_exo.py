"""Exoskeleton specs merged into the model (must-show 2) and device-joint torques."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cfmest.model.convert import convert, to_urdf_string
from cfmest.method.dynamics import total_wrench
from cfmest.errors import InputError, ModelError
from cfmest.method.estimator import Estimator
from cfmest.model.exo import Exoskeleton, apply_exo, apply_exo_to_urdf, load_exo_spec, write_urdf_with_exo
from cfmest.model.model import Model
from conftest import GAIT, need

EXAMPLE = Path(__file__).parents[1] / "examples" / "exo_example.toml"
G0 = 9.80665

HUMAN_SPEC = {"name": "knee brace", "link": [
    {"name": "belt", "body": "middle_pelvis", "mass": 2.0, "com": [-0.15, 0.0, 0.0], "inertia": [0.02, 0.03, 0.02]},
    {"name": "thigh_r", "body": "right_upperleg", "mass": 0.7, "com": [0.0, -0.2, 0.06]},
    {"name": "shank_r", "body": "right_lowerleg", "mass": 0.5, "com": [0.02, -0.15, 0.05], "inertia": [0.002, 0.0005, 0.002, 0.0001, 0, 0]}],
    "joint": [{"name": "knee_r", "parent": "thigh_r", "child": "shank_r", "origin": [0, -0.439, 0], "axis": [0, 0, -1]},
              {"name": "hip_r", "parent": "belt", "child": "thigh_r", "origin": [0.023, -0.1, 0.082], "axis": [0, 0, 1]}]}


@pytest.fixture(scope="module")
def spec():
    return load_exo_spec(EXAMPLE)


def _static_pose(model: Model):
    if model.cmap is None:
        q = pin.neutral(model.model)
        q[1] = 1.0
        return q
    c = model.cmap.defaults.copy()
    c[model.cmap.index("hip_flexion_r")] = 0.4
    c[model.cmap.index("knee_angle_r")] = -0.5
    return model.state(c)


@pytest.mark.parametrize("which", ["gait", "human"])
def test_static_force_rises_by_device_weight_and_com_moves_as_by_hand(which, gait_adjusted, human, spec):
    model, sp = (gait_adjusted, spec) if which == "gait" else (human, load_exo_spec(HUMAN_SPEC))
    ex = apply_exo(model, sp)
    assert ex.total_mass == pytest.approx(model.total_mass + sp.total_mass, rel=1e-14)
    q = _static_pose(model)
    z = np.zeros(model.nv)
    f0, f1 = total_wrench(model, q, z, z).force[0], total_wrench(ex, q, z, z).force[0]
    assert np.allclose(f1 - f0, sp.total_mass * G0 * model.up, atol=1e-9)
    # centre of mass by hand: (M c + Σ m_i p_i) / (M + Σ m_i), p_i = the link's com placed by its body
    pin.framesForwardKinematics(model.model, model.data, q)
    c0 = pin.centerOfMass(model.model, model.data, q).copy()
    pts = [model.data.oMf[model.model.getFrameId(k.body)].act(k.com) for k in sp.links]
    by_hand = (model.total_mass * c0 + sum(k.mass * p for k, p in zip(sp.links, pts))) / (model.total_mass + sp.total_mass)
    assert np.allclose(pin.centerOfMass(ex.model, ex.data, q), by_hand, atol=1e-12)
    assert np.linalg.norm(by_hand - c0) > 1e-3  # the device does move it


def test_urdf_and_model_composition_agree_and_never_count_twice(gait_adjusted, spec, tmp_path):
    text = apply_exo_to_urdf(to_urdf_string(convert(need(f"{GAIT}/subject01_simbody_adjusted.osim"))), spec)
    path = tmp_path / "subject01_exo.urdf"
    path.write_text(text)
    side = Model.from_osim(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    from_urdf = Model.from_urdf(path, gait_adjusted.cmap and _sidecar(side, tmp_path / "subject01_exo.cfmest.json"))
    composed = apply_exo(gait_adjusted, spec)
    assert from_urdf.total_mass == pytest.approx(composed.total_mass, rel=1e-12)
    rng = np.random.default_rng(0)
    q = composed.state(composed.cmap.defaults + rng.normal(0, 0.1, composed.cmap.nc))
    v, a = rng.normal(size=composed.nv), rng.normal(size=composed.nv)
    assert np.allclose(pin.rnea(from_urdf.model, from_urdf.data, q, v, a), pin.rnea(composed.model, composed.data, q, v, a), atol=1e-9)
    assert apply_exo(from_urdf, spec).total_mass == pytest.approx(from_urdf.total_mass)  # idempotent
    assert apply_exo(composed, spec) is composed
    assert apply_exo_to_urdf(text, spec) == text
    out = write_urdf_with_exo(path, spec, tmp_path / "again.urdf")
    assert out.read_text() == text


def _sidecar(model: Model, path: Path):
    import json

    from cfmest.model.convert import convert as conv

    side = conv(need(f"{GAIT}/subject01_simbody_adjusted.osim")).sidecar()
    path.write_text(json.dumps(side))
    return path


def test_device_torque_on_a_human_joint_axis_is_that_joints_torque(gait_adjusted, spec):
    d = spec.to_dict()
    pm = gait_adjusted.model
    for j, side in zip(d["joint"], ("r", "l")):  # exactly on the hip centres (the example rounds them)
        j["origin"] = pm.jointPlacements[pm.getJointId(f"hip_flexion_{side}")].translation.tolist()
    exo = Exoskeleton(gait_adjusted, d)
    m = exo.model
    est = Estimator(m)
    rng = np.random.default_rng(2)
    c = m.cmap.defaults.copy()
    c[m.cmap.index("hip_flexion_r")], c[m.cmap.index("hip_flexion_l")] = 0.3, -0.2
    c[m.cmap.index("knee_angle_r")] = -0.3
    q, v, a = m.state(c, rng.normal(0, 0.5, m.cmap.nc), rng.normal(0, 2.0, m.cmap.nc))
    cd = rng.normal(0, 0.5, m.cmap.nc)
    q, v, a = m.state(c, cd, rng.normal(0, 2.0, m.cmap.nc))
    fr = est.step(q, v, a, c)
    tau = exo.joint_torques(q, v, a, fr)
    hip = [m.coordinates.index("hip_flexion_r"), m.coordinates.index("hip_flexion_l")]
    assert np.allclose(tau, fr.joint_moments[hip], atol=1e-6)  # the example's axes are the hip centres' z
    assert np.allclose(exo.device_angles(q), [0.3, -0.2], atol=1e-9)


def test_compensation_torque_by_hand(human):
    exo = Exoskeleton(human, HUMAN_SPEC)
    m = exo.model
    q = pin.neutral(m.model)
    q[m.model.joints[m.model.getJointId("right_hip_Z")].idx_q] = 0.6
    q[m.model.joints[m.model.getJointId("right_knee_Z")].idx_q] = 0.9
    z = np.zeros(m.nv)
    tau = exo.compensation_torques(q, z, z)
    pin.framesForwardKinematics(m.model, m.data, q)
    oM = {b: m.data.oMf[m.model.getFrameId(b)] for b in ("middle_pelvis", "right_upperleg", "right_lowerleg")}
    weight = lambda mass: mass * G0 * m.up  # noqa: E731  support force holding a link against gravity
    shank = oM["right_lowerleg"].act(np.array([0.02, -0.15, 0.05]))
    thigh = oM["right_upperleg"].act(np.array([0.0, -0.2, 0.06]))
    knee_o = oM["right_upperleg"].act(np.array([0, -0.439, 0.0]))
    knee_u = oM["right_upperleg"].rotation @ np.array([0, 0, -1.0])
    hip_o = oM["middle_pelvis"].act(np.array([0.023, -0.1, 0.082]))
    hip_u = oM["middle_pelvis"].rotation @ np.array([0, 0, 1.0])
    knee = knee_u @ np.cross(shank - knee_o, weight(0.5))
    hip = hip_u @ (np.cross(shank - hip_o, weight(0.5)) + np.cross(thigh - hip_o, weight(0.7)))
    names = exo.joint_names
    assert tau[names.index("knee_r")] == pytest.approx(knee, abs=1e-10)
    assert tau[names.index("hip_r")] == pytest.approx(hip, abs=1e-10)
    assert abs(knee) > 0.1 and abs(hip) > 0.5


def test_spec_errors(gait_adjusted, tmp_path):
    good = {"link": [{"name": "a", "body": "pelvis", "mass": 1.0}]}
    with pytest.raises(ModelError, match="not a body"):
        apply_exo(gait_adjusted, {"link": [{"name": "a", "body": "nope", "mass": 1.0}]})
    with pytest.raises(InputError, match="mass must be positive"):
        load_exo_spec({"link": [{"name": "a", "body": "pelvis", "mass": -1.0}]})
    with pytest.raises(InputError, match="not physical"):
        load_exo_spec({"link": [{"name": "a", "body": "pelvis", "mass": 1.0, "inertia": [1, 0.1, 0.1]}]})
    with pytest.raises(InputError, match="unknown keys"):
        load_exo_spec({"link": [{"name": "a", "body": "pelvis", "mass": 1.0, "colour": 3}]})
    with pytest.raises(InputError, match="not a device link"):
        load_exo_spec({**good, "joint": [{"name": "j", "parent": "a", "child": "b", "axis": [0, 0, 1]}]})
    with pytest.raises(ModelError, match="distal"):
        Exoskeleton(gait_adjusted, {"link": [{"name": "a", "body": "femur_r", "mass": 1.0},
                                             {"name": "b", "body": "pelvis", "mass": 1.0}],
                                    "joint": [{"name": "j", "parent": "a", "child": "b", "axis": [0, 0, 1]}]})
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(InputError, match="cannot read"):
        load_exo_spec(bad)
    with pytest.raises(InputError, match="not found"):
        load_exo_spec(tmp_path / "missing.toml")


def test_estimate_with_exo_writes_the_device_joints_moments(tmp_path):
    """``cfmest estimate ... --exo SPEC``: ``_id.sto`` gains ``exo_<joint>_moment`` columns, each the torque about the
    device axis with the estimated loads (Exoskeleton.joint_torques of the frame)."""
    from pathlib import Path

    from cfmest.app.cli import main
    from cfmest.model.exo import Exoskeleton
    from cfmest.motion.kinematics import FilterSpec
    from cfmest.motion.motion import motion_kinematics
    from cfmest.osim.storage import read_storage

    spec = Path(__file__).parents[1] / "examples" / "exo_example.toml"
    model_path, motion = need(f"{GAIT}/subject01_simbody.osim"), need(f"{GAIT}/subject01_walk1_ik.mot")
    assert main(["estimate", str(model_path), str(motion), "-o", str(tmp_path), "--exo", str(spec), "--no-plots",
                 "-q", "--mode", "paper"]) == 0
    table = read_storage(tmp_path / "subject01_walk1_ik_id.sto")
    exo = Exoskeleton(Model.from_osim(model_path), spec)
    names = [f"exo_{j}_moment" for j in exo.joint_names]
    assert names and all(n in table.columns for n in names)
    from cfmest.method.estimator import Estimator

    state = motion_kinematics(exo.model, motion, FilterSpec(6.0, 3, "opensim"))
    i = len(state) // 2
    frame = Estimator(exo.model).step(state.q[i], state.v[i], state.a[i], state.c[i])
    expected = exo.joint_torques(state.q[i], state.v[i], state.a[i], frame)
    got = np.array([table.column(n)[i] for n in names])
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
    assert np.abs(got).max() > 1.0  # the hips carry real moments in walking
