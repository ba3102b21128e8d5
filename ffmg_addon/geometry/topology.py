"""One topology layer for triangle meshes: edges, half-edge pairing, incidence and rings.

Every other module asks a ``Topology`` instead of deriving edges and incidences itself. It is
built in one vectorized pass (a sort of the 3F half-edges) and is immutable: a change of the
faces makes a new one.

Conventions. Faces are F×3, counter-clockwise seen from outside. Edge ``k`` of face ``f`` joins
corners ``k`` and ``k + 1`` and is opposite corner ``k + 2`` (indices mod 3). Undirected edges
are E×2 with the lower vertex first, sorted. On a closed, consistently oriented 2-manifold
every edge is used by exactly two faces, once in each direction: ``edge_faces[e, 0]`` holds the
edge as (low → high), ``edge_faces[e, 1]`` as (high → low), and ``edge_opposite`` the corner
across the edge in each of them.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def csr_slots(ptr: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Positions in a CSR value array of the entries of ``rows`` (concatenated, in row order)."""
    rows = np.asarray(rows, dtype=np.int64)
    starts = ptr[rows]
    counts = ptr[rows + 1] - starts
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return np.arange(total, dtype=np.int64) + offsets


def _csr(keys: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR (ptr, values grouped by key) of values keyed by integers in [0, n)."""
    order = np.argsort(keys, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(keys, minlength=n))]).astype(np.int64)
    return ptr, values[order]


def edge_index(faces: np.ndarray, n_vertices: int | None = None):
    """(edges E×2 low first and sorted, face_edge F×3: edge k of face f joins corners k and k+1,
    edge_face_count E): the undirected edges of a face array, in one sort of its half-edges.
    Every module that needs edges asks this (or a ``Topology``, which is built on it)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    nv = int(f.max()) + 1 if n_vertices is None and len(f) else int(n_vertices or 0)
    tail = f.ravel()
    head = np.roll(f, -1, axis=1).ravel()
    n = np.int64(max(nv, 1))
    key = np.minimum(tail, head) * n + np.maximum(tail, head)
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    return np.stack([uniq // n, uniq % n], axis=1), inverse.reshape(len(f), 3), counts


class Topology:
    """Edges, incidences and rings of one face array (see the module notes)."""

    def __init__(self, faces, n_vertices: int | None = None):
        f = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).reshape(-1, 3))
        self.faces = f
        nv = int(f.max()) + 1 if n_vertices is None and len(f) else int(n_vertices or 0)
        self.n_vertices = nv
        nf = len(f)
        tail = f.ravel()
        head = np.roll(f, -1, axis=1).ravel()
        self.edges, self.face_edge, counts = edge_index(f, nv)
        inverse = self.face_edge.ravel()
        ne = len(self.edges)
        forward = tail < head
        slot = np.where(forward, 0, 1)
        # how many half-edges each (edge, direction) has: 1 and 1 on a closed oriented manifold
        per_slot = np.zeros((ne, 2), dtype=np.int64)
        np.add.at(per_slot, (inverse, slot), 1)
        self.edge_face_count = counts
        self.manifold = bool(nf) and bool(np.all(per_slot == 1))
        half_face = np.repeat(np.arange(nf), 3)
        half_corner = np.tile(np.arange(3), nf)
        self.edge_faces = np.full((ne, 2), -1, dtype=np.int64)
        self.edge_corner = np.full((ne, 2), -1, dtype=np.int64)  # corner index k of the edge in that face
        self.edge_faces[inverse, slot] = half_face
        self.edge_corner[inverse, slot] = half_corner
        opp = np.full((ne, 2), -1, dtype=np.int64)
        ok = self.edge_faces >= 0
        opp[ok] = f[self.edge_faces[ok], (self.edge_corner[ok] + 2) % 3]
        self.edge_opposite = opp
        # vertex -> faces, vertex -> edges, vertex -> neighbours (CSR)
        self.vf_ptr, self.vf = _csr(tail, half_face, nv)
        ends = self.edges.ravel()
        self.ve_ptr, self.ve = _csr(ends, np.repeat(np.arange(ne), 2), nv)
        other = self.edges[:, ::-1].ravel()
        self.vv_ptr, self.vv = _csr(ends, other, nv)
        self.degree = np.diff(self.vv_ptr)
        self.vf_vertex = np.repeat(np.arange(nv), np.diff(self.vf_ptr))
        self._adjacency = None

    # ------------------------------------------------------------------ sizes
    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    def euler_characteristic(self) -> int:
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.faces.ravel()] = True
        return int(used.sum()) - self.n_edges + self.n_faces

    def genus(self) -> int:
        """Genus of a closed orientable surface, summed over its connected components."""
        return (2 * self.components() - self.euler_characteristic()) // 2

    def components(self) -> int:
        from scipy.sparse.csgraph import connected_components

        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.faces.ravel()] = True
        n, labels = connected_components(self.adjacency(), directed=False)
        return int(len(np.unique(labels[used])))

    # ------------------------------------------------------------------ incidence
    def adjacency(self) -> sp.csr_matrix:
        """Symmetric vertex adjacency (CSR of ones)."""
        if self._adjacency is None:
            nv = self.n_vertices
            rows = np.repeat(np.arange(nv), self.degree)
            self._adjacency = sp.csr_matrix((np.ones(len(self.vv)), (rows, self.vv)), shape=(nv, nv))
        return self._adjacency

    def faces_of(self, vertices: np.ndarray) -> np.ndarray:
        """The faces around the given vertices, each once, sorted."""
        mask = np.zeros(self.n_faces, dtype=bool)
        mask[self.vf[csr_slots(self.vf_ptr, vertices)]] = True
        return np.flatnonzero(mask)

    def vertex_min(self, per_face: np.ndarray) -> np.ndarray:
        """Per vertex, the smallest value of its faces (every used vertex has a face)."""
        return np.minimum.reduceat(per_face[self.vf], self.vf_ptr[:-1])

    def vertex_max(self, per_face: np.ndarray) -> np.ndarray:
        return np.maximum.reduceat(per_face[self.vf], self.vf_ptr[:-1])

    def vertex_edge_min(self, per_edge: np.ndarray) -> np.ndarray:
        return np.minimum.reduceat(per_edge[self.ve], self.ve_ptr[:-1])

    def vertex_edge_max(self, per_edge: np.ndarray) -> np.ndarray:
        return np.maximum.reduceat(per_edge[self.ve], self.ve_ptr[:-1])

    def spread_to_neighbours(self, per_vertex: np.ndarray) -> np.ndarray:
        """Per vertex, the largest value over itself and its neighbours."""
        return np.maximum(per_vertex, np.maximum.reduceat(per_vertex[self.vv], self.vv_ptr[:-1]))

    def edge_key(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return lo * np.int64(max(self.n_vertices, 1)) + hi

    def find_edges(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Edge index of each (a, b), or -1 where there is no such edge."""
        keys = self.edges[:, 0] * np.int64(max(self.n_vertices, 1)) + self.edges[:, 1]
        want = self.edge_key(np.asarray(a, np.int64), np.asarray(b, np.int64))
        pos = np.minimum(np.searchsorted(keys, want), max(len(keys) - 1, 0))
        if len(keys) == 0:
            return np.full(len(want), -1, dtype=np.int64)
        return np.where(keys[pos] == want, pos, -1)

    def shared_vertex_mask(self, fa: np.ndarray, fb: np.ndarray) -> np.ndarray:
        """Bool per pair of faces: they share at least one vertex."""
        A, B = self.faces[fa], self.faces[fb]
        share = np.zeros(len(fa), dtype=bool)
        for u in range(3):
            for w in range(3):
                share |= A[:, u] == B[:, w]
        return share

    def ring_pairs(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs of distinct faces around each given vertex: (vertex, face_i, face_j), i before j
        in the vertex's face list. Every pair of faces sharing a vertex appears around it."""
        vertices = np.asarray(vertices, dtype=np.int64)
        slots = csr_slots(self.vf_ptr, vertices)
        if len(slots) == 0:
            z = np.zeros(0, dtype=np.int64)
            return z, z, z
        cnt = self.vf_ptr[vertices + 1] - self.vf_ptr[vertices]
        owner = np.repeat(np.arange(len(vertices)), cnt)
        local = slots - self.vf_ptr[vertices][owner]
        partners = cnt[owner] - 1 - local
        first = np.repeat(slots, partners)
        step = np.arange(int(partners.sum())) - np.repeat(np.cumsum(partners) - partners, partners)
        second = first + 1 + step
        return vertices[np.repeat(owner, partners)], self.vf[first], self.vf[second]


__all__ = ["Topology", "csr_slots"]
