"""The demo's figures, matching the paper's (matplotlib, development environment only).

Every function takes plain arrays and writes one PNG.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DPI = 110


def normalise(points, reference):
    """Map each axis of ``points`` by the [-1, 1] normalisation of ``reference`` (paper, Step 1)."""
    lo, hi = reference.min(axis=0), reference.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return 2 * (points - lo) / span - 1


def _axes3d(fig, pos, title):
    ax = fig.add_subplot(pos, projection="3d")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_box_aspect((1, 1, 1))
    return ax


def cloud(path, points, density):
    p = normalise(points, points)
    fig = plt.figure(figsize=(6, 5))
    ax = _axes3d(fig, 111, f"Focal body point cloud ({len(points)} cells), normalised")
    sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=density, s=4, cmap="inferno")
    fig.colorbar(sc, ax=ax, shrink=0.6, label="rays through the cell")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _mesh(ax, vertices, faces, color, alpha=0.25):
    ax.plot_trisurf(
        vertices[:, 0],
        vertices[:, 1],
        vertices[:, 2],
        triangles=faces,
        color=color,
        alpha=alpha,
        edgecolor=(0.1, 0.1, 0.1, 0.35),
        linewidth=0.2,
    )


def hull_and_refined(path, points, hull_faces, refined_vertices, refined_faces):
    p = normalise(points, points)
    r = normalise(refined_vertices, points)
    fig = plt.figure(figsize=(10, 5))
    ax = _axes3d(fig, 121, f"Convex hull ({len(hull_faces)} faces)")
    _mesh(ax, p, hull_faces, "tab:blue")
    ax.scatter(*p[np.unique(hull_faces)].T, s=6, c="k")
    ax = _axes3d(fig, 122, f"Refined mesh, iteration 0 ({len(refined_faces)} faces)")
    _mesh(ax, r, refined_faces, "tab:orange")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def iterations(path, points, frames, faces):
    """``frames``: {iteration: vertices}."""
    p = normalise(points, points)
    fig = plt.figure(figsize=(10, 9))
    for i, (k, verts) in enumerate(sorted(frames.items())):
        ax = _axes3d(fig, 221 + i, f"Iteration {k}")
        _mesh(ax, normalise(verts, points), faces, "tab:green", alpha=0.3)
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1, c="k", alpha=0.4)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def test_point_forces(path, iteration, forces, vertex):
    """``forces``: {"pressure": K×3, "elastic": K×3, "total": K×3, "displacement": K×3}."""
    names = [n for n in ("pressure", "elastic", "total", "displacement") if n in forces]
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.4 * len(names)), sharex=True)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        for j, axis in enumerate("xyz"):
            ax.plot(iteration, forces[name][:, j], label=f"{name} {axis}")
        ax.set_ylabel(name)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("iteration")
    fig.suptitle(f"Test point (foil vertex {vertex}): force components", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def nn_and_volume(path, iteration, mean_nn, volume):
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(iteration, mean_nn)
    a.set_xlabel("iteration")
    a.set_ylabel("average nearest-neighbour distance")
    a.grid(alpha=0.3)
    b.plot(iteration, volume, color="tab:red")
    b.set_xlabel("iteration")
    b.set_ylabel("inner volume")
    b.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
