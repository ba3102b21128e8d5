"""The tension foil's forces: a gas pressure against a surface tension, as on a soap film.

The foil's energy is E = γ·A − p·V (A its area, V its enclosed volume, p = PR_in − PR_out the
net pressure, negative to contract, γ the surface tension). Its force on vertex i is

    f_i = p ∂V/∂x_i − γ ∂A/∂x_i,

the pressure along the vertex's area-weighted normal and the area gradient. Only the area
gradient's component along the vertex normal is kept: its tangential part carries no shape
(a smooth surface's area gradient is normal) and on a mesh it only drags vertices together;
the mesh's shape is kept instead by tangential relaxation toward the 1-ring's centroid. At a
crease, where the vertex normal stands for none of its faces, the whole gradient is kept.

At rest, p = 2γH (Young–Laplace): where the foil spans a gap between the points it touches it
curves inward with radius R = 2γ/|p|, and it enters an opening only if the opening is wider
than about 2R. R is the foil's reach, the counterpart of alpha wrapping's alpha.

The step is linearly implicit (``implicit.ImplicitStepper``): (M/Δt + W) Δx = f, M the vertex
areas (a membrane damped per unit area), W the cotangent Laplacian of the area's Hessian
(γ/2 · max(cot α + cot β, 0) per edge), so curvature's stiff modes are damped instead of
amplified at the paper's Δt, and Δx = 0 exactly where the forces balance.
"""

from __future__ import annotations

import numpy as np

# A vertex is at a crease when one of its faces turns farther than this from its normal (cosine).
CREASE_COS = 0.5


def _rows(x: np.ndarray, index: np.ndarray) -> np.ndarray:
    return np.take(x, index, axis=0)


class FaceFrame:
    """Per-face geometry of one configuration: corners, doubled-area normals, areas, unit normals."""

    def __init__(self, x: np.ndarray, faces: np.ndarray):
        self.a = _rows(x, faces[:, 0])
        self.b = _rows(x, faces[:, 1])
        self.c = _rows(x, faces[:, 2])
        self.cross = np.cross(self.b - self.a, self.c - self.a)
        self.double_area = np.sqrt(np.einsum("ij,ij->i", self.cross, self.cross))
        self.area = 0.5 * self.double_area
        self.normal = self.cross / np.maximum(self.double_area, 1e-300)[:, None]

    def cotangents(self) -> np.ndarray:
        """F×3: the cotangent of the angle at each corner."""
        a, b, c = self.a, self.b, self.c
        dots = np.stack(
            [
                np.einsum("ij,ij->i", b - a, c - a),
                np.einsum("ij,ij->i", c - b, a - b),
                np.einsum("ij,ij->i", a - c, b - c),
            ],
            axis=1,
        )
        return dots / np.maximum(self.double_area, 1e-300)[:, None]

    def min_angles(self) -> np.ndarray:
        """Smallest corner angle of each face (radians)."""
        cot = self.cotangents()
        return np.arctan2(1.0, cot.max(axis=1))


def scatter_corners(faces: np.ndarray, per_corner: np.ndarray, n: int) -> np.ndarray:
    """Sum F×3×3 corner vectors into V×3 (bincount per coordinate)."""
    idx = faces.ravel()
    out = np.empty((n, 3))
    flat = per_corner.reshape(-1, 3)
    for k in range(3):
        out[:, k] = np.bincount(idx, flat[:, k], minlength=n)
    return out


def vertex_areas(faces: np.ndarray, area: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(faces.ravel(), np.repeat(area / 3.0, 3), minlength=n)


def vertex_normals(faces: np.ndarray, frame: FaceFrame, n: int) -> np.ndarray:
    """Unit area-weighted vertex normals."""
    s = scatter_corners(faces, np.repeat(frame.cross[:, None, :], 3, axis=1), n)
    return s / np.maximum(np.linalg.norm(s, axis=1), 1e-300)[:, None]


def creases(faces: np.ndarray, frame: FaceFrame, normal: np.ndarray) -> np.ndarray:
    """Bool per vertex: one of its faces turns farther than CREASE_COS from its unit normal."""
    spread = np.ones(len(normal))
    np.minimum.at(spread, faces.ravel(), np.einsum("fkj,fj->fk", normal[faces], frame.normal).ravel())
    return spread < CREASE_COS


def forces(x: np.ndarray, faces: np.ndarray, frame: FaceFrame, pressure, tension: float):
    """(force V×3, vertex areas V, unit vertex normals V×3) of the tension foil. ``pressure``: one
    value, one per vertex, or a function of the vertices' mean curvature H (V,) giving them."""
    n = len(x)
    cross_sum = scatter_corners(faces, np.repeat(frame.cross[:, None, :], 3, axis=1), n)
    normal = cross_sum / np.maximum(np.linalg.norm(cross_sum, axis=1), 1e-300)[:, None]
    # dV/dx_i = (1/6) Σ_f cross_f; dA/dx at corner a = ½ n̂ × (c − b), and cyclically
    u = frame.normal
    grad_area = np.stack(
        [
            0.5 * np.cross(u, frame.c - frame.b),
            0.5 * np.cross(u, frame.a - frame.c),
            0.5 * np.cross(u, frame.b - frame.a),
        ],
        axis=1,
    )
    ga = scatter_corners(faces, grad_area, n)
    ga_normal = np.einsum("ij,ij->i", ga, normal)
    tension_force = ga_normal[:, None] * normal
    # At a crease (the rim of a hole the foil opened, a sharp wrap) the vertex normal stands for
    # none of its faces, and the part of the area gradient it drops is what pulls the rim open:
    # there the whole gradient is kept.
    crease = creases(faces, frame, normal)
    tension_force[crease] = ga[crease]
    varea = vertex_areas(faces, frame.area, n)
    if callable(pressure):
        # the vertices' mean curvature: the area gradient is 2H n per unit area
        pressure = pressure(ga_normal / np.maximum(2.0 * varea, 1e-300))
    force = (np.asarray(pressure, dtype=float).reshape(-1, 1) / 6.0) * cross_sum - tension * tension_force
    return force, varea, normal


def edge_weights(frame: FaceFrame, face_edge: np.ndarray, n_edges: int) -> np.ndarray:
    """Cotangent weights cot α + cot β per edge (edge k of a face is opposite corner k + 2)."""
    cot = frame.cotangents()
    opposite = np.roll(cot, -2, axis=1)  # edge k ↔ corner k + 2
    return np.bincount(face_edge.ravel(), opposite.ravel(), minlength=n_edges)


def relaxation(x: np.ndarray, faces: np.ndarray, frame: FaceFrame, normal: np.ndarray, varea: np.ndarray):
    """Tangential relaxation (Botsch & Kobbelt): per vertex, the move toward the area-weighted
    centroid of its faces' centroids, with its normal part removed (V×3)."""
    n = len(x)
    centroid = (frame.a + frame.b + frame.c) / 3.0
    weighted = (frame.area[:, None] * centroid)[:, None, :].repeat(3, axis=1)
    g = scatter_corners(faces, weighted, n) / np.maximum(3.0 * varea, 1e-300)[:, None]
    t = g - x
    t -= np.einsum("ij,ij->i", t, normal)[:, None] * normal
    return t


__all__ = [
    "FaceFrame",
    "creases",
    "edge_weights",
    "forces",
    "relaxation",
    "scatter_corners",
    "vertex_areas",
    "vertex_normals",
]
