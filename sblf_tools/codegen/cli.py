"""``sblf codegen`` (export) and ``sblf cache info|clear``."""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from ..cache import BuildCache
from .build import build_library
from .compiler import LIB_NAME, SIM_NAME, CompileError, compiler_available
from .library import CompiledLibrary

__all__ = ["export", "register_cli"]


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def export(
    library: CompiledLibrary, out_dir, extra: dict | None = None, data_files: dict[str, str] | None = None
) -> Path:
    """Copy a built library's files into ``out_dir`` and write ``out_dir/manifest.json`` last.

    ``extra`` is merged into the manifest; ``data_files`` (name -> text) are written alongside
    (e.g. the scenario's initial state). Each file is replaced atomically.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in library.manifest["files"]:
        src = library.path / name
        tmp = out / f".{name}.tmp"
        shutil.copy2(src, tmp)
        os.replace(tmp, out / name)
    for name, text in (data_files or {}).items():
        _write_atomic(out / name, text.encode())
    manifest = dict(library.manifest)
    manifest.update(extra or {})
    manifest["data_files"] = sorted(data_files or {})
    manifest["cache_entry"] = str(library.path)
    _write_atomic(out / "manifest.json", (json.dumps(manifest, indent=2) + "\n").encode())
    return out


def _numbers_text(values, comment: str) -> str:
    return f"# {comment}\n" + "\n".join(repr(float(v)) for v in np.asarray(values, dtype=float).ravel()) + "\n"


def _cmd_codegen(args) -> int:
    from ..cli import UsageError, _user_config
    from ..run import prepare

    prep = prepare(_user_config(args), args.law, args.variant, parametric=args.parametric)  # validates first
    if not compiler_available():
        raise UsageError("sblf codegen needs a C compiler (set CC or install gcc); none was found")
    sc = prep.scenario
    loop = prep.loop
    t0 = time.perf_counter()
    try:
        lib = build_library(loop, sc.method)
    except CompileError as exc:
        print(f"sblf: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    data = {
        "x0.txt": _numbers_text(prep.x0(), f"initial state of the scenario ({loop.n_states} values: eta, v, W_hat)")
    }
    if loop.is_parametric:
        data["p.txt"] = _numbers_text(loop.p_value, "runtime parameters p of the scenario (PARAM_LAYOUT order)")
    out = Path(args.out)
    run_cmd = (
        f"{out / SIM_NAME} --x0 {out / 'x0.txt'}"
        + (f" --p {out / 'p.txt'}" if loop.is_parametric else "")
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
    export(lib, out, extra, data)
    if not args.quiet:
        m = lib.manifest
        how = (
            f"compiled in {m['timings']['compile_s']:.1f} s"
            if lib.built
            else f"reused the cached build (no compile, {wall:.2f} s)"
        )
        print(
            f"sblf codegen: {prep.law} ({prep.variant}), {sc.method}, {loop.n_states} states"
            f"{', parametric' if loop.is_parametric else ''}: {how}\n"
            f"  {LIB_NAME}.c: {m['sizes']['source_bytes'] / 1024:.0f} KiB, {m['sizes']['source_lines']} lines; "
            f"hash {m['hash'][:16]}; cache {lib.path}\n"
            f"  wrote {out}/: {', '.join(sorted([*m['files'], *data]))}, manifest.json\n"
            f"  run: {run_cmd}",
            file=sys.stderr,
        )
    return 0


def _fmt_bytes(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 1024:.0f} KiB"


def _cmd_cache_info(args) -> int:
    cache = BuildCache()
    rows = cache.entries()
    if args.json:
        json.dump({"root": str(cache.root), "entries": rows}, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
        return 0
    source = "SBLF_CACHE_DIR" if os.environ.get("SBLF_CACHE_DIR") else "default"
    print(f"cache: {cache.root} ({source})")
    total = 0
    for row in rows:
        total += row["bytes"]
        if row["kind"] == "entry":
            m = row["manifest"] or {}
            model = m.get("model", {})
            print(
                f"  {row['name']}  {model.get('law', '?')}/{model.get('variant', '?')} {model.get('method', '?')}"
                f"{' parametric' if model.get('parametric') else ''}, {model.get('n_states', '?')} states, "
                f"{_fmt_bytes(row['bytes'])}, built {m.get('created', '?')} in "
                f"{m.get('timings', {}).get('compile_s', '?')} s, {m.get('compiler', {}).get('version', '?')}"
            )
        else:
            print(f"  {row['name']}  {row['kind']} build (never loaded), {_fmt_bytes(row['bytes'])}")
    n_entries = sum(r["kind"] == "entry" for r in rows)
    n_tmp = len(rows) - n_entries
    print(f"{n_entries} entries, {n_tmp} temporary, {_fmt_bytes(total)} in total")
    return 0


def _cmd_cache_clear(args) -> int:
    cache = BuildCache()
    res = cache.clear()
    print(f"cache: removed {res['removed']} directories ({_fmt_bytes(res['bytes'])}) from {res['root']}")
    if res["skipped"]:
        print(f"  kept {len(res['skipped'])} in use by a running build: {', '.join(res['skipped'])}")
    return 0


def register_cli(sub) -> None:
    """Add ``sblf codegen`` and ``sblf cache info|clear`` to the ``sblf`` command (cli._extensions)."""
    from ..cli import add_design_args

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
    p.add_argument("--quiet", action="store_true", help="no summary on stderr")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_codegen)

    c = sub.add_parser("cache", help="the build cache of compiled libraries")
    cs = c.add_subparsers(dest="cache_command", required=True)
    info = cs.add_parser("info", help="where the cache is and what it holds")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=_cmd_cache_info)
    clear = cs.add_parser("clear", help="remove every cached build (not those being built right now)")
    clear.set_defaults(func=_cmd_cache_clear)
