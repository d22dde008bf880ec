"""The comparison study: every distributor, kinematics-only and split mode, against force plates.

Two modes (docs/comparison.md):

``kinematics``
    the total ground wrench from the kinematics (the estimator's §1), so each
    method's error is the kinematics error plus its distribution error;
``split``
    the total ground wrench measured, by a plate under both feet or (for a
    two-plate trial) the sum of both plates (:func:`combined_wrench`),
    so the error is the distribution error alone (plus the support-state detection).

:func:`run_comparison` runs the methods in the modes and computes
:mod:`cfmest.app.metrics` reports (all frames, and double-support frames only);
:func:`write_comparison` writes ``comparison.md``, ``comparison.json`` and
overlay plots. :func:`run_split` is ``cfmest split``: one method on a measured
combined wrench, written out like ``cfmest estimate``.

The command-line subcommands ``cfmest compare`` and ``cfmest split`` (:mod:`cfmest.app.cli`) call
:func:`run_comparison` and :func:`run_split`. Measured loads are read once
(:func:`cfmest.osim.loads.read_measured_loads`) and passed on.
"""
from __future__ import annotations


import json
import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..baselines import LABELS, SIDES, Distribution, contexts_from_kinematics, contexts_from_wrench, \
    distribute, make_distributor, parse_methods
from ..errors import InputError
from ..method.estimator import Estimator, EstimatorConfig
from ..method.support import Support
from ..model.model import Model
from ..motion.kinematics import FilterSpec
from ..motion.motion import MotionState, motion_kinematics
from ..osim.loads import read_measured_loads
from .metrics import TABLE_COMPONENTS, ValidationReport, interpolate_measured, validation_report

MODES = ("kinematics", "split")
MODE_LABELS = {"kinematics": "kinematics only (total wrench from the motion)",
               "split": "split mode (measured total wrench distributed to the feet)"}
COLORS = {"ddcs": "tab:red", "linear": "tab:orange", "sta": "tab:blue", "qp": "tab:green", "minnorm": "tab:purple"}


# ---------------------------------------------------------------------- running
@dataclass(frozen=True)
class MethodResult:
    """One method in one mode.

    Attributes:
        report: metrics over all frames; report_double: over that mode's double-support frames.
        seconds: wall time of the distribution (all frames).
        solver_seconds: ProxQP's own time per double-support frame (``qp`` only), else empty.
    """

    method: str
    mode: str
    distribution: Distribution
    report: ValidationReport
    report_double: ValidationReport | None
    seconds: float
    solver_seconds: tuple = ()


@dataclass
class Comparison:
    """All methods × modes on one trial (see :func:`run_comparison`)."""

    title: str
    model: Model
    motion: str
    measured: str
    combined: str | None
    spec: FilterSpec
    state: MotionState
    methods: tuple
    modes: tuple
    results: dict = field(default_factory=dict)  #: (mode, method) → MethodResult
    measured_force: dict = field(default_factory=dict)
    measured_cop: dict = field(default_factory=dict)
    contexts_seconds: dict = field(default_factory=dict)

    @property
    def mass(self) -> float:
        return float(self.model.total_mass)

    def result(self, mode: str, method: str) -> MethodResult:
        return self.results[(mode, method)]

    def has_double(self, mode: str) -> bool:
        """Whether the mode's support states include double support (else every method agrees)."""
        return bool(np.any(self.results[(mode, self.methods[0])].distribution.state == int(Support.DOUBLE)))

    # ------------------------------------------------------------------ tables
    def table(self, mode: str, double_only: bool = False) -> str:
        """Markdown table of one mode: per method and foot, RMSE in N and (N/kg) per component,
        the pooled RMSE over the three components (N/kg), r of the vertical force, the CoP error,
        and (per method) the mean joint-torque energy over double-support frames."""
        head = ["method", "foot", *[f"{c} RMSE N (N/kg)" for c in TABLE_COMPONENTS], "pooled (N/kg)",
                "vertical r", "CoP (mm)", "E double (N²m²)"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        methods = self.methods
        if not self.has_double(mode):  # the methods differ only in double support
            methods = methods[:1]
        for method in methods:
            r = self.results[(mode, method)]
            rep = r.report_double if double_only else r.report
            if rep is None:
                continue
            ds = r.distribution.state == int(Support.DOUBLE)
            E = float(np.nanmean(r.distribution.energy[ds])) if ds.any() else float("nan")
            label = LABELS.get(method, method) if self.has_double(mode) else "every method (no double support)"
            for k, side in enumerate(SIDES):
                comps = rep.feet[side].components
                cells = [label if k == 0 else "", side]
                for c in TABLE_COMPONENTS:
                    e = comps[c]
                    cells.append(f"{_f(e.rmse, 1)} ({_f(e.rmse / self.mass, 2)})")
                cells.append(_f(pooled_rmse(rep, side) / self.mass, 2))
                cells.append(_f(comps["vertical"].r, 3))
                cop = rep.feet[side].cop
                cells.append("—" if cop is None or cop.n == 0 else f"{cop.mean_mm:.0f} ± {cop.sd_mm:.0f}")
                cells.append(_f(E, 0) if k == 0 else "")
                lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def split_table(self) -> str:
        """Per-foot RMSE in N/kg in split mode (the distribution error alone)."""
        if "split" not in self.modes:
            return ""
        head = ["method", "left vertical", "right vertical", "left pooled", "right pooled",
                "vertical, double support", "pooled, double support"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        methods = self.methods if self.has_double("split") else self.methods[:1]
        for method in methods:
            r = self.results[("split", method)]
            rep, rd = r.report, r.report_double
            cells = [LABELS.get(method, method) if self.has_double("split") else "every method (no double support)"]
            cells += [_f(rep.feet[s].components["vertical"].rmse / self.mass, 2) for s in SIDES]
            cells += [_f(pooled_rmse(rep, s) / self.mass, 2) for s in SIDES]
            if rd is not None:
                cells.append(_f(np.mean([rd.feet[s].components["vertical"].rmse for s in SIDES]) / self.mass, 2))
                cells.append(_f(np.mean([pooled_rmse(rd, s) for s in SIDES]) / self.mass, 2))
            else:
                cells += ["—", "—"]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def markdown(self) -> str:
        """The whole comparison as Markdown (tables of every mode, all frames and double support)."""
        out = [f"## {self.title}", "",
               f"Model `{Path(self.model.source or self.model.name).name}`, motion `{Path(self.motion).name}`, "
               f"measured `{Path(self.measured).name}`, filter {_spec_text(self.spec)}, "
               f"{len(self.state)} frames, body mass {self.mass:g} kg.", ""]
        for mode in self.modes:
            r0 = self.results[(mode, self.methods[0])]
            st = r0.distribution.state
            counts = ", ".join(f"{Support(s).label} {int((st == s).sum())}" for s in
                               (Support.FLIGHT, Support.LEFT, Support.RIGHT, Support.DOUBLE))
            out += [f"### {MODE_LABELS[mode]}", "", f"Support states: {counts}.", "",
                    "All frames:", "", self.table(mode)]
            if r0.report_double is not None:
                out += ["Double-support frames only:", "", self.table(mode, double_only=True)]
            total = r0.report.total
            if mode == "kinematics":
                out += ["Total force (sum of both feet, identical for every method: the kinematics floor), RMSE N: "
                        + ", ".join(f"{c} {_f(total[c].rmse, 1)}" for c in TABLE_COMPONENTS) + ".", ""]
        if "split" in self.modes:
            out += ["### Split mode, per-foot RMSE (N/kg)", "", self.split_table()]
        return "\n".join(out) + "\n"

    def to_dict(self) -> dict:
        """JSON-serialisable: the metrics of every method and mode, and run facts."""
        modes = {}
        for mode in self.modes:
            d = {}
            for method in self.methods:
                r = self.results[(mode, method)]
                dist = r.distribution
                ds = dist.state == int(Support.DOUBLE)
                d[method] = {
                    "label": LABELS.get(method, method),
                    "all_frames": r.report.to_dict(),
                    "double_support": None if r.report_double is None else r.report_double.to_dict(),
                    "pooled_rmse_N_per_kg": {s: _num(pooled_rmse(r.report, s) / self.mass) for s in SIDES},
                    "energy_double_mean": _num(np.nanmean(dist.energy[ds])) if ds.any() else None,
                    "flagged_frames": int(dist.flagged.sum()),
                    "max_residual_force_N": _num(np.nanmax(np.abs(dist.residual_force))) if len(dist) else None,
                    "max_residual_moment_Nm": _num(np.nanmax(np.abs(dist.residual))) if len(dist) else None,
                    "seconds": r.seconds,
                    "solver_seconds_median": _num(np.median(r.solver_seconds)) if r.solver_seconds else None,
                }
            modes[mode] = d
        return {"title": self.title, "model": self.model.source, "motion": self.motion, "measured": self.measured,
                "combined": self.combined, "filter": _spec_text(self.spec), "frames": len(self.state),
                "body_mass": self.mass, "methods": list(self.methods), "modes": modes,
                "contexts_seconds": self.contexts_seconds}


def pooled_rmse(report: ValidationReport, side: str) -> float:
    """RMSE over the three force components and all frames, ``sqrt(mean_c RMSE_c²)`` (N)."""
    comps = report.feet[side].components
    return float(math.sqrt(np.mean([comps[c].rmse ** 2 for c in TABLE_COMPONENTS])))


def _f(x, digits):
    x = float(x)
    if not math.isfinite(x):
        return "—"
    return f"{0.0 if round(x, digits) == 0 else x:.{digits}f}"


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _spec_text(spec: FilterSpec) -> str:
    if not spec.enabled:
        return "none"
    return f"{spec.cutoff_hz:g} Hz ({spec.method}, order {spec.order})"


def window_state(state: MotionState, window) -> MotionState:
    """The frames of a motion state with ``t0 <= time <= t1`` (``window = (t0, t1)``).

    Raises:
        InputError: no frame in the window.
    """
    if window is None:
        return state
    t0, t1 = window
    m = (state.time >= t0) & (state.time <= t1)
    if not m.any():
        raise InputError(f"no frame of the motion in the window {t0:g}–{t1:g} s")
    return MotionState(state.time[m], state.c[m], state.cd[m], state.cdd[m], state.q[m], state.v[m], state.a[m])


def _motion_path(motion) -> str:
    """The file of a motion given as a path or as a table read from one."""
    path = getattr(motion, "path", None)
    return str(path) if path else str(motion)


def run_comparison(model: Model, motion, measured, methods=None, modes=MODES, combined=None,
                   spec: FilterSpec | None = None, config: EstimatorConfig | None = None, mu: float = 0.8,
                   window=None, title: str | None = None, progress=None) -> Comparison:
    """Every method in every mode on one trial, with the metrics against the measured loads.

    Args:
        model, motion: the model and the motion file (or Table).
        measured: the per-foot measurements (the reference): a :class:`~cfmest.osim.loads.MeasuredLoads`
            or the path of an ExternalLoads XML.
        methods: names (default: every available one, :data:`cfmest.baselines.METHODS`).
        modes: ``"kinematics"`` and/or ``"split"``.
        combined: loads whose summed wrench is split in split mode (default: ``measured``).
        spec: kinematics filter (default :data:`cfmest.app.pipeline.DEFAULT_FILTER`).
        config: estimator settings (support thresholds, energy weights, DDCS grid).
        mu: friction coefficient of the QP.
        window: ``(t0, t1)`` s: compare these frames only (kinematics computed on the whole record).
        progress: called as ``progress(done, total)`` (method runs) after each method in each mode.

    Raises:
        InputError: unknown method or mode, unreadable inputs, frames outside the measured record.
    """
    from .pipeline import DEFAULT_FILTER, measured_at_frames

    spec = DEFAULT_FILTER if spec is None else spec
    methods = parse_methods(",".join(methods)) if methods is not None and not isinstance(methods, str) \
        else parse_methods(methods)
    modes = tuple(modes)
    for m in modes:
        if m not in MODES:
            raise InputError(f"unknown mode {m!r} (modes: {', '.join(MODES)})")
    if not modes:
        raise InputError("no mode to run")
    state = window_state(motion_kinematics(model, motion, spec), window)
    est = Estimator(model, config or EstimatorConfig(mode="paper"))  # compare and split: the paper's mode
    measured = read_measured_loads(measured)
    combined = None if combined is None else read_measured_loads(combined)
    mf, mc = measured_at_frames(model, measured, state.time, q=state.q)
    cmp = Comparison(title or Path(_motion_path(motion)).stem, model, _motion_path(motion), measured.path,
                     None if combined is None else combined.path, spec, state, methods, modes,
                     measured_force=mf, measured_cop=mc)
    runs_done = 0
    for mode in modes:
        t0 = _time.perf_counter()
        if mode == "kinematics":
            ctxs = contexts_from_kinematics(est, state)
        else:
            f, tau = combined_wrench(combined or measured, state.time)
            ctxs = contexts_from_wrench(est, state, f, tau)
        cmp.contexts_seconds[mode] = _time.perf_counter() - t0
        ds = np.array([c.state == Support.DOUBLE for c in ctxs])
        for method in methods:
            dist_obj = make_distributor(method, est, mu=mu)
            t0 = _time.perf_counter()
            dist = distribute(dist_obj, ctxs)
            seconds = _time.perf_counter() - t0
            runs_done += 1
            if progress is not None:
                progress(runs_done, len(modes) * len(methods))
            ef = {s: dist.foot(s)[0] for s in SIDES}
            ec = {s: dist.foot(s)[1] for s in SIDES}
            rep = validation_report(ef, ec, mf, mc, model.total_mass)
            rep_d = validation_report(ef, ec, mf, mc, model.total_mass, mask=ds) if ds.any() else None
            cmp.results[(mode, method)] = MethodResult(method, mode, dist, rep, rep_d, seconds,
                                                       tuple(getattr(dist_obj, "solve_times", ())))
    return cmp


# ---------------------------------------------------------------------- output
def overlay_figure(cmp: Comparison, mode: str, window=None):
    """Per foot and component: measured (black) and every method's force; double support shaded."""
    from ..app.plots import pyplot, shade_support

    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.8), sharex=True)
    t = cmp.state.time
    st = cmp.results[(mode, cmp.methods[0])].distribution.state
    for r, side in enumerate(SIDES):
        for c, (name, k) in enumerate((("AP", 0), ("vertical", 1), ("ML", 2))):
            ax = axes[r, c]
            shade_support(ax, t, st)
            ax.plot(t, cmp.measured_force[side][:, k], color="k", lw=1.8, label="measured")
            for method in cmp.methods:
                f = cmp.results[(mode, method)].distribution.foot(side)[0]
                ax.plot(t, f[:, k], color=COLORS.get(method), lw=1.0, label=LABELS.get(method, method))
            ax.set_title(f"{side} {name}")
            if c == 0:
                ax.set_ylabel("force (N)")
            if r == 1:
                ax.set_xlabel("time (s)")
            if window is not None:
                ax.set_xlim(*window)
    axes[0, 0].legend(loc="best", fontsize=7)
    fig.suptitle(f"{cmp.title}: {MODE_LABELS[mode]} (grey: double support)")
    fig.tight_layout()
    return fig


def write_comparison(cmp: Comparison, outdir, plots: bool = True, stem: str = "comparison", inputs=()) -> list[Path]:
    """Write ``<stem>.md``, ``<stem>.json`` and (with ``plots``) ``<stem>_<mode>.png`` to ``outdir``, all or
    nothing and never over a file cfmest did not write or one of ``inputs`` (:func:`cfmest.app.outputs.write_all`)."""
    from ..osim.storage import atomic_write_text
    from .outputs import write_all

    figs = {}
    if plots:
        for mode in cmp.modes:
            figs[f"{stem}_{mode}.png"] = overlay_figure(cmp, mode)
    md, js = cmp.markdown(), json.dumps(cmp.to_dict(), indent=1) + "\n"
    return write_all(outdir, {f"{stem}.md": lambda p: atomic_write_text(p, md),
                              f"{stem}.json": lambda p: atomic_write_text(p, js)}, figs, inputs=inputs)


# ---------------------------------------------------------------------- split mode
def run_split(model: Model, motion, combined, method: str = "ddcs", spec: FilterSpec | None = None,
              config: EstimatorConfig | None = None, mu: float = 0.8):
    """``cfmest split``: distribute a measured combined wrench to the feet with one method.

    Returns:
        ``(run, distribution)``: an :class:`~cfmest.app.pipeline.EstimationRun` whose estimate holds the
        split loads (for :func:`cfmest.app.outputs.write_outputs`), and the :class:`Distribution`.
    """
    from ..app.pipeline import DEFAULT_FILTER, EstimationRun, StageTimes

    spec = DEFAULT_FILTER if spec is None else spec
    names = parse_methods(method)
    if len(names) != 1:
        raise InputError(f"split takes one method, got {method!r}")
    method = names[0]
    t0 = _time.perf_counter()
    state = motion_kinematics(model, motion, spec)
    t1 = _time.perf_counter()
    est = Estimator(model, config or EstimatorConfig(mode="paper"))  # compare and split: the paper's mode
    f, tau = combined_wrench(combined, state.time)
    ctxs = contexts_from_wrench(est, state, f, tau)
    dist = distribute(make_distributor(method, est, mu=mu), ctxs)
    estimate = dist.to_estimate(model, ctxs)
    t2 = _time.perf_counter()
    timings = StageTimes(filtering_s=t1 - t0, estimation_s=t2 - t1, frames_per_s=len(state) / max(t2 - t1, 1e-12))
    run = EstimationRun(model, _motion_path(motion), state, estimate, est.config, spec, timings)
    return run, dist


# ---------------------------------------------------------------------- the measured total wrench
def combined_wrench(loads_xml, times) -> tuple[np.ndarray, np.ndarray]:
    """The combined ground wrench of every ExternalForce in a loads file (a
    :class:`~cfmest.osim.loads.MeasuredLoads`, or its path), at the frame times.

    ``f = Σ f_k``, ``τ_O = Σ (p_k × f_k + τ_k)`` on the measured time base (a point is
    ignored while its force is zero), then linearly interpolated to ``times``
    (:func:`cfmest.app.metrics.interpolate_measured`, no extrapolation). A single-plate file
    has one force; for a two-plate trial the sum is the signal one plate under both
    feet would have recorded.

    Returns:
        ``(force, moment)``, each (N, 3), moment about the world origin.

    Raises:
        InputError: no force in the file, forces on different time bases, or frames outside the record.
    """
    loads = read_measured_loads(loads_xml)
    wrenches, loads_xml = loads.wrenches, loads.path
    if not wrenches:
        raise InputError("no ExternalForce in the loads file", loads_xml)
    ws = list(wrenches.values())
    t = np.asarray(ws[0].time, float)
    f = np.zeros((len(t), 3))
    tau = np.zeros((len(t), 3))
    for w in ws:
        if w.time.shape != t.shape or not np.allclose(w.time, t):
            raise InputError("the loads' forces are on different time bases", loads_xml)
        fk = np.nan_to_num(np.asarray(w.force, float))
        pk = np.asarray(w.point, float)
        loaded = np.any(fk != 0.0, axis=1)
        pk = np.where(loaded[:, None], np.nan_to_num(pk), 0.0)
        f += fk
        tau += np.cross(pk, fk) + np.nan_to_num(np.asarray(w.torque, float))
    try:
        return interpolate_measured(t, f, times), interpolate_measured(t, tau, times)
    except InputError as exc:
        raise InputError(exc.message, loads_xml) from None
