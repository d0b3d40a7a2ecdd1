"""The opt-in fast mode of the compiled backend (BuildOptions(fast=True), ``sblf simulate --fast``).

Not bitwise equal to the CasADi backend by design (FMA, reassociated sums, a vector exp, one reciprocal); these
tests hold it to its stated tolerances (benchmarks/RESULTS.md states the measured deviation):

- one RK4 step from the same state: ||x_fast - x_exact||_inf <= STEP_TOL ||x_exact||_inf (measured ~2e-16);
- over the paper horizon (100 s of ``paper-high-gain``, the printed law with the high gains, which completes):
  max_t ||x_fast(t) - x_exact(t)||_inf <= HORIZON_TOL max_t ||x_exact(t)||_inf (measured ~1e-15);

and check that it is never the default, enters the cache key, and is recorded in run.json.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sblf_tools import codegen
from sblf_tools.codegen.cache import BuildCache
from sblf_tools.paper.config import scenario_overlay
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import run

STEP_TOL = 1e-13  # per step, relative to the state (norm-wise); ~500x the measured 2e-16, for other CPUs/compilers
HORIZON_TOL = 1e-9  # over 100 s of paper-high-gain, relative to the largest state entry; measured ~1e-15
DT = 1e-3

pytestmark = [pytest.mark.needs_cc, pytest.mark.slow]


def _need_cc():
    if not codegen.compiler_available():
        pytest.skip("no working C compiler; set CC or install gcc to run the compile tests")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return BuildCache(tmp_path_factory.mktemp("sblf-fast-cache"))


@pytest.fixture(scope="module")
def paper(cache):
    _need_cc()
    prep = prepare(None, "sblf-nn", "printed")
    exact = codegen.CBackend(prep.loop, "rk4", cache=cache, note=None)
    fast = codegen.CBackend(prep.loop, "rk4", cache=cache, options=codegen.BuildOptions(fast=True), note=None)
    return prep, exact, fast


def test_fast_mode_is_opt_in_and_in_the_cache_key(paper):
    prep, exact, fast = paper
    assert codegen.BuildOptions().fast is False
    assert exact.fast is False and fast.fast is True
    assert exact.library.key != fast.library.key
    m_exact, m_fast = exact.library.manifest, fast.library.manifest
    assert m_exact["model"]["fast"] is False and m_fast["model"]["fast"] is True
    assert m_fast["compiler"]["fast"] is True
    for flag in codegen.compiler.FAST_CFLAGS:
        assert flag in m_fast["compiler"]["cflags"] and flag not in m_exact["compiler"]["cflags"]
    # the flags refused for fast mode (they would blind the finiteness checks or change the barrier quotients)
    for flag in ("-ffast-math", "-ffinite-math-only", "-freciprocal-math"):
        assert flag not in m_fast["compiler"]["cflags"]
    assert "SBLF_FAST 1" in (fast.library.path / "sblf_codegen.c").read_text()
    assert "SBLF_FAST 1" not in (exact.library.path / "sblf_codegen.c").read_text()


def test_fast_step_within_tolerance_of_exact_step(paper):
    """One step from the same state, at 100 states of the paper run before its barrier (t < 0.875 s)."""
    prep, exact, fast = paper
    run_ = exact.advance(0, prep.x0(), 800, DT, 8, False, 1e8)
    worst = 0.0
    for k, x in zip(run_.k_store, run_.x_store):
        a = exact.advance(int(k), x, 1, DT, 1, False, 1e8).x_last
        b = fast.advance(int(k), x, 1, DT, 1, False, 1e8).x_last
        worst = max(worst, float(np.abs(b - a).max() / np.abs(a).max()))
    assert len(run_.k_store) == 100
    assert 0.0 < worst <= STEP_TOL  # > 0: fast mode does compute differently (else the flags did not apply)


def test_fast_mode_stops_the_printed_law_at_the_same_step(paper):
    prep, exact, fast = paper
    a = exact.advance(0, prep.x0(), 1000, DT, 10, True, 1e8)
    b = fast.advance(0, prep.x0(), 1000, DT, 10, True, 1e8)
    assert a.first_violation_k == b.first_violation_k == 875 and a.flag == b.flag and a.flag_index == b.flag_index
    assert np.abs(b.x_last - a.x_last).max() <= HORIZON_TOL * np.abs(a.x_last).max()


def test_fast_trajectory_within_tolerance_over_the_paper_horizon(cache):
    """100 s of paper-high-gain (it keeps its constraints), rows every 1 s."""
    _need_cc()
    prep = prepare(scenario_overlay("paper-high-gain"), "sblf-nn", "printed")
    n = int(round(100.0 / DT))
    runs = [codegen.CBackend(prep.loop, "rk4", cache=cache, options=o, note=None).advance(
        0, prep.x0(), n, DT, 1000, True, 1e8) for o in (None, codegen.BuildOptions(fast=True))]
    a, b = runs
    assert a.k_last == b.k_last == n and a.flag == b.flag == 0 and a.first_violation_k is b.first_violation_k is None
    dev = float(np.abs(b.x_store - a.x_store).max() / np.abs(a.x_store).max())
    assert 0.0 < dev <= HORIZON_TOL
    np.testing.assert_allclose(b.max_ratio, a.max_ratio, rtol=1e-9)


def test_run_json_records_the_mode(tmp_path, cache, monkeypatch):
    _need_cc()
    monkeypatch.setenv("SBLF_CACHE_DIR", str(cache.root))
    prep = prepare({"sim": {"t_final": 0.05}}, "sblf-nn", "printed")
    _, rec_fast = run(prep, backend="c", fast=True, out_dir=str(tmp_path / "fast"), timings=False)
    _, rec_exact = run(prep, backend="c", out_dir=str(tmp_path / "exact"), timings=False)
    saved = json.loads((tmp_path / "fast" / "run.json").read_text())
    assert rec_fast["fast"] is True and saved["fast"] is True
    assert "-march=native" in saved["fast_cflags"]
    assert json.loads((tmp_path / "exact" / "run.json").read_text())["fast"] is False and rec_exact["fast"] is False
    with pytest.raises(Exception, match="fast mode needs the compiled backend"):
        run(prep, backend="casadi", fast=True)


def test_cli_refuses_fast_without_the_c_backend(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sblf_tools", "simulate", "--backend", "casadi", "--fast", "--t-final",
                          "0.01", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert out.returncode == 2 and "--fast needs the compiled backend" in out.stderr
