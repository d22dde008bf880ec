"""A 1 kHz controller loop: read joint encoders and a pelvis IMU, estimate the foot loads, print them.

    python examples/controller_loop.py [--rate 1000] [--seconds 1.0] [--exo examples/exo_example.toml]

The "hardware" is synthetic: subject01 walk1 (OpenSim example data, mapped onto the generic human of the
subject's size) turned into encoder angles/velocities and IMU samples with sensor noise
(cfmest.motion.sensors.synthesise); without the data, a standing sway on the generic human. Each tick reads one
sample, runs ImuStateObserver.update and Estimator.step, and every 50 ms prints the support state and the
vertical load on each foot. At the end it reports the achieved loop rate, the compute time per tick and
its two parts, the observer and the estimator's step (a tick that overruns its period delays the next one:
the loop never skips samples), with the machine's load average (the figures depend on it on a shared
machine; docs/performance.md, "In a control loop").
"""
from __future__ import annotations

import argparse
import gc
import os
import time
import warnings

import numpy as np
import pinocchio as pin

from cfmest.errors import DataNotFoundError
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.motion.sensors import ImuMount, ImuStateObserver, ObserverConfig, SensorNoise, synthesise
from cfmest.model.human import generic_human, subject_height
from cfmest.motion.retarget import HumanMotion, opensim_to_human

GAIT = "opensim-gait2354-subject01"


def synthetic_hardware(seconds: float, rate: float):
    """(model, motion, label): subject01 walk1 on the generic human, or a standing sway."""
    from cfmest.data import data_path

    try:
        from cfmest.motion.kinematics import FilterSpec
        from cfmest.model.model import Model
        from cfmest.motion.motion import motion_kinematics

        osim_path = data_path(f"{GAIT}/subject01_simbody_adjusted.osim")
        osim = Model.from_osim(osim_path)
        st = motion_kinematics(osim, data_path(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"), FilterSpec(None))
        model = generic_human(subject_height(osim_path), osim.total_mass)
        return model, opensim_to_human(osim, st, model), "subject01 walk1 on the generic human"
    except DataNotFoundError:
        model = generic_human(1.75, 70.0)
        n = int(seconds * rate)
        t = np.arange(n) / rate
        q = np.tile(pin.neutral(model.model), (n, 1))
        v, a = np.zeros((n, model.nv)), np.zeros((n, model.nv))
        w = 2 * np.pi * 0.5
        for name, amp in (("right_hip_Z", 0.1), ("left_hip_Z", 0.1), ("middle_lumbar_Z", -0.1)):
            j = model.model.joints[model.model.getJointId(name)]
            q[:, j.idx_q], v[:, j.idx_v], a[:, j.idx_v] = amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)
        q[:, 1] = 1.0
        hm = HumanMotion(t, q, v, a)
        from cfmest.model.human import lowest_sole_heights

        q[:, 1] -= lowest_sole_heights(model, q[:1]).min()
        return model, hm, "standing sway on the generic human (subject01 data not found)"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate (Hz, default 1000)")
    ap.add_argument("--seconds", type=float, default=1.0, help="how long to run (s, default 1)")
    ap.add_argument("--exo", help="exoskeleton spec (TOML) strapped to the generic human's bodies")
    ap.add_argument("--wait", choices=("sleep", "spin"), default="sleep",
                    help="between ticks: sleep (default; frees the core) or spin (busy-wait: keeps the core and its "
                         "caches, as a controller with a core of its own)")
    ap.add_argument("--grid", type=int, default=EstimatorConfig.grid_points,
                    help=f"estimator grid points (default {EstimatorConfig.grid_points})")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    model, motion, label = synthetic_hardware(args.seconds, args.rate)
    if args.exo:
        from cfmest.model.exo import apply_exo

        model = apply_exo(model, args.exo)
    mount = ImuMount("middle_pelvis", pin.rpy.rpyToMatrix(0.0, 0.0, 0.0), [-0.12, 0.0, 0.0])
    hw = synthesise(model, motion, mount, SensorNoise(), seed=0)
    dt = 1.0 / args.rate
    obs = ImuStateObserver(model, mount, dt, ObserverConfig(), hw.base_position[0])
    est = Estimator(model, EstimatorConfig(grid_points=args.grid))
    n = min(len(hw), int(round(args.seconds * args.rate)))
    # start-up, before the loop: the first step loads the compiled kernel (compiles it on first use); the
    # observer has loaded its own kernels when it was made
    est.step(pin.neutral(model.model), np.zeros(model.nv), np.zeros(model.nv))
    gc.collect()
    gc.freeze()  # start-up's objects out of the collector's way: a collection scans only what the loop made
    print(f"{label}: {model.name}, {model.total_mass:.1f} kg, {len(obs.encoder_names)} encoders, IMU on "
          f"{mount.body}; {n} ticks at {args.rate:g} Hz")
    print("   t (s)  state    left Fy (N)  right Fy (N)")
    t_obs, t_step = np.empty(n), np.empty(n)
    t_start = time.perf_counter()
    next_tick = t_start
    every = max(1, int(round(0.05 * args.rate)))
    for i in range(n):
        now = time.perf_counter()
        if args.wait == "sleep" and now < next_tick:
            time.sleep(next_tick - now)
        while time.perf_counter() < next_tick:  # spin (sleep: returns late, if anything)
            pass
        t0 = time.perf_counter()
        angles, vel, imu = hw.angles[i], hw.velocities[i], hw.imu(i)  # "read the hardware"
        s = obs.update(angles, imu, vel, hw.time[i])
        t1 = time.perf_counter()
        fr = est.step(s.q, s.v, s.a, s.c, s.time)
        t2 = time.perf_counter()
        t_obs[i], t_step[i] = t1 - t0, t2 - t1
        if i % every == 0:
            print(f"  {hw.time[i]:6.3f}  {fr.state.label:7s} {fr.force[0][1]:11.1f}  {fr.force[1][1]:11.1f}")
        next_tick += dt
    elapsed = time.perf_counter() - t_start
    ms = 1000 * (t_obs + t_step)
    print(f"achieved loop rate {n / elapsed:.0f} Hz (target {args.rate:g} Hz); compute per tick mean {ms.mean():.3f} ms, "
          f"99th percentile {np.percentile(ms, 99):.3f} ms, max {ms.max():.2f} ms; "
          f"{int(np.sum(ms > 1000 * dt))} of {n} ticks over the {1000 * dt:.2f} ms period")
    for name, part in (("observer", t_obs), ("step", t_step)):
        part = 1000 * part
        print(f"  {name:8s} mean {part.mean():.3f} ms, median {np.median(part):.3f} ms, "
              f"99th percentile {np.percentile(part, 99):.3f} ms")
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
