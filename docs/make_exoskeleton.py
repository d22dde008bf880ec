"""Regenerate the numbers of docs/exoskeleton.md: ``python docs/make_exoskeleton.py``.

Writes docs/exoskeleton.md from the template below; every number in it is computed here (data through
cfmest.data). About a minute on a 2-core machine.
"""
from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

from cfmest.data import data_path
from cfmest.method.dynamics import total_wrench
from cfmest.method.estimator import Estimate, Estimator
from cfmest.model.exo import Exoskeleton, load_exo_spec
from cfmest.method.replay import replay
from cfmest.motion.sensors import ImuMount, ImuStateObserver, ObserverConfig, SensorNoise, synthesise
from cfmest.motion.kinematics import FilterSpec
from cfmest.app.metrics import validation_report
from cfmest.model.model import Model
from cfmest.model.human import generic_human, human_reference, model_height, subject_height
from cfmest.motion.retarget import COORDINATE_MAP, opensim_to_human
from cfmest.motion.motion import motion_kinematics
from cfmest.app.pipeline import measured_at_frames

HERE = Path(__file__).parent
GAIT = "opensim-gait2354-subject01"
SIDES = ("left", "right")
COMPS = ("AP", "vertical", "ML")
PELVIS_IMU = ImuMount("pelvis", pin.rpy.rpyToMatrix(0.1, -0.2, 1.5), [-0.17, 0.03, 0.0])
TRUNK_IMU = ImuMount("torso", pin.rpy.rpyToMatrix(0.0, 0.3, -1.5), [-0.10, 0.35, 0.0])


def p(name):
    return data_path(f"{GAIT}/{name}")


def report(model, e, mf, mc):
    return validation_report({s: e.foot(s)[0] for s in SIDES}, {s: e.foot(s)[1] for s in SIDES}, mf, mc,
                             model.total_mass)


def row(label, r, r0=None):
    cells = [label]
    for s in SIDES:
        for c in ("AP", "vertical", "ML"):
            x = r.feet[s].components[c].mae
            cells.append(f"{x:.1f}" + ("" if r0 is None else f" ({x / r0.feet[s].components[c].mae:.2f}×)"))
    cells.append(f"{r.total['vertical'].mae:.1f}")
    cells.append(" / ".join(f"{r.feet[s].cop.mean_mm:.0f}" for s in SIDES))
    return "| " + " | ".join(cells) + " |"


def cutoffs(model, st, seed):
    """The adaptive bandwidths (Hz) of the six momentum components at the end of a trial, as text."""
    log = synthesise(model, st, PELVIS_IMU, SensorNoise(), seed=seed)
    obs = ImuStateObserver(model, PELVIS_IMU, float(np.median(np.diff(log.time))), ObserverConfig(), log.base_position[0])
    for i in range(len(log)):
        obs.update(log.angles[i], log.imu(i), log.velocities[i], log.time[i])
    f = obs.momentum_cutoff
    return f"force {f[0]:.0f} / {f[1]:.0f} / {f[2]:.0f}, moment {f[3]:.0f} / {f[4]:.0f} / {f[5]:.0f}"


HEAD = ("| input | left AP | left vertical | left ML | right AP | right vertical | right ML | total vertical | "
        "CoP left / right (mm) |\n|---|---|---|---|---|---|---|---|---|")


def main():
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    v = {}
    ref = human_reference()
    v["H0"], v["M0"] = f"{ref.height:.4f}", f"{ref.mass:.3f}"
    small = generic_human(1.60, 55.0)
    v["small_mass"], v["small_height"] = f"{small.total_mass:.3f}", f"{model_height(small.source):.4f}"
    v["small_thigh"] = f"{-small.model.jointPlacements[small.model.getJointId('right_knee_Z')].translation[1]:.4f}"

    osim = Model.from_osim(p("subject01_simbody_adjusted.osim"))
    st = motion_kinematics(osim, p("subject01_walk1_RRA_full_Kinematics_q.sto"), FilterSpec(None))
    mf, mc = measured_at_frames(osim, p("subject01_walk1_grf.xml"), st.time)
    est = Estimator(osim)
    e0 = est.estimate(st)
    r0 = report(osim, e0, mf, mc)

    # --- exoskeleton: static identity and device torques on walk1
    spec = load_exo_spec(HERE.parent / "examples" / "exo_example.toml")
    exo = Exoskeleton(osim, spec)
    q = osim.state(osim.cmap.defaults)
    z = np.zeros(osim.nv)
    df = total_wrench(exo.model, q, z, z).force[0] - total_wrench(osim, q, z, z).force[0]
    v["exo_mass"] = f"{spec.total_mass:.3f}"
    v["exo_df"] = f"{df[1]:.6f}"
    v["exo_mg"] = f"{spec.total_mass * 9.80665:.6f}"
    ee = Estimator(exo.model)
    frames = [ee.step(st.q[i], st.v[i], st.a[i], st.c[i], st.time[i]) for i in range(len(st))]
    dev = np.array([exo.joint_torques(st.q[i], st.v[i], st.a[i], frames[i]) for i in range(len(st))])
    comp = np.array([exo.compensation_torques(st.q[i], st.v[i], st.a[i]) for i in range(len(st))])
    v["dev_range"] = ", ".join(f"{n} {dev[:, k].min():.1f} to {dev[:, k].max():.1f} N·m" for k, n in enumerate(exo.joint_names))
    v["comp_range"] = ", ".join(f"{n} {comp[:, k].min():.2f} to {comp[:, k].max():.2f} N·m" for k, n in enumerate(exo.joint_names))
    r_exo = report(exo.model, Estimate.stack(frames), mf, mc)
    v["exo_vertical"] = " / ".join(f"{r_exo.feet[s].components['vertical'].bias:.1f}" for s in SIDES)

    # --- encoders + IMU
    rows = [row("motion capture (RRA, q v a exact)", r0)]
    cases = [
        ("pelvis IMU + encoder angles and velocities, no noise in the signals", PELVIS_IMU, SensorNoise(0, 0, 0, 0, 0), ObserverConfig(), True),
        ("**pelvis IMU + encoder angles and velocities** (default)", PELVIS_IMU, SensorNoise(), ObserverConfig(), True),
        ("the same, fixed 20 Hz momentum bandwidth (`adapt=False`)", PELVIS_IMU, SensorNoise(), ObserverConfig(adapt=False), True),
        ("pelvis IMU + encoder angles only", PELVIS_IMU, SensorNoise(), ObserverConfig(), False),
        ("trunk IMU + encoder angles and velocities", TRUNK_IMU, SensorNoise(), ObserverConfig(), True),
        ("pelvis gyro, no accelerometer (no-slip) + angles and velocities", PELVIS_IMU, SensorNoise(), ObserverConfig("no_slip"), True),
    ]
    imu_reports = {}
    for label, mount, noise, cfg, vel in cases:
        log = synthesise(osim, st, mount, noise, seed=1)
        e, states = replay(est, log, cfg, vel, stream=False)
        r = report(osim, e, mf, mc)
        imu_reports[label] = (r, e, states)
        rows.append(row(label, r, r0))
    v["imu_table"] = HEAD + "\n" + "\n".join(rows)
    _, e_def, s_def = imu_reports[cases[1][0]]
    base = np.array([s.base.translation for s in s_def])
    truth = synthesise(osim, st, PELVIS_IMU, SensorNoise(0, 0, 0, 0, 0)).base_position
    v["height_err"] = f"{1000 * np.mean(np.abs(base[:, 1] - truth[:, 1])):.1f}"
    v["drift"] = f"{np.linalg.norm((base - truth)[-1, [0, 2]]):.2f}"
    v["agree"] = f"{100 * np.mean(e_def.state == e0.state):.1f}"
    v["walk_cutoffs"] = cutoffs(osim, st, seed=1)

    # --- the default case over ten noise realisations (the table above is seed 1)
    ratios = []
    for seed in range(10):
        log = synthesise(osim, st, PELVIS_IMU, SensorNoise(), seed=seed)
        r = report(osim, replay(est, log, ObserverConfig(), True, stream=False)[0], mf, mc)
        ratios.append([r.feet[s].components[c].mae / r0.feet[s].components[c].mae for s in SIDES for c in COMPS])
    ratios = np.array(ratios)
    names = [f"{s} {c}" for s in SIDES for c in COMPS]
    v["seed_table"] = ("| over seeds 0–9 | " + " | ".join(names) + " |\n|---|" + "---|" * len(names) + "\n"
                       + "| mean ratio | " + " | ".join(f"{x:.2f}×" for x in ratios.mean(0)) + " |\n"
                       + "| worst ratio | " + " | ".join(f"{x:.2f}×" for x in ratios.max(0)) + " |")
    worst = ratios.max(1)
    v["seed_over"] = f"{int(np.sum(worst > 1.5))} of 10"
    v["seed_worst"] = f"{worst.max():.2f}"

    # --- the calibration trial: Hamner running (another subject and task), total force vs exact kinematics
    hm = Model.from_osim(data_path("opensim-hamner-subject02-run/subject02_RRA_Adjusted.osim"))
    hs = motion_kinematics(hm, data_path("opensim-hamner-subject02-run/rra_run_1_Kinematics_q.sto"), FilterSpec(None))
    he = Estimator(hm)
    h0 = he.estimate(hs)
    hlog = synthesise(hm, hs, PELVIS_IMU, SensorNoise(), seed=1)
    for key, cfg in (("run_adapt", ObserverConfig()), ("run_fixed", ObserverConfig(adapt=False))):
        d = np.abs(replay(he, hlog, cfg, True, stream=False)[0].total_force - h0.total_force)[100:].mean(0)
        v[key] = " / ".join(f"{x:.1f}" for x in d)
    v["run_cutoffs"] = cutoffs(hm, hs, seed=1)

    # timing of one controller step (observer + estimator), streamed
    log = synthesise(osim, st, PELVIS_IMU, SensorNoise(), seed=1)
    obs = ImuStateObserver(osim, PELVIS_IMU, 0.001, ObserverConfig(), log.base_position[0])
    tt = []
    for i in range(len(log)):
        a = time.perf_counter()
        s = obs.update(log.angles[i], log.imu(i), log.velocities[i], log.time[i])
        b = time.perf_counter()
        est.step(s.q, s.v, s.a, s.c, s.time)
        tt.append((b - a, time.perf_counter() - b))
    tt = 1000 * np.array(tt)
    v["t_obs"], v["t_est"] = f"{tt[:, 0].mean():.2f}", f"{tt[:, 1].mean():.2f}"
    v["t_p99"] = f"{np.percentile(tt.sum(1), 99):.2f}"

    # --- generic model
    height = subject_height(p("subject01_simbody_adjusted.osim"))
    g = generic_human(height, osim.total_mass)
    hm = opensim_to_human(osim, st, g)
    eg = Estimator(g)
    e_g = Estimate.stack([eg.step(hm.q[i], hm.v[i], hm.a[i], None, hm.time[i]) for i in range(len(hm))])
    rg = report(osim, e_g, mf, mc)
    v["subject_height"] = f"{height:.3f}"
    v["subject_mass"] = f"{osim.total_mass:.1f}"
    v["s_factor"] = f"{height / ref.height:.4f}"
    v["offset"] = f"{1000 * hm.base_offset:.1f}"
    v["generic_table"] = HEAD + "\n" + row("subject-specific (gait2354 adjusted)", r0) + "\n" + row(
        "generic human at the subject's height and mass", rg, r0)
    v["generic_agree"] = f"{100 * np.mean(e_g.state == e0.state):.1f}"
    v["coord_table"] = "\n".join(f"| `{h}` | {'−' if s < 0 else ''}`{o}` |" for h, (o, s) in COORDINATE_MAP.items())
    v["seconds"] = f"{time.perf_counter() - t0:.0f}"
    text = TEMPLATE
    for k, val in v.items():
        text = text.replace("{" + k + "}", str(val))
    (HERE / "exoskeleton.md").write_text(text)
    print(f"wrote {HERE / 'exoskeleton.md'} in {v['seconds']} s")


TEMPLATE = """# Exoskeletons, controller inputs and generic models

Generated by `python docs/make_exoskeleton.py` (do not edit by hand; {seconds} s). Data: OpenSim gait2354
subject01 walk1, RRA kinematics (1 kHz, not filtered again), force plates interpolated to the frames ("raw");
errors are mean absolute errors in N per foot and component, as in docs/validation.md.

## 1. Generic human (`cfmest.model.human.generic_human(height, mass, path=None)`)

The example-robot-data human (36 joints, free-flyer root, Y up, z to the right), found through the
installed package's files, written with yourdfpy to a URDF the user can inspect (default in the system's
temporary folder under `cfmest-models/`; meshes referenced by absolute path) and loaded as a `Model`.

**Rule: uniform geometric scaling with a mass factor.** `s = height / H0` on every joint origin, centre of
mass, visual origin and mesh scale, and on the feet (heel, toe, sole polygon); every segment mass × `k = mass
/ M0`; every inertia × `k s²`. Segment proportions and mass fractions are the model's own (ISB / Dumas et al.
2007 adult tables), so they are the same at every size; de Leva 1996 per-segment rules are not applied.
`H0` = {H0} m (vertical extent of the meshes in the neutral pose, foot bottom to head top), `M0` = {M0} kg.

* `generic_human(H0, M0)` is the original model: the same joint placements, inertias, feet and RNEA (tested).
* `generic_human(1.60, 55)`: total mass {small_mass} kg, mesh height {small_height} m, thigh length (hip to
  knee) {small_thigh} m = 0.439 m × 1.60/H0; every length ratio is `s`, mass ratio `k`, inertia ratio `k s²` (tested).

## 2. Exoskeleton spec (`cfmest.model.exo`, `--exo SPEC`)

A TOML file (or a dict) of **links**, each strapped to a body of the human model (`body`, `mass`, `com` in that
body's frame, `inertia` about the com in the body's axes, optional `rpy`), and optional **joints** between two
links (`parent`, `child`, `origin` and `axis` in the parent link's body frame). See `examples/exo_example.toml`
(a 4.6 kg bilateral hip exoskeleton for gait2354) and the docstring of `cfmest.model.exo`.

* `apply_exo(model, spec)` merges the links into their bodies (Pinocchio `appendBodyToJoint`); `apply_exo_to_urdf(text,
  spec)` writes them as fixed-joint child links `exo_<name>` (the URDF parser merges them); both give the same
  model (tested), and applying a spec to a model that already has it adds nothing.
* Static standing, the example device ({exo_mass} kg): total vertical force rises by {exo_df} N = m_exo·g =
  {exo_mg} N; the centre of mass moves to (M c + Σ m_i p_i)/(M + Σ m_i) (tested to 1e-12 on gait2354 and the human).
* Human joint torques are `FrameEstimate.joint_moments` of the merged model. Device joints
  (`Exoskeleton(model, spec)`): `joint_torques(q, v, a, frame)` is the moment about the device axis, through its
  centre, of the wrench the parent side transmits to the child side with the estimated ground loads: what human
  and device together produce about that axis (a controller assisting a fraction α commands α·τ; on a human
  joint axis it equals that joint's torque, tested); `compensation_torques(q, v, a)` the part due to the
  device's own distal links (transparency). On walk1 with the example device: {dev_range}; compensation
  {comp_range}. The device's weight shows in the estimated loads as a mean vertical bias of {exo_vertical} N
  (left / right) against the force plates, which measured the subject without it.

## 3. What a controller has: encoders and one IMU (`cfmest.motion.sensors`)

`ImuStateObserver(model, ImuMount(body, rotation, position), dt, ObserverConfig(...))`, one `update(angles, ImuSample(
orientation, gyro, accel), velocities=None)` per sample, returns the `(q, v, a, c)` that the unchanged
`Estimator.step` takes; `cfmest.method.replay.replay` streams a log. Causal throughout (no look-ahead):

* encoders: angles and velocities as read; joint accelerations from the velocities through a steady-state
  Kalman filter with a white-jerk model (20 Hz); with angles only, rates and accelerations from the same filter
  on the angles (10 Hz);
* base orientation from the IMU's attitude and the encoders (IMU on another body: the joints in between are
  removed), angular velocity from the gyro;
* **the six base accelerations from the centroidal momentum.** What the estimator's loads rest on is the total
  wrench, i.e. the rate of the centroidal momentum `h = A_G(q) v`. The sensors give the momentum itself with no
  differentiation: from the encoder and gyro rates, relative to a reference point whose velocity is known —
  the IMU, whose velocity is the integral of its acceleration `R f + g` (`acceleration="imu"`), or the lowest
  sole point of the lower foot, moving with the ground (`"no_slip"`). One filter differentiates it, and the
  base accelerations are solved so that the model's `A_G a + Ȧ_G v` equals that rate (the joint accelerations
  stay the encoders'). Differentiating the joint rates, the gyro and the accelerometer separately instead (the
  first version, each filter right on its own) gave a wrench whose parts were distorted differently and no
  longer cancelled: measured by swapping one observed signal at a time for the exact one, the joint
  accelerations' distortion was the largest single error, and the inconsistency cost the medio-lateral force
  about as much as all the sensors' noise;
* the bandwidth of that filter, per momentum component, is the **Kalman bandwidth of the component**,
  `f_c = (S / (σ² dt))^(1/6) / 2π`: `σ`, the noise that the sensors' datasheet values (`ObserverConfig.noise`,
  the `SensorNoise` defaults) put on the component through the model; `S`, the component's signal intensity,
  measured causally from its power in the band 8–16 Hz (0.4–0.8 × the 20 Hz prior), averaged over one stride
  (`adapt_time`, 1 s); the bandwidths are updated every 10 ms. No constant is fitted to this trial: each has
  the reason given in `cfmest.motion.sensors.AdaptiveDifferentiator`, and the rule was checked on the Hamner running trial
  (another subject and task, RRA kinematics, the same IMU placement). Walk1 is not strictly held out,
  though: a few variants of the band and of the averaging time were also run on it while the rule was
  developed (worst walk1 ratio 1.47–1.51 across them; the rule kept is the one with the reasons above). On this
  walk the bandwidths end at {walk_cutoffs} Hz (world x, y, z), on the Hamner trial at {run_cutoffs} Hz. On that
  trial the total-force error against its exact kinematics (AP / vertical / ML, N) is {run_adapt} with the
  adaptive bandwidths, {run_fixed} with the fixed 20 Hz one;
* base linear velocity, `velocity="no_slip"` (the contact point moves with the ground, `ground_velocity` for a
  treadmill belt) or `"imu"` (integrated acceleration, leak to the no-slip value). The estimate is Galilean-invariant
  (total wrench, joint torques and the feet's relative speed depend on accelerations and relative velocities only):
  both give identical loads (tested);
* base position (not measured): **the base height puts the lowest sole point of the lower foot on the ground
  plane** (support detection uses foot heights); horizontally, the base velocity is integrated (leg odometry).
  Forces do not depend on it (translation invariance); the CoP in the world does. Subject01 walk1 is a treadmill
  walk (belt ≈ 1.1 m/s): the odometry follows the belt, so the world CoP drifts with it ({drift} m after 1.16 s);
  the CoP relative to the feet is unaffected. Base height error {height_err} mm (mean): the model's sole points
  are markers, about that high above the floor in stance; it costs a little in double support (how the loads
  split depends on where the central axis meets the ground).

Synthesised from the RRA kinematics (`cfmest.motion.sensors.synthesise`) with white noise: encoders 0.1°, encoder
velocities 0.01 rad/s, gyro 0.01 rad/s, accelerometer 0.05 m/s², attitude 0.1° per axis; IMU on the sacrum
(17 cm behind the pelvis origin, axes tilted) or on the trunk (35 cm up the torso). Ratios to the motion-capture
input in brackets:

{imu_table}

* **Must-show 3**: with encoder angles and velocities and a pelvis IMU, the AP, vertical and ML errors stay
  within 1.5× those of the motion-capture input on both feet, and so does the error of the force vector
  (tested). Over ten realisations of the sensor noise (the same `SensorNoise`, seeds 0–9):

{seed_table}

  so the ratios are within 1.5× on average over the noise, but a single realisation can exceed it slightly
  ({seed_over} seeds exceed 1.5× in some component, the worst reaching {seed_worst}×; the test asserts the mean over
  seeds 0–4 and each of them within 1.6×). The ML margin is the smallest: its motion-capture error is only ~4 N, and what is left is mostly
  the sensors' noise carried to the ML force (the lumbar encoder rates through the 33 kg trunk, the gyro through
  the lever arm from the IMU to the centre of mass). Support states agree with the motion-capture run on
  {agree} % of frames.
* Encoder angles alone (no velocities): every rate comes from differentiating 0.1° noise; the gyro and the
  accelerometer go through the same filter as the angles, and the momentum is differentiated at that filter's
  bandwidth (the adaptive rule assumes white rate noise). Give the drives' velocities when there are any.
* A trunk IMU costs more than a pelvis IMU: the base's rates then carry the lumbar encoders' noise too.
* No accelerometer (no-slip): the foot-ground contact of the kinematics is not still enough (on walk1 the
  lowest sole point of the RRA stance foot accelerates by ~2 m/s² on average): an order of magnitude worse.
  Use an accelerometer.
* Cost per sample on this machine (gait2354, streamed): observer {t_obs} ms, estimator step {t_est} ms; 99th
  percentile of both {t_p99} ms. `examples/controller_loop.py` runs the loop and reports the achieved rate.

## 4. Generic vs subject-specific model

Subject01 walk1 mapped onto `generic_human(height, mass)` at the subject's height {subject_height} m (Top.Head
marker above the lowest sole point, default pose) and mass {subject_mass} kg (s = {s_factor}), by
`cfmest.motion.retarget.opensim_to_human`:

* joint angles: each human segment takes the orientation of its OpenSim counterpart relative to the parent
  segment (femur → `*_upperleg`: hip Z, X, Y; tibia → `*_lowerleg`: knee Z; calcn → `*_foot`: ankle Z, X;
  torso → `middle_thorax`: lumbar Z, X and thoracic Y), by a Z-X-Y decomposition with the human's axis signs.
  Exact for hips, knees and lumbar (the same chains); the ankle drops the small twist of gait2354's oblique
  ankle/subtalar axes. Arms, neck, thoracic Z/X stay at zero. As coordinates (tested against the rotation rule):

| human joint | OpenSim coordinate |
|---|---|
{coord_table}

* pelvis: the human's pelvis takes the OpenSim pelvis orientation; its position puts the midpoint of its hip
  centres on OpenSim's, then a constant vertical shift ({offset} mm) makes the median lowest sole point zero
  (the two pelvis frames have different origins). Base velocity and acceleration are those of that point of the
  OpenSim pelvis (Pinocchio, LOCAL); joint rates by the quintic spline of the mapped angles.

{generic_table}

Support states agree on {generic_agree} % of frames. The total vertical error (the kinematics' floor) stays
close; the per-foot vertical error grows mostly in double support, where the distribution between the feet
depends on the segment masses, the sole geometry (the generic feet come from meshes, the subject's from markers)
and the joints the energy weighs. That is the price of a generic model.
"""

if __name__ == "__main__":
    main()
