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


# ---------------------------------------------------------------------------- layers and the import graph

#: the layers, lowest first (README "Architecture"): a module may import from its own layer and the
#: layers below it, never from a layer above, at the top of the file or inside a function. ``motion``
#: (files to Pinocchio states) sits below ``method`` (the estimator takes a ``MotionState``);
#: ``baselines`` (other distributions, built on the method's contexts) and ``backends`` (other engines
#: and file formats) sit beside each other above the method and below the application, which uses
#: them; two packages of one layer do not import each other.
LAYERS = (
    # ``cfmest`` is the package's __init__: Python runs it before any module of the package, and it
    # imports only the errors (the public API is resolved on first use), so it sits at the bottom
    ("cfmest", "cfmest.errors", "cfmest.data", "cfmest.extras"),
    ("cfmest.osim",),
    ("cfmest.model",),
    ("cfmest.motion",),
    ("cfmest.method",),
    ("cfmest.baselines", "cfmest.backends"),
    ("cfmest.app",),
)
PACKAGE = ROOT / "cfmest"


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (ROOT / rel).with_suffix(".py").is_file() or (ROOT / rel / "__init__.py").is_file()


def imports_of(path: Path) -> list[tuple[str, int, bool]]:
    """``(imported cfmest module, line, inside a function)`` of every import in ``path``."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            inside.update(id(n) for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom)))
    out: list[tuple[str, int, bool]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "cfmest":
                    out.append((alias.name, node.lineno, id(node) in inside))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "cfmest":
                continue
            for alias in node.names:  # ``from pkg import submodule`` imports the submodule
                sub = f"{target}.{alias.name}"
                entry = (sub if _is_module(sub) else target, node.lineno, id(node) in inside)
                if entry not in out:
                    out.append(entry)
    return out


def layer_of(module: str) -> int:
    best, rank = -1, None
    for r, names in enumerate(LAYERS):
        for prefix in names:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), r
    assert rank is not None, f"{module} is in no layer: add it to LAYERS"
    return rank


def _package_of(module: str) -> str:
    return ".".join(module.split(".")[:2])


def layer_violations(root: Path = PACKAGE) -> list[str]:
    """Imports of a cfmest module from a higher layer, or from the other package of the same layer."""
    out = []
    for path in sorted(root.rglob("*.py")):
        here = module_name(path)
        for target, line, inside in imports_of(path):
            lo, hi = layer_of(target), layer_of(here)
            sibling = (lo == hi and _package_of(target) != _package_of(here)
                       and len(LAYERS[lo]) > 1 and lo > 0)
            if lo > hi or sibling:
                where = "inside a function" if inside else "at the top"
                out.append(f"{path.relative_to(ROOT)}:{line}: {here} imports {target} ({where}), "
                           f"{'a higher layer' if lo > hi else 'a package beside it'}")
    return out


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """Module → the cfmest modules it imports (top level and inside functions)."""
    graph: dict[str, set[str]] = {}
    for path in sorted(root.rglob("*.py")):
        here = module_name(path)
        graph.setdefault(here, set()).update(t for t, _, _ in imports_of(path) if t != here)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as ``[a, b, ..., a]``, or None (depth-first search, three colours)."""
    colour = dict.fromkeys(graph, 0)
    stack: list[str] = []

    def visit(node):
        colour[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if colour.get(nxt, 0) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if colour.get(nxt, 0) == 0:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        colour[node] = 2
        return None

    for node in sorted(graph):
        if colour[node] == 0:
            found = visit(node)
            if found:
                return found
    return None


def test_imports_only_point_down_the_layers():
    found = layer_violations()
    assert not found, "\n".join(found)


def test_no_import_cycle_between_modules():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " → ".join(cycle)


def test_the_layer_and_cycle_checks_find_what_they_look_for(tmp_path):
    pkg = tmp_path / "cfmest"
    for sub in ("osim", "method", "app"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "osim" / "a.py").write_text("def f():\n    from ..app import b\n")  # up, inside a function
    (pkg / "app" / "b.py").write_text("from ..method import c\nfrom . import d\n")
    (pkg / "app" / "d.py").write_text("import cfmest.app.b\n")  # b → d → b
    (pkg / "method" / "c.py").write_text("from cfmest.osim.a import f\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        found = layer_violations(pkg)
        cycle = find_cycle(import_graph(pkg))
    finally:
        ROOT = saved
    assert len(found) == 1 and "cfmest/osim/a.py:2" in found[0], found
    assert cycle in (["cfmest.app.b", "cfmest.app.d", "cfmest.app.b"], ["cfmest.app.d", "cfmest.app.b", "cfmest.app.d"])
