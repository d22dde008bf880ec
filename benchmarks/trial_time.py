"""Per-trial time of a warm ``cfmest estimate`` (a script, not a test): docs/performance.md, "Per-trial time".

Runs ``cfmest estimate MODEL.osim MOTION -o OUT`` (figures on, the ``.osim`` as a user gives it) as fresh
processes, on

* ``walk1``: gait2354 subject01's ``subject01_walk1_ik.mot`` (73 frames), and
* ``1000 frames``: the same walk played forwards, backwards, forwards ... at its own 60 Hz until 1 000
  frames (every coordinate continuous; made at run time in a temporary folder, never stored),

each time with one warm-up run first (the compiled kernel and the model cache filled; the warm-up is
reported too: on a fresh model cache it is the run that converts the model), then ``--runs`` timed runs.
The model cache (:mod:`cfmest.model.cache`) lives in a temporary folder of its own, so that the warm-up is
a miss and the timed runs hits, whatever the user's cache holds. Reports, as medians over the timed runs:
the process's wall and CPU time (user + system; the machine is shared, CPU time is the steadier figure)
and the stages of its ``_summary.json`` (model set-up, start-up = compiled kernel loaded, filtering,
estimation, flags, writing, figures); and the load average at the start and the end.

Usage::

    python benchmarks/trial_time.py            # median of 3 runs each, with --no-plots runs of walk1 too
    python benchmarks/trial_time.py --runs 5 --json out.json
    git archive COMMIT cfmest | tar -x -C /tmp/before && python benchmarks/trial_time.py --cfmest-src /tmp/before
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cfmest.data import data_path
from cfmest.osim.storage import Table, read_storage, write_storage

GAIT = "opensim-gait2354-subject01"
STAGES = ("setup_s", "startup_s", "compile_s", "reading_s", "filtering_s", "estimation_s", "flags_s", "writing_s",
          "figures_s")


def long_walk(frames: int) -> Table:
    """walk1 played forwards and backwards at its own rate until ``frames`` frames."""
    t = read_storage(data_path(f"{GAIT}/subject01_walk1_ik.mot"))
    n = len(t.time)
    order: list[int] = []
    forward = True
    while len(order) < frames:
        order.extend(range(n) if forward else range(n - 2, 0, -1))
        forward = not forward
    dt = float(np.median(np.diff(t.time)))
    return Table(time=t.time[0] + dt * np.arange(frames), columns=t.columns, data=t.data[np.array(order[:frames])],
                 name=f"walk1_x{frames}", in_degrees=t.in_degrees)


def one_run(model: Path, motion: Path, out: Path, env: dict, plots: bool) -> dict:
    """One fresh ``cfmest estimate`` process: wall and CPU seconds, and its summary's timings."""
    cmd = [sys.executable, "-m", "cfmest.app.cli", "estimate", str(model), str(motion), "-o", str(out), "-q"]
    if not plots:
        cmd.append("--no-plots")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=out.parent)  # not a checkout's cfmest/
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"cfmest estimate failed ({p.returncode}): {p.stderr.strip()}")
    summary = json.loads((out / f"{motion.stem}_summary.json").read_text())
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "frames": summary["frames"], "model_cached": summary["timings"].get("model_cached"),
            **{k: summary["timings"].get(k, 0.0) for k in STAGES}}


def case(name: str, model: Path, motion: Path, work: Path, env: dict, runs: int, plots: bool = True) -> dict:
    warm = one_run(model, motion, work / f"{name}-warm", env, plots)
    timed = [one_run(model, motion, work / f"{name}-{k}", env, plots) for k in range(runs)]
    med = {k: statistics.median(r[k] for r in timed) for k in ("wall_s", "cpu_s", *STAGES)}
    return {"case": name, "frames": warm["frames"], "plots": plots, "warm_up": warm, "runs": timed, "median": med,
            "cached": all(r["model_cached"] for r in timed)}


def line(r: dict) -> str:
    m = r["median"]
    return (f"{r['case']:<22} {r['frames']:>5} frames  wall {m['wall_s']:.2f} s  cpu {m['cpu_s']:.2f} s | model "
            f"{m['setup_s']:.2f}{' (cached)' if r['cached'] else ''}, start-up {m['startup_s']:.2f} (kernel "
            f"{m['compile_s']:.2f}), filtering {m['filtering_s']:.3f}, estimation {m['estimation_s']:.3f}, flags "
            f"{m['flags_s']:.3f}, writing {m['writing_s']:.2f}, figures {m['figures_s']:.2f}"
            f"  [warm-up: wall {r['warm_up']['wall_s']:.2f} s, model {r['warm_up']['setup_s']:.2f} s]")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed runs per case (default 3)")
    ap.add_argument("--frames", type=int, default=1000, help="frames of the long trial (default 1000)")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--cfmest-src", metavar="DIR", help="run the cfmest package found in DIR (e.g. an exported "
                                                         "older commit, for a before/after) instead of the installed one")
    args = ap.parse_args(argv)
    model = data_path(f"{GAIT}/subject01_simbody.osim")
    walk1 = data_path(f"{GAIT}/subject01_walk1_ik.mot")
    work = Path(tempfile.mkdtemp(prefix="cfmest-trial-time-"))
    try:
        env = {**os.environ, "CFMEST_CACHE_DIR": str(work / "cache")}
        if args.cfmest_src:
            env["PYTHONPATH"] = os.pathsep.join([str(Path(args.cfmest_src).resolve()), env.get("PYTHONPATH", "")])
        long = work / f"walk1_x{args.frames}.mot"
        write_storage(long, long_walk(args.frames))
        load0 = os.getloadavg()
        results = [case("walk1", model, walk1, work, env, args.runs),
                   case(f"{args.frames} frames", model, long, work, env, args.runs),
                   case("walk1 --no-plots", model, walk1, work, env, args.runs, plots=False)]
        load1 = os.getloadavg()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"cfmest estimate, warm, median of {args.runs} fresh processes after one warm-up (load average "
          f"{load0[0]:.1f} at the start, {load1[0]:.1f} at the end, {os.cpu_count()} CPUs):")
    for r in results:
        print("  " + line(r))
    if args.json:
        Path(args.json).write_text(json.dumps({"load_average": [load0, load1], "results": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
