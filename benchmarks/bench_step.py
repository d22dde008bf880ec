"""Per-frame cost of the streaming estimator: ``Estimator.step(q, v, a)`` and
``Estimator.step_coordinates(c, cd, cdd)`` on gait2354, Rajagopal2016 and the OpenCap model.

    python benchmarks/bench_step.py [--repeat 3] [--mode contact|paper] [--json out.json]

Each model runs a real walk frame by frame, ``--repeat`` passes over its frames (the first pass,
which may compile or load the kernel, is not timed); the figures are the median and 99th percentile
of the wall time of one call (µs), with the machine's load average (a shared machine's figures
depend on it; docs/performance.md, "Streaming: step and step_coordinates").

Data (cfmest.data.data_path): gait2354 subject01 walk1 (``opensim-gait2354-subject01``); the OpenCap
Subject4 model with its ``walkingTS1`` motion (``opencap-subject4-tasks``); Rajagopal2016 of the model
zoo with that same OpenCap motion (the coordinates it lacks held at their defaults).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import time
import warnings

import numpy as np

from cfmest.data import data_path
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.model.model import Model
from cfmest.motion.motion import motion_kinematics, with_defaults
from cfmest.osim.storage import read_storage

CASES = {
    "gait2354": ("opensim-gait2354-subject01/subject01_simbody.osim", "opensim-gait2354-subject01/subject01_walk1_ik.mot"),
    "Rajagopal2016": ("opensim-models-zoo/Rajagopal2016.osim", "opencap-subject4-tasks/walkingTS1_ik.mot"),
    "OpenCap": ("opencap-subject4-tasks/model.osim", "opencap-subject4-tasks/walkingTS1_ik.mot"),
}


def _state(name):
    model_path, motion_path = CASES[name]
    model = Model.from_osim(data_path(model_path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = with_defaults(model, read_storage(data_path(motion_path)))
        return model, motion_kinematics(model, table)


def _time(fn, frames, repeat):
    """Per-call wall times (s) of ``fn(i)`` over ``frames``, ``repeat`` timed passes after one untimed."""
    for i in frames:
        fn(i)
    out = []
    gc.disable()
    try:
        for _ in range(repeat):
            for i in frames:
                t0 = time.perf_counter()
                fn(i)
                out.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    return np.array(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--mode", default="contact", choices=("contact", "paper"))
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    rows = []
    for name in CASES:
        model, st = _state(name)
        est = Estimator(model, EstimatorConfig(mode=args.mode))
        est.warm_up()
        frames = range(len(st))
        step = _time(lambda i, est=est, st=st: est.step(st.q[i], st.v[i], st.a[i], time=st.time[i]), frames, args.repeat)
        coords = _time(lambda i, est=est, st=st: est.step_coordinates(st.c[i], st.cd[i], st.cdd[i], time=st.time[i]), frames,
                       args.repeat)
        row = {"model": name, "nq": model.nq, "frames": len(st)}
        for label, t in (("step", step), ("step_coordinates", coords)):
            row[f"{label}_median_us"] = float(np.median(t) * 1e6)
            row[f"{label}_p99_us"] = float(np.percentile(t, 99) * 1e6)
        rows.append(row)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"mode {args.mode}; load average {load:.1f}; {args.repeat} timed passes over each walk")
    print(f"{'model':<15}{'nq':>4}{'frames':>8}  {'step median':>12}{'p99':>9}  {'step_coordinates median':>24}{'p99':>9}  (µs)")
    for r in rows:
        print(f"{r['model']:<15}{r['nq']:>4}{r['frames']:>8}  {r['step_median_us']:>12.1f}{r['step_p99_us']:>9.1f}  "
              f"{r['step_coordinates_median_us']:>24.1f}{r['step_coordinates_p99_us']:>9.1f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"mode": args.mode, "load_average": load, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
