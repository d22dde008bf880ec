"""Figures (matplotlib, Agg): estimated vs measured loads (paper's Fig. 7b), E(a) (Fig. 7c), stance
curves, centre-of-pressure paths and joint moments.

Made cheaply, as every ``cfmest estimate`` writes four of them: plain :class:`matplotlib.figure.Figure`
objects on an Agg canvas (:func:`new_figure`: pyplot, its figure manager and its imports are never
loaded), fixed margins instead of ``tight_layout`` (which lays every tick label out twice), at most
five ticks an axis, one ``savefig`` each at :data:`DPI` with fast PNG compression
(:func:`save_figure`).
"""
from __future__ import annotations

import os
import secrets
import sys
from pathlib import Path

import numpy as np

from ..method.support import Support

COMPONENTS = (("AP", 0), ("vertical", 1), ("ML", 2))
#: dots per inch of the saved figures
DPI = 90


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend, imported on first use (figures that are
    not made by :func:`new_figure`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def preload():
    """Import matplotlib's figure and Agg canvas in a daemon thread, started by a command that will draw
    figures before it computes them: much of the import overlaps the loading of the compiled kernel
    (which releases the GIL). Returns the thread; :func:`new_figure` then finds the modules loaded."""
    import threading

    def load():
        from matplotlib.backends import backend_agg  # noqa: F401
        from matplotlib import figure  # noqa: F401

    t = threading.Thread(target=load, daemon=True, name="cfmest-matplotlib")
    t.start()
    return t


def new_figure(figsize, nrows: int = 1, ncols: int = 1, margins: dict | None = None, **kw):
    """``(figure, axes (nrows, ncols))``: a :class:`~matplotlib.figure.Figure` on an Agg canvas, with
    fixed ``margins`` (``subplots_adjust`` arguments) and at most five ticks an axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    fig.subplots_adjust(**{"left": 0.08, "right": 0.98, "bottom": 0.1, "top": 0.88, "wspace": 0.25,
                           "hspace": 0.3, **(margins or {})})
    for ax in axes.flat:
        ax.locator_params(nbins=5)
    return fig, axes


def shade_support(ax, t, state):
    """Shade double support (grey) and flight (blue) behind a time plot: each run of frames from its
    first frame's time to the next frame's, full height, one collection per state."""
    from matplotlib.collections import PolyCollection

    for value, color in ((Support.DOUBLE, "0.85"), (Support.FLIGHT, "#dbe9f6")):
        on = state == value
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        x0, x1 = t[edges[::2]], t[np.minimum(edges[1::2], len(t) - 1)]
        boxes = [((a, 0.0), (a, 1.0), (b, 1.0), (b, 0.0)) for a, b in zip(x0.tolist(), x1.tolist())]
        ax.add_collection(PolyCollection(boxes, facecolors=color, edgecolors="none", linewidths=0, zorder=0,
                                         transform=ax.get_xaxis_transform()), autolim=False)


def title(ax, text: str, **kw) -> None:
    """``ax.set_title`` at a fixed height (matplotlib otherwise places every title by the tick labels' boxes)."""
    ax.set_title(text, y=1.0, **kw)


def cfm_figure(run, measured: dict | None = None):
    """Per foot and component, estimated (and measured) force over time; double support shaded grey."""
    e = run.estimate
    fig, axes = new_figure((13, 6.5), 2, 3, {"left": 0.06, "top": 0.9, "bottom": 0.09}, sharex=True)
    for r, side in enumerate(("left", "right")):
        f = e.foot(side)[0]
        for c, (name, k) in enumerate(COMPONENTS):
            ax = axes[r, c]
            shade_support(ax, e.time, e.state)
            if measured is not None:
                ax.plot(e.time, measured[side][:, k], color="k", lw=1.2, label="measured")
            ax.plot(e.time, f[:, k], color="tab:red", lw=1.2, label="cfmest")
            title(ax, f"{side} {name}")
            if c == 0:
                ax.set_ylabel("force (N)")
            if r == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{run.stem}: ground reaction forces (grey: double support)")
    return fig


def energy_profiles(run, n_frames: int = 4) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """``[(frame, a, E)]``: ``E*(a)`` of up to ``n_frames`` double-support frames spread over the trial,
    each as the estimate searched it (:meth:`~cfmest.method.estimator.Estimator.energy_profiles`: the
    same feet, contact regions and rest heights, ``a`` from the left heel as ``Estimate.a``), on its
    feasible candidates; frames without a feasible one are left out."""
    from ..method.estimator import Estimator

    e = run.estimate
    ds = np.flatnonzero((e.state == Support.DOUBLE) & np.isfinite(e.a))
    if not len(ds):
        return []
    frames = ds[np.unique(np.linspace(0, len(ds) - 1, min(n_frames, len(ds))).astype(int))]
    est = Estimator(run.model, run.config)
    out = []
    for i, (a, E) in zip(frames.tolist(), est.energy_profiles(run.state, frames)):
        if a is None:
            continue
        ok = np.isfinite(E)
        out.append((i, a[ok], E[ok]))
    return out


def energy_figure(run, n_frames: int = 4):
    """E*(a) for a few double-support frames (:func:`energy_profiles`), the chosen a marked on its curve."""
    e = run.estimate
    fig, axes = new_figure((6.5, 4.5), margins={"left": 0.14, "bottom": 0.12, "top": 0.9, "right": 0.97})
    ax = axes[0, 0]
    profiles = energy_profiles(run, n_frames)
    if not profiles:
        ax.text(0.5, 0.5, "no double-support frame", ha="center", va="center", transform=ax.transAxes)
    for i, a, E in profiles:
        line, = ax.plot(a * 100, E, lw=1.2, label=f"t = {e.time[i]:.3f} s")
        ax.plot([e.a[i] * 100], [e.energy[i]], "o", color=line.get_color())
    ax.set_xlabel("a: centre of pressure from the left heel (cm)")
    ax.set_ylabel("E*(a)  (weighted N²m²)")
    title(ax, "minimum-energy choice of a (dots: chosen)")
    if profiles:
        ax.legend(fontsize=8)
    return fig


def save_figure(fig, path: Path) -> None:
    """Save a figure atomically (temporary file, then rename) at :data:`DPI`, fast PNG compression, and
    close it (pyplot's figures are closed through pyplot)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp.png")
    try:
        fig.savefig(tmp, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
        close_figure(fig)


def figure_png(fig) -> bytes:
    """The PNG of a figure (as :func:`save_figure` writes it), then the figure closed."""
    import io

    buf = io.BytesIO()
    try:
        fig.savefig(buf, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
    finally:
        close_figure(fig)
    return buf.getvalue()


def close_figure(fig) -> None:
    """Release a figure: through pyplot when pyplot made it (a plain :func:`new_figure` needs nothing)."""
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close(fig)


def progression_direction(run) -> tuple[np.ndarray, str]:
    """Unit horizontal anterior-posterior direction: the feet's mean heel-to-toe direction over the
    trial (their sole segments through the estimate's foot placements), projected on the ground. It
    holds on a treadmill or in place as overground (the walk's displacement does not: a treadmill
    trial has none); ``(e1, "ground x")`` of the ground basis when the feet give no direction."""
    from ..method.support import ground_basis

    up = np.asarray(run.model.up, float)
    e = run.estimate
    d = np.zeros(3)
    if e.placement is not None and len(e):
        for k, side in enumerate(("left", "right")):
            foot = run.model.feet[side]
            g = foot.geometry
            H = e.placement[:, k] @ foot.placement.homogeneous  # foot body in the world, (N, 4, 4)
            v = H[:, :3, :3] @ (np.asarray(g.toe, float) - np.asarray(g.heel, float))  # (N, 3)
            v = v[np.isfinite(v).all(1)]
            if len(v):
                v = v - np.outer(v @ up, up)
                n = np.linalg.norm(v, axis=1)
                d += (v[n > 0] / n[n > 0, None]).sum(0)
    if np.linalg.norm(d) > 1e-9:
        return d / np.linalg.norm(d), "anterior-posterior"
    return ground_basis(up)[0], "ground x"


def stance_curves(time, force, stances, direction, bw, n: int = 101) -> np.ndarray:
    """Each stance's force along ``direction`` / ``bw``, resampled to 0–100 % of stance: (stances, n)."""
    pct = np.linspace(0.0, 1.0, n)
    out = []
    for a, b in stances:
        t = time[a:b + 1]
        y = force[a:b + 1] @ direction / bw
        if b > a and np.isfinite(y).all():
            out.append(np.interp(t[0] + pct * (t[-1] - t[0]), t, y))
    return np.array(out).reshape(len(out), n)


def stance_figure(run, events, measured: dict | None = None, measured_events=None):
    """Per foot with a complete stance, vertical and AP force over 0–100 % of stance in body weights,
    mean ± 1 SD over the trial's complete stances (strike to off, :mod:`cfmest.app.events`), estimate
    beside measured. A foot without a complete stance gets no column (the title says so)."""
    from .events import stances

    e = run.estimate
    up = np.asarray(run.model.up, float)
    ap, ap_name = progression_direction(run)
    bw = run.model.total_mass * float(np.linalg.norm(np.asarray(run.model.model.gravity.linear, float)))
    pct = np.linspace(0, 100, 101)
    sources = {}
    for side in ("left", "right"):
        src = [("cfmest", "tab:red", e.foot(side)[0], stances(events, side))]
        if measured is not None:
            src.insert(0, ("measured", "k", measured[side], stances(measured_events or [], side)))
        if any(len(stance_curves(e.time, f, st, up, bw)) for _, _, f, st in src):
            sources[side] = src
    sides = list(sources) or ["left"]
    fig, axes = new_figure((5 * len(sides) + 0.5, 7), 2, len(sides), {"left": 0.1 if len(sides) == 2 else 0.16,
                                                                      "top": 0.88, "bottom": 0.08}, sharex=True)
    none = [s for s in ("left", "right") if s not in sources]
    for c, side in enumerate(sides):
        for r, (comp, d) in enumerate((("vertical", up), (ap_name, ap))):
            ax = axes[r, c]
            for label, color, f, st in sources.get(side, []):
                Y = stance_curves(e.time, f, st, d, bw)
                if not len(Y):
                    continue
                m, s = Y.mean(0), Y.std(0, ddof=1) if len(Y) > 1 else np.zeros(Y.shape[1])
                ax.fill_between(pct, m - s, m + s, color=color, alpha=0.18, lw=0)
                ax.plot(pct, m, color=color, lw=1.5, label=f"{label} (n = {len(Y)})")
            ax.axhline(0, color="0.6", lw=0.6)
            title(ax, f"{side} foot, {comp} force" if side in sources else f"{comp} force")
            if c == 0:
                ax.set_ylabel("force (body weights)")
            if r == 1:
                ax.set_xlabel("stance (%)")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="upper right", fontsize=8)
            else:
                ax.text(0.5, 0.5, "no complete stance in the trial", ha="center", va="center", transform=ax.transAxes)
                ax.set_yticks([])
    missing = f"; no complete stance of the {' or '.join(none)} foot" if sources and none else ""
    fig.suptitle(f"{run.stem}: forces over stance, mean ± 1 SD over n stances\n(no band for n = 1; "
                 f"strike/off at {run.config.support.flight_force:g} N{missing})", fontsize=9)
    return fig


def cop_in_foot(run, cop: np.ndarray, side: str) -> np.ndarray:
    """World centres of pressure ``cop`` (N, 3) of one foot in that foot body's frame (N, 3), through the
    estimate's foot-joint placements (NaN where the frame has none or the foot no CoP)."""
    e = run.estimate
    k = 0 if side == "left" else 1
    foot = run.model.feet[side]
    Pf = foot.placement.homogeneous  # foot body frame in its joint's frame
    if e.placement is None:
        return np.full((len(e), 3), np.nan)
    H = e.placement[:, k] @ Pf  # (N, 4, 4) foot body in the world; NaN rows stay NaN
    return np.einsum("nji,nj->ni", H[:, :3, :3], np.asarray(cop, float) - H[:, :3, 3])


def cop_figure(run, measured_cop: dict | None = None):
    """Each foot's centre-of-pressure path in its own body frame (forward x, lateral z of the foot body),
    over the sole polygon, estimated (and measured), while the foot carries more than the flight force."""
    e = run.estimate
    up = np.asarray(run.model.up, float)
    threshold = run.config.support.flight_force
    fig, axes = new_figure((10, 5.2), 1, 2, {"left": 0.08, "top": 0.86, "bottom": 0.11, "wspace": 0.3})
    axes = axes[0]
    for ax, side in zip(axes, ("left", "right")):
        g = run.model.feet[side].geometry
        sole = np.vstack([g.sole, g.sole[:1]])
        ax.plot(sole[:, 0] * 100, sole[:, 2] * 100, color="0.6", lw=1, label="sole polygon")
        ax.plot([g.heel[0] * 100, g.toe[0] * 100], [g.heel[2] * 100, g.toe[2] * 100], color="0.6", lw=1, ls=":",
                label="sole segment (heel to toe)")
        f, cop, _ = e.foot(side)
        loaded = (f @ up) > threshold
        est = cop_in_foot(run, np.where(loaded[:, None], cop, np.nan), side)
        if measured_cop is not None:
            meas = cop_in_foot(run, np.where(loaded[:, None], measured_cop[side], np.nan), side)
            ax.plot(meas[:, 0] * 100, meas[:, 2] * 100, color="k", lw=1.2, label="measured")
        ax.plot(est[:, 0] * 100, est[:, 2] * 100, color="tab:red", lw=1.2, label="cfmest")
        title(ax, f"{side} foot ({g.body})")
        ax.set_xlabel("foot x, forward (cm)")
        ax.set_ylabel("foot z, lateral for the right foot (cm)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"{run.stem}: centre of pressure in each foot's frame, while the foot carries more than {threshold:g} N",
                 fontsize=10)
    return fig


def moments_figure(run, measured_moments: np.ndarray):
    """Hip flexion, knee and ankle moments of both legs over time: with the estimated loads (cfmest) and
    with the measured loads (inverse dynamics, the same kinematics), both on :attr:`Model.output_coordinates`."""
    from ..method.weights import role_coordinates

    e, m = run.estimate, run.model
    names = list(m.output_coordinates)
    roles = [r for r in ("hip_flexion", "knee", "ankle") if len(role_coordinates(names, r)) == 2]
    fig, axes = new_figure((4.3 * max(len(roles), 1), 6.5), 2, max(len(roles), 1),
                           {"left": 0.1, "top": 0.9, "bottom": 0.09}, sharex=True)
    for c, role in enumerate(roles):
        found = role_coordinates(names, role)
        for r, side in enumerate(("left", "right")):
            ax, k = axes[r, c], names.index(found[side])
            shade_support(ax, e.time, e.state)
            ax.plot(e.time, measured_moments[:, k], color="k", lw=1.2, label="measured loads (inverse dynamics)")
            ax.plot(e.time, e.joint_moments[:, k], color="tab:red", lw=1.2, label="estimated loads (cfmest)")
            title(ax, found[side])
            if c == 0:
                ax.set_ylabel("moment (N m)")
            if r == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{run.stem}: joint moments with estimated and with measured ground loads (grey: double support)",
                 fontsize=10)
    return fig
