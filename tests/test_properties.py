"""Property-based tests: readers on junk, the estimator on random and degenerate frames, no silent extrapolation.

1. The readers (storage files, ExternalLoads documents, OpenSim models) raise
   nothing but :class:`InputError` (:class:`ModelError` for models) on random
   bytes and on random assemblies of plausible lines, and whatever they accept
   writes back and reads again unchanged.
2. :meth:`Estimator.step` on random poses of the example-robot-data human and on
   degenerate frames (feet on top of each other, the subpoint on a sole segment,
   a central axis nearly parallel to the ground, free fall, NaN in ``q``): no
   exception; force, free moment, residual and total force finite; a CoP is NaN
   only for an unloaded foot; the feet's forces add up to the total force; a frame
   that cannot be estimated is flagged (``Support.INVALID``, or ``projected`` when
   the central axis had to be moved).
3. A motion beyond the model's coordinate ranges warns once, naming the file and
   exactly the coordinates concerned; times outside the data are refused.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from cfmest.errors import InputError, ModelError
from cfmest.osim.loads import load_measured_wrenches, read_external_loads
from cfmest.osim.storage import Table, read_storage, write_storage
from cfmest.method.support import Support

CORPUS = Path(__file__).parent / "corpus"
#: examples per property; raise it (e.g. CFMEST_PROPERTY_EXAMPLES=2000) for a longer hunt
EXAMPLES = int(os.environ.get("CFMEST_PROPERTY_EXAMPLES", "60"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                           HealthCheck.function_scoped_fixture])


def _write(data: bytes, suffix: str) -> str:
    fd, path = tempfile.mkstemp(suffix=suffix)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    return path


def _quietly(fn, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args)


# =============================================================================== 1. readers
_TOKENS = st.sampled_from(["0", "1", "-2.5", "1e-300", "1e400", "-0", "nan", "NaN", "inf", "-Infinity", "abc", "1_0",
                           "0x10", "", "time", "knee_angle_r", "endheader", "=", "\u0661", "1,5", "\u00e9", "\x00"])
_HEADER_LINES = st.sampled_from(["Coordinates", "version=1", "version=3", "nRows=2", "nRows=x", "nColumns=3",
                                 "inDegrees=yes", "inDegrees=no", "inDegrees=maybe", "DataType=double",
                                 "DataType=Vec3", "name walk", "datarows 2", "datacolumns 3", "range 0 1", "endheader",
                                 "ENDHEADER", "", "  ", "a=b=c", "Units are S.I."])


@st.composite
def storage_text(draw) -> bytes:
    """A storage file made of plausible pieces in a random order, with random line endings."""
    lines = draw(st.lists(_HEADER_LINES, max_size=6))
    if draw(st.booleans()):
        lines.append("endheader")
    ncol = draw(st.integers(0, 4))
    labels = ["time"] + draw(st.lists(st.sampled_from(["a", "b", "c", "time", "a b", "x.y", "q-1"]),
                                      min_size=ncol, max_size=ncol))
    lines.append(draw(st.sampled_from(["\t", " ", "  \t"])).join(labels))
    t = 0.0
    for _ in range(draw(st.integers(0, 6))):
        t += draw(st.sampled_from([0.01, 0.01, 0.0, -0.01, 0.5]))
        cells = [repr(t)] + [draw(st.one_of(_TOKENS, st.floats().map(repr))) for _ in range(ncol)]
        if draw(st.integers(0, 9)) == 0:
            cells = cells[: draw(st.integers(0, len(cells)))]
        lines.append(draw(st.sampled_from(["\t", " "])).join(cells))
    eol = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    text = eol.join(lines) + draw(st.sampled_from(["", eol]))
    return text.encode(draw(st.sampled_from(["utf-8", "latin-1"])), errors="replace")


def _check_table_and_round_trip(table: Table) -> None:
    assert table.data.shape == (len(table.time), len(table.columns))
    assert np.isfinite(table.time).all() and np.isfinite(table.data).all()
    assert (np.diff(table.time) > 0).all()
    with tempfile.TemporaryDirectory() as folder:
        out = os.path.join(folder, "again.sto")
        write_storage(out, table)
        again = _quietly(read_storage, out)
    assert again.columns == table.columns and again.name == table.name.strip()
    assert again.time.tobytes() == table.time.tobytes() and again.data.tobytes() == table.data.tobytes()


@SETTINGS
@given(st.one_of(st.binary(max_size=300), storage_text()))
def test_storage_reader_raises_only_input_error(data):
    path = _write(data, ".mot")
    try:
        table = _quietly(read_storage, path)
    except InputError as exc:
        assert exc.path == path and "\n" not in str(exc)
        return
    finally:
        os.unlink(path)
    _check_table_and_round_trip(table)


_ELEMENTS = st.sampled_from(["OpenSimDocument", "ExternalLoads", "objects", "ExternalForce", "applied_to_body",
                             "force_identifier", "point_identifier", "torque_identifier", "force_expressed_in_body",
                             "datafile", "isDisabled", "appliesForce", "lowpass_cutoff_frequency_for_load_kinematics",
                             "PrescribedForce"])
_XML_TEXT = st.sampled_from(["", "calcn_r", "ground", "ground_force_v", "true", "false", "maybe", "6", "nan", "x.mot",
                             "grf.mot", "&amp;", "<", "\u00e9"])


@st.composite
def xml_soup(draw, depth=0) -> str:
    tag = draw(_ELEMENTS)
    attrs = draw(st.sampled_from(["", ' name="f"', ' name="f" Version="40000"', ' name=""']))
    if depth >= 3 or draw(st.booleans()):
        inner = draw(_XML_TEXT)
    else:
        inner = "".join(draw(st.lists(xml_soup(depth + 1), max_size=4)))
    close = "" if draw(st.integers(0, 15)) == 0 else f"</{tag}>"
    return f"<{tag}{attrs}>{inner}{close}"


@pytest.fixture(scope="module")
def loads_folder(tmp_path_factory):
    """A folder holding a copy of the corpus grf.mot, for documents that name it as their datafile."""
    folder = tmp_path_factory.mktemp("loads")
    shutil.copy(CORPUS / "grf.mot", folder / "grf.mot")
    return folder


@SETTINGS
@given(data=st.one_of(st.binary(max_size=200), xml_soup().map(str.encode)))
def test_loads_reader_raises_only_input_error(loads_folder, data):
    """read_external_loads and load_measured_wrenches (datafile beside it: a copy of grf.mot) on junk."""
    fd, path = tempfile.mkstemp(suffix=".xml", dir=loads_folder)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    try:
        for fn in (read_external_loads, load_measured_wrenches):
            try:
                _quietly(fn, path)
            except InputError as exc:
                assert "\n" not in str(exc)
    finally:
        os.unlink(path)


_BIPED = (CORPUS / "tiny_biped.osim").read_text()
_NUMBER_SPANS = [m.span() for m in re.finditer(r"-?\d+(\.\d+)?", _BIPED)]
_NAME_SPANS = [m.span(1) for m in re.finditer(r'name="([^"]+)"', _BIPED)]


@settings(max_examples=max(10, EXAMPLES * 2 // 3), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(["number", "name"]), st.integers(0, 10**6),
                          st.sampled_from(["", "x", "nan", "inf", "-1", "1e309", "1 2", "calcn_r", "ground", "<",
                                           "&", "0" * 400])), min_size=1, max_size=3))
def test_model_reader_raises_only_model_error(capfd, edits):
    """The biped with numbers or names replaced by junk: a ModelError, or a model that loads; the URDF
    parser's own messages never reach stderr."""
    from cfmest.model.model import Model

    text = _BIPED
    for kind, k, new in sorted(edits, key=lambda e: -e[1]):
        spans = _NUMBER_SPANS if kind == "number" else _NAME_SPANS
        a, b = spans[k % len(spans)]
        text = text[:a] + new + text[b:]
    path = _write(text.encode(), ".osim")
    capfd.readouterr()
    try:
        model = _quietly(Model.from_osim, path)
    except ModelError as exc:
        assert exc.path == path and "\n" not in str(exc)
        return
    finally:
        os.unlink(path)
        assert capfd.readouterr().err == ""
    assert model.total_mass >= 0
    # both feet, or none with the reason (a model without feet serves conversion and inverse dynamics)
    assert set(model.feet) == {"left", "right"} or (model.feet == {} and model.feet_note)


# =============================================================================== 2. the estimator
G = 9.80665


@pytest.fixture(scope="module")
def human():
    from cfmest.model.model import Model

    return Model.human()


@pytest.fixture(scope="module")
def estimator(human):
    from cfmest.method.estimator import Estimator, EstimatorConfig

    return Estimator(human, EstimatorConfig(mode="paper"))


@pytest.fixture(scope="module")
def same_feet_estimator(human):
    """The human with its left foot defined as its right one: both feet always at the same place."""
    from cfmest.method.estimator import Estimator, EstimatorConfig
    from cfmest.model.model import Model

    right = human.feet["right"].geometry
    # not a valid model (its feet are one body: Model refuses that by default), built on purpose
    return Estimator(Model(human.model, None, {"left": right, "right": right}, human.up, name="same feet",
                           feet_check="off"), EstimatorConfig(mode="paper"))


def check_frame(r, model):
    """The documented guarantees of one FrameEstimate."""
    assert isinstance(r.state, Support)
    assert r.force.shape == (2, 3) and r.cop.shape == (2, 3) and r.free_moment.shape == (2, 3)
    for name in ("force", "free_moment", "residual", "total_force", "total_moment", "shift"):
        assert np.isfinite(getattr(r, name)).all(), (name, getattr(r, name), r.state)
    if r.joint_moments is not None:
        assert np.isfinite(r.joint_moments).all(), r.state
    loaded = np.any(r.force != 0, axis=1)
    for i in range(2):
        if loaded[i]:
            assert np.isfinite(r.cop[i]).all(), (i, r.cop, r.force, r.state)
            assert abs(r.cop[i] @ model.up - model.ground_height) < 1e-7
    if r.state in (Support.FLIGHT, Support.INVALID):
        assert not loaded.any()
    else:
        scale = 1.0 + float(np.linalg.norm(r.total_force))
        np.testing.assert_allclose(r.force.sum(axis=0), r.total_force, atol=1e-9 * scale)
    if r.state == Support.DOUBLE and not r.projected:
        assert np.isfinite([r.a, r.k, r.energy]).all(), (r.a, r.k, r.energy)
    if r.state != Support.DOUBLE:
        assert math.isnan(r.a) and math.isnan(r.k)
    if not r.projected:
        assert not np.any(r.shift)


def base_bounds(pm):
    lo, hi = pm.lowerPositionLimit.copy(), pm.upperPositionLimit.copy()
    lo[:3], hi[:3] = (-2.0, 0.0, -2.0), (2.0, 2.0, 2.0)  # y is up
    return lo, hi


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), vscale=st.sampled_from([0.0, 0.1, 1.0, 10.0]),
       ascale=st.sampled_from([0.0, 1.0, 10.0, 1000.0]), far=st.sampled_from([0.0, 0.0, 1e3, 1e6]))
def test_random_poses(estimator, human, seed, vscale, ascale, far):
    """Any pose (base within 2 m, or ``far`` away horizontally), random velocities and accelerations."""
    pm = human.model
    pin.seed(seed)
    rng = np.random.default_rng(seed)
    q = pin.randomConfiguration(pm, *base_bounds(pm))
    q[0] += far
    q[2] -= far
    v = rng.normal(0.0, vscale, pm.nv)
    a = rng.normal(0.0, ascale, pm.nv)
    check_frame(estimator.step(q, v, a), human)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.0, 0.1, 0.3]),
       vscale=st.sampled_from([0.0, 0.1, 1.0]), ascale=st.sampled_from([0.0, 1.0, 10.0]))
def test_random_standing_frames(estimator, human, seed, spread, vscale, ascale):
    """Both feet on the ground (mostly double support), random velocities and accelerations."""
    rng = np.random.default_rng(seed)
    q = standing(human, rng, spread)
    check_frame(estimator.step(q, rng.normal(0.0, vscale, human.nv), rng.normal(0.0, ascale, human.nv)), human)


def standing(human, rng, spread: float):
    """A pose with both feet on the ground: neutral joints perturbed by up to ``spread`` rad, base yawed,
    lowered until the lowest sole point touches the ground."""
    pm = human.model
    q = pin.neutral(pm)
    q[7:] += rng.uniform(-spread, spread, pm.nq - 7)
    q[7:] = np.clip(q[7:], pm.lowerPositionLimit[7:], pm.upperPositionLimit[7:])
    yaw = rng.uniform(-np.pi, np.pi)
    q[3:7] = pin.Quaternion(pin.utils.rpyToMatrix(0.0, yaw, 0.0)).coeffs()
    pin.framesForwardKinematics(pm, human.data, q)
    lowest = min(float(np.min((f.geometry.sole @ human.data.oMf[f.frame_id].rotation.T
                               + human.data.oMf[f.frame_id].translation) @ human.up)) for f in human.feet.values())
    q[1] += human.ground_height - lowest
    return q


def translating(human, q, a_world):
    """``a`` of every body moving with the world-frame linear acceleration ``a_world`` (v = 0)."""
    pm = human.model
    R = pin.Quaternion(q[3:7]).matrix()
    a = np.zeros(pm.nv)
    a[:3] = R.T @ np.asarray(a_world, float)
    return a


def com_of(human, q):
    return pin.centerOfMass(human.model, human.data, q).copy()


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), spread=st.sampled_from([0.0, 0.05, 0.2]))
def test_feet_on_top_of_each_other(same_feet_estimator, seed, spread):
    """Both feet at the same place (left foot defined as the right one): DDCS on a degenerate quadrilateral."""
    model = same_feet_estimator.model
    rng = np.random.default_rng(seed)
    q = standing(model, rng, spread)
    v = np.zeros(model.nv) if seed % 2 else rng.normal(0, 0.1, model.nv)
    a = rng.normal(0.0, 1.0, model.nv) if seed % 3 else np.zeros(model.nv)
    r = same_feet_estimator.step(q, v, a)
    check_frame(r, model)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), side=st.sampled_from(["left", "right"]),
       u=st.one_of(st.sampled_from([0.0, 1.0, 0.5]), st.floats(0.0, 1.0)))
def test_subpoint_on_a_sole_segment(estimator, human, seed, side, u):
    """The central axis aimed (by a horizontal acceleration) at a point of one foot's heel-toe segment."""
    rng = np.random.default_rng(seed)
    q = standing(human, rng, 0.05)
    pm, data = human.model, human.data
    pin.framesForwardKinematics(pm, data, q)
    foot = human.feet[side]
    M = data.oMf[foot.frame_id]
    heel, toe = M.act(foot.geometry.heel), M.act(foot.geometry.toe)
    P = heel + u * (toe - heel)
    com = com_of(human, q)
    up = human.up
    height = com @ up - human.ground_height
    d = (com - P) - ((com - P) @ up) * up
    a = translating(human, q, d * G / height)
    r = estimator.step(q, np.zeros(pm.nv), a)
    check_frame(r, human)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), exponent=st.floats(1.0, 7.0),
       vertical=st.sampled_from(["weight", "25 N", "5 N", "none"]), angle=st.floats(0.0, 2 * np.pi))
def test_central_axis_nearly_parallel_to_the_ground(estimator, human, seed, exponent, vertical, angle):
    """Large horizontal accelerations with a vertical ground force of body weight, just above the flight
    threshold (25 N), below it (5 N) or none: the subpoint is far away or undefined."""
    rng = np.random.default_rng(seed)
    q = standing(human, rng, 0.1)
    fy = {"weight": human.total_mass * G, "25 N": 25.0, "5 N": 5.0, "none": 0.0}[vertical]
    horizontal = 10.0 ** exponent * np.array([np.cos(angle), 0.0, np.sin(angle)])
    a = translating(human, q, horizontal + (fy / human.total_mass - G) * human.up)
    r = estimator.step(q, np.zeros(human.nv), a)
    check_frame(r, human)
    if fy < 20.0:  # below the flight threshold
        assert r.state == Support.FLIGHT
    else:
        assert r.state != Support.FLIGHT


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), standing_pose=st.booleans())
def test_free_fall_has_zero_force(estimator, human, seed, standing_pose):
    """Every body accelerating with gravity, at rest: zero total force, flight, no loads."""
    rng = np.random.default_rng(seed)
    pm = human.model
    if standing_pose:
        q = standing(human, rng, 0.2)
    else:
        pin.seed(seed)
        q = pin.randomConfiguration(pm, *base_bounds(pm))
    a = translating(human, q, -G * human.up)
    r = estimator.step(q, np.zeros(pm.nv), a)
    check_frame(r, human)
    assert r.state == Support.FLIGHT
    assert np.linalg.norm(r.total_force) < 1e-6 and not np.any(r.force)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), where=st.sampled_from(["q", "v", "a"]),
       bad=st.sampled_from([np.nan, np.inf, -np.inf]), n=st.integers(1, 3))
def test_non_finite_input_is_flagged_invalid(estimator, human, seed, where, bad, n):
    rng = np.random.default_rng(seed)
    pm = human.model
    q = standing(human, rng, 0.1)
    x = {"q": q, "v": np.zeros(pm.nv), "a": np.zeros(pm.nv)}
    idx = rng.choice(len(x[where]), size=n, replace=False)
    x[where] = x[where].copy()
    x[where][idx] = bad
    r = estimator.step(x["q"], x["v"], x["a"], time=1.5)
    check_frame(r, human)
    assert r.state == Support.INVALID and r.time == 1.5
    assert np.isnan(r.cop).all()


_NO_MOMENTS = {}


def _no_moments_estimator(human):
    from cfmest.method.estimator import Estimator, EstimatorConfig

    if "e" not in _NO_MOMENTS:
        _NO_MOMENTS["e"] = Estimator(human, EstimatorConfig(mode="paper", joint_moments=False))
    return _NO_MOMENTS["e"]


def test_free_flyer_joint_moments_have_nv_entries(estimator, human):
    from types import SimpleNamespace

    q, z = pin.neutral(human.model), np.zeros(human.nv)
    assert estimator.step(q * np.nan, z, z).joint_moments.shape == (human.nv,)
    batch = estimator.estimate(SimpleNamespace(time=np.zeros(1), q=q[None], v=z[None], a=z[None]))
    assert batch.joint_moments.shape == (1, human.nv)


@settings(max_examples=max(10, EXAMPLES // 3), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), kinds=st.lists(st.sampled_from(["random", "standing", "free fall", "nan",
                                                                       "parallel"]), min_size=1, max_size=8))
def test_batch_estimate_equals_step(human, seed, kinds):
    """``Estimator.estimate`` over a stack of such frames gives, frame for frame, what ``step`` gives
    (joint moments off: see test_free_flyer_joint_moments_have_nv_entries)."""
    from types import SimpleNamespace

    estimator = _no_moments_estimator(human)

    rng = np.random.default_rng(seed)
    pm = human.model
    Q, V, A = [], [], []
    for kind in kinds:
        v, a = rng.normal(0.0, 0.5, pm.nv), rng.normal(0.0, 5.0, pm.nv)
        if kind == "random":
            pin.seed(int(rng.integers(2**31)))
            q = pin.randomConfiguration(pm, *base_bounds(pm))
        else:
            q = standing(human, rng, 0.1)
        if kind == "free fall":
            v, a = np.zeros(pm.nv), translating(human, q, -G * human.up)
        elif kind == "parallel":
            v, a = np.zeros(pm.nv), translating(human, q, [1e5, 0.0, 3e4])
        elif kind == "nan":
            q = q.copy()
            q[int(rng.integers(pm.nq))] = np.nan
        Q.append(q), V.append(v), A.append(a)
    time = np.arange(len(kinds)) * 0.01
    batch = estimator.estimate(SimpleNamespace(time=time, q=np.array(Q), v=np.array(V), a=np.array(A)))
    for i in range(len(kinds)):
        r = estimator.step(Q[i], V[i], A[i], time=time[i])
        check_frame(r, human)
        assert int(batch.state[i]) == int(r.state), (i, kinds[i])
        assert bool(batch.projected[i]) == r.projected
        for name in ("force", "free_moment", "residual", "total_force"):
            np.testing.assert_allclose(getattr(batch, name)[i], getattr(r, name), rtol=1e-9, atol=1e-7,
                                       err_msg=f"{name} of frame {i} ({kinds[i]})")
        np.testing.assert_allclose(batch.cop[i], r.cop, rtol=1e-9, atol=1e-9)


def _overflowing(human, kind):
    rng = np.random.default_rng(1)
    q = standing(human, rng, 0.1)
    v, a = np.zeros(human.nv), np.zeros(human.nv)
    d = rng.normal(0.0, 1.0, human.nv)
    if kind == "v":
        v = d * 1e160
    else:
        q[0] += 1e306
        q[2] += 1e306
        a = d
    return q, v, a


@pytest.mark.parametrize("kind", ["v", "q"])
def test_overflowing_inputs_are_flagged(estimator, human, kind):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = estimator.step(*_overflowing(human, kind))
    check_frame(r, human)


def test_standing_still_is_double_support(estimator, human):
    """Sanity of the generator above: at rest on both feet the estimator sees double support carrying the weight."""
    rng = np.random.default_rng(0)
    q = standing(human, rng, 0.0)
    r = estimator.step(q, np.zeros(human.nv), np.zeros(human.nv))
    check_frame(r, human)
    assert r.state == Support.DOUBLE
    np.testing.assert_allclose(r.total_force @ human.up, human.total_mass * G, rtol=1e-9)


# =============================================================================== 3. no silent extrapolation
@pytest.fixture(scope="module")
def biped():
    from cfmest.model.model import Model

    return Model.from_osim(CORPUS / "tiny_biped.osim")


@pytest.fixture(scope="module")
def biped_motion():
    return read_storage(CORPUS / "valid.mot")


@settings(max_examples=max(10, EXAMPLES // 2), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(picks=st.lists(st.tuples(st.integers(0, 13), st.booleans(), st.floats(1e-3, 0.3), st.booleans()),
                      min_size=0, max_size=5))
def test_range_warning_names_exactly_the_coordinates_outside(biped, biped_motion, picks):
    """Push some coordinates beyond (or just inside) the model's range + 5 %: one warning naming exactly those beyond."""
    from cfmest.motion.kinematics import FilterSpec
    from cfmest.motion.motion import ExtrapolationWarning, motion_kinematics

    cmap = biped.cmap
    deg = biped_motion
    data = np.array(deg.data)
    for k, n in enumerate(deg.columns):
        if cmap.motion_types[cmap.index(n)] == "rotational":
            data[:, k] = np.deg2rad(data[:, k])
    state = {}  # coordinate -> beyond? (the last pick of a coordinate wins)
    for idx, beyond, d, upper in picks:
        name = cmap.coordinates[idx]
        lo, hi = cmap.ranges[idx]
        tol = 0.05 * (hi - lo)
        k = deg.columns.index(name)
        data[:, k] = deg.data[:, k] if cmap.motion_types[idx] != "rotational" else np.deg2rad(deg.data[:, k])
        edge, sign = (hi + tol, 1.0) if upper else (lo - tol, -1.0)
        data[5, k] = edge + sign * d if beyond else edge - sign * d
        state[name] = beyond
    expected = {n for n, beyond in state.items() if beyond}
    table = Table(deg.time, deg.columns, data, name="pushed", in_degrees=False, path="pushed.mot")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        motion_kinematics(biped, table, FilterSpec(None))
    ext = [w for w in caught if issubclass(w.category, ExtrapolationWarning)]
    if not expected:
        assert ext == []
        return
    assert len(ext) == 1, [str(w.message) for w in ext]
    msg = str(ext[0].message)
    assert msg.startswith("pushed.mot: ") and "\n" not in msg
    named = set(msg.rsplit("for: ", 1)[1].split(", "))
    assert named == expected


@pytest.mark.parametrize("motion", ["valid.mot", "uneven_sampling.mot", "outside_ranges.mot", "radians_says_degrees.mot"])
def test_batch_equals_step_on_corpus_motions(biped, motion):
    """On the biped (a coordinate-map model), the batch estimate of a corpus motion is its frame-by-frame estimate."""
    from cfmest.method.estimator import Estimator, EstimatorConfig
    from cfmest.motion.motion import motion_kinematics

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state = motion_kinematics(biped, read_storage(CORPUS / motion))
    est = Estimator(biped, EstimatorConfig(mode="paper"))
    batch = est.estimate(state)
    for i in range(len(state)):
        r = est.step(state.q[i], state.v[i], state.a[i], state.c[i], state.time[i])
        check_frame(r, biped)
        assert int(batch.state[i]) == int(r.state)
        for name in ("force", "free_moment", "residual", "joint_moments"):
            np.testing.assert_allclose(getattr(batch, name)[i], getattr(r, name), rtol=1e-9, atol=1e-7)


def test_range_warning_once_per_file_through_the_cli(tmp_path, capsys):
    from cfmest.app.cli import main

    rc = main(["estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "outside_ranges.mot"), "-o",
               str(tmp_path), "--no-plots"])
    err = capsys.readouterr().err.splitlines()
    assert rc == 0
    lines = [line for line in err if "coordinate ranges" in line]
    assert len(lines) == 1 and "outside_ranges.mot" in lines[0] and "knee_angle_r" in lines[0], err


@settings(max_examples=max(10, EXAMPLES // 2), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(offset=st.floats(1e-6, 100.0), after=st.booleans(), inside=st.lists(st.floats(0.0, 1.0), max_size=3))
def test_times_outside_the_data_are_refused(biped, biped_motion, offset, after, inside):
    from cfmest.motion.kinematics import FilterSpec
    from cfmest.motion.motion import motion_kinematics

    t0, t1 = float(biped_motion.time[0]), float(biped_motion.time[-1])
    ok = [t0 + u * (t1 - t0) for u in inside]
    spec = FilterSpec(6.0, order=3, method="opensim")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if ok:
            state = motion_kinematics(biped, biped_motion, spec, times=ok)
            assert np.isfinite(state.q).all() and len(state) == len(ok)
        bad = t1 + offset if after else t0 - offset
        assume(abs(bad - (t1 if after else t0)) > 1e-9 * (t1 - t0))
        with pytest.raises(InputError, match="outside the data's time range") as exc:
            motion_kinematics(biped, biped_motion, spec, times=ok + [bad])
    assert exc.value.path == str(CORPUS / "valid.mot")
