"""The estimate's figures (cfmest.app.plots) as data: the energy figure's chosen points lie on their own
curves (the curves are the estimate's own search), the stance figure has a column only for a foot with a
complete stance and labels its second row by the anterior-posterior direction; and ``-q`` prints nothing."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import GAIT, need

CORPUS = Path(__file__).parent / "corpus"


@pytest.fixture(scope="module", params=["contact", "paper"])
def walk(request):
    from cfmest.app.job import EstimateOptions, TrialJob, compute_job

    job = TrialJob(str(need(f"{GAIT}/subject01_simbody.osim")), str(need(f"{GAIT}/subject01_walk1_ik.mot")), ".",
                   options=EstimateOptions(mode=request.param, plots=False))
    return compute_job(job).run


def _curves_and_dots(fig):
    """The energy figure's lines: ``[(x, y)]`` of the curves and of the one-point markers, in order."""
    (ax,) = fig.axes
    curves, dots = [], []
    for line in ax.get_lines():
        x, y = (np.asarray(v, float) for v in line.get_data())
        (dots if len(x) == 1 else curves).append((x, y))
    return curves, dots


def test_energy_points_lie_on_their_curves(walk):
    from cfmest.app.plots import close_figure, energy_figure

    fig = energy_figure(walk)
    curves, dots = _curves_and_dots(fig)
    close_figure(fig)
    assert len(curves) == len(dots) >= 3
    for (x, y), (px, py) in zip(curves, dots):
        assert np.all(np.diff(x) >= 0) and np.isfinite(y).all()
        assert x[0] - 1e-9 <= px[0] <= x[-1] + 1e-9, (px, x[0], x[-1])
        on = np.interp(px[0], x, y)
        # the chosen E is the search's minimum: on the curve, or below its chord by the refinement between
        # grid points (never above it)
        assert py[0] <= on * (1 + 1e-9) and py[0] >= on * (1 - 1e-3), (py[0], on)


def test_every_double_support_frame_on_its_profile(walk):
    """Not only the plotted frames: every solved double-support frame's (a, E) is on its profile."""
    from cfmest.method.estimator import Estimator
    from cfmest.method.support import Support

    e = walk.estimate
    ds = np.flatnonzero((e.state == Support.DOUBLE) & np.isfinite(e.a))
    assert len(ds) > 10
    for i, (a, E) in zip(ds, Estimator(walk.model, walk.config).energy_profiles(walk.state, ds)):
        ok = np.isfinite(E)
        a, E = a[ok], E[ok]
        assert a[0] - 1e-9 <= e.a[i] <= a[-1] + 1e-9
        on = np.interp(e.a[i], a, E)
        assert on * (1 - 1e-3) <= e.energy[i] <= on * (1 + 1e-9)


def test_stance_figure_columns_and_ap_label(walk):
    from cfmest.app.events import detect_events, stances
    from cfmest.app.plots import close_figure, progression_direction, stance_figure

    e = walk.estimate
    events = detect_events(e.time, {s: e.foot(s)[0] for s in ("left", "right")}, walk.model.up, 20.0, "estimate")
    complete = [s for s in ("left", "right") if stances(events, s)]
    assert complete  # walk1: the right foot's stance (the left one is cut by the trial's ends)
    fig = stance_figure(walk, events)
    titles = [ax.get_title() for ax in fig.axes]
    close_figure(fig)
    assert len(fig.axes) == 2 * len(complete)
    assert all(any(t.startswith(s) for t in titles) for s in complete)
    assert not any("ground x" in t for t in titles) and any("anterior-posterior" in t for t in titles)
    d, name = progression_direction(walk)
    # walk1 walks along the lab's x (its pelvis barely translates: the AP direction is the feet's)
    assert name == "anterior-posterior" and abs(d @ walk.model.up) < 1e-12 and d[0] > 0.95


def test_quiet_prints_nothing(tmp_path, capsys):
    """``-q``: errors only, so no warning (a plain GRF file warns how its plates were assigned) and no output."""
    from cfmest.app.cli import main

    args = ["estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "--measured",
            str(CORPUS / "grf.mot"), "--no-plots"]
    assert main(args + ["-o", str(tmp_path / "loud")]) == 0
    loud = capsys.readouterr()
    assert "warning" in loud.err and loud.out  # the same run without -q does say something
    assert main(args + ["-o", str(tmp_path / "quiet"), "-q"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and quiet.out == ""
    assert main(["-q", *args, "-o", str(tmp_path / "quiet2")]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and quiet.out == ""


def test_verbose_prints_the_stages(tmp_path, capsys):
    from cfmest.app.cli import main

    assert main(["estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "-o", str(tmp_path / "v"),
                 "-v"]) == 0
    err = capsys.readouterr().err
    for label in ("loading the model", "loading the compiled kernel", "drawing the figures"):
        assert f"cfmest: {label}: " in err, err


def test_plain_progress_lines_off_a_terminal(capsys, monkeypatch):
    """Off a terminal, a counted stage prints one plain line per interval and a last one, never a bar."""
    from cfmest.app import progress

    monkeypatch.setattr(progress, "PLAIN_EVERY", 0.0)
    monkeypatch.setattr(progress, "_stderr_tty", lambda: False)
    bar = progress.Progress(True, "frames")
    for k in range(1, 4):
        bar(k, 3)
    bar.close()
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(line.startswith("cfmest: progress: frames: ") for line in lines)
    assert "\r" not in "".join(lines) and lines[-1].startswith("cfmest: progress: frames: 3/3 (100 %)")
    progress.set_verbosity(0)
    try:
        quiet = progress.Progress(True, "frames")
        quiet(1, 3)
        quiet.close()
        assert capsys.readouterr().err == ""
    finally:
        progress.set_verbosity(1, stages=False)
