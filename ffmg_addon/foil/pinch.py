"""Lone points pinch off: the tension foil's answer to an outlier.

A point far from the rest of the cloud pulls the contracting film out into a needle: a tube
whose pressure has nothing to push against, thinner at every iteration (a soap film's tube under
outside pressure collapses), meshed with slivers and folds, and far from any point along its
length. A soap film would pinch it off (Rayleigh–Plateau); so does the foil. Where a tube's
cross-section has shrunk to a loop of three edges bounding no face (a neck) shorter than two
target edge lengths, and everything beyond the neck (the needle and its tip) encloses only
points that fit inside a regular octahedron of the target edge length, the needle is replaced by
that octahedron around them, and its root is closed (a seam, or a fan that reuses no edge that
stays); a needle that encloses no point is just cut off. The foil then has one more
component; its genus does not change.

The octahedron is held still from then on (``frozen``): a film around a single point under
outside pressure has no size to rest at, and would shrink onto the point with ever worse
triangles. It is the foil's counterpart of the small closed pieces alpha wrapping leaves around
outliers.

Checked like every change: the points the needle enclosed are exactly those inside the
octahedron and none is within the skin of it, no point is within the skin of the new triangle
at the neck, and the new faces meet no other face (``guard.try_change``).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..geometry.closest import point_triangle_distance
from ..geometry.mesh import area
from ..geometry.topology import Topology, csr_slots
from ..geometry.winding import winding_number_brute
from . import selfguard
from .holes import boundary_loops, seam
from .remesh import Change

# A neck is a loop of three edges bounding no face, shorter than this many target edge lengths.
NECK_PERIMETER = 2.0
# ... and a needle's root (where it leaves the main piece, over several necks side by side if
# it is a flattened tube there) no longer than this: its cap stays small.
RIM_PERIMETER = 3.0
# Vertices of a frozen piece: an octahedron has six.
OCTAHEDRON_VERTICES = 6
# The points inside an octahedron keep this share of its inradius from its faces.
FIT = 0.8

_OCTAHEDRON_DIRECTIONS = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])


def _octahedron_faces() -> np.ndarray:
    """The eight outward faces of the octahedron on ``_OCTAHEDRON_DIRECTIONS``."""
    faces = []
    for sx in (0, 1):
        for sy in (2, 3):
            for sz in (4, 5):
                a, b, c = sx, sy, sz
                d = _OCTAHEDRON_DIRECTIONS
                if np.dot(np.cross(d[b] - d[a], d[c] - d[a]), d[a] + d[b] + d[c]) < 0:
                    b, c = c, b
                faces.append((a, b, c))
    return np.array(faces, dtype=np.int64)


_OCTAHEDRON_FACES = _octahedron_faces()


def frozen(topo: Topology) -> np.ndarray:
    """Bool per vertex: it belongs to a pinched-off octahedron (a component of six vertices)."""
    _n, label = connected_components(topo.adjacency(), directed=False)
    size = np.bincount(label)
    return size[label] == OCTAHEDRON_VERTICES


def _necks(x: np.ndarray, topo: Topology, target: float) -> np.ndarray:
    """N×3 vertex loops of three edges that bound no face, with a perimeter below NECK_PERIMETER
    target edge lengths."""
    e = topo.edges
    length = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    short = np.flatnonzero(length < target)
    if len(short) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    a, b = e[short, 0], e[short, 1]
    # the neighbours c of a that are neighbours of b too, other than the edge's two opposite corners
    c = topo.vv[csr_slots(topo.vv_ptr, a)]
    own = np.repeat(np.arange(len(a)), topo.degree[a])
    opp = topo.edge_opposite[short]
    third = (topo.find_edges(np.repeat(b, topo.degree[a]), c) >= 0) & (c != b[own])
    third &= (c != opp[own, 0]) & (c != opp[own, 1])
    loops = np.sort(np.column_stack([a[own[third]], b[own[third]], c[third]]), axis=1)
    if len(loops) == 0:
        return loops
    loops = np.unique(loops, axis=0)
    p = x[loops]
    perimeter = sum(np.linalg.norm(p[:, k] - p[:, (k + 1) % 3], axis=1) for k in range(3))
    return loops[perimeter < NECK_PERIMETER * target]


def _side_faces(topo: Topology, loops: np.ndarray) -> np.ndarray:
    """N×2 face per loop: the face using the loop's directed edge (l0 → l1), and its twin's."""
    e0 = topo.find_edges(loops[:, 0], loops[:, 1])
    forward = topo.edges[e0, 0] == loops[:, 0]
    ef = topo.edge_faces[e0]
    return np.where(forward[:, None], ef, ef[:, ::-1])


def _octahedron(centre: np.ndarray, target: float) -> np.ndarray:
    return centre + (target / np.sqrt(2.0)) * _OCTAHEDRON_DIRECTIONS


def pinch_off(x: np.ndarray, topo: Topology, target: float, cloud_tree, skin: float, guard) -> Change | None:
    """Cut off every needle beyond a neck (see the module notes): replaced by an octahedron
    around the points it encloses, or by nothing if it encloses none; None if there is no
    needle or none passes its checks."""
    loops = _necks(x, topo, target)
    if len(loops) == 0:
        return None
    nf = topo.n_faces
    f = topo.faces
    # the surface cut along every neck falls into pieces; a needle is what is left of the foil
    # beyond its biggest piece once that is taken away (a needle's root may be a flattened
    # tube, its faces reached from the main piece over several necks side by side)
    ring_edges = np.concatenate([topo.find_edges(loops[:, k], loops[:, (k + 1) % 3]) for k in range(3)])
    joined = np.ones(topo.n_edges, dtype=bool)
    joined[ring_edges] = False
    ef = topo.edge_faces[joined]
    face_graph = coo_matrix((np.ones(len(ef)), (ef[:, 0], ef[:, 1])), shape=(nf, nf))
    _n, piece = connected_components(face_graph, directed=False)
    main = np.argmax(np.bincount(piece))
    sides = piece[_side_faces(topo, loops)]
    sides = sides[(sides != main).all(axis=1)]
    n_pieces = int(piece.max()) + 1
    graph = coo_matrix((np.ones(len(sides)), (sides[:, 0], sides[:, 1])), shape=(n_pieces, n_pieces))
    _m, group = connected_components(graph, directed=False)
    # only what hangs from the main piece (not the octahedra, pieces of their own)
    _c, component = connected_components(topo.adjacency(), directed=False)
    attached = component[f[:, 0]] == component[f[np.argmax(piece == main), 0]]
    needle_of = np.where((piece == main) | ~attached, -1, group[piece])
    cuts = []
    for g in np.unique(needle_of[needle_of >= 0]):
        needle = needle_of == g
        rims, removed = boundary_loops(f, needle)
        if rims is None or len(rims) != 1 or not np.array_equal(removed, needle):
            continue
        rim = rims[0]
        if np.linalg.norm(x[rim] - x[np.roll(rim, 1)], axis=1).sum() > RIM_PERIMETER * target:
            continue
        cap = _cap(rim, x, topo, needle)
        if cap is None:
            continue
        if area(x, f[needle]) <= area(x, cap):
            continue
        # the needle closed by the cap turned to face it
        held = _held_points(x, np.concatenate([f[needle], cap[:, ::-1]]), cloud_tree, skin)
        centre = None if len(held) == 0 else _fit(held, target, cloud_tree, skin)
        if len(held) and centre is None:
            continue
        if not all(_clear_of_points(x[t], target, cloud_tree, skin) for t in cap):
            continue
        cuts.append((np.flatnonzero(needle), rim, cap, centre))
    for _attempt in range(3):
        if not cuts:
            return None
        change, owner = _replace(x, topo, cuts, target)
        if change is None:
            return None
        new_topo = Topology(change.faces, len(change.vertices))
        if not new_topo.manifold:
            return None
        # the new faces meet no other face (checked here: an octahedron's vertices are all new,
        # so the guard could not say which cut failed), and the guard's own checks pass
        crossed = selfguard.crossing_pairs(change.vertices, new_topo, np.flatnonzero(owner >= 0), skin)
        blamed = np.zeros(len(cuts), dtype=bool)
        blamed[owner[crossed][owner[crossed] >= 0]] = True
        if not blamed.any():
            bad = np.zeros(topo.n_vertices, dtype=bool)
            bad[guard.try_change(x, topo, change, np.zeros_like(x), points_move=False)] = True
            blamed = np.array([bad[rim].any() for _faces, rim, _cap, _c in cuts])
            if not blamed.any():
                return change
        cuts = [c for c, b in zip(cuts, blamed, strict=True) if not b]
    return None


def _cap(rim: np.ndarray, x: np.ndarray, topo: Topology, needle: np.ndarray) -> np.ndarray | None:
    """Triangles closing ``rim`` (in its direction) whose edges across it are not edges of the
    foil that stay (faces outside ``needle``: one would then be used three times, as where a
    flattened tube's root is crossed by the necks beside each other): the seam, else the fan of least area from a rim
    vertex; None if every one crosses an edge."""
    n = len(rim)
    fans = [np.column_stack([np.full(n - 2, rim[i]), np.roll(rim, -i)[1:-1], np.roll(rim, -i)[2:]]) for i in range(n)]
    fans.sort(key=lambda fan: area(x, fan))
    for cap in [seam(rim, x), *fans]:
        across = np.concatenate([cap[:, [0, 1]], cap[:, [1, 2]], cap[:, [2, 0]]])
        across = np.unique(np.sort(across, axis=1), axis=0)
        found = topo.find_edges(across[:, 0], across[:, 1])
        on_rim = np.isin(found, topo.find_edges(rim, np.roll(rim, -1)))
        kept = found[~on_rim]
        kept = kept[kept >= 0]
        if not (~needle[topo.edge_faces[kept]]).any():
            return cap
    return None


def _held_points(x, shell, cloud_tree, skin) -> np.ndarray:
    """The cloud's points inside the closed ``shell`` (winding number), M×3."""
    corners = x[np.unique(shell.ravel())]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    near = cloud_tree.query_ball_point(0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo)) + skin)
    q = cloud_tree.data[np.asarray(near, dtype=np.int64)]
    if len(q) == 0:
        return q
    return q[np.abs(winding_number_brute(x, shell, q)) > 0.5]


def _fit(held, target, cloud_tree, skin):
    """The centre of the octahedron that holds exactly the points ``held``, with room to spare;
    None if they do not fit."""
    centre = 0.5 * (held.min(axis=0) + held.max(axis=0))
    radius = target / np.sqrt(2.0)
    inradius = radius / np.sqrt(3.0)
    if np.linalg.norm(held - centre, axis=1).max() > (1.0 - FIT) * inradius:
        return None
    # no other point of the cloud inside or on the octahedron: it would be enclosed twice
    around = cloud_tree.data[cloud_tree.query_ball_point(centre, radius + skin)]
    if (np.abs(around - centre).sum(axis=1) < radius + 2.0 * skin).sum() != len(held):
        return None
    return centre


def _clear_of_points(corners, target, cloud_tree, skin) -> bool:
    """No point of the cloud within the skin of the triangle ``corners``."""
    near = cloud_tree.query_ball_point(corners.mean(axis=0), target)
    if not near:
        return True
    q = cloud_tree.data[near]
    d, _ = point_triangle_distance(q, *(np.repeat(c[None], len(q), axis=0) for c in corners))
    return bool(d.min() > skin)


def _replace(x, topo, cuts, target):
    """The change that makes ``cuts`` (needle faces, its rim, the cap's triangles, octahedron
    centre or None), and the cut each of its faces is new for (-1 for kept faces)."""
    nv = topo.n_vertices
    keep_face = np.ones(topo.n_faces, dtype=bool)
    gone = np.zeros(nv, dtype=bool)
    for faces, rim, _cap, _centre in cuts:
        keep_face[faces] = False
        gone[topo.faces[faces].ravel()] = True
        gone[rim] = False
    kept = np.flatnonzero(keep_face)
    n_kept = nv - int(gone.sum())
    vertex_map = np.full(nv, -1, dtype=np.int64)
    vertex_map[~gone] = np.arange(n_kept)
    centres = [(i, c) for i, (_f, _r, _cap, c) in enumerate(cuts) if c is not None]
    caps = [vertex_map[cap] for _f, _r, cap, _c in cuts]
    octahedra = [_OCTAHEDRON_FACES + n_kept + 6 * k for k in range(len(centres))]
    faces = np.concatenate([vertex_map[topo.faces[kept]], *caps, *octahedra])
    if (faces < 0).any():
        return None, None
    vertices = np.concatenate([x[~gone], *(_octahedron(c, target) for _i, c in centres)])
    owner = np.concatenate(
        [
            np.full(len(kept), -1),
            *(np.full(len(cap), i) for i, cap in enumerate(caps)),
            *(np.full(8, i) for i, _c in centres),
        ]
    ).astype(np.int64)
    parent = np.concatenate([kept, np.full(len(faces) - len(kept), -1, dtype=np.int64)])
    return Change(vertices, faces, parent, vertex_map, np.zeros((0, 2), dtype=np.int64)), owner


__all__ = ["frozen", "pinch_off"]
