"""The README's picture of the ray and the wave focal body of one mirror, side by side.

    .venv/bin/python scripts/wave_figure.py [--out docs/images/wave_focal_body.png]

An f/5 sphere (R = 2, D = 0.2; 5.7 waves of spherical aberration at 550 nm) lit on axis, on the
grid ffmg.compute_intensity uses (the Focus box, 321 cells along the axis): the cut through the
axis of the ray density (rays per cell) and of the diffraction intensity (a perfect mirror's peak
is 1), each with the outline of its focal body (cells at ≥ 1% of the rays, ≥ 1% of the brightest
cell). The core only: no Blender needed. matplotlib is used here, never in the extension.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ffmg_addon.mirrors import MirrorSurface  # noqa: E402
from ffmg_addon.optics.params import RayParams, WaveParams  # noqa: E402
from ffmg_addon.optics.wave_grid import wave_cast  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=os.path.join(ROOT, "docs", "images", "wave_focal_body.png"))
    parser.add_argument("--rays", type=int, default=2_000_000)
    parser.add_argument("--resolution", type=int, default=321)
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    surface = MirrorSurface("SPHERICAL", 2.0, 0.2)
    t0 = time.perf_counter()
    result = wave_cast(surface, RayParams(ray_count=args.rays, grid_resolution=args.resolution), WaveParams())
    print(f"rays and intensity on {result.intensity.shape} cells in {time.perf_counter() - t0:.1f} s", flush=True)
    grid = result.cast.density.grid
    mid = grid.shape[1] // 2  # the focus box has an odd count across: this column holds the axis
    counts = result.cast.density.counts[:, mid, :].astype(float)
    light = result.intensity[:, mid, :]
    floor_rays = result.cast.body.floor
    floor_light = result.stats["intensity_floor"] * result.stats["peak_intensity"]
    um = 1e6  # scene units are metres here
    x = (grid.lo[0] + (np.arange(grid.shape[0]) + 0.5) * grid.cell) * um
    z = (grid.lo[2] + (np.arange(grid.shape[2]) + 0.5) * grid.cell - surface.paraxial_focus) * um
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True, constrained_layout=True)
    panels = (
        (axes[0], counts, floor_rays, "rays per cell", f"Ray focal body ({args.rays:,} rays; ≥ 1% of them)"),
        (axes[1], light, floor_light, "intensity (perfect mirror = 1)", "Wave focal body (550 nm; ≥ 1% of the peak)"),
    )
    for ax, values, floor, label, title in panels:
        positive = values[values > 0]
        norm = LogNorm(vmin=max(positive.min(), positive.max() * 1e-4), vmax=positive.max())
        mesh = ax.pcolormesh(z, x, np.where(values > 0, values, np.nan), norm=norm, cmap="magma", shading="nearest")
        ax.contour(z, x, values, levels=[floor], colors="cyan", linewidths=0.8)
        fig.colorbar(mesh, ax=ax, label=label, pad=0.01)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("x across the axis (µm)")
    axes[1].set_xlabel("z along the axis from the paraxial focus (µm); the mirror is to the left")
    fig.suptitle(
        f"f/5 sphere R = 2 m, D = 0.2 m, cut through its axis: peak {result.stats['peak_intensity']:.3f} "
        "(the Strehl ratio on this grid)",
        fontsize=10,
    )
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
