"""Movements beyond walking (issue 21), with known answers: synthetic motions on the gait2354 model whose
feet are placed exactly (forward kinematics and the model's own centre of mass), estimated in the default
mode "contact".

* a symmetric squat (both feet flat and still, the centre of mass between them) splits evenly;
* a still, asymmetric stance puts on each foot the share the lever rule gives between the feet's centres,
  and a centre of mass over one foot puts (almost) the whole load on it;
* a two-foot landing is double support from its first frame on the ground;
* a one-leg stance with the other foot held 2–5 cm above the ground puts the whole load on the standing
  foot (the held foot is still and within the contact height: only its height tells it is off the ground);
* a foot never flat in a motion is named (``Estimate.method_notes``, one warning), not silently changed;
* the support rule itself (:func:`cfmest.method.support.contact_support`) on hand-made soles.
"""
from __future__ import annotations

import warnings
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq, least_squares

from cfmest.method.contact import foot_placements, point_heights
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.method.flags import sole_points
from cfmest.method.support import DOUBLE, FLIGHT, SINGLE_LEFT, SINGLE_RIGHT, Soles, Support, contact_support

UP = np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def model(gait_scaled):
    return gait_scaled


def coords(model, **values):
    c = np.zeros(len(model.coordinates))
    for k, v in values.items():
        c[model.coordinates.index(k)] = v
    return c


def feet_and_com(model, c):
    """World sole points (2, K, 3) and the centre of mass of pose ``c``."""
    q = model.state(c[None])[0]
    pl = foot_placements(model, q[None])
    com = pin.centerOfMass(model.model, model.model.createData(), q)
    return sole_points(model, pl)[0], com


def placed(model, base: dict, unknowns: tuple[str, ...], residual, tol=1e-6) -> np.ndarray:
    """The pose ``base`` with ``unknowns`` (added to ``base``'s values) solved so that
    ``residual(soles, com)`` vanishes (to ``tol`` m)."""
    def pose(x):
        values = dict(base)
        for name, v in zip(unknowns, x):
            values[name] = values.get(name, 0.0) + v
        return coords(model, **values)

    sol = least_squares(lambda x: residual(*feet_and_com(model, pose(x))), np.zeros(len(unknowns)),
                        xtol=1e-12, ftol=1e-12)
    assert np.abs(sol.fun).max() < tol, sol.fun
    return pose(sol.x)


def still(model, c, n=40, rate=100.0):
    """A still motion: pose ``c`` held for ``n`` frames (v = a = 0)."""
    C = np.repeat(c[None], n, 0)
    q, v, a = model.state(C, np.zeros_like(C), np.zeros_like(C))
    return SimpleNamespace(time=np.arange(n) / rate, q=q, v=v, a=a, c=C)


def moving(model, C, rate=100.0):
    """A motion of coordinates ``C`` (n, nc) sampled at ``rate``, derivatives by central differences."""
    dt = 1.0 / rate
    cd = np.gradient(C, dt, axis=0)
    cdd = np.gradient(cd, dt, axis=0)
    q, v, a = model.state(C, cd, cdd)
    return SimpleNamespace(time=np.arange(len(C)) * dt, q=q, v=v, a=a, c=C)


def on_ground(model, c, height=0.02):
    """``c`` with pelvis_ty so that the lowest sole point of both feet is ``height`` above the ground
    (sole points are markers on the skin, a little above the sole)."""
    soles, _ = feet_and_com(model, c)
    c = c.copy()
    c[model.coordinates.index("pelvis_ty")] += height - (soles @ UP).min()
    return c


def centre(soles_k):
    """Ground-plane centre (x, z) of one foot's sole points."""
    return soles_k[:, [0, 2]].mean(axis=0)


def share_left(e):
    with np.errstate(invalid="ignore", divide="ignore"):
        return e.force[:, 0, 1] / e.total_force[:, 1]


def estimate(model, motion):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Estimator(model, EstimatorConfig(joint_moments=False)).estimate(motion)


# ------------------------------------------------------------------------- known answers
def test_symmetric_squat_splits_evenly(model):
    """Both feet flat and fixed on the ground while the body goes down and up again in 2 s (hip flexion to
    0.9 rad): double support on every frame and half the load on each foot (the model is symmetric)."""
    stand = on_ground(model, coords(model))
    soles0, _ = feet_and_com(model, stand)
    t = np.arange(201) / 100.0
    C = [_squat_pose(model, stand, soles0, th) for th in 0.45 * (1 - np.cos(np.pi * t))]
    e = estimate(model, moving(model, np.array(C)))
    assert (e.state == int(Support.DOUBLE)).all()
    np.testing.assert_allclose(share_left(e), 0.5, atol=0.03)


def _squat_pose(model, stand, soles0, th):
    """Hip flexion ``th``, knee −2 ``th``, ankle ``th`` on both legs (feet parallel to the ground), the
    pelvis translated so that the feet stay where they stood."""
    c = coords(model, hip_flexion_r=th, hip_flexion_l=th, knee_angle_r=-2 * th, knee_angle_l=-2 * th,
               ankle_angle_r=th, ankle_angle_l=th)
    c[model.coordinates.index("pelvis_ty")] = stand[model.coordinates.index("pelvis_ty")]
    soles, _ = feet_and_com(model, c)
    shift = (soles0 - soles).mean(axis=(0, 1))
    for k, name in enumerate(("pelvis_tx", "pelvis_ty", "pelvis_tz")):
        c[model.coordinates.index(name)] += shift[k]
    return c


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.75, 1.0])
def test_still_asymmetric_stance_follows_the_centre_of_mass(model, fraction):
    """Both feet flat where they stand, the pelvis moved sideways (both hips ad/abducted to keep the feet in
    place) until the centre of mass lies ``fraction`` of the way from the right foot's centre to the left's:
    the left foot carries that share (the lever rule between the feet's centres), within 0.1."""
    stand = on_ground(model, coords(model))
    soles0, _ = feet_and_com(model, stand)
    cl, cr = centre(soles0[0]), centre(soles0[1])
    target = cr + fraction * (cl - cr)

    def residual(soles, com):  # both heels where they stood (height and side), the CoM's side at the target
        return [*(soles[0, 0] - soles0[0, 0])[[1, 2]], *(soles[1, 0] - soles0[1, 0])[[1, 2]], com[2] - target[1]]

    c = placed(model, {"pelvis_ty": stand[model.coordinates.index("pelvis_ty")]},
               ("pelvis_tz", "pelvis_ty", "hip_adduction_l", "hip_adduction_r"), residual, tol=5e-3)
    e = estimate(model, still(model, c))
    assert (e.state != int(Support.FLIGHT)).all()
    assert np.abs(share_left(e) - fraction).max() <= 0.1


def test_two_foot_landing_is_double_support_from_its_first_frame(model):
    """The body falls freely onto both feet at once (1.5 m/s at touchdown, stopped by flexing the knees
    within ~0.15 s): every frame from the first with the soles on the ground is double support, the load
    split evenly."""
    stand = on_ground(model, coords(model))
    iy = model.coordinates.index("pelvis_ty")
    t = np.arange(81) / 200.0
    t0 = 1.5 / 9.80665  # touchdown, after a free fall from the apex at t = 0 (11.5 cm up), 1.5 m/s
    y = np.where(t < t0, 1.5 * (t0 - t) - 0.5 * 9.80665 * (t0 - t) ** 2, 0.0)
    dec = t >= t0  # after touchdown: the knees flex and the body stops (a smooth deceleration)
    th = np.where(dec, 0.15 * (1 - np.exp(-((t - t0) / 0.05))), 0.0)
    soles0, _ = feet_and_com(model, stand)
    C = []
    for yi, thi in zip(y, th):
        c = _squat_pose(model, stand, soles0, thi)
        c[iy] += yi
        C.append(c)
    C = np.array(C)
    e = estimate(model, moving(model, C, rate=200.0))
    first = int(np.flatnonzero(t >= t0)[0])  # the soles on the ground
    assert (e.state[2:first - 2] == int(Support.FLIGHT)).all()  # in the air before (the ends: one-sided differences)
    assert (e.state[first:] == int(Support.DOUBLE)).all()
    np.testing.assert_allclose(share_left(e)[first:], 0.5, atol=0.05)


@pytest.mark.parametrize("lift", [0.025, 0.04, 0.055])
def test_one_leg_stance_with_the_other_foot_held_up(model, lift):
    """Standing on the left foot, the right one held ``lift`` above the ground (hip and knee flexed, flat),
    the centre of mass over the left foot: single support on the left, the whole load on it, on every frame,
    though the held foot is still and within the contact height (0.10 m)."""
    stand = on_ground(model, coords(model))
    soles0, _ = feet_and_com(model, stand)
    cl = centre(soles0[0])
    # the right foot up: hip flexion φ, knee −2φ, ankle φ keep it flat; φ such that it rises by ``lift``
    def right_lift(phi):
        c = coords(model, hip_flexion_r=phi, knee_angle_r=-2 * phi, ankle_angle_r=phi,
                   pelvis_ty=stand[model.coordinates.index("pelvis_ty")])
        z = point_heights(model, foot_placements(model, model.state(np.array([stand, c]))))
        return (z[1, 1, :2] - z[0, 1, :2]).min()

    phi = brentq(lambda p: right_lift(p) - lift, 0.0, 1.0, xtol=1e-12)
    base = {"hip_flexion_r": phi, "knee_angle_r": -2 * phi, "ankle_angle_r": phi,
            "pelvis_ty": stand[model.coordinates.index("pelvis_ty")]}

    def residual(soles, com):  # the left foot where it stood, the centre of mass over its centre
        return [*(soles[0, 0] - soles0[0, 0]), com[0] - cl[0], com[2] - cl[1]]

    c = placed(model, base, ("pelvis_tz", "hip_adduction_l", "pelvis_ty", "lumbar_extension"), residual)
    z = point_heights(model, foot_placements(model, model.state(np.array([stand, c]))))  # (2, 2, 2 + K)
    held = (z[1, 1, :2] - z[0, 1, :2]).min()  # the right heel and toe point above where they stood
    assert 0.019 <= held <= 0.052  # the premise: the right foot 2-5 cm up (the left leg's adduction, which
    # brings the centre of mass over the left foot, lowers the pelvis: ~5 mm of the lift)
    e = estimate(model, still(model, c))
    assert (e.state == int(Support.LEFT)).all()
    np.testing.assert_allclose(e.force[:, 0], e.total_force, atol=1e-9)
    assert (e.force[:, 1] == 0).all()
    assert not e.flags.masks["load_on_foot_in_air"].any()


# ------------------------------------------------------------------------- no silent change of method
def test_a_foot_never_flat_is_named_with_its_frames(gait_adjusted):
    from conftest import GAIT, need

    from cfmest.motion.kinematics import FilterSpec
    from cfmest.motion.motion import motion_kinematics

    short = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto"), FilterSpec(None))
    with pytest.warns(UserWarning, match="the left foot is never flat") as caught:
        e = Estimator(gait_adjusted, EstimatorConfig(joint_moments=False)).estimate(short)
    assert sum("never flat" in str(w.message) for w in caught) == 1
    (note,) = e.method_notes
    assert note.foot == "left" and note.part == "contact_region"
    ds = np.flatnonzero(e.state == int(Support.DOUBLE))
    assert len(ds) and note.frames == tuple(ds.tolist())
    d = note.to_dict()
    assert d["frames"] == len(ds) and d["frame_ranges"][0][0] == ds[0] and d["frame_ranges"][-1][1] == ds[-1]


# ------------------------------------------------------------------------- the rule on hand-made soles
def _soles():
    """Two 25 × 10 cm soles, 30 cm apart (centres at y = ±0.15), in ground-plane coordinates."""
    x = np.array([[0.0, 0.25, 0.25, 0.0], [0.0, 0.25, 0.25, 0.0]])
    y = np.array([[-0.2, -0.2, -0.1, -0.1], [0.1, 0.1, 0.2, 0.2]])
    return Soles(x, y, (4, 4))


@pytest.mark.parametrize("case, args, want", [
    ("standing still", (0.0, (True, True), (True, True), (True, True), 0.12, 0.0), DOUBLE),
    ("one foot held up, subpoint on the other", (0.0, (True, True), (True, False), (True, False), 0.12, -0.15),
     SINGLE_LEFT),
    ("one foot held up, subpoint between the feet", (0.0, (True, True), (True, False), (True, False), 0.12, 0.0),
     DOUBLE),
    ("skating, subpoint between", (1.2, (True, True), (True, True), (True, True), 0.12, 0.0), DOUBLE),
    ("skating, subpoint on the right", (1.2, (True, True), (True, True), (True, True), 0.12, 0.15), SINGLE_RIGHT),
    ("swing foot passing fast", (3.0, (True, True), (True, True), (True, False), 0.12, -0.15), SINGLE_LEFT),
    ("one foot above the contact height", (0.0, (True, False), (True, True), (True, False), 0.12, 0.0), SINGLE_LEFT),
])
def test_contact_support_rule(case, args, want):
    speed, low, level, touch, sx, sy = args
    assert contact_support(600.0, 20.0, speed, (0.8, 2.0), low, level, touch, _soles(), sx, sy, 0.02) == want, case
    assert contact_support(10.0, 20.0, speed, (0.8, 2.0), low, level, touch, _soles(), sx, sy, 0.02) == FLIGHT


def test_heights_premise_of_the_held_foot(model):
    """The synthetic poses are what they claim: on the ground, the feet's lowest sole points 2 cm up."""
    stand = on_ground(model, coords(model))
    z = point_heights(model, foot_placements(model, model.state(stand[None])))[0]
    assert z[:, 2:].min() == pytest.approx(0.02)


def test_summary_names_the_fallback(gait_adjusted):
    """_summary.json's ``method_fallbacks``: the part, the foot, why, and the frames (as runs of indices)."""
    from conftest import GAIT, need

    from cfmest.app.outputs import summary
    from cfmest.app.pipeline import run_estimation
    from cfmest.motion.kinematics import FilterSpec

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = run_estimation(gait_adjusted, str(need(f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto")),
                             EstimatorConfig(joint_moments=False), FilterSpec(None))
        full = run_estimation(gait_adjusted, str(need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto")),
                              EstimatorConfig(joint_moments=False), FilterSpec(None))
    (fb,) = summary(run)["method_fallbacks"]
    assert fb["part"] == "contact_region" and fb["foot"] == "left" and "never flat" in fb["reason"]
    assert fb["frames"] == int((run.estimate.state == int(Support.DOUBLE)).sum()) > 0
    assert summary(full)["method_fallbacks"] == []
