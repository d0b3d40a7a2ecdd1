"""CHANGELOG.md's moved paths: every new path it names exists (module, or a name in a module)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

CHANGELOG = Path(__file__).resolve().parents[1] / "CHANGELOG.md"
MOVE = re.compile(r"^- `(sblf_tools[\w.]*)` -> `(sblf_tools[\w.]*)`")


def _resolve(path: str):
    parts = path.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ModuleNotFoundError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(path)


def test_every_new_path_of_the_changelog_exists():
    moves = [m.groups() for line in CHANGELOG.read_text().splitlines() if (m := MOVE.match(line))]
    assert len(moves) > 60  # the module moves and the names that changed module
    missing = []
    for old, new in moves:
        try:
            _resolve(new)
        except (ModuleNotFoundError, AttributeError) as exc:
            missing.append(f"{old} -> {new}: {exc}")
    assert missing == [], "\n".join(missing)


def test_the_old_top_level_modules_are_gone():
    """A moved module leaves no stub behind (one path per object)."""
    pkg = CHANGELOG.parent / "sblf_tools"
    olds = [old for line in CHANGELOG.read_text().splitlines() if (m := MOVE.match(line))
            for old in [m.group(1)] if old.count(".") == 1]
    assert olds
    left = [o for o in olds if (pkg / (o.split(".")[1] + ".py")).exists() and o not in ("sblf_tools.run",)]
    assert left == []
