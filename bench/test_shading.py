"""What each shading mode costs in rasterkern: mode × resolution × mesh × threads ×
interpolation, one reused Renderer per size. Run with ``pytest bench/ --benchmark-only``
(``--bench-large`` adds the 1.3M-triangle mesh and 3840×2160)."""

from __future__ import annotations

import numba
import pytest

from rasterkern.benchmark import MODES, build_scene

MESHES = (("small", False), ("bunny", False), ("large", True))
SIZES = (((256, 256), False), ((1024, 1024), False), ((1920, 1080), False),
         ((3840, 2160), True))
CASES = [pytest.param(mesh, size, marks=[pytest.mark.large] if (big_mesh or big_size) else [],
                      id=f"{mesh}-{size[0]}x{size[1]}")
         for mesh, big_mesh in MESHES for size, big_size in SIZES]


@pytest.mark.parametrize("interpolation", ["perspective", "affine"])
@pytest.mark.parametrize("threads", [1, 2], ids=["1t", "2t"])
@pytest.mark.parametrize("mesh,size", CASES)
@pytest.mark.parametrize("mode", MODES)
def test_render(benchmark, bench_mesh, renderer_for, mode, mesh, size, threads, interpolation):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip(f"NUMBA_NUM_THREADS is {numba.config.NUMBA_NUM_THREADS}")
    w, h = size
    bm = bench_mesh(mesh)
    scene = build_scene(bm, mode, w, h)
    renderer = renderer_for(w, h)
    kw = {"interpolation": interpolation, "threads": threads}
    frame = renderer.render(scene, **kw)  # compiles or loads the kernels; not timed
    covered = int(frame.mask.sum())
    benchmark.group = f"{bm.label} {w}x{h} {interpolation} {threads} thread(s)"
    benchmark.extra_info.update({
        "mesh": bm.label, "faces": bm.faces, "size": [w, h], "mode": mode, "threads": threads,
        "interpolation": interpolation, "covered_px": covered,
        "triangles_drawn": int(frame.info["triangles"]),
        "stages_ms_first_frame": {k: v * 1e3 for k, v in frame.info["timings"].items()},
    })
    frame = benchmark(renderer.render, scene, **kw)
    stats = getattr(benchmark, "stats", None)
    if stats is not None and covered:
        benchmark.extra_info["ns_per_covered_px"] = stats.stats.median * 1e9 / covered
    assert int(frame.mask.sum()) == covered  # the timed frames drew the same picture
