"""The core must import and run without Blender: numpy and scipy only."""

import os
import pkgutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_every_core_module_imports_without_blender():
    import ffmg_addon

    names = [m.name for m in pkgutil.walk_packages(ffmg_addon.__path__, "ffmg_addon.")]
    assert len(names) > 5
    code = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        "bad = sorted(m for m in ('bpy', 'mathutils', 'bmesh', 'bpy_extras') if m in sys.modules)\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "", f"core modules pulled in Blender modules: {out.stdout}"


def test_core_sources_never_import_blender_modules():
    offenders = []
    for folder, _, files in os.walk(os.path.join(ROOT, "ffmg_addon")):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                with open(path, encoding="utf-8") as fh:
                    for line in fh:
                        stripped = line.strip()
                        if stripped.startswith(("import bpy", "from bpy", "import mathutils", "import bmesh")):
                            offenders.append(f"{path}: {stripped}")
    assert not offenders
