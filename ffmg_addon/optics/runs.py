"""Counting rays per grid cell by column runs: the fast binning behind the density grid.

The reference is the exact cell walk of ``traversal.traverse`` (Amanatides & Woo); this
module gives the same counts (and path lengths) with far less work per ray, and hands
the few rays it cannot settle exactly to that walk.

Take a ray and its dominant axis a (the largest |d_a|), and flip every axis the ray runs
backwards along, so that all its coordinates grow. In cell units its lateral coordinates
are then X(σ) = X_in + g_x (σ − σ_in), Y(σ) = Y_in + g_y (σ − σ_in) with slopes
0 ≤ g ≤ 1, σ the coordinate along a. The ray stays in one lateral column (one (x, y)
cell pair) between consecutive lateral wall crossings: a *run*. Its x-wall crossings
are the arithmetic progression σ = σ₁ + e / g_x (e = 0, 1, …), its y-wall crossings
another, so neither has to be merged with the other or walked cell by cell. A run
[σ_a, σ_b] in column C is in the cells (C, k) for every slab k it overlaps, so it adds
+1 at (C, ⌊σ_a⌋) and −1 at (C, ⌊σ_b⌋ + 1) to a difference array that a cumulative sum
along a turns into counts. A crossing at σ ends the run in column A and starts the one
in column B, so it adds +1 at (B, ⌊σ⌋) and −1 at (A, ⌊σ⌋ + 1); the column of B is the
wall's index along the crossing axis and ⌊Y(σ)⌋ (or ⌊X(σ)⌋) along the other. Path
lengths work the same way with weights: the ray's length per slab is w = cell / |d_a|,
and a crossing at σ = k + f moves (1 − f) w of slab k and f w of slab k + 1 from A to B.

Work per ray is one entry, one exit and one event per lateral wall crossed, against
one step per cell (all three axes' walls) for the walk.

Exactness. The walk drops visits shorter than 1e-9 of a cell and steps through walls
crossed at the same parameter together. The runs reproduce that wherever the answer is
clear-cut; a ray is handed to the walk instead when any crossing lies within ``tol``
(1e-7 of a cell) of a slab plane, of the other lateral axis' walls (a near-corner, where
the order of the two crossings and the tiny visit between them matter), or of the ray's
entry or exit. For rays in general position that is a few in a million; rays along
walls, through edges and corners, or on cell planes go to the walk, which defines the
answer there.
"""

from __future__ import annotations

import numpy as np

from .traversal import GridSpec, clip_to_box, traverse

_FLUSH = 1 << 22  # buffered event indices before a bincount into the difference arrays
_SLACK = 1.0  # rows of a chunk have between n and _SLACK·n events (padding is masked)


def _shift_add(D, C, s, sign):
    """D[i + s] += sign · C[i] wherever both indices are in range."""
    n = len(D)
    if s >= 0:
        dst, src = D[s:], C[: n - s]
    else:
        dst, src = D[: n + s], C[-s:n]
    (np.add if sign > 0 else np.subtract)(dst, src, out=dst)


class _Acc:
    """One dominant-axis group's difference arrays, filled by buffered bincounts.

    A crossing adds +1 at its index i (column B) and −1 at i + 1 − step (column A, one
    slab on), where ``step`` is the flat offset between the two columns; all crossings
    with the same ``step`` share one bincount of i, and the −1s are that histogram
    shifted. Path lengths likewise: (1 − f) w at i, f w at i + 1, minus both at i − step.
    """

    def __init__(self, size: int, with_lengths: bool):
        self.size = size
        self.counts = np.zeros(size, dtype=np.int64)
        self.lengths = np.zeros(size) if with_lengths else None
        self.buf = {}
        self.plus, self.minus, self.widx, self.wval = [], [], [], []

    def crossings(self, step: int, sign: int, idx, wr=None, wf=None):
        b = self.buf.setdefault((step, sign), [[], [], [], 0])
        b[0].append(idx)
        if self.lengths is not None:
            b[1].append(wr)
            b[2].append(wf)
        b[3] += len(idx)
        if b[3] > _FLUSH:
            self._flush_key((step, sign))

    def direct(self, plus, minus, widx=None, wval=None):
        self.plus.append(plus)
        self.minus.append(minus)
        if self.lengths is not None:
            self.widx.append(widx)
            self.wval.append(wval)

    def _flush_key(self, key):
        step, sign = key
        idx_l, wr_l, wf_l, _ = self.buf.pop(key)
        idx = np.concatenate(idx_l).astype(np.intp, copy=False)
        m = self.size + 1  # the last slot collects padding elements
        C = np.bincount(idx, minlength=m)[: self.size]
        _shift_add(self.counts, C, 0, sign)
        _shift_add(self.counts, C, 1 - step, -sign)
        if self.lengths is not None:
            Br = np.bincount(idx, weights=np.concatenate(wr_l), minlength=m)[: self.size]
            Bf = np.bincount(idx, weights=np.concatenate(wf_l), minlength=m)[: self.size]
            _shift_add(self.lengths, Br, 0, sign)
            _shift_add(self.lengths, Bf, 1, sign)
            _shift_add(self.lengths, Br, -step, -sign)
            _shift_add(self.lengths, Bf, 1 - step, -sign)

    def flush(self):
        for key in list(self.buf):
            self._flush_key(key)
        if self.plus:
            self.counts += np.bincount(np.concatenate(self.plus), minlength=self.size)
            self.counts -= np.bincount(np.concatenate(self.minus), minlength=self.size)
            if self.lengths is not None:
                self.lengths += np.bincount(
                    np.concatenate(self.widx), weights=np.concatenate(self.wval), minlength=self.size
                )
            self.plus, self.minus, self.widx, self.wval = [], [], [], []


def _chunks(n_sorted, budget):
    """Row ranges [i, j) of rays sorted by event count: about ``budget`` elements each, and
    rows padded to the longest in the chunk by at most ``_SLACK`` × the shortest (1: rows
    of one length only, which measured fastest: no padding to mask)."""
    slack = _SLACK
    out, i, n = [], 0, len(n_sorted)
    while i < n:
        n0 = int(n_sorted[i])
        j_waste = int(np.searchsorted(n_sorted, int(slack * n0), side="right"))
        j = min(j_waste, i + max(1, budget // max(n0, 1)))
        if (j - i) * n0 < budget // 8 and j < n:
            # Few rays share this count: pad rows to a longer one instead, as far as a quarter
            # budget goes (the Python overhead of tiny chunks outweighs masking the padding).
            width = min(n - i, budget // 4 // max(n0, 1) + 1)
            cost = np.arange(1, width + 1) * n_sorted[i : i + width]
            j = max(j, i + int(np.searchsorted(cost, budget // 4, side="right")))
        while j - i > 1 and (j - i) * int(n_sorted[j - 1]) > 2 * budget:
            j = i + (j - i) // 2
        out.append((i, j))
        i = j
    return out


def _pass(acc, n_ev, s1, h, q1, r, base, step_b, step_o, w, tol, sign, skip, budget):
    """Crossings of one lateral axis for a group of rays; returns the rays flagged for the walk.

    Per ray: ``n_ev`` crossings at σ = s1 + e·h (e < n_ev), where the other lateral
    coordinate is q = q1 + e·r; the flat index of the column after crossing e, in the
    slab ⌊σ⌋, is base + e·step_b + ⌊q⌋·step_o + ⌊σ⌋. ``sign`` −1 takes them back out.
    """
    flagged = np.zeros(len(n_ev), dtype=bool)
    rows = np.flatnonzero((n_ev > 0) & ~skip)
    if len(rows) == 0:
        return flagged
    cls = 2 * (step_b[rows] > 0) + (step_o[rows] > 0)
    nr = n_ev[rows]
    if int(nr.max()) < 4096:  # one int16 key: numpy's stable sort is then a radix sort
        order = np.argsort((cls.astype(np.int16) << 12) | nr.astype(np.int16), kind="stable")
    else:
        order = np.lexsort((nr, cls))
    rows, cls = rows[order], cls[order]
    nr = n_ev[rows]
    cuts = np.flatnonzero(np.diff(cls)) + 1
    segs = zip(np.concatenate(([0], cuts)), np.concatenate((cuts, [len(rows)])))
    trash = acc.size
    itype = np.int32 if acc.size < 2**31 - 1 else np.int64
    for c0, c1 in segs:
        sb, so = int(step_b[rows[c0]]), int(step_o[rows[c0]])
        for i, j in _chunks(nr[c0:c1], budget):
            sel = rows[c0 + i : c0 + j]
            M = int(nr[c0 + j - 1])
            ragged = int(nr[c0 + i]) != M
            ef = np.arange(M, dtype=float)
            sig = np.multiply.outer(h[sel], ef)
            sig += s1[sel, None]
            k = sig.astype(itype)  # int32 where it fits: casts and sums a third faster
            f = sig - k
            q = np.multiply.outer(r[sel], ef)
            q += q1[sel, None]
            jq = q.astype(itype)
            if sign > 0:
                # A crossing near a slab plane, or near a wall of the other axis (a near-corner,
                # or the box's side), is left to the exact walk.
                q -= jq
                bad = np.minimum(f, q) < tol
                bad |= np.maximum(f, q) > 1.0 - tol
                if ragged:
                    valid = np.arange(M) < n_ev[sel, None]
                    bad &= valid
                rb = bad.any(axis=1)
                if rb.any():
                    flagged[sel[rb]] = True
                    keep = ~rb
                    sel, k, f, jq = sel[keep], k[keep], f[keep], jq[keep]
                    if ragged:
                        valid = valid[keep]
            elif ragged:
                valid = np.arange(M) < n_ev[sel, None]
            flat = jq * itype(so)
            flat += k
            flat += base[sel, None].astype(itype)
            flat += np.arange(0, M * sb, sb, dtype=itype)[:M]
            if ragged:
                flat[~valid] = trash
            wr = wf = None
            if acc.lengths is not None:
                wf = f * w[sel, None]
                wr = w[sel, None] - wf
                wr, wf = wr.ravel(), wf.ravel()
            acc.crossings(sb, sign, flat.ravel(), wr, wf)
    return flagged


def bin_rays(
    origins,
    dirs,
    t0,
    t1,
    grid: GridSpec,
    min_length: float = 1e-9,
    with_lengths: bool = True,
    tol: float = 1e-7,
    budget: int = 1 << 17,
    stats: dict | None = None,
    out=None,
):
    """Counts (flat, int64) and path lengths (flat, float64, or None) of rays o + t·d, t ∈ [t0, t1].

    Each ray is counted once in each cell it passes (single pieces: the caller
    de-duplicates rays made of several pieces). Same result as summing
    ``traverse(origins, dirs, t0, t1, grid, min_length=min_length)``. ``stats``, if given,
    receives ``walked``: how many rays were left to that walk. ``out`` = (counts, lengths)
    accumulates into those arrays (flat, grid.size) instead of new ones.
    """
    o_all = np.asarray(origins, dtype=float)
    d_all = np.asarray(dirs, dtype=float)
    shape = tuple(int(s) for s in grid.shape)
    if out is not None:
        counts, plen = out
    else:
        counts = np.zeros(grid.size, dtype=np.int64)
        plen = np.zeros(grid.size) if with_lengths else None
    n_all = len(o_all)
    if n_all == 0:
        return counts, plen
    lo, cell = np.asarray(grid.lo, dtype=float), float(grid.cell)
    t0_all = np.broadcast_to(np.asarray(t0, dtype=float), (n_all,))
    t1_all = np.broadcast_to(np.asarray(t1, dtype=float), (n_all,))
    ta_all, tb_all = clip_to_box(o_all, d_all, t0_all, t1_all, lo, grid.hi)
    eps = max(min_length, 1e-12) * cell
    live = np.flatnonzero(tb_all - ta_all > eps)
    if stats is not None:
        stats["walked"] = 0
    if len(live) == 0:
        return counts, plen
    dom = np.argmax(np.abs(d_all[live]), axis=1)
    walk = []
    c3 = counts.reshape(shape)
    p3 = plen.reshape(shape) if with_lengths else None
    for a in range(3):
        for neg in (False, True):
            m = dom == a
            m &= (d_all[live, a] < 0) == neg
            sel = live[m]
            if len(sel) == 0:
                continue
            left, gc, gl = _group(
                o_all[sel],
                d_all[sel],
                ta_all[sel],
                tb_all[sel],
                lo,
                cell,
                shape,
                a,
                neg,
                min_length,
                with_lengths,
                tol,
                budget,
            )
            walk.append(sel[left])
            c3 += gc
            if with_lengths:
                p3 += gl
    walk = np.concatenate(walk) if walk else np.zeros(0, dtype=np.int64)
    if len(walk):
        for _, c, L in traverse(
            o_all[walk], d_all[walk], t0_all[walk], t1_all[walk], grid, min_length=min_length, with_rays=False
        ):
            c = c.astype(np.intp)
            counts += np.bincount(c, minlength=grid.size)
            if with_lengths:
                plen += np.bincount(c, weights=L, minlength=grid.size)
    if stats is not None:
        stats["walked"] = len(walk)
    return counts, plen


def _group(o, d, ta, tb, lo, cell, shape, a, neg, min_length, with_lengths, tol, budget):
    """One dominant axis and direction: (indices left to the walk, counts, lengths) in grid order."""
    b, c = [x for x in range(3) if x != a]
    na, nb, nc = shape[a], shape[b], shape[c]
    K1 = na + 1  # one spare slab: the −1 after a run that ends in the last slab
    pin = (o + ta[:, None] * d - lo) / cell
    pout = (o + tb[:, None] * d - lo) / cell
    if neg:
        s_in, s_out = na - pin[:, a], na - pout[:, a]
    else:
        s_in, s_out = pin[:, a], pout[:, a]
    np.clip(s_in, 0.0, na, out=s_in)
    np.clip(s_out, 0.0, na, out=s_out)
    fb, fc = d[:, b] < 0, d[:, c] < 0
    X_in = np.clip(np.where(fb, nb - pin[:, b], pin[:, b]), 0.0, nb)
    X_out = np.clip(np.where(fb, nb - pout[:, b], pout[:, b]), 0.0, nb)
    Y_in = np.clip(np.where(fc, nc - pin[:, c], pin[:, c]), 0.0, nc)
    Y_out = np.clip(np.where(fc, nc - pout[:, c], pout[:, c]), 0.0, nc)
    ad = np.abs(d)
    da, gx, gy = ad[:, a], ad[:, b] / ad[:, a], ad[:, c] / ad[:, a]
    w = cell / da
    fxi, fyi = np.floor(X_in).astype(np.int64), np.floor(Y_in).astype(np.int64)
    ix0, iy0 = np.minimum(fxi, nb - 1), np.minimum(fyi, nc - 1)
    nx = np.where(gx > 0, np.maximum(0, np.minimum(np.ceil(X_out).astype(np.int64) - 1, nb - 1) - fxi), 0)
    ny = np.where(gy > 0, np.maximum(0, np.minimum(np.ceil(Y_out).astype(np.int64) - 1, nc - 1) - fyi), 0)
    # Flat index (in this group's (b, c, a-slab) layout) of a flipped column: base + x̃·sx + ỹ·sy.
    SXc = nc * K1
    sx = np.where(fb, -SXc, SXc)
    sy = np.where(fc, -K1, K1)
    base = np.where(fb, (nb - 1) * SXc, 0) + np.where(fc, (nc - 1) * K1, 0)
    size = nb * nc * K1
    acc = _Acc(size, with_lengths)
    with np.errstate(divide="ignore", invalid="ignore"):
        hx = np.where(gx > 0, 1.0 / gx, 0.0)
        hy = np.where(gy > 0, 1.0 / gy, 0.0)
        rx = np.where(gx > 0, gy / gx, 0.0)  # ΔY per x crossing
        ry = np.where(gy > 0, gx / gy, 0.0)  # ΔX per y crossing
    mx1, my1 = fxi + 1, fyi + 1  # the first wall crossed along x, along y
    sx1 = s_in + (mx1 - X_in) * hx
    sy1 = s_in + (my1 - Y_in) * hy
    qx1 = Y_in + (mx1 - X_in) * rx  # Y at the first x crossing
    qy1 = X_in + (my1 - Y_in) * ry
    # Crossings too near the entry or the exit, and very short chords, go to the walk.
    n = len(o)
    skip = s_out - s_in < 4 * tol
    lastx = sx1 + (nx - 1) * hx
    lasty = sy1 + (ny - 1) * hy
    skip |= (nx > 0) & ((sx1 - s_in < tol) | (s_out - lastx < tol))
    skip |= (ny > 0) & ((sy1 - s_in < tol) | (s_out - lasty < tol))
    # Rays that need the walk's own arithmetic: a lateral slope so small that the rounding
    # of a coordinate (about eps_c cells) moves a crossing by more than tol, or an entry or
    # exit within tol of an inner wall that the ray moves across, however slowly.
    eps_c = 2e-15 * max(shape)
    skip |= (nx > 0) & (eps_c * np.maximum(hx, np.maximum(rx, 1.0)) > tol / 8)
    skip |= (ny > 0) & (eps_c * np.maximum(hy, np.maximum(ry, 1.0)) > tol / 8)
    for v, g_, nv in ((X_in, gx, nb), (X_out, gx, nb), (Y_in, gy, nc), (Y_out, gy, nc)):
        skip |= (g_ > 0) & (v > 0.5) & (v < nv - 0.5) & (np.abs(v - np.round(v)) < tol)
    bx = base + mx1 * sx
    by = base + my1 * sy
    fl_x = _pass(acc, nx, sx1, hx, qx1, rx, bx, sx, sy, w, tol, 1, skip, budget)
    skip |= fl_x
    fl_y = _pass(acc, ny, sy1, hy, qy1, ry, by, sy, sx, w, tol, 1, skip, budget)
    late = fl_y & (nx > 0)
    if late.any():  # flagged by y after x already counted them: take those x events back out
        _pass(acc, np.where(late, nx, 0), sx1, hx, qx1, rx, bx, sx, sy, w, tol, -1, np.zeros(n, bool), budget)
    skip |= fl_y
    ok = ~skip
    e_s = max(min_length, 1e-12) * da
    col0 = base + ix0 * sx + iy0 * sy
    col1 = base + (ix0 + nx) * sx + (iy0 + ny) * sy
    k_a = np.clip(np.floor(s_in + e_s).astype(np.int64), 0, na)
    k_b = np.clip(np.ceil(s_out - e_s).astype(np.int64), 0, na)
    wi = wv = None
    if with_lengths:
        ki = np.clip(np.floor(s_in).astype(np.int64), 0, na - 1)
        ko = np.clip(np.floor(s_out).astype(np.int64), 0, na - 1)
        fi, fo = (s_in - ki) * w, (s_out - ko) * w
        i0, i1 = (col0 + ki)[ok], (col1 + ko)[ok]
        wi = np.concatenate([i0, i0 + 1, i1, i1 + 1])
        wv = np.concatenate([(w - fi)[ok], fi[ok], -(w - fo)[ok], -fo[ok]])
    acc.direct((col0 + k_a)[ok], (col1 + k_b)[ok], wi, wv)
    acc.flush()
    perm = np.argsort([b, c, a])
    gc = np.cumsum(acc.counts.reshape(nb, nc, K1), axis=2)[:, :, :na]
    if neg:
        gc = gc[:, :, ::-1]
    gc = gc.transpose(perm)
    gl = None
    if with_lengths:
        gl = np.cumsum(acc.lengths.reshape(nb, nc, K1), axis=2)[:, :, :na]
        if neg:
            gl = gl[:, :, ::-1]
        gl = gl.transpose(perm)
    return np.flatnonzero(skip), gc, gl
