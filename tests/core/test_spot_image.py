"""Spot diagrams drawn with numpy, and the PNG writer read back by hand (chunk by chunk)."""

import struct
import zlib

import numpy as np
import pytest

from ffmg_addon.optics.spot_image import AIRY, COLOURS, airy_radius, png_bytes, spot_diagram, through_focus_row


def read_png(data: bytes) -> np.ndarray:
    """A PNG decoder for what png_bytes writes (8-bit RGBA, filter 0), checking every CRC."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, {}
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n : pos + 12 + n])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF
        chunks[kind] = chunks.get(kind, b"") + body
        pos += 12 + n
    w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", chunks[b"IHDR"])
    assert (depth, colour, interlace) == (8, 6, 0) and b"IEND" in chunks
    raw = np.frombuffer(zlib.decompress(chunks[b"IDAT"]), dtype=np.uint8).reshape(h, 1 + 4 * w)
    assert (raw[:, 0] == 0).all()
    return raw[:, 1:].reshape(h, w, 4)


def test_png_round_trip():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (7, 13, 4), dtype=np.uint8)
    np.testing.assert_array_equal(read_png(png_bytes(img)), img)


def _pixels_of(img, colour):
    ys, xs = np.nonzero(np.all(img[..., :3] == colour, axis=-1))
    return xs, ys


def test_a_ring_and_its_centre_land_where_the_scale_puts_them():
    # 720 points on a circle of radius 2e-3 about (1, -1) (plane units): the picture holds the
    # largest radius at 0.45 of its width from the centre, so the ring is 216 px out of 480.
    a = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    q = np.stack([1 + 2e-3 * np.cos(a), -1 + 2e-3 * np.sin(a)], axis=1)
    img = spot_diagram([("S0", q)], airy_radius=5e-4, size=480)
    xs, ys = _pixels_of(img[:480], COLOURS[0])
    r = np.hypot(xs - 240, ys - 240)
    assert len(r) > 500 and np.abs(r - 216).max() <= 1.5
    # The Airy circle: 5e-4 at 216 px per 2e-3 → 54 px.
    xs, ys = _pixels_of(img[:480], AIRY)
    assert np.abs(np.hypot(xs - 240, ys - 240) - 54).max() <= 1.5
    assert img.shape == (480 + 14 * 3 + 8, 480, 4)
    # The legend writes in the source's colour below the picture.
    assert len(_pixels_of(img[480:], COLOURS[0])[0]) > 50


def test_through_focus_row_draws_one_panel_per_plane_on_one_scale():
    rng = np.random.default_rng(0)
    panels = [(dz, rng.normal(size=(500, 2)) * (1e-3 + abs(dz))) for dz in (-0.01, 0.0, 0.01)]
    img = through_focus_row(panels, size=160)
    assert img.shape == (196, 480, 4)
    spread = []
    for i in range(3):
        xs, ys = _pixels_of(img[:160, 160 * i : 160 * (i + 1)], COLOURS[0])
        spread.append(np.hypot(xs - 80, ys - 80).mean())
    assert spread[1] < 0.3 * spread[0] and spread[1] < 0.3 * spread[2]  # the focus is the sharpest


def test_airy_radius():
    assert airy_radius(550e-9, 10.0) == pytest.approx(6.71e-6)
