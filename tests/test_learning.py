"""Learning diagnostics (sblf_tools.studies.learning): the replay against an independent numpy evaluation of
eq. (5), the relative errors on known cases, the verdict rule on constructed inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import sblf_tools as sb
from sblf_tools.studies.learning import (
    TARGET_SHARE,
    diagnose_run,
    learning_verdict,
    nn_diagnostics,
    no_nn_baseline,
    rel_error,
    replay_frozen,
)

# Unequal node counts so that the per-output slicing S_j = first l_j nodes is exercised; width 20
# keeps every node well away from 0 and 1 along the run (a non-trivial basis).
SMALL = {
    "nn": {"nodes": [3, 4, 5], "width": 20.0, "gamma": [100.0, 100.0, 100.0]},
    "sim": {"t_final": 1.0},
}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("learn") / "run"
    prep = sb.prepare(SMALL, law="sblf-nn", variant="printed")
    result, _ = sb.run(prep, backend="casadi", out_dir=str(out))
    assert result.extra["verdict"]["class"] == "kept"
    with np.load(out / "trajectory.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    return prep, arrays, str(out)


def numpy_basis(rbf, arrays) -> np.ndarray:
    """eq. (5) in numpy: S_k(Z) = exp(-|Z - mu_k|^2 / sigma_k^2), Z = [eta; v; alpha1; alpha1_dot]."""
    Z = np.hstack([arrays["eta"], arrays["v"], arrays["alpha1"], arrays["alpha1_dot"]])
    sq = ((Z[:, None, :] - rbf.centres[None, :, :]) ** 2).sum(axis=-1)
    return np.exp(-sq / rbf.widths[None, :] ** 2)


def numpy_replay(rbf, S, W) -> np.ndarray:
    bounds = np.concatenate([[0], np.cumsum(rbf.nodes)])
    return np.stack([S[:, :n] @ W[bounds[j] : bounds[j + 1]] for j, n in enumerate(rbf.nodes)], axis=1)


def test_frozen_replay_equals_numpy_basis(small_run):
    prep, arrays, _ = small_run
    rbf = prep.loop.design.rbf
    S = numpy_basis(rbf, arrays)
    frozen = numpy_replay(rbf, S, arrays["W_final"])
    f = arrays["f_model"]
    expected = np.sqrt(np.mean((f - frozen) ** 2, axis=0) / np.mean(f**2, axis=0))
    diag = nn_diagnostics(prep.loop, arrays)
    np.testing.assert_allclose(diag["frozen_weight_rel_error"], expected, rtol=0, atol=1e-12)
    # the replay itself, row by row, and the basis statistics from the same numpy S
    replay = replay_frozen(prep.loop, arrays["t"], arrays["eta"], arrays["v"], arrays["W_final"])
    np.testing.assert_allclose(replay, frozen, rtol=1e-12, atol=1e-12)
    spread = [S[:, :n].max() - S[:, :n].min() for n in rbf.nodes]
    np.testing.assert_allclose(diag["basis_spread"], spread, rtol=0, atol=1e-12)
    ratio = [np.linalg.svd(S[:, :n], compute_uv=False)[:2] for n in rbf.nodes]
    np.testing.assert_allclose(diag["basis_rank_ratio"], [s[1] / s[0] for s in ratio], rtol=1e-9, atol=1e-12)
    assert diag["rows"] == len(arrays["t"])
    # the basis is neither constant nor rank one here (else the test would prove little)
    assert min(spread) > 1e-3 and min(diag["basis_rank_ratio"]) > 1e-4


def test_replay_on_last_row_reproduces_stored_nn_out(small_run):
    prep, arrays, _ = small_run
    # the last stored row is the last state, whose weights are W_final: same weights, same output
    last = replay_frozen(prep.loop, arrays["t"][-1:], arrays["eta"][-1:], arrays["v"][-1:], arrays["W_final"])[0]
    assert np.abs(arrays["nn_out"][-1]).min() > 1e-3  # the network has moved away from W0 = 0
    np.testing.assert_allclose(last, arrays["nn_out"][-1], rtol=0, atol=1e-10)
    # ... while on the first row (W_hat = 0) the stored output is 0 and the frozen replay is not
    first = replay_frozen(prep.loop, arrays["t"][:1], arrays["eta"][:1], arrays["v"][:1], arrays["W_final"])[0]
    assert np.all(arrays["nn_out"][0] == 0.0) and np.abs(first).min() > 1e-3


def test_nn_rel_error_known_cases(small_run):
    prep, arrays, _ = small_run
    exact = dict(arrays, nn_out=arrays["f_model"].copy())
    assert nn_diagnostics(prep.loop, exact)["nn_rel_error"] == [0.0, 0.0, 0.0]
    nothing = dict(arrays, nn_out=np.zeros_like(arrays["f_model"]))
    np.testing.assert_allclose(nn_diagnostics(prep.loop, nothing)["nn_rel_error"], 1.0, rtol=0, atol=1e-15)
    half = dict(arrays, nn_out=0.5 * arrays["f_model"])
    np.testing.assert_allclose(nn_diagnostics(prep.loop, half)["nn_rel_error"], 0.5, rtol=0, atol=1e-15)
    assert rel_error(np.zeros((4, 3)), np.ones((4, 3))) == [None, None, None]


def test_nonfinite_rows_are_dropped(small_run):
    prep, arrays, _ = small_run
    bad = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in arrays.items()}
    for key in ("t", "eta", "v", "f_model", "nn_out", "tau"):
        bad[key] = np.concatenate([bad[key], np.full((1,) + bad[key].shape[1:], np.nan)])
    clean, dirty = nn_diagnostics(prep.loop, arrays), nn_diagnostics(prep.loop, bad)
    assert dirty["rows"] == clean["rows"] == len(arrays["t"])
    np.testing.assert_allclose(dirty["frozen_weight_rel_error"], clean["frozen_weight_rel_error"], rtol=0, atol=0)
    json.dumps(dirty, allow_nan=False)


def _diag(fwe, target=(100.0, 100.0, 100.0), tau=(100.0, 100.0, 100.0)):
    return {"frozen_weight_rel_error": list(fwe), "target_rms": list(target), "tau_rms": list(tau)}


def _run(cls, tail):
    return {"verdict": cls, "rms_z1_tail": list(tail), "max_ratio": [0.5] * 3, "max_abs_tau": [1.0] * 3}


@pytest.mark.parametrize(
    "diag, baseline, adaptive, expected",
    [
        # approximates on x, and the baseline crosses where the adaptive run is kept
        (_diag([0.3, 1.0, 1.0]), _run("crossed", [0.1] * 3), _run("kept", [0.1] * 3), "learns"),
        # approximates on psi, both kept, 2x better tail on y and no axis worse
        (_diag([1.0, 1.0, 0.49]), _run("kept", [0.1, 0.2, 0.1]), _run("kept", [0.1, 0.1, 0.1]), "learns"),
        # helps the loop (PI-like), but the frozen replay explains nothing: paper-tuned
        (_diag([1.37, 1.0, 1.0]), _run("crossed", [0.1] * 3), _run("kept", [0.1] * 3), "does-not-learn"),
        # approximates, but no axis improves by 20 %
        (_diag([0.2, 0.2, 0.2]), _run("kept", [0.11, 0.11, 0.11]), _run("kept", [0.1] * 3), "does-not-learn"),
        # a trade: 2x better on x, 2x worse on psi
        (_diag([0.2, 0.2, 0.2]), _run("kept", [0.2, 0.1, 0.05]), _run("kept", [0.1] * 3), "does-not-learn"),
        # the adaptive run itself crosses
        (_diag([0.2, 0.2, 0.2]), _run("crossed", [0.1] * 3), _run("crossed", [0.1] * 3), "does-not-learn"),
        # the only good axis has a negligible target (below TARGET_SHARE of the effort): not counted
        (_diag([0.1, 1.0, 1.0], target=(0.5 * TARGET_SHARE * 100.0, 100.0, 100.0)),
         _run("crossed", [0.1] * 3), _run("kept", [0.1] * 3), "does-not-learn"),
    ],
)
def test_learning_verdict_classes(diag, baseline, adaptive, expected):
    cls, rule = learning_verdict(diag, baseline, adaptive)
    assert cls == expected
    assert "(A)" in rule and "(B)" in rule and f"{diag['frozen_weight_rel_error'][0]:.3g}" in rule


def test_no_nn_baseline_does_not_depend_on_the_network():
    # W_hat = 0 held fixed makes W_hat^T S(Z) = 0 whatever the basis: node count and width drop out.
    # (fixed-step solutions: an error-controlled re-check adapts its steps to the state dimension)
    a = no_nn_baseline(SMALL, "sblf-nn", "printed", backend="casadi", recheck=False)
    other = {"nn": {"nodes": [2, 2, 2], "width": 3.0, "gamma": [7.0, 7.0, 7.0]}, "sim": {"t_final": 1.0}}
    b = no_nn_baseline(other, "sblf-nn", "printed", backend="casadi", recheck=False)
    assert a == b
    assert set(a) == {"verdict", "max_ratio", "rms_z1_tail", "max_abs_tau"}
    assert SMALL["nn"].get("adapt", True) is True  # the caller's configuration is not modified


def test_diagnose_run_entry_is_strict_json(small_run):
    _, _, run_dir = small_run
    base = {"verdict": "kept", "max_ratio": [0.5] * 3, "rms_z1_tail": [1.0, 1.0, 1.0], "max_abs_tau": [1.0] * 3}
    entry = diagnose_run(SMALL, "sblf-nn", "printed", run_dir, "small", backend="casadi", baseline=base)
    text = json.dumps(entry, allow_nan=False)
    assert json.loads(text)["run"] == "small"
    for key in ("nn_rel_error", "frozen_weight_rel_error", "basis_spread", "basis_rank_ratio"):
        assert len(entry[key]) == 3
    assert entry["verdict"] in ("learns", "does-not-learn") and entry["no_nn_baseline"] == base
    with pytest.raises(ValueError, match="another configuration"):
        diagnose_run({**SMALL, "nn": {**SMALL["nn"], "width": 21.0}}, "sblf-nn", "printed", run_dir, "x",
                     baseline=base)


def test_random_box_centres_span_the_box_and_follow_the_seed():
    from sblf_tools.model.rbf import make_centres

    box = np.array([0.5, 10.0, 1.6, 11.0, 11.0, 2.2, 11.0, 11.0, 1.6, 17.0, 14.0, 2.2])
    c = make_centres("random-box", 4000, 12, 0, box)
    assert np.all(np.abs(c) <= box) and np.all(c.max(axis=0) > 0.99 * box) and np.all(c.min(axis=0) < -0.99 * box)
    # uniform on [-b, b]: mean 0 and variance b^2 / 3, to 5 standard errors
    assert np.all(np.abs(c.mean(axis=0)) < 5 * box / np.sqrt(3 * 4000))
    np.testing.assert_allclose(c.var(axis=0) / box**2, 1 / 3, rtol=0.05)
    np.testing.assert_array_equal(c[:10], make_centres("random-box", 10, 12, 0, box))
    assert not np.array_equal(c[:10], make_centres("random-box", 10, 12, 1, box))
    with pytest.raises(ValueError, match="half-ranges"):
        make_centres("random-box", 10, 12, 0, box[:3])
