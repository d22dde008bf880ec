"""How measured loads fit the motion: each plate's centre of pressure against the foot it acts on.

A measured ground load is applied to a foot (an ExternalLoads document names the body; a plain
GRF file's plates are assigned stance by stance to the foot under them, :func:`assign_plates`).
Where the plate carries weight, its centre of pressure (CoP) lies under that foot's sole: the
model's forward kinematics of the motion place the sole points (:func:`cfmest.app.flags.sole_points`),
and the CoP's distance outside their hull on the ground plane is checked. The rules
(docs/flags.md, *Measured loads*):

* **loaded**: a plate's frames with more than :data:`~cfmest.osim.grf.LOADED_N` of vertical force (the
  plates' noise floor); every judgement below is weighted by the force, so that the plate's noise
  at touch-down and lift-off weighs little.
* **force direction**: the ground pushes (it cannot pull) within the friction cone, and shoe
  friction stays below 1, so a ground reaction lies within 45° of the up axis. When more than
  half of the loaded force lies outside that cone, the loads are refused: their up axis is not the
  model's (Z-up data on a Y-up model) or they point down (the load on the plate, not on the foot).
* **fit**: a loaded frame fits when the CoP lies within ``r (1 + 0.1 BW / F)`` outside the foot's
  sole hull, ``r`` = :data:`FIT_FRACTION` of the foot's sole length (about 0.14 m for an adult),
  ``F`` the plate's vertical force, ``BW`` the body weight: the shoe reaches 1-2 cm beyond the
  sole landmarks and the foot's kinematics err by 1-2 cm; a CoP is a moment over a force, so its
  error grows as the force vanishes (at touch-down and lift-off it runs to the heel's edge or
  the toe tip): the second term is the CoP error of a moment error ``0.1 BW r``, ``r`` at a tenth
  of the body weight (:data:`LOW_LOAD`). The two soles are a step apart in double support
  (0.3-0.5 m in walking) and at least a step width in single support.
* **systematic mix-ups, refused**: when the misfitting frames carry more than :data:`SYSTEMATIC`
  of the loaded force of the file, or of one ExternalForce carrying at least :data:`PLATE_SHARE`
  of it. The reason given: the CoP in millimetres (more than :data:`MM_FAR` from the feet, and under
  them once divided by 1000), left and right
  swapped (each misfitting force lies under the *other* foot), an ExternalForce on the wrong foot
  (one of them under the other foot), or loads that do not match the feet (another trial, another
  lab origin). A file that carries no load at all (no enabled force, or none above the noise
  floor) is refused too.
* **a few misfitting frames, flagged**: otherwise the misfitting frames are named in one warning;
  the comparison of ``estimate --measured`` leaves them out for that foot
  (:func:`cfmest.app.pipeline.measured_at_frames`), ``id`` applies the loads as given.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..method.contact import foot_placements
from ..method.support import ground_basis
from ..osim.grf import LOADED_N, stances
from ..osim.loads import MeasuredLoads
from .flags import hull_distance, sole_points

SIDES = ("left", "right")
#: a loaded frame fits its foot when its CoP is at most this fraction of the foot's sole length outside its sole
FIT_FRACTION = 0.5
#: fraction of body weight: below it the fit distance grows as 1/force (a CoP error is a moment error over the force)
LOW_LOAD = 0.1
#: cos 45°: a ground reaction lies within the friction cone of a coefficient below 1
MIN_UP_COSINE = float(np.cos(np.pi / 4))
#: misfitting share of the loaded force (of the file, or of one force) above which the loads are refused
SYSTEMATIC = 0.5
#: an ExternalForce is judged on its own when it carries at least this share of the file's loaded force
PLATE_SHARE = 0.1
#: millimetres read as metres
MM = 1000.0
#: m; CoPs in millimetres lie farther than this from the feet (no force-plate laboratory is that large): nearer,
#: a CoP that fits once divided by 1000 is only near the lab's origin
MM_FAR = 20.0


@dataclass(frozen=True, eq=False)
class PlateFit:
    """One plate (ExternalForce, or plate of a GRF file) over the frames.

    Attributes:
        name: its name in the file.
        body: the body it is applied to ("" for a GRF plate).
        side: (N,) the foot it is on per frame (0 left, 1 right), -1 unloaded or not on a foot.
        weight: (N,) its vertical force where loaded on a foot, else 0 (N).
        distance: (N, 2) m, its CoP outside the left and right sole hulls (NaN unloaded).
        allowance: (N, 2) m, the fit distance of each foot at the plate's force (module docstring).
        misfit: (N,) frames where it is loaded on a foot and its CoP is farther than the fit distance.
    """

    name: str
    body: str
    side: np.ndarray = field(repr=False)
    weight: np.ndarray = field(repr=False)
    distance: np.ndarray = field(repr=False)
    allowance: np.ndarray = field(repr=False)
    misfit: np.ndarray = field(repr=False)


@dataclass(frozen=True, eq=False)
class LoadsFit:
    """How the loads of a file fit the feet of a motion (module docstring).

    Attributes:
        path: the loads file.
        time: (N,) s.
        plates: ``{name: PlateFit}``.
        reach: (2,) m, the fit distance of the left and right foot.
        excluded: (N, 2) frames where a load on the left / right foot does not fit it.
        unassigned: ``{plate: (N,) bool}``, loaded frames of a GRF plate that no foot could be given
            (no finite CoP over the stance): both feet are excluded there.
    """

    path: str
    time: np.ndarray = field(repr=False)
    plates: dict = field(repr=False)
    reach: np.ndarray = field(repr=False)
    excluded: np.ndarray = field(repr=False)
    unassigned: dict = field(default_factory=dict, repr=False)

    def misfits(self) -> list[str]:
        """One text per run of misfitting frames of a plate: name, times and CoP distance."""
        out = []
        for name, p in self.plates.items():
            for a, b in stances(p.misfit):
                k = int(p.side[a])
                d = float(np.nanmedian(p.distance[a:b, k]))
                out.append(f"{name!r} {self.time[a]:.3f}-{self.time[b - 1]:.3f} s ({b - a} frame{'s' * (b - a > 1)}, "
                           f"CoP {d:.2f} m outside the {SIDES[k]} sole)")
        for name, lost in self.unassigned.items():
            for a, b in stances(lost):
                out.append(f"{name!r} {self.time[a]:.3f}-{self.time[b - 1]:.3f} s (no finite centre of pressure: under "
                           "neither foot)")
        return out

    def warning(self, applied: bool = False) -> str:
        """One line naming the misfitting frames ("" when every loaded frame fits)."""
        runs = self.misfits()
        if not runs:
            return ""
        n = int(self.excluded.any(axis=1).sum())
        what = ("the loads are applied as given there" if applied
                else "those frames of that foot are left out of the comparison")
        return (f"{n} of {len(self.time)} frames have a load whose centre of pressure is not under its foot (more "
                f"than half a sole length, {self.reach.min():.2f} m, outside it, more at low loads): {'; '.join(runs)}; "
                f"{what}")

    def to_dict(self) -> dict:
        return {"fit_distance_m": [float(x) for x in self.reach], "misfitting_frames": int(self.excluded.any(axis=1).sum()),
                "misfits": self.misfits()}


def fit_distances(model) -> np.ndarray:
    """(2,) m: :data:`FIT_FRACTION` of each foot's sole length (the largest distance between its sole points)."""
    out = []
    for side in SIDES:
        s = np.asarray(model.feet[side].geometry.sole, float)
        out.append(FIT_FRACTION * float(np.max(np.linalg.norm(s[:, None] - s[None], axis=2))))
    return np.array(out)


def foot_side(model, body: str) -> int:
    """0/1 when ``body`` is a foot body of the model or lies below one (its toes), else -1."""
    pm = model.model
    if not body or not pm.existFrame(body):
        return -1
    joint = pm.frames[pm.getFrameId(body)].parentJoint
    for k, side in enumerate(SIDES):
        if model.feet[side].geometry.body == body or model.feet[side].joint_id in list(pm.supports[joint]):
            return k
    return -1


def check_direction(forces: dict, up, path, weights: dict | None = None) -> None:
    """Refuse loads whose force is not mostly upward (module docstring).

    Args:
        forces: ``{name: (N, 3)}`` ground reactions on the feet at the frames.
        up: the model's up axis.

    Raises:
        InputError: naming the file, the dominant axis of the forces and the likely cause.
    """
    u = np.asarray(up, float)
    F = np.concatenate([np.asarray(f, float) for f in forces.values()]) if forces else np.zeros((0, 3))
    F = F[np.isfinite(F).all(axis=1)]
    mag = np.linalg.norm(F, axis=1)
    on = mag > LOADED_N
    if not on.any():
        return
    F, mag = F[on], mag[on]
    cosine = (F @ u) / mag
    upward = float(mag[cosine >= MIN_UP_COSINE].sum() / mag.sum())
    if upward >= 1.0 - SYSTEMATIC:
        return
    total = F.sum(axis=0)
    i = int(np.argmax(np.abs(total)))
    axis = f"{'+-'[int(total[i] < 0)]}{'xyz'[i]}"
    up_name = _axis_name(u)
    if float(total @ u) < -MIN_UP_COSINE * float(np.linalg.norm(total)):
        raise InputError(f"the measured forces point down ({axis}, against the model's up axis {up_name}) for "
                         f"{1 - upward:.0%} of the load: the forces on the plate rather than on the foot? (a ground "
                         "reaction pushes the foot up)", path)
    raise InputError(f"the measured forces point mostly along {axis}, not up the model's {up_name} axis "
                     f"({1 - upward:.0%} of the load more than 45° from it; a ground reaction stays within the "
                     f"friction cone): a wrong up axis (e.g. Z-up loads on a Y-up model)? rotate the loads into the "
                     "model's axes", path)


def _axis_name(u: np.ndarray) -> str:
    i = int(np.argmax(np.abs(u)))
    if abs(u[i]) > 0.999:
        return f"{'+-'[int(u[i] < 0)]}{'xyz'[i]}"
    return "(" + ", ".join(f"{x:g}" for x in u) + ")"


def assign_plates(force: dict, distance: dict, up) -> dict:
    """Each GRF plate's stances to a foot: ``{plate: (N,) side, -1 unloaded}``.

    A stance (a run of frames above :data:`~cfmest.osim.grf.LOADED_N` vertically) goes to the foot
    whose sole hull is nearest the plate's CoP, in the force-weighted median over the stance (the
    lower median distance); whether it fits that foot is judged afterwards (:func:`check_loads`).

    Args:
        force: ``{plate: (N, 3)}`` at the frames. distance: ``{plate: (N, 2)}`` CoP outside each sole.
    """
    u = np.asarray(up, float)
    out = {}
    for name, f in force.items():
        fz = np.nan_to_num(np.asarray(f, float) @ u)
        own = np.full(len(fz), -1)
        for a, b in stances(fz > LOADED_N):
            d = distance[name][a:b]
            med = [_weighted_median(d[:, k], fz[a:b]) for k in (0, 1)]
            if np.isfinite(med).any():
                own[a:b] = int(np.nanargmin(med))
        out[name] = own
    return out


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    ok = np.isfinite(x) & (w > 0)
    if not ok.any():
        return np.nan
    x, w = x[ok], w[ok]
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][np.searchsorted(c, 0.5 * c[-1])])


def sole_hull_distances(model, q, points: dict) -> dict:
    """``{name: (N, 2)}`` m: each point series (N, 3) outside the left and right sole hulls on the ground
    plane, at configurations ``q`` (N, nq); NaN where a point or ``q`` is not finite."""
    up = np.asarray(model.up, float)
    B = np.stack(ground_basis(up))
    with np.errstate(invalid="ignore"):
        soles2 = sole_points(model, foot_placements(model, q)) @ B.T  # (N, 2, K, 2)
    ok_q = np.isfinite(soles2).all(axis=(1, 2, 3))
    out = {}
    for name, p in points.items():
        p2 = np.asarray(p, float) @ B.T
        d = np.full((len(p2), 2), np.nan)
        rows = np.flatnonzero(ok_q & np.isfinite(p2).all(axis=1))
        if len(rows):
            for k in (0, 1):
                d[rows, k] = hull_distance(soles2[rows, k], p2[rows])
        out[name] = d
    return out


def check_loads(model, loads: MeasuredLoads, times, q, force: dict | None = None, point: dict | None = None,
                applied: bool = False) -> LoadsFit:
    """Check measured loads against the feet of a motion; refuse systematic mix-ups (module docstring).

    Args:
        model: the model, with its feet.
        loads: the measured loads (:func:`~cfmest.osim.loads.read_measured_loads`).
        times: (N,) frame times; q: (N, nq) configurations there.
        force, point: ``{name: (N, 3)}`` each plate's force and CoP at the frames (default: linearly
            interpolated from the file, zero outside its record).
        applied: the loads are applied as given (``cfmest id``): the warning says so.

    Returns:
        The fit. Warns (one line naming the file) when some frames do not fit.

    Raises:
        InputError: a systematic mix-up or an empty file, naming the file and the reason.
    """
    import warnings

    path = loads.path
    times = np.asarray(times, float)
    if not loads.wrenches:
        raise InputError("the loads file has no enabled force (every ExternalForce disabled?): it carries no load; "
                         "leave the option out for a motion without measured loads", path)
    if force is None or point is None:
        force, point = {}, {}
        for name, w in loads.wrenches.items():
            force[name] = _lerp(w.time, w.force, times)
            point[name] = _lerp(w.time, w.point, times)
    up = np.asarray(model.up, float)
    n = len(times)
    feet = model.feet or {}
    side_of_body = {name: (foot_side(model, w.body) if feet and not loads.grf else -1)
                    for name, w in loads.wrenches.items()}
    ground = {k: f for k, f in force.items() if loads.grf or side_of_body[k] >= 0}
    check_direction(ground, up, path)
    peak = max((float(np.nanmax(np.abs(np.nan_to_num(f @ up)), initial=0.0)) for f in force.values()), default=0.0)
    if peak <= LOADED_N:
        raise InputError(f"no measured force exceeds {LOADED_N:g} N over the motion (the largest vertical force is "
                         f"{peak:.3g} N): the loads carry nothing; leave the option out for a motion without "
                         "measured loads", path)
    reach = fit_distances(model) if feet else np.full(2, np.nan)
    empty = LoadsFit(path, times, {}, reach, np.zeros((n, 2), bool))
    if not feet or q is None:
        return empty
    names = [k for k in force if loads.grf or side_of_body[k] >= 0]
    if not names:
        return empty
    dist = sole_hull_distances(model, q, {k: point[k] for k in names})
    if loads.grf:
        owner = assign_plates({k: force[k] for k in names}, dist, up)
    plates = {}
    rows = np.arange(n)
    bw = model.total_mass * float(np.linalg.norm(model.model.gravity.linear))
    for k in names:
        fz = np.nan_to_num(force[k] @ up)
        side = owner[k] if loads.grf else np.full(n, side_of_body[k])
        side = np.where(fz > LOADED_N, side, -1)  # a stance's frames without a finite CoP stay on its foot
        allow = reach[None, :] * (1.0 + LOW_LOAD * bw / np.maximum(fz, LOADED_N))[:, None]
        own = np.where(side >= 0, dist[k][rows, np.clip(side, 0, 1)], np.nan)
        misfit = (side >= 0) & (own > allow[rows, np.clip(side, 0, 1)])
        plates[k] = PlateFit(k, loads.wrenches[k].body, side, np.where(side >= 0, fz, 0.0), dist[k], allow, misfit)
    _refuse_systematic(model, loads, plates, point, q)
    excluded = np.zeros((n, 2), bool)
    for p in plates.values():
        for k in (0, 1):
            excluded[:, k] |= p.misfit & (p.side == k)
    unassigned = {}
    if loads.grf:
        for k in names:
            lost = (np.nan_to_num(force[k] @ up) > LOADED_N) & (owner[k] < 0)
            if lost.any():
                unassigned[k] = lost
                excluded |= lost[:, None]
    fit = LoadsFit(path, times, plates, reach, excluded, unassigned)
    line = fit.warning(applied)
    if line:
        warnings.warn(f"{path}: {line}", stacklevel=1)  # one location: shown once for the raw and matched comparisons
    return fit


def _lerp(t, Y, times):
    return np.stack([np.interp(times, t, Y[:, i], left=0.0, right=0.0) for i in range(3)], axis=1)


def _share(mask, w) -> float:
    total = float(w.sum())
    return float(w[mask].sum()) / total if total > 0 else 0.0


def _refuse_systematic(model, loads: MeasuredLoads, plates: dict, point: dict, q) -> None:
    """Raise when the misfitting frames are systematic (module docstring), with the reason."""
    path = loads.path
    w_all = np.concatenate([p.weight for p in plates.values()])
    mis_all = np.concatenate([p.misfit for p in plates.values()])
    total = float(w_all.sum())
    if total <= 0:
        return
    judged = [p for p in plates.values() if not loads.grf and float(p.weight.sum()) >= PLATE_SHARE * total
              and _share(p.misfit, p.weight) > SYSTEMATIC]
    if _share(mis_all, w_all) <= SYSTEMATIC and not judged:
        return
    bad = [p for p in plates.values() if p.misfit.any()]
    # millimetres: the misfitting CoPs fit once divided by 1000
    scaled = sole_hull_distances(model, q, {p.name: point[p.name] / MM for p in bad})
    mm_w = mis_w = 0.0
    for p in bad:
        d = scaled[p.name]
        rows = np.arange(len(d))
        fits = (d <= p.allowance).any(axis=1) if loads.grf else \
            d[rows, np.clip(p.side, 0, 1)] <= p.allowance[rows, np.clip(p.side, 0, 1)]
        mm_w += float(p.weight[p.misfit & fits].sum())
        mis_w += float(p.weight[p.misfit].sum())
    med = float(np.nanmedian(np.concatenate([p.distance[p.misfit, p.side[p.misfit]] for p in bad])))
    if mis_w > 0 and mm_w / mis_w > SYSTEMATIC and med > MM_FAR:
        raise InputError(f"the measured centres of pressure lie {med:.3g} m from the feet, and under them once divided "
                         f"by 1000: they are in millimetres (OpenSim reads metres); convert the point columns to "
                         "metres", path)
    if not loads.grf:
        other = {}
        for p in bad:
            k = int(p.side[p.side >= 0][0])
            under_other = p.misfit & (p.distance[:, 1 - k] <= p.allowance[:, 1 - k])
            other[p.name] = (k, _share(under_other, p.weight), _share(p.misfit, p.weight))
        crossed = {name: v for name, v in other.items() if v[1] > SYSTEMATIC}
        sides = {v[0] for v in crossed.values()}
        if crossed and sides == {0, 1} and len(crossed) == len([p for p in plates.values() if p.weight.any()]):
            parts = "; ".join(f"{name!r} on {plates[name].body} lies under the {SIDES[1 - k]} foot for {s:.0%} of its "
                              f"load" for name, (k, s, _) in crossed.items())
            raise InputError(f"left and right swapped: each measured load's centre of pressure lies under the other "
                             f"foot ({parts}); swap the ExternalForces' applied_to_body", path)
        for name, (k, s, _) in crossed.items():
            raise InputError(f"ExternalForce {name!r} is applied to {plates[name].body} (the {SIDES[k]} foot) but its "
                             f"centre of pressure lies under the {SIDES[1 - k]} foot for {s:.0%} of its load; apply it "
                             f"to the {SIDES[1 - k]} foot", path)
    which = max(bad, key=lambda p: float(p.weight[p.misfit].sum()))
    share = _share(which.misfit, which.weight)
    where = f"ExternalForce {which.name!r} on {which.body}" if which.body else f"plate {which.name!r}"
    raise InputError(f"the measured loads do not match the feet of the motion: {where} has its centre of pressure "
                     f"more than its fit distance ({float(which.allowance.min()):.2f} m or more: half a sole length, more at "
                     f"low loads) outside its foot's sole for {share:.0%} of its load "
                     f"(median {med:.2f} m outside the sole): loads of another trial, or the motion and loads in "
                     "different lab frames?", path)
