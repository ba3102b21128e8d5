"""``make bench``: FFMG against the convex hull and CGAL's 3D alpha wrap; scaling; optics → bench/RESULTS.md.

    .venv/bin/python bench/run.py            # the full benchmark, bounded to ~18 minutes on 2 cores
    .venv/bin/python bench/run.py --quick    # the same sections, smaller, in ~2 minutes

Sections:

1. the benchmark clouds (``bench/clouds.py``): each wrapped by the convex hull, by CGAL's alpha wrap
   (alpha = bbox diagonal / 20, offset = alpha / 30) and by FFMG (``ffmg_addon.foil.wrap`` with
   the paper's defaults), measured by ``bench/metrics.py``;
2. scaling (issue 6): cloud sizes 1e3 … 1e6 and foils of ~1k … ~200k vertices, time per
   iteration, total time and peak memory, beside CGAL on the same clouds;
3. where an iteration's time goes: the output of ``bench/bench_floor.py`` (the guarded iteration by
   phase, and the paper's bare Step 3 through the core and as lean as numpy allows);
4. optics: the output of ``bench/bench_optics.py`` (another engineer's script), at several ray counts;
5. wave optics: the output of ``bench/bench_wave.py``, the diffraction intensity on 64³ grids around
   the focus of three mirrors (issue 17: at most 30 s each).

Every case runs in its own subprocess (``--worker``), so a crash or a hang costs only that case
and ``ru_maxrss`` is that case's peak memory. Time is bounded: a global budget is shared out over
the cases still to run (an FFMG run stops cleanly between iterations when its share is spent,
through ``wrap``'s ``on_iteration`` callback, and is measured as it stands); a case whose share
has run out is reported as "skipped: time". ``make bench`` installs ``bench/requirements.txt``
(CGAL, GPL-3, benchmark only) into the venv when it is missing.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import traceback

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
for _p in (ROOT, HERE):
    if _p not in sys.path:
        sys.path.insert(0, _p)

CLOUD_ORDER = [
    "focal_body",
    "star",
    "cup",
    "dumbbell",
    "torus",
    "mug",
    "disc",
    "blob",
    "bowl",
    "helix",
    "shell",
    "scan",
]
# Clouds the tension foil (foil/tension.py, the default membrane) is measured on: all of them.
TENSION_CLOUDS = list(CLOUD_ORDER)


def tension_budget(quick: bool) -> float:
    """Seconds per tension-foil wrap: its 200 iterations at 1–2 s each (the global budget grows by
    these, so the rest of the benchmark keeps its time)."""
    return 8.0 if quick else 300.0


CGAL_PIN = "bench/requirements.txt"


# =========================================================================== dependencies


def cgal_status() -> tuple[bool, str]:
    try:
        from importlib.metadata import version

        import CGAL.CGAL_Alpha_wrap_3  # noqa: F401

        return True, version("cgal")
    except Exception as exc:  # ImportError, or a broken wheel
        return False, f"{type(exc).__name__}: {exc}"


def ensure_deps(log) -> tuple[bool, str]:
    """Import CGAL, installing bench/requirements.txt into this interpreter's venv if needed."""
    ok, info = cgal_status()
    if ok:
        return ok, info
    log(f"cgal missing ({info}); installing {CGAL_PIN} …")
    cmd = [sys.executable, "-m", "pip", "install", "--quiet", "-r", os.path.join(ROOT, CGAL_PIN)]
    try:
        subprocess.run(cmd, check=True, timeout=600)
    except (subprocess.SubprocessError, OSError) as exc:
        return False, f"pip install failed: {exc}"
    import importlib

    importlib.invalidate_caches()
    return cgal_status()


# =========================================================================== worker side


def _rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _cloud(task):
    import clouds
    import numpy as np

    kw = task.get("cloud_kwargs") or {}
    if task["cloud"] == "focal_body":
        p = clouds.focal_body(**kw)
    else:
        p = clouds.CLOUDS[task["cloud"]](task.get("n", 4000), task.get("seed", 0), **kw)
    return np.ascontiguousarray(p, dtype=np.float64)


def _cgal_wrap(points, alpha_div: float):
    import metrics
    import numpy as np
    from CGAL.CGAL_Alpha_wrap_3 import Point_3_Vector, alpha_wrap_3
    from CGAL.CGAL_Kernel import Point_3
    from CGAL.CGAL_Polyhedron_3 import Polyhedron_3

    alpha = metrics.bbox_diagonal(points) / alpha_div
    t0 = time.perf_counter()
    pts = Point_3_Vector()
    for x, y, z in points.tolist():
        pts.append(Point_3(x, y, z))
    t1 = time.perf_counter()
    poly = Polyhedron_3()
    alpha_wrap_3(pts, alpha, alpha / 30.0, poly)
    t2 = time.perf_counter()
    # Read the polyhedron through its handles: write_to_file's OFF keeps only ~5 significant digits.
    coords = []
    for i, vh in enumerate(poly.vertices()):
        vh.set_id(i)
        q = vh.point()
        coords.append((q.x(), q.y(), q.z()))
    tris = []
    for fh in poly.facets():
        if fh.facet_degree() != 3:
            raise RuntimeError("CGAL returned a non-triangular face")
        h = fh.halfedge()
        tris.append((h.vertex().id(), h.next().vertex().id(), h.next().next().vertex().id()))
    v = np.array(coords, float).reshape(-1, 3)
    f = np.array(tris, np.int64).reshape(-1, 3)
    return v, f, {"seconds": t2 - t1, "convert_seconds": t1 - t0, "alpha": alpha, "iterations": None}


def _ffmg_wrap(points, task, progress_path, membrane="EDGE_SPRINGS"):
    """FFMG with the paper's edge springs (``foil.wrap``) or the tension foil (``foil.tension``)."""
    if membrane == "TENSION":
        from ffmg_addon.foil import tension

        params = tension.TensionParams(**(task.get("params") or {}))

        def wrap(points, params, on_iteration):
            return tension.wrap(points, params, on_iteration=lambda k, v, f, stats: on_iteration(k, v, stats))

        max_iterations = params.max_iterations
    else:
        from ffmg_addon.foil import FoilParams, wrap

        # the paper's foil by name: the default membrane is the tension foil
        params = FoilParams(**{"membrane": "EDGE_SPRINGS", **(task.get("params") or {})})
        max_iterations = params.deformation_max_iterations
    budget = float(task.get("budget", 60.0))
    cap = task.get("max_iterations")
    stamps = []  # (k, time, vertices)
    t0 = time.perf_counter()

    def progress(final=False):
        if not stamps:
            return
        k0, s0, _ = stamps[0]
        d = {
            "start_seconds": s0 - t0,
            "iteration_times": [round(b[1] - a[1], 6) for a, b in zip(stamps, stamps[1:])],
            "iterations": stamps[-1][0],
            "iteration_seconds": stamps[-1][1] - s0,
            "vertex_iterations": int(sum(s[2] for s in stamps[1:])),
            "vertices": stamps[-1][2],
            "final": final,
        }
        tmp = progress_path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(d, fh)
        os.replace(tmp, progress_path)
        return d

    def on_iteration(k, vertices, stats):
        stamps.append((int(k), time.perf_counter(), int(len(vertices))))
        progress()
        if time.perf_counter() - t0 > budget:
            return False
        if cap is not None and k >= cap:
            return False
        return True

    res = wrap(points, params, on_iteration=on_iteration)
    t1 = time.perf_counter()
    d = progress(final=True) or {}
    reason = "converged" if res.converged else ("stopped" if res.stopped else "max iterations")
    if res.stopped:
        reason = "iteration cap" if (cap is not None and res.iterations >= cap) else "time budget"
    it_s = d.get("iteration_seconds", 0.0)
    info = {
        "seconds": t1 - t0,
        "start_seconds": d.get("start_seconds"),
        "iteration_seconds": it_s,
        "iterations": int(res.iterations),
        "max_iterations": int(max_iterations),
        "stop_reason": reason,
        "vertex_iterations": d.get("vertex_iterations", 0),
        "vips": d.get("vertex_iterations", 0) / it_s if it_s > 0 else None,
        "seconds_per_iteration": it_s / res.iterations if res.iterations else None,
        "first_iteration_seconds": (d.get("iteration_times") or [None])[0],
        "warnings": [str(w) for w in res.warnings][:5],
    }
    return res.vertices, res.faces, info


def run_case(task: dict, progress_path: str) -> dict:
    import metrics
    import numpy as np

    out = {"task": task}
    t = time.perf_counter()
    points = _cloud(task)
    out["cloud_seconds"] = time.perf_counter() - t
    out["n_points"] = int(len(points))
    out["diag"] = metrics.bbox_diagonal(points)
    out["rss_base_mb"] = _rss_mb()
    method = task["method"]
    t = time.perf_counter()
    try:
        if method == "hull":
            v, f = metrics.convex_hull(points)
            info = {"iterations": None}
        elif method == "cgal":
            v, f, info = _cgal_wrap(points, task.get("alpha_div", 20.0))
        elif method == "ffmg":
            v, f, info = _ffmg_wrap(points, task, progress_path)
        elif method == "tension":
            v, f, info = _ffmg_wrap(points, task, progress_path, membrane="TENSION")
        else:
            raise ValueError(method)
    except MemoryError as exc:
        cap = memory_cap_bytes() / 2**30
        out.update(ok=False, error=f"MemoryError (case capped at {cap:.1f} GiB of address space): {exc}"[:200])
        out["seconds"] = time.perf_counter() - t
        out["rss_peak_mb"] = _rss_mb()
        return out
    except Exception as exc:
        out.update(ok=False, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=6))
        out["seconds"] = time.perf_counter() - t
        out["rss_peak_mb"] = _rss_mb()
        return out
    info.setdefault("seconds", time.perf_counter() - t)
    out.update(info)
    out["ok"] = True
    out["rss_peak_mb"] = _rss_mb()
    mode = task.get("measure", "full")
    if mode != "none":
        pts = points
        sample = task.get("enclosure_sample")
        if sample and len(points) > sample:
            pts = points[np.random.default_rng(1).choice(len(points), sample, replace=False)]
            out["measured_on"] = int(sample)
        t = time.perf_counter()
        m = metrics.measure(v, f, pts, hull=metrics.hull_measures(points), intersections=(mode == "full"))
        if pts is not points:  # distances over the whole cloud, enclosure on the sample
            m.update(_full_distance(v, f, points, out["diag"]))
        out["metrics"] = m
        out["measure_seconds"] = time.perf_counter() - t
    else:
        out["metrics"] = {"vertices": int(len(np.unique(f))), "faces": int(len(f))}
    return out


def _full_distance(v, f, points, diag):
    from ffmg_addon import geometry

    d = geometry.surface_to_cloud_distance(v, f, points)
    return {"dist_mean": d["mean"] / diag, "dist_max": d["max"] / diag}


def memory_cap_bytes() -> int:
    """Address-space cap of a case: 45% of RAM, at most 10 GiB, so that a runaway case fails with
    MemoryError instead of waking the kernel's OOM killer on a machine shared with other work."""
    total = 16 << 30
    try:
        with open("/proc/meminfo") as fh:
            total = int(fh.readline().split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return int(min(10 << 30, 0.45 * total))


def worker_main(task_path: str, out_path: str) -> int:
    import resource

    cap = memory_cap_bytes()
    try:
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    except (ValueError, OSError):
        pass
    with open(task_path) as fh:
        task = json.load(fh)
    try:
        out = run_case(task, out_path + ".progress")
    except Exception as exc:
        out = {"task": task, "ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    with open(out_path, "w") as fh:
        json.dump(out, fh, default=_json_default)
    return 0


def _json_default(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    return str(o)


# =========================================================================== parent side


class Clock:
    """A global time budget shared out over the cases still to run, in proportion to their nominal cost."""

    def __init__(self, total: float):
        self.t0 = time.monotonic()
        self.total = total

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def remaining(self) -> float:
        return self.total - self.elapsed()

    def share(self, nominal: float, nominal_left: float) -> float:
        """This case's seconds: its nominal cost, scaled down if the time left is short."""
        if nominal_left <= 0:
            return nominal
        return min(nominal, self.remaining() * nominal / nominal_left)


def spawn(task: dict, timeout: float) -> dict:
    """Run one case in a subprocess; on timeout return what its progress file says."""
    with tempfile.TemporaryDirectory(prefix="ffmg-bench-") as d:
        tp, op = os.path.join(d, "task.json"), os.path.join(d, "out.json")
        with open(tp, "w") as fh:
            json.dump(task, fh)
        t = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--worker", tp, op],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            out = {"task": task, "ok": False, "error": f"skipped: time (killed after {timeout:.0f} s)", "timeout": True}
            pp = op + ".progress"
            if os.path.exists(pp):
                with open(pp) as fh:
                    out["progress"] = json.load(fh)
            return out
        wall = time.monotonic() - t
        if os.path.exists(op):
            with open(op) as fh:
                out = json.load(fh)
        else:
            tail = (err or "").strip().splitlines()[-3:]
            why = " (SIGKILL: out of memory?)" if proc.returncode == -9 else ""
            out = {"task": task, "ok": False, "error": f"worker died (exit {proc.returncode}{why}): {' | '.join(tail)}"}
        out["wall_seconds"] = wall
        return out


class Plan:
    """The cases of a run, in order, each with a nominal cost (seconds) and an FFMG budget."""

    def __init__(self, clock: Clock, log):
        self.cases = []  # (section, key, task, nominal, overhead)
        self.clock = clock
        self.log = log
        self.results = {}

    def add(self, section, key, task, overhead, budget=0.0):
        self.cases.append((section, key, task, overhead + budget, overhead, budget))

    def run(self):
        # The same case (budget aside) asked for twice runs once.
        keys = [json.dumps({k: v for k, v in c[2].items() if k != "budget"}, sort_keys=True) for c in self.cases]
        first = [keys.index(k) == i for i, k in enumerate(keys)]
        done = {}
        for i, (section, key, task, nominal, overhead, budget) in enumerate(self.cases):
            same = keys[i]
            if not first[i]:
                self.results[(section, key)] = done[same]
                self.log(f"[{self.clock.elapsed():6.0f} s] {section} {key}: (same case as above)")
                continue
            left = sum(c[3] for j, c in enumerate(self.cases) if j >= i and first[j])
            share = self.clock.share(nominal, left)
            if not budget or section == "main":
                # A case without an FFMG budget (the hull, CGAL) takes seconds, and the main table is
                # what the goals are read from: these run in full whenever the time left holds them,
                # whatever the long scaling cases after them are owed.
                share = min(nominal, max(self.clock.remaining(), 0.0))
            if task.get("kind") in ("optics", "floor", "wave"):
                res = run_script(task, max(share, 0.5 * nominal), max(20.0, self.clock.remaining() + 30.0))
            elif share < 0.5 * overhead or (budget and share - overhead < min(2.0, 0.25 * budget)):
                res = {"task": task, "ok": False, "error": "skipped: time", "skipped": True}
            else:
                if budget:
                    task = dict(task, budget=max(1.0, share - overhead))
                # Kill a case that overruns its share by much (an FFMG iteration can take minutes), and
                # never let one run far past the global budget.
                timeout = share + 2 * overhead + 10.0
                timeout = min(timeout, max(15.0, self.clock.remaining() + 30.0))
                res = spawn(task, timeout)
            self.results[(section, key)] = res
            done[same] = res
            self.log(f"[{self.clock.elapsed():6.0f} s] {section} {key}: {_short(res)}")
        return self.results


def _short(res):
    if not res.get("ok"):
        return res.get("error", "failed")
    if res.get("task", {}).get("kind") in ("optics", "floor", "wave"):
        # An optics run's goal line (cast_rays over the bare BVHTree loop), when it measured one.
        ratio = [ln.strip() for ln in res.get("stdout", "").splitlines() if ln.startswith("ratio_cast_rays_over_loop")]
        return f"{res.get('seconds', 0):.1f} s" + (f"; {' '.join(ratio[0].split())}" if ratio else "")
    m = res.get("metrics", {})
    parts = [f"{res.get('seconds', 0):.2f} s", f"V={m.get('vertices')}"]
    if res.get("iterations") is not None:
        parts.append(f"it={res['iterations']} ({res.get('stop_reason')})")
    if "enclosed_fraction" in m:
        parts.append(f"enc={m['enclosed_fraction']:.4f}")
    if "self_intersections" in m:
        parts.append(f"si={m['self_intersections']}")
    if "volume_over_hull" in m:
        parts.append(f"vol={m['volume_over_hull']:.3f}")
    return ", ".join(parts)


# --------------------------------------------------------------------------- optics


def run_script(task, seconds, limit):
    """Run task["script"] (bench/bench_optics.py or bench/bench_floor.py); return its stdout and
    Markdown. If it prints Blender's exit-time leak report and then hangs (seen with bpy 4.5 after
    the optics script's operator timings), it is killed a few seconds later and its output kept."""
    import threading

    script = os.path.join(HERE, task["script"])
    if not os.path.exists(script):
        return {"task": task, "ok": False, "error": f"bench/{task['script']} not present"}
    timeout = min(limit, 3 * seconds + 30)
    t = time.monotonic()
    extra, md_path = [], None
    with open(script) as fh:
        if '"--markdown"' in fh.read():
            fd, md_path = tempfile.mkstemp(suffix=".md", prefix="ffmg-optics-")
            os.close(fd)
            extra = ["--markdown", md_path]
    proc = subprocess.Popen(
        [sys.executable, script, *task["args"], *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err, exiting = [], [], []

    def pump(stream, sink, watch):
        for line in stream:
            sink.append(line)
            if watch and ("leak detector" in line or "Not freed memory blocks" in line) and not exiting:
                exiting.append(time.monotonic())

    threads = [
        threading.Thread(target=pump, args=(proc.stdout, out, True), daemon=True),
        threading.Thread(target=pump, args=(proc.stderr, err, True), daemon=True),
    ]
    for th in threads:
        th.start()
    note, ok = None, True
    while proc.poll() is None:
        now = time.monotonic()
        if exiting and now - exiting[0] > 5.0:
            proc.kill()
            note = "the script printed everything, then hung in Blender's exit; killed 5 s after its leak report"
            break
        if now - t > timeout:
            proc.kill()
            note, ok = f"skipped: time (killed after {timeout:.0f} s)", False
            break
        time.sleep(0.2)
    proc.wait()
    for th in threads:
        th.join(timeout=2)
    rc = proc.returncode
    markdown = ""
    if md_path:
        with open(md_path) as fh:
            markdown = fh.read().strip()
        os.remove(md_path)
    if note is None and rc != 0:
        ok, note = False, f"exit {rc}: {''.join(err).strip().splitlines()[-1:]}"
    return {
        "task": task,
        "ok": ok,
        "error": None if ok else note,
        "note": note if ok else None,
        "stdout": "".join(out),
        "markdown": markdown,
        "wall_seconds": time.monotonic() - t,
        "seconds": time.monotonic() - t,
    }


# =========================================================================== the plan


def build_plan(plan: Plan, a, cgal_ok: bool):
    q = a.quick
    n_main = 1500 if q else 4000
    fb_kwargs = {"ray_count": 30_000, "resolution": 24} if q else {"ray_count": 100_000, "resolution": 64}
    ffmg_budget = a.ffmg_budget or (4.0 if q else 55.0)
    clouds_wanted = [c for c in CLOUD_ORDER if not a.clouds or c in a.clouds.split(",")]
    for c in clouds_wanted:
        base = {"kind": "wrap", "cloud": c, "n": n_main, "seed": 0}
        if c == "focal_body":
            base["cloud_kwargs"] = fb_kwargs
        plan.add("main", (c, "hull"), dict(base, method="hull"), overhead=2.0)
        if cgal_ok:
            plan.add("main", (c, "cgal"), dict(base, method="cgal", alpha_div=20.0), overhead=2.5)
        # overhead: the metrics of a foil of 10k-20k vertices, long faces across a cup's mouth or a
        # dumbbell's neck included: 1-2 s measured, ~6 s for the worst foils seen (exact
        # self-intersections with the octree broad phase; they took tens of seconds before it)
        plan.add("main", (c, "ffmg"), dict(base, method="ffmg"), overhead=4.0 if q else 15.0, budget=ffmg_budget)
        if c in TENSION_CLOUDS:
            plan.add(
                "main",
                (c, "tension"),
                dict(base, method="tension"),
                overhead=4.0 if q else 15.0,
                budget=tension_budget(q),
            )
    if not a.no_optics:
        # (arguments, nominal seconds measured here): with bpy the script also times Blender's BVHTree and
        # the cast_rays operator; repeat 1 because its default of 3 takes ~80 s at 200k rays.
        runs = [(["--rays", "20000", "--repeat", "1"], 10.0)] if q else _optics_runs()
        for args, nominal in runs:
            plan.add(
                "optics", tuple(args), {"kind": "optics", "script": "bench_optics.py", "args": args}, overhead=nominal
            )
    if not a.no_wave:
        # (nominal seconds measured here): three 64³ grids, 1-2 s, 2 s and 18-22 s
        args = ["--n", "32"] if q else []
        task = {"kind": "wave", "script": "bench_wave.py", "args": args}
        plan.add("wave", tuple(args), task, overhead=5.0 if q else 30.0)
    if not a.no_floor:
        # (nominal seconds measured here): two foils run 60 iterations, then 3 × 20 timed, four ways
        args = ["--levels", "2,3", "--warmup", "10", "--iterations", "5", "--repeat", "1"] if q else []
        plan.add(
            "floor",
            tuple(args),
            {"kind": "floor", "script": "bench_floor.py", "args": args},
            overhead=15.0 if q else 90.0,
        )
        # the tension foil's guarded iteration against the lean bare step on its own mesh
        args = ["--edges", "40", "--warmup", "5", "--iterations", "2"] if q else []
        plan.add(
            "floor",
            ("bench_tension_speed.py", *args),
            {"kind": "floor", "script": "bench_tension_speed.py", "args": args},
            overhead=10.0 if q else 240.0,
        )
    if not a.no_scaling:
        scale_budget = 2.0 if q else 240.0  # the big cases run their 200 iterations when the global budget allows
        sample = 20_000

        def size_case(n):
            base = {
                "kind": "wrap",
                "cloud": "star",
                "n": n,
                "seed": 1,
                "measure": "full",
                "enclosure_sample": sample,
                "params": {"subdivision_level": 3},
            }
            oh = 3.0 + n / 1e5 * 2.5  # cloud, hull, measures grow with n
            if cgal_ok:
                cg = {k: v for k, v in base.items() if k != "params"}
                plan.add("scale_n", (n, "cgal"), dict(cg, method="cgal", alpha_div=20.0), overhead=oh + n / 1e5 * 2)
            plan.add("scale_n", (n, "ffmg"), dict(base, method="ffmg"), overhead=oh + n / 1e5 * 3, budget=scale_budget)

        def level_case(lv):
            task = {
                "kind": "wrap",
                "cloud": "star",
                "n": 10_000,
                "seed": 1,
                "method": "ffmg",
                "params": {"subdivision_level": lv},
                "measure": "full" if lv <= 4 else "light",
                "enclosure_sample": sample,
            }
            plan.add("scale_v", ("ffmg", lv), task, overhead=4.0 * 2 ** max(0, lv - 3), budget=scale_budget)

        # Cheap cases first, the biggest (10⁶ points, ~55k and ~220k vertices) last: they get what is left.
        for n in [1_000, 10_000] if q else [1_000, 10_000, 100_000]:
            size_case(n)
        for lv in [2, 3] if q else [2, 3, 4]:
            level_case(lv)
        if cgal_ok:
            for div in [20, 40] if q else [20, 40, 80, 160]:
                task = {
                    "kind": "wrap",
                    "cloud": "star",
                    "n": 10_000,
                    "seed": 1,
                    "method": "cgal",
                    "measure": "full",
                    "enclosure_sample": sample,
                }
                plan.add("scale_v", ("cgal", div), dict(task, alpha_div=float(div)), overhead=3.0 + div / 20)
        if not q:
            size_case(1_000_000)
            level_case(5)
            level_case(6)


def _optics_runs():
    return [
        (["--rays", "10000", "--repeat", "1", "--no-bpy"], 5.0),
        (["--rays", "200000", "--repeat", "3"], 60.0),
        (["--rays", "1000000", "--repeat", "1", "--no-bpy"], 35.0),
        (["--rays", "10000", "--repeat", "1", "--cast-only"], 5.0),
        (["--rays", "100000", "--repeat", "1", "--cast-only"], 8.0),
        (["--rays", "1000000", "--repeat", "1", "--cast-only"], 15.0),
        (["--rays", "10000000", "--repeat", "1", "--cast-only"], 90.0),
    ]


# =========================================================================== the report


def machine_info(cgal_info: str) -> list[str]:
    import numpy
    import scipy

    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = "?"
    try:
        with open("/proc/meminfo") as fh:
            mem = f"{int(fh.readline().split()[1]) / 1024**2:.1f} GiB"
    except (OSError, ValueError, IndexError):
        pass

    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=20).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    dirty = git("status", "--porcelain", "--", "ffmg_addon")
    return [
        f"- Date: {datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- CPU: {cpu}; {os.cpu_count()} logical cores; {mem} RAM; {platform.system()} {platform.release()}",
        f"- Python {platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}, cgal {cgal_info}",
        f"- Code: commit {git('rev-parse', '--short', 'HEAD')}"
        + (
            f", with uncommitted changes in {len(dirty.splitlines())} file(s) under ffmg_addon/ "
            "(the core is in progress)"
            if dirty
            else ""
        ),
    ]


def _f(x, fmt="{:.3f}", none="–"):
    if x is None:
        return none
    try:
        if x != x:  # NaN
            return none
    except TypeError:
        return str(x)
    return fmt.format(x)


def _iters(r):
    if r.get("iterations") is None:
        return "–"
    s = f"{r['iterations']}"
    reason = r.get("stop_reason")
    if reason == "converged":
        return s + " (converged)"
    if reason == "time budget":
        return f"{s}/{r.get('max_iterations', '?')} (time budget)"
    if reason == "iteration cap":
        return f"{s} (cap)"
    return f"{s} (max)"


def main_table(results, clouds_done, descriptions) -> list[str]:
    head = (
        "| cloud | method | enclosed | closed manifold | self-int. (folds) | vol/hull | area/hull "
        "| dist mean / max (÷diag) | min angle ° | vertices | iterations | time s | Mvert·it/s |"
    )
    lines = [head, "|" + "---|" * 13]
    for c in clouds_done:
        for m, label in (
            ("hull", "convex hull"),
            ("cgal", "CGAL alpha wrap"),
            ("ffmg", "FFMG"),
            ("tension", "FFMG tension foil"),
        ):
            r = results.get(("main", (c, m)))
            if r is None:
                continue
            name = f"{c} ({r.get('n_points', '?')} pts)" if m == "hull" else ""
            if not r.get("ok"):
                err = r.get("error", "failed").replace("|", "/")
                extra = ""
                if r.get("progress"):
                    pr = r["progress"]
                    extra = f" after {pr.get('iterations')} iterations"
                lines.append(f"| {name} | {label} | **failed{extra}**: {err[:160]} |" + " |" * 10)
                continue
            x = r.get("metrics", {})
            mf = (
                "yes"
                if x.get("closed_manifold") and x.get("oriented")
                else ("**no**" if "closed_manifold" in x else "?")
            )
            si = x.get("self_intersections")
            si_s = "?" if si is None else (f"{si}" if si == 0 else f"**{si}**")
            if x.get("self_intersections_eps0") is not None:
                si_s += f" [{x['self_intersections_eps0']} exact]"
            si_s += f" ({x.get('folds', '?')})"
            enc = x.get("enclosed_fraction")
            enc_s = _f(enc, "{:.4f}") if enc is None or enc >= 1 else f"**{enc:.4f}**"
            vips = r.get("vips")
            lines.append(
                f"| {name} | {label} | {enc_s} | {mf} | {si_s} | {_f(x.get('volume_over_hull'))} "
                f"| {_f(x.get('area_over_hull'))} "
                f"| {_f(x.get('dist_mean'), '{:.4f}')} / {_f(x.get('dist_max'), '{:.4f}')} "
                f"| {_f(x.get('min_angle'), '{:.1f}')} | {x.get('vertices', '?')} | {_iters(r)} "
                f"| {_f(r.get('seconds'), '{:.2f}')} | {_f(vips / 1e6 if vips else None, '{:.3f}')} |"
            )
    return lines


def goals_table(results, clouds_done) -> list[str]:
    lines = [
        "| cloud | enclosed = 1 | closed manifold | 0 self-int. | vol/hull ≤ alpha wrap's | ≥ 5 M vert·it/s |",
        "|---|---|---|---|---|---|",
    ]
    for c in clouds_done:
        f = results.get(("main", (c, "ffmg")))
        g = results.get(("main", (c, "cgal")))
        if f is None:
            continue
        if not f.get("ok"):
            lines.append(f"| {c} | failed | failed | failed | failed | failed |")
            continue
        x = f.get("metrics", {})
        y = (g or {}).get("metrics", {}) if g and g.get("ok") else {}

        def yn(b):
            return "–" if b is None else ("yes" if b else "**no**")

        vol_ok = None
        if "volume_over_hull" in x and "volume_over_hull" in y:
            vol_ok = x["volume_over_hull"] <= y["volume_over_hull"]
        vips = f.get("vips")
        partial = "" if f.get("stop_reason") in ("converged", "max iterations") else f", at {f.get('iterations')} it."
        lines.append(
            f"| {c} | {yn(x.get('enclosed_fraction', 0) >= 1 if 'enclosed_fraction' in x else None)} "
            f"| {yn(x.get('closed_manifold') if 'closed_manifold' in x else None)} "
            f"| {yn(x.get('self_intersections') == 0 if 'self_intersections' in x else None)} "
            f"| {yn(vol_ok)} ({_f(x.get('volume_over_hull'))} vs {_f(y.get('volume_over_hull'))}{partial}) "
            f"| {yn(vips >= 5e6 if vips else None)} ({_f(vips / 1e6 if vips else None, '{:.3f}')} M) |"
        )
    return lines


def quality_table(results, clouds_done) -> list[str]:
    """Issue 14's goals, for each foil beside alpha wrap: volume, area and largest distance no
    larger, 99% of triangles at 10° or more, under 0.5% of edges folded beyond 150°, alpha wrap's
    genus, at most 20× its faces."""
    lines = [
        "| cloud | method | vol ≤ AW | area ≤ AW | max dist ≤ AW | 1% angle ≥ 10° | pleats < 0.5% | genus = AW "
        "| faces ≤ 20× AW |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def yn(ok, text):
        return f"{'yes' if ok else '**no**'} ({text})"

    for c in clouds_done:
        g = results.get(("main", (c, "cgal")))
        y = g.get("metrics", {}) if g and g.get("ok") else None
        for m, label in (("ffmg", "FFMG"), ("tension", "tension foil")):
            r = results.get(("main", (c, m)))
            if r is None or not r.get("ok") or y is None:
                continue
            x = r.get("metrics", {})
            try:
                row = [
                    yn(
                        x["volume_over_hull"] <= y["volume_over_hull"],
                        f"{x['volume_over_hull']:.3f} vs {y['volume_over_hull']:.3f}",
                    ),
                    yn(
                        x["area_over_hull"] <= y["area_over_hull"],
                        f"{x['area_over_hull']:.3f} vs {y['area_over_hull']:.3f}",
                    ),
                    yn(x["dist_max"] <= y["dist_max"], f"{x['dist_max']:.4f} vs {y['dist_max']:.4f}"),
                    yn(x["angle_p01"] >= 10.0, f"{x['angle_p01']:.1f}°"),
                    yn(x["pleat_fraction"] < 0.005, f"{100 * x['pleat_fraction']:.2f}%"),
                    yn(x["genus"] == y["genus"], f"{x['genus']} vs {y['genus']}"),
                    yn(x["faces"] <= 20 * y["faces"], f"{x['faces']} vs {y['faces']}"),
                ]
            except (KeyError, TypeError):
                continue
            lines.append(f"| {c} | {label} | " + " | ".join(row) + " |")
    return lines


def _mem(r):
    if not r.get("rss_peak_mb"):
        return "–"
    return f"{r['rss_peak_mb']:.0f} (+{r['rss_peak_mb'] - r.get('rss_base_mb', 0):.0f})"


def _progress_row(r):
    """Time-per-iteration from a killed run's progress file."""
    pr = r.get("progress") or {}
    if not pr:
        return None
    it = pr.get("iterations") or 0
    return {
        "start": pr.get("start_seconds"),
        "it": it,
        "spi": pr.get("iteration_seconds", 0) / it if it else None,
        "first": (pr.get("iteration_times") or [None])[0],
        "V": pr.get("vertices"),
    }


def scale_tables(results, quick) -> list[str]:
    out = []
    rows_n = [k for k in results if k[0] == "scale_n"]
    if rows_n:
        out += [
            "### Cloud size (star cloud, 6 arms; FFMG at the paper's defaults, subdivision level 3)",
            "",
            "FFMG runs stop at their time budget; *s/iteration* is measured over the iterations run and "
            "*200 it. (proj.)* is start + 200 × s/iteration. Memory: peak RSS of the case's process in MiB, "
            "and in brackets its growth over the process after imports and cloud generation; each case is capped "
            f"at {memory_cap_bytes() / 2**30:.1f} GiB of address space. Enclosure is "
            "measured on a 20,000-point random sample for larger clouds.",
            "",
            "| points | method | vertices | start s | iterations | first it. s | s/iteration | total s "
            "| 200 it. (proj.) s | enclosed | self-int. | peak MiB |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for n in sorted({k[1][0] for k in rows_n}):
            for m in ("cgal", "ffmg"):
                r = results.get(("scale_n", (n, m)))
                if r is None:
                    continue
                out.append(_scale_row(f"{n:,}", "CGAL α=d/20" if m == "cgal" else "FFMG", r))
        out.append("")
    rows_v = [k for k in results if k[0] == "scale_v"]
    if rows_v:
        out += [
            "### Foil size (star cloud, 10,000 points)",
            "",
            "FFMG at subdivision levels 2…; CGAL at smaller alphas (d = bbox diagonal) for outputs of comparable size.",
            "",
            "| method | vertices | start s | iterations | first it. s | s/iteration | Mvert·it/s | total s "
            "| 200 it. (proj.) s | enclosed | self-int. | peak MiB |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for k in sorted(rows_v, key=lambda k: (k[1][0] != "ffmg", k[1][1])):
            r = results[k]
            label = f"FFMG level {k[1][1]}" if k[1][0] == "ffmg" else f"CGAL α=d/{k[1][1]}"
            out.append(_scale_row(label, None, r, vips=True))
        out.append("")
    return out


def _scale_row(a, b, r, vips=False):
    cells = [a] + ([b] if b is not None else [])
    ncol = 12 - len(cells)
    if not r.get("ok"):
        pr = _progress_row(r)
        err = r.get("error", "failed").replace("|", "/")
        if pr and pr["it"]:
            fill = [
                str(pr["V"]),
                _f(pr["start"], "{:.2f}"),
                f"{pr['it']} (killed)",
                _f(pr["first"], "{:.3f}"),
                _f(pr["spi"], "{:.3f}"),
            ]
            if vips:
                fill.append(_f(pr["V"] / pr["spi"] / 1e6 if pr["spi"] else None, "{:.3f}"))
            fill += [err]
            fill += [""] * (ncol - len(fill))
            return "| " + " | ".join(cells + fill) + " |"
        if pr:
            err += f" (start {pr.get('start') or '?'} s)"
        return "| " + " | ".join(cells + [err[:140]] + [""] * (ncol - 1)) + " |"
    x = r.get("metrics", {})
    is_f = r.get("iterations") is not None
    spi = r.get("seconds_per_iteration")
    start = r.get("start_seconds") if is_f else None
    proj = (start or 0) + 200 * spi if (is_f and spi) else None
    total = r.get("seconds")
    cells += [
        str(x.get("vertices", "?")),
        _f(start, "{:.2f}"),
        _iters(r) if is_f else "–",
        _f(r.get("first_iteration_seconds"), "{:.3f}"),
        _f(spi, "{:.3f}"),
    ]
    if vips:
        v = r.get("vips")
        cells.append(_f(v / 1e6 if v else None, "{:.3f}"))
    enc = x.get("enclosed_fraction")
    cells += [
        _f(total, "{:.2f}"),
        _f(proj, "{:.0f}"),
        _f(enc, "{:.4f}") + (" (sample)" if r.get("measured_on") and enc is not None else ""),
        str(x.get("self_intersections", "–"))
        + (f" [{x['self_intersections_eps0']} exact]" if x.get("self_intersections_eps0") is not None else ""),
        _mem(r),
    ]
    return "| " + " | ".join(cells) + " |"


def optics_section(results) -> list[str]:
    rows = [(k, r) for k, r in results.items() if k[0] == "optics"]
    if not rows:
        return []
    out = ["## Optics (`bench/bench_optics.py`)", ""]
    for (_, args), r in rows:
        out.append(
            f"`bench/bench_optics.py {' '.join(args)}`"
            + (f" ({r['wall_seconds']:.0f} s)" if r.get("wall_seconds") else "")
        )
        out.append("")
        if r.get("markdown"):
            out += [r["markdown"], ""]
        elif r.get("stdout"):
            out += ["```", r["stdout"].rstrip(), "```"]
        if not r.get("ok"):
            out.append(f"*{r.get('error')}*")
        elif r.get("note"):
            out.append(f"*Note: {r['note']}.*")
        out.append("")
    if not any("10000000" in args and r.get("ok") for (_, args), r in rows):
        out.append("10⁷ rays: not run in this pass (the plan's time budget).")
        out.append("")
    return out


def wave_section(results) -> list[str]:
    rows = [(k, r) for k, r in results.items() if k[0] == "wave"]
    out = []
    for (_, args), r in rows:
        command = " ".join(["bench/bench_wave.py", *args])
        out += ["## Wave optics (`bench/bench_wave.py`)", "", f"`{command}`", ""]
        if r.get("markdown"):
            out += [r["markdown"], ""]
        elif r.get("stdout"):
            out += ["```", r["stdout"].rstrip(), "```", ""]
        if not r.get("ok"):
            out += [f"*{r.get('error')}*", ""]
    return out


def floor_section(results) -> list[str]:
    rows = [(k, r) for k, r in results.items() if k[0] == "floor"]
    if not rows:
        return []
    out = [
        "## Where an iteration's time goes (`bench/bench_floor.py`)",
        "",
        "The whole guarded iteration split by phase, and the paper's Step 3 alone (elastic and pressure "
        "forces, explicit Euler; no guard, snapping, smoothing or history), through the core's functions and "
        "written as lean as numpy allows (the fastest form of it we found): a floor for any numpy "
        "implementation of the paper's iteration, before any promise is checked. The tension foil's guarded "
        "iteration beside the same lean step on the tension foil's own mesh (`bench/bench_tension_speed.py`): "
        "issue 14 asks for at most 5 times.",
        "",
    ]
    for (_, args), r in rows:
        script = r.get("task", {}).get("script", "bench_floor.py")
        command = " ".join([f"bench/{script}", *(a for a in args if a != script)])
        out.append(f"`{command}` ({r.get('wall_seconds', 0):.0f} s)")
        out.append("")
        if r.get("markdown"):
            out += [r["markdown"], ""]
        if not r.get("ok"):
            out += [f"*{r.get('error')}*", ""]
    return out


def failures_section(results) -> list[str]:
    out = []
    for k, r in results.items():
        if r.get("ok") or r.get("skipped") or k[0] in ("optics", "floor", "wave"):
            continue
        out.append(f"- {k[0]} {k[1]}: {r.get('error')}")
        tb = r.get("traceback")
        if tb:
            out += ["", "  ```", *["  " + line for line in tb.strip().splitlines()[-6:]], "  ```"]
    warned = {}
    for k, r in results.items():
        for w in r.get("warnings") or ():
            warned.setdefault(w, []).append(k[1][0] if k[0] == "main" else f"{k[0]} {k[1]}")
    for w, where in warned.items():
        out.append(f"- FFMG warning on {', '.join(map(str, dict.fromkeys(where)))}: {w}")
    return (["## Failures and warnings", "", *out, ""]) if out else []


def write_report(path, a, results, info_lines, clock, load0, cgal_ok, cgal_info):
    import clouds

    clouds_done = [c for c in CLOUD_ORDER if any(k == ("main", (c, m)) for k in results for m in ("hull",))]
    load1 = os.getloadavg()
    command = " ".join([".venv/bin/python bench/run.py", *sys.argv[1:]]) if sys.argv[1:] else "make bench"
    lines = [
        "# FFMG benchmark results",
        "",
        f"Written by `{command}` "
        f"({'quick' if a.quick else ('partial' if a.clouds or a.no_scaling or a.no_optics or a.no_floor else 'full')} "
        f"run, {clock.elapsed() / 60:.1f} min). "
        "Numbers are from this run on this machine.",
        "",
        *info_lines,
        f"- Load average (1/5/15 min) at start {load0[0]:.2f}/{load0[1]:.2f}/{load0[2]:.2f}, at end "
        f"{load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f}: the 2 cores are shared with other work, so times are "
        "upper bounds.",
        "",
        "## Method",
        "",
        "- **convex hull**: scipy's Qhull, faces oriented outward.",
        "- **CGAL alpha wrap**: `CGAL.CGAL_Alpha_wrap_3.alpha_wrap_3(points, alpha, offset, Polyhedron_3)` "
        "with alpha = bbox diagonal / 20, offset = alpha / 30 (pip package `cgal`, GPL-3, benchmark only)."
        + ("" if cgal_ok else f" **Not available: {cgal_info}**"),
        "- **FFMG**: `ffmg_addon.foil.wrap(points, FoilParams())`, the paper's defaults (subdivision 3, "
        "200 iterations at most, …), stopped cleanly between iterations if its time budget runs out "
        f"({'quick: ~5 s' if a.quick else '~55 s'} per cloud, shared out from the global budget); the foil is then "
        "measured as it stands.",
        "- Measures (`bench/metrics.py` on `ffmg_addon.geometry`): *enclosed* = fraction of points with "
        "generalized winding number > ½ or on the surface; *closed manifold* = every edge in exactly two "
        "faces and consistently oriented; *self-int.* = intersecting face pairs sharing no vertex (in "
        "brackets, folds: adjacent faces meeting away from their shared vertices); *vol/hull*, *area/hull* "
        "over the convex hull's; *dist* = one-sided distance from the surface (vertices, edge midpoints, "
        "face centroids) to the nearest cloud point, mean and max, over the bbox diagonal; *min angle* = "
        "smallest triangle angle; *time* = the method's own time (for FFMG, start + iterations); "
        "*Mvert·it/s* = Σ over iterations of foil vertices, over the iteration time.",
        "",
        "## Benchmark clouds",
        "",
        "Seeded volume samples (`bench/clouds.py`). Focal body from " + clouds.focal_body_source() + ".",
        "",
    ]
    for c in clouds_done:
        desc = clouds.DESCRIPTIONS[c]
        kw = (results.get(("main", (c, "hull"))) or {}).get("task", {}).get("cloud_kwargs")
        if c == "focal_body" and kw:
            desc = (
                f"spherical mirror R=2, D=1.5: {kw['ray_count']:,} rays, {kw['resolution']}-cell grid over "
                f"x, y ∈ ±0.12, z ∈ [0.78, 1.06], cells crossed by ≥ 0.2% of the rays: a mushroom (the caustic's "
                "hollow cone as the cap, r ≤ 0.12 toward the mirror, and a filled axial stem through the paraxial "
                "focus z = 1)"
            )
        lines.append(f"- `{c}`: {desc}")
    lines += ["", "## Wraps", "", *main_table(results, clouds_done, clouds.DESCRIPTIONS), ""]
    lines += ["### Issue 4's goals, FFMG at the paper's defaults", "", *goals_table(results, clouds_done), ""]
    lines += [
        "### Issue 14's goals: each foil beside alpha wrap (alpha = diagonal/20)",
        "",
        *quality_table(results, clouds_done),
        "",
    ]
    sc = scale_tables(results, a.quick)
    if sc:
        lines += ["## Scaling", "", *sc]
    if not a.quick and not a.no_scaling:
        lines += [
            "Cloud size 10⁶ and foils of ~200k vertices run only if the budget allows; otherwise marked above.",
            "",
        ]
    lines += floor_section(results)
    lines += optics_section(results)
    lines += wave_section(results)
    lines += failures_section(results)
    with open(path, "w") as fh:
        fh.write("\n".join(lines).rstrip() + "\n")


# =========================================================================== main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a ~2-minute version of every section")
    ap.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    ap.add_argument("--budget", type=float, default=0.0, help="total seconds (default 1320, quick 110)")
    ap.add_argument("--ffmg-budget", type=float, default=0.0, help="seconds per FFMG wrap in the main table")
    ap.add_argument("--clouds", default="", help="comma-separated subset of " + ",".join(CLOUD_ORDER))
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--no-optics", action="store_true")
    ap.add_argument("--no-floor", action="store_true", help="skip bench/bench_floor.py (where the time goes)")
    ap.add_argument("--no-wave", action="store_true", help="skip bench/bench_wave.py (wave optics on a 64³ grid)")
    ap.add_argument("--json", default="", help="also dump the raw results here")
    ap.add_argument("--worker", nargs=2, metavar=("TASK", "OUT"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        return worker_main(*a.worker)

    def log(msg):
        print(msg, flush=True)

    load0 = os.getloadavg()
    wanted = [c for c in CLOUD_ORDER if not a.clouds or c in a.clouds.split(",")]
    extra = sum(tension_budget(a.quick) for c in wanted if c in TENSION_CLOUDS)
    clock = Clock(a.budget or (110.0 if a.quick else 1320.0) + extra)
    cgal_ok, cgal_info = ensure_deps(log)
    log(f"cgal: {cgal_info}")
    info_lines = machine_info(cgal_info if cgal_ok else "unavailable")
    plan = Plan(clock, log)
    build_plan(plan, a, cgal_ok)
    log(f"{len(plan.cases)} cases, budget {clock.total:.0f} s")
    results = plan.run()
    write_report(a.out, a, results, info_lines, clock, load0, cgal_ok, cgal_info)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({f"{k[0]}:{k[1]}": v for k, v in results.items()}, fh, default=_json_default, indent=1)
    log(f"wrote {a.out} in {clock.elapsed():.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
