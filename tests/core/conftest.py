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


@pytest.fixture(scope="session")
def sphere_mesh():
    """``sphere_mesh(n, seed)``: the convex hull of n random points on the unit sphere, as
    (points, outward triangles)."""
    import numpy as np
    from scipy.spatial import ConvexHull

    def make(n=400, seed=0):
        rng = np.random.default_rng(seed)
        p = rng.normal(size=(n, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        f = ConvexHull(p).simplices.copy()
        c = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
        flip = np.einsum("ij,ij->i", c, p[f[:, 0]]) < 0
        f[flip] = f[flip][:, ::-1]
        return p, f

    return make
