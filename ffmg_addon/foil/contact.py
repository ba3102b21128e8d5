"""The foil against the cloud: no face ever sweeps across a point.

Each face keeps a list of the cloud points within its *reach* (a Verlet list), with a lower
bound of each one's distance, and the largest vertex move it has made since the list was
built (``travel``). Every point left off the list was at least ``reach`` away, so it stays out of
touch while ``travel`` < reach. A step of the face's vertices is then safe

* for every point off the list, while travel + this step's largest vertex move < reach;
* for every listed point still farther than the travel plus the step (its bound says so);
* for the few points the face is pressed against ("contacts"), by continuous collision
  detection: with straight vertex paths, the signed volume h(t) = det(b−a, c−a, p−a) of the
  point against the moving triangle is a cubic in t. The point can only cross the face where
  h(t) = 0, so if the cubic's Bernstein coefficients on [0, 1] are all negative (it lies in
  their convex hull) the point never reaches the face's plane. Where they are not, [0, 1] is
  halved up to three times; on a piece whose bound still reaches zero the point must stay
  farther from the triangle (as it was at the piece's middle) than the triangle moves in half
  the piece, or the step is refused.

A face moving freely (a foil still far from the cloud) costs nothing but its travel. Lists are
rebuilt, at the positions before the step, only for faces whose travel is about to exceed
their reach; a face far from every point gets a reach as large as its clearance.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.closest import point_triangle_distance

# Points looked at per face when its list is built (the K nearest to its centroid).
K_NEAREST = 24
# Subdivisions of [0, 1] tried before a contact's step is refused.
CCD_LEVELS = 3


def _det(u, v, w):
    return np.einsum("ij,ij->i", u, np.cross(v, w))


def _bernstein_max(g0, g1, g2, g3):
    """Upper bound on [0, 1] of the cubic g0 + g1 s + g2 s² + g3 s³ (largest Bernstein coefficient)."""
    b1 = g0 + g1 / 3.0
    b2 = g0 + 2.0 * g1 / 3.0 + g2 / 3.0
    b3 = g0 + g1 + g2 + g3
    return np.maximum(np.maximum(g0, b1), np.maximum(b2, b3))


def crossing_possible(a, b, c, da, db, dc, p, skin: float) -> np.ndarray:
    """Bool per pair: the point p may come within ``skin`` of the triangle (a, b, c) while its
    corners move by (da, db, dc) along straight lines (False is a proof that it does not;
    p starts behind the face, det(b−a, c−a, p−a) < 0)."""
    e1, e2, w = b - a, c - a, p - a
    u1, u2, uw = db - da, dc - da, -da
    h0 = _det(e1, e2, w)
    h1 = _det(u1, e2, w) + _det(e1, u2, w) + _det(e1, e2, uw)
    h2 = _det(u1, u2, w) + _det(u1, e2, uw) + _det(e1, u2, uw)
    h3 = _det(u1, u2, uw)
    n0 = np.sqrt(np.einsum("ij,ij->i", np.cross(e1, e2), np.cross(e1, e2)))
    # h is (signed distance) × |n(t)|; a quarter of the starting |n| keeps a margin of skin
    limit = -0.25 * skin * n0
    risky = _bernstein_max(h0, h1, h2, h3) >= limit
    if not risky.any():
        return risky
    idx = np.flatnonzero(risky)
    motion = np.sqrt(
        np.maximum(
            np.maximum(np.einsum("ij,ij->i", da[idx], da[idx]), np.einsum("ij,ij->i", db[idx], db[idx])),
            np.einsum("ij,ij->i", dc[idx], dc[idx]),
        )
    )
    coef = np.stack([h0[idx], h1[idx], h2[idx], h3[idx]], axis=1)
    lim = limit[idx]
    # pieces [t0, t0 + width] still in doubt: (pair row, t0)
    rows = np.arange(len(idx))
    t0 = np.zeros(len(idx))
    width = 1.0
    for _level in range(CCD_LEVELS):
        width *= 0.5
        rows = np.repeat(rows, 2)
        t0 = np.repeat(t0, 2) + np.tile([0.0, width], len(t0))
        h = coef[rows]
        t = t0
        g0 = h[:, 0] + t * (h[:, 1] + t * (h[:, 2] + t * h[:, 3]))
        g1 = (h[:, 1] + t * (2.0 * h[:, 2] + 3.0 * t * h[:, 3])) * width
        g2 = (h[:, 2] + 3.0 * t * h[:, 3]) * width**2
        g3 = h[:, 3] * width**3
        doubt = _bernstein_max(g0, g1, g2, g3) >= lim[rows]
        rows, t0 = rows[doubt], t0[doubt]
        if len(rows) == 0:
            break
    unsafe = np.zeros(len(idx), dtype=bool)
    if len(rows):
        tm = t0 + 0.5 * width
        k = idx[rows]
        ta = a[k] + tm[:, None] * da[k]
        tb = b[k] + tm[:, None] * db[k]
        tc = c[k] + tm[:, None] * dc[k]
        dist, _ = point_triangle_distance(p[k], ta, tb, tc)
        near = dist <= 0.5 * width * motion[rows] + skin
        np.logical_or.at(unsafe, rows[near], True)
    out = np.zeros(len(a), dtype=bool)
    out[idx] = unsafe
    return out


def _barycentric(q, a, b, c):
    """Barycentric coordinates (N×3) of points q in the planes of triangles (a, b, c)."""
    v0, v1, v2 = b - a, c - a, q - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-300)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    return np.clip(np.column_stack([1.0 - v - w, v, w]), 0.0, 1.0)


class PointLists:
    """Per-face Verlet lists of nearby cloud points (see the module notes)."""

    def __init__(self, points: np.ndarray, tree: cKDTree | None = None, reach: float = 0.05, skin: float = 1e-6):
        self.q = points
        self.tree = cKDTree(points) if tree is None else tree
        self.reach_wanted = reach
        self.skin = skin
        self.n_faces = 0
        self.reach = np.zeros(0)
        self.travel = np.zeros(0)
        self.pair_face = np.zeros(0, dtype=np.int64)
        self.pair_point = np.zeros(0, dtype=np.int64)
        self.pair_dist = np.zeros(0)

    def reset(self, x: np.ndarray, faces: np.ndarray) -> None:
        self.n_faces = len(faces)
        self.reach = np.zeros(len(faces))
        self.travel = np.zeros(len(faces))
        self.pair_face = np.zeros(0, dtype=np.int64)
        self.pair_point = np.zeros(0, dtype=np.int64)
        self.pair_dist = np.zeros(0)
        self.rebuild(x, faces, np.arange(len(faces)))

    def rebuild(self, x: np.ndarray, faces: np.ndarray, sel: np.ndarray) -> None:
        """New lists for the faces sel at positions x."""
        sel = np.asarray(sel, dtype=np.int64)
        if len(sel) == 0:
            return
        drop = np.zeros(self.n_faces, dtype=bool)
        drop[sel] = True
        keep = ~drop[self.pair_face]
        tri = x[faces[sel]]
        centre = tri.mean(axis=1)
        radius = np.sqrt(np.einsum("mkj,mkj->mk", tri - centre[:, None], tri - centre[:, None]).max(axis=1))
        n = len(self.q)
        k = min(K_NEAREST, n)
        bound = radius + self.reach_wanted
        d, j = self.tree.query(centre, k=k, distance_upper_bound=float(bound.max()) * 1.0001)
        d, j = d.reshape(len(sel), k), j.reshape(len(sel), k)
        j = np.where(d <= bound[:, None], j, n)
        found = j < n
        # everything beyond the k-th neighbour is at least d_k - radius from the face
        truncated = found[:, -1]
        reach = np.where(truncated, d[:, -1] - radius, self.reach_wanted)
        rows, cols = np.nonzero(found)
        if len(rows):
            t = tri[rows]
            pts = self.q[j[rows, cols]]
            dist, _ = point_triangle_distance(pts, t[:, 0], t[:, 1], t[:, 2])
            listed = dist < reach[rows]
            rows, cols, dist = rows[listed], cols[listed], dist[listed]
        else:
            dist = np.zeros(0)
        # a face with nothing near gets its clearance as reach (it may travel that far unchecked)
        none = ~found[:, 0]
        if none.any():
            dn, _ = self.tree.query(centre[none], k=1)
            reach[none] = np.maximum(self.reach_wanted, dn - radius[none])
        self.reach[sel] = np.maximum(reach, 0.0)
        self.travel[sel] = 0.0
        self.pair_face = np.concatenate([self.pair_face[keep], sel[rows]])
        self.pair_point = np.concatenate([self.pair_point[keep], j[rows, cols]])
        self.pair_dist = np.concatenate([self.pair_dist[keep], dist])

    def expired(self, move: np.ndarray) -> np.ndarray:
        """Faces whose lists would not cover a step of largest vertex move ``move`` (per face)."""
        return np.flatnonzero(self.travel + move >= self.reach - self.skin)

    def unsafe_faces(self, x: np.ndarray, faces: np.ndarray, d: np.ndarray, move: np.ndarray) -> np.ndarray:
        """Bool per face: the step d (V×3) may bring it within skin of a point it lists, or its
        lists do not cover the step (call ``rebuild`` on ``expired`` first)."""
        bad = self.travel + move >= self.reach - self.skin
        pf = self.pair_face
        close = self.pair_dist - self.travel[pf] - move[pf] < 2.0 * self.skin
        close &= move[pf] > 0
        if close.any():
            k = np.flatnonzero(close)
            f = faces[pf[k]]
            hit = crossing_possible(
                x[f[:, 0]],
                x[f[:, 1]],
                x[f[:, 2]],
                d[f[:, 0]],
                d[f[:, 1]],
                d[f[:, 2]],
                self.q[self.pair_point[k]],
                self.skin,
            )
            bad[pf[k[hit]]] = True
        return bad

    def hold_back(
        self, x: np.ndarray, faces: np.ndarray, d: np.ndarray, move: np.ndarray, normal: np.ndarray
    ) -> np.ndarray:
        """The step d with the inward part of each vertex's move (along its unit normal) cut
        where a face it belongs to would come too close to a point it is pressed against: per
        (face, point) contact, the face's approach at the point (its corners' inward moves
        weighted by the point's barycentric coordinates) is held to the gap less a margin.
        Sliding along the cloud is kept. The result is a proposal: ``unsafe_faces`` still
        checks it (a contact is found where the continuous test cannot clear the step)."""
        pf = self.pair_face
        close = (self.pair_dist - self.travel[pf] - move[pf] < 2.0 * self.skin) & (move[pf] > 0)
        if not close.any():
            return d
        k = np.flatnonzero(close)
        f = faces[pf[k]]
        a, b, c = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
        p = self.q[self.pair_point[k]]
        hit = crossing_possible(a, b, c, d[f[:, 0]], d[f[:, 1]], d[f[:, 2]], p, self.skin)
        if not hit.any():
            return d
        f, a, b, c, p = f[hit], a[hit], b[hit], c[hit], p[hit]
        n = np.cross(b - a, c - a)
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
        gap = -np.einsum("ij,ij->i", n, p - a)
        _, q = point_triangle_distance(p, a, b, c)
        bary = _barycentric(q, a, b, c)
        inward = np.stack(
            [np.maximum(-np.einsum("ij,ij->i", d[f[:, j]], normal[f[:, j]]), 0.0) for j in range(3)], axis=1
        )
        approach = np.einsum("ij,ij->i", bary, inward)
        allowed = np.maximum(gap - 4.0 * self.skin, 0.0)
        cut = np.where(approach > allowed, 1.0 - allowed / np.maximum(approach, 1e-300), 0.0)
        share = np.zeros(len(d))
        np.maximum.at(share, f.ravel(), np.repeat(cut, 3))
        dn = np.einsum("ij,ij->i", d, normal)
        return d - (share * np.minimum(dn, 0.0))[:, None] * normal

    def advance(self, move: np.ndarray) -> None:
        """Account a step taken (largest vertex move per face)."""
        self.travel += move

    def clearance(self) -> np.ndarray:
        """Lower bound of each face's distance to any cloud point, now."""
        best = self.reach - self.travel
        if len(self.pair_face):
            listed = np.full(self.n_faces, np.inf)
            np.minimum.at(listed, self.pair_face, self.pair_dist)
            best = np.minimum(best, listed - self.travel)
        return np.maximum(best, 0.0)

    def remap(self, parent: np.ndarray, x: np.ndarray, faces: np.ndarray, fresh: np.ndarray) -> None:
        """After a change of faces: face i of the new mesh lies inside old face parent[i] (or is
        new, parent -1, listed in ``fresh`` too). A piece of a face is at least as far from every
        point as the face, so it keeps the face's list; fresh faces get new lists."""
        parent = np.asarray(parent, dtype=np.int64)
        nf = len(parent)
        keep_parent = parent >= 0
        # pairs: for each old pair, one copy per child
        order = np.argsort(parent[keep_parent], kind="stable")
        children = np.flatnonzero(keep_parent)[order]
        child_parent = parent[children]
        starts = np.searchsorted(child_parent, np.arange(self.n_faces))
        ends = np.searchsorted(child_parent, np.arange(self.n_faces), side="right")
        cnt = (ends - starts)[self.pair_face]
        rep = np.repeat(np.arange(len(self.pair_face)), cnt)
        offs = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        new_face = children[np.repeat(starts[self.pair_face], cnt) + offs]
        self.pair_face = new_face
        self.pair_point = self.pair_point[rep]
        self.pair_dist = self.pair_dist[rep]
        reach = np.zeros(nf)
        travel = np.zeros(nf)
        reach[keep_parent] = self.reach[parent[keep_parent]]
        travel[keep_parent] = self.travel[parent[keep_parent]]
        self.reach, self.travel, self.n_faces = reach, travel, nf
        fresh = np.union1d(np.asarray(fresh, dtype=np.int64), np.flatnonzero(~keep_parent))
        self.rebuild(x, faces, fresh)


__all__ = ["PointLists", "crossing_possible"]
