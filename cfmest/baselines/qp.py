"""``qp``: the full-wrench quadratic programme (proxsuite, optional: ``pip install 'cfmest[qp]'``)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .base import LEFT, RIGHT, SIDES, Context, FootWrenches, Method, from_reference_wrenches, skew

try:  # the QP solver is optional: cfmest imports without it, the "qp" method needs it
    from proxsuite import proxqp as _proxqp
except ImportError:  # pragma: no cover - exercised only where proxsuite is absent
    _proxqp = None


def qp_available() -> bool:
    """Whether the QP solver (proxsuite) is installed."""
    return _proxqp is not None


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
    assert ctx.feet is not None and ctx.G is not None and ctx.tau0 is not None  # a valid frame
    blocks = []
    for ft, o in zip(ctx.feet, refs):
        GJv, GJw = ctx.G @ ft.J[:3].T, ctx.G @ ft.J[3:].T
        blocks.append(np.hstack([GJv + GJw @ skew(o - ft.origin), GJw]))
    A = np.hstack(blocks)  # selected torques = G tau0 − A x
    b = ctx.G @ ctx.tau0
    H = 2.0 * A.T @ (W[:, None] * A)
    g = -2.0 * A.T @ (W * b)
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A_eq = np.block([[I3, Z3, I3, Z3], [skew(refs[0]), I3, skew(refs[1]), I3]])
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


class QPDistributor(Method):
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
        self.last: tuple | None = None  #: (problem, x, relaxed) of the last double-support frame, for tests and diagnostics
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
        return from_reference_wrenches(ctx, x, P.refs, relaxed)
