"""The demo's figures, matching the paper's (matplotlib, development environment only).

Every function takes plain arrays and writes one PNG. Lengths are in the scene's (world) units;
the demo's mirror has R = 2 and its axis along +Z, so a cut through the axis (the plane
y = the cloud's centre) shows how far the foil has come onto the focal body.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

DPI = 110
UNITS = "world units"
FOIL = "tab:blue"
CLOUD = "tab:orange"


def _axes3d(fig, pos, title):
    ax = fig.add_subplot(pos, projection="3d")
    ax.set_title(title, fontsize=9)
    for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z")):
        axis.set_major_locator(MaxNLocator(3))
        axis.set_label_text(name, fontsize=8)
    ax.tick_params(labelsize=7)
    return ax


def _equal_3d(ax, points):
    lo, hi = points.min(axis=0), points.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def cloud(path, points, density):
    fig = plt.figure(figsize=(6, 5.4))
    ax = _axes3d(fig, 111, f"Focal body point cloud: {len(points)} cells ({UNITS})")
    sc = ax.scatter(points[:, 0], points[:, 1], points[:, 2], c=density, s=4, cmap="inferno")
    _equal_3d(ax, points)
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


def hull_and_refined(path, points, hull_faces, refined_vertices, refined_faces, refined_face_count):
    """The convex hull and the refined mesh of iteration 0 (``refined_face_count`` faces then;
    ``refined_faces`` may be the final topology, on which iteration 0 is keyed)."""
    fig = plt.figure(figsize=(10, 5))
    ax = _axes3d(fig, 121, f"Convex hull ({len(hull_faces)} faces)")
    _mesh(ax, points, hull_faces, FOIL)
    ax.scatter(*points[np.unique(hull_faces)].T, s=6, c="k")
    _equal_3d(ax, points)
    ax = _axes3d(fig, 122, f"Refined mesh, iteration 0 ({refined_face_count} faces)")
    _mesh(ax, refined_vertices, refined_faces, FOIL)
    _equal_3d(ax, points)
    fig.suptitle(f"Iteration 0 of the foil ({UNITS})", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plane_cut(vertices, faces, axis: int, value: float) -> np.ndarray:
    """Segments (S×2×3) where the triangle mesh crosses the plane x[axis] = value."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    d = v[:, axis] - value
    a, b = f, np.roll(f, -1, axis=1)  # the three edges of each face
    da, db = d[a], d[b]
    cross = (da < 0) != (db < 0)
    keep = cross.sum(axis=1) == 2
    a, b, da, db, cross = a[keep], b[keep], da[keep], db[keep], cross[keep]
    t = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
    p = v[a] + t[..., None] * (v[b] - v[a])  # F×3×3, meaningful where cross
    order = np.argsort(~cross, axis=1, kind="stable")[:, :2]
    return np.take_along_axis(p, order[..., None], axis=1)


def iterations(path, points, frames, faces, axis_names=("x", "z")):
    """Cuts through the mirror's axis (the plane y = the cloud's centre): the foil at each
    iteration of ``frames`` ({iteration: vertices}) over the refined hull (iteration 0, dashed)
    and the cloud's cells in that slice. ``faces``: one F×3 array for every frame (a shape-keyed
    foil), or {iteration: F×3} (a tension foil, remeshed every iteration)."""
    faces_of = faces.get if isinstance(faces, dict) else (lambda k: faces)
    y0 = float(np.median(points[:, 1]))
    ys = np.unique(np.round(points[:, 1], 9))
    step = float(np.median(np.diff(ys))) if len(ys) > 1 else 1.0
    slab = points[np.abs(points[:, 1] - y0) <= 0.51 * step]
    keys = sorted(frames)
    shown = keys[1:] if len(keys) > 4 else keys
    fig, axes = plt.subplots(1, len(shown), figsize=(2.6 * len(shown) + 1.2, 6), sharex=True, sharey=True)
    axes = np.atleast_2d(axes)
    hull = plane_cut(frames[keys[0]], faces_of(keys[0]), 1, y0)[:, :, [0, 2]]
    for ax, k in zip(axes.ravel(), shown):
        ax.add_collection(LineCollection(hull, colors="0.55", linewidths=0.8, linestyles="dashed"))
        cut = plane_cut(frames[k], faces_of(k), 1, y0)[:, :, [0, 2]]
        ax.add_collection(LineCollection(cut, colors=FOIL, linewidths=1.4))
        ax.scatter(slab[:, 0], slab[:, 2], s=6, c=CLOUD, zorder=3)
        ax.set_title(f"Iteration {k}", fontsize=10)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(5))
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.25)
    for ax in axes[-1]:
        ax.set_xlabel(f"{axis_names[0]} ({UNITS})")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{axis_names[1]}, along the mirror's axis ({UNITS})")
    fig.suptitle(
        f"The foil (blue) cut through the mirror's axis (y = {y0:.2g}); dashed: the refined hull,\n"
        "iteration 0; orange: the focal body's cells in the cut",
        fontsize=10,
    )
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
        ax.set_ylabel(name if name != "displacement" else "displacement\\n(normalised)", fontsize=9)
        ax.yaxis.set_major_locator(MaxNLocator(4))
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("iteration")
    fig.suptitle(
        f"Test point (foil vertex {vertex}): force components, in the cloud normalised to [−1, 1]", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def nn_and_volume(path, iteration, mean_nn, volume):
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(iteration, mean_nn)
    a.set_xlabel("iteration")
    a.set_ylabel(f"mean nearest-neighbour distance ({UNITS})")
    a.grid(alpha=0.3)
    b.plot(iteration, volume, color="tab:red")
    b.set_xlabel("iteration")
    b.set_ylabel(f"inner volume ({UNITS}³)")
    b.grid(alpha=0.3)
    for ax in (a, b):
        ax.yaxis.set_major_locator(MaxNLocator(5))
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
