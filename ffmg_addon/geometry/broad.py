"""A broad phase for face pairs that stays small on meshes of long thin faces: an adaptive octree.

Bounding spheres or boxes of a sliver are huge next to the sliver (a face 0.2 long and 0.001
wide, lying diagonally, has a 0.14 × 0.14 box), so sphere or box broad phases list every face
near a star-shaped foil's radiating slivers as a candidate: a 20k-vertex foil gave 50–240
million sphere candidates. Here each face is filed in the cells of an octree that it really
meets (an exact, conservative triangle–box test: Akenine-Möller 2001's separating axes), so
a sliver occupies the cells along it, not those of its box. A cell is split while it holds
more than ``leaf_size`` faces, unless splitting does not pay: where the cell's faces are
larger than it and its children would list as many pairs (Σ c² ≥ ``split_gain`` × m²) and
half again as many entries, as faces piled on each other (duplicates, coplanar overlaps) or
bundles of parallel slivers do, the cell stays a leaf. Two closed faces that meet share a
point, and that point lies in a leaf holding both, so the pairs of faces sharing a leaf are
a superset of the intersecting pairs. A pair sharing several leaves is listed once per leaf
(callers deduplicate).

Everything runs on arrays, level by level (no Python loop over faces or cells). Memory is
bounded: a work set whose next level would exceed ``entry_budget`` (face, cell) entries is
split into independent subtrees, and the pairs are generated in chunks of ``pair_budget``.

Cells are tested enlarged by ``slack_rel`` × the root's size on every side, and pairs are
kept when their boxes overlap within ``slack_rel`` × their size, so pairs a tolerant narrow
phase may call touching (its tolerances are ≤ 1e-8 of the pair's size) are never lost.
"""

from __future__ import annotations

import numpy as np

SLACK_REL = 1e-6


def _min3(a, b, c):
    return np.minimum(np.minimum(a, b), c)


def _max3(a, b, c):
    return np.maximum(np.maximum(a, b), c)


def corner_bounds(corners):
    """Per-face box (lo, hi), F×3 each, of corners F×3×3 (faster than ``min(axis=1)``)."""
    c0, c1, c2 = corners[:, 0], corners[:, 1], corners[:, 2]
    return _min3(c0, c1, c2), _max3(c0, c1, c2)


def triangles_meet_boxes(coords, tri, centres, half, chunk: int = 1 << 14):
    """Bool (N,): may the closed triangle ``tri[n]`` meet the closed cube of centre ``centres[n]``
    and half-size ``half`` (a scalar)? ``coords`` holds 9 contiguous arrays, coordinate a of
    corner k at index 3k + a. The box axes are assumed checked already (the triangle's box
    meets the cube); this adds the triangle's plane and the nine edge × axis directions, with
    comparisons that are inclusive, so the test is conservative (``half`` carries the slack)."""
    if len(tri) > chunk:  # in pieces that stay in cache
        return np.concatenate(
            [
                triangles_meet_boxes(coords, tri[s : s + chunk], centres[s : s + chunk], half)
                for s in range(0, len(tri), chunk)
            ]
        )
    cx, cy, cz = (np.ascontiguousarray(centres[:, a]) for a in range(3))
    x = [coords[3 * k][tri] - cx for k in range(3)]
    y = [coords[3 * k + 1][tri] - cy for k in range(3)]
    z = [coords[3 * k + 2][tri] - cz for k in range(3)]
    ux, uy, uz = x[1] - x[0], y[1] - y[0], z[1] - z[0]
    wx, wy, wz = x[2] - x[0], y[2] - y[0], z[2] - z[0]
    nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    ok = np.abs(nx * x[0] + ny * y[0] + nz * z[0]) <= half * (np.abs(nx) + np.abs(ny) + np.abs(nz))
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3  # edge i → j; corner k projects apart from them
        fx, fy, fz = x[j] - x[i], y[j] - y[i], z[j] - z[i]
        ax, ay, az = np.abs(fx), np.abs(fy), np.abs(fz)
        for p0, p1, r in (
            (fy * z[i] - fz * y[i], fy * z[k] - fz * y[k], half * (ay + az)),  # e_x × f
            (fz * x[i] - fx * z[i], fz * x[k] - fx * z[k], half * (ax + az)),  # e_y × f
            (fx * y[i] - fy * x[i], fx * y[k] - fy * x[k], half * (ax + ay)),  # e_z × f
        ):
            ok &= (np.minimum(p0, p1) <= r) & (np.maximum(p0, p1) >= -r)
    return ok


def _groups(code):
    """Starts of the runs of equal values in a sorted array, and their lengths."""
    starts = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
    return starts, np.diff(np.r_[starts, len(code)])


def octree_leaves(
    corners,
    leaf_size: int = 32,
    max_depth: int = 20,
    split_gain: float = 1.0,
    entry_budget: int = 1 << 22,
    slack_rel: float = SLACK_REL,
):
    """Yield batches ``(faces, starts)`` of octree leaves: ``faces`` (E,) lists each leaf's faces
    (indices into ``corners``, F×3×3) leaf after leaf, ``starts`` where each leaf begins. Every
    face is in every leaf it may meet (see the module's notes); every point of the root cube
    (the faces' bounding cube) is in some leaf."""
    corners = np.asarray(corners, dtype=float)
    F = len(corners)
    if F == 0:
        return
    lo, hi = corner_bounds(corners)
    vmin, vmax = lo.min(axis=0), hi.max(axis=0)
    size = float((vmax - vmin).max())
    if not np.isfinite(size):
        raise ValueError("non-finite vertex coordinates")
    size = size if size > 0 else 1.0
    geo = _Geometry(corners, lo, hi, vmin, slack_rel * size, split_gain)
    # Work sets: (depth, faces, cell codes, cell coordinates x, y, z), entries sorted by code.
    zero = np.zeros(F, np.int64)
    stack = [(0, np.arange(F, dtype=np.int64), zero, (zero, zero, zero))]
    while stack:
        d, tri, code, xyz = stack.pop()
        while len(tri):
            starts, m = _groups(code)
            if d >= max_depth:
                yield tri, starts
                break
            small = m <= leaf_size
            if small.any():
                own = np.repeat(small, m)
                lm = m[small]
                yield tri[own], np.cumsum(lm) - lm
                rest = ~own
                tri, code, xyz, m = tri[rest], code[rest], tuple(c[rest] for c in xyz), m[~small]
            if len(tri) == 0:
                break
            if 8 * len(tri) > entry_budget and len(m) > 1:
                # Independent subtrees: cut at cell boundaries into parts of about
                # entry_budget / 8 entries (a single larger cell stays whole).
                ends = np.cumsum(m)
                cut = np.searchsorted(ends, np.arange(1, 8 * len(tri) // entry_budget + 1) * (entry_budget // 8))
                bounds = np.unique(np.concatenate([[0], ends[np.minimum(cut, len(m) - 1)], [len(tri)]]))
                if len(bounds) > 2:
                    for s, e in zip(bounds[:-1], bounds[1:]):
                        stack.append((d, tri[s:e], code[s:e], tuple(c[s:e] for c in xyz)))
                    break
            tri_c, code_c, xyz_c, whole, whole_starts = geo.split(tri, code, xyz, m, size / 2 ** (d + 1))
            if len(whole):
                yield tri[whole], whole_starts
            tri, code, xyz = tri_c, code_c, xyz_c
            d += 1


class _Geometry:
    """What ``octree_leaves`` needs of the faces, as contiguous per-coordinate arrays."""

    def __init__(self, corners, lo, hi, root, slack, split_gain):
        self.coords = [np.ascontiguousarray(corners[:, k, a]) for k in range(3) for a in range(3)]
        self.lo = [np.ascontiguousarray(lo[:, a]) for a in range(3)]
        self.hi = [np.ascontiguousarray(hi[:, a]) for a in range(3)]
        self.fsize = (hi - lo).max(axis=1)
        self.root = [float(r) for r in root]
        self.slack = slack
        self.split_gain = split_gain

    def split(self, tri, code, xyz, m, h):
        """One level down: each (face, cell) entry (sorted by cell, m per cell) goes to the
        children of size h that the face may meet. Returns the children's entries, sorted by
        cell, and the entries (indices into ``tri``) and leaf starts of the cells where
        splitting does not pay (see below), which stay whole as leaves."""
        slack = self.slack
        low, two = [], []
        for a in range(3):
            mid = self.root[a] + (2 * xyz[a] + 1) * h  # the cells' centres
            lw = self.lo[a][tri] <= mid + slack
            hg = self.hi[a][tri] >= mid - slack
            low.append(lw)
            two.append(lw & hg)
        nch = np.left_shift(1, two[0].astype(np.int64) + two[1] + two[2])
        ent = np.repeat(np.arange(len(tri)), nch)
        rank = np.arange(len(ent)) - np.repeat(np.cumsum(nch) - nch, nch)
        cxyz, ccode = [], code[ent] * 8
        for a in range(3):
            t = two[a][ent]
            bit = np.where(t, rank & 1, ~low[a][ent])
            rank = np.where(t, rank >> 1, rank)
            cxyz.append(2 * xyz[a][ent] + bit)
            ccode += bit << (2 - a)
        many = np.flatnonzero(nch[ent] > 1)
        if len(many):
            centres = np.stack([self.root[a] + (cxyz[a][many] + 0.5) * h for a in range(3)], axis=1)
            keep = np.ones(len(ent), bool)
            keep[many] = triangles_meet_boxes(self.coords, tri[ent[many]], centres, 0.5 * h + slack)
            ent, ccode, cxyz = ent[keep], ccode[keep], [c[keep] for c in cxyz]
        order = np.argsort(ccode, kind="stable")
        ent, ccode, cxyz = ent[order], ccode[order], [c[order] for c in cxyz]
        # Splitting does not pay where the cell's faces are larger than it and its children
        # would list as many pairs (Σ c²) and many more entries (Σ c ≥ 1.5 m): faces piled on
        # each other (duplicates, coplanar overlaps) would otherwise multiply at every level.
        gid = np.repeat(np.arange(len(m)), m)
        cs, cm = _groups(ccode)
        g = gid[ent[cs]]
        cmf, mf = cm.astype(float), m.astype(float)
        pairs_after = np.bincount(g, weights=cmf**2, minlength=len(m))
        entries_after = np.bincount(g, weights=cmf, minlength=len(m))
        big = np.bincount(gid, weights=self.fsize[tri], minlength=len(m)) >= 2 * h * mf
        bad = big & (pairs_after >= self.split_gain * mf**2) & (entries_after >= 1.5 * mf)
        whole, whole_starts = np.zeros(0, np.int64), np.zeros(0, np.int64)
        if bad.any():
            own = bad[gid]
            bm = m[bad]
            whole, whole_starts = np.flatnonzero(own), np.cumsum(bm) - bm
            k = ~own[ent]
            ent, ccode, cxyz = ent[k], ccode[k], [c[k] for c in cxyz]
        return tri[ent], ccode, tuple(cxyz), whole, whole_starts


def leaf_pairs(faces, starts, pair_budget: int = 1 << 21):
    """Yield chunks (i, j) of all pairs of entries sharing a leaf (``octree_leaves`` batch),
    at most about ``pair_budget`` pairs each (a leaf's pairs may span chunks)."""
    n = len(faces)
    if n == 0:
        return
    m = np.diff(np.r_[starts, n])
    rank = np.arange(n) - np.repeat(starts, m)
    c = np.repeat(m, m) - 1 - rank  # partners after each entry in its leaf
    ends = np.cumsum(c)
    total = int(ends[-1])
    cut = np.searchsorted(ends, np.arange(1, total // pair_budget + 1) * pair_budget, side="right")
    bounds = np.unique(np.concatenate([[0], cut, [n]]))
    for s, e in zip(bounds[:-1], bounds[1:]):
        cc = c[s:e]
        tot = int(cc.sum())
        if tot == 0:
            continue
        pos = np.repeat(np.arange(s, e), cc)
        k = np.arange(tot) - np.repeat(np.cumsum(cc) - cc, cc) + 1
        yield faces[pos], faces[pos + k]
