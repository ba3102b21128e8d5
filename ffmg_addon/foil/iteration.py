"""What both guards of the paper foil share in an iteration: the work derived from the state,
the proposed move (Steps 3 and 4 without the guards) and the iteration's statistics.

An iteration (``star_guard.iterate``, ``general_guard.iterate``) is: ``propose`` a move, let the
guard cut it down to what keeps the three promises and make it, snap, refine every
``REFINE_EVERY`` iterations, then ``finish`` (convergence test and the history entry).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.curvature import corner_angles
from . import forces, implicit, mesh
from .params import FoilParams
from .state import FoilState

# Contact refinement runs every this many iterations.
REFINE_EVERY = 5
# LOCAL_COM: each vertex's local centre is the mean of this many nearest cloud points, recomputed
# every LOCAL_AGE iterations (it moves little between them)
LOCAL_POINTS = 16
LOCAL_AGE = 5


class Work:
    """What an iteration derives from the state and the cloud, for either guard: trees over the
    points, the mesh's incidence (``connectivity``, again after each refinement), the mobility
    near fixed vertices, and the part of the motion both guards keep (``resume_motion``,
    ``kept_motion``). Each guard's subclass adds what only it uses."""

    # names of state.motion (see state.MOTION) this work takes up and hands back
    MOTION = ("solver_guess", "local_centres", "local_age")

    def __init__(self, state: FoilState, q: np.ndarray, points):
        self.points = points  # the caller's cloud, as given: the work serves only calls with it
        self.q = q  # the normalised cloud, duplicates merged
        self.tree = cKDTree(q)
        self.claimed = np.zeros(len(q), dtype=bool)  # points a fixed vertex sits on
        pid = state.point_id
        self.claimed[pid[pid >= 0]] = True
        self.com = q.mean(axis=0)
        # each point's distance to its nearest neighbour: refinement splits edges longer than
        # twice the spacing near them
        if len(q) > 1:
            self.spacing = self.tree.query(q, k=2)[0][:, 1]
        else:
            self.spacing = np.ones(len(q))
        self.cloud_tree = None  # the points in the cloud's coordinates (the history's distances)
        self.local_centres = None  # LOCAL_COM: per vertex, and how many iterations ago
        self.local_age = 0
        self.connectivity(state)
        self.mobility = np.ones(len(state.vertices))
        self.mobility_dirty = True

    def connectivity(self, state: FoilState) -> None:
        """Incidence of the state's faces: edges, incidence matrices, vertex–face and vertex–edge
        lists (CSR), and the implicit stepper on those edges."""
        x, f = state.vertices, state.faces
        nv = len(x)
        self.edges, self.face_edge = mesh.edge_topology(f, nv)
        self.S = forces.edge_incidence(self.edges, nv)
        self.T = forces.face_incidence(f, nv)
        self.A = mesh.adjacency(self.edges, nv)
        self.degree = np.asarray(self.A.sum(axis=1)).ravel()
        self.vf_ptr, self.vf = mesh.vertex_face_csr(f, nv)
        self.stepper = implicit.ImplicitStepper(self.edges, nv)
        ends = self.edges.ravel()
        self.ve = np.argsort(ends, kind="stable") // 2
        self.ve_ptr = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=nv))])

    def fits(self, state: FoilState, points) -> bool:
        """Whether this work can serve a call on ``state`` with ``points``: the same cloud object,
        and the state's topology the one it was built for."""
        return self.points is points and len(self.edges) == len(state.rest)

    def renew(self, params: FoilParams) -> None:
        """Take up the settings of a new call (Blender's Step Foil passes the current ones)."""

    def face_normals(self, state: FoilState):
        """(area-weighted normals F×3, face areas F) at the state's vertices."""
        cross, farea, _ = forces.face_geometry(state.vertices, state.faces)
        return cross, farea

    def resume_motion(self, motion: dict) -> None:
        """Take up the run's motion where it was kept (a state loaded, or new work for a new
        call); arrays that no longer fit the foil are dropped by their users."""
        self.stepper.last = motion.get("solver_guess")
        self.local_centres = motion.get("local_centres")
        self.local_age = int(motion.get("local_age", 0))

    def kept_motion(self) -> dict:
        """The motion to keep in the state after an iteration (no copies: the iterations after it
        replace these arrays rather than change them); None for nothing to keep."""
        kept = {"solver_guess": self.stepper.last, "local_centres": self.local_centres}
        if self.local_centres is not None:
            kept["local_age"] = np.int64(self.local_age)
        return kept

    def update_mobility(self, state: FoilState, strength: float) -> np.ndarray:
        """Per vertex, 1 − exp(−strength·hops to the nearest fixed vertex) (0 on fixed ones): the
        distance factor that lets the foil move less next to where it is pinned."""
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


def keep_motion(state: FoilState, work: Work) -> None:
    """Point state.motion at the work's motion after an iteration. Motion the running guard does
    not use stays as it was (a run switched between guards takes it up again)."""
    kept = {name: value for name, value in state.motion.items() if name not in work.MOTION}
    kept.update(work.kept_motion())
    state.motion = {name: value for name, value in kept.items() if value is not None}


def propose(state: FoilState, work: Work, params: FoilParams, cap: float):
    """Steps 3 and 4 without the guards: the move the forces and smoothing ask for, capped at
    ``cap`` per vertex. Advances the pressure ramp to this iteration's. Returns (d, |d|, extras
    for the history)."""
    x = state.vertices
    f = state.faces
    nv = len(x)
    free = ~state.fixed
    k = state.iteration + 1
    inc = params.pressure_increment
    state.ramp = 1.0 if inc <= 0 else min(1.0, k * inc)
    p = (params.pr_in - params.pr_out) * params.pressure_scaling_factor * state.ramp

    # ---- forces (Step 3)
    cross, farea = work.face_normals(state)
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
        if work.local_centres is None or len(work.local_centres) != nv or work.local_age >= LOCAL_AGE:
            kk = min(LOCAL_POINTS, len(work.q))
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
        state.warn("dt exceeds the CFL bound 2/ω_max for some vertices; their time step was clamped")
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


def finish(state: FoilState, work: Work, params: FoilParams, d, max_disp: float, extra: dict, parents) -> dict:
    """Convergence test and the iteration's history entry. ``parents``: the refinement's new
    vertices' parent edges (K×2, for the last K vertices), reported as ``split_parents`` when
    this iteration split edges."""
    if state.ramp >= 1.0 and max_disp < params.deformation_tolerance:
        state.converged = True
    extra["test_displacement"] = (d[state.test_vertices] * state.half).copy()
    stats = stats_of(state, work, state.to_cloud(), max_disp, extra)
    if len(parents):
        stats["split_parents"] = parents
    return stats


def stats_of(state: FoilState, work: Work, y: np.ndarray, max_disp: float, extra: dict) -> dict:
    """The history entry of the foil at y (cloud coordinates): volume, area, its worst triangle,
    how far it is from the cloud, and ``extra``."""
    f = state.faces
    a, b, c = (np.take(y, f[:, k], axis=0) for k in range(3))  # np.take: faster than y[f[:, k]]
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


def no_splits() -> np.ndarray:
    """The parent edges of a refinement that split nothing."""
    return np.zeros((0, 2), dtype=np.int64)


def rest_after_splits(x_new, faces, old_edges, old_rest, split):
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


def clamp(d, s, lim):
    """Scale rows of d (lengths s) down to at most lim, in place."""
    big = s > lim
    if big.any():
        d[big] *= (lim[big] / np.maximum(s[big], 1e-300))[:, None]


def index_set(index: np.ndarray, n: int) -> np.ndarray:
    """np.unique of indices in [0, n), by a mask instead of a sort: the faces around the moving
    vertices, every round of a check."""
    mask = np.zeros(n, dtype=bool)
    mask[index] = True
    return np.flatnonzero(mask)


def incident_faces(work: Work, verts: np.ndarray) -> np.ndarray:
    """The faces around the given vertices, sorted, each once."""
    return index_set(work.vf[incident_slots(work, verts)], len(work.vf) // 3)  # vf lists each face 3 times


def incident_slots(work: Work, verts: np.ndarray) -> np.ndarray:
    """Positions in work.vf of the faces around the given vertices (vectorized CSR gather)."""
    return csr_slots(work.vf_ptr, verts)


def csr_slots(ptr: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Positions of the rows ``verts`` of a CSR list with row pointers ``ptr``, concatenated."""
    starts = ptr[verts]
    counts = ptr[verts + 1] - starts
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offs = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return np.arange(total) + offs
