"""Stability runs in their own processes.

* The adversarial scenes of the stability tests (slivers, near-plane crossings, corners at the
  eye, guard-band clipping, extreme scales, 1-pixel images, lines on the image border, coplanar
  overlaps), rendered with NUMBA_BOUNDSCHECK=1 and a fresh NUMBA_CACHE_DIR, so every kernel is
  recompiled with bounds checks and an out-of-bounds access raises IndexError instead of
  corrupting memory; the same scenes with NUMBA_NUM_THREADS=1 and 2 give the same bytes.
* A long run: 500 frames in one process, a fresh random camera each, half of them through a
  reused Renderer and half through rk.render: resident memory must not grow by 10 MB after the
  warm-up. The time per frame is reported (median of the first and last 100 frames), not
  asserted: the machine is shared.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap

import pytest

ADVERSARIAL = textwrap.dedent('''
    import hashlib, json, os, sys
    import numpy as np
    import rasterkern as rk
    from rasterkern import primitives

    if os.environ.get("NUMBA_BOUNDSCHECK") == "1":
        from numba import njit

        @njit
        def _probe(a, i):
            return a[i]
        try:
            _probe(np.zeros(3), 7)
            sys.exit("NUMBA_BOUNDSCHECK=1 is set but an out-of-bounds index did not raise")
        except IndexError:
            pass

    digests = {}

    def keep(name, frame):
        assert np.isfinite(frame.color).all(), name
        h = hashlib.sha1()
        for a in (frame.color, frame.depth, frame.face_id):
            h.update(np.ascontiguousarray(a).tobytes())
        digests[name] = h.hexdigest()

    rng = np.random.default_rng(1234)
    lights = [rk.PointLight((2.0, 3.0, 4.0), (1.0, 0.9, 0.8)), rk.DirectionalLight((-0.5, -1.0, -0.3), 0.4)]
    mat = rk.Material(ka=0.15, kd=0.55, ks=0.3, shininess=40.0)

    def every_mode(name, mesh, cam, **kw):
        for mode in ("wireframe", "flat", "gouraud", "phong"):
            for cull in (True, False):
                for interp in ("perspective", "affine"):
                    keep(f"{name}.{mode}.{cull}.{interp}",
                         rk.render(mesh, camera=cam, lights=lights, material=mat, shading=mode,
                                   cull_backfaces=cull, interpolation=interp, **kw))
        keep(f"{name}.wire-all", rk.render(mesh, camera=cam, lights=lights, shading="wireframe",
                                           wireframe="all"))

    # slivers, needles, degenerate and sub-pixel triangles in screen space, some on the borders
    W, H = 40, 24
    screen = rk.OrthographicCamera(eye=(W / 2, H / 2, 10.0), target=(W / 2, H / 2, 0.0), up=(0, 1, 0),
                                   view_height=float(H), width=W, height=H, near=1.0, far=20.0)
    tris = []
    for _ in range(300):
        a = np.floor(rng.uniform(-6, 46, 2)) + rng.choice([0.0, 0.5])
        b = np.floor(rng.uniform(-6, 46, 2)) + rng.choice([0.0, 0.5])
        d = b - a
        c = a + rng.uniform(-0.5, 1.5) * d + 10.0 ** rng.uniform(-15, 0.5) * np.array([-d[1], d[0]])
        tris.append([a, b, c])
    tris.append([(0.0, 0.0), (W, 0.0), (W, H)])            # corners exactly on the image corners
    tris.append([(0.0, H), (W, H), (0.0, 0.0)])
    tris.append([(3.5, 3.5), (3.5, 3.5), (9.5, 3.5)])      # degenerate
    tris.append([(5.2, 5.2), (5.3, 5.2), (5.2, 5.3)])      # no pixel centre
    tris = np.array(tris, dtype=np.float64)
    v = np.c_[tris.reshape(-1, 2)[:, 0], H - tris.reshape(-1, 2)[:, 1], rng.uniform(-5, 5, len(tris) * 3)]
    soup = rk.Mesh(v, np.arange(len(v)).reshape(-1, 3), normals=rng.normal(size=v.shape))
    every_mode("soup", soup, screen)

    # triangles around the eye: crossing the near plane, corners at w = 0 and behind the eye
    eye_tris = rng.normal(size=(60, 3, 3))
    eye_tris[::5, 0] = 0.0                                  # a corner exactly at the eye
    eye_tris[1::5, 0, 2] = 1e-300
    ev = eye_tris.reshape(-1, 3)
    around = rk.Mesh(ev, np.arange(len(ev)).reshape(-1, 3), normals=rng.normal(size=ev.shape))
    every_mode("eye", around, rk.Camera(eye=(0, 0, 0), target=(0.2, -0.1, -1), width=32, height=24,
                                        near=1e-3, far=100.0, fov_y=90.0))
    every_mode("eye.narrow", around, rk.Camera(eye=(0, 0, 0), target=(0, 0, -1), width=17, height=9,
                                               near=0.5, far=3.0, fov_y=1.0))

    # the guard band: a huge triangle across the screen, one far outside it
    big = rk.Mesh(np.array([[-1e6, -1e6, -3e5], [1e6, -1e6, 2e5], [0.0, 1e6, -2e5],
                            [1e6, 0.0, -1.0], [1e6 + 1, 0.0, -1.0], [1e6, 1.0, -1.0]]),
                  [[0, 1, 2], [3, 4, 5]])
    every_mode("guard", big, rk.Camera(eye=(0, 0, 0), target=(0, 0, -1), width=33, height=21,
                                       near=0.1, far=1e7))

    # one scene at extreme scales, 1-pixel and 1-row images
    t = primitives.icosphere(2)
    for s in (1e-20, 1e20):
        every_mode(f"scale{s:g}", rk.Mesh(t.vertices * s, t.faces, normals=t.normals),
                   rk.Camera(eye=(0.3 * s, 0.2 * s, 3 * s), width=16, height=16, near=0.1 * s,
                             far=10 * s), )
    ball = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    for w, h in ((1, 1), (1, 37), (53, 1)):
        every_mode(f"size{w}x{h}", ball, rk.Camera(eye=(0.0, 0.3, 2.5), width=w, height=h,
                                                   near=0.1, far=10.0))

    # coplanar overlapping objects and a floor crossing the near plane, in one z-buffer
    pl = primitives.plane(size=20.0, segments=4, center=(0.0, -0.5, 0.0))
    quad = np.array([[-1.0, -0.4, -1.0], [0.6, -0.4, -1.0], [0.6, 0.8, -1.5], [-1.0, 0.8, -1.5]])
    scene = rk.Scene([rk.SceneObject(rk.Mesh(pl.vertices, pl.faces, normals=pl.normals), mat, "gouraud"),
                      rk.SceneObject((quad, [[0, 1, 2], [0, 2, 3]]), mat, "flat"),
                      rk.SceneObject((quad, [[0, 1, 3], [1, 2, 3]]), mat, "phong")],
                     lights=lights, camera=rk.Camera(eye=(0, 0, 2), target=(0, 0, -1), width=48,
                                                     height=32, near=0.3, far=50.0))
    keep("scene", rk.render(scene))
    keep("scene.nocull", rk.render(scene, cull_backfaces=False))
    renderer = rk.Renderer(48, 32)
    for i in range(3):                                       # a reused renderer
        keep(f"scene.reused{i}", renderer.render(scene))
    print(json.dumps(digests))
''')


def run_script(script, env_extra, timeout=900):
    env = dict(os.environ, **env_extra)
    return subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


class _BoundsCheckedRun:
    """The adversarial script with NUMBA_BOUNDSCHECK=1 in a fresh cache: minutes of one core
    compiling every kernel again, needing nothing from the test process. It is started as soon
    as the tests are collected (:func:`start_early`, called by conftest.py), so that it runs
    beside the first tests' compile instead of after them; its output goes to files (no pipe
    to fill while nobody reads it)."""

    def __init__(self):
        self.folder = tempfile.mkdtemp(prefix="rasterkern-boundscheck-")
        self.out = open(os.path.join(self.folder, "stdout"), "w+")
        self.err = open(os.path.join(self.folder, "stderr"), "w+")
        env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_NUM_THREADS="2",
                   NUMBA_CACHE_DIR=os.path.join(self.folder, "cache"))
        self.proc = subprocess.Popen([sys.executable, "-c", ADVERSARIAL], env=env,
                                     stdout=self.out, stderr=self.err, text=True)

    def result(self, timeout=900):
        """(return code, stdout, stderr) once the run has ended."""
        self.proc.wait(timeout=timeout)
        self.out.seek(0)
        self.err.seek(0)
        return self.proc.returncode, self.out.read(), self.err.read()

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.out.close()
        self.err.close()
        shutil.rmtree(self.folder, ignore_errors=True)


_early = []


def start_early(items) -> None:
    """Called once the session's tests are known: start the bounds-checked run if a test that
    reads it is among them."""
    if any("adversarial_runs" in getattr(item, "fixturenames", ()) for item in items):
        _early.append(_BoundsCheckedRun())


def stop_early() -> None:
    """Called at the session's end: stop and remove what start_early started."""
    while _early:
        _early.pop().close()


@pytest.fixture(scope="module")
def adversarial_runs():
    checked = _early[0] if _early else _BoundsCheckedRun()
    procs = {
        "threads1": run_script(ADVERSARIAL, {"NUMBA_NUM_THREADS": "1"}),
        "threads2": run_script(ADVERSARIAL, {"NUMBA_NUM_THREADS": "2"}),
    }
    results = {}
    try:
        for name, proc in procs.items():
            stdout, stderr = proc.communicate(timeout=900)
            results[name] = (proc.returncode, stdout, stderr)
        results["boundscheck"] = checked.result()
    finally:
        if checked not in _early:
            checked.close()
    out = {}
    for name, (code, stdout, stderr) in results.items():
        assert code == 0, f"{name} failed:\n{stderr[-4000:]}"
        out[name] = json.loads(stdout.strip().splitlines()[-1])
    return out


def test_adversarial_scenes_pass_numba_bounds_checks(adversarial_runs):
    # the script checked that an out-of-bounds index raises under NUMBA_BOUNDSCHECK=1, then
    # rendered every frame (158: 9 scenes x 4 modes x culling x interpolation, and more)
    assert len(adversarial_runs["boundscheck"]) == len(adversarial_runs["threads1"]) >= 150


def test_adversarial_scenes_are_the_same_bytes_for_one_and_two_threads(adversarial_runs):
    one, two = adversarial_runs["threads1"], adversarial_runs["threads2"]
    assert one.keys() == two.keys()
    differ = [k for k in one if one[k] != two[k]]
    assert not differ, f"{len(differ)} frames differ between 1 and 2 threads, e.g. {differ[:5]}"
    # bounds checks add branches, not arithmetic: the same bytes again
    checked = adversarial_runs["boundscheck"]
    differ = [k for k in one if one[k] != checked[k]]
    assert not differ, f"{len(differ)} frames differ with bounds checks, e.g. {differ[:5]}"


LONG_RUN = textwrap.dedent('''
    import json, os, time
    import numpy as np
    import rasterkern as rk
    from pathlib import Path

    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    spot = Path(rk.__file__).parent / "data" / "spot.obj"
    import trimesh
    mesh = rk.as_mesh(trimesh.load(str(spot), process=False))
    centre = mesh.bounds.mean(axis=0)
    radius = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])) / 2
    rng = np.random.default_rng(2024)
    renderer = rk.Renderer(96, 72)
    modes = ("flat", "gouraud", "phong", "wireframe")
    times, memory = [], []
    for i in range(500):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        up = (0.0, 1.0, 0.0) if abs(d[1]) < 0.9 else (1.0, 0.0, 0.0)
        dist = radius * rng.uniform(1.2, 6.0)
        cam = rk.Camera(eye=tuple(centre + d * dist), target=tuple(centre + rng.normal(size=3) * 0.1 * radius),
                        up=up, fov_y=float(rng.uniform(20, 90)), width=96, height=72,
                        near=dist * 0.05, far=dist * 4)
        lights = [rk.PointLight(tuple(centre + rng.normal(size=3) * 3 * radius), 1.0)]
        t0 = time.perf_counter()
        if i % 2:
            frame = rk.render(mesh, camera=cam, lights=lights, shading=modes[i % 4])
        else:
            frame = renderer.render(mesh, camera=cam, lights=lights, shading=modes[i % 4])
        times.append(time.perf_counter() - t0)
        assert np.isfinite(frame.color).all()
        memory.append(rss())
    print(json.dumps({"times": times, "rss": memory}))
''')


def test_500_frames_with_random_cameras_do_not_grow_memory():
    proc = run_script(LONG_RUN, {})
    stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr[-4000:]
    data = json.loads(stdout.strip().splitlines()[-1])
    rss, times = data["rss"], data["times"]
    growth = (max(rss[50:]) - rss[50]) / 2**20
    first, last = sorted(times[:100])[50], sorted(times[-100:])[50]
    print(f"\n500 frames: RSS {rss[50] / 2**20:.1f} MB after 50 frames, growth after that "
          f"{growth:.2f} MB; median frame {first * 1e3:.2f} ms (first 100) vs {last * 1e3:.2f} ms "
          f"(last 100), ratio {last / first:.2f}")
    assert growth < 10.0, f"resident memory grew by {growth:.1f} MB over 450 frames"
