"""Doubles as decimal text and back, compiled: ``repr``'s digits out, ``float``'s value in.

Both directions use the table of ``10^k`` as double-doubles (:func:`_powers_of_ten`, exact integer
arithmetic) and the exact product of two doubles (a fused multiply-add).

**Writing** (:func:`format_rows`, :func:`format_table`).
Writing an output file is mostly turning doubles into decimal text. Python's ``repr`` does it
exactly (David Gay's shortest round-trip digits) at ~0.5–1 µs per number, which for the ~50
numbers per frame of ``cfmest estimate`` costs more than the estimate itself. This module does
the same conversion in compiled code, per number:

1. from the bits, ``x = M 2^(e−52)`` with an integer ``M ∈ [2^52, 2^53)`` (a subnormal's
   mantissa shifted up by ``s`` bits, ``s = 0`` otherwise); its neighbours are half an ulp away
   (``2^(s−1)`` units of ``M``; a quarter ulp below a power of two), so a decimal reads back as
   ``x`` when it lies strictly inside ``(x − ulp⁻/2, x + ulp/2)``;
2. ``V = M · S(e)`` with ``S(e) = 2^(e−52) 10^k``, ``k = 16 − ⌊e log10 2⌋``, so that
   ``10^16 ≤ V < 2·10^17`` (``D = 17`` or ``18`` digits): one table entry per binary exponent,
   a two-double ``S`` tabled by exact integer arithmetic, and the exact product of ``M`` with it
   (a fused multiply-add gives the rounding error of a product): ~104 bits, enough to place
   ``V`` and that interval (``S/2`` units of ``V`` either side) among the integers;
3. for ``n`` digits the candidate is ``V`` rounded (half to even) to a multiple of
   ``10^(D−n)``; it reads back when it lies inside the interval (by more than ``1e-7`` of a
   unit of the 17th digit). Each half of the interval is under 11 units of ``V`` (22 when
   ``D = 18``) while the 15-digit multiples are 100 (1000) apart, so at most one decimal of 15
   or fewer digits reads back, and it is then the 15-digit candidate: when that one reads
   back, its digits without the trailing zeros are the shortest. A 15-digit decimal is a
   16-digit one too, so the 16-digit candidate is tried first (below a power of two, where the
   interval reaches twice as far up as down, also the 16-digit decimal above ``V`` when the
   nearest one lies below the interval): when none reads back, 17 digits, which always do (as
   for most computed values); else the 15-digit candidate if it reads back, else the 16-digit
   decimal. The result is the shortest round-trip decimal and the nearest one of that length:
   ``repr``'s digits. A subnormal's interval is wider: its length is found by bisection over
   ``n = 1 … 17``;
4. the digits are laid out as ``repr`` does (positional for decimal exponents −4 ≤ ``E`` < 16,
   else ``d.ddde±XX``; ``1.0``, ``-0.0``), eight at a time as pairs from a table.

The integer arithmetic is unsigned and the divisors constants where it matters (a division by
a constant is a multiplication; Python's floor division of signed integers is not).

Exact halfway cases (a decimal exactly between two doubles) are decided as reading does: to the
even neighbour. When ``V`` is exact (``0 ≤ k ≤ 22``, a product without rounding) the halfway
test is exact; above ``10^17`` (``k < 0``, integers where ties are common: ``1e23``, ``1.11e22``)
a candidate within the margin of a bound is tested exactly in integers: it is halfway when
``odd(c) 5^-k`` is the odd numerator ``H`` of the bound ``H 2^t`` and the powers of two agree.
The only departure from ``repr``: a decimal within ``1e-7`` of a unit of the 17th digit of
halfway without being halfway gets more digits, still reading back to the same double (none in
10^7 random doubles of every kind; the tests compare with ``repr``). Not-finite values are
written as ``nan``/``inf``/``-inf``; an empty cell where asked (``blank_nan``).

:func:`format_rows` writes a table of doubles; :func:`format_table` a table whose columns are
doubles (:class:`Numbers`) or words from a short list (:class:`Words`: a support state, a flag),
in one compiled pass.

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
   (the exact product) and ``r = ((e1 + w1 lo) + w2 hi) + w2 lo`` in doubles. With ``u = 2^-53``,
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
import os
import threading
from dataclasses import dataclass

import numpy as np
from llvmlite import ir as _ir
from numba import njit
from numba.core import types as _types
from numba.extending import intrinsic

_jit = njit(cache=True, nogil=True)
_inline = njit(cache=True, nogil=True, inline="always")  #: inlined where called: constants propagate

_K0 = 360  #: the table of powers of ten holds 10^k for k in [-_K0, _K0]
_E2_MIN, _E2_MAX = -1074, 1023  #: binary exponents of the doubles (of their leading bit)


def _powers_of_ten():
    """``(hi, lo, b)`` with ``10^k ≈ (hi + lo) 2^b``, ``hi ∈ [1, 2)``, to ~2^-106, for ``k ∈ [−K0, K0]``:
    ``hi`` the double nearest ``m = 10^k 2^-b`` and ``lo`` the one nearest ``m − hi``, both by
    Python's division of integers (correctly rounded)."""
    n = 2 * _K0 + 1
    hi, lo, b = np.empty(n), np.empty(n), np.empty(n, np.int64)
    for i, k in enumerate(range(-_K0, _K0 + 1)):
        num, den = (10 ** k, 1) if k >= 0 else (1, 10 ** -k)
        e = num.bit_length() - den.bit_length()
        N, D = (num, den << e) if e >= 0 else (num << -e, den)
        if N < D:  # m < 1
            e -= 1
            N, D = (num, den << e) if e >= 0 else (num << -e, den)
        h = N / D
        hn = int(h * 2 ** 52)  # h = hn 2^-52 exactly
        hi[i], lo[i], b[i] = h, (N * 2 ** 52 - hn * D) / (D * 2 ** 52), e
    return hi, lo, b


def _floor_log10_pow2(e):
    """``⌊e log10 2⌋`` for ``|e| ≤ 1650`` (78913 / 2^18 ≈ log10 2; exact over that range, the tests
    compare it with the digits of ``2^e``)."""
    return (e * 78913) >> 18


def _scales():
    """Per binary exponent ``e`` (index ``e − _E2_MIN``): ``k = 16 − ⌊e log10 2⌋`` and
    ``S = 2^(e−52) 10^k`` as a two-double ``(hi, lo)`` (a power of two times the tabled ``10^k``:
    exact scaling)."""
    hi10, lo10, b10 = _powers_of_ten()
    e2 = np.arange(_E2_MIN, _E2_MAX + 1)
    k = 16 - _floor_log10_pow2(e2.astype(np.int64))
    i = k + _K0
    return k, np.ldexp(hi10[i], b10[i] + e2 - 52), np.ldexp(lo10[i], b10[i] + e2 - 52)


_K, _SH, _SL = _scales()
_HI, _LO, _B = _powers_of_ten()  #: 10^k ≈ (_HI + _LO) 2^_B (the reader's table)
_P10 = np.array([10 ** i for i in range(19)], np.int64)
_P5 = np.array([5 ** i for i in range(24)], np.int64)  #: 5^j < 2^55 (an odd H < 2^55 = 5^j odd(c))


@intrinsic
def _fma(typingctx, a, b, c):
    """``a b + c`` rounded once (LLVM's fused multiply-add: the instruction, or libm's ``fma``)."""
    def codegen(context, builder, signature, args):
        d = _ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], _ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)
    return _types.float64(_types.float64, _types.float64, _types.float64), codegen


@_inline
def _two_prod(a, b):
    """``(p, e)`` with ``p + e = a b`` exactly (``p`` the rounded product)."""
    p = a * b
    return p, _fma(a, b, -p)


@_inline
def _nearest(Vi, frac, P):
    """``V = Vi + frac`` rounded half to even to a multiple of ``P``, divided by ``P`` (``Vi > 0``;
    unsigned: a constant ``P`` divides by multiplication)."""
    u, p = np.uint64(Vi), np.uint64(P)
    q = u // p
    r = float(np.int64(u - q * p)) + frac
    half = 0.5 * P
    if r > half or (r == half and q % np.uint64(2) == np.uint64(1)):
        q += np.uint64(1)
    return np.int64(q)


@_jit
def _inside(c, Vi, frac, w_up, w_down, exact, even, margin, k, M, E2):
    """Whether the decimal ``c`` (in units of ``V``) reads back: inside ``(V − w_down, V + w_up)``."""
    d = float(c - Vi) - frac
    if exact and (d == w_up or d == -w_down):  # exactly halfway: ties go to the even neighbour
        return even
    if -w_down + margin < d < w_up - margin:
        return True
    if exact or k >= 0:
        return False
    # within the margin of a bound and V not exact (k < 0: x an integer above 10^16): the decimal
    # c 10^-k may be exactly halfway H 2^t (H odd) to a neighbour, i.e. odd(c) 5^-k = H and the
    # powers of two agree
    if abs(d - w_up) <= margin:
        H, t = 2 * M + 1, E2 - 53
    elif abs(d + w_down) <= margin:
        if w_down < w_up:  # below a power of two: a quarter ulp
            H, t = 4 * M - 1, E2 - 54
        else:
            H, t = 2 * M - 1, E2 - 53
    else:
        return False
    j = -k
    if j >= _P5.size:
        return False
    a = 0
    while c % 2 == 0:
        c //= 2
        a += 1
    return a + j == t and c <= H // _P5[j] and c * _P5[j] == H and even


@_inline
def _normal(Vi, frac, w_up, w_down, exact, even, margin, k, M, E2, P15):
    """``(q, n)`` of a normal double (``P15 = 10^(D−15)``). A 15-digit decimal is a 16-digit one
    too, so when no 16-digit decimal reads back (the nearest, or below a power of two the one
    above ``V``), 17 digits it is (as for most computed values); else the 15-digit candidate
    when it reads back, else that 16-digit decimal."""
    P16 = P15 // 10
    q = _nearest(Vi, frac, P16)
    if not _inside(q * P16, Vi, frac, w_up, w_down, exact, even, margin, k, M, E2):
        if not (w_down < w_up and float(np.int64(q * P16 - Vi)) - frac < 0.0 and
                _inside((q + 1) * P16, Vi, frac, w_up, w_down, exact, even, margin, k, M, E2)):
            return _nearest(Vi, frac, P16 // 10), 17
        q += 1  # below a power of two: the nearest 16 digits fell below the interval
    c = _nearest(Vi, frac, P15)
    if _inside(c * P15, Vi, frac, w_up, w_down, exact, even, margin, k, M, E2):
        return c, 15
    return q, 16


@_inline
def _strip_zeros(q, n):
    """``q > 0`` of ``n`` digits without its trailing zeros (its leading digit stays)."""
    u = np.uint64(q)
    if u % np.uint64(100000000) == np.uint64(0):
        u //= np.uint64(100000000)
        n -= 8
    if u % np.uint64(10000) == np.uint64(0):
        u //= np.uint64(10000)
        n -= 4
    if u % np.uint64(100) == np.uint64(0):
        u //= np.uint64(100)
        n -= 2
    if u % np.uint64(10) == np.uint64(0):
        u //= np.uint64(10)
        n -= 1
    return np.int64(u), n


@_jit
def _shortest(bits):
    """``(digits, n, decpt)``: the shortest round-trip decimal of the positive finite nonzero
    double of bit pattern ``bits`` as an integer of ``n`` digits and the position of the decimal
    point (``x ≈ 0.digits × 10^decpt``)."""
    eb = np.int64(bits >> np.uint64(52))
    f = np.int64(bits & np.uint64(0xFFFFFFFFFFFFF))
    s = 0
    if eb == 0:  # subnormal: shift the mantissa up to 53 bits
        M = f
        while M < (np.int64(1) << 52):
            M <<= 1
            s += 1
        E2 = -1022 - s
    else:
        M = f | (np.int64(1) << 52)
        E2 = eb - 1023
    i = E2 + 1074
    mf = float(M)
    p, err = _two_prod(mf, _SH[i])  # V = p + err, p an integer (V >= 10^16 > 2^53)
    exact = err == 0.0 and _SL[i] == 0.0
    err += mf * _SL[i]
    fl = math.floor(err)
    Vi = np.int64(p) + np.int64(fl)
    frac = err - fl
    # half-gaps to the neighbours, in units of V (a quarter ulp below a power of two)
    w_up = 0.5 * _SH[i] if s == 0 else math.ldexp(0.5 * _SH[i], s)
    w_down = 0.5 * w_up if (f == 0 and eb > 1) else w_up
    even = f % 2 == 0
    if Vi >= _P10[17]:
        D, margin = 18, 1e-6
    else:
        D, margin = 17, 1e-7
    k = _K[i]
    decpt = D - k
    if s == 0:
        if D == 17:
            q, n = _normal(Vi, frac, w_up, w_down, exact, even, margin, k, M, E2, 100)
        else:
            q, n = _normal(Vi, frac, w_up, w_down, exact, even, margin, k, M, E2, 1000)
    else:  # the least n whose candidate reads back (monotone in n; 17 always does)
        q = _nearest(Vi, frac, _P10[D - 17])
        n = 17
        lo_n, hi_n = 1, 16
        while lo_n <= hi_n:
            m = (lo_n + hi_n) // 2
            P = _P10[D - m]
            c = _nearest(Vi, frac, P)
            if _inside(c * P, Vi, frac, w_up, w_down, exact, even, margin, k, M, E2):
                q, n = c, m
                hi_n = m - 1
            else:
                lo_n = m + 1
    if n < 16 or s:  # (a 16- or 17-digit result ends in no zero: a shorter one would read back)
        if q == _P10[n]:  # rounded up to 10^n: one digit, the point one further
            q, n, decpt = np.int64(1), 1, decpt + 1
        q, n = _strip_zeros(q, n)
    return q, n, decpt


#: the two digits of 0..99 as ASCII
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()


@_inline
def _put_pair(buf, end, r):
    buf[end - 1] = _PAIRS[2 * r + 1]
    buf[end - 2] = _PAIRS[2 * r]


@_inline
def _put_int(buf, end, q, n):
    """The ``n`` last digits of ``q ≥ 0`` (leading zeros included) ending before ``end``: blocks
    of 8 as four pairs from two independent halves, then pairs (unsigned: division by a constant
    is a multiplication, without Python's floor correction)."""
    u = np.uint64(q)
    while n >= 8:
        h = u // np.uint64(100000000)
        lo = u - h * np.uint64(100000000)
        a = lo // np.uint64(10000)
        b = lo - a * np.uint64(10000)
        a1 = a // np.uint64(100)
        b1 = b // np.uint64(100)
        _put_pair(buf, end, b - b1 * np.uint64(100))
        _put_pair(buf, end - 2, b1)
        _put_pair(buf, end - 4, a - a1 * np.uint64(100))
        _put_pair(buf, end - 6, a1)
        u = h
        end -= 8
        n -= 8
    while n >= 2:
        h = u // np.uint64(100)
        _put_pair(buf, end, u - h * np.uint64(100))
        u = h
        end -= 2
        n -= 2
    if n:
        buf[end - 1] = np.uint64(48) + u % np.uint64(10)


@_inline
def _put_digits(buf, pos, q, n, point):
    """The ``n`` digits of ``q`` at ``pos``, with a decimal point after the first ``point``
    when ``0 < point < n``; returns the new position."""
    if 0 < point < n:
        _put_int(buf, pos + n + 1, q, n)
        for t in range(point):  # the digits before the point one place back, then the point
            buf[pos + t] = buf[pos + t + 1]
        buf[pos + point] = 46
        return pos + n + 1
    _put_int(buf, pos + n, q, n)
    return pos + n


@_jit
def _write(bits, buf, pos, blank_nan):
    """Write ``repr`` of the double of bit pattern ``bits`` into ``buf`` at ``pos``; returns the
    new position."""
    negative = (bits >> np.uint64(63)) != 0
    bits &= np.uint64(0x7FFFFFFFFFFFFFFF)
    if bits >= np.uint64(0x7FF0000000000000):  # not finite
        if bits > np.uint64(0x7FF0000000000000):
            if blank_nan:
                return pos
            buf[pos], buf[pos + 1], buf[pos + 2] = 110, 97, 110
            return pos + 3
        if negative:
            buf[pos] = 45
            pos += 1
        buf[pos], buf[pos + 1], buf[pos + 2] = 105, 110, 102
        return pos + 3
    if negative:
        buf[pos] = 45
        pos += 1
    if bits == 0:
        buf[pos], buf[pos + 1], buf[pos + 2] = 48, 46, 48
        return pos + 3
    q, n, decpt = _shortest(bits)
    if -4 < decpt <= 16:  # positional
        if decpt <= 0:
            buf[pos], buf[pos + 1] = 48, 46
            pos += 2
            for _ in range(-decpt):
                buf[pos] = 48
                pos += 1
            return _put_digits(buf, pos, q, n, n)
        if decpt >= n:
            pos = _put_digits(buf, pos, q, n, n)
            for _ in range(decpt - n):
                buf[pos] = 48
                pos += 1
            buf[pos], buf[pos + 1] = 46, 48
            return pos + 2
        return _put_digits(buf, pos, q, n, decpt)
    pos = _put_digits(buf, pos, q, n, 1)
    exp = decpt - 1
    buf[pos] = 101
    buf[pos + 1] = 45 if exp < 0 else 43
    pos += 2
    exp = abs(exp)
    return _put_digits(buf, pos, exp, 3 if exp >= 100 else 2, 3)


#: longest text of a double: ``-2.2250738585072014e-308``
_NUMBER_WIDTH = 24


@_jit
def _format_table(bits, codes, kind, col, sep, word_start, word_len, word_bytes, buf, pos):
    """Rows of cells separated by ``sep``, each row ended by a newline, written into ``buf`` from
    ``pos``; returns the end. Output column ``c`` is ``bits[:, col[c]]`` as a double (``kind[c]``
    0; 1: NaN as an empty cell) or the word ``codes[:, col[c]]`` (``kind[c]`` 2: bytes
    ``word_start``, ``word_len`` of ``word_bytes``)."""
    n = max(bits.shape[0], codes.shape[0])
    for i in range(n):
        for c in range(kind.size):
            if c:
                buf[pos] = sep
                pos += 1
            if kind[c] == 2:
                w = codes[i, col[c]]
                start = word_start[w]
                for t in range(word_len[w]):
                    buf[pos + t] = word_bytes[start + t]
                pos += word_len[w]
            else:
                pos = _write(bits[i, col[c]], buf, pos, kind[c] == 1)
        buf[pos] = 10
        pos += 1
    return pos


def _close_up(buf, starts, ends) -> int:
    """Move the pieces ``buf[starts[i]:ends[i]]`` (in order; the first one stays) next to each
    other, in place (``memmove``: overlapping moves, no copy); returns the length."""
    import ctypes

    address, pos = buf.ctypes.data, int(ends[0])
    for start, end in zip(starts[1:].tolist(), ends[1:].tolist()):
        ctypes.memmove(address + pos, address + start, end - start)
        pos += end - start
    return pos


@dataclass(frozen=True)
class Numbers:
    """Columns of doubles, ``values`` (N,) or (N, m); ``blank_nan``: NaN as an empty cell."""

    values: np.ndarray
    blank_nan: bool = False


@dataclass(frozen=True)
class Words:
    """A column of words: row ``i`` holds ``words[codes[i]]``."""

    codes: np.ndarray
    words: tuple

    @classmethod
    def of(cls, values, name=str) -> "Words":
        """Row ``i`` holds ``name(values[i])``; ``name`` is called once per distinct value."""
        values = np.asarray(values).reshape(-1)
        if values.dtype.kind in "iu" and values.size:  # integers of a short range: counted, not sorted
            v = values.astype(np.int64)
            lo, hi = int(v.min()), int(v.max())
            if hi - lo < 4 * v.size + 1024:
                present = np.bincount(v - lo, minlength=hi - lo + 1) > 0
                index = np.cumsum(present) - 1
                return cls(index[v - lo], tuple(name(int(d)) for d in np.flatnonzero(present) + lo))
        distinct, codes = np.unique(values, return_inverse=True)
        return cls(codes.reshape(-1), tuple(name(v) for v in distinct.tolist()))


#: rows formatted per thread (the compiled formatter releases the GIL)
CHUNK_ROWS = 4096


def format_table(columns, sep: str = ",", threads: int = 2, head: str = "") -> str:
    """``head``, then rows of :class:`Numbers` and :class:`Words` columns as text: every double as
    ``repr`` writes it, ``sep`` between cells, a newline after each row; one compiled pass, large
    tables in chunks of :data:`CHUNK_ROWS` rows on ``threads`` threads, all into one buffer that
    is decoded once.

    Raises:
        ValueError: When the columns differ in length or a code is not an index of its words.
    """
    blocks, kinds, cols, word_cols = [], [], [], []
    words: list[bytes] = []
    width, n_num, rows = 1, 0, None
    for column in columns:
        if isinstance(column, Words):
            codes = np.asarray(column.codes)
            encoded = [str(w).encode("utf-8") for w in column.words]
            if codes.size and (codes.min() < 0 or codes.max() >= len(encoded)):
                raise ValueError(f"a code outside 0..{len(encoded) - 1} (the words of the column)")
            word_cols.append(codes.astype(np.int64).reshape(-1) + len(words))
            kinds.append(2)
            cols.append(len(word_cols) - 1)
            words += encoded
            width += max(map(len, encoded), default=0) + 1
            n = codes.size
        else:
            v = np.asarray(column.values, np.float64)
            v = v.reshape(len(v), -1)
            blocks.append(v)
            for j in range(v.shape[1]):
                kinds.append(1 if column.blank_nan else 0)
                cols.append(n_num + j)
            n_num += v.shape[1]
            width += (_NUMBER_WIDTH + 1) * v.shape[1]
            n = v.shape[0]
        if rows is not None and n != rows:
            raise ValueError(f"columns of {rows} and {n} rows")
        rows = n
    rows = rows or 0
    if not kinds or not rows:
        return head + "\n" * rows
    values = np.ascontiguousarray(blocks[0] if len(blocks) == 1 else np.column_stack(blocks) if blocks
                                  else np.empty((rows, 0)))
    bits = values.view(np.uint64)
    codes = np.ascontiguousarray(np.column_stack(word_cols) if word_cols else np.empty((rows, 0), np.int64))
    lengths = np.array([len(w) for w in words], np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    word_bytes = np.frombuffer(b"".join(words) or b"\0", np.uint8)
    kind, col = np.array(kinds, np.int64), np.array(cols, np.int64)
    head_bytes = head.encode("utf-8")
    # chunk i is written from h + i CHUNK_ROWS width (room for its longest rows), then the chunks
    # are closed up and decoded once: no copy of the text but the string itself
    buf = np.empty(len(head_bytes) + rows * width, np.uint8)
    buf[:len(head_bytes)] = np.frombuffer(head_bytes, np.uint8)
    first = np.arange(0, rows, CHUNK_ROWS, dtype=np.int64)
    offsets = len(head_bytes) + first * width

    def chunk(i):
        s = first[i]
        return _format_table(bits[s:s + CHUNK_ROWS], codes[s:s + CHUNK_ROWS], kind, col, ord(sep), starts,
                             lengths, word_bytes, buf, offsets[i])

    if len(first) == 1 or threads <= 1:
        ends = [chunk(i) for i in range(len(first))]
    else:
        ends = list(_pool(threads).map(chunk, range(len(first))))
    total = _close_up(buf, offsets, np.array(ends, np.int64))
    return str(buf[:total], "utf-8")  # type: ignore[call-overload]  # an ndarray is a buffer: decoded in place


_POOLS: dict = {}
_POOLS_LOCK = threading.Lock()


def _pool(threads: int):
    """This process's pool of ``threads`` worker threads (made once; again in a forked child,
    where the parent's threads do not run)."""
    key = (os.getpid(), threads)
    with _POOLS_LOCK:
        if key not in _POOLS:
            from concurrent.futures import ThreadPoolExecutor

            _POOLS[key] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="cfmest-floats")
        return _POOLS[key]


def format_rows(values, sep: str = "\t", blank_nan: bool = False, threads: int = 2, head: str = "") -> str:
    """``head``, then rows of doubles as text: each value as ``repr`` writes it, ``sep`` between
    values, a newline after each row (``blank_nan``: NaN as an empty cell). Large tables are
    formatted in chunks of :data:`CHUNK_ROWS` rows on ``threads`` threads."""
    values = np.atleast_2d(np.asarray(values, np.float64))
    if values.size == 0:
        return head + "\n" * values.shape[0]
    return format_table([Numbers(values, blank_nan)], sep, threads, head)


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
def _nearest_double(w, q, HI, LO, S1, S2):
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
    seen = point = False
    while pos < stop:  # the digits, with at most one decimal point among them
        c = buf[pos]
        if c == 46 and not point:
            point = True
            pos += 1
            continue
        d = np.int64(c) - 48
        if d < 0 or d > 9:
            break
        seen = True
        if w <= _W19:  # kept: each kept digit after the point is a power of ten less
            w = w * 10 + d
            if point:
                q -= 1
        else:  # dropped: each dropped digit before the point is a power of ten more
            if not point:
                q += 1
            inexact = inexact or d != 0
        pos += 1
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
                x, decided = _nearest_double(w, q, HI, LO, S1, S2)
                if inexact and decided:  # the value lies strictly between w 10^q and (w + 1) 10^q
                    x1, decided = _nearest_double(w + 1, q, HI, LO, S1, S2)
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
