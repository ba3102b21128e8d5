"""Contact refinement reports where every new vertex comes from: ``stats['split_parents']`` of the
iteration that split edges, checked against the meshes before and after the split (Blender's
frames place a vertex at its parent edge's midpoint in the iterations before it existed)."""

import functools

import numpy as np
import pytest

from ffmg_addon.foil import FoilParams, start, step
from ffmg_addon.foil.mesh import edge_topology

PaperParams = functools.partial(FoilParams, membrane="EDGE_SPRINGS")


def _edge_keys(faces, n):
    e, _ = edge_topology(faces, n)
    return set((e[:, 0] * n + e[:, 1]).tolist())


def _key(a, b, n):
    return min(a, b) * n + max(a, b)


@pytest.mark.parametrize("cloud, guard", [("star", "STAR"), ("cup", "STAR"), ("star", "GENERAL"), ("cup", "GENERAL")])
def test_each_new_vertex_is_the_midpoint_of_its_reported_parent_edge(bench_clouds, cloud, guard):
    pts = {"star": bench_clouds.star(600, 1), "cup": bench_clouds.cup(400, 0)}[cloud]
    params = PaperParams(subdivision_level=1, deformation_max_iterations=20, guard=guard)
    state = start(pts, params)
    before = {"x": state.vertices.copy(), "faces": state.faces.copy()}
    splits = []

    def check(k, vertices, stats):
        n_old, n_new = len(before["x"]), len(state.vertices)
        if n_new == n_old:
            assert "split_parents" not in stats
        else:
            parents = stats["split_parents"]
            assert parents.shape == (n_new - n_old, 2) and parents.dtype == np.int64
            assert (parents >= 0).all() and (parents < n_old).all()  # old vertices
            old_edges, new_edges = _edge_keys(before["faces"], n_new), _edge_keys(state.faces, n_new)
            for m, (a, b) in enumerate(parents.tolist(), start=n_old):
                assert _key(a, b, n_new) in old_edges  # an edge of the mesh before the split
                assert _key(a, b, n_new) not in new_edges  # split: gone, its halves meet at m
                assert _key(a, m, n_new) in new_edges and _key(m, b, n_new) in new_edges
            x = state.vertices  # the split is the iteration's last change: this is the moment of it
            mid = 0.5 * (x[parents[:, 0]] + x[parents[:, 1]])
            assert np.allclose(x[n_old:], mid, rtol=0, atol=1e-14)
            assert np.allclose(vertices[n_old:], state.to_cloud(mid), rtol=0, atol=1e-12)
            splits.append(len(parents))
        before["x"], before["faces"] = state.vertices.copy(), state.faces.copy()

    step(state, pts, params, on_iteration=check)
    assert len(splits) >= 3 and sum(splits) > 50  # refinement ran, several times
