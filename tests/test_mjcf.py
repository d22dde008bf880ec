"""MJCF export (``cfmest convert --mjcf``) and the MuJoCo standing simulations (cfmest.backends.mjsim).

Independent truth: MuJoCo's own inverse dynamics (``mj_inverse``) on the exported
XML against Pinocchio's RNEA of the same conversion; and, in simulation, MuJoCo's
contact forces against the total ground wrench cfmest computes from the recorded
kinematics (exact kinematics: the two must agree to rounding).
"""
import subprocess
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from cfmest.method.dynamics import inverse_dynamics# noqa: E402
from cfmest.model.feet import SIDES# noqa: E402
from cfmest.backends.mjcf import HAVE_MUJOCO, MjcfModel, build_mjcf# noqa: E402
from conftest import GAIT, need  # noqa: E402

if not HAVE_MUJOCO:
    pytest.skip("mujoco is too old for the export (no MjSpec)", allow_module_level=True)


def rel_err(actual, expected) -> float:
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape
    return float(np.abs(actual - expected).max() / np.abs(expected).max())


@pytest.fixture(scope="module")
def gait_export():
    return build_mjcf(need(f"{GAIT}/subject01_simbody_adjusted.osim"))


@pytest.fixture(scope="module")
def gait_mj(gait_export, gait_adjusted):
    return MjcfModel(gait_export, gait_adjusted)


@pytest.mark.filterwarnings("ignore:sample spacing is not uniform")
def test_mj_inverse_equals_rnea_on_walk1(gait_mj, gait_adjusted):
    """A few hundred frames of the RRA walk: MuJoCo's inverse dynamics of the written XML = Pinocchio's RNEA."""
    from cfmest.motion import motion_kinematics

    st = motion_kinematics(gait_adjusted, need(f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto"))
    q, v, a = st.q[:300], st.v[:300], st.a[:300]
    assert rel_err(gait_mj.inverse(q, v, a), inverse_dynamics(gait_adjusted, q, v, a)) < 1e-9
    assert gait_mj.model.body_mass.sum() == pytest.approx(gait_adjusted.total_mass, rel=1e-12)


def test_mj_inverse_mirrored_and_coupled_model():
    """Rajagopal: mirrored left axes (joints linear in their coordinate with slope −1), coupled patellae."""
    from cfmest.model import Model

    path = need("opensim-models-zoo/Rajagopal2016.osim")
    model = Model.from_osim(path)
    mj = MjcfModel(build_mjcf(path), model)
    rng = np.random.default_rng(3)
    c = rng.uniform(-0.5, 0.5, (10, len(model.coordinates)))
    q, v, a = model.state(c, rng.normal(size=c.shape), rng.normal(size=c.shape))
    assert rel_err(mj.inverse(q, v, a), inverse_dynamics(model, q, v, a)) < 1e-9
    coupled = [cp for cp in mj.export.couplings if cp.coordinate_joint is not None]
    assert coupled  # the knee and patella joints are tied to the knee angle by equalities
    # the reported deviation of each quartic is the deviation from cfmest's own coordinate map
    knee = {"knee_angle_r": None, "knee_angle_l": None}
    for name in knee:
        lo, hi = [cc for cc in _coordinates(path) if cc.name == name][0].range
        grid = np.zeros((201, len(model.coordinates)))
        grid[:, model.coordinates.index(name)] = np.linspace(lo, hi, 201)
        knee[name] = model.state(grid)
    pm = model.model
    for cp in coupled:
        side = "knee_angle_r" if cp.coordinate_joint.endswith("_r") else "knee_angle_l"
        q = knee[side]
        x = q[:, pm.joints[pm.getJointId(cp.coordinate_joint)].idx_q]
        y = q[:, pm.joints[pm.getJointId(cp.joint)].idx_q]
        dev = np.abs(np.polynomial.polynomial.polyval(x, cp.polycoef) - y).max()
        assert dev <= cp.max_error * (1 + 1e-6) + 1e-12
        assert f"{cp.joint} = quartic({cp.coordinate_joint})" in mj.export.xml


def _coordinates(path):
    from cfmest.osim import read_osim

    return read_osim(path).coordinates


def test_feet_and_floor(gait_export, gait_mj, gait_adjusted):
    m = gait_mj.model
    up = gait_adjusted.up
    for side in SIDES:
        body = gait_adjusted.feet[side].geometry.body
        names = gait_export.foot_geoms[side]
        assert len(names) == len(gait_adjusted.feet[side].geometry.sole) >= 3
        for g in names:
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            assert gid >= 0 and m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_SPHERE
            assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[gid]) == body
            assert m.geom_contype[gid] == 1 and m.geom_conaffinity[gid] == 0
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert m.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.geom_xmat[floor].reshape(3, 3)[:, 2], up, atol=1e-12)  # plane normal = up
    # default pose: every sole sphere's bottom on one horizontal plane (both feet flat on one floor)
    from cfmest.backends.mjsim import stance_qpos

    d.qpos[:] = stance_qpos(gait_mj, penetration=0.0)
    mujoco.mj_kinematics(m, d)
    gids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for s in SIDES for g in gait_export.foot_geoms[s]]
    bottoms = np.array([d.geom_xpos[g] @ up - m.geom_size[g, 0] for g in gids])
    np.testing.assert_allclose(bottoms, 0.0, atol=1e-9)


def test_simulation_total_wrench_identity(gait_mj, gait_adjusted):
    """Exact kinematics: cfmest's total ground wrench from the recorded q, v, a = MuJoCo's contact wrenches."""
    from cfmest.method.estimator import Estimator
    from cfmest.backends.mjsim import Tracking, squat, simulate

    rec = simulate(gait_mj, squat(0.15, 0.0, 0.6), 0.6, tracking=Tracking(settle=0.2))
    assert len(rec) == 600
    assert all(rec.contacts[s].min() >= 1 for s in SIDES)  # both feet on the floor throughout
    e = Estimator(gait_adjusted).estimate(rec)
    assert rel_err(e.total_force, rec.total_force) < 1e-9
    assert rel_err(e.total_moment, rec.total_moment) < 1e-9
    # standing: the floor carries the weight on average (the squat's inertial forces average out only roughly)
    weight = gait_adjusted.total_mass * 9.80665
    assert rec.total_force[:, 1].mean() == pytest.approx(weight, rel=0.05)
    # each foot carries load, its CoP on the floor plane
    for s in SIDES:
        assert np.all(np.isfinite(rec.cop[s]))
        np.testing.assert_allclose(rec.cop[s][:, 1], 0.0, atol=1e-12)


def test_cli_convert_mjcf(tmp_path):
    from cfmest.app.cli import main

    osim = need(f"{GAIT}/subject01_simbody_adjusted.osim")
    out = tmp_path / "g.xml"
    assert main(["-q", "convert", str(osim), "-o", str(tmp_path / "g.urdf"), "--mjcf", str(out)]) == 0
    m = mujoco.MjModel.from_xml_string(out.read_text())
    assert m.nv == 27 and m.neq == 4
    # a URDF cannot be exported: one-line error, exit 2, nothing written
    bad = tmp_path / "bad"
    bad.mkdir()
    assert main(["-q", "convert", str(tmp_path / "g.urdf"), "-o", str(bad / "x.urdf"), "--mjcf", str(bad / "x.xml")]) == 2
    assert not any(bad.iterdir())


def test_missing_mujoco_one_line_hint(tmp_path):
    osim = need(f"{GAIT}/subject01_simbody_adjusted.osim")
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "from cfmest.app.cli import main\n"
            f"sys.exit(main(['convert', {str(osim)!r}, '-o', {str(tmp_path / 'g.urdf')!r}, "
            f"'--mjcf', {str(tmp_path / 'g.xml')!r}]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "cfmest[mujoco]"' in lines[0], r.stderr
    assert not list(tmp_path.iterdir())  # nothing written
