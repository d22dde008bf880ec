"""Research-grade outputs of cfmest estimate: the tidy _grf.csv (units, body-weight normalisation),
the model's height, and gait events (_events.csv, summary) against the measured loads."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cfmest.app.cli import main
from cfmest.app.events import compare_events, detect_events, stances
from cfmest.app.grf_table import COLUMNS
from cfmest.model.height import ellipsoid_top
from cfmest.osim.storage import read_storage
from conftest import GAIT, need

RRA = f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"
STEM = "subject01_walk1_RRA_full_Kinematics_q"
#: ms; estimated vs measured event timing. Measured on this trial: mean 6.75 ms, max 9 ms (4 pairs).
#: 20 ms is the usual agreement asked of event detection against force plates, not fitted to the trial.
EVENT_TOLERANCE_MS = 20.0


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("research")
    rc = main(["--quiet", "estimate", str(need(f"{GAIT}/subject01_simbody_adjusted.osim")), str(need(RRA)),
               "-o", str(d), "--cutoff", "0", "--measured", str(need(f"{GAIT}/subject01_walk1_grf.xml"))])
    assert rc == 0
    return d


def _grf(out):
    with open(out / f"{STEM}_grf.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _num(rows, header, name):
    k = header.index(name)
    return np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])


def test_grf_csv_columns_and_units(out):
    header, rows = _grf(out)
    assert tuple(header) == COLUMNS
    for name in header[3:-1]:  # every number's unit in its name
        assert name.rsplit("_", 1)[1] in ("N", "m", "Nm", "BW", "BWh")
    mot = read_storage(out / f"{STEM}_cfm.mot")
    assert len(rows) == 2 * len(mot.time)
    feet = [r[1] for r in rows]
    assert feet[0::2] == ["left"] * len(mot.time) and feet[1::2] == ["right"] * len(mot.time)
    t = _num(rows, header, "time_s")
    np.testing.assert_array_equal(t[0::2], t[1::2])
    np.testing.assert_allclose(t[0::2], mot.time, atol=1e-9)
    assert set(r[2] for r in rows) <= {"flight", "left", "right", "double", "invalid"}
    # the same forces as the OpenSim file, foot by foot
    for side, s in (("left", "l"), ("right", "r")):
        sel = slice(0, None, 2) if side == "left" else slice(1, None, 2)
        for ax in "xyz":
            np.testing.assert_allclose(_num(rows, header, f"force_{ax}_N")[sel], mot.column(f"ground_force_{s}_v{ax}"),
                                       rtol=1e-12, atol=1e-9)
        # free moment about the up axis (y for gait2354)
        np.testing.assert_allclose(_num(rows, header, "free_moment_Nm")[sel], mot.column(f"ground_torque_{s}_y"),
                                   rtol=1e-12, atol=1e-9)
    # CoP empty exactly where the foot carries nothing
    fy = _num(rows, header, "force_y_N")
    cop = _num(rows, header, "cop_x_m")
    assert np.all(np.isfinite(cop[fy > 1.0])) and np.isnan(cop).sum() > 100


def test_body_weight_normalisation_identity(out):
    header, rows = _grf(out)
    norm = json.loads((out / f"{STEM}_summary.json").read_text())["normalisation"]
    m, g, h = norm["mass_kg"], norm["gravity_m_s2"], norm["height_m"]
    assert m == pytest.approx(72.6, abs=0.05) and g == pytest.approx(9.80665)
    assert 1.5 < h < 2.1  # an adult standing height
    for ax in "xyz":
        f = _num(rows, header, f"force_{ax}_N")
        np.testing.assert_allclose(_num(rows, header, f"force_{ax}_BW") * m * g, f, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(_num(rows, header, "free_moment_BWh") * m * g * h,
                               _num(rows, header, "free_moment_Nm"), rtol=1e-12, atol=1e-9)
    # in single support the vertical force is of the order of body weight
    fy = _num(rows, header, "force_y_BW")
    assert 1.0 < np.nanmax(fy) < 1.5


def test_inertia_ellipsoid_of_a_sphere_and_an_ellipsoid():
    """A uniform sphere of radius r (I = 2/5 m r²) reaches r above its centre in any orientation; a
    solid ellipsoid's own inertia gives back its semi-axis along up (a² = 5(I_i + I_j − I_k)/(2m))."""
    m, r = 3.0, 0.2
    I = np.eye(3) * 0.4 * m * r * r
    R = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    assert ellipsoid_top(m, I, R, np.array([0, 1.0, 0])) == pytest.approx(r, rel=1e-12)
    # solid ellipsoid with semi-axes (a, b, c): I_x = m (b² + c²)/5 ...; up along b
    a, b, c = 0.1, 0.4, 0.05
    I = np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 5
    assert ellipsoid_top(m, I, np.eye(3), np.array([0, 1.0, 0])) == pytest.approx(b, rel=1e-12)
    assert ellipsoid_top(0.0, I, np.eye(3), np.array([0, 1.0, 0])) == 0.0


def test_events_synthetic():
    """Known crossings: a trial starting in stance reports no strike at its first frame; a NaN gap
    hides the crossing next to it."""
    t = np.arange(20) * 0.01
    fz = np.array([100, 100, 0, 0, 50, 60, 70, 0, 0, 30, 30, np.nan, 0, 0, 40, 40, 0, 0, 0, 25.0])
    f = np.zeros((20, 3))
    f[:, 1] = fz
    ev = detect_events(t, {"left": f, "right": np.zeros((20, 3))}, [0, 1, 0], 20.0, "estimate")
    got = [(e.event, e.frame) for e in ev]
    assert got == [("foot_off", 1), ("foot_strike", 4), ("foot_off", 6), ("foot_strike", 9),
                   ("foot_strike", 14), ("foot_off", 15), ("foot_strike", 19)]
    assert stances(ev, "left") == [(4, 6), (14, 15)]
    # mutual nearest pairing: a shifted copy pairs fully with the shift as the difference
    meas = detect_events(t + 0.002, {"left": f, "right": np.zeros((20, 3))}, [0, 1, 0], 20.0, "measured")
    c = compare_events(ev, meas)
    assert c["pairs"] == len(ev) and c["unpaired_estimate"] == 0
    assert c["mean_signed_ms"] == pytest.approx(-2.0)


def test_events_of_the_walk_against_measured(out):
    with open(out / f"{STEM}_events.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and set(rows[0]) == {"foot", "event", "time_s", "source"}
    est = [r for r in rows if r["source"] == "estimate"]
    meas = [r for r in rows if r["source"] == "measured"]
    # this trial (0.42–1.58 s): right strike, left off, left strike, right off, in both sources
    order = [(r["foot"], r["event"]) for r in meas]
    assert order == [("right", "foot_strike"), ("left", "foot_off"), ("left", "foot_strike"), ("right", "foot_off")]
    assert [(r["foot"], r["event"]) for r in est] == order
    ev = json.loads((out / f"{STEM}_summary.json").read_text())["events"]
    assert ev["threshold_N"] == 20.0
    assert ev["estimate"]["right"] == {"foot_strike": 1, "foot_off": 1} == ev["measured"]["right"]
    timing = ev["timing_vs_measured"]
    assert timing["pairs"] == 4 and timing["unpaired_estimate"] == timing["unpaired_measured"] == 0
    d = [1000 * (float(a["time_s"]) - float(b["time_s"])) for a, b in zip(est, meas)]
    assert timing["mean_abs_ms"] == pytest.approx(np.mean(np.abs(d)))
    assert timing["max_abs_ms"] <= EVENT_TOLERANCE_MS
