"""The layout's rules, checked on the source (docs: README "Architecture").

* No module uses another module's private names: no ``from x import _name`` of a cfmest module,
  and no ``obj._name`` of a private name that the module itself does not define (a private name
  is "owned" by the module that defines it: a top-level ``_name``, a method or class attribute
  ``_name``, or an assignment ``self._name``). Namedtuple methods (``_replace``, ``_fields``...)
  are public API despite their underscore.
* ``cfmest --help`` and ``import cfmest`` do not import the numerical stack.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted([*(ROOT / "cfmest").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"),
                  *(ROOT / "docs").glob("*.py"), *(ROOT / "examples").glob("*.py")])
NAMEDTUPLE_API = {"_replace", "_fields", "_make", "_asdict", "_field_defaults"}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _owned(tree: ast.AST) -> set[str]:
    """Private names this module defines."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and _private(node.name):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and _private(node.id):
            out.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and _private(node.attr):
            out.add(node.attr)
        elif isinstance(node, ast.arg) and _private(node.arg):
            out.add(node.arg)
    return out


def violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    owned = _owned(tree)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            ours = node.level > 0 or (node.module or "").split(".")[0] in ("cfmest", "reference")
            for alias in node.names:
                if ours and _private(alias.name):
                    out.append(f"{path.relative_to(ROOT)}:{node.lineno}: imports {alias.name} from {node.module}")
            if ours and node.module and any(_private(part) for part in node.module.split(".")):
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: imports the private module {node.module}")
        elif isinstance(node, ast.Attribute) and _private(node.attr) and node.attr not in NAMEDTUPLE_API:
            base = node.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                continue
            if node.attr not in owned:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno}: uses {ast.unparse(node)}")
    return out


def test_no_module_uses_another_modules_private_names():
    found = [v for p in SOURCES for v in violations(p)]
    assert not found, "\n".join(found)


def test_the_check_finds_what_it_looks_for(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from .estimator import _Buffers\nfrom cfmest.method import kernel\n"
                   "def f(est):\n    return est._w, kernel._hull\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        found = violations(bad)
    finally:
        ROOT = saved
    assert len(found) == 3, found


@pytest.mark.parametrize("code", ["import cfmest", "import cfmest.app.cli as c; c.build_parser().format_help()"])
def test_help_does_not_import_the_numerical_stack(code):
    probe = (f"{code}\nimport sys\n"
             "print(','.join(m for m in ('numpy', 'pinocchio', 'numba', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def test_version_and_quiet_anywhere(capsys):
    import cfmest
    from cfmest.app.cli import build_parser

    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"cfmest {cfmest.__version__}"
    for argv in (["-q", "demo"], ["demo", "-q"], ["--quiet", "demo"], ["demo", "--quiet"]):
        assert build_parser().parse_args(argv).quiet is True
    assert build_parser().parse_args(["demo"]).quiet is False
