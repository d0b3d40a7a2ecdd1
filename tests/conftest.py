"""Shared test set-up: seeded randomness, compiler detection, shared designs."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest


def _have_cc() -> bool:
    return shutil.which(os.environ.get("CC", "gcc")) is not None or shutil.which("cc") is not None


def pytest_configure(config):
    # Compiled libraries go to one per-session cache (shared by all tests, never the user's ~/.cache).
    if "SBLF_CACHE_DIR" not in os.environ:
        import tempfile

        os.environ["SBLF_CACHE_DIR"] = tempfile.mkdtemp(prefix="sblf-test-cache-")


def pytest_collection_modifyitems(config, items):
    if _have_cc():
        return
    skip = pytest.mark.skip(reason="no C compiler found (set CC or install gcc); compile tests skipped")
    for item in items:
        if "needs_cc" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def paper_scenario():
    from sblf_tools.paper.config import resolve

    return resolve()[1]
