"""What the reference integrator evaluates: the closed loop's right-hand side with its monitors (compiled C or the
CasADi VM), the exact Jacobian for the implicit methods, the reference eta_d(t) and the loop's ratio at many points."""

from __future__ import annotations

import ctypes
from typing import Callable

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..design.closed_loop import ClosedLoop
from .simulate import is_symmetric

__all__ = ["RhsEvaluator", "compiled_evaluator", "casadi_evaluator"]


class RhsEvaluator:
    """(x_dot, ratio = |z1|/Nb, tau) at (t, x), counting evaluations."""

    name = "?"

    def __init__(self):
        self.n_eval = 0

    def monitor(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.monitor(t, x)[0]


class _CompiledEvaluator(RhsEvaluator):
    name = "compiled C (sblf_eval_monitor)"

    def __init__(self, library, n_states: int, p_value: np.ndarray | None, n_axes: int = 3):
        super().__init__()
        self.fn = library.dll.sblf_eval_monitor
        vp = ctypes.c_void_p
        self.fn.argtypes = [ctypes.c_double, vp, vp, vp, vp, vp]
        self.fn.restype = ctypes.c_int
        self.x = np.zeros(n_states)
        self.x_dot = np.zeros(n_states)
        self.ratio = np.zeros(n_axes)
        self.tau = np.zeros(n_axes)
        self.p = np.ascontiguousarray(p_value if p_value is not None and len(p_value) else np.zeros(1), dtype=float)
        # the buffers are fixed: their addresses once (ndarray.ctypes builds an object per access, ~4 us each,
        # and the reference integrator calls this ~3e5 times per run)
        self._ptrs = tuple(a.ctypes.data for a in (self.x, self.p, self.x_dot, self.ratio, self.tau))

    def _call(self, t, x) -> bool:
        """Evaluate into the buffers; False when x is not finite (the C guard refuses it: NaN is propagated)."""
        self.x[:] = x
        px, pp, pxd, pr, pt = self._ptrs
        rc = self.fn(float(t), px, pp, pxd, pr, pt)
        if rc != 0:
            if not np.isfinite(self.x).all():
                return False
            raise RuntimeError(f"sblf_eval_monitor failed with code {rc} at t = {t!r}")
        return True

    def monitor(self, t, x):
        self.n_eval += 1
        if not self._call(t, x):
            nan = np.full(self.x.size, np.nan)
            return nan, np.full(self.ratio.size, np.nan), np.full(self.tau.size, np.nan)
        return self.x_dot.copy(), self.ratio.copy(), self.tau.copy()

    def rhs(self, t, x):  # the solver's stage evaluations need x_dot only
        self.n_eval += 1
        if not self._call(t, x):
            return np.full(self.x.size, np.nan)
        return self.x_dot.copy()


class _CasadiEvaluator(RhsEvaluator):
    name = "CasADi VM"

    def __init__(self, loop: ClosedLoop, p_value: np.ndarray | None):
        super().__init__()
        self.extra = [p_value] if loop.is_parametric else []
        self.rhs_fn = loop.rhs
        d = loop.design
        ins = [d.t, loop.x] + ([d.p] if loop.is_parametric else [])
        # one graph for the three outputs (CSE), as the compiled library's monitor
        if is_symmetric(loop):
            ratio, tau = ca.fabs(d.z1) / d.Nb_expr, d.tau
        else:
            ratio, tau = loop.monitor(*ins)
        self.mon_fn = ca.Function("sblf_closed_loop_monitor_vm", ins, [loop.x_dot, ratio, tau], {"cse": True})

    def rhs(self, t, x):  # the solver's stage evaluations need x_dot only
        self.n_eval += 1
        return np.asarray(self.rhs_fn(t, x, *self.extra)).ravel()

    def monitor(self, t, x):
        self.n_eval += 1
        x_dot, ratio, tau = self.mon_fn(t, x, *self.extra)
        return np.asarray(x_dot).ravel(), np.asarray(ratio).ravel(), np.asarray(tau).ravel()


def compiled_evaluator(loop: ClosedLoop, library, p_value=None) -> RhsEvaluator:
    """The closed loop of a loaded :class:`~sblf_tools.codegen.CompiledLibrary` (its CSE'd monitor)."""
    return _CompiledEvaluator(library, loop.n_states, loop.p_value if p_value is None else p_value, loop.n_axes)


def casadi_evaluator(loop: ClosedLoop, p_value=None) -> RhsEvaluator:
    return _CasadiEvaluator(loop, loop.p_value if p_value is None else p_value)


def jacobian_evaluator(loop: ClosedLoop, p_value, dense: bool) -> Callable:
    """The exact d(x_dot)/dx by CasADi AD, sparse (CSC) or dense, for the implicit methods."""
    fn = loop.jacobian_x  # built once per loop
    extra = [p_value] if loop.is_parametric else []
    rows, cols = (np.asarray(v) for v in fn.sparsity_out(0).get_triplet())
    n = loop.n_states

    def jac(t, x):
        values = np.asarray(fn(t, x, *extra).nonzeros())
        mat = sp.csc_matrix((values, (rows, cols)), shape=(n, n))
        return mat.toarray() if dense else mat

    return jac


def reference_eta_d(loop: ClosedLoop) -> Callable[[np.ndarray], np.ndarray]:
    ref = loop.design.reference
    fn = ca.Function("sblf_eta_d", [ref.t], [ref.eta_d])
    cache: dict[int, ca.Function] = {}

    def eta_d(ts: np.ndarray) -> np.ndarray:  # (m,) -> (m, n_axes)
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        m = cache.get(len(ts))
        if m is None:
            m = cache[len(ts)] = fn.map(len(ts))
        return np.asarray(m(ts[None, :])).T

    return eta_d


def ratio_evaluator(loop: ClosedLoop, extra: list) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """ratio_i(t, x) of the loop's own ``z1_ratio`` at m points, (m,), (m, n_states) -> (m, n_axes)."""
    fn = loop.z1_ratio
    cache: dict[int, ca.Function] = {}

    def ratio(ts: np.ndarray, xs: np.ndarray) -> np.ndarray:
        m = cache.get(len(ts))
        if m is None:
            m = cache[len(ts)] = fn.map(len(ts))
        return np.asarray(m(np.asarray(ts, dtype=float)[None, :], np.asarray(xs, dtype=float).T, *extra)).T

    return ratio
