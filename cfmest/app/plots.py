"""Figures (matplotlib, Agg backend): estimated vs measured loads (paper's Fig. 7b) and E(a) (Fig. 7c)."""
from __future__ import annotations

import os
import secrets
from pathlib import Path

import numpy as np

from ..method.support import Support

COMPONENTS = (("AP", 0), ("vertical", 1), ("ML", 2))


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend, imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def shade_support(ax, t, state):
    """Shade double support (grey) and flight (blue) behind a time plot."""
    for value, color in ((Support.DOUBLE, "0.85"), (Support.FLIGHT, "#dbe9f6")):
        on = state == value
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color=color, lw=0, zorder=0)


def cfm_figure(run, measured: dict | None = None):
    """Per foot and component, estimated (and measured) force over time; double support shaded grey."""
    plt = pyplot()
    e = run.estimate
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for r, side in enumerate(("left", "right")):
        f = e.foot(side)[0]
        for c, (name, k) in enumerate(COMPONENTS):
            ax = axes[r, c]
            shade_support(ax, e.time, e.state)
            if measured is not None:
                ax.plot(e.time, measured[side][:, k], color="k", lw=1.2, label="measured")
            ax.plot(e.time, f[:, k], color="tab:red", lw=1.2, label="cfmest")
            ax.set_title(f"{side} {name}")
            if c == 0:
                ax.set_ylabel("force (N)")
            if r == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{run.stem}: ground reaction forces (grey: double support)")
    fig.tight_layout()
    return fig


def energy_figure(run, n_frames: int = 4):
    """E*(a) for a few double-support frames, the chosen a marked."""
    from ..method.estimator import Estimator

    plt = pyplot()
    e = run.estimate
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ds = np.flatnonzero(e.state == Support.DOUBLE)
    est = Estimator(run.model, run.config)
    if len(ds) == 0:
        ax.text(0.5, 0.5, "no double-support frame", ha="center", va="center", transform=ax.transAxes)
    for i in ds[np.linspace(0, len(ds) - 1, min(n_frames, len(ds))).astype(int)] if len(ds) else []:
        s = run.state
        a, E = est.energy_profile(s.q[i], s.v[i], s.a[i], s.c[i])
        if a is None:
            continue
        ok = np.isfinite(E)
        line, = ax.plot(a[ok] * 100, E[ok], lw=1.2, label=f"t = {e.time[i]:.3f} s")
        ax.plot([e.a[i] * 100], [e.energy[i]], "o", color=line.get_color())
    ax.set_xlabel("a: centre of pressure from the left heel (cm)")
    ax.set_ylabel("E*(a)  (weighted N²m²)")
    ax.set_title("minimum-energy choice of a (dots: chosen)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save_figure(fig, path: Path) -> None:
    """Save a figure atomically (temporary file, then rename) and close it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
        pyplot().close(fig)


def progression_direction(run) -> tuple[np.ndarray, str]:
    """Unit horizontal direction of walking: the feet's mean displacement from the first to the last
    frame, projected on the ground; ``(e1, "ground x")`` of the ground basis when they travel less
    than 0.2 m (a treadmill, a movement in place)."""
    from ..method.support import ground_basis
    from ..method.contact import foot_placements

    up = np.asarray(run.model.up, float)
    q = run.state.q
    ok = np.flatnonzero(np.isfinite(q).all(1)) if len(q) else np.array([], int)
    if len(ok) >= 2:
        P = foot_placements(run.model, q[[ok[0], ok[-1]]])[:, :, :3, 3]  # (2, 2 feet, 3)
        d = (P[1] - P[0]).mean(0)
        d = d - (d @ up) * up
        if np.linalg.norm(d) >= 0.2:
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
    """Per foot, vertical and AP force over 0–100 % of stance in body weights, mean ± 1 SD over the
    trial's complete stances (strike to off, :mod:`cfmest.app.events`), estimate beside measured."""
    from .events import stances

    plt = pyplot()
    e = run.estimate
    up = np.asarray(run.model.up, float)
    ap, ap_name = progression_direction(run)
    bw = run.model.total_mass * float(np.linalg.norm(np.asarray(run.model.model.gravity.linear, float)))
    pct = np.linspace(0, 100, 101)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for c, side in enumerate(("left", "right")):
        sources = [("cfmest", "tab:red", e.foot(side)[0], stances(events, side))]
        if measured is not None:
            sources.insert(0, ("measured", "k", measured[side], stances(measured_events or [], side)))
        for r, (comp, d) in enumerate((("vertical", up), (ap_name, ap))):
            ax = axes[r, c]
            for label, color, f, st in sources:
                Y = stance_curves(e.time, f, st, d, bw)
                if not len(Y):
                    continue
                m, s = Y.mean(0), Y.std(0, ddof=1) if len(Y) > 1 else np.zeros(Y.shape[1])
                ax.fill_between(pct, m - s, m + s, color=color, alpha=0.18, lw=0)
                ax.plot(pct, m, color=color, lw=1.5, label=f"{label} (n = {len(Y)})")
            ax.axhline(0, color="0.6", lw=0.6)
            ax.set_title(f"{side} foot, {comp} force")
            if c == 0:
                ax.set_ylabel("force (body weights)")
            if r == 1:
                ax.set_xlabel("stance (%)")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="best", fontsize=8)
            else:
                ax.text(0.5, 0.5, "no complete stance in the trial", ha="center", va="center", transform=ax.transAxes)
                ax.set_yticks([])
    fig.suptitle(f"{run.stem}: forces over stance, mean ± 1 SD over n stances (no band for n = 1); "
                 f"strike/off at {run.config.support.flight_force:g} N", fontsize=10)
    fig.tight_layout()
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
    plt = pyplot()
    e = run.estimate
    up = np.asarray(run.model.up, float)
    threshold = run.config.support.flight_force
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.2))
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
        ax.set_title(f"{side} foot ({g.body})")
        ax.set_xlabel("foot x, forward (cm)")
        ax.set_ylabel("foot z, lateral for the right foot (cm)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{run.stem}: centre of pressure in each foot's frame, while the foot carries more than {threshold:g} N")
    fig.tight_layout()
    return fig


def moments_figure(run, measured_moments: np.ndarray):
    """Hip flexion, knee and ankle moments of both legs over time: with the estimated loads (cfmest) and
    with the measured loads (inverse dynamics, the same kinematics), both on :attr:`Model.output_coordinates`."""
    from ..method.weights import role_coordinates

    plt = pyplot()
    e, m = run.estimate, run.model
    names = list(m.output_coordinates)
    roles = [r for r in ("hip_flexion", "knee", "ankle") if len(role_coordinates(names, r)) == 2]
    fig, axes = plt.subplots(2, max(len(roles), 1), figsize=(4.3 * max(len(roles), 1), 6.5), sharex=True,
                             squeeze=False)
    for c, role in enumerate(roles):
        found = role_coordinates(names, role)
        for r, side in enumerate(("left", "right")):
            ax, k = axes[r, c], names.index(found[side])
            shade_support(ax, e.time, e.state)
            ax.plot(e.time, measured_moments[:, k], color="k", lw=1.2, label="measured loads (inverse dynamics)")
            ax.plot(e.time, e.joint_moments[:, k], color="tab:red", lw=1.2, label="estimated loads (cfmest)")
            ax.set_title(found[side])
            if c == 0:
                ax.set_ylabel("moment (N m)")
            if r == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{run.stem}: joint moments with estimated and with measured ground loads (grey: double support)")
    fig.tight_layout()
    return fig
