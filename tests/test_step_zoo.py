"""``Estimator.step(q, v, a)`` and ``step_coordinates`` on every model of the zoo with feet (issue 20): each
frame equals what ``estimate()`` gives for it, bit for bit — also on the models whose coordinates are mirrored
(Rajagopal's and OpenCap's left hip, ``q = −c``) or coupled (their knees' patellae), and whose knees' splines
are polynomials (OpenCap)."""
from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from cfmest.method.estimator import Estimator, EstimatorConfig
from cfmest.method.phases import ContinuityConfig
from cfmest.model.coordinates import scalar_kernel
from cfmest.model.model import Model
from cfmest.motion.motion import MotionState
from cfmest.osim.functions import Polynomial
from conftest import need

FIELDS = ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "total_force", "total_moment",
          "shift", "joint_moments")


def _models():
    from cfmest.data import local_data_dir

    root = local_data_dir()
    if root is None:
        return [pytest.param(None, marks=pytest.mark.skip(reason="no local data folder (set CFMEST_DATA_DIR)"))]
    return sorted(f"opensim-models-zoo/{p.name}" for p in (root / "opensim-models-zoo").glob("*.osim")) + [
        "opencap-subject4-tasks/model.osim"]


def _swaying(model: Model, n: int = 30, rate: float = 100.0) -> MotionState:
    """Standing with both knees and hips flexed and a sway of every free coordinate (exact derivatives), the
    pelvis placed so that the lowest sole point touches the ground at the first frame."""
    cm = model.cmap
    t = np.arange(n) / rate
    c = np.tile(cm.defaults, (n, 1))
    cd, cdd = np.zeros_like(c), np.zeros_like(c)
    lo, hi = cm.ranges[:, 0], cm.ranges[:, 1]
    for k, name in enumerate(cm.coordinates):
        base = {"knee_angle": 0.35, "hip_flexion": 0.17}.get(name[:-2], None) if name[-2:] in ("_r", "_l") else None
        if base is not None:
            flexed = base if hi[k] >= base else -base  # knee flexion is negative in the gait models
            c[:, k] = flexed
        width = hi[k] - lo[k]
        amp = 0.02 * min(width, 1.0) if np.isfinite(width) and width > 0 else 0.0
        w = 2 * np.pi * (0.5 + 0.05 * k)
        c[:, k] += amp * np.sin(w * t)
        cd[:, k] = amp * w * np.cos(w * t)
        cdd[:, k] = -amp * w * w * np.sin(w * t)
    q0 = model.state(c[0])
    pin.framesForwardKinematics(model.model, model.data, q0)
    lowest = min(float(model.up @ model.data.oMf[f.frame_id].act(np.asarray(p, float)))
                 for f in model.feet.values() for p in f.geometry.sole)
    c[:, cm.index("pelvis_ty")] -= lowest
    q, v, a = model.state(c, cd, cdd)
    return MotionState(t, c, cd, cdd, q, v, a)


@pytest.mark.parametrize("mode", ["paper", "contact"])
@pytest.mark.parametrize("name", _models())
def test_step_equals_estimate_on_every_model_with_feet(name, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = Model.from_osim(need(name))
    if not model.feet:
        pytest.skip(f"{name}: no feet")
    st = _swaying(model)
    # mode contact with causal continuity: what a controller's loop can have (continuity "phase" looks ahead)
    cfg = EstimatorConfig(mode=mode, continuity=ContinuityConfig(kind="causal"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mode contact on a motion without a flat stance: said, paper's used
        whole = Estimator(model, cfg).estimate(st)
        from_q = Estimator(model, cfg).estimate(MotionState(st.time, None, None, None, st.q, st.v, st.a))
    for name_, arr in ((f, getattr(whole, f)) for f in FIELDS):
        np.testing.assert_array_equal(arr, getattr(from_q, name_), err_msg=f"estimate from q vs from c: {name_}")
    by_q, by_c = Estimator(model, cfg), Estimator(model, cfg)
    for s in (by_q, by_c):
        s.prime(st.q)  # mode contact: the rest heights estimate() takes from the motion
    for i in range(len(st)):
        fq = by_q.step(st.q[i], st.v[i], st.a[i], time=st.time[i])
        fc = by_c.step_coordinates(st.c[i], st.cd[i], st.cdd[i], time=st.time[i])
        for f in FIELDS:
            want = getattr(whole, f)[i]
            got_q, got_c = getattr(fq, f), getattr(fc, f)
            if f == "state":
                got_q, got_c = int(got_q), int(got_c)
            np.testing.assert_array_equal(got_q, want, err_msg=f"step, frame {i}: {f}")
            np.testing.assert_array_equal(got_c, want, err_msg=f"step_coordinates, frame {i}: {f}")
    assert (whole.state > 0).any()  # supported frames: the comparison is not of invalid frames only


def test_polynomial_scalar_kernel_is_bit_identical_to_its_function():
    rng = np.random.default_rng(1)
    for coeffs in [(0.0, 0.0, 1.5, -2.0, 0.3), (1e-3, -2e-2, 0.1, 0.5, -0.7, 0.01), (3.0,), (0.0,), (2.0, 1.0)]:
        fn, kernel = Polynomial(coeffs), scalar_kernel(Polynomial(coeffs))
        for x in rng.normal(size=100) * 2:
            assert [float(v) for v in fn(np.float64(x))] == list(kernel(float(x))), (coeffs, x)


def test_map_one_with_slopes_is_map_and_own_derivatives():
    model = Model.from_osim(need("opencap-subject4-tasks/model.osim"))
    st = _swaying(model, n=5)
    for i in range(len(st)):
        q, v, a, d = model.cmap.map_one_with_slopes(st.c[i], st.cd[i], st.cdd[i])
        for got, want in zip((q, v, a, d), (*model.cmap.map(st.c[i], st.cd[i], st.cdd[i]),
                                            model.cmap.own_derivatives(st.c[i]))):
            np.testing.assert_array_equal(got, want)
