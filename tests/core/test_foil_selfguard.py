"""The tension foil's guard against itself (``foil.selfguard``) against brute force: every pair
of faces sharing no vertex tested exactly, on meshes crumpled until they cross themselves, with
a few very large faces (the broad phase treats those apart) and any selection of faces."""

from __future__ import annotations

import numpy as np
import pytest

from ffmg_addon.foil import collision
from ffmg_addon.foil.selfguard import crossing_pairs
from ffmg_addon.geometry.intersect import triangle_pairs_intersect
from ffmg_addon.geometry.topology import Topology


def _crumpled(sphere_mesh, seed):
    """Two bumpy spheres passing through each other, one with a few long spikes."""
    x, f = sphere_mesh(200, seed=seed)
    rng = np.random.default_rng(seed)
    x = x + 0.05 * rng.normal(size=x.shape)
    spikes = rng.choice(len(x), 4, replace=False)
    x[spikes] *= 2.5  # a few long faces, reaching across the others (the broad phase's large ones)
    y, g = sphere_mesh(150, seed=seed + 5)
    y = 0.8 * y + np.array([0.9, 0.2, -0.1])
    return np.concatenate([x, y]), np.concatenate([f, g + len(x)])


def _brute_force(x, f, skin):
    """Faces meeting (or within skin of) a face they share no vertex with: all pairs."""
    i, j = np.triu_indices(len(f), 1)
    share = (f[i][:, :, None] == f[j][:, None, :]).any(axis=(1, 2))
    i, j = i[~share], j[~share]
    a, b = x[f[i]], x[f[j]]
    hit = triangle_pairs_intersect(a, b)
    if skin > 0:
        rest = np.flatnonzero(~hit)
        hit[rest] = collision.triangle_distance(a[rest], b[rest]) <= skin
    return i[hit], j[hit]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("skin", [0.0, 0.03])
def test_crossing_pairs_finds_every_pair_brute_force_finds(sphere_mesh, seed, skin):
    x, f = _crumpled(sphere_mesh, seed)
    topo = Topology(f, len(x))
    bi, bj = _brute_force(x, f, skin)
    assert len(bi) > 0  # the crumpled mesh does cross itself
    rng = np.random.default_rng(seed + 10)
    half, few = rng.choice(len(f), len(f) // 2, replace=False), rng.choice(len(f), 5, replace=False)
    selections = [np.arange(len(f)), half, few]
    selections.append(np.unique(np.concatenate([bi[:3], bj[-2:]])))
    for sel in selections:
        chosen = np.zeros(len(f), dtype=bool)
        chosen[sel] = True
        touched = chosen[bi] | chosen[bj]
        expected = np.unique(np.concatenate([bi[touched], bj[touched]]))
        found = crossing_pairs(x, topo, sel, skin)
        assert np.array_equal(np.unique(found), expected)
