"""Exact traversal of rays through a uniform grid (Amanatides & Woo 1987), vectorized.

All rays of a chunk step together: at each step every ray leaves its current cell
through the nearest of its three next cell walls. Each ray therefore visits each cell
at most once, and the visit's length is the exact length of the ray inside the cell.
Visits shorter than ``1e-9`` of a cell (a ray grazing an edge or a corner, or a start
exactly on a wall) are dropped, so a ray through a cell corner is counted in the cells
it actually crosses and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import OpticsError

_NEVER = 1e300


@dataclass(frozen=True)
class GridSpec:
    """A box of shape[0] × shape[1] × shape[2] cubic cells of edge ``cell`` starting at ``lo``."""

    lo: np.ndarray
    cell: float
    shape: tuple[int, int, int]

    @property
    def hi(self) -> np.ndarray:
        return self.lo + self.cell * np.asarray(self.shape)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def centers(self, flat: np.ndarray) -> np.ndarray:
        """Cell centres (N×3) of flat (C-order) cell indices."""
        ijk = np.stack(np.unravel_index(np.asarray(flat), self.shape), axis=1)
        return self.lo + (ijk + 0.5) * self.cell


def clip_to_box(origins, dirs, t0, t1, lo, hi):
    """Parameter interval [ta, tb] of each ray inside the box, intersected with [t0, t1]."""
    o = np.asarray(origins, dtype=float)
    d = np.asarray(dirs, dtype=float)
    ta = np.array(np.broadcast_to(t0, len(o)), dtype=float)
    tb = np.array(np.broadcast_to(t1, len(o)), dtype=float)
    for a in range(3):
        da, oa = d[:, a], o[:, a]
        with np.errstate(divide="ignore", invalid="ignore"):
            s1 = lo[a] - oa
            s1 /= da
            s2 = hi[a] - oa
            s2 /= da
        near = np.minimum(s1, s2)
        far = np.maximum(s1, s2, out=s1)
        zero = np.flatnonzero(da == 0)
        if len(zero):  # parallel to the slab: all of the line or none of it
            inside = (oa[zero] >= lo[a]) & (oa[zero] <= hi[a])
            near[zero] = np.where(inside, -np.inf, np.inf)
            far[zero] = np.where(inside, np.inf, -np.inf)
        np.maximum(ta, near, out=ta)
        np.minimum(tb, far, out=tb)
    return ta, tb


def traverse(
    origins, dirs, t0, t1, grid: GridSpec, chunk: int = 32768, min_length: float = 1e-9, with_rays: bool = True
):
    """Yield (ray_index, flat_cell, length) arrays of every cell visit, chunk by chunk.

    Rays are o + t·d for t in [t0, t1] (t1 may be inf: a half-line to the grid's exit);
    ``dirs`` must be unit vectors for ``length`` to be a distance.
    """
    o_all = np.asarray(origins, dtype=float)
    d_all = np.asarray(dirs, dtype=float)
    n_all = len(o_all)
    lo = np.asarray(grid.lo, dtype=float)
    shape = np.asarray(grid.shape, dtype=np.int64)
    if n_all == 0:
        return
    ta_all, tb_all = clip_to_box(o_all, d_all, t0, t1, lo, grid.hi)
    eps = max(min_length, 1e-12) * grid.cell  # never 0: round-off visits past the exit must drop
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    for start in range(0, n_all, chunk):
        sl = slice(start, min(start + chunk, n_all))
        ta, tb = ta_all[sl], tb_all[sl]
        keep = np.flatnonzero(tb - ta > eps)
        if len(keep) == 0:
            continue
        o, d, t_cur, t_end = o_all[sl][keep], d_all[sl][keep], ta[keep], tb[keep]
        ray = keep + start
        p = o + t_cur[:, None] * d
        idx = np.clip(np.floor((p - lo) / grid.cell).astype(np.int64), 0, shape - 1)
        step = np.sign(d).astype(np.int64)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            wall = lo + (idx + (step > 0)) * grid.cell
            # A huge finite time (not inf) for axes the ray does not move along: inf · 0 is NaN.
            tmax = np.where(step != 0, (wall - o) * inv, _NEVER)
            # An entry point rounded onto the far side of a wall the ray crosses at (or just
            # before) its entry puts that wall behind it: cross it at the entry, not earlier.
            np.maximum(tmax, t_cur[:, None], out=tmax)
            tdelta = np.where(step != 0, grid.cell * np.abs(inv), _NEVER)
        # The grid exit is already in t_end (clip_to_box), so a ray stops when its next wall
        # lies beyond t_end; a wall crossed at the exit by round-off leaves a visit shorter
        # than eps, which is dropped like any other grazing visit.
        # Flat indices in int32 (grids are far below 2³¹ cells): a third faster than int64 here.
        itype = np.int32 if grid.size < 2**31 else np.int64
        flat = (idx @ strides).astype(itype)
        dflat = (step * strides).astype(itype)
        tx, ty, tz = (np.ascontiguousarray(tmax[:, a]) for a in range(3))
        dx, dy, dz = (np.ascontiguousarray(tdelta[:, a]) for a in range(3))
        fx, fy, fz = (np.ascontiguousarray(dflat[:, a]) for a in range(3))
        out_r, out_c, out_l = [], [], []
        n = len(ray)
        while n:
            # Leave through the nearest wall; on an exact tie (a corner or an edge) step
            # through every tied wall at once, so the cells touched only there are skipped.
            t_wall = np.minimum(np.minimum(tx, ty), tz)
            length = np.minimum(t_wall, t_end)
            length -= t_cur
            good = length > eps
            if with_rays:
                out_r.append(ray[good])
            out_c.append(flat[good])
            out_l.append(length[good])
            t_cur = t_wall
            # (Multiplying by the masks is several times faster than ufunc ``where=``.)
            for t_a, d_a, f_a in ((tx, dx, fx), (ty, dy, fy), (tz, dz, fz)):
                m = t_a == t_wall
                t_a += d_a * m
                flat += f_a * m
            alive = t_wall < t_end
            n_alive = int(np.count_nonzero(alive))
            if n_alive < 0.8 * n:
                sel = np.flatnonzero(alive)
                ray, flat, t_cur, t_end = ray[sel], flat[sel], t_cur[sel], t_end[sel]
                tx, ty, tz, dx, dy, dz, fx, fy, fz = (a[sel] for a in (tx, ty, tz, dx, dy, dz, fx, fy, fz))
                n = n_alive
            elif n_alive < n:
                # Dead rays stay in the chunk but emit only negative lengths from now on.
                t_end = np.where(alive, t_end, -np.inf)
        yield (np.concatenate(out_r) if with_rays else None), np.concatenate(out_c), np.concatenate(out_l)


def check_memory(n_bytes: float, what: str, limit_mb: float) -> None:
    """Raise OpticsError before allocating ``n_bytes`` if that exceeds ``limit_mb`` MiB."""
    mb = n_bytes / 2**20
    if mb > limit_mb:
        raise OpticsError(
            f"{what} would need about {mb:,.0f} MiB, more than the limit of {limit_mb:,.0f} MiB: "
            "lower the resolution or the ray count, or raise the memory limit"
        )
