"""Every joint type, axis function, offset frame and coupler the OpenSim reader claims,
checked against OpenSim's own forward kinematics on small synthetic models.

The trial models use only CustomJoint, PinJoint and WeldJoint, so the rest of
what :mod:`cfmest.osim.model_file` and :mod:`cfmest.model.convert` accept is exercised here.
Each model is built with the ``opensim`` API and written with ``printToXML``;
most are

    ground --J--> base --J--> link --Pin--> calcn_l --Weld--> toes_l
                                   \\-Pin--> calcn_r --Weld--> toes_r

with the joint under test ``J`` used twice (once with ground as parent, once
between two bodies); one more chains every joint type. All offset frames have
random translations *and* orientations on both sides, and all bodies random
masses, centres of mass and full inertia tensors (products included). At 20
random coordinate values within their ranges every body's world pose from
cfmest (URDF → Pinocchio, both in memory and through the written URDF and
sidecar) must equal OpenSim's to 1e-9 m / 1e-9 rad; so must the whole-body
spatial inertia in ground, the total mass (to 1e-12 relative) and each
coordinate's motion type.

Coupled coordinates: cfmest computes a coupler's dependent coordinate, so it
is not one of ``Model.coordinates``; OpenSim is given it explicitly, evaluated
by OpenSim's own copy of the coupler function (and its constraint error is
checked to be zero).

A TransformAxis without a ``<function>`` does not move in OpenSim 4, even when
it names a coordinate (the property's default is ``Constant(0)``).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from cfmest.model.convert import convert, write_urdf
from cfmest.errors import ModelError
from cfmest.model.model import Model
from opensim_ref import HAVE_OPENSIM, body_transforms, coordinate_info, requires_opensim, total_mass

if HAVE_OPENSIM:
    import opensim

pytestmark = requires_opensim

N_SAMPLES = 20
TOL_P = 1e-9  # m
TOL_R = 1e-9  # rad
ROT_RANGE = (-1.2, 1.2)  # rad; away from the gimbal lock of X-Y-Z sequences
TRA_RANGE = (-0.4, 0.4)  # m


# ---------------------------------------------------------------------------------- model building
def _vec3(v) -> "opensim.Vec3":
    return opensim.Vec3(*(float(x) for x in v))


def _owned(f):
    """Hand an ``opensim.Function`` to a setter that takes ownership of it (else Python frees it twice)."""
    f.thisown = False
    return f


def _spline(x, y) -> "opensim.SimmSpline":
    s = opensim.SimmSpline()
    for xi, yi in zip(x, y):
        s.addPoint(float(xi), float(yi))
    return s


class _Builder:
    """A small OpenSim model with random inertias and offset frames."""

    def __init__(self, name: str, seed: int):
        self.rng = np.random.default_rng(seed)
        self.model = opensim.Model()
        self.model.setName(name)
        self.bodies = {"ground": self.model.getGround()}

    def body(self, name: str):
        rng = self.rng
        # a valid inertia: random principal moments obeying the triangle inequality, random principal axes
        moments = rng.uniform(0.02, 0.04, 3)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        I = Q @ np.diag(moments) @ Q.T
        b = opensim.Body(name, float(rng.uniform(0.5, 8.0)), _vec3(rng.uniform(-0.2, 0.2, 3)),
                         opensim.Inertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))
        self.model.addBody(b)
        self.bodies[name] = b
        return b

    def _offsets(self):
        r = self.rng
        return (_vec3(r.uniform(-0.3, 0.3, 3)), _vec3(r.uniform(-np.pi, np.pi, 3)),
                _vec3(r.uniform(-0.3, 0.3, 3)), _vec3(r.uniform(-np.pi, np.pi, 3)))

    def _coordinates(self, joint, kinds):
        for i, kind in enumerate(kinds):
            c = joint.upd_coordinates(i)
            c.setName(f"{joint.getName()}_q{i}")
            lo, hi = ROT_RANGE if kind == "r" else TRA_RANGE
            c.setRangeMin(lo)
            c.setRangeMax(hi)
            c.setDefaultValue(float(self.rng.uniform(lo, hi)))

    def joint(self, jtype: str, name: str, parent: str, child: str, kinds: str = "", *extra):
        """A joint of a predefined type; ``kinds`` is "r"/"t" per coordinate (for ranges)."""
        pl, po, cl, co = self._offsets()
        j = getattr(opensim, jtype)(name, self.bodies[parent], pl, po, self.bodies[child], cl, co, *extra)
        assert j.numCoordinates() == len(kinds), (jtype, j.numCoordinates())
        self._coordinates(j, kinds)
        self.model.addJoint(j)
        return j

    def custom(self, name: str, parent: str, child: str, axes, kinds: str):
        """A CustomJoint; ``axes`` has six ``(axis, coordinate indices, opensim.Function | None)``."""
        st = opensim.SpatialTransform()
        for i, (axis, cidx, fn) in enumerate(axes):
            ta = st.updTransformAxis(i)
            ta.setAxis(_vec3(axis))
            names = opensim.ArrayStr()
            for k in cidx:
                names.append(f"{name}_q{k}")
            ta.setCoordinateNames(names)
            if fn is not None:
                ta.setFunction(_owned(fn))
        pl, po, cl, co = self._offsets()
        j = opensim.CustomJoint(name, self.bodies[parent], pl, po, self.bodies[child], cl, co, st)
        j.finalizeFromProperties()  # makes the coordinates named in the spatial transform
        assert j.numCoordinates() == len(kinds), (name, j.numCoordinates())
        self._coordinates(j, kinds)
        self.model.addJoint(j)
        return j

    def coupler(self, name: str, dependent: str, independent: str, fn):
        cc = opensim.CoordinateCouplerConstraint()
        cc.setName(name)
        names = opensim.ArrayStr()
        names.append(independent)
        cc.setIndependentCoordinateNames(names)
        cc.setDependentCoordinateName(dependent)
        cc.setFunction(_owned(fn))
        self.model.addConstraint(cc)

    def legs(self, parent: str):
        """Two feet (calcn) with toes, as cfmest's foot detection expects."""
        for s in "lr":
            self.body(f"calcn_{s}")
            self.joint("PinJoint", f"ankle_{s}", parent, f"calcn_{s}", "r")
            self.body(f"toes_{s}")
            self.joint("WeldJoint", f"mtp_{s}", f"calcn_{s}", f"toes_{s}", "")

    def write(self, path):
        self.model.finalizeConnections()
        self.model.printToXML(str(path))
        return path


_KINDS = {
    "PinJoint": "r", "SliderJoint": "t", "UniversalJoint": "rr", "BallJoint": "rrr", "GimbalJoint": "rrr",
    "PlanarJoint": "rtt", "FreeJoint": "rrrttt", "WeldJoint": "",
}


def _simple(jtype: str):
    def build(b: _Builder):
        b.body("base")
        b.joint(jtype, "j0", "ground", "base", _KINDS[jtype])
        b.body("link")
        b.joint(jtype, "j1", "base", "link", _KINDS[jtype])
        b.legs("link")
    return build


def _unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _custom_axes(b: _Builder):
    """Six random, non-orthogonal (but independent) identity axes of six coordinates, with a
    non-unit axis vector (OpenSim normalises it)."""
    rng = b.rng
    while True:
        rot = [_unit(rng) for _ in range(3)]
        if abs(np.linalg.det(np.array(rot))) > 0.3:
            break
    tra = [_unit(rng) for _ in range(3)]
    rot[1], tra[2] = 2.5 * rot[1], 0.4 * tra[2]
    b.body("base")
    b.custom("j0", "ground", "base", [(a, [i], opensim.LinearFunction(1, 0)) for i, a in enumerate(rot + tra)], "rrrttt")
    b.body("link")
    b.custom("j1", "base", "link", [(a, [i], opensim.LinearFunction(1, 0)) for i, a in enumerate(rot + tra)], "rrrttt")
    b.legs("link")


def _custom_functions(b: _Builder):
    """Non-identity axis functions: linear with slope and intercept, polynomial, spline,
    multiplier of a spline, non-zero constant; one coordinate driving several axes."""
    knots = np.linspace(-1.3, 1.3, 7)

    def axes():
        return [
            ((0, 0, 1), [0], opensim.LinearFunction(-0.7, 0.25)),
            ((1, 0, 0), [0], _spline(knots, 0.4 * np.sin(2 * knots))),
            ((0, 1, 0), [1], opensim.PolynomialFunction(opensim.Vector([0.3, -0.2, 0.9, 0.1]))),
            ((1, 0, 0), [0], opensim.MultiplierFunction(_owned(_spline(knots, 0.05 * knots ** 2 - 0.02 * knots)), -1.5)),
            ((0, 1, 0), [1], opensim.Constant(0.07)),
            ((0, 0, 1), [2], opensim.LinearFunction(0.5, -0.03)),
        ]

    b.body("base")
    b.custom("j0", "ground", "base", axes(), "rrt")
    b.body("link")
    b.custom("j1", "base", "link", axes(), "rrt")
    b.legs("link")


def _custom_partial(b: _Builder):
    """Axes that do not move: without a coordinate (constant function, zero or not), or
    naming a coordinate but without a function (OpenSim 4's default function is Constant(0))."""
    def axes():
        return [
            ((0, 0, 1), [0], opensim.LinearFunction(1, 0)),
            ((1, 0, 0), [], opensim.Constant(0.4)),
            ((0, 1, 0), [1], None),
            ((1, 0, 0), [], opensim.Constant(0.05)),
            ((0, 1, 0), [1], opensim.LinearFunction(1, 0)),
            ((0, 0, 1), [0], None),
        ]

    b.body("base")
    b.custom("j0", "ground", "base", axes(), "rt")
    b.body("link")
    b.custom("j1", "base", "link", axes(), "rt")
    b.legs("link")


def _couplers(b: _Builder):
    """Dependent coordinates of pin, slider and custom joints, by linear, polynomial and spline couplers."""
    knots = np.linspace(-1.3, 1.3, 6)
    b.body("base")
    b.joint("FreeJoint", "root", "ground", "base", _KINDS["FreeJoint"])
    b.body("a")
    b.joint("PinJoint", "pa", "base", "a", "r")
    b.body("a2")
    b.joint("PinJoint", "pa2", "a", "a2", "r")  # pa2_q0 = linear(pa_q0)
    b.body("s")
    b.joint("SliderJoint", "sl", "a2", "s", "t")  # sl_q0 = polynomial(pa_q0)
    b.body("link")
    b.custom("cj", "s", "link", [
        ((0, 0, 1), [0], opensim.LinearFunction(1, 0)),
        ((1, 0, 0), [1], opensim.LinearFunction(1, 0)),
        ((0, 1, 0), [], None),
        ((1, 0, 0), [0], _spline(knots, 0.03 * np.cos(knots))),
        ((0, 1, 0), [1], opensim.LinearFunction(0.1, 0.0)),
        ((0, 0, 1), [], None),
    ], "rr")  # cj_q0 = spline(root_q2); cj_q1 free
    b.coupler("c_pa2", "pa2_q0", "pa_q0", opensim.LinearFunction(-0.6, 0.2))
    b.coupler("c_sl", "sl_q0", "pa_q0", opensim.PolynomialFunction(opensim.Vector([0.1, -0.05, 0.02])))
    b.coupler("c_cj", "cj_q0", "root_q2", _spline(knots, 0.5 * np.sin(knots) + 0.1 * knots ** 2))
    b.legs("link")


def _mixed(b: _Builder):
    """One chain through every joint type."""
    prev = "ground"
    for k, jtype in enumerate(["FreeJoint", "BallJoint", "UniversalJoint", "PlanarJoint", "GimbalJoint",
                               "SliderJoint", "WeldJoint", "PinJoint"]):
        b.body(f"b{k}")
        b.joint(jtype, f"j{k}", prev, f"b{k}", _KINDS[jtype])
        prev = f"b{k}"
    b.legs(prev)


CASES = {
    **{t: _simple(t) for t in _KINDS},
    "CustomJoint-axes": _custom_axes,
    "CustomJoint-functions": _custom_functions,
    "CustomJoint-constant-axes": _custom_partial,
    "CoordinateCouplerConstraint": _couplers,
    "mixed-chain": _mixed,
}


# ---------------------------------------------------------------------------------- references
def _dependent_values(osim_path, names, values) -> dict[str, np.ndarray]:
    """Each coupler's dependent coordinate, from OpenSim's own coupler function."""
    model = opensim.Model(str(osim_path))
    model.initSystem()
    out = {}
    cs = model.getConstraintSet()
    for i in range(cs.getSize()):
        cc = opensim.CoordinateCouplerConstraint.safeDownCast(cs.get(i))
        ind = cc.getIndependentCoordinateNames()
        x = values[:, list(names).index(ind.get(0))]
        f = cc.getFunction()
        out[cc.getDependentCoordinateName()] = np.array([f.calcValue(opensim.Vector(1, float(v))) for v in x])
    return out


def _constraint_error(osim_path, names, values) -> float:
    model = opensim.Model(str(osim_path))
    state = model.initSystem()
    cset = model.getCoordinateSet()
    worst = 0.0
    for row in values:
        for n, v in zip(names, row):
            cset.get(n).setValue(state, float(v), False)
        model.realizePosition(state)
        qerr = state.getQErr()
        worst = max([worst] + [abs(qerr.get(i)) for i in range(qerr.size())])
    return worst


def _opensim_inertias(osim_path) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """Mass, centre of mass and inertia about it (body axes) of every body, as OpenSim holds them."""
    model = opensim.Model(str(osim_path))
    model.initSystem()
    out = {}
    bset = model.getBodySet()
    for i in range(bset.getSize()):
        b = bset.get(i)
        I = b.getInertia()
        m, p = I.getMoments(), I.getProducts()
        ixx, iyy, izz = (m.get(k) for k in range(3))
        ixy, ixz, iyz = (p.get(k) for k in range(3))
        c = b.getMassCenter()
        out[b.getName()] = (b.getMass(), np.array([c.get(k) for k in range(3)]),
                            np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
    return out


def _world_inertia_cfmest(model: Model) -> np.ndarray:
    """6×6 spatial inertia of the whole model about the world origin (after forward kinematics)."""
    total = pin.Inertia.Zero()
    for i in range(model.model.njoints):  # 0: bodies welded to ground
        total += model.data.oMi[i].act(model.model.inertias[i])
    return total.matrix()


def _world_inertia_opensim(inertias, poses, k) -> np.ndarray:
    total = pin.Inertia.Zero()
    for name, (mass, com, I) in inertias.items():
        R, p = poses[name][0][k], poses[name][1][k]
        total += pin.SE3(R, p).act(pin.Inertia(mass, com, I))
    return total.matrix()


# ---------------------------------------------------------------------------------- the tests
def _sample(model: Model, rng) -> np.ndarray:
    lo, hi = model.cmap.ranges[:, 0], model.cmap.ranges[:, 1]
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    return rng.uniform(lo, hi, size=(N_SAMPLES, len(lo)))


@pytest.mark.parametrize("case", list(CASES))
def test_poses_inertia_and_mass_match_opensim(case, tmp_path):
    b = _Builder(case, seed=sum(map(ord, case)))
    CASES[case](b)
    path = b.write(tmp_path / f"{case}.osim")

    model = Model.from_osim(path)
    info = coordinate_info(path)
    assert {c.name: c.motion_type for c in convert(path).model.coordinates} == {
        n: i["motion_type"] for n, i in info.items()}
    assert model.total_mass == pytest.approx(total_mass(path), rel=1e-12, abs=0)

    c = _sample(model, b.rng)
    names = list(model.coordinates)
    values = c
    dep = _dependent_values(path, names, c)
    if dep:
        names = names + list(dep)
        values = np.column_stack([c] + list(dep.values()))
        assert _constraint_error(path, names, values) <= 1e-12
    ref = body_transforms(path, names, values)
    inertias = _opensim_inertias(path)

    # the same through the written URDF and its sidecar (coupler functions serialised)
    write_urdf(path, tmp_path / "m.urdf")
    via_files = Model.from_urdf(tmp_path / "m.urdf")
    assert via_files.coordinates == model.coordinates

    worst_p = worst_r = worst_i = 0.0
    for m in (model, via_files):
        for k in range(N_SAMPLES):
            P = m.body_placements(m.state(c[k]))
            for body, (R, p) in ref.items():
                worst_p = max(worst_p, np.abs(P[body].translation - p[k]).max())
                worst_r = max(worst_r, np.abs(pin.log3(P[body].rotation.T @ R[k])).max())
            worst_i = max(worst_i, np.abs(_world_inertia_cfmest(m) - _world_inertia_opensim(inertias, ref, k)).max())
    print(f"{case}: worst position {worst_p:.2e} m, rotation {worst_r:.2e} rad, inertia {worst_i:.2e}")
    assert worst_p <= TOL_P and worst_r <= TOL_R, (worst_p, worst_r)
    assert worst_i <= 1e-9, worst_i


def test_coupled_coordinates_are_not_model_coordinates(tmp_path):
    b = _Builder("c", seed=1)
    _couplers(b)
    model = Model.from_osim(b.write(tmp_path / "c.osim"))
    assert not {"pa2_q0", "sl_q0", "cj_q0"} & set(model.coordinates)
    assert {"pa_q0", "root_q2", "cj_q1"} <= set(model.coordinates)


def test_axis_naming_a_coordinate_without_function_does_not_move(tmp_path):
    """OpenSim 4 reads a TransformAxis without a <function> as Constant(0), even when it names
    a coordinate (the property's default; OpenSim writes identity axes' LinearFunction explicitly)."""
    import xml.etree.ElementTree as ET

    b = _Builder("nofn", seed=4)
    _custom_partial(b)
    path = b.write(tmp_path / "nofn.osim")
    st = ET.parse(path).getroot().find(".//CustomJoint[@name='j0']/SpatialTransform")
    r3 = st.find("TransformAxis[@name='rotation3']")
    assert r3.findtext("coordinates").split() == ["j0_q1"] and len(r3) == 2  # coordinates and axis only
    conv = convert(path)
    assert [j.type for j in conv.moving_joints if j.coordinate == "j0_q0"] == ["revolute"]
    assert [j.type for j in conv.moving_joints if j.coordinate == "j0_q1"] == ["prismatic"]


def test_unsupported_joint_type_is_named(tmp_path):
    b = _Builder("e", seed=2)
    b.body("base")
    b.joint("FreeJoint", "root", "ground", "base", _KINDS["FreeJoint"])
    b.body("link")
    b.joint("EllipsoidJoint", "ell", "base", "link", "rrr", opensim.Vec3(0.1, 0.2, 0.3))
    b.legs("link")
    path = b.write(tmp_path / "e.osim")
    with pytest.raises(ModelError, match=r"EllipsoidJoint.*'ell'"):
        convert(path)


def test_axis_function_of_two_coordinates_is_refused(tmp_path):
    b = _Builder("two", seed=3)
    b.body("base")
    f = opensim.MultivariatePolynomialFunction(opensim.Vector([0.0, 1.0, 0.5]), 2, 1)  # x0 + 0.5 x1
    b.custom("j0", "ground", "base", [
        ((0, 0, 1), [0, 1], f),
        ((1, 0, 0), [1], None),
        ((0, 1, 0), [], None),
        ((1, 0, 0), [], None),
        ((0, 1, 0), [], None),
        ((0, 0, 1), [], None),
    ], "rr")
    b.legs("base")
    path = b.write(tmp_path / "two.osim")
    opensim.Model(str(path)).initSystem()  # a valid OpenSim model
    with pytest.raises(ModelError, match=r"j0.*rotation1.*several coordinates"):
        convert(path)
