"""derivations/quantified.py: the claims quantified over K1, and three properties the proof takes for granted.

Each claim's compiled sides (``Claim.evaluate``) are checked at hand-picked points against the residual computed
independently with numpy from the formulas (see the module docstring of derivations/quantified.py):

- under the printed alpha1 (12), V1_dot - (coupling of (13)) = -(Nb^T Nb - z1^T z1) sum_i z1_i (K1 z1)_i/den_i,
  den_i = Nb_i^2 - z1_i^2, whatever z2 and t; along (18) with J^T Lambda^-1 z1 the z2 terms cancel as well;
- the literal (20) changes V2_dot by -s z1^T K1 z1 Nb_y^2 [1/(Nb_psi^2 - z1_y^2) - 1/(Nb_y^2 - z1_y^2)];
- beta(a) - beta(b) = (|a|^2 - |b|^2)/(2 d1); |pinv(a) - pinv(b)| = |a - b|/(|a||b|), |pinv(a)| = 1/|a|.

Points stay at relative distance >= 1e-6 from the barrier, where double precision keeps ~10 digits of den_i, so
the stated tolerances (relative 1e-7 of the claim's own scale) are far above rounding.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sblf_tools.verify import Context, load_claims_file

ROOT = Path(__file__).resolve().parents[1]
QUANTIFIED = ROOT / "derivations" / "quantified.py"
NB = np.array([0.2, 1.0, np.pi / 4])  # the scenario's Nb1 = Nc1 - A0
K1_ISSUE = np.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.0], [0.0, 0.0, 1.0]])
REL = 1e-7  # agreement with the independent formula, relative to the claim's scale


@pytest.fixture(scope="module")
def ctx():
    return Context({})


@pytest.fixture(scope="module")
def claims(ctx):
    return {(c.id, c.variant): c for c in load_claims_file(QUANTIFIED, ctx)}


@pytest.fixture(scope="module")
def step_claims(ctx):
    out = {}
    for name in ("step1.py", "step2.py"):
        out.update({(c.id, c.variant): c for c in load_claims_file(ROOT / "derivations" / name, ctx)})
    return out


def _X(claim, **values):
    """Columns of domain points from per-variable arrays (n_var x N, or one vector broadcast)."""
    cols = [np.asarray(values[v.name], dtype=float) for v in claim.domain.variables]
    N = max(c.shape[1] if c.ndim == 2 else 1 for c in cols)
    return np.vstack([c if c.ndim == 2 else np.repeat(c.reshape(-1, 1), N, axis=1) for c in cols])


def _z1_points(rng, N, max_frac=1 - 1e-6):
    """z1 in the barrier box with |z1_i| <= max_frac Nb_i (half of them next to the barrier on some axis)."""
    r = rng.uniform(-1, 1, size=(3, N))
    near = rng.random((3, N)) < 0.3
    g = 10.0 ** rng.uniform(-6, -2, size=(3, N))
    r = np.where(near, np.sign(r) * (1 - g), r)
    return np.clip(r, -max_frac, max_frac) * NB[:, None]


def _bound_residual(z1, K1s):
    """Independent residual of (13)/(19) as inequalities: z1^T K1 z1 - (Nb^T Nb - z1^T z1) sum_i z1_i (K1 z1)_i/den_i
    (den_i = Nb_i^2 - z1_i^2), one K1 per column of z1."""
    out = np.empty(z1.shape[1])
    for n in range(z1.shape[1]):
        z, K = z1[:, n], K1s[n]
        den = NB**2 - z**2
        out[n] = z @ K @ z - den.sum() * np.sum(z * (K @ z) / den)
    return out


def _spd_factor(K1, eps=1e-3):
    L = np.linalg.cholesky(K1 - eps * np.eye(3))
    return np.array([L[0, 0], L[1, 0], L[1, 1], L[2, 0], L[2, 1], L[2, 2]])


def test_ids_variants_and_quantified_gains(claims):
    assert set(claims) == {
        ("eq13-bound-diagonal-K1", "minimal"), ("eq13-bound-spd-K1", "printed"), ("eq19-bound", "printed"),
        ("eq19-bound", "minimal"), ("eq20-literal", "printed"), ("eq34-beta-constant", "printed"),
        ("eq20-pinv-lipschitz", "printed"), ("eq13-spd-K1", "corrected"), ("eq19-spd-K1", "corrected"),
    }
    for key, gain in ((("eq13-bound-diagonal-K1", "minimal"), "k1"), (("eq13-bound-spd-K1", "printed"), "L"),
                      (("eq19-bound", "printed"), "L"), (("eq19-bound", "minimal"), "k1")):
        c = claims[key]
        assert gain in c.domain.names(), key
        assert c.notes and c.statement and c.title
        assert c.source == "derivations/quantified.py"  # set by the loader: the file that defines the claim
    # the issue's K1 is pinned exactly in the SPD claims
    pin = next(p for p in claims[("eq13-bound-spd-K1", "printed")].domain.pins if p.name.startswith("K1=[["))
    L = np.array([[pin.values["L"][0], 0, 0], [pin.values["L"][1], pin.values["L"][2], 0],
                  [pin.values["L"][3], pin.values["L"][4], pin.values["L"][5]]])
    np.testing.assert_allclose(L @ L.T + 1e-3 * np.eye(3), K1_ISSUE, rtol=0, atol=1e-14)


def test_diagonal_bound_margin_nonnegative_and_matches_formula(claims, rng):
    c = claims[("eq13-bound-diagonal-K1", "minimal")]
    N = 400
    z1 = _z1_points(rng, N)
    k = 10.0 ** rng.uniform(-2, 2, size=(3, N))
    X = _X(c, z1=z1, z2=rng.uniform(-5, 5, size=(3, N)), t=rng.uniform(0, 60, size=(1, N)), k1=k)
    ev = c.evaluate(X)
    r, viol, tol = c.residual(ev)
    expected = _bound_residual(z1, [np.diag(k[:, n]) for n in range(N)])
    assert np.all(expected <= 0.0)  # the analytic statement: K1 diagonal => V1_dot <= -z1^T K1 z1 + coupling
    np.testing.assert_array_less(np.abs(r[0] - expected), REL * ev["scale"][0] + 1e-12)
    assert np.all(viol <= tol)


def test_diagonal_bound_is_steps_minimal_eq13_at_K1_identity(claims, step_claims, rng):
    """At k = 1 the rebuilt alpha1(K1) is the design's: same sides as step1's eq13 (minimal) and step2's eq19."""
    N = 64
    z1, z2, t = _z1_points(rng, N), rng.uniform(-5, 5, size=(3, N)), rng.uniform(0, 60, size=(1, N))
    for mine, theirs in ((("eq13-bound-diagonal-K1", "minimal"), ("eq13", "minimal")),
                         (("eq19-bound", "minimal"), ("eq19", "minimal"))):
        a, b = claims[mine], step_claims[theirs]
        ea = a.evaluate(_X(a, z1=z1, z2=z2, t=t, k1=np.ones(3)))
        eb = b.evaluate(_X(b, z1=z1, z2=z2, t=t))
        for side in ("lhs", "rhs"):
            np.testing.assert_array_less(np.abs(ea[side] - eb[side]), REL * ea["scale"] + 1e-12)


@pytest.mark.parametrize("key", [("eq13-bound-spd-K1", "printed"), ("eq19-bound", "printed")])
def test_spd_bound_violated_at_the_issue_K1(claims, rng, key):
    c = claims[key]
    # z1_x (K1 z1)_x = z1_x (z1_x + 0.9 z1_y) < 0: a negative cross term divided by den_x
    z1 = np.array([[0.19, 0.2 * (1 - 1e-3), -0.15, 0.1], [-0.5, -0.5, 0.6, -0.3], [0.0, 0.3, -0.2, 0.0]])
    N = z1.shape[1]
    X = _X(c, z1=z1, z2=rng.uniform(-5, 5, size=(3, N)), t=rng.uniform(0, 60, size=(1, N)), L=_spd_factor(K1_ISSUE))
    ev = c.evaluate(X)
    r, viol, tol = c.residual(ev)
    expected = _bound_residual(z1, [K1_ISSUE] * N)
    np.testing.assert_array_less(np.abs(r[0] - expected), REL * ev["scale"][0] + 1e-12)
    assert np.all(expected > 0.5)
    assert np.all(viol > 1e3 * tol)
    # unbounded at the barrier: towards |z1_x| = Nb_x the violation grows like 1/(Nb_x^2 - z1_x^2)
    g = 10.0 ** -np.arange(2.0, 7.0)
    ray = np.vstack([NB[0] * (1 - g), np.full(g.size, -0.5), np.full(g.size, 0.3)])
    ev_ray = c.evaluate(_X(c, z1=ray, z2=np.ones(3), t=np.array([1.0]), L=_spd_factor(K1_ISSUE)))
    r_ray, _, _ = c.residual(ev_ray)
    np.testing.assert_array_less(np.abs(r_ray[0] - _bound_residual(ray, [K1_ISSUE] * g.size)),
                                 REL * ev_ray["scale"][0] + 1e-12)
    np.testing.assert_allclose(r_ray[0, 1:] / r_ray[0, :-1], 10.0, rtol=0.1)
    assert r_ray[0, -1] > 5e5  # 1e-6 from the x barrier
    # at K1 = I (pinned too) the same points satisfy it
    ev_I = c.evaluate(_X(c, z1=z1, z2=X[3:6], t=X[6:7], L=_spd_factor(np.eye(3))))
    _, viol_I, tol_I = c.residual(ev_I)
    assert np.all(viol_I <= tol_I)


def test_eq20_literal_residual_is_the_misread_denominator(claims, rng):
    c = claims[("eq20-literal", "printed")]
    nW = c.domain["W_hat"].size
    # |z1_y| below and above Nb_psi = pi/4 (where the literal denominator changes sign), and z2 = 0 (s = 0)
    z1 = np.array([[0.1, -0.15, 0.05, 0.1], [0.3, -0.7, 0.9, 0.5], [0.2, 0.4, -0.3, 0.2]])
    z2 = np.array([[0.5, -1.0, 2.0, 0.0], [1.0, 0.3, -0.4, 0.0], [-0.2, 0.8, 0.1, 0.0]])
    N = z1.shape[1]
    X = _X(c, z1=z1, z2=z2, t=rng.uniform(0, 60, size=(1, N)), W_hat=rng.uniform(-1, 1, size=(nW, N)),
           W_star=rng.uniform(-1, 1, size=(nW, N)))
    ev = c.evaluate(X, threads=1)
    r, viol, tol = c.residual(ev)
    s = (np.linalg.norm(z2, axis=0) > 0).astype(float)
    z1Kz1 = np.sum(z1**2, axis=0)  # the scenario's K1 = I
    y = z1[1]
    expected = -s * z1Kz1 * NB[1] ** 2 * (1 / (NB[2] ** 2 - y**2) - 1 / (NB[1] ** 2 - y**2))
    np.testing.assert_array_less(np.abs(r[0] - expected), REL * ev["scale"][0] + 1e-9)
    assert np.all(viol[0, :3] > 1e3 * tol[0, :3])
    assert viol[0, 3] <= tol[0, 3]  # z2 = 0: the pseudo-inverse term vanishes, (24) holds there
    assert expected[2] > 0 > expected[0]  # beyond |z1_y| = Nb_psi the term flips sign


def test_eq34_beta_depends_on_the_state(claims, rng):
    c = claims[("eq34-beta-constant", "printed")]
    N = 50
    a, b = rng.uniform(-5, 5, size=(3, N)), rng.uniform(-5, 5, size=(3, N))
    b[:, :5] = -a[:, :5]  # |a| = |b|: equal there
    d1 = 10.0 ** rng.uniform(-3, 0, size=(1, N))  # d1 <= 1: the state term is not lost in d1 |eps_bar|^2/2
    X = _X(c, z2_a=a, z2_b=b, d1=d1, eps_bar=rng.uniform(0, 100, size=(3, N)), omega_m=rng.uniform(0, 10, size=(3, N)))
    ev = c.evaluate(X)
    r, viol, tol = c.residual(ev)
    expected = (np.sum(a**2, axis=0) - np.sum(b**2, axis=0)) / (2 * d1[0])
    np.testing.assert_allclose(r[0], expected, rtol=1e-9, atol=1e-9 * np.max(ev["scale"]))
    assert np.all(viol[0, :5] <= tol[0, :5])
    assert np.all(viol[0, 5:] > tol[0, 5:])


def test_pinv_not_lipschitz_at_zero(claims, rng):
    c = claims[("eq20-pinv-lipschitz", "printed")]
    N = 40
    u = rng.normal(size=(3, N))
    a = u / np.linalg.norm(u, axis=0) * 10.0 ** rng.uniform(-9, -3.1, size=N)
    b = rng.uniform(-5e-4, 5e-4, size=(3, N))
    b[:, :10] = 0.0  # pinned z2_b = 0: |pinv(a) - pinv(0)| = |pinv(a)| = 1/|a|
    ev = c.evaluate(_X(c, z2_a=a, z2_b=b))
    r, viol, tol = c.residual(ev)
    na, nb, nab = np.linalg.norm(a, axis=0), np.linalg.norm(b, axis=0), np.linalg.norm(a - b, axis=0)
    # inversion: |pinv(a) - pinv(b)| = |a - b|/(|a||b|), the Lipschitz quotient 1/(|a||b|)
    lhs = np.where(nb > 0, nab / (na * np.where(nb > 0, nb, 1.0)), 1.0 / na)
    np.testing.assert_allclose(ev["lhs"][0], lhs, rtol=1e-9)
    np.testing.assert_allclose(ev["rhs"][0], 1e6 * nab, rtol=1e-12)
    should_fail = lhs > 1e6 * nab * (1 + 1e-6)
    assert should_fail[:10].all()  # |a| < 1e-3 and b = 0: 1/|a| > 1e6 |a|
    np.testing.assert_array_equal((viol[0] > tol[0]), should_fail)
    # growth rate: |pinv(z2)| = 1/|z2| on a ray towards 0
    rs = 10.0 ** -np.arange(3.0, 12.0)
    ray = np.outer([0.6, 0.0, 0.8], rs)
    ev_ray = c.evaluate(_X(c, z2_a=ray, z2_b=np.zeros(3)))
    np.testing.assert_allclose(ev_ray["lhs"][0] * rs, 1.0, rtol=1e-12)


@pytest.mark.parametrize("key", [("eq13-spd-K1", "corrected"), ("eq19-spd-K1", "corrected")])
def test_corrected_spd_identities_hold_where_the_printed_bound_fails(claims, rng, key):
    """At the issue's non-diagonal K1 (where the printed bounds fail, test above) the corrected (13)/(19) are
    identities: lhs - rhs vanishes to rounding at random points, and with a random SPD K1 too."""
    c = claims[key]
    N = 200
    z1 = _z1_points(rng, N)
    Ls = np.column_stack([_spd_factor(K1_ISSUE)] * (N // 2)
                         + [_spd_factor(A @ A.T + 0.5 * np.eye(3)) for A in rng.uniform(-1, 1, size=(N // 2, 3, 3))])
    X = _X(c, z1=z1, z2=rng.uniform(-5, 5, size=(3, N)), t=rng.uniform(0, 60, size=(1, N)), L=Ls)
    ev = c.evaluate(X)
    r, viol, tol = c.residual(ev)
    np.testing.assert_array_less(np.abs(r[0]), REL * ev["scale"][0] + 1e-12)
    # the identity is not vacuous: the two sides themselves are far from zero at most points
    assert np.median(np.abs(ev["scale"][0])) > 1e-2
