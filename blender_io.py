"""The Blender I/O every operator shares, in one place: numpy arrays to and from meshes
(foreach_get/foreach_set only), meshes as the foil needs them (triangulated through bmesh), a
mirror's world-space triangles, new objects linked and made active, and the extension's materials.
"""

from __future__ import annotations

import bmesh  # the extension runs inside Blender: bpy is loaded before this import
import bpy
import numpy as np

from .ffmg_addon.optics.mesh_trace import faceted_fraction
from .ffmg_addon.optics.trace import transform_points
from .operators import compat

FOIL_MATERIAL = "FFMG Foil"
FOIL_COLOR = (0.15, 0.45, 0.9, 0.35)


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


def polygon_sizes(mesh: bpy.types.Mesh) -> np.ndarray:
    """Corners per polygon (P,)."""
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    return sizes


def triangles_through_bmesh(bm, faces=None, recalc_normals: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(vertices V×3, triangles F×3) of a bmesh, which this consumes, the vertices in its order.
    ``faces`` (all when None) are split by Blender's beauty triangulation; with ``recalc_normals``
    every face is wound consistently, outward. Read back through a temporary mesh, whose
    foreach_get is the fast path (a bmesh has none)."""
    for layer in list(bm.verts.layers.shape):  # the shape the bmesh holds is its vertices'
        bm.verts.layers.shape.remove(layer)
    faces = bm.faces[:] if faces is None else faces
    if faces:
        bmesh.ops.triangulate(bm, faces=faces, quad_method="BEAUTY", ngon_method="BEAUTY")
    if recalc_normals:
        bmesh.ops.recalc_face_normals(bm, faces=bm.faces[:])
    mesh = bpy.data.meshes.new("FFMG read")
    try:
        bm.to_mesh(mesh)
        vertices = vertices_of(mesh)
        loops = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", loops)
    finally:
        bm.free()
        bpy.data.meshes.remove(mesh)
    return vertices, loops.reshape(-1, 3).astype(np.int64)  # every face a triangle now


def shape_key_mesh(obj: bpy.types.Object, key_index: int, recalc_normals: bool = False):
    """(vertices V×3, triangles F×3): the object's mesh with the positions of shape key
    ``key_index`` (object space), its quads and n-gons triangulated through bmesh on those
    positions (``triangles_through_bmesh``). In Edit Mode the edit is read as it stands.

    A mesh of triangles only (a foil as Step Foil left it) is read straight from the key and the
    loops: through bmesh, a 56,000-vertex foil took 1.7–2.2 s to read, longer than an iteration."""
    if obj.mode == "EDIT":
        obj.update_from_editmode()  # the edit mesh is the truth until it is written back
    mesh = obj.data
    sizes = polygon_sizes(mesh)
    if (sizes == 3).all() and not recalc_normals:
        loops = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", loops)
        key = mesh.shape_keys.key_blocks[key_index]
        return compat.shape_key_positions(key).astype(np.float64), loops.reshape(-1, 3).astype(np.int64)
    bm = bmesh.new()
    bm.from_mesh(mesh, use_shape_key=True, shape_key_index=key_index)
    bm.faces.ensure_lookup_table()
    ngons = None if recalc_normals else [bm.faces[int(i)] for i in np.flatnonzero(sizes > 3)]  # only those
    return triangles_through_bmesh(bm, ngons, recalc_normals)


def mesh_triangles(obj: bpy.types.Object, recalc_normals: bool = False):
    """(vertices V×3, triangles F×3) of the object's own mesh (object space, no modifiers), its
    quads and n-gons triangulated through bmesh; in Edit Mode the edit as it stands. A mesh of
    triangles only is read straight from the loops (see ``shape_key_mesh``)."""
    if obj.mode == "EDIT":
        obj.update_from_editmode()
    mesh = obj.data
    sizes = polygon_sizes(mesh)
    if (sizes == 3).all() and not recalc_normals:
        loops = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", loops)
        return vertices_of(mesh), loops.reshape(-1, 3).astype(np.int64)
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bm.faces.ensure_lookup_table()
    ngons = None if recalc_normals else [bm.faces[int(i)] for i in np.flatnonzero(sizes > 3)]
    return triangles_through_bmesh(bm, ngons, recalc_normals)


def closed_mesh_world(obj: bpy.types.Object, depsgraph) -> tuple[np.ndarray, np.ndarray]:
    """The evaluated object (modifiers and shape keys applied) in world space, triangulated."""
    if obj.mode == "EDIT":
        obj.update_from_editmode()
        depsgraph.update()
    bm = bmesh.new()
    bm.from_object(obj, depsgraph)
    vertices, faces = triangles_through_bmesh(bm, recalc_normals=True)
    matrix = np.array(obj.evaluated_get(depsgraph).matrix_world)
    if np.linalg.det(matrix[:3, :3]) < 0:  # a mirroring transform turns the faces inside out
        faces = faces[:, ::-1].copy()
    return vertices @ matrix[:3, :3].T + matrix[:3, 3], faces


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


def point_cloud_mesh(name, points, int_attributes=None):
    """A vertices-only mesh with INT point attributes."""
    mesh = mesh_from_arrays(name, points)
    for key, values in (int_attributes or {}).items():
        attr = mesh.attributes.new(key, "INT", "POINT")
        attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.int32))
    return mesh


def link_new_object(context, name, data):
    """A new object of ``data`` in the context's collection (the scene's when there is none)."""
    obj = bpy.data.objects.new(name, data)
    (getattr(context, "collection", None) or context.scene.collection).objects.link(obj)
    return obj


def make_active(context, obj):
    """Select ``obj`` alone and make it the active object."""
    for other in context.view_layer.objects:
        if other.select_get():
            other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def remove_object(obj) -> None:
    """Delete an object and its mesh (when nothing else uses it); a deleted object is ignored."""
    try:
        data = obj.data
        bpy.data.objects.remove(obj)
    except ReferenceError:
        return
    if isinstance(data, bpy.types.Mesh) and data.users == 0:
        bpy.data.meshes.remove(data)


def material(name: str, color, alpha: float | None = None):
    """The material ``name``, made with ``color`` (viewport and Principled BSDF) if missing."""
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
        rgba = (*color[:3], alpha if alpha is not None else (color[3] if len(color) > 3 else 1.0))
        mat.diffuse_color = rgba
        compat.use_nodes(mat)
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (*color[:3], 1.0)
            bsdf.inputs["Alpha"].default_value = rgba[3]
        if rgba[3] < 1.0:
            compat.make_transparent(mat)
    return mat


def foil_material():
    """The foil's semi-transparent blue."""
    return material(FOIL_MATERIAL, FOIL_COLOR)


class MirrorGeometry:
    """World-space triangles of an evaluated mesh, unwelded: 3 vertices and 3 corner normals per triangle."""

    def __init__(self, obj, depsgraph):
        obj_eval = obj.evaluated_get(depsgraph)
        mesh = obj_eval.to_mesh()
        try:
            self.matrix = np.array(obj_eval.matrix_world, dtype=float)
            co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
            mesh.vertices.foreach_get("co", co)
            local = co.reshape(-1, 3).astype(float)
            mesh.calc_loop_triangles()
            nt = len(mesh.loop_triangles)
            tri_v = np.empty(nt * 3, dtype=np.int32)
            tri_l = np.empty(nt * 3, dtype=np.int32)
            poly = np.empty(nt, dtype=np.int32)
            mesh.loop_triangles.foreach_get("vertices", tri_v)
            mesh.loop_triangles.foreach_get("loops", tri_l)
            mesh.loop_triangles.foreach_get("polygon_index", poly)
            corner = getattr(mesh, "corner_normals", None)
            if corner is not None and len(corner) == len(mesh.loops):
                cn = np.empty(len(mesh.loops) * 3, dtype=np.float32)
                corner.foreach_get("vector", cn)
                normals = cn.reshape(-1, 3)[tri_l].astype(float)
            else:  # Blender before 4.1
                vn = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
                mesh.vertices.foreach_get("normal", vn)
                normals = vn.reshape(-1, 3)[tri_v].astype(float)
            self.segment = np.zeros(nt, dtype=np.int64)
            attr = mesh.attributes.get("segment")
            if attr is not None and attr.domain == "FACE" and attr.data_type == "INT":
                seg = np.empty(len(mesh.polygons), dtype=np.int32)
                attr.data.foreach_get("value", seg)
                self.segment = seg[poly].astype(np.int64)
        finally:
            obj_eval.to_mesh_clear()
        self.local_vertices = local
        m3 = self.matrix[:3, :3]
        self.vertices = transform_points(self.matrix, local[tri_v])  # 3F × 3, world
        nw = normals @ np.linalg.inv(m3)  # normals map by the inverse transpose
        self.normals = nw / np.maximum(np.linalg.norm(nw, axis=1, keepdims=True), 1e-300)
        self.faces = np.arange(3 * nt, dtype=np.int64).reshape(-1, 3)
        # Corner normals follow the shading: a curved mesh left flat-shaded is traced as facets.
        self.faceted = faceted_fraction(tri_v, normals)


class JoinedGeometry:
    """Several MirrorGeometry (a mirror and its segments) as one: world triangles, corner normals,
    a segment id per triangle (``segments[i]`` for the i-th part), local to ``matrix``."""

    def __init__(self, parts, segments, matrix):
        parts = list(parts)
        counts = [len(g.vertices) for g in parts]
        offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.matrix = np.asarray(matrix, dtype=float)
        self.vertices = np.concatenate([g.vertices for g in parts])
        self.normals = np.concatenate([g.normals for g in parts])
        self.faces = np.concatenate([g.faces + o for g, o in zip(parts, offsets)])
        self.segment = np.concatenate([np.full(len(g.faces), s, dtype=np.int64) for g, s in zip(parts, segments)])
        self.local_vertices = transform_points(np.linalg.inv(self.matrix), self.vertices)
        n_faces = np.array([len(g.faces) for g in parts], dtype=float)
        self.faceted = float(np.dot([g.faceted for g in parts], n_faces) / max(n_faces.sum(), 1.0))


def frame_selected(context) -> bool:
    """In a window, frame the selection in the 3D viewport the operator was called from (or the
    first one on screen), as View → Frame Selected does. Headless there is nothing to frame."""
    window = getattr(context, "window", None)
    screen = getattr(context, "screen", None)
    if window is None or screen is None:
        return False
    area = context.area if getattr(context, "area", None) is not None and context.area.type == "VIEW_3D" else None
    area = area or next((a for a in screen.areas if a.type == "VIEW_3D"), None)
    region = next((r for r in area.regions if r.type == "WINDOW"), None) if area is not None else None
    if region is None:
        return False
    context.view_layer.update()  # a new object has no bounds until the depsgraph has seen it
    with context.temp_override(window=window, screen=screen, area=area, region=region):
        return bpy.ops.view3d.view_selected(use_all_regions=False) == {"FINISHED"}
