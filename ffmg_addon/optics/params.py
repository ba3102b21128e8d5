"""RayParams: the ray-tracing and density-grid settings (also ``scene.ffmg``'s ray fields)."""

from __future__ import annotations

from dataclasses import dataclass

from ..params import param

SAMPLINGS = (
    ("RANDOM", "Random", "Seeded uniform random points over the aperture (same seed, same rays)"),
    ("HEXAPOLAR", "Hexapolar", "Concentric rings with 6·i points on ring i: even, deterministic"),
    ("SQUARE", "Square grid", "A square grid clipped to the aperture: even, deterministic"),
)

LAYER_SPACINGS = (
    ("LINEAR", "Linear", "Density thresholds evenly spaced from the highest density down to the floor"),
    ("LOG", "Logarithmic", "Density thresholds evenly spaced in log(density): more shells near the floor"),
)


@dataclass
class RayParams:
    ray_count: int = param(
        100_000,
        "Rays in the default on-axis beam (off-axis sources carry their own counts). "
        "100,000 traces and bins in a few seconds",
        min=1,
        max=50_000_000,
        soft_min=100,
        soft_max=2_000_000,
    )
    sampling: str = param(
        "RANDOM",
        "How the beam's rays are spread over the mirror's aperture",
        items=SAMPLINGS,
    )
    seed: int = param(0, "Seed of the random pupil sampling: the same seed gives the same rays", min=0)
    max_bounces: int = param(
        4,
        "Most reflections traced per ray: a reflected ray that meets the mirror again is traced again, up to this",
        min=1,
        max=64,
        soft_max=16,
    )
    grid_resolution: int = param(
        128,
        "Cells of the density grid along its longest side (cells are cubes)",
        min=2,
        max=2048,
        soft_min=8,
        soft_max=512,
    )
    min_density: float = param(
        0.01,
        "Density floor of the focal body, as a fraction of the incoming rays: a cell joins the point cloud "
        "when at least this fraction of the rays passes through it. Paper: 1%",
        min=0.0,
        max=1.0,
        soft_max=0.2,
        subtype="FACTOR",
        precision=4,
    )
    layer_count: int = param(
        8,
        "Shells of the focal body: density layers from the highest density (layer 0) down to the floor",
        min=1,
        max=256,
        soft_max=32,
    )
    layer_spacing: str = param("LINEAR", "How the layer thresholds are spaced", items=LAYER_SPACINGS)
    grid_padding: float = param(
        0.1,
        "Margin added around the region where the reflected rays converge, as a fraction of its size on each side",
        min=0.0,
        max=10.0,
        soft_max=1.0,
        subtype="FACTOR",
    )
    count_incoming: bool = param(
        False,
        "Also count the incoming rays (source to first hit) in the density grid, not only the reflected light",
    )
    mesh_tracer: str = param(
        "BVH",
        "How meshes not made by Add Mirror are traced (mirrors from Add Mirror use their exact surface)",
        items=(
            ("BVH", "BVH tree", "Blender's BVHTree ray casts on the evaluated mesh"),
            ("NUMPY", "NumPy", "The extension's vectorized ray–triangle tracer (Möller–Trumbore, grid broad phase)"),
        ),
    )
    draw_ray_count: int = param(
        48,
        "Rays drawn in the viewport as an edges mesh after a cast (an even sample of the rays that hit); 0 draws none",
        min=0,
        max=100_000,
        soft_max=5000,
    )
    keep_grid: bool = param(
        False,
        "Also keep the whole density grid: a point cloud with one vertex per non-empty cell, INT 'density' and "
        "FLOAT 'path_length' (e.g. for Geometry Nodes' Points to Volume)",
    )
    grid_output: str = param(
        "NONE",
        "Also keep the whole density grid to look at: Image packs a float image into the .blend, named after the "
        "focal body, with the grid's z slices side by side (density ÷ the highest count)",
        name="Keep Grid As",
        items=(
            ("NONE", "None", "Keep no image of the grid"),
            ("IMAGE", "Image", "A float image packed into the .blend: the grid's z slices side by side"),
        ),
    )
    max_memory_mb: float = param(
        2048.0,
        "Refuse a grid or ray set whose arrays would need more memory than this (MiB)",
        name="Max Memory (MiB)",
        min=16.0,
        max=1_048_576.0,
        soft_max=16384.0,
    )


WAVE_GRIDS = (
    ("RAYS", "Ray Grid", "The grid Cast Rays makes: around where the reflected rays converge"),
    (
        "FOCUS",
        "Focus",
        "A box around the focus sized to the diffraction pattern: from the marginal rays' crossing to the "
        "paraxial focus and a few Airy radii across (mirrors made by Add Mirror)",
    ),
)


@dataclass
class WaveParams:
    wavelength_nm: float = param(
        550.0,
        "Wavelength of the light in nanometres (550 is green); the scene's Unit Scale (metres per unit) turns it "
        "into scene units",
        name="Wavelength (nm)",
        min=1e-3,
        max=1e9,
        soft_min=100.0,
        soft_max=20000.0,
    )
    intensity_floor: float = param(
        0.01,
        "The wave focal body holds the cells whose intensity is at least this fraction of the grid's brightest "
        "cell (the Airy pattern's first ring is 1.75% of its peak)",
        min=0.0,
        max=1.0,
        soft_max=0.2,
        subtype="FACTOR",
        precision=4,
    )
    wave_grid: str = param(
        "FOCUS",
        "Where to compute the intensity (the rays are counted on the same grid); meshes not made by Add Mirror "
        "always use the ray grid",
        items=WAVE_GRIDS,
    )
    wave_volume: bool = param(
        False,
        "Also write the intensity grid as an OpenVDB file beside the .blend and add it as a Volume object "
        "(when this Blender has OpenVDB's Python module)",
    )

    def wavelength(self, metres_per_unit: float = 1.0) -> float:
        """The wavelength in scene units, for a scene of ``metres_per_unit`` metres per unit."""
        return self.wavelength_nm * 1e-9 / metres_per_unit
