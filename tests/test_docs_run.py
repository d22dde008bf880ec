"""Every command and code block of the documentation runs (issue 20).

Collected from README.md and docs/*.md:

* every shell line starting with ``cfmest`` in a code block (fenced, or indented as in the README),
  ``&&``-joined parts included;
* every inline code span that is a ``cfmest`` command with options (``cfmest estimate MODEL MOTION
  -o OUT``, option forms such as ``cfmest estimate --mode contact|paper``), each ``a|b`` alternative
  (a span without options, ``cfmest estimate MODEL MOTION``, names a command in prose);
* ``cfmest --help`` and every ``cfmest <command> --help``;
* every ```python block.

The documents' file names are replaced by the public gait2354 subject01 files through the explicit
:data:`FILES` table, and the folders they name (an OpenCap session, a dataset folder, a manifest)
are built in tmp from those files (links, never copies into the project). Each command runs in a
folder of its own (``cfmest.app.cli.main`` in this process: the compiled kernel loads once) and must
exit 0 and write the files the documentation says it writes (:func:`expected`). The two quick-start
install commands (``pip install ...``) are not run here: CI runs them.
"""
from __future__ import annotations

import contextlib
import io
import itertools
import json
import re
import shlex
from pathlib import Path

import pytest

from conftest import GAIT, need

ROOT = Path(__file__).resolve().parents[1]
DOCS = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
SHELL = {"", "bash", "sh", "shell", "console"}  #: fenced blocks whose lines are shell commands
#: python blocks run by another test (document name, first words of the block) and where
ELSEWHERE = {("tutorial.md", "from pathlib import Path"): "tests/test_opencap.py::test_the_tutorial_runs_on_a_session"}

#: the documents' names for files → the shared data (GAIT/...) or the checkout (ROOT/...)
FILES = {
    "subject01.osim": f"{GAIT}/subject01_simbody.osim",
    "MODEL": f"{GAIT}/subject01_simbody.osim",
    "subject01_simbody.osim": f"{GAIT}/subject01_simbody.osim",
    "subject01_simbody_adjusted.osim": f"{GAIT}/subject01_simbody_adjusted.osim",
    "subject01_walk1_ik.mot": f"{GAIT}/subject01_walk1_ik.mot",
    "walk_ik.mot": f"{GAIT}/subject01_walk1_ik.mot",
    "MOTION": f"{GAIT}/subject01_walk1_ik.mot",
    "walk_rra.sto": f"{GAIT}/subject01_walk1_RRA_Kinematics_q.sto",
    "subject01_walk1_RRA_full_Kinematics_q.sto": f"{GAIT}/subject01_walk1_RRA_full_Kinematics_q.sto",
    "walk_grf.xml": f"{GAIT}/subject01_walk1_grf.xml",
    "subject01_walk1_grf.xml": f"{GAIT}/subject01_walk1_grf.xml",
    "LOADS.xml": f"{GAIT}/subject01_walk1_grf.xml",
    "LOADS": f"{GAIT}/subject01_walk1_grf.xml",
    # split mode distributes the sum of every force in the file: the two plates summed are the wrench
    # one plate under both feet would have recorded (docs/comparison.md)
    "plate.xml": f"{GAIT}/subject01_walk1_grf.xml",
    "examples/exo_example.toml": "ROOT/examples/exo_example.toml",
}
#: folders and files the test builds (see :func:`inputs`)
BUILT = {"MySession": "session", "SESSION": "session", "DATA/": "data", "DATA": "data", "trials.csv": "manifest"}
B3D = {"SUBJECT.b3d", "results.b3d"}  #: AddBiomechanics files: run where the b3d extra is installed
#: what ``...`` stands for in a command
ELLIPSIS = {"estimate": "MODEL MOTION -o OUT", "calibrate": "MODEL MOTION --measured LOADS.xml -o OUT"}
#: the arguments a command's option form (``cfmest estimate --mode paper``) is run with
BASE = {"estimate": "MODEL MOTION -o OUT", "id": "MODEL MOTION -o OUT", "convert": "MODEL",
        "calibrate": "MODEL MOTION --measured LOADS.xml -o OUT", "split": "MODEL MOTION --combined LOADS -o OUT",
        "compare": "MODEL MOTION --measured LOADS.xml -o OUT", "batch": "trials.csv -o OUT"}
#: values of options that an option form names without one
VALUES = {"--mjcf": "model_mujoco.xml"}


# ---------------------------------------------------------------------- what the documents hold
def _fenced(text: str):
    """``(language, first line number, lines)`` of each fenced block."""
    out, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = re.match(r"^\s*```(\w*)\s*$", lines[i])
        if m:
            j = next(k for k in range(i + 1, len(lines)) if lines[k].strip().startswith("```"))
            out.append((m.group(1), i + 2, lines[i + 1:j]))
            i = j
        i += 1
    return out


def _outside_fences(text: str):
    """``(line number, line)`` of the lines outside fenced blocks."""
    inside = False
    for n, line in enumerate(text.splitlines(), 1):
        if line.strip().startswith("```"):
            inside = not inside
        elif not inside:
            yield n, line


def shell_lines(doc: Path) -> list[tuple[str, str]]:
    """``(where, command)``: the ``cfmest`` commands of the document's shell code."""
    text = doc.read_text()
    cands = [(f"{doc.name}:{n + k}", line) for lang, n, lines in _fenced(text) if lang in SHELL
             for k, line in enumerate(lines)]
    cands += [(f"{doc.name}:{n}", line) for n, line in _outside_fences(text) if line.startswith("    ")]
    out = []
    for where, line in cands:
        for part in line.split("&&"):
            if part.strip().startswith("cfmest "):
                out.append((where, part.strip()))
    return out


def inline_commands(doc: Path) -> list[tuple[str, str]]:
    """``(where, command)``: inline code spans that are a ``cfmest`` command with arguments."""
    out = []
    for n, line in _outside_fences(doc.read_text()):
        if line.startswith("    "):
            continue
        for span in re.findall(r"`(cfmest [^`]+)`", line):
            if any(w.startswith("-") for w in span.split()):  # "cfmest estimate MODEL MOTION" names a command
                out.append((f"{doc.name}:{n}", span))
    return out


def python_blocks(doc: Path) -> list[tuple[str, str]]:
    return [(f"{doc.name}:{n}", "\n".join(lines)) for lang, n, lines in _fenced(doc.read_text()) if lang == "python"]


def _commands():
    return [c for doc in DOCS for c in (*shell_lines(doc), *inline_commands(doc))]


# ---------------------------------------------------------------------- from a documented line to argv
def _commands_of_parser():
    from cfmest.app.cli import build_parser

    top = build_parser()
    return sorted(next(a for a in top._actions if a.__class__.__name__ == "_SubParsersAction").choices)


def expand(line: str) -> list[list[str]]:
    """The argument lists a documented command stands for (alternatives, ``...``, option forms)."""
    words = shlex.split(line, comments=True)
    assert words[0] == "cfmest", line
    words = words[1:]
    if words[:1] == ["<command>"]:
        return [[c, *words[1:]] for c in _commands_of_parser()]
    out, i = [], 0
    while i < len(words):  # [optional parts] are left out
        if words[i].startswith("["):
            while not words[i].endswith("]"):
                i += 1
        else:
            out.append(words[i])
        i += 1
    words = out
    if "..." in words:
        k = words.index("...")
        words = words[:k] + ELLIPSIS[words[0]].split() + words[k + 1:]
    if len(words) > 1 and words[0] in BASE and words[1].startswith("-") and words[1] not in ("--help", "-h"):
        words = [words[0], *BASE[words[0]].split(), *words[1:]]
    for k in range(len(words) - 1, 0, -1):
        if words[k] in VALUES and (k + 1 == len(words) or words[k + 1].startswith("-")):
            words.insert(k + 1, VALUES[words[k]])
    return [list(w) for w in itertools.product(*[x.split("|") if "|" in x and not x.startswith("-") else [x]
                                                 for x in words])]


def resolve(argv: list[str], inputs: dict) -> list[str]:
    """``argv`` with the documents' file names replaced by the data and the built inputs."""
    out = []
    for w in argv:
        if w in FILES:
            rel = FILES[w]
            out.append(str(ROOT / rel[5:]) if rel.startswith("ROOT/") else str(_mirrored(need(rel), inputs)))
        elif w in BUILT:
            out.append(str(inputs[BUILT[w]]))
        elif w in B3D:
            pytest.importorskip("nimblephysics", reason="the b3d extra")
            out.append(str(need("addbiomechanics-b3d/results.b3d")))
        elif w.startswith("tcp://"):
            out.append(inputs["scheduler"]())
        else:
            out.append(w)
    return out


def _mirrored(path: Path, inputs: dict) -> Path:
    """``path`` as a link in a folder of links to every file of its own folder (so that an ExternalLoads
    file finds its data file beside it): what a command writes beside its input (``cfmest convert``'s
    default URDF) lands in the test's folder, never in the shared data."""
    mirror = inputs["mirror"] / path.parent.name
    if not mirror.is_dir():
        mirror.mkdir(parents=True)
        for f in path.parent.iterdir():  # the inputs a command reads: models, motions, loads and their data
            if f.is_file() and f.suffix.lower() in (".osim", ".mot", ".sto", ".xml", ".trc"):
                (mirror / f.name).symlink_to(f)
    return mirror / path.name


def _option(argv, *names, default=None):
    for k, w in enumerate(argv):
        if w in names and k + 1 < len(argv):
            return argv[k + 1]
        for n in names:
            if w.startswith(n + "="):
                return w.split("=", 1)[1]
    return default


ESTIMATE_FILES = ("_cfm.mot", "_cfm.xml", "_id.sto", "_id_per_kg.sto", "_id_bwh.sto", "_states.csv", "_summary.json",
                  "_grf.csv", "_events.csv")
ESTIMATE_FIGURES = ("_cfm.png", "_energy.png", "_stance.png", "_cop.png")


def _estimate_files(folder: Path, stem: str, argv) -> list[Path]:
    names = list(ESTIMATE_FILES)
    if "--no-plots" not in argv:
        names += ESTIMATE_FIGURES + (("_moments.png",) if _option(argv, "--measured") else ())
    return [folder / (stem + s) for s in names]


def expected(argv: list[str], cwd: Path) -> list[Path]:
    """The files the documentation says the command writes (README "Use", docs/outputs.md, --help)."""
    cmd = argv[0]
    if "--help" in argv or "--version" in argv or cmd == "demo":
        return []
    out = cwd / _option(argv, "-o", "--output", default=".")
    pos = [w for k, w in enumerate(argv[1:], 1) if not w.startswith("-") and not argv[k - 1].startswith("-")]
    if cmd == "convert":
        urdf = cwd / _option(argv, "-o", "--output", default=str(Path(pos[0]).with_suffix(".urdf")))
        mjcf = _option(argv, "--mjcf")
        return [urdf, urdf.with_suffix(".cfmest.json"), *([cwd / mjcf] if mjcf else [])]
    if cmd == "id":
        return [out / f"{Path(pos[1]).stem}_inverse_dynamics.sto"]
    if cmd == "estimate" and Path(pos[0]).is_dir():  # a session: every trial (or --trial) in OUT/<trial>/
        kin = Path(pos[0]) / "OpenSimData" / "Kinematics"
        trials = [_option(argv, "--trial")] if _option(argv, "--trial") else [p.stem for p in kin.glob("*.mot")]
        return [f for t in trials for f in _estimate_files(out / t, t, argv)]
    if cmd == "estimate" and pos[0].endswith(".b3d"):
        return [out]
    if cmd == "estimate":
        return _estimate_files(out, Path(pos[1]).stem, argv)
    if cmd == "calibrate":
        stem = Path(pos[1]).stem
        return [out / f"{stem}_calibration.json", out / f"{stem}_calibration.png"]
    if cmd == "compare":
        modes = _option(argv, "--modes", default="kinematics,split").split(",")
        figs = [] if "--no-plots" in argv else [out / f"comparison_{m}.png" for m in modes]
        return [out / "comparison.md", out / "comparison.json", *figs]
    if cmd == "split":
        stem = Path(pos[1]).stem
        files = [out / f"{stem}_split{s}" for s in ESTIMATE_FILES]
        return files + [out / f"{stem}_split.json"] + ([] if "--no-plots" in argv else [out / f"{stem}_split_cfm.png"])
    if cmd == "batch":
        from cfmest.app.batch import read_table

        table = out / "trials.csv"
        files = [table, out / "timings.csv"]
        if table.exists():
            rows = read_table(table)
            assert rows and all(r["status"] == "done" for r in rows), rows
            files += [out / r["name"] / f"{Path(r['motion']).stem}_cfm.mot" for r in rows]
        return files
    raise AssertionError(f"no expectation for cfmest {cmd}")


# ---------------------------------------------------------------------- the inputs the documents name
@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The OpenCap session folder, the dataset folder (``DATA/<subject>/<model>.osim``,
    ``IK/<trial>_ik.mot`` and ``<trial>_grf.xml`` beside it) and a manifest of one trial, as links
    to the shared data; a Dask scheduler on request."""
    d = tmp_path_factory.mktemp("inputs")
    model, ik = need(FILES["subject01.osim"]), need(FILES["walk_ik.mot"])
    grf_xml, grf_mot = need(FILES["walk_grf.xml"]), need(f"{GAIT}/subject01_walk1_grf.mot")
    session = d / "MySession"
    (session / "OpenSimData" / "Model").mkdir(parents=True)
    (session / "OpenSimData" / "Kinematics").mkdir(parents=True)
    (session / "OpenSimData" / "Model" / "subject01.osim").symlink_to(model)
    for trial in ("walk1", "walk2"):
        (session / "OpenSimData" / "Kinematics" / f"{trial}.mot").symlink_to(ik)
    data = d / "DATA" / "subject01"
    (data / "IK").mkdir(parents=True)
    (data / "subject01.osim").symlink_to(model)
    (data / "IK" / "walk1_ik.mot").symlink_to(ik)
    (data / "IK" / "walk1_grf.xml").symlink_to(grf_xml)
    (data / "IK" / grf_mot.name).symlink_to(grf_mot)  # the data file the ExternalLoads names, beside it
    manifest = d / "trials.csv"
    manifest.write_text(f"model,motion,measured,name\n{model},{ik},{grf_xml},s01/walk1\n")
    stack = contextlib.ExitStack()

    def scheduler():
        distributed = pytest.importorskip("distributed")
        cluster = stack.enter_context(distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                                               dashboard_address=None))  # its worker: threads here
        return cluster.scheduler_address

    with stack:
        yield {"session": session, "data": d / "DATA", "manifest": manifest, "scheduler": scheduler, "mirror": d / "mirror"}


def _run(argv, cwd: Path, monkeypatch) -> tuple[int, str]:
    import tempfile

    from cfmest.app.cli import main

    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(cwd))  # cfmest demo's default output folder: here
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:  # --help, --version
            rc = exc.code
    return rc, err.getvalue() + out.getvalue()[-2000:]


# ---------------------------------------------------------------------- the tests
COMMANDS = _commands()


def test_the_documents_have_commands_and_code():
    """The collection finds what it should (a broken collector would make the test below vacuous)."""
    where = {w.split(":")[0] for w, _ in COMMANDS}
    assert {"README.md", "batch.md", "tutorial.md", "validation.md", "comparison.md"} <= where, where
    assert len(COMMANDS) >= 25, COMMANDS
    assert any(c.startswith("cfmest batch DATA/") for _, c in COMMANDS)
    assert sum(len(python_blocks(d)) for d in DOCS) >= 4


@pytest.mark.parametrize("where, line", COMMANDS, ids=[f"{w} {c[:60]}" for w, c in COMMANDS])
def test_documented_command_runs(where, line, inputs, tmp_path, monkeypatch):
    for k, argv in enumerate(expand(line)):
        argv = resolve(argv, inputs)
        cwd = tmp_path / f"run{k}"
        cwd.mkdir()
        rc, log = _run(argv, cwd, monkeypatch)
        assert rc == 0, f"{where}: {line}\n  -> cfmest {shlex.join(argv)}\n  exit {rc}\n{log}"
        missing = [str(p.relative_to(cwd)) for p in expected(argv, cwd) if not p.exists()]
        assert not missing, f"{where}: {line}: not written: {missing}"


def _python_cases():
    return [(w, code) for d in DOCS for w, code in python_blocks(d)]


def test_every_python_block_is_run():
    """Each block is run by :func:`test_readme_python` / :func:`test_batch_python` or by the test of
    :data:`ELSEWHERE`: a new block must be added to one of them."""
    run_here = {"README.md", "batch.md"}
    for where, code in _python_cases():
        doc = where.split(":")[0]
        first = code.strip().splitlines()[0]
        assert doc in run_here or (doc, first) in ELSEWHERE, f"{where}: python block run by no test"
    assert len(python_blocks(ROOT / "README.md")) == 2 and len(python_blocks(ROOT / "docs" / "batch.md")) == 1


def _literal_paths(code: str, inputs: dict) -> str:
    """The block with its quoted file names replaced (:data:`FILES`, :data:`BUILT`)."""
    def sub(m):
        w = m.group(2)
        if w in FILES or w in BUILT:
            return repr(resolve([w], inputs)[0])
        return m.group(0)

    return re.sub(r"""(["'])([^"'\n]+)\1""", sub, code)


def test_readme_python(inputs, tmp_path, monkeypatch):
    """The README's two blocks, in order in one namespace (the second uses the first's ``model`` and
    ``est``), given what a controller has: ``q, v, a`` and ``c, cd, cdd`` of one frame of the walk."""
    import numpy as np

    from cfmest import Model, motion_kinematics

    blocks = python_blocks(ROOT / "README.md")
    state = motion_kinematics(Model.from_osim(need(FILES["subject01.osim"])), need(FILES["walk_ik.mot"]))
    ns = {"q": state.q[30], "v": state.v[30], "a": state.a[30], "c": state.c[30], "cd": state.cd[30],
          "cdd": state.cdd[30]}
    monkeypatch.chdir(tmp_path)
    for where, code in blocks:
        exec(compile(_literal_paths(code, inputs), where, "exec"), ns)
    assert ns["frame"].force.shape == (2, 3) and np.isfinite(ns["frame"].force).all()
    assert ns["result"].force.shape == (len(state), 2, 3)


def test_batch_python(inputs, tmp_path, monkeypatch):
    """docs/batch.md's block, on the manifest and the dataset folder (as ``trials.csv`` and ``DATA``
    in the working folder)."""
    (where, code), = python_blocks(ROOT / "docs" / "batch.md")
    (tmp_path / "trials.csv").symlink_to(inputs["manifest"])
    (tmp_path / "DATA").symlink_to(inputs["data"])
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        exec(compile(code, where, "exec"), ns)
    assert ns["res"].counts()["done"] == len(ns["trials"]) == 1
    assert len(ns["df"]) == 1 and (tmp_path / "OUT" / "trials.csv").exists()
    assert all(json.loads(p.read_text())["frames"] > 0 for p in (tmp_path / "OUT").rglob("*_summary.json"))
