"""derivations/implemented.py: what the regularised pseudo-inverse z2/(|z2|^2 + delta) costs in (24) and (34).

Verdicts: the few-variable claims (s_delta in z2 alone, R_delta and the z1 part of (34) in z1 and z2 or
q = |z2|^2) are proved by the exact provers. Numbers: the claims' compiled sides are compared with the formulas
evaluated independently with numpy, s_delta = |z2|^2/(|z2|^2 + delta), R_delta = delta/(|z2|^2 + delta) B,
B = z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2); and along the full closed loop the implemented law's V2_dot minus
the exact-inverse law's V2_dot (adaptive.py's eq24, corrected) is R_delta at random z2 != 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sblf_tools.paper.config import resolve
from sblf_tools.verify import Context, Settings, load_claims_file, verify_claim

ROOT = Path(__file__).resolve().parents[1]
IMPLEMENTED = ROOT / "derivations" / "implemented.py"
ADAPTIVE = ROOT / "derivations" / "adaptive.py"
# the scenario's Nb1 = Nc1 - A0 ~ (0.2, 1, pi/4), as computed (Nb_x is 0.2 - 2 ulp): next to the barrier the
# gap Nb_i - z1_i depends on the last bits
NB = np.asarray(resolve({})[1].Nb, dtype=float)
DELTA = 1e-6  # pinv.delta, (m/s)^2
K1 = np.eye(3)


@pytest.fixture(scope="module")
def ctx():
    return Context({}, settings=Settings(samples_log2=9, shell_log2=7, pin_n=32, starts=2, trajectory=False,
                                         deep_samples=16))


@pytest.fixture(scope="module")
def claims(ctx):
    return {(c.id, c.variant): c for c in load_claims_file(IMPLEMENTED, ctx)}


def _B(z1):
    """The barrier damping z1^T K1 z1 sum_i Nb_i^2/(Nb_i^2 - z1_i^2), one column of z1 per point (the gap as
    (Nb_i - z1_i)(Nb_i + z1_i): full relative accuracy next to the barrier)."""
    gap = (NB[:, None] - z1) * (NB[:, None] + z1)
    return np.einsum("in,ij,jn->n", z1, K1, z1) * np.sum(NB[:, None] ** 2 / gap, axis=0)


def _z2_points(rng, N, lo=-5.0, hi=1.0):
    """z2 with |z2| log-uniform in [10^lo, 10^hi] m/s, random directions (|z2|^2 on both sides of delta)."""
    u = rng.normal(size=(3, N))
    return u / np.linalg.norm(u, axis=0) * 10.0 ** rng.uniform(lo, hi, size=N)


def _z1_points(rng, N, max_frac=1 - 1e-6):
    r = rng.uniform(-1, 1, size=(3, N))
    near = rng.random((3, N)) < 0.3
    g = 10.0 ** rng.uniform(-6, -2, size=(3, N))
    r = np.where(near, np.sign(r) * (1 - g), r)
    return np.clip(r, -max_frac, max_frac) * NB[:, None]


def test_the_claims_use_the_scenarios_delta(ctx, claims):
    assert ctx.scenario.pinv_mode == "regularised" and ctx.scenario.pinv_delta == DELTA
    for key in (("eq25-impl-s", "printed"), ("eq24-impl-cost", "corrected"), ("eq34-impl-far-z1", "corrected")):
        assert "pinv.delta = 1e-06" in claims[key].notes


@pytest.mark.parametrize("cid, variant, method", [
    ("eq25-impl-s", "printed", "exact zero test"),
    ("eq25-impl-half", "printed", "sign-evident normal form"),
    ("eq25-impl-below", "printed", "sign-evident normal form"),
    ("eq24-impl-cost-bound", "corrected", "sign-evident normal form"),
    ("eq34-impl-cost-1pct", "corrected", "sign-evident normal form"),
])
def test_verdicts(ctx, claims, cid, variant, method):
    res = verify_claim(claims[(cid, variant)], ctx)
    assert res.verdict == "proved", (cid, res.decided_by)
    assert res.counterexample is None
    assert res.proof["method"] == method


def test_s_delta_against_numpy(rng, claims):
    c = claims[("eq25-impl-s", "printed")]
    z2 = np.hstack([_z2_points(rng, 200), np.zeros((3, 1))])
    ev = c.evaluate(z2)
    n2 = np.sum(z2**2, axis=0)
    expected = n2 / (n2 + DELTA)
    assert np.allclose(ev["lhs"].ravel(), expected, rtol=1e-14, atol=1e-300)
    assert np.allclose(ev["rhs"].ravel(), expected, rtol=1e-14, atol=1e-300)
    # s_delta >= 1/2 exactly where |z2| >= sqrt(delta) = 1e-3 m/s
    assert np.array_equal(ev["lhs"].ravel() >= 0.5, n2 >= DELTA)


def test_residual_bound_against_numpy(rng, claims):
    c = claims[("eq24-impl-cost-bound", "corrected")]
    N = 300
    z1, z2 = _z1_points(rng, N), _z2_points(rng, N)
    ev = c.evaluate(np.vstack([z1, z2]))
    n2 = np.sum(z2**2, axis=0)
    B = _B(z1)
    R = DELTA / (n2 + DELTA) * B
    # the claim forms 1 - s_delta, which cancels for |z2|^2 >> delta: absolute error ~1e-16 of B
    assert np.all(np.abs(ev["lhs"].ravel() - R) <= 1e-12 * R + 1e-13 * B)
    assert np.all(ev["lhs"].ravel() <= ev["rhs"].ravel())
    far = n2 >= 1e-4  # |z2| >= 1e-2 m/s: at most 1 % of B (sharp: 1/101)
    assert far.any() and np.all(R[far] <= B[far] / 101 * (1 + 1e-12))


def test_closed_loop_cost_against_the_exact_inverse(rng, ctx, claims):
    """V2_dot(implemented) - V2_dot(exact inverse) = delta/(|z2|^2 + delta) B at the same state, z2 != 0."""
    impl = claims[("eq24-impl-cost", "corrected")]
    exact = next(c for c in load_claims_file(ADAPTIVE, ctx) if c.id == "eq24" and c.variant == "corrected")
    assert [(v.name, v.size) for v in impl.domain.variables] == [(v.name, v.size) for v in exact.domain.variables]
    N = 64
    z1, z2 = _z1_points(rng, N, max_frac=0.999), _z2_points(rng, N, lo=-4.0, hi=0.5)
    t = rng.uniform(0.0, 20 * np.pi, size=(1, N))
    nW = impl.domain["W_hat"].size
    W_hat, W_star = rng.uniform(-1, 1, size=(nW, N)), rng.uniform(-1, 1, size=(nW, N))
    X = np.vstack([z1, z2, t, W_hat, W_star])
    ev_i, ev_e = impl.evaluate(X), exact.evaluate(X)
    R = DELTA / (np.sum(z2**2, axis=0) + DELTA) * _B(z1)
    diff = ev_i["lhs"].ravel() - ev_e["lhs"].ravel()
    tol = 1e-9 * (ev_i["scale"].ravel() + ev_e["scale"].ravel())
    assert np.all(np.abs(diff - R) <= tol), np.max(np.abs(diff - R) / tol)
    # the identity itself: lhs = rhs within the claim's tolerance
    assert np.all(np.abs(ev_i["lhs"] - ev_i["rhs"]) <= impl.atol + impl.rtol * ev_i["scale"])
    # R_delta is visible (well above the tolerance) where |z2|^2 is not >> delta
    assert np.any((R > 1e3 * tol) & (np.sum(z2**2, axis=0) < 1e-4))
