"""Blender operators: read settings, call the core, write Blender data, report.

Modules follow the data flow: mirror → rays → grid → cloud → foil → frames → video.
"""

from . import align, detector, diagnostics, foil_run, mirror, playback, rays, render, segments, sources, validate, wave

_modules = [mirror, segments, sources, rays, wave, detector, align, foil_run, playback, validate, diagnostics, render]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
