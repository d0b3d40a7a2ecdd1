"""Compiling a generated model into a shared library and ``sblf_sim``, through the hash-keyed build cache."""

from __future__ import annotations

import copy
import datetime
import logging
import os
import shlex
import subprocess
import time
from pathlib import Path

import casadi as ca

from ..cache import BuildCache, content_key, file_sha256
from ..closed_loop import ClosedLoop
from .c_sources import MAKEFILE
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
    CompileError,
    Compiler,
    CompilerNotFound,
    _cc_command,
    find_compiler,
)
from .library import CompiledLibrary
from .sources import Sources, generate_sources

__all__ = ["build_library"]


log = logging.getLogger(__name__)


def _run_parallel(cmds: list[list[str]], cwd: Path) -> None:
    """Run the commands concurrently (2 cores: the library and the program compile side by side)."""
    procs = []
    try:
        for cmd in cmds:
            procs.append(
                (cmd, subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
            )
        failures = []
        for cmd, proc in procs:
            out, err = proc.communicate()
            if proc.returncode != 0:
                tail = "\n".join((out + err).strip().splitlines()[-ERR_TAIL_LINES:])
                failures.append(f"$ {shlex.join(cmd)}\n(exit {proc.returncode})\n{tail}")
        if failures:
            raise CompileError("C compilation failed in " + str(cwd) + ":\n" + "\n\n".join(failures))
    finally:
        for _, proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _build(tmp: Path, sources: Sources, cc: Compiler, cflags: list[str]) -> dict:
    """Write the sources into ``tmp``, compile, link, and return the manifest (without the hash)."""
    makefile = MAKEFILE.format(
        cc=shlex.join(cc.argv), cflags=" ".join(cflags), ldlibs=" ".join(LDLIBS), lib=LIB_NAME, sim=SIM_NAME, so=SO_NAME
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
    _run_parallel(compile_cmds, tmp)
    _run_parallel(link_cmds, tmp)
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
        "model": sources.model,
        "functions": sources.functions,
        "compiler": {
            "command": list(cc.argv),
            "path": cc.path,
            "version": cc.version,
            "family": cc.family,
            "cflags": cflags,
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
        "commands": [shlex.join(c) for c in compile_cmds + link_cmds],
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
) -> "CompiledLibrary":
    """Generate, compile (or reuse from the build cache) and load the library of ``loop``.

    The sources are generated in memory (~0.2 s for the NN law) and hashed with the compiler's
    identity, the flags and the CasADi version; an intact cache entry with that key is loaded
    without compiling, anything else is built in a temporary directory and published atomically
    (see :mod:`sblf_tools.cache`).

    Raises
    ------
    CompilerNotFound
        No working C compiler (``$CC``, else ``cc``).
    CompileError
        The compiler rejected the generated code (message: command and output).
    """
    options = options or BuildOptions()
    cc = find_compiler(options.cc)
    if cc is None:
        raise CompilerNotFound(
            f"no working C compiler: {' '.join(_cc_command(options.cc))!r} (from "
            f"{'the options' if options.cc else '$CC' if os.environ.get('CC') else 'the default cc'}) "
            f"cannot compile a C99 program; set CC or install gcc"
        )
    sources = generate_sources(loop, method)
    cflags = options.cflags(cc)
    key = _key(sources, cc, cflags)
    cache = cache or BuildCache()
    path, manifest, built = cache.get_or_build(key, lambda tmp: _build(tmp, sources, cc, cflags))
    cached = _LOADED.get(key)
    if cached is not None and cached.path == path and not built:
        # already loaded in this process: share the handle (dlopen of the same path returns it anyway)
        lib = copy.copy(cached)
        lib.built = False
        return lib
    lib = CompiledLibrary(path, manifest, built=built)
    _LOADED[key] = lib
    return lib
