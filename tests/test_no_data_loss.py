"""No command changes, replaces or deletes an input or a file cfmest did not write (issue 20 "Data loss").

The rule (docs/outputs.md, "What cfmest writes over"): a file is written only where nothing is, or over
a file cfmest wrote there itself and nobody changed since (the folder's ledger ``.cfmest-files.json``,
SHA-256 per file); never over an input of the command; a batch's trial folder is replaced only when
every file in it is cfmest's. Anything else: exit 2, one line naming the path, nothing written.

Every case runs on copies in ``tmp_path``; every input's SHA-256 is compared before and after.
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from cfmest.app.cli import main

CORPUS = Path(__file__).parent / "corpus"


def sums(folder: Path) -> dict:
    """SHA-256 of every file below ``folder`` (relative paths)."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def listing(folder: Path) -> set:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


def run(capsys, *argv) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(["-q", *map(str, argv)])
    err = capsys.readouterr().err
    return rc, "\n".join(ln for ln in err.splitlines() if not ln.startswith("cfmest: warning:"))


def refused(capsys, culprit: Path, *argv, says: str = "") -> str:
    rc, err = run(capsys, *argv)
    assert rc == 2, (argv, err)
    assert err.count("\n") == 0 and err.startswith("cfmest: error: ") and str(culprit) in err, err
    assert says in err, err
    return err


@pytest.fixture
def data(tmp_path):
    """A copy of the tiny biped, its motion and loads."""
    d = tmp_path / "data"
    d.mkdir()
    for n in ("tiny_biped.osim", "valid.mot", "loads.xml", "grf.mot", "exo_good.toml"):
        shutil.copy(CORPUS / n, d / n)
    return d


# ---------------------------------------------------------------------- batch
def _subject(root: Path) -> Path:
    subj = root / "subj"
    subj.mkdir(parents=True)
    shutil.copy(CORPUS / "tiny_biped.osim", subj / "model.osim")
    shutil.copy(CORPUS / "valid.mot", subj / "walking1_ik.mot")
    shutil.copy(CORPUS / "valid.mot", subj / "walking2_ik.mot")  # not in the batch
    return subj


def test_batch_into_the_data_folder_never_deletes_the_subject(tmp_path, capsys):
    """The issue's case: trial 'subj' written into DATA would have replaced DATA/subj (model and motions)."""
    data = tmp_path / "DATA"
    _subject(data)
    m = data / "manifest.csv"
    m.write_text("model,motion,name\nsubj/model.osim,subj/walking1_ik.mot,subj\n")
    before, names = sums(data), listing(data)
    refused(capsys, data / "subj", "batch", m, "-o", data, "--no-plots", says="holds an input, model.osim")
    assert sums(data) == before and listing(data) == names  # nothing written, nothing removed
    # a trial folder inside the subject's folder is new: fine, and the inputs stay as they were
    m.write_text("model,motion,name\nsubj/model.osim,subj/walking1_ik.mot,subj/walk1\n")
    before = sums(data)
    assert run(capsys, "batch", m, "-o", data, "--no-plots")[0] == 0
    after = sums(data)
    assert {k: after[k] for k in before} == before
    assert (data / "subj" / "walk1" / "walking1_ik_cfm.mot").is_file()
    # its own folder is replaced when its options change ...
    assert run(capsys, "batch", m, "-o", data, "--no-plots", "--flight-force", "30")[0] == 0
    # ... but not once the user has put a file of their own into it
    (data / "subj" / "walk1" / "notes.txt").write_text("mine\n")
    before = sums(data)
    refused(capsys, data / "subj" / "walk1", "batch", m, "-o", data, "--no-plots", "--flight-force", "40",
            says="notes.txt")
    assert sums(data) == before
    # nor a file of its own that the user changed
    (data / "subj" / "walk1" / "notes.txt").unlink()
    with open(data / "subj" / "walk1" / "walking1_ik_states.csv", "a") as f:
        f.write("# checked by hand\n")
    before = sums(data)
    refused(capsys, data / "subj" / "walk1", "batch", m, "-o", data, "--no-plots", "--flight-force", "40",
            says="changed since")
    assert sums(data) == before


def test_batch_output_folder_an_input_or_holding_the_batch_files(tmp_path, capsys):
    data = tmp_path / "DATA"
    subj = _subject(data)
    m = data / "manifest.csv"
    m.write_text("model,motion,name\nsubj/model.osim,subj/walking1_ik.mot,w1\n")
    before = sums(data)
    refused(capsys, subj / "walking1_ik.mot", "batch", m, "-o", subj / "walking1_ik.mot", "--no-plots")
    (data / "trials.csv").write_text("my own table\n")  # a user's file with the batch table's name
    refused(capsys, data / "trials.csv", "batch", m, "-o", data, "--no-plots", says="cfmest did not write")
    assert sums(data) == {**before, "trials.csv": sums(data)["trials.csv"]}
    assert (data / "trials.csv").read_text() == "my own table\n"
    # a trial whose measured loads are the outputs of an earlier trial of the same name: never replaced
    (data / "trials.csv").unlink()
    assert run(capsys, "batch", m, "-o", data, "--no-plots")[0] == 0
    m.write_text("model,motion,name,measured\nsubj/model.osim,subj/walking1_ik.mot,w1,w1/walking1_ik_cfm.xml\n")
    before = sums(data)
    refused(capsys, data / "w1", "batch", m, "-o", data, "--no-plots", says="holds an input")
    assert sums(data) == before


# ---------------------------------------------------------------------- convert
def test_convert_never_replaces_its_inputs_or_a_users_file(data, capsys):
    model, spec = data / "tiny_biped.osim", data / "exo_good.toml"
    before = sums(data)
    refused(capsys, model, "convert", model, "-o", model, says="is an input")
    refused(capsys, spec, "convert", model, "--exo", spec, "-o", spec, says="is an input")
    refused(capsys, data / "valid.mot", "convert", model, "-o", data / "valid.mot", says="cfmest did not write")
    refused(capsys, data / "x.cfmest.json", "convert", model, "-o", data / "x.cfmest.json", says="sidecar")
    refused(capsys, data / "loads.xml", "convert", model, "--mjcf", data / "loads.xml", "-o", data / "x.urdf")
    refused(capsys, data / "same.xml", "convert", model, "--mjcf", data / "same.xml", "-o", data / "same.xml",
            says="two outputs")
    assert sums(data) == before and not (data / "x.urdf").exists()
    # the default output beside the model is a user's file: refused, kept
    (data / "tiny_biped.urdf").write_text("<robot name='mine'/>\n")
    refused(capsys, data / "tiny_biped.urdf", "convert", model, says="cfmest did not write")
    assert (data / "tiny_biped.urdf").read_text() == "<robot name='mine'/>\n"
    # the sidecar it would write is a user's file
    (data / "tiny_biped.urdf").unlink()
    (data / "tiny_biped.cfmest.json").write_text("{}\n")
    refused(capsys, data / "tiny_biped.cfmest.json", "convert", model)
    assert not (data / "tiny_biped.urdf").exists()
    # its own output is written again
    (data / "tiny_biped.cfmest.json").unlink()
    assert run(capsys, "convert", model)[0] == 0
    assert run(capsys, "convert", model, "--exo", spec)[0] == 0
    assert sums(data)["tiny_biped.osim"] == before["tiny_biped.osim"]


# ---------------------------------------------------------------------- the other commands
COMMANDS = {  # command → (argv after the model and motion, a file name it writes for motion valid.mot)
    "estimate": (["--no-plots"], "valid_summary.json"),
    "id": (["--loads", "{D}/loads.xml"], "valid_inverse_dynamics.sto"),
    "split": (["--combined", "{D}/loads.xml", "--no-plots"], "valid_split_cfm.mot"),
    "compare": (["--measured", "{D}/loads.xml", "--methods", "ddcs,linear", "--no-plots"], "comparison.md"),
    "calibrate": (["--measured", "{D}/loads.xml", "--q1", "1:2:1", "--q2", "0.1:0.1:1"], "valid_calibration.json"),
}


def _argv(data: Path, command: str, out: Path) -> list:
    extra, _ = COMMANDS[command]
    return [command, data / "tiny_biped.osim", data / "valid.mot", *(a.replace("{D}", str(data)) for a in extra),
            "-o", out]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_outputs_never_replace_an_input_or_a_users_file(data, tmp_path, capsys, command):
    _, written = COMMANDS[command]
    before = sums(data)
    # the output folder is an input file
    refused(capsys, data / "valid.mot", *_argv(data, command, data / "valid.mot"))
    # a folder holding the inputs and a user's file with one output's name: refused, nothing written
    (data / written).write_text("the user's own file\n")
    names = listing(data)
    refused(capsys, data / written, *_argv(data, command, data), says="cfmest did not write")
    assert listing(data) == names and (data / written).read_text() == "the user's own file\n"
    (data / written).unlink()
    # into the folder of the inputs: new files beside them are fine, the inputs unchanged
    assert run(capsys, *_argv(data, command, data))[0] == 0
    after = sums(data)
    assert {k: after[k] for k in before} == before and written in after
    # again: cfmest writes over its own files
    assert run(capsys, *_argv(data, command, data))[0] == 0
    # not once the user has changed one
    with open(data / written, "a") as f:
        f.write("\n")
    changed = sums(data)
    refused(capsys, data / written, *_argv(data, command, data), says="changed since")
    assert sums(data) == changed


def test_a_cfmest_output_used_as_an_input_is_not_replaced(data, capsys):
    """``--measured out/valid_cfm.xml -o out``: the loads file is cfmest's own, but an input now."""
    model, motion = data / "tiny_biped.osim", data / "valid.mot"
    out = data / "out"
    assert run(capsys, "estimate", model, motion, "-o", out, "--no-plots")[0] == 0
    before = sums(data)
    # (the document and its data file valid_cfm.mot both are inputs now)
    refused(capsys, out / "valid_cfm.", "estimate", model, motion, "--measured", out / "valid_cfm.xml", "-o", out,
            "--no-plots", says="is an input")
    assert sums(data) == before
    # a hard link to an input is the input
    (out / "valid_cfm.mot").unlink()
    (out / "valid_cfm.mot").hardlink_to(motion)
    before = sums(data)
    refused(capsys, out / "valid_cfm.mot", "estimate", model, motion, "-o", out, "--no-plots", says="is an input")
    assert sums(data) == before


# ---------------------------------------------------------------------- the whole corpus
def test_no_input_changes_over_the_whole_corpus(tmp_path, capsys):
    """Every command on every corpus file (as motion, model, loads, spec or weights), with the outputs
    written into the corpus folder itself and into the input files: no corpus file changes."""
    c = tmp_path / "corpus"
    shutil.copytree(CORPUS, c)
    before = sums(c)
    model, motion, loads = c / "tiny_biped.osim", c / "valid.mot", c / "loads.xml"
    runs = []
    for f in sorted(c.iterdir()):
        if f.name in ("README.md", "make_corpus.py"):
            continue
        if f.suffix in (".mot", ".sto"):
            runs += [["estimate", model, f, "-o", c, "--no-plots"], ["id", model, f, "--loads", loads, "-o", c],
                     ["estimate", model, f, "-o", f, "--no-plots"]]
        if f.suffix in (".osim", ".urdf"):
            runs += [["estimate", f, motion, "-o", c, "--no-plots"], ["convert", f], ["convert", f, "-o", f],
                     ["id", f, motion, "--loads", loads, "-o", c]]
        if f.suffix in (".xml", ".mot"):
            runs += [["estimate", model, motion, "--measured", f, "-o", c, "--no-plots"],
                     ["id", model, motion, "--loads", f, "-o", f],
                     ["split", model, motion, "--combined", f, "-o", c, "--no-plots"],
                     ["compare", model, motion, "--measured", f, "--methods", "ddcs", "--modes", "kinematics",
                      "-o", c, "--no-plots"],
                     ["calibrate", model, motion, "--measured", f, "--q1", "1:2:1", "--q2", "0.1:0.1:1", "-o", c]]
        if f.suffix == ".toml":
            runs += [["convert", model, "--exo", f, "-o", c / f"exo_{f.stem}.urdf"], ["convert", model, "--exo", f,
                                                                                       "-o", f]]
        if f.suffix == ".json":
            runs += [["estimate", model, motion, "--weights", f, "-o", c, "--no-plots"]]
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("model,motion\n" + "".join(f"{model},{f}\n" for f in sorted(c.glob("*.mot"))))
    runs += [["batch", manifest, "-o", c, "--no-plots"], ["batch", manifest, "-o", c, "--no-plots", "--grid", "50"]]
    codes = []
    for argv in runs:
        codes.append(run(capsys, *argv)[0])
        after = sums(c)
        changed = sorted(k for k in before if after.get(k) != before[k])
        assert not changed, (argv, changed)
    assert sorted(set(codes)) in ([0, 1, 2], [0, 1, 2, 3])  # the runs succeed, fail a trial or are refused
    assert codes.count(0) >= 20 and (c / "valid_cfm.mot").is_file() and (c / "valid" / "batch_record.json").is_file()
    print(f"{len(before)} corpus files checksummed over {len(runs)} command runs "
          f"({codes.count(0)} ok, {codes.count(2)} refused): 0 changed")
