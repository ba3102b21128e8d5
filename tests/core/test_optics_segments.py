"""Segmented mirrors and mirror arrays: segment ids by construction, and their light by hand.

Untilted segments of a paraboloid keep its perfect focus at (0, 0, R/2). An array mirror
at p whose normal bisects +Z and F − p reflects the ray along −Z that meets its vertex
straight to F (the law of reflection with n ∝ ẑ + (F − p)/|F − p|).
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.mesh_trace import trace_mesh
from ffmg_addon.optics.segments import mirror_array, segmented_mirror

P = MirrorSurface("PARABOLIC", 2.0, 1.0)


def test_rings_segment_by_radius_and_keep_the_focus():
    v, f, n, seg = segmented_mirror(P, "RINGS", rings=3, resolution=36)
    r = np.hypot(*v[f].mean(axis=1)[:, :2].T)
    assert set(np.unique(seg)) == {0, 1, 2}
    np.testing.assert_array_equal(seg, np.minimum((r / (0.5 / 3)).astype(int), 2))
    # Traced: hits report the ring they land in, and all reflected rays pass near R/2.
    rng = np.random.default_rng(0)
    rad, ang = 0.45 * np.sqrt(rng.random(3000)), 2 * np.pi * rng.random(3000)
    o = np.stack([rad * np.cos(ang), rad * np.sin(ang), np.full(3000, 1.0)], axis=1)
    d = np.tile([0.0, 0, -1], (3000, 1))
    res = trace_mesh(v, f, o, d, n, segment=seg)
    hr = np.hypot(res.hit[:, 0], res.hit[:, 1])
    clear = res.valid & (np.abs(hr - 1 / 6) > 0.01) & (np.abs(hr - 1 / 3) > 0.01)
    np.testing.assert_array_equal(res.segment[clear], np.minimum((hr[clear] * 6).astype(int), 2))
    F = np.array([0, 0, 1.0])
    rel = F - res.hit[res.valid]
    dd = res.direction[res.valid]
    miss = np.linalg.norm(rel - np.einsum("ij,ij->i", rel, dd)[:, None] * dd, axis=1)
    assert miss.max() < 1e-3


def test_gaps_tilts_and_hex_tiles():
    v0, f0, _, s0 = segmented_mirror(P, "RINGS", rings=3, resolution=36)
    v1, f1, _, s1 = segmented_mirror(P, "RINGS", rings=3, gap=0.03, resolution=36)
    assert len(f1) < len(f0)
    v2, f2, n2, s2 = segmented_mirror(P, "RINGS", rings=3, tilt=1.0, piston=0.01, seed=3, resolution=36)
    assert np.abs(v2 - v0).max() > 1e-4 and np.allclose(np.linalg.norm(n2, axis=1), 1)
    # A tilt is a rigid motion of each segment: edge lengths inside a segment are kept.
    e0 = np.linalg.norm(v0[f0[:, 0]] - v0[f0[:, 1]], axis=1)
    e2 = np.linalg.norm(v2[f2[:, 0]] - v2[f2[:, 1]], axis=1)
    np.testing.assert_allclose(e2, e0, atol=1e-12)
    v3, f3, _, s3 = segmented_mirror(P, "HEX", tile=0.25, resolution=36)
    assert len(np.unique(s3)) >= 7
    with pytest.raises(OpticsError):
        segmented_mirror(P, "STARS")
    with pytest.raises(OpticsError):
        segmented_mirror(MirrorSurface("CYLINDRICAL", 2.0, 1.0))


def test_array_sends_each_vertex_ray_to_the_common_focus():
    s = MirrorSurface("SPHERICAL", 2.0, 0.4)
    F = np.array([0.0, 0.0, 3.0])
    v, f, n, seg = mirror_array(s, 3, 2, spacing=0.5, focus=F, resolution=10)
    assert len(np.unique(seg)) == 6
    centres = np.array([[x, y] for x in (-0.5, 0, 0.5) for y in (-0.25, 0.25)])
    o = np.column_stack([centres, np.full(6, 2.0)])
    d = np.tile([0.0, 0, -1], (6, 1))
    res = trace_mesh(v, f, o, d, n, segment=seg)
    assert res.valid.all() and list(res.segment) == list(range(6))
    to_f = F - res.hit
    to_f /= np.linalg.norm(to_f, axis=1, keepdims=True)
    np.testing.assert_allclose(res.direction, to_f, atol=1e-6)
