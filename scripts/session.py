"""Load the extension from this source tree into the bpy module, for headless scripts.

    from session import extension_from_source
    with extension_from_source() as ffmg: ...

The package is imported as ``ffmg`` through a symlink, registered, and unregistered on
exit: the bpy module deadlocks at interpreter exit while operators are registered.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import shutil
import sys
import tempfile

import bpy  # noqa: F401  (bpy before mathutils and bmesh)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@contextlib.contextmanager
def extension_from_source():
    link_dir = tempfile.mkdtemp(prefix="ffmg-src-")
    os.symlink(ROOT, os.path.join(link_dir, "ffmg"))
    sys.path.insert(0, link_dir)
    module = importlib.import_module("ffmg")
    module.register()
    try:
        yield module
    finally:
        module.unregister()
        sys.path.remove(link_dir)
        shutil.rmtree(link_dir, ignore_errors=True)
