"""The dynamic decoupled coordinate system (docs/method.md §4), vectorised over candidate ``a``.

Given the total wrench as force ``f`` through a point ``p_axis`` of its central
axis plus the pitch moment ``T ∥ f``, and the two sole segments ``A→B`` (left)
and ``C→D`` (right), each candidate ``a`` (distance of the left centre of pressure
``M`` from the heel ``A``) fixes:

    M = A + a (B − A)/|B − A|                                   (eq. 5)
    n = (M − p_axis) × f,  s = n·(p_axis − C) / n·(D − C),  N = C + s (D − C)   (eq. 6)
    O = M + μ (N − M) on the central axis,  ℓ = |N − M|,  x_M = μ ℓ,  x_N = −(1 − μ) ℓ
    X = (M − O)/|M − O|,  Y = unit(X × f),  Z = X × Y            (eq. 7)

and the balance in the DDCS (eq. 8–9) gives both foot forces affine in ``k``:

    f_L = c_L + k d,   f_R = c_R − k d,   d = F_X X
    c_L = F_LY Y + F_LZ Z,   c_R = F_X X − F_LY Y + F_RZ Z
    F_LZ = (1 − μ) F_Z,  F_RZ = μ F_Z,  F_LY = T_Z / ℓ

with the residual moment ``T_X X`` that point forces on ``MN`` cannot balance.
A candidate is feasible when ``0 ≤ s ≤ 1`` and ``O`` lies strictly between
``M`` and ``N`` (``0 < μ < 1``).

Evaluation (docs/performance.md). :class:`DDCSFrame` holds what does not
depend on the candidate: with ``M = A + a u``, ``n = n0 + a n1`` is affine in
``a``, so ``s`` is a ratio of two affine functions of ``a`` and
``MN = (C − A) + s w − a u``. With ``m = MN × f`` and ``g = MN·f``, the frame
is ``X = −MN/ℓ``, ``Y = −m/|m|`` and ``Z = (g MN − ℓ² f)/(ℓ |m|)``
(``MN × (MN × f)`` expanded), so ``F_X = −g/ℓ`` and ``F_Z = −|m|/ℓ``;
``c_L`` and ``d`` are combinations of ``MN``, ``m`` and ``f`` and
``c_R = f − c_L`` (``Y ⊥ f``). A cross product with ``f`` is one matrix
product. The forces are computed for the feasible candidates only (NaN for the
others). ``M, N, X, Y, Z`` and the residual are computed only when asked for.
Every array may carry leading (frame) axes before the candidate axis: ``a``
(..., G) with vectors (..., 3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from reference.central_axis import cross, dot, norm

_EPS = 1e-12
_S_TOL = 1e-10  #: rounding allowance on 0 <= s <= 1 (the boundary candidates below sit exactly on it)
_ONES3 = np.ones(3)


def _rowdot(a, b):
    """``a·b`` over the last axis of (..., G, 3) arrays (a matrix product: fastest on small arrays)."""
    return (a * b) @ _ONES3


def skew(v):
    """The matrix ``S`` with ``x @ S = x × v`` for row vectors ``x`` (``v``: (..., 3) → (..., 3, 3))."""
    v = np.asarray(v, float)
    if v.size == 3:  # one vector: from floats
        v0, v1, v2 = v.ravel().tolist()
        return np.array(((0.0, -v2, v1), (v2, 0.0, -v0), (-v1, v0, 0.0))).reshape(v.shape[:-1] + (3, 3))
    S = np.zeros(v.shape[:-1] + (3, 3))
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    S[..., 1, 0], S[..., 2, 0] = v2, -v1
    S[..., 0, 1], S[..., 2, 1] = -v2, v0
    S[..., 0, 2], S[..., 1, 2] = v1, -v0
    return S


@dataclass(frozen=True)
class DDCSCandidates:
    """DDCS quantities for each candidate ``a`` (arrays with leading dimensions (..., G)).

    ``M``, ``N``, ``X``, ``Y``, ``Z`` and ``residual`` are computed on access. ``A, u, C, w``
    (each (..., 1, 3)) give the two centre-of-pressure lines: ``M = A + a u``, ``N = C + s w``.
    """

    a: np.ndarray  #: (G,) m from the left heel
    s: np.ndarray  #: (G,) fraction of C→D at N
    mu: np.ndarray  #: (G,) fraction of M→N at O
    c_left: np.ndarray  #: (G, 3) left force at k = 0 (NaN where infeasible)
    c_right: np.ndarray  #: (G, 3) right force at k = 0 (NaN where infeasible)
    d: np.ndarray  #: (G, 3) ∂f_L/∂k = −∂f_R/∂k (NaN where infeasible)
    feasible: np.ndarray  #: (G,) bool
    A: np.ndarray  #: left heel
    u: np.ndarray  #: unit vector heel → toe of the left sole segment
    C: np.ndarray  #: right heel
    w: np.ndarray  #: D − C
    MN: np.ndarray  #: (G, 3) N − M
    m: np.ndarray  #: (G, 3) MN × f
    ell: np.ndarray  #: (G,) |MN|
    root_mm: np.ndarray  #: (G,) |m|
    f: np.ndarray  #: total force
    T: np.ndarray  #: pitch moment

    @property
    def M(self) -> np.ndarray:
        """(G, 3) left centre of pressure."""
        return self.A + self.a[..., None] * self.u

    @property
    def N(self) -> np.ndarray:
        """(G, 3) right centre of pressure."""
        return self.C + self.s[..., None] * self.w

    @property
    def X(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return -self.MN / self.ell[..., None]

    @property
    def Y(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return -self.m / self.root_mm[..., None]

    @property
    def Z(self) -> np.ndarray:
        g = _rowdot(self.MN, self.f)
        with np.errstate(divide="ignore", invalid="ignore"):
            return (g[..., None] * self.MN - (self.ell ** 2)[..., None] * self.f) / (self.ell * self.root_mm)[..., None]

    @property
    def residual(self) -> np.ndarray:
        """(G, 3) unbalanced moment ``T_X X``."""
        X = self.X
        return _rowdot(X, self.T)[..., None] * X

    def frame(self, i) -> "DDCSCandidates":
        """The candidates of frame ``i`` of a stack (every field indexed on its leading axis)."""
        return DDCSCandidates(**{fl.name: getattr(self, fl.name)[i] for fl in fields(self)})

    def forces(self, k):
        """``(f_L, f_R)`` for one ``k`` per candidate (broadcast)."""
        k = np.asarray(k, float)[..., None]
        return self.c_left + k * self.d, self.c_right - k * self.d


class DDCSFrame:
    """The candidate-independent part of the DDCS of one frame, or of a stack of frames (leading
    axes): built once, then :meth:`candidates` for any number of candidate sets.

    With ``M = A + a u``, ``n = (M − p) × f = n0 + a n1`` (``n0 = (A − p) × f``,
    ``n1 = u × f``), so ``n·(D − C)`` and ``n·(p − C)`` are two numbers per frame each.
    """

    def __init__(self, f, p_axis, T, A, B, C, D):
        f, p, T, A, B, C, D = (np.asarray(x, float)[..., None, :] for x in (f, p_axis, T, A, B, C, D))
        AB = B - A
        u = AB / norm(AB)[..., None]
        w = D - C
        n0, n1 = cross(A - p, f), cross(u, f)
        self.f, self.T, self.A, self.u, self.C, self.w = f, T, A, u, C, w
        self.den = dot(n0, w), dot(n1, w)  # n·(D − C) = den0 + a den1
        self.num = dot(n0, p - C), dot(n1, p - C)  # n·(p − C)
        self.r0 = C - A
        self.Sf = skew(f[..., 0, :])  # x @ Sf = x × f
        self.n01 = np.stack([n0[..., 0, :], n1[..., 0, :]], axis=-1)  # (..., 3, 2)
        self.f_T = dot(f, T)

    def take(self, rows) -> "DDCSFrame":
        """The frames ``rows`` of a stack."""
        out = object.__new__(DDCSFrame)
        for name, value in vars(self).items():
            setattr(out, name, tuple(x[rows] for x in value) if isinstance(value, tuple) else value[rows])
        return out

    def candidates(self, a) -> DDCSCandidates:
        """The DDCS of candidates ``a`` (..., G)."""
        a = np.asarray(a, float)
        if a.ndim == 0:
            a = a[None]
        (d0, d1), (m0, m1) = self.den, self.num
        den = d0 + a * d1
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (m0 + a * m1) / den
            MN = self.r0 + s[..., None] * self.w - a[..., None] * self.u
            m = MN @ self.Sf
            mm = m * m @ _ONES3
            nm = m @ self.n01  # (n0·m, n1·m)
            mu = -(nm[..., 0] + a * nm[..., 1]) / mm
            ell2 = MN * MN @ _ONES3
            ell = np.sqrt(ell2)
            feasible = ((np.abs(den) > _EPS) & (mm > _EPS) & (ell > 1e-9) & (s >= -_S_TOL) & (s <= 1.0 + _S_TOL)
                        & (mu > 0.0) & (mu < 1.0))
            root_mm = np.sqrt(mm)
            # forces in the DDCS, written on MN, m and f (module docstring), of the feasible only
            sel = np.nonzero(feasible)
            MN_, m_, ell_, ell2_, rm_, mu_ = MN[sel], m[sel], ell[sel], ell2[sel], root_mm[sel], mu[sel]
            f_ = np.broadcast_to(self.f, MN.shape)[sel]
            g, tz = _rowdot(MN_, f_), _rowdot(MN_, np.broadcast_to(self.T, MN.shape)[sel])
            inv = 1.0 / (ell_ * rm_)
            TZ = (tz * g - np.broadcast_to(self.f_T, a.shape)[sel] * ell2_) * inv  # Z·T
            FLZ = (1.0 - mu_) * (-rm_ / ell_)  # (1 − μ) Z·f
            # c_L = F_LY Y + F_LZ Z with F_LY = T_Z/ℓ, Y = −m/|m|, Z = (g MN − ℓ² f)/(ℓ|m|)
            c_left = np.full(MN.shape, np.nan)
            d = np.full(MN.shape, np.nan)
            c_left[sel] = ((FLZ * g * inv)[:, None] * MN_ - (TZ / ell_ * (1.0 / rm_))[:, None] * m_
                           - (FLZ * ell2_ * inv)[:, None] * f_)
            d[sel] = (g / ell2_)[:, None] * MN_  # F_X X = (−g/ℓ)(−MN/ℓ)
        return DDCSCandidates(a, s, mu, c_left, self.f - c_left, d, feasible, self.A, self.u, self.C, self.w,
                              MN, m, ell, root_mm, self.f, self.T)


def ddcs(a, f, p_axis, T, A, B, C, D) -> DDCSCandidates:
    """DDCS for candidate ``a`` values (eqs. 5–9).

    Args:
        a: (..., G) candidate distances along A→B (m).
        f: (..., 3) total force. p_axis: (..., 3) a point of its central axis. T: (..., 3) pitch moment.
        A, B, C, D: (..., 3) sole segment end points (left heel, left toe, right heel, right toe).
    """
    return DDCSFrame(f, p_axis, T, A, B, C, D).candidates(a)


def boundary_points(f, p_axis, A, B, C, D) -> np.ndarray:
    """The ``a`` at which ``N`` reaches ``C`` and ``D``, (..., 2), NaN where outside ``[0, |AB|]``
    or undefined (see :func:`boundary_candidates`)."""
    f, p_axis, A, B = (np.asarray(x, float) for x in (f, p_axis, A, B))
    AB = B - A
    L = norm(AB)
    w0 = cross(A - p_axis, f)
    w1 = cross(AB / L[..., None], f)
    out = []
    for P in (C, D):
        r = np.asarray(P, float) - p_axis
        den = dot(w1, r)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = -dot(w0, r) / den
        out.append(np.where((np.abs(den) > _EPS) & (a >= 0.0) & (a <= L), a, np.nan))
    return np.stack(out, axis=-1)


def boundary_candidates(f, p_axis, A, B, C, D) -> np.ndarray:
    """The ``a`` at which ``N`` reaches ``C`` or ``D`` (``s = 0`` or ``1``), within ``[0, |AB|]``.

    ``N = P`` exactly when ``P`` lies in the plane Π(M) through the central axis and
    ``M``: ``((M − p_axis) × f)·(P − p_axis) = 0``, which is linear in ``a``. The
    energy's minimum often sits on this edge of the feasible set, so these points
    are added to the grid to make the search exact there.
    """
    b = boundary_points(f, p_axis, A, B, C, D)
    return b[np.isfinite(b)]


def nearest_in_convex(hull: np.ndarray, s: np.ndarray, shrink: float = 0.0) -> np.ndarray:
    """Nearest point to 2-D ``s`` of a counter-clockwise convex polygon, moved ``shrink`` (m)
    towards the polygon's centroid when ``s`` was outside (so the result is strictly inside)."""
    from reference.support import inside_convex

    if inside_convex(hull, s):
        return s
    H = np.asarray(hull, float).tolist()
    sx, sy = float(s[0]), float(s[1])
    best, best_d = None, math.inf
    for (ax, ay), (bx, by) in zip(H, H[1:] + H[:1]):  # on Python floats: a few points
        ex, ey = bx - ax, by - ay
        t = min(max(((sx - ax) * ex + (sy - ay) * ey) / max(ex * ex + ey * ey, _EPS), 0.0), 1.0)
        px, py = ax + t * ex, ay + t * ey
        dx, dy = px - sx, py - sy
        d = dx * dx + dy * dy
        if d < best_d or best is None:
            best, best_d = (px, py), d
    best = np.array(best)
    v = np.asarray(hull, float).mean(axis=0) - best
    dist = float(np.linalg.norm(v))
    if shrink > 0 and dist > 0:
        best = best + v * (min(shrink, 0.5 * dist) / dist)
    return best
