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


Hardening: the compiler runs in process groups of its own that die with the Python process
(:mod:`.process`); a first compile announces itself in one line (``note``, :func:`set_build_notes`);
``sblf codegen --out`` is claimed through :mod:`sblf_tools.outdir` and receives deterministic files only
(the machine's side goes to ``timings.json``).

The package is split by responsibility (compiler, functions, sources, build, process, library, backend, cli);
the public API is re-exported here. The hand-written C lives in ``*.in`` files beside these modules.
"""

from __future__ import annotations

from .backend import CBackend, ReplayBackend, rollout_batch
from .build import build_library, set_build_notes
from .cli import export, register_cli
from .compiler import (
    LIB_NAME,
    SIM_NAME,
    BuildOptions,
    CompileError,
    Compiler,
    CompilerNotFound,
    compiler_available,
    find_compiler,
)
from .functions import library_functions, reference_functions
from .library import CheckedFunction, CompiledLibrary
from .sources import Sources, generate_sources

__all__ = [
    "LIB_NAME",
    "ReplayBackend",
    "rollout_batch",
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
    "set_build_notes",
    "CompiledLibrary",
    "CheckedFunction",
    "CBackend",
    "export",
    "register_cli",
]
