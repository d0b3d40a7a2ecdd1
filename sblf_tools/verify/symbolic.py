"""Exact provers on a claim's rational normal form: sign-evident representations, then sums of squares.

For each branch of the residual's choice tree (:mod:`rational`) and each component, the residual ``r = N/D``
is proved ``<= 0`` on the domain:

1. the sign of ``D``: its factors of odd multiplicity each get a certified sign (factors of even
   multiplicity are squares: ``N/D`` and ``N D'`` have the same sign wherever the claim's graph is defined,
   which by continuity suffices);
2. ``-sign(D) N >= 0`` by a sign-evident representation (:mod:`positivity`), else by a sum-of-squares
   certificate (:mod:`sos`);
3. a branch whose conditions contradict the domain (``-1 >= 0`` certified on it) needs nothing.

Facts: each variable's box sides ``x - lo``, ``hi - x`` (open barrier bounds included: the proof covers the
open box, a superset of the stated one), squares of variables, ``exp > 0``, ``sqrt >= 0`` with ``s^2 = a``, the
branch conditions and the domain's assumptions. The proof is over the domain's box with every atom (sin,
cos, exp, log of an argument) a free variable: a superset of the claim's domain.
"""

from __future__ import annotations

import time
from fractions import Fraction
from math import comb

import flint

from ..util.errors import NotExact, UnsupportedOp
from . import normal_form, positivity, quadratic, sos  # sos imports cvxpy lazily, on the first SDP
from .precise import flat_names
from .rational import branches, residual_tape

__all__ = ["prove_symbolic", "SIGN_EVIDENT", "SOS"]

SIGN_EVIDENT = "sign-evident normal form"
HANDELMAN = "Handelman representation (LP, exact)"
SOS = "sum of squares"
_METHODS = ["identically zero", SIGN_EVIDENT, "Handelman representation (LP, exact)", SOS]
HANDELMAN_COLUMNS = 6000  # LP columns: the LP is a cheap second try, not a search
MAX_INSTRUCTIONS = 60000  # larger graphs are not brought to normal form (the gcds grow with the graph)


def _fq(x: float):
    q = Fraction(float(x))
    return flint.fmpq(q.numerator, q.denominator)


def _vars_of(p) -> set:
    return {j for j, d in enumerate(p.degrees()) if d > 0}


class _VarsMemo:
    """_vars_of of the facts, computed once: degrees() of a polynomial in the 1542 variables of the NN claims
    costs ~0.4 ms, and ``relevant`` asks it of every fact for every component (14 s of eq31's 28 s)."""

    def __init__(self):
        self._sets: dict = {}

    def __call__(self, p) -> set:
        hit = self._sets.get(id(p))
        if hit is None or hit[0] is not p:
            hit = self._sets[id(p)] = (p, _vars_of(p))
        return hit[1]

    def known(self, p, variables: set):
        """Record the variables of a fact built from known generators (the box and atom facts); returns p."""
        self._sets[id(p)] = (p, variables)
        return p


class _Facts:
    """The known-sign factors and equalities of one branch, indexed by the variables they involve."""

    def __init__(self, ar, domain, branch, assume):
        ctx, g = ar.ctx, ar.gens
        self.ctx = ctx
        self.vars_of = _VarsMemo()
        self.nonneg: list = []
        self.equal: list = []
        self.labels: list = []
        self._sqrt: dict = {}
        lo = [_fq(v) for var in domain.variables for v in var.lo]
        hi = [_fq(v) for var in domain.variables for v in var.hi]
        names = flat_names(domain)
        self.quadratic: list = []  # (hi - x)(x - lo) >= 0: the box facts an SOS certificate multiplies
        for j in range(ar.n_vars):
            self._add(g[j] - lo[j], f"{names[j]} - ({lo[j]})", {j})
            self._add(hi[j] - g[j], f"({hi[j]}) - {names[j]}", {j})
            self._add(g[j] * g[j], f"{names[j]}^2", {j})
            self.quadratic.append(self.vars_of.known((hi[j] - g[j]) * (g[j] - lo[j]), {j}))
        for k, atom in enumerate(ar.atoms):
            u, j = g[ar.n_vars + k], ar.n_vars + k
            self._add(u * u, f"{atom.name}^2", {j})
            if atom.nonneg:
                self._add(u, f"{atom.name} ({atom.kind}) >= 0", {j})
            if atom.relation is not None:
                self.equal.append(atom.relation)
                if atom.kind == "sqrt":
                    self._sqrt[ar.n_vars + k] = atom.relation
        for poly, rel in branch.conditions:
            if rel in (">", ">="):
                self._add(poly, "branch condition")
            elif rel == "==":
                self.equal.append(poly)
        for n, d in assume:
            if not (n * d).is_constant():
                self._add(n * d, "domain assumption")

    def _add(self, p, label, variables: set | None = None):
        if not p.is_constant():
            if variables is not None:
                self.vars_of.known(p, variables)
            self.nonneg.append(p)
            self.labels.append(label)

    def sqrt_args(self) -> dict:
        """sqrt atom index -> its argument a (relation s^2 - a with a constant-1 denominator only)."""
        out = {}
        for j, rel in self._sqrt.items():
            d = rel.to_dict()
            e2 = [e for e in d if e[j] == 2]
            if len(e2) == 1 and sum(e2[0]) == 2 and d[e2[0]] == 1:
                out[j] = self.ctx.gens()[j] ** 2 - rel
        return out

    def sos_facts(self, variables: set) -> list:
        """For an SOS certificate: the quadratic box facts and the non-box facts (atoms, conditions, assumptions)
        within ``variables``; the linear sides and squares are implied and only enlarge the SDP."""
        out = [q for q in self.quadratic if self.vars_of(q) <= variables]
        out += [p for p, lab in zip(self.nonneg, self.labels)
                if self.vars_of(p) <= variables and not (lab.endswith("^2") or " - " in lab)]
        return out

    def relevant(self, variables: set):
        """The facts and equalities whose variables lie in ``variables`` (closed under the equalities that
        link new variables: a sqrt atom brings its argument's variables)."""
        vs = set(variables)
        eqs = []
        changed = True
        while changed:
            changed = False
            for h in self.equal:
                hv = self.vars_of(h)
                if hv & vs and not hv <= vs:
                    vs |= hv
                    changed = True
        eqs = [h for h in self.equal if self.vars_of(h) <= vs and self.vars_of(h) & vs]
        facts = [(p, lab) for p, lab in zip(self.nonneg, self.labels) if self.vars_of(p) <= vs]
        return facts, eqs


# The SOS policy of the claim being proved (one claim at a time per process, set by prove_symbolic): the solver,
# and for `sblf verify --recheck` the stored certificates, checked exactly in the order they were found instead
# of solving SDPs again
_SOS_POLICY = {"solver": "CLARABEL", "stored": None}
MAX_SOS_VARS = 14  # each fact adds a Gram block over these variables: 32 variables exhausted 24 GiB
MAX_SOS_BASIS = 120  # monomials of half degree: larger SDPs cost minutes and gigabytes


def _sos_size(target) -> int:
    n = sum(1 for d in target.degrees() if d > 0)
    return comb(n + (target.total_degree() + 1) // 2, n)


def _reduce_sqrt(p, atoms: dict):
    """p with every s^2 of a sqrt atom s (relation s^2 - a = 0, a a polynomial) replaced by a."""
    ctx = p.context()
    out = ctx.from_dict({})
    for e, c in p.to_dict().items():
        term = ctx.from_dict({tuple(k % 2 if j in atoms else k for j, k in enumerate(e)): c})
        for j, a in atoms.items():
            if e[j] >= 2:
                term = term * a ** (e[j] // 2)
        out += term
    return out


def _norm_atoms(facts: "_Facts") -> dict:
    """sqrt atom index -> the variables X of its argument when the argument is sum_{i in X} x_i^2 (a norm)."""
    out = {}
    for j, a in facts.sqrt_args().items():
        d = a.to_dict()
        xs = []
        for e, c in d.items():
            nz = [i for i, k in enumerate(e) if k]
            if c != 1 or len(nz) != 1 or e[nz[0]] != 2:
                break
            xs.append(nz[0])
        else:
            out[j] = xs
    return out


def _eliminate_norms(target, facts: "_Facts"):
    """target with every norm |x| = s whose vector x enters only through |x|^2 written in s alone: x_0^2 is
    replaced by s^2 - x_1^2 - ... until no x_i is left (valid on the domain, where s^2 = |x|^2). Returns the
    new target and the eliminated atoms, or (target, []) when no vector drops out."""
    ctx = target.context()
    g = ctx.gens()
    done = []
    for j, xs in _norm_atoms(facts).items():
        if not any(e[i] for e in target.to_dict() for i in xs):
            continue
        rest = g[j] ** 2 - sum((g[i] ** 2 for i in xs[1:]), ctx.from_dict({}))
        t = target
        for _ in range(64):  # each pass lowers the degree in x_0 by 2
            terms = t.to_dict()
            if not any(e[xs[0]] >= 2 for e in terms):
                break
            t = sum((ctx.from_dict({e[:xs[0]] + (e[xs[0]] - 2,) + e[xs[0] + 1:]: c}) * rest if e[xs[0]] >= 2
                     else ctx.from_dict({e: c}) for e, c in terms.items()), ctx.from_dict({}))
        if not any(e[i] for e in t.to_dict() for i in xs):
            target = t
            done.append(j)
    return target, done


def _squared(target, facts: "_Facts", bounds, names, seconds: float, use_sos: bool) -> dict | None:
    """target = B + C, C the terms with sqrt atoms: C >= 0 and C^2 - B^2 >= 0, or -C >= 0, B >= 0 and
    B^2 - C^2 >= 0 (then |C| <= B): each side sqrt-free after s^2 = a (squaring removes a product of roots)."""
    atoms = facts.sqrt_args()
    if not atoms or not any(e[j] for e in target.to_dict() for j in atoms):
        return None
    ctx = target.context()
    C = ctx.from_dict({e: c for e, c in target.to_dict().items() if any(e[j] for j in atoms)})
    B = target - C
    for sign in (1, -1):
        if not normal_form.evident(sign * C, bounds, names)["certified"]:
            continue
        parts = [_reduce_sqrt(C * C - B * B, atoms)] if sign > 0 else [B, _reduce_sqrt(B * B - C * C, atoms)]
        recs = []
        for q in parts:
            fs, eqs = facts.relevant(_vars_of(q))
            recs.append(_certify(q, fs, eqs, bounds, names, seconds, use_sos, owner=facts, squared=False))
            if not recs[-1]["certified"]:
                break
        else:
            return {"certified": True, "method": max((r["method"] for r in recs), key=_METHODS.index),
                    "squared": {"rule": "C >= 0, C^2 >= B^2" if sign > 0 else "C <= 0, B >= 0, B^2 >= C^2",
                                "parts": recs}}
    return None


def _certify(target, facts, eqs, bounds, names, seconds: float, use_sos: bool, *, owner=None,
             squared: bool = True) -> dict:
    """target >= 0: the normal form, then a Handelman LP, then (with sqrt atoms) squaring, then a sum of squares
    (each exact). ``owner``: the branch's _Facts (for the squaring rule and the SOS multipliers)."""
    facts_obj = owner
    if target.total_degree() <= 2:
        # a quadratic is decided completely (on R^n, a superset of the domain) before anything else: cheap at
        # any number of variables, and the normal form cannot see a completed square
        quad = quadratic.prove_quadratic(target, names)
        if quad is not None and quad["certified"]:
            return {**quad, "method": SOS}
    nf = normal_form.evident(target, bounds, names)
    if nf["certified"]:
        return {**nf, "method": SIGN_EVIDENT}
    tried = {SIGN_EVIDENT: nf.get("reason")}
    polys = [p for p, _ in facts]
    res = positivity.prove_nonnegative(target, polys, eqs, seconds=seconds, max_columns=HANDELMAN_COLUMNS)
    if res["certified"]:
        res["facts_used"] = sorted({facts[i][1] for c, e in res.get("products", []) for i, k in enumerate(e) if k})
        return {**res, "method": HANDELMAN, "tried": tried}
    tried[HANDELMAN] = res.get("reason")
    if squared and facts_obj is not None:
        reduced, gone = _eliminate_norms(target, facts_obj)
        if gone:
            fs2, eqs2 = facts_obj.relevant(_vars_of(reduced))
            eqs2 = [h for h in eqs2 if not any(h.degrees()[j] for j in gone)]
            red = _certify(reduced, fs2, eqs2, bounds, names, seconds, use_sos, owner=facts_obj, squared=False)
            if red["certified"]:
                return {**red, "eliminated": "vectors entering only through their norms, written in the norm",
                        "tried": tried}
            tried["norm elimination"] = red.get("reason")
        sq = _squared(target, facts_obj, bounds, names, seconds, use_sos)
        if sq is not None:
            return {**sq, "tried": tried}
    if use_sos:
        n_vars = sum(1 for d in target.degrees() if d > 0)
        if n_vars > MAX_SOS_VARS:
            tried[SOS] = f"not attempted: {n_vars} variables (limit {MAX_SOS_VARS})"
        elif _sos_size(target) > MAX_SOS_BASIS:
            tried[SOS] = f"not attempted: a half-degree basis of {_sos_size(target)} monomials (limit {MAX_SOS_BASIS})"
        else:
            sos_polys = (facts_obj.sos_facts(_vars_of(target) | {j for h in eqs for j in _vars_of(h)})
                         if facts_obj is not None else polys)
            sos_polys = [p for p in sos_polys if p.total_degree() <= target.total_degree()]
            small = _compact([target] + sos_polys + list(eqs), names)
            n_f = 1 + len(sos_polys)
            sres = _sos_call(small[0], small[1:n_f], small[n_f:], seconds)
            if sres["certified"]:
                return {**sres, "method": SOS, "tried": tried}
            tried[SOS] = sres.get("reason")
    return {"certified": False, "method": None, "tried": tried,
            "reason": "; ".join(f"{k}: {v}" for k, v in tried.items())[:400]}


def _compact(polys: list, names: list) -> list:
    """The polynomials in a context of only the variables they use (the SDP's monomial basis counts variables)."""
    used = sorted({j for p in polys for j in _vars_of(p)})
    ctx = flint.fmpq_mpoly_ctx.get(tuple(names[j] for j in used) or ("_",), "degrevlex")
    out = []
    for p in polys:
        d = {tuple(e[j] for j in used) if used else (0,): c for e, c in p.to_dict().items()}
        out.append(ctx.from_dict(d))
    return out


def _sos_call(p, nonneg, zero, seconds: float) -> dict:
    stored = _SOS_POLICY["stored"]
    if stored is None:
        return sos.prove_nonnegative(p, nonneg, zero, seconds=seconds, solver=_SOS_POLICY["solver"])
    if not stored:
        return {"certified": False, "reason": "recheck: no stored certificate left for this SOS step"}
    cert = stored.pop(0)
    ok = sos.check_certificate(cert, p, nonneg, zero)
    return {"certified": ok, "certificate": cert, "rechecked": True,
            **({} if ok else {"reason": "recheck: the stored certificate does not check exactly"})}


def stored_certificates(record: dict) -> list:
    """The SOS certificates of a proved claim's record, in the order the prover found them."""
    out = []

    def walk(x):
        if isinstance(x, dict):
            if x.get("method") == SOS and isinstance(x.get("certificate"), dict) \
                    and "equality_multipliers" in x["certificate"]:
                out.append(x["certificate"])
            for k, v in x.items():
                if k != "certificate":
                    walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(record)
    return out


def _bounds(ar, domain) -> dict:
    out = {}
    j = 0
    for var in domain.variables:
        for lo, hi in zip(var.lo, var.hi):
            out[j] = normal_form.Bounds(_fq(lo), _fq(hi))
            j += 1
    for k, atom in enumerate(ar.atoms):
        if atom.nonneg:
            out[ar.n_vars + k] = normal_form.Bounds(nonneg=True)
    return out


def _denominator_sign(den, bounds, names, facts_of, seconds: float) -> tuple[int | None, list]:
    """+1 / -1: the normal form of +-den, else the product of the certified signs of its odd-multiplicity factors."""
    if normal_form.evident(den, bounds, names)["certified"]:
        return 1, [{"factor": "the denominator", "sign": "+", "by": SIGN_EVIDENT}]
    if normal_form.evident(-den, bounds, names)["certified"]:
        return -1, [{"factor": "the denominator", "sign": "-", "by": SIGN_EVIDENT}]
    c, factors = den.factor()
    sign = 1 if c > 0 else -1
    records = []
    for f, mult in factors:
        if mult % 2 == 0:
            continue
        facts, eqs = facts_of(_vars_of(f))
        for sg in (1, -1):
            if normal_form.evident(sg * f, bounds, names)["certified"] or positivity.prove_nonnegative(
                    sg * f, [p for p, _ in facts], eqs, seconds=seconds, max_columns=HANDELMAN_COLUMNS)["certified"]:
                sign *= sg
                records.append({"factor": str(f)[:120], "sign": "+" if sg > 0 else "-"})
                break
        else:
            return None, records + [{"factor": str(f)[:120], "sign": None}]
    return sign, records


def _component(ar, facts: "_Facts", bounds: dict, names: list, r, seconds: float, use_sos: bool) -> dict:
    n, d = r
    if n.is_zero():
        return {"certified": True, "method": "identically zero"}
    if d.is_constant():
        sign, den_rec = (1 if d.leading_coefficient() > 0 else -1), []
    else:
        sign, den_rec = _denominator_sign(d, bounds, names, facts.relevant, seconds)
    if sign is None:
        return {"certified": False, "reason": f"no certified sign of the denominator factor {den_rec[-1]['factor'][:80]}",
                "denominator": den_rec}
    target = -n if sign > 0 else n
    fs, eqs = facts.relevant(_vars_of(target))
    res = _certify(target, fs, eqs, bounds, names, seconds, use_sos, owner=facts)
    res["denominator"] = den_rec
    res["numerator_degree"] = n.total_degree()
    res["numerator_terms"] = len(n.to_dict())
    return res


def _contradiction(polys: list) -> bool:
    """Two facts f, g >= 0 with f + lam g a negative constant for some lam > 0 (exact): the set is empty."""
    for i, f in enumerate(polys):
        lead = max(f.to_dict().items())
        for g in polys[i + 1:]:
            cg = g.to_dict().get(lead[0])
            if cg is None or cg == 0:
                continue
            lam = -lead[1] / cg
            if lam > 0:
                h = f + g * lam
                if h.is_constant() and not h.is_zero() and h.leading_coefficient() < 0:
                    return True
    return False


def _branch_empty(facts: _Facts, branch, seconds: float) -> bool:
    """The branch's conditions contradict the domain: a pair of facts (the common case: z2^T z2 <= 0 against the
    assumption z2^T z2 >= 1e-300), else -1 >= 0 certified by the Handelman LP."""
    if not branch.conditions:
        return False
    vs = set()
    for poly, _ in branch.conditions:
        vs |= _vars_of(poly)
    fs, eqs = facts.relevant(vs)
    polys = [p for p, _ in fs] + list(eqs) + [-h for h in eqs]
    if _contradiction(polys):
        return True
    minus_one = facts.ctx.from_dict({(0,) * facts.ctx.nvars(): -1})
    return positivity.prove_nonnegative(minus_one, [p for p, _ in fs], eqs, seconds=seconds,
                                        max_columns=HANDELMAN_COLUMNS)["certified"]


def _jsonable(x):
    """fmpz -> int, fmpq -> "p/q", recursively (the record goes to verification.json)."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, flint.fmpz):
        return int(x)
    if isinstance(x, flint.fmpq):
        return str(x)
    return x


def prove_symbolic(claim, constants=None, *, seconds: float = 30.0, use_sos: bool = True,
                   max_instructions: int = MAX_INSTRUCTIONS, solver: str = "CLARABEL", stored: list | None = None) -> dict:
    """The exact proof attempt of an inequality claim (module doc): ``proved`` True only if every component
    of every branch is certified exactly; ``method`` names the strongest prover used. ``stored``: SOS
    certificates of an earlier run (:func:`stored_certificates`), checked instead of solved (``--recheck``)."""
    _SOS_POLICY.update(solver=solver, stored=None if stored is None else list(stored))
    try:
        return _jsonable(_prove_symbolic(claim, constants, seconds, use_sos, max_instructions, solver))
    finally:
        _SOS_POLICY.update(solver="CLARABEL", stored=None)


def _prove_symbolic(claim, constants, seconds: float, use_sos: bool, max_instructions: int, solver: str) -> dict:
    t0 = time.perf_counter()
    out = {"proved": False, "method": SIGN_EVIDENT}
    n_instr = claim.function().n_instructions()
    if n_instr > max_instructions:
        return {**out, "attempted": False, "reason": f"not attempted: {n_instr} instructions (limit {max_instructions})"}
    names = flat_names(claim.domain)
    try:
        tape = residual_tape(claim)
        results, methods = [], set()
        for ar, br in branches(tape, names, constants):
            facts = _Facts(ar, claim.domain, br, br.outputs[1] if len(br.outputs) > 1 else [])
            bounds, all_names = _bounds(ar, claim.domain), ar.names
            if _branch_empty(facts, br, seconds):
                results.append({"branch": list(br.choices), "empty": True})
                continue
            for k, r in enumerate(br.outputs[0]):
                if time.perf_counter() - t0 > seconds:
                    return {**out, "attempted": True, "reason": f"time cap {seconds:g} s", "branches": results,
                            "seconds": round(time.perf_counter() - t0, 3)}
                res = _component(ar, facts, bounds, all_names, r, seconds, use_sos)
                res.update(branch=list(br.choices), component=k)
                results.append(res)
                if not res["certified"]:
                    return {**out, "attempted": True, "branches": results, "seconds": round(time.perf_counter() - t0, 3),
                            "reason": f"component {k}" + (f", branch {list(br.choices)}" if br.choices else "")
                                      + f": {res.get('reason', 'not certified')}"}
                methods.add(res.get("method"))
    except (UnsupportedOp, NotExact) as exc:
        return {**out, "attempted": False, "reason": f"no rational normal form: {exc}",
                "seconds": round(time.perf_counter() - t0, 3)}
    method = SOS if SOS in methods else SIGN_EVIDENT
    return {"proved": True, "attempted": True, "method": method, "branches": results,
            "covers": "the open box of the domain's variables (atoms sin, cos, exp, log as free variables)",
            "seconds": round(time.perf_counter() - t0, 3)}
