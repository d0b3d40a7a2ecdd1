"""C code generation, compilation, hash-keyed build cache, loading, and the compiled backend.

What is generated
-----------------
One C99 source ``sblf_codegen.c`` and its header ``sblf_codegen.h`` (CasADi's CodeGenerator, all
Functions of :func:`library_functions` under stable names, plus the hand-written rollout below),
compiled with the system C compiler (``$CC``, else ``cc``) into ``libsblf_codegen.so``, and the
standalone program ``sblf_sim`` (``sblf_sim.c`` + ``sblf_codegen.c`` + libm, nothing else).

Structure (what keeps the C small and fast; measured on the 1542-state NN law, 2-core VM, gcc 12)
----------------------------------------------------------------------------------------------
- The adaptive-NN loop (nominal plant) is generated SPLIT AT THE NETWORK (:func:`nn_kernel_functions`):
  two small CSE'd SX Functions, ``sblf_nn_pre(t, eta, v) -> (Z, z2, width^2, gamma, sigma)`` and
  ``sblf_nn_post(t, eta, v, nn) -> ((eta_dot, v_dot), ratio, tau)``, around the node-wise work of
  eqs. (5), (20) (W^T S) and (21), which becomes loops over the nodes: in ``sblf_closed_loop_monitor``
  (MX over pre/post: vector operations) and, for the rollout, in the hand-written kernel
  ``sblf_nn_monitor`` of :data:`ROLLOUT_C`. Every operation is the one of the closed loop's SX graph,
  in its order (sums left to right, as ``ca.dot`` and ``sum2`` build them), so the results are
  BITWISE equal to the CasADi backend (checked at generation at random states, and by the tests; the
  CasADi backend's own graph is unchanged). This file: 294 KiB, 8.8k lines, ~3 s at -O2, ~18 us per
  RK4 step (the former single unrolled SX monitor: 486 KiB, 19.6k lines, ~8.5 s, ~29 us).
  Other loops (ideal laws, a frozen network, the robustness studies' perturbed plants) keep ONE SX
  Function with CSE, ``sblf_closed_loop_monitor(t, x) -> (x_dot, ratio, tau)``.
- Every other Function that needs the closed loop (``sblf_closed_loop_rhs``, ``sblf_tau``,
  ``sblf_w_dot``, the steps) is a small MX Function *calling* the monitor, never a second copy of
  the graph. Measured alternatives: a fully inlined SX RK4 step is ~2 MB of C and >80 s at -O2
  (CASADI-NOTES); one SX Function per named quantity 3.1 MB; simulate.step_function's MX step over
  the plain SX rhs and monitor 1.3 MB, 12 s.
- The step loop is C: :data:`ROLLOUT_C` (hand-written, appended to the CasADi output) computes the
  step ``sblf_<method>_step_k1`` computes (same operations, same order, as three fused loops over
  the state) from f = the kernel or the monitor, checks the stop conditions after every step and
  stores rows into caller buffers. Re-using the monitor's x_dot as the next k1 makes RK4 cost 4
  (not 5) graph evaluations per step whenever the monitor's time t + dt equals the next step's k*dt
  in floating point (at dt = 1e-3: 97 % of the first 1000 steps, 67 % of 100 s);
  otherwise f(k*dt, x) is evaluated anew. Every evaluation thus sees exactly the arguments the
  CasADi backend uses, and the results are bitwise equal to it.
- Opt-in fast mode (``BuildOptions(fast=True)``, ``sblf simulate --fast``; never the default): -O3
  -march=native and the fast-math subset justified in :mod:`.compiler` (FAST_CFLAGS), glibc's vector
  exp in the node loop, one reciprocal of width^2 instead of a division per node. Not bitwise equal:
  its deviation is measured in benchmarks/RESULTS.md and bounded by tests/test_fast_mode.py.

Guards against CasADi's silent pitfalls (see /work/shared/CASADI-NOTES.md): loading checks
``sblf_codegen_casadi_real_size() == 8`` and the integer size; outputs are densified before
generation; :class:`CheckedFunction` and :class:`CBackend` check shapes and finiteness of inputs
themselves (``casadi.external`` broadcasts scalars and passes NaN through).


Hardening: the compiler runs in process groups of its own that die with the Python process
(:mod:`.process`); a first compile announces itself in one line (``note``, :func:`set_build_notes`);
``sblf codegen --out`` is claimed through :mod:`sblf_tools.util.outdir` and receives deterministic files only
(the machine's side goes to ``timings.json``).

The package is split by responsibility (compiler, functions, sources, build, process, library, backend, cli);
the public API is re-exported here. The hand-written C lives in ``*.in`` files beside these modules.
"""

from __future__ import annotations

from ..util.errors import CompileError, CompilerNotFound
from .backend import CBackend, ReplayBackend, rollout_batch
from .build import build_library, set_build_notes
from .compiler import LIB_NAME, SIM_NAME, BuildOptions, Compiler, compiler_available, find_compiler
from .exporting import export
from .functions import NNKernel, library_functions, nn_kernel_functions, reference_functions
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
    "NNKernel",
    "nn_kernel_functions",
    "Sources",
    "generate_sources",
    "build_library",
    "set_build_notes",
    "CompiledLibrary",
    "CheckedFunction",
    "CBackend",
    "export",
]
