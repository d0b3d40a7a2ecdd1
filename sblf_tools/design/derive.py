"""The generic BLF backstepping derivation (eqs. (10)-(21) generalised) of a declared design; the paper's
design (:mod:`sblf_tools.paper.design`) is one instance of it.

:func:`derive` turns a :class:`~sblf_tools.declaration.Declaration` (plant eta_dot = J v, M v_dot + n = tau + d;
reference; output constraint; barrier; law) into a :class:`Design`: z1, alpha1 with the barrier's per-axis
factor (and the k_dot/k term of a time-varying bound), the exact alpha1_dot by AD, z2, V1, V2, the coupling
term, tau of the model-based law (18) or of the adaptive law (20) with update law (21).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..model.barrier import BARRIER_ALIASES, barrier_gap, barrier_terms
from ..model.constraint import Constraint
from ..model.plant import Plant
from ..model.rbf import RBFLayer, build_rbf, gaussian_basis
from ..model.reference import Reference
from ..util.validation import check_array, check_choice
from .declaration import gain_matrix

__all__ = [
    "Design",
    "derive",
    "alpha1_dot_expr",
    "pinv_row",
    "pinv_exact",
    "param_symbols",
    "param_layout",
    "declaration_param_values",
]


def pinv_exact(z2: ca.SX) -> ca.SX:
    """(z2^T)^dagger of eq. (20): the Moore-Penrose inverse of the row z2^T, z2 / |z2|^2, 0 at z2 = 0.

    CasADi's if_else discards the unselected branch's NaN (if_else_zero), so z2 = 0 gives exactly 0.
    """
    n2 = ca.dot(z2, z2)
    return ca.if_else(n2 > 0, z2 / n2, ca.DM.zeros(z2.shape[0], 1))


def pinv_row(z2: ca.SX, mode: str, delta: float) -> ca.SX:
    """(z2^T)^dagger, exact (discontinuous at 0) or regularised z2 / (|z2|^2 + delta)."""
    check_choice(mode, "pinv mode", ("exact", "regularised"))
    if mode == "exact":
        return pinv_exact(z2)
    if not isinstance(delta, (ca.SX, ca.MX)):  # a runtime parameter is checked as Scenario.pinv_delta
        check_array(delta, "delta", (), lo=0.0, what="a finite number > 0 [(m/s)^2] for mode 'regularised'")
    return z2 / (ca.dot(z2, z2) + delta)


def alpha1_dot_expr(alpha1, eta, v, t, J) -> ca.SX:
    """Exact alpha1_dot = d(alpha1)/d(eta) J(eta) v + d(alpha1)/dt (eta_d, eta_d_dot are functions of t).

    Chain rule through eta_dot = J(eta) v (eq. (1)) and the reference derivatives: a function of the
    measured eta, v and of t only, never of v_dot.
    """
    return ca.jacobian(alpha1, eta) @ (J @ v) + ca.jacobian(alpha1, t)


@dataclass(frozen=True)
class Design:
    """All expressions of one declared design, built once, in the symbols t, eta, v, W.

    ``W`` stacks the weight vectors W_hat_1 ... W_hat_n (0x1 for the model-based laws). ``vessel`` is the
    plant (:class:`~sblf_tools.plant.Plant`; the name is the paper's).
    """

    law: str
    variant: str
    vessel: Plant
    reference: Reference
    rbf: RBFLayer | None
    interpretation: object  # the reading decisions of a printed design (paper.design.Interpretation), or None
    Nb: np.ndarray | None  # the constant symmetric bound (None for other constraints)
    K1: np.ndarray
    K2: np.ndarray
    t: ca.SX
    eta: ca.SX
    v: ca.SX
    W: ca.SX
    z1: ca.SX
    alpha1: ca.SX
    alpha1_dot: ca.SX
    z2: ca.SX
    V1: ca.SX
    V2: ca.SX  # V1 + 1/2 z2^T M z2 (eq. (14)); the W_tilde term of (23) needs the unknown W*
    f_model: ca.SX  # n - d + M alpha1_dot (- 1/2 M_dot z2 for M(eta)): what the NN must learn, eq. (22)
    Z: ca.SX  # NN input [eta; v; alpha1; alpha1_dot]
    S: ca.SX  # all l Gaussian nodes S(Z), eq. (5)
    nn_out: ca.SX  # W_hat^T S(Z) (zeros for the ideal laws)
    pinv: ca.SX  # (z2^T)^dagger as configured
    tau: ca.SX
    W_dot: ca.SX  # eq. (21), stacked like W
    p: ca.SX  # runtime parameters (param_layout); 0x1 once substituted
    p_value: np.ndarray  # the scenario's numbers for p
    Nb_expr: ca.SX  # Nb as it enters the expressions (from p, or numbers); k_upper for other constraints
    extras: dict = field(default_factory=dict)
    tau_max: np.ndarray | None = None  # actuator limit applied by the closed loop (None: no limit)
    constraint: Constraint | None = None
    barrier_kind: str = "log"
    law_kind: str = "adaptive-rbf"
    Lambda: ca.SX | None = None  # per-axis barrier factor: dV1/dz1_i = z1_i / Lambda_i (None: quadratic)
    psi: ca.SX | None = None  # dV1/dt|_z1 = sum_i z1_i psi_i / Lambda_i (None: constant bounds)
    name: str = "zhao-he-ge-2014"
    param_layout: tuple = ()
    declaration: object = None

    @property
    def plant(self) -> Plant:
        return self.vessel

    @property
    def n_axes(self) -> int:
        return int(self.eta.shape[0])

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(self.vessel.axis_names)

    @property
    def constraint_kind(self) -> str:
        """"symmetric": constant |z1_i| < Nb_i; "asymmetric", "time-varying": see ``bounds_function``."""
        return self.constraint.kind

    @property
    def ratio(self) -> ca.SX:
        """Per-axis distance to the constraint in units of the bound (1 at the barrier), constraint.ratio."""
        return self.constraint.ratio(self.z1)

    @property
    def bounds_function(self) -> ca.Function:
        """(t[, p]) -> (k_lower, k_upper): z1_i in (-k_lower_i(t), k_upper_i(t))."""
        lo, up = self.constraint.bounds(self.t)
        ins, names = [self.t], ["t"]
        if self.is_parametric:
            ins, names = ins + [self.p], names + ["p"]
        return ca.Function("sblf_bounds", ins, [lo, up], names, ["k_lower", "k_upper"])

    @property
    def is_parametric(self) -> bool:
        return int(self.p.shape[0]) > 0

    def numeric(self, p_value: np.ndarray | None = None) -> "Design":
        """This design with p replaced by numbers (default: the scenario's) in every expression."""
        if not self.is_parametric:
            return self
        if p_value is not None:
            check_array(p_value, "p_value", (int(self.p.shape[0]),), exact=False,
                        what=f"{int(self.p.shape[0])} finite numbers in param_layout order")
        value = ca.DM(self.p_value if p_value is None else np.asarray(p_value, dtype=float))
        names = [n for n in _EXPR_FIELDS]
        exprs = [getattr(self, n) for n in names] + [self.Nb_expr, self.extras["coupling"]]
        subs = ca.substitute(exprs, [self.p], [value])
        fields = dict(zip(names, subs[: len(names)]))
        extras = {**self.extras, "coupling": subs[-1]}
        if "tau_of_nn" in extras:  # substituted on its own: the expressions above are not affected by it
            extras["tau_of_nn"] = ca.substitute(extras["tau_of_nn"], self.p, value)
        # Bounds, Lambda and psi on their own too (the same reason).
        c = self.constraint
        lo, up = (ca.DM(ca.evalf(e)) if not ca.depends_on(e, self.t) else e
                  for e in ca.substitute([ca.SX(c.k_lower), ca.SX(c.k_upper)], [self.p], [value]))
        Nb_num = ca.DM(ca.evalf(subs[len(names)])) if not ca.depends_on(subs[len(names)], self.t) else subs[len(names)]
        if c.kind == "symmetric":
            lo = up = Nb_num
        opt = {k: ca.substitute(getattr(self, k), self.p, value) for k in ("Lambda", "psi") if getattr(self, k) is not None}
        return replace(
            self,
            **fields,
            **opt,
            Nb_expr=Nb_num,
            extras=extras,
            constraint=replace(c, k_lower=lo, k_upper=up),
            p=ca.SX(0, 1),
            p_value=np.asarray(value, dtype=float).ravel(),
        )

    @property
    def is_nn(self) -> bool:
        return self.law_kind == "adaptive-rbf"

    @property
    def is_barrier(self) -> bool:
        return self.barrier_kind != "quadratic"

    def node_counts(self) -> dict[str, int]:
        """CasADi SX node counts of the key expressions (code size grows with them)."""
        return {
            "alpha1": int(ca.n_nodes(self.alpha1)),
            "alpha1_dot": int(ca.n_nodes(self.alpha1_dot)),
            "tau": int(ca.n_nodes(self.tau)),
            "W_dot": int(ca.n_nodes(self.W_dot)),
        }


_EXPR_FIELDS = ("z1", "alpha1", "alpha1_dot", "z2", "V1", "V2", "f_model", "Z", "S", "nn_out", "pinv", "tau", "W_dot")


def _nn_weights(rbf: RBFLayer) -> tuple[ca.SX, list[ca.SX]]:
    W = ca.SX.sym("W", rbf.n_weights)
    blocks, start = [], 0
    for n in rbf.nodes:
        blocks.append(W[start : start + n])
        start += n
    return W, blocks


def param_layout(n: int, constraint_kind: str) -> tuple[tuple[str, tuple[int, int]], ...]:
    """The runtime parameter layout for n axes (order fixed; matrices column-major as CasADi reshapes): the constant bounds (Nb, or k_a and k_b; none when time-varying), K1, K2,
    the NN rates, width and the pinv delta."""
    bounds = {"symmetric": (("Nb", (n, 1)),), "asymmetric": (("k_a", (n, 1)), ("k_b", (n, 1))),
              "time-varying": ()}[constraint_kind]
    return bounds + (("K1", (n, n)), ("K2", (n, n)), ("gamma", (n, 1)), ("sigma", (n, 1)), ("width", (1, 1)),
                     ("pinv_delta", (1, 1)))


def declaration_param_values(decl, layout) -> np.ndarray:
    """The numbers of ``decl`` in ``layout`` order (NN rates 0 and width 1 for a model-based law)."""
    n, law, c = decl.n_axes, decl.law, decl.constraint
    net = law.network
    parts = {
        "Nb": c.k_upper, "k_a": c.k_lower, "k_b": c.k_upper,
        "K1": gain_matrix(law.K1, n, "K1").flatten(order="F"),
        "K2": gain_matrix(law.K2, n, "K2").flatten(order="F"),
        "gamma": np.broadcast_to(np.asarray(net.gamma if net else 0.0, dtype=float), (n,)),
        "sigma": np.broadcast_to(np.asarray(net.sigma if net else 0.0, dtype=float), (n,)),
        "width": [net.width if net else 1.0],
        "pinv_delta": [law.pinv_delta],
    }
    return np.concatenate([np.asarray(parts[name], dtype=float).ravel() for name, _ in layout])


def param_symbols(layout) -> tuple[ca.SX, dict[str, ca.SX]]:
    size = sum(r * c for _, (r, c) in layout)
    p = ca.SX.sym("p", size)
    out, k = {}, 0
    for name, (r, c) in layout:
        out[name] = ca.reshape(p[k : k + r * c], r, c)
        k += r * c
    return p, out


def _parametric_constraint(c: Constraint, prm: dict[str, ca.SX]) -> Constraint:
    """The constraint with its constant bounds as runtime parameters (time-varying bounds stay as declared)."""
    if c.kind == "symmetric":
        return replace(c, k_lower=prm["Nb"], k_upper=prm["Nb"])
    if c.kind == "asymmetric":
        return replace(c, k_lower=prm["k_a"], k_upper=prm["k_b"])
    return c


def _step1(plant: Plant, law, reference: Reference, cs: Constraint, barrier: str, prm: dict[str, ca.SX],
           J, J_inv) -> SimpleNamespace:
    """Step 1, eqs. (10)-(13) generalised: z1, V1 with Lambda and psi, the law's context, alpha1, alpha1_dot."""
    eta, v, t = plant.eta, plant.v, plant.t
    K1, K2 = prm["K1"], prm["K2"]
    z1 = eta - reference.eta_d  # Step 1: z1 := eta - eta_d
    V1, lam, psi = barrier_terms(barrier, z1, cs, t)
    k_lower, k_upper = cs.bounds(t)
    ctx = SimpleNamespace(J=J, J_inv=J_inv, z1=z1, eta_d_dot=reference.eta_d_dot, K1=K1, K2=K2, k_lower=k_lower,
                          k_upper=k_upper, Nb=k_upper, Lambda=lam, t=t, eta=eta, v=v)
    alpha1 = _alpha1(law, ctx, reference, K1, z1, lam, psi, J_inv)
    alpha1_dot = alpha1_dot_expr(alpha1, eta, v, t, J)
    return SimpleNamespace(z1=z1, V1=V1, lam=lam, psi=psi, ctx=ctx, alpha1=alpha1, alpha1_dot=alpha1_dot)


def _alpha1(law, ctx: SimpleNamespace, reference: Reference, K1, z1, lam, psi, J_inv) -> ca.SX:
    """alpha1 = J^-1 (-Lambda K1 z1 - psi + eta_d_dot), the corrected eq. (12), or the law's own alpha1."""
    if law.alpha1 is not None:
        return ca.SX(law.alpha1(ctx))
    if lam is None:
        return J_inv @ (-K1 @ z1 + reference.eta_d_dot)
    inner = -lam * (K1 @ z1) + reference.eta_d_dot
    return J_inv @ (inner - psi if psi is not None else inner)


def _step2(plant: Plant, law, cs: Constraint, barrier: str, prm: dict[str, ca.SX], J, M,
           s1: SimpleNamespace) -> SimpleNamespace:
    """Step 2 (eqs. (14)-(18)): z2, V2 (eq. (14)), f_model (eq. (22)), the coupling, (z2^T)^dagger of (20), Z."""
    eta, v = plant.eta, plant.v
    z2 = v - s1.alpha1  # z2 := v - alpha1
    V2 = s1.V1 + 0.5 * ca.dot(z2, M @ z2)
    f_model = plant.forces() + M @ s1.alpha1_dot
    if not plant.M_is_constant:  # z2^T (1/2 M_dot) z2 of V2_dot, cancelled in the law
        f_model = f_model - 0.5 * (plant.M_dot() @ z2)
    coupling = _coupling(law, s1.ctx, J, s1.z1, s1.lam, barrier, cs, plant.t)
    pinv = pinv_row(z2, law.pinv_mode, prm["pinv_delta"])
    Z = ca.vertcat(eta, v, s1.alpha1, s1.alpha1_dot)
    return SimpleNamespace(z2=z2, V2=V2, f_model=f_model, coupling=coupling, pinv=pinv, Z=Z)


def _coupling(law, ctx: SimpleNamespace, J, z1, lam, barrier: str, cs: Constraint, t) -> ca.SX:
    """The coupling term J^T Lambda^-1 z1 cancelled by the law (J^T z1 without a barrier), or the law's own."""
    if law.coupling is not None:
        return ca.SX(law.coupling(ctx))
    if lam is None:
        return J.T @ z1
    # Lambda built afresh: the same operations as the alpha1 of Step 1, a separate subexpression (the paper's
    # generated code has always computed it twice; CSE is the C compiler's job).
    return J.T @ (z1 / barrier_terms(barrier, z1, cs, t)[1])


def _model_based_law(n: int, prm: dict[str, ca.SX], s2: SimpleNamespace) -> SimpleNamespace:
    """The model-based law, eq. (18): tau = C v + D v + g - d + M alpha1_dot - K2 z2 - (coupling)."""
    return SimpleNamespace(rbf=None, W=ca.SX(0, 1), S=ca.SX(0, 1), nn_out=ca.SX.zeros(n, 1),
                           tau=s2.f_model - prm["K2"] @ s2.z2 - s2.coupling, W_dot=ca.SX(0, 1), extras={})


def _rbf_network(net, n: int, Z: ca.SX, width) -> tuple[RBFLayer, ca.SX, list[ca.SX], ca.SX, list[ca.SX], ca.SX]:
    """The RBF network of eq. (5): layer, weights W (and per-output blocks), S(Z), per-output S_j, W_hat^T S(Z)."""
    nodes = tuple(net.nodes) if isinstance(net.nodes, (tuple, list)) else (int(net.nodes),) * n
    box = net.centre_box
    rbf = build_rbf(nodes, net.width, net.centres, net.seed, n_inputs=Z.shape[0],
                    box=None if box is None else np.broadcast_to(np.asarray(box, dtype=float), (int(Z.shape[0]),)))
    W, blocks = _nn_weights(rbf)
    S = gaussian_basis(rbf, Z, width=width)
    S_j = [S[:k] for k in rbf.nodes]
    nn_out = ca.vertcat(*[ca.dot(blocks[j], S_j[j]) for j in range(n)])
    return rbf, W, blocks, S, S_j, nn_out


def _adaptive_tau(nn, law, prm: dict[str, ca.SX], cs: Constraint, s1: SimpleNamespace,
                  s2: SimpleNamespace) -> ca.SX:
    """tau of eq. (20) given the network's output ``nn`` (n x 1)."""
    K1, K2, z1 = prm["K1"], prm["K2"], s1.z1
    tau = -K2 @ s2.z2 - s2.coupling + nn
    if law.eq20_term:
        # eq. (20): - sum_i Nb_i^2 (z2^T)^dagger z1^T K1 z1 / (Nb_i^2 - z1_i^2)
        Nb = cs.k_upper
        z1Kz1 = ca.dot(z1, K1 @ z1)
        den = law.eq20_denominator(z1, Nb) if law.eq20_denominator is not None else barrier_gap(z1, Nb)
        tau = tau - s2.pinv * z1Kz1 * ca.sum1(Nb**2 / den)
    return tau


def _adaptive_law(n: int, law, prm: dict[str, ca.SX], cs: Constraint, s1: SimpleNamespace,
                  s2: SimpleNamespace) -> SimpleNamespace:
    """The adaptive law, eq. (20) with the RBF network in place of the model, and its update law, eq. (21)."""
    net = law.network
    rbf, W, blocks, S, S_j, nn_out = _rbf_network(net, n, s2.Z, prm["width"])
    tau = _adaptive_tau(nn_out, law, prm, cs, s1, s2)
    # The same law with the network's output as a symbol, built by the same operations: what the compiled
    # rollout evaluates after its own loop over the nodes (codegen/functions.py, nn_kernel_functions).
    nn_sym = ca.SX.sym("nn_out", n)
    extras = {"nn_sym": nn_sym, "tau_of_nn": _adaptive_tau(nn_sym, law, prm, cs, s1, s2)}
    # eq. (21): W_hat_i_dot = -Gamma_i (S_i(Z) z2_i + varsigma_i W_hat_i), Gamma_i = gamma_i I
    gamma, sigma = prm["gamma"], prm["sigma"]
    W_dot = ca.vertcat(*[-gamma[j] * (S_j[j] * s2.z2[j] + sigma[j] * blocks[j]) for j in range(n)])
    if not net.adapt:  # nn.adapt = false: the network is frozen at W0 (no-NN baseline)
        W_dot = ca.SX.zeros(W_dot.shape)
    return SimpleNamespace(rbf=rbf, W=W, S=S, nn_out=nn_out, tau=tau, W_dot=W_dot, extras=extras)


def _assemble_design(decl, cs: Constraint, barrier: str, layout, p: ca.SX, p_value, law_name, variant,
                     interpretation, s1: SimpleNamespace, s2: SimpleNamespace, nn: SimpleNamespace) -> Design:
    """The Design of the derived expressions (parametric: p still a symbol)."""
    plant, law, c = decl.plant, decl.law, decl.constraint
    n = plant.n_axes
    return Design(
        law=law_name or f"{decl.barrier}-{'nn' if law.kind == 'adaptive-rbf' else 'ideal'}",
        variant=variant if variant is not None else decl.variant,
        vessel=plant,
        reference=decl.reference,
        rbf=nn.rbf,
        interpretation=interpretation,
        Nb=np.asarray(c.k_upper, dtype=float).ravel() if c.kind == "symmetric" else None,
        K1=gain_matrix(law.K1, n, "K1"),
        K2=gain_matrix(law.K2, n, "K2"),
        t=plant.t,
        eta=plant.eta,
        v=plant.v,
        W=nn.W,
        z1=s1.z1,
        alpha1=s1.alpha1,
        alpha1_dot=s1.alpha1_dot,
        z2=s2.z2,
        V1=s1.V1,
        V2=s2.V2,
        f_model=s2.f_model,
        Z=s2.Z,
        S=nn.S,
        nn_out=nn.nn_out,
        pinv=s2.pinv,
        tau=nn.tau,
        W_dot=nn.W_dot,
        p=p,
        p_value=declaration_param_values(decl, layout) if p_value is None else np.asarray(p_value, dtype=float),
        Nb_expr=cs.k_upper,
        extras={"coupling": s2.coupling, **nn.extras},
        tau_max=None if decl.sim.tau_max is None else np.asarray(decl.sim.tau_max, dtype=float),
        constraint=cs,
        barrier_kind=barrier,
        law_kind=law.kind,
        Lambda=s1.lam,
        psi=s1.psi,
        name=decl.name,
        param_layout=tuple(layout),
        declaration=decl,
    )


def derive(decl, parametric: bool = False, law_name: str | None = None, variant: str | None = None,
           interpretation=None, layout=None, p_value=None) -> Design:
    """Every expression of the declared design ``decl`` (declaration.Declaration), one derivation path.

    Step 1 (eqs. (10)-(13) generalised): z1 = eta - eta_d; with the barrier's factor Lambda_i and time term
    psi_i (barrier.barrier_terms), alpha1 = J^-1 (-Lambda K1 z1 - psi + eta_d_dot) gives
    V1_dot = -z1^T K1 z1 + z1^T Lambda^-1 J z2 exactly (Lambda = diag(Nb_i^2 - z1_i^2): the corrected (12)).
    alpha1_dot by AD (chain rule through eta_dot = J v and t). Step 2 (eqs. (14)-(18)): V2 = V1 + 1/2 z2^T M z2,
    coupling J^T Lambda^-1 z1, tau = n - d + M alpha1_dot - 1/2 M_dot z2 - K2 z2 - coupling (model-based), or
    eq. (20) with the RBF network W_hat^T S(Z) in place of the model and the update law (21).
    """
    plant, law = decl.plant, decl.law
    n = plant.n_axes
    layout = layout or param_layout(n, decl.constraint.kind)
    p, prm = param_symbols(layout)
    cs = _parametric_constraint(decl.constraint, prm)
    barrier = BARRIER_ALIASES[decl.barrier]
    J, J_inv = plant.J, plant.J_inv
    M = ca.DM(plant.M) if plant.M_is_constant else plant.M_expr
    s1 = _step1(plant, law, decl.reference, cs, barrier, prm, J, J_inv)
    s2 = _step2(plant, law, cs, barrier, prm, J, M, s1)
    if law.kind == "model-based":
        nn = _model_based_law(n, prm, s2)
    else:
        nn = _adaptive_law(n, law, prm, cs, s1, s2)
    design = _assemble_design(decl, cs, barrier, layout, p, p_value, law_name, variant, interpretation, s1, s2, nn)
    return design if parametric else design.numeric()
