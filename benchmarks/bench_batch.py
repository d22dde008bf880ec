"""Benchmark of ``cfmest batch`` (a script, not a test): docs/performance.md, "Many trials".

Builds a manifest of N trials (default 200) in a temporary folder, cycling through the shared
trials (rows point at the files in the shared data folder, each with its own output name;
nothing is copied), and runs it with ``--no-plots``:

* serially (in this process) and with ``-j 2`` (processes); optionally on a Dask LocalCluster;
* from ``OUT/timings.csv`` (each trial's :class:`cfmest.app.pipeline.StageTimes` and ``files_s``):
  per trial its wall time in the worker, the frames' own cost (``filtering_s + estimation_s +
  flags_s``: kinematics, estimate, flags) and the rest, the **per-trial overhead** (reading the
  motion, model from the worker's cache, settings, comparison with the measured loads, writing the
  files and the record, publishing);
* the batch's wall time against the sum of trial times (scheduling, conversion, start-up);
* each worker's resident memory after each of its trials (flat or not);
* a rerun of the serial batch (every trial skipped): the cost of resuming.

Usage::

    python benchmarks/bench_batch.py                  # writes benchmarks/results_batch.json
    python benchmarks/bench_batch.py --trials 40 --dask
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

GAIT = "opensim-gait2354-subject01"
TENDOF = "opensim-gait10dof18musc-subject01"
HAMNER = "opensim-hamner-subject02-run"
SHARED = [  # (label, model, motion, measured)
    ("walk_ik", f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_ik.mot", f"{GAIT}/subject01_walk1_grf.xml"),
    ("walk_rra_full", f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto",
     f"{GAIT}/subject01_walk1_grf.xml"),
    ("walk_rra", f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto",
     f"{GAIT}/subject01_walk1_grf.xml"),
    ("tendof_ik", f"{TENDOF}/subject01.osim", f"{TENDOF}/subject01_walk_IK.mot", f"{TENDOF}/subject01_walk_grf.xml"),
    ("run_ik", f"{HAMNER}/subject02_scaled.osim", f"{HAMNER}/subject02_running_ik.mot", f"{HAMNER}/External_Loads.xml"),
]


def write_manifest(folder: Path, n: int, models: int = 0) -> Path:
    """N rows cycling through the shared trials; with ``models``, N walking trials over that many distinct
    models (byte-different copies of the gait2354 model in ``folder``: a comment appended), for the memory check."""
    from cfmest.data import data_path

    lines = ["model,motion,measured,name"]
    if models:
        _, model, motion, measured = SHARED[0]
        text = data_path(model).read_text()
        for k in range(models):
            (folder / f"model{k:03d}.osim").write_text(text + f"<!-- copy {k} -->\n")
        for i in range(n):
            k = i * models // n
            lines.append(f"{folder / f'model{k:03d}.osim'},{data_path(motion)},{data_path(measured)},m{k:03d}_{i:05d}")
    for i in range(0 if models else n):
        label, model, motion, measured = SHARED[i % len(SHARED)]
        lines.append(f"{data_path(model)},{data_path(motion)},{data_path(measured)},{label}_{i:05d}")
    path = folder / "manifest.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _f(x):
    return float(x) if x not in ("", None) else 0.0


def _own(r) -> float:
    """A trial's frames' own cost (s): kinematics, estimate and flags (StageTimes fields of timings.csv)."""
    return _f(r["filtering_s"]) + _f(r["estimation_s"]) + _f(r["flags_s"])


def analyse(out: Path, wall: float, label: str) -> dict:
    from cfmest.app.batch import read_table

    trials = {r["name"]: r for r in read_table(out / "trials.csv")}
    t = read_table(out / "timings.csv")
    by_worker: dict[str, list] = {}
    for r in t:
        by_worker.setdefault(r["worker"], []).append(r)
    warm, first = [], []
    for rows in by_worker.values():
        first.append(rows[0])
        warm += rows[1:]
    sec = [_f(r["seconds"]) for r in t]
    own = [_own(r) for r in t]
    over_warm = [_f(r["seconds"]) - _own(r) for r in warm]
    per_kind: dict[str, dict] = {}
    for r in warm:
        kind = r["name"].rsplit("_", 1)[0]
        d = per_kind.setdefault(kind, {"frames": int(trials[r["name"]]["frames"] or 0), "seconds": [], "overhead": [],
                                       "load": [], "write": []})
        d["seconds"].append(_f(r["seconds"]))
        d["overhead"].append(_f(r["seconds"]) - _own(r))
        d["load"].append(_f(r["reading_s"]) + _f(r["setup_s"]))
        d["write"].append(_f(r["files_s"]))
    kinds = {k: {"frames": d["frames"], "median_s": statistics.median(d["seconds"]),
                 "median_overhead_s": statistics.median(d["overhead"]), "median_load_s": statistics.median(d["load"]),
                 "median_write_s": statistics.median(d["write"]), "n": len(d["seconds"])}
             for k, d in sorted(per_kind.items())}
    mem = {}
    for w, rows in by_worker.items():
        rss = [_f(r["rss_mb"]) for r in rows]
        q = max(1, len(rss) // 10)
        mem[w] = {"trials": len(rss), "first_mb": rss[0], "after_10pct_mb": statistics.median(rss[:q]),
                  "last_10pct_mb": statistics.median(rss[-q:]), "max_mb": max(rss), "min_mb": min(rss),
                  "series_mb": [[i + 1, rss[i]] for i in sorted({min(len(rss) - 1, k * len(rss) // 10)
                                                                  for k in range(11)})]}
    n = len(t)
    return {
        "label": label, "trials": n, "wall_s": wall, "trials_per_hour": 3600 * n / wall,
        "done": sum(r["status"] == "done" for r in trials.values()),
        "failed": sum(r["result"] == "failed" for r in trials.values()),
        "sum_trial_s": sum(sec), "sum_frames_own_s": sum(own),
        "median_overhead_warm_s": statistics.median(over_warm) if over_warm else None,
        "mean_overhead_warm_s": statistics.mean(over_warm) if over_warm else None,
        "p90_overhead_warm_s": sorted(over_warm)[int(0.9 * len(over_warm))] if over_warm else None,
        "first_trial_per_worker_s": [_f(r["seconds"]) for r in first],
        "batch_outside_trials_s": wall - sum(sec) / max(len(by_worker), 1),
        "kinds": kinds, "memory": mem,
    }


def run(manifest: Path, out: Path, **kw) -> float:
    from cfmest.app.batch import run_batch

    t = time.perf_counter()
    run_batch(manifest, out, options={"no_plots": True}, **kw)
    return time.perf_counter() - t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--dask", action="store_true", help="also on a Dask LocalCluster of --jobs workers")
    ap.add_argument("--out", default=str(Path(__file__).with_name("results_batch.json")))
    ap.add_argument("--memory", type=int, default=0, metavar="N",
                    help="only the memory check: N trials with --jobs workers, each worker's RSS after each trial")
    ap.add_argument("--models", type=int, default=0, metavar="M",
                    help="with --memory: the N trials spread over M distinct models (walking trials)")
    args = ap.parse_args(argv)
    if args.memory:
        return memory_only(args)
    import warnings

    warnings.simplefilter("ignore")
    res = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count(),
                       "loadavg_before": os.getloadavg()}}
    with tempfile.TemporaryDirectory(prefix="cfmest-bench-batch-") as tmp:
        tmp = Path(tmp)
        manifest = write_manifest(tmp, args.trials)
        # warm the model cache and numba's on-disk kernel cache once (a batch's first run converts each model)
        t = time.perf_counter()
        run(manifest, tmp / "serial", jobs=1)
        cold = time.perf_counter() - t
        import shutil

        for p in (tmp / "serial").iterdir():  # keep the converted models, compute every trial again
            if p.name != ".cfmest-batch":
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        res["serial_first_run_s"] = cold
        res["serial"] = analyse(tmp / "serial", run(manifest, tmp / "serial", jobs=1), "serial")
        t = time.perf_counter()
        run(manifest, tmp / "serial", jobs=1)
        res["rerun_all_skipped_s"] = time.perf_counter() - t
        res[f"j{args.jobs}"] = analyse(tmp / f"j{args.jobs}", run(manifest, tmp / f"j{args.jobs}", jobs=args.jobs),
                                       f"-j {args.jobs}")
        if args.dask:
            res["dask"] = analyse(tmp / "dask", run(manifest, tmp / "dask", jobs=args.jobs, local_cluster=True),
                                  f"Dask LocalCluster {args.jobs}")
        from cfmest.app.batch import read_table

        a = read_table(tmp / "serial" / "trials.csv")
        b = read_table(tmp / f"j{args.jobs}" / "trials.csv")
        res["tables_equal_serial_vs_parallel"] = [{k: v for k, v in r.items() if k != "status"} for r in a] == \
            [{k: v for k, v in r.items() if k != "status"} for r in b]
    res["machine"]["loadavg_after"] = os.getloadavg()
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))
    return 0


def memory_only(args) -> int:
    import warnings

    warnings.simplefilter("ignore")
    res = {"machine": {"cpus": os.cpu_count(), "loadavg_before": os.getloadavg()}}
    with tempfile.TemporaryDirectory(prefix="cfmest-bench-batch-") as tmp:
        tmp = Path(tmp)
        manifest = write_manifest(tmp, args.memory, args.models)
        res["models"] = args.models
        res["memory_run"] = analyse(tmp / "out", run(manifest, tmp / "out", jobs=args.jobs), f"-j {args.jobs}")
    res["machine"]["loadavg_after"] = os.getloadavg()
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res["memory_run"]["memory"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
