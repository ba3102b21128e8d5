"""Foil presets: the paper's values shipped with the extension, and the user's own.

Shipped presets live in ``presets/foil`` beside this file; user presets are written by
``AddPresetBase`` to Blender's user preset folder ``presets/ffmg/foil``. The menu lists both.
"""

from __future__ import annotations

import dataclasses
import os

import bpy
from bl_operators.presets import AddPresetBase

from ..ffmg_addon.foil.params import FoilParams

PRESET_SUBDIR = "ffmg/foil"
BUNDLED_DIR = os.path.join(os.path.dirname(__file__), "presets", "foil")
PAPER_PRESET = "Paper (Moriya 2025)"


def foil_preset_values():
    # Full paths, no preset_defines: Blender 4.3 built with Python 3.13 (Debian) exec()s the
    # defines into the function's locals, which PEP 667 makes invisible to the eval() of the
    # values (NameError: 'scene'); newer Blender (4.5) passes an explicit namespace.
    return [f"bpy.context.scene.ffmg.{f.name}" for f in dataclasses.fields(FoilParams)]


class FFMG_MT_foil_presets(bpy.types.Menu):
    bl_label = "Foil Presets"
    bl_idname = "FFMG_MT_foil_presets"
    preset_subdir = PRESET_SUBDIR
    preset_operator = "script.execute_preset"

    def draw(self, context):
        self.path_menu(
            [BUNDLED_DIR, *bpy.utils.preset_paths(PRESET_SUBDIR)],
            self.preset_operator,
            props_default={"menu_idname": self.bl_idname},
            filter_ext=lambda ext: ext.lower() == ".py",
        )


class FFMG_OT_add_foil_preset(AddPresetBase, bpy.types.Operator):
    """Save the current foil settings as a preset, or remove one"""

    bl_idname = "ffmg.add_foil_preset"
    bl_label = "Add Foil Preset"
    preset_menu = "FFMG_MT_foil_presets"
    preset_subdir = PRESET_SUBDIR
    preset_values = foil_preset_values()


_classes = (FFMG_MT_foil_presets, FFMG_OT_add_foil_preset)
register, unregister = bpy.utils.register_classes_factory(_classes)
