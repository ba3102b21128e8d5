"""Lone points pinch off (``foil.pinch``): a needle of foil beyond a thin neck is cut off, and
replaced by a small octahedron around the points it held (or by nothing if it held none). Checked
against truth computed here: winding numbers for enclosure, exact triangle tests for crossings,
Euler's formula per connected component for the genus, and the geometry of a regular
octahedron."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ffmg_addon.foil import pinch, tension
from ffmg_addon.geometry import (
    corner_angles,
    crossing_face_pairs,
    enclosed,
    is_closed_manifold,
    is_consistently_oriented,
)


def _components(f, n):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _k, label = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    used = np.unique(f)
    return label, len(np.unique(label[used]))


def _genus(f, n):
    """Genus summed over the connected components: (2C − (V − E + F)) / 2."""
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    _label, c = _components(f, n)
    return (2 * c - (len(np.unique(f)) - len(edges) + len(f))) // 2


def _promises(points, v, f):
    assert is_closed_manifold(f) and is_consistently_oriented(f), "not a closed oriented 2-manifold"
    assert len(crossing_face_pairs(v, f)) == 0, "the foil meets itself"
    inside = enclosed(v, f, points, on_surface_tol=1e-12)
    assert inside.all(), f"{(~inside).sum()} points outside"


def _sphere_with_needle(sphere_mesh, length=1.0, width=0.01, rings=6):
    """A unit sphere with a thin triangular tube (a needle) standing on its top face: the top
    face's corners are pulled together to a triangle of side ``width``, the tube runs ``length``
    out along +z in ``rings`` rings of three, and ends in a tip vertex."""
    x, f = sphere_mesh(300, seed=4)
    top = int(np.argmax(x[f].mean(axis=1)[:, 2]))
    a, b, c = f[top]
    base = x[[a, b, c]].mean(axis=0)
    base = base / np.linalg.norm(base)
    t = np.array([0.0, 0.0, 1.0]) if abs(base[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(base, t)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(base, e1)
    ring_dirs = [np.cos(k * 2 * np.pi / 3) * e1 + np.sin(k * 2 * np.pi / 3) * e2 for k in range(3)]
    r = width / np.sqrt(3.0)
    # the top face's corners keep their order (a, b, c) counter-clockwise about the normal
    n = np.cross(x[b] - x[a], x[c] - x[a])
    if np.dot(np.cross(ring_dirs[1] - ring_dirs[0], ring_dirs[2] - ring_dirs[0]), n) < 0:
        ring_dirs = ring_dirs[::-1]
    x = x.copy()
    for v, d in zip((a, b, c), ring_dirs, strict=True):
        x[v] = base + r * d
    verts = [x]
    faces = [np.delete(f, top, axis=0)]
    prev = [a, b, c]
    nxt = len(x)
    for k in range(1, rings + 1):
        ring = [nxt, nxt + 1, nxt + 2]
        nxt += 3
        verts.append(np.array([base * (1 + length * k / (rings + 1)) + r * d for d in ring_dirs]))
        for i in range(3):
            p0, p1, q0, q1 = prev[i], prev[(i + 1) % 3], ring[i], ring[(i + 1) % 3]
            faces.append(np.array([[p0, p1, q1], [p0, q1, q0]]))
        prev = ring
    tip = nxt
    verts.append((base * (1 + length))[None])
    faces.append(np.array([[prev[i], prev[(i + 1) % 3], tip] for i in range(3)]))
    return np.concatenate(verts), np.concatenate(faces), base * (1 + length)


def _guarded(points, v, f):
    params = tension.TensionParams()
    state, work, _q = tension.start(points, params, initial=(v, f))
    target = params.edge_length * tension.DIAGONAL
    return state, work, target


@pytest.mark.parametrize("with_point", [True, False])
def test_a_needle_pinches_off_into_an_octahedron_around_its_point(sphere_mesh, with_point):
    """The needle holds one point near its tip (an outlier): it is replaced by a regular
    octahedron around that point, a component of its own, and the neck is closed. Without the
    point, the needle is simply cut off. Either way every promise holds after the cut."""
    v, f, tip = _sphere_with_needle(sphere_mesh)
    assert is_closed_manifold(f) and is_consistently_oriented(f) and _genus(f, len(v)) == 0
    rng = np.random.default_rng(0)
    body = rng.normal(size=(400, 3))
    body *= (0.8 * rng.random((400, 1)) ** (1 / 3)) / np.linalg.norm(body, axis=1, keepdims=True)
    outlier = tip * 0.995
    points = np.concatenate([body, outlier[None]]) if with_point else body
    _promises(points, v, f)
    state, work, target = _guarded(points, v, f)
    change = pinch.pinch_off(state.vertices, work.topo, target, work.tree, work.skin, work)
    assert change is not None, "the needle was not cut"
    y = state.to_cloud(change.vertices)
    g = change.faces
    _promises(points, y, g)
    assert _genus(g, len(y)) == 0
    label, count = _components(g, len(y))
    assert count == (2 if with_point else 1)
    # the needle is gone: no vertex left beyond the sphere but the octahedron's
    far = np.linalg.norm(y, axis=1) > 1.05
    if with_point:
        octahedron = label == label[np.argmax(np.linalg.norm(y, axis=1))]
        assert octahedron.sum() == 6 and far[octahedron].all() and not far[~octahedron].any()
        corners = y[octahedron]
        centre = corners.mean(axis=0)
        radius = np.linalg.norm(corners - centre, axis=1)
        assert np.allclose(radius, radius[0], rtol=1e-9)
        assert np.linalg.norm(outlier - centre) < radius[0] / np.sqrt(3.0)
        ours = np.isin(g, np.flatnonzero(octahedron)).all(axis=1)
        assert ours.sum() == 8
        assert np.allclose(np.degrees(corner_angles(y, g[ours])), 60.0)
        assert pinch.frozen(_topology(g, len(y)))[octahedron].all()
    else:
        assert not far.any()
    assert len(y) < len(v)


def _topology(f, n):
    from ffmg_addon.geometry.topology import Topology

    return Topology(f, n)


def test_a_needle_holding_more_than_an_octahedron_fits_is_kept(sphere_mesh):
    """Points along the needle's whole length do not fit in an octahedron at its tip: the needle
    is the foil's real shape there, and it stays."""
    v, f, tip = _sphere_with_needle(sphere_mesh)
    rng = np.random.default_rng(1)
    body = rng.normal(size=(400, 3))
    body *= (0.8 * rng.random((400, 1)) ** (1 / 3)) / np.linalg.norm(body, axis=1, keepdims=True)
    along = np.linspace(1.05, 1.9, 8)[:, None] * (tip / np.linalg.norm(tip))[None]
    points = np.concatenate([body, along])
    _promises(points, v, f)
    state, work, target = _guarded(points, v, f)
    assert pinch.pinch_off(state.vertices, work.topo, target, work.tree, work.skin, work) is None


def test_outliers_end_in_octahedra_and_the_foil_stays_well_shaped():
    """A filled ball of 1500 points and three outliers well away from it: the foil around the
    ball keeps its promises at every iteration, each outlier ends inside a small piece of its
    own (the octahedron the needle pinched into, held still), and the foil's triangles stay
    well shaped (a needle's are slivers)."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(1500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ball = d * rng.random((1500, 1)) ** (1 / 3)
    outliers = np.array([[1.6, 0.0, 0.0], [0.0, -1.7, 0.3], [-0.5, 0.4, 1.65]])
    points = np.concatenate([ball, outliers])
    frozen_at = {}

    def check(k, v, f, stats):
        if k % 10 == 0:
            _promises(points, v, f)
            assert _genus(f, len(v)) == 0
        label, count = _components(f, len(v))
        if count == 4:
            frozen_at.setdefault("first", (k, v[label != label[f[0, 0]]].copy()))
            frozen_at["last"] = (k, v[label != label[f[0, 0]]].copy())

    res = tension.wrap(points, tension.TensionParams(edge_length=1 / 40, max_iterations=90), on_iteration=check)
    v, f = res.vertices, res.faces
    _promises(points, v, f)
    label, count = _components(f, len(v))
    assert count == 4, "every outlier pinched off into a piece of its own"
    diag = np.linalg.norm(points.max(axis=0) - points.min(axis=0))
    for q in outliers:
        near = np.argmin(np.linalg.norm(v - q, axis=1))
        piece = label == label[near]
        assert piece.sum() == 6
        assert enclosed(v, f[np.isin(f, np.flatnonzero(piece)).all(axis=1)], q[None])[0]
        assert np.ptp(v[piece], axis=0).max() < 0.05 * diag
    (k0, v0), (k1, v1) = frozen_at["first"], frozen_at["last"]
    assert k1 > k0 and np.array_equal(v0, v1), "the octahedra were not held still"
    angles = np.degrees(corner_angles(v, f).min(axis=1))
    assert np.quantile(angles, 0.01) > 10.0
