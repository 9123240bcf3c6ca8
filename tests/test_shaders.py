"""Programmable shading: shading functions compiled into the raster and vertex kernels.

* The reflection model written out through the shader interface (a user's copy, here) and the
  built-in "phong" shader give the built-in Phong and Gouraud modes bit for bit where the
  object's shading origin is the world origin (the built-in kernels shade relative to it, a
  shader is given world space: there the two are one frame), and within float32 rounding of
  them elsewhere.
* Toon on a sphere shows exactly k diffuse levels, one highlight colour and the black outline.
* With Gouraud a shader runs per vertex and its output is interpolated; with Phong it runs per
  pixel on the interpolated normal — both checked against the numpy reference rasterizer with the
  shader written in numpy in place of its reflection model.
* Bad shaders (not nopython-compilable, wrong signature, wrong return shape, raising) give a
  ShaderError naming the shader, in process and through the CLI (one line, exit status 2).
* A shader defined inside a function works; closures with different values get their own kernels.
* A second process loads the compiled kernels from disk instead of compiling them.
* Scene files may name built-in shaders only.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest

import rasterkern as rk
from rasterkern import primitives
from rasterkern.peers import numpy_raster
from rasterkern.scenefile import SceneError, scene_from_dict
from rasterkern.shader_kernels import kernels_for

from conftest import compare_frames, render_references

SPOT = Path(rk.__file__).resolve().parent / "data" / "spot.obj"

_Z = np.float32(0.0)
_1 = np.float32(1.0)
_2 = np.float32(2.0)


# ------------------------------------------------------------------ the model, as a user writes it
@numba.njit(cache=True, error_model="numpy")
def _power(x, n, whole):
    """x**n: by repeated squaring when n is a whole number (material slot 13 holds it, else -1),
    else powf — the way the reflection model evaluates (R.V)^n."""
    if whole < _Z:
        return math.pow(x, n)
    k = np.int64(whole)
    result = _1
    base = x
    while k > 0:
        if k & 1:
            result *= base
        base *= base
        k >>= 1
    return result


@rk.shader
def user_phong(n, p, v, lights, material, camera):
    """I = ka·Ia·C + Σ Ii·(kd·C·max(N·L, 0) + ks·S·max(R·V, 0)^n), R = 2(N·L)N − L; the specular
    term is 0 where N·L <= 0, R·V is clamped to 1, and n = 0 gives (R·V)^0 = 1."""
    nx, ny, nz = n
    px, py, pz = p
    vx, vy, vz = v
    kd = material[1]
    ks = material[2]
    shininess = material[3]
    dr = dg = db = sr = sg = sb = _Z
    nv = nx * vx + ny * vy + nz * vz
    for i in range(lights.shape[0]):
        if lights[i, 0] == _Z:            # point light at (x, y, z): L = normalize(pos - P)
            dx = lights[i, 1] - px
            dy = lights[i, 2] - py
            dz = lights[i, 3] - pz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 == _Z:
                continue
            inv = _1 / math.sqrt(d2)
            lx = dx * inv
            ly = dy * inv
            lz = dz * inv
        else:                             # directional: (x, y, z) is the unit L already
            lx = lights[i, 1]
            ly = lights[i, 2]
            lz = lights[i, 3]
        nl = nx * lx + ny * ly + nz * lz
        if nl <= _Z:
            continue
        dr += lights[i, 4] * nl
        dg += lights[i, 5] * nl
        db += lights[i, 6] * nl
        rv = _2 * nl * nv - (lx * vx + ly * vy + lz * vz)     # R·V without forming R
        if rv > _Z:
            spec = _power(min(rv, _1), shininess, material[13])
            sr += lights[i, 4] * spec
            sg += lights[i, 5] * spec
            sb += lights[i, 6] * spec
        elif shininess == _Z:
            sr += lights[i, 4]
            sg += lights[i, 5]
            sb += lights[i, 6]
    return (material[10] + (kd * material[4] * dr + ks * material[7] * sr),
            material[11] + (kd * material[5] * dg + ks * material[8] * sg),
            material[12] + (kd * material[6] * db + ks * material[9] * sb))


def _mesh(tess) -> rk.Mesh:
    return rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)


def _spot() -> rk.Mesh:
    import trimesh
    return rk.as_mesh(trimesh.load(str(SPOT), process=False))


def _hemisphere() -> rk.Mesh:
    """The z >= 0 half of an icosphere: open, so its inside (back faces) can be seen."""
    t = primitives.icosphere(subdivisions=3)
    keep = t.vertices[t.faces].mean(axis=1)[:, 2] > 0.0
    return rk.Mesh(t.vertices, t.faces[keep], normals=t.normals)


def _bitwise_scenes():
    lights_mixed = [rk.PointLight((2.0, 3.0, 2.5), (1.0, 0.8, 0.6)),
                    rk.DirectionalLight((-1.0, -0.5, -0.2), (0.3, 0.4, 0.5)),
                    rk.PointLight((-3.0, 0.5, 1.5), 0.5)]
    glossy = rk.Material(ka=0.2, kd=0.5, ks=0.4, shininess=48.0, color=(0.9, 0.6, 0.3),
                         specular_color=(0.8, 0.9, 1.0))
    persp = rk.Camera(eye=(0.8, 0.6, 2.6), target=(0.0, 0.0, 0.0), fov_y=40.0, width=96, height=80,
                      near=0.5, far=10.0)
    sphere = _mesh(primitives.icosphere(subdivisions=3))
    return {
        "spot-point+directional": dict(scene=_spot(), camera=persp, lights=lights_mixed,
                                       material=glossy, ambient=(0.3, 0.2, 0.25)),
        "sphere-rgb-shininess20.5": dict(
            scene=sphere, camera=persp, lights=[rk.DirectionalLight((0.3, -1.0, -0.6), (0.9, 0.5, 0.2)),
                                                rk.PointLight((0.0, 0.0, 2.0), (0.1, 0.6, 1.0))],
            material=rk.Material(ka=0.1, kd=0.6, ks=0.5, shininess=20.5, color=(0.2, 0.7, 0.9),
                                 specular_color=(1.0, 0.5, 0.25)), ambient=(0.1, 0.2, 0.3)),
        "hemisphere-inside-no-cull": dict(
            scene=_hemisphere(), camera=rk.Camera(eye=(0.3, 0.4, -2.2), target=(0.0, 0.0, 0.0),
                                                  width=96, height=80, near=0.3, far=10.0),
            lights=lights_mixed, material=glossy, ambient=0.3, cull_backfaces=False),
        "spot-orthographic-shininess0": dict(
            scene=_spot(), camera=rk.OrthographicCamera(eye=(1.5, 1.0, 2.0), target=(0.0, 0.0, 0.0),
                                                        view_height=1.6, width=96, height=80,
                                                        near=0.1, far=10.0),
            lights=lights_mixed, material=rk.Material(ka=0.1, kd=0.5, ks=0.2, shininess=0.0),
            ambient=0.5),
    }


def _at_shading_origin(kw):
    """The scene of ``kw`` moved so that its object's shading origin (the point of its bounds
    nearest the eye, rasterkern.reflection.shading_origin) is the world origin: mesh, camera
    and point lights translated by −origin, in float64 (the moved origin is 0 exactly: each of
    its coordinates is the eye's or a vertex's, less itself)."""
    from dataclasses import replace

    from rasterkern.reflection import shading_origin
    mesh, cam = kw["scene"], kw["camera"]
    origin = shading_origin(cam.eye, mesh.bounds)
    lights = [rk.PointLight(tuple(np.asarray(light.position) - origin), light.intensity)
              if isinstance(light, rk.PointLight) else light for light in kw["lights"]]
    moved = {**kw, "scene": rk.Mesh(mesh.vertices - origin, mesh.faces, normals=mesh.normals),
             "camera": replace(cam, eye=tuple(np.asarray(cam.eye) - origin),
                               target=tuple(np.asarray(cam.target) - origin)),
             "lights": lights}
    assert not shading_origin(moved["camera"].eye, moved["scene"].bounds).any()
    return moved


@pytest.fixture(scope="module")
def bitwise_scenes():
    return _bitwise_scenes()


@pytest.mark.parametrize("mode", ["phong", "gouraud"])
@pytest.mark.parametrize("name", list(_bitwise_scenes()))
def test_phong_through_the_interface_equals_the_builtin_mode_bit_for_bit(bitwise_scenes, name, mode):
    """Bit for bit with the object's shading origin at the world origin, where the world
    space a shader is given is the frame the built-in kernels shade in; as placed, within the
    float32 rounding of either frame (COLOR_TOL, what each keeps to the float64 reference)."""
    from conftest import COLOR_TOL
    for placed, kw in (("shading origin at the origin", _at_shading_origin(bitwise_scenes[name])),
                       ("as given", bitwise_scenes[name])):
        builtin = rk.render(**kw, shading=mode)
        assert builtin.mask.sum() > 500, "the scene must cover a fair part of the image"
        assert len(np.unique(builtin.color[builtin.mask], axis=0)) > 100, "and be shaded, not flat"
        for shader in (user_phong, "phong"):
            other = rk.render(**kw, shading=mode, shader=shader)
            what = f"{name}/{mode}/{shader}/{placed}"
            if placed == "shading origin at the origin":
                assert other.color.tobytes() == builtin.color.tobytes(), what
            else:
                assert np.abs(other.color - builtin.color).max() <= COLOR_TOL, what
            assert np.array_equal(other.face_id, builtin.face_id)
        if kw.get("cull_backfaces") is False:   # the inside (back faces) is what is seen
            culled = rk.render(**{**kw, "cull_backfaces": True}, shading=mode)
            assert builtin.mask.sum() > 2 * culled.mask.sum()


def test_material_shader_equals_render_shader_and_renderer():
    kw = _bitwise_scenes()["sphere-rgb-shininess20.5"]
    mat = kw["material"]
    by_render = rk.render(**kw, shading="phong", shader="toon")
    from dataclasses import replace
    by_material = rk.render(**{**kw, "material": replace(mat, shader="toon")}, shading="phong")
    renderer = rk.Renderer(96, 80)
    by_renderer = renderer.render(kw["scene"], kw["camera"], lights=kw["lights"], material=mat,
                                  ambient=kw["ambient"], shading="phong", shader="toon")
    builtin = rk.render(**kw, shading="phong")
    assert by_material.color.tobytes() == by_render.color.tobytes() == by_renderer.color.tobytes()
    assert by_render.color.tobytes() != builtin.color.tobytes()


# --------------------------------------------------------------------------------------- toon
def _ray_sphere_normals_dot_view(camera, radius=1.0):
    """Analytic N·V for the unit sphere at the origin, per pixel, for a camera on the +Z axis
    looking at the origin with up +Y (view rotation = identity); nan off the sphere."""
    from conftest import pixel_rays_view
    rows, cols = np.mgrid[0:camera.height, 0:camera.width]
    o, d = pixel_rays_view(camera, rows.ravel(), cols.ravel())
    eye = np.asarray(camera.eye, float)
    o = o + eye
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    b = np.sum(o * d, axis=1)
    c = np.sum(o * o, axis=1) - radius * radius
    disc = b * b - c
    t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
    p = o + t[:, None] * d
    n = p / radius
    v = eye - p
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return np.sum(n * v, axis=1).reshape(camera.height, camera.width)


@pytest.mark.parametrize("k", [2, 3, 5])
def test_toon_has_k_diffuse_levels_a_highlight_and_an_outline(k):
    cam = rk.Camera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=35.0, width=128,
                    height=128, near=1.0, far=10.0)
    to_light = np.array([0.5, 0.5, math.sqrt(0.5)])     # 45 degrees off the view axis
    light = rk.DirectionalLight(tuple(-to_light), 1.0)  # white
    ka, kd, ks = 0.1, 0.7, 0.4
    mat = rk.Material(ka=ka, kd=kd, ks=ks, shininess=64.0, color=(1.0, 1.0, 1.0), shader="toon",
                      shader_params=(k, 0.3, 0.5))
    frame = rk.render(_mesh(primitives.icosphere(subdivisions=4)), cam, lights=[light],
                      material=mat, ambient=1.0, shading="phong")
    covered = frame.color[frame.mask]
    assert np.all(covered[:, 0] == covered[:, 1]) and np.all(covered[:, 1] == covered[:, 2])
    levels, counts = np.unique(covered[:, 0], return_counts=True)
    bands = [ka + kd * j / (k - 1) for j in range(k)]
    highlight = ka + kd + ks
    expected = sorted([0.0, *bands, highlight])          # outline, k bands, highlight
    assert len(levels) == k + 2, f"k={k}: levels {levels.tolist()}"
    np.testing.assert_allclose(levels, expected, rtol=0, atol=1e-6)
    assert counts.min() >= 10, f"every level must cover some pixels: {dict(zip(levels, counts))}"
    # the outline is where the surface turns away from the eye (N·V < 0.3), compared with the
    # exact sphere (the mesh's interpolated normals differ slightly near the threshold)
    nv = _ray_sphere_normals_dot_view(cam)
    outline = frame.mask & (frame.color[..., 0] == 0.0)
    inside = frame.mask & np.isfinite(nv)
    assert np.all(nv[outline & inside] < 0.33)
    assert np.all(outline[inside & (nv < 0.27)])


def test_toon_outline_and_highlight_can_be_turned_off():
    cam = rk.Camera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=35.0, width=96, height=96,
                    near=1.0, far=10.0)
    light = rk.DirectionalLight((-0.5, -0.5, -math.sqrt(0.5)), 1.0)
    mat = rk.Material(ka=0.1, kd=0.7, ks=0.4, shininess=64.0, shader="toon",
                      shader_params=(3, -1.0, -1.0))
    frame = rk.render(_mesh(primitives.icosphere(subdivisions=4)), cam, lights=[light],
                      material=mat, ambient=1.0, shading="phong")
    levels = np.unique(frame.color[frame.mask][:, 0])
    np.testing.assert_allclose(levels, [0.1, 0.1 + 0.35, 0.1 + 0.7], rtol=0, atol=1e-6)


def test_builtin_shaders_compute_in_float32():
    from numba import typeof, types
    from rasterkern.shader_kernels import _interface_args
    argtypes = tuple(typeof(a) for a in _interface_args())
    for name, fn in rk.shaders.BUILTIN.items():
        fn.compile(argtypes)
        assert fn.overloads[argtypes].signature.return_type == types.UniTuple(types.float32, 3), name


def _to_lights(lights, P):
    """(unit L towards each light, intensity) per light, float64, as the conventions define L."""
    out = []
    for kind, vec, rgb in lights:
        if kind == "point":
            L = vec - P
            L = L / np.linalg.norm(L, axis=-1, keepdims=True)
        else:
            L = np.broadcast_to(-vec / np.linalg.norm(vec), P.shape)
        out.append((L, rgb))
    return out


def _blinn_phong_numpy(N, P, eye, view_dir, lights, ambient, material):
    N = np.asarray(N, float)
    P = np.asarray(P, float)
    V = view_dir if eye is None else eye - P
    V = V / np.linalg.norm(V, axis=-1, keepdims=True)
    C = material["color"]
    S = material["specular_color"]
    out = np.broadcast_to(material["ka"] * ambient * C, N.shape).copy()
    for L, rgb in _to_lights(lights, P):
        nl = np.sum(N * L, axis=-1)
        H = L + V
        H = H / np.linalg.norm(H, axis=-1, keepdims=True)
        nh = np.clip(np.sum(N * H, axis=-1), 0.0, 1.0)
        lit = nl > 1e-5            # MIN_NL: rounding noise at the terminator counts as unlit
        spec = np.where(lit, nh ** material["shininess"], 0.0)
        out += rgb * (material["kd"] * C * np.where(lit, nl, 0.0)[..., None]
                      + material["ks"] * S * spec[..., None])
    return out


def _normals_numpy(N, P, eye, view_dir, lights, ambient, material):
    return (np.asarray(N, float) + 1.0) / 2.0


@pytest.mark.parametrize("name", ["blinn_phong", "normals", "depth"])
def test_builtin_shaders_against_numpy(monkeypatch, name):
    mesh = _mesh(primitives.icosphere(subdivisions=3))
    cam = rk.Camera(eye=(1.0, 0.8, 2.4), target=(0.0, 0.0, 0.0), fov_y=40.0, width=80, height=72,
                    near=1.5, far=4.5)
    lights = [rk.PointLight((2.0, 3.0, 2.5), (1.0, 0.8, 0.6)),
              rk.DirectionalLight((-1.0, -0.5, -0.2), (0.3, 0.4, 0.5))]
    mat = rk.Material(ka=0.2, kd=0.5, ks=0.4, shininess=24.0, color=(0.9, 0.6, 0.3),
                      specular_color=(0.8, 0.9, 1.0), shader=name)
    obj = rk.SceneObject(mesh, mat, "phong")
    frame = rk.render(rk.Scene(objects=[obj], lights=lights, ambient=(0.3, 0.2, 0.25), camera=cam))
    eye = np.asarray(cam.eye, float)
    forward = (np.asarray(cam.target, float) - eye) / np.linalg.norm(np.subtract(cam.target, eye))

    def depth_numpy(N, P, e, view_dir, lights_, ambient, material):
        d = np.sum((np.asarray(P, float) - eye) * forward, axis=-1)
        g = (cam.far - d) / (cam.far - cam.near)
        return np.stack([g, g, g], axis=-1)

    numpy_shader = {"blinn_phong": _blinn_phong_numpy, "normals": _normals_numpy,
                    "depth": depth_numpy}[name]
    monkeypatch.setattr(numpy_raster, "shade", numpy_shader)
    ref = render_references([obj], cam, lights, (0.3, 0.2, 0.25))
    assert compare_frames(frame, ref, cam, color_tol=1e-4).compared > 2000
    spread = np.ptp(ref.color[ref.mask & ~ref.edge_tie], axis=0).max()
    assert spread > 0.15, "the shader's output must vary over the image"


# ---------------------------------------------------- where a shader runs: per vertex / per pixel
@rk.shader
def curvy(n, p, v, lights, material, camera):
    """Non-linear in N, V and P, so per-vertex-then-interpolated differs from per-pixel."""
    nz2 = n[2] * n[2]
    nv = max(n[0] * v[0] + n[1] * v[1] + n[2] * v[2], _Z)
    return (nz2 * nz2 * nz2, nv * nv * nv,
            np.float32(0.5) + np.float32(0.5) * math.sin(np.float32(5.0) * p[0]))


def curvy_numpy(N, P, eye, view_dir, lights, ambient, material):
    """``curvy`` in float64 numpy, with the numpy reference's shading-function arguments."""
    N = np.asarray(N, float)
    P = np.asarray(P, float)
    V = view_dir if eye is None else eye - P
    V = V / np.linalg.norm(V, axis=-1, keepdims=True)
    nv = np.maximum(np.sum(N * V, axis=-1), 0.0)
    return np.stack([N[..., 2] ** 6, nv ** 3, 0.5 + 0.5 * np.sin(5.0 * P[..., 0])], axis=-1)


def _coarse_scene():
    mesh = _mesh(primitives.icosphere(subdivisions=1))   # 80 faces: interpolation shows
    cam = rk.Camera(eye=(0.6, 0.5, 2.8), target=(0.0, 0.0, 0.0), fov_y=40.0, width=96, height=80,
                    near=0.5, far=10.0)
    obj = rk.SceneObject(mesh, rk.Material(shader=curvy), "phong")
    return obj, cam


@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_gouraud_runs_the_shader_per_vertex_and_phong_per_pixel(monkeypatch, mode):
    obj, cam = _coarse_scene()
    lights = [rk.DirectionalLight((0.0, 0.0, -1.0), 1.0)]
    scene_obj = rk.SceneObject(obj.mesh, obj.material, mode)
    frame = rk.render(rk.Scene(objects=[scene_obj], lights=lights, ambient=1.0, camera=cam))
    # the numpy reference rasterizer with the shader in place of its reflection model: for
    # "gouraud" it evaluates at the three vertices and interpolates, for "phong" it evaluates
    # at every pixel with the interpolated, renormalised normal
    monkeypatch.setattr(numpy_raster, "shade", curvy_numpy)
    own = render_references([scene_obj], cam, lights, 1.0)
    other_mode = "phong" if mode == "gouraud" else "gouraud"
    other = render_references([rk.SceneObject(obj.mesh, obj.material, other_mode)], cam, lights, 1.0)
    agreement = compare_frames(frame, own, cam, color_tol=1e-4, what=f"{mode} vs reference")
    assert agreement.compared > 2000
    same = frame.mask & own.mask & ~own.edge_tie
    diff = np.abs(frame.color[same] - other.color[same]).max()
    assert diff > 0.05, f"{mode} must differ from {other_mode} on a coarse mesh (max diff {diff})"


# --------------------------------------------------- the position a Phong pixel is shaded at
@rk.shader
def show_position(n, p, v, lights, material, camera):
    """The world position the model is evaluated at, as the colour."""
    return p[0], p[1], p[2]


def _tilted_quad():
    """Two triangles of the plane z = 0.6 x − 0.3 y − 1, receding steeply from the camera."""
    xy = np.array([[-2.0, -1.5], [2.0, -1.5], [2.0, 1.5], [-2.0, 1.5]])
    vertices = np.column_stack([xy, 0.6 * xy[:, 0] - 0.3 * xy[:, 1] - 1.0])
    normal = np.array([-0.6, 0.3, 1.0]) / np.linalg.norm([-0.6, 0.3, 1.0])
    return rk.Mesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]), np.tile(normal, (4, 1))), vertices


def _position_scene(camera):
    """The tilted quad shaded with ``show_position``, seen by a perspective or an orthographic
    camera; and the quad's vertices."""
    mesh, vertices = _tilted_quad()
    if camera == "perspective":
        cam = rk.Camera(eye=(0.4, -2.5, 1.2), target=(0.0, 0.5, -1.0), fov_y=70.0, width=96,
                        height=72, near=0.05, far=50.0)
    else:
        cam = rk.OrthographicCamera(eye=(0.4, -2.5, 1.2), target=(0.0, 0.5, -1.0),
                                    view_height=3.0, width=96, height=72, near=0.05, far=50.0)
    scene = rk.Scene(objects=[rk.SceneObject(mesh, rk.Material(shader=show_position), "phong")],
                     lights=[rk.DirectionalLight((0.0, 0.0, -1.0), 1.0)], camera=cam)
    return scene, vertices


@pytest.mark.parametrize("camera", ["perspective", "orthographic"])
def test_phong_shades_the_surface_point_seen_through_each_pixel(camera):
    # Phong's world position is found from each pixel's depth (not interpolated): it must be
    # the exact intersection of the pixel centre's ray with the surface, to float32 precision
    from rasterkern.analytic import pixel_rays
    scene, vertices = _position_scene(camera)
    cam = scene.camera
    frame = rk.render(scene, cull_backfaces=False)
    origin, direction = pixel_rays(cam.view_matrix, cam.projection_matrix(), cam.width,
                                   cam.height)
    origin = origin.reshape(cam.height, cam.width, 3)
    direction = direction.reshape(cam.height, cam.width, 3)
    normal = np.cross(vertices[1] - vertices[0], vertices[2] - vertices[0])
    t = ((vertices[0] - origin) @ normal) / (direction @ normal)
    exact = origin + t[..., None] * direction
    drawn = frame.mask
    assert drawn.sum() > 1000
    error = np.abs(frame.color[drawn] - exact[drawn]).max(axis=-1)
    scale = np.maximum(1.0, np.abs(exact[drawn]).max(axis=-1))
    assert (error / scale).max() < 2e-6, (error / scale).max()


def test_affine_phong_interpolates_the_position_in_screen_space():
    # under affine interpolation the position is screen-linear, as every other attribute: the
    # vertices' positions weighted by the pixel centre's screen-space barycentrics
    scene, vertices = _position_scene("perspective")
    cam = scene.camera
    faces = scene.objects[0].mesh.faces
    affine = rk.render(scene, cull_backfaces=False, interpolation="affine")
    correct = rk.render(scene, cull_backfaces=False)
    h = np.column_stack([vertices, np.ones(4)]) @ cam.clip_matrix().T
    screen = np.column_stack([(h[:, 0] / h[:, 3] + 1.0) * 0.5 * cam.width,
                              (1.0 - h[:, 1] / h[:, 3]) * 0.5 * cam.height])
    rows, cols = np.mgrid[0:cam.height, 0:cam.width]
    centre = np.stack([cols + 0.5, rows + 0.5], axis=-1)
    expected = np.zeros((cam.height, cam.width, 3))
    for f, (a, b, c) in enumerate(faces):
        inside = affine.face_id == f
        m = np.column_stack([screen[b] - screen[a], screen[c] - screen[a]])
        wb, wc = np.linalg.solve(m, (centre[inside] - screen[a]).T)
        expected[inside] = ((1.0 - wb - wc)[:, None] * vertices[a] + wb[:, None] * vertices[b]
                            + wc[:, None] * vertices[c])
    drawn = affine.mask
    assert drawn.sum() > 1000
    assert np.abs(affine.color[drawn] - expected[drawn]).max() < 1e-4
    # (and not the perspective-correct position: the two differ by far more than that)
    assert np.abs(affine.color[drawn] - correct.color[drawn]).max() > 0.05


# -------------------------------------------------------------- shaders that are not importable
def _local_shader():
    """A shader defined inside a function, as in a notebook or a script's main(): not importable
    by name, so rasterkern hands it to the generated kernels through a registry. It raises when
    material p0 is 1 or 2 (to test error reporting from inside a kernel)."""
    @rk.shader
    def squared_normal(n, p, v, lights, material, camera):
        if material[14] == _1:
            raise ValueError("p0 is 1")
        if material[14] == _2:
            raise TypeError("p0 is 2")
        return n[0] * n[0], n[1] * n[1], n[2] * n[2]
    return squared_normal


def _squared_normal_numpy(N, P, eye, view_dir, lights, ambient, material):
    return np.asarray(N, float) ** 2


@pytest.mark.parametrize("mode", ["phong", "gouraud"])
def test_shader_defined_in_a_function_works(monkeypatch, mode):
    shader = _local_shader()
    assert "<locals>" in shader.py_func.__qualname__
    mesh = _mesh(primitives.icosphere(subdivisions=2))
    cam = rk.Camera(eye=(1.0, 1.2, 2.5), target=(0.0, 0.0, 0.0), width=80, height=72, near=0.5, far=10.0)
    lights = [rk.PointLight((2.0, 2.0, 2.0), 1.0)]
    obj = rk.SceneObject(mesh, rk.Material(shader=shader), mode)
    frame = rk.render(rk.Scene(objects=[obj], lights=lights, ambient=1.0, camera=cam))
    monkeypatch.setattr(numpy_raster, "shade", _squared_normal_numpy)
    ref = render_references([obj], cam, lights, 1.0)
    assert compare_frames(frame, ref, cam, color_tol=1e-4).compared > 1500
    # the same function defined again (a re-run cell) reuses the kernels compiled for it
    assert kernels_for(_local_shader()) is kernels_for(shader)


@pytest.mark.parametrize("p0, kind", [(1.0, ValueError), (2.0, TypeError)])
@pytest.mark.parametrize("mode", ["phong", "gouraud"])
def test_exception_raised_by_a_shader_names_it(mode, p0, kind):
    shader = _local_shader()
    mesh = _mesh(primitives.icosphere(subdivisions=1))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=32, height=32)
    with pytest.raises(rk.ShaderError, match=rf"shader '_local_shader.<locals>.squared_normal' raised "
                                             rf"{kind.__name__}: p0 is {p0:g}") as info:
        rk.render(mesh, cam, shading=mode, material=rk.Material(shader=shader, shader_params=(p0,)))
    assert type(info.value.__cause__) is kind
    # and the next frame renders
    assert rk.render(mesh, cam, shading=mode, shader=shader).mask.any()


def _nan_shader():
    """NaN in red where the normal points to +x (material p0 = 1), else the squared normal."""
    @rk.shader
    def nan_where_x(n, p, v, lights, material, camera):
        if material[14] == _1 and n[0] > np.float32(0.0):
            return np.float32(np.nan), n[1], n[2]
        return n[0] * n[0], n[1] * n[1], n[2] * n[2]
    return nan_where_x


@pytest.mark.parametrize("mode", ["phong", "gouraud"])
def test_a_shader_returning_nan_is_named(mode):
    """A NaN (or inf) a user's shader returns is a ShaderError naming it: in a Phong pixel it
    would pass into the image, at a Gouraud vertex setup would drop its triangles (a hole).
    The renderer's next frame is the one a fresh renderer draws, and its frame from before the
    failure is stale: the failed frame may have written its buffers."""
    shader = _nan_shader()
    mesh = _mesh(primitives.icosphere(subdivisions=1))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=32, height=32)
    where = "pixels, e.g. row" if mode == "phong" else "vertices, e.g. vertex"
    renderer = rk.Renderer(32, 32)
    before = renderer.render(mesh, rk.Camera(eye=(0.0, 3.0, 0.1), width=32, height=32),
                             shading=mode, material=rk.Material(shader=shader))
    with pytest.raises(rk.ShaderError, match=rf"shader '_nan_shader.<locals>.nan_where_x' returned "
                                             rf".* not finite \(NaN or inf\) at \d+ {where}"):
        renderer.render(mesh, cam, shading=mode,
                        material=rk.Material(shader=shader, shader_params=(1.0,)))
    with pytest.raises(RuntimeError, match="reused by a later render"):
        before.color
    good = renderer.render(mesh, cam, shading=mode, material=rk.Material(shader=shader))
    fresh = rk.render(mesh, cam, shading=mode, material=rk.Material(shader=shader))
    assert good.mask.sum() > 300 and np.isfinite(good.color).all()
    np.testing.assert_array_equal(good.color, fresh.color)
    np.testing.assert_array_equal(good.face_id, fresh.face_id)


@rk.shader
def bright_shader(n, p, v, lights, material, camera):
    x = material[14] * material[15]  # (two parameters: each is at most 1e30)
    return x, x, x


def test_gouraud_intensities_a_shader_returns_too_large_to_interpolate_are_refused():
    """A shader's Gouraud intensities are held to the limit the built-in model's are held to
    before rendering (intensity/w, see render._check_ranges): beyond it setup drops the
    triangles, and the object vanished without a word."""
    mesh = _mesh(primitives.icosphere(subdivisions=2))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=32, height=32)
    for value in (1e3, 1e20):
        material = rk.Material(shader=bright_shader, shader_params=(value, 1.0))
        phong = rk.render(mesh, cam, shading="phong", material=material)
        gouraud = rk.render(mesh, cam, shading="gouraud", material=material)
        assert phong.mask.sum() > 300
        np.testing.assert_array_equal(gouraud.mask, phong.mask)
        np.testing.assert_allclose(gouraud.color[gouraud.mask], np.float32(value), rtol=1e-5)
    material = rk.Material(shader=bright_shader, shader_params=(3e20, 1e10))
    assert rk.render(mesh, cam, shading="phong", material=material).mask.sum() > 300
    with pytest.raises(rk.ShaderError, match=r"shader 'bright_shader' returned intensities up "
                                             r"to 3e\+30 at \d+ vertices .* too large for "
                                             r"Gouraud's interpolation"):
        rk.render(mesh, cam, shading="gouraud", material=material)


def test_a_shader_that_may_raise_is_called_and_the_kernels_stay_parallel(tmp_path, monkeypatch):
    """Inlined into a parallel loop, a raise or assert makes Numba run that loop on one thread;
    such a shader is called through a wrapper instead (everything else is inlined)."""
    import warnings
    from numba.core.errors import NumbaPerformanceWarning
    monkeypatch.setenv("RASTERKERN_CACHE_DIR", str(tmp_path))   # compile here, afresh

    @rk.shader
    def guarded(n, p, v, lights, material, camera):
        if lights.shape[0] == 0:     # (pytest rewrites asserts in this file, else: assert)
            raise ValueError("no lights")
        return n[0] * n[0], n[1] * n[1], n[2] * n[2]

    kernels = kernels_for(guarded)
    assert kernels.inlined is False
    assert kernels_for(user_phong).inlined is True and kernels_for(curvy).inlined is True
    mesh = _mesh(primitives.icosphere(subdivisions=1))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=32, height=32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for mode in ("phong", "gouraud"):
            frame = rk.render(mesh, cam, shading=mode, shader=guarded)
            assert frame.mask.sum() > 100
    assert sum(kernels.raster_kernel.stats.cache_misses.values()) == 1   # compiled just now
    assert sum(kernels.vertex_kernel.stats.cache_misses.values()) == 1
    slow = [str(w.message) for w in caught if issubclass(w.category, NumbaPerformanceWarning)]
    assert not slow, slow


def test_a_shader_s_own_code_options_take_effect(tmp_path, monkeypatch):
    """fastmath and boundscheck change a shader's code; inlined, it took the kernel's options
    and lost them (a bounds-checked shader read past the material unchecked). Such a shader is
    called through a function compiled with them."""
    monkeypatch.setenv("RASTERKERN_CACHE_DIR", str(tmp_path))   # compile here, afresh

    @rk.shader(boundscheck=True, fastmath=True)
    def checked_squares(n, p, v, lights, material, camera):
        i = material.shape[0] + 2 if material[14] == _1 else 14   # p0 = 1: out of bounds
        return n[0] * n[0] + material[i], n[1] * n[1], n[2] * n[2]

    kernels = kernels_for(checked_squares)
    assert kernels.inlined is False
    for kernel, name in ((kernels.raster_kernel, "pixel_shader"),
                         (kernels.vertex_kernel, "vertex_shader")):
        called = getattr(sys.modules[kernel.py_func.__module__], name)
        assert called.targetoptions.get("fastmath") is True
        assert called.targetoptions.get("boundscheck") is True
    mesh = _mesh(primitives.icosphere(subdivisions=2))
    cam = rk.Camera(eye=(1.0, 1.2, 2.5), target=(0.0, 0.0, 0.0), width=64, height=56, near=0.5, far=10.0)
    lights = [rk.PointLight((2.0, 2.0, 2.0), 1.0)]
    for mode in ("phong", "gouraud"):
        bad = rk.Material(shader=checked_squares, shader_params=(1.0,))
        with pytest.raises(rk.ShaderError, match="checked_squares' raised IndexError: index is out "
                                                 "of bounds"):
            rk.render(mesh, cam, shading=mode, material=bad)
        obj = rk.SceneObject(mesh, rk.Material(shader=checked_squares), mode)
        frame = rk.render(rk.Scene(objects=[obj], lights=lights, ambient=1.0, camera=cam))
        monkeypatch.setattr(numpy_raster, "shade", _squared_normal_numpy)
        ref = render_references([obj], cam, lights, 1.0)
        monkeypatch.undo()
        monkeypatch.setenv("RASTERKERN_CACHE_DIR", str(tmp_path))
        assert compare_frames(frame, ref, cam, color_tol=1e-4).compared > 1000


def _scaled(k):
    @rk.shader
    def scaled_nz(n, p, v, lights, material, camera):
        return k * n[2], k * n[2], k * n[2]
    return scaled_nz


def test_closures_with_different_values_get_their_own_kernels():
    mesh = _mesh(primitives.icosphere(subdivisions=2))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=48, height=48)
    quarter = rk.render(mesh, cam, shading="gouraud", shader=_scaled(np.float32(0.25)))
    half = rk.render(mesh, cam, shading="gouraud", shader=_scaled(np.float32(0.5)))
    assert quarter.mask.sum() > 500
    assert np.array_equal(half.color, 2 * quarter.color)   # exact: scaling by powers of two
    assert half.color.max() > 0.45



_NO_SOURCE = textwrap.dedent("""
    import math
    import numba
    import rasterkern as rk

    def make_gain(k):
        @numba.njit
        def gain(x):
            return k * x
        return gain

    gain = make_gain(GAIN)

    @rk.shader
    def shader(n, p, v, lights, material, camera):
        x = gain(math.FN(n[0]))
        return x, x, x
""")


def test_shaders_without_a_file_or_with_a_helper_from_a_factory_are_keyed_apart():
    """What a shader's kernels are cached under: a shader made by exec or python -c (no source
    to read) was keyed by its bytecode and constants, which math.sin and math.cos share (the
    one drew the other's image, across processes too); a helper made by a factory was keyed
    without its closure (gain 0.9 drew gain 0.3's image)."""
    from rasterkern.shader_kernels import _source_key

    def made(fn, gain):
        space = {"GAIN": gain}
        exec(_NO_SOURCE.replace("FN", fn), space)
        return space["shader"]

    keys = {(fn, gain): _source_key(made(fn, gain)) for fn in ("sin", "cos") for gain in (0.3, 0.9)}
    assert len(set(keys.values())) == 4, keys
    assert _source_key(made("sin", 0.3)) == keys["sin", 0.3]   # (and the same shader, the same key)


_GLOBAL_MODULE = textwrap.dedent("""
    import numpy as np
    import rasterkern as rk

    GREY = np.float32(0.25)

    @rk.shader
    def grey(n, p, v, lights, material, camera):
        return GREY, GREY, GREY
""")


def test_a_shader_made_again_after_a_global_it_reads_changed_gets_its_own_kernels(tmp_path, monkeypatch):
    """Numba compiles a global in as a constant: the same function made a shader again after
    GREY changed (a notebook cell run twice) is another shader, with kernels of its own."""
    import importlib
    monkeypatch.setenv("RASTERKERN_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "global_grey_shader.py").write_text(_GLOBAL_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("global_grey_shader")
    mesh = _mesh(primitives.icosphere(subdivisions=1))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=24, height=24)
    for mode in ("gouraud", "phong"):
        frame = rk.render(mesh, cam, shading=mode, shader=module.grey)
        assert np.allclose(frame.color[frame.mask], 0.25, rtol=0, atol=1e-6), mode
    module.GREY = np.float32(0.5)
    again = rk.shader(module.grey.py_func)
    for mode in ("gouraud", "phong"):
        frame = rk.render(mesh, cam, shading=mode, shader=again)
        assert frame.mask.sum() > 100
        assert np.allclose(frame.color[frame.mask], 0.5, rtol=0, atol=1e-6), mode


# ---------------------------------------------------------------------------- broken shaders
@rk.shader
def broken_shader(n, p, v, lights, material, camera):
    table = {}
    table[object()] = 1.0    # no nopython type for object()
    return n


@rk.shader
def two_argument_shader(n, p):
    return n


@rk.shader
def tuple_plus_shader(n, p, v, lights, material, camera):
    return n + _1, _1, _1   # n is a tuple


@rk.shader
def four_value_shader(n, p, v, lights, material, camera):
    return n[0], n[1], n[2], _1


@rk.shader
def array_shader(n, p, v, lights, material, camera):
    return np.array([n[0], n[1], n[2]], dtype=np.float32)


@rk.shader
def allocating_shader(n, p, v, lights, material, camera):
    scratch = np.empty(3, dtype=np.float32)   # an array inside the shader
    scratch[0] = n[0]
    return scratch[0], n[1], n[2]


@rk.shader
def always_raising_shader(n, p, v, lights, material, camera):
    raise ValueError("not written yet")


def plain_python_shader(n, p, v, lights, material, camera):
    return n


@pytest.mark.parametrize("shader, message", [
    (broken_shader, r"shader 'broken_shader' does not compile in Numba's nopython mode .*: "
                    r"Untyped global name 'object'.*\(test_shaders.py, line \d+\)"),
    (two_argument_shader, r"shader 'two_argument_shader' has the signature two_argument_shader\(n, p\); "
                          r"a shader takes six arguments \(n, p, v, lights, material, camera\)"),
    (tuple_plus_shader, r"shader 'tuple_plus_shader' does not compile .*: No implementation of "
                        r"function .*add.* found for signature: add\(UniTuple\(float32 x 3\), "
                        r"float32\) \(test_shaders.py, line \d+\)"),
    (four_value_shader, r"shader 'four_value_shader' returns a tuple of 4 .*; a shader returns three "
                        r"real numbers r, g, b"),
    (array_shader, r"shader 'array_shader' returns an array"),
    (allocating_shader, r"shader 'allocating_shader' allocates memory \(an array, a list or a "
                        r"string, or an exception raised with values computed at run time\): the "
                        r"kernels run without Numba's reference counting"),
    (always_raising_shader, r"shader 'always_raising_shader' returns nothing \(None: it raises on "
                            r"every path"),
])
@pytest.mark.parametrize("mode", ["phong", "gouraud"])
def test_bad_shader_fails_at_the_first_call_naming_it(shader, message, mode):
    mesh = _mesh(primitives.icosphere(subdivisions=1))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=16, height=16)
    for _ in range(2):   # and again: a failure is not remembered as a success
        with pytest.raises(rk.ShaderError, match=message) as info:
            rk.render(mesh, cam, shading=mode, shader=shader)
        assert "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_a_frame_that_fails_leaves_the_next_one_right():
    """A frame that fails in the middle (here: its shader does not compile) has not cleared the
    buffers: the next frame, on the failed one's new background, must clear all of them."""
    mesh = _mesh(primitives.icosphere(subdivisions=1))
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=32, height=24)
    first = rk.Scene(objects=[rk.SceneObject(mesh)], camera=cam, background=(0.1, 0.2, 0.3))
    other = rk.Scene(objects=[rk.SceneObject(mesh)], camera=cam, background=(0.6, 0.5, 0.4))
    renderer = rk.Renderer(32, 24)
    renderer.render(first)
    with pytest.raises(rk.ShaderError):
        renderer.render(other, shader=broken_shader)
    np.testing.assert_array_equal(renderer.render(other).color, rk.render(other).color)


def test_shader_must_be_a_numba_function_or_a_builtin_name():
    with pytest.raises(rk.ShaderError, match=r"shader 'plain_python_shader' is not a Numba function: "
                                             r"decorate it with @rasterkern.shader"):
        rk.Material(shader=plain_python_shader)
    with pytest.raises(rk.ShaderError, match=r"unknown shader 'cel'; built-in shaders: phong, "
                                             r"blinn_phong, toon, normals, depth"):
        rk.render(_mesh(primitives.icosphere(subdivisions=0)), shader="cel")


def test_flat_shading_with_a_shader_is_an_error():
    with pytest.raises(ValueError, match=r"shader runs per pixel .* or per vertex .*not with (shading=)?'?flat"):
        rk.render(_mesh(primitives.icosphere(subdivisions=0)), rk.Camera(eye=(0, 0, 3), width=8, height=8),
                  shading="flat", shader="toon")


# ------------------------------------------------------------------------------ subprocesses
_BAD_MODULE = textwrap.dedent('''
    import numpy as np
    import rasterkern as rk

    @rk.shader
    def broken(n, p, v, lights, material, camera):
        return undefined_name(n), 0.0, 0.0

    @rk.shader
    def wrong_signature(n, p, v):
        return n

    @rk.shader
    def wrong_return(n, p, v, lights, material, camera):
        return n[0], n[1]

    def not_jitted(n, p, v, lights, material, camera):
        return n
''')

_SCENE = textwrap.dedent('''
    ambient = 0.3
    [camera]
    eye = [0.0, 0.5, 3.0]
    target = [0.0, 0.0, 0.0]
    width = 64
    height = 48

    [[objects]]
    primitive = "icosphere"
    params = { subdivisions = 2, center = [-0.6, 0.0, 0.0], radius = 0.5 }
    shading = "phong"

    [[objects]]
    primitive = "icosphere"
    params = { subdivisions = 2, center = [0.6, 0.0, 0.0], radius = 0.5 }
    shading = "gouraud"
''')


def _env(cache):
    env = dict(os.environ, RASTERKERN_CACHE_DIR=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    return env


@pytest.mark.parametrize("name, message", [
    ("broken", r"shader 'broken' does not compile in Numba's nopython mode .*NameError: name "
               r"'undefined_name' is not defined"),
    ("wrong_signature", r"shader 'wrong_signature' has the signature wrong_signature\(n, p, v\)"),
    ("wrong_return", r"shader 'wrong_return' returns a tuple of 2"),
    ("not_jitted", r"shader 'not_jitted' is not a Numba function"),
    ("missing", r"--shader bad_shaders:missing: module 'bad_shaders' has no function 'missing'"),
])
def test_cli_bad_shader_is_one_line_and_exit_status_2(tmp_path, name, message):
    (tmp_path / "bad_shaders.py").write_text(_BAD_MODULE)
    (tmp_path / "scene.toml").write_text(_SCENE)
    proc = subprocess.run([sys.executable, "-m", "rasterkern", "render", "scene.toml", "-o", "out.png",
                           "--shader", f"bad_shaders:{name}"], cwd=tmp_path, env=_env(tmp_path / "cache"),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("rasterkern: error: ")
    import re
    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out.png").exists()


_RIM_MODULE = textwrap.dedent('''
    import numpy as np
    import rasterkern as rk
    from rasterkern.shaders import phong

    @rk.shader
    def rim(n, p, v, lights, material, camera):
        r, g, b = phong(n, p, v, lights, material, camera)
        t = np.float32(1.0) - max(n[0] * v[0] + n[1] * v[1] + n[2] * v[2], np.float32(0.0))
        t = t * t * t
        return r + t, g + t, b + t
''')

# Renders the scene with rim (from a module) and with a shader defined in this __main__ script;
# prints what the kernels' dispatchers say about Numba's disk cache, and saves the images.
_REUSE_SCRIPT = textwrap.dedent('''
    import json, sys
    import numpy as np
    import rasterkern as rk
    from rasterkern.shader_kernels import kernels_for
    from rasterkern.output import save_image
    import rim_shader

    @rk.shader
    def local_tint(n, p, v, lights, material, camera):
        return np.float32(0.5) * (n[0] + np.float32(1.0)), n[1] * n[1], np.float32(0.25)

    scene = rk.load_scene("scene.toml")
    stats = {}
    for name, shader in (("rim", rim_shader.rim), ("local_tint", local_tint)):
        frame = rk.render(scene, shader=shader)
        save_image(f"{name}.{sys.argv[1]}.png", frame.color)
        k = kernels_for(shader)
        stats[name] = {kind: {"hits": sum(d.stats.cache_hits.values()),
                              "misses": sum(d.stats.cache_misses.values())}
                       for kind, d in (("raster", k.raster_kernel), ("vertex", k.vertex_kernel))}
    print(json.dumps(stats))
''')


def _reuse_sequence(tmp_path):
    """CLI run, then the reuse script twice, all with one fresh cache folder; returns the stats."""
    cache = tmp_path / "cache"
    (tmp_path / "rim_shader.py").write_text(_RIM_MODULE)
    (tmp_path / "scene.toml").write_text(_SCENE)
    (tmp_path / "reuse.py").write_text(_REUSE_SCRIPT)
    env = _env(cache)

    def run(*args):
        proc = subprocess.run([sys.executable, *args], cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout

    # 1. the CLI imports rim from the module the user named, compiles kernels for it
    out = run("-m", "rasterkern", "render", "scene.toml", "-o", "cli.png", "--shader", "rim_shader:rim")
    assert "wrote cli.png (64x48)" in out
    pycache = cache / "shaders" / "__pycache__"
    for kernel in ("raster._fill_part", "vertex._shade_part"):
        assert list(pycache.glob(f"rk_rim_*_{kernel}-*.nbi")), f"no cache index for rim's {kernel}"
        assert list(pycache.glob(f"rk_rim_*_{kernel}-*.nbc")), f"no cached code for rim's {kernel}"
    # 2. another process: rim's kernels load from disk; local_tint (in __main__) compiles
    first = json.loads(run("reuse.py", "1").strip().splitlines()[-1])
    # 3. and a third: everything loads from disk, nothing compiles
    second = json.loads(run("reuse.py", "2").strip().splitlines()[-1])
    run("-m", "rasterkern", "render", "scene.toml", "-o", "builtin.png")
    return first, second


def test_cli_shader_option_and_a_second_process_reuses_the_compiled_kernels(tmp_path):
    import imageio.v3 as iio
    from rasterkern._cache import source_hash
    # The kernels' key covers rasterkern's kernel sources: if they are edited while this test
    # runs (a working tree shared with other work), the later processes rightly compile anew.
    # Then the sequence is run again; twice changed, the test cannot tell and is skipped.
    for attempt in range(2):
        folder = tmp_path / f"attempt{attempt}"
        folder.mkdir()
        before = source_hash()
        first, second = _reuse_sequence(folder)
        if source_hash() == before:
            break
    else:
        pytest.skip("rasterkern's kernel sources changed during both attempts")
    assert first["rim"] == {"raster": {"hits": 1, "misses": 0}, "vertex": {"hits": 1, "misses": 0}}
    assert first["local_tint"] == {"raster": {"hits": 0, "misses": 1}, "vertex": {"hits": 0, "misses": 1}}
    for name in ("rim", "local_tint"):
        assert second[name] == {"raster": {"hits": 1, "misses": 0}, "vertex": {"hits": 1, "misses": 0}}
    # the same pictures every time; rim is not the built-in model
    cli = iio.imread(folder / "cli.png")
    assert np.array_equal(cli, iio.imread(folder / "rim.1.png"))
    assert np.array_equal(cli, iio.imread(folder / "rim.2.png"))
    assert np.array_equal(iio.imread(folder / "local_tint.1.png"), iio.imread(folder / "local_tint.2.png"))
    assert not np.array_equal(cli, iio.imread(folder / "builtin.png"))


# ------------------------------------------------------------------------------- scene files
def _scene_dict(material):
    return {"ambient": 1.0,
            "camera": {"eye": [0.0, 0.0, 4.0], "target": [0.0, 0.0, 0.0], "fov_y": 35.0,
                       "width": 64, "height": 64, "near": 1.0, "far": 10.0},
            "lights": [{"type": "directional", "direction": [-0.5, -0.5, -0.7071], "intensity": 1.0}],
            "objects": [{"primitive": "icosphere", "params": {"subdivisions": 3},
                         "shading": "phong", "material": material}]}


def test_scene_file_names_a_builtin_shader_with_params():
    material = {"ka": 0.1, "kd": 0.7, "ks": 0.4, "shininess": 64.0}
    scene = scene_from_dict(_scene_dict({**material, "shader": "toon", "shader_params": [3, 0.3, 0.5]}))
    mat = scene.objects[0].material
    assert mat.shader is rk.shaders.toon and mat.shader_params == (3.0, 0.3, 0.5)
    frame = rk.render(scene)
    plain = scene_from_dict(_scene_dict(material))
    direct = rk.render(plain, material=rk.Material(**material, shader="toon", shader_params=(3, 0.3, 0.5)))
    assert frame.color.tobytes() == direct.color.tobytes()
    assert len(np.unique(frame.color[frame.mask], axis=0)) == 3 + 2


@pytest.mark.parametrize("value, message", [
    ("os:system", r"objects\[0\]\.material\.shader: must be a built-in shader \(phong, blinn_phong, "
                  r"toon, normals, depth\), got 'os:system'; a shader from a Python module is an "
                  r"explicit opt-in"),
    ("cel", r"objects\[0\]\.material\.shader: must be a built-in shader"),
    (3, r"objects\[0\]\.material\.shader: must be a built-in shader .*got 3"),
])
def test_scene_file_cannot_name_a_module_shader(value, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(_scene_dict({"shader": value}))


def test_scene_file_never_imports_the_module_it_names(tmp_path, monkeypatch):
    (tmp_path / "sneaky_shader_mod.py").write_text(
        "from pathlib import Path\nPath(__file__).with_name('imported').write_text('yes')\n"
        "def fn(*a):\n    return 0.0, 0.0, 0.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "scene.toml").write_text(
        '[[objects]]\nprimitive = "icosphere"\nmaterial = { shader = "sneaky_shader_mod:fn" }\n')
    with pytest.raises(SceneError, match="must be a built-in shader"):
        rk.load_scene(tmp_path / "scene.toml")
    assert "sneaky_shader_mod" not in sys.modules
    assert not (tmp_path / "imported").exists()


@pytest.mark.parametrize("value, message", [
    ("3", r"shader_params: must be a list of up to 8 numbers, got '3'"),
    ([1, True], r"shader_params: must be a list of up to 8 numbers"),
    (list(range(9)), r"shader_params holds at most 8 numbers, got 9"),
])
def test_scene_file_shader_params_are_checked(value, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(_scene_dict({"shader": "toon", "shader_params": value}))


def test_cli_shader_may_name_a_python_file(tmp_path, monkeypatch):
    """--shader path/to/file.py:function imports the file by its name from its folder (the
    kernels made for it import it so); a path that is no Python file is one clear error."""
    import sys as _sys
    from rasterkern.cli_render import load_shader
    folder = tmp_path / "shaders_here"
    folder.mkdir()
    (folder / "file_shader.py").write_text(
        "import rasterkern as rk\n\n@rk.shader\ndef flat_grey(n, p, v, lights, material, camera):\n"
        "    return 0.5, 0.5, 0.5\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(_sys, "path", list(_sys.path))
    fn = load_shader("shaders_here/file_shader.py:flat_grey")
    assert fn.__module__ == "file_shader" and str(folder) in _sys.path
    import importlib
    assert importlib.import_module("file_shader").flat_grey is fn
    (folder / "file-shader.py").write_text("")
    (folder / "random.py").write_text("")   # (the standard library's random is imported)
    for bad, message in (
            ("shaders_here/file_shader.txt:f", "'shaders_here/file_shader.txt' is not a Python file"),
            ("shaders_here/missing.py:f", "no such file 'shaders_here/missing.py'"),
            ("shaders_here/file-shader.py:f", "'file-shader' cannot be imported as a module .*not "
                                              "a Python identifier.*rename the file"),
            ("./shaders_here/random.py:f", "the module name 'random' is another module's .*; "
                                           "rename the file")):
        with pytest.raises(ValueError, match=message):
            load_shader(bad)
    _sys.modules.pop("file_shader", None)
