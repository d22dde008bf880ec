"""Butterworth low-pass design and OpenSim's IIR passes, without SciPy's signal package.

``scipy.signal`` takes about a second to import, more than filtering a long motion takes;
the OpenSim scheme (:mod:`cfmest.motion.kinematics`) needs only the Butterworth coefficients
and the difference equation, so they are here:

* :func:`butter_ba` designs the digital Butterworth low-pass as SciPy's ``butter(order,
  cutoff, fs=fs)`` does: the analog prototype's poles ``−exp(iπ(2k − N + 1)/2N)``, scaled to
  the pre-warped cut-off ``4 tan(π W/2)`` (``W = 2 f_c / f_s``), the bilinear transform with
  ``N`` zeros at ``z = −1`` and unit gain at DC, expanded to polynomials;
* :func:`opensim_pass` runs one causal pass as OpenSim's ``Signal::LowpassIIR`` does: the first
  ``p`` outputs copy the input, then ``y_i = Σ_k b_k x_{i−k} − Σ_{k≥1} a_k y_{i−k}`` (compiled).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def butter_ba(order: int, cutoff: float, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of the digital Butterworth low-pass of ``order`` at ``cutoff`` Hz for sampling
    rate ``fs`` Hz (``a[0] = 1``), as ``scipy.signal.butter(order, cutoff, fs=fs)``."""
    Wn = 2.0 * cutoff / fs
    N = int(order)
    p = -np.exp(1j * np.pi * np.arange(-N + 1, N, 2) / (2 * N))  # analog prototype
    warped = 2.0 * 2.0 * math.tan(math.pi * Wn / 2.0)  # pre-warped, for the internal rate 2
    p = warped * p
    k = warped ** N
    fs2 = 4.0  # 2 × the internal rate
    p_z = (fs2 + p) / (fs2 - p)  # bilinear transform
    z_z = -np.ones(N)
    k_z = k * np.real(1.0 / np.prod(fs2 - p))
    b = k_z * np.poly(z_z)
    a = np.real(np.poly(p_z))
    return np.real(b).astype(float), a.astype(float)


@njit(cache=True, nogil=True)
def _passes(b, a, x, y):
    p = a.shape[0] - 1
    n, m = x.shape
    for i in range(min(p, n)):
        for j in range(m):
            y[i, j] = x[i, j]
    acc = np.empty(m)
    for i in range(p, n):  # row by row (the columns are contiguous), each column's sum in the same order
        for j in range(m):
            acc[j] = 0.0
        for k in range(p + 1):
            for j in range(m):
                acc[j] += b[k] * x[i - k, j]
        for k in range(1, p + 1):
            for j in range(m):
                acc[j] -= a[k] * y[i - k, j]
        for j in range(m):
            y[i, j] = acc[j]


def opensim_pass(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """One causal pass down the first axis of ``x`` (n, ...) with OpenSim's start-up."""
    x = np.asarray(x, float)
    flat = np.ascontiguousarray(x.reshape(x.shape[0], -1))
    y = np.empty_like(flat)
    _passes(np.asarray(b, float), np.asarray(a, float), flat, y)
    return y.reshape(x.shape)
