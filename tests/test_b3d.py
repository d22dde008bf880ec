"""AddBiomechanics .b3d files (cfmest.backends.b3d, ``cfmest estimate SUBJECT.b3d``).

The sample's two trials through the file's own model and coordinates; cfmest's
dynamics against the file's own centre-of-mass accelerations; the command line;
and, without nimblephysics, the one-line install hint.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import need

B3D = "addbiomechanics-b3d/results.b3d"


def test_without_nimblephysics_one_line_hint(tmp_path):
    path = need(B3D)
    code = ("import sys; sys.modules['nimblephysics'] = None\n"
            "from cfmest.app.cli import main\n"
            f"sys.exit(main(['estimate', {str(path)!r}, '-o', {str(tmp_path / 'out')!r}]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "cfmest[b3d]"' in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


nimble = pytest.importorskip("nimblephysics", reason="the b3d extra (nimblephysics) is not installed")


@pytest.fixture(scope="module")
def b3d_model():
    from cfmest.backends.b3d import model_of

    return model_of(need(B3D))


def test_trials_and_dynamics_agree_with_the_file(b3d_model):
    from cfmest.backends.b3d import read_trial, trial_names
    from cfmest.method.dynamics import total_wrench

    path = need(B3D)
    names = trial_names(path)
    assert len(names) == 2
    g = np.asarray(b3d_model.model.gravity.linear)
    for name in names:
        tr = read_trial(path, name, model=b3d_model)
        n = len(tr.state)
        assert n >= 129 and tr.dropped == (0, n + 1)
        assert tr.assigned.all()
        np.testing.assert_allclose(np.diff(tr.state.time), 0.01, atol=1e-12)
        W = total_wrench(b3d_model, tr.state.q, tr.state.v, tr.state.a)
        acom = (W.force + b3d_model.total_mass * g) / b3d_model.total_mass
        # the file's own centre-of-mass acceleration, to 2 % of its range (the models differ slightly in mass)
        assert np.abs(acom - tr.com_acc).max() < 0.02 * np.abs(tr.com_acc).max()
        # every loaded plate went to a foot: the feet's loads sum to the loaded plates'
        from cfmest.backends.b3d import PLATE_THRESHOLD

        loaded = (tr.plate_force[:, :, 1] >= PLATE_THRESHOLD)[:, :, None]
        np.testing.assert_allclose(tr.force["left"] + tr.force["right"], (tr.plate_force * loaded).sum(axis=1),
                                   atol=1e-9)


def test_cli_estimate_b3d(tmp_path):
    from cfmest.app.cli import main

    path = need(B3D)
    out = tmp_path / "out"
    assert main(["-q", "estimate", str(path), "-o", str(out), "--no-plots"]) == 0
    summaries = sorted(out.glob("*/*_summary.json"))  # OUT/<trial>/<trial>_summary.json, as any trial
    assert len(summaries) == 2
    for p in summaries:
        assert p.name == f"{p.parent.name}_summary.json"
        d = json.loads(p.read_text())
        assert d["validation_raw"]["n_frames"] >= 129
        assert d["job"]["b3d"]["frames_unassigned"] == 0
    # one trial by name; a wrong name is a one-line error and writes nothing
    assert main(["-q", "estimate", str(path), "-o", str(tmp_path / "one"), "--trial", "walking1_segment_0",
                 "--no-plots"]) == 0
    assert len(list((tmp_path / "one").glob("*/*_summary.json"))) == 1
    assert main(["-q", "estimate", str(path), "-o", str(tmp_path / "bad"), "--trial", "nope"]) == 2
    assert not (tmp_path / "bad").exists()
