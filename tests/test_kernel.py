"""The compiled method (cfmest.method.central_axis, .support, .ddcs, .energy, .solve) against the NumPy
reference modules that state the same equations (ddcs, energy, central_axis, support), piece by piece
and on whole motions."""
from __future__ import annotations

import numpy as np
import pytest

from cfmest.method import central_axis as CA, ddcs as DD, energy as EN, support as SU
from reference.central_axis import central_axis, subpoint, wrench_at_cop
from reference.ddcs import boundary_points, ddcs, nearest_in_convex
from reference.energy import EnergyFrame, FootJacobians
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.motion.kinematics import FilterSpec
from cfmest.model.model import Model
from cfmest.motion.motion import motion_kinematics
from cfmest.method.support import Support
from reference.support import classify, convex_hull_2d, distance_to_convex
from conftest import GAIT, HAMNER, need

def t3(x):
    return tuple(float(v) for v in x)


def random_frame(rng, feasible=False):
    """A double-support-like wrench and two sole segments (metres, newtons); ``feasible``: drawn
    until some candidate on a 61-point grid is feasible."""
    while True:
        frame = _draw(rng)
        f, p, T, A, B, C, D = frame
        if not feasible or ddcs(np.linspace(0, np.linalg.norm(B - A), 61), *frame).feasible.any():
            return frame


def _draw(rng):
    A = np.array([rng.uniform(-0.1, 0.1), 0.0, rng.uniform(-0.2, -0.05)])
    B = A + np.array([rng.uniform(0.15, 0.25), 0.0, rng.uniform(-0.03, 0.03)])
    C = np.array([rng.uniform(0.1, 0.5), 0.0, rng.uniform(0.05, 0.2)])
    D = C + np.array([rng.uniform(0.15, 0.25), 0.0, rng.uniform(-0.03, 0.03)])
    f = np.array([rng.normal(0, 60), rng.uniform(400, 900), rng.normal(0, 30)])
    S = (A + B + C + D) / 4 + np.array([rng.normal(0, 0.05), 0.0, rng.normal(0, 0.05)])
    p = S + rng.uniform(0.5, 1.0) * f / np.linalg.norm(f)  # a point of the axis above the subpoint
    T = rng.normal(0, 2.0) * f / np.linalg.norm(f)
    return f, p, T, A, B, C, D


@pytest.mark.parametrize("seed", range(8))
def test_ddcs_candidates_equal_reference(seed):
    rng = np.random.default_rng(seed)
    while True:  # a frame with feasible and infeasible candidates: both branches exercised
        f, p, T, A, B, C, D = random_frame(rng)
        L = np.linalg.norm(B - A)
        a = np.concatenate([np.linspace(0, L, 97), boundary_points(f, p, A, B, C, D)])
        ref = ddcs(a, f, p, T, A, B, C, D)
        if ref.feasible.any() and not ref.feasible.all():
            break
    dd = DD.ddcs_frame(t3(f), t3(p), t3(T), t3(A), t3(B), t3(C), t3(D))
    assert dd.L == pytest.approx(L, rel=1e-15)
    for j, aj in enumerate(a):
        if not np.isfinite(aj):
            continue
        ok, s, cL, d = DD.ddcs_candidate(float(aj), dd)
        assert ok == bool(ref.feasible[j]), j
        if ok:
            assert s == pytest.approx(ref.s[j], rel=1e-12, abs=1e-14)
            np.testing.assert_allclose(cL, ref.c_left[j], rtol=1e-11, atol=1e-9)
            np.testing.assert_allclose(d, ref.d[j], rtol=1e-11, atol=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_boundary_candidates_equal_reference(seed):
    f, p, T, A, B, C, D = random_frame(np.random.default_rng(100 + seed))
    L = float(np.linalg.norm(B - A))
    ref = boundary_points(f, p, A, B, C, D)
    for P, r in zip((C, D), ref):
        got = DD.boundary_candidate(t3(f), t3(p), t3(A), t3(B), t3(P), L)
        assert (np.isnan(got) and np.isnan(r)) or got == pytest.approx(r, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_energy_minimum_equals_reference(seed):
    rng = np.random.default_rng(200 + seed)
    f, p, T, A, B, C, D = random_frame(rng, feasible=True)
    nsel = 8
    JvL, JwL, JvR, JwR = (rng.normal(size=(nsel, 3)) for _ in range(4))
    oL, oR = A + rng.normal(0, 0.05, 3), C + rng.normal(0, 0.05, 3)
    tau0s, w = rng.normal(0, 50, nsel), rng.uniform(0.1, 2.1, nsel)
    L = np.linalg.norm(B - A)
    a = np.linspace(0, L, 61)
    cand = ddcs(a, f, p, T, A, B, C, D)
    left, right = FootJacobians(JvL, JwL, oL), FootJacobians(JvR, JwR, oR)
    k_ref, E_ref = EnergyFrame(tau0s, left, right, cand.A, cand.u, cand.C, cand.w, w).minimum(cand)
    JL, JR = np.hstack([JvL, JwL]), np.hstack([JvR, JwR])
    dd = DD.ddcs_frame(t3(f), t3(p), t3(T), t3(A), t3(B), t3(C), t3(D))
    feet = EN.Feet(t3(A), t3(B), t3(C), t3(D), t3(oL), t3(oR))
    rows = EN.EnergyRows(JL, JR, tau0s)
    checked = 0
    for j in np.flatnonzero(cand.feasible):
        c, delta = np.empty(nsel), np.empty(nsel)
        EN.torque_terms(float(a[j]), float(cand.s[j]), t3(cand.c_left[j]), t3(cand.d[j]), dd, feet, rows, c, delta)
        k, E = EN.energy_minimum(c, delta, w)
        assert k == pytest.approx(k_ref[j], rel=1e-9, abs=1e-12)
        assert E == pytest.approx(E_ref[j], rel=1e-10)
        checked += 1
    assert checked > 0


@pytest.mark.parametrize("seed", range(30))
def test_hull_and_distance_equal_reference(seed):
    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(1, 9))
    P = rng.normal(0, 0.1, (n, 2))
    if seed % 3 == 0 and n >= 3:  # duplicated and collinear points
        P[1] = P[0]
        P[2] = 0.5 * (P[0] + P[-1])
    poly = SU.polygon(P[:, 0].copy(), P[:, 1].copy(), n)
    hx, hy, m = poly
    ref = convex_hull_2d(P)
    if n > 2:
        np.testing.assert_array_equal(np.c_[hx[:m], hy[:m]], ref)
    for s in list(rng.normal(0, 0.15, (10, 2))) + [P.mean(axis=0), np.array([np.nan, 0.0])]:
        got = SU.hull_distance(poly, float(s[0]), float(s[1]))
        if n > 2:
            assert got == distance_to_convex(ref, s)
        if n > 2:
            nx, ny = DD.nearest_inside(poly, float(s[0]), float(s[1]), 0.002)
            if np.all(np.isfinite(s)):
                np.testing.assert_allclose([nx, ny], nearest_in_convex(ref, s, 0.002), rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_wrench_at_cop_equals_reference(seed):
    rng = np.random.default_rng(400 + seed)
    up = rng.normal(size=3)
    up /= np.linalg.norm(up)
    f, tau, O, h = rng.normal(0, 300, 3) + 500 * up, rng.normal(0, 50, 3), rng.normal(0, 1, 3), rng.normal(0, 0.1)
    p_ref, m_ref = wrench_at_cop(f, tau, O, up, h)
    p, m = CA.wrench_at_cop(t3(f), t3(tau), t3(O), t3(up), float(h))
    np.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m, m_ref, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("trial", ["walk1", "walk1_ik", "run"])
def test_support_states_equal_the_reference_rule(trial, gait_adjusted):
    """The kernel's support state of every frame is the NumPy reference rule (``reference.support.classify``)
    applied to the frame's feet and subpoint computed in NumPy from the estimator's Pinocchio results
    (walking, walking from noisier IK kinematics, running with flight)."""
    if trial == "run":
        model = Model.from_osim(need(f"{HAMNER}/subject02_RRA_Adjusted.osim"))
        state = motion_kinematics(model, need(f"{HAMNER}/rra_run_1_Kinematics_q.sto"), FilterSpec(None))
    else:
        model = gait_adjusted
        name = "subject01_walk1_RRA_full_Kinematics_q.sto" if trial == "walk1" else "subject01_walk1_ik.mot"
        state = motion_kinematics(model, need(f"{GAIT}/{name}"), FilterSpec(None if trial == "walk1" else 6.0))
    est = Estimator(model, EstimatorConfig(mode="paper"))
    result = est.estimate(state)
    x = est.frame_inputs(state.q, state.v, state.a, state.c)
    cfg = est.settings
    up, e = np.array(cfg.up), est.ground_axes
    counts = {}
    for i in range(len(state.time)):
        f, tau_O = x.wrench[i, :3], x.wrench[i, 3:]
        p_axis, _ = central_axis(f, tau_O, np.zeros(3))
        s2 = e @ subpoint(p_axis, f, up, cfg.h)
        hulls, low, lowest_v = {}, {}, []
        for k, side in enumerate(("left", "right")):  # the feet in NumPy, from the placements and Jacobians
            H, J = x.placement[i, k], x.jacobian[i, k]
            sole = cfg.local[k, 2:cfg.n_local[k]] @ H[:3, :3].T + H[:3, 3]
            height = sole @ up - cfg.h
            hulls[side] = convex_hull_2d((sole - np.outer(height, up)) @ e.T)
            low[side] = bool(height.min() <= cfg.max_height)
            tw = J @ x.velocity[i]
            lowest_v.append(tw[:3] + np.cross(tw[3:], sole[np.argmin(height)] - H[:3, 3]))
        rel = lowest_v[0] - lowest_v[1]
        rel -= (rel @ up) * up
        planted = low["left"] and low["right"] and float(np.linalg.norm(rel)) < cfg.max_speed
        ref = classify(float(f @ up), cfg.flight, s2, hulls, low, planted)
        assert result.state[i] == int(ref), i
        counts[ref] = counts.get(ref, 0) + 1
    assert counts.get(Support.LEFT, 0) > 0 and counts.get(Support.RIGHT, 0) > 0
    assert counts.get(Support.FLIGHT if trial == "run" else Support.DOUBLE, 0) > 0


def test_estimate_equals_step_bit_for_bit(gait_adjusted):
    """``estimate`` (blocks, kernel in a worker thread) returns exactly what ``step`` returns for
    every frame, whatever the block size (one block, blocks of 7 with a short last one)."""
    state = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_ik.mot"), FilterSpec(6.0))
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    est.block_frames = 2048
    whole = est.estimate(state)
    est.block_frames = 7
    blocked = est.estimate(state)
    fields = ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "total_force", "total_moment",
              "projected", "shift", "joint_moments")
    for name in fields:
        np.testing.assert_array_equal(getattr(blocked, name), getattr(whole, name), err_msg=name)
    for i in range(len(state.time)):
        e = est.step(state.q[i], state.v[i], state.a[i], state.c[i], state.time[i])
        for name in fields:
            got = int(e.state) if name == "state" else getattr(e, name)
            np.testing.assert_array_equal(got, getattr(whole, name)[i], err_msg=f"{name} at frame {i}")
    assert len(set(whole.state.tolist())) >= 3


@pytest.mark.parametrize("seed", range(6))
def test_central_axis_and_subpoint_equal_reference(seed):
    """The kernel's central axis from the moment about any reference point (the estimator uses the
    left foot joint's origin) is the reference's (eqs. 2–3, about the world origin)."""
    from reference.central_axis import central_axis, ground_basis, subpoint

    rng = np.random.default_rng(500 + seed)
    up = rng.normal(size=3)
    up /= np.linalg.norm(up)
    e1, e2 = ground_basis(up)
    f, tau_O, ref, h = rng.normal(0, 200, 3) + 700 * up, rng.normal(0, 80, 3), rng.normal(0, 1, 3), rng.normal(0, 0.1)
    p_ref, T_ref = central_axis(f, tau_O, np.zeros(3))
    S_ref = subpoint(p_ref, f, up, h)
    p, T, tau_ref, sx, sy = CA.central_axis(t3(f), t3(tau_O), t3(ref), t3(up), float(h), t3(e1), t3(e2))
    np.testing.assert_allclose(np.cross(np.subtract(p, p_ref), f), 0.0, atol=1e-9 * np.linalg.norm(f))  # same line
    np.testing.assert_allclose(T, T_ref, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(tau_ref, tau_O - np.cross(ref, f), rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose([sx, sy], [S_ref @ e1, S_ref @ e2], rtol=0, atol=1e-12)
