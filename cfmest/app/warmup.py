"""Compile (or load from Numba's disk cache) every compiled step a run may need, now: ``cfmest warmup``.

A fresh install, container or cluster worker compiles the method's kernels on its first run (once:
they are cached on disk beside the package, or in ``NUMBA_CACHE_DIR``). :func:`warm_up` runs them
on a short standing motion of the model (every coordinate at 0 for 0.2 s), in both modes, with
the default filter and the energy profile of the figures, so that the first real trial compiles
nothing. The compiled code does not depend on the model (the same signatures for every model):
one model warms up every run. ``cfmest batch`` warms up in the parent before starting its worker
processes, so that they load the cache instead of compiling it each (``_warm_before_workers``).
"""
from __future__ import annotations

import time as _time
import warnings


def warm_up(model) -> float:
    """Run every compiled step once on a short standing motion of ``model``; returns the seconds
    it took (most of it compiling on a first run, ~1 s once cached)."""
    import numpy as np

    from ..method.estimator import EstimatorConfig
    from ..motion.kinematics import DEFAULT_FILTER
    from ..osim.storage import Table
    from .pipeline import run_estimation

    t0 = _time.perf_counter()
    frames = 20
    table = Table(time=np.arange(frames) * 0.01, columns=tuple(model.coordinates),
                  data=np.zeros((frames, len(model.coordinates))), name="warmup", in_degrees=False)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")  # a standing pose at 0: flags and ground choices are not the point
        for mode in ("paper", "contact"):
            run = run_estimation(model, table, EstimatorConfig(mode=mode), DEFAULT_FILTER, ground_height=0.0,
                                 motion_path="warmup")
        from ..method.estimator import Estimator

        est = Estimator(model, EstimatorConfig(mode="paper"))
        s = run.state
        est.energy_profile(s.q[0], s.v[0], s.a[0], None if s.c is None else s.c[0])  # the _energy.png figure
    return _time.perf_counter() - t0
