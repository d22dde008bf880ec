"""Bad input on the command line: every corpus case (tests/corpus/README.md) through ``python -m cfmest.app.cli``.

Each case runs in its own process, as a user would run it; the processes run in
parallel once per session and each test checks one of them. For an error: exit
status 2, exactly one line on stderr besides warnings, naming the file and the
problem, no traceback, no output. For a legitimate input: exit status 0, the
outputs, and only the expected warnings (one line each).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from cfmest.osim.storage import read_storage, write_storage
from conftest import GAIT, need

LEDGER = ".cfmest-files.json"  #: cfmest.osim.storage.LEDGER, the list of files cfmest wrote in a folder
CORPUS = Path(__file__).parent / "corpus"
MODEL = "{C}/tiny_biped.osim"
WARNING = "cfmest: warning:"


@dataclass(frozen=True)
class Case:
    """One command line. ``argv`` may hold ``{C}`` (corpus folder) and ``{OUT}`` (output folder)."""

    id: str
    argv: tuple[str, ...]
    culprit: str = ""  #: basename the error must name ("" for an ok case)
    says: tuple[str, ...] = ()  #: fragments of the error line (case-insensitive)
    warns: tuple[tuple[str, ...], ...] = ()  #: for ok cases: each warning line expected, by fragments
    outputs: tuple[str, ...] = ()  #: for ok cases: files expected in OUT

    @property
    def ok(self) -> bool:
        return not self.culprit


EST_OUT = ("_cfm.mot", "_cfm.xml", "_id.sto", "_id_per_kg.sto", "_id_bwh.sto", "_states.csv", "_grf.csv", "_events.csv",
           "_summary.json")


def estimate_error(motion, *says, extra=(), model=MODEL, culprit=None, name=None):
    return Case(name or f"estimate-{motion}", ("estimate", model, f"{{C}}/{motion}", "-o", "{OUT}", "--no-plots", *extra),
                culprit or motion, says)


def estimate_ok(motion, *warns, extra=(), name=None):
    stem = motion.rsplit(".", 1)[0]
    return Case(name or f"estimate-{motion}", ("estimate", MODEL, f"{{C}}/{motion}", "-o", "{OUT}", "--no-plots", *extra),
                warns=tuple(warns), outputs=tuple(stem + s for s in EST_OUT))


def id_error(motion, *says, loads=None, culprit=None):
    extra = ("--loads", f"{{C}}/{loads}") if loads else ()
    return Case(f"id-{motion}-{loads}", ("id", MODEL, f"{{C}}/{motion}", "-o", "{OUT}", *extra), culprit or motion, says)


def model_error(model, *says, command="estimate"):
    if command == "convert":
        return Case(f"convert-{model}", ("convert", f"{{C}}/{model}", "-o", "{OUT}/model.urdf"), model, says)
    return Case(f"estimate-{model}", ("estimate", f"{{C}}/{model}", "{C}/valid.mot", "-o", "{OUT}", "--no-plots"), model, says)


CASES = [
    # ---- storage files
    estimate_error("empty.mot", "empty file"),
    estimate_error("blank.mot", "empty file"),
    estimate_error("header_only.mot", "no column labels"),
    estimate_error("labels_only.mot", "no data rows"),
    estimate_error("no_endheader.mot", "no 'endheader' line"),
    estimate_error("truncated_row.mot", "truncated_row.mot:47:", "row has 10 values", "15 column labels"),
    estimate_error("non_numeric.mot", "non_numeric.mot:18:", "non-numeric value 'abc'", "column 'hip_adduction_r'"),
    estimate_error("nan_cell.mot", "non-finite value 'nan'", "nan and infinity are not allowed"),
    estimate_error("inf_cell.mot", "non-finite value '-inf'"),
    estimate_error("binary.bin.mot", "binary data"),
    estimate_error("bad_indegrees.mot", "indegrees must be 'yes' or 'no'"),
    estimate_error("time_not_first.mot", "first column must be 'time'"),
    estimate_error("duplicated_column.mot", "duplicated column label 'knee_angle_r'"),
    estimate_error("duplicated_time.mot", "duplicated time", "strictly increasing"),
    estimate_error("decreasing_time.mot", "decreasing time", "strictly increasing"),
    estimate_error("no_model_coordinates.mot", "none of the model's coordinates", "emg_1"),
    estimate_error("too_short_for_spline.mot", "at least 6 samples, got 4"),
    estimate_error("too_short_for_filter.mot", "butter", "at least 13 samples, got 8", extra=("--filter", "butter"),
                   name="estimate-too_short_for_filter.mot-butter"),
    estimate_error("degrees_says_radians.mot", "knee_angle_r", "implausible in radians", "indegrees=no"),
    estimate_error("small_degrees_says_radians.mot", "outside the model's range", "read as degrees", "indegrees=no"),
    # ---- legitimate inputs, warnings at most
    Case("estimate-valid.mot-plots", ("estimate", MODEL, "{C}/valid.mot", "-o", "{OUT}", "--measured", "{C}/loads.xml"),
         outputs=tuple("valid" + s for s in EST_OUT + ("_cfm.png", "_energy.png", "_stance.png", "_cop.png",
                                                                 "_moments.png"))),
    estimate_error("missing_some_coordinates.mot", "lacks 3 coordinate(s)", "hip_adduction_l", "knee_angle_l",
                   "ankle_angle_l", "--allow-missing-coordinates"),
    estimate_ok("missing_some_coordinates.mot", ("missing_some_coordinates.mot", "held at their defaults",
                                                 "hip_adduction_l", "knee_angle_l", "ankle_angle_l"),
                extra=("--allow-missing-coordinates",), name="estimate-missing_some_coordinates.mot-allowed"),
    id_error("missing_some_coordinates.mot", "lacks 3 coordinate(s)", "--allow-missing-coordinates"),
    estimate_ok("extra_columns.mot", ("extra_columns.mot", "not coordinates of the model", "emg_1", "marker_x")),
    estimate_ok("uneven_sampling.mot", ("uneven_sampling.mot", "not uniform", "resampling")),
    # 8 frames filtered at 6 Hz: the filter's edge effects dominate the accelerations, and the frames say so
    estimate_ok("too_short_for_filter.mot", ("too_short_for_filter.mot", "flagged as implausible", "other_contact")),
    # read as degrees, a rigid body gliding at 1 m/s: the filter's end effect on pelvis_tx puts the last
    # frames' CoP 6-10 cm ahead of the toes, and they are flagged
    estimate_ok("radians_says_degrees.mot", ("radians_says_degrees.mot", "indegrees=no"),
                ("radians_says_degrees.mot", "3 of 40 frames flagged", "other_contact")),
    estimate_ok("outside_ranges.mot", ("outside_ranges.mot", "coordinate ranges", "knee_angle_r"),
                ("never flat", "whole sole")),  # its ramped knee keeps a foot off flat: said, not silent (issue 21)
    Case("id-valid.mot", ("id", MODEL, "{C}/valid.mot", "-o", "{OUT}", "--loads", "{C}/loads.xml"), outputs=("valid_inverse_dynamics.sto", "valid_inverse_dynamics.json")),
    Case("id-loads_short.xml", ("id", MODEL, "{C}/valid.mot", "-o", "{OUT}", "--loads", "{C}/loads_short.xml"),
         warns=(("loads_short.xml", "no load is applied outside"),), outputs=("valid_inverse_dynamics.sto", "valid_inverse_dynamics.json")),
    Case("convert-tiny_biped.osim", ("convert", MODEL, "-o", "{OUT}/tiny.urdf"), outputs=("tiny.urdf", "tiny.cfmest.json")),
    # ---- inverse dynamics on a bad motion (more of them in-process: test_id_on_bad_motions)
    id_error("nan_cell.mot", "non-finite value"),
    # ---- models
    model_error("not_xml.urdf", "not a valid urdf", "not xml"),
    model_error("not_a_robot.urdf", "root element is <notrobot>"),
    model_error("no_feet.urdf", "cannot identify the left and right foot body"),
    model_error("nan_origin.urdf", "not a valid urdf", "nan"),
    model_error("no_feet.osim", "cannot estimate foot loads", "cannot identify the left and right foot body", "--feet"),
    estimate_error("valid.mot", "the left foot 'calcn_x' is not a body of the model", "femur_r",
                   extra=("--feet", "calcn_x,calcn_r"), model="{C}/tiny_biped.osim", culprit="tiny_biped.osim",
                   name="estimate-feet-unknown-body"),
    estimate_error("valid.mot", "foot body 'paddle_l' has no markers", extra=("--feet", "paddle_l,paddle_r"),
                   model="{C}/no_feet.osim", culprit="no_feet.osim", name="estimate-feet-without-geometry"),
    model_error("not_xml.osim", "not a valid xml model file"),
    model_error("bad_number.osim", "mass of body 'femur_r' is not a number", "'eight'"),
    Case("convert-no_feet.osim", ("convert", "{C}/no_feet.osim", "-o", "{OUT}/model.urdf"),
         warns=(("no_feet.osim", "no feet", "inverse dynamics", "--feet"),), outputs=("model.urdf", "model.cfmest.json")),
    Case("id-no_feet.osim", ("id", "{C}/no_feet.osim", "{C}/valid.mot", "-o", "{OUT}"), outputs=("valid_inverse_dynamics.sto", "valid_inverse_dynamics.json")),
    model_error("not_xml.osim", "not a valid xml model file", command="convert"),
    model_error("bad_number.osim", "'eight'", command="convert"),
    model_error("not_xml.urdf", "not a valid xml model file", command="convert"),
    # ---- loads
    estimate_error("valid.mot", "externalforce 'right'", "'foot_right'", "model does not have", "loads_unknown_body.xml:5:",
                   extra=("--measured", "{C}/loads_unknown_body.xml"), culprit="loads_unknown_body.xml",
                   name="estimate-loads_unknown_body.xml"),
    id_error("valid.mot", "'foot_right'", "model does not have", loads="loads_unknown_body.xml", culprit="loads_unknown_body.xml"),
    estimate_error("valid.mot", "malformed xml", extra=("--measured", "{C}/loads_not_xml.xml"), culprit="loads_not_xml.xml",
                   name="estimate-loads_not_xml.xml"),
    id_error("valid.mot", "malformed xml", loads="loads_not_xml.xml", culprit="loads_not_xml.xml"),
    estimate_error("valid.mot", "datafile 'no_such_grf.mot' not found", extra=("--measured", "{C}/loads_missing_datafile.xml"),
                   culprit="loads_missing_datafile.xml", name="estimate-loads_missing_datafile.xml"),
    id_error("valid.mot", "not found", loads="loads_missing_datafile.xml", culprit="loads_missing_datafile.xml"),
    estimate_error("valid.mot", "ground_moment_l_x", "missing", extra=("--measured", "{C}/loads_missing_columns.xml"),
                   culprit="loads_missing_columns.xml", name="estimate-loads_missing_columns.xml"),
    estimate_error("valid.mot", "outside the measured record", "refusing to extrapolate",
                   extra=("--measured", "{C}/loads_short.xml"), culprit="loads_short.xml", name="estimate-loads_short.xml"),
    # ---- implausible inputs (issue 13; more in tests/test_plausibility.py)
    estimate_error("cell_1e300.mot", "'hip_adduction_r' is 1e+300", "beyond any physical value"),
    estimate_error("pelvis_mm.mot", "'pelvis_tx'", "exceeds 15 m/s", "millimetres"),
    model_error("zero_mass.osim", "total mass 0 kg", "outside 1 to 1000 kg"),
    estimate_error("valid.mot", "'weights' entry must be a mapping", extra=("--weights", "{C}/weights_string.json"),
                   culprit="weights_string.json", name="estimate-weights_string.json"),
    estimate_ok("box_offset.mot", ("box_offset.mot", "never come within 0.1 m", "using the ground at 0.309 m")),
    Case("estimate-loads_two_plates.xml", ("estimate", MODEL, "{C}/valid.mot", "-o", "{OUT}", "--no-plots", "--measured",
                                           "{C}/loads_two_plates.xml"), outputs=tuple("valid" + s for s in EST_OUT)),
    Case("estimate-grf.mot", ("estimate", MODEL, "{C}/valid.mot", "-o", "{OUT}", "--no-plots", "--measured", "{C}/grf.mot"),
         warns=(("grf.mot", "plates assigned", "-> right", "-> left"),), outputs=tuple("valid" + s for s in EST_OUT)),
    # ---- measured loads that do not fit the motion (issue 20; the walk1 cases in tests/test_loads_fit.py)
    *[c for kind, says in (("mm", "they are in millimetres"), ("z_up", "not up the model's +y axis"),
                           ("zero", "the loads carry nothing"), ("elsewhere", "do not match the feet of the motion"),
                           ("disabled", "no enabled force"))
      for c in (id_error("valid.mot", says, loads=f"loads_{kind}.xml", culprit=f"loads_{kind}.xml"),
                estimate_error("valid.mot", says, extra=("--measured", f"{{C}}/loads_{kind}.xml"),
                               culprit=f"loads_{kind}.xml", name=f"estimate-loads_{kind}.xml"))],
    Case("convert-exo_bad_body.toml", ("convert", MODEL, "-o", "{OUT}/t.urdf", "--exo", "{C}/exo_bad_body.toml"),
         "exo_bad_body.toml", ("'torso'", "not a link")),
]


# ---------------------------------------------------------------------------------------------- running
@dataclass
class Result:
    rc: int
    stdout: str
    stderr: str
    out: Path
    files: list[str] = field(default_factory=list)


def run_cli(argv, out: Path, timeout: float = 120) -> Result:
    args = [a.replace("{C}", str(CORPUS)).replace("{OUT}", str(out)) for a in argv]
    env = {k: v for k, v in os.environ.items() if k != "CFMEST_DEBUG"}
    env["MPLBACKEND"] = "Agg"
    p = subprocess.run([sys.executable, "-m", "cfmest.app.cli", *args], capture_output=True, text=True, env=env,
                       timeout=timeout, cwd=out.parent)
    files = sorted(n for n in os.listdir(out) if n != LEDGER) if out.is_dir() else []  # the ledger: outputs.md
    return Result(p.returncode, p.stdout, p.stderr, out, files)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Every case of CASES, run in parallel processes once."""
    root = tmp_path_factory.mktemp("corpus_runs")
    jobs = {c.id: (c.argv, root / c.id.replace("/", "_")) for c in CASES}
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        futures = {k: pool.submit(run_cli, argv, out) for k, (argv, out) in jobs.items()}
        return {k: f.result() for k, f in futures.items()}


def error_lines(stderr: str) -> list[str]:
    """The lines of stderr that are neither warnings nor progress (a slow stage's plain lines off a terminal)."""
    return [line for line in stderr.splitlines()
            if line.strip() and not line.startswith(WARNING) and not line.startswith("cfmest: progress: ")]


def warning_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith(WARNING)]


def check_error(r: Result, culprit: str, says=()):
    """Exit 2, one line naming ``culprit`` and saying ``says``, no traceback, no output."""
    assert "Traceback" not in r.stderr, r.stderr
    lines = error_lines(r.stderr)
    assert len(lines) == 1, r.stderr
    line = lines[0]
    assert line.startswith("cfmest: error: "), line
    assert culprit in line, f"{culprit!r} not named in {line!r}"
    for s in says:
        assert s.lower() in line.lower(), f"{s!r} not in {line!r}"
    assert r.rc == 2, (r.rc, r.stderr)
    assert r.stdout == "", r.stdout
    assert r.files == [], f"partial output {r.files}"


def test_corpus_is_documented():
    """Every corpus file has its line in the README, and every case's files exist."""
    readme = (CORPUS / "README.md").read_text()
    for f in sorted(CORPUS.iterdir()):
        if f.is_file() and f.name != "README.md" and not f.name.startswith("."):
            assert f"| `{f.name}` |" in readme, f"{f.name} is not described in tests/corpus/README.md"
    for c in CASES:
        for a in c.argv:
            if a.startswith("{C}/"):
                assert (CORPUS / a[4:]).is_file(), a


def test_python_dash_m_runs_the_cli():
    p = subprocess.run([sys.executable, "-m", "cfmest.app.cli", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "estimate" in p.stdout and p.stderr == ""


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_corpus_case(case: Case, results):
    r = results[case.id]
    if not case.ok:
        check_error(r, case.culprit, case.says)
        return
    assert "Traceback" not in r.stderr, r.stderr
    assert r.rc == 0, r.stderr
    assert error_lines(r.stderr) == [], r.stderr
    got = warning_lines(r.stderr)
    assert len(got) == len(case.warns), got
    for frags in case.warns:
        assert any(all(f.lower() in line.lower() for f in frags) for line in got), (frags, got)
    assert sorted(r.files) == sorted(case.outputs), r.files
    for name in r.files:
        if name.endswith((".mot", ".sto")):
            t = read_storage(r.out / name)
            assert len(t) > 0 and np.isfinite(t.data).all()
        if name.endswith(".json"):  # strict JSON: no NaN / Infinity tokens
            import json

            def refuse(token, name=name):
                raise AssertionError(f"{name}: non-standard JSON token {token}")
            d = json.loads((r.out / name).read_text(), parse_constant=refuse)
            if name.endswith("_summary.json"):
                assert "flags" in d and "ground" in d
        assert not name.startswith("."), f"temporary file left: {name}"


ID_BAD_MOTIONS = [id_error("truncated_row.mot", "row has 10 values"), id_error("duplicated_time.mot", "duplicated time"),
                  id_error("degrees_says_radians.mot", "implausible in radians"),
                  id_error("small_degrees_says_radians.mot", "read as degrees"),
                  id_error("no_model_coordinates.mot", "none of the model's coordinates"),
                  id_error("too_short_for_spline.mot", "at least 6 samples"),
                  id_error("too_short_for_filter.mot", "at least 13 samples", culprit="too_short_for_filter.mot")]


@pytest.mark.parametrize("case", ID_BAD_MOTIONS, ids=[c.id for c in ID_BAD_MOTIONS])
def test_id_on_bad_motions(case, tmp_path, capsys):
    """The same checks as the subprocess cases, through ``cfmest.app.cli.main`` in this process (cheaper)."""
    from cfmest.app.cli import main

    out = tmp_path / "out"
    argv = [a.replace("{C}", str(CORPUS)).replace("{OUT}", str(out)) for a in case.argv]
    if "too_short_for_filter" in case.id:
        argv += ["--filter", "butter"]
    rc = main(argv)
    cap = capsys.readouterr()
    check_error(Result(rc, cap.out, cap.err, out, sorted(os.listdir(out)) if out.exists() else []),
                case.culprit, case.says)


def test_valid_outputs_are_complete(results):
    r = results["estimate-valid.mot-plots"]
    t = read_storage(r.out / "valid_cfm.mot")
    assert len(t) == 40
    states = (r.out / "valid_states.csv").read_text().splitlines()
    assert len(states) == 41
    first = states[1].split(",")
    float(first[0])  # plain numbers, no numpy reprs
    assert "np." not in "".join(states)


# ---------------------------------------------------------------------------------------------- output folder
def test_output_folder_is_a_file(tmp_path):
    target = tmp_path / "taken"
    target.write_text("keep me\n")
    r = run_cli(("estimate", MODEL, "{C}/valid.mot", "-o", str(target), "--no-plots"), tmp_path / "none")
    check_error(r, "taken", ["existing file"])
    assert target.read_text() == "keep me\n"
    r = run_cli(("estimate", MODEL, "{C}/valid.mot", "-o", str(target / "sub"), "--no-plots"), tmp_path / "none")
    check_error(r, "taken", ["output folder"])
    r = run_cli(("id", MODEL, "{C}/valid.mot", "-o", str(target)), tmp_path / "none")
    check_error(r, "taken", ["existing file"])
    assert sorted(os.listdir(tmp_path)) == ["taken"]


def _make_unwritable(folder: Path) -> bool:
    """Make ``folder`` unwritable, even for root when possible (immutable attribute); False if impossible."""
    folder.chmod(0o555)
    probe = folder / ".probe"
    try:
        probe.write_text("")
    except OSError:
        return True
    probe.unlink()
    if shutil.which("chattr"):
        subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
        try:
            probe.write_text("")
        except OSError:
            return True
        probe.unlink()
    return False


def _restore(folder: Path):
    if shutil.which("chattr"):
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    folder.chmod(0o755)


def test_output_folder_not_writable(tmp_path):
    out = tmp_path / "locked"
    out.mkdir()
    if not _make_unwritable(out):
        _restore(out)
        pytest.skip("cannot make a folder unwritable here")
    try:
        r = run_cli(("estimate", MODEL, "{C}/valid.mot", "-o", str(out), "--no-plots"), out)
        check_error(r, "locked", ["cannot write"])
        r = run_cli(("id", MODEL, "{C}/valid.mot", "-o", str(out)), out)
        check_error(r, "locked", ["cannot write"])
        r = run_cli(("estimate", MODEL, "{C}/valid.mot", "-o", str(out / "sub"), "--no-plots"), out)
        check_error(r, "sub", ["output folder"])
    finally:
        _restore(out)


@pytest.mark.parametrize("fail_at, fresh", [(1, True), (4, True), (5, False)])
def test_failure_while_writing_leaves_nothing(tmp_path, monkeypatch, capsys, fail_at, fresh):
    """A write that fails part-way (disk full...) leaves neither the files already written nor temporaries."""
    from cfmest.osim import storage as io
    from cfmest.app.cli import main

    real = io._atomic_write_bytes
    calls = []

    def flaky(path, payload):
        calls.append(path)
        if len(calls) == fail_at:
            raise io.InputError("cannot write file: No space left on device", path=path)
        real(path, payload)

    monkeypatch.setattr(io, "_atomic_write_bytes", flaky)
    out = tmp_path / "out"
    if not fresh:
        out.mkdir()
        (out / "earlier.txt").write_text("x")
    rc = main(["estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "-o", str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert len(calls) == fail_at  # five text outputs: .mot, .xml, _id.sto, .csv, .json
    assert rc == 2 and len(error_lines(err)) == 1 and "No space left" in err, err
    assert ".partial" not in err and str(out) in err, err
    left = sorted(os.listdir(out)) if out.exists() else []
    assert left == ([] if fresh else ["earlier.txt"]), left


def test_failure_saving_a_figure_leaves_nothing(tmp_path, monkeypatch, capsys):
    from cfmest.app import outputs
    from cfmest.app.cli import main

    def broken(path, png):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(outputs, "_write_png", broken)
    out = tmp_path / "out"
    rc = main(["estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "No space left" in err and len(error_lines(err)) == 1, err
    assert not out.exists()


# ---------------------------------------------------------------------------------------------- real data
def test_units_detection_on_a_real_walk(tmp_path):
    """The units rules on subject01's walk: degrees ok, radians ok when said, each mislabelling caught."""
    from cfmest.model.model import Model
    from cfmest.motion.motion import coordinates_from_table
    from cfmest.errors import InputError

    model = Model.from_osim(need(f"{GAIT}/subject01_simbody_adjusted.osim"))
    deg = read_storage(need(f"{GAIT}/subject01_walk1_ik.mot"))
    rot = [n for n in deg.columns if model.cmap.motion_types[model.cmap.index(n)] == "rotational"]
    rad_data = np.array(deg.data)
    for n in rot:
        k = deg.columns.index(n)
        rad_data[:, k] = np.deg2rad(rad_data[:, k])
    from dataclasses import replace

    def variant(data, in_degrees, name):
        p = tmp_path / name
        write_storage(p, replace(deg, data=data, in_degrees=in_degrees, path=None))
        return read_storage(p)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c_deg = coordinates_from_table(model, deg)
        c_rad = coordinates_from_table(model, variant(rad_data, False, "rad.mot"))
    np.testing.assert_allclose(c_deg, c_rad, atol=1e-12)
    with pytest.raises(InputError, match="look like degrees") as exc:
        coordinates_from_table(model, variant(deg.data, False, "deg_says_rad.mot"))
    assert "deg_says_rad.mot" in str(exc.value)
    with pytest.warns(UserWarning, match="inDegrees=no"):
        coordinates_from_table(model, variant(rad_data, True, "rad_says_deg.mot"))


# ---------------------------------------------------------------------------------------------- other commands
def test_calibrate_refuses_loads_on_unknown_bodies(tmp_path, capsys):
    from cfmest.app.cli import main

    out = tmp_path / "out"
    rc = main(["calibrate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "--measured",
               str(CORPUS / "loads_unknown_body.xml"), "-o", str(out)])
    cap = capsys.readouterr()
    check_error(Result(rc, cap.out, cap.err, out, []), "loads_unknown_body.xml", ["'foot_right'"])
    assert not out.exists()


def test_internal_error_is_one_line_unless_debugging(tmp_path, monkeypatch, capsys):
    """A bug (an exception that is not a CfmestError) is one line and status 3; CFMEST_DEBUG=1 shows the traceback."""
    from cfmest.app import pipeline
    from cfmest.app.cli import main

    def broken(*args, **kwargs):
        raise ZeroDivisionError("division by zero\nsecond line")

    monkeypatch.setattr(pipeline, "run_estimation", broken)
    argv = ["estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "-o", str(tmp_path / "o")]
    monkeypatch.delenv("CFMEST_DEBUG", raising=False)
    assert main(argv) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cfmest: internal error: ZeroDivisionError") and "CFMEST_DEBUG" in err[0]
    monkeypatch.setenv("CFMEST_DEBUG", "1")
    with pytest.raises(ZeroDivisionError):
        main(argv)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option", [["--grid", "2"], ["--grid", "x"], ["--cutoff", "nan"], ["--flight-force", "inf"],
                                    ["--cutoff", "-6"], ["--filter-order", "50"], ["--filter-order", "0"],
                                    ["--flight-force", "-100"], ["--ground-height", "nan"]])
def test_bad_options_are_usage_errors(option, tmp_path):
    """argparse's usual report (usage, then ``cfmest estimate: error: argument ...``), never a traceback."""
    r = run_cli(("estimate", MODEL, "{C}/valid.mot", "-o", "{OUT}", *option), tmp_path / "out")
    last = r.stderr.strip().splitlines()[-1]
    assert r.rc == 2 and "Traceback" not in r.stderr and last.startswith("cfmest estimate: error: argument "), r.stderr
    assert option[0] in last and r.files == []
