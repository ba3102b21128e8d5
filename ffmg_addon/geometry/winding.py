"""Generalized winding numbers (Jacobson et al. 2013) of a triangle mesh at query points.

w(q) = Σ Ω_t(q) / 4π, with Ω_t the signed solid angle of triangle t seen from q (van
Oosterom & Strackee 1983). For a closed, outward-wound mesh w is 1 inside, 0 outside and
½ on the surface; for a broken mesh it degrades gracefully, which is why enclosure is
measured with it.

Two evaluators:

* ``winding_number_brute``: the exact sum over every face, chunked to bound memory. The
  reference.
* ``winding_number``: Barill et al. 2018, "Fast winding numbers for soups and clouds": a
  balanced binary tree over the faces; a node far from the query (distance > β × its radius)
  contributes a Taylor expansion of its dipole field (orders 1–3); near leaves are summed
  exactly. All query points descend the tree together, level by level, in chunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import _faces
from .tree import balanced_face_order

FOUR_PI = 4.0 * np.pi


def _solid_angles(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Signed solid angle of triangles (a, b, c) seen from p, all arguments broadcast."""
    ax, ay, az = ax - px, ay - py, az - pz
    bx, by, bz = bx - px, by - py, bz - pz
    cx, cy, cz = cx - px, cy - py, cz - pz
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
    den += (cx * ax + cy * ay + cz * az) * lb
    # A point in the triangle's plane sees it edge-on: Ω jumps from +2π to −2π across the
    # triangle and is 0 beside it; take the principal value 0 (so w = ½ on a smooth surface).
    det = np.where(np.abs(det) <= 1e-12 * la * lb * lc, 0.0, det)
    den = np.where(det == 0.0, np.abs(den), den)
    return 2.0 * np.arctan2(det, den)


def solid_angles(points, a, b, c) -> np.ndarray:
    """Signed solid angle (N,) of triangle (a, b, c) seen from each point (arrays broadcast)."""
    arrs = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (points, a, b, c)))
    return _solid_angles(*(x[..., k] for x in arrs for k in range(3)))


def winding_number_brute(vertices, faces, points, budget: int = 1 << 19) -> np.ndarray:
    """Exact generalized winding number (P,) by summing every face's solid angle.

    Cost P×F; memory bounded by ``budget`` point–face pairs at a time.
    """
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    q = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.zeros(len(q))
    if len(f) == 0 or len(q) == 0:
        return out
    centre = v.mean(axis=0)
    v = v - centre
    q = q - centre
    A, B, C = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cols = [X[:, k] for X in (A, B, C) for k in range(3)]
    f_chunk = max(1, min(len(f), budget))
    p_chunk = max(1, budget // f_chunk)
    for fs in range(0, len(f), f_chunk):
        cf = [x[None, fs : fs + f_chunk] for x in cols]
        for ps in range(0, len(q), p_chunk):
            qq = q[ps : ps + p_chunk]
            om = _solid_angles(qq[:, 0:1], qq[:, 1:2], qq[:, 2:3], *cf)
            out[ps : ps + p_chunk] += om.sum(axis=1)
    return out / FOUR_PI


# ---------------------------------------------------------------------------------------
# Fast winding numbers
# ---------------------------------------------------------------------------------------


# Packed symmetric index pairs (j ≤ k) and their multiplicity in a full contraction.
_J = np.array([0, 0, 0, 1, 1, 2])
_K = np.array([0, 1, 2, 1, 2, 2])
_MULT = np.where(_J == _K, 1.0, 2.0)
# Layout of a node's coefficient row.
_P, _RAD, _N, _TR, _M2, _UW, _T3 = slice(0, 3), 3, slice(4, 7), 7, slice(8, 14), slice(14, 17), slice(17, 35)
_NCOEF = 35


@dataclass
class WindingTree:
    """A balanced binary tree over a mesh's faces with per-node multipole data.

    Level l has 2**l nodes; node j covers the sorted faces ``bounds[l][j]:bounds[l][j+1]``.
    ``coef[l]`` holds per node: the expansion centre p (area-weighted centroid), the bounding
    radius about p, and the moments of the Taylor expansion of Σ ∫ n·(x − q)/|x − q|³ dA about
    p: N = Σ area·normal, the packed symmetric part and trace of M2_ij = Σ N_i (c − p)_j, and
    of T_ijk = Σ n_i ∫ d_j d_k dA (d = x − p), exact for triangles.
    """

    tri: np.ndarray  # F×3×3 sorted triangle corners, shifted by −offset
    bounds: list
    coef: list
    pr: list
    offset: np.ndarray
    depth: int

    @classmethod
    def build(cls, vertices, faces, leaf_size: int = 8) -> WindingTree:
        v = np.asarray(vertices, dtype=float)
        f = _faces(faces)
        offset = v.mean(axis=0) if len(v) else np.zeros(3)
        tri = (v - offset)[f]  # F×3×3
        F = len(f)
        if F == 0:
            return cls(tri=tri.reshape(0, 3, 3), bounds=[np.zeros(2, np.int64)], coef=[], pr=[], offset=offset, depth=0)
        cen = tri.mean(axis=1)
        perm, bounds, depth = balanced_face_order(cen, leaf_size)
        tri = tri[perm]
        cen = cen[perm]
        Nt = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area·normal
        at = np.linalg.norm(Nt, axis=1)
        # Per face: N_i c_j (for M2) and N_i ∫ x_j x_k dA / area = N_i (Σ v_j v_k + 9 c_j c_k)/12 (for T).
        cN = np.einsum("fi,fj->fij", Nt, cen).reshape(F, 9)
        S = (np.einsum("fvj,fvk->fjk", tri, tri) + 9.0 * np.einsum("fj,fk->fjk", cen, cen)) / 12.0
        NS = np.einsum("fi,fjk->fijk", Nt, S).reshape(F, 27)
        coef = []
        for lv in range(depth + 1):
            starts = bounds[lv][:-1]
            counts = np.diff(bounds[lv])
            a_sum = np.add.reduceat(at, starts)
            ac_sum = np.add.reduceat(at[:, None] * cen, starts, axis=0)
            mean_c = np.add.reduceat(cen, starts, axis=0) / counts[:, None]
            p = np.where(a_sum[:, None] > 0, ac_sum / np.where(a_sum > 0, a_sum, 1.0)[:, None], mean_c)
            node = np.repeat(np.arange(len(starts)), counts)
            r = np.maximum.reduceat(np.linalg.norm(tri - p[node][:, None, :], axis=2).max(axis=1), starts)
            N = np.add.reduceat(Nt, starts, axis=0)
            M = np.add.reduceat(cN, starts, axis=0).reshape(-1, 3, 3)  # Σ N_i c_j
            m2 = M - np.einsum("ni,nj->nij", N, p)
            Q = np.add.reduceat(NS, starts, axis=0).reshape(-1, 3, 3, 3)
            t3 = (
                Q
                - np.einsum("nij,nk->nijk", M, p)
                - np.einsum("nik,nj->nijk", M, p)
                + np.einsum("ni,nj,nk->nijk", N, p, p)
            )
            c = np.empty((len(starts), _NCOEF))
            c[:, _P] = p
            c[:, _RAD] = r
            c[:, _N] = N
            c[:, _TR] = np.einsum("nii->n", m2)
            m2s = 0.5 * (m2 + np.swapaxes(m2, 1, 2))
            c[:, _M2] = m2s[:, _J, _K] * _MULT
            c[:, _UW] = 2.0 * np.einsum("niik->nk", t3) + np.einsum("nijj->ni", t3)
            c[:, _T3] = (t3[:, :, _J, _K] * _MULT).reshape(-1, 18)
            coef.append(c)
        pr = [np.ascontiguousarray(c[:, :4]) for c in coef]  # centre and radius: all a descent reads
        return cls(tri=tri, bounds=bounds, coef=coef, pr=pr, offset=offset, depth=depth)

    # -- evaluation ---------------------------------------------------------------------
    @staticmethod
    def _far(c, r, order):
        """Far-field contribution (×4π) of nodes with coefficient rows c at offsets r = p − q.

        Order 1: N·r/R³. Order 2 adds tr(M2)/R³ − 3 rᵀM2 r/R⁵. Order 3 adds
        ½(−3 (2u + w)·r/R⁵ + 15 T(r, r, r)/R⁷), u_k = T_iik, w_i = T_ijj.
        """
        R2 = np.einsum("ni,ni->n", r, r)
        inv3 = 1.0 / (R2 * np.sqrt(R2))
        val = np.einsum("ni,ni->n", c[:, _N], r)
        if order < 2:
            return val * inv3
        rr = r[:, _J] * r[:, _K]
        inv5 = inv3 / R2
        val = (val + c[:, _TR]) * inv3 - 3.0 * np.einsum("ns,ns->n", c[:, _M2], rr) * inv5
        if order >= 3:
            rrr = (r[:, :, None] * rr[:, None, :]).reshape(-1, 18)
            val += -1.5 * np.einsum("ni,ni->n", c[:, _UW], r) * inv5
            val += 7.5 * np.einsum("ns,ns->n", c[:, _T3], rrr) * (inv5 / R2)
        return val

    def _near(self, qi, leaf, q, out, budget):
        """Exact sum over the faces of the leaves in (qi, leaf) pairs, accumulated into out."""
        b = self.bounds[self.depth]
        size = np.diff(b)
        L = int(size.max())
        step = max(1, budget // L)
        tri = self.tri
        for s in range(0, len(qi), step):
            qq, ll = qi[s : s + step], leaf[s : s + step]
            idx = b[ll][:, None] + np.arange(L)[None, :]
            valid = idx < b[ll + 1][:, None]
            idx = np.where(valid, idx, b[ll][:, None])
            t = tri[idx]  # M×L×3×3
            p = q[qq]
            om = _solid_angles(
                p[:, 0:1], p[:, 1:2], p[:, 2:3],
                t[..., 0, 0], t[..., 0, 1], t[..., 0, 2],
                t[..., 1, 0], t[..., 1, 1], t[..., 1, 2],
                t[..., 2, 0], t[..., 2, 1], t[..., 2, 2],
            )  # fmt: skip
            om = np.where(valid, om, 0.0).sum(axis=1)
            out += np.bincount(qq, weights=om, minlength=len(out))

    def query(self, points, beta: float = 2.0, order: int = 3, chunk: int = 2048, budget: int = 1 << 18):
        """Winding numbers (P,) at points. A node whose centre is farther than ``beta`` × its
        radius from a point contributes its expansion of ``order`` 1–3; leaves nearer than that
        are summed exactly. Measured worst errors against the exact sum on spheres and bumpy
        spheres: β = 2 ≈ 0.005, β = 1.5 ≈ 0.02, β = 3 ≈ 0.0006 (order 3)."""
        if not beta > 1.0:
            raise ValueError(f"beta must exceed 1 (a far node must not contain the point), got {beta}")
        if order not in (1, 2, 3):
            raise ValueError(f"order must be 1, 2 or 3, got {order}")
        q_all = np.asarray(points, dtype=float).reshape(-1, 3) - self.offset
        out = np.zeros(len(q_all))
        if len(self.tri) == 0:
            return out
        for cs in range(0, len(q_all), chunk):
            q = q_all[cs : cs + chunk]
            acc = np.zeros(len(q))
            qi = np.arange(len(q))
            node = np.zeros(len(q), np.int64)
            for lv in range(self.depth + 1):
                if len(qi) == 0:
                    break
                c = self.pr[lv][node]
                r = c[:, :3] - q[qi]
                far = np.einsum("ni,ni->n", r, r) > (beta * c[:, 3]) ** 2
                if np.any(far):
                    cf = self.coef[lv][node[far]]
                    acc += np.bincount(qi[far], weights=self._far(cf, r[far], order), minlength=len(q))
                qi, node = qi[~far], node[~far]
                if lv < self.depth:
                    qi = np.repeat(qi, 2)
                    node = 2 * np.repeat(node, 2) + (np.arange(2 * len(node)) & 1)
            if len(qi):
                self._near(qi, node, q, acc, budget)
            out[cs : cs + chunk] = acc
        return out / FOUR_PI


def winding_number(
    vertices,
    faces,
    points,
    beta: float = 2.0,
    order: int = 3,
    method: str = "auto",
    tree: WindingTree | None = None,
) -> np.ndarray:
    """Generalized winding number (P,) of the mesh at each point.

    ``method``: "fast" (Barill et al. tree), "brute" (exact) or "auto" (brute for fewer than
    about 128 faces or 5e4 point–face pairs, where it is faster). ``beta`` is the far-field
    criterion (distance > β × node radius): larger is more accurate and slower; ``order``
    (1–3) is the expansion order. A prebuilt ``tree``
    (``WindingTree.build``) can be reused across calls on an unchanged mesh.
    """
    f = _faces(faces)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(f) == 0:
        return np.zeros(len(points))
    # Measured crossover: the exact sum wins below about 128 faces or 5e4 point–face pairs.
    small = len(f) <= 128 or len(points) * len(f) <= 50_000
    if method == "brute" or (method == "auto" and tree is None and small):
        return winding_number_brute(vertices, f, points)
    if method not in ("auto", "fast"):
        raise ValueError(f"method must be 'auto', 'fast' or 'brute', got {method!r}")
    tree = tree or WindingTree.build(vertices, f)
    return tree.query(points, beta=beta, order=order)
