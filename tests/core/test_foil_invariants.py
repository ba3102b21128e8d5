"""The foil's three guarantees at EVERY iteration, on a seeded family of hard clouds.

Checked inside on_iteration with the independent geometry module: every point enclosed
(winding number > 0.5 or on the surface), a closed consistently oriented 2-manifold, and no two
faces that share no vertex intersecting.
"""

import numpy as np
import pytest

from ffmg_addon.foil import FoilParams
from ffmg_addon.geometry import (
    enclosed,
    is_closed_manifold,
    is_consistently_oriented,
    self_intersections,
    volume,
)

# ----------------------------------------------------------------------------- clouds


def bowl(rng, n=500):  # hemispherical shell: a deep cavity
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 2] = -np.abs(u[:, 2])
    return u * rng.uniform(0.9, 1.0, (n, 1))


def cup(rng, n=600):  # cylinder wall with a bottom
    m = int(0.75 * n)
    t = rng.uniform(0, 2 * np.pi, m)
    wall = np.stack([np.cos(t), np.sin(t), rng.uniform(-1, 1, m)], 1) * [1, 1, 1.5]
    r = np.sqrt(rng.uniform(0, 1, n - m))
    t2 = rng.uniform(0, 2 * np.pi, n - m)
    bottom = np.stack([r * np.cos(t2), r * np.sin(t2), np.full(n - m, -1.5)], 1)
    return np.concatenate([wall, bottom]) + rng.normal(scale=0.02, size=(n, 3))


def dumbbell(rng, n=600):  # two balls and a thin neck
    a = rng.normal(size=(n // 3, 3)) * 0.35 + [-1.2, 0, 0]
    b = rng.normal(size=(n // 3, 3)) * 0.35 + [1.2, 0, 0]
    m = n - 2 * (n // 3)
    neck = np.stack([rng.uniform(-1.2, 1.2, m), rng.normal(0, 0.04, m), rng.normal(0, 0.04, m)], 1)
    return np.concatenate([a, b, neck])


def star(rng, n=700, arms=6, width=0.05):  # long thin arms (the DESIGN.md case)
    core = rng.normal(size=(n // 5, 3)) * 0.12
    dirs = np.concatenate([np.eye(3), -np.eye(3)])[:arms] if arms <= 6 else rng.normal(size=(arms, 3))
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    k = (n - len(core)) // arms
    parts = [core]
    for d in dirs:
        parts.append(rng.uniform(0, 1, (k, 1)) * d + rng.normal(scale=width, size=(k, 3)))
    return np.concatenate(parts)


def torus(rng, n=600, R=1.0, r=0.3):
    t, s = rng.uniform(0, 2 * np.pi, (2, n))
    return np.stack([(R + r * np.cos(s)) * np.cos(t), (R + r * np.cos(s)) * np.sin(t), r * np.sin(s)], 1)


def flat_disc(rng, n=300):  # exactly planar
    r = np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(t), r * np.sin(t), np.zeros(n)], 1) * 3.0 + 7.0


def tilted_plane(rng, n=300, thickness=0.0):  # planar but not axis aligned, or nearly so
    uv = rng.uniform(-1, 1, (n, 2))
    a, b = np.array([1.0, 1.0, 0.3]), np.array([-0.5, 1.0, 1.0])
    nrm = np.cross(a, b)
    nrm /= np.linalg.norm(nrm)
    return uv[:, :1] * a + uv[:, 1:] * b + rng.normal(scale=thickness + 1e-300, size=(n, 1)) * nrm


def nearly_flat(rng, n=300):  # thin slab along z: per-axis normalisation blows it up
    p = rng.uniform(-1, 1, (n, 3))
    p[:, 2] *= 1e-4
    return p


def grid_cube(rng, n=6):  # a voxel grid: many points on the hull's facets
    g = np.linspace(-1, 1, n)
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return p[rng.permutation(len(p))]


def grid_l_shape(rng, n=7):  # voxel L: a concave grid cloud
    p = grid_cube(rng, n)
    return p[~((p[:, 0] > 0.1) & (p[:, 2] > 0.1))]


def nearly_collinear(rng, n=40):  # a line with 1e-6 noise: wrapped as a thin prism
    t = rng.uniform(-1, 1, (n, 1))
    return t * [1.0, 0.5, 0.2] + rng.normal(scale=1e-6, size=(n, 3))


def duplicates(rng, n=200):
    p = rng.normal(size=(n, 3))
    return np.concatenate([p, p[: n // 2], p[: n // 4] + 1e-13])


def blob(rng, n=400):
    return rng.normal(size=(n, 3)) * rng.uniform(0.3, 2.0, 3)


def uniform_box(rng, n=400):
    return rng.uniform(-1, 1, (n, 3)) * rng.uniform(0.5, 3.0, 3)


def two_clusters(rng, n=400):
    a = rng.normal(size=(n // 2, 3)) * 0.3
    return np.concatenate([a - [1.5, 0, 0], a[::-1] * 0.7 + [1.5, 0.3, 0]])


def mushroom(rng, n=800, R=1.0, hmax=0.5):
    """Points near the reflected rays of a spherical mirror around their axis crossings: a
    dense axial stem (the caustic's cusp) and a flaring cap (spherical aberration)."""
    h = np.sqrt(rng.uniform(0, hmax**2, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    th = np.arcsin(h / R)
    zc = R / (2 * np.cos(th))  # axis crossing, measured from the centre of curvature
    mx, mz = h, -R * np.cos(th)
    t = rng.uniform(0.85, 1.15, n)
    px, pz = mx * (1 - t), mz + t * (-zc - mz)
    return np.stack([px * np.cos(phi), px * np.sin(phi), pz], 1)


FAMILY = [
    ("bowl", lambda r: bowl(r, 300), 3),
    ("cup", lambda r: cup(r, 400), 2),
    ("dumbbell", dumbbell, 3),
    ("star6", star, 2),
    ("star_thin", lambda r: star(r, 800, 6, 0.02), 1),
    ("star_random_arms", lambda r: star(r, 700, 9, 0.04), 2),
    ("torus", lambda r: torus(r, 300), 2),
    ("flat_disc", flat_disc, 2),
    ("tilted_plane", tilted_plane, 1),
    ("tilted_nearly_flat", lambda r: tilted_plane(r, 300, 1e-5), 1),
    ("nearly_flat", nearly_flat, 1),
    ("nearly_collinear", nearly_collinear, 2),
    ("grid_cube", grid_cube, 1),
    ("grid_l_shape", grid_l_shape, 1),
    ("duplicates", duplicates, 2),
    ("blob", blob, 3),
    ("uniform_box", uniform_box, 2),
    ("two_clusters", two_clusters, 2),
    ("mushroom", mushroom, 3),
]
CASES = [(name, gen, seed) for name, gen, k in FAMILY for seed in range(k)]


class Checker:
    """on_iteration callback asserting the three guarantees at every iteration."""

    def __init__(self, points):
        self.points = points
        self.calls = 0
        self.failures = []

    def __call__(self, k, v, stats):
        self.calls += 1
        faces = self.faces()
        if not (is_closed_manifold(faces) and is_consistently_oriented(faces)):
            self.failures.append((k, "not a closed oriented manifold"))
        out = ~enclosed(v, faces, self.points)
        if out.any():
            self.failures.append((k, f"{int(out.sum())} points outside"))
        si = self_intersections(v, faces)
        if len(si):
            self.failures.append((k, f"{len(si)} intersecting face pairs"))
        return True


def run_checked(points, params):
    chk = Checker(points)
    holder = {}

    def faces():
        return holder["state"].faces

    chk.faces = faces
    from ffmg_addon.foil import start, step
    from ffmg_addon.foil.simulate import initial_stats

    st = start(points, params)
    holder["state"] = st
    chk(0, st.to_cloud(), initial_stats(st, points, params))
    step(st, points, params, on_iteration=chk)
    return st, chk


@pytest.mark.parametrize("guard", ["STAR", "GENERAL"])
@pytest.mark.parametrize("name, gen, seed", CASES, ids=[f"{n}-{s}" for n, _, s in CASES])
def test_guarantees_every_iteration(name, gen, seed, guard):
    rng = np.random.default_rng(1000 + seed)
    pts = gen(rng)
    params = FoilParams(subdivision_level=1, deformation_max_iterations=40, guard=guard)
    st, chk = run_checked(pts, params)
    assert chk.calls == st.iteration + 1
    assert not chk.failures, chk.failures[:5]
    v = st.to_cloud()
    assert volume(v, st.faces) > 0


@pytest.mark.slow
@pytest.mark.parametrize("name, gen", [("grid_l_shape", grid_l_shape), ("grid_cube", grid_cube)])
def test_guarantees_paper_defaults(name, gen):
    """The paper's parameters (subdivision 3, 200 iterations) on voxel clouds (small hulls, many
    points on the hull's facets), every iteration checked."""
    pts = gen(np.random.default_rng(7))
    st, chk = run_checked(pts, FoilParams())
    assert not chk.failures, chk.failures[:5]
    v = st.to_cloud()
    assert volume(v, st.faces) > 0
