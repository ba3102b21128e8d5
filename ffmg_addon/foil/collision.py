"""Clearances: how far each foil face may still move without touching a cloud point or a face
it shares no vertex with.

The guarantee rests on one observation. If every vertex of a triangle moves (along a straight
line) by less than d, every point of the triangle moves by less than d. So

* a face at distance D from a cloud point (not one of its own vertices' points) cannot sweep
  across the point while its vertices move less than D in total;
* two faces sharing no vertex, at distance D, cannot meet while the sum of their vertices'
  total motions stays below D.

Each face carries two budgets: r_point (distance to the nearest foreign cloud point) and r_face
(its share of the distance to the nearest face it shares no vertex with). Vertices may only move
less than the remaining budgets of all their faces; budgets are recomputed only where they run
out. All distances here are rigorous lower bounds:

* points: exact point–triangle distances to the K points nearest the face's centroid, and
  ``d_K − R`` (the K-th neighbour's distance minus the face's circumradius about its centroid)
  for every point not looked at;
* faces: the best of a bounding-sphere gap and a separating-axis gap (9 axes: both normals,
  the in-plane edge normals of both triangles and the centroid direction) for the K faces with
  the nearest centroids, ``d_K − R_f − R_max`` for the rest.

Budgets are shared consistently: when face f is refreshed, its face budget is at most
``gap/2`` against faces refreshed at the same time and ``gap − r_face(g)`` against any other
face g, so the promises made to g earlier stay kept.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.distance import point_triangle_distance

K_POINTS = 8
K_FACES = 32


def face_spheres(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (M×3) and radii about them (M,) of triangles tri (M×3×3)."""
    c = tri.mean(axis=1)
    r = np.sqrt(np.einsum("mkj,mkj->mk", tri - c[:, None], tri - c[:, None]).max(axis=1))
    return c, r


def point_clearance(tri, own, tree: cKDTree, pts: np.ndarray, cap: float, extra=None) -> np.ndarray:
    """Lower bound (M,) of the distance from each triangle to the cloud points other than its
    own (own: M×3 point ids, -1 for none; extra: M more ids to ignore, e.g. a snap target),
    capped at cap."""
    m = len(tri)
    if m == 0:
        return np.zeros(0)
    n = len(pts)
    k = min(K_POINTS, n)
    c, r = face_spheres(tri)
    ub = float(r.max() + cap) * 1.0001
    d, j = tree.query(c, k=k, distance_upper_bound=ub)
    d = d.reshape(m, k)
    j = j.reshape(m, k)
    found = j < n
    skip = (j[:, :, None] == own[:, None, :]).any(axis=2)
    if extra is not None:
        skip |= j == extra[:, None]
    test = found & ~skip
    out = np.full(m, cap, dtype=np.float64)
    rest = np.where(found[:, -1], d[:, -1], ub) - r
    out = np.minimum(out, rest)
    fi, kk = test.nonzero()
    if len(fi):
        t = tri[fi]
        dist, _ = point_triangle_distance(pts[j[fi, kk]], t[:, 0], t[:, 1], t[:, 2])
        best = np.full(m, np.inf)
        np.minimum.at(best, fi, dist)
        out = np.minimum(out, best)
    return np.maximum(out, 0.0)


def _unit(v):
    n = np.sqrt(np.einsum("...j,...j->...", v, v))
    return v / np.maximum(n, 1e-300)[..., None], n


def separation_lower_bound(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Lower bound (M,) of the distance between triangles A[m] and B[m] (M×3×3 each): the
    largest gap between their projections on 9 axes (0 where no axis separates them)."""
    ea = np.roll(A, -1, axis=1) - A
    eb = np.roll(B, -1, axis=1) - B
    na, _ = _unit(np.cross(ea[:, 0], -ea[:, 2]))
    nb, _ = _unit(np.cross(eb[:, 0], -eb[:, 2]))
    cc, _ = _unit(B.mean(axis=1) - A.mean(axis=1))
    ia, _ = _unit(np.cross(ea, na[:, None, :]))  # in-plane edge normals, M×3×3
    ib, _ = _unit(np.cross(eb, nb[:, None, :]))
    axes = np.concatenate([na[:, None], nb[:, None], cc[:, None], ia, ib], axis=1)  # M×9×3
    pa = np.einsum("mvj,maj->mav", A, axes)  # M×9×3
    pb = np.einsum("mvj,maj->mav", B, axes)
    gap = np.maximum(pb.min(axis=2) - pa.max(axis=2), pa.min(axis=2) - pb.max(axis=2))
    return np.maximum(gap.max(axis=1), 0.0)


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance (M,) between segments p1q1 and p2q2 (M×3 each); Ericson §5.1.9, vectorized."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-300, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = np.where(e > 1e-300, (b * s + f) / e, 0.0)
        s = np.where(t < 0, np.where(a > 1e-300, np.clip(-c / a, 0.0, 1.0), 0.0), s)
        s = np.where(t > 1, np.where(a > 1e-300, np.clip((b - c) / a, 0.0, 1.0), 0.0), s)
    t = np.clip(t, 0.0, 1.0)
    diff = (p1 + d1 * s[:, None]) - (p2 + d2 * t[:, None])
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def triangle_distance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Exact distance (M,) between non-intersecting triangles A[m], B[m] (0 if they intersect is
    not detected here: callers only use it as a clearance between faces known to be apart)."""
    m = len(A)
    best = np.full(m, np.inf)
    for i in range(3):  # 3 corners × 2 directions, 3 × 3 edge pairs: fixed small loops
        d, _ = point_triangle_distance(A[:, i], B[:, 0], B[:, 1], B[:, 2])
        best = np.minimum(best, d)
        d, _ = point_triangle_distance(B[:, i], A[:, 0], A[:, 1], A[:, 2])
        best = np.minimum(best, d)
        for j in range(3):
            d = segment_distance(A[:, i], A[:, (i + 1) % 3], B[:, j], B[:, (j + 1) % 3])
            best = np.minimum(best, d)
    return best


def _knn_until(tree, centres, need_radius, k0, n):
    """k-nearest query, doubling k for the rows whose k-th neighbour is still inside
    need_radius (so that everything not returned is provably beyond it)."""
    m = len(centres)
    k = min(k0, n)
    d, g = tree.query(centres, k=k)
    d, g = d.reshape(m, k), g.reshape(m, k)
    rows = [(np.arange(m), d, g)]
    todo = np.flatnonzero(d[:, -1] < need_radius) if k < n else np.zeros(0, dtype=np.int64)
    while len(todo) and k < n:
        k = min(2 * k, n)
        d2, g2 = tree.query(centres[todo], k=k)
        d2, g2 = d2.reshape(len(todo), k), g2.reshape(len(todo), k)
        rows.append((todo, d2, g2))
        todo = todo[(d2[:, -1] < need_radius[todo])] if k < n else np.zeros(0, dtype=np.int64)
    return rows, n


def build_pairs(x, faces, sel, movable, radius):
    """Face pairs (i, j, gap) with i in sel, j any face sharing no vertex with i, at least one of
    them movable, and gap (a lower bound of their distance) below radius. Every pair not
    returned is provably at least radius apart."""
    nf = len(faces)
    m = len(sel)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    if m == 0 or nf < 2:
        return empty
    tri_all = x[faces]
    c_all, r_all = face_spheres(tri_all)
    rmax = float(r_all.max())
    tree = cKDTree(c_all)
    need = r_all[sel] + rmax + radius
    rows, _ = _knn_until(tree, c_all[sel], need, K_FACES + 1, nf)
    # keep, for each row, only its last (largest-k) query
    last = np.full(m, -1)
    for q, (r_idx, _, _) in enumerate(rows):
        last[r_idx] = q
    out_i, out_j, out_d = [], [], []
    for q, (r_idx, d, g) in enumerate(rows):
        keep = last[r_idx] == q
        r_idx, d, g = r_idx[keep], d[keep], g[keep]
        if len(r_idx) == 0:
            continue
        fs = faces[sel[r_idx]]
        share = (faces[g][:, :, :, None] == fs[:, None, None, :]).any(axis=(2, 3))  # includes g == f
        fi, kk = (~share).nonzero()
        if len(fi) == 0:
            continue
        gg = g[fi, kk]
        ff = sel[r_idx[fi]]
        ok = movable[ff] | movable[gg]
        ff, gg, dd = ff[ok], gg[ok], d[fi[ok], kk[ok]]
        gap = dd - r_all[ff] - r_all[gg]
        close = gap < radius
        ff, gg, gap = ff[close], gg[close], gap[close]
        A, B = tri_all[ff], tri_all[gg]
        gap = np.maximum(gap, separation_lower_bound(A, B))
        weak = gap < radius
        if weak.any():
            gap[weak] = np.maximum(gap[weak], triangle_distance(A[weak], B[weak]))
        close = gap < radius
        out_i.append(ff[close])
        out_j.append(gg[close])
        out_d.append(gap[close])
    if not out_i:
        return empty
    return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_d)


def pair_gaps(x, faces, i, j) -> np.ndarray:
    """Lower bounds of the distances of face pairs (i, j), recomputed at positions x."""
    if len(i) == 0:
        return np.zeros(0)
    A, B = x[faces[i]], x[faces[j]]
    gap = separation_lower_bound(A, B)
    c1, r1 = face_spheres(A)
    c2, r2 = face_spheres(B)
    gap = np.maximum(gap, np.linalg.norm(c1 - c2, axis=1) - r1 - r2)
    return np.maximum(gap, triangle_distance(A, B))
