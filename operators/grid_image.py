"""The whole density grid as an image the user can look at: an atlas of its z slices.

Blender keeps volumes only as OpenVDB files, and no ``openvdb`` Python module is there on
every Blender the extension supports (Debian's 4.3 has none; official builds name it
``pyopenvdb`` up to 4.3 and ``openvdb`` from 4.4, and the bpy module hides it until
``bpy.utils.expose_bundled_modules()``), so the grid is kept as a float image instead,
packed into the .blend (as OpenEXR, so the values survive saving exactly).

Layout: slice k (the cells with z index k) is a tile of nx × ny pixels, x to the right and
y up, as seen from +Z. Tiles run left to right, then top to bottom: tile k sits in column
k % columns and row k // columns counted from the top. Pixels outside the last tiles are
0. R, G and B hold the density (rays through the cell) ÷ the highest count in the grid,
alpha is 1; the image's custom properties give that count, the grid's shape, its world
corner ``ffmg_grid_lo`` and cell size, so density = value × ``ffmg_max_density``.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from ..ffmg_addon.optics.errors import OpticsError
from ..ffmg_addon.optics.traversal import check_memory

GRID_OUTPUTS = (
    ("NONE", "None", "Keep no image of the grid"),
    (
        "IMAGE",
        "Image",
        "A float image packed into the .blend, named after the focal body: the grid's z slices side by side, "
        "density ÷ the highest count",
    ),
)

MAX_IMAGE_SIDE = 16384  # pixels; Blender and most GPUs handle textures up to this side
BYTES_PER_PIXEL = 3 * 16  # RGBA float32 here, in Blender's buffer, and while packing


def atlas_layout(shape) -> tuple[int, int]:
    """(columns, rows) of tiles for a grid of ``shape``: as square an image as the slices allow."""
    nx, ny, nz = (int(n) for n in shape)
    columns = min(nz, max(1, round(math.sqrt(nz * ny / nx))))
    return columns, math.ceil(nz / columns)


def check_atlas(shape, max_memory_mb: float) -> tuple[int, int]:
    """Refuse, before allocating, an atlas too large; return its (width, height) in pixels."""
    columns, rows = atlas_layout(shape)
    width, height = columns * int(shape[0]), rows * int(shape[1])
    if max(width, height) > MAX_IMAGE_SIDE:
        raise OpticsError(
            f"A grid image of {width}×{height} pixels is wider than {MAX_IMAGE_SIDE:,}: lower the grid resolution"
        )
    check_memory(width * height * BYTES_PER_PIXEL, f"A grid image of {width}×{height} pixels", max_memory_mb)
    return width, height


def density_atlas(counts: np.ndarray, max_memory_mb: float = 2048.0) -> np.ndarray:
    """The atlas of ``counts`` (nx × ny × nz) as a height × width × 4 float32 array (row 0 at the bottom,
    as Blender stores pixels)."""
    counts = np.asarray(counts)
    nx, ny, nz = counts.shape
    width, height = check_atlas(counts.shape, max_memory_mb)
    columns, rows = atlas_layout(counts.shape)
    peak = max(int(counts.max(initial=0)), 1)
    top_down = np.zeros((rows * columns, ny, nx), dtype=np.float32)
    top_down[:nz] = np.transpose(counts, (2, 1, 0)) / np.float32(peak)  # slice k: rows y, columns x
    # Tiles in reading order, each with y up: flip each tile, lay them out, then flip the whole image.
    tiles = top_down[:, ::-1, :].reshape(rows, columns, ny, nx).transpose(0, 2, 1, 3).reshape(height, width)
    out = np.empty((height, width, 4), dtype=np.float32)
    out[..., :3] = tiles[::-1, :, None]
    out[..., 3] = 1.0
    return out


def new_grid_image(name: str, atlas: np.ndarray, grid, max_density: int):
    """A packed float image of ``atlas`` with the grid's description; nothing is left behind on failure."""
    height, width = atlas.shape[:2]
    image = None
    try:
        image = bpy.data.images.new(name, width, height, alpha=False, float_buffer=True)
        if tuple(image.size) != (width, height):
            raise RuntimeError(f"Blender made a {image.size[0]}×{image.size[1]} image instead")
        image.pixels.foreach_set(atlas.ravel())
        image.pack()
    except (RuntimeError, MemoryError, ValueError, TypeError) as err:
        if image is not None:
            bpy.data.images.remove(image)
        raise OpticsError(f"Could not keep the grid as an image of {width}×{height} pixels: {err}") from err
    columns, rows = atlas_layout(grid.shape)
    image["ffmg_grid_shape"] = [int(n) for n in grid.shape]
    image["ffmg_grid_lo"] = [float(x) for x in grid.lo]
    image["ffmg_cell_size"] = float(grid.cell)
    image["ffmg_max_density"] = int(max_density)
    image["ffmg_atlas_columns"] = columns
    image["ffmg_atlas_rows"] = rows
    return image
