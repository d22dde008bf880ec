"""The model layer: one class holding the Pinocchio model and everything around it.

:class:`Model` owns the Pinocchio ``Model``/``Data``, the coordinate map
(:mod:`cfmest.model.coordinates`), the feet (:mod:`cfmest.model.feet`), the up axis with
the matching gravity, and the frame ids the estimator needs. Everything else
in cfmest is pure functions of arrays; only this class touches Pinocchio's
mutable ``Data``.

Two kinds of models load through it:

* a URDF made by ``cfmest convert`` (fixed base: the ground→pelvis joint is six
  1-DoF joints; the sidecar ``.cfmest.json`` gives coordinates and feet), or an
  ``.osim`` converted in memory;
* any URDF with a free-flyer root (e.g. the example-robot-data human): then the
  "coordinates" are Pinocchio's own ``q``/``v`` (quaternion base), and feet and
  up axis come from arguments or are detected.
"""
from __future__ import annotations

import json
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..model.convert import SIDECAR_FORMAT, convert, sidecar_path, to_urdf_string
from ..model.coordinates import CoordinateMap, Dependent
from ..errors import InputError, ModelError
from ..model.feet import SIDES, BodyLayout, FootGeometry, check_feet, find_foot_bodies, fitting_feet
from ..osim.functions import function_from_dict

STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class Foot:
    """A foot as the estimator uses it: geometry plus Pinocchio ids."""

    side: str
    geometry: FootGeometry
    frame_id: int  #: Pinocchio frame of the foot body
    joint_id: int  #: Pinocchio joint (body) that carries it
    placement: pin.SE3  #: frame in its joint's frame


def _human_urdf() -> Path:
    """The example-robot-data human URDF, found through the installed package's files."""
    from importlib import metadata

    try:
        files = metadata.files("example-robot-data") or []
    except metadata.PackageNotFoundError:
        raise ModelError("the generic human needs the example-robot-data package: pip install 'cfmest[human]'") from None
    for f in files:
        if str(f).endswith("human_description/robots/human.urdf"):
            return Path(f.locate())
    raise ModelError("example-robot-data is installed but has no human_description/robots/human.urdf")


def human_urdf_path() -> Path:
    """Path of the generic human URDF shipped by example-robot-data (>= 4)."""
    return _human_urdf()


class Model:
    """A multibody model ready for cfmest: Pinocchio model/data, coordinates, feet, up axis.

    Build with :meth:`from_urdf`, :meth:`from_osim` or :meth:`load`.

    Attributes:
        model: ``pinocchio.Model`` with gravity along ``-up``.
        data: its ``pinocchio.Data`` (mutated by every computation).
        coordinates: names of the model's coordinates (motion-file columns).
        cmap: coordinate map (None for free-flyer models).
        up: unit up vector of the world (OpenSim: +Y).
        feet: ``{"left": Foot, "right": Foot}``.
        name, source: model name and the file it came from.
    """

    def __init__(self, pin_model: pin.Model, cmap: CoordinateMap | None, feet: dict[str, FootGeometry],
                 up, gravity: float = STANDARD_GRAVITY, name: str = "", source: str = "",
                 ground_height: float = 0.0, feet_note: str = "", *, feet_check: str = "refuse"):
        self.model = pin_model
        self.up = np.asarray(up, dtype=float) / np.linalg.norm(up)
        self.model.gravity = pin.Motion(-gravity * self.up, np.zeros(3))
        self.data = self.model.createData()
        self.cmap = cmap
        self.name = name or pin_model.name
        self.source = source
        self.ground_height = float(ground_height)
        self.free_flyer = cmap is None
        #: coupled (dependent) coordinates: motion files may hold them; they follow their independent one
        self.dependent_coordinates: tuple[str, ...] = ()
        #: coordinates the model locks: a motion may omit them (they stay at their defaults)
        self.locked_coordinates: tuple[str, ...] = ()
        #: every coordinate in OpenSim's multibody-tree order (the column order of its inverse dynamics)
        self.multibody_order: tuple[str, ...] = ()
        #: foot bodies without foot markers, whose geometry came from the body (cfmest.model.convert)
        self.feet_from_bodies: tuple[str, ...] = ()
        #: an ``.osim`` whose conversion came from the model cache (cfmest.model.cache)
        self.from_cache = False
        if cmap is not None:
            if any(j.nq != 1 or j.nv != 1 for j in self.model.joints[1:]):
                raise ModelError("a model with a coordinate map must have only 1-DoF joints", source)
            try:
                self.cmap = cmap = cmap.reordered(self.model.names[1:])
            except InputError as exc:
                raise ModelError(f"sidecar does not match the URDF: {exc.message}", source) from None
            self.coordinates = cmap.coordinates
        else:
            self.coordinates = tuple(self.model.names[1:])
        self.feet = {side: self._foot(side, g) for side, g in feet.items()}
        if self.feet and set(self.feet) != set(SIDES):
            raise ModelError(f"model needs a left and a right foot, got {sorted(self.feet)}", source)
        #: why the model has no feet (empty when it has both)
        self.feet_note = "" if self.feet else (feet_note or "the model has no feet")
        self.total_mass = float(sum(I.mass for I in self.model.inertias))
        # feet that do not fit the model (cfmest.model.feet.check_feet): named ones are refused, found ones
        # ("drop") leave the model without feet (the note says why); "off": a deliberately odd model
        if feet_check not in ("refuse", "drop", "off"):
            raise ValueError(f"feet_check must be 'refuse', 'drop' or 'off', got {feet_check!r}")
        why = self._check_feet() if self.feet and feet_check != "off" else ""
        if why and feet_check == "refuse":
            raise ModelError(why, source or None)
        if why:
            self.feet, self.feet_note = {}, f"the feet found by name do not fit: {why}; name them with --feet LEFT,RIGHT"

    def require_feet(self) -> None:
        """Raise unless the model has a left and a right foot (estimation needs them).

        Raises:
            ModelError: Naming the model, why it has no feet and how to name them.
        """
        if not self.feet:
            raise ModelError(f"cannot estimate foot loads: {self.feet_note}", self.source or None)

    # ------------------------------------------------------------------ construction
    def reference_pose(self) -> np.ndarray:
        """Pinocchio ``q`` of the model's reference pose: its default coordinates with every rotational one
        at 0 (clipped to its range), i.e. OpenSim's upright pose with the feet flat (a model's defaults
        may hold a posture, e.g. a landing's plantar-flexed ankles); neutral ``q`` for a free-flyer model."""
        if self.cmap is None:
            return pin.neutral(self.model)
        c = np.array(self.cmap.defaults, float)
        rot = np.array([t == "rotational" for t in self.cmap.motion_types])
        zero = np.zeros(rot.sum())
        if self.cmap.ranges is not None:
            lo, hi = self.cmap.ranges[rot].min(axis=1), self.cmap.ranges[rot].max(axis=1)
            zero = np.clip(zero, lo, hi)
        c[rot] = zero
        return self.cmap.map(c)

    def body_layout(self) -> BodyLayout:
        """The bodies in the :meth:`reference_pose` (:class:`cfmest.model.feet.BodyLayout`); bodies fixed to
        the world (OpenSim's ground) are left out."""
        pm = self.model
        data = pm.createData()
        pin.framesForwardKinematics(pm, data, self.reference_pose())
        frames = [i for i, f in enumerate(pm.frames) if f.type == pin.FrameType.BODY and f.parentJoint > 0]
        index = {fid: k for k, fid in enumerate(frames)}

        def parent(fid):
            f = pm.frames[fid].parentFrame
            while f > 0 and f not in index:
                f = pm.frames[f].parentFrame
            return index.get(f, -1)

        return BodyLayout(tuple(pm.frames[i].name for i in frames), np.array([data.oMf[i].translation for i in frames]),
                          tuple(parent(i) for i in frames), self.up,
                          np.array([pm.inertias[pm.frames[i].parentJoint].mass > 0 for i in frames]))

    def _check_feet(self) -> str:
        """Why the feet do not fit: one body, not each the lowest body of its leg, or swapped
        (:func:`cfmest.model.feet.check_feet`), naming the bodies that would fit; ``""`` when they fit."""
        layout = self.body_layout()
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.reference_pose())
        points = {}
        for side, foot in self.feet.items():
            g, M = foot.geometry, data.oMf[foot.frame_id]
            local = np.vstack([g.heel, g.toe, g.sole])
            points[side] = local @ M.rotation.T + M.translation
        geometry = {side: foot.geometry for side, foot in self.feet.items()}
        why = check_feet(layout, geometry, points)
        if not why:
            return ""
        return (f"feet {geometry['left'].body},{geometry['right'].body} refused: {why}; bodies that would fit: "
                f"{fitting_feet(layout)}")

    def _foot(self, side: str, g: FootGeometry) -> Foot:
        if not self.model.existFrame(g.body):
            frames = ", ".join(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)
            raise ModelError(f"{side} foot body {g.body!r} is not a frame of the model (bodies: {frames})", self.source)
        fid = self.model.getFrameId(g.body)
        fr = self.model.frames[fid]
        return Foot(side, g, fid, fr.parentJoint, fr.placement)

    @classmethod
    def from_urdf(cls, urdf_path: str | Path, sidecar: str | Path | dict | None = None, *,
                  free_flyer: bool | None = None, up=None, feet: dict[str, FootGeometry] | None = None,
                  ground_height: float = 0.0) -> "Model":
        """Load a URDF; a cfmest sidecar beside it supplies coordinates, feet and up axis.

        Args:
            urdf_path: The URDF file.
            sidecar: Sidecar path or content (default: ``<stem>.cfmest.json`` beside the URDF).
            free_flyer: Add a free-flyer root (default: when there is no sidecar).
            up: Up axis of the world (default from the sidecar, else +Y).
            feet: Foot geometry override.
        """
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise InputError("model file not found", urdf_path)
        if sidecar is None and sidecar_path(urdf_path).is_file():
            sidecar = sidecar_path(urdf_path)
        side = None
        if sidecar is not None:
            side = sidecar if isinstance(sidecar, dict) else _read_sidecar(sidecar)
        if free_flyer is None:
            free_flyer = side is None
        _check_urdf_xml(urdf_path)
        try:
            text = urdf_path.read_text()
        except (OSError, UnicodeError) as exc:
            raise ModelError(f"cannot read URDF ({exc})", urdf_path) from None
        pm = _build_pinocchio_model(text, urdf_path, free_flyer)
        with _errors_name(urdf_path):
            return cls._assemble(pm, side, free_flyer, up, feet, str(urdf_path), ground_height)

    @classmethod
    def from_osim(cls, osim_path: str | Path, feet=None, ground_height: float = 0.0) -> "Model":
        """Convert an OpenSim model in memory and load it.

        The conversion is cached by content (:mod:`cfmest.model.cache`): a second load of the same
        bytes with the same feet skips it.

        Args:
            osim_path: The ``.osim`` file (OpenSim 4, or 3.x upgraded on reading).
            feet: ``None`` (found by name), ``("calcn_l", "calcn_r")`` / ``"calcn_l,calcn_r"``
                (left and right foot bodies), or geometry per side (see
                :func:`cfmest.model.convert.resolve_feet`). A model without identifiable feet loads
                without feet: inverse dynamics works, estimation refuses it.
            ground_height: Height of the ground plane along the up axis (m).
        """
        from .cache import cached_conversion

        def build():
            conv = convert(osim_path, feet)
            _check_finite(conv, osim_path)
            return to_urdf_string(conv), conv.sidecar()

        with _errors_name(osim_path):
            urdf, side, hit = cached_conversion(osim_path, _feet_key(feet), build)
            pm = _build_pinocchio_model(urdf, osim_path, False)
            model = cls._assemble(pm, side, False, None, None, str(osim_path), ground_height,
                                  "drop" if feet is None else "refuse")
        model.from_cache = hit
        return model

    @classmethod
    def load(cls, path: str | Path, **kw) -> "Model":
        """Load an ``.osim`` (converted on the fly) or a ``.urdf``."""
        p = Path(path)
        if not p.is_file():
            raise InputError("model file not found", p)
        if p.suffix.lower() == ".osim":
            return cls.from_osim(p, **kw)
        return cls.from_urdf(p, **kw)

    @classmethod
    def human(cls, **kw) -> "Model":
        """The example-robot-data human (free-flyer root, Y-up), feet from its foot meshes."""
        return cls.from_urdf(_human_urdf(), free_flyer=True, **kw)

    @classmethod
    def _assemble(cls, pm, side, free_flyer, up, feet, source, ground_height, feet_check=None):
        # feet_check (Model): named feet are refused when they do not fit, found ones dropped (the sidecar's
        # were found or named when converting, and named ones checked then)
        if feet_check is None:
            feet_check = "refuse" if feet is not None else "drop"
        if side is not None:
            if side.get("format") != SIDECAR_FORMAT:
                raise ModelError(f"sidecar format {side.get('format')!r} is not {SIDECAR_FORMAT!r}", source)
            g = np.asarray(side["gravity"], float)
            up = side["up"] if up is None else up
            gravity = float(np.linalg.norm(g))
            if feet is None:
                feet = {s: FootGeometry.from_dict(d) for s, d in side["feet"].items()}
            cmap = None if free_flyer else _cmap_from_sidecar(side)
            name = side.get("source", {}).get("model", "")
        else:
            gravity = STANDARD_GRAVITY
            up = (0.0, 1.0, 0.0) if up is None else up
            cmap = None
            name = pm.name
            if feet is None:
                feet = feet_from_urdf_geometry(source, pm, up)
        note = side.get("feet_note", "") if side is not None else ""
        model = cls(pm, cmap, feet, up, gravity, name, source, ground_height, note, feet_check=feet_check)
        if side is not None:
            model.dependent_coordinates = tuple(c["dependent"] for c in side.get("couplers", []))
            model.locked_coordinates = tuple(c["name"] for c in side["coordinates"] if c.get("locked"))
            model.multibody_order = tuple(side.get("multibody_order", ()))
            model.feet_from_bodies = tuple(side.get("feet_from_bodies", ()))
        return model

    # ------------------------------------------------------------------ state
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    def state(self, c, cd=None, cdd=None):
        """Pinocchio ``(q, v, a)`` from coordinates (identity for free-flyer models), batched over leading axes."""
        if self.cmap is None:
            return (np.asarray(c, float), None if cd is None else np.asarray(cd, float),
                    None if cdd is None else np.asarray(cdd, float)) if cd is not None else np.asarray(c, float)
        return self.cmap.map(c, cd, cdd)

    @property
    def output_coordinates(self) -> tuple[str, ...]:
        """The coordinates joint moments are reported on, in OpenSim's sense: every coordinate of
        the model, the dependent ones of coupler constraints included (``coordinates`` for free-flyer models)."""
        return self.coordinates if self.cmap is None else self.cmap.all_coordinates

    def coordinate_forces(self, c, tau) -> np.ndarray:
        """Generalised forces from joint torques as OpenSim's inverse dynamics reports them: one per
        coordinate of :attr:`output_coordinates`, each its own (:meth:`CoordinateMap.mobility_forces`)."""
        if self.cmap is None:
            return np.asarray(tau, float)
        return self.cmap.mobility_forces(c, tau)

    def velocity_index(self, coordinate: str) -> int:
        """Index in ``v`` of a 1-DoF joint named ``coordinate`` (free-flyer models)."""
        if not self.model.existJointName(coordinate):
            raise ModelError(f"no joint {coordinate!r} (joints: {', '.join(self.model.names[1:])})", self.source)
        return self.model.joints[self.model.getJointId(coordinate)].idx_v

    def body_placements(self, q) -> dict[str, pin.SE3]:
        """World placement of every body frame for one configuration."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return {f.name: self.data.oMf[i].copy() for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY}

    def __repr__(self):
        return (f"Model({self.name!r}, nq={self.nq}, coordinates={len(self.coordinates)}, "
                f"mass={self.total_mass:.3f} kg, feet={[f.geometry.body for f in self.feet.values()] or None})")


def _feet_key(feet):
    """The feet of :meth:`Model.from_osim` as a cache key's option (:mod:`cfmest.model.cache`): ``None``,
    or the two body names; for geometry given per side, a value that cannot be keyed (not cached)."""
    if feet is None:
        return {"feet": None}
    if isinstance(feet, str):
        return {"feet": [b.strip() for b in feet.split(",")]}
    if isinstance(feet, (tuple, list)) and all(isinstance(b, str) for b in feet):
        return {"feet": [b.strip() for b in feet]}
    return object()  # not JSON: the cache is skipped


@contextmanager
def _native_stderr():
    """Capture what native code writes on file descriptor 2 (the URDF parser's ``Error: ...`` lines).

    Yields a list that holds the captured text once the block is left.
    """
    import os
    import sys
    import tempfile

    captured: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield captured
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.append(tmp.read().decode("utf-8", "replace"))


def _build_pinocchio_model(text: str, path, free_flyer: bool) -> pin.Model:
    """``pinocchio.buildModelFromXML`` with the parser's own messages turned into one ModelError or warnings."""
    import warnings

    failure = None
    with _native_stderr() as captured:
        try:
            pm = pin.buildModelFromXML(text, pin.JointModelFreeFlyer()) if free_flyer else pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as exc:
            failure = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    lines = [ln.strip() for ln in "".join(captured).splitlines() if ln.strip() and not ln.strip().startswith("at line")]
    if failure is not None:
        first = next((ln for ln in lines if ln.lower().startswith("error")), None)
        detail = first.split(":", 1)[1].strip() if first and ":" in first else failure
        raise ModelError(f"not a valid URDF ({detail})", path)
    for ln in lines:
        warnings.warn(f"{path}: URDF parser: {ln}", stacklevel=3)
    return pm


def _check_finite(conv, path) -> None:
    """Refuse a conversion with non-finite numbers (they would make the URDF unreadable)."""
    for j in conv.joints:
        parts = [np.asarray(j.origin, float).ravel(), np.asarray(j.limits, float)]
        if j.axis is not None:
            parts.append(np.asarray(j.axis, float))
        if not all(np.isfinite(p).all() for p in parts):
            raise ModelError(f"joint {j.name!r} has a non-finite placement, axis or range after conversion "
                             "(check its frames and functions)", path)
    for b in conv.model.bodies:
        if not (np.isfinite(b.mass) and np.isfinite(b.com).all() and np.isfinite(b.inertia).all()):
            raise ModelError(f"body {b.name!r} has a non-finite mass, centre of mass or inertia", path)
    for side, g in conv.feet.items():
        if not (np.isfinite(g.heel).all() and np.isfinite(g.toe).all() and np.isfinite(g.sole).all()):
            raise ModelError(f"the {side} foot geometry is not finite (check the foot markers)", path)


@contextmanager
def _errors_name(path):
    """Give errors raised without a file (feet not found, bad sidecar entry...) the model file."""
    try:
        yield
    except InputError as exc:
        if exc.path is not None:
            raise
        raise type(exc)(exc.message, path, exc.line) from None
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        # a sidecar or model with a missing or malformed entry
        raise ModelError(f"malformed model description ({type(exc).__name__}: {exc})", path) from None


def _check_urdf_xml(path: Path) -> None:
    """Refuse a file that is not URDF XML before the C++ parser prints its own messages."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"not a valid URDF: not XML ({exc})", path) from None
    except (OSError, UnicodeError, LookupError) as exc:
        raise ModelError(f"cannot read URDF ({exc})", path) from None
    if root.tag != "robot":
        raise ModelError(f"not a valid URDF: root element is <{root.tag}>, expected <robot>", path)
    if root.find("link") is None:
        raise ModelError("not a valid URDF: no <link>", path)


def _read_sidecar(path) -> dict:
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"cannot read model sidecar ({exc})", path) from None


def _cmap_from_sidecar(side: dict) -> CoordinateMap:
    couplers = side.get("couplers", [])
    dependent = {c["dependent"] for c in couplers}
    coords = [c for c in side["coordinates"] if c["name"] not in dependent]
    names = tuple(c["name"] for c in coords)
    index = {n: i for i, n in enumerate(names)}
    motion = {c["name"]: c["motion_type"] for c in side["coordinates"]}
    dependents = tuple(Dependent(c["dependent"], index[c["independent"]], function_from_dict(c["function"]),
                                 motion.get(c["dependent"], "coupled")) for c in couplers)
    dep_index = {d.name: i for i, d in enumerate(dependents)}
    joints = side["joints"]
    return CoordinateMap(
        coordinates=names,
        joint_names=tuple(j["name"] for j in joints),
        source=np.array([index[j["coordinate"]] for j in joints], dtype=int),
        functions=tuple(function_from_dict(j["function"]) for j in joints),
        defaults=np.array([c["default"] for c in coords], float),
        motion_types=tuple(c["motion_type"] for c in coords),
        ranges=np.array([c["range"] for c in coords], float),
        dependents=dependents,
        via=np.array([dep_index[j["via"]] if j.get("via") else -1 for j in joints], dtype=int),
        spherical=np.array([[index[n] for n in names] for names in side.get("spherical", [])], dtype=int).reshape(-1, 3),
    )


def feet_from_urdf_geometry(urdf_path: str, pm: pin.Model, up) -> dict[str, FootGeometry]:
    """Foot geometry of a URDF without sidecar, from its foot links' meshes.

    The foot links are found by name (:func:`cfmest.model.feet.find_foot_bodies`); the
    sole is the bottom of the link's visual mesh in the default pose: heel =
    mean of the rearmost 2 cm of the bottom, toe = of the foremost 2 cm,
    polygon = heel, toe and the widest bottom points on either side of the rear
    and front halves.
    """
    names = [f.name for f in pm.frames if f.type == pin.FrameType.BODY]
    bodies = find_foot_bodies(names)  # before the (slow) mesh imports: a model without feet fails fast

    import yourdfpy
    robot = yourdfpy.URDF.load(urdf_path, build_scene_graph=False, load_meshes=False)
    up = np.asarray(up, float) / np.linalg.norm(up)
    out = {}
    for side, body in bodies.items():
        link = robot.link_map[body]
        pts = _link_mesh_points(urdf_path, link)
        if pts is None or len(pts) < 10:
            raise ModelError(f"foot link {body!r} has no mesh to take the sole from: give the foot geometry explicitly", urdf_path)
        fid = pm.getFrameId(body)
        data = pm.createData()
        pin.framesForwardKinematics(pm, data, pin.neutral(pm))
        R = data.oMf[fid].rotation
        up_b = R.T @ up
        h = pts @ up_b
        bottom = pts[h <= h.min() + 0.01]
        fwd_w = np.array([1.0, 0, 0]) - up * up[0]
        fwd_b = R.T @ (fwd_w / np.linalg.norm(fwd_w))
        s = bottom @ fwd_b
        heel = bottom[s <= s.min() + 0.02].mean(axis=0)
        toe = bottom[s >= s.max() - 0.02].mean(axis=0)
        lat_b = np.cross(fwd_b, up_b)
        w = bottom @ lat_b
        mid = 0.5 * (s.min() + s.max())
        rear, front = s < mid, s >= mid
        ring = [bottom[rear][np.argmax(w[rear])], bottom[front][np.argmax(w[front])],
                bottom[front][np.argmin(w[front])], bottom[rear][np.argmin(w[rear])]]
        sole = np.array([heel, ring[0], ring[1], toe, ring[2], ring[3]])
        out[side] = FootGeometry(body, heel, toe, sole)
    return out


def _link_mesh_points(urdf_path: str, link) -> np.ndarray | None:
    import trimesh

    for vis in list(link.visuals) + list(link.collisions):
        geom = vis.geometry
        if geom is None or geom.mesh is None:
            continue
        fname = geom.mesh.filename
        if fname.startswith("package://"):
            fname = fname[len("package://"):].split("/", 1)[1]
            base = Path(urdf_path).resolve().parent
            cands = [d / fname for d in (base, *base.parents)]
            cands += [d / Path(fname).name for d in (base.parent / "meshes",)]
        else:
            cands = [Path(urdf_path).parent / fname]
        for cnd in cands:
            if cnd.is_file():
                mesh = trimesh.load(str(cnd), force="mesh")
                pts = np.asarray(mesh.vertices, float)
                if geom.mesh.scale is not None:
                    pts = pts * np.asarray(geom.mesh.scale, float)
                T = vis.origin if vis.origin is not None else np.eye(4)
                return pts @ T[:3, :3].T + T[:3, 3]
    return None


# ---------------------------------------------------------------------------- plausibility of the mass
#: kg: a model outside this cannot be a human, with or without a device
MASS_RANGE = (1.0, 1000.0)
#: kg: outside this a warning (children's and the heaviest adults' masses are inside)
HUMAN_MASS_RANGE = (10.0, 300.0)


def check_model_mass(model, warn: bool = True) -> None:
    """Refuse a model whose total mass is not that of a body; warn (``warn``) outside the human range."""
    m = model.total_mass
    lo, hi = MASS_RANGE
    if not np.isfinite(m) or not lo <= m <= hi:
        raise ModelError(f"total mass {m:g} kg is outside {lo:g} to {hi:g} kg: the dynamics of such a model "
                         "cannot be a person's (every frame would be flight or overloaded)", model.source or None)
    lo, hi = HUMAN_MASS_RANGE
    if warn and not lo <= m <= hi:
        warnings.warn(f"{model.source or model.name}: total mass {m:.1f} kg is outside the human range "
                      f"{lo:g} to {hi:g} kg", stacklevel=3)
