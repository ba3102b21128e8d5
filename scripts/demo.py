"""The main job, headless: the paper's whole experiment, written to out/.

    python scripts/demo.py --out out [--quick] [--paper]

A spherical mirror, collimated on-axis light, the focal body at the paper's 1% floor, FFMG
with the default settings (the tension foil; ``--paper``: the paper's edge-spring foil, all its
parameters the paper's); then out/ holds the .blend, the MP4 of the contraction, three
stills from it, PNG figures matching the paper's, the ray records and summary.json (optics
numbers, the wrap's guarantees, timings). One line per stage and a progress bar while the video
renders; Blender's own output (a line or two per rendered frame, and its EGL probing) goes to
out/demo.log, and any error line in it is shown at the end. Every output is rewritten on each run.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import shutil
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import bpy  # noqa: E402  (bpy before numpy users of mathutils)
import demo_figures  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402
from session import extension_from_source  # noqa: E402

# A fast sphere (f/0.67) so spherical aberration gives the focal body its mushroom shape.
RADIUS_OF_CURVATURE = 2.0
APERTURE = 1.5
RAYS = 200_000
GRID_RESOLUTION = 32
# The figure's cuts: the refined hull, then where these shares of the volume change are done, and the end.
FIGURE_SHARES = (0.25, 0.6, 0.95)
STILLS = ("still_hull.png", "still_contracting.png", "still_foil.png")
# Lines Blender prints while it probes EGL displays before rendering headless (harmless: it then
# renders on the one that works); anything else with "error" in it is shown.
HARMLESS = ("EGL Error (0x3009): EGL_BAD_MATCH",)

OUTPUTS = (
    "ffmg_demo.blend",
    "ffmg_foil.mp4",
    "rays.npz",
    "optics.json",
    "diagnostics.csv",
    "diagnostics_forces.csv",
    "summary.json",
    "fig_cloud.png",
    "fig_hull_refined.png",
    "fig_iterations.png",
    "fig_test_point_forces.png",
    "fig_nn_volume.png",
    *STILLS,
    "demo.log",
)


class Stages:
    """One line per stage on the terminal; Blender's own output (C code writing to the process's
    stdout and stderr: a line or two per rendered frame, its EGL probing) goes to the log file."""

    def __init__(self, log_path):
        self.t0 = time.perf_counter()
        self.timings = {}
        sys.stdout.flush()
        sys.stderr.flush()
        self.terminal = os.fdopen(os.dup(1), "w", buffering=1)
        self.log_path = log_path
        self.log = open(log_path, "w")  # noqa: SIM115  (closed by close())
        self._saved = [os.dup(1), os.dup(2)]
        os.dup2(self.log.fileno(), 1)
        os.dup2(self.log.fileno(), 2)

    def say(self, text, end="\n"):
        self.terminal.write(text + end)
        self.terminal.flush()

    def done(self, name, start, message):
        self.timings[name] = round(time.perf_counter() - start, 3)
        self.say(f"[demo {time.perf_counter() - self.t0:6.1f} s] {message}")

    def bar(self, label, n, total, width=30):
        filled = round(width * n / max(total, 1))
        if filled == getattr(self, "_filled", None) and n < total:
            return  # redrawn only when it grows (a log file gets a few dozen updates, not one a frame)
        self._filled = filled
        end = "\n" if n >= total else ""
        bar = "#" * filled + "." * (width - filled)
        self.say(f"\r[demo {time.perf_counter() - self.t0:6.1f} s] {label} [{bar}] {n}/{total}", end)

    def close(self):
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)
        self.log.close()
        errors = []
        with open(self.log_path, errors="replace") as fh:
            for line in fh:
                if ("error" in line.lower() or "traceback" in line.lower()) and not line.startswith(HARMLESS):
                    errors.append(line.rstrip())
        for line in errors[:20]:
            self.say(f"[demo] Blender said: {line}")


@contextlib.contextmanager
def frame_progress(stages, label, render_module):
    """A progress bar that advances with every frame of the video (Render Video's listeners)."""

    def on_frame(n, total):
        stages.bar(label, n, total)

    render_module.progress_listeners.append(on_frame)
    try:
        yield
    finally:
        render_module.progress_listeners.remove(on_frame)


def world_positions(obj, depsgraph):
    """(vertices in world space, triangles) of the foil as the frame shows it: a tension foil's
    iterations each have their own triangles, a shape-keyed foil's are all the same."""
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        mesh.calc_loop_triangles()
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        ev.to_mesh_clear()
    m = np.array(ev.matrix_world)
    return co.reshape(-1, 3).astype(float) @ m[:3, :3].T + m[:3, 3], tris.reshape(-1, 3)


def attribute(obj, name, dtype=np.int32):
    values = np.empty(len(obj.data.vertices), dtype=dtype)
    obj.data.attributes[name].data.foreach_get("value", values)
    return values


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}


def figure_iterations(volume, shares=FIGURE_SHARES) -> list[int]:
    """Iterations where these shares of the foil's volume change are done, and the last one."""
    v = np.asarray(volume, dtype=float)
    change = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(v)))])
    last = len(v) - 1
    if change[-1] <= 0:
        return sorted({max(1, round(s * last)) for s in shares} | {last})
    picks = [int(np.searchsorted(change, s * change[-1])) for s in shares]
    return sorted({min(max(k, 1), last) for k in picks} | {last})


def run(out: str, quick: bool, stages, extension: str = "ffmg", paper: bool = False) -> dict:
    summary = {"parameters": {}, "optics": {}, "focal_body": {}, "foil": {}, "timings_s": stages.timings}
    scene = bpy.context.scene

    t = time.perf_counter()
    bpy.ops.ffmg.add_mirror(
        shape="SPHERICAL", radius_of_curvature=RADIUS_OF_CURVATURE, aperture=APERTURE, resolution=48
    )
    mirror = bpy.context.active_object
    summary["mirror"] = mirror["ffmg_mirror"].to_dict()
    stages.done("mirror", t, f"spherical mirror R = {RADIUS_OF_CURVATURE}, D = {APERTURE}")

    t = time.perf_counter()
    scene.ffmg.ray_count = 20_000 if quick else RAYS
    scene.ffmg.grid_resolution = GRID_RESOLUTION
    scene.ffmg.min_density = 0.01  # the paper's floor: 1% of the incoming rays
    bpy.ops.ffmg.cast_rays(export_path=os.path.join(out, "rays.npz"), summary_path=os.path.join(out, "optics.json"))
    cloud = bpy.context.active_object
    points, _ = world_positions(cloud, bpy.context.evaluated_depsgraph_get())
    density = attribute(cloud, "density")
    with open(os.path.join(out, "optics.json"), encoding="utf-8") as fh:
        summary["optics"] = json.load(fh)
    summary["focal_body"] = {
        "points": len(points),
        "rays": int(cloud["ffmg_rays"]),
        "hit_fraction": float(cloud["ffmg_hit_fraction"]),
        "density_floor": int(cloud["ffmg_density_floor"]),
        "max_density": int(cloud["ffmg_max_density"]),
        "cell_size": float(cloud["ffmg_cell_size"]),
        "grid_resolution": GRID_RESOLUTION,
    }
    stages.done("rays", t, f"traced {cloud['ffmg_rays']:,} rays; focal body of {len(points)} cells")

    t = time.perf_counter()
    bpy.context.view_layer.objects.active = mirror
    bpy.ops.ffmg.add_detector()
    detector = bpy.context.active_object
    bpy.ops.ffmg.analyze_spot()
    rms_paraxial = float(detector["ffmg_rms_radius"])
    bpy.ops.ffmg.optimize_focus()
    summary["optics"]["detector"] = {
        "rms_radius_at_paraxial_focus": rms_paraxial,
        "best_focus_rms_radius": float(detector["ffmg_rms_radius"]),
        "best_focus_position": list(map(float, detector.matrix_world.translation)),
        "spot_centroid": list(map(float, detector["ffmg_spot_centroid"])),
    }
    stages.done("detector", t, f"best focus RMS {detector['ffmg_rms_radius']:.5g} (paraxial plane {rms_paraxial:.5g})")

    t = time.perf_counter()
    bpy.ops.object.select_all(action="DESELECT")
    cloud.select_set(True)
    bpy.context.view_layer.objects.active = cloud
    if quick:
        scene.ffmg.deformation_max_iterations = 60
    if paper:  # the paper's foil; every other foil setting's default is the paper's already
        scene.ffmg.membrane = "EDGE_SPRINGS"
    summary["parameters"] = {
        name: getattr(scene.ffmg, name)
        for name in scene.ffmg.bl_rna.properties.keys()
        if name not in ("rna_type", "name")
    }
    bpy.ops.ffmg.run_foil()
    foil = bpy.context.active_object
    stages.done("foil", t, f"FFMG: {foil['ffmg_iterations']} iterations, {len(foil.data.vertices)} vertices")

    t = time.perf_counter()
    bpy.ops.ffmg.validate_foil()
    summary["foil"] = {
        "iterations": int(foil["ffmg_iterations"]),
        "vertices": len(foil.data.vertices),
        "faces": len(foil.data.polygons),
        "enclosed_fraction": float(foil["ffmg_enclosed_fraction"]),
        "self_intersections": int(foil["ffmg_self_intersections"]),
    }
    bpy.ops.ffmg.export_diagnostics(filepath=os.path.join(out, "diagnostics.csv"))
    stages.done(
        "validate",
        t,
        f"enclosed {100 * summary['foil']['enclosed_fraction']:.2f}% of the points, "
        f"{summary['foil']['self_intersections']} self-intersecting face pairs",
    )

    t = time.perf_counter()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    last = int(foil["ffmg_iterations"])
    history = read_csv(os.path.join(out, "diagnostics.csv"))
    picked = figure_iterations(history["volume"])
    frames, frame_faces = {}, {}
    for k in (0, *picked):
        scene.frame_set(scene.frame_start + k)
        frames[k], frame_faces[k] = world_positions(foil, depsgraph)
    faces = frame_faces[last]
    hull = ConvexHull(points)
    summary["foil"]["volume_over_hull"] = float(_volume(frames[last], faces) / hull.volume)
    summary["foil"]["closed_manifold"] = _closed(faces)
    demo_figures.cloud(os.path.join(out, "fig_cloud.png"), points, density)
    faces_at_0 = int(history["n_faces"][0]) if "n_faces" in history else len(frame_faces[0])
    demo_figures.hull_and_refined(
        os.path.join(out, "fig_hull_refined.png"), points, hull.simplices, frames[0], frame_faces[0], faces_at_0
    )
    demo_figures.iterations(os.path.join(out, "fig_iterations.png"), points, frames, frame_faces)
    summary["foil"]["figure_iterations"] = picked
    demo_figures.nn_and_volume(
        os.path.join(out, "fig_nn_volume.png"), history["iteration"], history["mean_nn_distance"], history["volume"]
    )
    forces = read_csv(os.path.join(out, "diagnostics_forces.csv"))
    if forces:
        vertex = int(forces["vertex"][0])
        pick = forces["vertex"] == vertex
        series = {
            name: np.stack([forces[f"{name}_{a}"][pick] for a in "xyz"], axis=1)
            for name in ("pressure", "elastic", "total", "displacement")
            if f"{name}_x" in forces
        }
        demo_figures.test_point_forces(
            os.path.join(out, "fig_test_point_forces.png"), forces["iteration"][pick], series, vertex
        )
    scene.frame_set(scene.frame_start + last)
    stages.done("figures", t, "figures written")

    t = time.perf_counter()
    scene.render.resolution_x, scene.render.resolution_y = (320, 240) if quick else (640, 480)
    scene.render.resolution_percentage = 100
    scene.render.fps = 24
    bpy.context.view_layer.objects.active = foil
    keep = tempfile.mkdtemp(prefix="ffmg-demo-frames-")
    try:
        seconds = 2.0 if quick else 6.0
        with frame_progress(stages, "rendering the video", sys.modules[f"{extension}.operators.render"]):
            bpy.ops.ffmg.render_video(filepath=os.path.join(out, "ffmg_foil.mp4"), seconds=seconds, frames_dir=keep)
        frames_kept = sorted(os.listdir(keep))
        # Stills for the user's guide: the video's first frame, one mid-contraction, its last.
        for name, index in zip(STILLS, (0, len(frames_kept) // 3, len(frames_kept) - 1), strict=True):
            shutil.copyfile(os.path.join(keep, frames_kept[index]), os.path.join(out, name))
    finally:
        shutil.rmtree(keep, ignore_errors=True)
    summary["video"] = {"frames": len(frames_kept), "seconds": round(time.perf_counter() - t, 1)}
    stages.done("video", t, f"rendered the contraction as {len(frames_kept)} frames to ffmg_foil.mp4 and 3 stills")

    t = time.perf_counter()
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out, "ffmg_demo.blend"))
    stages.done("blend", t, "saved ffmg_demo.blend")
    return summary


def _volume(vertices, faces):
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _closed(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="out")
    parser.add_argument("--quick", action="store_true", help="fewer rays and iterations, a small video")
    parser.add_argument("--paper", action="store_true", help="the paper's edge-spring foil instead of the default")
    args = parser.parse_args()
    out = os.path.abspath(args.out)
    try:
        os.makedirs(out, exist_ok=True)
        probe = os.path.join(out, ".write-test")
        with open(probe, "w") as fh:
            fh.write("")
        os.remove(probe)
    except OSError as err:
        print(f"demo: cannot write to the output folder {out}: {err}", file=sys.stderr)
        return 1
    for name in OUTPUTS:  # nothing stale survives from an earlier run
        path = os.path.join(out, name)
        if os.path.exists(path):
            os.remove(path)
    t0 = time.perf_counter()
    stages = Stages(os.path.join(out, "demo.log"))
    try:
        with extension_from_source():
            bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)
            try:
                summary = run(out, args.quick, stages, paper=args.paper)
            except RuntimeError as err:  # an operator reported an error
                stages.say(f"demo: {err}")
                return 1
    finally:
        stages.close()
    summary["timings_s"]["total"] = round(time.perf_counter() - t0, 3)
    with open(os.path.join(out, "summary.json"), "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2, default=lambda o: o if isinstance(o, (int, float, str)) else str(o))
    stages.say(f"[demo {summary['timings_s']['total']:6.1f} s] wrote {os.path.join(out, 'summary.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
