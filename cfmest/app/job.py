"""One trial job: the inputs and options of estimating one trial, and the one function that runs it.

Every way of estimating a trial builds a :class:`TrialJob` and calls :func:`compute_job` then
:func:`write_job` (several trials are all computed before any is written): ``cfmest estimate MODEL MOTION`` (:func:`cfmest.app.cli.cmd_estimate`), an OpenCap
session folder (:func:`session_jobs`), an AddBiomechanics ``.b3d`` file (:func:`b3d_jobs`) and
each trial of ``cfmest batch`` (:mod:`cfmest.app.batch`). So one trial gives the same forces
and the same files whichever way it is run.

A job's steps, in order (the stage each one is timed under, :class:`~cfmest.app.pipeline.StageTimes`):

1. *reading*: the motion (a file, an in-memory :class:`~cfmest.osim.storage.Table`, or a ``.b3d``
   trial) and the measured loads, before the slower model, so that a bad file fails fast;
2. *setup*: the model (given, or loaded: ``--feet``), its feet checked, ``--exo`` merged
   (:class:`cfmest.model.exo.Exoskeleton`), missing coordinates held when allowed, the energy
   weights resolved, the filter chosen (:func:`filter_spec`), the measured loads checked
   against the model;
3. kinematics, estimate and flags (:func:`cfmest.app.pipeline.run_estimation`);
4. the exoskeleton's device moments with the estimated loads (``exo_<joint>_moment`` in ``_id.sto``);
5. *writing*: every output (:func:`cfmest.app.outputs.write_outputs`), all or nothing.

The summary (``<stem>_summary.json``) records the job under ``"job"``: every option
(:class:`EstimateOptions`, defaults included), the inputs, the cfmest version, the command
(``sys.argv`` unless the job says otherwise) and the time it ran (ISO 8601, UTC).

This module imports only the standard library at load time (the command line reads its
defaults from :data:`DEFAULTS` without loading NumPy).
"""
from __future__ import annotations

import sys
import time as _time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

#: the estimator's modes; the first is the default everywhere (library, command line, batch)
MODES = ("contact", "paper")
#: mode "contact": continuity of the shares through double support; the first is the default
CONTINUITY = ("phase", "causal", "none")
#: Hz: the default low-pass cut-off of the coordinates (none for a motion that is already smooth)
DEFAULT_CUTOFF = 6.0


@dataclass(frozen=True)
class EstimateOptions:
    """Every option of estimating one trial, each with its one default (the command line's too).

    Attributes:
        mode: "contact" (each foot's contact region from its kinematics, continuous load transfer
            through double support; docs/method.md §8-9) or "paper" (Li et al. 2023 as published).
        weights: the energy's weights as given: ``"q0,q1,q2"``, ``"name=w,..."``, a JSON object or a
            calibration ``.json`` (:func:`parse_weights`); None: the paper's factors.
        continuity: mode "contact": the shares through double support — "phase" (whole phases,
            offline), "causal" (frame by frame, no look-ahead, what a controller's ``step`` does) or
            "none" (:class:`cfmest.method.phases.ContinuityConfig`).
        grid: grid points on the left sole for ``a``.
        flight_force: N; flight below this vertical force.
        ground_height: m along the model's up axis; None: the model's, unless the feet never
            reach it (:func:`cfmest.app.pipeline.choose_ground`).
        cutoff: Hz; low-pass cut-off of the coordinates; None: :data:`DEFAULT_CUTOFF` unless the
            motion is already smooth; 0: no filter.
        filter: "opensim" or "butter" (:class:`cfmest.motion.kinematics.FilterSpec`).
        filter_order: Butterworth order of one pass.
        feet: ``"LEFT,RIGHT"`` foot bodies of an ``.osim`` model (None: found by name).
        exo: exoskeleton spec (``.toml``) merged into the model; its device moments are written.
        allow_missing_coordinates: hold coordinates the motion lacks at their defaults.
        plots: write the figures.
        b3d_accelerations: a ``.b3d`` trial: use the file's own velocities and accelerations
            instead of filtering and differentiating its coordinates like any motion.
    """

    mode: str = MODES[0]
    continuity: str = CONTINUITY[0]
    weights: str | None = None
    grid: int = 200
    flight_force: float = 20.0
    ground_height: float | None = None
    cutoff: float | None = None
    filter: str = "opensim"
    filter_order: int = 3
    feet: str | None = None
    exo: str | None = None
    allow_missing_coordinates: bool = False
    plots: bool = True
    b3d_accelerations: bool = False

    @classmethod
    def from_namespace(cls, ns) -> EstimateOptions:
        """The options of parsed command-line arguments (an option a command lacks keeps its default)."""
        d: dict[str, Any] = {}
        for f in fields(cls):
            if f.name == "plots":
                if hasattr(ns, "no_plots"):
                    d["plots"] = not ns.no_plots
            elif hasattr(ns, f.name):
                d[f.name] = getattr(ns, f.name)
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


#: the defaults of every option (:class:`EstimateOptions`)
DEFAULTS = EstimateOptions()


@dataclass(frozen=True)
class TrialJob:
    """One trial to estimate: its inputs, where its files go, and its options.

    Attributes:
        model: the model file (``.osim``, URDF made by ``cfmest convert``, or the ``.b3d`` file).
        motion: the coordinates: a ``.mot``/``.sto`` path or an in-memory
            :class:`~cfmest.osim.storage.Table` (None for a ``.b3d`` trial).
        output: the folder its files are written to.
        measured: measured loads to compare with (an ExternalLoads XML or a plain GRF file).
        name: stem of the output files (default: the motion's stem, for a ``.b3d`` the trial's).
        trial: the trial of a ``.b3d`` file (name or index; None: the first).
        options: :class:`EstimateOptions`.
        argv: the command that asked for the job (recorded in the summary; default ``sys.argv``).
    """

    model: str
    motion: Any = None
    output: str = "."
    measured: str | None = None
    name: str = ""
    trial: str | int | None = None
    options: EstimateOptions = field(default_factory=EstimateOptions)
    argv: tuple[str, ...] | None = None

    @property
    def is_b3d(self) -> bool:
        return Path(self.model).suffix.lower() == ".b3d"

    def motion_label(self) -> str:
        """The motion as warnings and the summary name it (a ``.b3d`` trial: ``FILE:TRIAL``)."""
        if self.is_b3d:
            return f"{self.model}:{self.trial}" if self.trial is not None else str(self.model)
        if isinstance(self.motion, (str, Path)):
            return str(self.motion)
        return getattr(self.motion, "path", "") or getattr(self.motion, "name", "") or "motion"

    def stem(self) -> str:
        if self.name:
            return self.name
        if self.is_b3d:
            return str(self.trial) if self.trial is not None else Path(self.model).stem
        if isinstance(self.motion, (str, Path)):
            return Path(self.motion).stem
        return ""  # an in-memory table: the run's own stem


@dataclass(frozen=True)
class JobResult:
    """A computed job, not yet written: the run, the measured loads it is compared with, the frames compared."""

    job: TrialJob
    run: Any  #: :class:`~cfmest.app.pipeline.EstimationRun`
    measured: Any = None  #: :class:`~cfmest.osim.loads.MeasuredLoads` or None
    mask: Any = None  #: (N,) frames compared with ``measured`` (None: all)


# ---------------------------------------------------------------------- options → settings
class RoleFactors(dict):
    """``--weights q0,q1,q2``: the paper's factors per energy role (``hip_flexion`` 1, ``hip_adduction``
    q0, ``knee`` q1, ``ankle`` q2), not yet coordinates; :func:`resolve_weights` maps them to a
    model's coordinates (:func:`cfmest.method.weights.factors_to_weights`). An unresolved one is
    refused by the Estimator (its names are not coordinates), never read as weights."""


def parse_weights(text: str) -> dict:
    """``name=w,name=w``, ``q0,q1,q2`` (the paper's factors), a JSON object ``{"name": w, ...}``, or a
    JSON file from ``cfmest calibrate``; every weight finite and > 0. Factors come back as a
    :class:`RoleFactors` (:func:`resolve_weights` turns them into weights for a model)."""
    import json
    import math

    from ..errors import InputError
    from ..method.weights import check_weights

    p = Path(text)
    if p.suffix == ".json":
        if not p.is_file():
            raise InputError("--weights: no such file", p)
        try:
            d = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"not valid JSON ({exc})", p) from None
        if not isinstance(d, dict) or "weights" not in d:
            raise InputError("no 'weights' entry (expected a file written by cfmest calibrate)", p)
        try:
            return check_weights(d["weights"], "'weights' entry")
        except InputError as exc:
            raise InputError(exc.message, p) from None
    if text.lstrip().startswith("{"):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"--weights: {text!r} is not a valid JSON object ({exc})") from None
        return check_weights(d, "--weights")
    if "=" in text:
        out = {}
        for item in text.split(","):
            name, _, val = item.partition("=")
            try:
                out[name.strip()] = float(val)
            except ValueError:
                raise InputError(f"--weights: {item!r} is not name=number") from None
        return check_weights(out, "--weights")
    try:
        q0, q1, q2 = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"--weights: {text!r} is neither 'q0,q1,q2', 'name=w,...', a JSON object "
                         "nor a calibration .json") from None
    for name, x in (("q0", q0), ("q1", q1), ("q2", q2)):
        if not math.isfinite(x) or x <= 0:
            raise InputError(f"--weights: factor {name} = {x:g}; factors must be finite and > 0")
    return RoleFactors(hip_flexion=1.0, hip_adduction=q0, knee=q1, ankle=q2)


def estimator_config(options: EstimateOptions, model=None):
    """The :class:`~cfmest.method.estimator.EstimatorConfig` of the options (weights resolved for
    ``model`` when given: the paper's factors become per-coordinate weights)."""
    from ..errors import InputError
    from ..method.estimator import EstimatorConfig
    from ..method.phases import ContinuityConfig
    from ..method.support import SupportConfig

    weights = parse_weights(options.weights) if options.weights else None
    try:
        config = EstimatorConfig(weights=weights, grid_points=options.grid,
                                 support=SupportConfig(flight_force=options.flight_force), mode=options.mode,
                                 continuity=ContinuityConfig(kind=options.continuity))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    return config if model is None else resolve_weights(model, config)


def resolve_weights(model, config):
    """``config`` with the paper's factors (a :class:`RoleFactors`) turned into weights of ``model``'s coordinates."""
    from ..method.weights import factors_to_weights

    f = config.weights
    if isinstance(f, RoleFactors):
        return replace(config, weights=factors_to_weights(model.coordinates, f["hip_adduction"], f["knee"], f["ankle"]))
    return config


def filter_spec(options: EstimateOptions, motion=None, label: str = ""):
    """The kinematics filter of the options for a motion table: ``cutoff`` None is
    :data:`DEFAULT_CUTOFF` unless the motion is already smooth (:mod:`cfmest.motion.smoothness`;
    then none, with a warning naming ``label``), 0 is none."""
    import warnings

    from ..motion.kinematics import FilterSpec

    if options.cutoff is None:
        if motion is not None:
            from ..motion.smoothness import assess

            verdict = assess(motion, label or None)
            if verdict is not None and verdict.smooth:
                warnings.warn(f"{label or 'motion'}: {verdict.reason}; not low-passed again (--cutoff HZ to filter)",
                              stacklevel=2)
                return FilterSpec(None, order=options.filter_order, method=options.filter)
        return FilterSpec(DEFAULT_CUTOFF, order=options.filter_order, method=options.filter)
    cutoff = None if options.cutoff == 0 else options.cutoff
    return FilterSpec(cutoff, order=options.filter_order, method=options.filter)


def load_model(path, feet: str | None = None):
    """The model of a file (``--feet`` for an ``.osim``; a ``.b3d`` file's own model), feet required."""
    from ..errors import InputError
    from ..model.model import Model

    suffix = Path(path).suffix.lower()
    if suffix == ".b3d":
        from ..backends.b3d import model_of

        model = model_of(path, feet)
    elif feet:
        if suffix != ".osim":
            raise InputError("--feet applies to .osim models; for a URDF, convert the .osim again with --feet", path)
        model = Model.load(path, feet=feet)
    else:
        model = Model.load(path)
    model.require_feet()
    return model


def _warn_feet_source(model, options: EstimateOptions) -> None:
    import warnings

    if options.feet:
        return
    from .opencap import feet_source

    note = feet_source(model)
    if note:
        warnings.warn(f"{model.source}: {note}", stacklevel=3)


# ---------------------------------------------------------------------- the job
def compute_job(job: TrialJob, model=None, progress: bool = False) -> JobResult:
    """Read, set up and estimate one trial (module docstring, steps 1-4); nothing is written.

    Args:
        model: the job's model already loaded (:func:`load_model`; a session's or a batch worker's,
            shared by its trials), without the exoskeleton, or a function returning it (called
            after the motion is read); None: loaded here.
        progress: a progress bar on stderr (on a terminal).
    """
    from ..errors import InputError
    from .pipeline import measured_at_frames, run_estimation

    clock = _time.perf_counter
    opts = job.options
    label = job.motion_label()
    t_load = 0.0
    loads = mask = None
    b3d_state = None
    if opts.b3d_accelerations and not job.is_b3d:
        raise InputError("--b3d-accelerations applies to .b3d files", job.model)
    if opts.b3d_accelerations and opts.cutoff:
        raise InputError("--cutoff does not apply with --b3d-accelerations (the file's own accelerations are used, "
                         "unfiltered)", job.model)
    if job.is_b3d:
        if job.motion is not None:
            raise InputError("a .b3d file holds its own motion: give no motion file (choose a trial with --trial)",
                             job.model)
        if job.measured:
            raise InputError("--measured does not apply to a .b3d file (its own ground forces are compared)",
                             job.measured)
        from ..backends.b3d import read_trial

        t0 = clock()
        if model is None:
            model = load_model(job.model, opts.feet)
        elif callable(model):
            model = model()
        tr = read_trial(job.model, job.trial, model=model)
        label = f"{job.model}:{tr.name}"
        loads, mask = tr.measured_loads(), tr.assigned
        if opts.b3d_accelerations:
            b3d_state = tr.state
            table = None
        else:
            table = tr.table()
        t_read = clock() - t0
        t1 = clock()
    else:
        if job.motion is None:
            raise InputError("a motion file is needed (only a .b3d file or an OpenCap session folder holds its own "
                             "motions)", job.model)
        from ..osim.loads import read_measured_loads
        from ..osim.storage import Table, load_compiled_reader, read_storage

        if isinstance(job.motion, Table):
            table, t_read = job.motion, 0.0
        else:
            t_load = load_compiled_reader(job.motion)  # imports and compiled code before the reading is timed
            t0 = clock()
            table = read_storage(job.motion)
            t_read = clock() - t0
        if job.measured:
            loads = read_measured_loads(job.measured)
        t1 = clock()
        if model is None:
            from .pipeline import stage

            with stage("loading the model") as st:
                model = load_model(job.model, opts.feet)
                st.note = "conversion from the model cache" if getattr(model, "from_cache", False) else ""
        else:
            model = model() if callable(model) else model
            model.require_feet()
        _warn_feet_source(model, opts)
    exo = None
    if opts.allow_missing_coordinates and table is not None:
        from ..motion.motion import with_defaults

        table = with_defaults(model, table)
    if opts.exo:
        from ..model.exo import Exoskeleton

        exo = Exoskeleton(model, opts.exo)
        model = exo.model
    config = estimator_config(opts, model)
    spec = filter_spec(opts, table, label) if table is not None else filter_spec(replace(opts, cutoff=0))
    if loads is not None and not loads.grf and table is not None:  # bodies, columns, time range before the long part
        measured_at_frames(model, loads, table.time)
    t_setup = clock() - t1
    motion = b3d_state if b3d_state is not None else table
    run = run_estimation(model, motion, config, spec, progress=progress, ground_height=opts.ground_height,
                         motion_path=label)
    tm = run.timings
    run = replace(run, timings=replace(tm, reading_s=tm.reading_s + t_read, setup_s=t_setup,
                                       startup_s=tm.startup_s + t_load,
                                       model_cached=bool(getattr(model, "from_cache", False))))
    if exo is not None:  # the device joints' torques with the estimated loads, exo_<joint>_moment in _id.sto
        run = replace(run, device_moments=exo.device_moments(run.state, run.estimate))
    stem = job.stem()
    record = job_record(job, label)
    if job.is_b3d:
        record["b3d"] = {"trial": tr.name, "frames_dropped": list(tr.dropped),
                         "frames_unassigned": int((~tr.assigned).sum()),
                         "kinematics": "the file's own velocities and accelerations" if opts.b3d_accelerations
                         else "the file's coordinates, filtered and differentiated"}
    run = replace(run, name=stem or run.name, job=record)
    return JobResult(job, run, loads, mask)


def write_job(result: JobResult) -> list[Path]:
    """Write every output of a computed job into its output folder (all or nothing); the paths written."""
    from .outputs import write_outputs

    return write_outputs(result.run, result.job.output, measured=result.measured, plots=result.job.options.plots,
                         mask=result.mask)


def job_record(job: TrialJob, label: str = "") -> dict:
    """What the summary records of a job: options, inputs, cfmest version, command and time (ISO 8601 UTC)."""
    from datetime import UTC, datetime

    from .. import __version__

    motion = job.motion if isinstance(job.motion, (str, Path)) or job.motion is None else label
    return {"cfmest": __version__,
            "command": list(job.argv if job.argv is not None else sys.argv),
            "time_utc": datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
            "model": str(job.model), "motion": None if motion is None else str(motion),
            "trial": job.trial, "measured": job.measured, "options": job.options.to_dict()}


# ---------------------------------------------------------------------- jobs of a session folder, a .b3d file
def session_jobs(folder, output, options: EstimateOptions = DEFAULTS, trial: str | None = None,
                 measured: str | None = None, argv=None) -> tuple[Any, list[TrialJob]]:
    """The jobs of an OpenCap session folder (:mod:`cfmest.app.opencap`): ``(session, jobs)``, one job
    per trial (or the one named) with the session's model, each writing into ``output/<trial>/``."""
    from ..errors import InputError
    from .opencap import read_session

    session = read_session(folder)
    trials = (session.trial(trial),) if trial else session.trials
    if measured and len(trials) > 1:
        raise InputError(f"--measured compares one trial: choose it with --trial (trials: "
                         f"{', '.join(t.name for t in trials)})", measured)
    out = Path(output)
    return session, [TrialJob(str(session.model), str(t.motion), str(out / t.name), measured, t.name, None, options,
                              argv) for t in trials]


def b3d_jobs(path, output, options: EstimateOptions = DEFAULTS, trial: str | None = None,
             argv=None) -> list[TrialJob]:
    """The jobs of an AddBiomechanics ``.b3d`` file (:mod:`cfmest.backends.b3d`): one per trial (or the
    one named), each writing into ``output/<trial>/`` with the stem ``<trial>``, compared with the file's
    own ground forces."""
    from ..backends.b3d import trial_names

    names = trial_names(path)
    if trial is not None:
        from ..errors import InputError

        if trial not in names:
            raise InputError(f"no trial {trial!r} (trials: {', '.join(names)})", path)
        names = (trial,)
    out = Path(output)
    return [TrialJob(str(path), None, str(out / n), None, n, n, options, argv) for n in names]
