"""A balanced binary tree over a mesh's faces, and closest-point queries that descend it.

Faces are sorted so that every node covers a contiguous range: level l has 2**l nodes and
node j covers the sorted faces ``bounds[l][j]:bounds[l][j+1]`` (a median split along the
longest extent of the node's centroids). No pointers: children of node j are 2j and 2j + 1.
Queries process all points together, level by level, as (point, node) pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .closest import point_triangle_distance
from .mesh import _faces


def balanced_face_order(centroids: np.ndarray, leaf_size: int = 8):
    """``(perm, bounds, depth)``: the face order (sorted → original index), the node bounds of
    each level, and the depth (leaves hold at most ``leaf_size`` faces)."""
    F = len(centroids)
    depth = max(0, int(np.ceil(np.log2(max(F, 1) / leaf_size))))
    bounds = [(F * np.arange(2**lv + 1)) >> lv for lv in range(depth + 1)]
    perm = np.arange(F)
    for lv in range(depth):
        b = bounds[lv]
        starts = b[:-1]
        c = centroids[perm]
        lo = np.minimum.reduceat(c, starts, axis=0)
        hi = np.maximum.reduceat(c, starts, axis=0)
        axis = np.argmax(hi - lo, axis=1)
        node = np.repeat(np.arange(len(starts)), np.diff(b))
        key = c[np.arange(F), axis[node]]
        perm = perm[np.lexsort((key, node))]
    return perm, bounds, depth


def _group_min(qi, d, n):
    """Per point (qi sorted or not): min of d and the index of the pair attaining it (−1 if none)."""
    best = np.full(n, np.inf)
    arg = np.full(n, -1, np.int64)
    if len(d) == 0:
        return best, arg
    order = np.lexsort((d, qi))
    first = np.ones(len(order), bool)
    first[1:] = qi[order][1:] != qi[order][:-1]
    sel = order[first]
    best[qi[sel]] = d[sel]
    arg[qi[sel]] = sel
    return best, arg


@dataclass
class FaceTree:
    """Faces in tree order with per-level axis-aligned bounding boxes."""

    tri: np.ndarray  # F×3×3 corners in tree order, shifted by −offset
    perm: np.ndarray  # tree order → original face index
    bounds: list
    lo: list
    hi: list
    offset: np.ndarray
    depth: int
    _kd: cKDTree | None = field(default=None, repr=False)
    _tlo: np.ndarray | None = field(default=None, repr=False)
    _thi: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def build(cls, vertices, faces, leaf_size: int = 8) -> FaceTree:
        v = np.asarray(vertices, dtype=float)
        f = _faces(faces)
        offset = v.mean(axis=0) if len(v) else np.zeros(3)
        tri = (v - offset)[f]
        perm, bounds, depth = balanced_face_order(tri.mean(axis=1), leaf_size)
        tri = tri[perm]
        tlo, thi = tri.min(axis=1), tri.max(axis=1)
        lo, hi = [], []
        for lv in range(depth + 1):
            starts = bounds[lv][:-1]
            lo.append(np.minimum.reduceat(tlo, starts, axis=0) if len(tri) else np.zeros((1, 3)))
            hi.append(np.maximum.reduceat(thi, starts, axis=0) if len(tri) else np.zeros((1, 3)))
        return cls(tri=tri, perm=perm, bounds=bounds, lo=lo, hi=hi, offset=offset, depth=depth)

    def closest(self, points, max_distance: float = np.inf, chunk: int = 4096, budget: int = 1 << 19):
        """Distance (P,), face index (P,, original numbering) and closest point (P×3) on the mesh.

        Points farther than ``max_distance`` get inf, −1 and NaN (a bound makes far points cheap).

        Branch and bound by levels: the exact distance to the face of the nearest centroid
        bounds each point's answer from above; a (point, node) pair survives while the distance
        to the node's box stays within that bound; in the leaves, faces whose own boxes pass
        the same test get the exact point–triangle distance.
        """
        q_all = np.asarray(points, dtype=float).reshape(-1, 3) - self.offset
        P = len(q_all)
        dist = np.full(P, np.inf)
        face = np.full(P, -1, np.int64)
        cp = np.full((P, 3), np.nan)
        if len(self.tri) == 0 or P == 0:
            return dist, face, cp
        tri = self.tri
        if self._kd is None:
            self._kd = cKDTree(tri.mean(axis=1))
            self._tlo, self._thi = tri.min(axis=1), tri.max(axis=1)
        b = self.bounds[self.depth]
        L = int(np.diff(b).max())
        for cs in range(0, P, chunk):
            q = q_all[cs : cs + chunk]
            n = len(q)
            _, near = self._kd.query(q)
            ub, _ = point_triangle_distance(q, tri[near, 0], tri[near, 1], tri[near, 2])
            ub = np.minimum(ub * (1 + 1e-12) + 1e-300, max_distance)
            qi = np.arange(n)
            node = np.zeros(n, np.int64)
            for lv in range(self.depth + 1):
                gap = np.maximum(np.maximum(self.lo[lv][node] - q[qi], q[qi] - self.hi[lv][node]), 0.0)
                keep = np.einsum("ni,ni->n", gap, gap) <= ub[qi] ** 2
                qi, node = qi[keep], node[keep]
                if lv < self.depth:
                    qi = np.repeat(qi, 2)
                    node = 2 * np.repeat(node, 2) + (np.arange(2 * len(node)) & 1)
            # Leaves: the faces whose boxes come within the bound, then exact distances.
            pf_q, pf_f = [], []
            step = max(1, budget // L)
            for s in range(0, len(qi), step):
                pq, pl = qi[s : s + step], node[s : s + step]
                idx = b[pl][:, None] + np.arange(L)[None, :]
                valid = idx < b[pl + 1][:, None]
                idx = np.where(valid, idx, b[pl][:, None])
                pqq = np.broadcast_to(pq[:, None], idx.shape)
                gap = np.maximum(np.maximum(self._tlo[idx] - q[pqq], q[pqq] - self._thi[idx]), 0.0)
                valid &= np.einsum("nli,nli->nl", gap, gap) <= ub[pqq] ** 2
                pf_q.append(pqq[valid])
                pf_f.append(idx[valid])
            pq = np.concatenate(pf_q)
            pfc = np.concatenate(pf_f)
            d = np.empty(len(pq))
            c = np.empty((len(pq), 3))
            for s in range(0, len(pq), budget):
                e = s + budget
                t = tri[pfc[s:e]]
                d[s:e], c[s:e] = point_triangle_distance(q[pq[s:e]], t[:, 0], t[:, 1], t[:, 2])
            best, arg = _group_min(pq, d, n)
            ok = (arg >= 0) & (best <= max_distance)
            dist[cs : cs + chunk][ok] = best[ok]
            face[cs : cs + chunk][ok] = self.perm[pfc[arg[ok]]]
            cp[cs : cs + chunk][ok] = c[arg[ok]] + self.offset
        return dist, face, cp
