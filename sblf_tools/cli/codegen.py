"""``sblf codegen`` (export) and ``sblf cache info|clear``.

Every bad input is refused before the long work with one line and exit code 2 (``UsageError``,
``ConfigError``, ``CacheError``): the configuration, the build cache, the compiler, then ``--out``
(claimed through :mod:`sblf_tools.util.outdir`). What ``--out`` receives is deterministic: the same input
gives byte-identical files, with no absolute path and no time in them; the machine's side of a run
(wall times, the cache entry, the compiler's path) goes to the untracked ``timings.json``.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

from ..codegen.build import build_library, stderr_note
from ..codegen.cache import BuildCache, pid_alive
from ..codegen.compiler import (
    LIB_NAME,
    SIM_NAME,
    BuildOptions,
    compiler_available,
)
from ..codegen.exporting import MANIFEST, entry_summary, export
from ..paper.config import resolve
from ..util import outdir as outdir_mod
from ..util.errors import CompileError, UsageError
from ..util.provenance import TIMINGS_FILE
from .args import add_design_args, prepare_from_args
from .args import user_config as _user_config

__all__ = ["register_cli"]


# what a run killed mid-write leaves in --out (ours by name: see _copy_atomic, jsonio, outdir.finish)
_TEMP_RE = re.compile(r"^\.(?:sblf-tmp-(\d+)-.+|.+\.(\d+)\.tmp)$")  # util.atomic.temp_name (and older exports)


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
