"""A linearly implicit Euler step for the overdamped foil, 0 = f(u) − C du/dt.

Explicit Euler is stable only for Δt < 2/ω_max, and on a foil ω_i grows like k/L³ as its edges
get shorter (per-vertex damping scales with the vertex's area L², the edge stiffness like k/L):
past the first subdivisions most vertices are held to a small fraction of the paper's Δt, and
the stretched foil relaxes like a Jacobi iteration, a few vertices' worth of motion per step.

The linearly implicit step solves

    (C/Δt + W) Δu = f(u),        W = L_κ ⊗ I₃,

where L_κ is the vertex graph's Laplacian weighted by each edge's stiffness bound κ_e (the
same κ the CFL estimate uses). Each edge's 3×3 tangent stiffness has eigenvalues dg/L and g/|d|,
both at most κ_e in size, so −W ≤ K ≤ W. For the linearised forces the error then propagates by
I − (C/Δt + W)⁻¹K. With tension-only edges K ≥ 0 and its eigenvalues lie in (0, 1] for any Δt:
no step size makes it unstable. With compressed edges pushing (``tension_only`` off) they lie in
(0, 2): only the compressive modes that are unstable in the ODE itself can grow, by less than
twofold a step. Either way Δu = 0 exactly where f = 0, so the fixed points are the paper's force
balance. Using W rather than K keeps the system one V×V matrix for
the three coordinates, symmetric positive definite, so a few Jacobi-preconditioned conjugate
gradient iterations (warm-started from the last step) solve it well enough: the step is a
proposal, and the guards check whatever is proposed.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

# At most this many CG iterations a step (warm-started, most steps stop at CG_RTOL well before:
# 7 on average over 200 iterations on the bench's star cloud, 1 late in the run); 10 left that
# foil a little looser after 200 iterations (vol/hull 0.060 against 0.058).
CG_ITERATIONS = 20
CG_RTOL = 1e-2


class ImplicitStepper:
    """The matrix pattern of one foil topology (edges of n_vertices), filled afresh each step."""

    def __init__(self, edges: np.ndarray, n_vertices: int):
        self.edges = edges
        self.n = n_vertices
        rows = np.concatenate([edges[:, 0], edges[:, 1], np.arange(n_vertices)])
        cols = np.concatenate([edges[:, 1], edges[:, 0], np.arange(n_vertices)])
        # a CSR pattern with a known slot for every entry: order the entries by (row, col)
        order = np.lexsort((cols, rows))
        self._slot = np.empty(len(order), dtype=np.int64)
        self._slot[order] = np.arange(len(order))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_vertices))])
        self._matrix = sp.csr_matrix(
            (np.zeros(len(order)), cols[order].astype(np.int32), indptr.astype(np.int32)),
            shape=(n_vertices, n_vertices),
        )
        self.last = None  # the last solution, the next solve's first guess

    def matrix(self, damping: np.ndarray, kappa: np.ndarray, dt: float, free: np.ndarray) -> sp.csr_matrix:
        """C/Δt + L_κ on the free vertices; a fixed vertex's row and column are the identity's
        (it does not move, so its edges only add to its free neighbours' diagonals). Its diagonal
        is kept in self.diagonal."""
        e = self.edges
        both_free = free[e[:, 0]] & free[e[:, 1]]
        off = np.where(both_free, -kappa, 0.0)
        diag = damping / dt + np.bincount(e.ravel(), weights=np.repeat(kappa, 2), minlength=self.n)
        diag = np.where(free, diag, 1.0)
        self.diagonal = diag
        data = self._matrix.data
        data[self._slot] = np.concatenate([off, off, diag])
        return self._matrix

    def step(self, force, damping, kappa, dt, free, iterations=CG_ITERATIONS, rtol=CG_RTOL) -> np.ndarray:
        """Δu (V×3) of (C/Δt + W) Δu = f on the free vertices (0 on the fixed ones), by Jacobi-
        preconditioned conjugate gradients on the three coordinates at once. The vectors are
        held 3×V: a pass over a row of V numbers is several times faster than over V rows of 3."""
        M = self.matrix(damping, kappa, dt, free)
        b = np.where(free, np.asarray(force, dtype=float).T, 0.0)
        inv_diag = 1.0 / self.diagonal
        warm = self.last is not None and self.last.shape == b.shape
        x = np.where(free, self.last, 0.0) if warm else np.zeros_like(b)
        r = b - self._product(M, x) if warm else b.copy()
        z = r * inv_diag
        p = z.copy()
        rz = np.einsum("ij,ij->i", r, z)
        stop = (rtol**2) * np.maximum(np.einsum("ij,ij->i", b * inv_diag, b), 1e-300)
        for _ in range(iterations):
            if np.all(rz <= stop):
                break
            q = self._product(M, p)
            pq = np.einsum("ij,ij->i", p, q)
            alpha = np.where(pq > 0, rz / np.where(pq > 0, pq, 1.0), 0.0)[:, None]
            x += alpha * p
            r -= alpha * q
            np.multiply(r, inv_diag, out=z)
            rz_new = np.einsum("ij,ij->i", r, z)
            beta = np.where(rz > 0, rz_new / np.where(rz > 0, rz, 1.0), 0.0)[:, None]
            p *= beta
            p += z
            rz = rz_new
        self.last = x
        return np.ascontiguousarray(x.T)

    @staticmethod
    def _product(M, v):
        """M applied to each row of v (3×V)."""
        return np.stack([M @ v[k] for k in range(len(v))])
