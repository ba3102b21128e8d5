"""The paper's "output matrix": one record per incoming ray, in world space.

``origin`` where the ray starts, ``hit`` where it last met the mirror (NaN on a miss),
``direction`` its unit direction after the last reflection (the incoming direction on a
miss), ``valid`` whether it hit, ``source`` the index of its source, ``segment`` the
mirror segment of its first hit (−1 on a miss). In memory the records also keep the
bounce count and every hit point in order (``path``), which the density grid needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NPZ_FIELDS = ("origin", "hit", "direction", "valid", "source", "segment")


@dataclass
class RayRecords:
    origin: np.ndarray
    hit: np.ndarray
    direction: np.ndarray
    valid: np.ndarray
    source: np.ndarray
    segment: np.ndarray
    bounces: np.ndarray | None = None
    path: np.ndarray | None = None  # (N, B, 3) hit points in order, NaN past the last

    def __len__(self) -> int:
        return len(self.valid)

    @property
    def hit_fraction(self) -> float:
        return float(self.valid.mean()) if len(self) else 0.0

    @classmethod
    def from_trace(cls, origins, source, result) -> RayRecords:
        return cls(
            origin=np.asarray(origins, dtype=float),
            hit=result.hit,
            direction=result.direction,
            valid=result.valid,
            source=np.asarray(source, dtype=np.int32),
            segment=result.segment.astype(np.int32),
            bounces=result.bounces,
            path=result.path,
        )

    def segments(self, include_incoming: bool = False, rays=None):
        """Straight pieces of the light path: (ray, start, direction, length), length = inf for the last.

        The reflected light is the chain hit₁ → hit₂ → … plus a half-line from the last hit
        along ``direction``; with ``include_incoming`` the piece origin → first hit too.
        ``rays`` (a bool mask) restricts them to those rays.
        """
        rays_mask = rays
        rays, starts, dirs, lengths = [], [], [], []
        v = self.valid if rays_mask is None else self.valid & rays_mask
        ids = np.arange(len(v))
        path = self.path if self.path is not None else self.hit[:, None, :]
        b = self.bounces if self.bounces is not None else self.valid.astype(int)
        if rays_mask is not None:
            b = np.where(rays_mask, b, 0)
        if include_incoming:
            p0 = path[v, 0] - self.origin[v]
            L = np.linalg.norm(p0, axis=1)
            rays.append(ids[v])
            starts.append(self.origin[v])
            dirs.append(p0 / L[:, None])
            lengths.append(L)
        for k in range(1, path.shape[1]):
            m = b > k
            seg = path[m, k] - path[m, k - 1]
            L = np.linalg.norm(seg, axis=1)
            rays.append(ids[m])
            starts.append(path[m, k - 1])
            dirs.append(seg / L[:, None])
            lengths.append(L)
        rays.append(ids[v])
        starts.append(self.hit[v])
        dirs.append(self.direction[v])
        lengths.append(np.full(int(v.sum()), np.inf))
        return np.concatenate(rays), np.concatenate(starts), np.concatenate(dirs), np.concatenate(lengths)


def save_npz(path, records: RayRecords) -> None:
    """Write the records as .npz with exactly the arrays named in NPZ_FIELDS."""
    np.savez(path, **{k: getattr(records, k) for k in NPZ_FIELDS})


def load_npz(path) -> RayRecords:
    with np.load(path) as z:
        return RayRecords(**{k: z[k] for k in NPZ_FIELDS})


def save_csv(path, records: RayRecords) -> None:
    """One row per ray: origin, hit and direction components, valid, source, segment."""
    cols = [
        "origin_x",
        "origin_y",
        "origin_z",
        "hit_x",
        "hit_y",
        "hit_z",
        "direction_x",
        "direction_y",
        "direction_z",
        "valid",
        "source",
        "segment",
    ]
    # One vectorized write (no Python loop over the rays): floats round-trip at 17 digits.
    floats = np.column_stack([records.origin, records.hit, records.direction]).astype(float)
    ints = np.column_stack([np.asarray(records.valid, bool), records.source, records.segment]).astype(np.int64)
    table = np.empty((len(floats), len(cols)), dtype=object)
    table[:, :9] = floats
    table[:, 9:] = ints
    np.savetxt(path, table, fmt=["%.17g"] * 9 + ["%d"] * 3, delimiter=",", header=",".join(cols), comments="")
