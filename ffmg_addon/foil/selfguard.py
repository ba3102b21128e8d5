"""The foil against itself: no two of its faces ever meet except in a shared edge or vertex.

Two kinds of pairs, two tests, both at the end of a step (or of a remeshing change) and only
around what moved:

* **Faces sharing a vertex or an edge** (a vertex's star). Project the star onto the plane
  across the vertex's mean normal N: if every face is positively oriented seen along N and the
  faces' angles at the vertex add up to one turn, the projected triangles fill disjoint sectors,
  so the star is a graph over that plane and embedded (``star_failures``). Stars that fail this
  quick test are tested exactly: faces sharing one vertex s cross beyond it exactly when the
  edge of one opposite s meets the other face; faces sharing an edge overlap when folded flat
  onto each other, so a fold sharper than ``FOLD_LIMIT`` counts as one
  (``adjacent_pairs_cross``).
* **Faces sharing no vertex** (``crossing_pairs``): bounding spheres through one tree of face
  centres, then separating planes, then the exact triangle–triangle test and distance, so two
  faces closer than the skin count as meeting.

Neither test assumes anything about the foil's shape (no centre it must be star-shaped from).
A step is short (at most m_tol a vertex), and a vertex whose faces fail is held back.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.intersect import segments_triangles_intersect, triangle_pairs_intersect
from ..geometry.topology import Topology
from . import collision

# A star passes the quick test if every face has n_f · N above this (relative to |n_f|) ...
STAR_MIN_COS = 1e-3
# ... and its projected angles at v add up to within this of 2π (a double cover is 4π).
STAR_TURN_SLACK = 0.5
# An edge whose two faces' normals are closer to opposite than this counts as folded onto itself.
FOLD_LIMIT = -0.995


def adjacent_pairs_cross(x: np.ndarray, faces: np.ndarray, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
    """Bool per pair of faces sharing one vertex or one edge: they meet beyond what they share
    (or fold flat onto each other), at positions x."""
    fa, fb = faces[fi], faces[fj]
    eq = fa[:, :, None] == fb[:, None, :]
    shared = eq.any(axis=2).sum(axis=1)
    hit = shared >= 3
    r = np.arange(3)
    one = np.flatnonzero(shared == 1)
    if len(one):
        ka = np.argmax(eq[one].any(axis=2), axis=1)
        kb = np.argmax(eq[one].any(axis=1), axis=1)
        A = x[np.take_along_axis(fa[one], (ka[:, None] + r) % 3, axis=1)]
        B = x[np.take_along_axis(fb[one], (kb[:, None] + r) % 3, axis=1)]
        hit[one] = segments_triangles_intersect(A[:, 1], A[:, 2], B) | segments_triangles_intersect(B[:, 1], B[:, 2], A)
    two = np.flatnonzero(shared == 2)
    if len(two):
        A = x[fa[two]]
        B = x[fb[two]]
        na = np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
        nb = np.cross(B[:, 1] - B[:, 0], B[:, 2] - B[:, 0])
        la = np.linalg.norm(na, axis=1)
        lb = np.linalg.norm(nb, axis=1)
        cos = np.einsum("ij,ij->i", na, nb) / np.maximum(la * lb, 1e-300)
        hit[two] = (cos < FOLD_LIMIT) | (la <= 0) | (lb <= 0)
    return hit


def ring_failures(x: np.ndarray, topo: Topology, vertices: np.ndarray) -> np.ndarray:
    """The given vertices whose star of faces crosses itself at positions x (exact)."""
    v, fi, fj = topo.ring_pairs(vertices)
    if len(v) == 0:
        return np.zeros(0, dtype=np.int64)
    bad = adjacent_pairs_cross(x, topo.faces, fi, fj)
    return np.unique(v[bad])


def star_failures(y: np.ndarray, topo: Topology, cross: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """The given vertices whose star crosses itself at positions y (cross: F×3 face cross
    products at y). Quick projected test first, the exact one for the stars it cannot clear."""
    vertices = np.asarray(vertices, dtype=np.int64)
    if len(vertices) == 0:
        return vertices
    f = topo.faces
    nv = topo.n_vertices
    want = np.zeros(nv, dtype=bool)
    want[vertices] = True
    # corners (face, k) of the wanted vertices
    corner_v = f.ravel()
    sel = np.flatnonzero(want[corner_v])
    fi, k = sel // 3, sel % 3
    v = corner_v[sel]
    normal_sum = np.zeros((nv, 3))
    for j in range(3):
        normal_sum[:, j] = np.bincount(v, cross[fi, j], minlength=nv)
    N = normal_sum / np.maximum(np.linalg.norm(normal_sum, axis=1), 1e-300)[:, None]
    p = y[v]
    e1 = y[f[fi, (k + 1) % 3]] - p
    e2 = y[f[fi, (k + 2) % 3]] - p
    Nv = N[v]
    c = cross[fi]
    lc = np.sqrt(np.einsum("ij,ij->i", c, c))
    s = np.einsum("ij,ij->i", c, Nv)
    cosine = np.einsum("ij,ij->i", e1, e2) - np.einsum("ij,ij->i", e1, Nv) * np.einsum("ij,ij->i", e2, Nv)
    angle = np.arctan2(s, cosine)
    bad_corner = s <= STAR_MIN_COS * lc
    turn = np.bincount(v, angle, minlength=nv)
    bad = np.zeros(nv, dtype=bool)
    bad[v[bad_corner]] = True
    bad |= want & (np.abs(turn - 2.0 * np.pi) > STAR_TURN_SLACK)
    doubt = np.flatnonzero(bad & want)
    if len(doubt) == 0:
        return doubt
    return ring_failures(y, topo, doubt)


def _face_spheres(y: np.ndarray, faces: np.ndarray):
    tri = np.stack([np.take(y, faces[:, k], axis=0) for k in range(3)], axis=1)
    centre = tri.mean(axis=1)
    off = tri - centre[:, None]
    radius = np.sqrt(np.einsum("fkj,fkj->fk", off, off).max(axis=1))
    return tri, centre, radius


def _sphere_pairs(centre, radius, faces_sel, skin):
    """Pairs (i in faces_sel, j any face) whose bounding spheres come within skin. Faces are
    split at a typical radius r0 so that one large face cannot widen every query: small faces
    are paired through one distance query at 2·r0, the few large ones through their own."""
    r0 = float(np.quantile(radius, 0.99)) if len(radius) > 100 else float(radius.max())
    big = radius > r0
    sel = np.zeros(len(radius), dtype=bool)
    sel[faces_sel] = True
    everyone = cKDTree(centre)
    pi, pj = [], []
    small_sel = np.flatnonzero(sel & ~big)
    if len(small_sel):
        m = cKDTree(centre[small_sel]).sparse_distance_matrix(everyone, 2.0 * r0 + skin, output_type="ndarray")
        pi.append(small_sel[m["i"]])
        pj.append(m["j"].astype(np.int64))
    large = np.flatnonzero(big)
    if len(large):
        # a large face against the small ones (each at its own reach), and against the few
        # other large ones directly
        small = np.flatnonzero(~big)
        hits = cKDTree(centre[small]).query_ball_point(centre[large], radius[large] + r0 + skin) if len(small) else []
        counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
        a = np.repeat(large, counts) if len(hits) else np.zeros(0, dtype=np.int64)
        b = small[np.concatenate(hits).astype(np.int64)] if counts.sum() else np.zeros(0, dtype=np.int64)
        ga, gb = np.meshgrid(large, large, indexing="ij")
        a, b = np.concatenate([a, ga.ravel()]), np.concatenate([b, gb.ravel()])
        # oriented (selected, other); a small selected face meets a large one here only
        keep_a, keep_b = sel[a], sel[b] & ~big[b]
        pi += [a[keep_a], b[keep_b]]
        pj += [b[keep_a], a[keep_b]]
    if not pi:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    i, j = np.concatenate(pi), np.concatenate(pj)
    d = np.linalg.norm(centre[i] - centre[j], axis=1)
    near = (d <= radius[i] + radius[j] + skin) & (i != j)
    return i[near], j[near]


def crossing_pairs(y: np.ndarray, topo: Topology, faces_sel: np.ndarray, skin: float) -> np.ndarray:
    """Faces among ``faces_sel`` that meet (or come within skin of) a face they share no vertex
    with, at positions y: bounding spheres first (one centroid tree), then a separating-plane
    test, then the exact triangle–triangle test for what is left."""
    faces_sel = np.asarray(faces_sel, dtype=np.int64)
    if len(faces_sel) == 0:
        return faces_sel
    f = topo.faces
    tri, centre, radius = _face_spheres(y, f)
    i, j = _sphere_pairs(centre, radius, faces_sel, skin)
    if len(i) == 0:
        return np.zeros(0, dtype=np.int64)
    share = topo.shared_vertex_mask(i, j)
    i, j = i[~share], j[~share]
    if len(i) == 0:
        return np.zeros(0, dtype=np.int64)
    # separating planes: all corners of one strictly on one side of the other's plane (by skin)
    a, b = tri[i], tri[j]
    na = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    nb = np.cross(b[:, 1] - b[:, 0], b[:, 2] - b[:, 0])
    la = np.sqrt(np.einsum("ij,ij->i", na, na))
    lb = np.sqrt(np.einsum("ij,ij->i", nb, nb))
    sb = np.einsum("pj,pkj->pk", na, b - a[:, :1]) / np.maximum(la, 1e-300)[:, None]
    sa = np.einsum("pj,pkj->pk", nb, a - b[:, :1]) / np.maximum(lb, 1e-300)[:, None]
    sep = (sb > skin).all(1) | (sb < -skin).all(1) | (sa > skin).all(1) | (sa < -skin).all(1)
    i, j = i[~sep], j[~sep]
    if len(i) == 0:
        return np.zeros(0, dtype=np.int64)
    gap = np.zeros(len(i))
    close = triangle_pairs_intersect(tri[i], tri[j])
    rest = ~close
    if rest.any():
        gap = collision.triangle_distance(tri[i[rest]], tri[j[rest]])
        close[np.flatnonzero(rest)[gap <= skin]] = True
    return np.unique(np.concatenate([i[close], j[close]]))


class SelfGuard:
    """Checks at the end of every step that no two faces sharing no vertex meet (see
    ``crossing_pairs``), for the faces that moved."""

    def __init__(self, skin: float):
        self.skin = skin

    def check(self, y: np.ndarray, topo: Topology, moved_faces: np.ndarray) -> np.ndarray:
        """Vertices of moved faces that meet a face they share no vertex with, at y."""
        bad = crossing_pairs(y, topo, moved_faces, self.skin)
        return np.unique(topo.faces[bad].ravel())


__all__ = ["SelfGuard", "adjacent_pairs_cross", "crossing_pairs", "ring_failures", "star_failures"]
