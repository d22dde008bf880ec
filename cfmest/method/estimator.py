"""The estimator: Algorithm 1 of Li et al. 2023 on Pinocchio, streaming and batch.

One frame (docs/method.md):

1. total ground wrench (§1): ``ḣ − m g``, read as the force RNEA's root joint
   transmits (the same wrench as from the centroidal momentum rate, to rounding);
2. central axis, pitch moment and subpoint (§2);
3. support state (§3, :mod:`cfmest.method.support`);
4. single support: the foot carries the whole wrench, reported at its centre of
   pressure with a free moment (exact); flight: nothing;
5. double support: DDCS over a grid of ``a`` (§4, :mod:`cfmest.method.ddcs`), closed-form
   ``k*`` and the minimum of ``E*(a)`` (§5, :mod:`cfmest.method.energy`), refined in
   the best cell;
6. joint moments with the estimated loads (§6).

:meth:`Estimator.step` does one frame (a controller's call: no look-ahead, the
Pinocchio ``Data`` and the kernel's input buffers are allocated once);
:meth:`Estimator.estimate` does a whole motion and returns, frame for frame,
exactly what ``step`` returns. Both make the Pinocchio calls of each frame
(:meth:`Estimator._dynamics`: one RNEA, whose root joint force is the total
ground wrench, and one pass of the joint Jacobians) and hand them to the same
compiled kernel, :func:`cfmest.method.kernel.solve_frames`, which does steps 2–6
(``step``: a stack of one frame; ``estimate``: blocks of frames).

Frames with no feasible ``a`` (the subpoint outside the quadrilateral of the two
sole segments — real feet are wider than segments) are solved after moving the
central axis parallel to itself so that its subpoint is the nearest point of
that quadrilateral (2 mm inside): the least change of the moment that makes the
DDCS feasible. That change is reported in the residual moment and flagged.

The NumPy path of the same equations (:meth:`Estimator._prepare`,
:meth:`Estimator._candidates`, :meth:`Estimator.energy_profile`) serves the
analysis tools that need the intermediate quantities (calibration, the energy
profile of Figure 7c, the distributor comparison); ``tests/test_kernel.py``
holds the kernel to it.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..method.central_axis import _project, ground_basis, norm
from ..method.ddcs import DDCSFrame, boundary_points, nearest_in_convex
from ..method.energy import EnergyFrame, FootJacobians
from ..errors import ModelError
from ..model.model import Model
from ..method.kernel import _axis as kernel_axis
from ..method.kernel import _foot as kernel_foot
from ..method.kernel import solve_frames
from ..method.support import Support, SupportConfig, convex_hull_2d
from ..errors import InputError
from ..method.weights import check_weights, default_weights

LEFT, RIGHT = 0, 1
SIDE_INDEX = {"left": LEFT, "right": RIGHT}


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator.

    Attributes:
        weights: ``{coordinate: weight}`` of the energy (default: the paper's factors).
        grid_points: candidate ``a`` values on the left sole segment.
        refine: refine the minimum inside the best grid cell by ``refine_rounds`` successive
            local grids of ``refine_points`` each (every round shrinks the bracket by
            ``(refine_points − 1)/2``; 6 rounds reach ~1e-10 m).
        refine_points: points of each refinement grid.
        refine_rounds: number of refinement rounds.
        support: support-state thresholds.
        infeasible: "project" (move the subpoint into the soles' quadrilateral, see module
            docstring) or "skip" (leave such frames unsolved, flagged, loads on the nearer foot).
        shrink: how far inside the quadrilateral the moved subpoint goes (m).
        joint_moments: also compute joint moments with the estimated loads.
    """

    weights: Mapping[str, float] | None = None
    grid_points: int = 200
    refine: bool = True
    refine_points: int = 21
    refine_rounds: int = 2
    support: SupportConfig = field(default_factory=SupportConfig)
    infeasible: str = "project"
    shrink: float = 0.002
    joint_moments: bool = True

    def __post_init__(self):
        for name in ("grid_points", "refine_points", "refine_rounds"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
                raise InputError(f"EstimatorConfig.{name} must be a whole number, got {n!r}")
        if not 3 <= self.grid_points <= 100_000 or not 3 <= self.refine_points <= 10_000:
            raise InputError(f"grid_points must be 3 to 100000 and refine_points 3 to 10000, "
                             f"got {self.grid_points} and {self.refine_points}")
        if not 0 <= self.refine_rounds <= 20:
            raise InputError(f"refine_rounds must be 0 to 20, got {self.refine_rounds}")
        if self.infeasible not in ("project", "skip"):
            raise InputError(f"infeasible must be 'project' or 'skip', got {self.infeasible!r}")
        if not (isinstance(self.shrink, (int, float)) and 0 <= self.shrink < 0.05):
            raise InputError(f"shrink must be a number in [0, 0.05) m, got {self.shrink!r}")
        if not isinstance(self.support, SupportConfig):
            raise InputError(f"support must be a SupportConfig, got {type(self.support).__name__}")
        if self.weights:  # None or {}: the paper's factors
            check_weights(self.weights)


@dataclass(frozen=True)
class FrameEstimate:
    """Estimate for one frame. World frame, SI units; index 0 = left foot, 1 = right.

    Attributes:
        time: s (NaN when not given).
        state: support state.
        force: (2, 3) N, ground on each foot.
        cop: (2, 3) m, centre of pressure on the ground plane (NaN for an unloaded foot).
        free_moment: (2, 3) N·m about the up axis through the CoP.
        a: m from the left heel along the left sole segment (NaN unless double support).
        k: share of the force along MN carried by the left foot (NaN unless double support).
        energy: E at the optimum, (N·m)² weighted (NaN unless double support).
        residual: (3,) N·m, total moment minus the feet's moments (T_X X plus any subpoint shift).
        total_force: (3,) N. total_moment: (3,) N·m about the world origin.
        projected: the subpoint had to be moved into the soles' quadrilateral.
        shift: (3,) m, how far the central axis was moved (zero unless projected); the residual
            is then ``T_X X − shift × f``.
        joint_moments: (nc,) generalised forces on the model's coordinates (None if not computed).
        placement: (2, 4, 4) world placements of the left and right foot joints (NaN for an
            invalid frame), for the plausibility flags (:mod:`cfmest.app.flags`).
    """

    time: float
    state: Support
    force: np.ndarray
    cop: np.ndarray
    free_moment: np.ndarray
    a: float
    k: float
    energy: float
    residual: np.ndarray
    total_force: np.ndarray
    total_moment: np.ndarray
    projected: bool = False
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    joint_moments: np.ndarray | None = None
    placement: np.ndarray | None = None


@dataclass(frozen=True)
class Estimate:
    """Estimates over frames (arrays with a leading frame axis; see :class:`FrameEstimate`)."""

    time: np.ndarray
    state: np.ndarray  #: (N,) int, :class:`Support` values
    force: np.ndarray  #: (N, 2, 3)
    cop: np.ndarray
    free_moment: np.ndarray
    a: np.ndarray
    k: np.ndarray
    energy: np.ndarray
    residual: np.ndarray  #: (N, 3)
    total_force: np.ndarray
    total_moment: np.ndarray
    projected: np.ndarray
    shift: np.ndarray  #: (N, 3)
    joint_moments: np.ndarray | None
    coordinates: tuple[str, ...] = ()
    placement: np.ndarray | None = None  #: (N, 2, 4, 4) foot joint placements (None if not kept)

    @classmethod
    def stack(cls, frames: list[FrameEstimate], coordinates=()) -> "Estimate":
        def arr(name):
            return np.array([getattr(f, name) for f in frames])

        jm = None if not frames or frames[0].joint_moments is None else arr("joint_moments")
        pl = arr("placement") if frames and all(f.placement is not None for f in frames) else None
        return cls(arr("time"), np.array([int(f.state) for f in frames], int), arr("force"), arr("cop"),
                   arr("free_moment"), arr("a"), arr("k"), arr("energy"), arr("residual"), arr("total_force"),
                   arr("total_moment"), arr("projected"), arr("shift"), jm, tuple(coordinates), pl)

    def __len__(self):
        return self.time.shape[0]

    def foot(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(force, cop, free_moment)`` of one foot, each (N, 3)."""
        i = SIDE_INDEX[side]
        return self.force[:, i], self.cop[:, i], self.free_moment[:, i]



@dataclass(slots=True)
class _Frame:
    """One frame after the Pinocchio calls (:meth:`Estimator._prepare`), world frame; per-foot
    tuples are (left, right). ``derivatives`` (coordinate-map slopes) and ``hulls`` are filled on
    first use."""

    f: np.ndarray  #: total ground force
    com: np.ndarray  #: centre of mass
    tau_origin: np.ndarray  #: total ground moment about the world origin
    tau0: np.ndarray  #: (nv,) RNEA without ground loads
    J: tuple  #: (6, nv) foot joint Jacobians, world-aligned at the joint origin
    origin: tuple  #: foot joint origins
    heel: tuple  #: heel points A, C on the ground
    toe: tuple  #: toe points B, D on the ground
    soles: tuple  #: (K, 3) sole points
    p_axis: np.ndarray  #: point of the central axis
    T: np.ndarray  #: pitch moment
    s2: np.ndarray  #: (2,) subpoint in ground-plane coordinates
    low: dict  #: side → lowest sole point within the contact height
    planted: bool  #: both feet planted together
    c: np.ndarray | None
    H: tuple  #: (4, 4) foot joint placements
    v: np.ndarray  #: Pinocchio velocity
    derivatives: np.ndarray | None = None
    hulls: dict | None = None

    @property
    def feet(self):  # (A, B, C, D) as the DDCS names them
        return self.heel[0], self.toe[0], self.heel[1], self.toe[1]


def _as_float(x, name: str, where: str) -> np.ndarray:
    """``x`` as a float array, or an :class:`InputError` in our words (None, strings, ragged lists)."""
    if x is None:
        raise InputError(f"{where}: {name} is None; give an array of numbers")
    try:
        return np.asarray(x, float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {name} is not an array of numbers ({exc})") from None


def _finite(x: np.ndarray) -> bool:
    """All entries finite (one BLAS call: ``0 · x`` sums to NaN exactly when an entry is inf or NaN)."""
    return not math.isnan(x @ np.zeros(x.shape[-1])) if x.ndim == 1 else bool(np.isfinite(x).all())


@dataclass(slots=True)
class _Stack:
    """DDCS and energy inputs of some double-support frames (leading axis: frames)."""

    f: np.ndarray
    p_axis: np.ndarray
    T: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    left: FootJacobians
    right: FootJacobians
    tau0s: np.ndarray

    def take(self, rows) -> "_Stack":
        def foot(j):
            return FootJacobians(j.Jv[rows], j.Jw[rows], j.origin[rows])
        return _Stack(self.f[rows], self.p_axis[rows], self.T[rows], self.A[rows], self.B[rows], self.C[rows],
                      self.D[rows], foot(self.left), foot(self.right), self.tau0s[rows])


class Estimator:
    """Ground contact forces and moments from kinematics (Li et al. 2023), on a :class:`Model`.

    Example:
        >>> est = Estimator(Model.from_osim("subject01.osim"))
        >>> frame = est.step(q, v, a)              # one frame, e.g. in a control loop
        >>> result = est.estimate(state)           # a whole motion (cfmest.motion.motion.MotionState)
    """

    #: frames whose Pinocchio results :meth:`estimate` buffers before each kernel call (two buffers)
    block_frames = 256

    def __init__(self, model: Model, config: EstimatorConfig | None = None):
        model.require_feet()
        from ..app.plausibility import check_model_mass

        check_model_mass(model, warn=False)
        self.model = model
        self.config = config or EstimatorConfig()
        if not isinstance(self.config, EstimatorConfig):
            raise InputError(f"config must be an EstimatorConfig, got {type(self.config).__name__}")
        weights = check_weights(self.config.weights) if self.config.weights else default_weights(model.coordinates)
        self.weights = dict(weights)
        self._setup_energy(weights)
        self.up = model.up
        self.h = model.ground_height
        self._e1, self._e2 = ground_basis(self.up)
        weight = model.total_mass * float(np.linalg.norm(model.model.gravity.linear))
        self._flight = max(self.config.support.flight_force, self.config.support.flight_fraction * weight)
        self._feet = [model.feet["left"], model.feet["right"]]
        self._joint_ids = tuple(foot.joint_id for foot in self._feet)
        self._roots = [j for j in range(1, model.model.njoints) if model.model.parents[j] == 0]
        # heel, toe and sole points of each foot in its joint's frame, (2 + K, 3)
        self._local = [np.vstack([ft.geometry.heel, ft.geometry.toe, ft.geometry.sole]) @ ft.placement.rotation.T
                       + ft.placement.translation for ft in self._feet]
        self._unit_grid = np.linspace(0.0, 1.0, self.config.grid_points)
        self._unit_refine = np.linspace(-1.0, 1.0, self.config.refine_points)
        self._B2 = np.stack([self._e1, self._e2])
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._up = tuple(self.up.tolist())
        self._basis = (tuple(self._e1.tolist()), tuple(self._e2.tolist()))
        self._setup_kernel()

    # ------------------------------------------------------------------ set-up
    def _setup_energy(self, weights: Mapping[str, float]):
        m = self.model
        names = list(weights)
        for n in names:
            if n not in m.output_coordinates:
                raise ModelError(f"energy coordinate {n!r} is not a coordinate of the model "
                                 f"(coordinates: {', '.join(m.output_coordinates)})", m.source)
        self._w = np.array([weights[n] for n in names], float)
        self._energy_names = tuple(names)
        rows, cols, joints = [], [], []
        if m.cmap is not None:
            for r, n in enumerate(names):
                for j in m.cmap.own_joints_of(n):
                    rows.append(r)
                    cols.append(m.model.joints[j + 1].idx_v)
                    joints.append(j)
        else:
            for r, n in enumerate(names):
                rows.append(r)
                cols.append(m.velocity_index(n))
                joints.append(-1)
        self._G_rows, self._G_cols, self._G_joints = np.array(rows), np.array(cols), np.array(joints)
        if m.cmap is not None:
            # coordinates recoverable from q: those with an identity joint
            ident = {}
            for j, (k, fn) in enumerate(zip(m.cmap.source, m.cmap.functions)):
                from ..osim.functions import Linear

                if isinstance(fn, Linear) and fn.is_identity and k not in ident:
                    ident[int(k)] = j
            self._ident = ident
            self._ident_index = (np.array([ident[k] for k in range(m.cmap.nc)])
                                 if len(ident) == m.cmap.nc else None)

    def _coordinates_from_q(self, q) -> np.ndarray:
        cm = self.model.cmap
        if self._ident_index is None:
            missing = [cm.coordinates[k] for k in range(cm.nc) if k not in self._ident]
            raise ModelError(f"coordinates {', '.join(missing)} cannot be read from q: pass c")
        return q[..., self._ident_index]

    def _ground2(self, points) -> np.ndarray:
        """Points (..., 3) projected on the ground, in its coordinates (e1, e2) → (..., 2)."""
        points = np.asarray(points, float)
        g1, g2 = self._plane2(points[..., 0], points[..., 1], points[..., 2])
        return np.stack([g1, g2], axis=-1)

    def _plane2(self, x0, x1, x2):
        """Ground-plane coordinates ``(e1·p, e2·p)`` of the projections ``p`` of points given by
        components (floats or arrays: the same arithmetic)."""
        p0, p1, p2 = _project(x0, x1, x2, *self._up, self.h)
        (a0, a1, a2), (b0, b1, b2) = self._basis
        return p0 * a0 + p1 * a1 + p2 * a2, p0 * b0 + p1 * b1 + p2 * b2

    # ------------------------------------------------------------------ one frame
    def _prepare(self, q, v, a, c) -> _Frame:
        """One frame's intermediate quantities for the analysis tools (§1–3): the Pinocchio calls of
        :meth:`_dynamics`, the centre of mass, and the feet and central axis by the kernel's own
        functions (:func:`cfmest.method.kernel._foot`, :func:`cfmest.method.kernel._axis`)."""
        b = _Buffers(self, 1)
        self._dynamics(q, v, a, b, 0)
        model, data = self.model.model, self.model.data
        com = pin.centerOfMass(model, data, pin.KinematicLevel.POSITION, False).copy()  # from the placements
        f, tau_origin = b.wrench[0, :3].copy(), b.wrench[0, 3:].copy()
        local, n_local, geometry, thresholds = self._const[:4]
        up, h = tuple(geometry[:3]), float(geometry[3])
        e1, e2 = tuple(geometry[4:7]), tuple(geometry[7:10])
        px, py = np.empty(local.shape[1] - 2), np.empty(local.shape[1] - 2)
        feet, vel = [], []
        for k in (LEFT, RIGHT):
            H = b.placement[0, k]
            heel, toe, o, low, v_low = kernel_foot(H, b.jacobian[0, k], v, local[k], n_local[k], up, h, e1, e2,
                                                   float(thresholds[1]), px, py)
            soles = local[k, 2:n_local[k]] @ H[:3, :3].T + H[:3, 3]
            feet.append((np.array(heel), np.array(toe), np.array(o), bool(low), soles, H.copy(), b.jacobian[0, k].copy()))
            vel.append(np.array(v_low))
        rel = vel[0] - vel[1]
        rel -= (rel @ self.up) * self.up
        planted = feet[0][3] and feet[1][3] and float(np.linalg.norm(rel)) < self.config.support.max_relative_speed
        p_axis, T, _, sx, sy = kernel_axis(tuple(f.tolist()), tuple(tau_origin.tolist()), tuple(feet[0][2].tolist()),
                                           up, h, e1, e2)
        return _Frame(f, com, tau_origin, b.tau0[0].copy(), tuple(ft[6] for ft in feet), tuple(ft[2] for ft in feet),
                      tuple(ft[0] for ft in feet), tuple(ft[1] for ft in feet), tuple(ft[4] for ft in feet),
                      np.array(p_axis), np.array(T), np.array([sx, sy]),
                      {"left": feet[0][3], "right": feet[1][3]}, planted, c, tuple(ft[5] for ft in feet), v)

    def classify(self, fr: _Frame) -> Support:
        """Support state of a prepared frame (§3), as :meth:`step` finds it (the kernel's rule)."""
        return Support(int(self._solve([fr]).state[0]))

    def _hulls(self, fr: _Frame) -> dict:
        if fr.hulls is None:
            fr.hulls = {s: convex_hull_2d(self._ground2(fr.soles[k])) for s, k in SIDE_INDEX.items()}
        return fr.hulls

    # ------------------------------------------------------------------ the two entry points
    def step(self, q, v, a, c=None, time: float = float("nan")) -> FrameEstimate:
        """Estimate one frame from Pinocchio ``q, v, a`` (and coordinates ``c`` when the model's
        coordinate map is not recoverable from ``q``)."""
        m = self.model
        q, v, a = self._arrays(q, v, a)
        if not (_finite(q) and _finite(v) and _finite(a)):  # a NaN sensor reading: flagged, not raised
            return self._invalid(time)
        b = self._one
        self._dynamics(q, v, a, b, 0)
        b.velocity[0] = v
        if m.cmap is not None:
            b.slopes[0] = m.cmap.own_derivatives(self._coordinates_from_q(q) if c is None else np.asarray(c, float))
        o = _Outputs(1, self._nc, self.config.joint_moments)  # fresh arrays: the result owns them
        solve_frames(*b.inputs, *self._const, *o.args)
        return FrameEstimate(float(time), Support(int(o.state[0])), o.force[0], o.cop[0], o.free_moment[0],
                             float(o.a[0]), float(o.k[0]), float(o.energy[0]), o.residual[0], o.total_force[0],
                             o.total_moment[0], bool(o.projected[0]), o.shift[0],
                             None if o.joint_moments is None else o.joint_moments[0], b.placement[0].copy())

    def step_coordinates(self, c, cd, cdd, time: float = float("nan")) -> FrameEstimate:
        """:meth:`step` from the model's own (OpenSim) coordinates, in :attr:`Model.coordinates` order,
        SI units (rad, m): ``c``, their velocities ``cd`` and accelerations ``cdd`` (each ``(nc,)``).
        Pinocchio's ``q`` is ``model.state(c, cd, cdd)[0]``: one entry per joint of the converted
        model, which is not one per coordinate (a coupled knee has several)."""
        m = self.model
        nc = len(m.coordinates)
        arrs = []
        for name, x in (("c", c), ("cd", cd), ("cdd", cdd)):
            arr = _as_float(x, name, "Estimator.step_coordinates")
            if arr.shape != (nc,):
                raise InputError(f"Estimator.step_coordinates: {name} has shape {arr.shape}, expected ({nc},): one value "
                                 f"per coordinate of the model, in this order: {', '.join(m.coordinates)}")
            arrs.append(arr)
        if m.cmap is None:
            return self.step(*arrs, time=time)
        q, v, a = m.state(*arrs)
        return self.step(q, v, a, arrs[0], time)

    def _arrays(self, q, v, a):
        """``q, v, a`` as float arrays of the model's sizes, or an :class:`InputError` that says what q is."""
        out = [_as_float(x, name, "Estimator.step") for name, x in (("q", q), ("v", v), ("a", a))]
        m = self.model
        want = (m.nq, m.nv, m.nv)
        for name, arr, n in zip(("q", "v", "a"), out, want):
            if arr.shape != (n,):
                raise InputError(f"Estimator.step: {name} has shape {arr.shape}, expected ({n},); {self._what_q()}")
        return out

    def _what_q(self) -> str:
        m = self.model
        joints = list(m.model.names[1:])
        text = (f"this model has nq = {m.nq}, nv = {m.nv}: one entry per Pinocchio joint ({', '.join(joints)})")
        if m.cmap is not None:
            text += (f"; it has {len(m.coordinates)} OpenSim coordinates, which are not q: pass them to "
                     "Estimator.step_coordinates(c, cd, cdd), or map them with q, v, a = model.state(c, cd, cdd)")
        text += "; for a whole motion (2-D arrays) use Estimator.estimate(state)"
        return text

    def estimate(self, state) -> Estimate:
        """Estimate every frame of a motion (a :class:`~cfmest.motion.MotionState` or anything with
        ``time, q, v, a`` and optionally ``c``): frame for frame what :meth:`step` returns.

        Frames go in blocks of :attr:`block_frames`: the Pinocchio calls of a block run frame by
        frame, then the kernel (:func:`cfmest.method.kernel.solve_frames`) runs once over the block, in a
        worker thread (it releases the GIL) while the next block's Pinocchio calls run, in two
        alternating buffers.
        """
        m = self.model
        c_all = getattr(state, "c", None)
        try:
            Q, V, A = (_as_float(getattr(state, n), n, "Estimator.estimate") for n in ("q", "v", "a"))
            time = _as_float(state.time, "time", "Estimator.estimate")
        except AttributeError as exc:
            raise InputError(f"Estimator.estimate needs a state with time, q, v, a (a cfmest.motion.motion.MotionState): "
                             f"{exc}") from None
        n = time.shape[0] if time.ndim == 1 else -1
        for name, arr, k in (("q", Q, m.nq), ("v", V, m.nv), ("a", A, m.nv)):
            if time.ndim != 1 or arr.shape != (n, k):
                raise InputError(f"Estimator.estimate: state.{name} has shape {arr.shape}, expected (frames, {k}) with "
                                 f"{n} frames (time {time.shape}); {self._what_q()}")
        if c_all is not None and m.cmap is not None:
            c_all = _as_float(c_all, "c", "Estimator.estimate")
            if c_all.shape != (n, len(m.coordinates)):
                raise InputError(f"Estimator.estimate: state.c has shape {c_all.shape}, expected ({n}, "
                                 f"{len(m.coordinates)}): the coordinates {', '.join(m.coordinates)}")
        out = self._invalid_estimate(time)
        valid = np.flatnonzero(np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(A).all(axis=1))
        C = None
        if m.cmap is not None:
            C = self._coordinates_from_q(Q) if c_all is None else np.asarray(c_all, float)
        blocks = [valid[s:s + self.block_frames] for s in range(0, len(valid), self.block_frames)]
        size = min(self.block_frames, max(len(valid), 1))
        buffers = [_Buffers(self, size) for _ in range(min(len(blocks), 2))]

        def collect(job):  # wait for a block's kernel, then copy its rows out
            future, idx, b = job
            future.result()
            for name in _Outputs.names:
                dst = getattr(out, name)
                if dst is not None:
                    dst[idx] = getattr(b.out, name)[:len(idx)]
            out.placement[idx] = b.placement[:len(idx)]

        with ThreadPoolExecutor(max_workers=1) as worker:
            jobs = []
            for k, idx in enumerate(blocks):
                b = buffers[k % 2]
                if len(jobs) == 2:  # this buffer's previous block must be done
                    collect(jobs.pop(0))
                for j, i in enumerate(idx):
                    self._dynamics(Q[i], V[i], A[i], b, j)
                b.velocity[:len(idx)] = V[idx]
                if C is not None:
                    b.slopes[:len(idx)] = m.cmap.own_derivatives(C[idx])
                jobs.append((worker.submit(self._run, b, len(idx)), idx, b))
            for job in jobs:
                collect(job)
        return out

    # ------------------------------------------------------------------ the kernel's inputs and outputs
    def _setup_kernel(self):
        """The kernel's constant arguments (:func:`cfmest.method.kernel.solve_frames`)."""
        cfg, m = self.config, self.model
        K = max(len(p) for p in self._local)
        local = np.zeros((2, K, 3))
        for k, p in enumerate(self._local):
            local[k, :len(p)] = p
        if self._local[0].shape[0] != self._local[1].shape[0]:  # unequal soles: pad with the last point
            for k, p in enumerate(self._local):
                local[k, len(p):] = p[-1]
        source = (np.asarray(m.cmap.own_source, np.int64) if m.cmap is not None else np.zeros(0, np.int64))
        self._const = (local, np.array([len(p) for p in self._local], np.int64),
                       np.concatenate([self.up, [self.h], self._e1, self._e2]).astype(float),
                       np.array([self._flight, cfg.support.max_contact_height, cfg.support.max_relative_speed,
                                 cfg.shrink], float),
                       np.array([cfg.refine_rounds if cfg.refine else 0, cfg.infeasible == "project",
                                 bool(cfg.joint_moments)], np.int64),
                       self._w, self._G_rows.astype(np.int64), self._G_cols.astype(np.int64),
                       self._G_joints.astype(np.int64), source, self._unit_grid, self._unit_refine)
        self._nc = len(m.output_coordinates) if m.cmap is not None else m.nv  # free-flyer models: forces on v
        self._one = _Buffers(self, 1)

    def _dynamics(self, q, v, a, b: "_Buffers", j: int):
        """The Pinocchio calls of one frame into row ``j`` of ``b``: one RNEA (its root joints'
        force is the total ground wrench, eq. 1: ``ḣ − m g`` mapped to the world origin) and one
        pass of the joint Jacobians (with the placements)."""
        model, data = self.model.model, self.model.data
        pin.rnea(model, data, q, v, a)
        b.tau0[j] = data.tau
        pin.computeJointJacobians(model, data, q)  # RNEA leaves data.oMi alone
        oMi, forces, roots = data.oMi, data.f, self._roots
        wrench = oMi[roots[0]].act(forces[roots[0]])
        for r in roots[1:]:
            wrench = wrench + oMi[r].act(forces[r])
        b.wrench[j] = wrench.vector
        placement, jacobian = b.placement[j], b.jacobian[j]
        for k, jid in enumerate(self._joint_ids):
            placement[k] = oMi[jid].np
            jacobian[k] = pin.getJointJacobian(model, data, jid, self._lwa)

    def _run(self, b: "_Buffers", n: int):
        """The kernel on the first ``n`` rows of ``b``."""
        solve_frames(*(x[:n] for x in b.inputs), *self._const, *(x[:n] for x in b.out.args))

    def _invalid_estimate(self, time) -> "Estimate":
        n = len(time)
        return Estimate(np.array(time, float), np.full(n, int(Support.INVALID)), np.zeros((n, 2, 3)),
                        np.full((n, 2, 3), np.nan), np.zeros((n, 2, 3)), np.full(n, np.nan), np.full(n, np.nan),
                        np.full(n, np.nan), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, bool),
                        np.zeros((n, 3)), np.zeros((n, self._nc)) if self.config.joint_moments else None,
                        tuple(self.model.output_coordinates), np.full((n, 2, 4, 4), np.nan))

    def _solve(self, frs: list) -> "Estimate":
        """States and loads of prepared frames (:meth:`_prepare`, possibly with another total
        wrench in ``f``/``tau_origin``), by the kernel, as arrays."""
        b = _Buffers(self, len(frs))
        for j, fr in enumerate(frs):
            b.tau0[j] = fr.tau0
            b.wrench[j, :3], b.wrench[j, 3:] = fr.f, fr.tau_origin
            b.placement[j] = fr.H
            b.jacobian[j] = fr.J
            b.velocity[j] = fr.v
        if self.model.cmap is not None:
            b.slopes[:] = self._derivatives(frs)
        self._run(b, len(frs))
        return b.out

    # ------------------------------------------------------------------ over stacks of frames
    def _derivatives(self, frs: list) -> np.ndarray:
        """Coordinate-map slopes ``f_j'(c)`` (n, nq) of frames of a converted model, each computed once."""
        missing = [fr for fr in frs if fr.derivatives is None]
        if len(missing) == 1:  # one frame: the scalar path (bit-identical to the array path)
            missing[0].derivatives = self.model.cmap.own_derivatives(missing[0].c)
        elif missing:
            for fr, d in zip(missing, self.model.cmap.own_derivatives(np.array([fr.c for fr in missing]))):
                fr.derivatives = d
        return np.array([fr.derivatives for fr in frs])

    def _inputs(self, frs: list) -> _Stack:
        """DDCS and energy inputs of frames: wrench, sole segments, foot Jacobians mapped by ``G`` (§5)."""
        n = len(frs)
        G = np.zeros((n, len(self._w), self.model.nv))
        if self.model.cmap is None:
            G[:, self._G_rows, self._G_cols] = 1.0
        else:
            G[:, self._G_rows, self._G_cols] = self._derivatives(frs)[:, self._G_joints]
        feet = []
        for k in (LEFT, RIGHT):
            J = np.array([fr.J[k] for fr in frs])
            feet.append(FootJacobians(G @ np.swapaxes(J[:, :3], -1, -2), G @ np.swapaxes(J[:, 3:], -1, -2),
                                      np.array([fr.origin[k] for fr in frs])))
        ends = np.array([fr.feet for fr in frs])
        return _Stack(np.array([fr.f for fr in frs]), np.array([fr.p_axis for fr in frs]), np.array([fr.T for fr in frs]),
                      ends[:, 0], ends[:, 1], ends[:, 2], ends[:, 3], feet[0], feet[1],
                      (G @ np.array([fr.tau0 for fr in frs])[..., None])[..., 0])

    def _grid(self, x: _Stack) -> np.ndarray:
        """Candidate ``a`` (frames × G): the uniform grid on the left sole segment, then the ``a`` at
        which ``N`` reaches ``C`` and ``D`` (NaN where outside the segment: never feasible)."""
        L = norm(x.B - x.A)
        return np.concatenate((self._unit_grid * L[:, None], boundary_points(x.f, x.p_axis, x.A, x.B, x.C, x.D)), axis=-1)

    def _shift(self, fr: _Frame, x: _Stack, j: int) -> np.ndarray:
        """Parallel move of the central axis of ``fr`` (row ``j`` of ``x``) that puts its subpoint
        inside the soles' quadrilateral."""
        quad = convex_hull_2d(np.stack([x.A[j], x.B[j], x.C[j], x.D[j]]) @ self._B2.T)
        return (nearest_in_convex(quad, fr.s2, self.config.shrink) - fr.s2) @ self._B2

    def _candidate_passes(self, frs: list):
        """DDCS candidates of frames on their grids; frames with none feasible are retried with the
        central axis moved (``infeasible="project"``).

        Returns:
            ``(x, energy, passes, ok, shift, projected)``: the inputs (``x.p_axis`` moved where
            retried), the frames' :class:`~cfmest.energy.EnergyFrame`, and ``passes``, a list of
            ``(rows, DDCSFrame, grid, candidates, k, E)`` — all frames, then the retried ones.
        """
        m = len(frs)
        x = self._inputs(frs)
        dd = DDCSFrame(x.f, x.p_axis, x.T, x.A, x.B, x.C, x.D)
        en = EnergyFrame(x.tau0s, x.left, x.right, dd.A, dd.u, dd.C, dd.w, self._w)
        grid = self._grid(x)
        cand = dd.candidates(grid)
        passes = [(np.arange(m), dd, grid, cand, *en.minimum(cand))]
        ok = cand.feasible.any(axis=-1)
        shift, projected = np.zeros((m, 3)), np.zeros(m, bool)
        if not ok.all() and self.config.infeasible == "project":
            redo = np.flatnonzero(~ok)
            for j in redo:
                shift[j] = self._shift(frs[j], x, j)
                x.p_axis[j] = x.p_axis[j] + shift[j]
                projected[j] = True
            xr = x.take(redo)
            dd = DDCSFrame(xr.f, xr.p_axis, xr.T, xr.A, xr.B, xr.C, xr.D)
            grid = self._grid(xr)
            cand = dd.candidates(grid)
            passes.append((redo, dd, grid, cand, *en.take(redo).minimum(cand)))
            ok[redo] = cand.feasible.any(axis=-1)
        return x, en, passes, ok, shift, projected

    # ------------------------------------------------------------------ one frame's internals (calibration, plots)
    def _candidates(self, fr: _Frame):
        """Feasible DDCS candidates of a prepared frame treated as double support, moving the
        subpoint if needed.

        Returns:
            ``(grid, candidates, p_axis, shift, projected)``; candidates None when unsolvable.
            NaN grid entries (boundary points off the segment) are never feasible.
        """
        x, _, passes, ok, shift, projected = self._candidate_passes([fr])
        _, _, grid, cand, _, _ = passes[-1]
        return grid[0], cand.frame(0) if ok[0] else None, x.p_axis[0], shift[0], bool(projected[0])

    def _jacobians(self, fr: _Frame):
        """``([left, right], tau0s)`` of a prepared frame: :class:`FootJacobians` and ``G τ0``."""
        x = self._inputs([fr])
        return [FootJacobians(j.Jv[0], j.Jw[0], j.origin[0]) for j in (x.left, x.right)], x.tau0s[0]

    def energy_profile(self, q, v, a, c=None):
        """``E*(a)`` on the estimator's grid for one frame treated as double support (Figure 7c).

        Returns:
            ``(a, E)`` sorted by ``a``, ``E = inf`` where infeasible; ``(None, None)`` if no candidate is feasible.
        """
        q, v, a = (np.asarray(x, float) for x in (q, v, a))
        if self.model.cmap is not None and c is None:
            c = self._coordinates_from_q(q)
        fr = self._prepare(q, v, a, c)
        _, _, passes, ok, _, _ = self._candidate_passes([fr])
        if not ok[0]:
            return None, None
        _, _, grid, _, _, E = passes[-1]
        grid, E = grid[0], E[0]
        keep = np.isfinite(grid)
        grid, E = grid[keep], E[keep]
        order = np.argsort(grid)
        return grid[order], E[order]

    def _invalid(self, time) -> FrameEstimate:
        z = np.zeros((2, 3))
        nc = len(self.model.output_coordinates) if self.model.cmap is not None else self.model.nv
        return FrameEstimate(float(time), Support.INVALID, z, np.full((2, 3), np.nan), z.copy(), np.nan, np.nan, np.nan,
                             np.zeros(3), np.zeros(3), np.zeros(3), False, np.zeros(3),
                             np.zeros(nc) if self.config.joint_moments else None, np.full((2, 4, 4), np.nan))


class _Outputs:
    """Output arrays of the kernel for ``n`` frames (the fields of :class:`Estimate`)."""

    names = ("state", "force", "cop", "free_moment", "a", "k", "energy", "residual", "total_force",
             "total_moment", "projected", "shift", "joint_moments")

    def __init__(self, n: int, nc: int, joint_moments: bool):
        self.state = np.empty(n, np.int64)
        self.force, self.cop, self.free_moment = np.empty((n, 2, 3)), np.empty((n, 2, 3)), np.empty((n, 2, 3))
        self.a, self.k, self.energy = np.empty(n), np.empty(n), np.empty(n)
        self.residual, self.total_force, self.total_moment = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        self.projected, self.shift = np.empty(n, np.bool_), np.empty((n, 3))
        self.joint_moments = np.empty((n, nc)) if joint_moments else None
        #: in :func:`~cfmest.kernel.solve_frames`'s order
        self.args = (self.state, self.force, self.cop, self.free_moment, self.a, self.k, self.energy, self.projected,
                     self.shift, self.residual, self.total_force, self.total_moment,
                     np.empty((n, 0)) if self.joint_moments is None else self.joint_moments)


class _Buffers:
    """The kernel's per-frame inputs and outputs for up to ``n`` frames, allocated once."""

    def __init__(self, est: Estimator, n: int):
        m = est.model
        nv = m.nv
        self.wrench, self.tau0, self.velocity = np.empty((n, 6)), np.empty((n, nv)), np.empty((n, nv))
        self.placement, self.jacobian = np.empty((n, 2, 4, 4)), np.empty((n, 2, 6, nv))
        self.slopes = np.empty((n, m.cmap.nq if m.cmap is not None else 0))
        self.out = _Outputs(n, est._nc, est.config.joint_moments)
        #: in :func:`~cfmest.kernel.solve_frames`'s order
        self.inputs = (self.wrench, self.placement, self.jacobian, self.velocity, self.tau0, self.slopes)
