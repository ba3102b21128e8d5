"""What a video of the foil shows, and when: camera framing and the iteration each frame shows.

Plain numpy; ``operators/render.py`` puts it in Blender.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The contraction ends, for the video, when this fraction of the foil's volume change is done.
MOTION_DONE = 0.995


def point_radius(points) -> float:
    """A sphere radius for showing a cloud's points: a third of their median nearest-neighbour
    spacing (so neighbours do not touch), 0.01 for fewer than two points."""
    from .geometry.distance import median_spacing

    spacing = median_spacing(points)
    return max(spacing / 3.0, 1e-6) if spacing > 0 else 0.01


def frame_plan(volume, frames: int, hold: int = 0, lead: int | None = None, done: float = MOTION_DONE) -> np.ndarray:
    """The iteration each video frame shows, spending the time where the foil moves.

    ``volume`` holds the foil's volume at iterations 0..K. ``lead`` frames (default hold // 2)
    show iteration 0; then ``frames`` frames are spread evenly over the cumulative volume change
    up to the iteration where ``done`` of it is reached (so an iteration that changes the volume
    twice as much gets twice the frames); then ``hold`` frames run on to iteration K, where
    the foil no longer visibly moves. Non-decreasing; starts at 0 and ends at K."""
    v = np.asarray(volume, dtype=float)
    last = len(v) - 1
    if last < 1:
        return np.zeros(max(frames, 1), dtype=np.int64)
    lead = hold // 2 if lead is None else lead
    change = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(v)))])
    change[~np.isfinite(change)] = 0.0
    total = change[-1]
    if total <= 0:
        body = np.linspace(0, last, max(frames, 2)).round()
        end = last
    else:
        end = int(np.searchsorted(change, done * total))
        end = min(max(end, 1), last)
        targets = np.linspace(0.0, change[end], max(frames, 2))
        body = np.clip(np.searchsorted(change, targets, side="left"), 0, end)
    tail = np.linspace(end, last, hold).round() if hold > 0 else np.array([], dtype=float)
    plan = np.concatenate([np.zeros(lead), body, tail]).astype(np.int64)
    plan[-1] = last
    return np.maximum.accumulate(plan)


@dataclass
class View:
    matrix: np.ndarray  # 4×4 camera-to-world (the camera looks along its local −Z)
    ortho_scale: float  # Blender's orthographic scale: the frame's larger side, in world units
    depth: float  # the subject's size along the view (for clipping)
    width: float  # the subject's extent along its longest axis


def view_frame(
    points, subject=None, aspect: float = 4 / 3, margin: float = 1.1, tilt: float = 0.35, top: float = 0.0
) -> View:
    """An orthographic view that ``points`` fill (with ``margin``), looking across the longest
    axis of ``subject`` (default: ``points``), which runs left to right, seen a little (``tilt``)
    along that axis so that the picture reads as 3D. ``aspect`` is width / height; the fraction
    ``top`` of the frame's height is kept free at the top (for a caption)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    s = p if subject is None or len(subject) < 3 else np.asarray(subject, dtype=float).reshape(-1, 3)
    c = s.mean(axis=0)
    q = s - c
    if len(s) >= 3 and np.ptp(q, axis=0).max() > 0:
        _, vecs = np.linalg.eigh(q.T @ q)
        long_axis = vecs[:, -1]
    else:
        long_axis = np.array([1.0, 0.0, 0.0])
    long_axis = long_axis * np.sign(long_axis[np.argmax(np.abs(long_axis))])
    prefer = np.array([1.0, -1.2, 0.8])  # a viewer in front, to the right and above, as Blender's views
    back = prefer - (prefer @ long_axis) * long_axis
    if np.linalg.norm(back) < 1e-6:
        back = np.cross(long_axis, [0.0, 0.0, 1.0] if abs(long_axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    back = back / np.linalg.norm(back) + tilt * long_axis
    back /= np.linalg.norm(back)
    x = long_axis - (long_axis @ back) * back
    x /= np.linalg.norm(x)
    y = np.cross(back, x)
    if y[2] < 0:  # keep world +Z up-ish
        y, x = -y, -x
    rel = p - c
    px, py, pz = rel @ x, rel @ y, rel @ back
    cx, cy = 0.5 * (px.min() + px.max()), 0.5 * (py.min() + py.max())
    w, h = float(np.ptp(px)), float(np.ptp(py))
    h = h / max(1.0 - top, 0.1)  # the subject fits below the caption
    cy += 0.5 * top * h * margin
    if aspect >= 1:
        scale = margin * max(w, h * aspect)
    else:
        scale = margin * max(h, w / aspect)
    size = float(max(np.ptp(p, axis=0).max(), 1e-9))
    scale = max(scale, 1e-6 * size)
    depth = float(np.ptp(pz)) + size
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, y, back
    m[:3, 3] = c + cx * x + cy * y + (pz.max() + size) * back
    return View(m, scale, depth, float(np.ptp(s @ long_axis)))
