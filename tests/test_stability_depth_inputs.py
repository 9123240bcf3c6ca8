"""Where the depth test and the inputs break, and what rasterkern does instead (README, "Where
the methods break", cases 8 and 9): coplanar triangles, the depth precision of a near plane at
1e-6, and inputs that are non-finite, out of range, degenerate or too large."""

from __future__ import annotations

import tracemalloc

import numba
import numpy as np
import pytest

import rasterkern as rk
from rasterkern import analytic, primitives

LIGHTS = [rk.DirectionalLight((0.2, -0.3, -1.0), 1.0)]


def square(z, half, offset=(0.0, 0.0)):
    ox, oy = offset
    v = np.array([[ox - half, oy - half, z], [ox + half, oy - half, z], [ox + half, oy + half, z],
                  [ox - half, oy + half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


# ----------------------------------------------------------------------------------- 8. depth
@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_coplanar_overlap_facing_the_camera_keeps_the_earlier_object(mode):
    """Equal depth keys: an exact tie, which keeps the earlier triangle. The naive test
    ``key >= zbuf`` would let the later one win everywhere."""
    cam = rk.Camera(eye=(0, 0, 0), target=(0, 0, -1), width=48, height=48, near=0.1, far=100)
    a = square(-5.0, 1.5, (-0.4, 0.0))
    b = square(-5.0, 1.5, (0.4, 0.3))
    scene = rk.Scene([rk.SceneObject(a, rk.Material(color=(1, 0, 0)), mode),
                      rk.SceneObject(b, rk.Material(color=(0, 1, 0)), mode)], lights=LIGHTS, camera=cam)
    frame = rk.render(scene)
    first = frame.face_id.copy()
    # what each object covers alone
    only_a = rk.render(rk.Scene([scene.objects[0]], lights=LIGHTS, camera=cam)).mask
    only_b = rk.render(rk.Scene([scene.objects[1]], lights=LIGHTS, camera=cam)).mask
    overlap = only_a & only_b
    assert overlap.sum() > 200
    assert (first[overlap] < 2).all()                  # object 0's faces are 0 and 1
    assert (first[only_b & ~only_a] >= 2).all()


def test_coplanar_slanted_overlap_is_the_same_on_every_run_and_thread_count():
    """Two triangulations of one slanted square: the planes are the same, but each triangle's
    float32 plane rounds differently, so the winner per pixel is rounding (z-fighting, as on any
    z-buffer). It is deterministic: the same pixels on every run and for any thread count."""
    cam = rk.Camera(eye=(0.3, 0.4, 0.0), target=(0, 0, -1), width=64, height=64, near=0.1, far=100)
    v = np.array([[-1.0, -1.0, -4.0], [1.0, -1.0, -3.0], [1.0, 1.0, -3.5], [-1.0, 1.0, -4.5]])
    objs = [rk.SceneObject((v, [[0, 1, 2], [0, 2, 3]]), rk.Material(color=(1, 0, 0)), "gouraud"),
            rk.SceneObject((v, [[0, 1, 3], [1, 2, 3]]), rk.Material(color=(0, 1, 0)), "gouraud")]
    scene = rk.Scene(objs, lights=LIGHTS, camera=cam)
    most = min(2, numba.config.NUMBA_NUM_THREADS)
    runs = [rk.render(scene, threads=t) for t in (1, most, 1, most)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.face_id, runs[0].face_id)
        np.testing.assert_array_equal(r.color, runs[0].color)
    later = (runs[0].face_id >= 2) & runs[0].mask
    assert runs[0].mask.sum() > 500 and 0.0 <= later.mean() <= 1.0
    # whichever wins, the depth is the plane's
    o, d = analytic.pixel_rays(cam.view_matrix, cam.projection_matrix(), 64, 64)
    n = np.cross(v[1] - v[0], v[2] - v[0])
    t = ((v[0] - o) @ n) / (d @ n)
    p = o + t[:, None] * d
    depth = (-(p @ cam.view_matrix[2, :3] + cam.view_matrix[2, 3])).reshape(64, 64)
    m = runs[0].mask
    np.testing.assert_allclose(runs[0].depth[m], depth[m], rtol=2e-6)


NEAR, FAR = 1e-6, 1e6
DISTANCES = [1e-5, 1e-3, 1.0, 1e3, 1e5]


def naive_z_ndc(d):
    """The OpenGL depth z_ndc of view depth d, as a float32 z-buffer would hold it."""
    return np.float32((FAR + NEAR) / (FAR - NEAR) - 2.0 * FAR * NEAR / ((FAR - NEAR) * d))


@pytest.mark.parametrize("d", DISTANCES)
def test_depth_precision_with_near_1e_6_is_relative_and_the_same_at_every_distance(d):
    """rasterkern keys on 1/w in float32: two surfaces facing the camera are told apart when
    their depths differ by 2.5e-7 of the distance, at 1e-5 as at 1e5 (measured: 2e-8..1e-7).
    The naive float32 z_ndc of the same camera cannot tell 1 from 1.001, nor 1000 from 1500."""
    cam = rk.Camera(eye=(0, 0, 0), target=(0, 0, -1), width=16, height=16, near=NEAR, far=FAR, fov_y=40)
    delta = 2.5e-7
    behind = rk.SceneObject(square(-d * (1 + delta), 10 * d), shading="flat")
    front = rk.SceneObject(square(-d, 10 * d), shading="flat")
    frame = rk.render(rk.Scene([behind, front], lights=LIGHTS, camera=cam))   # the nearer one last
    assert frame.mask.all() and (frame.face_id >= 2).all()
    if d == 1.0:
        assert naive_z_ndc(1.0) == naive_z_ndc(1.001)
    if d == 1e3:
        assert naive_z_ndc(1e3) == naive_z_ndc(1.5e3)


@pytest.mark.parametrize("far", [1e2, 1e6, 1e9, 2e9])
@pytest.mark.parametrize("mode", ["flat", "phong", "wireframe"])
def test_an_orthographic_far_plane_far_away_costs_no_depth_resolution(far, mode):
    """Two squares 1e-4 apart at depths 5 and 5.0005, the nearer drawn first: with the key
    −z_ndc in float32 (within 2**-24 of −1 this near to the camera) far = 1e6 could not tell
    them apart and far = 1e9 put every face at one depth. The key −(z_ndc + 1) keeps float32's
    relative precision in d − near; the depth read back is d to 1e-6, plus the float64 rounding
    of the clip-space z the key is summed from, ~1.1e-16 of (far − near)."""
    rtol = 1e-6 + 2.2e-16 * far / 5.0
    cam = rk.OrthographicCamera(eye=(0, 0, 0), target=(0, 0, -1), width=16, height=16,
                                view_height=2.0, near=0.1, far=far)
    front = rk.SceneObject(square(-5.0, 2.0), shading=mode)
    behind = rk.SceneObject(square(-5.0005, 2.0), shading=mode)
    frame = rk.render(rk.Scene([front, behind], lights=LIGHTS, camera=cam))
    if mode == "wireframe":   # the lines of the square behind stay hidden by the nearer one
        assert frame.mask.any() and (frame.face_id[frame.mask] < 2).all()
        return
    assert frame.mask.all() and (frame.face_id < 2).all()
    np.testing.assert_allclose(frame.depth, 5.0, rtol=rtol)
    frame = rk.render(rk.Scene([behind, front], lights=LIGHTS, camera=cam))
    assert (frame.face_id >= 2).all()
    np.testing.assert_allclose(frame.depth, 5.0, rtol=rtol)


def test_an_orthographic_depth_range_beyond_float64s_reach_is_refused():
    """Beyond 1e9 view heights the float64 clip-space z the key is summed from resolves less
    than 1e-7 of the view (at far = 1e30 it held nothing: every face at one depth)."""
    rk.OrthographicCamera(view_height=2.0, near=0.1, far=2e9 + 0.1)
    with pytest.raises(ValueError, match="far - near may be at most 1e\\+09 x its view_height"):
        rk.OrthographicCamera(view_height=2.0, near=0.1, far=1e30)
    with pytest.raises(ValueError, match="view_height"):
        rk.OrthographicCamera(view_height=1e-3, near=0.1, far=1e7)

def ceiling_depth_error(segments):
    """A 2000 x 2000 ceiling 1 unit above a camera looking at its horizon, near = 1e-6: the
    largest relative depth error in bands of distance, against a float64 ray cast."""
    t = primitives.plane(size=2000.0, segments=segments)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    w, h = 64, 256
    cam = rk.Camera(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, -1000.0), fov_y=60, width=w, height=h,
                    near=NEAR, far=1e4)
    frame = rk.render(mesh, camera=cam, lights=LIGHTS, shading="flat", cull_backfaces=False)
    o, d = analytic.pixel_rays(cam.view_matrix, cam.projection_matrix(), w, h)
    tt = -o[:, 1] / d[:, 1]
    p = o + tt[:, None] * d
    depth = (-(p @ cam.view_matrix[2, :3] + cam.view_matrix[2, 3])).reshape(h, w)
    hit = ((tt > 0) & (tt < 1)).reshape(h, w) & (np.abs(p[:, 0]) < 1000).reshape(h, w) \
        & (np.abs(p[:, 2]) < 1000).reshape(h, w)
    both = frame.mask & hit
    assert both.sum() > 0.95 * hit.sum()
    rel = np.abs(frame.depth[both] - depth[both]) / depth[both]
    bands = {}
    for lo, hi in ((0.5, 2.0), (2.0, 10.0), (10.0, 100.0), (100.0, 1000.0)):
        sel = (depth[both] >= lo) & (depth[both] < hi)
        bands[lo] = float(rel[sel].max())
    return bands


def test_depth_precision_of_a_receding_surface():
    """A slanted triangle's key is a float32 plane evaluated from its top corner: the error is
    about 2**-24 of the largest key on the triangle, relative to the key at the pixel. With the
    near plane at 1e-6 the guard band, not the near plane, bounds the largest key. Measured, at
    0.5-2 / 2-10 / 10-100 / 100-1000 units: one quad 3.3e-6 / 1.6e-5 / 9.4e-5 / 4.1e-4 relative;
    256 x 256 quads 3.3e-6 / 1.1e-5 / 1.4e-7 / 1.6e-8."""
    one = ceiling_depth_error(1)
    assert one[0.5] < 1e-5 and one[2.0] < 5e-5 and one[10.0] < 3e-4 and one[100.0] < 1.5e-3
    fine = ceiling_depth_error(256)
    assert fine[0.5] < 1e-5 and fine[2.0] < 4e-5 and fine[10.0] < 1e-6 and fine[100.0] < 1e-6


# ---------------------------------------------------------------------------------- 9. inputs
_T = primitives.icosphere(1)
V, F, N = _T.vertices, _T.faces, _T.normals
CAM = rk.Camera(width=32, height=24)

BAD = [
    ("world coordinates via a transform",
     lambda: rk.render(rk.Scene([rk.SceneObject((V * 1e20, F), transform=rk.transform_matrix(scale=1e11))]),
                       camera=CAM), ["world coordinates reach", "float32"]),
    ("unreferenced vertex beyond float32", lambda: rk.render((np.vstack([V, [[1e31, 0, 0]]]), F), camera=CAM),
     ["mesh vertex", "±1e+30", "float32"]),
    ("near below 1e-30", lambda: rk.Camera(near=1e-31), ["near must be at least 1e-30"]),
    ("far above 1e30", lambda: rk.Camera(far=1e31), ["far must be at most 1e+30"]),
    ("eye beyond float32", lambda: rk.Camera(eye=(0, 0, 1e31)), ["camera eye", "±1e+30"]),
    ("intensity beyond float32", lambda: rk.DirectionalLight((0, 0, -1), 1e31), ["intensity", "1e+30"]),
    ("colour beyond float32", lambda: rk.Material(color=(1e31, 0, 0)), ["material color", "1e+30"]),
    ("ks beyond float32", lambda: rk.Material(ks=1e31), ["material ks", "1e+30"]),
    ("ka·Ia·C overflows", lambda: rk.render((V, F), camera=CAM, ambient=1e20, material=rk.Material(ka=1e20)),
     ["ka·Ia·C can reach 1e+40"]),
    ("reflected intensity overflows",
     lambda: rk.render((V, F), camera=CAM, material=rk.Material(kd=1e16, color=1e16),
                       lights=[rk.PointLight((1, 2, 3), 1e10)]), ["kd·C can reach 1e+32"]),
    ("Gouraud I/w overflows",      # a 1e-21 sphere 2e-21 from the eye, lit with 1e12
     lambda: rk.render((V * 1e-21, F), camera=rk.Camera(eye=(0, 0, 3e-21), near=1e-25, far=1e-19,
                                                         width=32, height=24),
                       material=rk.Material(kd=1.0), lights=[rk.PointLight((1, 2, 3), 1e12)],
                       shading="gouraud"), ["Gouraud intensities", "float32 range"]),
    ("Gouraud intensities near the float32 limit",   # (once accepted: holes at the silhouette)
     lambda: rk.render((V, F), camera=CAM, material=rk.Material(kd=1e28), shading="gouraud"),
     ["Gouraud intensities up to 1.1e+28", "at most 1e+24"]),
    ("auto's Gouraud intensities near the float32 limit",
     lambda: rk.render((V, F), camera=CAM, material=rk.Material(kd=1e28, ks=0.0), shading="auto"),
     ["Gouraud intensities up to 1.1e+28"]),
    ("near too small for an object crossing it",
     lambda: rk.render((V * 100, F), camera=rk.Camera(eye=(0, 0, 0), target=(0, 0, -1), near=1e-15,
                                                      far=1e3, width=32, height=24)),
     ["the bounding box of object 'object0' crosses the near plane", "near must be at least"]),
    ("renderer side beyond 32768", lambda: rk.Renderer(10**8, 1), ["too large", "32768 a side"]),
    ("zero by zero image", lambda: rk.Renderer(0, 0), ["width must be >= 1"]),
    ("eye == target", lambda: rk.Camera(eye=(1, 2, 3), target=(1, 2, 3)),
     ["eye (1.0, 2.0, 3.0) and target (1.0, 2.0, 3.0) are the same point"]),
    ("up zero", lambda: rk.Camera(up=(0, 0, 0)), ["up must not be the zero vector"]),
    ("up parallel to the view", lambda: rk.Camera(eye=(0, 5, 0), target=(0, 0, 0), up=(0, -2, 0)),
     ["parallel to the view direction (0.0, -1.0, 0.0)"]),
    ("inf near", lambda: rk.Camera(near=np.inf), ["near", "finite"]),
    ("nan fov", lambda: rk.Camera(fov_y=np.nan), ["fov_y", "finite"]),
    ("nan vertex", lambda: rk.Mesh(np.where(np.arange(V.size).reshape(V.shape) == 7, np.nan, V), F),
     ["vertex 2", "finite"]),
    ("face index out of range", lambda: rk.Mesh(V, np.vstack([F, [[0, 1, len(V)]]])), ["out of range"]),
    ("negative face index", lambda: rk.Mesh(V, np.vstack([F, [[0, -1, 2]]])), ["out of range", "-1"]),
    ("quads", lambda: rk.Mesh(V, np.zeros((2, 4), dtype=int)), ["triangulate"]),
    ("empty mesh", lambda: rk.Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int)), ["empty"]),
]


@pytest.mark.parametrize("label,call,needles", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_a_value_error_naming_the_problem(label, call, needles):
    with pytest.raises(ValueError) as info:
        call()
    for needle in needles:
        assert needle in str(info.value), f"{label}: {needle!r} not in {info.value}"


def test_gouraud_at_the_largest_intensities_accepted_leaves_no_hole():
    """Intensities just within the Gouraud limit: the silhouette's thin triangles, where the
    intensity falls to 0 across them, are all drawn (setup drops a triangle whose gradients
    leave the float32 range; at kd = 1e30 it did, at two silhouette pixels)."""
    mesh = primitives.icosphere(3)
    cam = rk.Camera(eye=(0, 0, 3), target=(0, 0, 0), width=80, height=60)
    lights = [rk.PointLight((2, 2, 3), 1.0)]
    material = rk.Material(kd=1.9e24, ka=0.0, ks=0.0)   # intensity/w up to 1e24 at w = 1.9
    gouraud = rk.render(mesh, cam, lights=lights, material=material, shading="gouraud")
    phong = rk.render(mesh, cam, lights=lights, material=material, shading="phong")
    np.testing.assert_array_equal(gouraud.mask, phong.mask)
    assert np.isfinite(gouraud.color).all()


def test_absurd_image_sizes_fail_before_allocating():
    tracemalloc.start()
    try:
        for w, h in ((16384, 16385), (10**8, 1), (1, 40000), (10**6, 10**6)):
            with pytest.raises(ValueError, match="too large"):
                rk.Renderer(w, h)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20


def test_unreferenced_vertices_are_ignored():
    extra = np.array([[50.0, -3.0, 7.0], [0.0, 0.0, 0.0], [-40.0, 20.0, -90.0]])
    nrm = np.vstack([N, [[0.0, 0.0, 0.0]] * 3])
    with_extra = rk.Mesh(np.vstack([V, extra]), F, normals=nrm)
    plain = rk.Mesh(V, F, normals=N)
    cam = rk.Camera(eye=(0.3, 0.4, 3.0), width=48, height=40)
    for mode in ("wireframe", "flat", "gouraud", "phong"):
        a = rk.render(with_extra, camera=cam, lights=LIGHTS, shading=mode)
        b = rk.render(plain, camera=cam, lights=LIGHTS, shading=mode)
        np.testing.assert_array_equal(a.color, b.color)
        np.testing.assert_array_equal(a.face_id, b.face_id)


def test_near_plane_too_close_for_float64_clipping():
    """What the near-plane check prevents: the cut of a 200-unit edge at the near plane is
    located to ~1e-14 absolute in float64; at near = 1e-15 that is larger than w itself, so the
    clipped corner's screen position x/w is noise (the floor below fills the whole screen or
    vanishes, depending on rounding)."""
    p = np.array([0.0, -0.5e-15, 100.0, 100.0])     # clip-space corners (x, y, z, w) of an edge
    q = np.array([0.0, -0.5e-15, -100.0 - 2e-15, -100.0 + 2e-15])
    dp, dq = p[2] + p[3], q[2] + q[3]
    t = dp / (dp - dq)
    cut = p + t * (q - p)
    exact_w = 1e-15 * (1.0 + 1e-15)          # where z + w = 0 on this edge (w ≈ near)
    assert abs(cut[3] - exact_w) > exact_w or cut[3] <= 0.0
    floor = primitives.plane(size=200.0)
    cam = rk.Camera(eye=(0.0, 0.9e-15, 0.0), target=(0.0, -5.0, -5.0), fov_y=100, width=32, height=24,
                    near=1e-15, far=1e3)
    with pytest.raises(ValueError, match="bounding box of object 'object0' crosses the near plane"):
        rk.render(rk.Mesh(floor.vertices, floor.faces, normals=floor.normals), camera=cam)
