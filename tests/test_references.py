"""References to cfmest names in the prose resolve to existing modules and attributes.

Checked, each against the source as it is:

* in every string and comment of the package, the benchmarks, the examples, the docs' scripts and the tests' NumPy references:
  the Sphinx roles ``:mod:``, ``:func:``, ``:class:``, ``:meth:``, ``:data:``, ``:attr:`` and
  ``:exc:`` (a target without a dot prefix resolves in the module, the class the text is in,
  or the package: ``:func:`solve_frames```, ``:mod:`.ddcs```), and every plain
  ``cfmest.x.y`` mention;
* in README's "Architecture": the modules it names for each package, and its backticked names;
* in docs/method.md: its backticked code names (``cfmest.x.y``, ``module.name`` for a module of
  the package, ``Class.attribute`` for a class of the package).

A name resolves when the module exists and, importing it, the attribute chain exists, or names a
field (dataclass, named tuple) or an attribute assigned in the class (``self.name = ...``).
"""
from __future__ import annotations

import ast
import builtins
import importlib
import importlib.util
import re
import tokenize
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cfmest"
SOURCES = sorted([*PACKAGE.rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"), *(ROOT / "docs").glob("*.py"),
                  *(ROOT / "examples").glob("*.py"), *(ROOT / "tests" / "reference").glob("*.py")])
ROLE = re.compile(r":(?:mod|func|class|meth|data|attr|exc):`~?([.\w]+)`")
MENTION = re.compile(r"(?<![\w./\-])cfmest(?:\.[A-Za-z_]\w*)+")
#: optional packages: a module that needs one that is not installed is checked on its source only
OPTIONAL = ("nimblephysics", "mujoco", "proxsuite", "dask", "yourdfpy", "matplotlib")


def module_name(path: Path) -> str | None:
    try:
        rel = path.relative_to(ROOT).with_suffix("")
    except ValueError:
        return None
    parts = list(rel.parts)
    if parts[0] != "cfmest":
        return None
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    rel = ROOT / Path(*name.split("."))
    return rel.with_suffix(".py").is_file() or (rel / "__init__.py").is_file()


@cache
def _import(name: str):
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        if any(o in str(exc) for o in OPTIONAL):
            return None
        raise


@cache
def _assigned_attributes(module: str, cls: str) -> frozenset:
    """``self.x = ...`` (and annotated) names in the methods of class ``cls`` of ``module``."""
    tree = ast.parse((ROOT / Path(*module.split("."))).with_suffix(".py").read_text()) \
        if (ROOT / Path(*module.split("."))).with_suffix(".py").is_file() else None
    out = set()
    for node in ast.walk(tree) if tree else ():
        if isinstance(node, ast.ClassDef) and node.name == cls:
            for sub in ast.walk(node):
                if isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name) and sub.value.id == "self":
                    out.add(sub.attr)
                elif isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    out.add(sub.name)
                elif isinstance(sub, ast.AnnAssign) and isinstance(sub.target, ast.Name):
                    out.add(sub.target.id)
                elif isinstance(sub, ast.Assign):
                    out.update(t.id for t in sub.targets if isinstance(t, ast.Name))
    return frozenset(out)


@cache
def _top_names(module: str) -> frozenset:
    """Names a module's source defines at its top level (for modules whose optional package is missing)."""
    path = ROOT / Path(*module.split("."))
    path = path.with_suffix(".py") if path.with_suffix(".py").is_file() else path / "__init__.py"
    out = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Assign):
            out.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out.add(node.target.id)
        elif isinstance(node, ast.ImportFrom):
            out.update(a.asname or a.name for a in node.names)
    return frozenset(out)


def resolves(name: str) -> bool:
    """Whether the dotted ``cfmest...`` name is an existing module or attribute."""
    parts = name.split(".")
    k = len(parts)
    while k > 0 and not _is_module(".".join(parts[:k])):
        k -= 1
    if k == 0:
        return False
    module, attrs = ".".join(parts[:k]), parts[k:]
    obj = _import(module)
    if obj is None:  # an optional package is missing: the source's top-level names
        return not attrs or attrs[0] in _top_names(module)
    owner = module
    for i, attr in enumerate(attrs):
        try:
            nxt = getattr(obj, attr)
        except AttributeError:
            fields = set(getattr(obj, "__dataclass_fields__", ())) | set(getattr(obj, "_fields", ()))
            if isinstance(obj, type):
                fields |= _assigned_attributes(getattr(obj, "__module__", owner), obj.__name__)
            return i == len(attrs) - 1 and attr in fields
        obj = nxt
    return True


def _texts(path: Path):
    """``(line, text)`` of every string and comment of a Python file."""
    with open(path, "rb") as f:
        for tok in tokenize.tokenize(f.readline):
            if tok.type in (tokenize.STRING, tokenize.COMMENT):
                yield tok.start[0], tok.string


def _scopes(path: Path) -> list[tuple[int, int, str]]:
    """``(first line, last line, class name)`` of the classes of a file."""
    tree = ast.parse(path.read_text())
    return [(n.lineno, n.end_lineno, n.name) for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]


def _candidates(target: str, module: str | None, classes: list[str]) -> list[str]:
    """The dotted names a role target may mean, written in ``module`` inside ``classes``."""
    if target.startswith("cfmest."):
        return [target]
    if module is None:
        return [f"cfmest.{target}"]
    package = module if _is_module(module) and (ROOT / Path(*module.split(".")) / "__init__.py").is_file() \
        else module.rpartition(".")[0]
    if target.startswith("."):
        return [package + target]
    out = [f"{module}.{c}.{target}" for c in classes] + [f"{module}.{target}", f"{package}.{target}",
                                                          f"cfmest.{target}"]
    for mod in sorted({module_name(p) for p in PACKAGE.rglob("*.py")} - {None}):  # ``Class.attr`` of the package
        out.append(f"{mod}.{target}")
    return out


def _where(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def _foreign(target: str) -> bool:
    """A role target that names another library's object (``numpy.array_equal``, ``float``)."""
    first = target.split(".")[0]
    if not first or first == "cfmest":
        return False
    if "." not in target:
        return first in dir(builtins)
    return first not in _modules_by_last_name() and first not in _classes() and importlib.util.find_spec(first) is not None


def reference_failures(paths=SOURCES) -> list[str]:
    out = []
    for path in paths:
        module = module_name(path)
        scopes = _scopes(path)
        for line, text in _texts(path):
            classes = [name for a, b, name in scopes if a <= line <= b]
            spans = []
            for m in ROLE.finditer(text):
                spans.append(m.span())
                target = m.group(1).rstrip(".")
                if m.group(0).startswith(":mod:") and not target.startswith((".", "cfmest")):
                    continue  # another library
                if _foreign(target) or (module is None and not target.startswith("cfmest.")):
                    continue  # another library's name, or a script's own
                if not any(resolves(c) for c in _candidates(target, module, classes)):
                    out.append(f"{_where(path)}:{line}: {m.group(0)} does not resolve")
            for m in MENTION.finditer(text):
                name = m.group(0).rstrip(".")
                if any(a <= m.start() < b for a, b in spans):
                    continue  # the role's target, checked above
                if not resolves(name):
                    out.append(f"{_where(path)}:{line}: {name} does not resolve")
    return out


def test_docstring_and_comment_references_resolve():
    found = reference_failures()
    assert not found, "\n".join(found)


def _architecture() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("## Architecture")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def test_readme_architecture_names_existing_modules():
    arch = _architecture()
    block = arch.split("```")[1]
    missing = []
    current, described = None, ""
    entries = []
    for line in block.splitlines():
        m = re.match(r"^  (\w+)/\s+(.*)$", line)
        if m:
            if current:
                entries.append((current, described))
            current, described = m.group(1), m.group(2)
        elif re.match(r"^  (\w+\.py)\s", line) or re.match(r"^\S", line):
            if current:
                entries.append((current, described))
            current, described = None, ""
            f = re.match(r"^  (\w+\.py)\s", line)
            if f and not (PACKAGE / f.group(1)).is_file():
                missing.append(f"cfmest/{f.group(1)}")
        elif current:
            described += " " + line.strip()
    if current:
        entries.append((current, described))
    assert entries, "no package entries found in README's Architecture"
    for package, text in entries:
        text = re.sub(r"\([^()]*\)", "", re.sub(r"\([^()]*\)", "", text))  # parenthesised notes out
        for item in re.split(r"[,;]", text):
            words = item.split(":")[-1].split()
            if not words:
                continue
            name = words[0]
            if re.fullmatch(r"[a-z_][a-z0-9_]*", name) and not _is_module(f"cfmest.{package}.{name}"):
                missing.append(f"cfmest/{package}/{name}.py")
    for m in re.finditer(r"`([A-Za-z_][\w]*(?:\.[\w]+)+)`", arch):
        name = m.group(1)
        first = name.split(".")[0]
        if first in {"osim", "model", "motion", "method", "app", "backends", "baselines"} or first == "cfmest":
            full = name if first == "cfmest" else f"cfmest.{name}"
            if not resolves(full):
                missing.append(f"`{name}`")
    assert not missing, "README Architecture names what does not exist: " + ", ".join(missing)


@cache
def _modules_by_last_name() -> dict:
    out: dict[str, list[str]] = {}
    for p in PACKAGE.rglob("*.py"):
        mod = module_name(p)
        if mod and p.name != "__init__.py":
            out.setdefault(mod.rsplit(".", 1)[-1], []).append(mod)
    return out


@cache
def _classes() -> dict:
    out: dict[str, list[str]] = {}
    for p in PACKAGE.rglob("*.py"):
        mod = module_name(p)
        for node in ast.parse(p.read_text()).body:
            if isinstance(node, ast.ClassDef):
                out.setdefault(node.name, []).append(mod)
            elif isinstance(node, ast.Assign) and isinstance(node.value, ast.Call) \
                    and getattr(node.value.func, "id", "") == "namedtuple":
                out.setdefault(node.targets[0].id, []).append(mod)
    return out


#: first components of backticked names in docs/method.md that are other libraries' (Pinocchio's)
FOREIGN = {"model", "data", "pin", "np", "scipy"}


def method_doc_failures(text: str) -> list[str]:
    out = []
    for m in re.finditer(r"`([A-Za-z_]\w*(?:\.\w+)+)(?:\([^`]*\))?", text):
        name = m.group(1)
        first = name.split(".")[0]
        if first == "cfmest":
            ok = resolves(name)
        elif first in FOREIGN:
            continue
        elif first in _modules_by_last_name():
            ok = any(resolves(f"{mod}.{name.split('.', 1)[1]}") for mod in _modules_by_last_name()[first])
        elif first in _classes():
            ok = any(resolves(f"{mod}.{name}") for mod in _classes()[first])
        else:
            continue  # not a name of the package
        if not ok:
            line = text.count("\n", 0, m.start()) + 1
            out.append(f"docs/method.md:{line}: `{name}` does not resolve")
    return out


def test_method_doc_code_names_resolve():
    found = method_doc_failures((ROOT / "docs" / "method.md").read_text())
    assert not found, "\n".join(found)


def test_the_checks_find_what_they_look_for(tmp_path):
    assert resolves("cfmest.method.estimator.Estimator.step")
    assert resolves("cfmest.method.estimator.EstimatorConfig.mode")  # a dataclass field
    assert not resolves("cfmest.method.estimator.Estimator.no_such_method")
    assert not resolves("cfmest.no_such_module.thing")
    bad = tmp_path / "bad.py"
    bad.write_text('"""See :func:`cfmest.method.estimator.nothing_here` and cfmest.osim.nowhere."""\n')
    assert len(reference_failures([bad])) == 2
    assert len(method_doc_failures("`estimator.Estimator.step`, `estimator.nothing`, `model.gravity`")) == 1


@pytest.mark.parametrize("text", ["see `Estimator.nothing`"])
def test_class_attribute_names_are_checked(text):
    assert method_doc_failures(text)
