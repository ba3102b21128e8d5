"""Write the shipped foil preset "Paper (Moriya 2025)" from FoilParams' defaults, with the
paper's membrane (edge springs) whatever the default membrane is.

    python scripts/make_presets.py

The defaults are the paper's Results-section values; tests check both the defaults and
this file against the paper.
"""

import dataclasses
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from ffmg_addon.foil.params import FoilParams  # noqa: E402

PRESET = os.path.join(ROOT, "panels", "presets", "foil", "Paper (Moriya 2025).py")


def preset_text(params: FoilParams) -> str:
    lines = ["import bpy", "scene = bpy.context.scene", ""]
    lines += [f"scene.ffmg.{f.name} = {getattr(params, f.name)!r}" for f in dataclasses.fields(params)]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    os.makedirs(os.path.dirname(PRESET), exist_ok=True)
    with open(PRESET, "w", encoding="utf-8") as fh:
        fh.write(preset_text(FoilParams(membrane="EDGE_SPRINGS")))
    print(f"wrote {os.path.relpath(PRESET, ROOT)}")
