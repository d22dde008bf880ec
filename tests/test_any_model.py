"""Any OpenSim model a user brings: read through a motion file, estimated, or refused in one line.

The per-model conformance with OpenSim (mass, poses, motion types, inverse
dynamics) is tests/test_zoo_conformance.py; here are the paths a user takes
with such a model: a motion file in degrees on the Rajagopal model (mirrored
left-side axes), an estimate on it, the command line on every model of the
zoo, missing and dependent motion columns, and naming the feet.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import zoo_conformance as Z
from cfmest.app.cli import main
from cfmest.errors import InputError, ModelError
from cfmest.osim.storage import Table, read_storage
from cfmest.motion.kinematics import FilterSpec
from cfmest.model.model import Model
from cfmest.motion.motion import coordinates_from_table, motion_kinematics, with_defaults
from conftest import GAIT, need
from opensim_ref import requires_opensim

RAJAGOPAL = "opensim-models-zoo/Rajagopal2016.osim"


@pytest.fixture(scope="module")
def rajagopal():
    return Model.from_osim(need(RAJAGOPAL))


def _standing(model: Model, n: int = 40, rate: float = 100.0) -> Table:
    """A still standing motion in degrees: every coordinate at its default but knees (20 deg) and hips
    (10 deg) flexed, the pelvis placed so that the lowest sole point touches the ground (y = 0)."""
    import pinocchio as pin

    cm = model.cmap
    c = cm.defaults.copy()
    for name, deg in (("knee_angle_r", 20), ("knee_angle_l", 20), ("hip_flexion_r", 10), ("hip_flexion_l", 10)):
        c[cm.index(name)] = np.deg2rad(deg)
    q = model.state(c)
    pin.framesForwardKinematics(model.model, model.data, q)
    lowest = min(float(model.up @ model.data.oMf[f.frame_id].act(np.asarray(point, float)))
                 for f in model.feet.values() for point in f.geometry.sole)
    c[cm.index("pelvis_ty")] -= lowest
    deg = np.array([np.rad2deg(x) if mt == "rotational" else x for x, mt in zip(c, cm.motion_types)])
    return Table(time=np.arange(n) / rate, columns=cm.coordinates, data=np.tile(deg, (n, 1)), in_degrees=True,
                 path="standing.mot")


@requires_opensim
def test_mirrored_axes_feet_follow_opensim_through_a_motion_file(rajagopal):
    """Rajagopal's left hip turns about axes mirrored with LinearFunction(-1): a motion file in degrees,
    read by cfmest, puts both feet where OpenSim puts them for the same coordinates (1e-9 m)."""
    from opensim_ref import body_transforms

    p = need(RAJAGOPAL)
    mo = Z.synthetic_motion(p, "Rajagopal2016")
    state = motion_kinematics(rajagopal, mo.file, FilterSpec(None))
    rows = np.arange(0, len(state), 10)
    names = [c.name for c in Z.os_coordinates(p)]
    values = np.column_stack([mo.q[n][rows] for n in names])
    ref = body_transforms(p, names, values, ["calcn_l", "calcn_r", "toes_l"])
    placements = [rajagopal.body_placements(state.q[i]) for i in rows]
    moved = 0.0
    for body, (_, pos) in ref.items():
        ours = np.array([pl[body].translation for pl in placements])
        assert np.max(np.abs(ours - pos)) < 1e-9, body
        moved = max(moved, float(np.ptp(pos, axis=0).max()))
    assert moved > 0.1  # the feet travel: the comparison is not at one pose


def test_mirrored_axes_are_rotational_so_their_degrees_are_converted(rajagopal):
    cm = rajagopal.cmap
    for name in ("hip_adduction_l", "hip_rotation_l", "hip_adduction_r"):
        assert cm.motion_types[cm.index(name)] == "rotational", name


def test_standing_on_the_mirrored_model_carries_body_weight(rajagopal):
    """A still standing pose: the feet carry m g in total, nothing sideways (a left leg placed metres away,
    or its angles left in degrees, would not give this)."""
    from cfmest.app.pipeline import run_estimation

    run = run_estimation(rajagopal, _standing(rajagopal), spec=FilterSpec(None))
    e = run.estimate
    weight = rajagopal.total_mass * 9.80665
    fy = e.force[:, :, 1].sum(axis=1)
    assert np.allclose(fy, weight, rtol=1e-9)
    assert np.abs(e.force[:, :, [0, 2]].sum(axis=1)).max() < 1e-9 * weight
    assert (e.state > 0).all()  # every frame supported (not flight, not invalid)


# ---------------------------------------------------------------------------- motions
def test_missing_coordinate_is_an_error_that_names_it_and_the_flag(gait_scaled):
    mot = read_storage(need(f"{GAIT}/subject01_walk1_ik.mot"))
    keep = [c for c in mot.columns if c != "knee_angle_l"]
    cut = Table(time=mot.time, columns=tuple(keep), data=mot.data[:, [mot.columns.index(c) for c in keep]],
                in_degrees=mot.in_degrees, path="cut.mot")
    with pytest.raises(InputError, match=r"cut\.mot: the motion lacks 1 coordinate\(s\) .*knee_angle_l.*"
                                         r"--allow-missing-coordinates"):
        coordinates_from_table(gait_scaled, cut)
    with pytest.warns(UserWarning, match="held at their defaults: knee_angle_l"):
        full = with_defaults(gait_scaled, cut)
    c = coordinates_from_table(gait_scaled, full, warn=False)
    k = gait_scaled.cmap.index("knee_angle_l")
    assert np.all(c[:, k] == gait_scaled.cmap.defaults[k])


def test_dependent_columns_are_checked_against_the_coupling(rajagopal):
    """Rajagopal's knee_angle_r_beta = knee_angle_r (a coupler): a file that agrees passes silently (the column is
    coupled, so OpenSim keeps it in radians in a degrees file); one that disagrees gets a warning naming it."""
    t = _standing(rajagopal)
    knee = np.deg2rad(t.column("knee_angle_r"))
    good = Table(time=t.time, columns=t.columns + ("knee_angle_r_beta",),
                 data=np.column_stack([t.data, knee]), in_degrees=True, path="good.mot")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        coordinates_from_table(rajagopal, good)
    bad = Table(time=t.time, columns=good.columns, data=np.column_stack([t.data, np.rad2deg(knee) + 0.3]),
                in_degrees=True, path="bad.mot")
    with pytest.warns(UserWarning, match=r"bad\.mot: column 'knee_angle_r_beta' differs from its coupling to "
                                         r"'knee_angle_r'"):
        coordinates_from_table(rajagopal, bad)


# ---------------------------------------------------------------------------- feet
def test_named_feet_equal_the_found_ones(gait_scaled):
    named = Model.from_osim(need(f"{GAIT}/subject01_simbody.osim"), feet=("calcn_l", "calcn_r"))
    for side in ("left", "right"):
        a, b = named.feet[side].geometry, gait_scaled.feet[side].geometry
        assert a.body == b.body and np.array_equal(a.sole, b.sole) and np.array_equal(a.heel, b.heel)


def test_swapped_feet_are_refused():
    with pytest.raises(ModelError, match=r"feet calcn_r,calcn_l refused: the left foot calcn_r is on the model's "
                                         r"right .*bodies that would fit: left: calcn_l; right: calcn_r"):
        Model.from_osim(need(f"{GAIT}/subject01_simbody.osim"), feet="calcn_r,calcn_l")


def test_a_model_without_feet_loads_and_refuses_only_estimation():
    from cfmest.method.estimator import Estimator

    m = Model.from_osim(need("opensim-models-zoo/arm26.osim"))
    assert m.feet == {} and "--feet" in m.feet_note
    with pytest.raises(ModelError, match=r"arm26\.osim: cannot estimate foot loads: cannot identify the left and "
                                         r"right foot body.*r_humerus.*--feet"):
        Estimator(m)


def test_unknown_foot_body_lists_the_bodies():
    with pytest.raises(ModelError, match=r"the left foot 'foot_l' is not a body of the model \(bodies: .*calcn_l"):
        Model.from_osim(need(f"{GAIT}/subject01_simbody.osim"), feet=("foot_l", "calcn_r"))


# ---------------------------------------------------------------------------- every model, every command
def _zoo():
    from cfmest.data import local_data_dir

    root = local_data_dir()
    if root is None:
        return [pytest.param(None, marks=pytest.mark.skip(reason="no local data folder (set CFMEST_DATA_DIR)"))]
    return sorted(p.stem for p in (root / "opensim-models-zoo").glob("*.osim"))


@requires_opensim
@pytest.mark.parametrize("name", _zoo())
def test_every_command_works_or_says_why_in_one_line(name, tmp_path, capsys):
    """convert, id and estimate on each model of the zoo with a motion of its own: exit 0, or exit 2 with one
    ``cfmest: error:`` line naming the file; never an internal error or a traceback."""
    p = need(f"opensim-models-zoo/{name}.osim")
    mot = str(Z.synthetic_motion(p, name).file)
    runs = {
        "convert": ["convert", str(p), "-o", str(tmp_path / "m.urdf")],
        "id": ["id", str(p), mot, "-o", str(tmp_path / "id"), "--cutoff", "0"],
        "estimate": ["estimate", str(p), mot, "-o", str(tmp_path / "est"), "--no-plots", "-q", "--cutoff", "0"],
    }
    codes = {}
    for command, argv in runs.items():
        capsys.readouterr()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = main(argv)
        err = capsys.readouterr().err
        codes[command] = rc
        assert "Traceback" not in err and "internal error" not in err, (command, err)
        lines = [ln for ln in err.splitlines() if ln.startswith("cfmest: error:")]
        if rc == 0:
            assert not lines, (command, err)
        else:
            assert rc == 2 and len(lines) == 1 and name in lines[0], (command, rc, err)
    assert codes["convert"] == 0 and codes["id"] == 0, codes
    has_feet = bool(Model.from_osim(p).feet)
    assert (codes["estimate"] == 0) == has_feet, codes


def test_plug_in_gait_foot_markers_give_the_feet(rajagopal):
    """Rajagopal's feet carry CAL, MT5 and TOE markers (Plug-in-Gait, as OpenCap's calc/5meta/toe): heel = CAL,
    toe point = midway between MT5 (lateral) and TOE (second metatarsal head, medial)."""
    from cfmest.osim.model_file import read_osim

    markers = {m.name: m.location for m in read_osim(need(RAJAGOPAL)).markers}
    for side, s in (("right", "R"), ("left", "L")):
        g = rajagopal.feet[side].geometry
        assert np.array_equal(g.heel, markers[f"{s}CAL"])
        assert np.allclose(g.toe, 0.5 * (markers[f"{s}MT5"] + markers[f"{s}TOE"]), rtol=0, atol=1e-15)


def test_the_zoo_is_in_the_data_registry_with_its_checksums():
    """Every zoo model is found through the data function, and the local copy is the registered one (SHA-256), so
    that users elsewhere download the same files at the pinned commit."""
    import hashlib

    from cfmest.data import BASE_URL, registry, zoo_models

    names = {r.split("/", 1)[1] for r in zoo_models()}
    assert {"Rajagopal2016.osim", "gait10dof18musc_v30000.osim", "double_pendulum_v30501.osim", "arm26.osim"} <= names
    for rel in zoo_models():
        entry = registry()[rel]
        assert entry.origin and " " not in entry.origin and (BASE_URL + entry.origin).startswith("https://")
        p = need(rel)
        assert hashlib.sha256(p.read_bytes()).hexdigest() == entry.sha256, rel


def test_root_coordinates_are_the_pelvis_chain_only(gait_scaled, rajagopal):
    """The coordinates that place the whole model (no anatomical range) are the ground-pelvis joint's; the lumbar
    joint, the last branch in Pinocchio's depth-first order, is not among them."""
    from cfmest.motion.motion import root_coordinates

    pelvis = {f"pelvis_{n}" for n in ("tilt", "list", "rotation", "tx", "ty", "tz")}
    assert root_coordinates(gait_scaled) == pelvis
    assert root_coordinates(rajagopal) == pelvis
