"""The comparison study (cfmest.app.compare): tables on a short excerpt, split mode, the subcommands."""
from __future__ import annotations

import argparse
import json
import warnings

import numpy as np
import pytest

from conftest import GAIT, need
from cfmest.app import cli
from cfmest.app import compare as C
from cfmest import baselines as D
from cfmest.errors import InputError
from cfmest.motion.kinematics import FilterSpec
from cfmest.method.support import Support


@pytest.fixture(scope="module")
def files():
    return {"model": need(f"{GAIT}/subject01_simbody_adjusted.osim"),
            "motion": need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"),
            "loads": need(f"{GAIT}/subject01_walk1_grf.xml")}


@pytest.fixture(scope="module")
def excerpt(gait_adjusted, files):
    """0.55–0.85 s of subject01 walk1: single support, the first double support, single support."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return C.run_comparison(gait_adjusted, files["motion"], files["loads"], spec=FilterSpec(None),
                                window=(0.55, 0.85), title="excerpt")


def test_excerpt_tables(excerpt, tmp_path):
    cmp = excerpt
    assert cmp.methods == D.available_methods()
    assert set(cmp.results) == {(m, k) for m in C.MODES for k in cmp.methods}
    for mode in C.MODES:
        st = cmp.result(mode, "ddcs").distribution.state
        assert (st == int(Support.DOUBLE)).sum() > 50 and (st != int(Support.DOUBLE)).sum() > 50
    md = cmp.markdown()
    for label in (D.LABELS[m] for m in cmp.methods):
        assert md.count(f"| {label} | left |") == 4  # two modes × (all frames, double support)
    assert "Split mode, per-foot RMSE (N/kg)" in md
    paths = C.write_comparison(cmp, tmp_path, plots=True)
    names = {p.name for p in paths}
    assert names == {"comparison.md", "comparison.json", "comparison_kinematics.png", "comparison_split.png"}
    d = json.loads((tmp_path / "comparison.json").read_text())
    split = d["modes"]["split"]
    for m in cmp.methods:
        rmse = split[m]["all_frames"]["feet"]["left"]["components"]["vertical"]["rmse"]
        assert rmse == pytest.approx(cmp.result("split", m).report.feet["left"].components["vertical"].rmse)
        assert split[m]["max_residual_force_N"] < 1e-8
    # split mode on the measured total: the total force error is nil for every method
    for m in cmp.methods:
        assert cmp.result("split", m).report.total["vertical"].rmse < 1e-9
    # the methods differ only in double support: identical loads elsewhere
    ss = cmp.result("kinematics", "ddcs").distribution.state != int(Support.DOUBLE)
    ref = cmp.result("kinematics", "ddcs").distribution.force[ss]
    for m in cmp.methods:
        np.testing.assert_allclose(cmp.result("kinematics", m).distribution.force[ss], ref, atol=1e-9)


def test_split_ddcs_reproduces_the_measured_total(gait_adjusted, files):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run, dist = C.run_split(gait_adjusted, files["motion"], files["loads"], "ddcs", FilterSpec(None))
    f, tau = C.combined_wrench(files["loads"], run.state.time)
    e = run.estimate
    np.testing.assert_allclose(e.total_force, f, atol=1e-12)
    np.testing.assert_allclose(e.force.sum(axis=1), f, atol=1e-9)  # forces: exactly the measured total
    moments = np.stack([D.FootWrenches(e.force[i], e.cop[i], e.free_moment[i]).moment_about_origin()
                        for i in range(len(e))])
    np.testing.assert_allclose(moments + e.residual, tau, atol=1e-8)  # moments: up to the reported T_X X
    assert (e.state == int(Support.DOUBLE)).sum() > 300
    assert e.joint_moments.shape == (len(e), len(gait_adjusted.coordinates))


def _parser():
    p = argparse.ArgumentParser(prog="cfmest")
    sub = p.add_subparsers(dest="command", required=True)
    cli.add_compare_parser(sub)
    cli.add_split_parser(sub)
    return p


def test_split_command_writes_estimate_outputs(files, tmp_path):
    args = _parser().parse_args(["split", str(files["model"]), str(files["motion"]), "--combined", str(files["loads"]),
                                 "--method", "sta", "--cutoff", "0", "--measured", str(files["loads"]),
                                 "-o", str(tmp_path), "--no-plots"])
    args.quiet = True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert args.func(args) == 0
    stem = files["motion"].stem + "_split"  # its own stem: never cfmest estimate's files
    for suffix in ("_cfm.mot", "_cfm.xml", "_id.sto", "_states.csv", "_summary.json", ".json"):
        assert (tmp_path / f"{stem}{suffix}").is_file()
    assert not (tmp_path / f"{files['motion'].stem}_cfm.mot").exists()
    info = json.loads((tmp_path / f"{stem}.json").read_text())
    assert info["method"] == "sta" and info["max_residual_force_N"] < 1e-8


@pytest.mark.parametrize("argv, message", [
    (["--methods", "ddcs,neural"], "unknown method"),
    (["--modes", "kinematics,offline"], "unknown mode"),
    (["--mu", "-1"], "--mu"),
])
def test_compare_command_bad_input(files, tmp_path, argv, message):
    args = _parser().parse_args(["compare", str(files["model"]), str(files["motion"]), "--measured", str(files["loads"]),
                                 "-o", str(tmp_path), *argv])
    with pytest.raises(InputError, match=message):
        args.func(args)


def test_window_without_frames(gait_adjusted, files):
    with pytest.raises(InputError, match="no frame"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            C.run_comparison(gait_adjusted, files["motion"], files["loads"], spec=FilterSpec(None), window=(5, 6))
