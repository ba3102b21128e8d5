"""The FFMG core: numpy and scipy only, never bpy.

Data flows mirror → rays → grid → cloud → foil: ``mirrors`` (exact surfaces and their
meshes), ``optics`` (sources, tracing, density grid, detector), ``foil`` (FFMG) and
``geometry`` (winding numbers, intersection tests, the invariants a wrap must keep).
"""
