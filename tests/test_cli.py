"""`rasterkern render`: the built-in scene, a TOML scene with a mesh file relative to the scene
and a primitive, output formats, and bad input — one `rasterkern: error:` line naming the key
or file, exit status 2, no traceback (unless --debug)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import rasterkern as rk
from rasterkern.cli import main as cli_main

from conftest import project


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "rasterkern", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def read_png(path):
    import imageio.v3 as iio
    with open(path, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    return iio.imread(path)


# An octahedron, counter-clockwise seen from outside (written by hand: no shared files needed).
OCTAHEDRON_OBJ = textwrap.dedent("""\
    v 1 0 0
    v -1 0 0
    v 0 1 0
    v 0 -1 0
    v 0 0 1
    v 0 0 -1
    f 1 3 5
    f 3 2 5
    f 2 4 5
    f 4 1 5
    f 3 1 6
    f 2 3 6
    f 4 2 6
    f 1 4 6
    """)

CAMERA = """
[camera]
eye = [0.0, 0.5, 4.0]
target = [0.0, 0.0, 0.0]
fov_y = 40.0
width = 64
height = 48
near = 0.5
far = 20.0
"""

LIGHTS = """
[[lights]]
type = "point"
position = [2.0, 3.0, 4.0]
intensity = [1.0, 0.9, 0.8]

[[lights]]
type = "directional"
direction = [-0.3, -0.5, -1.0]
intensity = 0.3
"""

OBJECTS = """
[[objects]]
name = "oct"
mesh = "meshes/oct.obj"
shading = "flat"
transform = { translate = [-0.9, 0.0, 0.0], scale = 0.6 }
material = { ka = 0.2, kd = 0.7, ks = 0.1, shininess = 8.0, color = [0.9, 0.3, 0.2] }

[[objects]]
name = "ball"
primitive = "icosphere"
params = { subdivisions = 2, radius = 0.6, center = [0.9, 0.0, 0.0] }
shading = "phong"
material = { ka = 0.1, kd = 0.5, ks = 0.4, shininess = 40.0, color = [0.2, 0.5, 0.9] }
"""


def write_scene(folder, text=None, *, top="ambient = [0.2, 0.2, 0.25]\n", camera=CAMERA,
                lights=LIGHTS, objects=OBJECTS, name="scene.toml"):
    (folder / "meshes").mkdir(exist_ok=True)
    (folder / "meshes" / "oct.obj").write_text(OCTAHEDRON_OBJ)
    path = folder / name
    path.write_text(text if text is not None else top + camera + lights + objects)
    return path


# ------------------------------------------------------------------------------- rendering
def test_default_scene_renders_a_png(tmp_path):
    out = tmp_path / "default.png"
    res = run_cli("render", "-o", out, "--size", "80x60")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    img = read_png(out)
    assert img.shape == (60, 80, 3) and img.dtype == np.uint8
    # the built-in scene has a background colour, a matte floor and a glossy object
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50, "image looks empty"
    assert str(out) in res.stdout


def test_toml_scene_mesh_relative_to_the_file_and_a_primitive(tmp_path):
    scene_dir = tmp_path / "scenes"
    scene_dir.mkdir()
    path = write_scene(scene_dir)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res_png = run_cli("render", path, "-o", tmp_path / "s.png", cwd=elsewhere)
    assert res_png.returncode == 0, res_png.stderr
    res_npy = run_cli("render", path, "-o", tmp_path / "s.npy", cwd=elsewhere)
    assert res_npy.returncode == 0, res_npy.stderr
    color = np.load(tmp_path / "s.npy")
    assert color.dtype == np.float32 and color.shape == (48, 64, 3)
    png = read_png(tmp_path / "s.png")
    np.testing.assert_array_equal(png, (np.clip(color, 0, 1) * 255 + 0.5).astype(np.uint8))
    # the file's scene, loaded through the API, is the same frame
    scene = rk.load_scene(path)
    assert [o.name for o in scene.objects] == ["oct", "ball"]
    frame = rk.render(scene)
    np.testing.assert_array_equal(frame.color, color)
    # each object is where its transform / parameters put it
    (oct_px, ball_px), _ = project(scene.camera, np.array([[-0.9, 0.0, 0.0], [0.9, 0.0, 0.0]]))
    n_oct = len(scene.objects[0].mesh.faces)
    assert 0 <= frame.face_id[int(oct_px[1]), int(oct_px[0])] < n_oct
    assert frame.face_id[int(ball_px[1]), int(ball_px[0])] >= n_oct
    assert np.allclose(frame.color[int(oct_px[1]), int(oct_px[0])][1:] / frame.color[
        int(oct_px[1]), int(oct_px[0])][0], (0.3 / 0.9, 0.2 / 0.9), atol=0.05), "flat red octahedron"


def test_a_mesh_file_renders_as_a_scene_of_that_mesh(tmp_path, capsys):
    """``rasterkern render mesh.obj``: the mesh, Phong, default material, lights and camera —
    the same frame as the API's render of the loaded mesh with those defaults."""
    write_scene(tmp_path)
    mesh_path = tmp_path / "meshes" / "oct.obj"
    out = tmp_path / "oct.npy"
    assert cli_main(["render", str(mesh_path), "--size", "64x48", "-o", str(out)]) == 0
    color = np.load(out)
    assert color.shape == (48, 64, 3)
    scene = rk.load_scene(mesh_path)
    assert len(scene.objects) == 1 and scene.objects[0].shading == "phong"
    assert len(scene.objects[0].mesh.faces) == 8
    scene.camera = scene.camera.with_size(64, 48)
    frame = rk.render(scene)
    np.testing.assert_array_equal(frame.color, color)
    assert frame.mask.sum() > 100, "the octahedron is framed by the default camera"
    # a broken mesh file still gives one line naming it
    bad = tmp_path / "bad.obj"
    bad.write_bytes(b"\x00\x01 this is not a mesh \xff\n")
    capsys.readouterr()
    assert cli_main(["render", str(bad), "-o", str(tmp_path / "bad.png")]) == 2
    _one_error_line(capsys.readouterr().err, ["bad.obj"])
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("script, args, named", [
    ("auto_study.py", ["--skip", "analytc,meshes"], "unknown part 'analytc'"),
    ("auto_study.py", ["--rounds", "0"], "--rounds"),
    ("auto_study.py", ["--tau", "-1"], "--tau"),
    ("shader_costs.py", ["--skip", "perpixel"], "unknown part 'perpixel'"),
    ("shader_costs.py", ["--size", "0"], "--size"),
    ("shader_costs.py", ["--size", "40000"], "--size"),
    ("auto_study.py", ["--size", "20000"], "at most 16384"),
])
def test_the_bench_scripts_refuse_what_they_cannot_measure(script, args, named):
    """A misspelt part to skip ran the whole study (minutes) and exited 0; zero rounds printed
    nan; a size of 0 or a negative tau ended in a traceback."""
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(repo / "bench" / script), *args], capture_output=True,
                          text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(repo)))
    assert proc.returncode == 2, proc.stderr
    assert named in proc.stderr.splitlines()[-1] and "Traceback" not in proc.stderr


def test_an_image_too_large_for_memory_is_one_line(tmp_path, capsys, monkeypatch):
    """A size within the limits that this machine cannot hold (numpy's MemoryError when the
    frame buffer is allocated) is one line and exit status 1, not a traceback."""
    from rasterkern import framebuffer

    def no_room(self, width, height):
        raise MemoryError(f"Unable to allocate 2.86 GiB for an array with shape ({height}, "
                          f"{width}, 3) and data type float32")
    monkeypatch.setattr(framebuffer.Framebuffer, "__init__", no_room)
    capsys.readouterr()
    assert cli_main(["render", "--size", "16000x16000", "-o", str(tmp_path / "big.png")]) == 1
    _one_error_line(capsys.readouterr().err, ["out of memory", "2.86 GiB", "16000, 16000"])
    assert not (tmp_path / "big.png").exists()


def test_mesh_formats_render_alike(tmp_path):
    """The same mesh as OBJ, PLY, OFF, GLB and STL gives the same smooth Phong frame (STL keeps
    each triangle's corners apart: they are joined on loading; the GLB holds normals, since
    glTF's are flat without them)."""
    import trimesh
    ball = trimesh.creation.icosphere(subdivisions=2)
    frames = {}
    for ext in ("obj", "ply", "off", "glb", "stl"):
        path = tmp_path / f"ball.{ext}"
        ball.export(path, **({"include_normals": True} if ext == "glb" else {}))
        scene = rk.load_scene(path)
        assert len(scene.objects[0].mesh.vertices) == len(ball.vertices), ext
        scene.camera = scene.camera.with_size(48, 40)
        frames[ext] = rk.render(scene, shading="phong").color
    for ext, color in frames.items():
        np.testing.assert_allclose(color, frames["obj"], atol=2e-5, err_msg=ext)


def test_cli_options_shading_size_and_formats(tmp_path):
    path = write_scene(tmp_path)
    out = tmp_path / "wire.npy"
    assert cli_main(["render", str(path), "-o", str(out), "--shading", "wireframe",
                     "--size", "40x30", "--wireframe", "all", "--interpolation", "affine"]) == 0
    color = np.load(out)
    assert color.shape == (30, 40, 3)
    lines = color.any(axis=2)
    assert 0.02 < lines.mean() < 0.5, "a wireframe covers some, not most, pixels"
    out_bmp = tmp_path / "s.bmp"
    assert cli_main(["render", str(path), "-o", str(out_bmp), "--no-cull"]) == 0
    import imageio.v3 as iio
    assert iio.imread(out_bmp).shape == (48, 64, 3)


def test_threads_option_sets_the_kernel_threads(tmp_path, capsys):
    path = write_scene(tmp_path)
    for n in (1, 2):
        assert cli_main(["render", str(path), "-o", str(tmp_path / f"t{n}.npy"), "--threads", str(n),
                         "--stats"]) == 0
        assert f"{n} threads" in capsys.readouterr().err
    np.testing.assert_array_equal(np.load(tmp_path / "t1.npy"), np.load(tmp_path / "t2.npy"))


def test_a_camera_without_an_eye_frames_the_scene_at_its_field_of_view(tmp_path):
    """[camera] giving only fov_y: the eye is placed to frame the scene at that field of view
    (it was placed for 40 degrees, and at 10 the object overflowed the image): the object is
    whole in the image and no speck."""
    for fov in (10.0, 40.0, 90.0):
        path = tmp_path / f"fov{int(fov)}.toml"
        path.write_text(f"[camera]\nfov_y = {fov}\nwidth = 64\nheight = 48\n"
                        "[[objects]]\nprimitive = \"icosphere\"\n")
        mask = rk.render(rk.load_scene(path)).mask
        border = mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()
        rows = np.nonzero(mask.any(axis=1))[0]
        assert not border and rows.size >= 0.25 * mask.shape[0], (fov, rows.size)


def test_an_orthographic_camera_without_a_view_height_frames_the_scene(tmp_path):
    """[camera] type = "orthographic" without view_height: the view is sized to the scene (it
    was 2 units: a sphere of radius 50 filled the image, one of 0.01 was not drawn at all)."""
    covered = []
    for scale in (0.01, 1.0, 50.0):
        path = tmp_path / "ortho.toml"
        path.write_text("[camera]\ntype = \"orthographic\"\nwidth = 64\nheight = 48\n"
                        f"[[objects]]\nprimitive = \"icosphere\"\ntransform = {{ scale = {scale} }}\n")
        scene = rk.load_scene(path)
        radius = float(np.linalg.norm(scene.bounds[1] - scene.bounds[0])) / 2.0
        assert scene.camera.view_height == pytest.approx(2.1 * radius)
        covered.append(int(rk.render(scene).mask.sum()))
    assert covered[0] == covered[1] == covered[2] and 300 < covered[0] < 64 * 48 // 2, covered


def _clear_of_the_border(mask) -> bool:
    return not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


@pytest.mark.parametrize("camera", ["", "[camera]\nfov_y = 30.0\n", "[camera]\ntype = \"orthographic\"\n"])
def test_a_framed_camera_frames_portrait_and_landscape_sizes(tmp_path, camera):
    """A camera the scene file leaves to be framed, rendered at --size: the scene is framed for
    that size. It was framed for 640x480 (vertically only) and then resized, and a portrait
    image cut the object at both sides."""
    path = tmp_path / "s.toml"
    path.write_text(camera + "[[objects]]\nprimitive = \"torus\"\n")
    for w, h in ((24, 80), (80, 24), (48, 48)):
        out = tmp_path / f"o{w}x{h}.npy"
        assert cli_main(["render", str(path), "-o", str(out), "--size", f"{w}x{h}"]) == 0
        mask = np.load(out).sum(axis=-1) > 0
        assert mask.shape == (h, w) and _clear_of_the_border(mask), (w, h)
        # (and not a speck: the narrower side is mostly covered)
        extent = np.nonzero(mask.any(axis=0 if w < h else 1))[0]
        assert extent.size >= 0.6 * min(w, h), (w, h, extent.size)


def test_a_camera_given_an_eye_without_near_or_far_sees_the_whole_scene(tmp_path):
    """[camera] with an eye 4000 units from a sphere of radius 1000, no near or far: the
    planes are fitted around the scene (they were 0.1 and 100: nothing was drawn)."""
    path = tmp_path / "mm.toml"
    path.write_text("[camera]\neye = [0, 0, 4000]\nwidth = 40\nheight = 30\n"
                    "[[objects]]\nprimitive = \"icosphere\"\nparams = { radius = 1000 }\n")
    scene = rk.load_scene(path)
    assert scene.camera.near < 3000 and scene.camera.far > 5000
    frame = rk.render(scene)
    assert frame.mask.sum() > 100 and _clear_of_the_border(frame.mask)
    np.testing.assert_allclose(frame.depth[frame.mask].min(), 3000.0, rtol=0.02)


# ------------------------------------------------------------------------------ bad input
_MATRIX = "transform = {{ matrix = {} }}"
BAD_SCENES = {
    "unknown top key": (dict(top="ambient = 0.2\ncolour = 1\n"), ["colour", "unknown key"]),
    "boolean ambient": (dict(top="ambient = [true, false, true]\n"), ["ambient", "3 numbers"]),
    "boolean background": (dict(top="background = [true, 0, 0]\n"), ["background", "3 numbers"]),
    "text in a matrix": (dict(objects=OBJECTS.replace(
        "transform = { translate = [-0.9, 0.0, 0.0], scale = 0.6 }",
        _MATRIX.format('[["1", 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]'))),
        ["objects[0].transform.matrix", "4 rows of 4 numbers"]),
    "projective matrix": (dict(objects=OBJECTS.replace(
        "transform = { translate = [-0.9, 0.0, 0.0], scale = 0.6 }",
        _MATRIX.format("[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0.5, 1]]"))),
        ["objects[0].transform.matrix", "affine"]),
    "unknown camera key": (dict(camera=CAMERA + "fov = 40.0\n"), ["camera.fov", "unknown key"]),
    "unknown material key": (dict(objects=OBJECTS.replace("ka = 0.2,", "shine = 3.0, ka = 0.2,")),
                             ["objects[0].material.shine"]),
    "wrong type intensity": (dict(lights=LIGHTS.replace("intensity = 0.3", 'intensity = "bright"')),
                             ["lights[1].intensity", "bright"]),
    "wrong type width": (dict(camera=CAMERA.replace("width = 64", "width = 64.5")), ["camera.width", "64.5"]),
    "wrong type eye": (dict(camera=CAMERA.replace("eye = [0.0, 0.5, 4.0]", "eye = [0.0, 0.5]")), ["camera.eye"]),
    "negative ks": (dict(objects=OBJECTS.replace("ks = 0.1", "ks = -0.5")),
                    ["objects[0].material.ks:", "-0.5"]),
    "fov out of range": (dict(camera=CAMERA.replace("fov_y = 40.0", "fov_y = 200.0")), ["camera.fov_y:", "200"]),
    "far before near": (dict(camera=CAMERA.replace("far = 20.0", "far = 0.1")), ["camera", "far"]),
    "zero width": (dict(camera=CAMERA.replace("width = 64", "width = 0")), ["camera", "width", "0"]),
    "absurd size": (dict(camera=CAMERA.replace("width = 64", "width = 100000")), ["camera", "too large"]),
    "eye equals target": (dict(camera=CAMERA.replace("eye = [0.0, 0.5, 4.0]", "eye = [0.0, 0.0, 0.0]")),
                          ["camera", "same point"]),
    "subdivisions out of range": (dict(objects=OBJECTS.replace("subdivisions = 2", "subdivisions = 99")),
                                  ["objects[1]", "subdivisions", "99"]),
    "unknown primitive": (dict(objects=OBJECTS.replace('"icosphere"', '"dodecahedron"')),
                          ["objects[1]", "dodecahedron"]),
    "missing mesh file": (dict(objects=OBJECTS.replace("meshes/oct.obj", "meshes/missing.obj")),
                          ["objects[0].mesh", "missing.obj"]),
    "unknown shading": (dict(objects=OBJECTS.replace('shading = "flat"', 'shading = "toon"')),
                        ["objects[0].shading", "toon"]),
    "negative ambient": (dict(top="ambient = -1.0\n"), ["ambient", "-1"]),
    "unknown light type": (dict(lights=LIGHTS.replace('type = "point"', 'type = "spot"')), ["lights[0].type", "spot"]),
    "zero scale": (dict(objects=OBJECTS.replace("scale = 0.6", "scale = 0.0")), ["objects[0].transform", "scale"]),
    "no objects": (dict(objects=""), ["objects"]),
    "empty objects list": (dict(top="objects = []\n", objects=""), ["objects", "at least one"]),
    "mesh and primitive": (dict(objects=OBJECTS.replace('primitive = "icosphere"',
                                                        'primitive = "icosphere"\nmesh = "meshes/oct.obj"')),
                           ["objects[1]", "mesh", "primitive"]),
    "invalid toml": (dict(text="ambient = [0.2,\n[camera\n"), ["scene.toml", "not valid TOML"]),
    "primitive beyond the float32 range": (dict(objects=OBJECTS.replace("radius = 0.6", "radius = 1e300")),
                                           ["objects[1].primitive", "reaches 1e+300", "±1e+30"]),
    "mesh that is a folder": (dict(objects=OBJECTS.replace('mesh = "meshes/oct.obj"', 'mesh = "meshes"')),
                              ["objects[0].mesh", "is a folder, not a mesh file"]),
    "crease angle out of range": (dict(objects=OBJECTS.replace('shading = "flat"', 'shading = "flat"\ncrease_angle = 200')),
                                  ["objects[0].crease_angle", "200"]),
    "object placed beyond float32": (dict(objects=OBJECTS.replace("translate = [-0.9, 0.0, 0.0]",
                                                                  "translate = [-1e35, 0.0, 0.0]")),
                                     ["objects[0].transform", "1e+35", "±1e+30"]),
    "scene too small to frame": (dict(camera="", objects='[[objects]]\nprimitive = "icosphere"\n'
                                                         'params = { radius = 1e-40 }\n'),
                                 ["scene.toml: ", "too small to frame"]),
    "shader with flat shading": (dict(objects=OBJECTS.replace('shading = "flat"', 'shading = "flat"\n'
                                                              'material = { shader = "toon" }')
                                      .replace('material = { ka = 0.2, kd = 0.7, ks = 0.1, shininess = 8.0, '
                                               'color = [0.9, 0.3, 0.2] }\n', '', 1)),
                                 ["objects[0].shading", "'flat'"]),
    "nested too deeply": (dict(text="ambient = " + "[" * 2000 + "]" * 2000 + "\n"),
                          ["scene.toml", "not valid TOML", "nested too deeply"]),
    # named by file and key (they were named by neither, or with an overflow warning first)
    "absurd size of a framing camera": (dict(camera="[camera]\nwidth = 100000000000\nheight = 48\n"),
                                        ["scene.toml: camera:", "too large"]),
    "eye beyond the float32 range": (dict(camera=CAMERA.replace("eye = [0.0, 0.5, 4.0]", "eye = [1e300, 0.5, 4.0]")),
                                     ["camera.eye", "±1e+30"]),
    "light beyond the float32 range": (dict(objects=OBJECTS.replace("kd = 0.7", "kd = 1e30")),
                                       ["objects[0].material", "can reach"]),
    "view height beyond the float32 range": (dict(camera='[camera]\ntype = "orthographic"\n'
                                                         'view_height = 1e300\n'), ["camera.view_height"]),
    "primitive centre beyond float64": (dict(objects=OBJECTS.replace("center = [0.9, 0.0, 0.0]", "center = [1e300, 0.0, 0.0]")),
                                        ["objects[1].primitive", "reaches"]),
}


def _one_error_line(err, needles):
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line, got:\n{err}"
    assert lines[0].startswith("rasterkern: error:"), lines[0]
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not named in: {lines[0]}"
    assert "Traceback" not in err


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_file_gives_one_line(case, tmp_path, capsys):
    kwargs, needles = BAD_SCENES[case]
    path = write_scene(tmp_path, **kwargs)
    out = tmp_path / "out.png"
    code = cli_main(["render", str(path), "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    _one_error_line(captured.err, needles)
    assert not out.exists(), "no image may be written for a bad scene"


def test_a_warning_is_one_line(tmp_path, capsys):
    """A mesh file with vertex colours (which rasterkern does not use) renders, with one line
    saying so, as the command line gives its errors (not Python's two, naming the script)."""
    import trimesh
    mesh = trimesh.creation.icosphere(subdivisions=1)
    mesh.visual.vertex_colors = np.tile([255, 0, 0, 255], (len(mesh.vertices), 1))
    mesh.export(tmp_path / "red.ply")
    out = tmp_path / "out.png"
    assert cli_main(["render", str(tmp_path / "red.ply"), "--size", "24x16", "-o", str(out)]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("rasterkern: warning: "), lines
    assert "vertex colours are not used" in lines[0]
    assert out.is_file()


def test_a_scene_file_that_is_not_text_names_the_file(tmp_path, capsys):
    path = tmp_path / "binary.toml"
    path.write_bytes(bytes(range(256)) * 8)
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, ["binary.toml", "not valid TOML", "UTF-8"])


def test_a_mesh_reader_without_its_module_says_so(tmp_path, capsys):
    import importlib.util
    if importlib.util.find_spec("collada") is not None:
        pytest.skip("pycollada is installed: trimesh reads .dae")
    path = tmp_path / "scene.dae"
    path.write_text('<?xml version="1.0"?><COLLADA></COLLADA>')
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, ["scene.dae", "needs a module that is not installed",
                                              "pycollada"])


def test_unreadable_mesh_file_names_the_file(tmp_path, capsys):
    path = write_scene(tmp_path)
    (tmp_path / "meshes" / "oct.obj").write_bytes(b"\x00\x01 this is not a mesh \xff\n")
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, ["oct.obj"])



@pytest.mark.parametrize("name,data,needles", [
    ("empty.glb", b"", ["empty.glb", "the file is empty"]),
    ("empty.stl", b"", ["empty.stl", "the file is empty"]),
    ("cut.off", b"OFF\n3 1 0\n0 0 0\n1 0\n", ["cut.off", "damaged, or not a valid OFF file"]),
    ("points.xyz", b"v 0 0 0\n", ["points.xyz", "not valid TOML", "a mesh file must end in .obj"]),
])
def test_an_empty_or_damaged_mesh_file_is_named_as_such(name, data, needles, tmp_path, capsys):
    path = tmp_path / name
    path.write_bytes(data)
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, needles)


@pytest.mark.parametrize("name,data,needles", [
    ("lines.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nl 2 3\n",
     ["lines.obj", "holds no triangles", "lines and two-corner faces are not drawn"]),
    ("points.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n"
                   b"property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n",
     ["points.ply", "holds no triangles"]),
])
def test_a_mesh_file_without_triangles_says_so(name, data, needles, tmp_path, capsys):
    path = tmp_path / name
    path.write_bytes(data)
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, needles)


def test_a_gltf_whose_buffer_file_is_missing_names_that_file(tmp_path, capsys):
    import trimesh
    trimesh.creation.box().export(str(tmp_path / "box.gltf"))
    buffers = sorted(tmp_path.glob("*.bin"))
    assert buffers
    buffers[0].unlink()
    assert cli_main(["render", str(tmp_path / "box.gltf"), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, ["box.gltf", "a file it refers to is missing",
                                              buffers[0].name])


def test_a_mesh_format_trimesh_does_not_read_is_named_so(tmp_path, capsys):
    (tmp_path / "notes.md").write_text("# not a mesh\n")
    (tmp_path / "scene.toml").write_text('[[objects]]\nmesh = "notes.md"\n')
    assert cli_main(["render", str(tmp_path / "scene.toml"), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    _one_error_line(err, ["notes.md", "not a mesh format trimesh reads", ".obj"])
    assert "damaged" not in err


def test_a_gltf_that_does_not_parse_is_not_said_to_miss_a_file(tmp_path, capsys):
    path = tmp_path / "cut.gltf"
    path.write_text('{"asset": {"version": "2.0"},')
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    _one_error_line(err, ["cut.gltf", "damaged, or not a valid GLTF file"])
    assert "missing" not in err


def test_gltf_nodes_scaled_to_zero_are_hidden_and_instances_share_a_mesh(tmp_path, capsys):
    """Scale 0 is how glTF files hide a node: the others are drawn (the file was refused as
    "transform is singular"). Nodes that share a geometry share one Mesh."""
    import imageio.v3 as iio
    import trimesh
    from rasterkern import scenefile
    box = trimesh.creation.box()
    tscene = trimesh.Scene()
    tscene.add_geometry(box, node_name="shown", geom_name="box")
    tscene.graph.update(frame_to="again", frame_from=tscene.graph.base_frame, geometry="box",
                        matrix=trimesh.transformations.translation_matrix((3, 0, 0)))
    shown = tmp_path / "shown.glb"
    tscene.export(str(shown))
    tscene.graph.update(frame_to="hidden", frame_from=tscene.graph.base_frame, geometry="box",
                        matrix=np.diag([0.0, 0.0, 0.0, 1.0]))
    path = tmp_path / "hidden.glb"
    tscene.export(str(path))
    frames = []
    for p in (path, shown):
        assert cli_main(["render", str(p), "--size", "64x48", "-o", str(tmp_path / f"{p.stem}.png")]) == 0
        frames.append(iio.imread(tmp_path / f"{p.stem}.png"))
    np.testing.assert_array_equal(frames[0], frames[1])
    parts = scenefile._load_meshes(scenefile._Context(str(path), tmp_path), path, "mesh", None)
    assert len(parts) == 2 and parts[0][0] is parts[1][0]
    scene = rk.Scene.from_trimesh_scene(tscene)
    assert sorted(o.name for o in scene.objects) == ["again", "shown"]
    assert scene.objects[0].mesh is scene.objects[1].mesh


def test_a_gltf_primitive_without_normals_is_flat_as_the_format_says():
    """glTF 2.0: "when normals are not specified, client implementations MUST calculate flat
    normals" (they were averaged at the corners, as for formats that say nothing); one with
    normals keeps them, and a crease angle the scene file gives is used."""
    import tempfile

    import trimesh
    from rasterkern import scenefile
    sphere = trimesh.creation.icosphere(1)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        sphere.export(str(folder / "bare.glb"), include_normals=False)
        sphere.export(str(folder / "normals.glb"), include_normals=True)

        def loaded(name, crease=None):
            ctx = scenefile._Context(name, folder)
            return scenefile._load_meshes(ctx, folder / name, "mesh", crease)[0][0]

        bare, held, smooth = loaded("bare.glb"), loaded("normals.glb"), loaded("bare.glb", 60.0)
    corner_normals = bare.normals[bare.faces]
    np.testing.assert_allclose(corner_normals, np.repeat(bare.face_normals[:, None], 3, axis=1),
                               atol=1e-6)
    radial = held.vertices / np.linalg.norm(held.vertices, axis=1, keepdims=True)
    np.testing.assert_allclose(held.normals, radial, atol=0.05)   # (the file's: smooth)
    assert len(smooth.vertices) == len(sphere.vertices)      # (60°: every edge smooth)


def test_a_not_finite_stl_corner_is_one_line(tmp_path, capsys):
    import trimesh
    tri = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    path = tmp_path / "nan.stl"
    tri.export(str(path))
    data = bytearray(path.read_bytes())
    data[84 + 12:84 + 16] = np.float32(np.nan).tobytes()   # the first corner's x
    path.write_bytes(bytes(data))
    assert cli_main(["render", str(path), "-o", str(tmp_path / "o.png")]) == 2
    _one_error_line(capsys.readouterr().err, ["nan.stl", "not finite"])


@pytest.mark.parametrize("args,needles", [
    (["--size", "64by48"], ["--size", "64by48"]),
    (["--size", "0x10"], ["--size", "0x10"]),
    (["--threads", "0"], ["--threads"]),
    (["--shading", "toon"], ["--shading", "toon"]),
])
def test_bad_options_give_one_line(args, needles, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["render", "-o", str(tmp_path / "o.png"), *args])
    assert exc.value.code == 2
    _one_error_line(capsys.readouterr().err, needles)


@pytest.mark.parametrize("args,needles", [
    (["-o", "out.xyz"], ["out.xyz", ".xyz"]),
    (["-o", "no/such/folder/out.png"], ["no/such/folder"]),
    (["missing_scene.toml", "-o", "out.png"], ["missing_scene.toml", "not found"]),
])
def test_bad_paths_give_one_line(args, needles, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["render", *args]) == 2
    _one_error_line(capsys.readouterr().err, needles)


def test_more_bad_inputs_give_one_line(tmp_path, capsys, monkeypatch):
    """An output that is a folder (refused before rendering), an OBJ face with the index 0 (OBJ
    counts from 1; trimesh would take it as a vertex), and a shader module whose own code fails
    on import."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out.png").mkdir()
    tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\n"
    (tmp_path / "zero.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 0\n")
    (tmp_path / "zero_vn.obj").write_text(tri + "f 1//1 2//1 3//0\n")
    (tmp_path / "ok.obj").write_text(tri + "f 1//1 2//1 3//1\n")
    (tmp_path / "raising.py").write_text("raise RuntimeError('boom at import')\n")
    (tmp_path / "broken.py").write_text("def f(:\n")
    cases = [
        (["ok.obj", "-o", "out.png"], ["out.png", "is a folder"]),
        (["zero.obj", "-o", "z.png"], ["zero.obj", "face 2", "index 0"]),
        (["zero_vn.obj", "-o", "z.png"], ["zero_vn.obj", "line 5", "index 0"]),
        (["ok.obj", "--shader", "raising:f", "-o", "z.png"], ["raising", "RuntimeError", "boom"]),
        (["ok.obj", "--shader", "broken:f", "-o", "z.png"], ["broken", "SyntaxError", "line 1"]),
    ]
    for args, needles in cases:
        capsys.readouterr()
        assert cli_main(["render", *args]) == 2, args
        _one_error_line(capsys.readouterr().err, needles)
    assert not (tmp_path / "z.png").exists()
    assert cli_main(["render", "ok.obj", "--size", "16x16", "-o", "z.png"]) == 0


def test_errors_in_a_subprocess_and_debug_traceback(tmp_path):
    """The same through the real entry point: exit status 2, one line, no traceback — and with
    --debug the traceback is shown."""
    path = write_scene(tmp_path, **BAD_SCENES["negative ks"][0])
    procs = [subprocess.Popen([sys.executable, "-m", "rasterkern", *args], cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for args in (["render", str(path), "-o", "o.png"],
                          ["render", str(path), "-o", "o.png", "--debug"],
                          ["render", "-o", "o.png", "--size", "12"])]
    (out1, err1), (out2, err2), (out3, err3) = (p.communicate(timeout=600) for p in procs)
    assert procs[0].returncode == 2
    _one_error_line(err1, ["objects[0].material", "-0.5"])
    assert procs[1].returncode != 0
    assert "Traceback" in err2 and "ks" in err2
    assert procs[2].returncode == 2
    _one_error_line(err3, ["--size", "12"])
    assert not (tmp_path / "o.png").exists()
