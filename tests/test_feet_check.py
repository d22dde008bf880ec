"""Feet are checked against the model (issue 20): two distinct bodies, each the lowest of its own leg, the
left one on the model's left; named feet that break this are refused in one line naming the bodies that fit."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from cfmest.app.cli import main
from cfmest.errors import InputError, ModelError
from cfmest.model.feet import BELOW_FOOT, BodyLayout, FootGeometry, check_feet, fitting_feet
from cfmest.model.model import Model
from conftest import GAIT, need

UP = np.array([0.0, 1.0, 0.0])


def _leg_layout(drop: float = 0.0):
    """A synthetic two-legged tree, Y up, X forward, Z right (OpenSim's axes): pelvis → thigh → shank → foot →
    toes per side; the toes ``drop`` lower than the foot's origin."""
    names, origin, parent = ["pelvis"], [[0, 1.0, 0]], [-1]
    for side, z in (("l", -0.09), ("r", 0.09)):
        base = len(names)
        names += [f"thigh_{side}", f"shank_{side}", f"foot_{side}", f"toes_{side}"]
        origin += [[0, 0.9, z], [0, 0.5, z], [-0.05, 0.04, z], [0.13, 0.04 - drop, z]]
        parent += [0, base, base + 1, base + 2]
    return BodyLayout(tuple(names), np.array(origin, float), tuple(parent), UP, np.ones(len(names), bool))


def _points(layout, body):
    o = layout.origin[layout.names.index(body)]
    heel, toe = o, o + [0.18, 0, 0]
    return np.array([heel, toe, heel + [0, 0, 0.02], toe, heel - [0, 0, 0.02]])


def _geometry(body):
    return FootGeometry(body, [0, 0, 0], [0.18, 0, 0], [[0, 0, 0.02], [0.18, 0, 0], [0, 0, -0.02]])


def _why(layout, left, right):
    return check_feet(layout, {"left": _geometry(left), "right": _geometry(right)},
                      {"left": _points(layout, left), "right": _points(layout, right)})


def test_synthetic_legs_accept_the_feet_and_refuse_the_rest():
    layout = _leg_layout()
    assert _why(layout, "foot_l", "foot_r") == ""
    assert "one body" in _why(layout, "foot_l", "foot_l")
    assert "shank_l is not the lowest body of its leg (foot_l, toes_l below it)" in _why(layout, "shank_l", "shank_r")
    assert "left and right swapped" in _why(layout, "foot_r", "foot_l")
    assert "on one leg" in _why(layout, "shank_l", "foot_l")
    assert fitting_feet(layout) == "left: foot_l; right: foot_r"


def test_toes_lower_than_the_threshold_make_the_foot_not_the_lowest():
    """The rule is a height difference in the reference pose: toes a little lower pass, toes lower than
    :data:`BELOW_FOOT` mean the named body is not the foot."""
    assert _why(_leg_layout(drop=0.5 * BELOW_FOOT), "foot_l", "foot_r") == ""
    assert "toes_l below it" in _why(_leg_layout(drop=2 * BELOW_FOOT), "foot_l", "foot_r")


def _zoo_with_feet():
    from cfmest.data import local_data_dir

    root = local_data_dir()
    if root is None:
        return [pytest.param(None, marks=pytest.mark.skip(reason="no local data folder (set CFMEST_DATA_DIR)"))]
    return sorted(f"opensim-models-zoo/{p.name}" for p in (root / "opensim-models-zoo").glob("*.osim")) + [
        "opencap-subject4-tasks/model.osim"]


@pytest.mark.parametrize("name", _zoo_with_feet())
def test_the_automatic_feet_of_every_zoo_model_pass_and_swapping_them_is_refused(name):
    path = need(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = Model.from_osim(path)
        if not m.feet:
            pytest.skip(f"{name} has no feet ({m.feet_note})")
        left, right = m.feet["left"].geometry.body, m.feet["right"].geometry.body
        with pytest.raises(ModelError, match=r"left and right swapped"):
            Model.from_osim(path, feet=(right, left))
        with pytest.raises(ModelError, match=r"one body"):
            Model.from_osim(path, feet=(left, left))


@pytest.mark.parametrize("feet, why", [
    ("tibia_l,tibia_r", r"the left foot tibia_l is not the lowest body of its leg \(talus_l, calcn_l, toes_l below"),
    ("talus_l,talus_r", r"the left foot talus_l is not the lowest body of its leg \(calcn_l, toes_l below it\)"),
    ("calcn_r,calcn_l", r"left and right swapped"),
    ("calcn_l,calcn_l", r"the left and right feet are one body \(calcn_l\)"),
])
def test_wrong_named_feet_are_refused_naming_the_bodies_that_fit(feet, why):
    with pytest.raises(InputError, match=why + r".*; bodies that would fit: left: calcn_l; right: calcn_r$"):
        Model.from_osim(need(f"{GAIT}/subject01_simbody.osim"), feet=feet)


def test_rajagopal_tibia_feet_refused():
    with pytest.raises(ModelError, match=r"tibia_l is not the lowest body of its leg"):
        Model.from_osim(need("opensim-models-zoo/Rajagopal2016.osim"), feet="tibia_l,tibia_r")


def test_cli_refuses_tibia_feet_in_one_line(tmp_path, capsys):
    model = need(f"{GAIT}/subject01_simbody.osim")
    motion = need(f"{GAIT}/subject01_walk1_ik.mot")
    rc = main(["estimate", str(model), str(motion), "-o", str(tmp_path / "out"), "--feet", "tibia_l,tibia_r",
               "--no-plots", "-q"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("cfmest: error:")]
    assert rc == 2 and len(lines) == 1 and "tibia_l is not the lowest body" in lines[0], err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_convert_refuses_tibia_feet_and_writes_nothing(tmp_path, capsys):
    rc = main(["convert", str(need(f"{GAIT}/subject01_simbody.osim")), "-o", str(tmp_path / "m.urdf"),
               "--feet", "tibia_l,tibia_r"])
    err = capsys.readouterr().err
    assert rc == 2 and "tibia_l is not the lowest body" in err and not list(tmp_path.iterdir()), err


def test_found_feet_that_do_not_fit_leave_the_model_without_feet(gait_scaled):
    """Feet found by name that fail the check: the model loads without feet (inverse dynamics works), and
    estimation refuses it saying why."""
    from cfmest.method.estimator import Estimator

    tibia = {s: FootGeometry(f"tibia_{s[0]}", [0, 0, 0], [0, -0.4, 0], [[0, 0, 0.02], [0, -0.4, 0], [0, 0, -0.02]])
             for s in ("left", "right")}
    m = Model(gait_scaled.model, gait_scaled.cmap, tibia, gait_scaled.up, feet_check="drop")
    assert m.feet == {} and "tibia_l is not the lowest body" in m.feet_note
    with pytest.raises(ModelError, match="cannot estimate foot loads: the feet found by name do not fit"):
        Estimator(m)
