"""A 2-link planar manipulator in a vertical plane with joint-tracking constraints |q_i - q_d,i| < k_b,i.

Plant: M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau (sblf_tools.model.manipulator, the CICESE direct-drive arm of
Kelly, Santibanez, Loria, "Control of Robot Manipulators in Joint Space", Springer 2005; see that module for
the parameter values and how far they were confirmed). In the toolkit's form: eta = q, v = qd, J = I,
n = C qd + g + f. M depends on q, so the derivation adds -1/2 M_dot z2 to the law (V2 = V1 + z2^T M(q) z2 / 2).

Barrier: tan-type, V_i = k_b,i^2/pi tan(pi z1_i^2 / (2 k_b,i^2)), k_b = 0.1 rad on both joints.
Variants: "model-based" (the law (18) generalised: tau = n + M alpha1_dot - M_dot z2 / 2 - K2 z2 - Lambda^-1 z1),
"adaptive" (an RBF network per joint learns n + M alpha1_dot - M_dot z2 / 2 online, update law (21)), and
"frozen-network" (the same law with W_hat = 0: what the learning contributes). Here it matters: without it the
40 N m of gravity are left to K2 z2, q1 reaches 0.9955 of its bound and the tail rms error is ~10x larger.
"""

import casadi as ca
import numpy as np

from sblf_tools.design.declaration import Declaration, Law, Network, Simulation, make_plant, make_reference
from sblf_tools.model.constraint import symmetric
from sblf_tools.model.manipulator import KELLY_2005, two_link_terms

# "frozen-network": the adaptive law with the update law (21) switched off (W_hat = 0 throughout), the baseline
# that tells what the learning itself contributes (a variant that does as well without learning is not evidence
# for the network)
VARIANTS = ("model-based", "adaptive", "frozen-network")


def declare(variant: str = "model-based"):
    q, qd, t = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("t")
    arm = two_link_terms(q, qd, KELLY_2005)
    plant = make_plant(eta=q, v=qd, t=t, J=ca.SX.eye(2), J_inv=ca.SX.eye(2), M=arm.M, n=arm.n,
                       name="two-link/kelly2005", axis_names=("q1", "q2"))
    # joint references (rad): a swing about q1 = pi/4 and an elbow motion, smooth, within the arm's range
    # dyadic amplitudes and frequencies: their products are exact in double precision, so CasADi's constant folding
    # keeps the identities exact and the exact test of `sblf verify` can certify them (verify/constants.py)
    reference = make_reference(t, ca.vertcat(np.pi / 4 + 0.5 * ca.sin(0.75 * t), 0.625 * ca.sin(1.25 * t + 0.5)),
                               name="joint sinusoids")
    network = None
    if variant in ("adaptive", "frozen-network"):
        # inputs Z = [q; qd; alpha1; alpha1_dot] (8); centres spread over the range the loop visits
        network = Network(nodes=(64, 64), width=4.0, gamma=(40.0, 40.0), sigma=(0.01, 0.01), centres="random-box",
                          centre_box=(1.5, 1.0, 1.5, 1.5, 1.5, 1.5, 3.0, 3.0), seed=3, adapt=variant == "adaptive")
    law = Law(kind="adaptive-rbf" if network else "model-based", K1=(4.0, 4.0), K2=(60.0, 60.0), network=network)
    q0 = (np.pi / 4 + 0.05, 0.625 * np.sin(0.5) - 0.05)
    return Declaration(
        name="two-link-manipulator", plant=plant, reference=reference, constraint=symmetric((0.1, 0.1)),
        barrier="tan", law=law, sim=Simulation(t_final=10.0, dt=0.0005, eta0=q0, v0=(0.0, 0.0), store_every=4),
        variant=variant, description="2-link planar arm (Kelly et al. 2005), tan-type BLF on the joint errors",
        source="plant: Kelly, Santibanez, Loria, Control of Robot Manipulators in Joint Space, Springer 2005",
    )
