"""Reference values computed by OpenSim itself, for cfmest's tests.

This is a helper module that other tests import; it holds no tests. Each
function loads the named model afresh, asks OpenSim for an answer and returns
plain NumPy arrays, so a test can compare cfmest (Pinocchio, URDF) with OpenSim
without touching OpenSim's API.

The ``opensim`` package is optional. When it cannot be imported,
:data:`HAVE_OPENSIM` is False and tests decorated with :data:`requires_opensim`
are skipped; calling any function below then raises :class:`RuntimeError`.

Functions:

* :func:`coordinate_info` -- kind, default value, range and lock of each coordinate.
* :func:`body_transforms` -- pose in ground of bodies (or other frames) for given
  coordinate values.
* :func:`total_mass`, :func:`com_position` -- whole-body mass and centre of mass.
* :func:`function_values` -- value, first and second derivative of an OpenSim
  ``Function`` given as XML.
* :func:`inverse_dynamics` -- OpenSim's ``InverseDynamicsTool`` run programmatically.

Units are SI throughout: radians, metres, kilograms, seconds.

OpenSim's own logging is silenced to errors, and its log file
(``opensim.log`` in the current folder) is not written.
"""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pytest

try:  # ImportError, or OSError/RuntimeError when its native libraries are broken
    import opensim
except Exception:  # pragma: no cover - depends on the environment
    opensim = None

#: Whether the ``opensim`` Python package could be imported.
HAVE_OPENSIM: bool = opensim is not None

#: Mark for tests that need OpenSim: ``@requires_opensim``.
requires_opensim = pytest.mark.skipif(
    not HAVE_OPENSIM, reason="the opensim Python package is not installed (pip install opensim)"
)

if HAVE_OPENSIM:
    opensim.Logger.setLevelString("error")
    try:
        opensim.Logger.removeFileSink()  # else every run writes ./opensim.log
    except Exception:  # pragma: no cover - older versions
        pass

#: OpenSim's ``Coordinate.MotionType`` values, as names.
_MOTION_TYPES = {1: "rotational", 2: "translational", 3: "coupled"}


def _need_opensim() -> None:
    if not HAVE_OPENSIM:
        raise RuntimeError("the opensim Python package is not installed")


@contextlib.contextmanager
def _quiet_stdout():
    """Send the C++ library's prints to stdout (file descriptor 1) to /dev/null.

    Some tools print a model summary with ``std::cout`` whatever the log level.
    """
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no usable file descriptor 1
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _load(osim_path) -> tuple["opensim.Model", "opensim.State"]:
    """A fresh model from file and its default state (after ``initSystem``)."""
    _need_opensim()
    path = Path(osim_path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    model = opensim.Model(str(path))
    state = model.initSystem()
    return model, state


def _coordinates(model, names: Sequence[str]) -> list:
    cset = model.getCoordinateSet()
    missing = [n for n in names if not cset.contains(n)]
    if missing:
        known = [cset.get(i).getName() for i in range(cset.getSize())]
        raise KeyError(f"coordinates not in the model: {missing} (model has {known})")
    return [cset.get(n) for n in names]


def _as_frames(coord_names: Sequence[str], coord_values) -> np.ndarray:
    values = np.asarray(coord_values, dtype=float)
    if values.ndim == 1:
        values = values[None, :]
    if values.ndim != 2 or values.shape[1] != len(coord_names):
        raise ValueError(
            f"coord_values must have shape (N, {len(coord_names)}), got {np.shape(coord_values)}"
        )
    return values


def _pose_frames(model, state, coord_names, coord_values, assemble):
    """Yield once per frame, with every listed coordinate set and positions realised."""
    coords = _coordinates(model, list(coord_names))
    values = _as_frames(coord_names, coord_values)
    for row in values:
        for coord, v in zip(coords, row):
            coord.setValue(state, float(v), False)
        if assemble:
            model.assemble(state)
        model.realizePosition(state)
        yield


def _frame(model, name: str):
    """A body by name, ``"ground"``, or any Frame by component path (``"/jointset/knee_r/femur_r_offset"``)."""
    bodies = model.getBodySet()
    if bodies.contains(name):
        return bodies.get(name)
    if name == "ground":
        return model.getGround()
    if name.startswith("/"):
        frame = opensim.Frame.safeDownCast(model.getComponent(name))
        if frame is not None:
            return frame
    known = [bodies.get(i).getName() for i in range(bodies.getSize())]
    raise KeyError(f"{name}: not a body, 'ground' or a frame path (bodies: {known})")


def _rotation(rot) -> np.ndarray:
    m = rot.asMat33()
    return np.array([[m.get(i, j) for j in range(3)] for i in range(3)])


def _vec3(v) -> np.ndarray:
    return np.array([v.get(0), v.get(1), v.get(2)])


def coordinate_info(osim_path) -> dict[str, dict]:
    """What the model says about each of its coordinates.

    Args:
        osim_path: An ``.osim`` file.

    Returns:
        ``{name: {"motion_type": "rotational" | "translational" | "coupled",
        "default": float, "range": (lo, hi), "locked": bool, "clamped": bool,
        "joint": str}}`` in the model's coordinate order. ``locked`` and
        ``clamped`` are the defaults stored in the file; values are SI
        (radians or metres).
    """
    model, _ = _load(osim_path)
    cset = model.getCoordinateSet()
    out = {}
    for i in range(cset.getSize()):
        c = cset.get(i)
        out[c.getName()] = {
            "motion_type": _MOTION_TYPES.get(int(c.getMotionType()), "undefined"),
            "default": float(c.getDefaultValue()),
            "range": (float(c.getRangeMin()), float(c.getRangeMax())),
            "locked": bool(c.getDefaultLocked()),
            "clamped": bool(c.getDefaultClamped()),
            "joint": c.getJoint().getName(),
        }
    return out


def body_transforms(
    osim_path,
    coord_names: Sequence[str],
    coord_values,
    body_names: Iterable[str] | None = None,
    *,
    assemble: bool = False,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Poses in ground of bodies, as computed by OpenSim, for given coordinate values.

    For each frame every listed coordinate is set with
    ``Coordinate.setValue(state, v, enforceConstraints=False)``; coordinates
    not listed keep their default values. Positions are then realised and each
    body's ``getTransformInGround`` is read.

    Args:
        osim_path: An ``.osim`` file.
        coord_names: Names of the coordinates given, n of them.
        coord_values: Their values, shape (N, n) (or (n,) for one frame), SI
            units (radians, metres). A coordinate that is locked in the model
            keeps its value; one that is clamped is clamped to its range.
        body_names: Bodies to report (default: every body in the BodySet).
            ``"ground"`` and component paths of other frames, such as
            ``"/jointset/knee_r/femur_r_offset"``, are also accepted.
        assemble: Call ``model.assemble`` after setting the values, for models
            with kinematic constraints (this may change the coordinates).
            Without constraints leave it False.

    Returns:
        ``{name: (R, p)}`` where ``R[k]`` (N, 3, 3) rotates body vectors into
        ground (ground <- body) and ``p[k]`` (N, 3) is the body origin in
        ground, so that ``x_ground = R[k] @ x_body + p[k]``.
    """
    model, state = _load(osim_path)
    if body_names is None:
        bset = model.getBodySet()
        body_names = [bset.get(i).getName() for i in range(bset.getSize())]
    body_names = list(body_names)
    frames = [_frame(model, n) for n in body_names]
    n_frames = _as_frames(coord_names, coord_values).shape[0]
    rots = np.empty((len(frames), n_frames, 3, 3))
    pos = np.empty((len(frames), n_frames, 3))
    for k, _ in enumerate(_pose_frames(model, state, coord_names, coord_values, assemble)):
        for b, frame in enumerate(frames):
            X = frame.getTransformInGround(state)
            rots[b, k] = _rotation(X.R())
            pos[b, k] = _vec3(X.p())
    return {name: (rots[b], pos[b]) for b, name in enumerate(body_names)}


def total_mass(osim_path) -> float:
    """Sum of the masses of the model's bodies, in kg."""
    model, _ = _load(osim_path)
    bset = model.getBodySet()
    return float(sum(bset.get(i).getMass() for i in range(bset.getSize())))


def com_position(
    osim_path, coord_names: Sequence[str], coord_values, *, assemble: bool = False
) -> np.ndarray:
    """Whole-body centre of mass in ground, shape (N, 3), from ``Model.calcMassCenterPosition``.

    Coordinates are set as in :func:`body_transforms`.
    """
    model, state = _load(osim_path)
    out = [
        _vec3(model.calcMassCenterPosition(state))
        for _ in _pose_frames(model, state, coord_names, coord_values, assemble)
    ]
    return np.array(out).reshape(-1, 3)


def _function_element(osim_function_xml: str) -> ET.Element:
    """The element of the Function object in an XML snippet.

    Accepts the object's own element (``<SimmSpline>...``), one wrapped in a
    property element (``<function><SimmSpline>...</function>``), or a whole
    ``<OpenSimDocument>``.
    """
    root = ET.fromstring(osim_function_xml.strip())
    while True:
        if root.tag == "OpenSimDocument" or opensim.OpenSimObject.getDefaultInstanceOfType(root.tag) is None:
            children = list(root)
            if len(children) != 1:
                raise ValueError(f"<{root.tag}>: not an OpenSim object type, and not a wrapper of one object")
            root = children[0]
            continue
        return root


@contextlib.contextmanager
def _function(osim_function_xml: str):
    """The ``opensim.Function`` described by an XML snippet, valid inside the block."""
    _need_opensim()
    elem = _function_element(osim_function_xml)
    with tempfile.TemporaryDirectory(prefix="cfmest_fn_") as tmp:
        path = Path(tmp) / "function.xml"
        path.write_text(
            '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n'
            + ET.tostring(elem, encoding="unicode")
            + "\n</OpenSimDocument>\n"
        )
        owner = opensim.OpenSimObject.makeObjectFromFile(str(path))
    if owner is None:
        raise ValueError(f"<{elem.tag}>: OpenSim could not build an object from it")
    func = opensim.Function.safeDownCast(owner)
    if func is None:
        raise ValueError(f"<{elem.tag}>: not an OpenSim Function ({owner.getConcreteClassName()})")
    try:
        yield func
    finally:
        del func  # a view into owner; owner must outlive it
        del owner


def function_type(osim_function_xml: str) -> str:
    """The concrete class OpenSim builds from the XML (``NaturalCubicSpline`` gives ``SimmSpline``)."""
    with _function(osim_function_xml) as f:
        return f.getConcreteClassName()


def function_values(osim_function_xml: str, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative of a one-argument OpenSim Function.

    The function is built by OpenSim from its XML (any registered Function
    type: SimmSpline, NaturalCubicSpline, LinearFunction, Constant,
    MultiplierFunction, PolynomialFunction, PiecewiseLinearFunction,
    GCVSpline, ...) and evaluated with ``calcValue`` and ``calcDerivative``
    (derivative orders ``[0]`` and ``[0, 0]``).

    Args:
        osim_function_xml: The function's XML element, e.g.
            ``"<SimmSpline><x>0 1 2</x><y>0 1 0</y></SimmSpline>"``; it may be
            wrapped in a property element such as ``<function>``.
        x: Argument values, any shape.

    Returns:
        ``(f, df, ddf)``, each of the shape of ``x``.
    """
    xs = np.asarray(x, dtype=float)
    f = np.empty(xs.shape)
    df = np.empty(xs.shape)
    ddf = np.empty(xs.shape)
    with _function(osim_function_xml) as func:
        d1 = opensim.StdVectorInt([0])
        d2 = opensim.StdVectorInt([0, 0])
        for idx, xi in np.ndenumerate(xs):
            arg = opensim.Vector(1, float(xi))
            f[idx] = func.calcValue(arg)
            df[idx] = func.calcDerivative(d1, arg)
            ddf[idx] = func.calcDerivative(d2, arg)
    return f, df, ddf


def _absolute_external_loads(xml_path: Path, out_path: Path) -> Path:
    """A copy of an ExternalLoads file whose data file paths are absolute.

    ``<datafile>`` is relative to the XML's folder; OpenSim 4.6 resolves it
    so, but older versions used the current folder. Writing absolute paths
    makes the answer independent of both.
    """
    tree = ET.parse(xml_path)
    for tag in ("datafile", "external_loads_model_kinematics_file"):
        for elem in tree.iter(tag):
            text = (elem.text or "").strip()
            if text and text != "Unassigned" and not Path(text).is_absolute():
                elem.text = str((xml_path.parent / text).resolve())
    tree.write(out_path, encoding="UTF-8", xml_declaration=True)
    return out_path


def _time_range(coordinates_file: Path) -> tuple[float, float]:
    table = opensim.Storage(str(coordinates_file))
    return float(table.getFirstTime()), float(table.getLastTime())


def inverse_dynamics(
    osim_path,
    coordinates_file,
    external_loads_xml=None,
    lowpass_hz: float | None = 6.0,
    t0: float | None = None,
    t1: float | None = None,
    out_dir=None,
    *,
    output_name: str = "inverse_dynamics.sto",
    excluded_forces: Sequence[str] = ("Muscles",),
) -> Path:
    """Generalized forces from OpenSim's ``InverseDynamicsTool``.

    Equivalent to running an ID setup file with the same settings, but built
    in code, so that no path is taken relative to the current folder.

    Args:
        osim_path: The ``.osim`` model.
        coordinates_file: Coordinates (``.mot``/``.sto``); degrees are
            converted by OpenSim when the header says ``inDegrees=yes``.
        external_loads_xml: An ExternalLoads ``.xml`` file, or None for none.
            Its ``<datafile>`` may be relative to the XML's folder.
        lowpass_hz: Low-pass cut-off for the coordinates, in Hz; None or a
            value <= 0 for no filtering.
        t0, t1: Time range; default the first and last time of the
            coordinates file.
        out_dir: Results folder (created if needed); default a new
            temporary folder, left for the caller.
        output_name: File name of the results.
        excluded_forces: Forces or groups left out of the dynamics (by
            default the muscles, as in OpenSim's examples).

    Returns:
        Path of the written ``.sto`` file of generalized forces
        (``<coordinate>_moment`` / ``<coordinate>_force`` columns).

    Raises:
        RuntimeError: When OpenSim is missing or the tool fails.
    """
    _need_opensim()
    osim_path = Path(osim_path).resolve()
    coordinates_file = Path(coordinates_file).resolve()
    for p in (osim_path, coordinates_file):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such file")
    out_dir = Path(tempfile.mkdtemp(prefix="cfmest_id_") if out_dir is None else out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    first, last = _time_range(coordinates_file)
    t0 = first if t0 is None else float(t0)
    t1 = last if t1 is None else float(t1)

    with tempfile.TemporaryDirectory(prefix="cfmest_id_loads_") as tmp:
        model = opensim.Model(str(osim_path))
        tool = opensim.InverseDynamicsTool()
        tool.setModel(model)
        tool.setCoordinatesFileName(str(coordinates_file))
        if external_loads_xml is not None:
            loads = Path(external_loads_xml).resolve()
            if not loads.is_file():
                raise FileNotFoundError(f"{loads}: no such file")
            tool.setExternalLoadsFileName(str(_absolute_external_loads(loads, Path(tmp) / loads.name)))
        tool.setLowpassCutoffFrequency(-1.0 if lowpass_hz is None or lowpass_hz <= 0 else float(lowpass_hz))
        tool.setStartTime(t0)
        tool.setEndTime(t1)
        excluded = opensim.ArrayStr()
        for name in excluded_forces:
            excluded.append(name)
        tool.setExcludedForces(excluded)
        tool.setResultsDir(str(out_dir))
        tool.setOutputGenForceFileName(output_name)
        with _quiet_stdout():
            ok = tool.run()
    result = out_dir / output_name
    if not ok or not result.is_file():
        raise RuntimeError(f"OpenSim InverseDynamicsTool failed for {osim_path.name} ({result} not written)")
    return result


def coupler_constraints(osim_path) -> list[dict]:
    """The model's enforced ``CoordinateCouplerConstraint``s, in ConstraintSet order.

    Returns:
        ``[{"name": str, "dependent": str, "independent": [str, ...]}]``.
    """
    model, state = _load(osim_path)
    return [{"name": cc.getName(), "dependent": cc.getDependentCoordinateName(), "independent": ind}
            for cc, ind in _enforced_couplers(model, state)]


def _enforced_couplers(model, state):
    """``(constraint, independent coordinate names)`` of each enforced CoordinateCouplerConstraint, in order."""
    cset = model.getConstraintSet()
    for i in range(cset.getSize()):
        cc = opensim.CoordinateCouplerConstraint.safeDownCast(cset.get(i))
        if cc is None or not cc.isEnforced(state):
            continue
        names = cc.getIndependentCoordinateNames()
        yield cc, [names.get(k) for k in range(names.getSize())]


def coupled_values(osim_path, coord_values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Values of the dependent coordinates of the enforced couplers, from OpenSim's own functions.

    Each coupler's ``Function`` is evaluated (``calcValue``) at the values of
    its independent coordinates; couplers are applied in ConstraintSet order,
    so a dependent coordinate may itself drive a later coupler.

    Args:
        osim_path: An ``.osim`` file.
        coord_values: ``{name: values}`` (SI, arrays of one shape) for at least
            the independent coordinates of every coupler.

    Returns:
        ``{dependent name: values}``, same shape as the inputs.
    """
    model, state = _load(osim_path)
    values = {k: np.asarray(v, dtype=float) for k, v in coord_values.items()}
    out: dict[str, np.ndarray] = {}
    for cc, ind in _enforced_couplers(model, state):
        missing = [n for n in ind if n not in values]
        if missing:
            raise KeyError(f"coupler {cc.getName()}: values of {missing} not given")
        func = cc.getFunction()
        args = np.broadcast_arrays(*[values[n] for n in ind])
        dep = np.empty(args[0].shape)
        for idx in np.ndindex(dep.shape):
            vec = opensim.Vector(len(ind), 0.0)
            for k, a in enumerate(args):
                vec.set(k, float(a[idx]))
            dep[idx] = func.calcValue(vec)
        out[cc.getDependentCoordinateName()] = dep
        values[cc.getDependentCoordinateName()] = dep
    return out


def inverse_dynamics_exact(osim_path, coord_names: Sequence[str], q, qd, qdd,
                           excluded_all_forces: bool = True) -> dict[str, np.ndarray]:
    """Generalized forces from OpenSim's ``InverseDynamicsSolver`` at given q, q', q'' (no spline).

    For each frame the listed coordinates get their values and speeds
    (``setValue``/``setSpeedValue``, no constraint enforcement), the
    accelerations are put in the mobility order, and
    ``InverseDynamicsSolver.solve(state, udot)`` (Simbody's residual forces
    ignoring constraints) is called. Coordinates not listed keep their
    defaults with zero speed and acceleration. For models whose coordinates
    are their mobilities (every coordinate drives exactly one mobility, as in
    OpenSim's joints), this is what the InverseDynamicsTool computes, minus its
    spline differentiation.

    Args:
        osim_path: An ``.osim`` file.
        coord_names: n coordinate names.
        q, qd, qdd: (N, n) values, speeds, accelerations, SI.
        excluded_all_forces: Disable every force of the ForceSet (as
            ``excluded_forces=("All",)`` does for the tool).

    Returns:
        ``{coordinate name: (N,) generalized force}`` for every coordinate of
        the model (N·m or N).
    """
    model = _load(osim_path)[0]
    if excluded_all_forces:
        fset = model.getForceSet()
        for i in range(fset.getSize()):
            fset.get(i).set_appliesForce(False)
    state = model.initSystem()
    cset = model.getCoordinateSet()
    coords = _coordinates(model, list(coord_names))
    q, qd, qdd = (_as_frames(coord_names, x) for x in (q, qd, qdd))
    all_coords = [cset.get(i) for i in range(cset.getSize())]
    solver = opensim.InverseDynamicsSolver(model)
    uidx = {c.getName(): _u_index(state, c) for c in all_coords}
    out = np.empty((q.shape[0], len(all_coords)))
    nu = state.getNU()
    for k in range(q.shape[0]):
        for c, v, vd in zip(coords, q[k], qd[k]):
            c.setValue(state, float(v), False)
            c.setSpeedValue(state, float(vd))
        model.realizeVelocity(state)
        udot = opensim.Vector(nu, 0.0)
        for c, a in zip(coords, qdd[k]):
            udot.set(uidx[c.getName()], float(a))
        tau = solver.solve(state, udot)
        for i, c in enumerate(all_coords):
            out[k, i] = tau.get(uidx[c.getName()])
    return {c.getName(): out[:, i] for i, c in enumerate(all_coords)}


def _u_index(state, coord) -> int:
    """Index in the system's u of a coordinate's speed (found by setting that speed alone)."""
    saved = opensim.Vector(state.getU())
    state.setU(opensim.Vector(state.getNU(), 0.0))
    coord.setSpeedValue(state, 1.0)
    u = state.getU()
    hits = [i for i in range(state.getNU()) if u.get(i) != 0.0]
    state.setU(saved)
    if len(hits) != 1:
        raise RuntimeError(f"coordinate {coord.getName()}: speed is not one mobility ({hits})")
    return hits[0]


def coupled_kinematics(osim_path, q: dict[str, np.ndarray], qd: dict[str, np.ndarray], qdd: dict[str, np.ndarray]):
    """Values, speeds and accelerations of the couplers' dependent coordinates, exactly (chain rule).

    For ``d = f(x)`` with independent coordinates ``x``:
    ``ḋ = Σ_k ∂f/∂x_k ẋ_k`` and ``d̈ = Σ_k ∂f/∂x_k ẍ_k + Σ_kl ∂²f/∂x_k∂x_l ẋ_k ẋ_l``,
    the partial derivatives from OpenSim's ``Function::calcDerivative``.
    Couplers are applied in ConstraintSet order (a dependent coordinate may drive a later one).

    Args:
        q, qd, qdd: ``{name: (N,)}`` for at least the independent coordinates, SI.

    Returns:
        Three dicts ``{dependent name: (N,)}``: values, speeds, accelerations.
    """
    model, state = _load(osim_path)
    q = {k: np.asarray(v, float) for k, v in q.items()}
    qd = {k: np.asarray(v, float) for k, v in qd.items()}
    qdd = {k: np.asarray(v, float) for k, v in qdd.items()}
    out = ({}, {}, {})
    for cc, ind in _enforced_couplers(model, state):
        func = cc.getFunction()
        n_frames = len(q[ind[0]])
        d, dd, ddd = np.empty(n_frames), np.empty(n_frames), np.empty(n_frames)
        for t in range(n_frames):
            arg = opensim.Vector(len(ind), 0.0)
            for k, n in enumerate(ind):
                arg.set(k, float(q[n][t]))
            d[t] = func.calcValue(arg)
            grad = [func.calcDerivative(opensim.StdVectorInt([k]), arg) for k in range(len(ind))]
            dd[t] = sum(g * qd[n][t] for g, n in zip(grad, ind))
            ddd[t] = sum(g * qdd[n][t] for g, n in zip(grad, ind))
            for k, nk in enumerate(ind):
                for m, nm in enumerate(ind):
                    ddd[t] += func.calcDerivative(opensim.StdVectorInt([k, m]), arg) * qd[nk][t] * qd[nm][t]
        dep = cc.getDependentCoordinateName()
        for store, src, val in zip(out, (q, qd, qdd), (d, dd, ddd)):
            store[dep] = val
            src[dep] = val
    return out


def mechanical_energy(osim_path, coord_names: Sequence[str], q, qd) -> np.ndarray:
    """Kinetic plus gravitational potential energy (J) per frame, every force of the ForceSet disabled.

    ``Model::calcKineticEnergy + Model::calcPotentialEnergy`` with the listed
    coordinates' values and speeds set (no constraint enforcement); with the
    forces disabled the potential energy is gravity's alone.
    """
    model = _load(osim_path)[0]
    fset = model.getForceSet()
    for i in range(fset.getSize()):
        fset.get(i).set_appliesForce(False)
    state = model.initSystem()
    coords = _coordinates(model, list(coord_names))
    q, qd = (_as_frames(coord_names, x) for x in (q, qd))
    out = np.empty(q.shape[0])
    for k in range(q.shape[0]):
        for c, v, vd in zip(coords, q[k], qd[k]):
            c.setValue(state, float(v), False)
            c.setSpeedValue(state, float(vd))
        model.realizeVelocity(state)
        out[k] = model.calcKineticEnergy(state) + model.calcPotentialEnergy(state)
    return out
