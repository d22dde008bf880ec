"""OpenSim 3.x model files read without OpenSim: the upgrade to the 4.x layout against OpenSim 4.6.

The oracle is OpenSim itself in two ways: the model it writes after upgrading
a 3.x file (``opensim.Model(p).printToXML(q)``), which cfmest must read into
the same bodies, joints and coordinates; and its forward kinematics of the
original 3.x file, which cfmest's converted model must reproduce.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cfmest.errors import ModelError
from cfmest.model.model import Model
from cfmest.osim.model_file import read_osim
from cfmest.osim.upgrade import upgrade_to_v4
from conftest import need
from opensim_ref import body_transforms, coordinate_info, requires_opensim, total_mass

ZOO_3X = ["gait10dof18musc_v30000.osim", "double_pendulum_v30501.osim"]


def zoo(name: str) -> Path:
    return need(f"opensim-models-zoo/{name}")


def opensim_upgrade(p: Path, out: Path) -> Path:
    """The 4.x file OpenSim writes for a 3.x one."""
    import opensim

    opensim.Model(str(p)).printToXML(str(out))
    return out


# ---------------------------------------------------------------------------------------------
# A hand-written 3.x model: a chain through every joint type cfmest reads
# ---------------------------------------------------------------------------------------------

def _coord(name, default=0.0, rng=(-1.0, 1.0), locked=False, motion="rotational"):
    return (f'<Coordinate name="{name}"><motion_type>{motion}</motion_type><default_value>{default!r}</default_value>'
            f'<default_speed_value>0</default_speed_value><range>{rng[0]!r} {rng[1]!r}</range>'
            f'<clamped>false</clamped><locked>{str(locked).lower()}</locked>'
            '<prescribed_function /><prescribed>false</prescribed></Coordinate>')


def _fn(inner: str) -> str:
    return f"<function>{inner}</function>"


_SPLINE_X = "-1.3 -0.7 -0.1 0.4 0.9 1.6"
CUSTOM_AXES = [
    ("rotation1", "c_a", "0 0 1", _fn("<LinearFunction><coefficients> 1 0</coefficients></LinearFunction>")),
    ("rotation2", "c_a", "1 0 0", _fn(f"<SimmSpline><x>{_SPLINE_X}</x><y>-0.21 -0.1 {{v}} 0.07 0.15 0.1</y></SimmSpline>")),
    ("rotation3", "c_b", "0 1 0", '<LinearFunction name="function"><coefficients> -1 0.05</coefficients></LinearFunction>'),
    ("translation1", "c_a", "1 0 0", _fn(
        "<MultiplierFunction><function><SimmSpline>"
        f"<x>{_SPLINE_X}</x><y>-0.0032 0.00179 0.00411 0.0041 0.00212 -0.001</y>"
        "</SimmSpline></function><scale>1.14724</scale></MultiplierFunction>")),
    ("translation2", "c_a", "0 1 0", _fn(
        f"<NaturalCubicSpline><x>{_SPLINE_X}</x><y>-0.4226 -0.4082 -0.399 -0.3976 -0.3966 -0.3953</y></NaturalCubicSpline>")),
    ("translation3", "c_b", "0 0 1", _fn(
        "<PiecewiseLinearFunction><x>-0.6 0 0.6</x><y>0.01 -{v} 0.02</y></PiecewiseLinearFunction>")),
]

# (body, joint type, parent, coordinates, location_in_parent, orientation_in_parent, location, orientation)
CHAIN = [
    ("base", "FreeJoint", "ground",
     [_coord(f"base_r{i}", 0.01 * i) for i in range(3)]
     + [_coord(f"base_t{i}", 0.1 * i, (-2.0, 2.0), motion="translational") for i in range(3)],
     "0.1234567891 0.9876543219 -0.0555555555", "0.0123456789 -0.2345678901 0.3456789012", "", ""),
    ("b_pin", "PinJoint", "base", [_coord("q_pin", 0.2)],
     "-0.072437806 -0.067724738 0.08555243", "0.5 0 0", "0.00123456789 0.3 0", "0 0 0.777777777"),
    ("b_slide", "SliderJoint", "b_pin", [_coord("q_slide", 0.05, (-0.3, 0.3), motion="translational")],
     "0 -0.41234567 0", "0 0 1.5707963", "0 0 0", "0 0 0"),
    ("b_univ", "UniversalJoint", "b_slide", [_coord("q_u1"), _coord("q_u2")],
     "0.01 0.02 0.03", "0.1 0.2 0.3", "-0.01 -0.02 -0.03", "-0.3 0.2 -0.1"),
    ("b_ball", "BallJoint", "b_univ", [_coord("q_b1"), _coord("q_b2"), _coord("q_b3", locked=True, default=0.3)],
     "0.2 0 0", "0 0 0", "0 0.1 0", "0 0 0"),
    ("b_gimbal", "GimbalJoint", "b_ball", [_coord("q_g1"), _coord("q_g2"), _coord("q_g3")],
     "0 0.3 0", "0.25 0 0.25", "", ""),
    ("b_planar", "PlanarJoint", "b_gimbal",
     [_coord("q_p_rz"), _coord("q_p_tx", motion="translational"), _coord("q_p_ty", motion="translational")],
     "0 0 0.15", "0 0 0", "0 0 0", "0.1 0 0"),
    ("b_weld", "WeldJoint", "b_planar", [], "0.05 0.05 0.05", "0.3 0.3 0.3", "0 0 0", "0 0 0"),
    ("b_custom", "CustomJoint", "b_weld", [_coord("c_a", 0.1, (-1.2, 1.5)), _coord("c_b", 0.0, (-0.5, 0.5))],
     "0.0 -0.396 0.0", "0 0 0", "0 0 0", "0 0 0"),
]


def _inertia(k: int) -> str:
    if k == 3:  # no inertia elements at all: OpenSim's 3.x default (1 1 1 0 0 0)
        return ""
    six = (0.301234567 + 0.01 * k, 0.251234567, 0.201234567, 0.0112345678, -0.0123456789, 0.0134567891 * (k % 2))
    tags = ("inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz")
    return "".join(f"<{t}>{v!r}</{t}>" for t, v in zip(tags, six))


def chain_document(version: str = "30000", function_value: str = "0.0123457") -> str:
    """The chain as a 3.x file. ``function_value`` appears in two spline/piecewise-linear tables; with
    more than 6 digits the file OpenSim *prints* after upgrading no longer holds it exactly (OpenSim
    writes those tables with 6 significant digits), though OpenSim computes with all of them."""
    bodies = ['<Body name="ground"><mass>0</mass><mass_center>0 0 0</mass_center>'
              + "".join(f"<{t}>0</{t}>" for t in ("inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz"))
              + "<Joint /></Body>"]
    for k, (body, jtype, parent, coords, lip, oip, loc, ori) in enumerate(CHAIN):
        st = ""
        if jtype == "CustomJoint":
            st = "<SpatialTransform>" + "".join(
                f'<TransformAxis name="{n}"><coordinates>{c}</coordinates><axis>{a}</axis>'
                f"{f.replace('{v}', function_value)}</TransformAxis>"
                for n, c, a, f in CUSTOM_AXES) + "</SpatialTransform>"
        opt = lambda tag, v: f"<{tag}>{v}</{tag}>" if v else ""  # noqa: E731 - an absent element means zero
        joint = (f'<{jtype} name="j_{body}"><parent_body>{parent}</parent_body>'
                 f"{opt('location_in_parent', lip)}{opt('orientation_in_parent', oip)}"
                 f"{opt('location', loc)}{opt('orientation', ori)}"
                 f"<CoordinateSet><objects>{''.join(coords)}</objects><groups /></CoordinateSet>"
                 f"<reverse>false</reverse>{st}</{jtype}>")
        bodies.append(f'<Body name="{body}"><mass>{1.23456789 + k!r}</mass>'
                      f"<mass_center>{0.0123456789 * k!r} {-0.05 * k!r} 0.0333333333</mass_center>"
                      f"{_inertia(k)}<Joint>{joint}</Joint></Body>")
    markers = ('<MarkerSet><objects>'
               '<Marker name="m_custom"><body>b_custom</body><location>0.1 0.0123456789 -0.02</location><fixed>false</fixed></Marker>'
               '<Marker name="m_ground"><body>ground</body><location>1 2 3</location><fixed>false</fixed></Marker>'
               '</objects><groups /></MarkerSet>')
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<OpenSimDocument Version="{version}">'
            '<Model name="chain"><gravity>0 -9.80665 0</gravity>'
            f'<BodySet><objects>{"".join(bodies)}</objects><groups /></BodySet>'
            f'<ConstraintSet><objects /><groups /></ConstraintSet>{markers}</Model></OpenSimDocument>\n')


@pytest.fixture
def chain_file(tmp_path) -> Path:
    p = tmp_path / "chain_v30000.osim"
    p.write_text(chain_document())
    return p


# ---------------------------------------------------------------------------------------------
# Comparisons with OpenSim
# ---------------------------------------------------------------------------------------------

def assert_same_model(a, b):
    """Two OsimModels equal in everything the dynamics reads (to 1e-12)."""
    tol = 1e-12
    assert [x.name for x in a.bodies] == [x.name for x in b.bodies]
    for x, y in zip(a.bodies, b.bodies):
        assert x.mass == pytest.approx(y.mass, abs=tol), x.name
        np.testing.assert_allclose(x.com, y.com, atol=tol, err_msg=x.name)
        np.testing.assert_allclose(x.inertia, y.inertia, atol=tol, err_msg=x.name)
    np.testing.assert_array_equal(a.gravity, b.gravity)
    assert [(j.name, j.type, j.parent, j.child) for j in a.joints] == [(j.name, j.type, j.parent, j.child) for j in b.joints]
    for x, y in zip(a.joints, b.joints):
        np.testing.assert_allclose(x.X_parent_frame, y.X_parent_frame, atol=tol, err_msg=x.name)
        np.testing.assert_allclose(x.X_child_frame, y.X_child_frame, atol=tol, err_msg=x.name)
        assert x.coordinates == y.coordinates, x.name  # names, defaults, ranges, locked, clamped, motion types
        assert len(x.axes) == len(y.axes), x.name
        for u, w in zip(x.axes, y.axes):
            assert (u.kind, u.coordinate, u.function) == (w.kind, w.coordinate, w.function), (x.name, u.name)
            np.testing.assert_allclose(u.axis, w.axis, atol=tol)
    assert [(m.name, m.body) for m in a.markers] == [(m.name, m.body) for m in b.markers]
    for x, y in zip(a.markers, b.markers):
        np.testing.assert_array_equal(x.location, y.location)
    assert [(c.name, c.dependent, c.independent, c.function) for c in a.couplers] == \
        [(c.name, c.dependent, c.independent, c.function) for c in b.couplers]


def random_coordinates(model: Model, info: dict, n: int, seed: int) -> np.ndarray:
    """n rows of in-range coordinate values (locked coordinates at their defaults)."""
    rng = np.random.default_rng(seed)
    c = np.empty((n, len(model.coordinates)))
    for k, name in enumerate(model.coordinates):
        lo, hi = info[name]["range"]
        lo, hi = max(lo, -3.0), min(hi, 3.0)
        c[:, k] = info[name]["default"] if info[name]["locked"] else rng.uniform(lo, hi, n)
    return c


def pose_error(model: Model, osim_path: Path, c: np.ndarray) -> tuple[float, float]:
    """Worst position (m) and rotation (rad) difference of every body from OpenSim's FK of the file."""
    ref = body_transforms(osim_path, list(model.coordinates), c)
    worst_p = worst_r = 0.0
    for i in range(len(c)):
        P = model.body_placements(model.state(c[i]))
        for body, (R, p) in ref.items():
            worst_p = max(worst_p, float(np.abs(P[body].translation - p[i]).max()))
            worst_r = max(worst_r, float(np.abs(pin.log3(P[body].rotation.T @ R[i])).max()))
    return worst_p, worst_r


def rnea_error(m3: Model, m4: Model, c: np.ndarray, seed: int) -> float:
    """Worst |tau_3x - tau_4x| / max|tau_4x| over random speeds and accelerations."""
    rng = np.random.default_rng(seed)
    assert m3.coordinates == m4.coordinates
    num = den = 0.0
    for row in c:
        cd, cdd = rng.uniform(-2, 2, row.size), rng.uniform(-5, 5, row.size)
        taus = []
        for m in (m3, m4):
            q, v, a = m.state(row, cd, cdd)
            taus.append(np.array(pin.rnea(m.model, m.data, q, v, a)))
        num = max(num, float(np.abs(taus[0] - taus[1]).max()))
        den = max(den, float(np.abs(taus[1]).max()))
    return num / den


def check_against_opensim(p: Path, tmp_path: Path, seed: int = 0) -> dict:
    q = opensim_upgrade(p, tmp_path / (p.stem + "_by_opensim.osim"))
    assert ET.parse(q).getroot().get("Version") >= "40000"
    assert_same_model(read_osim(p), read_osim(q))
    m3, m4 = Model.from_osim(p), Model.from_osim(q)
    assert m3.total_mass == pytest.approx(total_mass(p), rel=1e-12)
    info = coordinate_info(p)
    assert set(info) == set(m3.coordinates)
    om = read_osim(p)
    for c in om.coordinates:  # what OpenSim makes of the 3.x coordinates
        assert info[c.name]["default"] == c.default and info[c.name]["range"] == c.range
        assert info[c.name]["locked"] == c.locked and info[c.name]["motion_type"] == c.motion_type, c.name
    c = random_coordinates(m3, info, 25, seed)
    worst_p, worst_r = pose_error(m3, p, c)
    rel = rnea_error(m3, m4, c, seed)
    assert worst_p <= 1e-9 and worst_r <= 1e-9, (worst_p, worst_r)
    assert rel <= 1e-9, rel
    return {"pose_m": worst_p, "pose_rad": worst_r, "rnea_rel": rel}


@requires_opensim
@pytest.mark.parametrize("name", ZOO_3X)
def test_zoo_3x_model_matches_opensim(name, tmp_path):
    figures = check_against_opensim(zoo(name), tmp_path)
    print(name, figures)


@requires_opensim
def test_every_joint_type_matches_opensim(chain_file, tmp_path):
    om = read_osim(chain_file)
    assert [j.type for j in om.joints] == [t for _, t, *_ in CHAIN]
    assert om.body("b_univ").inertia.trace() == pytest.approx(3.0)  # OpenSim's default for a 3.x body without inertia
    figures = check_against_opensim(chain_file, tmp_path, seed=1)
    print("chain", figures)


@requires_opensim
@pytest.mark.parametrize("version", ["20302", "20001"])
def test_2x_document_matches_opensim(version, tmp_path):
    """An OpenSim 2.x document (the chain saved with a 2.x Version) is read as OpenSim 4.6 reads it:
    the same model as the 4.x file OpenSim writes for it, poses and RNEA to 1e-9."""
    p = tmp_path / f"chain_v{version}.osim"
    p.write_text(chain_document(version=version))
    figures = check_against_opensim(p, tmp_path, seed=2)
    print(version, figures)


@requires_opensim
def test_function_tables_keep_all_their_digits(tmp_path):
    """OpenSim computes with every digit of a spline table (it rounds only when printing it)."""
    p = tmp_path / "chain_long.osim"
    p.write_text(chain_document(function_value="0.0123456789"))
    assert 0.0123456789 in read_osim(p).joints[-1].axes[1].function.y
    m = Model.from_osim(p)
    c = random_coordinates(m, coordinate_info(p), 10, 3)
    worst_p, worst_r = pose_error(m, p, c)
    assert worst_p <= 1e-9 and worst_r <= 1e-9, (worst_p, worst_r)


@requires_opensim
def test_rounding_is_opensims(chain_file, tmp_path):
    """Full precision differs from what OpenSim computes, by the 6-digit rounding of the offsets."""
    root = ET.parse(chain_file).getroot()
    exact = upgrade_to_v4(root, 30000, chain_file, opensim_rounding=False)
    f = tmp_path / "exact.osim"
    ET.ElementTree(exact).write(f)
    pin_frames = exact.find("Model/JointSet/objects/PinJoint/frames")
    assert pin_frames[0].findtext("translation").split() == ["-0.072437806", "-0.067724738", "0.08555243"]
    m = Model.from_osim(f)
    c = random_coordinates(m, coordinate_info(chain_file), 3, 2)
    worst_p, worst_r = pose_error(m, chain_file, c)
    print("full precision vs OpenSim", worst_p, worst_r)
    assert 1e-9 < max(worst_p, worst_r) < 1e-5


# ---------------------------------------------------------------------------------------------
# Coupler constraints and disabled constraints
# ---------------------------------------------------------------------------------------------

def coupler_document(scale: str = "2", disabled: str = "false", form: str = "wrapped") -> str:
    fn = "<LinearFunction><coefficients> 0.5 0.1</coefficients></LinearFunction>"
    prop = (f"<coupled_coordinates_function>{fn}</coupled_coordinates_function>" if form == "wrapped"
            else fn.replace("<LinearFunction>", '<LinearFunction name="coupled_coordinates_function">'))
    body = lambda name, parent, jt, coord, motion: (  # noqa: E731
        f'<Body name="{name}"><mass>1</mass><mass_center>0 -0.2 0</mass_center>'
        "<inertia_xx>0.1</inertia_xx><inertia_yy>0.1</inertia_yy><inertia_zz>0.1</inertia_zz>"
        "<inertia_xy>0</inertia_xy><inertia_xz>0</inertia_xz><inertia_yz>0</inertia_yz>"
        f'<Joint><{jt} name="j_{name}"><parent_body>{parent}</parent_body>'
        "<location_in_parent>0 -0.5 0</location_in_parent><orientation_in_parent>0 0 0</orientation_in_parent>"
        "<location>0 0 0</location><orientation>0 0 0</orientation>"
        f"<CoordinateSet><objects>{_coord(coord, 0.0, (-1.0, 1.0), motion=motion)}</objects></CoordinateSet>"
        f"<reverse>false</reverse></{jt}></Joint></Body>")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<OpenSimDocument Version="30000"><Model name="coupled">'
            '<BodySet><objects><Body name="ground"><mass>0</mass><Joint /></Body>'
            + body("a", "ground", "PinJoint", "q_ind", "rotational")
            + body("b", "a", "SliderJoint", "q_dep", "translational")
            + "</objects></BodySet><ConstraintSet><objects>"
            f'<CoordinateCouplerConstraint name="couple"><isDisabled>{disabled}</isDisabled>{prop}'
            "<independent_coordinate_names>q_ind</independent_coordinate_names>"
            f"<dependent_coordinate_name>q_dep</dependent_coordinate_name><scale_factor>{scale}</scale_factor>"
            "</CoordinateCouplerConstraint></objects></ConstraintSet></Model></OpenSimDocument>\n")


def opensim_dependent_value(p: Path, x: float) -> float:
    """q_dep after OpenSim assembles the model with q_ind = x."""
    import opensim

    model = opensim.Model(str(p))
    state = model.initSystem()
    model.getCoordinateSet().get("q_ind").setValue(state, x, True)
    return model.getCoordinateSet().get("q_dep").getValue(state)


@requires_opensim
def test_coupler_with_scale_factor_matches_opensim(tmp_path):
    p = tmp_path / "coupled.osim"
    p.write_text(coupler_document(scale="2"))
    (coupler,) = read_osim(p).couplers
    assert (coupler.independent, coupler.dependent) == ("q_ind", "q_dep")
    for x in (-0.6, 0.0, 0.45):
        expected = opensim_dependent_value(p, x)
        assert float(coupler.function(x)[0]) == pytest.approx(expected, abs=1e-8)
        assert expected == pytest.approx(2 * (0.5 * x + 0.1), abs=1e-8)  # OpenSim applies the scale factor


@requires_opensim
def test_disabled_constraint_is_not_enforced(tmp_path):
    p = tmp_path / "disabled.osim"
    p.write_text(coupler_document(disabled="true"))
    assert read_osim(p).couplers == ()
    q = opensim_upgrade(p, tmp_path / "q.osim")
    assert ET.parse(q).getroot().findtext(".//CoordinateCouplerConstraint/isEnforced").strip() == "false"
    assert read_osim(q).couplers == ()


@requires_opensim
def test_coupler_function_in_named_form_is_refused_as_opensim_does(tmp_path):
    p = tmp_path / "coupled.osim"
    p.write_text(coupler_document(form="named"))
    import opensim

    with pytest.raises(RuntimeError, match="no Function"):
        opensim.Model(str(p)).initSystem()
    with pytest.raises(ModelError, match="no coupled_coordinates_function .a <LinearFunction name="):
        read_osim(p)


def test_coupler_is_read_without_opensim(tmp_path):
    p = tmp_path / "coupled.osim"
    p.write_text(coupler_document(scale="3"))
    (coupler,) = read_osim(p).couplers
    assert float(coupler.function(0.2)[0]) == pytest.approx(3 * (0.5 * 0.2 + 0.1))


# ---------------------------------------------------------------------------------------------
# Structure, purity, and refusals (no OpenSim needed)
# ---------------------------------------------------------------------------------------------

def test_upgrade_structure_and_input_unchanged(chain_file):
    root = ET.parse(chain_file).getroot()
    before = ET.tostring(root)
    doc = upgrade_to_v4(root, 30000, chain_file)
    assert ET.tostring(root) == before  # a pure function of the tree
    model = doc.find("Model")
    assert doc.get("Version") == "40000"
    assert "ground" not in [b.get("name") for b in model.findall("BodySet/objects/Body")]
    assert model.find("Ground").get("name") == "ground"
    assert not model.findall("BodySet/objects/Body/Joint")
    pin_joint = model.find("JointSet/objects/PinJoint")
    assert pin_joint.findtext("socket_parent_frame") == "base_offset"
    assert pin_joint.findtext("socket_child_frame") == "b_pin_offset"
    frames = {f.get("name"): f for f in pin_joint.findall("frames/PhysicalOffsetFrame")}
    assert frames["base_offset"].findtext("socket_parent") == "/bodyset/base"
    assert frames["base_offset"].findtext("translation") == "-0.0724378 -0.0677247 0.0855524"  # OpenSim's 6 digits
    assert frames["b_pin_offset"].findtext("orientation") == "0 0 0.777778"
    # zero offsets still get their frames (as OpenSim 4.6 writes them)
    slide = {f.get("name"): f for f in model.findall("JointSet/objects/SliderJoint/frames/PhysicalOffsetFrame")}
    assert slide["b_slide_offset"].findtext("translation") == "0 0 0"
    free = model.find("JointSet/objects/FreeJoint")
    assert [f.findtext("socket_parent") for f in free.findall("frames/PhysicalOffsetFrame")] == ["/ground", "/bodyset/base"]
    assert free.find("CoordinateSet") is None and len(free.findall("coordinates/Coordinate")) == 6
    assert free.find("coordinates/Coordinate/motion_type") is None and free.find("reverse") is None
    body = model.find("BodySet/objects/Body[@name='b_pin']")
    assert body.find("inertia_xx") is None and body.findtext("inertia").split()[0] == "0.311235"
    ta = model.find("JointSet/objects/CustomJoint/SpatialTransform/TransformAxis[@name='translation1']")
    fn = ta.find("MultiplierFunction")
    assert fn.get("name") == "function" and fn.find("function/SimmSpline") is not None
    markers = {m.get("name"): m for m in model.findall("MarkerSet/objects/Marker")}
    assert markers["m_custom"].findtext("socket_parent_frame") == "/bodyset/b_custom"
    assert markers["m_ground"].findtext("socket_parent_frame") == "/ground"
    assert markers["m_custom"].find("body") is None


def test_4x_document_is_returned_unchanged(chain_file):
    root = ET.parse(chain_file).getroot()
    assert upgrade_to_v4(root, 40000, chain_file) is root


def _broken(tmp_path, text: str) -> Path:
    p = tmp_path / "broken.osim"
    p.write_text(text)
    return p


BROKEN = {
    "reverse": (lambda d: d.replace("<reverse>false</reverse>", "<reverse>true</reverse>", 1), "reversed"),
    "no parent": (lambda d: d.replace("<parent_body>base</parent_body>", ""), "has no <parent_body>"),
    "bad location": (lambda d: d.replace("0.01 0.02 0.03", "0.01 0.02"), "not 3 finite numbers"),
    "bad inertia": (lambda d: d.replace("<inertia_xx>0.301234567</inertia_xx>", "<inertia_xx>heavy</inertia_xx>"),
                    "is not a number"),
    "two joints": (lambda d: d.replace('<Joint><PinJoint name="j_b_pin">',
                                       '<Joint><WeldJoint name="extra"><parent_body>base</parent_body></WeldJoint>'
                                       '<PinJoint name="j_b_pin">'), "2 joints"),
    "self joint": (lambda d: d.replace("<parent_body>base</parent_body>", "<parent_body>b_pin</parent_body>"),
                   "to itself"),
    "unknown function element": (lambda d: d.replace("<function><SimmSpline>", "<Function><SimmSpline>", 1)
                                 .replace("</SimmSpline></function>", "</SimmSpline></Function>", 1), "<Function>"),
    "too old": (lambda d: d.replace('Version="30000"', 'Version="10600"'), "older than OpenSim 2.0"),
    "4.0 pre-release": (lambda d: d.replace('Version="30000"', 'Version="30510"'), "pre-release model format"),
    "ground with joint": (lambda d: d.replace("<Joint /></Body>", '<Joint><WeldJoint name="g"><parent_body>base'
                                              "</parent_body></WeldJoint></Joint></Body>", 1), "ground body has a joint"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_3x_documents_are_refused_in_one_line(case, tmp_path):
    edit, words = BROKEN[case]
    text = chain_document()
    broken = edit(text)
    assert broken != text
    p = _broken(tmp_path, broken)
    with pytest.raises(ModelError) as err:
        read_osim(p)
    assert words in err.value.message and "\n" not in str(err.value)
    assert err.value.path == str(p)


def test_coupler_without_function_is_refused(tmp_path):
    text = coupler_document()
    text = text[: text.index("<coupled_coordinates_function>")] + text[text.index("</coupled_coordinates_function>") + 31:]
    with pytest.raises(ModelError, match="no coupled_coordinates_function"):
        read_osim(_broken(tmp_path, text))


def test_zoo_3x_is_read_without_opensim():
    """The upgrade is plain XML work: the 3.x gait model's structure, with no OpenSim call."""
    om = read_osim(zoo(ZOO_3X[0]))
    assert len(om.joints) == 12 and len(om.bodies) == 12 and len(om.markers) == 39
    assert "ground" not in [b.name for b in om.bodies]
    assert om.joints[0].parent == "ground" and om.joints[0].child == "pelvis"
    assert {m.body for m in om.markers} <= {b.name for b in om.bodies}
