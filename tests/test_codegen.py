"""Generated C against the CasADi Functions it comes from; the compiled backend; sblf_sim; the build cache.

Compiled libraries are shared between tests through one build cache per session (SBLF_CACHE_DIR
pointed at a temporary directory): the NN law compiles once (~10 s, tests marked ``slow``), the
small sblf-ideal law (~1 s) serves the cache, shape and stop-condition tests.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from sblf_tools import codegen
from sblf_tools.codegen.cache import BuildCache
from sblf_tools.model.reference import paper_reference_closed_form
from sblf_tools.paper.design import PARAM_LAYOUT
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import run
from sblf_tools.sim.simulate import FLAG_BARRIER, FLAG_DIVERGED, FLAG_NONFINITE, FLAG_OK, CasadiBackend

REPO = Path(__file__).resolve().parents[1]
N_POINTS = 1000
REL_TOL = 1e-12


def _need_cc():
    if not codegen.compiler_available():
        cc = os.environ.get("CC") or "cc"
        pytest.skip(f"no working C compiler: {cc!r} (from {'$CC' if os.environ.get('CC') else 'the default'}) cannot "
                    f"compile a C99 program; set CC or install gcc to run the compile tests")


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    """One build cache for the whole session, also seen by the subprocesses the tests start."""
    root = tmp_path_factory.mktemp("sblf-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SBLF_CACHE_DIR", str(root))
        yield root


@pytest.fixture(scope="session")
def nn_prep():
    return prepare(None, "sblf-nn", "printed")


@pytest.fixture(scope="session")
def ideal_prep():
    return prepare(None, "sblf-ideal", "printed")


@pytest.fixture(scope="session")
def nn_lib(cache_dir, nn_prep):
    _need_cc()
    return codegen.build_library(nn_prep.loop, "rk4", cache=BuildCache(cache_dir))


@pytest.fixture(scope="session")
def ideal_lib(cache_dir, ideal_prep):
    _need_cc()
    return codegen.build_library(ideal_prep.loop, "rk4", cache=BuildCache(cache_dir))


# -------------------------------------------------------------------------------------------------
# sample points, including points near the barrier
# -------------------------------------------------------------------------------------------------


def _nb_of(loop, p):
    if not loop.is_parametric:
        return np.asarray(loop.design.Nb, float)
    start = 0
    for name, (r, c) in PARAM_LAYOUT:
        if name == "Nb":
            return np.asarray(p[start : start + r * c], float)
        start += r * c
    raise AssertionError("Nb not in PARAM_LAYOUT")


def _points(loop, rng, n):
    """``n`` dicts of inputs: 40 % of the points have some |z1_i|/Nb_i in [1 - 1e-1, 1 - 1e-6]."""
    n_w = loop.n_states - 6
    pts = []
    for k in range(n):
        t = float(rng.uniform(0.0, 100.0))
        p = loop.p_value * rng.uniform(0.8, 1.25, loop.p_value.size) if loop.is_parametric else None
        Nb = _nb_of(loop, p)
        r = rng.uniform(0.0, 0.95, 3)
        if k % 5 < 2:  # near the barrier, down to 1 - 1e-6 exactly on some points
            i = k % 3
            r[i] = 1.0 - (1e-6 if k % 10 == 0 else 10.0 ** rng.uniform(-6.0, -1.0))
        z1 = r * Nb * rng.choice([-1.0, 1.0], 3)
        eta = paper_reference_closed_form(np.array([t]))[0][:, 0] + z1
        v = rng.normal(0.0, 1.0, 3)
        W = rng.normal(0.0, 0.5, n_w)
        x = np.concatenate([eta, v, W])
        pts.append({"t": t, "eta": eta, "v": v, "W": W, "x": x, "tau": rng.normal(0.0, 100.0, 3),
                    "k1": rng.normal(0.0, 1.0, loop.n_states), "dt": float(10.0 ** rng.uniform(-4, -2)),
                    "p": p, "ratio": np.abs(z1) / Nb})
    return pts


def _args(fn_spec, pt):
    return [pt[port["name"]] for port in fn_spec["inputs"]]


def _rel_diff(c, r):
    c, r = np.asarray(c, float).ravel(), np.asarray(r, float).ravel()
    diff = np.abs(c - r)
    scale = np.maximum(np.abs(r), np.finfo(float).tiny)
    return float(np.max(np.where(diff == 0, 0.0, diff / scale))) if diff.size else 0.0


def _compare_all(lib, loop, rng, n):
    refs = codegen.reference_functions(loop, "rk4")
    assert set(refs) == set(lib.function_names())
    pts = _points(loop, rng, n)
    worst = {}
    for name in lib.function_names():
        spec = lib.manifest["functions"][name]
        c_fn, r_fn = lib.function(name), refs[name]
        w = 0.0
        for pt in pts:
            args = _args(spec, pt)
            c_out = c_fn(*args)
            c_out = c_out if isinstance(c_out, tuple) else (c_out,)
            r_out = r_fn(*args)
            r_out = r_out if isinstance(r_out, (list, tuple)) else [r_out]
            assert len(c_out) == len(r_out)
            for co, ro in zip(c_out, r_out):
                ro = np.asarray(ro, float).ravel()
                assert np.asarray(co).ravel().shape == ro.shape
                w = max(w, _rel_diff(co, ro))
        worst[name] = w
    return worst, pts


# -------------------------------------------------------------------------------------------------
# the Functions as generated (no compiler needed)
# -------------------------------------------------------------------------------------------------


def test_library_step_is_the_simulator_step_in_the_vm(nn_prep, rng):
    """The structured Functions (one CSE'd monitor, MX wrappers) compute what simulate.step_function does."""
    loop = nn_prep.loop
    lib = codegen.library_functions(loop, "rk4")
    ref = codegen.reference_functions(loop, "rk4")
    assert lib["sblf_closed_loop_monitor"].n_instructions() < 0.6 * loop.rhs.n_instructions()  # CSE pays
    for pt in _points(loop, rng, 6):
        a = lib["sblf_rk4_step"](pt["t"], pt["x"], pt["dt"])
        b = ref["sblf_rk4_step"](pt["t"], pt["x"], pt["dt"])
        for u, w in zip(a, b):
            assert np.array_equal(np.asarray(u), np.asarray(w))
        k1 = loop.rhs(pt["t"], pt["x"])
        assert np.array_equal(np.asarray(lib["sblf_rk4_step_k1"](pt["t"], pt["x"], k1, pt["dt"])), np.asarray(a[0]))


# -------------------------------------------------------------------------------------------------
# every generated function against its CasADi Function
# -------------------------------------------------------------------------------------------------


@pytest.mark.needs_cc
@pytest.mark.slow
def test_generated_nn_functions_match_casadi_at_1000_points(nn_lib, nn_prep):
    worst, pts = _compare_all(nn_lib, nn_prep.loop, np.random.default_rng(2024), N_POINTS)
    assert max(max(p["ratio"]) for p in pts) >= 1.0 - 1e-6 - 1e-12  # the barrier was approached
    assert len(worst) >= 10 and max(worst.values()) <= REL_TOL, worst


@pytest.mark.needs_cc
@pytest.mark.parametrize("law,parametric", [("sblf-ideal", False), ("sblf-ideal", True), ("quad-ideal", False)])
def test_generated_ideal_functions_match_casadi_at_1000_points(cache_dir, law, parametric):
    _need_cc()
    prep = prepare(None, law, "printed", parametric=parametric)
    lib = codegen.build_library(prep.loop, "rk4", cache=BuildCache(cache_dir))
    assert lib.n_p == (prep.loop.p_value.size if parametric else 0)
    worst, _ = _compare_all(lib, prep.loop, np.random.default_rng(7), N_POINTS)
    assert max(worst.values()) <= REL_TOL, worst


# -------------------------------------------------------------------------------------------------
# the compiled backend against the CasADi backend
# -------------------------------------------------------------------------------------------------


def _assert_chunks_equal(a, b, atol=0.0):
    assert a.k_last == b.k_last and a.flag == b.flag and a.flag_index == b.flag_index
    assert a.first_violation_k == b.first_violation_k
    np.testing.assert_array_equal(a.k_store, b.k_store)
    assert a.x_store.shape == b.x_store.shape
    np.testing.assert_allclose(a.x_store, b.x_store, rtol=0, atol=atol)
    np.testing.assert_allclose(a.x_last, b.x_last, rtol=0, atol=atol)
    np.testing.assert_allclose(a.max_ratio, b.max_ratio, rtol=1e-15, atol=0)
    np.testing.assert_allclose(a.max_abs_tau, b.max_abs_tau, rtol=1e-15, atol=0)


@pytest.mark.needs_cc
@pytest.mark.slow
def test_c_backend_equals_casadi_backend_on_sblf_nn_over_2s(cache_dir):
    """2 s of sblf-nn under the paper-high-gain scenario (within its barriers throughout), one parametric library."""
    _need_cc()
    from sblf_tools.paper.config import scenario_overlay

    prep = prepare(scenario_overlay("paper-high-gain"), "sblf-nn", "printed", parametric=True)
    loop, x0 = prep.loop, prep.x0()
    c = codegen.CBackend(loop, "rk4", cache=BuildCache(cache_dir))
    vm = CasadiBackend(loop, "rk4")
    a = c.advance(0, x0, 2000, 1e-3, 10, True, 1e8)
    b = vm.advance(0, x0, 2000, 1e-3, 10, True, 1e8)
    assert a.k_last == 2000 and a.flag == FLAG_OK and a.first_violation_k is None
    assert np.abs(a.x_store - b.x_store).max() <= 1e-9
    _assert_chunks_equal(a, b, atol=1e-9)


@pytest.mark.needs_cc
@pytest.mark.slow
def test_c_backend_equals_casadi_backend_on_the_paper_run(nn_lib, nn_prep, cache_dir):
    """The paper scenario: both backends stop at the psi barrier at t = 0.875 s, with the same message."""
    loop, x0 = nn_prep.loop, nn_prep.x0()
    c = codegen.CBackend(loop, "rk4", cache=BuildCache(cache_dir))
    assert c.library.key == nn_lib.key and not c.library.built  # reused, not recompiled
    prep = prepare({"sim": {"t_final": 2.0}}, "sblf-nn", "printed")
    rc, _ = run(prep, backend=c)
    rv, _ = run(prep, backend="casadi")
    assert rc.status == rv.status == "barrier" and rc.message == rv.message and "t = 0.875" in rc.message
    assert rc.backend == "c" and rv.backend == "casadi"
    assert set(rc.arrays) == set(rv.arrays)
    for name in rv.arrays:
        np.testing.assert_allclose(rc.arrays[name], rv.arrays[name], rtol=0, atol=1e-9, err_msg=name)
    assert rc.metrics == rv.metrics
    # past the barrier (recorded, not stopped) the printed law diverges: at the same step in both
    a = c.advance(0, x0, 2000, 1e-3, 10, False, 1e8)
    b = CasadiBackend(loop, "rk4").advance(0, x0, 2000, 1e-3, 10, False, 1e8)
    assert a.first_violation_k == 875 and a.flag == FLAG_DIVERGED
    _assert_chunks_equal(a, b, atol=1e-9)


@pytest.mark.needs_cc
def test_c_backend_stop_conditions_at_the_same_step(ideal_lib, ideal_prep, cache_dir):
    loop, x0 = ideal_prep.loop, ideal_prep.x0()
    c = codegen.CBackend(loop, "rk4", cache=BuildCache(cache_dir))
    vm = CasadiBackend(loop, "rk4")
    # divergence: |eta_y| = 9.5 > limit at the first step
    a, b = c.advance(0, x0, 50, 1e-3, 10, True, 5.0), vm.advance(0, x0, 50, 1e-3, 10, True, 5.0)
    assert a.flag == FLAG_DIVERGED and a.k_last == 1 and a.flag_index == 1
    _assert_chunks_equal(a, b)
    # non-finite: a finite state whose right-hand side overflows
    x_big = x0.copy()
    x_big[3] = 1e200
    a, b = c.advance(0, x_big, 50, 1e-3, 10, True, np.inf), vm.advance(0, x_big, 50, 1e-3, 10, True, np.inf)
    assert a.flag == FLAG_NONFINITE and a.k_last == 1
    _assert_chunks_equal(a, b)
    # barrier: start just inside the x barrier, drift out within a few steps
    x_edge = x0.copy()
    x_edge[0] = paper_reference_closed_form(np.array([0.0]))[0][0, 0] + 0.2 * (1 - 1e-9)
    x_edge[3] = 3.0
    a, b = c.advance(0, x_edge, 50, 1e-3, 10, True, 1e8), vm.advance(0, x_edge, 50, 1e-3, 10, True, 1e8)
    assert a.flag == FLAG_BARRIER and a.flag_index == 0 and 1 <= a.k_last < 50
    _assert_chunks_equal(a, b)
    # storing from an offset: rows at multiples of store_every plus the stopping row
    a, b = c.advance(7, x0, 25, 1e-3, 10, True, 1e8), vm.advance(7, x0, 25, 1e-3, 10, True, 1e8)
    assert a.flag == FLAG_OK and a.k_store.tolist() == [10, 20, 30] and a.k_last == 32
    _assert_chunks_equal(a, b)
    # n = 0 is a no-op
    a = c.advance(3, x0, 0, 1e-3, 1, True, 1e8)
    assert a.k_last == 3 and np.array_equal(a.x_last, x0) and a.x_store.shape == (0, loop.n_states)


@pytest.mark.needs_cc
def test_c_backend_is_chunking_independent_and_supports_euler(ideal_prep, cache_dir):
    _need_cc()
    loop, x0 = ideal_prep.loop, ideal_prep.x0()
    c = codegen.CBackend(loop, "rk4", cache=BuildCache(cache_dir))
    whole = c.advance(0, x0, 600, 1e-3, 1, True, 1e8)
    parts, k, x = [], 0, x0
    for _ in range(3):
        ch = c.advance(k, x, 200, 1e-3, 1, True, 1e8)
        parts.append(ch.x_store)
        k, x = ch.k_last, ch.x_last
    assert np.array_equal(np.concatenate(parts), whole.x_store)
    ce = codegen.CBackend(loop, "euler", cache=BuildCache(cache_dir))
    assert "sblf_euler_step" in ce.library.function_names()
    vm = CasadiBackend(loop, "euler")
    _assert_chunks_equal(ce.advance(0, x0, 300, 1e-3, 7, True, 1e8), vm.advance(0, x0, 300, 1e-3, 7, True, 1e8))


@pytest.mark.needs_cc
def test_parametric_library_serves_several_parameter_values(cache_dir):
    _need_cc()
    prep = prepare(None, "sblf-ideal", "printed", parametric=True)
    loop, x0 = prep.loop, prep.x0()
    c = codegen.CBackend(loop, "rk4", cache=BuildCache(cache_dir))
    vm = CasadiBackend(loop, "rk4")
    finals = []
    for scale in (1.0, 0.5):
        p = loop.p_value.copy()
        p[3:] *= scale  # gains and rates; Nb kept
        c.p_value = vm.p_value = p
        a, b = c.advance(0, x0, 400, 1e-3, 50, True, 1e8), vm.advance(0, x0, 400, 1e-3, 50, True, 1e8)
        _assert_chunks_equal(a, b)
        finals.append(a.x_last)
    assert not np.allclose(finals[0], finals[1])  # the parameters reached the C code
    c.p_value = loop.p_value[:-1]
    with pytest.raises(ValueError, match=r"p_value must have shape"):
        c.advance(0, x0, 1, 1e-3, 1, True, 1e8)


# -------------------------------------------------------------------------------------------------
# the standalone program
# -------------------------------------------------------------------------------------------------


def _read_csv(path_or_text):
    text = Path(path_or_text).read_text() if isinstance(path_or_text, Path) else path_or_text
    lines = text.strip().splitlines()
    header = lines[0].split(",")
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    return header, data


@pytest.mark.needs_cc
@pytest.mark.slow
def test_standalone_program_csv_matches_python_run(nn_lib, nn_prep, tmp_path):
    loop, x0 = nn_prep.loop, nn_prep.x0()
    x0_file = tmp_path / "x0.txt"
    x0_file.write_text("# initial state\n" + "\n".join(repr(float(v)) for v in x0) + "\n")
    out = tmp_path / "run.csv"
    proc = subprocess.run([str(nn_lib.program), "--x0", str(x0_file), "-n", "300", "--every", "10", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    header, data = _read_csv(out)
    n = loop.n_states
    assert header[:8] == ["k", "t", "eta_x", "eta_y", "eta_psi", "v_u", "v_v", "v_r"] and len(header) == 2 + n + 6
    ref = CasadiBackend(loop, "rk4").advance(0, x0, 300, 1e-3, 10, True, 1e8)
    assert data[:, 0].astype(int).tolist() == [0, *ref.k_store.tolist()]
    states = np.vstack([x0, ref.x_store])
    assert _rel_diff(data[:, 2 : 2 + n], states) <= REL_TOL
    ratio, tau = loop.monitor.map(len(states))(data[:, 1][None, :], states.T)
    assert _rel_diff(data[:, 2 + n : 5 + n], np.asarray(ratio).T) <= REL_TOL
    assert _rel_diff(data[:, 5 + n :], np.asarray(tau).T) <= REL_TOL
    # the paper scenario stops at the psi barrier: exit code 3, the stopping row written
    proc = subprocess.run([str(nn_lib.program), "--x0-values", ",".join(repr(float(v)) for v in x0[:6]), "-n", "1000",
                           "--every", "500"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3 and "barrier reached at t = 0.875" in proc.stderr and "psi" in proc.stderr
    _, data = _read_csv(proc.stdout)
    assert data[:, 0].astype(int).tolist() == [0, 500, 875] and data[-1, 2 + n + 2] >= 1.0


@pytest.mark.needs_cc
def test_standalone_program_refuses_bad_input(ideal_lib, tmp_path):
    prog = str(ideal_lib.program)
    cases = [
        (["--x0-values", "0.05,9.5,nan,0.2,0,0"], "not finite"),
        (["--x0-values", "0.05,9.5,0.0873,0.2,0"], "got 5 values; valid: 6"),
        (["--x0-values", "0.05,9.5,0.0873,0.2,0,0", "--dt", "-1"], "--dt = -1 is out of range"),
        (["--x0-values", "0.05,9.5,0.0873,0.2,0,0", "--every", "0"], "--every = 0 is out of range"),
        (["--x0", str(tmp_path / "missing.txt")], "cannot open"),
        ([], "exactly one of --x0"),
    ]
    for args, needle in cases:
        proc = subprocess.run([prog, *args], capture_output=True, text=True, timeout=60)
        assert proc.returncode in (1, 2) and needle in proc.stderr, (args, proc.returncode, proc.stderr)
    ok = subprocess.run([prog, "--x0-values", "0.05,9.5,0.0873,0.2,0,0", "-n", "3", "--quiet"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stderr == "" and len(ok.stdout.strip().splitlines()) == 1 + 4


# -------------------------------------------------------------------------------------------------
# loading guards and input checks
# -------------------------------------------------------------------------------------------------


@pytest.mark.needs_cc
def test_generated_functions_refuse_bad_shapes_and_nan(ideal_lib, ideal_prep):
    alpha1 = ideal_lib.function("sblf_alpha1")
    eta = ideal_prep.x0()[:3]
    assert alpha1(0.1, eta).shape == (3,)
    raw = ca.external("sblf_alpha1", str(ideal_lib.so_path))
    assert np.asarray(raw(0.1, 1.0)).shape == (3, 1)  # the pitfall: CasADi broadcasts a scalar silently
    with pytest.raises(ValueError, match=r"sblf_alpha1: input 'eta' must have shape \(3,\) or \(3, 1\), got \(\)"):
        alpha1(0.1, 1.0)
    with pytest.raises(ValueError, match=r"input 'eta' must have shape .* got \(1, 3\)"):
        alpha1(0.1, eta[None, :])
    with pytest.raises(ValueError, match=r"input 'eta' must have shape .* got \(2,\)"):
        alpha1(0.1, eta[:2])
    with pytest.raises(ValueError, match=r"input 't' must have shape"):
        alpha1(np.zeros(3), eta)
    bad = eta.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match=r"sblf_alpha1: input 'eta'\[2\] = nan is not finite"):
        alpha1(0.1, bad)
    with pytest.raises(TypeError, match=r"takes 2 inputs \(t, eta\)"):
        alpha1(0.1)
    with pytest.raises(KeyError, match="valid: "):
        ideal_lib.function("sblf_nope")
    c = codegen.CBackend(ideal_prep.loop, "rk4")
    x0 = ideal_prep.x0()
    with pytest.raises(ValueError, match=r"x0 must have shape \(6,\), got \(5,\)"):
        c.advance(0, x0[:5], 1, 1e-3, 1, True, 1e8)
    x_nan = x0.copy()
    x_nan[4] = np.inf
    with pytest.raises(ValueError, match=r"non-finite entry v_v \(sway\) = inf"):
        c.advance(0, x_nan, 1, 1e-3, 1, True, 1e8)
    for kwargs, needle in [({"dt": 0.0}, "dt = 0.0"), ({"store_every": 0}, "store_every = 0"), ({"n": -1}, "n = -1"),
                           ({"k0": 1.5}, "k0 = 1.5"), ({"limit": float("nan")}, "limit = nan")]:
        args = {"k0": 0, "x0": x0, "n": 1, "dt": 1e-3, "store_every": 1, "stop_on_barrier": True, "limit": 1e8}
        args.update(kwargs)
        with pytest.raises(ValueError, match=needle):
            c.advance(**args)


@pytest.mark.needs_cc
def test_loading_refuses_a_float_casadi_real_library(ideal_lib, tmp_path):
    """The same source compiled with casadi_real = float loads in CasADi without complaint; we refuse it."""
    fake = tmp_path / "fake"
    fake.mkdir()
    for name in ("sblf_codegen.c", "sblf_codegen.h"):
        (fake / name).write_text((ideal_lib.path / name).read_text())
    cc = codegen.find_compiler()
    subprocess.run([*cc.argv, "-std=c99", "-fPIC", "-shared", "-Dcasadi_real=float", "sblf_codegen.c", "-o",
                    "libsblf_codegen.so", "-lm"], cwd=fake, check=True, capture_output=True)
    with pytest.raises(RuntimeError, match=r"casadi_real is 4 bytes, expected 8"):
        codegen.CompiledLibrary(fake, ideal_lib.manifest)


@pytest.mark.needs_cc
def test_manifest_describes_functions_compiler_and_versions(ideal_lib, ideal_prep):
    m = ideal_lib.manifest
    assert ideal_lib.path.name == "lib-" + m["hash"][:24] and len(m["hash"]) == 64
    fns = codegen.library_functions(ideal_prep.loop, "rk4")
    for name, fn in fns.items():
        spec = m["functions"][name]
        assert [p["name"] for p in spec["inputs"]] == fn.name_in()
        assert [p["shape"] for p in spec["outputs"]] == [list(fn.size_out(i)) for i in range(fn.n_out())]
        assert all(p["dense"] for p in spec["outputs"])
    for name in ("sblf_alpha1", "sblf_alpha1_dot", "sblf_tau", "sblf_w_dot", "sblf_vessel_rhs", "sblf_closed_loop_rhs",
                 "sblf_rk4_step", "sblf_rollout"):
        assert name in m["functions"]
    flags = m["compiler"]["cflags"]
    for f in ("-std=c99", "-Wall", "-Wextra", "-Werror"):
        assert f in flags
    silenced = [f for f in flags if f.startswith("-Wno-")]
    assert silenced == list(m["compiler"]["silenced_warnings"]) == ["-Wno-unused-parameter"]
    assert m["casadi_version"] == ca.__version__ and m["casadi_real"] == "double" and m["compiler"]["version"]
    header = (ideal_lib.path / "sblf_codegen.h").read_text()
    assert "int sblf_rollout(" in header and "#define SBLF_N_STATES 6" in header


# -------------------------------------------------------------------------------------------------
# the build cache
# -------------------------------------------------------------------------------------------------


def _lib_dirs(root: Path):
    return sorted(p.name for p in root.glob("lib-*"))


@pytest.mark.needs_cc
def test_cache_reuses_unchanged_and_rebuilds_changed(tmp_path, ideal_prep):
    _need_cc()
    cache = BuildCache(tmp_path / "c")
    a = codegen.build_library(ideal_prep.loop, "rk4", cache=cache)
    so_mtime = a.so_path.stat().st_mtime_ns
    b = codegen.build_library(prepare(None, "sblf-ideal", "printed").loop, "rk4", cache=cache)  # a fresh, equal graph
    assert a.built and not b.built and b.key == a.key and b.so_path.stat().st_mtime_ns == so_mtime
    c = codegen.build_library(ideal_prep.loop, "rk4", codegen.BuildOptions(opt="-O1"), cache=cache)
    assert c.built and c.key != a.key
    d = codegen.build_library(prepare({"gains": {"K2": [900.0, 1600.0, 110.0]}}, "sblf-ideal", "printed").loop, "rk4",
                              cache=cache)
    assert d.built and d.key not in (a.key, c.key)
    wrapper = tmp_path / "mycc"
    wrapper.write_text(f"#!/bin/sh\nexec {' '.join(codegen.find_compiler().argv)} \"$@\"\n")
    wrapper.chmod(0o755)
    e = codegen.build_library(ideal_prep.loop, "rk4", codegen.BuildOptions(cc=str(wrapper)), cache=cache)
    assert e.built and e.key not in (a.key, c.key, d.key)  # another compiler is another key
    assert len(_lib_dirs(cache.root)) == 4
    # a damaged entry is never loaded: it is detected by its file hashes and rebuilt
    with open(a.path / "libsblf_codegen.so", "ab") as fh:
        fh.write(b"\0")
    assert cache.lookup(a.key) is None
    f = codegen.build_library(ideal_prep.loop, "rk4", cache=cache)
    assert f.built and f.key == a.key and cache.lookup(a.key) is not None


def _slow_cc(tmp_path: Path, seconds: float) -> Path:
    """A compiler wrapper that sleeps before each compile (-c), to catch a build mid-compile."""
    wrapper = tmp_path / f"slowcc{seconds:g}"
    cc = " ".join(codegen.find_compiler().argv)
    wrapper.write_text(f'#!/bin/sh\nfor a in "$@"; do [ "$a" = "-c" ] && sleep {seconds}; done\nexec {cc} "$@"\n')
    wrapper.chmod(0o755)
    return wrapper


_BUILD_SCRIPT = textwrap.dedent(
    """
    import json, sys
    from sblf_tools import codegen
    from sblf_tools.codegen.cache import BuildCache
    from sblf_tools import prepare
    lib = codegen.build_library(prepare(None, "sblf-ideal", "printed").loop, "rk4",
                                codegen.BuildOptions(cc=sys.argv[2]), cache=BuildCache(sys.argv[1]))
    print(json.dumps({"built": lib.built, "path": str(lib.path), "key": lib.key}))
    """
)


@pytest.mark.needs_cc
def test_killed_build_leaves_nothing_loadable(tmp_path):
    _need_cc()
    root = tmp_path / "c"
    slow = _slow_cc(tmp_path, 30)
    proc = subprocess.Popen([sys.executable, "-c", _BUILD_SCRIPT, str(root), str(slow)], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    try:
        deadline = time.time() + 60
        while not list(root.glob("tmp-*/sblf_codegen.c")):
            assert proc.poll() is None and time.time() < deadline, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        time.sleep(0.3)  # inside the (sleeping) compiler now
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert _lib_dirs(root) == [] and len(list(root.glob("tmp-*"))) == 1
    # the half-written directory is never loaded: the next builder of the key (same compiler path,
    # hence same key; the wrapper no longer sleeps) compiles afresh and removes the dead one's directory
    slow.write_text(slow.read_text().replace("sleep 30", "sleep 0"))
    out = subprocess.run([sys.executable, "-c", _BUILD_SCRIPT, str(root), str(slow)], capture_output=True, text=True,
                         cwd=REPO, timeout=120, check=True)
    res = json.loads(out.stdout)
    assert res["built"] and _lib_dirs(root) == [Path(res["path"]).name]
    assert list(root.glob("tmp-*")) == []


@pytest.mark.needs_cc
def test_concurrent_builders_of_one_key_build_once(tmp_path):
    _need_cc()
    root = tmp_path / "c"
    slow = _slow_cc(tmp_path, 1)
    procs = [subprocess.Popen([sys.executable, "-c", _BUILD_SCRIPT, str(root), str(slow)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=REPO) for _ in range(3)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
        results.append(json.loads(out))
    assert sum(r["built"] for r in results) == 1
    assert len({r["path"] for r in results}) == 1 and len({r["key"] for r in results}) == 1
    assert _lib_dirs(root) == [Path(results[0]["path"]).name] and list(root.glob("tmp-*")) == []


@pytest.mark.needs_cc
def test_failed_compile_reports_and_publishes_nothing(tmp_path, ideal_prep):
    _need_cc()
    cache = BuildCache(tmp_path / "c")
    with pytest.raises(codegen.CompileError, match=r"C compilation failed(.|\n)*-Wsuch-warning-xyz"):
        codegen.build_library(ideal_prep.loop, "rk4", codegen.BuildOptions(extra_cflags=("-Wsuch-warning-xyz",)),
                              cache=cache)
    assert _lib_dirs(cache.root) == [] and list(cache.root.glob("tmp-*")) == []


@pytest.mark.needs_cc
def test_cli_codegen_and_cache_commands(tmp_path, cache_dir):
    _need_cc()
    env = {**os.environ, "SBLF_CACHE_DIR": str(tmp_path / "cli-cache")}
    out = tmp_path / "gen"

    def sblf(*args):
        return subprocess.run([sys.executable, "-m", "sblf_tools", *args], capture_output=True, text=True, env=env,
                              cwd=REPO, timeout=300)

    r = sblf("codegen", "--law", "sblf-ideal", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "compiled in" in r.stderr
    for name in ("sblf_codegen.c", "sblf_codegen.h", "libsblf_codegen.so", "sblf_sim", "sblf_sim.c", "manifest.json",
                 "x0.txt", "Makefile"):
        assert (out / name).is_file(), name
    m = json.loads((out / "manifest.json").read_text())
    assert m["model"]["law"] == "sblf-ideal" and m["scenario"]["dt"] == 1e-3 and len(m["hash"]) == 64
    sim = subprocess.run([str(out / "sblf_sim"), "--x0", str(out / "x0.txt"), "-n", "5", "--quiet"],
                         capture_output=True, text=True, timeout=60)
    assert sim.returncode == 0 and len(sim.stdout.strip().splitlines()) == 7
    r = sblf("codegen", "--law", "sblf-ideal", "--out", str(tmp_path / "gen2"))
    assert r.returncode == 0 and "reused the cached build" in r.stderr
    r = sblf("cache", "info")
    assert r.returncode == 0 and str(tmp_path / "cli-cache") in r.stdout and "1 entries" in r.stdout
    assert "sblf-ideal/printed/paper  rk4, 6 states, params " in r.stdout
    r = sblf("cache", "clear")
    assert r.returncode == 0 and "removed 1 directories" in r.stdout
    r = sblf("cache", "info", "--json")
    assert json.loads(r.stdout)["entries"] == []
    r = sblf("codegen", "--law", "sblf-ideal", "--config", str(tmp_path / "nope.toml"), "--out", str(out))
    assert r.returncode == 2 and "config file not found" in r.stderr
