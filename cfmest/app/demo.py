"""``cfmest demo``: the whole pipeline on OpenSim's subject01 walk1, validated against the force plates.

Data: the OpenSim gait2354 example (found by :func:`cfmest.data.data_path`),
adjusted model and RRA full-cycle kinematics, which are already smooth and
dynamically consistent, so no further low-pass is applied (``--cutoff 0``;
re-filtering at 6 Hz would add ~10 N of vertical error to the total force
itself). The paper's default joint factors. Raw comparison.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..data import data_path
from ..errors import DataNotFoundError
from ..method.estimator import EstimatorConfig
from ..motion.kinematics import FilterSpec
from ..app.metrics import PAPER_LI2023
from ..model.model import Model
from ..app.outputs import write_outputs
from ..app.pipeline import compare, run_estimation

TRIAL = "opensim-gait2354-subject01"


def run_demo(args) -> int:
    t0 = time.perf_counter()
    try:
        model_path = data_path(f"{TRIAL}/subject01_simbody_adjusted.osim")
        motion = data_path(f"{TRIAL}/subject01_walk1_RRA_full_Kinematics_q.sto")
        loads = data_path(f"{TRIAL}/subject01_walk1_grf.xml")
        data_path(f"{TRIAL}/subject01_walk1_grf.mot")
    except DataNotFoundError as exc:  # the CLI's one-line error on stderr, exit 2
        raise DataNotFoundError(f"cfmest demo needs OpenSim's gait2354 example: {exc}") from None
    model = Model.from_osim(model_path)
    run = run_estimation(model, motion, EstimatorConfig(mode="paper"), FilterSpec(None), progress=not args.quiet)
    outdir = Path(args.output) if args.output else Path(tempfile.mkdtemp(prefix="cfmest-demo-"))
    paths = write_outputs(run, outdir, measured=loads)
    report = compare(run, loads, "raw")
    if not args.quiet:
        print(f"cfmest demo: OpenSim gait2354 subject01 walk1, RRA kinematics, adjusted model ({model.total_mass:.1f} kg), "
              f"{len(run.estimate)} frames, paper's joint factors")
        print(report.table(paper=PAPER_LI2023))
        contact = compare(run_estimation(model, motion, EstimatorConfig(mode="contact"), FilterSpec(None)), loads, "raw")
        print("\nMean absolute error per foot (N), left / right:\n")
        print("| | AP | ML | vertical |\n|---|---|---|---|")
        for label, rep in (("Li et al. 2023", None), ("cfmest, the paper's method (--mode paper)", report),
                           ("cfmest, contact mode (the CLI's default, --mode contact)", contact)):
            cells = []
            for comp in ("AP", "ML", "vertical"):
                pair = [PAPER_LI2023[s][comp][0] if rep is None else rep.feet[s].components[comp].mae
                        for s in ("left", "right")]
                cells.append(f"{pair[0]:.2f} / {pair[1]:.2f}")
            print(f"| {label} | " + " | ".join(cells) + " |")
        print(f"\n{len(paths)} files (the paper's method) in {outdir} ({time.perf_counter() - t0:.1f} s in all, "
              f"{run.timings.frames_per_s:.0f} frames/s)")
    return 0
