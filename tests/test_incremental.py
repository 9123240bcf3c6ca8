"""Incremental (Ps := Ps + Δp along a span) against direct per-pixel evaluation, on spans 4096
and 8192 pixels long.

One large triangle covers whole rows of a W x 16 image (it stays inside the clipping guard band,
so it is rasterised unclipped). rasterkern seeds every span from the triangle's planes at its
first pixel and then adds the float32 increment once per pixel; the float64 reference evaluates
every pixel directly from barycentrics. Each step can lose up to half an ulp, and with a constant
increment the rounding errors tend to have the same sign, so the drift grows linearly with the
number of steps N.

Stated bounds (N = span length in pixels; colours here are <= ~1.2):
* colour: |I - I_direct| <= N * 2**-24 (half an ulp of 1.0 per step): 2.4e-4 at N = 4096,
  4.9e-4 at N = 8192. Measured maxima: 7.7e-5 (4096, Gouraud) and 2.2e-4 (8192, Gouraud,
  orthographic); Phong 7.4e-5 / 1.1e-4. (A direct float32 evaluation is off by ~1e-6.)
* depth, perspective camera: |d - d_direct| / d <= 2 * N * 2**-24 (the key 1/w is stepped):
  4.9e-4 at 4096; measured 1.5e-4 (4096), 1.3e-5 (8192, a different triangle shape).
* depth, orthographic camera: the key is -(z_ndc + 1) = -2 (d - near) / (far - near) in
  [-2, 0] and depth = near - (far - near)/2 * key, so |d - d_direct| <= N * 2**-24 * (d_max -
  near) (absolute), d_max the triangle's farthest corner: 1.3e-3 at 4096 with d_max = 6,
  near = 0.5; measured 3.8e-4 (4096) and 5.0e-4 (8192), i.e. 1.1e-4 relative at depths 2..6
  (with the key -z_ndc, which stepped a plane near 1 and was bounded by (far - near)/2 = 24.75
  instead of d_max - near: 1.9e-3 and 2.5e-3).
* at the start of every span (first 64 pixels) the error is that of a direct float32
  evaluation, <= conftest.COLOR_TOL: each span is seeded afresh, nothing accumulates across rows.

The lights keep N.L well above 0 on the whole triangle: where N.L crosses 0 the model switches
the specular term off, a discontinuity at which float32 and float64 legitimately differ by the
full specular term.
"""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk

from conftest import COLOR_TOL, project, render_references, render_rk

H = 16
GUARD_PIXELS = 8192.0       # the triangle stays well inside this margin around the image
STEP_LOSS = 2.0 ** -24


def wide_triangle(width, ortho, depths=(2.0, 6.0, 3.0)):
    """A triangle whose corners are at screen (-50, -0.9m), (W + 0.95*8192, -0.9m),
    (-50, H + 0.9m) with m = 8192*H/W (the guard band's vertical margin is proportionally
    smaller for a wide image), at the given view depths; camera at the origin looking down -z."""
    common = dict(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0),
                  width=width, height=H, near=0.5, far=50.0)
    cam = (rk.OrthographicCamera(view_height=0.05, **common) if ortho
           else rk.Camera(fov_y=1.0, **common))
    P = cam.projection_matrix()
    m = GUARD_PIXELS * H / width
    screen = [(-50.0, -0.9 * m), (width + 0.95 * GUARD_PIXELS, -0.9 * m), (-50.0, H + 0.9 * m)]
    pts = []
    for (sx, sy), d in zip(screen, depths):
        nx, ny = 2.0 * sx / width - 1.0, 1.0 - 2.0 * sy / H
        scale = 1.0 if ortho else d
        pts.append([nx * scale / P[0, 0], ny * scale / P[1, 1], -d])
    v = np.array(pts)
    s, _ = project(cam, v)
    if (s[1, 0] - s[0, 0]) * (s[2, 1] - s[0, 1]) - (s[2, 0] - s[0, 0]) * (s[1, 1] - s[0, 1]) > 0:
        v = v[[0, 2, 1]]                     # make it counter-clockwise in NDC (front)
    normals = np.array([[0.3, 0.2, 1.0], [-0.5, 0.4, 1.0], [0.1, -0.6, 1.0]])
    return rk.Mesh(v, [[0, 1, 2]], normals=normals), cam


MATERIAL = rk.Material(ka=0.1, kd=0.6, ks=0.4, shininess=30.0, color=(0.9, 0.7, 0.5))


def lights_for(mesh):
    """A distant point light in front and a directional light: N.L > 0.8 everywhere."""
    c = mesh.vertices.mean(axis=0)
    return [rk.PointLight(tuple(c + np.array([2.0, 1.0, 60.0])), (1.0, 0.9, 0.8)),
            rk.DirectionalLight((0.1, -0.2, -1.0), (0.3, 0.3, 0.4))]


def run(width, ortho, mode, interpolation):
    mesh, cam = wide_triangle(width, ortho)
    lights = lights_for(mesh)
    obj = rk.SceneObject(mesh, MATERIAL, mode)
    frame = render_rk([obj], cam, lights, 0.2, interpolation=interpolation)
    ref = render_references([obj], cam, lights, 0.2, interpolation=interpolation)
    assert frame.info["triangles"] == 1, "the triangle must not be clipped"
    full = frame.mask.all(axis=1) & ref.mask.all(axis=1)
    assert full.sum() >= 5, f"only {full.sum()} rows are spans of {width} px"
    return frame, ref, full, cam


CASES = [(w, ortho, mode, interp) for w in (4096, 8192) for mode in ("gouraud", "phong")
         for ortho, interp in ((False, "perspective"), (False, "affine"), (True, "perspective"))]


@pytest.mark.parametrize("width,ortho,mode,interpolation", CASES,
                         ids=[f"{w}-{'ortho' if o else 'persp'}-{m}-{i[:5]}" for w, o, m, i in CASES])
def test_span_drift_is_bounded(width, ortho, mode, interpolation):
    frame, ref, full, cam = run(width, ortho, mode, interpolation)
    err = np.abs(frame.color.astype(np.float64) - ref.color).max(axis=2)[full]     # (rows, W)
    bound = width * STEP_LOSS
    assert err.max() <= bound, f"colour drift {err.max():.3g} > {bound:.3g}"
    # the start of every span is as exact as a direct float32 evaluation (re-seeded each row)
    assert err[:, :64].max() <= COLOR_TOL, f"span starts off by {err[:, :64].max():.3g}"
    d, dr = frame.depth[full].astype(np.float64), ref.depth[full]
    if ortho:
        d_bound = width * STEP_LOSS * (6.0 - cam.near)     # 6: wide_triangle's farthest corner
        assert np.abs(d - dr).max() <= d_bound, f"depth drift {np.abs(d - dr).max():.3g} > {d_bound:.3g}"
    else:
        rel = np.abs(d - dr) / dr
        assert rel.max() <= 2.0 * width * STEP_LOSS, f"relative depth drift {rel.max():.3g}"


def test_drift_grows_along_the_span_not_across_rows():
    """The error is largest towards the end of a span and does not grow from row to row."""
    frame, ref, full, _ = run(4096, True, "gouraud", "perspective")
    err = np.abs(frame.color.astype(np.float64) - ref.color).max(axis=2)[full]
    head, tail = err[:, :256].max(axis=1), err[:, -256:].max(axis=1)
    assert np.all(head <= COLOR_TOL)
    assert tail.max() > head.max(), "no drift at all would mean the spans are not stepped"
    # rows are independent: the last rows are no worse than a few times the first ones
    assert tail[-3:].max() <= 4.0 * tail[:3].max() + COLOR_TOL


def test_affine_equals_perspective_for_orthographic_cameras_bit_for_bit():
    """With an orthographic camera w = 1, so both interpolations run the very same arithmetic."""
    mesh, cam = wide_triangle(4096, True)
    scene = rk.Scene(objects=[rk.SceneObject(mesh, MATERIAL, "phong")], lights=lights_for(mesh),
                     ambient=0.2, camera=cam)
    a = rk.render(scene)
    b = rk.render(scene, interpolation="affine")
    assert a.mask.sum() > 16 * 4000
    assert a.color.tobytes() == b.color.tobytes()
