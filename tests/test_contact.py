"""Mode "contact" (issue 14): contact regions from foot kinematics, continuity through double support,
the smoothness check of motions; balance, single support, flight, invariance and mirror symmetry."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from cfmest.method.contact import contact_region
from cfmest.model.convert import convert, to_urdf_string
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.osim.storage import read_storage
from cfmest.motion.kinematics import FilterSpec
from cfmest.app.metrics import PAPER_LI2023, validation_report
from cfmest.model import Model
from cfmest.motion import motion_kinematics
from cfmest.method.phases import ContinuityConfig, phase_targets, smooth_shares
from cfmest.app.pipeline import measured_at_frames
from cfmest.motion.smoothness import assess
from cfmest.method.support import Support
from conftest import GAIT, HAMNER, TENDOF, need

RRA = f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"


def contact(kind="phase", **kw):
    return EstimatorConfig(mode="contact", continuity=ContinuityConfig(kind), **kw)


@pytest.fixture(scope="module")
def walk(gait_adjusted):
    return motion_kinematics(gait_adjusted, need(RRA), FilterSpec(None))


@pytest.fixture(scope="module")
def walk_phase(gait_adjusted, walk):
    return Estimator(gait_adjusted, contact("phase")).estimate(walk)


# ---------------------------------------------------------------- the contact region
def test_contact_region_follows_the_foot():
    alpha = np.array([0.0, 0.6, 1.0, 1.25])
    lo, hi = contact_region(alpha, np.array([0.0, 40.0, 80.0, 110.0]) * 1e-3, 0.010)  # heel strike
    assert lo == 0.0 and hi == pytest.approx(0.6 * 10 / 40)
    lo, hi = contact_region(alpha, np.array([90.0, 20.0, 3.0, 0.0]) * 1e-3, 0.010)  # heel off
    assert lo == pytest.approx(0.6 + 0.4 * 10 / 17) and hi == 1.25
    assert contact_region(alpha, np.zeros(4), 0.010) == (0.0, 1.25)  # flat foot
    assert contact_region(alpha, np.array([50.0, 30.0, 20.0, 25.0]) * 1e-3, 0.010) == (1.0, 1.0)  # none: the lowest
    lo, hi = contact_region(alpha[::-1], np.array([0.0, 3.0, 20.0, 90.0]) * 1e-3, 0.010)  # order does not matter
    assert (lo, hi) == pytest.approx((0.6 + 0.4 * 10 / 17, 1.25))


def test_smooth_shares_is_the_least_squares_minimiser():
    rng = np.random.default_rng(3)
    s = rng.uniform(0, 1, 30)
    for b0, b1 in ((1.0, 0.0), (math.nan, 0.0), (math.nan, math.nan)):
        lam = 7.0
        x = smooth_shares(s, b0, b1, lam)

        def cost(y, b0=b0, b1=b1, lam=lam):
            z = np.concatenate([[b0] if math.isfinite(b0) else [], y, [b1] if math.isfinite(b1) else []])
            return ((y - s) ** 2).sum() + lam * (np.diff(z) ** 2).sum()
        for _ in range(20):  # no perturbation does better
            assert cost(x) <= cost(x + 1e-4 * rng.normal(size=len(x))) + 1e-12
        # mirror: s -> 1 - s, b -> 1 - b gives 1 - x
        np.testing.assert_allclose(smooth_shares(1 - s, 1 - b0, 1 - b1, lam), 1 - x, atol=1e-12)


def test_phase_targets_only_in_double_support():
    state = np.array([1, 1, 3, 3, 3, 2, 2, 0, 3, 3])
    share = np.array([np.nan, np.nan, 0.5, 0.5, 0.5, np.nan, np.nan, np.nan, 0.4, 0.6])
    x = phase_targets(np.arange(10) * 0.01, state, share, 0.02)
    assert np.isnan(x[[0, 1, 5, 6, 7]]).all() and np.isfinite(x[[2, 3, 4, 8, 9]]).all()
    assert x[2] > 0.5 > x[4] and x[2] + x[4] == pytest.approx(1.0)  # pulled towards 1 (left before) and 0 (right after)


# ---------------------------------------------------------------- exact properties on the paper's trial
@pytest.mark.parametrize("kind", ["none", "causal", "phase"])
def test_balance_single_support_and_flight_exact(gait_adjusted, walk, kind):
    e = Estimator(gait_adjusted, contact(kind)).estimate(walk)
    loaded = (e.state != Support.FLIGHT) & (e.state != Support.INVALID)
    scale = np.abs(e.total_force).max()
    np.testing.assert_allclose(e.force.sum(1)[loaded], e.total_force[loaded], atol=1e-9 * scale)
    # the residual is exactly what the feet do not carry, and equals T_X X − shift × f in double support
    cop = np.nan_to_num(e.cop)
    feet = np.cross(cop, e.force).sum(1) + e.free_moment.sum(1)
    np.testing.assert_allclose(e.total_moment - feet, e.residual, atol=1e-9 * scale)
    single = (e.state == Support.LEFT) | (e.state == Support.RIGHT)
    assert single.sum() > 700
    np.testing.assert_allclose(e.residual[single], 0.0, atol=1e-8 * scale)  # single support: exact
    off = np.where(e.state[single] == Support.LEFT, 1, 0)
    assert np.all(e.force[single][np.arange(single.sum()), off] == 0.0)
    ds = e.state == Support.DOUBLE
    # T_X X is along the DDCS X axis, within the ground plane's lines through M, N: the part of the residual
    # not explained by the shift has no component along f (T_X X ⟂ f since f = F_X X + F_Z Z ... and X ⟂ f × X)
    rest = e.residual[ds] + np.cross(e.shift[ds], e.total_force[ds])
    M, N = e.cop[ds, 0], e.cop[ds, 1]
    X = (M - N) / np.linalg.norm(M - N, axis=1)[:, None]
    np.testing.assert_allclose(np.cross(rest, X), 0.0, atol=1e-7 * scale)


def test_flight_is_zero_on_the_run():
    m = Model.from_osim(need(f"{HAMNER}/subject02_RRA_Adjusted.osim"))
    state = motion_kinematics(m, need(f"{HAMNER}/rra_run_1_Kinematics_q.sto"), FilterSpec(None))
    e = Estimator(m, contact("phase", joint_moments=False)).estimate(state)
    flight = e.state == Support.FLIGHT
    assert flight.sum() > 50 and (e.state == Support.DOUBLE).sum() == 0
    assert np.all(e.force[flight] == 0.0)


def test_contact_is_the_default_and_paper_mode_is_unchanged(gait_adjusted, walk):
    """The library's default is the command line's (mode "contact"); mode "paper" ignores every contact
    setting (the paper's method, unchanged)."""
    cfg = EstimatorConfig()
    assert cfg.mode == "contact"
    a = Estimator(gait_adjusted, EstimatorConfig(mode="paper")).estimate(walk)
    b = Estimator(gait_adjusted, EstimatorConfig(mode="paper", contact=contact().contact)).estimate(walk)
    for name in ("force", "cop", "residual", "shift", "a", "k"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_beats_the_paper_on_every_component(gait_adjusted, walk, walk_phase):
    mf, mc = measured_at_frames(gait_adjusted, need(f"{GAIT}/subject01_walk1_grf.xml"), walk.time)
    e = walk_phase
    rep = validation_report({s: e.force[:, i] for i, s in enumerate(("left", "right"))}, None, mf, None,
                            gait_adjusted.total_mass)
    for side in ("left", "right"):
        for comp, (mae, _) in PAPER_LI2023[side].items():
            assert rep.feet[side].components[comp].mae <= mae, (side, comp)


def test_causal_estimate_equals_step(gait_adjusted, walk):
    """Continuity "causal" over a motion is what a controller's step-by-step loop gets (rest heights fixed
    from the motion first in both)."""
    e = Estimator(gait_adjusted, contact("causal")).estimate(walk)
    est = Estimator(gait_adjusted, contact("causal"))
    est.prime(walk.q)
    for i in range(0, len(walk.time)):
        f = est.step(walk.q[i], walk.v[i], walk.a[i], walk.c[i], walk.time[i])
        assert int(f.state) == e.state[i]
        np.testing.assert_array_equal(f.force, e.force[i])


def test_phase_continuity_is_the_kernel_again_with_the_targets(gait_adjusted, walk, walk_phase):
    """Continuity "phase" moves the solved double-support shares to their whole-phase targets without
    searching again (kernel.phase_continuity): bit for bit what the kernel's full pass with the targets
    (contact_options[4] = 2) gives on those frames, and the per-frame pass elsewhere."""
    est = Estimator(gait_adjusted, contact("none"))
    first = est.estimate(walk)  # the per-frame shares, with the rest heights from the motion
    with np.errstate(divide="ignore", invalid="ignore"):
        share = (first.force[:, 0] @ gait_adjusted.up) / (first.total_force @ gait_adjusted.up)
    targets = phase_targets(walk.time, first.state, share, ContinuityConfig().time_constant)
    rows = np.flatnonzero(np.isfinite(targets))
    assert len(rows) > 50 and (first.state[rows] == int(Support.DOUBLE)).all()
    x = est.frame_inputs(walk.q[rows], walk.v[rows], walk.a[rows], walk.c[rows])._replace(continuity=targets[rows])
    stream = est.stream()
    stream.prime(walk.q)  # the rest heights estimate() took from the motion
    stream.options[4] = 2.0  # kind "phase": the target share of each frame
    again = est.solve(x, stream)
    others = np.setdiff1d(np.arange(len(walk)), rows)
    for name in ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "shift", "joint_moments"):
        np.testing.assert_array_equal(getattr(walk_phase, name)[rows], getattr(again, name), err_msg=name)
        np.testing.assert_array_equal(getattr(walk_phase, name)[others], getattr(first, name)[others], err_msg=name)
    moved = np.abs(walk_phase.force[rows] - first.force[rows]).max()
    assert moved > 10.0  # the targets did move the shares (the comparison is not vacuous)


def test_running_rest_heights_are_causal(gait_adjusted, walk):
    """rest = "running": frame i's estimate depends on frames up to i only."""
    cfg = contact("causal", contact=contact().contact.__class__(rest="running"))
    full = Estimator(gait_adjusted, cfg).estimate(walk)
    n = 700
    part = Estimator(gait_adjusted, cfg).estimate(type(walk)(**{k: (v[:n] if isinstance(v, np.ndarray) and len(v) == len(walk.time) else v)
                                                              for k, v in vars(walk).items()}))
    np.testing.assert_array_equal(part.force, full.force[:n])


# ---------------------------------------------------------------- invariance
def test_invariance_translation_converted_model(gait_adjusted, walk, walk_phase):
    m = gait_adjusted
    ix, iz = m.coordinates.index("pelvis_tx"), m.coordinates.index("pelvis_tz")
    c = walk.c.copy()
    c[:, ix] += 2.5
    c[:, iz] -= 0.7
    q = np.array([m.state(ci, cdi, cddi)[0] for ci, cdi, cddi in zip(c, walk.cd, walk.cdd)])
    shifted = type(walk)(**{**vars(walk), "c": c, "q": q})
    e = Estimator(m, contact("phase")).estimate(shifted)
    np.testing.assert_array_equal(e.state, walk_phase.state)
    scale = np.abs(walk_phase.force).max()
    np.testing.assert_allclose(e.force, walk_phase.force, atol=1e-8 * scale)
    ok = np.isfinite(walk_phase.cop)
    np.testing.assert_allclose(e.cop[ok], (walk_phase.cop + np.array([2.5, 0, -0.7]))[ok], atol=1e-8)


def test_invariance_rotation_about_up(human):
    rng = np.random.default_rng(4)
    q = pin.neutral(human.model)
    pin.framesForwardKinematics(human.model, human.data, q)
    lowest = min(human.data.oMf[f.frame_id].act(p)[1] for f in human.feet.values() for p in f.geometry.sole)
    q[1] -= lowest
    v, a = np.zeros(human.nv), 0.3 * rng.normal(size=human.nv)
    a[:6] *= 0.3
    e0 = Estimator(human, contact("causal")).step(q, v, a)
    assert e0.state == Support.DOUBLE
    for angle, shift in ((0.7, np.array([0.3, 0.0, -1.2])), (-2.0, np.array([-5.0, 0.0, 2.0]))):
        R = pin.utils.rpyToMatrix(0.0, angle, 0.0)
        q2 = q.copy()
        q2[:7] = pin.SE3ToXYZQUAT(pin.SE3(R, shift) * pin.XYZQUATToSE3(q[:7]))
        e = Estimator(human, contact("causal")).step(q2, v, a)
        scale = np.abs(e0.force).max()
        assert e.state == e0.state
        np.testing.assert_allclose(e.force, e0.force @ R.T, atol=1e-8 * scale)
        np.testing.assert_allclose(e.cop, e0.cop @ R.T + shift, atol=1e-8)


def test_mirror_symmetry(tmp_path, gait_adjusted, walk):
    """The mirrored model (left and right exchanged) gives the mirrored estimate, continuity included."""
    from mirror import S, mirror_sidecar, mirror_urdf, swap

    conv = convert(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    (tmp_path / "m.urdf").write_text(mirror_urdf(to_urdf_string(conv)))
    mm = Model.from_urdf(tmp_path / "m.urdf", mirror_sidecar(conv.sidecar()))
    perm = [gait_adjusted.coordinates.index(swap(n)) for n in mm.coordinates]
    frames = np.arange(150, 300)  # the first double-support phase and its neighbours
    sub = {k: (v[frames] if isinstance(v, np.ndarray) and len(v) == len(walk.time) else v) for k, v in vars(walk).items()}
    cfg = contact("phase", refine_rounds=8)
    eo = Estimator(gait_adjusted, cfg)
    em = Estimator(mm, cfg)
    cm = walk.c[:, perm]
    e0 = eo.estimate(type(walk)(**sub), rest_from=walk.q)  # the rest heights of the whole walk
    c, cd, cdd = sub["c"][:, perm], sub["cd"][:, perm], sub["cdd"][:, perm]
    st = [mm.state(*x) for x in zip(c, cd, cdd)]
    mirrored = type(walk)(**{**sub, "c": c, "cd": cd, "cdd": cdd, "q": np.array([s[0] for s in st]),
                             "v": np.array([s[1] for s in st]), "a": np.array([s[2] for s in st])})
    e = em.estimate(mirrored, rest_from=np.array([mm.state(ci, ci * 0, ci * 0)[0] for ci in cm]))
    assert (e0.state == Support.DOUBLE).sum() > 100
    np.testing.assert_array_equal(e.state, np.array([{1: 2, 2: 1}.get(int(s), int(s)) for s in e0.state]))
    scale = np.abs(e0.force).max()
    np.testing.assert_allclose(e.force[:, ::-1], e0.force @ S, atol=1e-7 * scale)
    ok = np.isfinite(e0.cop)
    np.testing.assert_allclose(e.cop[:, ::-1][ok], (e0.cop @ S)[ok], atol=1e-7)


# ---------------------------------------------------------------- smoothness of the input motion
@pytest.mark.parametrize("rel, smooth", [(RRA, True), (f"{GAIT}/subject01_walk1_ik.mot", False),
                                         (f"{TENDOF}/subject01_walk_IK.mot", False),
                                         (f"{HAMNER}/rra_run_1_Kinematics_q.sto", True),
                                         (f"{HAMNER}/subject02_running_ik.mot", False)])
def test_smoothness_verdict(rel, smooth):
    path = need(rel)
    assert assess(read_storage(path), path).smooth is smooth


def test_rra_measured_smooth_without_its_name(tmp_path):
    src = need(RRA)
    copy = tmp_path / "walk.sto"
    copy.write_bytes(src.read_bytes())
    v = assess(read_storage(copy), copy)
    assert v.smooth and v.high_fraction < 0.01 and "Hz" in v.reason


def test_cli_does_not_filter_rra_twice(tmp_path):
    model = need(f"{GAIT}/subject01_simbody_adjusted.osim")
    r = subprocess.run([sys.executable, "-m", "cfmest.app.cli", "estimate", str(model), str(need(RRA)), "-o",
                        str(tmp_path / "out"), "--no-plots"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "already smooth; not low-passed again" in r.stderr
    import json

    summary = json.loads(next((tmp_path / "out").glob("*_summary.json")).read_text())
    assert summary["filter"]["cutoff_hz"] is None and summary["estimator"]["mode"] == "contact"


def test_a_foot_never_flat_keeps_its_whole_sole_and_says_so(gait_adjusted, walk):
    """walk1 RRA 0.75-1.25 s cuts the left foot's stance off (toe-off at the start, heel strike at the end): its heel
    and toe are never on the ground together, so contact mode cannot tell its contact region: the left sole keeps its
    whole segment (the paper's), the estimate names it with its frames and one warning says so; the right foot keeps
    its contact regions (the estimate differs from the paper's method). On the full cycle both feet are flat at
    mid-stance and nothing is said."""
    import warnings

    from cfmest.method.contact import flat_stance, rest_heights

    short = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto"), FilterSpec(None))
    assert flat_stance(gait_adjusted, short.q, rest_heights(gait_adjusted, short.q), 0.010).tolist() == [False, True]
    with pytest.warns(UserWarning, match="the left foot is never flat on the ground"):
        got = Estimator(gait_adjusted, contact()).estimate(short)
    assert [(n.part, n.foot) for n in got.method_notes] == [("contact_region", "left")]
    paper = Estimator(gait_adjusted, EstimatorConfig(mode="paper")).estimate(short)
    assert (paper.state == int(Support.DOUBLE)).any() and not np.array_equal(got.force, paper.force)
    assert flat_stance(gait_adjusted, walk.q, rest_heights(gait_adjusted, walk.q), 0.010).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert Estimator(gait_adjusted, contact()).estimate(walk).method_notes == ()
