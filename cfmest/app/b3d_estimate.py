"""``cfmest estimate SUBJECT.b3d``: every trial of an AddBiomechanics ``.b3d`` file estimated from the
file's own model and coordinates (read by :mod:`cfmest.backends.b3d`), compared with the file's own
ground forces, and written as the usual outputs per trial."""
from __future__ import annotations

from pathlib import Path

from ..backends.b3d import model_of, read_trial, trial_names
from ..model.feet import SIDES


def estimate_file(path, outdir, trial: str | None = None, config=None, plots: bool = True, feet=None,
                  progress: bool = False) -> list:
    """``cfmest estimate SUBJECT.b3d``: estimate every trial (or ``trial``) from the file's own model and
    coordinates, compare with the file's ground forces, and write the usual outputs per trial
    (``<file stem>_<trial>_cfm.mot`` ...; the summary's ``validation_raw`` holds the comparison, over the
    frames whose plates were assigned to feet). All trials are computed first, then written all or nothing.

    Returns:
        ``[(trial name, ValidationReport, paths)]``.
    """
    import time as _time

    from ..method.estimator import Estimate, Estimator
    from ..motion.kinematics import FilterSpec
    from ..osim.loads import write_external_loads
    from ..osim.storage import atomic_write_text, write_storage
    from .metrics import validation_report
    from .outputs import (
        cfm_table,
        external_loads,
        id_table,
        states_csv,
        summary,
        summary_json,
        write_all,
    )
    from .pipeline import EstimationRun

    names = trial_names(path) if trial is None else (trial,)
    model = model_of(path, feet)
    model.require_feet()
    est = Estimator(model, config)
    writers, figures, results = {}, {}, []
    for name in names:
        tr = read_trial(path, name, model=model)
        t0 = _time.perf_counter()
        frames = [est.step(tr.state.q[i], tr.state.v[i], tr.state.a[i], tr.state.c[i], tr.state.time[i])
                  for i in range(len(tr.state))]
        elapsed = _time.perf_counter() - t0
        e = Estimate.stack(frames, model.output_coordinates)
        stem_path = str(Path(path).with_name(f"{Path(path).stem}_{name}.b3d"))
        run = EstimationRun(model, stem_path, tr.state, e, est.config, FilterSpec(None),
                            {"estimation_s": elapsed, "frames_per_s": len(e) / max(elapsed, 1e-12)})
        report = validation_report({s: e.foot(s)[0] for s in SIDES}, {s: e.foot(s)[1] for s in SIDES},
                                   tr.force, tr.cop, model.total_mass, mask=tr.assigned)
        stem = run.stem
        cfm, loads = cfm_table(run), external_loads(run, f"{stem}_cfm.mot")
        summ = summary(run, report)
        summ["b3d"] = {"file": str(path), "trial": name, "frames_dropped": list(tr.dropped),
                       "frames_unassigned": int((~tr.assigned).sum()),
                       "note": "coordinates, velocities and accelerations as stored in the file (no filter)"}
        text = summary_json(summ)  # strict JSON, as every summary cfmest writes
        writers[f"{stem}_cfm.mot"] = lambda p, t=cfm: write_storage(p, t)
        writers[f"{stem}_cfm.xml"] = lambda p, x=loads: write_external_loads(p, x)
        if e.joint_moments is not None:
            writers[f"{stem}_id.sto"] = lambda p, t=id_table(run): write_storage(p, t)
        writers[f"{stem}_states.csv"] = lambda p, t=states_csv(run): atomic_write_text(p, t)
        writers[f"{stem}_summary.json"] = lambda p, t=text: atomic_write_text(p, t)
        if plots:
            from .plots import cfm_figure

            figures[f"{stem}_cfm.png"] = cfm_figure(run, tr.force)
        results.append((name, report, stem))
    paths = write_all(outdir, writers, figures)
    return [(name, report, [p for p in paths if p.name.startswith(stem + "_")]) for name, report, stem in results]
