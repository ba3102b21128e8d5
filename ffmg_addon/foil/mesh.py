"""Step 1 and Step 2 of FFMG: input checks, normalisation, the convex hull and its refinement.

Everything here is vectorized numpy; nothing loops over vertices or faces in Python.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull, cKDTree

from ..geometry.closest import point_triangle_distance
from ..geometry.intersect import adjacent_intersections, intersecting_pairs_between
from ..geometry.topology import edge_index


class FoilError(ValueError):
    """A cloud or a parameter set the foil cannot wrap; the message says why, in a user's words."""


# Points closer than this (normalised units) are treated as one point.
MERGE_TOL = 1e-9
# A cloud thinner than this fraction of its extent is wrapped as a flat cloud (inflated slab).
FLAT_RATIO = 1e-3
# Edge flips that remove slivers: an edge is flat enough to flip when the two diagonals of its
# quad pass within FLIP_FLAT_REL x the quad's size of each other; a flip within FLIP_ON_TOL
# (normalised units) of flat leaves the surface where it was.
FLIP_FLAT_REL = 1e-3
FLIP_ON_TOL = 1e-10
# (tetrahedron, point) pairs tested at once when a flip is checked against the cloud (~200 MB).
PAIR_CHUNK = 1 << 20
# Caps the flips cannot remove (points next to the hull would end up outside) have their long
# edge split at a vertex lifted TENT_HEIGHT x the cap's shorter edge off it.
TENT_CAP_ANGLE = np.radians(1.0)
TENT_HEIGHT = 0.1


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
    (-1 if none). Qhull's triangulation is cleaned of slivers by flat edge flips
    (``improve_flat_triangulation``): faces and vertices are the hull's, triangulated with the
    largest smallest angle its (nearly) planar parts allow, every point still inside or on it.
    Caps no flip can remove get their long edge split at a vertex just outside (``tent_caps``;
    such vertices have point_id -1).
    A flat or nearly flat cloud is wrapped by the hull of the cloud shifted by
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
        x = both[verts]
        faces, _ = improve_flat_triangulation(x, faces, points=q, centre=c)
        x, faces = _tent_all(x, faces, c)
        return x, faces, np.full(len(x), -1, dtype=np.int64), True
    verts, faces = oriented_hull(q)
    x = q[verts].copy()
    com = q.mean(axis=0)  # the star guard's centre: the hull must stay star-shaped from it
    faces, _ = improve_flat_triangulation(x, faces, points=q, centre=com)
    x, faces = _tent_all(x, faces, com)
    pid = np.concatenate([verts.astype(np.int64), np.full(len(x) - len(verts), -1, np.int64)])
    return x, faces, pid, False


def _seen_outward(tri: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Bool (...): triangles (..., 3, 3) positively oriented seen from centre, det(a−c, b−c, e−c)
    above a relative margin of 1e-9 (so a face nearly edge-on to centre does not count)."""
    a, b, e = tri[..., 0, :] - centre, tri[..., 1, :] - centre, tri[..., 2, :] - centre
    det = _dot(a, _cross(b, e))
    scale = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) * np.linalg.norm(e, axis=-1)
    return det > 1e-9 * scale


def _tent_all(x: np.ndarray, faces: np.ndarray, centre: np.ndarray, rounds: int = 8):
    """``tent_caps`` until no cap is left that it can split (caps sharing a neighbour wait a round)."""
    for _ in range(rounds):
        x, faces, n = tent_caps(x, faces, centre)
        if n == 0:
            break
    return x, faces


# --------------------------------------------------------------------------- topology


def edge_topology(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (E, 2) with i < j, and face_edge (F, 3): edge k of face f joins
    corners k and k+1 (``geometry.topology.edge_index``)."""
    edges, face_edge, _counts = edge_index(faces, n_vertices)
    return edges, face_edge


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


# --------------------------------------------------------------------------- triangle quality


def _dot(u, v):
    return np.einsum("...i,...i->...", u, v)


def _cross(u, v):
    return np.stack(
        [
            u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
            u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
            u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0],
        ],
        axis=-1,
    )


def _corner_angles(p: np.ndarray) -> np.ndarray:
    """Interior angles (N×3) of triangles p (N×3×3)."""
    u = p[:, [1, 2, 0]] - p
    w = p[:, [2, 0, 1]] - p
    return np.arctan2(np.sqrt(_dot(_cross(u, w), _cross(u, w))), _dot(u, w))


def _half_edge_pairs(faces: np.ndarray, n_vertices: int):
    """For every edge in exactly two faces: (face1, corner1, face2, corner2), where edge k of a
    face joins corners k and k+1. Edges in one or more than two faces are left out."""
    _, face_edge = edge_topology(faces, n_vertices)
    e = face_edge.ravel()
    order = np.argsort(e, kind="stable")
    es = e[order]
    counts = np.bincount(es)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    two = np.flatnonzero(counts == 2)
    h1, h2 = order[first[two]], order[first[two] + 1]
    return h1 // 3, h1 % 3, h2 // 3, h2 % 3


def _points_unsafe_in_tetra(points_tree, points, tets, new_faces, on_tol):
    """Bool (N,): some point lies in the closed tetrahedron tets[i] (4×3) farther than on_tol
    from both new faces new_faces[i] (2×3×3): removing the tetrahedron would leave it outside.

    A flat tetrahedron's bounding ball can hold most of a large cloud, so the (tetrahedron,
    point) pairs are counted first and tested in chunks of at most PAIR_CHUNK pairs."""
    n = len(tets)
    bad = np.zeros(n, bool)
    if n == 0 or points_tree is None:
        return bad
    centre = tets.mean(axis=1)
    radius = np.linalg.norm(tets - centre[:, None, :], axis=2).max(axis=1) * (1 + 1e-9) + on_tol
    lens = np.asarray(points_tree.query_ball_point(centre, radius, return_length=True), dtype=np.int64)
    if lens.sum() == 0:
        return bad
    ends = np.cumsum(lens)
    start = 0
    while start < n:
        done = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, done + PAIR_CHUNK, side="right")))
        rows = np.arange(start, min(stop, n))
        start = rows[-1] + 1
        m = int(lens[rows].sum())
        if m == 0:
            continue
        hits = points_tree.query_ball_point(centre[rows], radius[rows], return_sorted=False)
        pi = np.fromiter(itertools.chain.from_iterable(hits), dtype=np.int64, count=m)
        ti = np.repeat(rows, lens[rows])
        bad[_unsafe_pairs(tets, new_faces, points, ti, pi, on_tol)] = True
    return bad


def _unsafe_pairs(tets, new_faces, points, ti, pi, on_tol):
    """The tetrahedra ti[j] that hold point pi[j] farther than on_tol from both new faces."""
    # a cheap slab test first: a point in a (flat) tetrahedron lies between its corners' extreme
    # offsets along the normal of one of its faces
    n = np.cross(tets[:, 1] - tets[:, 0], tets[:, 2] - tets[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    h = np.einsum("tkj,tj->tk", tets, n)
    slack = 1e-9 * (1.0 + np.abs(h).max(axis=1))
    hp = np.einsum("pj,pj->p", points[pi], n[ti])
    near = (hp >= h[ti].min(axis=1) - slack[ti]) & (hp <= h[ti].max(axis=1) + slack[ti])
    ti, pi = ti[near], pi[near]
    t, p = tets[ti], points[pi]
    L = np.abs(t - p[:, None, :]).max(axis=(1, 2))
    tol = 1e-12 * L**3
    s = np.empty((len(ti), 4))
    for k in range(4):  # signed volume with corner k replaced by the point
        q = t.copy()
        q[:, k] = p
        s[:, k] = np.einsum("ni,ni->n", q[:, 1] - q[:, 0], np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 0]))
    inside = np.all(s >= -tol[:, None], axis=1) | np.all(s <= tol[:, None], axis=1)
    if not inside.any():
        return ti[:0]
    ti, p = ti[inside], p[inside]
    f = new_faces[ti]
    d1, _ = point_triangle_distance(p, f[:, 0, 0], f[:, 0, 1], f[:, 0, 2])
    d2, _ = point_triangle_distance(p, f[:, 1, 0], f[:, 1, 1], f[:, 1, 2])
    return ti[np.minimum(d1, d2) > on_tol]


def improve_flat_triangulation(
    verts: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray | None = None,
    flat_tol: float = FLIP_FLAT_REL,
    on_tol: float = FLIP_ON_TOL,
    max_rounds: int = 100,
    active: np.ndarray | None = None,
    centre: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Lawson edge flips on (nearly) flat edges that raise the smaller angle of the two faces.

    This removes the slivers a triangulation of coplanar or nearly coplanar points leaves
    (Qhull's 'Qt' triangulation of merged facets, collinear points on a facet's rim): a cap
    (a, m, b) with m on or next to ab is flipped with its neighbour (a, b, k) into (a, m, k),
    (m, b, k). Only vertices stay where they are; the mesh stays closed, manifold and outward.

    An edge ab with opposite vertices m, k is flipped to mk when: the quad is convex (the
    diagonals cross inside ab, and on mk, m included), it is flat (the diagonals pass within
    ``flat_tol`` × the quad's size of each other), no edge mk exists yet, both new faces keep
    the old orientation, and the smaller of the six angles grows. A flip that is not flat to
    ``on_tol`` (normalised units) moves the surface by a thin tetrahedron conv(a, b, m, k): it
    is made only if no point of ``points`` lies in that tetrahedron farther than ``on_tol``
    from the new faces (so every point stays enclosed), and undone if a new face meets another
    face. Without ``points`` only flips flat to ``on_tol`` are made.

    Each round flips an independent set (every face in at most one flip), vectorized; later
    rounds look only at edges of faces just flipped. ``active`` (bool per face) limits the
    first round to edges of those faces. With ``centre``, a flip is made only if both new faces
    are seen from outside from it (``_seen_outward``), so a hull star-shaped from ``centre``
    stays so. It stops when no flip is left or after ``max_rounds``. Returns (faces, number of
    flips).
    """
    x = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).copy()
    nv = len(x)
    tree = cKDTree(points) if points is not None and len(points) else None
    blocked = np.zeros(0, np.int64)  # keys u*nv+w of edges whose flip was refused
    total = 0
    for _ in range(max_rounds):
        f1, k1, f2, k2 = _half_edge_pairs(faces, nv)
        if active is not None:  # only edges of faces that changed (or were asked for)
            on = active[f1] | active[f2]
            f1, k1, f2, k2 = f1[on], k1[on], f2[on], k2[on]
        if len(f1) == 0:
            break
        r3 = np.arange(3)
        F1 = np.take_along_axis(faces[f1], (k1[:, None] + r3) % 3, axis=1)  # (u, w, m)
        F2 = np.take_along_axis(faces[f2], (k2[:, None] + r3) % 3, axis=1)  # (w, u, k)
        u, w, m, k = F1[:, 0], F1[:, 1], F1[:, 2], F2[:, 2]
        key = np.minimum(u, w) * np.int64(nv) + np.maximum(u, w)
        # cheap filters first, on all edges: convex, flat quads
        A, B, M, K = x[u], x[w], x[m], x[k]
        ab, mk, am = B - A, K - M, M - A
        cr = _cross(ab, mk)
        den = _dot(cr, cr)
        a2, c2 = _dot(ab, ab), _dot(mk, mk)
        with np.errstate(divide="ignore", invalid="ignore"):
            b_ = _dot(ab, mk)
            d_ = -_dot(ab, am)
            e_ = -_dot(mk, am)
            s = (b_ * e_ - c2 * d_) / den
            t = (a2 * e_ - b_ * d_) / den
            twist = np.abs(_dot(am, cr)) / np.sqrt(den)
        lim = flat_tol * np.sqrt(np.maximum(a2, c2))
        if points is None:
            lim = np.minimum(lim, on_tol)
        ok = (m != k) & (den > 1e-24 * a2 * c2)
        ok &= (s > 1e-9) & (s < 1 - 1e-9) & (t >= -1e-9) & (t < 1 - 1e-9) & (twist <= lim)
        if len(blocked):
            ok &= ~np.isin(key, blocked)
        c0 = np.flatnonzero(ok)
        if len(c0) == 0:
            break
        # then the angles and orientations of the survivors
        old = np.stack([F1[c0], F2[c0]], axis=1)  # C×2×3
        new = np.stack([np.stack([m[c0], u[c0], k[c0]], 1), np.stack([k[c0], w[c0], m[c0]], 1)], axis=1)
        po, pn = x[old], x[new]  # C×2×3×3
        old_min = _corner_angles(po.reshape(-1, 3, 3)).reshape(-1, 6).min(axis=1)
        new_min = _corner_angles(pn.reshape(-1, 3, 3)).reshape(-1, 6).min(axis=1)
        ok = new_min > old_min * (1 + 1e-6) + 1e-12
        n_old = _cross(po[:, :, 1] - po[:, :, 0], po[:, :, 2] - po[:, :, 0]).sum(axis=1)
        n_new = _cross(pn[:, :, 1] - pn[:, :, 0], pn[:, :, 2] - pn[:, :, 0])
        ok &= np.all(np.einsum("nki,ni->nk", n_new, n_old) > 0, axis=1)
        if centre is not None:  # keep the hull star-shaped from centre (the star guard needs it)
            ok &= np.all(_seen_outward(pn, centre), axis=1)
        # compact everything to the survivors
        c0, gain, new, pn = c0[ok], (new_min - old_min)[ok], new[ok], pn[ok]
        f1, f2, m, k, key, twist = f1[c0], f2[c0], m[c0], k[c0], key[c0], twist[c0]
        A, B, M, K = A[c0], B[c0], M[c0], K[c0]
        edges, _ = edge_topology(faces, nv)  # a new edge mk must not exist already
        nkey = np.minimum(m, k) * np.int64(nv) + np.maximum(m, k)
        cand = np.flatnonzero(~np.isin(nkey, edges[:, 0] * np.int64(nv) + edges[:, 1]))
        if len(cand) == 0:
            break
        # independent set: each face keeps its best flip; a flip goes ahead if both faces agree
        order = cand[np.argsort(-gain[cand], kind="stable")]
        rank = np.empty(len(order), np.int64)
        rank[:] = np.arange(len(order))
        best = np.full(len(faces), len(order), np.int64)
        np.minimum.at(best, f1[order], rank)
        np.minimum.at(best, f2[order], rank)
        sel = order[(best[f1[order]] == rank) & (best[f2[order]] == rank)]
        nkey = np.minimum(m[sel], k[sel]) * np.int64(nv) + np.maximum(m[sel], k[sel])
        _, first = np.unique(nkey, return_index=True)
        sel = sel[np.sort(first)]
        thick = sel[twist[sel] > on_tol]
        if len(thick):
            tets = np.stack([A[thick], B[thick], M[thick], K[thick]], axis=1)
            unsafe = _points_unsafe_in_tetra(tree, points, tets, pn[thick], on_tol)
            if unsafe.any():
                blocked = np.concatenate([blocked, key[thick[unsafe]]])
                sel = np.setdiff1d(sel, thick[unsafe])
                thick = thick[~unsafe]
        if len(sel) == 0:
            continue
        trial = faces.copy()
        trial[f1[sel]] = new[sel, 0]
        trial[f2[sel]] = new[sel, 1]
        while len(thick):  # undo the flips whose new faces meet others, until none does
            bad = _flips_that_intersect(x, trial, f1[thick], f2[thick])
            if not bad.any():
                break
            undo = thick[bad]
            blocked = np.concatenate([blocked, key[undo]])
            trial[f1[undo]] = faces[f1[undo]]
            trial[f2[undo]] = faces[f2[undo]]
            sel = np.setdiff1d(sel, undo)
            thick = thick[~bad]
        faces = trial
        total += len(sel)
        active = np.zeros(len(faces), bool)  # flips can only make their neighbours flippable
        active[f1[sel]] = True
        active[f2[sel]] = True
    return faces, total


def _flips_that_intersect(x, faces, g1, g2):
    """Bool per flip (new faces g1[i], g2[i]): see ``_groups_that_intersect``."""
    return _groups_that_intersect(x, faces, np.stack([g1, g2], axis=1))


def _groups_that_intersect(x, faces, groups):
    """Bool per group of new faces (G×k face ids): one of them meets a face it shares no vertex
    with, or folds onto a face it shares vertices with."""
    changed = groups.ravel()
    group_of = np.full(len(faces), -1, np.int64)
    group_of[changed] = np.repeat(np.arange(len(groups)), groups.shape[1])
    bad = np.zeros(len(groups), bool)
    pairs = intersecting_pairs_between(x, faces, changed)
    # folds: adjacent pairs among the faces around the changed ones
    near = np.isin(faces, np.unique(faces[changed])).any(axis=1)
    sub = np.flatnonzero(near)
    folds = sub[adjacent_intersections(x, faces[sub])] if len(sub) > 1 else np.zeros((0, 2), np.int64)
    for pr in (pairs, folds):
        g = group_of[pr.ravel()]
        bad[g[g >= 0]] = True
    return bad


def tent_caps(
    verts: np.ndarray,
    faces: np.ndarray,
    centre: np.ndarray,
    max_small: float = TENT_CAP_ANGLE,
    height: float = TENT_HEIGHT,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Split the long edge of every cap the flips had to leave (a face (m, u, w) whose angle at
    m is within ``max_small`` of 180°: m next to uw) at a new vertex c lifted off the edge.

    c sits over the foot of m on uw, ``height`` × min(|mu|, |mw|) out along the direction from
    ``centre`` (a point inside the hull), so the cap and its neighbour across uw become four
    faces (m, u, c), (m, c, w), (w, c, k), (c, u, k) of decent shape. This only adds volume
    (both pyramids over the old faces with apex c are checked to be outward), so every point
    stays enclosed; a split whose new faces would meet other faces is not made. The new
    vertices are not cloud points. Returns (vertices, faces, number of splits).
    """
    x = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return x, faces, 0
    ang = _corner_angles(x[faces])
    km = np.argmax(ang, axis=1)
    cap = np.flatnonzero(ang.max(axis=1) >= np.pi - max_small)
    if len(cap) == 0:
        return x, faces, 0
    f1, k1, f2, k2 = _half_edge_pairs(faces, len(x))
    other = np.full((len(faces), 3), -1, np.int64)  # face across edge k of each face, and its corner
    other_k = np.full((len(faces), 3), -1, np.int64)
    other[f1, k1], other[f2, k2] = f2, f1
    other_k[f1, k1], other_k[f2, k2] = k2, k1
    ke = (km[cap] + 1) % 3  # the long edge, opposite m
    t2, t2k = other[cap, ke], other_k[cap, ke]
    ok = (t2 >= 0) & ~np.isin(t2, cap)
    cap, km, t2, t2k = cap[ok], km[cap[ok]], t2[ok], t2k[ok]
    used = np.concatenate([cap, t2])
    _, cnt = np.unique(used, return_counts=True)
    if len(cap) == 0:
        return x, faces, 0
    once = np.isin(cap, used[np.isin(used, np.unique(used)[cnt == 1])]) & np.isin(t2, np.unique(used)[cnt == 1])
    cap, km, t2, t2k = cap[once], km[once], t2[once], t2k[once]
    r3 = np.arange(3)
    T = np.take_along_axis(faces[cap], (km[:, None] + r3) % 3, axis=1)  # (m, u, w)
    m, u, w = T[:, 0], T[:, 1], T[:, 2]
    k = faces[t2, (t2k + 2) % 3]
    M, U, W = x[m], x[u], x[w]
    uw = W - U
    s = np.clip(_dot(M - U, uw) / np.maximum(_dot(uw, uw), 1e-300), 0.05, 0.95)
    foot = U + s[:, None] * uw
    out = foot - centre
    out /= np.maximum(np.linalg.norm(out, axis=1), 1e-300)[:, None]
    h = height * np.minimum(np.linalg.norm(M - U, axis=1), np.linalg.norm(M - W, axis=1))
    C = foot + h[:, None] * out
    K = x[k]

    def det(p0, p1, p2, q):
        return _dot(_cross(p1 - p0, p2 - p0), q - p0)

    # the apex must be outside both old faces: the region only grows; and the four new faces
    # must be seen from outside from centre, so the hull stays star-shaped from it
    keep = (det(M, U, W, C) >= 0) & (det(W, U, K, C) > 0)
    quad = np.stack([np.stack(t, axis=1) for t in ((M, U, C), (M, C, W), (W, C, K), (C, U, K))], axis=1)
    keep &= np.all(_seen_outward(quad, centre), axis=1)
    ids = np.flatnonzero(keep)
    while len(ids):
        nc = len(x) + np.arange(len(ids))
        xn = np.concatenate([x, C[ids]])
        fn = faces.copy()
        fn[cap[ids]] = np.stack([m[ids], u[ids], nc], axis=1)
        fn[t2[ids]] = np.stack([w[ids], nc, k[ids]], axis=1)
        extra = np.concatenate([np.stack([m[ids], nc, w[ids]], axis=1), np.stack([nc, u[ids], k[ids]], axis=1)])
        fn = np.concatenate([fn, extra])
        nf = len(faces)
        groups = np.stack([cap[ids], t2[ids], nf + np.arange(len(ids)), nf + len(ids) + np.arange(len(ids))], axis=1)
        bad = _groups_that_intersect(xn, fn, groups)
        if not bad.any():
            return xn, fn, len(ids)
        ids = ids[~bad]
    return x, faces, 0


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
    verts: np.ndarray,
    faces: np.ndarray,
    levels: int,
    target: float,
    gamma: float,
    is_hull: np.ndarray,
    flip: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: `levels` rounds of conforming midpoint subdivision.

    In each round a face is refined if one of its vertices has a mean edge length L_i above its
    threshold: target (L_min) at hull vertices, gamma * target elsewhere, so the mesh gets denser
    near the hull vertices (the paper's L_i > γ L_min). target = 0 refines every face: F·4^levels.
    With ``flip``, each round ends with edge flips inside flat regions (within FLIP_ON_TOL of
    coplanar, so no vertex, point or surface moves) that undo the thin triangles repeated
    1→2 splits leave: refinement does not lower the smallest angle of a flat region's
    triangulation below what its splits must.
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
        verts, faces, parent = split_marked(verts, faces, marked, edges, face_edge)
        hull_mask = np.concatenate([hull_mask, np.zeros(len(verts) - nv, dtype=bool)])
        green = np.bincount(parent)[parent] == 2  # halves of a 1→2 split
        if flip and green.any():  # they halve an angle: flip within flat regions (nothing moves)
            faces, _ = improve_flat_triangulation(verts, faces, active=green)
    return verts, faces
