"""dask.distributed: a LocalCluster of 2 workers gives the same bytes as the local process pool."""

from __future__ import annotations

import pytest

from sblf_tools.studies.distributed import check_address
from sblf_tools.util.errors import UsageError

pytest.importorskip("distributed")


def test_bad_addresses_are_refused():
    for bad in ("localhost", "http://x:1", ""):
        with pytest.raises(UsageError, match="tcp://HOST:PORT"):
            check_address(bad)
    assert check_address("local") == "local" and check_address(None) is None


def test_unreachable_scheduler_is_one_clear_error(tmp_path):
    from sblf_tools.studies.distributed import dask_client

    with pytest.raises(UsageError, match="no scheduler answered"):
        with dask_client("tcp://127.0.0.1:9"):
            pass


@pytest.mark.slow
def test_montecarlo_and_sweep_on_a_local_cluster_equal_the_process_pool(tmp_path):
    from test_montecarlo import _study

    from sblf_tools.studies.montecarlo import run_montecarlo
    from sblf_tools.studies.sweep import run_sweep

    s = _study(n=5)
    a = run_montecarlo(s, str(tmp_path / "pool"), workers=2, quiet=True)
    b = run_montecarlo(s, str(tmp_path / "dask"), workers=2, quiet=True, dask="local")
    assert a == b
    for name in ("runs.csv", "montecarlo.json"):
        assert (tmp_path / "pool" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes(), name
    params = [("gains.K2_scale", [1.0, 2.0]), ("gains.K1_scale", [1.0, 1.5])]
    base = {"sim": {"t_final": 0.3}}
    rows_pool = run_sweep(params, base, "sblf-ideal", "corrected", str(tmp_path / "sp"), workers=2, quiet=True)
    rows_dask = run_sweep(params, base, "sblf-ideal", "corrected", str(tmp_path / "sd"), workers=2, quiet=True,
                          dask="local")
    assert rows_pool == rows_dask
    for name in ("results.csv", "results.json"):
        assert (tmp_path / "sp" / name).read_bytes() == (tmp_path / "sd" / name).read_bytes(), name
