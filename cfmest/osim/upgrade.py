"""Upgrading OpenSim 2.x and 3.x model documents (``Version`` < 40000) to the OpenSim 4 structure.

:func:`upgrade_to_v4` takes the parsed ``<OpenSimDocument>`` of a 2.x or 3.x model and
returns a new tree in the 4.x layout that :mod:`cfmest.osim.model_file` reads, doing what
OpenSim 4 does when it opens such a file (its ``updateFromXMLNode`` methods in
``Model``, ``Body``, ``Joint``, ``Coordinate``, ``Constraint``, ``Marker``,
opensim-core). The input tree is not modified.

**OpenSim 2.x** (``20000 <= Version < 30000``). OpenSim 4.6 applies no update of its
own to a model document between 20000 and 30000: the version checks in its
``updateFromXMLNode`` methods are ``== 10600`` (``Model``: the 1.x ``DynamicsEngine``/
``SimbodyEngine`` level removed, ``ActuatorSet`` renamed ``ForceSet``), ``< 10901``
(``CustomJoint``: the 1.x ``TransformAxisSet``) and otherwise from 30500 up (the table
below). A 2.x document (nested joints, ``inertia_xx`` ..., ``CoordinateSet``,
``isDisabled``, ``motion_type``) therefore takes exactly the steps of a 3.0 one, and so it
does here. Older documents (1.x, ``Version < 20000``) are refused.

What changes, with the document version below which OpenSim applies it:

================  ==========================================================================
< 30500           ``Body``: the six ``inertia_xx`` ... ``inertia_yz`` become
                  ``<inertia>Ixx Iyy Izz Ixy Ixz Iyz</inertia>``; a missing component
                  takes OpenSim's default (1 on the diagonal, 0 off it).
                  ``Joint``: ``location``/``orientation`` (child side) become
                  ``location_in_child``/``orientation_in_child``.
< 30501           Joints nested in their child body (``Body/Joint/<PinJoint ...>`` with
                  ``<parent_body>``) move to ``JointSet/objects``; the body named
                  ``ground`` leaves the BodySet (it becomes the model's ``Ground``).
< 30505           Each joint gets two ``PhysicalOffsetFrame`` children in ``frames``:
                  ``<parent>_offset`` on the parent body (translation
                  ``location_in_parent``, orientation ``orientation_in_parent``) and
                  ``<child>_offset`` on the child body (``location_in_child``,
                  ``orientation_in_child``); ``socket_parent_frame`` and
                  ``socket_child_frame`` name them. OpenSim 4.6 adds both frames even
                  when an offset is zero. Markers' ``<body>`` becomes
                  ``socket_parent_frame``.
< 30507           A joint's ``CoordinateSet/objects/Coordinate`` becomes
                  ``coordinates/Coordinate``.
< 30509           A constraint's ``isDisabled`` becomes ``isEnforced`` (negated).
< 30514           ``reverse`` is dropped; OpenSim swaps the parent and child frames of a
                  joint with ``<reverse>true</reverse>``, which gives the inverse
                  transform from the old child to the old parent. cfmest refuses such a
                  joint (the result is never a tree rooted at ground: either ground is
                  a child or the old parent body gets two parent joints).
                  ``Coordinate/motion_type`` is dropped (OpenSim 4 derives it).
================  ==========================================================================

The 4.0 development formats are read up to 30504 (joints in a ``JointSet``
with ``<connectors>`` naming ``parent_body``/``child_body`` and
``location_in_parent``... properties, as in OpenSim's ``double_pendulum``
test model); from 30505 on (offset frames already present) they are refused
with a message saying to save the model in OpenSim 4: no such file is at hand
to check a reading against.

**Rounding.** OpenSim writes the numbers it moves into new elements (the
inertia of a < 30500 body and every joint offset of a < 30505 document)
through a C++ stream with its default precision, 6 significant digits, so a
3.x file's ``location_in_parent -0.072437806 ...`` is simulated by OpenSim 4 as
``-0.0724378`` and an ``orientation_in_parent`` of ``1.5707963`` as ``1.5708``.
``opensim_rounding=True`` (the default) does the same, so that cfmest's model
is the one OpenSim computes with (body poses equal to 1e-15 in the tests);
``False`` keeps the file's full precision (half a unit of the 6th digit per
number: a few micrometres or microradians on a model, no longer OpenSim's
numbers). Function tables (spline knots...) are not rewritten: OpenSim keeps
all their digits in memory, and so does cfmest (OpenSim rounds them to 6
digits only when it prints the upgraded model).

Other changes made for :mod:`cfmest.osim.model_file`'s reader:

* ``TransformAxis`` functions are written as OpenSim 4 prints them
  (``<LinearFunction name="function">``), the functions inside a
  ``MultiplierFunction`` and a ``CoordinateCouplerConstraint`` in the wrapped
  form (``<function><SimmSpline>...``).
* A coupler's ``scale_factor`` s (dependent = s · f(independent), OpenSim's
  definition) is folded into the function as ``MultiplierFunction(f, s)``.

Refused, with a :class:`~cfmest.errors.ModelError` naming the problem:
documents older than 2.0 (Version < 20000) or from the 4.0 development
series from 30505 on, a joint with ``reverse`` true, a
body with more than one joint, a nested joint without ``<parent_body>``, a
joint connecting a body to itself, a joint attached to a frame of the
model's ``FrameSet``, malformed numbers.
"""
from __future__ import annotations

import copy
import xml.etree.ElementTree as ET

import numpy as np

from ..errors import ModelError

GROUND = "ground"

#: Versions below which each step applies (OpenSim's own thresholds).
V_INERTIA_AND_CHILD_LOCATION = 30500
V_JOINTSET = 30501
V_OFFSET_FRAMES = 30505
V_COORDINATES_LIST = 30507
V_IS_ENFORCED = 30509
V_REVERSE = 30514
#: OpenSim 2.0: older documents need steps cfmest does not take (module docstring).
OLDEST_SUPPORTED = 20000

_INERTIA_TAGS = ("inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz")
_INERTIA_DEFAULT = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
_FUNCTION_TYPES = (
    "Constant", "LinearFunction", "PolynomialFunction", "MultiplierFunction", "SimmSpline",
    "NaturalCubicSpline", "PiecewiseLinearFunction", "GCVSpline", "StepFunction", "PiecewiseConstantFunction",
    "Sine", "FunctionAdapter",
)


def upgrade_to_v4(root: ET.Element, version: int, path, *, opensim_rounding: bool = True) -> ET.Element:
    """The OpenSim 4 form of a 2.x or 3.x ``OpenSimDocument`` tree.

    Args:
        root: The ``<OpenSimDocument>`` element (left unchanged).
        version: Its ``Version`` attribute (< 40000).
        path: The file, for error messages.
        opensim_rounding: Round the numbers that OpenSim rewrites to 6
            significant digits, as OpenSim does (module docstring).

    Returns:
        A new ``<OpenSimDocument Version="40000">`` whose ``<Model>`` has a
        ``JointSet`` of joints with offset frames, bodies with ``<inertia>``,
        markers with ``socket_parent_frame``.

    Raises:
        ModelError: For a structure that cannot be upgraded (module docstring).
    """
    if version >= 40000:
        return root
    if version < OLDEST_SUPPORTED:
        raise ModelError(
            f"OpenSim model format Version={version} (older than OpenSim 2.0) is not supported; "
            "open the model in OpenSim 4 and save it to upgrade it", path)
    if version >= V_OFFSET_FRAMES:
        raise ModelError(
            f"OpenSim 4.0 pre-release model format Version={version} is not supported; "
            "open the model in OpenSim 4 and save it to upgrade it", path)
    doc = copy.deepcopy(root)
    model = doc.find("Model")
    if model is None:
        raise ModelError("no <Model> element", path)
    fmt = _fmt_opensim if opensim_rounding else _fmt_full
    up = _Upgrade(model, version, path, fmt)
    up.bodies()
    up.joints()
    up.constraints()
    up.markers()
    up.frame_set()
    doc.set("Version", "40000")
    return doc


def _fmt_opensim(x: float) -> str:
    """A number as a C++ ``std::ostream`` prints it by default (6 significant digits)."""
    return "%g" % float(x)


def _fmt_full(x: float) -> str:
    """A number with all its digits (the shortest text that reads back the same double)."""
    return repr(float(x))


class _Upgrade:
    """The steps of one document's upgrade (mutating the copied ``<Model>``)."""

    def __init__(self, model: ET.Element, version: int, path, fmt):
        self.model, self.version, self.path, self.fmt = model, version, path, fmt
        self.body_names: set[str] = set()
        self.nested: dict[int, tuple[str, str]] = {}  #: id(joint) -> (parent, child) of a 3.x nested joint
        self.frame_set_names: set[str] = {
            f.get("name", "") for f in model.findall("FrameSet/objects/*")}

    # -- bodies, ground, nested joints ---------------------------------------------------------
    def bodies(self) -> None:
        model, path = self.model, self.path
        objects = model.find("BodySet/objects")
        if objects is None:
            raise ModelError(f"no <BodySet><objects> in the model (Version={self.version})", path)
        nested = []
        for body in list(objects):
            if body.tag != "Body":
                continue
            name = body.get("name")
            if not name:
                raise ModelError("a <Body> has no name", path)
            if self.version < V_INERTIA_AND_CHILD_LOCATION:
                self._inertia(body, name)
            if self.version < V_JOINTSET:
                wrappers = body.findall("Joint")
                joint_elems = [j for w in wrappers for j in w]
                if len(joint_elems) > 1:
                    raise ModelError(f"body {name!r} has {len(joint_elems)} joints in <Joint>; a 3.x body has at most one",
                                     path)
                for w in wrappers:
                    body.remove(w)
                if name == GROUND:
                    if joint_elems:
                        raise ModelError(f"the ground body has a joint ({joint_elems[0].tag} "
                                         f"{joint_elems[0].get('name')!r})", path)
                    objects.remove(body)
                    ground = ET.Element("Ground", {"name": GROUND})
                    model.insert(list(model).index(model.find("BodySet")), ground)
                    continue
                if joint_elems:
                    nested.append((joint_elems[0], name))
            self.body_names.add(name)
        if self.version < V_JOINTSET:
            if model.find("JointSet") is not None:
                raise ModelError(f"a Version={self.version} model has both nested joints and a <JointSet>", path)
            jointset = ET.Element("JointSet")
            jobjects = ET.SubElement(jointset, "objects")
            model.insert(list(model).index(model.find("BodySet")) + 1, jointset)
            for joint, child in nested:
                jname = joint.get("name")
                parent = (joint.findtext("parent_body") or "").strip()
                if not parent:
                    raise ModelError(f"joint {jname!r} of body {child!r} has no <parent_body>", path)
                for e in joint.findall("parent_body"):
                    joint.remove(e)
                self.nested[id(joint)] = (parent, child)
                jobjects.append(joint)

    def _inertia(self, body: ET.Element, name: str) -> None:
        """``inertia_xx`` ... ``inertia_yz`` → ``<inertia>`` (OpenSim's defaults for missing ones)."""
        values = list(_INERTIA_DEFAULT)
        found = False
        for i, tag in enumerate(_INERTIA_TAGS):
            elem = body.find(tag)
            if elem is None:
                continue
            found = True
            values[i] = _number(elem.text, f"<{tag}> of body {name!r}", self.path)
            for e in body.findall(tag):
                body.remove(e)
        if found or body.find("inertia") is None:
            for e in body.findall("inertia"):
                body.remove(e)
            ET.SubElement(body, "inertia").text = " ".join(self.fmt(v) for v in values)

    # -- joints --------------------------------------------------------------------------------
    def joints(self) -> None:
        objects = self.model.find("JointSet/objects")
        if objects is None:
            return
        for joint in list(objects):
            self._joint(joint)

    def _joint(self, joint: ET.Element) -> None:
        path, v = self.path, self.version
        jname = joint.get("name")
        what = f"{joint.tag} {jname!r}"
        if v < V_INERTIA_AND_CHILD_LOCATION:
            _rename(joint, "location", "location_in_child")
            _rename(joint, "orientation", "orientation_in_child")
        parent, child = self.nested.get(id(joint), (None, None))
        if parent is None:
            parent = _connectee(joint, ("parent_frame", "parent_body"))
            child = _connectee(joint, ("child_frame", "child_body"))
            if parent is None or child is None:
                raise ModelError(f"{what} does not name its {'parent' if parent is None else 'child'} frame", path)
        reverse = joint.find("reverse")
        if reverse is not None and v < V_REVERSE:
            if _bool(reverse.text):
                raise ModelError(
                    f"{what} is reversed (<reverse>true</reverse>); OpenSim 4 turns it into a joint from "
                    f"{child!r} to {parent!r} with the inverse transform, which cfmest does not support", path)
            joint.remove(reverse)
        parent, child = _last(parent), _last(child)
        if parent == child:
            raise ModelError(f"{what} connects body {parent!r} to itself", path)
        offsets = []
        for side, frame in (("parent", parent), ("child", child)):
            loc = self._vec3(joint, f"location_in_{side}", what)
            ori = self._vec3(joint, f"orientation_in_{side}", what)
            offsets.append((frame, loc, ori))
        for tag in ("location_in_parent", "orientation_in_parent", "location_in_child", "orientation_in_child"):
            for e in joint.findall(tag):
                joint.remove(e)
        frames = joint.find("frames")
        if frames is None:
            frames = ET.Element("frames")
        else:
            joint.remove(frames)
        for frame, loc, ori in offsets:
            self._check_frame_target(frame, what)
            pof = ET.SubElement(frames, "PhysicalOffsetFrame", {"name": f"{frame}_offset"})
            ET.SubElement(pof, "socket_parent").text = _frame_path(frame)
            ET.SubElement(pof, "translation").text = " ".join(self.fmt(x) for x in loc)
            ET.SubElement(pof, "orientation").text = " ".join(self.fmt(x) for x in ori)
        parent_socket, child_socket = f"{parent}_offset", f"{child}_offset"
        _drop_connectors(joint, ("parent_frame", "parent_body", "child_frame", "child_body"))
        head = [ET.Element("socket_parent_frame"), ET.Element("socket_child_frame")]
        head[0].text, head[1].text = parent_socket, child_socket
        coords = self._coordinates(joint)
        if coords is not None:
            head.append(coords)
        if frames is not None:
            head.append(frames)
        for i, e in enumerate(head):
            joint.insert(i, e)
        if joint.tag == "CustomJoint":
            for ta in joint.findall("SpatialTransform/TransformAxis"):
                self._transform_axis(ta, what)

    def _check_frame_target(self, name: str, what: str) -> None:
        if name in self.frame_set_names and name not in self.body_names:
            raise ModelError(f"{what} is attached to frame {name!r} of the model's FrameSet; "
                             "cfmest reads joints between bodies (and their own offset frames) only", self.path)

    def _vec3(self, joint: ET.Element, tag: str, what: str) -> np.ndarray:
        elems = joint.findall(tag)
        if not elems or not (elems[0].text or "").strip():
            return np.zeros(3)
        text = elems[0].text
        try:
            vals = np.array([float(x) for x in text.split()])
        except ValueError:
            raise ModelError(f"<{tag}> of {what} is not 3 numbers: {text.strip()!r}", self.path) from None
        if vals.size != 3 or not np.isfinite(vals).all():
            raise ModelError(f"<{tag}> of {what} is not 3 finite numbers: {text.strip()!r}", self.path)
        return vals

    def _coordinates(self, joint: ET.Element) -> ET.Element | None:
        """The joint's ``coordinates`` element (moved out of a ``CoordinateSet``), detached."""
        coords = joint.find("coordinates")
        if coords is not None:
            joint.remove(coords)
        if self.version < V_COORDINATES_LIST:
            sets = joint.findall("CoordinateSet")
            if sets:
                coords = ET.Element("coordinates") if coords is None else coords
                for s in sets:
                    coords.extend(s.findall("objects/Coordinate"))
                    joint.remove(s)
        if coords is not None and self.version < V_REVERSE:
            for c in coords:
                for e in c.findall("motion_type"):
                    c.remove(e)
        return coords

    def _transform_axis(self, ta: ET.Element, what: str) -> None:
        """Write the axis's function as ``<Type name="function">`` (or leave none)."""
        where = f"{what} {ta.get('name', 'TransformAxis')}"
        fns = [e for e in ta if e.tag not in ("coordinates", "axis")]
        for e in fns:
            ta.remove(e)
        fn = None
        for e in fns:
            if e.tag == "function":
                if len(e) > 1:
                    raise ModelError(f"{where}: <function> holds {len(e)} elements, expected one function", self.path)
                if len(e) == 1:
                    fn = e[0]
            elif e.tag in _FUNCTION_TYPES:
                fn = e
            else:
                raise ModelError(f"{where}: unexpected element <{e.tag}> (expected <coordinates>, <axis>, "
                                 "a function or <function>)", self.path)
        if fn is not None:
            fn = _normalise_function(fn, where, self.path)
            fn.set("name", "function")
            ta.append(fn)

    # -- constraints, markers, frames ----------------------------------------------------------
    def constraints(self) -> None:
        for c in list(self.model.find("ConstraintSet/objects") or []):
            what = f"{c.tag} {c.get('name')!r}"
            if self.version < V_IS_ENFORCED:
                disabled = c.find("isDisabled")
                if disabled is not None:
                    disabled.tag = "isEnforced"
                    disabled.text = "false" if _bool(disabled.text) else "true"
            if c.tag != "CoordinateCouplerConstraint":
                continue
            # OpenSim 4.6 reads a 3.x coupler's function only in the wrapped form
            # <coupled_coordinates_function><LinearFunction>...; without it the model does not load.
            wrappers = c.findall("coupled_coordinates_function")
            for e in wrappers:
                c.remove(e)
            if not wrappers or len(wrappers[0]) == 0:
                named = [e.tag for e in c if e.get("name") == "coupled_coordinates_function"]
                hint = (f" (a <{named[0]} name=\"coupled_coordinates_function\"> is not read by OpenSim in a "
                        f"Version={self.version} file)") if named else ""
                raise ModelError(f"{what} has no coupled_coordinates_function{hint}", self.path)
            if len(wrappers[0]) > 1:
                raise ModelError(f"{what}: <coupled_coordinates_function> holds {len(wrappers[0])} elements", self.path)
            fn = wrappers[0][0]
            fn = _normalise_function(fn, what, self.path)
            fn.attrib.pop("name", None)
            scale = c.find("scale_factor")
            if scale is not None:
                s = _number(scale.text, f"scale_factor of {what}", self.path, default=1.0)
                c.remove(scale)
                if s != 1.0:
                    mult = ET.Element("MultiplierFunction")
                    ET.SubElement(mult, "function").append(fn)
                    ET.SubElement(mult, "scale").text = repr(s)
                    fn = mult
            wrapper = ET.Element("coupled_coordinates_function")
            wrapper.append(fn)
            c.append(wrapper)

    def markers(self) -> None:
        for m in self.model.findall("MarkerSet/objects/Marker"):
            body = (m.findtext("body") or "").strip()
            for e in m.findall("body"):
                m.remove(e)
            if not body:
                raise ModelError(f"marker {m.get('name')!r} has no <body>", self.path)
            _set(m, "socket_parent_frame", _frame_path(body))

    def frame_set(self) -> None:
        """``FrameSet`` (removed in 4.0) → the model's ``components``."""
        fs = self.model.find("FrameSet")
        if fs is None:
            return
        self.model.remove(fs)
        frames = fs.findall("objects/*")
        if frames:
            comps = self.model.find("components")
            if comps is None:
                comps = ET.SubElement(self.model, "components")
            comps.extend(frames)


def _normalise_function(fn: ET.Element, where: str, path) -> ET.Element:
    """A function element with the functions nested in ``MultiplierFunction`` wrapped in ``<function>``."""
    if fn.tag == "MultiplierFunction":
        inner = [e for e in fn if e.tag == "function" or e.get("name") == "function" or e.tag in _FUNCTION_TYPES]
        for e in inner:
            fn.remove(e)
        found = None
        for e in inner:
            if e.tag == "function":
                if len(e) != 1:
                    raise ModelError(f"{where}: MultiplierFunction's <function> holds {len(e)} elements, expected one",
                                     path)
                found = e[0]
            else:
                found = e
        if found is None:
            raise ModelError(f"{where}: MultiplierFunction without a function", path)
        found = _normalise_function(found, where, path)
        found.attrib.pop("name", None)
        ET.SubElement(fn, "function").append(found)
    return fn


def _number(text: str | None, what: str, path, default: float = 0.0) -> float:
    if text is None or not text.strip():
        return default
    try:
        x = float(text)
    except ValueError:
        raise ModelError(f"{what} is not a number: {text.strip()!r}", path) from None
    if not np.isfinite(x):
        raise ModelError(f"{what} is not finite: {text.strip()!r}", path)
    return x


def _bool(text: str | None) -> bool:
    return (text or "").strip().lower() in ("true", "1")


def _last(path_text: str) -> str:
    t = (path_text or "").strip().rstrip("/")
    return t.split("/")[-1] if t else ""


def _frame_path(name: str) -> str:
    """The 4.x absolute path of a 3.x body (``/ground`` for ground)."""
    return "/" + GROUND if name == GROUND else f"/bodyset/{name}"


def _rename(elem: ET.Element, old: str, new: str) -> None:
    for e in elem.findall(old):
        e.tag = new


def _set(elem: ET.Element, tag: str, text: str) -> None:
    for e in elem.findall(tag):
        elem.remove(e)
    e = ET.Element(tag)
    e.text = text
    elem.insert(0, e)


def _connector_elems(elem: ET.Element, names: tuple[str, ...]) -> list[ET.Element]:
    """The child elements that hold a connection named in ``names``, in any of the 4.0-development forms."""
    out = []
    for n in names:
        for tag in (f"connector_{n}_connectee_name", f"socket_{n}_connectee_name", f"socket_{n}"):
            out.extend(elem.findall(tag))
    return out


def _connectee(elem: ET.Element, names: tuple[str, ...]) -> str | None:
    """The frame a joint/offset frame/marker connects to under one of ``names``, or None."""
    for conn in elem.findall("connectors/*"):
        if conn.get("name") in names:
            text = (conn.findtext("connectee_name") or "").strip()
            if text:
                return text
    for e in _connector_elems(elem, names):
        if (e.text or "").strip():
            return e.text.strip()
    return None


def _drop_connectors(elem: ET.Element, names: tuple[str, ...]) -> None:
    for conns in elem.findall("connectors"):
        for conn in list(conns):
            if conn.get("name") in names:
                conns.remove(conn)
        if len(conns) == 0:
            elem.remove(conns)
    for e in _connector_elems(elem, names):
        elem.remove(e)
