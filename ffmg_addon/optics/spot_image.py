"""Spot diagrams as pictures, drawn with numpy alone (the extension ships no plotting library).

``spot_diagram`` draws the spots of one detector plane, one colour per source, about their common
centroid, with the Airy radius as a circle for scale and a legend (RMS and geometric radius per
source); ``through_focus_row`` draws the spot at several planes along the normal side by side, on
one scale. Both return an RGBA ``uint8`` image (rows top to bottom), which ``png_bytes`` encodes
as a PNG (zlib, filter 0: the format's simplest valid form) and Blender shows as an image.
Text is drawn in a 3×5 pixel font scaled up, enough for numbers and short labels.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

# One colour per source (Okabe–Ito, readable by colour-blind eyes), then repeating.
COLOURS = np.array(
    [[0, 114, 178], [213, 94, 0], [0, 158, 115], [204, 121, 167], [230, 159, 0], [86, 180, 233], [0, 0, 0]],
    dtype=np.uint8,
)
BACKGROUND = (255, 255, 255)
INK = (40, 40, 40)
AIRY = (200, 30, 30)

# 3×5 glyphs, one string of three per row, top to bottom ("#" ink). O is round and S is not 5,
# so "S0" and "50" read apart.
_GLYPHS = {
    "0": ("###", "#.#", "#.#", "#.#", "###"),
    "1": (".#.", "##.", ".#.", ".#.", "###"),
    "2": ("###", "..#", "###", "#..", "###"),
    "3": ("###", "..#", "###", "..#", "###"),
    "4": ("#.#", "#.#", "###", "..#", "..#"),
    "5": ("###", "#..", "###", "..#", "###"),
    "6": ("###", "#..", "###", "#.#", "###"),
    "7": ("###", "..#", "..#", "..#", "..#"),
    "8": ("###", "#.#", "###", "#.#", "###"),
    "9": ("###", "#.#", "###", "..#", "###"),
    ".": ("...", "...", "...", "...", ".#."),
    "-": ("...", "...", "###", "...", "..."),
    "+": ("...", ".#.", "###", ".#.", "..."),
    ":": ("...", ".#.", "...", ".#.", "..."),
    "=": ("...", "###", "...", "###", "..."),
    " ": ("...", "...", "...", "...", "..."),
    "%": ("#.#", "..#", ".#.", "#..", "#.#"),
    "A": (".#.", "#.#", "###", "#.#", "#.#"),
    "C": ("###", "#..", "#..", "#..", "###"),
    "D": ("##.", "#.#", "#.#", "#.#", "##."),
    "E": ("###", "#..", "##.", "#..", "###"),
    "F": ("###", "#..", "##.", "#..", "#.."),
    "G": ("###", "#..", "#.#", "#.#", "###"),
    "I": ("###", ".#.", ".#.", ".#.", "###"),
    "L": ("#..", "#..", "#..", "#..", "###"),
    "M": ("#.#", "###", "###", "#.#", "#.#"),
    "N": ("##.", "#.#", "#.#", "#.#", "#.#"),
    "O": (".#.", "#.#", "#.#", "#.#", ".#."),
    "P": ("##.", "#.#", "##.", "#..", "#.."),
    "R": ("##.", "#.#", "##.", "#.#", "#.#"),
    "S": (".##", "#..", ".#.", "..#", "##."),
    "T": ("###", ".#.", ".#.", ".#.", ".#."),
    "U": ("#.#", "#.#", "#.#", "#.#", "###"),
    "X": ("#.#", "#.#", ".#.", "#.#", "#.#"),
    "Y": ("#.#", "#.#", ".#.", ".#.", ".#."),
    "Z": ("###", "..#", ".#.", "#..", "###"),
}


def _glyph(ch: str) -> np.ndarray:
    rows = "".join(_GLYPHS.get(ch.upper(), _GLYPHS[" "]))
    return np.frombuffer(rows.encode(), dtype=np.uint8).reshape(5, 3) == ord("#")


class Canvas:
    """An RGBA picture to draw dots, circles and text on."""

    def __init__(self, width: int, height: int):
        self.pixels = np.empty((int(height), int(width), 4), dtype=np.uint8)
        self.pixels[..., :3] = BACKGROUND
        self.pixels[..., 3] = 255

    @property
    def height(self) -> int:
        return self.pixels.shape[0]

    @property
    def width(self) -> int:
        return self.pixels.shape[1]

    def dots(self, x, y, colour, radius: int = 1) -> None:
        """Square dots (2·radius − 1 across) at pixel coordinates x (right), y (down)."""
        x = np.round(np.asarray(x, dtype=float)).astype(np.int64)
        y = np.round(np.asarray(y, dtype=float)).astype(np.int64)
        for dx in range(1 - radius, radius):
            for dy in range(1 - radius, radius):
                xs, ys = x + dx, y + dy
                ok = (xs >= 0) & (xs < self.width) & (ys >= 0) & (ys < self.height)
                self.pixels[ys[ok], xs[ok], :3] = colour

    def circle(self, cx: float, cy: float, r: float, colour, dashed: bool = False) -> None:
        n = max(16, int(2 * np.pi * max(r, 1.0)) * 2)
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        if dashed:
            a = a[(np.arange(n) // max(1, n // 48)) % 2 == 0]
        self.dots(cx + r * np.cos(a), cy + r * np.sin(a), colour)

    def line(self, x0, y0, x1, y1, colour) -> None:
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        t = np.linspace(0, 1, n)
        self.dots(x0 + t * (x1 - x0), y0 + t * (y1 - y0), colour)

    def text(self, x: int, y: int, text: str, colour=INK, scale: int = 2) -> None:
        """Text with its top-left corner at (x, y); characters the font lacks are left blank."""
        for i, ch in enumerate(text):
            g = np.kron(_glyph(ch), np.ones((scale, scale), dtype=bool))
            x0 = x + i * 4 * scale
            h, w = g.shape
            ys, xs = np.nonzero(g)
            ys, xs = ys + y, xs + x0
            ok = (xs >= 0) & (xs < self.width) & (ys >= 0) & (ys < self.height)
            self.pixels[ys[ok], xs[ok], :3] = colour


def _num(v: float) -> str:
    return "INF" if not np.isfinite(v) else f"{v:.3G}".replace("E-0", "E-").replace("E+0", "E")


def _extent(spots, airy_radius) -> tuple[np.ndarray, float]:
    """The common centroid of all spots and the radius the picture must hold."""
    pts = [np.asarray(q, dtype=float) for _, q in spots if len(q)]
    if not pts:
        return np.zeros(2), max(float(airy_radius or 0.0), 1e-12)
    allq = np.concatenate(pts)
    c = allq.mean(axis=0)
    r = float(np.max(np.hypot(allq[:, 0] - c[0], allq[:, 1] - c[1])))
    return c, max(r, float(airy_radius or 0.0), 1e-12)


def spot_diagram(spots, airy_radius: float | None = None, size: int = 480, title: str = "SPOT") -> np.ndarray:
    """A spot diagram: ``spots`` is a list of (label, q) with q (N×2) the hits in the detector's
    plane coordinates; RMS and geometric radius of each are taken about that spot's centroid."""
    size = int(size)
    legend_rows = len(spots) + 2
    cv = Canvas(size, size + 14 * legend_rows + 8)
    c, reach = _extent(spots, airy_radius)
    half = 0.45 * size
    scale = half / reach
    cx = cy = size / 2
    cv.line(8, size - 12, 8 + 0.25 * size, size - 12, INK)  # scale bar: a quarter of the width
    cv.text(12 + int(0.25 * size), size - 17, _num(0.25 * size / scale))
    if airy_radius:
        cv.circle(cx, cy, max(airy_radius * scale, 1.0), AIRY, dashed=True)
    cv.dots([cx - 6, cx + 6, cx, cx], [cy, cy, cy - 6, cy + 6], INK)  # the centroid's cross
    y = size + 4
    cv.text(8, y, title)
    for i, (label, q) in enumerate(spots):
        q = np.asarray(q, dtype=float)
        colour = COLOURS[i % len(COLOURS)]
        if len(q):
            cv.dots(cx + (q[:, 0] - c[0]) * scale, cy - (q[:, 1] - c[1]) * scale, colour)
            own = q.mean(axis=0)
            r = np.hypot(q[:, 0] - own[0], q[:, 1] - own[1])
            rms, geo = float(np.sqrt(np.mean(r**2))), float(r.max())
        else:
            rms = geo = float("nan")
        y += 14
        cv.text(8, y, f"{label} RMS {_num(rms)} GEO {_num(geo)}", colour)
    if airy_radius:
        cv.text(8, y + 14, f"AIRY {_num(airy_radius)}", AIRY)
    return cv.pixels


def through_focus_row(panels, airy_radius: float | None = None, size: int = 160) -> np.ndarray:
    """The spot at several planes, side by side on one scale: ``panels`` is a list of (offset, q)."""
    size = int(size)
    n = len(panels)
    cv = Canvas(size * max(n, 1), size + 36)
    reach = max(_extent([("", q)], airy_radius)[1] for _, q in panels) if panels else 1.0
    scale = 0.45 * size / reach
    for i, (offset, q) in enumerate(panels):
        q = np.asarray(q, dtype=float)
        cx, cy = i * size + size / 2, size / 2
        if i:
            cv.line(i * size, 0, i * size, size + 35, (200, 200, 200))
        if airy_radius:
            cv.circle(cx, cy, max(airy_radius * scale, 1.0), AIRY, dashed=True)
        if len(q):
            c = q.mean(axis=0)
            cv.dots(cx + (q[:, 0] - c[0]) * scale, cy - (q[:, 1] - c[1]) * scale, COLOURS[0])
            r = np.hypot(q[:, 0] - c[0], q[:, 1] - c[1])
            rms = float(np.sqrt(np.mean(r**2)))
        else:
            rms = float("nan")
        cv.text(i * size + 6, size + 2, f"DZ {_num(offset)}")
        cv.text(i * size + 6, size + 18, f"RMS {_num(rms)}")
    return cv.pixels


def png_bytes(rgba) -> bytes:
    """The PNG file of an RGBA uint8 image (rows top to bottom)."""
    img = np.ascontiguousarray(rgba, dtype=np.uint8)
    h, w = img.shape[:2]
    raw = np.zeros((h, 1 + 4 * w), dtype=np.uint8)  # each row: filter type 0, then its pixels
    raw[:, 1:] = img.reshape(h, 4 * w)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)  # 8 bits, RGBA, deflate, no filter set, no interlace
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def write_png(path: str, rgba) -> None:
    with open(path, "wb") as fh:
        fh.write(png_bytes(rgba))


def airy_radius(wavelength: float, focal_ratio: float) -> float:
    """The Airy disc's first dark ring, 1.22 λ N (same units as λ)."""
    return 1.22 * float(wavelength) * float(focal_ratio)
