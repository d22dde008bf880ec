"""The estimator (issue: Algorithm 1): synthetic exactness, balance, invariance, single support and flight."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from reference.central_axis import central_axis
from cfmest.model.convert import convert, to_urdf_string
from reference.ddcs import ddcs
from cfmest.method.dynamics import inverse_dynamics
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.motion.kinematics import FilterSpec
from cfmest.model.model import Model
from cfmest.motion.motion import motion_kinematics
from cfmest.method.support import Support
from conftest import GAIT, HAMNER, need

RRA = f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"


@pytest.fixture(scope="module")
def walk(gait_adjusted):
    state = motion_kinematics(gait_adjusted, need(RRA), FilterSpec(None))
    return state, Estimator(gait_adjusted, EstimatorConfig(mode="paper")).estimate(state)


# ---------------------------------------------------------------- 1. synthetic exactness
def _family(rng):
    """Two foot forces from the method's family, built from M, N, O and the DDCS balance (eq. 8)."""
    A, B = np.array([0.0, 0, -0.1]), np.array([0.25, 0, -0.12])
    C, D = np.array([0.35, 0, 0.1]), np.array([0.6, 0, 0.13])
    a_true = rng.uniform(0.02, 0.23)
    M = A + a_true * (B - A) / np.linalg.norm(B - A)
    s_true = rng.uniform(0.05, 0.95)
    N = C + s_true * (D - C)
    mu = rng.uniform(0.1, 0.9)
    O = M + mu * (N - M)
    ell = np.linalg.norm(N - M)
    X = (M - O) / np.linalg.norm(M - O)
    tilt = rng.uniform(-0.3, 0.3)  # plane Π through MN, tilted from the vertical
    Y = np.cross(X, np.array([0, 1.0, 0]))
    Y /= np.linalg.norm(Y)
    Z = np.cross(X, Y)
    Y, Z = np.cos(tilt) * Y + np.sin(tilt) * Z, -np.sin(tilt) * Y + np.cos(tilt) * Z
    FX, FZ = rng.uniform(-150, 150), -rng.uniform(400, 900) * np.sign(Z[1])
    f = FX * X + FZ * Z
    pitch = rng.uniform(-0.02, 0.02)
    T = pitch * f  # moment about O, parallel to f: O is on the central axis
    k_true = rng.uniform(-2, 3)
    FLZ, FRZ = FZ * (1 - mu), FZ * mu
    FLY = (T @ Z) / ell
    fL = k_true * FX * X + FLY * Y + FLZ * Z
    fR = (1 - k_true) * FX * X - FLY * Y + FRZ * Z
    return dict(A=A, B=B, C=C, D=D, a=a_true, k=k_true, M=M, N=N, O=O, f=f, tau_O=T, fL=fL, fR=fR, X=X)


@pytest.mark.parametrize("seed", range(20))
def test_ddcs_reproduces_its_family(seed):
    w = _family(np.random.default_rng(seed))
    # balance of the generated pair (independent of the DDCS code): forces and moments about O
    np.testing.assert_allclose(w["fL"] + w["fR"], w["f"], rtol=1e-12)
    mom = np.cross(w["M"] - w["O"], w["fL"]) + np.cross(w["N"] - w["O"], w["fR"])
    resid = w["tau_O"] - mom
    np.testing.assert_allclose(resid, (w["tau_O"] @ w["X"]) * w["X"], atol=1e-9 * np.abs(w["tau_O"]).max() + 1e-12)
    # the DDCS from the total wrench alone, at the true a and k
    p_axis, T = central_axis(w["f"], w["tau_O"], w["O"])
    cand = ddcs(np.array([w["a"]]), w["f"], p_axis, T, w["A"], w["B"], w["C"], w["D"])
    assert cand.feasible[0]
    fL, fR = cand.forces(np.array([w["k"]]))
    scale = np.linalg.norm(w["f"])
    np.testing.assert_allclose(fL[0], w["fL"], atol=1e-9 * scale)
    np.testing.assert_allclose(fR[0], w["fR"], atol=1e-9 * scale)
    np.testing.assert_allclose(cand.N[0], w["N"], atol=1e-12)
    np.testing.assert_allclose(cand.residual[0], resid, atol=1e-9 * scale)


def test_grid_minimum_equals_brute_force_rnea(gait_adjusted, walk):
    """E*(a) on the estimator's grid vs a 2-D brute force over (a, k) with full RNEA and point forces."""
    state, est = walk
    m = gait_adjusted
    i = int(np.flatnonzero((est.state == Support.DOUBLE) & ~est.projected)[5])
    cfg = EstimatorConfig(mode="paper", grid_points=60, refine=False)
    e = Estimator(m, cfg).step(state.q[i], state.v[i], state.a[i], state.c[i])
    # brute force: for each (a, k), forces at M, N applied through RNEA (no Jacobians)
    f, tau_o = e.total_force, e.total_moment
    p_axis, T = central_axis(f, tau_o, np.zeros(3))
    pin.framesForwardKinematics(m.model, m.data, state.q[i])
    pts = {}
    for side in ("left", "right"):
        foot = m.feet[side]
        oMf = m.data.oMf[foot.frame_id]
        pts[side] = [oMf.act(foot.geometry.heel), oMf.act(foot.geometry.toe)]
    A, B, C, D = (p - (p @ m.up) * m.up for p in (*pts["left"], *pts["right"]))
    L = np.linalg.norm(B - A)
    weights = Estimator(m, EstimatorConfig(mode="paper")).weights
    names = list(weights)
    idx = [m.coordinates.index(n) for n in names]
    w = np.array([weights[n] for n in names])
    def energies(a, ks):
        cand = ddcs(np.array([a]), f, p_axis, T, A, B, C, D)
        if not cand.feasible[0]:
            return None
        n_k = len(ks)
        fL, fR = cand.forces(ks)
        zero = np.zeros((n_k, 3))
        loads = {m.feet["left"].geometry.body: (fL, np.repeat(cand.M, n_k, 0), zero),
                 m.feet["right"].geometry.body: (fR, np.repeat(cand.N, n_k, 0), zero)}
        rep = lambda x: np.repeat(x[None], n_k, 0)  # noqa: E731
        tau = inverse_dynamics(m, rep(state.q[i]), rep(state.v[i]), rep(state.a[i]), loads)
        tc = m.coordinate_forces(rep(state.c[i]), tau)[:, idx]
        return (w * tc ** 2).sum(1)

    best = (np.inf, None, None)
    ks = np.linspace(-4, 5, 181)
    from reference.ddcs import boundary_candidates

    for a in np.concatenate([np.linspace(0, L, 60), boundary_candidates(f, p_axis, A, B, C, D)]):
        E = energies(a, ks)
        if E is None:
            continue
        j = int(np.argmin(E))
        if E[j] < best[0]:
            best = (E[j], a, ks[j])
    assert best[1] is not None
    # same a (same grid), and the closed-form k* beats the brute-force k grid by at most its resolution
    assert e.a == pytest.approx(best[1], abs=1e-12)
    assert e.energy <= best[0] * (1 + 1e-9)
    assert abs(e.k - best[2]) <= (ks[1] - ks[0])
    # and the estimator's E (Jacobian transport) equals full RNEA's at its own (a, k*)
    assert e.energy == pytest.approx(energies(e.a, np.array([e.k]))[0], rel=1e-9)


def test_refinement_converges(gait_adjusted, walk):
    """Default grid: refining further changes E by < 1e-6 relative."""
    state, est = walk
    frames = np.flatnonzero(est.state == Support.DOUBLE)[::15]
    fine = Estimator(gait_adjusted, EstimatorConfig(mode="paper", grid_points=2000, refine_points=41, refine_rounds=8))
    worst = 0.0
    for i in frames:
        e0 = est.energy[i]
        e1 = fine.step(state.q[i], state.v[i], state.a[i], state.c[i]).energy
        assert e1 <= e0 * (1 + 1e-12)
        worst = max(worst, (e0 - e1) / e0)
    assert worst <= 1e-6, worst


# ---------------------------------------------------------------- 2. balance
def test_balance_every_frame(walk):
    state, est = walk
    loaded = est.state != Support.FLIGHT
    tot = est.force.sum(axis=1)
    scale = np.linalg.norm(est.total_force, axis=1)
    assert np.all(np.linalg.norm(tot - est.total_force, axis=1)[loaded] <= 1e-9 * scale[loaded])
    # moment residual: zero in single support, T_X X − shift × f in double support, nothing else
    ss = (est.state == Support.LEFT) | (est.state == Support.RIGHT)
    mscale = np.linalg.norm(est.total_moment, axis=1) + scale * 1.0
    assert np.all(np.linalg.norm(est.residual[ss], axis=1) <= 1e-9 * mscale[ss])
    ds = np.flatnonzero(est.state == Support.DOUBLE)
    assert len(ds) > 100
    for i in ds:
        f, M, N = est.total_force[i], est.cop[i, 0], est.cop[i, 1]
        X = (M - N) / np.linalg.norm(M - N)
        _, T = central_axis(f, est.total_moment[i], np.zeros(3))
        expected = (T @ X) * X - np.cross(est.shift[i], f)
        assert np.linalg.norm(est.residual[i] - expected) <= 1e-9 * mscale[i]
        assert np.all(np.isfinite(est.cop[i]))


# ---------------------------------------------------------------- 4. single support and flight
def test_single_support_is_exact(walk):
    _, est = walk
    ss = np.flatnonzero((est.state == Support.LEFT) | (est.state == Support.RIGHT))
    assert len(ss) > 100
    for i in ss:
        side = 0 if est.state[i] == Support.LEFT else 1
        f, p, tfree = est.force[i, side], est.cop[i, side], est.free_moment[i, side]
        np.testing.assert_allclose(f, est.total_force[i], rtol=1e-12)
        assert np.all(est.force[i, 1 - side] == 0)
        assert abs(p[1]) < 1e-12  # on the ground plane (y = 0)
        assert np.linalg.norm(tfree[[0, 2]]) < 1e-9 * np.linalg.norm(est.total_moment[i])  # about the up axis only
        np.testing.assert_allclose(np.cross(p, f) + tfree, est.total_moment[i], atol=1e-9 * np.linalg.norm(est.total_moment[i]))


def test_flight_is_exact(human):
    """A free-falling body needs no ground force: flight, zero loads."""
    q = pin.neutral(human.model)
    v = np.zeros(human.nv)
    a = np.zeros(human.nv)
    a[:3] = human.model.gravity.linear  # base in free fall (local = world at neutral)
    e = Estimator(human, EstimatorConfig(mode="paper")).step(q, v, a)
    assert e.state == Support.FLIGHT
    assert np.all(e.force == 0) and np.all(e.free_moment == 0)
    assert np.linalg.norm(e.total_force) < 1e-9


# ---------------------------------------------------------------- 3. invariance
def _human_double_support_state(human):
    """A standing pose of the human (feet flat, both planted), with some motion."""
    rng = np.random.default_rng(4)
    q = pin.neutral(human.model)
    pin.framesForwardKinematics(human.model, human.data, q)
    lowest = min(human.data.oMf[f.frame_id].act(p)[1] for f in human.feet.values() for p in f.geometry.sole)
    q[1] -= lowest  # soles on the ground plane
    v = np.zeros(human.nv)
    a = 0.3 * rng.normal(size=human.nv)
    a[:6] *= 0.3
    return q, v, a


def test_invariance_rotation_translation(human):
    q, v, a = _human_double_support_state(human)
    est = Estimator(human, EstimatorConfig(mode="paper"))
    e0 = est.step(q, v, a)
    assert e0.state == Support.DOUBLE
    for angle, shift in ((0.7, np.array([0.3, 0.0, -1.2])), (-2.0, np.array([-5.0, 0.0, 2.0]))):
        R = pin.utils.rpyToMatrix(0.0, angle, 0.0)  # about the up axis (Y)
        base = pin.XYZQUATToSE3(q[:7])
        moved = pin.SE3(R, shift) * base
        q2 = q.copy()
        q2[:7] = pin.SE3ToXYZQUAT(moved)
        e = est.step(q2, v, a)  # v, a are in the base frame: unchanged
        assert e.state == e0.state
        scale = np.abs(e0.force).max()
        np.testing.assert_allclose(e.force, e0.force @ R.T, atol=1e-8 * scale)
        np.testing.assert_allclose(e.cop, e0.cop @ R.T + shift, atol=1e-8)
        np.testing.assert_allclose(e.free_moment, e0.free_moment @ R.T, atol=1e-8 * scale)
        assert e.a == pytest.approx(e0.a, abs=1e-8) and e.k == pytest.approx(e0.k, abs=1e-8)
        np.testing.assert_allclose(e.joint_moments[6:], e0.joint_moments[6:], atol=1e-8 * scale)


def test_invariance_translation_converted_model(gait_adjusted, walk):
    """Translating the pelvis (tx, tz) translates every estimate, on the converted OpenSim model."""
    state, est = walk
    m = gait_adjusted
    e = Estimator(m, EstimatorConfig(mode="paper"))
    ix, iz = m.coordinates.index("pelvis_tx"), m.coordinates.index("pelvis_tz")
    for i in np.flatnonzero(est.state == Support.DOUBLE)[::40]:
        c = state.c[i].copy()
        c[ix] += 2.5
        c[iz] -= 0.7
        q, v, a = m.state(c, state.cd[i], state.cdd[i])
        f = e.step(q, v, a, c)
        np.testing.assert_allclose(f.force, est.force[i], atol=1e-8 * np.abs(est.force[i]).max())
        np.testing.assert_allclose(f.cop, est.cop[i] + np.array([2.5, 0, -0.7]), atol=1e-8)


def test_mirror_symmetry(tmp_path, walk):
    """A mirrored model with mirrored names gives mirrored estimates, left and right exchanged."""

    from mirror import S, mirror_sidecar, mirror_urdf, swap

    state, est = walk
    conv = convert(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    (tmp_path / "m.urdf").write_text(mirror_urdf(to_urdf_string(conv)))
    side = mirror_sidecar(conv.sidecar())
    mm = Model.from_urdf(tmp_path / "m.urdf", side)
    orig = Model.from_osim(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    perm = [orig.coordinates.index(swap(n)) for n in mm.coordinates]
    exact = EstimatorConfig(mode="paper", refine_rounds=8)  # the grid lies on the left sole: mirror-exact only at convergence
    em = Estimator(mm, exact)
    eo = Estimator(orig, exact)
    frames = np.flatnonzero(est.state == Support.DOUBLE)[::30].tolist() + np.flatnonzero(est.state == Support.LEFT)[::100].tolist()
    for i in frames:
        c, cd, cdd = state.c[i][perm], state.cd[i][perm], state.cdd[i][perm]
        q, v, a = mm.state(c, cd, cdd)
        e = em.step(q, v, a, c)
        e0 = eo.step(state.q[i], state.v[i], state.a[i], state.c[i])
        assert int(e.state) == {1: 2, 2: 1, 3: 3}[int(e0.state)]
        scale = np.abs(e0.force).max()
        np.testing.assert_allclose(e.force[::-1], e0.force @ S, atol=1e-8 * scale)
        loaded = np.isfinite(e0.cop[:, 0])
        np.testing.assert_allclose(e.cop[::-1][loaded], (e0.cop @ S)[loaded], atol=1e-8)
        np.testing.assert_allclose(e.free_moment[::-1], -e0.free_moment @ S, atol=1e-8 * scale)


# ---------------------------------------------------------------- 6. other models
def test_runs_on_hamner_with_arms_no_double_support():
    m = Model.from_osim(need(f"{HAMNER}/subject02_RRA_Adjusted.osim"))
    state = motion_kinematics(m, need(f"{HAMNER}/rra_run_1_Kinematics_q.sto"), FilterSpec(None))
    est = Estimator(m, EstimatorConfig(mode="paper")).estimate(state)
    loaded = est.state != Support.FLIGHT
    assert loaded.sum() > 400 and (~loaded).sum() > 50
    # running has no double support: planted-feet gating must not invent it
    assert (est.state == Support.DOUBLE).sum() <= 0.02 * loaded.sum()
    np.testing.assert_allclose(est.force.sum(1)[loaded], est.total_force[loaded], rtol=1e-9, atol=1e-9)


def test_runs_on_free_flyer_human(human):
    q, v, a = _human_double_support_state(human)
    e = Estimator(human, EstimatorConfig(mode="paper")).step(q, v, a)
    assert e.state == Support.DOUBLE and np.all(np.isfinite(e.force))
    np.testing.assert_allclose(e.force.sum(0), e.total_force, rtol=1e-9)
    assert 0 < e.force[0, 1] < e.total_force[1] and 0 < e.force[1, 1] < e.total_force[1]


def test_step_result_is_an_ordinary_frozen_frame_estimate(human):
    """step builds its FrameEstimate without the frozen __init__ (FrameEstimate._of): the same
    object as the constructor makes, still frozen, and replace() works on it."""
    import dataclasses

    import pinocchio as pin

    from cfmest.method.estimator import FrameEstimate

    q = pin.neutral(human.model)
    e = Estimator(human, EstimatorConfig(mode="paper")).step(q, np.zeros(human.nv), np.zeros(human.nv), time=0.5)
    values = [getattr(e, f.name) for f in dataclasses.fields(FrameEstimate)]
    ref = FrameEstimate(*values)
    assert type(e) is FrameEstimate and vars(e).keys() == vars(ref).keys()
    for f in dataclasses.fields(FrameEstimate):
        a, b = getattr(e, f.name), getattr(ref, f.name)
        assert a is b, f.name
    assert e.time == 0.5 and e.state.label in ("double", "left", "right", "flight")
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.time = 1.0
    assert dataclasses.replace(e, time=2.0).time == 2.0
