"""Doubles as text, compiled: the shortest decimal that reads back to the same double, as ``repr``.

Writing an output file is mostly turning doubles into decimal text. Python's ``repr`` does it
exactly (David Gay's shortest round-trip digits) at ~0.5–1 µs per number, which for the ~50
numbers per frame of ``cfmest estimate`` costs more than the estimate itself. This module does
the same conversion in compiled code, per number:

1. ``x = m 2^e`` (``frexp``); its neighbours are half an ulp away (a quarter below a power of
   two), so a decimal reads back as ``x`` when it lies strictly inside
   ``(x − ulp⁻/2, x + ulp/2)``;
2. ``V = x · 10^(16 − E)`` with ``E = ⌊log10 x⌋`` (corrected so that ``10^16 ≤ V < 10^17``) in
   double-double arithmetic (Dekker's exact product of ``m`` with a two-double ``10^k``, tabled
   exactly from rationals): ~104 bits, enough to place ``V`` and that interval among the integers;
3. for ``n`` digits the candidate is ``V`` rounded (half to even) to a multiple of ``10^(17−n)``;
   the least ``n`` whose candidate lies inside the interval (by more than ``1e-7`` of a unit of
   the 17th digit; ``n = 17`` always does) is the shortest round-trip decimal, and the nearest
   one of that length: ``repr``'s digits;
4. the digits are laid out as ``repr`` does (positional for decimal exponents −4 ≤ ``E`` < 16,
   else ``d.ddde±XX``; ``1.0``, ``-0.0``).

Exact halfway cases (a decimal exactly between two doubles, common among integers near
``10^16``) are decided as reading does: to the even neighbour. The only departure from ``repr``:
a decimal within ``1e-7`` of a unit of the 17th digit of halfway when ``V`` is not exact
(``1e23``, some integers above ``10^17``; never seen among numbers of ordinary magnitude) gets
one digit more, still reading back to the same double. Not-finite values are written as
``nan``/``inf``/``-inf``; an empty cell where asked (``blank_nan``).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numba import njit

_jit = njit(cache=True, nogil=True)

_K0 = 360  #: the table holds 10^k for k in [-_K0, _K0]


def _powers_of_ten():
    """``(hi, lo, b)`` with ``10^k ≈ (hi + lo) 2^b``, ``hi ∈ [1, 2)``, to ~2^-106, for ``k ∈ [−K0, K0]``."""
    n = 2 * _K0 + 1
    hi, lo, b = np.empty(n), np.empty(n), np.empty(n, np.int64)
    for i, k in enumerate(range(-_K0, _K0 + 1)):
        exact = Fraction(10) ** k
        e = exact.numerator.bit_length() - exact.denominator.bit_length()
        m = exact / (Fraction(2) ** e)
        if m < 1:
            e -= 1
            m *= 2
        h = float(m)
        hi[i], lo[i], b[i] = h, float(m - Fraction(h)), e
    return hi, lo, b


_HI, _LO, _B = _powers_of_ten()
_P10 = np.array([10 ** i for i in range(18)], np.int64)


@_jit
def _split(a):
    c = 134217729.0 * a  # 2^27 + 1
    big = c - a
    h = c - big
    return h, a - h


@_jit
def _two_prod(a, b):
    p = a * b
    a1, a2 = _split(a)
    b1, b2 = _split(b)
    return p, ((a1 * b1 - p) + a1 * b2 + a2 * b1) + a2 * b2


@_jit
def _scaled(m, ea, k, HI, LO, B):
    """``m 2^ea 10^k`` as a double-double (``m`` in [0.5, 1)), and whether it is exact."""
    i = k + 360
    p, err = _two_prod(m, HI[i])
    exact = err == 0.0 and LO[i] == 0.0
    err += m * LO[i]
    s = p + err
    t = err - (s - p)
    return math.ldexp(s, ea + B[i]), math.ldexp(t, ea + B[i]), exact


@_jit
def _candidate(n, Vi, frac, w_up, w_down, exact, m, P10):
    """The ``n``-digit candidate ``q`` (``V`` rounded half to even to a multiple of ``10^(17−n)``)
    and whether it reads back (``n = 17`` always does)."""
    P = P10[17 - n]
    q = Vi // P
    r = (Vi - q * P) + frac
    half = 0.5 * P
    if r > half or (r == half and q % 2 == 1):
        q += 1
    if n == 17:
        return q, True
    d = float(q * P - Vi) - frac
    if exact and (d == w_up or d == -w_down):  # exactly halfway: ties go to the even neighbour
        return q, math.ldexp(m, 53) % 2.0 == 0.0
    return q, -w_down + 1e-7 < d < w_up - 1e-7


@_jit
def _shortest(x, HI, LO, B, P10):
    """``(digits, n, decpt)``: the shortest round-trip decimal of ``x > 0`` as an integer of ``n``
    digits and the position of the decimal point (``x ≈ 0.digits × 10^decpt``)."""
    m, ea = math.frexp(x)
    E = int(math.floor(math.log10(x)))
    for _ in range(3):  # 10^16 <= V < 10^17
        vh, vl, exact = _scaled(m, ea, 16 - E, HI, LO, B)
        if vh >= 1e17:
            E += 1
        elif vh < 1e16:
            E -= 1
        else:
            break
    k = 16 - E
    # half-gaps to the neighbours, in units of V (a quarter ulp below a power of two)
    e_ulp = max(ea, -1021) - 53
    up_h, up_l, _ = _scaled(0.5, e_ulp, k, HI, LO, B)
    w_up = up_h + up_l
    w_down = w_up * (0.5 if (m == 0.5 and ea > -1021) else 1.0)
    Vi = np.int64(math.floor(vh))
    frac = (vh - math.floor(vh)) + vl
    while frac < 0.0:
        Vi -= 1
        frac += 1.0
    while frac >= 1.0:
        Vi += 1
        frac -= 1.0
    # the least n whose candidate reads back (monotone in n): most numbers need 15 to 17 digits,
    # so try 15, then 16 and 17 upwards or a bisection of 1..14 downwards
    q15, ok15 = _candidate(15, Vi, frac, w_up, w_down, exact, m, P10)
    if ok15:
        best_q, best_n = q15, 15
        lo_n, hi_n = 1, 14
        while lo_n <= hi_n:
            n = (lo_n + hi_n) // 2
            q, ok = _candidate(n, Vi, frac, w_up, w_down, exact, m, P10)
            if ok:
                best_q, best_n = q, n
                hi_n = n - 1
            else:
                lo_n = n + 1
    else:
        best_q, ok16 = _candidate(16, Vi, frac, w_up, w_down, exact, m, P10)
        best_n = 16
        if not ok16:
            best_q, _ = _candidate(17, Vi, frac, w_up, w_down, exact, m, P10)
            best_n = 17
    decpt = E + 1
    if best_q == P10[best_n]:  # rounded up to 10^n: one digit, the point one further
        best_q, best_n, decpt = np.int64(1), 1, decpt + 1
    while best_n > 1 and best_q % 10 == 0:
        best_q //= 10
        best_n -= 1
    return best_q, best_n, decpt


@_jit
def _put_int(buf, pos, value, ndig):
    for i in range(ndig - 1, -1, -1):
        buf[pos + i] = 48 + value % 10
        value //= 10
    return pos + ndig


@_jit
def _write(x, buf, pos, blank_nan, HI, LO, B, P10):
    """Write ``repr(x)`` into ``buf`` at ``pos``; returns the new position."""
    if not math.isfinite(x):
        if math.isnan(x):
            if blank_nan:
                return pos
            buf[pos], buf[pos + 1], buf[pos + 2] = 110, 97, 110
            return pos + 3
        if x < 0:
            buf[pos] = 45
            pos += 1
        buf[pos], buf[pos + 1], buf[pos + 2] = 105, 110, 102
        return pos + 3
    if x < 0 or (x == 0.0 and math.copysign(1.0, x) < 0):
        buf[pos] = 45
        pos += 1
        x = -x
    if x == 0.0:
        buf[pos], buf[pos + 1], buf[pos + 2] = 48, 46, 48
        return pos + 3
    q, n, decpt = _shortest(x, HI, LO, B, P10)
    if -4 < decpt <= 16:  # positional
        if decpt <= 0:
            buf[pos], buf[pos + 1] = 48, 46
            pos += 2
            for _ in range(-decpt):
                buf[pos] = 48
                pos += 1
            return _put_int(buf, pos, q, n)
        if decpt >= n:
            pos = _put_int(buf, pos, q, n)
            for _ in range(decpt - n):
                buf[pos] = 48
                pos += 1
            buf[pos], buf[pos + 1] = 46, 48
            return pos + 2
        P = P10[n - decpt]
        pos = _put_int(buf, pos, q // P, decpt)
        buf[pos] = 46
        return _put_int(buf, pos + 1, q % P, n - decpt)
    P = P10[n - 1]
    buf[pos] = 48 + q // P
    pos += 1
    if n > 1:
        buf[pos] = 46
        pos = _put_int(buf, pos + 1, q % P, n - 1)
    exp = decpt - 1
    buf[pos] = 101
    buf[pos + 1] = 45 if exp < 0 else 43
    pos += 2
    exp = abs(exp)
    return _put_int(buf, pos, exp, 3 if exp >= 100 else 2)


@_jit
def _format_rows(values, sep, blank_nan, HI, LO, B, P10):
    n, m = values.shape
    buf = np.empty(n * (m * 26 + 1), np.uint8)
    pos = 0
    for i in range(n):
        for j in range(m):
            if j:
                buf[pos] = sep
                pos += 1
            pos = _write(values[i, j], buf, pos, blank_nan, HI, LO, B, P10)
        buf[pos] = 10
        pos += 1
    return buf[:pos]


#: rows formatted per thread (the compiled formatter releases the GIL)
CHUNK_ROWS = 4096


def format_rows(values, sep: str = "\t", blank_nan: bool = False) -> str:
    """Rows of doubles as text: each value as ``repr`` writes it, ``sep`` between values, a
    newline after each row (``blank_nan``: NaN as an empty cell). Large tables are formatted in
    chunks of :data:`CHUNK_ROWS` rows by two threads."""
    values = np.ascontiguousarray(np.atleast_2d(np.asarray(values, np.float64)))
    if values.size == 0:
        return "\n" * values.shape[0]

    def chunk(rows):
        return _format_rows(rows, ord(sep), blank_nan, _HI, _LO, _B, _P10).tobytes()

    n = values.shape[0]
    if n <= CHUNK_ROWS:
        return chunk(values).decode("ascii")
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=2) as pool:
        parts = list(pool.map(chunk, [values[s:s + CHUNK_ROWS] for s in range(0, n, CHUNK_ROWS)]))
    return b"".join(parts).decode("ascii")
