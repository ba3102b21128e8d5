"""An iteration of the paper foil under the star guard (``star.StarGuard``: the foil kept
star-shaped from the cloud's centre of mass, which carries the three promises).

``iterate``: propose a move (``iteration.propose``), damp reversals, keep each vertex short of
the centre, shrink the offending vertices until every check holds (``move``), snap (``snap``),
and every ``REFINE_EVERY`` iterations split long edges in contact (``refine``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import mesh, star
from .iteration import (
    REFINE_EVERY,
    Work,
    clamp,
    finish,
    incident_faces,
    index_set,
    no_splits,
    propose,
    rest_after_splits,
)
from .params import FoilParams
from .state import FoilState

# Snapping: distances to cloud points are looked up this many tolerances ahead.
SNAP_LOOKAHEAD = 4.0
# Snapping: a vertex whose snap the guard refused k times in a row waits 2^(k-1) - 1 iterations
# before it tries again, at most 2^SNAP_BACKOFF - 1. Nearly all snap trials late in a run are
# refused, the same vertices every iteration: their neighbourhood has to change first.
SNAP_BACKOFF = 4
# Fewer edges than this to split wait for the next refinement (a split rebuilds the guard, about
# the cost of an iteration, and a handful of edges change nothing visible).
MIN_SPLITS = 16
# The retry of a move: how far a vertex's direction from c may turn, as a fraction of the
# smallest corner angle of its faces (below ½, see across_ray_limited)
ACROSS_FRACTION = 0.4
# The tree over the unclaimed points is rebuilt once it holds this many times the points still
# unclaimed (claims have thinned it by 5%)
UNCLAIMED_SLACK = 1.05


class StarWork(Work):
    """The work of a run under the star guard: the guard itself, and what the guard's moves and
    snaps remember from one iteration to the next."""

    MOTION = Work.MOTION + ("last_move", "damping", "accepted", "started", "snap_refusals", "snap_wait")

    def __init__(self, state: FoilState, q: np.ndarray, points, guard: star.StarGuard):
        super().__init__(state, q, points)
        self.guard = guard
        self.snap_reach = None  # per vertex, a lower bound of its distance to an unclaimed point
        self.unclaimed_tree = None  # (cKDTree, point ids) over the points unclaimed when built
        self.last_move = None  # per vertex: its last step, and its reversal damping
        self.damping = None
        self.accepted = None  # per vertex: how many halvings its last move needed,
        self.started = None  # and how many it started with
        self.snap_refusals = None  # per vertex: its snaps refused in a row, and the iterations
        self.snap_wait = None  # it waits before the next try (SNAP_BACKOFF)

    def iterate(self, state: FoilState, params: FoilParams) -> dict:
        return iterate(state, self, params)

    def face_normals(self, state: FoilState):
        frame = self.guard.frame  # it holds the face normals at the state's vertices already
        return np.ascontiguousarray(frame.normal.T), 0.5 * frame.norm_n

    def resume_motion(self, motion: dict) -> None:
        super().resume_motion(motion)
        for name in self.MOTION[len(Work.MOTION) :]:
            setattr(self, name, motion.get(name))

    def kept_motion(self) -> dict:
        kept = super().kept_motion()
        kept.update({name: getattr(self, name) for name in self.MOTION[len(Work.MOTION) :]})
        return kept


def make_guard(state: FoilState, q: np.ndarray, face_edge, com, claimed, frame=None, hint=None):
    """The star guard around ``com`` for the state's foil, or None if the foil is not star-shaped
    from it with float32-safe margins. ``frame`` and ``hint`` (a guess of each point's face) spare
    the work after a refinement."""
    noise = star.float32_noise(state.centre, state.half)
    try:
        guard = star.StarGuard(
            state.vertices,
            state.faces,
            face_edge,
            com,
            q,
            claimed.copy(),
            noise,
            frame=frame,
            hint=hint,
        )
    except (RuntimeError, ValueError):
        return None
    return guard if guard.valid_start() else None


def iterate(state: FoilState, work: StarWork, params: FoilParams) -> dict:
    """One iteration under the star guard: propose, keep each vertex short of c, shrink the
    offending vertices until every check holds, then snap."""
    x = state.vertices
    guard = work.guard
    d, s, extra = propose(state, work, params, params.m_tol)
    d, s = damp_reversals(work, d, s)
    clamp(d, s, guard.step_limit(work.vf_ptr, work.vf))
    d = move(state, work, d, halve=True, start=start_halvings(work, len(x)))
    work.last_move = d.copy()
    disp = np.sqrt(np.einsum("ij,ij->i", d, d))
    snap_disp = snap(state, work, params, disp) if params.apply_snapping else np.zeros(len(x))
    state.iteration += 1
    max_disp = float(np.maximum(disp, snap_disp).max()) if len(x) else 0.0
    parents = no_splits()
    if params.refine_contact and state.iteration % REFINE_EVERY == 0:
        parents = refine(state, work, params)
        d = np.concatenate([d, np.zeros((len(state.vertices) - len(d), 3))])
    return finish(state, work, params, d, max_disp, extra, parents)


def refine(state: FoilState, work: StarWork, params: FoilParams) -> np.ndarray:
    """Split the long edges of faces in contact at their midpoints (conforming red-green
    refinement: the surface, as a set, does not move, so every promise carries over) where an
    edge is longer than twice the snapping tolerance and twice the cloud's point spacing near
    it, longest first, up to ``refine_max_factor`` × the refined hull's vertices. The new
    vertices are free, so the foil can follow the cloud further into the concavities visible
    from the centre. The star guard is rebuilt for the new faces.

    Returns the parent edges (K×2, old vertex ids) of the new vertices V−K … V−1, in that order:
    each new vertex is its parent edge's midpoint."""
    x, f = state.vertices, state.faces
    nv = len(x)
    room = int(params.refine_max_factor * state.initial_vertices) - nv
    if room <= 0:
        return no_splits()
    e = work.edges
    # only faces in contact: their cones hold a free point within m_tol of them (faces over empty
    # space gain nothing from splitting but vertices free to sink between the points)
    guard = work.guard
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
        return no_splits()  # rebuilding the guard costs more than an iteration: wait for more
    # longest first; a split adds one vertex (closure may add a few more)
    take = long_[np.argsort(-length[long_], kind="stable")[: max(1, room // 2)]]
    marked = np.zeros(len(e), dtype=bool)
    marked[take] = True
    noise = star.float32_noise(state.centre, state.half)
    fe = work.face_edge
    forbidden = np.zeros(len(e), dtype=bool)
    for _ in range(8):  # leave out faces whose pieces would be too thin for the guard's margins
        marked = closure_avoiding(marked, forbidden, fe)
        if not marked.any():
            return no_splits()
        x_new, faces, parent = mesh.split_marked(x, f, marked, e, fe)
        frame = star.Frame(x_new, faces, work.com)
        thin = ~frame.oriented(noise)
        if not thin.any():
            break
        forbidden[fe[np.unique(parent[thin])].ravel()] = True
    else:
        return no_splits()
    nv2 = len(x_new)
    split = np.flatnonzero(marked)  # split_marked numbers the midpoints in this (edge) order
    parents = e[split]
    rest = rest_after_splits(x_new, faces, e, state.rest, split)
    old = (state.vertices, state.faces, state.fixed, state.point_id, state.rest)
    state.vertices = x_new
    state.faces = faces
    state.fixed = np.concatenate([state.fixed, np.zeros(nv2 - nv, dtype=bool)])
    state.point_id = np.concatenate([state.point_id, np.full(nv2 - nv, -1, dtype=np.int64)])
    state.rest = rest
    guess = work.stepper.last
    work.connectivity(state)
    child = np.empty(len(f), dtype=np.int64)
    child[parent] = np.arange(len(faces))  # a piece of each old face: where its points' walks start
    new_guard = make_guard(state, work.q, work.face_edge, work.com, work.claimed, frame=frame, hint=child[guard.pf])
    if new_guard is None:
        # cannot happen for midpoint splits (the surface does not move); keep the old foil if it does
        state.vertices, state.faces, state.fixed, state.point_id, state.rest = old
        work.connectivity(state)
        return no_splits()
    work.guard = new_guard
    if work.snap_reach is not None:
        work.snap_reach = np.concatenate([work.snap_reach, np.zeros(nv2 - nv)])
    carry_motion(work, guess, parents, nv)
    work.mobility_dirty = True
    return parents


def carry_motion(work: StarWork, guess, ends: np.ndarray, nv: int) -> None:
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


def damp_reversals(work: StarWork, d: np.ndarray, s: np.ndarray):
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


def start_halvings(work: StarWork, nv: int) -> np.ndarray:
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


def move(state: FoilState, work: StarWork, d: np.ndarray, halve: bool, start: np.ndarray | None = None) -> np.ndarray:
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
    start_halvings); how many each vertex ended with is kept in work.accepted."""
    guard = work.guard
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
    if trial(state, work, d, moving, halvings):
        return d
    guard.reject(x)
    if halve:
        d[:] = across_ray_limited(state, work, original)
        moving = np.flatnonzero(d.any(axis=1))
        work.accepted = halvings = np.zeros(len(x), dtype=np.int64)
        work.started = halvings.copy()
        if len(moving) and trial(state, work, d, moving, halvings):
            return d
        guard.reject(x)
    d[:] = 0.0
    return d


def trial(state: FoilState, work: StarWork, d: np.ndarray, moving: np.ndarray, halvings=None) -> bool:
    """One trial of ``move``: halve (then hold) the vertices of failing faces in place in d
    until every check holds (the move is then made: True) or the rounds run out (False).
    ``halvings``: per vertex, the halvings made so far (counted up in place; a vertex is held
    once it has had HALVINGS); without it every vertex is held at its first failure."""
    guard = work.guard
    x = state.vertices
    f = state.faces
    rows = incident_faces(work, moving)
    guard.start_trial(rows)
    for rnd in range(star.ROUNDS):
        bad, ok = guard.check(x + d, rows)
        if ok and not bad.any():
            x += d
            return True
        if not ok or rnd == star.ROUNDS - 1:
            return False
        moving = index_set(f[bad].ravel(), len(x))
        moving = moving[d[moving].any(axis=1)]
        if len(moving) == 0:
            return False
        if halvings is None:
            d[moving] = 0.0
        else:
            more = halvings[moving] < star.HALVINGS
            d[moving] *= np.where(more, 0.5, 0.0)[:, None]
            halvings[moving] += np.where(more, 1, star.HALVINGS + 1 - halvings[moving])
        rows = incident_faces(work, moving)
    return False


def across_ray_limited(state: FoilState, work: StarWork, d: np.ndarray) -> np.ndarray:
    """d with each vertex's move across its ray from c cut so that its direction from c turns
    by less than ACROSS_FRACTION of the smallest corner angle of its faces (the angle between a
    corner's ray and the plane through c and the opposite edge). A face's orientation seen from c
    depends only on its corners' directions; the corner of smallest angle has its foot on the
    opposite edge, so it and that edge together move its angle by less than twice the bound, and
    no face turns over. The part of each move along its ray is kept whole."""
    guard = work.guard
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


def snap(state: FoilState, work: StarWork, params: FoilParams, disp: np.ndarray) -> np.ndarray:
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
    guard = work.guard
    limit = guard.step_limit(work.vf_ptr, work.vf)
    look = SNAP_LOOKAHEAD * tol
    for _ in range(params.max_nn_snapping_iterations):
        if len(cand) == 0:
            break
        near, pt = nearest_unclaimed(work, x[cand], look)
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
        moved = move(state, work, d, halve=False)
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


def closure_avoiding(marked: np.ndarray, forbidden: np.ndarray, face_edge: np.ndarray) -> np.ndarray:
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


def nearest_unclaimed(work: StarWork, y: np.ndarray, bound: float):
    """Distance (capped at bound) and index of the nearest unclaimed cloud point to each row
    of y. A tree over the unclaimed points is rebuilt once claims have thinned it (UNCLAIMED_SLACK);
    points claimed since are skipped by looking a few neighbours further for the rows that need it."""
    free_pts = np.flatnonzero(~work.claimed)
    cached = work.unclaimed_tree
    if cached is None or cached[1].size > UNCLAIMED_SLACK * free_pts.size + 16:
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
