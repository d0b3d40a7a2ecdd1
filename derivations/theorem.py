"""Theorem 3.2: the output constraints are never violated, and asymptotic tracking is achieved.

Constraint claim, |z1(t)| < Nb for all t > 0 (hence |eta| < Nc1) from any z1(0) in the barrier: checked along
solutions of the package's closed loop from the paper's initial condition (pinned) and from Sobol-sampled z1(0)
in Omega_0 = {|z1_i| < Nb_i} (plus a shell next to the barrier), v(0) as configured. Each run gets a verdict
class (sblf_tools.verdict): a fixed-step run that stops at a barrier is re-examined by the error-controlled
reference integrator, and only a crossing that the reference solution reproduces refutes the claim; a run whose
integration breaks down (``unresolved``) decides nothing, and the claim is then ``undecided``.

- thm3.2           the adaptive law (20)-(21), printed, minimal and corrected laws, the configured scenario.
                   What the reference integrator shows for the paper's numbers: the psi error grazes the
                   barrier (gap ~1e-8 at t ~ 0.875 s, torque ~1e8 N m) and the y error then drives the
                   integration into a breakdown (gap ~1e-11, torque ~1e11 N, t ~ 1.53 s): in double
                   precision no one can say whether the exact solution crosses; no physical actuator
                   delivers that torque (see the report's actuator study).
- thm3.2-ideal     the model-based law (18), printed and corrected.
- thm3.2-tracking  the tracking statement, eta(t) -> eta_d(t), decided by the reference integrator over
                   ``TRACKING_HORIZON`` s: windowed rms of z1 (per 10 s). The measure is the last window's
                   max_i rms z1_i / Nb_i; a run whose windows decay below 1e-6 of the barrier is consistent
                   with asymptotic tracking, one that settles on a plateau is an ultimate bound, not
                   asymptotic tracking (the claim fails with the bound as its number).
"""

from __future__ import annotations

import numpy as np

from sblf_tools.reference import paper_reference_closed_form
from sblf_tools.verify import Domain, Pin, Shell, TrajectoryClaim, Var, barrier_measure, near_bound

TRACKING_HORIZON = 60.0  # s: six windows of 10 s, long against the slowest reference period (4 pi s)
TRACKING_TOL = 1e-6  # last-window rms / Nb below which the decay counts as asymptotic tracking


def tracking_measure(result, prep) -> dict:
    """lhs = max_i rms_{last window} z1_i / Nb_i; rhs = TRACKING_TOL (claim: lhs < rhs, strict).

    A run that does not reach the horizon (crossed, unresolved, diverged) carries its class: the
    tracking statement presupposes a solution that exists for all t.
    """
    base = barrier_measure(result, prep)
    windows = result.metrics.get("rms_z1_windows", {})
    rms = np.asarray(windows.get("rms") or [[np.inf] * 3], dtype=float)
    Nb = np.asarray(prep.loop.design.Nb, dtype=float)
    rel = rms / Nb
    last = float(rel[-1].max())
    info = dict(base["info"])
    info.update({
        "window_s": windows.get("window_s"),
        "rms_over_Nb_per_window": [[float(v) for v in row] for row in rel],
        "ultimate_bound_rms_over_Nb": last,
        "decay_first_to_last": float(rel[-1].max() / max(rel[0].max(), 1e-300)),
        "reached_t": float(result.arrays["t"][-1]),
    })
    cls = base["class"]
    if cls == "kept":
        cls = "kept" if last < TRACKING_TOL else "crossed"  # "crossed" here: the tracking claim is violated
        info["tracking"] = "asymptotic (numerically)" if last < TRACKING_TOL else (
            f"ultimate bound, not asymptotic: last-window rms z1 / Nb = {last:.3g} (decay first -> last window "
            f"{info['decay_first_to_last']:.3g})")
    return {"lhs": last, "rhs": TRACKING_TOL, "info": info, "class": cls}


def claims(ctx):
    sc = ctx.scenario
    Nb = np.asarray(sc.Nb, dtype=float)
    eta_d0 = paper_reference_closed_form(np.array([0.0]))[0][:, 0]
    z1_paper = np.asarray(sc.eta0, dtype=float) - eta_d0
    z1v = Var.new("z1_0", 3, -Nb, Nb, gap=1e-3, unit="m, m, rad")
    dom = Domain([z1v], shells=[Shell("z1(0) near barrier", {"z1_0": near_bound((1e-3, 1e-1))})],
                 pins=[Pin("paper eta(0)", {"z1_0": z1_paper}, n=1)])
    paper_only = Domain([z1v], pins=[Pin("paper eta(0)", {"z1_0": z1_paper}, n=1)])

    def initial_state(pt):
        return eta_d0 + np.asarray(pt["z1_0"], dtype=float), np.asarray(sc.v0, dtype=float)

    stmt = (r"|z_1(0)| < N_{b_1} \Rightarrow |z_1(t)| < N_{b_1}\ \forall t > 0\ (\text{so } |\eta(t)| < N_{c_1})"
            r"\ \text{under (20)-(21)}")
    out = []
    for variant in ("printed", "minimal", "corrected"):
        d = ctx.design("sblf-nn", variant)
        out.append(TrajectoryClaim(
            "thm3.2", stmt + ("" if variant == "printed" else rf"\ \text{{({variant} laws)}}"), d,
            ctx.design_scenario(d), dom, initial_state, variant=variant, horizon=ctx.settings.horizon,
            refine=(), title="Theorem 3.2: the output constraints are never violated (adaptive NN law)",
            notes="the BLF argument needs eps_bar and omega_m to bound f - W*^T S on the whole set the solution "
                  "visits; Z contains alpha1_dot, which grows like 1/gap next to the barrier, so no constant does",
        ))
    for variant in ("printed", "corrected"):
        d = ctx.design("sblf-ideal", variant)
        out.append(TrajectoryClaim(
            "thm3.2-ideal",
            r"|z_1(0)| < N_{b_1} \Rightarrow |z_1(t)| < N_{b_1}\ \forall t > 0\ \text{under (18)}"
            + ("" if variant == "printed" else r"\ \text{(corrected)}"),
            d, ctx.design_scenario(d), dom, initial_state, variant=variant, horizon=max(10.0, ctx.settings.horizon),
            refine=(), title="the constraint claim for the model-based law (18)",
        ))
    for law, variant in (("sblf-nn", "printed"), ("sblf-ideal", "corrected")):
        d = ctx.design(law, variant)
        out.append(TrajectoryClaim(
            "thm3.2-tracking",
            r"\eta(t) \to \eta_d(t)\ (t \to \infty)\ \text{under " + ("(20)-(21)" if law == "sblf-nn" else "(18)") + "}",
            d, ctx.design_scenario(d), paper_only, initial_state, variant=variant, horizon=TRACKING_HORIZON,
            measure=tracking_measure, refine=(), integrator="reference",
            title="Theorem 3.2: asymptotic tracking (reference integrator, windowed rms of z1)",
            notes=f"decided from the paper's initial condition over {TRACKING_HORIZON:g} s; last-window rms z1 / Nb "
                  f"below {TRACKING_TOL:g} counts as asymptotic",
        ))
    return out
