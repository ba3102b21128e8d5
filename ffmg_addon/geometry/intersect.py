"""Triangle–triangle intersection (vectorized) and a mesh's self-intersections.

The narrow phase decides each pair with orientation predicates (signed volumes), as Guigue
& Devillers 2003 do: two triangles in different planes meet exactly when an edge of one
meets the other (the intersection segment's ends lie on edges), and an edge meets a
triangle when its ends are not strictly on one side of the plane and the line through it
passes through the triangle (three signed volumes of one sign). Coplanar pairs are decided
in 2D. Touching counts as intersecting (the triangles are closed sets). A corner counts as on
the other triangle's plane when its distance to it is within ``eps`` × the pair's size
(the signed volume against the plane's normal, so the tolerance is a distance whatever the
triangle's shape: a sliver's tiny normal does not make its neighbours "coplanar"), and the
other determinants within ``eps`` × (pair size)³ count as zero; so exactly coplanar, touching
and shared-vertex configurations are decided the same way whatever the rounding, while
near-coplanar faces a little apart (slivers beside their neighbours) are not reported.
``eps=0`` is the plain floating-point sign test. What rounding cannot decide stays undecided:
faces less than about 1e-8 of their size apart whose planes differ by less than about 1e-6
(the line test then crosses a plane at a grazing angle) may be reported as touching.

Broad phases: ``self_intersections`` files the faces in an adaptive octree, each face in the
cells it really meets (``broad.octree_leaves``), so the long thin faces of star-shaped foils
stay cheap; its candidates are then pruned by boxes, shared vertices and plane sides, which
drop only pairs the exact test rejects. ``intersecting_pairs_between`` (a few moved faces
against the mesh) keeps pairs whose bounding spheres and boxes overlap, found with one
cKDTree per group of similarly sized faces (``distance.FaceIndex``). Either way the result
is that of the exact test on all pairs (``brute_force_intersections``).
"""

from __future__ import annotations

import numpy as np

from .broad import SLACK_REL, corner_bounds, leaf_pairs, octree_leaves
from .distance import FaceIndex, _near_pairs
from .mesh import _faces


def _det3(u, v, w):
    """det[u, v, w] along the last axis."""
    return (
        u[..., 0] * (v[..., 1] * w[..., 2] - v[..., 2] * w[..., 1])
        - u[..., 1] * (v[..., 0] * w[..., 2] - v[..., 2] * w[..., 0])
        + u[..., 2] * (v[..., 0] * w[..., 1] - v[..., 1] * w[..., 0])
    )


def _snap(x, tol):
    return np.where(np.abs(x) <= tol, 0.0, x)


def _same_sign3(o1, o2, o3):
    """All ≥ 0 or all ≤ 0."""
    return ((o1 >= 0) & (o2 >= 0) & (o3 >= 0)) | ((o1 <= 0) & (o2 <= 0) & (o3 <= 0))


# Signed volumes of the line tests count as zero only within rounding: this many units of
# float64 round-off relative to |d| |u| |v| (their size; the vectors are differences of the
# given coordinates, so each carries one rounding relative to itself). Larger tolerances would
# call a line passing a sliver's edge nearly parallel, well apart from it, "touching".
ORIENT_REL = 16 * np.finfo(float).eps


def _orient_rel(eps, n):
    """Relative tolerance (n,) of the line-test signed volumes; 0 when eps is 0."""
    return np.full(n, min(float(eps), ORIENT_REL))


def _edge_orientations(d, tri, rel):
    """Signed volumes det[d, tri_k, tri_k+1] (N each) for a line through the origin along d
    against the triangle tri (N×3×3, relative to a point on the line), snapped to zero within
    ``rel`` × |d| |tri_k| |tri_k+1|."""
    n = np.linalg.norm(tri, axis=2)
    nd = np.linalg.norm(d, axis=1)
    return tuple(
        _snap(_det3(d, tri[:, k], tri[:, (k + 1) % 3]), rel * nd * n[:, k] * n[:, (k + 1) % 3]) for k in range(3)
    )


def _orient2d(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def _coplanar_intersect(A, B, normal, tol1):
    """2D test for coplanar pairs: A, B (M×3×3), normal (M×3) of their common plane, tol1 (M,):
    a point within this distance of a line (in the projection) is on it."""
    t9 = tol1[:, None, None]
    drop = np.argmax(np.abs(normal), axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]  # M×2
    a = np.take_along_axis(A, keep[:, None, :], axis=2)  # M×3×2
    b = np.take_along_axis(B, keep[:, None, :], axis=2)
    # Edges: (p1, p2) of A against (q1, q2) of B, all nine pairs.
    p1, p2 = a[:, :, None, :], np.roll(a, -1, axis=1)[:, :, None, :]
    q1, q2 = b[:, None, :, :], np.roll(b, -1, axis=1)[:, None, :, :]
    lp = np.linalg.norm(p2 - p1, axis=-1)
    lq = np.linalg.norm(q2 - q1, axis=-1)
    o1 = _snap(_orient2d(p1, p2, q1), t9 * lp)
    o2 = _snap(_orient2d(p1, p2, q2), t9 * lp)
    o3 = _snap(_orient2d(q1, q2, p1), t9 * lq)
    o4 = _snap(_orient2d(q1, q2, p2), t9 * lq)
    cross = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    collinear = (o1 == 0) & (o2 == 0)
    # Collinear edges meet only if their extents overlap on both axes.
    lo_p, hi_p = np.minimum(p1, p2), np.maximum(p1, p2)
    lo_q, hi_q = np.minimum(q1, q2), np.maximum(q1, q2)
    overlap = np.all((lo_p <= hi_q) & (lo_q <= hi_p), axis=-1)
    edge_hit = np.where(collinear, overlap, cross).any(axis=(1, 2))

    def inside(pt, t):  # pt (M×2) in triangle t (M×3×2), inclusive; degenerate t never contains
        e = np.linalg.norm(np.roll(t, -1, axis=1) - t, axis=2)  # M×3 edge lengths
        s1 = _snap(_orient2d(t[:, 0], t[:, 1], pt), tol1 * e[:, 0])
        s2 = _snap(_orient2d(t[:, 1], t[:, 2], pt), tol1 * e[:, 1])
        s3 = _snap(_orient2d(t[:, 2], t[:, 0], pt), tol1 * e[:, 2])
        area2 = _snap(_orient2d(t[:, 0], t[:, 1], t[:, 2]), tol1 * e.max(axis=1))
        return _same_sign3(s1, s2, s3) & (area2 != 0)

    return edge_hit | inside(a[:, 0], b) | inside(b[:, 0], a)


def triangle_pairs_intersect(A, B, eps: float = 1e-12) -> np.ndarray:
    """Bool (N,): does triangle A[i] (3×3) intersect triangle B[i]? Closed triangles, so
    touching at a point or along an edge counts. Coplanar pairs are handled exactly.

    ``eps`` is the relative tolerance (see the module's docstring): a corner within
    ``eps`` × the pair's size of the other plane is on it; other signed volumes within
    ``eps`` × size³ count as zero. The default decides touching configurations robustly and
    reports no near-coplanar pair whose gap exceeds 1e-12 of its size; ``eps=0`` is exact
    floating-point signs.
    A degenerate (zero-area) triangle is tested by its edges against the other triangle;
    two degenerate triangles are never reported.
    """
    A0 = np.asarray(A, dtype=float).reshape(-1, 3, 3)
    B0 = np.asarray(B, dtype=float).reshape(-1, 3, 3)
    n = len(A0)
    if n == 0:
        return np.zeros(0, bool)
    o = A0[:, :1, :]
    A = A0 - o
    B = B0 - o
    L = np.maximum(np.abs(A).max(axis=(1, 2)), np.abs(B).max(axis=(1, 2)))
    L = np.where(L > 0, L, 1.0)
    rel = _orient_rel(eps, n)[:, None]
    nA = np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
    nB = np.cross(B[:, 1] - B[:, 0], B[:, 2] - B[:, 0])
    lA, lB = np.linalg.norm(nA, axis=1), np.linalg.norm(nB, axis=1)
    # corner-to-plane: a distance within eps * L (times |n|, as the volumes carry it)
    dB = _snap(np.einsum("ni,nki->nk", nA, B - A[:, :1]), (eps * L * lA)[:, None])  # B's corners vs A's plane
    dA = _snap(np.einsum("ni,nki->nk", nB, A - B[:, :1]), (eps * L * lB)[:, None])
    sep = np.all(dB > 0, 1) | np.all(dB < 0, 1) | np.all(dA > 0, 1) | np.all(dA < 0, 1)
    # A degenerate triangle has no plane: it is decided as segments against the other one.
    degA = lA <= eps * L**2
    degB = lB <= eps * L**2
    coplanar = (np.all(dB == 0, 1) & ~degA) | (np.all(dA == 0, 1) & ~degB)
    out = np.zeros(n, bool)

    gen = np.flatnonzero(~sep & ~coplanar)
    if len(gen):
        a, b, da, db, t = A0[gen], B0[gen], dA[gen], dB[gen], rel[gen]  # line tests: given coordinates
        hit = np.zeros(len(gen), bool)
        for seg, sd, tri in ((b, db, a), (a, da, b)):  # edges of one against the other triangle
            for k in range(3):
                p, q = seg[:, k], seg[:, (k + 1) % 3]
                sp, sq = sd[:, k], sd[:, (k + 1) % 3]
                straddle = (sp * sq <= 0) & ~((sp == 0) & (sq == 0))
                d = q - p
                o1, o2, o3 = _edge_orientations(d, tri - p[:, None, :], t[:, 0])
                hit |= straddle & _same_sign3(o1, o2, o3)
        out[gen] = hit

    cop = np.flatnonzero(~sep & coplanar)
    if len(cop):
        normal = np.where(
            (np.linalg.norm(nA[cop], axis=1) >= np.linalg.norm(nB[cop], axis=1))[:, None], nA[cop], nB[cop]
        )
        out[cop] = _coplanar_intersect(A[cop], B[cop], normal, eps * L[cop]) & (np.linalg.norm(normal, axis=1) > 0)
    return out


def segments_triangles_intersect(P, Q, A, eps: float = 1e-12) -> np.ndarray:
    """Bool (N,): does the closed segment P[i]Q[i] (N×3 each) meet the closed triangle A[i]
    (N×3×3)? For example, a vertex's path during a step against a face. Same predicates and
    tolerance as ``triangle_pairs_intersect``; segments in the triangle's plane are decided in 2D."""
    P0 = np.asarray(P, dtype=float).reshape(-1, 3)
    Q0 = np.asarray(Q, dtype=float).reshape(-1, 3)
    A0 = np.asarray(A, dtype=float).reshape(-1, 3, 3)
    n = len(A0)
    if n == 0:
        return np.zeros(0, bool)
    P, Q, A = P0, Q0, A0
    o = A[:, :1, :]
    A = A - o
    P = P - o[:, 0]
    Q = Q - o[:, 0]
    L = np.maximum(np.abs(A).max(axis=(1, 2)), np.maximum(np.abs(P).max(axis=1), np.abs(Q).max(axis=1)))
    L = np.where(L > 0, L, 1.0)
    rel = _orient_rel(eps, n)
    nA = np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
    lA = np.linalg.norm(nA, axis=1)
    deg = lA <= eps * L**2
    sp = _snap(np.einsum("ni,ni->n", nA, P - A[:, 0]), eps * L * lA)  # distances within eps * L
    sq = _snap(np.einsum("ni,ni->n", nA, Q - A[:, 0]), eps * L * lA)
    out = np.zeros(n, bool)
    gen = (sp * sq <= 0) & ~((sp == 0) & (sq == 0)) & ~deg
    if gen.any():
        p, d, t = P0[gen], Q0[gen] - P0[gen], A0[gen]  # line tests: given coordinates
        out[gen] = _same_sign3(*_edge_orientations(d, t - p[:, None, :], rel[gen]))
    cop = (sp == 0) & (sq == 0) & ~deg
    if cop.any():
        seg = np.stack([P[cop], Q[cop], Q[cop]], axis=1)  # a degenerate triangle: the segment
        out[cop] = _coplanar_intersect(A[cop], seg, nA[cop], eps * L[cop])
    return out


# ---------------------------------------------------------------------------------------
# Mesh self-intersections
# ---------------------------------------------------------------------------------------


def _share_vertex(fa, fb):
    return np.any(fa[:, :, None] == fb[:, None, :], axis=(1, 2))


def _filter_and_test(index: FaceIndex, i, j, eps, chunk=1 << 17):
    """Keep candidate pairs (i, j) with overlapping spheres and boxes, no shared vertex, that
    intersect. Returns (K×2) with i < j, sorted, unique."""
    i, j = np.minimum(i, j), np.maximum(i, j)
    keep = i != j
    i, j = i[keep], j[keep]
    if len(i):
        key = np.unique(i * np.int64(len(index.faces)) + j)
        i, j = key // len(index.faces), key % len(index.faces)
    c, r = index.centroids, index.radii
    d2 = np.einsum("ni,ni->n", c[i] - c[j], c[i] - c[j])
    slack = 1e-9 * (r[i] + r[j])
    m = d2 <= (r[i] + r[j] + slack) ** 2
    m &= np.all((index.lo[i] <= index.hi[j] + slack[:, None]) & (index.lo[j] <= index.hi[i] + slack[:, None]), axis=1)
    i, j = i[m], j[m]
    f = index.faces
    m = ~_share_vertex(f[i], f[j])
    i, j = i[m], j[m]
    v = index.vertices
    hit = np.zeros(len(i), bool)
    for s in range(0, len(i), chunk):
        hit[s : s + chunk] = triangle_pairs_intersect(v[f[i[s : s + chunk]]], v[f[j[s : s + chunk]]], eps)
    return np.stack([i[hit], j[hit]], axis=1).astype(np.int64)


def candidate_pairs(index: FaceIndex):
    """All face pairs (i, j), i < j, whose bounding spheres may overlap (a superset)."""
    ii, jj = [], []
    g = index.groups
    for a in range(len(g)):
        ia, ta, ra = g[a]
        p = ta.query_pairs(2 * ra * (1 + 1e-9), output_type="ndarray")
        ii.append(ia[p[:, 0]])
        jj.append(ia[p[:, 1]])
        for b in range(a + 1, len(g)):
            ib, tb, rb = g[b]
            sdm = ta.sparse_distance_matrix(tb, (ra + rb) * (1 + 1e-9), output_type="ndarray")
            ii.append(ia[sdm["i"]])
            jj.append(ib[sdm["j"]])
    if not ii:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(ii).astype(np.int64), np.concatenate(jj).astype(np.int64)


# Candidate pairs held at once by ``self_intersections`` (memory stays bounded however long
# and thin the faces are, e.g. a star-shaped foil's faces spanning a neck).
PAIR_BUDGET = 1 << 21


class _Faces:
    """Per-face data for the pair filters, as contiguous per-coordinate arrays (1D gathers are
    the fast ones): corners, boxes and sizes, normals (cross(c1 − c0, c2 − c0), as
    ``triangle_pairs_intersect`` computes them) and their lengths, vertex ids."""

    def __init__(self, v, f):
        self.f = f
        self.corners = c = v[f]
        lo, hi = corner_bounds(c)
        self.size = (hi - lo).max(axis=1)
        n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
        self.normal_len = np.linalg.norm(n, axis=1)
        col = np.ascontiguousarray
        self.n = [col(n[:, a]) for a in range(3)]
        self.c = [[col(c[:, k, a]) for a in range(3)] for k in range(3)]
        self.lo = [col(lo[:, a]) for a in range(3)]
        self.hi = [col(hi[:, a]) for a in range(3)]
        self.fk = [col(f[:, k]) for k in range(3)]

    def boxes_overlap(self, i, j):
        """Boxes of faces i and j overlap, within SLACK_REL × their sizes."""
        slack = SLACK_REL * (self.size[i] + self.size[j])
        m = np.ones(len(i), bool)
        for lo, hi in zip(self.lo, self.hi):
            m &= (lo[i] <= hi[j] + slack) & (lo[j] <= hi[i] + slack)
        return m

    def share_vertex(self, i, j):
        fi = [f[i] for f in self.fk]
        fj = [f[j] for f in self.fk]
        m = np.zeros(len(i), bool)
        for a in fi:
            for b in fj:
                m |= a == b
        return m

    def plane_separated(self, i, j, eps):
        """All of j's corners strictly on one side of i's plane, or i's of j's, by more than
        ``triangle_pairs_intersect``'s snapping tolerance (eps × size × |n|, the size at most
        the pair's largest box extent U) plus rounding: exactly pairs it rejects first, so
        dropping them changes no result."""
        U = np.maximum.reduce([np.maximum(hi[i], hi[j]) - np.minimum(lo[i], lo[j]) for lo, hi in zip(self.lo, self.hi)])
        tol = U * (2.0 * eps + 1e-13)
        sep = np.zeros(len(i), bool)
        for a, b in ((i, j), (j, i)):
            n = [x[a] for x in self.n]
            o = [x[a] for x in self.c[0]]
            t = tol * self.normal_len[a]
            d = [sum(n[x] * (self.c[k][x][b] - o[x]) for x in range(3)) for k in range(3)]
            sep |= ((d[0] > t) & (d[1] > t) & (d[2] > t)) | ((d[0] < -t) & (d[1] < -t) & (d[2] < -t))
        return sep


def _test_candidates(fd: _Faces, i, j, eps, piece=1 << 15):
    """Intersecting pairs (K×2, i < j, unique) among candidates (i, j): boxes overlapping within
    SLACK_REL × their size, no shared vertex, not separated by a plane, then the exact test.
    The filters run in cache-sized pieces."""
    ii, jj = [], []
    for s in range(0, len(i), piece):
        a, b = i[s : s + piece], j[s : s + piece]
        m = fd.boxes_overlap(a, b)
        a, b = a[m], b[m]
        m = ~fd.share_vertex(a, b)
        ii.append(a[m])
        jj.append(b[m])
    i, j = np.concatenate(ii), np.concatenate(jj)
    if len(i) == 0:
        return np.zeros((0, 2), np.int64)
    n = np.int64(len(fd.f))
    key = np.unique(np.minimum(i, j) * n + np.maximum(i, j))
    i, j = key // n, key % n
    ii, jj = [], []
    for s in range(0, len(i), piece):
        a, b = i[s : s + piece], j[s : s + piece]
        m = ~fd.plane_separated(a, b, eps)
        ii.append(a[m])
        jj.append(b[m])
    i, j = np.concatenate(ii), np.concatenate(jj)
    hit = np.concatenate(
        [np.zeros(0, bool)]
        + [
            triangle_pairs_intersect(fd.corners[i[s : s + piece]], fd.corners[j[s : s + piece]], eps)
            for s in range(0, len(i), piece)
        ]
    )
    return np.stack([i[hit], j[hit]], axis=1).astype(np.int64)


def self_intersections(vertices, faces, eps: float = 1e-12, index: FaceIndex | None = None) -> np.ndarray:
    """All pairs of faces (K×2, i < j, sorted) that share no vertex and intersect (closed
    triangles: touching at a point or along an edge counts), as ``brute_force_intersections``
    finds them.

    The broad phase is an adaptive octree over the faces (``broad.octree_leaves``: each face in
    the cells it really meets, so long thin faces stay cheap); the pairs sharing a leaf are
    generated in chunks of at most PAIR_BUDGET, filtered by their boxes, shared vertices and
    plane sides, and tested exactly. ``index`` (a ``FaceIndex`` of the same mesh) only supplies
    the vertices and faces."""
    if index is not None:
        v, f = index.vertices, index.faces
    else:
        v, f = np.asarray(vertices, dtype=float), _faces(faces)
    if len(f) < 2:
        return np.zeros((0, 2), np.int64)
    fd = _Faces(v, f)
    out = []
    for leaf_faces, starts in octree_leaves(fd.corners):
        for i, j in leaf_pairs(leaf_faces, starts, PAIR_BUDGET):
            out.append(_test_candidates(fd, i, j, eps))
    if not out:
        return np.zeros((0, 2), np.int64)
    pairs = np.concatenate(out)
    n = np.int64(len(f))
    key = np.unique(pairs[:, 0] * n + pairs[:, 1])
    return np.stack([key // n, key % n], axis=1).astype(np.int64)


def intersecting_pairs_between(vertices, faces, face_subset, eps: float = 1e-12, index: FaceIndex | None = None):
    """Pairs (K×2, i < j) of intersecting faces sharing no vertex with at least one face in
    ``face_subset`` (indices or a bool mask): re-check only the faces that moved."""
    index = index or FaceIndex(vertices, faces)
    sub = np.asarray(face_subset)
    sub = np.flatnonzero(sub) if sub.dtype == bool else sub.astype(np.int64).reshape(-1)
    if len(sub) == 0 or len(index.faces) < 2:
        return np.zeros((0, 2), np.int64)
    c, r = index.centroids[sub], index.radii[sub]
    ii, jj = [], []
    for idx, tree, rmax in index.groups:
        p, k = _near_pairs(tree, c, r + rmax * (1 + 1e-9))
        ii.append(sub[p])
        jj.append(idx[k])
    return _filter_and_test(index, np.concatenate(ii), np.concatenate(jj), eps)


def adjacent_face_pairs(faces) -> np.ndarray:
    """All pairs (K×2, i < j, sorted, unique) of distinct faces sharing at least one vertex."""
    f = _faces(faces)
    if len(f) < 2:
        return np.zeros((0, 2), np.int64)
    vert = f.reshape(-1)
    face = np.repeat(np.arange(len(f)), 3)
    order = np.argsort(vert, kind="stable")
    vert, face = vert[order], face[order]
    ii, jj = [], []
    k = 1
    while k < len(vert):  # offsets up to the largest vertex degree
        same = vert[k:] == vert[:-k]
        if not same.any():
            break
        ii.append(face[:-k][same])
        jj.append(face[k:][same])
        k += 1
    if not ii:
        return np.zeros((0, 2), np.int64)
    i, j = np.concatenate(ii), np.concatenate(jj)
    i, j = np.minimum(i, j), np.maximum(i, j)
    m = i != j
    key = np.unique(i[m] * np.int64(len(f)) + j[m])
    return np.stack([key // len(f), key % len(f)], axis=1)


def adjacent_intersections(vertices, faces, eps: float = 1e-12) -> np.ndarray:
    """Pairs of faces that share vertices (K×2, i < j) and still meet somewhere else: folds.

    Faces sharing one vertex s meet beyond s exactly when the edge of one opposite s meets the
    other face (the common part is a segment or a region from s, bounded by an opposite edge).
    Faces sharing an edge meet beyond it when they are coplanar and on the same side of it
    (folded flat onto each other). Faces with the same three vertices always count.
    ``self_intersections`` leaves all of these out, as ``BVHTree.overlap`` counts do.
    """
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    pairs = adjacent_face_pairs(f)
    if len(pairs) == 0:
        return pairs
    fa, fb = f[pairs[:, 0]], f[pairs[:, 1]]
    eq = fa[:, :, None] == fb[:, None, :]  # K×3×3
    shared = eq.any(axis=2).sum(axis=1)
    hit = shared >= 3
    # One shared vertex: rotate each face so the shared vertex comes first.
    one = np.flatnonzero(shared == 1)
    if len(one):
        ka = np.argmax(eq[one].any(axis=2), axis=1)
        kb = np.argmax(eq[one].any(axis=1), axis=1)
        r = np.arange(3)
        A = v[np.take_along_axis(fa[one], (ka[:, None] + r) % 3, axis=1)]
        B = v[np.take_along_axis(fb[one], (kb[:, None] + r) % 3, axis=1)]
        hit[one] = segments_triangles_intersect(A[:, 1], A[:, 2], B, eps) | segments_triangles_intersect(
            B[:, 1], B[:, 2], A, eps
        )
    two = np.flatnonzero(shared == 2)
    if len(two):
        ka = np.argmax(~eq[two].any(axis=2), axis=1)  # A's vertex not in B
        kb = np.argmax(~eq[two].any(axis=1), axis=1)
        r = np.arange(3)
        A = v[np.take_along_axis(fa[two], (ka[:, None] + r) % 3, axis=1)]  # (a, s1, s2)
        a = A[:, 0]
        b = v[fb[two, kb]]
        s1, s2 = A[:, 1], A[:, 2]
        L = np.maximum.reduce([np.abs(x - s1).max(axis=1) for x in (a, b, s2)])
        L = np.where(L > 0, L, 1.0)
        e = s2 - s1
        na, nb = np.cross(e, a - s1), np.cross(e, b - s1)
        coplanar = np.abs(np.einsum("ni,ni->n", na, b - s1)) <= eps * L * np.linalg.norm(na, axis=1)
        hit[two] = coplanar & (np.einsum("ni,ni->n", na, nb) > 0)
    return pairs[hit]


def crossing_face_pairs(vertices, faces, eps: float = 1e-12, index: FaceIndex | None = None) -> np.ndarray:
    """Every pair of faces (K×2, i < j, sorted) that meet where they should not: two faces of a
    surface may share an edge or a vertex and nothing more. The union of ``self_intersections``
    (pairs sharing no vertex that meet) and ``adjacent_intersections`` (pairs sharing vertices
    that also meet beyond them): a surface is free of self-intersections when this is empty."""
    v = index.vertices if index is not None else np.asarray(vertices, dtype=float)
    f = index.faces if index is not None else _faces(faces)
    pairs = np.concatenate([self_intersections(v, f, eps, index=index), adjacent_intersections(v, f, eps)])
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64)
    n = np.int64(len(f))
    key = np.unique(pairs[:, 0] * n + pairs[:, 1])
    return np.stack([key // n, key % n], axis=1).astype(np.int64)


def brute_force_intersections(vertices, faces, eps: float = 1e-12) -> np.ndarray:
    """Reference for tests: every pair of faces sharing no vertex, tested exactly (O(F²))."""
    f = _faces(faces)
    v = np.asarray(vertices, dtype=float)
    i, j = np.triu_indices(len(f), k=1)
    m = ~_share_vertex(f[i], f[j])
    i, j = i[m], j[m]
    hit = triangle_pairs_intersect(v[f[i]], v[f[j]], eps)
    return np.stack([i[hit], j[hit]], axis=1).astype(np.int64)
