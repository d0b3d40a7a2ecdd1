"""Theorem 3.2's constraint claim: |z1(t)| < Nb for all t > 0 (hence |eta| < Nc1) from any z1(0) in the barrier.

Checked along simulated solutions of the package's closed loop (sblf_tools.run, CasADi backend, fixed step),
from the paper's initial condition (pinned) and from Sobol-sampled z1(0) in Omega_0 = {|z1_i| < Nb_i}
(plus a shell next to the barrier), v(0) as configured. The verdict is decided by the simulator: a run that
reaches |z1_i| >= Nb_i is a counterexample; the decisive run is repeated with dt/4 (and dt/10) to show the
crossing time converges, and the report gives V2 up to the crossing (see the notes it prints).

- thm3.2        the adaptive law (20)-(21), printed and corrected laws, the configured scenario (Sec. IV).
                The BLF argument needs eps_bar and omega_m to bound f - W*^T S on the whole set the solution
                visits, which no constant does a priori (Z contains alpha1_dot, and the NN with Gamma = 0.01
                learns far too slowly for a reference that asks for ~11 m/s in y).
- thm3.2-ideal  the model-based law (18): printed and corrected (for the corrected law V2 is non-increasing by
                the corrected (19), so the barrier holds).
"""

from __future__ import annotations

import numpy as np

from sblf_tools.reference import paper_reference_closed_form
from sblf_tools.verify import Domain, Pin, Shell, TrajectoryClaim, Var, near_bound


def claims(ctx):
    sc = ctx.scenario
    Nb = np.asarray(sc.Nb, dtype=float)
    eta_d0 = paper_reference_closed_form(np.array([0.0]))[0][:, 0]
    z1_paper = np.asarray(sc.eta0, dtype=float) - eta_d0
    z1v = Var.new("z1_0", 3, -Nb, Nb, gap=1e-3, unit="m, m, rad")
    dom = Domain([z1v], shells=[Shell("z1(0) near barrier", {"z1_0": near_bound((1e-3, 1e-1))})],
                 pins=[Pin("paper eta(0)", {"z1_0": z1_paper}, n=1)])

    def initial_state(pt):
        return eta_d0 + np.asarray(pt["z1_0"], dtype=float), np.asarray(sc.v0, dtype=float)

    stmt = (r"|z_1(0)| < N_{b_1} \Rightarrow |z_1(t)| < N_{b_1}\ \forall t > 0\ (\text{so } |\eta(t)| < N_{c_1})"
            r"\ \text{under (20)-(21)}")
    out = []
    for variant in ("printed", "corrected"):
        d = ctx.design("sblf-nn", variant)
        out.append(TrajectoryClaim(
            "thm3.2", stmt + ("" if variant == "printed" else r"\ \text{(corrected laws)}"), d,
            ctx.design_scenario(d), dom, initial_state, variant=variant, horizon=ctx.settings.horizon,
            refine=(4,), title="Theorem 3.2: the output constraints are never violated (adaptive NN law)",
            notes="corrected laws do not repair it: the missing piece is a bound on eps over the visited set, not "
                  "an algebra slip" if variant == "corrected" else "",
        ))
    for variant in ("printed", "corrected"):
        d = ctx.design("sblf-ideal", variant)
        out.append(TrajectoryClaim(
            "thm3.2-ideal",
            r"|z_1(0)| < N_{b_1} \Rightarrow |z_1(t)| < N_{b_1}\ \forall t > 0\ \text{under (18)}"
            + ("" if variant == "printed" else r"\ \text{(corrected)}"),
            d, ctx.design_scenario(d), dom, initial_state, variant=variant, horizon=max(10.0, ctx.settings.horizon),
            refine=(4,), title="the constraint claim for the model-based law (18)",
        ))
    return out
