"""Theorem 3.2: the output constraints are never violated, and asymptotic tracking is achieved.

Constraint claim, |z1(t)| < Nb for all t > 0 (hence |eta| < Nc1) from any z1(0) in the barrier: checked along
solutions of the package's closed loop from the paper's initial condition (pinned) and from Sobol-sampled z1(0)
in Omega_0 = {|z1_i| < Nb_i} (plus a shell next to the barrier), v(0) as configured. Each run gets a verdict
class (sblf_tools.sim.verdict): a fixed-step run that stops at a barrier is re-examined by the error-controlled
reference integrator, and only a crossing that the reference solution reproduces refutes the claim; a run whose
integration breaks down (``unresolved``) decides nothing, and the claim is then ``undecided``.

- thm3.2           the adaptive law (20)-(21), printed, minimal and corrected laws, the configured scenario.
                   What the reference integrator shows for the paper's numbers: the psi error grazes the
                   barrier (gap ~1e-8 at t ~ 0.875 s, torque ~1e8 N m) and the y error then drives the
                   integration into a breakdown (gap ~1e-11, torque ~1e11 N, t ~ 1.53 s): in double
                   precision no one can say whether the exact solution crosses; no physical actuator
                   delivers that torque (see the report's actuator study).
- thm3.2-ideal     the model-based law (18), printed and corrected.
- thm3.2-tracking  (and -high-gain: the paper-high-gain scenario)
                   the tracking statement, eta(t) -> eta_d(t), decided by the reference integrator over
                   ``TRACKING_HORIZON`` s: windowed rms of z1 (per 10 s). The measure is the last window's
                   max_i rms z1_i / Nb_i; a run whose windows decay below 1e-6 of the barrier is consistent
                   with asymptotic tracking, one that settles on a plateau is an ultimate bound, not
                   asymptotic tracking (the claim fails with the bound as its number).
"""

from __future__ import annotations

import numpy as np

from sblf_tools.model.reference import paper_reference_closed_form
from sblf_tools.verify import Domain, Pin, Shell, TrajectoryClaim, Var, barrier_measure, near_bound

TRACKING_HORIZON = 60.0  # s: six windows of 10 s, long against the slowest reference period (4 pi s)
TRACKING_TOL = 1e-6  # last-window rms / Nb below which an axis counts as converged
DECAY_WINDOWS = 3  # windows of 10 s whose successive rms ratios decide decay vs plateau
DECAY_FACTOR = 0.9  # a window's rms at most this times the previous one: decaying


def tracking_measure(result, prep) -> dict:
    """lhs = max_i rms_{last window} z1_i / Nb_i for a plateau, 0 for a decaying error; rhs = TRACKING_TOL.

    Per axis, over the last ``DECAY_WINDOWS`` windows of 10 s: the error *decays* if each window's rms is at
    most ``DECAY_FACTOR`` times the previous one (exponential convergence, however slow: the corrected
    alpha1's x-gain K1 Nb_x^2 = 0.04 1/s gives a factor ~0.6 per window) or is already below TRACKING_TOL;
    otherwise it has settled on an ultimate bound, and the claim fails with that bound as its number. A run
    that does not reach the horizon (crossed, unresolved, diverged) carries its class: the tracking statement
    presupposes a solution that exists for all t.
    """
    base = barrier_measure(result, prep)
    windows = result.metrics.get("rms_z1_windows", {})
    rms = np.asarray(windows.get("rms") or [[np.inf] * 3], dtype=float)
    Nb = np.asarray(prep.loop.design.Nb, dtype=float)
    rel = rms / Nb
    tail = rel[-(DECAY_WINDOWS + 1):]
    factors = tail[1:] / np.maximum(tail[:-1], 1e-300) if len(tail) > 1 else np.ones((1, 3))
    decaying = (tail[-1] < TRACKING_TOL) | (factors.max(axis=0) <= DECAY_FACTOR)
    plateau = float(np.max(np.where(decaying, 0.0, tail[-1])))
    info = dict(base["info"])
    info.update({
        "window_s": windows.get("window_s"),
        "rms_over_Nb_per_window": [[float(v) for v in row] for row in rel],
        "decay_factor_per_window_max": [float(v) for v in factors.max(axis=0)],
        "decaying_axes": [bool(d) for d in decaying],
        "reached_t": float(result.arrays["t"][-1]),
    })
    cls = base["class"]
    if cls == "kept":
        if decaying.all():
            info["tracking"] = ("asymptotic (numerically): every axis decays, last-window rms z1 / Nb = "
                                + ", ".join(f"{v:.3g}" for v in tail[-1]))
        else:
            cls = "crossed"  # here: the tracking claim is violated
            info["tracking"] = (f"ultimate bound, not asymptotic: rms z1 / Nb settles at {plateau:.3g} "
                                f"(per-window factors {', '.join(f'{v:.3g}' for v in factors.max(axis=0))})")
    return {"lhs": plateau, "rhs": TRACKING_TOL, "info": info, "class": cls}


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
    # paper-high-gain (config.SCENARIOS); tuples, as ctx.design keys its cache by the changes
    high_gain = {"gamma": (10.0, 10.0, 10.0), "K2": tuple(map(tuple, 3.0 * np.asarray(sc.K2, dtype=float)))}
    for cid, law, variant, changes in (("thm3.2-tracking", "sblf-nn", "printed", {}),
                                       ("thm3.2-tracking", "sblf-ideal", "corrected", {}),
                                       ("thm3.2-tracking-high-gain", "sblf-nn", "printed", high_gain)):
        d = ctx.design(law, variant, **changes)
        out.append(TrajectoryClaim(
            cid,
            r"\eta(t) \to \eta_d(t)\ (t \to \infty)\ \text{under " + ("(20)-(21)" if law == "sblf-nn" else "(18)") + "}",
            d, ctx.design_scenario(d), paper_only, initial_state, variant=variant, horizon=TRACKING_HORIZON,
            # one sampled z1(0) besides the paper's; the high-gain row is refuted by the paper's eta(0) alone
            # (a plateau there is the counterexample), and its sampled run cost ~130 s of stiff integration
            measure=tracking_measure, refine=(), integrator="reference", samples=0 if changes else 1,
            title="Theorem 3.2: asymptotic tracking (reference integrator, windowed rms of z1)",
            notes=f"decided over {TRACKING_HORIZON:g} s from the paper's eta(0)" + ("" if changes else " and one sampled z1(0)")
                  + ": decay vs plateau of the 10-s windowed rms of z1"
                  + (" (scenario paper-high-gain: Gamma_i = 10 I, K2 x 3)" if changes else ""),
        ))
    return out
