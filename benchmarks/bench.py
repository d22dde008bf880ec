"""Performance benchmark of cfmest (a script, not a test): docs/performance.md.

Measures, on the converted OpenSim gait2354 subject01 model (RRA walking trial)
and on the example-robot-data human (a synthetic standing/stepping motion):

* streaming ``Estimator.step``: median and p99 per frame, over all frames and
  separately over double- and single-support frames, next to one ``pin.rnea``
  on the same model in the same loop (the ratio step/rnea);
* batch ``Estimator.estimate``: frames per second;
* the naive double-support search at equal grid resolution (for every
  candidate ``a`` of the grid and of the refinement rounds, two RNEA with the
  candidate foot loads applied as external forces, k = 0 and k = 1, then the
  closed-form minimum over ``k``) and the speed-up over it;
* calibration on the full 50 × 50 factor grid (``cfmest.method.calibrate.calibrate``);
* streaming memory: RSS before and after ``--rss-steps`` step calls;
* a consistency check: ``estimate`` equals ``step`` frame by frame.

Usage::

    python benchmarks/bench.py                      # writes benchmarks/results.json
    python benchmarks/bench.py --out /tmp/r.json --rss-steps 1000000 --skip-calibration

Timings are wall-clock (``time.perf_counter_ns``); each figure is over all
measured calls (no best-of), after one warm-up pass.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the NumPy DDCS of the naive search

import cfmest  # noqa: E402
from cfmest import Estimator, EstimatorConfig, FilterSpec, Model, MotionState, Support, motion_kinematics  # noqa: E402
from cfmest.method import energy, solve  # noqa: E402
from reference.ddcs import boundary_candidates, ddcs  # noqa: E402

DATA = Path("/work/shared/data/opensim-gait2354-subject01")
OSIM = "subject01_simbody_adjusted.osim"
RRA = "subject01_walk1_RRA_full_Kinematics_q.sto"
GRF = "subject01_walk1_grf.xml"

_ns = time.perf_counter_ns


def _cross(a, b):
    """3-vector cross product (``np.cross`` costs ~25 µs of argument handling per call)."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def _data(name: str) -> Path:
    p = DATA / name
    if p.is_file():
        return p
    from cfmest.data import data_path

    return data_path(f"opensim-gait2354-subject01/{name}")


def rss_kib() -> int:
    """Resident set size of this process (KiB), from /proc/self/status (ru_maxrss elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def stats_us(ns) -> dict:
    a = np.asarray(ns, float) / 1e3
    if not a.size:
        return {"n": 0}
    return {"n": int(a.size), "median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
            "mean_us": float(a.mean())}


# ---------------------------------------------------------------------------- motions
def gait_motion():
    model = Model.from_osim(_data(OSIM))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        state = motion_kinematics(model, _data(RRA), FilterSpec(None))
    return model, state


def human_motion(n: int = 1200, rate: float = 200.0):
    """The example-robot-data human standing with both feet on the ground (base shifted so the
    lowest sole point is at y = 0), small sinusoidal motion of every joint, and alternate
    leg lifts (hip and knee flexion pulses) so that single and double support both occur.
    ``v``, ``a`` are the exact derivatives; the base is at rest."""
    model = Model.human()
    M, d = model.model, model.data
    q0 = pin.neutral(M)
    pin.framesForwardKinematics(M, d, q0)
    lowest = min(d.oMf[f.frame_id].act(p)[1] for f in model.feet.values() for p in f.geometry.sole)
    q0[1] -= lowest
    t = np.arange(n) / rate
    rng = np.random.default_rng(7)
    nj = M.nv - 6
    amp = rng.uniform(0.01, 0.05, nj)
    w = 2 * np.pi * rng.uniform(0.4, 1.2, nj)
    ph = rng.uniform(0, 2 * np.pi, nj)
    Q = np.tile(q0, (n, 1))
    V = np.zeros((n, M.nv))
    A = np.zeros((n, M.nv))
    arg = w * t[:, None] + ph
    Q[:, 7:] += amp * np.sin(arg)
    V[:, 6:] = amp * w * np.cos(arg)
    A[:, 6:] = -amp * w * w * np.sin(arg)
    # leg lifts: raised-cosine pulses of hip and knee flexion, left and right in turn (1.5 s cycle)
    period, lift = 1.5, 0.5
    for side, shift in (("left", 0.0), ("right", period / 2)):
        for joint, size in ((f"{side}_hip_Z", -0.5), (f"{side}_knee_Z", 1.0)):
            if not M.existJointName(joint):
                continue
            jq = M.joints[M.getJointId(joint)].idx_q
            jv = M.joints[M.getJointId(joint)].idx_v
            tau = (t - shift) % period
            on = tau < lift
            om = 2 * np.pi / lift
            Q[:, jq] += np.where(on, size * 0.5 * (1 - np.cos(om * tau)), 0.0)
            V[:, jv] += np.where(on, size * 0.5 * om * np.sin(om * tau), 0.0)
            A[:, jv] += np.where(on, size * 0.5 * om * om * np.cos(om * tau), 0.0)
    return model, MotionState(t, None, None, None, Q, V, A)


# ---------------------------------------------------------------------------- naive search
class Naive:
    """The double-support search done directly with a physics engine: for every candidate ``a``
    (the estimator's grid, boundary points and refinement rounds), the DDCS forces at k = 0 and
    k = 1 applied through RNEA's external forces, the energy coordinates' torques from both, and
    the closed-form minimum of the quadratic ``E(k)``. Same grid, same rounds as the estimator."""

    def __init__(self, est: Estimator):
        self.est, self.m = est, est.model
        M = self.m.model
        self.fext = pin.StdVec_Force()
        for _ in range(M.njoints):
            self.fext.append(pin.Force.Zero())
        self.jid = [self.m.feet[s].joint_id for s in ("left", "right")]

    def torques(self, q, v, a, loads):
        """Energy-coordinate torques with point forces ``loads = [(force, point)] * 2`` applied."""
        M, d = self.m.model, self.m.data
        for jid, (f, p) in zip(self.jid, loads):
            self.fext[jid] = d.oMi[jid].actInv(pin.Force(f, _cross(p, f)))
        tau = pin.rnea(M, d, q, v, a, self.fext)
        return self.G @ tau

    def energies(self, q, v, a, c, cand):
        """``E*`` of every candidate (two RNEA each; inf where the DDCS is infeasible)."""
        w = self.est.settings.weights
        E = np.full(len(cand.a), np.inf)
        M, N = cand.M, cand.N
        for i in range(len(cand.a)):
            t0 = self.torques(q, v, a, [(cand.c_left[i], M[i]), (cand.c_right[i], N[i])])
            t1 = self.torques(q, v, a, [(cand.c_left[i] + cand.d[i], M[i]), (cand.c_right[i] - cand.d[i], N[i])])
            dlt = t1 - t0
            e0, e1, e2 = (w * dlt * dlt).sum(), 2 * (w * dlt * t0).sum(), (w * t0 * t0).sum()
            k = 0.5 if e0 <= 1e-12 * max(abs(e2), 1.0) else -e1 / (2 * e0)
            if cand.feasible[i]:
                E[i] = e0 * k * k + e1 * k + e2
        return E

    def solve(self, q, v, a, c):
        """``(a, E, rnea_calls, of_which_feasible)`` of one double-support frame."""
        est, cfg = self.est, self.est.config
        s = est.settings
        x = est.frame_inputs(q[None], v[None], a[None], None if c is None else c[None])
        K = s.local.shape[1] - 2
        g = solve.frame_geometry(x, 0, s, solve.ground_of(s), np.empty((2, K)), np.empty((2, K)))
        f, (A, B, oL), (C, D, oR) = g.f, g.left, g.right
        pin.forwardKinematics(self.m.model, self.m.data, q)
        # energy rows of Φ'ᵀ at this frame (coordinate map slopes; identity rows for free-flyer models)
        self.G = est.selection(x.slopes)[0]
        nsel = len(s.weights)
        rows = energy.EnergyRows(np.empty((nsel, 6)), np.empty((nsel, 6)), np.empty(nsel))
        energy.energy_rows(x.slopes[0], x.tau0[0], x.jacobian[0], solve.selection_of(s), rows)
        # the axis the kernel searches on (moved into the soles' quadrilateral when nothing is feasible)
        table = energy.ddcs_table(f, g.axis, energy.Feet(A, B, C, D, oL, oR), rows, solve.search_of(s),
                                  solve.ground_of(s), energy.new_table(len(s.unit_grid), nsel))
        p_axis, T = table.dd.p, g.axis.T
        f, p_axis, T, A, B, C, D = (np.array(z) for z in (f, p_axis, T, A, B, C, D))
        L = float(np.linalg.norm(np.subtract(B, A)))
        grid = np.concatenate([s.unit_grid * L, boundary_candidates(f, p_axis, A, B, C, D)])
        cand = ddcs(grid, f, p_axis, T, A, B, C, D)
        calls, feasible = 2 * len(grid), 2 * int(cand.feasible.sum())
        E = self.energies(q, v, a, c, cand)
        i = int(np.argmin(E))
        best_a, best_E = grid[i], E[i]
        da = L / (cfg.grid_points - 1)
        for _ in range(cfg.refine_rounds if cfg.refine else 0):
            fine = np.clip(best_a + s.unit_refine * da, 0.0, L)
            fine = fine[fine != best_a]
            cf = ddcs(fine, f, p_axis, T, A, B, C, D)
            calls, feasible = calls + 2 * len(fine), feasible + 2 * int(cf.feasible.sum())
            Ef = self.energies(q, v, a, c, cf)
            j = int(np.argmin(Ef))
            if Ef[j] < best_E:
                best_a, best_E = fine[j], Ef[j]
            da *= 2.0 / (cfg.refine_points - 1)
        return best_a, best_E, calls, feasible


# ---------------------------------------------------------------------------- measurements
def bench_model(name, model, state, args):
    est = Estimator(model)
    n = len(state.time)
    c_all = getattr(state, "c", None)
    frames = [(state.q[i], state.v[i], state.a[i], None if c_all is None else c_all[i]) for i in range(n)]
    M, d = model.model, model.data
    ref = est.estimate(state)
    states = ref.state
    out = {"frames": n, "states": {Support(s).label: int((states == s).sum()) for s in np.unique(states)}}

    # consistency: estimate == step, frame by frame
    worst = 0.0
    for i, (q, v, a, c) in enumerate(frames):
        e = est.step(q, v, a, c, state.time[i])
        for name_, x in (("force", e.force), ("cop", e.cop), ("free_moment", e.free_moment), ("residual", e.residual)):
            y = getattr(ref, name_)[i]
            ok = np.isfinite(x)
            worst = max(worst, float(np.abs(x[ok] - y[ok]).max(initial=0.0)))
            assert np.array_equal(ok, np.isfinite(y)), (name_, i)
        assert int(e.state) == int(states[i])
    out["step_vs_estimate_max_abs_diff"] = worst

    # streaming step, with one rnea per frame in the same loop
    step_ns, rnea_ns = [], []
    for rep in range(args.passes + 1):
        for q, v, a, c in frames:
            t0 = _ns()
            est.step(q, v, a, c)
            t1 = _ns()
            pin.rnea(M, d, q, v, a)
            t2 = _ns()
            if rep:
                step_ns.append(t1 - t0)
                rnea_ns.append(t2 - t1)
    step_ns, rnea_ns = np.array(step_ns), np.array(rnea_ns)
    mask = np.tile(states, args.passes)
    ds = mask == Support.DOUBLE
    ss = (mask == Support.LEFT) | (mask == Support.RIGHT)
    out["step"] = {"all": stats_us(step_ns), "double": stats_us(step_ns[ds]), "single": stats_us(step_ns[ss]),
                   "other": stats_us(step_ns[~ds & ~ss])}
    out["rnea"] = stats_us(rnea_ns)
    out["step_over_rnea"] = {k: out["step"][k]["median_us"] / out["rnea"]["median_us"]
                             for k in ("all", "double", "single") if out["step"][k]["n"]}
    # rnea alone (no estimator work between the calls), for reference
    alone = []
    for q, v, a, _ in frames:
        t0 = _ns()
        pin.rnea(M, d, q, v, a)
        alone.append(_ns() - t0)
    out["rnea_alone"] = stats_us(alone)

    # batch
    times = []
    for _ in range(args.batch_repeats):
        t0 = time.perf_counter()
        est.estimate(state)
        times.append(time.perf_counter() - t0)
    out["batch"] = {"seconds_median": float(np.median(times)), "frames_per_s": n / float(np.median(times)),
                    "repeats": args.batch_repeats}

    # naive double-support search at equal grid resolution
    ds_frames = np.flatnonzero(states == Support.DOUBLE)
    if len(ds_frames):
        naive = Naive(est)
        pick = ds_frames[np.linspace(0, len(ds_frames) - 1, min(args.naive_frames, len(ds_frames))).astype(int)]
        nv_ns, calls, feas, da_max = [], [], [], 0.0
        for i in pick:
            q, v, a, c = frames[i]
            t0 = _ns()
            a_n, E_n, k, kf = naive.solve(q, v, a, c)
            nv_ns.append(_ns() - t0)
            calls.append(k)
            feas.append(kf)
            da_max = max(da_max, abs(a_n - ref.a[i]))
        ours = out["step"]["double"]["median_us"]
        ours_batch = out["batch"]["seconds_median"] / n * 1e6  # all frames; DS-only below
        t0 = time.perf_counter()
        sub = MotionState(state.time[ds_frames], None if c_all is None else c_all[ds_frames], None, None,
                          state.q[ds_frames], state.v[ds_frames], state.a[ds_frames])
        est.estimate(sub)
        ours_batch_ds = (time.perf_counter() - t0) / len(ds_frames) * 1e6
        out["naive"] = {"frames": len(pick), "per_double_frame": stats_us(nv_ns), "rnea_calls_median": float(np.median(calls)),
                        "rnea_calls_on_feasible_candidates_median": float(np.median(feas)),
                        "max_abs_diff_a_m": da_max,
                        "speedup_vs_step_double": float(np.median(nv_ns) / 1e3 / ours),
                        "batch_us_per_double_frame": ours_batch_ds,
                        "speedup_vs_batch_double": float(np.median(nv_ns) / 1e3 / ours_batch_ds),
                        "batch_us_per_frame_all": ours_batch}

    # streaming memory
    if args.rss_steps:
        before = rss_kib()
        k = 0
        while k < args.rss_steps:
            for q, v, a, c in frames:
                est.step(q, v, a, c)
                k += 1
                if k >= args.rss_steps:
                    break
        out["memory"] = {"steps": args.rss_steps, "rss_before_kib": before, "rss_after_kib": rss_kib(),
                         "growth_kib": rss_kib() - before}
    return out


def bench_calibration(model, state):
    from cfmest.method.calibrate import calibrate
    from cfmest.app.pipeline import measured_at_frames

    mf, _ = measured_at_frames(model, _data(GRF), state.time)
    est = Estimator(model, EstimatorConfig(mode="paper", refine=False, joint_moments=False))
    t0 = time.perf_counter()
    cal = calibrate(est, state, mf)
    return {"seconds": time.perf_counter() - t0, "weight_sets": int(cal.rmse.size), "frames": cal.frames,
            "best": list(cal.best)}


def machine():
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"nproc": os.cpu_count(), "cpu": cpu or platform.processor(), "python": platform.python_version(),
            "numpy": np.__version__, "pinocchio": pin.__version__, "numba": numba.__version__,
            "cfmest": getattr(cfmest, "__version__", ""), "loadavg_at_start": load,
            }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).with_name("results.json")), help="JSON output path")
    ap.add_argument("--passes", type=int, default=3, help="measured passes over each motion for step timing")
    ap.add_argument("--batch-repeats", type=int, default=5)
    ap.add_argument("--naive-frames", type=int, default=10, help="double-support frames timed with the naive search")
    ap.add_argument("--rss-steps", type=int, default=100_000, help="step calls for the memory check (0: skip; the "
                    "issue's figure is 1000000)")
    ap.add_argument("--skip-calibration", action="store_true")
    ap.add_argument("--models", default="gait,human", help="comma-separated: gait, human")
    args = ap.parse_args(argv)

    res = {"machine": machine(), "command": " ".join([Path(sys.executable).name, *sys.argv]), "models": {}}
    wanted = args.models.split(",")
    for name in ("gait", "human"):
        if name not in wanted:
            continue
        model, state = gait_motion() if name == "gait" else human_motion()
        print(f"== {name}: {model!r}, {len(state.time)} frames", flush=True)
        r = bench_model(name, model, state, args)
        res["models"][name] = r
        st, rn = r["step"], r["rnea"]
        print(f"   states {r['states']}")
        for k in ("all", "double", "single"):
            if st[k]["n"]:
                print(f"   step {k:6s}: median {st[k]['median_us']:8.1f} us  p99 {st[k]['p99_us']:8.1f} us  "
                      f"({st[k]['median_us'] / rn['median_us']:.1f}x rnea)")
        print(f"   rnea in the loop: median {rn['median_us']:.2f} us (alone {r['rnea_alone']['median_us']:.2f} us)")
        print(f"   batch: {r['batch']['frames_per_s']:.0f} frames/s")
        if "naive" in r:
            nv = r["naive"]
            print(f"   naive DS search: {nv['per_double_frame']['median_us'] / 1e3:.2f} ms/frame "
                  f"({nv['rnea_calls_median']:.0f} RNEA), speed-up {nv['speedup_vs_step_double']:.0f}x (step), "
                  f"{nv['speedup_vs_batch_double']:.0f}x (batch); same a within {nv['max_abs_diff_a_m']:.1e} m")
        if "memory" in r:
            mm = r["memory"]
            print(f"   RSS {mm['rss_before_kib']} -> {mm['rss_after_kib']} KiB over {mm['steps']} steps")
        print(f"   estimate vs step: max |diff| {r['step_vs_estimate_max_abs_diff']:.1e}")
        if name == "gait" and not args.skip_calibration:
            res["calibration"] = c = bench_calibration(model, state)
            print(f"   calibration ({c['weight_sets']} weight sets, {c['frames']} frames): {c['seconds']:.1f} s")
    if hasattr(os, "getloadavg"):  # other jobs on the machine inflate every figure: say so
        res["machine"]["loadavg_at_end"] = os.getloadavg()
        print(f"load average at start {res['machine']['loadavg_at_start'][0]:.2f}, at end {os.getloadavg()[0]:.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
