"""Gait events from ground reaction forces: foot strike and foot off of each foot (docs/outputs.md).

A foot is *loaded* on a frame when its vertical force ``f · u`` exceeds the threshold ``F₀``
(the support rule's flight force, 20 N by default). A stance is a run of loaded frames; its
**foot strike** is the first frame of the run and its **foot off** the last. An event is
reported only when the crossing is seen: the frame before a strike (after a foot off) exists
and is finite and not loaded, so a trial that starts or ends in stance, or a gap of invalid
frames, gives no event there rather than a wrong one.

The same rule applied to the measured loads at the same frames gives the measured events;
:func:`compare_events` pairs each estimated event with the measured event of the same foot
and kind that is its nearest in time and has it as its own nearest (mutual nearest
neighbours: no window to choose) and reports the timing differences.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FEET = ("left", "right")
KINDS = ("foot_strike", "foot_off")


@dataclass(frozen=True)
class GaitEvent:
    foot: str
    event: str  #: "foot_strike" or "foot_off"
    time_s: float
    frame: int
    source: str  #: "estimate" or "measured"


def detect_events(time: np.ndarray, force: dict, up, threshold: float, source: str) -> list[GaitEvent]:
    """Events of both feet from ``force[side]`` (N, 3) at ``time`` (N,), sorted by time."""
    time = np.asarray(time, float)
    u = np.asarray(up, float)
    out = []
    for side in FEET:
        fz = np.asarray(force[side], float) @ u
        known = np.isfinite(fz)
        above = known & (fz > threshold)
        below = known & ~above
        strike = np.flatnonzero(above[1:] & below[:-1]) + 1
        off = np.flatnonzero(above[:-1] & below[1:])
        out += [GaitEvent(side, "foot_strike", float(time[i]), int(i), source) for i in strike]
        out += [GaitEvent(side, "foot_off", float(time[i]), int(i), source) for i in off]
    return sorted(out, key=lambda ev: (ev.time_s, ev.foot, ev.event))


def stances(events: list[GaitEvent], side: str) -> list[tuple[int, int]]:
    """Complete stances ``(strike frame, off frame)`` of one foot (both ends seen)."""
    ev = sorted((e for e in events if e.foot == side), key=lambda e: e.frame)
    out = []
    for a, b in zip(ev, ev[1:]):
        if a.event == "foot_strike" and b.event == "foot_off":
            out.append((a.frame, b.frame))
    return out


def counts(events: list[GaitEvent]) -> dict:
    return {side: {k: sum(1 for e in events if e.foot == side and e.event == k) for k in KINDS} for side in FEET}


def compare_events(estimated: list[GaitEvent], measured: list[GaitEvent]) -> dict:
    """Timing of the estimated events against the measured (mutual nearest pairs per foot and kind).

    Returns:
        ``pairs``, ``mean_abs_ms``, ``max_abs_ms``, ``mean_signed_ms`` (estimate − measured)
        overall and ``by_event`` per kind, and ``unpaired_estimate`` / ``unpaired_measured``.
    """
    diffs: dict[str, list[float]] = {k: [] for k in KINDS}
    paired = 0
    for side in FEET:
        for kind in KINDS:
            te = np.array([e.time_s for e in estimated if e.foot == side and e.event == kind])
            tm = np.array([e.time_s for e in measured if e.foot == side and e.event == kind])
            if not len(te) or not len(tm):
                continue
            d = np.abs(te[:, None] - tm[None, :])
            near_m, near_e = d.argmin(1), d.argmin(0)
            for i, j in enumerate(near_m):
                if near_e[j] == i:
                    diffs[kind].append(1000.0 * (te[i] - tm[j]))
                    paired += 1

    def stats(x):
        x = np.asarray(x, float)
        if not len(x):
            return {"pairs": 0, "mean_abs_ms": None, "max_abs_ms": None, "mean_signed_ms": None}
        return {"pairs": int(len(x)), "mean_abs_ms": float(np.abs(x).mean()), "max_abs_ms": float(np.abs(x).max()),
                "mean_signed_ms": float(x.mean())}

    out = stats([v for k in KINDS for v in diffs[k]])
    out["by_event"] = {k: stats(diffs[k]) for k in KINDS}
    out["unpaired_estimate"] = len(estimated) - paired
    out["unpaired_measured"] = len(measured) - paired
    return out


def events_csv(events: list[GaitEvent]) -> str:
    """The text of ``<stem>_events.csv``: ``foot,event,time_s,source`` sorted by source then time."""
    from ..osim.floats import format_rows

    events = sorted(events, key=lambda e: (e.source != "estimate", e.time_s, e.foot, e.event))
    lines = ["foot,event,time_s,source"]
    if events:
        times = format_rows(np.array([[e.time_s] for e in events])).split("\n")
        lines += [f"{e.foot},{e.event},{times[i]},{e.source}" for i, e in enumerate(events)]
    return "\n".join(lines) + "\n"


def events_summary(estimated: list[GaitEvent], measured: list[GaitEvent] | None, threshold: float) -> dict:
    out = {"threshold_N": float(threshold), "estimate": counts(estimated)}
    if measured is not None:
        out["measured"] = counts(measured)
        out["timing_vs_measured"] = compare_events(estimated, measured)
    return out
