"""The estimator: Algorithm 1 of Li et al. 2023 on Pinocchio, streaming and batch.

One frame (docs/method.md):

1. total ground wrench (§1): ``ḣ − m g``, read as the force RNEA's root joint
   transmits (the same wrench as from the centroidal momentum rate, to rounding);
2. central axis, pitch moment and subpoint (§2);
3. support state (§3);
4. single support: the foot carries the whole wrench, reported at its centre of
   pressure with a free moment (exact); flight: nothing;
5. double support: DDCS over a grid of ``a`` (§4), closed-form ``k*`` and the
   minimum of ``E*(a)`` (§5), refined in the best cell;
6. joint moments with the estimated loads (§6).

The estimator makes the Pinocchio calls of each frame (:meth:`Estimator.frame_inputs`:
one RNEA, whose root joints' forces are the total ground wrench, and one pass of the joint
Jacobians), has them turned into the kernel's inputs (:func:`cfmest.method.solve.pinocchio_inputs`)
and hands those, with its constant :attr:`Estimator.settings`, to the compiled
kernel (:func:`cfmest.method.solve.solve_frames`), which does steps 2–6: the one
implementation of the method. :meth:`Estimator.step` does one frame (a controller's call:
no look-ahead, buffers allocated once); :meth:`Estimator.estimate` does a whole motion in
blocks (the kernel of one block runs in a worker thread while the next block's Pinocchio
calls run) and returns, frame for frame, exactly what ``step`` returns.
:meth:`Estimator.solve` runs the kernel on given inputs (e.g. another total wrench, as the
split mode of :mod:`cfmest.app.compare` does); calibration (:mod:`cfmest.method.calibrate`)
and :meth:`Estimator.energy_profile` run the kernel's own search too.

Frames with no feasible ``a`` (the subpoint outside the quadrilateral of the two
sole segments — real feet are wider than segments) are solved after moving the
central axis parallel to itself so that its subpoint is the nearest point of
that quadrilateral (2 mm inside): the least change of the moment that makes the
DDCS feasible. That change is reported in the residual moment and flagged.

State: mode "contact" carries the feet's rest heights and the previous frame's shares from frame to
frame; that state is a :class:`Stream` a controller owns (:meth:`Estimator.stream`; ``reset``,
``copy``, ``prime``), :meth:`Estimator.step` runs on the estimator's default stream, and
:meth:`Estimator.estimate` on a fresh stream of its own: a batch call never reads or changes a stream,
and :attr:`Estimator.settings`, the kernel's constant inputs, are never written.

Threads: an Estimator has its own Pinocchio ``Data`` and buffers, so several
Estimators on one :class:`~cfmest.model.model.Model` run in parallel threads; one
Estimator shared by threads is safe too (its calls take a lock, so they run one at a
time). Results do not depend on either.
"""
from __future__ import annotations

import math
import threading
import time as _time
import warnings
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..errors import InputError, ModelError
from ..model.model import Model, check_model_mass
from ..model.units import PlausibleBounds, check_sampling
from ..osim.functions import Linear
from ..osim.storage import Table
from . import solve, tables
from .contact import ContactConfig, flat_stance, foot_placements, foot_points, point_heights, rest_heights
from .flags import FrameFlags, frame_flags
from .solve import FrameInputs, Outputs, Settings
from .phases import ContinuityConfig, causal_gain, phase_targets
from .support import Support, SupportConfig, ground_basis
from .weights import check_weights, default_weights

#: foot index of each side in the (2, ...) arrays of the estimates
FOOT_INDEX = {"left": 0, "right": 1}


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
        mode: "contact" (the default, as ``cfmest estimate``'s: each foot's sole segment shortened to
            its part on the ground and the support state from the feet's contact,
            :mod:`cfmest.method.contact`; docs/method.md §8) or "paper" (the method of Li et al. 2023
            as METHOD.md states it, unchanged: ``EstimatorConfig(mode="paper")`` reproduces the paper).
        contact: thresholds of mode "contact".
        continuity: mode "contact": continuity of the shares through double support
            (:mod:`cfmest.method.phases`; docs/method.md §9).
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
    mode: str = "contact"
    contact: ContactConfig = field(default_factory=ContactConfig)
    continuity: ContinuityConfig = field(default_factory=ContinuityConfig)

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
        if self.mode not in ("paper", "contact"):
            raise InputError(f"EstimatorConfig.mode must be 'paper' or 'contact', got {self.mode!r}")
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
            invalid frame), for the plausibility flags (:mod:`cfmest.method.flags`).
        context: ``(model, support config)`` of the estimator that made it (for :attr:`flags`).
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
    context: tuple | None = field(default=None, repr=False, compare=False)

    @cached_property
    def flags(self) -> tuple[str, ...]:
        """The plausibility flags of this frame (:mod:`cfmest.method.flags`; docs/flags.md), e.g.
        ``("cop_outside_sole",)``, ``()`` when none: the reasons of the ``flags`` column of
        ``_states.csv`` (joined by ``|`` there). Computed on first access (~0.2 ms: not in a
        controller's tick unless wanted)."""
        return _labels(Estimate.stack([self]).flags.labels()[0])

    def __repr__(self) -> str:
        """One line: time, support state, each foot's vertical force (along the model's up axis when
        known, else the force's magnitude), ``a`` and ``k`` in double support, the flags."""
        up = None if self.context is None else np.asarray(self.context[0].up, float)
        f = np.asarray(self.force, float)
        what, values = ("vertical force", f @ up) if up is not None else ("force", np.linalg.norm(f, axis=1))
        parts = [f"t={self.time:.4g} s", Support(int(self.state)).label if int(self.state) in _SUPPORT
                 else str(self.state), f"{what} left {values[0]:.0f} N, right {values[1]:.0f} N"]
        if np.isfinite(self.a):
            parts.append(f"a={self.a:.4g} m, k={self.k:.3g}")
        if self.context is not None:
            try:
                parts.append("flags " + ("|".join(self.flags) if self.flags else "none"))
            except InputError:
                pass
        return f"FrameEstimate({'; '.join(parts)})"

    def _repr_html_(self) -> str:
        import html

        return f"<code>{html.escape(repr(self))}</code>"

    @classmethod
    def _of(cls, *values) -> "FrameEstimate":
        """A FrameEstimate of all its fields in order, without the frozen ``__init__``'s one
        ``object.__setattr__`` per field (``Estimator.step``, once per controller tick); equal to
        ``FrameEstimate(*values)``."""
        obj = object.__new__(cls)
        obj.__dict__.update(zip(_FRAME_FIELDS, values))
        return obj


_FRAME_FIELDS = tuple(f.name for f in fields(FrameEstimate))
#: the support state of each kernel state code
_SUPPORT = {int(s): s for s in Support}


@dataclass(frozen=True)
class MethodNote:
    """A part of the method that could not apply to some frames, and what was done instead (named in
    ``_summary.json``'s ``method_fallbacks`` and in one warning: never a silent change of method).

    Attributes:
        part: which step, e.g. ``"contact_region"`` (docs/method.md §8).
        foot: ``"left"``, ``"right"`` or ``""`` (both, or none in particular).
        reason: why, and what was used instead.
        frames: the frame indices it concerns.
    """

    part: str
    foot: str
    reason: str
    frames: tuple[int, ...] = ()

    def to_dict(self) -> dict:
        """For the summary: the frames as ``[first, last]`` runs of consecutive indices."""
        f = np.asarray(self.frames, int)
        runs = np.split(f, np.flatnonzero(np.diff(f) > 1) + 1) if len(f) else []
        return {"part": self.part, "foot": self.foot, "reason": self.reason, "frames": len(f),
                "frame_ranges": [[int(r[0]), int(r[-1])] for r in runs]}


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
    #: ``(model, support config)`` of the estimator that made it (for :attr:`flags`)
    context: tuple | None = field(default=None, repr=False, compare=False)
    #: the parts of the method that could not apply, and the frames they concern (:class:`MethodNote`)
    method_notes: tuple = ()

    @classmethod
    def stack(cls, frames: list[FrameEstimate], coordinates=()) -> "Estimate":
        def arr(name):
            return np.array([getattr(f, name) for f in frames])

        jm = None if not frames or frames[0].joint_moments is None else arr("joint_moments")
        pl = arr("placement") if frames and all(f.placement is not None for f in frames) else None
        context = frames[0].context if frames else None
        return cls(arr("time"), np.array([int(f.state) for f in frames], int), arr("force"), arr("cop"),
                   arr("free_moment"), arr("a"), arr("k"), arr("energy"), arr("residual"), arr("total_force"),
                   arr("total_moment"), arr("projected"), arr("shift"), jm, tuple(coordinates), pl, context)

    def __len__(self):
        return self.time.shape[0]

    @cached_property
    def flags(self) -> FrameFlags:
        """The plausibility flags of every frame (:func:`cfmest.method.flags.frame_flags`; docs/flags.md):
        ``flags.labels()[i]`` is frame ``i``'s entry of the ``flags`` column of ``_states.csv``,
        ``flags.masks[name]`` each flag's frames, ``flags.counts()`` how many. Computed on first access
        from the model and support thresholds of the estimator that made the estimate.

        Raises:
            InputError: An estimate not made by an :class:`Estimator` (no model to check it against).
        """
        if self.context is None:
            raise InputError("this Estimate was not made by an Estimator, so it has no model to flag it against: "
                             "use cfmest.method.flags.frame_flags(model, estimate, support_config)")
        model, support = self.context
        return frame_flags(model, self, support)

    def foot(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(force, cop, free_moment)`` of one foot (``"left"`` or ``"right"``), each (N, 3)."""
        if side not in FOOT_INDEX:
            raise InputError(f"Estimate.foot: side must be 'left' or 'right', got {side!r}")
        i = FOOT_INDEX[side]
        return self.force[:, i], self.cop[:, i], self.free_moment[:, i]

    # ------------------------------------------------------------------ tables, DataFrames, repr (cfmest.method.tables)
    def _model(self, what: str):
        if self.context is None:
            raise InputError(f"this Estimate was not made by an Estimator, so it has no model for {what}")
        return self.context[0]

    def _tidy(self, height_m):
        model = self._model("its body-weight table")
        norm = tables.Normalisation.of(model, height_m)
        return tables.tidy_columns(self, model, self.flags, norm), norm

    def to_pandas(self, height_m: float | None = None):
        """The tidy ground-reaction table as a pandas DataFrame: the rows and columns of ``_grf.csv``
        (docs/outputs.md; :func:`cfmest.method.tables.tidy_columns`), one row per frame and foot (each
        frame's left foot, then its right), forces in N and body weights, CoP in m (NaN while a foot
        carries no load), the free moment in N m and body weight × height, support state and flags.
        ``attrs["normalisation"]`` holds the scales (mass, gravity, height).

        Args:
            height_m: the height used for ``free_moment_BWh`` (default: measured on the model,
                :func:`cfmest.model.height.model_height`; NaN columns when it cannot be).

        Raises:
            MissingExtraError: pandas is not installed (``pip install "cfmest[pandas]"``).
        """
        from ..osim.frames import columns_to_pandas

        columns, norm = self._tidy(height_m)
        return columns_to_pandas(columns, "Estimate.to_pandas", {"normalisation": norm.to_dict()})

    def to_polars(self, height_m: float | None = None):
        """:meth:`to_pandas`'s table as a polars DataFrame (``pip install "cfmest[polars]"``)."""
        from ..osim.frames import columns_to_polars

        return columns_to_polars(self._tidy(height_m)[0], "Estimate.to_polars")

    def grf_table(self, name: str = "") -> Table:
        """The estimate as OpenSim ground reaction forces (the ``_cfm.mot`` columns,
        :func:`cfmest.method.tables.grf_motion`): what :func:`cfmest.write_mot` writes of an Estimate."""
        return tables.grf_motion(self, name)

    def moments_table(self, normalise: str | None = None, height_m: float | None = None) -> Table:
        """The joint moments with the estimated loads, with OpenSim's inverse-dynamics column names and
        order (the ``_id.sto`` table; what :func:`cfmest.write_sto` writes of an Estimate).

        Args:
            normalise: None (N m; N for a translational coordinate), ``"per_kg"`` (N m/kg) or
                ``"bwh"`` (% body weight × height: ``100 M / (m g h)``, OpenCap's ``BWht``; % BW for
                a translational coordinate) (:func:`cfmest.method.tables.normalise_forces`).
            height_m: the height for ``"bwh"`` (default: measured on the model).

        Raises:
            InputError: No joint moments (``EstimatorConfig(joint_moments=False)``), an unknown
                ``normalise``, or ``"bwh"`` on a model whose height cannot be measured.
        """
        model = self._model("its joint-moment names")
        if self.joint_moments is None:
            raise InputError("this Estimate has no joint moments (EstimatorConfig(joint_moments=False))")
        table = tables.generalized_force_table(model, self.time, self.joint_moments,
                                               "Inverse Dynamics Generalized Forces (cfmest estimated loads)")
        if normalise is None:
            return table
        return tables.normalise_forces(table, tables.Normalisation.of(model, height_m), normalise)

    def moments_to_pandas(self, normalise: str | None = None, height_m: float | None = None):
        """:meth:`moments_table` as a pandas DataFrame (``time`` then one column per coordinate)."""
        from ..osim.frames import table_to_pandas

        return table_to_pandas(self.moments_table(normalise, height_m))

    def headline(self) -> dict:
        """The headline figures of :meth:`__repr__` and the notebook view: ``frames``, ``time_s``
        (first, last), ``support`` (frames per state), ``peak_vertical_N`` and ``peak_vertical_BW``
        per foot (when the model is known), ``flagged_frames`` (None when it cannot be told)."""
        n = len(self)
        out: dict = {"frames": n, "time_s": (float(self.time[0]), float(self.time[-1])) if n else None}
        state = np.asarray(self.state, np.int64)
        counts = {s.label: int(np.count_nonzero(state == int(s))) for s in Support}
        out["support"] = {k: v for k, v in counts.items() if v}
        if self.context is not None and n:
            model = self.context[0]
            fz = self.force @ np.asarray(model.up, float)  # (N, 2)
            peak = np.nanmax(np.where(np.isfinite(fz), fz, -np.inf), axis=0)
            bw = tables.Normalisation.of(model, 1.0).body_weight_N
            out["peak_vertical_N"] = {s: float(peak[i]) for s, i in FOOT_INDEX.items()}
            out["peak_vertical_BW"] = {s: float(peak[i] / bw) for s, i in FOOT_INDEX.items()}
        try:
            out["flagged_frames"] = int(np.count_nonzero(self.flags.any())) if n else 0
        except InputError:
            out["flagged_frames"] = None
        return out

    def __repr__(self) -> str:
        h = self.headline()
        parts = [f"{h['frames']} frames"]
        if h["time_s"] is not None:
            parts.append(f"{h['time_s'][0]:.4g}-{h['time_s'][1]:.4g} s")
        if h["support"]:
            parts.append("support " + ", ".join(f"{k} {v}" for k, v in h["support"].items()))
        if "peak_vertical_N" in h:
            parts.append("peak vertical force " + ", ".join(
                f"{s} {h['peak_vertical_N'][s]:.0f} N ({h['peak_vertical_BW'][s]:.2f} BW)" for s in FOOT_INDEX))
        if h["flagged_frames"] is not None:
            parts.append(f"{h['flagged_frames']} flagged frames")
        return f"Estimate({'; '.join(parts)})"

    def _repr_html_(self) -> str:
        import html

        h = self.headline()
        rows = [("frames", str(h["frames"]))]
        if h["time_s"] is not None:
            rows.append(("time", f"{h['time_s'][0]:.4g} – {h['time_s'][1]:.4g} s"))
        rows += [(f"support: {k}", f"{v} frames") for k, v in h["support"].items()]
        if "peak_vertical_N" in h:
            rows += [(f"peak vertical force, {s}", f"{h['peak_vertical_N'][s]:.0f} N "
                      f"({h['peak_vertical_BW'][s]:.2f} BW)") for s in FOOT_INDEX]
        if h["flagged_frames"] is not None:
            rows.append(("flagged frames", str(h["flagged_frames"])))
        rows.append(("joint moments", "yes" if self.joint_moments is not None else "no"))
        body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                       for k, v in rows)
        return f"<table><caption><b>cfmest Estimate</b></caption>{body}</table>"


def _labels(word: str) -> tuple[str, ...]:
    """A ``flags`` column entry (``"a|b"``, ``""``) as a tuple of reasons."""
    return tuple(word.split("|")) if word else ()



def _as_float(x, name: str, where: str) -> np.ndarray:
    """``x`` as a float array, or an :class:`InputError` in our words (None, strings, ragged lists)."""
    if x is None:
        raise InputError(f"{where}: {name} is None; give an array of numbers")
    try:
        return np.asarray(x, float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {name} is not an array of numbers ({exc})") from None


class Estimator:
    """Ground contact forces and moments from kinematics (Li et al. 2023), on a :class:`Model`.

    Example:
        >>> est = Estimator(Model.from_osim("subject01.osim"))
        >>> frame = est.step(q, v, a)              # one frame, e.g. in a control loop
        >>> result = est.estimate(state)           # a whole motion (cfmest.MotionState)

    Attributes:
        model: the model (shared, read only: the estimator has its own Pinocchio ``Data``).
        config: the :class:`EstimatorConfig`.
        weights: ``{coordinate: weight}`` of the energy.
        settings: the kernel's constant inputs (:data:`cfmest.method.solve.Settings`; never written:
            the kernel gets a :class:`Stream`'s own copies of the contact state).
        default_stream: the :class:`Stream` of :meth:`step` and :meth:`step_coordinates`.
    """

    #: at most this many frames' Pinocchio results are buffered before each kernel call of
    #: :meth:`estimate` (two buffers; short motions go in ~8 blocks of at least 128 frames)
    block_frames = 1024

    def __init__(self, model: Model, config: EstimatorConfig | None = None):
        model.require_feet()
        check_model_mass(model)  # refused outside a body's mass, a warning outside a human's
        self.model = model
        self.config = config or EstimatorConfig()
        if not isinstance(self.config, EstimatorConfig):
            raise InputError(f"config must be an EstimatorConfig, got {type(self.config).__name__}")
        self._context = (model, self.config.support)  # what the estimates' flags are checked against
        weights = check_weights(self.config.weights) if self.config.weights else default_weights(model.coordinates)
        self.weights = dict(weights)
        self._data = model.model.createData()  # its own: estimators on one model run in parallel threads
        # views into it, fetched once: placements, spatial forces, the world joint Jacobians
        self._oMi, self._forces, self._J = self._data.oMi, self._data.f, self._data.J
        self._lock = threading.RLock()  # one estimator shared by threads: one call at a time
        self._feet = [model.feet["left"], model.feet["right"]]
        self._joint_ids = tuple(foot.joint_id for foot in self._feet)
        pm = model.model
        self._roots = [j for j in range(1, pm.njoints) if pm.parents[j] == 0]
        # a free-flyer root transmits its whole spatial force as its generalised force (S = identity):
        # data.f[root] is tau0[idx_v:idx_v + 6] bit for bit, copied from there (one wrapper call fewer)
        root = pm.joints[self._roots[0]]
        self._free_root = (root.idx_v if len(self._roots) == 1 and root.shortname() == "JointModelFreeFlyer"
                           else None)
        # the velocity columns of the joints that support each foot joint (solve.pinocchio_inputs)
        self._foot_columns = np.zeros((2, model.nv), np.bool_)
        for s, jid in enumerate(self._joint_ids):
            for k in pm.supports[jid]:
                if k > 0:
                    self._foot_columns[s, pm.joints[k].idx_v:pm.joints[k].idx_v + pm.joints[k].nv] = True
        self._setup_coordinates()
        self._bounds = PlausibleBounds.of(model)  # degrees where radians are expected (cfmest.model.units)
        self.settings = self._settings(weights)
        self._nc = len(model.output_coordinates) if model.cmap is not None else model.nv  # free flyer: forces on v
        # 0 · x sums to NaN exactly when an entry of x is inf or NaN (step's finiteness test, one BLAS call each)
        self._zeros_q, self._zeros_v = np.zeros(model.nq), np.zeros(model.nv)
        self._zeros_c = np.zeros(len(model.coordinates))
        self._one = _Buffers(self, 1)
        self._stream = Stream(self)  # the default stream of Estimator.step (a controller may own others)

    # ------------------------------------------------------------------ set-up
    def _settings(self, weights: Mapping[str, float]) -> Settings:
        """The kernel's constant inputs: feet, ground, thresholds, energy selection, grids."""
        cfg, m = self.config, self.model
        names = list(weights)
        for n in names:
            if n not in m.output_coordinates:
                raise ModelError(f"energy coordinate {n!r} is not a coordinate of the model "
                                 f"(coordinates: {', '.join(m.output_coordinates)})", m.source)
        rows, cols, joints = [], [], []
        for r, n in enumerate(names):
            if m.cmap is not None:
                for j in m.cmap.own_joints_of(n):
                    rows.append(r)
                    cols.append(m.model.joints[j + 1].idx_v)
                    joints.append(j)
            else:
                rows.append(r)
                cols.append(m.velocity_index(n))
                joints.append(-1)
        local, n_local = foot_points(m)  # heel, toe and sole points of each foot in its joint's frame
        K = local.shape[1]
        up = np.asarray(m.up, float)
        e1, e2 = ground_basis(up)
        weight = m.total_mass * float(np.linalg.norm(m.model.gravity.linear))
        source = np.asarray(m.cmap.own_source, np.int64) if m.cmap is not None else np.zeros(0, np.int64)

        def t3(x):
            return tuple(float(v) for v in x)

        return Settings(local=local, n_local=n_local, up=t3(up),
                        h=float(m.ground_height), e1=t3(e1), e2=t3(e2),
                        flight=float(max(cfg.support.flight_force, cfg.support.flight_fraction * weight)),
                        max_height=float(cfg.support.max_contact_height),
                        max_speed=float(cfg.support.max_relative_speed), shrink=float(cfg.shrink),
                        rounds=int(cfg.refine_rounds if cfg.refine else 0), project=cfg.infeasible == "project",
                        joint_moments=bool(cfg.joint_moments), weights=np.array([weights[n] for n in names], float),
                        G_rows=np.array(rows, np.int64), G_cols=np.array(cols, np.int64),
                        G_joints=np.array(joints, np.int64), source=source,
                        unit_grid=np.linspace(0.0, 1.0, cfg.grid_points),
                        unit_refine=np.linspace(-1.0, 1.0, cfg.refine_points),
                        **self._setup_contact(K))

    def _setup_coordinates(self):
        """Where each coordinate is read from ``q`` (:meth:`coordinates_from_q`): a joint of its own
        whose function is linear and invertible, ``q_j = s c_k + b`` (an identity first; a left hip's
        mirrored axis has ``s = −1``), so that ``c_k = (q_j − b)/s``."""
        m = self.model
        self._from_q = None
        self._unreadable: list[str] = []
        if m.cmap is None:
            return
        cm = m.cmap
        best: dict[int, tuple[int, int, float, float]] = {}  # k -> (rank, joint, slope, intercept)
        for j, (k, fn) in enumerate(zip(cm.source, cm.functions)):
            if cm.via[j] >= 0 or not isinstance(fn, Linear) or fn.slope == 0:
                continue
            rank = 0 if fn.is_identity else 1
            if int(k) not in best or rank < best[int(k)][0]:
                best[int(k)] = (rank, j, float(fn.slope), float(fn.intercept))
        self._unreadable = [cm.coordinates[k] for k in range(cm.nc) if k not in best]
        if not self._unreadable:
            rows = [best[k] for k in range(cm.nc)]
            self._from_q = (np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                            np.array([r[3] for r in rows]), all(r[0] == 0 for r in rows))

    @property
    def energy_coordinates(self) -> tuple[str, ...]:
        """The coordinates of the energy, in the order of :attr:`settings` ``.weights``."""
        return tuple(self.weights)

    @property
    def ground_axes(self) -> np.ndarray:
        """(2, 3) the ground plane's axes ``e1, e2`` (:func:`~cfmest.method.support.ground_basis`)."""
        return np.array([self.settings.e1, self.settings.e2])

    def coordinates_from_q(self, q) -> np.ndarray:
        """The model's coordinates ``c`` from Pinocchio ``q`` (..., nq), where every coordinate has a joint of
        its own with an invertible linear function (:meth:`_setup_coordinates`); else a :class:`ModelError`
        naming those that do not (pass ``c`` then)."""
        if self._from_q is None:
            raise ModelError(f"coordinates {', '.join(self._unreadable)} cannot be read from q (no joint of "
                             "their own with an invertible linear function): pass c", self.model.source or None)
        joints, slope, icpt, identity = self._from_q
        x = np.asarray(q)[..., joints]
        return x if identity else (x - icpt) / slope

    def selection(self, slopes: np.ndarray) -> np.ndarray:
        """``G`` (n, nsel, nv): the energy's rows of ``Φ'ᵀ`` for frames with coordinate-map slopes
        ``slopes`` (n, nq) (:attr:`FrameInputs.slopes`; ones for a free-flyer model)."""
        s = self.settings
        G = np.zeros((len(slopes), len(s.weights), self.model.nv))
        G[:, s.G_rows, s.G_cols] = 1.0 if self.model.cmap is None else slopes[:, s.G_joints]
        return G

    # ------------------------------------------------------------------ the Pinocchio calls
    def _dynamics(self, q, v, a, b: "_Buffers", j: int, placements: bool = True):
        """The Pinocchio calls of one frame into row ``j`` of ``b``'s Pinocchio results: one RNEA (the
        root joints' spatial forces, eq. 1) and one pass of the joint Jacobians (with the placements of
        the roots and, unless ``placements`` is False because they are known, of the feet).
        :func:`cfmest.method.solve.pinocchio_inputs` turns them into the kernel's inputs."""
        model, data, oMi, forces, roots = self.model.model, self._data, self._oMi, self._forces, self._roots
        b.tau0[j] = pin.rnea(model, data, q, v, a)
        if self._free_root is not None:  # a free flyer: its force is its generalised force
            k = self._free_root
            b.root_force[j, 0] = b.tau0[j, k:k + 6]
        elif len(roots) == 1:  # one tree (the usual case), without a loop
            b.root_force[j, 0] = forces[roots[0]].vector
        else:
            for k, r in enumerate(roots):
                b.root_force[j, k] = forces[r].vector
        pin.computeJointJacobians(model, data, q)  # RNEA leaves data.oMi alone
        b.joint_jacobians[j] = self._J
        if len(roots) == 1:
            b.root_placement[j, 0] = oMi[roots[0]].np
        else:
            for k, r in enumerate(roots):
                b.root_placement[j, k] = oMi[r].np
        if placements:
            left, right = self._joint_ids
            b.placement[j, 0] = oMi[left].np
            b.placement[j, 1] = oMi[right].np

    def _inputs(self, b: "_Buffers", n: int) -> FrameInputs:
        """The kernel's inputs of the first ``n`` rows of ``b``: its total wrench and foot Jacobians
        from its Pinocchio results (:meth:`_dynamics`; :func:`cfmest.method.solve.pinocchio_inputs`),
        the rest as set."""
        x = b.inputs if n == len(b.wrench) else FrameInputs(*(arr[:n] for arr in b.inputs))
        solve.pinocchio_inputs(b.root_force[:n], b.root_placement[:n], b.joint_jacobians[:n], x.placement,
                                self._foot_columns, x.wrench, x.jacobian)
        return x

    def frame_inputs(self, q, v, a, c=None) -> FrameInputs:
        """The kernel's per-frame inputs of frames ``q, v, a`` (n, nq/nv) (and coordinates ``c``
        (n, nc) when not recoverable from ``q``): the Pinocchio calls of every frame."""
        m = self.model
        Q, V, A = (np.atleast_2d(np.asarray(x, float)) for x in (q, v, a))
        b = _Buffers(self, len(Q))
        with self._lock:
            for j in range(len(Q)):
                self._dynamics(Q[j], V[j], A[j], b, j)
        b.velocity[:] = V
        if m.cmap is not None:
            C = self.coordinates_from_q(Q) if c is None else np.atleast_2d(np.asarray(c, float))
            b.slopes[:] = m.cmap.own_derivatives(C)
        return self._inputs(b, len(Q))

    # ------------------------------------------------------------------ the kernel
    def solve(self, inputs: FrameInputs, stream: "Stream | None" = None) -> Outputs:
        """The kernel (:func:`cfmest.method.solve.solve_frames`) on per-frame inputs: fresh
        :data:`~cfmest.method.solve.Outputs` arrays, one row per frame. Mode "contact": on ``stream``'s
        state (updated as :meth:`Stream.step` would), default a fresh stream's (nothing kept)."""
        out = _outputs(len(inputs.wrench), self._nc, self.config.joint_moments)
        solve.solve_frames(inputs, (stream if stream is not None else Stream(self)).settings, out)
        return out

    _compile_seconds: float | None = None  # per process: the kernel is compiled or loaded once

    def warm_up(self) -> float:
        """Compile the kernel, or load it from the disk cache, now rather than on the first frame;
        returns the seconds that took in this process (0 once done)."""
        if Estimator._compile_seconds is not None:
            return 0.0
        t0 = _time.perf_counter()
        b = _Buffers(self, 1)
        x = FrameInputs(*(np.zeros_like(arr) for arr in b.inputs))
        # the same compiled signature without mode "contact" (its rest heights and shares are not touched)
        solve.solve_frames(x, Stream(self).settings._replace(contact_options=np.zeros(10)), b.out)
        Estimator._compile_seconds = _time.perf_counter() - t0
        return Estimator._compile_seconds

    # ------------------------------------------------------------------ the two entry points
    def step(self, q, v, a, c=None, time: float = float("nan")) -> FrameEstimate:
        """Estimate one frame from Pinocchio ``q, v, a`` (and coordinates ``c`` when the model's
        coordinate map is not recoverable from ``q``, :meth:`coordinates_from_q`), on the estimator's
        default :class:`Stream` (mode "contact": the rest heights and the previous frame's share carried
        from call to call; :meth:`stream` makes a stream of one's own)."""
        return self._step_q(self._stream, q, v, a, c, time)

    def _step_q(self, stream: "Stream", q, v, a, c, time) -> FrameEstimate:
        m = self.model
        q, v, a = self._arrays(q, v, a)
        if math.isnan(q.dot(self._zeros_q) + v.dot(self._zeros_v) + a.dot(self._zeros_v)):  # NaN or inf: flagged, not raised
            return self._invalid(time)
        self._bounds.check_q(q, "Estimator.step")
        slopes = None
        if m.cmap is not None:
            slopes = m.cmap.own_derivatives(self.coordinates_from_q(q) if c is None else np.asarray(c, float))
        return self._step(stream, q, v, a, slopes, time)

    def step_coordinates(self, c, cd, cdd, time: float = float("nan")) -> FrameEstimate:
        """:meth:`step` from the model's own (OpenSim) coordinates, in :attr:`Model.coordinates` order,
        SI units (rad, m): ``c``, their velocities ``cd`` and accelerations ``cdd`` (each ``(nc,)``).
        Pinocchio's ``q`` is ``model.state(c, cd, cdd)[0]``: one entry per joint of the converted
        model, which is not one per coordinate (a coupled knee has several); the map and its slopes
        come from one pass over its functions (:meth:`CoordinateMap.map_one_with_slopes`)."""
        return self._step_c(self._stream, c, cd, cdd, time)

    def _step_c(self, stream: "Stream", c, cd, cdd, time) -> FrameEstimate:
        m = self.model
        nc = len(m.coordinates)
        arrs = []
        for name, x in (("c", c), ("cd", cd), ("cdd", cdd)):
            arr = x if type(x) is np.ndarray and x.dtype == np.float64 else _as_float(x, name, "Estimator.step_coordinates")
            if arr.shape != (nc,):
                raise InputError(f"Estimator.step_coordinates: {name} has shape {arr.shape}, expected ({nc},): one value "
                                 f"per coordinate of the model, in this order: {', '.join(m.coordinates)}")
            arrs.append(arr)
        if m.cmap is None:
            return self._step_q(stream, arrs[0], arrs[1], arrs[2], None, time)
        c, cd, cdd = arrs
        if math.isnan(c.dot(self._zeros_c) + cd.dot(self._zeros_c) + cdd.dot(self._zeros_c)):
            return self._invalid(time)
        self._bounds.check_c(c, "Estimator.step_coordinates")
        q, v, a, slopes = m.cmap.map_one_with_slopes(c, cd, cdd)
        return self._step(stream, q, v, a, slopes, time)

    def _step(self, stream: "Stream", q, v, a, slopes, time) -> FrameEstimate:
        """One checked frame on ``stream``: the Pinocchio calls, the kernel's inputs (``slopes``: the
        coordinate map's own derivatives, None for a free-flyer model) and the kernel, which reads and
        updates the stream's state (mode "contact") and nothing else."""
        if stream.estimator is not self:
            raise InputError("this Stream belongs to another Estimator: make one with this estimator's stream()")
        with self._lock:
            b = self._one
            self._dynamics(q, v, a, b, 0)
            b.velocity[0] = v
            x = self._inputs(b, 1)
            if slopes is not None:
                b.slopes[0] = slopes
            if stream.options[4] != 0.0:  # mode "contact": streaming continuity (cfmest.method.phases)
                b.continuity[0] = causal_gain(time - stream.last_time, self.config.continuity.time_constant)
                stream.last_time = time
            o = _outputs(1, self._nc, self.config.joint_moments)  # fresh arrays: the result owns them
            solve.solve_frames(x, stream.settings, o)
            placement = b.placement[0].copy()
        return FrameEstimate._of(float(time), _SUPPORT[int(o.state[0])], o.force[0], o.cop[0], o.free_moment[0],
                                 float(o.a[0]), float(o.k[0]), float(o.energy[0]), o.residual[0], o.total_force[0],
                                 o.total_moment[0], bool(o.projected[0]), o.shift[0],
                                 o.joint_moments[0] if self.config.joint_moments else None, placement,
                                 self._context)

    def _arrays(self, q, v, a):
        """``q, v, a`` as float arrays of the model's sizes, or an :class:`InputError` that says what q is."""
        m = self.model
        want = (m.nq, m.nv, m.nv)
        if all(type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,) for x, n in zip((q, v, a), want)):
            return q, v, a  # the common case, checked without conversions (a controller's tick)
        out = [_as_float(x, name, "Estimator.step") for name, x in (("q", q), ("v", v), ("a", a))]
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

    def estimate(self, state, progress: Callable[[int, int], None] | None = None, *, rest_from=None) -> Estimate:
        """Estimate every frame of a motion (a :class:`~cfmest.motion.motion.MotionState` or anything
        with ``time, q, v, a`` and optionally ``c``): frame for frame what :meth:`step` returns.

        Frames go in blocks of :attr:`block_frames`: the Pinocchio calls of a block run frame by
        frame, then the kernel runs once over the block, in a worker thread (it releases the GIL)
        while the next block's Pinocchio calls run, in two alternating buffers.

        Args:
            progress: called as ``progress(done, total)`` (frames) after each block.
            rest_from: mode "contact": frames ``q`` (N, nq) to take the feet's rest heights from
                (:meth:`Stream.prime`) instead of the motion's own, e.g. the whole trial of a part.

        A batch call: it starts from a fresh stream's state (or ``rest_from``'s rest heights) and
        neither reads nor changes the estimator's streams (:meth:`step`'s), nor :attr:`settings`.
        """
        m = self.model
        c_all = getattr(state, "c", None)
        try:
            Q, V, A = (_as_float(getattr(state, n), n, "Estimator.estimate") for n in ("q", "v", "a"))
            time = _as_float(state.time, "time", "Estimator.estimate")
        except AttributeError as exc:
            raise InputError(f"Estimator.estimate needs a state with time, q, v, a (a cfmest.MotionState): "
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
        check_sampling(time, "Estimator.estimate")  # seconds, not milliseconds (cfmest.model.units)
        with np.errstate(invalid="ignore"):  # NaN frames are invalid, not refused
            bad = np.flatnonzero(((Q < self._bounds.q_lo) | (Q > self._bounds.q_hi)).any(axis=1))
        if len(bad):
            self._bounds.check_q(Q[bad[0]], f"Estimator.estimate, frame {bad[0]}")
        if self.config.mode == "contact":  # cfmest.method.contact, cfmest.method.phases
            with self._lock:
                return self._estimate_contact(state, time, Q, V, A, c_all, progress, rest_from)
        return self._estimate(time, Q, V, A, c_all, progress=progress, settings=Stream(self).settings)

    def _estimate(self, time, Q, V, A, c_all, continuity=None, progress=None, placement=None,
                  keep_double=False, settings=None):
        """:meth:`estimate` of checked arrays in one pass.

        Args:
            settings: the kernel's settings with this call's own contact state (a :class:`Stream`'s).
            continuity: the kernel's per-frame continuity input (mode "contact"), (n,).
            placement: (n, 2, 4, 4) the feet's placements when already known (mode "contact" took
                its rest heights from them): not fetched again.
            keep_double: also return the kernel inputs of the double-support frames, as
                ``(estimate, (frames, inputs))`` (mode "contact", continuity "phase" runs them again).
        """
        m = self.model
        n = len(time)
        out = self._invalid_estimate(time)
        valid = np.flatnonzero(np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(A).all(axis=1))
        C = None
        if m.cmap is not None:
            C = self.coordinates_from_q(Q) if c_all is None else np.asarray(c_all, float)
        # at most block_frames a block, and at least ~8 blocks on a short motion (the kernel starts early)
        size = max(1, min(self.block_frames, max(128, -(-len(valid) // 8)), len(valid)))
        blocks = [valid[s:s + size] for s in range(0, len(valid), size)]
        buffers = [_Buffers(self, size) for _ in range(min(len(blocks), 2))]
        done = [n - len(valid)]
        kept: list[tuple[np.ndarray, FrameInputs]] = []
        fetch = placement is None

        jm = out.joint_moments if out.joint_moments is not None else np.empty((n, 0))
        rows = Outputs(*(jm if name == "joint_moments" else getattr(out, name) for name in Outputs._fields))

        def collect(job):  # wait for a block's kernel, then copy its rows out (unless written in place)
            future, idx, b, direct = job
            future.result()
            k = len(idx)
            if direct:
                out.placement[idx[0]:idx[-1] + 1] = b.placement[:k]
            else:
                for name in Outputs._fields:
                    dst = getattr(out, name)
                    if dst is not None:
                        dst[idx] = getattr(b.out, name)[:k]
                out.placement[idx] = b.placement[:k]
            if keep_double:
                sel = np.flatnonzero(out.state[idx] == int(Support.DOUBLE))
                if len(sel):
                    kept.append((idx[sel], FrameInputs(*(arr[sel] for arr in b.inputs))))
            done[0] += k
            if progress is not None:
                progress(done[0], n)

        with self._lock, ThreadPoolExecutor(max_workers=1) as worker:
            jobs = []
            for k, idx in enumerate(blocks):
                b = buffers[k % 2]
                if len(jobs) == 2:  # this buffer's previous block must be done
                    collect(jobs.pop(0))
                for j, i in enumerate(idx.tolist()):
                    self._dynamics(Q[i], V[i], A[i], b, j, fetch)
                direct = idx[-1] - idx[0] == len(idx) - 1  # consecutive frames: slices, and the kernel writes their rows
                rows_of = slice(idx[0], idx[-1] + 1) if direct else idx
                if not fetch:
                    b.placement[:len(idx)] = placement[rows_of]
                b.velocity[:len(idx)] = V[rows_of]
                b.continuity[:len(idx)] = np.nan if continuity is None else continuity[rows_of]
                if C is not None:
                    b.slopes[:len(idx)] = m.cmap.own_derivatives(C[rows_of])
                target = Outputs(*(x[idx[0]:idx[-1] + 1] for x in rows)) if direct else None
                jobs.append((worker.submit(self._run, b, len(idx), settings, target), idx, b, direct))
            for job in jobs:
                collect(job)
        if not keep_double:
            return out
        frames = np.concatenate([f for f, _ in kept]) if kept else np.zeros(0, np.int64)
        inputs = FrameInputs(*(np.concatenate([x[i] for _, x in kept]) for i in range(len(FrameInputs._fields)))) \
            if kept else None
        return out, (frames, inputs)

    # ------------------------------------------------------------------ mode "contact" (cfmest.method.contact, .phases)
    def _setup_contact(self, K: int) -> dict:
        """The kernel's contact inputs as constants: rest heights at +inf (a fresh stream's, lowered frame by
        frame until primed), ``(on, update, clearance, min_length, continuity kind)`` and no previous share.
        They are templates: the kernel only ever receives a :class:`Stream`'s own copies (or a batch call's),
        so :attr:`settings` stays constant."""
        cc, kind = self.config.contact, self.config.continuity.kind
        on = self.config.mode == "contact"
        options = np.array([on, 1.0, cc.clearance, cc.min_length,
                            {"none": 0.0, "causal": 1.0, "phase": 1.0}[kind] if on else 0.0, cc.height_tolerance,
                            cc.cop_margin, 0.0, 0.0, cc.touch_speed], float)
        return {"contact_rest": np.full((2, K), np.inf), "contact_options": options,
                "contact_state": np.full(2, np.nan)}

    def _estimate_contact(self, state, time, Q, V, A, c_all, progress, rest_from=None) -> Estimate:
        """Mode "contact" over a motion, on a stream of its own (fresh: nothing of the estimator's streams is
        read or changed): the feet's placements of every frame first (forward kinematics) and the rest heights
        from them (``contact.rest = "motion"``; from ``rest_from``'s frames when given), then the one batched
        path (:meth:`_estimate`): continuity "none"/"causal" one pass, frame for frame what :meth:`step`
        returns on a stream primed alike; "phase": the per-frame shares, then the double-support frames'
        shares moved to their whole-phase targets (:func:`cfmest.method.phases.phase_targets`,
        :func:`cfmest.method.solve.phase_continuity`)."""
        run = Stream(self)
        valid = np.flatnonzero(np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(A).all(axis=1))
        placement = None
        if rest_from is not None:
            run.prime(rest_from)
        elif self.config.contact.rest == "motion":
            placement = foot_placements(self.model, Q)
            heights = point_heights(self.model, placement[valid])
            run.rest[:] = rest_heights(self.model, heights=heights, tolerance=self.config.contact.height_tolerance)
            run.options[1] = 0.0
            flat = flat_stance(self.model, None, run.rest, self.config.contact.clearance, heights=heights)
            run.options[7:9] = ~flat  # a foot never flat: its contact region is its whole sole
        est = self._estimate_contact_pass(run, time, Q, V, A, c_all, progress, placement, valid)
        return self._with_fallback_notes(est, run)

    def _estimate_contact_pass(self, run, time, Q, V, A, c_all, progress, placement, valid) -> Estimate:
        """:meth:`_estimate_contact` after the rest heights: the kernel's passes of the continuity kind."""
        cont = self.config.continuity
        n = len(time)
        if cont.kind == "none":
            return self._estimate(time, Q, V, A, c_all, None, progress, placement, settings=run.settings)
        if cont.kind == "causal":
            gains = np.full(n, np.nan)
            gains[valid] = [causal_gain(dt, cont.time_constant) for dt in np.diff(time[valid], prepend=np.nan)]
            return self._estimate(time, Q, V, A, c_all, gains, progress, placement, settings=run.settings)
        run.options[4] = 0.0  # the per-frame shares first
        first, (frames, x) = self._estimate(time, Q, V, A, c_all, None, progress, placement, keep_double=True,
                                            settings=run.settings)
        fu = first.total_force @ self.model.up
        with np.errstate(divide="ignore", invalid="ignore"):
            share = (first.force[:, 0] @ self.model.up) / fu
        # only frames with a target change (double support); the others are the first pass's
        # (phase_targets sets them on double-support frames only, whose inputs were kept)
        targets = phase_targets(time, first.state, share, cont.time_constant)
        sel = np.flatnonzero(np.isfinite(targets[frames]))
        if not len(sel):
            return first
        rows = frames[sel]
        x = FrameInputs(*(arr[sel] for arr in x))._replace(continuity=targets[rows])
        jm = first.joint_moments if first.joint_moments is not None else np.empty((n, 0))
        o = Outputs(*((jm if name == "joint_moments" else getattr(first, name))[rows] for name in Outputs._fields))
        run.options[4] = 2.0  # kind "phase": each frame's target share
        run.share[:] = np.nan
        solve.phase_continuity(x, run.settings, o)
        for name in Outputs._fields:
            dst = getattr(first, name)
            if dst is not None:
                dst[rows] = getattr(o, name)
        return first

    def _with_fallback_notes(self, est: Estimate, run: "Stream") -> Estimate:
        """The estimate with the parts of mode "contact" that could not apply named (:class:`MethodNote`), and
        one warning: a foot never flat on the ground in the motion (:func:`cfmest.method.contact.flat_stance`)
        has no rest heights of its sole on the ground, so its contact region is its whole sole (the paper's
        segment) on the double-support frames, the only frames where the region is used."""
        whole = [side for side, k in (("left", 7), ("right", 8)) if run.options[k] != 0.0]
        if not whole:
            return est
        frames = np.flatnonzero(est.state == int(Support.DOUBLE))
        notes = tuple(MethodNote("contact_region", side, "never flat on the ground in the motion (heel and toe within "
                                 f"{1000 * self.config.contact.clearance:g} mm of their lowest together): its contact "
                                 "region is its whole sole, the paper's segment", tuple(frames.tolist()))
                      for side in whole)
        if len(frames):
            warnings.warn(f"mode 'contact': the {' and '.join(whole)} foot is never flat on the ground in this motion, "
                          f"so its contact region is its whole sole (the paper's segment) on the {len(frames)} "
                          "double-support frames (the summary's method_fallbacks names them; the motion needs one flat "
                          "stance of each foot for its contact regions)", stacklevel=4)
        return replace(est, method_notes=est.method_notes + notes)

    # ------------------------------------------------------------------ streams
    def stream(self) -> "Stream":
        """A fresh :class:`Stream` of this estimator: the state a controller's frame-by-frame calls carry
        (mode "contact"), owned by the caller (reset, copied, primed as it likes)."""
        return Stream(self)

    @property
    def default_stream(self) -> "Stream":
        """The stream :meth:`step` and :meth:`step_coordinates` run on."""
        return self._stream

    def reset(self) -> None:
        """Reset the default stream (:meth:`Stream.reset`)."""
        self._stream.reset()

    def prime(self, q) -> None:
        """Prime the default stream (:meth:`Stream.prime`): mode "contact", the feet's rest heights fixed to
        their lowest over the frames ``q`` (N, nq). Until then :meth:`step` uses the lowest height seen so
        far (causal). :meth:`estimate` does not read it (its ``rest_from`` does the same for a batch)."""
        self._stream.prime(q)

    def _run(self, b: "_Buffers", n: int, settings: Settings, target: Outputs | None = None):
        """The kernel's inputs of the first ``n`` rows of ``b`` from their Pinocchio results
        (:func:`cfmest.method.solve.pinocchio_inputs`), then the kernel on them, into ``target``
        (default: ``b``'s outputs). Both are compiled and release the GIL (:meth:`_estimate`'s worker)."""
        solve.solve_frames(self._inputs(b, n), settings,
                            Outputs(*(arr[:n] for arr in b.out)) if target is None else target)

    def _invalid_estimate(self, time) -> "Estimate":
        n = len(time)
        return Estimate(np.array(time, float), np.full(n, int(Support.INVALID)), np.zeros((n, 2, 3)),
                        np.full((n, 2, 3), np.nan), np.zeros((n, 2, 3)), np.full(n, np.nan), np.full(n, np.nan),
                        np.full(n, np.nan), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, bool),
                        np.zeros((n, 3)), np.zeros((n, self._nc)) if self.config.joint_moments else None,
                        tuple(self.model.output_coordinates), np.full((n, 2, 4, 4), np.nan), self._context)

    def _invalid(self, time) -> FrameEstimate:
        z = np.zeros((2, 3))
        return FrameEstimate(float(time), Support.INVALID, z, np.full((2, 3), np.nan), z.copy(), np.nan, np.nan, np.nan,
                             np.zeros(3), np.zeros(3), np.zeros(3), False, np.zeros(3),
                             np.zeros(self._nc) if self.config.joint_moments else None, np.full((2, 4, 4), np.nan),
                             self._context)

    # ------------------------------------------------------------------ analysis
    def energy_profile(self, q, v, a, c=None):
        """``E*(a)`` for one frame treated as double support (Figure 7c), on the candidates the
        kernel's search starts from (:func:`cfmest.method.solve.energy_profile`), on the whole soles (the
        paper's); :meth:`energy_profiles` gives a motion's frames as :meth:`estimate` searched them.

        Returns:
            ``(a, E)`` sorted by ``a``, ``E = inf`` where infeasible; ``(None, None)`` if no candidate is feasible.
        """
        return self._energy_profile(q, v, a, c, self.settings._replace(contact_options=self._paper_options()))

    def _paper_options(self) -> np.ndarray:
        o = self.settings.contact_options.copy()
        o[0] = 0.0
        return o

    def energy_profiles(self, state, frames) -> list:
        """``E*(a)`` of frames of a motion as :meth:`estimate` searched them: ``[(a, E)]`` per frame of
        ``frames`` (indices into ``state``), ``a`` from the left heel (``Estimate.a``), sorted, ``E = inf``
        where infeasible, ``(None, None)`` where no candidate is. Mode "contact": on each foot's sole part in
        contact with the rest heights :meth:`estimate` takes (``contact.rest``: "motion", the whole motion's
        lowest; "running", the lowest up to the frame); the paper's whole soles where it falls back to them (a
        foot never flat). So each frame's ``(Estimate.a, Estimate.energy)`` lies on its curve (up to the
        refinement between grid points)."""
        Q = np.asarray(state.q, float)
        V, A = np.asarray(state.v, float), np.asarray(state.a, float)
        C = getattr(state, "c", None)
        valid = np.flatnonzero(np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(A).all(axis=1))
        paper = self.settings._replace(contact_options=self._paper_options())
        contact = self.config.mode == "contact"
        running = self.config.contact.rest == "running"
        if contact:
            heights = point_heights(self.model, foot_placements(self.model, Q)[valid])
            rest = rest_heights(self.model, heights=heights)
            if not running and not flat_stance(self.model, None, rest, self.config.contact.clearance,
                                               heights=heights).all():
                contact = False  # estimate() falls back to the paper's method
        out = []
        for i in np.asarray(frames, int).tolist():
            cfg = paper
            if contact:
                if running:
                    rest = rest_heights(self.model, heights=heights[: int(np.searchsorted(valid, i, "right"))])
                options = self.settings.contact_options.copy()
                options[1] = 0.0  # the rest heights as given
                cfg = self.settings._replace(contact_rest=np.array(rest, float), contact_options=options)
            out.append(self._energy_profile(Q[i], V[i], A[i], None if C is None else C[i], cfg))
        return out

    def _energy_profile(self, q, v, a, c, settings):
        q, v, a = (np.asarray(x, float) for x in (q, v, a))
        x = self.frame_inputs(q[None], v[None], a[None], None if c is None else np.asarray(c, float)[None])
        n = len(self.settings.unit_grid) + 2
        grid, E = np.empty(n), np.empty(n)
        if not solve.energy_profile(x, settings, grid, E):
            return None, None
        keep = np.isfinite(grid)
        grid, E = grid[keep], E[keep]
        order = np.argsort(grid, kind="stable")
        return grid[order], E[order]


class Stream:
    """The streaming state of an :class:`Estimator`: what its frame-by-frame calls carry from one frame to
    the next, held apart from the estimator (whose :attr:`~Estimator.settings` are constant) so that a
    controller owns it: makes it (:meth:`Estimator.stream`), resets, copies and primes it.

    Mode "contact" (docs/method.md §8–9) carries the feet's rest heights (``rest``, (2, 2 + K) m: the lowest
    height each heel, toe and sole point has had, lowered frame by frame until :meth:`prime` fixes them),
    the previous frame's shares (``share``, (2,): the left foot's share and the double-support share, NaN
    after a frame without) and the previous frame's time (``last_time``, s, for the causal continuity's
    gain); ``options`` is ``(on, update rest, clearance, min_length, continuity kind)``. Mode "paper" carries
    nothing: every frame is independent. A stream runs on its estimator only; two streams of one
    estimator are independent (their calls take the estimator's lock, one at a time).

    Example:
        >>> s = est.stream()
        >>> for q, v, a, t in samples:
        ...     frame = s.step(q, v, a, time=t)
        >>> checkpoint = s.copy()     # e.g. before a trial; s.reset() to start again
    """

    def __init__(self, estimator: Estimator):
        self.estimator = estimator
        self.reset()

    def reset(self) -> None:
        """Back to a fresh stream's state: rest heights unknown (+inf), no previous share or time."""
        base = self.estimator.settings
        self.rest = base.contact_rest.copy()
        self.options = base.contact_options.copy()
        self.share = base.contact_state.copy()
        self.last_time = math.nan
        self.primed = False
        self._bind()

    def _bind(self) -> None:
        # the kernel's settings with this stream's arrays (its contact state is read and written in place)
        self.settings = self.estimator.settings._replace(contact_rest=self.rest, contact_options=self.options,
                                                         contact_state=self.share)

    def copy(self) -> "Stream":
        """An independent stream in this stream's state (the same estimator)."""
        new = object.__new__(Stream)
        new.estimator = self.estimator
        new.rest, new.options, new.share = self.rest.copy(), self.options.copy(), self.share.copy()
        new.last_time, new.primed = self.last_time, self.primed
        new._bind()
        return new

    def prime(self, q) -> None:
        """Mode "contact": fix the feet's rest heights to their lowest over the frames ``q`` (N, nq)
        (:func:`cfmest.method.contact.rest_heights`; offline). Until then :meth:`step` uses the lowest
        height seen so far (causal)."""
        with self.estimator._lock:
            self.rest[:] = rest_heights(self.estimator.model, np.atleast_2d(np.asarray(q, float)),
                                         tolerance=self.estimator.config.contact.height_tolerance)
            self.options[1] = 0.0
            self.primed = True

    def step(self, q, v, a, c=None, time: float = float("nan")) -> FrameEstimate:
        """:meth:`Estimator.step` on this stream."""
        return self.estimator._step_q(self, q, v, a, c, time)

    def step_coordinates(self, c, cd, cdd, time: float = float("nan")) -> FrameEstimate:
        """:meth:`Estimator.step_coordinates` on this stream."""
        return self.estimator._step_c(self, c, cd, cdd, time)

    def __repr__(self):
        state = "primed" if self.primed else "running" if np.isfinite(self.rest).any() else "fresh"
        return f"Stream({self.estimator.config.mode}, {state}, last_time={self.last_time:g})"


def _outputs(n: int, nc: int, joint_moments: bool) -> Outputs:
    """Output arrays of the kernel for ``n`` frames (the fields of :class:`Estimate`)."""
    return Outputs(state=np.empty(n, np.int64), force=np.empty((n, 2, 3)), cop=np.empty((n, 2, 3)),
                   free_moment=np.empty((n, 2, 3)), a=np.empty(n), k=np.empty(n), energy=np.empty(n),
                   projected=np.empty(n, np.bool_), shift=np.empty((n, 3)), residual=np.empty((n, 3)),
                   total_force=np.empty((n, 3)), total_moment=np.empty((n, 3)),
                   joint_moments=np.empty((n, nc) if joint_moments else (n, 0)))


class _Buffers:
    """The kernel's per-frame inputs and outputs for up to ``n`` frames, allocated once."""

    def __init__(self, est: Estimator, n: int):
        m = est.model
        nv = m.nv
        self.inputs = FrameInputs(wrench=np.empty((n, 6)), placement=np.empty((n, 2, 4, 4)),
                                  jacobian=np.empty((n, 2, 6, nv)), velocity=np.empty((n, nv)), tau0=np.empty((n, nv)),
                                  slopes=np.empty((n, m.cmap.nq if m.cmap is not None else 0)),
                                  continuity=np.full(n, np.nan))  # mode "contact": target share or gain per frame
        (self.wrench, self.placement, self.jacobian, self.velocity, self.tau0, self.slopes,
         self.continuity) = self.inputs
        # Pinocchio's own results (Estimator._dynamics), from which solve.pinocchio_inputs makes the inputs
        nr = len(est._roots)
        self.root_force, self.root_placement = np.empty((n, nr, 6)), np.empty((n, nr, 4, 4))
        self.joint_jacobians = np.empty((n, 6, nv))
        self.out = _outputs(n, est._nc, est.config.joint_moments)
