"""The smallest worked example: x1_dot = x2, x2_dot = f(x) + u, output constraint |x1 - y_d(t)| < k_b.

In the plant form of the toolkit (eta_dot = J v, M v_dot + n(eta, v) = tau + d): eta = x1, v = x2, J = 1, M = 1,
n = -f(x), tau = u. f(x) = -x1 - 0.5 x2 + 0.3 sin(x1) is an illustrative damped pendulum-like drift (made up for
the example, no physical source). The barrier is the SBLF of eq. (8) with k_b = 0.2; the model-based law
(variant "model-based") or an RBF network that learns f (variant "adaptive").

    sblf simulate --design designs/scalar.py --out runs/scalar
    sblf verify --design designs/scalar.py --out runs/scalar-verify
"""

import casadi as ca

from sblf_tools.design.declaration import Declaration, Law, Network, Simulation, make_plant, make_reference
from sblf_tools.model.constraint import symmetric

VARIANTS = ("model-based", "adaptive")
# the set its report certifies (`sblf certify` [certify] keys): |z1(0)| <= 0.5 k_b, |z2(0)| <= 0.1, |d(t)| <= 0.1
CERTIFY = {"z1_frac": 0.5, "z2_max": 0.1, "d_max": 0.1}


def declare(variant: str = "model-based"):
    x1, x2, t = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t")
    f = -x1 - 0.5 * x2 + 0.3 * ca.sin(x1)
    plant = make_plant(eta=x1, v=x2, t=t, J=1, M=1, n=-f, name="scalar", axis_names=("x1",))
    reference = make_reference(t, 0.5 * ca.sin(t), name="0.5 sin t")
    network = None
    if variant == "adaptive":
        network = Network(nodes=(16,), width=1.0, gamma=(5.0,), sigma=(0.01,), centres="random-box",
                          centre_box=(0.8, 1.0, 1.5, 3.0), seed=1)
    law = Law(kind="adaptive-rbf" if network else "model-based", K1=2.0, K2=4.0, network=network)
    return Declaration(name="scalar", plant=plant, reference=reference, constraint=symmetric(0.2), barrier="sblf",
                       law=law, sim=Simulation(t_final=10.0, dt=0.001, eta0=(0.1,), v0=(0.0,), store_every=10),
                       variant=variant,
                       description="x1_dot = x2, x2_dot = f(x) + u with |x1 - 0.5 sin t| < 0.2")
