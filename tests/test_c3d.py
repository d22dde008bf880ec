"""Force plates from a C3D file (cfmest.osim.c3d) against what our .mot writer makes of them and against
AddBiomechanics' .mot of the same trial (the data folder's addbiomechanics-sprinter-c3d: a lab's C3D with
eight type-2 plates, 1500 Hz analog, Z up, mm)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import need

from cfmest.errors import InputError
from cfmest.osim.c3d import lab_to_model, read_c3d_plates, write_plates_mot

SPRINT = "addbiomechanics-sprinter-c3d"
#: AddBiomechanics wrote its .mot from the marker frame 2 on (its time 0), at the marker rate (250 Hz)
AB_FIRST_SAMPLE = 12


def _plates():
    pytest.importorskip("ezc3d")
    return read_c3d_plates(need(f"{SPRINT}/JA1Gait35.c3d"))


def _read_mot(path):
    """``(time, {label: column})`` of a .mot, read independently of cfmest."""
    lines = path.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    labels = lines[k + 1].split("\t")
    rows = np.array([[float(x) for x in ln.split("\t")] for ln in lines[k + 2:] if ln.strip()])
    return rows[:, 0], {name: rows[:, j] for j, name in enumerate(labels)}


def _six_digits(x):
    """Half a unit of the 6th significant digit of each value (how AddBiomechanics printed them)."""
    a = np.abs(x)
    with np.errstate(divide="ignore"):
        e = np.where(a > 0, np.floor(np.log10(np.where(a > 0, a, 1.0))), 0.0)
    return 0.5 * 10.0 ** (e - 5) * 1.001 + 1e-9


def test_lab_to_model_is_a_rotation_taking_up_to_up():
    for a in range(3):
        for b in range(3):
            for sa in (1, -1):
                for sb in (1, -1):
                    lab, mod = np.eye(3)[a] * sa, np.eye(3)[b] * sb
                    R = lab_to_model(lab, mod)
                    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
                    assert np.allclose(R @ lab, mod)
    # a Z-up lab and a Y-up model: (x, y, z)_model = (y, z, x)_lab
    np.testing.assert_array_equal(lab_to_model((0, 0, 1)) @ [1, 2, 3], [2, 3, 1])
    with pytest.raises(InputError, match="not along x, y or z"):
        lab_to_model((0, 1, 1))


def test_plates_read_as_the_file_gives_them():
    plates = _plates()
    assert list(plates) == [f"ground_force_{n}" for n in range(1, 9)]
    w = plates["ground_force_2"]
    assert w.body == "" and len(w.time) == 1944 and w.time[1] == pytest.approx(1 / 1500)
    peak = int(np.argmax(w.force[:, 1]))
    assert w.force[peak, 1] > 2000  # vertical up (model +Y), N
    assert abs(w.point[peak, 1]) < 1e-9  # on the plate surface, the ground plane
    assert -3.607 <= w.point[peak, 0] <= -1.805 and 0 <= w.point[peak, 2] <= 0.6  # inside plate 2's corners, m
    assert np.max(np.abs(w.torque[:, [0, 2]])) < 1e-9 < np.max(np.abs(w.torque[:, 1]))  # about the vertical
    assert np.isfinite(w.point).all() and np.isfinite(w.torque).all()


def test_plates_equal_what_our_mot_writer_makes_of_them(tmp_path):
    """read_c3d_plates -> write_plates_mot -> the plain GRF reader: the same plates within 1e-6 N
    (1e-9 m, 1e-6 N m)."""
    from cfmest.osim.loads import read_grf_plates

    plates = _plates()
    out = tmp_path / "plates.mot"
    write_plates_mot(out, plates)
    back = read_grf_plates(out)
    assert list(back) == list(plates)
    for name, w in plates.items():
        np.testing.assert_array_equal(back[name].time, w.time)
        assert np.max(np.abs(back[name].force - w.force)) <= 1e-6, name
        assert np.max(np.abs(back[name].point - w.point)) <= 1e-9, name
        assert np.max(np.abs(back[name].torque - w.torque)) <= 1e-6, name


def test_plates_equal_addbiomechanics_mot_within_its_resampling():
    """AddBiomechanics' .mot of the trial is our plates at every 6th analog sample (its 250 Hz) from
    sample 12 on (its time 0 = the C3D's 8 ms), to the 6 significant digits it printed: forces,
    centres of pressure and free moments, the unloaded plates zero in both; no other offset fits."""
    plates = _plates()
    t, cols = _read_mot(need(f"{SPRINT}/JA1Gait35_grf.mot"))
    assert np.allclose(np.diff(t), 0.004)

    def worst(first):
        idx = np.minimum(first + 6 * np.arange(len(t)), 1943)  # (an offset past the end is a misfit anyway)
        out = 0.0
        for n in range(1, 9):
            w = plates[f"ground_force_{n}"]
            for key, ours in (("v", w.force), ("p", w.point), ("m", w.torque)):
                ab = np.column_stack([cols[f"ground_force_{n}_{key}{a}"] for a in "xyz"])
                loaded = np.column_stack([cols[f"ground_force_{n}_vy"]] * 3) > 0
                err = np.abs(ours[idx] - ab) / _six_digits(ab)
                out = max(out, float(np.max(np.where(loaded | (key == "v"), err, 0.0))))
        return out

    assert worst(AB_FIRST_SAMPLE) <= 1.0
    assert all(worst(k) > 100 for k in range(24) if k != AB_FIRST_SAMPLE)


def test_plates_assigned_to_the_feet_as_the_mot_of_them(tmp_path):
    """The C3D's plates go to the feet exactly as the plain GRF .mot of them does, stance by stance,
    alternately right and left (a sprint over plates 2, 4, 7, 8). The trial's own model has a
    ConstantCurvatureJoint spine that cfmest does not read: its IK drives the OpenCap subject's model
    (the same coordinate names for the legs), which puts the feet within cm of the trial's."""
    from cfmest.app.pipeline import measured_at_frames
    from cfmest.model.model import Model
    from cfmest.osim.storage import read_storage

    pytest.importorskip("ezc3d")
    c3d = need(f"{SPRINT}/JA1Gait35.c3d")
    m = Model.from_osim(need("opencap-subject4-tasks/model.osim"))
    ik = read_storage(need(f"{SPRINT}/JA1Gait35_ik.mot"))
    c = np.column_stack([ik.data[:, ik.columns.index(n)] if n in ik.columns else np.full(len(ik.time), d)
                         for n, d in zip(m.coordinates, m.cmap.defaults)])
    times = ik.time + AB_FIRST_SAMPLE / 1500  # the IK's time 0 is the C3D's 8 ms
    mot = tmp_path / "plates.mot"
    write_plates_mot(mot, read_c3d_plates(c3d))
    got = {}
    for src in (c3d, mot):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got[src] = measured_at_frames(m, src, times, q=m.state(c))
        text = " ".join(str(w.message) for w in caught)
        assert ("ground_force_2 0.356-0.472 s -> right; ground_force_4 0.584-0.696 s -> left; "
                "ground_force_7 0.816-0.932 s -> right; ground_force_8 1.040-1.156 s -> left") in text
    for side in ("left", "right"):
        np.testing.assert_array_equal(got[c3d][0][side], got[mot][0][side])
        np.testing.assert_array_equal(got[c3d][1][side], got[mot][1][side])
        assert got[c3d][0][side][:, 1].max() > 2000


def test_read_measured_loads_dispatches_c3d():
    from cfmest.osim.loads import read_measured_loads

    pytest.importorskip("ezc3d")
    loads = read_measured_loads(need(f"{SPRINT}/JA1Gait35.c3d"))
    assert loads.grf and loads.document is None and len(loads.wrenches) == 8


@pytest.mark.parametrize("content", [b"", b"not a c3d file at all\n" * 20, bytes(range(256)) * 8])
def test_bad_c3d_is_refused_in_one_line(content, tmp_path):
    pytest.importorskip("ezc3d")
    p = tmp_path / "bad.c3d"
    p.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_c3d_plates(p)
    assert err.value.path == str(p) and "\n" not in str(err.value)
    assert p.read_bytes() == content  # never changed


def test_missing_c3d_file_is_refused(tmp_path):
    pytest.importorskip("ezc3d")
    with pytest.raises(InputError, match="no such C3D file"):
        read_c3d_plates(tmp_path / "none.c3d")


def test_without_ezc3d_the_message_says_how_to_install(monkeypatch, tmp_path):
    import sys

    from cfmest.extras import MissingExtraError

    monkeypatch.setitem(sys.modules, "ezc3d", None)  # import ezc3d raises ImportError
    with pytest.raises(MissingExtraError, match=r'cfmest\[c3d\]'):
        read_c3d_plates(tmp_path / "x.c3d")
