"""Column-run binning (runs.bin_rays) against the exact cell walk (traversal.traverse), the reference.

Counts must be equal, cell by cell, and path lengths equal to 1e-9: on random rays, on
rays in every degenerate position a grid offers (along walls, through edges and
corners, on slab planes, axis-parallel, diagonal, starting on walls), on finite
segments and half-lines, and on a real focal region.
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics import runs
from ffmg_addon.optics.grid import convergence_bounds, density_grid, make_grid
from ffmg_addon.optics.records import RayRecords
from ffmg_addon.optics.runs import bin_rays
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays
from ffmg_addon.optics.trace import trace_surface
from ffmg_addon.optics.traversal import GridSpec, traverse


def reference(o, d, t0, t1, grid):
    counts = np.zeros(grid.size, np.int64)
    lengths = np.zeros(grid.size)
    for _, c, L in traverse(o, d, t0, t1, grid, with_rays=False):
        c = c.astype(np.intp)
        counts += np.bincount(c, minlength=grid.size)
        lengths += np.bincount(c, weights=L, minlength=grid.size)
    return counts, lengths


def assert_same(o, d, t0, t1, grid, **kw):
    c_ref, l_ref = reference(o, d, t0, t1, grid)
    c, length = bin_rays(o, d, t0, t1, grid, **kw)
    np.testing.assert_array_equal(c, c_ref)
    np.testing.assert_allclose(length, l_ref, rtol=0, atol=1e-9 * grid.cell * max(1.0, l_ref.max()))
    return c


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("seed", range(12))
def test_random_rays_match_the_walk(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(int(x) for x in rng.integers(1, 14, 3))
    grid = GridSpec(rng.normal(size=3), float(rng.uniform(0.2, 2.0)), shape)
    n = 3000
    o = grid.lo + rng.uniform(-0.5, 1.5, (n, 3)) * np.array(shape) * grid.cell
    d = unit(rng.normal(size=(n, 3)))
    t0 = np.where(rng.random(n) < 0.3, rng.uniform(0, 2, n) * grid.cell, 0.0)
    t1 = np.where(rng.random(n) < 0.5, np.inf, t0 + rng.uniform(0, 6, n) * grid.cell * max(shape))
    assert_same(o, d, t0, t1, grid)
    # Small event chunks exercise the chunking; a budget far above every run gathers all
    # rows into padded (ragged) chunks.
    assert_same(o, d, t0, t1, grid, budget=64)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runs, "_PAD", 1)
        assert_same(o, d, t0, t1, grid, budget=1 << 20)
    assert_counts_same(o, d, t0, t1, grid)


def assert_counts_same(o, d, t0, t1, grid):
    """Counts alone (the operator's path: column offsets folded into σ) against the walk,
    also unfolded, in small ray chunks, small event chunks and small crossing buffers."""
    c_ref, _ = reference(o, d, t0, t1, grid)
    c, length = bin_rays(o, d, t0, t1, grid, with_lengths=False)
    assert length is None
    np.testing.assert_array_equal(c, c_ref)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runs, "_FLUSH", 100)
        c, _ = bin_rays(o, d, t0, t1, grid, with_lengths=False, budget=64, ray_chunk=257)
        np.testing.assert_array_equal(c, c_ref)
        mp.setattr(runs, "_PAD", 1)
        c, _ = bin_rays(o, d, t0, t1, grid, with_lengths=False, budget=1 << 20, ray_chunk=1000)
        np.testing.assert_array_equal(c, c_ref)
        mp.setattr(runs, "_FUSE", False)
        c, _ = bin_rays(o, d, t0, t1, grid, with_lengths=False, budget=64, ray_chunk=257)
        np.testing.assert_array_equal(c, c_ref)
        c, length = bin_rays(o, d, t0, t1, grid, budget=100, ray_chunk=1000)
        np.testing.assert_array_equal(c, c_ref)


@pytest.mark.parametrize("seed", range(12))
def test_degenerate_rays_match_the_walk(seed):
    """Lattice origins and directions: rays along walls, through edges and corners, on planes."""
    rng = np.random.default_rng(100 + seed)
    shape = tuple(int(x) for x in rng.integers(1, 9, 3))
    lo = np.zeros(3) if seed % 2 else rng.integers(-3, 3, 3).astype(float)
    grid = GridSpec(lo, 1.0 if seed % 3 else 0.5, shape)
    n = 4000
    o = grid.lo + rng.integers(-2, 10, (n, 3)) * grid.cell * rng.choice([1.0, 0.5, 0.25], (n, 1))
    d = rng.integers(-2, 3, (n, 3)).astype(float)
    d[np.all(d == 0, axis=1)] = [1.0, 0.0, 0.0]
    tilt = rng.random(n) < 0.3  # nearly degenerate: off by 1e-12 or 1e-3
    d[tilt] += rng.normal(size=(int(tilt.sum()), 3)) * rng.choice([0.0, 1e-12, 1e-3], (int(tilt.sum()), 1))
    d = unit(d)
    t1 = np.where(
        rng.random(n) < 0.5, np.inf, rng.integers(0, 12, n) * grid.cell * rng.choice([1, 0.5, 2**0.5, 3**0.5], n)
    )
    assert_same(o, d, 0.0, t1, grid)
    assert_counts_same(o, d, 0.0, t1, grid)


def test_chunks_partition_the_rows():
    """Chunks cover the sorted rows in order, once each; a chunk holds one event count or
    gathers short runs, padded, within budget / _PAD elements; others stay within budget."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        n_sorted = np.sort(rng.integers(0, rng.integers(1, 60), rng.integers(1, 400)))
        budget = int(rng.choice([8, 64, 512, 4096]))
        out = runs._chunks(n_sorted, budget)
        assert [i for i, _ in out] == [0] + [j for _, j in out[:-1]] and out[-1][1] == len(n_sorted)
        for i, j in out:
            assert j > i
            top = max(int(n_sorted[j - 1]), 1)
            if n_sorted[i] == n_sorted[j - 1]:
                assert j - i == 1 or (j - i) * top <= budget
            else:
                assert (j - i) * top <= budget // runs._PAD


def test_hand_made_cases():
    g = GridSpec(np.zeros(3), 1.0, (4, 4, 4))
    cases = [
        ([-1, 0.5, 2.5], [1, 0, 0]),  # axis-aligned through a row
        ([0, 0, 0.5], [1, 1, 0]),  # diagonal through cell corners
        ([-1, -1, -1], [1, 1, 1]),  # the space diagonal
        ([0.25, 2, 2], [1, 0, 0]),  # along an edge shared by four cells
        ([0.5, 0.25, 0.5], [2, 1, 0]),  # through the corner (2, 1)
        ([4, 1.5, 1.5], [-1, 0, 0]),  # starting on the far face, inwards
        ([1.5, 1.5, 1.5], [0, 0, -1]),
        ([-1, 5, 0.5], [1, 0, 0]),  # misses
    ]
    o = np.array([c[0] for c in cases], dtype=float)
    d = unit([c[1] for c in cases])
    assert_same(o, d, 0.0, np.inf, g)
    for k in range(len(cases)):
        assert_same(o[k : k + 1], d[k : k + 1], 0.0, np.inf, g)
    # The diagonal through cell corners counts (i, i, 0) only, each √2 long.
    c, length = bin_rays(o[1:2], d[1:2], 0.0, np.inf, g)
    assert sorted(np.flatnonzero(c).tolist()) == [np.ravel_multi_index((i, i, 0), g.shape) for i in range(4)]
    np.testing.assert_allclose(length[np.flatnonzero(c)], np.sqrt(2))


def test_a_hand_walked_ray_and_its_mirror_image():
    """x = 0.3 + z/4, y = 0.2 + z/2 through a 4×4×8 grid: y walls at z = 1.6, 3.6, 5.6 (exit at
    7.6), x walls at z = 2.8, 6.8, so 13 cells; the ray reversed through the mirrored grid
    position (every axis flipped) visits the mirrored cells."""
    g = GridSpec(np.zeros(3), 1.0, (4, 4, 8))
    cells = [(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 2), (1, 1, 2), (1, 1, 3), (1, 2, 3), (1, 2, 4), (1, 2, 5)]
    cells += [(1, 3, 5), (1, 3, 6), (2, 3, 6), (2, 3, 7)]
    o = np.array([[0.3, 0.2, 0.0], [4 - 0.3, 4 - 0.2, 8.0]])
    d = unit([[0.25, 0.5, 1.0], [-0.25, -0.5, -1.0]])
    for k, want in enumerate([cells, [(3 - x, 3 - y, 7 - z) for x, y, z in cells]]):
        expected = sorted(np.ravel_multi_index(c, g.shape) for c in want)
        for kw in ({}, {"with_lengths": False}):
            c, _ = bin_rays(o[k : k + 1], d[k : k + 1], 0.0, np.inf, g, **kw)
            assert sorted(np.flatnonzero(c).tolist()) == expected and c.max() == 1
    c, length = bin_rays(o, d, 0.0, np.inf, g)
    assert c.sum() == 26 and c.max() == 1
    np.testing.assert_allclose(length.sum(), 2 * 7.6 * np.linalg.norm([0.25, 0.5, 1.0]))


def test_a_focal_region_matches_the_walk_and_the_density_grid():
    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    rays = make_rays(aperture_for_surface(s), [Source(20000)], "RANDOM", 3)
    rec = RayRecords.from_trace(rays.origins, rays.source, trace_surface(s, rays.origins, rays.directions))
    lo, hi = convergence_bounds(rec, 0.1)
    grid = make_grid(lo, hi, 48)
    v = rec.valid
    counts = assert_same(rec.hit[v], rec.direction[v], 0.0, np.inf, grid)
    assert_counts_same(rec.hit[v], rec.direction[v], 0.0, np.inf, grid)
    dg = density_grid(rec, grid)
    np.testing.assert_array_equal(dg.counts.ravel(), counts)
    # In chunks of rays, all of them (slices) or some (gathered): the same as the walk.
    from ffmg_addon.optics.grid import _bin_single

    for idx in (np.arange(len(rec)), np.flatnonzero(np.arange(len(rec)) % 3 > 0)):
        got = np.zeros(grid.size, np.int64)
        _bin_single(rec, grid, idx, got, None, chunk=777)
        want = assert_same(rec.hit[idx], rec.direction[idx], 0.0, np.inf, grid) if len(idx) < len(rec) else counts
        np.testing.assert_array_equal(got, want)
    eager = density_grid(rec, grid, path_lengths=True)
    np.testing.assert_allclose(dg.path_length, eager.path_length, rtol=0, atol=1e-12)
    assert density_grid(rec, grid, path_lengths=False).path_length is None
    # Rays in general position almost never need the walk.
    stats = {}
    bin_rays(rec.hit[v], rec.direction[v], 0.0, np.inf, grid, stats=stats)
    assert stats["walked"] < 20


def test_empty_and_missing_rays():
    g = GridSpec(np.zeros(3), 1.0, (2, 3, 4))
    c, length = bin_rays(np.zeros((0, 3)), np.zeros((0, 3)), 0.0, np.inf, g)
    assert c.sum() == 0 and length.sum() == 0
    c, length = bin_rays([[9.0, 9, 9]], [[1.0, 0, 0]], 0.0, np.inf, g, with_lengths=False)
    assert c.sum() == 0 and length is None
