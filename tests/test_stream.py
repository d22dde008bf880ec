"""An Estimator has no hidden state (issue 22): the streaming state is a :class:`Stream` a controller owns, resets
and copies; the batch call ``estimate()`` never touches it, and ``Estimator.settings`` is never written."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cfmest.errors import InputError
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.method.phases import ContinuityConfig
from cfmest.motion.kinematics import FilterSpec
from cfmest.motion.motion import motion_kinematics
from conftest import GAIT, need

FIELDS = ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "total_force", "total_moment",
          "shift", "joint_moments", "placement")


@pytest.fixture(scope="module")
def walks(gait_adjusted):
    """Two motions of one model: walk1 from IK and from RRA (other rest heights, other shares)."""
    ik = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_ik.mot"))
    rra = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto"), FilterSpec(None))
    return ik, rra


def _frames(stepper, st, frames):
    return [stepper.step(st.q[i], st.v[i], st.a[i], st.c[i], st.time[i]) for i in frames]


def _assert_same(a, b):
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b)):
        for f in FIELDS:
            np.testing.assert_array_equal(np.asarray(getattr(x, f)), np.asarray(getattr(y, f)), err_msg=f"{i} {f}")


def _settings_snapshot(est):
    return [np.array(x, copy=True) if isinstance(x, np.ndarray) else x for x in est.settings]


@pytest.mark.parametrize("kind", ["phase", "causal", "none"])
def test_step_after_estimate_on_another_motion_equals_step_on_a_fresh_estimator(gait_adjusted, walks, kind):
    """Must show 4: bit for bit, in the default mode ("contact", whose stream carries rest heights and shares)."""
    ik, rra = walks
    cfg = EstimatorConfig(continuity=ContinuityConfig(kind=kind))
    used = Estimator(gait_adjusted, cfg)
    before = _settings_snapshot(used)
    used.estimate(ik)  # another motion, estimated in one batch call
    for x, y in zip(before, used.settings):
        np.testing.assert_array_equal(x, y)  # the constant settings were not written
    frames = range(0, len(rra))
    after = _frames(used, rra, frames)
    fresh = _frames(Estimator(gait_adjusted, cfg), rra, frames)
    _assert_same(after, fresh)
    assert any(int(f.state) == 3 for f in fresh)  # double support: the shares' state was exercised
    for x, y in zip(before, used.settings):
        np.testing.assert_array_equal(x, y)  # nor by the steps (they write their stream)


def test_estimate_does_not_read_the_stream(gait_adjusted, walks):
    """A primed or long-running default stream changes nothing of estimate()."""
    ik, rra = walks
    est = Estimator(gait_adjusted)
    clean = Estimator(gait_adjusted).estimate(ik)
    _frames(est, rra, range(len(rra)))  # the default stream now holds rra's running rest heights and shares
    est.prime(rra.q)
    again = est.estimate(ik)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(again, f), getattr(clean, f), err_msg=f)


def test_streams_are_independent_and_copy_and_reset_work(gait_adjusted, walks):
    ik, _ = walks
    est = Estimator(gait_adjusted, EstimatorConfig(continuity=ContinuityConfig(kind="causal")))
    n = len(ik)
    half = n // 2
    a, b = est.stream(), est.stream()
    first = _frames(a, ik, range(half))
    checkpoint = a.copy()
    rest_a = _frames(a, ik, range(half, n))
    # b runs the same frames interleaved with another stream's calls, and with the default stream's
    for i in range(n):
        est.step(ik.q[n - 1 - i], ik.v[n - 1 - i], ik.a[n - 1 - i], ik.c[n - 1 - i], ik.time[n - 1 - i])
        fb = b.step(ik.q[i], ik.v[i], ik.a[i], ik.c[i], ik.time[i])
        _assert_same([fb], [(first + rest_a)[i]])
    _assert_same(_frames(checkpoint, ik, range(half, n)), rest_a)  # the copy carried a's state at the half
    a.reset()
    _assert_same(_frames(a, ik, range(half)), first)
    assert np.isfinite(b.rest).all() and not b.primed


def test_a_stream_runs_on_its_own_estimator_only(gait_adjusted, walks):
    ik, _ = walks
    other = Estimator(gait_adjusted).stream()
    est = Estimator(gait_adjusted)
    with pytest.raises(InputError, match="belongs to another Estimator"):
        est._step_q(other, ik.q[0], ik.v[0], ik.a[0], ik.c[0], 0.0)
    assert other.step(ik.q[0], ik.v[0], ik.a[0], ik.c[0]).force.shape == (2, 3)


def test_default_mode_is_the_command_lines():
    """One default for the library and the CLI: mode "contact" (docs/method.md §8)."""
    from cfmest.app.cli import build_parser

    assert EstimatorConfig().mode == "contact"
    args = build_parser().parse_args(["estimate", "m.osim", "m.mot", "-o", "out"])
    assert args.mode == EstimatorConfig().mode


def test_paper_mode_is_unchanged_by_the_default(gait_adjusted, walks):
    """mode="paper" carries no state: estimate and a fresh step loop agree, and a stream's rest heights stay
    untouched (the kernel reads no contact state)."""
    _, rra = walks
    est = Estimator(gait_adjusted, EstimatorConfig(mode="paper"))
    e = est.estimate(rra)
    s = est.stream()
    frames = _frames(s, rra, range(len(rra)))
    stacked = dataclasses.replace(e)
    for i, f in enumerate(frames):
        np.testing.assert_array_equal(f.force, stacked.force[i])
    assert np.isinf(s.rest).all() and np.isnan(s.share).all()
