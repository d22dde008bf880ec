"""The estimation of one motion: model + motion in, estimate, flags and stage times out.

:func:`run_estimation` (model + motion → :class:`EstimationRun`, by the batched path with
progress, timed stage by stage in :class:`StageTimes`), :func:`measured_at_frames` and
:func:`compare` (against measured loads, :mod:`cfmest.app.metrics`). The trial job around it
(reading, model, exoskeleton, outputs) is :mod:`cfmest.app.job`; the outputs are written by
:mod:`cfmest.app.outputs`.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..method.estimator import Estimate, Estimator, EstimatorConfig
from ..model.feet import side_of
from ..model.model import Model
from ..motion.kinematics import DEFAULT_FILTER, FilterSpec, lowpass
from ..motion.kinematics import warm_up as kinematics_warm_up
from ..motion.motion import MotionState, motion_kinematics
from ..osim.loads import read_measured_loads
from ..osim.storage import Table
from .flags import FrameFlags
from .inverse_dynamics import check_load_bodies
from .progress import Progress, stage  # noqa: F401  (Progress: the counted stages' bar, used by the commands)

SIDES = ("left", "right")
#: m; the automatic ground is refused beyond this offset from the model's (a unit or axis error)
MAX_GROUND_OFFSET = 3.0
SHORT = {"left": "l", "right": "r"}


@dataclass(frozen=True)
class StageTimes:
    """Seconds spent in each stage of one trial (``timings`` in ``<stem>_summary.json``).

    Per run: ``reading_s`` (reading and checking the motion), ``setup_s`` (the model loaded or
    converted, the exoskeleton merged, the measured loads read and checked), ``filtering_s``
    (kinematics and their checks), ``estimation_s``, ``flags_s``, ``writing_s`` (formatting the
    outputs; the files follow at once), ``figures_s`` (the figures drawn and encoded as PNG, imports
    included). Once per process: ``startup_s`` (the estimator built, compiled code loaded and imports
    done), of which ``compile_s`` the kernel compiled or loaded from its disk cache; ``model_cached``:
    the ``.osim``'s conversion came from the model cache (:mod:`cfmest.model.cache`; part of
    ``setup_s``). ``frames_per_s`` is frames / ``estimation_s``.
    """

    reading_s: float = 0.0
    setup_s: float = 0.0
    startup_s: float = 0.0
    compile_s: float = 0.0
    filtering_s: float = 0.0
    estimation_s: float = 0.0
    flags_s: float = 0.0
    writing_s: float = 0.0
    figures_s: float = 0.0
    frames_per_s: float = 0.0
    model_cached: bool = False

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


@dataclass(frozen=True)
class EstimationRun:
    """One estimation: inputs, settings, the model state and the estimate."""

    model: Model
    motion_path: str
    state: MotionState
    estimate: Estimate
    config: EstimatorConfig
    spec: FilterSpec
    timings: StageTimes = field(default_factory=StageTimes)
    flags: FrameFlags | None = None  #: plausibility flags per frame (:mod:`cfmest.method.flags`)
    ground: dict = field(default_factory=dict)  #: how the ground height was chosen
    name: str = ""  #: stem of the output files (default: the motion's); ``cfmest split`` uses ``<stem>_split``
    weights: dict = field(default_factory=dict)  #: the energy's weights used (``{coordinate: weight}``)
    #: torque about each device joint of an exoskeleton with the estimated loads, ``{joint: (N,)}`` (``--exo``)
    device_moments: dict = field(default_factory=dict)
    #: the trial job that made the run (:func:`cfmest.app.job.job_record`: options, inputs, version, command, time)
    job: dict = field(default_factory=dict)

    @property
    def stem(self) -> str:
        return self.name or Path(self.motion_path).stem


def _estimate(est: Estimator, state, bar, motion_path: str) -> Estimate:
    """``est.estimate(state)`` with the estimator's warnings naming the motion."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        estimate = est.estimate(state, progress=bar)
    for w in caught:
        warnings.warn(f"{motion_path}: {w.message}" if motion_path else str(w.message), w.category, stacklevel=3)
    return estimate


def run_estimation(model: Model, motion, config: EstimatorConfig | None = None,
                   spec: FilterSpec = DEFAULT_FILTER, progress: bool = False,
                   ground_height: float | None = None, motion_path: str | None = None) -> EstimationRun:
    """Kinematics → estimate over every frame of a motion (a file, a :class:`Table`, or a
    :class:`~cfmest.motion.motion.MotionState` whose derivatives are used as they are), with the
    plausibility flags, by the batched path (:meth:`~cfmest.method.estimator.Estimator.estimate`).

    Args:
        ground_height: height of the ground plane along the model's up axis (m). ``None``:
            the model's own (0 unless set), unless the feet never come within
            ``max_contact_height`` of it — then the lowest point the soles reach over the
            motion, with a warning (:func:`choose_ground`), and the motion is estimated again.
        motion_path: how warnings and the summary name the motion (default: its file, else its name).

    Returns:
        The run; its ``timings`` (:class:`StageTimes`) fill every stage but ``setup_s`` and
        ``writing_s`` (the trial job's, :mod:`cfmest.app.job`).

    Warns:
        One line when frames are flagged (:meth:`cfmest.app.flags.FrameFlags.summary_line`).
    """
    import warnings

    from .plausibility import check_motion_state, check_motion_table

    clock = _time.perf_counter
    t0 = clock()  # the model's mass is checked by the Estimator (once)
    given = motion if isinstance(motion, MotionState) else None
    if motion_path is not None:
        pass
    elif isinstance(motion, Table):  # an in-memory table: its file, else its name
        motion_path = motion.path or (motion.name.strip().replace("/", "_") or "motion")
    elif given is not None:
        motion_path = "motion"
    else:
        motion_path = str(motion)
    if given is None:
        table = motion if isinstance(motion, Table) else _read(motion)
        check_motion_table(model, table)
    t_read = clock()
    if ground_height is not None:
        if not np.isfinite(ground_height) or abs(ground_height) > 100:
            raise InputError(f"ground height {ground_height!r} m is not a finite height within 100 m")
        model = _with_ground(model, float(ground_height))
    try:
        est = Estimator(model, config)
    except InputError as exc:  # e.g. energy coordinates not found: name the model
        if exc.path is not None:
            raise
        raise type(exc)(exc.message, model.source or None, exc.line) from None
    with stage("loading the compiled kernel"):  # compiled code and imports: once per process, not per frame
        compile_s = est.warm_up()
        kinematics_warm_up()
    t_start = clock()
    if given is not None:
        state = given
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            state = motion_kinematics(model, table, spec)
    check_motion_state(model, state, motion_path)
    t_est = clock()
    bar = Progress(progress)
    estimate = _estimate(est, state, bar, motion_path)
    t_flags = clock()
    ground = {"height_m": model.ground_height, "chosen": "given" if ground_height is not None else "model"}
    flags = estimate.flags  # cfmest.method.flags: the estimator's model and support thresholds
    t_done = clock()
    estimation_s, flags_s = t_flags - t_est, t_done - t_flags
    if ground_height is None:
        h, why = choose_ground(model, flags, est.config.support.max_contact_height)
        if why:
            warnings.warn(f"{motion_path}: {why}", stacklevel=2)
            model = _with_ground(model, h)
            est = Estimator(model, config)  # the ground is in the kernel's settings
            t1 = clock()
            estimate = _estimate(est, state, bar, motion_path)
            t2 = clock()
            flags = estimate.flags  # cfmest.method.flags: the estimator's model and support thresholds
            estimation_s, flags_s = estimation_s + (t2 - t1), flags_s + (clock() - t2)
            ground = {"height_m": h, "chosen": "automatic", "reason": why}
    bar.close()
    line = flags.summary_line()
    if line:
        warnings.warn(f"{motion_path}: {line}", stacklevel=2)
    timings = StageTimes(reading_s=t_read - t0, startup_s=t_start - t_read, compile_s=compile_s,
                         filtering_s=t_est - t_start, estimation_s=estimation_s, flags_s=flags_s,
                         frames_per_s=len(state) / max(estimation_s, 1e-12))
    return EstimationRun(model, motion_path, state, estimate, est.config, spec, timings, flags, ground,
                         weights=dict(est.weights))


def _read(path) -> Table:
    from ..osim.storage import read_storage

    return read_storage(path)


def _with_ground(model: Model, height: float) -> Model:
    """The same model with its ground plane at ``height`` (m along its up axis)."""
    import copy

    out = copy.copy(model)
    out.ground_height = float(height)
    out.data = out.model.createData()
    return out


def choose_ground(model: Model, flags: FrameFlags, contact_height: float) -> tuple[float, str]:
    """The automatic ground height: ``(height, reason)``, reason "" when the model's stays.

    The model's ground plane stays unless it is clearly wrong: over the whole motion the
    lowest sole point never comes within ``contact_height`` of it (it floats: a lab whose
    origin is not on the floor, a trial on a raised platform) or goes that far below it (the
    feet sink through it). Then the ground is put at the lowest height any sole point
    reaches over the motion: a movement on the ground touches it at least once.
    """
    low = np.nanmin(flags.sole_height, axis=1) if len(flags) else np.array([])
    low = low[np.isfinite(low)]
    if not len(low):
        return model.ground_height, ""
    lowest = float(low.min())
    if -contact_height <= lowest <= contact_height:
        return model.ground_height, ""
    h = model.ground_height + lowest
    where = "above" if lowest > 0 else "below"
    if abs(lowest) > MAX_GROUND_OFFSET:
        raise InputError(f"the feet stay {abs(lowest):.4g} m {where} the ground plane at height {model.ground_height:g} m "
                         f"over the whole motion (more than {MAX_GROUND_OFFSET:g} m: translations in millimetres? "
                         "a wrong up axis?); give --ground-height if the ground really is there", model.source or None)
    return h, (f"the feet never come within {contact_height:g} m of the ground plane at height "
               f"{model.ground_height:g} m (their lowest sole point is {abs(lowest):.3f} m {where} it); "
               f"using the ground at {h:.3f} m, the lowest point the soles reach (--ground-height sets it)")


# ---------------------------------------------------------------------- measured loads
def measured_at_frames(model: Model, loads, times: np.ndarray, spec: FilterSpec | None = None, q=None):
    """Measured force and CoP per foot at the frame times (``spec``: "matched" filter, else "raw"):
    one of the two pairs of :func:`measured_raw_and_matched`."""
    raw, matched = measured_raw_and_matched(model, loads, times, spec, q)
    return raw if spec is None or not spec.enabled else matched


def measured_raw_and_matched(model: Model, loads, times: np.ndarray, spec: FilterSpec | None = None, q=None):
    """Measured force and CoP per foot at the frame times, "raw" and "matched" (``spec``, the
    kinematics' filter; without one, the matched pair is the raw one), from one interpolation of
    the measured record.

    ``loads`` is a :class:`~cfmest.osim.loads.MeasuredLoads` (read once by
    :func:`~cfmest.osim.loads.read_measured_loads`; a path is read here): an ExternalLoads
    document (several ExternalForces on one foot are summed, :func:`cfmest.osim.grf.combine`) or a
    plain GRF ``.mot``/``.sto``, whose plates are assigned to the feet stance by stance
    (:func:`cfmest.app.plate_fit.assign_plates`; needs ``q``, the configurations at ``times``, and warns
    with the assignment).

    The loads are checked against the motion (:mod:`cfmest.app.plate_fit`): forces not mostly upward
    are refused; with ``q``, so is a systematic misfit of the centres of pressure to the feet (left and
    right swapped, millimetres, loads of another motion), and frames where a load does not fit its foot
    are NaN for that foot (left out of the comparison), named in one warning.

    Returns:
        ``((force, cop), (force, cop))``, raw then matched: dicts ``side → (N, 3)``; the matched CoP
        of several loads on one foot is weighted by the matched forces.
    """
    import warnings

    from ..osim.grf import combine
    from .metrics import interpolate_measured
    from .plate_fit import check_loads

    loads = read_measured_loads(loads)
    loads_xml, grf, wrenches = loads.path, loads.grf, loads.wrenches
    if not grf:
        check_load_bodies(model, loads)
    bodies = {model.feet[s].geometry.body: s for s in SIDES}
    filt = None
    if spec is not None and spec.enabled:
        def filt(t, Y):
            return lowpass(t, Y, spec)
    raw_f, raw_p, F = {}, {}, {}
    for name, w in wrenches.items():
        try:
            raw_f[name] = interpolate_measured(w.time, w.force, times)
            raw_p[name] = interpolate_measured(w.time, w.point, times)
            F[name] = interpolate_measured(w.time, w.force, times, filt) if filt is not None else raw_f[name]
        except InputError as exc:
            if exc.path is not None:
                raise
            what = "plate" if grf else "ExternalForce"
            raise InputError(f"{what} {name!r}: {exc.message}", loads_xml) from None
    up = np.asarray(model.up, float)
    parts: dict[str, list] = {s: [] for s in SIDES}
    if grf and q is None:
        raise InputError("a plain GRF file needs the motion's kinematics to assign its plates to the feet "
                         "(pass q)", loads_xml)
    fit = check_loads(model, loads, times, q, raw_f, raw_p)
    if grf:
        lines = []
        for name, plate in fit.plates.items():
            for a, b in _runs(plate.side):
                lines.append(f"{name} {times[a]:.3f}-{times[b - 1]:.3f} s -> {SIDES[int(plate.side[a])]}")
        warnings.warn(f"{loads_xml}: plates assigned to the foot under their centre of pressure: "
                      + ("; ".join(lines) or "no plate is ever loaded"), stacklevel=1)
        for name in wrenches:
            side_k = fit.plates[name].side if name in fit.plates else np.full(len(times), -1)
            for k, side in enumerate(SIDES):
                on = (side_k == k)[:, None]
                parts[side].append((np.where(on, raw_f[name], 0.0), np.where(on, F[name], 0.0),
                                    np.where(on, raw_p[name], np.nan)))
    else:
        for name, w in wrenches.items():
            foot = bodies.get(w.body) or side_of(w.body)
            if foot not in SIDES:
                raise InputError(f"measured load on body {w.body!r}, which is neither foot of the model "
                                 f"({', '.join(bodies)})", loads_xml)
            parts[foot].append((raw_f[name], F[name], raw_p[name]))
        missing = [s for s in SIDES if not parts[s]]
        if missing:
            raise InputError(f"no measured load for the {' and '.join(missing)} foot", loads_xml)
    raw: tuple[dict, dict] = ({}, {})
    matched: tuple[dict, dict] = ({}, {})
    for k, side in enumerate(SIDES):
        out = fit.excluded[:, k][:, None]
        points = [p for _, _, p in parts[side]]
        f, c = combine([f for f, _, _ in parts[side]], points, up)
        raw[0][side], raw[1][side] = np.where(out, np.nan, f), np.where(out, np.nan, c)
        if filt is not None:
            f, c = combine([f for _, f, _ in parts[side]], points, up)
            matched[0][side], matched[1][side] = np.where(out, np.nan, f), np.where(out, np.nan, c)
    return raw, (matched if filt is not None else raw)


def _runs(side: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop)]`` of the runs of one non-negative value in ``side`` (stop exclusive)."""
    out, i, n = [], 0, len(side)
    while i < n:
        j = i + 1
        while j < n and side[j] == side[i]:
            j += 1
        if side[i] >= 0:
            out.append((i, j))
        i = j
    return out


#: :func:`compare`'s ``residual`` when not given: computed from the loads
_COMPUTE = object()


def compare(run: EstimationRun, loads, comparison: str = "raw", mask=None, measured=None, residual=_COMPUTE):
    """Validation report of a run against measured loads (METHOD.md evaluation conventions).

    Args:
        loads: a :class:`~cfmest.osim.loads.MeasuredLoads` (or its path).
        measured: ``measured_at_frames(...)`` for this comparison when already computed.
        residual: the loads' root residual when already computed (the same for "raw" and "matched").

    The report carries the root residual of the measured loads on the run's kinematics
    (:func:`cfmest.app.inverse_dynamics.measured_residual`), as given (misfitting frames included).
    """
    from dataclasses import replace

    from .inverse_dynamics import measured_residual
    from .metrics import validation_report

    spec = run.spec if comparison == "matched" else None
    mf, mc = measured if measured is not None else measured_at_frames(run.model, loads, run.state.time, spec,
                                                                      q=run.state.q)
    e = run.estimate
    ef = {s: e.foot(s)[0] for s in SIDES}
    ec = {s: e.foot(s)[1] for s in SIDES}
    report = validation_report(ef, ec, mf, mc, run.model.total_mass, mask=mask, comparison=comparison)
    if residual is _COMPUTE:
        residual = measured_residual(run.model, run.state, loads)
    return replace(report, residual=residual)
