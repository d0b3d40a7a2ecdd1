"""What a closed-loop run says about the system: one verdict class per run, re-checked where it matters.

Classes (``verdict.class`` in run.json)
---------------------------------------
``kept``        every |z1_i| < Nb_i over the horizon (and so |eta_i| < Nc1_i, as |eta_d| <= A0); for a general
                constraint every ratio_i < 1 (z1_i inside (-k_lower_i(t), k_upper_i(t)))
``crossed``     some |z1_i| reached Nb_i, or some ratio_i reached 1 (for the barrier laws the run stops there)
``unresolved``  the error-controlled integration broke down (step below the spacing of doubles, stall,
                budget) before the horizon: in double precision nobody can say whether it crosses
``diverged``    some |state| exceeded sim.divergence_limit
``nonfinite``   a state became NaN or infinite
``interrupted`` the run was stopped by SIGINT/SIGTERM before the horizon (partial trajectory kept; not
                re-checked; says nothing about the constraint beyond the time reached)

A fixed-step run that does not end ``kept`` is re-examined by the reference integrator
(:mod:`sblf_tools.sim.reference_integrator`) from t = 0: ``fixed_step_artefact`` is true when the reference
solution passes the fixed-step stop time without that event, false when it reproduces it, null when it
breaks down first (or no re-check ran). The run's class is then the reference's: a verdict never rests on
a fixed-step crossing alone.

``metrics.constraint_violated`` follows the class: true for crossed, diverged and nonfinite, false for
kept, null (with ``constraint_violated_reason``) for unresolved.
"""

from __future__ import annotations

from .simulate import SimulationResult, finite_or_none

__all__ = ["CLASSES", "classify", "combine_with_recheck", "apply_verdict", "constraint_violated", "summary_line"]

CLASSES = ("kept", "crossed", "unresolved", "diverged", "nonfinite", "interrupted")
_STATUS_CLASS = {"barrier": "crossed", "unresolved": "unresolved", "diverged": "diverged", "nonfinite": "nonfinite",
                 "interrupted": "interrupted"}


def classify(result: SimulationResult, integrator: str, near_gap: float = 1e-3) -> dict:
    """The verdict of one run from its status and metrics (no re-check); axes named by
    ``result.extra["axis_names"]``."""
    m = result.metrics
    stop = result.extra.get("stop", {})
    names = tuple(result.extra["axis_names"])  # both simulators record them
    n = len(names)
    cls = _STATUS_CLASS.get(result.status)
    axis, t = stop.get("axis"), stop.get("t")
    if cls in (None, "interrupted"):  # kept (or interrupted), unless a law without barrier stop went past one
        if m.get("first_violation_t") is not None:
            cls, t = "crossed", m["first_violation_t"]
            gaps = [g if g is not None else float("inf") for g in m["min_gap"]]
            axis = names[min(range(n), key=lambda i: gaps[i])]
        elif cls is None:
            cls, axis, t = "kept", None, None
    gaps = m.get("min_gap") or [None] * n
    near = any(g is not None and 0.0 < g < near_gap for g in gaps)
    verdict = {
        "class": cls,
        "axis": axis,
        "t": finite_or_none(t) if t is not None else None,
        "state": stop.get("state"),
        "min_gap": gaps,
        "min_gap_t": m.get("min_gap_t") or [None] * n,
        "peak_abs_tau": m.get("max_abs_tau") or [None] * n,
        "near_contact": near,
        "fixed_step_artefact": None,
        "integrator": integrator,
        "reason": stop.get("reason") or result.message,
    }
    return verdict


FAILURES = ("crossed", "diverged", "nonfinite")


def combine_with_recheck(fixed: dict, reference: dict, reference_t_end: float, dt: float = 0.0) -> dict:
    """The verdict of a fixed-step run that did not end ``kept``, given the reference's verdict.

    ``reference_t_end`` is where the reference solution ended (its stop time or the horizon); ``dt`` the
    fixed step (a fixed-step run detects an event up to a step late). ``fixed_step_artefact`` is

    - false when the reference solution fails (crossed, diverged, nonfinite) no later than the fixed-step
      stop + 2 dt: the failure is real, even where its mode, axis or time differ (the class is the
      reference's; e.g. RK4 diverges at 1.15 s where the solution crosses at 0.86 s);
    - null when the reference broke down (``unresolved``) before the fixed-step stop: no one can say;
    - true otherwise: the reference solution passes the fixed-step stop without that event.
    """
    t_fixed = fixed["t"] if fixed["t"] is not None else float("inf")
    t_ref = reference["t"] if reference["t"] is not None else float("inf")
    if reference["class"] in FAILURES and t_ref <= t_fixed + 2.0 * dt:
        artefact = False
    elif reference["class"] == "unresolved" and reference_t_end < t_fixed:
        artefact = None
    else:
        artefact = True
    out = dict(reference)
    out["fixed_step_artefact"] = artefact
    out["integrator"] = f"{fixed['integrator']}, re-checked by {reference['integrator']}"
    out["fixed_step"] = {k: fixed[k] for k in ("class", "axis", "t", "state", "min_gap", "min_gap_t", "peak_abs_tau",
                                                "integrator", "reason")}
    return out


def constraint_violated(verdict: dict) -> tuple[bool | None, str | None]:
    cls = verdict["class"]
    if cls in ("crossed", "diverged", "nonfinite"):
        return True, None
    if cls == "kept":
        return False, None
    return None, f"{cls}: {verdict.get('reason', '')}".strip()


def apply_verdict(result: SimulationResult, verdict: dict) -> None:
    """Store ``verdict`` in ``result.extra`` and make ``metrics.constraint_violated`` agree with it."""
    result.extra["verdict"] = verdict
    violated, why = constraint_violated(verdict)
    result.metrics["constraint_violated"] = violated
    if why is not None:
        result.metrics["constraint_violated_reason"] = why
    else:
        result.metrics.pop("constraint_violated_reason", None)


def summary_line(verdict: dict) -> str:
    """One line for the terminal: the class, where and when, the closest gaps and the torque."""
    gaps = ", ".join("-" if g is None else f"{g:.3g}" for g in verdict["min_gap"])
    tau = ", ".join("-" if v is None else f"{v:.3g}" for v in verdict["peak_abs_tau"])
    where = ""
    if verdict["class"] != "kept":
        what = verdict.get("axis") or verdict.get("state")
        when = f"t = {verdict['t']:.6g} s" if verdict.get("t") is not None else None
        where = " (" + " at ".join(p for p in (what, when) if p) + ")" if (what or when) else ""
    art = verdict.get("fixed_step_artefact")
    art_txt = "" if art is None else ("; the fixed-step stop is an ARTEFACT of the step" if art else
                                      "; the fixed-step stop is confirmed by the reference integrator")
    if art is None and "fixed_step" in verdict:
        art_txt = "; whether the fixed-step stop is an artefact cannot be decided (reference broke down first)"
    return f"verdict: {verdict['class']}{where}; closest gaps 1 - |z1_i|/Nb_i = [{gaps}]; peak |tau| = [{tau}]{art_txt}"
