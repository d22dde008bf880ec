"""Argument parsing that never guesses (issue 22): no abbreviation of a long option is taken for the
option, an option a command does not take is refused, and ``batch`` takes every estimate option
(``--mode`` included) that its trials then use."""
from __future__ import annotations

import argparse
import contextlib
import io
import json
from pathlib import Path

import pytest

from cfmest.app.cli import build_parser, main

CORPUS = Path(__file__).parent / "corpus"


def _parsers():
    """``(name, parser)`` of the top-level parser and of every subcommand."""
    top = build_parser()
    subs = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    return [("cfmest", top), *sorted(subs.choices.items())]


def _required(parser) -> list[str]:
    """Arguments that make the parser's required positionals and options happy."""
    out = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            out.append("demo")
        elif not a.option_strings and a.nargs is None:
            out.append("x")
        elif a.option_strings and a.required:
            out += [a.option_strings[0], "x"]
    return out


def _long_options(parser):
    return [(s, a) for a in parser._actions for s in a.option_strings if s.startswith("--")]


def _parse(parser, argv):
    """``(exit code or None, namespace or None, stderr)`` of parsing ``argv``."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return None, parser.parse_args(argv), err.getvalue()
        except SystemExit as exc:
            return exc.code, None, err.getvalue()


def _argv(name, parser, option_argv):
    """A command line of ``name`` whose only doubtful part is ``option_argv``."""
    if name == "cfmest":
        return [*option_argv, "demo"]
    return [name, *_required(parser), *option_argv]


def _cases():
    """Every proper prefix (``--x`` and longer) of every long option of every parser that argparse's
    default rule (a prefix of exactly one long option) would have taken for that option."""
    cases = []
    for name, parser in _parsers():
        longs = _long_options(parser)
        strings = {s for s, _ in longs}
        for s, action in longs:
            for n in range(3, len(s)):
                prefix = s[:n]
                if prefix not in strings and [t for t in strings if t.startswith(prefix)] == [s]:
                    cases.append((name, s, prefix, action))
    return cases


CASES = _cases()


def test_every_parser_refuses_abbreviations():
    parsers = _parsers()
    assert len(parsers) >= 9  # cfmest, convert, id, estimate, calibrate, compare, split, batch, demo
    assert all(p.allow_abbrev is False for _, p in parsers), [n for n, p in parsers if p.allow_abbrev]


def _value_argv(action, prefix) -> list[str]:
    if action.nargs == 0:  # switches, --help, --version
        return [prefix]
    return [prefix, str(action.choices[0]) if action.choices else "3"]  # "3" passes every type check


def test_every_unique_prefix_is_refused():
    """For each case: with abbreviations allowed argparse takes the prefix for the option (so the case
    is real), and as built it refuses it with one error line naming it, exit status 2."""
    assert len(CASES) > 200, len(CASES)
    by_name = dict(_parsers())
    refused = 0
    for name, option, prefix, action in CASES:
        parser = by_name[name]
        argv = _argv(name, parser, _value_argv(action, prefix))
        parser.allow_abbrev = True
        try:
            code, ns, _ = _parse(by_name["cfmest"], argv)
        finally:
            parser.allow_abbrev = False
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            assert code == 0, (argv, code)  # abbreviated --help / --version would have printed and exited
        else:
            assert code is None and getattr(ns, action.dest) not in (None, False), (argv, option)
        code, ns, err = _parse(by_name["cfmest"], argv)
        lines = err.strip().splitlines()
        assert code == 2 and ns is None, (argv, code)
        assert "error: unrecognized arguments:" in lines[-1] and prefix in lines[-1], (argv, err)
        assert "Traceback" not in err
        refused += 1
    print(f"{refused} abbreviations refused over {len({(n, o) for n, o, _, _ in CASES})} long options")


@pytest.mark.parametrize("argv,prefix", [
    (["batch", "m.csv", "-o", "out", "--mode", "paper"], None),  # an option of its own now, not --models
    (["batch", "m.csv", "-o", "out", "--measured", "grf.xml"], "--measured"),  # not --measured-name
    (["batch", "m.csv", "-o", "out", "--mod", "paper"], "--mod"),
    (["estimate", "m.osim", "x.mot", "-o", "out", "--measure", "grf.xml"], "--measure"),
    (["estimate", "m.osim", "x.mot", "-o", "out", "--loads", "grf.xml"], "--loads"),  # id's option, not estimate's
    (["id", "m.osim", "x.mot", "--measured", "grf.xml"], "--measured"),
    (["compare", "m.osim", "x.mot", "--measured", "g.xml", "-o", "o", "--loads", "g.xml"], "--loads"),
])
def test_the_issue_cases(argv, prefix):
    code, ns, err = _parse(build_parser(), argv)
    if prefix is None:
        assert code is None and ns.opt_mode == "paper" and ns.measured_name is None and ns.models == "*/*.osim"
    else:
        assert code == 2 and f"unrecognized arguments: {prefix}" in err.strip().splitlines()[-1], err


def _summary(folder: Path) -> dict:
    (path,) = folder.rglob("*_summary.json")
    return json.loads(path.read_text())


def test_batch_mode_reaches_the_trial(tmp_path):
    """``batch --mode paper`` runs the paper's mode (the summary says so, and the forces are those of
    ``estimate --mode paper``); without it, the trial runs estimate's default."""
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"model,motion,name\n{CORPUS / 'tiny_biped.osim'},{CORPUS / 'valid.mot'},t\n")
    runs = {}
    for mode in ("paper", None):
        extra = ["--mode", mode] if mode else []
        out = tmp_path / f"batch_{mode}"
        assert main(["-q", "batch", str(manifest), "-o", str(out), "--no-plots", *extra]) == 0
        runs[mode] = out / "t"
    assert _summary(runs["paper"])["estimator"]["mode"] == "paper"
    assert _summary(runs[None])["estimator"]["mode"] == build_parser().parse_args(["estimate", "m", "-o", "o"]).mode
    single = tmp_path / "single"
    assert main(["-q", "estimate", str(CORPUS / "tiny_biped.osim"), str(CORPUS / "valid.mot"), "-o", str(single),
                 "--no-plots", "--mode", "paper"]) == 0
    assert (runs["paper"] / "valid_cfm.mot").read_bytes() == (single / "valid_cfm.mot").read_bytes()
    manifest.write_text(f"model,motion,name,mode\n{CORPUS / 'tiny_biped.osim'},{CORPUS / 'valid.mot'},t,papr\n")
    assert main(["-q", "batch", str(manifest), "-o", str(tmp_path / "bad")]) == 2  # refused, with the line
