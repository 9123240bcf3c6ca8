"""Where the geometric methods break, and what rasterkern does instead (README, "Where the methods
break", cases 3, 4 and 5): degenerate and sliver triangles, clipping at the near plane and the
guard band, huge and tiny coordinates, and the drift of the incremental Ps := Ps + Δp.

Expected coverage and depth are computed here with float64 numpy (point-in-triangle tests on
pixel centres, ray casting), never with the renderer's code.
"""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import analytic, primitives

# A screen-space orthographic camera: world (x, y, z) appears at screen (x, H - y), view depth
# 10 - z. W and H are powers of two, so the mapping is exact in floating point.
W, H = 64, 32


def screen_camera(width=W, height=H):
    return rk.OrthographicCamera(eye=(width / 2, height / 2, 10.0), target=(width / 2, height / 2, 0.0),
                                 up=(0.0, 1.0, 0.0), view_height=float(height), width=width,
                                 height=height, near=1.0, far=20.0)


def world(xy, z=0.0, height=H):
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.c_[xy[:, 0], height - xy[:, 1], np.broadcast_to(z, len(xy))]


def edge_functions(tri, px, py):
    """(3, n) signed edge functions of the screen triangle ``tri`` (3, 2) at the points, scaled
    to pixel distances and oriented so that the inside is positive."""
    out = []
    area = (tri[1, 0] - tri[0, 0]) * (tri[2, 1] - tri[0, 1]) - (tri[2, 0] - tri[0, 0]) * (tri[1, 1] - tri[0, 1])
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        e = (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
        out.append(np.sign(area) * e / np.hypot(*(b - a)))
    return np.array(out)


def pixel_centres(width=W, height=H):
    jj, ii = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return jj, ii


LIGHTS = [rk.DirectionalLight((0.3, -0.4, -0.8), 1.0), rk.PointLight((20.0, 40.0, 30.0), 0.6)]
MODES = ("flat", "gouraud", "phong")


# ------------------------------------------------------------ 3. degenerate and sliver triangles
def test_horizontal_edges_are_filled_by_the_fill_rule_without_dividing_by_zero():
    """The lecture's edge increment 1/(y1 - y2) is infinite for a horizontal edge; rasterkern
    never evaluates an edge at a scanline it does not span, so a rectangle whose top and bottom
    edges lie exactly on pixel-centre rows is filled exactly once by the top-left rule."""
    tl, bl, br, tr = (4.5, 3.5), (4.5, 20.5), (40.5, 20.5), (40.5, 3.5)
    # naive: x of the top edge at the top scanline, by the incremental slope
    (xa, ya), (xb, yb) = tl, tr
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_slope = np.float64(xb - xa) / np.float64(yb - ya)
        naive_x = xa + (3.5 - ya) * inv_slope
    assert np.isinf(inv_slope) and np.isnan(naive_x)
    v = world([tl, bl, br, tr])
    faces = [[0, 1, 2], [0, 2, 3]]
    for mode in MODES + ("wireframe",):
        frame = rk.render(rk.Mesh(v, faces), camera=screen_camera(), lights=LIGHTS, shading=mode)
        assert np.isfinite(frame.color).all()
        if mode == "wireframe":
            continue
        expect = np.zeros((H, W), dtype=bool)
        expect[3:20, 4:40] = True      # rows [ceil(3.5 - ½), ceil(20.5 - ½)), columns likewise
        np.testing.assert_array_equal(frame.mask, expect)
        jj, ii = pixel_centres()
        for k, face in enumerate(faces):
            e = edge_functions(np.array([[tl, bl, br, tr][i] for i in face], float), jj, ii)
            inside = (e > 1e-9).all(axis=0)
            assert (frame.face_id[inside] == k).all()


def test_degenerate_triangles_draw_nothing():
    pts = {
        "repeated vertex": [(10.5, 5.5), (10.5, 5.5), (30.5, 20.5)],
        "one point": [(12.5, 7.5)] * 3,
        "collinear on a row of centres": [(2.5, 9.5), (20.5, 9.5), (50.5, 9.5)],
        "collinear on a column of centres": [(7.5, 1.5), (7.5, 12.5), (7.5, 30.5)],
        "collinear diagonal through centres": [(0.5, 0.5), (10.5, 10.5), (25.5, 25.5)],
    }
    v = np.concatenate([world(p, z=float(i)) for i, p in enumerate(pts.values())])
    faces = np.arange(len(v)).reshape(-1, 3)
    for mode in MODES + ("wireframe",):
        for cull in (True, False):
            frame = rk.render(rk.Mesh(v, faces, normals=np.tile([0.0, 0.0, 1.0], (len(v), 1))),
                              camera=screen_camera(), lights=LIGHTS, shading=mode,
                              cull_backfaces=cull)
            assert not frame.mask.any(), f"{mode}: degenerate triangles drew pixels"
            assert np.isfinite(frame.color).all()


# The sliver that showed the problem: its third corner lies 1e-13 px off the line through the
# other two, and it covers one pixel centre exactly.
SLIVER = ([(52.5, 55.5), (31.5, 8.5), (21.314415531344054, -14.2963080965162)],
          [-2.3471333357304114, -1.0089311543838164, -4.765334419175989])


def random_slivers(rng, count):
    out = [SLIVER]
    while len(out) < count:
        a = np.floor(rng.uniform(-8, 72, 2)) + 0.5
        b = np.floor(rng.uniform(-8, 72, 2)) + 0.5
        d = b - a
        if not np.hypot(*d) > 4:
            continue
        t = rng.uniform(-0.4, 1.4)
        off = 10.0 ** rng.uniform(-14, -3) * rng.choice([-1, 1])
        c = a + t * d + off * np.array([-d[1], d[0]]) / np.hypot(*d)
        out.append(([tuple(a), tuple(b), tuple(c)], list(rng.uniform(-5, 5, 3))))
    return out


def test_slivers_keep_depth_and_colour_within_their_corners():
    """A sliver's plane gradients are ~(value change)/(thickness): rounded to float32 and
    multiplied by offsets along its length they used to put its depth keys (and Gouraud
    colours) orders of magnitude outside its corner values. rasterkern interpolates a triangle
    thinner than 2**-18 of its length along its longest edge only."""
    sw = sh = 64
    cam = screen_camera(sw, sh)
    pts, zs = SLIVER
    # naive: the float32 plane through the corner keys, anchored at the top corner
    tri = np.array(pts)
    key = 10.0 - np.array(zs)                         # the view depth at the corners
    order = np.argsort(tri[:, 1], kind="stable")
    p, k = tri[order], key[order]
    d1, d2 = p[1] - p[0], p[2] - p[0]
    area2 = d1[0] * d2[1] - d2[0] * d1[1]
    gx = np.float32(((k[1] - k[0]) * d2[1] - (k[2] - k[0]) * d1[1]) / area2)
    gy = np.float32(((k[2] - k[0]) * d1[0] - (k[1] - k[0]) * d2[0]) / area2)
    jj, ii = pixel_centres(sw, sh)
    inside = (edge_functions(tri, jj, ii) > -1e-9).all(axis=0)
    assert inside.sum() >= 1
    cx, cy = jj[inside][0], ii[inside][0]
    naive = np.float32(k[0]) + gx * np.float32(cx - p[0, 0]) + gy * np.float32(cy - p[0, 1])
    assert abs(float(naive) - k.mean()) > 100 * np.ptp(k), "the naive plane should blow up here"

    rng = np.random.default_rng(5)
    renderer = rk.Renderer(sw, sh)
    mat = rk.Material(ka=0.2, kd=0.7, ks=0.0, shininess=1.0)
    ltuple = [("directional", (0.3, -0.4, -0.8), (1.0, 1.0, 1.0))]
    mdict = dict(ka=0.2, kd=0.7, ks=0.0, shininess=1.0, color=(1, 1, 1), specular_color=(1, 1, 1))
    drawn = 0
    for pts, zs in random_slivers(rng, 150):
        v = world(pts, z=np.array(zs), height=sh)
        nrm = rng.normal(size=(3, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        mesh = rk.Mesh(v, [[0, 1, 2]], normals=nrm)
        depth = 10.0 - np.array(zs)
        for mode in ("flat", "gouraud"):
            frame = renderer.render(mesh, camera=cam, lights=[rk.DirectionalLight((0.3, -0.4, -0.8))],
                                    material=mat, shading=mode, cull_backfaces=False, ambient=1.0)
            assert np.isfinite(frame.color).all()
            if not frame.mask.any():
                continue
            drawn += 1
            d = frame.depth[frame.mask]
            slack = 1e-3 * np.ptp(depth) + 1e-5 * depth.max()
            assert d.min() >= depth.min() - slack and d.max() <= depth.max() + slack, (pts, zs)
            if mode == "gouraud":
                # Gouraud's intensities, front or flipped, at the three vertices
                vi = np.concatenate([analytic.shade(s * nrm, v, None, (0, 0, 1), ltuple, (1, 1, 1), mdict)
                                     for s in (1.0, -1.0)])[:, 0]
                c = frame.color[frame.mask][:, 0]
                slack = 1e-3 * np.ptp(vi) + 1e-5
                assert c.min() >= vi.min() - slack and c.max() <= vi.max() + slack, (pts, zs)
    assert drawn > 20


def test_needles_cover_exactly_the_pixel_centres_inside_them():
    rng = np.random.default_rng(9)
    cam = screen_camera()
    jj, ii = pixel_centres()
    renderer = rk.Renderer(W, H)
    checked = 0
    for _ in range(120):
        a = rng.uniform(0, W, 2) * [1, H / W]
        ang = rng.uniform(0, np.pi)
        length = rng.uniform(10, 60)
        width = rng.uniform(0.02, 0.6)
        d = np.array([np.cos(ang), np.sin(ang)])
        b = a + length * d
        c = a + 0.5 * length * d + width * np.array([-d[1], d[0]])
        tri = np.array([a, b, c])
        frame = renderer.render(rk.Mesh(world(tri), [[0, 1, 2]]), camera=cam, lights=LIGHTS,
                                shading="flat", cull_backfaces=False)
        e = edge_functions(tri, jj, ii)
        inside = (e > 1e-7).all(axis=0)
        outside = (e < -1e-7).any(axis=0)
        assert frame.mask[inside].all() and not frame.mask[outside].any()
        checked += int(inside.sum())
    assert checked > 100


# --------------------------------------------------------------------------------- 4. clipping
def ray_cast_triangle(cam, tri):
    """Möller–Trumbore through every pixel centre: (hit mask, view depth) of the triangle."""
    o, d = analytic.pixel_rays(cam.view_matrix, cam.projection_matrix(), cam.width, cam.height)
    e1, e2 = tri[1] - tri[0], tri[2] - tri[0]
    pv = np.cross(d, e2)
    det = pv @ e1
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tv = o - tri[0]
        u = (tv * pv).sum(axis=1) * inv
        qv = np.cross(tv, e1)
        v = (d * qv).sum(axis=1) * inv
        t = (qv @ e2) * inv
    # u, v barycentrics; t in [0, 1] spans near .. far along the ray
    margin = 1e-9
    hit = (u > margin) & (v > margin) & (u + v < 1 - margin) & (t >= 0) & (t <= 1)
    sure_miss = (u < -margin) | (v < -margin) | (u + v > 1 + margin) | (t < 0) | (t > 1) | ~np.isfinite(t)
    p = o + t[:, None] * d
    depth = -(p @ cam.view_matrix[2, :3] + cam.view_matrix[2, 3])
    shape = (cam.height, cam.width)
    return hit.reshape(shape), sure_miss.reshape(shape), depth.reshape(shape)


def test_triangle_lying_in_the_near_plane_is_kept_or_dropped_whole():
    """All three corners of a triangle in the near plane have the same z + w, so the near test
    decides for the whole triangle at once: it is never cut into a rounding-dependent piece."""
    rng = np.random.default_rng(2)
    for near, far in ((0.5, 10.0), (1e-3, 1e3), (0.1, 1e6), (1e-6, 1e2)):
        cam = rk.Camera(eye=(0, 0, 0), target=(0, 0, -1), width=48, height=32, near=near, far=far, fov_y=60)
        for _ in range(4):
            xy = rng.uniform(-0.5, 0.5, (3, 2)) * near
            v = np.c_[xy, np.full(3, -near)]
            pushed = np.c_[xy, np.full(3, -near * (1 + 1e-9))]
            in_plane = rk.render((v, [[0, 1, 2]]), camera=cam, lights=LIGHTS, shading="flat",
                                 cull_backfaces=False)
            behind = rk.render((pushed, [[0, 1, 2]]), camera=cam, lights=LIGHTS, shading="flat",
                               cull_backfaces=False)
            assert behind.mask.any()
            assert not in_plane.mask.any() or (in_plane.mask == behind.mask).all()


@pytest.mark.parametrize("w_eye", [0.0, 1e-300, -1e-300, 1e-12])
def test_vertex_at_the_eye_plane(w_eye):
    """A corner with w ≈ 0 (at the eye): the naive projection x/w is inf or nan; rasterkern
    clips in clip space first. Coverage and depth match a float64 ray cast."""
    cam = rk.Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), width=64, height=48, near=0.05,
                    far=50.0, fov_y=70)
    tri = np.array([[0.3, -0.2, -w_eye], [-1.5, -0.8, -4.0], [1.2, 1.0, -3.0]])
    c = np.c_[tri, np.ones(3)] @ cam.clip_matrix().T
    with np.errstate(divide="ignore", invalid="ignore"):
        naive = c[0, :2] / c[0, 3]
    assert not np.isfinite(naive).all() or abs(naive).max() > 1e10
    hit, miss, depth = ray_cast_triangle(cam, tri)
    assert hit.sum() > 200
    for mode in MODES:
        frame = rk.render((tri, [[0, 1, 2]]), camera=cam, lights=LIGHTS, shading=mode,
                          cull_backfaces=False)
        assert np.isfinite(frame.color).all()
        assert frame.mask[hit].all() and not frame.mask[miss].any()
        np.testing.assert_allclose(frame.depth[hit], depth[hit], rtol=2e-5)


def test_triangles_far_outside_and_across_the_whole_screen():
    cam = rk.Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), width=64, height=48, near=0.1,
                    far=1e4, fov_y=60)
    # wholly outside: a million screen widths to the right
    far_right = np.array([[1e6, 0.0, -1.0], [1e6 + 1.0, 0.0, -1.0], [1e6, 1.0, -1.0]])
    frame = rk.render((far_right, [[0, 1, 2]]), camera=cam, lights=LIGHTS, shading="phong")
    assert not frame.mask.any()
    # across everything: corners 1e6 away (cut by the guard band), tilted
    # the plane z = -3 + 0.3 x - 0.2 y (one corner lies behind the eye)
    huge = np.array([[-1e6, -1e6, -3.0 - 1e5], [1e6, -1e6, -3.0 + 5e5], [0.0, 1e6, -3.0 - 2e5]])
    hit, miss, depth = ray_cast_triangle(cam, huge)
    assert hit.all()
    for mode in MODES:
        frame = rk.render((huge, [[0, 1, 2]]), camera=cam, lights=LIGHTS, shading=mode,
                          cull_backfaces=False)
        assert frame.mask.all() and np.isfinite(frame.color).all()
        np.testing.assert_allclose(frame.depth, depth, rtol=2e-5)



@pytest.mark.parametrize("size", [1e3, 1e12, 1e18, 1e19, 1e24, 1e29])
def test_a_triangle_facing_the_camera_over_the_whole_view_covers_it_at_any_size(size):
    """Corners ``size`` away, the view 1 unit across at the triangle: the guard band's cuts are
    interpolated between corners up to 1e29 times farther out. Off the cut plane by their
    rounding (at 1e19, 1e3 in clip units against a guard band of 600), they gave the top half
    of the view to nothing; each cut is put on its plane, so two cuts meet exactly at the
    guard band's corner."""
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), width=80, height=60)
    tri = np.array([[-size, -size, 0.0], [size, -size, 0.0], [0.0, size, 0.0]])
    for mode in ("flat", "phong"):
        frame = rk.render((tri, [[0, 1, 2]]), camera=cam, lights=LIGHTS, shading=mode)
        assert frame.mask.all()
        np.testing.assert_allclose(frame.depth, 3.0, rtol=1e-6)   # view depth, the plane z = 0

SCALES = [1e-20, 1e-6, 1e6, 1e20, 1e29]


@pytest.mark.parametrize("ortho", [False, True])
def test_the_same_scene_at_every_scale(ortho):
    """Scaling the whole scene (mesh, camera, lights) must not change the image. Naively, in
    float32, |L|² overflows at 1e20 (L/|L| = 0: unlit) and underflows at 1e-20; and testing the
    length of the stepped Phong normal N/w instead of N sent distant scenes to the face normal."""
    s = np.float32(1e20)
    with np.errstate(over="ignore"):
        naive_len2 = s * s + s * s + s * s
    assert np.isinf(naive_len2)                        # 1/sqrt(inf) = 0: L vanishes
    q = np.float32(1.0 / 3e20)                           # 1/w of a scene at 3e20
    assert (q * q) < np.float32(1e-12)                  # |N·q|² below the zero-normal threshold
    t = primitives.icosphere(2)

    def frame_at(scale, mode):
        mesh = rk.Mesh(t.vertices * scale, t.faces, normals=t.normals)
        common = dict(eye=(0.3 * scale, 0.2 * scale, 3.0 * scale), target=(0.0, 0.0, 0.0),
                      up=(0.0, 1.0, 0.0), width=48, height=48, near=0.1 * scale, far=9.0 * scale)
        cam = (rk.OrthographicCamera(view_height=2.5 * scale, **common) if ortho
               else rk.Camera(fov_y=45.0, **common))
        lights = [rk.PointLight((2 * scale, 2 * scale, 3 * scale), 1.0),
                  rk.DirectionalLight((0.2, -0.3, -1.0), 0.3)]
        return rk.render(mesh, camera=cam, lights=lights, shading=mode,
                         material=rk.Material(shininess=40.0))

    for mode in MODES:
        ref = frame_at(1.0, mode)
        for scale in SCALES:
            frame = frame_at(scale, mode)
            np.testing.assert_array_equal(frame.mask, ref.mask)
            np.testing.assert_allclose(frame.color, ref.color, atol=2e-5, err_msg=f"{mode} {scale}")
            np.testing.assert_allclose(frame.depth[ref.mask] / scale, ref.depth[ref.mask], rtol=2e-6)



# A scene far from the world origin, with a point light near its surface: in world-space float32
# every position there (the pixel's P, a vertex, the light, the eye) is rounded by up to
# |coordinate|·6e-8 — 6e-4 at 1e4, 6e-3 at 1e5 — next to a light 0.05 away. Shaded relative to
# the object's shading origin (positions and lights taken from it in float64, see
# rasterkern.reflection) the image does not depend on where the scene lies.
OFFSETS = [0.0, 1e4, 1e5]


def _offset_scene(kind, offset, ortho):
    """(objects, camera, lights) of a small glossy scene at world position (offset, 0, offset)."""
    c = np.array([offset, 0.0, offset])
    material = rk.Material(ka=0.1, kd=0.7, ks=0.3, shininess=16.0)
    if kind == "floor":   # a 0.1 square, the camera 0.2 away, the light 0.05 above it
        t = primitives.plane(size=0.1, segments=8, center=tuple(c))
        light = c + [0.01, 0.05, 0.0]
        eye, far, size = c + 0.2 * np.array([0.3, 1.0, 0.2]), 2.0, 0.12
    else:                 # a unit sphere, the light 0.27 from its surface, the camera 3 away
        t = primitives.icosphere(3, center=tuple(c))
        light = c + [0.4, 1.1, 0.5]
        eye, far, size = c + [0.5, 1.0, 2.8], 10.0, 2.6
    common = dict(eye=tuple(eye), target=tuple(c), width=64, height=64, near=0.01, far=far)
    cam = (rk.OrthographicCamera(view_height=size, **common) if ortho
           else rk.Camera(fov_y=40.0, **common))
    objects = [rk.SceneObject(rk.Mesh(t.vertices, t.faces, normals=t.normals), material, mode)
               for mode in MODES]
    return objects, cam, [rk.PointLight(tuple(light), 1.0)]


@pytest.mark.parametrize("ortho", [False, True])
@pytest.mark.parametrize("kind", ["floor", "sphere"])
def test_a_scene_far_from_the_world_origin_agrees_with_float64(kind, ortho):
    """Every mode at world offsets up to 1e5 agrees with the float64 reference within the
    ordinary colour tolerance (in world-space float32, Phong was 2-5 tau = 0.5/255 off there,
    and flat and Gouraud, from float32-rounded vertices, up to 2 tau)."""
    from conftest import COLOR_TOL, check_against_reference
    for offset in OFFSETS:
        objects, cam, lights = _offset_scene(kind, offset, ortho)
        for obj in objects:
            check_against_reference([obj], cam, lights, ambient=0.3, min_pixels=500,
                                    color_tol=COLOR_TOL, what=f"{kind} {obj.shading} at {offset:g}")

def test_a_small_scene_seen_from_far_away_keeps_its_precision():
    """A 0.1-wide glossy floor at the world origin, a light 0.05 above it, seen from 1e4 away
    through a 0.0005° view: the vertices are rounded relative to the object's shading origin
    (the point of its bounds nearest the eye), not to the distant eye, where they would lose
    ~6e-4 of their position (Gouraud was 6 tau off so). Phong's point is stepped here
    (affine interpolation: found from the depth, ~1e-7 of 1e4 is lost, see "What does not
    hold")."""
    from conftest import COLOR_TOL, check_against_reference
    t = primitives.plane(size=0.1, segments=8)
    material = rk.Material(ka=0.1, kd=0.7, ks=0.3, shininess=16.0)
    distance = 1e4
    cam = rk.Camera(eye=(0.3 * distance, distance, 0.2 * distance), target=(0.0, 0.0, 0.0),
                    fov_y=float(np.degrees(2 * np.arctan(0.06 / distance))), width=64,
                    height=64, near=0.5 * distance, far=2 * distance)
    lights = [rk.PointLight((0.01, 0.05, 0.0), 1.0)]
    for mode in MODES:
        obj = rk.SceneObject(rk.Mesh(t.vertices, t.faces, normals=t.normals), material, mode)
        check_against_reference([obj], cam, lights, ambient=0.3, min_pixels=500,
                                interpolation="affine", color_tol=COLOR_TOL,
                                what=f"far-seen floor, {mode}")


# ------------------------------------------------------------------------ 5. incremental drift
def naive_edge_walk(rows, x0=10.37, y0=0.41, dxdy=0.7391, gx=1.1e-4, gy=-0.6e-4, v0=0.35):
    """The lecture's incremental scanline algorithm in float32 without re-seeding: the left
    edge's x and value are stepped once per scanline. Returns (max |x error| in pixels, number
    of rows whose first covered column is wrong, max |value error| at the edge)."""
    f32 = np.float32
    yc = np.arange(rows) + 0.5
    x_exact = x0 + (yc - y0) * dxdy
    x = np.cumsum(np.r_[f32(x_exact[0]), np.full(rows - 1, f32(dxdy), f32)], dtype=f32)
    v_exact = v0 + gx * (x_exact - x0) + gy * (yc - y0)
    v = np.cumsum(np.r_[f32(v_exact[0]), np.full(rows - 1, f32(gy + gx * dxdy), f32)], dtype=f32)
    wrong = int((np.ceil(x.astype(np.float64) - 0.5) != np.ceil(x_exact - 0.5)).sum())
    return (float(np.abs(x - x_exact).max()), wrong, float(np.abs(v - v_exact).max()))


def test_naive_edge_walking_drifts_with_the_number_of_scanlines():
    short = naive_edge_walk(64)
    tall = naive_edge_walk(8192)
    assert short[1] == 0 and tall[0] > 0.1 and tall[1] > 100      # measured 0.215 px, 552 rows
    assert tall[2] > 50 * short[2]                                 # measured 5.4e-5 vs 4.9e-7


def test_edges_from_the_edge_equations_do_not_drift_over_8192_scanlines():
    """rasterkern evaluates each edge afresh at every scanline: a long edge crossing 8192 rows
    covers exactly the pixel centres on its inner side, at the last row as at the first."""
    tw, th = 64, 8192
    tri = np.array([[10.37, 0.41], [10.37 + 0.004913 * 8200, 8200.41], [-30.0, 8200.41]])
    frame = rk.render(rk.Mesh(world(tri, height=th), [[0, 1, 2]]), camera=screen_camera(tw, th),
                      lights=LIGHTS, shading="flat", cull_backfaces=False)
    jj, ii = pixel_centres(tw, th)
    e = edge_functions(tri, jj, ii)
    inside = (e > 1e-7).all(axis=0)
    outside = (e < -1e-7).any(axis=0)
    assert inside[-1].any() and outside[-1].any()
    assert frame.mask[inside].all() and not frame.mask[outside].any()


def test_span_drift_is_bounded_and_every_span_is_reseeded():
    """Ps := Ps + Δp over spans of 6400-8192 pixels, 64 scanlines, Gouraud, in float32.
    Bound: each step loses at most half an ulp of the running value, so after N steps
    |error| <= N * 2**-24 * max|I| (plus the float32 seed). Measured here: see the README."""
    tw, th = 8192, 64
    # corners (-20, -20), (16000, -20), (-20, 120) on screen, at different depths and normals
    tri = np.array([[-20.0, -20.0], [16000.0, -20.0], [-20.0, 120.0]])
    v = world(tri, z=np.array([0.0, 2.0, -1.0]), height=th)
    nrm = np.array([[0.1, 0.2, 1.0], [0.9, -0.3, 0.3], [-0.5, 0.6, 0.6]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    if np.cross(v[1] - v[0], v[2] - v[0])[2] < 0:
        v, nrm = v[[0, 2, 1]], nrm[[0, 2, 1]]
    mdict = dict(ka=0.2, kd=0.8, ks=0.0, shininess=1.0, color=(1, 1, 1), specular_color=(1, 1, 1))
    light = ("directional", (-0.2, -0.3, -0.9), (1.0, 1.0, 1.0))
    frame = rk.render(rk.Mesh(v, [[0, 1, 2]], normals=nrm), camera=screen_camera(tw, th),
                      lights=[rk.DirectionalLight(light[1], 1.0)], ambient=1.0, shading="gouraud",
                      material=rk.Material(ka=0.2, kd=0.8, ks=0.0, shininess=1.0))
    vi = analytic.shade(nrm, v, None, (0, 0, 1), [light], (1, 1, 1), mdict)[:, 0]
    # exact: barycentric interpolation of the vertex intensities at every pixel centre
    jj, ii = pixel_centres(tw, th)
    sx, sy = v[:, 0], th - v[:, 1]
    det = (sx[1] - sx[0]) * (sy[2] - sy[0]) - (sx[2] - sx[0]) * (sy[1] - sy[0])
    b1 = ((jj - sx[0]) * (sy[2] - sy[0]) - (sx[2] - sx[0]) * (ii - sy[0])) / det
    b2 = ((sx[1] - sx[0]) * (ii - sy[0]) - (jj - sx[0]) * (sy[1] - sy[0])) / det
    exact = vi[0] * (1 - b1 - b2) + vi[1] * b1 + vi[2] * b2
    err = np.where(frame.mask, np.abs(frame.color[..., 0] - exact), 0.0)
    span = frame.mask.sum(axis=1)
    assert span.min() > 6000 and frame.mask[:, 0].all()
    bound = span.max() * 2.0 ** -24 * vi.max() + 1e-6
    assert err.max() <= bound, (err.max(), bound)
    # every span starts from its plane: the first 64 pixels of every row are as exact as a
    # direct float32 evaluation, whatever the row
    assert err[:, :64].max() < 2e-6
    # and the error does not grow from row to row
    per_row = err.max(axis=1)
    assert per_row[-8:].max() <= 2.0 * per_row[:8].max() + 1e-6


def test_a_triangle_with_a_nan_attribute_is_dropped_not_drawn():
    """The last guard of setup: a plane value or gradient out of range, or NaN, drops the
    triangle. Validation keeps NaN out of a Mesh; here one is written into the normals after
    it, as a kernel bug or a caller writing into the arrays could. Phong interpolates the
    normals, so they are planes of its triangles. Each of the two triangles draws its own half
    of the screen; the one using the NaN vertex must draw nothing at all, the other as before."""
    shading = "phong"
    v = world([(4, 4), (60, 4), (4, 28), (60, 28)])
    faces = [[0, 2, 1], [1, 2, 3]]
    mesh = rk.Mesh(v, faces, normals=np.tile([0.0, 0.0, 1.0], (4, 1)))
    clean = rk.render(mesh, camera=screen_camera(), shading=shading)
    owner = mesh.normals.base        # (a Mesh's arrays are read-only views: write past that)
    owner.flags.writeable = True
    owner[3] = np.nan
    assert np.isnan(mesh.normals[3]).all()
    frame = rk.render(mesh, camera=screen_camera(), shading=shading)
    assert np.isfinite(frame.color).all()
    assert (clean.face_id == 1).sum() > 100
    assert not (frame.face_id == 1).any(), "the triangle with the NaN normal was drawn"
    np.testing.assert_array_equal(frame.face_id == 0, clean.face_id == 0)
