"""Generated claims of adaptive (RBF network) designs: Theorem 3.2 instead of the trivial Step-2 identity (issue 19).

For a learning network the generated Step 2 (``V2dot``) is V2 = V1 + 1/2 z2^T M z2 + 1/2 sum_i W~_i^T Gamma_i^-1 W~_i
(eq. (23)) along the closed loop AND the declared update law, with the approximation error eps = f - W*^T S and the
sigma-modification as named terms (exact), in place of the identity "V2_dot = ... + z2^T (tau - tau_model)" (V2
without the weight term) that held for any tau; then the completion of squares (``sigma-squares``), the combining step and the chain
``V-adaptive-bound``; the eps-dependent step (``V-adaptive-uub``) carries its obstacle. Independent checks: update
laws that are deliberately wrong (sign flipped, rate doubled, the S(Z) z2 term missing) must be refuted with a
counterexample, by the exact verifier and through ``sblf verify --design`` on a copy of a shipped design.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import casadi as ca
import pytest

import sblf_tools.verify as V
from sblf_tools.design.declaration import (
    Declaration,
    Law,
    Network,
    Simulation,
    check_declaration,
    make_plant,
    make_reference,
)
from sblf_tools.design.declared import declared_scenario
from sblf_tools.design.derive import derive
from sblf_tools.model.constraint import symmetric
from sblf_tools.verify.chains import Chain
from sblf_tools.verify.constants import design_constants
from sblf_tools.verify.engine import verify_claims
from sblf_tools.verify.generated import ADAPTIVE_IDS, EPS_OBSTACLE, design_claims

ROOT = Path(__file__).resolve().parents[1]
LINKS = ("V2dot", "sigma-squares", "V-adaptive-combine")


def _decl(law_kind="adaptive-rbf", adapt=True):
    """x1_dot = x2, x2_dot = -x1 - 0.5 x2 + u, 8 nodes (dyadic numbers: exact constant folding)."""
    x1, x2, t = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t")
    plant = make_plant(eta=x1, v=x2, t=t, J=1, M=1, n=x1 + 0.5 * x2, name="scalar-nn-test", axis_names=("x1",))
    net = Network(nodes=(8,), width=1.0, gamma=(2.0,), sigma=(0.125,), centre_box=(1, 1, 1, 1), adapt=adapt) \
        if law_kind == "adaptive-rbf" else None
    return check_declaration(Declaration(
        name="scalar-nn-test", plant=plant, reference=make_reference(t, 0.25 * ca.sin(t)), constraint=symmetric(0.25),
        barrier="sblf", law=Law(kind=law_kind, K1=2.0, K2=4.0, network=net),
        sim=Simulation(t_final=2.0, dt=0.002, eta0=(0.125,), v0=(0.0,)), variant="adaptive"))


def _claims(decl, W_dot=None):
    d = derive(decl, parametric=True)
    if W_dot is not None:
        d = dataclasses.replace(d, W_dot=W_dot(d))
    return d, design_claims(d, declared_scenario(decl), horizon=2.0, ic_samples=2)


def _verify(d, claims, ids):
    ctx = V.Context(settings=V.Settings(samples_log2=9, shell_log2=7, starts=2, trajectory=False))
    ctx._constants = design_constants([d])
    picked = [c for c in claims if c.id in ids]
    return {r.claim.id: r for r in verify_claims(picked, ctx)}


def test_adaptive_variant_gets_theorem_3_2_claims_and_not_the_trivial_v2dot():
    d, claims = _claims(_decl())
    ids = [c.id for c in claims]
    assert set(ADAPTIVE_IDS) <= set(ids) and ids.count("V2dot") == 1
    by = {c.id: c for c in claims}
    # the Step-2 identity is eq. (24) corrected: the weight error and eps named, the declared tau nowhere on the right
    v2 = by["V2dot"]
    assert r"\tilde W" in v2.statement and r"\varepsilon(Z)" in v2.statement and "tau_{model}" not in v2.statement
    chain = by["V-adaptive-bound"]
    assert isinstance(chain, Chain)
    assert [(lk.id, lk.role) for lk in chain.links] == [("V2dot", "link"), ("sigma-squares", "link"),
                                                        ("V-adaptive-combine", "combine")]
    assert by["V2dot"].kind == "identity" and by["V-adaptive-combine"].kind == "identity"
    assert by["sigma-squares"].kind == "inequality" and by["V-adaptive-uub"].kind == "inequality"
    assert by["V-adaptive-uub"].obstacle == EPS_OBSTACLE
    assert all(not c.obstacle for c in claims if c.id in LINKS)
    # the domain holds the unknown ideal weights, as many as the network's weights
    assert by["V2dot"].domain["W_star"].size == d.W.shape[0] == 8
    for c in claims:
        assert getattr(c, "design_of", None) is d  # run_verify reads the constants of every item, chains included


def test_theorem_3_2_identity_and_chain_are_proved_exactly():
    d, claims = _claims(_decl())
    r = _verify(d, claims, (*LINKS, "V-adaptive-bound"))
    assert r["V2dot"].verdict == "proved"
    assert r["V2dot"].asdict()["proof"]["certificate"] == "exact"
    assert r["V-adaptive-combine"].verdict == "proved"
    assert r["sigma-squares"].verdict == "proved"
    rec = r["V-adaptive-bound"].asdict()
    assert rec["verdict"] == "proved" and [lk["verdict"] for lk in rec["proof"]["chain"]] == ["proved"] * 3


WRONG_LAWS = {
    "sign flipped": lambda d: -d.W_dot,
    "rate doubled": lambda d: 2 * d.W_dot,
    # W_hat_dot = -Gamma sigma W_hat: the leakage alone, the S(Z) z2 term that cancels z2^T W~^T S missing
    "S z2 term missing": lambda d: -(2.0 * 0.125) * d.W,  # gamma sigma W_hat with the declared gamma = 2, sigma = 1/8
}


@pytest.mark.parametrize("label", list(WRONG_LAWS))
def test_wrong_update_law_is_refuted_with_a_counterexample(label):
    d, claims = _claims(_decl(), W_dot=WRONG_LAWS[label])
    r = _verify(d, claims, (*LINKS, "V-adaptive-bound"))
    res = r["V2dot"]
    assert res.verdict == "refuted", (label, res.asdict()["decided_by"])
    assert res.asdict()["counterexample"] is not None
    assert r["V-adaptive-bound"].verdict == "refuted"
    assert r["sigma-squares"].verdict == "proved" and r["V-adaptive-combine"].verdict == "proved"  # law-free steps


def test_frozen_network_keeps_a_v2dot_with_the_named_network_error():
    d, claims = _claims(_decl(adapt=False))
    ids = [c.id for c in claims]
    assert "V2dot" in ids and not set(ADAPTIVE_IDS) & set(ids)
    c = next(c for c in claims if c.id == "V2dot")
    assert r"\varepsilon_0" in c.statement
    assert _verify(d, claims, ("V2dot",))["V2dot"].verdict == "proved"


def test_model_based_v2dot_is_unchanged():
    d, claims = _claims(_decl(law_kind="model-based"))
    c = next(c for c in claims if c.id == "V2dot")
    assert c.statement == r"\dot V_2 = -z_1^T K_1 z_1 - z_2^T K_2 z_2"
    assert not set(ADAPTIVE_IDS) & {c.id for c in claims}
    assert _verify(d, claims, ("V2dot",))["V2dot"].verdict == "proved"


FLIP = '''

# --- deliberately wrong (test): the update law with its sign flipped, W_hat_dot = +Gamma (S z2 + sigma W_hat) ---
import importlib

_derive = importlib.import_module("sblf_tools.design.derive")
_right_law = getattr(_derive._adaptive_law, "__wrapped__", _derive._adaptive_law)


def _flipped_law(*args, **kwargs):
    nn = _right_law(*args, **kwargs)
    nn.W_dot = -nn.W_dot
    return nn


_flipped_law.__wrapped__ = _right_law
_derive._adaptive_law = _flipped_law
'''


def _cli_verify(design_file: Path, out: Path) -> dict:
    res = subprocess.run([sys.executable, "-m", "sblf_tools", "verify", "--design", str(design_file), "--variant",
                          "adaptive", "--claims", "V-adaptive-bound", "--samples-log2", "9", "--starts", "2",
                          "--workers", "1", "--quiet", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return {c["id"]: c for c in json.loads((out / "verification.json").read_text())["claims"]}


def test_cli_shipped_scalar_design_proves_the_adaptive_chain_and_a_flipped_law_is_refuted(tmp_path):
    """``sblf verify --design``: the shipped designs/scalar.py proves V2dot (exact) and the chain; a copy whose
    update law has its sign flipped is refuted, with the counterexample in the record."""
    good = _cli_verify(ROOT / "designs" / "scalar.py", tmp_path / "good")
    assert set(good) == {*LINKS, "V-adaptive-bound"}  # a selected chain brings its links
    assert good["V2dot"]["verdict"] == "proved" and good["V2dot"]["proof"]["certificate"] == "exact"
    assert good["V-adaptive-bound"]["verdict"] == "proved"
    wrong = tmp_path / "scalar-flipped-law.py"
    wrong.write_text((ROOT / "designs" / "scalar.py").read_text() + FLIP)
    bad = _cli_verify(wrong, tmp_path / "bad")
    assert bad["V2dot"]["verdict"] == "refuted" and bad["V2dot"]["counterexample"] is not None
    assert bad["V-adaptive-bound"]["verdict"] == "refuted"
    assert bad["sigma-squares"]["verdict"] == "proved"


@pytest.mark.slow
def test_cli_two_link_adaptive_variant_proves_theorem_3_2_identity(tmp_path):
    """The 2-link arm: 128 weights, a configuration-dependent M (M_dot term in f)."""
    good = _cli_verify(ROOT / "designs" / "two-link-manipulator.py", tmp_path / "arm")
    assert good["V2dot"]["verdict"] == "proved" and good["V-adaptive-bound"]["verdict"] == "proved"
