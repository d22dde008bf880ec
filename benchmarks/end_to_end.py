"""End-to-end benchmark of ``cfmest estimate`` (a script, not a test): docs/performance.md.

Makes a long motion from the shared RRA walk of gait2354 subject01 (the trial played
forwards, backwards, forwards ... at its own frame rate until ``--frames`` frames: every
coordinate stays continuous, so the filter sees no jumps), writes it as a ``.mot``, and
runs ``cfmest estimate MODEL MOTION -o OUT --no-plots -q`` on it ``--runs`` times as a
fresh process, with the model already converted (a URDF made by ``cfmest convert``, as
a user would reuse it). Reports, per run and as medians:

* the wall time of the whole process and the command's own stages from its
  ``_summary.json``: per frame, reading, filtering, estimation, flags, writing; once per
  run, the model (loaded from the URDF) and the start-up (compiled code loaded, imports);
* frames/s over the per-frame stages (reading + filtering + estimation + flags + writing);
* one ``pin.rnea`` per frame on the same model and frames, measured in the same run,
  and the ratio (per-frame cost of the command) / (one RNEA).

Usage::

    python benchmarks/end_to_end.py                 # 20 000 frames, 5 runs; writes benchmarks/end_to_end.json
    python benchmarks/end_to_end.py --frames 50000 --runs 3
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cfmest import Model, read_storage  # noqa: E402
from cfmest.data import data_path  # noqa: E402
from cfmest.osim.storage import Table, write_storage  # noqa: E402

OSIM = "opensim-gait2354-subject01/subject01_simbody_adjusted.osim"
RRA = "opensim-gait2354-subject01/subject01_walk1_RRA_full_Kinematics_q.sto"
STAGES = ("reading_s", "filtering_s", "estimation_s", "flags_s", "writing_s")
ONCE = ("setup_s", "startup_s", "compile_s")


def long_motion(frames: int) -> Table:
    """The RRA walk played forwards and backwards at its own rate until ``frames`` frames."""
    t = read_storage(data_path(RRA))
    n = len(t.time)
    order = []
    forward = True
    while len(order) < frames:
        order.extend(range(n) if forward else range(n - 2, 0, -1))
        forward = not forward
    idx = np.array(order[:frames])
    dt = float(np.median(np.diff(t.time)))
    return Table(time=t.time[0] + dt * np.arange(frames), columns=t.columns, data=t.data[idx],
                 name=f"walk1_x{frames}", in_degrees=t.in_degrees)


def rnea_per_frame(urdf: Path, motion: Path) -> float:
    """Median over frames of one ``pin.rnea`` (s) on the model's ``q, v, a`` of the motion."""
    import pinocchio as pin

    from cfmest import motion_kinematics

    model = Model.load(urdf)
    state = motion_kinematics(model, read_storage(motion))
    m, d = model.model, model.model.createData()
    q, v, a = state.q, state.v, state.a
    for i in range(min(200, len(q))):  # warm-up
        pin.rnea(m, d, q[i], v[i], a[i])
    ns = np.empty(len(q))
    clock = time.perf_counter_ns
    for i in range(len(q)):
        t0 = clock()
        pin.rnea(m, d, q[i], v[i], a[i])
        ns[i] = clock() - t0
    return float(np.median(ns)) * 1e-9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20_000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).with_name("end_to_end.json")))
    ap.add_argument("--mode", choices=("contact", "paper"), default="contact",
                    help="the estimator's mode (cfmest estimate --mode; default contact, the CLI's default)")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="cfmest-e2e-"))
    motion = work / f"walk1_x{args.frames}.mot"
    write_storage(motion, long_motion(args.frames))
    urdf = work / "subject01.urdf"
    cli = [sys.executable, "-m", "cfmest.app.cli"]
    subprocess.run([*cli, "convert", str(data_path(OSIM)), "-o", str(urdf), "-q"], check=True)
    subprocess.run([*cli, "estimate", str(urdf), str(motion), "-o", str(work / "warm"), "--no-plots", "-q",
                    "--mode", args.mode],
                   check=True)  # the kernel's compile goes to the disk cache here, not into the runs
    runs = []
    for r in range(args.runs):
        out = work / f"run{r}"
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        subprocess.run([*cli, "estimate", str(urdf), str(motion), "-o", str(out), "--no-plots", "-q", "--mode", args.mode],
                       check=True)
        wall = time.perf_counter() - t0
        timings = json.loads((out / f"{motion.stem}_summary.json").read_text())["timings"]
        per_frame = sum(timings[k] for k in STAGES)
        rnea = rnea_per_frame(urdf, motion)
        runs.append({"wall_s": wall, "load_1min": load, **{k: timings.get(k) for k in STAGES + ONCE},
                     "per_frame_stages_s": per_frame, "frames_per_s": args.frames / per_frame,
                     "rnea_us": rnea * 1e6, "ratio_to_rnea": per_frame / args.frames / rnea})
        print(f"run {r}: {runs[-1]['frames_per_s']:.0f} frames/s over the per-frame stages "
              f"({per_frame:.3f} s; wall {wall:.2f} s), one rnea {rnea * 1e6:.2f} µs, ratio "
              f"{runs[-1]['ratio_to_rnea']:.1f}, load {load:.2f}", flush=True)
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0] if runs[0][k] is not None}
    result = {"frames": args.frames, "runs": runs, "median": med, "uptime": os.popen("uptime").read().strip(),
              "cpus": os.cpu_count()}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(med, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
