"""OpenSim functions: our evaluation against OpenSim's own, and derivatives against finite differences."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cfmest.osim.functions import (Composite, Constant, Linear, Multiplier, NaturalCubicSpline, PiecewiseLinear,
                              Polynomial, SimmSpline, function_from_dict, function_from_xml)
from opensim_ref import function_values, requires_opensim

import xml.etree.ElementTree as ET

KNEE_X = [-2.0944, -1.74533, -1.39626, -1.0472, -0.698132, -0.349066, -0.174533, 0.197344, 0.337395, 0.490178, 1.52146, 2.0944]
KNEE_Y = [-0.0032, 0.00179, 0.00411, 0.0041, 0.00212, -0.001, -0.0031, -0.005227, -0.005435, -0.005574, -0.005435, -0.00525]


def _xml_spline(tag, x, y):
    return f"<{tag} name='f'><x>{' '.join(map(repr, x))}</x><y>{' '.join(map(repr, y))}</y></{tag}>"


CASES = [
    _xml_spline("SimmSpline", KNEE_X, KNEE_Y),
    _xml_spline("SimmSpline", [0.0, 1.0, 2.5], [0.1, -0.3, 0.7]),
    _xml_spline("SimmSpline", [0.0, 1.0], [0.1, -0.3]),
    _xml_spline("SimmSpline", [0.0, 0.4, 1.0, 2.5], [0.1, -0.3, 0.7, 0.2]),
    _xml_spline("NaturalCubicSpline", KNEE_X, KNEE_Y),
    _xml_spline("PiecewiseLinearFunction", [0.0, 1.0, 2.5], [0.1, -0.3, 0.7]),
    "<LinearFunction name='f'><coefficients> 1.5 -0.2</coefficients></LinearFunction>",
    "<Constant name='f'><value>0.37</value></Constant>",
    "<PolynomialFunction name='f'><coefficients>0.5 -1 2 0.25</coefficients></PolynomialFunction>",
    f"<MultiplierFunction name='f'><function>{_xml_spline('SimmSpline', KNEE_X, KNEE_Y)}</function><scale>1.14724</scale></MultiplierFunction>",
]


@requires_opensim
@pytest.mark.parametrize("xml", CASES, ids=lambda s: s[1:s.index(" ")])
def test_matches_opensim(xml):
    """Value and both derivatives equal OpenSim's, inside the knots and beyond them (extrapolation)."""
    f = function_from_xml(ET.fromstring(xml))
    x = np.concatenate([np.linspace(-3.0, 3.0, 241), KNEE_X])
    ref = function_values(xml, x)
    ours = f(x)
    for k in range(3):
        np.testing.assert_allclose(ours[k], ref[k], rtol=1e-12, atol=1e-12, err_msg=f"derivative {k}")


@pytest.mark.parametrize("f", [
    SimmSpline(KNEE_X, KNEE_Y), NaturalCubicSpline(KNEE_X, KNEE_Y), Polynomial((0.5, -1.0, 2.0, 0.25)),
    Multiplier(SimmSpline(KNEE_X, KNEE_Y), 1.2), Composite(SimmSpline(KNEE_X, KNEE_Y), Polynomial((0.3, 1.0, 0.0))),
], ids=lambda f: type(f).__name__)
def test_derivatives_finite_differences(f):
    x = np.linspace(-1.9, 1.9, 97) + 1e-3  # avoid knots for the 2nd derivative
    h = 1e-6
    f0, d1, d2 = f(x)
    fp, d1p, _ = f(x + h)
    fm, d1m, _ = f(x - h)
    np.testing.assert_allclose(d1, (fp - fm) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(d2, (d1p - d1m) / (2 * h), atol=1e-5)


def test_spline_interpolates_and_is_c2():
    s = SimmSpline(KNEE_X, KNEE_Y)
    np.testing.assert_array_equal(s(np.array(KNEE_X))[0], KNEE_Y)
    xi = np.array(KNEE_X[1:-1])
    for k in range(3):
        np.testing.assert_allclose(s(xi - 1e-10)[k], s(xi + 1e-10)[k], atol=1e-7)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=2, max_size=9), st.floats(-3, 3))
def test_dict_round_trip(ys, x0):
    xs = np.cumsum(np.full(len(ys), 0.3))
    for f in (SimmSpline(xs, ys), PiecewiseLinear(xs, ys), Multiplier(SimmSpline(xs, ys), 2.0),
              Linear(0.5, 0.1), Constant(0.2)):
        g = function_from_dict(f.to_dict())
        assert np.array_equal(np.array(g(x0)), np.array(f(x0)))


def test_unsupported_function_is_named():
    from cfmest.errors import ModelError

    with pytest.raises(ModelError, match="GCVSpline"):
        function_from_xml(ET.fromstring("<GCVSpline name='f'/>"))


def test_one_frame_coordinate_map_is_bit_identical_to_the_array_path():
    """``CoordinateMap.map``/``derivatives`` of one frame (Python floats through ``scalar_kernel``: the
    streaming observer's and estimator's path) equal the vectorised evaluation exactly, inside and outside
    the knots, for every function kind (multiplied and composed splines included)."""
    from cfmest.model.coordinates import CoordinateMap

    spline = SimmSpline(KNEE_X, KNEE_Y)
    fns = (Linear(1.0, 0.0), Multiplier(spline, 0.95), Composite(spline, Linear(0.5, 0.1)), Constant(0.2),
           Polynomial((0.5, -1.0, 2.0, 0.25)), spline)
    cm = CoordinateMap(("a", "b"), tuple(f"j{k}" for k in range(len(fns))), np.array([0, 0, 1, 0, 1, 1]), fns,
                       np.zeros(2), ("rotational", "rotational"))
    rng = np.random.default_rng(3)
    C, CD, CDD = rng.uniform(-3.0, 3.0, (300, 2)), rng.normal(0, 5, (300, 2)), rng.normal(0, 50, (300, 2))
    q, v, a = cm.map(C, CD, CDD)
    d = cm.derivatives(C)
    for i in range(len(C)):
        for got, want in zip(cm.map(C[i], CD[i], CDD[i]), (q[i], v[i], a[i])):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(cm.derivatives(C[i]), d[i])
