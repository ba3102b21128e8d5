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
from ..geometry.intersect import triangle_pairs_intersect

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


def face_axes(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle (M×3×3): its 4 separating axes (unit normal, 3 in-plane edge normals),
    M×4×3, and its own projection interval on each, lo and hi (M×4)."""
    e = np.roll(tri, -1, axis=1) - tri
    n, _ = _unit(np.cross(e[:, 0], -e[:, 2]))
    ie, _ = _unit(np.cross(e, n[:, None, :]))
    axes = np.concatenate([n[:, None], ie], axis=1)
    pr = np.einsum("mvj,maj->mav", tri, axes)
    return axes, pr.min(axis=2), pr.max(axis=2)


def _min3(a):
    return np.minimum(np.minimum(a[..., 0], a[..., 1]), a[..., 2])


def _max3(a):
    return np.maximum(np.maximum(a[..., 0], a[..., 1]), a[..., 2])


def _proj(T, ax):
    """Projections (M×K×3) of the 3 corners of T (M×3×3) on K axes (M×K×3)."""
    return (
        T[:, None, :, 0] * ax[:, :, None, 0]
        + T[:, None, :, 1] * ax[:, :, None, 1]
        + T[:, None, :, 2] * ax[:, :, None, 2]
    )


def separation_lower_bound(A, B, ax_a=None, ax_b=None) -> np.ndarray:
    """Lower bound (M,) of the distance between triangles A[m] and B[m] (M×3×3 each): the
    largest gap between their projections on 9 axes (both normals, both triangles' in-plane
    edge normals, the centroid direction); 0 where no axis separates them. ax_a / ax_b:
    precomputed face_axes of A / B."""
    axa, loa, hia = face_axes(A) if ax_a is None else ax_a
    axb, lob, hib = face_axes(B) if ax_b is None else ax_b
    pb = _proj(B, axa)
    g = np.maximum(_min3(pb) - hia, loa - _max3(pb))  # M×4
    pa = _proj(A, axb)
    h = np.maximum(_min3(pa) - hib, lob - _max3(pa))
    gap = np.maximum(np.maximum(g[:, 0], g[:, 1]), np.maximum(g[:, 2], g[:, 3]))
    gap = np.maximum(gap, np.maximum(np.maximum(h[:, 0], h[:, 1]), np.maximum(h[:, 2], h[:, 3])))
    cc, _ = _unit(B.mean(axis=1) - A.mean(axis=1))
    qa = _proj(A, cc[:, None])[:, 0]
    qb = _proj(B, cc[:, None])[:, 0]
    gap = np.maximum(gap, _min3(qb) - _max3(qa))
    return np.maximum(gap, 0.0)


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
    """Exact distance (M,) between triangles A[m] and B[m]: 0 if they intersect, else the
    smallest corner–triangle or edge–edge distance."""
    m = len(A)
    best = np.full(m, np.inf)
    if m == 0:
        return best
    for i in range(3):  # 3 corners × 2 directions, 3 × 3 edge pairs: fixed small loops
        d, _ = point_triangle_distance(A[:, i], B[:, 0], B[:, 1], B[:, 2])
        best = np.minimum(best, d)
        d, _ = point_triangle_distance(B[:, i], A[:, 0], A[:, 1], A[:, 2])
        best = np.minimum(best, d)
        for j in range(3):
            d = segment_distance(A[:, i], A[:, (i + 1) % 3], B[:, j], B[:, (j + 1) % 3])
            best = np.minimum(best, d)
    best[triangle_pairs_intersect(A, B)] = 0.0
    return best


def _size_buckets(r: np.ndarray, n_max: int = 6) -> np.ndarray:
    """Bucket id per face radius, buckets spanning a factor 2 each (the last one open)."""
    lo = max(float(r.min()), 1e-12)
    return np.minimum(np.floor(np.log2(np.maximum(r, lo) / lo)).astype(np.int64), n_max - 1)


def build_pairs(x, faces, sel, movable, radius):
    """Face pairs (i, j, gap) with i in sel, j any face sharing no vertex with i, at least one of
    them movable, and gap (a lower bound of their distance) below radius. Every pair not
    returned is provably at least radius apart.

    Broad phase: faces bucketed by circumradius (factor 2 per bucket); between a bucket of sel
    and a bucket of all faces, centroid pairs within r_a + r_b + radius (cKDTree
    sparse_distance_matrix), then the bounding-sphere gap, a separating-axis gap, and the exact
    distance for pairs still closer than radius.
    """
    nf = len(faces)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    if len(sel) == 0 or nf < 2:
        return empty
    tri_all = x[faces]
    c_all, r_all = face_spheres(tri_all)
    in_sel = np.zeros(nf, dtype=bool)
    in_sel[sel] = True
    bid = _size_buckets(r_all)
    groups = [np.flatnonzero(bid == b) for b in range(bid.max() + 1)]
    trees = [(gb, cKDTree(c_all[gb]), float(r_all[gb].max())) for gb in groups if len(gb)]
    sb = bid[sel]
    cand_f, cand_g, cand_gap = [], [], []
    for a in np.unique(sb):
        sa = sel[sb == a]
        ta = cKDTree(c_all[sa])
        ra = float(r_all[sa].max())
        for gb, tb, rb in trees:
            m = ta.sparse_distance_matrix(tb, ra + rb + radius, output_type="ndarray")
            if len(m) == 0:
                continue
            ff, gg = sa[m["i"]], gb[m["j"]]
            gap = m["v"] - r_all[ff] - r_all[gg]
            # each pair once: when both faces are in sel, keep the (low, high) orientation
            ok = (gap < radius) & (~in_sel[gg] | (ff < gg))
            ff, gg, gap = ff[ok], gg[ok], gap[ok]
            ok = movable[ff] | movable[gg]
            cand_f.append(ff[ok])
            cand_g.append(gg[ok])
            cand_gap.append(gap[ok])
    if not cand_f:
        return empty
    ff, gg, gap = np.concatenate(cand_f), np.concatenate(cand_g), np.concatenate(cand_gap)
    fa, fb = faces[ff], faces[gg]
    share = np.zeros(len(ff), dtype=bool)  # includes ff == gg
    for u in range(3):
        for w in range(3):
            share |= fa[:, u] == fb[:, w]
    ff, gg, gap = ff[~share], gg[~share], gap[~share]
    if len(ff) == 0:
        return empty
    used = np.unique(np.concatenate([ff, gg]))
    axes = np.zeros((nf, 4, 3))
    lo = np.zeros((nf, 4))
    hi = np.zeros((nf, 4))
    axes[used], lo[used], hi[used] = face_axes(tri_all[used])
    gap = np.maximum(
        gap, separation_lower_bound(tri_all[ff], tri_all[gg], (axes[ff], lo[ff], hi[ff]), (axes[gg], lo[gg], hi[gg]))
    )
    close = gap < radius
    return ff[close], gg[close], gap[close]


def pair_gaps(x, faces, i, j) -> np.ndarray:
    """Lower bounds of the distances of face pairs (i, j), recomputed at positions x."""
    if len(i) == 0:
        return np.zeros(0)
    A, B = x[faces[i]], x[faces[j]]
    gap = separation_lower_bound(A, B)
    c1, r1 = face_spheres(A)
    c2, r2 = face_spheres(B)
    gap = np.maximum(gap, np.linalg.norm(c1 - c2, axis=1) - r1 - r2)
    weak = gap <= 0
    if weak.any():
        gap[weak] = triangle_distance(A[weak], B[weak])
    return gap
