"""Blender operators: read settings, call the core, write Blender data, report.

Modules follow the data flow: mirror → rays → grid → cloud → foil → frames → video.
"""

from . import detector, mirror, rays, segments, sources

_modules = [mirror, segments, sources, rays, detector]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
