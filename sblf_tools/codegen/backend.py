"""The compiled backend: the fixed-step loop in C, one call per chunk."""

from __future__ import annotations

import numpy as np

from ..design.closed_loop import ClosedLoop
from ..sim.simulate import Chunk, check_sampling, noise_width
from .build import DEFAULT_NOTE, build_library
from .cache import BuildCache
from .compiler import BuildOptions
from .library import ROLLOUT_ERRORS, as_pointer

__all__ = ["CBackend"]


def _as_int(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} = {value!r} is out of range; valid: an integer >= {lo}")
    return int(value)


class CBackend:
    """The compiled backend: the step loop runs in C (``sblf_rollout``), one call per chunk.

    Same :class:`~sblf_tools.sim.simulate.Chunk` as :class:`~sblf_tools.sim.simulate.CasadiBackend` for the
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
            raise ValueError(f"p_value must have shape ({n_p},) (the design's param_layout), got {p.shape}")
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
        na = loop.n_axes
        max_ratio = np.zeros(na, dtype=np.float64)
        max_ratio_k = np.zeros(na, dtype=np.int64)
        max_tau = np.zeros(na, dtype=np.float64)
        first = np.zeros(1, dtype=np.int64)
        flag = np.zeros(1, dtype=np.int32)
        index = np.zeros(1, dtype=np.int32)
        args = (
            as_pointer(x0), as_pointer(p), k0, n, dt, store_every, int(bool(stop_on_barrier)), limit,
            capacity, as_pointer(k_store), as_pointer(x_store), None, None, as_pointer(n_stored),
            as_pointer(x_last), as_pointer(k_last), as_pointer(max_ratio), as_pointer(max_ratio_k), as_pointer(max_tau), as_pointer(first), as_pointer(flag),
            as_pointer(index),
        )  # fmt: skip
        if loop.kind == "sampled":
            sampling = check_sampling(self.sampling, k0 + n, noise_width(loop))
            noise = np.ascontiguousarray(sampling.noise, dtype=np.float64)
            rc = self.library.rollout_sampled(*args, as_pointer(noise), len(noise), sampling.every, sampling.period)
        else:
            rc = self.library.rollout(*args)
        if rc != 0:
            raise RuntimeError(f"sblf_rollout failed (code {rc}: {ROLLOUT_ERRORS.get(rc, 'unknown')})")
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


MAX_THREADS = 256


def rollout_batch(backend: CBackend, x0s, ps, n_steps: int, dt: float, *, store_every: int = 1,
                  stop_on_barrier: bool = True, limit: float = 1e8, threads: int = 1, samplings=None) -> list[Chunk]:
    """B independent runs of ``n_steps`` from step 0 in one C call on ``threads`` threads (``sblf_rollout_batch``).

    ``x0s`` (B, n_states), ``ps`` (B, n_p) (ignored for a loop without p), ``samplings`` a list of B
    :class:`~sblf_tools.sim.simulate.Sampling` with equal ``every``/``period`` for a sampled-data loop. Chunk b is
    bitwise ``backend.advance(0, x0s[b], n_steps, ...)`` with ``p_value = ps[b]``, for any thread count.
    """
    loop = backend.loop
    nx, n_p = loop.n_states, backend.library.n_p
    x0s = np.ascontiguousarray(x0s, dtype=np.float64)
    if x0s.ndim != 2 or x0s.shape[1] != nx or len(x0s) < 1:
        raise ValueError(f"x0s must have shape (B >= 1, {nx}), got {x0s.shape}")
    B = len(x0s)
    if not np.isfinite(x0s).all():
        raise ValueError("x0s must be finite")
    if n_p:
        ps = np.ascontiguousarray(ps, dtype=np.float64)
        if ps.shape != (B, n_p) or not np.isfinite(ps).all():
            raise ValueError(f"ps must be {B} x {n_p} finite numbers, got shape {np.shape(ps)}")
    else:
        ps = np.zeros((B, 1))
    threads = _as_int("threads", threads, 1)
    if threads > MAX_THREADS:
        raise ValueError(f"threads = {threads} is out of range; valid: 1..{MAX_THREADS}")
    n_steps = _as_int("n_steps", n_steps, 0)
    store_every = _as_int("store_every", store_every, 1)
    noises, n_noise, every, period = None, 0, 0, 0.0
    if loop.kind == "sampled":
        if samplings is None or len(samplings) != B:
            raise ValueError(f"a sampled-data loop needs {B} Samplings, got {samplings!r:.60}")
        checked = [check_sampling(s, n_steps, noise_width(loop)) for s in samplings]
        every, period = checked[0].every, checked[0].period
        if any(s.every != every or s.period != period for s in checked):
            raise ValueError("the runs of one batch share the control period (every, period)")
        n_noise = (n_steps - 1) // every + 1 if n_steps else 1
        noises = np.ascontiguousarray(np.stack([np.asarray(s.noise)[:n_noise] for s in checked]), dtype=np.float64)
    elif samplings is not None:
        raise ValueError("samplings are for a sampled-data loop only")
    capacity = n_steps // store_every + 2
    k_store = np.zeros((B, capacity), dtype=np.int64)
    x_store = np.zeros((B, capacity, nx), dtype=np.float64)
    n_stored = np.zeros(B, dtype=np.int64)
    x_last = np.zeros((B, nx), dtype=np.float64)
    k_last = np.zeros(B, dtype=np.int64)
    na = loop.n_axes
    max_ratio = np.zeros((B, na), dtype=np.float64)
    max_ratio_k = np.zeros((B, na), dtype=np.int64)
    max_tau = np.zeros((B, na), dtype=np.float64)
    first = np.zeros(B, dtype=np.int64)
    flag = np.zeros(B, dtype=np.int32)
    index = np.zeros(B, dtype=np.int32)
    rc = np.zeros(B, dtype=np.int32)
    code = backend.library.rollout_batch(
        B, threads, as_pointer(x0s), as_pointer(ps), None if noises is None else as_pointer(noises), n_noise, every, period,
        n_steps, float(dt), store_every, int(bool(stop_on_barrier)), float(limit), capacity, as_pointer(k_store),
        as_pointer(x_store), None, None, as_pointer(n_stored), as_pointer(x_last), as_pointer(k_last), as_pointer(max_ratio), as_pointer(max_ratio_k),
        as_pointer(max_tau), as_pointer(first), as_pointer(flag), as_pointer(index), as_pointer(rc),
    )  # fmt: skip
    if code != 0:
        raise RuntimeError(f"sblf_rollout_batch failed (code {code}: {ROLLOUT_ERRORS.get(code, 'unknown')})")
    chunks = []
    for b in range(B):
        if rc[b] != 0:
            raise RuntimeError(f"run {b} of the batch failed (code {rc[b]}: {ROLLOUT_ERRORS.get(int(rc[b]), 'unknown')})")
        ns = int(n_stored[b])
        chunks.append(Chunk(k_store=k_store[b, :ns].copy(), x_store=x_store[b, :ns].copy(), k_last=int(k_last[b]),
                            x_last=x_last[b].copy(), max_ratio=max_ratio[b].copy(), max_abs_tau=max_tau[b].copy(),
                            max_ratio_k=max_ratio_k[b].copy(),
                            first_violation_k=None if first[b] < 0 else int(first[b]), flag=int(flag[b]),
                            flag_index=int(index[b])))
    return chunks


class ReplayBackend:
    """Returns a chunk computed beforehand (by :func:`rollout_batch`) to :func:`~sblf_tools.sim.simulate.simulate`,
    which then evaluates the stored rows and the metrics exactly as for a live backend."""

    name = "c"

    def __init__(self, chunk: Chunk, p_value=None, library=None):
        self.chunk, self.p_value, self.library = chunk, p_value, library

    def advance(self, k0, x0, n, dt, store_every, stop_on_barrier, limit) -> Chunk:
        """The whole run at the first call (simulate() continues from ``chunk.k_last``, the run's last step)."""
        if k0 != 0:
            raise RuntimeError(f"a replayed batch run is one chunk from step 0; asked for steps from {k0}")
        return self.chunk
