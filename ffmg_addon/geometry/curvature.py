"""Discrete curvature of a triangle mesh (Meyer, Desbrun, Schröder & Barr 2003).

Mean curvature from the cotangent Laplacian, Gaussian curvature from the angle defect, both
divided by the mixed Voronoi area of each vertex. The mean curvature is signed by the vertex
normal: positive where the surface is convex seen from outside (a sphere with outward faces
has H = 1/r), negative where it is concave.
"""

from __future__ import annotations

import numpy as np

from .mesh import _faces, edge_face_counts, vertex_normals


def corner_angles(vertices, faces) -> np.ndarray:
    """Interior angle (F×3) at each corner of each face."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    p = v[f]  # F×3×3
    u = np.roll(p, -1, axis=1) - p  # to the next corner
    w = np.roll(p, 1, axis=1) - p  # to the previous corner
    cross = np.linalg.norm(np.cross(u, w), axis=2)
    dot = np.einsum("fki,fki->fk", u, w)
    return np.arctan2(cross, dot)


def mixed_voronoi_areas(vertices, faces) -> np.ndarray:
    """Per-vertex mixed Voronoi area (V,): Voronoi regions in non-obtuse triangles, and half
    (obtuse corner) or a quarter (other corners) of the area of obtuse triangles. They sum to
    the mesh's area."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    p = v[f]
    ang = corner_angles(v, f)
    e_next = np.roll(p, -1, axis=1) - p  # edge from corner k to k+1
    area = 0.5 * np.linalg.norm(np.cross(e_next[:, 0], -e_next[:, 2]), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = np.cos(ang) / np.sin(ang)
    cot = np.where(np.isfinite(cot), cot, 0.0)
    # Voronoi part at corner k: (|e_k|² cot(angle at k+2) + |e_{k-1}|² cot(angle at k+1)) / 8,
    # e_k from k to k+1 (opposite corner k+2), e_{k-1} from k-1 to k (opposite corner k+1).
    l2 = np.einsum("fki,fki->fk", e_next, e_next)
    vor = (l2 * np.roll(cot, -2, axis=1) + np.roll(l2, 1, axis=1) * np.roll(cot, -1, axis=1)) / 8.0
    obtuse = ang > np.pi / 2
    any_obtuse = obtuse.any(axis=1, keepdims=True)
    a = np.where(any_obtuse, np.where(obtuse, area[:, None] / 2, area[:, None] / 4), vor)
    return np.bincount(f.reshape(-1), weights=a.reshape(-1), minlength=len(v))


def angle_defects(vertices, faces) -> np.ndarray:
    """2π − Σ angles at interior vertices, π − Σ angles at boundary vertices (V,); vertices in
    no face get 0. On a closed mesh they sum to 2π χ (Gauss–Bonnet)."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    s = np.bincount(f.reshape(-1), weights=corner_angles(v, f).reshape(-1), minlength=len(v))
    full = np.full(len(v), 2 * np.pi)
    edges, counts = edge_face_counts(f)
    b = edges[counts == 1].reshape(-1)
    full[b] = np.pi
    used = np.zeros(len(v), bool)
    used[f.reshape(-1)] = True
    return np.where(used, full - s, 0.0)


def mean_curvature_normal(vertices, faces) -> np.ndarray:
    """Cotangent-Laplacian vector Σ_j (cot α + cot β)(x_i − x_j) / 2 per vertex (V×3),
    unnormalised (divide by the mixed area for 2H n)."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    ang = corner_angles(v, f)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = np.cos(ang) / np.sin(ang)
    cot = np.where(np.isfinite(cot), cot, 0.0)
    # Edge (k, k+1) is opposite corner k+2.
    i = f.reshape(-1)
    j = np.roll(f, -1, axis=1).reshape(-1)
    w = 0.5 * np.roll(cot, -2, axis=1).reshape(-1)
    d = w[:, None] * (v[i] - v[j])
    out = np.zeros_like(v)
    for k in range(3):
        out[:, k] = np.bincount(i, weights=d[:, k], minlength=len(v)) - np.bincount(
            j, weights=d[:, k], minlength=len(v)
        )
    return out


def mean_gaussian_curvature(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex discrete mean curvature H and Gaussian curvature K (V,) each.

    H = (L x)·n / (2 A_mixed), with L the cotangent Laplacian and n the area-weighted vertex
    normal (so H = 1/r on a sphere with outward faces, negative where concave);
    K = angle defect / A_mixed (1/r² on a sphere). Vertices in no face get 0.
    """
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    A = mixed_voronoi_areas(v, f)
    hn = mean_curvature_normal(v, f)
    n = vertex_normals(v, f)
    safe = np.where(A > 0, A, 1.0)
    H = np.where(A > 0, np.einsum("vi,vi->v", hn, n) / (2.0 * safe), 0.0)
    K = np.where(A > 0, angle_defects(v, f) / safe, 0.0)
    return H, K
