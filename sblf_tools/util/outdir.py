"""Output directories that never lose a user's file.

Every command that writes a directory claims it first (:func:`claim`), before any long work:

- a path that is a file, lies below a file, or cannot be written is refused (one line, exit 2);
- a directory holding files that sblf did not write is refused unless ``force=True`` (``--force``),
  and even then those files are never deleted;
- what the command writes is listed in the directory's manifest ``.sblf-outputs.json`` (sorted relative
  paths, nothing machine-dependent), so that a later run may replace or remove *its own* earlier outputs
  (a stale ``p.txt`` of a parametric export, the figures of an earlier run set) and nothing else.

Manifests nest: a file is sblf's when the manifest of its directory or of any ancestor up to the claimed
directory lists it (``sblf reproduce`` claims ``reports/paper``; the sweep and the verification it runs
claim their sub-directories).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from .atomic import write_text_atomic
from .errors import UsageError

__all__ = ["MANIFEST", "OutDir", "claim", "check_writable_dir", "probe_write", "ours"]

MANIFEST = ".sblf-outputs.json"


def _first_file_ancestor(path: Path) -> Path | None:
    for parent in [path, *path.parents]:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def probe_write(directory: Path) -> None:
    """Create and remove an empty file in ``directory`` (OSError if that is not possible): os.access cannot
    tell, e.g. for root on a read-only mount."""
    probe = directory / f".sblf-write-test.{os.getpid()}"
    probe.write_bytes(b"")
    probe.unlink()


def check_writable_dir(path, option: str = "--out") -> Path:
    """Create ``path`` (with parents) and check that a file can be written in it; UsageError otherwise."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path} exists and is not a directory; valid: a directory (new or existing)")
    blocker = _first_file_ancestor(path)
    if blocker is not None:
        raise UsageError(f"{option} {path} lies below {blocker}, which is a file; valid: a directory path")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe_write(path)
    except OSError as exc:
        raise UsageError(f"{option} {path} is not writable ({exc.strerror or exc}); valid: a directory you can "
                         f"write to") from None
    return path


def _read_manifest(directory: Path) -> set[str]:
    try:
        data = json.loads((directory / MANIFEST).read_text())
        return {str(f) for f in data.get("files", [])}
    except (OSError, ValueError, AttributeError):
        return set()


def ours(root: Path) -> set[str]:
    """Relative paths (posix) under ``root`` that a manifest in ``root`` or below it lists."""
    found: set[str] = set()
    for manifest in root.rglob(MANIFEST):
        base = manifest.parent
        rel_base = base.relative_to(root).as_posix()
        prefix = "" if rel_base == "." else rel_base + "/"
        found.add(prefix + MANIFEST)
        found.update(prefix + f for f in _read_manifest(base))
    return found


def _all_files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file() or p.is_symlink())


@dataclass
class OutDir:
    """A claimed output directory: record what is written, then :meth:`finish` (manifest, stale removal)."""

    path: Path
    command: str
    previous: set[str] = field(default_factory=set)  # what earlier sblf runs wrote here
    written: set[str] = field(default_factory=set)

    def file(self, rel: str) -> Path:
        """The path of output ``rel`` (recorded as written by this command)."""
        self.written.add(Path(rel).as_posix())
        target = self.path / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def record(self, *rels: str) -> None:
        self.written.update(Path(r).as_posix() for r in rels)

    def finish(self, remove_stale: bool = True) -> list[str]:
        """Write the manifest; remove the files an earlier run of sblf wrote that this one did not."""
        stale = sorted(self.previous - self.written - {MANIFEST}) if remove_stale else []
        for rel in stale:
            p = self.path / rel
            if p.is_file() or p.is_symlink():
                p.unlink()
        for rel in stale:  # empty directories left behind by own files
            for parent in (self.path / rel).parents:
                if parent == self.path or not parent.is_dir() or any(parent.iterdir()):
                    break
                parent.rmdir()
        kept = self.written if remove_stale else self.written | self.previous
        write_text_atomic(self.path / MANIFEST, json.dumps({"tool": "sblf_tools", "command": self.command,
                                                          "files": sorted(kept - {MANIFEST})}, indent=1) + "\n")
        return stale


def claim(path, command: str, force: bool = False, option: str = "--out") -> OutDir:
    """Claim ``path`` as the output directory of ``command`` (see the module docstring)."""
    root = check_writable_dir(path, option)
    previous = _read_manifest(root)
    mine = ours(root)
    foreign = [f for f in _all_files(root) if f not in mine and not f.startswith(".sblf-write-test.")]
    if foreign and not force:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise UsageError(f"{option} {root} holds {len(foreign)} file{'s' if len(foreign) != 1 else ''} that sblf did "
                         f"not write ({shown}); valid: an empty or new directory, one written by sblf, or --force "
                         f"(same-named files are then replaced; no other file is touched)")
    return OutDir(root, command, previous)
