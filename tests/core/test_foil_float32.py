"""The foil's guarantees survive float32 (issue #4): Blender stores coordinates as float32, so
the foil, rounded to float32 in the cloud's own coordinates, must still be closed, enclose every
point and intersect nowhere.

The clouds are what the optics hands the foil: centres of regular grid cells (many coplanar and
collinear points) of a focal-body-like shape, small and far from the origin (a cloud 0.03 wide at
z = 0.97, as the demo's), read back as float32. Qhull's triangulation of such hulls used to carry
slivers (caps of nearly collinear rim points, 1e-9 of the hull's area) whose refined pieces lie
closer to other faces than a float32 ulp: exact in float64, hundreds of intersecting pairs once
rounded.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from ffmg_addon.foil import FoilParams, start, step, wrap
from ffmg_addon.foil import mesh as fm
from ffmg_addon.geometry import (
    corner_angles,
    enclosed,
    face_areas,
    is_closed_manifold,
    is_consistently_oriented,
    self_intersections,
)

# These are tests of the paper's foil (edge springs), whichever membrane is FoilParams' default.
PaperParams = functools.partial(FoilParams, membrane="EDGE_SPRINGS")


def grid_cloud(centre, size, n=14, shape="mushroom", rotation_seed=None, seed=0):
    """Centres of the cells of an n³ grid over a cube of side ``size`` around ``centre``, inside
    a shape, as float32. An axis-aligned grid (the optics' density grid) is computed in float32
    arithmetic, lo + (i + ½)·cell, so each grid line carries its own rounding (planes along the
    axes stay exactly planar, slanted ones do not); a rotated one (a user's own grid) is rounded
    point by point after the rotation."""
    c = ((np.arange(n) + 0.5) / n) * 2 - 1
    X, Y, Z = np.meshgrid(c, c, c, indexing="ij")
    r2 = X**2 + Y**2
    if shape == "mushroom":  # a cap on a stem, like the spherical mirror's caustic
        keep = ((r2 + (Z - 0.3) ** 2 < 0.5) & (Z > 0.0)) | ((r2 < 0.08) & (Z <= 0.0) & (Z > -0.9))
    else:  # a lumpy blob
        phase = np.random.default_rng(seed).uniform(0, 6)
        keep = X**2 + Y**2 / 0.7 + Z**2 / 1.3 < 0.8 * (1 + 0.25 * np.sin(3 * X + phase) * np.cos(2 * Y))
    centre = np.asarray(centre, dtype=float)
    if rotation_seed is None:
        f32 = np.float32
        lo = (centre - size / 2).astype(f32)
        i = np.arange(n).astype(f32) + f32(0.5)
        axes = [lo[k] + i * f32(size / n) for k in range(3)]
        G = np.meshgrid(*axes, indexing="ij")
        return np.stack([g[keep] for g in G], axis=1).astype(np.float64)
    p = np.stack([X[keep], Y[keep], Z[keep]], axis=1) * (size / 2)
    q, _ = np.linalg.qr(np.random.default_rng(rotation_seed).normal(size=(3, 3)))
    return (p @ q.T + centre).astype(np.float32).astype(np.float64)


# (centre, size, shape, rotation seed, grid n): the demo's offset and scale, others farther out;
# all but two had slivers and float32 intersections before the hull was cleaned.
CASES = [
    ((0.0, 0.0, 0.97), 0.03, "mushroom", None, 30),
    ((0.0, 0.0, 0.97), 0.09, "blob", None, 20),
    ((5.0, -3.0, 2.0), 0.1, "blob", None, 20),
    ((100.0, 0.0, 0.0), 1.0, "blob", None, 20),
    ((0.0, 0.0, 0.97), 0.03, "mushroom", 2, 14),
    ((0.0, 0.0, 0.97), 0.03, "mushroom", 2, 20),
    ((5.0, -3.0, 2.0), 0.1, "mushroom", 1, 14),
    ((1e3, 1e3, 0.0), 10.0, "blob", 3, 14),
    ((-40.0, 7.0, 12.0), 0.5, "blob", 5, 18),
]
IDS = [f"{s}-c{c[0]:g},{c[1]:g},{c[2]:g}-w{w:g}-r{r}-n{n}" for c, w, s, r, n in CASES]


def _rounded(y):
    return np.asarray(y, dtype=np.float32).astype(np.float64)


def assert_float32_foil(vertices, faces, points, where):
    """Rounded to float32: closed, outward, no intersecting pair (exact signs), every point in."""
    y = _rounded(vertices)
    assert is_closed_manifold(faces) and is_consistently_oriented(faces), where
    pairs = self_intersections(y, faces, eps=0.0)
    assert len(pairs) == 0, f"{where}: {len(pairs)} face pairs intersect once rounded to float32"
    inside = enclosed(y, faces, points)
    assert inside.all(), f"{where}: {int((~inside).sum())} points outside once rounded to float32"


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_initial_hull_has_no_slivers(case):
    centre, size, shape, rot, n = case
    p = grid_cloud(centre, size, n, shape, rot)
    c, h = fm.normalisation(p)
    q = fm.unique_points((p - c) / h)
    x, faces, pid, flat = fm.initial_hull(q, 0.04)
    assert not flat
    assert is_closed_manifold(faces) and is_consistently_oriented(faces)
    # vertices on cloud points are those points; the others (tents over caps) are few
    on = pid >= 0
    assert np.array_equal(x[on], q[pid[on]]) and (~on).sum() <= max(2, 0.05 * on.sum())
    assert np.degrees(corner_angles(x, faces)).min() > 1.0
    assert face_areas(x, faces).min() > 1e-4
    # the hull encloses every point exactly (within the core's own on-surface tolerance)
    assert enclosed(x, faces, q).all()


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_start_survives_float32(case):
    centre, size, shape, rot, n = case
    p = grid_cloud(centre, size, n, shape, rot)
    st = start(p, PaperParams())
    assert np.degrees(corner_angles(st.vertices, st.faces)).min() > 1.0
    assert_float32_foil(st.to_cloud(), st.faces, p, "start")


def _run_checked(p, iterations, every=1):
    """start, then ``step`` one iteration at a time, checking the float32 foil as Blender keys it."""
    params = PaperParams(deformation_max_iterations=iterations)
    st = start(p, params)
    assert_float32_foil(st.to_cloud(), st.faces, p, "iteration 0")
    while st.iteration < iterations and not st.converged:
        step(st, p, params, n=1)
        if st.iteration % every == 0 or st.iteration == iterations:
            assert_float32_foil(st.to_cloud(), st.faces, p, f"iteration {st.iteration}")
    return st


@pytest.mark.parametrize("case", [CASES[1], CASES[3], CASES[4]], ids=[IDS[1], IDS[3], IDS[4]])
def test_short_wrap_survives_float32(case):
    centre, size, shape, rot, n = case
    p = grid_cloud(centre, size, n, shape, rot)
    st = _run_checked(p, 10, every=2)
    assert st.iteration > 0
    # and wrap() ends where the stepped run does
    res = wrap(p, PaperParams(deformation_max_iterations=st.iteration))
    assert_float32_foil(res.vertices, res.faces, p, "wrap")


@pytest.fixture(scope="module")
def focal_body(bench_clouds):
    """The project's own focal body (bench/clouds.py: exact trace, 3D DDA grid) as float32."""
    return _rounded(bench_clouds.focal_body(ray_count=20_000, resolution=32, min_density=0.01))


def test_focal_body_float32_every_iteration(focal_body):
    st = _run_checked(focal_body, 8)
    assert st.iteration > 0
