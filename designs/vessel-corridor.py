"""Cybership II in a narrowing corridor: time-varying asymmetric output constraints with a reference that
approaches the upper wall.

Plant: Cybership II, eq. (1) of Zhao, He, Ge 2014 with the coefficients of Skjetne, Fossen, Kokotovic,
Automatica 41(2), 2005 (sblf_tools.model.vessel). Corridor (made up for the example): the walls of the sway channel
are y_high(t) = 1 - 0.5 (1 - e^(-t/5)) and y_low(t) = -1 + 0.3 (1 - e^(-t/5)) m, so the channel narrows from
2 m to 1.2 m; the reference y_d(t) = 0.4 (1 - e^(-t/4)) m moves towards the upper wall, so the error bounds
k_b,y(t) = y_high - y_d shrink from 1 m to 0.1 m while k_a,y(t) = y_d - y_low grows to 1.1 m. Surge: x_d = 0.2 t
with |x - x_d| < 0.3 m; heading psi_d = 0 with |psi - psi_d| < 0.3 rad.

Barrier: the time-varying log-type BLF (switching, asymmetric); alpha1 includes the k_dot/k term.
Variants: "model-based" (law (18) generalised), "adaptive" (RBF network, update law (21)) and "frozen-network" (the
same law with W_hat = 0). Here learning does not pay: at these speeds the unknown forces are small against K2 z2,
and the frozen network tracks y and psi better than the learning one (only x improves); the report shows both.
"""

import casadi as ca

from sblf_tools.design.declaration import Declaration, Law, Network, Simulation, make_reference
from sblf_tools.model.constraint import time_varying
from sblf_tools.model.vessel import build_cybership, vessel_plant

# "frozen-network": the adaptive law with the update law (21) switched off (W_hat = 0 throughout), the baseline
# that tells what the learning itself contributes (a variant that does as well without learning is not evidence
# for the network)
VARIANTS = ("model-based", "adaptive", "frozen-network")


def corridor(t):
    """(y_low(t), y_high(t), y_d(t)) of the channel, m."""
    narrowing = 1 - ca.exp(-t / 5)
    return -1 + 0.3 * narrowing, 1 - 0.5 * narrowing, 0.4 * (1 - ca.exp(-t / 4))


def declare(variant: str = "model-based"):
    plant = vessel_plant(build_cybership("skjetne2005"))
    t = plant.t
    y_low, y_high, y_d = corridor(t)
    reference = make_reference(t, ca.vertcat(0.2 * t, y_d, 0), name="corridor approach")
    constraint = time_varying(t, k_b=ca.vertcat(0.3, y_high - y_d, 0.3), k_a=ca.vertcat(0.3, y_d - y_low, 0.3))
    network = None
    if variant in ("adaptive", "frozen-network"):
        network = Network(nodes=(64, 64, 64), width=2.0, gamma=(5.0, 5.0, 5.0), sigma=(0.01, 0.01, 0.01),
                          centres="random-box", centre_box=(3.0, 1.0, 0.3, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1, 1, 1),
                          seed=5, adapt=variant == "adaptive")
    law = Law(kind="adaptive-rbf" if network else "model-based", K1=(1.0, 1.0, 1.0), K2=(20.0, 20.0, 5.0),
              network=network)
    return Declaration(
        name="vessel-corridor", plant=plant, reference=reference, constraint=constraint, barrier="log", law=law,
        sim=Simulation(t_final=20.0, dt=0.001, eta0=(0.0, -0.2, 0.1), v0=(0.2, 0.0, 0.0), store_every=10),
        variant=variant, description="Cybership II in a narrowing corridor, time-varying asymmetric log-type BLF",
        source="plant: Skjetne, Fossen, Kokotovic, Automatica 41(2) 2005; corridor: this example",
    )
