"""Load distributors: the total ground wrench and the model state → one wrench per foot.

Every method of the comparison study (docs/comparison.md) is a *distributor*:
an object with ``distribute(ctx) -> FootWrenches``. The context ``ctx``
(:class:`Context`) holds the total ground wrench — force ``f`` and moment
``τ_O`` about the world origin — and the model-state quantities a method may use:
each foot's joint Jacobian, sole polygon, heel and toe, the energy selection
``G``, the inverse-dynamics torques ``tau0``, the support state, the time and,
for offline methods, the double-support phase the frame belongs to.

The total wrench comes either from the kinematics (:func:`contexts_from_kinematics`,
the estimator's §1) or from a measured combined force plate
(:func:`contexts_from_wrench` with :func:`cfmest.app.compare.combined_wrench`; "split mode"),
which isolates the distribution error from the kinematics error.

All methods share the support state (docs/method.md §3) and what happens outside
double support, exactly as :class:`~cfmest.estimator.Estimator` does: single
support puts the whole wrench on the stance foot at its centre of pressure with
a free moment (exact), flight puts nothing anywhere. They differ only in double
support:

``ddcs``
    DDCS + minimum energy (Li et al. 2023; docs/method.md §4–5), the estimator's
    own double-support solution. With a measured total it runs on that wrench
    (its central axis, subpoint and support state come from it).
``linear``
    Linear CoM–ankle distribution, the simplified planar approach: each foot
    carries ``s_i f`` with ``s_L = clip(((a_R − c)·e)/|a_R − a_L|, 0, 1)``,
    ``s_R = 1 − s_L``, where ``a_L, a_R`` are the two ankles (foot joint
    origins) and ``c`` the centre of mass, projected on the ground, and
    ``e = (a_R − a_L)/|a_R − a_L|``. Every force component is split the same way.
``sta``
    Smooth transition assumption (Ren, Jones & Howard 2008; used by Karatsidis
    et al. 2017), see :class:`SmoothTransitionDistributor`. **Offline**: it
    needs the duration of each double-support phase.
``qp``
    Full-wrench quadratic programme, see :class:`QPDistributor`.
``minnorm``
    Minimum-norm split: the pseudo-inverse of the six balance equations, with
    each foot's wrench as force and moment about its sole-polygon centroid; the
    naive floor (no unilaterality, no CoP or friction limits).

The force-sharing methods (``linear``, ``sta``) prescribe forces only. Their
centres of pressure are *completed* (:func:`complete_cops`): from a nominal point
per foot, the least total shift in the ground plane that balances the horizontal
moment exactly, and the vertical moment left over as free moments shared like
the vertical force. So every method's feet reproduce the total wrench (the DDCS
up to its reported residual ``T_X X``, docs/method.md §4).

Results (:class:`Distribution`) use the arrays of :class:`~cfmest.estimator.Estimate`
(force ``(N, 2, 3)``, cop, free_moment; index 0 left, 1 right) so that
:mod:`cfmest.app.metrics` applies unchanged, and :meth:`Distribution.to_estimate`
makes a full :class:`~cfmest.estimator.Estimate` for the estimate's output files.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from ..method.kernel import central_axis, foot_in_world, polygon, wrench_at_cop
from ..errors import InputError
from ..method.support import Support

LEFT, RIGHT = 0, 1
SIDES = ("left", "right")

try:  # the QP solver is optional: cfmest imports without it, the "qp" method needs it
    from proxsuite import proxqp as _proxqp
except ImportError:  # pragma: no cover - exercised only where proxsuite is absent
    _proxqp = None


def qp_available() -> bool:
    """Whether the QP solver (proxsuite) is installed."""
    return _proxqp is not None


# ---------------------------------------------------------------------- data
@dataclass(frozen=True)
class FootState:
    """One foot in one frame, world frame.

    Attributes:
        J: (6, nv) world-aligned Jacobian of the foot joint at its origin (linear rows first).
        origin: (3,) foot joint origin (the "ankle" of the linear method).
        heel, toe: (3,) heel and toe projected on the ground.
        sole: (K, 3) sole points.
        hull: (P, 2) counter-clockwise convex hull of the projected sole points, in
            ground-plane coordinates (:attr:`Context.basis`).
        low: the lowest sole point is within the contact height.
    """

    J: np.ndarray
    origin: np.ndarray
    heel: np.ndarray
    toe: np.ndarray
    sole: np.ndarray
    hull: np.ndarray
    low: bool


@dataclass(frozen=True)
class Phase:
    """The double-support phase a frame belongs to (offline: known only once it has ended).

    Attributes:
        start: time of its first frame (s).
        duration: ``T_ds`` (s), from its first frame to the first frame after it.
        trailing: index of the trailing foot (the one that carried the load before).
        start_force: (3,) total force at its first frame (N).
        complete: False when the phase touches either end of the record (``start`` or
            ``duration`` then only bound the true values).
    """

    start: float
    duration: float
    trailing: int
    start_force: np.ndarray
    complete: bool


@dataclass(frozen=True)
class Context:
    """What a distributor may use in one frame.

    Attributes:
        index, time: frame number and time (s).
        state: support state (kinematic gating + the subpoint of this context's total wrench).
        force: (3,) total ground force (N). moment: (3,) its moment about the world origin (N·m).
        com: (3,) centre of mass (m).
        feet: left and right :class:`FootState` (None for an invalid frame).
        G: (nsel, nv) energy selection; tau0: (nv,) inverse-dynamics torques with no ground load;
        weights: (nsel,) energy weights. up, h: ground normal and height; basis: (2, 3) ground axes.
        c: model coordinates (None for free-flyer models).
        phase: double-support phase (None outside double support).
    """

    index: int
    time: float
    state: Support
    force: np.ndarray
    moment: np.ndarray
    com: np.ndarray
    feet: tuple | None
    G: np.ndarray | None
    tau0: np.ndarray | None
    weights: np.ndarray
    up: np.ndarray
    h: float
    basis: np.ndarray
    c: np.ndarray | None = None
    phase: Phase | None = None
    _frame: object = field(default=None, repr=False, compare=False)  #: the estimator's prepared frame

    def total_cop(self) -> np.ndarray:
        """Centre of pressure of the total wrench on the ground (its subpoint), (3,)."""
        e1, e2 = self.basis
        _, _, _, sx, sy = central_axis(_t3(self.force), _t3(self.moment), (0.0, 0.0, 0.0), _t3(self.up), float(self.h),
                                       _t3(e1), _t3(e2))
        return sx * e1 + sy * e2 + self.h * self.up

    def centroid(self, i: int) -> np.ndarray:
        """Centroid of foot ``i``'s sole polygon on the ground, (3,)."""
        hull = self.feet[i].hull
        return self.basis.T @ hull.mean(axis=0) + self.h * self.up

    def torques(self, w: "FootWrenches") -> np.ndarray:
        """Generalised forces ``tau0 − Σ J_vᵀ f + J_ωᵀ((p − o) × f + τ_free)`` with these loads, (nv,)."""
        tau = self.tau0.copy()
        for i, ft in enumerate(self.feet):
            f = w.force[i]
            if not np.any(f) and not np.any(w.free_moment[i]):
                continue
            p = np.nan_to_num(w.cop[i]) if np.any(f) else ft.origin
            moment = np.cross(p - ft.origin, f) + w.free_moment[i]
            tau -= ft.J[:3].T @ f + ft.J[3:].T @ moment
        return tau

    def energy(self, w: "FootWrenches") -> float:
        """The estimator's energy ``Σ w_i τ_i²`` of the selected joint torques with these loads."""
        t = self.G @ self.torques(w)
        return float(np.sum(self.weights * t * t))


@dataclass(frozen=True)
class FootWrenches:
    """The two feet's loads in one frame (index 0 left, 1 right), as in :class:`~cfmest.estimator.FrameEstimate`.

    Attributes:
        force: (2, 3) N. cop: (2, 3) m on the ground (NaN for an unloaded foot).
        free_moment: (2, 3) N·m about the up axis through the CoP.
        flagged: the method had to bend its rules in this frame (DDCS: subpoint moved or
            unsolved; QP: balance relaxed).
        a, k: DDCS parameters (NaN otherwise).
    """

    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    flagged: bool = False
    a: float = float("nan")
    k: float = float("nan")

    def moment_about_origin(self) -> np.ndarray:
        """Σ (p × f + τ_free), (3,) (an unloaded foot's NaN CoP counts as no moment)."""
        out = np.zeros(3)
        for i in (LEFT, RIGHT):
            if np.any(self.force[i]):
                out += np.cross(self.cop[i], self.force[i])
            out += self.free_moment[i]
        return out


@runtime_checkable
class Distributor(Protocol):
    """Total wrench + model state → two foot wrenches."""

    name: str

    def distribute(self, ctx: Context) -> FootWrenches:
        ...


# ---------------------------------------------------------------------- shared rules
def _t3(x) -> tuple:
    return tuple(float(v) for v in x)


def _at_cop(f, tau_O, O, up, h: float):
    """Force ``f`` at its centre of pressure plus a free moment (eq. 4, the kernel's
    :func:`~cfmest.method.kernel.wrench_at_cop`); ``tau_O`` is the moment about ``O``."""
    p, m = wrench_at_cop(_t3(f), _t3(tau_O), _t3(O), _t3(up), float(h))
    return np.array(p), np.array(m)


def _on_ground(x, up, h: float) -> np.ndarray:
    """Orthogonal projection of points (..., 3) on the ground plane ``u·x = h``."""
    x, up = np.asarray(x, float), np.asarray(up, float)
    return x - ((x @ up) - h)[..., None] * up

def _empty() -> FootWrenches:
    return FootWrenches(np.zeros((2, 3)), np.full((2, 3), np.nan), np.zeros((2, 3)))


def single_support(ctx: Context, foot: int) -> FootWrenches:
    """The whole wrench on one foot, at its centre of pressure with a free moment (exact)."""
    w = _empty()
    w.force[foot] = ctx.force
    w.cop[foot], w.free_moment[foot] = _at_cop(ctx.force, ctx.moment, np.zeros(3), ctx.up, ctx.h)
    return w


def outside_double(ctx: Context) -> FootWrenches | None:
    """The shared rule outside double support (None in double support)."""
    if ctx.state == Support.LEFT:
        return single_support(ctx, LEFT)
    if ctx.state == Support.RIGHT:
        return single_support(ctx, RIGHT)
    if ctx.state == Support.DOUBLE and ctx.feet is not None:
        return None
    return _empty()  # flight or invalid


def complete_cops(ctx: Context, force: np.ndarray, nominal: np.ndarray, flagged: bool = False) -> FootWrenches:
    """Centres of pressure and free moments that make two given foot forces balance the total moment.

    With nominal points ``p⁰_i`` projected on the ground, the CoPs are ``p_i = p⁰_i + d_i``
    (``d_i`` in the ground plane). The moment about the origin splits exactly into a
    horizontal part, ``Σ f_n,i (d_i × u) = r_h``, and a vertical part,
    ``Σ ((d_i × f_i)·u) + Φ = r·u``, where ``r = τ_O − Σ p⁰_i × f_i`` and ``f_n,i = f_i·u``.
    The least ``Σ |d_i|²`` solving the first is ``d_i × u = f_n,i r_h / Σ f_n,j²``;
    the free moment ``Φ u`` left over is shared like the vertical force. Exact
    (no residual) unless both feet carry no vertical force.

    Args:
        force: (2, 3) the feet's forces; nominal: (2, 3) nominal CoPs.
    """
    u, h = ctx.up, ctx.h
    force = np.asarray(force, float)
    p0 = _on_ground(np.asarray(nominal, float), u, h)
    r = ctx.moment - np.cross(p0[0], force[0]) - np.cross(p0[1], force[1])
    rh = r - (r @ u) * u
    fn = force @ u
    den = float(fn @ fn)
    cop = p0.copy()
    if den > 1e-18:
        for i in (LEFT, RIGHT):
            e = fn[i] * rh / den
            cop[i] = p0[i] + np.cross(u, e)
    phi = float(r @ u) - sum(float(np.cross(cop[i] - p0[i], force[i]) @ u) for i in (LEFT, RIGHT))
    tot = float(fn.sum())
    share = fn / tot if abs(tot) > 1e-12 else np.full(2, 0.5)
    free = np.outer(share * phi, u)
    for i in (LEFT, RIGHT):
        if not np.any(force[i]):
            cop[i] = np.nan
    return FootWrenches(force, cop, free, flagged)


class _Method:
    """Base: the shared rule outside double support, ``_double`` inside."""

    name = "?"

    def distribute(self, ctx: Context) -> FootWrenches:
        out = outside_double(ctx)
        return out if out is not None else self._double(ctx)

    def _double(self, ctx: Context) -> FootWrenches:  # pragma: no cover - abstract
        raise NotImplementedError


# ---------------------------------------------------------------------- 1. DDCS
class DDCSDistributor(_Method):
    """DDCS + minimum energy (Li et al. 2023), the estimator's own double-support solution.

    In split mode the context's total wrench (the measured one) replaces the kinematic
    one: the DDCS, the infeasible-subpoint projection and the energy minimum all run
    on it. The unbalanced pitch moment ``T_X X`` (and any projection shift) is left
    as the frame's residual, as in the estimator. Frames the estimator cannot solve
    give the whole load to the foot nearer the subpoint, flagged. It runs with the
    estimator (settings, weights) the contexts were built with; ``estimator`` is kept for
    reference only.
    """

    name = "ddcs"

    def __init__(self, estimator=None):
        self.estimator = estimator

    def _double(self, ctx: Context) -> FootWrenches:
        outputs, row = ctx._frame
        return _loads(outputs, row)


# ---------------------------------------------------------------------- 2. linear CoM–ankle
def linear_share(com, ankle_left, ankle_right, up) -> float:
    """Left foot's share ``s_L`` of the linear CoM–ankle method (module docstring), in [0, 1]."""
    up = np.asarray(up, float)
    aL, aR, c = (np.asarray(x, float) - (np.asarray(x, float) @ up) * up for x in (ankle_left, ankle_right, com))
    d = aR - aL
    L2 = float(d @ d)
    if L2 < 1e-12:
        return 0.5
    return float(np.clip((aR - c) @ d / L2, 0.0, 1.0))


def nearest_on_segment(p, a, b) -> np.ndarray:
    """Point of segment ``a b`` nearest to ``p``."""
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-24), 0.0, 1.0))
    return a + t * ab


class LinearCoMDistributor(_Method):
    """Linear CoM–ankle distribution: the vertical load (and every other force component) shared
    by where the centre of mass lies, horizontally, between the two ankles.

    Centres of pressure: completed (:func:`complete_cops`) from, per foot, the point of
    its sole segment (heel → toe) nearest the total wrench's centre of pressure.
    """

    name = "linear"

    def share(self, ctx: Context) -> float:
        return linear_share(ctx.com, ctx.feet[LEFT].origin, ctx.feet[RIGHT].origin, ctx.up)

    def _double(self, ctx: Context) -> FootWrenches:
        s = self.share(ctx)
        force = np.stack([s * ctx.force, (1.0 - s) * ctx.force])
        S = ctx.total_cop()
        if not np.all(np.isfinite(S)):
            S = _on_ground(ctx.com, ctx.up, ctx.h)
        nominal = np.stack([nearest_on_segment(S, ft.heel, ft.toe) for ft in ctx.feet])
        return complete_cops(ctx, force, nominal)


# ---------------------------------------------------------------------- 3. smooth transition
def sta_vertical(t, T):
    """Trailing-foot transition of the vertical and ML components, ``exp(−(2t/T)³)`` (clipped to [0, 1])."""
    t = np.asarray(t, float)
    return np.clip(np.exp(-((2.0 * t / T) ** 3)), 0.0, 1.0)


_K1 = math.exp(4.0 / 9.0)
_K2 = _K1 * math.exp(-16.0 / 9.0) / 2.0


def sta_anterior(t, T):
    """Trailing-foot transition of the anterior–posterior component,
    ``k1 exp(−(2(t − T/3)/T)²) − 2 k2 t/T`` with ``k1 = e^{4/9}``, ``k2 = k1 e^{−16/9}/2``:
    1 at ``t = 0``, a bump to ≈1.5 near ``T/3`` (the trailing foot's push-off), 0 at ``t = T``."""
    t = np.asarray(t, float)
    return _K1 * np.exp(-((2.0 * (t - T / 3.0) / T) ** 2)) - 2.0 * _K2 * t / T


class SmoothTransitionDistributor(_Method):
    """Smooth transition assumption (Ren, Jones & Howard 2008; Karatsidis et al. 2017).

    **Offline**: each double-support phase's duration ``T_ds`` (and which foot trails)
    must be known, i.e. the end of the phase must have been seen; both come from our
    support-state detection (:class:`Phase`, filled in by the context builders). At
    ``t`` seconds into a phase whose first frame had total force ``F⁰``, the trailing
    foot carries, per component,

        F_tr,c(t) = F⁰_c · φ_c(t),   φ_vertical = φ_ML = exp(−(2t/T_ds)³),
        φ_AP(t) = k1 exp(−(2(t − T_ds/3)/T_ds)²) − 2 k2 t/T_ds

    (:func:`sta_vertical`, :func:`sta_anterior`) and the leading foot the rest,
    ``F_ld = F(t) − F_tr`` (so the forces balance exactly). The forms are those of
    Ren et al. as implemented in OpenSimRT (a secondary source: the paper itself
    could not be consulted here); ``exp(−(2t/T)³)`` is 1 at ``t = 0`` and
    ``e^{−8} ≈ 3·10⁻⁴`` at ``T_ds``. With ``anterior="vertical"`` the AP component
    uses the vertical form too (OpenSimRT's later choice).

    Deviations, on purpose: the original splits the moments with the same
    functions (about the lab origin, which puts each foot's CoP wherever that
    origin is); here the centres of pressure are completed (:func:`complete_cops`)
    from the trailing foot's toe and the leading foot's heel (OpenSimRT's
    double-support CoPs). Phases cut by the start of the record start at its first
    frame. Axes: AP = the ground axis nearest world x, ML the other (OpenSim).
    """

    name = "sta"

    def __init__(self, anterior: str = "ren"):
        if anterior not in ("ren", "vertical"):
            raise ValueError("anterior must be 'ren' or 'vertical'")
        self.anterior = anterior

    def shares(self, ctx: Context) -> np.ndarray:
        """``(φ_AP, φ_vertical, φ_ML)`` of the trailing foot at this frame."""
        ph = ctx.phase
        t = ctx.time - ph.start
        T = max(ph.duration, 1e-9)
        v = float(sta_vertical(t, T))
        ap = v if self.anterior == "vertical" else float(sta_anterior(t, T))
        return np.array([ap, v, v])

    def _double(self, ctx: Context) -> FootWrenches:
        ph = ctx.phase
        if ph is None:  # a double-support frame without phase information (streaming use)
            raise InputError("the smooth-transition method is offline: build contexts with "
                             "contexts_from_kinematics / contexts_from_wrench, which mark the phases")
        ap, v, ml = self.shares(ctx)
        u = ctx.up
        e_ap, e_ml = _ap_ml_axes(ctx)
        F0 = ph.start_force
        trailing = ap * (F0 @ e_ap) * e_ap + v * (F0 @ u) * u + ml * (F0 @ e_ml) * e_ml
        force = np.zeros((2, 3))
        tr = ph.trailing
        force[tr] = trailing
        force[1 - tr] = ctx.force - trailing
        nominal = np.zeros((2, 3))
        nominal[tr] = ctx.feet[tr].toe
        nominal[1 - tr] = ctx.feet[1 - tr].heel
        return complete_cops(ctx, force, nominal)


def _ap_ml_axes(ctx: Context):
    """Ground axes: AP nearest world x, ML = up × AP (OpenSim: x forward, z right with y up)."""
    e1, e2 = ctx.basis
    ap = e1 if abs(e1[0]) >= abs(e2[0]) else e2
    ap = ap if ap[0] >= 0 else -ap
    return ap, np.cross(ap, ctx.up)


# ---------------------------------------------------------------------- 4. QP
def _skew(r):
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


@dataclass(frozen=True)
class QPProblem:
    """The full-wrench QP of one frame, in the physical variables
    ``x = (f_L, m_L, f_R, m_R)`` (``m_i`` about ``refs[i]``, the sole-polygon centroid).

    ``E(x) = ½ xᵀ H x + gᵀ x + const``; balance ``A_eq x = b_eq``; inequalities ``C x ≥ 0``.
    """

    H: np.ndarray
    g: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    C: np.ndarray
    refs: np.ndarray
    labels: tuple

    def balance_residual(self, x) -> np.ndarray:
        return self.b_eq - self.A_eq @ x

    def constraint_values(self, x) -> np.ndarray:
        return self.C @ x


def qp_problem(ctx: Context, mu: float = 0.8, pyramid: int = 8) -> QPProblem:
    """Assemble the QP of :class:`QPDistributor` for a double-support context."""
    u, B = ctx.up, ctx.basis
    refs = np.stack([ctx.centroid(i) for i in (LEFT, RIGHT)])
    W = ctx.weights
    blocks = []
    for ft, o in zip(ctx.feet, refs):
        GJv, GJw = ctx.G @ ft.J[:3].T, ctx.G @ ft.J[3:].T
        blocks.append(np.hstack([GJv + GJw @ _skew(o - ft.origin), GJw]))
    A = np.hstack(blocks)  # selected torques = G tau0 − A x
    b = ctx.G @ ctx.tau0
    H = 2.0 * A.T @ (W[:, None] * A)
    g = -2.0 * A.T @ (W * b)
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A_eq = np.block([[I3, Z3, I3, Z3], [_skew(refs[0]), I3, _skew(refs[1]), I3]])
    b_eq = np.concatenate([ctx.force, ctx.moment])
    cosr = math.cos(math.pi / pyramid)
    angles = 2.0 * math.pi * np.arange(pyramid) / pyramid
    dirs = np.cos(angles)[:, None] * B[0] + np.sin(angles)[:, None] * B[1]  # (pyramid, 3)
    blocks_C, labels = [], []
    for i, (ft, o) in enumerate(zip(ctx.feet, refs)):
        hull = ft.hull
        e = np.roll(hull, -1, axis=0) - hull
        n = np.stack([-e[:, 1], e[:, 0]], axis=1)  # inward normals of a counter-clockwise polygon
        o2 = B @ o
        f_rows = np.vstack([u[None, :], mu * cosr * u - dirs, ((n * (o2 - hull)).sum(axis=1))[:, None] * u])
        m_rows = np.vstack([np.zeros((1 + pyramid, 3)), np.cross(n @ B, u)])
        rows = np.zeros((len(f_rows), 12))
        rows[:, 6 * i:6 * i + 3] = f_rows
        rows[:, 6 * i + 3:6 * i + 6] = m_rows
        blocks_C.append(rows)
        labels += [(SIDES[i], "unilateral")] + [(SIDES[i], "friction")] * pyramid + [(SIDES[i], "cop")] * len(hull)
    return QPProblem(H, g, A_eq, b_eq, np.vstack(blocks_C), refs, tuple(labels))


class QPDistributor(_Method):
    """Full-wrench QP: the estimator's energy over both feet's complete 6-D wrenches.

    Variables ``x = (f_L, m_L, f_R, m_R)``, each moment about the foot's sole-polygon
    centroid ``o_i`` on the ground. Minimise ``Σ w_j τ_j²`` with
    ``τ = G (tau0 − Σ_i [J_v,iᵀ f_i + J_ω,iᵀ (m_i + (o_i − a_i) × f_i)])`` (``a_i`` the
    foot joint origin), subject to

    * exact balance: ``f_L + f_R = f``, ``o_L × f_L + m_L + o_R × f_R + m_R = τ_O``;
    * unilateral contact: ``f_i·u ≥ 0``;
    * centre of pressure inside each sole polygon: with ``p_i = o_i + (u × m_i)/(f_i·u)``,
      ``n_k·(p_i − v_k) ≥ 0`` for each edge ``k`` (inward normal ``n_k``, vertex ``v_k``),
      multiplied by ``f_i·u ≥ 0``: ``n_k·(o_i − v_k) (f_i·u) + m_i·(n_k × u) ≥ 0`` (``n_k`` lifted to 3-D), linear;
    * friction: the ``pyramid``-sided pyramid inscribed in the cone ``|f_t| ≤ μ f_n``,
      ``c_j·f_i ≤ μ cos(π/pyramid) f_i·u`` (conservative by at most 1 − cos(π/8) = 7.6 %).

    No torsional friction limit. Variables are scaled (forces by ``|f|``, moments by
    ``|f| × 0.1 m``, the energy by its mean diagonal) and a regulariser ``1e-9`` (scaled) makes the
    minimum unique (it picks the least-norm wrench among equal-energy ones; it changes
    E by a relative ~1e-9). Solved by ProxQP (proxsuite, dense backend), then projected
    on the balance equations (which they then satisfy to rounding; the inequalities
    hold to the solver tolerance ``eps`` in scaled units).

    Infeasible frames (the total CoP outside both polygons): the moment balance is
    relaxed, its violation (in units of ``0.1 m × |f|``) penalised by ``slack_weight = 1e6``
    times the energy's scale, force balance kept exact; if that is still infeasible (more
    tangential force than friction allows) the force balance is relaxed too. The
    unbalanced part shows as the frame's residual and the frame is flagged.

    Single support and flight: the shared rule (as the estimator).
    """

    name = "qp"

    def __init__(self, mu: float = 0.8, pyramid: int = 8, eps: float = 1e-10, max_iter: int = 2000,
                 regularisation: float = 1e-9, slack_weight: float = 1e6):
        if not qp_available():
            raise InputError("the 'qp' method needs the QP solver proxsuite: pip install 'cfmest[qp]'")
        if mu <= 0 or pyramid < 3:
            raise InputError(f"friction coefficient must be positive and the pyramid have >= 3 sides (mu={mu}, pyramid={pyramid})")
        self.mu, self.pyramid, self.eps, self.max_iter = float(mu), int(pyramid), float(eps), int(max_iter)
        self.regularisation, self.slack_weight = float(regularisation), float(slack_weight)
        self.last = None  #: (problem, x, relaxed) of the last double-support frame, for tests and diagnostics
        self.solve_times: list[float] = []  #: ProxQP's own run time per solve (s), for the report

    def solve(self, ctx: Context):
        """``(problem, x, relaxed)`` for a double-support context (``relaxed``: "" when the balance
        is exact, "moment" or "wrench" when that part of it had to be relaxed)."""
        P = qp_problem(ctx, self.mu, self.pyramid)
        F = max(float(np.linalg.norm(ctx.force)), 1.0)
        s = np.concatenate([np.full(3, F), np.full(3, 0.1 * F)] * 2)  # x = s * y
        H = P.H * np.outer(s, s)
        Hm = max(float(np.mean(np.diag(H))), 1e-300)
        H = H / Hm + self.regularisation * np.eye(12)  # O(1) entries
        g = P.g * s / Hm
        rs = 1.0 / s[:6]  # balance rows in units of F and 0.1 F
        A = rs[:, None] * P.A_eq * s
        b = rs * P.b_eq
        C = P.C * s
        C = C / np.maximum(np.linalg.norm(C, axis=1), 1e-300)[:, None]
        lo, hi = np.zeros(len(C)), np.full(len(C), 1e20)
        solve = _proxqp.dense.solve
        res = solve(H, g, A, b, C, lo, hi, eps_abs=self.eps, eps_rel=0.0, max_iter=self.max_iter,
                    compute_timings=True)
        self.solve_times.append(float(res.info.run_time) * 1e-6)
        relaxed = ""
        if res.info.status == _proxqp.PROXQP_SOLVED:
            y = np.array(res.x)
            y = y + A.T @ np.linalg.solve(A @ A.T, b - A @ y)  # onto the balance equations, to rounding
        else:
            rho = self.slack_weight
            for relaxed, (Ah, bh, As, bs) in (("moment", (A[:3], b[:3], A[3:], b[3:])), ("wrench", (None, None, A, b))):
                res = solve(H + 2.0 * rho * As.T @ As, g - 2.0 * rho * As.T @ bs, Ah, bh, C, lo, hi,
                            eps_abs=1e-2 * self.eps * rho, eps_rel=0.0, max_iter=self.max_iter)
                if res.info.status == _proxqp.PROXQP_SOLVED:
                    break
            y = np.array(res.x)
            if relaxed == "moment":
                y = y + A[:3].T @ np.linalg.solve(A[:3] @ A[:3].T, b[:3] - A[:3] @ y)
        x = y * s
        self.last = (P, x, relaxed)
        return P, x, relaxed

    def _double(self, ctx: Context) -> FootWrenches:
        P, x, relaxed = self.solve(ctx)
        return _from_reference_wrenches(ctx, x, P.refs, relaxed)


def _from_reference_wrenches(ctx: Context, x, refs, flagged=False) -> FootWrenches:
    """Foot wrenches from ``x = (f_L, m_L, f_R, m_R)`` (moments about ``refs``), reported at the CoPs."""
    force = np.stack([x[0:3], x[6:9]])
    cop = np.full((2, 3), np.nan)
    free = np.zeros((2, 3))
    for i in (LEFT, RIGHT):
        f, m = x[6 * i:6 * i + 3], x[6 * i + 3:6 * i + 6]
        if abs(f @ ctx.up) > 1e-9:
            cop[i], free[i] = _at_cop(f, m, refs[i], ctx.up, ctx.h)
        elif np.any(f) or np.any(m):  # no vertical force: keep the wrench at the reference point
            cop[i] = refs[i]
            free[i] = m + 0.0
    return FootWrenches(force, cop, free, bool(flagged))


# ---------------------------------------------------------------------- 5. minimum norm
class MinNormDistributor(_Method):
    """Minimum-norm split: ``x = A⁺ (f, τ_O)`` for the six balance equations
    ``f_L + f_R = f``, ``o_L × f_L + m_L + o_R × f_R + m_R = τ_O`` (moments about the
    sole-polygon centroids ``o_i``; N and N·m weighted alike), i.e. the least
    ``|f_L|² + |m_L|² + |f_R|² + |m_R|²`` that balances. Symmetric wrenches on a
    symmetric stance split symmetrically; nothing keeps a force unilateral or a CoP
    under its foot (the naive floor)."""

    name = "minnorm"

    def _double(self, ctx: Context) -> FootWrenches:
        refs = np.stack([ctx.centroid(i) for i in (LEFT, RIGHT)])
        I3, Z3 = np.eye(3), np.zeros((3, 3))
        A = np.block([[I3, Z3, I3, Z3], [_skew(refs[0]), I3, _skew(refs[1]), I3]])
        x = np.linalg.pinv(A) @ np.concatenate([ctx.force, ctx.moment])
        return _from_reference_wrenches(ctx, x, refs)


# ---------------------------------------------------------------------- registry
METHODS = ("ddcs", "linear", "sta", "qp", "minnorm")
LABELS = {"ddcs": "DDCS + min. energy", "linear": "linear CoM–ankle", "sta": "smooth transition",
          "qp": "full-wrench QP", "minnorm": "minimum norm"}


def available_methods() -> tuple[str, ...]:
    """The methods that can run here (``qp`` needs proxsuite)."""
    return tuple(m for m in METHODS if m != "qp" or qp_available())


def parse_methods(text: str | None) -> tuple[str, ...]:
    """``"ddcs,qp"`` → ``("ddcs", "qp")``; None or "all" → every available method.

    Raises:
        InputError: an unknown method, or "qp" without proxsuite.
    """
    if text is None or text.strip() in ("", "all"):
        return available_methods()
    out = []
    for m in (x.strip() for x in text.split(",")):
        if m not in METHODS:
            raise InputError(f"unknown method {m!r} (methods: {', '.join(METHODS)})")
        if m == "qp" and not qp_available():
            raise InputError("the 'qp' method needs the QP solver proxsuite: pip install 'cfmest[qp]'")
        if m not in out:
            out.append(m)
    return tuple(out)


def make_distributor(name: str, estimator, mu: float = 0.8) -> Distributor:
    """A distributor by name (``estimator`` supplies the DDCS settings)."""
    if name == "ddcs":
        return DDCSDistributor(estimator)
    if name == "linear":
        return LinearCoMDistributor()
    if name == "sta":
        return SmoothTransitionDistributor()
    if name == "qp":
        return QPDistributor(mu=mu)
    if name == "minnorm":
        return MinNormDistributor()
    raise InputError(f"unknown method {name!r} (methods: {', '.join(METHODS)})")


# ---------------------------------------------------------------------- contexts
def _loads(outputs, row: int) -> "FootWrenches":
    """The estimator's loads of one frame of kernel outputs (its own support state and DDCS)."""
    return FootWrenches(outputs.force[row].copy(), outputs.cop[row].copy(), outputs.free_moment[row].copy(),
                        bool(outputs.projected[row]), float(outputs.a[row]), float(outputs.k[row]))


def _prepared(est, state, totals=None) -> list:
    """Contexts of every frame, from the estimator's public path: its Pinocchio calls of the valid
    frames (:meth:`~cfmest.method.estimator.Estimator.frame_inputs`), optionally with another total
    wrench (force, moment about the origin) in place of the kinematic one, and the kernel's support
    state and DDCS of each (:meth:`~cfmest.method.estimator.Estimator.solve`, all frames at once)."""
    import pinocchio as pin

    Q, V, A = (np.asarray(x, float) for x in (state.q, state.v, state.a))
    time = np.asarray(state.time, float)
    n = len(time)
    ok = np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(A).all(axis=1)
    if totals is not None:
        ok &= np.isfinite(totals[0]).all(axis=1) & np.isfinite(totals[1]).all(axis=1)
    valid = np.flatnonzero(ok)
    cfg = est.settings
    up, h, basis, weights = np.array(cfg.up), cfg.h, est.ground_axes, cfg.weights
    C = None
    if est.model.cmap is not None:
        c_all = getattr(state, "c", None)
        C = est.coordinates_from_q(Q[valid]) if c_all is None else np.asarray(c_all, float)[valid]
    out: list = [None] * n
    for i in np.flatnonzero(~ok):
        z = np.zeros(3)
        out[i] = Context(int(i), float(time[i]), Support.INVALID, z, z.copy(), np.full(3, np.nan), None, None, None,
                         weights, up, h, basis)
    if not len(valid):
        return out
    x = est.frame_inputs(Q[valid], V[valid], A[valid], C)
    if totals is not None:
        x = x._replace(wrench=np.ascontiguousarray(np.concatenate([totals[0][valid], totals[1][valid]], axis=1)))
    loads = est.solve(x)
    G = est.selection(x.slopes)
    model, data = est.model.model, est.model.model.createData()
    K = cfg.local.shape[1] - 2
    px, py = np.empty(K), np.empty(K)
    for j, i in enumerate(valid):
        feet = []
        for k in range(2):
            H = x.placement[j, k]
            heel, toe, o, low, _ = foot_in_world(H, x.jacobian[j, k], x.velocity[j], cfg.local[k], cfg.n_local[k],
                                                 cfg.up, cfg.h, cfg.e1, cfg.e2, cfg.max_height, px, py)
            nsole = int(cfg.n_local[k]) - 2
            hx, hy, m = polygon(px[:nsole].copy(), py[:nsole].copy(), nsole)
            sole = cfg.local[k, 2:cfg.n_local[k]] @ H[:3, :3].T + H[:3, 3]
            feet.append(FootState(x.jacobian[j, k].copy(), np.array(o), np.array(heel), np.array(toe), sole,
                                  np.c_[hx[:m], hy[:m]], bool(low)))
        com = pin.centerOfMass(model, data, Q[i]).copy()
        out[i] = Context(int(i), float(time[i]), Support(int(loads.state[j])), x.wrench[j, :3].copy(),
                         x.wrench[j, 3:].copy(), com, tuple(feet), G[j], x.tau0[j].copy(), weights, up, h, basis,
                         None if C is None else C[j], None, (loads, j))
    return out


def contexts_from_kinematics(estimator, state) -> list[Context]:
    """Contexts of every frame of a motion, the total wrench from the kinematics (§1).

    Args:
        estimator: an :class:`~cfmest.estimator.Estimator` (model, energy weights, thresholds).
        state: a :class:`~cfmest.motion.MotionState` (or anything with ``time, q, v, a`` and
            optionally ``c``).
    """
    return mark_phases(_prepared(estimator, state))


def contexts_from_wrench(estimator, state, force, moment) -> list[Context]:
    """Contexts with a given total wrench per frame (split mode), the model state from the kinematics.

    The support state keeps the kinematic gating (feet low and planted together) and
    takes the subpoint and the flight test from the given wrench.

    Args:
        force: (N, 3) total ground force (N); moment: (N, 3) its moment about the world origin.
    """
    force, moment = np.asarray(force, float), np.asarray(moment, float)
    n = len(state.time)
    if force.shape != (n, 3) or moment.shape != (n, 3):
        raise InputError(f"total wrench must have shape ({n}, 3), got {force.shape} and {moment.shape}")
    return mark_phases(_prepared(estimator, state, (force, moment)))


def mark_phases(contexts: list[Context]) -> list[Context]:
    """Fill in :attr:`Context.phase` for every double-support frame (offline: whole record).

    A phase is a run of consecutive double-support frames. ``T_ds`` runs from its first
    frame to the first frame after it. A phase cut by the end of the record lasts at
    least what was seen, and the mean of the record's complete phases if that is longer;
    one cut by the start begins at the first frame. The trailing foot is the
    single-support foot before the phase; failing that, the foot not in single support
    after it; failing that, the foot whose ankle is further back along the feet's mean
    heel → toe direction.
    """
    n = len(contexts)
    states = [ctx.state for ctx in contexts]
    times = np.array([ctx.time for ctx in contexts])
    runs = []
    i = 0
    while i < n:
        if states[i] != Support.DOUBLE:
            i += 1
            continue
        j = i
        while j + 1 < n and states[j + 1] == Support.DOUBLE:
            j += 1
        runs.append((i, j))
        i = j + 1
    complete = [times[j + 1] - times[i] for i, j in runs if i > 0 and j + 1 < n]
    out = list(contexts)
    for i, j in runs:
        if j + 1 < n:
            T = times[j + 1] - times[i]
        else:
            dt = times[j] - times[j - 1] if j > 0 else 0.0
            T = max(times[j] + dt - times[i], float(np.mean(complete)) if complete else 0.0)
        before = states[i - 1] if i > 0 else None
        after = states[j + 1] if j + 1 < n else None
        if before in (Support.LEFT, Support.RIGHT):
            trailing = LEFT if before == Support.LEFT else RIGHT
        elif after in (Support.LEFT, Support.RIGHT):
            trailing = RIGHT if after == Support.LEFT else LEFT
        else:
            feet = contexts[i].feet
            fwd = sum((ft.toe - ft.heel) for ft in feet)
            trailing = int(np.argmin([ft.origin @ fwd for ft in feet]))
        ph = Phase(float(times[i]), float(max(T, 1e-9)), trailing, contexts[i].force.copy(),
                   complete=(i > 0 and j + 1 < n))
        for k in range(i, j + 1):
            out[k] = replace(contexts[k], phase=ph)
    return out


# ---------------------------------------------------------------------- running a method
@dataclass(frozen=True)
class Distribution:
    """A method's loads over frames (arrays with a leading frame axis, as :class:`~cfmest.estimator.Estimate`).

    Attributes:
        method: its name. time, state: (N,). force, cop, free_moment: (N, 2, 3).
        total_force, total_moment: (N, 3), the wrench that was distributed (moment about the origin).
        residual_force, residual: (N, 3), total minus the feet's (force; moment about the origin).
        energy: (N,) the estimator's joint-torque energy with these loads (NaN for invalid frames).
        flagged: (N,) bool. a, k: (N,) DDCS parameters (NaN otherwise).
        tau: (N, nv) generalised forces with these loads (NaN rows for invalid frames).
    """

    method: str
    time: np.ndarray
    state: np.ndarray
    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    total_force: np.ndarray
    total_moment: np.ndarray
    residual_force: np.ndarray
    residual: np.ndarray
    energy: np.ndarray
    flagged: np.ndarray
    a: np.ndarray
    k: np.ndarray
    tau: np.ndarray

    def __len__(self):
        return self.time.shape[0]

    def foot(self, side: str):
        """``(force, cop, free_moment)`` of one foot, each (N, 3)."""
        i = SIDES.index(side)
        return self.force[:, i], self.cop[:, i], self.free_moment[:, i]

    def to_estimate(self, model, contexts=None):
        """An :class:`~cfmest.estimator.Estimate` (joint moments with these loads, on the model's coordinates)."""
        from ..method.estimator import Estimate

        n = len(self)
        jm = np.zeros((n, len(model.output_coordinates)))
        for i in range(n):
            if not np.all(np.isfinite(self.tau[i])):
                continue
            c = None if contexts is None else contexts[i].c
            jm[i] = model.coordinate_forces(c, self.tau[i]) if model.cmap is not None else self.tau[i]
        return Estimate(self.time.copy(), self.state.copy(), self.force.copy(), self.cop.copy(),
                        self.free_moment.copy(), self.a.copy(), self.k.copy(), self.energy.copy(),
                        self.residual.copy(), self.total_force.copy(), self.total_moment.copy(),
                        self.flagged.copy(), np.zeros((n, 3)), jm, tuple(model.output_coordinates))


def distribute(distributor: Distributor, contexts: list[Context]) -> Distribution:
    """Run a distributor over frames and stack the results (with energy, residuals and torques)."""
    n = len(contexts)
    force = np.zeros((n, 2, 3))
    cop = np.full((n, 2, 3), np.nan)
    free = np.zeros((n, 2, 3))
    tf, tm = np.zeros((n, 3)), np.zeros((n, 3))
    rf, rm = np.zeros((n, 3)), np.zeros((n, 3))
    energy = np.full(n, np.nan)
    flagged = np.zeros(n, bool)
    a, k = np.full(n, np.nan), np.full(n, np.nan)
    nv = next((ctx.tau0.shape[0] for ctx in contexts if ctx.tau0 is not None), 0)
    tau = np.full((n, nv), np.nan)
    for i, ctx in enumerate(contexts):
        w = distributor.distribute(ctx)
        force[i], cop[i], free[i] = w.force, w.cop, w.free_moment
        flagged[i], a[i], k[i] = w.flagged, w.a, w.k
        tf[i], tm[i] = ctx.force, ctx.moment
        rf[i] = ctx.force - w.force.sum(axis=0)
        rm[i] = ctx.moment - w.moment_about_origin()
        if ctx.feet is not None:
            tau[i] = ctx.torques(w)
            t = ctx.G @ tau[i]
            energy[i] = float(np.sum(ctx.weights * t * t))
    states = np.array([int(ctx.state) for ctx in contexts], int)
    times = np.array([ctx.time for ctx in contexts], float)
    return Distribution(getattr(distributor, "name", type(distributor).__name__), times, states, force, cop, free,
                        tf, tm, rf, rm, energy, flagged, a, k, tau)
