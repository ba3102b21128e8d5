"""Shared fixtures of the core tests."""

import importlib.util
import os

import pytest

BENCH_CLOUDS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "bench", "clouds.py")


@pytest.fixture(scope="session")
def bench_clouds():
    """bench/clouds.py, the benchmark's seeded clouds, so tests run on the very clouds the
    benchmark measures (loaded from its file: bench/ is not a package)."""
    spec = importlib.util.spec_from_file_location("bench_clouds", BENCH_CLOUDS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
