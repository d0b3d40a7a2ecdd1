"""Running sweeps and Monte Carlo studies on dask.distributed (optional: ``pip install 'sblf_tools[dask]'``).

``--dask local`` starts a LocalCluster on this machine (one single-threaded worker process per requested
worker); ``--dask tcp://HOST:PORT`` connects to a running scheduler (``dask scheduler`` on one machine,
``dask worker tcp://HOST:PORT --nthreads 1`` on each of the others). Every task runs the same function as the
local process pool does; a worker process builds the closed loop once per study and builds or loads its
compiled library from the content-hash build cache, so the results are bit-identical to a local run.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from typing import Iterator

from ..util.errors import UsageError

__all__ = ["dask_client", "check_address", "as_completed_results"]


def check_address(address: str | None) -> str | None:
    if address is None:
        return None
    if address != "local" and not (isinstance(address, str) and address.startswith(("tcp://", "tls://", "inproc://"))):
        raise UsageError(f"--dask {address!r} is not valid; valid: local, or a scheduler address tcp://HOST:PORT")
    try:
        import distributed  # noqa: F401  (optional extra [dask]: its absence is a clear error here)
    except ImportError:
        raise UsageError("--dask needs dask.distributed: pip install 'sblf_tools[dask]' "
                         "(or pip install 'dask[distributed]')") from None
    return address


@contextlib.contextmanager
def dask_client(address: str, workers: int | None = None, quiet: bool = True):
    """A dask Client on ``address`` ("local": a LocalCluster of ``workers`` single-threaded processes)."""
    from distributed import Client, LocalCluster  # optional extra [dask], checked by check_address

    cluster = None
    if address == "local":
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=20)
        except OSError as exc:
            raise UsageError(f"--dask {address}: no scheduler answered ({exc})") from None
    if not quiet:
        n = len(client.scheduler_info().get("workers", {}))
        print(f"  dask: {n} worker{'s' if n != 1 else ''} at {client.scheduler.address}", file=sys.stderr)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def as_completed_results(client, fn, items, *args) -> Iterator:
    """Submit ``fn(item, *args)`` for every item; yield the results as they complete."""
    from distributed import as_completed  # optional extra [dask]

    futures = [client.submit(fn, item, *args, pure=False) for item in items]
    try:
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        for fut in futures:
            fut.cancel()
