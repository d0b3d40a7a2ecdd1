"""Closed-loop runs shared between claims (verify/trajectory.RunMemo): one simulation per content, same numbers.

Cheap on purpose: the model-based law (18) (6 states) over short horizons, and the Along claims eq10 / eq13 of
derivations/step1.py, which check (10) and (13) along the same closed loop.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import pytest

import sblf_tools.verify as V
from sblf_tools.model.reference import paper_reference_closed_form
from sblf_tools.verify import trajectory as T
from sblf_tools.verify.output import split_timings

STEP1 = Path(__file__).resolve().parents[1] / "derivations" / "step1.py"


@pytest.fixture
def counted(monkeypatch):
    """Count the package simulations (sblf_tools.run.run, as the trajectory method calls it)."""
    calls = []
    real = T.run

    def run(prep, *args, **kwargs):
        calls.append((prep.law, prep.variant, prep.scenario.t_final))
        return real(prep, *args, **kwargs)

    monkeypatch.setattr(T, "run", run)
    return calls


def _step1(ctx, *labels):
    claims = {(c.id, c.variant): c for c in V.load_claims_file(STEP1, ctx)}
    return [claims[lab] for lab in labels]


def _record(info: dict) -> dict:
    return split_timings(info)[0]  # without wall times


def _same_result(a, b) -> None:
    assert a.status == b.status and a.message == b.message and a.metrics == b.metrics
    assert a.arrays.keys() == b.arrays.keys()
    for k in a.arrays:
        np.testing.assert_array_equal(a.arrays[k], b.arrays[k])


def test_claims_checked_along_the_same_loop_share_one_simulation(counted):
    """eq10 and eq13 (printed) both check along the printed law (18) from the paper's eta(0): one run for both,
    and each claim's trajectory record is the one it gets from a simulation of its own."""
    settings = V.Settings(horizon=0.5)
    ctx = V.Context(settings=settings)
    eq10, eq13 = _step1(ctx, ("eq10", "printed"), ("eq13", "printed"))
    assert T.planned_run_keys(eq10, ctx) == T.planned_run_keys(eq13, ctx)
    shared = [T.trajectory_check(c, ctx, settings)["info"] for c in (eq10, eq13)]
    assert len(counted) == 1
    assert T.memo_of(ctx).counts == {"simulated": 1, "memo": 1, "shared": 0}

    alone = []
    for label in (("eq10", "printed"), ("eq13", "printed")):
        own = V.Context(settings=settings)  # a fresh process-level memo: a simulation of its own
        (c,) = _step1(own, label)
        alone.append(T.trajectory_check(c, own, settings)["info"])
    assert len(counted) == 3
    assert [_record(i) for i in shared] == [_record(i) for i in alone]


def _pinned_claim(ctx, design, horizon: float):
    """Theorem 3.2's constraint claim in small: from the paper's eta(0) (pinned) and one sampled z1(0)."""
    sc = ctx.design_scenario(design)
    eta_d0 = paper_reference_closed_form(np.array([0.0]))[0][:, 0]
    z1_paper = np.asarray(sc.eta0, float) - eta_d0
    Nb = np.asarray(sc.Nb, float)
    dom = V.Domain([V.Var.new("z1_0", 3, -Nb, Nb, gap=1e-3)], pins=[V.Pin("paper eta(0)", {"z1_0": z1_paper}, n=1)])
    return V.TrajectoryClaim("thm-small", r"|z_1(t)| < N_b", design, sc, dom,
                             lambda pt: (eta_d0 + np.asarray(pt["z1_0"], float), np.asarray(sc.v0, float)),
                             horizon=horizon, samples=1, refine=())


def test_a_trajectory_claim_and_an_along_check_share_the_paper_run(counted):
    """A trajectory claim pinned at the paper's eta(0) and an Along check of the same design and horizon need the
    same run: the plan counts it twice, it is simulated once, and both get the numbers of their own runs."""
    settings = V.Settings(horizon=0.5)
    ctx = V.Context(settings=settings)
    (eq10,) = _step1(ctx, ("eq10", "printed"))
    tc = _pinned_claim(ctx, eq10.along.design, 0.5)
    demand, shared = T.shared_run_keys([tc, eq10], ctx)
    assert len(demand) == 2 and len(shared) == 1 and demand[next(iter(shared))] == 2
    T.memo_of(ctx).demand = demand
    res = V.verify_claim(tc, ctx)
    traj = T.trajectory_check(eq10, ctx, settings)["info"]
    assert len(counted) == 2  # the pin (shared) and the sampled z1(0): no third run for eq10
    assert T.memo_of(ctx).counts == {"simulated": 2, "memo": 1, "shared": 0}
    assert len(T.memo_of(ctx).runs) == 1  # only the run two claims need is kept

    own = V.Context(settings=settings)
    (eq10_own,) = _step1(own, ("eq10", "printed"))
    assert _record(T.trajectory_check(eq10_own, own, settings)["info"]) == _record(traj)
    own = V.Context(settings=settings)
    (eq10_own,) = _step1(own, ("eq10", "printed"))
    alone = V.verify_claim(_pinned_claim(own, eq10_own.along.design, 0.5), own)
    assert split_timings(alone.asdict())[0] == split_timings(res.asdict())[0]
    assert len(counted) == 5


def _child(directory: str, key: str, conn) -> None:
    try:
        ctx = V.Context()
        d = ctx.design("sblf-ideal", "corrected")
        memo = T.memo_of(ctx)
        memo.share(directory, {key})
        T.simulate_design(d, ctx.design_scenario(d), 0.3, config=ctx.config, cache=memo)
        conn.send(dict(memo.counts))
    except BaseException as exc:  # noqa: BLE001 - reported to the test, never a hang
        conn.send(f"{type(exc).__name__}: {exc}")
    finally:
        conn.close()


def test_forked_workers_exchange_shared_runs(tmp_path, counted):
    """A shared key is simulated by the first process that needs it; another process loads it (same numbers)."""
    ctx = V.Context()
    d = ctx.design("sblf-ideal", "corrected")
    sc = ctx.design_scenario(d)
    key = T._run_setup(d, sc, 0.3, config=ctx.config, memo=T.memo_of(ctx))[0]
    fork = mp.get_context("fork")
    parent, child = fork.Pipe()
    p = fork.Process(target=_child, args=(str(tmp_path), key, child))
    p.start()
    child.close()  # the child's end: a child that dies unheard ends recv() (EOFError) instead of a hang
    try:
        assert parent.poll(120), "the forked process sent nothing within 120 s"
        assert parent.recv() == {"simulated": 1, "memo": 0, "shared": 0}
    finally:
        p.join(30)
        if p.is_alive():
            p.kill()
    assert (tmp_path / f"{key}.pkl").exists()
    memo = T.memo_of(ctx)
    memo.share(tmp_path, {key})
    result, prep, t, X = T.simulate_design(d, sc, 0.3, config=ctx.config, cache=memo)
    assert memo.counts == {"simulated": 0, "memo": 0, "shared": 1}
    assert counted == []  # loaded, not simulated here
    fresh, _, t2, X2 = T.simulate_design(d, sc, 0.3, config=ctx.config)  # no memo: its own simulation
    _same_result(result, fresh)
    np.testing.assert_array_equal(t, t2)
    np.testing.assert_array_equal(X, X2)
    assert prep.loop is memo.loop(d)


def test_run_keys_tell_contents_apart():
    """The key changes with the initial condition (one bit), horizon, step, integrator and design; two design
    objects of the same content get the same key."""
    ctx = V.Context()
    memo = T.memo_of(ctx)
    d = ctx.design("sblf-ideal", "corrected")
    sc = ctx.design_scenario(d)
    base = T._run_setup(d, sc, 1.0, memo=memo)[0]
    eta = np.asarray(sc.eta0, float).copy()
    eta[0] = np.nextafter(eta[0], np.inf)
    variants = [T._run_setup(d, sc, 1.0, eta0=eta, memo=memo)[0], T._run_setup(d, sc, 2.0, memo=memo)[0],
                T._run_setup(d, sc, 1.0, dt=sc.dt / 2, memo=memo)[0],
                T._run_setup(d, sc, 1.0, integrator="reference", memo=memo)[0],
                T._run_setup(ctx.design("sblf-ideal", "printed"), sc, 1.0, memo=memo)[0]]
    assert len({base, *variants}) == 6
    again = V.Context().design("sblf-ideal", "corrected")  # another object, the same closed loop
    assert again is not d
    assert T._run_setup(again, sc, 1.0, memo=memo)[0] == base
    assert T._run_setup(d, sc, 1.0, eta0=np.asarray(sc.eta0, float).copy(), memo=memo)[0] == base


def test_verify_with_two_workers_shares_and_matches_one_worker(tmp_path, monkeypatch):
    """run_verify plans the shared runs before the fork; the records are those of a single process, and the
    exchange directory is gone afterwards."""
    from sblf_tools.util import provenance

    monkeypatch.setattr(provenance, "source_hash", lambda root=None: "0" * 64)
    made = []
    real = T.RunMemo.share

    def share(self, directory, keys):
        made.append((Path(directory), set(keys)))
        return real(self, directory, keys)

    monkeypatch.setattr(T.RunMemo, "share", share)
    settings = dict(samples_log2=6, starts=1, prove=False, horizon=0.5, ic_samples=1)
    out = {}
    for w in (1, 2):
        payload, _ = V.run_verify(tmp_path / f"w{w}", claims_files=[str(STEP1)], patterns="eq10,eq13:printed",
                                  settings=V.Settings(**settings), workers=w)
        out[w] = payload["claims"]
    assert len(made) == 1 and len(made[0][1]) == 1  # eq10 and eq13 (printed): one shared run
    assert not made[0][0].exists()
    assert out[1] == out[2]
    assert (tmp_path / "w1" / "verification.json").read_bytes() == (tmp_path / "w2" / "verification.json").read_bytes()
