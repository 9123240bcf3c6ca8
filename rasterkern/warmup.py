"""``rasterkern warmup``: compile every kernel once so that later processes load them from
Numba's on-disk cache instead of compiling (the first render in a fresh install otherwise pays
the compile time)."""

from __future__ import annotations

import time


def warm(verbose: bool = False) -> float:
    """Render a tiny scene in every mode, both interpolations, both cameras and with culling on
    and off, which compiles (or loads from cache) every kernel specialisation, and with every
    stage on all threads (a tiny frame would run them on one), which compiles the loops that
    hand the kernels to the threads (:mod:`rasterkern.parallel`). Returns seconds."""
    import importlib

    import numpy as np
    import rasterkern as rk
    from .primitives import icosphere

    render_module = importlib.import_module("rasterkern.render")
    serial_below = dict(render_module.SERIAL_BELOW)
    render_module.SERIAL_BELOW.update({stage: 0 for stage in serial_below})
    try:
        return _warm_all(rk, np, icosphere, verbose)
    finally:
        render_module.SERIAL_BELOW.update(serial_below)


def _warm_all(rk, np, icosphere, verbose: bool) -> float:
    t0 = time.perf_counter()
    tess = icosphere(1)
    mesh = rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)
    lights = [rk.PointLight((2.0, 2.0, 3.0), 1.0), rk.DirectionalLight((0.0, -1.0, -1.0), 0.3)]
    cameras = [rk.Camera(eye=(0.0, 0.0, 3.0), width=16, height=16),
               rk.OrthographicCamera(eye=(0.0, 0.0, 3.0), view_height=2.5, width=16, height=16)]
    for cam in cameras:
        for shading in ("wireframe", "flat", "gouraud", "phong", "auto"):
            for interpolation in ("perspective", "affine"):
                for cull in (True, False):
                    frame = rk.render(mesh, cam, lights=lights, shading=shading,
                                      interpolation=interpolation, cull_backfaces=cull)
                    assert np.isfinite(frame.color).all()
                    frame.depth  # (the depth resolve's kernel)
            if verbose:
                print(f"  {type(cam).__name__} {shading}: {time.perf_counter() - t0:.1f} s")
    return time.perf_counter() - t0


def add_arguments(p) -> None:
    p.add_argument("-v", "--verbose", action="store_true", help="print progress")


def run(args) -> int:
    seconds = warm(verbose=args.verbose)
    print(f"kernels ready in {seconds:.1f} s (cached for later runs)")
    return 0
