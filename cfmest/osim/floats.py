"""Doubles as decimal text and back, compiled: ``repr``'s digits out, ``float``'s value in.

Both directions share one table, ``10^k`` as a double-double ``(hi + lo) 2^b`` (``hi`` in
[1, 2), exact to ~2^-106, made from rationals), and Dekker's exact product of two doubles.

**Writing** (:func:`format_rows`). Writing an output file is mostly turning doubles into decimal
text. Python's ``repr`` does it exactly (David Gay's shortest round-trip digits) at ~0.5–1 µs per
number, which for the ~50 numbers per frame of ``cfmest estimate`` costs more than the estimate
itself. This module does the same conversion in compiled code, per number:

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

**Reading** (:func:`parse_rows`). ``float`` (David Gay's correctly rounded ``strtod``) reads a
decimal exactly but at ~0.3 µs a cell, besides cutting the text into Python strings; NumPy's C
reader is no faster (~0.35 µs a value). Here one compiled pass over the bytes of a block of rows
(~45 ns a value for repr's 17 digits) cuts the cells and converts each ``±w 10^q`` (``w`` its
first 18–19 significant digits, an integer below 2^63; ``q`` from the decimal point and the
exponent) to the nearest double, ties to even, or leaves it *undecided* for ``float`` to
convert afterwards:

1. ``w = 0``: ``±0.0``.
2. ``w <= 2^53`` and ``|q| <= 22`` (Clinger's fast path): ``w`` and ``10^|q|`` are exact
   doubles, so one IEEE multiplication or division rounds the exact value correctly.
3. Otherwise, for ``|q| <= 360``: with ``10^q = T 2^b`` (``T`` in [1, 2)), the table's
   ``T ≈ hi + lo`` and ``w = w1 + w2`` exactly (``w1 = fl(w)``), ``p + e1 = w1 hi`` exactly
   (Dekker) and ``r = ((e1 + w1 lo) + w2 hi) + w2 lo`` in doubles. With ``u = 2^-53``,
   ``P = w1 hi`` and ``V = w T`` (the exact value over ``2^b``): ``|e1| <= u p``,
   ``|w1 lo| <= u P``, ``|w2 hi| <= u P``, ``|w2 lo| <= u^2 P``; the three products and three
   sums round with errors of at most ``u^2 P`` (``w1 lo``, ``w2 hi``), ``2 u^2 P``,
   ``3 u^2 P``, ``3 u^2 P`` (the partial sums) and ``u^3 P``; the table's
   ``|T − hi − lo| <= u^2`` adds ``u^2 P``. So ``|p + r − V| < 12 u^2 p`` (``P``, ``p`` and
   ``V`` agree to a few ``u``).
4. The rounding test: with ``d = 2^-100 p = 64 u^2 p``, ``fl(r ± d)`` is within
   ``3 u^2 p`` of ``r ± d`` (``|r| <= 3 u p``), so ``p + fl(r − d) < V < p + fl(r + d)``.
   Rounding is monotone: when ``fl(p + fl(r − d)) = fl(p + fl(r + d))``, that double is the
   correctly rounded ``V`` (a tie, ``V`` exactly halfway, always gives two different doubles).
   Otherwise ``V`` is within ~2^-99 ``p`` of halfway between two doubles (about one cell in
   10^14 of arbitrary decimals; repr's digits are never halfway) and the cell is undecided.
5. The double is scaled by ``2^b`` (two normal factors: exact for a normal result). A result
   below ``2^-1021`` (subnormal or next to it, where the spacing of doubles is not 53 bits'),
   above the largest double, or ``|q| > 360`` is undecided.
6. A cell with non-zero digits beyond ``w`` (more than 18–19 significant digits) lies strictly
   between ``w 10^q`` and ``(w + 1) 10^q``: when both are decided and give the same double,
   so does the cell (rounding is monotone); otherwise it is undecided.

Undecided cells are converted by ``float`` from their bytes; a non-finite result makes the block
"not well formed" (the caller's slower reader names the cell).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numba import njit

_jit = njit(cache=True, nogil=True)
#: the reader's per-number steps, inlined into its loop (as calls they cost ~half its time)
_inline = njit(cache=True, nogil=True, inline="always")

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


# ---------------------------------------------------------------------------
# Reading: decimal text to the nearest double
# ---------------------------------------------------------------------------

#: 10^k for k in [0, 22], exact doubles (5^22 < 2^53)
_P10F = np.array([float(10 ** i) for i in range(23)])
#: 2^b = _S1 _S2 with both factors normal doubles (scaling by them is exact for normal results)
_S1 = np.ldexp(1.0, _B // 2)
_S2 = np.ldexp(1.0, _B - _B // 2)
_TWO53 = 2 ** 53
#: digits are kept in w while w <= _W19 (then 10 w + 9 < 2^63): 18 or 19 significant digits
_W19 = (2 ** 63 - 1 - 9) // 10
_MARGIN = 2.0 ** -100  #: the rounding test's margin, relative (module docstring)
_NORMAL_MIN = 2.0 ** -1021  #: results below are left to float() (subnormal or next to it)
_DBL_MAX = 1.7976931348623157e308

_OK, _BAD = 0, 1


@_inline
def _nearest(w, q, HI, LO, S1, S2):
    """``(x, decided)``: the double nearest ``w 10^q`` (``1 <= w < 2^63``, ``|q| <= 360``) by
    double-double arithmetic when it can be told apart from the halfway points between doubles
    and is normal; ``decided`` False otherwise."""
    # w = w1 + w2 exactly, w1 = fl(w): its two 32-bit halves are exact doubles, summed by Knuth
    a = float(w >> 32) * 4294967296.0
    b = float(w & 0xFFFFFFFF)
    w1 = a + b
    bv = w1 - a
    w2 = (a - (w1 - bv)) + (b - bv)
    i = q + _K0
    p, e1 = _two_prod(w1, HI[i])  # w1 hi = p + e1 exactly
    r = ((e1 + w1 * LO[i]) + w2 * HI[i]) + w2 * LO[i]
    d = p * _MARGIN
    x = p + (r + d)
    if x != p + (r - d):  # w 10^q 2^-b lies between the two: too close to halfway to tell
        return 0.0, False
    x = (x * S1[i]) * S2[i]
    if not (_NORMAL_MIN <= x <= _DBL_MAX):
        return 0.0, False
    return x, True


@_inline
def _scan_number(buf, pos, stop):
    """The number at ``buf[pos]``: ``(end, w, q, negative, inexact, ok)`` with the value
    ``±w 10^q`` (``inexact``: non-zero digits beyond ``w`` were dropped); ``ok`` False when
    it is not a number ending at a space, tab, line break or ``stop``."""
    neg = False
    c = buf[pos]
    if c == 45:
        neg = True
        pos += 1
    elif c == 43:
        pos += 1
    w = 0
    q = 0
    inexact = False
    first = pos
    while pos < stop:
        d = np.int64(buf[pos]) - 48
        if d < 0 or d > 9:
            break
        if w <= _W19:
            w = w * 10 + d
        else:
            q += 1
            inexact = inexact or d != 0
        pos += 1
    seen = pos > first
    if pos < stop and buf[pos] == 46:
        pos += 1
        first = pos
        while pos < stop:
            d = np.int64(buf[pos]) - 48
            if d < 0 or d > 9:
                break
            if w <= _W19:
                w = w * 10 + d
                q -= 1
            else:
                inexact = inexact or d != 0
            pos += 1
        seen = seen or pos > first
    if not seen:
        return pos, w, q, neg, inexact, False
    if pos < stop and (buf[pos] == 101 or buf[pos] == 69):
        pos += 1
        eneg = False
        if pos < stop and (buf[pos] == 45 or buf[pos] == 43):
            eneg = buf[pos] == 45
            pos += 1
        ex = 0
        first = pos
        while pos < stop:
            d = np.int64(buf[pos]) - 48
            if d < 0 or d > 9:
                break
            if ex < 100000:
                ex = ex * 10 + d
            pos += 1
        if pos == first:
            return pos, w, q, neg, inexact, False
        q += -ex if eneg else ex
    if pos < stop:
        c = buf[pos]
        if not (c == 32 or c == 9 or c == 10 or c == 13):
            return pos, w, q, neg, inexact, False
    return pos, w, q, neg, inexact, True


@_jit
def _row_estimate(buf, pos, stop, ncols):
    """Rows to allocate for ``buf[pos:stop]``: its length over the mean line length of its first
    4 KiB, with 10 % to spare, and no more than fit (a row takes at least ``2 ncols`` bytes with
    its line break)."""
    end = min(stop, pos + 4096)
    breaks = 0
    for j in range(pos, end):
        if buf[j] == 10 or buf[j] == 13:
            breaks += 1
    guess = (stop - pos) * (breaks + 1) // max(end - pos, 1) * 11 // 10 + 16
    return min(guess, (stop - pos + 1) // (2 * ncols) + 1)


@_jit
def _parse_block(buf, pos, stop, first_line, ncols, HI, LO, S1, S2, P10F):
    """Parse the rows of ``buf[pos:stop]`` (see :func:`parse_rows`).

    Returns ``(status, values, lines, nrows, undecided, n_undecided)``: ``values`` flat, row
    after row; ``undecided`` holds ``(flat index, start, end)`` of each cell left to ``float()``."""
    cap = _row_estimate(buf, pos, stop, ncols)
    values = np.empty(cap * ncols)
    lines = np.empty(cap, np.int64)
    und = np.empty(3 * 16, np.int64)
    n_und = 0
    row = 0
    line = first_line
    while pos < stop:
        col = 0
        if row == cap:  # more rows than estimated
            cap = 2 * cap
            grown = np.empty(cap * ncols)
            grown[: row * ncols] = values[: row * ncols]
            values = grown
            grown_lines = np.empty(cap, np.int64)
            grown_lines[:row] = lines[:row]
            lines = grown_lines
        while True:  # one line: cells between spaces/tabs, ended by \n, \r\n, \r or stop
            while pos < stop and (buf[pos] == 32 or buf[pos] == 9):
                pos += 1
            if pos >= stop:
                break
            c = buf[pos]
            if c == 10:
                pos += 1
                break
            if c == 13:
                pos += 1
                if pos < stop and buf[pos] == 10:
                    pos += 1
                break
            if col == ncols:
                return _BAD, values, lines, row, und, n_und
            start = pos
            pos, w, q, neg, inexact, ok = _scan_number(buf, pos, stop)
            if not ok:
                return _BAD, values, lines, row, und, n_und
            k = row * ncols + col
            decided = True
            if w == 0:
                x = 0.0
            elif w <= _TWO53 and -22 <= q <= 22 and not inexact:  # Clinger: one rounding, exact operands
                x = float(w) * P10F[q] if q >= 0 else float(w) / P10F[-q]
            elif -_K0 <= q <= _K0:
                x, decided = _nearest(w, q, HI, LO, S1, S2)
                if inexact and decided:  # the value lies strictly between w 10^q and (w + 1) 10^q
                    x1, decided = _nearest(w + 1, q, HI, LO, S1, S2)
                    decided = decided and x1 == x
            else:  # far below the least subnormal or above the largest double
                x, decided = 0.0, False
            if not decided:
                if 3 * n_und == und.shape[0]:
                    grown_und = np.empty(2 * und.shape[0], np.int64)
                    grown_und[: und.shape[0]] = und
                    und = grown_und
                und[3 * n_und] = k
                und[3 * n_und + 1] = start
                und[3 * n_und + 2] = pos
                n_und += 1
            values[k] = -x if neg else x
            col += 1
        if col != 0:
            if col != ncols:
                return _BAD, values, lines, row, und, n_und
            lines[row] = line
            row += 1
        line += 1
    return _OK, values, lines, row, und, n_und


@dataclass(frozen=True)
class ParsedRows:
    """Rows of numbers parsed by :func:`parse_rows`.

    Attributes:
        values: ``(n, ncols)`` float64, each cell ``float(cell)`` bit for bit.
        lines: ``(n,)`` int64, the 1-based line number of each row.
        undecided: How many cells the compiled conversion left to ``float()``.
    """

    values: np.ndarray
    lines: np.ndarray
    undecided: int


def load_reader() -> float:
    """Load the compiled reader (from Numba's disk cache; compiled on a first run) and return the
    seconds it took: once per process, which the first :func:`parse_rows` otherwise pays."""
    import time

    t0 = time.perf_counter()
    parse_rows(b"0\n", 1)
    return time.perf_counter() - t0


def parse_rows(data: bytes, ncols: int, start: int = 0, first_line: int = 1) -> ParsedRows | None:
    """The rows of numbers in ``data[start:]``, or None when they are not plainly well formed.

    Well formed: lines ended by ``\n``, ``\r\n`` or ``\r`` (``data[start]`` begins line
    ``first_line``), each blank (spaces and tabs only; skipped) or ``ncols`` numbers separated
    by spaces and tabs; at least one row; every value finite. A number is what ``float`` reads,
    without underscores, ``nan`` or ``inf``: a sign, digits with at most one decimal point
    (``5.``, ``.5``), an exponent ``e``/``E`` with a sign and digits. Anything else (another
    character, a wrong count of cells, a value that overflows) gives None, for a slower reader
    to find and name the fault.
    """
    if ncols < 1:
        raise ValueError(f"ncols must be at least 1, got {ncols}")
    buf = np.frombuffer(data, np.uint8)
    status, values, lines, n, und, n_und = _parse_block(buf, start, len(data), first_line, ncols,
                                                         _HI, _LO, _S1, _S2, _P10F)
    if status != _OK or n == 0:
        return None
    for j in range(n_und):
        k, s, e = und[3 * j], und[3 * j + 1], und[3 * j + 2]
        x = float(data[s:e])
        if not math.isfinite(x):
            return None
        values[k] = x
    if lines.shape[0] > n + n // 4 + 16:  # over-allocated: keep only what is used
        return ParsedRows(values[: n * ncols].reshape(n, ncols).copy(), lines[:n].copy(), int(n_und))
    return ParsedRows(values[: n * ncols].reshape(n, ncols), lines[:n], int(n_und))
