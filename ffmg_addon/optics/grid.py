"""The density grid and the focal body.

Each cell counts how many distinct incoming rays pass through it: every straight piece
of a ray's reflected path (hit → next hit, and the half-line from the last hit to the
grid's exit) is binned exactly, by column runs (runs.bin_rays) for rays of one piece and
by the cell walk (traversal.traverse) for rays of several, and a ray whose pieces cross
the same cell twice still counts once there. The path length per cell (the light's
summed length inside it, what optics packages' volume detectors report) adds every
piece; it is computed when first read.

Focal body (the paper's "shell-based Focal Body"): the cells whose count is at least
the floor ⌈min_density × incoming rays⌉, each with its density and its layer. Layers are
``layer_count`` bands of density from the highest count (layer 0) down to the floor;
the shell volume of layer j is every cell of layer ≤ j, i.e. every cell through which
rays of that band's lower threshold or more pass.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import partial

import numpy as np

from .errors import OpticsError
from .runs import bin_rays
from .threads import on_threads
from .traversal import GridSpec, check_memory, traverse

# int32 counts and float64 path lengths, kept; while binning, int64 totals and one dominant-axis
# group's int64/float64 difference arrays, their bincount histograms and cumulative sums.
BYTES_PER_CELL = 4 + 8 + 8 * 9
BOUNDS_CHUNK = 1 << 20  # rays per step of convergence_bounds


def grid_memory_bytes(shape) -> float:
    return float(np.prod(np.asarray(shape, dtype=float))) * BYTES_PER_CELL


def make_grid(lo, hi, resolution: int, max_memory_mb: float = 2048.0) -> GridSpec:
    """Cubic cells, ``resolution`` of them along the box's longest side; refuses a grid too big."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    resolution = int(resolution)
    if resolution < 1:
        raise OpticsError(f"The grid resolution must be at least 1, got {resolution}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi < lo):
        raise OpticsError("The grid's box is not a finite, non-empty box")
    ext = hi - lo
    longest = float(ext.max())
    if longest <= 0:
        raise OpticsError("The grid's box has no size")
    cell = longest / resolution
    shape = tuple(int(max(1, np.ceil(e / cell - 1e-9))) for e in ext)
    check_memory(grid_memory_bytes(shape), f"A density grid of {shape[0]}×{shape[1]}×{shape[2]} cells", max_memory_mb)
    centre = (lo + hi) / 2
    return GridSpec(centre - cell * np.asarray(shape) / 2, cell, shape)


def convergence_bounds(records, padding: float = 0.1, sources=None):
    """A box around where the reflected rays converge: (lo, hi).

    For each source, P is the point nearest (least squares) to all its reflected lines and
    a is the beam's mean reflected direction. Each ray contributes its closest approach
    (on the half-line beyond its last hit) to P, which spans the blur around P, and to the
    line through P along a, which spans the focal region along the beam (for a sphere,
    every axial crossing from the marginal one up to the paraxial focus). The box holds
    all of them, grown by ``padding`` × its size on every side (and is at least 2% of the
    typical hit-to-P distance across, so a perfect focus still gets a box).
    """
    v = np.asarray(records.valid)
    if not v.any():
        raise OpticsError("No ray hit the mirror, so there is no focal region to grid")
    src_all = np.asarray(records.source)
    hit, direction = records.hit, records.direction
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    scales = []

    def grow(box, hs, ds, t, where=True):  # the points hs + t·ds (where ``where``) into box, a coordinate at a time
        blo, bhi = box
        for k in range(3):
            p = hs[:, k] + t * ds[:, k]
            blo[k] = min(blo[k], p.min(initial=np.inf, where=where))
            bhi[k] = max(bhi[k], p.max(initial=-np.inf, where=where))

    def near_point(part, P, a, along, keep):  # closest approaches to P; the pieces the line step reuses (if keep)
        hs, ds = hit[part], direction[part]
        box = (np.full(3, np.inf), np.full(3, -np.inf))
        w0 = hs - P
        dd = np.einsum("ij,ij->i", w0, ds)
        grow(box, hs, ds, np.maximum(0.0, -dd))
        norm = np.sqrt(w0[:, 0] ** 2 + w0[:, 1] ** 2 + w0[:, 2] ** 2)  # = np.linalg.norm(w0, axis=1)
        kept, dmax = None, 0.0
        if along:
            ba = ds @ a
            denom = 1 - ba**2  # sin² of the angle to the line
            dmax = float(denom.max())
            kept = (w0, dd, ba, denom) if keep else None
        return box, norm, kept, dmax

    def near_line(part, P, a, kept, dmax):  # closest approaches to the line through P along a
        hs, ds = hit[part], direction[part]
        box = (np.full(3, np.inf), np.full(3, -np.inf))
        if kept is not None:
            w0, dd, ba, denom = kept
        else:
            w0 = hs - P
            ba, dd = ds @ a, np.einsum("ij,ij->i", ds, w0)
            denom = 1 - ba**2
        e = w0 @ a
        # Rays nearly parallel to the line have no well-defined closest approach to it.
        steep = denom > max(1e-12, 0.01 * dmax)
        with np.errstate(divide="ignore", invalid="ignore"):
            tl = ba * e
            tl -= dd
            tl /= denom
            np.maximum(tl, 0.0, out=tl)
            grow(box, hs, ds, tl, True if steep.all() else steep)
        return box

    def merge(box):
        np.minimum(lo, box[0], out=lo)
        np.maximum(hi, box[1], out=hi)

    s_min, s_max = int(src_all.min()), int(src_all.max())
    every = bool(v.all())
    # Chunks of BOUNDS_CHUNK rays keep the working memory bounded; up to that many rays per
    # source the sums are formed exactly as in one piece. All rays in one piece: no copies,
    # and from BOUNDS_THREAD_MIN rays the closest approaches (minima, maxima and norms, the
    # same in any order) are taken in two halves on two threads.
    for s in [s_min] if s_min == s_max else np.unique(src_all[v]):
        if every and s_min == s_max and len(v) <= BOUNDS_CHUNK:
            count, parts = len(v), [slice(None)]
            half = count // 2
            spans = [slice(0, half), slice(half, count)] if count >= BOUNDS_THREAD_MIN else parts
        else:
            idx = np.flatnonzero(v & (src_all == s))
            count = len(idx)
            parts = [idx[i : i + BOUNDS_CHUNK] for i in range(0, count, BOUNDS_CHUNK)]
            spans = parts
        # Σ (I − d dᵀ) P = Σ (I − d dᵀ) h
        M, b, dsum = count * np.eye(3), np.zeros(3), np.zeros(3)
        for part in parts:
            hs, ds = hit[part], direction[part]
            M = M - ds.T @ ds
            # np.einsum("ij->j", x) sums the rows in the same order as x.sum(axis=0), 4× faster.
            b = b + np.einsum("ij->j", hs) - ds.T @ np.einsum("ij,ij->i", ds, hs)
            dsum = dsum + np.einsum("ij->j", ds)
        try:
            P = np.linalg.solve(M, b)
        except np.linalg.LinAlgError:
            P = sum(hit[part].sum(axis=0) for part in parts) / count
        a = dsum / count
        along = np.linalg.norm(a) > 1e-9
        if along:
            a = a / np.linalg.norm(a)
        one = len(spans) == 1 or spans is not parts  # the pieces fit in memory together
        first = on_threads([partial(near_point, sp, P, a, along, one) for sp in spans], spans is not parts)
        for box, _, _, _ in first:
            merge(box)
        dmax = max(d for _, _, _, d in first)
        if along:
            jobs = [partial(near_line, sp, P, a, r[2], dmax) for sp, r in zip(spans, first)]
            for box in on_threads(jobs, spans is not parts):
                merge(box)
        norms = [r[1] for r in first]
        scales.append(np.median(norms[0] if len(norms) == 1 else np.concatenate(norms)))
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    half = np.maximum(half, 0.01 * float(np.median(scales)))
    half = half * (1 + 2 * padding)
    return centre - half, centre + half


BOUNDS_THREAD_MIN = 100_000  # rays from which convergence_bounds takes its closest approaches on two threads


class DensityGrid:
    """Distinct rays per cell (``counts``, int32, shape grid.shape) and the summed light path
    inside each cell (``path_length``, float64), the latter computed when first read
    unless asked for up front."""

    def __init__(self, grid: GridSpec, counts: np.ndarray, path_length=None, compute_path_length=None):
        self.grid = grid
        self.counts = counts
        self._path_length = path_length
        self._compute = compute_path_length

    @property
    def path_length(self) -> np.ndarray:
        if self._path_length is None and self._compute is not None:
            self._path_length = self._compute()
            self._compute = None
        return self._path_length


RAY_CHUNK = 1 << 18  # rays binned per call: working memory stays bounded


def _pieces(records, include_incoming: bool):
    """Masks of the valid rays that are one straight piece (binned directly from the hit
    along the final direction) and of those with several pieces."""
    v = np.asarray(records.valid)
    b = records.bounces if records.bounces is not None else v.astype(int)
    single = v & (np.asarray(b) == 1) & (not include_incoming)
    return single, v & ~single


# Binning runs on two threads (numpy releases the GIL in its loops; on two cores ~1.4× faster)
# for at least THREAD_MIN_RAYS rays on grids of at most THREAD_MAX_CELLS cells (each thread
# keeps its own counts and difference arrays).
THREAD_MIN_RAYS = 50_000
THREAD_MAX_CELLS = 1 << 23


def _binning_threads(n_rays: int, grid) -> int:
    if n_rays < THREAD_MIN_RAYS or grid.size > THREAD_MAX_CELLS:
        return 1
    return max(1, min(2, os.cpu_count() or 1))


def _bin_single(records, grid, idx, counts, plen, chunk=RAY_CHUNK, threads=None):
    """Bin the one-piece rays idx into counts (and plen), ``chunk`` rays per call. On two threads
    each chunk is halved and each thread bins its halves into arrays of its own, added at the
    end: the counts are the same; path lengths are summed in another order (rounding level)."""
    threads = _binning_threads(len(idx), grid) if threads is None else threads
    every = len(idx) == len(records)  # idx is then 0, 1, …: slices, no copies
    step = chunk if threads < 2 else max(1, min(chunk // 2, -(-len(idx) // 2)))  # balanced halves
    parts = [slice(s, min(s + step, len(idx))) if every else idx[s : s + step] for s in range(0, len(idx), step)]
    lengths = plen is not None

    def work(out, mine):
        for sel in mine:
            bin_rays(records.hit[sel], records.direction[sel], 0.0, np.inf, grid, with_lengths=lengths, out=out)

    if threads < 2 or len(parts) < 2:
        work((counts, plen), parts)
        return
    other = (np.zeros_like(counts), np.zeros_like(plen) if lengths else None)
    on_threads([partial(work, (counts, plen), parts[0::2]), partial(work, other, parts[1::2])], name="ffmg-binning")
    counts += other[0]
    if lengths:
        plen += other[1]


def _path_lengths(records, grid: GridSpec, include_incoming: bool) -> np.ndarray:
    """Summed length of every piece of light inside each cell (no de-duplication needed)."""
    single, multi = _pieces(records, include_incoming)
    counts = np.zeros(grid.size, dtype=np.int64)
    plen = np.zeros(grid.size)
    _bin_single(records, grid, np.flatnonzero(single), counts, plen)
    if multi.any():
        _, start, dirs, length = records.segments(include_incoming, rays=multi)
        bin_rays(start, dirs, 0.0, length, grid, with_lengths=True, out=(counts, plen))
    return plen.reshape(grid.shape)


def density_grid(
    records,
    grid: GridSpec,
    include_incoming: bool = False,
    max_memory_mb: float = 2048.0,
    chunk: int = 32768,
    path_lengths: bool | None = None,
) -> DensityGrid:
    """Count each ray once in each cell it passes, and the path length per cell.

    Rays of one straight piece (the usual case: one reflection, incoming light not
    counted) are binned by column runs (runs.bin_rays), RAY_CHUNK at a time; rays of
    several pieces are walked cell by cell (traversal.traverse) and de-duplicated, so a
    ray whose pieces share a cell still counts once there. ``path_lengths`` True
    computes the lengths now, False never, None (default) when ``path_length`` is first read.
    """
    check_memory(grid_memory_bytes(grid.shape), "The density grid", max_memory_mb)
    ncell = grid.size
    now = path_lengths is True
    single, multi = _pieces(records, include_incoming)
    counts = np.zeros(ncell, dtype=np.int64)
    plen = np.zeros(ncell) if now else None
    _bin_single(records, grid, np.flatnonzero(single), counts, plen)
    if multi.any():
        ray, start, dirs, length = records.segments(include_incoming, rays=multi)
        pairs = []
        for r, c, L in traverse(start, dirs, 0.0, length, grid, chunk=chunk):
            c = c.astype(np.intp)  # bincount converts to intp anyway: once, not twice
            if now:
                plen += np.bincount(c, weights=L, minlength=ncell)
            pairs.append(ray[r].astype(np.int64) * ncell + c)
        if pairs:
            u = np.unique(np.concatenate(pairs))
            counts += np.bincount(u % ncell, minlength=ncell)
    counts = counts.astype(np.int32).reshape(grid.shape)
    if now:
        return DensityGrid(grid, counts, plen.reshape(grid.shape))
    if path_lengths is None:
        return DensityGrid(grid, counts, compute_path_length=lambda: _path_lengths(records, grid, include_incoming))
    return DensityGrid(grid, counts)


# The automatic box grows by whole cells (same lattice, same cell size, so counts inside stay
# exactly what they were) on every side whose boundary layer holds a cell at or above the floor:
# a box that cuts a sphere's caustic ring gives the round focal body a square footprint.
GROW_ROUNDS = 8
GROW_LIMIT = 4  # the grown grid's longest side, at most this many times the requested resolution
# The first round adds a sixteenth of the grid's cells along the axis (at least two), each later
# round twice as many as the one before: the body usually overhangs the box by a layer or two,
# and every added layer is binned afresh for every ray that crosses it.
GROW_FIRST = 16
WHOLE_SHELL_BOXES = 2  # a growth that needs more boxes than this bins the grown grid whole


def growth_steps(shape, round_: int) -> np.ndarray:
    """Cells a side grows by along each axis in growth round ``round_`` (0 first) of a grid of ``shape``."""
    return np.array([max(2, int(np.ceil(n / GROW_FIRST))) << round_ for n in shape], dtype=np.int64)


def boundary_growth(counts, floor: int, steps=None) -> np.ndarray:
    """Cells to add (3 × 2: per axis, below and above) so the boundary layers come under ``floor``.

    A side whose outermost layer has a cell at or above the floor gains ``steps[axis]`` cells
    (default: growth_steps of the first round)."""
    counts = np.asarray(counts)
    steps = growth_steps(counts.shape, 0) if steps is None else steps
    add = np.zeros((3, 2), dtype=np.int64)
    for a in range(3):
        n = counts.shape[a]
        step = int(steps[a])
        for side, index in ((0, 0), (1, n - 1)):
            if np.take(counts, index, axis=a).max(initial=0) >= floor:
                add[a, side] = step
    return add


def _shell_slabs(shape, add, order=(0, 1, 2)):
    """The grown grid less the old one as at most six disjoint boxes, (axis, side, box) with box
    the (start, stop) index ranges per axis in the grown grid, the slabs of the axes in
    ``order``. The first axis' two slabs take the whole of the other two axes; the second's,
    the old range of the first; the last's, the old ranges of both others."""
    shape, add = np.asarray(shape), np.asarray(add)
    new = shape + add.sum(axis=1)
    old = [(int(add[a, 0]), int(add[a, 0] + shape[a])) for a in range(3)]
    place = {a: i for i, a in enumerate(order)}
    slabs = []
    for a in order:
        ranges = [old[b] if place[b] < place[a] else (0, int(new[b])) for b in range(3)]
        for side in (0, 1):
            span = (0, old[a][0]) if side == 0 else (old[a][1], int(new[a]))
            if span[1] > span[0]:
                box = list(ranges)
                box[a] = span
                slabs.append((a, side, box))
    return slabs


def _shell_boxes(shape, add, order=(0, 1, 2)):
    """The boxes of _shell_slabs."""
    return [box for _, _, box in _shell_slabs(shape, add, order)]


def _grown_counts(records, grid, counts, add, include_incoming, max_memory_mb, ahead=None):
    """Counts on ``grid`` grown by ``add`` cells: the old counts where they were, and only the
    added shell binned afresh (a ray's count in a cell depends on that cell alone).

    ``ahead`` = (axis, side, counts): the cells already counted on that side of ``grid`` along
    that axis (as many layers as ``counts`` has there beyond the grid), used where ``add`` grows
    that side by exactly that many."""
    shape = np.asarray(grid.shape) + add.sum(axis=1)
    out = np.zeros(tuple(int(x) for x in shape), dtype=np.int32)
    o = add[:, 0]
    out[o[0] : o[0] + grid.shape[0], o[1] : o[1] + grid.shape[1], o[2] : o[2] + grid.shape[2]] = counts
    lo = grid.lo - o * grid.cell
    known, order = None, (0, 1, 2)
    if ahead is not None:
        axis, ahead_side, beyond = ahead
        layers = beyond.shape[axis] - grid.shape[axis]
        if add[axis, ahead_side] == layers:
            # That side's slab goes last, over the old ranges of the other axes: the cells counted ahead.
            order = tuple(b for b in range(3) if b != axis) + (axis,)
            span = slice(0, layers) if ahead_side == 0 else slice(grid.shape[axis], grid.shape[axis] + layers)
            known = (axis, ahead_side, beyond[tuple(span if b == axis else slice(None) for b in range(3))])
    slabs = _shell_slabs(grid.shape, add, order)
    grown = GridSpec(lo, grid.cell, tuple(int(x) for x in shape))
    if sum(known is None or (a, side) != known[:2] for a, side, _ in slabs) > WHOLE_SHELL_BOXES:
        # Each slab is a pass of its own over every ray that crosses it: past a few, one pass
        # over the whole grown grid costs less (a coarse grid's rays cross few cells each).
        return grown, density_grid(records, grown, include_incoming, max_memory_mb, path_lengths=False).counts
    for a, side, box in slabs:
        where = tuple(slice(b[0], b[1]) for b in box)
        if known is not None and (a, side) == known[:2]:
            out[where] = known[2]
            continue
        start = np.array([b[0] for b in box])
        part = GridSpec(lo + start * grid.cell, grid.cell, tuple(int(b[1] - b[0]) for b in box))
        out[where] = density_grid(records, part, include_incoming, max_memory_mb, path_lengths=False).counts
    return grown, out


def exit_side(records):
    """(axis, side) of the box the reflected light mostly leaves through: the axis of its mean
    direction's largest component, and that component's sign (side 1: towards +axis)."""
    v = np.asarray(records.valid)
    d = records.direction if v.all() else records.direction[v]
    mean = np.einsum("ij->j", d)
    axis = int(np.argmax(np.abs(mean)))
    return axis, int(mean[axis] > 0)


def fitted_density(records, lo, hi, params, floor: int, grow: bool = True, ahead: bool = True):
    """(DensityGrid, rounds grown, clipped) on the box [lo, hi] made into a grid, grown (with
    ``grow``) until no boundary cell reaches the floor; ``clipped`` says the boundary still
    had such cells when growing stopped (GROW_ROUNDS, GROW_LIMIT or the memory limit).

    With ``ahead``, the first pass also counts the first growth step's layers on the side the
    light leaves through (exit_side): a converging beam's body usually overhangs the box there,
    and those layers then come with the first pass's rays set up once, not with a pass of
    their own. Unneeded, they are dropped: the result is the same either way."""
    grid = make_grid(lo, hi, params.grid_resolution, params.max_memory_mb)
    limit = GROW_LIMIT * max(int(params.grid_resolution), max(grid.shape))
    first_shape = grid.shape
    extra = None
    if grow and ahead:
        axis, side = exit_side(records)
        extra = np.zeros((3, 2), dtype=np.int64)
        extra[axis, side] = growth_steps(first_shape, 0)[axis]
        shape = np.asarray(grid.shape) + extra.sum(axis=1)
        if grid_memory_bytes(shape) / 2**20 > params.max_memory_mb or shape.max() > limit:
            extra = None
    if extra is None:
        counts = density_grid(records, grid, params.count_incoming, params.max_memory_mb, path_lengths=False).counts
        beyond = None
    else:
        shape = tuple(int(x) for x in np.asarray(grid.shape) + extra.sum(axis=1))
        wide = GridSpec(grid.lo - extra[:, 0] * grid.cell, grid.cell, shape)
        beyond = density_grid(records, wide, params.count_incoming, params.max_memory_mb, path_lengths=False).counts
        own = tuple(slice(int(extra[b, 0]), int(extra[b, 0]) + grid.shape[b]) for b in range(3))
        counts = beyond[own]
    rounds, clipped = 0, False
    while True:
        add = boundary_growth(counts, floor, growth_steps(first_shape, rounds))
        if not add.any():
            break
        shape = np.asarray(grid.shape) + add.sum(axis=1)
        too_big = grid_memory_bytes(shape) / 2**20 > params.max_memory_mb or shape.max() > limit
        if not grow or rounds == GROW_ROUNDS or too_big:
            clipped = True
            break
        known = None if rounds or beyond is None else (axis, side, beyond)
        grid, counts = _grown_counts(records, grid, counts, add, params.count_incoming, params.max_memory_mb, known)
        rounds += 1
    if beyond is not None and rounds == 0:
        counts = np.ascontiguousarray(counts)  # the grid's own cells, not a view of the wider count
    final = grid
    dg = DensityGrid(final, counts, compute_path_length=lambda: _path_lengths(records, final, params.count_incoming))
    return dg, rounds, clipped


@dataclass
class FocalBody:
    centers: np.ndarray  # (N, 3) cell centres
    density: np.ndarray  # (N,) int: rays through the cell
    layer: np.ndarray  # (N,) int: 0 = densest band … layer_count − 1 = the floor's band
    thresholds: np.ndarray  # (layer_count,) lower density bound of each layer
    floor: int


def density_floor(ray_count: int, min_density: float) -> int:
    return max(1, int(np.ceil(min_density * ray_count - 1e-9)))


def focal_body(
    counts, grid: GridSpec, ray_count: int, min_density: float = 0.01, layer_count: int = 8, spacing: str = "LINEAR"
) -> FocalBody:
    """Cells at or above the floor, with density and shell layer (see the module notes)."""
    if layer_count < 1:
        raise OpticsError(f"layer_count must be at least 1, got {layer_count}")
    flat = np.asarray(counts).ravel()
    floor = density_floor(ray_count, min_density)
    top = int(flat.max()) if flat.size else 0
    idx = np.flatnonzero(flat >= floor)
    dens = flat[idx].astype(np.int64)
    if spacing == "LOG":
        f = lambda x: np.log(np.asarray(x, dtype=float))  # noqa: E731
    elif spacing == "LINEAR":
        f = lambda x: np.asarray(x, dtype=float)  # noqa: E731
    else:
        raise OpticsError(f"Unknown layer spacing {spacing!r}; expected LINEAR or LOG")
    if len(idx) == 0 or top <= floor:
        layer = np.zeros(len(idx), dtype=np.int64)
        thresholds = np.full(layer_count, floor, dtype=float)
    else:
        span = f(top) - f(floor)
        layer = np.clip(np.floor((f(top) - f(dens)) / span * layer_count), 0, layer_count - 1).astype(np.int64)
        j = np.arange(1, layer_count + 1)
        lvl = f(top) - j * span / layer_count
        thresholds = np.exp(lvl) if spacing == "LOG" else lvl
    return FocalBody(grid.centers(idx), dens, layer, thresholds, floor)
