"""Tests of cfmest.osim.floats: the compiled formatter writes every double as Python's ``repr``.

``repr`` (David Gay's shortest round-trip digits) is the independent truth; the hard cases are
the ones a shortest-digits algorithm gets wrong: the asymmetric interval below a power of two,
decimals exactly halfway between two doubles (ties to even, V exact or not), numbers next to a
power of ten (the decimal exponent changes), subnormals, the extremes, and the layout bounds.
"""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cfmest.osim import floats
from cfmest.osim.floats import Numbers, Words, format_rows, format_table


def _lines(values, **kw) -> list[str]:
    text = format_rows(np.asarray(values, float).reshape(-1, 1), **kw)
    assert text.endswith("\n")
    return text[:-1].split("\n")


def assert_repr(values):
    values = [float(v) for v in values]
    got = _lines(values)
    bad = [(repr(v), g) for v, g in zip(values, got) if g != repr(v)]
    assert not bad, f"{len(bad)} of {len(values)} differ from repr, e.g. {bad[:5]}"


def _neighbours(x: float) -> list[float]:
    return [math.nextafter(x, -math.inf), x, math.nextafter(x, math.inf)]


def test_powers_of_two_and_their_neighbours():
    """Below a power of two the gap is half the gap above: 2^-24 = 5.9604644775390625e-08 is
    written 5.960464477539063e-08 (the 16 digits below lie outside the narrow lower half-gap)."""
    assert_repr(v for e in range(-1074, 1024) for v in _neighbours(math.ldexp(1.0, e)))
    assert _lines([2.0 ** -24, 2.0 ** -44]) == ["5.960464477539063e-08", "5.684341886080802e-14"]


def test_powers_of_ten_and_their_neighbours():
    """Next to 10^k the decimal exponent changes (9.999999999999999e-05 is not 0.0000999...)."""
    assert_repr(v for k in range(-323, 309) for v in _neighbours(float(f"1e{k}")))
    assert_repr(v for k in range(-323, 309) for m in (2, 5) for v in _neighbours(float(f"{m}e{k}")))


def test_integers_and_halfway_ties():
    """Integers near 2^53, 10^16, 10^17 and above: a decimal exactly halfway between two doubles
    reads as the even one; above 10^17 the scaled value is not exact and the tie is found in
    integer arithmetic (1.11e22, 1e23)."""
    for base in (2 ** 53, 10 ** 15, 10 ** 16, 2 ** 54, 10 ** 17, 2 ** 57, 10 ** 18, 2 ** 60, 10 ** 22):
        assert_repr(float(base + i) for i in range(-400, 400))
    assert_repr([1e23, 1.11e22, 1.12e24, 6.89e21, 5.52805170795956e17, 3.7974625271006e17, 9007199254740993.0])
    assert_repr(o / 2 ** 22 for o in range(1, 2000, 2))  # exact decimals ending in 5: ties to even


def test_extremes_subnormals_and_signs():
    tiny = 5e-324
    assert_repr([tiny, 2 * tiny, 3 * tiny, 2.2250738585072014e-308, 2.225073858507201e-308,
                 1.7976931348623157e308, -1.7976931348623157e308, -tiny, 1.0, -1.0, 0.1, 0.2, 0.3, 1 / 3])
    assert_repr(struct.unpack("<d", struct.pack("<q", b))[0] for b in range(1, 5000))
    assert _lines([0.0, -0.0, math.inf, -math.inf, math.nan, -math.nan]) == ["0.0", "-0.0", "inf", "-inf", "nan", "nan"]


def test_layout_bounds():
    """Positional for decimal exponents -4 <= E < 16, else d.ddde±XX (as repr)."""
    assert_repr([1e-4, 9.999e-5, 0.00012345, 1e-5, 1e15, 9999999999999998.0, 1e16, 1.5e16, 123456789012345.6,
                 1e100, 1.5e-100, 1e-300, 1.2345e+300, 12.0, 120.5, 100.0])


def test_time_grids_and_computed_values():
    rng = np.random.default_rng(7)
    assert_repr(np.arange(20000) * 0.01)
    assert_repr(np.arange(20000) / 120.0)
    assert_repr(np.cumsum(rng.normal(size=20000)) * 1e-3)
    assert_repr(rng.normal(size=20000) * 10.0 ** rng.integers(-12, 12, 20000))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 2 ** 64 - 1), min_size=1, max_size=60))
def test_any_bit_pattern(patterns):
    """Doubles of uniformly drawn bit patterns: every exponent alike."""
    assert_repr(np.array(patterns, np.uint64).view(np.float64))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(), min_size=1, max_size=60))
def test_any_float(values):
    assert_repr(values)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 10 ** 17), st.integers(-330, 310)), min_size=1, max_size=60))
def test_short_decimals(pairs):
    """Decimals of few digits at any magnitude: the shortest digits are the short ones (or, for
    those that are not doubles, whatever repr finds)."""
    assert_repr(float(f"{c}e{e}") for c, e in pairs)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(allow_nan=True), min_size=1, max_size=30))
def test_text_reads_back_bit_for_bit(values):
    for v, text in zip(values, _lines(values)):
        back = float(text)
        assert back == v or (math.isnan(v) and math.isnan(back))
        assert math.copysign(1.0, back) == math.copysign(1.0, v) or math.isnan(v)


def test_rows_separators_and_blank_nan():
    v = np.array([[1.0, math.nan, -2.5], [math.inf, 0.1, math.nan]])
    assert format_rows(v) == "1.0\tnan\t-2.5\ninf\t0.1\tnan\n"
    assert format_rows(v, ",", blank_nan=True) == "1.0,,-2.5\ninf,0.1,\n"
    assert format_rows(np.empty((3, 0))) == "\n\n\n"
    assert format_rows(np.empty((0, 4))) == ""


def test_chunks_and_threads_give_the_same_text(monkeypatch):
    rng = np.random.default_rng(3)
    v = rng.normal(size=(1000, 7)) * 10.0 ** rng.integers(-20, 20, (1000, 7))
    v[rng.random(v.shape) < 0.1] = math.nan
    whole = format_rows(v, ",", blank_nan=True, threads=1)
    monkeypatch.setattr(floats, "CHUNK_ROWS", 37)
    assert format_rows(v, ",", blank_nan=True, threads=2) == whole
    assert format_rows(v, ",", blank_nan=True, threads=1) == whole
    expected = "".join(",".join("" if math.isnan(x) else repr(x) for x in row) + "\n" for row in v.tolist())
    assert whole == expected


def test_table_of_numbers_and_words(monkeypatch):
    n = 50
    rng = np.random.default_rng(5)
    t = np.arange(n) * 0.01
    block = rng.normal(size=(n, 3))
    block[::7, 1] = math.nan
    state = rng.integers(0, 3, n)
    flag = rng.integers(0, 2, n)
    words = ("flight", "left", "right")
    columns = [Numbers(t), Words(state, words), Numbers(block, blank_nan=True), Words(flag, ("", "other_contact|x"))]
    expected = "".join(
        f"{float(t[i])!r},{words[state[i]]},"
        + ",".join("" if math.isnan(x) else repr(x) for x in block[i].tolist())
        + f",{('', 'other_contact|x')[flag[i]]}\n" for i in range(n))
    assert format_table(columns) == expected
    monkeypatch.setattr(floats, "CHUNK_ROWS", 8)
    assert format_table(columns, threads=2) == expected
    assert format_table([Words(state, words)], "\t") == "".join(f"{words[s]}\n" for s in state)
    assert format_table([Words(np.array([0, 1]), ("é", "ü"))]) == "é\nü\n"  # UTF-8 words


def test_table_refuses_mismatched_columns_and_bad_codes():
    with pytest.raises(ValueError, match="rows"):
        format_table([Numbers(np.zeros(3)), Words(np.zeros(4, int), ("a",))])
    with pytest.raises(ValueError, match="code"):
        format_table([Words(np.array([0, 2]), ("a", "b"))])
    with pytest.raises(ValueError, match="code"):
        format_table([Words(np.array([-1]), ("a", "b"))])


@pytest.mark.parametrize("values", [[3, -1, 3, 7, -1], [10 ** 12, -5, 10 ** 12], [True, False, True],
                                    ["b", "a", "b"], [0.5, 0.25, 0.5], []])
def test_words_of_values(values):
    """Words.of: one word per distinct value (counted for short integer ranges, else sorted)."""
    w = Words.of(np.array(values), lambda v: f"<{v}>")
    assert len(set(w.words)) == len(w.words)
    assert [w.words[c] for c in w.codes] == [f"<{v}>" for v in np.array(values).tolist()]


def test_tables():
    """⌊e log10 2⌋ by 78913 / 2^18 against the digits of 2^e; the two-double powers of ten against
    exact rationals."""
    from fractions import Fraction

    for e in range(floats._E2_MIN, floats._E2_MAX + 1):
        exact = len(str(2 ** e)) - 1 if e > 0 else (0 if e == 0 else -len(str(2 ** -e)))
        assert floats._floor_log10_pow2(e) == exact, e
    hi, lo, b = floats._powers_of_ten()
    for i, k in enumerate(range(-floats._K0, floats._K0 + 1)):
        m = Fraction(10) ** k / Fraction(2) ** int(b[i])
        assert 1 <= m < 2 and hi[i] == float(m) and lo[i] == float(m - Fraction(hi[i])), k


def test_head_goes_before_the_rows():
    v = np.arange(10000.0).reshape(-1, 2) / 3
    text = format_rows(v, head="name\nendheader\n")
    assert text == "name\nendheader\n" + format_rows(v) and format_rows(np.empty((0, 2)), head="h\n") == "h\n"


def test_threads_in_a_forked_child():
    """A child forked after the parent used the pool gets a pool of its own (the parent's threads
    do not run in it)."""
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork on this platform")
    v = np.random.default_rng(1).normal(size=(3 * floats.CHUNK_ROWS, 3))
    expected = format_rows(v)  # the parent's pool exists now
    with mp.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(format_rows, (v,)).get(timeout=60) == expected
