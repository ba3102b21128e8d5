"""The tension foil's start: the convex hull, meshed evenly at the target edge length.

The hull's triangles are grouped into its planar facets (coplanar neighbours, as a grid's
hull has). Every facet edge is divided into equal segments of at most the target length L,
and every facet is filled with a hexagonal lattice of spacing L kept at least L/2 from its
boundary; each facet (a convex polygon) is triangulated in its own plane by a 2D Delaunay of
its boundary and lattice points, so neighbouring facets share their edge points and the mesh
is conforming. Every vertex lies on the hull and every triangle in one facet: the surface
*is* the hull, whatever the triangles, so every point of the cloud stays enclosed.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

from . import mesh

# Two hull triangles are one facet when their planes agree to this (relative to the hull's size).
COPLANAR = 1e-9


def planar_facets(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Facet label per hull triangle: coplanar neighbours share a label."""
    edges, fe = mesh.edge_topology(faces, len(x))
    n = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    offset = np.einsum("ij,ij->i", n, x[faces[:, 0]])
    size = float(np.ptp(x, axis=0).max())
    e = fe.ravel()
    order = np.argsort(e, kind="stable")
    owner = np.repeat(np.arange(len(faces)), 3)[order]
    a, b = owner[0::2], owner[1::2]  # closed hull: each edge in exactly two faces
    same = (np.abs(n[a] - n[b]).max(axis=1) < COPLANAR) & (np.abs(offset[a] - offset[b]) < COPLANAR * size)
    g = coo_matrix((np.ones(int(same.sum())), (a[same], b[same])), shape=(len(faces), len(faces)))
    return connected_components(g, directed=False)[1]


def _hex_lattice(lo: np.ndarray, hi: np.ndarray, step: float) -> np.ndarray:
    rows = np.arange(lo[1], hi[1] + step, step * np.sqrt(3.0) / 2.0)
    cols = np.arange(lo[0] - step, hi[0] + step, step)
    u, v = np.meshgrid(cols, rows)
    u = u + 0.5 * step * (np.arange(len(rows)) % 2)[:, None]
    return np.column_stack([u.ravel(), v.ravel()])


def mesh_hull(x: np.ndarray, faces: np.ndarray, target: float) -> tuple[np.ndarray, np.ndarray]:
    """A conforming mesh of the convex surface (x, faces) with edges of about ``target``, every
    vertex on it and every triangle inside one of its planar facets. (The loop runs over the
    hull's facets, at most a few hundred, one Delaunay call each.)"""
    label = planar_facets(x, faces)
    edges, fe = mesh.edge_topology(faces, len(x))
    # facet boundary edges: the two faces of the edge are in different facets
    e = fe.ravel()
    order = np.argsort(e, kind="stable")
    owner = np.repeat(np.arange(len(faces)), 3)[order]
    boundary = label[owner[0::2]] != label[owner[1::2]]
    length = np.linalg.norm(x[edges[:, 1]] - x[edges[:, 0]], axis=1)
    steps = np.where(boundary, np.maximum(np.ceil(length / target).astype(np.int64), 1), 1)
    inner = steps - 1
    first = len(x) + np.concatenate([[0], np.cumsum(inner)[:-1]])
    own = np.repeat(np.arange(len(edges)), inner)
    t = (np.arange(int(inner.sum())) - (np.repeat(first, inner) - len(x)) + 1) / steps[own]
    along = x[edges[own, 0]] + t[:, None] * (x[edges[own, 1]] - x[edges[own, 0]])
    base = np.concatenate([x, along])
    # per facet: its boundary points (hull corners used by it, and the points on its boundary edges)
    extra, out = [], []
    count = len(base)
    for lab in range(int(label.max()) + 1):
        tri = np.flatnonzero(label == lab)
        fe_l = fe[tri].ravel()
        bnd = np.unique(fe_l[boundary[fe_l]])
        corner_ids = np.unique(edges[bnd].ravel())
        run_ids = np.concatenate([np.arange(first[k], first[k] + inner[k]) for k in bnd]) if len(bnd) else []
        ids = np.concatenate([corner_ids, np.asarray(run_ids, dtype=np.int64)])
        pts3 = base[ids]
        a = x[faces[tri[0], 0]]
        nrm = np.cross(x[faces[tri[0], 1]] - a, x[faces[tri[0], 2]] - a)
        nrm /= np.linalg.norm(nrm)
        u = x[faces[tri[0], 1]] - a
        u /= np.linalg.norm(u)
        w = np.cross(nrm, u)
        uv = np.column_stack([(pts3 - a) @ u, (pts3 - a) @ w])
        # lattice points inside the (convex) facet, at least target/2 from its boundary edges
        lat = _hex_lattice(uv.min(axis=0), uv.max(axis=0), target)
        p0, p1 = base[edges[bnd, 0]], base[edges[bnd, 1]]
        q0 = np.column_stack([(p0 - a) @ u, (p0 - a) @ w])
        q1 = np.column_stack([(p1 - a) @ u, (p1 - a) @ w])
        centre = uv.mean(axis=0)
        d = q1 - q0
        nn = np.column_stack([d[:, 1], -d[:, 0]]) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
        side = np.einsum("ij,ij->i", centre - q0, nn)
        nn[side < 0] *= -1.0  # inward normals of the boundary edges
        depth = np.einsum("kij,ij->ki", lat[:, None, :] - q0[None], nn)
        keep = depth.min(axis=1) >= 0.5 * target if len(bnd) else np.zeros(len(lat), dtype=bool)
        lat = lat[keep]
        local = np.concatenate([uv, lat])
        tri2 = Delaunay(local).simplices
        pu = local[tri2]
        ar = (pu[:, 1, 0] - pu[:, 0, 0]) * (pu[:, 2, 1] - pu[:, 0, 1]) - (pu[:, 1, 1] - pu[:, 0, 1]) * (
            pu[:, 2, 0] - pu[:, 0, 0]
        )
        span = float(np.ptp(local, axis=0).max()) ** 2
        good = np.abs(ar) > 1e-12 * span
        tri2, ar = tri2[good], ar[good]
        tri2[ar < 0] = tri2[ar < 0][:, [0, 2, 1]]
        gid = np.concatenate([ids, count + np.arange(len(lat))])
        extra.append(a + lat[:, :1] * u + lat[:, 1:] * w)
        count += len(lat)
        out.append(gid[tri2])
    xs = np.concatenate([base] + extra)
    fs = np.concatenate(out).astype(np.int64)
    return xs, fs


__all__ = ["mesh_hull", "planar_facets"]
