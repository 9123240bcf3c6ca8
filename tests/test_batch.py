"""Batch rendering: job files, frame expansion, resumability under SIGINT/SIGKILL, failures,
local workers and Dask giving the same bytes, memory, GIF/MP4 and contact sheets."""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh

import rasterkern as rk
from rasterkern import batch
from rasterkern.output import to_uint8
from rasterkern.scenefile import SceneError

SPOT = Path(rk.__file__).resolve().parent / "data" / "spot.obj"
REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------- helpers
def write_job(folder: Path, text: str, name: str = "job.toml") -> Path:
    p = folder / name
    p.write_text(text)
    return p


def cli(*args, cwd=None, **kwargs) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "rasterkern", "batch", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300, **kwargs)


def manifest_lines(outdir: Path) -> list:
    """Every complete line of the manifest, parsed (a torn last line is left out)."""
    raw = (outdir / batch.MANIFEST).read_bytes()
    lines = raw.split(b"\n")
    if not raw.endswith(b"\n"):
        lines = lines[:-1]  # a line cut off by SIGKILL
    return [json.loads(line) for line in lines if line.strip()]


def temp_files(outdir: Path) -> list:
    return [p for p in outdir.rglob("*") if ".tmp" in p.name]


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def assert_complete(outdir: Path, job: batch.Job) -> list:
    """Every frame of ``job`` is on disk, decodes, has the manifest's checksum; one line per id."""
    lines = manifest_lines(outdir)
    ids = [e["id"] for e in lines]
    assert len(ids) == len(set(ids)), "a frame appears twice in the manifest"
    entries = {e["id"]: e for e in lines}
    for spec in job.specs:
        e = entries[spec.id]
        assert e["status"] == "ok", e
        path = outdir / spec.id
        assert sha256(path) == e["sha256"]
        img = iio.imread(path)
        assert img.shape == (spec.size[1], spec.size[0], 3)
    assert temp_files(outdir) == []
    return lines


def wait_for_lines(outdir: Path, n: int, proc, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            if (outdir / batch.MANIFEST).read_bytes().count(b"\n") >= n:
                return
        except FileNotFoundError:
            pass
        if proc.poll() is not None:
            raise AssertionError(f"batch ended before {n} frames: {proc.stderr.read()}")
        time.sleep(0.003)
    raise AssertionError("no progress")


def obj_files(folder: Path) -> None:
    """Tiny meshes: a box, a squashed icosphere, and a file that is not a mesh."""
    folder.mkdir()
    trimesh.creation.box(extents=(1.0, 0.6, 0.4)).export(folder / "box.obj")
    ball = trimesh.creation.icosphere(subdivisions=1)
    ball.apply_scale((1.0, 0.5, 0.8))
    ball.export(folder / "ball.obj")


# --------------------------------------------------------------------------- job file validation
@pytest.mark.parametrize("text, key", [
    ("[[inputs]]\nprimitive = 'icosphere'\ncolour = 1\n", "inputs[0].colour"),
    ("[[inputs]]\nmesh = 'nowhere.obj'\n", "inputs[0].mesh"),
    ("[[inputs]]\nmesh = 'meshes/*.ply'\n", "inputs[0].mesh"),
    ("[[inputs]]\nscene = 'missing.toml'\n", "inputs[0].scene"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'turntable'\nframes = 'ten'\n", "cameras[0].frames"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'turntable'\n", "cameras[0].frames"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'orbit'\n", "cameras[0].kind"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'turntable'\nframes = 3\nelevation = 90\n",
     "cameras[0].elevation"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'path'\nframes = 3\nkeyframes = [{ target = [0, 0, 0] }]\n",
     "cameras[0].keyframes[0].eye"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[sweep]\nmaterial = { ks = [0.1, -0.5] }\n", "sweep.material.ks[1]"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[sweep]\nshading = 'flat'\n", "sweep.shading"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[overrides]]\nshading = 'toon'\n", "overrides[0].shading"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[defaults]\nsize = [64]\n", "defaults.size"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[defaults]\nparams = { segments = 3 }\n", "defaults.params.segments"),
    ("[[inputs]]\nmesh = 'meshes/box.obj'\n[defaults]\nparams = { subdivisions = 3 }\n", "defaults.params"),
    ("[[inputs]]\nprimitive = 'icosphere'\noutput = '{input}_{frame}.png'\n", "inputs[0].output"),
    ("output = '{input}_{angle}.png'\n[[inputs]]\nprimitive = 'icosphere'\n", "output"),
    ("output = '{input}.png'\n[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'turntable'\nframes = 2\n",
     "output"),
    ("output = '{input}_{frame}.txt'\n[[inputs]]\nprimitive = 'icosphere'\n", "output"),
    ("[[inputs]]\nmesh = 'meshes/*.obj'\nname = 'one'\n", "inputs[0].name"),
    ("frames = 3\n[[inputs]]\nprimitive = 'icosphere'\n", "frames"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'turntable'\nframes = 100000000\n",
     "cameras"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'path'\nframes = 3\n"
     "keyframes = [{ eye = [0, 0, 4], frame = 0 }, { eye = [4, 0, 0], frame = 10 }]\n", "cameras[0].keyframes"),
    ("cameras = []\n[[inputs]]\nprimitive = 'icosphere'\n", "cameras"),
    # a scene file's contents, as rendering it would refuse them (its meshes are not read)
    ("[[inputs]]\nscene = 'odd.toml'\n", "inputs[0].scene"),
    ("[[inputs]]\nscene = 'far.toml'\n", "inputs[0].scene"),
    ("[[inputs]]\nscene = 'gone.toml'\n", "inputs[0].scene"),
    # primitive parameter values, as the primitive would refuse them, before any frame renders
    ("[[inputs]]\nprimitive = 'icosphere'\nparams = { subdivisions = -1 }\n", "inputs[0].params"),
    ("[[inputs]]\nprimitive = 'icosphere'\nparams = { radius = 1e300 }\n", "inputs[0].params"),
    ("[[inputs]]\nprimitive = 'torus'\n[sweep]\nparams = { minor_radius = [0.2, 2.0] }\n",
     "inputs[0].params (with override 'minor_radius2')"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[overrides]]\nname = 'fine'\nparams = { subdivisions = 40 }\n",
     "inputs[0].params (with override 'fine')"),
    # an object as an override makes it, where a scene file would refuse that object
    ("[[inputs]]\nmesh = 'meshes/box.obj'\ncrease_angle = -30\n", "inputs[0].crease_angle"),
    ("[[inputs]]\nprimitive = 'icosphere'\nmaterial = { shader = 'toon' }\n[[overrides]]\nname = 'f'\n"
     "shading = 'flat'\n", "inputs[0].shading (with override 'f')"),
    ("[[inputs]]\nprimitive = 'icosphere'\nmaterial = { shader = 'toon' }\n[sweep]\n"
     "shading = ['phong', 'flat']\n", "inputs[0].shading (with override 'flat')"),
    ("[[inputs]]\nprimitive = 'icosphere'\nmaterial = { ka = 0.0, kd = 0.0, normalize = true }\n"
     "[[overrides]]\nname = 'z'\nmaterial = { ks = 0.0 }\n", "inputs[0].material (with override 'z')"),
    ("[[inputs]]\nprimitive = 'icosphere'\ntransform = { scale = 1e300 }\n", "inputs[0].transform"),
    ("[[inputs]]\nprimitive = 'icosphere'\ntransform = { scale = 1e29 }\n[[overrides]]\nname = 'big'\n"
     "params = { radius = 100.0 }\n", "inputs[0].transform (with override 'big')"),
    # an eye at the target, an up along the view, where the target is known before the scene
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nunits = 'object'\neye = [0, 0, 0]\n", "cameras[0]"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nunits = 'object'\neye = [0, 3, 0]\n", "cameras[0]"),
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'path'\nframes = 2\nkeyframes = "
     "[{ eye = [0, 0, 4] }, { eye = [1, 2, 3], target = [1, 2, 3] }]\n", "cameras[0].keyframes[1]"),
    # a path's up interpolated through zero between opposite ups
    ("[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'path'\nframes = 3\nkeyframes = "
     "[{ eye = [0, 0, 4] }, { eye = [1, 0, 4], up = [0, -1, 0] }]\n", "cameras[0].keyframes"),
    # 40**4 = 2.56M overrides: refused before they are made (which took 25 s and 770 MB)
    ("[[inputs]]\nprimitive = 'icosphere'\n[sweep]\nmaterial = { " + ", ".join(
        f"{k} = [{', '.join(str(0.01 * j) for j in range(1, 41))}]" for k in ("ka", "kd", "ks", "shininess"))
     + " }\n", "cameras"),
])
def test_bad_job_names_the_key(tmp_path, text, key):
    obj_files(tmp_path / "meshes")
    (tmp_path / "odd.toml").write_text("[[objects]]\nprimitive = 'icosphere'\nsheen = 1\n")
    (tmp_path / "far.toml").write_text("[[objects]]\nmesh = 'meshes/box.obj'\n"
                                       "[camera]\neye = [0, 0, 5]\nnear = 2.0\nfar = 1.0\n")
    (tmp_path / "gone.toml").write_text("[[objects]]\nmesh = 'meshes/none.obj'\n")
    path = write_job(tmp_path, text)
    with pytest.raises(SceneError) as info:
        batch.load_job(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}:"), message
    assert "\n" not in message


def test_cli_bad_job_is_one_line_exit_2(tmp_path):
    path = write_job(tmp_path, "[[inputs]]\nmesh = 'missing.obj'\n")
    r = cli(path, "-o", tmp_path / "out")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rasterkern: error: ") and "inputs[0].mesh" in lines[0]


def test_cli_quiet_prints_the_summary_only(tmp_path, capsys):
    from rasterkern.cli import main as cli_main
    path = write_job(tmp_path, "size = [16, 12]\n[[inputs]]\nprimitive = 'icosphere'\n")
    assert cli_main(["batch", str(path), "-o", str(tmp_path / "out"), "-q"]) == 0
    captured = capsys.readouterr()
    lines = [line for line in (captured.out + captured.err).splitlines() if line.strip()]
    assert len(lines) == 1 and "1 rendered, 0 already complete, 0 failed of 1 frames" in lines[0]


# ---------------------------------------------------------------------------- frame expansion
def test_expansion_is_inputs_x_overrides_x_cameras_x_frames(tmp_path):
    obj_files(tmp_path / "meshes")
    path = write_job(tmp_path, """
size = [32, 24]
[[inputs]]
mesh = "meshes/*.obj"
[[inputs]]
primitive = "torus"
name = "ring"
[[cameras]]
name = "turn"
kind = "turntable"
frames = 5
[[cameras]]
name = "front"
eye = [0.0, 0.0, 4.0]
[sweep]
shading = ["flat", "phong"]
material = { shininess = [8.0, 64.0, 256.0] }
""")
    job = batch.load_job(path)
    assert len(job.specs) == 3 * 6 * (5 + 1)
    ids = [s.id for s in job.specs]
    assert len(set(ids)) == len(ids)
    assert ids[0] == "ball_turn_flat-shininess8_0000.png"   # glob matches sorted, named by stem
    assert "ring_front_phong-shininess256_0000.png" in ids
    assert "box_turn_phong-shininess64_0004.png" in ids
    spec = next(s for s in job.specs if s.id == "box_turn_phong-shininess64_0004.png")
    assert spec.params == {"shading": "phong", "material": {"shininess": 64.0}}
    assert (spec.frame, spec.frames, spec.size) == (4, 5, (32, 24))
    # a sweep of 2 x 3 and 5 + 1 frames per input: override-major order within an input
    assert [s.override for s in job.specs[:12:6]] == ["flat-shininess8", "flat-shininess64"]


def test_turntable_cameras_follow_the_closed_form(tmp_path):
    path = write_job(tmp_path, """
[[inputs]]
primitive = "icosphere"
params = { radius = 1.0, center = [1.0, 2.0, 3.0] }
[[cameras]]
kind = "turntable"
frames = 8
elevation = 30.0
distance = 2.0
fov_y = 40.0
""")
    job = batch.load_job(path)
    scene = batch._load_input(job.specs[0].source, None)
    c = scene.bounds.mean(axis=0)
    r = np.linalg.norm(scene.bounds[1] - scene.bounds[0]) / 2.0
    dist = 2.0 * r / math.sin(math.radians(20.0)) * 1.05
    for spec in job.specs:
        cam = batch.resolve_camera(spec.view, spec.frame, scene, (32, 24))
        theta = 2.0 * math.pi * spec.frame / 8       # full turn: frame 8 would repeat frame 0
        el = math.radians(30.0)
        expected = c + dist * np.array([math.cos(el) * math.sin(theta), math.sin(el), math.cos(el) * math.cos(theta)])
        np.testing.assert_allclose(cam.eye, expected, atol=1e-9)
        np.testing.assert_allclose(cam.target, c, atol=1e-12)
        assert (cam.width, cam.height, cam.fov_y) == (32, 24, 40.0)


def test_path_passes_through_its_keyframes(tmp_path):
    path = write_job(tmp_path, """
[[inputs]]
primitive = "icosphere"
[[cameras]]
name = "lin"
kind = "path"
frames = 9
interpolation = "linear"
keyframes = [{ eye = [0.0, 0.0, 4.0] }, { eye = [4.0, 0.0, 0.0], fov_y = 20.0 }, { eye = [0.0, 4.0, 4.0], frame = 8 }]
[[cameras]]
name = "smooth"
kind = "path"
frames = 9
keyframes = [{ eye = [0.0, 0.0, 4.0], frame = 0 }, { eye = [4.0, 0.0, 0.0], frame = 2 },
             { eye = [0.0, 4.0, 4.0], frame = 8 }]
""")
    with pytest.raises(SceneError, match="cameras\\[0\\].keyframes: give 'frame'"):
        batch.load_job(path)
    text = path.read_text().replace("fov_y = 20.0 }, { eye = [0.0, 4.0, 4.0], frame = 8 }",
                                    "fov_y = 20.0 }, { eye = [0.0, 4.0, 4.0] }")
    job = batch.load_job(write_job(tmp_path, text))
    scene = batch._load_input(job.specs[0].source, None)
    cams = {(s.camera, s.frame): batch.resolve_camera(s.view, s.frame, scene, (16, 16)) for s in job.specs}
    # linear, evenly spaced keyframes at frames 0, 4 and 8
    np.testing.assert_allclose(cams["lin", 0].eye, (0, 0, 4))
    np.testing.assert_allclose(cams["lin", 4].eye, (4, 0, 0))
    np.testing.assert_allclose(cams["lin", 8].eye, (0, 4, 4))
    np.testing.assert_allclose(cams["lin", 2].eye, (2, 0, 2))
    assert cams["lin", 4].fov_y == 20.0 and cams["lin", 2].fov_y == 30.0
    # Catmull-Rom through keyframes at frames 0, 2 and 8
    np.testing.assert_allclose(cams["smooth", 2].eye, (4, 0, 0), atol=1e-12)
    np.testing.assert_allclose(cams["smooth", 8].eye, (0, 4, 4), atol=1e-12)
    assert not np.allclose(cams["smooth", 5].eye, (2, 2, 2))   # curved, not the chord's midpoint


# -------------------------------------------------------------------------------- the frames
def test_batch_frame_equals_a_direct_render(tmp_path):
    """A turntable frame of the batch is the frame rk.render gives for the same camera and the
    scene's lights turned about the axis by the same angle (built here from the closed form)."""
    path = write_job(tmp_path, f"""
size = [48, 36]
[[inputs]]
mesh = "{SPOT.as_posix()}"
material = {{ ka = 0.1, kd = 0.7, ks = 0.2, shininess = 16.0 }}
[[cameras]]
kind = "turntable"
frames = 6
elevation = 15.0
""")
    job = batch.load_job(path)
    summary = batch.run(job, tmp_path / "out", progress="quiet")
    assert summary.ok and summary.rendered == 6
    mesh = rk.Mesh.from_trimesh(trimesh.load(SPOT, process=False))
    b = mesh.bounds
    c, r = b.mean(axis=0), np.linalg.norm(b[1] - b[0]) / 2.0
    dist = r / math.sin(math.radians(20.0)) * 1.05
    base_lights = rk.scene.default_lights_for(b)
    for k in (0, 2, 5):
        theta, el = 2.0 * math.pi * k / 6, math.radians(15.0)
        rot = np.array([[math.cos(theta), 0.0, math.sin(theta)], [0.0, 1.0, 0.0],
                        [-math.sin(theta), 0.0, math.cos(theta)]])   # about +Y, right-handed
        eye = c + rot @ (dist * np.array([0.0, math.sin(el), math.cos(el)]))
        cam = rk.Camera(eye=tuple(eye), target=tuple(c), up=(0, 1, 0), fov_y=40.0, width=48, height=36,
                        near=max(dist - 2 * r, dist * 1e-3), far=dist + 2 * r)
        lights = [rk.PointLight(tuple(c + rot @ (np.array(base_lights[0].position) - c)), base_lights[0].intensity),
                  rk.DirectionalLight(tuple(rot @ np.array(base_lights[1].direction)), base_lights[1].intensity)]
        frame = rk.render(mesh, cam, lights=lights, material=rk.Material(ka=0.1, kd=0.7, ks=0.2, shininess=16.0),
                          ambient=0.2, shading="phong")
        written = iio.imread(tmp_path / "out" / f"spot_turntable_base_{k:04d}.png")
        assert frame.mask.sum() > 100
        np.testing.assert_array_equal(written, to_uint8(frame.color))


def test_an_override_sets_a_built_in_shader_as_an_input_does(tmp_path):
    camera = '[[cameras]]\nname = "c"\neye = [0.0, 0.4, 2.5]\ntarget = [0.0, 0.0, 0.0]\n'
    by_input = write_job(tmp_path, f"""
size = [48, 36]
[[inputs]]
name = "spot"
mesh = "{SPOT.as_posix()}"
material = {{ shader = "toon", shader_params = [3.0] }}
{camera}""", "input.toml")
    by_override = write_job(tmp_path, f"""
size = [48, 36]
[[inputs]]
mesh = "{SPOT.as_posix()}"
{camera}
[[overrides]]
name = "plain"
[[overrides]]
name = "toon"
material = {{ shader = "toon", shader_params = [3.0] }}
""", "override.toml")
    assert batch.run(by_input, tmp_path / "a", progress="quiet").ok
    assert batch.run(by_override, tmp_path / "b", progress="quiet").ok
    want = iio.imread(tmp_path / "a" / "spot_c_base_0000.png")
    np.testing.assert_array_equal(iio.imread(tmp_path / "b" / "spot_c_toon_0000.png"), want)
    assert not np.array_equal(iio.imread(tmp_path / "b" / "spot_c_plain_0000.png"), want)
    bad = write_job(tmp_path, by_override.read_text().replace('shader = "toon"', 'shader = "os:system"'))
    with pytest.raises(SceneError, match="overrides\\[1\\].material.shader: must be a built-in shader"):
        batch.load_job(bad)


def test_a_material_override_changes_only_its_keys_of_a_normalised_material(tmp_path):
    """An override's ka on a material normalize rescales is the job's material with that ka,
    normalised: ka, kd, ks = 0.5, 2, 1 (0.143, 0.571, 0.286), not the input's rescaled values
    rescaled again (0.4, 0.4, 0.2); also where the override turns normalize off."""
    path = write_job(tmp_path, """
size = [40, 30]
[[inputs]]
primitive = "icosphere"
material = { ka = 1.0, kd = 2.0, ks = 1.0, normalize = true }
[[cameras]]
name = "c"
eye = [0.0, 0.0, 4.0]
[[overrides]]
name = "ka"
material = { ka = 0.5 }
[[overrides]]
name = "raw"
material = { normalize = false }
""")
    assert batch.run(batch.load_job(path), tmp_path / "out", progress="quiet").ok
    ball = rk.load_scene(write_job(tmp_path, '[[objects]]\nprimitive = "icosphere"\n', "ball.toml"))
    mesh = ball.objects[0].mesh
    lights = rk.scene.default_lights_for(ball.bounds)
    cam = rk.load_scene(write_job(tmp_path, '[camera]\neye = [0.0, 0.0, 4.0]\nwidth = 40\nheight = 30\n'
                                  '[[objects]]\nprimitive = "icosphere"\n', "cam.toml")).camera
    for name, material in (("ka", rk.Material(ka=0.5, kd=2.0, ks=1.0, normalize=True)),
                           ("raw", rk.Material(ka=1.0, kd=2.0, ks=1.0))):
        frame = rk.render(mesh, cam, lights=lights, material=material, ambient=0.2)
        np.testing.assert_array_equal(iio.imread(tmp_path / "out" / f"icosphere_c_{name}_0000.png"),
                                      to_uint8(frame.color), err_msg=name)
    given = rk.Material(ka=1.0, kd=2.0, ks=1.0, normalize=True)
    m = given.with_changes(ka=0.5)
    assert (m.ka, m.kd, m.ks) == pytest.approx((0.5 / 3.5, 2.0 / 3.5, 1.0 / 3.5))
    # the coefficients as given are no field: a material still makes itself again from its
    # fields, and a pickled one keeps them
    import dataclasses
    import pickle
    assert rk.Material(**dataclasses.asdict(given)) == given == rk.Material(*dataclasses.astuple(given))
    assert pickle.loads(pickle.dumps(given)).with_changes(ka=0.5) == m


def test_job_and_scene_files_with_a_byte_order_mark_are_read(tmp_path):
    """Some editors begin a UTF-8 file with a byte-order mark, which TOML's reader refused as
    "Invalid statement (at line 1, column 1)"."""
    bom = b"\xef\xbb\xbf"
    (tmp_path / "ball.toml").write_bytes(bom + b'[[objects]]\nprimitive = "icosphere"\n')
    (tmp_path / "job.toml").write_bytes(bom + b'size = [24, 18]\n[[inputs]]\nscene = "ball.toml"\n')
    job = batch.load_job(tmp_path / "job.toml")
    assert [i["name"] for i in job.inputs] == ["ball"] and job.size == (24, 18)
    assert len(rk.load_scene(tmp_path / "ball.toml").objects) == 1
    assert batch.run(job, tmp_path / "out", progress="quiet").ok


def test_a_path_between_opposite_ups_is_refused_only_where_a_frame_has_none(tmp_path):
    """Opposite ups interpolate through zero halfway: 3 frames put one there (refused, in the
    table of bad jobs); 4 frames do not, and render, their ups ±1/3 of the way; an up of
    any length is a direction (1e-200 was refused as zero)."""
    path = write_job(tmp_path, "size = [24, 18]\n[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\n"
                               "kind = 'path'\nframes = 4\ninterpolation = 'linear'\nkeyframes = "
                               "[{ eye = [0, 0, 4] }, { eye = [1, 0, 4], up = [0, -1, 0] }]\n")
    job = batch.load_job(path)
    scene = rk.load_scene(write_job(tmp_path, "[[objects]]\nprimitive = 'icosphere'\n", "ball.toml"))
    ups = [batch.resolve_camera(s.view, s.frame, scene, (24, 18)).up[1] for s in job.specs]
    assert np.sign(ups).tolist() == [1.0, 1.0, -1.0, -1.0]
    assert batch.run(job, tmp_path / "out", progress="quiet").ok
    tiny = batch.load_job(write_job(tmp_path, path.read_text().replace("up = [0, -1, 0]", "up = [0, 1e-200, 0]")))
    assert batch.run(tiny, tmp_path / "tiny", progress="quiet").ok


def test_a_fixed_camera_with_one_plane_given_is_checked_with_the_other_fitted(tmp_path):
    """near without far (or far without near) is a camera the job's inputs fit the other plane
    for, as a scene file's camera: not refused for the far plane of the stand-in scene the
    camera is checked with."""
    for planes in ("near = 40.0", "far = 45.0"):   # (the ball lies 40 to 60 from the eye)
        path = write_job(tmp_path, f"""
size = [32, 24]
[[inputs]]
primitive = "icosphere"
params = {{ radius = 10.0 }}
[[cameras]]
name = "c"
eye = [0.0, 0.0, 50.0]
{planes}
""")
        out = tmp_path / planes[:3]
        assert batch.run(batch.load_job(path), out, progress="quiet").ok
        assert iio.imread(out / "icosphere_c_base_0000.png").any()
    # a near plane beyond the far one fitted to the input: the frame fails, named by the file
    write_job(tmp_path, path.read_text().replace("far = 45.0", "near = 90.0"))
    summary = batch.run(batch.load_job(path), tmp_path / "beyond", progress="quiet")
    assert summary.failed == 1
    assert summary.failures[0][1].startswith(f"{path}: cameras[0]: camera: far"), summary.failures


@pytest.mark.parametrize("camera", ['kind = "turntable"\nframes = 1',
                                    'kind = "turntable"\nframes = 1\ntype = "orthographic"',
                                    'name = "fixed"\nfov_y = 30.0'])
def test_portrait_frames_hold_the_whole_scene(tmp_path, camera):
    """A job at a portrait size: turntables and a fixed camera without an eye frame the scene
    for it (they framed it vertically only, cutting it at both sides)."""
    path = write_job(tmp_path, f"""
size = [24, 80]
output = "{{input}}_{{camera}}_{{frame}}.npy"
[[inputs]]
name = "t"
primitive = "torus"
[[cameras]]
{camera}
""")
    summary = batch.run(batch.load_job(path), tmp_path / "out", progress="quiet")
    assert summary.ok and summary.rendered == 1
    (written,) = (tmp_path / "out").glob("*.npy")
    mask = np.load(written).sum(axis=-1) > 0
    assert mask.shape == (80, 24)
    assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
    assert np.nonzero(mask.any(axis=0))[0].size >= 14


def test_a_mesh_named_with_brackets_is_that_file_and_the_job_folder_is_no_pattern(tmp_path):
    """A mesh file whose name holds [ ] is read as that file (it was taken for a glob that
    matched nothing), and a glob in a job whose folder's name holds [ ] matches in that folder
    (the folder's name was part of the pattern)."""
    folder = tmp_path / "proj [2024]"
    folder.mkdir()
    obj_files(folder / "meshes")
    (folder / "meshes" / "box.obj").rename(folder / "meshes" / "box [v2].obj")
    one = batch.load_job(write_job(folder, "[[inputs]]\nmesh = 'meshes/box [v2].obj'\n"))
    assert [(i["name"], Path(i["table"]["mesh"]).name) for i in one.inputs] == [("box [v2]", "box [v2].obj")]
    every = batch.load_job(write_job(folder, "[[inputs]]\nmesh = 'meshes/*.obj'\n"))
    assert sorted(i["name"] for i in every.inputs) == ["ball", "box [v2]"]
    # '..' after a link goes up from where the link points, as the file system has it
    (folder / "meshes" / "deep").mkdir()
    (folder / "link").symlink_to(folder / "meshes" / "deep")
    up = batch.load_job(write_job(folder, "[[inputs]]\nmesh = 'link/../b*.obj'\n"))
    assert sorted(Path(i["table"]["mesh"]).name for i in up.inputs) == ["ball.obj", "box [v2].obj"]
    assert batch.run(one, tmp_path / "out", size=(24, 18), progress="quiet").ok


def test_a_recursive_glob_names_files_of_one_stem_by_their_folders(tmp_path):
    """data/**/*.obj over data/chair/model.obj, data/table/model.obj and data/lamp.obj: the
    inputs are chair-model, table-model and lamp (two of them were both 'model', refused)."""
    for rel in ("chair/model.obj", "table/model.obj", "lamp.obj"):
        f = tmp_path / "data" / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = write_job(tmp_path, """
size = [16, 12]
[[inputs]]
mesh = "data/**/*.obj"
""")
    job = batch.load_job(path)
    assert sorted(inp["name"] for inp in job.inputs) == \
        ["chair-model", "lamp", "table-model"]
    # files of one folder and stem are told apart by their suffix (both were 'model')
    (tmp_path / "data" / "chair" / "model.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    path = write_job(tmp_path, 'size = [16, 12]\n[[inputs]]\nmesh = "data/**/*.*"\n')
    assert sorted(inp["name"] for inp in batch.load_job(path).inputs) == \
        ["chair-model-obj", "chair-model-off", "lamp", "table-model"]
    path = write_job(tmp_path, 'size = [16, 12]\n[[inputs]]\nmesh = "data/chair/*"\n')
    assert sorted(inp["name"] for inp in batch.load_job(path).inputs) == ["model-obj", "model-off"]
    # a joined name that is another file's stem (data/chair-model.obj): numbered, in the order
    # of the paths sorted (by folder, then name)
    (tmp_path / "data" / "chair" / "model.off").unlink()
    (tmp_path / "data" / "chair-model.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = write_job(tmp_path, 'size = [16, 12]\n[[inputs]]\nmesh = "data/**/*.obj"\n')
    named = {Path(inp["table"]["mesh"]).relative_to(tmp_path / "data").as_posix(): inp["name"]
             for inp in batch.load_job(path).inputs}
    assert named == {"chair/model.obj": "chair-model-obj-1", "chair-model.obj": "chair-model-obj-2",
                     "lamp.obj": "lamp", "table/model.obj": "table-model"}


def test_a_glob_over_a_folder_of_meshes_takes_the_mesh_files_only(tmp_path):
    """An OBJ's .mtl, a glTF's .bin and a README beside the meshes are not inputs (they were,
    failing every frame, and the .mtl renamed the OBJ's input 'cube-obj')."""
    folder = tmp_path / "meshes"
    folder.mkdir()
    (folder / "cube.obj").write_text("mtllib cube.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (folder / "cube.mtl").write_text("newmtl a\nKd 1 0 0\n")
    (folder / "README.md").write_text("meshes\n")
    (folder / "scene.bin").write_bytes(b"\0" * 16)
    job = batch.load_job(write_job(tmp_path, 'size = [16, 12]\n[[inputs]]\nmesh = "meshes/*"\n'))
    assert [inp["name"] for inp in job.inputs] == ["cube"]
    with pytest.raises(SceneError, match=r"'meshes/\*\.m\*' matches 2 files, none of them a mesh file"):
        batch.load_job(write_job(tmp_path, 'size = [16, 12]\n[[inputs]]\nmesh = "meshes/*.m*"\n'))


def test_an_output_folder_that_is_a_file_is_refused_by_name(tmp_path):
    path = write_job(tmp_path, """
size = [16, 12]
[[inputs]]
primitive = "icosphere"
""")
    taken = tmp_path / "taken"
    taken.write_text("x")
    with pytest.raises(batch.BatchError, match="output folder .*taken.* is a file"):
        batch.run(batch.load_job(path), taken, progress="quiet")


def test_more_threads_than_numba_has_are_refused_as_render_refuses_them(tmp_path):
    import numba
    path = write_job(tmp_path, "size = [16, 12]\n[[inputs]]\nprimitive = 'icosphere'\n")
    limit = numba.config.NUMBA_NUM_THREADS
    with pytest.raises(batch.BatchError, match=f"threads must be at most {limit} .*got {limit + 1}"):
        batch.run(batch.load_job(path), tmp_path / "out", threads=limit + 1, progress="quiet")
    with pytest.raises(batch.BatchError, match="threads must be >= 1"):
        batch.run(batch.load_job(path), tmp_path / "out", threads=0, progress="quiet")
    assert not (tmp_path / "out").exists()

def test_sizes_and_names_a_batch_cannot_use_are_refused_before_rendering(tmp_path):
    """A size over the pixel limit (each frame failed at render time), an output pattern whose
    names look like the batch's temporary files (removed at every start: the job never
    resumed), a --size too large (blamed on the job file), and a dry run read by `head`."""
    def job(size="[16, 12]", output=None):
        return write_job(tmp_path, f"size = {size}\n" + (f"output = '{output}'\n" if output else "")
                         + "[[inputs]]\nprimitive = 'icosphere'\n[[cameras]]\nkind = 'turntable'\n"
                         "frames = 400\n")
    with pytest.raises(SceneError, match=r"size: at most 268435456 pixels \(20000 x 20000"):
        batch.load_job(job("[20000, 20000]"))
    with pytest.raises(SceneError, match="temporary files"):
        batch.load_job(job(output=".{input}.{frame}.tmp.png"))
    r = cli(job(), "-o", tmp_path / "out", "--size", "40000x10")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--size" in r.stderr
    shell = subprocess.run(f"{sys.executable} -m rasterkern batch {job()} -o {tmp_path / 'out'} "
                           f"--dry-run | head -n 2", shell=True, capture_output=True, text=True,
                           env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert shell.stdout.count("\n") == 2 and shell.stderr == ""


def test_sweep_values_that_print_alike_get_names_of_their_own(tmp_path):
    path = write_job(tmp_path, "size = [16, 12]\n[[inputs]]\nprimitive = 'icosphere'\n"
                               "[sweep]\nmaterial = { shininess = [8.0, 8.0000001, 0.25] }\n")
    assert [s.override for s in batch.load_job(path).specs] == \
        ["shininess8", "shininess8.0000001", "shininess0.25"]


def test_frames_iterator_matches_run_and_reports_failures(tmp_path):
    obj_files(tmp_path / "meshes")
    (tmp_path / "meshes" / "zz_bad.obj").write_text("not a mesh\nf 7 8 9\n")
    path = write_job(tmp_path, """
size = [32, 24]
[[inputs]]
mesh = "meshes/*.obj"
[[cameras]]
kind = "turntable"
frames = 3
[sweep]
shading = ["gouraud", "wireframe"]
""")
    job = batch.load_job(path)
    batch.run(job, tmp_path / "out", progress="quiet", threads=1)
    got = list(batch.frames(job, on_error="skip"))
    assert [s.id for s, _ in got] == [s.id for s in job.specs if not s.input.startswith("zz_bad")]
    for spec, frame in got:
        assert frame.color.shape == (24, 32, 3)
        np.testing.assert_array_equal(iio.imread(tmp_path / "out" / spec.id), to_uint8(frame.color))
    assert not np.array_equal(got[0][1].color, got[1][1].color)   # frames own their arrays
    with pytest.raises(batch.FrameError, match="zz_bad.*inputs\\[0\\].mesh"):
        list(batch.frames(job))


# ------------------------------------------------------------------------- interrupt and resume
KILL_JOB = """
size = [64, 48]
[[inputs]]
primitive = "icosphere"
params = { subdivisions = 4, radius = 1.0 }
material = { ks = 0.4, shininess = 24.0 }
[[cameras]]
kind = "turntable"
frames = 240
elevation = 25.0
"""


def test_sigint_stops_between_frames_and_rerun_completes(tmp_path):
    path = write_job(tmp_path, KILL_JOB)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rasterkern", "batch", str(path), "-o", str(out),
                             "--threads", "1"], env=dict(os.environ, PYTHONPATH=str(REPO)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_lines(out, 5, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    first = manifest_lines(out)
    assert 5 <= len(first) < 240, "the batch was not stopped midway"
    # a clean stop: every finished frame has its line, no frame file without one, no temp files
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(e["id"] for e in first)
    assert temp_files(out) == []
    assert (out / batch.MANIFEST).read_bytes().endswith(b"\n")

    r = cli(path, "-o", out, "--threads", "1")
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} already complete" in r.stderr
    job = batch.load_job(path)
    final = {e["id"]: e for e in assert_complete(out, job)}
    assert len(final) == 240
    for e in first:   # frames of the first run were skipped, not rendered again
        assert final[e["id"]]["worker"]["pid"] == e["worker"]["pid"]
        assert final[e["id"]]["time"] == e["time"]


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not yet reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_exit_when_the_batch_is_killed_alone(tmp_path):
    """SIGKILL to the batch process only (as the OOM killer sends it): its workers, which
    nothing tells, notice their parent is gone and exit (they lived on, blocked on a pipe)."""
    path = write_job(tmp_path, KILL_JOB)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rasterkern", "batch", str(path), "-o", str(out),
                             "--workers", "2"], env=dict(os.environ, PYTHONPATH=str(REPO)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for_lines(out, 6, proc)
        workers = {e["worker"]["pid"] for e in manifest_lines(out)}
        assert workers and proc.pid not in workers
        proc.kill()
        proc.communicate(timeout=60)
        deadline = time.monotonic() + 30 * batch.PARENT_CHECK_INTERVAL
        while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
            time.sleep(0.1)
        assert not [pid for pid in workers if _alive(pid)], "workers outlived the batch"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_sigkill_leaves_no_partial_frames_and_rerun_repairs(tmp_path):
    path = write_job(tmp_path, KILL_JOB)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rasterkern", "batch", str(path), "-o", str(out),
                             "--workers", "2"], env=dict(os.environ, PYTHONPATH=str(REPO)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for_lines(out, 6, proc)
    os.killpg(proc.pid, signal.SIGKILL)      # the parent and its workers, at once
    proc.communicate(timeout=60)
    lines = manifest_lines(out)
    assert 6 <= len(lines) < 240
    for p in out.glob("*.png"):               # whatever is visible under a frame's name is whole
        if batch._TEMP_RE.match(p.name):       # a write the kill cut short (the rerun removes it)
            continue
        assert iio.imread(p).shape == (48, 64, 3)
    # what a kill in the middle of a write leaves, made certain: a torn manifest line, a temp
    # file; and a frame damaged on disk afterwards
    with open(out / batch.MANIFEST, "ab") as fh:
        fh.write(b'{"id": "icosphere_turntable_base_0239.png", "status": "o')
    (out / ".icosphere_turntable_base_0100.png.99999.tmp.png").write_bytes(b"\x89PNG half")
    damaged = out / lines[2]["id"]
    damaged.write_bytes(damaged.read_bytes()[:-40])

    r = cli(path, "-o", out, "--threads", "1")
    assert r.returncode == 0, r.stderr
    job = batch.load_job(path)
    final = {e["id"]: e for e in assert_complete(out, job)}
    assert final[lines[2]["id"]]["time"] >= lines[2]["time"]
    assert final[lines[2]["id"]]["worker"]["pid"] != lines[2]["worker"]["pid"]   # rendered again
    assert final[lines[3]["id"]]["worker"]["pid"] == lines[3]["worker"]["pid"]   # kept
    assert not [p.name for p in out.iterdir() if batch._TEMP_RE.match(p.name)], "temp files left"


def test_changed_or_missing_frames_are_rendered_again(tmp_path):
    path = write_job(tmp_path, """
size = [32, 24]
[[inputs]]
primitive = "icosphere"
[[cameras]]
kind = "turntable"
frames = 4
[[overrides]]
name = "shiny"
material = { shininess = 8.0 }
""")
    out = tmp_path / "out"
    assert batch.run(path, out, progress="quiet").rendered == 4
    (out / "icosphere_turntable_shiny_0001.png").unlink()
    s = batch.run(path, out, progress="quiet")
    assert (s.skipped, s.rendered) == (3, 1)
    before = sha256(out / "icosphere_turntable_shiny_0000.png")
    write_job(tmp_path, path.read_text().replace("shininess = 8.0", "shininess = 2.0"))
    s = batch.run(path, out, progress="quiet")     # same names, other parameters: all again
    assert (s.skipped, s.rendered) == (0, 4)
    assert sha256(out / "icosphere_turntable_shiny_0000.png") != before
    assert batch.run(path, out, progress="quiet", force=True).rendered == 4
    assert_complete(out, batch.load_job(path))
    # the job changed so that its frames fail: the earlier images under their names go
    write_job(tmp_path, path.read_text() + 'objects = ["bal"]\n')
    s = batch.run(path, out, progress="quiet")
    assert (s.failed, s.rendered) == (4, 0)
    assert sorted(p.name for p in out.glob("*.png")) == []


def test_manifest_ignores_a_torn_last_line(tmp_path):
    p = tmp_path / batch.MANIFEST
    p.write_text('{"id": "a.png", "status": "ok"}\n{"id": "b.png", "status": "failed"}\n{"id": "a.png", "st')
    m = batch.Manifest(p)
    assert set(m.entries) == {"a.png", "b.png"} and m.dropped == 1
    m.compact(["b.png"])
    assert [json.loads(line)["id"] for line in p.read_text().splitlines()] == ["b.png", "a.png"]


# ------------------------------------------------------------------------------------ failures
def test_one_bad_mesh_fails_alone(tmp_path):
    obj_files(tmp_path / "meshes")
    (tmp_path / "meshes" / "broken.obj").write_text("this is not a mesh\nv 1 2\nf 9 9 9\n")
    path = write_job(tmp_path, """
size = [32, 24]
[[inputs]]
mesh = "meshes/*.obj"
[[cameras]]
kind = "turntable"
frames = 3
""")
    out = tmp_path / "out"
    r = cli(path, "-o", out)
    assert r.returncode == 1
    assert "3 failed" in r.stderr and "broken.obj" in r.stderr
    entries = {e["id"]: e for e in manifest_lines(out)}
    assert len(entries) == 9
    for fid, e in entries.items():
        if fid.startswith("broken_"):
            assert e["status"] == "failed" and "inputs[0].mesh" in e["error"] and "broken.obj" in e["error"]
            assert not (out / fid).exists()
        else:
            assert e["status"] == "ok" and sha256(out / fid) == e["sha256"]
    r2 = cli(path, "-o", out)                 # the failures are tried again, the rest skipped
    assert r2.returncode == 1 and "6 already complete" in r2.stderr and "3 failed" in r2.stderr


# ------------------------------------------------------------------------------------- parallel
PARALLEL_JOB = f"""
size = [40, 30]
[[inputs]]
mesh = "{SPOT.as_posix()}"
[[inputs]]
primitive = "torus"
params = {{ major_segments = 24, minor_segments = 12 }}
[[cameras]]
kind = "turntable"
frames = 3
[[cameras]]
name = "ortho"
type = "orthographic"
eye = [0.5, 1.5, 3.0]
target = [0.0, 0.0, 0.0]
view_height = 2.5
[sweep]
shading = ["flat", "gouraud", "phong"]
"""


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("parallel")
    path = write_job(folder, PARALLEL_JOB)
    summary = batch.run(path, folder / "one", workers=1, progress="quiet")
    assert summary.ok and summary.rendered == 24
    return path, folder / "one"


def same_bytes(a: Path, b: Path, job) -> None:
    for spec in job.specs:
        assert (a / spec.id).read_bytes() == (b / spec.id).read_bytes(), spec.id


def test_two_workers_give_the_same_bytes(reference_run, tmp_path):
    path, one = reference_run
    proc = subprocess.Popen([sys.executable, "-m", "rasterkern", "batch", str(path), "-o", str(tmp_path / "two"),
                             "--workers", "2"], env=dict(os.environ, PYTHONPATH=str(REPO)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "2 worker processes" in err
    same_bytes(one, tmp_path / "two", batch.load_job(path))
    pids = {e["worker"]["pid"] for e in manifest_lines(tmp_path / "two")}
    assert proc.pid not in pids      # rendered by the workers, written by the parent


def test_local_cluster_gives_the_same_bytes(reference_run, tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed not installed (pip install 'rasterkern[dask]')")
    path, one = reference_run
    summary = batch.run(path, tmp_path / "dask", dask="local", workers=2, progress="quiet")
    assert summary.ok and summary.rendered == 24 and "Dask" in summary.executor
    same_bytes(one, tmp_path / "dask", batch.load_job(path))
    assert_complete(tmp_path / "dask", batch.load_job(path))


@pytest.mark.parametrize("kind", ["pool", "dask"])
def test_frames_given_to_workers_do_not_start_once_the_batch_stops(tmp_path, kind):
    """Ctrl-C: nothing new starts. A frame a worker takes up after the stop (from a process
    pool's queue, or a cluster's, where it cannot be taken back) returns NOT_STARTED and is not
    recorded; one a cluster is rendering is not cancelled (its work was lost, unrecorded)."""
    job = batch.load_job(write_job(tmp_path, KILL_JOB))
    if kind == "dask":
        pytest.importorskip("distributed", reason="dask.distributed not installed")
        executor = batch._Dask("local", 1, 1)
    else:
        executor = batch._Pool(1, 1)
    try:
        assert executor.result(executor.submit(job.specs[0]))["status"] == "ok"
        begun = executor.submit(job.specs[1])
        cancelled = executor.cancel([begun])
        if kind == "dask":
            assert cancelled == [] and executor.result(begun)["status"] in ("ok", batch.NOT_STARTED)
        for spec in job.specs[2:4]:
            assert executor.result(executor.submit(spec))["status"] == batch.NOT_STARTED
    finally:
        executor.close()


def test_memory_is_flat_over_a_200_frame_turntable(tmp_path):
    path = write_job(tmp_path, f"""
size = [32, 24]
[[inputs]]
mesh = "{SPOT.as_posix()}"
[[cameras]]
kind = "turntable"
frames = 200
""")
    r = cli(path, "-o", tmp_path / "out", "--threads", "1", "-q")
    assert r.returncode == 0, r.stderr
    entries = sorted(manifest_lines(tmp_path / "out"), key=lambda e: e["index"])
    assert len(entries) == 200 and len({e["worker"]["pid"] for e in entries}) == 1
    rss20, rss200 = entries[19]["worker"]["rss"], entries[199]["worker"]["rss"]
    if rss20 is None:
        pytest.skip("RSS not measurable on this platform")
    assert abs(rss200 - rss20) < 3 * 2 ** 20, (rss20, rss200)


# --------------------------------------------------------------------- animations, contact sheet
def test_gif_and_mp4_have_one_frame_per_frame(tmp_path):
    path = write_job(tmp_path, f"""
size = [32, 24]
fps = 12
[[inputs]]
mesh = "{SPOT.as_posix()}"
[[cameras]]
kind = "turntable"
frames = 12
[[cameras]]
name = "still"
""")
    import importlib.util
    mp4 = importlib.util.find_spec("imageio_ffmpeg") is not None   # else: pip install 'rasterkern[video]'
    summary = batch.run(path, tmp_path / "out", gif=True, mp4=mp4, progress="quiet")
    assert summary.ok
    gif = tmp_path / "out" / "spot_turntable_base.gif"
    assert sorted(p.name for p in summary.outputs) == ["spot_turntable_base.gif"] + (
        ["spot_turntable_base.mp4"] if mp4 else [])
    frames = iio.imread(gif, index=None)
    assert frames.shape == (12, 24, 32, 3)
    first = iio.imread(tmp_path / "out" / "spot_turntable_base_0000.png").astype(int)
    assert np.abs(frames[0].astype(int) - first).mean() < 4.0   # a 256-colour palette of frame 0
    assert not (tmp_path / "out" / "spot_still_base.gif").exists()   # one frame is no animation
    if not mp4:
        return
    import imageio.v2 as iio2
    reader = iio2.get_reader(tmp_path / "out" / "spot_turntable_base.mp4")
    try:
        assert reader.count_frames() == 12
        assert reader.get_meta_data()["fps"] == 12
    finally:
        reader.close()



@pytest.mark.parametrize("ext", ["exr", "gif", "npy"])
def test_animations_and_sheets_read_frames_of_every_format(tmp_path, ext):
    """Float and GIF frames are read back as the PNG frames are: imageio took an .exr for a
    stack of frames ("claims there are 0 frames") and a .gif for a (1, H, W, 3) stack, and the
    contact sheet of .exr frames came out blank."""
    job = f"""
size = [32, 24]
output = "{{input}}_{{camera}}_{{frame:04d}}.{{ext}}"
[[inputs]]
mesh = "{SPOT.as_posix()}"
[[cameras]]
kind = "turntable"
frames = 3
"""
    png = batch.run(write_job(tmp_path, job.replace("{ext}", "png")), tmp_path / "png",
                    gif=True, contact_sheet=True, progress="quiet")
    other = batch.run(write_job(tmp_path, job.replace("{ext}", ext)), tmp_path / ext,
                      gif=True, contact_sheet=True, progress="quiet")
    assert png.ok and other.ok
    assert sorted(p.name for p in other.outputs) == sorted(p.name for p in png.outputs)
    for a, b in zip(sorted(png.outputs), sorted(other.outputs)):
        want = iio.imread(a, index=None).astype(int)
        got = iio.imread(b, index=None).astype(int)
        assert got.shape == want.shape
        # the same frames, up to 8-bit rounding (exact for PNG's own) and the GIF palette
        assert np.abs(got - want).mean() < (6.0 if ext == "gif" else 0.5)


def test_contact_sheet_lays_out_a_sweep(tmp_path):
    path = write_job(tmp_path, """
size = [32, 24]
[[inputs]]
primitive = "torus"
[[cameras]]
name = "front"
eye = [0.0, 2.0, 3.0]
[sweep]
shading = ["flat", "phong"]
material = { shininess = [4.0, 32.0, 256.0] }
""")
    summary = batch.run(path, tmp_path / "out", contact_sheet=True, progress="quiet")
    sheet_path = tmp_path / "out" / "torus_front_sheet.png"
    assert summary.outputs == [sheet_path]
    sheet = iio.imread(sheet_path)
    gap, label = 2, 13
    assert sheet.shape == (gap + 2 * (24 + label + gap), gap + 3 * (32 + gap), 3)   # 2 rows x 3 columns
    for i, spec in enumerate(batch.load_job(path).specs):
        r, c = divmod(i, 3)
        y, x = gap + r * (24 + label + gap), gap + c * (32 + gap)
        np.testing.assert_array_equal(sheet[y:y + 24, x:x + 32], iio.imread(tmp_path / "out" / spec.id))
    assert sheet[gap + 24:gap + 24 + label].max() > 150                          # labels are drawn


_BALL = 'size = [16, 12]\n[[inputs]]\nname = "ball"\nprimitive = "icosphere"\n'


def test_a_frame_named_as_a_sheet_or_animation_is_refused_before_rendering(tmp_path):
    """The assembled files go where the frames are: one of the same name would overwrite the
    frame (and have it rendered again at every run)."""
    path = write_job(tmp_path, 'output = "{input}_{camera}_{override}.png"\n' + _BALL + """
[[cameras]]
name = "front"
eye = [0.0, 0.3, 2.8]
[[overrides]]
name = "sheet"
shading = "flat"
[[overrides]]
name = "smooth"
""")
    out = tmp_path / "out"
    with pytest.raises(batch.BatchError, match=r"frame 'ball_front_sheet.png' has the name of the "
                                               r"contact sheet 'ball_front_sheet.png'"):
        batch.run(path, out, contact_sheet=True, progress="quiet")
    assert not out.exists()
    clip = write_job(tmp_path, 'output = "{input}_{frame}.gif"\nanimation = "{input}_1"\n' + _BALL
                     + '[[cameras]]\nkind = "turntable"\nframes = 3\n', name="clip.toml")
    with pytest.raises(batch.BatchError, match=r"frame 'ball_1.gif' has the name of the "
                                               r"animation 'ball_1.gif'"):
        batch.run(clip, out, gif=True, progress="quiet")
    # a dry run says so as the run would (it listed every frame as to do and exited 0), and
    # of an output folder that is a file
    r = cli(path, "-o", out, "--contact-sheet", "--dry-run")
    assert r.returncode == 2 and "has the name of the contact sheet" in r.stderr
    (tmp_path / "a-file").write_text("")
    r = cli(path, "-o", tmp_path / "a-file", "--dry-run")
    assert r.returncode == 2 and "is a file" in r.stderr and r.stderr.count("\n") == 1
    assert batch.run(clip, out, progress="quiet").rendered == 3      # (no animation: no clash)


def test_temporary_files_where_the_animations_go_are_removed(tmp_path):
    path = write_job(tmp_path, 'animation = "clips/{input}_{camera}"\n' + _BALL
                     + '[[cameras]]\nkind = "turntable"\nframes = 2\n')
    out = tmp_path / "out"
    stale = out / "clips" / ".ball_turntable.gif.4242.tmp.gif"   # what a kill mid-write leaves
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"GIF89a half")
    batch.run(path, out, gif=True, progress="quiet")
    assert (out / "clips" / "ball_turntable.gif").is_file()
    assert not stale.exists()


# --------------------------------------------------------------------------- scene-file inputs
def test_scene_file_input_with_overrides_on_named_objects(tmp_path):
    from dataclasses import replace

    from rasterkern.scenefile import default_scene_path
    path = write_job(tmp_path, f"""
size = [48, 36]
[[inputs]]
scene = "{default_scene_path().as_posix()}"
[[overrides]]
name = "matte"
objects = ["spot"]
material = {{ ks = 0.0, color = [0.2, 0.8, 0.3] }}
[[overrides]]
name = "flat"
shading = "flat"
[[overrides]]
name = "nobody"
objects = ["teapot"]
shading = "flat"
""")
    summary = batch.run(path, tmp_path / "out", progress="quiet", threads=1)
    assert (summary.rendered, summary.failed) == (2, 1)
    entry = batch.read_manifest(tmp_path / "out")["default_default_nobody_0000.png"]
    assert entry["status"] == "failed" and "no object named 'teapot'" in entry["error"]
    scene = rk.load_scene(default_scene_path())
    cam = scene.camera.with_size(48, 36)
    spot, floor = scene.objects
    matte = rk.Scene(objects=[rk.SceneObject(spot.mesh, replace(spot.material, ks=0.0, color=(0.2, 0.8, 0.3)),
                                             spot.shading, spot.transform, spot.name), floor],
                     lights=scene.lights, ambient=scene.ambient, background=scene.background)
    expected = {"matte": rk.render(matte, cam), "flat": rk.render(scene, cam, shading="flat")}
    for name, frame in expected.items():
        written = iio.imread(tmp_path / "out" / f"default_default_{name}_0000.png")
        np.testing.assert_array_equal(written, to_uint8(frame.color))


def test_a_busy_output_folder_is_refused(tmp_path):
    fcntl = pytest.importorskip("fcntl", reason="no POSIX file locks here")
    path = write_job(tmp_path, "size = [16, 16]\n[[inputs]]\nprimitive = 'icosphere'\n")
    (tmp_path / "out").mkdir()
    with open(tmp_path / "out" / batch.LOCK_FILE, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        with pytest.raises(batch.BatchError, match="in use by another batch"):
            batch.run(path, tmp_path / "out", progress="quiet")
    assert batch.run(path, tmp_path / "out", progress="quiet").rendered == 1


def test_fixed_camera_in_object_units(tmp_path):
    path = write_job(tmp_path, """
[[inputs]]
primitive = "ellipsoid"
params = { radii = [2.0, 1.0, 0.5], center = [5.0, 0.0, 0.0] }
[[cameras]]
name = "side"
units = "object"
eye = [3.0, 0.0, 0.0]
target = [0.0, 0.5, 0.0]
type = "orthographic"
view_height = 1.5
""")
    job = batch.load_job(path)
    scene = batch._load_input(job.specs[0].source, None)
    c = scene.bounds.mean(axis=0)
    r = np.linalg.norm(scene.bounds[1] - scene.bounds[0]) / 2.0
    cam = batch.resolve_camera(job.specs[0].view, 0, scene, (20, 10))
    np.testing.assert_allclose(cam.eye, c + r * np.array([3.0, 0.0, 0.0]))
    np.testing.assert_allclose(cam.target, c + r * np.array([0.0, 0.5, 0.0]))
    assert cam.orthographic and math.isclose(cam.view_height, 1.5 * r)
    assert cam.near < 2.0 * r < 4.0 * r < cam.far      # the whole box lies between the planes


@pytest.mark.parametrize("ext", [".png", ".tif", ".gif", ".webp", ".bmp", ".jpg"])
def test_frames_are_read_back_by_the_library_that_wrote_them(tmp_path, ext):
    """Animations and contact sheets read the frames back: by Pillow, which wrote them, not by
    imageio's vendored TIFF reader (deprecated, to be removed: a warning, then an error)."""
    import warnings
    from rasterkern.output import encode_image
    rng = np.random.default_rng(3)
    image = rng.random((12, 16, 3)).astype(np.float32)
    path = tmp_path / f"frame{ext}"
    path.write_bytes(encode_image(image, ext))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = batch.read_rgb8(path)
    assert got.shape == (12, 16, 3) and got.dtype == np.uint8
    if ext in (".png", ".tif", ".bmp"):
        np.testing.assert_array_equal(got, to_uint8(image))


def test_a_batch_in_this_process_starts_the_background_compile_once_for_its_first_frame(
        tmp_path, monkeypatch):
    """As a command-line render does, a batch rendering in its own process starts compiling
    the raster kernels its first frame needs in a second one (a no-op with a warm cache), once,
    with the frame's overrides applied, and stops it when it ends if it still runs; a first
    frame whose input fails starts nothing."""
    from rasterkern import warmup
    started, cancelled = [], []
    monkeypatch.setattr(warmup, "_start_background", lambda kernels: started.append(kernels))
    monkeypatch.setattr(warmup, "cancel_background_compile", lambda: cancelled.append(True))
    path = write_job(tmp_path, """
size = [32, 24]
[[inputs]]
primitive = "icosphere"
[[overrides]]
shading = "wireframe"
wireframe = "all"
[[cameras]]
kind = "turntable"
frames = 3
""")
    summary = batch.run(batch.load_job(path), tmp_path / "out", progress="quiet")
    assert summary.ok and summary.rendered == 3
    assert started == [{"lines"}]
    assert cancelled == [True]  # (when the batch ends: one no frame waited for is stopped)
    (tmp_path / "bad.obj").write_text("v 0 0 0\nf 1 2 3\n")  # (an index out of range)
    path = write_job(tmp_path, 'size = [32, 24]\n[[inputs]]\nmesh = "bad.obj"\n', "bad.toml")
    summary = batch.run(batch.load_job(path), tmp_path / "bad", progress="quiet")
    assert not summary.ok
    assert started == [{"lines"}]
