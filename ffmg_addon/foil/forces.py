"""Step 3 and Step 4 forces of FFMG: elasticity, pressure, smoothing, and the CFL estimate.

All functions take arrays and return arrays; the scatter from edges/faces to vertices goes
through sparse incidence matrices, so nothing loops in Python.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def edge_incidence(edges: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """S (V×E): S[i, e] = +1, S[j, e] = -1 for edge e = (i, j). Force on vertices = S @ (per-edge
    force on the edge's first vertex)."""
    m = len(edges)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([np.arange(m), np.arange(m)])
    vals = np.concatenate([np.ones(m), -np.ones(m)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_vertices, m))


def face_incidence(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """T (V×F): T[i, f] = 1 if vertex i is a corner of face f."""
    nf = len(faces)
    return sp.csr_matrix((np.ones(3 * nf), (faces.ravel(), np.repeat(np.arange(nf), 3))), shape=(n_vertices, nf))


def strain_force(
    strain: np.ndarray, stiffness: float, max_strain: float, strain_factor: float, tension_only: bool = False
):
    """Edge force magnitude g(s) and its slope g'(s): k·s up to |s| = max_strain, then the slope
    grows to k·strain_factor (strain stiffening), continuous at the threshold.

    tension_only: an edge shorter than its rest length (s < 0) is slack, g = g' = 0. A foil is a
    membrane: under compression it wrinkles rather than pushing back, so the contraction that
    shortens the foil's edges meets no resistance, only stretching does.
    """
    a = np.abs(strain)
    over = a > max_strain
    g = np.where(over, np.sign(strain) * (max_strain + strain_factor * (a - max_strain)), strain) * stiffness
    dg = np.where(over, stiffness * strain_factor, stiffness)
    if tension_only:
        slack = strain < 0
        g = np.where(slack, 0.0, g)
        dg = np.where(slack, 0.0, dg)
    return g, dg


def elastic_forces(x, edges, rest, S, stiffness, max_strain, strain_factor, tension_only=False):
    """f_elastic,i = Σ_j k_ij (|u_j-u_i| - L_ij)/L_ij · (u_j-u_i)/|u_j-u_i|, with strain stiffening;
    with ``tension_only`` only the stretched edges (|u_j-u_i| > L_ij) contribute.

    Returns (forces V×3, kappa E): kappa bounds the edge's tangent stiffness (for the CFL bound).
    """
    d = np.take(x, edges[:, 1], axis=0) - np.take(x, edges[:, 0], axis=0)  # take: rows 3-4× faster than x[i]
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    safe = np.maximum(length, 1e-300)
    strain = (length - rest) / rest
    g, dg = strain_force(strain, stiffness, max_strain, strain_factor, tension_only)
    f_edge = d * (g / safe)[:, None]
    kappa = np.maximum(dg / rest, np.abs(g) / safe)
    return S @ f_edge, kappa


def face_geometry(x, faces):
    """(doubled-area normal vectors F×3, areas F, unit normals F×3)."""
    a, b, c = (np.take(x, faces[:, k], axis=0) for k in range(3))
    cr = np.cross(b - a, c - a)
    dbl = np.sqrt(np.einsum("ij,ij->i", cr, cr))
    unit = cr / np.maximum(dbl, 1e-300)[:, None]
    return cr, 0.5 * dbl, unit


def vertex_areas(face_area, T):
    """Barycentric vertex areas A_i = Σ_{f∋i} A_f / 3."""
    return (T @ face_area) / 3.0


def pressure_forces(x, faces, T, p, mode, com=None, local_centres=None, cross=None, vertex_area=None):
    """Pressure forces for p = (PR_in - PR_out)·scaling·ramp (negative contracts).

    NORM: p·n_f·A_f/3 from every face to its corners. GLOBAL_COM / LOCAL_COM: magnitude p·A_i
    along the direction from the (global / local) centre to the vertex, so p < 0 pulls toward it.
    """
    if cross is None or vertex_area is None:
        cross, area, _ = face_geometry(x, faces)
        vertex_area = vertex_areas(area, T)
    if mode == "NORM":
        return p * (T @ (0.5 * cross)) / 3.0
    centre = com if mode == "GLOBAL_COM" else local_centres
    r = x - centre
    n = np.sqrt(np.einsum("ij,ij->i", r, r))
    u = r / np.maximum(n, 1e-300)[:, None]
    u[n < 1e-12] = 0.0
    return p * vertex_area[:, None] * u


def laplacian_step(x, A, degree, lam, free):
    """One pass of u_i' = u_i + λ Σ_{j∈N(i)} (u_j - u_i) on the free vertices (the paper's form)."""
    dx = lam * (A @ x - degree[:, None] * x)
    dx[~free] = 0.0
    return x + dx


def gershgorin_rates(kappa, edges, n_vertices, damping):
    """Per-vertex Gershgorin bound of the rows of C⁻¹K (K the elastic tangent stiffness, C the
    per-vertex damping): ω_i = 2 Σ_{e∋i} κ_e / c_i. max ω_i ≥ the largest eigenvalue of C⁻¹K.
    """
    s = np.bincount(edges.ravel(), weights=np.repeat(kappa, 2), minlength=n_vertices)
    return 2.0 * s / damping


def stiffness_matrix(x, edges, rest, stiffness, max_strain, strain_factor, tension_only=False):
    """Dense 3V×3V tangent stiffness K = -∂f/∂u (for tests and small systems only)."""
    n = len(x)
    K = np.zeros((3 * n, 3 * n))
    d = x[edges[:, 1]] - x[edges[:, 0]]
    length = np.linalg.norm(d, axis=1)
    strain = (length - rest) / rest
    g, dg = strain_force(strain, stiffness, max_strain, strain_factor, tension_only)
    e = d / length[:, None]
    for k, (i, j) in enumerate(edges):  # small systems only (tests)
        ee = np.outer(e[k], e[k])
        blk = dg[k] / rest[k] * ee + g[k] / length[k] * (np.eye(3) - ee)
        for a, b, s in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            K[3 * a : 3 * a + 3, 3 * b : 3 * b + 3] += s * blk
    return K
