"""Exact sum-of-squares (SOS) certificates of polynomial nonnegativity on semialgebraic sets.

Certificate (Putinar's Positivstellensatz, M. Putinar, Indiana Univ. Math. J. 42 (1993) 969-984): on
K = {x : g_k(x) >= 0, h_j(x) = 0}, an identity p = s_0 + sum_k s_k g_k + sum_j l_j h_j with s_k = m_k^T G_k m_k,
G_k PSD, l_j arbitrary (all of total degree <= d) proves p >= 0 on K: every term is >= 0 (or = 0) there.

Search: a semidefinite program (cvxpy + Clarabel, SCS as fallback) for an *interior* point, maximise t with
G_k - t I PSD (t <= 1 and a trace cap keep it bounded), for p normalised to max |coefficient| 1.

Exactness (H. Peyrl & P. A. Parrilo, Theor. Comput. Sci. 409 (2008) 269-281): the numerical Gram matrices are rounded
to rationals of denominator 2^10 ... 2^40, projected orthogonally (Frobenius metric, exactly over Q) onto the affine
space of the coefficient-matching equations, and checked PSD exactly (LDL^T over Q, diagonal pivoting). The JSON
certificate is re-checked (:func:`check_certificate`: exact identity, exact PSD) before ``certified`` is True.

Singular Gram matrices (no interior point, e.g. Lagrange's identity |a|^2|b|^2 - (a.b)^2): (1) a plain SOS uses the
monomials of half the Newton polytope of p (B. Reznick, Duke Math. J. 45 (1978)) whose square can still be matched;
(2) facial reduction (Borwein & Wolkowicz 1981; Permenter & Parrilo 2018): each Gram matrix's numerical kernel is
rounded (RREF, small denominators), the block restricted exactly to its rational complement, G = V H V^T, and the
SDP solved again.
"""

from __future__ import annotations

import itertools
import time
import warnings
from fractions import Fraction

import numpy as np
import scipy.sparse as sparse
from flint import fmpq, fmpq_mat
from scipy.optimize import linprog

__all__ = ["prove_nonnegative", "check_certificate", "METHOD"]

METHOD = "sum of squares (Putinar), exact rational certificate"
DENOMINATORS = tuple(2 ** k for k in (10, 20, 30, 40))  # coarse first: snaps onto simple exact Gram matrices
MAX_REDUCTIONS = 4  # facial-reduction rounds; each removes >= 1 dimension, the tested faces need one
KERNEL_TOL = 1e-6  # kernel: eigenvalue < 1e-6 x the largest (O(1) for a normalised p; solver noise ~1e-9..1e-7)
KERNEL_DENOMINATOR = 64  # kernel RREF entries rounded to denominators <= 64: faces here come from rational zeros
TRACE_CAP = 1e3  # per basis monomial: a normalised p has Gram entries of order 1; the cap bounds unbounded faces
TRACE_WEIGHT = 1e-3  # second try: penalty on the mean Gram eigenvalue, against directions (c h q)^2 - (c h q^2) h
# that the free l_j leave unbounded; it costs at most 1e-3 of the margin t
SOLVER_EPS = 1e-8  # SCS tolerances: its default 1e-4 is too coarse to see a kernel
INFEASIBLE_MARGIN = 1e-4  # max t below -1e-4 (normalised p): no PSD Gram matrices; without a Slater point the
# solvers stop at t ~ -1e-5 on feasible problems (a*b^2 on {u = a^2 + b^2, a >= 0}), so the margin is wider


def _q(s) -> fmpq:
    """An exact rational from its "p/q" string (JSON) or a Fraction."""
    if not isinstance(s, (str, Fraction)):
        raise ValueError(f"not a rational string: {s!r}")
    s = Fraction(s)
    return fmpq(s.numerator, s.denominator)


def _monomials(n: int, deg: int) -> list:
    """Exponent tuples of total degree 0..deg (graded, then by combination order: deterministic)."""
    return [tuple(c.count(i) for i in range(n)) for k in range(max(deg, -1) + 1)
            for c in itertools.combinations_with_replacement(range(n), k)]


def _newton_basis(p, half: int) -> list:
    """Monomials m with 2m in the Newton polytope of p (Reznick 1978: no other monomial occurs in an SOS of p),
    then diagonal consistency: drop m while x^(2m) is neither a term of p nor a product of two other basis
    monomials (its diagonal Gram entry is then 0, so its whole row is 0)."""
    terms = {tuple(map(int, m)) for m in p.to_dict()}
    supp = np.array(sorted(terms), dtype=float)
    lo, hi = supp.min(0), supp.max(0)
    a_eq = np.vstack([supp.T, np.ones(len(supp))])
    basis = []
    for m in _monomials(p.context().nvars(), half):
        v = 2.0 * np.array(m)
        if np.all(v >= lo) and np.all(v <= hi) and linprog(
                np.zeros(len(supp)), A_eq=a_eq, b_eq=np.append(v, 1.0), bounds=(0, None), method="highs").status == 0:
            basis.append(m)
    while True:
        reach = terms | {tuple(a + b for a, b in zip(m1, m2)) for m1, m2 in itertools.combinations(basis, 2)}
        keep = [m for m in basis if tuple(2 * e for e in m) in reach]
        if len(keep) == len(basis):
            return basis
        basis = keep


def _matmul(a: list, b: list) -> list:
    """Exact product of list-of-rows matrices (FLINT fmpq_mat)."""
    if not a or not b or not b[0]:
        return [[] for _ in a]
    return (fmpq_mat(a) * fmpq_mat(b)).tolist()


def _setup(p, nonneg, zero, d: int, sos_only: bool):
    """Putinar's blocks at degree d: (label, multiplier g_k, monomial basis, V = identity) for s_0 and each s_k of
    degree <= d - deg g_k, and (label, h_j, monomials of l_j) for each l_j of degree <= d - deg h_j."""
    ctx = p.context()
    n = ctx.nvars()
    one = ctx.from_dict({(0,) * n: 1})
    if sos_only:
        mults, eqs = [("1", one, _newton_basis(p, d // 2))], []
    else:
        mults = [("1", one, _monomials(n, d // 2))] + [
            (str(g), g, _monomials(n, (d - int(g.total_degree())) // 2)) for g in nonneg if int(g.total_degree()) <= d]
        eqs = [(str(h), h, _monomials(n, d - int(h.total_degree()))) for h in zero if int(h.total_degree()) <= d]
    blocks = [{"label": lab, "g": g, "basis": b, "V": [[fmpq(int(i == j)) for j in range(len(b))]
                                                        for i in range(len(b))]} for lab, g, b in mults if b]
    return blocks, eqs


def _terms(f) -> dict:
    """{exponent tuple of ints: coefficient} of a polynomial."""
    return {tuple(map(int, m)): c for m, c in f.to_dict().items()}


def _system(p, blocks, eqs):
    """Coefficient matching, A z = b: p = sum_k sum_{i<=j} c_ij H_k[i,j] q_i q_j g_k + sum_j sum_b l_jb x^b h_j
    with q = V^T m (c_ij = 1 on the diagonal, 2 off it); weights w give the Frobenius metric of the H_k."""
    ctx = p.context()
    polys, weights, sizes = [], [], []
    for blk in blocks:
        basis, V = blk["basis"], blk["V"]
        r = len(V[0]) if V else 0
        sizes.append(r)
        q = [ctx.from_dict({basis[a]: V[a][i] for a in range(len(basis)) if V[a][i] != 0}) for i in range(r)]
        for i in range(r):
            for j in range(i, r):
                polys.append(q[i] * q[j] * blk["g"] * (1 if i == j else 2))
                weights.append(fmpq(1 if i == j else 2))
    for _, h, monos in eqs:
        polys.extend(ctx.from_dict({m: 1}) * h for m in monos)
        weights.extend(fmpq(1) for _ in monos)
    target, terms = _terms(p), [_terms(f) for f in polys]
    rows = sorted(set(target).union(*terms))
    index = {m: i for i, m in enumerate(rows)}
    entries = {(index[m], col): c for col, f in enumerate(terms) for m, c in f.items()}
    b = [target.get(m, fmpq(0)) for m in rows]
    reached = {i for i, _ in entries}
    unmatched = [rows[i] for i in range(len(rows)) if b[i] != 0 and i not in reached]
    return {"rows": rows, "entries": entries, "b": b, "w": weights, "sizes": sizes, "n": len(polys),
            "n_eq": len(polys) - sum(r * (r + 1) // 2 for r in sizes), "unmatched": unmatched}


def _projector(system):
    """Orthogonal projection onto {z : A z = b} in the metric sum w_i z_i^2, exactly over Q:
    z = z0 - W^-1 A_I^T (A_I W^-1 A_I^T)^-1 (A_I z0 - b_I), I an independent set of rows (pivots of A W^-1 A^T).
    A is sparse (a column touches the few monomials of q_i q_j g_k), so A W^-1 A^T is accumulated column by column."""
    m = len(system["rows"])
    by_col = {}
    for (i, j), c in system["entries"].items():
        by_col.setdefault(j, []).append((i, c))
    gram = fmpq_mat(m, m)
    for j, col in by_col.items():
        for i, c in col:
            for k, e in col:
                gram[i, k] += c * e / system["w"][j]
    reduced, rank = gram.rref()
    pivots = [next(j for j in range(m) if reduced[i, j] != 0) for i in range(rank)]
    pos = {i: n for n, i in enumerate(pivots)}
    m_i = fmpq_mat([[gram[i, k] for k in pivots] for i in pivots]) if pivots else None
    rows = [[] for _ in pivots]
    for (i, j), c in system["entries"].items():
        if i in pos:
            rows[pos[i]].append((j, c))

    def project(z0: list) -> list:
        if not pivots:
            return list(z0)
        r = fmpq_mat([[sum((c * z0[j] for j, c in row), fmpq(0)) - system["b"][i]] for row, i in zip(rows, pivots)])
        y = m_i.solve(r)
        z = list(z0)
        for j, col in by_col.items():
            z[j] -= sum((c * y[pos[i], 0] for i, c in col if i in pos), fmpq(0)) / system["w"][j]
        return z
    return project


def _solves(system, z: list) -> bool:
    """A z == b exactly (the projection lands on the affine space iff the equations are consistent)."""
    acc = [fmpq(0)] * len(system["rows"])
    for (i, j), c in system["entries"].items():
        acc[i] += c * z[j]
    return acc == system["b"]


def _unpack(z: list, sizes: list):
    """The Gram matrices H_k (lists of rows) and the equality-multiplier coefficients from z."""
    grams, pos = [], 0
    for r in sizes:
        H = [[fmpq(0)] * r for _ in range(r)]
        for i in range(r):
            for j in range(i, r):
                H[i][j] = H[j][i] = z[pos]
                pos += 1
        grams.append(H)
    return grams, z[pos:]


def _is_psd(M: list) -> bool:
    """Exact PSD test: symmetric Gaussian elimination (LDL^T) over Q with diagonal pivoting. M is PSD iff every
    Schur complement on a positive pivot is, and a block with no positive diagonal entry is PSD iff it is zero."""
    a = [list(row) for row in M]
    n = len(a)
    if any(len(row) != n for row in a) or any(a[i][j] != a[j][i] for i in range(n) for j in range(i)):
        return False
    active = list(range(n))
    while active:
        if any(a[i][i] < 0 for i in active):
            return False
        piv = next((i for i in active if a[i][i] > 0), None)
        if piv is None:
            return all(a[i][j] == 0 for i in active for j in active)
        active.remove(piv)
        for i in active:
            f = a[i][piv] / a[piv][piv]
            if f != 0:
                for j in active:
                    a[i][j] -= f * a[piv][j]
    return True


def _sdp(system, solvers, deadline, weight):
    """Interior point of the SOS feasible set: maximise t - weight * mean eigenvalue, H_k - t I PSD, t <= 1,
    sum tr H_k <= cap."""
    import cvxpy as cp  # lazy: cvxpy import costs ~1 s
    m, n = len(system["rows"]), system["n"]
    ij = list(system["entries"])
    A = sparse.csr_matrix(([float(system["entries"][k]) for k in ij], ([i for i, _ in ij], [j for _, j in ij])),
                          shape=(m, n))
    Hs = [cp.Variable((r, r), symmetric=True) if r else None for r in system["sizes"]]
    parts = [cp.vec(H, order="F")[[i + j * r for i in range(r) for j in range(i, r)]]
             for H, r in zip(Hs, system["sizes"]) if r]
    if system["n_eq"]:
        parts.append(cp.Variable(system["n_eq"]))
    t, mats, dim = cp.Variable(), [H for H in Hs if H is not None], sum(system["sizes"])
    trace = sum(cp.trace(H) for H in mats)
    cons = [A @ cp.hstack(parts) == np.array([float(v) for v in system["b"]]), t <= 1]
    cons += [H - t * np.eye(H.shape[0]) >> 0 for H in mats] + ([trace <= TRACE_CAP * dim] if mats else [])
    prob = cp.Problem(cp.Maximize(t - weight * trace / max(1, dim)), cons)
    info = {"solver": None, "status": "not solved", "seconds": 0.0,
            "size": {"blocks": system["sizes"], "unknowns": n, "equations": m}}
    _solve(cp, prob, solvers, deadline, info)
    if info["status"] not in ("optimal", "optimal_inaccurate"):
        return info, None, None
    info["margin"] = float(t.value)
    if t.value < -INFEASIBLE_MARGIN:
        info["status"] = "infeasible"
        return info, None, None
    z = np.concatenate([np.atleast_1d(part.value).ravel() for part in parts])
    return info, z, [np.zeros((0, 0)) if H is None else H.value for H in Hs]


def _solve(cp, prob, solvers, deadline, info):
    """The first solver that does not break down (SCS only when Clarabel raised), within the deadline."""
    for name in solvers:
        left = deadline - time.perf_counter()
        if left <= 0:
            info["status"] = "time limit"
            break
        opts = {"time_limit": left} if name == "CLARABEL" else \
            {"time_limit_secs": left, "eps_abs": SOLVER_EPS, "eps_rel": SOLVER_EPS} if name == "SCS" else {}
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():  # "solution may be inaccurate": the status says so, and rounding decides
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=name, **opts)
            status = prob.status
        except cp.error.SolverError as exc:
            status = f"solver error ({str(exc).splitlines()[0][:80]})"
        info.update(solver=name, status=status, seconds=info["seconds"] + time.perf_counter() - t0)
        if not status.startswith("solver error"):
            break


def _round(system, project, z_num):
    """Peyrl-Parrilo: round to 1/D, project exactly onto the affine space, check each Gram matrix PSD exactly."""
    if not np.all(np.isfinite(z_num)):
        return None, "the SDP solution is not finite"
    for D in DENOMINATORS:
        z = project([fmpq(int(round(v * D)), D) for v in z_num])
        grams, _ = _unpack(z, system["sizes"])
        bad = next((k for k, H in enumerate(grams) if not _is_psd(H)), None)
        if bad is None:
            return z, None
    return None, f"rounding failed: the projected Gram matrix of block {bad} is not PSD (denominators 2^10..2^40)"


def _rational_complement(K: np.ndarray) -> list:
    """Exact basis (r x (r-k), rows) of the orthogonal complement of the span of K's columns, after rounding the
    reduced row echelon form of K^T to small denominators."""
    R = K.T.copy()
    k, r = R.shape
    pivots = []
    for i in range(k):
        c = max((c for c in range(r) if c not in pivots), key=lambda c: abs(R[i, c]))
        R[i] /= R[i, c]
        for i2 in range(k):
            if i2 != i:
                R[i2] -= R[i2, c] * R[i]
        pivots.append(c)
    free = [c for c in range(r) if c not in pivots]
    W = [[fmpq(0)] * len(free) for _ in range(r)]
    for col, f in enumerate(free):
        W[f][col] = fmpq(1)
        for i, c in enumerate(pivots):
            W[c][col] = -_q(Fraction(float(R[i, f])).limit_denominator(KERNEL_DENOMINATOR))
    return W


def _reduce(blocks, grams_num) -> bool:
    """Facial reduction: restrict each block to the rounded complement of its numerical kernel (V <- V W)."""
    top = max([np.linalg.eigvalsh(H).max() for H in grams_num if H.size] or [0.0])
    changed = False
    for blk, H in zip(blocks, grams_num):
        if not H.size or top <= 0:
            continue
        w, U = np.linalg.eigh((H + H.T) / 2)
        K = U[:, w <= KERNEL_TOL * top]
        if K.shape[1]:
            blk["V"] = _matmul(blk["V"], _rational_complement(K))
            changed = True
    return changed


def _attempt(p, nonneg, zero, d, sos_only, solvers, deadline):
    """One degree and form (plain SOS or Putinar). First the most interior point (max t: the relative interior of
    the face, whose kernel is the one facial reduction needs), then, unless the SDP is infeasible, with a small
    trace penalty (it kills the unbounded directions the free l_j leave, which swamp the kernel)."""
    for weight in (0.0, TRACE_WEIGHT):
        found, info, why, infeasible = _faces(p, nonneg, zero, d, sos_only, solvers, deadline, weight)
        if found is not None or infeasible or time.perf_counter() >= deadline:
            break
    return found, info, why


def _faces(p, nonneg, zero, d, sos_only, solvers, deadline, weight):
    """Solve, round; on failure reduce the faces and solve again. (found, sdp info, reason, infeasible at once)."""
    blocks, eqs = _setup(p, nonneg, zero, d, sos_only)
    info, why, form = None, None, "SOS" if sos_only else "Putinar"
    for reductions in range(MAX_REDUCTIONS + 1):
        system = _system(p, blocks, eqs)
        at = f" at degree {d} ({form}" + (f" after {reductions} facial reduction(s)" if reductions else "")
        if system["unmatched"]:
            return None, info, f"SDP infeasible{at}: no term reaches {system['unmatched'][0]})", not reductions
        project = _projector(system)
        if not _solves(system, project([fmpq(0)] * system["n"])):
            return None, info, f"SDP infeasible{at}: the coefficient equations have no solution)", not reductions
        info, z_num, grams_num = _sdp(system, solvers, deadline, weight)
        info.update(reductions=reductions, trace_weight=weight)
        if z_num is None:
            margin = f", max t = {info['margin']:.3g} < 0" if "margin" in info else ""
            return None, info, f"SDP {info['status']}{at}{margin})", not reductions
        z, why = _round(system, project, z_num)
        if z is not None:
            return (blocks, eqs, system, z), info, None, False
        if not _reduce(blocks, grams_num):
            return None, info, f"{why}{at})", False
    return None, info, f"{why} at degree {d} ({form}, after {MAX_REDUCTIONS} facial reductions)", False


def _certificate(found, names, d, scale) -> dict:
    """JSON form: G_k = scale V H_k V^T over the monomial basis (zero rows dropped), l_j coefficients."""
    blocks, eqs, system, z = found
    grams, coeffs = _unpack(z, system["sizes"])
    out = {"variables": list(names), "degree": d, "blocks": [], "equality_multipliers": []}
    for blk, H in zip(blocks, grams):
        V, r = blk["V"], len(H)
        if not r:
            continue
        G = _matmul(_matmul(V, H), [list(col) for col in zip(*V)])
        keep = [a for a in range(len(G)) if any(G[a])]
        if keep:
            out["blocks"].append({"multiplier": blk["label"], "basis": [list(blk["basis"][a]) for a in keep],
                                  "gram": [[str(G[a][b] * scale) for b in keep] for a in keep]})
    pos = 0
    for label, _, monos in eqs:
        terms = [[list(m), str(c * scale)] for m, c in zip(monos, coeffs[pos:pos + len(monos)]) if c != 0]
        pos += len(monos)
        if terms:
            out["equality_multipliers"].append({"equality": label, "terms": terms})
    return out


def prove_nonnegative(p, nonneg=(), zero=(), *, degree=None, seconds=30.0, solver="CLARABEL") -> dict:
    """Certify p >= 0 on {g >= 0 for g in nonneg, h = 0 for h in zero} by an exact Putinar SOS certificate.

    p, nonneg, zero: python-flint ``fmpq_mpoly`` of one context. ``degree`` (even): the certificate's degree,
    default the smallest even number >= the degrees of p, g_k, h_j, then that + 2 if time allows. A plain SOS
    (Newton polytope basis) is tried first. Returns a JSON-serialisable dict (see the module docstring);
    ``certified`` is True only after :func:`check_certificate` passed on the returned certificate.
    """
    start = time.perf_counter()
    out = {"certified": False, "method": METHOD, "certificate": None, "sdp": None}

    def done(reason=None):
        out["seconds"] = round(time.perf_counter() - start, 3)
        if reason:
            out["reason"] = reason
        return out
    try:
        import cvxpy  # lazy: cvxpy import costs ~1 s
    except ImportError:
        return done("cvxpy not installed")
    solvers = [s for s in dict.fromkeys((solver, "SCS")) if s in cvxpy.installed_solvers()]
    if not solvers:
        return done(f"cvxpy not installed with the {solver} or SCS solver")
    nonneg, zero = tuple(nonneg), tuple(zero)
    if any(f.context() is not p.context() for f in nonneg + zero):
        raise ValueError("p, nonneg and zero must be polynomials of one fmpq_mpoly_ctx")
    names = [str(v) for v in p.context().names()]
    if p.is_zero():
        out["certificate"] = {"variables": names, "degree": 0, "blocks": [], "equality_multipliers": []}
        out["certified"] = check_certificate(out["certificate"], p, nonneg, zero)
        return done()
    top = int(max([p.total_degree()] + [f.total_degree() for f in nonneg + zero]))
    d0 = degree if degree is not None else 2 * ((top + 1) // 2)
    attempts = [(d0, True)] + ([(d0, False)] if nonneg or zero else [])
    if degree is None and (nonneg or zero):
        attempts.append((d0 + 2, False))
    scale = max(abs(c) for c in p.coeffs())
    reasons, deadline = [], start + seconds
    for d, sos_only in attempts:
        if time.perf_counter() >= deadline:
            reasons.append(f"time limit ({seconds} s) before degree {d}")
            break
        found, out["sdp"], why = _attempt(p / scale, nonneg, zero, d, sos_only, solvers, deadline)
        if found is not None:
            out["certificate"] = _certificate(found, names, d, scale)
            out["certified"] = check_certificate(out["certificate"], p, nonneg, zero)
            return done(None if out["certified"] else "internal: the exact re-check of the certificate failed")
        reasons.append(why)
    return done("; ".join(reasons))


def _poly(ctx, terms):
    """The polynomial sum c x^e over (e, c) pairs (repeated exponents add up)."""
    acc = {}
    for e, c in terms:
        acc[e] = acc.get(e, fmpq(0)) + c
    return ctx.from_dict(acc)


def _exponents(e, n: int) -> tuple:
    e = tuple(e)
    if len(e) != n or any(not isinstance(x, int) or isinstance(x, bool) or x < 0 for x in e):
        raise ValueError(f"bad exponent vector {e!r}")
    return e


def check_certificate(certificate: dict, p, nonneg=(), zero=()) -> bool:
    """Re-check a certificate from its JSON form, exactly: every Gram matrix PSD (LDL^T over Q), and
    sum_k m_k^T G_k m_k g_k + sum_j l_j h_j == p as polynomials over Q. The multipliers are taken from
    ``nonneg``/``zero`` (matched by their strings), never from the certificate. False on anything malformed."""
    try:
        ctx = p.context()
        n = ctx.nvars()
        if list(certificate["variables"]) != [str(v) for v in ctx.names()]:
            return False
        mults = {"1": ctx.from_dict({(0,) * n: 1}), **{str(g): g for g in nonneg}}
        eqs = {str(h): h for h in zero}
        total = ctx.from_dict({})
        for blk in certificate["blocks"]:
            basis = [_exponents(e, n) for e in blk["basis"]]
            G = [[_q(s) for s in row] for row in blk["gram"]]
            if len(G) != len(basis) or not _is_psd(G):
                return False
            gram = ((tuple(map(sum, zip(ma, mb))), G[a][b]) for a, ma in enumerate(basis) for b, mb in enumerate(basis))
            total += _poly(ctx, gram) * mults[blk["multiplier"]]
        for em in certificate["equality_multipliers"]:
            total += _poly(ctx, ((_exponents(e, n), _q(c)) for e, c in em["terms"])) * eqs[em["equality"]]
        return total == p
    except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError, AttributeError, OverflowError):
        return False
