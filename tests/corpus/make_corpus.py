"""Writes the robustness corpus (the small files beside this script); run it to regenerate them.

Every file is synthetic. ``tiny_biped.osim`` is a seven-body walker made for these
tests (pelvis, thighs, shanks, feet with heel and toe markers); the motion files
drive its fourteen coordinates. README.md says what each file is and what
``cfmest`` must do with it; tests/test_robustness.py checks it.

    python tests/corpus/make_corpus.py
"""
from __future__ import annotations

import math
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent

COORDS = ("pelvis_list", "pelvis_rotation", "pelvis_tilt", "pelvis_tx", "pelvis_ty", "pelvis_tz",
          "hip_flexion_r", "hip_adduction_r", "knee_angle_r", "ankle_angle_r",
          "hip_flexion_l", "hip_adduction_l", "knee_angle_l", "ankle_angle_l")
RATE = 100.0  # Hz
FRAMES = 40


# --------------------------------------------------------------------------- the model
def _body(name, mass, com, inertia):
    return (f'\t\t\t\t<Body name="{name}">\n\t\t\t\t\t<mass>{mass}</mass>\n\t\t\t\t\t<mass_center>{com}</mass_center>\n'
            f'\t\t\t\t\t<inertia>{inertia} 0 0 0</inertia>\n\t\t\t\t</Body>\n')


def _frame(name, parent, translation):
    return (f'\t\t\t\t\t\t<PhysicalOffsetFrame name="{name}">\n\t\t\t\t\t\t\t<socket_parent>/{parent}</socket_parent>\n'
            f'\t\t\t\t\t\t\t<translation>{translation}</translation>\n\t\t\t\t\t\t\t<orientation>0 0 0</orientation>\n'
            '\t\t\t\t\t\t</PhysicalOffsetFrame>\n')


def _coordinate(name, lo, hi, default=0.0):
    return (f'\t\t\t\t\t\t<Coordinate name="{name}">\n\t\t\t\t\t\t\t<default_value>{default}</default_value>\n'
            f'\t\t\t\t\t\t\t<range>{lo} {hi}</range>\n\t\t\t\t\t\t</Coordinate>\n')


def _axis(name, axis, coordinate=None):
    fn = ('<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>' if coordinate else "")
    return (f'\t\t\t\t\t\t<TransformAxis name="{name}"><coordinates>{coordinate or ""}</coordinates>'
            f'<axis>{axis}</axis>{fn}</TransformAxis>\n')


def _hip_transform(s):
    """Flexion about Z, then adduction about X (a CustomJoint, like OpenSim's gait models)."""
    return ("\t\t\t\t\t<SpatialTransform>\n" + _axis("rotation1", "0 0 1", f"hip_flexion_{s}")
            + _axis("rotation2", "1 0 0", f"hip_adduction_{s}") + _axis("rotation3", "0 1 0")
            + _axis("translation1", "1 0 0") + _axis("translation2", "0 1 0") + _axis("translation3", "0 0 1")
            + "\t\t\t\t\t</SpatialTransform>\n")


def _joint(kind, name, parent, child, at, coords, transform=""):
    parent_path = parent if parent == "ground" else f"bodyset/{parent}"
    return (f'\t\t\t\t<{kind} name="{name}">\n'
            f'\t\t\t\t\t<socket_parent_frame>{parent}_offset</socket_parent_frame>\n'
            f'\t\t\t\t\t<socket_child_frame>{child}_offset</socket_child_frame>\n'
            '\t\t\t\t\t<coordinates>\n' + "".join(_coordinate(*c) for c in coords) + '\t\t\t\t\t</coordinates>\n'
            '\t\t\t\t\t<frames>\n' + _frame(f"{parent}_offset", parent_path, at)
            + _frame(f"{child}_offset", f"bodyset/{child}", "0 0 0") + '\t\t\t\t\t</frames>\n' + transform +
            f'\t\t\t\t</{kind}>\n')


def _marker(name, body, location):
    return (f'\t\t\t\t<Marker name="{name}">\n\t\t\t\t\t<socket_parent_frame>/bodyset/{body}</socket_parent_frame>\n'
            f'\t\t\t\t\t<location>{location}</location>\n\t\t\t\t</Marker>\n')


def biped_osim(with_feet: bool = True) -> str:
    """A seven-body walker, Y up, X forward, Z to the right; legs swing about Z (PinJoints)."""
    foot = "calcn" if with_feet else "paddle"
    bodies = [_body("pelvis", 11.0, "0 0 0", "0.1 0.1 0.1")]
    joints = [_joint("FreeJoint", "ground_pelvis", "ground", "pelvis", "0 0 0",
                     [("pelvis_list", -1.5708, 1.5708), ("pelvis_rotation", -1.5708, 1.5708),
                      ("pelvis_tilt", -1.5708, 1.5708), ("pelvis_tx", -5, 5), ("pelvis_ty", -1, 2, 0.96),
                      ("pelvis_tz", -3, 3)])]
    markers = []
    for s, z in (("r", 0.08), ("l", -0.08)):
        bodies += [_body(f"femur_{s}", 8.0, "0 -0.17 0", "0.1 0.02 0.1"),
                   _body(f"tibia_{s}", 3.5, "0 -0.18 0", "0.05 0.005 0.05"),
                   _body(f"{foot}_{s}", 1.2, "0.05 -0.03 0", "0.002 0.005 0.005")]
        joints += [_joint("CustomJoint", f"hip_{s}", "pelvis", f"femur_{s}", f"0 -0.07 {z}",
                          [(f"hip_flexion_{s}", -2.0944, 2.0944), (f"hip_adduction_{s}", -2.0944, 2.0944)],
                          _hip_transform(s)),
                   _joint("PinJoint", f"knee_{s}", f"femur_{s}", f"tibia_{s}", "0 -0.4 0",
                          [(f"knee_angle_{s}", -2.0944, 0.1745)]),
                   _joint("PinJoint", f"ankle_{s}", f"tibia_{s}", f"{foot}_{s}", "0 -0.43 0",
                          [(f"ankle_angle_{s}", -1.0472, 1.0472)])]
        if with_feet:
            w = 1 if s == "r" else -1
            S = s.upper()
            markers += [_marker(f"{S}.Heel", f"calcn_{s}", "-0.05 -0.06 0"),
                        _marker(f"{S}.Toe.Lat", f"calcn_{s}", f"0.15 -0.06 {0.04 * w}"),
                        _marker(f"{S}.Toe.Med", f"calcn_{s}", f"0.15 -0.06 {-0.03 * w}")]
    name = "tiny_biped" if with_feet else "no_feet"
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n'
            f'\t<Model name="{name}">\n\t\t<gravity>0 -9.80665 0</gravity>\n'
            '\t\t<BodySet name="bodyset">\n\t\t\t<objects>\n' + "".join(bodies) + '\t\t\t</objects>\n\t\t</BodySet>\n'
            '\t\t<JointSet name="jointset">\n\t\t\t<objects>\n' + "".join(joints) + '\t\t\t</objects>\n\t\t</JointSet>\n'
            '\t\t<MarkerSet name="markerset">\n\t\t\t<objects>\n' + "".join(markers) + '\t\t\t</objects>\n\t\t</MarkerSet>\n'
            '\t</Model>\n</OpenSimDocument>\n')


# --------------------------------------------------------------------------- motions
def pose(t: float, degrees: bool = True) -> dict[str, float]:
    """A slow walk-like sway: legs swinging +-10 deg, knees bending 0-10 deg, moving forward at 1 m/s."""
    s = math.sin(2 * math.pi * t)
    ang = {"hip_flexion_r": 10 * s, "hip_flexion_l": -10 * s, "knee_angle_r": -5 - 5 * s,
           "knee_angle_l": -5 + 5 * s, "ankle_angle_r": 2 * s, "ankle_angle_l": -2 * s,
           "hip_adduction_r": 1.0 * s, "hip_adduction_l": -1.0 * s,
           "pelvis_list": 0.5 * s, "pelvis_rotation": 1.0 * s, "pelvis_tilt": 0.0}
    if not degrees:
        ang = {k: math.radians(v) for k, v in ang.items()}
    return {**ang, "pelvis_tx": 1.0 * t, "pelvis_ty": 0.955 + 0.005 * s, "pelvis_tz": 0.0}


def _fmt(x: float) -> str:
    return f"{x:.10g}"


def storage(rows, columns, in_degrees="yes", name="Coordinates", extra_header=()) -> str:
    head = [name, "version=1", f"nRows={len(rows)}", f"nColumns={len(columns) + 1}", f"inDegrees={in_degrees}",
            *extra_header, "endheader", "\t".join(("time", *columns))]
    body = ["\t".join(c if isinstance(c, str) else _fmt(c) for c in r) for r in rows]
    return "\n".join(head + body) + "\n"


def motion(times=None, columns=COORDS, degrees=True, in_degrees="yes", extra=None, **kw) -> str:
    times = [i / RATE for i in range(FRAMES)] if times is None else times
    rows = []
    for t in times:
        p = pose(t, degrees)
        if extra:
            p.update({k: f(t) for k, f in extra.items()})
        rows.append([t] + [p[c] for c in columns])
    return storage(rows, columns, in_degrees, **kw)


def _replace_line(text: str, lineno: int, new: str) -> str:
    lines = text.split("\n")
    lines[lineno - 1] = new
    return "\n".join(lines)


def _cell(text: str, lineno: int, column: int, value: str) -> str:
    lines = text.split("\n")
    cells = lines[lineno - 1].split("\t")
    cells[column] = value
    lines[lineno - 1] = "\t".join(cells)
    return "\n".join(lines)


# --------------------------------------------------------------------------- loads
def grf(bodies=("calcn_r", "calcn_l"), frames=FRAMES) -> tuple[str, str]:
    """An ExternalLoads document and its data: half the weight on each foot, under the ankle."""
    cols = []
    for s in ("r", "l"):
        cols += [f"ground_force_{s}_v{a}" for a in "xyz"] + [f"ground_force_{s}_p{a}" for a in "xyz"] + \
                [f"ground_torque_{s}_{a}" for a in "xyz"]
    rows = []
    for i in range(frames):
        t = i / RATE
        p = pose(t)
        row = [t]
        for s, z in (("r", 0.08), ("l", -0.08)):
            row += [0.0, 178.5, 0.0, p["pelvis_tx"] + 0.05, 0.0, z, 0.0, 0.0, 0.0]
        rows.append(row)
    data = storage(rows, cols, "no", name="grf")
    forces = "".join(
        f'\t\t\t<ExternalForce name="{side}">\n\t\t\t\t<applied_to_body>{body}</applied_to_body>\n'
        '\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>\n'
        '\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>\n'
        f'\t\t\t\t<force_identifier>ground_force_{s}_v</force_identifier>\n'
        f'\t\t\t\t<point_identifier>ground_force_{s}_p</point_identifier>\n'
        f'\t\t\t\t<torque_identifier>ground_torque_{s}_</torque_identifier>\n\t\t\t</ExternalForce>\n'
        for side, body, s in (("right", bodies[0], "r"), ("left", bodies[1], "l")))
    return data, forces


def grf_mixed_up(kind: str) -> str:
    """The data of :func:`grf` with one mistake: ``mm`` (CoP in millimetres), ``z_up`` (forces, points and torques
    in a Z-up lab frame, ``(x, y, z) -> (x, -z, y)``), ``zero`` (nothing recorded) or ``elsewhere`` (CoP 1 m ahead
    of the feet: loads of another trial)."""
    text = grf()[0]
    _, body = text.split("endheader\n", 1)
    labels, *lines = body.splitlines()
    rows = []
    for line in lines:
        t, *v = (float(x) for x in line.split("\t"))
        for j in (0, 9):  # right, left: force, point, torque triples
            f, p, m = v[j:j + 3], v[j + 3:j + 6], v[j + 6:j + 9]
            if kind == "mm":
                p = [1000 * x for x in p]
            elif kind == "z_up":
                f, p, m = ([x, -z, y] for x, y, z in (f, p, m))
            elif kind == "zero":
                f, p, m = [0.0] * 3, [0.0] * 3, [0.0] * 3
            elif kind == "elsewhere":
                p = [p[0] + 1.0, p[1], p[2]]
            v[j:j + 9] = [*f, *p, *m]
        rows.append([t, *v])
    return storage(rows, labels.split("\t")[1:], "no", name="grf")


def grf_two_plates() -> tuple[str, str]:
    """The loads of :func:`grf` with the right foot's on two plates (a quarter of the weight each,
    under the heel and under the forefoot): summed, they are the right foot's of ``grf.mot``."""
    cols = []
    for s in ("r", "r2", "l"):
        cols += [f"ground_force_{s}_v{a}" for a in "xyz"] + [f"ground_force_{s}_p{a}" for a in "xyz"] + \
                [f"ground_torque_{s}_{a}" for a in "xyz"]
    rows = []
    for i in range(FRAMES):
        t = i / RATE
        x = pose(t)["pelvis_tx"] + 0.05
        row = [t]
        for z, dx, fy in ((0.08, -0.04, 89.25), (0.08, 0.04, 89.25), (-0.08, 0.0, 178.5)):
            row += [0.0, fy, 0.0, x + dx, 0.0, z, 0.0, 0.0, 0.0]
        rows.append(row)
    data = storage(rows, cols, "no", name="grf")
    forces = "".join(
        f'\t\t\t<ExternalForce name="{name}">\n\t\t\t\t<applied_to_body>{body}</applied_to_body>\n'
        '\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>\n'
        '\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>\n'
        f'\t\t\t\t<force_identifier>ground_force_{s}_v</force_identifier>\n'
        f'\t\t\t\t<point_identifier>ground_force_{s}_p</point_identifier>\n'
        f'\t\t\t\t<torque_identifier>ground_torque_{s}_</torque_identifier>\n\t\t\t</ExternalForce>\n'
        for name, body, s in (("right_heel", "calcn_r", "r"), ("right_fore", "calcn_r", "r2"), ("left", "calcn_l", "l")))
    return data, forces


def loads_xml(forces: str, datafile: str) -> str:
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n'
            '\t<ExternalLoads name="loads">\n\t\t<objects>\n' + forces + '\t\t</objects>\n\t\t<groups />\n'
            f'\t\t<datafile>{datafile}</datafile>\n\t</ExternalLoads>\n</OpenSimDocument>\n')


NO_FEET_URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"><inertial><mass value="2"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="upper_arm"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper_arm"/>
    <origin xyz="0 0.2 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="10"/></joint>
</robot>
"""


def files() -> dict[str, str | bytes]:
    good = motion()
    n_head = 7  # header lines before the labels (name, version, nRows, nColumns, inDegrees, endheader) + labels
    first_row = n_head + 1
    out: dict[str, str | bytes] = {
        "tiny_biped.osim": biped_osim(True),
        "valid.mot": good,
        # --- malformed storage files
        "empty.mot": "",
        "blank.mot": "\n   \n\t\n",
        "header_only.mot": "Coordinates\nversion=1\nnRows=40\nnColumns=13\ninDegrees=yes\nendheader\n",
        "labels_only.mot": "\n".join(good.split("\n")[:n_head]) + "\n",
        "no_endheader.mot": good.replace("endheader\n", ""),
        "truncated_row.mot": good.rstrip("\n").rsplit("\t", 5)[0] + "\n",
        "non_numeric.mot": _cell(good, first_row + 10, 8, "abc"),
        "nan_cell.mot": _cell(good, first_row + 5, 8, "NaN"),
        "inf_cell.mot": _cell(good, first_row + 7, 4, "-inf"),
        "binary.bin.mot": bytes(range(256)) * 4,
        "bad_indegrees.mot": good.replace("inDegrees=yes", "inDegrees=maybe"),
        "time_not_first.mot": good.replace("time\tpelvis_list", "pelvis_list\ttime", 1),
        "duplicated_column.mot": good.replace("knee_angle_l", "knee_angle_r"),
        "duplicated_time.mot": _cell(good, first_row + 12, 0, _fmt(11 / RATE)),
        "decreasing_time.mot": _cell(good, first_row + 12, 0, _fmt(10.5 / RATE)),
        # --- coordinates
        "missing_some_coordinates.mot": motion(columns=COORDS[:-3]),
        "no_model_coordinates.mot": motion(columns=("emg_1", "marker_x"), extra={"emg_1": math.sin, "marker_x": math.cos}),
        "extra_columns.mot": motion(columns=COORDS + ("emg_1", "marker_x"),
                                    extra={"emg_1": math.sin, "marker_x": math.cos}),
        # --- sampling and length
        "uneven_sampling.mot": motion(times=[(i + 0.3 * math.sin(i)) / RATE for i in range(FRAMES)]),
        "too_short_for_spline.mot": motion(times=[i / RATE for i in range(4)]),
        "too_short_for_filter.mot": motion(times=[i / RATE for i in range(8)]),
        # --- units
        "degrees_says_radians.mot": motion(in_degrees="no", extra={"knee_angle_r": lambda t: -60 + 20 * t}),
        "small_degrees_says_radians.mot": motion(in_degrees="no"),
        "radians_says_degrees.mot": motion(degrees=False, in_degrees="yes"),
        "outside_ranges.mot": motion(extra={"knee_angle_r": lambda t: 20 + 10 * t}),
        # --- models
        "not_xml.urdf": "this is not XML <robot\n",
        "not_a_robot.urdf": '<?xml version="1.0"?>\n<notrobot name="x"><link name="a"/></notrobot>\n',
        "no_feet.urdf": NO_FEET_URDF,
        "no_feet.osim": biped_osim(False),
        "not_xml.osim": "<OpenSimDocument Version=\"40000\"><Model name=\"x\">\n",
        "bad_number.osim": biped_osim(True).replace("<mass>8.0</mass>", "<mass>eight</mass>", 1),
    }
    out["nan_origin.urdf"] = NO_FEET_URDF.replace('<origin xyz="0 0.2 0"/>', '<origin xyz="0 nan 0"/>')
    data, forces = grf()
    out["grf.mot"] = data
    out["loads.xml"] = loads_xml(forces, "grf.mot")
    _, bad_forces = grf(("foot_right", "foot_left"))
    out["loads_unknown_body.xml"] = loads_xml(bad_forces, "grf.mot")
    short, _ = grf(frames=FRAMES // 2)
    out["grf_short.mot"] = short
    out["loads_short.xml"] = loads_xml(forces, "grf_short.mot")
    out["loads_not_xml.xml"] = "<OpenSimDocument><ExternalLoads>\n<objects>\n"
    out["loads_missing_datafile.xml"] = loads_xml(forces, "no_such_grf.mot")
    out["loads_missing_columns.xml"] = loads_xml(forces.replace("ground_torque_l_", "ground_moment_l_"), "grf.mot")
    # --- implausible inputs (issue 13)
    two, two_forces = grf_two_plates()
    out["grf_two_plates.mot"] = two
    out["loads_two_plates.xml"] = loads_xml(two_forces, "grf_two_plates.mot")
    # --- measured loads that do not fit the motion (issue 20)
    for kind in ("mm", "z_up", "zero", "elsewhere"):
        out[f"grf_{kind}.mot"] = grf_mixed_up(kind)
        out[f"loads_{kind}.xml"] = loads_xml(forces, f"grf_{kind}.mot")
    out["loads_disabled.xml"] = loads_xml(forces.replace("\t\t\t\t<applied_to_body>",
                                                         "\t\t\t\t<isDisabled>true</isDisabled>\n\t\t\t\t<applied_to_body>"),
                                          "grf.mot")
    out["cell_1e300.mot"] = _cell(good, first_row + 9, 8, "1e300")
    sway = {k: (lambda t, k=k: 1000 * pose(t)[k]) for k in ("pelvis_tx", "pelvis_ty", "pelvis_tz")}
    out["pelvis_mm.mot"] = motion(extra=sway)
    out["box_offset.mot"] = motion(extra={"pelvis_ty": lambda t: pose(t)["pelvis_ty"] + 0.34})
    out["zero_mass.osim"] = re.sub(r"<mass>[^<]*</mass>", "<mass>0</mass>", biped_osim(True))
    out["weights_string.json"] = '{"weights": "knee_angle_r=2"}\n'
    out["exo_bad_body.toml"] = ('name = "exo on a body the biped lacks"\n\n[[link]]\nname = "belt"\nbody = "torso"\n'
                                'mass = 3.0\ncom = [0.0, 0.0, 0.0]\ninertia = [0.01, 0.01, 0.01]\n')
    out["exo_good.toml"] = ('name = "pelvis belt"\n\n[[link]]\nname = "belt"\nbody = "pelvis"\n'
                            'mass = 4.6\ncom = [-0.1, 0.0, 0.0]\ninertia = [0.01, 0.01, 0.01]\n')
    return out


def main() -> None:
    for name, content in files().items():
        path = HERE / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    print(f"wrote {len(files())} files to {HERE}")


if __name__ == "__main__":
    main()
