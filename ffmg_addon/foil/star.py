"""The star guard: the foil's three promises, kept exactly and cheaply, while it stays star-shaped.

The foil starts as the convex hull, which is star-shaped from any interior point; the paper's
default pressure (GLOBAL_COM) pulls every vertex toward one such point, the cloud's centre of mass
c. The star guard keeps the foil star-shaped from c, and that single property carries all three
promises with checks that cost O(faces + points) per iteration and no proximity search:

* **No self-intersection, closed manifold.** Let π(x) = (x − c)/|x − c| project the foil onto the
  unit sphere. If every face (a, b, e) is positively oriented seen from c,
  det(a − c, b − c, e − c) > 0, π maps each face one-to-one onto a spherical triangle, preserving
  orientation. The degree of π is 1 on the convex hull and cannot change while the moving foil
  never meets c (homotopy invariance). A degree-1 map whose every face is positive covers each
  direction exactly once, so π is a bijection: the foil is the boundary of a star-shaped solid,
  and two faces meet only along the edges and vertices they share. Topology never changes, so the
  foil stays a closed, consistently oriented 2-manifold.
* **The foil never meets c during a step** if each vertex moves less than the distance from c to
  the planes of its faces (a face's points move no more than its vertices; the plane distance
  det/|n| is a lower bound of the distance to the face).
* **Enclosure.** Every cloud point p lies in the cone (from c) of exactly one face f = (a, b, e),
  p − c = βa(a − c) + βb(b − c) + βe(e − c) with β ≥ 0, and p is inside or on the foil iff
  Σβ ≤ 1, i.e. n_f·(p − a) ≤ 0 with n_f the face normal. Points are located by walking across
  the edge with the most negative β from the face they were in at the last iteration.

A proposed move that breaks a check is shrunk at the offending vertices (halved, then held), so
every accepted iteration satisfies all three. Margins are in units of the float32 rounding of the
cloud's own coordinates, so the promises survive Blender storing the foil in float32.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# Safety factor on the float32 noise for the orientation and enclosure margins.
FLOAT32_SAFETY = 8.0
# Steps of the point-location walk before a point is located by a search over nearby faces.
WALK_STEPS = 24
# Further steps of the stochastic walk for the points the first walk left (see StarGuard._walk).
STOCHASTIC_STEPS = 96
# Rounds of halving offending vertices, then of holding them, before a whole move is rejected
# (holding a vertex can upset a neighbouring face, so a few rounds may chain; each is local).
HALVINGS = 3
ROUNDS = 64
# Above this fraction of the faces, a check recomputes every face rather than the rows it needs.
FULL_UPDATE_FRACTION = 0.6


def float32_noise(centre: np.ndarray, half: np.ndarray) -> float:
    """Largest displacement, in normalised units, that rounding the cloud-coordinate vertices to
    float32 can cause (half an ulp of the largest coordinate, over the smallest axis scale)."""
    big = float(np.max(np.abs(centre) + np.abs(half)))
    return 2.0**-24 * big / float(np.min(half)) * np.sqrt(3.0)


def _unit(v):
    return v / np.maximum(np.sqrt(np.einsum("ij,ij->i", v, v)), 1e-300)[:, None]


def face_neighbours(face_edge: np.ndarray) -> np.ndarray:
    """(F, 3): the face across edge k of face f (edge k joins corners k and k+1)."""
    fe = face_edge.ravel()
    order = np.argsort(fe, kind="stable")
    if len(fe) % 2 or not np.all(fe[order[0::2]] == fe[order[1::2]]):
        raise ValueError("every edge must be shared by exactly two faces")
    slot_a, slot_b = order[0::2], order[1::2]
    other = np.empty(len(fe), dtype=np.int64)
    other[slot_a] = slot_b // 3
    other[slot_b] = slot_a // 3
    return other.reshape(-1, 3)


class Frame:
    """Per-face quantities of a foil seen from c: the corner vector A = a − c, the three cone
    normals (B×E, E×A, A×B), the face normal n (their sum, = (b − a)×(e − a)), det = A·(B×E),
    Σ|cone normals| and the plane distance det/|n|. Rows can be recomputed in place.

    Arrays are component-major (A is 3×F, cones 3×3×F: cone k, component j, face), so every
    arithmetic step runs over contiguous rows of F numbers."""

    def __init__(self, x: np.ndarray, faces: np.ndarray, c: np.ndarray):
        nf = len(faces)
        self.A = np.empty((3, nf))
        self.mid = np.empty((3, nf))
        self.cones = np.empty((3, 3, nf))
        self.normal = np.empty((3, nf))
        self.det = np.empty(nf)
        self.norm_n = np.empty(nf)
        self.cone_norms = np.empty(nf)
        self.plane_distance = np.empty(nf)
        self.update(x, faces, c, slice(None))

    def update(self, x, faces, c, rows) -> None:
        """Recompute the rows (faces[rows]) at positions x."""
        f = faces[rows]
        if len(f) > len(x):  # many rows: shift every vertex once, gather from a 3×V copy
            xt = np.ascontiguousarray((x - c).T)
            ft = np.ascontiguousarray(f.T)
            A, B, E = (np.take(xt, ft[k], axis=1) for k in range(3))
        else:  # a few rows (a check's later rounds): shift only their corners
            g = np.ascontiguousarray((np.take(x, f, axis=0) - c).transpose(1, 2, 0))
            A, B, E = g[0], g[1], g[2]
        cones = np.empty((3, 3, len(f)))
        for k, (u, v) in enumerate(((B, E), (E, A), (A, B))):
            np.multiply(u[1], v[2], out=cones[k, 0])
            cones[k, 0] -= u[2] * v[1]
            np.multiply(u[2], v[0], out=cones[k, 1])
            cones[k, 1] -= u[0] * v[2]
            np.multiply(u[0], v[1], out=cones[k, 2])
            cones[k, 2] -= u[1] * v[0]
        normal = cones[0] + cones[1] + cones[2]
        det = A[0] * cones[0, 0] + A[1] * cones[0, 1] + A[2] * cones[0, 2]
        norm_n = np.sqrt(normal[0] ** 2 + normal[1] ** 2 + normal[2] ** 2)
        sq = cones * cones
        cone_norms = np.sqrt(sq[:, 0] + sq[:, 1] + sq[:, 2]).sum(axis=0)
        self.A[:, rows] = A
        self.mid[:, rows] = A + B + E
        self.cones[:, :, rows] = cones
        self.normal[:, rows] = normal
        self.det[rows] = det
        self.norm_n[rows] = norm_n
        self.cone_norms[rows] = cone_norms
        self.plane_distance[rows] = det / np.maximum(norm_n, 1e-300)

    def cone_coords(self, f: np.ndarray, P: np.ndarray) -> np.ndarray:
        """(m, 3): P·(cone normal k) of each point P (relative to c) in its face f, un-normalised
        (divide by det for the cone coordinates β)."""
        return np.einsum("kjm,mj->mk", np.take(self.cones, f, axis=2), P)

    def min_corner_sine(self, radii: np.ndarray) -> np.ndarray:
        """Per face, the smallest sine of the angle between a corner's ray from c and the plane
        through c and the opposite edge: det / (|cone normal k|·|corner k − c|), radii (3, F)
        the corners' distances from c (0 for faces not positively oriented)."""
        norms = np.sqrt((self.cones * self.cones).sum(axis=1))  # cone k is opposite corner k
        return np.maximum(self.det, 0.0) / np.maximum((norms * radii).max(axis=0), 1e-300)

    def directions(self) -> np.ndarray:
        """Unit directions from c to the face centroids."""
        return _unit(self.mid.T)

    def oriented(self, noise: float, rows=slice(None)) -> np.ndarray:
        """Faces positively oriented from c with a margin that float32 rounding of the vertices
        (each by up to ``noise``) cannot overturn: det > safety·noise·Σ|cone normals|."""
        return self.det[rows] > FLOAT32_SAFETY * noise * self.cone_norms[rows] + 1e-300

    def inside_distance(self, f: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Distance of the points P (relative to c) inside the plane of their faces f (negative:
        outside)."""
        n = np.take(self.normal, f, axis=1)
        return (np.einsum("jm,jm->m", np.take(self.A, f, axis=1), n) - np.einsum("mj,jm->m", P, n)) / np.maximum(
            self.norm_n[f], 1e-300
        )

    @property
    def volume(self) -> float:
        return float(self.det.sum() / 6.0)

    @property
    def area(self) -> float:
        return float(self.norm_n.sum() / 2.0)


class StarGuard:
    """Point locations and margins for one foil topology (rebuilt when the topology changes)."""

    def __init__(self, x, faces, face_edge, c, points, ignore, noise, frame=None, hint=None):
        """``frame``: the Frame of (x, faces) from c if already made; ``hint``: a guess of each
        point's face (after a refinement, a piece of its old face), walked on from there."""
        self.faces = faces
        self.c = np.asarray(c, dtype=float)
        self.nbr = face_neighbours(face_edge)
        self.P = points - self.c
        self.ignore = ignore  # points the foil passes through (snapped onto a fixed vertex)
        self.targets = None  # during a snapping trial: per point, the vertex snapping onto it
        self.noise = float(noise)
        self.margin = FLOAT32_SAFETY * self.noise
        self._rng = np.random.default_rng(0)  # the stochastic walk's choices (reproducible runs)
        self.frame = Frame(x, faces, self.c) if frame is None else frame
        if hint is None:
            self.pf = self._locate_global(self.frame, np.arange(len(self.P)))
        else:
            self.pf = self._locate_from(self.frame, np.array(hint, dtype=np.int64))
        self.slack = self.frame.inside_distance(self.pf, self.P)

    # -- validity of a configuration
    def valid_start(self) -> bool:
        ok = self.frame.oriented(self.noise).all()
        check = ~self.ignore
        return bool(ok and (self.slack[check] >= 0.0).all())

    def step_limit(self, vf_ptr, vf) -> np.ndarray:
        """Per vertex, how far it may move in one step without any of its faces meeting c."""
        h = np.maximum(self.frame.plane_distance, 0.0)
        return 0.9 * np.minimum.reduceat(h[vf], vf_ptr[:-1])

    def _cone_coords(self, frame: Frame, f, P):
        return frame.cone_coords(f, P)

    def _walk(self, frame: Frame, pf, idx):
        """Move the points idx to the faces whose cones hold them; returns the unresolved ones.

        Each step crosses the edge of the most negative cone coordinate. On a triangulation far
        from Delaunay (the foil's slivers) that walk can go round in a cycle, so the points it
        leaves walk on stochastically: across a negative edge chosen at random, a walk that ends
        with probability 1 (Devillers, Pion and Teillaud, "Walking in a triangulation", 2002)."""
        todo = idx
        for step in range(WALK_STEPS + STOCHASTIC_STEPS):
            if len(todo) == 0:
                break
            f = pf[todo]
            P = np.take(self.P, todo, axis=0)
            beta = self._cone_coords(frame, f, P)
            tol = 1e-12 * np.sqrt(np.einsum("ij,ij->i", P, P)) * frame.cone_norms[f]
            if step < WALK_STEPS:
                k = np.argmin(beta, axis=1)
                out = beta[np.arange(len(todo)), k] < -tol
            else:
                negative = beta < -tol[:, None]
                out = negative.any(axis=1)
                k = np.argmax(negative * self._rng.random(negative.shape), axis=1)
            todo, f, k = todo[out], f[out], k[out]
            pf[todo] = self.nbr[f, (k + 1) % 3]
        return todo

    def _locate_global(self, frame: Frame, idx):
        """Locate points from scratch: start each walk at the face whose centroid direction is
        nearest the point's, and search the nearby faces for the few the walk misses."""
        pf = np.zeros(len(self.P), dtype=np.int64)
        if len(idx) == 0:
            return pf
        tree = cKDTree(frame.directions())
        _, pf[idx] = tree.query(_unit(self.P[idx]))
        left = self._walk(frame, pf, idx)
        if len(left):
            left = self._search(frame, pf, left, tree)
        if len(left):
            raise RuntimeError(f"{len(left)} cloud points could not be located in the foil's cones")
        return pf

    def _locate_from(self, frame: Frame, pf):
        """Locate every point by walking from the faces pf; the few a walk misses are searched."""
        left = self._walk(frame, pf, np.arange(len(self.P)))
        if len(left):
            left = self._search(frame, pf, left, cKDTree(frame.directions()))
        if len(left):
            raise RuntimeError(f"{len(left)} cloud points could not be located in the foil's cones")
        return pf

    def _search(self, frame: Frame, pf, idx, tree):
        """Locate the stragglers of a walk: test the faces of nearest centroid direction, then
        (for the rare point still left, e.g. in a long sliver's cone) every face."""
        k = min(64, len(frame.det))
        _, cand = tree.query(_unit(self.P[idx]), k=k)
        left = self._test_candidates(frame, pf, idx, cand.reshape(len(idx), k))
        all_faces = np.arange(len(frame.det))
        chunk = max(1, 2_000_000 // max(len(all_faces), 1))
        for a in range(0, len(left), chunk):
            part = left[a : a + chunk]
            self._test_candidates(frame, pf, part, np.broadcast_to(all_faces, (len(part), len(all_faces))))
        if len(left):
            beta = frame.cone_coords(pf[left], self.P[left])
            tol = 1e-12 * np.linalg.norm(self.P[left], axis=1)[:, None] * frame.cone_norms[pf[left]][:, None]
            left = left[~(beta >= -tol).all(axis=1)]
        return left

    def _test_candidates(self, frame: Frame, pf, idx, cand):
        """Set pf[idx] to the first candidate face whose cone holds the point; returns the rest."""
        P = self.P[idx]
        beta = np.einsum("kjmc,mj->mck", frame.cones[:, :, cand], P)
        tol = 1e-12 * np.linalg.norm(P, axis=1)[:, None, None] * frame.cone_norms[cand][:, :, None]
        inside = (beta >= -tol).all(axis=2)
        has = inside.any(axis=1)
        pf[idx[has]] = cand[has, np.argmax(inside[has], axis=1)]
        return idx[~has]

    # -- checking a move
    def start_trial(self, rows: np.ndarray) -> None:
        """Begin trying a move of the vertices around the faces rows: every later check of this
        trial touches only these faces and the points located in them, so those are saved."""
        self._rows = rows
        touched = np.zeros(len(self.faces), dtype=bool)
        touched[rows] = True
        look = touched[self.pf]
        if self.targets is not None:
            look |= self.targets >= 0
        self._pidx = np.flatnonzero(look)
        self._saved_pf = self.pf[self._pidx]
        self._saved_slack = self.slack[self._pidx]
        self._slack_start = self._saved_slack.copy()

    def _update_rows(self, rows: np.ndarray):
        """The rows to recompute for a change of the faces rows: all of them when rows are most
        of the foil (a whole pass is cheaper than gathering and scattering rows). That gives the
        same numbers: the corners of every other face are where they were last computed."""
        return slice(None) if len(rows) > FULL_UPDATE_FRACTION * len(self.faces) else rows

    def check(self, y: np.ndarray, rows: np.ndarray):
        """Update the rows (faces whose corners moved; a subset of the trial's) to y and check
        them: orientation, and the points located in them, walked on from there. Returns
        (bad_faces, ok); ok is False if some point could not be located."""
        frame = self.frame
        frame.update(y, self.faces, self.c, self._update_rows(rows))
        bad = np.zeros(len(self.faces), dtype=bool)
        bad[rows] = ~frame.oriented(self.noise, rows)
        changed = np.zeros(len(self.faces), dtype=bool)
        changed[rows] = True
        pidx = self._pidx
        sel = changed[self.pf[pidx]]
        if self.targets is not None:
            # a snap target must be looked at again whenever its vertex moves (it may have
            # been exempt, below, while the vertex sat on it)
            moved_v = np.zeros(len(y), dtype=bool)
            moved_v[self.faces[rows].ravel()] = True
            t = self.targets[pidx]
            sel |= (t >= 0) & moved_v[np.maximum(t, 0)]
        sel &= ~self.ignore[pidx]
        idx, start_slack = pidx[sel], self._slack_start[sel]
        left = self._walk(frame, self.pf, idx)
        if len(left):
            left = self._search(frame, self.pf, left, cKDTree(frame.directions()))
        if len(left):
            return bad, False
        slack = frame.inside_distance(self.pf[idx], np.take(self.P, idx, axis=0))
        self.slack[idx] = slack
        off = slack < np.minimum(self.margin, start_slack)
        if self.targets is not None:
            # a snap target is on the foil once its vertex has arrived on it: exempt then
            v = self.targets[idx]
            has = v >= 0
            arrived = np.zeros(len(idx), dtype=bool)
            arrived[has] = np.abs(y[v[has]] - (self.P[idx[has]] + self.c)).max(axis=1) <= 1e-12
            off &= ~arrived
        if off.any():
            bad[self.pf[idx[off]]] = True
        return bad, True

    def reject(self, x: np.ndarray) -> None:
        """Undo the trial: back to the last accepted configuration x (rejections are rare, so
        the faces are recomputed rather than saved before every trial)."""
        self.frame.update(x, self.faces, self.c, self._update_rows(self._rows))
        self.pf[self._pidx] = self._saved_pf
        self.slack[self._pidx] = self._saved_slack
