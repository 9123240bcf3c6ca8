"""Property-based tests (hypothesis) over random triangles and cameras with extreme values.

For every generated scene, either a ValueError naming the problem is raised, or the frame
* holds no NaN or inf in its colour buffer, finite depth exactly where a face was drawn and inf
  elsewhere, and only valid face ids;
* writes no pixel whose centre lies outside the screen bounding box of the triangle clipped to
  the near plane (clipped and projected here in float64, independently of the renderer);
* has depths within the clipped triangle's range of depths, up to the float32 precision of a
  plane of depth keys (a few ulps of the triangle's largest key);
* has colours within the largest value the reflection model can take for the scene.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import rasterkern as rk

SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
ULP = 2.0 ** -24

# magnitudes from 1e-8 to 1e8, of either sign, and ordinary values
_extreme = st.builds(lambda s, e: s * 10.0 ** e, st.sampled_from([-1.0, 1.0]), st.floats(-8.0, 8.0))
coord = st.one_of(st.floats(-3.0, 3.0), _extreme, st.just(0.0))
point = st.tuples(coord, coord, coord)


def clip_near(c):
    """Sutherland–Hodgman of a clip-space polygon (n, 4) against z + w >= 0, float64."""
    out = []
    n = len(c)
    for i in range(n):
        p, q = c[i], c[(i + 1) % n]
        dp, dq = p[2] + p[3], q[2] + q[3]
        if dp >= 0:
            out.append(p)
            if dq < 0:
                out.append(p + dp / (dp - dq) * (q - p))
        elif dq >= 0:
            out.append(q + dq / (dq - dp) * (p - q))
    return np.array(out)


def reflection_bound(mat, lights, ambient):
    c, s = np.asarray(mat.color), np.asarray(mat.specular_color)
    total = sum(np.asarray(light.intensity) for light in lights)
    return mat.ka * np.asarray(ambient) * c + total * (mat.kd * c + mat.ks * s)


def check_frame(frame, cam, tri, mode, mat, lights, ambient):
    h, w = cam.height, cam.width
    assert np.isfinite(frame.color).all(), "NaN or inf in the colour buffer"
    mask = frame.mask
    assert set(np.unique(frame.face_id)) <= {-1, 0}
    assert np.isfinite(frame.depth[mask]).all() and np.isinf(frame.depth[~mask]).all()
    assert (frame.color <= reflection_bound(mat, lights, ambient) * (1 + 1e-4) + 1e-6).all()
    poly = clip_near(np.c_[tri, np.ones(3)] @ cam.clip_matrix().T)
    if len(poly) < 3:
        assert not mask.any(), "pixels drawn for a triangle wholly behind the near plane"
        return
    sx = (poly[:, 0] / poly[:, 3] + 1.0) / 2.0 * w
    sy = (1.0 - poly[:, 1] / poly[:, 3]) / 2.0 * h
    if not mask.any():
        return
    rows, cols = np.nonzero(mask)
    slack = (0.5 if mode == "wireframe" else 0.0) + 1e-6
    scale = 1e-9 * max(1.0, float(np.abs(np.r_[sx, sy]).max()))
    assert (cols + 0.5 >= sx.min() - slack - scale).all() and (cols + 0.5 <= sx.max() + slack + scale).all(), \
        "a pixel left or right of the clipped triangle's bounding box"
    assert (rows + 0.5 >= sy.min() - slack - scale).all() and (rows + 0.5 <= sy.max() + slack + scale).all(), \
        "a pixel above or below the clipped triangle's bounding box"
    if mode == "wireframe":
        return
    d = frame.depth[mask].astype(np.float64)
    if cam.orthographic:
        view_z = np.c_[tri, np.ones(3)] @ cam.view_matrix[2]
        lo, hi = -view_z.max(), -view_z.min()
        # the key -(z_ndc + 1) in [-2, 0] is float32: at most a few ulps of (far - near)
        tol = 16 * ULP * (cam.far - cam.near) + 1e-6 * hi
        assert (d >= lo - tol).all() and (d <= hi + tol).all()
    else:
        lo, hi = poly[:, 3].min(), poly[:, 3].max()
        # the key 1/w is a float32 plane: its error is a few ulps of the triangle's largest key
        # 1/lo, i.e. relative to a depth d about (ulps) * d / lo
        tol = (8 + w) * ULP * d * d / lo + 1e-6 * d
        assert (d >= lo - tol).all() and (d <= hi + tol).all()
    assert (d < cam.far * (1 + 1e-6)).all()


@settings(max_examples=600, **SETTINGS)
@given(tri=st.tuples(point, point, point), aim=st.tuples(*[st.floats(0.0, 1.0)] * 2),
       view_dir=point, distance=st.floats(-6.0, 8.0),
       wild_eye=st.one_of(st.none(), st.none(), st.none(), point),
       up=st.sampled_from([(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.3, -0.2, 0.9)]),
       ortho=st.booleans(), fov=st.floats(-2.0, math.log10(179.0)), view_height=st.floats(-3.0, 2.0),
       near=st.floats(-7.0, -0.05), far=st.floats(0.05, 9.0),
       size=st.tuples(st.integers(1, 48), st.integers(1, 48)),
       mode=st.sampled_from(["wireframe", "flat", "gouraud", "phong"]),
       cull=st.sampled_from([False, False, True]),
       interpolation=st.sampled_from(["perspective", "affine"]),
       normals=st.sampled_from(["random", "zero", "opposite"]), seed=st.integers(0, 2**16))
def test_random_triangles_and_cameras(tri, aim, view_dir, distance, wild_eye, up, ortho, fov,
                                      view_height, near, far, size, mode, cull, interpolation,
                                      normals, seed):
    """The camera looks at a point of the triangle from 1e-6 to 1e8 away (or from anywhere), with
    near and far planes from 1e-7 to 1e9 times that distance, fields of view from 0.01 to 179
    degrees, images from 1 x 1 to 48 x 48 pixels."""
    tri = np.asarray(tri, dtype=np.float64)
    u, v = aim
    if u + v > 1.0:
        u, v = 1.0 - u, 1.0 - v
    target = tuple(tri[0] + u * (tri[1] - tri[0]) + v * (tri[2] - tri[0]))
    direction = np.asarray(view_dir, dtype=np.float64)
    assume(np.linalg.norm(direction) > 0.0)
    eye = wild_eye if wild_eye is not None else tuple(
        np.asarray(target) + direction / np.linalg.norm(direction) * 10.0 ** distance)
    rng = np.random.default_rng(seed)
    nrm = {"random": rng.normal(size=(3, 3)), "zero": np.zeros((3, 3)),
           "opposite": np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])}[normals]
    reach = float(np.linalg.norm(np.asarray(eye) - np.asarray(target))) or 1.0
    near_d = max(reach * 10.0 ** near, 1e-30)
    far_d = min(reach * 10.0 ** far, 1e30)
    assume(far_d > near_d)
    common = dict(eye=eye, target=target, up=up, width=size[0], height=size[1], near=near_d, far=far_d)
    try:
        cam = (rk.OrthographicCamera(view_height=reach * 10.0 ** view_height, **common) if ortho
               else rk.Camera(fov_y=10.0 ** fov, **common))
    except ValueError as exc:       # eye == target, up parallel to the view: named errors
        assert "camera" in str(exc)
        assume(False)
    mat = rk.Material(ka=0.2, kd=0.6, ks=0.4, shininess=float(rng.choice([0.0, 1.0, 64.0, 1e6])))
    lights = [rk.PointLight(tuple(tri.mean(axis=0) + rng.normal(size=3)), 1.0),
              rk.DirectionalLight((0.2, -1.0, -0.3), 0.5), rk.PointLight(tuple(tri[0]), 0.7)]
    try:
        frame = rk.render(rk.Mesh(tri, [[0, 1, 2]], normals=nrm), camera=cam, lights=lights,
                          material=mat, shading=mode, cull_backfaces=cull,
                          interpolation=interpolation, ambient=1.0)
    except ValueError as exc:       # near plane too close for the object's size: named
        assert "near" in str(exc)
        return
    check_frame(frame, cam, tri, mode, mat, lights, (1.0, 1.0, 1.0))


SW = SH = 64


@settings(max_examples=200, **SETTINGS)
@given(a=st.tuples(st.integers(-8, 72), st.integers(-8, 72)),
       b=st.tuples(st.integers(-8, 72), st.integers(-8, 72)),
       t=st.floats(-0.5, 1.5), offset=st.floats(-15.0, 0.0), side=st.sampled_from([-1.0, 1.0]),
       snap=st.booleans(), zs=st.tuples(*[st.floats(-5.0, 5.0)] * 3), seed=st.integers(0, 2**16))
def test_random_slivers_stay_within_their_corner_values(a, b, t, offset, side, snap, zs, seed):
    """Near-degenerate triangles (the third corner within 1e-15..1 px of the line through the
    other two, corners at pixel centres or not): depth and Gouraud colour never leave the range
    of their corner values by more than 0.1% of that range."""
    a = np.asarray(a, float) + (0.5 if snap else 0.37)
    b = np.asarray(b, float) + (0.5 if snap else 0.61)
    d = b - a
    assume(np.hypot(*d) > 2.0)
    c = a + t * d + side * 10.0 ** offset * np.array([-d[1], d[0]]) / np.hypot(*d)
    v = np.c_[[a[0], b[0], c[0]], SH - np.array([a[1], b[1], c[1]]), zs]
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(3, 3))
    cam = rk.OrthographicCamera(eye=(SW / 2, SH / 2, 10.0), target=(SW / 2, SH / 2, 0.0),
                                up=(0.0, 1.0, 0.0), view_height=float(SH), width=SW, height=SH,
                                near=1.0, far=20.0)
    mat = rk.Material(ka=0.2, kd=0.8, ks=0.0, shininess=1.0)
    frame = rk.render(rk.Mesh(v, [[0, 1, 2]], normals=nrm), camera=cam, material=mat, ambient=1.0,
                      lights=[rk.DirectionalLight((0.3, -0.4, -0.8), 1.0)], shading="gouraud",
                      cull_backfaces=False)
    assert np.isfinite(frame.color).all()
    if not frame.mask.any():
        return
    depth = 10.0 - np.asarray(zs)
    got = frame.depth[frame.mask]
    slack = 1e-3 * np.ptp(depth) + 1e-5 * depth.max()
    assert got.min() >= depth.min() - slack and got.max() <= depth.max() + slack
    # Gouraud: the intensities at the corners, front or flipped (culling is off)
    unit = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    light = np.array([-0.3, 0.4, 0.8]) / np.linalg.norm([0.3, 0.4, 0.8])
    nl = np.r_[unit @ light, -unit @ light]
    corner = 0.2 + 0.8 * np.maximum(nl, 0.0)
    col = frame.color[frame.mask][:, 0]
    slack = 1e-3 * np.ptp(corner) + 1e-5
    assert col.min() >= corner.min() - slack and col.max() <= corner.max() + slack
