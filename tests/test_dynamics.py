"""Total wrench and inverse dynamics: physics identities and OpenSim 4.6's own inverse dynamics."""
import numpy as np
import pinocchio as pin

from cfmest.method.dynamics import inverse_dynamics, rnea_root_wrench, total_wrench
from cfmest.app.inverse_dynamics import run_inverse_dynamics
from cfmest.osim.storage import read_storage
from cfmest.motion.kinematics import FilterSpec
from conftest import GAIT, need


def _random_state(model, n, seed=0):
    rng = np.random.default_rng(seed)
    if model.free_flyer:
        q = np.array([pin.randomConfiguration(model.model, -np.ones(model.nq), np.ones(model.nq)) for _ in range(n)])
    else:
        q = rng.uniform(-0.5, 0.5, (n, model.nq))
    return q, rng.normal(size=(n, model.nv)), rng.normal(size=(n, model.nv))


def test_centroidal_equals_free_flyer_rnea(human):
    """Eq. 1 two ways: centroidal momentum rate vs rnea(q, v, a)[:6] mapped to the world."""
    q, v, a = _random_state(human, 20)
    W = total_wrench(human, q, v, a)
    R = rnea_root_wrench(human, q, v, a)
    scale = np.abs(W.force).max()
    np.testing.assert_allclose(W.force, R.force, atol=1e-9 * scale)
    np.testing.assert_allclose(W.moment_about(R.point), R.moment, atol=1e-9 * scale)


def test_static_total_force_is_weight(gait_adjusted, human):
    for m in (gait_adjusted, human):
        q = pin.neutral(m.model)
        W = total_wrench(m, q, np.zeros(m.nv), np.zeros(m.nv))
        np.testing.assert_allclose(W.force[0], m.total_mass * 9.80665 * m.up, rtol=1e-12)


def test_total_wrench_balances_fixed_base_root(gait_adjusted):
    """Applying the total wrench to the pelvis leaves no residual on the six ground→pelvis coordinates."""
    m = gait_adjusted
    q, v, a = _random_state(m, 5, seed=3)
    W = total_wrench(m, q, v, a)
    tau = inverse_dynamics(m, q, v, a, {"pelvis": (W.force, W.point, W.moment)})
    root = [m.model.joints[m.model.getJointId(n)].idx_v for n in
            ("pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_tilt", "pelvis_list", "pelvis_rotation")]
    assert np.abs(tau[:, root]).max() < 1e-9 * np.abs(W.force).max()
    # and without it, the residuals are the wrench (so the check above is not vacuous)
    tau0 = inverse_dynamics(m, q, v, a)
    assert np.abs(tau0[:, root]).max() > 10.0


def test_id_matches_opensim46():
    """Must show 2 of the foundation issue: cfmest id vs OpenSim 4.6 InverseDynamicsTool."""
    from cfmest.model.model import Model

    m = Model.from_osim(need(f"{GAIT}/subject01_simbody.osim"))
    ref = read_storage(need(f"{GAIT}/inverse_dynamics_opensim46.sto"))
    for spec, tol in ((FilterSpec(6.0, 3, "opensim"), 0.5), (FilterSpec(6.0, 4, "butter"), 3.0)):
        out = run_inverse_dynamics(m, need(f"{GAIT}/subject01_walk1_ik.mot"), need(f"{GAIT}/subject01_walk1_grf.xml"), spec)
        np.testing.assert_allclose(out.time, ref.time, atol=1e-6)
        for side in "rl":
            for c in ("hip_flexion", "hip_adduction", "knee_angle", "ankle_angle"):
                col = f"{c}_{side}_moment"
                a, b = out.column(col), ref.column(col)
                rms_pct = 100 * np.sqrt(np.mean((a - b) ** 2)) / np.ptp(b)
                assert rms_pct <= tol, (spec, col, rms_pct)
                assert np.corrcoef(a, b)[0, 1] >= 0.997, (spec, col)


def test_estimator_total_wrench_is_the_centroidal_one(gait_adjusted, human):
    """The estimator takes eq. 1 from RNEA's root-joint forces; it must equal the centroidal momentum rate."""
    from cfmest.method.estimator import Estimator

    for m in (gait_adjusted, human):
        q, v, a = _random_state(m, 6, seed=7)
        W = total_wrench(m, q, v, a)
        est = Estimator(m)
        for i in range(len(q)):
            e = est.step(q[i], v[i], a[i])
            scale = np.abs(W.force[i]).max()
            np.testing.assert_allclose(e.total_force, W.force[i], atol=1e-9 * scale)
            np.testing.assert_allclose(e.total_moment, W.moment_about(np.zeros((1, 3)))[i], atol=1e-9 * scale)


def test_kernel_inputs_equal_pinocchio_frame_changes(gait_adjusted, human):
    """The kernel's total wrench and foot Jacobians, made from ``data.f``, ``data.oMi`` and ``data.J``
    (kernel.pinocchio_inputs), equal Pinocchio's own ``oMi.act(f)`` and
    ``getJointJacobian(..., LOCAL_WORLD_ALIGNED)`` (and the finite-difference foot velocity)."""
    from cfmest.method.estimator import Estimator

    from cfmest.model.model import Model

    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    landing = Model.from_osim(need("opensim-models-zoo/ToyLandingModel.osim"))  # two trees: pelvis and platform
    assert sum(landing.model.parents[j] == 0 for j in range(1, landing.model.njoints)) == 2
    for m in (gait_adjusted, human, landing):
        q, v, a = _random_state(m, 8, seed=11)
        x = Estimator(m).frame_inputs(q, v, a)
        d = m.model.createData()
        roots = [j for j in range(1, m.model.njoints) if m.model.parents[j] == 0]
        for i in range(len(q)):
            pin.rnea(m.model, d, q[i], v[i], a[i])
            pin.computeJointJacobians(m.model, d, q[i])
            w = sum((d.oMi[r].act(d.f[r]) for r in roots[1:]), d.oMi[roots[0]].act(d.f[roots[0]]))
            np.testing.assert_allclose(x.wrench[i], w.vector, atol=1e-12 * np.abs(w.vector).max())
            for s, side in enumerate(("left", "right")):
                jid = m.feet[side].joint_id
                J = pin.getJointJacobian(m.model, d, jid, lwa)
                np.testing.assert_allclose(x.jacobian[i, s], J, atol=1e-12 * max(1.0, np.abs(J).max()))
                np.testing.assert_allclose(x.placement[i, s], d.oMi[jid].np, atol=0)
                # the linear rows are the velocity of the joint's origin: finite differences of its position
                h = 1e-7
                d2 = m.model.createData()
                pin.forwardKinematics(m.model, d2, pin.integrate(m.model, q[i], h * v[i]))
                p1 = d2.oMi[jid].translation
                fd = (p1 - d.oMi[jid].translation) / h
                np.testing.assert_allclose(x.jacobian[i, s, :3] @ v[i], fd, atol=1e-5 * max(1.0, np.abs(fd).max()))
