"""A remeshed foil's iterations as frames: one mesh per iteration, shown by Geometry Nodes.

The tension foil is remeshed every iteration, so its iterations share no topology and cannot
be shape keys of one mesh (the paper's foil keeps one mesh: ``frames``). Each iteration k is a
mesh of its own, on a hidden object "<prefix> 000k" in the child collection "<foil> Iterations"
(excluded from the view layers, so it neither draws nor renders by itself). The foil object
keeps ONE mesh, the last iteration's (so Edit Mode, Step Foil and Validate Foil read the final
surface), and a Geometry Nodes modifier, "FFMG Iterations", that replaces it by the iteration
of the current frame:

    Collection Info (the iterations, separate children) → keep the instance whose index is
    clamp(frame − frame_start, 0, count − 1) → Realize Instances

so the viewport's playback and every render (Workbench, Cycles, headless, Render Video) show
iteration k at frame ``frame_start + k``, before the first frame iteration 0 and after the last
the result, as the paper's shape-keyed foils do. Collection Info orders its children by name;
the names are zero-padded and share a prefix fixed when the foil is made (stored on the foil),
so the order is the iterations' even after the foil is renamed. All of it is ordinary Blender
data (objects, meshes, a collection and a node group, pointed to from the foil), so it is saved
with the .blend and undone with the rest. The modifier is off in Edit Mode: there the mesh being
edited, the last iteration, is what is drawn.

Node and socket names were checked on bpy 4.2, 4.5, 5.0 and 5.3; inputs are found by name
where the names are the same in all of them and by index for the Math nodes.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..blender_io import foil_material, mesh_from_arrays, triangles_of, vertices_of

MODIFIER = "FFMG Iterations"
COLLECTION_KEY = "ffmg_iterations_collection"  # the foil's pointer to its iterations' collection
PREFIX_KEY = "ffmg_iteration_prefix"  # the name prefix of its iteration objects
INDEX_KEY = "ffmg_iteration"  # on each iteration object: its iteration
FRAME_START_NODE = "FFMG frame start"
DIGITS = 6  # iterations are at most 100,000 (FoilParams.deformation_max_iterations)


def is_remeshed(obj) -> bool:
    """Whether ``obj`` is a foil whose iterations are meshes of their own (this module's)."""
    return obj is not None and isinstance(obj.get(COLLECTION_KEY), bpy.types.Collection)


def collection_of(foil) -> bpy.types.Collection:
    return foil[COLLECTION_KEY]


def objects(foil) -> list:
    """The iteration objects, in iteration order."""
    found = [o for o in collection_of(foil).objects if INDEX_KEY in o]
    return sorted(found, key=lambda o: int(o[INDEX_KEY]))


def count(foil) -> int:
    return len(objects(foil))


def iteration_mesh(foil, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(vertices V×3 float64, triangles F×3) of iteration k, in the foil's object space."""
    mesh = objects(foil)[k].data
    return vertices_of(mesh), triangles_of(mesh)


def _exclude(collection, scene) -> None:
    """Keep the iterations' collection out of every view layer: they draw and render only
    through the foil's modifier."""

    def find(layer_collection):
        if layer_collection.collection == collection:
            return layer_collection
        for child in layer_collection.children:
            hit = find(child)
            if hit is not None:
                return hit
        return None

    for view_layer in scene.view_layers:
        lc = find(view_layer.layer_collection)
        if lc is not None:
            lc.exclude = True


def _math(group, operation, a, b, name=None):
    node = group.nodes.new("ShaderNodeMath")
    node.operation = operation
    if name:
        node.name = node.label = name
    for i, x in enumerate((a, b)):
        if isinstance(x, (int, float)):
            node.inputs[i].default_value = float(x)
        else:
            group.links.new(x, node.inputs[i])
    return node.outputs[0]


def _node_group(name: str, collection, frame_start: int):
    """Collection Info → delete every instance but the frame's → Realize Instances."""
    group = bpy.data.node_groups.new(name, "GeometryNodeTree")
    group.interface.new_socket(name="Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    group.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = group.nodes, group.links
    gout = nodes.new("NodeGroupOutput")
    nodes.new("NodeGroupInput")  # the foil's own mesh is not used: the frame's iteration replaces it
    info = nodes.new("GeometryNodeCollectionInfo")
    info.transform_space = "ORIGINAL"  # the iterations' own coordinates, in the foil's space
    info.inputs["Collection"].default_value = collection
    info.inputs["Separate Children"].default_value = True
    info.inputs["Reset Children"].default_value = True
    instances = info.outputs[0]
    time = nodes.new("GeometryNodeInputSceneTime")
    size = nodes.new("GeometryNodeAttributeDomainSize")
    size.component = "INSTANCES"
    links.new(instances, size.inputs[0])
    k = _math(group, "SUBTRACT", time.outputs["Frame"], float(frame_start), name=FRAME_START_NODE)
    k = _math(group, "MAXIMUM", k, 0.0)
    k = _math(group, "MINIMUM", k, _math(group, "SUBTRACT", size.outputs["Instance Count"], 1.0))
    k = _math(group, "ROUND", k, 0.0)  # a subframe (motion blur) shows the nearest iteration
    index = nodes.new("GeometryNodeInputIndex")
    other = _math(
        group, "GREATER_THAN", _math(group, "ABSOLUTE", _math(group, "SUBTRACT", index.outputs[0], k), 0.0), 0.5
    )
    delete = nodes.new("GeometryNodeDeleteGeometry")
    delete.domain = "INSTANCE"
    links.new(instances, delete.inputs["Geometry"])
    links.new(other, delete.inputs["Selection"])
    realize = nodes.new("GeometryNodeRealizeInstances")
    links.new(delete.outputs[0], realize.inputs[0])
    links.new(realize.outputs[0], gout.inputs[0])
    return group


def setup(foil, scene, frame_start: int) -> None:
    """Give a new foil its iterations' collection (a child of the foil's first collection) and
    the modifier that shows them."""
    parent = foil.users_collection[0] if foil.users_collection else scene.collection
    collection = bpy.data.collections.new(f"{foil.name} Iterations")
    parent.children.link(collection)
    _exclude(collection, scene)
    foil[COLLECTION_KEY] = collection
    foil[PREFIX_KEY] = f"{foil.name} It"
    mod = foil.modifiers.new(MODIFIER, "NODES")
    mod.node_group = _node_group(f"{foil.name} Iterations", collection, frame_start)
    mod.show_in_editmode = False  # in Edit Mode the mesh being edited (the last iteration) is drawn


def _name(foil, k: int) -> str:
    return f"{foil[PREFIX_KEY]} {k:0{DIGITS}d}"


def add(foil, first: int, meshes) -> None:
    """Iterations ``first``, ``first`` + 1, … from ``meshes`` [(vertices V×3, triangles F×3), …]
    in the foil's object space."""
    collection = collection_of(foil)
    materials = list(foil.data.materials) or [foil_material()]
    for i, (vertices, faces) in enumerate(meshes):
        k = first + i
        mesh = mesh_from_arrays(_name(foil, k), vertices, faces)
        for mat in materials:
            mesh.materials.append(mat)
        obj = bpy.data.objects.new(_name(foil, k), mesh)
        obj[INDEX_KEY] = k
        obj.hide_select = True
        collection.objects.link(obj)


def replace(foil, k: int, vertices, faces) -> None:
    """Iteration k's mesh becomes (vertices, faces): the user's edit of the last iteration."""
    obj = objects(foil)[k]
    old = obj.data
    mesh = mesh_from_arrays(old.name, vertices, faces)
    for mat in old.materials:
        mesh.materials.append(mat)
    obj.data = mesh
    name = old.name
    bpy.data.meshes.remove(old)
    mesh.name = name


def set_mesh(obj, vertices, faces) -> None:
    """Replace ``obj``'s mesh by (vertices, faces), keeping its name and materials (the foil's
    own mesh is the last iteration's)."""
    old = obj.data
    mesh = mesh_from_arrays(old.name, vertices, faces)
    for mat in old.materials:
        mesh.materials.append(mat)
    for user in [o for o in bpy.data.objects if o.data == old]:
        user.data = mesh
    name = old.name
    if old.users == 0:
        bpy.data.meshes.remove(old)
    mesh.name = name


def set_frame_start(foil, frame_start: int) -> None:
    mod = foil.modifiers.get(MODIFIER)
    if mod is not None and mod.node_group is not None:
        node = mod.node_group.nodes.get(FRAME_START_NODE)
        if node is not None:
            node.inputs[1].default_value = float(frame_start)
