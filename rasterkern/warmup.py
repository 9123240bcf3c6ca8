"""``rasterkern warmup``: compile every kernel once so that later processes load them from
Numba's on-disk cache instead of compiling (the first render in a fresh install otherwise pays
the compile time).

Numba compiles on one core. With an empty cache, the command-line renders, a batch rendering
in its own process and ``warmup`` use a second one: :func:`start_background_compile` starts a
process that compiles the raster stage's kernels (about a third of the compile, the row shading
first) into the cache while this process compiles the vertex stage and setup, and
:func:`wait_for_background_compile`, called before the first raster call, waits for it, after
which the raster kernels load from the cache.
"""

from __future__ import annotations

import atexit
import os
import subprocess
import sys
import time
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
# How long the raster stage waits for the background compile before compiling on its own.
BACKGROUND_WAIT_S = 300.0
# Set to 1 to compile everything in this process (no background process).
NO_BACKGROUND_ENV = "RASTERKERN_NO_BACKGROUND_COMPILE"
_background = None  # the running background compile (a Popen), if any


def warm(verbose: bool = False, shaders: bool = False) -> float:
    """Render a tiny scene in every mode, both interpolations, with each camera of
    :func:`_warm_scene` and with culling on and off (a wireframe also with every line drawn),
    which compiles (or loads from cache) every kernel specialisation, and with every stage on
    all threads (a tiny frame would run them on one), which compiles the loops that hand the
    kernels to the threads (:mod:`rasterkern.parallel`). ``shaders``: the kernels of every
    built-in shader too (:data:`rasterkern.shaders.BUILTIN`, per pixel and per vertex;
    each has its own, ~5-10 s to compile). Returns seconds."""
    import importlib

    import numpy as np
    import rasterkern as rk
    from .primitives import icosphere

    render_module = importlib.import_module("rasterkern.render")
    serial_below = dict(render_module.SERIAL_BELOW)
    render_module.SERIAL_BELOW.update({stage: 0 for stage in serial_below})
    try:
        seconds = _warm_all(rk, np, icosphere, verbose)
        if shaders:
            seconds += _warm_shaders(rk, np, icosphere, verbose)
        return seconds
    finally:
        render_module.SERIAL_BELOW.update(serial_below)


def _warm_scene(rk, icosphere):
    """The tiny mesh and the cameras every warm-up renders: perspective and orthographic, which
    see the whole mesh, and one inside it, whose view cuts faces at the near plane (pass 1 and
    setup have kernels of their own for a mesh that needs clipping, see
    :mod:`rasterkern.triangle_setup`)."""
    tess = icosphere(1)
    mesh = rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)
    cameras = [rk.Camera(eye=(0.0, 0.0, 3.0), width=16, height=16),
               rk.OrthographicCamera(eye=(0.0, 0.0, 3.0), view_height=2.5, width=16, height=16),
               rk.Camera(eye=(0.0, 0.0, 0.5), width=16, height=16)]
    return mesh, cameras


def _render_variants(rk, np, mesh, cam, shading, **kwargs) -> list:
    """The frames of ``mesh`` with both interpolations, culling on and off: each its own
    kernel specialisation."""
    frames = []
    for interpolation in ("perspective", "affine"):
        for cull in (True, False):
            frame = rk.render(mesh, cam, shading=shading, interpolation=interpolation,
                              cull_backfaces=cull, **kwargs)
            assert np.isfinite(frame.color).all()
            frames.append(frame)
    return frames


def _warm_all(rk, np, icosphere, verbose: bool) -> float:
    t0 = time.perf_counter()
    mesh, cameras = _warm_scene(rk, icosphere)
    lights = [rk.PointLight((2.0, 2.0, 3.0), 1.0), rk.DirectionalLight((0.0, -1.0, -1.0), 0.3)]
    for cam in cameras:
        for shading in ("wireframe", "flat", "gouraud", "phong", "auto"):
            for frame in _render_variants(rk, np, mesh, cam, shading, lights=lights):
                frame.depth  # (the depth resolve's kernel)
            if shading == "wireframe":  # (every line: drawn by a kernel of its own, no fill)
                _render_variants(rk, np, mesh, cam, shading, lights=lights, wireframe="all")
            if verbose:
                print(f"  {type(cam).__name__} {shading}: {time.perf_counter() - t0:.1f} s")
    # auto classifies a matte material with a kernel of its own (rasterkern.auto)
    frame = rk.render(mesh, cameras[0], lights=lights, shading="auto", material=rk.Material(ks=0.0))
    assert np.isfinite(frame.color).all()
    if verbose:
        print(f"  auto, matte: {time.perf_counter() - t0:.1f} s")
    # the walk over a binary PLY's faces of different lengths (rasterkern.plyfile), over the
    # read-only bytes of a file as there
    from .plyfile import _walk
    _walk(np.frombuffer(bytes([3, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]), np.uint8), 0, 1, 0, 1,
          False, False, 4, 0)
    return time.perf_counter() - t0


def _warm_shaders(rk, np, icosphere, verbose: bool) -> float:
    """Compile the kernels of every built-in shader: per pixel (Phong) and per vertex
    (Gouraud), both interpolations, each camera of :func:`_warm_scene`, culling on and off."""
    from .shaders import BUILTIN
    t0 = time.perf_counter()
    mesh, cameras = _warm_scene(rk, icosphere)
    for name in BUILTIN:
        for cam in cameras:
            for shading in ("gouraud", "phong"):
                _render_variants(rk, np, mesh, cam, shading, shader=name)
        if verbose:
            print(f"  shader {name}: {time.perf_counter() - t0:.1f} s")
    return time.perf_counter() - t0


def add_arguments(p) -> None:
    p.add_argument("-v", "--verbose", action="store_true", help="print progress")
    p.add_argument("--shaders", action="store_true",
                   help="also compile the built-in shaders' kernels (phong, blinn_phong, toon, "
                        "normals, depth: ~5-10 s each)")


def run(args) -> int:
    _start_background(RASTER_KERNELS)
    seconds = warm(verbose=args.verbose, shaders=args.shaders)
    print(f"kernels ready in {seconds:.1f} s (cached for later runs)")
    return 0


# --------------------------------------------------------------------------- the raster stage
# The built-in raster kernels a render may run, by name: the fill of every algorithm but the
# wireframe (one compiled version), the wireframe's fill with its hidden lines, and the line
# drawing of a wireframe with every line drawn (no fill).
RASTER_KERNELS = frozenset({"solid", "wire", "lines"})


def _raster_kernel(name: str):
    """The dispatcher behind a name of RASTER_KERNELS."""
    from . import raster
    return {"solid": raster._fill_part_solid, "wire": raster._fill_part,
            "lines": raster._edges_part}[name]


def raster_kernels_for(scene, shading: str | None = None, wireframe: str = "hidden",
                       shader=None) -> frozenset:
    """The names (of RASTER_KERNELS) of the built-in raster kernels a render of ``scene`` runs,
    with ``render``'s ``shading``, ``wireframe`` and ``shader``: an object with a shader of its
    own has raster kernels of its own, and a wireframe has the built-in ones whatever its
    shader. ``scene``: a :class:`rasterkern.Scene`, or anything else ``render`` takes (one
    object, of ``shading`` or Phong)."""
    objects = getattr(scene, "objects", None)
    if objects is None:  # (a mesh, a trimesh, a (vertices, faces) pair)
        modes = [(shading or "phong", shader)]
    else:
        modes = [(shading or obj.shading, shader if shader is not None else obj.material.shader)
                 for obj in objects]
    needed = set()
    for mode, own_shader in modes:
        if mode == "wireframe":
            needed.add("wire" if wireframe == "hidden" else "lines")
        elif own_shader is None:
            needed.add("solid")
    return frozenset(needed)


def compile_raster_kernels(kernels=RASTER_KERNELS) -> None:
    """Compile (or load from the cache) the built-in raster kernels named in ``kernels`` (see
    RASTER_KERNELS), with arguments of exactly the types :class:`rasterkern.Renderer` passes
    them, but no triangles; on one thread and, when there are more, on all of them (which
    compiles the launch too).

    First, the row shading with the argument types setup passes it: the process that started
    this one reaches setup some 4 s in and then loads it from the cache instead of compiling it
    itself (~2.5 s; the fill needs it too)."""
    import numba
    import numpy as np
    from . import raster
    from . import triangle_setup as ts
    from .camera import Camera
    from .reflection import ROW_SCRATCH_ROWS, pack_lights, pack_material, pack_view, shade_rows
    from .framebuffer import Framebuffer
    from .render import BAND_HEIGHT, WIRE_DEPTH_TOLERANCE, Renderer, _BuiltinKernels
    from .scene import Material, PointLight
    from .shaders import pack_camera

    lights = pack_lights([PointLight((1.0, 1.0, 1.0), 1.0)])
    material = pack_material(Material(), 0.1)
    # the row shading as setup calls it: views of one (ROW_SCRATCH_ROWS, n) block
    # (reflection.row_scratch) and int64 bounds
    block = np.zeros((ROW_SCRATCH_ROWS, 4), np.float32)
    block[0] = 1.0
    shade_rows(block[0:6], np.int64(0), np.int64(1), lights, material,
               pack_view(Camera(width=16, height=16)), block[6:16], block[16:19])

    width = height = 16
    renderer = Renderer(width, height)
    fb = Framebuffer(width, height)
    cam = Camera(width=width, height=height)
    n_bands = (height + BAND_HEIGHT - 1) // BAND_HEIGHT
    band_start = np.zeros(n_bands + 1, np.int64)
    bins = np.zeros(0, np.int32)
    tri_face = np.zeros(0, np.int32)
    tri_xy = np.zeros((0, 6), np.float64)
    tri_rows = np.zeros((0, 2), np.int32)
    tri_flags = np.zeros(0, np.int32)
    tri_normal = np.zeros((0, 3), np.float32)
    tri_planes = np.zeros((0, ts.plane_slots(ts.PHONG, False, True), 3), np.float32)
    view = pack_view(cam)
    camera_block = pack_camera(cam)
    unproject = raster.pack_unprojection(cam, True)
    background = np.zeros(3, np.float32)
    far_key = np.float32(1.0 / cam.far)
    gbuf, gface, gspan, rowwork = renderer._deferred_scratch(True)
    previous = numba.get_num_threads()
    try:
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            # (the fill of every mode but the wireframe; the wireframe's, with its lines,
            # is a kernel of its own)
            for mode in [m for name, m in (("solid", ts.PHONG), ("wire", ts.WIREFRAME))
                         if name in kernels]:
                _BuiltinKernels.fill_triangles(
                    mode, mode != ts.WIREFRAME, BAND_HEIGHT, n_bands, band_start, bins,
                    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes, 0, lights,
                    material, view, camera_block, unproject, background, fb.color, fb.zbuf,
                    fb.face_id, fb.dirty, gbuf, gface, gspan, rowwork, raster.CLEAR_ALL,
                    far_key, np.float32(WIRE_DEPTH_TOLERANCE))
            if "lines" in kernels:
                raster.draw_edges(BAND_HEIGHT, n_bands, band_start, bins, tri_face, tri_xy,
                                  tri_rows, tri_flags, tri_planes, 0,
                                  np.float32(WIRE_DEPTH_TOLERANCE), fb.color, fb.zbuf,
                                  fb.face_id, fb.dirty)
    finally:
        numba.set_num_threads(previous)


def _raster_cached(kernels) -> bool:
    """Whether Numba's cache holds the raster kernels named in ``kernels`` already (their
    index files exist; True when that cannot be told, so that nothing is started on a
    guess)."""
    try:
        return all(os.path.exists(_raster_kernel(name)._cache._cache_file._index_path)
                   for name in kernels)
    except Exception:  # a Numba without these internals
        return True


def start_background_compile(scene=None, *, shading: str | None = None,
                             wireframe: str = "hidden", shader=None) -> bool:
    """If the raster kernels a render needs are not in the cache yet, start a process that
    compiles them there (see the module doc): those a render of ``scene`` with ``render``'s
    ``shading``, ``wireframe`` and ``shader`` runs (:func:`raster_kernels_for`), or without a
    scene the fill of every mode but the wireframe. Returns whether one was started. Nothing
    is started when ``RASTERKERN_NO_BACKGROUND_COMPILE=1``, on a single core, or when one is
    running. One still running when this process exits is stopped
    (:func:`cancel_background_compile`)."""
    kernels = (raster_kernels_for(scene, shading, wireframe, shader) if scene is not None
               else frozenset({"solid"}))
    return _start_background(kernels)


def _start_background(kernels) -> bool:
    """:func:`start_background_compile` for the raster kernels named in ``kernels``."""
    global _background
    if (not kernels or _background is not None or os.environ.get(NO_BACKGROUND_ENV) == "1"
            or (os.cpu_count() or 1) < 2 or _raster_cached(kernels)):
        return False
    cmd = [sys.executable, "-m", "rasterkern.warmup", "--raster", ",".join(sorted(kernels))]
    try:
        # started in the folder this package is imported from: `-m` puts the current folder
        # first on the path, and from a checkout of the sources (as the quick start runs) it
        # compiled that copy's kernels, into that copy's cache, while this process compiled
        # its own again
        _background = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL, cwd=str(_PACKAGE_DIR.parent))
    except OSError:
        return False
    atexit.register(cancel_background_compile)  # (once: registering again replaces nothing)
    return True


def cancel_background_compile() -> None:
    """Stop the background compile, if one is running, and wait for it to end (a kernel it has
    written to the cache stays there: Numba writes each file whole). Called at exit, and by a
    batch when it ends or a frame failed before the raster stage waited for it."""
    global _background
    proc, _background = _background, None
    if proc is not None:
        _stop(proc)


def _stop(proc) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def wait_for_background_compile(meanwhile=None) -> None:
    """Wait (at most BACKGROUND_WAIT_S) for the background compile, if one is running; the
    raster stage then loads its kernels from the cache (or, had it failed, compiles them).

    ``meanwhile``: called first if the background compile is still running, to compile in this
    process what the frame needs later (the vertex shading of a later Gouraud object, say)
    instead of waiting idle: a one-frame render of the built-in scene waited ~1.3 s here and
    then compiled its floor's vertex shading for as long."""
    global _background
    proc = _background
    if proc is None:
        return
    _background = None
    try:
        if meanwhile is not None and proc.poll() is None:
            meanwhile()
        proc.wait(timeout=BACKGROUND_WAIT_S)
    except BaseException as exc:  # meanwhile failed, the wait timed out, or an interrupt
        _stop(proc)  # (stopped, not waited for: a second Ctrl-C must not wait 300 s)
        if not isinstance(exc, subprocess.TimeoutExpired):
            raise


def _main(argv) -> None:
    """python -m rasterkern.warmup --raster NAMES: compile the raster kernels NAMES (a comma
    list of RASTER_KERNELS) into the cache (what :func:`start_background_compile` starts)."""
    usage = "usage: python -m rasterkern.warmup --raster NAME[,NAME...] (of solid, wire, lines)"
    if len(argv) != 2 or argv[0] != "--raster":
        raise SystemExit(usage)
    names = frozenset(name.strip() for name in argv[1].split(",")) - {""}
    if not names:
        raise SystemExit(usage)
    if not names <= RASTER_KERNELS:
        raise SystemExit(f"unknown raster kernels: {', '.join(sorted(names - RASTER_KERNELS))} "
                         f"({usage})")
    exit_with_parent(0.5)
    compile_raster_kernels(names)


def exit_with_parent(every_s: float) -> None:
    """End this process once the process that started it is gone (killed outright, it cannot
    stop this one): a thread looks every ``every_s`` seconds whether this process's parent
    changed, as it does when the parent dies (POSIX). For the background compile and a
    batch's local workers (:mod:`rasterkern.batch`)."""
    import threading
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(every_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="rasterkern-parent-watch", daemon=True).start()


if __name__ == "__main__":
    _main(sys.argv[1:])
