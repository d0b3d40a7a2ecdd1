"""The compiled rollout's NN kernel (rollout.c.in, sblf_nn_monitor; codegen/functions.py, nn_kernel_functions).

The nominal adaptive-NN loop is generated split at the network: two small CSE'd SX Functions (sblf_nn_pre,
sblf_nn_post) around loops over the nodes (eqs. (5), (20)'s W^T S, (21)), and the rollout's RK4 step as C loops.
Every operation is the SX graph's, in its order, so the exact mode stays BITWISE equal to the CasADi backend:
these tests compare with ``np.array_equal``, not a tolerance.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from sblf_tools import codegen
from sblf_tools.codegen.cache import BuildCache
from sblf_tools.codegen.functions import nn_kernel_functions
from sblf_tools.paper.config import scenario_overlay
from sblf_tools.paper.preparation import prepare
from sblf_tools.sim.simulate import CasadiBackend

DT = 1e-3


def _need_cc():
    if not codegen.compiler_available():
        pytest.skip("no working C compiler; set CC or install gcc to run the compile tests")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return BuildCache(tmp_path_factory.mktemp("sblf-kernel-cache"))


def _unequal_box() -> dict:
    """nn-box with unequal node counts per output (the kernel's tails) and random-box (non +-1) centres."""
    cfg = copy.deepcopy(scenario_overlay("nn-box"))
    cfg["nn"]["nodes"] = [7, 5, 9]
    return cfg


def _assert_bitwise(a, b):
    assert a.k_last == b.k_last and a.flag == b.flag and a.flag_index == b.flag_index
    assert a.first_violation_k == b.first_violation_k
    assert np.array_equal(a.k_store, b.k_store)
    assert np.array_equal(a.x_store, b.x_store) and np.array_equal(a.x_last, b.x_last)
    assert np.array_equal(a.max_ratio, b.max_ratio) and np.array_equal(a.max_abs_tau, b.max_abs_tau)
    assert np.array_equal(a.max_ratio_k, b.max_ratio_k)


def test_kernel_applies_to_nominal_nn_loops_only():
    assert nn_kernel_functions(prepare(None, "sblf-nn", "printed").loop) is not None
    assert nn_kernel_functions(prepare(None, "quad-nn", "corrected").loop) is not None
    assert nn_kernel_functions(prepare(None, "sblf-ideal", "printed").loop) is None
    frozen = prepare({"nn": {"adapt": False}}, "sblf-nn", "printed").loop  # W_dot = 0: the unrolled monitor
    assert nn_kernel_functions(frozen) is None


@pytest.mark.parametrize("case", ["paper", "paper-parametric", "unequal-box", "quad-nn-corrected"])
def test_split_monitor_equals_the_closed_loop_graph_in_the_vm(case, rng):
    """The MX monitor over pre/post (what sblf_closed_loop_monitor now is) against loop.rhs/loop.monitor, bitwise,
    at states near the reference and with random weights."""
    law, variant, cfg, parametric = {
        "paper": ("sblf-nn", "printed", None, False),
        "paper-parametric": ("sblf-nn", "printed", None, True),
        "unequal-box": ("sblf-nn", "printed", _unequal_box(), False),
        "quad-nn-corrected": ("quad-nn", "corrected", None, False),
    }[case]
    loop = prepare(cfg, law, variant, parametric=parametric).loop
    kernel = nn_kernel_functions(loop, check_points=0)
    assert kernel is not None
    pm = [loop.p_value] if parametric else []
    for _ in range(25):
        t = float(rng.uniform(0.0, 20.0))
        x = np.concatenate([[0.5 * np.sin(0.5 * t), 10 * np.cos(1.1 * t), 0.5 * np.pi * np.sin(t)]
                            + rng.normal(0.0, 0.1, 3), rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, loop.n_weights)])
        got = kernel.monitor(t, x, *pm)
        want = (loop.rhs(t, x, *pm), *loop.monitor(t, x, *pm))
        for g, w in zip(got, want):
            assert np.array_equal(np.asarray(g), np.asarray(w))


@pytest.mark.needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("case", ["paper", "unequal-box-parametric"])
def test_compiled_kernel_rollout_is_bitwise_the_casadi_backend(case, cache):
    _need_cc()
    if case == "paper":
        prep = prepare(None, "sblf-nn", "printed")
    else:
        prep = prepare(_unequal_box(), "sblf-nn", "printed", parametric=True)
    c = codegen.CBackend(prep.loop, "rk4", cache=cache, note=None)
    assert c.library.manifest["model"]["nn_kernel"] is True
    assert c.library.manifest["functions"]["sblf_nn_pre"]["kind"] == "casadi-internal"
    assert "sblf_nn_pre" not in c.library.function_names()
    vm = CasadiBackend(prep.loop, "rk4")
    n = 400  # the paper's printed law stays inside its barriers up to 0.875 s
    _assert_bitwise(c.advance(0, prep.x0(), n, DT, 7, True, 1e8), vm.advance(0, prep.x0(), n, DT, 7, True, 1e8))
    # chunked and from a later step (k0 > 0: the global time index)
    a = c.advance(0, prep.x0(), 150, DT, 10, True, 1e8)
    _assert_bitwise(c.advance(150, a.x_last, 100, DT, 10, True, 1e8), vm.advance(150, a.x_last, 100, DT, 10, True, 1e8))


@pytest.mark.needs_cc
@pytest.mark.slow
def test_compiled_kernel_euler_and_monitor_are_bitwise(cache):
    _need_cc()
    prep = prepare(None, "sblf-nn", "printed")
    c = codegen.CBackend(prep.loop, "euler", cache=cache, note=None)
    vm = CasadiBackend(prep.loop, "euler")
    _assert_bitwise(c.advance(0, prep.x0(), 200, DT, 10, True, 1e8), vm.advance(0, prep.x0(), 200, DT, 10, True, 1e8))
    # the library's Function interface (the generated MX monitor) agrees too
    fn = c.library.function("sblf_closed_loop_monitor")
    x = prep.x0().copy()
    x[6:] = np.random.default_rng(3).normal(0.0, 1.0, x.size - 6)
    got = fn(0.3, x)
    want = (prep.loop.rhs(0.3, x), *prep.loop.monitor(0.3, x))
    for g, w in zip(got, want):
        assert np.array_equal(np.asarray(g).ravel(), np.asarray(w).ravel())


@pytest.mark.needs_cc
def test_generated_source_is_small(cache):
    """The node-wise work as loops: the NN law's C is a fraction of the former 486 KiB / 19.6k lines."""
    _need_cc()
    lib = codegen.build_library(prepare(None, "sblf-nn", "printed").loop, "rk4", cache=cache, note=None)
    assert lib.manifest["sizes"]["source_lines"] < 12000
    assert "sblf_nn_monitor" in (lib.path / "sblf_codegen.c").read_text()
