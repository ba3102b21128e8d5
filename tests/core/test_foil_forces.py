"""Forces, smoothing and the CFL estimate of the foil against hand-computed values."""

import numpy as np
import pytest

from ffmg_addon.foil import forces, mesh

TET = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward


def _edges(faces, n):
    e, _ = mesh.edge_topology(faces, n)
    return e


def test_single_edge_force_hand_computed():
    x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    edges = np.array([[0, 1]])
    S = forces.edge_incidence(edges, 2)
    # rest 1.5, length 2: strain 1/3 below max_strain: f0 = k * (1/3) * (+x), f1 = -f0
    f, kappa = forces.elastic_forces(x, edges, np.array([1.5]), S, 0.3, 0.7, 10.0)
    assert f[0] == pytest.approx([0.1, 0, 0])
    assert f[1] == pytest.approx([-0.1, 0, 0])
    # tangent bound: max(k/L, |g|/l) = max(0.2, 0.05)
    assert kappa[0] == pytest.approx(0.2)


def test_strain_stiffening_beyond_max_strain():
    x = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    edges = np.array([[0, 1]])
    S = forces.edge_incidence(edges, 2)
    # rest 1, strain 2 > 0.7: g = k (0.7 + 10 (2 - 0.7)) = 0.01 * 13.7
    f, kappa = forces.elastic_forces(x, edges, np.array([1.0]), S, 0.01, 0.7, 10.0)
    assert f[0] == pytest.approx([0, 0.137, 0])
    assert kappa[0] == pytest.approx(0.1)  # slope k * strain_factor / L
    # compression: rest 6, length 3, strain -0.5: pushes apart with 0.005
    f, _ = forces.elastic_forces(x, edges, np.array([6.0]), S, 0.01, 0.7, 10.0)
    assert f[0] == pytest.approx([0, -0.005, 0])


def test_tension_only_edges_go_slack_under_compression():
    x = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    edges = np.array([[0, 1]])
    S = forces.edge_incidence(edges, 2)
    # compressed (rest 6, length 3; and rest 3.5, strain -1/7 inside max_strain): no force, no stiffness
    for rest in (6.0, 3.5):
        f, kappa = forces.elastic_forces(x, edges, np.array([rest]), S, 0.01, 0.7, 10.0, tension_only=True)
        assert np.array_equal(f, np.zeros((2, 3)))
        assert kappa[0] == 0.0
    # stretched edges are untouched: rest 1, strain 2 as above, and rest 2, strain 0.5
    f, kappa = forces.elastic_forces(x, edges, np.array([1.0]), S, 0.01, 0.7, 10.0, tension_only=True)
    assert f[0] == pytest.approx([0, 0.137, 0]) and kappa[0] == pytest.approx(0.1)
    f, kappa = forces.elastic_forces(x, edges, np.array([2.0]), S, 0.01, 0.7, 10.0, tension_only=True)
    assert f[0] == pytest.approx([0, 0.005, 0]) and kappa[0] == pytest.approx(0.005)


def test_elastic_forces_tetrahedron_balance_and_value():
    e = _edges(TET_FACES, 4)
    S = forces.edge_incidence(e, 4)
    rest = np.linalg.norm(TET[e[:, 1]] - TET[e[:, 0]], axis=1) * 0.5  # every edge stretched 2x
    f, _ = forces.elastic_forces(TET, e, rest, S, 1.0, 10.0, 10.0)
    assert np.abs(f.sum(axis=0)).max() < 1e-12  # action = reaction
    # vertex 0: three unit edges of strain 1 toward +x, +y, +z
    assert f[0] == pytest.approx([1.0, 1.0, 1.0])


def test_pressure_norm_tetrahedron():
    T = forces.face_incidence(TET_FACES, 4)
    f = forces.pressure_forces(TET, TET_FACES, T, -2.0, "NORM")
    # closed surface: sum of n_f A_f vanishes, so the net force does too
    assert np.abs(f.sum(axis=0)).max() < 1e-12
    # vertex 0 lies on the three axis faces (area 1/2, normals -x, -y, -z): p n A / 3 each
    assert f[0] == pytest.approx([2.0 / 6, 2.0 / 6, 2.0 / 6])
    # and vertex 1 on two axis faces and the slanted one (area sqrt(3)/2, normal (1,1,1)/sqrt3)
    expect = -2.0 * (0.5 * np.array([0, -1, 0]) + 0.5 * np.array([0, 0, -1]) + 0.5 * np.ones(3)) / 3
    assert f[1] == pytest.approx(expect)


def test_pressure_towards_centres():
    T = forces.face_incidence(TET_FACES, 4)
    _, area, _ = forces.face_geometry(TET, TET_FACES)
    va = forces.vertex_areas(area, T)
    com = np.array([0.25, 0.25, 0.25])
    f = forces.pressure_forces(TET, TET_FACES, T, -3.0, "GLOBAL_COM", com=com)
    for i in range(4):
        d = com - TET[i]
        assert f[i] == pytest.approx(3.0 * va[i] * d / np.linalg.norm(d))
    local = TET + np.array([0.0, 0.0, -1.0])  # local centres straight below each vertex
    f = forces.pressure_forces(TET, TET_FACES, T, -1.0, "LOCAL_COM", local_centres=local)
    assert f[:, :2] == pytest.approx(np.zeros((4, 2)))
    assert (f[:, 2] < 0).all()
    # expansion when PR_in > PR_out
    f = forces.pressure_forces(TET, TET_FACES, T, +1.0, "GLOBAL_COM", com=com)
    assert np.einsum("ij,ij->i", f, TET - com).min() > 0


def test_vertex_areas_sum_to_area():
    T = forces.face_incidence(TET_FACES, 4)
    _, area, _ = forces.face_geometry(TET, TET_FACES)
    assert forces.vertex_areas(area, T).sum() == pytest.approx(area.sum())
    assert area.sum() == pytest.approx(1.5 + np.sqrt(3) / 2)


def test_laplacian_smoothing_paper_form():
    # a vertex of degree 3 at the origin with neighbours at unit axes; λ = 0.1:
    # u' = u + λ Σ (u_j - u_i) = 0.1 (1, 1, 1); the fixed vertices do not move
    e = _edges(TET_FACES, 4)
    A = mesh.adjacency(e, 4)
    deg = np.asarray(A.sum(axis=1)).ravel()
    free = np.array([True, False, False, False])
    y = forces.laplacian_step(TET, A, deg, 0.1, free)
    assert y[0] == pytest.approx([0.1, 0.1, 0.1])
    assert np.array_equal(y[1:], TET[1:])


@pytest.mark.parametrize("tension_only", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cfl_gershgorin_bounds_the_spectrum(seed, tension_only):
    rng = np.random.default_rng(seed)
    x = TET + rng.normal(scale=0.1, size=TET.shape)
    # an octahedron-ish small system: the tetrahedron plus noise, strained edges
    e = _edges(TET_FACES, 4)
    rest = np.linalg.norm(TET[e[:, 1]] - TET[e[:, 0]], axis=1) * rng.uniform(0.6, 1.4, len(e))
    k, ms, sf = 0.05, 0.3, 10.0
    S = forces.edge_incidence(e, 4)
    _, kappa = forces.elastic_forces(x, e, rest, S, k, ms, sf, tension_only)
    c = rng.uniform(0.5, 2.0, 4)  # per-vertex damping
    rates = forces.gershgorin_rates(kappa, e, 4, c)
    K = forces.stiffness_matrix(x, e, rest, k, ms, sf, tension_only)
    cm = np.repeat(1.0 / np.sqrt(c), 3)
    lam = np.linalg.eigvalsh(cm[:, None] * K * cm[None, :])  # spectrum of C^-1 K
    top = np.abs(lam).max()
    assert rates.max() >= top * (1 - 1e-12)
    assert rates.max() <= 6 * top  # a useful, not absurd, bound
    # the stiffness matrix is the negative Jacobian of the elastic forces
    h = 1e-6
    J = np.zeros((12, 12))
    for j in range(12):
        dx = np.zeros(12)
        dx[j] = h
        fp, _ = forces.elastic_forces(x + dx.reshape(4, 3), e, rest, S, k, ms, sf, tension_only)
        fm, _ = forces.elastic_forces(x - dx.reshape(4, 3), e, rest, S, k, ms, sf, tension_only)
        J[:, j] = (fp - fm).ravel() / (2 * h)
    assert np.allclose(-J, K, atol=1e-6)


@pytest.mark.parametrize("time_stepping", ["EXPLICIT", "IMPLICIT"])
@pytest.mark.parametrize("tension_only", [True, False])
@pytest.mark.parametrize("stiffness", [3.0, 10.0])
def test_clamped_time_step_converges_to_force_balance(stiffness, tension_only, time_stepping):
    """Paper eq. (dynamicElastPress): at rest (du/dt = 0) the foil is where f_elastic + f_pressure
    = 0. With dt far past the CFL bound the explicit step is clamped, the implicit one is not (it
    is stable at any dt), and a converged foil must be at that balance either way. The forces are
    recomputed here from the final positions by the hand-checked functions above. A clamp of the
    elastic part alone would stop where f_elastic ≈ −(dt/dt_i)·f_pressure: a residual many times
    the pressure."""
    from ffmg_addon.foil import FoilParams, start, step

    pts = np.concatenate([np.eye(3), -np.eye(3)])  # an octahedron: its hull, nothing inside
    p = FoilParams(
        subdivision_level=2,
        stiffness=stiffness,
        tension_only=tension_only,
        pr_in=0.9,
        apply_snapping=False,
        refine_contact=False,
        smoothing_iterations=0,
        deformation_tolerance=1e-10,
        deformation_max_iterations=5000,
        time_stepping=time_stepping,
    )
    st = start(pts, p)
    step(st, pts, p)
    assert st.converged
    # the explicit clamp acted; the implicit step has none
    assert any("CFL" in w for w in st.warnings) == (time_stepping == "EXPLICIT")
    x, f = st.vertices, st.faces
    e = _edges(f, len(x))
    f_el, _ = forces.elastic_forces(
        x, e, st.rest, forces.edge_incidence(e, len(x)), stiffness, p.max_strain, p.strain_factor, tension_only
    )
    pressure = (p.pr_in - p.pr_out) * p.pressure_scaling_factor
    f_pr = forces.pressure_forces(x, f, forces.face_incidence(f, len(x)), pressure, "GLOBAL_COM", np.zeros(3))
    free = ~st.fixed
    assert free.sum() > 30
    residual = np.linalg.norm((f_el + f_pr)[free], axis=1).max()
    # (1e-4: a slack edge's force has a kink at its rest length, where the reversal damping can
    # shrink a vertex's steps below the tolerance a little before the balance is exact)
    assert residual < 1e-4 * np.linalg.norm(f_pr[free], axis=1).max()
    # and the foil did contract: free vertices well inside the octahedron |x|₁ ≤ 1, short of c
    l1 = np.abs(x[free]).sum(axis=1)
    assert l1.max() < 0.99 and l1.mean() < 0.9
    assert np.linalg.norm(x[free], axis=1).min() > 0.2
