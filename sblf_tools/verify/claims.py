"""Claims: identities and inequalities over a domain (Claim), and claims about closed-loop solutions (TrajectoryClaim)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from ..paper.config import VARIANTS, Scenario
from ..util.errors import ClaimError
from .domains import KINDS, Domain

__all__ = ["Along", "Claim", "TrajectoryClaim", "barrier_measure"]


@dataclass
class Along:
    """Evaluate a claim along a simulated closed loop of ``design`` (built for ``scenario``).

    ``V``: for a Lyapunov-derivative claim (``lhs`` = dV/dt), the function V (an expression in the domain
    variables or the state symbols); its finite difference along the trajectory is compared with ``lhs``.
    ``fixed``: values of domain variables that have no ``at_state`` (e.g. the unknown ideal weights W*).
    """

    design: Any
    scenario: Scenario
    V: Any = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    horizon: float | None = None
    note: str = ""


def _sx(value, what: str) -> ca.SX:
    try:
        return ca.SX(value)
    except Exception as exc:  # noqa: BLE001 - any conversion failure is the user's claim
        raise ClaimError(f"{what}: not a CasADi expression ({type(value).__name__}): {exc}") from None


class Claim:
    """``lhs = rhs`` (identity) or ``lhs <= rhs`` (inequality; ``sense=">="`` for ``lhs >= rhs``) on ``domain``.

    Parameters
    ----------
    id : str
        Starts with the equation (``"eq13"``, ``"lemma3.1"``), a suffix where one equation gives several.
    statement : str
        The statement in LaTeX, as printed (or as corrected).
    lhs, rhs : casadi.SX
        Same shape; after the domain's substitution, functions of the domain variables only.
    scale : casadi.SX, optional
        Magnitude for the tolerance (same shape or scalar); default ``|lhs| + |rhs|``. Where large terms
        cancel (Lyapunov derivatives next to a barrier) give the sum of their magnitudes, e.g.
        :func:`derivative_magnitude` ``+ |rhs|``: otherwise their rounding counts as a violation.
    rtol, atol : float
        A residual is a violation when it exceeds ``atol + rtol * scale``.
    along : Along, optional
        Trajectory check.
    """

    def __init__(
        self,
        id: str,
        statement: str,
        lhs,
        rhs,
        domain: Domain,
        kind: str = "identity",
        variant: str = "printed",
        sense: str = "<=",
        title: str = "",
        notes: str = "",
        scale=None,
        rtol: float = 1e-8,
        atol: float = 1e-12,
        along: Along | None = None,
        samples_log2: int | None = None,
        starts: int | None = None,
        source: str = "",
        provers: Sequence[str] | None = None,
        sos_solver: str = "CLARABEL",
        obstacle: str = "",
    ):
        if not isinstance(id, str) or not id.strip():
            raise ClaimError(f"claim {id!r}: the id must be a non-empty string")
        self.id = id
        label = f"claim '{id}' ({variant})"
        if not valid_variant(variant):
            raise ClaimError(f"{label}: variant must be one of {', '.join(VARIANTS)} or a declared design's variant name")
        if kind not in KINDS:
            raise ClaimError(f"{label}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
        if sense not in ("<=", ">="):
            raise ClaimError(f"{label}: sense must be '<=' or '>=', got {sense!r}")
        if not isinstance(domain, Domain):
            raise ClaimError(f"{label}: domain must be a verify.Domain, got {type(domain).__name__}")
        self.statement, self.kind, self.variant, self.sense = statement, kind, variant, sense
        self.title, self.notes, self.source = title, notes, source
        self.domain, self.along = domain, along
        self.rtol, self.atol = _tolerance(rtol, "rtol", label), _tolerance(atol, "atol", label)
        if self.rtol == 0.0 and self.atol == 0.0:
            raise ClaimError(f"{label}: rtol = atol = 0 is out of range; valid: rtol >= 0, atol >= 0, not both 0 "
                             f"(double precision cannot meet a zero tolerance)")
        for name, val in (("samples_log2", samples_log2), ("starts", starts)):
            if val is not None and (not isinstance(val, (int, np.integer)) or val < 0 or (name == "samples_log2" and not 4 <= val <= 20)):
                raise ClaimError(f"{label}: {name} = {val!r} is out of range; valid: "
                                 + ("an integer 4 ... 20" if name == "samples_log2" else "an integer >= 0"))
        self.samples_log2, self.starts = samples_log2, starts
        self.provers = _provers(provers, label)
        if sos_solver not in SOS_SOLVERS:
            raise ClaimError(f"{label}: sos_solver = {sos_solver!r} is unknown; valid: {', '.join(SOS_SOLVERS)}")
        self.sos_solver, self.obstacle = sos_solver, str(obstacle)
        lhs, rhs = _sx(lhs, f"{label} lhs"), _sx(rhs, f"{label} rhs")
        if lhs.shape != rhs.shape:
            raise ClaimError(
                f"{label}: sides have different shapes: lhs is {lhs.shape[0]}x{lhs.shape[1]}, "
                f"rhs is {rhs.shape[0]}x{rhs.shape[1]}"
            )
        if lhs.numel() == 0:
            raise ClaimError(f"{label}: the sides are empty")
        self.shape = lhs.shape
        self.raw_lhs, self.raw_rhs = lhs, rhs
        self.raw_scale = None if scale is None else _sx(scale, f"{label} scale")
        if self.raw_scale is not None and self.raw_scale.numel() not in (1, lhs.numel()):
            raise ClaimError(f"{label}: scale must be scalar or have the shape of the sides {lhs.shape}")
        self._check_domain(label)
        self._fn = None
        self._fn_map: dict[int, ca.Function] = {}

    # -- validation -----------------------------------------------------------------------------
    def _check_domain(self, label: str) -> None:
        dom = self.domain
        if not dom.variables:
            raise ClaimError(f"{label}: empty domain: no variables")
        names = [v.name for v in dom.variables]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ClaimError(f"{label}: domain variables named twice: {sorted(dup)}")
        for v in dom.variables:
            if not (np.all(np.isfinite(v.lo)) and np.all(np.isfinite(v.hi))):
                raise ClaimError(f"{label}: variable '{v.name}' needs finite bounds")
            bad = np.nonzero(v.lo > v.hi)[0]
            if bad.size:
                i = int(bad[0])
                raise ClaimError(
                    f"{label}: empty domain: variable '{v.name}'[{i}] has lo = {v.lo[i]:g} > hi = {v.hi[i]:g}"
                )
            if v.positive and np.any(v.lo <= 0):
                i = int(np.nonzero(v.lo <= 0)[0][0])
                raise ClaimError(f"{label}: variable '{v.name}'[{i}] has lo = {v.lo[i]:g}, but the statement takes it "
                                 f"positive; valid: lo > 0")
            if v.log and np.any(v.lo <= 0):
                raise ClaimError(f"{label}: variable '{v.name}' is log-uniform but its lower bound is not > 0")
            tl, th = v.typical_bounds()
            if np.any(tl > th):
                raise ClaimError(f"{label}: empty domain: variable '{v.name}' has an empty typical box")
        for s in dom.shells:
            for k in s.bands:
                if k not in names:
                    raise ClaimError(f"{label}: shell '{s.name}' names unknown variable '{k}'")
        for p in dom.pins:
            for k in p.values:
                if k not in names:
                    raise ClaimError(f"{label}: pin '{p.name}' names unknown variable '{k}'")
        x = dom.x
        allowed = {str(s) for s in ca.symvar(x)}
        exprs = [dom.apply(self.raw_lhs), dom.apply(self.raw_rhs)]
        if self.raw_scale is not None:
            exprs.append(dom.apply(self.raw_scale))
        exprs += [dom.apply(a) for a in dom.assume]
        free = set()
        for e in exprs:
            for s in ca.symvar(e):
                if str(s) not in allowed:
                    free.add(str(s))
        if free:
            raise ClaimError(
                f"{label}: after the domain's substitution the sides still depend on symbols that are not domain "
                f"variables: {sorted(free)[:8]}"
            )
        self._lhs, self._rhs = exprs[0], exprs[1]
        self._scale = exprs[2] if self.raw_scale is not None else None
        self._assume = exprs[3 if self.raw_scale is not None else 2:]
        if self.along is not None:
            for v in dom.variables:
                if v.at_state is None and v.name not in self.along.fixed:
                    raise ClaimError(
                        f"{label}: the trajectory check needs a value for variable '{v.name}' "
                        f"(give it at_state or Along.fixed['{v.name}'])"
                    )

    # -- compiled evaluation ----------------------------------------------------------------------
    @property
    def n_out(self) -> int:
        return int(self.shape[0] * self.shape[1])

    def function(self) -> ca.Function:
        """``sblf_verify_<id>(x) -> (lhs, rhs, scale, assume)``, sides flattened column-major."""
        if self._fn is None:
            x = self.domain.x
            lhs, rhs = ca.vec(self._lhs), ca.vec(self._rhs)
            if self._scale is None:
                scale = ca.fabs(lhs) + ca.fabs(rhs)
            else:
                sc = ca.vec(self._scale)
                scale = sc if sc.numel() == lhs.numel() else ca.repmat(sc, lhs.numel(), 1)
            assume = ca.vertcat(*[ca.vec(a) for a in self._assume]) if self._assume else ca.SX.zeros(0, 1)
            self._fn = ca.Function(
                f"sblf_verify_{safe_identifier(self.id)}_{safe_identifier(self.variant)}", [x], [lhs, rhs, scale, assume],
                ["x"], ["lhs", "rhs", "scale", "assume"],
            )
        return self._fn

    def evaluate(self, X: np.ndarray, threads: int = 2) -> dict[str, np.ndarray]:
        """Evaluate at the columns of X (n_x x N): lhs, rhs, scale (n_out x N), assume (n_g x N).

        One ``Function.map`` per claim (fixed chunk, the last one padded), threads across the chunk.
        """
        f = self.function()
        N = X.shape[1]
        if N == 0:
            return {k: np.zeros((n, 0)) for k, n in zip(("lhs", "rhs", "scale", "assume"),
                                                        (self.n_out, self.n_out, self.n_out, f.size1_out(3)))}
        chunk = 4096 if f.n_instructions() < 5000 else 256
        if N == 1:
            res = f(X)
            return {k: np.asarray(r, dtype=float).reshape(-1, 1) for k, r in zip(("lhs", "rhs", "scale", "assume"), res)}
        n = min(chunk, N)
        if n not in self._fn_map:
            self._fn_map[n] = f.map(n, "thread", threads)
        fm = self._fn_map[n]
        outs = {k: [] for k in ("lhs", "rhs", "scale", "assume")}
        for start in range(0, N, n):
            Xc = X[:, start : start + n]
            m = Xc.shape[1]
            if m < n:
                Xc = np.hstack([Xc, np.repeat(Xc[:, -1:], n - m, axis=1)])
            res = fm(Xc)
            for k, r in zip(outs, res):
                outs[k].append(np.asarray(r, dtype=float).reshape(-1, n)[:, :m])
        return {k: np.concatenate(v, axis=1) for k, v in outs.items()}

    def residual(self, ev: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(signed residual r, violation, tolerance); violation > tolerance (or non-finite) is a failure."""
        r = ev["lhs"] - ev["rhs"]
        if self.sense == ">=":
            r = -r
        tol = self.atol + self.rtol * np.abs(ev["scale"])
        viol = np.abs(r) if self.kind != "inequality" else r
        bad = ~(np.isfinite(ev["lhs"]) & np.isfinite(ev["rhs"]))
        viol = np.where(bad, np.inf, viol)
        return r, viol, tol

    def label(self) -> str:
        return f"{self.id} ({self.variant})"


PROVER_NAMES = ("exact zero test", "sign-evident normal form", "Handelman representation (LP, exact)",
                "sum of squares", "ball arithmetic")
SOS_SOLVERS = ("CLARABEL", "SCS")  # maintained interior-point / splitting solvers that cvxpy installs by default


def _provers(provers, label: str) -> tuple:
    if provers is None:
        return PROVER_NAMES
    provers = tuple(provers)
    bad = [p for p in provers if p not in PROVER_NAMES]
    if bad or not provers:
        what = f"provers = {list(provers)!r}: unknown prover {bad[0]!r}" if bad else "provers is empty"
        raise ClaimError(f"{label}: {what}; valid: {', '.join(PROVER_NAMES)}")
    return provers


def _tolerance(value, name: str, label: str) -> float:
    # a bool or a string is a mistake, even where float() would accept it (True -> 1.0, "1e-8" -> 1e-8)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ClaimError(f"{label}: {name} = {value!r} is not a number ({type(value).__name__}); valid: a finite "
                         f"number >= 0")
    v = float(value)
    if not (np.isfinite(v) and v >= 0.0):
        raise ClaimError(f"{label}: {name} = {value!r} is out of range; valid: a finite number >= 0")
    return v


def valid_variant(variant) -> bool:
    """The paper's variants, or a declared design's (a name: letters, digits, '-', '_', '.')."""
    return variant in VARIANTS or (isinstance(variant, str) and bool(variant)
                                   and all(ch.isalnum() or ch in "-_." for ch in variant))


def safe_identifier(s: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in s)


def barrier_measure(result, prep) -> dict:
    """Trajectory measure for a constraint claim: max over t and i of |z1_i(t)|/Nb_i (claim: < 1).

    Decided by the run's verdict (sblf_tools.sim.verdict), never by a fixed-step crossing alone: a fixed-step
    stop is re-examined by the reference integrator, and ``lhs`` is the closest approach of the solution
    that decides (1 - min gap). ``info["class"]`` is the verdict class; ``unresolved`` runs decide nothing.
    """
    verdict = result.extra.get("verdict", {})
    gaps = [g for g in verdict.get("min_gap", []) if g is not None]
    worst = 1.0 - min(gaps) if gaps else float("inf")
    cls = verdict.get("class")
    if cls in ("diverged", "nonfinite"):
        worst = float("inf")
    info = {
        "class": cls,
        "fixed_step_artefact": verdict.get("fixed_step_artefact"),
        "axis": verdict.get("axis"),
        "t": verdict.get("t"),
        "min_gap": verdict.get("min_gap"),
        "min_gap_t": verdict.get("min_gap_t"),
        "peak_abs_tau": verdict.get("peak_abs_tau"),
        "integrator": verdict.get("integrator"),
        "status": result.status,
        "message": result.message,
        "first_violation_t": verdict.get("t") if cls == "crossed" else None,
        "max_ratio": result.metrics.get("max_ratio"),
        "max_abs_tau": result.metrics.get("max_abs_tau"),
    }
    if "fixed_step" in verdict:
        info["fixed_step"] = {k: verdict["fixed_step"].get(k) for k in ("class", "axis", "t")}
    recheck = result.extra.get("recheck")
    if recheck:
        info["reference_stop"] = recheck.get("stop")
        info["reference_message"] = recheck.get("message")
    return {"lhs": worst, "rhs": 1.0, "info": info, "class": cls}


class TrajectoryClaim:
    """A claim about closed-loop solutions: ``measure(result, prep)`` returns ``lhs``, ``rhs`` (strict ``<``).

    Sampled over initial conditions: ``initial`` is a Domain whose point maps to ``(eta0, v0)`` through
    ``initial_state(point) -> (eta0, v0)``; ``pins`` give exact initial conditions (e.g. the paper's).
    Each sample is one simulation with the package's simulator (``sblf_tools.run``, CasADi backend).
    ``refine``: for the decisive counterexample the run is repeated with ``dt / r`` for each ``r``.
    """

    kind = "inequality"

    def __init__(
        self,
        id: str,
        statement: str,
        design,
        scenario: Scenario,
        initial: Domain,
        initial_state: Callable[[dict], tuple],
        measure: Callable = barrier_measure,
        variant: str = "printed",
        horizon: float = 2.0,
        samples: int = 4,
        refine: Sequence[int] = (4,),
        title: str = "",
        notes: str = "",
        source: str = "",
        strict: bool = True,
        integrator: str = "fixed",
    ):
        label = f"claim '{id}' ({variant})"
        if integrator not in ("fixed", "reference"):
            raise ClaimError(f"{label}: integrator must be 'fixed' or 'reference', got {integrator!r}")
        self.integrator = integrator
        if not valid_variant(variant):
            raise ClaimError(f"{label}: variant must be one of {', '.join(VARIANTS)} or a declared design's variant name")
        if not isinstance(initial, Domain) or not initial.variables:
            raise ClaimError(f"{label}: empty domain: no initial-condition variables")
        for v in initial.variables:
            if np.any(v.lo > v.hi):
                raise ClaimError(f"{label}: empty domain: variable '{v.name}' has lo > hi")
        self.id, self.statement, self.variant = id, statement, variant
        self.design, self.scenario, self.initial = design, scenario, initial
        self.initial_state, self.measure = initial_state, measure
        if not (np.isfinite(float(horizon)) and float(horizon) > 0):
            raise ClaimError(f"{label}: horizon = {horizon!r} is out of range; valid: a finite number of seconds > 0")
        if int(samples) < (0 if initial.pins else 1):
            raise ClaimError(f"{label}: samples = {samples!r} is out of range; valid: >= 1 (>= 0 when the domain "
                             "pins initial conditions: the pins alone)")
        self.horizon, self.samples, self.refine = float(horizon), int(samples), tuple(refine)
        self.title, self.notes, self.source, self.strict = title, notes, source, strict
        self.shape = (1, 1)
        self.rtol, self.atol = 0.0, 0.0

    def label(self) -> str:
        return f"{self.id} ({self.variant})"
