"""The whole pipeline in one call, and its refusals."""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface, mirror_mesh
from ffmg_addon.optics.cast import cast_mesh, cast_surface
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.params import RayParams
from ffmg_addon.optics.sources import Source

S = MirrorSurface("SPHERICAL", 2.0, 1.0)


def test_cast_surface_and_mesh_agree_in_world_space():
    M = np.eye(4)
    M[:3, 3] = [1.0, 2.0, 3.0]
    p = RayParams(ray_count=20000, grid_resolution=24)
    a = cast_surface(S, M, p)
    v, f, vn = mirror_mesh(S, 48)
    b = cast_mesh(v + M[:3, 3], f, vn, matrix=M, params=p)
    assert a.stats["hit_fraction"] == 1.0 and b.stats["hit_fraction"] > 0.99
    assert a.body.floor == 200
    # The focal region: around (1, 2, 3 + R/2 − LA), in both.
    for r in (a, b):
        top = r.body.centers[np.argmax(r.body.density)]
        assert np.hypot(top[0] - 1, top[1] - 2) < 3 * r.density.grid.cell
        assert 3.96 < top[2] < 4.01
    assert abs(len(a.body.density) - len(b.body.density)) < 0.2 * len(a.body.density)


def test_extra_sources_and_refusals():
    p = RayParams(ray_count=5000, grid_resolution=16)
    r = cast_surface(S, None, p, extra_sources=[Source(1000, 3.0, 0.0)])
    assert len(r.records) == 6000 and set(np.unique(r.records.source)) == {0, 1}
    with pytest.raises(OpticsError, match="MiB"):
        cast_surface(S, None, RayParams(ray_count=50_000_000, max_memory_mb=64))
    with pytest.raises(OpticsError, match="MiB"):
        cast_surface(S, None, RayParams(ray_count=1000, grid_resolution=2048, max_memory_mb=256))
    with pytest.raises(OpticsError, match="sampling"):
        cast_surface(S, None, RayParams(ray_count=10, sampling="NOPE"))
    # A mesh the beam cannot hit: its reflecting side faces away (a flat sheet below, beam
    # along −Z is fine) — here a vertical sheet has no footprint across the axis.
    v = np.array([[0.0, 0, 0], [0, 1, 0], [0, 1, 1]])
    with pytest.raises(OpticsError):
        cast_mesh(v, np.array([[0, 1, 2]]), params=p)


def test_tracing_in_chunks_gives_the_same_records():
    """Chunks of rays, a path widened only when a ray bounces again, and the memory check on widening."""
    from ffmg_addon.optics import cast
    from ffmg_addon.optics.records import RayRecords
    from ffmg_addon.optics.sources import aperture_for_surface, default_sources, make_rays
    from ffmg_addon.optics.trace import trace_surface

    deep = MirrorSurface("SPHERICAL", 1.0, 1.9)  # many rays bounce two or more times
    p = RayParams(ray_count=3000, max_bounces=5)
    rays = make_rays(aperture_for_surface(deep), default_sources(p.ray_count), p.sampling, p.seed)
    whole = RayRecords.from_trace(rays.origins, rays.source, trace_surface(deep, rays.origins, rays.directions, 5))
    o, d = rays.origins.copy(), rays.directions.copy()
    order = np.argsort(-whole.bounces, kind="stable")[::-1]  # single bounces first: the path must widen later
    o, d = o[order], d[order]
    rec = cast.trace_in_chunks(o, d, rays.source, lambda a, b: (trace_surface(deep, a, b, 5), a), 1e6, chunk=700)
    assert rec.path.shape[1] == whole.bounces.max() > 1
    for field in ("origin", "hit", "direction", "valid", "segment", "bounces"):
        np.testing.assert_array_equal(getattr(rec, field), getattr(whole, field)[order])
    np.testing.assert_array_equal(rec.path, whole.path[order][:, : rec.path.shape[1]])
    # Widening is checked against the memory limit like the first allocation.
    o, d = rays.origins[order].copy(), rays.directions[order].copy()
    limit = cast.tracing_bytes(len(o), 1) / 2**20 * 1.0001
    with pytest.raises(OpticsError, match="MiB"):
        cast.trace_in_chunks(o, d, rays.source, lambda a, b: (trace_surface(deep, a, b, 5), a), limit, chunk=700)
    # All rays in one piece (the trace's arrays become the records): the same records, the same check.
    for mirror in (deep, MirrorSurface("SPHERICAL", 2.0, 1.0)):
        o, d = rays.origins[order].copy(), rays.directions[order].copy()
        tr = lambda a, b, m=mirror: (trace_surface(m, a, b, 5), a)  # noqa: E731
        one = cast.trace_in_chunks(o.copy(), d.copy(), rays.source, tr, 1e6)
        pieces = cast.trace_in_chunks(o.copy(), d.copy(), rays.source, tr, 1e6, chunk=700)
        for field in ("origin", "hit", "direction", "valid", "source", "segment", "bounces", "path"):
            a, b = getattr(one, field), getattr(pieces, field)
            assert a.dtype == b.dtype and a.shape == b.shape
            np.testing.assert_array_equal(a, b)
    with pytest.raises(OpticsError, match="MiB"):
        cast.trace_in_chunks(o, d, rays.source, lambda a, b: (trace_surface(deep, a, b, 5), a), limit)


def test_ten_million_rays_fit_the_default_memory_limit():
    from ffmg_addon.optics.cast import tracing_bytes
    from ffmg_addon.optics.grid import grid_memory_bytes

    assert tracing_bytes(10**7) + grid_memory_bytes((80, 80, 128)) < RayParams().max_memory_mb * 2**20


@pytest.mark.parametrize("shape, k", [("SPHERICAL", 0.0), ("CONIC", -2.5)])
def test_two_thread_trace_is_the_one_thread_trace(monkeypatch, shape, k):
    """The exact surface traced in two halves on two threads and joined gives the records of one
    trace on one thread (integers and flags exactly, coordinates to 1e-12), off-axis light and a
    world transform included. Not bit for bit: numpy's SIMD loops may round an element
    differently in a half than in one piece, depending on the CPU."""
    from ffmg_addon.optics import cast as cast_mod

    s = MirrorSurface(shape, 2.0, 1.2, conic_constant=k)
    m = np.eye(4)
    m[:3, 3] = (0.3, -0.2, 1.5)
    c, sn = np.cos(0.4), np.sin(0.4)
    m[:3, :3] = [[c, -sn, 0], [sn, c, 0], [0, 0, 1]]
    params = RayParams(ray_count=3001, max_bounces=4)
    extra = [Source(999, field_angle=3.0, azimuth=40.0)]

    def records(threshold):
        monkeypatch.setattr(cast_mod, "THREAD_MIN_RAYS", threshold)
        return cast_mod.trace_surface_world(s, m, params, extra)

    one, two = records(10**9), records(10)
    for name in ("origin", "hit", "direction", "valid", "source", "segment", "bounces", "path"):
        assert_same(getattr(one, name), getattr(two, name), name)
    assert two.valid.mean() > 0.9


def assert_same(x, y, name, atol=1e-12):
    """Equal shapes and dtypes; integers and booleans exactly, floats to ``atol`` with NaN where NaN."""
    assert x.shape == y.shape and x.dtype == y.dtype, name
    if x.dtype.kind == "f":
        np.testing.assert_allclose(x, y, rtol=0, atol=atol, equal_nan=True, err_msg=name)
    else:
        assert np.array_equal(x, y), name


@pytest.mark.parametrize("split", ["both once", "one half again", "both again"])
def test_two_thread_trace_result_is_the_one_thread_result(monkeypatch, split):
    """Every field of the joined TraceResult (each half traced block by block and written into the
    joined arrays on its own thread) equals the one-thread trace (integers exactly, floats to
    1e-12), also when only one half has rays that meet the mirror again (its path is then wider,
    the other half's is padded with NaN)."""
    import dataclasses

    from ffmg_addon.optics import cast as cast_mod
    from ffmg_addon.optics.trace import RESULT_FIELDS, TraceResult, trace_surface

    assert {f.name for f in dataclasses.fields(TraceResult)} == set(RESULT_FIELDS) | {"path"}
    s = MirrorSurface("SPHERICAL", 1.0, 1.9)  # deep: rays far off the axis bounce again
    rng = np.random.default_rng(4)
    n = 400
    low = rng.uniform(0.0, 0.3, n)  # once
    high = rng.uniform(0.85, 0.94, n)  # twice or more
    h = {"both once": np.r_[low, low], "one half again": np.r_[low, high], "both again": np.r_[high, high]}[split]
    a = rng.uniform(0, 2 * np.pi, 2 * n)
    o = np.stack([h * np.cos(a), h * np.sin(a), np.full(2 * n, 2.0)], axis=1)
    d = np.tile([0.0, 0.0, -1.0], (2 * n, 1))
    one = trace_surface(s, o, d, 4)
    monkeypatch.setattr(cast_mod, "THREAD_MIN_RAYS", 10)
    monkeypatch.setattr(cast_mod, "TRACE_BLOCK", 100)  # halves of four blocks each
    two = cast_mod._trace_surface_parallel(s, o, d, 4)
    assert (one.bounces.max() > 1) == (split != "both once")
    for f in dataclasses.fields(TraceResult):
        assert_same(getattr(one, f.name), getattr(two, f.name), f.name)
