"""The Python API: bad input gives a ValueError/TypeError naming the problem (Numba does no
bounds checks, so nothing bad may reach a kernel); odd but valid input renders without NaNs;
trimesh inputs; Renderer reuse; two Python threads rendering at once."""

from __future__ import annotations

import io
import threading
import warnings

import numpy as np
import pytest

import rasterkern as rk
from rasterkern import primitives

from conftest import (DEFAULT_MATERIAL, compare_frames, framing_camera, icosphere_mesh, project,
                      render_references)

_T = primitives.icosphere(1)
V, F, N = _T.vertices, _T.faces, _T.normals
CAM = rk.Camera(width=32, height=24)


def with_value(a, index, value):
    a = np.array(a, dtype=np.float64)
    a[index] = value
    return a


# (label, call, exception type, substrings the message must contain)
BAD_INPUT = [
    ("nan vertex", lambda: rk.Mesh(with_value(V, (3, 1), np.nan), F), ValueError, ["vertex 3", "finite"]),
    ("huge vertex", lambda: rk.Mesh(with_value(V, (4, 0), 1e39), F), ValueError, ["vertex 4", "1e+30"]),
    ("inf vertex", lambda: rk.Mesh(with_value(V, (5, 0), np.inf), F), ValueError, ["vertex 5", "finite"]),
    ("nan vertex via render", lambda: rk.render((with_value(V, (7, 2), np.nan), F), camera=CAM),
     ValueError, ["vertex 7"]),
    ("-inf vertex via trimesh", lambda: rk.render(__import__("trimesh").Trimesh(
        with_value(V, (2, 2), -np.inf), F, process=False), camera=CAM), ValueError, ["vertex 2"]),
    ("nan normal", lambda: rk.Mesh(V, F, normals=with_value(N, (2, 2), np.nan)), ValueError, ["normal 2"]),
    ("inf normal", lambda: rk.Mesh(V, F, normals=with_value(N, (9, 0), np.inf)), ValueError, ["normal 9"]),
    ("normals wrong shape", lambda: rk.Mesh(V, F, normals=N[:5]), ValueError, ["normals", "shape"]),
    ("face index too large", lambda: rk.Mesh(V, np.vstack([F, [[0, 1, len(V)]]])), ValueError,
     ["face 80", "out of range", str(len(V))]),
    ("face index negative", lambda: rk.Mesh(V, np.vstack([[[0, -1, 2]], F])), ValueError,
     ["face 0", "out of range", "-1"]),
    ("quads", lambda: rk.Mesh(V, np.zeros((3, 4), dtype=int)), ValueError, ["(F, 3)", "triang"]),
    ("flat face list", lambda: rk.Mesh(V, np.arange(9)), ValueError, ["(F, 3)"]),
    ("ragged faces", lambda: rk.Mesh(V, [[0, 1, 2], [0, 1]]), ValueError, ["faces"]),
    ("fractional faces", lambda: rk.Mesh(V, F + 0.5), ValueError, ["integer"]),
    ("bool faces", lambda: rk.Mesh(V, F > 3), ValueError, ["integer"]),
    ("2d vertices", lambda: rk.Mesh(V[:, :2], F), ValueError, ["(V, 3)"]),
    ("no faces", lambda: rk.Mesh(V, np.zeros((0, 3), dtype=int)), ValueError, ["empty"]),
    ("no vertices", lambda: rk.Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int)), ValueError, ["empty"]),
    ("empty trimesh", lambda: rk.render(__import__("trimesh").Trimesh(), camera=CAM), ValueError, ["empty"]),
    ("empty trimesh scene", lambda: rk.render(__import__("trimesh").Scene(), camera=CAM), ValueError,
     ["no triangle"]),
    ("crease angle out of range", lambda: rk.Mesh(V, F, crease_angle=200), ValueError, ["crease_angle", "200"]),
    ("zero width", lambda: rk.Camera(width=0, height=10), ValueError, ["width", "0"]),
    ("negative height", lambda: rk.Camera(width=10, height=-3), ValueError, ["height", "-3"]),
    ("float width", lambda: rk.Camera(width=32.0, height=10), TypeError, ["width", "integer"]),
    ("absurd image", lambda: rk.Camera(width=100_000, height=100_000), ValueError, ["too large"]),
    ("absurd side", lambda: rk.Camera(width=40_000, height=1), ValueError, ["too large"]),
    ("zero renderer", lambda: rk.Renderer(0, 10), ValueError, ["width"]),
    ("absurd renderer", lambda: rk.Renderer(1_000_000, 1_000_000), ValueError, ["too large"]),
    ("eye == target", lambda: rk.Camera(eye=(1, 2, 3), target=(1, 2, 3)), ValueError, ["same point"]),
    ("up parallel to view", lambda: rk.Camera(eye=(0, 0, 3), target=(0, 0, 0), up=(0, 0, 2)),
     ValueError, ["parallel"]),
    ("up zero", lambda: rk.Camera(up=(0, 0, 0)), ValueError, ["up"]),
    ("nan eye", lambda: rk.Camera(eye=(np.nan, 0, 3)), ValueError, ["eye", "finite"]),
    ("inf target", lambda: rk.Camera(target=(0, np.inf, 0)), ValueError, ["target", "finite"]),
    ("inf fov", lambda: rk.Camera(fov_y=np.inf), ValueError, ["fov_y"]),
    ("fov 180", lambda: rk.Camera(fov_y=180.0), ValueError, ["fov_y", "180"]),
    ("nan near", lambda: rk.Camera(near=np.nan), ValueError, ["near"]),
    ("zero near", lambda: rk.Camera(near=0.0), ValueError, ["near"]),
    ("far before near", lambda: rk.Camera(near=2.0, far=1.0), ValueError, ["far", "near"]),
    ("inf far", lambda: rk.Camera(far=np.inf), ValueError, ["far"]),
    ("ortho zero height", lambda: rk.OrthographicCamera(view_height=0.0), ValueError, ["view_height"]),
    ("ortho nan height", lambda: rk.OrthographicCamera(view_height=np.nan), ValueError, ["view_height"]),
    ("eye two numbers", lambda: rk.Camera(eye=(1, 2)), ValueError, ["eye", "3"]),
    ("negative intensity", lambda: rk.PointLight((0, 0, 1), -1.0), ValueError, ["intensity", "negative"]),
    ("negative rgb intensity", lambda: rk.DirectionalLight((0, 0, -1), (1.0, -0.1, 1.0)), ValueError,
     ["intensity", "negative"]),
    ("nan intensity", lambda: rk.PointLight((0, 0, 1), np.nan), ValueError, ["intensity", "finite"]),
    ("nan light position", lambda: rk.PointLight((0, np.nan, 1)), ValueError, ["position"]),
    ("zero light direction", lambda: rk.DirectionalLight((0, 0, 0)), ValueError, ["direction", "zero"]),
    ("negative ambient", lambda: rk.render((V, F), camera=CAM, ambient=-1.0), ValueError, ["ambient"]),
    ("nan ambient", lambda: rk.render((V, F), camera=CAM, ambient=np.nan), ValueError, ["ambient"]),
    ("negative kd", lambda: rk.Material(kd=-1.0), ValueError, ["kd", "-1"]),
    ("nan shininess", lambda: rk.Material(shininess=np.nan), ValueError, ["shininess"]),
    ("normalize zero", lambda: rk.Material(ka=0, kd=0, ks=0, normalize=True), ValueError, ["normalize"]),
    ("normalize a string", lambda: rk.Material(normalize="no"), TypeError, ["normalize", "'no'"]),
    ("normalize a number", lambda: rk.Material(normalize=1), TypeError, ["normalize", "True or False"]),
    ("object name a number", lambda: rk.SceneObject((V, F), name=5), TypeError, ["name", "string"]),
    ("unknown shading", lambda: rk.render((V, F), camera=CAM, shading="toon"), ValueError, ["shading", "toon"]),
    ("unknown object shading", lambda: rk.SceneObject((V, F), shading="cel"), ValueError, ["cel"]),
    ("unknown interpolation", lambda: rk.render((V, F), camera=CAM, interpolation="linear"), ValueError,
     ["interpolation", "linear"]),
    ("unknown wireframe style", lambda: rk.render((V, F), camera=CAM, shading="wireframe", wireframe="x"),
     ValueError, ["wireframe"]),
    ("zero threads", lambda: rk.render((V, F), camera=CAM, threads=0), ValueError, ["threads"]),
    ("too many threads", lambda: rk.render((V, F), camera=CAM, threads=10_000), ValueError, ["threads"]),
    ("renderer size mismatch", lambda: rk.Renderer(10, 10).render((V, F), CAM), ValueError, ["32x24", "10x10"]),
    ("singular transform", lambda: rk.SceneObject((V, F), transform=np.diag([1.0, 0.0, 1.0, 1.0])),
     ValueError, ["transform", "singular"]),
    ("projective transform", lambda: rk.SceneObject((V, F), transform=np.array(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1.0]])), ValueError, ["affine"]),
    ("nan transform", lambda: rk.SceneObject((V, F), transform=with_value(np.eye(4), (0, 3), np.nan)),
     ValueError, ["finite"]),
    ("zero scale", lambda: rk.transform_matrix(scale=0.0), ValueError, ["scale"]),
    ("material not a Material", lambda: rk.render((V, F), camera=CAM, material={"ka": 1}), TypeError,
     ["material"]),
    ("camera not a camera", lambda: rk.render((V, F), camera="front"), TypeError, ["camera"]),
    ("light not a light", lambda: rk.render((V, F), camera=CAM, lights=[None]), TypeError, ["light 0"]),
    ("string as mesh", lambda: rk.render("bunny.obj", camera=CAM), TypeError, ["str"]),
    ("array as mesh", lambda: rk.render(V, camera=CAM), TypeError, ["ndarray"]),
    ("point cloud", lambda: rk.render(__import__("trimesh").PointCloud(V), camera=CAM), TypeError,
     ["PointCloud"]),
    ("scene object not SceneObject", lambda: rk.Scene(objects=[(V, F)]), TypeError, ["object 0"]),
    ("bad output extension", lambda: rk.render((V, F), camera=CAM).save("frame.abc"), ValueError, [".abc"]),
    ("camera_for zero fov", lambda: rk.camera_for(np.array([[-1.0] * 3, [1.0] * 3]), fov_y=0),
     ValueError, ["fov_y", "> 0"]),
    ("camera_for negative fov", lambda: rk.camera_for(np.array([[-1.0] * 3, [1.0] * 3]), fov_y=-40),
     ValueError, ["fov_y"]),
    ("camera_for zero direction", lambda: rk.camera_for(np.array([[-1.0] * 3, [1.0] * 3]),
                                                        direction=(0, 0, 0)),
     ValueError, ["direction", "zero"]),
    ("camera_for two-number direction", lambda: rk.camera_for(np.array([[-1.0] * 3, [1.0] * 3]),
                                                              direction=(0, 1)),
     ValueError, ["direction", "3 components"]),
    ("camera_for (3, 3) bounds", lambda: rk.camera_for(np.zeros((3, 3))), ValueError, ["(2, 3)"]),
    ("camera_for text bounds", lambda: rk.camera_for("bunny"), TypeError, ["bounds", "str"]),
    ("camera_for min above max", lambda: rk.camera_for(np.array([[1.0] * 3, [-1.0] * 3])),
     ValueError, ["min corner"]),
    ("frame built without depth", lambda: rk.Frame(np.zeros((2, 3, 3), np.float32),
                                                   np.full((2, 3), -1, np.int32)).depth,
     ValueError, ["without a depth"]),
    ("frame colour not (H, W, 3)", lambda: rk.Frame(np.zeros((2, 3)), np.zeros((2, 3))), ValueError,
     ["(H, W, 3)"]),
    ("frame face_id of another size", lambda: rk.Frame(np.zeros((2, 3, 3)), np.zeros((3, 2))),
     ValueError, ["face_id", "(2, 3)"]),
    ("shader_params a number", lambda: rk.Material(shader_params=3), TypeError, ["shader_params"]),
    ("shader_params beyond float32", lambda: rk.Material(shader_params=(1.0, -1e300)), ValueError,
     ["shader_params[1]", "1e+30"]),
    ("scene objects a number", lambda: rk.Scene(objects=5), TypeError, ["scene objects", "int"]),
    ("load_scene(None)", lambda: rk.load_scene(None), TypeError, ["file path", "NoneType"]),
    ("load_scene of a folder", lambda: rk.load_scene("."), ValueError, ["folder"]),
    ("float face index 1e300", lambda: rk.Mesh(V, np.vstack([F, [[0.0, 1.0, 1e300]]])), ValueError,
     ["face 80", "out of range", "1e+300"]),
    ("default lights beyond float32",
     lambda: rk.render((np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]]) * 4e29, [[0, 1, 2]]),
                       rk.Camera(eye=(0, 0, 7.5e29), near=1e28, far=9e29, width=8, height=6)),
     ValueError, ["default lights", "give the lights"]),
]


@pytest.mark.parametrize("label,call,exc,needles", BAD_INPUT, ids=[b[0] for b in BAD_INPUT])
def test_bad_input_is_rejected_with_a_clear_message(label, call, exc, needles):
    with pytest.raises(exc) as info:
        call()
    message = str(info.value)
    for needle in needles:
        assert needle in message, f"{label}: {needle!r} not in {message!r}"


def test_odd_but_valid_input_renders_without_nans():
    """Degenerate and collinear triangles, repeated vertices, zero normals, normals that cancel
    across a triangle, a light exactly on the surface, far-apart scales."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],          # a good triangle
                  [0.2, 0.2, 0.1], [0.2, 0.2, 0.1], [0.2, 0.2, 0.1],   # a point
                  [-1, -1, 0], [0, 0, 0.1], [1, 1, 0.2],     # collinear
                  [-0.5, 0.5, 0.3], [0.5, -0.5, 0.3], [0.5, 0.5, 0.3]], dtype=float)
    f = np.arange(12).reshape(-1, 3)
    n = np.zeros_like(v)
    n[9], n[10], n[11] = (0, 0, 1), (0, 0, -1), (1e-9, 0, 0)            # cancelling normals
    light_on_surface = rk.PointLight((0.25, 0.25, 0.0), 1.0)
    for scale in (1e-20, 1.0, 1e20):
        mesh = rk.Mesh(v * scale, f, normals=n)
        cam = rk.Camera(eye=(0.2 * scale, 0.3 * scale, 3 * scale), target=(0.2 * scale, 0.2 * scale, 0.0),
                        width=40, height=30, near=0.1 * scale, far=10 * scale)
        lights = [rk.PointLight(tuple(np.array(light_on_surface.position) * scale), 1.0),
                  rk.DirectionalLight((0, 0, -1), 0.5)]
        for mode in ("wireframe", "flat", "gouraud", "phong"):
            for cull in (True, False):
                frame = rk.render(mesh, camera=cam, lights=lights, shading=mode, cull_backfaces=cull)
                assert frame.mask.sum() > 20, f"scale {scale} {mode}: nothing drawn"
                assert np.isfinite(frame.color).all(), f"scale {scale} {mode}: non-finite colour"
                assert np.isfinite(frame.depth[frame.mask]).all()


def _huge_scene(case):
    s = 1e39
    unit_cam = rk.Camera(eye=(0.3, 0.2, 3.0), width=32, height=24)
    if case == "everything":       # mesh, camera and light all beyond float32
        cam = rk.Camera(eye=(0.3 * s, 0.2 * s, 3 * s), target=(0, 0, 0), width=32, height=24,
                        near=s, far=10 * s)
        return rk.Scene([rk.SceneObject((V * s, F), shading="phong")], camera=cam,
                        lights=[rk.PointLight((2 * s, 2 * s, 3 * s))])
    if case == "mesh":             # one vertex of an otherwise ordinary mesh
        return rk.Scene([rk.SceneObject((with_value(V, (4, 0), s), F), shading="gouraud")],
                        camera=unit_cam, lights=[rk.PointLight((2, 2, 3))])
    # a transform scaling a large (float32-representable) mesh past the range
    return rk.Scene([rk.SceneObject((V * 1e30, F), shading="flat",
                                    transform=rk.transform_matrix(scale=1e10))],
                    camera=unit_cam, lights=[rk.DirectionalLight((0, 0, -1))])


def test_coordinates_beyond_float32_never_give_a_silently_wrong_frame():
    """Coordinates finite in float64 but beyond the float32 range the kernels compute in are
    refused with a ValueError naming the float32 range, before any kernel runs."""
    for case in ("everything", "mesh", "transform"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match="float32") as info:
                rk.render(_huge_scene(case))
        assert "1e+30" in str(info.value), f"{case}: {info.value}"


# ----------------------------------------------------------------------------- mesh inputs
def test_trimesh_and_pair_inputs_match_rk_mesh():
    import trimesh
    tm = trimesh.creation.icosphere(subdivisions=2)
    cam = framing_camera((0, 0, 0), 1.0, (0.3, 0.4, 1.0), 64, 48)
    lights = [rk.PointLight((2, 3, 4), 1.0)]
    kw = dict(camera=cam, lights=lights, shading="gouraud", material=DEFAULT_MATERIAL)
    from_trimesh = rk.render(tm, **kw)
    from_mesh = rk.render(rk.Mesh(tm.vertices, tm.faces, normals=tm.vertex_normals), **kw)
    from_pair = rk.render((np.asarray(tm.vertices), np.asarray(tm.faces)), **kw)
    from_list = rk.render((tm.vertices.tolist(), tm.faces.tolist()), **kw)
    assert from_mesh.mask.sum() > 500
    for other in (from_trimesh, from_pair, from_list):
        np.testing.assert_array_equal(other.color, from_mesh.color)
        np.testing.assert_array_equal(other.face_id, from_mesh.face_id)


def test_from_trimesh_uses_held_normals_and_computes_missing_ones_itself(monkeypatch):
    """A trimesh holding no vertex normals gets rasterkern's own (trimesh's computation wants
    scipy, which rasterkern does not need); normals it holds, from a file or assigned, are
    taken as they are."""
    import trimesh
    from rasterkern.normals import vertex_normals
    tm = trimesh.creation.icosphere(subdivisions=1)

    def refuse(*args, **kwargs):
        raise AssertionError("trimesh was asked to compute the vertex normals")

    monkeypatch.setattr(trimesh.geometry, "weighted_vertex_normals", refuse)
    mesh = rk.Mesh.from_trimesh(tm)
    np.testing.assert_allclose(mesh.normals, vertex_normals(tm.vertices, tm.faces), rtol=0,
                               atol=1e-15)
    held = -np.asarray(mesh.normals)  # not what averaging gives: seen only if taken as held
    assigned = trimesh.Trimesh(tm.vertices, tm.faces, vertex_normals=held, process=False)
    np.testing.assert_allclose(rk.Mesh.from_trimesh(assigned).normals, held, rtol=0, atol=1e-15)
    loaded = trimesh.load(io.BytesIO(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 1 0\nvn 0 1 0\n"
                                     b"vn 0 1 0\nf 1//1 2//2 3//3\n"), file_type="obj",
                          process=False)
    np.testing.assert_array_equal(rk.Mesh.from_trimesh(loaded).normals, np.tile([0.0, 1.0, 0.0], (3, 1)))


def _tscene():
    import trimesh
    scene = trimesh.Scene()
    placements = {"ball": rk.transform_matrix(translate=(-0.9, 0.2, 0.0), scale=0.6),
                  "box": rk.transform_matrix(translate=(0.8, -0.1, -0.3), rotate=(30, 40, 0)),
                  "small": rk.transform_matrix(translate=(0.1, 0.9, 0.4), scale=0.3)}
    scene.add_geometry(trimesh.creation.icosphere(subdivisions=2), node_name="ball",
                       geom_name="sphere", transform=placements["ball"])
    scene.add_geometry(trimesh.creation.box(extents=(0.8, 0.8, 0.8)), node_name="box",
                       geom_name="cube", transform=placements["box"])
    # the same geometry instanced a second time, under another transform
    scene.graph.update(frame_to="small", frame_from=scene.graph.base_frame,
                       matrix=placements["small"], geometry="sphere")
    return scene, placements


def _reference_of(tscene, cam, lights, mode):
    """Reference objects built from each node's world transform, applied here in numpy."""
    objects = []
    for node in tscene.graph.nodes_geometry:
        m, geom = tscene.graph[node]
        g = tscene.geometry[geom]
        v = np.asarray(g.vertices) @ m[:3, :3].T + m[:3, 3]
        n = np.asarray(g.vertex_normals) @ np.linalg.inv(m[:3, :3])
        objects.append(rk.SceneObject(rk.Mesh(v, g.faces, normals=n), DEFAULT_MATERIAL, mode, name=node))
    return objects


@pytest.mark.parametrize("via_glb", [False, True], ids=["memory", "glb"])
def test_trimesh_scene_renders_objects_where_the_transforms_put_them(via_glb, tmp_path):
    import trimesh
    tscene, placements = _tscene()
    if via_glb:
        path = tmp_path / "scene.glb"
        tscene.export(str(path))
        tscene = trimesh.load(str(path))
        assert isinstance(tscene, trimesh.Scene) and len(tscene.graph.nodes_geometry) == 3
    cam = framing_camera((0, 0.2, 0), 1.6, (0.2, 0.3, 1.0), 96, 80)
    lights = [rk.PointLight((2, 3, 4), (1.0, 0.9, 0.8)), rk.DirectionalLight((0, -1, -1), 0.3)]
    frame = rk.render(tscene, camera=cam, lights=lights, material=DEFAULT_MATERIAL, shading="phong",
                      ambient=0.2)
    objects = _reference_of(tscene, cam, lights, "phong")
    ref = render_references(objects, cam, lights, 0.2)
    agreement = compare_frames(frame, ref, cam, what="trimesh scene")
    assert agreement.compared > 1000
    # each node's origin projects onto that node's own pixels
    sizes = np.cumsum([0] + [len(o.mesh.faces) for o in objects])
    for k, obj in enumerate(objects):
        origin = tscene.graph[obj.name][0][:3, 3]
        s, _ = project(cam, origin[None])
        x, y = s[0]
        fid = frame.face_id[int(y), int(x)]
        assert sizes[k] <= fid < sizes[k + 1], f"node {obj.name} not at its transform's origin"
    if not via_glb:
        for name, m in placements.items():
            np.testing.assert_allclose(tscene.graph[name][0], m)


# --------------------------------------------------------------------------- Renderer reuse
def _frames_to_render():
    big = icosphere_mesh(4)
    small = icosphere_mesh(1, radius=0.7)
    rng = np.random.default_rng(3)
    soup = rk.Mesh(rng.normal(size=(90, 3)), np.arange(90).reshape(-1, 3), normals=rng.normal(size=(90, 3)))
    persp = framing_camera((0, 0, 0), 1.2, (0.3, 0.4, 1.0), 80, 64)
    ortho = framing_camera((0, 0, 0), 1.2, (-0.5, 0.2, 1.0), 80, 64, ortho=True)
    lights = [rk.PointLight((2, 3, 4), (1.0, 0.8, 0.7)), rk.DirectionalLight((1, -1, -1), 0.3)]
    return [
        dict(scene=big, camera=persp, shading="phong", lights=lights),
        dict(scene=small, camera=ortho, shading="flat", lights=lights[:1]),
        dict(scene=soup, camera=persp, shading="gouraud", cull_backfaces=False, lights=lights),
        dict(scene=big, camera=ortho, shading="wireframe", wireframe="all"),
        dict(scene=small, camera=persp, shading="phong", interpolation="affine", lights=lights),
        dict(scene=big, camera=persp, shading="gouraud", lights=lights[1:], ambient=(0.1, 0.2, 0.3)),
    ]


def _assert_same(a, b, what):
    for part in ("color", "depth", "face_id"):
        x, y = getattr(a, part), getattr(b, part)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), f"{what}: {part} differs"


def test_renderer_reuse_equals_fresh_renders():
    renderer = rk.Renderer(80, 64)
    jobs = _frames_to_render()
    for rounds in range(2):                  # buffers grown, then reused at their largest
        for k, job in enumerate(jobs):
            kw = dict(job)
            reused = renderer.render(kw.pop("scene"), **kw).copy()
            fresh = rk.render(**job)
            _assert_same(reused, fresh, f"job {k} round {rounds}")
            assert reused.mask.sum() > 100


def test_a_reused_renderer_frames_each_scene_anew():
    """Without a camera or lights, a Renderer keeps the framing camera and lights it made for
    the last bounds: a scene moved (even its transform changed in place), grown or swapped
    gets its own, as a fresh Renderer would make them, and one given lights keeps them."""
    ball = rk.SceneObject(icosphere_mesh(2), rk.Material(), "phong")
    bead = rk.SceneObject(icosphere_mesh(1, radius=0.2), transform=rk.transform_matrix(
        translate=(2.6, 0.0, 0.0)))
    renderer = rk.Renderer(80, 64)
    frames = []
    for step in range(6):
        if step == 2:
            ball.transform[0, 3] = -0.5         # in place: the same array, other bounds
        if step == 3:
            ball.transform = rk.transform_matrix(scale=2.0)
        objects = [ball, bead] if step != 4 else [ball]
        lights = [rk.PointLight((0, 5, 5))] if step == 5 else None
        scene = rk.Scene(objects=objects, lights=lights)
        reused = renderer.render(scene).copy()
        _assert_same(reused, rk.Renderer(80, 64).render(scene), f"step {step}")
        frames.append(reused.color)
    assert np.array_equal(frames[0], frames[1])
    for a, b in zip(frames[1:], frames[2:]):
        assert not np.array_equal(a, b)


def test_both_ways_of_clearing_give_the_fresh_frame():
    """A reused Renderer clears what the last frame wrote inside the frame's first raster call,
    band by band, or in a pass of its own when there is no such call (nothing drawn, or
    wireframe with every edge and no fill). Frames of large and small objects in turn, those
    two, and a background change, equal fresh renders, and both ways are taken."""
    cam = framing_camera((0, 0, 0), 0.6, (0.2, 0.3, 1.0), 80, 64)   # the ball fills the frame
    ball = icosphere_mesh(3)
    bead = icosphere_mesh(2, radius=0.15)                              # ~5 % of it
    jobs = [dict(scene=ball, shading="phong"), dict(scene=bead, shading="gouraud"),
            dict(scene=ball, shading="flat"), dict(scene=rk.Scene(objects=[])),
            dict(scene=ball, shading="wireframe", wireframe="all"), dict(scene=bead, shading="auto"),
            dict(scene=ball, shading="auto"), dict(scene=bead, shading="wireframe"),
            dict(scene=ball, shading="gouraud")]
    renderer = rk.Renderer(80, 64)
    separate = 0
    for k, job in enumerate(jobs * 2):
        job = dict(job, camera=cam)
        if k >= len(jobs):                  # the second time round on another background
            job["scene"] = rk.Scene(objects=[rk.SceneObject(rk.as_mesh(job["scene"]))]
                                    if not isinstance(job["scene"], rk.Scene) else [],
                                    background=(0.2, 0.1, 0.3))
        kw = dict(job)
        scene = kw.pop("scene")
        reused = renderer.render(scene, **kw).copy()
        separate += reused.info["timings"]["clear"] > 0.0
        _assert_same(reused, rk.render(**job), f"frame {k}")
    assert 0 < separate < 2 * len(jobs), "both ways of clearing should have been taken"


def test_renderer_frames_share_buffers_until_copied():
    renderer = rk.Renderer(80, 64)
    a, b = _frames_to_render()[:2]
    first = renderer.render(a["scene"], a["camera"], shading=a["shading"], lights=a["lights"])
    kept = first.copy()
    early_ids = first.face_id  # a view, read while current
    renderer.render(b["scene"], b["camera"], shading=b["shading"], lights=b["lights"])
    assert not np.array_equal(early_ids, kept.face_id), "frame should share the renderer's buffers"
    # every array of the stale frame refuses to be read, read before or not
    for name in ("color", "depth", "face_id", "mask"):
        with pytest.raises(RuntimeError, match="reused by a later render"):
            getattr(first, name)
    with pytest.raises(RuntimeError, match="reused by a later render"):
        first.copy()
    assert "stale" in repr(first) and (first.width, first.height) == (80, 64)
    _assert_same(kept, rk.render(**a), "copied frame")


# ----------------------------------------------------------------------------- two threads
def test_two_python_threads_render_at_once_like_sequentially():
    jobs = _frames_to_render()
    expected = [rk.render(**job) for job in jobs]
    results = {0: [], 1: []}
    errors = []
    barrier = threading.Barrier(2)

    def worker(tid):
        try:
            renderer = rk.Renderer(80, 64)
            order = jobs if tid == 0 else jobs[::-1]
            barrier.wait()
            for rounds in range(3):
                for job in order:
                    kw = dict(job)
                    scene = kw.pop("scene")
                    kw.setdefault("threads", 1 + tid)
                    results[tid].append(renderer.render(scene, **kw).copy())
        except BaseException as exc:          # surfaced below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(t,)) for t in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    assert not errors, errors
    n = len(jobs)
    for tid in (0, 1):
        assert len(results[tid]) == 3 * n
        for i, frame in enumerate(results[tid]):
            k = i % n if tid == 0 else n - 1 - i % n
            _assert_same(frame, expected[k], f"thread {tid} frame {i} (job {k})")



def test_a_mesh_holds_read_only_copies_of_what_it_validated():
    """The kernels trust a Mesh's indices and values: they cannot be written after validation,
    and the caller's own arrays are neither shared nor frozen."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2]], dtype=np.int32)
    mesh = rk.Mesh(v, f)
    for name in ("vertices", "faces", "normals"):
        arr = getattr(mesh, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            arr[0, 0] = -1
    assert v.flags.writeable and f.flags.writeable
    assert not np.shares_memory(mesh.vertices, v) and not np.shares_memory(mesh.faces, f)
    # nor made writable again, nor replaced (an index put there reached the kernels unchecked
    # and crashed the process), also after a round trip through pickle
    import pickle
    for m in (mesh, pickle.loads(pickle.dumps(mesh))):
        for name in ("vertices", "faces", "normals"):
            with pytest.raises(ValueError, match="WRITEABLE"):
                getattr(m, name).flags.writeable = True
            with pytest.raises(AttributeError, match=f"Mesh.{name} cannot be changed.*new Mesh"):
                setattr(m, name, np.zeros((1, 3), np.int32))
        np.testing.assert_array_equal(m.faces, f)


@pytest.mark.parametrize("field, value, message", [
    ("transform", np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0.5, 1]]),
     "transform must be affine"),
    ("transform", np.diag([1.0, 0.0, 1.0, 1.0]), "transform is singular"),
    ("transform", np.eye(3), r"transform must be a 4x4 matrix, got shape \(3, 3\)"),
    ("transform", "eye", "transform"),
    ("shading", "toon", "shading must be one of"),
    ("material", None, "material must be an rk.Material"),
    ("mesh", "bunny.obj", "mesh"),
])
def test_a_scene_object_changed_after_it_was_made_is_checked_again(field, value, message):
    """SceneObject is a plain dataclass: obj.transform = ... (an animation loop's idiom) may
    come after its checks. A render checks every object again: a projective matrix drew as if
    it were the identity, other values failed deep in numpy."""
    obj = rk.SceneObject((V, F), name="thing")
    scene = rk.Scene([obj], lights=[], camera=rk.Camera(eye=(0.0, 0.0, 3.0), width=16, height=16))
    assert rk.render(scene).mask.any()
    setattr(obj, field, value)
    with pytest.raises((ValueError, TypeError), match=message):
        rk.render(scene)
    with pytest.raises((ValueError, TypeError), match=message):
        rk.Renderer(16, 16).render(scene)


def test_vertices_no_face_uses_do_not_move_the_framing():
    """Unreferenced vertices are not drawn (README): nor do they frame the camera or place the
    default lights (an OBJ's spare vertex far away left the mesh a dot)."""
    v = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2]])
    alone = rk.render(rk.Mesh(v, f))
    spare = rk.render(rk.Mesh(np.vstack([v, [[1000.0, 0.0, 0.0]]]), f))
    assert alone.mask.sum() > 10000
    np.testing.assert_array_equal(spare.color, alone.color)
    np.testing.assert_array_equal(spare.mask, alone.mask)


def test_lights_none_gives_the_default_lights_and_an_empty_list_none():
    """Scene(lights=[]) is ambient light only, as render(mesh, lights=[]) and a scene file's
    "lights": [] are; lights left out (None) are the two default lights; one light alone is
    taken as a list of one."""
    mesh = icosphere_mesh(2)
    cam = framing_camera((0, 0, 0), 1.0, (0.3, 0.4, 1.0), width=48, height=40)
    mat = rk.Material(ka=0.2, kd=0.7, ks=0.0)
    obj = rk.SceneObject(mesh, mat, "flat")
    ambient_only = rk.render(rk.Scene(objects=[obj], lights=[], camera=cam, ambient=1.0))
    assert ambient_only.mask.sum() > 300
    np.testing.assert_allclose(ambient_only.color[ambient_only.mask], 0.2, rtol=1e-6)
    assert np.array_equal(ambient_only.color, rk.render(mesh, camera=cam, lights=[], material=mat,
                                                        shading="flat").color)
    lit = rk.render(rk.Scene(objects=[obj], camera=cam, ambient=1.0))
    defaults = rk.render(rk.Scene(objects=[obj], camera=cam, ambient=1.0,
                                  lights=rk.scene.default_lights_for(mesh.bounds)))
    assert np.array_equal(lit.color, defaults.color) and lit.color.max() > 0.5
    one = rk.PointLight((2.0, 2.0, 3.0), 0.8)
    assert np.array_equal(rk.render(mesh, camera=cam, lights=one).color,
                          rk.render(mesh, camera=cam, lights=[one]).color)
    assert rk.Scene(objects=[obj], lights=one).lights == [one]
    with pytest.raises(TypeError, match="lights must be a list"):
        rk.render(mesh, camera=cam, lights=3.0)


@pytest.mark.parametrize("label, call, exc, words", [
    ("complex vertices", lambda: rk.Mesh(V.astype(complex) + 1j, F), ValueError,
     ["mesh vertices", "complex"]),
    ("string vertices", lambda: rk.Mesh(V.astype(str), F), ValueError, ["mesh vertices", "dtype"]),
    ("timedelta vertices", lambda: rk.Mesh(np.zeros(V.shape, "m8[s]"), F), ValueError,
     ["mesh vertices", "timedelta"]),
    ("complex normals", lambda: rk.Mesh(V, F, normals=N.astype(complex)), ValueError,
     ["mesh normals"]),
    ("cull_backfaces a string", lambda: rk.render((V, F), camera=CAM, cull_backfaces="no"),
     TypeError, ["cull_backfaces", "True or False"]),
    ("show_choice a number", lambda: rk.render((V, F), camera=CAM, show_choice=1), TypeError,
     ["show_choice"]),
])
def test_values_that_a_cast_would_change_are_refused(label, call, exc, words):
    with pytest.raises(exc) as info:
        call()
    for w in words:
        assert w in str(info.value), (label, str(info.value))


def test_supplied_zero_normals_take_the_computed_ones():
    """A zero normal has no direction: each is replaced by the angle-weighted one, so every
    algorithm lights the vertex as if no normal had been given for it."""
    zero = np.array(N, dtype=np.float64)
    zero[::3] = 0.0
    computed = rk.Mesh(V, F).normals
    got = rk.Mesh(V, F, normals=zero).normals
    np.testing.assert_array_equal(got[::3], computed[::3])
    np.testing.assert_allclose(got[1::3], N[1::3] / np.linalg.norm(N[1::3], axis=1)[:, None])
    cam = framing_camera((0, 0, 0), 1.0, (0.3, 0.4, 1.0), width=48, height=40)
    for mode in ("gouraud", "phong"):
        a = rk.render(rk.Mesh(V, F, normals=np.zeros_like(N)), camera=cam, shading=mode)
        b = rk.render(rk.Mesh(V, F), camera=cam, shading=mode)
        assert np.array_equal(a.color, b.color), mode


def test_normals_of_any_length_keep_their_direction():
    """A supplied normal is renormalised however long or short it is: lengths whose square
    overflows (1e200) or underflows (1e-170) in float64 kept no direction before."""
    n = np.array(N, dtype=np.float64)
    n[0] *= 1e200
    n[1] *= 1e-170
    n[2] *= -1e160
    got = rk.Mesh(V, F, normals=n).normals
    want = N / np.linalg.norm(N, axis=1)[:, None]
    np.testing.assert_allclose(got[:2], want[:2], rtol=1e-12)
    np.testing.assert_allclose(got[2], -want[2], rtol=1e-12)


def test_frames_pickle_and_deep_copy_as_frames_that_own_their_arrays():
    import copy
    import pickle
    mesh = icosphere_mesh(1)
    cam = framing_camera((0, 0, 0), 1.0, (0.3, 0.4, 1.0), width=24, height=20)
    owned = rk.render(mesh, camera=cam)
    renderer = rk.Renderer(24, 20)
    shared = renderer.render(mesh, camera=cam)
    for frame in (owned, shared):
        for twin in (pickle.loads(pickle.dumps(frame)), copy.deepcopy(frame)):
            for name in ("color", "depth", "face_id", "mask"):
                np.testing.assert_array_equal(getattr(twin, name), getattr(frame, name))
            assert twin.info == frame.info and twin.color.flags.writeable
    renderer.render(mesh, camera=cam)
    with pytest.raises(RuntimeError, match="reused by a later render"):
        pickle.dumps(shared)


def test_camera_for_takes_meshes_scenes_and_lists_as_their_bounds():
    import trimesh
    t = trimesh.creation.icosphere()
    ref = rk.camera_for(t.bounds, 64, 48)
    for given in (t, rk.as_mesh(t), rk.Scene([rk.SceneObject(t)]), t.bounds.tolist()):
        cam = rk.camera_for(given, 64, 48)
        assert (cam.eye, cam.target, cam.near, cam.far) == (ref.eye, ref.target, ref.near, ref.far)



def test_camera_for_frames_a_plan_view_from_straight_above():
    """Straight above (or below) the default up +Y is the view direction itself: −Z is up
    there, so a plan view has +X to the right and −Z at the top; an up given is used."""
    import trimesh
    def box(at):
        return rk.SceneObject(trimesh.creation.box(extents=(0.2, 0.2, 0.2)).apply_translation(at))
    # faces 0-11 at +X, 12-23 at -Z; the other two make the scene's centre the origin
    scene = rk.Scene([box((1, 0, 0)), box((0, 0, -1)), box((-1, 0, 0)), box((0, 0, 1))])
    for direction in ((0.0, 1.0, 0.0), (0.0, 5.0, 1e-9)):
        cam = rk.camera_for(scene, 64, 64, direction=direction)
        frame = rk.render(scene, cam)
        rows, cols = np.nonzero((frame.face_id >= 12) & (frame.face_id < 24))
        assert rows.size and rows.max() < 32 and abs(cols.mean() - 31.5) < 4   # top, centre
        rows, cols = np.nonzero((frame.face_id >= 0) & (frame.face_id < 12))
        assert cols.size and cols.min() > 32 and abs(rows.mean() - 31.5) < 4   # right, middle
    assert rk.camera_for(scene, 64, 64, direction=(0, -1, 0)).up == (0.0, 0.0, -1.0)
    assert rk.camera_for(scene, 64, 64, direction=(0, 1, 0), up=(1, 0, 0)).up == (1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="parallel"):
        rk.camera_for(scene, 64, 64, direction=(0, 0, 1), up=(0, 0, 2))


def test_a_transform_is_refused_as_singular_where_numpy_s_determinant_says_so():
    """The check of a transform, done on plain floats, refuses and accepts what the numpy
    version did (|det| of the 3x3 part below 1e-300 by LU): on random, rank-2, integer,
    diagonal and widely scaled matrices, and on the edges where cofactors round or underflow
    otherwise (an integer matrix singular exactly, det 1e-290 from entries 1e50 and 1e-170)."""
    from rasterkern.scene import check_matrix

    def accepted(m):
        try:
            check_matrix(m, "m")
            return True
        except ValueError:
            return False

    rng = np.random.default_rng(7)
    cases = [[[3, 1, -1], [-1, 2, -2], [-2, 1, -1]], np.diag([1e50, 1e-170, 1e-170]),
             np.diag([1e-100] * 3), np.diag([1e-101] * 3), np.diag([1e200, 1e200, 1e-200])]
    for _ in range(300):
        a = rng.normal(size=(3, 2))
        cases += [np.c_[a, a @ rng.normal(size=2)], rng.normal(size=(3, 3)) * 10.0 ** rng.integers(-120, 120),
                  np.diag(10.0 ** rng.integers(-150, 150, size=3)), rng.integers(-3, 4, size=(3, 3))]
    for a in cases:
        m = np.eye(4)
        m[:3, :3] = a
        with np.errstate(over="ignore"):
            singular = abs(np.linalg.det(m[:3, :3])) < 1e-300
        assert accepted(m) == (not singular), a


@pytest.mark.parametrize("shader", [None, "phong", "blinn_phong", "toon"])
@pytest.mark.parametrize("shading", ["gouraud", "phong"])
def test_a_built_in_shader_of_the_model_is_refused_where_the_model_is(shading, shader):
    """The built-in shaders that light a surface as the model does are held by its bound: a
    material and lights whose light leaves the float32 range are refused before rendering,
    as without the shader (shader="phong" drew holes in Gouraud and inf in Phong)."""
    lights = [rk.PointLight((0.0, 0.0, 5.0), 1e6)]
    with pytest.raises(ValueError, match="the reflected intensity can reach"):
        rk.render((V, F), camera=CAM, shading=shading, lights=lights,
                  material=rk.Material(kd=1e25, shader=shader))
    # a shader that does not light the surface (normals, depth) is not held by that bound
    obj = rk.SceneObject((V, F), rk.Material(kd=1e25, shader="normals"), shading)
    from rasterkern.render import _check_ranges, _world_box
    _check_ranges(obj, "o", _world_box(obj, "o"), CAM, lights, (1.0, 1.0, 1.0), True)


def test_camera_up_of_any_finite_length():
    """Up gives a direction only: lengths whose squares underflow or overflow float64 make
    the same camera as a unit one (they were refused as parallel to the view)."""
    unit = rk.Camera(eye=(0, 0, 3), target=(0, 0, 0), up=(0, 1, 0))
    for up in ((0.0, 1e-200, 0.0), (0.0, 1e200, 0.0), (1e-300, 1e-300, 0.0)):
        cam = rk.Camera(eye=(0, 0, 3), target=(0, 0, 0), up=up)
        np.testing.assert_allclose(cam.view_matrix, rk.Camera(eye=(0, 0, 3), target=(0, 0, 0),
                                   up=(up[0] / up[1], 1.0, 0.0)).view_matrix, atol=1e-15)
        assert cam.up == up
    np.testing.assert_allclose(rk.Camera(eye=(0, 0, 3), target=(0, 0, 0), up=(0, 1e200, 0)).view_matrix,
                               unit.view_matrix, atol=1e-15)
    with pytest.raises(ValueError, match="parallel"):
        rk.Camera(eye=(0, 0, 3), target=(0, 0, 0), up=(0.0, 1e-300, 1e-200))


def test_directional_light_direction_of_any_finite_length():
    for d in ((0.0, 0.0, -1e200), (0.0, 0.0, -1e-300), (0.0, 1e-300, -1e300)):
        np.testing.assert_array_equal(rk.DirectionalLight(d).direction, (0.0, 0.0, -1.0))
    np.testing.assert_allclose(rk.DirectionalLight((3e200, 0.0, -4e200)).direction, (0.6, 0.0, -0.8))


def test_zero_dimensional_arrays_are_taken_as_the_numbers_they_hold():
    """numpy's scalars come as 0-d arrays too (np.asarray(0.5), arr[()] of a 0-d array): as
    numbers, a material, light and scene take them as numpy does (they were refused as "must
    be a number" or "must have 3 components"), and hold plain floats."""
    mat = rk.Material(ka=np.array(0.2), kd=np.array(0.5, np.float32), shininess=np.array(20),
                      color=np.array(0.5))
    assert mat == rk.Material(ka=0.2, kd=float(np.float32(0.5)), shininess=20, color=0.5)
    light = rk.PointLight(position=(0, 0, 1), intensity=np.array(0.5))
    assert light.intensity == (0.5, 0.5, 0.5)
    assert all(type(x) is float for x in light.intensity + mat.color + mat.specular_color)
    scene = rk.Scene([], ambient=np.array(0.25), background=np.array(1))
    assert scene.ambient == (0.25,) * 3 and scene.background == (1.0,) * 3
    assert "np.float64" not in repr(mat) + repr(light) + repr(scene)
    for bad, exc, words in ((np.array(True), ValueError, "3 components"),
                            (np.array(np.nan), ValueError, "finite"),
                            (np.array(-1.0), ValueError, "negative"),
                            (np.array("a"), TypeError, "3 numbers")):
        with pytest.raises(exc, match=words):
            rk.PointLight(position=(0, 0, 1), intensity=bad)
    with pytest.raises(TypeError, match="must be a number"):
        rk.Material(ka=np.array([0.2]))
    cam = rk.Camera(width=np.array(64), height=np.array(48, np.uint16))
    assert (cam.width, cam.height) == (64, 48) and type(cam.width) is int
    assert rk.Renderer(np.array(32), 24).width == 32
    with pytest.raises(TypeError, match="must be an integer"):
        rk.Camera(width=np.array(64.0))


def test_a_scene_of_one_object_and_a_frame_built_by_hand():
    obj = rk.SceneObject((V, F))
    assert rk.Scene(objects=obj).objects == [obj]
    frame = rk.Frame(np.zeros((2, 3, 3), np.float32), np.full((2, 3), -1, np.int32))
    import pickle
    for copy in (frame.copy(), pickle.loads(pickle.dumps(frame))):
        assert copy.color.shape == (2, 3, 3) and not copy.mask.any()
        with pytest.raises(ValueError, match="without a depth"):
            copy.depth


def test_vertex_and_face_colours_are_named_as_unused():
    import trimesh
    for set_colour in (lambda m: setattr(m.visual, "vertex_colors", [255, 0, 0, 255]),
                       lambda m: setattr(m.visual, "face_colors", [255, 0, 0, 255])):
        box = trimesh.creation.box()
        set_colour(box)
        for call in (lambda: rk.as_mesh(box),
                     lambda: rk.render(box, rk.Camera(width=8, height=6), shading="flat")):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                call()
            ours = [w for w in caught if "colours are not used" in str(w.message)]
            assert ours and ours[0].filename == __file__, "shown at the caller's line"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rk.as_mesh(trimesh.creation.box())   # (no colours of its own: no warning)



def test_frames_and_outputs_refuse_what_they_cannot_take(tmp_path):
    from rasterkern.output import to_uint8
    with pytest.raises(TypeError, match="color must be a numpy array, got list"):
        rk.Frame([[[0.0, 0.0, 0.0]]], np.full((1, 1), -1, np.int32))
    with pytest.raises(TypeError, match="face_id must be a numpy array"):
        rk.Frame(np.zeros((1, 1, 3), np.float32), [[-1]])
    frame = rk.Frame(np.full((2, 2, 3), 0.5, np.float32), np.zeros((2, 2), np.int32))
    with pytest.raises(ValueError, match="is a folder"):
        frame.save(tmp_path)
    eight = np.full((1, 2, 3), 128, np.uint8)
    assert to_uint8(eight) is eight                       # already 8-bit: as it is
    assert to_uint8(frame.color)[0, 0, 0] == 128          # 0.5 * 255 + 0.5
    with pytest.raises(TypeError, match="float colour.*int64"):
        to_uint8(np.ones((1, 1, 3), np.int64))


def test_object_errors_name_the_object_as_frame_info_does():
    from rasterkern import shaders
    with pytest.raises(ValueError, match=r"object 'object1': a shader runs per pixel"):
        rk.render(rk.Scene([rk.SceneObject((V, F)), rk.SceneObject(
            (V, F), rk.Material(shader=shaders.toon), shading="flat")]), camera=CAM)
    with pytest.raises(ValueError, match=r"object \(unnamed\) transform"):
        rk.SceneObject((V, F), transform=np.zeros((4, 4)))
