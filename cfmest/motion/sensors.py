"""What a controller has — joint encoders and one IMU — turned into the estimator's ``(q, v, a)``.

No motion capture, so no pelvis position. :class:`ImuStateObserver` builds,
causally (no look-ahead, one call per sample), the Pinocchio state that
:meth:`cfmest.method.estimator.Estimator.step` needs, from:

* **encoders**: the model's joint coordinates (angles; optionally velocities);
* an **IMU** fixed on one body (pelvis or trunk; :class:`ImuMount`): its
  orientation in the world (from the IMU's own attitude filter), angular velocity
  (gyro) and, optionally, specific force ``f = Rᵀ(a − g)`` (accelerometer), all
  in the IMU's frame.

Each sample (docs/exoskeleton.md §3 for the reasoning and the measured cost of each option):

1. joint angles and rates as the encoders give them, joint accelerations from a steady-state
   **Kalman filter** on the encoder velocities (:class:`KalmanDifferentiator`: white-jerk model,
   bandwidth ``velocity_cutoff``); without encoder velocities, rates and accelerations from the
   same filter on the angles (``angle_cutoff``);
2. base orientation ``R_b = R_imu R_mountᵀ R_rel(q)ᵀ`` and angular velocity (the gyro minus the
   joints' contribution when the IMU is not on the base body);
3. base position (never measured): vertically, the lowest sole point of the lower foot is put on
   the ground plane (the support rule needs heights above the ground); horizontally, the base
   velocity is integrated from ``base_position`` (leg odometry). The forces do not depend on it
   (translation invariance); the CoP does, horizontally, through the odometry drift;
4. base linear velocity, ``velocity=``: ``"no_slip"`` (the contact point does not move) or
   ``"imu"`` (integrated base acceleration, pulled to the no-slip value with time constant
   ``leak``). The estimate does not depend on it (Galilean invariance, tested), so it only feeds
   the position;
5. **the six base accelerations from the centroidal momentum** (what the estimator's total wrench
   is, ``ḣ = Σ f_ext + m g``). The sensors give the momentum without any differentiation:
   ``y = (h_lin − m v_r + m v̂_r, h_ang)`` with ``h = A_G(q) v`` from the measured joint and base
   rates, ``r`` a reference point of known velocity ``v̂_r`` (``acceleration="imu"``: the IMU,
   ``v̂_r`` the integral of its acceleration ``R f + g``; ``"no_slip"``: the lowest sole point of
   the lower foot, ``v̂_r`` the ground's velocity). One filter differentiates ``y``
   (:class:`AdaptiveDifferentiator`) and the base accelerations are solved so that the model's
   momentum rate ``A_G a + Ȧ_G v`` equals it. Differentiating the joint rates, the gyro and the
   accelerometer through different filters instead (each right on its own) gives a wrench whose
   parts are distorted differently and no longer cancel: on walk1 that inconsistency cost the
   medio-lateral force about as much as all the sensors' noise (docs/exoskeleton.md §3);
6. the bandwidth of that filter, per momentum component, is the **Kalman bandwidth of that
   component**: ``f_c = (S / (σ² dt))^(1/6) / 2π``, with ``σ`` the noise that the sensors'
   datasheet values (``config.noise``, :class:`SensorNoise`) put on ``y`` through the model
   (computed every ~10 ms, when the bandwidths are updated) and ``S`` the component's white-jerk intensity, measured causally from its
   power in a band below the crossover (``adapt=True``); ``momentum_cutoff`` is the prior, the
   value before the spectrum is known and the fixed bandwidth with ``adapt=False``;
7. without encoder velocities, every rate in ``y`` is the angles' filter's output (the gyro and
   ``v̂_r`` pass through the same transfer function, for the same reason as in 5) and ``y`` is
   differentiated at ``angle_cutoff`` (its noise is not white: the rule of 6 does not apply).

Signals for tests and examples are synthesised from known kinematics with
:func:`synthesise` (white noise of :class:`SensorNoise`); :func:`cfmest.method.replay.replay` streams
a log through an observer and an estimator.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numba import njit

from ..errors import InputError, ModelError
from ..osim.functions import Linear
from ..model.model import Model


def _cross(a, b):
    """``a × b`` of two 3-vectors (numpy's cross costs ~20 µs a call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _skew(w):
    """The matrix of ``x ↦ w × x``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# ---------------------------------------------------------------------------- compiled per-sample arithmetic
# The observer runs once per control tick. Its arithmetic is on 3- and 6-vectors, where each NumPy call costs
# 1-5 µs of overhead for a few flops (and np.linalg.solve of a 6x6 system ~18 µs): these kernels do that
# arithmetic in one compiled call each (Numba, IEEE arithmetic, cached on disk; docs/performance.md).
_JIT = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def _quaternion_matrix(o, R):
    """``R`` ← the rotation of the quaternion ``o = (x, y, z, w)`` normalised (Eigen's formula:
    ``R = I + 2w[u]× + 2[u]×²``, ``u = (x, y, z)``); returns False (``R`` untouched) when ``o`` is not
    finite or ``|o| < 1e-9``."""
    n = np.sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + o[3] * o[3])
    if not (np.isfinite(n) and n >= 1e-9):
        return False
    x, y, z, w = o[0] / n, o[1] / n, o[2] / n, o[3] / n
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - (tyy + tzz), txy - twz, txz + twy
    R[1, 0], R[1, 1], R[1, 2] = txy + twz, 1.0 - (txx + tzz), tyz - twx
    R[2, 0], R[2, 1], R[2, 2] = txz - twy, tyz + twx, 1.0 - (txx + tyy)
    return True


@njit(**_JIT)
def _matrix_quaternion(R, out):
    """``out`` ← the unit quaternion ``(x, y, z, w)`` of the rotation matrix ``R`` (Shepperd's method, as
    Eigen: from the trace when it is positive, ``w = √(1 + tr R) / 2``, ``u = vee(R − Rᵀ) / 4w``; else from
    the largest diagonal element)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        t = np.sqrt(t + 1.0)
        out[3] = 0.5 * t
        t = 0.5 / t
        out[0] = (R[2, 1] - R[1, 2]) * t
        out[1] = (R[0, 2] - R[2, 0]) * t
        out[2] = (R[1, 0] - R[0, 1]) * t
    else:
        i = 0
        if R[1, 1] > R[0, 0]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        t = np.sqrt(R[i, i] - R[j, j] - R[k, k] + 1.0)
        out[i] = 0.5 * t
        t = 0.5 / t
        out[3] = (R[k, j] - R[j, k]) * t
        out[j] = (R[j, i] + R[i, j]) * t
        out[k] = (R[k, i] + R[i, k]) * t


@njit(**_JIT)
def _free_flyer_root(R, p, v_w, w_b, a_w, al_b, q, v, a):
    """The free-flyer's ``q[:7], v[:6], a[:6]`` (in place) from the base's rotation ``R``, position ``p``,
    world velocity ``v_w`` and classical acceleration ``a_w`` of its origin, body-frame angular velocity
    ``w_b`` and acceleration ``al_b``: ``q = (p, quat R)``, ``v = (v_b, w_b)`` with ``v_b = Rᵀ v_w``, and
    ``a = (Rᵀ a_w − w_b × v_b, al_b)`` (Pinocchio's spatial acceleration of the origin, body frame)."""
    for i in range(3):
        v[i] = R[0, i] * v_w[0] + R[1, i] * v_w[1] + R[2, i] * v_w[2]
        q[i] = p[i]
        v[3 + i] = w_b[i]
        a[3 + i] = al_b[i]
    _matrix_quaternion(R, q[3:7])
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        a[i] = (R[0, i] * a_w[0] + R[1, i] * a_w[1] + R[2, i] * a_w[2]) - (w_b[j] * v[k] - w_b[k] * v[j])


@njit(**_JIT)
def _points_motion(P, M, V, up, pos, vel):
    """World positions and velocities of the points ``P`` (K, 3) fixed in a joint's frame, from the joint's
    placement ``M`` (4×4: ``R``, ``t``) and spatial velocity ``V`` (linear ``ν``, angular ``ω``, joint frame):
    ``pos = R p + t``, ``vel = R (ν + ω × p)``, written into ``pos``, ``vel`` (K, 3). Returns the index and
    the height (``pos · up``) of the lowest point (the first of equal ones)."""
    low, i_low = np.inf, 0
    for n in range(P.shape[0]):
        p0, p1, p2 = P[n, 0], P[n, 1], P[n, 2]
        l0 = V[0] + (V[4] * p2 - V[5] * p1)
        l1 = V[1] + (V[5] * p0 - V[3] * p2)
        l2 = V[2] + (V[3] * p1 - V[4] * p0)
        for i in range(3):
            pos[n, i] = M[i, 0] * p0 + M[i, 1] * p1 + M[i, 2] * p2 + M[i, 3]
            vel[n, i] = M[i, 0] * l0 + M[i, 1] * l1 + M[i, 2] * l2
        h = pos[n, 0] * up[0] + pos[n, 1] * up[1] + pos[n, 2] * up[2]
        if h < low:
            low, i_low = h, n
    return i_low, low


@njit(**_JIT)
def _rotating_point_velocity(R, w, r, out):
    """``out ← R (ω × r)``: world velocity of the point ``r`` of a body whose origin is still, ``R`` its
    rotation and ``ω`` its angular velocity (body frame)."""
    c0 = w[1] * r[2] - w[2] * r[1]
    c1 = w[2] * r[0] - w[0] * r[2]
    c2 = w[0] * r[1] - w[1] * r[0]
    for i in range(3):
        out[i] = R[i, 0] * c0 + R[i, 1] * c1 + R[i, 2] * c2


@njit(**_JIT)
def _lowest_sole_point(P0, M0, V0, pos0, vel0, P1, M1, V1, pos1, vel1, up):
    """:func:`_points_motion` of both feet's sole points (``P``, ``M``, ``V``: left, then right); returns the
    lower foot ``k`` (0: left; the left one on a tie), its lowest point's index and height."""
    i0, h0 = _points_motion(P0, M0, V0, up, pos0, vel0)
    i1, h1 = _points_motion(P1, M1, V1, up, pos1, vel1)
    if h0 <= h1:
        return 0, i0, h0
    return 1, i1, h1


@njit(**_JIT)
def _base_rotation(R_imu, R_rel, w_imu, w_rel_b, R_b, w_b):
    """The base's rotation ``R_b = R_imu R_relᵀ`` and body-frame angular velocity ``ω_b = R_rel ω_imu − ω_rel``
    (``R_rel``: IMU axes in the base frame; ``ω_rel``: the joints' part of the IMU's rate, base frame), written
    into ``R_b``, ``w_b`` (arrays made by the caller: returning new ones from compiled code costs more)."""
    for i in range(3):
        for j in range(3):
            R_b[i, j] = R_imu[i, 0] * R_rel[j, 0] + R_imu[i, 1] * R_rel[j, 1] + R_imu[i, 2] * R_rel[j, 2]
        w_b[i] = (R_rel[i, 0] * w_imu[0] + R_rel[i, 1] * w_imu[1] + R_rel[i, 2] * w_imu[2]) - w_rel_b[i]


@njit(**_JIT)
def _base_translation(v_ground, v_contact, v_prev, a_prev, first, integrate, dt, leak, up, rise, p_h, v_w, p):
    """Steps 4-5 of the module docstring: the base's world velocity ``v_w`` and position ``p``.

    ``v_ns = v_ground − v_contact`` is the no-slip velocity (``v_contact``: the contact point's velocity
    with the base not translating). ``v_w = v_ns``, or (``integrate``, not ``first``) the previous one
    advanced by the previous acceleration and pulled to ``v_ns``: ``v⁻ = v_prev + a_prev dt``,
    ``v_w = v⁻ + (dt / leak)(v_ns − v⁻)``. Odometry (not ``first``), trapezoidal and horizontal, in place:
    ``p_h += dt (v̄ − (v̄·up) up)``, ``v̄ = (v_w + v_prev) / 2``. Then ``p = p_h + rise·up``.
    ``v_w``, ``p``: written into (arrays made by the caller)."""
    for i in range(3):
        v_ns = v_ground[i] - v_contact[i]
        if integrate and not first:
            vm = v_prev[i] + a_prev[i] * dt
            v_w[i] = vm + (dt / leak) * (v_ns - vm)
        else:
            v_w[i] = v_ns
    if not first:
        vh = np.empty(3)
        for i in range(3):
            vh[i] = 0.5 * (v_w[i] + v_prev[i])
        vu = vh[0] * up[0] + vh[1] * up[1] + vh[2] * up[2]
        for i in range(3):
            p_h[i] = p_h[i] + dt * (vh[i] - vu * up[i])
    for i in range(3):
        p[i] = p_h[i] + rise * up[i]


@njit(**_JIT)
def _imu_reference(R_imu, f, g, dt, started, a_ref, v_ref):
    """The IMU's world acceleration ``a = R_imu f + g`` (``f`` the specific force) into ``a_ref``, after
    (``started``) integrating ``v_ref += (a + a_ref) dt / 2`` (trapezoidal: exact on a straight line); in place."""
    for i in range(3):
        a = (R_imu[i, 0] * f[0] + R_imu[i, 1] * f[1] + R_imu[i, 2] * f[2]) + g[i]
        if started:
            v_ref[i] = v_ref[i] + 0.5 * (a + a_ref[i]) * dt
        a_ref[i] = a


@njit(**_JIT)
def _momentum(Ag, v, mass, v_ref, v_point, v_w, y):
    """``y ← A_G v + (m (v̂_r − v_r), 0)``: the centroidal momentum with the reference point's velocity
    from the rates, ``v_r = J_r v = v_point + v_w`` (``v_point``: with the base not translating), replaced
    by ``v̂_r`` (module docstring, step 5)."""
    for i in range(6):
        s = 0.0
        for j in range(v.shape[0]):
            s += Ag[i, j] * v[j]
        y[i] = s
    for i in range(3):
        y[i] += mass * (v_ref[i] - (v_point[i] + v_w[i]))


@njit(**_JIT)
def _point_jacobian_world(J, R, p):
    """World-axes Jacobian (3, nv) of the velocity of the point ``p`` fixed in a joint's frame, from the joint's
    LOCAL Jacobian ``J`` (6, nv: linear rows, then angular) and rotation ``R``: ``R (J_lin − [p]× J_ang)``."""
    nv = J.shape[1]
    L = np.empty((3, nv))
    for c in range(nv):
        L[0, c] = J[0, c] - (p[1] * J[5, c] - p[2] * J[4, c])
        L[1, c] = J[1, c] - (p[2] * J[3, c] - p[0] * J[5, c])
        L[2, c] = J[2, c] - (p[0] * J[4, c] - p[1] * J[3, c])
    out = np.empty((3, nv))
    for i in range(3):
        for c in range(nv):
            out[i, c] = R[i, 0] * L[0, c] + R[i, 1] * L[1, c] + R[i, 2] * L[2, c]
    return out


@njit(**_JIT)
def _momentum_noise_std(Ag, J_r, mass, E, rv, A_w, s_enc, s_gyro):
    """Standard deviation (6,) of ``y = W v``, ``W = A_G − (m J_r, 0)``, from white noise ``s_enc`` on each
    encoder rate (``∂v/∂θ̇ = E``) and ``s_gyro`` on each gyro axis (``∂v[rv]/∂ω_b = A_w``):
    ``σ_i² = s_enc² Σ_c (W E)_ic² + s_gyro² Σ_c (W[:, rv] A_w)_ic²``."""
    nv = Ag.shape[1]
    W = Ag.copy()
    for i in range(3):
        for j in range(nv):
            W[i, j] -= mass * J_r[i, j]
    out = np.empty(6)
    for i in range(6):
        se = 0.0
        for c in range(E.shape[1]):
            u = 0.0
            for j in range(nv):
                u += W[i, j] * E[j, c]
            se += u * u
        sg = 0.0
        for c in range(A_w.shape[1]):
            u = 0.0
            for j in range(rv.shape[0]):
                u += W[i, rv[j]] * A_w[j, c]
            sg += u * u
        out[i] = np.sqrt(s_enc * s_enc * se + s_gyro * s_gyro * sg)
    return out


@njit(**_JIT)
def _lu_solve(A, b):
    """``A⁻¹ b`` for a small square ``A`` (Gaussian elimination with partial pivoting, as LAPACK's gesv;
    ``A`` and ``b`` are not modified). A singular ``A`` gives inf/nan."""
    n = b.shape[0]
    U = A.copy()
    x = b.copy()
    for c in range(n):
        r = c
        for i in range(c + 1, n):
            if abs(U[i, c]) > abs(U[r, c]):
                r = i
        if r != c:
            for j in range(n):
                U[c, j], U[r, j] = U[r, j], U[c, j]
            x[c], x[r] = x[r], x[c]
        for i in range(c + 1, n):
            f = U[i, c] / U[c, c]
            for j in range(c + 1, n):
                U[i, j] -= f * U[c, j]
            x[i] -= f * x[c]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= U[i, j] * x[j]
        x[i] = s / U[i, i]
    return x


@njit(**_JIT)
def _root_accelerations(Ag, rv, hdot, dh0, a):
    """``a[rv] += A_G[:, rv]⁻¹ (ḣ − ḣ₀)``: the root accelerations that make the model's momentum rate
    ``A_G a + Ȧ_G v`` (``ḣ₀`` at the current ``a``) equal ``ḣ`` (module docstring, step 7); in place."""
    n = rv.shape[0]
    A = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            A[i, j] = Ag[i, rv[j]]
    x = _lu_solve(A, hdot - dh0)
    for j in range(n):
        a[rv[j]] += x[j]


@njit(**_JIT)
def _kalman_update(F, K, x, y):
    """One step of a steady-state Kalman filter, in place, per channel ``c``: ``x⁻ = F x[:, c]``,
    ``x[:, c] = x⁻ + K[:, c] (y[c] − x⁻[0])`` (``x``, ``K``: (3, channels))."""
    for c in range(x.shape[1]):
        x0, x1, x2 = x[0, c], x[1, c], x[2, c]
        p0 = F[0, 0] * x0 + F[0, 1] * x1 + F[0, 2] * x2
        p1 = F[1, 0] * x0 + F[1, 1] * x1 + F[1, 2] * x2
        p2 = F[2, 0] * x0 + F[2, 1] * x1 + F[2, 2] * x2
        e = y[c] - p0
        x[0, c] = p0 + K[0, c] * e
        x[1, c] = p1 + K[1, c] * e
        x[2, c] = p2 + K[2, c] * e


# ---------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class ImuMount:
    """Where the IMU is: ``body`` (a body frame of the model), its axes (``rotation``: columns = IMU axes
    in the body frame) and origin (``position``, m, body frame)."""

    body: str
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        R = np.asarray(self.rotation, float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError(f"IMU mount rotation must be a rotation matrix, got {R.tolist()}")
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "position", np.asarray(self.position, float).reshape(3))

    @property
    def placement(self) -> pin.SE3:
        return pin.SE3(self.rotation, self.position)


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample: orientation of the IMU frame in the world (quaternion x, y, z, w, or a 3×3 matrix),
    ``gyro`` (rad/s) and ``accel`` (specific force, m/s², None when there is no accelerometer), IMU frame."""

    orientation: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray | None = None

    def rotation(self) -> np.ndarray:
        o = np.asarray(self.orientation, float)
        if o.shape == (3, 3):
            return o
        R = np.empty((3, 3))
        if o.shape != (4,) or not _quaternion_matrix(o, R):
            raise InputError(f"IMU orientation must be a quaternion (x, y, z, w) or a 3x3 matrix, got {o.tolist()}")
        return R


@dataclass(frozen=True)
class SensorNoise:
    """White-noise standard deviations of the sensors (datasheet values): what :func:`synthesise` adds,
    and what :class:`ImuStateObserver` assumes when it sets its bandwidths.

    Attributes:
        encoder: rad (0.1°). encoder_velocity: rad/s. gyro: rad/s. accel: m/s².
        orientation: rad, per axis, of the IMU's attitude estimate.
    """

    encoder: float = float(np.deg2rad(0.1))
    encoder_velocity: float = 0.01
    gyro: float = 0.01
    accel: float = 0.05
    orientation: float = float(np.deg2rad(0.1))


@dataclass(frozen=True)
class ObserverConfig:
    """Options of :class:`ImuStateObserver` (module docstring).

    Attributes:
        acceleration: reference point of the linear momentum: ``"imu"`` (its acceleration from the
            accelerometer) or ``"no_slip"`` (the lower foot's lowest sole point moves with the ground).
        velocity: base linear velocity from ``"no_slip"`` or ``"imu"`` (leaky integration).
        angle_cutoff: Hz, bandwidth of the filter on encoder angles (used when no encoder velocities are given).
        velocity_cutoff: Hz, bandwidth of the filter that differentiates encoder velocities (joint accelerations).
        momentum_cutoff: Hz, bandwidth of the filter that differentiates the centroidal momentum: the prior
            of the adaptive bandwidth, or the fixed one (``adapt=False``). Without encoder velocities the
            momentum is differentiated at ``angle_cutoff``.
        adapt: set each momentum component's bandwidth from the sensor noise and its measured spectrum
            (:class:`AdaptiveDifferentiator`).
        adapt_time: s, averaging time of that spectrum: one stride, the period of a gait's spectrum.
        noise: the sensors' noise (datasheet values) the adaptive bandwidth assumes.
        leak: s, time constant pulling the integrated velocity to the no-slip one (``velocity="imu"``).
        ground_velocity: m/s, world velocity of the ground surface under the feet (a treadmill belt;
            default 0), for the no-slip velocity and the odometry.
    """

    acceleration: str = "imu"
    velocity: str = "no_slip"
    angle_cutoff: float = 10.0
    velocity_cutoff: float = 20.0
    momentum_cutoff: float = 20.0
    adapt: bool = True
    adapt_time: float = 1.0
    noise: SensorNoise = field(default_factory=SensorNoise)
    leak: float = 0.5
    ground_velocity: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.acceleration not in ("imu", "no_slip"):
            raise InputError(f"acceleration must be 'imu' or 'no_slip', got {self.acceleration!r}")
        if self.velocity not in ("no_slip", "imu"):
            raise InputError(f"velocity must be 'no_slip' or 'imu', got {self.velocity!r}")
        cut = [self.angle_cutoff, self.velocity_cutoff, self.momentum_cutoff]
        if not all(c > 0 for c in cut) or not self.leak > 0 or not self.adapt_time > 0:
            raise InputError(f"cut-offs, adapt_time and leak must be positive: {self}")
        if np.asarray(self.ground_velocity, float).shape != (3,):
            raise InputError(f"ground_velocity must be 3 numbers, got {self.ground_velocity!r}")


@dataclass(frozen=True)
class ObservedState:
    """The observer's output for one sample: Pinocchio ``q, v, a``, coordinates ``c`` (None for free-flyer
    models), the base body's world pose (``base_rotation``, ``base_position``; :attr:`base` as an SE3), and
    which foot anchored it."""

    time: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    c: np.ndarray | None
    base_rotation: np.ndarray
    base_position: np.ndarray
    anchor: str

    @property
    def base(self) -> pin.SE3:
        """The base body's world pose (made on access: a control tick need not pay for it)."""
        return pin.SE3(self.base_rotation, self.base_position)


# ---------------------------------------------------------------------------- causal filters
def _white_jerk(dt: float, cutoff_hz: float):
    """Transition matrix and steady-state Kalman gains of the white-jerk filter (:class:`KalmanDifferentiator`)."""
    from scipy.linalg import solve_discrete_are

    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    q = dt * (2.0 * np.pi * cutoff_hz) ** 6
    Q = q * np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6], [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                      [dt ** 3 / 6, dt ** 2 / 2, dt]])
    H = np.array([[1.0, 0.0, 0.0]])
    P = solve_discrete_are(F.T, H.T, Q, np.array([[1.0]]))
    return F, (P @ H.T / (H @ P @ H.T + 1.0))[:, 0]


class KalmanDifferentiator:
    """Causal estimate of a signal and its first two derivatives from noisy samples, per channel.

    A steady-state Kalman filter on the state ``(x, ẋ, ẍ)`` with a white-jerk process model
    (``x⃛`` white, spectral density ``S_j``) and white measurement noise of variance ``σ²``; its
    bandwidth is ``f_c = (S_j / (σ² dt))^(1/6) / 2π``, the only parameter (the gains depend on the
    ratio alone): the frequency at which the model's signal spectrum ``S_j / ω⁶`` falls to the
    noise's ``σ² dt``. The gains come from the discrete Riccati equation, once. The first sample
    initialises the value with zero derivatives (or ``rate``, if given).
    """

    def __init__(self, channels: int, dt: float, cutoff_hz: float):
        if not (cutoff_hz > 0 and dt > 0):
            raise InputError(f"cut-off and sample period must be positive, got {cutoff_hz!r}, {dt!r}")
        self.F, self.K = _white_jerk(dt, cutoff_hz)
        self.channels = int(channels)
        self._K_channels = np.ascontiguousarray(np.repeat(self.K[:, None], self.channels, 1))  # (3, channels)
        self.x = None

    def reset(self):
        self.x = None

    def _start(self, y, rate):
        self.x = np.zeros((3, self.channels))
        self.x[0] = y
        if rate is not None:
            self.x[1] = rate
        return self.x.copy()

    def push(self, y, rate=None) -> np.ndarray:
        """Add a sample (channels,); return (3, channels): value, rate, acceleration."""
        y = np.asarray(y, float)
        if self.x is None:
            return self._start(y, rate)
        _kalman_update(self.F, self._K_channels, self.x, y)
        return self.x.copy()


@njit(cache=True, error_model="numpy", nogil=True)
def _band_power(y, y0, sos, zi, power, weight):
    """One sample ``y − y0`` (channels,) through the band-pass biquads ``sos`` (transposed direct form II,
    state ``zi`` (sections, 2, channels)); then ``power += weight (band² − power)`` when ``weight > 0``.
    Compiled: per channel and section it is a handful of flops, as NumPy calls ~100× that in overhead."""
    for ch in range(y.shape[0]):
        band = y[ch] - y0[ch]
        for k in range(sos.shape[0]):
            out = sos[k, 0] * band + zi[k, 0, ch]
            zi[k, 0, ch] = sos[k, 1] * band - sos[k, 4] * out + zi[k, 1, ch]
            zi[k, 1, ch] = sos[k, 2] * band - sos[k, 5] * out
            band = out
        if weight > 0:
            power[ch] += weight * (band * band - power[ch])


@njit(**_JIT)
def _kalman_bandwidths(power, sigma, c_noise, c_signal, dt, prior, f_min, f_max):
    """Per channel, the white-jerk bandwidth ``f_c = (S / (σ² dt))^(1/6) / 2π`` with ``S = max(P − c_noise σ², 0)
    / c_signal`` (:class:`AdaptiveDifferentiator`), kept in ``[f_min, f_max]``; ``prior`` where it is undefined
    (``0/0``), ``f_max`` where infinite (``σ = 0``)."""
    out = np.empty(power.shape[0])
    for c in range(power.shape[0]):
        var = sigma[c] * sigma[c]
        S = max(power[c] - c_noise * var, 0.0) / c_signal
        f = (S / (var * dt)) ** (1.0 / 6.0) / (2.0 * np.pi)
        if np.isnan(f):
            f = prior
        out[c] = min(max(f, f_min), f_max)
    return out


@njit(**_JIT)
def _interpolated_gains(cutoff, log_grid, gains):
    """Kalman gains (3, channels) of the bandwidths ``cutoff``, interpolated in log f from the table
    ``gains`` (grid points, 3) computed on ``log_grid``."""
    lf = np.log(cutoff)
    K = np.empty((3, cutoff.shape[0]))
    for j in range(3):
        K[j] = np.interp(lf, log_grid, np.ascontiguousarray(gains[:, j]))
    return K


@njit(**_JIT)
def _band_power_kalman(y, y0, sos, zi, power, weight, F, K, x):
    """:func:`_band_power` then :func:`_kalman_update` (a sample whose bandwidths do not change), one call."""
    _band_power(y, y0, sos, zi, power, weight)
    _kalman_update(F, K, x, y)


class AdaptiveDifferentiator(KalmanDifferentiator):
    """:class:`KalmanDifferentiator` whose bandwidth, per channel, is set by the channel's noise and spectrum.

    The white-jerk filter is the optimal one when the signal's spectrum is ``S / ω⁶`` and the noise
    is white, and its bandwidth is then the frequency where the two spectra cross,
    ``f_c = (S / (σ² dt))^(1/6) / 2π``. With ``σ`` known (given each sample: the sensors' datasheet
    noise carried to the channel), only ``S`` is unknown. It is measured where the signal is well
    above the noise, in the band ``[0.4, 0.8] f_0`` below the prior bandwidth ``f_0`` (there the
    prior's signal spectrum is 4 to 250 times the noise's): the mean square ``P`` of the
    measurements through a 4th-order Butterworth band-pass (the lowest order whose skirt falls
    faster than ``ω⁻⁶`` rises, so that the stride harmonics do not leak in) gives
    ``S = (P − σ² Σh²) / ∫|H|² ω⁻⁶``. The sixth root makes ``f_c`` insensitive to that estimate (a
    factor 2 on ``S`` is 12 % on ``f_c``).

    * ``P`` is the running mean over ``adapt_time`` (all samples until then), started once the
      band-pass has settled (two periods of the band's lower edge); until then ``f_c = f_0``;
    * ``f_c`` is kept in ``[0.4 f_0, min(5 f_0, 0.1 / dt)]``: the band cannot see a crossover below
      it, and a white-jerk filter needs its bandwidth well below the sampling rate;
    * the gains are interpolated (in log ``f_c``) from a table computed once.

    Args:
        channels: number of channels.
        dt: sample period (s).
        prior_hz: ``f_0``, the bandwidth before the spectrum is known, and the one kept when ``push``
            gets no ``sigma``.
        adapt_time: s, averaging time of the band power.

    Attributes:
        cutoff: (channels,) the current bandwidths, Hz.
    """

    def __init__(self, channels: int, dt: float, prior_hz: float, adapt_time: float):
        from scipy.signal import butter, sosfreqz

        super().__init__(channels, dt, prior_hz)
        if not adapt_time > 0:
            raise InputError(f"adapt_time must be positive, got {adapt_time!r}")
        self.dt, self.prior, self.adapt_time = float(dt), float(prior_hz), float(adapt_time)
        lo, hi = 0.4 * prior_hz, 0.8 * prior_hz
        self.f_min, self.f_max = lo, max(hi, min(5.0 * prior_hz, 0.1 / dt))
        self._log_grid = np.log(np.geomspace(self.f_min, self.f_max, 160))
        self._gains = np.array([_white_jerk(dt, f)[1] for f in np.exp(self._log_grid)])
        self._sos = butter(4, [lo, hi], btype="band", fs=1.0 / dt, output="sos")
        w, h = sosfreqz(self._sos, worN=1 << 16, fs=1.0 / dt)
        h2, df = np.abs(h[1:]) ** 2, w[1] - w[0]
        self._c_signal = 2.0 * df * np.sum(h2 / (2.0 * np.pi * w[1:]) ** 6)  # band mean square per unit S
        self._c_noise = 2.0 * df * dt * np.sum(h2)  # band mean square per unit σ² (= Σh²)
        self._settle = 2.0 / lo
        self.cutoff = np.full(self.channels, self.prior)
        self._K = self._K_cutoff = None

    def reset(self):
        super().reset()
        self.cutoff = np.full(self.channels, self.prior)
        self._K = self._K_cutoff = None

    def push(self, y, sigma=None, rate=None) -> np.ndarray:  # type: ignore[override]  # sigma 2nd, as called
        """Add a sample (channels,) with each channel's noise standard deviation (None: keep the
        bandwidths); return (3, channels): value, rate, acceleration. ``rate``: initial rate (first sample)."""
        y = np.asarray(y, float)
        if self.x is None:
            self._y0, self._zi = y.copy(), np.zeros((self._sos.shape[0], 2, self.channels))
            self._power, self._n = np.zeros(self.channels), 0
            return self._start(y, rate)
        self._n += 1
        t = self._n * self.dt - self._settle  # time the band power has been averaged
        weight = self.dt / min(t, self.adapt_time) if t > 0 else 0.0
        if t > 0 and sigma is not None:  # this sample's band power, then the bandwidths and their gains
            _band_power(y, self._y0, self._sos, self._zi, self._power, weight)
            self.cutoff = _kalman_bandwidths(self._power, np.asarray(sigma, float), self._c_noise, self._c_signal,
                                             self.dt, self.prior, self.f_min, self.f_max)
            self._K = _interpolated_gains(self.cutoff, self._log_grid, self._gains)
            self._K_cutoff = self.cutoff
            _kalman_update(self.F, self._K, self.x, y)
        else:
            if self._K is None or self._K_cutoff is not self.cutoff:  # gains of the current bandwidths
                self._K = _interpolated_gains(self.cutoff, self._log_grid, self._gains)
                self._K_cutoff = self.cutoff
            _band_power_kalman(y, self._y0, self._sos, self._zi, self._power, weight, self.F, self._K, self.x)
        return self.x.copy()


# ---------------------------------------------------------------------------- model roots
class _Root:
    """How the base body's motion enters ``q, v, a`` for one kind of model."""

    base_frame: int
    encoder_names: tuple[str, ...]
    root_v: np.ndarray  #: indices in ``v`` of the root's six velocities

    def set_joints(self, th, thd, thdd):
        raise NotImplementedError

    def angular_rate_map(self) -> np.ndarray:
        """``∂v[root_v] / ∂ω_b`` (6, 3) at the last :meth:`set_base` pose: how the base's body-frame angular
        velocity enters the root velocities."""
        raise NotImplementedError

    def encoder_rate_map(self) -> np.ndarray:
        """``∂v / ∂(encoder velocities)`` (nv, n_encoders) at the last pose (base rates held)."""
        raise NotImplementedError

    def set_base(self, R, p, v_w, w_b, a_w, al_b):
        """Fill the root from the base body's pose, world linear velocity/classical acceleration of its
        origin and body-frame angular velocity/acceleration; returns ``(q, v, a, c)``."""
        raise NotImplementedError


class _FreeFlyerRoot(_Root):
    def __init__(self, model: Model):
        pm = model.model
        if pm.joints[1].nq != 7:
            raise ModelError("a free-flyer model needs its free-flyer as joint 1", model.source)
        frames = [i for i, f in enumerate(pm.frames) if f.type == pin.FrameType.BODY and f.parentJoint == 1]
        if not frames or not pm.frames[frames[0]].placement.isIdentity(1e-12):
            raise ModelError("the free-flyer model's root body frame must coincide with its root joint", model.source)
        self.base_frame = frames[0]
        bad = [n for j, n in zip(pm.joints[2:], pm.names[2:]) if j.nq != 1 or j.nv != 1]
        if bad:
            raise ModelError(f"encoders need 1-DoF joints below the root; not: {', '.join(bad)}", model.source)
        self.encoder_names = tuple(pm.names[2:])
        self.q, self.v, self.a = pin.neutral(pm), np.zeros(pm.nv), np.zeros(pm.nv)
        self.root_v = np.arange(6)
        self._rates = np.vstack([np.zeros((6, pm.nv - 6)), np.eye(pm.nv - 6)])
        self._angular = np.vstack([np.zeros((3, 3)), np.eye(3)])

    def set_joints(self, th, thd, thdd):
        self.q[7:], self.v[6:], self.a[6:] = th, thd, thdd

    def angular_rate_map(self):
        return self._angular

    def encoder_rate_map(self):
        return self._rates

    def set_base(self, R, p, v_w, w_b, a_w, al_b):
        _free_flyer_root(R, p, v_w, w_b, a_w, al_b, self.q, self.v, self.a)
        return self.q.copy(), self.v.copy(), self.a.copy(), None


class _ChainRoot(_Root):
    """Converted OpenSim models: the base body hangs from the ground by a chain of six 1-DoF joints
    (pelvis_tx/ty/tz, pelvis_tilt/list/rotation), identity-mapped from their coordinates."""

    def __init__(self, model: Model, base_body: str | None):
        pm, cm = model.model, model.cmap
        assert cm is not None  # an OpenSim model (checked by the caller)
        self.model, self.pm, self.data = model, pm, pm.createData()
        if base_body is None:
            j = next((j for j in range(1, pm.njoints) if pm.inertias[j].mass > 0), None)
            if j is None:
                raise ModelError("no body with mass in the model", model.source)
            fid = next(i for i, f in enumerate(pm.frames) if f.type == pin.FrameType.BODY and f.parentJoint == j)
        else:
            if not pm.existFrame(base_body):
                raise ModelError(f"no body {base_body!r}", model.source)
            fid = pm.getFrameId(base_body)
        self.base_frame = fid
        jb = pm.frames[fid].parentJoint
        root = list(pm.supports[jb])[1:]
        if len(root) != 6:
            raise ModelError(f"the base body {pm.frames[fid].name!r} must hang from the ground by six 1-DoF joints, "
                             f"found {len(root)}", model.source)
        names = cm.joint_names
        self.root_coords = []
        for j in root:
            k = names.index(pm.names[j])
            fn = cm.functions[k]
            if not (isinstance(fn, Linear) and fn.is_identity):
                raise ModelError(f"root joint {pm.names[j]!r} is not identity-mapped from a coordinate", model.source)
            self.root_coords.append(int(cm.source[k]))
        others = [k for k, (s, j) in enumerate(zip(cm.source, names)) if s in self.root_coords and pm.getJointId(j) not in root]
        if others:
            raise ModelError("root coordinates also drive joints below the base body", model.source)
        self.root_q = np.array([pm.joints[j].idx_q for j in root])
        self.root_v = np.array([pm.joints[j].idx_v for j in root])
        self.enc = [k for k in range(cm.nc) if k not in self.root_coords]
        self.encoder_names = tuple(cm.coordinates[k] for k in self.enc)
        self.c = cm.defaults.copy()
        self.cd, self.cdd = np.zeros(cm.nc), np.zeros(cm.nc)
        self.q, self.v, self.a = cm.map(self.c, self.cd, self.cdd)

    def set_joints(self, th, thd, thdd):
        cm = self.model.cmap
        self.c[self.enc], self.cd[self.enc], self.cdd[self.enc] = th, thd, thdd
        q, v, a = cm.map(self.c, self.cd, self.cdd)
        keep_q, keep_v = self.q[self.root_q], self.v[self.root_v]
        self.q, self.v, self.a = np.array(q, float), np.array(v, float), np.array(a, float)
        self.q[self.root_q], self.v[self.root_v] = keep_q, keep_v

    def _jacobian(self):
        J = pin.computeFrameJacobian(self.pm, self.data, self.q, self.base_frame, pin.ReferenceFrame.LOCAL)
        return J[:, self.root_v]

    def angular_rate_map(self):
        return np.linalg.solve(self._jacobian(), np.vstack([np.zeros((3, 3)), np.eye(3)]))

    def encoder_rate_map(self):
        return self.model.cmap.jacobian(self.c)[:, self.enc]

    def set_base(self, R, p, v_w, w_b, a_w, al_b):
        pm, data, fid = self.pm, self.data, self.base_frame
        target = pin.SE3(R, np.asarray(p, float))
        for _ in range(20):
            pin.framesForwardKinematics(pm, data, self.q)
            err = pin.log6(data.oMf[fid].actInv(target)).vector
            if np.linalg.norm(err) < 1e-12:
                break
            self.q[self.root_q] += _lu_solve(self._jacobian(), err)
        else:
            raise ModelError("cannot place the base body: the root chain is singular at this orientation", self.model.source)
        J = self._jacobian()
        vb = R.T @ v_w
        V = np.concatenate([vb, w_b])
        self.v[self.root_v] = _lu_solve(J, V)
        self.a[self.root_v] = 0.0
        pin.forwardKinematics(pm, data, self.q, self.v, self.a)
        A0 = pin.getFrameAcceleration(pm, data, fid, pin.ReferenceFrame.LOCAL).vector
        A = np.concatenate([R.T @ a_w - _cross(w_b, vb), al_b])
        self.a[self.root_v] = _lu_solve(J, A - A0)
        rc = self.root_coords
        self.c[rc], self.cd[rc], self.cdd[rc] = self.q[self.root_q], self.v[self.root_v], self.a[self.root_v]
        return self.q.copy(), self.v.copy(), self.a.copy(), self.c.copy()


# ---------------------------------------------------------------------------- observer
class ImuStateObserver:
    """Causal state observer from encoders and one IMU (module docstring).

    Args:
        model: the :class:`Model` the estimator uses (free-flyer, or converted OpenSim with a 6-joint root).
        mount: the IMU's body and placement.
        dt: sample period (s); samples are taken as uniform.
        config: :class:`ObserverConfig`.
        base_position: initial world position of the base body's origin (only its horizontal part is used).
        base_body: the body whose pose the root coordinates set (converted models; default: the first
            body with mass, the pelvis).

    Attributes:
        encoder_names: order of the ``angles`` (and ``velocities``) arrays given to :meth:`update`.
        momentum_cutoff: Hz, the current bandwidth of each momentum component (linear x, y, z, then
            angular x, y, z, world axes), with encoder velocities; the prior until the spectrum is measured.
    """

    def __init__(self, model: Model, mount: ImuMount, dt: float, config: ObserverConfig | None = None,
                 base_position=None, base_body: str | None = None):
        self.model, self.mount, self.dt = model, mount, float(dt)
        if not self.dt > 0:
            raise InputError(f"sample period must be positive, got {dt!r}")
        self.config = config or ObserverConfig()
        pm = model.model
        self.pm, self.data = pm, pm.createData()
        self.root = _FreeFlyerRoot(model) if model.cmap is None else _ChainRoot(model, base_body)
        self.encoder_names = self.root.encoder_names
        if not pm.existFrame(mount.body):
            bodies = ", ".join(f.name for f in pm.frames if f.type == pin.FrameType.BODY)
            raise ModelError(f"IMU body {mount.body!r} is not a body of the model (bodies: {bodies})", model.source)
        fr = pm.frames[pm.getFrameId(mount.body)]
        self._imu_joint = fr.parentJoint
        self._imu_in_joint = fr.placement * mount.placement
        bf = pm.frames[self.root.base_frame]
        self._base_joint, self._base_in_joint = bf.parentJoint, bf.placement
        self._on_base = self._imu_joint == self._base_joint
        model.require_feet()
        self._feet = [model.feet["left"], model.feet["right"]]
        self._sole_j = [f.geometry.sole @ f.placement.rotation.T + f.placement.translation for f in self._feet]
        self.g = np.asarray(pm.gravity.linear, float).copy()
        self.up = model.up
        self.mass = float(sum(I.mass for I in pm.inertias))
        cfg = self.config
        self._nj = len(self.encoder_names)
        self._fit_q = KalmanDifferentiator(self._nj, self.dt, cfg.angle_cutoff)
        self._fit_v = KalmanDifferentiator(self._nj, self.dt, cfg.velocity_cutoff)
        self._fit_h = AdaptiveDifferentiator(6, self.dt, cfg.momentum_cutoff, cfg.adapt_time)
        self._fit_hq = KalmanDifferentiator(6, self.dt, cfg.angle_cutoff)  # without encoder velocities
        # without encoder velocities: the gyro and the reference velocity through the angles' filter too
        self._fit_wq = KalmanDifferentiator(3, self.dt, cfg.angle_cutoff)
        self._fit_rq = KalmanDifferentiator(3, self.dt, cfg.angle_cutoff)
        self._ground_v = np.asarray(cfg.ground_velocity, float)
        self._adapt_every = max(1, int(round(0.01 / self.dt)))  # samples between bandwidth updates
        # per-sample constants and buffers
        self._zero3 = np.zeros(3)
        self._rv = np.asarray(self.root.root_v, np.int64)
        if self._on_base:  # IMU axes in the base frame: fixed
            self._R_rel = np.ascontiguousarray(self._base_in_joint.rotation.T @ self._imu_in_joint.rotation)
        self._foot_joints = tuple(f.joint_id for f in self._feet)
        self._sole_pos = [np.empty_like(pj) for pj in self._sole_j]
        self._sole_vel = [np.empty_like(pj) for pj in self._sole_j]
        self._imu_point = np.ascontiguousarray(self._imu_in_joint.translation[None, :])
        self._imu_pos, self._imu_vel = np.empty((1, 3)), np.empty((1, 3))
        self._imu_in_base = np.ascontiguousarray((self._base_in_joint.inverse() * self._imu_in_joint).translation)
        self._y = np.empty(6)
        self._warm_up()
        self.reset(base_position)

    def _warm_up(self):
        """A few samples at the default pose (through one bandwidth update), then :meth:`reset` (by the
        caller): the compiled kernels are loaded (compiled, on their first use in an installation) at
        construction, not on a control loop's first ticks (~0.3 s). A failure here is left for the real
        samples to report."""
        self.reset()
        imu = ImuSample(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3), -self.g)
        th = np.zeros(self._nj)
        try:
            for _ in range(self._adapt_every + 1):  # through a bandwidth update
                self.update(th, imu, th)
        except (InputError, ModelError, np.linalg.LinAlgError, ValueError):
            pass
        _kalman_bandwidths(np.ones(6), np.ones(6), 1.0, 1.0, self.dt, 1.0, 0.5, 2.0)  # every ~10 ms only
        # the band power of a bandwidth update: only once the filter has settled (~0.26 s of samples)
        f = self._fit_h
        _band_power(np.zeros(f.channels), np.zeros(f.channels), f._sos, np.zeros((f._sos.shape[0], 2, f.channels)),
                    np.zeros(f.channels), 0.0)

    @property
    def momentum_cutoff(self) -> np.ndarray:
        return self._fit_h.cutoff.copy()

    def reset(self, base_position=None):
        """Forget the history; restart the odometry at ``base_position`` (horizontal part)."""
        for f in (self._fit_q, self._fit_v, self._fit_h, self._fit_hq, self._fit_wq, self._fit_rq):
            f.reset()
        self._int = {}
        self._ref, self._started, self._a_ref = None, False, np.zeros(3)
        self._samples = 0
        p = np.zeros(3) if base_position is None else np.asarray(base_position, float).reshape(3)
        self._p_h = p - (p @ self.up) * self.up
        self._v_w = None
        self._a_w = np.zeros(3)
        self._v_ref = np.zeros(3)
        self._R_prev = np.eye(3)

    # -------------------------------------------------------------- kinematic helpers
    def _fk(self, q, v, a=None):
        if a is None:
            pin.forwardKinematics(self.pm, self.data, q, v)
        else:
            pin.forwardKinematics(self.pm, self.data, q, v, a)

    def _point(self, jid, p_j, acc: bool):
        """World position, velocity (and classical acceleration) of points (K, 3) given in joint ``jid``'s frame."""
        d = self.data
        M, V = d.oMi[jid], d.v[jid]
        w, vl = V.angular, V.linear
        vel_l = vl + p_j @ _skew(w).T
        R = M.rotation
        pos = p_j @ R.T + M.translation
        if not acc:
            return pos, vel_l @ R.T, None
        A = d.a[jid]
        acc_l = A.linear + p_j @ _skew(A.angular).T + vel_l @ _skew(w).T
        return pos, vel_l @ R.T, acc_l @ R.T

    def _point_jacobian(self, q, jid, p_j):
        """World-axes Jacobian (3, nv) of the velocity of point ``p_j`` fixed in joint ``jid``'s frame."""
        J = pin.computeJointJacobian(self.pm, self.data, q, jid)  # LOCAL
        return _point_jacobian_world(J, self.data.oMi[jid].rotation, p_j)

    # -------------------------------------------------------------- one sample
    def update(self, angles, imu: ImuSample, velocities=None, time: float = float("nan")) -> ObservedState:
        """Advance by one sample.

        Args:
            angles: encoder coordinates, in :attr:`encoder_names` order (rad, or m for a prismatic one).
            imu: the IMU sample.
            velocities: encoder velocities in the same order, if the drives give them.
        """
        cfg, up, pm, d, z3 = self.config, self.up, self.pm, self.data, self._zero3
        angles = np.asarray(angles, float)
        if angles.shape != (self._nj,):
            raise InputError(f"expected {self._nj} encoder values ({', '.join(self.encoder_names[:4])}, ...), got {angles.shape}")
        # 1. joints: angles and rates as read, accelerations from the rates
        if velocities is None:
            th, thd, thdd = self._fit_q.push(angles)
        else:
            th, thd = angles, np.asarray(velocities, float)
            thdd = self._fit_v.push(thd)[1]
        root = self.root
        root.set_joints(th, thd, thdd)
        R_imu = imu.rotation()
        w_imu = np.asarray(imu.gyro, float)
        # 2. base orientation and angular velocity
        if self._on_base:
            R_rel, w_rel_b = self._R_rel, z3  # IMU axes in the base frame
        else:
            q, v, _, _ = root.set_base(self._R_prev, z3, z3, z3, z3, z3)
            self._fk(q, v)
            oMb = d.oMi[self._base_joint] * self._base_in_joint
            oMi = d.oMi[self._imu_joint] * self._imu_in_joint
            R_rel = oMb.rotation.T @ oMi.rotation
            w_imu_rel = self._imu_in_joint.actInv(d.v[self._imu_joint]).angular  # IMU frame, base still
            w_rel_b = R_rel @ w_imu_rel
        R_b, w_b = np.empty((3, 3)), np.empty(3)
        _base_rotation(R_imu, R_rel, w_imu, w_rel_b, R_b, w_b)
        if velocities is None:  # the joint rates come through the angles' filter: so does the base's
            w_b = self._filtered_rate(self._fit_wq, "gyro", w_b)
        self._R_prev = R_b
        # 3. the base at the origin, not translating (its origin's classical acceleration zero), in one
        #    Pinocchio pass: the soles' heights, the contact point and the IMU's velocity (with the base's
        #    translation velocity v_w every point's is + v_w), and the momentum rate ḣ₀ with the root
        #    accelerations zero, the same as the placed and translating base's (Galilean invariance: a
        #    constant-velocity translation changes neither m a_G nor the angular momentum about the CoM)
        q, v, a, _ = root.set_base(R_b, z3, z3, w_b, z3, z3)
        dh0 = pin.computeCentroidalMomentumTimeVariation(pm, d, q, v, a).vector.copy()
        oMi, vel = d.oMi, d.v
        (j0, j1), (P0, P1), (pos0, pos1), (vel0, vel1) = self._foot_joints, self._sole_j, self._sole_pos, self._sole_vel
        k, i_low, low = _lowest_sole_point(P0, oMi[j0].np, vel[j0].vector, pos0, vel0,
                                           P1, oMi[j1].np, vel[j1].vector, pos1, vel1, up)
        anchor = ("left", "right")[k]
        if cfg.acceleration == "imu" and self._on_base:  # the base rotates about its origin: R_b (ω_b × r)
            _rotating_point_velocity(R_b, w_b, self._imu_in_base, self._imu_vel[0])
        elif cfg.acceleration == "imu":
            j = self._imu_joint
            _points_motion(self._imu_point, oMi[j].np, vel[j].vector, up, self._imu_pos, self._imu_vel)
        v_contact = self._sole_vel[k][i_low]
        # 4. velocity: no slip, or integrated (the previous sample's base acceleration) and pulled to it;
        # 5. position: lowest sole point of the lower foot on the ground; horizontal odometry
        first = self._v_w is None
        v_w, p = np.empty(3), np.empty(3)
        _base_translation(self._ground_v, v_contact, z3 if first else self._v_w, self._a_w, first,
                          cfg.velocity == "imu", self.dt, cfg.leak, up, self.model.ground_height - low, self._p_h, v_w, p)
        self._v_w = v_w
        q, v, a, c = root.set_base(R_b, p, v_w, w_b, z3, z3)
        # 6. centroidal momentum from the measured rates, relative to the reference point r:
        #    y = A_G v − m (J_r v − v̂_r) (linear rows), J_r v the point's velocity from the rates
        Ag = pin.ccrba(pm, d, q, v)
        if cfg.acceleration == "imu":
            if imu.accel is None:
                raise InputError("acceleration='imu' needs the IMU's specific force (accel)")
            v_point = self._imu_vel[0]
            _imu_reference(R_imu, np.asarray(imu.accel, float), self.g, self.dt, self._started, self._a_ref, self._v_ref)
            a_ref = self._a_ref
        else:
            v_point = v_contact
            a_ref = z3
            if self._ref is not None and self._ref != (k, i_low):  # a new contact point: y must not jump
                kk, ii = self._ref
                self._v_ref = self._v_ref + v_contact - self._sole_vel[kk][ii]
            elif self._ref is None:
                self._v_ref = self._ground_v.copy()
            self._ref = (k, i_low)
        v_ref = self._v_ref
        if velocities is None and cfg.acceleration == "imu":
            v_ref = self._filtered_rate(self._fit_rq, "reference", v_ref.copy())
        y = self._y
        _momentum(Ag, v, self.mass, v_ref, v_point, v_w, y)
        # the bandwidths follow a band power averaged over adapt_time: updating them every ~10 ms is as
        # good as every sample, and spares the noise propagation in between
        self._samples += 1
        adapt_now = cfg.adapt and velocities is not None and self._samples % self._adapt_every == 0
        sigma = self._momentum_noise(q, Ag, k, i_low) if adapt_now else None
        fit = self._fit_hq if velocities is None else self._fit_h
        rate0 = np.concatenate([self.mass * a_ref, z3]) if fit.x is None else None  # first sample
        if velocities is None:  # every rate is the angles' filter's: one bandwidth throughout
            hdot = fit.push(y, rate0)[1]
        else:
            hdot = self._fit_h.push(y, sigma, rate0)[1]  # fit is _fit_h here
        # 7. the six root accelerations that give the model this momentum rate
        _root_accelerations(Ag, self._rv, hdot, dh0, a)
        self._started = True
        if cfg.velocity == "imu":
            self._fk(q, v, a)
            self._a_w = self._point(self._base_joint, self._base_in_joint.translation[None, :], True)[2][0]
        return ObservedState(float(time), q, v, a, c, R_b, p, anchor)

    def _filtered_rate(self, fit: KalmanDifferentiator, name: str, rate):
        """``rate`` through the transfer function that ``fit`` has from an angle to its rate: ``fit``'s rate
        output on the running (trapezoidal) integral of ``rate``, kept with the last rate in ``self._int[name]``."""
        total, last = self._int.get(name, (np.zeros(3), None))
        if last is not None:
            total = total + 0.5 * (rate + last) * self.dt
        self._int[name] = (total, rate)
        return fit.push(total, rate)[1]

    def _momentum_noise(self, q, Ag, k, i_low) -> np.ndarray:
        """Standard deviation (6,) that the encoder-velocity and gyro noise of ``config.noise`` put on
        ``y = W v + (m v̂_r, 0)``, ``W = A_G − (m J_r, 0)`` (white, per sample; ``J_r``: the reference
        point's Jacobian, the IMU's or the contact point ``(k, i_low)``'s). The accelerometer's part, a
        random walk in ``y``, is left out (its spectrum is below a sixth of the rates' above 10 Hz on
        gait2354), and so is the encoder noise that enters the base rate when the IMU is not on the base body."""
        if self.config.acceleration == "imu":
            J_r = self._point_jacobian(q, self._imu_joint, self._imu_in_joint.translation)
        else:
            J_r = self._point_jacobian(q, self._feet[k].joint_id, self._sole_j[k][i_low])
        n = self.config.noise
        return _momentum_noise_std(Ag, J_r, self.mass, self.root.encoder_rate_map(), self._rv,
                                   self.root.angular_rate_map(), float(n.encoder_velocity), float(n.gyro))


# ---------------------------------------------------------------------------- synthesis
@dataclass(frozen=True)
class SensorLog:
    """Synthesised controller signals over a motion (arrays with a leading sample axis).

    ``base_position`` is the true world position of the base body's origin (for checks and the
    odometry's start only; the observer never sees it after the first sample)."""

    time: np.ndarray
    encoder_names: tuple[str, ...]
    angles: np.ndarray
    velocities: np.ndarray
    orientation: np.ndarray  #: (N, 4) quaternion x, y, z, w
    gyro: np.ndarray
    accel: np.ndarray
    base_position: np.ndarray
    mount: ImuMount

    def __len__(self):
        return len(self.time)

    def imu(self, i: int, accel: bool = True) -> ImuSample:
        return ImuSample(self.orientation[i], self.gyro[i], self.accel[i] if accel else None)


def encoder_names(model: Model) -> tuple[str, ...]:
    """The coordinates a controller's encoders read on ``model`` (all but the root's)."""
    return (_FreeFlyerRoot(model) if model.cmap is None else _ChainRoot(model, None)).encoder_names


def synthesise(model: Model, state, mount: ImuMount, noise: SensorNoise | None = None, seed: int = 0) -> SensorLog:
    """Encoder and IMU signals of a known motion, with noise (``SensorNoise(0, 0, 0, 0, 0)``: exact).

    Args:
        state: object with ``time, q, v, a`` (and ``c, cd`` for converted models), e.g. a MotionState.
    """
    noise = SensorNoise() if noise is None else noise
    rng = np.random.default_rng(seed)
    pm = model.model
    data = pm.createData()
    root = _FreeFlyerRoot(model) if model.cmap is None else _ChainRoot(model, None)
    names = root.encoder_names
    n = len(state.time)
    if model.cmap is None:
        iq = [pm.joints[pm.getJointId(nm)].idx_q for nm in names]
        iv = [pm.joints[pm.getJointId(nm)].idx_v for nm in names]
        ang, vel = np.asarray(state.q)[:, iq], np.asarray(state.v)[:, iv]
    else:
        idx = [model.cmap.index(nm) for nm in names]
        ang, vel = np.asarray(state.c)[:, idx], np.asarray(state.cd)[:, idx]
    fr = pm.frames[pm.getFrameId(mount.body)]
    jid, M = fr.parentJoint, fr.placement * mount.placement
    bf = pm.frames[root.base_frame]
    quat, gyro, acc, base = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    g = pm.gravity.linear
    for i in range(n):
        pin.forwardKinematics(pm, data, state.q[i], state.v[i], state.a[i])
        oM = data.oMi[jid] * M
        V = M.actInv(data.v[jid])
        A = M.actInv(data.a[jid])
        R = oM.rotation
        gyro[i] = V.angular
        acc[i] = A.linear + _cross(V.angular, V.linear) - R.T @ g
        Rn = R @ pin.exp3(rng.normal(0.0, noise.orientation, 3)) if noise.orientation > 0 else R
        quat[i] = pin.Quaternion(Rn).coeffs()
        base[i] = (data.oMi[bf.parentJoint] * bf.placement).translation
    return SensorLog(np.asarray(state.time, float), tuple(names),
                     ang + rng.normal(0.0, noise.encoder, ang.shape),
                     vel + rng.normal(0.0, noise.encoder_velocity, vel.shape), quat,
                     gyro + rng.normal(0.0, noise.gyro, gyro.shape),
                     acc + rng.normal(0.0, noise.accel, acc.shape), base, mount)
