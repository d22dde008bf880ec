"""Tests of cfmest.motion.kinematics: filtering, spline derivatives, guards."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from cfmest.errors import DataNotFoundError, InputError
from cfmest.motion.kinematics import FilterSpec, Kinematics, differentiate, lowpass, resample

NO_FILTER = FilterSpec(cutoff_hz=None)
BUTTER = FilterSpec(cutoff_hz=6.0, order=4, method="butter")
OPENSIM = FilterSpec(cutoff_hz=6.0, order=3, method="opensim")


def zero_phase_gain(f: float, spec: FilterSpec, fs: float) -> float:
    """Forward-backward gain |H(f)|^2 of the digital Butterworth low-pass.

    The bilinear transform with pre-warping maps the analog response
    1 / (1 + (f/fc)^(2n)) to 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^(2n)).
    """
    ratio = math.tan(math.pi * f / fs) / math.tan(math.pi * spec.cutoff_hz / fs)
    return 1.0 / (1.0 + ratio ** (2 * spec.order))


def poly_columns(rng: np.random.Generator, degrees=range(6)) -> list[np.polynomial.Polynomial]:
    return [np.polynomial.Polynomial(rng.normal(size=d + 1)) for d in degrees]


def eval_columns(polys, x, nu=0):
    return np.stack([p.deriv(nu)(x) if nu else p(x) for p in polys], axis=1)


# --------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------


def test_filterspec_validation():
    assert FilterSpec().enabled
    assert not FilterSpec(cutoff_hz=None).enabled
    assert not FilterSpec(cutoff_hz=0.0).enabled
    with pytest.raises(InputError, match=">= 0 Hz"):
        FilterSpec(cutoff_hz=-1.0)  # not silently "no filter"
    with pytest.raises(InputError, match="order"):
        FilterSpec(order=0)
    with pytest.raises(InputError, match="between 1 and 8"):
        FilterSpec(order=50)
    with pytest.raises(InputError, match="order"):
        FilterSpec(order=2.5)
    with pytest.raises(InputError, match="unknown filter method"):
        FilterSpec(method="gcv")
    with pytest.raises(InputError, match="finite"):
        FilterSpec(cutoff_hz=float("nan"))
    from cfmest.motion.kinematics import DEFAULT_FILTER
    from cfmest.app.pipeline import DEFAULT_FILTER as PIPELINE_DEFAULT
    assert FilterSpec() == DEFAULT_FILTER == PIPELINE_DEFAULT  # the API's default is the CLI's
    with pytest.raises(AttributeError):  # frozen (dataclasses.FrozenInstanceError)
        FilterSpec().order = 3  # type: ignore[misc]


def test_kinematics_readonly_and_shapes():
    q = np.zeros((4, 2))
    k = Kinematics(time=np.arange(4.0), q=q, qd=q, qdd=q)
    assert (k.n_frames, k.n_coords) == (4, 2)
    with pytest.raises(ValueError):
        k.q[0, 0] = 1.0
    with pytest.raises(ValueError):
        k.time[0] = 1.0
    q[0, 0] = 5.0  # the Kinematics holds a copy
    assert k.q[0, 0] == 0.0
    with pytest.raises(InputError, match="shape"):
        Kinematics(time=np.arange(4.0), q=np.zeros((3, 2)), qd=q, qdd=q)
    with pytest.raises(InputError, match="same shape"):
        Kinematics(time=np.arange(4.0), q=q, qd=np.zeros((4, 3)), qdd=q)


# --------------------------------------------------------------------------
# Exactness of the spline without filtering
# --------------------------------------------------------------------------


def test_polynomials_exact_at_samples_and_between():
    """Degree <= 5 polynomials (one per column) at 100 Hz: exact to 1e-9."""
    rng = np.random.default_rng(0)
    t = 0.4 + np.arange(101) / 100.0
    tc = t.mean()
    polys = poly_columns(rng)
    Y = eval_columns(polys, t - tc)
    inner = np.linspace(t[0], t[-1], 333)  # mostly between samples, ends included
    for times in (None, inner):
        k = differentiate(t, Y, NO_FILTER, times=times)
        tau = t if times is None else inner
        for nu, got in enumerate((k.q, k.qd, k.qdd)):
            want = eval_columns(polys, tau - tc, nu)
            scale = np.abs(want).max()
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale)
    # The spline is quintic: a sixth-degree term is NOT reproduced exactly, so
    # the check above is not vacuous.
    y6 = ((t - tc) / 0.5) ** 6
    k6 = differentiate(t, y6, NO_FILTER)
    assert np.abs(k6.qdd[:, 0] - 30 * ((t - tc) / 0.5) ** 4 / 0.25).max() > 1e-6


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(6, 40),
    t0=st.floats(-2.0, 5.0),
    span=st.floats(0.5, 3.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_polynomials_exact_nonuniform(n, t0, span, seed):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.7, 1.3, n - 1)
    t = t0 + np.concatenate([[0.0], np.cumsum(d)]) * span / d.sum()
    tc = t0 + span / 2
    polys = poly_columns(rng)
    k = differentiate(t, eval_columns(polys, t - tc), NO_FILTER)
    for nu, got in enumerate((k.q, k.qd, k.qdd)):
        want = eval_columns(polys, t - tc, nu)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


# --------------------------------------------------------------------------
# Filtering
# --------------------------------------------------------------------------


@pytest.mark.parametrize("spec", [BUTTER, OPENSIM, FilterSpec(6.0, 4, "opensim")], ids=str)
def test_sine_derivatives(spec):
    """sin(2 pi f t + phi) with f = 1.5 Hz, cut-off 6 Hz, 100 Hz for 4 s.

    0.5 s from the ends the errors relative to amplitude w^r of the r-th
    derivative are below 1e-3 (the gain deficit 1 - |H|^2 is 1.4e-5 for
    order 4 and 2.3e-4 for order 3; the rest is end transient). In the middle
    second the output is the analytic sine scaled by exactly the zero-phase
    digital Butterworth gain |H(f)|^2, to 2e-6, which checks the design and
    the absence of phase shift.
    """
    fs, f, phi = 100.0, 1.5, 0.7
    w = 2 * math.pi * f
    t = np.arange(400) / fs
    truth = [np.sin(w * t + phi), w * np.cos(w * t + phi), -(w**2) * np.sin(w * t + phi)]
    k = differentiate(t, truth[0], spec)
    away = (t >= t[0] + 0.5) & (t <= t[-1] - 0.5)
    middle = (t >= t[0] + 1.5) & (t <= t[-1] - 1.5)
    g = zero_phase_gain(f, spec, fs)
    for nu, got in enumerate((k.q[:, 0], k.qd[:, 0], k.qdd[:, 0])):
        scale = w**nu
        assert np.abs(got[away] - truth[nu][away]).max() / scale < 1e-3
        assert np.abs(got[middle] - g * truth[nu][middle]).max() / scale < 2e-6
    # The derivatives belong to the values: central differences of q with
    # h = 1 ms agree with qd up to their truncation error h^2 w^3 / 6, i.e.
    # 1.5e-5 relative to w.
    tau = np.linspace(1.0, 3.0, 2001)
    kd = differentiate(t, truth[0], spec, times=tau)
    fd = np.gradient(kd.q[:, 0], tau)
    h = tau[1] - tau[0]
    assert np.abs(fd[1:-1] - kd.qd[1:-1, 0]).max() / w < 1.2 * h**2 * w**2 / 6


@pytest.mark.parametrize("spec", [BUTTER, OPENSIM], ids=str)
def test_zero_lag(spec):
    """A 1 Hz sine plus 25 Hz noise: the filtered signal has no lag.

    The cross-correlation with the clean sine peaks at lag 0, and the phase
    (projection on sin and cos over two whole periods) differs by < 2e-3 rad
    (the white noise left below the cut-off, ~0.005 rms, moves the estimate
    by ~4e-4 rad). A one-way (causal) run of the same filter, for contrast,
    lags by several samples (~0.4 rad), so the test can tell.
    """
    fs = 200.0
    t = np.arange(800) / fs
    clean = np.sin(2 * np.pi * 1.0 * t)
    rng = np.random.default_rng(3)
    noisy = clean + 0.2 * np.sin(2 * np.pi * 25.0 * t + 0.3) + 0.02 * rng.normal(size=t.size)

    def peak_lag(y):
        c = np.correlate(y - y.mean(), clean - clean.mean(), mode="full")
        return int(np.argmax(c)) - (t.size - 1)

    def phase(y):
        sel = slice(200, 600)  # two whole periods away from the ends
        return math.atan2(np.dot(y[sel], np.cos(2 * np.pi * t[sel])), np.dot(y[sel], np.sin(2 * np.pi * t[sel])))

    filtered = lowpass(t, noisy, spec)
    assert peak_lag(filtered) == 0
    assert abs(phase(filtered) - phase(clean)) < 2e-3
    # The 0.2-amplitude 25 Hz component is gone (gain ~1e-5 at four times the
    # cut-off); what is left is white noise below the cut-off, rms about
    # 0.02 * sqrt(6 / 100) = 0.005, whose maximum stays below 6 of those.
    assert np.abs(filtered - clean)[100:-100].max() < 0.03
    assert np.abs(noisy - clean)[100:-100].max() > 0.15

    sos = signal.butter(spec.order, spec.cutoff_hz, fs=fs, output="sos")
    causal = signal.sosfilt(sos, noisy)
    assert peak_lag(causal) >= 5
    assert phase(clean) - phase(causal) > 0.1


@pytest.mark.parametrize("spec", [BUTTER, OPENSIM, FilterSpec(2.0, 2, "butter")], ids=str)
def test_constant_passes_unchanged(spec):
    t = np.arange(120) / 60.0
    Y = np.tile([3.7, -2.0, 0.0, 1e3], (t.size, 1))
    np.testing.assert_allclose(lowpass(t, Y, spec), Y, rtol=1e-12, atol=1e-12)
    k = differentiate(t, Y, spec)
    np.testing.assert_allclose(k.q, Y, rtol=1e-12, atol=1e-12)
    assert np.abs(k.qd).max() < 1e-8
    assert np.abs(k.qdd).max() < 1e-6


def gait_like(t: np.ndarray) -> tuple[np.ndarray, list[tuple[float, float, float]]]:
    """Knee-angle-like signal: stride 1.1 s, four harmonics, radians."""
    f0 = 1.0 / 1.1
    harmonics = [(1, 0.45, 0.3), (2, 0.25, 1.9), (3, 0.08, -0.7), (4, 0.03, 2.4)]
    y = -0.6 + sum(a * np.sin(2 * np.pi * h * f0 * t + p) for h, a, p in harmonics)
    return y, [(h * f0, a, p) for h, a, p in harmonics]


def test_methods_agree_on_gait_like_signal():
    """butter (order 4) vs opensim (order 3) at 6 Hz, 100 Hz, 3 s.

    Both are zero-phase, so away from the ends each harmonic of amplitude a_k
    at f_k is scaled by G(f_k) = 1 / (1 + (f_k/6)^(2n)) and the difference is
    at most sum_k a_k |G_4(f_k) - G_3(f_k)| (about 1.6e-3 rad here, mostly
    the 3.6 Hz harmonic). We allow that bound plus 1e-4 rad for end transients
    0.5 s away from the ends; near the ends (all samples) the two paddings
    differ and 0.02 rad (about 1 degree) is allowed.
    With the same order the two agree to 1e-6 rad in the middle second, where
    the end transients (slowest decay exp(-2 pi fc sin(pi/8) t) = exp(-14.4 t))
    have died out.
    """
    t = np.arange(300) / 100.0
    y, parts = gait_like(t)
    yb = lowpass(t, y, BUTTER)
    yo = lowpass(t, y, OPENSIM)
    yo4 = lowpass(t, y, FilterSpec(6.0, 4, "opensim"))
    fs = 100.0
    bound = sum(a * abs(zero_phase_gain(f, BUTTER, fs) - zero_phase_gain(f, OPENSIM, fs)) for f, a, _ in parts)
    assert 5e-4 < bound < 5e-3
    away = (t >= 0.5) & (t <= t[-1] - 0.5)
    assert np.abs(yb - yo)[away].max() <= bound + 1e-4
    assert np.abs(yb - yo).max() < 0.02
    middle = (t >= 1.0) & (t <= t[-1] - 1.0)
    assert np.abs(yb - yo4)[middle].max() < 1e-6
    # Both are close to the truth G * harmonics in the interior.
    for spec, got in ((BUTTER, yb), (OPENSIM, yo)):
        want = -0.6 + sum(a * zero_phase_gain(f, spec, fs) * np.sin(2 * np.pi * f * t + p) for f, a, p in parts)
        assert np.abs(got - want)[away].max() < 1e-4


def opensim_reference_filtfilt(y: np.ndarray, dt: float, fc: float, order: int) -> np.ndarray:
    """Plain-loop transcription of the OpenSim scheme, for one column.

    pad(N/2) by point reflection; each pass copies the first `order` samples
    and runs the difference equation from there; reverse, again, reverse.
    """
    n = len(y)
    p = n // 2
    pre = [2 * y[0] - y[p - i] for i in range(p)]
    post = [2 * y[-1] - y[n - 2 - i] for i in range(p)]
    x = np.array(pre + list(y) + post)
    b, a = signal.butter(order, fc, fs=1.0 / dt)

    def one_pass(s):
        out = np.array(s, dtype=float)
        for i in range(order, len(s)):
            acc = sum(b[k] * s[i - k] for k in range(order + 1))
            acc -= sum(a[k] * out[i - k] for k in range(1, order + 1))
            out[i] = acc
        return out

    z = one_pass(one_pass(x)[::-1])[::-1]
    return z[p : p + n]


def test_opensim_filter_coefficients_are_butterworth_order3():
    """OpenSim's Signal::LowpassIIR coefficient formulas (tan pre-warped
    bilinear transform) equal scipy's 3rd-order Butterworth design."""
    for fs, fc in ((60.0, 6.0), (100.0, 6.0), (1000.0, 15.0), (120.0, 50.0)):
        wa = math.tan(2 * math.pi * fc / fs / 2)
        den = (wa + 1) * (wa * wa + wa + 1)
        b_os = wa**3 / den * np.array([1, 3, 3, 1])
        a_os = np.array([
            1.0,
            (3 * wa**3 + 2 * wa**2 - 2 * wa - 3) / den,
            (3 * wa**3 - 2 * wa**2 - 2 * wa + 3) / den,
            (wa - 1) * (wa**2 - wa + 1) / den,
        ])
        b, a = signal.butter(3, fc, fs=fs)
        np.testing.assert_allclose(b, b_os, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a, a_os, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_opensim_method_matches_loop_reference(order):
    rng = np.random.default_rng(order)
    dt = 0.01
    t = np.arange(57) * dt
    Y = np.stack([gait_like(t)[0] + 0.01 * rng.normal(size=t.size), rng.normal(size=t.size)], axis=1)
    got = lowpass(t, Y, FilterSpec(8.0, order, "opensim"))
    for j in range(Y.shape[1]):
        want = opensim_reference_filtfilt(Y[:, j], dt, 8.0, order)
        np.testing.assert_allclose(got[:, j], want, rtol=0, atol=1e-12 * np.abs(want).max())
    # and it is not the same as scipy's filtfilt (different end handling)
    assert np.abs(got - lowpass(t, Y, FilterSpec(8.0, order, "butter"))).max() > 1e-6


def test_opensim_method_matches_opensim_library():
    """Our "opensim" scheme against OpenSim's own Storage.pad + lowpassIIR.

    Times are multiples of 1/64 s, exact in binary, so OpenSim sees uniform
    sampling and does not resample.
    """
    osim = pytest.importorskip("opensim")
    dt = 1.0 / 64.0
    n = 90
    t = np.arange(n) * dt
    rng = np.random.default_rng(7)
    Y = np.stack([gait_like(t)[0] + 0.01 * rng.normal(size=n), np.cos(7.0 * t) + 0.1 * t], axis=1)
    sto = osim.Storage()
    labels = osim.ArrayStr()
    for name in ("time", "a", "b"):
        labels.append(name)
    sto.setColumnLabels(labels)
    for i in range(n):
        row = osim.Vector(2, 0.0)
        row.set(0, float(Y[i, 0]))
        row.set(1, float(Y[i, 1]))
        sto.append(float(t[i]), row)
    sto.pad(sto.getSize() // 2)
    sto.lowpassIIR(6.0)
    pad = n // 2
    assert sto.getSize() == n + 2 * pad
    want = np.empty_like(Y)
    for j, name in enumerate(("a", "b")):
        col = osim.ArrayDouble()
        sto.getDataColumn(name, col, sto.getFirstTime())
        full = np.array([col.get(i) for i in range(col.getSize())])
        want[:, j] = full[pad : pad + n]
    got = lowpass(t, Y, FilterSpec(6.0, 3, "opensim"))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)


def test_nonuniform_sampling_is_resampled_with_warning():
    rng = np.random.default_rng(11)
    n, dt = 300, 0.01
    t = np.arange(n) * dt + rng.uniform(-0.2, 0.2, n) * dt
    f = 1.2
    w = 2 * math.pi * f
    y = np.sin(w * t)
    with pytest.warns(UserWarning, match="resampl"):
        k = differentiate(t, y, BUTTER)
    away = (t > 0.5) & (t < t[-1] - 0.5)
    assert np.abs(k.q[away, 0] - y[away]).max() < 1e-3
    assert np.abs(k.qd[away, 0] - w * np.cos(w * t[away])).max() / w < 1e-3
    assert np.abs(k.qdd[away, 0] + w * w * np.sin(w * t[away])).max() / w**2 < 2e-3
    with pytest.warns(UserWarning, match="not uniform"):
        yf = lowpass(t, y, BUTTER)
    assert yf.shape == y.shape
    np.testing.assert_allclose(yf, k.q[:, 0], atol=1e-12)


def test_nearly_uniform_sampling_does_not_warn():
    """Times rounded to 8 decimals (as in .mot files at 60 Hz): no resampling."""
    t = np.round(0.4 + np.arange(73) / 60.0, 8)
    y = np.sin(2 * np.pi * t)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        differentiate(t, y, BUTTER)
        differentiate(t, y, OPENSIM)
        # and no filter never needs uniform times
        differentiate(t * (1 + 0.01 * np.sin(t)), y, NO_FILTER)


# --------------------------------------------------------------------------
# Guards
# --------------------------------------------------------------------------


@pytest.mark.parametrize("method,order", [("butter", 4), ("opensim", 3)])
def test_cutoff_at_or_above_nyquist(method, order):
    t = np.arange(50) / 20.0  # 20 Hz, Nyquist 10 Hz
    y = np.sin(t)
    for fc in (10.0, 12.5):
        with pytest.raises(InputError) as e:
            differentiate(t, y, FilterSpec(fc, order, method))
        msg = str(e.value)
        assert "\n" not in msg
        assert f"cut-off {fc:g} Hz is at or above the Nyquist frequency 10 Hz" in msg
        assert "sampling 20 Hz" in msg
    lowpass(t, y, FilterSpec(9.9, order, method))  # just below is fine


def test_too_few_samples():
    t = np.arange(10) / 100.0
    y = np.sin(t)
    # sosfiltfilt pads 3 * (2 * 2 + 1) = 15 samples for order 4: needs 16.
    with pytest.raises(InputError, match="at least 16 samples, got 10"):
        differentiate(t, y, BUTTER)
    # order 3 has one first-order section: 3 * (5 - 1) = 12, needs 13
    t13 = np.arange(13) / 100.0
    differentiate(t13, np.sin(t13), FilterSpec(6.0, 3, "butter"))
    with pytest.raises(InputError, match="at least 13 samples, got 12"):
        differentiate(t13[:12], np.sin(t13[:12]), FilterSpec(6.0, 3, "butter"))
    # the quintic spline needs 6 samples even without filtering
    with pytest.raises(InputError, match="at least 6 samples, got 5"):
        differentiate(t[:5], y[:5], NO_FILTER)
    differentiate(t[:6], y[:6], NO_FILTER)
    with pytest.raises(InputError, match="at least 6 samples"):
        differentiate(t[:5], y[:5], OPENSIM)
    with pytest.raises(InputError, match="at least 6 samples"):
        resample(t[:5], y[:5], 50.0)


def test_non_finite_and_bad_times():
    t = np.arange(30) / 100.0
    Y = np.stack([np.sin(t), np.cos(t)], axis=1)
    for bad in (np.nan, np.inf, -np.inf):
        Yb = Y.copy()
        Yb[7, 1] = bad
        with pytest.raises(InputError, match="non-finite.*sample 7, column 1"):
            differentiate(t, Yb, NO_FILTER)
        with pytest.raises(InputError, match="non-finite"):
            lowpass(t, Yb, BUTTER)
        tb = t.copy()
        tb[3] = bad
        with pytest.raises(InputError, match="non-finite"):
            differentiate(tb, Y, NO_FILTER)
    t_dup = t.copy()
    t_dup[5] = t_dup[4]
    with pytest.raises(InputError, match="strictly increasing"):
        differentiate(t_dup, Y, NO_FILTER)
    with pytest.raises(InputError, match="strictly increasing"):
        lowpass(t[::-1], Y, BUTTER)
    with pytest.raises(InputError, match="rows"):
        differentiate(t, Y[:-1], NO_FILTER)


def test_times_outside_range_raise():
    t = 0.4 + np.arange(50) / 100.0
    y = np.sin(t)
    for bad in ([0.39], [t[-1] + 1e-3], [0.5, 0.6, 2.0]):
        with pytest.raises(InputError, match="outside the data's time range"):
            differentiate(t, y, BUTTER, times=bad)
    with pytest.raises(InputError, match="non-finite"):
        differentiate(t, y, BUTTER, times=[0.5, np.nan])
    # the end points themselves (and rounding of them) are inside
    k = differentiate(t, y, BUTTER, times=[t[0], t[-1] * (1 + 1e-15), 0.6])
    assert k.time[1] == t[-1]
    assert k.q.shape == (3, 1)
    k1 = differentiate(t, y, BUTTER, times=0.6)  # a scalar is one instant
    assert k1.q.shape == (1, 1)


def test_resample_uniform_and_exact_on_polynomials():
    rng = np.random.default_rng(5)
    d = rng.uniform(0.7, 1.3, 59)
    t = 0.2 + np.concatenate([[0.0], np.cumsum(d)]) * 1.5 / d.sum()
    polys = poly_columns(rng, degrees=(2, 5))
    tn, Yn = resample(t, eval_columns(polys, t - 1.0), 120.0)
    np.testing.assert_allclose(np.diff(tn), 1 / 120.0, rtol=1e-9)
    assert tn[0] == t[0] and tn[-1] <= t[-1] and t[-1] - tn[-1] < 1 / 120.0
    assert len(tn) == 181  # 1.5 s at 120 Hz, both ends
    np.testing.assert_allclose(Yn, eval_columns(polys, tn - 1.0), atol=1e-10)
    t1, y1 = resample(t, np.sin(t), 50.0)
    assert y1.ndim == 1 and y1.shape == t1.shape
    with pytest.raises(InputError, match="positive"):
        resample(t, np.sin(t), 0.0)


def test_vectorised_columns_are_independent():
    """Filtering/differentiating columns together equals doing them one by one."""
    t = np.arange(200) / 100.0
    rng = np.random.default_rng(9)
    Y = np.cumsum(rng.normal(size=(200, 5)), axis=0) * 0.01
    for spec in (BUTTER, OPENSIM):
        k = differentiate(t, Y, spec)
        for j in (0, 3):
            kj = differentiate(t, Y[:, j], spec)
            np.testing.assert_allclose(k.qdd[:, j], kj.qdd[:, 0], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(k.q[:, j], kj.q[:, 0], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------
# Real data
# --------------------------------------------------------------------------


def read_mot(path) -> tuple[list[str], np.ndarray]:
    lines = open(path).read().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    labels = lines[end + 1].split()
    data = np.array([[float(v) for v in line.split()] for line in lines[end + 2 :] if line.strip()])
    return labels, data


def test_gait2354_knee_angle():
    """subject01_walk1 IK (60 Hz, 73 frames): knee angle filtered at 6 Hz.

    The filtered angle stays within 2 degrees of the raw one (it is within
    about 0.5); its second derivative is finite and within 150 rad/s^2
    (walking knee accelerations peak near 100 rad/s^2, about 97 here), which
    the unfiltered spline exceeds (about 370 rad/s^2, from IK noise); and the
    6 Hz filter cuts the mean absolute third difference of qdd at least
    tenfold (about 170-fold here).
    """
    try:
        from cfmest.data import data_path

        p = data_path("opensim-gait2354-subject01/subject01_walk1_ik.mot")
    except DataNotFoundError as exc:
        from conftest import no_data  # skip, or fail under CFMEST_REQUIRE_DATA

        no_data(exc)
    labels, data = read_mot(p)
    t = data[:, 0]
    knee = np.deg2rad(data[:, labels.index("knee_angle_r")])
    assert 70 <= t.size <= 80
    raw = differentiate(t, knee, NO_FILTER)
    for spec in (BUTTER, OPENSIM):
        k = differentiate(t, knee, spec)
        assert np.rad2deg(np.abs(k.q[:, 0] - knee)).max() < 2.0
        assert np.isfinite(k.qd).all() and np.isfinite(k.qdd).all()
        assert np.abs(k.qd).max() < 15.0  # rad/s
        assert np.abs(k.qdd).max() < 150.0  # rad/s^2
        rough = lambda a: np.abs(np.diff(a[:, 0], 3)).mean()  # noqa: E731
        assert rough(k.qdd) < 0.1 * rough(raw.qdd)
    assert np.abs(raw.qdd).max() > 150.0  # so the bound above means something
    # Knee flexion range in walking is about 60 degrees: the signal is real.
    assert 40 < np.rad2deg(np.ptp(knee)) < 80
