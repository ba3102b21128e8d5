"""Geometry of triangle meshes, bpy-free and vectorized: the invariant checks every foil must
pass (enclosure by winding numbers, closed oriented 2-manifold, no self-intersection), and
the measures a wrap reports (volume, area, distances, curvature).

Modules, one job each:

* ``mesh``: topology (edges, manifold and orientation checks), normals, volume, area;
* ``winding``: generalized winding numbers, exact and fast (Barill et al. 2018);
* ``closest``: closest points on segments and triangles;
* ``tree``: a balanced face tree and closest points on a mesh;
* ``distance``: points near a surface, surface-to-cloud distance;
* ``intersect``: triangle–triangle and segment–triangle tests, self-intersections, folds;
* ``curvature``: discrete mean and Gaussian curvature;
* ``validate``: enclosure, and the paper's Step 5 in one call.
"""

from .closest import point_segment_distance, point_triangle_distance
from .curvature import angle_defects, corner_angles, mean_curvature_normal, mean_gaussian_curvature, mixed_voronoi_areas
from .distance import (
    FaceIndex,
    closest_points_on_mesh,
    median_spacing,
    points_near_surface,
    surface_samples,
    surface_to_cloud_distance,
)
from .intersect import (
    adjacent_face_pairs,
    adjacent_intersections,
    brute_force_intersections,
    candidate_pairs,
    crossing_face_pairs,
    intersecting_pairs_between,
    segments_triangles_intersect,
    self_intersections,
    triangle_pairs_intersect,
)
from .mesh import (
    area,
    boundary_edges,
    edge_face_counts,
    edges_of,
    face_areas,
    face_centroids,
    face_edge_indices,
    face_normals,
    half_edges,
    is_closed_manifold,
    is_consistently_oriented,
    manifold_report,
    vertex_normals,
    volume,
)
from .tree import FaceTree, balanced_face_order
from .validate import default_surface_tol, enclosed, validate_surface
from .winding import WindingTree, solid_angles, winding_number, winding_number_brute

__all__ = [
    "median_spacing",
    "FaceIndex",
    "FaceTree",
    "balanced_face_order",
    "adjacent_face_pairs",
    "adjacent_intersections",
    "crossing_face_pairs",
    "angle_defects",
    "corner_angles",
    "mean_curvature_normal",
    "mean_gaussian_curvature",
    "mixed_voronoi_areas",
    "WindingTree",
    "area",
    "boundary_edges",
    "brute_force_intersections",
    "candidate_pairs",
    "closest_points_on_mesh",
    "default_surface_tol",
    "edge_face_counts",
    "edges_of",
    "enclosed",
    "face_areas",
    "face_centroids",
    "face_edge_indices",
    "face_normals",
    "half_edges",
    "intersecting_pairs_between",
    "is_closed_manifold",
    "is_consistently_oriented",
    "manifold_report",
    "point_segment_distance",
    "point_triangle_distance",
    "points_near_surface",
    "segments_triangles_intersect",
    "self_intersections",
    "solid_angles",
    "surface_samples",
    "surface_to_cloud_distance",
    "triangle_pairs_intersect",
    "validate_surface",
    "vertex_normals",
    "volume",
    "winding_number",
    "winding_number_brute",
]
