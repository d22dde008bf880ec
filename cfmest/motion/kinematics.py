"""Smooth coordinate trajectories and their first and second time derivatives.

Inverse dynamics needs generalised coordinates :math:`q(t)`, velocities
:math:`\\dot q(t)` and accelerations :math:`\\ddot q(t)` at the same instants.
Motion capture gives noisy samples :math:`Y_{ij} = q_j(t_i)`, so the pipeline
here is

1. optional zero-lag low-pass filtering of each column (:func:`lowpass`);
2. an interpolating quintic spline through the filtered samples,

   .. math:: s_j(t) = \\sum_m c_{jm} B_{m,5}(t), \\qquad s_j(t_i) = \\tilde Y_{ij},

   built with :func:`scipy.interpolate.make_interp_spline` (``k=5``,
   not-a-knot end conditions);
3. analytic evaluation of :math:`s_j`, :math:`s_j'` and :math:`s_j''` at the
   requested times (:func:`differentiate`).

A quintic spline has a continuous second derivative (in fact :math:`C^4`), so
the accelerations are smooth, and it reproduces polynomials of degree up to 5
exactly: without filtering, the derivatives of such a polynomial come back
to rounding error.

Two filters are offered (:class:`FilterSpec`):

``"butter"``
    A Butterworth low-pass of order :math:`n` (one pass,
    :math:`|H(f)|^2 = 1/(1 + (f/f_c)^{2n})`) designed as second-order sections
    with :func:`scipy.signal.butter` and run forward and backward with
    :func:`scipy.signal.sosfiltfilt` (scipy's default odd extension of
    ``3 * (2 * n_sections + 1 - ...)`` samples at each end). The forward-backward
    gain is :math:`|H(f)|^2`, i.e. 1/2 at the cut-off, and the phase is zero.

``"opensim"``
    The scheme of OpenSim's ``InverseDynamicsTool``: the signal is first padded
    at both ends by ``N // 2`` samples of odd (point) reflection about the end
    values (``Storage::pad(size/2)``),

    .. math:: y(t_0 - k\\,\\Delta t) = 2 y(t_0) - y(t_0 + k\\,\\Delta t), \\qquad
              y(t_N + k\\,\\Delta t) = 2 y(t_N) - y(t_N - k\\,\\Delta t),

    then filtered by a Butterworth IIR in transfer-function (``b, a``) form run
    forward, over the reversed result, and reversed back
    (``Signal::LowpassIIR``), with OpenSim's start-up rule: in each pass the
    first ``order`` outputs are copies of the inputs and the recursion starts
    after them (:mod:`cfmest.motion.iir`). Finally the padding is removed. OpenSim's own filter is of
    order 3 (bilinear transform with pre-warping, the same design as
    ``scipy.signal.butter(3, fc, fs=fs)``); set ``FilterSpec(order=3,
    method="opensim")`` to reproduce it. Unlike OpenSim, which clamps a
    cut-off at or above Nyquist to 0.49 of the sampling rate with a warning,
    this module refuses it; and OpenSim fits its spline through the padded
    samples, whereas here the spline goes through the unpadded filtered
    samples only (same values inside the trial, slightly different derivatives
    within a few samples of its ends).

Both filters need uniform sampling. Samples whose spacing varies by more
than 1e-6 relative (standard deviation over mean of ``diff(t)``) are first
resampled by a quintic spline onto a uniform grid spanning exactly
``[t[0], t[-1]]`` at (very nearly) the median sampling rate, filtered there,
and the filtered grid is what the output spline interpolates. A
:class:`UserWarning` says so.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


from ..errors import InputError

__all__ = ["FilterSpec", "Kinematics", "lowpass", "differentiate", "resample"]


def _signal():
    """``scipy.signal``, imported on first use: it takes about a second, which a command
    that stops at a bad input file should not pay."""
    from scipy import signal

    return signal

#: Relative variation of the sample spacing (std/mean of diff(t)) above which
#: the samples count as non-uniform and are resampled before filtering.
UNIFORM_RTOL = 1e-6
#: Degree of the interpolating spline.
SPLINE_DEGREE = 5
#: Fewest samples the quintic spline accepts.
MIN_SPLINE_SAMPLES = SPLINE_DEGREE + 1
#: Known filter schemes.
METHODS = ("butter", "opensim")
#: Requested times this close (relative to the trial's duration) outside
#: ``[t[0], t[-1]]`` are taken as rounding and clipped onto the range.
TIME_RANGE_RTOL = 1e-9

FloatArray = NDArray[np.float64]


#: Highest Butterworth order of one pass that :class:`FilterSpec` accepts.
MAX_ORDER = 8


@dataclass(frozen=True)
class FilterSpec:
    """How to low-pass coordinates before differentiating them.

    Attributes:
        cutoff_hz: Cut-off frequency :math:`f_c` in Hz. ``None`` or ``0`` means no
            filtering; a negative or non-finite value is refused.
        order: Order :math:`n` of the Butterworth design used in ONE pass. The
            signal is filtered twice (forward and backward), so the overall
            magnitude response is :math:`1/(1 + (f/f_c)^{2n})` and the gain at
            the cut-off is 1/2. OpenSim uses 3. At most :data:`MAX_ORDER`.
        method: ``"butter"`` (:func:`scipy.signal.sosfiltfilt`, scipy's odd
            padding) or ``"opensim"`` (OpenSim's half-length odd reflection and
            forward-backward IIR); see the module docstring.

    The defaults are the command line's (:data:`DEFAULT_FILTER`): OpenSim's own scheme,
    6 Hz, order 3.

    Raises:
        InputError: For an order outside 1..:data:`MAX_ORDER`, an unknown method or a
            negative or non-finite cut-off.
    """

    cutoff_hz: float | None = 6.0
    order: int = 3
    method: str = "opensim"

    def __post_init__(self) -> None:
        if isinstance(self.order, bool) or not isinstance(self.order, (int, np.integer)):
            raise InputError(f"filter order must be an integer, got {self.order!r}")
        if not 1 <= self.order <= MAX_ORDER:
            raise InputError(f"filter order must be between 1 and {MAX_ORDER}, got {self.order} (biomechanics uses "
                             "2-4; higher orders are numerically unstable in the forward-backward IIR form)")
        if self.method not in METHODS:
            raise InputError(
                f"unknown filter method {self.method!r} (known: {', '.join(METHODS)})"
            )
        if self.cutoff_hz is not None:
            try:
                c = float(self.cutoff_hz)
            except (TypeError, ValueError):
                raise InputError(f"cut-off frequency must be a number, got {self.cutoff_hz!r}") from None
            if not np.isfinite(c) or c < 0:
                raise InputError(f"cut-off frequency must be a finite number >= 0 Hz (0 = no filter), got {c:g}")

    @property
    def enabled(self) -> bool:
        """Whether this spec filters at all (a positive cut-off is set)."""
        return self.cutoff_hz is not None and float(self.cutoff_hz) > 0.0

    def min_samples(self) -> int:
        """Fewest samples the filter itself can process (the spline needs 6).

        For ``"butter"``, :func:`scipy.signal.sosfiltfilt` needs more samples
        than its padding, ``3 * (2 * n_sections + 1 - n_first_order)``; for
        ``"opensim"`` the start-up rule needs more samples than the order.
        """
        if not self.enabled:
            return 1
        if self.method == "butter":
            # The section structure (hence the padding) does not depend on the cut-off.
            sos = _signal().butter(self.order, 0.25, output="sos")
            return _sosfiltfilt_padlen(sos) + 1
        return self.order + 1


def warm_up() -> None:
    """Load what the default scheme runs on, once per process (SciPy's interpolation and the
    compiled IIR pass), so that a timing of the filtering is of the filtering."""
    from scipy import interpolate  # noqa: F401

    from .iir import opensim_pass

    opensim_pass(np.array([1.0, 0.0]), np.array([1.0, 0.0]), np.zeros((2, 1)))


#: The filter cfmest uses unless told otherwise, in Python as on the command line: OpenSim's own
#: (6 Hz, 3rd order, forward-backward).
DEFAULT_FILTER = FilterSpec(6.0, order=3, method="opensim")


@dataclass(frozen=True)
class Kinematics:
    """Coordinates and their time derivatives at a set of instants.

    The arrays are copied on construction and made read-only.

    Attributes:
        time: Instants :math:`t_i`, shape ``(N,)``, in s.
        q: Values :math:`q_j(t_i)`, shape ``(N, n)``.
        qd: First derivatives :math:`\\dot q_j(t_i)`, shape ``(N, n)``.
        qdd: Second derivatives :math:`\\ddot q_j(t_i)`, shape ``(N, n)``.

    Raises:
        InputError: When the shapes do not match.
    """

    time: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray

    def __post_init__(self) -> None:
        time = np.array(self.time, dtype=float)
        if time.ndim != 1:
            raise InputError(f"Kinematics.time must be 1-D, got shape {time.shape}")
        n_frames = time.shape[0]
        arrays = {"time": time}
        for name in ("q", "qd", "qdd"):
            a = np.array(getattr(self, name), dtype=float)
            if a.ndim != 2 or a.shape[0] != n_frames:
                raise InputError(
                    f"Kinematics.{name} must have shape ({n_frames}, n), got {a.shape}"
                )
            arrays[name] = a
        if not (arrays["q"].shape == arrays["qd"].shape == arrays["qdd"].shape):
            raise InputError(
                "Kinematics.q, qd and qdd must have the same shape, got "
                f"{arrays['q'].shape}, {arrays['qd'].shape} and {arrays['qdd'].shape}"
            )
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_frames(self) -> int:
        """Number of instants N."""
        return int(self.time.shape[0])

    @property
    def n_coords(self) -> int:
        """Number of coordinates n."""
        return int(self.q.shape[1])


# --------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------


def _as_time(t: ArrayLike) -> FloatArray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise InputError(f"times must be a 1-D array, got shape {t.shape}")
    if t.size == 0:
        raise InputError("no samples")
    bad = ~np.isfinite(t)
    if bad.any():
        raise InputError(
            f"times contain {int(bad.sum())} non-finite value(s) (NaN or inf), "
            f"first at sample {int(np.argmax(bad))}"
        )
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.argmax(d <= 0))
        raise InputError(
            f"times must be strictly increasing, but t[{i + 1}] = {t[i + 1]!r} "
            f"follows t[{i}] = {t[i]!r}"
        )
    return t


def _as_values(Y: ArrayLike, n_frames: int) -> tuple[FloatArray, bool]:
    """Y as a float (N, n) array, and whether it was given 1-D."""
    Y = np.asarray(Y, dtype=float)
    one_d = Y.ndim == 1
    if one_d:
        Y = Y[:, None]
    if Y.ndim != 2:
        raise InputError(f"values must be a 1-D or 2-D array, got shape {Y.shape}")
    if Y.shape[0] != n_frames:
        raise InputError(f"values have {Y.shape[0]} rows but there are {n_frames} times")
    bad = ~np.isfinite(Y)
    if bad.any():
        row, col = np.unravel_index(int(np.argmax(bad)), Y.shape)
        raise InputError(
            f"values contain {int(bad.sum())} non-finite value(s) (NaN or inf), "
            f"first at sample {row}, column {col}"
        )
    return Y, one_d


def _check_spline_samples(n: int) -> None:
    if n < MIN_SPLINE_SAMPLES:
        raise InputError(
            f"a quintic spline needs at least {MIN_SPLINE_SAMPLES} samples, got {n}"
        )


def _check_filter_samples(n: int, spec: FilterSpec) -> None:
    need = spec.min_samples()
    if n < need:
        raise InputError(
            f"low-pass filtering ({spec.method}, order {spec.order}) needs at least "
            f"{need} samples, got {n}"
        )


def _sosfiltfilt_padlen(sos: np.ndarray) -> int:
    """Default padding of :func:`scipy.signal.sosfiltfilt` for these sections."""
    n_first_order = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * (2 * len(sos) + 1 - n_first_order)


def _is_uniform(t: FloatArray) -> bool:
    d = np.diff(t)
    if d.size < 2:
        return True
    return float(np.std(d) / np.mean(d)) <= UNIFORM_RTOL


def _uniform_grid(t: FloatArray) -> FloatArray:
    """Uniform grid over exactly [t[0], t[-1]] at close to the median rate."""
    dt = float(np.median(np.diff(t)))
    m = max(1, int(round((t[-1] - t[0]) / dt)))
    return np.linspace(t[0], t[-1], m + 1)


def _spline(t: FloatArray, Y: FloatArray):  # a scipy.interpolate.BSpline (scipy imported inside)
    from scipy.interpolate import make_interp_spline

    _check_spline_samples(t.shape[0])
    return make_interp_spline(t, Y, k=SPLINE_DEGREE, axis=0)


# --------------------------------------------------------------------------
# Filters on uniform samples
# --------------------------------------------------------------------------


def _check_nyquist(cutoff: float, dt: float) -> float:
    fs = 1.0 / dt
    nyquist = 0.5 * fs
    if cutoff >= nyquist:
        raise InputError(
            f"low-pass cut-off {cutoff:g} Hz is at or above the Nyquist frequency "
            f"{nyquist:g} Hz of the data (sampling {fs:g} Hz)"
        )
    return fs


def _opensim_filtfilt(Y: FloatArray, fs: float, cutoff: float, order: int) -> FloatArray:
    """OpenSim's pad(N/2) + forward-backward IIR + unpad, column-wise."""
    n = Y.shape[0]
    pad = n // 2
    before = 2.0 * Y[0] - Y[np.arange(pad, 0, -1)]
    after = 2.0 * Y[-1] - Y[np.arange(n - 2, n - 2 - pad, -1)]
    x = np.concatenate([before, Y, after], axis=0)
    from .iir import butter_ba, opensim_pass  # no scipy.signal: ~1 s to import

    b, a = butter_ba(order, cutoff, fs)
    y = opensim_pass(b, a, x)
    y = opensim_pass(b, a, y[::-1])[::-1]
    return np.ascontiguousarray(y[pad : pad + n])


def _filter_uniform(Y: FloatArray, dt: float, spec: FilterSpec) -> FloatArray:
    assert spec.cutoff_hz is not None  # called only to filter
    cutoff = float(spec.cutoff_hz)
    fs = _check_nyquist(cutoff, dt)
    _check_filter_samples(Y.shape[0], spec)
    if spec.method == "butter":
        signal = _signal()
        sos = signal.butter(spec.order, cutoff, fs=fs, output="sos")
        return signal.sosfiltfilt(sos, Y, axis=0)
    return _opensim_filtfilt(Y, fs, cutoff, spec.order)


def _filtered_samples(
    t: FloatArray, Y: FloatArray, spec: FilterSpec
) -> tuple[FloatArray, FloatArray]:
    """Filtered samples and their (uniform) times, resampling if need be."""
    if not spec.enabled:
        return t, Y.copy()
    if t.shape[0] < 2:
        _check_filter_samples(t.shape[0], spec)
        _check_spline_samples(t.shape[0])
    if _is_uniform(t):
        dt = (t[-1] - t[0]) / (t.shape[0] - 1)
        return t, _filter_uniform(Y, dt, spec)
    grid = _uniform_grid(t)
    d = np.diff(t)
    warnings.warn(
        f"sample spacing is not uniform (std/mean of diff(t) = {np.std(d) / np.mean(d):.2g} "
        f"> {UNIFORM_RTOL:g}); resampling {t.shape[0]} samples onto a uniform grid of "
        f"{grid.shape[0]} at {(grid.shape[0] - 1) / (t[-1] - t[0]):.6g} Hz by quintic "
        "spline before filtering",
        UserWarning,
        stacklevel=3,
    )
    Yg = _spline(t, Y)(grid)
    return grid, _filter_uniform(Yg, grid[1] - grid[0], spec)


# --------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------


def lowpass(t: ArrayLike, Y: ArrayLike, spec: FilterSpec) -> FloatArray:
    """Zero-lag low-pass filtered copy of sampled signals.

    Each column :math:`y_j` is filtered forward and backward, so the result is
    :math:`\\tilde y_j = \\mathcal{F}^{-1}[\\,|H(f)|^2\\,\\mathcal{F}[y_j]\\,]`
    up to end effects: a real, non-negative gain and no phase shift. With
    :math:`|H(f)|^2 = 1/(1 + (f/f_c)^{2n})`, constants pass unchanged and the
    gain at the cut-off :math:`f_c` is 1/2. See the module docstring for the
    ``"butter"`` and ``"opensim"`` end treatments.

    Args:
        t: Sample times, shape ``(N,)``, strictly increasing, in s.
        Y: Samples, shape ``(N,)`` or ``(N, n)``; one signal per column.
        spec: The filter. With no cut-off, a copy of ``Y`` is returned.

    Returns:
        The filtered samples at the times ``t``, with the shape of ``Y``. Non-
        uniform samples are resampled, filtered and splined back onto ``t``
        (with a :class:`UserWarning`).

    Raises:
        InputError: Non-finite or mis-shaped input, times not strictly
            increasing, a cut-off at or above the Nyquist frequency, or too few
            samples for the filter (or for the resampling spline).
    """
    t = _as_time(t)
    Y2, one_d = _as_values(Y, t.shape[0])
    tf, Yf = _filtered_samples(t, Y2, spec)
    if tf is not t:
        Yf = _spline(tf, Yf)(t)
    return Yf[:, 0] if one_d else Yf


def differentiate(
    t: ArrayLike,
    Y: ArrayLike,
    spec: FilterSpec = FilterSpec(),
    times: ArrayLike | None = None,
) -> Kinematics:
    """Smooth values, velocities and accelerations of sampled coordinates.

    The samples are low-pass filtered per ``spec`` (:func:`lowpass`), then a
    quintic interpolating spline :math:`s_j` is fitted through the filtered
    samples of each column and evaluated with its exact derivatives,

    .. math:: q_j(\\tau) = s_j(\\tau), \\quad \\dot q_j(\\tau) = s_j'(\\tau),
              \\quad \\ddot q_j(\\tau) = s_j''(\\tau).

    Without filtering, polynomials of degree :math:`\\le 5` are reproduced
    exactly (to rounding), with their derivatives, anywhere in the range.

    Args:
        t: Sample times, shape ``(N,)``, strictly increasing, in s.
        Y: Samples, shape ``(N, n)`` (or ``(N,)`` for one signal), SI units,
            angles in radians.
        spec: The filter; ``FilterSpec(cutoff_hz=None)`` for none. Default:
            4th-order Butterworth at 6 Hz, forward and backward.
        times: Where to evaluate, shape ``(M,)``; default ``t``. Must lie in
            ``[t[0], t[-1]]`` (values outside by less than 1e-9 of the
            duration are taken as rounding and clipped).

    Returns:
        A :class:`Kinematics` at ``times``, arrays of shape ``(M, n)``.

    Raises:
        InputError: Non-finite or mis-shaped input, times not strictly
            increasing, fewer than 6 samples, too few samples for the filter,
            a cut-off at or above the Nyquist frequency, or ``times`` outside
            the data's time range.
    """
    t = _as_time(t)
    Y2, _ = _as_values(Y, t.shape[0])
    _check_spline_samples(t.shape[0])
    if times is None:
        tau = t.copy()
    else:
        tau = np.atleast_1d(np.asarray(times, dtype=float))
        if tau.ndim != 1:
            raise InputError(f"requested times must be 1-D, got shape {tau.shape}")
        if not np.isfinite(tau).all():
            raise InputError("requested times contain non-finite values (NaN or inf)")
        tol = TIME_RANGE_RTOL * (t[-1] - t[0])
        out = (tau < t[0] - tol) | (tau > t[-1] + tol)
        if out.any():
            raise InputError(
                f"{int(out.sum())} requested time(s), e.g. {tau[np.argmax(out)]!r} s, are "
                f"outside the data's time range [{t[0]!r}, {t[-1]!r}] s; "
                "extrapolation is not done"
            )
        tau = np.clip(tau, t[0], t[-1])
    tf, Yf = _filtered_samples(t, Y2, spec)
    s = _spline(tf, Yf)
    return Kinematics(time=tau, q=s(tau), qd=s(tau, nu=1), qdd=s(tau, nu=2))


def resample(t: ArrayLike, Y: ArrayLike, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """Uniform resampling through the interpolating quintic spline.

    The new times are :math:`t_0 + k / r` for :math:`k = 0, 1, \\dots` while
    they do not pass :math:`t_{N-1}` (the last sample is included when the
    duration is a whole number of periods, up to rounding); the values are
    :math:`s_j(t_0 + k/r)` with :math:`s_j` the quintic spline through the
    samples. No filtering is done.

    Args:
        t: Sample times, shape ``(N,)``, strictly increasing, in s, N >= 6.
        Y: Samples, shape ``(N,)`` or ``(N, n)``.
        rate_hz: New sampling rate :math:`r` in Hz, positive.

    Returns:
        ``(t_new, Y_new)``, with ``Y_new`` shaped like ``Y`` along the other axis.

    Raises:
        InputError: Bad input (as for :func:`differentiate`) or rate.
    """
    t = _as_time(t)
    Y2, one_d = _as_values(Y, t.shape[0])
    try:
        rate = float(rate_hz)
    except (TypeError, ValueError):
        raise InputError(f"sampling rate must be a number, got {rate_hz!r}") from None
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(f"sampling rate must be positive and finite, got {rate_hz!r} Hz")
    s = _spline(t, Y2)
    m = int(np.floor((t[-1] - t[0]) * rate * (1.0 + 1e-12) + 1e-9))
    t_new = t[0] + np.arange(m + 1) / rate
    t_new = np.minimum(t_new, t[-1])  # a last point past t[-1] by rounding
    Y_new = s(t_new)
    return t_new, (Y_new[:, 0] if one_d else Y_new)
