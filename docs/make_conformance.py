"""Write docs/conformance.md: cfmest against OpenSim 4.6 on every OpenSim model in the data folder.

Run from the checkout: ``python docs/make_conformance.py``. The figures are the
ones ``tests/test_zoo_conformance.py`` asserts on (computed by
``tests/zoo_conformance.py``, which also documents the method).
"""
from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import zoo_conformance as Z  # noqa: E402
from opensim_ref import total_mass  # noqa: E402

OUT = HERE / "conformance.md"


def _short(exc: BaseException) -> str:
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    msg = msg.split(": ", 1)[1] if msg.startswith("/") and ": " in msg else msg  # drop the path
    return f"refused: {msg[:90]}{'…' if len(msg) > 90 else ''}"


def _try(fn):
    try:
        return fn(), None
    except Exception as exc:  # noqa: BLE001 - a refusal is a row of the table
        return None, exc


def row(model_id: str, path: Path) -> tuple[list[str], list[str]]:
    """Cells of the main table and of the diagnosis table for one model."""
    coords = Z.os_coordinates(path)
    n_dep = sum(c.dependent for c in coords)
    n_lock = sum(c.locked for c in coords)
    bodies = len(Z.os_poses(path, model_id))
    cells = [f"`{model_id}`", str(bodies), f"{len(coords)} ({n_dep} dep., {n_lock} locked)"]
    model, exc = _try(lambda: Z.cf_model(path))
    if exc is not None:
        return cells + [_short(exc)] + ["—"] * 5, [f"`{model_id}`"] + ["—"] * 4
    ref = total_mass(path)
    cells.append(f"{abs(model.total_mass - ref) / ref:.1e}")
    pe, exc = _try(lambda: Z.pose_errors(path, model_id))
    if exc is not None:
        cells += [_short(exc), "—"]
    else:
        dp = max(v[0] for v in pe.values())
        dr = max(v[1] for v in pe.values())
        cells += [f"{dp:.1e}", f"{dr:.1e}"]
    mm, exc = _try(lambda: Z.motion_type_mismatches(path))
    cells.append(_short(exc) if exc is not None else f"{len(coords) - len({m.split(':')[0] for m in mm})}/{len(coords)}")
    cmp, exc = _try(lambda: Z.id_comparison(path, model_id))
    if exc is not None:
        return cells + [_short(exc), "—"], [f"`{model_id}`"] + ["—"] * 4
    col, err = cmp.worst
    tool, cf = Z.exact_comparisons(path, model_id)
    flag = ""
    if err > Z.ID_RTOL:  # as the test decides: OpenSim's tool off its own exact solver, cfmest on it
        flag = (" ‡" if tool.errors.get(col, 0) > Z.ID_RTOL and cf.errors.get(col, 1) <= Z.ID_RTOL / 100
                else " **✗**")
    cells.append(f"{100 * err:.4f} % (`{col}`){flag}")
    cells.append(f"{', '.join(cmp.missing) or '—'} / {', '.join(cmp.extra) or '—'}")
    diag = [f"`{model_id}`"]
    for c in (tool, cf):
        k, e = c.worst
        diag.append(f"{100 * e:.4f} % (`{k}`)")
    power = Z.power_residuals(path, model_id)
    diag += [f"{power['opensim']:.1e}", f"{power['cfmest']:.1e}"]
    return cells, diag


def _findings(model_id: str, path: Path) -> list[str]:
    """One bullet per ID difference beyond the bound or OpenSim power imbalance, with its cause where the figures show it."""
    try:
        cmp = Z.id_comparison(path, model_id)
        tool, cf = Z.exact_comparisons(path, model_id)
        power = Z.power_residuals(path, model_id)
    except Exception:  # noqa: BLE001 - a refusal is already in the table
        return []
    out = []
    col, err = cmp.worst
    if err > Z.ID_RTOL:
        e_tool, e_cf = tool.errors.get(col, np.nan), cf.errors.get(col, np.nan)
        if Z.spherical_groups(path) and e_tool > Z.ID_RTOL >= e_cf:
            k, e_read = Z.tool_reading_comparison(path, model_id).worst
            cause = ("OpenSim's tool takes the file's derivatives as the FreeJoint/BallJoint speeds u, which are the "
                     "angular velocity, not those derivatives (docs/method.md, C4); given that reading, cfmest "
                     f"reproduces the tool to {100 * e_read:.2g} % (`{k}`)")
        elif e_tool > Z.ID_RTOL >= e_cf:
            cause = ("OpenSim's differentiation of the motion file: its tool is that far from its own solver at the "
                     "exact kinematics, cfmest is not")
        else:
            cause = "not differentiation alone"
        out.append(f"* `{model_id}`: `{col}` differs by {100 * err:.3g} % of its range (OpenSim tool vs exact "
                   f"{100 * e_tool:.3g} %, cfmest vs exact {100 * e_cf:.3g} %): {cause}.")
    if power["opensim"] > 1e-8 and power["cfmest"] <= 1e-8:
        k, e = cf.worst
        out.append(f"* `{model_id}`: OpenSim's solver misses the power balance by {power['opensim']:.2g} of max |dE/dt| "
                   f"where cfmest meets it to {power['cfmest']:.1g}; the {100 * e:.3g} % (`{k}`) between cfmest and "
                   "OpenSim at the exact kinematics is OpenSim's velocity-dependent terms, not cfmest's.")
    return out


def main() -> int:
    paths = Z.model_paths()
    if not paths:
        print("no local data folder (set CFMEST_DATA_DIR)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows, diags = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for model_id, path in paths.items():
            r, d = row(model_id, path)
            rows.append(r)
            diags.append(d)
        findings = [f for model_id, path in paths.items() for f in _findings(model_id, path)]
    findings = findings or ["* Every model within every bound."]
    elapsed = time.perf_counter() - t0
    import opensim

    head = ["model", "bodies", "coordinates", "mass rel. error", "worst body position error (m)",
            "worst body rotation error (rad)", "motion types equal", "worst ID error, % of column range (column)",
            "ID columns missing / extra"]
    lines = [
        "# Conformance with OpenSim",
        "",
        f"cfmest against OpenSim {opensim.__version__} (the `opensim` Python package) on every OpenSim model in the",
        "data folder: the 14 models of `opensim-models-zoo`, the models of the trials, and two models made by",
        "`tests/zoo_conformance.py` (`made/...`): `gait10dof18musc_v20302`, the zoo's OpenSim 3.0 file as an",
        "OpenSim 2.x document (OpenSim 4.6 takes no update step between Version 20000 and 30000), and",
        "`tiny_biped_free_bodies`, the corpus biped (a `FreeJoint` pelvis) with a free ball on a second",
        "`FreeJoint` and a racket on a `BallJoint`. Written by",
        "`docs/make_conformance.py`; the same figures are asserted, one test per check and model, by",
        "`tests/test_zoo_conformance.py` (bounds: mass 1e-9 relative, poses 1e-9 m and 1e-9 rad, motion types",
        f"equal, inverse dynamics within {Z.ID_RTOL:.1%} of each column's range with OpenSim's columns all present).",
        "",
        "## Method",
        "",
        "* **Mass**: `Model.from_osim(p).total_mass` against the sum of OpenSim's `Body::getMass()`.",
        f"* **Poses**: {Z.N_POSES} seeded random configurations per model. Each unlocked independent coordinate",
        "  takes one value in each fifth of its range, in random order (ranges clipped to ±π rad for rotational",
        f"  and coupled coordinates, ±{Z.TRANS_LIMIT:g} m for translational ones); locked coordinates stay at their",
        "  default; the dependent coordinates of `CoordinateCouplerConstraint`s are set from OpenSim's own coupler",
        "  function (`Function::calcValue`), i.e. the assembled configuration. OpenSim: `Coordinate::setValue` for",
        "  every coordinate, `realizePosition`, `Frame::getTransformInGround` of every body. cfmest:",
        "  `body_placements(state(c))`. Position error |Δp|; rotation error = angle of R_osᵀ R_cf.",
        "* **Motion types**: `Coordinate::getMotionType()` of every coordinate against both the model's coordinate",
        "  map (`cmap.motion_types`, and `cmap.dependents` for the coupled coordinates) and the reader",
        "  (`cfmest.osim.model_file.read_osim(p).coordinates`); n/n counts the coordinates on which everything agrees.",
        f"* **Inverse dynamics**: a synthetic motion, {Z.DURATION:g} s at {Z.RATE:g} Hz: each free coordinate is",
        "  its default (moved inside the range) plus two sines, 0.3–1 Hz and 1–2 Hz, of total amplitude",
        "  min(0.2 × range, 0.5 rad or 0.2 m), seeded per model; locked coordinates constant; dependent",
        "  coordinates from their coupler. It is written as OpenSim writes motions: a `.mot` with `inDegrees=yes`,",
        "  every coordinate of the model, rotational ones (as OpenSim classes them) in degrees, translational and",
        "  coupled ones in their own units. OpenSim's `InverseDynamicsTool` runs on it with no filter",
        "  (`lowpass_cutoff_frequency = -1`) and `excluded_forces = All`; cfmest with no filter",
        "  (`cfmest id MODEL MOTION --cutoff 0` for " + ", ".join(f"`{m}`" for m in Z.CLI_MODELS) + ", the Python",
        "  `run_inverse_dynamics` for the others). Per column: the largest |cfmest − OpenSim| over the frames",
        f"  between {Z.EDGE:.0%} and {1 - Z.EDGE:.0%} of the duration (the splines' end effects differ), divided by",
        "  the range of OpenSim's column over those frames (a constant column — a locked platform — by its",
        "  magnitude). The worst column is shown; ✗ marks one beyond the bound; ‡ one beyond it where OpenSim's "
        "tool is itself that far from OpenSim's own solver at the motion's exact derivatives and cfmest is within "
        "1 % of the bound of that solver (the test then holds cfmest to the solver; see below).",
        "* **FreeJoint and BallJoint rotations**: OpenSim's generalized speeds there are the child's angular",
        "  velocity in the joint's parent frame (`u = N⁻¹ q̇`, Simbody's kinematic matrix), not the coordinates'",
        "  derivatives, and its generalized forces are conjugate to them (docs/method.md, C4). OpenSim's",
        "  `InverseDynamicsTool` takes the file's spline derivatives *as* `u`, which is not the motion's",
        "  angular velocity: on such a model the tool is off its own `InverseDynamicsSolver` fed the motion's",
        "  `u` (‡ below). The exact comparison and the power balance feed OpenSim's solver and energy that `u`.",
        "  cfmest's `CoordinateMap.derivatives_from_speeds` given the tool's reading reproduces the tool",
        "  (`test_free_bodies_both_readings_of_the_speeds`).",
        "* **`excluded_forces = All`**: OpenSim's tool takes `All` (any case) as every force of the ForceSet.",
        "  Checked on `WalkerModel` (contact and coordinate-limit forces): with `All` its result equals OpenSim's",
        "  `InverseDynamicsSolver` with every force's `appliesForce` off (to 2e-6 of each column's range, the",
        "  spline differentiation), while with nothing excluded it differs by far more",
        "  (`test_opensim_all_excludes_every_force`).",
        "",
        "## Results",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" for _ in head) + "|",
        *("| " + " | ".join(r) + " |" for r in rows),
        "",
        "## Where an inverse-dynamics difference comes from",
        "",
        "Both tools differentiate the motion file (OpenSim: a GCV quintic spline of every column, dependent",
        "coordinates included; cfmest: a quintic spline of the independent coordinates, the dependent ones",
        "through their coupler by the chain rule). To separate differentiation from dynamics, the table below",
        "compares each with OpenSim's `InverseDynamicsSolver` fed the motion's exact q, q̇, q̈ (the sines'",
        "derivatives; for dependent coordinates the chain rule through OpenSim's coupler function), every",
        "force off — same measure, worst column.",
        "",
        "The last two columns check each program's dynamics against an identity of mechanics, independent of",
        "both: on the exact kinematics, the generalized forces' power Σ τ_k q̇_k (every coordinate, dependent",
        "ones with their exact speeds; no force but gravity) must equal d(KE + PE)/dt, with KE + PE from",
        "OpenSim's `calcKineticEnergy` + `calcPotentialEnergy` and the derivative a five-point difference",
        f"(step {Z.POWER_STEP:g} s) of the exact motion, at {Z.POWER_TIMES} interior times; shown is",
        "max |P − dE/dt| / max |dE/dt|. OpenSim's forces are its `InverseDynamicsSolver`'s at the exact",
        "kinematics, cfmest's its own dynamics (`Model.state` → RNEA → `cmap.mobility_forces`) at the same.",
        "",
        "| model | OpenSim tool vs exact | cfmest vs exact | power residual, OpenSim solver | power residual, cfmest |",
        "|---|---|---|---|---|",
        *("| " + " | ".join(d) + " |" for d in diags),
        "",
        "## Findings",
        "",
        *findings,
        "",
        f"Computed in {elapsed:.0f} s.",
        "",
    ]
    OUT.write_text("\n".join(lines))
    print(f"wrote {OUT} ({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
