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
  centres, then separating axes (boxes, face normals, in-plane edge normals), then the exact
  triangle–triangle test and distance, so two faces closer than the skin count as meeting.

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
FOLD_LIMIT = -0.99996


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
    """Pairs (i, j), i in faces_sel, whose bounding spheres come within skin; a pair of two
    selected faces comes once. Faces are split at a typical radius r0 so that one large face
    cannot widen every query: small faces are paired through one distance query at 2·r0 (over
    all pairs when most faces are selected, from the selected ones otherwise), the few large
    ones through their own reach."""
    r0 = float(np.quantile(radius, 0.99)) if len(radius) > 100 else float(radius.max())
    big = radius > r0
    sel = np.zeros(len(radius), dtype=bool)
    sel[faces_sel] = True
    small, large = np.flatnonzero(~big), np.flatnonzero(big)
    reach = 2.0 * r0 + skin
    pa, pb = [], []
    if len(small):
        tree = cKDTree(centre[small])
        small_sel = np.flatnonzero(sel[small])
        if 3 * len(small_sel) > len(small):
            pq = tree.query_pairs(reach, output_type="ndarray")
            pa.append(small[pq[:, 0]])
            pb.append(small[pq[:, 1]])
        elif len(small_sel):
            m = cKDTree(centre[small[small_sel]]).sparse_distance_matrix(tree, reach, output_type="ndarray")
            pa.append(small[small_sel[m["i"]]])
            pb.append(small[m["j"]])
        if len(large):
            hits = tree.query_ball_point(centre[large], radius[large] + r0 + skin, return_sorted=False)
            counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
            if counts.sum():
                pa.append(np.repeat(large, counts))
                pb.append(small[np.concatenate(hits).astype(np.int64)])
    if len(large) > 1:
        ga, gb = np.triu_indices(len(large), 1)
        pa.append(large[ga])
        pb.append(large[gb])
    if not pa:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    a, b = np.concatenate(pa), np.concatenate(pb)
    # the selected face first; pairs touching no selected face dropped
    swap = ~sel[a]
    i, j = np.where(swap, b, a), np.where(swap, a, b)
    keep = sel[i] & (i != j)
    i, j = i[keep], j[keep]
    d = np.linalg.norm(centre[i] - centre[j], axis=1)
    near = d <= radius[i] + radius[j] + skin
    return i[near], j[near]


def _gaps(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Gap between the projections of triangles a and b (P×3×3) on axes (P×3, any length), in
    units of the axis's length: positive means the axis separates them by that much."""
    pa = np.einsum("pkj,pj->pk", a, axis)
    pb = np.einsum("pkj,pj->pk", b, axis)
    norm = np.maximum(np.sqrt(np.einsum("pj,pj->p", axis, axis)), 1e-300)
    return np.maximum(pb.min(1) - pa.max(1), pa.min(1) - pb.max(1)) / norm


def _unseparated(tri: np.ndarray, i: np.ndarray, j: np.ndarray, skin: float):
    """The pairs (i, j) of triangles no cheap separating axis keeps more than skin apart (the
    projection on a line never lengthens a distance, so a gap there is a proof): the
    coordinate axes (boxes), the two face normals, then the six in-plane edge normals, which
    separate the near-coplanar neighbours a smooth foil is full of."""
    a, b = tri[i], tri[j]
    lo_a, hi_a, lo_b, hi_b = a.min(1), a.max(1), b.min(1), b.max(1)
    apart = ((lo_a > hi_b + skin) | (lo_b > hi_a + skin)).any(1)
    a, b, i, j = a[~apart], b[~apart], i[~apart], j[~apart]
    na = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    nb = np.cross(b[:, 1] - b[:, 0], b[:, 2] - b[:, 0])
    apart = (_gaps(a, b, na) > skin) | (_gaps(a, b, nb) > skin)
    for t, n in ((a, na), (b, nb)):
        for k in range(3):
            apart |= _gaps(a, b, np.cross(n, t[:, (k + 1) % 3] - t[:, k])) > skin
    return i[~apart], j[~apart]


def crossing_pairs(y: np.ndarray, topo: Topology, faces_sel: np.ndarray, skin: float) -> np.ndarray:
    """Faces among ``faces_sel`` that meet (or come within skin of) a face they share no vertex
    with, at positions y: bounding spheres first (one centroid tree), then separating axes, then
    the exact triangle–triangle test for what is left."""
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
    i, j = _unseparated(tri, i, j, skin)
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
