"""The tension foil's guarded iteration against the paper's bare Step 3 written lean, same mesh.

    .venv/bin/python bench/bench_tension_speed.py [--cloud blob] [--edges 100,200] [--warmup 40]
        [--iterations 5] [--markdown PATH]

Issue 14's speed goal: the whole guarded iteration costs at most 5× the paper's bare Step 3
written as lean as numpy allows (``bench_floor.lean_step3``), measured in the same run, at 10k–40k
foil vertices. For each target edge length (1/N of the cloud's diagonal, N from ``--edges``), the
cloud (10,000 points, seed 1) is wrapped by the tension foil at its defaults for ``--warmup``
iterations, so the film is mid-run (near the points, remeshed, guarded at every step); then
``--iterations`` more are timed (forces, implicit solve, guarded move, remeshing, holes,
pinching), and the lean bare step is timed on the very mesh the film has then (its cost depends
on the mesh's sizes only).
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
from bench_floor import lean_step3  # noqa: E402

from ffmg_addon.foil import FoilParams, tension  # noqa: E402


def measure(cloud: str, edges: int, warmup: int, n: int) -> dict:
    points = clouds.make(cloud, 10_000, 1)
    params = tension.TensionParams(edge_length=1.0 / edges, max_iterations=warmup + n)
    state, work, _q = tension.start(points, params)
    for _ in range(warmup):
        tension.iterate(state, work, params)
    sizes = []
    t = time.perf_counter()
    for _ in range(n):
        sizes.append(len(state.vertices))
        tension.iterate(state, work, params)
    guarded = (time.perf_counter() - t) / n
    x, topo = state.vertices, work.topo
    rest = np.linalg.norm(x[topo.edges[:, 1]] - x[topo.edges[:, 0]], axis=1)
    fixed = np.zeros(len(x), dtype=bool)
    bare = min(
        lean_step3(x, topo.edges, topo.faces, rest, fixed, x.mean(axis=0), FoilParams(), 20, np.float64)
        for _ in range(3)
    )
    return {"edges": edges, "vertices": float(np.mean(sizes)), "guarded": guarded, "bare": bare}


def table(cloud: str, rows: list[dict], warmup: int, n: int) -> str:
    load = os.getloadavg()
    out = [
        f"Cloud {cloud}, 10,000 points, seed 1; the tension foil at its defaults but the edge length, "
        f"{warmup} iterations of warm-up, then {n} timed; the bare step best of 3 × 20 on the mesh "
        f"the film has then; load average {load[0]:.1f} on {os.cpu_count()} CPUs.",
        "",
        "| edge length | foil vertices | guarded iteration, ms | lean bare Step 3, ms | ratio (goal ≤ 5) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        out.append(
            f"| 1/{r['edges']} of the diagonal | {r['vertices']:,.0f} | {r['guarded'] * 1e3:.0f} | "
            f"{r['bare'] * 1e3:.2f} | {r['guarded'] / r['bare']:.0f} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cloud", default="blob")
    ap.add_argument("--edges", default="100,200", help="edge lengths as 1/N of the diagonal, comma-separated N")
    ap.add_argument("--warmup", type=int, default=40)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--markdown", default="", help="also write the table as Markdown to this file")
    a = ap.parse_args(argv)
    rows = [measure(a.cloud, int(e), a.warmup, a.iterations) for e in a.edges.split(",")]
    text = table(a.cloud, rows, a.warmup, a.iterations)
    print(text)
    if a.markdown:
        with open(a.markdown, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
