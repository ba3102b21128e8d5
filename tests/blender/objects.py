"""Objects the Blender tests make over and over."""

from __future__ import annotations

import bpy
import numpy as np


def cloud(scene, points, name="Cloud"):
    """A vertices-only mesh object of ``points`` (N×3), linked to the scene and made active."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(points))
    mesh.vertices.foreach_set("co", np.asarray(points, dtype=np.float32).ravel())
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    return obj
