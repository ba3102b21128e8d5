"""Blender test harness: load the extension and reset the scene around every test.

Two ways to load the extension, chosen by FFMG_TEST_MODE:

- ``source`` (default): the repository itself, imported as the package ``ffmg``.
- ``installed``: the built zip (FFMG_ZIP) installed with Blender's own
  ``extensions.package_install_files`` into the ``user_default`` repository, so the tests
  exercise exactly what users install. Run it under a private HOME /
  BLENDER_USER_RESOURCES (the Makefile does).

The same tests run in ``blender -b --python tests/run.py`` and on the bpy module.
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile

import bpy  # noqa: I001  (bpy before mathutils and bmesh)
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MODE = os.environ.get("FFMG_TEST_MODE", "source")


class Extension:
    """The loaded extension: its module name and a way to disable and re-enable it."""

    def __init__(self):
        self.mode = MODE
        if MODE == "installed":
            zip_path = os.environ.get("FFMG_ZIP")
            if not zip_path or not os.path.exists(zip_path):
                raise RuntimeError("FFMG_TEST_MODE=installed needs FFMG_ZIP, the built extension zip")
            result = bpy.ops.extensions.package_install_files(
                filepath=zip_path, repo="user_default", enable_on_install=True
            )
            if result != {"FINISHED"}:
                raise RuntimeError(f"installing {zip_path} failed: {result}")
            self.module_name = "bl_ext.user_default.ffmg"
        elif MODE == "source":
            link_dir = tempfile.mkdtemp(prefix="ffmg-src-")
            os.symlink(ROOT, os.path.join(link_dir, "ffmg"))
            sys.path.insert(0, link_dir)
            self.module_name = "ffmg"
            importlib.import_module("ffmg").register()
        else:
            raise RuntimeError(f"unknown FFMG_TEST_MODE {MODE!r}")

    @property
    def module(self):
        return sys.modules[self.module_name]

    def core(self, name: str):
        """A core submodule as loaded inside the extension, e.g. core('mirrors')."""
        return importlib.import_module(f"{self.module_name}.ffmg_addon.{name}")

    def disable(self):
        if self.mode == "installed":
            bpy.ops.preferences.addon_disable(module=self.module_name)
        else:
            self.module.unregister()

    def enable(self):
        if self.mode == "installed":
            bpy.ops.preferences.addon_enable(module=self.module_name)
        else:
            self.module.register()

    @property
    def enabled(self) -> bool:
        return hasattr(bpy.types.Scene, "ffmg")


@pytest.fixture(scope="session")
def extension():
    ext = Extension()
    yield ext
    # The bpy module deadlocks at interpreter exit while operator classes are still
    # registered; unregistering first lets the test process end.
    if ext.enabled:
        ext.disable()


def _reset():
    # Factory startup file but the current preferences, so the extension stays enabled.
    bpy.ops.wm.read_homefile(use_factory_startup=True, use_empty=True)


@pytest.fixture(autouse=True)
def clean_scene(extension):
    _reset()
    if not extension.enabled:
        extension.enable()
    yield bpy.context.scene
    if not extension.enabled:
        extension.enable()
    _reset()
