"""The linearly implicit step (ffmg_addon/foil/implicit.py), checked against independent truth:
dense linear algebra, the hand-checked stiffness matrix, and the elastic energy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from ffmg_addon.foil import forces, implicit, mesh

K_EDGE, MAX_STRAIN, STRAIN_FACTOR = 0.05, 0.3, 10.0


def _ball_mesh(n, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    x /= np.linalg.norm(x, axis=1)[:, None]
    faces = ConvexHull(x).simplices
    edges, _ = mesh.edge_topology(faces, n)
    return rng, x, edges


def _laplacian(edges, weights, n):
    L = np.zeros((n, n))
    i, j = edges[:, 0], edges[:, 1]
    np.add.at(L, (i, j), -weights)
    np.add.at(L, (j, i), -weights)
    np.add.at(L, (i, i), weights)
    np.add.at(L, (j, j), weights)
    return L


@pytest.mark.parametrize("tension_only", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_bound_majorises_the_tangent_stiffness(seed, tension_only):
    """W = L_κ ⊗ I₃ − K is positive semidefinite, for edges stretched, compressed and past the
    strain-stiffening threshold: the property the step's stability rests on."""
    rng, x, e = _ball_mesh(16, seed)
    length = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    rest = length / rng.uniform(0.4, 1.8, len(e))  # strains from −0.6 to +0.8
    S = forces.edge_incidence(e, len(x))
    _, kappa = forces.elastic_forces(x, e, rest, S, K_EDGE, MAX_STRAIN, STRAIN_FACTOR, tension_only)
    K = forces.stiffness_matrix(x, e, rest, K_EDGE, MAX_STRAIN, STRAIN_FACTOR, tension_only)
    W = np.kron(_laplacian(e, kappa, len(x)), np.eye(3))  # vertex-major, as K
    lowest = np.linalg.eigvalsh(W - K).min()
    assert lowest >= -1e-12 * np.abs(W).max()
    # and the bound is not vacuous: it is tight along some direction
    assert np.linalg.eigvalsh(K).max() >= 0.2 * np.linalg.eigvalsh(W).max()


@pytest.mark.parametrize("seed", range(3))
def test_step_solves_the_linear_system(seed):
    """Δu from the stepper's conjugate gradients = the dense solution of (C/Δt + L_κ) Δu = f on
    the free vertices, 0 on the fixed ones."""
    rng, x, e = _ball_mesh(40, seed)
    n = len(x)
    kappa = rng.uniform(0.0, 5.0, len(e)) * (rng.random(len(e)) < 0.8)  # some edges slack
    c = rng.uniform(0.01, 1.0, n)
    dt = 0.03
    free = rng.random(n) < 0.7
    f = rng.normal(size=(n, 3))
    stepper = implicit.ImplicitStepper(e, n)
    got = stepper.step(f, c, kappa, dt, free, iterations=400, rtol=1e-13)
    A = np.diag(c / dt) + _laplacian(e, kappa, n)
    idx = np.flatnonzero(free)
    want = np.zeros((n, 3))
    want[idx] = np.linalg.solve(A[np.ix_(idx, idx)], f[idx])
    assert np.allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())
    assert not got[~free].any()
    # warm start: the same system again needs no iteration
    again = stepper.step(f, c, kappa, dt, free, iterations=0)
    assert np.allclose(again, want, atol=1e-9 * np.abs(want).max())


def _energy(x, e, rest, tension_only):
    """Elastic energy of linear springs f = k·s along the edge: k (|d| − L)² / (2L) per edge
    (slack edges none); only valid below the strain-stiffening threshold."""
    length = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    stretch = length - rest
    if tension_only:
        stretch = np.maximum(stretch, 0.0)
    return float((K_EDGE * stretch**2 / (2 * rest)).sum())


@pytest.mark.parametrize("tension_only", [True, False])
@pytest.mark.parametrize("dt", [0.03, 1e3])
def test_energy_never_rises_at_any_time_step(dt, tension_only):
    """With a fixed boundary and no pressure, implicit steps at any Δt (10⁵ × the CFL bound
    included) lower the elastic energy every step and drive the forces to zero; an explicit step
    at that Δt makes the energy explode."""
    rng, x0, e = _ball_mesh(60, 7)
    n = len(x0)
    rest = np.linalg.norm(x0[e[:, 1]] - x0[e[:, 0]], axis=1)
    fixed = x0[:, 2] > 0.6  # a cap held in place
    free = ~fixed
    x = x0 + np.where(free[:, None], rng.normal(scale=0.05, size=(n, 3)), 0.0)
    S = forces.edge_incidence(e, n)
    c = np.full(n, 0.05)
    big = 1e3 * MAX_STRAIN  # stay in the linear range: no strain stiffening
    stepper = implicit.ImplicitStepper(e, n)
    energy = [_energy(x, e, rest, tension_only)]
    f0, _ = forces.elastic_forces(x, e, rest, S, K_EDGE, big, STRAIN_FACTOR, tension_only)
    for _ in range(60):
        f, kappa = forces.elastic_forces(x, e, rest, S, K_EDGE, big, STRAIN_FACTOR, tension_only)
        x = x + stepper.step(f, c, kappa, dt, free, iterations=200, rtol=1e-12)
        energy.append(_energy(x, e, rest, tension_only))
    energy = np.array(energy)
    assert np.all(np.diff(energy) <= 1e-14 * energy[0])
    f, kappa = forces.elastic_forces(x, e, rest, S, K_EDGE, big, STRAIN_FACTOR, tension_only)
    assert energy[-1] < 1e-2 * energy[0]
    assert np.abs(f[free]).max() < 0.1 * np.abs(f0[free]).max()
    if dt > 1:
        # the explicit step at the same Δt: far past 2/ω_max, it blows up
        rates = forces.gershgorin_rates(kappa, e, n, c)
        assert dt > 1e4 * 2.0 / rates[free].max()
        y = x0 + np.where(free[:, None], rng.normal(scale=0.05, size=(n, 3)), 0.0)
        start = _energy(y, e, rest, tension_only)
        for _ in range(3):
            f, _ = forces.elastic_forces(y, e, rest, S, K_EDGE, big, STRAIN_FACTOR, tension_only)
            y = y + np.where(free[:, None], dt * f / c[:, None], 0.0)
        assert _energy(y, e, rest, tension_only) > 1e3 * start
