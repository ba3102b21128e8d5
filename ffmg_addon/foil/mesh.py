"""Step 1 and Step 2 of FFMG: input checks, normalisation, the convex hull and its refinement.

Everything here is vectorized numpy; nothing loops over vertices or faces in Python.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull


class FoilError(ValueError):
    """A cloud or a parameter set the foil cannot wrap; the message says why, in a user's words."""


# Points closer than this (normalised units) are treated as one point.
MERGE_TOL = 1e-9
# A cloud thinner than this fraction of its extent is wrapped as a flat cloud (inflated slab).
FLAT_RATIO = 1e-3


def check_points(points) -> np.ndarray:
    """The cloud as a float (N, 3) array, or FoilError before any heavy work."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FoilError(f"The point cloud must be an array of 3D points ({exc})") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise FoilError(f"The point cloud must be an (N, 3) array of points, got shape {p.shape}")
    if len(p) < 4:
        raise FoilError(f"The foil needs at least 4 points to wrap, got {len(p)}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        raise FoilError(f"The point cloud has {int(bad.sum())} point(s) with NaN or infinite coordinates")
    ext = p.max(axis=0) - p.min(axis=0)
    if ext.max() <= 0.0:
        raise FoilError("All points of the cloud are at the same position: there is nothing to wrap")
    return p


def normalisation(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half_extent) such that (p - centre) / half_extent maps each axis to [-1, 1].

    An axis along which the cloud has (almost) no extent is scaled like the largest axis, so it
    stays flat instead of being blown up by a division by ~0.
    """
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    big = half.max()
    half = np.where(half <= 1e-9 * big, big, half)
    return centre, half


def unique_points(q: np.ndarray) -> np.ndarray:
    """Normalised points with (near-)duplicates merged (first occurrence kept)."""
    keys = np.round(q / MERGE_TOL).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return q[np.sort(first)]


def flatness(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values (relative to the largest) and principal axes of the centred cloud."""
    c = q - q.mean(axis=0)
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    return s / s[0], vt


def oriented_hull(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of q: (hull vertex indices into q, faces over those indices, outward)."""
    hull = ConvexHull(q)
    simp = hull.simplices
    a, b, c = q[simp[:, 0]], q[simp[:, 1]], q[simp[:, 2]]
    n = np.cross(b - a, c - a)
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0
    simp = simp.copy()
    simp[flip] = simp[flip][:, [0, 2, 1]]
    verts = np.unique(simp)
    remap = np.full(len(q), -1, dtype=np.int64)
    remap[verts] = np.arange(len(verts))
    return verts, remap[simp]


def initial_hull(q: np.ndarray, inflate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Step 1: the hull of the (normalised, unique) cloud.

    Returns (vertices, faces, point_id, flat): point_id[i] is the cloud point vertex i sits on
    (-1 if none). A flat or nearly flat cloud is wrapped by the hull of the cloud shifted by
    ±inflate along its thin axis: a thin closed slab with every point strictly inside.
    """
    rel, axes = flatness(q)
    if rel[1] < 1e-9:
        raise FoilError("The points are all on one line: a closed foil cannot wrap a line of points")
    if rel[2] < FLAT_RATIO:
        c = q.mean(axis=0)
        if rel[1] < FLAT_RATIO:
            # nearly a line: a box in the principal frame, thin axes widened to ±inflate
            t = (q - c) @ axes.T
            lo, hi = t.min(axis=0), t.max(axis=0)
            lo[1:] = np.minimum(lo[1:], -inflate)
            hi[1:] = np.maximum(hi[1:], inflate)
            corners = np.array([[a, b, e] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for e in (lo[2], hi[2])])
            both = c + corners @ axes
        else:
            # flat: the 2D hull of the projection, shifted to ±inflate along the thin axis
            n = axes[2]
            uv = (q - c) @ axes[:2].T
            ring = q[ConvexHull(uv).vertices]
            off = max(inflate, float(np.ptp(q @ n)))
            base = ring - np.outer(ring @ n - c @ n, n)
            both = np.concatenate([base + off * n, base - off * n])
        verts, faces = oriented_hull(both)
        return both[verts], faces, np.full(len(verts), -1, dtype=np.int64), True
    verts, faces = oriented_hull(q)
    return q[verts].copy(), faces, verts.astype(np.int64), False


# --------------------------------------------------------------------------- topology


def edge_topology(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (E, 2) with i < j, and face_edge (F, 3): edge k of face f joins
    corners k and k+1."""
    fe = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)
    lo = np.minimum(fe[:, 0], fe[:, 1])
    hi = np.maximum(fe[:, 0], fe[:, 1])
    key = lo * np.int64(n_vertices) + hi
    uniq, inv = np.unique(key, return_inverse=True)
    edges = np.stack([uniq // n_vertices, uniq % n_vertices], axis=1)
    return edges, inv.reshape(-1, 3)


def vertex_face_csr(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """(indptr, face ids) listing the faces around each vertex (CSR, grouped by vertex)."""
    v = faces.ravel()
    order = np.argsort(v, kind="stable")
    counts = np.bincount(v, minlength=n_vertices)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return indptr, order // 3


def adjacency(edges: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric vertex adjacency (CSR, ones)."""
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    return sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices))


# --------------------------------------------------------------------------- refinement


def split_marked(
    verts: np.ndarray, faces: np.ndarray, marked: np.ndarray, edges: np.ndarray, face_edge: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Conforming midpoint refinement of the marked edges (red-green, no T-junctions).

    Faces with two or more marked edges get all three marked (closure), then split 1→4; faces
    with one marked edge split 1→2. Returns (vertices, faces, parent_face) where parent_face[k] is
    the old face new face k lies in.
    """
    marked = marked.copy()
    while True:
        cnt = marked[face_edge].sum(axis=1)
        grow = (cnt == 2).nonzero()[0]
        if len(grow) == 0:
            break
        marked[face_edge[grow]] = True
    nv = len(verts)
    mid_id = np.full(len(edges), -1, dtype=np.int64)
    sel = marked.nonzero()[0]
    mid_id[sel] = nv + np.arange(len(sel))
    mids = 0.5 * (verts[edges[sel, 0]] + verts[edges[sel, 1]])
    new_verts = np.concatenate([verts, mids])

    cnt = marked[face_edge].sum(axis=1)
    fidx = np.arange(len(faces))
    out, parent = [], []
    keep = cnt == 0
    out.append(faces[keep])
    parent.append(fidx[keep])
    full = cnt == 3
    if full.any():
        a, b, c = faces[full, 0], faces[full, 1], faces[full, 2]
        mab, mbc, mca = (mid_id[face_edge[full, k]] for k in range(3))
        out += [np.stack(t, axis=1) for t in ((a, mab, mca), (mab, b, mbc), (mca, mbc, c), (mab, mbc, mca))]
        parent += [fidx[full]] * 4
    one = cnt == 1
    if one.any():
        fo, feo = faces[one], face_edge[one]
        k = np.argmax(marked[feo], axis=1)  # local index of the marked edge
        r = np.arange(len(fo))
        a, b, c = fo[r, k], fo[r, (k + 1) % 3], fo[r, (k + 2) % 3]
        m = mid_id[feo[r, k]]
        out += [np.stack((a, m, c), axis=1), np.stack((m, b, c), axis=1)]
        parent += [fidx[one]] * 2
    return new_verts, np.concatenate(out), np.concatenate(parent)


def mean_edge_length_per_vertex(verts: np.ndarray, edges: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(verts[edges[:, 1]] - verts[edges[:, 0]], axis=1)
    s = np.bincount(edges.ravel(), weights=np.repeat(length, 2), minlength=len(verts))
    n = np.bincount(edges.ravel(), minlength=len(verts))
    return s / np.maximum(n, 1)


def refine_hull(
    verts: np.ndarray, faces: np.ndarray, levels: int, target: float, gamma: float, is_hull: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: `levels` rounds of conforming midpoint subdivision.

    In each round a face is refined if one of its vertices has a mean edge length L_i above its
    threshold: target (L_min) at hull vertices, gamma * target elsewhere, so the mesh gets denser
    near the hull vertices (the paper's L_i > γ L_min). target = 0 refines every face: F·4^levels.
    """
    hull_mask = is_hull.copy()
    for _ in range(levels):
        edges, face_edge = edge_topology(faces, len(verts))
        if target <= 0:
            marked = np.ones(len(edges), dtype=bool)
        else:
            li = mean_edge_length_per_vertex(verts, edges)
            thr = np.where(hull_mask, target, gamma * target)
            hot = li > thr
            face_hot = hot[faces].any(axis=1)
            marked = np.zeros(len(edges), dtype=bool)
            marked[face_edge[face_hot].ravel()] = True
        if not marked.any():
            break
        nv = len(verts)
        verts, faces, _ = split_marked(verts, faces, marked, edges, face_edge)
        hull_mask = np.concatenate([hull_mask, np.zeros(len(verts) - nv, dtype=bool)])
    return verts, faces
