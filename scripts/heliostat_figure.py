"""README picture: a heliostat field aimed at a tower by the core's pose optimisation.

A 5 × 4 field of plane facets (0.8 across, 2.5 apart) on the ground, each first tilted at random,
a Sun lamp's beam arriving along d, and a receiver 20 up on a tower north of the field. Left:
the facets as they stand, each reflecting the sun's ray from its centre; right: after
``ffmg_addon.optics.align.align`` (pitch and azimuth of every facet), every reflection meets the
receiver. Writes docs/images/heliostat_field.png (matplotlib: development environment only).

    .venv/bin/python scripts/heliostat_figure.py [--out docs/images/heliostat_field.png]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from ffmg_addon.optics.align import MirrorPart, align, pose  # noqa: E402
from ffmg_addon.optics.sources import Source  # noqa: E402

HALF = 0.4
TOWER = np.array([0.0, 14.0, 20.0])
SUN = np.array([0.25, 0.45, -0.86])  # the beam's direction (the lamp's −Z)


def field(seed: int = 1):
    local = np.array([[-HALF, -HALF, 0], [HALF, -HALF, 0], [HALF, HALF, 0], [-HALF, HALF, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    rng = np.random.default_rng(seed)
    parts = []
    for x in np.arange(5) * 2.5 - 5.0:
        for y in np.arange(4) * 2.5 - 3.75:
            m = pose(np.eye(4), ("PITCH", "AZIMUTH"), rng.uniform(-12, 12, 2))
            m[:3, 3] = [x, y, 0.0]
            parts.append(MirrorPart(m, vertices=local, faces=faces, normals=normals))
    return parts, local


def draw(ax, matrices, local, d, title):
    quads = [local @ m[:3, :3].T + m[:3, 3] for m in matrices]
    ax.add_collection3d(Poly3DCollection(quads, facecolor="#9ecae1", edgecolor="#3182bd", linewidths=0.6))
    sun_in, out = [], []
    for m in matrices:
        c, n = m[:3, 3], m[:3, 2]
        sun_in.append([c - 8 * d, c])
        r = d - 2 * (d @ n) * n
        # Along the reflection to the tower's plane y = TOWER[1] (or 30 long, whichever is first).
        t = (TOWER[1] - c[1]) / r[1] if r[1] > 1e-9 else 30.0
        out.append([c, c + min(t, 30.0) * r])
    ax.add_collection3d(Line3DCollection(sun_in, colors="#f2b705", linewidths=0.7))
    ax.add_collection3d(Line3DCollection(out, colors="#d95f02", linewidths=0.7))
    ax.plot([TOWER[0]] * 2, [TOWER[1]] * 2, [0, TOWER[2]], color="0.3", linewidth=2.5)
    ax.scatter(*TOWER, color="#d7301f", s=30, depthshade=False)
    ax.set_xlim(-7, 7)
    ax.set_ylim(-6, 16)
    ax.set_zlim(0, 22)
    ax.set_box_aspect((14, 22, 22))
    ax.view_init(elev=18, azim=-62)
    ax.set_title(title, fontsize=10)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_ticklabels([])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("docs", "images", "heliostat_field.png"))
    args = ap.parse_args()
    parts, local = field()
    d = SUN / np.linalg.norm(SUN)
    sun = Source(1, world_direction=tuple(d), replaces_axis=True)
    facing = -TOWER / np.linalg.norm(TOWER)
    t0 = time.perf_counter()
    out = align(parts, TOWER, facing, [sun], rays=400, max_tilt=40.0)
    seconds = time.perf_counter() - t0
    fig = plt.figure(figsize=(10, 5.2))
    draw(fig.add_subplot(121, projection="3d"), [p.start for p in out.parts], local, d, "before: facets as they stand")
    draw(
        fig.add_subplot(122, projection="3d"),
        [p.matrix for p in out.parts],
        local,
        d,
        f"after Optimize Mirror: RMS at the receiver {out.before.rms_target:.3g} → {out.after.rms_target:.3g}",
    )
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    fig.savefig(args.out, dpi=100)
    rms = f"RMS {out.before.rms_target:.4g} -> {out.after.rms_target:.4g}"
    print(f"{len(parts)} facets aligned in {seconds:.2f} s; {rms}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
