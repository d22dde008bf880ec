"""Validation metrics: hand-computed cases, identities, invariances, masks and formatting."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cfmest.errors import InputError
from cfmest.app.metrics import (DEFAULT_AXES, G0, PAPER_LI2023, ComponentErrors, component_errors, cop_errors,
                            interpolate_measured, validation_report)

# forces on a 0.01 N grid: no subnormal ranges that adding a constant would wipe out by rounding
finite = st.integers(-200_000, 200_000).map(lambda i: i / 100.0)
signal = st.integers(2, 40).flatmap(lambda n: st.tuples(arrays(float, n, elements=finite),
                                                        arrays(float, n, elements=finite)))
FAST = settings(max_examples=60, deadline=None)


def _close(a: ComponentErrors, b: ComponentErrors, **kw):
    for f in ("mae", "sd", "rmse", "rmse_bw", "rrmse", "r"):
        x, y = getattr(a, f), getattr(b, f)
        if math.isnan(x) or math.isnan(y):
            assert math.isnan(x) and math.isnan(y), f
        else:
            assert x == pytest.approx(y, **kw), f
    assert a.n == b.n


# ----------------------------------------------------------------------------- component_errors


def test_hand_computed_case():
    """est = [0,1,2,3], meas = [0,0,4,4]: e = [0,1,-2,-1], |e| = [0,1,2,1], ranges 3 and 4."""
    e = component_errors([0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 4.0, 4.0], body_mass=10.0)
    assert e.mae == pytest.approx(1.0)
    assert e.sd == pytest.approx(math.sqrt(0.5))          # population SD of [0,1,2,1]
    assert e.bias == pytest.approx(-0.5)
    assert e.rmse == pytest.approx(math.sqrt(1.5))        # sqrt((0+1+4+1)/4)
    assert e.rmse_bw == pytest.approx(math.sqrt(1.5) / (10.0 * 9.80665) * 100.0)
    assert e.rrmse == pytest.approx(math.sqrt(1.5) / 3.5 * 100.0)
    assert e.r == pytest.approx(2.0 / math.sqrt(5.0))     # 8 / (sqrt(5) * 4)
    assert e.n == 4


def test_constant_offset():
    meas = np.array([0.0, 100.0, 400.0, 250.0, 50.0])
    e = component_errors(meas + 3.0, meas, body_mass=70.0)
    assert (e.mae, e.sd, e.rmse, e.bias) == (3.0, 0.0, 3.0, 3.0)
    assert e.r == pytest.approx(1.0)
    assert e.rrmse == pytest.approx(3.0 / 400.0 * 100.0)
    assert e.rmse_bw == pytest.approx(3.0 / (70.0 * G0) * 100.0)


def test_constant_signal_gives_nan_r():
    e = component_errors([5.0, 5.0, 5.0], [1.0, 2.0, 4.0], 70.0)
    assert math.isnan(e.r)
    assert e.rrmse == pytest.approx(e.rmse / 1.5 * 100.0)  # ranges 0 and 3
    # a constant that is not exactly representable after centring must still be "constant"
    assert math.isnan(component_errors([0.1] * 7, [0.3, 0.2, 0.1, 0.0, 0.5, 0.6, 0.7], 70.0).r)
    both = component_errors([2.0, 2.0], [1.0, 1.0], 70.0)
    assert math.isnan(both.r) and math.isnan(both.rrmse) and both.mae == 1.0


def test_anticorrelated():
    x = np.linspace(0.0, 1.0, 11)
    assert component_errors(x, -x, 70.0).r == pytest.approx(-1.0)


def test_nan_frames_are_left_out():
    est = np.array([1.0, np.nan, 3.0, 4.0, np.inf])
    meas = np.array([0.0, 2.0, np.nan, 4.0, 1.0])
    e = component_errors(est, meas, 70.0)
    assert e.n == 2
    _close(e, component_errors([1.0, 4.0], [0.0, 4.0], 70.0))
    none = component_errors([np.nan, np.nan], [1.0, 2.0], 70.0)
    assert none.n == 0 and math.isnan(none.mae) and math.isnan(none.rmse)


def test_component_input_errors():
    with pytest.raises(InputError):
        component_errors([1.0, 2.0], [1.0, 2.0, 3.0], 70.0)
    with pytest.raises(InputError):
        component_errors([1.0, 2.0], [1.0, 2.0], 0.0)
    with pytest.raises(InputError):
        component_errors(np.zeros((2, 2)), np.zeros((2, 2)), 70.0)


@FAST
@given(signal)
def test_rmse_identity(xy):
    """With the population SD (ddof=0): RMSE² = MAE² + SD²."""
    x, y = xy
    e = component_errors(x, y, 70.0)
    assert e.rmse ** 2 == pytest.approx(e.mae ** 2 + e.sd ** 2, rel=1e-9, abs=1e-9)
    assert e.mae <= e.rmse * (1 + 1e-12) + 1e-12
    assert abs(e.bias) <= e.mae * (1 + 1e-12) + 1e-12
    if not math.isnan(e.r):
        assert -1.0 <= e.r <= 1.0


@FAST
@given(signal)
def test_swap_symmetry(xy):
    """Swapping estimate and measurement changes only the sign of the bias."""
    x, y = xy
    a, b = component_errors(x, y, 70.0), component_errors(y, x, 70.0)
    _close(a, b, rel=1e-12, abs=1e-12)
    assert a.bias == pytest.approx(-b.bias, rel=1e-12, abs=1e-12)


@FAST
@given(signal, finite)
def test_common_offset_invariance(xy, c):
    """Adding the same constant to both signals changes no error and not r."""
    x, y = xy
    a, b = component_errors(x, y, 70.0), component_errors(x + c, y + c, 70.0)
    _close(a, b, rel=1e-8, abs=1e-8)
    assert b.bias == pytest.approx(a.bias, rel=1e-8, abs=1e-8)


@FAST
@given(signal, st.floats(0.01, 100.0))
def test_scale_behaviour(xy, k):
    """Scaling both signals by k > 0 scales N-metrics by k and leaves rRMSE and r unchanged."""
    x, y = xy
    a, b = component_errors(x, y, 70.0), component_errors(k * x, k * y, 70.0)
    for f in ("mae", "sd", "rmse", "rmse_bw"):
        assert getattr(b, f) == pytest.approx(k * getattr(a, f), rel=1e-9, abs=1e-9)
    if not math.isnan(a.rrmse):
        assert b.rrmse == pytest.approx(a.rrmse, rel=1e-9)
    if not math.isnan(a.r) and not math.isnan(b.r):
        assert b.r == pytest.approx(a.r, rel=1e-6, abs=1e-6)


# ----------------------------------------------------------------------------- cop_errors


def _cop_case():
    # 6 frames; x-z offset 3 mm / 4 mm → 5 mm where used; y offset must be ignored.
    meas_cop = np.zeros((6, 3))
    est_cop = np.tile([0.003, 0.5, 0.004], (6, 1))
    est_cop[4] = [0.006, 0.0, 0.008]                  # 10 mm
    est_cop[3] = np.nan                               # unloaded estimate: NaN CoP
    est_v = np.array([100.0, 40.0, 100.0, 100.0, 200.0, 50.0])
    meas_v = np.array([100.0, 100.0, 30.0, 100.0, 300.0, 60.0])
    return est_cop, meas_cop, est_v, meas_v


def test_cop_threshold_and_nan():
    est_cop, meas_cop, est_v, meas_v = _cop_case()
    # used: frame 0 (5 mm) and frame 4 (10 mm); 1 and 2 fail the 50 N rule in one signal,
    # 3 has a NaN CoP, 5 sits exactly on 50 N (not "more than").
    c = cop_errors(est_cop, meas_cop, est_v, meas_v)
    assert c.n == 2
    assert c.mean_mm == pytest.approx(7.5)
    assert c.sd_mm == pytest.approx(2.5)
    lower = cop_errors(est_cop, meas_cop, est_v, meas_v, threshold=35.0)   # admits frames 1 and 5
    assert lower.n == 4 and lower.mean_mm == pytest.approx((5 + 5 + 10 + 5) / 4)


def test_cop_nan_vertical_and_empty():
    est_cop, meas_cop, est_v, meas_v = _cop_case()
    est_v = est_v.copy()
    est_v[0] = np.nan
    assert cop_errors(est_cop, meas_cop, est_v, meas_v).n == 1
    empty = cop_errors(est_cop, meas_cop, np.zeros(6), meas_v)
    assert empty.n == 0 and math.isnan(empty.mean_mm) and math.isnan(empty.sd_mm)


def test_cop_up_index():
    """With z up the ground plane is x-y: the same offsets give a different distance."""
    est_cop, meas_cop, est_v, meas_v = _cop_case()
    c = cop_errors(est_cop, meas_cop, est_v, meas_v, up_index=2)
    assert c.mean_mm == pytest.approx(np.mean([np.hypot(3.0, 500.0), np.hypot(6.0, 0.0)]))
    with pytest.raises(InputError):
        cop_errors(est_cop, meas_cop, est_v, meas_v, up_index=3)


# ----------------------------------------------------------------------------- interpolate_measured


T = np.linspace(0.0, 1.0, 11)
Y = np.column_stack([np.sin(3 * T), T ** 2, np.cos(T)])


def test_interpolation_at_samples_is_exact():
    out = interpolate_measured(T, Y, T)
    np.testing.assert_array_equal(out, Y)
    # exact even next to a NaN sample
    Yn = Y.copy()
    Yn[5] = np.nan
    out = interpolate_measured(T, Yn, T[[4, 6, 10]])
    np.testing.assert_array_equal(out, Y[[4, 6, 10]])
    assert np.isnan(interpolate_measured(T, Yn, [0.45])).all()


def test_interpolation_matches_np_interp():
    tf = np.random.default_rng(0).uniform(0.0, 1.0, 50)
    out = interpolate_measured(T, Y, tf)
    for k in range(3):
        np.testing.assert_allclose(out[:, k], np.interp(tf, T, Y[:, k]), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(interpolate_measured(T, Y[:, 1], [0.25]), [0.5 * (0.04 + 0.09)])


@pytest.mark.parametrize("tf", [[-0.01, 0.5], [0.5, 1.001], [2.0]])
def test_extrapolation_raises(tf):
    with pytest.raises(InputError, match="outside the measured record"):
        interpolate_measured(T, Y, tf)


def test_rounding_tolerance():
    out = interpolate_measured(T, Y, [1.0 + 1e-12, -1e-12])
    np.testing.assert_array_equal(out, Y[[10, 0]])


def test_interpolation_input_errors():
    with pytest.raises(InputError):
        interpolate_measured(T[::-1], Y, T)
    with pytest.raises(InputError):
        interpolate_measured(T, Y[:5], T)
    with pytest.raises(InputError):
        interpolate_measured(T, Y, T, lowpass=lambda t, y: y[:, :2])


def test_matched_filter_is_applied_on_measured_time_base():
    seen = {}

    def zero(t, y):
        seen["t"] = t
        return np.zeros_like(y)

    tf = np.array([0.25, 0.5])
    np.testing.assert_array_equal(interpolate_measured(T, Y, tf, lowpass=zero), np.zeros((2, 3)))
    np.testing.assert_array_equal(seen["t"], T)
    # and an affine filter commutes with interpolation
    out = interpolate_measured(T, Y, tf, lowpass=lambda t, y: 2 * y + 1)
    np.testing.assert_allclose(out, 2 * interpolate_measured(T, Y, tf) + 1, rtol=1e-14)
    # the filter changes the report
    meas = {"left": interpolate_measured(T, Y, T), "right": interpolate_measured(T, Y, T)}
    matched = {s: interpolate_measured(T, Y, T, lowpass=zero) for s in meas}
    raw = validation_report(meas, None, meas, None, 70.0)
    mat = validation_report(meas, None, matched, None, 70.0, comparison="matched")
    assert raw.feet["left"].components["AP"].mae == 0.0
    assert mat.feet["left"].components["AP"].mae == pytest.approx(np.abs(Y[:, 0]).mean())


# ----------------------------------------------------------------------------- validation_report


def _report_case(n=40):
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 1.0, n)
    meas = {"left": np.column_stack([50 * np.sin(6 * t), 600 * np.clip(np.sin(4 * t), 0, None), 20 * t]),
            "right": np.column_stack([-40 * np.sin(5 * t), 600 * np.clip(-np.sin(4 * t), 0, None), -10 * t])}
    est = {"left": meas["left"] + np.array([3.0, 0.0, 0.0]), "right": meas["right"] - np.array([3.0, 0.0, 0.0])}
    est["right"][:, 1] += rng.normal(0, 5, n)
    mcop = {s: rng.uniform(-0.1, 0.1, (n, 3)) for s in meas}
    ecop = {s: mcop[s] + np.array([0.003, 0.0, 0.004]) for s in meas}
    for s in meas:
        ecop[s][est[s][:, 1] <= 0] = np.nan
    return est, ecop, meas, mcop


def test_report_feet_and_total():
    est, ecop, meas, mcop = _report_case()
    rep = validation_report(est, ecop, meas, mcop, 70.0)
    left_ap = rep.feet["left"].components["AP"]
    assert (left_ap.mae, left_ap.bias) == (pytest.approx(3.0), pytest.approx(3.0))
    assert rep.feet["right"].components["AP"].bias == pytest.approx(-3.0)
    # opposite AP offsets cancel in the total: the kinematics floor is zero there
    assert rep.total["AP"].mae == pytest.approx(0.0, abs=1e-12)
    assert rep.total["ML"].mae == 0.0 and rep.feet["left"].components["ML"].mae == 0.0
    _close(rep.total["vertical"], component_errors(est["left"][:, 1] + est["right"][:, 1],
                                                   meas["left"][:, 1] + meas["right"][:, 1], 70.0))
    loaded = (meas["left"][:, 1] > 50) & (est["left"][:, 1] > 50)
    assert rep.feet["left"].cop.n == loaded.sum() > 0
    assert rep.feet["left"].cop.mean_mm == pytest.approx(5.0) and rep.feet["left"].cop.sd_mm < 1e-9
    assert rep.n_frames == 40 and rep.comparison == "raw" and rep.body_mass == 70.0
    assert list(rep.feet["left"].components) == list(DEFAULT_AXES)


def test_report_mask():
    est, ecop, meas, mcop = _report_case()
    mask = np.zeros(40, bool)
    mask[10:25] = True
    rep = validation_report(est, ecop, meas, mcop, 70.0, mask=mask)
    assert rep.n_frames == 15
    _close(rep.feet["right"].components["vertical"],
           component_errors(est["right"][mask, 1], meas["right"][mask, 1], 70.0))
    sub = cop_errors(ecop["left"][mask], mcop["left"][mask], est["left"][mask, 1], meas["left"][mask, 1])
    assert rep.feet["left"].cop == sub
    with pytest.raises(InputError):
        validation_report(est, ecop, meas, mcop, 70.0, mask=np.arange(40))
    with pytest.raises(InputError):
        validation_report(est, ecop, meas, mcop, 70.0, mask=mask[:-1])


def test_report_axes_parameter():
    """A z-up data set: vertical is column 2; relabelling the axes relabels the results."""
    est, ecop, meas, mcop = _report_case()
    perm = [0, 2, 1]
    z_up = {"AP": 0, "vertical": 2, "ML": 1}
    rep_y = validation_report(est, ecop, meas, mcop, 70.0)
    rep_z = validation_report(*({s: a[:, perm] for s, a in d.items()} for d in (est, ecop, meas, mcop)),
                              70.0, axes=z_up)
    for s in ("left", "right"):
        for c in DEFAULT_AXES:
            _close(rep_y.feet[s].components[c], rep_z.feet[s].components[c])
        assert rep_y.feet[s].cop.n == rep_z.feet[s].cop.n
        assert rep_y.feet[s].cop.mean_mm == pytest.approx(rep_z.feet[s].cop.mean_mm)
    with pytest.raises(InputError):
        validation_report(est, ecop, meas, mcop, 70.0, axes={"AP": 0, "vertical": 0, "ML": 2})
    with pytest.raises(InputError):
        validation_report(est, ecop, meas, mcop, 70.0, axes={"x": 0, "y": 1, "z": 2})


def test_report_input_errors():
    est, ecop, meas, mcop = _report_case()
    with pytest.raises(InputError):
        validation_report({"left": est["left"]}, ecop, meas, mcop, 70.0)
    with pytest.raises(InputError):
        validation_report(est, ecop, {s: a[:-1] for s, a in meas.items()}, mcop, 70.0)
    with pytest.raises(InputError):
        validation_report(est, ecop, meas, None, 70.0)
    with pytest.raises(InputError):
        validation_report(est, ecop, meas, mcop, 70.0, comparison="filtered")
    assert validation_report(est, None, meas, None, 70.0).feet["left"].cop is None


def test_to_dict_is_json_with_nan_as_none():
    est, ecop, meas, mcop = _report_case()
    est = {s: a.copy() for s, a in est.items()}
    meas = {s: a.copy() for s, a in meas.items()}
    est["left"][:, 2] = 1.0          # constant estimate → r is NaN
    rep = validation_report(est, ecop, meas, mcop, 70.0, comparison="matched")
    d = json.loads(json.dumps(rep.to_dict(), allow_nan=False))
    assert d["feet"]["left"]["components"]["ML"]["r"] is None
    assert d["feet"]["left"]["components"]["AP"]["mae"] == pytest.approx(3.0)
    assert d["feet"]["left"]["cop"]["n"] == rep.feet["left"].cop.n
    assert d["total"]["AP"]["n"] == 40 and d["comparison"] == "matched" and d["n_frames"] == 40


def test_table_contains_the_numbers():
    est, ecop, meas, mcop = _report_case()
    rep = validation_report(est, ecop, meas, mcop, 70.0)
    txt = rep.table()
    first = txt.split("\n\n")[1]                    # caption, first table, second table
    rows = {line.split("|")[1].strip(): line for line in first.splitlines() if line.startswith("| ")}
    assert {"left", "right", "total"} <= set(rows)
    rv = rep.feet["right"].components["vertical"]
    assert rv.mae > 1.0
    assert f"{rv.mae:.2f} ± {rv.sd:.2f}" in rows["right"]
    assert "3.00 ± 0.00" in rows["left"] and "5.0 ± 0.0 (n=" in rows["left"]
    assert f"| right | vertical | {rv.bias:.2f} | {rv.rmse:.2f} | {rv.rmse_bw:.2f} | {rv.rrmse:.2f} | {rv.r:.3f} | 40 |" in txt
    assert "paper" not in txt
    header = txt.splitlines()[2]
    assert header.index("AP") < header.index("ML") < header.index("vertical")

    ptxt = rep.table(PAPER_LI2023)
    prow = next(line for line in ptxt.splitlines() if line.startswith("| left"))
    assert "14.96 ± 28.17" in prow and "8.05 ± 14.09" in prow and "11.30 ± 21.89" in prow
    trow = next(line for line in ptxt.splitlines() if line.startswith("| total"))
    assert trow.count("—") >= 3       # the paper gives no total; the total has no CoP
    assert ptxt.count("|---") >= 2
