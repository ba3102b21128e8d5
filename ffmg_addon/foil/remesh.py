"""Isotropic remeshing of the moving foil (Botsch & Kobbelt 2004), every operation guarded.

Edges longer than 4/3 L are split at their midpoints, edges shorter than 4/5 L collapsed to
their midpoints, and edges flipped where the flip makes the two triangles more equilateral
(Delaunay: the two angles facing the edge add up to more than π); tangential relaxation is
part of every iteration's move (``membrane.relaxation``). Each operation keeps the foil's
three promises, with the same arguments as a step (contact.py, selfguard.py, El Topo's
discipline of checking every topological change):

* a split does not move the surface at all (the midpoint lies on the edge), and each new
  face lies inside an old one, so it keeps that face's lists;
* a collapse moves the edge's two ends to its midpoint along straight lines: the faces around
  them are checked exactly like a step (continuous collision detection against the points
  they list, relative motion against the faces they list), the link condition keeps the
  foil a 2-manifold, and the rings around the midpoint are tested at the end;
* a flip replaces the two triangles of an edge by the other two triangles of their
  tetrahedron. Every point of that tetrahedron lies within δ = min(dist(d, abc), dist(c, abd))
  of the old faces (distance to a triangle is convex), so if both old faces are farther than δ
  from every point and from every other face, nothing is inside the swept tetrahedron and
  nothing meets the new faces; the rings of its four corners are tested at the end.

Operations run in parallel on independent sets of edges (no two touch the same faces), chosen
by priority in a vectorized pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.closest import point_triangle_distance
from ..geometry.topology import Topology, csr_slots

SPLIT_ABOVE = 4.0 / 3.0
COLLAPSE_BELOW = 4.0 / 5.0
# Flips only between faces this close to coplanar (cosine of the angle between their normals).
FLIP_FLAT_COS = np.cos(np.radians(25.0))
# A collapse or flip may not turn any remaining face by more than this (cosine).
TURN_COS = np.cos(np.radians(45.0))
# A fold is zipped when its two faces' normals are closer to opposite than this (cosine).
ZIP_COS = -0.7
# Rounds of dropping refused zips and trying the rest: the rim of an opening hole is ragged, and
# one refused zip takes its neighbours with it.
ZIP_ATTEMPTS = 6


@dataclass
class Change:
    """A new face array and how it relates to the old one: parent[i] is the old face new face i
    lies in (splits), or -1 for a face with new geometry (collapses, flips); vertex_map[v] is
    the new index of old vertex v (-1 if removed), new vertices are appended after the kept ones,
    and vertex_parents (K×2) holds the old edge each appended vertex is the midpoint of."""

    vertices: np.ndarray
    faces: np.ndarray
    parent: np.ndarray
    vertex_map: np.ndarray
    vertex_parents: np.ndarray

    def __post_init__(self):
        f = self.faces
        n = len(self.vertices)
        if len(f) and (f.min() < 0 or f.max() >= n):
            raise AssertionError("a remeshing change produced faces with missing vertices")
        if len(f) and ((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])).any():
            raise AssertionError("a remeshing change produced a face with a repeated vertex")


def edge_lengths(x: np.ndarray, topo: Topology) -> np.ndarray:
    d = np.take(x, topo.edges[:, 1], axis=0) - np.take(x, topo.edges[:, 0], axis=0)
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def split_long(x: np.ndarray, topo: Topology, target: float) -> Change | None:
    """Split edges longer than 4/3 target at their midpoints, longest first: an edge is split in
    this pass if it is the longest long edge of both its faces, so each face is halved at most
    once (longest-edge bisection, which keeps the angles away from zero)."""
    length = edge_lengths(x, topo)
    long_ = length > SPLIT_ABOVE * target
    if not long_.any():
        return None
    fe = topo.face_edge
    key = np.where(long_, length, -1.0)[fe]  # F×3
    best = fe[np.arange(len(fe)), np.argmax(key, axis=1)]
    chosen = np.zeros(topo.n_edges, dtype=np.int64)
    np.add.at(chosen, best[key.max(axis=1) > 0], 1)
    split = np.flatnonzero(long_ & (chosen == 2))
    if len(split) == 0:
        return None
    nv = len(x)
    mid_id = np.full(topo.n_edges, -1, dtype=np.int64)
    mid_id[split] = nv + np.arange(len(split))
    ends = topo.edges[split]
    x_new = np.concatenate([x, 0.5 * (x[ends[:, 0]] + x[ends[:, 1]])])
    f = topo.faces
    marked = mid_id[fe] >= 0  # F×3, at most one per face
    cut = marked.any(axis=1)
    k = np.argmax(marked, axis=1)[cut]
    fi = np.flatnonzero(cut)
    a, b, c = f[fi, k], f[fi, (k + 1) % 3], f[fi, (k + 2) % 3]
    m = mid_id[fe[fi, k]]
    keep = np.flatnonzero(~cut)
    faces = np.concatenate([f[keep], np.column_stack([a, m, c]), np.column_stack([m, b, c])])
    parent = np.concatenate([keep, fi, fi])
    return Change(x_new, faces, parent, np.arange(nv), ends)


def _independent(priority: np.ndarray, members: np.ndarray, topo: Topology) -> np.ndarray:
    """Bool per candidate: its priority beats every other candidate whose member vertices are
    within one edge of its own (members: C×k vertex ids). Ties are broken by index."""
    nv = topo.n_vertices
    c = len(priority)
    if c == 0:
        return np.zeros(0, dtype=bool)
    rank = np.empty(c)
    rank[np.lexsort((np.arange(c), priority))] = np.arange(c)
    best = np.full(nv, -1.0)
    np.maximum.at(best, members.ravel(), np.repeat(rank, members.shape[1]))
    best = topo.spread_to_neighbours(best)
    return np.all(best[members] <= rank[:, None], axis=1)


def _turned(x_old, x_new, faces_old, faces_new) -> np.ndarray:
    """Bool per face pair (old, new geometry of the 'same' face): the normal turned too far or vanished."""
    n0 = np.cross(x_old[faces_old[:, 1]] - x_old[faces_old[:, 0]], x_old[faces_old[:, 2]] - x_old[faces_old[:, 0]])
    n1 = np.cross(x_new[faces_new[:, 1]] - x_new[faces_new[:, 0]], x_new[faces_new[:, 2]] - x_new[faces_new[:, 0]])
    l0, l1 = np.linalg.norm(n0, axis=1), np.linalg.norm(n1, axis=1)
    cos = np.einsum("ij,ij->i", n0, n1) / np.maximum(l0 * l1, 1e-300)
    return (cos < TURN_COS) | (l1 <= 1e-14 * np.maximum(l0, 1e-300))


def collapse_short(x, topo: Topology, target: float, guard) -> Change | None:
    """Collapse edges shorter than 4/5 target to their midpoints where every check passes.

    ``guard.try_change(x, change, motion, blame)`` decides: it returns, per candidate, whether
    its region failed a check (then the candidate is dropped and the rest tried again)."""
    nv = topo.n_vertices
    if nv <= 8:
        return None
    length = edge_lengths(x, topo)
    cand = np.flatnonzero(length < COLLAPSE_BELOW * target)
    if len(cand) == 0:
        return None
    e = topo.edges[cand]
    opp = topo.edge_opposite[cand]
    deg = topo.degree
    # link condition: the ends share exactly the two opposite vertices; those keep degree >= 3
    common = _common_neighbours(topo, e[:, 0], e[:, 1])
    ok = (common == 2) & (deg[opp[:, 0]] > 3) & (deg[opp[:, 1]] > 3) & (deg[e[:, 0]] + deg[e[:, 1]] - 4 >= 3)
    cand, e, opp = cand[ok], e[ok], opp[ok]
    if len(cand) == 0:
        return None
    mid = 0.5 * (x[e[:, 0]] + x[e[:, 1]])
    longest = _longest_spoke(x, topo, e, mid)
    ok = longest < SPLIT_ABOVE * target
    cand, e, opp, mid = cand[ok], e[ok], opp[ok], mid[ok]
    pick = _independent(-length[cand], np.column_stack([e, opp]), topo)
    cand, e, opp, mid = cand[pick], e[pick], opp[pick], mid[pick]
    for _attempt in range(3):
        if len(cand) == 0:
            return None
        removed = np.zeros(topo.n_faces, dtype=bool)
        removed[topo.edge_faces[cand].ravel()] = True
        change = _apply_collapses(x, topo, e, mid, removed)
        # faces that remain must not turn over
        kept = np.flatnonzero(~removed)
        motion = np.zeros_like(x)
        motion[e[:, 0]] = mid - x[e[:, 0]]
        motion[e[:, 1]] = mid - x[e[:, 1]]
        turned = _turned(x, x + motion, topo.faces[kept], topo.faces[kept])
        bad_v = guard.try_change(x, topo, change, motion, points_move=True)
        bad = np.zeros(nv, dtype=bool)
        bad[bad_v] = True
        bad[topo.faces[kept[turned]].ravel()] = True
        # a failure blames every collapse within one edge of it
        bad = topo.spread_to_neighbours(bad.astype(float)) > 0
        reject = bad[e[:, 0]] | bad[e[:, 1]]
        if not reject.any():
            return change
        cand, e, opp, mid = cand[~reject], e[~reject], opp[~reject], mid[~reject]
    return None


def _common_neighbours(topo: Topology, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How many neighbours a and b have in common (per pair)."""
    na = topo.vv[csr_slots(topo.vv_ptr, a)]
    own = np.repeat(np.arange(len(a)), topo.degree[a])
    found = topo.find_edges(np.repeat(b, topo.degree[a]), na)
    adjacent_to_b = (found >= 0) & (na != b[own])
    return np.bincount(own[adjacent_to_b], minlength=len(a))


def _longest_spoke(x, topo: Topology, e: np.ndarray, mid: np.ndarray) -> np.ndarray:
    out = np.zeros(len(e))
    for k in range(2):
        v = e[:, k]
        nb = topo.vv[csr_slots(topo.vv_ptr, v)]
        own = np.repeat(np.arange(len(v)), topo.degree[v])
        dist = np.linalg.norm(x[nb] - mid[own], axis=1)
        np.maximum.at(out, own, dist)
    return out


def _apply_collapses(x, topo: Topology, e: np.ndarray, mid: np.ndarray, removed: np.ndarray) -> Change:
    """Merge each edge's second end into its first, placed at the midpoint; drop the two faces
    of each edge and compact the vertices."""
    nv = topo.n_vertices
    target = np.arange(nv)
    target[e[:, 1]] = e[:, 0]
    x_new = x.copy()
    x_new[e[:, 0]] = mid
    faces = target[topo.faces[~removed]]
    keep = np.ones(nv, dtype=bool)
    keep[e[:, 1]] = False
    vertex_map = np.full(nv, -1, dtype=np.int64)
    vertex_map[keep] = np.arange(int(keep.sum()))
    faces = vertex_map[faces]
    moved = np.zeros(nv, dtype=bool)
    moved[e.ravel()] = True
    old_index = np.flatnonzero(~removed)
    parent = np.where(moved[topo.faces[old_index]].any(axis=1), -1, old_index)
    return Change(x_new[keep], faces, parent, vertex_map, np.zeros((0, 2), dtype=np.int64))


def flip_edges(x, topo: Topology, guard) -> Change | None:
    """Delaunay flips of nearly flat edge pairs where every check passes."""
    f = topo.faces
    ef, opp = topo.edge_faces, topo.edge_opposite
    e = topo.edges
    a, b, c, d = e[:, 0], e[:, 1], opp[:, 0], opp[:, 1]
    pa, pb, pc, pd = x[a], x[b], x[c], x[d]

    def angle(p, q, r):  # angle at p in triangle p q r
        u, v = q - p, r - p
        return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))

    alpha = angle(pc, pa, pb)
    beta = angle(pd, pa, pb)
    n1 = np.cross(pb - pa, pc - pa)
    n2 = np.cross(pa - pb, pd - pb)
    cos = np.einsum("ij,ij->i", n1, n2) / np.maximum(np.linalg.norm(n1, axis=1) * np.linalg.norm(n2, axis=1), 1e-300)
    deg = topo.degree
    excess = alpha + beta - np.pi
    cand = (excess > 1e-3) & (cos > FLIP_FLAT_COS) & (deg[a] > 3) & (deg[b] > 3) & (c != d)
    cand = np.flatnonzero(cand)
    if len(cand) == 0:
        return None
    cand = cand[topo.find_edges(c[cand], d[cand]) < 0]
    if len(cand) == 0:
        return None

    def min_angle(p, q, r):
        return np.minimum(np.minimum(angle(p, q, r), angle(q, r, p)), angle(r, p, q))

    old = np.minimum(min_angle(pa[cand], pb[cand], pc[cand]), min_angle(pb[cand], pa[cand], pd[cand]))
    new = np.minimum(min_angle(pc[cand], pd[cand], pb[cand]), min_angle(pd[cand], pc[cand], pa[cand]))
    cand = cand[new > old + 1e-6]
    if len(cand) == 0:
        return None
    # swept tetrahedron: every point of it is within delta of the old faces
    dd, _ = point_triangle_distance(pd[cand], pa[cand], pb[cand], pc[cand])
    dc, _ = point_triangle_distance(pc[cand], pb[cand], pa[cand], pd[cand])
    delta = np.minimum(dd, dc)
    clear = guard.point_clearance()
    f1, f2 = ef[cand, 0], ef[cand, 1]
    roomy = np.minimum(clear[f1], clear[f2]) > delta + guard.skin
    cand, delta = cand[roomy], delta[roomy]
    if len(cand) == 0:
        return None
    pick = _independent(excess[cand], np.column_stack([a[cand], b[cand], c[cand], d[cand]]), topo)
    cand, delta = cand[pick], delta[pick]
    for _attempt in range(3):
        if len(cand) == 0:
            return None
        faces = f.copy()
        f1, f2 = ef[cand, 0], ef[cand, 1]
        # (a, b, c) with a->b forward in f1 and (b, a, d) in f2 become (c, d, b) and (d, c, a)
        faces[f1] = np.column_stack([c[cand], d[cand], b[cand]])
        faces[f2] = np.column_stack([d[cand], c[cand], a[cand]])
        parent = np.arange(len(f))
        parent[f1] = -1
        parent[f2] = -1
        change = Change(x, faces, parent, np.arange(topo.n_vertices), np.zeros((0, 2), dtype=np.int64))
        # the new faces lie within delta of the old ones: a motion of delta, as far as any other
        # face can tell
        motion = np.zeros_like(x)
        motion[c[cand], 0] = 0.5 * delta
        motion[d[cand], 0] = -0.5 * delta
        bad_v = guard.try_change(x, topo, change, motion, points_move=False)
        bad = np.zeros(topo.n_vertices, dtype=bool)
        bad[bad_v] = True
        reject = bad[a[cand]] | bad[b[cand]] | bad[c[cand]] | bad[d[cand]]
        if not reject.any():
            return change
        cand, delta = cand[~reject], delta[~reject]
    return None


def zip_folds(x, topo: Topology, target: float, guard) -> Change | None:
    """Zip tight folds where the foil has folded onto itself across empty space (a fin between
    two arms of the cloud, its two sheets pressed together): at a fold edge (a, b), whose two
    faces (a, b, c) and (b, a, d) face each other, c and d (one on each sheet) are merged at
    their midpoint and the two faces dropped. The fold's rim moves one edge inward, the genus
    does not change (one vertex, three edges and two faces fewer), and the foil stays a
    2-manifold when c and d have no neighbour in common but a and b. Checked like a collapse:
    c and d move to the midpoint along straight lines (so no point between the sheets is
    crossed), and the faces around the new vertex are tested at the end."""
    ef, opp = topo.edge_faces, topo.edge_opposite
    e = topo.edges
    a, b, c, d = e[:, 0], e[:, 1], opp[:, 0], opp[:, 1]
    n1 = np.cross(x[b] - x[a], x[c] - x[a])
    n2 = np.cross(x[a] - x[b], x[d] - x[b])
    cos = np.einsum("ij,ij->i", n1, n2) / np.maximum(np.linalg.norm(n1, axis=1) * np.linalg.norm(n2, axis=1), 1e-300)
    gap = np.linalg.norm(x[c] - x[d], axis=1)
    deg = topo.degree
    cand = np.flatnonzero((cos < ZIP_COS) & (gap < target) & (c != d) & (deg[a] > 3) & (deg[b] > 3))
    if len(cand) == 0:
        return None
    cand = cand[topo.find_edges(c[cand], d[cand]) < 0]
    cand = cand[_common_neighbours(topo, c[cand], d[cand]) == 2]
    if len(cand) == 0:
        return None
    pick = _independent(-cos[cand], np.column_stack([a[cand], b[cand], c[cand], d[cand]]), topo)
    cand = cand[pick]
    nv = topo.n_vertices
    for _attempt in range(ZIP_ATTEMPTS):
        if len(cand) == 0:
            return None
        removed = np.zeros(topo.n_faces, dtype=bool)
        removed[ef[cand].ravel()] = True
        pair = np.column_stack([c[cand], d[cand]])
        mid = 0.5 * (x[pair[:, 0]] + x[pair[:, 1]])
        change = _apply_collapses(x, topo, pair, mid, removed)
        motion = np.zeros_like(x)
        motion[pair[:, 0]] = mid - x[pair[:, 0]]
        motion[pair[:, 1]] = mid - x[pair[:, 1]]
        bad_v = guard.try_change(x, topo, change, motion, points_move=True)
        bad = np.zeros(nv, dtype=bool)
        bad[bad_v] = True
        bad = topo.spread_to_neighbours(bad.astype(float)) > 0
        reject = bad[a[cand]] | bad[b[cand]] | bad[c[cand]] | bad[d[cand]]
        if not reject.any():
            return change
        cand = cand[~reject]
    return None


__all__ = ["Change", "collapse_short", "edge_lengths", "flip_edges", "split_long", "zip_folds"]
