# SPDX-License-Identifier: GPL-3.0-or-later
"""FFMG Focal Body: mirrors, ray tracing, focal-body clouds and the flexible foil.

This module only registers and unregisters; the science lives in ``ffmg_addon``,
the Blender glue in ``settings``
(beneath both), ``blender_io``, ``operators`` and ``panels``.
"""

from . import operators, panels, settings

# The settings first: panels draw them, operators read them.
_modules = (settings, panels, operators)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
