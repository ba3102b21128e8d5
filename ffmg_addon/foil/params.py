"""FoilParams: every FFMG parameter of the paper's Results section, with its defaults.

Names follow the paper in snake_case; defaults are the paper's values (Moriya 2025,
"Simulation Setup"). The same fields define ``scene.ffmg`` in Blender.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..params import param
from .tension import DIAGONAL, TensionParams

PRESSURE_MODES = (
    ("NORM", "Face normal", "Pressure acts along each face's normal, p·n·A/3 per vertex"),
    ("GLOBAL_COM", "Global centre of mass", "Pressure pulls each vertex toward the cloud's centre of mass"),
    ("LOCAL_COM", "Local centre of mass", "Pressure pulls each vertex toward the centre of its nearby cloud points"),
)

GUARDS = (
    (
        "STAR",
        "Star-shaped (fast)",
        "Keep the foil star-shaped from the cloud's centre of mass: every promise is checked "
        "exactly in O(faces + points) per iteration. Follows every concavity visible from the "
        "centre, not cavities hidden from it",
    ),
    (
        "GENERAL",
        "General (slow)",
        "Clearance budgets and face-pair lists: the foil may go anywhere, into hidden cavities "
        "too, at many times the cost per iteration",
    ),
)

TIME_STEPPINGS = (
    (
        "IMPLICIT",
        "Linearly implicit (stable)",
        "Solve (C/Δt + W)·Δu = f each iteration, W a stiffness that bounds the foil's: stable at "
        "any Δt, so every vertex takes the full Δt and the same force balance is reached in far "
        "fewer iterations",
    ),
    (
        "EXPLICIT",
        "Explicit Euler (paper)",
        "The paper's scheme: Δu = Δt·f/C, each vertex's Δt clamped to its CFL bound, which on a "
        "finely subdivided foil is a small fraction of Δt",
    ),
)


MEMBRANES = (
    (
        "TENSION",
        "Tension (smooth)",
        "A soap film: pressure against surface tension, remeshed every iteration (splits, collapses, "
        "flips) so its triangles stay near-equilateral. Tighter and smoother than the paper's springs, "
        "with fewer, better-shaped faces; the mesh changes every iteration. Not in the paper",
    ),
    (
        "EDGE_SPRINGS",
        "Edge springs (paper)",
        "The paper's foil: a subdivided hull whose edges are springs, contracted by pressure, with "
        "snapping onto the points; one mesh for every iteration",
    ),
)


def _tension(name: str, **overrides):
    """A FoilParams field for one of the tension foil's own settings, with its default, bounds
    and description from ``TensionParams`` (declared once, there)."""
    f = next(f for f in dataclasses.fields(TensionParams) if f.name == name)
    meta = {**dict(f.metadata), **overrides}
    description = meta.pop("description") + ". Tension membrane only"
    return param(f.default, description, **meta)


@dataclass
class FoilParams:
    membrane: str = param(
        "TENSION",
        "The membrane model. The settings each uses are listed under it; the mesh, snapping, "
        "smoothing and elasticity settings are the paper's springs' only",
        items=MEMBRANES,
    )
    # The tension foil's own settings (the iteration limit, pressure ramp, mTol and the
    # convergence tolerance are shared with the paper's foil: ``tension_params``)
    curvature_radius: float = _tension("curvature_radius", soft_min=0.01, soft_max=0.2, precision=4)
    edge_length: float = _tension("edge_length", soft_min=0.005, soft_max=0.05, precision=4)
    relax: float = _tension("relax")
    remesh_every: int = _tension("remesh_every", soft_max=10)
    # Step 2: refinement
    subdivision_level: int = param(
        3,
        "Rounds of midpoint subdivision of the convex hull before contraction; each round "
        "multiplies the faces by up to 4. Paper: 3; typical 1 (coarse) to 5 (very fine)",
        min=0,
        max=7,
        soft_max=5,
    )
    target_edge_length: float = param(
        0.0,
        "Target edge length L_min of the refinement (normalised units). 0 subdivides every face "
        "each round (uniform); above 0, a face is refined while a vertex's mean edge length "
        "exceeds L_min at hull vertices, or γ·L_min elsewhere (denser near hull vertices)",
        min=0.0,
        max=2.0,
        soft_max=0.5,
        precision=4,
    )
    refinement_factor: float = param(
        2.0,
        "Refinement factor γ > 1 of the paper's criterion L_i > γ·L_min for vertices away from "
        "the hull vertices (only used when the target edge length is above 0)",
        name="Refinement Factor γ",
        min=1.0,
        max=100.0,
        soft_max=10.0,
    )
    refine_contact: bool = param(
        True,
        "During the contraction, split long edges of faces that touch the cloud (longer than "
        "twice the snapping tolerance and the local point spacing), so the foil can follow "
        "the points into cavities",
    )
    refine_max_factor: float = param(
        3.0,
        "Contact refinement stops when the foil has this many times the vertices of the refined hull",
        min=1.0,
        max=100.0,
        soft_max=10.0,
    )
    # Pressure and external forces
    pr_in: float = param(
        0.5,
        "Internal pressure PR_in. The net pressure PR_in − PR_out contracts the foil when negative. Paper: 0.5",
        name="PR In",
        min=0.0,
        max=1000.0,
        soft_max=10.0,
    )
    pr_out: float = param(
        1.0,
        "External pressure PR_out. The net pressure PR_in − PR_out contracts the foil when negative. Paper: 1.0",
        name="PR Out",
        min=0.0,
        max=1000.0,
        soft_max=10.0,
    )
    pressure_scaling_factor: float = param(
        10.0,
        "Amplifies the pressure force relative to elasticity. Paper: 10; typical 1 to 50",
        min=0.0,
        max=10000.0,
        soft_min=1.0,
        soft_max=50.0,
    )
    pressure_mode: str = param(
        "GLOBAL_COM",
        "How pressure directions are computed. Paper: global centre of mass",
        items=PRESSURE_MODES,
    )
    guard: str = param(
        "STAR",
        "How the foil's promises (every point enclosed, closed, no self-intersection) are kept "
        "at every iteration. Not in the paper, whose method does not keep them by itself",
        items=GUARDS,
    )
    pressure_increment: float = param(
        0.03,
        "Fraction of the full pressure added each iteration (pressure ramp), so the foil "
        "starts gently. Paper: 0.03; typical 0.01 to 0.05",
        min=0.0,
        max=1.0,
        soft_min=0.01,
        soft_max=0.05,
        precision=3,
    )
    # Snapping and mesh constraints
    snapping_tolerance: float = param(
        0.02,
        "Distance (in the cloud normalised to [−1, 1]) within which a foil vertex snaps onto "
        "a cloud point and becomes fixed. Paper: 0.02; typical 0.001 (strict) to 0.05 (loose)",
        min=1e-6,
        max=1.0,
        soft_min=0.001,
        soft_max=0.05,
        precision=4,
    )
    max_nn_snapping_iterations: int = param(
        5,
        "Nearest-neighbour snapping passes per iteration, each claiming further cloud points "
        "for still-free vertices. Paper: 5",
        name="Max NN Snapping Iterations",
        min=0,
        max=100,
        soft_max=20,
    )
    # Deformation criteria and convergence
    deformation_tolerance: float = param(
        1e-5,
        "Convergence: stop when the largest vertex displacement of an iteration falls below "
        "this (normalised units). Paper: 1e-5; typical 1e-6 (strict) to 1e-3 (loose)",
        min=1e-12,
        max=1.0,
        soft_min=1e-6,
        soft_max=1e-3,
        precision=6,
    )
    m_tol: float = param(
        0.016,
        "Largest displacement a vertex may make in one iteration (normalised units). Paper: "
        "0.016, 80% of the snapping tolerance",
        name="mTol",
        min=1e-6,
        max=1.0,
        soft_max=0.05,
        precision=4,
    )
    deformation_max_iterations: int = param(
        200,
        "Iteration limit of the contraction. Paper: 200; typical 50 to 500",
        min=1,
        max=100000,
        soft_min=50,
        soft_max=500,
    )
    dt: float = param(
        0.03,
        "Time step. Explicit Euler clamps it to the CFL bound 2/ω_max with a warning; the implicit "
        "step needs no clamp. Paper: 0.03; typical 0.01 to 0.05",
        name="Δt",
        min=1e-6,
        max=10.0,
        soft_min=0.01,
        soft_max=0.05,
        precision=3,
    )
    time_stepping: str = param(
        "IMPLICIT",
        "How each iteration integrates 0 = f − C·du/dt. Not in the paper, whose explicit Euler is the second choice",
        items=TIME_STEPPINGS,
    )
    adaptive_time_step: bool = param(
        False,
        "Adapt Δt each iteration to the largest force so the largest move stays near mTol "
        "(the paper's suggested extension)",
    )
    # Smoothing and damping
    smoothing_iterations: int = param(
        1,
        "Laplacian smoothing passes per iteration on free vertices; 0 disables. Paper: 1; typical 1 to 5",
        min=0,
        max=100,
        soft_max=5,
    )
    smoothing_tol: float = param(
        0.02,
        "Smoothing strength λ: how far a vertex moves toward its neighbours' mean per pass. "
        "Paper: 0.02, linked to the snapping tolerance",
        min=0.0,
        max=1.0,
        soft_max=0.5,
        precision=3,
    )
    damping_factor: float = param(
        1.0,
        "Force dissipation: 1.0 means no damping, values below 0.5–0.8 damp strongly. Paper: 1.0",
        min=0.0,
        max=1.0,
    )
    # Elasticity and structural constraints
    apply_snapping: bool = param(
        True,
        "Snap foil vertices within the snapping tolerance onto cloud points, fixing them. Paper: on",
    )
    stiffness: float = param(
        0.01,
        "Elastic resistance k of the foil's edges; 0 removes elasticity, 0.05–0.2 resists strongly. Paper: 0.01",
        min=0.0,
        max=100.0,
        soft_max=0.2,
        precision=3,
    )
    strain_factor: float = param(
        10.0,
        "How much stiffer an edge becomes beyond the maximum strain. Paper: 10; typical 5 to 15",
        min=0.0,
        max=1000.0,
        soft_min=5.0,
        soft_max=15.0,
    )
    max_strain: float = param(
        0.7,
        "Strain beyond which strain stiffening applies. Paper: 0.7; typical 0.5 to 1.0",
        min=0.0,
        max=100.0,
        soft_min=0.5,
        soft_max=1.0,
    )
    tension_only: bool = param(
        True,
        "Edges resist stretching only: an edge shorter than its rest length goes slack, as a real "
        "foil wrinkles instead of pushing back. Off: the paper's formula for both signs of the "
        "strain, so compressed edges push outward and hold the foil off the concavities",
    )
    test_vertex_count: int = param(
        3,
        "Number of foil vertices whose pressure, elastic and total forces and displacement are "
        "recorded every iteration (the paper's test-point analysis)",
        min=0,
        max=100,
    )
    distance_factor_strength: float = param(
        1.0,
        "How quickly fixed vertices' influence decays with distance: lower values widen the "
        "region they hold, higher values localise it. Paper: 1",
        min=0.0,
        max=100.0,
        soft_max=10.0,
    )


def tension_params(params: FoilParams) -> TensionParams:
    """The tension foil's settings from FoilParams: its own four, and the shared ones.

    mTol and the convergence tolerance are lengths in the paper's normalised cloud, whose
    bounding-box diagonal is 2√3 (a cube cloud spans [−1, 1]³); the tension foil measures them
    as fractions of the diagonal, so they are divided by it (the paper's 0.016 is TensionParams'
    default max_step)."""
    return TensionParams(
        curvature_radius=params.curvature_radius,
        edge_length=params.edge_length,
        max_step=params.m_tol / DIAGONAL,
        max_iterations=params.deformation_max_iterations,
        tolerance=params.deformation_tolerance / DIAGONAL,
        pressure_increment=params.pressure_increment,
        relax=params.relax,
        remesh_every=params.remesh_every,
    )
