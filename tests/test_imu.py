"""Encoders + IMU instead of motion capture (must-show 3): observer identities and walk1 errors."""
from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from cfmest.errors import InputError
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.motion.sensors import (AdaptiveDifferentiator, ImuMount, ImuSample, ImuStateObserver, KalmanDifferentiator,
                        ObserverConfig, SensorNoise, synthesise)
from cfmest.method.replay import replay
from cfmest.motion.kinematics import FilterSpec
from cfmest.app.metrics import validation_report
from cfmest.motion.motion import motion_kinematics
from cfmest.app.pipeline import measured_at_frames
from conftest import GAIT, HAMNER, need

SIDES = ("left", "right")
EXACT = SensorNoise(0.0, 0.0, 0.0, 0.0, 0.0)
PELVIS_IMU = ImuMount("pelvis", pin.rpy.rpyToMatrix(0.1, -0.2, 1.5), [-0.17, 0.03, 0.0])  # on the sacrum, tilted
TRUNK_IMU = ImuMount("torso", pin.rpy.rpyToMatrix(0.0, 0.3, -1.5), [-0.10, 0.35, 0.0])


def test_adaptive_differentiator_finds_the_kalman_bandwidth():
    """On a signal that is the white-jerk model (x⃛ white, intensity S) plus white noise sigma, the measured
    bandwidth converges to the Kalman one, (S / (sigma^2 dt))^(1/6) / 2 pi, from a prior elsewhere."""
    dt, rng = 0.001, np.random.default_rng(3)
    sigma = np.array([1.0, 0.2])
    target = np.array([14.0, 30.0])  # Hz
    S = sigma ** 2 * dt * (2 * np.pi * target) ** 6
    jerk = rng.normal(0.0, 1.0, (6000, 2)) * np.sqrt(S / dt)
    x = np.cumsum(np.cumsum(np.cumsum(jerk, 0) * dt, 0) * dt, 0) * dt
    f = AdaptiveDifferentiator(2, dt, 20.0, 1.0)
    for i, y in enumerate(x + rng.normal(0.0, 1.0, x.shape) * sigma):
        f.push(y, sigma)
        if i == 100:
            np.testing.assert_array_equal(f.cutoff, [20.0, 20.0])  # the prior until the band-pass has settled
    np.testing.assert_allclose(f.cutoff, target, rtol=0.15)


def test_kalman_differentiator_tracks_a_parabola_and_filters_noise():
    dt = 0.001
    kf = KalmanDifferentiator(2, dt, 20.0)
    t = np.arange(2000) * dt
    x = np.stack([3.0 * t ** 2 - t + 0.5, -2.0 * t ** 2], 1)
    for y in x:
        out = kf.push(y)
    assert np.allclose(out[0], x[-1], atol=1e-8)
    assert np.allclose(out[1], [6 * t[-1] - 1, -4 * t[-1]], atol=1e-6)
    assert np.allclose(out[2], [6.0, -4.0], atol=1e-4)
    kf = KalmanDifferentiator(1, dt, 20.0)
    noise = np.random.default_rng(0).normal(0, 1.0, 5000)
    est = np.array([kf.push([n])[0, 0] for n in noise])
    assert est[500:].std() < 0.5


@pytest.fixture(scope="module")
def walk(gait_adjusted):
    warnings.simplefilter("ignore")
    st = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"), FilterSpec(None))
    mf, mc = measured_at_frames(gait_adjusted, need(f"{GAIT}/subject01_walk1_grf.xml"), st.time)
    return st, mf, mc


def _sub(st, n):
    from cfmest.motion.motion import MotionState

    return MotionState(st.time[:n], st.c[:n], st.cd[:n], st.cdd[:n], st.q[:n], st.v[:n], st.a[:n])


def test_observer_reproduces_orientation_joints_and_ground_contact(gait_adjusted, walk):
    st = _sub(walk[0], 200)
    m = gait_adjusted
    log = synthesise(m, st, PELVIS_IMU, EXACT)
    obs = ImuStateObserver(m, PELVIS_IMU, 0.001, ObserverConfig(), log.base_position[0])
    rot = [m.cmap.index(n) for n in ("pelvis_tilt", "pelvis_list", "pelvis_rotation")]
    joints = [m.cmap.index(n) for n in obs.encoder_names]
    for i in range(len(log)):
        s = obs.update(log.angles[i], log.imu(i), log.velocities[i])
        assert np.allclose(s.c[rot], st.c[i, rot], atol=1e-9)
        assert np.allclose(s.c[joints], st.c[i, joints], atol=1e-12)
        assert np.allclose(s.v[3:6], st.v[i, 3:6], atol=1e-9)  # pelvis rotation rates from the gyro
        # the lower foot's lowest sole point is on the ground
        pin.forwardKinematics(m.model, m.data, s.q)
        low = min(np.min((f.geometry.sole @ (m.data.oMi[f.joint_id] * f.placement).rotation.T
                          + (m.data.oMi[f.joint_id] * f.placement).translation) @ m.up) for f in m.feet.values())
        assert low == pytest.approx(m.ground_height, abs=1e-9)
    with pytest.raises(InputError, match="specific force"):
        obs.update(log.angles[0], ImuSample(log.orientation[0], log.gyro[0], None))


def test_estimate_does_not_depend_on_the_base_velocity(gait_adjusted, walk):
    """Galilean invariance: the no-slip and the integrated base velocities give the same loads."""
    st = _sub(walk[0], 400)
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    log = synthesise(gait_adjusted, st, PELVIS_IMU)
    e1, s1 = replay(est, log, ObserverConfig(velocity="no_slip"), True, stream=False)
    e2, s2 = replay(est, log, ObserverConfig(velocity="imu", leak=0.2), True, stream=False)
    assert max(np.abs(a.v[:3] - b.v[:3]).max() for a, b in zip(s1, s2)) > 0.01  # the velocities differ
    np.testing.assert_array_equal(e1.state, e2.state)
    assert np.allclose(e1.force, e2.force, atol=1e-6)
    assert np.allclose(e1.joint_moments[:, 6:], e2.joint_moments[:, 6:], atol=1e-6)


def test_observer_momentum_rate_is_exact_with_perfect_sensors(gait_adjusted, walk):
    """Told that its sensors are perfect (bandwidth at its maximum), the observer gives the total wrench of the
    exact kinematics to within that filter's own distortion: the momentum it builds from encoder rates, gyro and
    accelerometer is the true one, and the base accelerations reproduce its rate."""
    st = _sub(walk[0], 450)
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    e0 = est.estimate(st)
    log = synthesise(gait_adjusted, st, PELVIS_IMU, EXACT)
    e, states = replay(est, log, ObserverConfig(noise=EXACT), True, stream=False)
    late = slice(300, None)  # once the band power is measured
    err = np.abs(e.total_force - e0.total_force)[late]
    assert err.mean(0).max() < 0.5 and err.max() < 3.0
    m, d = gait_adjusted.model, gait_adjusted.model.createData()
    dk = [pin.computeCentroidalMomentumTimeVariation(m, d, s.q, s.v, s.a).angular
          - pin.computeCentroidalMomentumTimeVariation(m, d, st.q[i], st.v[i], st.a[i]).angular
          for i, s in enumerate(states) if i >= 300]
    assert np.abs(dk).mean() < 0.2  # N m: the moment about the centre of mass
    np.testing.assert_array_equal(e.state[late], e0.state[late])


def _report(m, e, mf, mc):
    return validation_report({s: e.foot(s)[0] for s in SIDES}, {s: e.foot(s)[1] for s in SIDES}, mf, mc, m.total_mass)


def _vector_error(e, mf):
    return [float(np.mean(np.linalg.norm(e.foot(s)[0] - mf[s], axis=1))) for s in SIDES]


@pytest.fixture(scope="module")
def mocap(gait_adjusted, walk):
    st, mf, mc = walk
    e = Estimator(gait_adjusted, EstimatorConfig(mode="paper")).estimate(st)
    return e, _report(gait_adjusted, e, mf, mc)


def test_pelvis_imu_and_encoders_within_1_5x_of_motion_capture(gait_adjusted, walk, mocap):
    """Must-show 3: synthesised encoder angles+velocities and a pelvis IMU (noise: SensorNoise()), no pelvis
    position; foot loads against the measured GRF beside the motion-capture input's (docs/exoskeleton.md):
    AP, vertical and ML within 1.5x on both feet."""
    st, mf, mc = walk
    e0, r0 = mocap
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    ratios, vector = [], []
    for seed in range(5):  # realisations of the same sensor noise
        log = synthesise(gait_adjusted, st, PELVIS_IMU, SensorNoise(), seed=seed)
        e, _ = replay(est, log, ObserverConfig(), use_velocities=True, stream=False)
        r = _report(gait_adjusted, e, mf, mc)
        ratios.append([r.feet[s].components[c].mae / r0.feet[s].components[c].mae
                       for s in SIDES for c in ("AP", "vertical", "ML")])
        vector.append([a / b for a, b in zip(_vector_error(e, mf), _vector_error(e0, mf))])
        assert np.mean(e.state == e0.state) > 0.98
    ratios, vector = np.array(ratios), np.array(vector)
    assert np.all(ratios.mean(axis=0) <= 1.5), ratios.mean(axis=0)  # within 1.5x over the noise
    assert np.all(ratios <= 1.6), ratios  # and no realisation far off
    assert np.all(vector.mean(axis=0) <= 1.5)


def test_adaptive_bandwidth_follows_the_task_on_running():
    """The calibration trial (Hamner running, another subject and task): with the bandwidths it measures, the
    observer's total force is closer to the exact kinematics' than with the fixed prior bandwidth (vertical much
    closer: the impacts of running need more than 20 Hz)."""
    from cfmest.model.model import Model

    m = Model.from_osim(need(f"{HAMNER}/subject02_RRA_Adjusted.osim"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one duplicated frame in the file
        st = motion_kinematics(m, need(f"{HAMNER}/rra_run_1_Kinematics_q.sto"), FilterSpec(None))
    est = Estimator(m, EstimatorConfig(mode="paper"))
    f0 = est.estimate(st).total_force
    log = synthesise(m, st, PELVIS_IMU, SensorNoise(), seed=1)
    err = {}
    for adapt in (True, False):
        e, _ = replay(est, log, ObserverConfig(adapt=adapt), True, stream=False)
        err[adapt] = np.abs(e.total_force - f0)[100:].mean(0)
    assert err[True][1] < 0.7 * err[False][1]
    assert np.all(err[True] <= 1.05 * err[False])
    assert err[True][1] < 0.05 * m.total_mass * 9.80665


def test_other_sensor_options_cost_what_the_docs_say(gait_adjusted, walk, mocap):
    """Trunk IMU, encoder angles only, and no accelerometer (no-slip): each runs on walk1 and stays within
    the bound documented in docs/exoskeleton.md (they cost more than the pelvis IMU with velocities)."""
    st, mf, mc = walk
    _, r0 = mocap
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    bw = gait_adjusted.total_mass * 9.80665
    trunk = synthesise(gait_adjusted, st, TRUNK_IMU, SensorNoise(), seed=2)
    pelvis = synthesise(gait_adjusted, st, PELVIS_IMU, SensorNoise(), seed=1)
    rt = _report(gait_adjusted, replay(est, trunk, ObserverConfig(), True, stream=False)[0], mf, mc)
    ra = _report(gait_adjusted, replay(est, pelvis, ObserverConfig(), False, stream=False)[0], mf, mc)
    rn = _report(gait_adjusted, replay(est, pelvis, ObserverConfig("no_slip"), True, stream=False)[0], mf, mc)
    for side in SIDES:
        v0 = r0.feet[side].components["vertical"].mae
        assert rt.feet[side].components["vertical"].mae < 2.5 * v0
        assert ra.feet[side].components["vertical"].mae < 6.0 * v0
    assert rt.total["vertical"].mae < 0.03 * bw
    assert rn.total["vertical"].mae < 0.3 * bw


def test_free_flyer_observer_on_the_generic_human(gait_adjusted, walk, human):
    """The same observer on a free-flyer model: orientation and joints exact, loads close to the true state's."""
    from cfmest.method.estimator import Estimate
    from cfmest.motion.retarget import opensim_to_human

    hm = opensim_to_human(gait_adjusted, _sub(walk[0], 300), human)
    mount = ImuMount("middle_pelvis", pin.rpy.rpyToMatrix(0.0, 0.2, 0.4), [-0.12, 0.0, 0.0])
    log = synthesise(human, hm, mount, EXACT)
    est = Estimator(human, EstimatorConfig(mode="paper"))
    e, states = replay(est, log, ObserverConfig(), use_velocities=True)
    for s, q in zip(states, hm.q):
        assert np.allclose(pin.Quaternion(s.q[3:7]).toRotationMatrix(), pin.Quaternion(q[3:7]).toRotationMatrix(), atol=1e-9)
        assert np.allclose(s.q[7:], q[7:], atol=1e-12)
    ref = Estimate.stack([est.step(hm.q[i], hm.v[i], hm.a[i], None, hm.time[i]) for i in range(len(hm))])
    late = slice(100, None)  # after the filters' start-up
    assert np.mean(np.abs(e.total_force[late] - ref.total_force[late])) < 15.0


def test_no_compiled_code_is_loaded_inside_the_control_loop():
    """The observer loads every compiled kernel it uses when it is made: in a fresh process, 600
    samples (past the ~0.26 s after which the bandwidths first adapt) load none (a load is a
    ~5 ms tick: it was the one slow tick of examples/controller_loop.py)."""
    import subprocess
    import sys

    code = """
import numpy as np, pinocchio as pin, numba
from cfmest.model.human import generic_human, lowest_sole_heights
from cfmest.motion.retarget import HumanMotion
from cfmest.motion import sensors as S
model = generic_human(1.75, 70.0)
n, rate = 600, 1000.0
t = np.arange(n) / rate
q = np.tile(pin.neutral(model.model), (n, 1)); v = np.zeros((n, model.nv)); a = np.zeros((n, model.nv))
j = model.model.joints[model.model.getJointId("right_hip_Z")]
w = 2 * np.pi
q[:, j.idx_q], v[:, j.idx_v], a[:, j.idx_v] = 0.1 * np.sin(w * t), 0.1 * w * np.cos(w * t), -0.1 * w * w * np.sin(w * t)
q[:, 1] = 1.0
q[:, 1] -= lowest_sole_heights(model, q[:1]).min()
mount = S.ImuMount("middle_pelvis", np.eye(3), [-0.12, 0.0, 0.0])
hw = S.synthesise(model, HumanMotion(t, q, v, a), mount, S.SensorNoise(), seed=0)
obs = S.ImuStateObserver(model, mount, 1.0 / rate, S.ObserverConfig(), hw.base_position[0])
disp = {k: f for k, f in vars(S).items() if isinstance(f, numba.core.registry.CPUDispatcher)}
before = {k: len(f.overloads) for k, f in disp.items()}
for i in range(n):
    obs.update(hw.angles[i], hw.imu(i), hw.velocities[i], hw.time[i])
loaded = [k for k, f in disp.items() if len(f.overloads) != before[k]]
print("LOADED", loaded)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "LOADED []" in out, out
