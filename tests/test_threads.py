"""Estimators in threads (docs: the Estimator's module docstring): each thread with its own Estimator
on one shared Model, and one Estimator shared by threads, give bit for bit what a serial run gives."""
from __future__ import annotations

import threading

import numpy as np

from cfmest import Estimator, FilterSpec, motion_kinematics
from cfmest.method.estimator import EstimatorConfig
from conftest import GAIT, need

FIELDS = ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "total_force", "total_moment",
          "projected", "shift", "joint_moments", "placement")


def _motion(model):
    return motion_kinematics(model, need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"), FilterSpec(6.0))


def _steps(est, state, rows):
    return [est.step(state.q[i], state.v[i], state.a[i], state.c[i], state.time[i]) for i in rows]


def _run_threads(work, n=4):
    barrier = threading.Barrier(n)
    results, errors = [None] * n, []

    def run(k):
        try:
            barrier.wait()
            results[k] = work(k)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    return results


def _same_estimate(got, want):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


def _same_frames(got, want):
    for g, w in zip(got, want):
        assert g.state == w.state
        for name in ("force", "cop", "free_moment", "residual", "joint_moments", "placement"):
            np.testing.assert_array_equal(getattr(g, name), getattr(w, name), err_msg=name)


def test_four_threads_own_estimators_on_one_model(gait_adjusted):
    model = gait_adjusted
    state = _motion(model)
    serial = Estimator(model, EstimatorConfig(mode="paper"))
    want = serial.estimate(state)
    want_steps = _steps(serial, state, range(len(state.time)))
    estimators = [Estimator(model, EstimatorConfig(mode="paper")) for _ in range(4)]
    for _ in range(3):  # a few rounds: interleavings differ
        got = _run_threads(lambda k: (estimators[k].estimate(state),
                                      _steps(estimators[k], state, range(len(state.time)))))
        for estimate, frames in got:
            _same_estimate(estimate, want)
            _same_frames(frames, want_steps)
    assert len(set(want.state.tolist())) >= 3  # single and double support both exercised


def test_one_estimator_shared_by_four_threads(gait_adjusted):
    model = gait_adjusted
    state = _motion(model)
    want = Estimator(model, EstimatorConfig(mode="paper")).estimate(state)
    shared = Estimator(model, EstimatorConfig(mode="paper"))
    n = len(state.time)
    for _ in range(3):
        got = _run_threads(lambda k: (shared.estimate(state), _steps(shared, state, range(k, n, 4))))
        for k, (estimate, frames) in enumerate(got):
            _same_estimate(estimate, want)
            for f, i in zip(frames, range(k, n, 4)):
                assert int(f.state) == int(want.state[i])
                np.testing.assert_array_equal(f.force, want.force[i])
                np.testing.assert_array_equal(f.joint_moments, want.joint_moments[i])
