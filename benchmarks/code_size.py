"""Code-size and import figures of the package (a script, not a test): docs/performance.md.

Prints the largest modules (lines) and functions (lines, from ``def`` to the last line of the body,
decorators excluded; methods named ``Class.method``), the imports inside functions (any module; and
those of cfmest modules), the imports that point up the layers and whether the import graph has a
cycle (the layers and the checks: ``tests/test_layout.py``).

Usage::

    python benchmarks/code_size.py            # top 5 of each
    python benchmarks/code_size.py --top 10
"""
from __future__ import annotations

import argparse
import ast
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cfmest"


def _layout():
    spec = importlib.util.spec_from_file_location("layout_rules", ROOT / "tests" / "test_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def functions(tree: ast.AST, prefix: str = ""):
    """``(qualified name, lines)`` of every function and method, nested ones included."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield prefix + node.name, node.end_lineno - node.lineno + 1
            yield from functions(node, prefix + node.name + ".")
        elif isinstance(node, ast.ClassDef):
            yield from functions(node, prefix + node.name + ".")


def function_imports(tree: ast.AST) -> list[ast.AST]:
    """Import statements inside a function body (each counted once, however deep)."""
    seen: dict[int, ast.AST] = {}
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    seen[id(sub)] = sub
    return list(seen.values())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=5)
    args = ap.parse_args(argv)
    layout = _layout()
    modules, funcs = [], []
    n_inside = n_inside_ours = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        tree = ast.parse(text, str(path))
        rel = str(path.relative_to(ROOT))
        modules.append((len(text.splitlines()), rel))
        funcs.extend((n, f"{rel}:{name}") for name, n in functions(tree))
        inside = function_imports(tree)
        n_inside += len(inside)
        n_inside_ours += sum(1 for node in inside if isinstance(node, ast.ImportFrom) and node.level
                             or any(a.name.split(".")[0] == "cfmest" for a in getattr(node, "names", ()))
                             or (getattr(node, "module", None) or "").split(".")[0] == "cfmest")
    modules.sort(reverse=True)
    funcs.sort(reverse=True)
    print(f"modules: {len(modules)}, {sum(n for n, _ in modules)} lines")
    print(f"largest modules (lines), top {args.top}:")
    for n, name in modules[:args.top]:
        print(f"  {n:5d}  {name}")
    print(f"largest functions (lines), top {args.top}:")
    for n, name in funcs[:args.top]:
        print(f"  {n:5d}  {name}")
    up = layout.layer_violations()
    cycle = layout.find_cycle(layout.import_graph())
    print(f"import statements inside functions: {n_inside} (of cfmest modules: {n_inside_ours})")
    print(f"imports up the layers (top level or inside functions): {len(up)}")
    for line in up:
        print(f"  {line}")
    print("import cycle: " + (" → ".join(cycle) if cycle else "none"))


if __name__ == "__main__":
    main()
