"""The foil's public API: refusals, callbacks, stopping, history, convergence, snapping and
resuming a saved run."""

import functools
import io

import numpy as np
import pytest

from ffmg_addon.foil import FoilError, FoilParams, FoilState, start, step, wrap
from ffmg_addon.geometry import enclosed, is_closed_manifold, is_consistently_oriented, self_intersections

# These are tests of the paper's foil (edge springs), whichever membrane is FoilParams' default.
PaperParams = functools.partial(FoilParams, membrane="EDGE_SPRINGS")

FAST = dict(subdivision_level=1, deformation_max_iterations=25)


def _blob(seed=0, n=300):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * [1.0, 0.6, 0.4]


@pytest.mark.parametrize(
    "points, words",
    [
        (np.zeros((3, 3)), "at least 4"),
        (np.ones((10, 3)), "same position"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]]), "NaN"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.inf, 0, 1]]), "infinite"),
        (np.outer(np.linspace(0, 1, 20), [1.0, 2.0, 3.0]), "line"),
        (np.zeros((5, 2)), "(N, 3)"),
        ([["a", "b", "c"]] * 5, "array"),
    ],
)
def test_bad_clouds_are_refused_clearly(points, words):
    with pytest.raises(FoilError, match=None) as info:
        wrap(points, PaperParams(**FAST))
    assert words in str(info.value)
    assert isinstance(info.value, ValueError)


def test_bad_params_are_refused():
    with pytest.raises(FoilError, match="m_tol"):
        wrap(_blob(), PaperParams(m_tol=-1.0))
    with pytest.raises(FoilError, match="pressure_mode"):
        wrap(_blob(), PaperParams(pressure_mode="SIDEWAYS"))


def test_callback_sees_every_iteration_and_history_matches():
    seen = []
    res = wrap(_blob(), PaperParams(**FAST), on_iteration=lambda k, v, s: seen.append((k, v.shape, s["volume"])))
    assert [k for k, _, _ in seen] == list(range(res.iterations + 1))
    h = res.history
    for key in ("volume", "area", "mean_nn_distance", "max_displacement", "n_fixed"):
        assert len(h[key]) == res.iterations + 1
    nt = PaperParams().test_vertex_count
    for key in ("test_pressure", "test_elastic", "test_total", "test_displacement"):
        assert h[key].shape == (res.iterations + 1, nt, 3)
    assert h["volume"][-1] < h["volume"][0]  # it contracts
    assert h["volume"][-1] == pytest.approx(seen[-1][2])
    assert np.all(np.diff(h["n_fixed"]) >= 0)  # fixed vertices stay fixed


def test_callback_false_stops_cleanly():
    res = wrap(_blob(), PaperParams(**FAST), on_iteration=lambda k, v, s: k < 4)
    assert res.stopped and res.iterations == 4
    assert is_closed_manifold(res.faces)


def test_convergence_stops_before_the_limit():
    p = PaperParams(subdivision_level=1, deformation_max_iterations=500, deformation_tolerance=1e-3)
    res = wrap(_blob(1), p)
    assert res.converged and res.iterations < 500
    assert res.history["max_displacement"][-1] < 1e-3
    # never before the pressure ramp is complete
    assert res.iterations >= int(np.ceil(1 / p.pressure_increment))


def test_snapping_claims_each_point_once_and_fixes_vertices():
    res = wrap(_blob(2, 600), PaperParams(subdivision_level=2, deformation_max_iterations=60))
    st = res.state
    ids = st.point_id[st.fixed]
    # snapping fixed at least ten vertices beyond those fixed at the start (hull vertices on points)
    assert st.fixed.sum() >= res.history["n_fixed"][0] + 10
    assert len(np.unique(ids)) == len(ids)
    # fixed vertices sit exactly on their points
    from ffmg_addon.foil.mesh import unique_points

    q = unique_points((_blob(2, 600) - st.centre) / st.half)
    assert np.allclose(st.vertices[st.fixed], q[ids])
    assert res.history["n_fixed"][-1] > res.history["n_fixed"][0]


def test_no_snapping_keeps_only_hull_vertices_fixed():
    res = wrap(_blob(2), PaperParams(apply_snapping=False, **FAST))
    assert res.history["n_fixed"][-1] == res.history["n_fixed"][0]


def _saved_and_loaded(state):
    """The state written to an .npz file and read back."""
    buf = io.BytesIO()
    np.savez(buf, **state.to_dict())
    buf.seek(0)
    with np.load(buf) as z:
        return FoilState.from_dict(dict(z))


def test_resume_from_saved_state():
    pts = _blob(3)
    p = PaperParams(**FAST)
    st = start(pts, p)
    step(st, pts, p, n=5)
    st2 = _saved_and_loaded(st)
    assert st2.iteration == 5 and np.array_equal(st2.vertices, st.vertices)
    hist = []
    step(st2, pts, p, n=7, history=hist)
    assert st2.iteration == 12 and len(hist) == 7
    v = st2.to_cloud()
    assert enclosed(v, st2.faces, pts).all()
    assert is_closed_manifold(st2.faces) and is_consistently_oriented(st2.faces)
    assert len(self_intersections(v, st2.faces)) == 0
    with pytest.raises(FoilError, match="started on a cloud"):
        step(st2, pts[:-1], p, n=1)


@pytest.mark.parametrize(
    "settings",
    [{}, {"time_stepping": "EXPLICIT"}, {"pressure_mode": "NORM"}, {"pressure_mode": "LOCAL_COM"}],
    ids=["implicit", "explicit", "norm", "local_com"],
)
def test_a_resumed_run_takes_the_uninterrupted_steps(bench_clouds, settings):
    """Stopped, saved, loaded and stepped on (with the cloud passed anew, as Blender's Step Foil
    does), the foil is bit for bit the one an uninterrupted run makes: the star guard's motion
    (reversal damping, halvings, the implicit solve's first guess, local centres) is saved with
    the state. 23 iterations pass four contact refinements, the split after 11 falls between."""
    pts = bench_clouds.star(600, 2)
    p = PaperParams(subdivision_level=2, deformation_max_iterations=40, **settings)
    whole = start(pts, p)
    step(whole, pts, p, n=23)
    part = start(pts, p)
    step(part, pts, p, n=11)
    assert part.motion  # something to keep
    resumed = _saved_and_loaded(part)
    step(resumed, pts.copy(), p, n=12)
    assert resumed.iteration == whole.iteration == 23
    assert len(whole.vertices) > len(part.vertices)  # refined after the split
    np.testing.assert_array_equal(resumed.faces, whole.faces)
    np.testing.assert_array_equal(resumed.vertices, whole.vertices)
    np.testing.assert_array_equal(resumed.fixed, whole.fixed)
    np.testing.assert_array_equal(resumed.rest, whole.rest)


def test_a_saved_state_does_not_change_with_the_run_after_it():
    pts = _blob(3)
    p = PaperParams(**FAST)
    st = start(pts, p)
    step(st, pts, p, n=5)
    saved = st.to_dict()
    kept = {k: np.array(v) for k, v in saved.items()}
    step(st, pts, p, n=5)
    for k, v in saved.items():
        np.testing.assert_array_equal(v, kept[k], err_msg=k)


def test_dt_above_cfl_is_clamped_with_a_warning():
    res = wrap(_blob(4), PaperParams(stiffness=50.0, dt=5.0, time_stepping="EXPLICIT", **FAST))
    assert any("CFL" in w for w in res.warnings)
    assert np.isfinite(res.vertices).all()
    assert enclosed(res.vertices, res.faces, _blob(4)).all()


def test_implicit_step_needs_no_clamp_at_dt_above_cfl():
    res = wrap(_blob(4), PaperParams(stiffness=50.0, dt=5.0, time_stepping="IMPLICIT", **FAST))
    assert not any("CFL" in w for w in res.warnings)
    assert np.isfinite(res.vertices).all()
    assert enclosed(res.vertices, res.faces, _blob(4)).all()
    assert res.history["volume"][-1] < 0.95 * res.history["volume"][0]


def test_unknown_time_stepping_is_refused():
    with pytest.raises(FoilError, match="time_stepping"):
        wrap(_blob(), PaperParams(time_stepping="RUNGE_KUTTA"))


@pytest.mark.parametrize("mode", ["NORM", "GLOBAL_COM", "LOCAL_COM"])
def test_pressure_modes_contract(mode):
    res = wrap(_blob(5), PaperParams(pressure_mode=mode, **FAST))
    assert res.history["volume"][-1] < 0.95 * res.history["volume"][0]


def test_adaptive_time_step_runs():
    res = wrap(_blob(6), PaperParams(adaptive_time_step=True, **FAST))
    assert res.history["volume"][-1] < res.history["volume"][0]
