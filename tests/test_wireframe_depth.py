"""Wireframe lines and the depth buffer: a line pixel writes its depth, so the frame's depth
there is the line's and objects drawn after a wireframe are hidden behind its lines as they are
behind a surface (the same pixels whichever object comes first); and a line is never nearer
than the nearest point of its triangle, which the plane of a triangle seen almost edge-on,
extrapolated to a pixel centre off it, would make it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import rasterkern as rk

from conftest import plane_depth_at

CAM = rk.Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=64, height=48,
                near=0.5, far=20.0)
LIGHTS = [rk.DirectionalLight((0.0, 0.0, -1.0), 0.5)]
QUAD_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def _quad(half, z, tilt=0.0):
    """A square of half-size ``half`` at depth plane z, its top edge tilted ``tilt`` towards
    the camera."""
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z + tilt],
                  [-half, half, z + tilt]], float)
    return v, QUAD_FACES


def _scene(objects, style, camera=CAM):
    return rk.render(rk.Scene(objects=objects, lights=LIGHTS, camera=camera), wireframe=style)


@pytest.mark.parametrize("style", ["all", "hidden"])
def test_line_pixels_hold_the_depth_of_their_face(style):
    v, f = _quad(1.2, 0.0, tilt=1.5)
    frame = rk.render((v, f), camera=CAM, lights=LIGHTS, shading="wireframe", wireframe=style)
    rows, cols = np.nonzero(frame.mask)
    assert len(rows) > 100
    assert np.all(frame.depth[frame.mask] < CAM.far), "a line pixel left at the far plane"
    want = plane_depth_at(CAM, v[f][frame.face_id[rows, cols]], rows, cols)
    # the plane at the pixel centre, but never nearer than the face's nearest corner (a
    # centre off the face, half a pixel beyond that corner at most)
    nearest = (CAM.eye[2] - v[f][:, :, 2].max(axis=1))[frame.face_id[rows, cols]]
    want = np.maximum(want, nearest)
    np.testing.assert_allclose(frame.depth[rows, cols], want, rtol=2e-5)


@pytest.mark.parametrize("style", ["all", "hidden"])
def test_a_surface_behind_a_wireframe_is_hidden_by_its_lines_in_either_order(style):
    wire = rk.SceneObject(_quad(1.0, 0.0), shading="wireframe")
    wall = rk.SceneObject(_quad(3.0, -2.0), shading="flat")
    alone = rk.render(_quad(1.0, 0.0), camera=CAM, lights=LIGHTS, shading="wireframe",
                      wireframe=style)
    first = _scene([wire, wall], style)
    second = _scene([wall, wire], style)
    lines = alone.mask
    assert lines.sum() > 100
    assert np.array_equal(np.isin(first.face_id, [0, 1]), lines)
    assert np.array_equal(np.isin(second.face_id, [2, 3]), lines)
    assert np.array_equal(first.depth, second.depth)


@pytest.mark.parametrize("style", ["all", "hidden"])
def test_edge_on_triangle_lines_stay_behind_a_nearer_surface(style):
    """A triangle seen almost edge-on, spanning depths 5..7, behind a wall at depth 3: none of
    its lines may show (its plane off the triangle put them in front of the wall); nor may a
    sphere's, whose silhouette faces are seen edge-on."""
    wall = rk.SceneObject(_quad(3.0, 2.0), shading="flat")
    edge_on = rk.SceneObject((np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.005, -2.0]]),
                              np.array([[0, 1, 2]])), shading="wireframe")
    frame = _scene([wall, edge_on], style)
    assert frame.mask.all() and not np.any(frame.face_id == 2)
    alone = _scene([edge_on], style)
    assert alone.mask.sum() > 10
    assert np.all((alone.depth[alone.mask] >= 5.0 - 1e-5) & (alone.depth[alone.mask] <= 7.0 + 1e-5))
    cam = rk.Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=96,
                    height=64, near=0.5, far=20.0)
    ball = rk.SceneObject(trimesh.creation.icosphere(subdivisions=3), shading="wireframe")
    frame = _scene([wall, ball], style, cam)
    assert frame.mask.all() and not np.any(frame.face_id >= 2)
