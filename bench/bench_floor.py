"""Where an FFMG iteration's time goes, and how fast the paper's bare iteration can be in numpy.

    .venv/bin/python bench/bench_floor.py [--levels 3,4] [--warmup 60] [--iterations 20] [--markdown PATH]

Issue 4 asks for 5 M vertex-iterations per second at 10k-40k foil vertices. For each subdivision
level, the star cloud (10,000 points, seed 1, the scaling section's cloud) is wrapped at the
paper's defaults for ``--warmup`` iterations, so the foil is mid-run (refined, partly snapped and
fixed). From that state, each of these runs ``--iterations`` times, best of ``--repeat``:

- **guarded iteration**: ``step``, the core's whole iteration, split by phase (wall time of the
  core's phase functions, patched with timers);
- **Step 3 (core)**: the paper's explicit Euler step through the core's own force functions
  (elastic + GLOBAL_COM pressure + per-vertex damping, the m_tol cap): no guard, no snapping,
  no smoothing, no history;
- **Step 3 (floor)**: the same step written as lean as numpy allows (component-major 3×V arrays,
  np.take for gathers, bincount for scatters, nothing computed twice), float64 and float32.

The floor is what the paper's iteration costs in numpy on this machine before any of the promises
(enclosure, manifold, no self-intersection) is checked.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import clouds  # noqa: E402

from ffmg_addon.foil import FoilParams, FoilState, forces, run, star_guard, start, step  # noqa: E402

# The core's phase functions, timed by wrapping their globals in star_guard (its iterate calls them so).
PHASES = (
    ("propose", "forces and the implicit solve (Step 3), smoothing (Step 4)"),
    ("move", "star guard: checks and halvings of the move"),
    ("snap", "snapping (Step 4), checked by the guard"),
    ("refine", "contact refinement and the guard's rebuild"),
    ("finish", "convergence test and the history entry"),
)


def _mid_run_state(level: int, warmup: int):
    points = clouds.star(10_000, 1)
    params = FoilParams(subdivision_level=level)
    state = start(points, params)
    step(state, points, params, n=warmup)
    return points, params, state


def guarded(state, points, params, n: int) -> tuple[float, dict, float]:
    """Seconds per iteration of ``step``, each phase's own seconds (without the phases it calls), and
    the mean foil vertices."""
    spent = {name: 0.0 for name, _ in PHASES}
    originals = {name: getattr(star_guard, name) for name, _ in PHASES}
    nested = [0.0]  # time spent in phases called from the running phase (the guard checks snaps)

    def timed(name, fn):
        def run(*args, **kwargs):
            outer, nested[0] = nested[0], 0.0
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t
                spent[name] += elapsed - nested[0]
                nested[0] = outer + elapsed

        return run

    sizes = []
    for name, fn in originals.items():
        setattr(star_guard, name, timed(name, fn))
    try:
        t = time.perf_counter()
        step(state, points, params, n=n, on_iteration=lambda k, v, s: sizes.append(s["n_vertices"]))
        total = time.perf_counter() - t
    finally:
        for name, fn in originals.items():
            setattr(star_guard, name, fn)
    k = max(len(sizes), 1)
    return total / k, {name: s / k for name, s in spent.items()}, float(np.mean(sizes)) if sizes else 0.0


def core_step3(state, params, n: int) -> float:
    """Seconds per explicit Step 3 through ffmg_addon.foil.forces, on a copy of the positions."""
    work = run.work_of(state)
    x = state.vertices.copy()
    f = state.faces
    free = ~state.fixed
    p = (params.pr_in - params.pr_out) * params.pressure_scaling_factor

    def once(x):
        cross, farea, _ = forces.face_geometry(x, f)
        varea = forces.vertex_areas(farea, work.T)
        f_el, _ = forces.elastic_forces(
            x, work.edges, state.rest, work.S, params.stiffness, params.max_strain, params.strain_factor, True
        )
        f_pr = forces.pressure_forces(x, f, work.T, p, "GLOBAL_COM", work.com, None, cross, varea)
        c = np.maximum(varea, 0.05 * varea.mean())
        d = params.dt * (f_el + f_pr) / c[:, None]
        s = np.sqrt(np.einsum("ij,ij->i", d, d))
        d *= np.minimum(1.0, params.m_tol / np.maximum(s, 1e-300))[:, None]
        d[~free] = 0.0
        return x + d

    return _per_iteration(once, x, n)


def floor_step3(state, params, n: int, dtype) -> float:
    """Seconds per Step 3 written lean on the foil ``state`` (see ``lean_step3``)."""
    work = run.work_of(state)
    return lean_step3(state.vertices, work.edges, state.faces, state.rest, state.fixed, work.com, params, n, dtype)


def lean_step3(vertices, edges, faces, rest, fixed, com, params, n: int, dtype) -> float:
    """Seconds per Step 3 written lean: 3×V arrays, np.take for every gather (3-4× faster than
    fancy indexing here), bincount for every scatter (faster than a sparse product), nothing twice.
    Any closed mesh will do (its cost depends on its sizes only): ``rest`` per edge, ``fixed``
    per vertex, ``com`` the pressure's centre."""
    e0, e1 = (np.ascontiguousarray(edges[:, i]) for i in range(2))
    f0, f1, f2 = (np.ascontiguousarray(faces[:, i]) for i in range(3))
    corners = np.concatenate([f0, f1, f2])
    nv = len(vertices)
    k_over_rest = (params.stiffness / rest).astype(dtype)
    rest = rest.astype(dtype)
    free = (~fixed).astype(dtype)
    com = np.asarray(com).astype(dtype)[:, None]
    p = dtype((params.pr_in - params.pr_out) * params.pressure_scaling_factor)
    dt, m_tol = dtype(params.dt), dtype(params.m_tol)
    x = np.ascontiguousarray(vertices.T, dtype=dtype)

    def scatter(index, values):
        return np.bincount(index, values, nv)

    def once(x):
        d = np.take(x, e1, axis=1) - np.take(x, e0, axis=1)
        length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        tension = np.maximum(length - rest, 0) * k_over_rest / length  # tension-only, below stiffening
        pull = d * tension
        f_el = np.stack([scatter(e0, pull[k]) - scatter(e1, pull[k]) for k in range(3)])
        a = np.take(x, f0, axis=1)
        u, v = np.take(x, f1, axis=1) - a, np.take(x, f2, axis=1) - a
        c0, c1, c2 = u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]
        third = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) / 6.0  # A_f / 3 to each corner
        varea = scatter(corners, np.tile(third, 3))
        r = x - com
        f_pr = r * (p * varea / np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]))
        move = (f_el + f_pr) * (dt / varea)
        s = np.sqrt(move[0] * move[0] + move[1] * move[1] + move[2] * move[2])
        return x + move * (free * np.minimum(1, m_tol / np.maximum(s, 1e-30)))

    return _per_iteration(once, x, n)


def _per_iteration(once, x, n: int) -> float:
    for _ in range(3):
        x = once(x)
    t = time.perf_counter()
    for _ in range(n):
        x = once(x)
    return (time.perf_counter() - t) / n


def measure(level: int, warmup: int, n: int, repeat: int) -> dict:
    points, params, state = _mid_run_state(level, warmup)
    saved = state.to_dict()
    best_guarded = None
    for _ in range(repeat):
        fresh = FoilState.from_dict(saved)
        step(fresh, points, params, n=0)  # build the work outside the timing
        run = guarded(fresh, points, params, n)
        if best_guarded is None or run[0] < best_guarded[0]:
            best_guarded = run
    step(state, points, params, n=0)  # the work (topology, sparse matrices) for the bare steps
    nv = len(state.vertices)
    return {
        "level": level,
        "vertices": nv,
        "edges": len(state.rest),
        "guarded": best_guarded,
        "core": min(core_step3(state, params, n) for _ in range(repeat)),
        "floor64": min(floor_step3(state, params, n, np.float64) for _ in range(repeat)),
        "floor32": min(floor_step3(state, params, n, np.float32) for _ in range(repeat)),
    }


def _rate(vertices: float, seconds: float) -> str:
    return f"{vertices / seconds / 1e6:.2f}" if seconds > 0 else "–"


def table(rows: list[dict], warmup: int, n: int, repeat: int) -> str:
    load = os.getloadavg()
    out = [
        f"Star cloud, 10,000 points, the paper's defaults; each foil after {warmup} iterations, then {n} "
        f"iterations timed, best of {repeat}; load average {load[0]:.1f} on {os.cpu_count()} CPUs.",
        "",
        "| level | vertices | measurement | ms / iteration | share | Mvert·it/s |",
        "|---|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        per_it, phases, mean_v = r["guarded"]
        nv = r["vertices"]
        lines = [("guarded iteration (`step`)", per_it, "100%", _rate(mean_v, per_it))]
        lines += [(f"· `{name}`: {what}", phases[name], f"{phases[name] / per_it:.0%}", "") for name, what in PHASES]
        rest = per_it - sum(phases.values())
        lines.append(("· the rest (reversal damping, step limits, bookkeeping)", rest, f"{rest / per_it:.0%}", ""))
        for key, label in (
            ("core", "Step 3 alone, the core's force functions"),
            ("floor64", "Step 3 alone, lean numpy, float64 (the floor)"),
            ("floor32", "Step 3 alone, lean numpy, float32"),
        ):
            lines.append((label, r[key], "–", _rate(nv, r[key])))
        for i, (label, sec, share, rate) in enumerate(lines):
            lead = f"| {r['level']} | {nv:,} " if i == 0 else "| | "
            out.append(f"{lead}| {label} | {sec * 1e3:.2f} | {share} | {rate} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="3,4")
    ap.add_argument("--warmup", type=int, default=60)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--markdown", default="", help="also write the table as Markdown to this file")
    a = ap.parse_args(argv)
    rows = [measure(int(lv), a.warmup, a.iterations, a.repeat) for lv in a.levels.split(",")]
    text = table(rows, a.warmup, a.iterations, a.repeat)
    print(text)
    if a.markdown:
        with open(a.markdown, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
