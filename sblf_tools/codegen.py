"""C code generation, compilation, hash-keyed build cache, loading, and the compiled backend.

What is generated
-----------------
One C99 source ``sblf_codegen.c`` and its header ``sblf_codegen.h`` (CasADi's CodeGenerator, all
Functions of :func:`library_functions` under stable names, plus the hand-written rollout below),
compiled with the system C compiler (``$CC``, else ``cc``) into ``libsblf_codegen.so``, and the
standalone program ``sblf_sim`` (``sblf_sim.c`` + ``sblf_codegen.c`` + libm, nothing else).

Structure (what keeps the C small and fast; measured on the 1542-state NN law, 2-core VM, gcc 12)
----------------------------------------------------------------------------------------------
- ONE SX Function carries the expensive graph: ``sblf_closed_loop_monitor(t, x) -> (x_dot, ratio,
  tau)``, built with CasADi's common-subexpression elimination (``cse``). The +-1 centres of the
  RBF layer make (Z_j - c_kj)^2 take only 24 distinct values and many partial sums coincide, so
  CSE halves the instructions (33.6k -> 17.6k) with bitwise identical results.
- Every other Function that needs the closed loop (``sblf_closed_loop_rhs``, ``sblf_tau``,
  ``sblf_w_dot``, the steps) is a small MX Function *calling* the monitor, never a second copy of
  the graph. Measured alternatives: a fully inlined SX RK4 step is ~2 MB of C and >80 s at -O2
  (CASADI-NOTES); one SX Function per named quantity 3.1 MB; simulate.step_function's MX step over
  the plain SX rhs and monitor 1.3 MB, 12 s. This file: 486 KiB, 19.6k lines, ~8.5 s at -O2.
- The step loop is C: :data:`ROLLOUT_C` (hand-written, appended to the CasADi output) calls the
  generated ``sblf_<method>_step_k1`` (the step given k1 = f(t, x)) and the monitor, checks the
  stop conditions after every step and stores rows into caller buffers. Re-using the monitor's
  x_dot as the next k1 makes RK4 cost 4 (not 5) graph evaluations per step whenever the monitor's
  time t + dt equals the next step's k*dt in floating point (at dt = 1e-3: 97 % of the first 1000
  steps, 67 % of 100 s);
  otherwise f(k*dt, x) is evaluated anew. Every evaluation thus sees exactly the arguments the
  CasADi backend uses, and the results are bitwise equal to it.

Guards against CasADi's silent pitfalls (see /work/shared/CASADI-NOTES.md): loading checks
``sblf_codegen_casadi_real_size() == 8`` and the integer size; outputs are densified before
generation; :class:`CheckedFunction` and :class:`CBackend` check shapes and finiteness of inputs
themselves (``casadi.external`` broadcasts scalars and passes NaN through).
"""

from __future__ import annotations

import copy
import ctypes
import datetime
import functools
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from string import Template

import casadi as ca
import numpy as np

from .cache import BuildCache, content_key, file_sha256
from .closed_loop import ClosedLoop
from .simulate import FLAG_BARRIER, FLAG_DIVERGED, FLAG_NONFINITE, FLAG_OK, Chunk, step_function

__all__ = [
    "LIB_NAME",
    "SIM_NAME",
    "CompileError",
    "CompilerNotFound",
    "Compiler",
    "BuildOptions",
    "find_compiler",
    "compiler_available",
    "library_functions",
    "reference_functions",
    "Sources",
    "generate_sources",
    "build_library",
    "CompiledLibrary",
    "CheckedFunction",
    "CBackend",
    "export",
    "register_cli",
]

log = logging.getLogger(__name__)

LIB_NAME = "sblf_codegen"  # sblf_codegen.c/.h; CasADi prefixes its helper symbols with "sblf_codegen_"
SIM_NAME = "sblf_sim"
SO_NAME = f"lib{LIB_NAME}.so"
KEY_SCHEMA = "sblf_tools.codegen/2"  # bump when the build procedure changes in a way the texts do not show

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
# every vector loop of the MX step (x + h/2 k1, ...) needs one; "dynamic" allows it (measured on the
# NN law: 31.8 -> 29.2 us per RK4 step, same results bitwise, compile time unchanged). clang -O2
# already does this.
TUNING_CFLAGS = {"gcc": ("-fvect-cost-model=dynamic",)}
LDLIBS = ("-lm",)
ERR_TAIL_LINES = 40


class CompileError(RuntimeError):
    """The C compiler rejected a generated file (the message carries the command and its output)."""


class CompilerNotFound(RuntimeError):
    """No working C compiler (``$CC``, else ``cc``)."""


# =================================================================================================
# Compiler
# =================================================================================================


@dataclass(frozen=True)
class Compiler:
    """A resolved C compiler: the command, its path, version line and full identity (for the key)."""

    argv: tuple[str, ...]
    path: str
    version: str
    identity: str
    family: str = "other"  # "gcc", "clang" or "other", from the predefined macros


def _cc_command(cc: str | None) -> tuple[str, ...]:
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
        return _probe_compiler(_cc_command(cc))
    except CompilerNotFound:
        return None


def compiler_available(cc: str | None = None) -> bool:
    """True if a working C compiler is found (``$CC``, else ``cc``); the result is cached per command."""
    return find_compiler(cc) is not None


@dataclass(frozen=True)
class BuildOptions:
    """How the library is compiled (all of it enters the cache key).

    opt : optimisation flag. -O2 (default): ~8 s for the NN law, ~29 us per RK4 step (2-core VM,
        gcc 12); -O1 compiles ~20 % faster and runs ~25 % slower; -O3 compiles ~30 % slower for no
        measurable gain (measured). Compiler-specific tuning (TUNING_CFLAGS) is added after it.
    extra_cflags : appended to the compile command (e.g. ("-march=native",)).
    cc : compiler command; None = ``$CC``, else ``cc``.
    """

    opt: str = "-O2"
    extra_cflags: tuple[str, ...] = ()
    cc: str | None = None

    def cflags(self, compiler: Compiler | None = None) -> list[str]:
        tuning = TUNING_CFLAGS.get(compiler.family, ()) if compiler is not None else ()
        return [*BASE_CFLAGS, self.opt, *tuning, *WARNING_CFLAGS, *SILENCED_WARNINGS, *self.extra_cflags]


# =================================================================================================
# The Functions that are generated
# =================================================================================================


def _p_inputs(loop: ClosedLoop, mx: bool) -> tuple[list, list[str]]:
    """The runtime-parameter input of a parametric loop (last input, as ClosedLoop.function does)."""
    if not loop.is_parametric:
        return [], []
    n_p = int(loop.design.p.shape[0])
    return ([ca.MX.sym("p", n_p)] if mx else [loop.design.p]), ["p"]


def _dense_sx(f: ca.Function) -> ca.Function:
    """``f`` itself if all outputs are dense, else the same graph with densified outputs."""
    if all(f.sparsity_out(i).is_dense() for i in range(f.n_out())):
        return f
    ins = f.sx_in()
    outs = f.call(ins)
    return ca.Function(f.name(), ins, [ca.densify(o) for o in outs], f.name_in(), f.name_out())


def _increment(rhs, t, x, k1, h, method: str):
    """x_next of one step given k1 = rhs(t, x): the operations of simulate.step_function, in its
    order (so that the results are bitwise equal; tested)."""
    if method == "rk4":
        k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2)
        k4 = rhs(t + h, x + h * k3)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x + h * k1


def library_functions(loop: ClosedLoop, method: str = "rk4") -> dict[str, ca.Function]:
    """Every Function generated into the library, in generation order, under its C name.

    ``sblf_closed_loop_monitor(t, x) -> (x_dot, ratio = |z1|/Nb, tau)``: the closed-loop vector
    field (closed_loop.py) and the monitors, one SX graph with CSE. Built on it (MX, calling it):
    ``sblf_closed_loop_rhs(t, x) -> x_dot``, ``sblf_tau(t, eta, v, W)`` (eq. (20) / (18)),
    ``sblf_w_dot(t, eta, v, W)`` (eq. (21)), ``sblf_<method>_step(t, x, dt) -> (x_next, ratio,
    tau)`` (the step of simulate.step_function, same operations) and ``sblf_<method>_step_k1(t, x,
    k1, dt) -> x_next`` (the same step given k1 = f(t, x), for the rollout). Small SX Functions as
    ClosedLoop.named_functions builds them: ``sblf_alpha1`` (eq. (12)), ``sblf_alpha1_dot``,
    ``sblf_vessel_rhs`` (eq. (1)), ``sblf_z1_ratio``. A parametric loop takes p as last input.
    """
    if method not in ("rk4", "euler"):
        raise ValueError(f"method {method!r}; valid: rk4, euler")
    d = loop.design
    n = loop.n_states
    n_w = int(d.W.shape[0])
    p_sx, p_names = _p_inputs(loop, mx=False)
    monitor = ca.Function(
        "sblf_closed_loop_monitor",
        [d.t, loop.x, *p_sx],
        [ca.densify(e) for e in (loop.x_dot, ca.fabs(d.z1) / d.Nb_expr, d.tau)],
        ["t", "x", *p_names],
        ["x_dot", "ratio", "tau"],
        {"cse": True},
    )
    pm, _ = _p_inputs(loop, mx=True)
    t, h = ca.MX.sym("t"), ca.MX.sym("dt")
    x, k1_in = ca.MX.sym("x", n), ca.MX.sym("k1", n)
    eta, v, W = ca.MX.sym("eta", 3), ca.MX.sym("v", 3), ca.MX.sym("W", n_w)

    def f(tt, xx):
        return monitor(tt, xx, *pm)

    def rhs(tt, xx):
        return f(tt, xx)[0]

    def increment(k1):
        return _increment(rhs, t, x, k1, h, method)

    x_next = increment(rhs(t, x))
    _, ratio, tau = f(t + h, x_next)
    x_full = ca.vertcat(eta, v, W)
    named = loop.named_functions()
    fns = {
        "sblf_closed_loop_monitor": monitor,
        "sblf_closed_loop_rhs": ca.Function(
            "sblf_closed_loop_rhs", [t, x, *pm], [f(t, x)[0]], ["t", "x", *p_names], ["x_dot"]
        ),
        "sblf_alpha1": _dense_sx(named["sblf_alpha1"]),
        "sblf_alpha1_dot": _dense_sx(named["sblf_alpha1_dot"]),
        "sblf_tau": ca.Function(
            "sblf_tau", [t, eta, v, W, *pm], [f(t, x_full)[2]], ["t", "eta", "v", "W", *p_names], ["tau"]
        ),
        "sblf_w_dot": ca.Function(
            "sblf_w_dot", [t, eta, v, W, *pm], [f(t, x_full)[0][6:]], ["t", "eta", "v", "W", *p_names], ["W_dot"]
        ),
        "sblf_vessel_rhs": _dense_sx(named["sblf_vessel_rhs"]),
        "sblf_z1_ratio": _dense_sx(named["sblf_z1_ratio"]),
        f"sblf_{method}_step": ca.Function(
            f"sblf_{method}_step",
            [t, x, h, *pm],
            [x_next, ratio, tau],
            ["t", "x", "dt", *p_names],
            ["x_next", "ratio", "tau"],
        ),
        f"sblf_{method}_step_k1": ca.Function(
            f"sblf_{method}_step_k1",
            [t, x, k1_in, h, *pm],
            [increment(k1_in)],
            ["t", "x", "k1", "dt", *p_names],
            ["x_next"],
        ),
    }
    for name, fn in fns.items():
        assert fn.name() == name, (name, fn.name())
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():  # pragma: no cover - guarded by construction
                raise AssertionError(f"{name} output {fn.name_out(i)} is sparse; it must be densified")
    return fns


def reference_functions(loop: ClosedLoop, method: str = "rk4") -> dict[str, ca.Function]:
    """For each generated Function, the Python-side CasADi Function it must equal.

    Built from the closed loop's own Functions, never from the library's CSE'd monitor: the named
    Functions (``ClosedLoop.named_functions``), ``simulate.step_function`` for the step,
    ``(loop.rhs, loop.monitor)`` for the monitor, and the step given k1 over ``loop.rhs``.
    """
    named = loop.named_functions()
    pm, p_names = _p_inputs(loop, mx=True)
    n = loop.n_states
    t, h = ca.MX.sym("t"), ca.MX.sym("dt")
    x, k1 = ca.MX.sym("x", n), ca.MX.sym("k1", n)

    def rhs(tt, xx):
        return loop.rhs(tt, xx, *pm)

    refs = {name: named[name] for name in library_functions(loop, method) if name in named}
    refs["sblf_closed_loop_monitor"] = ca.Function(
        "ref_monitor", [t, x, *pm], [rhs(t, x), *loop.monitor(t, x, *pm)], ["t", "x", *p_names],
        ["x_dot", "ratio", "tau"],
    )
    refs[f"sblf_{method}_step"] = step_function(loop, method)
    refs[f"sblf_{method}_step_k1"] = ca.Function(
        "ref_step_k1", [t, x, k1, h, *pm], [_increment(rhs, t, x, k1, h, method)], ["t", "x", "k1", "dt", *p_names],
        ["x_next"],
    )
    return refs


# =================================================================================================
# Hand-written C: the rollout (appended to the CasADi output), the header part, the program
# =================================================================================================

ROLLOUT_H = Template(
    r"""
/* ---- sblf_tools: hand-written part (sblf_tools/codegen.py, not CasADi output) ---------------- */
#define SBLF_N_STATES $n_states  /* x = [eta; v; W_hat] */
#define SBLF_N_P $n_p  /* runtime parameters p (0: numbers are compiled in) */
#define SBLF_IS_BARRIER $is_barrier  /* 1: barrier law, a run stops where some |z1_i| >= Nb_i */
#define SBLF_METHOD "$method"
#define SBLF_LAW "$law"
#define SBLF_VARIANT "$variant"
/* stop flags (sblf_tools.simulate FLAG_*) */
#define SBLF_FLAG_OK $flag_ok
#define SBLF_FLAG_BARRIER $flag_barrier
#define SBLF_FLAG_NONFINITE $flag_nonfinite
#define SBLF_FLAG_DIVERGED $flag_diverged
/* return codes of sblf_rollout / sblf_eval_monitor */
#define SBLF_OK 0
#define SBLF_ERR_ARGS 1      /* an argument out of range or a required pointer NULL */
#define SBLF_ERR_INPUT 2     /* x0 or p not finite */
#define SBLF_ERR_ALLOC 3     /* out of memory */
#define SBLF_ERR_EVAL 4      /* a generated function reported failure */
#define SBLF_ERR_CAPACITY 5  /* more rows to store than capacity */
int sblf_n_states(void);
int sblf_n_p(void);
int sblf_eval_monitor(casadi_real t, const casadi_real *x, const casadi_real *p,
                      casadi_real *x_dot, casadi_real *ratio, casadi_real *tau);
int sblf_rollout(const casadi_real *x0, const casadi_real *p, long long k0, long long n_steps,
                 casadi_real dt, long long store_every, int stop_on_barrier, casadi_real limit,
                 long long capacity, long long *k_store, casadi_real *x_store,
                 casadi_real *ratio_store, casadi_real *tau_store, long long *n_stored,
                 casadi_real *x_last, long long *k_last, casadi_real *max_ratio,
                 long long *max_ratio_k, casadi_real *max_abs_tau, long long *first_violation_k,
                 int *flag, int *flag_index);
"""
)

ROLLOUT_C = Template(
    r"""
/* =================================================================================================
 * Hand-written by sblf_tools (sblf_tools/codegen.py, ROLLOUT_C), appended to the CasADi output.
 *
 * sblf_rollout advances the closed loop n_steps fixed $method steps with the semantics of
 * sblf_tools.simulate.CasadiBackend.advance, step for step:
 *  - step k (k = k0+1 .. k0+n_steps) starts at t = (k-1)*dt (a global index, no accumulated t)
 *    and calls $step_k1(t, x, k1, dt) with k1 = f(t, x);
 *  - ratio = |z1|/Nb and tau are evaluated at (t + dt, x_next), as the CasADi step does, by one
 *    call of $monitor, which also returns f(t + dt, x_next): the next step's k1 whenever
 *    t + dt == k*dt in floating point; otherwise f(k*dt, x_next) is evaluated anew, so that every
 *    evaluation sees exactly the arguments of the CasADi backend (bitwise equal results);
 *  - the run stops AT the step whose state is non-finite (SBLF_FLAG_NONFINITE, index of the first
 *    such entry), else exceeds limit in absolute value (SBLF_FLAG_DIVERGED, index of the largest),
 *    else, if stop_on_barrier, has some ratio >= 1 (SBLF_FLAG_BARRIER, axis of the largest ratio);
 *  - max_ratio, max_abs_tau (numpy.maximum semantics: a NaN propagates) and first_violation_k
 *    (first step with a ratio >= 1, -1 if none) cover every step with a finite state within limit;
 *    max_ratio_k[j] is the first step at which max_ratio[j] was attained (-1 if no step was);
 *  - rows with k % store_every == 0, and the stopping row, go to k_store and x_store (row-major,
 *    SBLF_N_STATES per row), and to ratio_store / tau_store (3 per row) unless these are NULL.
 * The outputs are valid when SBLF_OK is returned. Thread-safe: all work memory is per call.
 * ================================================================================================= */
#include <stdlib.h>
#include <string.h>

#include "$lib_name.h" /* the SBLF_* constants and, checked here, the prototypes of this file */

int sblf_n_states(void) { return SBLF_N_STATES; }
int sblf_n_p(void) { return SBLF_N_P; }

typedef struct {
  const casadi_real **arg;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w;
} sblf_workspace;

static void sblf_workspace_free(sblf_workspace *ws) {
  free((void *) ws->arg);
  free(ws->res);
  free(ws->iw);
  free(ws->w);
  ws->arg = 0; ws->res = 0; ws->iw = 0; ws->w = 0;
}

/* One set of work arrays large enough for every generated function the rollout calls
 * (an MX function uses arg/res beyond its own inputs/outputs for the calls it makes). */
static int sblf_workspace_init(sblf_workspace *ws) {
  casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0, a, r, i, w;
  ws->arg = 0; ws->res = 0; ws->iw = 0; ws->w = 0;
  if ($monitor_work(&a, &r, &i, &w)) return 1;
  if (a > sz_arg) sz_arg = a;
  if (r > sz_res) sz_res = r;
  if (i > sz_iw) sz_iw = i;
  if (w > sz_w) sz_w = w;
  if ($step_k1_work(&a, &r, &i, &w)) return 1;
  if (a > sz_arg) sz_arg = a;
  if (r > sz_res) sz_res = r;
  if (i > sz_iw) sz_iw = i;
  if (w > sz_w) sz_w = w;
  ws->arg = (const casadi_real **) malloc(sizeof(const casadi_real *) * (size_t) (sz_arg + 1));
  ws->res = (casadi_real **) malloc(sizeof(casadi_real *) * (size_t) (sz_res + 1));
  ws->iw = (casadi_int *) malloc(sizeof(casadi_int) * (size_t) (sz_iw + 1));
  ws->w = (casadi_real *) malloc(sizeof(casadi_real) * (size_t) (sz_w + 1));
  if (!ws->arg || !ws->res || !ws->iw || !ws->w) {
    sblf_workspace_free(ws);
    return 1;
  }
  return 0;
}

static int sblf_call_monitor(sblf_workspace *ws, casadi_real t, const casadi_real *x, const casadi_real *p,
                             casadi_real *x_dot, casadi_real *ratio, casadi_real *tau) {
  ws->arg[0] = &t;
  ws->arg[1] = x;
  $monitor_p_arg
  ws->res[0] = x_dot;
  ws->res[1] = ratio;
  ws->res[2] = tau;
  return $monitor(ws->arg, ws->res, ws->iw, ws->w, 0);
}

static int sblf_call_step_k1(sblf_workspace *ws, casadi_real t, const casadi_real *x, const casadi_real *k1,
                             casadi_real dt, const casadi_real *p, casadi_real *x_next) {
  ws->arg[0] = &t;
  ws->arg[1] = x;
  ws->arg[2] = k1;
  ws->arg[3] = &dt;
  $step_p_arg
  ws->res[0] = x_next;
  return $step_k1(ws->arg, ws->res, ws->iw, ws->w, 0);
}

/* numpy.maximum(m, a): a NaN in either argument propagates */
static casadi_real sblf_np_maximum(casadi_real m, casadi_real a) {
  if (isnan(m)) return m;
  if (isnan(a)) return a;
  return a > m ? a : m;
}

/* numpy.argmax: the first NaN if there is one, else the first largest entry */
static int sblf_np_argmax(const casadi_real *v, int n) {
  int i, best = 0;
  for (i = 0; i < n; ++i) if (isnan(v[i])) return i;
  for (i = 1; i < n; ++i) if (v[i] > v[best]) best = i;
  return best;
}

/* max |x_i| of a finite state. Four running maxima instead of one: a single one is a chain of
 * dependent compares (~4 cycles per entry, measured 8 % of a NN step); max is exact in any order. */
static casadi_real sblf_max_abs(const casadi_real *x) {
  casadi_real m[4] = {0.0, 0.0, 0.0, 0.0}, a;
  int i, j;
  for (i = 0; i + 4 <= SBLF_N_STATES; i += 4)
    for (j = 0; j < 4; ++j) {
      a = fabs(x[i + j]);
      m[j] = a > m[j] ? a : m[j];
    }
  for (; i < SBLF_N_STATES; ++i) {
    a = fabs(x[i]);
    m[0] = a > m[0] ? a : m[0];
  }
  for (j = 1; j < 4; ++j) m[0] = m[j] > m[0] ? m[j] : m[0];
  return m[0];
}

static int sblf_inputs_finite(const casadi_real *x, const casadi_real *p) {
  int i;
  for (i = 0; i < SBLF_N_STATES; ++i) if (!isfinite(x[i])) return 0;
  for (i = 0; i < SBLF_N_P; ++i) if (!isfinite(p[i])) return 0;
  return 1;
}

int sblf_eval_monitor(casadi_real t, const casadi_real *x, const casadi_real *p,
                      casadi_real *x_dot, casadi_real *ratio, casadi_real *tau) {
  sblf_workspace ws;
  int rc;
  if (!x || (SBLF_N_P > 0 && !p) || !isfinite(t)) return SBLF_ERR_ARGS;
  if (!sblf_inputs_finite(x, p)) return SBLF_ERR_INPUT;
  if (sblf_workspace_init(&ws)) return SBLF_ERR_ALLOC;
  rc = sblf_call_monitor(&ws, t, x, p, x_dot, ratio, tau) ? SBLF_ERR_EVAL : SBLF_OK;
  sblf_workspace_free(&ws);
  return rc;
}

int sblf_rollout(const casadi_real *x0, const casadi_real *p, long long k0, long long n_steps,
                 casadi_real dt, long long store_every, int stop_on_barrier, casadi_real limit,
                 long long capacity, long long *k_store, casadi_real *x_store,
                 casadi_real *ratio_store, casadi_real *tau_store, long long *n_stored,
                 casadi_real *x_last, long long *k_last, casadi_real *max_ratio,
                 long long *max_ratio_k, casadi_real *max_abs_tau, long long *first_violation_k,
                 int *flag, int *flag_index) {
  sblf_workspace ws;
  casadi_real *block, *x, *xn, *k1, *k1n, *swap;
  casadi_real ratio[3], tau[3];
  long long k, k_done = k0, stored = 0, first = -1;
  int have_k1 = 0, rc = SBLF_OK, stop = SBLF_FLAG_OK, index = -1, i, j;

  if (!x0 || !n_stored || !x_last || !k_last || !max_ratio || !max_ratio_k || !max_abs_tau || !first_violation_k
      || !flag || !flag_index || (SBLF_N_P > 0 && !p))
    return SBLF_ERR_ARGS;
  if (k0 < 0 || n_steps < 0 || store_every < 1 || capacity < 0 || !(dt > 0) || !isfinite(dt) || !(limit > 0))
    return SBLF_ERR_ARGS;
  if (capacity > 0 && (!k_store || !x_store)) return SBLF_ERR_ARGS;
  if (!sblf_inputs_finite(x0, p)) return SBLF_ERR_INPUT;
  block = (casadi_real *) malloc(sizeof(casadi_real) * 4 * (size_t) SBLF_N_STATES);
  if (!block) return SBLF_ERR_ALLOC;
  if (sblf_workspace_init(&ws)) {
    free(block);
    return SBLF_ERR_ALLOC;
  }
  x = block;
  xn = x + SBLF_N_STATES;
  k1 = xn + SBLF_N_STATES;
  k1n = k1 + SBLF_N_STATES;
  memcpy(x, x0, sizeof(casadi_real) * (size_t) SBLF_N_STATES);
  for (j = 0; j < 3; ++j) {
    max_ratio[j] = 0.0;
    max_ratio_k[j] = -1;
    max_abs_tau[j] = 0.0;
  }

  for (k = k0 + 1; k <= k0 + n_steps; ++k) {
    casadi_real t = (casadi_real) (k - 1) * dt;
    casadi_real t_monitor, t_k;
    if (!have_k1 && sblf_call_monitor(&ws, t, x, p, k1, 0, 0)) {
      rc = SBLF_ERR_EVAL;
      break;
    }
    if (sblf_call_step_k1(&ws, t, x, k1, dt, p, xn)) {
      rc = SBLF_ERR_EVAL;
      break;
    }
    t_monitor = t + dt; /* where the CasADi step evaluates its monitors */
    if (sblf_call_monitor(&ws, t_monitor, xn, p, k1n, ratio, tau)) {
      rc = SBLF_ERR_EVAL;
      break;
    }
    t_k = (casadi_real) k * dt; /* where the next step evaluates its k1 */
    have_k1 = (t_monitor == t_k);
    swap = x; x = xn; xn = swap;
    swap = k1; k1 = k1n; k1n = swap;

    /* stop conditions, in the order of CasadiBackend.advance */
    for (i = 0; i < SBLF_N_STATES; ++i) if (!isfinite(x[i])) break;
    if (i < SBLF_N_STATES) {
      stop = SBLF_FLAG_NONFINITE;
      index = i;
    } else {
      casadi_real big = sblf_max_abs(x);
      if (big > limit) {
        stop = SBLF_FLAG_DIVERGED;
        for (index = 0; fabs(x[index]) != big; ++index) {} /* numpy.argmax: the first largest */
      } else {
        int hit = 0;
        for (j = 0; j < 3; ++j) {
          if (max_ratio_k[j] < 0 || ratio[j] > max_ratio[j]) max_ratio_k[j] = k;
          max_ratio[j] = sblf_np_maximum(max_ratio[j], ratio[j]);
          max_abs_tau[j] = sblf_np_maximum(max_abs_tau[j], fabs(tau[j]));
          if (ratio[j] >= 1.0) hit = 1;
        }
        if (first < 0 && hit) {
          first = k;
          if (stop_on_barrier) {
            stop = SBLF_FLAG_BARRIER;
            index = sblf_np_argmax(ratio, 3);
          }
        }
      }
    }
    if (stop != SBLF_FLAG_OK || k % store_every == 0) {
      if (stored >= capacity) {
        rc = SBLF_ERR_CAPACITY;
        break;
      }
      k_store[stored] = k;
      memcpy(x_store + stored * SBLF_N_STATES, x, sizeof(casadi_real) * (size_t) SBLF_N_STATES);
      if (ratio_store) memcpy(ratio_store + 3 * stored, ratio, sizeof ratio);
      if (tau_store) memcpy(tau_store + 3 * stored, tau, sizeof tau);
      ++stored;
    }
    k_done = k;
    if (stop != SBLF_FLAG_OK) break;
  }

  if (rc == SBLF_OK) {
    memcpy(x_last, x, sizeof(casadi_real) * (size_t) SBLF_N_STATES);
    *k_last = k_done;
    *n_stored = stored;
    *first_violation_k = first;
    *flag = stop;
    *flag_index = index;
  }
  sblf_workspace_free(&ws);
  free(block);
  return rc;
}
"""
)

SIM_C = Template(
    r"""/* sblf_sim: the closed loop of sblf_tools ($law, $variant), fixed $method steps, from an initial
 * state to CSV. Generated by sblf_tools (sblf_tools/codegen.py, SIM_C) next to sblf_codegen.c/.h;
 * needs only the C99 standard library and libm:
 *     cc -std=c99 -O2 sblf_sim.c sblf_codegen.c -o sblf_sim -lm
 * Run `sblf_sim --help` for the options. Exit codes: 0 completed, 3 stopped (barrier, non-finite,
 * diverged; the rows up to the stop are written), 2 bad usage, 1 I/O or internal error. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sblf_codegen.h"

#define SIM_CHUNK 1000 /* steps per sblf_rollout call: bounds the buffers, does not change results */

static const int sim_nodes[] = {$nodes}; /* lengths of W_hat_1, W_hat_2, W_hat_3 in the state */
static const int sim_n_axes = $n_axes;
static const char *const sim_axes[3] = {"x (north)", "y (east)", "psi (heading)"};

static void usage(FILE *out) {
  fprintf(out,
          "usage: sblf_sim (--x0 FILE | --x0-values V,V,...)%s [options]\n"
          "  closed loop of sblf_tools: law %s (%s), %s, %d states\n"
          "  --x0 FILE          initial state: %d numbers (the full state) or 6 (eta, v; W_hat = 0),\n"
          "                     separated by blanks, commas or newlines; '#' starts a comment\n"
          "  --x0-values LIST   the same numbers on the command line, comma-separated\n"
          "%s"
          "  -n, --steps N      number of steps (default 1000)\n"
          "  --dt DT            fixed step in s (default 0.001)\n"
          "  --k0 K             index of the first step, t0 = K*dt (default 0)\n"
          "  --every M          write every M-th step (default 1); the stopping step is always written\n"
          "  --limit L          divergence limit on |state| (default 1e8)\n"
          "  --no-barrier-stop  continue past |z1_i| >= Nb_i (recorded, not stopped)\n"
          "  --out FILE         CSV output (default: standard output)\n"
          "  --quiet            no summary on standard error\n"
          "CSV columns: k, t, the state, ratio_1..3 = |z1_i|/Nb_i and tau_1..3 at (t, state).\n",
          SBLF_N_P > 0 ? " (--p FILE | --p-values V,...)" : "", SBLF_LAW, SBLF_VARIANT, SBLF_METHOD,
          SBLF_N_STATES, SBLF_N_STATES,
          SBLF_N_P > 0 ? "  --p FILE, --p-values LIST  the runtime parameters p (see manifest.json)\n" : "");
}

/* Numbers separated by blanks, commas or newlines; '#' comments to the end of a line. */
static int parse_numbers(const char *text, const char *what, double *out, int cap, int *count) {
  const char *s = text;
  *count = 0;
  for (;;) {
    char *end;
    double value;
    while (*s == ' ' || *s == '\t' || *s == '\n' || *s == '\r' || *s == ',') ++s;
    if (*s == '#') {
      while (*s && *s != '\n') ++s;
      continue;
    }
    if (!*s) return 0;
    errno = 0;
    value = strtod(s, &end);
    if (end == s) {
      fprintf(stderr, "sblf_sim: %s: not a number at \"%.20s\"\n", what, s);
      return 1;
    }
    if (!isfinite(value)) {
      fprintf(stderr, "sblf_sim: %s: value %d is not finite (%.20s); valid: finite numbers\n", what, *count + 1, s);
      return 1;
    }
    if (*count >= cap) {
      fprintf(stderr, "sblf_sim: %s: more than %d values\n", what, cap);
      return 1;
    }
    out[(*count)++] = value;
    s = end;
  }
}

static char *read_file(const char *path) {
  FILE *fh = fopen(path, "rb");
  char *buf = 0;
  size_t len = 0, cap = 0, got;
  if (!fh) {
    fprintf(stderr, "sblf_sim: cannot open %s: %s\n", path, strerror(errno));
    return 0;
  }
  do {
    if (len + 4096 + 1 > cap) {
      char *grown;
      cap = 2 * cap + 4096 + 1;
      grown = (char *) realloc(buf, cap);
      if (!grown) {
        free(buf);
        fclose(fh);
        fprintf(stderr, "sblf_sim: out of memory reading %s\n", path);
        return 0;
      }
      buf = grown;
    }
    got = fread(buf + len, 1, 4096, fh);
    len += got;
  } while (got > 0);
  fclose(fh);
  buf[len] = '\0';
  return buf;
}

static int parse_count(const char *arg, const char *opt, long long lo, long long *out) {
  char *end;
  long long value;
  errno = 0;
  value = strtoll(arg, &end, 10);
  if (end == arg || *end || errno || value < lo) {
    fprintf(stderr, "sblf_sim: %s = %s is out of range; valid: an integer >= %lld\n", opt, arg, lo);
    return 1;
  }
  *out = value;
  return 0;
}

static int parse_positive(const char *arg, const char *opt, double *out) {
  char *end;
  double value;
  errno = 0;
  value = strtod(arg, &end);
  if (end == arg || *end || errno || !isfinite(value) || !(value > 0)) {
    fprintf(stderr, "sblf_sim: %s = %s is out of range; valid: a finite number > 0\n", opt, arg);
    return 1;
  }
  *out = value;
  return 0;
}

static void print_header(FILE *out) {
  static const char *const base[6] = {"eta_x", "eta_y", "eta_psi", "v_u", "v_v", "v_r"};
  int i, j;
  fputs("k,t", out);
  for (i = 0; i < 6; ++i) fprintf(out, ",%s", base[i]);
  for (j = 0; j < sim_n_axes; ++j)
    for (i = 0; i < sim_nodes[j]; ++i) fprintf(out, ",W_hat_%d_%d", j + 1, i);
  fputs(",ratio_1,ratio_2,ratio_3,tau_1,tau_2,tau_3\n", out);
}

static void print_row(FILE *out, long long k, double dt, const double *x, const double *ratio, const double *tau) {
  int i;
  fprintf(out, "%lld,%.17g", k, (double) k * dt);
  for (i = 0; i < SBLF_N_STATES; ++i) fprintf(out, ",%.17g", x[i]);
  for (i = 0; i < 3; ++i) fprintf(out, ",%.17g", ratio[i]);
  for (i = 0; i < 3; ++i) fprintf(out, ",%.17g", tau[i]);
  fputc('\n', out);
}

int main(int argc, char **argv) {
  static double x[SBLF_N_STATES], x_last[SBLF_N_STATES], p[SBLF_N_P > 0 ? SBLF_N_P : 1];
  const char *x0_file = 0, *x0_values = 0, *p_file = 0, *p_values = 0, *out_path = 0;
  long long n_steps = 1000, k0 = 0, every = 1, done = 0, k, capacity, first_violation = -1;
  double dt = 1e-3, limit = 1e8, ratio[3], tau[3], max_ratio[3] = {0, 0, 0}, max_tau[3] = {0, 0, 0};
  double last_ratio[3] = {0, 0, 0};
  int stop_on_barrier = SBLF_IS_BARRIER, quiet = 0, flag = SBLF_FLAG_OK, flag_index = -1, i, count, rc;
  long long *k_buf;
  double *x_buf, *r_buf, *t_buf;
  FILE *out = stdout;

  for (i = 1; i < argc; ++i) {
    const char *a = argv[i];
    const char *next = i + 1 < argc ? argv[i + 1] : 0;
    int takes = strcmp(a, "--x0") == 0 || strcmp(a, "--x0-values") == 0 || strcmp(a, "--p") == 0
                || strcmp(a, "--p-values") == 0 || strcmp(a, "-n") == 0 || strcmp(a, "--steps") == 0
                || strcmp(a, "--dt") == 0 || strcmp(a, "--k0") == 0 || strcmp(a, "--every") == 0
                || strcmp(a, "--limit") == 0 || strcmp(a, "--out") == 0;
    if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
      usage(stdout);
      return 0;
    }
    if (takes && !next) {
      fprintf(stderr, "sblf_sim: %s needs a value (see --help)\n", a);
      return 2;
    }
    if (strcmp(a, "--x0") == 0) x0_file = next;
    else if (strcmp(a, "--x0-values") == 0) x0_values = next;
    else if (strcmp(a, "--p") == 0) p_file = next;
    else if (strcmp(a, "--p-values") == 0) p_values = next;
    else if (strcmp(a, "-n") == 0 || strcmp(a, "--steps") == 0) { if (parse_count(next, a, 0, &n_steps)) return 2; }
    else if (strcmp(a, "--k0") == 0) { if (parse_count(next, a, 0, &k0)) return 2; }
    else if (strcmp(a, "--every") == 0) { if (parse_count(next, a, 1, &every)) return 2; }
    else if (strcmp(a, "--dt") == 0) { if (parse_positive(next, a, &dt)) return 2; }
    else if (strcmp(a, "--limit") == 0) { if (parse_positive(next, a, &limit)) return 2; }
    else if (strcmp(a, "--out") == 0) out_path = next;
    else if (strcmp(a, "--no-barrier-stop") == 0) stop_on_barrier = 0;
    else if (strcmp(a, "--quiet") == 0) quiet = 1;
    else {
      fprintf(stderr, "sblf_sim: unknown option %s (see --help)\n", a);
      return 2;
    }
    if (takes) ++i;
  }

  /* initial state */
  if (!x0_file == !x0_values) {
    fprintf(stderr, "sblf_sim: give the initial state with exactly one of --x0 FILE or --x0-values LIST\n");
    return 2;
  }
  {
    char *text = x0_file ? read_file(x0_file) : 0;
    if (x0_file && !text) return 1;
    rc = parse_numbers(x0_file ? text : x0_values, x0_file ? x0_file : "--x0-values", x, SBLF_N_STATES, &count);
    free(text);
    if (rc) return 2;
    if (count == 6 && SBLF_N_STATES > 6) {
      for (i = 6; i < SBLF_N_STATES; ++i) x[i] = 0.0;
    } else if (count != SBLF_N_STATES) {
      fprintf(stderr, "sblf_sim: initial state: got %d values; valid: %d (the full state) or 6 (eta, v; W_hat = 0)\n",
              count, SBLF_N_STATES);
      return 2;
    }
  }
  /* runtime parameters */
  if (SBLF_N_P == 0 && (p_file || p_values)) {
    fprintf(stderr, "sblf_sim: this library has no runtime parameters; --p/--p-values are not accepted\n");
    return 2;
  }
  if (SBLF_N_P > 0) {
    char *text;
    if (!p_file == !p_values) {
      fprintf(stderr, "sblf_sim: this library takes %d runtime parameters: give --p FILE or --p-values LIST\n",
              SBLF_N_P);
      return 2;
    }
    text = p_file ? read_file(p_file) : 0;
    if (p_file && !text) return 1;
    rc = parse_numbers(p_file ? text : p_values, p_file ? p_file : "--p-values", p, SBLF_N_P, &count);
    free(text);
    if (rc) return 2;
    if (count != SBLF_N_P) {
      fprintf(stderr, "sblf_sim: runtime parameters: got %d values; valid: exactly %d\n", count, SBLF_N_P);
      return 2;
    }
  }

  capacity = SIM_CHUNK / every + 2;
  k_buf = (long long *) malloc(sizeof(long long) * (size_t) capacity);
  x_buf = (double *) malloc(sizeof(double) * (size_t) capacity * SBLF_N_STATES);
  r_buf = (double *) malloc(sizeof(double) * (size_t) capacity * 3);
  t_buf = (double *) malloc(sizeof(double) * (size_t) capacity * 3);
  if (!k_buf || !x_buf || !r_buf || !t_buf) {
    fprintf(stderr, "sblf_sim: out of memory\n");
    return 1;
  }
  if (out_path && !(out = fopen(out_path, "w"))) {
    fprintf(stderr, "sblf_sim: cannot write %s: %s\n", out_path, strerror(errno));
    return 1;
  }

  print_header(out);
  if (sblf_eval_monitor((double) k0 * dt, x, p, 0, ratio, tau) != SBLF_OK) {
    fprintf(stderr, "sblf_sim: evaluating the initial state failed\n");
    return 1;
  }
  print_row(out, k0, dt, x, ratio, tau);
  for (i = 0; i < 3; ++i) {
    max_ratio[i] = ratio[i];
    max_tau[i] = fabs(tau[i]);
    if (ratio[i] >= 1.0) first_violation = k0;
  }

  k = k0;
  while (done < n_steps && flag == SBLF_FLAG_OK) {
    long long n = n_steps - done < SIM_CHUNK ? n_steps - done : SIM_CHUNK, n_stored, k_last, fv, r;
    double mr[3], mt[3];
    long long mrk[3];
    rc = sblf_rollout(x, p, k, n, dt, every, stop_on_barrier, limit, capacity, k_buf, x_buf, r_buf, t_buf,
                      &n_stored, x_last, &k_last, mr, mrk, mt, &fv, &flag, &flag_index);
    if (rc != SBLF_OK) {
      fprintf(stderr, "sblf_sim: sblf_rollout failed with code %d at step %lld\n", rc, k);
      return 1;
    }
    for (r = 0; r < n_stored; ++r)
      print_row(out, k_buf[r], dt, x_buf + r * SBLF_N_STATES, r_buf + 3 * r, t_buf + 3 * r);
    if (n_stored > 0) memcpy(last_ratio, r_buf + 3 * (n_stored - 1), sizeof last_ratio);
    for (i = 0; i < 3; ++i) {
      max_ratio[i] = mr[i] > max_ratio[i] || isnan(mr[i]) ? mr[i] : max_ratio[i];
      max_tau[i] = mt[i] > max_tau[i] || isnan(mt[i]) ? mt[i] : max_tau[i];
    }
    if (first_violation < 0 && fv >= 0) first_violation = fv;
    done += k_last - k;
    k = k_last;
    memcpy(x, x_last, sizeof x);
  }
  if (out != stdout && fclose(out) != 0) {
    fprintf(stderr, "sblf_sim: writing %s failed\n", out_path);
    return 1;
  }
  if (out == stdout) fflush(stdout);

  if (flag == SBLF_FLAG_BARRIER)
    fprintf(stderr, "sblf_sim: barrier reached at t = %.6g s (step %lld) on axis %s: |z1|/Nb = %.6g >= 1; "
            "the SBLF is undefined beyond it, so the run stops (rows up to it written)\n",
            (double) k * dt, k, sim_axes[flag_index], last_ratio[flag_index]);
  else if (flag == SBLF_FLAG_NONFINITE)
    fprintf(stderr, "sblf_sim: non-finite state at t = %.6g s (step %lld): state[%d] = %g; run stopped\n",
            (double) k * dt, k, flag_index, x[flag_index]);
  else if (flag == SBLF_FLAG_DIVERGED)
    fprintf(stderr, "sblf_sim: divergence at t = %.6g s (step %lld): |state[%d]| = %.6g exceeds --limit %g; "
            "run stopped\n",
            (double) k * dt, k, flag_index, fabs(x[flag_index]), limit);
  if (!quiet) {
    fprintf(stderr, "sblf_sim: %s after %lld %s steps of %g s (t = %.6g s); max |z1_i|/Nb_i = [%.6g, %.6g, %.6g]",
            flag == SBLF_FLAG_OK ? "completed" : "stopped", done, SBLF_METHOD, dt, (double) k * dt,
            max_ratio[0], max_ratio[1], max_ratio[2]);
    if (first_violation >= 0) fprintf(stderr, ", first |z1_i| >= Nb_i at t = %.6g s\n", (double) first_violation * dt);
    else fputs(", constraint kept\n", stderr);
  }
  free(k_buf);
  free(x_buf);
  free(r_buf);
  free(t_buf);
  return flag == SBLF_FLAG_OK ? 0 : 3;
}
"""
)

MAKEFILE = """\
# Rebuild libsblf_codegen.so and sblf_sim from the sources, with the flags sblf_tools used
# (generated by sblf_tools/codegen.py). On a target: make CC=<cross compiler> [CFLAGS="-std=c99 -O2"].
CC = {cc}
CFLAGS = {cflags}
LDLIBS = {ldlibs}

all: {so} {sim}

{lib}.o: {lib}.c {lib}.h
\t$(CC) $(CFLAGS) -c {lib}.c -o $@

{sim}.o: {sim}.c {lib}.h
\t$(CC) $(CFLAGS) -c {sim}.c -o $@

{so}: {lib}.o
\t$(CC) -shared {lib}.o -o $@ $(LDLIBS)

{sim}: {sim}.o {lib}.o
\t$(CC) {sim}.o {lib}.o -o $@ $(LDLIBS)

clean:
\trm -f {lib}.o {sim}.o {so} {sim}

.PHONY: all clean
"""


def _insert_before_extern_c_end(text: str, block: str) -> str:
    """Insert ``block`` before the file's closing ``#ifdef __cplusplus } #endif`` (or append)."""
    marker = "#ifdef __cplusplus\n} /* extern \"C\" */\n#endif"
    pos = text.rfind(marker)
    if pos < 0:
        return text + block
    return text[:pos] + block + "\n" + text[pos:]


# =================================================================================================
# Sources
# =================================================================================================


@dataclass
class Sources:
    """The generated texts and what the manifest says about them."""

    files: dict[str, str]
    functions: dict[str, dict]
    model: dict
    generate_s: float
    method: str


def _port_info(f: ca.Function, out: bool) -> list[dict]:
    n = f.n_out() if out else f.n_in()
    rows = []
    for i in range(n):
        sp = f.sparsity_out(i) if out else f.sparsity_in(i)
        rows.append(
            {
                "name": f.name_out(i) if out else f.name_in(i),
                "shape": [int(sp.size1()), int(sp.size2())],
                "nnz": int(sp.nnz()),
                "dense": bool(sp.is_dense()),
            }
        )
    return rows


FUNCTION_DOCS = {
    "sblf_closed_loop_monitor": "closed-loop vector field and monitors (x_dot, |z1|/Nb, tau) at (t, x); "
    "one SX graph with CSE",
    "sblf_closed_loop_rhs": "closed-loop vector field x_dot = F(t, x), x = [eta; v; W_hat]",
    "sblf_alpha1": "virtual control alpha1, eq. (12)",
    "sblf_alpha1_dot": "exact time derivative of alpha1 along eta_dot = J(eta) v",
    "sblf_tau": "control law tau, eq. (20) (NN) or (18) (ideal)",
    "sblf_w_dot": "NN weight update law W_hat_dot, eq. (21)",
    "sblf_vessel_rhs": "vessel model eq. (1): eta_dot = J(eta) v, v_dot = M^-1 (tau + d - C v - D v - g)",
    "sblf_z1_ratio": "|z1_i| / Nb_i, the barrier check",
}


def generate_sources(loop: ClosedLoop, method: str = "rk4") -> Sources:
    """Generate ``sblf_codegen.c/.h``, ``sblf_sim.c`` and the ``Makefile`` texts (nothing compiled)."""
    t0 = time.perf_counter()
    fns = library_functions(loop, method)
    gen = ca.CodeGenerator(
        LIB_NAME, {"with_header": True, "casadi_real": "double", "casadi_int": "long long int"}
    )
    for fn in fns.values():
        gen.add(fn)
    with tempfile.TemporaryDirectory(prefix="sblf-gen-") as tmp:
        gen.generate(tmp + os.sep)
        c_text = (Path(tmp) / f"{LIB_NAME}.c").read_text()
        h_text = (Path(tmp) / f"{LIB_NAME}.h").read_text()
    d = loop.design
    n_p = int(d.p.shape[0]) if loop.is_parametric else 0
    nodes = tuple(d.rbf.nodes) if d.rbf is not None else ()
    monitor, step_k1 = "sblf_closed_loop_monitor", f"sblf_{method}_step_k1"
    subst = {
        "n_states": loop.n_states,
        "n_p": n_p,
        "is_barrier": int(d.is_barrier),
        "method": method,
        "law": d.law,
        "variant": d.variant,
        "flag_ok": FLAG_OK,
        "flag_barrier": FLAG_BARRIER,
        "flag_nonfinite": FLAG_NONFINITE,
        "flag_diverged": FLAG_DIVERGED,
        "monitor": monitor,
        "monitor_work": f"{monitor}_work",
        "step_k1": step_k1,
        "step_k1_work": f"{step_k1}_work",
        "monitor_p_arg": "ws->arg[2] = p;" if n_p else "(void) p;",
        "step_p_arg": "ws->arg[4] = p;" if n_p else "(void) p;",
        "nodes": ", ".join(str(n) for n in nodes) if nodes else "0",
        "n_axes": len(nodes),
        "lib_name": LIB_NAME,
    }
    c_text = _insert_before_extern_c_end(c_text, ROLLOUT_C.substitute(subst))
    h_text = _insert_before_extern_c_end(h_text, ROLLOUT_H.substitute(subst))
    sim_text = SIM_C.substitute(subst)
    functions = {}
    for name, fn in fns.items():
        functions[name] = {
            "kind": "casadi",
            "doc": FUNCTION_DOCS.get(name, _step_doc(name, method)),
            "inputs": _port_info(fn, out=False),
            "outputs": _port_info(fn, out=True),
            "n_instructions": int(fn.n_instructions()),
            "symbolic": "SX" if fn.is_a("SXFunction") else "MX",
        }
    functions["sblf_rollout"] = {
        "kind": "handwritten",
        "doc": "N fixed steps in C with the stop conditions and metrics of CasadiBackend.advance",
        "signature": _prototype("sblf_rollout"),
    }
    functions["sblf_eval_monitor"] = {
        "kind": "handwritten",
        "doc": "x_dot, |z1|/Nb and tau at (t, x) with input checks (NULL outputs are skipped)",
        "signature": _prototype("sblf_eval_monitor"),
    }
    model = {
        "law": d.law,
        "variant": d.variant,
        "method": method,
        "n_states": loop.n_states,
        "parametric": bool(loop.is_parametric),
        "n_p": n_p,
        "is_barrier": bool(d.is_barrier),
        "nn_nodes": list(nodes),
    }
    files = {f"{LIB_NAME}.c": c_text, f"{LIB_NAME}.h": h_text, f"{SIM_NAME}.c": sim_text}
    return Sources(files, functions, model, time.perf_counter() - t0, method)


def _prototype(name: str) -> str:
    """The C prototype of a hand-written function, from ROLLOUT_H (one line)."""
    m = re.search(r"int " + name + r"\(.*?\);", ROLLOUT_H.template, re.S)
    return " ".join(m.group(0).split()) if m else name


def _step_doc(name: str, method: str) -> str:
    if name.endswith("_step_k1"):
        return f"one {method} step given k1 = f(t, x) (used by the rollout)"
    return f"one {method} step -> (x_next, |z1|/Nb, tau at (t + dt, x_next)), as simulate.step_function"


# =================================================================================================
# Build
# =================================================================================================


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


# =================================================================================================
# Loading
# =================================================================================================

_VOIDP = ctypes.c_void_p
_LL = ctypes.c_longlong
_ROLLOUT_ARGTYPES = [
    _VOIDP, _VOIDP, _LL, _LL, ctypes.c_double, _LL, ctypes.c_int, ctypes.c_double,
    _LL, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP,
    _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP, _VOIDP,
]  # fmt: skip
_ROLLOUT_ERRORS = {
    1: "an argument is out of range",
    2: "x0 or p is not finite",
    3: "out of memory",
    4: "a generated function reported failure",
    5: "more rows to store than the buffer holds",
}


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class CompiledLibrary:
    """A loaded build: ``path`` (cache entry), ``manifest``, ``built`` (compiled in this call).

    Loading refuses a library whose ``casadi_real`` is not an 8-byte double or whose
    ``casadi_int`` is not 8 bytes (CasADi's ``external`` would load it and return garbage), or
    whose state dimension disagrees with the manifest.
    """

    def __init__(self, path: Path, manifest: dict, built: bool = False):
        self.path = Path(path)
        self.manifest = manifest
        self.built = built
        self.key = manifest["hash"]
        self.so_path = self.path / manifest["library"]
        self.program = self.path / manifest["program"]
        self.dll = ctypes.CDLL(str(self.so_path))
        self._check_abi()
        self.rollout = self.dll.sblf_rollout
        self.rollout.argtypes = _ROLLOUT_ARGTYPES
        self.rollout.restype = ctypes.c_int
        self._functions: dict[str, CheckedFunction] = {}

    def _check_abi(self) -> None:
        def int_symbol(name: str) -> int:
            fn = getattr(self.dll, name)
            fn.argtypes = []
            fn.restype = ctypes.c_int
            return int(fn())

        real = int_symbol(f"{LIB_NAME}_casadi_real_size")
        if real != 8:
            raise RuntimeError(
                f"{self.so_path}: casadi_real is {real} bytes, expected 8 (double); refusing to load it "
                f"(its functions would read and write doubles as another type and return garbage)"
            )
        integer = int_symbol(f"{LIB_NAME}_casadi_int_size")
        if integer != ctypes.sizeof(ctypes.c_longlong):
            raise RuntimeError(
                f"{self.so_path}: casadi_int is {integer} bytes, expected 8 (long long); refusing to load it"
            )
        n = int_symbol("sblf_n_states")
        if n != self.manifest["model"]["n_states"]:
            want = self.manifest["model"]["n_states"]
            raise RuntimeError(f"{self.so_path}: {n} states, but its manifest says {want}")

    @property
    def n_states(self) -> int:
        return int(self.manifest["model"]["n_states"])

    @property
    def n_p(self) -> int:
        return int(self.manifest["model"]["n_p"])

    def function_names(self) -> list[str]:
        return [n for n, f in self.manifest["functions"].items() if f["kind"] == "casadi"]

    def function(self, name: str) -> "CheckedFunction":
        """A generated Function by name, loaded with ``casadi.external`` behind input checks."""
        if name not in self._functions:
            spec = self.manifest["functions"].get(name)
            if spec is None or spec["kind"] != "casadi":
                valid = ", ".join(self.function_names())
                raise KeyError(f"{name!r} is not a generated function of {self.so_path}; valid: {valid}")
            self._functions[name] = CheckedFunction(name, self.so_path, spec)
        return self._functions[name]


class CheckedFunction:
    """A generated Function called through ``casadi.external`` with the checks it lacks.

    Each input must have exactly its port's shape (a column ``(n, 1)`` also accepts ``(n,)``, a
    scalar also ``()``): no broadcasting of scalars, no row vectors. Every input must be finite.
    Outputs are dense numpy arrays (columns as 1-D); a tuple when there are several.
    """

    def __init__(self, name: str, so_path: Path, spec: dict):
        self.name = name
        self.spec = spec
        self.ext = ca.external(name, str(so_path))
        self.in_names = [p["name"] for p in spec["inputs"]]
        self.out_names = [p["name"] for p in spec["outputs"]]
        got = [self.ext.name_in(i) for i in range(self.ext.n_in())]
        if got != self.in_names:
            raise RuntimeError(f"{name} in {so_path}: inputs {got} but the manifest says {self.in_names}")

    def _check(self, port: dict, value) -> ca.DM:
        rows, cols = port["shape"]
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{self.name}: input '{port['name']}' must be numeric, got {value!r}") from None
        ok = arr.shape == (rows, cols) or (cols == 1 and arr.shape == (rows,)) or (rows * cols == 1 and arr.shape == ())
        if not ok:
            want = f"({rows},) or ({rows}, 1)" if cols == 1 else f"({rows}, {cols})"
            raise ValueError(
                f"{self.name}: input '{port['name']}' must have shape {want}, got {arr.shape} "
                f"(casadi.external would broadcast a scalar or accept a transposed vector silently)"
            )
        finite = np.isfinite(arr).ravel(order="F")
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(
                f"{self.name}: input '{port['name']}'[{i}] = {float(arr.ravel(order='F')[i])!r} is not finite; "
                f"valid: finite numbers (the generated code would propagate it silently)"
            )
        return ca.DM(arr.reshape(rows, cols, order="F"))

    def __call__(self, *args):
        if len(args) != len(self.in_names):
            ports = ", ".join(self.in_names)
            raise TypeError(f"{self.name} takes {len(self.in_names)} inputs ({ports}), got {len(args)}")
        dms = [self._check(port, a) for port, a in zip(self.spec["inputs"], args)]
        outs = self.ext.call(dms)
        res = []
        for port, o in zip(self.spec["outputs"], outs):
            arr = np.asarray(ca.densify(o).full(), dtype=float)
            res.append(arr[:, 0].copy() if port["shape"][1] == 1 else arr)
        return res[0] if len(res) == 1 else tuple(res)


# =================================================================================================
# The compiled backend
# =================================================================================================


def _as_int(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} = {value!r} is out of range; valid: an integer >= {lo}")
    return int(value)


class CBackend:
    """The compiled backend: the step loop runs in C (``sblf_rollout``), one call per chunk.

    Same :class:`~sblf_tools.simulate.Chunk` as :class:`~sblf_tools.simulate.CasadiBackend` for the
    same arguments, bitwise (see the module docstring). Construction compiles the library on first
    use of a model (~8 s for the NN law) and loads it from the build cache afterwards.

    Parameters
    ----------
    loop : ClosedLoop
    method : {"rk4", "euler"}
    p_value : array, optional
        Runtime parameters of a parametric loop (default ``loop.p_value``); may be reassigned
        between runs (a sweep re-uses one compiled library).
    options : BuildOptions, optional
    cache : BuildCache, optional
    """

    name = "c"

    def __init__(self, loop: ClosedLoop, method: str = "rk4", p_value=None, *, options: BuildOptions | None = None,
                 cache: BuildCache | None = None):
        self.loop = loop
        self.method = method
        self.library = build_library(loop, method, options=options, cache=cache)
        if self.library.n_states != loop.n_states:  # pragma: no cover - the key covers it
            raise RuntimeError(f"library has {self.library.n_states} states, the loop {loop.n_states}")
        self.p_value = loop.p_value if p_value is None else p_value

    def _p(self) -> np.ndarray:
        n_p = self.library.n_p
        if n_p == 0:
            return np.zeros(1)
        p = np.ascontiguousarray(self.p_value, dtype=np.float64)
        if p.shape != (n_p,):
            raise ValueError(f"p_value must have shape ({n_p},) (PARAM_LAYOUT), got {p.shape}")
        if not np.isfinite(p).all():
            i = int(np.argmin(np.isfinite(p)))
            raise ValueError(f"p_value[{i}] = {float(p[i])!r} is not finite; valid: finite numbers")
        return p

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit) -> Chunk:
        """Advance ``n`` steps from step ``k0`` (state ``x0`` at t = k0*dt); see CasadiBackend.advance."""
        loop = self.loop
        nx = loop.n_states
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        if x0.shape != (nx,):
            raise ValueError(f"x0 must have shape ({nx},), got {x0.shape}")
        finite = np.isfinite(x0)
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(f"x0 must be finite; non-finite entry {loop.labels[i]} = {float(x0[i])!r}")
        k0 = _as_int("k0", k0, 0)
        n = _as_int("n", n, 0)
        store_every = _as_int("store_every", store_every, 1)
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} is out of range; valid: a finite number > 0")
        limit = float(limit)
        if not limit > 0:
            raise ValueError(f"limit = {limit!r} is out of range; valid: a number > 0")
        p = self._p()
        capacity = n // store_every + 2
        k_store = np.zeros(capacity, dtype=np.int64)
        x_store = np.zeros((capacity, nx), dtype=np.float64)
        x_last = np.zeros(nx, dtype=np.float64)
        n_stored = np.zeros(1, dtype=np.int64)
        k_last = np.zeros(1, dtype=np.int64)
        max_ratio = np.zeros(3, dtype=np.float64)
        max_ratio_k = np.zeros(3, dtype=np.int64)
        max_tau = np.zeros(3, dtype=np.float64)
        first = np.zeros(1, dtype=np.int64)
        flag = np.zeros(1, dtype=np.int32)
        index = np.zeros(1, dtype=np.int32)
        rc = self.library.rollout(
            _ptr(x0), _ptr(p), k0, n, dt, store_every, int(bool(stop_on_barrier)), limit,
            capacity, _ptr(k_store), _ptr(x_store), None, None, _ptr(n_stored),
            _ptr(x_last), _ptr(k_last), _ptr(max_ratio), _ptr(max_ratio_k), _ptr(max_tau), _ptr(first), _ptr(flag),
            _ptr(index),
        )  # fmt: skip
        if rc != 0:
            raise RuntimeError(f"sblf_rollout failed (code {rc}: {_ROLLOUT_ERRORS.get(rc, 'unknown')})")
        ns = int(n_stored[0])
        return Chunk(
            k_store=k_store[:ns].copy(),
            x_store=x_store[:ns].copy(),
            k_last=int(k_last[0]),
            x_last=x_last,
            max_ratio=max_ratio,
            max_abs_tau=max_tau,
            max_ratio_k=max_ratio_k,
            first_violation_k=None if first[0] < 0 else int(first[0]),
            flag=int(flag[0]),
            flag_index=int(index[0]),
        )


# =================================================================================================
# Export (`sblf codegen --out DIR`) and the command line
# =================================================================================================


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
    from .cli import UsageError, _user_config
    from .run import prepare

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
    from .cli import add_design_args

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

