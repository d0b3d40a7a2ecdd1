"""A built library's files copied into an output directory with a deterministic manifest, and the one-line
summary of a cache entry."""

from __future__ import annotations

import copy
import json
from pathlib import Path

from ..util import outdir as outdir_mod
from ..util.atomic import copy_atomic
from ..util.provenance import TIMINGS_FILE, versions, write_timings
from .build import portable_argv
from .compiler import BASE_CFLAGS, SILENCED_WARNINGS, TUNING_CFLAGS, WARNING_CFLAGS
from .library import CompiledLibrary

__all__ = ["MANIFEST", "export", "export_manifest", "entry_summary"]


MANIFEST = "manifest.json"


def export_manifest(manifest: dict, extra: dict | None = None, data_files=(), label: str | None = None) -> dict:
    """The manifest of an export: the cache entry's without what depends on the machine or the moment.

    Dropped: ``created``, ``timings``, the compiler's resolved path (all in timings.json); an absolute
    compiler command is reduced to its program name. Added: ``versions`` (provenance), ``label`` of this
    export, ``data_files``, and ``extra``.
    """
    m = copy.deepcopy(manifest)
    for key in ("created", "timings", "cache_entry"):
        m.pop(key, None)
    compiler = m.get("compiler", {})
    compiler.pop("path", None)
    if "command" in compiler:
        compiler["command"] = portable_argv(compiler["command"])
    m.setdefault("model", {})["label"] = label
    m["versions"] = versions()
    m.update(extra or {})
    m["data_files"] = sorted(data_files)
    return m


def _timings(library: CompiledLibrary, wall_s: float | None) -> dict:
    m = library.manifest
    return {
        "built_now": library.built,
        "wall_s": None if wall_s is None else round(wall_s, 3),
        "cache_entry": str(library.path),
        "entry_created": m.get("created"),
        "entry_timings": m.get("timings"),
        "compiler": {"path": m.get("compiler", {}).get("path"), "command": m.get("compiler", {}).get("command")},
    }


def export(library: CompiledLibrary, out, extra: dict | None = None, data_files: dict[str, str] | None = None,
           *, label: str | None = None, wall_s: float | None = None) -> Path:
    """Copy a built library's files into ``out`` and write ``out/manifest.json`` after them.

    ``out`` is an :class:`~sblf_tools.util.outdir.OutDir` already claimed, or a path (claimed here: a
    directory holding files sblf did not write is refused). ``extra`` is merged into the manifest;
    ``data_files`` (name -> text) are written alongside (e.g. the scenario's initial state). Every
    file is replaced atomically; files an earlier export wrote and this one does not (a parametric
    export's ``p.txt``) are removed, no other file is touched.
    """
    od = out if isinstance(out, outdir_mod.OutDir) else outdir_mod.claim(out, "codegen")
    data_files = data_files or {}
    # list what is about to be written before writing it: if this export is killed half-way, the next
    # one still recognises every file here as sblf's (stale ones are removed by the final finish())
    od.record(*library.manifest["files"], *data_files, MANIFEST, TIMINGS_FILE)
    od.finish(remove_stale=False)
    for name in library.manifest["files"]:
        copy_atomic(library.path / name, od.file(name))
    for name, text in data_files.items():
        copy_atomic(text.encode(), od.file(name))
    manifest = export_manifest(library.manifest, extra, data_files, label)
    copy_atomic((json.dumps(manifest, indent=2) + "\n").encode(), od.file(MANIFEST))
    write_timings(od.path, "codegen", _timings(library, wall_s), merge=False)
    od.record(TIMINGS_FILE)
    od.finish()
    return od.path


_DEFAULT_FLAGS = {*BASE_CFLAGS, *WARNING_CFLAGS, *SILENCED_WARNINGS, *(f for fs in TUNING_CFLAGS.values() for f in fs)}


def entry_summary(manifest: dict | None) -> str:
    """What tells one cache entry from another: label, method, states, parameters hash, flags, compiler.

    The parameters hash (8 hex digits of ``model.params_sha256``) differs between two builds of one
    law that differ in gains, barrier or NN rates; a parametric library takes them at run time.
    """
    m = manifest or {}
    model = m.get("model") or {}
    label = model.get("label") or f"{model.get('law', '?')}/{model.get('variant', '?')}"
    if model.get("parametric"):
        params = f"parametric (p at run time, {model.get('n_p', '?')} values)"
    else:
        digest = model.get("params_sha256")
        params = f"params {digest[:8]}" if isinstance(digest, str) else "params ?"
    compiler = m.get("compiler") or {}
    flags = " ".join(f for f in compiler.get("cflags", []) if f not in _DEFAULT_FLAGS) or "?"
    return (f"{label}  {model.get('method', '?')}, {model.get('n_states', '?')} states, {params}, {flags}, "
            f"{compiler.get('version', '?')}")
