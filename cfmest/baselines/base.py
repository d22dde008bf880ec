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
double support, exactly as :class:`~cfmest.method.estimator.Estimator` does: single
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

Results (:class:`Distribution`) use the arrays of :class:`~cfmest.method.estimator.Estimate`
(force ``(N, 2, 3)``, cop, free_moment; index 0 left, 1 right) so that
:mod:`cfmest.app.metrics` applies unchanged, and :meth:`Distribution.to_estimate`
makes a full :class:`~cfmest.method.estimator.Estimate` for the estimate's output files.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..method.central_axis import central_axis, wrench_at_cop
from ..method.support import Support

LEFT, RIGHT = 0, 1
SIDES = ("left", "right")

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
        kernel_loads: ``(outputs, row)``: the estimator's kernel solution of this frame (its support state and
            DDCS loads, :meth:`~cfmest.method.estimator.Estimator.solve`), the ``ddcs`` distributor's answer.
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
    kernel_loads: tuple | None = field(default=None, repr=False, compare=False)  #: (kernel outputs, row) of this frame

    def total_cop(self) -> np.ndarray:
        """Centre of pressure of the total wrench on the ground (its subpoint), (3,)."""
        e1, e2 = self.basis
        _, _, _, sx, sy = central_axis(_t3(self.force), _t3(self.moment), (0.0, 0.0, 0.0), _t3(self.up), float(self.h),
                                       _t3(e1), _t3(e2))
        return sx * e1 + sy * e2 + self.h * self.up

    def centroid(self, i: int) -> np.ndarray:
        """Centroid of foot ``i``'s sole polygon on the ground, (3,)."""
        assert self.feet is not None  # a valid frame
        hull = self.feet[i].hull
        return self.basis.T @ hull.mean(axis=0) + self.h * self.up

    def torques(self, w: "FootWrenches") -> np.ndarray:
        """Generalised forces ``tau0 − Σ J_vᵀ f + J_ωᵀ((p − o) × f + τ_free)`` with these loads, (nv,)."""
        assert self.tau0 is not None and self.feet is not None  # a valid frame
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
    """The two feet's loads in one frame (index 0 left, 1 right), as in :class:`~cfmest.method.estimator.FrameEstimate`.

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
    :func:`~cfmest.method.central_axis.wrench_at_cop`); ``tau_O`` is the moment about ``O``."""
    p, m = wrench_at_cop(_t3(f), _t3(tau_O), _t3(O), _t3(up), float(h))
    return np.array(p), np.array(m)


def on_ground(x, up, h: float) -> np.ndarray:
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
    p0 = on_ground(np.asarray(nominal, float), u, h)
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


def skew(r):
    """The cross-product matrix ``[r]×`` (``[r]× v = r × v``)."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def from_reference_wrenches(ctx: Context, x, refs, flagged=False) -> FootWrenches:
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


class Method:
    """Base: the shared rule outside double support, ``_double`` inside."""

    name = "?"

    def distribute(self, ctx: Context) -> FootWrenches:
        out = outside_double(ctx)
        return out if out is not None else self._double(ctx)

    def _double(self, ctx: Context) -> FootWrenches:  # pragma: no cover - abstract
        raise NotImplementedError


# ---------------------------------------------------------------------- running a method
@dataclass(frozen=True)
class Distribution:
    """A method's loads over frames (arrays with a leading frame axis, as :class:`~cfmest.method.estimator.Estimate`).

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
        """An :class:`~cfmest.method.estimator.Estimate` (joint moments with these loads, on the model's coordinates)."""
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
