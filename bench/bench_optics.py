"""Rays per second for the optics core: analytic tracing, mesh tracing, density binning.

    .venv/bin/python bench/bench_optics.py [--rays 200000] [--resolution 128] [--repeat 3]

Prints one line per measurement (best of --repeat) and, with --json PATH, writes them.
When the bpy module is importable it also times a bare Python loop of
mathutils.bvhtree.BVHTree.ray_cast over the same rays and mesh, the yardstick of the issue.
``--cast-only`` times just the core's cast_surface end to end, with its peak memory (for
10⁶ and 10⁷ rays).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from ffmg_addon.mirrors import MirrorSurface, mirror_mesh  # noqa: E402
from ffmg_addon.optics.grid import convergence_bounds, density_grid, focal_body, make_grid  # noqa: E402
from ffmg_addon.optics.mesh_trace import MeshTracer  # noqa: E402
from ffmg_addon.optics.records import RayRecords  # noqa: E402
from ffmg_addon.optics.runs import bin_rays  # noqa: E402
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays  # noqa: E402
from ffmg_addon.optics.trace import trace, trace_surface  # noqa: E402
from ffmg_addon.optics.traversal import traverse  # noqa: E402


def walk_counts(rec, grid):
    """Counts by the reference cell walk (traversal.traverse), for comparison."""
    counts = np.zeros(grid.size, dtype=np.int64)
    v = rec.valid
    for _, c, _ in traverse(rec.hit[v], rec.direction[v], 0.0, np.inf, grid, with_rays=False):
        counts += np.bincount(c.astype(np.intp), minlength=grid.size)
    return counts


def best(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def operator_bench(a, report, loop=None, ratios=None):
    """ffmg.cast_rays end to end (trace + grid + focal body + Blender objects), from the source tree.

    With ``loop`` (the bare BVHTree loop), the analytic casts alternate with runs of it, so
    the issue's comparison is also made between runs a moment apart (the machine is shared).
    """
    import importlib
    import tempfile

    import bpy

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    link_dir = tempfile.mkdtemp(prefix="ffmg-bench-")
    os.symlink(root, os.path.join(link_dir, "ffmg"))
    sys.path.insert(0, link_dir)
    importlib.import_module("ffmg").register()
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
    scene = bpy.context.scene
    scene.ffmg.ray_count = a.rays
    scene.ffmg.grid_resolution = a.resolution
    scene.ffmg.draw_ray_count = 0
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.0, resolution=a.mesh_rings)
    mirror = bpy.context.active_object

    inner = []
    ratios = {} if ratios is None else ratios

    def cast():
        bpy.context.view_layer.objects.active = mirror
        assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
        cloud = bpy.context.active_object
        inner.append((cloud["ffmg_trace_seconds"] + cloud["ffmg_grid_seconds"], cloud["ffmg_trace_seconds"]))
        return cloud

    loops = []

    def cast_after_loop():
        if loop is not None:
            t = time.perf_counter()
            loop()
            loops.append(time.perf_counter() - t)
        return cast()

    t, cloud = best(cast_after_loop, a.repeat)
    shape = "×".join(str(int(x)) for x in cloud["ffmg_grid_shape"])
    tg, ts = min(inner)
    gs = tg - ts
    report(
        "cast_rays_operator_analytic",
        t,
        extra=f"(best trace + grid: trace {ts:.3f} s, grid {gs:.3f} s, {shape}; the rest is the validation "
        "summary and Blender data)",
    )
    report("cast_rays_analytic_trace_plus_grid", tg, extra="(the issue's goal: at most bvhtree_python_loop)")
    if loops:
        report(
            "bvhtree_python_loop_paired",
            min(loops),
            extra=f"(the bare loop again, each run just before a cast; trace + grid / loop {tg / min(loops):.2f})",
        )
        # The ratio, best against best, and each cast against the loop run just before it.
        pairs = [c[0] / lp for c, lp in zip(inner, loops)]
        ratios.update(best=tg / min(loops), pairs=pairs)
        print(
            f"{'ratio_cast_rays_over_loop':<28} {tg / min(loops):8.3f}     (the goal: at most 1; best trace + grid "
            f"over the best loop; each pair: {', '.join(f'{x:.2f}' for x in pairs)})"
        )
    del mirror["ffmg_mirror"]
    for tracer in ("BVH", "NUMPY"):
        scene.ffmg.mesh_tracer = tracer
        inner.clear()
        t, cloud = best(cast, a.repeat)
        tg, ts = min(inner)
        report(
            f"cast_rays_operator_{tracer.lower()}",
            t,
            extra=f"(best trace + grid {tg:.3f} s: trace {ts:.3f} s, grid {tg - ts:.3f} s; re-traces only "
            "reflected rays the hull bound cannot clear)",
        )


def cast_only(a, s, report):
    import resource

    from ffmg_addon.optics.cast import cast_surface, tracing_bytes
    from ffmg_addon.optics.grid import grid_memory_bytes
    from ffmg_addon.optics.params import RayParams

    p = RayParams(ray_count=a.rays, grid_resolution=a.resolution)
    runs_ = []
    for _ in range(a.repeat):
        t = time.perf_counter()
        r = cast_surface(s, None, p)
        runs_.append((time.perf_counter() - t, r.stats["trace_seconds"], r.stats["grid_seconds"]))
    total, ts, gs = min(runs_)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    est = (tracing_bytes(a.rays) + grid_memory_bytes(r.stats["grid_shape"])) / 2**20
    shape = "×".join(str(x) for x in r.stats["grid_shape"])
    report(
        "cast_surface",
        total,
        extra=f"(trace {ts:.2f} s, grid {gs:.2f} s, {shape}; peak RSS {peak:,.0f} MiB, "
        f"the core's estimate {est:,.0f} MiB + the interpreter)",
    )


def stages(a, s, report, results):
    rays = make_rays(aperture_for_surface(s), [Source(a.rays)], "RANDOM", 0)
    n = len(rays)
    t, res = best(lambda: trace_surface(s, rays.origins, rays.directions), a.repeat)
    report("analytic_trace", t)
    rec = RayRecords.from_trace(rays.origins, rays.source, res)

    v, f, vn = mirror_mesh(s, a.mesh_rings)
    t_build, tracer = best(lambda: MeshTracer(v, f, vn), a.repeat)
    t, mres = best(lambda: trace(tracer.intersector(), rays.origins, rays.directions), a.repeat)
    report("mesh_trace", t, extra=f"({len(f)} triangles; broad phase built in {t_build:.3f} s)")
    results["mesh_triangles"] = len(f)

    t, (lo, hi) = best(lambda: convergence_bounds(rec, 0.1), a.repeat)
    report("grid_bounds", t, extra="(convergence_bounds: the auto box)")
    g_auto = make_grid(lo, hi, a.resolution)
    shape = "×".join(str(x) for x in g_auto.shape)
    stats = {}
    t, dg = best(lambda: density_grid(rec, g_auto), a.repeat)
    bin_rays(rec.hit[rec.valid], rec.direction[rec.valid], 0.0, np.inf, g_auto, with_lengths=False, stats=stats)
    report("binning_auto_box", t, extra=f"(grid {shape}; counts, column runs; {stats['walked']} rays left to the walk)")
    t, _ = best(lambda: density_grid(rec, g_auto, path_lengths=True), a.repeat)
    report("binning_auto_box_lengths", t, extra=f"(grid {shape}; counts and path lengths)")
    t, ref = best(lambda: walk_counts(rec, g_auto), a.repeat)
    assert np.array_equal(ref, dg.counts.ravel()), "column runs and the cell walk disagree"
    report("binning_auto_box_walk", t, extra=f"(grid {shape}; counts by the reference cell walk, equal)")
    c, half = (lo + hi) / 2, (hi - lo).max() / 2
    g_cube = make_grid(c - half, c + half, a.resolution)
    t, dgc = best(lambda: density_grid(rec, g_cube), a.repeat)
    report("binning_cube", t, extra=f"(grid {g_cube.shape[0]}×{g_cube.shape[1]}×{g_cube.shape[2]}; counts)")
    t, fb = best(lambda: focal_body(dg.counts, g_auto, n, 0.01), a.repeat)
    print(f"{'focal_body':<28} {t:8.3f} s  ({len(fb.density)} cells at ≥ 1%)")

    if not a.no_bpy:
        try:
            import bpy  # noqa: F401
            from mathutils import Vector
            from mathutils.bvhtree import BVHTree
        except ImportError:
            print("bpy not importable: no BVHTree yardstick")
        else:
            bvh = BVHTree.FromPolygons([tuple(x) for x in v], [tuple(x) for x in f])
            o_list = [Vector(x) for x in rays.origins]
            d_list = [Vector(x) for x in rays.directions]

            def loop():
                cast = bvh.ray_cast
                hits = 0
                for o, d in zip(o_list, d_list):
                    if cast(o, d)[0] is not None:
                        hits += 1
                return hits

            t, _ = best(loop, a.repeat)
            report("bvhtree_python_loop", t, extra="(bare ray_cast loop, no reflection)")
            ratios = results.setdefault("cast_rays_over_loop", {})
            operator_bench(a, report, loop, ratios)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=200_000)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--mesh-rings", type=int, default=64, help="rings of the tessellated sphere (6·n² triangles)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-bpy", action="store_true", help="skip the BVHTree loop even if bpy is importable")
    ap.add_argument(
        "--cast-only",
        action="store_true",
        help="only the core's cast_surface end to end (chunked trace, bounds, grid, focal body) and its peak memory",
    )
    ap.add_argument("--json", default="")
    ap.add_argument("--markdown", default="", help="also write the table as Markdown to this file")
    a = ap.parse_args(argv)

    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    n = a.rays
    results = {"rays": n, "resolution": a.resolution, "load_average_start": os.getloadavg()[0]}
    rows = []

    def report(key, seconds, count=n, extra=""):
        results[key] = {"seconds": seconds, "rays_per_second": count / seconds}
        rows.append((key, seconds, count / seconds, extra))
        print(f"{key:<28} {seconds:8.3f} s  {count / seconds:12,.0f} rays/s  {extra}")

    if a.cast_only:
        cast_only(a, s, report)
    else:
        stages(a, s, report, results)
    results["load_average_end"] = os.getloadavg()[0]

    print(
        f"load average (1 min): {results['load_average_start']:.2f} at start, {results['load_average_end']:.2f} at end"
        f" on {os.cpu_count()} CPUs"
    )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=2)
    if a.markdown:
        with open(a.markdown, "w") as fh:
            fh.write(
                f"Optics benchmark: {n:,} rays, resolution {a.resolution}, best of {a.repeat}; load average "
                f"{results['load_average_start']:.1f}–{results['load_average_end']:.1f} on {os.cpu_count()} CPUs."
                "\n\n| measurement | seconds | rays/s | notes |\n|---|---:|---:|---|\n"
            )
            for key, sec, rate, extra in rows:
                fh.write(f"| {key} | {sec:.3f} | {rate:,.0f} | {extra.strip('()')} |\n")
            ratio = results.get("cast_rays_over_loop")
            if ratio:
                fh.write(
                    f"\n`cast_rays` (trace + grid) over the bare `BVHTree.ray_cast` loop: **{ratio['best']:.2f}** "
                    f"(the goal: at most 1; best against best; each cast against the loop run just before it: "
                    f"{', '.join(f'{x:.2f}' for x in ratio['pairs'])}).\n"
                )


if __name__ == "__main__":
    main()
    if "bpy" in sys.modules:
        # bpy 4.5 can hang in its exit-time cleanup after the operator runs: the numbers are out, so leave.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
