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
_FUSE = True  # fold the column offsets into σ where precision allows (tests turn it off)
_PAD = 4  # short runs of equal event counts are gathered, padded, into chunks of budget / _PAD


def _shift_add(D, C, s, sign):
    """D[i + s] += sign · C[i] wherever both indices are in range."""
    n = len(D)
    if s >= 0:
        dst, src = D[s:], C[: n - s]
    else:
        dst, src = D[: n + s], C[-s:n]
    (np.add if sign > 0 else np.subtract)(dst, src, out=dst)


class _Acc:
    """One dominant-axis group's difference arrays, in its (b, c, a-slab) layout.

    A crossing adds +1 at its index i (column B) and −1 at i + 1 − step (column A, one
    slab on), where ``step`` is the flat offset between the two columns; all crossings
    with the same ``step`` share one bincount of i, and the −1s are that histogram
    shifted. Path lengths likewise: (1 − f) w at i, f w at i + 1, minus both at i − step.
    Crossing indices wait in one buffer per (step, sign) (np.empty: pages are only
    touched as they fill) until _FLUSH of them are in.
    """

    def __init__(self, shape, a: int, neg: bool, with_lengths: bool):
        self.a, self.neg = a, neg
        b, c = [x for x in range(3) if x != a]
        self.dims = (shape[b], shape[c], shape[a] + 1)  # one spare slab: the −1 after the last
        self.perm = np.argsort([b, c, a])
        self.size = int(np.prod(self.dims))
        self.counts = np.zeros(self.size, dtype=np.int64)
        self.lengths = np.zeros(self.size) if with_lengths else None
        self.bufs = {}
        self.plus, self.minus, self.widx, self.wval = [], [], [], []

    def reserve(self, step: int, sign: int, n: int):
        """Views of the next ``n`` slots of the (step, sign) buffer: (indices, wr, wf)."""
        key = (step, sign)
        b = self.bufs.get(key)
        if b is not None and b[3] + n > len(b[0]):
            self._flush_key(key)
            b = None
        if b is None:
            cap = max(_FLUSH, n)
            lengths = self.lengths is not None
            b = self.bufs[key] = [np.empty(cap, dtype=np.intp), np.empty(cap) if lengths else None, None, 0]
            b[2] = np.empty(cap) if lengths else None
        i = b[3]
        b[3] = i + n
        if self.lengths is None:
            return b[0][i : i + n], None, None
        return b[0][i : i + n], b[1][i : i + n], b[2][i : i + n]

    def _flush_key(self, key):
        step, sign = key
        idx, wr, wf, n = self.bufs.pop(key)
        if n == 0:
            return
        m = self.size + 1  # the last slot collects padding elements
        C = np.bincount(idx[:n], minlength=m)[: self.size]
        _shift_add(self.counts, C, 0, sign)
        _shift_add(self.counts, C, 1 - step, -sign)
        if self.lengths is not None:
            Br = np.bincount(idx[:n], weights=wr[:n], minlength=m)[: self.size]
            Bf = np.bincount(idx[:n], weights=wf[:n], minlength=m)[: self.size]
            _shift_add(self.lengths, Br, 0, sign)
            _shift_add(self.lengths, Bf, 1, sign)
            _shift_add(self.lengths, Br, -step, -sign)
            _shift_add(self.lengths, Bf, 1 - step, -sign)

    def direct(self, plus, minus, widx=None, wval=None):
        self.plus.append(plus)
        self.minus.append(minus)
        if self.lengths is not None:
            self.widx.append(widx)
            self.wval.append(wval)

    def finish(self):
        """Counts and lengths (or None) of this group in grid order (C order of grid.shape)."""
        for key in list(self.bufs):
            self._flush_key(key)
        if self.plus:
            self.counts += np.bincount(np.concatenate(self.plus), minlength=self.size)
            self.counts -= np.bincount(np.concatenate(self.minus), minlength=self.size)
            if self.lengths is not None:
                self.lengths += np.bincount(
                    np.concatenate(self.widx), weights=np.concatenate(self.wval), minlength=self.size
                )
        out = []
        for D in (self.counts, self.lengths):
            if D is None:
                out.append(None)
                continue
            g = np.cumsum(D.reshape(self.dims), axis=2)[:, :, :-1]
            if self.neg:
                g = g[:, :, ::-1]
            out.append(g.transpose(self.perm))
        return out


def _chunks(n_sorted, budget):
    """Row ranges [i, j) of rays sorted by event count, each about ``budget`` elements.

    A run of rows with one count is cut into chunks of about ``budget`` elements (no
    padding). Runs too short for that (under budget / (2·_PAD) elements) are gathered
    into one chunk, padded to its longest row, up to budget / _PAD elements: the Python
    overhead of tiny chunks outweighs masking the padding. One pass over the runs."""
    n = len(n_sorted)
    if n == 0:
        return []
    cuts = (np.flatnonzero(n_sorted[1:] != n_sorted[:-1]) + 1).tolist()
    starts, ends = [0] + cuts, cuts + [n]
    out, pending = [], None  # first row of the chunk being gathered
    for a, b, v in zip(starts, ends, n_sorted[starts].tolist()):
        v = max(int(v), 1)
        if pending is not None:
            if (b - pending) * v <= budget // _PAD:
                continue  # the whole run joins the gathered chunk
            out.append((pending, a))
            pending = None
        if (b - a) * v < budget // (2 * _PAD) and b < n:
            pending = a
            continue
        step = max(1, budget // v)
        out.extend((k, min(k + step, b)) for k in range(a, b, step))
    if pending is not None:
        out.append((pending, n))
    return out


def _pass(acc, n_ev, s1, h, q1, r, base, step_b, step_o, w, tol, sign, skip, budget):
    """Crossings of one lateral axis for a group of rays; returns the rays flagged for the walk.

    Per ray: ``n_ev`` crossings at σ = s1 + e·h (e < n_ev), where the other lateral
    coordinate is q = q1 + e·r; the flat index of the column after crossing e, in the
    slab ⌊σ⌋, is base + e·step_b + ⌊q⌋·step_o + ⌊σ⌋. ``sign`` −1 takes them back out.

    Rays are ordered by (sign of step_b, event count) and taken about ``budget``
    crossings at a time, laid out event-major (row e holds crossing e of every ray of
    the chunk), so each numpy operation runs along the rays, in work arrays allocated
    once; σ and q come from one matrix product each, (e, 1) by (slope, start). Both
    coordinates are shifted by ``tol``: a crossing is clear of the slab planes and of the
    other axis' walls when the fractional parts of both shifted values are at least
    2·tol, and then their floors are the unshifted ones. Flat indices are formed in
    float64, exactly (integers far below 2⁵³).
    """
    flagged = np.zeros(len(n_ev), dtype=bool)
    rows = np.flatnonzero((n_ev > 0) & ~skip)
    if len(rows) == 0:
        return flagged
    nr = n_ev[rows]
    pos = step_b[rows] > 0
    if int(nr.max()) < 4096:  # one int16 key: numpy's stable sort is then a radix sort
        order = np.argsort((pos.astype(np.int16) << 12) | nr.astype(np.int16), kind="stable")
    else:
        order = np.lexsort((nr, pos))
    rows, pos = rows[order], pos[order]
    nr = nr[order]
    cut = int(np.searchsorted(pos, True))  # False (step_b < 0) first
    trash = float(acc.size)
    two = 2.0 * tol
    lengths = acc.lengths is not None
    # Folding the column offsets into σ costs its fractional part some precision: at most
    # five roundings (forming s1 + tol + base and h + step_b, then the product (e, 1)·(slope,
    # start), one or two) of values below 2·size (the offsets, and σ itself, below size
    # each), kept under tol / 16, so the test against 2·tol still leaves every accepted
    # crossing more than tol from a plane. Path lengths need the fraction itself, so they
    # never fold. The products are tiny matrix products (BLAS, single-threaded at this size);
    # a row's value may differ by an ulp with its place in the chunk, which moves no floor:
    # every accepted value is 2·tol from an integer.
    fuse = _FUSE and not lengths and 6.0 * 2.0 * acc.size * 2.0**-53 <= tol / 16
    for c0, c1 in ((0, cut), (cut, len(rows))):
        if c1 <= c0:
            continue
        seg, n_seg = rows[c0:c1], nr[c0:c1]
        sb = int(step_b[seg[0]])  # one value per sign: the group's column stride
        chunks = _chunks(n_seg, budget)
        sizes = [(j - i) * int(n_seg[j - 1]) for i, j in chunks]
        r_s, q1_s, so_s = r[seg], q1[seg] + tol, step_o[seg].astype(float)
        if fuse:  # σ' = (s1 + tol + base) + e·(h + step_b): ⌊σ'⌋ is the flat index less ⌊q⌋·step_o
            h_s, s1_s, base_s = h[seg] + sb, (s1[seg] + tol) + base[seg], None
        else:
            h_s, s1_s, base_s = h[seg], s1[seg] + tol, base[seg].astype(float)
        w_s = w[seg] if lengths else None
        e_all = np.arange(int(n_seg[-1]), dtype=float)
        E1 = np.column_stack([e_all, np.ones_like(e_all)])  # rows (e, 1): one product gives start + e·slope
        e_step = e_all * sb
        hs_s, rq_s = np.stack([h_s, s1_s]), np.stack([r_s, q1_s])
        work = np.empty((4, max(sizes)))
        for (i, j), nel in zip(chunks, sizes):
            M = int(n_seg[j - 1])
            sig, q, fl, flat = (work[k, :nel].reshape(M, j - i) for k in range(4))
            e = e_all[:M]
            np.matmul(E1[:M], hs_s[:, i:j], out=sig)
            np.floor(sig, out=fl)
            sig -= fl  # frac(σ + tol)
            np.matmul(E1[:M], rq_s[:, i:j], out=q)
            np.floor(q, out=flat)
            q -= flat  # frac(q + tol)
            flat *= so_s[i:j]
            flat += fl
            if not fuse:
                flat += base_s[i:j]
                flat += e_step[:M, None]
            ragged = int(n_seg[i]) != M
            valid = e[:, None] < n_seg[i:j] if ragged else None
            wrow = w_s[i:j] if lengths else None
            if sign > 0:
                # A crossing near a slab plane, or near a wall of the other axis (a near-corner,
                # or the box's side), is left to the exact walk.
                if ragged:
                    q[~valid] = 1.0
                    sig[~valid] = 1.0
                if min(q.min(), sig.min()) < two:  # the flagged rays' crossings go to the discarded slot
                    rb = np.flatnonzero(np.minimum(q, sig).min(axis=0) < two)
                    flagged[seg[i:j][rb]] = True
                    flat[:, rb] = trash
            if ragged:
                flat[~valid] = trash
            idx, wr, wf = acc.reserve(sb, sign, flat.size)
            np.copyto(idx.reshape(flat.shape), flat, casting="unsafe")
            if lengths:
                wf = wf.reshape(flat.shape)
                np.subtract(sig, tol, out=wf)  # the crossing's place in its slab, f
                wf *= wrow
                np.subtract(wrow, wf, out=wr.reshape(flat.shape))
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
    budget: int = 1 << 15,
    stats: dict | None = None,
    out=None,
    ray_chunk: int = 1 << 16,
):
    """Counts (flat, int64) and path lengths (flat, float64, or None) of rays o + t·d, t ∈ [t0, t1].

    Each ray is counted once in each cell it passes (single pieces: the caller
    de-duplicates rays made of several pieces). Same result as summing
    ``traverse(origins, dirs, t0, t1, grid, min_length=min_length)``. ``stats``, if given,
    receives ``walked``: how many rays were left to that walk. ``out`` = (counts, lengths)
    accumulates into those arrays (flat, grid.size) instead of new ones. Rays are set up
    ``ray_chunk`` at a time (their per-ray arrays then stay in cache); the crossings of
    all of them gather in each dominant-axis group's buffers.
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
    if stats is not None:
        stats["walked"] = 0
    if n_all == 0:
        return counts, plen
    lo, hi, cell = np.asarray(grid.lo, dtype=float), grid.hi, float(grid.cell)
    t0_all = np.broadcast_to(np.asarray(t0, dtype=float), (n_all,))
    t1_all = np.broadcast_to(np.asarray(t1, dtype=float), (n_all,))
    eps = max(min_length, 1e-12) * cell
    groups, walk = {}, []
    for start in range(0, n_all, ray_chunk):
        sl = slice(start, min(start + ray_chunk, n_all))
        # Column-major copies (transposed views of (3, n) arrays): every per-ray step reads
        # whole coordinates o[:, x], d[:, x], then contiguous.
        o, d = np.ascontiguousarray(o_all[sl].T).T, np.ascontiguousarray(d_all[sl].T).T
        t0c, t1c = t0_all[sl], t1_all[sl]
        ta, tb = clip_to_box(o, d, t0c, t1c, lo, hi)
        live = tb - ta > eps
        ax, ay, az = np.abs(d[:, 0]), np.abs(d[:, 1]), np.abs(d[:, 2])
        # The dominant axis (the first of equal ones, as argmax) and its direction.
        key = np.where(ax >= np.maximum(ay, az), 0, np.where(ay >= az, 2, 4)).astype(np.int8)
        key += (d[np.arange(len(d)), key // 2] < 0).view(np.int8)
        key[~live] = -1
        lo_k, hi_k = int(key.min()), int(key.max())
        for k in range(max(lo_k, 0), hi_k + 1):
            if lo_k == hi_k:
                sel = None  # every ray of the chunk: no copies
            else:
                sel = np.flatnonzero(key == k)
                if len(sel) == 0:
                    continue
            a, neg = k // 2, bool(k % 2)
            acc = groups.get(k)
            if acc is None:
                acc = groups[k] = _Acc(shape, a, neg, with_lengths)
            if sel is None:
                left = _group(acc, o, d, ta, tb, lo, cell, shape, min_length, tol, budget)
            else:
                left = sel[_group(acc, o[sel], d[sel], ta[sel], tb[sel], lo, cell, shape, min_length, tol, budget)]
            walk.append(start + left)
    c3 = counts.reshape(shape)
    p3 = plen.reshape(shape) if with_lengths else None
    for acc in groups.values():
        gc, gl = acc.finish()
        c3 += gc
        if with_lengths:
            p3 += gl
    walk = np.concatenate(walk) if walk else np.zeros(0, dtype=np.int64)
    if len(walk):
        for _, c, L in traverse(
            o_all[walk], d_all[walk], t0_all[walk], t1_all[walk], grid, min_length=min_length, with_rays=False
        ):
            c = c.astype(np.intp)
            if len(c) * 64 < grid.size:  # a few visits: added in place, not as whole-grid histograms
                np.add.at(counts, c, 1)
                if with_lengths:
                    np.add.at(plen, c, L)
                continue
            counts += np.bincount(c, minlength=grid.size)
            if with_lengths:
                plen += np.bincount(c, weights=L, minlength=grid.size)
    if stats is not None:
        stats["walked"] = len(walk)
    return counts, plen


def _group(acc, o, d, ta, tb, lo, cell, shape, min_length, tol, budget):
    """Events of rays of one dominant axis and direction into ``acc``; returns the indices left to the walk."""
    a, neg = acc.a, acc.neg
    with_lengths = acc.lengths is not None
    b, c = [x for x in range(3) if x != a]
    na, nb, nc = shape[a], shape[b], shape[c]
    K1 = na + 1

    # Everything below is formed in float64, integers included (exact far below 2⁵³), with no
    # masked ufuncs or np.where on the flips: with rays going both ways those masks are random,
    # and the branchy forms cost several times the arithmetic ones (same values, bit for bit).
    def cells(x, t):  # coordinate x of o + t·d, in cells from the grid's corner
        v = t * d[:, x]
        v += o[:, x]
        v -= lo[x]
        v /= cell
        return v

    s_in, s_out = cells(a, ta), cells(a, tb)
    for v in (s_in, s_out):
        if neg:
            np.subtract(na, v, out=v)
        np.maximum(v, 0.0, out=v)  # = np.clip(v, 0, na), twice as fast
        np.minimum(v, na, out=v)
    db, dc = d[:, b], d[:, c]
    fb, fc = db < 0, dc < 0
    sgn_b, sgn_c = fb * -2.0, fc * -2.0
    sgn_b += 1.0  # −1 where flipped, else 1
    sgn_c += 1.0
    off_b, off_c = fb * float(nb), fc * float(nc)

    def lateral(x, t, sgn, off, nv):  # flipped lateral coordinate (nv − v = −v + nv exactly), clipped to the box
        v = cells(x, t)
        v *= sgn
        v += off
        np.maximum(v, 0.0, out=v)
        return np.minimum(v, nv, out=v)

    X_in, X_out = lateral(b, ta, sgn_b, off_b, nb), lateral(b, tb, sgn_b, off_b, nb)
    Y_in, Y_out = lateral(c, ta, sgn_c, off_c, nc), lateral(c, tb, sgn_c, off_c, nc)
    da = np.abs(d[:, a])
    gx, gy = np.abs(db), np.abs(dc)
    gx /= da
    gy /= da
    w = cell / da
    fxi, fyi = np.floor(X_in), np.floor(Y_in)
    ix0, iy0 = np.minimum(fxi, nb - 1), np.minimum(fyi, nc - 1)
    movx, movy = gx > 0, gy > 0

    def n_crossed(v_out, fv, mov, nv):  # inner walls crossed: max(0, min(⌈v_out⌉ − 1, nv − 1) − ⌊v_in⌋) if moving
        k = np.ceil(v_out)
        k -= 1.0
        np.minimum(k, nv - 1, out=k)
        k -= fv
        np.maximum(k, 0.0, out=k)
        k *= mov
        return k

    nx_f, ny_f = n_crossed(X_out, fxi, movx, nb), n_crossed(Y_out, fyi, movy, nc)
    nx, ny = nx_f.astype(np.int64), ny_f.astype(np.int64)
    # Flat index (in this group's (b, c, a-slab) layout) of a flipped column: base + x̃·sx + ỹ·sy.
    SXc = nc * K1
    sx, sy = sgn_b * float(SXc), sgn_c * float(K1)
    base = fb * float((nb - 1) * SXc)
    base += fc * float((nc - 1) * K1)
    with np.errstate(divide="ignore", invalid="ignore"):
        hx = np.where(movx, 1.0 / gx, 0.0)
        hy = np.where(movy, 1.0 / gy, 0.0)
        rx = np.where(movx, gy / gx, 0.0)  # ΔY per x crossing
        ry = np.where(movy, gx / gy, 0.0)  # ΔX per y crossing
    mx1, my1 = fxi + 1.0, fyi + 1.0  # the first wall crossed along x, along y
    ex, ey = mx1 - X_in, my1 - Y_in
    sx1 = ex * hx
    sx1 += s_in
    sy1 = ey * hy
    sy1 += s_in
    qx1 = ex * rx  # Y at the first x crossing
    qx1 += Y_in
    qy1 = ey * ry
    qy1 += X_in
    # Crossings too near the entry or the exit, and very short chords, go to the walk.
    n = len(o)
    skip = s_out - s_in < 4 * tol
    hasx, hasy = nx > 0, ny > 0
    lastx = (nx_f - 1.0) * hx
    lastx += sx1
    lasty = (ny_f - 1.0) * hy
    lasty += sy1
    skip |= hasx & ((sx1 - s_in < tol) | (s_out - lastx < tol))
    skip |= hasy & ((sy1 - s_in < tol) | (s_out - lasty < tol))
    # Rays that need the walk's own arithmetic: a lateral slope so small that the rounding
    # of a coordinate (about eps_c cells) moves a crossing by more than tol, or an entry or
    # exit within tol of an inner wall that the ray moves across, however slowly.
    eps_c = 2e-15 * max(shape)
    skip |= hasx & (eps_c * np.maximum(hx, np.maximum(rx, 1.0)) > tol / 8)
    skip |= hasy & (eps_c * np.maximum(hy, np.maximum(ry, 1.0)) > tol / 8)
    for v, mov, nv in ((X_in, movx, nb), (X_out, movx, nb), (Y_in, movy, nc), (Y_out, movy, nc)):
        skip |= mov & (v > 0.5) & (v < nv - 0.5) & (np.abs(v - np.round(v)) < tol)
    bx = mx1 * sx
    bx += base
    by = my1 * sy
    by += base
    fl_x = _pass(acc, nx, sx1, hx, qx1, rx, bx, sx, sy, w, tol, 1, skip, budget)
    skip |= fl_x
    fl_y = _pass(acc, ny, sy1, hy, qy1, ry, by, sy, sx, w, tol, 1, skip, budget)
    late = fl_y & hasx
    if late.any():  # flagged by y after x already counted them: take those x events back out
        _pass(acc, np.where(late, nx, 0), sx1, hx, qx1, rx, bx, sx, sy, w, tol, -1, np.zeros(n, bool), budget)
    skip |= fl_y
    ok = ~skip
    e_s = max(min_length, 1e-12) * da
    col0 = base + ix0 * sx + iy0 * sy
    col1 = base + (ix0 + nx_f) * sx + (iy0 + ny_f) * sy

    def clipped(v, top):  # np.clip(v, 0, top), in place
        np.maximum(v, 0.0, out=v)
        return np.minimum(v, top, out=v)

    k_a = clipped(np.floor(s_in + e_s), na)
    k_b = clipped(np.ceil(s_out - e_s), na)
    wi = wv = None
    if with_lengths:
        ki = clipped(np.floor(s_in), na - 1)
        ko = clipped(np.floor(s_out), na - 1)
        fi, fo = (s_in - ki) * w, (s_out - ko) * w
        i0, i1 = (col0 + ki)[ok].astype(np.intp), (col1 + ko)[ok].astype(np.intp)
        wi = np.concatenate([i0, i0 + 1, i1, i1 + 1])
        wv = np.concatenate([(w - fi)[ok], fi[ok], -(w - fo)[ok], -fo[ok]])
    acc.direct((col0 + k_a)[ok].astype(np.intp), (col1 + k_b)[ok].astype(np.intp), wi, wv)
    return np.flatnonzero(skip)
