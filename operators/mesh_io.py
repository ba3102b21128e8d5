"""Fast transfers between numpy arrays and Blender meshes (foreach_get/foreach_set only)."""

from __future__ import annotations

import bpy
import numpy as np


def mesh_from_arrays(name: str, vertices, faces=None, edges=None) -> bpy.types.Mesh:
    """A new mesh with ``vertices`` (V×3) and optional triangles (F×3) or edges (E×2)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.ravel())
    if edges is not None and len(edges):
        edges = np.ascontiguousarray(edges, dtype=np.int32).reshape(-1, 2)
        mesh.edges.add(len(edges))
        mesh.edges.foreach_set("vertices", edges.ravel())
    if faces is not None and len(faces):
        faces = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1, 3)
        mesh.loops.add(faces.size)
        mesh.loops.foreach_set("vertex_index", faces.ravel())
        mesh.polygons.add(len(faces))
        mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    return mesh


def vertices_of(mesh: bpy.types.Mesh) -> np.ndarray:
    """Vertex positions (V×3, float64) in the mesh's local space."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def triangles_of(mesh: bpy.types.Mesh) -> np.ndarray:
    """Triangulated faces (F×3) from the mesh's loop triangles."""
    mesh.calc_loop_triangles()
    tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    return tris.reshape(-1, 3).astype(np.int64)


def world_vertices(obj: bpy.types.Object, depsgraph=None) -> np.ndarray:
    """The evaluated object's vertices in world space (V×3)."""
    if depsgraph is not None:
        obj_eval = obj.evaluated_get(depsgraph)
        mesh = obj_eval.to_mesh()
        try:
            local = vertices_of(mesh)
        finally:
            obj_eval.to_mesh_clear()
        matrix = np.array(obj_eval.matrix_world)
    else:
        local = vertices_of(obj.data)
        matrix = np.array(obj.matrix_world)
    return local @ matrix[:3, :3].T + matrix[:3, 3]


def set_smooth(mesh: bpy.types.Mesh, smooth: bool = True) -> None:
    mesh.polygons.foreach_set("use_smooth", np.full(len(mesh.polygons), smooth, dtype=bool))
