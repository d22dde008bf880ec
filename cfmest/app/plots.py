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
