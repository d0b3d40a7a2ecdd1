"""What a result was computed with, split by whether it can be committed.

``versions()`` is deterministic on a machine (package versions and the source hash): it goes into every
output. ``environment()`` and wall times are machine- and moment-dependent: they go only into the
untracked ``timings.json`` of an output directory (:func:`write_timings`), so that a committed report
regenerates byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import casadi
import numpy

from ..version import __version__
from .atomic import write_json_atomic

__all__ = ["versions", "environment", "source_hash", "write_timings", "TIMINGS_FILE"]

TIMINGS_FILE = "timings.json"  # machine-dependent data of an output directory (git-ignored)


def source_hash(root: Path | None = None) -> str:
    """SHA-256 over the package and derivations sources (what a result was computed with)."""
    root = root or Path(__file__).resolve().parents[2]  # sblf_tools/util/provenance.py -> the project root
    h = hashlib.sha256()
    files = sorted((root / "sblf_tools").rglob("*.py")) + sorted((root / "sblf_tools").rglob("*.in"))
    files += sorted((root / "derivations").glob("*.py"))
    for path in files:
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes().replace(b"\r\n", b"\n"))
        h.update(b"\0")
    return h.hexdigest()


def _package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def versions() -> dict:
    """Package versions and the source hash (the same on every run from one checkout and one venv)."""


    return {
        "sblf_tools": __version__,
        "casadi": casadi.__version__,
        "numpy": numpy.__version__,
        "scipy": _package_version("scipy"),
        "python-flint": _package_version("python-flint"),
        "source_hash": source_hash(),
    }


def _git_commit() -> str | None:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, check=True)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def environment() -> dict:
    """Machine-dependent provenance: interpreter, platform, checkout commit, CPU count."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "git_commit": _git_commit(),
        "cpus": os.cpu_count(),
    }


def write_timings(out_dir, section: str, data, merge: bool = True) -> Path:
    """Record ``data`` (wall times and the like) under ``section`` of ``out_dir/timings.json``.

    ``merge=True`` keeps the other sections of an existing file (``sblf reproduce`` collects the timings
    of all its parts in one file). Written atomically; never committed (see .gitignore).
    """
    path = Path(out_dir) / TIMINGS_FILE
    payload: dict = {}
    if merge and path.exists():
        try:
            payload = json.loads(path.read_text())
        except (OSError, ValueError):
            payload = {}
    payload["environment"] = environment()
    payload[section] = data
    write_json_atomic(path, payload)
    return path
