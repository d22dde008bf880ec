"""Generic human (issue: scaling) and the OpenSim → human mapping (must-show 1 and 4)."""
from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from cfmest.method.estimator import Estimate, Estimator
from cfmest.motion.kinematics import FilterSpec
from cfmest.app.metrics import validation_report
from cfmest.model.model import Model
from cfmest.model.human import generic_human, human_reference, model_height, subject_height
from cfmest.motion.retarget import COORDINATE_MAP, euler_zxy, opensim_to_human
from cfmest.motion.motion import MotionState, motion_kinematics
from cfmest.app.pipeline import measured_at_frames
from conftest import GAIT, need

SIDES = ("left", "right")


def _same_model(a: Model, b: Model, s=1.0, k=1.0):
    assert list(a.model.names) == list(b.model.names)
    for Ma, Mb in zip(a.model.jointPlacements, b.model.jointPlacements):
        assert np.allclose(Mb.rotation, Ma.rotation, atol=1e-14)
        assert np.allclose(Mb.translation, s * Ma.translation, atol=1e-14)
    for Ia, Ib in zip(a.model.inertias, b.model.inertias):
        assert Ib.mass == pytest.approx(k * Ia.mass, rel=1e-14, abs=1e-14)
        assert np.allclose(Ib.lever, s * Ia.lever, atol=1e-14)
        assert np.allclose(Ib.inertia, k * s * s * Ia.inertia, atol=1e-14)
    for side in SIDES:
        ga, gb = a.feet[side].geometry, b.feet[side].geometry
        assert ga.body == gb.body
        for name in ("heel", "toe", "sole"):
            assert np.allclose(getattr(gb, name), s * getattr(ga, name), atol=1e-14)


def test_generic_at_reference_size_is_the_original(human, tmp_path):
    ref = human_reference()
    assert ref.mass == pytest.approx(human.total_mass)
    assert 1.7 < ref.height < 1.9
    g = generic_human(ref.height, ref.mass, path=tmp_path / "h.urdf")
    _same_model(human, g)
    q = pin.randomConfiguration(human.model, -np.ones(human.nq), np.ones(human.nq))
    rng = np.random.default_rng(1)
    v, a = rng.normal(size=human.nv), rng.normal(size=human.nv)
    assert np.allclose(pin.rnea(g.model, g.data, q, v, a), pin.rnea(human.model, human.data, q, v, a), atol=1e-10)


def test_scaling_rule(human, tmp_path):
    ref = human_reference()
    height, mass = 1.60, 55.0
    path = tmp_path / "small.urdf"
    g = generic_human(height, mass, path=path)
    s, k = height / ref.height, mass / ref.mass
    assert g.total_mass == pytest.approx(mass, rel=1e-12)
    _same_model(human, g, s, k)  # every segment length ×s, mass ×k, inertia ×k s², feet ×s
    assert model_height(path) == pytest.approx(height, rel=1e-9)
    for m in (human, g):
        pin.centerOfMass(m.model, m.data, pin.neutral(m.model))
    assert np.allclose(g.data.com[0], s * human.data.com[0], atol=1e-12)
    # the written URDF is inspectable: plain XML, meshes by absolute path that exist
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    meshes = [v.geometry.mesh.filename for link in robot.robot.links for v in link.visuals if v.geometry.mesh]
    assert meshes and all(p.startswith("/") and __import__("os").path.isfile(p) for p in meshes)


def test_euler_zxy_inverts():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b, c = rng.uniform(-1.2, 1.2, 3)
        R = pin.utils.rotate("z", a) @ pin.utils.rotate("x", b) @ pin.utils.rotate("y", c)
        assert np.allclose(euler_zxy(R), [a, b, c], atol=1e-12)


@pytest.fixture(scope="module")
def walk(gait_adjusted):
    warnings.simplefilter("ignore")
    state = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"), FilterSpec(None))
    return state


def _pose_state(osim: Model, coords: dict, n=12):
    """A short smooth motion around one pose (the mapping differentiates, so it needs a few frames)."""
    t = np.arange(n) * 0.01
    c = np.tile(osim.cmap.defaults, (n, 1))
    for name, val in coords.items():
        c[:, osim.cmap.index(name)] = val * (1 + 0.01 * t)
    z = np.zeros_like(c)
    q, v, a = osim.state(c, z, z)
    return MotionState(t, c, z, z, q, v, a)


def test_mapping_signs_and_segment_directions(gait_adjusted, human):
    """Each mapped coordinate turns the human's segment the way it turns OpenSim's (signs checked
    numerically), and the COORDINATE_MAP table agrees with the rotation-based mapping."""
    osim = gait_adjusted
    rng = np.random.default_rng(3)
    pose = {"pelvis_tilt": 0.1, "pelvis_list": -0.05, "pelvis_rotation": 0.08, "pelvis_ty": 1.0}
    for nm in ("hip_flexion", "hip_adduction", "hip_rotation"):
        for s in "rl":
            pose[f"{nm}_{s}"] = rng.uniform(-0.4, 0.4)
    for s in "rl":
        pose[f"knee_angle_{s}"] = rng.uniform(-1.0, -0.1)
        pose[f"ankle_angle_{s}"] = rng.uniform(-0.3, 0.3)
    for nm in ("lumbar_extension", "lumbar_bending", "lumbar_rotation"):
        pose[nm] = rng.uniform(-0.2, 0.2)
    st = _pose_state(osim, pose)
    hm = opensim_to_human(osim, st, human)
    pin.framesForwardKinematics(osim.model, osim.data, st.q[0])
    pin.framesForwardKinematics(human.model, human.data, hm.q[0])
    Ro = {n: osim.data.oMf[osim.model.getFrameId(n)].rotation for n in
          ("pelvis", "femur_r", "tibia_r", "calcn_r", "femur_l", "tibia_l", "calcn_l", "torso")}
    Rh = {n: human.data.oMf[human.model.getFrameId(n)].rotation for n in
          ("middle_pelvis", "right_upperleg", "right_lowerleg", "right_foot", "left_upperleg", "left_lowerleg",
           "left_foot", "middle_thorax")}
    assert np.allclose(Rh["middle_pelvis"], Ro["pelvis"], atol=1e-12)
    exact = {"femur_r": "right_upperleg", "tibia_r": "right_lowerleg", "femur_l": "left_upperleg",
             "tibia_l": "left_lowerleg", "torso": "middle_thorax"}
    for o, h in exact.items():  # same world orientation: same direction of every segment axis
        assert np.allclose(Rh[h], Ro[o], atol=1e-9), o
    for o, h in (("calcn_r", "right_foot"), ("calcn_l", "left_foot")):  # ankle: forward axis within a few degrees
        cosang = Rh[h][:, 0] @ Ro[o][:, 0]
        assert cosang > np.cos(np.deg2rad(8)), o
    # the coordinate table gives the same angles (hips, knees, lumbar) and the ankle approximately
    for hname, (oname, sign) in COORDINATE_MAP.items():
        j = human.model.joints[human.model.getJointId(hname)]
        tol = 0.15 if "ankle" in hname else 1e-9
        assert hm.q[0, j.idx_q] == pytest.approx(sign * pose.get(oname, 0.0), abs=tol), hname
    # a wrong sign would fail: flexing the OpenSim right hip moves the human's right knee forward
    st2 = _pose_state(osim, {"pelvis_ty": 1.0, "hip_flexion_r": 0.5})
    hm2 = opensim_to_human(osim, st2, human)
    pin.forwardKinematics(human.model, human.data, hm2.q[0])
    hip = human.data.oMi[human.model.getJointId("right_hip_Z")].translation
    knee = human.data.oMi[human.model.getJointId("right_knee_Z")].translation
    assert (knee - hip)[0] > 0.15


def test_generic_model_on_walk1(gait_adjusted, walk):
    """Must-show 4: subject01 walk1 mapped onto the generic human of the subject's height and mass gives
    plausible loads; errors beside the subject-specific model's (numbers in docs/exoskeleton.md)."""
    osim = gait_adjusted
    height = subject_height(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    assert 1.7 < height < 1.9
    g = generic_human(height, osim.total_mass)
    hm = opensim_to_human(osim, walk, g)
    est = Estimator(g)
    eg = Estimate.stack([est.step(hm.q[i], hm.v[i], hm.a[i], None, hm.time[i]) for i in range(len(hm))])
    es = Estimator(osim).estimate(walk)
    mf, mc = measured_at_frames(osim, need(f"{GAIT}/subject01_walk1_grf.xml"), walk.time)

    def report(e):
        return validation_report({s: e.foot(s)[0] for s in SIDES}, {s: e.foot(s)[1] for s in SIDES}, mf, mc,
                                 osim.total_mass)

    rg, rs = report(eg), report(es)
    assert rg.total["vertical"].mae < 2.0 * rs.total["vertical"].mae + 5.0
    for side in SIDES:
        cg = rg.feet[side].components
        assert cg["vertical"].mae < 50.0 and cg["AP"].mae < 30.0 and cg["ML"].mae < 15.0
        assert cg["vertical"].r > 0.98
        assert rg.feet[side].cop.mean_mm < 100.0
    assert np.mean(eg.state == es.state) > 0.95
