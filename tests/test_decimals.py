"""Tests of the compiled decimal reader (:func:`cfmest.osim.floats.parse_rows`) and of its use by
:func:`cfmest.osim.storage.read_storage`.

The truth is Python's :func:`float` (David Gay's correctly rounded ``strtod``), cell by cell:

1. every value is ``float(cell)`` bit for bit: random doubles of every magnitude (subnormals,
   powers of two, decimals next to and exactly at the halfway points between two doubles) written
   by ``repr`` and ``%``-formats with random signs, leading zeros and exponent forms, and a list of
   known hard-to-round decimals;
2. the reader takes exactly the numbers it should (and nothing that ``float`` would refuse, nor
   ``nan``/``inf``/underscores), rows of the right length, and gives each row its line number;
3. ``read_storage`` gives the same table, or the same one-line error, through the compiled reader
   as through the text reader, on exotic files and on every registry storage file;
4. cells left to ``float`` (undecided) are rare on realistic data, and exact ties are among them.
"""
from __future__ import annotations

import math
import os
import struct
import tempfile
import warnings
from decimal import Decimal, localcontext

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cfmest.data import registry
from cfmest.errors import InputError
from cfmest.osim import floats
from cfmest.osim import storage as io
from cfmest.osim.floats import parse_rows

SETTINGS = settings(max_examples=int(os.environ.get("CFMEST_PROPERTY_EXAMPLES", "150")), deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _bits(values) -> list[int]:
    return [struct.unpack("<q", struct.pack("<d", float(v)))[0] for v in values]


def _parse_cells(cells: list[str], ncols: int = 1, sep: str = "\t"):
    """``parse_rows`` on the cells laid out ``ncols`` a row."""
    rows = [sep.join(cells[i:i + ncols]) for i in range(0, len(cells), ncols)]
    return parse_rows(("\n".join(rows) + "\n").encode("ascii"), ncols)


def _assert_exact(cells: list[str], ncols: int = 1):
    """``parse_rows`` gives ``float(cell)`` bit for bit, or None when one is not finite."""
    got = _parse_cells(cells, ncols)
    want = [float(c) for c in cells]
    if not all(map(math.isfinite, want)):
        assert got is None, cells
        return None
    assert got is not None, cells
    assert _bits(got.values.ravel()) == _bits(want), [
        (c, g, w) for c, g, w in zip(cells, got.values.ravel(), want) if _bits([g]) != _bits([w])]
    return got


# =============================================================================== 1. values
def _midpoint(x: float) -> Decimal:
    """The exact decimal halfway between ``x > 0`` and the next double up."""
    return (Decimal(x) + Decimal(math.nextafter(x, math.inf))) / 2  # exact in a 800-digit context


def _significant(d: Decimal, n: int, rounding: str) -> str:
    """``d`` rounded to ``n`` significant digits, as ``d.ddd…E±x``."""
    with localcontext() as ctx:
        ctx.prec, ctx.rounding = n, rounding
        return f"{+d:E}"


_positive = st.one_of(
    st.floats(min_value=0.0, allow_nan=False, allow_infinity=False),  # every magnitude, subnormals
    st.integers(-1074, 1023).map(lambda e: math.ldexp(1.0, e)),  # powers of two
    st.floats(1e-3, 1e3),  # ordinary magnitudes
    st.integers(2 ** 52, 2 ** 64).map(float),  # integers around 2^53
)


@st.composite
def decimal_text(draw) -> str:
    """A decimal of a random double: by a format, or next to / exactly at a halfway point."""
    x = draw(_positive)
    kind = draw(st.sampled_from(["repr", "%.17g", "%.15g", "%.6e", "%.3f", "halfway", "near-halfway"]))
    if kind == "repr":
        text = repr(x)
    elif kind.startswith("%"):
        text = kind % x
    elif not 0.0 < x < 1.7976931348623157e308:
        text = repr(x)
    else:
        with localcontext() as ctx:
            ctx.prec = 800
            mid = _midpoint(x)
            if kind == "halfway":  # exactly halfway: up to ~770 digits, ties to even
                text = f"{mid:E}" if draw(st.booleans()) else f"{mid:f}"
            else:  # a few units of the n-th digit off halfway, n from 16 to 40
                n = draw(st.integers(16, 40))
                text = _significant(mid, n, draw(st.sampled_from(["ROUND_FLOOR", "ROUND_CEILING"])))
    return _decorate(draw, text)


def _decorate(draw, text: str) -> str:
    """The same decimal (or its negative) spelled another way: sign, leading zeros, exponent."""
    d = Decimal(text)
    sign, digits, exp = d.as_tuple()
    digits = "".join(map(str, digits))
    shift = draw(st.integers(-3, 3))  # move the point: digits x 10^(exp) = digits' x 10^(exp')
    if shift > 0:
        digits += "0" * shift
        exp -= shift
    point = draw(st.integers(0, len(digits)))  # digits before the point
    mantissa = digits[:point] + "." + digits[point:]
    if mantissa.startswith("."):
        mantissa = draw(st.sampled_from(["", "0", "000"])) + mantissa
    else:
        mantissa = draw(st.sampled_from(["", "0", "00"])) + mantissa
    if mantissa.endswith(".") and draw(st.booleans()):
        mantissa = mantissa[:-1]
    e = exp + len(digits) - point
    if e == 0 and draw(st.booleans()):
        body = mantissa
    else:
        esign = "-" if e < 0 else draw(st.sampled_from(["", "+"]))
        body = f"{mantissa}{draw(st.sampled_from('eE'))}{esign}{draw(st.sampled_from(['', '0', '00']))}{abs(e)}"
    neg = draw(st.booleans())
    return ("-" if neg else draw(st.sampled_from(["", "+"]))) + body


@SETTINGS
@given(st.lists(decimal_text(), min_size=1, max_size=40), st.integers(1, 4))
def test_random_decimals_read_as_float_does(cells, ncols):
    cells = cells[: len(cells) // ncols * ncols] or cells[:1]
    _assert_exact(cells, ncols if len(cells) % ncols == 0 else 1)


@SETTINGS
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=60),
       st.sampled_from(["repr", "%.17g", "%.15g", "%.6e", "%.3f", "%.20e", "%.25g"]))
def test_formatted_doubles_read_back(values, fmt):
    cells = [repr(v) if fmt == "repr" else fmt % v for v in values]
    got = _assert_exact(cells)
    if fmt in ("repr", "%.17g"):  # 17 significant digits identify the double
        assert _bits(got.values.ravel()) == _bits(values)
    else:
        assert got is not None or any(abs(v) > 1.79769313486e308 for v in values)


HARD = [
    "2.2250738585072011e-308", "2.2250738585072012e-308", "2.2250738585072014e-308",  # around DBL_MIN
    "2.225073858507201136057409796709131975934819546351645648e-308",
    "4.9406564584124654e-324", "2.4703282292062327e-324", "2.4703282292062328e-324", "5e-324", "1e-400",
    "9007199254740993", "9007199254740992.5", "9007199254740993.0000000001", "9007199254740995",
    "18014398509481989", "18014398509481990", "9223372036854775807", "9223372036854775808",
    "0.1", "0.2", "0.3", "1e23", "1e22", "1e-22", "8.533e+68", "4.1006e-184", "9.998e-307",
    "9.9538452227e-280", "6.47660115e-260", "7.4e+47", "5.92e+48", "7.35e+66", "8.32116e+55",
    "1.797693134862315708e308", "1.7976931348623157e308", "1.7976931348623158e308",
    "1.797693134862315807e308", "17976931348623157e292", "179769313486231580793728971405301e276",
    "3.4028236692093846346e+38", "1.00000005960464477550", "1.0000000596046447755",
    "89255.0e-22", "4.7223665e+21", "1.448997445238699", "0.500000000000000166533453693773481063544750213623046875",
    "3.518437208883201171875e13", "62.5364939768271845828", "8.10109172351e-10",
    "1" * 19, "1" * 20, "9" * 19, "9" * 40, "0." + "0" * 30 + "1" * 25, "1" + "0" * 30 + "1",
    "123456789012345678901234567890e-30", "0" * 50 + "1.5", "1e-0000000005", "1.e5", ".5E+3", "5.",
]


def _halfway_strings() -> list[str]:
    """Exact halfway decimals of many digits: above the least subnormal (~767 digits), DBL_MIN, 1, 2^53."""
    out = []
    with localcontext() as ctx:
        ctx.prec = 800
        for x in (5e-324, 2.2250738585072014e-308, 1.0, 9007199254740992.0, 1e300, 0.1):
            out.append(f"{_midpoint(x):f}")
    return out


@pytest.mark.parametrize("text", HARD + _halfway_strings(), ids=lambda t: t[:30])
def test_hard_decimals_read_as_float_does(text):
    variants = [text, "-" + text, "+" + text, "000" + text]
    if "e" not in text.lower():
        variants += [text + "e0", text + "E-0"]
    _assert_exact(variants)


def test_near_halfway_decimals_of_every_length():
    """For doubles of ordinary and extreme magnitudes, the decimals of 15 to 21 significant digits
    just below and above the halfway point to the next double, and the halfway point itself: the
    cells where a wrong rounding would show (repr's digits lie near a double, far from halfway)."""
    rng = np.random.default_rng(11)
    xs = np.concatenate([10.0 ** rng.uniform(-25, 25, 1500), 10.0 ** rng.uniform(-307, 308, 300),
                         1.0 + rng.random(200), 9007199254740992.0 * (1 + rng.random(100))])
    cells = []
    with localcontext() as ctx:
        ctx.prec = 800
        for x in xs.tolist():
            mid = _midpoint(x)
            for n in (15, 16, 17, 18, 19, 21):
                cells += [_significant(mid, n, "ROUND_FLOOR"), _significant(mid, n, "ROUND_CEILING")]
            cells.append(f"{mid:E}")
    _assert_exact(cells)


def test_exact_ties_are_left_to_float_and_go_to_even():
    """A decimal exactly halfway between two doubles must never be decided by the compiled
    rounding test (it cannot tell a tie from a near-tie): each is undecided, float() rounds it."""
    ties = ["9007199254740993", "9007199254740995", "18014398509481990"]  # 2^53 + 1, 2^53 + 3, 2^54 + 6
    got = _assert_exact(ties)
    assert got.undecided == 3
    halfway = _halfway_strings()
    got = _assert_exact(halfway)
    assert got.undecided == len(halfway)


def test_undecided_cells_are_rare_on_realistic_data():
    """repr of doubles of many magnitudes (20 000 cells): the compiled rounding test decides all
    but a vanishing fraction (its margin is ~2^-46 of the spacing of doubles)."""
    rng = np.random.default_rng(20240611)
    values = rng.normal(size=(1000, 20)) * 10.0 ** rng.integers(-30, 30, size=(1000, 20))
    cells = [repr(v) for v in values.ravel().tolist()]
    got = _assert_exact(cells, 20)
    assert got.undecided < 1e-3 * len(cells)
    assert got.values.tobytes() == values.tobytes()


def test_long_decimals_are_decided_between_their_truncations():
    """Cells of 20 to 30 significant digits (``%.25g``, ``%.19e``...) are decided from their first
    19 digits and the next integer up, nearly always."""
    rng = np.random.default_rng(5)
    values = rng.normal(size=4000) * 10.0 ** rng.integers(-40, 40, size=4000)
    cells = ["%.25g" % v for v in values[:2000].tolist()] + ["%.19e" % v for v in values[2000:].tolist()]
    got = _assert_exact(cells)
    assert got.undecided < 1e-3 * len(cells)


def test_most_cells_are_decided_by_the_double_double_path():
    """17-digit cells with ``w > 2^53`` need the double-double product: they are still decided."""
    rng = np.random.default_rng(7)
    values = 1.0 + rng.random(5000)
    cells = ["%.17g" % v for v in values.tolist()]
    assert sum(int(c.replace(".", "")) > 2 ** 53 for c in cells) > 1000
    assert _assert_exact(cells).undecided == 0


# =============================================================================== 2. grammar, rows
ACCEPTED = ["1", "-0", "+0", ".5", "5.", "-.5", "+5.", "1e5", "1E5", "1e+5", "1e-5", "+1.5E-03", "007", "-007.50",
            "0e0", "-0.0e-999", "0.000", "1e-99999", "1" + "0" * 300, "0." + "0" * 400 + "1", "  3", "4  "]
REFUSED = ["nan", "NaN", "inf", "-inf", "Infinity", "1_0", "1.2.3", "e5", ".", "-", "+", "+-1", "--1", "1e", "1e+",
           "1e5.5", "0x10", "1,5", "1x", "abc", "1e400", "-1e400", "1" * 400, "\u0661", "1\x00", "1\x0b", "\x0c1",
           "5\xa0", "1d5", "1..5", ".e5"]


@pytest.mark.parametrize("cell", ACCEPTED)
def test_accepted_numbers(cell):
    got = parse_rows(f"{cell}\n".encode("ascii"), 1)
    assert got is not None and _bits(got.values.ravel()) == _bits([float(cell)])


@pytest.mark.parametrize("cell", REFUSED)
def test_refused_cells(cell):
    """Not a number, not finite, or not ASCII: left to the text reader (which names it)."""
    assert parse_rows(("1\n" + cell + "\n").encode("utf-8"), 1) is None


@pytest.mark.parametrize("text", ["1 2\n3\n", "1 2\n3 4 5\n", "1 2 3\n", "1\n", "", "\n \t\n", "1 2\n3 x\n"])
def test_rows_of_the_wrong_length_or_none_are_refused(text):
    assert parse_rows(text.encode(), 2) is None


@st.composite
def row_block(draw):
    """Rows of numbers with random separators, blank lines and line endings; the expected rows and
    line numbers computed by splitting lines as the text reader does."""
    ncols = draw(st.integers(1, 4))
    parts = []
    for _ in range(draw(st.integers(1, 12))):
        if draw(st.integers(0, 4)) == 0:
            parts.append(draw(st.sampled_from(["", " ", "\t", " \t "])))
            continue
        cells = [draw(decimal_text()) for _ in range(ncols)]
        seps = [draw(st.sampled_from([" ", "\t", "  ", " \t"])) for _ in range(ncols - 1)] + [""]
        lead = draw(st.sampled_from(["", " ", "\t"]))
        trail = draw(st.sampled_from(["", " ", "\t "]))
        parts.append(lead + "".join(c + s for c, s in zip(cells, seps)) + trail)
    eols = [draw(st.sampled_from(["\n", "\r\n", "\r"])) for _ in parts]
    text = "".join(p + e for p, e in zip(parts, eols))
    if draw(st.booleans()):
        text = text[: -len(eols[-1])]  # no line break after the last line
    return ncols, text


@SETTINGS
@given(row_block(), st.integers(1, 50))
def test_rows_and_line_numbers_match_the_text_reader(block, first_line):
    ncols, text = block
    prefix = "junk\rmore junk\n"
    got = parse_rows((prefix + text).encode("ascii"), ncols, start=len(prefix), first_line=first_line)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    rows = [(i + first_line, line.split()) for i, line in enumerate(lines) if line.split()]
    if not rows or not all(math.isfinite(float(c)) for _, cells in rows for c in cells):
        assert got is None
        return
    assert got is not None
    assert got.lines.tolist() == [r[0] for r in rows]
    assert _bits(got.values.ravel()) == _bits(float(c) for _, cells in rows for c in cells)


def test_parse_rows_refuses_no_columns():
    with pytest.raises(ValueError, match="ncols"):
        parse_rows(b"1\n", 0)


def test_arrays_are_sized_to_the_rows():
    """Rows are allocated from the line length of the first 4 KiB: long lines after it make the
    estimate too small (the arrays grow), short ones first too large (the result is trimmed)."""
    body = "1\n" * 3 + ("0." + "2" * 5000 + "\n") + "3\n" * 20000
    got = parse_rows(body.encode(), 1)
    assert got.values.shape == (20004, 1) and got.lines[-1] == 20004 and got.values[-1, 0] == 3.0
    body = "1\n" * 2000 + ("0." + "1" * 100000 + "\n") * 3
    got = parse_rows(body.encode(), 1)
    assert got.values.shape == (2003, 1) and got.values[-1, 0] == float("0." + "1" * 100000)
    for a in (got.values, got.lines):
        assert a.base is None or a.base.size < 2 * a.size
    body = "\n" * 5000 + "1 2 3\n" * 10  # blank lines first: the guess is capped by what can fit
    got = parse_rows(body.encode(), 3)
    assert got.values.shape == (10, 3) and got.lines[0] == 5001 and got.values.base is None


# =============================================================================== 3. storage files
def _outcome(path: str, compiled: bool, monkeypatch) -> tuple:
    """What read_storage makes of ``path`` through the compiled reader (``compiled``, even for a
    small block) or the text reader: the table's content and warnings, or the error's text."""
    monkeypatch.setattr(io, "COMPILED_PARSE_MIN", 0 if compiled else 1 << 62)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            t = io.read_storage(path)
        except InputError as exc:
            return ("error", str(exc), exc.line)
    return ("table", t.time.tobytes(), t.data.tobytes(), t.columns, t.name, t.in_degrees, dict(t.header),
            [str(w.message) for w in caught])


@pytest.fixture
def compiled_calls(monkeypatch):
    """How often the compiled reader was asked and took the block (``[asked, took]``)."""
    calls = [0, 0]
    real = floats.parse_rows

    def spy(*args, **kwargs):
        calls[0] += 1
        out = real(*args, **kwargs)
        calls[1] += out is not None
        return out

    monkeypatch.setattr(floats, "parse_rows", spy)
    return calls


HEAD = "trial\nversion=1\nnRows=3\nnColumns=3\ninDegrees=no\nendheader\n"
EXOTIC = {
    "plain": HEAD + "time\ta\tb\n0.0\t1\t2\n0.1\t3\t4\n0.2\t5\t6\n",
    "crlf": (HEAD + "time a b\n0 1 2\n\n  \t\n0.5 1e5 -3\n").replace("\n", "\r\n"),
    "cr": (HEAD + "time a b\n0 1 2\n0.5 1e5 -3").replace("\n", "\r"),
    "blank_after_endheader": HEAD + "\n \t\n\ntime a b\n0 1 2\n1 3 4\n",
    "bom": "\ufeff" + HEAD + "time a b\n0 1 2\n1 3 4\n",
    "bom_endheader_first": "\ufeffendheader\ntime a b\n0 1 2\n1 3 4\n",
    "latin1_name": ("caf\xe9\n" + HEAD + "time a b\n0 1 2\n").encode("latin-1"),
    "utf8_label": HEAD + "time \u00e9t\u00e9 b\n0 1 2\n",
    "endheader_upper": HEAD.replace("endheader", "  ENDHEADER\t") + "time a b\n0 1 2\n",
    "endheader_vt": HEAD.replace("endheader", "endheader\x0b") + "time a b\n0 1 2\n",
    "endheader_nbsp": HEAD.replace("endheader", "endheader\xa0") + "time a b\n0 1 2\n",
    "two_endheaders": HEAD + "endheader\ntime a b\n0 1 2\n",
    "nbsp_endheader_first": "trial\nendheader\xa0\ntime a b\n0 1 2\nendheader\ntime a b\n0 1 2\n1 2 3\n",
    "fs_line_after_endheader": HEAD + "\x1c\ntime a b\n0 1 2\n",
    "labels_with_fs": HEAD + "time\x1ca b\n0 1 2\n",
    "labels_vt": HEAD + "time\x0ba b\n0 1 2\n",
    "nan": HEAD + "time a b\n0 1 2\n0.1 nan 4\n",
    "inf": HEAD + "time a b\n0 1 2\n0.1 3 -Infinity\n",
    "overflow": HEAD + "time a b\n0 1 2\n0.1 3 1e400\n",
    "underscore": HEAD + "time a b\n0 1 2\n0.1 1_0 4\n",
    "two_points": HEAD + "time a b\n0 1 2\n0.1 1.2.3 4\n",
    "letters": HEAD + "time a b\n0 1 2\n0.1 abc 4\n",
    "comma": HEAD + "time a b\n0 1 2\n0.1 1,5 4\n",
    "arabic_digit": HEAD + "time a b\n0 1 2\n0.1 \u0661 4\n",
    "nbsp_separator": HEAD + "time a b\n0 1 2\n0.1 3\xa04\n",
    "vt_separator": HEAD + "time a b\n0 1 2\n0.1 3\x0b4\n",
    "short_row": HEAD + "time a b\n0 1 2\n0.1 3\n0.2 5 6\n",
    "long_row": HEAD + "time a b\n0 1 2\n0.1 3 4 5\n",
    "nul_in_data": HEAD + "time a b\n0 1\x00 2\n",
    "nul_in_header": HEAD.replace("nRows=3", "nRows=3\x00") + "time a b\n0 1 2\n",
    "no_rows": HEAD + "time a b\n\n  \n",
    "labels_last_line": HEAD + "time a b",
    "decreasing_time": HEAD + "time a b\n\n0 1 2\r\n\r\n1 3 4\r0.5 5 6\n",
    "duplicated_time": HEAD + "time a b\n0 1 2\n\n\n1 3 4\n1.0 5 6\n",
    "count_mismatch": HEAD.replace("nRows=3", "nRows=7") + "time a b\n0 1 2\n",
    "bad_header": HEAD.replace("inDegrees=no", "inDegrees=maybe") + "time a b\n0 1 2\n",
    "bad_labels": HEAD + "time a a\n0 1 2\n",
    "no_endheader": "trial\nversion=1\ntime a b\n0 1 2\n",
    "hard_values": HEAD + "time a b\n" + "\n".join(f"{i} {a} {b}" for i, (a, b) in
                                                   enumerate(zip(HARD, reversed(HARD)))) + "\n",
    "halfway_values": HEAD + "time a\n" + "\n".join(f"{i} {h}" for i, h in enumerate(_halfway_strings())) + "\n",
    "subnormal_time": HEAD + "time a\n5e-324 1\n1e-310 2\n",
}


@pytest.mark.parametrize("case", sorted(EXOTIC))
def test_compiled_and_text_readers_agree_on_exotic_files(case, tmp_path, monkeypatch):
    content = EXOTIC[case]
    path = tmp_path / f"{case}.mot"
    path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    text = _outcome(str(path), False, monkeypatch)
    compiled = _outcome(str(path), True, monkeypatch)
    assert compiled == text


def test_well_formed_files_take_the_compiled_path(tmp_path, monkeypatch, compiled_calls):
    """The agreement above is not the text reader agreeing with itself: plain files are read by the
    compiled reader, faulty ones refused by it."""
    for case, took in [("plain", True), ("crlf", True), ("cr", True), ("latin1_name", True), ("hard_values", True),
                       ("nan", False), ("underscore", False), ("short_row", False), ("nul_in_data", False)]:
        content = EXOTIC[case]
        path = tmp_path / f"{case}.mot"
        path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
        before = list(compiled_calls)
        _outcome(str(path), True, monkeypatch)
        assert compiled_calls[0] == before[0] + 1, case
        assert compiled_calls[1] == before[1] + took, case


def test_small_blocks_take_the_text_path(tmp_path, compiled_calls):
    path = tmp_path / "small.mot"
    path.write_text(EXOTIC["plain"])
    io.read_storage(path)
    assert compiled_calls == [0, 0]


@st.composite
def storage_bytes(draw) -> bytes:
    """A storage file: a header, labels and rows of random decimals with exotic tokens mixed in."""
    head = draw(st.lists(st.sampled_from(["trial", "version=1", "nRows=3", "nColumns=3", "inDegrees=yes",
                                          "inDegrees=maybe", "DataType=double", "", "  ", "endheader"]), max_size=5))
    head.append(draw(st.sampled_from(["endheader", "ENDHEADER ", "endheader\x0b"])))
    head += [""] * draw(st.integers(0, 2))
    ncol = draw(st.integers(0, 3))
    labels = ["time"] + draw(st.lists(st.sampled_from(["a", "b", "c", "time"]), min_size=ncol, max_size=ncol))
    lines = head + [draw(st.sampled_from(["\t", " "])).join(labels)]
    t = 0.0
    for _ in range(draw(st.integers(0, 8))):
        t += draw(st.sampled_from([0.01, 0.01, 0.25, 0.0, -0.01]))
        token = st.one_of(decimal_text(), decimal_text(), st.sampled_from(["nan", "inf", "1_0", "1.2.3", "", "x",
                                                                           "1e999", "\u0661", "\x00"]))
        cells = [repr(t)] + [draw(token) for _ in range(ncol)]
        if draw(st.integers(0, 9)) == 0:
            cells = cells[: draw(st.integers(0, len(cells)))]
        lines.append(draw(st.sampled_from(["\t", " ", " \t"])).join(cells))
    eol = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    text = eol.join(lines) + draw(st.sampled_from(["", eol]))
    return text.encode(draw(st.sampled_from(["utf-8", "latin-1"])), errors="replace")


@SETTINGS
@given(storage_bytes())
def test_compiled_and_text_readers_agree_on_random_files(monkeypatch, data):
    fd, path = tempfile.mkstemp(suffix=".mot")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        assert _outcome(path, True, monkeypatch) == _outcome(path, False, monkeypatch)
    finally:
        os.unlink(path)


STORAGE_FILES = sorted(r for r in registry() if r.endswith((".mot", ".sto")))


@pytest.mark.parametrize("rel", STORAGE_FILES)
def test_registry_files_read_alike_both_ways(rel, monkeypatch, compiled_calls):
    from conftest import need

    path = str(need(rel))
    compiled = _outcome(path, True, monkeypatch)
    assert compiled == _outcome(path, False, monkeypatch)
    assert compiled[0] == "table" and compiled_calls == [1, 1]  # OpenSim's files are all plainly well formed
