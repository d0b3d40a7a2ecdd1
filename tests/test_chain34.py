"""derivations/chain34.py: the corrected (34) as a chain of its links and one combining step (issue 19).

The combining step is proved exactly by the Handelman LP (a Farkas certificate over the links' conclusions and
their products with d1's range and the branch condition of alpha's min), without the upper box sides of the
abstract quantities (so the certificate holds for their every magnitude, e.g. next to the barrier); alpha 10 %
above the min makes it false (a point where it fails), not provable, and the verifier refutes it. The eigenvalue and V1 links are proved;
the chain names its links in order with the combining step last; the substitution of the combining step's
domain is exactly the links' conclusions (each conclusion evaluates to its slack).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sblf_tools.verify import Chain, Context, Settings, load_claims_file, verify_claim
from sblf_tools.verify.symbolic import prove_symbolic

ROOT = Path(__file__).resolve().parents[1]
CHAIN34 = ROOT / "derivations" / "chain34.py"
HANDELMAN = "Handelman representation (LP, exact)"
SIGN_EVIDENT = "sign-evident normal form"


def _module():
    spec = importlib.util.spec_from_file_location("chain34_under_test", CHAIN34)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def ctx():
    return Context({}, settings=Settings(samples_log2=8, shell_log2=6, pin_n=16, starts=1, trajectory=False,
                                         deep_samples=8))


@pytest.fixture(scope="module")
def claims(ctx):
    return {(c.id, c.variant): c for c in load_claims_file(CHAIN34, ctx)}


@pytest.fixture(scope="module")
def mod():
    return _module()


@pytest.fixture(scope="module")
def eig(claims, mod, ctx):
    M = np.asarray(ctx.design("sblf-nn", "corrected", pinv_mode="exact").vessel.M, dtype=float)
    return mod.eig_bounds(M), M


def test_chain_structure(claims):
    ch = claims[("eq34-chain", "corrected")]
    assert isinstance(ch, Chain)
    keys = [(lk.id, lk.variant, lk.role) for lk in ch.links]
    assert keys[-1] == ("eq34-chain-combine", "corrected", "combine")
    for need in [("eq24", "corrected"), ("eq25", "printed"), ("eq29", "corrected"), ("eq30", "corrected"),
                 ("lemma3.1-axis", "printed"), ("eq33-cs", "printed"), ("eq33-young", "printed"),
                 ("eq31", "printed"), ("eq32", "corrected"), ("eq34-chain-eigK2", "printed"),
                 ("eq34-chain-eigM", "printed"), ("eq34-chain-v1", "printed")]:
        assert need in [(i, v) for i, v, _ in keys], need
    assert "z2 != 0" in ch.notes and "z2 = 0" in ch.notes
    assert "eps_bar" in ch.obstacle and "omega_im" in ch.obstacle


def test_eigen_bounds_bracket_the_spectrum(eig):
    (lo, hi), M = eig
    ev = np.linalg.eigvalsh(M)
    assert lo < ev.min() and hi > ev.max() and hi - ev.max() < 1e-4 and ev.min() - lo < 1e-4


def test_substitution_is_the_links_conclusions(claims, mod, ctx, eig):
    """Each link's conclusion, written in the quantities, is its slack on the substituted domain (so slack >= 0
    is the link); the others are the domain's assumptions."""
    (lo, hi), _ = eig
    dom, lhs, rhs, scale, info = mod.combine_parts(ctx.scenario, lo, hi)
    rng = np.random.default_rng(7)
    X = rng.uniform(0.1, 3.0, size=(dom.size, 20))
    names = {v.name: v for v in dom.variables}
    n_slack = 0
    for what, expr, slack in info["conclusions"]:
        if slack is None:
            assert any(ca.is_equal(ca.SX(expr), ca.SX(a)) for a in dom.assume), what
            continue
        n_slack += 1
        f = ca.Function("f", [dom.x], [dom.apply(expr) - slack.symbol])
        assert names[slack.name] is slack
        vals = np.asarray(f(X)).ravel()
        assert np.max(np.abs(vals)) < 1e-9, what
    assert n_slack >= 20


def test_combine_proved_exactly_without_upper_sides(claims):
    c = claims[("eq34-chain-combine", "corrected")]
    res = prove_symbolic(c, None, seconds=60, use_sos=False)
    assert res["proved"] is True
    assert res["method"] in (SIGN_EVIDENT, HANDELMAN)  # the record's method: the strongest prover used, not SOS
    comps = [b for b in res["branches"] if not b.get("empty")]
    assert len(comps) == 2  # the two branches of alpha's min, each a certified component
    for b in comps:
        assert b["method"] in (HANDELMAN, SIGN_EVIDENT)
        # box sides used: only lower sides (the links' conclusions, V1_i >= 0, U_i >= 0) and d1's range
        uppers = [f for f in b.get("facts_used", []) if f.startswith("(") and not f.endswith(" - e")]
        assert not uppers, uppers
    assert any(b["method"] == HANDELMAN for b in comps)


def test_combine_alpha_ten_percent_larger_fails(mod, ctx, eig):
    (lo, hi), _ = eig
    c = mod.combine_claim(ctx.scenario, lo, hi, alpha_factor=1.1)
    # a point of the domain where it is false: U_x = 1, everything else 0 (links tight), d1 = 1 (e = 1)
    x = np.zeros(c.domain.size)
    offs, i = {}, 0
    for v in c.domain.variables:
        offs[v.name] = i
        i += v.size
    x[offs["U_x"]] = 1.0
    x[offs["e"]] = 1.0
    out = c.function()(x)
    lhs, rhs, assume = float(out[0]), float(out[1]), np.asarray(out[3]).ravel()
    assert np.all(assume >= 0)
    assert lhs - rhs == pytest.approx(0.05 * 1e-3, rel=1e-6)  # (1.1 - 1) alpha U_x/2 with alpha = sigma gamma
    res = prove_symbolic(c, None, seconds=60, use_sos=False)
    assert res["proved"] is False
    # and the verifier refutes it (the pin "links tight, only U" reaches the alpha = sigma_i gamma_i edge)
    r = verify_claim(c, ctx).asdict()
    assert r["verdict"] == "refuted", r.get("reason")


def test_combine_verified_proved(claims, ctx):
    r = verify_claim(claims[("eq34-chain-combine", "corrected")], ctx).asdict()
    assert r["verdict"] == "proved", r.get("reason")
    assert r["proof"]["method"] in (SIGN_EVIDENT, HANDELMAN)


@pytest.mark.parametrize("cid", ["eq34-chain-eigK2", "eq34-chain-eigM", "eq34-chain-v1"])
def test_links_proved(claims, ctx, cid):
    r = verify_claim(claims[(cid, "printed")], ctx).asdict()
    assert r["verdict"] == "proved", (cid, r.get("reason"))
