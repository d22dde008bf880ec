"""The end-to-end job behind ``cfmest estimate`` and ``cfmest demo``: files in, estimates and reports out.

:func:`run_estimation` (model + motion → :class:`EstimationRun`), :func:`compare`
(against measured loads, :mod:`cfmest.app.metrics`), and :func:`write_outputs`, which
writes everything at once after all of it has been computed, each file
atomically, so a failure leaves no partial output.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import time as _time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..method.estimator import Estimate, Estimator, EstimatorConfig
from ..method.support import Support
from ..model.feet import side_of
from ..model.model import Model
from ..motion.kinematics import DEFAULT_FILTER, FilterSpec, lowpass
from ..motion.kinematics import warm_up as kinematics_warm_up
from ..motion.motion import MotionState, motion_kinematics
from ..osim.loads import ExternalForce, ExternalLoads, format_external_loads, read_measured_loads
from ..osim.storage import Table, atomic_write_text, format_storage, prepare_output_folder
from .flags import FrameFlags, frame_flags
from .inverse_dynamics import check_load_bodies, generalized_force_table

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
    flags: FrameFlags | None = None  #: plausibility flags per frame (:mod:`cfmest.app.flags`)
    ground: dict = field(default_factory=dict)  #: how the ground height was chosen
    name: str = ""  #: stem of the output files (default: the motion's); ``cfmest split`` uses ``<stem>_split``
    weights: dict = field(default_factory=dict)  #: the energy's weights used (``{coordinate: weight}``)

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
    estimate = est.estimate(state, progress=bar)
    t_flags = clock()
    ground = {"height_m": model.ground_height, "chosen": "given" if ground_height is not None else "model"}
    flags = frame_flags(model, estimate, est.config.support)
    t_done = clock()
    estimation_s, flags_s = t_flags - t_est, t_done - t_flags
    if ground_height is None:
        h, why = choose_ground(model, flags, est.config.support.max_contact_height)
        if why:
            warnings.warn(f"{motion_path}: {why}", stacklevel=2)
            model = _with_ground(model, h)
            est = Estimator(model, config)  # the ground is in the kernel's settings
            t1 = clock()
            estimate = est.estimate(state, progress=bar)
            t2 = clock()
            flags = frame_flags(model, estimate, est.config.support)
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
    raw_f, raw_p, F, P = {}, {}, {}, {}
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
        from ..app.flags import foot_placements, sole_points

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


# ---------------------------------------------------------------------- output tables
def cfm_table(run: EstimationRun) -> Table:
    """The estimate as an OpenSim motion of ground reaction forces (``ground_force_{r,l}_v*`` ...).

    A foot in the air has zero force and torque and its CoP held at its last value
    (before its first contact: its first value).
    """
    e = run.estimate
    cols, data = [], []
    for side in ("right", "left"):
        s = SHORT[side]
        f, p, t = e.foot(side)
        p = _hold(p)
        for name, arr in ((f"ground_force_{s}_v", f), (f"ground_force_{s}_p", p), (f"ground_torque_{s}_", t)):
            for k, ax in enumerate("xyz"):
                cols.append(f"{name}{ax}")
                data.append(arr[:, k])
    return Table(time=e.time, columns=tuple(cols), data=np.stack(data, 1), name=f"{run.stem}_cfm", in_degrees=False)


def _hold(p: np.ndarray) -> np.ndarray:
    """Fill NaN rows with the last finite row (leading NaNs with the first finite one, else 0)."""
    p = p.copy()
    ok = np.all(np.isfinite(p), axis=1)
    if not ok.any():
        return np.zeros_like(p)
    idx = np.where(ok, np.arange(len(p)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(ok))
    idx[: first] = first
    return p[idx]


def external_loads(run: EstimationRun, datafile: str) -> ExternalLoads:
    """ExternalLoads applying the ``_cfm.mot`` columns to the model's foot bodies (ground frame)."""
    forces = tuple(
        ExternalForce(name=f"cfm_{side}", applied_to_body=run.model.feet[side].geometry.body,
                      force_identifier=f"ground_force_{SHORT[side]}_v", point_identifier=f"ground_force_{SHORT[side]}_p",
                      torque_identifier=f"ground_torque_{SHORT[side]}_")
        for side in ("right", "left"))
    return ExternalLoads(forces=forces, datafile=datafile, name=f"{run.stem}_cfm")


def id_table(run: EstimationRun) -> Table:
    """Joint moments with the estimated loads, OpenSim's column names."""
    e = run.estimate
    return generalized_force_table(run.model, e.time, e.joint_moments,
                                   "Inverse Dynamics Generalized Forces (cfmest estimated loads)")


def states_csv(run: EstimationRun) -> str:
    """Per frame: time, support state, ``a``, ``k``, ``E``, the residual moment, projected, flags
    (an empty cell where a value is not defined)."""
    from ..osim.floats import format_rows

    e = run.estimate
    n = len(e)
    labels = run.flags.labels() if run.flags is not None else [""] * n
    state_names = {int(s): s.label for s in Support}
    if n:
        times = format_rows(np.asarray(e.time, float)[:, None]).split("\n")
        values = format_rows(np.column_stack([e.a, e.k, e.energy, e.residual]), ",", blank_nan=True).split("\n")
    lines = ["time,state,a,k,energy,residual_x,residual_y,residual_z,projected,flags"]
    lines += [f"{times[i]},{state_names[int(e.state[i])]},{values[i]},{int(e.projected[i])},{labels[i]}"
              for i in range(n)]
    return "\n".join(lines) + "\n"


def summary(run: EstimationRun, report=None, report_matched=None) -> dict:
    e = run.estimate
    counts = {Support(s).label: int((e.state == s).sum()) for s in Support}
    cfg = asdict(run.config)
    cfg["weights"] = dict(run.weights or run.config.weights or {})
    out = {
        "model": {"name": run.model.name, "source": run.model.source, "mass_kg": run.model.total_mass,
                  "feet": {s: run.model.feet[s].geometry.body for s in SIDES}},
        "motion": run.motion_path,
        "frames": len(e),
        "time_range_s": [float(e.time[0]), float(e.time[-1])] if len(e) else None,
        "filter": asdict(run.spec),
        "estimator": cfg,
        "support_frames": counts,
        "projected_frames": int(e.projected.sum()),
        "flags": run.flags.counts() if run.flags is not None else {},
        "ground": run.ground,
        "timings": run.timings,
    }
    if report is not None:
        out["validation_raw"] = report.to_dict()
    if report_matched is not None:
        out["validation_matched"] = report_matched.to_dict()
    return out


def write_all(outdir, writers: dict, figures: dict | None = None) -> list[Path]:
    """Write several files into ``outdir`` all or nothing.

    Each ``writers[name](path)`` writes one file; each ``figures[name]`` is a matplotlib
    figure (saved, then closed). Everything is written into a hidden staging folder
    inside ``outdir`` and then renamed into place, so a failure before the renames
    leaves ``outdir`` as it was (and removes it when this call created it); the
    figures are closed in any case.

    Raises:
        InputError: When ``outdir`` or a file cannot be written.
    """
    import shutil
    import tempfile

    figures = dict(figures or {})
    staging = None
    created = False
    names: list[str] = []
    try:
        outdir, created = prepare_output_folder(outdir)
        try:
            staging = Path(tempfile.mkdtemp(prefix=".cfmest-", suffix=".partial", dir=outdir))
        except OSError as exc:
            raise InputError(f"cannot write in the output folder: {exc.strerror or exc}", outdir) from None
        for name, write in writers.items():
            try:
                write(staging / name)
            except OSError as exc:
                raise InputError(f"cannot write file: {exc.strerror or exc}", outdir / name) from None
            except InputError as exc:  # name the destination, not the staging file
                if exc.path is not None and exc.path.startswith(str(staging)):
                    raise InputError(exc.message, outdir / name, exc.line) from None
                raise
            names.append(name)
        if figures:
            from ..app.plots import save_figure

            for name in list(figures):
                try:
                    save_figure(figures.pop(name), staging / name)
                except OSError as exc:
                    raise InputError(f"cannot write file: {exc.strerror or exc}", outdir / name) from None
                names.append(name)
        for name in names:
            try:
                (staging / name).replace(outdir / name)
            except OSError as exc:
                raise InputError(f"cannot write file: {exc.strerror or exc}", outdir / name) from None
    except BaseException:
        if figures:
            from ..app.plots import pyplot

            for fig in figures.values():
                pyplot().close(fig)
        if created:
            shutil.rmtree(outdir, ignore_errors=True)
        raise
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    return [Path(outdir) / name for name in names]


def write_outputs(run: EstimationRun, outdir, measured=None, plots: bool = True) -> list[Path]:
    """Write every output of ``cfmest estimate`` (see the CLI help); returns the paths written.

    All of it is computed and formatted first (the time it takes is ``timings["writing_s"]`` in
    the summary), then written all or nothing (:func:`write_all`). ``measured``: a
    :class:`~cfmest.osim.loads.MeasuredLoads` (or its path) to compare with.
    """
    t0 = _time.perf_counter()
    stem = run.stem
    report = report_m = None
    meas = None
    if measured is not None:
        measured = read_measured_loads(measured)
        raw = measured_at_frames(run.model, measured, run.state.time, q=run.state.q)
        report = compare(run, measured, "raw", measured=raw)
        report_m = compare(run, measured, "matched")
        meas = raw[0]
    figs = {}
    if plots:
        from .plots import cfm_figure, energy_figure

        figs[f"{stem}_cfm.png"] = cfm_figure(run, meas)
        figs[f"{stem}_energy.png"] = energy_figure(run)
    from concurrent.futures import ThreadPoolExecutor

    jobs = {f"{stem}_cfm.mot": lambda: _storage_text(cfm_table(run), stem + "_cfm.mot"),
            f"{stem}_cfm.xml": lambda: format_external_loads(external_loads(run, f"{stem}_cfm.mot")),
            f"{stem}_states.csv": lambda: states_csv(run)}
    if run.estimate.joint_moments is not None:
        jobs[f"{stem}_id.sto"] = lambda: _storage_text(id_table(run), stem + "_id.sto")
    with ThreadPoolExecutor(max_workers=2) as pool:  # the number formatting is compiled and releases the GIL
        futures = {name: pool.submit(job) for name, job in jobs.items()}
        texts = {name: f.result() for name, f in futures.items()}
    timings = dict(run.timings, writing_s=_time.perf_counter() - t0)  # formatting; the files follow at once
    texts[f"{stem}_summary.json"] = summary_json(summary(dataclasses.replace(run, timings=timings), report,
                                                         report_m))
    writers = {name: (lambda p, text=text: atomic_write_text(p, text)) for name, text in texts.items()}
    return write_all(outdir, writers, figs)


def _storage_text(table: Table, name: str) -> str:
    """The storage text of ``table`` (non-finite values refused, naming the file)."""
    if not np.isfinite(table.data).all() or not np.isfinite(table.time).all():
        r, c = np.argwhere(~np.isfinite(np.column_stack([table.time, table.data])))[0]
        raise InputError(f"cannot write a non-finite value at row {r}, column {c}", name)
    return format_storage(table)


def summary_json(d: dict) -> str:
    """Strict JSON (RFC 8259: no NaN or Infinity tokens): non-finite numbers become ``null``."""
    return json.dumps(_finite_json(d), indent=1, default=_json_default, allow_nan=False) + "\n"


def _finite_json(o):
    if isinstance(o, dict):
        return {str(k): _finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite_json(o.tolist())
    if isinstance(o, (np.floating, np.integer)):
        o = o.item()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
