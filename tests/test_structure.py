"""The package's architecture, computed from its own imports (AST, module-level and function-level alike).

Layers, bottom to top; a module may import its own layer and the layers below, never above:

    version, util  <  model  <  design  <  paper  <  sim  <  codegen  <  run  <  plots  <  studies  <  verify
    <  report  <  cli  <  the package itself (sblf_tools/__init__, __main__)

and: no import cycle (no strongly connected component of more than one module), only ``cli/`` imports ``cli/``,
no module imports another module's ``_private`` name, imports inside functions only of the optional or heavy
dependencies below, each with a reason on its line, no function longer than MAX_FUNCTION_LINES. No exemptions.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "sblf_tools"
LAYERS = (("version", "util"), ("model",), ("design",), ("paper",), ("sim",), ("codegen",), ("run",), ("plots",),
          ("studies",), ("verify",), ("certify",), ("report",), ("cli",), ("", "__main__"))
LAZY_IMPORTS = ("matplotlib", "distributed", "dask", "flint", "cvxpy")  # optional or heavy: imported where used
TOP_LEVEL_FILES = {"__init__.py", "__main__.py", "run.py", "version.py"}
MAX_FUNCTION_LINES = 125  # the five long functions of issue 18 are split well below; a guard against regrowth


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _package_of(name: str, path: Path) -> list[str]:
    return name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]


def _imports(name: str, path: Path):
    """(target module, imported name or None, node, inside a function) for every import of sblf_tools code."""
    tree = ast.parse(path.read_text())
    in_function = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            in_function.update(id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom)))
    package = _package_of(name, path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            if not mod.startswith("sblf_tools"):
                yield mod, None, node, id(node) in in_function
                continue
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                yield (sub, None, node, id(node) in in_function) if sub in MODULES else \
                    (mod, alias.name, node, id(node) in in_function)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node, id(node) in in_function


def _owner(target: str) -> str | None:
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def _graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in MODULES.items():
        graph[name] = {t for tgt, _, _, _ in _imports(name, path)
                       if (t := _owner(tgt)) is not None and t != name}
    return graph


def _layer(module: str) -> int:
    head = module.split(".")[1] if "." in module else ""
    for i, names in enumerate(LAYERS):
        if head in names:
            return i
    raise AssertionError(f"{module} lies in no declared layer; declared: {LAYERS}")


def _strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(comp)

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_checks_see_the_imports():
    """The graph is not empty by mistake: known edges are found (relative, absolute, from-package imports)."""
    graph = _graph()
    assert "sblf_tools.model.vessel" in graph["sblf_tools.design.derive"] or \
        "sblf_tools.model.plant" in graph["sblf_tools.design.derive"]
    assert "sblf_tools.util.interrupt" in graph["sblf_tools.codegen.process"]
    assert "sblf_tools.cli.commands" in graph["sblf_tools.cli"]
    assert len(MODULES) > 80 and sum(map(len, graph.values())) > 300


def test_no_import_cycle():
    cycles = [sorted(c) for c in _strongly_connected(_graph()) if len(c) > 1]
    assert cycles == [], f"import cycles: {cycles}"


def test_every_import_goes_to_the_same_or_a_lower_layer():
    upward = sorted((a, b) for a, targets in _graph().items() for b in targets if _layer(b) > _layer(a))
    assert upward == [], f"imports of a higher layer: {upward}"


def test_only_the_command_line_imports_the_command_line():
    offenders = sorted((a, b) for a, targets in _graph().items() for b in targets
                       if b.startswith("sblf_tools.cli") and not a.startswith("sblf_tools.cli") and a != "sblf_tools.__main__")
    assert offenders == [], f"library modules importing sblf_tools.cli: {offenders}"


def test_no_private_name_is_imported_from_another_module():
    offenders = []
    for name, path in MODULES.items():
        for target, imported, node, _ in _imports(name, path):
            if imported and imported.startswith("_") and not imported.startswith("__") and _owner(target) != name:
                offenders.append(f"{name}:{node.lineno} imports {imported} from {target}")
    assert offenders == [], "\n".join(offenders)


def test_imports_inside_functions_are_only_of_lazy_dependencies_with_a_reason():
    offenders = []
    for name, path in MODULES.items():
        lines = path.read_text().splitlines()
        for target, _, node, in_function in _imports(name, path):
            if not in_function:
                continue
            top = target.split(".")[0]
            reason = "#" in lines[node.lineno - 1] or lines[node.lineno - 2].strip().startswith("#")
            if top not in LAZY_IMPORTS or not reason:
                offenders.append(f"{name}:{node.lineno} imports {target} inside a function"
                                 + ("" if top in LAZY_IMPORTS else f" (not one of {LAZY_IMPORTS})")
                                 + ("" if reason else " without a reason comment"))
    assert offenders == [], "\n".join(offenders)


def test_functions_are_short():
    long = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{name}.{node.name}: {n} lines")
    assert long == [], f"functions longer than {MAX_FUNCTION_LINES} lines: {long}"


def test_the_top_level_holds_a_handful_of_files():
    files = {p.name for p in PKG.iterdir() if p.is_file() and p.suffix == ".py"}
    assert files == TOP_LEVEL_FILES
    packages = {p.name for p in PKG.iterdir() if (p / "__init__.py").is_file()}
    assert packages == {names[0] if names[0] != "version" else "util" for names in LAYERS[:-1]} - {"run"}


@pytest.mark.parametrize("layer", ["util", "model", "design", "paper", "sim", "codegen", "plots", "studies", "verify",
                                   "certify", "report", "cli"])
def test_every_subpackage_has_a_short_public_face(layer):
    """Its __init__ re-exports explicitly (``__all__``) and holds no definitions of its own."""
    path = PKG / layer / "__init__.py"
    tree = ast.parse(path.read_text())
    assert ast.get_docstring(tree), f"{layer}/__init__.py has no docstring"
    names = [n for n in tree.body if isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "__all__" for t in n.targets)]
    assert names, f"{layer}/__init__.py has no __all__"
    defs = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
    assert defs == [], f"{layer}/__init__.py defines {defs}"


def test_importing_the_library_loads_no_command_module():
    code = ("import sys, sblf_tools, sblf_tools.report.paper, sblf_tools.studies.sweep, sblf_tools.studies.montecarlo, "
            "sblf_tools.verify; print(sorted(m for m in sys.modules if m.startswith('sblf_tools.cli')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
