"""The CasADi Functions generated into the library, and the Python-side Functions each must equal."""

from __future__ import annotations

import casadi as ca

from ..closed_loop import ClosedLoop
from ..simulate import step_function

__all__ = ["library_functions", "reference_functions"]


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
