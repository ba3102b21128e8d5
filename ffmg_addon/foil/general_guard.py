"""An iteration of the paper foil under the general guard: collision of the moving foil against
the points and against itself, for foils that are not star-shaped from the cloud's centre of mass
(the star guard's, ``star_guard``, needs one centre; this one needs none and is slower).

Guarantees, at every iteration (see collision.py for the argument):

1. every cloud point stays inside the foil or on it (a face never sweeps across a point);
2. the foil stays a closed, consistently oriented 2-manifold (only vertices move; refinement
   is conforming);
3. no two faces that share no vertex intersect (their vertices' motions stay below the gap).

The move is amortized (``GeneralWork``): each face keeps a point budget (its clearance to the
foreign points, less its vertices' moves since), and face pairs closer than the list radius L
are listed (a Verlet list) with a gap and the relative motion accumulated since; only faces
whose budget or account runs out are measured again.
"""

from __future__ import annotations

import numpy as np

from ..geometry.topology import Topology
from . import collision, forces, mesh, selfguard
from .iteration import (
    REFINE_EVERY,
    Work,
    clamp,
    csr_slots,
    finish,
    incident_faces,
    incident_slots,
    index_set,
    no_splits,
    propose,
    rest_after_splits,
)
from .params import FoilParams
from .state import FoilState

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


class GeneralWork(Work):
    """The work of a run under the general guard: per face a point budget, the face-pair list
    with its accounts, and the topology its star-of-faces test runs on."""

    def __init__(self, state: FoilState, q: np.ndarray, points, params: FoilParams):
        super().__init__(state, q, points)
        self.cap = BUDGET_CAP_STEPS * params.m_tol
        self.pair_radius = self.choose_pair_radius(state, params)
        self.mesh_topology = None  # a Topology of the faces, for selfguard's star test
        nf = len(state.faces)
        self.r_point = np.zeros(nf)  # remaining point budget
        self.c_point = np.zeros(nf)  # point clearance at the last refresh
        self.age = np.full(nf, 10**6)  # iterations since the last refresh
        # face-pair list (a Verlet list): pairs closer than pair_radius, with a distance lower
        # bound and the relative motion accumulated since it was computed
        self.pi = np.zeros(0, dtype=np.int64)
        self.pj = np.zeros(0, dtype=np.int64)
        self.pdist = np.zeros(0)
        self.pacc = np.zeros(0)
        self.travel = np.zeros(nf)  # motion relative to its neighbourhood since its rows were built
        self.built = np.zeros(nf, dtype=bool)

    def iterate(self, state: FoilState, params: FoilParams) -> dict:
        return iterate(state, self, params)

    def connectivity(self, state: FoilState) -> None:
        super().connectivity(state)
        # the vertex of each entry of vf: a vertex's move against the budgets of its faces
        self.vf_vertex = np.repeat(np.arange(len(state.vertices)), np.diff(self.vf_ptr))

    def renew(self, params: FoilParams) -> None:
        self.cap = BUDGET_CAP_STEPS * params.m_tol
        self.pair_radius = min(self.pair_radius, PAIR_RADIUS_STEPS * params.m_tol)  # never grows

    @staticmethod
    def choose_pair_radius(state: FoilState, params: FoilParams) -> float:
        """L = min(3·m_tol, 2·median edge): fine meshes get a small list radius (and a step
        limit of 0.45 L per iteration) so the pair list stays a few dozen faces per face."""
        e, _ = mesh.edge_topology(state.faces, len(state.vertices))
        med = float(np.median(np.linalg.norm(state.vertices[e[:, 1]] - state.vertices[e[:, 0]], axis=1)))
        return min(PAIR_RADIUS_STEPS * params.m_tol, 2.0 * med)

    def topology(self, state: FoilState) -> Topology:
        """The foil's topology, rebuilt when its faces have changed (refinement)."""
        cached = self.mesh_topology
        if cached is None or cached.faces.shape != state.faces.shape or not np.array_equal(cached.faces, state.faces):
            cached = self.mesh_topology = Topology(state.faces, len(state.vertices))
        return cached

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


def iterate(state: FoilState, work: GeneralWork, params: FoilParams) -> dict:
    x = state.vertices
    f = state.faces
    nv = len(x)
    free = ~state.fixed
    k = state.iteration + 1
    # per-iteration cap m_tol (and 0.45 L, so a face's pair account always has room)
    cap = min(params.m_tol, 0.45 * work.pair_radius)
    d, s, extra = propose(state, work, params, cap)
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
    clamp(d, s, np.maximum(0.999 * allowed - SKIN, 0.0))

    # ---- quality: no face turns over or collapses in one step (halve, then hold)
    moved = np.flatnonzero((d != 0).any(axis=1))
    for attempt in range(5):
        if len(moved) == 0:
            break
        fm = incident_faces(work, moved)
        _, a_new, u_new = forces.face_geometry(x + d, f[fm])
        bad = (np.einsum("ij,ij->i", u_new, unit_old[fm]) < MAX_TURN_COS) | (a_new < MIN_FACE_AREA)
        if not bad.any():
            break
        vb = index_set(f[fm[bad]].ravel(), len(x))
        d[vb] *= 0.0 if attempt == 4 else 0.5
        moved = vb

    # ---- guard 2 (faces): relative motion of listed pairs below their gap; a face's rows are
    # rebuilt before its neighbourhood has moved L/2 relative to it (so unlisted pairs stay apart)
    movable = ~state.fixed[f].all(axis=1)
    half = 0.5 * work.pair_radius
    rebuilt = np.zeros(len(f), dtype=bool)
    for _round in range(6):
        rho = neighbourhood_motion(x, f, d, work.pair_radius)[0]
        stale = movable & ~rebuilt & (~work.built | (work.travel + rho >= half))
        if stale.any():
            work.rebuild_pairs(state, np.flatnonzero(stale), movable)
            rebuilt |= stale
        rel, flagged = guard_pairs(state, work, d)  # may hold vertices back (d = 0)
        rho2 = neighbourhood_motion(x, f, d, work.pair_radius)[0]
        if not (movable & ~rebuilt & (work.travel + rho2 >= half)).any():
            break
    else:
        d[:] = 0.0
        rel, flagged = guard_pairs(state, work, d)
        rho2 = np.zeros(len(f))
    # ---- guard 3 (stars): faces sharing a vertex or an edge may meet only there
    hold_folding_stars(state, work, d)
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
        snap_disp = snap(state, work, params, unit_old)
    total = np.maximum(disp, snap_disp)
    max_disp = float(total.max()) if nv else 0.0
    state.iteration = k
    parents = no_splits()
    if params.refine_contact and k % REFINE_EVERY == 0:
        parents = refine(state, work, params)
    return finish(state, work, params, d, max_disp, extra, parents)


def refine(state: FoilState, work: GeneralWork, params: FoilParams, exclude=None, depth: int = 0) -> np.ndarray:
    """Split long edges of faces in contact (a foreign point closer than m_tol) where the edge
    is longer than twice the snapping tolerance and than twice the local point spacing, so the
    foil can follow the points into cavities. Conforming 2→4 splits of the two faces of each
    edge, at most one split edge per face per round: the surface (as a set) does not change, so
    every guarantee carries over; budgets and pair lists are inherited by the sub-faces.

    Returns the parent edges (K×2, old vertex ids) of the new vertices V−K … V−1, in that order:
    each new vertex is its parent edge's midpoint."""
    x, f = state.vertices, state.faces
    nv, nf = len(x), len(f)
    cap_v = int(params.refine_max_factor * state.initial_vertices)
    if nv >= cap_v:
        return no_splits()
    e = work.edges
    fe = work.face_edge
    contact = (work.r_point < params.m_tol) & ~state.fixed[f].all(axis=1)
    ce = np.unique(fe[contact].ravel())
    if len(ce) == 0:
        return no_splits()
    a, b = x[e[ce, 0]], x[e[ce, 1]]
    length = np.linalg.norm(b - a, axis=1)
    _, near = work.tree.query(0.5 * (a + b))
    long_ = (length > 2.0 * params.snapping_tolerance) & (length > 2.0 * work.spacing[near])
    ce, length = ce[long_], length[long_]
    if exclude is not None:
        keep = ~np.isin(ce, exclude)
        ce, length = ce[keep], length[keep]
    if len(ce) == 0:
        return no_splits()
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
        return no_splits()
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
    ci, cj = np.repeat(owner, cnt), vf2[csr_slots(vf_ptr2, corners)]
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
                return no_splits()
            ex = be if exclude is None else np.union1d(exclude, be)
            return refine(state, work, params, ex, depth + 1)
    parents = e[take]  # vertex nv + i is the midpoint of edge take[i]
    rest = rest_after_splits(x_new, faces, e, state.rest, take)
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
    return parents


def neighbourhood_motion(x, f, d, radius):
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


def face_motion(d, f):
    """Per face: max vertex displacement m, mean displacement, and spread max |d_i - mean|."""
    df = d[f]  # F×3×3
    n = np.sqrt(np.einsum("fkj,fkj->fk", df, df))
    mean = df.mean(axis=1)
    dev = df - mean[:, None]
    spread = np.sqrt(np.einsum("fkj,fkj->fk", dev, dev)).max(axis=1)
    return n.max(axis=1), mean, spread


def pair_motion(d, f, pi, pj):
    """Upper bound of max |d_a - d_b| over a in face pi, b in face pj (per pair)."""
    m, mean, spread = face_motion(d, f)
    dm = mean[pi] - mean[pj]
    rel = spread[pi] + spread[pj] + np.sqrt(np.einsum("ij,ij->i", dm, dm))
    return np.minimum(rel, m[pi] + m[pj])


def guard_pairs(state: FoilState, work: GeneralWork, d: np.ndarray):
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
        rel = pair_motion(d, f, work.pi, work.pj)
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
    rel = pair_motion(d, f, work.pi, work.pj)
    return rel, (rel > 0) & (work.pacc + rel >= 0.999 * work.pdist - SKIN)


def hold_folding_stars(state: FoilState, work: GeneralWork, d: np.ndarray, rounds: int = 8) -> None:
    """Hold back (in place, d = 0) the moving vertices around every star of faces that the move
    d would make cross itself (``selfguard.star_failures``: faces sharing a vertex or an edge
    meeting beyond it), until none does. Holding only removes motion and the state before the
    move is embedded, so this ends, at worst with the whole move dropped."""
    x = state.vertices
    topo = work.topology(state)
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


def snap(state: FoilState, work: GeneralWork, params: FoilParams, unit_ref: np.ndarray) -> np.ndarray:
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
        slots = incident_slots(work, v)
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
            hold_folding_stars(state, work, d_snap)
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
