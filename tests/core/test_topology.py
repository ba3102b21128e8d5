"""The foil's topology layer (``geometry.topology``) and the star test of faces sharing a vertex
(``foil.selfguard``), against brute force and the geometry package's exact fold test."""

from __future__ import annotations

import numpy as np

from ffmg_addon.foil import selfguard
from ffmg_addon.geometry import adjacent_intersections
from ffmg_addon.geometry.topology import Topology


def _torus(n=24, m=12, R=1.0, r=0.35):
    u, v = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = 2 * np.pi * u / n, 2 * np.pi * v / m
    x = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], axis=-1)
    idx = u * m + v
    i1 = ((u + 1) % n) * m + v
    i2 = ((u + 1) % n) * m + (v + 1) % m
    i3 = u * m + (v + 1) % m
    f = np.concatenate([np.stack([idx, i1, i2], -1).reshape(-1, 3), np.stack([idx, i2, i3], -1).reshape(-1, 3)])
    return x.reshape(-1, 3), f


def test_topology_of_a_sphere_and_a_torus(sphere_mesh):
    for (x, f), genus in ((sphere_mesh(), 0), (_torus(), 1)):
        t = Topology(f, len(x))
        assert t.manifold
        assert t.n_edges * 2 == 3 * t.n_faces
        assert t.genus() == genus and t.components() == 1
        # each edge's two faces contain both its ends, and the opposite vertices are theirs
        for side in range(2):
            faces = f[t.edge_faces[:, side]]
            for end in range(2):
                assert (faces == t.edges[:, end : end + 1]).any(axis=1).all()
            assert (faces == t.edge_opposite[:, side : side + 1]).any(axis=1).all()
        assert (t.find_edges(t.edges[:, 1], t.edges[:, 0]) == np.arange(t.n_edges)).all()


def test_ring_pairs_are_every_pair_of_faces_sharing_a_vertex(sphere_mesh):
    x, f = sphere_mesh(60)
    t = Topology(f, len(x))
    v, fi, fj = t.ring_pairs(np.arange(len(x)))
    got = {(min(a, b), max(a, b)) for a, b in zip(fi.tolist(), fj.tolist())}
    share = (f[:, None, :, None] == f[None, :, None, :]).any(axis=(2, 3))
    np.fill_diagonal(share, False)
    i, j = np.nonzero(np.triu(share))
    assert got == set(zip(i.tolist(), j.tolist()))


def test_the_star_test_finds_exactly_the_vertices_whose_faces_fold(sphere_mesh):
    """A vertex dragged sideways past its ring folds its faces onto their neighbours: the star
    test must flag a star containing each folded pair the exact test finds, and nothing on
    the clean sphere."""
    x, f = sphere_mesh(300, seed=5)
    t = Topology(f, len(x))
    everyone = np.arange(len(x))

    def cross(y):
        return np.cross(y[f[:, 1]] - y[f[:, 0]], y[f[:, 2]] - y[f[:, 0]])

    assert len(selfguard.star_failures(x, t, cross(x), everyone)) == 0
    rng = np.random.default_rng(6)
    for v in rng.choice(len(x), 5, replace=False):
        y = x.copy()
        w = t.vv[t.vv_ptr[v]]
        y[v] = x[w] + 1.5 * (x[w] - x[v])
        pairs = adjacent_intersections(y, f)
        assert len(pairs) > 0
        flagged = set(selfguard.star_failures(y, t, cross(y), everyone).tolist())
        for i, j in pairs:
            shared = set(f[i].tolist()) & set(f[j].tolist())
            assert shared & flagged, (i, j, shared)
