"""Mirror pose optimisation against exact answers.

- A sphere is symmetric about its axis: lit along that axis, with the detector at its best-focus
  plane, the aligned pose is where the RMS about the target is least; tilted and shifted, it must
  come back there.
- A plane mirror sends a collimated beam arriving along d off along d − 2 (d·n) n; the beam's
  centre reaches the target T from the facet's centre c when n bisects −d and (T − c)/|T − c|
  (a heliostat). Minimising the RMS about T on a plane across the beams also weighs the spot's
  spread, whose change with the tilt moves the optimum by about a²·tan φ/(24 L²) radians for
  facets of side a seen from L at an angle φ off the plane's normal: 0.0007° here.
- A paraboloid focuses a beam along its axis at f = R/2 without aberration: a segmented
  paraboloid whose segments are tilted at random is perfect again when each tilt is undone, and
  no better than its untilted self (the same mesh).
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.align import MirrorPart, align, pose, segmentation_losses, spot_stats
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.segments import segmented_mirror
from ffmg_addon.optics.sources import Source


def sun(d):
    d = np.asarray(d, float)
    return Source(1, world_direction=tuple(d / np.linalg.norm(d)), replaces_axis=True)


def angle_deg(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def rotation_angle_deg(m):
    return float(np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1))))


def test_a_tilted_and_shifted_sphere_returns_to_alignment():
    sphere = MirrorSurface("SPHERICAL", 2.0, 0.5)
    down = [sun([0, 0, -1])]
    # The detector at the aligned sphere's plane of least RMS (on its axis, found by scanning).
    aligned = MirrorPart(np.eye(4), sphere)
    zs = np.linspace(0.985, 1.0, 61)
    rms = [align([aligned], [0, 0, z], [0, 0, 1], down, max_evaluations=1).before.rms_target for z in zs]
    z_best = float(zs[int(np.argmin(rms))])
    target = np.array([0.0, 0.0, z_best])
    start = pose(np.eye(4), ("PITCH", "AZIMUTH", "X", "Y", "Z"), [2.0, -1.5, 0.02, -0.015, 0.03])
    out = align(
        [MirrorPart(start, sphere)], target, [0, 0, 1], down, dofs=("PITCH", "AZIMUTH", "X", "Y", "Z"), rays=1500
    )
    best = align([aligned], target, [0, 0, 1], down, rays=1500, max_evaluations=1).before.rms_target
    m = out.parts[0].matrix
    assert out.before.rms_target > 20 * best
    assert out.after.rms_target <= 1.01 * best
    # Its axis back along +Z and its vertex at the origin (a turn about its own axis changes nothing).
    assert angle_deg(m[:3, 2], [0, 0, 1]) < 0.01
    assert np.abs(m[:3, 3]).max() < 1e-4


def test_a_heliostat_field_aims_every_facet_at_the_tower():
    half = 0.25  # facets 0.5 across
    local = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    rng = np.random.default_rng(5)
    centres = [np.array([x, y, 0.0]) for x in (-2.0, 0.0, 2.0) for y in (-2.0, 0.0, 2.0)]
    parts = []
    for i, c in enumerate(centres):
        m = pose(np.eye(4), ("PITCH", "AZIMUTH"), rng.uniform(-8, 8, 2))
        m[:3, 3] = c
        parts.append(MirrorPart(m, vertices=local, faces=faces, normals=normals, name=f"facet {i}"))
    tower = np.array([0.0, 14.0, 15.0])  # north of the field, the sun in the south
    d = np.array([0.1, 0.4, -0.9])
    d /= np.linalg.norm(d)
    facing = -tower / np.linalg.norm(tower)  # the receiver faces the field
    out = align(parts, tower, facing, [sun(d)], rays=400, max_tilt=30.0)
    for c, part in zip(centres, out.parts):
        to_target = (tower - c) / np.linalg.norm(tower - c)
        bisector = (-d + to_target) / np.linalg.norm(-d + to_target)
        assert angle_deg(part.matrix[:3, 2], bisector) < 0.01
        assert np.allclose(part.matrix[:3, 3], c)  # tilted about its own centre
        assert part.after.rms_target < 0.5 * part.before.rms_target
        assert (
            len(part.steps) >= 2 and np.allclose(part.steps[0], part.start) and np.allclose(part.steps[-1], part.matrix)
        )


def _segments(tilt):
    v, f, n, seg = segmented_mirror(MirrorSurface("PARABOLIC", 4.0, 1.0), "HEX", tile=0.35, tilt=tilt, seed=3)
    parts = []
    for s in np.unique(seg):
        fs = f[seg == s]
        used, inv = np.unique(fs, return_inverse=True)
        c = v[used].mean(axis=0)
        m = np.eye(4)
        m[:3, 3] = c  # the segment's frame: the mirror's axes, its origin at the segment's centre
        parts.append(MirrorPart(m, vertices=v[used] - c, faces=inv.reshape(-1, 3), normals=n[used], name=f"seg {s}"))
    return parts


def test_a_segmented_paraboloid_with_random_tilts_recovers_its_focus():
    focus = np.array([0.0, 0.0, 2.0])  # f = R/2
    down = [sun([0, 0, -1])]
    perfect = align(_segments(0.0), focus, [0, 0, 1], down, rays=300, max_evaluations=1).before
    tilted = _segments(0.5)
    out = align(tilted, focus, [0, 0, 1], down, dofs=("PITCH", "AZIMUTH", "ROLL"), rays=300)
    assert perfect.rms_target < 2e-4  # the mesh of the paraboloid focuses to a point, nearly
    assert out.before.rms_target > 20 * perfect.rms_target
    assert out.after.rms_target <= 1.01 * perfect.rms_target + 1e-6
    # Each segment back on the paraboloid (the central one may turn about the axis, which
    # leaves the paraboloid where it was): its vertices on z = r²/(2R), its normals the surface's.
    for part, piece in zip(out.parts, tilted):
        w = piece.vertices @ part.matrix[:3, :3].T + part.matrix[:3, 3]
        assert np.abs(w[:, 2] - (w[:, 0] ** 2 + w[:, 1] ** 2) / 8.0).max() < 1e-5
        exact = np.stack([-w[:, 0] / 4.0, -w[:, 1] / 4.0, np.ones(len(w))], axis=1)
        got = piece.normals @ part.matrix[:3, :3].T
        cos = np.einsum("ij,ij->i", got, exact) / np.linalg.norm(exact, axis=1) / np.linalg.norm(got, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.01


def test_gaps_between_segments_lose_the_light_the_fill_factor_says():
    parts = []
    v, f, n, seg = segmented_mirror(MirrorSurface("PARABOLIC", 4.0, 1.0), "RINGS", rings=4, gap=0.03)
    for s in np.unique(seg):
        fs = f[seg == s]
        used, inv = np.unique(fs, return_inverse=True)
        parts.append(MirrorPart(np.eye(4), vertices=v[used], faces=inv.reshape(-1, 3), normals=n[used]))
    losses = segmentation_losses(parts, [sun([0, 0, -1])], rays=40_000)
    # Three gaps of width g at radii 0.125, 0.25, 0.375 in a disc of radius 0.5 (faces removed by
    # their centres, so the edges are ragged: a tenth either way).
    exact_gap = sum(2 * np.pi * r * 0.03 for r in (0.125, 0.25, 0.375)) / (np.pi * 0.25)
    assert losses["gap_loss"] == pytest.approx(exact_gap, rel=0.1)
    assert 1 - losses["fill_factor"] == pytest.approx(losses["gap_loss"], abs=0.01)


def test_spot_stats_of_a_uniform_disc():
    rng = np.random.default_rng(0)
    r, a = np.sqrt(rng.random(200_000)), 2 * np.pi * rng.random(200_000)
    q = np.stack([r * np.cos(a), r * np.sin(a)], axis=1) + [0.3, 0.0]
    s = spot_stats(q, np.ones(len(q), bool), np.zeros(3), [0, 0, 1])
    assert s.rms_centroid == pytest.approx(1 / np.sqrt(2), rel=0.01)
    assert s.rms_target == pytest.approx(np.sqrt(0.5 + 0.09), rel=0.01)
    assert s.ee50 == pytest.approx(np.sqrt(0.5), rel=0.01) and s.ee80 == pytest.approx(np.sqrt(0.8), rel=0.01)
    assert s.geometric_radius == pytest.approx(1.0, rel=0.01)


def test_bad_requests_are_refused():
    part = MirrorPart(np.eye(4), MirrorSurface("SPHERICAL", 2.0, 0.5))
    for kw, msg in (
        ({"dofs": ()}, "degrees of freedom"),
        ({"dofs": ("PITCH", "TWIST")}, "degrees of freedom"),
        ({"objective": "BEST"}, "objective"),
        ({"rays": 3}, "rays"),
        ({"max_tilt": float("nan")}, "tilt"),
    ):
        with pytest.raises(OpticsError, match=msg):
            align([part], [0, 0, 1], [0, 0, 1], **kw)
    with pytest.raises(OpticsError, match="normal"):
        align([part], [0, 0, 1], [0, 0, 0])
    with pytest.raises(OpticsError, match="pose"):
        align([MirrorPart(np.full((4, 4), np.nan), part.surface)], [0, 0, 1], [0, 0, 1])
    with pytest.raises(OpticsError, match="no mirror"):
        align([], [0, 0, 1], [0, 0, 1])


@pytest.mark.parametrize("objective", ["CENTROID", "ENCIRCLED"])
def test_the_sharpest_spot_of_a_tilted_paraboloid_is_on_its_axis(objective):
    # A paraboloid lit at an angle θ to its axis has coma, growing with |θ|, and the spot's
    # size is even in θ (the mirror is symmetric across every plane through its axis): the
    # sharpest spot on its focal plane is the aligned one, wherever the spot lands.
    parabola = MirrorSurface("PARABOLIC", 2.0, 0.5)
    start = pose(np.eye(4), ("PITCH", "AZIMUTH"), [3.0, 2.0])
    out = align([MirrorPart(start, parabola)], [0, 0, 1], [0, 0, 1], [sun([0, 0, -1])], objective=objective, rays=800)
    assert angle_deg(out.parts[0].matrix[:3, 2], [0, 0, 1]) < 0.05
    assert out.after.rms_centroid < 0.01 * out.before.rms_centroid
