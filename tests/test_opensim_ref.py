"""Tests of the OpenSim reference helper (tests/opensim_ref.py).

Besides checking the helper, these tests pin down OpenSim conventions that the
URDF converter relies on: the composition of CustomJoint transforms, offset
frame orientations, and how SimmSpline behaves at and beyond its knots.
"""
from __future__ import annotations

import importlib.util
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import opensim_ref as ref
from opensim_ref import requires_opensim

TRIAL = "opensim-gait2354-subject01"

KNEE_X = [-2.0944, -1.74533, -1.39626, -1.0472, -0.698132, -0.349066, -0.174533,
          0.197344, 0.337395, 0.490178, 1.52146, 2.0944]
KNEE_Y = [-0.0032, 0.00179, 0.00411, 0.0041, 0.00212, -0.001, -0.0031,
          -0.005227, -0.005435, -0.005574, -0.005435, -0.00525]


def _spline_xml(x, y, tag="SimmSpline") -> str:
    join = lambda v: " ".join(repr(float(a)) for a in v)  # noqa: E731
    return f"<{tag}><x>{join(x)}</x><y>{join(y)}</y></{tag}>"


def _data(name: str) -> Path:
    from cfmest.data import data_path
    from cfmest.errors import DataNotFoundError

    try:
        return data_path(f"{TRIAL}/{name}")
    except DataNotFoundError as exc:
        from conftest import no_data  # skip, or fail under CFMEST_REQUIRE_DATA

        no_data(exc)


def _read_table(path: Path) -> tuple[list[str], np.ndarray, bool]:
    """Minimal .sto/.mot reader: (labels, data, in_degrees)."""
    lines = Path(path).read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    in_degrees = any(line.replace(" ", "").lower() == "indegrees=yes" for line in lines[:end])
    labels = [s.strip() for s in lines[end + 1].split("\t")]
    data = np.array([[float(v) for v in line.split()] for line in lines[end + 2:] if line.strip()])
    return labels, data, in_degrees


def _ik_in_si(model: Path, mot: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    labels, data, in_degrees = _read_table(mot)
    info = ref.coordinate_info(model)
    names = [n for n in labels[1:] if n in info]
    q = data[:, [labels.index(n) for n in names]]
    if in_degrees:
        rot = [info[n]["motion_type"] == "rotational" for n in names]
        q[:, rot] = np.deg2rad(q[:, rot])
    return names, data[:, 0], q


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _h(rot, p) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = p
    return out


# --- the helper without OpenSim -------------------------------------------------


def test_flags_have_the_documented_types():
    assert isinstance(ref.HAVE_OPENSIM, bool)
    assert isinstance(requires_opensim, pytest.MarkDecorator)


def test_module_imports_and_refuses_politely_without_opensim(monkeypatch):
    monkeypatch.setitem(sys.modules, "opensim", None)  # makes `import opensim` raise ImportError
    spec = importlib.util.spec_from_file_location("_opensim_ref_without", Path(ref.__file__))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.HAVE_OPENSIM is False
    assert mod.requires_opensim.args[0] is True
    with pytest.raises(RuntimeError, match="opensim"):
        mod.function_values("<Constant><value>1</value></Constant>", [0.0])
    with pytest.raises(RuntimeError, match="opensim"):
        mod.total_mass("model.osim")


# --- functions ------------------------------------------------------------------


@requires_opensim
def test_simm_spline_knots_continuity_and_extrapolation():
    xml = _spline_xml(KNEE_X, KNEE_Y)
    x, y = np.array(KNEE_X), np.array(KNEE_Y)
    f, df, ddf = ref.function_values(xml, x)
    np.testing.assert_allclose(f, y, atol=1e-15)  # interpolates the knots

    # C2 at interior knots: value, slope and curvature agree either side.
    e = 1e-8
    fl, dfl, ddfl = ref.function_values(xml, x - e)
    fr, dfr, ddfr = ref.function_values(xml, x + e)
    np.testing.assert_allclose(fr, fl, atol=1e-9)
    np.testing.assert_allclose(dfr, dfl, atol=1e-8)
    np.testing.assert_allclose(ddfr[1:-1], ddfl[1:-1], atol=1e-6)

    # Curvature is linear in each interval; its slope (the third derivative) in
    # the end intervals is that of the cubic through the first / last 4 knots.
    third = (ddfl[1:] - ddf[:-1]) / np.diff(x)
    assert third[0] == pytest.approx(6 * np.polyfit(x[:4], y[:4], 3)[0], rel=1e-5)
    assert third[-1] == pytest.approx(6 * np.polyfit(x[-4:], y[-4:], 3)[0], rel=1e-5)

    # Outside [x0, xn]: straight line with the end slope, zero curvature. The
    # curvature therefore jumps at the end knots, where OpenSim reports the
    # inside value.
    xo = np.array([-3.0, -2.5, x[0] - 1e-9, x[-1] + 1e-9, 2.5, 3.0])
    fo, dfo, ddfo = ref.function_values(xml, xo)
    left, right = xo < x[0], xo > x[-1]
    np.testing.assert_allclose(fo[left], f[0] + df[0] * (xo[left] - x[0]), atol=1e-12)
    np.testing.assert_allclose(fo[right], f[-1] + df[-1] * (xo[right] - x[-1]), atol=1e-12)
    np.testing.assert_allclose(dfo[left], df[0], atol=1e-12)
    np.testing.assert_allclose(dfo[right], df[-1], atol=1e-12)
    np.testing.assert_array_equal(ddfo, 0.0)
    assert abs(ddf[0]) > 1e-3 and abs(ddf[-1]) > 1e-4


@requires_opensim
def test_other_function_types():
    x = np.array([-1.0, 0.5, 1.5, 4.0])
    f, df, ddf = ref.function_values("<Constant><value>2.5</value></Constant>", x)
    np.testing.assert_array_equal(f, 2.5)
    np.testing.assert_array_equal(df, 0.0)

    f, df, ddf = ref.function_values("<LinearFunction><coefficients> 2 1</coefficients></LinearFunction>", x)
    np.testing.assert_allclose(f, 2 * x + 1)  # coefficients: slope, intercept
    np.testing.assert_allclose(df, 2.0)

    f, df, ddf = ref.function_values("<PolynomialFunction><coefficients>1 2 3</coefficients></PolynomialFunction>", x)
    np.testing.assert_allclose(f, x**2 + 2 * x + 3)  # highest power first
    np.testing.assert_allclose(df, 2 * x + 2)
    np.testing.assert_allclose(ddf, 2.0)

    f, df, ddf = ref.function_values(_spline_xml([0, 1, 2], [0, 1, 3], "PiecewiseLinearFunction"), x)
    np.testing.assert_allclose(f, [-1.0, 0.5, 2.0, 7.0])  # extrapolates the end segments
    np.testing.assert_allclose(df, [1.0, 1.0, 2.0, 2.0])

    # A MultiplierFunction, wrapped in its property element as in a TransformAxis.
    inner = _spline_xml(KNEE_X, KNEE_Y)
    wrapped = f"<function><MultiplierFunction name='function'><function>{inner}</function><scale>1.14724</scale></MultiplierFunction></function>"
    got = np.array(ref.function_values(wrapped, x))
    np.testing.assert_allclose(got, 1.14724 * np.array(ref.function_values(inner, x)), rtol=1e-12)

    # NaturalCubicSpline is an old name: OpenSim builds a SimmSpline from it.
    natural = _spline_xml([0, 1, 2, 3], [0, 1, 0, 1], "NaturalCubicSpline")
    assert ref.function_type(natural) == "SimmSpline"
    np.testing.assert_array_equal(
        ref.function_values(natural, x), ref.function_values(_spline_xml([0, 1, 2, 3], [0, 1, 0, 1]), x)
    )

    with pytest.raises(ValueError):
        ref.function_values("<Body name='b'><mass>1</mass></Body>", x)  # not a Function
    with pytest.raises(ValueError):
        ref.function_values("<NoSuchThing><a/><b/></NoSuchThing>", x)


# --- models ---------------------------------------------------------------------


@requires_opensim
def test_coordinate_info_mass_and_com():
    model = _data("subject01_simbody_adjusted.osim")
    info = ref.coordinate_info(model)
    assert len(info) == 23
    assert info["pelvis_tx"]["motion_type"] == "translational"
    assert info["knee_angle_r"] == {
        "motion_type": "rotational", "default": 0.0, "range": (-2.0943951, 0.17453293),
        "locked": False, "clamped": False, "joint": "knee_r",
    }
    assert info["pelvis_ty"]["default"] == pytest.approx(1.015)

    # Mass and centre of mass against the file's own body masses and mass centres.
    bodies = {b.get("name"): b for b in ET.parse(model).getroot().iter("Body")}
    masses = {n: float(b.find("mass").text) for n, b in bodies.items()}
    centres = {n: np.array(b.find("mass_center").text.split(), float) for n, b in bodies.items()}
    assert ref.total_mass(model) == pytest.approx(sum(masses.values()), rel=1e-12)

    names = ["pelvis_tilt", "hip_flexion_r", "knee_angle_l", "lumbar_extension", "pelvis_tz"]
    q = np.array([[0.1, 0.5, -1.0, -0.3, 0.2], [-0.2, -0.4, -0.2, 0.1, -0.1]])
    poses = ref.body_transforms(model, names, q)
    assert set(poses) == set(bodies)
    expected = sum(masses[n] * (np.einsum("kij,j->ki", R, centres[n]) + p) for n, (R, p) in poses.items())
    np.testing.assert_allclose(ref.com_position(model, names, q), expected / sum(masses.values()), atol=1e-12)


@requires_opensim
def test_ground_pelvis_is_translation_in_ground_then_body_fixed_zxy():
    model = _data("subject01_simbody_adjusted.osim")
    names = ["pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz"]
    q = np.array([[0.3, -0.2, 0.5, 0.1, 0.9, -0.25], [-0.7, 0.4, -1.1, -0.3, 1.2, 0.6]])
    poses = ref.body_transforms(model, names, q, ["pelvis", "ground"])
    R, p = poses["pelvis"]
    for k, (tilt, lst, rot, tx, ty, tz) in enumerate(q):
        # Axes of rotation1..3 are z, x, y: body-fixed sequence R = Rz Rx Ry.
        np.testing.assert_allclose(R[k], _rz(tilt) @ _rx(lst) @ _ry(rot), atol=1e-14)
        assert np.abs(R[k] - _ry(rot) @ _rx(lst) @ _rz(tilt)).max() > 0.1  # not space-fixed
        # Translations along the parent's (ground's) x, y, z, not rotated.
        np.testing.assert_allclose(p[k], [tx, ty, tz], atol=1e-14)
    np.testing.assert_array_equal(poses["ground"][0], np.broadcast_to(np.eye(3), (2, 3, 3)))


@requires_opensim
def test_knee_is_parent_offset_translation_rotation_child_offset(tmp_path):
    """tibia = femur * X_parent_offset * Trans(t(q)) * Rz(q) * inverse(X_child_offset)."""
    source = _data("subject01_simbody_adjusted.osim")
    tree = ET.parse(source)
    knee = next(j for j in tree.iter("CustomJoint") if j.get("name") == "knee_r")
    frames = {f.get("name"): f for f in knee.iter("PhysicalOffsetFrame")}
    # The offsets are identity in the file; make them general to test the composition.
    po_t, po_o = np.array([0.01, -0.02, 0.03]), np.array([0.1, -0.2, 0.3])
    co_t, co_o = np.array([-0.015, 0.04, 0.005]), np.array([-0.25, 0.15, 0.05])
    for name, (t, o) in {"femur_r_offset": (po_t, po_o), "tibia_r_offset": (co_t, co_o)}.items():
        frames[name].find("translation").text = " ".join(map(repr, t.tolist()))
        frames[name].find("orientation").text = " ".join(map(repr, o.tolist()))
    model = tmp_path / "knee_offsets.osim"
    tree.write(model, encoding="UTF-8", xml_declaration=True)

    axes = {a.get("name"): a for a in knee.iter("TransformAxis")}
    assert axes["rotation1"].find("axis").text.split() == ["0", "0", "1"]
    fx = ET.tostring(axes["translation1"].find("MultiplierFunction"), encoding="unicode")
    fy = ET.tostring(axes["translation2"].find("MultiplierFunction"), encoding="unicode")

    names = ["hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "pelvis_tilt", "pelvis_tx"]
    knee_q = np.array([-1.9, -1.2, -0.6, -0.1, 0.0, 0.1])
    q = np.column_stack([np.full((6, 3), [0.4, -0.1, 0.2]), knee_q, np.full((6, 2), [0.1, 0.3])])
    offset = "/jointset/knee_r/femur_r_offset"
    poses = ref.body_transforms(model, names, q, ["femur_r", "tibia_r", offset])
    (Rf, pf), (Rt, pt), (Ro, _) = poses["femur_r"], poses["tibia_r"], poses[offset]

    # Offset frame orientation is a body-fixed x-y-z sequence: Rx Ry Rz.
    x_po = _h(_rx(po_o[0]) @ _ry(po_o[1]) @ _rz(po_o[2]), po_t)
    x_co = _h(_rx(co_o[0]) @ _ry(co_o[1]) @ _rz(co_o[2]), co_t)
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", Rf, Ro), np.broadcast_to(x_po[:3, :3], (6, 3, 3)), atol=1e-14)

    tx, ty = ref.function_values(fx, knee_q)[0], ref.function_values(fy, knee_q)[0]
    for k, angle in enumerate(knee_q):
        trans = _h(np.eye(3), [tx[k], ty[k], 0.0])
        rot = _h(_rz(angle), np.zeros(3))
        expected = _h(Rf[k], pf[k]) @ x_po @ trans @ rot @ np.linalg.inv(x_co)
        np.testing.assert_allclose(_h(Rt[k], pt[k]), expected, atol=1e-14)
        swapped = _h(Rf[k], pf[k]) @ x_po @ rot @ trans @ np.linalg.inv(x_co)
        if abs(angle) > 0.05:
            assert np.abs(swapped - expected).max() > 1e-3  # the order matters


@requires_opensim
def test_body_transforms_of_a_whole_trial_is_quick_and_sane():
    model, mot = _data("subject01_simbody_adjusted.osim"), _data("subject01_walk1_ik.mot")
    names, _, q = _ik_in_si(model, mot)
    assert q.shape == (73, 23)
    start = time.perf_counter()
    poses = ref.body_transforms(model, names, q)
    com = ref.com_position(model, names, q)
    elapsed = time.perf_counter() - start
    assert elapsed < 10.0, f"body_transforms + com_position took {elapsed:.1f} s"
    R, p = poses["pelvis"]
    np.testing.assert_allclose(p, q[:, [names.index(n) for n in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]], atol=1e-12)
    for rot, _ in poses.values():
        np.testing.assert_allclose(np.einsum("kji,kjl->kil", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    assert com.shape == (73, 3)
    assert np.all(np.abs(com - p).max(axis=0) < 0.3)  # the COM stays near the pelvis


@requires_opensim
def test_inverse_dynamics_reproduces_opensim46_reference(tmp_path, monkeypatch):
    model = _data("subject01_simbody.osim")
    mot = _data("subject01_walk1_ik.mot")
    loads = _data("subject01_walk1_grf.xml")
    _data("subject01_walk1_grf.mot")  # the loads' data file, beside the XML
    reference = _data("inverse_dynamics_opensim46.sto")
    monkeypatch.chdir(tmp_path)  # the loads' relative <datafile> must not depend on the cwd

    start = time.perf_counter()
    out = ref.inverse_dynamics(model, mot, loads, lowpass_hz=6.0, out_dir=tmp_path / "id")
    elapsed = time.perf_counter() - start
    assert elapsed < 20.0, f"inverse_dynamics took {elapsed:.1f} s"
    assert out == tmp_path / "id" / "inverse_dynamics.sto" and out.is_file()

    labels, got, _ = _read_table(out)
    ref_labels, want, _ = _read_table(reference)
    assert labels == ref_labels and got.shape == want.shape == (73, 24)
    np.testing.assert_allclose(got[:, 0], want[:, 0], atol=1e-6)
    span = np.ptp(want[:, 1:], axis=0)
    err = np.abs(got[:, 1:] - want[:, 1:]).max(axis=0)
    knee = labels.index("knee_angle_r_moment") - 1
    assert err[knee] <= 0.01 * span[knee]
    assert np.all(err <= 0.01 * span + 1e-9)
    assert not list(tmp_path.glob("opensim.log"))  # the log file sink is off
