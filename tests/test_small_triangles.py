"""Pass 1 drops small triangles that cover no pixel centre before setup (on a finely tessellated
mesh, many). Two things must hold: a triangle it drops is one the raster would have walked
without drawing anything (so no image changes), and it does drop most of them (so the work is
saved). The first is checked against the raster's own scanline walk, the second by counting."""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import triangle_setup as ts

from conftest import icosphere_mesh


def _raster_draws(x, y, width, height):
    """Whether the raster's scanline walk draws any pixel of the screen triangle with corners
    (x[i], y[i]): the corners sorted by y (stable, as setup sorts them), the rows setup gives
    it, and each row's span from the raster's own helpers."""
    order = sorted(range(3), key=lambda i: y[i])
    (x0, y0), (x1, y1), (x2, y2) = [(float(x[i]), float(y[i])) for i in order]
    r0 = max(int(np.ceil(y0 - 0.5)), 0)
    r1 = min(int(np.ceil(y2 - 0.5)), height)
    s02, s01, s12, long_left = ts.edge_slopes(x0, y0, x1, y1, x2, y2)
    for row in range(r0, r1):
        xs, xe = ts.row_span(row, x0, y0, x1, y1, s02, s01, s12, long_left, width)
        if xs < xe:
            return True
    return False


def _outside_by(tri, px, py):
    """How far (pixels) the point lies outside the triangle's edge lines: the largest distance
    beyond any one of them (<= 0 inside). float64, corners in either orientation."""
    (x0, y0), (x1, y1), (x2, y2) = tri
    sign = np.sign((x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0))
    out = -np.inf
    for (xa, ya), (xb, yb) in (((x0, y0), (x1, y1)), ((x1, y1), (x2, y2)), ((x2, y2), (x0, y0))):
        length = np.hypot(xb - xa, yb - ya)
        if length > 0:
            out = max(out, -sign * ((xb - xa) * (py - ya) - (px - xa) * (yb - ya)) / length)
    return out


def _tiny_triangles(rng, n, width, height):
    """(n, 3, 2) screen corners of triangles under ~2 pixels across, many with corners on pixel
    centres, on the lines between them, or a hair away from either (where rounding decides)."""
    centre = rng.uniform(2.0, [width - 2.0, height - 2.0], size=(n, 1, 2))
    size = 10.0 ** rng.uniform(-2.5, 0.3, size=(n, 1, 1))
    corners = centre + size * rng.uniform(-1.0, 1.0, size=(n, 3, 2))
    snap = rng.random((n, 3, 2)) < 0.3
    half = rng.random((n, 3, 2)) < 0.5
    hair = rng.choice([0.0, 0.0, 1e-12, -1e-12, 1e-9, -1e-9, 2e-6, -2e-6], size=(n, 3, 2))
    snapped = np.where(half, np.floor(corners) + 0.5, np.round(corners)) + hair
    return np.where(snap, snapped, corners)


def _counts(corners, width, height, drop):
    n = len(corners)
    faces = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
    screen = np.ascontiguousarray(corners.reshape(3 * n, 2), dtype=np.float64)
    clip = np.zeros((3 * n, 4))
    clip[:, 3] = 1.0  # (read only for faces that need clipping: none here)
    codes = np.zeros(3 * n, dtype=np.int32)
    counts = np.zeros(n, dtype=np.int32)
    ts.count_triangles(faces, clip, screen, codes, width, height, np.array([4.0, 4.0]), False,
                       drop, counts)
    return counts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dropped_triangles_are_ones_the_raster_draws_nothing_of(seed):
    width, height = 24, 20
    corners = _tiny_triangles(np.random.default_rng(seed), 6000, width, height)
    kept = _counts(corners, width, height, drop=False)
    kept_dropping = _counts(corners, width, height, drop=True)
    assert np.all(kept_dropping <= kept)
    draws = np.array([_raster_draws(t[:, 0], t[:, 1], width, height) if k else False
                      for t, k in zip(corners, kept)])
    dropped = (kept == 1) & (kept_dropping == 0)
    # safe: nothing the raster would draw is dropped
    assert not np.any(dropped & draws), np.nonzero(dropped & draws)[0][:5]
    # and useful: it drops every triangle whose bounding box, grown by a hair (1e-5 pixels),
    # holds at most 2 x 2 pixel centres (the ones pass 1 tests) and which lies more than that
    # hair apart from each of them (nearer, it keeps the triangle to be safe)
    lo = np.ceil(corners.min(axis=1) - 0.5 - 1e-5)
    hi = np.ceil(corners.max(axis=1) - 0.5 + 1e-5)
    small = (kept == 1) & np.all(hi - lo <= 2, axis=1)
    apart = np.array([small[i] and all(_outside_by(corners[i], cx + 0.5, cy + 0.5) > 1e-5
                                       for cx in range(int(lo[i, 0]), int(hi[i, 0]))
                                       for cy in range(int(lo[i, 1]), int(hi[i, 1])))
                      for i in range(len(corners))])
    assert apart.sum() > 500
    assert np.all(dropped[apart]), np.nonzero(apart & ~dropped)[0][:5]
    assert not np.any(apart & draws)


@pytest.mark.parametrize("shading", ["flat", "gouraud", "phong", "auto"])
def test_fine_mesh_renders_the_same_with_and_without_dropping(monkeypatch, shading):
    """A finely tessellated sphere, small on screen: the frame is the same bit for bit when pass
    1 keeps every triangle, and far fewer triangles reach setup when it drops."""
    mesh = icosphere_mesh(5)
    cam = rk.Camera(eye=(0.3, 0.5, 3.2), target=(0, 0, 0), up=(0, 1, 0), fov_y=40.0,
                    width=72, height=64)
    lights = [rk.PointLight(position=(2.0, 3.0, 4.0), intensity=0.8),
              rk.DirectionalLight(direction=(0.0, 0.0, -1.0), intensity=0.3)]
    material = rk.Material(ka=0.1, kd=0.6, ks=0.3, shininess=40.0)

    def render():
        return rk.render(mesh, camera=cam, lights=lights, material=material, ambient=1.0,
                         shading=shading, cull_backfaces=False)

    dropping = render()
    original = ts.count_triangles

    def keep_all(faces, clip, screen, codes, width, height, guard, cull, drop, counts, *rest):
        original(faces, clip, screen, codes, width, height, guard, cull, False, counts, *rest)

    monkeypatch.setattr(ts, "count_triangles", keep_all)
    keeping = render()
    for name in ("color", "depth", "face_id"):
        np.testing.assert_array_equal(getattr(dropping, name), getattr(keeping, name), name)
    n_drop = dropping.info["objects"][0]["triangles"]
    n_keep = keeping.info["objects"][0]["triangles"]
    assert n_drop < 0.8 * n_keep, (n_drop, n_keep)


def test_wireframe_keeps_triangles_that_cover_no_pixel():
    """Their edges are lines all the same: a sphere far away, every triangle sub-pixel."""
    mesh = icosphere_mesh(3)
    cam = rk.Camera(eye=(0.0, 0.0, 40.0), target=(0, 0, 0), up=(0, 1, 0), fov_y=40.0,
                    width=48, height=48)
    solid = rk.render(mesh, camera=cam, shading="flat")
    lines = rk.render(mesh, camera=cam, shading="wireframe", wireframe="all")
    assert solid.info["objects"][0]["triangles"] < lines.info["objects"][0]["triangles"]
    assert lines.mask.sum() >= solid.mask.sum()
