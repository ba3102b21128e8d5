"""The README's pictures of the tension foil (development environment: matplotlib, CGAL).

    .venv/bin/python scripts/tension_figures.py [--out docs/images] [--iterations 200]

Wraps three bench clouds (4000 points, seed 0) with the tension foil at its defaults and draws:

* ``tension_cup_section.png``: the cup cut through its axis, the foil beside CGAL's alpha wrap
  (alpha = diagonal/20, the bench's);
* ``tension_torus.png``: the torus from above and from the side (the hole the foil opened);
* ``tension_blob.png``: the lumpy ball with outliers, each outlier in the small octahedron its
  needle pinched off into.

Each run takes one to three minutes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import clouds  # noqa: E402

from ffmg_addon.foil import tension  # noqa: E402
from ffmg_addon.geometry.topology import Topology  # noqa: E402

LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _wrap(name: str, iterations: int):
    points = clouds.make(name, 4000, 0)
    result = tension.wrap(points, tension.TensionParams(max_iterations=iterations))
    return points, result.vertices, result.faces


def _section(v, f, axis: int, at: float) -> np.ndarray:
    """S×2×3 segments where the plane x[axis] = at cuts the faces."""
    d = v[:, axis] - at
    side = d[f] > 0
    cut = side.any(axis=1) & ~side.all(axis=1)
    tri, dt = v[f[cut]], d[f[cut]]
    segments = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        crosses = (dt[:, a] > 0) != (dt[:, b] > 0)
        u = dt[:, a] / np.where(crosses, dt[:, a] - dt[:, b], 1.0)
        segments.append(np.where(crosses[:, None], tri[:, a] + u[:, None] * (tri[:, b] - tri[:, a]), np.nan))
    s = np.stack(segments, axis=1)  # each cut face crosses the plane along exactly two edges
    ends = [row[~np.isnan(row[:, 0])][:2] for row in s]
    return np.array([e for e in ends if len(e) == 2])


def _shaded(ax, v, f, colour=(0.25, 0.45, 0.85)):
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    shade = 0.35 + 0.65 * np.clip(n @ LIGHT, 0, 1)
    col = np.column_stack([colour[0] * shade, colour[1] * shade, colour[2] * shade, np.ones_like(shade)])
    ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors=(0, 0, 0, 0.15), linewidths=0.1))


def _limits(ax, v):
    lo, hi = v.min(axis=0), v.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()


def cup_section(out: Path, iterations: int):
    import run as bench_run

    points, v, f = _wrap("cup", iterations)
    av, af, _info = bench_run._cgal_wrap(points, 20.0)
    fig, axs = plt.subplots(1, 2, figsize=(11, 5.6), sharey=True)
    near = np.abs(points[:, 1]) < 0.02
    for ax, (title, (mv, mf), colour) in zip(
        axs,
        [
            (f"Tension foil, {iterations} iterations", (v, f), "tab:blue"),
            ("CGAL alpha wrap (α = diagonal/20)", (av, af), "tab:red"),
        ],
        strict=True,
    ):
        ax.scatter(points[near, 0], points[near, 2], s=2, c="0.3", label="cloud points within 0.02 of the cut")
        seg = _section(mv, mf, 1, 0.0)
        ax.add_collection(LineCollection(seg[:, :, [0, 2]], colors=colour, linewidths=1.4))
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.autoscale()
        ax.set_xlabel("x (cloud units)")
    axs[0].set_ylabel("z (cloud units)")
    axs[0].legend(loc="upper center", fontsize=8)
    fig.suptitle("A cup (4000 points) cut through its axis (y = 0): the foil lines the cavity")
    fig.tight_layout()
    fig.savefig(out / "tension_cup_section.png", dpi=100)
    plt.close(fig)


def torus(out: Path, iterations: int):
    _points, v, f = _wrap("torus", iterations)
    genus = Topology(f, len(v)).genus()
    fig = plt.figure(figsize=(12, 5.4))
    for i, (elev, azim, title) in enumerate([(90, -90, "from above"), (35, -60, "from the side")]):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        _shaded(ax, v, f)
        _limits(ax, v)
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(title)
    fig.suptitle(
        f"The tension foil on a torus of 4000 points, {iterations} iterations: the hole opened "
        f"(genus {genus}), {len(f)} faces",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(out / "tension_torus.png", dpi=80)
    plt.close(fig)


def blob(out: Path, iterations: int):
    points, v, f = _wrap("blob", iterations)
    topo = Topology(f, len(v))
    from scipy.sparse.csgraph import connected_components

    _n, label = connected_components(topo.adjacency(), directed=False)
    main = np.argmax(np.bincount(label))
    body = ~np.isin(f, np.flatnonzero(label != main)).any(axis=1)
    fig = plt.figure(figsize=(12, 5.6))
    for i, (elev, azim) in enumerate([(20, -60), (20, 120)]):
        ax = fig.add_subplot(1, 2, i + 1, projection="3d")
        _shaded(ax, v, f[body])
        _shaded(ax, v, f[~body], colour=(0.95, 0.55, 0.15))
        _limits(ax, v)
        ax.view_init(elev=elev, azim=azim)
    n_pieces = int(len(np.unique(label)) - 1)
    fig.suptitle(
        f"The tension foil on a lumpy ball with outliers (4000 points, {iterations} iterations): "
        f"{n_pieces} outliers each in an octahedron of its own (orange)",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(out / "tension_blob.png", dpi=80)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "images"))
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--only", default="cup,torus,blob", help="comma-separated subset of cup,torus,blob")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    figures = {"cup": cup_section, "torus": torus, "blob": blob}
    for name in a.only.split(","):
        figures[name](out, a.iterations)
        print("wrote", name, flush=True)


if __name__ == "__main__":
    main()
