"""The ``cfmest`` command line.

Every command reports bad input as one line, ``cfmest: error: <file>:<line>: <problem>``,
exits with status 2, prints no traceback and leaves no partial output (every
output is computed first, written to temporary files and renamed into place).
Warnings are one line each, ``cfmest: warning: <file>: <what>``. An unexpected
failure (a bug) is one line ``cfmest: internal error: ...`` and exit status 3
(``CFMEST_DEBUG=1`` shows its traceback).

This module is argparse only: the numerical stack (NumPy, Pinocchio, Numba) is imported
inside the commands, so ``cfmest --help`` and ``cfmest --version`` stay fast. ``-q`` goes
before or after the command.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

from .. import __version__
from ..errors import CfmestError
from .options import add_estimate_arguments, add_estimator_args, add_filter_args, add_model_args, finite, number, whole


def _one_line_warnings(shown: bool = True):
    """Warnings as one line each on stderr (``shown``), or none at all (``-q``: errors only)."""
    def show(message, category, filename, lineno, file=None, line=None):
        if shown:
            print(f"cfmest: warning: {_one_line(message)}", file=sys.stderr)

    warnings.showwarning = show


def filter_spec(args, motion=None):
    """The kinematics filter of parsed arguments (:func:`cfmest.app.job.filter_spec`, for the motion table when given)."""
    from .job import EstimateOptions
    from .job import filter_spec as job_filter_spec

    return job_filter_spec(EstimateOptions.from_namespace(args), motion, getattr(args, "motion", "") or "")


def _load_model(args):
    """The model of ``args.model``, with the feet of ``--feet`` when given (:func:`cfmest.app.job.load_model`
    without the feet check: ``cfmest convert`` and ``id`` take a model without feet)."""
    from ..errors import InputError
    from ..model.model import Model

    feet = getattr(args, "feet", None)
    if feet and Path(args.model).suffix.lower() != ".osim":
        raise InputError("--feet applies to .osim models; for a URDF, convert the .osim again with --feet", args.model)
    return Model.load(args.model, feet=feet) if feet else Model.load(args.model)


def _complete_motion(model, motion, args):
    """The motion table, with missing coordinates held at their defaults when ``--allow-missing-coordinates``."""
    if getattr(args, "allow_missing_coordinates", False):
        from ..motion.motion import with_defaults

        return with_defaults(model, motion)
    return motion


def _read_motion(path):
    """The motion table, read before the (slower) model so that a bad file fails fast."""
    from ..osim.storage import read_storage

    return read_storage(path)


def _read_loads(path, grf_ok: bool = True):
    """Read an ExternalLoads document and its data (or a plain GRF file, when ``grf_ok``) once,
    early, so that a bad file fails fast: the :class:`~cfmest.osim.loads.MeasuredLoads` that the
    command passes on (None without a path)."""
    if not path:
        return None
    from ..errors import InputError
    from ..osim.loads import is_grf_storage
    from ..osim.loads import read_measured_loads

    if not grf_ok and is_grf_storage(path):
        raise InputError("a plain GRF file does not say which body each plate acts on; cfmest id needs an "
                         "ExternalLoads XML (estimate and calibrate --measured accept a GRF file)", path)
    return read_measured_loads(path)


def _check_output(folder, names=(), inputs=()) -> None:
    """Fail early, before any computing, when ``folder`` cannot take the outputs: not a folder or not
    writable, or (given the output ``names`` and the command's ``inputs``) the output rule refuses a name
    (:func:`cfmest.osim.storage.claim_outputs`; the writing checks it again)."""
    from ..osim.storage import check_output_folder, claim_outputs

    claim_outputs(folder, names, inputs)
    check_output_folder(folder)


def _claim_files(paths, inputs) -> None:
    """The output rule for single files (each checked in its own folder); no two outputs on one path."""
    import os

    from ..errors import InputError
    from ..osim.storage import claim_outputs

    seen = set()
    for p in paths:
        key = os.path.abspath(p)
        if key in seen:
            raise InputError("two outputs of this command would be written to this one path", p)
        seen.add(key)
        claim_outputs(p.parent, [p.name], inputs)


def cmd_convert(args) -> int:
    from ..errors import InputError
    from ..model.convert import SIDECAR_SUFFIX, sidecar_path, write_urdf
    from ..osim.storage import record_outputs

    out = Path(args.output) if args.output else Path(args.model).with_suffix(".urdf")
    if out.is_dir():
        raise InputError("the output URDF path is an existing folder", out)
    if out.name.endswith(SIDECAR_SUFFIX):
        raise InputError(f"the output URDF path names a sidecar ({SIDECAR_SUFFIX}): give the URDF's own path", out)
    inputs = [args.model, args.exo]
    outputs = [out, sidecar_path(out)] + ([Path(args.mjcf)] if getattr(args, "mjcf", None) else [])
    _claim_files(outputs, inputs)  # never over the model, the spec, or a file cfmest did not write
    spec = None
    if args.exo:  # read the spec before writing anything
        from ..model.exo import load_exo_spec

        spec = load_exo_spec(args.exo)
    existed = {p: p.exists() for p in (out, sidecar_path(out))}
    culprit = args.model
    mjcf = _build_mjcf(args) if getattr(args, "mjcf", None) else None  # issue 16: before writing anything
    if args.feet:  # named feet checked against the model (cfmest.model.feet.check_feet) before writing
        _load_model(args)
    try:
        conv = write_urdf(args.model, out, feet=args.feet)
        mass = conv.model.total_mass
        culprit = args.exo
        if spec is not None:
            from ..model.exo import write_urdf_with_exo

            write_urdf_with_exo(out, spec)
            mass += sum(link.mass for link in spec.links)
    except BaseException as exc:
        for p, was in existed.items():  # no partial output: a human-only URDF is not what was asked for
            if not was:
                p.unlink(missing_ok=True)
        if isinstance(exc, InputError) and exc.path is None:
            raise type(exc)(exc.message, culprit, exc.line) from None
        raise
    record_outputs(out.parent, [out.name, sidecar_path(out).name])
    if not args.quiet:
        with_exo = f" with {spec.name}" if spec is not None else ""
        print(f"wrote {out} ({len(conv.moving_joints)} joints for {len(conv.model.coordinates)} coordinates, "
              f"{mass:.3f} kg{with_exo}) and {sidecar_path(out)}")
    if mjcf is not None:
        _write_mjcf(args, mjcf)
    if conv.feet_note:
        warnings.warn(f"{args.model}: no feet, so the model serves inverse dynamics but not estimation: "
                      f"{conv.feet_note}", stacklevel=1)
    return 0


def _build_mjcf(args):
    """The MJCF export of ``cfmest convert --mjcf`` (:mod:`cfmest.backends.mjcf`), built in memory."""
    from ..errors import InputError
    from ..backends.mjcf import build_mjcf

    if Path(args.model).suffix.lower() != ".osim":
        raise InputError("--mjcf converts an OpenSim .osim model", args.model)
    if Path(args.mjcf).is_dir():
        raise InputError("the output MJCF path is an existing folder", args.mjcf)
    return build_mjcf(args.model, feet=args.feet)


def _write_mjcf(args, export) -> None:
    from ..osim.storage import atomic_write_text, record_outputs

    atomic_write_text(Path(args.mjcf), export.xml)
    record_outputs(Path(args.mjcf).parent, [Path(args.mjcf).name])
    if not args.quiet:
        worst = max((c.max_error for c in export.couplings), default=0.0)
        soles = (f"sole spheres on {', '.join(export.foot_bodies.values())}" if export.foot_bodies
                 else "no feet, so no sole geometry")
        print(f"wrote {args.mjcf} (MuJoCo: {len(export.joints)} joints, {soles}, floor; "
              f"{len(export.couplings)} joint equalities, largest quartic deviation {worst:.1e})")


def cmd_id(args) -> int:
    t0 = time.perf_counter()
    motion = _read_motion(args.motion)
    loads = _read_loads(args.loads, grf_ok=False)
    from ..app.outputs import measured_inputs, write_all

    # its own stem: never overwrite the _id.sto (estimated loads) of cfmest estimate in the same folder
    name = f"{Path(args.motion).stem}_inverse_dynamics.sto"
    inputs = [args.model, args.motion, *measured_inputs(loads)]
    _check_output(args.output, [name, name.replace('.sto', '.json')], inputs)

    from ..app.inverse_dynamics import id_summary, inverse_dynamics_report
    from ..app.outputs import summary_json
    from ..osim.storage import atomic_write_text, write_storage

    spec = filter_spec(args, motion)
    model = _load_model(args)
    report = inverse_dynamics_report(model, _complete_motion(model, motion, args), loads, spec)
    stem = Path(name).stem
    text = summary_json(id_summary(report, model, args.motion, spec))
    paths = write_all(args.output, {name: lambda p: write_storage(p, report.table),
                                    f"{stem}.json": lambda p: atomic_write_text(p, text)}, inputs=inputs)
    if not args.quiet:
        print(f"wrote {paths[0]} and {paths[1].name} ({len(report.table.time)} frames, "
              f"{time.perf_counter() - t0:.2f} s)")
        if report.residual is not None:
            print(report.residual.line())
    return 0


def estimator_config(args):
    """The estimator settings of parsed arguments (:func:`cfmest.app.job.estimator_config`; factors unresolved)."""
    from .job import EstimateOptions
    from .job import estimator_config as job_config

    options = EstimateOptions.from_namespace(args)
    if not hasattr(args, "mode"):  # cfmest calibrate fits the factors of the paper's energy, in the paper's mode
        from dataclasses import replace

        options = replace(options, mode="paper")
    return job_config(options)


def _options(args):
    """The :class:`~cfmest.app.job.EstimateOptions` of ``cfmest estimate``'s arguments (an option that does not
    apply to the input is refused by the job, :func:`cfmest.app.job.compute_job`)."""
    from .job import EstimateOptions

    return EstimateOptions.from_namespace(args)


def cmd_estimate(args) -> int:
    """``cfmest estimate``: one :class:`~cfmest.app.job.TrialJob` (a session folder or a .b3d file: one per trial)."""
    from ..errors import InputError
    from .job import TrialJob, compute_job, write_job

    options = _options(args)
    if Path(args.model).suffix.lower() == ".b3d":  # issue 16: AddBiomechanics subject file
        return _estimate_b3d(args, options)
    if Path(args.model).is_dir():  # issue 16: an OpenCap session folder
        return _estimate_session(args, options)
    if args.motion is None:
        raise InputError("a motion file is needed (only a .b3d file or an OpenCap session folder holds its own "
                         "motions)", args.model)
    if getattr(args, "trial", None):
        raise InputError("--trial applies to .b3d files and OpenCap session folders", args.model)
    _check_output(args.output)
    if options.plots and os.environ.get("CFMEST_PRELOAD", "1") != "0":
        from .plots import preload

        preload()  # matplotlib imported beside the model and the kernel (cfmest.app.plots.preload)
    job = TrialJob(args.model, args.motion, args.output, args.measured, options=options)
    result = compute_job(job, progress=not args.quiet)
    t0 = time.perf_counter()
    paths = write_job(result)
    if not args.quiet:
        tm = result.run.timings
        written = time.perf_counter() - t0
        print(f"{len(result.run.estimate)} frames: estimation {tm.estimation_s:.2f} s ({tm.frames_per_s:.0f} frames/s); "
              f"reading {tm.reading_s:.2f} s, filtering {tm.filtering_s:.2f} s, flags {tm.flags_s:.2f} s, "
              f"figures {tm.figures_s:.2f} s, writing {max(written - tm.figures_s, 0.0):.2f} s; once per run: model "
              f"{tm.setup_s:.2f} s{' (cached conversion)' if tm.model_cached else ''}, start-up "
              f"{tm.startup_s:.2f} s (of which the kernel's {'compile' if tm.compile_s > 5 else 'load'} "
              f"{tm.compile_s:.2f} s). Wrote:")
        _print_written(paths, result)
    return 0


def _print_written(paths, result) -> None:
    """The files written, and the comparison with the measured loads when there are some."""
    from ..app.pipeline import compare

    for p in paths:
        print(f"  {p}")
    if result.measured is not None:
        print(compare(result.run, result.measured, "raw", mask=result.mask).table())


def _compute_all(args, jobs, model) -> list:
    """Every job computed (with one shared model) before any is written: bad input leaves no output."""
    from .job import compute_job

    return [compute_job(job, model=model, progress=not args.quiet) for job in jobs]


def _write_all(args, results) -> int:
    from .job import write_job

    for result in results:
        paths = write_job(result)
        if not args.quiet:
            tm = result.run.timings
            compared = " compared with the file's ground forces" if result.job.is_b3d else ""
            print(f"trial {result.run.stem}: {len(result.run.estimate)} frames{compared}, estimation "
                  f"{tm.estimation_s:.2f} s ({tm.frames_per_s:.0f} frames/s); wrote:")
            _print_written(paths, result)
    return 0


def _estimate_session(args, options) -> int:
    """``cfmest estimate SESSION_DIR -o OUT [--trial NAME]`` (:mod:`cfmest.app.opencap`): every trial (or the
    one named) with the session's model, each trial's files in ``OUT/<trial>/`` (:func:`cfmest.app.job.session_jobs`).
    Every trial is estimated before anything is written, so that bad input leaves no output."""
    from ..errors import InputError
    from .job import load_model, session_jobs

    if args.motion is not None:
        raise InputError("a session folder holds its own motions: give no motion file (choose a trial with --trial)",
                         args.motion)
    session, jobs = session_jobs(args.model, args.output, options, args.trial, args.measured)
    _check_output(args.output)
    model = load_model(session.model, options.feet)  # once for every trial
    return _write_all(args, _compute_all(args, jobs, model))


def _estimate_b3d(args, options) -> int:
    """``cfmest estimate SUBJECT.b3d -o OUT [--trial NAME]`` (:func:`cfmest.app.job.b3d_jobs`): every trial (or the
    one named) from the file's own model, each trial's files in ``OUT/<trial>/``, compared with its plates."""
    from ..errors import InputError
    from .job import b3d_jobs, load_model

    if args.motion is not None:
        raise InputError("a .b3d file holds its own motion: give no motion file (choose a trial with --trial)",
                         args.motion)
    if args.measured:
        raise InputError("--measured does not apply to a .b3d file (its own ground forces are compared)", args.model)
    jobs = b3d_jobs(args.model, args.output, options, args.trial)
    _check_output(args.output)
    model = load_model(args.model, options.feet)  # once for every trial
    return _write_all(args, _compute_all(args, jobs, model))


def cmd_demo(args) -> int:
    from ..app.demo import run_demo

    return run_demo(args)


def cmd_warmup(args) -> int:
    """``cfmest warmup``: compile, or load from the disk cache, every compiled step a run may need
    (for containers and cluster workers: the first trial then compiles nothing), and say how long."""
    from ..app.job import load_model
    from ..app.warmup import warm_up
    from ..data import data_path
    from ..errors import DataNotFoundError
    t0 = time.perf_counter()
    if args.model is None:
        try:
            args.model = data_path("opensim-gait2354-subject01/subject01_simbody_adjusted.osim")
        except DataNotFoundError as exc:
            raise DataNotFoundError(f"cfmest warmup without --model needs OpenSim's gait2354 example ({exc}); "
                                    "give any model with --model") from None
    model = load_model(args.model, args.feet)
    t_model = time.perf_counter() - t0
    seconds = warm_up(model)
    if not getattr(args, "quiet", False):
        from numba.core.config import CACHE_DIR

        where = CACHE_DIR or "beside cfmest's modules (__pycache__)"
        print(f"cfmest warmup: compiled steps ready in {seconds:.1f} s (model {t_model:.1f} s); cached in {where}")
    return 0


def _grid(text: str, name: str):
    import numpy as np

    from ..errors import InputError

    try:
        lo, hi, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise InputError(f"{name}: {text!r} is not START:STOP:STEP") from None
    if not all(np.isfinite((lo, hi, step))):
        raise InputError(f"{name}: {text!r} has a non-finite number")
    if step <= 0 or hi < lo:
        raise InputError(f"{name}: empty grid {text!r}")
    if lo <= 0:
        raise InputError(f"{name}: {text!r} starts at {lo:g}; energy factors must be > 0")
    if (hi - lo) / step > 10000:
        raise InputError(f"{name}: {text!r} has more than 10000 points")
    return np.round(np.arange(lo, hi + step / 2, step), 10)


def cmd_calibrate(args) -> int:
    import numpy as np

    motion = _read_motion(args.motion)
    loads = _read_loads(args.measured)
    _check_output(args.output)

    from ..app.outputs import write_all
    from ..app.pipeline import Progress, measured_at_frames
    from ..errors import InputError
    from ..method.calibrate import calibrate
    from ..method.estimator import Estimator
    from ..motion.motion import motion_kinematics
    from ..osim.storage import atomic_write_text

    spec = filter_spec(args, motion)
    model = _load_model(args)
    model.require_feet()
    state = motion_kinematics(model, _complete_motion(model, motion, args), spec)
    meas, _ = measured_at_frames(model, loads, state.time, q=state.q)
    mask = None
    if args.train:
        try:
            t0, t1 = (float(x) for x in args.train.split(":"))
        except ValueError:
            raise InputError(f"--train: {args.train!r} is not T0:T1") from None
        mask = (state.time >= t0) & (state.time <= t1)
        if not mask.any():
            raise InputError(f"--train {args.train}: no frame of the motion in that window")
    import warnings

    est = Estimator(model, estimator_config(args))
    est.warm_up()
    bar = Progress(not args.quiet)
    estimate = est.estimate(state, progress=bar)  # the support states, once for both calls below
    bar.close()
    cal = calibrate(est, state, meas, mask, q0=args.q0, q1=_grid(args.q1, "--q1"), q2=_grid(args.q2, "--q2"),
                    estimate=estimate)
    if cal.frames == 0:
        raise InputError(f"no double-support frame{' in --train ' + args.train if args.train else ''}: nothing to "
                         "calibrate the energy's factors on", args.motion)
    edges = [f"{n}={v:g} is the {'lower' if v == g[0] else 'upper'} end of --{n}"
             for n, v, g in (("q1", cal.best[1], cal.q1), ("q2", cal.best[2], cal.q2))
             if len(g) > 1 and v in (g[0], g[-1])]
    if edges:
        warnings.warn(f"{args.motion}: the best factors lie on the edge of the grid ({'; '.join(edges)}): the "
                      "minimum may lie outside it; widen the grid", stacklevel=1)
    outdir = Path(args.output)
    stem = Path(args.motion).stem
    result = {"factors": {"q0": cal.best[0], "q1": cal.best[1], "q2": cal.best[2]}, "weights": cal.weights,
              "rmse_N": float(cal.rmse.min()), "frames": cal.frames, "seconds": cal.seconds,
              "train": args.train, "motion": str(args.motion), "model": str(args.model),
              "grid": {"q1": cal.q1.tolist(), "q2": cal.q2.tolist()}}
    if mask is not None:
        test = None
        if (~mask).any():
            test = calibrate(est, state, meas, ~mask, q0=args.q0, q1=np.array([cal.best[1], 2.1]),
                             q2=np.array([cal.best[2], 0.1]), estimate=estimate)
        if test is not None and test.frames > 0:
            result["out_of_sample"] = {"frames": test.frames, "rmse_N_calibrated": float(test.rmse[0, 0]),
                                       "rmse_N_paper_factors": float(test.rmse[1, 1])}
        else:  # no score rather than a perfect-looking 0.00 N
            result["out_of_sample"] = {"frames": 0, "rmse_N_calibrated": None, "rmse_N_paper_factors": None}
            warnings.warn(f"{args.motion}: no double-support frame outside --train {args.train}: no out-of-sample "
                          "error (the fit is judged on its own training frames only)", stacklevel=1)
    from ..app.outputs import summary_json

    text = summary_json(result)
    write_all(outdir, {f"{stem}_calibration.json": lambda p: atomic_write_text(p, text)},
              {f"{stem}_calibration.png": _surface_figure(cal)})
    if not args.quiet:
        print(f"best factors q0={cal.best[0]:g} q1={cal.best[1]:g} q2={cal.best[2]:g}: RMS force error "
              f"{cal.rmse.min():.2f} N over {cal.frames} double-support frames; "
              f"{cal.rmse.size} weight sets in {cal.seconds:.2f} s")
        if result.get("out_of_sample", {}).get("frames"):
            o = result["out_of_sample"]
            print(f"out of sample ({o['frames']} frames outside --train): {o['rmse_N_calibrated']:.2f} N calibrated, "
                  f"{o['rmse_N_paper_factors']:.2f} N with the paper's factors")
        print(f"wrote {outdir / (stem + '_calibration.json')} and {outdir / (stem + '_calibration.png')}")
    return 0


def _surface_figure(cal):
    from ..app.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 5))
    im = ax.pcolormesh(cal.q2, cal.q1, cal.rmse, shading="nearest", cmap="viridis")
    ax.plot([cal.best[2]], [cal.best[1]], "r*", ms=12)
    ax.set_xlabel("q2 (ankle factor)")
    ax.set_ylabel("q1 (knee factor)")
    ax.set_title(f"RMS force error (N), q0 = {cal.q0:g}")
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------- compare and split (cfmest.app.compare)
def _compare_args(p):
    """The filter, model and estimator options of ``cfmest estimate``, plus μ."""
    add_filter_args(p)
    add_model_args(p)
    add_estimator_args(p)
    p.add_argument("--mu", type=finite, default=0.8, help="friction coefficient of the qp method (> 0, default 0.8)")


def _compare_inputs(args):
    """``(options, model, motion table, filter, estimator config)`` of ``split`` and ``compare``: the motion read
    first, the model with ``--feet``, the options, filter and settings as for one trial job (:mod:`cfmest.app.job`)."""
    from .job import EstimateOptions, load_model
    from .job import estimator_config as job_config
    from .job import filter_spec as job_filter

    options = EstimateOptions.from_namespace(args)
    motion = _read_motion(args.motion)
    model = load_model(args.model, options.feet)
    motion = _complete_motion(model, motion, args)
    return options, model, motion, job_filter(options, motion, args.motion), job_config(options, model)


def _window(text):
    from ..errors import InputError

    if not text:
        return None
    try:
        t0, t1 = (float(x) for x in text.split(":"))
    except ValueError:
        raise InputError(f"--window: {text!r} is not T0:T1") from None
    if not t0 < t1:
        raise InputError(f"--window {text}: empty window")
    return t0, t1


def _check_mu(mu: float):
    import math

    from ..errors import InputError

    if not (math.isfinite(mu) and mu > 0):
        raise InputError(f"--mu must be a positive number, got {mu!r}")


def cmd_compare(args) -> int:
    _check_mu(args.mu)
    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    measured, combined = _read_loads(args.measured), _read_loads(args.combined)

    from ..app.compare import run_comparison, write_comparison
    from ..app.pipeline import Progress

    _, model, motion, spec, config = _compare_inputs(args)
    bar = Progress(not getattr(args, "quiet", False), "method runs")
    cmp = run_comparison(model, motion, measured, methods=args.methods, modes=modes, combined=combined, spec=spec,
                         config=config, mu=args.mu, window=_window(args.window), progress=bar)
    bar.close()
    from ..app.outputs import measured_inputs

    paths = write_comparison(cmp, args.output, plots=not args.no_plots,
                             inputs=[args.model, args.motion, *measured_inputs(measured), *measured_inputs(combined)])
    if not getattr(args, "quiet", False):
        print(cmp.markdown())
        print("wrote:")
        for p in paths:
            print(f"  {p}")
    return 0


def cmd_split(args) -> int:
    import dataclasses
    import json as _json

    import numpy as np

    _check_mu(args.mu)
    combined, measured = _read_loads(args.combined), _read_loads(args.measured)

    from ..app.compare import run_split
    from ..app.outputs import write_outputs
    from ..app.pipeline import measured_at_frames
    from ..baselines import LABELS
    from ..method.support import Support
    from ..osim.storage import atomic_write_text
    from .job import TrialJob, job_record

    options, model, motion, spec, config = _compare_inputs(args)
    run, dist = run_split(model, motion, combined, args.method, spec, config, args.mu)
    # its own stem: never overwrite the files of cfmest estimate on the same motion in the same folder
    job = TrialJob(args.model, args.motion, args.output, args.measured, options=options)
    run = dataclasses.replace(run, name=f"{run.stem}_split", job=job_record(job))
    out = Path(args.output)
    from ..app.outputs import run_inputs, write_all

    extra = [f"{run.stem}.json"] + ([] if args.no_plots else [f"{run.stem}_cfm.png"])
    _check_output(out, extra, run_inputs(run, measured) + [str(args.combined)])  # before any file: all or nothing
    paths = write_outputs(run, args.output, measured=measured, plots=False)
    figs = {}
    if not args.no_plots:
        from ..app.plots import cfm_figure

        meas = measured_at_frames(model, measured, run.state.time, q=run.state.q)[0] if measured else None
        figs[f"{run.stem}_cfm.png"] = cfm_figure(run, meas)
    ds = dist.state == int(Support.DOUBLE)
    info = {"method": dist.method, "combined": str(args.combined), "frames": len(dist),
            "double_support_frames": int(ds.sum()), "flagged_frames": int(dist.flagged.sum()),
            "max_residual_force_N": float(np.nanmax(np.abs(dist.residual_force))) if len(dist) else None,
            "max_residual_moment_Nm": float(np.nanmax(np.abs(dist.residual))) if len(dist) else None}
    text = _json.dumps(info, indent=1) + "\n"
    paths += write_all(out, {f"{run.stem}.json": lambda p: atomic_write_text(p, text)}, figs)
    if not getattr(args, "quiet", False):
        print(f"{len(dist)} frames split with {LABELS.get(dist.method, dist.method)} "
              f"({int(ds.sum())} double support); wrote:")
        for p in paths:
            print(f"  {p}")
        if measured is not None:
            from ..app.pipeline import compare

            print(compare(run, measured, "raw").table())
    return 0


def add_compare_parser(subparsers):
    """Register ``cfmest compare`` on an argparse subparsers object; returns the parser."""
    methods = "ddcs, linear, sta, qp (needs proxsuite), minnorm"
    p = subparsers.add_parser(
        "compare", allow_abbrev=False, help="compare every load-distribution method against measured loads",
        description="Run the load-distribution methods (DDCS + minimum energy, linear CoM-ankle, smooth transition, "
                    "full-wrench QP, minimum norm) in both modes — the total wrench from the kinematics, and the "
                    "measured total split to the feet — and write OUTDIR/comparison.md and comparison.json (RMSE, "
                    "errors, r and CoP error per method, foot and component) and overlay plots comparison_<mode>.png.")
    p.add_argument("model", help=".osim (converted on the fly) or a URDF made by cfmest convert")
    p.add_argument("motion", help="coordinates .mot/.sto")
    p.add_argument("--measured", required=True, metavar="LOADS.xml", help="measured per-foot loads (ExternalLoads XML)")
    p.add_argument("--combined", metavar="LOADS.xml",
                   help="loads whose summed wrench is split in split mode (default: --measured, its plates summed)")
    p.add_argument("--methods", default="all", help=f"comma-separated methods (default all available: {methods})")
    p.add_argument("--modes", default="kinematics,split", help="comma-separated modes (default kinematics,split)")
    p.add_argument("--window", metavar="T0:T1", help="compare the frames in this time window only (s; the kinematics "
                                                     "from the whole motion)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--no-plots", action="store_true", help="do not write the figures")
    _compare_args(p)
    p.set_defaults(func=cmd_compare)
    return p


def add_split_parser(subparsers):
    """Register ``cfmest split`` on an argparse subparsers object; returns the parser."""
    p = subparsers.add_parser(
        "split", allow_abbrev=False, help="distribute a measured combined ground wrench (one plate under both feet) to the feet",
        description="Split mode: the combined ground wrench of a loads file (the sum of all its forces; one force for "
                    "a single plate under both feet) is distributed to the two feet with one method, using the "
                    "kinematics for everything else. Writes the files of cfmest estimate under the stem <stem>_split "
                    "(<stem>_split_cfm.mot, _cfm.xml, _id.sto, _id_per_kg.sto, _id_bwh.sto, _states.csv, _summary.json, _grf.csv, _events.csv, _cfm.png) and "
                    "<stem>_split.json, so that they never overwrite cfmest estimate's.")
    p.add_argument("model", help=".osim (converted on the fly) or a URDF made by cfmest convert")
    p.add_argument("motion", help="coordinates .mot/.sto")
    p.add_argument("--combined", required=True, metavar="LOADS.xml", help="loads whose summed wrench is split")
    p.add_argument("--method", default="ddcs", help="ddcs (default), linear, sta, qp or minnorm")
    p.add_argument("--measured", metavar="LOADS.xml", help="measured per-foot loads to compare with")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--no-plots", action="store_true", help="do not write the figure")
    _compare_args(p)
    p.set_defaults(func=cmd_split)
    return p


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cfmest", allow_abbrev=False, description="Ground contact forces and moments from kinematics "
                                "(DDCS + minimum energy, Li et al. 2023).")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors (no warnings, no progress)")
    p.add_argument("--verbose", "-v", action="store_true", help="also print each long stage and its time")
    p.add_argument("--version", action="version", version=f"cfmest {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("convert", allow_abbrev=False, help="convert an OpenSim model to URDF (+ .cfmest.json sidecar)",
                       description="Convert an OpenSim .osim model (4.x, or 3.x upgraded on reading) to a URDF and its sidecar "
                                   "(coordinate map, feet, up axis). A model without identifiable feet converts "
                                   "without feet (inverse dynamics only); --feet names them.")
    c.add_argument("model", help="OpenSim .osim model")
    c.add_argument("-o", "--output", help="output URDF (default: MODEL with .urdf)")
    c.add_argument("--exo", metavar="SPEC", help="exoskeleton spec (.toml, see docs/exoskeleton.md) merged into the URDF")
    c.add_argument("--mjcf", metavar="OUT.xml", help="also write a MuJoCo model (same dynamics, sole contact spheres, "
                                                    "floor; needs the mujoco extra)")
    add_model_args(c, motion=False)
    c.set_defaults(func=cmd_convert)

    i = sub.add_parser("id", allow_abbrev=False, help="inverse dynamics with measured loads",
                       description="Inverse dynamics of a motion with the loads of an ExternalLoads XML; "
                                   "writes OUTDIR/<motion stem>_inverse_dynamics.sto with OpenSim's column names "
                                   "(cfmest estimate's <stem>_id.sto holds the moments with the estimated loads) and "
                                   "<motion stem>_inverse_dynamics.json with the root (pelvis) residual, whose mean and "
                                   "peak are also printed. The loads are checked against the motion: swapped feet, "
                                   "centres of pressure in mm, a wrong up axis or loads of another motion are refused "
                                   "(docs/flags.md).")
    i.add_argument("model", help=".osim (converted on the fly) or a URDF made by cfmest convert")
    i.add_argument("motion", help="coordinates .mot/.sto")
    i.add_argument("--loads", help="ExternalLoads .xml (its datafile is read relative to it); without it the root "
                                   "carries the whole ground reaction (a warning)")
    i.add_argument("-o", "--output", default=".", help="output folder (default: .)")
    add_filter_args(i)
    add_model_args(i)
    i.set_defaults(func=cmd_id)

    e = sub.add_parser("estimate", allow_abbrev=False, help="estimate foot loads and joint moments from kinematics",
                       description="Estimate each foot's ground reaction force, centre of pressure and free moment, "
                                   "and the joint moments, from a motion alone. Writes to OUTDIR: <stem>_cfm.mot "
                                   "(OpenSim GRF columns), <stem>_cfm.xml (ExternalLoads for OpenSim's inverse dynamics), "
                                   "<stem>_id.sto (joint moments; _id_per_kg.sto and _id_bwh.sto: per kg and in per cent of body weight x "
                                   "height), <stem>_states.csv (support state, a, k, E, residual "
                                   "per frame), <stem>_summary.json, <stem>_grf.csv (tidy: per frame and foot, N and body "
                                   "weights), <stem>_events.csv (foot strike / off), and the figures <stem>_cfm.png, "
                                   "<stem>_energy.png, <stem>_stance.png, <stem>_cop.png and, with --measured, <stem>_moments.png "
                                   "(docs/outputs.md).")
    add_estimate_arguments(e)
    e.set_defaults(func=cmd_estimate)

    k = sub.add_parser("calibrate", allow_abbrev=False, help="fit the joint factors (q1 knee, q2 ankle) to measured loads",
                       description="Fit the energy's joint factors on double-support frames against measured loads, "
                                   "by the estimate's own search under every weight set of the grid (the DDCS and the torque terms of "
                                   "the grid candidates made once per frame, the minimum and its refinement per weight set). "
                                   "Writes <stem>_calibration.json (usable as --weights) and an error-surface figure.")
    k.add_argument("model")
    k.add_argument("motion")
    k.add_argument("--measured", required=True, metavar="LOADS.xml", help="measured loads (ExternalLoads XML)")
    k.add_argument("--q0", type=number(0.0, positive=True), default=1.0, help="hip-adduction factor, fixed, > 0 (default 1)")
    k.add_argument("--q1", default="0.1:5.0:0.1", help="knee factor grid START:STOP:STEP (default 0.1:5.0:0.1)")
    k.add_argument("--q2", default="0.1:5.0:0.1", help="ankle factor grid (default 0.1:5.0:0.1)")
    k.add_argument("--train", metavar="T0:T1", help="fit on frames in this time window only and report the rest out of sample")
    k.add_argument("--grid", type=whole(3, 100_000), default=200, help="grid points for a, 3 to 100000 (default 200)")
    k.add_argument("--flight-force", type=number(0.0), default=20.0, help="flight threshold (N, >= 0)")
    k.add_argument("-o", "--output", default=".", help="output folder")
    add_filter_args(k)
    add_model_args(k)
    k.set_defaults(func=cmd_calibrate)

    add_compare_parser(sub)
    add_split_parser(sub)
    from .batch import add_batch_parser  # issue 15: many trials

    add_batch_parser(sub)

    w = sub.add_parser("warmup", allow_abbrev=False, help="compile (or load) every compiled step now, once per install",
                       description="Compile, or load from Numba's disk cache, every compiled step a run may need and "
                       "print how long it took: for containers and cluster workers (the first trial then compiles "
                       "nothing). The compiled code is the same for every model.")
    w.add_argument("--model", default=None, help="a model (.osim or .urdf) to run on (default: gait2354 of cfmest demo)")
    w.add_argument("--feet", default=None, metavar="LEFT,RIGHT", help="foot bodies of an .osim model (as cfmest estimate's)")
    w.set_defaults(func=cmd_warmup)

    d = sub.add_parser("demo", allow_abbrev=False, help="run the whole pipeline on subject01 walk1 and print the validation table")
    d.add_argument("-o", "--output", default=None, help="output folder (default: a temporary folder)")
    d.set_defaults(func=cmd_demo)
    for command in sub.choices.values():  # -q, -v after the command too (SUPPRESS keeps one given before it)
        command.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS,
                             help="print nothing but errors (no warnings, no progress)")
        command.add_argument("--verbose", "-v", action="store_true", default=argparse.SUPPRESS,
                             help="also print each long stage and its time")
    return p


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 bad input, 3 internal error, 130 interrupted).

    Set the environment variable ``CFMEST_DEBUG=1`` to get the traceback of an
    internal error instead of its one-line report.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    from .progress import set_verbosity

    if args.quiet and getattr(args, "verbose", False):
        parser.error("-q and -v are exclusive")
    level = 0 if args.quiet else 2 if getattr(args, "verbose", False) else 1
    set_verbosity(level)
    _one_line_warnings(level > 0)
    if level == 0:  # errors only: no "compiling ..." line (cfmest.method.vec3), here and in workers
        os.environ["CFMEST_COMPILE_NOTICE"] = "0"
    try:
        return _run(args)
    finally:  # the library's defaults again (main may be called in-process): no stages, warnings shown
        set_verbosity(1, stages=False)
        _one_line_warnings(True)


def _run(args) -> int:
    """``args.func(args)`` with every failure turned into its one-line report and exit status (:func:`main`)."""
    try:
        return args.func(args)
    except CfmestError as exc:
        print(f"cfmest: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"cfmest: error: {_one_line(where + str(exc.strerror or exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cfmest: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: report it in one line, the traceback on request
        if os.environ.get("CFMEST_DEBUG"):
            raise
        print(f"cfmest: internal error: {type(exc).__name__}: {_one_line(exc)} (this is a bug in cfmest; "
              "set CFMEST_DEBUG=1 for the traceback)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
