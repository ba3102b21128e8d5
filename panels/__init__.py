"""Sidebar UI (the FFMG tab) and the scene settings it draws."""

from . import foil, mirror, presets, rays, rays_details, render, settings

# Settings first: panels draw scene.ffmg; presets before the Foil panel that uses its menu.
_modules = (settings, presets, mirror, rays, rays_details, foil, render)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
