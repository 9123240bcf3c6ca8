"""rasterkern against the peers a user would pick instead, on the same scene, camera and
reflection model: Mesa's llvmpipe through moderngl (skipped with a note when EGL/Mesa or
moderngl is missing) and the plain numpy reference rasterizer at a small size. Each group
(``peers <mesh> <size> <mode>``) holds rasterkern and the peers side by side; ``extra_info``
records the PSNR of each peer image against rasterkern's over the pixels both cover."""

from __future__ import annotations

import numpy as np
import pytest

from rasterkern.benchmark import NUMPY_MODES, PEER_MODES, build_scene, gl_draw_loop
from rasterkern.metrics import psnr
from rasterkern.peers.common import peer_inputs

MESHES = (("small", False), ("bunny", False), ("large", True))
SIZES = (((256, 256), False), ((1920, 1080), False), ((3840, 2160), True))
CASES = [pytest.param(mesh, size, marks=[pytest.mark.large] if (big_mesh or big_size) else [],
                      id=f"{mesh}-{size[0]}x{size[1]}")
         for mesh, big_mesh in MESHES for size, big_size in SIZES]
NUMPY_CASE = ("small", (256, 256))


def _psnr(frame, color, mask):
    both = frame.mask & mask
    return float(psnr(frame.color, color, mask=both)) if both.any() else None


@pytest.fixture(scope="module")
def gl_renderer_for():
    """``gl_renderer_for(w, h)``: one llvmpipe renderer per size, the previous one released; on
    as many threads as rasterkern's kernels (as ``rasterkern bench`` runs it)."""
    import numba
    from rasterkern.peers import gl
    ok, why = gl.available()
    if not ok:
        pytest.skip(f"llvmpipe peer unavailable: {why} (pip install '.[peers]' and the Debian "
                    f"packages libegl1 libgl1-mesa-dri libegl-mesa0)")
    live = {}

    def get(w, h):
        if (w, h) not in live:
            for r in live.values():
                r.release()
            live.clear()
            live[(w, h)] = gl.GLRenderer(w, h, threads=numba.get_num_threads())
        return live[(w, h)]

    yield get
    for r in live.values():
        r.release()


@pytest.mark.parametrize("mesh,size", CASES)
@pytest.mark.parametrize("mode", PEER_MODES)
def test_rasterkern(benchmark, bench_mesh, renderer_for, mode, mesh, size):
    w, h = size
    bm = bench_mesh(mesh)
    scene = build_scene(bm, mode, w, h)
    renderer = renderer_for(w, h)
    frame = renderer.render(scene)
    benchmark.group = f"peers {bm.label} {w}x{h} {mode}"
    benchmark.extra_info.update({"renderer": "rasterkern", "covered_px": int(frame.mask.sum())})
    benchmark(renderer.render, scene)


@pytest.mark.parametrize("mesh,size", CASES)
@pytest.mark.parametrize("mode", PEER_MODES)
def test_llvmpipe(benchmark, bench_mesh, renderer_for, gl_renderer_for, mode, mesh, size):
    w, h = size
    bm = bench_mesh(mesh)
    scene = build_scene(bm, mode, w, h)
    glr = gl_renderer_for(w, h)
    frame = renderer_for(w, h).render(scene)
    out = glr.render(**peer_inputs(scene.objects[0], scene.camera, scene.lights, scene.ambient),
                     mode=mode)
    benchmark.group = f"peers {bm.label} {w}x{h} {mode}"
    benchmark.extra_info.update({"renderer": glr.renderer, "covered_px": int(out["mask"].sum()),
                                 "psnr_db_vs_rasterkern": _psnr(frame, out["color"], out["mask"])})
    with gl_draw_loop(glr, scene, mode) as draw:
        draw()  # shader JIT; not timed
        benchmark(draw)


@pytest.mark.parametrize("mode", NUMPY_MODES)  # (the numpy reference draws no wireframe)
def test_numpy_reference(benchmark, bench_mesh, renderer_for, mode):
    from rasterkern.peers.numpy_raster import render_reference
    mesh, (w, h) = NUMPY_CASE
    bm = bench_mesh(mesh)
    scene = build_scene(bm, mode, w, h)
    frame = renderer_for(w, h).render(scene)
    kw = peer_inputs(scene.objects[0], scene.camera, scene.lights, scene.ambient)
    kw.pop("ortho")
    benchmark.group = f"peers {bm.label} {w}x{h} {mode}"
    ref = benchmark.pedantic(render_reference, kwargs=dict(kw, width=w, height=h, mode=mode),
                             rounds=3, iterations=1)
    decided = ref["mask"] & ~ref["edge_tie"]
    benchmark.extra_info.update({"renderer": "numpy reference (float64)",
                                 "covered_px": int(ref["mask"].sum()),
                                 "psnr_db_vs_rasterkern": _psnr(frame, ref["color"], decided)})
    assert np.any(decided)
