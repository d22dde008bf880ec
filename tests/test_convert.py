"""OpenSim → URDF conversion: mass and every body's pose equal OpenSim's own forward kinematics."""
import numpy as np
import pinocchio as pin
import pytest

from cfmest.model.convert import convert, sidecar_path, write_urdf
from cfmest.errors import ModelError
from cfmest.osim.storage import read_storage
from cfmest.model.model import Model
from cfmest.motion.motion import coordinates_from_table
from conftest import GAIT, HAMNER, TENDOF, need
from opensim_ref import body_transforms, coordinate_info, requires_opensim, total_mass

MODELS = [
    (f"{GAIT}/subject01_simbody.osim", f"{GAIT}/subject01_walk1_ik.mot"),
    (f"{GAIT}/subject01_simbody_adjusted.osim", f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"),
    (f"{HAMNER}/subject02_RRA_Adjusted.osim", f"{HAMNER}/subject02_running_ik.mot"),
    (f"{HAMNER}/subject02_scaled.osim", f"{HAMNER}/rra_run_1_Kinematics_q.sto"),
    (f"{TENDOF}/subject01.osim", f"{TENDOF}/subject01_walk_IK.mot"),
]


@requires_opensim
@pytest.mark.parametrize("osim,motion", MODELS, ids=lambda p: p.split("/")[-1])
def test_mass_and_forward_kinematics_match_opensim(osim, motion, tmp_path):
    osim, motion = need(osim), need(motion)
    write_urdf(osim, tmp_path / "m.urdf")
    model = Model.from_urdf(tmp_path / "m.urdf")  # through the written files, sidecar included
    assert model.total_mass == pytest.approx(total_mass(osim), rel=1e-9)
    table = read_storage(motion)
    info = coordinate_info(osim)
    c = coordinates_from_table(model, table, warn=False)
    c = c[:: max(1, len(c) // 60)]  # ~60 frames over the whole trial
    # OpenSim cannot move locked coordinates: hold them at their defaults on both sides
    for k, name in enumerate(model.coordinates):
        if info[name]["locked"]:
            c[:, k] = info[name]["default"]
    ref = body_transforms(osim, list(model.coordinates), c)
    worst_p = worst_r = 0.0
    for i in range(len(c)):
        P = model.body_placements(model.state(c[i]))
        for body, (R, p) in ref.items():
            if body == "ground":
                continue
            worst_p = max(worst_p, np.abs(P[body].translation - p[i]).max())
            worst_r = max(worst_r, np.abs(pin.log3(P[body].rotation.T @ R[i])).max())
    assert worst_p <= 1e-6 and worst_r <= 1e-6, (worst_p, worst_r)
    assert worst_p <= 1e-12  # it is in fact exact to rounding


@requires_opensim
def test_motion_types_match_opensim():
    osim = need(f"{GAIT}/subject01_simbody_adjusted.osim")
    model = Model.from_osim(osim)
    info = coordinate_info(osim)
    for name, mt in zip(model.cmap.coordinates, model.cmap.motion_types):
        assert info[name]["motion_type"] == mt, name


def test_knee_is_spline_driven_and_pelvis_keeps_six_coordinates():
    conv = convert(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    names = {j.name: j for j in conv.moving_joints}
    for c in ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz"):
        assert names[c].coordinate == c and names[c].parent in ("ground",) + tuple(conv.links)
    knee = [j for j in conv.moving_joints if j.coordinate == "knee_angle_r"]
    assert sorted(j.type for j in knee) == ["prismatic", "prismatic", "revolute"]


def test_sidecar_written_beside_urdf(tmp_path):
    write_urdf(need(f"{GAIT}/subject01_simbody_adjusted.osim"), tmp_path / "s.urdf")
    assert sidecar_path(tmp_path / "s.urdf").is_file()
    m = Model.from_urdf(tmp_path / "s.urdf")
    assert m.feet["left"].geometry.body == "calcn_l" and m.feet["right"].geometry.body == "calcn_r"


def test_unsupported_joint_is_named(tmp_path):
    src = need(f"{GAIT}/subject01_simbody_adjusted.osim").read_text()
    p = tmp_path / "bad.osim"
    p.write_text(src.replace("<CustomJoint name=\"mtp_r\">", "<EllipsoidJoint name=\"mtp_r\">", 1).replace(
        "</CustomJoint>\n\t\t\t\t<CustomJoint name=\"hip_l\">", "</EllipsoidJoint>\n\t\t\t\t<CustomJoint name=\"hip_l\">", 1))
    with pytest.raises(ModelError, match="EllipsoidJoint"):
        convert(p)


def test_committed_urdf_is_current():
    """urdf/subject01_adjusted.urdf is what the converter makes today."""
    from pathlib import Path

    from cfmest.model.convert import to_urdf_string

    committed = Path(__file__).parents[1] / "urdf" / "subject01_simbody_adjusted.urdf"
    if not committed.is_file():
        pytest.skip("no committed URDF")
    conv = convert(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    assert committed.read_text() == to_urdf_string(conv)
