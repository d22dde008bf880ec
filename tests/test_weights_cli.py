"""``--weights q0,q1,q2`` (issue 20): the documented factor form works in ``estimate`` and in every
``batch`` trial, and means the same weights as the explicit ``coordinate=w`` form."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from cfmest.app.cli import main
from cfmest.app.job import RoleFactors
from cfmest.app.job import parse_weights as _parse_weights
from cfmest.errors import InputError

CORPUS = Path(__file__).parent / "corpus"
MODEL, MOTION = CORPUS / "tiny_biped.osim", CORPUS / "valid.mot"
#: the factors 1, 3, 0.5 written out for the tiny biped's coordinates (hip flexion 1 by definition)
EXPLICIT = ("hip_flexion_l=1,hip_flexion_r=1,hip_adduction_l=1,hip_adduction_r=1,knee_angle_l=3,knee_angle_r=3,"
            "ankle_angle_l=0.5,ankle_angle_r=0.5")


def _estimate(out: Path, *extra) -> Path:
    assert main(["-q", "estimate", str(MODEL), str(MOTION), "-o", str(out), "--no-plots", "--mode", "paper",
                 *extra]) == 0
    return out


def _weights(folder: Path) -> dict:
    (p,) = folder.rglob("*_summary.json")
    return json.loads(p.read_text())["estimator"]["weights"]


def _forces(folder: Path) -> bytes:
    (p,) = folder.rglob("*_cfm.mot")
    return p.read_bytes()


def test_parse_factor_form():
    f = _parse_weights("1,2.1,0.1")
    assert isinstance(f, RoleFactors) and f == {"hip_flexion": 1.0, "hip_adduction": 1.0, "knee": 2.1, "ankle": 0.1}
    for bad in ("1,0,0.1", "1,2.1", "1,nan,0.1", "1,2.1,-1"):
        with pytest.raises(InputError):
            _parse_weights(bad)


def test_estimate_and_batch_take_the_factor_form(tmp_path):
    default = _estimate(tmp_path / "default")
    paper = _estimate(tmp_path / "paper", "--weights", "1,2.1,0.1")
    assert _forces(paper) == _forces(default)  # the paper's factors are the default weights
    factors = _estimate(tmp_path / "factors", "--weights=1,3,0.5")
    explicit = _estimate(tmp_path / "explicit", "--weights", EXPLICIT)
    assert _weights(factors) == _weights(explicit) == {k: float(v) for k, v in
                                                       (kv.split("=") for kv in EXPLICIT.split(","))}
    assert _forces(factors) == _forces(explicit) != _forces(default)  # the weights reached the estimate

    manifest = tmp_path / "m.csv"
    manifest.write_text(f'model,motion,name,weights\n{MODEL},{MOTION},row,"1,3,0.5"\n{MODEL},{MOTION},cli,\n')
    out = tmp_path / "batch"
    assert main(["-q", "batch", str(manifest), "-o", str(out), "--no-plots", "--mode", "paper",
                 "--weights", "1,2.1,0.1"]) == 0
    assert _forces(out / "row") == _forces(factors) and _weights(out / "row") == _weights(factors)  # the column
    assert _forces(out / "cli") == _forces(default)  # the command line's option, for the row without a column
