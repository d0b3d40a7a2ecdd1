"""The compiled backend: the fixed-step loop in C, one call per chunk."""

from __future__ import annotations

import numpy as np

from ..cache import BuildCache
from ..closed_loop import ClosedLoop
from ..simulate import Chunk, check_sampling
from .build import DEFAULT_NOTE, build_library
from .compiler import BuildOptions
from .library import _ROLLOUT_ERRORS, _ptr

__all__ = ["CBackend"]


def _as_int(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} = {value!r} is out of range; valid: an integer >= {lo}")
    return int(value)


class CBackend:
    """The compiled backend: the step loop runs in C (``sblf_rollout``), one call per chunk.

    Same :class:`~sblf_tools.simulate.Chunk` as :class:`~sblf_tools.simulate.CasadiBackend` for the
    same arguments, bitwise (see the module docstring). Construction compiles the library on first
    use of a model (~3 s for the NN law) and loads it from the build cache afterwards.

    Parameters
    ----------
    loop : ClosedLoop
    method : {"rk4", "euler"}
    p_value : array, optional
        Runtime parameters of a parametric loop (default ``loop.p_value``); may be reassigned
        between runs (a sweep re-uses one compiled library).
    options : BuildOptions, optional
        ``BuildOptions(fast=True)``: the opt-in fast mode (not bitwise equal to the CasADi backend; see
        BuildOptions). ``self.fast`` tells which mode was built.
    cache : BuildCache, optional
    label : str, optional
        Recorded in the manifest of a new build (``sblf cache info``), e.g. ``"sblf-nn/printed/paper"``.
    note : callable or None, optional
        Called with one line just before an actual compile; default: stderr (see ``set_build_notes``),
        None: silent.
    """

    name = "c"

    def __init__(self, loop: ClosedLoop, method: str = "rk4", p_value=None, *, options: BuildOptions | None = None,
                 cache: BuildCache | None = None, label: str | None = None, note=DEFAULT_NOTE):
        self.loop = loop
        self.method = method
        self.library = build_library(loop, method, options=options, cache=cache, label=label, note=note)
        self.fast = bool(options is not None and options.fast)
        if self.library.n_states != loop.n_states:  # pragma: no cover - the key covers it
            raise RuntimeError(f"library has {self.library.n_states} states, the loop {loop.n_states}")
        self.p_value = loop.p_value if p_value is None else p_value
        self.sampling = None  # a sampled-data loop's Sampling (noise, steps per sample, period): set per run

    def _p(self) -> np.ndarray:
        n_p = self.library.n_p
        if n_p == 0:
            return np.zeros(1)
        p = np.ascontiguousarray(self.p_value, dtype=np.float64)
        if p.shape != (n_p,):
            raise ValueError(f"p_value must have shape ({n_p},) (PARAM_LAYOUT), got {p.shape}")
        if not np.isfinite(p).all():
            i = int(np.argmin(np.isfinite(p)))
            raise ValueError(f"p_value[{i}] = {float(p[i])!r} is not finite; valid: finite numbers")
        return p

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit) -> Chunk:
        """Advance ``n`` steps from step ``k0`` (state ``x0`` at t = k0*dt); see CasadiBackend.advance."""
        loop = self.loop
        nx = loop.n_states
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        if x0.shape != (nx,):
            raise ValueError(f"x0 must have shape ({nx},), got {x0.shape}")
        finite = np.isfinite(x0)
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(f"x0 must be finite; non-finite entry {loop.labels[i]} = {float(x0[i])!r}")
        k0 = _as_int("k0", k0, 0)
        n = _as_int("n", n, 0)
        store_every = _as_int("store_every", store_every, 1)
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} is out of range; valid: a finite number > 0")
        limit = float(limit)
        if not limit > 0:
            raise ValueError(f"limit = {limit!r} is out of range; valid: a number > 0")
        p = self._p()
        capacity = n // store_every + 2
        k_store = np.zeros(capacity, dtype=np.int64)
        x_store = np.zeros((capacity, nx), dtype=np.float64)
        x_last = np.zeros(nx, dtype=np.float64)
        n_stored = np.zeros(1, dtype=np.int64)
        k_last = np.zeros(1, dtype=np.int64)
        max_ratio = np.zeros(3, dtype=np.float64)
        max_ratio_k = np.zeros(3, dtype=np.int64)
        max_tau = np.zeros(3, dtype=np.float64)
        first = np.zeros(1, dtype=np.int64)
        flag = np.zeros(1, dtype=np.int32)
        index = np.zeros(1, dtype=np.int32)
        args = (
            _ptr(x0), _ptr(p), k0, n, dt, store_every, int(bool(stop_on_barrier)), limit,
            capacity, _ptr(k_store), _ptr(x_store), None, None, _ptr(n_stored),
            _ptr(x_last), _ptr(k_last), _ptr(max_ratio), _ptr(max_ratio_k), _ptr(max_tau), _ptr(first), _ptr(flag),
            _ptr(index),
        )  # fmt: skip
        if loop.kind == "sampled":
            sampling = check_sampling(self.sampling, k0 + n)
            noise = np.ascontiguousarray(sampling.noise, dtype=np.float64)
            rc = self.library.rollout_sampled(*args, _ptr(noise), len(noise), sampling.every, sampling.period)
        else:
            rc = self.library.rollout(*args)
        if rc != 0:
            raise RuntimeError(f"sblf_rollout failed (code {rc}: {_ROLLOUT_ERRORS.get(rc, 'unknown')})")
        ns = int(n_stored[0])
        return Chunk(
            k_store=k_store[:ns].copy(),
            x_store=x_store[:ns].copy(),
            k_last=int(k_last[0]),
            x_last=x_last,
            max_ratio=max_ratio,
            max_abs_tau=max_tau,
            max_ratio_k=max_ratio_k,
            first_violation_k=None if first[0] < 0 else int(first[0]),
            flag=int(flag[0]),
            flag_index=int(index[0]),
        )
