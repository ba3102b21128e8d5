"""The wave focal body in the core: the Focus box, the method for each light, the refusals.

Truth: an f/5 paraboloid (R = 2, D = 0.2) lit on axis has normalised intensity 1 at its focus
(0, 0, R/2) and 1.22 λN = 3.355 µm to the Airy pattern's first zero; a beam tilted by α images at
x = −f tan α in the focal plane.
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.params import RayParams, WaveParams
from ffmg_addon.optics.sources import Source
from ffmg_addon.optics.wave_grid import axis_slices, wave_cast

F5 = MirrorSurface("PARABOLIC", 2.0, 0.2)
AIRY = 1.22 * 550e-9 * 5


def test_the_focus_box_puts_a_cell_centre_on_the_focus_and_the_body_around_it():
    result = wave_cast(F5, RayParams(ray_count=3000, grid_resolution=33), WaveParams())
    grid = result.cast.density.grid
    assert grid.shape[0] % 2 == 1 and grid.shape[1] % 2 == 1  # odd across: the axis in cell centres
    assert result.stats["wave_method"].startswith("surface") and result.stats["wave_grid"] == "focus"
    assert result.stats["peak_intensity"] == pytest.approx(1.0, abs=0.01)
    top = result.centers[np.argmax(result.body_intensity)]
    np.testing.assert_allclose(top, [0.0, 0.0, 1.0], atol=grid.cell / 2)
    assert np.hypot(result.centers[:, 0], result.centers[:, 1]).max() < 6 * AIRY
    assert result.body_intensity.min() >= 0.01 * result.stats["peak_intensity"]
    # The slice through the axis holds the focus at full brightness; a revolution's YZ is its XZ.
    slices = axis_slices(result)
    assert slices["XZ"]["pixels"].max() == pytest.approx(result.stats["peak_intensity"], rel=1e-6)
    assert slices["YZ"]["pixels"] is slices["XZ"]["pixels"]


def test_a_tilted_beam_is_summed_over_its_rays_and_images_at_f_tan_alpha():
    alpha = 2 * AIRY  # radians (f = 1): the image two Airy radii off the axis, inside the Focus box
    tilted = Source(3000, np.degrees(alpha), 0.0, replaces_axis=True)
    params = RayParams(ray_count=3000, grid_resolution=33, sampling="HEXAPOLAR")
    result = wave_cast(F5, params, WaveParams(), extra_sources=[tilted])
    assert result.stats["wave_method"].startswith("rays")
    assert result.stats["lattice_resolved"] is True
    top = result.centers[np.argmax(result.body_intensity)]
    assert abs(top[0] + np.tan(alpha)) < result.cast.density.grid.cell
    assert result.stats["peak_intensity"] > 0.5  # a cell centre within half a cell of the image


def test_refusals():
    with pytest.raises(OpticsError, match="incoherent"):
        wave_cast(F5, RayParams(ray_count=500), WaveParams(), extra_sources=[Source(500, angular_diameter=0.53)])
    with pytest.raises(OpticsError, match="unit scale"):
        wave_cast(F5, RayParams(ray_count=500), WaveParams(), metres_per_unit=0.0)
    with pytest.raises(OpticsError, match="wavelength_nm"):
        wave_cast(F5, RayParams(ray_count=500), WaveParams(wavelength_nm=-1.0))
