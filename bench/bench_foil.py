"""Benchmark of the FFMG core (a script, not a test).

    .venv/bin/python bench/bench_foil.py [--iterations N] [--clouds star,mushroom,...] [--level L]

For each cloud: foil vertices, iterations, wall time, vertex-iterations per second, volume and
area over the convex hull's, and the three guarantees on the final foil (points enclosed,
closed oriented manifold, intersecting face pairs). The guarantees at every iteration are what
tests/core/test_foil_invariants.py checks; here only the result is checked, so the timing is
the core's own.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ffmg_addon.foil import FoilParams, start, step  # noqa: E402
from ffmg_addon.geometry import (  # noqa: E402
    area,
    enclosed,
    is_closed_manifold,
    is_consistently_oriented,
    self_intersections,
    volume,
)


def star(rng, n=6000):
    """The DESIGN.md case: a core and six long thin arms."""
    core = rng.normal(size=(n // 5, 3)) * 0.12
    dirs = np.concatenate([np.eye(3), -np.eye(3)])
    k = (n - len(core)) // 6
    return np.concatenate([core] + [rng.uniform(0, 1, (k, 1)) * d + rng.normal(scale=0.04, size=(k, 3)) for d in dirs])


def mushroom(rng, n=20000, R=1.0, hmax=0.5):
    """Spherical-aberration focal body: points near the reflected rays of a sphere mirror around
    their axis crossings (R / (2 cos θ) from the centre of curvature): axial stem + caustic cap."""
    h = np.sqrt(rng.uniform(0, hmax**2, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    th = np.arcsin(h / R)
    zc = R / (2 * np.cos(th))
    mx, mz = h, -R * np.cos(th)
    t = rng.uniform(0.85, 1.15, n)
    px, pz = mx * (1 - t), mz + t * (-zc - mz)
    return np.stack([px * np.cos(phi), px * np.sin(phi), pz], 1)


def bowl(rng, n=8000):
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 2] = -np.abs(u[:, 2])
    return u * rng.uniform(0.9, 1.0, (n, 1))


def grid_l(rng, n=25):
    g = np.linspace(-1, 1, n)
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return p[~((p[:, 0] > 0.1) & (p[:, 2] > 0.1))]


CLOUDS = {"star": star, "mushroom": mushroom, "bowl": bowl, "grid_l": grid_l}
# subdivision levels that put each refined hull at 10k-40k foil vertices
LEVELS = {"star": 4, "mushroom": 3, "bowl": 3, "grid_l": 6}


def bench(name, pts, params, iterations):
    st = start(pts, params)
    v0 = len(st.vertices)
    t0 = time.perf_counter()
    vit = 0

    def count(k, v, s):
        nonlocal vit
        vit += len(v)
        return True

    step(st, pts, params, n=iterations, on_iteration=count)
    el = time.perf_counter() - t0
    v = st.to_cloud()
    hull = ConvexHull(pts)
    enc = float(enclosed(v, st.faces, pts).mean())
    man = bool(is_closed_manifold(st.faces) and is_consistently_oriented(st.faces))
    si = len(self_intersections(v, st.faces))
    print(
        f"{name:10s} points {len(pts):6d}  foil V {v0:6d}->{len(v):6d}  it {st.iteration:4d}  "
        f"time {el:8.2f}s  vertex-it/s {vit / el:10.0f}  vol/hull {volume(v, st.faces) / hull.volume:.3f}  "
        f"area/hull {area(v, st.faces) / hull.area:.3f}  enclosed {enc:.4f}  manifold {man}  "
        f"self-intersections {si}",
        flush=True,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--clouds", default="star,mushroom,bowl,grid_l")
    ap.add_argument("--level", type=int, default=None, help="subdivision_level (default: 10k-40k vertices)")
    args = ap.parse_args()
    for name in args.clouds.split(","):
        level = LEVELS[name] if args.level is None else args.level
        pts = CLOUDS[name](np.random.default_rng(0))
        bench(name, pts, FoilParams(subdivision_level=level), args.iterations)


if __name__ == "__main__":
    main()
