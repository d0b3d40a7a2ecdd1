"""The system C compiler: discovery, probing, flags (BuildOptions), errors."""

from __future__ import annotations

import functools
import os
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..util.errors import CompileError, CompilerNotFound

__all__ = ["LIB_NAME", "SIM_NAME", "FAST_CFLAGS", "CompileError", "CompilerNotFound", "Compiler", "BuildOptions", "find_compiler", "compiler_available"]


LIB_NAME = "sblf_codegen"  # sblf_codegen.c/.h; CasADi prefixes its helper symbols with "sblf_codegen_"


SIM_NAME = "sblf_sim"


SO_NAME = f"lib{LIB_NAME}.so"


KEY_SCHEMA = "sblf_tools.codegen/3"  # bump when the build procedure changes in a way the texts do not show


# -std=c99 -pedantic: the code must be portable C99 (what a user copies onto a target).
# -ffp-contract=off: no fused multiply-add, so the C rounds exactly as the CasADi VM does (gcc in
#   ISO mode already defaults to it; clang and gcc on FMA targets would otherwise contract).
# -fPIC: one object serves both the shared library and the static link of sblf_sim.
BASE_CFLAGS = ("-std=c99", "-pedantic", "-fPIC", "-ffp-contract=off")


WARNING_CFLAGS = ("-Wall", "-Wextra", "-Werror")


# The one warning silenced, and why: every CasADi-generated function has the uniform signature
# f(arg, res, iw, w, mem) and most leave iw, w or mem unused, which -Wextra reports (CasADi's own
# test suite compiles generated code with the same -Wno-unused-parameter).
SILENCED_WARNINGS = {
    "-Wno-unused-parameter": "CasADi-generated functions share the signature f(arg, res, iw, w, mem) "
    "and most leave iw/w/mem unused; -Wextra would reject them (CasADi's own tests use the same flag)",
}


# Per-compiler tuning, and why: gcc -O2 vectorises only loops that need no runtime alias check, and
# every vector loop of the MX step (x + h/2 k1, ...) and of the rollout's NN kernel needs one; "dynamic"
# allows it (measured on the NN law: 31.8 -> 29.2 us per RK4 step, same results bitwise, compile time
# unchanged). clang -O2 already does this. Vectorising elementwise loops never changes results (no
# reassociation: reductions stay scalar without -fassociative-math).
TUNING_CFLAGS = {"gcc": ("-fvect-cost-model=dynamic",)}


# The opt-in fast mode (BuildOptions(fast=True), `sblf simulate --fast`): faster, NOT bitwise equal to the
# CasADi backend (its deviation is measured in benchmarks/RESULTS.md and bounded by tests/test_fast_mode.py).
# Each flag, and why it is defensible for this code:
# -O3: loop vectorisation with the full cost model (the node loops of the NN layer, the RK4 vector loops).
# -march=native: AVX2/AVX-512 and FMA of this machine; the library is built on the machine that runs it (the
#   build cache key holds the compiler identity and these flags; a cache shared across CPUs would need a
#   key with the CPU model: do not share a fast-mode cache between machines).
# -fno-math-errno: exp/sin/cos need not set errno (nothing here reads errno); required to vectorise exp calls
#   (glibc's libmvec vector exp, declared in the generated source, see sources.py).
# -fno-trapping-math: no code here enables or inspects FP exceptions; allows if-conversion and vector code.
# -fno-signed-zeros, -fassociative-math: reassociation of sums (vectorised reductions: the NN's W^T S and the
#   RK4 combination); changes rounding at the 1e-16 relative level per sum, the documented deviation.
# -ffp-contract=fast: fused multiply-add (one rounding instead of two; overrides BASE_CFLAGS' =off).
# Deliberately NOT used (although -ffast-math sets them): -ffinite-math-only (would let the compiler delete
#   the isfinite/isnan checks that detect a diverged or non-finite run, and NaN propagation of the metrics),
#   -freciprocal-math (x/y -> x*(1/y): the barrier terms 1/(Nb^2 - z1^2) are divisions by small numbers near
#   the barrier, where we want the correctly rounded quotient), -fcx-limited-range (no complex arithmetic).
FAST_CFLAGS = (
    "-O3",
    "-march=native",
    "-fno-math-errno",
    "-fno-trapping-math",
    "-fno-signed-zeros",
    "-fassociative-math",
    "-ffp-contract=fast",
)


LDLIBS = ("-lm", "-pthread")  # -pthread: sblf_rollout_batch runs its runs on POSIX threads


ERR_TAIL_LINES = 40


@dataclass(frozen=True)
class Compiler:
    """A resolved C compiler: the command, its path, version line and full identity (for the key)."""

    argv: tuple[str, ...]
    path: str
    version: str
    identity: str
    family: str = "other"  # "gcc", "clang" or "other", from the predefined macros


def cc_command(cc: str | None) -> tuple[str, ...]:
    text = cc if cc is not None else os.environ.get("CC") or "cc"
    argv = tuple(shlex.split(text))
    if not argv:
        raise CompilerNotFound("CC is set but empty; set CC to a C compiler command, e.g. CC=gcc")
    return argv


@functools.lru_cache(maxsize=8)
def _probe_compiler(argv: tuple[str, ...]) -> Compiler | None:
    path = shutil.which(argv[0])
    if path is None:
        return None
    try:
        ver = subprocess.run([*argv, "--version"], capture_output=True, text=True, timeout=60)
        machine = subprocess.run([*argv, "-dumpmachine"], capture_output=True, text=True, timeout=60)
        with tempfile.TemporaryDirectory(prefix="sblf-cc-") as tmp:
            src = Path(tmp) / "probe.c"
            src.write_text("int main(void) { return 0; }\n")
            probe = subprocess.run(
                [*argv, *BASE_CFLAGS, str(src), "-o", str(Path(tmp) / "probe")],
                capture_output=True,
                text=True,
                timeout=120,
            )
    except (OSError, subprocess.SubprocessError):
        return None
    if probe.returncode != 0:
        return None
    version = (ver.stdout or ver.stderr).strip().splitlines()[0] if (ver.stdout or ver.stderr).strip() else "unknown"
    identity = f"path={os.path.realpath(path)}\nversion={ver.stdout}{ver.stderr}\nmachine={machine.stdout.strip()}"
    try:
        macros = subprocess.run([*argv, "-dM", "-E", "-"], input="", capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        macros = ""
    family = "clang" if "__clang__" in macros else "gcc" if "__GNUC__" in macros else "other"
    return Compiler(argv, path, version, identity, family)


def find_compiler(cc: str | None = None) -> Compiler | None:
    """The C compiler ``cc`` (default ``$CC``, else ``cc``) if it compiles a C99 program, else None."""
    try:
        return _probe_compiler(cc_command(cc))
    except CompilerNotFound:
        return None


def compiler_available(cc: str | None = None) -> bool:
    """True if a working C compiler is found (``$CC``, else ``cc``); the result is cached per command."""
    return find_compiler(cc) is not None


@dataclass(frozen=True)
class BuildOptions:
    """How the library is compiled (all of it enters the cache key).

    opt : optimisation flag. -O2 (default): ~3 s for the NN law, ~18 us per RK4 step (2-core VM,
        gcc 12; benchmarks/RESULTS.md). Measured on the former unrolled code (~8 s, ~29 us): -O1 compiled
        ~20 % faster and ran ~25 % slower, -O3 compiled ~30 % slower for no measurable gain.
        Compiler-specific tuning (TUNING_CFLAGS) is added after it.
        Ignored in fast mode (FAST_CFLAGS brings -O3).
    extra_cflags : appended to the compile command (e.g. ("-march=native",)).
    cc : compiler command; None = ``$CC``, else ``cc``.
    fast : the opt-in fast mode (never the default): FAST_CFLAGS (-O3 -march=native and the fast-math subset
        justified next to them) and the vector exp in the generated source. NOT bitwise equal to the CasADi
        backend; its deviation is measured (benchmarks/RESULTS.md) and bounded by tests/test_fast_mode.py.
    """

    opt: str = "-O2"
    extra_cflags: tuple[str, ...] = ()
    cc: str | None = None
    fast: bool = False

    def cflags(self, compiler: Compiler | None = None) -> list[str]:
        tuning = TUNING_CFLAGS.get(compiler.family, ()) if compiler is not None else ()
        if self.fast:
            # after BASE_CFLAGS, so that -ffp-contract=fast overrides its =off (the last flag wins)
            return [*BASE_CFLAGS, *FAST_CFLAGS, *tuning, *WARNING_CFLAGS, *SILENCED_WARNINGS, *self.extra_cflags]
        return [*BASE_CFLAGS, self.opt, *tuning, *WARNING_CFLAGS, *SILENCED_WARNINGS, *self.extra_cflags]
