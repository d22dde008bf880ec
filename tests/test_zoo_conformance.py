"""cfmest against OpenSim 4.6 on every OpenSim model we have (the zoo and the trials' models).

One test per check and model (``test_mass[arm26]``, ``test_poses[Rajagopal2016]``...),
so that a failure names both. The figures come from :mod:`zoo_conformance`
(cached per model; see its docstring for the method); ``docs/make_conformance.py``
tabulates the same figures in ``docs/conformance.md``.
"""
from __future__ import annotations

import numpy as np
import pytest

import zoo_conformance as Z
from opensim_ref import requires_opensim

pytestmark = requires_opensim

_PATHS = Z.model_paths()
MODELS = list(_PATHS) or [pytest.param(None, marks=pytest.mark.skip(
    reason="no local data folder (cfmest.data.local_data_dir() is None; set CFMEST_DATA_DIR)"))]


def _path(model_id):
    return _PATHS[model_id]


@pytest.mark.parametrize("model_id", MODELS)
def test_mass(model_id):
    from opensim_ref import total_mass

    p = _path(model_id)
    expected = total_mass(p)
    got = Z.cf_model(p).total_mass
    assert got == pytest.approx(expected, rel=Z.MASS_RTOL, abs=0), f"cfmest {got!r} kg, OpenSim {expected!r} kg"


@pytest.mark.parametrize("model_id", MODELS)
def test_poses(model_id):
    p = _path(model_id)
    errors = Z.pose_errors(p, model_id)
    missing = [b for b, (dp, _) in errors.items() if not np.isfinite(dp)]
    assert not missing, f"bodies cfmest does not have: {missing}"
    bad = {b: e for b, e in errors.items() if e[0] > Z.POSE_TOL_M or e[1] > Z.POSE_TOL_RAD}
    worst_p = max(errors.items(), key=lambda kv: kv[1][0])
    worst_r = max(errors.items(), key=lambda kv: kv[1][1])
    assert not bad, (f"{len(bad)}/{len(errors)} bodies off over {Z.N_POSES} poses: "
                     + ", ".join(f"{b} {dp:.3g} m {dr:.3g} rad" for b, (dp, dr) in sorted(bad.items()))
                     + f" (worst position {worst_p[0]}, worst rotation {worst_r[0]})")


def test_poses_exercise_every_free_coordinate():
    """The random poses move every unlocked independent coordinate across most of its range
    (else a wrong axis could hide behind a zero angle)."""
    for model_id, p in _PATHS.items():
        values = Z.random_poses(p, model_id)
        for c in Z.os_coordinates(p):
            if Z.free(c):
                lo, hi = Z.clipped_range(c)
                assert np.ptp(values[c.name]) > 0.5 * (hi - lo), (model_id, c.name)


@pytest.mark.parametrize("model_id", MODELS)
def test_motion_types(model_id):
    p = _path(model_id)
    mismatches = Z.motion_type_mismatches(p)
    n = len(Z.os_coordinates(p))
    assert not mismatches, f"{len(mismatches)} of {n} coordinates: " + "; ".join(mismatches)


@pytest.mark.parametrize("model_id", MODELS)
def test_inverse_dynamics(model_id):
    p = _path(model_id)
    cmp = Z.id_comparison(p, model_id)
    problems = []
    if cmp.missing:
        problems.append(f"columns OpenSim writes and cfmest does not: {list(cmp.missing)} (cfmest extra: {list(cmp.extra)})")
    bad = {k: e for k, e in cmp.errors.items() if e > Z.ID_RTOL}
    if bad:
        # Where OpenSim's tool is itself that far from OpenSim's own solver at the motion's exact
        # derivatives (its spline of a column cannot follow a sharply curved coupler, leg39's patella),
        # the tool's differentiation is the difference: cfmest must then match the exact solver.
        tool_vs_exact, cf_vs_exact = Z.exact_comparisons(p, model_id)
        bad = {k: e for k, e in bad.items()
               if not (tool_vs_exact.errors[k] > Z.ID_RTOL and cf_vs_exact.errors[k] <= Z.ID_RTOL / 100)}
    if bad:
        problems.append(f"{len(bad)}/{len(cmp.errors)} columns beyond {Z.ID_RTOL:.1%} of their range: "
                        + ", ".join(f"{k} {100 * e:.3g} % ({cmp.abs_errors[k]:.3g} of range {cmp.ranges[k]:.3g})"
                                    for k, e in sorted(bad.items(), key=lambda kv: -kv[1])))
    assert not problems, "; ".join(problems)


@pytest.mark.parametrize("model_id", MODELS)
def test_power_balance(model_id):
    """cfmest's generalized forces on the synthetic motion's exact kinematics satisfy the work-energy
    identity sum(tau * qdot) = d(KE + PE)/dt, the energy from OpenSim (no forces but gravity)."""
    p = _path(model_id)
    r = Z.power_residuals(p, model_id)
    assert r["cfmest"] < 1e-8, f"power residual {r['cfmest']:.3g} of max |dE/dt| (OpenSim's solver: {r['opensim']:.3g})"


def test_opensim_all_excludes_every_force():
    """OpenSim's InverseDynamicsTool takes ``excluded_forces=("All",)`` (any case) as "every force":
    its result equals the InverseDynamicsSolver's with every force disabled, on a model with
    contact and coordinate-limit forces whose result they do change."""
    from opensim_ref import inverse_dynamics, inverse_dynamics_exact

    model_id = "WalkerModel"
    if model_id not in _PATHS:
        pytest.skip(f"{model_id} not in the data folder")
    p = _path(model_id)
    mo = Z.synthetic_motion(p, model_id)
    t, labels, d_all = Z.os_inverse_dynamics(p, model_id)
    _, labels_none, d_none = Z.read_sto(inverse_dynamics(p, mo.file, None, lowpass_hz=None,
                                                       out_dir=mo.file.parent / "nothing_excluded", excluded_forces=()))
    assert labels_none == labels
    keep = Z.interior(t)
    scale = np.ptp(d_all[keep], axis=0)
    assert np.max(np.abs(d_none - d_all)[keep] / scale) > 0.01  # the forces matter here
    names = [c.name for c in Z.os_coordinates(p)]
    exact = inverse_dynamics_exact(p, names, *(np.column_stack([getattr(mo, k)[n] for n in names])
                                               for k in ("q", "qd", "qdd")))
    for j, label in enumerate(labels):
        coord = label.rsplit("_", 1)[0]
        err = np.max(np.abs(exact[coord][keep] - d_all[keep, j])) / scale[j]
        assert err < 1e-4, (label, err)


def test_cfmest_spline_matches_analytic_derivatives():
    """Differentiation alone is not what the ID bound measures: on a model cfmest loads, cfmest's
    quintic spline of the synthetic motion reproduces its analytic derivatives to far below 0.1 %."""
    from cfmest.motion.kinematics import FilterSpec, differentiate

    model_id = next((m for m in ("gait10dof18musc", "gait2354_simbody") if m in _PATHS), None)
    if model_id is None:
        pytest.skip("no gait model in the data folder")
    p = _path(model_id)
    mo = Z.synthetic_motion(p, model_id)
    names = [c.name for c in Z.os_coordinates(p) if Z.free(c)]
    kin = differentiate(mo.time, np.column_stack([mo.q[n] for n in names]), FilterSpec(cutoff_hz=None))
    keep = Z.interior(mo.time)
    for k, n in enumerate(names):
        for got, exact in ((kin.qd[:, k], mo.qd[n]), (kin.qdd[:, k], mo.qdd[n])):
            assert np.max(np.abs(got - exact)[keep]) < 1e-4 * np.ptp(exact[keep]), n


@pytest.mark.parametrize("model_id", MODELS)
def test_id_columns_in_opensim_order(model_id):
    """cfmest's inverse-dynamics file has OpenSim's columns in OpenSim's order (its multibody-tree order)."""
    p = _path(model_id)
    _, os_labels, _ = Z.os_inverse_dynamics(p, model_id)
    _, cf_labels, _ = Z.cf_inverse_dynamics(p, model_id)
    assert tuple(cf_labels) == tuple(os_labels)


def test_free_bodies_both_readings_of_the_speeds():
    """FreeJoint and BallJoint rotations: OpenSim's generalized speeds are the angular velocity in the
    parent frame (``u = E(c) ċ``), its generalized forces are conjugate to them. cfmest's inverse dynamics
    (the motion's own ċ) equals OpenSim's solver fed ``u = N⁻¹ q̇`` within 1e-5 of each column's range,
    while OpenSim's InverseDynamicsTool (which takes the file's derivatives as ``u``) is far from it;
    and cfmest given the tool's reading (``CoordinateMap.derivatives_from_speeds`` of the same
    derivatives) reproduces the tool within the conformance bound."""
    model_id = "made/tiny_biped_free_bodies"
    if model_id not in _PATHS:
        pytest.skip("no local data folder: no conformance models")
    p = _path(model_id)
    m = Z.cf_model(p)
    assert len(m.cmap.spherical) == 3  # pelvis, ball (FreeJoints), racket (BallJoint)
    tool_vs_exact, cf_vs_exact = Z.exact_comparisons(p, model_id)
    assert cf_vs_exact.worst[1] < 1e-5, cf_vs_exact.worst
    assert tool_vs_exact.worst[1] > 100 * Z.ID_RTOL, tool_vs_exact.worst  # the readings differ by far more
    # the tool's reading: its spline derivatives of the file, taken as u and u'
    cmp = Z.tool_reading_comparison(p, model_id)
    assert not cmp.missing
    assert cmp.worst[1] < Z.ID_RTOL, cmp.worst
