"""Cost of keying the foil's iterations as frames, and of playing them back, against the core.

    .venv/bin/python bench/bench_frames.py [--vertices 40962] [--iterations 200] [--points 300]

1. Frames: an icosphere of about 40,000 vertices (81,920 faces), 200 iterations of synthetic
   positions, written as absolute shape keys driven by ``eval_time`` (what the extension does,
   ``operators/frames.py``) and, for comparison, as relative shape keys each driven 0/1 by its
   own constant curve. Reports write time, playback fps (``frame_set`` over the range, evaluated
   mesh read back), .blend save time and size.
2. State: the core's state for the same vertex count stored on / loaded from the foil's ID
   properties (exact float64, through the buffer protocol).
3. Run: ``run_foil``'s work (``FoilRun``: start, every iteration, then frames, curves, stored
   state and the enclosure/intersection checks) against the core's ``wrap`` alone on the same
   cloud and settings (goal: at most 1.5×), alternated, best of ``--repeats``, wall and CPU.

Numbers go to stdout, one ``name: value`` line each.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts"))

import bpy  # noqa: E402, I001  (bpy before bmesh)
import bmesh  # noqa: E402
import numpy as np  # noqa: E402
from session import extension_from_source  # noqa: E402


def icosphere(subdivisions: int):
    bm = bmesh.new()
    bmesh.ops.create_icosphere(bm, subdivisions=subdivisions, radius=1.0)
    mesh = bpy.data.meshes.new("Bench Foil")
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new("Bench Foil", mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def synthetic_frames(base: np.ndarray, k: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    wobble = rng.normal(size=base.shape).astype(np.float32) * 0.01
    return [(base * (1.0 - 0.002 * i) + wobble * np.sin(i)).astype(np.float32) for i in range(1, k)]


def write_relative(obj, positions, compat):
    """The alternative: relative keys, key i driven 0 → 1 → 0 (constant) around its frame."""
    obj.shape_key_add(name="Basis", from_mix=False)
    keys = obj.data.shape_keys
    n = len(positions)
    for i, x in enumerate(positions, start=1):
        block = obj.shape_key_add(name=f"Iteration {i}", from_mix=False)
        compat.set_shape_key_positions(block, x)
        curve = compat.ensure_fcurve(keys, f'key_blocks["Iteration {i}"].value')
        frames = [1 + i - 1, 1 + i] + ([] if i == n else [1 + i + 1])
        values = [0.0, 1.0] + ([] if i == n else [0.0])
        compat.set_keys(curve, frames, values, "CONSTANT")


def playback(obj, first: int, last: int, check: dict):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = first, last
    t = time.perf_counter()
    for f in range(first, last + 1):
        scene.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        obj.evaluated_get(dg)  # the evaluated mesh, as drawing would use it
    fps = (last - first + 1) / (time.perf_counter() - t)
    err = 0.0
    for f, x in check.items():
        scene.frame_set(f)
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
        co = np.empty(len(ev.vertices) * 3, dtype=np.float32)
        ev.vertices.foreach_get("co", co)
        err = max(err, float(np.abs(co.reshape(-1, 3) - x).max()))
        obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh_clear()
    return fps, err


def save_cost():
    path = os.path.join(tempfile.mkdtemp(prefix="ffmg-bench-"), "frames.blend")
    t = time.perf_counter()
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
    dt = time.perf_counter() - t
    size = os.path.getsize(path) / 1e6
    os.remove(path)
    return dt, size


def bench_frames(ffmg, subdivisions: int, iterations: int):
    compat = importlib_module(ffmg, "operators.compat")
    frames = importlib_module(ffmg, "operators.frames")
    results = {}
    for mode in ("absolute", "relative"):
        bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
        obj = icosphere(subdivisions)
        base = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
        obj.data.vertices.foreach_get("co", base)
        base = base.reshape(-1, 3)
        positions = synthetic_frames(base, iterations)
        t = time.perf_counter()
        if mode == "absolute":
            frames.append_frames(obj, positions, 1)
        else:
            write_relative(obj, positions, compat)
        write = time.perf_counter() - t
        check = {1: base, iterations // 2: positions[iterations // 2 - 2], iterations: positions[-1]}
        fps, err = playback(obj, 1, iterations, check)
        save, size = save_cost()
        results[mode] = (write, fps)
        print(f"frames_{mode}_vertices: {len(base)}")
        print(f"frames_{mode}_faces: {len(obj.data.polygons)}")
        print(f"frames_{mode}_iterations: {iterations}")
        print(f"frames_{mode}_write_s: {write:.3f}")
        print(f"frames_{mode}_playback_fps: {fps:.1f}")
        print(f"frames_{mode}_max_error: {err:.2e}")
        print(f"frames_{mode}_save_s: {save:.2f}")
        print(f"frames_{mode}_blend_mb: {size:.0f}")
    return results


def bench_state(ffmg, n_vertices: int, iterations: int):
    """Storing the core's state (what step_foil resumes from) as ID properties on the foil."""
    store = importlib_module(ffmg, "operators.store")
    foil = importlib_module(ffmg, "ffmg_addon.foil")
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
    rng = np.random.default_rng(1)
    nf, ne = 2 * n_vertices - 4, 3 * n_vertices - 6
    state = foil.FoilState(
        vertices=rng.normal(size=(n_vertices, 3)),
        faces=rng.integers(0, n_vertices, size=(nf, 3)),
        fixed=rng.random(n_vertices) < 0.3,
        point_id=rng.integers(-1, n_vertices, size=n_vertices),
        rest=rng.random(ne),
        iteration=iterations,
        ramp=1.0,
        centre=np.zeros(3),
        half=np.ones(3),
        n_points=n_vertices,
    )
    history = {k: rng.random(iterations + 1) for k in store.HISTORY_FIELDS}
    tests = store.empty_tests()
    record = store.FoilRecord(state, rng.normal(size=(n_vertices, 3)), history, tests, 1)
    obj = bpy.data.objects.new("State", None)
    bpy.context.scene.collection.objects.link(obj)
    t = time.perf_counter()
    record.save(obj)
    save = time.perf_counter() - t
    t = time.perf_counter()
    back = store.FoilRecord.load(obj)
    load = time.perf_counter() - t
    assert np.array_equal(back.state.vertices, state.vertices) and np.array_equal(back.state.faces, state.faces)
    print(f"state_vertices: {n_vertices}")
    print(f"state_save_s: {save:.4f}")
    print(f"state_load_s: {load:.4f}")


def importlib_module(ffmg, name):
    import importlib

    return importlib.import_module(f"{ffmg.__name__}.{name}")


def bench_run(ffmg, n_points: int, subdivision: int, iterations: int, repeats: int = 2):
    foil = importlib_module(ffmg, "ffmg_addon.foil")
    foil_run = importlib_module(ffmg, "operators.foil_run")
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
    scene = bpy.context.scene
    scene.ffmg.subdivision_level = subdivision
    scene.ffmg.deformation_max_iterations = iterations
    rng = np.random.default_rng(7)
    p = rng.normal(size=(n_points, 3)) * [1.0, 1.6, 0.6]
    p[: n_points // 4, 2] -= 1.2 * np.abs(p[: n_points // 4, 0])
    mesh = bpy.data.meshes.new("Cloud")
    mesh.vertices.add(len(p))
    mesh.vertices.foreach_set("co", p.astype(np.float32).ravel())
    cloud = bpy.data.objects.new("Cloud", mesh)
    scene.collection.objects.link(cloud)
    bpy.context.view_layer.objects.active = cloud
    points = foil_run.world_vertices(cloud)
    params = dataclasses.replace(foil_run.foil_params(scene))
    # alternate the two, take the best of each: the machine is shared, wall times are noisy
    core, operator, core_cpu, operator_cpu, finish, timings, sim = [], [], [], [], [], [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        res = foil.wrap(points, params)
        core.append(time.perf_counter() - t)
        core_cpu.append(time.process_time() - c)
        for obj in [o for o in scene.objects if o is not cloud]:
            bpy.data.objects.remove(obj)
        bpy.context.view_layer.objects.active = cloud
        t, c = time.perf_counter(), time.process_time()
        run = foil_run.FoilRun.begin(scene, cloud)
        run.tick(None)
        obj = run.finish(bpy.context)
        operator.append(time.perf_counter() - t)
        operator_cpu.append(time.process_time() - c)
        finish.append(run.write_seconds)
        timings.append(run.timings)
        sim.append(run.seconds)
        assert obj["ffmg_iterations"] == res.iterations
    bpy.context.view_layer.objects.active = cloud
    t = time.perf_counter()
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    via_ops = time.perf_counter() - t
    print(f"run_points: {n_points}")
    print(f"run_foil_vertices: {len(res.vertices)}")
    print(f"run_iterations: {res.iterations}")
    print(f"run_repeats: {repeats}")
    print(f"run_core_wrap_s: {min(core):.3f}")
    print(f"run_foil_s: {min(operator):.3f}")
    print(f"run_core_wrap_cpu_s: {min(core_cpu):.3f}")
    print(f"run_foil_cpu_s: {min(operator_cpu):.3f}")
    print(f"run_finish_s: {min(finish):.3f}  (frames, curves, state, enclosure and intersection checks)")
    best = int(np.argmin(operator))
    print(f"run_simulation_s: {sim[best]:.3f}  (start and every iteration, inside run_foil)")
    print(f"run_keying_s: {timings[best]['keying']:.4f}  (shape keys, eval_time and history curves)")
    print(f"run_state_s: {timings[best]['state']:.4f}  (state, cloud, history stored on the foil)")
    print(f"run_checks_s: {timings[best]['checks']:.4f}  (enclosure and self-intersection of the result)")
    print(f"run_keying_share: {timings[best]['keying'] / sim[best]:.4f}  (keying / simulation)")
    print(f"run_operator_call_s: {via_ops:.3f}  (bpy.ops.ffmg.run_foil once, for reference)")
    print(f"run_ratio_to_core: {min(operator) / min(core):.2f}")
    print(f"run_ratio_to_core_cpu: {min(operator_cpu) / min(core_cpu):.2f}")
    return min(core), min(operator)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subdivisions", type=int, default=7, help="icosphere subdivisions (7: 40,962 vertices)")
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--points", type=int, default=300, help="cloud size for the run comparison")
    ap.add_argument("--subdivision-level", type=int, default=2)
    ap.add_argument("--run-iterations", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    print(f"blender: {bpy.app.version_string}")
    with extension_from_source() as ffmg:
        bench_frames(ffmg, args.subdivisions, args.iterations)
        bench_state(ffmg, 10 * 4 ** (args.subdivisions - 1) + 2, args.iterations)
        bench_run(ffmg, args.points, args.subdivision_level, args.run_iterations, args.repeats)
        bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)


if __name__ == "__main__":
    main()
