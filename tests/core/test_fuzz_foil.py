"""Fuzzing the foil with generated clouds: the three guarantees, or a clean refusal.

Hypothesis draws random and degenerate clouds (duplicates, near-collinear and near-coplanar
sets, wildly scaled axes, clusters, tiny clouds). For each, ``wrap`` must either raise
``FoilError`` (a ValueError with a message) or return a foil that encloses every point, is a
closed oriented 2-manifold and has no intersecting non-adjacent faces. The checks use the
geometry package's winding number and triangle tests, independent of the foil's own guards.
Seeded (derandomized) and bounded: a few dozen small clouds, low subdivision, few iterations.
"""

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ffmg_addon.foil import FoilError, FoilParams, wrap
from ffmg_addon.geometry import crossing_face_pairs, enclosed, is_closed_manifold, is_consistently_oriented

# These are tests of the paper's foil (edge springs), whichever membrane is FoilParams' default.
PaperParams = functools.partial(FoilParams, membrane="EDGE_SPRINGS")

FAST = PaperParams(subdivision_level=1, deformation_max_iterations=12)


# Kinds of cloud that are plainly three-dimensional: the foil must wrap them, never refuse.
MUST_WRAP = {"blob", "scaled", "clusters"}


def _check(points, params=FAST, must_wrap=False):
    try:
        result = wrap(points, params)
    except FoilError as err:
        assert not must_wrap, f"a plainly 3D cloud was refused: {err}"
        assert len(str(err)) > 10
        return None
    v, f = np.asarray(result.vertices), np.asarray(result.faces)
    assert np.isfinite(v).all()
    # Enclosure and intersection are affine-invariant: check in the cloud's box mapped to
    # [-1, 1]³ (the paper's normalisation), so wildly scaled axes do not distort tolerances;
    # a (nearly) flat axis is scaled no more than a thousandth of the widest one.
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, 1e-3 * (hi - lo).max())
    span = np.where(span > 0, span, 1.0)
    v, points = 2 * (v - lo) / span - 1, 2 * (points - lo) / span - 1
    assert is_closed_manifold(f), "the foil is not a closed 2-manifold"
    assert is_consistently_oriented(f), "the foil is not consistently oriented"
    assert len(crossing_face_pairs(v, f)) == 0, "the foil intersects itself"
    inside = enclosed(v, f, points, on_surface_tol=1e-7)
    assert inside.all(), f"{(~inside).sum()} of {len(points)} points outside"
    return result


@st.composite
def clouds(draw):
    kind = draw(st.sampled_from(["blob", "duplicates", "near-flat", "near-line", "scaled", "clusters", "tiny"]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(8, 120))
    if kind == "blob":
        p = rng.normal(size=(n, 3))
    elif kind == "duplicates":
        base = rng.normal(size=(max(4, n // 4), 3))
        p = base[rng.integers(0, len(base), size=n)]
    elif kind == "near-flat":
        p = rng.uniform(-1, 1, size=(n, 3)) * [1.0, 1.0, draw(st.sampled_from([0.0, 1e-9, 1e-4, 1e-2]))]
    elif kind == "near-line":
        t = rng.uniform(-1, 1, size=(n, 1))
        p = t * [1.0, 0.5, 0.2] + rng.normal(size=(n, 3)) * draw(st.sampled_from([1e-6, 1e-3, 1e-1]))
    elif kind == "scaled":
        p = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 4, size=3) + rng.uniform(-1e3, 1e3, size=3)
    elif kind == "clusters":
        centres = rng.uniform(-5, 5, size=(3, 3))
        p = centres[rng.integers(0, 3, size=n)] + 0.05 * rng.normal(size=(n, 3))
    else:
        p = rng.normal(size=(draw(st.integers(1, 6)), 3))
    return kind, p


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(clouds())
def test_random_and_degenerate_clouds_keep_the_guarantees_or_are_refused(cloud):
    kind, points = cloud
    _check(points, must_wrap=kind in MUST_WRAP and len(points) >= 8)


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.zeros((3, 3)), np.full((10, 3), np.nan), np.ones((20, 3))])
def test_impossible_clouds_are_refused(bad):
    with pytest.raises(FoilError):
        wrap(bad, FAST)


def test_non_finite_points_are_refused():
    p = np.random.default_rng(1).normal(size=(30, 3))
    p[4, 1] = np.inf
    with pytest.raises(FoilError, match="(?i)finite|nan|inf"):
        wrap(p, FAST)


def _extreme(draw, lo, hi, log=False):
    """A value in [lo, hi], often at an end (the limits are where absurd settings land)."""
    end = draw(st.sampled_from(["lo", "hi", "inside"]))
    if end == "lo":
        return lo
    if end == "hi":
        return hi
    if log:
        return float(10.0 ** draw(st.floats(np.log10(lo), np.log10(hi))))
    return draw(st.floats(lo, hi))


@st.composite
def foil_settings(draw):
    """Settings anywhere inside their hard limits, both time-stepping schemes, both guards and
    every pressure mode, on a small foil."""
    return PaperParams(
        subdivision_level=1,
        deformation_max_iterations=draw(st.integers(1, 10)),
        time_stepping=draw(st.sampled_from(["IMPLICIT", "EXPLICIT"])),
        pressure_mode=draw(st.sampled_from(["GLOBAL_COM", "NORM", "LOCAL_COM"])),
        guard=draw(st.sampled_from(["STAR", "GENERAL"])),
        adaptive_time_step=draw(st.booleans()),
        tension_only=draw(st.booleans()),
        dt=_extreme(draw, 1e-6, 10.0, log=True),
        stiffness=_extreme(draw, 0.0, 100.0),
        strain_factor=_extreme(draw, 0.0, 1000.0),
        max_strain=_extreme(draw, 0.0, 100.0),
        pressure_scaling_factor=_extreme(draw, 0.0, 10000.0),
        pressure_increment=_extreme(draw, 0.0, 1.0),
        m_tol=_extreme(draw, 1e-6, 1.0, log=True),
        smoothing_tol=_extreme(draw, 0.0, 1.0),
        damping_factor=_extreme(draw, 0.0, 1.0),
        snapping_tolerance=_extreme(draw, 1e-6, 1.0, log=True),
    )


@settings(max_examples=80, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(foil_settings(), st.integers(0, 3))
def test_settings_anywhere_in_their_limits_keep_the_guarantees_or_are_refused(params, seed):
    """Whatever a user dials in within the sliders' hard limits, the foil stays finite and keeps
    its three guarantees (or the run is refused with a message): stiff or limp edges, tiny or
    huge steps, either time-stepping scheme, either guard."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(60, 3)) * [1.0, 0.6, 0.3]
    points[:15, 2] -= np.abs(points[:15, 0])  # a dent to move into
    _check(points, params)
