"""Sidebar UI (the FFMG tab). The scene settings it draws live beneath it, in ``settings``."""

from . import foil, mirror, presets, rays, rays_details, render, wave

# Presets before the Foil panel that uses its menu.
_modules = (presets, mirror, rays, rays_details, wave, foil, render)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
