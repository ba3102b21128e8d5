"""``wrap`` for either membrane: ``FoilParams.membrane`` chooses the paper's edge springs
(``run``) or the tension foil (``tension``), behind one contract.

The result has ``.vertices``, ``.faces`` and ``.iterations`` either way, and ``on_iteration(k,
vertices, stats)`` is called for k = 0 and after every iteration. The tension foil is remeshed
every iteration, so its stats carry that iteration's triangles as ``stats["faces"]`` (the
paper's foil keeps its faces, apart from contact refinement's splits: ``state.faces`` holds
them, and the iteration's ``stats["split_parents"]`` each new vertex's parent edge).
"""

from __future__ import annotations

from collections.abc import Callable

from . import run, tension
from .params import FoilParams, tension_params


def wrap(points, params: FoilParams | None = None, on_iteration: Callable | None = None, test_vertices=None):
    """Wrap a point cloud with the membrane ``params.membrane`` (see the module's docstring)."""
    params = FoilParams() if params is None else params
    if params.membrane != "TENSION":
        return run.wrap(points, params, on_iteration=on_iteration, test_vertices=test_vertices)
    callback = None
    if on_iteration is not None:

        def callback(k, vertices, faces, stats):
            return on_iteration(k, vertices, {**stats, "faces": faces})

    return tension.wrap(points, tension_params(params), callback)


__all__ = ["wrap"]
