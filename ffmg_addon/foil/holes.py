"""Holes: where open space passes through the cloud, the tension foil opens, as a soap film bursts.

The hull spans a hole with two sheets; pressed in from both sides, they meet in the middle, far
from every point. ``open_holes`` cuts their contact out and joins the two loops around it by a
tube (the genus grows by one); a flap of double sheet left in an opening is closed by a seam.
``boundary_loops``, ``strip`` and ``seam`` are the cut's pieces, shared with ``pinch``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..geometry.mesh import area
from ..geometry.topology import Topology
from ..geometry.winding import winding_number_brute
from .membrane import FaceFrame, creases, vertex_normals
from .remesh import Change

# A cut of the sheets' contact is made only if its tube or seam has less than this share of the
# area it removes (a cut that only re-triangulates a strip is no cut).
CUT_SHRINK = 0.7


def boundary_loops(faces: np.ndarray, removed: np.ndarray) -> tuple:
    """The loops bounding the removed faces, each in its removed faces' edge direction, and the
    removed faces they bound. Where the boundary touches itself (a vertex on it twice) the
    removed faces at that vertex are kept instead, a few times over; (None, removed) if it
    still does."""
    n = int(faces.max()) + 1
    removed = removed.copy()
    for _round in range(4):
        f = faces[removed]
        tail = f.ravel()
        head = np.roll(f, -1, axis=1).ravel()
        # an edge is on the boundary when its twin (head → tail) is not among the removed faces'
        on_boundary = ~np.isin(head * n + tail, tail * n + head)
        tail, head = tail[on_boundary], head[on_boundary]
        values, counts = np.unique(tail, return_counts=True)
        if (counts == 1).all():
            break
        pinched = np.zeros(n, dtype=bool)
        pinched[values[counts > 1]] = True
        removed &= ~pinched[faces].any(axis=1)
    else:
        return None, removed
    if not removed.any():
        return None, removed
    following = dict(zip(tail.tolist(), head.tolist(), strict=True))
    loops = []
    while following:
        start, loop = next(iter(following)), []
        v = start
        while True:
            loop.append(v)
            v = following.pop(v)
            if v == start:
                break
            if v not in following:
                return None, removed
        loops.append(np.array(loop, dtype=np.int64))
    return loops, removed


def strip(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The triangles of the tube joining loop a to loop b (each in the direction the removed
    faces used its edges), oriented with the rest of the foil: a's edges are used in a's
    direction and b's in b's, so b runs backward against a. It starts at b's vertex nearest
    a[0] and zips the two loops greedily, always adding the shorter new rung (the least
    twisted tube)."""
    c = b[::-1]
    c = np.roll(c, -int(np.argmin(np.linalg.norm(x[c] - x[a[0]], axis=1))))
    m, n = len(a), len(c)
    faces, i, j = [], 0, 0
    while i < m or j < n:
        ai, ai1, cj, cj1 = a[i % m], a[(i + 1) % m], c[j % n], c[(j + 1) % n]
        advance_a = j >= n or (i < m and np.linalg.norm(x[ai1] - x[cj]) <= np.linalg.norm(x[ai] - x[cj1]))
        if advance_a:
            faces.append((ai, ai1, cj))
            i += 1
        else:
            faces.append((ai, cj1, cj))
            j += 1
    return np.array(faces, dtype=np.int64)


def seam(loop: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Triangles closing one loop as a seam (a folded sheet zipped shut): the loop is cut at its
    two farthest-apart vertices p and q, and its halves p → q and q → p are zipped from p to q
    (a's edges in the loop's direction, the other half's too), shorter rung first."""
    d = np.linalg.norm(x[loop][:, None] - x[loop][None], axis=2)
    p, q = np.unravel_index(np.argmax(d), d.shape)
    p, q = min(p, q), max(p, q)
    a = loop[p : q + 1]
    c = np.concatenate([loop[q:], loop[: p + 1]])[::-1]  # p ... q, the other half run backward
    faces, i, j = [(a[0], a[1], c[1])], 1, 1
    while i < len(a) - 1 or j < len(c) - 1:
        advance_a = j >= len(c) - 1 or (
            i < len(a) - 1 and np.linalg.norm(x[a[i + 1]] - x[c[j]]) <= np.linalg.norm(x[a[i]] - x[c[j + 1]])
        )
        if advance_a:
            faces.append((a[i], a[i + 1], c[j]))
            i += 1
        else:
            faces.append((a[i], c[j + 1], c[j]))
            j += 1
    faces = np.array(faces, dtype=np.int64)
    # the last triangles meet at q from both halves: drop a face that repeats a vertex
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return faces[ok]


def _contacts(x, topo: Topology, target: float, radius: float, cloud_tree):
    """Where two sheets of the foil meet across open space: vertex pairs (i, j) on sheets
    facing each other (normals nearly opposite, each behind the other) less than ``target``
    apart, with no cloud point within ``radius``; and the open vertices at a crease."""
    nv = topo.n_vertices
    f = topo.faces
    frame = FaceFrame(x, f)
    n = vertex_normals(f, frame, nv)
    far, _ = cloud_tree.query(x, distance_upper_bound=radius)
    is_open = np.isinf(far)
    open_ = np.flatnonzero(is_open)
    none = np.zeros(0, dtype=np.int64)
    if len(open_) < 2:
        return none, none, np.zeros(nv, dtype=bool)
    pairs = cKDTree(x[open_]).query_pairs(target, output_type="ndarray")
    i, j = (open_[pairs[:, 0]], open_[pairs[:, 1]]) if len(pairs) else (none, none)
    facing = np.einsum("ij,ij->i", n[i], n[j]) < -0.9
    behind = (np.einsum("ij,ij->i", x[j] - x[i], n[i]) < 0) & (np.einsum("ij,ij->i", x[i] - x[j], n[j]) < 0)
    return i[facing & behind], j[facing & behind], creases(f, frame, n) & is_open


def _euler(faces: np.ndarray) -> int:
    """V − E + F of a set of faces (2 for two discs, 1 for one, 0 for an annulus)."""
    e = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0)
    return len(np.unique(faces)) - len(e) + len(faces)


def open_holes(
    x, topo: Topology, target: float, radius: float, cloud_tree, guard, reach: float | None = None
) -> Change | None:
    """Cut the foil where two of its sheets meet across open space (a soap film that bursts):
    the sheets' contact (``_contacts``) is cut out, and the two loops around the cut are joined
    by a tube. Two separate patches in contact (the first touch of the sheets spanning a hole)
    become a hole: the genus grows by one. A patch that already holds a hole's rim (a crease)
    is cut back to where its sheets part, so the hole grows at once to the edge of the contact
    instead of creeping (its rim, a fold pressed flat, cannot move itself). Every point stays
    inside: no point is within ``radius`` of the cut's vertices, and none has a winding number
    about the cut-out slab (checked). A cut with one loop around it (a fin, a flap of folded
    sheet left in an opening hole) is closed by a seam instead: the fold retracts to its root
    at once, zip_folds' work done wholesale, and the genus does not change. Cuts with other
    edges are not made; tube and seam are checked like every change. One cut a call, the
    largest. With ``reach`` below ``radius``, contacts need only that clearance from the points,
    and only cuts that keep the genus are made (a flap, a hole widening: nothing lies between
    sheets an edge apart with no point within an edge); a new hole needs ``radius``."""
    reach = radius if reach is None else min(reach, radius)
    i, j, crease = _contacts(x, topo, target, reach, cloud_tree)
    if len(i) == 0:
        return None
    nv = topo.n_vertices
    member = crease.copy()
    member[i] = member[j] = True
    e = topo.edges[member[topo.edges[:, 0]] & member[topo.edges[:, 1]]]
    graph = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(nv, nv))
    _count, piece = connected_components(graph, directed=False)
    # a cut: the patch pair (piece of i, piece of j), one piece twice when a rim joins them
    cuts, weight = np.unique(np.column_stack([piece[i], piece[j]]), axis=0, return_counts=True)
    f = topo.faces
    for k in np.argsort(-weight)[:8]:
        inside = member & np.isin(piece, cuts[k])
        loops, removed = boundary_loops(f, inside[f].all(axis=1))
        if loops is None or len(loops) not in (1, 2) or min(len(loop) for loop in loops) < 3:
            continue
        keep_v = np.ones(nv, dtype=bool)
        keep_v[np.unique(f[removed].ravel())] = False
        keep_v[np.concatenate(loops)] = True
        if reach < radius and len(loops) == 2 and _euler(f[removed]) == 2:
            continue  # a new hole (two discs cut out) only where a ball of the film's reach passes
        tube = strip(loops[0], loops[1], x) if len(loops) == 2 else seam(loops[0], x)
        if area(x, tube) > CUT_SHRINK * area(x, f[removed]):
            continue  # no real cut: the new faces would only re-triangulate a strip
        # the slab cut out (bounded by the removed faces and the tube turned inward) holds no point
        shell = np.concatenate([f[removed], tube[:, ::-1]])
        corners = x[np.unique(shell.ravel())]
        centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
        near = cloud_tree.query_ball_point(centre, 0.5 * float(np.linalg.norm(np.ptp(corners, axis=0))))
        if len(near) and (np.abs(winding_number_brute(x, shell, cloud_tree.data[near])) > 0.5).any():
            continue
        kept = np.flatnonzero(~removed)
        faces = np.concatenate([f[kept], tube])
        vertex_map = np.full(nv, -1, dtype=np.int64)
        vertex_map[keep_v] = np.arange(int(keep_v.sum()))
        faces = vertex_map[faces]
        if (faces < 0).any() or not Topology(faces, int(keep_v.sum())).manifold:
            continue
        parent = np.concatenate([kept, np.full(len(faces) - len(kept), -1, dtype=np.int64)])
        change = Change(x[keep_v], faces, parent, vertex_map, np.zeros((0, 2), dtype=np.int64))
        if len(guard.try_change(x, topo, change, np.zeros_like(x), points_move=False)) == 0:
            return change
    return None


__all__ = ["boundary_loops", "open_holes", "seam", "strip"]
