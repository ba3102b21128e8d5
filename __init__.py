# SPDX-License-Identifier: GPL-3.0-or-later
"""FFMG Focal Body: mirrors, ray tracing, focal-body clouds and the flexible foil.

This module only registers and unregisters; the science lives in ``ffmg_addon``, the Blender
glue in ``settings`` (beneath both), ``blender_io``, ``operators`` and ``panels``.

From the bpy module (Blender as a Python module, as in the project's ``.venv``), ``import ffmg;
ffmg.register()`` is all a script needs: register also unregisters at interpreter exit, which
the bpy module needs (it hangs on exit while operators are registered).
"""

import atexit

from . import operators, panels, settings

# The settings first: panels draw them, operators read them.
_modules = (settings, panels, operators)
_registered = False
_exit_hook = False


def register():
    global _registered, _exit_hook
    for module in _modules:
        module.register()
    _registered = True
    if not _exit_hook:
        atexit.register(_unregister_at_exit)
        _exit_hook = True


def unregister():
    global _registered
    for module in reversed(_modules):
        module.unregister()
    _registered = False


def _unregister_at_exit():
    if _registered:
        unregister()
