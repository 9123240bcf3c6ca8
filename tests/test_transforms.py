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
