"""The implicit reference methods' Jacobian d(x_dot)/dx, kept in the build cache as a serialized CasADi Function.

Building it by AD takes ~4.3 s on the 1542-state adaptive loop, and every process that switches a run of that loop
to Radau pays it again (the verify workers, each ``sblf simulate``). Deserializing the stored Function takes
~0.2 s and gives the same Function: its nonzeros at any point are bitwise those of a fresh build (the graph is
the same; tests/test_reference_integrator.py checks it). The key is a SHA-256 over the CasADi version and the
serialized right-hand side, so an entry is never stale.
"""

from __future__ import annotations

import casadi as ca

from ..design.closed_loop import ClosedLoop
from .cache import BuildCache, CacheError, content_key, file_sha256

__all__ = ["cached_jacobian", "use_cached_jacobian"]

FILE = "jacobian_x.casadi"


def cached_jacobian(loop: ClosedLoop, cache: BuildCache | None = None) -> ca.Function:
    """loop's d(x_dot)/dx Function from the build cache, built (and stored) on a miss."""
    cache = cache or BuildCache()
    key = content_key([("kind", "closed-loop jacobian_x"), ("casadi", ca.__version__), ("rhs", loop.rhs.serialize())])

    def build(tmp):
        fn = loop.build_jacobian_x()
        (tmp / FILE).write_text(fn.serialize())
        return {"files": {FILE: {"sha256": file_sha256(tmp / FILE)}}, "kind": "jacobian_x"}

    try:
        path, _, _ = cache.get_or_build(key, build)
        return ca.Function.deserialize((path / FILE).read_text())
    except (CacheError, OSError):  # an unusable cache costs time, never the answer
        return loop.build_jacobian_x()


def use_cached_jacobian(loop: ClosedLoop) -> None:
    """Let ``loop.jacobian_x`` come from the build cache when it is first asked for (lazily: most runs never
    switch to an implicit method)."""
    object.__setattr__(loop, "jacobian_loader", cached_jacobian)  # ClosedLoop is frozen; this is a cache hook
