"""Object transforms and trimesh scenes: a mirroring transform keeps front faces in front; a
trimesh.Scene renders with its own camera when it holds one, and with a framing camera (and is
left as it was) when it holds none."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import rasterkern as rk

from conftest import DEFAULT_MATERIAL, check_against_reference

CAM = rk.Camera(eye=(0.3, 0.2, 4.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=64, height=48,
                near=0.5, far=20.0)
LIGHTS = [rk.PointLight((2.0, 2.0, 3.0), 1.0), rk.DirectionalLight((0.3, -0.5, -1.0), 0.4)]
MIRRORS = [(-1.0, 1.0, 1.0), (1.0, -1.0, 1.0), -1.0, (-1.0, -1.0, 1.0)]


def _sphere():
    return trimesh.creation.icosphere(subdivisions=2)


@pytest.mark.parametrize("shading", ["flat", "gouraud", "phong"])
@pytest.mark.parametrize("scale", MIRRORS, ids=str)
def test_mirrored_object_renders_as_the_mirrored_mesh(scale, shading):
    """The object under a mirroring scale renders as trimesh's own mirrored copy of the mesh
    (apply_transform rewinds the faces when the determinant is negative): the near side seen,
    lit from outside; and a mirror of a mirror (an even number of negative scales) keeps the
    winding."""
    m = rk.transform_matrix(scale=scale)
    moved = _sphere().apply_transform(m)
    assert (np.linalg.det(m[:3, :3]) < 0) == (np.prod(np.broadcast_to(scale, 3)) < 0)
    kw = dict(camera=CAM, lights=LIGHTS, material=DEFAULT_MATERIAL, shading=shading)
    got = rk.render(rk.Scene(objects=[rk.SceneObject(_sphere(), DEFAULT_MATERIAL, shading, m)],
                             lights=LIGHTS, camera=CAM))
    want = rk.render(moved, **kw)
    assert np.array_equal(got.mask, want.mask) and got.mask.sum() > 500
    assert np.array_equal(got.face_id, want.face_id)
    np.testing.assert_allclose(got.depth[got.mask], want.depth[want.mask], rtol=1e-6)
    np.testing.assert_allclose(got.color, want.color, atol=1e-5)
    # the near side: the sphere (radius 1) seen from ~4.0 away along the view axis
    row, col = CAM.height // 2, CAM.width // 2
    assert abs(got.depth[row, col] - (np.linalg.norm(CAM.eye) - 1.0)) < 0.05


@pytest.mark.parametrize("scale", MIRRORS[:2], ids=str)
def test_mirrored_object_matches_the_reference(scale):
    """Against the independent numpy rasterizer, given the world-space mesh."""
    obj = rk.SceneObject(_sphere(), DEFAULT_MATERIAL, "phong",
                         rk.transform_matrix(translate=(0.1, 0.0, 0.0), scale=scale))
    check_against_reference([obj], CAM, LIGHTS, what=f"mirror {scale}")


def test_trimesh_scene_without_a_camera_is_framed_and_left_alone():
    tscene = trimesh.Scene([_sphere()])
    frame = rk.render(tscene, lights=LIGHTS)
    assert frame.color.shape == (480, 640, 3)
    assert frame.mask.sum() > 10000
    # trimesh makes up a camera when its ``camera`` is read: the scene must not have gained one
    assert not tscene.has_camera
    framed = rk.render(_sphere(), lights=LIGHTS)
    assert np.array_equal(frame.color, framed.color)


def test_trimesh_scene_camera_is_used():
    tscene = trimesh.Scene([_sphere()])
    tscene.set_camera(angles=(0.3, 0.5, 0.0), distance=5.0, fov=(50.0, 40.0),
                      resolution=(80, 60))
    pose = tscene.camera_transform
    eye = pose[:3, 3]
    cam = rk.Camera(eye=tuple(eye), target=tuple(eye - pose[:3, 2]), up=tuple(pose[:3, 1]),
                    fov_y=40.0, width=80, height=60, near=tscene.camera.z_near,
                    far=tscene.camera.z_far)
    frame = rk.render(tscene, lights=LIGHTS)
    assert frame.color.shape == (60, 80, 3) and frame.mask.sum() > 300
    want = rk.render(_sphere(), camera=cam, lights=LIGHTS)
    assert np.array_equal(frame.color, want.color)
    # a Renderer keeps its own size, with the scene camera's pose and field of view
    big = rk.Renderer(160, 120).render(tscene, lights=LIGHTS)
    assert big.color.shape == (120, 160, 3)
    want_big = rk.render(_sphere(), camera=rk.Camera(
        eye=cam.eye, target=cam.target, up=cam.up, fov_y=40.0, width=160, height=120,
        near=cam.near, far=cam.far), lights=LIGHTS)
    assert np.array_equal(big.color, want_big.color)
    # an explicit camera still overrides it
    assert rk.render(tscene, camera=CAM, lights=LIGHTS).color.shape == (48, 64, 3)


@pytest.mark.parametrize("scale", [1e-20, 1e-8, 1e-2, 1e6], ids=str)
def test_the_default_camera_frames_a_mesh_of_any_size(scale):
    """The framing camera fits the scene's bounding sphere however small it is (a floor on its
    radius once framed a mesh of 1e-8 as a speck): the same pixels at every scale."""
    v = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2]])
    want = rk.render((v, f), lights=LIGHTS)
    got = rk.render((v * scale, f), lights=LIGHTS)
    assert want.mask.sum() > 1000
    assert abs(int(got.mask.sum()) - int(want.mask.sum())) <= 0.01 * want.mask.sum()


def test_a_scene_too_small_to_frame_is_refused_naming_its_size():
    v = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]]) * 1e-30
    with pytest.raises(ValueError, match="too small to frame: its bounding sphere's radius is 7.07e-31"):
        rk.render((v, np.array([[0, 1, 2]])), lights=LIGHTS)


def test_a_transformed_object_is_framed_by_its_vertices_not_its_box():
    """The default camera and lights frame where the vertices are: a rotated object is framed
    as the same object rotated in its own coordinates (its box's corners, rotated, lie
    outside it, and framed it smaller)."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.apply_scale((2.0, 0.5, 0.3))
    transform = trimesh.transformations.euler_matrix(0.5, 0.8, 0.2)
    transform[:3, 3] = (1.0, -2.0, 0.5)
    baked = mesh.copy().apply_transform(transform)
    placed = rk.Scene([rk.SceneObject(mesh, transform=transform)])
    np.testing.assert_allclose(placed.bounds, baked.bounds, atol=1e-12)
    a = rk.render(placed, rk.camera_for(placed, 48, 48))
    b = rk.render(rk.Scene([rk.SceneObject(baked)]), rk.camera_for(baked, 48, 48))
    np.testing.assert_array_equal(a.mask, b.mask)
    unplaced = rk.Scene([rk.SceneObject(mesh)])
    np.testing.assert_allclose(unplaced.bounds, mesh.bounds, atol=0)


def _vertex_stage_by_hand(p, n, model, nmat, cmat, width, height, guard, origin):
    """The vertex stage's arithmetic written out in numpy, operation by operation in the
    kernel's order (so the same float64 roundings): world, clip, screen, codes, normals."""
    from rasterkern.clip import BOTTOM, FAR, GUARD, LEFT, NEAR, RIGHT, TOP

    def row(m, r, x, y, z):
        return m[r, 0] * x + m[r, 1] * y + m[r, 2] * z + m[r, 3]
    with np.errstate(all="ignore"):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        wx, wy, wz = row(model, 0, x, y, z), row(model, 1, x, y, z), row(model, 2, x, y, z)
        world = np.stack([wx - origin[0], wy - origin[1], wz - origin[2]], 1).astype(np.float32)
        cx, cy, cz, cw = (row(cmat, r, wx, wy, wz) for r in range(4))
        clip = np.stack([cx, cy, cz, cw], 1)
        inv = 1.0 / cw
        screen = np.stack([np.where(cw > 0.0, (cx * inv + 1.0) * 0.5 * width, 0.0),
                           np.where(cw > 0.0, (1.0 - cy * inv) * 0.5 * height, 0.0)], 1)
        gx, gy = guard[0] * cw, guard[1] * cw
        codes = (NEAR * (cz < -cw) | FAR * (cz > cw) | LEFT * (cx < -cw) | RIGHT * (cx > cw)
                 | BOTTOM * (cy < -cw) | TOP * (cy > cw)
                 | GUARD * ((cx < -gx) | (cx > gx) | (cy < -gy) | (cy > gy))).astype(np.int32)
        m = [nmat[r, 0] * n[:, 0] + nmat[r, 1] * n[:, 1] + nmat[r, 2] * n[:, 2] for r in range(3)]
        length = np.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
        normals = np.stack([np.where(length > 0.0, c / np.where(length > 0.0, length, 1.0), c)
                            for c in m], 1).astype(np.float32)
    return world, normals, clip, screen, codes


@pytest.mark.parametrize("threads", [1, 2])
def test_the_vertex_stage_computes_exactly_its_arithmetic(threads):
    """The vertex kernel (flat views, vectorised loops of selects) against its arithmetic
    written out in numpy, bit for bit: 5,000 vertices (blocks of 2,048 and a remainder), among
    them points at the eye's plane (w = 0) and behind it, beyond each clip plane, NaN and
    infinite ones, zero normals; the positions given as a non-contiguous view."""
    import numba
    from rasterkern import vertex
    rng = np.random.default_rng(11)
    nv = 5000
    p = rng.normal(size=(nv, 3)) * 3.0
    p[:, 2] = -np.abs(p[:, 2]) - 0.5                  # in front of the eye, most of them
    p[:40, 2] = 0.0                                   # at the eye's plane: w = 0 exactly
    p[40:80, 2] = 2.0                                 # behind it
    p[80] = np.nan
    p[81] = [np.inf, 0.0, -1.0]
    n = rng.normal(size=(nv, 3))
    n[:25] = 0.0
    n[25] = [np.nan, 0.0, 1.0]
    # (world z is the object's z, and w = -z, exactly: the points above keep their w)
    model = np.array([[0.9, -0.2, 0.1, 0.3], [0.25, 1.1, 0.0, -0.2], [0.0, 0.0, 1.0, 0.0],
                      [0.0, 0.0, 0.0, 1.0]])
    nmat = np.linalg.inv(model[:3, :3]).T.copy()
    cmat = np.array([[1.2, 0.0, 0.1, 0.0], [0.0, 1.6, -0.1, 0.0], [0.0, 0.0, -1.02, -0.2],
                     [0.0, 0.0, -1.0, 0.0]])
    guard = np.array([1.3, 1.5])
    origin = np.array([0.05, -0.1, 0.4])
    wide = np.zeros((nv, 6))
    wide[:, ::2] = p                                 # (a view with a stride of 16 bytes)
    out = (np.empty((nv, 3), np.float32), np.empty((nv, 3), np.float32), np.empty((nv, 4)),
           np.empty((nv, 2)), np.empty(nv, np.int32))
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        union = vertex.transform_vertices(wide[:, ::2], n, model, nmat, cmat, CAM.width,
                                          CAM.height, guard, *out, origin=origin)
    finally:
        numba.set_num_threads(previous)
    expected = _vertex_stage_by_hand(p, n, model, nmat, cmat, CAM.width, CAM.height, guard,
                                     origin)
    for name, got, want in zip(("world", "normals", "clip", "screen", "codes"), out, expected):
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert union == int(np.bitwise_or.reduce(expected[4]))
    assert (expected[2][:40, 3] == 0.0).all() and (expected[2][40:80, 3] < 0.0).all()
