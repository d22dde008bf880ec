"""Cross-check of cfmest's Pinocchio dynamics against MuJoCo (optional back end).

Same URDF, two independent parsers and dynamics engines: joint torques
(``mj_inverse`` vs Pinocchio RNEA), total ground wrench and total mass must
agree to 1e-6 relative (relative to the largest magnitude compared).
"""
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

from cfmest.method.dynamics import inverse_dynamics, total_wrench  # noqa: E402
from cfmest.backends.mujoco import HAVE_MUJOCO, MujocoModel  # noqa: E402
from conftest import GAIT, need  # noqa: E402

if not HAVE_MUJOCO:
    pytest.skip("mujoco is too old for the back end (no MjSpec)", allow_module_level=True)

RTOL = 1e-6
G = 9.80665


def assert_rel(actual, expected, rtol=RTOL):
    """``max|actual − expected| ≤ rtol · max|expected|``."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape
    scale = np.abs(expected).max()
    err = np.abs(actual - expected).max()
    assert err <= rtol * scale, f"relative difference {err / scale:.3g} > {rtol:g}"
    return err / scale


def random_state(model, n=10, seed=0):
    """q with 1-DoF joints within ±0.5 (rad or m), a random base pose for free flyers; v, a ~ N(0, 1)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.5, 0.5, (n, model.nq))
    if model.free_flyer:
        quat = rng.normal(size=(n, 4))
        q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)  # Pinocchio (x, y, z, w)
    return q, rng.normal(size=(n, model.nv)), rng.normal(size=(n, model.nv))


@pytest.fixture(scope="module")
def mj_gait(gait_adjusted):
    return MujocoModel.for_model(gait_adjusted)


@pytest.fixture(scope="module")
def mj_human(human):
    return MujocoModel.for_model(human)


@pytest.fixture(params=["gait", "human"])
def pair(request):
    if request.param == "gait":
        return request.getfixturevalue("gait_adjusted"), request.getfixturevalue("mj_gait")
    return request.getfixturevalue("human"), request.getfixturevalue("mj_human")


def test_cfmest_imports_without_mujoco():
    code = "import sys, cfmest, cfmest.model.model, cfmest.method.dynamics, cfmest.method.estimator; assert 'mujoco' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_model_setup(pair):
    model, mj = pair
    assert mj.free_flyer == model.free_flyer
    assert mj.model.nv == model.nv
    # gravity along -up, and up is +Y for both models
    np.testing.assert_allclose(model.up, [0, 1, 0])
    np.testing.assert_allclose(mj.model.opt.gravity, [0, -G, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.model.gravity.linear, [0, -G, 0], rtol=0, atol=1e-12)
    # total mass
    assert mj.total_mass == pytest.approx(model.total_mass, rel=RTOL)
    # massless links kept massless, nothing added to the model
    assert mj.massless_bodies
    ids = [mujoco.mj_name2id(mj.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in mj.massless_bodies]
    assert np.all(mj.model.body_mass[ids] == 0) and np.all(mj.model.body_inertia[ids] == 0)
    # only rigid-body dynamics
    off = mujoco.mjtDisableBit
    for bit in (off.mjDSBL_CONTACT, off.mjDSBL_LIMIT, off.mjDSBL_CONSTRAINT):
        assert mj.model.opt.disableflags & int(bit)
    assert not np.any(mj.model.dof_damping) and not np.any(mj.model.dof_armature) and not np.any(mj.model.dof_frictionloss)


def test_kinematics_match(pair):
    """Every link has the same world placement in both engines (the state map and the URDF import agree)."""
    model, mj = pair
    q, _, _ = random_state(model, 3, seed=5)
    for qi in q:
        pin.framesForwardKinematics(model.model, model.data, qi)
        mj.data.qpos[:] = mj.to_mujoco(qi)[0]
        mujoco.mj_kinematics(mj.model, mj.data)
        n = 0
        for fid, fr in enumerate(model.model.frames):
            if fr.type != pin.FrameType.BODY:
                continue
            b = mujoco.mj_name2id(mj.model, mujoco.mjtObj.mjOBJ_BODY, fr.name)
            assert b >= 0, fr.name
            np.testing.assert_allclose(mj.data.xpos[b], model.data.oMf[fid].translation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(mj.data.xmat[b].reshape(3, 3), model.data.oMf[fid].rotation, rtol=0, atol=1e-12)
            n += 1
        assert n >= 12


def test_free_flyer_velocity_and_acceleration_conversion(human, mj_human):
    """qvel/qacc of the free joint vs Pinocchio's base velocity and *classical* acceleration in world axes."""
    m, mj = human, mj_human
    q, v, a = random_state(m, 10, seed=7)
    b = mujoco.mj_name2id(mj.model, mujoco.mjtObj.mjOBJ_BODY, mj.root_body)
    res = np.zeros(6)
    for qi, vi, ai in zip(q, v, a):
        pin.forwardKinematics(m.model, m.data, qi, vi, ai)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        vel = pin.getVelocity(m.model, m.data, 1, frame)
        acc = pin.getClassicalAcceleration(m.model, m.data, 1, frame)
        qpos, qvel, qacc = mj.to_mujoco(qi, vi, ai)
        np.testing.assert_allclose(qpos[:3], qi[:3], atol=1e-15)
        np.testing.assert_allclose(qpos[3:7], np.r_[qi[6], qi[3:6]], atol=1e-15)  # (w, x, y, z)
        np.testing.assert_allclose(qvel[:3], vel.linear, atol=1e-12)  # world-frame linear velocity
        np.testing.assert_allclose(qvel[3:6], vi[3:6], atol=1e-15)  # local angular velocity
        np.testing.assert_allclose(qacc[:3], acc.linear, atol=1e-12)  # p̈, not the spatial acceleration
        # and MuJoCo's own view of the base motion after mj_inverse
        mj.data.qpos[:], mj.data.qvel[:], mj.data.qacc[:] = qpos, qvel, qacc
        mujoco.mj_inverse(mj.model, mj.data)
        mujoco.mj_rnePostConstraint(mj.model, mj.data)
        mujoco.mj_objectVelocity(mj.model, mj.data, mujoco.mjtObj.mjOBJ_XBODY, b, res, 0)
        np.testing.assert_allclose(res[3:], vel.linear, atol=1e-12)
        np.testing.assert_allclose(res[:3], vel.angular, atol=1e-12)
        mujoco.mj_objectAcceleration(mj.model, mj.data, mujoco.mjtObj.mjOBJ_XBODY, b, res, 0)
        np.testing.assert_allclose(res[3:] + mj.model.opt.gravity, acc.linear, atol=1e-10)  # cacc carries -g
        np.testing.assert_allclose(res[:3], acc.angular, atol=1e-10)


def test_inverse_dynamics_random(pair):
    model, mj = pair
    q, v, a = random_state(model, 10, seed=1)
    assert_rel(mj.inverse(q, v, a), inverse_dynamics(model, q, v, a))
    # single frame in, single frame out
    assert_rel(mj.inverse(q[0], v[0], a[0]), inverse_dynamics(model, q[0], v[0], a[0])[0])


def test_inverse_dynamics_static_weight(pair):
    """At rest, the vertical generalised force on the root balances the weight (free flyer: in the local frame)."""
    model, mj = pair
    q = pin.neutral(model.model)
    tau = mj.inverse(q, np.zeros(model.nv), np.zeros(model.nv))
    assert_rel(tau, inverse_dynamics(model, q, np.zeros(model.nv), np.zeros(model.nv))[0])
    iy = 1 if model.free_flyer else model.velocity_index("pelvis_ty")
    assert tau[iy] == pytest.approx(model.total_mass * G, rel=1e-12)


def test_total_wrench_random(pair):
    model, mj = pair
    q, v, a = random_state(model, 10, seed=2)
    W = total_wrench(model, q, v, a)
    f, m = mj.total_wrench(q, v, a)
    assert_rel(f, W.force)
    assert_rel(m, W.moment)
    f0, m0 = mj.total_wrench(q[0], v[0], a[0])
    assert f0.shape == m0.shape == (3,)


def test_total_wrench_free_flyer_two_ways(human, mj_human):
    """Free joint's qfrc_inverse and cfrc_int of the root body give the same wrench."""
    q, v, a = random_state(human, 10, seed=3)
    f1, m1 = mj_human.total_wrench(q, v, a, method="qfrc")
    f2, m2 = mj_human.total_wrench(q, v, a, method="cfrc")
    assert_rel(f2, f1, 1e-12)
    assert_rel(m2, m1, 1e-12)


@pytest.mark.filterwarnings("ignore:sample spacing is not uniform")
def test_inverse_dynamics_real_motion(gait_adjusted, mj_gait):
    from cfmest.motion.motion import motion_kinematics

    st = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"))
    q, v, a = st.q[:200], st.v[:200], st.a[:200]
    assert_rel(mj_gait.inverse(q, v, a), inverse_dynamics(gait_adjusted, q, v, a))
    W = total_wrench(gait_adjusted, q, v, a)
    f, m = mj_gait.total_wrench(q, v, a)
    assert_rel(f, W.force)
    assert_rel(m, W.moment)
