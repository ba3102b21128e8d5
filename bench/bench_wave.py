"""Wave optics: the diffraction intensity on a 64³ grid around the focus (issue 17: at most 30 s).

    .venv/bin/python bench/bench_wave.py [--n 64] [--markdown PATH]

For each mirror, a cube of n³ cubic cells centred on the middle of its diffraction box
(``wave.diffraction_box``: from the marginal rays' crossing to the paraxial focus, a few Airy radii
across), as wide as that box is across; ``wave.intensity`` at every cell centre, timed (wall
clock, one run) with the evaluations it made (``work_estimate``) and its peak. The memory stays
bounded by the chunking (``max_memory_mb`` 256 by default); ``ru_maxrss`` is reported.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ffmg_addon.mirrors import MirrorSurface  # noqa: E402
from ffmg_addon.optics.traversal import GridSpec  # noqa: E402
from ffmg_addon.optics.wave import diffraction_box, intensity, work_estimate  # noqa: E402

LAM = 550e-9
MIRRORS = (
    ("f/5 paraboloid (R 2, D 0.2)", MirrorSurface("PARABOLIC", 2.0, 0.2)),
    ("f/5 sphere (R 2, D 0.2; W040 5.7 waves)", MirrorSurface("SPHERICAL", 2.0, 0.2)),
    ("f/2.5 sphere (R 2, D 0.4; W040 91 waves)", MirrorSurface("SPHERICAL", 2.0, 0.4)),
)


def cube(surface, n):
    lo, hi = diffraction_box(surface, LAM)
    half = (hi[0] - lo[0]) / 2
    centre = (lo + hi) / 2
    cell = 2 * half / n
    return GridSpec(centre - half, cell, (n, n, n))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=64)
    parser.add_argument("--markdown", default=None)
    args = parser.parse_args()
    rows = [
        f"Intensity on {args.n}³ = {args.n**3:,} cells around the focus at 550 nm (the radial integral), one run each:",
        "",
        "| mirror | cell (µm) | evaluations | seconds | peak | peak RSS (MiB) |",
        "|---|---|---|---|---|---|",
    ]
    for name, surface in MIRRORS:
        grid = cube(surface, args.n)
        points = grid.centers(np.arange(grid.size))
        work = work_estimate(surface, LAM, points)
        t = time.perf_counter()
        values = intensity(surface, LAM, points)
        seconds = time.perf_counter() - t
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        rows.append(f"| {name} | {grid.cell * 1e6:.2f} | {work:.3g} | {seconds:.2f} | {values.max():.4f} | {rss:.0f} |")
        print(rows[-1], flush=True)
    text = "\n".join(rows)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
