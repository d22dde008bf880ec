"""Conformance of cfmest with OpenSim 4.6 on every OpenSim model we have: the shared computations.

A helper module (no tests here): ``tests/test_zoo_conformance.py`` asserts on
its figures and ``docs/make_conformance.py`` tabulates them. Four checks per
model, each against OpenSim itself (:mod:`opensim_ref`):

1. **Mass** -- ``Model.from_osim(p).total_mass`` against the sum of OpenSim's
   body masses; relative error.
2. **Poses** -- :data:`N_POSES` seeded random configurations: every unlocked
   independent coordinate drawn once in each of N_POSES equal parts of its
   range, in random order (a Latin hypercube; ranges clipped to
   ``±ROT_LIMIT`` rad for rotational and coupled coordinates and ``±TRANS_LIMIT`` m
   for translational ones), locked ones at their default, the dependent
   coordinates of ``CoordinateCouplerConstraint``s set from OpenSim's own
   coupler functions (the assembled configuration). For each body: position
   error ``|p_cf - p_os|`` (m) and rotation error ``|log(R_osᵀ R_cf)|`` (rad).
3. **Motion types** -- every coordinate's ``Coordinate::getMotionType()``
   against what cfmest says: the coordinate map (``m.cmap.motion_types``)
   for the coordinates it holds and :func:`cfmest.osim.model_file.read_osim` for every
   coordinate; both must agree with OpenSim.
4. **Inverse dynamics** -- a smooth synthetic motion (:func:`synthetic_motion`,
   written as OpenSim writes motions: ``inDegrees=yes``, rotational
   coordinates in degrees, all coordinates present, dependent ones from their
   couplers) through OpenSim's ``InverseDynamicsTool`` (no filter, every force
   excluded) and through cfmest (no filter). Per column, the largest
   difference over the frames inside ``[EDGE, 1 - EDGE]`` of the duration,
   as a fraction of the OpenSim column's range there.

Besides the data folder's models, :func:`made_models` writes models made here
(``made/...`` ids): ``gait10dof18musc_v20302`` (the zoo's OpenSim 3.0 file as an
OpenSim 2.x document) and ``tiny_biped_free_bodies`` (the corpus biped, whose pelvis is a
``FreeJoint``, with a free ball on a second ``FreeJoint`` and a racket on a
``BallJoint`` in a rotated frame). For ``FreeJoint`` and ``BallJoint``
rotations OpenSim's generalized speeds ``u`` are the angular velocity in the
joint's parent frame, not the coordinates' derivatives; the exact comparisons
and the power balance feed OpenSim's solver the motion's own ``u = N⁻¹ q̇``
(Simbody's kinematic matrix, :func:`os_speeds`). OpenSim's InverseDynamicsTool
instead takes the spline derivatives of the file as ``u``: on such coordinates it
is off its own solver, and the test holds cfmest to the solver (see the ID test).

Everything is cached per model (``functools.lru_cache``) so that the tests and
the table cost one OpenSim and one cfmest run per model. A failure of cfmest
(a model it refuses) is cached as the exception and re-raised by the caller.

Units: SI (rad, m, kg, N, N·m).
"""
from __future__ import annotations

import functools
import subprocess
import sys
import tempfile
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import opensim_ref as osr

#: Relative folders (under the data folder) of the models, besides the zoo.
TRIAL_MODELS = (
    "opensim-gait2354-subject01/subject01_simbody.osim",
    "opensim-gait2354-subject01/subject01_simbody_adjusted.osim",
    "opensim-gait10dof18musc-subject01/subject01.osim",
    "opensim-hamner-subject02-run/subject02_scaled.osim",
    "opensim-hamner-subject02-run/subject02_RRA_Adjusted.osim",
)
ZOO = "opensim-models-zoo"

N_POSES = 5
ROT_LIMIT = np.pi  #: rad, clip of rotational/coupled coordinate ranges for the random poses
TRANS_LIMIT = 1.0  #: m, clip of translational coordinate ranges
DURATION = 2.0  #: s, synthetic motion
RATE = 100.0  #: Hz
EDGE = 0.05  #: fraction of the duration left out at each end of the ID comparison
#: Models whose inverse dynamics go through the ``cfmest id`` command line (the rest through Python).
CLI_MODELS = ("gait10dof18musc", "subject02_scaled")

MASS_RTOL = 1e-9
POSE_TOL_M = 1e-9
POSE_TOL_RAD = 1e-9
ID_RTOL = 1e-3  #: fraction of each column's range


def data_dir() -> Path | None:
    from cfmest.data import local_data_dir

    return local_data_dir()


def model_paths() -> dict[str, Path]:
    """``{id: path}`` of every zoo model (globbed), every trial model present and :func:`made_models`;
    empty without data."""
    root = data_dir()
    if root is None:
        return {}
    out = {p.stem: p for p in sorted((root / ZOO).glob("*.osim"))}
    for rel in TRIAL_MODELS:
        p = root / rel
        if p.is_file():
            out[f"{p.parent.name.removeprefix('opensim-')}/{p.stem}"] = p
    out.update(made_models())
    return out


CORPUS = Path(__file__).resolve().parent / "corpus"


def _free_bodies_osim() -> str:
    """The corpus biped (FreeJoint pelvis) plus a ball on a FreeJoint from ground and a racket on a
    BallJoint from the pelvis, whose parent frame is rotated and offset; both with full, off-diagonal inertias."""
    base = (CORPUS / "tiny_biped.osim").read_text()

    def body(name, mass, com, inertia):
        return (f'\t\t\t\t<Body name="{name}">\n\t\t\t\t\t<mass>{mass}</mass>\n\t\t\t\t\t<mass_center>{com}</mass_center>\n'
                f'\t\t\t\t\t<inertia>{inertia}</inertia>\n\t\t\t\t</Body>\n')

    def joint(kind, name, parent, child, at, orientation, coords):
        parent_path = parent if parent == "ground" else f"bodyset/{parent}"
        frames = "".join(f'\t\t\t\t\t\t<PhysicalOffsetFrame name="{n}">\n\t\t\t\t\t\t\t<socket_parent>/{sp}</socket_parent>\n'
                         f'\t\t\t\t\t\t\t<translation>{tr}</translation>\n\t\t\t\t\t\t\t<orientation>{o}</orientation>\n'
                         '\t\t\t\t\t\t</PhysicalOffsetFrame>\n'
                         for n, sp, tr, o in ((f"{parent}_offset", parent_path, at, orientation),
                                              (f"{child}_offset", f"bodyset/{child}", "0.01 -0.02 0.03", "0.2 0 -0.1")))
        cs = "".join(f'\t\t\t\t\t\t<Coordinate name="{n}">\n\t\t\t\t\t\t\t<default_value>{d}</default_value>\n'
                     f'\t\t\t\t\t\t\t<range>{lo} {hi}</range>\n\t\t\t\t\t\t</Coordinate>\n' for n, lo, hi, d in coords)
        return (f'\t\t\t\t<{kind} name="{name}">\n\t\t\t\t\t<socket_parent_frame>{parent}_offset</socket_parent_frame>\n'
                f'\t\t\t\t\t<socket_child_frame>{child}_offset</socket_child_frame>\n\t\t\t\t\t<coordinates>\n{cs}'
                f'\t\t\t\t\t</coordinates>\n\t\t\t\t\t<frames>\n{frames}\t\t\t\t\t</frames>\n\t\t\t\t</{kind}>\n')

    bodies = (body("ball", 0.43, "0.01 0.02 -0.01", "0.0021 0.0017 0.0019 0.0001 0.0002 -0.0001")
              + body("racket", 0.9, "0.05 -0.2 0.01", "0.012 0.003 0.011 0.0005 -0.0004 0.0008"))
    joints = (joint("FreeJoint", "ground_ball", "ground", "ball", "0.3 0.1 0.2", "0 0 0",
                    [("ball_rx", -3, 3, 0.1), ("ball_ry", -1.2, 1.2, -0.2), ("ball_rz", -3, 3, 0.3),
                     ("ball_tx", -5, 5, 0.5), ("ball_ty", -1, 2, 0.11), ("ball_tz", -3, 3, 0.2)])
              + joint("BallJoint", "shoulder_racket", "pelvis", "racket", "0.05 0.3 0.2", "0.3 -0.4 0.5",
                      [("racket_x", -1.5, 1.5, 0.2), ("racket_y", -1.2, 1.2, 0.1), ("racket_z", -1.5, 1.5, -0.3)]))
    end_bodies, end_joints = "\t\t\t</objects>\n\t\t</BodySet>", "\t\t\t</objects>\n\t\t</JointSet>"
    assert base.count(end_bodies) == 1 and base.count(end_joints) == 1
    text = base.replace(end_bodies, bodies + end_bodies).replace(end_joints, joints + end_joints)
    return text.replace('<Model name="tiny_biped">', '<Model name="tiny_biped_free_bodies">')


def _v2_osim() -> str:
    """The zoo's OpenSim 3.0 ``gait10dof18musc_v30000.osim`` as an OpenSim 2.x (2.4, Version 20302) document.

    OpenSim 4.6 takes no update step between 20000 and 30000 (cfmest.osim.upgrade), so the 2.x
    layout of everything a model's dynamics reads is the 3.0 one: only the Version differs."""
    text = (data_dir() / ZOO / "gait10dof18musc_v30000.osim").read_text()
    assert text.count('<OpenSimDocument Version="30000">') == 1
    return text.replace('<OpenSimDocument Version="30000">', '<OpenSimDocument Version="20302">')


#: Models made here: ``{id: (file name, text maker)}``.
MADE = {
    "made/tiny_biped_free_bodies": ("tiny_biped_free_bodies.osim", _free_bodies_osim),
    "made/gait10dof18musc_v20302": ("gait10dof18musc_v20302.osim", _v2_osim),
}


@functools.lru_cache(maxsize=1)
def made_models() -> dict[str, Path]:
    """``{id: path}`` of :data:`MADE`, written once per process to the scratch folder."""
    folder = Path(_scratch()) / "made"
    folder.mkdir(exist_ok=True)
    out = {}
    for model_id, (name, make) in MADE.items():
        p = folder / name
        p.write_text(make())
        out[model_id] = p
    return out


@functools.lru_cache(maxsize=1)
def _scratch() -> str:
    """A temporary folder for the motion files and tool outputs, removed when the process exits."""
    tmp = tempfile.TemporaryDirectory(prefix="cfmest_zoo_")
    _SCRATCH.append(tmp)  # kept alive until exit, then cleaned up by its finalizer
    return tmp.name


_SCRATCH: list = []


def _seed(model_id: str, salt: str) -> int:
    return zlib.crc32(f"{model_id}:{salt}".encode())


class Failed:
    """A cached failure: the exception cfmest raised, re-raised by :meth:`get`."""

    def __init__(self, exc: BaseException):
        self.exc = exc

    def __repr__(self):
        return f"{type(self.exc).__name__}: {self.exc}"


def _capture(fn):
    """``lru_cache`` that also caches exceptions (as :class:`Failed`)."""
    @functools.lru_cache(maxsize=None)
    def cached(*args):
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - any cfmest failure is a finding
            return Failed(exc)

    @functools.wraps(fn)
    def call(*args):
        out = cached(*args)
        if isinstance(out, Failed):
            raise out.exc
        return out

    call.cached = cached
    return call


# ---------------------------------------------------------------------------- OpenSim side
@dataclass(frozen=True)
class Coord:
    name: str
    motion_type: str
    default: float
    lo: float
    hi: float
    locked: bool
    dependent: bool


@functools.lru_cache(maxsize=None)
def os_coordinates(path: Path) -> tuple[Coord, ...]:
    """OpenSim's coordinates, in CoordinateSet order, with the dependent ones marked."""
    deps = {c["dependent"] for c in osr.coupler_constraints(path)}
    return tuple(Coord(n, d["motion_type"], d["default"], d["range"][0], d["range"][1], d["locked"], n in deps)
                 for n, d in osr.coordinate_info(path).items())


@functools.cache
def spherical_groups(path: Path) -> tuple[tuple[str, ...], ...]:
    """The rotational coordinates of each FreeJoint and BallJoint (OpenSim's own joint classes)."""
    model = osr._load(path)[0]
    js = model.getJointSet()
    out = []
    for i in range(js.getSize()):
        j = js.get(i)
        if j.getConcreteClassName() in ("FreeJoint", "BallJoint"):
            out.append(tuple(j.get_coordinates(k).getName() for k in range(3)))
    return tuple(out)


def os_speeds(path: Path, q: dict[str, np.ndarray], qd: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """OpenSim's generalized speeds ``u = N(q)⁻¹ q̇`` of every coordinate (Simbody's ``multiplyByNInv``):
    ``qd`` itself except on the rotations of FreeJoints and BallJoints (their angular velocity in F)."""
    groups = spherical_groups(path)
    if not groups:
        return dict(qd)
    model, state = osr._load(path)
    cset = model.getCoordinateSet()
    coords = [cset.get(i) for i in range(cset.getSize())]
    qidx = {c.getName(): _q_index(state, c) for c in coords}
    uidx = {c.getName(): osr._u_index(state, c) for c in coords}
    matter = model.getMatterSubsystem()
    n = len(next(iter(q.values())))
    out = {k: np.array(v, float) for k, v in qd.items()}
    for k in range(n):
        for c in coords:
            c.setValue(state, float(q[c.getName()][k]), False)
        model.realizePosition(state)
        qdot = osr.opensim.Vector(state.getNQ(), 0.0)
        for c in coords:
            qdot.set(qidx[c.getName()], float(qd[c.getName()][k]))
        u = osr.opensim.Vector(state.getNU(), 0.0)
        matter.multiplyByNInv(state, False, qdot, u)
        for g in groups:
            for name in g:
                out[name][k] = u.get(uidx[name])
    return out


def _q_index(state, coord) -> int:
    """Index in the system's q of a coordinate's value (found by changing that value alone)."""
    before = osr.opensim.Vector(state.getQ())
    coord.setValue(state, coord.getValue(state) + 0.125, False)
    after = state.getQ()
    hits = [i for i in range(state.getNQ()) if after.get(i) != before.get(i)]
    state.setQ(before)
    if len(hits) != 1:
        raise RuntimeError(f"coordinate {coord.getName()}: value is not one q ({hits})")
    return hits[0]


def _limit(c: Coord) -> float:
    return TRANS_LIMIT if c.motion_type == "translational" else ROT_LIMIT


def clipped_range(c: Coord) -> tuple[float, float]:
    lim = _limit(c)
    lo, hi = max(c.lo, -lim), min(c.hi, lim)
    if lo > hi:  # a range wholly beyond the limit: keep it
        lo, hi = c.lo, c.hi
    return lo, hi


def free(c: Coord) -> bool:
    return not (c.locked or c.dependent)


@functools.lru_cache(maxsize=None)
def random_poses(path: Path, model_id: str) -> dict[str, np.ndarray]:
    """``{coordinate: (N_POSES,)}`` for every coordinate of the model (assembled; see the module docstring)."""
    rng = np.random.default_rng(_seed(model_id, "poses"))
    values = {}
    for c in os_coordinates(path):
        if free(c):
            lo, hi = clipped_range(c)  # one value in each fifth of the range, in random order
            strata = rng.permutation(N_POSES) + rng.uniform(0, 1, N_POSES)
            values[c.name] = lo + strata / N_POSES * (hi - lo)
        else:
            values[c.name] = np.full(N_POSES, c.default)
    values.update(osr.coupled_values(path, values))
    return values


@functools.lru_cache(maxsize=None)
def os_poses(path: Path, model_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """OpenSim's ``{body: (R (N,3,3), p (N,3))}`` at :func:`random_poses`."""
    values = random_poses(path, model_id)
    names = list(values)
    return osr.body_transforms(path, names, np.column_stack([values[n] for n in names]))


@dataclass(frozen=True)
class Motion:
    """A synthetic motion: time and SI values, first and second derivatives of every coordinate."""

    time: np.ndarray
    q: dict[str, np.ndarray]
    qd: dict[str, np.ndarray]
    qdd: dict[str, np.ndarray]
    file: Path = field(compare=False)
    #: ``{free coordinate: (d, amplitudes (2,), angular frequencies (2,), phases (2,))}``
    sines: dict = field(default_factory=dict, compare=False)
    constants: dict = field(default_factory=dict, compare=False)  #: ``{locked coordinate: value}``

    def at(self, path: Path, t) -> tuple[dict, dict, dict]:
        """Exact q, q', q'' of every coordinate at times ``t`` (dependent ones through OpenSim's couplers)."""
        t = np.atleast_1d(np.asarray(t, float))
        q, qd, qdd = {}, {}, {}
        for n, v in self.constants.items():
            q[n], qd[n], qdd[n] = np.full(t.shape, v), np.zeros(t.shape), np.zeros(t.shape)
        for n, (d, amp, w, phi) in self.sines.items():
            arg = w[:, None] * t[None, :] + phi[:, None]
            q[n] = d + amp @ np.sin(arg)
            qd[n] = (amp * w) @ np.cos(arg)
            qdd[n] = -(amp * w ** 2) @ np.sin(arg)
        for store, dep in zip((q, qd, qdd), osr.coupled_kinematics(path, q, qd, qdd)):
            store.update(dep)
        return q, qd, qdd

    SPEED_STEP = 1e-4  #: s, step of the five-point difference of the speeds

    def speeds(self, path: Path, t) -> tuple[dict, dict, dict]:
        """``(q, u, u̇)`` at times ``t`` as OpenSim's state holds them: :func:`os_speeds` of the exact motion,
        ``u̇`` by a five-point difference of ``u`` (exact ``q̇, q̈`` for a model without FreeJoints or BallJoints)."""
        q, qd, qdd = self.at(path, t)
        if not spherical_groups(path):
            return q, qd, qdd
        t = np.atleast_1d(np.asarray(t, float))
        h = self.SPEED_STEP
        u = os_speeds(path, q, qd)
        near = []
        for dt in (-2 * h, -h, h, 2 * h):
            qs, qds, _ = self.at(path, t + dt)
            near.append(os_speeds(path, qs, qds))
        ud = {n: (near[0][n] - 8 * near[1][n] + 8 * near[2][n] - near[3][n]) / (12 * h) for n in u}
        return q, u, ud


def _amplitude(c: Coord) -> float:
    lo, hi = clipped_range(c)
    cap = 0.2 if c.motion_type == "translational" else 0.5
    return min(0.2 * (hi - lo), cap)


@functools.lru_cache(maxsize=None)
def synthetic_motion(path: Path, model_id: str) -> Motion:
    """2 s at 100 Hz; each free coordinate ``d + A1 sin(2π f1 t + φ1) + A2 sin(2π f2 t + φ2)``.

    ``d`` is the default moved inside the (clipped) range by the total
    amplitude ``A = A1 + A2 = min(0.2 range, 0.5 rad | 0.2 m)`` (``A1 = 0.6 A``),
    ``f1`` in [0.3, 1] Hz, ``f2`` in [1, 2] Hz, phases uniform, all seeded
    by the model. Locked coordinates stay at their default; dependent ones
    follow OpenSim's coupler functions (their exact derivatives by the chain
    rule are kept for diagnosis: the tools differentiate the file). Written to a ``.mot``
    in a temporary folder, ``inDegrees=yes``, rotational coordinates (as
    OpenSim classes them) in degrees.
    """
    rng = np.random.default_rng(_seed(model_id, "motion"))
    t = np.round(np.arange(int(round(DURATION * RATE)) + 1) / RATE, 12)
    sines, constants = {}, {}
    for c in os_coordinates(path):
        if c.dependent:
            continue
        if c.locked:
            constants[c.name] = c.default
            continue
        lo, hi = clipped_range(c)
        A = _amplitude(c)
        d = float(np.clip(c.default, lo + A, hi - A)) if hi - lo > 2 * A else 0.5 * (lo + hi)
        f = np.array([rng.uniform(0.3, 1.0), rng.uniform(1.0, 2.0)])
        phi = rng.uniform(0, 2 * np.pi, 2)
        amp = np.array([0.6 * A, 0.4 * A])
        sines[c.name] = (d, amp, 2 * np.pi * f, phi)
    motion = Motion(t, {}, {}, {}, Path(), sines, constants)
    q, qd, qdd = motion.at(path, t)
    folder = Path(tempfile.mkdtemp(prefix=f"{Path(path).stem}_", dir=_scratch()))
    file = folder / f"{Path(path).stem}_synthetic.mot"
    write_mot(file, t, {c.name: (np.rad2deg(q[c.name]) if c.motion_type == "rotational" else q[c.name])
                        for c in os_coordinates(path)})
    return Motion(t, q, qd, qdd, file, sines, constants)


def write_mot(file: Path, time: np.ndarray, columns: dict[str, np.ndarray]) -> None:
    """An OpenSim motion file, ``inDegrees=yes`` (values as given), full double precision."""
    names = list(columns)
    lines = ["Coordinates", "version=1", f"nRows={len(time)}", f"nColumns={len(names) + 1}",
             "inDegrees=yes", "endheader", "\t".join(["time", *names])]
    for k in range(len(time)):
        lines.append("\t".join(f"{x:.17g}" for x in [time[k], *(columns[n][k] for n in names)]))
    file.write_text("\n".join(lines) + "\n")


def read_sto(file: Path) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """``(time, labels, data)`` of an OpenSim ``.sto`` (a minimal reader, independent of cfmest's)."""
    lines = Path(file).read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    labels = lines[k + 1].split()
    rows = np.array([[float(x) for x in ln.split()] for ln in lines[k + 2:] if ln.strip()])
    return rows[:, 0], tuple(labels[1:]), rows[:, 1:]


@functools.lru_cache(maxsize=None)
def os_inverse_dynamics(path: Path, model_id: str) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """OpenSim's InverseDynamicsTool on :func:`synthetic_motion`: no filter, ``excluded_forces=("All",)``."""
    mot = synthetic_motion(path, model_id).file
    out = osr.inverse_dynamics(path, mot, None, lowpass_hz=None, out_dir=mot.parent / "opensim",
                               excluded_forces=("All",))
    return read_sto(out)


# ---------------------------------------------------------------------------- cfmest side
@_capture
def cf_model(path: Path):
    from cfmest.model.model import Model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Model.from_osim(path)


def cf_motion_types(path: Path) -> dict[str, list[tuple[str, str]]]:
    """``{coordinate: [(source, motion type), ...]}``: what each part of cfmest says.

    Sources: ``"cmap"`` (the coordinate map of the loaded model) and
    ``"cmap.dependents"`` (its dependent coupler coordinates) and ``"read_osim"`` (the
    reader's :class:`cfmest.osim.model_file.Coordinate`). Raises what cfmest raises.
    """
    from cfmest.osim.model_file import read_osim

    out: dict[str, list[tuple[str, str]]] = {}
    for c in read_osim(path).coordinates:
        out.setdefault(c.name, []).append(("read_osim", c.motion_type))
    cmap = cf_model(path).cmap
    for n, mt in zip(cmap.coordinates, cmap.motion_types):
        out.setdefault(n, []).append(("cmap", mt))
    for d in getattr(cmap, "dependents", ()):
        out.setdefault(d.name, []).append(("cmap.dependents", d.motion_type))
    return out


@_capture
def cf_poses(path: Path, model_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """cfmest's ``{body: (R (N,3,3), p (N,3))}`` at :func:`random_poses`."""
    m = cf_model(path)
    values = random_poses(path, model_id)
    missing = [n for n in m.coordinates if n not in values]
    if missing:
        raise KeyError(f"cfmest coordinates that OpenSim does not have: {missing}")
    out: dict[str, tuple[list, list]] = {}
    for k in range(N_POSES):
        c = np.array([values[n][k] for n in m.coordinates])
        for body, X in m.body_placements(m.state(c)).items():
            R, p = out.setdefault(body, ([], []))
            R.append(np.array(X.rotation))
            p.append(np.array(X.translation))
    return {b: (np.array(R), np.array(p)) for b, (R, p) in out.items()}


@_capture
def cf_inverse_dynamics(path: Path, model_id: str) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """cfmest's inverse dynamics of :func:`synthetic_motion`, no filter.

    Through ``cfmest id MODEL MOTION -o DIR --cutoff 0`` for :data:`CLI_MODELS`,
    else ``run_inverse_dynamics(model, motion, None, FilterSpec(cutoff_hz=None))``.
    """
    mot = synthetic_motion(path, model_id).file
    if Path(path).stem in CLI_MODELS:
        out_dir = mot.parent / "cfmest"
        proc = subprocess.run([sys.executable, "-m", "cfmest.app.cli", "id", str(path), str(mot), "-o", str(out_dir),
                               "--cutoff", "0"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"cfmest id exited {proc.returncode}: {proc.stderr.strip()}")
        return read_sto(out_dir / f"{mot.stem}_inverse_dynamics.sto")
    from cfmest.app.inverse_dynamics import run_inverse_dynamics
    from cfmest.motion.kinematics import FilterSpec

    m = cf_model(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = run_inverse_dynamics(m, mot, None, FilterSpec(cutoff_hz=None))
    return np.asarray(table.time), tuple(table.columns), np.asarray(table.data)


# ---------------------------------------------------------------------------- comparisons
def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``Raᵀ Rb``, accurate for small angles: ``2 asin(|Rb - Ra|_F / (2√2))``."""
    d = np.linalg.norm(np.asarray(Rb) - np.asarray(Ra), axis=(-2, -1))
    return 2 * np.arcsin(np.minimum(d / (2 * np.sqrt(2)), 1.0))


def pose_errors(path: Path, model_id: str) -> dict[str, tuple[float, float]]:
    """``{body: (worst position error m, worst rotation error rad)}``; ``inf`` for a body cfmest lacks."""
    ref = os_poses(path, model_id)
    got = cf_poses(path, model_id)
    out = {}
    for body, (R, p) in ref.items():
        if body not in got:
            out[body] = (np.inf, np.inf)
            continue
        Rc, pc = got[body]
        out[body] = (float(np.max(np.linalg.norm(pc - p, axis=1))), float(np.max(rotation_angle(R, Rc))))
    return out


def motion_type_mismatches(path: Path) -> list[str]:
    """``"name: OpenSim X, cfmest <source> Y"`` for each disagreement (and coordinates cfmest lacks)."""
    cf = cf_motion_types(path)
    out = []
    for c in os_coordinates(path):
        claims = cf.get(c.name)
        if not claims:
            out.append(f"{c.name}: OpenSim {c.motion_type}, cfmest has no such coordinate")
        for src, mt in claims or ():
            if mt != c.motion_type:
                out.append(f"{c.name}: OpenSim {c.motion_type}, cfmest {src} {mt}")
    return out


@dataclass(frozen=True)
class IdComparison:
    """cfmest's inverse dynamics against OpenSim's on the interior frames."""

    missing: tuple[str, ...]  #: OpenSim columns cfmest does not write
    extra: tuple[str, ...]  #: cfmest columns OpenSim does not write
    errors: dict[str, float]  #: column -> max |cf - os| / range(os) over common columns
    ranges: dict[str, float]
    abs_errors: dict[str, float]

    @property
    def worst(self) -> tuple[str, float]:
        if not self.errors:
            return "", float("nan")
        k = max(self.errors, key=self.errors.get)
        return k, self.errors[k]


def interior(time: np.ndarray) -> np.ndarray:
    t0, t1 = float(time[0]), float(time[-1])
    m = EDGE * (t1 - t0)
    return (time >= t0 + m - 1e-9) & (time <= t1 - m + 1e-9)


def column_scale(a: np.ndarray) -> float:
    """The range of a column; for a constant column (a locked platform's load) its magnitude instead."""
    a = np.asarray(a, float)
    peak = float(np.max(np.abs(a)))
    rng = float(np.ptp(a))
    if rng > 1e-9 * max(1.0, peak):
        return rng
    return max(peak, 1e-9)


def compare_columns(os_out, cf_out) -> IdComparison:
    """Per-column error on OpenSim's interior frames, cfmest matched by time (to 1 µs)."""
    t_os, lab_os, d_os = os_out
    t_cf, lab_cf, d_cf = cf_out
    keep = interior(t_os)
    idx = np.searchsorted(t_cf, t_os[keep] - 1e-6)
    idx = np.minimum(idx, len(t_cf) - 1)
    if not np.allclose(t_cf[idx], t_os[keep], atol=1e-6):
        raise AssertionError("cfmest's inverse dynamics is not at OpenSim's frame times")
    errors, ranges, abs_err = {}, {}, {}
    for j, name in enumerate(lab_os):
        if name not in lab_cf:
            continue
        a = d_os[keep, j]
        b = d_cf[idx, lab_cf.index(name)]
        rng = column_scale(a)
        e = float(np.max(np.abs(b - a)))
        ranges[name], abs_err[name] = rng, e
        errors[name] = e / rng
    return IdComparison(tuple(n for n in lab_os if n not in lab_cf), tuple(n for n in lab_cf if n not in lab_os),
                        errors, ranges, abs_err)


def id_comparison(path: Path, model_id: str) -> IdComparison:
    return compare_columns(os_inverse_dynamics(path, model_id), cf_inverse_dynamics(path, model_id))


@functools.lru_cache(maxsize=None)
def os_inverse_dynamics_exact(path: Path, model_id: str) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """OpenSim's ``InverseDynamicsSolver`` at the synthetic motion's exact q, q', q'' (no differentiation),
    every force disabled, in the tool's layout (same labels, same frames): the diagnosis of differences."""
    mo = synthetic_motion(path, model_id)
    t, labels, _ = os_inverse_dynamics(path, model_id)
    names = [c.name for c in os_coordinates(path)]
    exact = osr.inverse_dynamics_exact(path, names, *(np.column_stack([x[n] for n in names])
                                                     for x in mo.speeds(path, mo.time)))
    rows = np.searchsorted(mo.time, t - 1e-9)
    return t, labels, np.column_stack([exact[label.rsplit("_", 1)[0]][rows] for label in labels])


@functools.cache
def tool_reading_comparison(path: Path, model_id: str) -> IdComparison:
    """cfmest given OpenSim's InverseDynamicsTool's reading of the motion (its derivatives taken as the
    speeds u and their rates, ``CoordinateMap.derivatives_from_speeds``) against that tool; exact
    derivatives on cfmest's side. Differs from :func:`id_comparison` only on models with FreeJoints
    or BallJoints."""
    from cfmest.app.inverse_dynamics import generalized_force_labels
    from cfmest.method.dynamics import inverse_dynamics

    m = cf_model(path)
    mo = synthetic_motion(path, model_id)
    c, cd, cdd = (np.column_stack([x[n] for n in m.coordinates]) for x in (mo.q, mo.qd, mo.qdd))
    rates, accels = m.cmap.derivatives_from_speeds(c, cd, cdd)
    q, v, a = m.state(c, rates, accels)
    gen = m.cmap.mobility_forces(c, inverse_dynamics(m, q, v, a, {}))
    return compare_columns(os_inverse_dynamics(path, model_id), (mo.time, tuple(generalized_force_labels(m)), gen))


def exact_comparisons(path: Path, model_id: str) -> tuple[IdComparison, IdComparison]:
    """``(OpenSim tool vs exact, cfmest vs exact)``: how much of a difference is each side's differentiation."""
    exact = os_inverse_dynamics_exact(path, model_id)
    return (compare_columns(exact, os_inverse_dynamics(path, model_id)),
            compare_columns(exact, cf_inverse_dynamics(path, model_id)))


POWER_TIMES = 9  #: interior times of the power balance
POWER_STEP = 1e-4  #: s, step of the five-point difference of the energy


@functools.lru_cache(maxsize=None)
def power_residuals(path: Path, model_id: str) -> dict[str, float]:
    """Power balance of each inverse dynamics on the synthetic motion's exact kinematics, no force but gravity.

    The generalized forces' power ``P = Σ_k τ_k q̇_k`` (every coordinate, the
    dependent ones with their exact speeds) must equal ``dE/dt``,
    ``E = KE + PE`` from OpenSim's own energy functions, ``dE/dt`` by the
    five-point central difference with step :data:`POWER_STEP` on the exact
    motion (truncation ~1e-12 relative). At :data:`POWER_TIMES` interior times,
    returns ``{"opensim": r, "cfmest": r}``, ``r = max |P - dE/dt| / max |dE/dt|``.
    OpenSim's forces: its ``InverseDynamicsSolver`` at the exact q, q̇, q̈; cfmest's: its
    dynamics (``Model.state`` → RNEA → ``cmap.mobility_forces``) at the same. This is an
    identity of mechanics, independent of both programs.
    """
    from cfmest.method.dynamics import inverse_dynamics
    from cfmest.app.inverse_dynamics import generalized_force_labels

    mo = synthetic_motion(path, model_id)
    names = [c.name for c in os_coordinates(path)]
    t_mid = np.linspace(EDGE * DURATION, (1 - EDGE) * DURATION, POWER_TIMES)
    h = POWER_STEP
    offsets = np.array([-2, -1, 1, 2]) * h
    q, qd, _ = mo.at(path, (t_mid[:, None] + offsets[None, :]).ravel())
    u = os_speeds(path, q, qd)
    E = osr.mechanical_energy(path, names, np.column_stack([q[n] for n in names]),
                              np.column_stack([u[n] for n in names])).reshape(POWER_TIMES, 4)
    dE = (E[:, 0] - 8 * E[:, 1] + 8 * E[:, 2] - E[:, 3]) / (12 * h)
    scale = float(np.max(np.abs(dE)))
    q, qd, qdd = mo.at(path, t_mid)
    _, u, ud = mo.speeds(path, t_mid)
    exact = osr.inverse_dynamics_exact(path, names, *(np.column_stack([x[n] for n in names]) for x in (q, u, ud)))
    p_os = sum(exact[n] * u[n] for n in names)
    out = {"opensim": float(np.max(np.abs(p_os - dE)) / scale)}
    m = cf_model(path)
    c, cd, cdd = (np.column_stack([x[n] for n in m.coordinates]) for x in (q, qd, qdd))
    qq, v, a = m.state(c, cd, cdd)
    gen = m.cmap.mobility_forces(c, inverse_dynamics(m, qq, v, a, {}))
    labels = generalized_force_labels(m)
    p_cf = sum(gen[:, j] * u[label.rsplit("_", 1)[0]] for j, label in enumerate(labels))
    out["cfmest"] = float(np.max(np.abs(p_cf - dE)) / scale)
    return out
