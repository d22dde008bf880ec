"""Each foot's contact region from its own kinematics (docs/method.md §8, estimator mode "contact").

The paper's DDCS lets each centre of pressure slide along the whole sole
segment, heel ``A`` to toe ``B``, whatever the foot is doing; in double
support the energy minimum then sits on an end of that segment in most frames
(301 of 339 on subject01 walk1), so the segment ends decide the split. But a
point of the sole that is off the ground carries nothing. This module says,
from the foot's kinematics alone, which part of the sole is on the ground, and
shortens the segment to it.

**Clearance.** For each point ``r`` of a foot (heel, toe, and the sole points
of :class:`cfmest.model.feet.FootGeometry`, all fixed on the foot body) its height
``z_r = u·P_r − h`` and its *rest height* ``z_r⁰``, the height it has when
that part of the sole is on the ground: the lowest height the point reaches
(:func:`rest_heights`, over the whole motion, or a running minimum in a
streaming estimator). Points are markers on the skin, a few centimetres above
the sole, so the rest height, not the ground plane, is the reference. The
clearance is ``c_r = z_r − z_r⁰ ≥ 0``.

**Contact region.** Each point has an abscissa along the sole segment,
``α_r = (proj P_r − A)·(B − A)/|B − A|²`` (0 at the heel, 1 at the toe point;
the toe tip lies beyond 1). Taking the clearance as piecewise linear in ``α``
between the points (a rigid sole), the contact region is where it is at most
``clearance`` (default 10 mm: the compression of the plantar soft tissue, heel
pad 15–20 mm thick, under body weight, plus marker noise; a physical magnitude,
not fitted):

    [α_lo, α_hi] = hull { α : c(α) ≤ clearance }

at least ``min_length`` long (2 cm: a heel's contact patch at heel strike),
around the least-clearance point when no point is that low. The sole segment
of the DDCS becomes ``A' = A + α_lo (B − A)``, ``B' = A + α_hi (B − A)``:
heel strike puts the centre of pressure under the heel, heel off under the
metatarsal heads and toe off under the toes (the segment extends past the toe
point to the toe tip, where the trailing foot's load ends). Flat foot leaves
the whole segment, heel to toe tip.

**Support.** From each foot's own clearances (:func:`contact_feet`; the rule is
:func:`cfmest.method.support.contact_support`, docs/method.md §8): a foot is *low* (lowest sole point
within the contact height), *level* (least clearance within ``height_tolerance`` of the other foot's:
not held above it) and *touching* (least clearance within ``clearance``). Both low, level and slow
relative to each other is double support whatever the subpoint — standing, squatting, sitting down,
landing on both feet; a foot held above the other is off the ground unless the lower sole cannot carry
the wrench. The rest heights of both feet refer to one ground (:func:`rest_heights` with a tolerance:
a foot that never reached the ground has its rest heights lowered to it). (Using "one foot in contact"
for single support moved the load to a landing foot 10–20 ms early on the Hamner run, IK kinematics.)

Everything here is compiled (Numba) and runs inside the estimator's kernel
(:func:`cfmest.method.solve.solve_frames`); :func:`contact_region` is the same rule
on NumPy arrays for analysis and tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .vec3 import add, dot, norm, scale, sub
from .vec3 import jit as _jit


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of the contact regions (module docstring).

    Attributes:
        clearance: m; a sole point within this of its rest height is on the ground.
        min_length: m; shortest contact region along the sole segment.
        rest: "motion" (rest heights from the whole motion, :func:`rest_heights`; offline) or
            "running" (the lowest height seen so far, updated by every frame; causal, for a
            controller: until a foot has been flat once, its whole sole counts as on the ground).
        height_tolerance: m; two feet on one ground have their lowest sole points at one height:
            a foot whose lowest sole point is more than this above the other's is off the ground
            (the soft tissue under a loaded sole compresses ~1 cm; markers sit a few mm
            asymmetrically), whatever the motion's own minimum heights.
        cop_margin: m; a foot held above the other is still on the ground when the subpoint lies more
            than this outside the lower foot's sole polygon (one sole cannot carry that wrench; the
            kinematic centre of pressure is known to 1–2 cm in quasi-static stance).
        touch_speed: m/s; two feet both touching the ground (a sole point of each within
            ``clearance`` of its rest height) are in double support when they move relative to each
            other slower than this: soles on the ground do not move, so what they show is the
            kinematics' skating (markerless IK: up to 1.5 m/s on the OpenCap drop jump DJ2, the trial
            this bound was set on), while a swing foot passing within 1 cm of its rest height moves at
            3–5 m/s relative to the stance foot.
    """

    clearance: float = 0.010
    min_length: float = 0.02
    rest: str = "motion"
    height_tolerance: float = 0.015
    cop_margin: float = 0.02
    touch_speed: float = 2.0

    def __post_init__(self):
        if not (self.clearance > 0 and self.min_length > 0 and self.height_tolerance > 0
                and self.cop_margin >= 0 and self.touch_speed >= 0):
            raise ValueError(f"clearance, min_length and height_tolerance must be > 0, got {self.clearance}, "
                             f"{self.min_length}, {self.height_tolerance}")
        if self.rest not in ("motion", "running"):
            raise ValueError(f"rest must be 'motion' or 'running', got {self.rest!r}")


def foot_points(model) -> tuple[np.ndarray, np.ndarray]:
    """Heel, toe and sole points of each foot (left, right) in its joint's frame, in one (2, 2 + K, 3)
    array (unequal soles padded with their last point), and the rows each foot uses, (2,): the kernel's
    ``Settings.local`` and ``n_local``."""
    pts = []
    for side in ("left", "right"):
        ft = model.feet[side]
        g = ft.geometry
        pts.append(np.vstack([g.heel, g.toe, g.sole]) @ ft.placement.rotation.T + ft.placement.translation)
    local = np.zeros((2, max(len(p) for p in pts), 3))
    for k, p in enumerate(pts):
        local[k, :len(p)] = p
        local[k, len(p):] = p[-1]
    return local, np.array([len(p) for p in pts], np.int64)


def point_heights(model, placement: np.ndarray) -> np.ndarray:
    """Height above the ground plane of every point of both feet, (N, 2, 2 + K), from the feet's joint
    placements ``placement`` (N, 2, 4, 4) (what the estimator's Pinocchio calls give; NaN rows stay NaN)."""
    local = foot_points(model)[0]
    up = np.asarray(model.up, float)
    # u·(R p + t) = (Rᵀ u)·p + u·t for every point p of the foot
    Ru = np.einsum("nkij,i->nkj", placement[:, :, :3, :3], up)
    return np.matmul(Ru[:, :, None, :], local.transpose(0, 2, 1)[None])[:, :, 0, :] \
        + (placement[:, :, :3, 3] @ up)[:, :, None] - model.ground_height


def foot_placements(model, q: np.ndarray) -> np.ndarray:
    """The feet's joint placements (N, 2, 4, 4) over configurations ``q`` (N, nq): one forward
    kinematics pass per frame, on Pinocchio data of its own (safe beside other threads); frames with a
    non-finite entry are NaN."""
    m = model.model
    d = m.createData()
    oMi = d.oMi
    left, right = model.feet["left"].joint_id, model.feet["right"].joint_id
    q = np.atleast_2d(np.asarray(q, float))
    out = np.full((len(q), 2, 4, 4), np.nan)
    for i in np.flatnonzero(np.isfinite(q).all(axis=1)).tolist():
        pin.forwardKinematics(m, d, q[i])
        out[i, 0] = oMi[left].np
        out[i, 1] = oMi[right].np
    return out


def rest_heights(model, q: np.ndarray | None = None, heights: np.ndarray | None = None,
                 tolerance: float | None = None) -> np.ndarray:
    """Rest height of every point of both feet: its lowest height above the ground plane over the
    frames ``q`` (N, nq) (non-finite frames skipped), or over given :func:`point_heights`. Returns
    (2, 2 + K) in the kernel's row order, unequal soles padded with their last point.

    **One ground for both feet** (``tolerance``, m; :attr:`ContactConfig.height_tolerance`). In the
    model's reference pose (:attr:`cfmest.model.model.Model.reference_pose`: upright, both feet flat on
    one level) each point's height above the lowest point of both feet, ``o_r``, is where it sits above
    the sole (markers differ between the feet by up to ~2 cm in a scaled model). Each foot then tells
    where the ground is, ``g_k = min_r (z⁰_r − o_r)`` over its heel and toe points (the bearing points of
    a flat foot; a toe tip fixed on the foot body dips below its flat height at toe-off). A foot whose ``g_k`` lies more than
    ``tolerance`` above the other's never reached the ground in the motion (a foot held up through a
    one-leg stance): its rest heights are lowered by that excess, so that its clearance is its height
    above the ground the other foot stood on."""
    z = point_heights(model, foot_placements(model, q)) if heights is None else heights  # type: ignore[arg-type]
    with np.errstate(invalid="ignore"):
        rest = np.nanmin(np.where(np.isfinite(z), z, np.inf), axis=0) if len(z) else None
    if rest is None:
        return np.full(z.shape[1:], np.inf)
    if tolerance is not None and np.isfinite(rest).all():
        ref = point_heights(model, foot_placements(model, model.reference_pose()[None]))[0]
        if np.isfinite(ref).all():
            g = (rest - (ref - ref.min()))[:, :2].min(axis=1)  # heel and toe point: a flat foot's bearing points
            excess = g - g.min()
            rest = rest - np.where(excess > tolerance, excess, 0.0)[:, None]
    return rest


def flat_stance(model, q: np.ndarray | None, rest: np.ndarray, clearance: float,
                heights: np.ndarray | None = None) -> np.ndarray:
    """Whether each foot (left, right) is ever flat on the ground over the frames ``q`` (or given
    :func:`point_heights`): heel and toe point both within ``clearance`` of their rest heights
    (:func:`rest_heights`) in one frame.

    The rest heights are only the sole's heights on the ground when the foot is flat once: a
    motion that cuts a foot's stance off (a window from its toe-off to its next heel strike)
    gives that foot's heel and toe their lowest heights at different times, neither of them on
    the ground together. Returns (2,) bools."""
    z = point_heights(model, foot_placements(model, q)) if heights is None else heights  # type: ignore[arg-type]
    with np.errstate(invalid="ignore"):
        return np.all(z[:, :, :2] - rest[None, :, :2] <= clearance, axis=2).any(axis=0)


def contact_region(alpha: np.ndarray, clearance: np.ndarray, threshold: float) -> tuple[float, float]:
    """``(α_lo, α_hi)``: hull of the abscissae where the piecewise-linear clearance through the
    points ``(alpha, clearance)`` is at most ``threshold`` (NumPy statement of :func:`_region`);
    the least-clearance point's abscissa twice when none is."""
    order = np.argsort(alpha, kind="stable")
    a, c = np.asarray(alpha, float)[order], np.asarray(clearance, float)[order]
    return _region(a, c, len(a), threshold)


@_jit
def _region(a, c, n, threshold):
    """Contact interval of ``n`` points sorted by abscissa ``a`` with clearances ``c``."""
    lo, hi = math.inf, -math.inf
    for i in range(n):
        if c[i] <= threshold:
            lo, hi = min(lo, a[i]), max(hi, a[i])
        if i + 1 < n and (c[i] <= threshold) != (c[i + 1] <= threshold) and a[i + 1] > a[i]:
            x = a[i] + (threshold - c[i]) / (c[i + 1] - c[i]) * (a[i + 1] - a[i])  # where c(α) = threshold
            lo, hi = min(lo, x), max(hi, x)
    if lo > hi:  # no point low enough: the least-clearance one
        best = 0
        for i in range(n):
            if c[i] < c[best]:
                best = i
        lo = hi = a[best]
    return lo, hi


@_jit
def _foot_region(H, J, v, local, n_local, rest, update, up, h, threshold, min_length):
    """One foot: ``(A', B', in contact, velocity of its least-clearance point, α_lo · |AB|)``.

    ``rest`` (2 + K,) is lowered to the current heights first when ``update``."""
    o0, o1, o2 = H[0, 3], H[1, 3], H[2, 3]
    n = n_local
    P = np.empty((n, 3))
    for r in range(n):
        x, y, z = local[r, 0], local[r, 1], local[r, 2]
        P[r, 0] = H[0, 0] * x + H[0, 1] * y + H[0, 2] * z + o0
        P[r, 1] = H[1, 0] * x + H[1, 1] * y + H[1, 2] * z + o1
        P[r, 2] = H[2, 0] * x + H[2, 1] * y + H[2, 2] * z + o2
    z = np.empty(n)
    G = np.empty((n, 3))  # projections on the ground
    for r in range(n):
        z[r] = P[r, 0] * up[0] + P[r, 1] * up[1] + P[r, 2] * up[2] - h
        for x in range(3):
            G[r, x] = P[r, x] - z[r] * up[x]
        if update and z[r] < rest[r]:
            rest[r] = z[r]
    A = (G[0, 0], G[0, 1], G[0, 2])
    w = sub((G[1, 0], G[1, 1], G[1, 2]), A)
    ww = dot(w, w)
    L = math.sqrt(ww)
    alpha, clear = np.empty(n), np.empty(n)
    best, cmin = 0, math.inf
    for r in range(n):
        alpha[r] = ((G[r, 0] - A[0]) * w[0] + (G[r, 1] - A[1]) * w[1] + (G[r, 2] - A[2]) * w[2]) / ww
        clear[r] = z[r] - rest[r]
        if clear[r] < cmin:
            best, cmin = r, clear[r]
    zlow = math.inf  # the lowest sole point's height (the rows after heel and toe)
    for r in range(2, n):
        zlow = min(zlow, z[r])
    if n <= 2:
        zlow = min(z[0], z[1])
    # the region relative to the least-clearance point: a foot whose kinematics float or sink as a
    # whole (video IK, rest heights taken in another posture) keeps the part of its sole that is lowest
    rel = np.empty(n)
    for r in range(n):
        rel[r] = clear[r] - cmin
    order = np.argsort(alpha, kind="mergesort")  # stable
    lo, hi = _region(alpha[order], rel[order], n, threshold)
    half = 0.5 * min_length / L
    if hi - lo < 2.0 * half:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - half, mid + half
    Ap, Bp = add(A, scale(lo, w)), add(A, scale(hi, w))
    # velocity of the least-clearance point: v_o + ω × (p − o), (v_o, ω) = J v
    t = np.zeros(6)
    for col in range(v.shape[0]):
        for x in range(6):
            t[x] += J[x, col] * v[col]
    rx, ry, rz = P[best, 0] - o0, P[best, 1] - o1, P[best, 2] - o2
    vel = (t[0] + t[4] * rz - t[5] * ry, t[1] + t[5] * rx - t[3] * rz, t[2] + t[3] * ry - t[4] * rx)
    return Ap, Bp, cmin, vel, lo * L, zlow


@_jit
def contact_feet(placement, jacobian, velocity, local, n_local, rest, options, up, h, max_speed, max_height):
    """Both feet of one frame (module docstring), for :func:`cfmest.method.solve.solve_frames`.

    Args:
        placement: (2, 4, 4), jacobian: (2, 6, nv), velocity: (nv,) — the frame's rows.
        rest: (2, 2 + K) rest heights (lowered in place when ``options[0]`` is ``"running"``).
        options: ``(update rest, clearance, min_length, continuity kind, height tolerance, CoP margin,
            whole sole left, whole sole right)`` (the last two: a foot never flat, its region the whole sole).
        max_height: the contact height (m; :class:`cfmest.method.support.SupportConfig`).

    Returns:
        ``(A, B, C, D, speed, low, level, touch, offset left)``: the shortened sole segments; the
        horizontal speed of the feet's least-clearance points relative to each other (m/s); each foot
        ``low`` (its lowest sole point within ``max_height`` of the ground), ``level`` (its least
        clearance within the height tolerance of the other foot's: not held above it) and ``touch``
        (a sole point within the clearance of its rest height), 2-tuples of bools; and how far ``A'``
        is from the heel along the left segment (m).
    """
    update, threshold, min_length, tol = options[0] != 0.0, options[1], options[2], options[4]
    # a foot never flat in the motion (options[6], options[7]): its whole sole, the paper's segment
    t0 = math.inf if options[6] != 0.0 else threshold
    t1 = math.inf if options[7] != 0.0 else threshold
    A, B, c0, v0, off0, z0 = _foot_region(placement[0], jacobian[0], velocity, local[0], n_local[0], rest[0],
                                          update, up, h, t0, min_length)
    C, D, c1, v1, _, z1 = _foot_region(placement[1], jacobian[1], velocity, local[1], n_local[1], rest[1],
                                       update, up, h, t1, min_length)
    cm = min(c0, c1)
    rel = sub(v0, v1)
    rel = sub(rel, scale(dot(rel, up), up))  # horizontal
    return (A, B, C, D, norm(rel), (z0 <= max_height, z1 <= max_height),
            (c0 - cm <= tol, c1 - cm <= tol), (c0 <= threshold, c1 <= threshold), off0)
