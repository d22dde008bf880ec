"""The end-to-end job behind ``cfmest estimate`` and ``cfmest demo``: files in, estimates and reports out.

:func:`run_estimation` (model + motion → :class:`EstimationRun`, by the batched path with
progress), :func:`measured_at_frames` and :func:`compare` (against measured loads,
:mod:`cfmest.app.metrics`); the outputs are written by :mod:`cfmest.app.outputs`.
"""
from __future__ import annotations

import sys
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

SIDES = ("left", "right")
#: m; the automatic ground is refused beyond this offset from the model's (a unit or axis error)
MAX_GROUND_OFFSET = 3.0
SHORT = {"left": "l", "right": "r"}


@dataclass(frozen=True)
class EstimationRun:
    """One estimation: inputs, settings, the model state and the estimate."""

    model: Model
    motion_path: str
    state: MotionState
    estimate: Estimate
    config: EstimatorConfig
    spec: FilterSpec
    timings: dict = field(default_factory=dict)
    flags: FrameFlags | None = None  #: plausibility flags per frame (:mod:`cfmest.method.flags`)
    ground: dict = field(default_factory=dict)  #: how the ground height was chosen
    name: str = ""  #: stem of the output files (default: the motion's); ``cfmest split`` uses ``<stem>_split``
    weights: dict = field(default_factory=dict)  #: the energy's weights used (``{coordinate: weight}``)
    #: torque about each device joint of an exoskeleton with the estimated loads, ``{joint: (N,)}`` (``--exo``)
    device_moments: dict = field(default_factory=dict)

    @property
    def stem(self) -> str:
        return self.name or Path(self.motion_path).stem


class Progress:
    """A one-line progress bar on stderr, shown only for runs longer than a second and only on a
    terminal (so that logs and pipes see nothing but warnings and errors). Call it as
    ``progress(done, total)``, as :meth:`~cfmest.method.estimator.Estimator.estimate` does."""

    def __init__(self, enabled: bool, what: str = "frames"):
        try:
            tty = sys.stderr.isatty()
        except (AttributeError, ValueError):
            tty = False
        self.enabled, self.what = enabled and tty, what
        self.t0 = _time.perf_counter()
        self.last = 0.0
        self.shown = False
        self.total = 0

    def __call__(self, done: int, total: int):
        self.total = total
        if not self.enabled:
            return
        now = _time.perf_counter() - self.t0
        if now > 1.0 and now - self.last > 0.2:
            self.last, self.shown = now, True
            n = int(30 * done / max(total, 1))
            print(f"\r[{'#' * n}{'.' * (30 - n)}] {done}/{total} {self.what}", end="", file=sys.stderr, flush=True)

    def close(self):
        if self.shown:
            print(f"\r[{'#' * 30}] {self.total}/{self.total} {self.what}", file=sys.stderr)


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
                   ground_height: float | None = None) -> EstimationRun:
    """Kinematics → estimate over every frame of a motion (a file or a :class:`Table`), with the
    plausibility flags, by the batched path (:meth:`~cfmest.method.estimator.Estimator.estimate`).

    Args:
        ground_height: height of the ground plane along the model's up axis (m). ``None``:
            the model's own (0 unless set), unless the feet never come within
            ``max_contact_height`` of it — then the lowest point the soles reach over the
            motion, with a warning (:func:`choose_ground`), and the motion is estimated again.

    Returns:
        The run; its ``timings`` (s): ``reading_s`` (reading and checking the motion), ``startup_s`` (the estimator built, compiled
        code loaded and imports done, once per process; of which ``compile_s`` the kernel compiled
        or loaded from its disk cache), ``filtering_s`` (kinematics and their checks),
        ``estimation_s``, ``flags_s``, and ``frames_per_s`` (frames / estimation_s).

    Warns:
        One line when frames are flagged (:meth:`cfmest.app.flags.FrameFlags.summary_line`).
    """
    import warnings

    from .plausibility import check_model_mass, check_motion_state, check_motion_table

    clock = _time.perf_counter
    t0 = clock()
    check_model_mass(model)
    if isinstance(motion, Table):  # an in-memory table: its file, else its name
        motion_path = motion.path or (motion.name.strip().replace("/", "_") or "motion")
    else:
        motion_path = str(motion)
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
    compile_s = est.warm_up()  # compiled code and imports: once per process, not per frame
    kinematics_warm_up()
    t_start = clock()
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
    timings = {"reading_s": t_read - t0, "startup_s": t_start - t_read, "compile_s": compile_s,
               "filtering_s": t_est - t_start,
               "estimation_s": estimation_s, "flags_s": flags_s,
               "frames_per_s": len(state) / max(estimation_s, 1e-12)}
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
    """Measured force and CoP per foot at the frame times (``spec``: "matched" filter, else "raw").

    ``loads`` is a :class:`~cfmest.osim.loads.MeasuredLoads` (read once by
    :func:`~cfmest.osim.loads.read_measured_loads`; a path is read here): an ExternalLoads
    document (several ExternalForces on one foot are summed, :func:`cfmest.osim.grf.combine`) or a
    plain GRF ``.mot``/``.sto``, whose plates are assigned to the feet stance by stance
    (:mod:`cfmest.osim.grf`; needs ``q``, the configurations at ``times``, and warns with the
    assignment).

    Returns:
        ``(force, cop)``: dicts ``side → (N, 3)``.
    """
    import warnings

    from ..osim.grf import assign_plates, combine
    from .metrics import interpolate_measured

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
            F[name] = interpolate_measured(w.time, w.force, times, filt) if filt else raw_f[name]
        except InputError as exc:
            if exc.path is not None:
                raise
            what = "plate" if grf else "ExternalForce"
            raise InputError(f"{what} {name!r}: {exc.message}", loads_xml) from None
    up = np.asarray(model.up, float)
    parts: dict[str, list] = {s: [] for s in SIDES}
    if grf:
        if q is None:
            raise InputError("a plain GRF file needs the motion's kinematics to assign its plates to the feet "
                             "(pass q)", loads_xml)
        from ..method.support import ground_basis
        from ..app.flags import sole_points
        from ..method.contact import foot_placements

        B = np.stack(ground_basis(up))
        soles2 = sole_points(model, foot_placements(model, q)) @ B.T
        owner, lines = assign_plates(list(wrenches), raw_f, {k: v @ B.T for k, v in raw_p.items()}, times, soles2,
                                     up, loads_xml)
        warnings.warn(f"{loads_xml}: plates assigned to the foot under their centre of pressure: "
                      + ("; ".join(lines) or "no plate is ever loaded"), stacklevel=1)
        for name in wrenches:
            for k, side in enumerate(SIDES):
                on = (owner[name] == k)[:, None]
                parts[side].append((np.where(on, F[name], 0.0), np.where(on, raw_p[name], np.nan)))
    else:
        for name, w in wrenches.items():
            side = bodies.get(w.body) or side_of(w.body)
            if side not in SIDES:
                raise InputError(f"measured load on body {w.body!r}, which is neither foot of the model "
                                 f"({', '.join(bodies)})", loads_xml)
            parts[side].append((F[name], raw_p[name]))
        missing = [s for s in SIDES if not parts[s]]
        if missing:
            raise InputError(f"no measured load for the {' and '.join(missing)} foot", loads_xml)
    force, cop = {}, {}
    for side in SIDES:
        force[side], cop[side] = combine([f for f, _ in parts[side]], [p for _, p in parts[side]], up)
    return force, cop


def compare(run: EstimationRun, loads, comparison: str = "raw", mask=None, measured=None):
    """Validation report of a run against measured loads (METHOD.md evaluation conventions).

    Args:
        loads: a :class:`~cfmest.osim.loads.MeasuredLoads` (or its path).
        measured: ``measured_at_frames(...)`` for this comparison when already computed.
    """
    from .metrics import validation_report

    spec = run.spec if comparison == "matched" else None
    mf, mc = measured if measured is not None else measured_at_frames(run.model, loads, run.state.time, spec,
                                                                      q=run.state.q)
    e = run.estimate
    ef = {s: e.foot(s)[0] for s in SIDES}
    ec = {s: e.foot(s)[1] for s in SIDES}
    return validation_report(ef, ec, mf, mc, run.model.total_mass, mask=mask, comparison=comparison)
