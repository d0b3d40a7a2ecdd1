"""Generating the C sources: CasADi's CodeGenerator output plus the hand-written rollout, and their manifest."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..design.closed_loop import ClosedLoop
from ..sim.simulate import FLAG_BARRIER, FLAG_DIVERGED, FLAG_NONFINITE, FLAG_OK, is_symmetric, noise_width
from .c_sources import ROLLOUT_C, ROLLOUT_H, SIM_C, insert_before_extern_c_end
from .compiler import LIB_NAME, SIM_NAME
from .functions import NNKernel, library_functions, nn_kernel_functions

__all__ = ["Sources", "generate_sources"]


@dataclass
class Sources:
    """The generated texts and what the manifest says about them."""

    files: dict[str, str]
    functions: dict[str, dict]
    model: dict
    generate_s: float
    method: str
    fast: bool = False  # generated for the opt-in fast mode (BuildOptions.fast): vector exp declared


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
    "sblf_jump": "sampled-data controller at a control instant: u = tau(t, y), W_hat += Tc W_hat_dot(t, y), "
    "y = [eta; v] + noise (uncertain_loop.py)",
}


# Fast mode only: glibc's libmvec exports vector variants of exp (_ZGV{b,c,d,e}N{2,4,4,8}v_exp); glibc's own
# <math.h> declares them only under __FAST_MATH__, which needs -ffinite-math-only (refused, see FAST_CFLAGS).
# Declared here, the compiler may call them in the vectorised node loops (with -fno-math-errno). gcc only:
# clang has no simd attribute; other C libraries have no libmvec.
SIMD_EXP_DECL = """
/* sblf_tools fast mode: glibc's vector exp (libmvec) for the vectorised node loops */
#define SBLF_FAST 1
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__)
__attribute__((simd("notinbranch"))) extern double exp(double);
#endif
"""


def generate_sources(loop: ClosedLoop, method: str = "rk4", fast: bool = False) -> Sources:
    """Generate ``sblf_codegen.c/.h``, ``sblf_sim.c`` and the ``Makefile`` texts (nothing compiled).

    ``fast``: the sources of the opt-in fast mode (the vector exp declared after ``<math.h>``).
    """
    t0 = time.perf_counter()
    kernel = nn_kernel_functions(loop)
    fns = library_functions(loop, method, kernel)
    internal = {} if kernel is None else {"sblf_nn_pre": kernel.pre, "sblf_nn_post": kernel.post}
    gen = ca.CodeGenerator(
        LIB_NAME, {"with_header": True, "casadi_real": "double", "casadi_int": "long long int"}
    )
    for fn in (*fns.values(), *internal.values()):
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
        "has_jump": int(loop.jump_function is not None),
        "jump": "sblf_jump",
        "jump_work": "sblf_jump_work",
        "jump_p_arg": "ws->arg[4] = p;" if n_p else "(void) p;",
        "nodes": ", ".join(str(n) for n in nodes) if nodes else "0",
        "is_rk4": int(method == "rk4"),
        "nn_kernel_defs": _kernel_defs(kernel),
        "nn_distance": _kernel_distance(kernel),
        "nn_weights": _kernel_weights(kernel),
        "nn_accumulate": _kernel_accumulate(kernel),
        "nn_update": _kernel_update(kernel),
        "nn_pre_p_arg": "ws->arg[3] = p;" if n_p else "(void) p;",
        "nn_post_p_arg": "ws->arg[4] = p;" if n_p else "",
        "n_axes": loop.n_axes,
        "n_blocks": len(nodes),
        "n_noise": noise_width(loop),
        "symmetric": int(is_symmetric(loop)),
        "lib_name": LIB_NAME,
        **sim_texts(loop),
    }
    if fast:
        include = "#include <math.h>\n"
        if include not in c_text:  # pragma: no cover - CasADi's generated file always includes it
            raise RuntimeError("generated C has no #include <math.h>; cannot declare the vector exp")
        c_text = c_text.replace(include, include + SIMD_EXP_DECL, 1)
    c_text = insert_before_extern_c_end(c_text, ROLLOUT_C.substitute(subst))
    h_text = insert_before_extern_c_end(h_text, ROLLOUT_H.substitute(subst))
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
    for name, fn in internal.items():
        functions[name] = {
            "kind": "casadi-internal",
            "doc": INTERNAL_DOCS[name],
            "inputs": _port_info(fn, out=False),
            "outputs": _port_info(fn, out=True),
            "n_instructions": int(fn.n_instructions()),
            "symbolic": "SX",
        }
    functions["sblf_rollout"] = {
        "kind": "handwritten",
        "doc": "N fixed steps in C with the stop conditions and metrics of CasadiBackend.advance",
        "signature": _prototype("sblf_rollout"),
    }
    functions["sblf_rollout_sampled"] = {
        "kind": "handwritten",
        "doc": "sblf_rollout of a sampled-data loop: the jump (sblf_jump) at every control instant",
        "signature": _prototype("sblf_rollout_sampled"),
    }
    functions["sblf_rollout_batch"] = {
        "kind": "handwritten",
        "doc": "B independent rollouts (own x0, p, noise) on n_threads POSIX threads; bitwise the single rollouts",
        "signature": _prototype("sblf_rollout_batch"),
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
        "params_sha256": None if loop.is_parametric else params_sha256(d.p_value),
        "loop_kind": loop.kind,
        "fast": bool(fast),
        "nn_kernel": kernel is not None,
    }
    files = {f"{LIB_NAME}.c": c_text, f"{LIB_NAME}.h": h_text, f"{SIM_NAME}.c": sim_text}
    return Sources(files, functions, model, time.perf_counter() - t0, method, fast)


INTERNAL_DOCS = {
    "sblf_nn_pre": "the rollout's NN kernel, first half: Z = [eta; v; alpha1; alpha1_dot], z2, width^2, gamma, sigma",
    "sblf_nn_post": "the rollout's NN kernel, second half: (eta_dot, v_dot), |z1|/Nb, tau given nn = W^T S (eq. (20))",
}


def _kernel_defs(kernel: NNKernel | None) -> str:
    """The constants of the rollout's NN kernel (rollout.c.in, sblf_nn_monitor): sizes and the centres."""
    if kernel is None:
        return "#define SBLF_NN_KERNEL 0\n#define SBLF_NN_L 1"
    l, q = kernel.centres.shape
    rows = [", ".join(repr(float(c)) for c in kernel.centres[:, j]) for j in range(q)]  # repr: exact round trip
    return "\n".join([
        "#define SBLF_NN_KERNEL 1",
        f"#define SBLF_NN_Q {q} /* network inputs */",
        f"#define SBLF_NN_L {l} /* nodes of the layer; output j uses the first SBLF_NN_Nj */",
        *[f"#define SBLF_NN_N{j} {nj}" for j, nj in enumerate(kernel.nodes)],
        f"#define SBLF_NN_NMIN {min(kernel.nodes)}",
        "/* the centres mu_kj of the layer (rbf.py), input-major: sblf_nn_centres[j * SBLF_NN_L + k] */",
        "static const casadi_real sblf_nn_centres[SBLF_NN_Q * SBLF_NN_L] = {",
        *[f"  /* j = {j} */ {row}," for j, row in enumerate(rows)],
        "};",
    ])


def _kernel_distance(kernel: NNKernel | None) -> str:
    """|Z - mu_k|^2 as rbf.gaussian_basis sums it (left to right over the inputs), one statement per input."""
    if kernel is None:
        return ""
    q = kernel.centres.shape[1]
    lines = ["    d = Z[0] - c[0];", "    q = d * d;"]
    for j in range(1, q):
        lines += [f"    d = Z[{j}] - c[{j} * SBLF_NN_L];", "    q = q + d * d;"]
    return "\n".join(lines)


def _kernel_weights(kernel: NNKernel | None) -> str:
    """The pointers W0, W1, ... to the weight blocks W_hat_j in the state x = [eta; v; W_hat_1; ...]."""
    if kernel is None:
        return ""
    parts = ["*restrict W0 = x + 2 * SBLF_N_AXES"]
    parts += [f"*restrict W{j} = W{j - 1} + SBLF_NN_N{j - 1}" for j in range(1, len(kernel.nodes))]
    return "  const casadi_real " + ", ".join(parts) + ";"


def _kernel_accumulate(kernel: NNKernel | None) -> str:
    """nn_j = W_j^T S_j (eq. (20)) summed from the first product, left to right (ca.dot's order), one scalar
    accumulator per block; the blocks share the loop over their common first SBLF_NN_NMIN nodes."""
    if kernel is None:
        return ""
    b = range(len(kernel.nodes))
    lines = ["    casadi_real " + ", ".join(f"r{j} = W{j}[0] * S[0]" for j in b) + ";",
             "    for (k = 1; k < SBLF_NN_NMIN; ++k) {"]
    lines += [f"      r{j} = r{j} + W{j}[k] * S[k];" for j in b]
    lines += ["    }"]
    lines += [f"    for (k = SBLF_NN_NMIN; k < SBLF_NN_N{j}; ++k) r{j} = r{j} + W{j}[k] * S[k];" for j in b]
    lines += [f"    nn[{j}] = r{j};" for j in b]
    return "\n".join(lines)


def _kernel_update(kernel: NNKernel | None) -> str:
    """W_j_dot = (-gamma_j) (S_j z2_j + sigma_j W_j), eq. (21), into x_dot's weight blocks D0, D1, ..."""
    if kernel is None:
        return ""
    b = range(len(kernel.nodes))
    ptrs = ["*restrict D0 = x_dot + 2 * SBLF_N_AXES"]
    ptrs += [f"*restrict D{j} = D{j - 1} + SBLF_NN_N{j - 1}" for j in range(1, len(kernel.nodes))]
    lines = ["    casadi_real " + ", ".join(ptrs) + ";",
             "    const casadi_real " + ", ".join(f"g{j} = -gamma[{j}]" for j in b) + ";"]
    lines += [f"    for (k = 0; k < SBLF_NN_N{j}; ++k) D{j}[k] = g{j} * (S[k] * z2[{j}] + sigma[{j}] * W{j}[k]);"
              for j in b]
    return "\n".join(lines)


def _c_strings(names) -> str:
    return ", ".join('"' + str(n).replace("\\", "\\\\").replace('"', '\\"') + '"' for n in names)


def sim_texts(loop: ClosedLoop) -> dict[str, str]:
    """sim.c.in's axis names (messages) and CSV column names of eta, v, the ratios and tau."""
    n = loop.n_axes
    axes, _, base = loop.plant_labels()
    return {
        "sim_axes": _c_strings(axes),
        "sim_base": _c_strings(base),
        "sim_tail": "".join(f",ratio_{i + 1}" for i in range(n)) + "".join(f",tau_{i + 1}" for i in range(n)),
    }


def params_sha256(p_value) -> str:
    """SHA-256 of the numbers of the design's param_layout (barrier, gains K1, K2, NN rates, width, pinv delta) as
    float64: what tells two builds of one law apart in ``sblf cache info``. Not recorded for a
    parametric library, whose p is a runtime input (its C does not depend on the scenario's p)."""
    return hashlib.sha256(np.ascontiguousarray(p_value, dtype="<f8").tobytes()).hexdigest()


def _prototype(name: str) -> str:
    """The C prototype of a hand-written function, from ROLLOUT_H (one line)."""
    m = re.search(r"int " + name + r"\(.*?\);", ROLLOUT_H.template, re.S)
    return " ".join(m.group(0).split()) if m else name


def _step_doc(name: str, method: str) -> str:
    if name.endswith("_step_k1"):
        return f"one {method} step given k1 = f(t, x) (used by the rollout)"
    return f"one {method} step -> (x_next, |z1|/Nb, tau at (t + dt, x_next)), as simulate.step_function"
