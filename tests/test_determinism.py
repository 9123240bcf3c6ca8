"""Determinism: the same bytes (colour, depth, face ids) for NUMBA_NUM_THREADS=1 and =2, each in
its own process; and the depth test's tie rule (an exact tie keeps the earlier triangle)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import rasterkern as rk

from conftest import MESH_DIR

# Renders a fixed set of frames and saves them to an .npz (argv: output path, bunny path or "").
SCRIPT = textwrap.dedent('''
    import sys
    import numpy as np
    import numba
    import rasterkern as rk
    from rasterkern import primitives

    out, bunny_path, every_stage = sys.argv[1], sys.argv[2], sys.argv[3] == "every-stage"
    if every_stage:  # no stage left to one thread for being small: all of them run in parallel
        stages = sys.modules["rasterkern.render"].SERIAL_BELOW
        stages.update(dict.fromkeys(stages, 0))
    frames = {}

    def keep(name, frame):
        frames[name + ".color"] = frame.color
        frames[name + ".depth"] = frame.depth
        frames[name + ".face_id"] = frame.face_id
        frames[name + ".threads"] = np.array(frame.info["threads"])

    lights = [rk.PointLight((2.0, 3.0, 4.0), (1.0, 0.9, 0.8)),
              rk.DirectionalLight((-0.5, -1.0, -0.3), (0.2, 0.3, 0.4))]
    mat = rk.Material(ka=0.15, kd=0.55, ks=0.3, shininess=40.0, color=(0.9, 0.6, 0.4))

    meshes = {}
    t = primitives.icosphere(subdivisions=5)            # 20480 triangles
    meshes["ico"] = (rk.Mesh(t.vertices, t.faces, normals=t.normals),
                     rk.Camera(eye=(0.4, 0.6, 2.6), target=(0.0, 0.0, 0.0), fov_y=45.0,
                               width=320, height=240, near=0.5, far=10.0))
    if bunny_path:
        import trimesh
        bunny = rk.as_mesh(trimesh.load(bunny_path, process=False))
        c = bunny.bounds.mean(axis=0)
        r = float(np.linalg.norm(bunny.bounds[1] - bunny.bounds[0])) / 2
        meshes["bunny"] = (bunny, rk.Camera(eye=tuple(c + r * np.array([0.5, 0.4, 2.4])),
                                            target=tuple(c), fov_y=45.0, width=320, height=240,
                                            near=r * 0.5, far=r * 6))
    for name, (mesh, cam) in meshes.items():
        for mode in ("flat", "gouraud", "phong"):
            keep(f"{name}.{mode}", rk.render(mesh, camera=cam, lights=lights, material=mat,
                                             ambient=0.3, shading=mode))
        keep(f"{name}.phong.affine", rk.render(mesh, camera=cam, lights=lights, material=mat,
                                               shading="phong", interpolation="affine"))
        keep(f"{name}.gouraud.nocull", rk.render(mesh, camera=cam, lights=lights, material=mat,
                                                 shading="gouraud", cull_backfaces=False))
        for style in ("hidden", "all"):
            keep(f"{name}.wire.{style}", rk.render(mesh, camera=cam, lights=lights, material=mat,
                                                   shading="wireframe", wireframe=style))
        ortho = rk.OrthographicCamera(eye=cam.eye, target=cam.target, view_height=2.0 * float(
            np.linalg.norm(np.subtract(cam.eye, cam.target))) * 0.45, width=320, height=240,
            near=cam.near, far=cam.far)
        keep(f"{name}.phong.ortho", rk.render(mesh, camera=ortho, lights=lights, material=mat,
                                              shading="phong"))

    # near-plane crossing floor + coplanar overlapping triangles (exact depth ties) + a sphere
    pl = primitives.plane(size=20.0, segments=16, center=(0.0, -0.5, 0.0))
    floor = rk.Mesh(pl.vertices, pl.faces, normals=pl.normals)
    quad_v = np.array([[-1.0, -0.4, -1.0], [0.6, -0.4, -1.0], [0.6, 0.8, -1.0], [-1.0, 0.8, -1.0],
                       [-0.5, -0.2, -1.0], [1.2, -0.2, -1.0], [1.2, 1.0, -1.0], [-0.5, 1.0, -1.0]])
    quads = rk.Mesh(quad_v, [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]],
                    normals=np.tile([0.0, 0.0, 1.0], (8, 1)))
    ball = primitives.icosphere(subdivisions=3, radius=0.4, center=(0.5, 0.0, -2.0))
    scene = rk.Scene(objects=[
        rk.SceneObject(floor, mat, "gouraud"),
        rk.SceneObject(quads, mat, "flat"),
        rk.SceneObject(quads, rk.Material(color=(0.1, 0.9, 0.2)), "phong"),
        rk.SceneObject(rk.Mesh(ball.vertices, ball.faces, normals=ball.normals), mat, "phong"),
    ], lights=lights, ambient=0.2,
       camera=rk.Camera(eye=(0.0, 0.0, 2.0), target=(0.0, 0.0, -1.0), fov_y=60.0,
                        width=320, height=240, near=0.3, far=50.0))
    keep("scene", rk.render(scene))
    keep("scene.nocull", rk.render(scene, cull_backfaces=False))
    np.savez(out, **frames)
''')


# (NUMBA_NUM_THREADS, stages): the small frames here leave some stages to one thread
# (render.SERIAL_BELOW); "every-stage" runs all of them on both threads.
RUNS = ((1, ""), (2, ""), (2, "every-stage"))


def _run_all(tmp_path):
    bunny = MESH_DIR / "stanford-bunny.obj"
    procs = {}
    for n, stages in RUNS:
        env = dict(os.environ, NUMBA_NUM_THREADS=str(n))
        out = tmp_path / f"threads{n}{stages}.npz"
        procs[n, stages] = (out, subprocess.Popen(
            [sys.executable, "-c", SCRIPT, str(out), str(bunny) if bunny.is_file() else "", stages],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    results = {}
    for key, (out, proc) in procs.items():
        stdout, stderr = proc.communicate(timeout=900)
        assert proc.returncode == 0, f"NUMBA_NUM_THREADS={key[0]} {key[1]} failed:\n{stderr}"
        results[key] = dict(np.load(out))
    return results


@pytest.fixture(scope="module")
def thread_runs(tmp_path_factory):
    return _run_all(tmp_path_factory.mktemp("determinism"))


@pytest.mark.parametrize("stages", ["", "every-stage"])
def test_same_bytes_for_one_and_two_threads(thread_runs, stages):
    one, two = thread_runs[1, ""], thread_runs[2, stages]
    assert one.keys() == two.keys()
    names = sorted({k.rsplit(".", 1)[0] for k in one})
    assert len(names) >= 11
    for name in names:
        assert int(one[name + ".threads"]) == 1 and int(two[name + ".threads"]) == 2
        for part in ("color", "depth", "face_id"):
            a, b = one[f"{name}.{part}"], two[f"{name}.{part}"]
            assert a.dtype == b.dtype and a.shape == b.shape
            if a.tobytes() != b.tobytes():
                diff = np.argwhere(a != b) if part == "face_id" else np.argwhere(
                    ~((a == b) | (np.isnan(a) & np.isnan(b))))
                pytest.fail(f"{name}.{part}: {len(diff)} values differ between 1 and 2 threads, "
                            f"first at {diff[:3].tolist()}")
        assert (one[name + ".face_id"] >= 0).sum() > 1000, f"{name}: nearly empty frame"


def test_frames_are_not_trivial(thread_runs):
    """The scene frames really contain the cases they are meant to: the floor crossing the near
    plane reaches the bottom rows, and the coplanar quads overlap."""
    one = thread_runs[1, ""]
    fid = one["scene.face_id"]
    floor_faces = 2 * 16 * 16
    assert (fid[-1] >= 0).all() and (fid[-1] < floor_faces).all(), "floor must fill the bottom row"
    quad_ids = set(np.unique(fid[(fid >= floor_faces) & (fid < floor_faces + 8)]).tolist())
    assert quad_ids == {floor_faces + 0, floor_faces + 1, floor_faces + 2, floor_faces + 3}, (
        f"only the first object's quads may show where the two coplanar copies tie: {quad_ids}")


def test_threads_argument_gives_the_same_bytes():
    """In one process, Renderer.render(threads=1) and the default thread count agree."""
    from rasterkern import primitives
    t = primitives.icosphere(subdivisions=4)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    cam = rk.Camera(eye=(0.3, 0.5, 2.5), width=160, height=120)
    renderer = rk.Renderer(160, 120)
    for mode in ("flat", "gouraud", "phong", "wireframe"):
        a = renderer.render(mesh, cam, shading=mode, threads=1).copy()
        b = renderer.render(mesh, cam, shading=mode).copy()
        for part in ("color", "depth", "face_id"):
            assert getattr(a, part).tobytes() == getattr(b, part).tobytes(), f"{mode}.{part}"


# ------------------------------------------------------------------------------- tie rule
def _fronto_parallel_overlap(order):
    """Two overlapping CCW triangles in the plane z = -1, facing a perspective camera on the z
    axis: view depth is exactly 1 everywhere on both, so the depth keys tie bit for bit."""
    a = [[-0.8, -0.6, -1.0], [0.5, -0.6, -1.0], [-0.1, 0.7, -1.0]]
    b = [[-0.4, -0.7, -1.0], [0.8, -0.2, -1.0], [0.0, 0.6, -1.0]]
    tris = [a, b] if order == "ab" else [b, a]
    v = np.array(tris[0] + tris[1])
    return rk.Mesh(v, [[0, 1, 2], [3, 4, 5]], normals=np.tile([0.0, 0.0, 1.0], (6, 1)))


def _tie_camera(ortho=False, w=80, h=64):
    common = dict(eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), width=w,
                  height=h, near=0.1, far=10.0)
    return rk.OrthographicCamera(view_height=2.0, **common) if ortho else rk.Camera(fov_y=90.0, **common)


@pytest.mark.parametrize("ortho", [False, True], ids=["persp", "ortho"])
@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_exact_tie_keeps_the_earlier_triangle(mode, ortho):
    cam = _tie_camera(ortho)
    ab = rk.render(_fronto_parallel_overlap("ab"), camera=cam, shading=mode)
    ba = rk.render(_fronto_parallel_overlap("ba"), camera=cam, shading=mode)
    from conftest import project
    # pixels whose centres lie strictly inside both triangles (float64, from the projection)
    both = np.ones((cam.height, cam.width), dtype=bool)
    jj, ii = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    for tri in np.asarray(_fronto_parallel_overlap("ab").vertices).reshape(2, 3, 3):
        s, _ = project(cam, tri)
        inside = np.ones_like(both)
        for k in range(3):
            (x0, y0), (x1, y1) = s[k], s[(k + 1) % 3]
            inside &= (x1 - x0) * (ii - y0) - (y1 - y0) * (jj - x0) < -1e-6
        both &= inside
    assert both.sum() > 100
    assert (ab.face_id[both] == 0).all(), "an exact tie must keep the earlier triangle"
    assert (ba.face_id[both] == 0).all()
    if ortho:   # resolved as offset + scale * key: a few ulps
        np.testing.assert_allclose(ab.depth[both], 2.0, rtol=1e-6)
    else:       # 1 / (1/w) with w = 2 exactly
        np.testing.assert_array_equal(ab.depth[both], np.float32(2.0))


def test_exact_tie_across_objects_and_duplicate_faces():
    """The same slanted triangle submitted twice (bit-identical depth keys even though depth
    varies across it), and the same mesh as two objects of different colour: the first wins."""
    v = np.array([[-0.9, -0.7, -1.3], [0.8, -0.5, -0.6], [0.1, 0.8, -1.8]])
    n = np.tile([0.2, 0.1, 1.0], (3, 1))
    mesh = rk.Mesh(v, [[0, 1, 2], [0, 1, 2]], normals=n)
    cam = _tie_camera()
    frame = rk.render(mesh, camera=cam, shading="phong")
    assert frame.mask.sum() > 200
    assert set(np.unique(frame.face_id[frame.mask]).tolist()) == {0}
    single = rk.Mesh(v, [[0, 1, 2]], normals=n)
    red = rk.Material(ks=0.0, color=(1.0, 0.0, 0.0))
    blue = rk.Material(ks=0.0, color=(0.0, 0.0, 1.0))
    for first, second in ((red, blue), (blue, red)):
        scene = rk.Scene(objects=[rk.SceneObject(single, first, "gouraud"),
                                  rk.SceneObject(single, second, "gouraud")],
                         lights=[rk.PointLight((0.0, 0.0, 3.0), 1.0)], ambient=0.2, camera=cam)
        f = rk.render(scene)
        assert set(np.unique(f.face_id[f.mask]).tolist()) == {0}
        want = 0 if first is red else 2
        other = 2 - want
        assert (f.color[f.mask][:, want] > 0).all() and (f.color[f.mask][:, other] == 0).all()
