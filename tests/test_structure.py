"""Layering: the library never imports the command line (no cycle cli -> run -> codegen -> cli)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "sblf_tools"
COMMAND_MODULES = {"cli.py", "cli_args.py", "sweep_cli.py", "report_cli.py", "montecarlo_cli.py", "__main__.py",
                   "codegen/cli.py", "verify/cli.py", "codegen/__init__.py", "verify/__init__.py"}


def _imported_modules(path: Path) -> set[str]:
    """Absolute dotted names of every sblf_tools module ``path`` imports (at any depth of the file)."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            found.add(mod)
            for alias in node.names:
                found.add(f"{mod}.{alias.name}")
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found


def test_no_library_module_imports_the_command_line():
    offenders = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = str(path.relative_to(PKG))
        if rel in COMMAND_MODULES:
            continue
        bad = {m for m in _imported_modules(path)
               if m in ("sblf_tools.cli", "sblf_tools.cli_args") or m.endswith((".cli.main", "_cli"))}
        if bad:
            offenders[rel] = sorted(bad)
    assert offenders == {}, f"library modules importing the command line: {offenders}"


def test_importing_the_library_loads_no_command_module():
    code = ("import sys, sblf_tools.run, sblf_tools.report, sblf_tools.sweep, sblf_tools.montecarlo, "
            "sblf_tools.robustness; print(sorted(m for m in sys.modules if m in ('sblf_tools.cli', "
            "'sblf_tools.cli_args', 'sblf_tools.sweep_cli', 'sblf_tools.report_cli', 'sblf_tools.montecarlo_cli')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
