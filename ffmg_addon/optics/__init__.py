"""Optics core (numpy and scipy only): sources → trace → records → density grid → focal body, and detector.

``sources``   collimated beams and pupil sampling          ``trace``      exact analytic tracing, re-bounces, frames
``mesh_trace`` numpy ray–triangle tracing, smooth normals  ``records``    the per-ray output matrix (.npz, .csv)
``traversal`` exact grid walking (3D DDA)                 ``grid``       density grid, focal body
``detector``  plane spots, RMS, best focus                ``analytic``   closed forms and validation
``wave``      scalar diffraction: intensity, Strehl        ``wave_grid``  intensity on the ray grid, wave focal body
"""

from .errors import OpticsError
from .params import RayParams

__all__ = ["OpticsError", "RayParams"]
