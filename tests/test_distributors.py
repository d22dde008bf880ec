"""Load distributors (cfmest.baselines): known answers on synthetic stances, balance and the QP's
constraints, and the methods on subject01 walk1 in both modes."""
from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from conftest import GAIT, need
from cfmest.app.compare import combined_wrench
from cfmest import baselines as D
from reference.central_axis import ground_basis
from cfmest.errors import InputError
from cfmest.method.support import Support
from reference.support import convex_hull_2d

UP = np.array([0.0, 1.0, 0.0])
BASIS = np.stack(ground_basis(UP))


# ---------------------------------------------------------------------- synthetic stances
def _foot(J, z, x0=0.0, origin=None):
    """A rectangular sole 25 cm × 8 cm at lateral position z, heel at x0 − 0.1."""
    sole = np.array([[x0 - 0.10, 0.0, z - 0.04], [x0 + 0.15, 0.0, z - 0.04], [x0 + 0.15, 0.0, z + 0.04],
                     [x0 - 0.10, 0.0, z + 0.04]])
    hull = convex_hull_2d(sole @ BASIS.T)
    centre = np.array([x0 + 0.025, 0.0, z])
    origin = centre + np.array([0.0, 0.08, 0.0]) if origin is None else origin
    return D.FootState(J, origin, np.array([x0 - 0.10, 0.0, z]), np.array([x0 + 0.15, 0.0, z]), sole, hull, True)


def synthetic(force, cop, free=0.0, zs=(-0.1, 0.1), xs=(0.0, 0.0), com=None, tau0=None, origins=(None, None),
              state=Support.DOUBLE, time=0.0, phase=None):
    """A double-support context: each foot's wrench drives 6 coordinates of its own
    (J = identity blocks), energy on all 12 with unit weights."""
    nv = 12
    JL = np.zeros((6, nv))
    JL[:, :6] = np.eye(6)
    JR = np.zeros((6, nv))
    JR[:, 6:] = np.eye(6)
    feet = (_foot(JL, zs[0], xs[0], origins[0]), _foot(JR, zs[1], xs[1], origins[1]))
    force = np.asarray(force, float)
    cop = np.asarray(cop, float)
    moment = np.cross(cop, force) + free * UP
    com = np.array([0.0, 1.0, 0.0]) if com is None else np.asarray(com, float)
    return D.Context(0, time, state, force, moment, com, feet, np.eye(nv), np.zeros(nv) if tau0 is None else tau0,
                     np.ones(nv), UP, 0.0, BASIS, None, phase)


def assert_balanced(ctx, w, tol=1e-8):
    np.testing.assert_allclose(w.force.sum(axis=0), ctx.force, atol=tol * max(1.0, np.linalg.norm(ctx.force)))
    np.testing.assert_allclose(w.moment_about_origin(), ctx.moment, atol=tol * max(1.0, np.linalg.norm(ctx.force)))


def inside(hull, p2, tol=1e-7):
    e = np.roll(hull, -1, axis=0) - hull
    r = p2 - hull
    return bool(np.all(e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0] >= -tol))


# ---------------------------------------------------------------------- shared rules
def test_single_support_and_flight_are_shared():
    f = np.array([30.0, 700.0, -20.0])
    for method in D.available_methods():
        dist = D.make_distributor(method, None)
        ctx = synthetic(f, [0.05, 0.0, -0.1], free=3.0, state=Support.LEFT)
        w = dist.distribute(ctx)
        np.testing.assert_allclose(w.force[0], f)
        assert not np.any(w.force[1])
        np.testing.assert_allclose(w.cop[0], [0.05, 0.0, -0.1], atol=1e-12)
        np.testing.assert_allclose(w.free_moment[0], [0.0, 3.0, 0.0], atol=1e-12)
        assert_balanced(ctx, w)
        w = dist.distribute(synthetic([0.0, 5.0, 0.0], [0.0, 0.0, 0.0], state=Support.FLIGHT))
        assert not np.any(w.force) and np.all(np.isnan(w.cop))


def test_distributor_protocol():
    for method in D.available_methods():
        assert isinstance(D.make_distributor(method, None), D.Distributor)


# ---------------------------------------------------------------------- 2. linear CoM–ankle
def test_linear_share_known_answers():
    aL, aR = np.array([0.0, 0.1, -0.1]), np.array([0.6, 0.1, 0.1])
    assert D.linear_share((aL + aR) / 2 + [0, 0.9, 0], aL, aR, UP) == pytest.approx(0.5)
    assert D.linear_share(aL + [0, 0.9, 0], aL, aR, UP) == pytest.approx(1.0)
    assert D.linear_share(aR, aL, aR, UP) == pytest.approx(0.0)
    assert D.linear_share(aL + 0.25 * (aR - aL), aL, aR, UP) == pytest.approx(0.75)
    assert D.linear_share(aL - (aR - aL), aL, aR, UP) == 1.0  # clipped behind the left ankle
    assert D.linear_share(aR + (aR - aL), aL, aR, UP) == 0.0


def test_linear_com_midway_is_fifty_fifty_and_balanced():
    f = np.array([40.0, 720.0, 10.0])
    ctx = synthetic(f, [0.03, 0.0, 0.0], free=2.0, com=[0.025, 0.95, 0.0])
    w = D.LinearCoMDistributor().distribute(ctx)
    np.testing.assert_allclose(w.force[0], f / 2)
    np.testing.assert_allclose(w.force[1], f / 2)
    assert_balanced(ctx, w)
    for i in (0, 1):
        assert abs(w.cop[i] @ UP) < 1e-12  # on the ground
        np.testing.assert_allclose(np.cross(w.free_moment[i], UP), 0, atol=1e-12)  # free moments about the up axis


def test_complete_cops_is_exact_and_least():
    rng = np.random.default_rng(1)
    for _ in range(20):
        ctx = synthetic(rng.normal([0, 700, 0], [80, 100, 30]), rng.normal([0, 0, 0], 0.1), free=rng.normal(0, 5))
        fL = ctx.force * rng.uniform(0.1, 0.9) + rng.normal(0, [20, 0, 5])
        force = np.stack([fL, ctx.force - fL])
        nominal = np.stack([ctx.feet[0].heel, ctx.feet[1].toe])
        w = D.complete_cops(ctx, force, nominal)
        assert_balanced(ctx, w, 1e-10)
    # nominal points that already balance stay put
    f = np.array([0.0, 700.0, 0.0])
    ctx = synthetic(f, [0.0, 0.0, 0.0])
    w = D.complete_cops(ctx, np.stack([f / 2, f / 2]), np.array([[0.0, 0.0, -0.1], [0.0, 0.0, 0.1]]))
    np.testing.assert_allclose(w.cop, [[0.0, 0.0, -0.1], [0.0, 0.0, 0.1]], atol=1e-12)


# ---------------------------------------------------------------------- 3. smooth transition
def test_sta_shape_functions():
    T = 0.17
    t = np.linspace(0.0, T, 200)
    v = D.sta_vertical(t, T)
    assert v[0] == 1.0
    assert np.all(np.diff(v) < 0)  # decays monotonically
    assert v[-1] < 1e-3  # ~0 at the end of double support (e^-8)
    ap = D.sta_anterior(t, T)
    assert ap[0] == pytest.approx(1.0, abs=1e-12)
    assert ap[-1] == pytest.approx(0.0, abs=1e-12)
    peak = int(np.argmax(ap))
    assert ap[peak] > 1.3 and 0.2 * T < t[peak] < 0.45 * T  # push-off bump near T/3
    assert np.all(np.diff(ap[peak:]) < 0)


def test_sta_distributor_known_answers():
    F0 = np.array([120.0, 780.0, 40.0])
    T = 0.2
    ph = D.Phase(1.0, T, D.LEFT, F0, True)
    for t, share in ((0.0, 1.0), (0.05, float(D.sta_vertical(0.05, T))), (0.1, float(D.sta_vertical(0.1, T)))):
        f = np.array([20.0, 700.0, 5.0])
        ctx = synthetic(f, [0.03, 0.0, 0.0], free=1.0, time=1.0 + t, phase=ph)
        w = D.SmoothTransitionDistributor().distribute(ctx)
        assert w.force[0, 1] == pytest.approx(share * F0[1])  # trailing (left) vertical from the phase start
        assert w.force[0, 2] == pytest.approx(share * F0[2])
        assert w.force[0, 0] == pytest.approx(float(D.sta_anterior(t, T)) * F0[0])
        assert_balanced(ctx, w)
    with pytest.raises(InputError):
        D.SmoothTransitionDistributor().distribute(synthetic([0, 700, 0], [0, 0, 0]))


def test_mark_phases_trailing_and_duration():
    seq = [Support.LEFT] * 3 + [Support.DOUBLE] * 4 + [Support.RIGHT] * 3 + [Support.DOUBLE] * 2
    ctxs = [synthetic([0, 700, 0], [0, 0, 0], state=s, time=0.01 * i) for i, s in enumerate(seq)]
    ctxs = [replace(c, index=i) for i, c in enumerate(ctxs)]
    out = D.mark_phases(ctxs)
    p1, p2 = out[3].phase, out[10].phase
    assert p1.trailing == D.LEFT and p1.start == pytest.approx(0.03) and p1.duration == pytest.approx(0.04)
    assert p1.complete
    assert p2.trailing == D.RIGHT and not p2.complete
    assert p2.duration == pytest.approx(0.04)  # cut by the end: the complete phases' mean
    assert out[0].phase is None and out[8].phase is None


# ---------------------------------------------------------------------- 5. minimum norm
def test_minimum_norm_symmetric_split():
    f = np.array([0.0, 700.0, 0.0])
    ctx = synthetic(f, [0.025, 0.0, 0.0])  # the midpoint of two mirrored feet
    w = D.MinNormDistributor().distribute(ctx)
    assert_balanced(ctx, w, 1e-10)
    mirror = np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(w.force[0], w.force[1] * mirror, atol=1e-9)
    np.testing.assert_allclose(w.cop[0], w.cop[1] * mirror, atol=1e-9)
    np.testing.assert_allclose(w.force[0, 1], 350.0, atol=1e-9)


# ---------------------------------------------------------------------- 4. QP
qp_only = pytest.mark.skipif(not D.qp_available(), reason="proxsuite not installed")


def check_qp(ctx, dist, relaxed_ok=False):
    w = dist.distribute(ctx)
    P, x, relaxed = dist.last
    assert bool(relaxed) == relaxed_ok
    F = np.linalg.norm(ctx.force)
    if not relaxed:
        assert np.abs(P.balance_residual(x)).max() <= 1e-8 * F
        assert_balanced(ctx, w, 1e-8)
    scale = np.linalg.norm(P.C, axis=1) * F
    assert np.all(P.constraint_values(x) >= -1e-8 * scale)  # every inequality, to solver tolerance
    for i in (0, 1):
        fn = w.force[i] @ ctx.up
        assert fn >= -1e-8 * F
        if fn > 1e-3 * F:
            assert inside(ctx.feet[i].hull, ctx.basis @ w.cop[i], 1e-6)
            ft = w.force[i] - fn * ctx.up
            assert np.linalg.norm(ft) <= dist.mu * fn * (1 + 1e-7)
    return w, P, x


@qp_only
def test_qp_symmetric_and_constraints():
    dist = D.QPDistributor()
    ctx = synthetic([0.0, 700.0, 0.0], [0.025, 0.0, 0.0])
    w, _, _ = check_qp(ctx, dist)
    mirror = np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(w.force[0], w.force[1] * mirror, atol=1e-6)
    rng = np.random.default_rng(3)
    for _ in range(25):
        f = rng.normal([0, 700, 0], [60, 80, 20])
        cop = np.array([rng.uniform(-0.05, 0.1), 0.0, rng.uniform(-0.1, 0.1)])
        check_qp(synthetic(f, cop, free=rng.normal(0, 3), tau0=rng.normal(0, 50, 12)), dist)


@qp_only
def test_qp_equals_minimum_norm_when_unconstrained():
    # joint origins at the polygon centroids: the energy is |f_L|² + |m_L|² + |f_R|² + |m_R|², the
    # minimum-norm objective, and the minimum-norm split satisfies every constraint here
    zs = (-0.1, 0.1)
    origins = tuple(np.array([0.025, 0.0, z]) for z in zs)
    ctx = synthetic([10.0, 700.0, 5.0], [0.03, 0.0, 0.01], free=0.5, zs=zs, origins=origins)
    wq, _, _ = check_qp(ctx, D.QPDistributor())
    wm = D.MinNormDistributor().distribute(ctx)
    np.testing.assert_allclose(wq.force, wm.force, atol=1e-5)
    np.testing.assert_allclose(wq.cop, wm.cop, atol=1e-7)


@qp_only
def test_qp_infeasible_is_relaxed_and_reported():
    dist = D.QPDistributor()
    ctx = synthetic([0.0, 700.0, 0.0], [0.8, 0.0, 0.0])  # total CoP 0.8 m ahead of both feet
    w, _, _ = check_qp(ctx, dist, relaxed_ok=True)
    assert w.flagged
    res = ctx.moment - w.moment_about_origin()
    assert np.linalg.norm(res) > 100.0  # the unbalanced moment is reported, not hidden
    np.testing.assert_allclose(w.force.sum(axis=0), ctx.force, atol=1e-3)
    with pytest.raises(InputError):
        D.QPDistributor(mu=0.0)


# ---------------------------------------------------------------------- registry
def test_parse_methods():
    assert D.parse_methods("ddcs, sta") == ("ddcs", "sta")
    assert D.parse_methods(None) == D.available_methods()
    with pytest.raises(InputError, match="unknown method"):
        D.parse_methods("ddcs,neural")


# ---------------------------------------------------------------------- subject01 walk1
@pytest.fixture(scope="module")
def walk(gait_adjusted):
    from cfmest.method.estimator import Estimator, EstimatorConfig
    from cfmest.motion.kinematics import FilterSpec
    from cfmest.motion.motion import motion_kinematics

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"),
                                  FilterSpec(None))
    loads = need(f"{GAIT}/subject01_walk1_grf.xml")
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    f, tau = combined_wrench(loads, state.time)
    return {"model": gait_adjusted, "state": state, "est": est, "loads": loads, "f": f, "tau": tau,
            "kinematics": D.contexts_from_kinematics(est, state),
            "split": D.contexts_from_wrench(est, state, f, tau)}


def test_ddcs_distributor_is_the_estimator(walk):
    ref = walk["est"].estimate(walk["state"])
    d = D.distribute(D.DDCSDistributor(walk["est"]), walk["kinematics"])
    np.testing.assert_array_equal(d.state, ref.state)
    np.testing.assert_allclose(d.force, ref.force, atol=1e-12)
    np.testing.assert_allclose(np.nan_to_num(d.cop), np.nan_to_num(ref.cop), atol=1e-12)
    np.testing.assert_allclose(d.residual, ref.residual, atol=1e-9)
    ds = ref.state == int(Support.DOUBLE)
    np.testing.assert_allclose(d.energy[ds], ref.energy[ds], rtol=1e-9)


def test_combined_wrench_is_the_sum_of_the_plates(walk):
    from cfmest.app.pipeline import measured_at_frames

    mf, mc = measured_at_frames(walk["model"], walk["loads"], walk["state"].time)
    np.testing.assert_allclose(walk["f"], mf["left"] + mf["right"], atol=1e-9)
    # moment about the origin: the plates' forces at their CoPs plus their free moments, close to Σ p × f
    approx = np.cross(mc["left"], mf["left"]) + np.cross(mc["right"], mf["right"])
    assert np.median(np.linalg.norm(walk["tau"] - approx, axis=1)) < 15.0


@pytest.mark.parametrize("mode", ["kinematics", "split"])
def test_every_method_balances_every_frame(walk, mode):
    ctxs = walk[mode]
    states = np.array([int(c.state) for c in ctxs])
    assert (states == int(Support.DOUBLE)).sum() > 300
    for method in D.available_methods():
        d = D.distribute(D.make_distributor(method, walk["est"]), ctxs)
        np.testing.assert_allclose(d.force.sum(axis=1), d.total_force, atol=1e-9)  # forces: exact, every frame
        if mode == "split":
            np.testing.assert_allclose(d.total_force, walk["f"], atol=1e-12)  # the measured total is what is split
        if method == "ddcs":  # the DDCS leaves T_X X (and any projection shift) unbalanced, and says so
            assert np.all(np.isfinite(d.residual))
        else:
            np.testing.assert_allclose(d.residual, 0.0, atol=1e-8)


@qp_only
def test_qp_on_double_support_frames(walk):
    """Constraints hold on real frames, and the QP's energy is never above that of the DDCS solution
    made QP-feasible (its residual moment absorbed by moving the CoPs) wherever that is feasible."""
    est = walk["est"]
    qp = D.QPDistributor()
    ddcs = D.DDCSDistributor(est)
    ds = [c for c in walk["kinematics"] if c.state == Support.DOUBLE][::4]
    compared = 0
    for ctx in ds:
        wq, P, x = check_qp(ctx, qp)
        wd = ddcs.distribute(ctx)
        E_ddcs = ctx.energy(wd)
        Eq = ctx.energy(wq)
        assert Eq <= E_ddcs * (1 + 1e-6) or wd.flagged  # usually far below
        completed = D.complete_cops(ctx, wd.force, np.nan_to_num(wd.cop))
        xc = np.concatenate([np.concatenate([completed.force[i], _moment_about(completed, i, P.refs[i])])
                             for i in (0, 1)])
        if np.all(P.constraint_values(xc) >= 0.0) and np.abs(P.balance_residual(xc)).max() < 1e-8 * 700:
            compared += 1
            assert Eq <= ctx.energy(completed) * (1 + 1e-7) + 1e-6
    assert compared >= 5


def _moment_about(w, i, o):
    return np.cross(w.cop[i] - o, w.force[i]) + w.free_moment[i]


def test_split_ddcs_reproduces_the_measured_total(walk):
    d = D.distribute(D.DDCSDistributor(walk["est"]), walk["split"])
    np.testing.assert_allclose(d.force.sum(axis=1), walk["f"], atol=1e-9)
    ok = d.state != int(Support.FLIGHT)
    np.testing.assert_allclose(d.total_moment[ok], walk["tau"][ok], atol=1e-12)
    # moment: feet + reported residual = measured total
    np.testing.assert_allclose(np.stack([_sum_moment(d, i) for i in range(len(d))]) + d.residual, walk["tau"],
                               atol=1e-8)


def _sum_moment(d, i):
    return D.FootWrenches(d.force[i], d.cop[i], d.free_moment[i]).moment_about_origin()
