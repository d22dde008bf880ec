"""Foot geometry: the sole segment (heel A → toe B) and a sole polygon per foot.

The method (docs/method.md §4) puts each foot's centre of pressure on a
segment fixed on the foot body, from a heel point to a toe point, and
decides single support with a sole polygon (§3). Both are stored in the body
frame of the foot (the body that the measured loads are applied to, e.g.
``calcn_r``) and projected on the ground plane at run time.

Default geometry, from anatomy (never tuned to a trial):

* heel point = the heel marker (posterior calcaneus);
* toe point = midpoint of the lateral and medial toe markers, i.e. the fifth
  and first metatarsal heads. The foot body that carries the load in the
  OpenSim gait models (``calcn``) ends at the metatarsophalangeal joints; the
  toes are a separate body, and a centre of pressure on the calcaneus body can
  only travel to its distal end.
* sole polygon = six points: the two metatarsal heads, the toe tip, the
  lateral midfoot marker, and two heel points placed either side of the heel
  marker, across the foot, half the forefoot width apart (heel breadth is about
  half to two thirds of the forefoot breadth).

Without markers, the heel point is the foot body's origin projected to its
lowest point, and the toe point the origin of its child (toes) body, when
there is one. Any of these can be overridden.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError

SIDES = ("left", "right")


@dataclass(frozen=True)
class FootGeometry:
    """One foot's contact geometry, in the foot body's frame (m).

    Attributes:
        body: Name of the foot body (a URDF link / Pinocchio frame).
        heel: Point A (left) or C (right) of the sole segment, shape (3,).
        toe: Point B (left) or D (right), shape (3,).
        sole: Sole polygon points, shape (K, 3), K >= 3 (default 6).
    """

    body: str
    heel: np.ndarray
    toe: np.ndarray
    sole: np.ndarray

    def __post_init__(self):
        for name in ("heel", "toe", "sole"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.heel.shape != (3,) or self.toe.shape != (3,):
            raise ModelError(f"foot {self.body!r}: heel and toe must be 3-vectors, got {self.heel.shape}, {self.toe.shape}")
        if self.sole.ndim != 2 or self.sole.shape[1] != 3 or self.sole.shape[0] < 3:
            raise ModelError(f"foot {self.body!r}: sole polygon must be (K>=3, 3), got {self.sole.shape}")
        if np.linalg.norm(self.toe - self.heel) < 1e-3:
            raise ModelError(f"foot {self.body!r}: heel and toe points coincide")

    def to_dict(self) -> dict:
        return {"body": self.body, "heel": self.heel.tolist(), "toe": self.toe.tolist(), "sole": self.sole.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "FootGeometry":
        return cls(d["body"], d["heel"], d["toe"], d["sole"])


#: a leading side letter glued to the rest: ``rHeel``; ``RHeel``/``RFoot`` (the rest in CamelCase); or a
#: Plug-in-Gait style capital before a foot or ankle role (``RHEE``, ``LCAL``, ``RTOE``, ``LMT5``, ``RANK``),
#: not before any capital (``LUMBAR``, ``ROOT`` name no side)
_GLUED = r"(?=[A-Z][a-z]|HEE|CAL|TOE|MT\d|MET|ANK|FOO|FT\b|MMAL|LMAL)"
_SIDE_PATTERNS = {
    "right": (re.compile(r"(^|[._\-\s])(r|right)([._\-\s]|$)", re.I), re.compile(r"^r(?=[A-Z])"),
              re.compile(r"^R" + _GLUED)),
    "left": (re.compile(r"(^|[._\-\s])(l|left)([._\-\s]|$)", re.I), re.compile(r"^l(?=[A-Z])"),
             re.compile(r"^L" + _GLUED)),
}


def side_of(name: str) -> str | None:
    """'left'/'right' from a body or marker name (``calcn_r``, ``R.Heel``, ``LeftFoot``), else None."""
    low = name.lower()
    if "right" in low:
        return "right"
    if "left" in low:
        return "left"
    hits = [s for s, pats in _SIDE_PATTERNS.items() if any(p.search(name) for p in pats)]
    return hits[0] if len(hits) == 1 else None


_FOOT_BODY = re.compile(r"calcn|calcaneus|foot|heel", re.I)


def find_foot_bodies(body_names: list[str]) -> dict[str, str]:
    """Map 'left'/'right' to the foot body names.

    Raises:
        ModelError: When either foot cannot be identified (message lists the bodies).
    """
    out = {}
    for side in SIDES:
        cands = [b for b in body_names if _FOOT_BODY.search(b) and side_of(b) == side]
        if len(cands) == 1:
            out[side] = cands[0]
        elif len(cands) > 1:
            # prefer calcaneus-like names over e.g. 'foot_mesh'
            pref = [b for b in cands if re.search(r"calcn|calcaneus", b, re.I)] or cands
            out[side] = sorted(pref, key=len)[0]
    missing = [s for s in SIDES if s not in out]
    if missing:
        raise ModelError(
            f"cannot identify the {' and '.join(missing)} foot body (looked for names with calcn/foot/heel and a side); "
            f"bodies: {', '.join(body_names)}"
        )
    return out


def _letters(name: str, side: str) -> str:
    """A marker name reduced to lower-case letters and digits, its side mark removed
    (``R.Toe.Lat`` → ``toelat``, ``RMT5`` → ``mt5``, ``r_5meta_study`` → ``5metastudy``)."""
    low = name.lower()
    s = side[0]
    low = re.sub(rf"(^|[._\-\s]){s}([._\-\s]|$)", " ", low)  # r_..., ..._r, R.
    low = re.sub(rf"(^|[._\-\s]){side}", " ", low)  # right..., left...
    low = re.sub(r"[^a-z0-9]", "", low)
    if name[:1].upper() == s.upper() and name[1:2].isupper() and low.startswith(s):  # RCAL, LMT5
        low = low[1:]
    return low


#: Marker roles on a foot body, recognised in the marker's reduced name (:func:`_letters`), first match wins.
#: Plug-in-Gait/OpenCap names (CAL, MT5, TOE; OpenCap's ``r_calc_study``, ``r_5meta_study``, ``r_toe_study``),
#: OpenSim's gait models' (Heel, Toe.Lat, Toe.Med, Toe.Tip) and video keypoints' (Heel, SmallToe, BigToe).
_ROLES = (
    ("heel", re.compile(r"heel|hee$|^cal|calc")),
    ("lateral", re.compile(r"toelat|lattoe|mt5|5mt|5meta|meta5|mth5|vmh|smalltoe")),
    ("medial", re.compile(r"toemed|medtoe|mt1|1mt|1meta|meta1|mth1|bigtoe")),
    ("tip", re.compile(r"toetip|tiptoe|hallux|^hlx")),
    ("midfoot_lat", re.compile(r"midfootlat|latmidfoot")),
    ("toe", re.compile(r"toe")),
)


def marker_roles(markers: dict[str, np.ndarray], side: str) -> dict[str, np.ndarray]:
    """``{role: location}`` of the markers on one foot body (roles of :data:`_ROLES`; the first marker per role).

    Markers that name the other side are skipped; a name without a side mark is taken for this foot
    (it is on this foot's body)."""
    other = "left" if side == "right" else "right"
    out: dict[str, np.ndarray] = {}
    for name, loc in markers.items():
        if side_of(name) == other:
            continue
        letters = _letters(name, side)
        for role, pattern in _ROLES:
            if pattern.search(letters):
                out.setdefault(role, np.asarray(loc, float))
                break
    return out


def geometry_from_markers(body: str, side: str, markers: dict[str, np.ndarray]) -> FootGeometry | None:
    """Default geometry (module docstring) from the markers on ``body``; None if they are missing.

    Needs a heel marker and the lateral and medial metatarsal heads; where only a toe marker
    stands beside the fifth metatarsal (Plug-in-Gait's and OpenCap's CAL, MT5, TOE), the toe
    marker, on the second metatarsal head, is taken for the medial point.
    """
    roles = marker_roles(markers, side)
    heel, lat = roles.get("heel"), roles.get("lateral")
    med = roles.get("medial", roles.get("toe"))
    if heel is None or lat is None or med is None:
        return None
    tip = roles.get("tip")
    mid_lat = roles.get("midfoot_lat")
    toe = 0.5 * (lat + med)
    across = lat - med
    if tip is None:
        tip = toe + 0.35 * (toe - heel)
    if mid_lat is None:
        mid_lat = heel + 0.6 * (lat - heel)
    half = 0.25 * across  # heel points half a forefoot width apart
    sole = np.array([heel + half, mid_lat, lat, tip, med, heel - half])
    return FootGeometry(body, heel, toe, sole)


#: A body whose origin lies more than this below the foot body's origin in the reference pose (upright,
#: feet flat) is a segment under the foot: the toes of the gait models lie within 2–5 mm of the calcaneus
#: origin's level, the calcaneus 4 cm under the talus and 40 cm under the tibia (m).
BELOW_FOOT = 0.02
#: A foot body's origin lies at most this above the model's lowest body origin in the reference pose: the
#: feet are a standing model's lowest parts (the ankle stands ~8 cm, the knee ~45 cm above the heel) (m).
ABOVE_GROUND = 0.15


@dataclass(frozen=True)
class BodyLayout:
    """A model's bodies in its reference pose (world frame), for :func:`check_feet`.

    Attributes:
        names: body names.
        origin: (B, 3) each body's origin.
        parent: index into ``names`` of each body's parent body, -1 for a body fixed to the world's root.
        up: unit up axis.
        massive: which bodies have mass; massless links (the intermediate links of a multi-axis joint,
            at the joint's position, e.g. the root's first translation at the ground's origin) are left out
            of the heights compared.
    """

    names: tuple[str, ...]
    origin: np.ndarray
    parent: tuple[int, ...]
    up: np.ndarray
    massive: np.ndarray  #: (B,) bool: the body has mass (not a massless link of a multi-axis joint)

    def descendants(self, i: int) -> list[int]:
        """Indices of the bodies below body ``i`` in the tree (children, their children, ...)."""
        out, frontier = [], [i]
        while frontier:
            kids = [k for k, p in enumerate(self.parent) if p in frontier]
            out += kids
            frontier = kids
        return out

    def tree(self, i: int) -> list[int]:
        """The bodies of body ``i``'s tree: its topmost ancestor (a body on the world's root) and all below it
        (a model's separate trees, e.g. a platform beside the human, are apart)."""
        while self.parent[i] >= 0:
            i = self.parent[i]
        return [i] + self.descendants(i)

    def height(self) -> np.ndarray:
        return self.origin @ self.up

    def fits(self, i: int) -> bool:
        """Body ``i`` is the lowest of its own chain and among the lowest bodies of its tree."""
        h = self.height()
        below = [k for k in self.descendants(i) if self.massive[k]]
        return (not below or h[below].min() >= h[i] - BELOW_FOOT) and h[i] <= self.lowest(i) + ABOVE_GROUND

    def lowest(self, i: int) -> float:
        """Height of the lowest body with mass of body ``i``'s tree (``i`` itself included)."""
        h = self.height()
        return float(min(h[i], min((h[k] for k in self.tree(i) if self.massive[k]), default=h[i])))


def check_feet(layout: BodyLayout, feet: dict[str, FootGeometry], points: dict[str, np.ndarray]) -> str:
    """Why the feet ``feet`` do not fit the model, or ``""``.

    Feet fit when they are two distinct bodies, neither on the other's chain, each the lowest body of its
    own leg (:meth:`BodyLayout.fits`: no body below it lies more than :data:`BELOW_FOOT` lower, and it lies
    within :data:`ABOVE_GROUND` of the lowest body of its tree), and the left one on the model's left. With the
    forward axis ``f`` the mean heel→toe direction of the two feet on the ground plane and the left axis
    ``l = up × f`` (right-handed axes: forward × left = up), the left foot's centre (the mean of its
    geometry's points ``points[side]``, world frame) must have the larger ``l``-coordinate.
    """
    left, right = feet["left"].body, feet["right"].body
    idx = {n: i for i, n in enumerate(layout.names)}
    if left == right:
        return f"the left and right feet are one body ({left})"
    problems = []
    for side, body in (("left", left), ("right", right)):
        if body not in idx:
            continue
        i = idx[body]
        other = idx.get(right if side == "left" else left)
        if other is not None and other in layout.descendants(i):
            return f"the {side} foot {body} and the other foot are on one leg (the other is below it)"
        if not layout.fits(i):
            h = layout.height()
            below = [layout.names[k] for k in layout.descendants(i) if layout.massive[k] and h[k] < h[i] - BELOW_FOOT]
            problems.append(f"the {side} foot {body} is not the lowest body of its leg "
                            + (f"({', '.join(below)} below it)" if below else
                               f"(it stands {h[i] - layout.lowest(i):.2f} m above the lowest body)"))
    if problems:
        return "; ".join(problems)
    up = layout.up
    forward = np.zeros(3)
    for side in SIDES:
        forward += points[side][1] - points[side][0]  # toe − heel (points: heel, toe, sole...)
    forward -= (forward @ up) * up
    if np.linalg.norm(forward) < 1e-6:
        return ""
    lateral = np.cross(up, forward / np.linalg.norm(forward))
    offset = (points["left"].mean(axis=0) - points["right"].mean(axis=0)) @ lateral
    if offset <= 0:
        return (f"the left foot {left} is on the model's right of the right foot {right} "
                f"({-offset:.3f} m; left and right swapped?)")
    return ""


def fitting_feet(layout: BodyLayout) -> str:
    """The bodies that would fit as feet (:meth:`BodyLayout.fits`; of a chain of fitting bodies, e.g. a
    calcaneus and its toes, the topmost), as ``"left: a, b; right: c, d"`` (the
    side from the name, :func:`side_of`; bodies whose name names no side are listed as ``other``); massless
    bodies are left out."""
    out: dict[str, list[str]] = {"left": [], "right": [], "other": []}
    for i, name in enumerate(layout.names):
        p = layout.parent[i]
        if layout.massive[i] and layout.fits(i) and not (p >= 0 and layout.fits(p)):  # the chain's topmost fitting body
            out[side_of(name) or "other"].append(name)
    return "; ".join(f"{side}: {', '.join(names)}" for side, names in out.items() if names) or "none"
