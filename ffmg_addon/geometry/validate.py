"""The invariants a wrap must keep, in one place: enclosure of the points, a closed oriented
2-manifold, no self-intersections (the paper's Step 5 and this project's guarantees)."""

from __future__ import annotations

import numpy as np

from .distance import FaceIndex, points_near_surface, surface_to_cloud_distance
from .intersect import adjacent_intersections, self_intersections
from .mesh import _faces, area, is_closed_manifold, is_consistently_oriented, volume
from .winding import winding_number


def default_surface_tol(vertices, points=None) -> float:
    """A tolerance for "on the surface": 1e-9 of the bounding-box diagonal of mesh and points."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    if points is not None:
        v = np.concatenate([v, np.asarray(points, dtype=float).reshape(-1, 3)])
    if len(v) == 0:
        return 0.0
    return 1e-9 * float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def enclosed(vertices, faces, points, on_surface_tol: float | None = None, beta: float = 1.5, index=None):
    """Bool (P,): the point is inside the mesh (winding number > 0.5) or within
    ``on_surface_tol`` of its surface (points the foil snapped onto count as enclosed).

    ``on_surface_tol`` defaults to ``default_surface_tol``. The winding number is evaluated only
    for points not already on the surface, with the fast tree at ``beta`` = 1.5 (errors of a
    few hundredths, far below the ½ that would flip a point; twice as fast as β = 2).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    f = _faces(faces)
    if len(f) == 0:
        return np.zeros(len(points), bool)
    tol = default_surface_tol(vertices, points) if on_surface_tol is None else float(on_surface_tol)
    index = index or FaceIndex(vertices, f)
    out = points_near_surface(vertices, f, points, tol, index=index) if tol > 0 else np.zeros(len(points), bool)
    rest = np.flatnonzero(~out)
    if len(rest):
        out[rest] = winding_number(vertices, f, points[rest], beta=beta) > 0.5
    return out


def validate_surface(vertices, faces, points, on_surface_tol: float | None = None, distances: bool = False) -> dict:
    """Step 5 in one call. Returns a dict:

    ``enclosed_fraction``, ``n_outside``, ``outside`` (indices of points not enclosed),
    ``closed_manifold``, ``oriented``, ``self_intersections`` (count of face pairs that meet
    where they should not: anywhere for pairs sharing no vertex, beyond their shared edge or
    vertex for the others), ``folds`` (how many of those share a vertex or an edge, see
    ``adjacent_intersections``), ``volume`` (signed), ``area``; with ``distances`` also
    ``surface_to_cloud_mean`` and ``surface_to_cloud_max``.
    """
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    index = FaceIndex(v, f)
    inside = enclosed(v, f, points, on_surface_tol, index=index)
    outside = np.flatnonzero(~inside)
    n_apart = int(len(self_intersections(v, f, index=index))) if len(f) else 0
    n_folds = int(len(adjacent_intersections(v, f)))
    rep = {
        "enclosed_fraction": float(inside.mean()) if len(points) else 1.0,
        "n_outside": int(len(outside)),
        "outside": outside,
        "closed_manifold": bool(is_closed_manifold(f)),
        "oriented": bool(is_consistently_oriented(f)),
        "self_intersections": n_apart + n_folds,
        "folds": n_folds,
        "volume": volume(v, f),
        "area": area(v, f),
    }
    if distances:
        d = surface_to_cloud_distance(v, f, points)
        rep["surface_to_cloud_mean"] = d["mean"]
        rep["surface_to_cloud_max"] = d["max"]
    return rep
