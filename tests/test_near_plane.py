"""The near plane: meshes crossing it are clipped, not wrapped around; meshes behind the eye (or
nearer than `near`, or beyond `far`) draw nothing; a camera inside a closed mesh sees its inside
with culling off and nothing with culling on."""

from __future__ import annotations

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import primitives

from conftest import (DEFAULT_AMBIENT, DEFAULT_MATERIAL, INTERPOLATIONS, MODES,
                      check_against_reference, icosphere_mesh, render_rk,
                      to_view)

NEAR_RTOL = 1e-5   # depth >= near * (1 - NEAR_RTOL): float32 1/w at the clipped edge
# Triangles that straddle the eye are clipped to polygons whose depth key 1/w runs from 1/near
# at the cut to nearly 1/far: a float32 plane (value at a corner + gradients) then carries an
# absolute error of a few ulps of 1/near, which is a larger *relative* error where 1/w is small.
# Measured over 40 random scenes like test_random_triangles_around_the_eye: depth 2.3e-5
# relative, Phong colour 6.7e-5; bounds with margin:
AROUND_EYE_DEPTH_RTOL = 6e-5
AROUND_EYE_COLOR_TOL = 2e-4


def floor_mesh(size=30.0, segments=6):
    pl = primitives.plane(size=size, segments=segments, center=(0.0, -1.0, 0.0))
    return rk.Mesh(pl.vertices, pl.faces, normals=pl.normals)


def low_camera(ortho=False, w=96, h=80):
    """A camera just above a large floor that extends far behind it: the floor's triangles
    cross the near plane, several have corners behind the eye (w < 0)."""
    common = dict(eye=(0.3, -0.6, 2.0), target=(0.0, -0.8, -3.0), up=(0.0, 1.0, 0.0), width=w,
                  height=h, near=0.25, far=40.0)
    if ortho:
        return rk.OrthographicCamera(view_height=3.0, **common)
    return rk.Camera(fov_y=70.0, **common)


def lights():
    return [rk.PointLight((1.0, 1.0, 0.0), (1.0, 0.9, 0.7)), rk.DirectionalLight((0.2, -1.0, -0.4), 0.3)]


def _assert_crosses_near(mesh, cam, transform=None):
    v = mesh.vertices if transform is None else mesh.vertices @ transform[:3, :3].T + transform[:3, 3]
    depth = -to_view(cam, v)[:, 2]
    tri_depth = depth[mesh.faces]
    crossing = (tri_depth.min(axis=1) < cam.near) & (tri_depth.max(axis=1) > cam.near)
    assert crossing.sum() >= 2, "scene does not exercise near clipping"
    return tri_depth


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
@pytest.mark.parametrize("mode", MODES)
def test_floor_crossing_near_plane_matches_reference(mode, interpolation, ortho):
    mesh = floor_mesh()
    cam = low_camera(ortho)
    tri_depth = _assert_crosses_near(mesh, cam)
    if not ortho:
        assert (tri_depth < 0.0).any(), "some corners should be behind the eye"
    obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)
    frame = render_rk([obj], cam, lights(), DEFAULT_AMBIENT, interpolation=interpolation)
    if not ortho:   # (parallel rays starting below the floor's level miss its front)
        assert frame.mask[-1].all(), "the floor should fill the bottom row"
    assert frame.depth[frame.mask].min() >= cam.near * (1.0 - NEAR_RTOL)
    assert np.isfinite(frame.color).all()
    check_against_reference([obj], cam, lights(), DEFAULT_AMBIENT, interpolation=interpolation,
                            min_pixels=1500, what="floor")


@pytest.mark.parametrize("mode", MODES)
def test_sphere_sliced_by_near_plane(mode):
    """The near plane cuts through a sphere: with culling off the inside shows through the cut,
    lit with flipped normals, as the reference draws it; depth never below near."""
    mesh = icosphere_mesh(3)
    # eye 1.6 from the centre: the front cap's view depth runs from 0.6 (middle) to about 0.7
    # (image corners), so near = 0.65 cuts a hole in it
    cam = rk.Camera(eye=(0.2, 0.1, 1.5873), target=(0.0, 0.0, 0.0), fov_y=60.0, width=80, height=64,
                    near=0.65, far=10.0)
    _assert_crosses_near(mesh, cam)
    obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)
    for cull in (True, False):
        frame = render_rk([obj], cam, lights(), DEFAULT_AMBIENT, cull_backfaces=cull)
        assert frame.depth[frame.mask].min() >= cam.near * (1.0 - NEAR_RTOL)
        check_against_reference([obj], cam, lights(), DEFAULT_AMBIENT, cull_backfaces=cull,
                                min_pixels=300, what=f"sliced sphere cull={cull}")
    # culling off shows back faces through the hole the near plane cuts
    on = render_rk([obj], cam, lights(), DEFAULT_AMBIENT)
    off = render_rk([obj], cam, lights(), DEFAULT_AMBIENT, cull_backfaces=False)
    assert off.mask.sum() > on.mask.sum() + 200


@pytest.mark.parametrize("interpolation", INTERPOLATIONS)
def test_random_triangles_around_the_eye(interpolation):
    """Triangles scattered all around the camera (in front, behind, straddling the eye plane):
    the reference clips them in clip space; rasterkern must agree pixel for pixel. Affine
    interpolation is screen-linear over the fan of each face cut by the near plane, whose
    guard-band cuts must not change it (they took clip-space weights: 1e-4..3e-3 off)."""
    rng = np.random.default_rng(21)
    cam = rk.Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y=75.0, width=80, height=64,
                    near=0.2, far=20.0)
    for k in range(6):
        n = 30
        centres = rng.uniform(-2.0, 2.0, (n, 1, 3))
        v = (centres + rng.normal(0.0, 1.2, (n, 3, 3))).reshape(-1, 3)
        nrm = rng.normal(size=v.shape)
        mesh = rk.Mesh(v, np.arange(3 * n).reshape(-1, 3), normals=nrm)
        for mode in MODES:
            obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)
            frame = render_rk([obj], cam, lights(), DEFAULT_AMBIENT, cull_backfaces=False,
                              interpolation=interpolation)
            assert frame.depth[frame.mask].min() >= cam.near * (1.0 - NEAR_RTOL)
            check_against_reference([obj], cam, lights(), DEFAULT_AMBIENT, cull_backfaces=False,
                                    interpolation=interpolation,
                                    min_pixels=100, what=f"around the eye {k}",
                                    depth_rtol=AROUND_EYE_DEPTH_RTOL, color_tol=AROUND_EYE_COLOR_TOL)



@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_affine_interpolation_of_a_floor_cut_by_the_near_plane_and_the_guard_band(mode):
    """One floor triangle 2000 wide under the camera, its far corner 1000 ahead, its near
    ones 1000 behind: cut by the near plane, then by the guard band 8192 px out. Affine
    interpolation over the near-cut polygon's fan, as the reference draws it; the guard-band
    corners took clip-space weights, off by up to 0.13 (Gouraud) and 0.34 (Phong)."""
    cam = rk.Camera(eye=(0, 0, 0), target=(0, -0.3, -1), up=(0, 1, 0), fov_y=60, width=32,
                    height=24, near=0.1, far=200)
    mesh = rk.Mesh([(-1000, -1, 1000), (1000, -1, 1000), (0, -1, -1000)], [(0, 1, 2)],
                   normals=[(1, 1, 0), (-1, 1, 0), (0, 1, 0)])
    light = [rk.PointLight((0.0, 0.0, 0.0), 1.0)]
    obj = rk.SceneObject(mesh, rk.Material(ka=0.1, kd=0.5, ks=0.4, shininess=4.0), mode)
    frame = render_rk([obj], cam, light, DEFAULT_AMBIENT, interpolation="affine")
    assert frame.mask.sum() > 400
    check_against_reference([obj], cam, light, DEFAULT_AMBIENT, interpolation="affine",
                            min_pixels=400, what="floor past the guard band")



@pytest.mark.parametrize("mode", MODES)
def test_a_sliver_the_near_plane_cuts_off_a_long_face_takes_the_face_s_planes(mode):
    """A face 1000 long and 0.23 px thick on screen, not a sliver itself (L²/2A ~ 7e4), cut by
    the near plane into a fan one of whose pieces is: set up along its longest edge only, it
    was 0.05 off in colour (Gouraud) and 9e-5 in depth (every mode). Each piece of a clipped
    face takes the planes of the face's widest piece."""
    cam = rk.OrthographicCamera(eye=(0.27325202042558927, 0.5465040408511785, 2.7325202042558927),
                                target=(0, 0, 0), up=(0, 1, 0), width=48, height=36, near=0.3,
                                far=5.8, view_height=2.3)
    mesh = rk.Mesh([(-500, 0, -1), (500, 0.01, -1), (0, 0.02, -1)], [(0, 1, 2)])
    _assert_crosses_near_once(mesh, cam)
    obj = rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)
    check_against_reference([obj], cam, lights(), DEFAULT_AMBIENT, min_pixels=8,
                            what="long face cut by the near plane")


def _assert_crosses_near_once(mesh, cam):
    depth = -to_view(cam, mesh.vertices)[:, 2]
    assert depth.min() < cam.near < depth.max(), "the face must cross the near plane"


def test_planes_of_a_triangle_cut_by_the_near_plane_start_inside_the_image():
    """A triangle with a corner behind the eye is cut at the near plane, where its depth key
    1/w is 1/near, and the cut's corner can project hundreds of pixels outside the image. A
    plane seeded there gave each pixel's key as the difference of terms that large: depth off
    by 5.6e-6 relative (found by test_hypothesis_small_meshes), where a triangle whose planes
    start inside the image keeps within the reference tolerance. 48 such triangles, every
    corner behind the eye in a different direction, in flat, Gouraud and Phong: all within
    DEPTH_RTOL of the reference (15 of them were not)."""
    checked = 0
    for eye_z in (0.3, 0.5, 0.7, 1.0):
        for behind in ((0.0, 1.0, 1.5), (0.5, -1.0, 1.2), (-1.0, 0.5, 1.4), (1.0, 1.0, 1.1)):
            v = np.array([(0.0, 0.0, 0.0), behind, (-1.0, 0.0, -1.0)])
            mesh = rk.Mesh(v, np.array([[0, 1, 2]]),
                           normals=np.array([(0.0, 0.0, 1.0), (0.3, 0.0, 1.0), (0.0, 0.4, 1.0)]))
            cam = rk.Camera(fov_y=60.0, eye=(0.2, 0.1, eye_z), target=(0.0, 0.0, -1.0),
                            up=(0.0, 1.0, 0.0), width=48, height=40, near=0.1, far=10.0)
            for mode in ("flat", "gouraud", "phong"):
                a = check_against_reference([rk.SceneObject(mesh, DEFAULT_MATERIAL, mode)], cam,
                                            lights(), DEFAULT_AMBIENT, cull_backfaces=False,
                                            min_pixels=0, what=f"cut {eye_z} {behind} {mode}")
                checked += a.compared
    assert checked > 5000


# ------------------------------------------------------------------------- nothing to draw
def _assert_empty(frame, what):
    assert not frame.mask.any(), f"{what}: {frame.mask.sum()} pixels drawn"
    assert (frame.face_id == -1).all()
    assert np.isinf(frame.depth).all()
    assert not frame.color.any(), f"{what}: colour written"


@pytest.mark.parametrize("mode", ["wireframe", "flat", "gouraud", "phong"])
@pytest.mark.parametrize("cull", [True, False])
def test_mesh_behind_the_camera_renders_nothing(mode, cull):
    """A sphere behind the eye — placed where a projection that ignored the sign of w would
    mirror it into the middle of the image — and a sphere beyond the far plane."""
    cam = rk.Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y=60.0, width=64, height=48,
                    near=0.1, far=8.0)
    behind = icosphere_mesh(2, radius=0.8, center=(0.0, 0.0, 3.0))
    beyond = icosphere_mesh(2, radius=0.8, center=(0.0, 0.0, -12.0))
    for mesh, what in ((behind, "behind"), (beyond, "beyond far")):
        frame = rk.render(mesh, camera=cam, lights=lights(), shading=mode, cull_backfaces=cull,
                          wireframe="all" if mode == "wireframe" and not cull else "hidden")
        _assert_empty(frame, what)
        assert frame.info["triangles"] == 0
    # the same sphere in front of the camera is drawn (the scene is not empty by accident)
    front = icosphere_mesh(2, radius=0.8, center=(0.0, 0.0, -3.0))
    assert rk.render(front, camera=cam, lights=lights(), shading=mode).mask.sum() > 200


def test_mesh_between_eye_and_near_plane_renders_nothing():
    cam = rk.Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y=60.0, width=64, height=48,
                    near=1.0, far=8.0)
    v = np.array([[-0.5, -0.5, -0.5], [0.5, -0.5, -0.5], [0.0, 0.5, -0.5]])     # at depth 0.5
    mesh = rk.Mesh(v, [[0, 1, 2]], normals=np.tile([0.0, 0.0, 1.0], (3, 1)))
    for mode in MODES:
        _assert_empty(rk.render(mesh, camera=cam, lights=lights(), shading=mode,
                                cull_backfaces=False), "nearer than near")


def test_orthographic_mesh_behind_the_eye_renders_nothing():
    cam = rk.OrthographicCamera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), view_height=3.0,
                                width=64, height=48, near=0.1, far=8.0)
    behind = icosphere_mesh(2, radius=0.8, center=(0.0, 0.0, 2.0))
    _assert_empty(rk.render(behind, camera=cam, cull_backfaces=False), "ortho behind")


# -------------------------------------------------------------------------- inside a sphere
@pytest.mark.parametrize("mode", MODES)
def test_camera_inside_a_sphere(mode):
    """From inside, every face is a back face: culling on shows nothing; culling off fills the
    whole image with the inside, lit with flipped normals (a light at the eye lights it)."""
    mesh = icosphere_mesh(3, radius=4.0)
    cam = rk.Camera(eye=(0.3, -0.2, 0.5), target=(1.0, 0.4, -2.0), fov_y=70.0, width=80, height=64,
                    near=0.1, far=20.0)
    light = [rk.PointLight(cam.eye, (1.0, 0.9, 0.8))]
    mat = rk.Material(ka=0.1, kd=0.7, ks=0.2, shininess=10.0)
    _assert_empty(rk.render(mesh, camera=cam, lights=light, material=mat, shading=mode),
                  "inside, culling on")
    frame = rk.render(mesh, camera=cam, lights=light, material=mat, shading=mode,
                      cull_backfaces=False, ambient=0.2)
    assert frame.mask.all()
    ambient_only = 0.1 * 0.2
    assert (frame.color > ambient_only + 0.1).all(), "inside faces must be lit through flipped normals"
    # distance to the sphere is between 4 - |eye| and 4 + |eye| (view depth <= distance)
    assert frame.depth.max() <= 4.0 + np.linalg.norm(cam.eye)
    obj = rk.SceneObject(mesh, mat, mode)
    check_against_reference([obj], cam, light, 0.2, cull_backfaces=False, min_pixels=4000,
                            what="inside")


def test_orthographic_camera_inside_a_sphere():
    mesh = icosphere_mesh(3, radius=4.0)
    cam = rk.OrthographicCamera(eye=(0.0, 0.0, 0.0), target=(0.3, 0.2, -1.0), view_height=2.0,
                                width=64, height=48, near=0.1, far=20.0)
    frame = rk.render(mesh, camera=cam, cull_backfaces=False, shading="gouraud")
    assert frame.mask.all()
    check_against_reference([rk.SceneObject(mesh, rk.Material(), "gouraud")], cam, lights(), 0.2,
                            cull_backfaces=False, min_pixels=3000, what="ortho inside")


def _transformed(mesh, cam):
    """The vertex stage's outputs for ``mesh`` seen by ``cam`` (identity model), and the union
    of the codes that transform_vertices returns."""
    from rasterkern import vertex
    from rasterkern.render import GUARD_MARGIN
    nv = len(mesh.vertices)
    guard = np.array([1.0 + 2.0 * GUARD_MARGIN / cam.width, 1.0 + 2.0 * GUARD_MARGIN / cam.height])
    out = (np.empty((nv, 3), np.float32), np.empty((nv, 3), np.float32), np.empty((nv, 4)),
           np.empty((nv, 2)), np.empty(nv, np.int32))
    union = vertex.transform_vertices(mesh.vertices, mesh.normals, np.eye(4), np.eye(3),
                                      cam.clip_matrix(), cam.width, cam.height, guard, *out)
    return out, guard, union


@pytest.mark.parametrize("threads", [1, 2])
def test_code_union_says_whether_any_vertex_lies_outside(threads):
    """transform_vertices returns the union of the vertices' codes (the renderer then skips
    the codes in pass 1 and setup when it is 0): 0 for a mesh wholly in view, NEAR for the floor
    that crosses the near plane, and whatever thread computed which block."""
    import numba
    from rasterkern import clip, triangle_setup as ts
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        sphere = icosphere_mesh(4)
        cam = rk.Camera(eye=(0.0, 0.0, 4.0), width=64, height=48)
        (world, normals, clip_xyzw, screen, codes), guard, union = _transformed(sphere, cam)
        assert union == 0 and not codes.any()
        # pass 1 told the mesh is inside counts what it counts reading the codes
        counts = [np.zeros(len(sphere.faces), np.int32) for _ in range(2)]
        for inside, out in zip((False, True), counts):
            ts.count_triangles(sphere.faces, clip_xyzw, screen, codes, cam.width, cam.height,
                               guard, True, True, out, inside)
        np.testing.assert_array_equal(counts[0], counts[1])
        assert counts[0].sum() > 0
        floor = floor_mesh()
        (_, _, _, _, codes), _, union = _transformed(floor, low_camera())
        assert union == np.bitwise_or.reduce(codes) and union & clip.NEAR
    finally:
        numba.set_num_threads(previous)


@pytest.mark.parametrize("threads", [1, 2])
def test_pass_1_without_clipping_counts_the_faces_that_need_none_alike_and_drops_the_rest(threads):
    """The kernels without clipping (which the renderer runs when no vertex code asks for it)
    count every face that needs no clipping as the clipping ones do, and a face that would
    need it as 0: told wrongly, they drop it rather than draw it unclipped."""
    import numba
    from rasterkern import triangle_setup as ts
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        cam = low_camera()
        floor = floor_mesh()
        (world, normals, clip_xyzw, screen, codes), guard, union = _transformed(floor, cam)
        assert union & ts.NEEDS_CLIPPING
        counts = {}
        for clipping in (True, False):
            counts[clipping] = np.zeros(len(floor.faces), np.int32)
            ts.count_triangles(floor.faces, clip_xyzw, screen, codes, cam.width, cam.height,
                               guard, False, True, counts[clipping], False, False, clipping)
        needs = (np.bitwise_or.reduce(codes[floor.faces], axis=1) & ts.NEEDS_CLIPPING) != 0
        assert needs.any() and (~needs).any() and counts[True][needs].sum() > 0
        np.testing.assert_array_equal(counts[False][~needs], counts[True][~needs])
        assert not counts[False][needs].any()
    finally:
        numba.set_num_threads(previous)


@pytest.mark.parametrize("mode", ("wireframe",) + MODES + ("auto",))
def test_a_mesh_past_the_image_sides_draws_the_same_with_the_kernels_that_clip(mode, monkeypatch):
    """A mesh that reaches past the image's sides but not the guard band needs no clipping:
    pass 1 and setup then run their kernels without clipping, which draw what the kernels that
    clip draw, bit for bit. (The kernels are swapped, not the constant they test: a constant
    is compiled into a kernel, which Numba's cache would then keep for later processes.)"""
    from rasterkern import triangle_setup as ts
    sphere = icosphere_mesh(3)
    cam = rk.Camera(eye=(0.0, 0.3, 1.7), width=64, height=48)
    _, _, union = _transformed(sphere, cam)
    assert union != 0 and not union & ts.NEEDS_CLIPPING  # (the codes are read: some are set)
    used = []
    run_claiming = ts.run_claiming

    def spy(kernel, *args):
        used.append(kernel.py_func.__name__)
        return run_claiming(kernel, *args)

    monkeypatch.setattr(ts, "run_claiming", spy)
    plain = rk.render(sphere, cam, shading=mode)
    monkeypatch.setattr(ts, "_count_part_unclipped", ts._count_part)
    monkeypatch.setattr(ts, "_setup_part_unclipped", ts._setup_part)
    clipped = rk.render(sphere, cam, shading=mode)
    passes = [name for name in used if name.startswith(("_count_part", "_setup_part"))]
    assert passes == ["_count_part_unclipped", "_setup_part_unclipped", "_count_part",
                      "_setup_part"]
    assert plain.mask.any()
    np.testing.assert_array_equal(plain.color, clipped.color)
    np.testing.assert_array_equal(plain.face_id, clipped.face_id)
    np.testing.assert_array_equal(plain.depth, clipped.depth)
