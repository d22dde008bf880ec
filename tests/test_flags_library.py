"""Flags computed in the library (issue 20): ``Estimate.flags`` and ``FrameEstimate.flags`` give the reasons of
the ``flags`` column of ``_states.csv``, from the one implementation (:mod:`cfmest.method.flags`)."""
from __future__ import annotations

import csv
import warnings

import numpy as np
import pytest

from cfmest.app.cli import main
from cfmest.errors import InputError
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.method.flags import FLAGS
from cfmest.method.phases import ContinuityConfig
from cfmest.model.model import Model
from cfmest.motion.motion import motion_kinematics
from conftest import need

OPENCAP = "opencap-subject4-tasks"


@pytest.fixture(scope="module")
def drop_jump(tmp_path_factory):
    """The OpenCap drop jump (the subject stands on a box, then lands): the CLI's ``_states.csv`` flags column,
    and the model and kinematics as the CLI makes them (its default filter)."""
    out = tmp_path_factory.mktemp("dj")
    model_path, motion_path = need(f"{OPENCAP}/model.osim"), need(f"{OPENCAP}/DJ2_ik.mot")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["estimate", str(model_path), str(motion_path), "-o", str(out), "--no-plots", "-q"]) == 0
        model = Model.from_osim(model_path)
        state = motion_kinematics(model, motion_path)
    with open(out / "DJ2_ik_states.csv", newline="") as fh:
        column = [row["flags"] for row in csv.DictReader(fh)]
    return model, state, column


def test_estimate_flags_equal_the_states_csv_column(drop_jump):
    model, state, column = drop_jump
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        e = Estimator(model, EstimatorConfig(mode="contact")).estimate(state)  # the command line's mode
    labels = e.flags.labels()
    assert labels == column
    assert sum(1 for x in column if x) > 50 and len({x for x in column if x}) >= 2  # flags raised: not vacuous
    for name in FLAGS:
        np.testing.assert_array_equal(e.flags.masks[name], [name in x.split("|") for x in column], err_msg=name)


@pytest.mark.parametrize("mode", ["paper", "contact"])
def test_step_flags_equal_the_estimate_flags_frame_by_frame(drop_jump, mode):
    """Where the estimate is causal (mode "paper"; mode "contact" with causal continuity and the rest heights
    primed from the motion, as estimate() takes them), step's frames carry the estimate's flags."""
    model, state, _ = drop_jump
    cfg = EstimatorConfig(mode=mode, continuity=ContinuityConfig(kind="causal"))
    e = Estimator(model, cfg).estimate(state)
    est = Estimator(model, cfg)
    est.prime(state.q)
    labels = e.flags.labels()
    for i in range(len(state)):
        f = est.step(state.q[i], state.v[i], state.a[i], time=state.time[i])
        assert "|".join(f.flags) == labels[i], i
    assert any(labels)


def test_flags_of_an_estimate_not_made_by_an_estimator_are_refused_clearly(drop_jump):
    import dataclasses

    model, state, _ = drop_jump
    e = dataclasses.replace(Estimator(model).estimate(state), context=None)
    with pytest.raises(InputError, match="not made by an Estimator.*frame_flags"):
        e.flags  # noqa: B018


def test_foot_names_its_sides(drop_jump):
    model, state, _ = drop_jump
    e = Estimator(model).estimate(state)
    force, cop, moment = e.foot("left")
    assert force.shape == (len(state), 3)
    with pytest.raises(InputError, match=r"Estimate\.foot: side must be 'left' or 'right', got 'middle'"):
        e.foot("middle")
