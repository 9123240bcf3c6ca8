"""rasterkern.warmup: the raster kernels compiled ahead (in the background process a cold
command-line run starts) are the very versions a render uses, and a cold run with the
background compile renders the same image."""

import importlib
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import rasterkern as rk
from rasterkern import primitives, warmup

_SAME_VERSIONS = r'''
import importlib
import numba
import rasterkern as rk
from rasterkern import parallel, raster, reflection, warmup
render = importlib.import_module("rasterkern.render")  # (rk.render is the function)
from rasterkern.primitives import icosphere

# the kernels run_parts calls (their callees are linked into them, and a version loaded
# from the cache brings them along), and the row shading, compiled first for setup's call
watched = [raster._fill_part, raster._fill_part_solid, raster._edges_part, reflection.shade_rows]
warmup.compile_raster_kernels()
before = [len(d.overloads) for d in watched]
launches = sum(1 for key in parallel._ADDRESSES if key[0] in watched)
assert min(before) >= 1, before
render.SERIAL_BELOW.update({stage: 0 for stage in render.SERIAL_BELOW})
tess = icosphere(2)
mesh = rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)
for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
    for shading in ("wireframe", "flat", "gouraud", "phong", "auto"):
        frame = rk.render(mesh, rk.Camera(width=40, height=30), shading=shading, threads=threads)
        assert frame.mask.any()
after = [len(d.overloads) for d in watched]
assert after == before, (before, after)
assert sum(1 for key in parallel._ADDRESSES if key[0] in watched) == launches
print("same versions")
'''


def test_the_precompiled_raster_kernels_are_the_ones_a_render_uses(tmp_path):
    script = tmp_path / "same_versions.py"
    script.write_text(_SAME_VERSIONS)
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, str(script)], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "same versions" in proc.stdout


_WARM_COVERS = r'''
import importlib
import sys
import numpy as np
from numba.core.registry import CPUDispatcher
import rasterkern as rk
from rasterkern import primitives, warmup
render = importlib.import_module("rasterkern.render")

def versions():
    """Every compiled version of every kernel in the package, by kernel."""
    found = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("rasterkern"):
            for value in vars(module).values():
                if isinstance(value, CPUDispatcher):
                    found[value] = len(value.overloads)
    return found

warmup.warm()
before = versions()
from rasterkern import triangle_setup as ts
count_triangles = ts.count_triangles
kernels_used = []
def spy(*args):
    kernels_used.append(args[12])  # (clipping: the kernels that clip)
    return count_triangles(*args)
ts.count_triangles = spy
render.SERIAL_BELOW.update({stage: 0 for stage in render.SERIAL_BELOW})  # (every thread)
ball = primitives.icosphere(subdivisions=2)
floor = primitives.plane(size=40.0, segments=4)
for mesh, cam, clipped in [
        (ball, rk.Camera(eye=(0.0, 0.5, 2.5), width=24, height=20), False),   # all in view
        (floor, rk.Camera(eye=(0.0, 1.0, 4.0), width=24, height=20), True),  # near plane, guard
        (floor, rk.OrthographicCamera(eye=(0.0, 1.0, 4.0), view_height=3.0, width=24, height=20),
         True),
        (ball, rk.Camera(eye=(0.0, 0.0, 1.6), width=24, height=20), False)]:  # past the sides
    mesh = rk.Mesh(mesh.vertices, mesh.faces, normals=mesh.normals)
    for shading, style in (("wireframe", "hidden"), ("wireframe", "all"), ("flat", "hidden"),
                           ("gouraud", "hidden"), ("phong", "hidden"), ("auto", "hidden")):
        for interpolation in ("perspective", "affine"):
            for cull in (True, False):
                frame = rk.render(mesh, cam, shading=shading, interpolation=interpolation,
                                  cull_backfaces=cull, wireframe=style)
                assert frame.mask.any(), (shading, clipped)
                assert kernels_used.pop() == clipped
after = versions()
grown = sorted(d.py_func.__qualname__ for d, n in after.items() if n != before.get(d, 0))
assert not grown, grown
print("nothing compiled")
'''


def test_warmup_compiles_what_renders_that_need_clipping_and_renders_that_do_not_use():
    """After ``rasterkern warmup``, a process compiles nothing more: not for a mesh in view,
    one past the image's sides, or one cut by the near plane and the guard band (pass 1 and
    setup have kernels with and without clipping), in any mode (a wireframe's lines hidden or
    all drawn), interpolation or camera."""
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", _WARM_COVERS], env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "nothing compiled" in proc.stdout


def test_no_background_compile_when_cached_or_turned_off(monkeypatch):
    monkeypatch.setattr(warmup, "_raster_cached", lambda *needed: True)
    assert warmup.start_background_compile() is False
    monkeypatch.setattr(warmup, "_raster_cached", lambda *needed: False)
    monkeypatch.setenv(warmup.NO_BACKGROUND_ENV, "1")
    assert warmup.start_background_compile() is False
    assert warmup._background is None
    warmup.wait_for_background_compile()  # nothing to wait for


def test_the_background_compile_imports_this_package_not_one_in_the_current_folder(monkeypatch, tmp_path):
    """`python -m` puts the current folder first on the path: started in a checkout of the
    sources (as the quick start runs), the background process imported that copy, compiled
    its kernels into that copy's cache, and this process compiled its own all the same."""
    started = []
    monkeypatch.setattr(warmup, "_raster_cached", lambda *needed: False)
    monkeypatch.delenv(warmup.NO_BACKGROUND_ENV, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(warmup, "_background", None)
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kwargs: started.append((cmd, kwargs)) or "process")
    (tmp_path / "rasterkern").mkdir()
    (tmp_path / "rasterkern" / "__init__.py").write_text("raise SystemExit('the wrong copy')\n")
    monkeypatch.chdir(tmp_path)
    assert warmup.start_background_compile() is True
    (cmd, kwargs), = started
    assert cmd[1:3] == ["-m", "rasterkern.warmup"]
    assert Path(kwargs["cwd"]) == Path(rk.__file__).resolve().parent.parent


class _StillRunning:
    """Stands for a background compile that is still running."""

    def __init__(self):
        self.waited = 0

    def poll(self):
        return None

    def wait(self, timeout=None):
        self.waited += 1
        return 0


def test_while_the_background_compiles_a_later_objects_vertex_shading_compiles_here(monkeypatch):
    """The first raster call, waiting for the background compile, first calls the vertex
    shading of the later Gouraud object for no vertex (which compiles it with the real call's
    types), on the threads the real call will run on; the raster still runs on the frame's
    threads, and the image is the one drawn without a background compile."""
    render_module = importlib.import_module("rasterkern.render")
    shaded, fills = [], []
    shade_vertices = render_module._BuiltinKernels.shade_vertices
    fill_triangles = render_module._BuiltinKernels.fill_triangles

    def record_shading(*args):
        shaded.append((args[0].shape[0], numba.get_num_threads()))
        return shade_vertices(*args)

    def record_fill(*args):
        fills.append(numba.get_num_threads())
        return fill_triangles(*args)

    monkeypatch.setattr(render_module._BuiltinKernels, "shade_vertices",
                        staticmethod(record_shading))
    monkeypatch.setattr(render_module._BuiltinKernels, "fill_triangles", staticmethod(record_fill))
    ball = primitives.icosphere(subdivisions=2, radius=0.6)
    floor = primitives.plane(size=4.0, segments=2, center=(0.0, -0.6, 0.0))
    scene = rk.Scene(objects=[
        rk.SceneObject(rk.Mesh(ball.vertices, ball.faces, normals=ball.normals), rk.Material(),
                       "phong"),
        rk.SceneObject(rk.Mesh(floor.vertices, floor.faces, normals=floor.normals),
                       rk.Material(ks=0.0), "gouraud")],
        camera=rk.Camera(eye=(0.0, 1.0, 3.0), width=160, height=120))  # (raster: every thread)
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    background = _StillRunning()
    monkeypatch.setattr(warmup, "_background", background)
    frame = rk.Renderer(160, 120).render(scene, threads=threads)
    assert background.waited == 1 and warmup._background is None
    # for no vertex, on one thread (nine vertices: render.SERIAL_BELOW), then for the floor's
    assert shaded == [(0, 1), (9, 1)]
    assert fills == [threads, threads]
    again = rk.Renderer(160, 120).render(scene, threads=threads)  # (no background now)
    assert len(shaded) == 3 and fills == [threads] * 4
    assert np.array_equal(frame.color, again.color)
    assert np.array_equal(frame.face_id, again.face_id)


def test_a_cold_command_line_render_compiles_in_two_processes_and_draws_the_same(tmp_path):
    """Empty cache: the run starts the background compile, which fills the cache with the raster
    kernels; the image is the one a run with everything compiled in one process draws."""
    exe = [sys.executable, "-m", "rasterkern", "render", "--size", "64x48"]
    cold = tmp_path / "cold"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cold))
    env.pop(warmup.NO_BACKGROUND_ENV, None)
    proc = subprocess.run(exe + ["-o", str(tmp_path / "a.png")], env=env, capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert any(p.name.startswith("raster._fill_part_solid") and p.suffix == ".nbi"
               for p in cold.rglob("*")), "the raster kernel is not in the cache"
    one = dict(os.environ, **{warmup.NO_BACKGROUND_ENV: "1"})  # the usual (warm) cache
    proc = subprocess.run(exe + ["-o", str(tmp_path / "b.png")], env=one, capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    import imageio.v3 as iio
    assert np.array_equal(iio.imread(tmp_path / "a.png"), iio.imread(tmp_path / "b.png"))


def test_warmup_with_shaders_renders_every_built_in_shader_both_ways(monkeypatch):
    """--shaders: each built-in shader per pixel and per vertex, with each camera (one of them
    cutting faces at the near plane), both interpolations, culling on and off (the renders
    themselves are tested elsewhere)."""
    from rasterkern.shaders import BUILTIN
    calls = []

    class _Frame:
        color = np.zeros((1, 1, 3), np.float32)

    def fake_render(mesh, cam, **kw):
        calls.append((kw["shader"], kw["shading"], type(cam).__name__, tuple(cam.eye),
                      kw["interpolation"], kw["cull_backfaces"]))
        return _Frame()

    monkeypatch.setattr(rk, "render", fake_render)
    warmup._warm_shaders(rk, np, primitives.icosphere, verbose=False)
    assert len(calls) == len(set(calls)) == len(BUILTIN) * 24  # (three cameras)
    assert {c[0] for c in calls} == set(BUILTIN) and {c[1] for c in calls} == {"gouraud", "phong"}
    from rasterkern import cli
    assert cli.build_parser().parse_args(["warmup", "--shaders"]).shaders


_TWO_OBJECTS = """
[camera]
eye = [0.0, 0.0, 4.0]
width = 32
height = 24
[[objects]]
primitive = "icosphere"
params = {{ subdivisions = 1, center = [-1.0, 0.0, 0.0] }}
shading = "{first}"
material = {{ {material} }}
[[objects]]
primitive = "icosphere"
params = {{ subdivisions = 1, center = [1.0, 0.0, 0.0] }}
shading = "{second}"
"""


def test_the_background_compile_builds_the_raster_kernels_the_scene_needs(monkeypatch, tmp_path):
    """The wireframe's fill only for a wireframe with hidden lines, the line drawing only for
    one with every line drawn, the other modes' fill only for an object without a shader of
    its own (a shader has kernels of its own); ``shading`` stands for every object's mode. The
    command line passes its scene and options."""
    from rasterkern import cli
    from rasterkern.scenefile import load_scene
    cases = [  # (first, its material, second, shading, wireframe): the kernels
        (("phong", "ks = 0.3", "gouraud", None, "hidden"), {"solid"}),
        (("phong", "ks = 0.3", "gouraud", "wireframe", "hidden"), {"wire"}),
        (("phong", "ks = 0.3", "gouraud", "wireframe", "all"), {"lines"}),
        (("wireframe", "ks = 0.3", "flat", None, "hidden"), {"wire", "solid"}),
        (("phong", 'shader = "toon"', "wireframe", None, "hidden"), {"wire"}),
        (("gouraud", 'shader = "toon"', "phong", None, "hidden"), {"solid"}),
        (("phong", 'shader = "toon"', "phong", "auto", "hidden"), {"solid"}),
    ]
    path = tmp_path / "scene.toml"
    for (first, material, second, shading, style), kernels in cases:
        path.write_text(_TWO_OBJECTS.format(first=first, material=material, second=second))
        assert warmup.raster_kernels_for(load_scene(path), shading, style) == kernels
    started = []
    monkeypatch.setattr(warmup, "_start_background", lambda kernels: started.append(kernels))
    path.write_text(_TWO_OBJECTS.format(first="phong", material="ks = 0.3", second="flat"))
    assert cli.main(["render", str(path), "--shading", "wireframe", "--wireframe", "all",
                     "-o", str(tmp_path / "out.png")]) == 0
    assert started == [{"lines"}]
    warmup.start_background_compile()  # (no scene: the fill of every mode but the wireframe)
    assert started[-1] == {"solid"}


_CACHED = r'''
import sys
from rasterkern import warmup
print(sorted(name for name in warmup.RASTER_KERNELS if warmup._raster_cached({name})))
'''


def test_the_background_process_compiles_the_kernels_it_is_named_into_the_cache(tmp_path):
    """``python -m rasterkern.warmup --raster NAMES`` (what the background compile runs)
    compiles those raster kernels and no other fill into the cache, which is then found to
    hold them; a name it does not know is refused."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    exe = [sys.executable, "-m", "rasterkern.warmup", "--raster"]
    proc = subprocess.run(exe + ["lines"], env=env, capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = subprocess.run([sys.executable, "-c", _CACHED], env=env, capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip() == "['lines']"
    proc = subprocess.run(exe + ["lines,shiny"], env=env, capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)
    assert proc.returncode != 0 and "unknown raster kernels: shiny" in proc.stderr


@pytest.mark.parametrize("argv", [[], ["--raster"], ["--raster", ""], ["--raster", " , "],
                                  ["--raster", "solid", "--verbose"], ["--raster=solid"]])
def test_the_background_process_refuses_arguments_that_name_no_kernels(argv, monkeypatch):
    """Arguments that name no raster kernel, or more than the list, are a usage error, not a
    run that compiles nothing; the names may carry spaces."""
    compiled = []
    monkeypatch.setattr(warmup, "compile_raster_kernels", compiled.append)
    with pytest.raises(SystemExit, match="usage: python -m rasterkern.warmup --raster"):
        warmup._main(argv)
    warmup._main(["--raster", " lines, solid,,lines"])
    assert compiled == [{"lines", "solid"}]


class _Compiling:
    """Stands for a background compile still running, until killed."""

    def __init__(self):
        self.killed = False

    def poll(self):
        return 0 if self.killed else None

    def kill(self):
        self.killed = True

    def wait(self, timeout=None):
        if not self.killed:
            raise subprocess.TimeoutExpired("compile", timeout)
        return -9


def test_an_interrupt_while_waiting_stops_the_background_compile_instead_of_waiting(monkeypatch):
    """Ctrl-C during the work done meanwhile stops the background process at once (it used to
    be waited for, up to BACKGROUND_WAIT_S); a wait that times out stops it too; and
    cancel_background_compile, called at exit and when a batch ends, stops one no frame
    waited for."""
    for meanwhile, raised in ((lambda: (_ for _ in ()).throw(KeyboardInterrupt), KeyboardInterrupt),
                              (None, None)):
        proc = _Compiling()
        monkeypatch.setattr(warmup, "_background", proc)
        if raised:
            with pytest.raises(raised):
                warmup.wait_for_background_compile(meanwhile)
        else:
            warmup.wait_for_background_compile(meanwhile)  # (times out: stopped, not raised)
        assert proc.killed and warmup._background is None
    proc = _Compiling()
    monkeypatch.setattr(warmup, "_background", proc)
    warmup.cancel_background_compile()
    assert proc.killed and warmup._background is None
    warmup.cancel_background_compile()  # (none running: nothing to do)


def test_the_kernels_for_what_render_takes_besides_a_scene():
    """A mesh is one object, of ``shading`` or Phong; ``shader=`` stands for every object's
    shader, as in render."""
    mesh = _mesh()
    assert warmup.raster_kernels_for(mesh) == {"solid"}
    assert warmup.raster_kernels_for(mesh, "wireframe", "all") == {"lines"}
    assert warmup.raster_kernels_for(mesh, shader="toon") == set()
    scene = rk.Scene(objects=[rk.SceneObject(mesh, rk.Material(), "phong"),
                              rk.SceneObject(mesh, rk.Material(), "wireframe")])
    assert warmup.raster_kernels_for(scene, shader="toon") == {"wire"}
    assert warmup.raster_kernels_for(scene) == {"wire", "solid"}


def _mesh():
    tess = primitives.icosphere(1)
    return rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)


_STARTS_AND_SLEEPS = r"""
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-m", "rasterkern.warmup", "--raster", "solid"])
print(child.pid, flush=True)
time.sleep(120)
"""


def _gone(pid: int) -> bool:
    """Whether process ``pid`` has ended (a zombie no one reaps counts as ended)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            return any(line.split()[1:2] == ["Z"] for line in fh if line.startswith("State:"))
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
def test_the_background_process_ends_when_the_process_that_started_it_is_killed(tmp_path):
    """Killed outright (SIGKILL), the process that started a background compile cannot stop
    it; the background process then ends itself within about a second instead of compiling
    on (it used to run to the end of its compile, ~15 s)."""
    import time
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))  # (empty: it compiles)
    parent = subprocess.Popen([sys.executable, "-c", _STARTS_AND_SLEEPS], env=env,
                              stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    child = int(parent.stdout.readline())
    time.sleep(1.5)  # (importing and compiling by now)
    assert not _gone(child)
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 10.0
    while not _gone(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _gone(child)
