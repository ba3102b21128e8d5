"""The tension foil's cuts (``foil.holes``): the tube that joins two loops when the foil opens a
hole, and the seam that closes one loop when a flap retracts, on meshes where the answer is
known: the result must be a closed, consistently oriented 2-manifold of the right genus,
checked by the geometry package and Euler's formula, not by the code under test."""

from __future__ import annotations

import numpy as np

from ffmg_addon.foil.holes import boundary_loops, seam, strip
from ffmg_addon.geometry import is_closed_manifold, is_consistently_oriented


def _genus(f):
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    return (2 - (len(np.unique(f)) - len(edges) + len(f))) // 2


def _cut(x, f, removed):
    """Drop the removed faces and the vertices inside them; the loops in the new numbering."""
    loops, removed = boundary_loops(f, removed)
    inner = np.setdiff1d(np.unique(f[removed]), np.concatenate(loops))
    keep = np.ones(len(x), dtype=bool)
    keep[inner] = False
    new = np.cumsum(keep) - 1
    return x[keep], new[f[~removed]], [new[loop] for loop in loops]


def test_two_caps_joined_by_a_tube_make_a_torus(sphere_mesh):
    """A sphere with a cap cut off at each pole, the two rims joined through the middle by a
    tube (the hole the foil opens between two sheets): genus 1, closed and oriented."""
    x, f = sphere_mesh(500, seed=1)
    x = x * np.array([1.0, 1.0, 0.2])  # a flat pillow: its top and bottom sheets close together
    centre = x[f].mean(axis=1)
    removed = (np.hypot(centre[:, 0], centre[:, 1]) < 0.35) & (np.abs(centre[:, 2]) > 0.1)
    y, g, loops = _cut(x, f, removed)
    assert len(loops) == 2
    tube = strip(loops[0], loops[1], y)
    faces = np.concatenate([g, tube])
    assert len(tube) == len(loops[0]) + len(loops[1])
    assert is_closed_manifold(faces) and is_consistently_oriented(faces)
    assert _genus(faces) == 1


def test_a_seam_closes_one_loop_without_changing_the_genus(sphere_mesh):
    """A sphere with one cap cut off, closed again by a seam zipping its rim's two halves
    (a flap retracting to its root): a closed oriented sphere again, the rim's m vertices
    joined by m − 2 triangles."""
    x, f = sphere_mesh(400, seed=2)
    centre = x[f].mean(axis=1)
    removed = centre[:, 2] > 0.6
    y, g, loops = _cut(x, f, removed)
    assert len(loops) == 1
    closing = seam(loops[0], y)
    faces = np.concatenate([g, closing])
    assert len(closing) == len(loops[0]) - 2
    assert is_closed_manifold(faces) and is_consistently_oriented(faces)
    assert _genus(faces) == 0


def test_a_boundary_that_touches_itself_gives_back_the_faces_at_the_pinch(sphere_mesh):
    """Two patches that touch at one vertex v: their joint boundary passes v twice, so the faces
    at v are given back, and what is left is bounded by two simple loops."""
    x, f = sphere_mesh(400, seed=3)
    v = int(np.argmax(x[:, 2]))
    around = (f == v).any(axis=1)
    star = np.flatnonzero(around)
    removed = np.zeros(len(f), dtype=bool)
    for face in star[[0, len(star) // 2]]:
        # the face at v and its neighbours across its two other edges: a patch touching v
        shares_edge = (np.isin(f, f[face]).sum(axis=1) == 2) & ~around
        removed[face] = True
        removed |= shares_edge
    loops, left = boundary_loops(f, removed)
    assert loops is not None and len(loops) == 2
    for loop in loops:
        assert len(np.unique(loop)) == len(loop) and v not in loop
    assert left.any() and not (left & around).any()
