"""Validation metrics: estimated foot loads against force-plate measurements.

The comparison is done at the kinematic frame times. Measured force-plate data
are linearly interpolated to those times, either as recorded ("raw") or after
the same low-pass filter that was applied to the kinematics ("matched"); see
:func:`interpolate_measured`. Interpolation never extrapolates: a frame outside
the measured record is an :class:`~cfmest.errors.InputError`.

Metrics, per force component and per foot (:func:`component_errors`):

* mean and standard deviation of the absolute error ``|est − meas|`` (N). The SD
  is the *population* SD (``ddof=0``), so that ``RMSE² = MAE² + SD²`` exactly;
* bias, the mean signed error ``est − meas`` (N);
* RMSE in N and in percent of body weight, ``BW = body mass × 9.80665``;
* rRMSE = RMSE / (mean of the two signals' peak-to-peak ranges) × 100
  (Ren et al. 2008; Karatsidis et al. 2017);
* Pearson's r (NaN when either signal is constant).

Centre-of-pressure error (:func:`cop_errors`): the Euclidean distance in the
ground plane, in mm, between estimated and measured CoP, over the frames where
the foot carries more than 50 N vertically in *both* signals.

The same force metrics are computed for the total force (sum of both feet) so
that a reader can see the error floor set by the kinematics alone, independent
of how the load is shared between the feet.

Axes follow OpenSim (Y up): AP = x (index 0), vertical = y (index 1), ML = z
(index 2); :data:`DEFAULT_AXES` is that map and every function that needs it
takes it as a parameter.

All functions are pure and vectorised over frames. Frames where a compared
value is not finite (NaN or ±inf) are left out of that metric; the number of
frames actually used is reported as ``n``.
"""
from __future__ import annotations

from typing import Any

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError

G0 = 9.80665
"""Standard gravity (m/s²), used for body weight."""

SIDES = ("left", "right")

DEFAULT_AXES: Mapping[str, int] = {"AP": 0, "vertical": 1, "ML": 2}
"""Component name → column index, OpenSim Y-up convention."""

TABLE_COMPONENTS = ("AP", "ML", "vertical")
"""Column order of :meth:`ValidationReport.table` (that of Li et al. 2023)."""

PAPER_LI2023: dict[str, dict[str, tuple[float, float]]] = {
    "left": {"AP": (14.96, 28.17), "ML": (8.05, 14.09), "vertical": (11.30, 21.89)},
    "right": {"AP": (15.50, 28.84), "ML": (9.20, 13.39), "vertical": (12.27, 22.99)},
}
"""Li et al. 2023, absolute force error (mean, SD) in N per foot and component,
OpenSim gait2354 subject01 walk1."""


@dataclass(frozen=True)
class ComponentErrors:
    """Errors of one force component (one foot, or the total).

    Attributes:
        mae: Mean absolute error (N).
        sd: Population SD (``ddof=0``) of the absolute error (N).
        bias: Mean signed error, estimated − measured (N).
        rmse: Root-mean-square error (N).
        rmse_bw: RMSE in percent of body weight.
        rrmse: RMSE in percent of the mean of the two signals' peak-to-peak
            ranges; NaN when both signals are constant.
        r: Pearson correlation; NaN when either signal is constant.
        n: Number of frames used (both values finite).
    """

    mae: float
    sd: float
    bias: float
    rmse: float
    rmse_bw: float
    rrmse: float
    r: float
    n: int


@dataclass(frozen=True)
class CopErrors:
    """Centre-of-pressure error of one foot.

    Attributes:
        mean_mm: Mean ground-plane distance (mm); NaN when ``n == 0``.
        sd_mm: Population SD (``ddof=0``) of that distance (mm); NaN when ``n == 0``.
        n: Number of frames used (both signals loaded above the threshold, both
            CoPs finite).
    """

    mean_mm: float
    sd_mm: float
    n: int


@dataclass(frozen=True)
class FootErrors:
    """Errors of one foot.

    Attributes:
        components: Component name (e.g. ``"AP"``) → its errors.
        cop: CoP errors, or None when no CoP was given.
    """

    components: dict[str, ComponentErrors]
    cop: CopErrors | None


def _num(x):
    """A float for JSON: NaN and ±inf become None."""
    x = float(x)
    return x if math.isfinite(x) else None


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    return _num(obj)


def _pm(mean: float, sd: float, digits: int = 2) -> str:
    if not (math.isfinite(mean) and math.isfinite(sd)):
        return "—"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


def _fmt(x: float, digits: int = 2) -> str:
    if not math.isfinite(x):
        return "—"
    return f"{0.0 if round(x, digits) == 0 else x:.{digits}f}"  # no "-0.00"


@dataclass(frozen=True)
class ValidationReport:
    """All metrics of one comparison.

    Attributes:
        feet: ``"left"`` / ``"right"`` → :class:`FootErrors`.
        total: Component name → errors of the sum of both feet.
        body_mass: kg.
        n_frames: Number of frames compared (after the mask).
        comparison: ``"raw"`` or ``"matched"`` (see :func:`interpolate_measured`).
        residual: the measured loads' root residual on the motion
            (:class:`cfmest.app.inverse_dynamics.RootResidual`), when known: its ``to_dict()`` and
            ``line()`` join the report.
    """

    feet: dict[str, FootErrors]
    total: dict[str, ComponentErrors]
    body_mass: float
    n_frames: int
    comparison: str
    residual: Any = None  #: :class:`cfmest.app.inverse_dynamics.RootResidual` or None

    def to_dict(self) -> dict:
        """A JSON-serialisable nested dict; NaN (and ±inf) become None."""
        return _clean({
            "comparison": self.comparison,
            "body_mass": self.body_mass,
            "n_frames": self.n_frames,
            "feet": {side: {"components": {c: asdict(e) for c, e in fe.components.items()},
                            "cop": None if fe.cop is None else asdict(fe.cop)}
                     for side, fe in self.feet.items()},
            "total": {c: asdict(e) for c, e in self.total.items()},
            "measured_residual": None if self.residual is None else self.residual.to_dict(),
        })

    def table(self, paper: Mapping[str, Mapping[str, tuple[float, float]]] | None = None) -> str:
        """Markdown tables of the report.

        The first table has rows left / right / total and, per component (AP,
        ML, vertical), the absolute error "mean ± SD" in N, then the CoP error
        in mm. When ``paper`` is given (side → component → ``(mean, sd)``, e.g.
        :data:`PAPER_LI2023`) a "paper" column follows each of our components;
        missing entries are shown as "—". The second table lists, per row and
        component, bias, RMSE (N and %BW), rRMSE, r and the frame count.

        Args:
            paper: Published values to show beside ours, or None.

        Returns:
            The Markdown text (two tables separated by a blank line).
        """
        rows = [(side, self.feet[side].components, self.feet[side].cop) for side in self.feet]
        rows.append(("total", self.total, None))
        comps = [c for c in TABLE_COMPONENTS if c in self.total] + [c for c in self.total if c not in TABLE_COMPONENTS]

        head = ["", *[h for c in comps for h in ((f"{c} (N)", f"{c} paper (N)") if paper is not None
                                                 else (f"{c} (N)",))], "CoP (mm)"]
        lines = [f"Absolute error, mean ± SD ({self.comparison}, {self.n_frames} frames, "
                 f"body mass {self.body_mass:g} kg)", "",
                 "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for name, errs, cop in rows:
            cells = [name]
            for c in comps:
                cells.append(_pm(errs[c].mae, errs[c].sd))
                if paper is not None:
                    ref = paper.get(name, {}).get(c)
                    cells.append("—" if ref is None else _pm(float(ref[0]), float(ref[1])))
            cells.append("—" if cop is None else f"{_pm(cop.mean_mm, cop.sd_mm, 1)} (n={cop.n})")
            lines.append("| " + " | ".join(cells) + " |")

        lines += ["", "| | component | bias (N) | RMSE (N) | RMSE (%BW) | rRMSE (%) | r | n |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, errs, _ in rows:
            for c in comps:
                e = errs[c]
                lines.append(f"| {name} | {c} | {_fmt(e.bias)} | {_fmt(e.rmse)} | {_fmt(e.rmse_bw)} | "
                             f"{_fmt(e.rrmse)} | {_fmt(e.r, 3)} | {e.n} |")
        if self.residual is not None:
            lines += ["", f"Measured loads: {self.residual.line()}"]
        return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- helpers


def _vector(x, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} is not numeric ({exc})") from None
    if a.ndim != 1:
        raise InputError(f"{name} must be one-dimensional, got shape {a.shape}")
    return a


def _frames3(x, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} is not numeric ({exc})") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {a.shape}")
    return a


def _body_weight(body_mass) -> float:
    m = float(body_mass)
    if not (math.isfinite(m) and m > 0.0):
        raise InputError(f"body mass must be positive and finite, got {body_mass!r}")
    return m * G0


def _check_axes(axes: Mapping[str, int]) -> dict[str, int]:
    axes = {str(k): int(v) for k, v in dict(axes).items()}
    if set(axes) != set(DEFAULT_AXES):
        raise InputError(f"axes must name exactly {sorted(DEFAULT_AXES)}, got {sorted(axes)}")
    if sorted(axes.values()) != [0, 1, 2]:
        raise InputError(f"axes must map the components to the distinct indices 0, 1, 2, got {axes}")
    return axes


# --------------------------------------------------------------------------- metrics


def component_errors(est, meas, body_mass: float) -> ComponentErrors:
    """Errors of one force component.

    Frames where either value is not finite are left out (``n`` counts the
    rest). The SD is the population SD (``ddof=0``), so ``rmse² = mae² + sd²``.
    rRMSE uses the peak-to-peak ranges over the frames used.

    Args:
        est: (N,) estimated force (N).
        meas: (N,) measured force (N).
        body_mass: kg, for the %BW figure.

    Returns:
        The errors; all NaN with ``n = 0`` when no frame is usable.

    Raises:
        InputError: Shapes differ or are not 1-D; body mass not positive.
    """
    est, meas = _vector(est, "estimated signal"), _vector(meas, "measured signal")
    if est.shape != meas.shape:
        raise InputError(f"estimated and measured signals differ in length: {est.shape[0]} vs {meas.shape[0]}")
    bw = _body_weight(body_mass)
    ok = np.isfinite(est) & np.isfinite(meas)
    x, y = est[ok], meas[ok]
    n = int(x.size)
    if n == 0:
        nan = float("nan")
        return ComponentErrors(nan, nan, nan, nan, nan, nan, nan, 0)
    e = x - y
    ae = np.abs(e)
    mae = float(ae.mean())
    sd = float(ae.std())  # ddof=0
    rmse = float(np.sqrt(np.mean(e * e)))
    ptp_x, ptp_y = float(np.ptp(x)), float(np.ptp(y))
    span = 0.5 * (ptp_x + ptp_y)
    rrmse = rmse / span * 100.0 if span > 0.0 else float("nan")
    if ptp_x > 0.0 and ptp_y > 0.0:
        xc, yc = x - x.mean(), y - y.mean()
        xc, yc = xc / np.abs(xc).max(), yc / np.abs(yc).max()  # scaled: no under/overflow in the products
        r = float(np.clip(np.dot(xc, yc) / np.sqrt(np.dot(xc, xc) * np.dot(yc, yc)), -1.0, 1.0))
    else:
        r = float("nan")
    return ComponentErrors(mae, sd, float(e.mean()), rmse, rmse / bw * 100.0, rrmse, r, n)


def cop_errors(est_cop, meas_cop, est_vertical, meas_vertical, up_index: int = 1,
               threshold: float = 50.0) -> CopErrors:
    """Centre-of-pressure error of one foot, in the ground plane.

    A frame is used when both vertical forces are strictly greater than
    ``threshold`` (signed: the vertical ground reaction on the foot is positive
    up) and both CoPs are finite (the estimated CoP is NaN for an unloaded foot).

    Args:
        est_cop: (N, 3) estimated CoP (m).
        meas_cop: (N, 3) measured CoP (m).
        est_vertical: (N,) estimated vertical force (N).
        meas_vertical: (N,) measured vertical force (N).
        up_index: Column of the vertical axis; the other two span the ground plane.
        threshold: Minimum vertical force (N), exclusive.

    Returns:
        Mean and population SD (``ddof=0``) of the distance in mm, and the frame
        count; mean and SD are NaN when no frame qualifies.

    Raises:
        InputError: Inconsistent shapes or ``up_index`` not in 0..2.
    """
    ec, mc = _frames3(est_cop, "estimated CoP"), _frames3(meas_cop, "measured CoP")
    ev, mv = _vector(est_vertical, "estimated vertical force"), _vector(meas_vertical, "measured vertical force")
    n = ec.shape[0]
    if not (mc.shape[0] == ev.shape[0] == mv.shape[0] == n):
        raise InputError(f"CoP and vertical force lengths differ: {n}, {mc.shape[0]}, {ev.shape[0]}, {mv.shape[0]}")
    if up_index not in (0, 1, 2):
        raise InputError(f"up_index must be 0, 1 or 2, got {up_index!r}")
    plane = [i for i in range(3) if i != up_index]
    d = ec[:, plane] - mc[:, plane]
    with np.errstate(invalid="ignore"):
        use = (ev > threshold) & (mv > threshold) & np.isfinite(d).all(axis=1)
    dist = np.hypot(d[use, 0], d[use, 1]) * 1000.0
    if dist.size == 0:
        return CopErrors(float("nan"), float("nan"), 0)
    return CopErrors(float(dist.mean()), float(dist.std()), int(dist.size))


def interpolate_measured(t_meas, Y_meas, t_frames, lowpass: Callable | None = None,
                         atol: float = 1e-9) -> np.ndarray:
    """Measured data at the kinematic frame times, by linear interpolation.

    With ``lowpass`` ("matched" comparison) the filter is applied to the
    measured signal on its own time base first, ``Y = lowpass(t_meas, Y_meas)``,
    and the result is interpolated. Without it ("raw") the samples are
    interpolated as recorded. A frame time equal to a sample time returns that
    sample exactly (even next to a NaN sample).

    Args:
        t_meas: (M,) strictly increasing measured times (s), M ≥ 2.
        Y_meas: (M,) or (M, K) measured values, e.g. (M, 3) forces or CoPs.
        t_frames: (N,) frame times (s).
        lowpass: Optional filter ``lowpass(t, Y) -> Y`` of the same shape.
        atol: Frame times at most this far (s) outside the record are taken as
            its end (rounding in printed times); anything further raises.

    Returns:
        (N,) or (N, K) values at ``t_frames``.

    Raises:
        InputError: A frame lies outside the measured record (no extrapolation),
            times are not finite or not increasing, shapes disagree, or the
            filter changes the shape.
    """
    t = _vector(t_meas, "measured time")
    tf = _vector(t_frames, "frame times")
    try:
        Y = np.asarray(Y_meas, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"measured data are not numeric ({exc})") from None
    if Y.ndim not in (1, 2) or Y.shape[0] != t.shape[0]:
        raise InputError(f"measured data must have shape ({t.shape[0]},) or ({t.shape[0]}, K), got {Y.shape}")
    if t.size < 2:
        raise InputError("measured record needs at least two samples")
    if not np.isfinite(t).all() or not np.isfinite(tf).all():
        raise InputError("measured and frame times must be finite")
    if not (np.diff(t) > 0.0).all():
        raise InputError("measured times must be strictly increasing")
    lo, hi = t[0], t[-1]
    outside = (tf < lo - atol) | (tf > hi + atol)
    if outside.any():
        bad = tf[outside]
        raise InputError(f"{bad.size} frame(s) outside the measured record [{lo:g}, {hi:g}] s "
                         f"(e.g. t = {bad[0]:g} s); refusing to extrapolate")
    if lowpass is not None:
        Yf = np.asarray(lowpass(t, Y), dtype=float)
        if Yf.shape != Y.shape:
            raise InputError(f"low-pass filter changed the shape of the measured data: {Y.shape} → {Yf.shape}")
        Y = Yf
    tq = np.clip(tf, lo, hi)
    i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    w = (tq - t[i]) / (t[i + 1] - t[i])
    if Y.ndim == 2:
        w = w[:, None]
    a, b = Y[i], Y[i + 1]
    with np.errstate(invalid="ignore"):
        out = a + w * (b - a)
    out = np.where(w == 0.0, a, out)
    return np.where(w == 1.0, b, out)


def validation_report(est_force: Mapping[str, np.ndarray], est_cop: Mapping[str, np.ndarray] | None,
                      meas_force: Mapping[str, np.ndarray], meas_cop: Mapping[str, np.ndarray] | None,
                      body_mass: float, *, mask=None, comparison: str = "raw",
                      axes: Mapping[str, int] = DEFAULT_AXES, cop_threshold: float = 50.0) -> ValidationReport:
    """All metrics for both feet and their total, at the kinematic frames.

    Measured arrays must already be at the frame times
    (:func:`interpolate_measured`, with or without the filter).

    Args:
        est_force: ``"left"`` / ``"right"`` → (N, 3) estimated force (N).
        est_cop: ``"left"`` / ``"right"`` → (N, 3) estimated CoP (m; NaN for an
            unloaded foot), or None to skip CoP errors.
        meas_force: Same keys → (N, 3) measured force (N).
        meas_cop: Same keys → (N, 3) measured CoP (m), or None.
        body_mass: kg.
        mask: Optional (N,) boolean array: only these frames are compared
            (e.g. double support), for every metric.
        comparison: ``"raw"`` or ``"matched"``, recorded in the report.
        axes: Component name → column, keys ``"AP"``, ``"vertical"``, ``"ML"``.
        cop_threshold: Vertical force (N) above which a foot's CoP is compared.

    Returns:
        The :class:`ValidationReport`.

    Raises:
        InputError: Missing sides, inconsistent shapes, a bad mask, axes or
            comparison label, or only one of ``est_cop`` / ``meas_cop`` given.
    """
    if comparison not in ("raw", "matched"):
        raise InputError(f"comparison must be 'raw' or 'matched', got {comparison!r}")
    axes = _check_axes(axes)
    _body_weight(body_mass)
    if (est_cop is None) != (meas_cop is None):
        raise InputError("give both estimated and measured CoP, or neither")

    def get(d, side, what):
        if side not in d:
            raise InputError(f"{what} has no {side!r} entry")
        return _frames3(d[side], f"{what}[{side!r}]")

    ef = {s: get(est_force, s, "estimated force") for s in SIDES}
    mf = {s: get(meas_force, s, "measured force") for s in SIDES}
    arrays = [*ef.values(), *mf.values()]
    if est_cop is not None:
        ec = {s: get(est_cop, s, "estimated CoP") for s in SIDES}
        mc = {s: get(meas_cop, s, "measured CoP") for s in SIDES}
        arrays += [*ec.values(), *mc.values()]
    n = arrays[0].shape[0]
    if any(a.shape[0] != n for a in arrays):
        raise InputError(f"estimated and measured arrays differ in frame count: {sorted({a.shape[0] for a in arrays})}")

    if mask is None:
        sel = np.ones(n, bool)
    else:
        sel = np.asarray(mask)
        if sel.dtype != bool or sel.shape != (n,):
            raise InputError(f"mask must be a boolean array of shape ({n},), got {sel.dtype} {sel.shape}")

    def comps(e, m):
        return {c: component_errors(e[sel, j], m[sel, j], body_mass) for c, j in axes.items()}

    feet = {}
    for s in SIDES:
        cop = None
        if est_cop is not None:
            up = axes["vertical"]
            cop = cop_errors(ec[s][sel], mc[s][sel], ef[s][sel, up], mf[s][sel, up], up_index=up,
                             threshold=cop_threshold)
        feet[s] = FootErrors(comps(ef[s], mf[s]), cop)
    total = comps(ef["left"] + ef["right"], mf["left"] + mf["right"])
    return ValidationReport(feet, total, float(body_mass), int(sel.sum()), comparison)
