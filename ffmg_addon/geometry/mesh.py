"""Triangle-mesh topology and measures: edges, manifold and orientation checks, normals, volume, area.

Meshes are ``vertices`` (V×3 float) and ``faces`` (F×3 int, counter-clockwise seen from
outside). Every function is vectorized; none needs the mesh to be clean unless it says so.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .topology import edge_index


def _faces(faces) -> np.ndarray:
    f = np.asarray(faces, dtype=np.int64)
    return f.reshape(-1, 3)


def half_edges(faces) -> np.ndarray:
    """Directed edges (3F×2) in face order: for face f, rows 3f, 3f+1, 3f+2 are (0,1), (1,2), (2,0)."""
    f = _faces(faces)
    return np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)


def _edge_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    return pairs[:, 0] * np.int64(n) + pairs[:, 1]


def edge_face_counts(faces) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (E×2, low index first, sorted) and how many faces use each (E,)."""
    edges, _face_edge, counts = edge_index(faces)
    return edges, counts


def edges_of(faces) -> np.ndarray:
    """Unique undirected edges (E×2), low index first, sorted."""
    return edge_face_counts(faces)[0]


def face_edge_indices(faces) -> tuple[np.ndarray, np.ndarray]:
    """``(edges, fe)``: unique edges (E×2) and, per face, the index of its edges (F×3, in half-edge order)."""
    edges, face_edge, _counts = edge_index(faces)
    return edges, face_edge


def boundary_edges(faces) -> np.ndarray:
    """Edges used by exactly one face (E_b×2)."""
    edges, counts = edge_face_counts(faces)
    return edges[counts == 1]


def _vertex_fan_counts(faces) -> tuple[np.ndarray, np.ndarray]:
    """Per referenced vertex, the number of face fans (connected groups of incident faces
    linked through shared edges at that vertex). Returns ``(vertex_ids, fans)``.

    Corners (face, vertex) of one vertex are joined when their faces share an edge through
    that vertex; each connected group of corners is one fan. A manifold vertex has one.
    """
    f = _faces(faces)
    F = len(f)
    corner_vertex = f.reshape(-1)
    he = half_edges(f)  # row 3f+k goes from corner 3f+k to corner 3f+(k+1)%3
    k = np.arange(3 * F)
    c_from = k
    c_to = 3 * (k // 3) + (k % 3 + 1) % 3
    lo_is_from = he[:, 0] <= he[:, 1]
    c_lo = np.where(lo_is_from, c_from, c_to)
    c_hi = np.where(lo_is_from, c_to, c_from)
    n = int(f.max()) + 1
    keys = _edge_keys(np.sort(he, axis=1), n)
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    # Join consecutive half-edges of the same undirected edge (a chain covers 2+ faces).
    same = ks[1:] == ks[:-1]
    a, b = order[:-1][same], order[1:][same]
    rows = np.concatenate([c_lo[a], c_hi[a]])
    cols = np.concatenate([c_lo[b], c_hi[b]])
    g = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(3 * F, 3 * F))
    _, labels = connected_components(g, directed=False)
    # Count distinct component labels per vertex.
    pair = np.unique(corner_vertex * np.int64(3 * F) + labels)
    v_of_pair = pair // (3 * F)
    vids, fans = np.unique(v_of_pair, return_counts=True)
    return vids, fans


def manifold_report(faces) -> dict:
    """Counts of the ways a triangle mesh fails to be a closed 2-manifold.

    Keys: ``boundary_edges`` (edges in one face), ``nonmanifold_edges`` (in three or more),
    ``nonmanifold_vertices`` (vertices whose faces form more than one fan),
    ``degenerate_faces`` (a vertex repeated in a face), ``closed_manifold`` (bool).
    """
    f = _faces(faces)
    if len(f) == 0:
        return dict(
            boundary_edges=0, nonmanifold_edges=0, nonmanifold_vertices=0, degenerate_faces=0, closed_manifold=False
        )
    degenerate = int(np.count_nonzero((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])))
    _, counts = edge_face_counts(f)
    _, fans = _vertex_fan_counts(f)
    rep = dict(
        boundary_edges=int(np.count_nonzero(counts == 1)),
        nonmanifold_edges=int(np.count_nonzero(counts > 2)),
        nonmanifold_vertices=int(np.count_nonzero(fans > 1)),
        degenerate_faces=degenerate,
    )
    rep["closed_manifold"] = not any(rep.values())
    return rep


def is_closed_manifold(faces) -> bool:
    """True if every edge is in exactly two faces, no face repeats a vertex, and every vertex's
    faces form a single fan (no bow-tie vertices). An empty mesh is not closed."""
    return manifold_report(faces)["closed_manifold"]


def is_consistently_oriented(faces) -> bool:
    """True if every edge appears exactly once in each direction (closed and coherently wound)."""
    f = _faces(faces)
    if len(f) == 0:
        return False
    he = half_edges(f)
    n = int(f.max()) + 1
    keys = np.sort(_edge_keys(he, n))
    if np.any(keys[1:] == keys[:-1]):
        return False  # a directed edge used twice: two faces disagree
    rev = _edge_keys(he[:, ::-1], n)
    pos = np.searchsorted(keys, rev)
    pos = np.minimum(pos, len(keys) - 1)
    return bool(np.all(keys[pos] == rev))


# ---------------------------------------------------------------------------------------
# Measures
# ---------------------------------------------------------------------------------------


def _corners(vertices, faces):
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    return v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]


def face_cross(vertices, faces) -> np.ndarray:
    """(b − a) × (c − a) per face (F×3): twice the area times the unit normal."""
    a, b, c = _corners(vertices, faces)
    return np.cross(b - a, c - a)


def face_areas(vertices, faces) -> np.ndarray:
    """Triangle areas (F,)."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def face_normals(vertices, faces) -> np.ndarray:
    """Unit face normals (F×3) by the right-hand rule; zero for degenerate faces."""
    n = face_cross(vertices, faces)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def face_centroids(vertices, faces) -> np.ndarray:
    a, b, c = _corners(vertices, faces)
    return (a + b + c) / 3.0


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals (V×3); zero for vertices in no (non-degenerate) face."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    n = face_cross(v, f)  # area-weighted already (2A·n)
    idx = f.reshape(-1)
    w = np.repeat(n, 3, axis=0)
    acc = np.stack([np.bincount(idx, weights=w[:, k], minlength=len(v)) for k in range(3)], axis=1)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)


def area(vertices, faces) -> float:
    """Total surface area."""
    return float(face_areas(vertices, faces).sum())


def volume(vertices, faces) -> float:
    """Signed enclosed volume by the divergence theorem: positive when faces wind outward.

    Exact for a closed mesh; computed about the vertices' centroid to limit cancellation.
    """
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    if len(f) == 0:
        return 0.0
    v = v - v[np.unique(f)].mean(axis=0)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)
