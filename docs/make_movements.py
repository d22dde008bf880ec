"""Regenerate docs/movements.md: ``python docs/make_movements.py`` (issue 21, Must show 1, 2, 4, 5).

Every shared trial with force plates (walking, running, the OpenCap subject4 tasks), both modes, the
CLI's default filter choice (cfmest.motion.smoothness: already smooth files are not filtered again,
others OpenSim's 6 Hz). Scored frames: the plates' total vertical force within 20 % of body weight of
the total the kinematics imply (nothing but the feet carries load: the box and chair frames of the
OpenCap tasks are left out). Per foot and component: RMSE in N/kg and rRMSE (RMSE / mean of the two
signals' ranges, METHOD.md); the floor is the same on the sum of the feet (the kinematics' own total
against the plates' total). Double-support CoP: mean horizontal distance (mm) over the scored frames
where both feet carry > 50 N on the plates and in the estimate. Support agreement: on the scored
frames, (both feet > 50 N on the plates) ⇔ (state double). ``load_on_foot_in_air``: % of all frames;
"box/chair flagged": of the frames where the plates carry less than the kinematics by > 20 % of body
weight, the % with any plausibility flag. Measured plates are linearly interpolated to the frames
("raw"). ``--out FILE`` writes elsewhere (e.g. a "before" copy).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from cfmest.app.metrics import component_errors
from cfmest.app.pipeline import DEFAULT_FILTER, measured_at_frames
from cfmest.data import data_path
from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.method.support import Support
from cfmest.model.model import Model
from cfmest.motion.kinematics import FilterSpec
from cfmest.motion.motion import motion_kinematics
from cfmest.motion.smoothness import assess
from cfmest.osim.loads import read_grf_plates
from cfmest.osim.storage import read_storage

HERE = Path(__file__).parent
G2354, TENDOF, HAMNER, OC = ("opensim-gait2354-subject01", "opensim-gait10dof18musc-subject01",
                             "opensim-hamner-subject02-run", "opencap-subject4-tasks")
#: (label, folder, model, motion, loads: an ExternalLoads file, or a GRF .mot with plate → foot)
TRIALS = [("walk1 RRA full (gait2354)", G2354, "subject01_simbody_adjusted.osim", "subject01_walk1_RRA_full_Kinematics_q.sto",
           "subject01_walk1_grf.xml"),
          ("walk1 RRA 0.75–1.25 s", G2354, "subject01_simbody_adjusted.osim", "subject01_walk1_RRA_Kinematics_q.sto",
           "subject01_walk1_grf.xml"),
          ("walk1 IK (gait2354)", G2354, "subject01_simbody.osim", "subject01_walk1_ik.mot", "subject01_walk1_grf.xml"),
          ("walk IK (gait10dof18musc)", TENDOF, "subject01.osim", "subject01_walk_IK.mot", "subject01_walk_grf.xml"),
          ("run RRA (Hamner)", HAMNER, "subject02_RRA_Adjusted.osim", "rra_run_1_Kinematics_q.sto", "External_Loads.xml"),
          ("run IK (Hamner)", HAMNER, "subject02_scaled.osim", "subject02_running_ik.mot", "External_Loads.xml")]
TRIALS += [(f"{name} (OpenCap s4)", OC, "model.osim", f"{name}_ik.mot", f"{name}_grf.mot")
           for name in ("DJ2", "DJAsym1", "STSAsym1", "STSweakLegs1", "walkingTS1")]
#: OpenCap subject4: plate 1 under the right foot, plate 2 the left (SOURCES.md)
PLATES = {"left": "ground_force_2_", "right": "ground_force_1_"}
SIDES = ("left", "right")
COMPONENTS = (("AP", 0), ("vertical", 1), ("ML", 2))
MODES = ("paper", "contact")


def measured(model, folder, loads, times):
    path = data_path(f"{folder}/{loads}")
    if loads.endswith(".xml"):
        return measured_at_frames(model, path, times)
    plates = read_grf_plates(path)
    mf, mc = {}, {}
    for side, prefix in PLATES.items():
        w = plates[prefix.rstrip("_")]
        mf[side] = np.stack([np.interp(times, w.time, w.force[:, k]) for k in range(3)], 1)
        mc[side] = np.stack([np.interp(times, w.time, w.point[:, k]) for k in range(3)], 1)
        mc[side][mf[side][:, 1] <= 1.0] = np.nan
    return mf, mc


def trial_rows(label, folder, model_name, motion, loads):
    model = Model.from_osim(data_path(f"{folder}/{model_name}"))
    mpath = data_path(f"{folder}/{motion}")
    smooth = assess(read_storage(mpath), mpath).smooth
    st = motion_kinematics(model, mpath, FilterSpec(None) if smooth else DEFAULT_FILTER)
    mf, mc = measured(model, folder, loads, st.time)
    mass = model.total_mass
    bw = mass * 9.80665
    out = {}
    for mode in MODES:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            e = Estimator(model, EstimatorConfig(mode=mode, joint_moments=False)).estimate(st)
        notes = sorted({str(w.message)[:160] for w in caught if "mode 'contact'" in str(w.message)})
        tot_m = mf["left"] + mf["right"]
        tot_e = e.force[:, 0] + e.force[:, 1]
        scored = np.isfinite(tot_m[:, 1]) & (np.abs(tot_m[:, 1] - e.total_force[:, 1]) <= 0.2 * bw)
        row = {"frames": len(e), "scored": int(scored.sum())}
        for comp, k in COMPONENTS:
            for side, i in zip(SIDES, (0, 1)):
                c = component_errors(np.where(scored, e.force[:, i, k], np.nan), mf[side][:, k], mass)
                row[f"{side} {comp}"] = (c.rrmse, c.rmse / mass)
            c = component_errors(np.where(scored, tot_e[:, k], np.nan), tot_m[:, k], mass)
            row[f"floor {comp}"] = (c.rrmse, c.rmse / mass)
        both_m = (mf["left"][:, 1] > 50) & (mf["right"][:, 1] > 50)
        ds = e.state == int(Support.DOUBLE)
        row["support agreement"] = float(100 * (both_m == ds)[scored].mean()) if scored.any() else np.nan
        cop = []
        for i, side in enumerate(SIDES):
            ok = scored & both_m & (e.force[:, 0, 1] > 50) & (e.force[:, 1, 1] > 50) & np.isfinite(mc[side][:, 0])
            if ok.any():
                cop.append(1000 * np.linalg.norm((e.cop[ok, i] - mc[side][ok])[:, [0, 2]], axis=1))
        row["DS CoP"] = float(np.concatenate(cop).mean()) if cop else np.nan
        fl = e.flags
        air = fl.masks["load_on_foot_in_air"]
        row["air"] = float(100 * air[scored].mean()) if scored.any() else np.nan
        row["air frames"] = [float(x) for x in e.time[scored & air]]
        other = np.isfinite(tot_m[:, 1]) & (tot_m[:, 1] < e.total_force[:, 1] - 0.2 * bw)
        row["box/chair"] = (int(other.sum()), float(100 * fl.any()[other].mean()) if other.any() else np.nan)
        row["notes"] = notes
        out[mode] = row
    return out


def fmt(x, digits=1):
    return "—" if not np.isfinite(x) else f"{x:.{digits}f}"


def table(results):
    lines = ["| trial | mode | scored / frames | AP L / R | vertical L / R | ML L / R | floor AP / vert / ML | "
             "DS CoP (mm) | support agree (%) | foot-in-air flags (%) | box/chair frames flagged |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, res in results.items():
        for mode in MODES:
            r = res[mode]

            def pair(comp, r=r):
                return " / ".join(f"{fmt(r[f'{s} {comp}'][0])} ({fmt(r[f'{s} {comp}'][1], 2)})" for s in SIDES)

            floor = " / ".join(f"{fmt(r[f'floor {c}'][0])} ({fmt(r[f'floor {c}'][1], 2)})" for c, _ in COMPONENTS)
            n, pct = r["box/chair"]
            lines.append(f"| {label if mode == 'paper' else ''} | {mode} | {r['scored']} / {r['frames']} | {pair('AP')} | "
                         f"{pair('vertical')} | {pair('ML')} | {floor} | {fmt(r['DS CoP'], 0)} | "
                         f"{fmt(r['support agreement'])} | {fmt(r['air'], 2)} | {n}: {fmt(pct, 0)} % |")
    return "\n".join(lines)


def targets(results):
    lines = ["| trial | vertical ≤ max(10, 1.25 floor) | AP ≤ 12 | ML ≤ 15 | DS CoP ≤ 30 mm | ≤ 1.05 × paper | "
             "support ≥ 95 % | in-air flags ≤ 0.5 % |", "|---|---|---|---|---|---|---|---|"]

    def ok(b):
        return "yes" if b else "**no**"

    for label, res in results.items():
        r, p = res["contact"], res["paper"]
        vmax = max(r[f"{s} vertical"][0] for s in SIDES)
        vlim = max(10.0, 1.25 * r["floor vertical"][0])
        ap = max(r[f"{s} AP"][0] for s in SIDES)
        ml = max(r[f"{s} ML"][0] for s in SIDES)
        worse = [f"{s} {c}" for s in SIDES for c, _ in COMPONENTS if r[f"{s} {c}"][0] > 1.05 * p[f"{s} {c}"][0]]
        lines.append(f"| {label} | {ok(vmax <= vlim)} ({fmt(vmax)} vs {fmt(vlim)}) | {ok(ap <= 12)} ({fmt(ap)}) | "
                     f"{ok(ml <= 15)} ({fmt(ml)}) | {ok(not r['DS CoP'] > 30)} ({fmt(r['DS CoP'], 0)}) | "
                     f"{ok(not worse)}{' (' + ', '.join(worse) + ')' if worse else ''} | "
                     f"{ok(r['support agreement'] >= 95)} ({fmt(r['support agreement'])}) | {ok(r['air'] <= 0.5)} |")
    return "\n".join(lines)


def before_after(before, results):
    """Mode "contact" (the default) before issue 21's changes (``docs/figures/movements_before.json``, made by this
    script on the code before them) and now; the paper's mode beside it (unchanged)."""
    lines = ["| trial | vertical L / R | AP L / R | ML L / R | DS CoP (mm) | support agree (%) | paper's mode: vertical L / R |",
             "|---|---|---|---|---|---|---|"]

    def lr(r, comp):
        return " / ".join(fmt(r[f"{s} {comp}"][0]) for s in SIDES)

    for label, res in results.items():
        if label not in before:
            continue
        b, a, p = before[label]["contact"], res["contact"], res["paper"]
        cells = [f"{lr(b, c)} → **{lr(a, c)}**" for c in ("vertical", "AP", "ML")]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {fmt(b['DS CoP'], 0)} → **{fmt(a['DS CoP'], 0)}** | "
                     f"{fmt(b['support agreement'])} → **{fmt(a['support agreement'])}** | {lr(p, 'vertical')} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(HERE / "movements.md"))
    ap.add_argument("--json", default=None, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    results = {}
    for trial in TRIALS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            results[trial[0]] = trial_rows(*trial)
        print(f"{trial[0]}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    text = ["# Every movement: walking, running, landings, sit-to-stand", "",
            "Generated by `python docs/make_movements.py` (do not edit by hand); conventions in its docstring. "
            "Cells: rRMSE % (RMSE N/kg), left / right. Both modes with their defaults (`EstimatorConfig(mode=...)`, "
            "continuity \"phase\" in mode \"contact\"). Scored frames: the plates' total vertical force within 20 % of "
            "body weight of the kinematics' total.", "", table(results), "",
            "## Targets (mode \"contact\")", "", targets(results), ""]
    before_file = HERE / "figures" / "movements_before.json"
    if before_file.exists():
        text += ["## Before and after issue 21 (mode \"contact\", rRMSE %)", "",
                 "Before: the same script on the code before issue 21's changes (its figures kept in "
                 "docs/figures/movements_before.json); then before → **now**. The paper's mode is unchanged (its "
                 "figures in the first table are the same before and after).", "",
                 before_after(json.loads(before_file.read_text()), results), ""]
    notes = [(label, res["contact"]["notes"]) for label, res in results.items() if res["contact"]["notes"]]
    if notes:
        text += ["## Warnings of mode \"contact\"", ""]
        text += [f"- {label}: " + "; ".join(n) for label, n in notes]
        text += [""]
    text.append(f"_Generated in {time.perf_counter() - t0:.0f} s._")
    Path(args.out).write_text("\n".join(text) + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
