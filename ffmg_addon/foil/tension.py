"""The tension foil: a soap film under pressure, remeshed as it moves.

``wrap(points, TensionParams())`` runs it; ``foil.wrap(points, FoilParams(membrane='TENSION'))``
runs it with the scene's settings (``params.tension_params``), and Blender's operators drive
``start`` / ``iterate`` themselves. It is a second membrane model beside the paper's
edge springs (``simulate.wrap``): the film's force is the pressure's volume gradient against
surface tension's area gradient (Surface Evolver's model), so a free span between contacts is a
spherical cap of radius R = 2γ/p (Young–Laplace) instead of a net of tension-only springs that
crumples where it is compressed. Within R of the points the film is slack (the pressure falls
toward a point), so it spans between points close together almost flat.

``start(points, params, initial=(vertices, faces), iteration=k)`` goes on from a closed mesh
(a stored foil's last iteration, or the user's edit of it) at iteration k, so the pressure ramp
continues where it was; the mesh is checked against the three promises first (``edited``).

Start: the convex hull of the cloud, scaled by 1% about its centroid (so every point is
strictly inside), split to the target edge length and remeshed. Then each iteration

1. proposes a move: the pressure-and-tension forces of ``membrane`` through the linearly
   implicit step, plus tangential relaxation, capped at ``m_tol`` per vertex;
2. keeps the promises: vertices whose move would take a face across a point
   (``contact.PointLists``), a star of faces across itself or faces that share no vertex into
   each other (``selfguard``), or turn a face over, are halved, then held, until every check
   passes;
3. every ``remesh_every`` iterations, remeshes (``remesh``): splits, collapses and flips; opens
   holes where two sheets meet across open space; pinches needles off (``pinch``: a lone point
   ends in a small octahedron of its own, held still); each change checked the same way.

Lengths are in the cloud normalised so that its bounding box's diagonal is 2√3 (a cube
cloud spans [−1, 1]³, the paper's Step 1; other shapes keep their proportions).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.topology import Topology
from ..params import param
from ..params import validate as validate_params
from . import contact, edited, holes, hull_mesh, implicit, membrane, mesh, pinch, remesh, selfguard
from .mesh import FoilError

SKIN = 1e-6
ROUNDS = 8
HALVINGS = 4
# Largest turn of a face normal in one iteration (cosine)
TURN_COS = 0.5
# Inflation of the hull at the start, about its centroid
START_SCALE = 1.01
DIAGONAL = 2.0 * np.sqrt(3.0)


@dataclass
class TensionParams:
    """The tension foil's settings; lengths are fractions of the cloud's bounding-box diagonal."""

    curvature_radius: float = param(
        1.0 / 20.0,
        "Radius of the free film between contacts (R = 2γ/p), as a fraction of the cloud's "
        "diagonal: the foil bridges gaps narrower than about 2R and lines wider ones. 1/20 is "
        "the alpha of the alpha wrap it is compared with",
        min=1e-3,
        max=10.0,
    )
    edge_length: float = param(
        1.0 / 70.0,
        "Target edge length of the remeshed foil, as a fraction of the cloud's diagonal",
        min=1e-3,
        max=0.5,
    )
    max_step: float = param(
        0.016 / DIAGONAL,
        "Largest move of a vertex in one iteration, as a fraction of the diagonal (the paper's "
        "m_tol in its normalised cloud)",
        # the bounds of the paper's m_tol (1e-6 to 1 in its normalised cloud), which maps here
        min=1e-6 / DIAGONAL,
        max=1.0 / DIAGONAL,
    )
    max_iterations: int = param(200, "Iterations at most", min=0, max=100000)
    tolerance: float = param(
        1e-5 / DIAGONAL,
        "The run has converged when no vertex moves farther than this in an iteration, as a fraction of the diagonal",
        min=0.0,
        max=1.0,
    )
    pressure_increment: float = param(
        0.03, "Pressure ramp per iteration (full pressure after 1/increment iterations)", min=0.0, max=1.0
    )
    relax: float = param(
        0.5,
        "Tangential relaxation per iteration (0–1): slides vertices within the surface toward "
        "the centre of their neighbours, keeping triangles near-equilateral",
        min=0.0,
        max=1.0,
    )
    remesh_every: int = param(1, "Remesh (split, collapse, flip) every this many iterations; 0 never", min=0, max=1000)


# The pressure, in the normalised cloud (the paper's (pr_out − pr_in)·scaling at its defaults):
# it sets the time scale only; the shape of the film depends on R = 2γ/p.
PRESSURE = 5.0
# The share of the pressure left at a point (see ``iterate``)
NEAR_PRESSURE = 0.25
# The paper's time step (Δt); shortened each iteration so the pressure's own move is m_tol
DT = 0.03


def normalisation(p: np.ndarray):
    lo, hi = p.min(axis=0), p.max(axis=0)
    centre = 0.5 * (lo + hi)
    diag = float(np.linalg.norm(hi - lo))
    if diag <= 0:
        raise FoilError("All points of the cloud are at the same position: there is nothing to wrap")
    s = diag / DIAGONAL
    return centre, np.array([s, s, s])


class Work:
    """Trees, topology, guards and the solver of one run."""

    def __init__(self, q: np.ndarray, x: np.ndarray, faces: np.ndarray, params):
        self.q = q
        self.tree = cKDTree(q)
        self.skin = SKIN
        self.points = contact.PointLists(q, self.tree, reach=3.0 * params.max_step * DIAGONAL, skin=SKIN)
        self.selfg = selfguard.SelfGuard(skin=SKIN)
        self.topo = Topology(faces, len(x))
        self.stepper = implicit.ImplicitStepper(self.topo.edges, len(x))
        self.points.reset(x, faces)
        self._pending = None

    def face_moves(self, d, faces=None):
        n = np.sqrt(np.einsum("ij,ij->i", d, d))
        f = self.topo.faces if faces is None else faces
        return np.maximum(np.maximum(n[f[:, 0]], n[f[:, 1]]), n[f[:, 2]])

    def point_clearance(self):
        return self.points.clearance()

    # ------------------------------------------------------------------ steps
    def check_move(self, x, d, y_cross, scope=None):
        """Culprit vertices (bool V) of the step d, checking the faces around ``scope`` (the
        vertices whose move changed since the last check; all moving ones if None)."""
        topo = self.topo
        f = topo.faces
        nv = len(x)
        moved = d.any(axis=1)
        m = self.face_moves(d)
        self.points.rebuild(x, f, self.points.expired(m))
        bad_face = self.points.unsafe_faces(x, f, d, m)
        culprit = np.zeros(nv, dtype=bool)
        culprit[f[bad_face].ravel()] = True
        y = x + d
        changed = moved if scope is None else scope
        around = topo.spread_to_neighbours(changed.astype(float)) > 0
        bad_star = selfguard.star_failures(y, topo, y_cross, np.flatnonzero(around))
        if len(bad_star):
            s = np.zeros(nv, dtype=bool)
            s[bad_star] = True
            culprit |= topo.spread_to_neighbours(s.astype(float)) > 0
        moved_faces = topo.faces_of(np.flatnonzero(changed))
        culprit[self.selfg.check(y, topo, moved_faces)] = True
        return culprit & moved, m

    def commit_move(self, m):
        self.points.advance(m)

    # ------------------------------------------------------------------ topology changes
    def try_change(self, x, topo, change: remesh.Change, motion, points_move: bool):
        """Old-indexed vertices whose region fails a check if ``change`` were made; ``motion``
        is the straight-line motion of the old vertices it amounts to (checked against the
        points if ``points_move``)."""
        bad_old = np.zeros(topo.n_vertices, dtype=bool)
        if points_move:
            m = self.face_moves(motion, topo.faces)
            self.points.rebuild(x, topo.faces, self.points.expired(m))
            bad_face = self.points.unsafe_faces(x, topo.faces, motion, m)
            bad_old[topo.faces[bad_face].ravel()] = True
        y = change.vertices
        new_topo = Topology(change.faces, len(y))
        if not new_topo.manifold:
            return np.flatnonzero(motion.any(axis=1))
        old_of_new = np.full(len(y), -1, dtype=np.int64)
        kept = change.vertex_map >= 0
        old_of_new[change.vertex_map[kept]] = np.flatnonzero(kept)
        changed_faces = np.flatnonzero(change.parent < 0)
        touched = np.zeros(len(y), dtype=bool)
        touched[change.faces[changed_faces].ravel()] = True
        frame = membrane.FaceFrame(y, change.faces)
        bad_new = np.zeros(len(y), dtype=bool)
        bad_new[selfguard.star_failures(y, new_topo, frame.cross, np.flatnonzero(touched))] = True
        bad_new[self.selfg.check(y, new_topo, changed_faces)] = True
        ob = old_of_new[np.flatnonzero(bad_new)]
        bad_old[ob[ob >= 0]] = True
        self._pending = (change, new_topo)
        return np.flatnonzero(bad_old)

    def apply_change(self, change: remesh.Change):
        """Make the change: new topology, point lists carried over."""
        if self._pending is not None and self._pending[0] is change:
            topo = self._pending[1]
        else:
            topo = Topology(change.faces, len(change.vertices))
        self._pending = None
        if not topo.manifold:
            raise RuntimeError("the foil stopped being a closed oriented 2-manifold")
        self.topo = topo
        self.stepper = implicit.ImplicitStepper(topo.edges, len(change.vertices))
        self.points.remap(change.parent, change.vertices, change.faces, np.zeros(0, dtype=np.int64))


class TensionState:
    def __init__(self, vertices, faces, centre, half, n_points):
        self.vertices = vertices
        self.faces = faces
        self.centre = centre
        self.half = half
        self.n_points = n_points
        self.iteration = 0
        self.ramp = 0.0
        self.converged = False
        self.warnings = []
        self.guess = None

    def to_cloud(self, x=None):
        x = self.vertices if x is None else x
        return x * self.half + self.centre


def start(points, params, initial=None, iteration: int = 0, what: str = "the start mesh"):
    """The state and work of a run: from the convex hull (``initial`` None), or from the closed
    mesh ``initial`` = (vertices V×3, triangles F×3) in the cloud's coordinates, which must keep
    the three promises (``edited.MeshRefused`` otherwise). ``iteration`` is the iteration the
    state is at (the pressure ramp goes on from it); ``what`` names the mesh in a refusal."""
    p = mesh.check_points(points)
    centre, half = normalisation(p)
    q = mesh.unique_points((p - centre) / half)
    flat = False
    if initial is None:
        x, faces, _pid, flat = mesh.initial_hull(q, inflate=4.0 * SKIN * 1e3)
        x, faces = hull_mesh.mesh_hull(x, faces, params.edge_length * DIAGONAL)
        c = q.mean(axis=0)
        x = c + START_SCALE * (x - c)
    else:
        v, faces = _initial_mesh(initial, p, what)
        x = (v - centre) / half
    state = TensionState(x, np.asarray(faces, dtype=np.int64), centre, half, len(p))
    state.iteration = int(iteration)
    inc = params.pressure_increment
    state.ramp = 0.0 if state.iteration == 0 else 1.0 if inc <= 0 else min(1.0, state.iteration * inc)
    work = Work(q, x, state.faces, params)
    if flat:
        state.warnings.append("The cloud is flat or nearly flat: it is wrapped as a thin closed slab")
    return state, work, q


def _initial_mesh(initial, p, what):
    """A caller's closed mesh as (vertices, outward triangles), checked against the cloud p."""
    v, f = edited.read_mesh(initial)
    edited.require(v, f, p, what)
    return v, f


def _apply(state, work, change):
    work.apply_change(change)
    state.vertices = change.vertices
    state.faces = change.faces
    state.guess = None


# Each remeshing pass as (operation, rounds at most): a round changes an independent set of
# edges, so a few rounds reach the edges a first round had to leave.
def _remesh(state, work, target: float, radius: float):
    """Split, collapse, flip and zip toward edges of length ``target``, open holes where sheets
    meet across open space (the film, of reach ``radius``, gets there only through openings
    wider than 2·radius), and pinch off needles; each change checked."""
    passes = (
        (lambda: remesh.split_long(state.vertices, work.topo, target), 4),
        (lambda: remesh.collapse_short(state.vertices, work.topo, target, work), 2),
        (lambda: remesh.flip_edges(state.vertices, work.topo, work), 2),
        (lambda: remesh.zip_folds(state.vertices, work.topo, target, work), 3),
    )
    for propose, rounds in passes:
        for _ in range(rounds):
            change = propose()
            if change is None:
                break
            _apply(state, work, change)
    # a new hole opens only where a ball of radius R passes (alpha wrapping's rule); a flap or a
    # hole's rim with no point within an edge of it has nothing between its sheets, and goes
    cut = holes.open_holes(state.vertices, work.topo, target, radius, work.tree, work)
    if cut is None and target < radius:
        cut = holes.open_holes(state.vertices, work.topo, target, radius, work.tree, work, reach=target)
    if cut is not None:
        _apply(state, work, cut)
    needles = pinch.pinch_off(state.vertices, work.topo, target, work.tree, work.skin, work)
    if needles is not None:
        _apply(state, work, needles)


def _cap(d, cap):
    s = np.sqrt(np.einsum("ij,ij->i", d, d))
    over = s > cap
    d[over] *= (cap / s[over])[:, None]
    return d


def _guarded_move(state, work, d, frame_old):
    """Apply the largest part of d the guards accept; returns the move made. Vertices at fault
    are halved, up to HALVINGS times, then held (their move set to zero) until every check
    passes; holding only ever removes motion, so this ends. After the first round only the
    faces around vertices whose move changed are checked again (the rest passed as they are)."""
    x = state.vertices
    topo = work.topo
    f = topo.faces
    nv = len(x)
    halvings = np.zeros(nv, dtype=np.int64)
    scope = None
    for rnd in range(4 * ROUNDS):
        if not d.any():
            return d
        y = x + d
        frame_new = membrane.FaceFrame(y, f)
        culprit, m = work.check_move(x, d, frame_new.cross, scope)
        turn = np.einsum("ij,ij->i", frame_new.normal, frame_old.normal)
        bad_turn = (turn < TURN_COS) | (frame_new.double_area <= 1e-14 * np.maximum(frame_old.double_area, 1e-300))
        if bad_turn.any():
            culprit[f[bad_turn].ravel()] = True
            culprit &= d.any(axis=1)
        if not culprit.any():
            work.commit_move(m)
            state.vertices = y
            return d
        idx = np.flatnonzero(culprit)
        hold = (halvings[idx] >= HALVINGS) | (rnd >= ROUNDS)
        d[idx] *= np.where(hold, 0.0, 0.5)[:, None]
        halvings[idx] += 1
        scope = culprit
    d[:] = 0.0
    return d


def _slack_pressure(x, work, p: float, radius: float, target: float):
    """The pressure per vertex, as a function of the vertices' mean curvature (``membrane.forces``).

    The film is slack near the points: within R of the nearest point the pressure falls with the
    distance, to NEAR_PRESSURE of itself at a point, so between points close together the film
    spans almost flat (radius up to R / NEAR_PRESSURE, like alpha wrapping's flat triangles)
    instead of sagging in caps of radius R onto the points behind them. Farther than R from every
    point the pressure is whole, so the film still enters every opening wider than 2R. Not in a
    concave corner, though: where the film, its mean curvature averaged over about R, curves
    inward more tightly than a fillet of radius 2R (as under a focal body's cap), a slack film
    would round the corner far wider than alpha wrapping's ball of radius R does; there the
    pressure is whole again, fully once the fillet is as tight as R."""
    nearest, _ = work.tree.query(x, distance_upper_bound=radius)
    share = np.clip(nearest / radius, NEAR_PRESSURE, 1.0)
    topo = work.topo
    adjacency = topo.adjacency()
    # averaging with the neighbours n times spreads over about √n edges: R is (R / target)² steps
    steps = int(min(16, np.ceil((radius / target) ** 2)))
    one_plus_degree = topo.degree + 1.0

    def pressure(curvature):
        h = curvature
        for _ in range(steps):
            h = (adjacency @ h + h) / one_plus_degree
        # 0 where the averaged curvature is above −1/(4R), 1 from −1/(2R) on
        corner = np.clip((-h - 0.25 / radius) / (0.25 / radius), 0.0, 1.0)
        return p * (share + corner * (1.0 - share))

    return pressure


def iterate(state, work, params):
    x = state.vertices
    f = work.topo.faces
    nv = len(x)
    k = state.iteration + 1
    inc = params.pressure_increment
    state.ramp = 1.0 if inc <= 0 else min(1.0, k * inc)
    p = -PRESSURE * state.ramp
    gamma = 0.5 * PRESSURE * params.curvature_radius * DIAGONAL
    m_tol = params.max_step * DIAGONAL
    frame = membrane.FaceFrame(x, f)
    radius = params.curvature_radius * DIAGONAL
    pressure = _slack_pressure(x, work, p, radius, params.edge_length * DIAGONAL)
    force, varea, normal = membrane.forces(x, f, frame, pressure, gamma)
    w = membrane.edge_weights(frame, work.topo.face_edge, work.topo.n_edges)
    kappa = 0.5 * gamma * np.maximum(w, 0.0)
    c = np.maximum(varea, 0.05 * varea.mean())
    work.stepper.last = state.guess
    # Time step: the pressure alone moves a free, flat piece of foil by |p|·Δt an iteration;
    # beyond m_tol the cap would flatten every difference between vertices (all free ones
    # moving by m_tol whatever their forces: a vertex held by a point would see its
    # neighbours run on at full speed, making tents and folds). So Δt is shortened until the
    # pressure's own move is m_tol, and the cap trims only the few vertices tension moves faster.
    dt = DT if p == 0 else min(DT, m_tol / abs(p))
    relax = params.relax * membrane.relaxation(x, f, frame, normal, varea) if params.relax > 0 else 0.0
    free = np.ones(nv, dtype=bool)
    for _pass in range(2):
        d = work.stepper.step(force, c, kappa, dt, free) + relax
        d = _cap(d, m_tol)
        m = work.face_moves(d)
        work.points.rebuild(x, f, work.points.expired(m))
        held_back = work.points.hold_back(x, f, d, m, normal)
        # Vertices a point holds back are held in the solve too, so their neighbours move as
        # a film anchored there, not as if the anchor had moved on (that makes kinks, and the
        # kinks crumple the foil over the next iterations).
        cut = np.einsum("ij,ij->i", d - held_back, d - held_back) > 0.0625 * np.einsum("ij,ij->i", d, d)
        if _pass == 1 or not cut.any():
            d = held_back
            break
        free = ~cut
    state.guess = work.stepper.last
    d[pinch.frozen(work.topo)] = 0.0
    d = _guarded_move(state, work, d, frame)
    s = np.sqrt(np.einsum("ij,ij->i", d, d))
    max_disp = float(s.max()) if nv else 0.0
    state.iteration = k
    if params.remesh_every > 0 and k % params.remesh_every == 0:
        _remesh(state, work, params.edge_length * DIAGONAL, params.curvature_radius * DIAGONAL)
    if state.ramp >= 1.0 and max_disp < params.tolerance * DIAGONAL:
        state.converged = True
    return _stats(state, work, max_disp)


def initial_stats(state, work) -> dict:
    """The history entry of a state before it moves (iteration 0, or a run's starting mesh)."""
    return _stats(state, work, 0.0)


def _stats(state, work, max_disp):
    x = state.vertices
    f = work.topo.faces
    frame = membrane.FaceFrame(x, f)
    s = state.half[0]
    # the largest distance of a vertex to the cloud: a lower bound of the surface's, cheap
    # enough for every iteration (the exact surface-to-cloud distance is in geometry)
    far, _ = work.tree.query(x)
    e = work.topo.edges
    length = np.sqrt(np.einsum("ij,ij->i", x[e[:, 1]] - x[e[:, 0]], x[e[:, 1]] - x[e[:, 0]]))
    far_max = float(far.max()) * s
    return {
        "volume": float(np.einsum("ij,ij->", frame.a, frame.cross) / 6.0) * s**3,
        "area": float(frame.area.sum()) * s**2,
        "max_displacement": max_disp * s,
        "max_vertex_distance": far_max,
        # the names the paper's foil records (Blender keys them as curves): the same lower bound,
        # and each vertex's shortest edge averaged
        "max_point_distance": far_max,
        "mean_nn_distance": float(work.topo.vertex_edge_min(length).mean()) * s,
        "min_angle": float(np.degrees(frame.min_angles().min())),
        "n_vertices": len(x),
        "n_faces": len(f),
        "genus": work.topo.genus(),
        "ramp": state.ramp,
    }


@dataclass
class TensionResult:
    vertices: np.ndarray  # V×3 in the cloud's coordinates
    faces: np.ndarray  # F×3, outward
    iterations: int
    history: dict  # name -> array over iterations 0..iterations
    warnings: list = field(default_factory=list)
    converged: bool = False
    stopped: bool = False  # the callback asked to stop


def wrap(
    points,
    params: TensionParams | None = None,
    on_iteration: Callable | None = None,
    initial=None,
    iteration: int = 0,
) -> TensionResult:
    """Wrap a point cloud with the tension foil.

    on_iteration(k, vertices, faces, stats) is called for k = 0 (the meshed hull) and after
    every iteration, vertices in the cloud's coordinates (the faces change as the foil is
    remeshed); returning False stops the run cleanly. Every state it is shown encloses every
    point, is a closed oriented 2-manifold and does not intersect itself. ``initial`` and
    ``iteration``: as in ``start`` (then the first call is for k = ``iteration``)."""
    params = TensionParams() if params is None else params
    problems = validate_params(params)
    if problems:
        raise FoilError("Invalid foil settings: " + "; ".join(problems))
    state, work, _q = start(points, params, initial, iteration)
    rows = [_stats(state, work, 0.0)]
    stopped = (
        on_iteration is not None and on_iteration(state.iteration, state.to_cloud(), state.faces, rows[0]) is False
    )
    while not stopped and not state.converged and state.iteration < params.max_iterations:
        rows.append(iterate(state, work, params))
        if on_iteration is not None and on_iteration(state.iteration, state.to_cloud(), state.faces, rows[-1]) is False:
            stopped = True
    history = {key: np.asarray([r[key] for r in rows]) for key in rows[0]}
    return TensionResult(
        vertices=state.to_cloud(),
        faces=state.faces.copy(),
        iterations=state.iteration,
        history=history,
        warnings=list(state.warnings),
        converged=state.converged,
        stopped=stopped,
    )


__all__ = ["TensionParams", "TensionResult", "initial_stats", "iterate", "start", "wrap"]
