"""Smoke test of the foil API: wrap runs, returns the contract's fields, keeps the invariants."""

import functools

import numpy as np

from ffmg_addon.foil import FoilParams, wrap
from ffmg_addon.geometry import enclosed, is_closed_manifold, is_consistently_oriented, self_intersections

# These are tests of the paper's foil (edge springs), whichever membrane is FoilParams' default.
PaperParams = functools.partial(FoilParams, membrane="EDGE_SPRINGS")


def test_wrap_blob_contract():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(400, 3)) * [1.0, 2.0, 0.5] + [3.0, -1.0, 2.0]
    res = wrap(pts, PaperParams(subdivision_level=1, deformation_max_iterations=30))
    assert res.vertices.shape[1] == 3 and res.faces.shape[1] == 3
    assert res.iterations == len(res.history["volume"]) - 1
    assert is_closed_manifold(res.faces) and is_consistently_oriented(res.faces)
    assert enclosed(res.vertices, res.faces, pts).all()
    assert len(self_intersections(res.vertices, res.faces)) == 0
