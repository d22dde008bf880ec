"""``cfmest warmup`` and the compile notice (cfmest.app.warmup, cfmest.method.vec3).

What is asserted: after a warm-up on one model, a real estimate of another motion in both modes
(with the figures' energy profile) calls every compiled entry point with the signature the
warm-up compiled (each has exactly one: nothing is compiled twice, nothing is left to the first
trial); the notice is one line on stderr, once per process, only for cfmest's functions, and
never when turned off (``compile_notice(False)``, ``CFMEST_COMPILE_NOTICE=0``, which ``-q`` sets).
"""
from __future__ import annotations

import os
import warnings

import pytest
from numba import njit

from cfmest.method import vec3

ENTRY_POINTS = ("solve_frames", "pinocchio_inputs", "phase_continuity", "energy_profile")


def test_warmup_compiles_what_a_run_uses(gait_adjusted, capsys):
    from conftest import need

    from cfmest.app.cli import main
    from cfmest.app.pipeline import run_estimation
    from cfmest.method import solve
    from cfmest.method.estimator import Estimator, EstimatorConfig
    from cfmest.motion.kinematics import DEFAULT_FILTER

    assert main(["warmup", "--model", str(need("opensim-gait2354-subject01/subject01_simbody_adjusted.osim"))]) == 0
    out = capsys.readouterr().out
    assert out.startswith("cfmest warmup: compiled steps ready in ") and out.count("\n") == 1
    counts = {name: len(getattr(solve, name).signatures) for name in ENTRY_POINTS}
    assert counts == dict.fromkeys(ENTRY_POINTS, 1), counts
    motion = need("opensim-gait2354-subject01/subject01_walk1_RRA_full_Kinematics_q.sto")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode in ("paper", "contact"):
            run = run_estimation(gait_adjusted, motion, EstimatorConfig(mode=mode), DEFAULT_FILTER)
        s = run.state
        Estimator(gait_adjusted, EstimatorConfig(mode="paper")).energy_profile(s.q[40], s.v[40], s.a[40], s.c[40])
    counts = {name: len(getattr(solve, name).signatures) for name in ENTRY_POINTS}
    assert counts == dict.fromkeys(ENTRY_POINTS, 1), counts  # the run compiled nothing new


def _fresh(module: str):
    """A new compiled function (no disk cache) whose module is ``module``."""
    def f(x):
        return x + 1.0

    f.__module__ = module
    return njit(f)


@pytest.fixture
def notice(monkeypatch):
    monkeypatch.setattr(vec3._NOTICE, "shown", False)
    monkeypatch.setattr(vec3._NOTICE, "enabled", None)
    monkeypatch.delenv("CFMEST_COMPILE_NOTICE", raising=False)
    return vec3._NOTICE


def test_notice_once_for_cfmest_functions(notice, capsys):
    _fresh("not_cfmest.module")(1.0)
    assert capsys.readouterr().err == ""
    _fresh("cfmest.fake")(1.0)
    _fresh("cfmest.fake")(2.0)
    err = capsys.readouterr().err
    assert err.startswith("cfmest: compiling cfmest's compiled steps (once, cached in ") and err.count("\n") == 1


@pytest.mark.parametrize("how", ["call", "environment"])
def test_notice_off(notice, capsys, monkeypatch, how):
    if how == "call":
        vec3.compile_notice(False)
    else:
        monkeypatch.setenv("CFMEST_COMPILE_NOTICE", "0")
    _fresh("cfmest.fake")(1.0)
    assert capsys.readouterr().err == ""


def test_quiet_sets_the_environment(monkeypatch, capsys):
    from cfmest.app.cli import main

    monkeypatch.delenv("CFMEST_COMPILE_NOTICE", raising=False)
    main(["-q", "warmup", "--model", "/nonexistent/model.osim"])  # fails on the model, after parsing
    assert os.environ.get("CFMEST_COMPILE_NOTICE") == "0"
    monkeypatch.delenv("CFMEST_COMPILE_NOTICE", raising=False)
