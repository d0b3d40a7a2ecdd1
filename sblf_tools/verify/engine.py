"""Verifying one claim (sampling, search, trajectory, isolation test) and a list of claims."""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import signal
import time
import zlib
from typing import Callable, Sequence

import numpy as np

from ..util import interrupt
from ..util.errors import ClaimError
from .chains import Chain, decide_chain
from .claims import Claim, TrajectoryClaim
from .context import Context, Settings
from .deep import deep_record, deep_sampling, full_vector, scale_guard
from .results import ClaimResult, Worst, finite_or_none, plural, point_record, result_line
from .sampling import sample_domain, unpack_point
from .search import build_solver, pick_starts
from .tiers import point_of, prove, refute
from .trajectory import trajectory_check, verify_trajectory_claim

__all__ = ["verify_claim", "verify_claims", "preflight"]


def _isolation(claim: Claim, w: Worst, settings: Settings, rng: np.random.Generator, k: int = 24) -> str:
    """'open' if the violation persists at random perturbations of relative size settings.perturb, else
    'isolated' (the violation lives on a set of measure zero, e.g. the pinned z2 = 0)."""
    dom = claim.domain
    lo = np.concatenate([v.closed_bounds()[0] for v in dom.variables])
    hi = np.concatenate([v.closed_bounds()[1] for v in dom.variables])
    width = np.maximum(hi - lo, 1e-300)
    P = w.x[:, None] + settings.perturb * width[:, None] * rng.uniform(-1, 1, size=(w.x.size, k))
    P = np.clip(P, lo[:, None], hi[:, None])
    ev = claim.evaluate(P, settings.threads)
    _, viol, tol = claim.residual(ev)
    feas = (ev["assume"] >= 0).all(axis=0) if ev["assume"].shape[0] else np.ones(k, dtype=bool)
    hit = ((viol / tol) > 1.0).any(axis=0) & feas
    frac = float(hit.mean()) if feas.any() else 0.0
    if frac == 0.0:
        return f"isolated: no violation at {k} random points within relative {settings.perturb:g} of the counterexample (a set of measure zero)"
    return f"open: {int(hit.sum())}/{k} random points within relative {settings.perturb:g} of the counterexample also violate it"


def _worst_at(claim: Claim, x: np.ndarray, comp: int, group: str) -> Worst:
    """The double-precision record of the claim at point x, component comp."""
    ev = claim.evaluate(x[:, None], 1)
    _, viol, tol = claim.residual(ev)
    w = Worst()
    w.rel, w.viol, w.x, w.comp = float(viol[comp, 0] / tol[comp, 0]), float(viol[comp, 0]), x.copy(), int(comp)
    w.lhs, w.rhs, w.tol, w.group = float(ev["lhs"][comp, 0]), float(ev["rhs"][comp, 0]), float(tol[comp, 0]), group
    return w


@dataclasses.dataclass
class _Sampled:
    """What the double-precision sampling found over all point groups (feasible points only)."""

    rel_by_group: dict
    X_by_group: dict
    worst_all: Worst
    worst_sampling: dict
    per_group: dict
    extra_cands: list  # (relative violation, method, x, component): re-evaluated beyond the worst
    margin_pt: tuple | None  # (margin, x, comp, group, tol) smallest rhs - lhs for inequalities
    n_samples: int
    n_infeasible: int
    seconds: float


def _draw_samples(claim: Claim, settings: Settings) -> tuple[bool, dict]:
    """Whether the claim is big, and its sample point groups (sized down for big claims)."""
    dom = claim.domain
    big = claim.function().n_instructions() > 20000 and dom.size > settings.big_claim_vars
    if big:
        m = min(settings.big_samples_log2, settings.samples_log2) if claim.samples_log2 is None else claim.samples_log2
        sset = dataclasses.replace(settings, shell_log2=min(settings.big_shell_log2, m), pin_n=settings.big_pin_n)
    else:
        m = settings.samples_log2 if claim.samples_log2 is None else claim.samples_log2
        sset = dataclasses.replace(settings, shell_log2=min(settings.shell_log2, m))
    groups = sample_domain(dom, sset, log2=m, seed_offset=zlib.crc32(claim.id.encode()) % 1000)
    return big, groups


def _update_margin(margin_pt: tuple | None, viol: np.ndarray, tol: np.ndarray, X: np.ndarray, group: str) -> tuple:
    """The smaller of margin_pt and the smallest margin rhs - lhs among the columns of X (inequalities)."""
    mar = -np.where(np.isfinite(viol), viol, -np.inf)
    k = np.unravel_index(int(np.argmin(mar)), mar.shape)
    if margin_pt is None or mar[k] < margin_pt[0]:
        return (float(mar[k]), X[:, k[1]].copy(), int(k[0]), group, float(tol[k]))
    return margin_pt


def _evaluate_samples(claim: Claim, groups: dict, settings: Settings) -> _Sampled:
    """Evaluate the claim at every sample group in double precision and collect the worst points per group."""
    s = _Sampled(rel_by_group={}, X_by_group={}, worst_all=Worst(), margin_pt=None,
                 worst_sampling={"main": Worst(), "shells": Worst(), "pinned": Worst()},
                 n_samples=0, n_infeasible=0, extra_cands=[], per_group={}, seconds=0.0)
    t0 = time.perf_counter()
    for gname, X in groups.items():
        if X.shape[1] == 0:
            continue
        ev = claim.evaluate(X, settings.threads)
        r, viol, tol = claim.residual(ev)
        feas = (ev["assume"] >= 0).all(axis=0) if ev["assume"].shape[0] else np.ones(X.shape[1], dtype=bool)
        s.n_infeasible += int((~feas).sum())
        Xf = X[:, feas]
        if gname == "main" and not feas.any():
            raise ClaimError(f"{claim.label()}: empty domain: none of the {X.shape[1]} main samples satisfies the "
                             f"domain's assumptions")
        if not feas.any():
            continue
        lhs, rhs, viol, tol = ev["lhs"][:, feas], ev["rhs"][:, feas], viol[:, feas], tol[:, feas]
        rel = viol / tol
        s.rel_by_group[gname], s.X_by_group[gname] = rel, Xf
        s.n_samples += Xf.shape[1]
        cat = "main" if gname == "main" else ("shells" if gname.startswith("shell:") else "pinned")
        s.worst_sampling[cat].update(rel, viol, tol, lhs, rhs, Xf, gname)
        # more than the worst point is re-evaluated: the worst may be rounding while another is genuine
        score = np.where(np.isnan(rel), np.inf, rel)
        colmax = score.max(axis=0)
        for j in np.argsort(-colmax)[:3]:
            if colmax[j] > 1.0:
                s.extra_cands.append((float(colmax[j]), "sampling:" + ("sobol" if cat == "main" else cat), Xf[:, j].copy(),
                                      int(np.argmax(score[:, j]))))
        s.worst_all.update(rel, viol, tol, lhs, rhs, Xf, gname)
        s.per_group[gname] = {"points": int(Xf.shape[1]), "worst_relative": finite_or_none(np.nanmax(np.where(np.isnan(rel), np.inf, rel))),
                              "violations": int(((rel > 1.0) | ~np.isfinite(rel)).any(axis=0).sum())}
        if claim.kind == "inequality":
            s.margin_pt = _update_margin(s.margin_pt, viol, tol, Xf, gname)
    s.seconds = time.perf_counter() - t0
    return s


def _sampling_methods(s: _Sampled, deep_info: dict) -> list:
    """The method records of the sampling stage (main, shells, pinned), followed by the deep sampling's."""
    methods: list = []
    for cat in ("main", "shells", "pinned"):
        w = s.worst_sampling[cat]
        groups_cat = {g: v for g, v in s.per_group.items()
                      if (g == "main") == (cat == "main") and (g.startswith("shell:") if cat == "shells" else True)
                      and (g.startswith("pin:") if cat == "pinned" else True)}
        methods.append({
            "method": f"sampling:{cat}" if cat != "main" else "sampling:sobol",
            "points": int(sum(v["points"] for v in groups_cat.values())),
            "groups": groups_cat,
            "worst_relative": finite_or_none(w.rel) if w.x is not None else None,
            "worst_violation": finite_or_none(w.viol) if w.x is not None else None,
            "found_violation": bool(w.x is not None and w.rel > 1.0),
        })
    methods[0]["seconds"] = round(s.seconds, 3)
    methods.append(deep_info)
    if s.n_infeasible:
        methods[0]["outside_assumptions"] = s.n_infeasible
    return methods


def _objective_weights(claim: Claim, x0: np.ndarray, comp: int) -> np.ndarray:
    """The NLP parameter for one start: a unit weight on component comp (signed like the residual for identities)."""
    wv = np.zeros(claim.n_out)
    if claim.kind != "inequality":
        ev0 = claim.evaluate(x0[:, None], 1)
        r0, _, _ = claim.residual(ev0)
        wv[comp] = 1.0 if r0[comp, 0] >= 0 else -1.0
    else:
        wv[comp] = 1.0
    return wv


def _solve_from(solver, n_g: int, x0: np.ndarray, wv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple:
    """One optimizer run from x0: the clipped end point (x0 if the run failed or is not finite) and its status."""
    try:
        sol = solver(x0=np.clip(x0, lo, hi), p=wv, lbx=lo, ubx=hi, lbg=np.zeros(n_g), ubg=np.full(n_g, np.inf))
        xs = np.clip(np.asarray(sol["x"], dtype=float).ravel(), lo, hi)
        status = solver.stats().get("return_status", "?")
    except Exception as exc:  # noqa: BLE001
        status = f"error: {type(exc).__name__}"
        xs = x0
    if not np.all(np.isfinite(xs)):
        xs = x0
    return xs, status


def _optimizer_search(claim: Claim, settings: Settings, big: bool, s: _Sampled) -> tuple:
    """Maximise the violation by IPOPT from the worst samples: (method record, worst, failing groups, margin point)."""
    dom = claim.domain
    margin_pt = s.margin_pt
    n_starts = claim.starts if claim.starts is not None else (min(settings.big_starts, settings.starts) if big else settings.starts)
    t0 = time.perf_counter()
    worst_opt = Worst()
    opt_fail_groups: set = set()
    opt_info = {"method": "optimizer", "solver": "ipopt (casadi nlpsol)", "starts": 0, "improved": 0, "statuses": {}}
    if n_starts > 0:
        try:
            solver, n_g = build_solver(claim, settings, settings.max_iter if not big else 60)
        except Exception as exc:  # noqa: BLE001 - report, do not abort the run
            solver, n_g = None, 0
            opt_info["error"] = f"could not build the NLP: {exc}"
        if solver is not None:
            lo = np.concatenate([v.closed_bounds()[0] for v in dom.variables])
            hi = np.concatenate([v.closed_bounds()[1] for v in dom.variables])
            starts = pick_starts(s.rel_by_group, s.X_by_group, n_starts)
            opt_info["hessian"] = "exact" if dom.size <= settings.exact_hessian_max_vars else "limited-memory"
            for x0, comp, rel0, gname in starts:
                wv = _objective_weights(claim, x0, comp)
                xs, status = _solve_from(solver, n_g, x0, wv, lo, hi)
                opt_info["statuses"][status] = opt_info["statuses"].get(status, 0) + 1
                opt_info["starts"] += 1
                ev = claim.evaluate(xs[:, None], 1)
                r, viol, tol = claim.residual(ev)
                if ev["assume"].shape[0] and not (ev["assume"] >= -1e-12).all():
                    continue
                rel = viol / tol
                relmax = np.nanmax(np.where(np.isnan(rel), np.inf, rel))
                if relmax > rel0 * (1 + 1e-12) + 1e-12:
                    opt_info["improved"] += 1
                if relmax > 1.0:
                    opt_fail_groups.add(gname)
                worst_opt.update(rel, viol, tol, ev["lhs"], ev["rhs"], xs[:, None], f"optimizer from {gname}")
                if claim.kind == "inequality":
                    margin_pt = _update_margin(margin_pt, viol, tol, xs[:, None], f"optimizer from {gname}")
    opt_info["worst_relative"] = finite_or_none(worst_opt.rel) if worst_opt.x is not None else None
    opt_info["worst_violation"] = finite_or_none(worst_opt.viol) if worst_opt.x is not None else None
    opt_info["found_violation"] = bool(worst_opt.x is not None and worst_opt.rel > 1.0)
    opt_info["seconds"] = round(time.perf_counter() - t0, 3)
    return opt_info, worst_opt, opt_fail_groups, margin_pt


def _trajectory_stage(claim: Claim, ctx: Context, settings: Settings, methods: list) -> Worst | None:
    """Run the closed-loop trajectory check if the claim has one; append its record to methods, return its worst."""
    worst_traj = None
    if claim.along is not None and settings.trajectory:
        try:
            tr = trajectory_check(claim, ctx, settings)
            methods.append(tr["info"])
            worst_traj = tr["worst"]
        except Exception as exc:  # noqa: BLE001
            methods.append({"method": "trajectory", "error": f"{type(exc).__name__}: {exc}"})
    elif claim.along is None:
        methods.append({"method": "trajectory", "ran": False, "reason": "not a closed-loop claim (no Along given)"})
    else:
        methods.append({"method": "trajectory", "ran": False, "reason": "disabled (--no-trajectory)"})
    return worst_traj


def _method_weaknesses(methods: list, opt_info: dict, fails: list) -> list:
    """The weaknesses of the evidence: trajectory finite-difference mismatches, unconverged or failed methods."""
    weaknesses = []
    traj_fd = next((mm.get("fd_claim") for mm in methods if mm.get("method") == "trajectory" and "fd_claim" in mm), None)
    fd_chk = next((mm.get("fd_check") for mm in methods if mm.get("method") == "trajectory" and "fd_check" in mm), None)
    if fd_chk is not None and not fd_chk["consistent"]:
        weaknesses.append("along the trajectory the symbolic V_dot disagrees with the finite difference of V "
                          f"(max error/allowance {fd_chk['max_error_over_allowance']}): the claim's lhs may be mis-built")
    if traj_fd is not None and traj_fd["found_violation"] and not fails:
        weaknesses.append("the finite-difference form of the trajectory check shows a violation the symbolic "
                          "evaluation does not (see methods)")
    bad_status = {k: v for k, v in opt_info["statuses"].items() if k not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")}
    if bad_status:
        weaknesses.append(f"optimizer: {sum(bad_status.values())} of {plural(opt_info['starts'], 'start')} did not converge "
                          f"({', '.join(f'{k} x{v}' for k, v in sorted(bad_status.items()))}): the search is not a local maximum")
    if opt_info.get("error"):
        weaknesses.append(f"optimizer did not run: {opt_info['error']}")
    for mm in methods:
        if mm.get("method") == "trajectory" and "error" in mm:
            weaknesses.append(f"trajectory method failed to run ({mm['error']}): not evidence")
    return weaknesses


def _below_tolerance_notes(deep_info: dict) -> list:
    """A note if ball arithmetic finds the claim false by less than its double-precision tolerance."""
    notes = []
    ef = deep_info.get("violations_below_double_tolerance")
    if ef:
        lg = ef["largest"]
        notes.append(
            f"beyond double precision the claim is false in exact arithmetic at {plural(ef['points'], 'barrier-near point')} "
            f"by less than its double-precision tolerance: lhs - rhs in [{lg['violation'][0]:.6g}, "
            f"{lg['violation'][1]:.6g}] (ball arithmetic) against {lg['tolerance'][0]:.3g} at {lg['group']}; that "
            f"tolerance is sized for double rounding of the cancelling terms, which balls do not have")
    return notes


def _refutation_candidates(fails: list, extra_cands: list, deep_worst: dict | None) -> list:
    """The points to re-evaluate in ball arithmetic: each method's worst violation, further sampled ones, the deep worst."""
    cands = [(name, point_of(w.x), w.comp) for name, w in fails]
    cands += [(m, point_of(x), k) for _, m, x, k in sorted(extra_cands, key=lambda c: -c[0])[:9]]
    if deep_worst is not None and deep_worst["violates"]:
        cands.append(("sampling:barrier-near", deep_worst["point"], deep_worst["comp"]))
    return cands


def _artefact_notes(checks: list) -> list:
    """A note if double-precision violations did not survive the re-evaluation in ball arithmetic."""
    artefacts = [c for c in checks if c["outcome"] == "artefact"]
    if artefacts:
        return [f"{plural(len(artefacts), 'double-precision violation')} "
                f"{'does' if len(artefacts) == 1 else 'do'} not survive re-evaluation in "
                f"{artefacts[0].get('bits')}-bit ball arithmetic: floating-point artefacts, not counterexamples"]
    return []


def _refuted(claim: Claim, settings: Settings, survived: dict, cands: list, fails: list, deep_worst: dict | None,
             opt_fail_groups: set) -> tuple:
    """The counterexample of a refuted claim: (decided_by, counterexample, worst violation, violation set)."""
    violation_set = None
    decided = survived["method"]
    if decided == "sampling:barrier-near":
        cex = deep_record(claim, deep_worst)
        worst_violation = deep_worst["viol"]
    else:
        w = _worst_at(claim, cands[survived["index"]][1].x, survived.get("component", cands[survived["index"]][2]),
                      dict(fails)[decided].group if decided in dict(fails) else decided)
        cex = point_record(claim, w, decided)
        name_all, w_all = max(fails, key=lambda nw: nw[1].rel)
        if w_all is not w:
            cex["largest"] = point_record(claim, w_all, name_all)
        worst_violation = max(w.viol for _, w in fails)
        violation_set = _isolation(claim, w, settings, np.random.default_rng(settings.seed + 5))
        only_pins = all(n in ("sampling:pinned", "optimizer") for n, _ in fails) and all(
            g.startswith("pin:") for g in opt_fail_groups)
        if only_pins:
            violation_set = "found at pinned points only (and optimizer runs started there); " + violation_set
        cex["violation_set"] = violation_set
    cex["found_by"] = [n for n, _ in fails] + (["sampling:barrier-near"] if deep_worst and deep_worst["violates"] else [])
    cex["precision_check"] = survived
    cex["vector"] = full_vector(deep_worst if decided == "sampling:barrier-near" else None,
                                None if decided == "sampling:barrier-near" else w)
    return decided, cex, worst_violation, violation_set


def _margin_record(claim: Claim, margin_pt: tuple | None, best: Worst) -> dict | None:
    """How far from false an unrefuted claim is: the smallest inequality margin, else the largest residual."""
    margin = None
    if claim.kind == "inequality" and margin_pt is not None:
        mval, mx, mc, mg, mt = margin_pt
        margin = {"value": finite_or_none(mval), "tolerance_there": finite_or_none(mt), "component": mc, "where": unpack_point(claim.domain, mx), "group": mg}
    elif best.x is not None:
        margin = {"largest_abs_residual": finite_or_none(best.viol), "tolerance_there": finite_or_none(best.tol),
                  "relative_to_tolerance": finite_or_none(best.rel), "component": best.comp,
                  "where": unpack_point(claim.domain, best.x), "group": best.group}
    return margin


def _attempt_proof(claim: Claim, settings: Settings, constants, guard) -> dict | None:
    """The certificate attempt (if settings.prove); a ball-arithmetic proof does not count when the scale guard flags."""
    proof = None
    if settings.prove:
        proof = prove(claim, settings.proof_settings(), constants)
        if proof.get("proved") and proof.get("certificate") == "ball arithmetic" and guard:
            proof["proved"] = False
            proof["reason"] = "certified only within the claim's own scale, which the guard flags: not proved"
    return proof


def _not_refuted(claim: Claim, settings: Settings, constants, bc, groups: dict, candidates: list,
                 margin_pt: tuple | None, weaknesses: list, worst_traj: Worst | None) -> tuple:
    """Verdict of a claim without counterexample: (verdict, decided_by, worst violation, margin, proof)."""
    # the largest residual that is not a (re-checked) artefact: violations that did not survive are listed
    # under precision_checks, not reported as the claim's worst violation
    best = max((w for _, w in candidates if w.x is not None and not (w.rel > 1.0)), key=lambda w: w.rel,
               default=Worst())
    worst_violation = best.viol if best.x is not None else None
    margin = _margin_record(claim, margin_pt, best)
    guard = scale_guard(claim, bc, groups, settings)
    if guard:
        weaknesses.append(guard)
    proof = _attempt_proof(claim, settings, constants, guard)
    if proof is not None and proof.get("proved") and claim.kind == "definition":
        # checked exactly, listed, never counted among the proved
        verdict, decided = "definition", f"checked: {proof['certificate']}"
    elif proof is not None and proof.get("proved"):
        verdict, decided = "proved", f"certificate: {proof['certificate']}"
    else:
        verdict = "not-refuted"
        decided = "no counterexample (sampling, search" + (", trajectory" if worst_traj is not None else "") + ")"
    return verdict, decided, worst_violation, margin, proof


def verify_claim(claim, ctx: Context, settings: Settings | None = None, log: Callable[[str], None] | None = None) -> ClaimResult:
    """Run the three methods on ``claim`` and return its verdict."""
    settings = settings or ctx.settings
    if isinstance(claim, TrajectoryClaim):
        return verify_trajectory_claim(claim, ctx, settings, log)
    t_start = time.perf_counter()
    # --- sampling (double precision), then deep sampling near the barrier (ball arithmetic) ---
    big, groups = _draw_samples(claim, settings)
    sampled = _evaluate_samples(claim, groups, settings)
    constants = ctx.exact_constants()
    bc, deep_info, deep_worst = deep_sampling(claim, groups, settings, big, constants)
    methods = _sampling_methods(sampled, deep_info)

    # --- optimizer ---
    opt_info, worst_opt, opt_fail_groups, margin_pt = _optimizer_search(claim, settings, big, sampled)
    methods.append(opt_info)

    # --- trajectory ---
    worst_traj = _trajectory_stage(claim, ctx, settings, methods)

    # --- verdict: refuted (survives >= 128-bit re-evaluation), proved (certificate), not-refuted ---
    candidates = [("sampling:sobol", sampled.worst_sampling["main"]), ("sampling:shells", sampled.worst_sampling["shells"]),
                  ("sampling:pinned", sampled.worst_sampling["pinned"]), ("optimizer", worst_opt)]
    if worst_traj is not None:
        candidates.append(("trajectory", worst_traj))
    fails = [(name, w) for name, w in candidates if w.x is not None and w.rel > 1.0]
    weaknesses = _method_weaknesses(methods, opt_info, fails)
    notes = _below_tolerance_notes(deep_info)
    cands = _refutation_candidates(fails, sampled.extra_cands, deep_worst)
    survived, checks = refute(bc, cands, exact_methods=("sampling:barrier-near",)) if cands else (None, [])
    notes += _artefact_notes(checks)
    violation_set, margin, proof, cex = None, None, None, None
    if survived is not None:
        verdict = "refuted"
        decided, cex, worst_violation, violation_set = _refuted(claim, settings, survived, cands, fails, deep_worst,
                                                                 opt_fail_groups)
    else:
        verdict, decided, worst_violation, margin, proof = _not_refuted(claim, settings, constants, bc, groups, candidates,
                                                                         margin_pt, weaknesses, worst_traj)

    # --- result ---
    res = ClaimResult(
        claim=claim, verdict=verdict, worst_violation=worst_violation, counterexample=cex, samples=sampled.n_samples,
        optimizer_starts=opt_info["starts"], methods=methods, seconds=time.perf_counter() - t_start, decided_by=decided,
        margin=margin, violation_set=violation_set, notes=notes, weaknesses=weaknesses, proof=proof,
        precision_checks=checks,
    )
    if log:
        log(result_line(res))
    return res


def preflight(claim, settings: Settings) -> None:
    """Refuse a claim before the long work: it must compile and its domain must contain points
    (2**8 main samples, at least one satisfying the assumptions)."""
    if not isinstance(claim, Claim):
        return
    try:
        f = claim.function()
    except Exception as exc:  # noqa: BLE001
        raise ClaimError(f"{claim.label()}: cannot be compiled: {exc}") from None
    if claim.domain.assume:
        X = sample_domain(claim.domain.with_(shells=[], pins=[]), settings, log2=8)["main"]
        ev = claim.evaluate(X, settings.threads)
        if not (ev["assume"] >= 0).all(axis=0).any():
            raise ClaimError(f"{claim.label()}: empty domain: none of {plural(X.shape[1], 'sample')} satisfies the domain's "
                             f"assumptions")
    del f


def verify_claims(claims: Sequence, ctx: Context, log=None, workers: int = 1) -> list:
    """Every claim; ``log`` gets one line per claim as it finishes ("[k/N] id variant verdict ...").

    Chains (:class:`~.chains.Chain`) are decided last, from their links' records, in the order given."""
    chains = [k for k, c in enumerate(claims) if isinstance(c, Chain)]
    if not chains:
        return _verify_claims(claims, ctx, log, workers)
    others = [c for c in claims if not isinstance(c, Chain)]
    done = iter(_verify_claims(others, ctx, log, workers))
    results = [None if isinstance(c, Chain) else next(done) for c in claims]
    records = {(r.claim.id, r.claim.variant): r.asdict() for r in results if r is not None}
    for k in chains:
        res = decide_chain(claims[k], records)
        records[(claims[k].id, claims[k].variant)] = res.asdict()
        results[k] = res
        if log:
            log(f"[chain]{res.line()}")
    return results


def _verify_claims(claims: Sequence, ctx: Context, log=None, workers: int = 1) -> list:
    """Every claim that is not a chain (see :func:`verify_claims`).

    ``workers > 1``: claims run in forked worker processes (each claim's computation is seeded by its id, so the
    verdicts and numbers do not depend on the number of workers); the results come back detached from their
    CasADi objects (:class:`DetachedResult`), in the order of ``claims``.
    """
    n = len(claims)
    if workers <= 1 or n <= 1:
        out = []
        for k, c in enumerate(claims):
            tag = f"[{k + 1}/{n}]"
            out.append(verify_claim(c, ctx, ctx.settings, (lambda s, tag=tag: log(tag + s)) if log else None))
        return out

    global _POOL_STATE
    _POOL_STATE = (list(claims), ctx)
    # the costly claims first (closed-loop claims, large graphs), so that the workers finish together
    order = sorted(range(n), key=lambda k: (not isinstance(claims[k], TrajectoryClaim),
                                            -(claims[k].horizon if isinstance(claims[k], TrajectoryClaim) else 0),
                                            -(claims[k].function().n_instructions() if isinstance(claims[k], Claim) else 0)))
    results: dict = {}
    with interrupt.deferred():  # a Ctrl-C while the workers are forked would be lost in an at-fork hook
        pool = mp.get_context("fork").Pool(min(workers, n), initializer=_worker_signals)
    with pool:
        for k, payload in pool.imap_unordered(_verify_index, order, chunksize=1):
            results[k] = DetachedResult(*payload)
            if log:
                log(f"[{len(results)}/{n}]" + results[k].line)
        pool.close()  # a clean exit: the workers end on their own, not by the terminate() of the with block
        pool.join()
    _POOL_STATE = None
    return [results[k] for k in range(n)]


_POOL_STATE = None


def _worker_signals() -> None:
    """Workers leave Ctrl-C to the parent (which ends the pool) and die quietly on SIGTERM, whatever handlers
    they inherited from the command line."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    interrupt.restore_in_child()  # forked inside interrupt.deferred()


def _verify_index(k: int):
    claims, ctx = _POOL_STATE
    res = verify_claim(claims[k], ctx, ctx.settings, None)
    return k, (res.asdict(), res.vector(), res.verdict, result_line(res), claims[k].id, claims[k].variant)


class DetachedResult:
    """A ClaimResult computed in a worker process: its JSON record, counterexample vector and one-line summary."""

    def __init__(self, record: dict, vector, verdict: str, line: str, cid: str, variant: str):
        self._record, self._vector, self.verdict, self.line = record, vector, verdict, line
        self.claim = type("ClaimRef", (), {"id": cid, "variant": variant})()

    def asdict(self) -> dict:
        return self._record

    def vector(self):
        return self._vector
