"""``sblf codegen`` (export) and ``sblf cache info|clear``.

Every bad input is refused before the long work with one line and exit code 2 (``UsageError``,
``ConfigError``, ``CacheError``): the configuration, the build cache, the compiler, then ``--out``
(claimed through :mod:`sblf_tools.outdir`). What ``--out`` receives is deterministic: the same input
gives byte-identical files, with no absolute path and no time in them; the machine's side of a run
(wall times, the cache entry, the compiler's path) goes to the untracked ``timings.json``.
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .. import outdir as outdir_mod
from ..cache import BuildCache, pid_alive
from ..errors import UsageError
from ..provenance import TIMINGS_FILE, versions, write_timings
from .build import build_library, portable_argv, stderr_note
from .compiler import (
    BASE_CFLAGS,
    LIB_NAME,
    SILENCED_WARNINGS,
    SIM_NAME,
    TUNING_CFLAGS,
    WARNING_CFLAGS,
    BuildOptions,
    CompileError,
    compiler_available,
)
from .library import CompiledLibrary

__all__ = ["export", "export_manifest", "register_cli"]

MANIFEST = "manifest.json"

# what a run killed mid-write leaves in --out (ours by name: see _copy_atomic, jsonio, outdir.finish)
_TEMP_RE = re.compile(r"^\.(?:sblf-tmp-(\d+)-.+|(?:timings\.json|\.sblf-outputs\.json)\.(\d+)\.tmp)$")


def _copy_atomic(data: bytes | Path, dst: Path) -> None:
    """Write ``dst`` through a temporary file beside it: a reader sees the old file or the new, whole."""
    tmp = dst.with_name(f".sblf-tmp-{os.getpid()}-{dst.name}")
    if isinstance(data, Path):
        shutil.copy2(data, tmp)  # keeps the mode (sblf_sim stays executable)
    else:
        tmp.write_bytes(data)
    os.replace(tmp, dst)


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

    ``out`` is an :class:`~sblf_tools.outdir.OutDir` already claimed, or a path (claimed here: a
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
        _copy_atomic(library.path / name, od.file(name))
    for name, text in data_files.items():
        _copy_atomic(text.encode(), od.file(name))
    manifest = export_manifest(library.manifest, extra, data_files, label)
    _copy_atomic((json.dumps(manifest, indent=2) + "\n").encode(), od.file(MANIFEST))
    write_timings(od.path, "codegen", _timings(library, wall_s), merge=False)
    od.record(TIMINGS_FILE)
    od.finish()
    return od.path


def _numbers_text(values, comment: str) -> str:
    return f"# {comment}\n" + "\n".join(repr(float(v)) for v in np.asarray(values, dtype=float).ravel()) + "\n"


def _check_compiler() -> None:
    if compiler_available():
        return
    cc = os.environ.get("CC") or None
    which = f"CC={cc!r}" if cc else "the default compiler 'cc' ($CC unset)"
    raise UsageError(f"sblf codegen needs a C compiler: {which} cannot compile a C99 program; valid: CC set to a "
                     f"working C compiler command (e.g. CC=gcc), or gcc installed")


def _inside(path: Path, root: Path) -> bool:
    path, root = path.resolve(), root.resolve()
    return path == root or root in path.parents


def _remove_dead_temp_files(out: Path) -> None:
    """Remove what a killed export left in ``out`` (ours by name, of a dead pid), which ``claim`` would
    take for a file sblf did not write."""
    if not out.is_dir():
        return
    for f in out.iterdir():
        m = _TEMP_RE.match(f.name)
        if m and f.is_file() and not pid_alive(int(m[1] or m[2])):
            f.unlink(missing_ok=True)


def _claim_out(path: str, cache: BuildCache, force: bool) -> outdir_mod.OutDir:
    out = Path(path)
    if _inside(out, cache.root):
        raise UsageError(f"--out {out} lies inside the build cache {cache.describe()}; valid: a directory outside it")
    _remove_dead_temp_files(out)
    return outdir_mod.claim(out, "codegen", force=force)


def _label(args) -> str:
    """law/variant/scenario (+ the config file's name): how the entry is named in ``sblf cache info``."""
    if getattr(args, "design", None):
        return f"{Path(args.design).stem}/{args.variant or 'default'}" + (f"/{args.law}" if args.law else "")
    label = f"{args.law or 'sblf-nn'}/{args.variant or 'printed'}/{args.scenario}"
    return label + (f"+{Path(args.config).name}" if args.config else "")


def _cmd_codegen(args) -> int:
    from ..cli_args import prepare_from_args
    from ..cli_args import user_config as _user_config
    from ..config import resolve

    user = _user_config(args)
    # every configuration value (ConfigError) or declaration field (DeclarationError) checked before anything is created
    prep = prepare_from_args(args, user, parametric=args.parametric) if args.design else None
    if prep is None:
        resolve(user)
    cache = BuildCache()
    cache.check(write=True)
    _check_compiler()
    od = _claim_out(args.out, cache, args.force)
    if prep is None:
        prep = prepare_from_args(args, user, parametric=args.parametric)
    sc, loop = prep.scenario, prep.loop
    t0 = time.perf_counter()
    try:
        lib = build_library(loop, sc.method, options=BuildOptions(fast=True) if args.fast else None, cache=cache,
                            label=_label(args) + ("/fast" if args.fast else ""), note=None if args.quiet else stderr_note)
    except CompileError as exc:
        print(f"sblf: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    data = {
        "x0.txt": _numbers_text(prep.x0(), f"initial state of the scenario ({loop.n_states} values: eta, v, W_hat)")
    }
    if loop.is_parametric:
        layout = ", ".join(f"{k} {r}x{c}" for k, (r, c) in (loop.design.param_layout or ()))
        data["p.txt"] = _numbers_text(loop.p_value, f"runtime parameters p of the scenario ({layout or 'PARAM_LAYOUT'} order)")
    run_cmd = (  # relative: run inside the directory (no path of this machine in the manifest)
        f"./{SIM_NAME} --x0 x0.txt" + (" --p p.txt" if loop.is_parametric else "")
        + f" --dt {sc.dt!r} --steps {sc.n_steps} --every {sc.store_every} --out run.csv"
    )
    extra = {
        "scenario": {
            "dt": sc.dt,
            "n_steps": sc.n_steps,
            "store_every": sc.store_every,
            "divergence_limit": sc.divergence_limit,
            "x0_file": "x0.txt",
            "p_file": "p.txt" if loop.is_parametric else None,
            "run": run_cmd,
        }
    }
    out = export(lib, od, extra, data, label=_label(args), wall_s=wall)
    if not args.quiet:
        m = lib.manifest
        how = (f"compiled in {m['timings']['compile_s']:.1f} s" if lib.built
               else f"reused the cached build (no compile, {wall:.2f} s)")
        print(
            f"sblf codegen: {prep.law} ({prep.variant}), {sc.method}, {loop.n_states} states"
            f"{', parametric' if loop.is_parametric else ''}: {how}\n"
            f"  {LIB_NAME}.c: {m['sizes']['source_bytes'] / 1024:.0f} KiB, {m['sizes']['source_lines']} lines; "
            f"hash {m['hash'][:16]}; cache {lib.path}\n"
            f"  wrote {out}/: {', '.join(sorted([*m['files'], *data]))}, {MANIFEST} ({TIMINGS_FILE}: timings)\n"
            f"  run (in {out}): {run_cmd}",
            file=sys.stderr,
        )
    return 0


def _fmt_bytes(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 1024:.0f} KiB"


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


def _cmd_cache_info(args) -> int:
    cache = BuildCache()
    rows = cache.entries()  # CacheError (exit 2) if the root is a file or unreadable
    if args.json:
        json.dump({"root": str(cache.root), "source": cache.source, "entries": rows}, sys.stdout, indent=2,
                  default=str)
        sys.stdout.write("\n")
        return 0
    print(f"cache: {cache.describe()}")
    total = 0
    for row in rows:
        total += row["bytes"]
        if row["kind"] == "entry":
            m = row["manifest"] or {}
            built = f"built {m.get('created', '?')} in {(m.get('timings') or {}).get('compile_s', '?')} s"
            print(f"  {row['name']}  {entry_summary(row['manifest'])}; {_fmt_bytes(row['bytes'])}, {built}")
        elif row["kind"] in ("building", "incomplete"):
            who = f"pid {row['pid']}" + (f" on {row['host']}" if row.get("host") else "")
            state = "in progress" if row["kind"] == "building" else "of a dead builder (never loaded; the next build removes it)"
            print(f"  {row['name']}  temporary build {state}, {who}, {_fmt_bytes(row['bytes'])}")
        else:
            print(f"  {row['name']}  not an sblf entry, {_fmt_bytes(row['bytes'])}")
    n_entries = sum(r["kind"] == "entry" for r in rows)
    print(f"{n_entries} entries, {len(rows) - n_entries} other, {_fmt_bytes(total)} in total")
    return 0


def _cmd_cache_clear(args) -> int:
    res = BuildCache().clear()  # CacheError (exit 2) if the root is a file or not writable
    print(f"cache: removed {res['removed']} directories ({_fmt_bytes(res['bytes'])}) from {res['root']}")
    if res["skipped"]:
        print(f"  kept {len(res['skipped'])} in use by a running build: {', '.join(res['skipped'])}")
    return 0


def register_cli(sub) -> None:
    """Add ``sblf codegen`` and ``sblf cache info|clear`` to the ``sblf`` command (cli._extensions)."""
    from ..cli_args import add_design_args

    p = sub.add_parser(
        "codegen",
        help="generate and compile the C library and the standalone sblf_sim",
        description="Generate sblf_codegen.c/.h (controller, model, steps, rollout), compile them into "
        "libsblf_codegen.so and the standalone program sblf_sim, write DIR/manifest.json. "
        "Builds are cached (see `sblf cache info`).",
    )
    add_design_args(p)
    p.add_argument("--parametric", action="store_true",
                   help="gains, barrier, NN rates and width as runtime inputs p (one library for a sweep)")
    p.add_argument("--fast", action="store_true",
                   help="opt-in fast mode: -O3 -march=native, a fast-math subset, vector exp (not bitwise equal to "
                        "the CasADi backend; the library runs on this CPU model only)")
    p.add_argument("--quiet", action="store_true", help="no progress or summary on stderr")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--force", action="store_true",
                   help="write into a DIR holding files sblf did not write (same-named files are replaced, "
                        "no other file is touched)")
    p.set_defaults(func=_cmd_codegen)

    c = sub.add_parser("cache", help="the build cache of compiled libraries")
    cs = c.add_subparsers(dest="cache_command", required=True)
    info = cs.add_parser("info", help="where the cache is and what it holds")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=_cmd_cache_info)
    clear = cs.add_parser("clear", help="remove every cached build (not those being built right now)")
    clear.set_defaults(func=_cmd_cache_clear)
