"""The automatic grid holds the whole focal body: a sphere's round body is not cut square.

The truth is a grid on the same lattice (same cell size and cell walls) but three times as
wide on every side, counted independently: every cell there at or above the floor must be
in the focal body, and the body's footprint must be round, not the square a cut box makes.
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.cast import cast_surface
from ffmg_addon.optics.grid import boundary_growth, density_floor, density_grid
from ffmg_addon.optics.params import RayParams
from ffmg_addon.optics.traversal import GridSpec

SPHERE = MirrorSurface("SPHERICAL", 2.0, 1.5)  # the demo's mirror: its caustic ring lies at z ≈ 0.92

CASES = [(32, 0.01, 100_000), (24, 0.005, 200_000), (48, 0.02, 50_000), (16, 0.01, 100_000)]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}cells-{c[1]:g}floor")
def cast(request):
    res, floor, rays = request.param
    return cast_surface(SPHERE, params=RayParams(ray_count=rays, grid_resolution=res, min_density=floor))


def test_every_cell_at_the_floor_is_in_the_body(cast):
    g = cast.density.grid
    pad = np.asarray(g.shape)  # as many cells again on each side: three times as wide
    big = GridSpec(g.lo - pad * g.cell, g.cell, tuple(int(x) for x in 3 * pad))
    counts = density_grid(cast.records, big).counts
    floor = density_floor(len(cast.records), cast.stats["density_floor"] / len(cast.records))
    assert floor == cast.body.floor
    want = big.centers(np.flatnonzero(counts.ravel() >= floor))
    assert len(want) == len(cast.body.centers)
    # The same cell centres (the lattices coincide; centres agree to rounding).
    a = np.round((want - g.lo) / g.cell - 0.5).astype(int)
    b = np.round((cast.body.centers - g.lo) / g.cell - 0.5).astype(int)
    assert {tuple(x) for x in a} == {tuple(x) for x in b}
    assert not boundary_growth(cast.density.counts, floor).any()
    assert cast.stats["grid_clipped"] is False


def test_the_grown_grid_counts_as_if_binned_whole(cast):
    # Growing bins only the added shell: every cell's count is the fresh whole-grid count.
    assert cast.stats["grid_grown"] >= 1
    fresh = density_grid(cast.records, cast.density.grid).counts
    np.testing.assert_array_equal(cast.density.counts, fresh)
    fresh_len = density_grid(cast.records, cast.density.grid, path_lengths=True).path_length
    np.testing.assert_allclose(cast.density.path_length, fresh_len, rtol=1e-12, atol=1e-15)


def test_the_footprint_is_round(cast):
    # A box cut at the caustic ring leaves a square footprint: √2 farther along the diagonals
    # than along x and y. A round body reaches as far in every direction, up to the lattice:
    # a cube catches rays crossing it sideways in proportion to |dx| + |dy| + |dz|, at most
    # (0.69·√2 + 0.72)/(0.69 + 0.72) = 1.20 more along a diagonal for the marginal rays (44° off
    # the axis), and the cells' centres sit up to a cell off the true edge.
    c, cell = cast.body.centers, cast.density.grid.cell
    ang = np.degrees(np.arctan2(c[:, 1], c[:, 0]))
    rad = np.hypot(c[:, 0], c[:, 1])
    reach = []
    for a0 in range(-180, 180, 45):
        near = np.abs((ang - a0 + 180) % 360 - 180) < 10
        reach.append(rad[near].max())
    axial, diagonal = np.array(reach[0::2]), np.array(reach[1::2])
    assert axial.max() - axial.min() <= 1.01 * cell * np.sqrt(2)  # the four axes alike
    assert diagonal.max() - diagonal.min() <= 1.01 * cell * np.sqrt(2)
    assert diagonal.mean() / axial.mean() < 1.2 + 0.5 * cell / axial.mean()  # a square: 1.41


def test_a_given_box_is_kept_and_said_to_cut():
    params = RayParams(ray_count=20_000, grid_resolution=16, min_density=0.01)
    lo, hi = np.array([-0.01, -0.01, 0.9]), np.array([0.01, 0.01, 1.0])
    r = cast_surface(SPHERE, params=params, box=(lo, hi))
    assert r.stats["grid_grown"] == 0 and r.stats["grid_clipped"] is True
    g = r.density.grid  # the box as given, in whole cells of 0.1/16 centred on it
    assert g.shape == (4, 4, 16)
    assert np.allclose(g.lo + g.hi, lo + hi) and g.cell == pytest.approx(0.1 / 16)


@pytest.mark.parametrize("add", [[[2, 0], [0, 3], [1, 1]], [[0, 0], [0, 0], [4, 0]], [[1, 2], [3, 4], [5, 6]]])
def test_the_shell_boxes_cover_the_added_cells_once(add):
    from ffmg_addon.optics.grid import _shell_boxes

    shape, add = np.array([3, 4, 5]), np.array(add)
    new = shape + add.sum(axis=1)
    hits = np.zeros(tuple(new), dtype=int)
    for box in _shell_boxes(shape, add):
        hits[tuple(slice(a, b) for a, b in box)] += 1
    old = np.zeros_like(hits, dtype=bool)
    old[tuple(slice(add[a, 0], add[a, 0] + shape[a]) for a in range(3))] = True
    assert (hits[~old] == 1).all() and (hits[old] == 0).all()


@pytest.mark.parametrize(
    "surface, res, floor",
    [
        (SPHERE, 32, 0.01),  # grows on the side the light leaves and sideways
        (MirrorSurface("SPHERICAL", 2.0, 1.0), 64, 0.01),  # grows on the exit side only
        (MirrorSurface("PARABOLIC", 2.0, 1.0), 48, 0.01),  # needs no growth: the layers ahead are dropped
    ],
)
def test_counting_ahead_on_the_exit_side_changes_nothing(surface, res, floor):
    """fitted_density counts the first growth step's layers on the exit side in its first pass;
    the grid, its counts and the rounds grown are those of growing without it."""
    from ffmg_addon.optics.grid import convergence_bounds, fitted_density

    params = RayParams(ray_count=50_000, grid_resolution=res, min_density=floor)
    records = cast_surface(surface, params=params).records
    lo, hi = convergence_bounds(records, params.grid_padding)
    n = density_floor(len(records), floor)
    plain = fitted_density(records, lo, hi, params, n, ahead=False)
    ahead = fitted_density(records, lo, hi, params, n, ahead=True)
    assert ahead[1:] == plain[1:]
    assert ahead[0].grid.shape == plain[0].grid.shape
    np.testing.assert_array_equal(ahead[0].grid.lo, plain[0].grid.lo)
    np.testing.assert_array_equal(ahead[0].counts, plain[0].counts)
