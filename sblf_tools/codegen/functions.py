"""The CasADi Functions generated into the library, and the Python-side Functions each must equal."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..design.closed_loop import ClosedLoop, saturate
from ..sim.simulate import is_symmetric, step_function
from ..util.errors import UsageError

__all__ = ["library_functions", "reference_functions", "NNKernel", "nn_kernel_functions"]

log = logging.getLogger(__name__)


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


def ratio_expr(loop: ClosedLoop) -> ca.SX:
    """The monitored ratio as an expression in the loop's symbols: |z1|/Nb for the symmetric constraint, else
    the loop's own ``z1_ratio`` (z1_i/k_upper_i(t) or -z1_i/k_lower_i(t))."""
    d = loop.design
    if is_symmetric(loop):
        return ca.fabs(d.z1) / d.Nb_expr
    return loop.z1_ratio(d.t, loop.x, *([d.p] if loop.is_parametric else []))


def _p_entry(loop: ClosedLoop, name: str):
    """Parameter ``name`` of the design's layout (``Design.param_layout``): a slice of the symbol p (parametric
    loop) or its number, as SX."""
    k = 0
    for entry, (r, c) in loop.design.param_layout:
        if entry == name:
            if loop.is_parametric:
                return loop.design.p[k : k + r * c]
            return ca.SX(ca.DM(np.asarray(loop.p_value[k : k + r * c], dtype=float)))
        k += r * c
    raise KeyError(f"{name} is not a runtime parameter of this design; its layout: {[e for e, _ in loop.design.param_layout]}")


@dataclass(frozen=True)
class NNKernel:
    """The NN closed loop split at the network, so that the node-wise work is a loop in C, not unrolled code.

    ``pre(t, eta, v[, p]) -> (Z, z2, w2, gamma, sigma)``: the network's input Z (12), z2, width^2 and the
    rates of (21); the nodes S_k = exp(-|Z - mu_k|^2 / w2) (5), the outputs W_j^T S_j and the updates
    W_j_dot = -gamma_j (S_j z2_j + sigma_j W_j) (21) are then node loops (the MX ``monitor`` here, the
    hand-written kernel of rollout.c.in in the rollout); ``post(t, eta, v, nn[, p]) -> (eta_v_dot, ratio,
    tau)`` finishes the law (20) and the vessel (1) given nn = W^T S. Every operation is the one of the SX graph
    of the closed loop, in its order (sums left to right), so that the results are bitwise equal to it
    (checked at generation, see nn_kernel_functions, and by the tests).
    """

    pre: ca.Function
    post: ca.Function
    dot: ca.Function
    monitor: ca.Function
    centres: np.ndarray  # l x 12
    nodes: tuple[int, ...]


def _nn_monitor_mx(loop: ClosedLoop, pre: ca.Function, post: ca.Function, dot: ca.Function) -> ca.Function:
    """``sblf_closed_loop_monitor`` as MX over pre/post: the node-wise work as vector operations (C loops)."""
    d = loop.design
    rbf = d.rbf
    n, n_w = loop.n_states, loop.n_weights
    pm, p_names = _p_inputs(loop, mx=True)
    t, x = ca.MX.sym("t"), ca.MX.sym("x", n)
    na = loop.n_axes
    eta, v, W = x[0:na], x[na : 2 * na], x[2 * na : 2 * na + n_w]
    Z, z2, w2, gamma, sigma = pre(t, eta, v, *pm)
    sq = None
    for j in range(rbf.n_inputs):  # rbf.gaussian_basis: sum2((Z^T - mu)^2), summed left to right
        dj = Z[j] - ca.DM(np.ascontiguousarray(rbf.centres[:, j]))
        sq = dj * dj if sq is None else sq + dj * dj
    S = ca.exp(-sq / w2)
    nn = dot(W, S)  # an SX Function: ca.dot's order, from the first product (an MX dot starts from 0)
    blocks, starts = [], np.cumsum((0,) + tuple(rbf.nodes))
    for j, nj in enumerate(rbf.nodes):
        Wj = W[int(starts[j]) : int(starts[j + 1])]
        blocks.append((-gamma[j]) * (S[:nj] * z2[j] + sigma[j] * Wj))
    eta_v_dot, ratio, tau = post(t, eta, v, nn, *pm)
    return ca.Function("sblf_closed_loop_monitor", [t, x, *pm], [ca.vertcat(eta_v_dot, *blocks), ratio, tau],
                       ["t", "x", *p_names], ["x_dot", "ratio", "tau"])


def nn_kernel_functions(loop: ClosedLoop, check_points: int = 3) -> NNKernel | None:
    """The split NN closed loop (NNKernel) of a nominal adaptive-NN loop, or None where it does not apply
    (ideal laws, a frozen network, a robustness study's loop) or does not reproduce the SX graph bitwise at
    ``check_points`` random states (then the unrolled SX monitor is generated, with a warning in the log).
    """
    d = loop.design
    if loop.kind != "nominal" or not d.is_nn or "tau_of_nn" not in d.extras or d.rbf is None:
        return None
    if ca.SX(d.W_dot).is_zero():  # nn.adapt = false
        return None
    if len(d.rbf.nodes) != loop.n_axes:  # the kernel pairs W_hat_j with z2_j, eq. (21)
        return None
    try:
        kernel = _split_functions(loop)
    except (RuntimeError, AttributeError, KeyError, NotImplementedError, UsageError) as exc:  # e.g. a ratio depending on W
        log.warning("no split NN monitor for this loop (%s); generating the unrolled one", exc)
        return None
    n, q = loop.n_axes, kernel.centres.shape[1]
    sizes = [int(kernel.pre.numel_out(i)) for i in range(kernel.pre.n_out())]
    if sizes != [q, n, 1, n, n]:  # the C kernel's arrays: Z[q], z2[n], w2, gamma[n], sigma[n]
        log.warning("the split NN pre function has outputs of sizes %s; generating the unrolled monitor", sizes)
        return None
    return kernel if _bitwise_equal(loop, kernel.monitor, check_points) else None


def _split_functions(loop: ClosedLoop) -> NNKernel:
    """pre, post, dot and the MX monitor of the split NN loop (NNKernel)."""
    d = loop.design
    p_sx, p_names = _p_inputs(loop, mx=False)
    width = _p_entry(loop, "width")
    w2 = width**2  # the operation of rbf.gaussian_basis (sq(width))
    pre = ca.Function(
        "sblf_nn_pre", [d.t, d.eta, d.v, *p_sx],
        [ca.densify(e) for e in (d.Z, d.z2, w2, _p_entry(loop, "gamma"), _p_entry(loop, "sigma"))],
        ["t", "eta", "v", *p_names], ["Z", "z2", "w2", "gamma", "sigma"], {"cse": True},
    )
    vessel, nn_sym = d.vessel, d.extras["nn_sym"]
    tau_nn = d.extras["tau_of_nn"]
    tau_applied = tau_nn if d.tau_max is None else saturate(tau_nn, d.tau_max)
    eta_v_dot = ca.vertcat(vessel.eta_dot(), vessel.v_dot(tau_applied))  # closed_loop.build_closed_loop
    post = ca.Function(
        "sblf_nn_post", [d.t, d.eta, d.v, nn_sym, *p_sx],
        [ca.densify(e) for e in (eta_v_dot, ratio_expr(loop), tau_nn)],
        ["t", "eta", "v", "nn", *p_names], ["eta_v_dot", "ratio", "tau"], {"cse": True},
    )
    W, S = ca.SX.sym("W", loop.n_weights), ca.SX.sym("S", d.rbf.n_nodes)
    starts = np.cumsum((0,) + tuple(d.rbf.nodes))
    dot = ca.Function(
        "sblf_nn_dot", [W, S],
        [ca.vertcat(*[ca.dot(W[int(starts[j]) : int(starts[j + 1])], S[:nj]) for j, nj in enumerate(d.rbf.nodes)])],
        ["W", "S"], ["nn"],
    )
    monitor = _nn_monitor_mx(loop, pre, post, dot)
    return NNKernel(pre, post, dot, monitor, np.asarray(d.rbf.centres, dtype=float), tuple(d.rbf.nodes))


def _bitwise_equal(loop: ClosedLoop, monitor: ca.Function, check_points: int) -> bool:
    """The split must compute what the closed loop's SX graph computes, bitwise (a changed law would break it)."""
    d = loop.design
    n = loop.n_axes
    rng = np.random.default_rng(0)
    pm = [loop.p_value] if loop.is_parametric else []
    eta_d = ca.Function("eta_d", [d.t], [d.reference.eta_d])
    for _ in range(check_points):
        t = float(rng.uniform(0.0, 10.0))
        eta = np.asarray(eta_d(t), dtype=float).ravel()
        x = np.concatenate([eta + rng.normal(0.0, 0.05, n), rng.normal(0.0, 0.5, n),
                            rng.normal(0.0, 0.5, loop.n_weights)])
        a = monitor(t, x, *pm)
        b = (loop.rhs(t, x, *pm), *loop.monitor(t, x, *pm))
        if not all(np.array_equal(np.asarray(u), np.asarray(w)) for u, w in zip(a, b)):
            log.warning("the split NN monitor differs from the closed loop's graph; generating the unrolled one")
            return False
    return True


def _increment(rhs, t, x, k1, h, method: str):
    """x_next of one step given k1 = rhs(t, x): the operations of simulate.step_function, in its
    order (so that the results are bitwise equal; tested)."""
    if method == "rk4":
        k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2)
        k4 = rhs(t + h, x + h * k3)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x + h * k1


def library_functions(loop: ClosedLoop, method: str = "rk4", kernel="auto") -> dict[str, ca.Function]:
    """Every Function generated into the library, in generation order, under its C name.

    ``sblf_closed_loop_monitor(t, x) -> (x_dot, ratio = |z1|/Nb, tau)``: the closed-loop vector
    field (closed_loop.py) and the monitors, one SX graph with CSE. Built on it (MX, calling it):
    ``sblf_closed_loop_rhs(t, x) -> x_dot``, ``sblf_tau(t, eta, v, W)`` (eq. (20) / (18)),
    ``sblf_w_dot(t, eta, v, W)`` (eq. (21)), ``sblf_<method>_step(t, x, dt) -> (x_next, ratio,
    tau)`` (the step of simulate.step_function, same operations) and ``sblf_<method>_step_k1(t, x,
    k1, dt) -> x_next`` (the same step given k1 = f(t, x), for the rollout). Small SX Functions as
    ClosedLoop.named_functions builds them: ``sblf_alpha1`` (eq. (12)), ``sblf_alpha1_dot``,
    ``sblf_vessel_rhs`` (eq. (1)), ``sblf_z1_ratio``. A parametric loop takes p as last input.

    With a ``kernel`` (default "auto": :func:`nn_kernel_functions`, an NNKernel for a nominal NN loop) the monitor is its MX form (the node-wise
    work as loops over the nodes, the rest in two small CSE'd SX Functions), bitwise equal to the SX graph.
    """
    if method not in ("rk4", "euler"):
        raise ValueError(f"method {method!r}; valid: rk4, euler")
    d = loop.design
    n = loop.n_states
    n_w = int(d.W.shape[0])
    p_sx, p_names = _p_inputs(loop, mx=False)
    if isinstance(kernel, str):
        kernel = nn_kernel_functions(loop)
    if kernel is not None:
        monitor = kernel.monitor
    else:
        monitor = ca.Function(
            "sblf_closed_loop_monitor",
            [d.t, loop.x, *p_sx],
            [ca.densify(e) for e in (loop.x_dot, ratio_expr(loop), d.tau)],
            ["t", "x", *p_names],
            ["x_dot", "ratio", "tau"],
            {"cse": True},
        )
    pm, _ = _p_inputs(loop, mx=True)
    t, h = ca.MX.sym("t"), ca.MX.sym("dt")
    x, k1_in = ca.MX.sym("x", n), ca.MX.sym("k1", n)
    na = loop.n_axes
    eta, v, W = ca.MX.sym("eta", na), ca.MX.sym("v", na), ca.MX.sym("W", n_w)

    def f(tt, xx):
        return monitor(tt, xx, *pm)

    def rhs(tt, xx):
        return f(tt, xx)[0]

    def increment(k1):
        return _increment(rhs, t, x, k1, h, method)

    x_next = increment(rhs(t, x))
    _, ratio, tau = f(t + h, x_next)
    x_full = ca.vertcat(eta, v, W)
    if loop.kind != "nominal":  # a robustness study's loop: the rollout's Functions (and the jump), no more
        fns = {
            "sblf_closed_loop_monitor": monitor,
            "sblf_closed_loop_rhs": ca.Function(
                "sblf_closed_loop_rhs", [t, x, *pm], [f(t, x)[0]], ["t", "x", *p_names], ["x_dot"]
            ),
            "sblf_z1_ratio": _dense_sx(loop.z1_ratio),
            f"sblf_{method}_step": ca.Function(
                f"sblf_{method}_step", [t, x, h, *pm], [x_next, ratio, tau], ["t", "x", "dt", *p_names],
                ["x_next", "ratio", "tau"],
            ),
            f"sblf_{method}_step_k1": ca.Function(
                f"sblf_{method}_step_k1", [t, x, k1_in, h, *pm], [increment(k1_in)],
                ["t", "x", "k1", "dt", *p_names], ["x_next"],
            ),
        }
        if loop.jump_function is not None:
            fns["sblf_jump"] = _dense_sx(loop.jump_function)
        return fns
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
            "sblf_w_dot", [t, eta, v, W, *pm], [f(t, x_full)[0][2 * na:]], ["t", "eta", "v", "W", *p_names], ["W_dot"]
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
    named = loop.named_functions() if loop.kind == "nominal" else {}
    pm, p_names = _p_inputs(loop, mx=True)
    n = loop.n_states
    t, h = ca.MX.sym("t"), ca.MX.sym("dt")
    x, k1 = ca.MX.sym("x", n), ca.MX.sym("k1", n)

    def rhs(tt, xx):
        return loop.rhs(tt, xx, *pm)

    refs = {name: named[name] for name in library_functions(loop, method) if name in named}
    if loop.kind != "nominal":
        refs = {"sblf_closed_loop_rhs": loop.rhs, "sblf_z1_ratio": loop.z1_ratio}
        if loop.jump_function is not None:
            refs["sblf_jump"] = loop.jump_function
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
