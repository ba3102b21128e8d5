"""The exact trace against a peer's numpy trace of the same rays, in the same process.

    python bench/bench_peer.py [--rays 1000000] [--repeat 5] [--json PATH]

Optiland 0.6.3 (PyPI ``optiland``, a benchmark-only dependency: it wants numpy 2, so ``make bench``
runs this in a venv of its own, ``bench/.venv-peer``, beside the core, which needs only numpy
and scipy) traces prepared rays off a spherical mirror (R = 2, D = 1, the rays along −Z filling
the aperture, starting on the plane z = 0.1 above the vertex) with ``Surface.trace``, and the
core's ``trace_surface`` traces the very same rays, the two alternating run by run. Both results
are checked against each other (the reflected directions and hit points agree to 1e-9) before the
times count. The ratio printed is core / Optiland, best over best (and run by run): at most 1
means the core is at least as fast.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from ffmg_addon.mirrors import MirrorSurface  # noqa: E402
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays  # noqa: E402
from ffmg_addon.optics.trace import trace_surface  # noqa: E402

R, D = 2.0, 1.0


def optiland_mirror():
    """Optiland's sphere of radius R, concave towards +Z (the rays arrive from +Z), as a mirror."""
    from optiland.optic import Optic

    optic = Optic()
    optic.add_surface(index=0, radius=np.inf, thickness=np.inf)
    # Optiland's sign convention: a centre of curvature on +Z is a positive radius.
    optic.add_surface(index=1, radius=R, material="mirror", is_stop=True)
    optic.add_surface(index=2)
    return optic.surface_group.surfaces[1]


def best(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default="")
    ap.add_argument("--markdown", default="", help="put the result in this Markdown file's section of its own")
    a = ap.parse_args(argv)
    from importlib.metadata import version

    from optiland.rays import RealRays

    peer_version = version("optiland")

    s = MirrorSurface("SPHERICAL", R, D)
    rays = make_rays(aperture_for_surface(s), [Source(a.rays)], "RANDOM", 0)
    o, d = rays.origins, np.ascontiguousarray(rays.directions)
    n = len(o)
    surface = optiland_mirror()
    ones, wl = np.ones(n), np.full(n, 0.55)

    def peer():
        x, y, z = (o[:, k].copy() for k in range(3))  # the rays as Optiland keeps them: one array a coordinate
        r = RealRays(x, y, z, d[:, 0].copy(), d[:, 1].copy(), d[:, 2].copy(), ones, wl)
        return surface.trace(r, record=False)

    def core():
        return trace_surface(s, o, d, max_bounces=1)

    # The two alternate, run by run, so a change in the machine's load falls on both.
    peer_times, core_times = [], []
    for _ in range(a.repeat):
        t_peer, pr = best(peer, 1)
        t_core, cr = best(core, 1)
        peer_times.append(t_peer)
        core_times.append(t_core)
    t_peer, t_core = min(peer_times), min(core_times)
    pairs = [c / p for c, p in zip(core_times, peer_times)]
    # The same physics: hits and reflected directions agree.
    hit_p = np.stack([np.asarray(pr.x), np.asarray(pr.y), np.asarray(pr.z)], axis=1)
    dir_p = np.stack([np.asarray(pr.L), np.asarray(pr.M), np.asarray(pr.N)], axis=1)
    assert np.abs(hit_p - cr.hit).max() < 1e-9, "Optiland and the core hit the sphere in different places"
    assert np.abs(dir_p - cr.direction).max() < 1e-9, "Optiland and the core reflect differently"
    ratio = t_core / t_peer
    out = {
        "rays": n,
        "optiland_version": peer_version,
        "numpy_version": np.__version__,
        "optiland_seconds": t_peer,
        "core_seconds": t_core,
        "core_over_optiland": ratio,
        "pairs": pairs,
        "load_average": os.getloadavg()[0],
        "cpus": os.cpu_count(),
    }
    print(
        f"{'optiland_surface_trace':<28} {t_peer:8.3f} s  {n / t_peer / 1e6:6.2f} M rays/s  (Optiland {peer_version})"
    )
    print(f"{'core_trace_surface':<28} {t_core:8.3f} s  {n / t_core / 1e6:6.2f} M rays/s")
    print(
        f"{'core_over_optiland':<28} {ratio:8.3f}     (the goal: at most 1; same rays, same process; best over best; "
        f"run by run: {', '.join(f'{x:.2f}' for x in pairs)})"
    )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)
    if a.markdown:
        write_section(a.markdown, out)
    return out


SECTION = "## The exact trace against a peer (`bench/bench_peer.py`)"


def write_section(path, r) -> None:
    """Replace this script's section of a Markdown file (up to the next section), or add it at the end."""
    text = open(path).read() if os.path.exists(path) else ""
    before, _, after = text.partition(SECTION)
    rest = after[after.find("\n## ") + 1 :] if "\n## " in after else ""
    text = before.rstrip() + "\n\n" if before.strip() else ""
    text += "\n".join(
        [
            SECTION,
            "",
            f"{r['rays']:,} prepared rays off the sphere (R = 2, D = 1), one process (numpy {r['numpy_version']}), "
            f"best of the runs; load average {r['load_average']:.1f} on {r['cpus']} CPUs:",
            "",
            "| trace | seconds | M rays/s |",
            "|---|---:|---:|",
            f"| Optiland {r['optiland_version']} `Surface.trace` | {r['optiland_seconds']:.3f} | "
            f"{r['rays'] / r['optiland_seconds'] / 1e6:.2f} |",
            f"| the core's `trace_surface` | {r['core_seconds']:.3f} | {r['rays'] / r['core_seconds'] / 1e6:.2f} |",
            "",
            f"core / Optiland: **{r['core_over_optiland']:.2f}** (the goal: at most 1; best over best, the two "
            f"alternating run by run; run by run: {', '.join(f'{x:.2f}' for x in r['pairs'])}). Hits and reflected "
            "directions agree to 1e-9.",
            "",
        ]
    )
    if rest:
        text += "\n" + rest
    with open(path, "w") as fh:
        fh.write(text)


if __name__ == "__main__":
    main()
