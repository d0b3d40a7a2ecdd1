"""Does the RBF network of eqs. (4)-(5), (20)-(21) learn the function of eq. (22)?

The adaptive law (20) adds W_hat^T S(Z) to a high-gain backstepping loop. A run in which the
constraints hold says nothing about learning: with a width sigma_k much larger than the spread of Z
all Gaussian nodes (5) take almost the same value, W_hat^T S(Z) is then (a multiple of) one scalar
signal, and the update law (21) makes it a leaky integral of z2, i.e. an integral action on z2, not
an approximation of f(Z) = C v + D v + g - d + M alpha1_dot. This module measures the difference
from a stored run:

* :func:`nn_diagnostics` -- approximation errors of the live and of the frozen-weight network and
  how rich the basis is along the trajectory;
* :func:`no_nn_baseline` -- the same configuration with the network switched off;
* :func:`learning_verdict` -- the rule that combines both;
* :func:`diagnose_run` -- all of it for one run directory (an entry of ``learning.json``).
"""

from __future__ import annotations

import copy
import json
import os

import casadi as ca
import numpy as np

from ..model.vessel import AXES
from ..paper.preparation import prepare
from ..run import run
from ..util.jsonio import strict

__all__ = [
    "APPROX_TOL",
    "IMPROVE_FACTOR",
    "TARGET_SHARE",
    "basis_function",
    "replay_function",
    "evaluate_basis",
    "replay_frozen",
    "rel_error",
    "nn_diagnostics",
    "learning_verdict",
    "no_nn_baseline",
    "diagnose_run",
]

# The rule of :func:`learning_verdict` (see its docstring for why these numbers).
APPROX_TOL = 0.5  # frozen-weight relative error below which W_final^T S(Z) explains f (>= 75 % of its mean square)
IMPROVE_FACTOR = 1.2  # baseline tail rms at least 20 % above the adaptive run's: a clear improvement
TARGET_SHARE = 0.05  # an axis counts when rms f_i >= 5 % of rms tau_i (the NN has work to do there)


def _numeric_design(loop):
    # A parametric loop keeps p free; the diagnostics evaluate the scenario's own numbers.
    design = loop.design
    return design.numeric() if design.is_parametric else design


def basis_function(loop) -> ca.Function:
    """``sblf_nn_basis(t, eta, v) -> S``: all l Gaussian nodes S(Z) of eq. (5), Z = [eta; v; alpha1; alpha1_dot]."""
    d = _numeric_design(loop)
    if d.rbf is None:
        raise ValueError(f"law {d.law!r} has no neural network")
    return ca.Function("sblf_nn_basis", [d.t, d.eta, d.v], [d.S], ["t", "eta", "v"], ["S"])


def replay_function(loop) -> ca.Function:
    """``sblf_nn_replay(t, eta, v, W) -> nn_out``: W^T S(Z) of eq. (20), one output per axis."""
    d = _numeric_design(loop)
    if d.rbf is None:
        raise ValueError(f"law {d.law!r} has no neural network")
    return ca.Function("sblf_nn_replay", [d.t, d.eta, d.v, d.W], [d.nn_out], ["t", "eta", "v", "W"], ["nn_out"])


def evaluate_basis(loop, t: np.ndarray, eta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """S(Z(t_r)) along stored rows: an (N x l) matrix, row r = all nodes at (t_r, eta_r, v_r)."""
    fn = basis_function(loop).map(len(t))
    return np.asarray(fn(np.asarray(t, float)[None, :], np.asarray(eta, float).T, np.asarray(v, float).T)).T


def replay_frozen(loop, t: np.ndarray, eta: np.ndarray, v: np.ndarray, W: np.ndarray) -> np.ndarray:
    """W^T S(Z(t_r)) with one weight vector W held fixed along stored rows (N x 3).

    The map repeats the single column W for every row, so this is the output a network with frozen
    weights W would give along the stored states (not along the states it would itself produce).
    """
    fn = replay_function(loop).map(len(t))
    W = np.asarray(W, float).reshape(-1, 1)
    return np.asarray(fn(np.asarray(t, float)[None, :], np.asarray(eta, float).T, np.asarray(v, float).T, W)).T


def rel_error(target: np.ndarray, approx: np.ndarray) -> list[float | None]:
    """Per axis rms_t |target_i - approx_i| / rms_t |target_i| (None where rms target_i = 0).

    0: exact; 1: no better than approx = 0 (the "network" contributes nothing to f_i).
    """
    target, approx = np.atleast_2d(target), np.atleast_2d(approx)
    num = np.sqrt(np.mean((target - approx) ** 2, axis=0))
    den = np.sqrt(np.mean(target**2, axis=0))
    return [float(n / d) if d > 0.0 else None for n, d in zip(num, den)]


def _rms(x: np.ndarray) -> list[float]:
    return [float(r) for r in np.sqrt(np.mean(np.atleast_2d(x) ** 2, axis=0))]


def _rank_ratio(S: np.ndarray) -> float | None:
    # sigma_2 / sigma_1 of the (rows x nodes) basis matrix; a single node or row is rank one by construction.
    if S.shape[0] < 2 or S.shape[1] < 2:
        return 0.0
    s = np.linalg.svd(S, compute_uv=False)
    return float(s[1] / s[0]) if s[0] > 0.0 else None


def nn_diagnostics(loop, arrays: dict) -> dict:
    """How well the network of one adaptive run approximates its target f(Z), eq. (22).

    Over the stored rows r = 1..N with finite t, eta, v, f_model and nn_out (``rows`` = N):

    * ``nn_rel_error[i]`` = rms_r(f_i - W_hat(t_r)_i^T S_i(Z_r)) / rms_r(f_i): the live network,
      f = ``f_model`` = C v + D v + g - d + M alpha1_dot, nn_out as stored;
    * ``frozen_weight_rel_error[i]`` = rms_r(f_i - W_final,i^T S_i(Z_r)) / rms_r(f_i): the final
      weights held fixed and replayed along the stored (t, eta, v). A network that has learned a
      function of Z explains f with its final weights; one that acts as an integrator on z2 does not
      (its live output is right only because W_hat moves);
    * ``basis_spread[j]`` = max_{r,k} S_jk(Z_r) - min_{r,k} S_jk(Z_r), k over the l_j nodes of
      output j, S_k = exp(-|Z - mu_k|^2 / sigma_k^2) (eq. (5)): near 0 means every node is the same
      constant along the run;
    * ``basis_rank_ratio[j]`` = s_2 / s_1, the two largest singular values of the N x l_j matrix
      [S_jk(Z_r)]: near 0 means the basis is rank one along the run (all nodes proportional to one
      signal), so W_j^T S_j(Z) can only be a scalar times that signal;
    * ``target_rms[i]`` = rms_r f_i and ``tau_rms[i]`` = rms_r tau_i (commanded): how much of the
      control effort the network is asked to supply.

    Parameters
    ----------
    loop : ClosedLoop
        The closed loop the run was simulated with (``prepare(...).loop``), law ``*-nn``.
    arrays : dict
        The stored columns (``np.load("trajectory.npz")``): ``t``, ``eta``, ``v``, ``tau``,
        ``nn_out``, ``f_model``, ``W_final``.

    Returns
    -------
    dict
        The keys above, strict-JSON values (None for undefined or non-finite numbers).
    """
    d = _numeric_design(loop)
    if d.rbf is None:
        raise ValueError(f"law {d.law!r} has no neural network to diagnose")
    t = np.asarray(arrays["t"], float)
    eta, v = np.asarray(arrays["eta"], float), np.asarray(arrays["v"], float)
    f, y = np.asarray(arrays["f_model"], float), np.asarray(arrays["nn_out"], float)
    W = np.asarray(arrays["W_final"], float).ravel()
    if W.shape[0] != d.rbf.n_weights:
        raise ValueError(f"W_final has {W.shape[0]} entries, the network {d.rbf.n_weights}")
    # A run stopped at a non-finite state keeps its last (bad) row; learning is judged on the finite part.
    ok = np.isfinite(t) & np.all(np.isfinite(np.hstack([eta, v, f, y])), axis=1)
    t, eta, v, f, y = t[ok], eta[ok], v[ok], f[ok], y[ok]
    tau = np.asarray(arrays["tau"], float)[ok] if "tau" in arrays else np.full_like(f, np.nan)
    n = int(ok.sum())
    if n == 0:
        nothing = [None] * 3
        return {"rows": 0, "nn_rel_error": nothing, "frozen_weight_rel_error": nothing, "basis_spread": nothing,
                "basis_rank_ratio": nothing, "target_rms": nothing, "tau_rms": nothing}
    S = evaluate_basis(loop, t, eta, v)
    frozen = replay_frozen(loop, t, eta, v, W)
    spread = [float(S[:, :nj].max() - S[:, :nj].min()) for nj in d.rbf.nodes]
    rank = [_rank_ratio(S[:, :nj]) for nj in d.rbf.nodes]
    out = {
        "rows": n,
        "nn_rel_error": rel_error(f, y),
        "frozen_weight_rel_error": rel_error(f, frozen),
        "basis_spread": spread,
        "basis_rank_ratio": rank,
        "target_rms": _rms(f),
        "tau_rms": _rms(tau),
    }
    return strict(out)


def _summary(result) -> dict:
    """The four numbers of a run that the learning rule compares (strict JSON): those of the solution that
    decides its verdict (the reference solution of a re-checked run, not the partial fixed-step one)."""
    m = result.extra["recheck"]["metrics"] if "recheck" in result.extra else result.metrics
    return strict({
        "verdict": result.extra["verdict"]["class"],
        "max_ratio": m["max_ratio"],
        "rms_z1_tail": m["rms_z1_tail"],
        "max_abs_tau": m["max_abs_tau"],
    })


def summary_from_record(record: dict) -> dict:
    m = record["recheck"]["metrics"] if "recheck" in record else record["metrics"]
    return strict({
        "verdict": record["verdict"]["class"],
        "max_ratio": m["max_ratio"],
        "rms_z1_tail": m["rms_z1_tail"],
        "max_abs_tau": m["max_abs_tau"],
    })


def _fmt(values) -> str:
    return "[" + ", ".join("-" if v is None else f"{v:.3g}" for v in values) + "]"


def _approximates(diag: dict) -> tuple[bool, list[int]]:
    """Axes with a non-negligible target on which the frozen-weight replay explains f."""
    tgt = diag.get("target_rms") or [None] * 3
    tau = diag.get("tau_rms") or [None] * 3
    counted = []
    for i in range(3):
        # Without tau_rms (synthetic input) every axis with a non-zero target counts.
        if tgt[i] is not None and tgt[i] > 0.0 and (tau[i] is None or tgt[i] >= TARGET_SHARE * tau[i]):
            counted.append(i)
    good = [i for i in counted if diag["frozen_weight_rel_error"][i] is not None
            and diag["frozen_weight_rel_error"][i] < APPROX_TOL]
    return bool(good), counted


def _improves(baseline: dict, adaptive: dict) -> tuple[bool, str]:
    """Whether the adaptive run beats the no-NN baseline, with the reason."""
    if adaptive["verdict"] != "kept":
        return False, f"the adaptive run is {adaptive['verdict']}, not kept"
    if baseline["verdict"] != "kept":
        return True, f"the no-NN baseline is {baseline['verdict']} where the adaptive run is kept"
    a, b = adaptive["rms_z1_tail"], baseline["rms_z1_tail"]
    if any(x is None for x in a + b):
        return False, "a tail rms is undefined"
    ratio = [bi / ai if ai > 0.0 else (np.inf if bi > 0.0 else 1.0) for ai, bi in zip(a, b)]
    better = [r >= IMPROVE_FACTOR for r in ratio]
    worse = [r <= 1.0 / IMPROVE_FACTOR for r in ratio]
    text = (f"both kept; tail rms z1 baseline/adaptive = {_fmt(ratio)} (adaptive {_fmt(a)}, baseline {_fmt(b)})")
    if any(better) and not any(worse):
        return True, text + f": >= {IMPROVE_FACTOR:g} on some axis and no axis worse by that factor"
    if any(better):
        return False, text + f": better on some axis but worse by >= {IMPROVE_FACTOR:g} on another"
    return False, text + f": no axis improved by >= {IMPROVE_FACTOR:g}"


def learning_verdict(diag: dict, baseline: dict, adaptive: dict) -> tuple[str, str]:
    """``("learns" | "does-not-learn", rule with the numbers)`` for one adaptive run.

    Rule: the network *learns* iff both

    (A) **it approximates f**: on at least one axis i that carries a share of the control effort
        (rms f_i >= TARGET_SHARE = 5 % of rms tau_i), the frozen-weight replay explains the target,
        ``frozen_weight_rel_error[i] < APPROX_TOL = 0.5``, i.e. W_final^T S(Z) accounts for more than
        75 % of the mean square of f_i along the run; and
    (B) **it helps the loop**: against the no-NN baseline (same gains, W_hat = 0), either the
        baseline is not ``kept`` where the adaptive run is ``kept``, or both are kept and the baseline's
        tail rms |z1_i| is >= IMPROVE_FACTOR = 1.2 x the adaptive run's on some axis while no axis is
        worse by that factor.

    Why: (A) alone is the claim of eqs. (4)-(7), that W*^T S(Z) approximates f(Z) on the compact set
    visited; the live error ``nn_rel_error`` cannot show it, because W_hat(t) moving with z2 can make
    any output, including a mere integral of z2 (the frozen replay removes that freedom). The 0.5
    bound is loose on purpose: it asks for a function of Z, not a precise one. (B) alone is what a
    control engineer pays for: a network that approximates f but leaves tracking unchanged is dead
    weight (a state of dimension sum l_j), and one that "helps" only as an integrator is a PI loop
    that is cheaper to build as one. 20 % is well beyond run-to-run changes of a deterministic
    fixed-step simulation and, for rms, roughly the smallest change visible on a tracking plot.
    Requiring no axis to get 20 % worse stops a trade (better x, worse psi) from counting as a gain.

    Parameters
    ----------
    diag : dict
        :func:`nn_diagnostics` of the adaptive run (``frozen_weight_rel_error``; ``target_rms`` and
        ``tau_rms`` if known, else every axis with a non-zero target counts).
    baseline, adaptive : dict
        ``{"verdict": class, "rms_z1_tail": [3], ...}`` of the no-NN baseline and the adaptive run.
    """
    ok_a, counted = _approximates(diag)
    ok_b, why_b = _improves(baseline, adaptive)
    fwe = diag["frozen_weight_rel_error"]
    axes = ", ".join(AXES[i] for i in counted) or "none"
    text_a = (f"(A) frozen-weight relative error {_fmt(fwe)} on the axes with rms f_i >= {TARGET_SHARE:g} rms tau_i "
              f"({axes}): {'< ' if ok_a else 'not < '}{APPROX_TOL:g} on {'at least one' if ok_a else 'any'}")
    text_b = f"(B) {why_b}"
    cls = "learns" if (ok_a and ok_b) else "does-not-learn"
    rule = (f"learns iff (A) and (B); {text_a} -> {'yes' if ok_a else 'no'}; {text_b} -> {'yes' if ok_b else 'no'}")
    return cls, rule


def _no_nn_config(user_config: dict | None) -> dict:
    cfg = copy.deepcopy(user_config) if user_config else {}
    nn = dict(cfg.get("nn", {}))
    # W0 = 0 as well: a frozen non-zero W0 would be a fixed feed-forward, not "no network".
    nn.update({"adapt": False, "W0": 0.0})
    cfg["nn"] = nn
    return cfg


def no_nn_baseline(user_config: dict | None, law: str = "sblf-nn", variant: str = "printed", backend: str = "c",
                   out_dir: str | None = None, recheck: bool = True) -> dict:
    """Run ``user_config`` with the network switched off (``nn.adapt = false``, ``nn.W0 = 0``).

    The gains, barrier, reference and every other key stay as given, so the difference to the
    adaptive run is the network's contribution W_hat^T S(Z) in eq. (20) alone.

    Returns
    -------
    dict
        ``verdict`` (the class), ``max_ratio``, ``rms_z1_tail``, ``max_abs_tau`` (3 each).
    """
    prep = prepare(_no_nn_config(user_config), law=law, variant=variant)
    result, _ = run(prep, backend=backend, out_dir=out_dir, recheck=recheck)
    return _summary(result)


def _canonical(cfg: dict) -> str:
    return json.dumps(strict(cfg), sort_keys=True)


def diagnose_run(user_config: dict | None, law: str, variant: str, run_dir: str, name: str, backend: str = "c",
                 baseline: dict | None = None) -> dict:
    """The ``learning.json`` entry of the adaptive run stored in ``run_dir``.

    Loads ``trajectory.npz`` and ``run.json``, rebuilds the loop from ``user_config`` (it must resolve
    to the configuration recorded in run.json), computes :func:`nn_diagnostics`, runs
    :func:`no_nn_baseline` (unless ``baseline`` is given) and applies :func:`learning_verdict`.

    Returns
    -------
    dict
        ``run``, ``nn_rel_error``, ``frozen_weight_rel_error``, ``basis_spread``, ``basis_rank_ratio``,
        ``no_nn_baseline``, ``verdict``, ``rule`` (plus ``adaptive``, ``target_rms``, ``tau_rms``,
        ``rows``), strict JSON.
    """
    with np.load(os.path.join(run_dir, "trajectory.npz")) as npz:
        arrays = {k: npz[k] for k in npz.files}
    with open(os.path.join(run_dir, "run.json")) as fh:
        record = json.load(fh)
    prep = prepare(user_config, law, variant)
    if (record.get("law"), record.get("variant")) != (law, variant):
        raise ValueError(f"{run_dir} holds law {record.get('law')!r} variant {record.get('variant')!r}, "
                         f"asked for {law!r} {variant!r}")
    if _canonical(record["config"]) != _canonical(prep.config):
        raise ValueError(f"{run_dir}/run.json was run with another configuration than user_config")
    diag = nn_diagnostics(prep.loop, arrays)
    adaptive = summary_from_record(record)
    if baseline is None:
        baseline = no_nn_baseline(user_config, law, variant, backend)
    cls, rule = learning_verdict(diag, baseline, adaptive)
    return strict({
        "run": name,
        "nn_rel_error": diag["nn_rel_error"],
        "frozen_weight_rel_error": diag["frozen_weight_rel_error"],
        "basis_spread": diag["basis_spread"],
        "basis_rank_ratio": diag["basis_rank_ratio"],
        "no_nn_baseline": baseline,
        "verdict": cls,
        "rule": rule,
        "adaptive": adaptive,
        "target_rms": diag["target_rms"],
        "tau_rms": diag["tau_rms"],
        "rows": diag["rows"],
    })
