"""The FFMG run: start (Steps 1–2), step (Steps 3–4, guarded), wrap (both, with history).

Guarantees, at every iteration (see collision.py for the argument):

1. every cloud point stays inside the foil or on it (a face never sweeps across a point);
2. the foil stays a closed, consistently oriented 2-manifold (only vertices move; refinement
   is conforming);
3. no two faces that share no vertex intersect (their vertices' motions stay below the gap).

The state is plain numpy arrays (``FoilState.to_dict`` / ``FoilState.from_dict``), so a run can
be saved and resumed. Budgets and trees are caches rebuilt on demand.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.curvature import corner_angles
from ..geometry.topology import Topology
from ..params import validate
from . import collision, edited, forces, implicit, mesh, selfguard, star
from .mesh import FoilError
from .params import FoilParams

# Safety skin (normalised units): faces keep at least this clearance from foreign points and
# from faces they share no vertex with, so floating-point noise can never decide a crossing.
SKIN = 1e-6
# Largest turn of a face normal accepted in one iteration (cosine); larger turns halve the step.
MAX_TURN_COS = 0.5
# Smallest face area accepted after a step (normalised units²).
MIN_FACE_AREA = 1e-12
# Budget cap as a multiple of m_tol: a face's budget never promises more than this.
BUDGET_CAP_STEPS = 3.0
# Pair-list radius L as a multiple of m_tol: face pairs farther apart are not listed. A face's
# rows are rebuilt before its motion relative to its neighbourhood (the smaller of its own
# largest vertex move and the spread of the displacements in the cells around it) adds up to
# L/2; L/2 > m_tol, so a freshly rebuilt face can always take a step.
PAIR_RADIUS_STEPS = 3.0
# Star guard snapping: distances to cloud points are looked up this many tolerances ahead.
SNAP_LOOKAHEAD = 4.0
# Star guard snapping: a vertex whose snap the guard refused k times in a row waits
# 2^(k-1) - 1 iterations before it tries again, at most 2^SNAP_BACKOFF - 1. On the 10^4-point
# star, 99.4% of 201k snap trials in 200 iterations were refused, the same few hundred vertices
# each iteration (late in the run 760 an iteration, none accepted).
SNAP_BACKOFF = 4
# Contact refinement runs every this many iterations.
REFINE_EVERY = 5
# Star guard: fewer edges than this to split wait for the next refinement (a split rebuilds the
# guard, about the cost of an iteration, and a handful of edges change nothing visible).
MIN_SPLITS = 16
# The star guard's retry: how far a vertex's direction from c may turn, as a fraction of the
# smallest corner angle of its faces (below ½, see _across_ray_limited)
ACROSS_FRACTION = 0.4
# The iteration state in _Work that decides the next steps, kept in FoilState.motion (and saved
# with it as "motion_<name>"): each vertex's last step and its reversal damping (_damp_reversals),
# the halvings its last move started with and needed (_start_halvings), its refused snaps and
# their wait (_snap_star), the implicit solve's last solution (the next solve's first guess),
# and LOCAL_COM's local centres with their age. Name -> dtype. The
# general guard's point budgets and pair lists are not kept: a resumed run under it rebuilds
# them, keeping every promise, and its steps may differ from an uninterrupted run's.
MOTION = {
    "last_move": np.float64,
    "damping": np.float64,
    "accepted": np.int64,
    "started": np.int64,
    "solver_guess": np.float64,
    "local_centres": np.float64,
    "local_age": np.int64,
    "snap_refusals": np.int64,
    "snap_wait": np.int64,
}
MOTION_PREFIX = "motion_"
# The arrays of MOTION held in _Work under their own names (the solve's guess is the stepper's,
# local_age a number)
MOTION_IN_WORK = tuple(name for name in MOTION if name not in ("solver_guess", "local_age"))


@dataclass
class FoilState:
    """Everything needed to continue a run, as plain arrays (normalised coordinates)."""

    vertices: np.ndarray  # V×3, normalised
    faces: np.ndarray  # F×3, outward
    fixed: np.ndarray  # V bool
    point_id: np.ndarray  # V int, cloud point (in the merged, normalised cloud) or -1
    rest: np.ndarray  # E rest lengths, aligned with mesh.edge_topology(faces)
    iteration: int
    ramp: float  # current pressure ramp fraction in [0, 1]
    centre: np.ndarray  # 3, normalisation: cloud = normalised * half + centre
    half: np.ndarray  # 3
    n_points: int  # size of the original cloud (a sanity check on resume)
    flat: bool = False
    converged: bool = False
    initial_vertices: int = 0
    test_vertices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    warnings: list = field(default_factory=list)
    # How the foil was moving, so a resumed run (after saving, or when Blender's Step Foil builds
    # the work afresh) takes the very steps an uninterrupted run takes: name -> array, see MOTION.
    motion: dict = field(default_factory=dict)
    _cache: object = field(default=None, repr=False, compare=False)

    def to_cloud(self, x: np.ndarray | None = None) -> np.ndarray:
        x = self.vertices if x is None else x
        return x * self.half + self.centre

    def to_dict(self) -> dict:
        """Plain numpy arrays / numbers / strings (np.savez-able): a snapshot, the arrays copied
        (the run goes on changing its own in place)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if not f.name.startswith("_")}
        d = {k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in d.items()}
        d["warnings"] = np.array(self.warnings, dtype=str)
        for name, value in d.pop("motion").items():
            d[MOTION_PREFIX + name] = np.array(value)
        for k in ("iteration", "ramp", "n_points", "flat", "converged", "initial_vertices"):
            d[k] = np.asarray(d[k])
        return d

    @classmethod
    def from_dict(cls, d) -> FoilState:
        g = {k: np.asarray(d[k]) for k in d}
        return cls(
            vertices=g["vertices"].astype(np.float64),
            faces=g["faces"].astype(np.int64),
            fixed=g["fixed"].astype(bool),
            point_id=g["point_id"].astype(np.int64),
            rest=g["rest"].astype(np.float64),
            iteration=int(g["iteration"]),
            ramp=float(g["ramp"]),
            centre=g["centre"].astype(np.float64),
            half=g["half"].astype(np.float64),
            n_points=int(g["n_points"]),
            flat=bool(g.get("flat", False)),
            converged=bool(g.get("converged", False)),
            initial_vertices=int(g.get("initial_vertices", len(g["vertices"]))),
            test_vertices=g.get("test_vertices", np.zeros(0)).astype(np.int64),
            warnings=[str(w) for w in g.get("warnings", [])],
            motion={
                name: g[MOTION_PREFIX + name].astype(dtype)
                for name, dtype in MOTION.items()
                if MOTION_PREFIX + name in g
            },
        )


@dataclass
class FoilResult:
    vertices: np.ndarray  # V×3 in the cloud's coordinates
    faces: np.ndarray
    iterations: int
    history: dict  # name -> array over iterations 0..iterations
    warnings: list
    state: FoilState
    converged: bool
    stopped: bool  # the callback asked to stop


# --------------------------------------------------------------------------- helpers


def _check_params(params: FoilParams) -> None:
    problems = validate(params)
    if problems:
        raise FoilError("Invalid foil settings: " + "; ".join(problems))


def _normalised_cloud(points, state_or_none=None):
    p = mesh.check_points(points)
    if state_or_none is None:
        centre, half = mesh.normalisation(p)
    else:
        centre, half = state_or_none.centre, state_or_none.half
    q = mesh.unique_points((p - centre) / half)
    return p, q, centre, half


class _Work:
    """Topology, trees and budgets for one state (rebuilt when the topology changes)."""

    def __init__(self, state: FoilState, q: np.ndarray, params: FoilParams):
        self.q = q
        self.tree = cKDTree(q)
        self.claimed = np.zeros(len(q), dtype=bool)
        pid = state.point_id
        self.claimed[pid[pid >= 0]] = True
        self.com = q.mean(axis=0)
        self.cap = BUDGET_CAP_STEPS * params.m_tol
        self.pair_radius = self.choose_pair_radius(state, params)
        self.local_centres = None
        self.local_age = 0
        self.star_topology = None  # general guard: the Topology its star test runs on
        self.cloud_tree = None  # the points in the cloud's coordinates (the history's distances)
        self.star = None  # a star.StarGuard when the star guard runs
        self.snap_reach = None  # star guard: per vertex, a lower bound of its distance to a free point
        self.unclaimed_tree = None  # star guard: (cKDTree, point ids) of the points not yet claimed
        self.last_move = None  # star guard: each vertex's last step, and its reversal damping
        self.damping = None
        self.accepted = None  # star guard: per vertex, how many halvings its last move needed,
        self.started = None  # and how many it started with
        self.snap_refusals = None  # star guard: per vertex, its snaps refused in a row, and the
        self.snap_wait = None  # iterations it waits before the next try (SNAP_BACKOFF)
        self.topology(state)

    def topology(self, state: FoilState):
        self.connectivity(state)
        x, f = state.vertices, state.faces
        nv = len(x)
        nf = len(f)
        self.r_point = np.zeros(nf)  # remaining point budget
        self.c_point = np.zeros(nf)  # point clearance at the last refresh
        self.age = np.full(nf, 10**6)
        # face-pair list (a Verlet list): pairs closer than pair_radius, with a distance lower
        # bound and the relative motion accumulated since it was computed
        self.pi = np.zeros(0, dtype=np.int64)
        self.pj = np.zeros(0, dtype=np.int64)
        self.pdist = np.zeros(0)
        self.pacc = np.zeros(0)
        self.travel = np.zeros(nf)  # motion relative to its neighbourhood since its rows were built
        self.built = np.zeros(nf, dtype=bool)
        self.mobility_dirty = True
        self.mobility = np.ones(nv)

    @staticmethod
    def choose_pair_radius(state: FoilState, params: FoilParams) -> float:
        """L = min(3·m_tol, 2·median edge): fine meshes get a small list radius (and a step
        limit of 0.45 L per iteration) so the pair list stays a few dozen faces per face."""
        e, _ = mesh.edge_topology(state.faces, len(state.vertices))
        med = float(np.median(np.linalg.norm(state.vertices[e[:, 1]] - state.vertices[e[:, 0]], axis=1)))
        return min(PAIR_RADIUS_STEPS * params.m_tol, 2.0 * med)

    def connectivity(self, state: FoilState):
        x, f = state.vertices, state.faces
        nv = len(x)
        self.edges, self.face_edge = mesh.edge_topology(f, nv)
        self.S = forces.edge_incidence(self.edges, nv)
        self.T = forces.face_incidence(f, nv)
        self.A = mesh.adjacency(self.edges, nv)
        self.degree = np.asarray(self.A.sum(axis=1)).ravel()
        self.vf_ptr, self.vf = mesh.vertex_face_csr(f, nv)
        self.stepper = implicit.ImplicitStepper(self.edges, nv)
        self.vf_vertex = np.repeat(np.arange(nv), np.diff(self.vf_ptr))
        # edges around each vertex (CSR), for per-vertex reductions over edges
        ends = self.edges.ravel()
        self.ve = np.argsort(ends, kind="stable") // 2
        self.ve_ptr = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=nv))])
        # cloud point spacing (nearest-neighbour distance of each point), for refinement
        if not hasattr(self, "spacing"):
            dd, _ = self.tree.query(self.q, k=2)
            self.spacing = dd[:, 1] if len(self.q) > 1 else np.ones(len(self.q))

    # -- per-vertex reductions over incident faces
    def vmin(self, per_face):
        return np.minimum.reduceat(per_face[self.vf], self.vf_ptr[:-1])

    def vmax(self, per_face):
        return np.maximum.reduceat(per_face[self.vf], self.vf_ptr[:-1])

    def refresh_points(self, state: FoilState, sel):
        """Recompute the point budgets of the faces sel."""
        if len(sel) == 0:
            return
        x, f = state.vertices, state.faces
        cp = collision.point_clearance(x[f[sel]], state.point_id[f[sel]], self.tree, self.q, self.cap)
        self.r_point[sel] = self.c_point[sel] = cp
        self.age[sel] = 0

    def rebuild_pairs(self, state: FoilState, sel, movable):
        """Rebuild the pair-list rows of the faces sel at the current positions."""
        if len(sel) == 0:
            return
        x, f = state.vertices, state.faces
        in_sel = np.zeros(len(f), dtype=bool)
        in_sel[sel] = True
        keep = ~(in_sel[self.pi] | in_sel[self.pj])
        i, j, d = collision.build_pairs(x, f, sel, movable, self.pair_radius)
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        key = lo * np.int64(len(f)) + hi
        _, first = np.unique(key, return_index=True)
        self.pi = np.concatenate([self.pi[keep], lo[first]])
        self.pj = np.concatenate([self.pj[keep], hi[first]])
        self.pdist = np.concatenate([self.pdist[keep], d[first]])
        self.pacc = np.concatenate([self.pacc[keep], np.zeros(len(first))])
        self.travel[sel] = 0.0
        self.built[sel] = True

    def update_mobility(self, state: FoilState, strength: float):
        if not self.mobility_dirty:
            return self.mobility
        nv = len(state.vertices)
        hop = np.full(nv, np.inf)
        reached = state.fixed.copy()
        hop[reached] = 0
        if reached.any():
            for h in range(1, 25):
                new = (self.A @ reached.astype(np.float64) > 0) & ~reached
                if not new.any():
                    break
                hop[new] = h
                reached |= new
        with np.errstate(over="ignore", invalid="ignore"):
            mob = np.where(np.isfinite(hop), 1.0 - np.exp(-strength * hop), 1.0)
        mob[state.fixed] = 0.0
        self.mobility = mob
        self.mobility_dirty = False
        return mob


def _stats(state: FoilState, work: _Work, y: np.ndarray, max_disp: float, extra: dict) -> dict:
    f = state.faces
    a, b, c = (np.take(y, f[:, k], axis=0) for k in range(3))  # rows by take: 3-4× faster than y[i]
    cr = np.cross(b - a, c - a)
    vol = float(np.einsum("ij,ij->", a, cr) / 6.0)
    area = float(0.5 * np.sqrt(np.einsum("ij,ij->i", cr, cr)).sum())
    e = work.edges
    de = np.take(y, e[:, 1], axis=0) - np.take(y, e[:, 0], axis=0)
    length = np.sqrt(np.einsum("ij,ij->i", de, de))
    nn = np.minimum.reduceat(length[work.ve], work.ve_ptr[:-1])  # every vertex has edges
    # the smallest corner angle (the foil's worst triangle) and the farthest a vertex is from
    # the cloud (a sheet bridging far from every point), so Blender can key them as curves
    if work.cloud_tree is None:  # y is in the cloud's coordinates, work.tree in normalised ones
        work.cloud_tree = cKDTree(state.to_cloud(work.q))
    far, _ = work.cloud_tree.query(y)
    s = {
        "volume": vol,
        "area": area,
        "min_angle": float(np.degrees(corner_angles(y, f).min())) if len(f) else 0.0,
        "max_point_distance": float(far.max()) if len(far) else 0.0,
        "mean_nn_distance": float(nn.mean()),
        "max_displacement": float(max_disp),
        "n_fixed": int(state.fixed.sum()),
        "n_vertices": len(y),
        "n_faces": len(f),
        "ramp": float(state.ramp),
    }
    s.update(extra)
    return s


# --------------------------------------------------------------------------- public API


def start(points, params: FoilParams | None = None, test_vertices=None, initial=None) -> FoilState:
    """Steps 1 and 2: normalise, take the convex hull (outward, hull vertices fixed on their
    cloud points), refine it. Raises FoilError for clouds that cannot be wrapped.

    ``initial``: (vertices V×3, triangles F×3) in the cloud's coordinates, a closed mesh around
    the cloud to start from instead of the refined hull, used as it is (no subdivision; every
    vertex free; its vertices on no face dropped, its faces turned outward). It must keep the
    three promises: else ``edited.MeshRefused`` (a FoilError) says which and where."""
    params = FoilParams() if params is None else params
    _check_params(params)
    p, q, centre, half = _normalised_cloud(points)
    if initial is not None:
        return _start_on(p, q, centre, half, initial, params, test_vertices)
    x, faces, pid, flat = mesh.initial_hull(q, inflate=2.0 * params.snapping_tolerance)
    is_hull = pid >= 0
    nh = len(x)
    x, faces = mesh.refine_hull(
        x, faces, params.subdivision_level, params.target_edge_length, params.refinement_factor, is_hull
    )
    pid = np.concatenate([pid, np.full(len(x) - nh, -1, dtype=np.int64)])
    fixed = pid >= 0
    # Lift the free vertices off the hull by a hair, radially from the cloud's centre of mass:
    # the hull stays star-shaped from it (a radial scaling keeps every face's orientation seen
    # from there, which the star guard needs) and encloses more, and points lying on hull facets
    # (grids, coplanar clouds) get a positive clearance instead of blocking their faces forever.
    centre_in = q.mean(axis=0)
    r = x - centre_in
    rn = np.linalg.norm(r, axis=1)
    push = 0.25 * params.snapping_tolerance
    x = x + np.where(fixed, 0.0, push)[:, None] * r / np.maximum(rn, 1e-300)[:, None]
    edges, _ = mesh.edge_topology(faces, len(x))
    rest = np.linalg.norm(x[edges[:, 1]] - x[edges[:, 0]], axis=1)
    if test_vertices is None:
        test_vertices = _spread_test_vertices(fixed, params)
    state = FoilState(
        vertices=x,
        faces=faces.astype(np.int64),
        fixed=fixed,
        point_id=pid,
        rest=rest,
        iteration=0,
        ramp=0.0,
        centre=centre,
        half=half,
        n_points=len(p),
        flat=flat,
        initial_vertices=len(x),
        test_vertices=np.asarray(test_vertices, dtype=np.int64),
    )
    if flat:
        state.warnings.append("The cloud is flat, nearly flat or nearly a line: it is wrapped as a thin closed slab")
    return state


def _spread_test_vertices(fixed: np.ndarray, params: FoilParams) -> np.ndarray:
    """The settings' number of test vertices, spread evenly over the free vertices."""
    free = np.flatnonzero(~fixed)
    nt = min(params.test_vertex_count, len(free))
    return free[np.linspace(0, len(free) - 1, nt).round().astype(np.int64)] if nt else np.zeros(0, np.int64)


def _start_on(p, q, centre, half, initial, params: FoilParams, test_vertices) -> FoilState:
    """start() on a given closed mesh (cloud coordinates), checked against the cloud p."""
    v, f = edited.read_mesh(initial)
    x = (v - centre) / half
    point_id = _on_points(x, q, np.arange(len(x)), np.zeros(len(q), dtype=bool), p, half)
    x[point_id >= 0] = q[point_id[point_id >= 0]]
    edited.require(x * half + centre, f, p, "the start mesh")
    fixed = point_id >= 0
    edges, _ = mesh.edge_topology(f, len(x))
    return FoilState(
        vertices=x,
        faces=f,
        fixed=fixed,
        point_id=point_id,
        rest=np.linalg.norm(x[edges[:, 1]] - x[edges[:, 0]], axis=1),
        iteration=0,
        ramp=0.0,
        centre=centre,
        half=half,
        n_points=len(p),
        initial_vertices=len(x),
        test_vertices=np.asarray(
            _spread_test_vertices(fixed, params) if test_vertices is None else test_vertices, dtype=np.int64
        ),
    )


def _on_points(x, q, candidates, claimed, p, half) -> np.ndarray:
    """Per vertex, the cloud point (in q) it is on within float32 rounding, else -1 (see
    edited.snap_onto_points; the tolerance is the checks' "on the surface")."""
    out = np.full(len(x), -1, dtype=np.int64)
    if not np.isfinite(x).all():
        return out
    tol = edited.ON_SURFACE_REL * float(np.abs(p).max()) / float(np.min(half))
    v, pt = edited.snap_onto_points(x, q, candidates, claimed, tol)
    out[v] = pt
    return out


def continue_from(state: FoilState, points, vertices, faces) -> FoilState:
    """The run ``state`` continued on an edited foil: ``vertices`` (V×3, cloud coordinates, as
    Blender keeps them, float32) and ``triangles`` (F×3). A new state (``state`` is left as it
    was) on the edited mesh, its vertices in that order, its faces turned outward, at the same
    iteration and pressure; what the edit left in place keeps its state (see ``edited``). The
    mesh must keep the three promises around ``points`` (the run's cloud), else
    ``edited.MeshRefused`` says which and where."""
    p, q, _, _ = _normalised_cloud(points, state)
    if len(p) != state.n_points:
        raise FoilError(f"This foil was started on a cloud of {state.n_points} points, but {len(p)} points were given")
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and np.isfinite(v).all() and f.min() >= 0 and f.max() < len(v):
        f = edited.outward(v, f)
    same = edited.match_vertices(v, state.to_cloud()) if np.isfinite(v).all() else np.full(len(v), -1)
    kept = same >= 0
    x = (v - state.centre) / state.half
    x[kept] = state.vertices[same[kept]]  # where the edit left a vertex, its exact position
    new_index = np.full(len(state.vertices), -1, dtype=np.int64)
    new_index[same[kept]] = np.flatnonzero(kept)
    tests = new_index[state.test_vertices] if len(state.test_vertices) else np.zeros(0, np.int64)
    fixed = np.zeros(len(x), dtype=bool)
    fixed[kept] = state.fixed[same[kept]]
    point_id = np.full(len(x), -1, dtype=np.int64)
    point_id[kept] = state.point_id[same[kept]]
    claimed = np.zeros(len(q), dtype=bool)
    claimed[point_id[point_id >= 0]] = True
    landed = _on_points(x, q, np.flatnonzero(~kept), claimed, p, state.half)  # moved onto a point
    snapped = landed >= 0
    x[snapped], fixed[snapped], point_id[snapped] = q[landed[snapped]], True, landed[snapped]
    new = dataclasses.replace(
        state,
        vertices=x,
        faces=f,
        fixed=fixed,
        point_id=point_id,
        rest=np.zeros(0),
        converged=False,
        test_vertices=tests[tests >= 0],
        warnings=list(state.warnings),
        motion=edited.carried_motion(state.motion, same, len(state.vertices)),
        _cache=None,
    )
    changed, near = edited.changed_region(new.to_cloud(), f, same, state.to_cloud(), state.faces, p)
    edited.require(new.to_cloud(), f, p, "the edited foil", changed, near)
    new.rest = edited.carried_rest(f, len(x), x, same, state.faces, len(state.vertices), state.rest)
    return new


def _work_for(state: FoilState, points, params: FoilParams) -> _Work:
    cache = state._cache
    same_guard = isinstance(cache, _Work) and (cache.star is not None) == (params.guard == "STAR")
    if same_guard and cache.points_ref is points and len(cache.edges) == len(state.rest):
        cache.cap = BUDGET_CAP_STEPS * params.m_tol
        cache.pair_radius = min(cache.pair_radius, PAIR_RADIUS_STEPS * params.m_tol)  # never grows
        return cache
    p, q, _, _ = _normalised_cloud(points, state)
    if len(p) != state.n_points:
        raise FoilError(f"This foil was started on a cloud of {state.n_points} points, but {len(p)} points were given")
    work = _Work(state, q, params)
    work.points_ref = points
    _resume_motion(state, work)
    if params.guard == "STAR" and not _start_star(state, work):
        _warn(state, "The foil is not star-shaped from the cloud's centre of mass: the general (slower) guard runs")
    state._cache = work
    return work


def _resume_motion(state: FoilState, work: _Work) -> None:
    """Take up the run's motion where it was kept (a state loaded, or new work for a new call);
    arrays that no longer fit the foil are dropped by their users, as after a refinement."""
    for name in MOTION_IN_WORK:
        setattr(work, name, state.motion.get(name))
    work.stepper.last = state.motion.get("solver_guess")
    work.local_age = int(state.motion.get("local_age", 0))


def _keep_motion(state: FoilState, work: _Work) -> None:
    """Point state.motion at the work's motion after an iteration (no copies: the iterations
    after it replace these arrays rather than change them)."""
    kept = {name: getattr(work, name) for name in MOTION_IN_WORK}
    kept["solver_guess"] = work.stepper.last
    if work.local_centres is not None:
        kept["local_age"] = np.int64(work.local_age)
    state.motion = {name: value for name, value in kept.items() if value is not None}


def _start_star(state: FoilState, work: _Work, frame=None, hint=None) -> bool:
    """Set up the star guard around the cloud's centre of mass; False (and no guard: the general
    one runs) if the foil is not star-shaped from it with float32-safe margins. ``frame`` and
    ``hint`` (a guess of each point's face) spare the work after a refinement."""
    noise = star.float32_noise(state.centre, state.half)
    try:
        guard = star.StarGuard(
            state.vertices,
            state.faces,
            work.face_edge,
            work.com,
            work.q,
            work.claimed.copy(),
            noise,
            frame=frame,
            hint=hint,
        )
    except (RuntimeError, ValueError):
        return False
    if not guard.valid_start():
        return False
    work.star = guard
    return True


def initial_stats(state: FoilState, points, params: FoilParams | None = None) -> dict:
    params = FoilParams() if params is None else params
    work = _work_for(state, points, params)
    nt = len(state.test_vertices)
    z = np.zeros((nt, 3))
    return _stats(
        state,
        work,
        state.to_cloud(),
        0.0,
        {"test_pressure": z, "test_elastic": z, "test_total": z, "test_displacement": z, "dt": 0.0, "omega_max": 0.0},
    )


def step(
    state: FoilState,
    points,
    params: FoilParams | None = None,
    n: int | None = None,
    on_iteration: Callable | None = None,
    history: list | None = None,
) -> FoilState:
    """Steps 3 and 4 for up to n iterations (default: until convergence or the iteration limit).

    on_iteration(k, vertices_in_cloud_coords, stats) is called after each iteration; returning
    False stops the run cleanly. Each iteration's stats dict is appended to history if given.
    The state is updated in place and returned; ``state.converged`` tells whether it converged.
    """
    params = FoilParams() if params is None else params
    _check_params(params)
    work = _work_for(state, points, params)
    limit = params.deformation_max_iterations
    todo = limit - state.iteration if n is None else min(n, limit - state.iteration)
    state._stopped = False
    for _ in range(max(todo, 0)):
        if state.converged:
            break
        stats = _iterate(state, work, params)
        _keep_motion(state, work)
        if history is not None:
            history.append(stats)
        if on_iteration is not None:
            if on_iteration(state.iteration, state.to_cloud(), stats) is False:
                state._stopped = True
                break
    return state


def _warn(state: FoilState, msg: str):
    if msg not in state.warnings:
        state.warnings.append(msg)


def _propose(state: FoilState, work: _Work, params: FoilParams, cap: float):
    """Steps 3 and 4 without the guards: the move the forces and smoothing ask for, capped at
    ``cap`` per vertex. Returns (d, |d|, extras for the history)."""
    x = state.vertices
    f = state.faces
    nv = len(x)
    free = ~state.fixed
    k = state.iteration + 1
    inc = params.pressure_increment
    state.ramp = 1.0 if inc <= 0 else min(1.0, k * inc)
    p = (params.pr_in - params.pr_out) * params.pressure_scaling_factor * state.ramp

    # ---- forces (Step 3)
    if work.star is not None:  # the guard's frame already holds the face normals at x
        cross = np.ascontiguousarray(work.star.frame.normal.T)
        farea = 0.5 * work.star.frame.norm_n
    else:
        cross, farea, _ = forces.face_geometry(x, f)
    varea = forces.vertex_areas(farea, work.T)
    f_el, kappa = forces.elastic_forces(
        x,
        work.edges,
        state.rest,
        work.S,
        params.stiffness,
        params.max_strain,
        params.strain_factor,
        params.tension_only,
    )
    local = None
    if params.pressure_mode == "LOCAL_COM":
        if work.local_centres is None or len(work.local_centres) != nv or work.local_age >= 5:
            kk = min(16, len(work.q))
            _, idx = work.tree.query(x, k=kk)
            work.local_centres = work.q[idx.reshape(nv, kk)].mean(axis=1)
            work.local_age = 0
        work.local_age += 1
        local = work.local_centres
    f_pr = forces.pressure_forces(x, f, work.T, p, params.pressure_mode, work.com, local, cross, varea)
    # Per-vertex damping c_i: the vertex's share of the foil's area (a membrane damped per unit
    # area), so the pressure-driven speed does not depend on the mesh resolution.
    c = np.maximum(varea, 0.05 * varea.mean())
    rates = forces.gershgorin_rates(kappa, work.edges, nv, c)
    rates_free = rates[free]
    omega_max = float(rates_free.max()) if rates_free.size else 0.0
    dt = params.dt
    use_implicit = params.time_stepping == "IMPLICIT"
    # Explicit Euler: local time steps, each vertex steps by its own dt_i ≤ 1.8/ω_i, for pressure
    # and elasticity alike. A per-vertex time step (like per-vertex damping) leaves the fixed
    # points of 0 = f_elastic + f_pressure − c du/dt unchanged; clamping only the elastic part
    # would not: its fixed point needs f_elastic = −(dt/dt_i)·f_pressure, and the soft foil would
    # collapse into spikes toward the centre wherever the clamp acts. The implicit step
    # (implicit.py) is stable at any dt and needs no clamp.
    dt_el = np.minimum(dt, 1.8 / np.maximum(rates, 1e-300))
    if not use_implicit and omega_max > 0 and dt >= 2.0 / omega_max:
        _warn(state, "dt exceeds the CFL bound 2/ω_max for some vertices; their time step was clamped")
    mob = work.update_mobility(state, params.distance_factor_strength)
    vel_p = f_pr / c[:, None]
    vel_e = f_el / c[:, None]
    if params.adaptive_time_step:
        speed = np.sqrt(np.einsum("ij,ij->i", vel_p + vel_e, vel_p + vel_e))[free]
        top = float(speed.max()) if speed.size else 0.0
        if top > 0:
            dt = float(np.clip(params.m_tol / top, 0.25 * params.dt, 4.0 * params.dt))
            dt_el = np.minimum(dt, dt_el)
    if use_implicit:
        step = work.stepper.step(f_pr + f_el, c, kappa, dt, free)
    else:
        step = dt_el[:, None] * (vel_p + vel_e)
    d = params.damping_factor * step * mob[:, None]
    d[~free] = 0.0
    # ---- smoothing (Step 4), folded into the proposed move
    if params.smoothing_iterations > 0 and params.smoothing_tol > 0:
        y = x + d
        for _ in range(params.smoothing_iterations):
            y = forces.laplacian_step(y, work.A, work.degree, params.smoothing_tol, free)
        d = y - x
    # ---- per-iteration cap
    s = np.sqrt(np.einsum("ij,ij->i", d, d))
    over = s > cap
    d[over] *= (cap / s[over])[:, None]
    s = np.minimum(s, cap)
    tv = state.test_vertices
    extra = {
        "test_pressure": f_pr[tv].copy(),
        "test_elastic": f_el[tv].copy(),
        "test_total": (f_pr + f_el)[tv].copy(),
        "dt": dt,
        "omega_max": omega_max,
    }
    return d, s, extra


def _finish_iteration(state: FoilState, work: _Work, params: FoilParams, d, max_disp: float, extra: dict) -> dict:
    """Convergence test and the iteration's history entry."""
    if state.ramp >= 1.0 and max_disp < params.deformation_tolerance:
        state.converged = True
    extra["test_displacement"] = (d[state.test_vertices] * state.half).copy()
    return _stats(state, work, state.to_cloud(), max_disp, extra)


def _iterate(state: FoilState, work: _Work, params: FoilParams) -> dict:
    if work.star is not None:
        return _iterate_star(state, work, params)
    x = state.vertices
    f = state.faces
    nv = len(x)
    free = ~state.fixed
    k = state.iteration + 1
    # per-iteration cap m_tol (and 0.45 L, so a face's pair account always has room)
    cap = min(params.m_tol, 0.45 * work.pair_radius)
    d, s, extra = _propose(state, work, params, cap)
    unit_old = forces.face_geometry(x, f)[2]

    # ---- guard 1 (points): clamp each vertex to the point budgets of its faces
    work.age += 1
    allowed = work.vmin(work.r_point)
    want = (s > allowed) & free
    if want.any():
        need = s[work.vf_vertex]
        cand = want[work.vf_vertex] & (work.r_point[work.vf] < need)
        fsel = work.vf[cand]
        spent = work.c_point - work.r_point
        useful = (spent[fsel] > 0.1 * work.c_point[fsel]) | (work.age[fsel] >= 5)
        fsel = np.unique(fsel[useful])
        work.refresh_points(state, fsel)
        allowed = work.vmin(work.r_point)
    _clamp(d, s, np.maximum(0.999 * allowed - SKIN, 0.0))

    # ---- quality: no face turns over or collapses in one step (halve, then hold)
    moved = np.flatnonzero((d != 0).any(axis=1))
    for attempt in range(5):
        if len(moved) == 0:
            break
        fm = _incident_faces(work, moved)
        _, a_new, u_new = forces.face_geometry(x + d, f[fm])
        bad = (np.einsum("ij,ij->i", u_new, unit_old[fm]) < MAX_TURN_COS) | (a_new < MIN_FACE_AREA)
        if not bad.any():
            break
        vb = _index_set(f[fm[bad]].ravel(), len(x))
        d[vb] *= 0.0 if attempt == 4 else 0.5
        moved = vb

    # ---- guard 2 (faces): relative motion of listed pairs below their gap; a face's rows are
    # rebuilt before its neighbourhood has moved L/2 relative to it (so unlisted pairs stay apart)
    movable = ~state.fixed[f].all(axis=1)
    half = 0.5 * work.pair_radius
    rebuilt = np.zeros(len(f), dtype=bool)
    for _round in range(6):
        rho = _spread(x, f, d, work.pair_radius)[0]
        stale = movable & ~rebuilt & (~work.built | (work.travel + rho >= half))
        if stale.any():
            work.rebuild_pairs(state, np.flatnonzero(stale), movable)
            rebuilt |= stale
        rel, flagged = _guard_pairs(state, work, d)  # may hold vertices back (d = 0)
        rho2 = _spread(x, f, d, work.pair_radius)[0]
        if not (movable & ~rebuilt & (work.travel + rho2 >= half)).any():
            break
    else:
        d[:] = 0.0
        rel, flagged = _guard_pairs(state, work, d)
        rho2 = np.zeros(len(f))
    # ---- guard 3 (stars): faces sharing a vertex or an edge may meet only there
    _hold_folding_stars(state, work, d)
    disp = np.sqrt(np.einsum("ij,ij->i", d, d))
    x += d
    spend = disp[f].max(axis=1)
    work.r_point -= spend
    np.maximum(work.r_point, 0.0, out=work.r_point)
    work.pacc += rel
    work.travel += rho2
    if flagged.any():  # verified at the new positions: start their accounts afresh
        kf = np.flatnonzero(flagged)
        work.pdist[kf] = collision.pair_gaps(x, f, work.pi[kf], work.pj[kf])
        work.pacc[kf] = 0.0

    # ---- adaptive snapping (Step 4)
    snap_disp = np.zeros(nv)
    if params.apply_snapping:
        snap_disp = _snap(state, work, params, unit_old)
    total = np.maximum(disp, snap_disp)
    max_disp = float(total.max()) if nv else 0.0
    state.iteration = k
    if params.refine_contact and k % REFINE_EVERY == 0:
        _refine_contact(state, work, params)
    return _finish_iteration(state, work, params, d, max_disp, extra)


def _iterate_star(state: FoilState, work: _Work, params: FoilParams) -> dict:
    """One iteration under the star guard (see star.py): propose, keep each vertex short of c,
    shrink the offending vertices until every check holds, then snap."""
    x = state.vertices
    guard = work.star
    d, s, extra = _propose(state, work, params, params.m_tol)
    d, s = _damp_reversals(work, d, s)
    _clamp(d, s, guard.step_limit(work.vf_ptr, work.vf))
    d = _star_move(state, work, d, halve=True, start=_start_halvings(work, len(x)))
    work.last_move = d.copy()
    disp = np.sqrt(np.einsum("ij,ij->i", d, d))
    snap_disp = _snap_star(state, work, params, disp) if params.apply_snapping else np.zeros(len(x))
    state.iteration += 1
    max_disp = float(np.maximum(disp, snap_disp).max()) if len(x) else 0.0
    if params.refine_contact and state.iteration % REFINE_EVERY == 0:
        _refine_star(state, work, params)
        d = np.concatenate([d, np.zeros((len(state.vertices) - len(d), 3))])
    return _finish_iteration(state, work, params, d, max_disp, extra)


def _refine_star(state: FoilState, work: _Work, params: FoilParams) -> int:
    """Split the long edges of faces in contact at their midpoints (conforming red-green
    refinement: the surface, as a set, does not move, so every promise carries over) where an
    edge is longer than twice the snapping tolerance and twice the cloud's point spacing near
    it, longest first, up to ``refine_max_factor`` × the refined hull's vertices. The new vertices are free,
    so the foil can follow the cloud further into the concavities visible from the centre.
    The star guard is rebuilt for the new faces. Returns the number of edges split."""
    x, f = state.vertices, state.faces
    nv = len(x)
    room = int(params.refine_max_factor * state.initial_vertices) - nv
    if room <= 0:
        return 0
    e = work.edges
    # only faces in contact: their cones hold a free point within m_tol of them (faces over empty
    # space gain nothing from splitting but vertices free to sink between the points)
    guard = work.star
    touching = np.flatnonzero(~guard.ignore & (guard.slack < params.m_tol))
    contact = np.zeros(len(f), dtype=bool)
    contact[guard.pf[touching]] = True
    cand = np.unique(work.face_edge[contact].ravel())
    a, b = x[e[cand, 0]], x[e[cand, 1]]
    length = np.zeros(len(e))
    length[cand] = np.sqrt(np.einsum("ij,ij->i", b - a, b - a))
    over = length[cand] > 2.0 * params.snapping_tolerance
    cand = cand[over]
    _, near = work.tree.query(0.5 * (a[over] + b[over]))
    long_ = cand[length[cand] > 2.0 * work.spacing[near]]
    if len(long_) < min(MIN_SPLITS, room // 2):
        return 0  # rebuilding the guard costs more than an iteration: wait for more to split
    # longest first; a split adds one vertex (closure may add a few more)
    take = long_[np.argsort(-length[long_], kind="stable")[: max(1, room // 2)]]
    marked = np.zeros(len(e), dtype=bool)
    marked[take] = True
    noise = star.float32_noise(state.centre, state.half)
    fe = work.face_edge
    forbidden = np.zeros(len(e), dtype=bool)
    for _ in range(8):  # leave out faces whose pieces would be too thin for the guard's margins
        marked = _closure_avoiding(marked, forbidden, fe)
        if not marked.any():
            return 0
        x_new, faces, parent = mesh.split_marked(x, f, marked, e, fe)
        frame = star.Frame(x_new, faces, work.com)
        thin = ~frame.oriented(noise)
        if not thin.any():
            break
        forbidden[fe[np.unique(parent[thin])].ravel()] = True
    else:
        return 0
    nv2 = len(x_new)
    split = np.flatnonzero(marked)  # split_marked numbers the midpoints in this (edge) order
    rest = _rest_after_splits(x_new, faces, e, state.rest, split)
    old = (state.vertices, state.faces, state.fixed, state.point_id, state.rest)
    state.vertices = x_new
    state.faces = faces
    state.fixed = np.concatenate([state.fixed, np.zeros(nv2 - nv, dtype=bool)])
    state.point_id = np.concatenate([state.point_id, np.full(nv2 - nv, -1, dtype=np.int64)])
    state.rest = rest
    guard, work.star = work.star, None
    guess = work.stepper.last
    work.connectivity(state)
    child = np.empty(len(f), dtype=np.int64)
    child[parent] = np.arange(len(faces))  # a piece of each old face: where its points' walks start
    if not _start_star(state, work, frame=frame, hint=child[guard.pf]):
        # cannot happen for midpoint splits (the surface does not move); keep the old foil if it does
        state.vertices, state.faces, state.fixed, state.point_id, state.rest = old
        work.connectivity(state)
        work.star = guard
        return 0
    if work.snap_reach is not None:
        work.snap_reach = np.concatenate([work.snap_reach, np.zeros(nv2 - nv)])
    _carry_motion(work, guess, e[split], nv)
    work.mobility_dirty = True
    return int(len(split))


def _carry_motion(work: _Work, guess, ends: np.ndarray, nv: int) -> None:
    """After a refinement, the old vertices keep their motion and each new midpoint (vertex nv + k
    on the edge ends[k]) takes its edge's: the mean of its ends' last steps, reversal damping and
    first guesses for the implicit solve, and the fewer of their halvings. Dropping it all would
    restart every held vertex from its whole move and the solve from zero, costing check rounds
    and CG iterations for several iterations after each refinement."""

    def extended(values, combine, axis=0):
        if values is None or values.shape[axis] != nv:
            return None
        a, b = np.take(values, ends[:, 0], axis=axis), np.take(values, ends[:, 1], axis=axis)
        return np.concatenate([values, combine(a, b)], axis=axis)

    def mean(a, b):
        return 0.5 * (a + b)

    work.last_move = extended(work.last_move, mean)
    work.damping = extended(work.damping, mean)
    work.accepted = extended(work.accepted, np.minimum)
    work.started = extended(work.started, np.minimum)
    work.stepper.last = extended(guess, mean, axis=1)
    new = np.zeros(len(ends), dtype=np.int64)  # a new vertex has had no snap refused
    for name in ("snap_refusals", "snap_wait"):
        values = getattr(work, name)
        setattr(work, name, None if values is None or len(values) != nv else np.concatenate([values, new]))


def _damp_reversals(work: _Work, d: np.ndarray, s: np.ndarray):
    """Halve a vertex's step each time it turns back on its last one, and let the factor recover
    by a quarter per step that does not: explicit Euler can otherwise leave a stiff vertex
    hopping between two positions (dt·ω near 2) and the foil never meets the convergence test."""
    nv = len(d)
    last = work.last_move
    if last is None or len(last) != nv:
        last = np.zeros_like(d)
    damp = work.damping if work.damping is not None and len(work.damping) == nv else np.ones(nv)
    back = np.einsum("ij,ij->i", d, last) < 0
    damp = np.where(back, 0.5 * damp, np.minimum(1.0, 1.25 * damp))
    work.damping = damp
    return d * damp[:, None], s * damp


def _start_halvings(work: _Work, nv: int) -> np.ndarray:
    """Per vertex, the halvings its move starts with: one fewer than its last move needed if
    that move was accepted as it started, as many if it had to be halved further. A vertex
    pressed against the cloud is held iteration after iteration, and trying its whole move
    again each time would cost a round of checks over its faces per halving; starting it where
    it last stopped saves those rounds. Its move grows back twofold per accepted iteration, and
    a vertex that was just halved waits an iteration before trying to grow (else the pressed
    ones fail a round of checks every iteration)."""
    if work.accepted is None or len(work.accepted) != nv:
        return np.zeros(nv, dtype=np.int64)
    started = work.started if work.started is not None and len(work.started) == nv else work.accepted
    return np.where(work.accepted > started, work.accepted, np.maximum(work.accepted - 1, 0))


def _star_move(
    state: FoilState, work: _Work, d: np.ndarray, halve: bool, start: np.ndarray | None = None
) -> np.ndarray:
    """Apply the largest part of the move d the star guard accepts: vertices of faces that fail
    a check are halved (``halve``) or held, until none fails. Only the faces around vertices
    that changed are checked again. Returns the move made.

    Holding a vertex can tip over the next sliver of a strip of slivers (the children of one
    thin hull triangle) that shares it, and so on, one face per round. If the rounds run out
    that way, the move is tried once more with every vertex's part across its ray from c cut so
    that its direction turns by less than a fraction of its faces' smallest corner angle, which
    cannot tip a face over (moves along the ray never change a face's orientation seen from c).
    Only if that fails too is the whole move dropped.

    ``start`` (with ``halve``): per vertex, halvings applied before the first check (see
    _start_halvings); how many each vertex ended with is kept in work.accepted."""
    guard = work.star
    x = state.vertices
    moving = np.flatnonzero(d.any(axis=1))
    if len(moving) == 0:
        return d
    original = d.copy() if halve else None
    halvings = None
    if halve:
        halvings = np.zeros(len(x), dtype=np.int64) if start is None else np.minimum(start, star.HALVINGS)
        d *= np.ldexp(1.0, -halvings)[:, None]
        work.started = halvings.copy()
        work.accepted = halvings
    if _star_trial(state, work, d, moving, halvings):
        return d
    guard.reject(x)
    if halve:
        d[:] = _across_ray_limited(state, work, original)
        moving = np.flatnonzero(d.any(axis=1))
        work.accepted = halvings = np.zeros(len(x), dtype=np.int64)
        work.started = halvings.copy()
        if len(moving) and _star_trial(state, work, d, moving, halvings):
            return d
        guard.reject(x)
    d[:] = 0.0
    return d


def _star_trial(state: FoilState, work: _Work, d: np.ndarray, moving: np.ndarray, halvings=None) -> bool:
    """One trial of _star_move: halve (then hold) the vertices of failing faces in place in d
    until every check holds (the move is then made: True) or the rounds run out (False).
    ``halvings``: per vertex, the halvings made so far (counted up in place; a vertex is held
    once it has had HALVINGS); without it every vertex is held at its first failure."""
    guard = work.star
    x = state.vertices
    f = state.faces
    rows = _incident_faces(work, moving)
    guard.start_trial(rows)
    for rnd in range(star.ROUNDS):
        bad, ok = guard.check(x + d, rows)
        if ok and not bad.any():
            x += d
            return True
        if not ok or rnd == star.ROUNDS - 1:
            return False
        moving = _index_set(f[bad].ravel(), len(x))
        moving = moving[d[moving].any(axis=1)]
        if len(moving) == 0:
            return False
        if halvings is None:
            d[moving] = 0.0
        else:
            more = halvings[moving] < star.HALVINGS
            d[moving] *= np.where(more, 0.5, 0.0)[:, None]
            halvings[moving] += np.where(more, 1, star.HALVINGS + 1 - halvings[moving])
        rows = _incident_faces(work, moving)
    return False


def _across_ray_limited(state: FoilState, work: _Work, d: np.ndarray) -> np.ndarray:
    """d with each vertex's move across its ray from c cut so that its direction from c turns
    by less than ACROSS_FRACTION of the smallest corner angle of its faces (the angle between a
    corner's ray and the plane through c and the opposite edge). A face's orientation seen from c
    depends only on its corners' directions; the corner of smallest angle has its foot on the
    opposite edge, so it and that edge together move its angle by less than twice the bound, and
    no face turns over. The part of each move along its ray is kept whole."""
    guard = work.star
    x, f = state.vertices, state.faces
    r = x - guard.c
    radius = np.sqrt(np.einsum("ij,ij->i", r, r))
    sine = guard.frame.min_corner_sine(radius[f].T)
    angle = np.minimum.reduceat(sine[work.vf], work.vf_ptr[:-1])
    u = r / np.maximum(radius, 1e-300)[:, None]
    along = np.einsum("ij,ij->i", d, u)
    across = d - along[:, None] * u
    # the direction turns by atan(|across| / (radius + along)); moving toward c shortens the lever
    limit = ACROSS_FRACTION * angle * np.maximum(radius + np.minimum(along, 0.0), 0.0)
    size = np.sqrt(np.einsum("ij,ij->i", across, across))
    scale = np.where(size > limit, limit / np.maximum(size, 1e-300), 1.0)
    return along[:, None] * u + across * scale[:, None]


def _snap_star(state: FoilState, work: _Work, params: FoilParams, disp: np.ndarray) -> np.ndarray:
    """Step 4's adaptive snapping under the star guard: free vertices jump onto the nearest
    unclaimed cloud point within the snapping tolerance and become fixed; a snap that would
    break a check is dropped. Returns the snap distance per vertex.

    Each vertex keeps a lower bound of its distance to the nearest unclaimed point (``reach``:
    measured up to SNAP_LOOKAHEAD tolerances, less its moves since); only vertices whose bound
    has fallen below the tolerance are looked up again (claims only take points away).

    A vertex whose snap is refused does not try again in this iteration, and after repeated
    refusals waits before it does (SNAP_BACKOFF): its neighbourhood has to change first."""
    x = state.vertices
    nv, n = len(x), len(work.q)
    tol = params.snapping_tolerance
    out = np.zeros(nv)
    reach = work.snap_reach
    if reach is None or len(reach) != nv:
        reach = work.snap_reach = np.zeros(nv)
    reach -= disp
    if work.snap_wait is None or len(work.snap_wait) != nv:
        work.snap_refusals = np.zeros(nv, dtype=np.int64)
        work.snap_wait = np.zeros(nv, dtype=np.int64)
    work.snap_wait = wait = np.maximum(work.snap_wait - 1, 0)  # iterations until the next try
    work.snap_refusals = refusals = work.snap_refusals.copy()
    cand = np.flatnonzero(~state.fixed & (reach < tol) & (wait == 0))
    if len(cand) == 0:
        return out
    limit = work.star.step_limit(work.vf_ptr, work.vf)
    guard = work.star
    look = SNAP_LOOKAHEAD * tol
    for _ in range(params.max_nn_snapping_iterations):
        if len(cand) == 0:
            break
        near, pt = _nearest_unclaimed(work, x[cand], look)
        reach[cand] = near
        try_ = np.flatnonzero(near < tol)
        v, pt, dist = cand[try_], pt[try_], near[try_]
        short = dist < limit[v]
        v, pt, dist = v[short], pt[short], dist[short]
        if len(v) == 0:
            break
        order = np.lexsort((dist, pt))  # one vertex per point: the closest
        v, pt, dist = v[order], pt[order], dist[order]
        first = np.concatenate([[True], pt[1:] != pt[:-1]])
        v, pt, dist = v[first], pt[first], dist[first]
        d = np.zeros_like(x)
        d[v] = work.q[pt] - x[v]
        guard.targets = np.full(n, -1, dtype=np.int64)
        guard.targets[pt] = v
        moved = _star_move(state, work, d, halve=False)
        guard.targets = None
        done = moved[v].any(axis=1)
        refused = v[~done]
        refusals[refused] += 1
        wait[refused] = 2 ** (np.minimum(refusals[refused], SNAP_BACKOFF) - 1)  # counted down first
        v, pt, dist = v[done], pt[done], dist[done]
        if len(v) == 0:
            break
        guard.ignore[pt] = True  # from now on the point sits on its (fixed) vertex
        state.fixed[v] = True
        state.point_id[v] = pt
        work.claimed[pt] = True
        out[v] = dist
        work.mobility_dirty = True
        # the others near a point just claimed may find another one in the next round (the
        # refused wait for the next iteration)
        cand = cand[try_]
        cand = cand[~state.fixed[cand]]
        cand = cand[~np.isin(cand, refused)]
        limit = guard.step_limit(work.vf_ptr, work.vf)
    return out


def _rest_after_splits(x_new, faces, old_edges, old_rest, split):
    """Rest lengths after midpoint splits of the (sorted) old edges ``split``, whose midpoints
    are vertices n_old, n_old + 1, … in that order: old edges keep theirs, the halves of a split
    edge get half of it, the new spokes start at their current length."""
    nv2 = len(x_new)
    new_edges, _ = mesh.edge_topology(faces, nv2)
    rest = np.linalg.norm(x_new[new_edges[:, 1]] - x_new[new_edges[:, 0]], axis=1)
    new_key = new_edges[:, 0] * np.int64(nv2) + new_edges[:, 1]
    old_key = old_edges[:, 0] * np.int64(nv2) + old_edges[:, 1]
    pos = np.minimum(np.searchsorted(old_key, new_key), len(old_key) - 1)
    same = old_key[pos] == new_key
    rest[same] = old_rest[pos[same]]
    mids = nv2 - len(split) + np.arange(len(split))  # old vertex ids are all below the midpoints
    for end in (0, 1):
        rest[np.searchsorted(new_key, old_edges[split, end] * np.int64(nv2) + mids)] = 0.5 * old_rest[split]
    return rest


def _closure_avoiding(marked: np.ndarray, forbidden: np.ndarray, face_edge: np.ndarray) -> np.ndarray:
    """The red-green closure of split_marked (a face with two marked edges gets its third),
    made in advance so that no forbidden edge is split: a face whose closure would need a
    forbidden edge gives up its marked edges instead, until nothing changes."""
    marked = marked & ~forbidden
    forbidden = forbidden.copy()
    while True:
        cnt = marked[face_edge].sum(axis=1)
        two = cnt == 2
        if not two.any():
            return marked
        blocked = two & forbidden[face_edge].any(axis=1)
        if blocked.any():  # these faces stay whole: none of their edges may split
            forbidden[face_edge[blocked].ravel()] = True
            marked &= ~forbidden
        grow = two & ~blocked
        marked[face_edge[grow].ravel()] = True


def _nearest_unclaimed(work: _Work, y: np.ndarray, bound: float):
    """Distance (capped at bound) and index of the nearest unclaimed cloud point to each row
    of y. A tree over the unclaimed points is rebuilt once claims have thinned it by 5%; points
    claimed since are skipped by looking a few neighbours further for the rows that need it."""
    free_pts = np.flatnonzero(~work.claimed)
    cached = getattr(work, "unclaimed_tree", None)
    if cached is None or cached[1].size > 1.05 * free_pts.size + 16:
        cached = work.unclaimed_tree = (cKDTree(work.q[free_pts]) if len(free_pts) else None, free_pts)
    tree, ids = cached
    m = len(y)
    dist, pt = np.full(m, bound), np.full(m, -1, dtype=np.int64)
    if tree is None or m == 0:
        return dist, pt
    d1, j1 = tree.query(y, k=1, distance_upper_bound=bound)
    found = j1 < len(ids)
    g = np.where(found, ids[np.minimum(j1, len(ids) - 1)], -1)
    stale = found & work.claimed[np.maximum(g, 0)]
    good = found & ~stale
    dist[good], pt[good] = d1[good], g[good]
    if stale.any():
        rows = np.flatnonzero(stale)
        k = min(16, len(ids))
        dk, jk = tree.query(y[rows], k=k, distance_upper_bound=bound)
        dk, jk = dk.reshape(len(rows), k), jk.reshape(len(rows), k)
        ok = jk < len(ids)
        gk = ids[np.minimum(jk, len(ids) - 1)]
        ok &= ~work.claimed[gk]
        has = ok.any(axis=1)
        col = np.argmax(ok, axis=1)
        r = np.arange(len(rows))
        # none of the k unclaimed: the k-th distance (or the bound) is still a lower bound
        kth = np.where(jk[:, -1] < len(ids), dk[:, -1], bound)
        dist[rows] = np.where(has, dk[r, col], kth)
        pt[rows] = np.where(has, gk[r, col], -1)
    return dist, pt


def _refine_contact(state: FoilState, work: _Work, params: FoilParams, exclude=None, depth: int = 0) -> int:
    """Split long edges of faces in contact (a foreign point closer than m_tol) where the edge
    is longer than twice the snapping tolerance and than twice the local point spacing, so the
    foil can follow the points into cavities. Conforming 2→4 splits of the two faces of each
    edge, at most one split edge per face per round: the surface (as a set) does not change, so
    every guarantee carries over; budgets and pair lists are inherited by the sub-faces.
    Returns the number of edges split."""
    x, f = state.vertices, state.faces
    nv, nf = len(x), len(f)
    cap_v = int(params.refine_max_factor * state.initial_vertices)
    if nv >= cap_v:
        return 0
    e = work.edges
    fe = work.face_edge
    contact = (work.r_point < params.m_tol) & ~state.fixed[f].all(axis=1)
    ce = np.unique(fe[contact].ravel())
    if len(ce) == 0:
        return 0
    a, b = x[e[ce, 0]], x[e[ce, 1]]
    length = np.linalg.norm(b - a, axis=1)
    _, near = work.tree.query(0.5 * (a + b))
    long_ = (length > 2.0 * params.snapping_tolerance) & (length > 2.0 * work.spacing[near])
    ce, length = ce[long_], length[long_]
    if exclude is not None:
        keep = ~np.isin(ce, exclude)
        ce, length = ce[keep], length[keep]
    if len(ce) == 0:
        return 0
    # one split edge per face: an edge is taken if it is the longest candidate of both faces
    elen = np.full(len(e), -1.0)
    elen[ce] = length + 1e-12 * ce / len(e)  # deterministic ties
    best = np.argmax(elen[fe], axis=1)
    best_edge = fe[np.arange(nf), best]
    votes = np.bincount(best_edge[elen[best_edge] > 0], minlength=len(e))
    take = np.flatnonzero(votes == 2)
    room = cap_v - nv
    if len(take) > room:
        take = np.sort(take[np.argsort(-elen[take])[:room]])
    if len(take) == 0:
        return 0
    # the two faces of each taken edge, with the local corner index of the edge
    slot = np.flatnonzero(np.isin(fe.ravel(), take))
    fi, k = slot // 3, slot % 3
    eid = fe[fi, k]
    order = np.argsort(eid, kind="stable")
    fi, k, eid = fi[order], k[order], eid[order]
    m_id = nv + np.searchsorted(take, eid)
    va, vb, vc = f[fi, k], f[fi, (k + 1) % 3], f[fi, (k + 2) % 3]
    new_x = 0.5 * (x[e[take, 0]] + x[e[take, 1]])
    child1 = np.stack([va, m_id, vc], axis=1)
    child2 = np.stack([m_id, vb, vc], axis=1)
    faces = f.copy()
    faces[fi] = child1
    faces = np.concatenate([faces, child2])
    parent = np.concatenate([np.arange(nf), fi])  # parent face of every face
    x_new = np.concatenate([x, new_x])
    # a sub-face may no longer share a vertex with a face that touched its parent: list those
    # pairs with fresh gaps. If the parent overlapped such a face (a fold between faces that
    # share a vertex), the split would expose it: those edges are not split.
    nf2 = len(faces)
    nv2 = len(x_new)
    child_of = np.full(nf, -1)
    child_of[fi] = np.arange(nf, nf2)
    kids = np.concatenate([fi, np.arange(nf, nf2)])
    kid_edge = np.full(nf2, -1)
    kid_edge[kids] = np.concatenate([eid, eid])
    vf_ptr2, vf2 = mesh.vertex_face_csr(faces, nv2)
    corners = f[parent[kids]].ravel()
    owner = np.repeat(kids, 3)
    cnt = vf_ptr2[corners + 1] - vf_ptr2[corners]
    ci, cj = np.repeat(owner, cnt), vf2[_csr_slots(vf_ptr2, corners)]
    # ... and the siblings of those (a neighbour split too may have moved off the corner)
    sib = np.where(parent[cj] != cj, parent[cj], child_of[np.minimum(cj, nf - 1)])
    sib = np.where((cj < nf) & (child_of[np.minimum(cj, nf - 1)] < 0), -1, sib)
    has = sib >= 0
    ci, cj = np.concatenate([ci, ci[has]]), np.concatenate([cj, sib[has]])
    fa, fb = faces[ci], faces[cj]
    share = np.zeros(len(ci), dtype=bool)
    for u in range(3):
        for w in range(3):
            share |= fa[:, u] == fb[:, w]
    ci, cj = ci[~share], cj[~share]
    lo = hi = gap = np.zeros(0, dtype=np.int64)
    if len(ci):
        key = np.unique(np.minimum(ci, cj) * np.int64(nf2) + np.maximum(ci, cj))
        lo, hi = key // nf2, key % nf2
        gap = collision.pair_gaps(x_new, faces, lo, hi)
        bad = gap < 10 * SKIN
        if bad.any():
            be = np.unique(np.concatenate([kid_edge[lo[bad]], kid_edge[hi[bad]]]))
            be = be[be >= 0]
            if depth >= 2:
                return 0
            ex = be if exclude is None else np.union1d(exclude, be)
            return _refine_contact(state, work, params, ex, depth + 1)
    rest = _rest_after_splits(x_new, faces, e, state.rest, take)
    state.vertices = x_new
    state.faces = faces
    state.fixed = np.concatenate([state.fixed, np.zeros(len(take), dtype=bool)])
    state.point_id = np.concatenate([state.point_id, np.full(len(take), -1, dtype=np.int64)])
    state.rest = rest
    # caches: a sub-face lies inside its parent, so it inherits the parent's point budget,
    # travel and pair rows (every bound on the parent's points holds for the sub-face's)
    for name in ("r_point", "c_point", "age", "travel", "built"):
        setattr(work, name, getattr(work, name)[parent])
    pi, pj = work.pi, work.pj
    si, sj = child_of[pi] >= 0, child_of[pj] >= 0
    sb = si & sj
    work.pi = np.concatenate([pi, child_of[pi[si]], pi[sj], child_of[pi[sb]]])
    work.pj = np.concatenate([pj, pj[si], child_of[pj[sj]], child_of[pj[sb]]])
    work.pdist = np.concatenate([work.pdist, work.pdist[si], work.pdist[sj], work.pdist[sb]])
    work.pacc = np.concatenate([work.pacc, work.pacc[si], work.pacc[sj], work.pacc[sb]])
    work.connectivity(state)
    if len(lo):
        work.pi = np.concatenate([work.pi, lo])
        work.pj = np.concatenate([work.pj, hi])
        work.pdist = np.concatenate([work.pdist, gap])
        work.pacc = np.concatenate([work.pacc, np.zeros(len(lo))])
    work.mobility_dirty = True
    return len(take)


def _spread(x, f, d, radius):
    """Per face, an upper bound of the relative displacement |d_a - d_b| between its vertices
    and those of any face within `radius` of it (for a pair, one of the two faces' bounds is
    enough, which is all the pair argument needs).

    Faces up to twice the median size use a grid of cells of size radius + 4·r_small: the
    displacements in the 27 cells around a face's first vertex include those of every small
    face within radius; their spread is min(box diagonal, 2·largest |d|). Larger faces use the
    global bound 2·max |d|. Returns (rho per face, cell index per vertex, neighbour table)."""
    c, r = collision.face_spheres(x[f])
    r_small = 2.0 * float(np.median(r))
    g = radius + 4.0 * r_small + 1e-12
    ijk = np.floor(x / g).astype(np.int64)
    ijk -= ijk.min(axis=0) - 1
    span = ijk.max(axis=0) + 2
    key = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.concatenate([[True], ks[1:] != ks[:-1]])
    starts = np.flatnonzero(first)
    ukeys = ks[starts]
    vcell = np.empty(len(x), dtype=np.int64)
    vcell[order] = np.cumsum(first) - 1
    ds = d[order]
    nrm = np.sqrt(np.einsum("ij,ij->i", ds, ds))
    lo = np.minimum.reduceat(ds, starts, axis=0)
    hi = np.maximum.reduceat(ds, starts, axis=0)
    mx = np.maximum.reduceat(nrm, starts)
    off = np.array([(a * span[1] + b) * span[2] + e for a in (-1, 0, 1) for b in (-1, 0, 1) for e in (-1, 0, 1)])
    nk = ukeys[:, None] + off[None, :]
    pos = np.minimum(np.searchsorted(ukeys, nk), len(ukeys) - 1)
    nbr = np.where(ukeys[pos] == nk, pos, -1)
    safe = np.where(nbr >= 0, nbr, np.arange(len(ukeys))[:, None])
    nlo = lo[safe].min(axis=1)
    nhi = hi[safe].max(axis=1)
    nmx = mx[safe].max(axis=1)
    rho_cell = np.minimum(np.sqrt(((nhi - nlo) ** 2).sum(axis=1)), 2.0 * nmx)
    rho = rho_cell[vcell[f[:, 0]]]
    big = r > r_small
    if big.any():
        rho[big] = 2.0 * (float(nrm.max()) if len(nrm) else 0.0)
    # a face's own largest move also bounds the pair motion (together with the partner's)
    dn = np.sqrt(np.einsum("ij,ij->i", d, d))
    own = np.maximum(np.maximum(dn[f[:, 0]], dn[f[:, 1]]), dn[f[:, 2]])
    return np.minimum(rho, own), vcell, nbr


def _clamp(d, s, lim):
    """Scale rows of d (lengths s) down to at most lim, in place."""
    big = s > lim
    if big.any():
        d[big] *= (lim[big] / np.maximum(s[big], 1e-300))[:, None]


def _face_motion(d, f):
    """Per face: max vertex displacement m, mean displacement, and spread max |d_i - mean|."""
    df = d[f]  # F×3×3
    n = np.sqrt(np.einsum("fkj,fkj->fk", df, df))
    mean = df.mean(axis=1)
    dev = df - mean[:, None]
    spread = np.sqrt(np.einsum("fkj,fkj->fk", dev, dev)).max(axis=1)
    return n.max(axis=1), mean, spread


def _pair_motion(d, f, pi, pj):
    """Upper bound of max |d_a - d_b| over a in face pi, b in face pj (per pair)."""
    m, mean, spread = _face_motion(d, f)
    dm = mean[pi] - mean[pj]
    rel = spread[pi] + spread[pj] + np.sqrt(np.einsum("ij,ij->i", dm, dm))
    return np.minimum(rel, m[pi] + m[pj])


def _guard_pairs(state: FoilState, work: _Work, d: np.ndarray):
    """Make the move d safe for the listed face pairs.

    A pair whose accumulated relative motion (plus this step's bound) stays below its gap
    cannot have met (continuous argument). The others (the flagged pairs) are tested exactly at
    the end of the step; the vertices of intersecting pairs are held back (d = 0) and the test
    repeats, so no listed pair intersects after the step. Returns (rel, flagged)."""
    f = state.faces
    npairs = len(work.pi)
    if npairs == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    x = state.vertices
    for rounds in range(10):
        rel = _pair_motion(d, f, work.pi, work.pj)
        flagged = (rel > 0) & (work.pacc + rel >= 0.999 * work.pdist - SKIN)
        k = np.flatnonzero(flagged)
        if len(k) == 0:
            return rel, flagged
        gap = collision.pair_gaps(x + d, f, work.pi[k], work.pj[k])
        hit = gap < SKIN
        if not hit.any():
            return rel, flagged
        held = np.unique(np.concatenate([f[work.pi[k[hit]]].ravel(), f[work.pj[k[hit]]].ravel()]))
        d[held] = 0.0
        if rounds == 8:
            d[:] = 0.0
    rel = _pair_motion(d, f, work.pi, work.pj)
    return rel, (rel > 0) & (work.pacc + rel >= 0.999 * work.pdist - SKIN)


def _index_set(index: np.ndarray, n: int) -> np.ndarray:
    """np.unique of indices in [0, n), by a mask instead of a sort: the faces around the moving
    vertices, every round of a check."""
    mask = np.zeros(n, dtype=bool)
    mask[index] = True
    return np.flatnonzero(mask)


def _incident_faces(work: _Work, verts: np.ndarray) -> np.ndarray:
    """The faces around the given vertices, sorted, each once."""
    return _index_set(work.vf[_incident_slots(work, verts)], len(work.vf) // 3)  # vf lists each face 3 times


def _incident_slots(work: _Work, verts: np.ndarray) -> np.ndarray:
    """Positions in work.vf of the faces around the given vertices (vectorized CSR gather)."""
    return _csr_slots(work.vf_ptr, verts)


def _csr_slots(ptr: np.ndarray, verts: np.ndarray) -> np.ndarray:
    starts = ptr[verts]
    counts = ptr[verts + 1] - starts
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offs = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return np.arange(total) + offs


def _topology(state: FoilState, work: _Work) -> Topology:
    """The foil's topology, rebuilt when its faces have changed (refinement, flips)."""
    cached = work.star_topology
    if cached is None or cached.faces.shape != state.faces.shape or not np.array_equal(cached.faces, state.faces):
        cached = work.star_topology = Topology(state.faces, len(state.vertices))
    return cached


def _hold_folding_stars(state: FoilState, work: _Work, d: np.ndarray, rounds: int = 8) -> None:
    """Hold back (in place, d = 0) the moving vertices around every star of faces that the move
    d would make cross itself (``selfguard.star_failures``: faces sharing a vertex or an edge
    meeting beyond it), until none does. Holding only removes motion and the state before the
    move is embedded, so this ends, at worst with the whole move dropped."""
    x = state.vertices
    topo = _topology(state, work)
    for _ in range(rounds):
        moving = d.any(axis=1)
        if not moving.any():
            return
        around = topo.spread_to_neighbours(moving.astype(float)) > 0
        y = x + d
        f = topo.faces
        cross = np.cross(y[f[:, 1]] - y[f[:, 0]], y[f[:, 2]] - y[f[:, 0]])
        failing = selfguard.star_failures(y, topo, cross, np.flatnonzero(around))
        if len(failing) == 0:
            return
        bad = np.zeros(len(x), dtype=bool)
        bad[failing] = True
        d[(topo.spread_to_neighbours(bad.astype(float)) > 0) & moving] = 0.0
    d[:] = 0.0


def _snap(state: FoilState, work: _Work, params: FoilParams, unit_ref: np.ndarray) -> np.ndarray:
    """Snap free vertices onto unclaimed cloud points within the snapping tolerance, only where
    the straight path is safe. Returns the snap displacement per vertex."""
    x, f = state.vertices, state.faces
    nv = len(x)
    tol = params.snapping_tolerance
    out = np.zeros(nv)
    n = len(work.q)
    for _ in range(params.max_nn_snapping_iterations):
        free = ~state.fixed
        # A vertex whose face keeps a point budget >= tol has no foreign point within tol.
        near = work.vmax(work.r_point) < tol
        cand = np.flatnonzero(free & near)
        if len(cand) == 0:
            break
        kq = min(4, n)
        dq, jq = work.tree.query(x[cand], k=kq, distance_upper_bound=tol)
        dq, jq = dq.reshape(len(cand), kq), jq.reshape(len(cand), kq)
        ok = jq < n
        ok[ok] &= ~work.claimed[jq[ok]]
        has = ok.any(axis=1)
        if not has.any():
            break
        col = np.argmax(ok, axis=1)
        r = np.arange(len(cand))
        v, pt, dist = cand[has], jq[r, col][has], dq[r, col][has]
        short = dist < 0.45 * work.pair_radius  # below L/2, the unlisted-pair account
        v, pt, dist = v[short], pt[short], dist[short]
        if len(v) == 0:
            break
        # one vertex per point (the closest)
        order = np.lexsort((dist, pt))
        v, pt, dist = v[order], pt[order], dist[order]
        first = np.concatenate([[True], pt[1:] != pt[:-1]])
        v, pt, dist = v[first], pt[first], dist[first]
        # one snapping vertex per face (the closest): accepted iff it wins all its faces
        key = np.full(nv, np.inf)
        key[v] = dist + 1e-15 * v  # deterministic tie-break
        corner = np.argmin(key[f], axis=1)
        winner = f[np.arange(len(f)), corner]
        has_win = np.isfinite(key[winner])
        wins = np.bincount(winner[has_win], minlength=nv)
        deg = np.diff(work.vf_ptr)
        acc = wins[v] == deg[v]
        v, pt, dist = v[acc], pt[acc], dist[acc]
        if len(v) == 0:
            break
        # path safety: every incident face must keep a clearance above the snap distance,
        # ignoring the target point, and the face-pair guard must cover the move
        slots = _incident_slots(work, v)
        fi = work.vf[slots]
        counts = work.vf_ptr[v + 1] - work.vf_ptr[v]
        owner = np.repeat(np.arange(len(v)), counts)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        xn = x.copy()
        xn[v] = work.q[pt]
        tri_old = x[f[fi]]
        cp = collision.point_clearance(tri_old, state.point_id[f[fi]], work.tree, work.q, work.cap, extra=pt[owner])
        _, a_new, u_new = forces.face_geometry(xn, f[fi])
        good = (
            (cp > dist[owner] * 1.001 + SKIN)
            & (a_new > MIN_FACE_AREA)
            & (np.einsum("ij,ij->i", u_new, unit_ref[fi]) > MAX_TURN_COS)
        )
        okv = np.ones(len(v), dtype=bool)
        np.logical_and.at(okv, owner, good)
        # unlisted pairs: a snap moves only its own faces, by dist, which must fit in their
        # accounts (otherwise the snap waits until their rows are rebuilt)
        half = 0.5 * work.pair_radius
        over = np.zeros(len(f), dtype=bool)
        over[fi] = work.travel[fi] + dist[owner] >= half
        okv &= ~np.logical_or.reduceat(over[fi], starts)
        # listed face pairs: the snap moves of both faces must fit in the pair's gap
        if len(work.pi) and okv.any():
            ms = np.zeros(len(f))
            ms[fi] = np.where(okv[owner], dist[owner], 0.0)
            bad = (ms[work.pi] + ms[work.pj] > 0) & (work.pacc + ms[work.pi] + ms[work.pj] >= 0.999 * work.pdist - SKIN)
            if bad.any():  # a fresh distance may show there is room after all
                kb = np.flatnonzero(bad)
                work.pdist[kb] = collision.pair_gaps(x, f, work.pi[kb], work.pj[kb])
                work.pacc[kb] = 0.0
                bad = (ms[work.pi] + ms[work.pj] > 0) & (
                    work.pacc + ms[work.pi] + ms[work.pj] >= 0.999 * work.pdist - SKIN
                )
            if bad.any():
                bf = np.zeros(len(f), dtype=bool)
                bf[work.pi[bad]] = True
                bf[work.pj[bad]] = True
                okv &= ~np.logical_or.reduceat(bf[fi], starts)
        if okv.any():  # guard 3: the stars around the snapping vertices stay embedded
            d_snap = np.zeros_like(x)
            d_snap[v[okv]] = work.q[pt[okv]] - x[v[okv]]
            _hold_folding_stars(state, work, d_snap)
            okv &= d_snap[v].any(axis=1)
        if not okv.any():
            break
        sel = okv[owner]
        fs, dd = fi[sel], dist[owner[sel]]
        v, pt, dist = v[okv], pt[okv], dist[okv]
        x[v] = work.q[pt]
        state.fixed[v] = True
        state.point_id[v] = pt
        work.claimed[pt] = True
        work.r_point[fs] = work.c_point[fs] = np.maximum(cp[sel] - dd, 0.0)
        ms = np.zeros(len(f))
        ms[fs] = dd
        work.travel += ms
        if len(work.pi):
            work.pacc += ms[work.pi] + ms[work.pj]
        out[v] = np.maximum(out[v], dist)
        work.mobility_dirty = True
    return out


def wrap(
    points,
    params: FoilParams | None = None,
    on_iteration: Callable | None = None,
    test_vertices=None,
) -> FoilResult:
    """Wrap a point cloud with the flexible foil (Steps 1–4; Step 5 is ``geometry.validate_surface``).

    on_iteration(k, vertices, stats) is called for k = 0 (the refined hull) and after every
    iteration, vertices in the cloud's coordinates; returning False stops the run cleanly.
    """
    params = FoilParams() if params is None else params
    state = start(points, params, test_vertices=test_vertices)
    hist = [initial_stats(state, points, params)]
    stopped = False
    if on_iteration is not None and on_iteration(0, state.to_cloud(), hist[0]) is False:
        stopped = True
    if not stopped:
        step(state, points, params, on_iteration=on_iteration, history=hist)
        stopped = bool(getattr(state, "_stopped", False))
    return FoilResult(
        vertices=state.to_cloud(),
        faces=state.faces.copy(),
        iterations=state.iteration,
        history=_stack_history(hist),
        warnings=list(state.warnings),
        state=state,
        converged=state.converged,
        stopped=stopped,
    )


def _stack_history(hist: list) -> dict:
    if not hist:
        return {}
    out = {}
    for key in hist[0]:
        vals = [h[key] for h in hist]
        out[key] = np.stack(vals) if isinstance(vals[0], np.ndarray) else np.asarray(vals)
    return out


__all__ = ["FoilError", "FoilResult", "FoilState", "continue_from", "initial_stats", "start", "step", "wrap"]
