"""Segmented mirrors and arrays of small mirrors, as triangle meshes with a per-face segment id.

* ``segmented_mirror``: a parent surface cut into concentric rings or hexagonal tiles
  (by each face's centroid), optionally with gaps between segments, and each segment
  tilted (a random rotation about its own centroid, ``tilt`` degrees RMS, seeded) and
  displaced along the axis (piston, uniform in ±``piston``). Segments are unwelded so
  they move independently; their vertex normals are the parent's exact normals, rotated
  with the segment.
* ``mirror_array``: nx × ny small mirrors on the plane z = 0, each a copy of ``surface``
  whose axis is turned to send light arriving along −Z to a common point F: its normal
  bisects +Z and the direction to F, and its radius of curvature is 2·|F − p| unless one
  is given.

Both return (vertices, faces, vertex normals, segment per face), in the local frame.
"""

from __future__ import annotations

import numpy as np

from ..mirrors import MirrorSurface, mirror_mesh
from .errors import OpticsError

LAYOUTS = (
    ("RINGS", "Rings", "Concentric annular rings of equal width"),
    ("HEX", "Hexagonal tiles", "Hexagonal tiles of a given size across flats"),
)


def _rotation(axis, angle):
    """Rotation matrices (N×3×3) about unit axes (N×3) by angles (N,) — Rodrigues."""
    k = np.asarray(axis, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    K = np.zeros((len(k), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 0] = -k[:, 2], k[:, 1], k[:, 2]
    K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = -k[:, 0], -k[:, 1], k[:, 0]
    return np.eye(3) + s[:, None, None] * K + (1 - c)[:, None, None] * (K @ K)


def _hex_ids(x, y, size):
    """Hexagon (flat-to-flat ``size``) of each point: integer cube coordinates and distance to its rim."""
    R = size / np.sqrt(3)  # circumradius of a pointy-top hexagon
    q = (np.sqrt(3) / 3 * x - y / 3) / R
    r = (2 / 3 * y) / R
    cx, cz = q, r
    cy = -cx - cz
    rx, ry, rz = np.round(cx), np.round(cy), np.round(cz)
    dx, dy, dz = np.abs(rx - cx), np.abs(ry - cy), np.abs(rz - cz)
    fix_x = (dx > dy) & (dx > dz)
    fix_y = ~fix_x & (dy > dz)
    rx = np.where(fix_x, -ry - rz, rx)
    ry = np.where(fix_y, -rx - rz, ry)
    rz = np.where(~fix_x & ~fix_y, -rx - ry, rz)
    # Centre of the tile, and the distance to its rim along the nearest apothem direction.
    hx = R * np.sqrt(3) * (rx + rz / 2)
    hy = R * 1.5 * rz
    px, py = x - hx, y - hy
    ang = np.arange(6) * np.pi / 3 + np.pi / 6
    proj = np.abs(px[:, None] * np.cos(ang) + py[:, None] * np.sin(ang)).max(axis=1)
    return np.stack([rx, rz], axis=1).astype(np.int64), size / 2 - proj


def _unweld(verts, faces, normals, seg):
    """Give every segment its own copy of its vertices."""
    key = seg[:, None] * len(verts) + faces  # (segment, vertex) pairs
    uniq, inv = np.unique(key.ravel(), return_inverse=True)
    src = uniq % len(verts)
    return verts[src], inv.reshape(-1, 3), normals[src], seg


def _move_segments(verts, faces, normals, seg, tilt_deg, piston, seed):
    n_seg = int(seg.max()) + 1
    if tilt_deg <= 0 and piston <= 0:
        return verts, normals
    rng = np.random.default_rng(seed)
    vseg = np.zeros(len(verts), dtype=np.int64)
    vseg[faces.ravel()] = np.repeat(seg, 3)
    counts = np.maximum(np.bincount(vseg, minlength=n_seg), 1)
    cen = np.stack([np.bincount(vseg, weights=verts[:, i], minlength=n_seg) for i in range(3)], 1) / counts[:, None]
    phi = rng.uniform(0, 2 * np.pi, n_seg)
    axis = np.stack([np.cos(phi), np.sin(phi), np.zeros(n_seg)], axis=1)
    ang = np.radians(tilt_deg) * rng.standard_normal(n_seg) if tilt_deg > 0 else np.zeros(n_seg)
    rot = _rotation(axis, ang)
    shift = rng.uniform(-piston, piston, n_seg) if piston > 0 else np.zeros(n_seg)
    rel = verts - cen[vseg]
    out = np.einsum("nij,nj->ni", rot[vseg], rel) + cen[vseg]
    out[:, 2] += shift[vseg]
    nrm = np.einsum("nij,nj->ni", rot[vseg], normals)
    return out, nrm


def segmented_mirror(
    surface: MirrorSurface,
    layout: str = "RINGS",
    rings: int = 3,
    tile: float = 0.0,
    gap: float = 0.0,
    tilt: float = 0.0,
    piston: float = 0.0,
    seed: int = 0,
    resolution: int = 48,
):
    """A mirror cut into segments: (vertices, faces, vertex normals, segment per face)."""
    surface.validate()
    if surface.shape == "CYLINDRICAL":
        raise OpticsError("Segments are cut from mirrors of revolution; the trough cannot be segmented here")
    verts, faces, normals = mirror_mesh(surface, resolution)
    cen = verts[faces].mean(axis=1)
    half = surface.aperture / 2
    r = np.hypot(cen[:, 0], cen[:, 1])
    if layout == "RINGS":
        if rings < 1:
            raise OpticsError(f"A ringed mirror needs at least one ring, got {rings}")
        width = half / rings
        seg = np.minimum((r / width).astype(np.int64), rings - 1)
        edge = np.abs(r - np.round(r / width) * width)
        inner_edge = (np.round(r / width) > 0) & (np.round(r / width) < rings)
        near = inner_edge & (edge < gap / 2)
    elif layout == "HEX":
        size = tile if tile > 0 else surface.aperture / 5
        ids, rim = _hex_ids(cen[:, 0], cen[:, 1], size)
        _, seg = np.unique(ids, axis=0, return_inverse=True)
        seg = seg.ravel().astype(np.int64)
        near = rim < gap / 2
    else:
        raise OpticsError(f"Unknown segment layout {layout!r}; expected RINGS or HEX")
    if gap < 0:
        raise OpticsError(f"The gap must not be negative, got {gap}")
    keep = ~near
    if not keep.any():
        raise OpticsError("The gaps remove the whole mirror: make them narrower")
    faces, seg = faces[keep], seg[keep]
    _, seg = np.unique(seg, return_inverse=True)  # number segments 0..n−1
    seg = seg.ravel().astype(np.int64)
    v, f, n, seg = _unweld(verts, faces, normals, seg)
    v, n = _move_segments(v, f, n, seg, tilt, piston, seed)
    return v, f, n, seg


def mirror_array(
    surface: MirrorSurface,
    nx: int = 3,
    ny: int = 3,
    spacing: float = 0.0,
    focus=None,
    resolution: int = 12,
    own_radius: bool = True,
):
    """nx × ny copies of ``surface`` on z = 0 aimed at a common point (default (0, 0, R/2))."""
    surface.validate()
    if nx < 1 or ny < 1:
        raise OpticsError(f"An array needs at least one mirror each way, got {nx} × {ny}")
    spacing = spacing if spacing > 0 else 1.1 * surface.aperture
    F = np.array([0.0, 0.0, surface.paraxial_focus]) if focus is None else np.asarray(focus, dtype=float)
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing
    ys = (np.arange(ny) - (ny - 1) / 2) * spacing
    all_v, all_f, all_n, all_s = [], [], [], []
    base = 0
    for i, (px, py) in enumerate((x, y) for x in xs for y in ys):
        p = np.array([px, py, 0.0])
        to_f = F - p
        dist = float(np.linalg.norm(to_f))
        if dist <= 0 or to_f[2] <= 0:
            raise OpticsError("The array's focus must lie above the mirrors (positive local Z)")
        s = surface
        if own_radius:
            s = MirrorSurface(surface.shape, 2 * dist, surface.aperture, surface.conic_constant, surface.length)
        v, f, n = mirror_mesh(s, resolution)
        axis = np.array([0.0, 0.0, 1.0]) + to_f / dist
        axis /= np.linalg.norm(axis)
        c = np.cross([0.0, 0.0, 1.0], axis)
        sn = np.linalg.norm(c)
        if sn > 1e-15:
            rot = _rotation((c / sn)[None], np.array([np.arctan2(sn, axis[2])]))[0]
        else:
            rot = np.eye(3)
        all_v.append(v @ rot.T + p)
        all_n.append(n @ rot.T)
        all_f.append(f + base)
        all_s.append(np.full(len(f), i, dtype=np.int64))
        base += len(v)
    return np.concatenate(all_v), np.concatenate(all_f), np.concatenate(all_n), np.concatenate(all_s)
