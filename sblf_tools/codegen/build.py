"""Compiling a generated model into a shared library and ``sblf_sim``, through the hash-keyed build cache."""

from __future__ import annotations

import copy
import datetime
import logging
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Callable

import casadi as ca

from ..design.closed_loop import ClosedLoop
from ..util import interrupt
from ..util.errors import CompileError, CompilerNotFound
from .c_sources import MAKEFILE
from .cache import BuildCache, content_key, file_sha256
from .compiler import (
    ERR_TAIL_LINES,
    KEY_SCHEMA,
    LDLIBS,
    LIB_NAME,
    SILENCED_WARNINGS,
    SIM_NAME,
    SO_NAME,
    TUNING_CFLAGS,
    BuildOptions,
    Compiler,
    cc_command,
    find_compiler,
)
from .library import CompiledLibrary
from .process import run_parallel
from .sources import Sources, generate_sources

__all__ = ["build_library", "set_build_notes", "stderr_note", "portable_argv", "DEFAULT_NOTE"]


log = logging.getLogger(__name__)


Note = Callable[[str], None]


def stderr_note(text: str) -> None:
    """The default note: one line on stderr (a first compile of the NN law stalls for ~3 s)."""
    print(text, file=sys.stderr, flush=True)


_NOTE: Note | None = stderr_note
DEFAULT_NOTE = object()  # "the process-wide default" (None already means silent)


def set_build_notes(note: Note | None) -> Note | None:
    """Set the process-wide default for :func:`build_library`'s ``note`` (None: silent); returns the old one.

    For callers that cannot pass ``note`` down (``sblf simulate --quiet`` builds through run.py).
    """
    global _NOTE
    old, _NOTE = _NOTE, note
    return old


def portable_argv(argv) -> list[str]:
    """The compiler command as written into outputs: an absolute program path becomes its name, so that
    no output holds a path of this machine (``make CC=...`` names another compiler)."""
    argv = list(argv)
    if argv and os.path.isabs(argv[0]):
        argv[0] = os.path.basename(argv[0])
    return argv


def _estimate_s(source_bytes: int) -> tuple[int, int]:
    """A rough range of the compile time at -O2 from the C size: ~2.9 s for the NN law's 294 KiB on a
    2-core VM, gcc 12 (measured, with its node-wise work as loops; the former unrolled 486 KiB took ~8.5 s);
    at least 1 s."""
    mid = source_bytes / 294e3 * 2.9
    return max(1, round(mid * 0.9)), max(2, round(mid * 1.6))


def _compiling_note(sources: Sources, root: Path) -> str:
    m = sources.model
    lo, hi = _estimate_s(len(sources.files[f"{LIB_NAME}.c"].encode()))
    return (f"  compiling the closed loop ({m['law']} {m['variant']}, {m['n_states']} states) to C: first build "
            f"~{lo}-{hi} s, then cached in {root}")


def _build(tmp: Path, sources: Sources, cc: Compiler, cflags: list[str], label: str | None = None) -> dict:
    """Write the sources into ``tmp``, compile, link, and return the manifest (without the hash)."""
    makefile = MAKEFILE.format(
        cc=shlex.join(portable_argv(cc.argv)), cflags=" ".join(cflags), ldlibs=" ".join(LDLIBS), lib=LIB_NAME,
        sim=SIM_NAME, so=SO_NAME,
    )
    texts = {**sources.files, "Makefile": makefile}
    for name, text in texts.items():
        (tmp / name).write_text(text)
    lib_o, sim_o = f"{LIB_NAME}.o", f"{SIM_NAME}.o"
    compile_cmds = [
        [*cc.argv, *cflags, "-c", f"{LIB_NAME}.c", "-o", lib_o],
        [*cc.argv, *cflags, "-c", f"{SIM_NAME}.c", "-o", sim_o],
    ]
    link_cmds = [
        [*cc.argv, "-shared", lib_o, "-o", SO_NAME, *LDLIBS],
        [*cc.argv, sim_o, lib_o, "-o", SIM_NAME, *LDLIBS],
    ]
    t0 = time.perf_counter()
    log.info("compiling %s for %s/%s in %s", LIB_NAME, sources.model["law"], sources.model["variant"], tmp)
    for cmds in (compile_cmds, link_cmds):
        failures = run_parallel(cmds, tmp, ERR_TAIL_LINES)
        if failures:
            raise CompileError("C compilation failed in " + str(tmp) + ":\n" + "\n\n".join(failures))
    compile_s = time.perf_counter() - t0
    for obj in (lib_o, sim_o):
        (tmp / obj).unlink()
    c_text = sources.files[f"{LIB_NAME}.c"]
    names = [*texts, SO_NAME, SIM_NAME]
    files = {name: {"sha256": file_sha256(tmp / name), "bytes": (tmp / name).stat().st_size} for name in names}
    return {
        "schema": 1,
        "name": LIB_NAME,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "model": {**sources.model, "label": label},
        "functions": sources.functions,
        "compiler": {
            "command": list(cc.argv),
            "path": cc.path,
            "version": cc.version,
            "family": cc.family,
            "cflags": cflags,
            "fast": sources.fast,
            "tuning": {
                f: "gcc -O2 vectorises no loop that needs a runtime alias check; the MX step's vector loops all do"
                for f in TUNING_CFLAGS.get(cc.family, ())
            },
            "ldlibs": list(LDLIBS),
            "silenced_warnings": SILENCED_WARNINGS,
        },
        "casadi_version": ca.__version__,
        "casadi_real": "double",
        "casadi_real_size": 8,
        "casadi_int": "long long int",
        "sizes": {
            "source_bytes": len(c_text.encode()),
            "source_lines": c_text.count("\n"),
            "library_bytes": files[SO_NAME]["bytes"],
            "program_bytes": files[SIM_NAME]["bytes"],
        },
        "timings": {"generate_s": round(sources.generate_s, 4), "compile_s": round(compile_s, 3)},
        "commands": [shlex.join(portable_argv(c[: len(cc.argv)]) + c[len(cc.argv):]) for c in compile_cmds + link_cmds],
        "files": files,
        "library": SO_NAME,
        "program": SIM_NAME,
    }


def _key(sources: Sources, cc: Compiler, cflags: list[str]) -> str:
    parts = [
        ("schema", KEY_SCHEMA),
        ("casadi", ca.__version__),
        ("compiler", cc.identity),
        ("command", shlex.join(cc.argv)),
        ("cflags", "\0".join(cflags)),
        ("ldlibs", "\0".join(LDLIBS)),
    ]
    parts += sorted(sources.files.items())
    return content_key(parts)


_LOADED: dict[str, "CompiledLibrary"] = {}


def build_library(
    loop: ClosedLoop,
    method: str = "rk4",
    options: BuildOptions | None = None,
    cache: BuildCache | None = None,
    *,
    label: str | None = None,
    note=DEFAULT_NOTE,
) -> "CompiledLibrary":
    """Generate, compile (or reuse from the build cache) and load the library of ``loop``.

    The sources are generated in memory (~0.2 s for the NN law) and hashed with the compiler's
    identity, the flags and the CasADi version; an intact cache entry with that key is loaded
    without compiling, anything else is built in a temporary directory and published atomically
    (see :mod:`sblf_tools.codegen.cache`).

    ``label`` (e.g. ``"sblf-nn/printed/paper"``) is recorded in the manifest of a new build, for
    ``sblf cache info``; it does not enter the key. ``note(text)`` is called once, just before an
    actual compile (never on a cache hit); default: one line on stderr (see :func:`set_build_notes`),
    None: silent.

    Raises
    ------
    CompilerNotFound
        No working C compiler (``$CC``, else ``cc``).
    CompileError
        The compiler rejected the generated code (message: command and output).
    CacheError
        The cache directory is a file or not writable (a UsageError: one line, exit code 2).
    """
    with interrupt.watched():  # a signal anywhere in the build ends it, even if its exception was lost
        lib = _build_library(loop, method, options, cache, label, note)
        interrupt.check()
        return lib


def _build_library(loop, method, options, cache, label, note) -> "CompiledLibrary":
    options = options or BuildOptions()
    cc = find_compiler(options.cc)
    if cc is None:
        raise CompilerNotFound(
            f"no working C compiler: {' '.join(cc_command(options.cc))!r} (from "
            f"{'the options' if options.cc else '$CC' if os.environ.get('CC') else 'the default cc'}) "
            f"cannot compile a C99 program; set CC or install gcc"
        )
    sources = generate_sources(loop, method, fast=options.fast)
    interrupt.check()  # a signal inside CasADi's code generation may have come back as an ordinary error
    cflags = options.cflags(cc)
    key = _key(sources, cc, cflags)
    cache = cache or BuildCache()
    note = _NOTE if note is DEFAULT_NOTE else note

    def build(tmp: Path) -> dict:
        if note is not None:
            note(_compiling_note(sources, cache.root))
        return _build(tmp, sources, cc, cflags, label)

    path, manifest, built = cache.get_or_build(key, build)
    cached = _LOADED.get(key)
    if cached is not None and cached.path == path and not built:
        # already loaded in this process: share the handle (dlopen of the same path returns it anyway)
        lib = copy.copy(cached)
        lib.built = False
        return lib
    lib = CompiledLibrary(path, manifest, built=built)
    _LOADED[key] = lib
    return lib
