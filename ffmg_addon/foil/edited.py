"""A foil on a mesh it did not make: the user's edit of a foil, or a closed mesh to start from.

Step Foil continues from the foil's mesh as it stands, and Run Foil can start from any closed
mesh around the cloud. The guards keep the three promises only if the foil starts with them, so a
given mesh is checked first (``check_mesh``: every cloud point inside or on it by generalized
winding number, a closed consistently oriented 2-manifold with every vertex on a face and no face
without area, no two faces meeting where they should not: anywhere if they share no vertex,
beyond the edge or vertex they share if they do) and refused with ``MeshRefused``,
whose message says which promise fails and where.

A stored run is carried onto an edited mesh (``initial.continue_from``): a vertex that is where a
stored vertex was is that vertex, and keeps its state (snapped onto its point, fixed, its motion);
a vertex the edit moved or made starts free, at rest, unless it sits on a cloud point (within
float32 rounding), where it is snapped. An edge keeps its rest length when it joins two kept
vertices that an edge joined before; an edge the edit made or moved starts at its edited length.

Arrays in, arrays out; the state itself is built in ``initial``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import (
    FaceIndex,
    adjacent_intersections,
    closest_points_on_mesh,
    crossing_face_pairs,
    enclosed,
    intersecting_pairs_between,
    manifold_report,
    points_near_surface,
    winding_number_brute,
)
from ..geometry.mesh import edge_face_counts, is_consistently_oriented
from .mesh import FoilError, edge_topology

# "On the surface" for a mesh that came through Blender: within this fraction of the largest
# coordinate (about eight float32 ulps), as Validate Foil counts it. Points the foil snapped
# onto are its vertices up to that rounding.
ON_SURFACE_REL = 1e-6
# A stored vertex is the edited mesh's vertex when they are within this fraction of the largest
# coordinate: the key holds the stored position rounded to float32 (half an ulp is 2^-25).
SAME_POSITION_REL = 2.0**-21
# Below this many point–face pairs, winding numbers are summed over every face (no tree to build).
BRUTE_PAIRS = 2e7
# Faces smaller than this (relative to the squared largest coordinate) have no area.
MIN_AREA_REL = 1e-14
# Defaults of the motion a vertex the edit moved or made starts with (see state.MOTION): no
# last step, undamped, no halvings, no refused snaps, a cold implicit solve.
FRESH_MOTION = {"damping": 1.0}
# Motion that is not per vertex, or is cheap to recompute: dropped on an edit.
DROPPED_MOTION = ("local_centres", "local_age")


class MeshRefused(FoilError):
    """A mesh the foil cannot continue or start from; ``check`` says why and where."""

    def __init__(self, check: MeshCheck):
        super().__init__(check.message())
        self.check = check


class MeshCheck:
    """The three promises on a mesh (cloud coordinates): what fails, with a place for each."""

    def __init__(self, what: str):
        self.what = what
        self.outside = np.zeros(0, dtype=np.int64)  # indices of the cloud points not enclosed
        self.problems = []  # (sentence, where: a 3-vector or None)

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, sentence: str, where=None) -> None:
        self.problems.append((sentence, None if where is None else np.asarray(where, dtype=float)))

    def message(self) -> str:
        parts = []
        for sentence, where in self.problems:
            parts.append(sentence if where is None else f"{sentence} at {_fmt(where)}")
        text = "; ".join(parts)
        return text[:1].upper() + text[1:]


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in p) + ")"


def _count(n: int, one: str, many: str) -> str:
    """'1 vertex is', '3 vertices are'."""
    return f"{n} {one if n == 1 else many}"


def outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces wound so that the enclosed volume is positive (all flipped if it is not)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    vol = np.einsum("ij,ij->", a - a.mean(axis=0), np.cross(b - a, c - a)) / 6.0
    return faces if vol >= 0 else faces[:, ::-1].copy()


def compact(vertices: np.ndarray, faces: np.ndarray):
    """Drop the vertices on no face: (vertices, faces renumbered)."""
    used = np.unique(faces)
    if len(used) == len(vertices):
        return vertices, faces
    index = np.full(len(vertices), -1, dtype=np.int64)
    index[used] = np.arange(len(used))
    return vertices[used], index[faces]


def read_mesh(initial) -> tuple[np.ndarray, np.ndarray]:
    """A caller's closed mesh (vertices V×3, triangles F×3) as float64 vertices on some face and
    outward triangles; FoilError if it is not a pair of such arrays. The promises are not
    checked here (``require``)."""
    try:
        v = np.asarray(initial[0], dtype=np.float64).reshape(-1, 3)
        f = np.asarray(initial[1], dtype=np.int64).reshape(-1, 3)
    except (TypeError, ValueError, IndexError) as exc:
        raise FoilError(f"The start mesh must be (vertices V×3, triangles F×3) ({exc})") from None
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise FoilError("The start mesh's triangles name vertices it does not have")
    v, f = compact(v, f) if len(f) else (v, f)
    if len(f) and np.isfinite(v).all():
        f = outward(v, f)
    return v, f


def check_mesh(vertices, faces, points, what: str = "the mesh", changed=None, near=None) -> MeshCheck:
    """The promises on a triangle mesh (V×3, F×3 outward) around ``points`` (N×3), all in the
    cloud's coordinates. Topology first; enclosure and self-intersection only on a mesh that is
    closed and finite (the winding number of a mesh with holes says little).

    For an edit of a mesh that kept the promises (see ``changed_region``): ``changed`` (bool per
    face) limits the intersection test to pairs with a changed face, ``near`` (bool per point)
    the enclosure test to the points that may have changed sides."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = np.asarray(points, dtype=np.float64)
    check = MeshCheck(what)
    if len(f) < 4 or len(v) < 4:
        check.add(f"{what} is not a closed surface: it has {_count(len(f), 'triangle', 'triangles')}")
        return check
    if f.min() < 0 or f.max() >= len(v):
        check.add(f"the faces of {what} name vertices it does not have")
        return check
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        check.add(f"{_count(int(bad.sum()), 'vertex has', 'vertices have')} NaN or infinite coordinates ({what})")
        return check
    loose = np.setdiff1d(np.arange(len(v)), f.ravel())
    if len(loose):
        check.add(f"{_count(len(loose), 'vertex is', 'vertices are')} on no face of {what} (delete loose)", v[loose[0]])
    rep = manifold_report(f)
    edges, counts = edge_face_counts(f)
    for n, mask, sentence in (
        (rep["boundary_edges"], counts == 1, ("edge borders", "edges border", "a hole (fill it)")),
        (rep["nonmanifold_edges"], counts > 2, ("edge is", "edges are", "on three or more faces")),
    ):
        if n:
            e = edges[np.flatnonzero(mask)[0]]
            check.add(f"{what} is not closed: {_count(n, *sentence[:2])} {sentence[2]}", v[e].mean(axis=0))
    n = rep["nonmanifold_vertices"]
    if n:
        check.add(f"{what} is not a manifold: {_count(n, 'vertex joins', 'vertices join')} faces meeting only there")
    n = rep["degenerate_faces"]
    if n:
        check.add(f"{_count(n, 'face', 'faces')} of {what} {'repeats' if n == 1 else 'repeat'} a vertex")
    scale = max(float(np.abs(np.concatenate([v, p])).max()), 1e-300)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flat = np.flatnonzero(0.5 * np.linalg.norm(cross, axis=1) <= MIN_AREA_REL * scale**2)
    if len(flat):
        n = len(flat)
        check.add(
            f"{_count(n, 'face', 'faces')} of {what} {'has' if n == 1 else 'have'} no area", v[f[flat[0]]].mean(axis=0)
        )
    if not check.ok:
        return check
    if not is_consistently_oriented(f):
        check.add(f"the faces of {what} are not consistently oriented (recalculate its normals)")
        return check
    index = FaceIndex(v, f)  # one broad phase for both tests
    if changed is None:
        pairs = crossing_face_pairs(v, f, index=index)
    else:
        pairs = np.concatenate([intersecting_pairs_between(v, f, changed, index=index), _folds(v, f, changed)])
        pairs = np.unique(np.sort(pairs, axis=1), axis=0)  # a pair of two changed faces is found twice
    if len(pairs):
        where = v[f[pairs[0, 0]]].mean(axis=0)
        check.add(f"{what} intersects itself: {_count(len(pairs), 'pair', 'pairs')} of faces cross", where)
    test = np.arange(len(p)) if near is None else np.flatnonzero(near)
    out = test[~_enclosed(v, f, p[test], ON_SURFACE_REL * scale, index)]
    if len(out):
        check.outside = out
        d, _, _ = closest_points_on_mesh(v, f, p[out])
        far = int(np.argmax(d))
        n = len(out)
        check.add(
            f"{_count(n, 'point', 'points')} of the cloud {'is' if n == 1 else 'are'} outside {what}; "
            f"the farthest out, {d[far]:.3g} from it, is",
            p[out[far]],
        )
    return check


def _folds(v, f, changed) -> np.ndarray:
    """The pairs of faces sharing a vertex, one of them changed, that meet beyond what they share
    (``adjacent_intersections`` on the changed faces and those around them)."""
    touched = np.zeros(len(v), dtype=bool)
    touched[f[changed].ravel()] = True
    around = np.flatnonzero(touched[f].any(axis=1))
    pairs = around[adjacent_intersections(v, f[around])]
    return pairs[np.asarray(changed)[pairs].any(axis=1)] if len(pairs) else np.zeros((0, 2), np.int64)


def _enclosed(v, f, p, tol: float, index) -> np.ndarray:
    """geometry.enclosed, but for a few points (an edit's) the exact sum over every face: for a
    few points, building the fast winding number's tree over a large foil costs far more."""
    if len(p) * len(f) > BRUTE_PAIRS:
        return enclosed(v, f, p, on_surface_tol=tol, index=index)
    on = points_near_surface(v, f, p, tol, index=index)
    return on | (winding_number_brute(v, f, p) > 0.5)


def require(vertices, faces, points, what: str, changed=None, near=None) -> None:
    """Raise MeshRefused unless the mesh keeps the three promises around the points."""
    check = check_mesh(vertices, faces, points, what, changed, near)
    if not check.ok:
        raise MeshRefused(check)


def changed_region(vertices, faces, same, stored_vertices, stored_faces, points):
    """(changed faces, points near them) of an edit: the faces (bool, F) that are not a stored
    face on the same vertices, and the points (bool, N) in the box around them and the stored
    faces they replace. Both meshes in cloud coordinates, kept vertices at their stored positions.

    Why that is all an edit needs checked when the stored foil kept the promises: two unchanged
    faces are stored faces, which did not intersect. The edited mesh less the stored one is the
    changed faces less the replaced ones, a closed surface (both meshes are closed and share the
    rest), so a point's winding number changes by that surface's, which is 0 outside its box."""
    f = np.asarray(faces, dtype=np.int64)
    g = np.asarray(stored_faces, dtype=np.int64)
    n = np.int64(max(len(stored_vertices), 1))
    if float(n) ** 3 >= 2.0**62:  # keys would overflow: check everything
        return np.ones(len(f), dtype=bool), np.ones(len(points), dtype=bool)
    mapped = np.where((same[f] >= 0).all(axis=1)[:, None], same[f], -1)

    def keys(tri):
        c = _rotated(tri)
        return (c[:, 0] * n + c[:, 1]) * n + c[:, 2]

    new_keys, old_keys = keys(mapped), keys(g)
    changed = (mapped < 0).any(axis=1) | ~np.isin(new_keys, old_keys)
    replaced = ~np.isin(old_keys, new_keys[~changed])
    corners = np.concatenate([vertices[f[changed]].reshape(-1, 3), stored_vertices[g[replaced]].reshape(-1, 3)])
    if len(corners) == 0:
        return changed, np.zeros(len(points), dtype=bool)
    tol = ON_SURFACE_REL * max(float(np.abs(corners).max()), float(np.abs(points).max()))
    lo, hi = corners.min(axis=0) - tol, corners.max(axis=0) + tol
    return changed, ((points >= lo) & (points <= hi)).all(axis=1)


def _tolerance(*arrays) -> float:
    big = max(float(np.abs(a).max()) if len(a) else 0.0 for a in arrays)
    return SAME_POSITION_REL * max(big, 1e-30)


def _rotated(faces: np.ndarray) -> np.ndarray:
    """Each triangle rotated to start at its smallest index (its winding kept)."""
    f = np.asarray(faces, dtype=np.int64)
    k = np.argmin(f, axis=1)
    return np.stack([f[np.arange(len(f)), (k + i) % 3] for i in range(3)], axis=1)


def _canonical(faces: np.ndarray) -> np.ndarray:
    """The triangles rotated (``_rotated``), rows sorted."""
    rot = _rotated(faces)
    return rot[np.lexsort(rot.T[::-1])]


def differs(stored_vertices, stored_faces, vertices, faces) -> bool:
    """Whether a mesh read back from Blender (V×3, F×3, cloud coordinates) is not the stored foil:
    other triangles, or a vertex away from its stored position by more than float32 rounding."""
    if len(vertices) != len(stored_vertices) or len(faces) != len(stored_faces):
        return True
    tol = _tolerance(stored_vertices)
    if (np.abs(np.asarray(vertices) - stored_vertices) > tol).any():
        return True
    # the triangles as stored (the usual case, cheap), else the same set in another order
    return not np.array_equal(faces, stored_faces) and not np.array_equal(_canonical(faces), _canonical(stored_faces))


def match_vertices(vertices, stored) -> np.ndarray:
    """Per vertex of the edited mesh, the stored vertex at its position (-1: moved or new). A
    stored vertex two edited vertices sit on is neither's (the edit duplicated it)."""
    if len(stored) == 0 or len(vertices) == 0:
        return np.full(len(vertices), -1, dtype=np.int64)
    d, j = cKDTree(stored).query(vertices, distance_upper_bound=_tolerance(stored, vertices))
    j = np.where(np.isfinite(d), j, -1).astype(np.int64)
    hits = np.bincount(j[j >= 0], minlength=len(stored))
    j[j >= 0] = np.where(hits[j[j >= 0]] == 1, j[j >= 0], -1)
    return j


def snap_onto_points(x, q, candidates, claimed, tol: float):
    """(vertices, points): the ``candidates`` within ``tol`` of a cloud point (``q``, normalised)
    that no vertex holds (``claimed``), one vertex per point, the closest. A mesh that came
    through Blender has its vertices on points only up to float32 rounding (an earlier foil's
    snapped ones, a vertex the user snapped onto the cloud): put back on their points and held
    there, they are on the surface exactly, as the guards count it."""
    candidates = np.asarray(candidates, dtype=np.int64)
    if len(candidates) == 0 or len(q) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    d, j = cKDTree(q).query(x[candidates], distance_upper_bound=tol)
    ok = np.isfinite(d)
    v, pt, d = candidates[ok], j[ok], d[ok]
    free = ~claimed[pt]
    v, pt, d = v[free], pt[free], d[free]
    order = np.lexsort((d, pt))
    v, pt = v[order], pt[order]
    first = np.concatenate([[True], pt[1:] != pt[:-1]]) if len(pt) else np.zeros(0, dtype=bool)
    return v[first], pt[first]


def carried_rest(faces, n_vertices, x, same, stored_faces, n_stored, stored_rest) -> np.ndarray:
    """Rest lengths of the edges of ``faces`` (edge_topology order): a stored edge's between two
    kept vertices (``same``: their stored indices), else the edge's length in ``x``."""
    e, _ = edge_topology(faces, n_vertices)
    rest = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    old, _ = edge_topology(stored_faces, n_stored)
    a, b = same[e[:, 0]], same[e[:, 1]]
    kept = (a >= 0) & (b >= 0)
    key = np.minimum(a, b) * np.int64(n_stored) + np.maximum(a, b)
    old_key = old[:, 0] * np.int64(n_stored) + old[:, 1]  # sorted: edge_topology's order
    pos = np.minimum(np.searchsorted(old_key, key), len(old_key) - 1)
    hit = kept & (old_key[pos] == key)
    rest[hit] = stored_rest[pos[hit]]
    return rest


def carried_motion(motion: dict, same: np.ndarray, n_stored: int) -> dict:
    """The stored run's per-vertex motion on the edited mesh: kept vertices' rows taken over,
    the others fresh (FRESH_MOTION, else zeros). The implicit solve's guess is held 3×V."""
    out = {}
    kept = same >= 0
    for name, values in motion.items():
        if name in DROPPED_MOTION:
            continue
        values = np.asarray(values)
        axis = 1 if name == "solver_guess" else 0
        if values.ndim == 0 or values.shape[axis] != n_stored:
            continue  # stale already (its users rebuild it)
        rows = np.moveaxis(values, axis, 0)
        new = np.full((len(same),) + rows.shape[1:], FRESH_MOTION.get(name, 0), dtype=values.dtype)
        new[kept] = rows[same[kept]]
        out[name] = np.moveaxis(new, 0, axis)
    return out


__all__ = [
    "MeshCheck",
    "MeshRefused",
    "carried_motion",
    "carried_rest",
    "changed_region",
    "check_mesh",
    "compact",
    "differs",
    "match_vertices",
    "outward",
    "require",
    "snap_onto_points",
]
