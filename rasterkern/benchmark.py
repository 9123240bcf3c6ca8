"""``rasterkern bench``: what each shading algorithm costs, where the time goes, and how
rasterkern stands against the renderers a user would pick instead — all measured in one run.

For every case (mesh × image size × mode) a :class:`rasterkern.Renderer` is reused frame after
frame: a few untimed warm-up frames, then ``repeats`` timed ones, taking turns with llvmpipe's
frames of the same scene where it is measured; the median and the spread (quartiles, min, max)
are kept, with the per-stage split from ``Frame.info["timings"]`` and the
number of covered pixels. From the cases the run derives

* ms per frame and ns per covered pixel for each mode;
* the Phong/Gouraud cost ratio per frame, per covered pixel of the raster stage and from the
  fitted per-pixel coefficient — set against the lecture's claim of about 3×;
* a cost model ``time ≈ a·triangles + b·covered_pixels + c`` per mode (least squares);
* thread scaling 1 → 2 (``numba.set_num_threads`` via ``Renderer.render(threads=...)``);
* JIT compile time cold (a fresh ``NUMBA_CACHE_DIR``) and warm (cache hit), each in its own
  process, and the wall time of a warm ``rasterkern render``;
* the peers on the same scene, camera and reflection model: Mesa's llvmpipe through moderngl
  (:mod:`rasterkern.peers.gl`) and the plain numpy reference rasterizer
  (:mod:`rasterkern.peers.numpy_raster`) at a small size, with time ratios rasterkern/peer and the
  PSNR over covered pixels between each peer image and rasterkern's (the same work is compared).

Importing this module compiles nothing; matplotlib (the ``bench`` extra) is imported only to
draw the chart.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = [
    "MODES", "PEER_MODES", "NUMPY_MODES", "STAGES", "BenchConfig", "BenchMesh", "quick_config",
    "full_config",
    "build_mesh", "build_scene", "parse_size", "parse_sizes", "time_frames", "summarize",
    "fit_cost_model", "run_benchmark", "format_report", "format_markdown", "write_json",
    "write_chart",
    "machine_info", "shared_mesh_dir", "gl_draw_loop",
]

MODES = ("wireframe", "flat", "gouraud", "phong", "mixed")
PEER_MODES = ("wireframe", "flat", "gouraud", "phong")  # llvmpipe (hidden-line wireframe too)
NUMPY_MODES = ("flat", "gouraud", "phong")  # the numpy reference
# Frame.info["timings"] keys in pipeline order (a stage the renderer does not report is left out)
STAGES = ("clear", "vertex", "setup", "binning", "raster", "resolve")
SIZE_ALIASES = {"256": (256, 256), "1024": (1024, 1024), "1080p": (1920, 1080),
                "4k": (3840, 2160), "2160p": (3840, 2160)}
FULL_SIZES = ((256, 256), (1024, 1024), (1920, 1080), (3840, 2160))
QUICK_SIZES = ((256, 256), (1920, 1080))
FULL_MESHES = ("small", "bunny", "large")
QUICK_MESHES = ("small", "bunny")
MESH_CHOICES = {
    "small": "icosphere level 3 (1,280 triangles)",
    "bunny": "the Stanford bunny (69,451 triangles) from the shared meshes folder; "
             "icosphere level 6 (81,920) if it is missing",
    "large": "icosphere level 8 (1,310,720 triangles)",
    "icoN": "icosphere level N (20·4^N triangles), N = 0..9",
    "PATH": "any mesh file trimesh reads (.obj, .ply, .stl, .glb, .off)",
}
MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
BUNNY_FILE = "stanford-bunny.obj"
BUNNY_FALLBACK_LEVEL = 6
HEADLINE = ("bunny", (1920, 1080))
# Rounds of the 1 -> 2 thread measurement: each round times a few frames at each thread count
# (after one untimed frame: the first frame after a switch pays for the switch).
SCALING_ROUNDS = 5
LECTURE_PHONG_OVER_GOURAUD = 3.0
SCHEMA = "rasterkern-bench/1"

# One material, one ambient term, the default two lights framing the mesh: the same for every
# case and every peer.
MATERIAL = {"ka": 0.15, "kd": 0.6, "ks": 0.35, "shininess": 32.0, "color": (0.9, 0.72, 0.55),
            "specular_color": (1.0, 1.0, 1.0)}
AMBIENT = 0.3


# ------------------------------------------------------------------------------------ config
@dataclass
class BenchConfig:
    """What one ``rasterkern bench`` run measures.

    ``numpy_mesh`` / ``numpy_size``: the one small case the (slow) numpy reference renders.
    ``jit`` / ``e2e`` / ``scaling``: the compile-time processes, the end-to-end
    ``rasterkern render`` processes, and the 1 → 2 thread measurement.
    """

    modes: tuple = MODES
    sizes: tuple = FULL_SIZES
    meshes: tuple = FULL_MESHES
    repeats: int = 7
    warmup: int = 2
    interpolation: str = "perspective"
    peers: bool = True
    numpy_mesh: str = "small"
    numpy_size: tuple = (256, 256)
    numpy_repeats: int = 3
    scaling: bool = True
    floor: bool = True
    jit: bool = True
    e2e: bool = True
    e2e_runs: int = 3
    mesh_dir: str | None = None
    quick: bool = False


def full_config(**overrides) -> BenchConfig:
    """Every mode at 256², 1024², 1920×1080 and 3840×2160 on the 1k mesh, the bunny and 1.3M."""
    return replace(BenchConfig(), **overrides)


def quick_config(**overrides) -> BenchConfig:
    """The small set ``--quick`` runs (under a minute on 2 cores, including the cold compile)."""
    base = BenchConfig(sizes=QUICK_SIZES, meshes=QUICK_MESHES, repeats=3, warmup=1,
                       numpy_repeats=1, e2e_runs=2, quick=True)
    return replace(base, **overrides)


# ------------------------------------------------------------------------------------ parsing
def parse_size(text: str) -> tuple:
    """'640x480' -> (640, 480); '256' -> (256, 256); aliases 1080p, 4k."""
    t = str(text).strip().lower()
    if t in SIZE_ALIASES:
        return SIZE_ALIASES[t]
    m = re.fullmatch(r"(\d+)\s*(?:x\s*(\d+))?", t)
    if not m:
        raise ValueError(f"size must look like 1920x1080, 256 (square), 1080p or 4k; got {text!r}")
    w = int(m.group(1))
    h = int(m.group(2)) if m.group(2) else w
    if w < 1 or h < 1:
        raise ValueError(f"size must be at least 1x1, got {text!r}")
    return (w, h)


def parse_sizes(text: str) -> tuple:
    sizes = tuple(parse_size(s) for s in _split_list(text, "--sizes"))
    return tuple(dict.fromkeys(sizes))


def parse_modes(text: str) -> tuple:
    modes = _split_list(text, "--modes")
    for m in modes:
        if m not in MODES:
            raise ValueError(f"--modes: unknown mode {m!r} (choose from {', '.join(MODES)})")
    return tuple(dict.fromkeys(modes))


def parse_meshes(text: str) -> tuple:
    names = _split_list(text, "--meshes")
    for n in names:
        _check_mesh_name(n)
    return tuple(dict.fromkeys(names))


def _split_list(text: str, option: str) -> list:
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    if not items:
        raise ValueError(f"{option}: give a comma-separated list, got {text!r}")
    return items


def _check_mesh_name(name: str) -> None:
    if name in ("small", "bunny", "large"):
        return
    m = re.fullmatch(r"ico(\d+)", name)
    if m:
        if int(m.group(1)) > 9:
            raise ValueError(f"--meshes: icosphere level must be 0..9, got {name!r}")
        return
    if Path(name).suffix.lower() in MESH_EXTENSIONS:
        if not Path(name).is_file():
            raise ValueError(f"--meshes: mesh file {name!r} does not exist")
        return
    raise ValueError(f"--meshes: unknown mesh {name!r} (choose from small, bunny, large, icoN "
                     f"or a mesh file path)")


# ------------------------------------------------------------------------------------ meshes
def shared_mesh_dir() -> Path:
    """The shared meshes folder next to the repository (``<repo>/../shared/meshes``)."""
    return Path(__file__).resolve().parents[2] / "shared" / "meshes"


@dataclass
class BenchMesh:
    """A mesh the benchmark renders: ``name`` as asked for, ``label`` for tables and charts."""

    name: str
    label: str
    mesh: object
    source: str
    note: str | None = None
    _halves: tuple | None = field(default=None, repr=False)

    @property
    def faces(self) -> int:
        return int(len(self.mesh.faces))

    @property
    def vertices(self) -> int:
        return int(len(self.mesh.vertices))

    def halves(self) -> tuple:
        """The mesh split in two at the median centroid x (for the "mixed" mode), cached."""
        if self._halves is None:
            self._halves = _split_mesh(self.mesh)
        return self._halves


def _icosphere_mesh(level: int):
    import rasterkern as rk
    from .primitives import icosphere
    tess = icosphere(level)
    return rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)


def build_mesh(name: str, mesh_dir=None) -> BenchMesh:
    """The mesh called ``name`` (see ``MESH_CHOICES``). A missing bunny falls back to an
    icosphere of about the same size, with a note saying so."""
    _check_mesh_name(name)
    if name == "small":
        return BenchMesh(name, "small", _icosphere_mesh(3), "icosphere level 3")
    if name == "large":
        return BenchMesh(name, "ico8", _icosphere_mesh(8), "icosphere level 8")
    m = re.fullmatch(r"ico(\d+)", name)
    if m:
        level = int(m.group(1))
        return BenchMesh(name, name, _icosphere_mesh(level), f"icosphere level {level}")
    if name == "bunny":
        folder = Path(mesh_dir) if mesh_dir else shared_mesh_dir()
        path = folder / BUNNY_FILE
        if path.is_file():
            return BenchMesh(name, "bunny", _load_mesh_file(path), BUNNY_FILE)
        note = (f"{BUNNY_FILE} not found in {folder} (pass --mesh-dir DIR, or --meshes "
                f"path/to/{BUNNY_FILE}); icosphere level {BUNNY_FALLBACK_LEVEL} "
                f"({20 * 4 ** BUNNY_FALLBACK_LEVEL:,} triangles) stands in for the bunny")
        return BenchMesh(name, f"ico{BUNNY_FALLBACK_LEVEL}*", _icosphere_mesh(BUNNY_FALLBACK_LEVEL),
                         f"icosphere level {BUNNY_FALLBACK_LEVEL} (bunny missing)", note)
    path = Path(name)
    label = "bunny" if path.name == BUNNY_FILE else path.stem
    return BenchMesh(name, label, _load_mesh_file(path), path.name)


def _load_mesh_file(path: Path):
    """The mesh of a file, as trimesh loads it (every node merged); a file trimesh cannot read
    is a ValueError naming it."""
    import trimesh
    import rasterkern as rk
    if path.suffix.lower() == ".obj":
        from .objfile import read_simple_obj
        try:
            read_simple_obj(path)  # (refuses the index 0, which trimesh reads as the last vertex)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
    from .scenefile import load_with_trimesh
    try:
        loaded = load_with_trimesh(path, force="mesh")
    except ValueError as exc:
        raise ValueError(f"{path}: cannot load it: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"{path}: holds no triangle mesh")
    try:
        return rk.Mesh.from_trimesh(loaded)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _split_mesh(mesh) -> tuple:
    """Two meshes holding the faces left and right of the median centroid x, each with its own
    vertices but the original normals (so the halves shade exactly like the whole)."""
    import rasterkern as rk
    faces = mesh.faces
    cx = mesh.vertices[faces].mean(axis=1)[:, 0]
    left = cx <= np.median(cx)
    if left.all() or not left.any():
        left = np.arange(len(faces)) < max(1, len(faces) // 2)
    out = []
    for sel in (left, ~left):
        f = faces[sel]
        used, inverse = np.unique(f, return_inverse=True)
        out.append(rk.Mesh(mesh.vertices[used], inverse.reshape(f.shape), normals=mesh.normals[used]))
    return tuple(out)


def build_scene(bm: BenchMesh, mode: str, width: int, height: int):
    """The benchmark scene: the mesh framed by ``rk.camera_for``, the two default lights, one
    material. "mixed" shades the left half Gouraud and the right half Phong, in one z-buffer."""
    import rasterkern as rk
    from .scene import default_lights_for
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}; got {mode!r}")
    bounds = bm.mesh.bounds
    cam = rk.camera_for(bounds, width, height)
    lights = default_lights_for(bounds)
    material = rk.Material(**MATERIAL)
    if mode == "mixed":
        left, right = bm.halves()
        objects = [rk.SceneObject(left, material, "gouraud", name=f"{bm.label}-left"),
                   rk.SceneObject(right, material, "phong", name=f"{bm.label}-right")]
    else:
        objects = [rk.SceneObject(bm.mesh, material, mode, name=bm.label)]
    return rk.Scene(objects=objects, lights=lights, ambient=AMBIENT, camera=cam)


# ------------------------------------------------------------------------------------ timing
def summarize(seconds) -> dict:
    """Median and spread of a list of seconds, in milliseconds."""
    a = np.asarray(seconds, dtype=np.float64) * 1e3
    if a.size == 0:
        raise ValueError("no samples")
    q1, med, q3 = np.percentile(a, [25, 50, 75])
    return {"median_ms": float(med), "q1_ms": float(q1), "q3_ms": float(q3),
            "iqr_ms": float(q3 - q1), "min_ms": float(a.min()), "max_ms": float(a.max()),
            "n": int(a.size), "samples_ms": [float(x) for x in a]}


@contextmanager
def _no_gc():
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def time_frames(renderer, scene, *, repeats: int, warmup: int, interpolation: str = "perspective",
                threads: int | None = None, peer=None):
    """Render ``scene`` ``warmup`` times untimed, then ``repeats`` times timed, reusing
    ``renderer``. Returns (summary of the frame times, per-stage medians in ms with "other" =
    frame time not inside a stage, the last frame — which shares the renderer's buffers). If the
    renderer resolves depth lazily, the summary's ``depth_on_access_ms`` is the time of the
    first ``frame.depth`` read of the last frame (not part of the frame time).

    ``peer``: a function drawing the same scene with another renderer (e.g. the ``draw`` of
    :func:`gl_draw_loop`); it is called ``warmup`` times untimed and then once per timed frame,
    the two taking turns (rasterkern first in even rounds, the peer first in odd ones), so that
    a stretch of load from other processes slows both alike. Then a fourth value is returned:
    the peer's times, seconds."""
    kw = {"interpolation": interpolation, "threads": threads}
    frame = None
    for _ in range(max(0, int(warmup))):
        frame = renderer.render(scene, **kw)
        if peer is not None:
            peer()
    totals = []
    per_frame = []
    peer_times = []

    def timed_peer():
        t0 = time.perf_counter()
        peer()
        peer_times.append(time.perf_counter() - t0)

    with _no_gc():
        for i in range(max(1, int(repeats))):
            if peer is not None and i % 2 == 1:
                timed_peer()
            t0 = time.perf_counter()
            frame = renderer.render(scene, **kw)
            dt = time.perf_counter() - t0
            totals.append(dt)
            per_frame.append(dict(frame.info["timings"]))
            if peer is not None and i % 2 == 0:
                timed_peer()
    # the stages the renderer reports, in pipeline order
    keys = [k for k in STAGES if any(k in t for t in per_frame)]
    keys += [k for t in per_frame for k in t if k not in keys]
    split = {k: float(np.median([t.get(k, 0.0) for t in per_frame])) * 1e3 for k in keys}
    split["other"] = float(np.median([dt - sum(t.values()) for dt, t in zip(totals, per_frame)])) * 1e3
    summary = summarize(totals)
    if "resolve" not in keys:
        # the renderer resolves view depth lazily, on the first read of frame.depth
        t0 = time.perf_counter()
        frame.depth
        summary["depth_on_access_ms"] = (time.perf_counter() - t0) * 1e3
    if peer is not None:
        return summary, split, frame, peer_times
    return summary, split, frame


# ------------------------------------------------------------------------------------ peers
def _peer_kwargs(scene) -> dict:
    from .peers.common import peer_inputs
    obj = scene.objects[0]
    return peer_inputs(obj, scene.camera, scene.lights, scene.ambient)


def _psnr_over(a, b, mask) -> float | None:
    from .metrics import psnr
    if not np.any(mask):
        return None
    value = psnr(a, b, peak=1.0, mask=mask)
    return None if not math.isfinite(value) else float(value)


def _gl_available() -> tuple:
    try:
        from .peers import gl
    except Exception as exc:  # pragma: no cover - depends on the environment
        return False, f"rasterkern.peers.gl not importable: {exc!r}"
    return gl.available()


def _measure_gl(glr, scene, frame, *, mode, interpolation, times) -> dict:
    """llvmpipe on the same scene: PSNR of its image against ``frame`` over the pixels both
    cover, with its frame times ``times`` (seconds; clear + draw + finish, readback excluded,
    timed in turns with rasterkern's frames by :func:`time_frames`)."""
    kw = _peer_kwargs(scene)
    out = glr.render(**kw, mode=mode, interpolation=interpolation, cull_backfaces=True)
    both = frame.mask & out["mask"]
    covered = int(frame.mask.sum())
    psnr_db = _psnr_over(frame.color, out["color"], both)
    mismatch = int(np.count_nonzero(frame.mask ^ out["mask"]))
    res = summarize(times)
    res.update({"psnr_db": psnr_db, "psnr_identical": psnr_db is None and bool(np.any(both)),
                "coverage_mismatch_px": mismatch,
                "coverage_mismatch_frac": mismatch / covered if covered else None,
                "covered_px": int(out["mask"].sum())})
    if mode == "wireframe":
        # one-pixel lines drawn by two line rules: the share of each one's line pixels that
        # lie within a pixel (8-neighbourhood) of the other's
        # (None where neither draws a line; 0 where only one does)
        shares = [v for v in (_share_near(frame.mask, out["mask"]),
                              _share_near(out["mask"], frame.mask)) if v is not None]
        res["lines_within_1px"] = min(shares) if shares else None
    return res


def _share_near(a: np.ndarray, b: np.ndarray) -> float | None:
    """The share of a's True pixels with a True pixel of b within one pixel (8-neighbourhood)."""
    if not np.any(a):
        return None
    p = np.pad(b, 1)
    h, w = b.shape
    near = np.zeros_like(b)
    for dy in range(3):
        for dx in range(3):
            near |= p[dy:dy + h, dx:dx + w]
    return float(np.count_nonzero(a & near) / np.count_nonzero(a))


@contextmanager
def gl_draw_loop(glr, scene, mode: str, interpolation: str = "perspective"):
    """Upload ``scene`` (one object) to a :class:`rasterkern.peers.gl.GLRenderer` once and yield
    a ``draw()`` that renders one frame and waits for it (clear + draw + ``glFinish``), as
    ``GLRenderer.time_render`` times it — for timers that call a function (pytest-benchmark)."""
    kw = _peer_kwargs(scene)
    with glr.ctx:
        prepared = glr._prepare(kw["vertices"], kw["faces"], kw["normals"], kw["view"], kw["proj"],
                                kw["lights"], kw["ambient"], kw["material"], mode, interpolation,
                                True, kw["ortho"])
        try:
            glr._set_state(True)

            def draw():
                glr._draw(prepared)
                glr.ctx.finish()

            yield draw
        finally:
            glr._release(prepared)


def _measure_numpy(bm, size, *, interpolation, repeats, rk_repeats, rk_warmup, log) -> dict:
    """The numpy reference against rasterkern on one small case, flat/Gouraud/Phong."""
    import rasterkern as rk
    from .peers.numpy_raster import render_reference
    w, h = size
    renderer = rk.Renderer(w, h)
    cases = []
    for mode in NUMPY_MODES:
        scene = build_scene(bm, mode, w, h)
        rk_summary, _, frame = time_frames(renderer, scene, repeats=rk_repeats, warmup=rk_warmup,
                                           interpolation=interpolation)
        kw = _peer_kwargs(scene)
        kw.pop("ortho")
        times = []
        ref = None
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            ref = render_reference(**kw, width=w, height=h, mode=mode, interpolation=interpolation,
                                   cull_backfaces=True, ortho=scene.camera.orthographic)
            times.append(time.perf_counter() - t0)
        decided = ~ref["edge_tie"]
        both = frame.mask & ref["mask"] & decided
        mismatch = int(np.count_nonzero((frame.mask ^ ref["mask"]) & decided))
        peer = summarize(times)
        psnr_db = _psnr_over(frame.color, ref["color"], both)
        peer.update({"psnr_db": psnr_db, "psnr_identical": psnr_db is None and bool(np.any(both)),
                     "coverage_mismatch_px": mismatch, "edge_tie_px": int(ref["edge_tie"].sum())})
        case = {"mesh": bm.name, "label": bm.label, "faces": bm.faces, "size": [w, h], "mode": mode,
                "covered_px": int(frame.mask.sum()), "rasterkern": rk_summary, "numpy": peer,
                "ratio_rk_over_peer": rk_summary["median_ms"] / peer["median_ms"]}
        cases.append(case)
        log(f"  numpy reference {bm.label} {w}x{h} {mode}: {peer['median_ms']:.0f} ms "
            f"(rasterkern {rk_summary['median_ms']:.2f} ms, {_fmt_agreement(peer, text=True)})")
    return {"available": True, "mesh": bm.name, "size": [w, h], "cases": cases}


# ------------------------------------------------------------------------------------ model
def fit_cost_model(triangles, pixels, seconds) -> dict:
    """Least-squares fit of ``seconds ≈ a·triangles + b·pixels + c``.

    Returns a (ns per triangle), b (ns per covered pixel), c (ms), R² and the largest relative
    residual; ``fitted`` is False (with a reason) when the cases cannot determine three terms."""
    t = np.asarray(triangles, dtype=np.float64)
    p = np.asarray(pixels, dtype=np.float64)
    y = np.asarray(seconds, dtype=np.float64)
    n = int(y.size)
    if not (t.size == p.size == n):
        raise ValueError("triangles, pixels and seconds must have the same length")
    if n < 3:
        return {"fitted": False, "n_cases": n, "reason": f"needs at least 3 cases, got {n}"}
    # Scale the columns so the normal equations are well conditioned.
    ts, ps = max(float(np.abs(t).max()), 1.0), max(float(np.abs(p).max()), 1.0)
    X = np.column_stack([t / ts, p / ps, np.ones(n)])
    if np.linalg.matrix_rank(X) < 3:
        return {"fitted": False, "n_cases": n,
                "reason": "the cases do not vary triangles and covered pixels independently"}
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    pred = X @ coef
    ss_res = float(np.sum((y - pred) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    rel = np.abs(y - pred) / np.where(y > 0, y, 1.0)
    return {"fitted": True, "n_cases": n,
            "a_ns_per_triangle": float(coef[0] / ts * 1e9),
            "b_ns_per_pixel": float(coef[1] / ps * 1e9),
            "c_ms": float(coef[2] * 1e3), "r2": float(r2),
            "max_rel_residual": float(rel.max())}


def _ratios(cases) -> list:
    """Phong/Gouraud per (mesh, size): per frame, per covered pixel of the raster stage, and
    llvmpipe's per-frame ratio on the same case."""
    by = {(c["mesh"], tuple(c["size"]), c["mode"]): c for c in cases}
    out = []
    for (mesh, size, mode), g in by.items():
        if mode != "gouraud":
            continue
        p = by.get((mesh, size, "phong"))
        if p is None:
            continue
        r = {"mesh": mesh, "label": g["label"], "size": list(size),
             "per_frame": p["median_ms"] / g["median_ms"]}
        if p["covered_px"] and g["covered_px"] and g["stages_ms"]["raster"] > 0:
            r["raster_per_covered_px"] = ((p["stages_ms"]["raster"] / p["covered_px"])
                                          / (g["stages_ms"]["raster"] / g["covered_px"]))
        if "llvmpipe" in p and "llvmpipe" in g:
            r["llvmpipe_per_frame"] = p["llvmpipe"]["median_ms"] / g["llvmpipe"]["median_ms"]
        out.append(r)
    return out


# ------------------------------------------------------------------------------------ processes
_JIT_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import rasterkern as rk
from rasterkern.primitives import icosphere
t_import = time.perf_counter() - t0
interpolation = sys.argv[1]
tess = icosphere(2)
mesh = rk.Mesh(tess.vertices, tess.faces, normals=tess.normals)
cam = rk.Camera(eye=(0.0, 0.4, 3.0), width=48, height=32)
lights = [rk.PointLight((2.0, 2.0, 3.0), 1.0), rk.DirectionalLight((0.0, -1.0, -1.0), 0.3)]
first = {}
for mode in ("phong", "gouraud", "flat", "wireframe"):
    t = time.perf_counter()
    rk.render(mesh, cam, lights=lights, shading=mode, interpolation=interpolation)
    first[mode] = time.perf_counter() - t
print("RKBENCH " + json.dumps({"import_s": t_import, "first_frame_s": first,
                               "total_s": time.perf_counter() - t0}))
"""


def _run_child(cmd, env, cwd=None, timeout=900) -> tuple:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"{' '.join(map(str, cmd[:3]))} ... exited with {proc.returncode}: {tail[0]}")
    return wall, proc.stdout


def _cache_files(folder) -> dict:
    return {str(p): p.stat().st_mtime_ns for p in Path(folder).rglob("*") if p.is_file()}


def measure_jit(interpolation: str = "perspective", cold_cli: bool = True) -> dict:
    """Compile time in fresh processes: cold with an empty ``NUMBA_CACHE_DIR`` (every kernel
    compiled), then warm with the same directory (every kernel loaded from the cache). Each
    child imports rasterkern and renders a small frame in phong, gouraud, flat, wireframe. With
    ``cold_cli``, also :func:`measure_cold_cli`."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="rasterkern-jit-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        state = {"files": _cache_files(cache)}

        def child():
            wall, stdout = _run_child([sys.executable, "-c", _JIT_CHILD, interpolation], env)
            line = [ln for ln in stdout.splitlines() if ln.startswith("RKBENCH ")]
            if not line:
                raise RuntimeError("compile-time child printed no result")
            res = json.loads(line[-1][len("RKBENCH "):])
            res["process_wall_s"] = wall
            after = _cache_files(cache)
            # cache files this process wrote: all of them cold; none when it only loads
            res["cache_files_written"] = sum(1 for k, v in after.items() if state["files"].get(k) != v)
            state["files"] = after
            return res

        out["cold"] = child()
        out["warm"] = child()
        if out["warm"]["cache_files_written"]:
            # The second process compiled again (a cache invalidated after the first one):
            # keep it as "second" and time a third process as the warm one.
            out["second"] = out["warm"]
            out["warm"] = child()
    out["cache"] = "fresh NUMBA_CACHE_DIR (temporary directory), cold then warm"
    out["scene"] = "icosphere level 2, 48x32, phong then gouraud, flat, wireframe"
    if cold_cli:
        out["cold_cli"] = measure_cold_cli()
    return out


def measure_cold_cli() -> dict:
    """Wall time of ``rasterkern render -o out.png`` (the built-in scene) with an empty
    ``NUMBA_CACHE_DIR``: as it runs (the raster kernels compiled by a second process meanwhile,
    :mod:`rasterkern.warmup`), and with everything compiled in the one process."""
    from .warmup import NO_BACKGROUND_ENV
    out = {"command": "rasterkern render -o out.png", "scene": "built-in default scene"}
    for key, extra in (("two_processes_s", {}), ("one_process_s", {NO_BACKGROUND_ENV: "1"})):
        with tempfile.TemporaryDirectory(prefix="rasterkern-cold-") as tmp:
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "cache"), **extra)
            if not extra:
                env.pop(NO_BACKGROUND_ENV, None)
            wall, _ = _run_child([sys.executable, "-m", "rasterkern", "render", "-o", "out.png"],
                                 env, cwd=tmp)
        out[key] = wall
    return out


# The end-to-end measurement's first, untimed run: the command, and then the files of the
# package's modules it imported (whose bytecode the timed runs load or compile)
_E2E_FIRST_RUN = """
import json, sys
from rasterkern import cli
status = cli.main(sys.argv[1:])
print("RKMODULES " + json.dumps(sorted({m.__file__ for n, m in list(sys.modules.items())
                                        if n.split(".")[0] == "rasterkern"
                                        and getattr(m, "__file__", None)})))
sys.exit(status)
"""


def measure_e2e(runs: int = 3) -> dict:
    """Wall time of ``rasterkern render -o out.png`` (the built-in scene, 640x480) in a new
    process, after one untimed run that makes sure the kernel cache is warm (and lists the
    package's modules the command imports)."""
    cmd_tail = ["render", "-o", "out.png"]
    with tempfile.TemporaryDirectory(prefix="rasterkern-e2e-") as tmp:
        _, first = _run_child([sys.executable, "-c", _E2E_FIRST_RUN, *cmd_tail],
                              dict(os.environ), cwd=tmp)
        cmd = [sys.executable, "-m", "rasterkern", *cmd_tail]
        walls = [_run_child(cmd, dict(os.environ), cwd=tmp)[0] for _ in range(max(1, runs))]
    modules = next((json.loads(line.split(" ", 1)[1]) for line in first.splitlines()
                    if line.startswith("RKMODULES ")), [])
    res = summarize(walls)
    res["command"] = "rasterkern " + " ".join(cmd_tail)
    res["scene"] = "built-in default scene (Spot + floor, 640x480)"
    res["modules_imported"] = len(modules)
    res["bytecode_cached"] = bool(modules) and bytecode_cached(modules)
    res["scipy_installed"] = importlib.util.find_spec("scipy") is not None
    return res


def bytecode_cached(sources=None) -> bool:
    """Whether each module file in ``sources`` (paths; default every module of the package)
    has Python's compiled bytecode beside it, valid for its source as Python checks it (this
    interpreter's magic number; the source's modification time and size, or its hash). An
    installed package has (pip compiles it); a source checkout run with
    PYTHONDONTWRITEBYTECODE set has not, and every process then compiles rasterkern's source
    again (~80 ms of a warm command-line render on the bench's machine)."""
    if sources is None:
        sources = [p for p in Path(__file__).resolve().parent.rglob("*.py")
                   if "__pycache__" not in p.parts]
    for source in map(Path, sources):
        try:
            with open(importlib.util.cache_from_source(str(source)), "rb") as fh:
                head = fh.read(16)
            st = source.stat()
        except (OSError, NotImplementedError, ValueError):
            return False
        if len(head) < 16 or head[:4] != importlib.util.MAGIC_NUMBER:
            return False
        if int.from_bytes(head[4:8], "little") & 1:      # hash-based
            if head[8:16] != importlib.util.source_hash(source.read_bytes()):
                return False
        elif (int.from_bytes(head[8:12], "little") != int(st.st_mtime) & 0xFFFFFFFF
              or int.from_bytes(head[12:16], "little") != st.st_size & 0xFFFFFFFF):
            return False
    return True


# ------------------------------------------------------------------------------------ machine
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _cpu_simd() -> list:
    wanted = ("sse4_2", "avx", "avx2", "fma", "avx512f", "neon", "asimd")
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith(("flags", "features")):
                    have = set(line.split(":", 1)[1].split())
                    return [f for f in wanted if f in have]
    except OSError:
        pass
    return []


def _version(module: str) -> str | None:
    try:
        from importlib.metadata import version
        return version(module)
    except Exception:
        return None


def _loadavg() -> list | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def _cpu_times() -> list | None:
    """The aggregate ``cpu`` line of /proc/stat (user, nice, system, idle, iowait, irq, softirq,
    steal, ...) in clock ticks; None where there is no /proc."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("cpu "):
                    return [int(x) for x in line.split()[1:]]
    except (OSError, ValueError):
        pass
    return None


def _steal_pct(start, end) -> float | None:
    """Share of the CPU time between two /proc/stat readings that the hypervisor gave to other
    guests (steal), in percent."""
    if not start or not end or len(start) < 8 or len(end) < 8:
        return None
    total = sum(end) - sum(start)
    return 100.0 * (end[7] - start[7]) / total if total > 0 else None


def machine_info(gl_renderer: str | None = None) -> dict:
    """CPU, cores, versions, threads — what a reader needs to judge the numbers."""
    import numba
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    try:
        layer = numba.threading_layer()
    except ValueError:
        layer = None
    from . import __version__
    return {
        "cpu_model": _cpu_model(), "cpu_simd": _cpu_simd(),
        "logical_cpus": os.cpu_count(), "usable_cpus": usable,
        "platform": platform.platform(), "python": platform.python_version(),
        "numpy": np.__version__, "numba": numba.__version__, "llvmlite": _version("llvmlite"),
        "rasterkern": __version__, "moderngl": _version("moderngl"),
        "matplotlib": _version("matplotlib"),
        "numba_threads": numba.get_num_threads(),
        "numba_num_threads_max": int(numba.config.NUMBA_NUM_THREADS),
        "numba_threading_layer": layer,
        "gl_renderer": gl_renderer,
        "env": {k: os.environ[k] for k in ("NUMBA_NUM_THREADS", "NUMBA_THREADING_LAYER",
                                           "OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "OMP_NUM_THREADS",
                                           "LP_NUM_THREADS")
                if k in os.environ},
        "loadavg": _loadavg(),
    }


# ------------------------------------------------------------------------------------ the run
def _headline_key(cases) -> tuple | None:
    meshes = list(dict.fromkeys(c["mesh"] for c in cases))
    sizes = list(dict.fromkeys(tuple(c["size"]) for c in cases))
    if not meshes:
        return None
    # the bunny by name (or its stand-in), or given as a path to its file (labelled so)
    bunny = [c["mesh"] for c in cases if c["mesh"] == HEADLINE[0] or c["label"] == HEADLINE[0]]
    mesh = bunny[0] if bunny else meshes[len(meshes) // 2]
    size = HEADLINE[1] if HEADLINE[1] in sizes else max(sizes, key=lambda s: s[0] * s[1])
    return mesh, size


def run_benchmark(config: BenchConfig, log=None, command: str | None = None) -> dict:
    """Measure everything ``config`` asks for; returns the JSON-ready result dictionary.
    ``log`` receives one progress line at a time; ``command`` is recorded as given."""
    import numba
    import rasterkern as rk

    log = log or (lambda msg: None)
    t_start = time.perf_counter()
    phases = {}
    mark = [t_start]

    def phase(name):
        now = time.perf_counter()
        phases[name] = now - mark[0]
        mark[0] = now

    load_start = _loadavg()
    cpu_start = _cpu_times()
    notes = []
    meshes = {}
    for name in config.meshes:
        bm = build_mesh(name, config.mesh_dir)
        meshes[name] = bm
        if bm.note:
            notes.append(bm.note)
            log(f"note: {bm.note}")
        log(f"mesh {bm.label}: {bm.faces:,} triangles ({bm.source})")

    nthreads = numba.get_num_threads()
    gl_ok, gl_why = (False, "peers disabled (--no-peers)")
    if config.peers:
        gl_ok, gl_why = _gl_available()
        if not gl_ok:
            notes.append(f"llvmpipe peer skipped: {gl_why}")
            log(f"note: llvmpipe peer skipped: {gl_why}")
    gl_renderer = gl_why if gl_ok else None
    phase("meshes")

    cases = []
    for (w, h) in config.sizes:
        renderer = rk.Renderer(w, h)
        glr = None
        if gl_ok and any(m in PEER_MODES for m in config.modes):
            from .peers.gl import GLRenderer
            try:
                glr = GLRenderer(w, h, threads=nthreads)
            except Exception as exc:  # (a size llvmpipe cannot draw: the rest is measured)
                notes.append(f"llvmpipe peer skipped at {w}x{h}: {exc}")
                log(f"note: llvmpipe peer skipped at {w}x{h}: {exc}")
        try:
            for name, bm in meshes.items():
                for mode in config.modes:
                    scene = build_scene(bm, mode, w, h)
                    peer_times = None
                    if glr is not None and mode in PEER_MODES:
                        # (rasterkern's and llvmpipe's frames in turns: their ratio does not
                        # move with the load other processes put on the machine meanwhile)
                        with gl_draw_loop(glr, scene, mode, config.interpolation) as draw:
                            summary, split, frame, peer_times = time_frames(
                                renderer, scene, repeats=config.repeats, warmup=config.warmup,
                                interpolation=config.interpolation, peer=draw)
                    else:
                        summary, split, frame = time_frames(renderer, scene,
                                                            repeats=config.repeats,
                                                            warmup=config.warmup,
                                                            interpolation=config.interpolation)
                    covered = int(frame.mask.sum())
                    case = {"mesh": name, "label": bm.label, "faces": bm.faces,
                            "triangles_drawn": int(frame.info["triangles"]), "size": [w, h],
                            "mode": mode, "covered_px": covered, **summary,
                            "ns_per_covered_px": (summary["median_ms"] * 1e6 / covered
                                                  if covered else None),
                            "stages_ms": split}
                    msg = (f"{bm.label:>8} {w}x{h} {mode:<9} {summary['median_ms']:9.2f} ms  "
                           f"{covered:>9,} px")
                    if peer_times is not None:
                        peer = _measure_gl(glr, scene, frame, mode=mode,
                                           interpolation=config.interpolation, times=peer_times)
                        case["llvmpipe"] = peer
                        case["ratio_rk_over_llvmpipe"] = summary["median_ms"] / peer["median_ms"]
                        msg += (f"   llvmpipe {peer['median_ms']:8.2f} ms  "
                                f"{_fmt_agreement(peer, text=True)}")
                    cases.append(case)
                    log(msg)
        finally:
            if glr is not None:
                glr.release()
            del renderer

    results = {"schema": SCHEMA, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "command": command,
               "config": {"quick": config.quick, "modes": list(config.modes),
                          "sizes": [list(s) for s in config.sizes], "meshes": list(config.meshes),
                          "repeats": config.repeats, "warmup": config.warmup,
                          "interpolation": config.interpolation, "cull_backfaces": True,
                          "material": MATERIAL, "ambient": AMBIENT,
                          "lights": "rk.scene.default_lights_for(mesh bounds): a point light "
                                    "and a directional light",
                          "camera": "rk.camera_for(mesh bounds, width, height), fov_y 40"},
               "meshes": {n: {"label": b.label, "faces": b.faces, "vertices": b.vertices,
                              "source": b.source, "note": b.note} for n, b in meshes.items()},
               "cases": cases}

    phase("cases")
    # Phong / Gouraud and the cost model
    model = {}
    for mode in config.modes:
        mc = [c for c in cases if c["mode"] == mode]
        if mc:
            model[mode] = fit_cost_model([c["faces"] for c in mc], [c["covered_px"] for c in mc],
                                         [c["median_ms"] / 1e3 for c in mc])
    results["cost_model"] = model
    ratios = {"lecture_claim": LECTURE_PHONG_OVER_GOURAUD, "cases": _ratios(cases)}
    mp, mg = model.get("phong", {}), model.get("gouraud", {})
    if mp.get("fitted") and mg.get("fitted") and mg["b_ns_per_pixel"] > 0:
        ratios["model_b_phong_over_gouraud"] = mp["b_ns_per_pixel"] / mg["b_ns_per_pixel"]
    key = _headline_key(cases)
    results["headline"] = {"mesh": key[0], "size": list(key[1])} if key else None
    if key:
        for r in ratios["cases"]:
            if r["mesh"] == key[0] and tuple(r["size"]) == key[1]:
                ratios["headline"] = r
    results["phong_over_gouraud"] = ratios

    # numpy reference
    if config.peers:
        try:
            bm = meshes.get(config.numpy_mesh) or build_mesh(config.numpy_mesh, config.mesh_dir)
            results.setdefault("peers", {})["numpy"] = _measure_numpy(
                bm, tuple(config.numpy_size), interpolation=config.interpolation,
                repeats=config.numpy_repeats, rk_repeats=config.repeats, rk_warmup=config.warmup,
                log=log)
        except Exception as exc:  # a peer failing must not lose the run
            results.setdefault("peers", {})["numpy"] = {"available": False, "note": repr(exc)}
            notes.append(f"numpy reference failed: {exc!r}")
    else:
        results["peers"] = {"numpy": {"available": False, "note": "peers disabled (--no-peers)"}}
    results["peers"]["llvmpipe"] = {"available": bool(gl_ok), "renderer": gl_renderer,
                                    "threads": nthreads if gl_ok else None,
                                    "note": None if gl_ok else gl_why,
                                    "timing": "clear + draw + glFinish per frame, geometry "
                                              "uploaded once, readback excluded"}

    phase("numpy")
    # thread scaling on the headline case
    results["threads"] = _scaling(config, meshes, key, gl_ok, log) if config.scaling else \
        {"skipped": "not requested"}

    phase("threads")
    if config.floor:
        log("memory floor: every pixel written once, and a full-screen quad ...")
        try:
            results["floor"] = measure_floor(config.repeats * 2 + 1)
            f = results["floor"]
            log(f"  floor {f['floor_ms']:.2f} ms; quad " + ", ".join(
                f"{r['mode']} {r['median_ms']:.2f} ms (x{r['over_floor']:.1f})" for r in f["modes"]))
        except Exception as exc:
            results["floor"] = {"skipped": f"failed: {exc}"}
            notes.append(f"floor measurement failed: {exc}")
    else:
        results["floor"] = {"skipped": "not requested (--no-floor)"}
    phase("floor")
    if config.jit:
        log("compile time: cold (fresh NUMBA_CACHE_DIR), then warm ...")
        try:
            # (--quick leaves out the two cold command-line runs, ~30 s)
            results["jit"] = measure_jit(config.interpolation, cold_cli=not config.quick)
            j = results["jit"]
            log(f"  cold {j['cold']['total_s']:.1f} s, warm {j['warm']['total_s']:.2f} s")
            if "second" in j:
                notes.append(f"the second compile-time process compiled again "
                             f"({j['second']['total_s']:.1f} s, {j['second']['cache_files_written']} "
                             f"cache files written): the kernel cache was not reused until the "
                             f"third process, which is reported as warm")
            if j["warm"]["cache_files_written"]:
                notes.append(f"the warm compile-time process wrote {j['warm']['cache_files_written']} "
                             f"cache file(s): some kernels were compiled again (were the sources "
                             f"edited during the run?)")
        except Exception as exc:
            results["jit"] = {"skipped": f"failed: {exc}"}
            notes.append(f"compile-time measurement failed: {exc}")
    else:
        results["jit"] = {"skipped": "not requested (--no-jit)"}
    phase("jit")
    if config.e2e:
        log("end-to-end `rasterkern render` (warm) ...")
        try:
            results["end_to_end"] = e2e = measure_e2e(config.e2e_runs)
            log(f"  {e2e['median_ms'] / 1e3:.2f} s")
            if not e2e["bytecode_cached"]:
                notes.append("the warm render compiled rasterkern's Python source in each process "
                             "(no cached bytecode: a source checkout run with "
                             "PYTHONDONTWRITEBYTECODE); an installed package loads its bytecode, "
                             "~80 ms quicker")
            if e2e["scipy_installed"]:
                notes.append("scipy is installed: Numba imports it at the first kernel, to look "
                             "for BLAS (0.1-0.2 s of the warm render)")
        except Exception as exc:
            results["end_to_end"] = {"skipped": f"failed: {exc}"}
            notes.append(f"end-to-end measurement failed: {exc}")
    else:
        results["end_to_end"] = {"skipped": "not requested (--no-e2e)"}

    machine = machine_info(gl_renderer)
    machine["loadavg_start"] = load_start
    machine["loadavg_end"] = machine.pop("loadavg")
    machine["cpu_steal_pct"] = _steal_pct(cpu_start, _cpu_times())
    # The load at the end counts this run's own threads; the one at the start is the others'.
    cores = machine["usable_cpus"] or 1
    if load_start and load_start[0] > 0.5 * cores:
        notes.append(f"the machine was busy when the run started (1-minute load average "
                     f"{load_start[0]:.1f} on {cores} cores): other work competed for the CPUs, so "
                     f"times are inflated and noisy, multi-threaded ones most")
    results["machine"] = machine
    results["notes"] = notes
    phase("end_to_end")
    results["phases_s"] = phases
    results["wall_s"] = time.perf_counter() - t_start
    return results


def _scaling(config, meshes, key, gl_ok, log) -> dict:
    import numba
    import rasterkern as rk
    if key is None:
        return {"skipped": "no cases"}
    top = int(numba.config.NUMBA_NUM_THREADS)
    if top < 2:
        return {"skipped": f"NUMBA_NUM_THREADS is {top}; thread scaling needs 2"}
    name, (w, h) = key
    bm = meshes[name]
    renderer = rk.Renderer(w, h)
    rounds = SCALING_ROUNDS
    per_round = max(2, int(config.repeats) // 2)
    out = {"mesh": name, "label": bm.label, "size": [w, h], "threads": [1, 2],
           "method": (f"Renderer.render(threads=n) (numba.set_num_threads) in one process, "
                      f"1 and 2 threads taking turns: {rounds} rounds of one untimed and "
                      f"{per_round} timed frames at each; medians of the rounds' medians"),
           "rasterkern": []}
    for mode in config.modes:
        scene = build_scene(bm, mode, w, h)
        row = {"mode": mode}
        for n in (1, 2):  # warm both thread counts first
            time_frames(renderer, scene, repeats=1, warmup=config.warmup,
                        interpolation=config.interpolation, threads=n)
        frames = {1: [], 2: []}
        splits = {1: [], 2: []}
        for _ in range(rounds):
            for n in (1, 2):
                s, split, _ = time_frames(renderer, scene, repeats=per_round, warmup=1,
                                          interpolation=config.interpolation, threads=n)
                frames[n].append(s["median_ms"] / 1e3)
                splits[n].append(split)
        for n in (1, 2):
            s = summarize(frames[n])
            row[f"t{n}_ms"] = s["median_ms"]
            row[f"t{n}_iqr_ms"] = s["iqr_ms"]
            row[f"t{n}_stages_ms"] = {k: float(np.median([sp[k] for sp in splits[n]]))
                                      for k in splits[n][0]}
        row["speedup"] = row["t1_ms"] / row["t2_ms"]
        out["rasterkern"].append(row)
        log(f"  threads {bm.label} {w}x{h} {mode}: 1 -> 2 threads x{row['speedup']:.2f}")
    del renderer
    if gl_ok:
        from .peers.gl import GLRenderer
        rows = {m: {"mode": m} for m in config.modes if m in PEER_MODES}
        try:
            for n in (1, 2):
                glr = GLRenderer(w, h, threads=n)
                try:
                    for mode in rows:
                        scene = build_scene(bm, mode, w, h)
                        times = glr.time_render(**_peer_kwargs(scene), mode=mode,
                                                interpolation=config.interpolation,
                                                repeats=config.repeats, warmup=max(1, config.warmup))
                        rows[mode][f"t{n}_ms"] = summarize(times)["median_ms"]
                finally:
                    glr.release()
            for r in rows.values():
                r["speedup"] = r["t1_ms"] / r["t2_ms"]
            out["llvmpipe"] = list(rows.values())
        except Exception as exc:
            out["llvmpipe"] = {"skipped": f"failed: {exc}"}
    return out


# ------------------------------------------------------------------------------------ floor
FLOOR_SIZE = (1920, 1080)
FLOOR_MODES = ("flat", "gouraud", "phong")


def _write_once_kernel():
    """A parallel kernel that writes every pixel's colour and depth once: the least any frame
    of that size must do (compiled on first use, cached)."""
    from numba import njit, prange

    @njit(cache=True, parallel=True, error_model="numpy")
    def write_once(color, zbuf, value):
        for row in prange(zbuf.shape[0]):
            for x in range(zbuf.shape[1]):
                color[row, x, 0] = value
                color[row, x, 1] = value
                color[row, x, 2] = value
                zbuf[row, x] = value

    return write_once


def quad_scene(width: int, height: int):
    """Two triangles covering the whole image (a quad at z = 0 seen square-on by a perspective
    camera), with the benchmark's lights and material."""
    import rasterkern as rk
    from .scene import default_lights_for
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov_y=40.0,
                    width=width, height=height, near=0.5, far=10.0)
    half = 3.0 * math.tan(math.radians(20.0)) * max(1.0, width / height) * 1.5
    verts = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0],
                      [-half, half, 0.0]])
    mesh = rk.Mesh(verts, np.array([[0, 1, 2], [0, 2, 3]]), normals=np.tile([0.0, 0.0, 1.0], (4, 1)))
    bounds = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    return cam, mesh, default_lights_for(bounds), rk.Material(**MATERIAL)


def measure_floor(repeats: int = 15, size: tuple = FLOOR_SIZE) -> dict:
    """The memory floor of a frame and a full-screen quad against it, in one process: the
    median time of writing every pixel's colour (float32 RGB) and depth once, and the median
    frame time of a quad covering every pixel in each mode (a reused Renderer)."""
    import rasterkern as rk
    w, h = size
    write_once = _write_once_kernel()
    color = np.empty((h, w, 3), np.float32)
    zbuf = np.empty((h, w), np.float32)
    write_once(color, zbuf, np.float32(0.5))
    times = []
    for _ in range(max(3, repeats)):
        t0 = time.perf_counter()
        write_once(color, zbuf, np.float32(0.5))
        times.append(time.perf_counter() - t0)
    floor = summarize(times)
    cam, mesh, lights, material = quad_scene(w, h)
    renderer = rk.Renderer(w, h)
    out = {"size": [w, h], "floor_ms": floor["median_ms"], "floor_iqr_ms": floor["iqr_ms"],
           "floor_bytes": int(color.nbytes + zbuf.nbytes), "modes": []}
    for mode in FLOOR_MODES:
        scene = rk.Scene(objects=[rk.SceneObject(mesh, material, mode)], lights=lights,
                         ambient=AMBIENT, camera=cam)
        s, split, frame = time_frames(renderer, scene, repeats=repeats, warmup=2)
        out["modes"].append({"mode": mode, "median_ms": s["median_ms"], "iqr_ms": s["iqr_ms"],
                             "covered_px": int(frame.mask.sum()),
                             "over_floor": s["median_ms"] / floor["median_ms"],
                             "stages_ms": split})
    return out


# ------------------------------------------------------------------------------------ output
def _clean(obj):
    """JSON-safe: non-finite floats become None, tuples lists, numpy scalars Python numbers."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    return obj


def write_json(results: dict, path) -> Path:
    p = Path(path)
    p.write_text(json.dumps(_clean(results), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return p


def _fmt_agreement(peer: dict, text: bool = False) -> str:
    """How a peer's image agrees with rasterkern's: the PSNR over the pixels both cover
    ("identical" where they are equal there, "no common px" where they cover none alike), or,
    for wireframe lines, the share of either's line pixels within a pixel of the other's.
    ``text``: for a sentence ("PSNR 60.3 dB") rather than a table cell."""
    if "lines_within_1px" in peer:
        v = peer["lines_within_1px"]
        if v is None:
            return "no lines"
        return f"lines {100.0 * v:.1f}% within 1 px" if text else f"{100.0 * v:.1f}% <=1px"
    if peer.get("psnr_db") is not None:
        return f"PSNR {peer['psnr_db']:.1f} dB" if text else f"{peer['psnr_db']:.1f} dB"
    if peer.get("psnr_identical"):
        return "PSNR identical" if text else "identical"
    return "no pixel covered by both" if text else "no common px"


def _fmt(v, spec=".2f", none="-") -> str:
    return none if v is None else format(v, spec)


def format_report(results: dict) -> str:
    """The table ``rasterkern bench`` prints."""
    m = results["machine"]
    cfg = results["config"]
    lines = []
    add = lines.append
    add(f"rasterkern bench: {m['cpu_model']}, {m['usable_cpus']} cores, {m['numba_threads']} threads "
        f"({m['numba_threading_layer']}); Python {m['python']}, numba {m['numba']}, "
        f"numpy {m['numpy']}, llvmlite {m['llvmlite']}")
    add(f"load average {m['loadavg_start']} at the start, {m['loadavg_end']} at the end (this run "
        f"included); CPU steal {_fmt(m.get('cpu_steal_pct'), '.1f')}%; "
        f"llvmpipe: {m['gl_renderer'] or results['peers']['llvmpipe']['note']}")
    add(f"frame = median of {cfg['repeats']} after {cfg['warmup']} warm-up, one reused Renderer; "
        f"IQR = interquartile range; interpolation {cfg['interpolation']}")
    add("")
    hdr = (f"{'mesh':<8} {'size':>9} {'mode':<9} {'triangles':>10} {'covered px':>11} "
           f"{'ms/frame':>9} {'IQR':>7} {'ns/px':>7} | {'llvmpipe':>9} {'rk/gl':>6} {'agreement':>12}")
    add(hdr)
    add("-" * len(hdr))
    for c in results["cases"]:
        size = f"{c['size'][0]}x{c['size'][1]}"
        row = (f"{c['label']:<8} {size:>9} {c['mode']:<9} {c['faces']:>10,} {c['covered_px']:>11,} "
               f"{c['median_ms']:>9.2f} {c['iqr_ms']:>7.2f} {_fmt(c['ns_per_covered_px'], '.1f'):>7} |")
        if "llvmpipe" in c:
            g = c["llvmpipe"]
            row += (f" {g['median_ms']:>9.2f} {c['ratio_rk_over_llvmpipe']:>6.2f} "
                    f"{_fmt_agreement(g):>12}")
        add(row)
    add("(wireframe: covered px are line pixels; rk/gl < 1 means rasterkern is faster; "
        "agreement: PSNR over the pixels both cover, for wireframe the share of either's line "
        "pixels within a pixel of the other's)")

    ratios = results["phong_over_gouraud"]
    add("")
    add(f"Phong / Gouraud cost ratio (the lecture claims ~{ratios['lecture_claim']:.0f}x):")
    for r in ratios["cases"]:
        add(f"  {r['label']:<8} {r['size'][0]}x{r['size'][1]:<5}  per frame {r['per_frame']:.2f}x, "
            f"raster stage per covered px {_fmt(r.get('raster_per_covered_px'))}x"
            + (f", llvmpipe per frame {r['llvmpipe_per_frame']:.2f}x" if "llvmpipe_per_frame" in r
               else ""))
    if "model_b_phong_over_gouraud" in ratios:
        add(f"  fitted cost per covered pixel (b): {ratios['model_b_phong_over_gouraud']:.2f}x")

    head = results.get("headline")
    if head:
        add("")
        hc = [c for c in results["cases"] if c["mesh"] == head["mesh"] and c["size"] == head["size"]]
        keys = _stage_keys(hc)
        add(f"Stage split, {hc[0]['label'] if hc else head['mesh']} {head['size'][0]}x"
            f"{head['size'][1]} (ms, the median of each column: a row need not add up to its "
            f"total):")
        add(f"  {'mode':<9} " + " ".join(f"{s:>8}" for s in keys) + f" {'total':>8}")
        for c in hc:
            st = c["stages_ms"]
            add(f"  {c['mode']:<9} " + " ".join(f"{st.get(s, 0.0):>8.2f}" for s in keys)
                + f" {c['median_ms']:>8.2f}")

    add("")
    add("Cost model  time = a*triangles + b*covered_px + c  (least squares over the cases):")
    for mode, fit in results["cost_model"].items():
        if fit.get("fitted"):
            add(f"  {mode:<9} a = {fit['a_ns_per_triangle']:7.1f} ns/triangle  "
                f"b = {fit['b_ns_per_pixel']:6.2f} ns/px  c = {fit['c_ms']:7.2f} ms  "
                f"R2 = {fit['r2']:.3f}  ({fit['n_cases']} cases)")
        else:
            add(f"  {mode:<9} not fitted: {fit['reason']}")

    th = results["threads"]
    add("")
    if "skipped" in th:
        add(f"Thread scaling: skipped ({th['skipped']})")
    else:
        add(f"Thread scaling 1 -> 2, {th['label']} {th['size'][0]}x{th['size'][1]}:")
        gl_rows = {r["mode"]: r for r in th.get("llvmpipe", [])} if isinstance(th.get("llvmpipe"), list) else {}
        for r in th["rasterkern"]:
            line = (f"  {r['mode']:<9} {r['t1_ms']:8.2f} ms -> {r['t2_ms']:8.2f} ms  "
                    f"x{r['speedup']:.2f}")
            g = gl_rows.get(r["mode"])
            if g:
                line += f"   llvmpipe {g['t1_ms']:7.2f} -> {g['t2_ms']:7.2f} ms  x{g['speedup']:.2f}"
            add(line)

    f = results.get("floor", {"skipped": "not measured"})
    add("")
    if "skipped" in f:
        add(f"Memory floor: skipped ({f['skipped']})")
    else:
        add(f"Memory floor, {f['size'][0]}x{f['size'][1]}: every pixel's colour and depth written "
            f"once ({f['floor_bytes'] / 1e6:.1f} MB) {f['floor_ms']:.2f} ms; a full-screen quad:")
        for r in f["modes"]:
            add(f"  {r['mode']:<9} {r['median_ms']:8.2f} ms  x{r['over_floor']:.1f} the floor "
                f"({r['covered_px']:,} px)")

    j = results["jit"]
    add("")
    if "skipped" in j:
        add(f"JIT compile time: skipped ({j['skipped']})")
    else:
        add(f"JIT compile, own process each ({j['scene']}):")
        for key in [k for k in ("cold", "second", "warm") if k in j]:
            r = j[key]
            first = ", ".join(f"{k} {v:.2f}" for k, v in r["first_frame_s"].items())
            add(f"  {key}: {r['total_s']:.2f} s to the last first frame (import {r['import_s']:.2f} s; "
                f"first frames s: {first}); process wall {r['process_wall_s']:.2f} s")
        c = j.get("cold_cli")
        if c:
            add(f"  cold `{c['command']}` ({c['scene']}): {c['two_processes_s']:.2f} s wall "
                f"(raster kernels compiled by a second process), {c['one_process_s']:.2f} s in "
                f"one process")
    e = results["end_to_end"]
    if "skipped" in e:
        add(f"End-to-end render: skipped ({e['skipped']})")
    else:
        add(f"End-to-end `{e['command']}` warm ({e['scene']}): {e['median_ms'] / 1e3:.2f} s wall "
            f"(median of {e['n']})")

    npy = results.get("peers", {}).get("numpy", {})
    add("")
    if npy.get("available"):
        add(f"numpy reference rasterizer ({npy['cases'][0]['label']}, "
            f"{npy['size'][0]}x{npy['size'][1]}):")
        for c in npy["cases"]:
            add(f"  {c['mode']:<9} numpy {c['numpy']['median_ms']:9.1f} ms   rasterkern "
                f"{c['rasterkern']['median_ms']:7.3f} ms   rk/numpy {c['ratio_rk_over_peer']:.4f} "
                f"(x{1 / c['ratio_rk_over_peer']:.0f} faster)   {_fmt_agreement(c['numpy'], text=True)}")
    else:
        add(f"numpy reference: skipped ({npy.get('note')})")
    for note in results.get("notes", []):
        add(f"note: {note}")
    return "\n".join(lines)


def _stage_keys(cases) -> list:
    keys = []
    for c in cases:
        keys += [k for k in c["stages_ms"] if k not in keys and k != "other"]
    return keys + ["other"]


def _fmt_scaling(row) -> str:
    if not row:
        return "-"
    return f"{row['t1_ms']:.1f} → {row['t2_ms']:.1f} ms (×{row['speedup']:.2f})"


def format_markdown(results: dict) -> str:
    """The headline of a run as Markdown tables (what the README's "What shading costs" shows)."""
    m = results["machine"]
    head = results.get("headline")
    lines = []
    add = lines.append
    add(f"Machine: {m['cpu_model']} ({', '.join(m['cpu_simd']) or 'no SIMD flags read'}), "
        f"{m['usable_cpus']} cores, {m['numba_threads']} Numba threads ({m['numba_threading_layer']}); "
        f"Python {m['python']}, numba {m['numba']}, llvmlite {m['llvmlite']}, numpy {m['numpy']}; "
        f"{m['gl_renderer'] or 'no llvmpipe'}. Load average (1, 5, 15 min) {m['loadavg_start']} "
        f"at the start, {m['loadavg_end']} at the end (this run included); CPU time stolen by "
        f"the hypervisor during the run {_fmt(m.get('cpu_steal_pct'), '.1f')}%.")
    if results.get("command"):
        add(f"Command: `{results['command']}`.")
    if not head:
        return "\n".join(lines)
    hc = [c for c in results["cases"] if c["mesh"] == head["mesh"] and c["size"] == head["size"]]
    label = hc[0]["label"] if hc else head["mesh"]
    th = results.get("threads", {})
    speed = {r["mode"]: r for r in th.get("rasterkern", [])}
    gl_speed = {r["mode"]: r for r in th.get("llvmpipe", [])} if isinstance(th.get("llvmpipe"), list) else {}
    add("")
    add(f"**{label}, {hc[0]['faces']:,} triangles, {head['size'][0]}×{head['size'][1]}** "
        f"(median of {results['config']['repeats']} frames, IQR in brackets):")
    add("")
    add("| mode | ms/frame | covered px | ns/covered px | llvmpipe ms | rasterkern/llvmpipe | "
        "PSNR vs llvmpipe | 1 → 2 threads (rasterkern) | 1 → 2 threads (llvmpipe) |")
    add("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for c in hc:
        g = c.get("llvmpipe")
        s = speed.get(c["mode"])
        gs = gl_speed.get(c["mode"])
        add(f"| {c['mode']} | {c['median_ms']:.1f} ({c['iqr_ms']:.1f}) | {c['covered_px']:,} | "
            f"{_fmt(c['ns_per_covered_px'], '.0f')} | "
            f"{_fmt(g['median_ms'] if g else None, '.1f')} | "
            f"{_fmt(c.get('ratio_rk_over_llvmpipe'), '.2f')} | "
            f"{_fmt_agreement(g) if g else '-'} | "
            f"{_fmt_scaling(s)} | {_fmt_scaling(gs)} |")
    add("")
    add("Where the time goes (ms, median per stage; *setup* includes clipping, *other* is the "
        "frame time outside the stages: Python glue; each column is its own median, so a row "
        "need not add up to its total):")
    add("")
    keys = _stage_keys(hc)
    add("| mode | " + " | ".join(keys) + " | total |")
    add("|---|" + "---:|" * (len(keys) + 1))
    for c in hc:
        st = c["stages_ms"]
        add(f"| {c['mode']} | " + " | ".join(f"{st.get(s, 0.0):.1f}" for s in keys)
            + f" | {c['median_ms']:.1f} |")
    lazy = [c["depth_on_access_ms"] for c in hc if "depth_on_access_ms" in c]
    if lazy:
        add("")
        add(f"View depth is resolved only when `frame.depth` is read, which adds "
            f"{np.median(lazy):.1f} ms at this size (not in the frame times above).")
    ratios = results["phong_over_gouraud"]
    r = ratios.get("headline")
    add("")
    if r:
        text = (f"Phong / Gouraud: **{r['per_frame']:.2f}×** per frame, "
                f"**{_fmt(r.get('raster_per_covered_px'))}×** per covered pixel in the raster stage")
        if "model_b_phong_over_gouraud" in ratios:
            text += f", {ratios['model_b_phong_over_gouraud']:.2f}× in the fitted per-pixel cost b"
        if "llvmpipe_per_frame" in r:
            text += f"; llvmpipe {r['llvmpipe_per_frame']:.2f}× per frame"
        add(text + f" (the lecture: ≈{ratios['lecture_claim']:.0f}×).")
    add("")
    fits = results["cost_model"]
    n = max((f.get("n_cases", 0) for f in fits.values()), default=0)
    add(f"Cost model `time ≈ a·triangles + b·covered_px + c`, least squares over {n} cases "
        f"(meshes × sizes):")
    add("")
    add("| mode | a (ns/triangle) | b (ns/covered px) | c (ms) | R² |")
    add("|---|---:|---:|---:|---:|")
    for mode, f in fits.items():
        if f.get("fitted"):
            add(f"| {mode} | {f['a_ns_per_triangle']:.1f} | {f['b_ns_per_pixel']:.2f} | "
                f"{f['c_ms']:.2f} | {f['r2']:.3f} |")
        else:
            add(f"| {mode} | - | - | - | {f.get('reason')} |")
    j, e = results.get("jit", {}), results.get("end_to_end", {})
    add("")
    if "cold" in j:
        add(f"JIT, each in a new process: cold (empty `NUMBA_CACHE_DIR`) **{j['cold']['total_s']:.1f} s** "
            f"to the first frame in all four algorithms, warm (cache hit) **{j['warm']['total_s']:.2f} s** "
            f"(of which import {j['warm']['import_s']:.2f} s).")
        if "second" in j:
            add(f"The second process with that cache compiled again ({j['second']['total_s']:.1f} s); "
                f"the third was the warm one.")
        c = j.get("cold_cli")
        if c:
            add(f"The built-in scene's `{c['command']}` with an empty cache: "
                f"**{c['two_processes_s']:.1f} s** (the raster kernels compiled in a second "
                f"process meanwhile), {c['one_process_s']:.1f} s compiling in one.")
    if "median_ms" in e:
        add(f"End to end, warm: `{e['command']}` ({e['scene']}) takes **{e['median_ms'] / 1e3:.2f} s** "
            f"wall time, process start to file written.")
    f = results.get("floor", {})
    if "floor_ms" in f:
        add(f"Memory floor at {f['size'][0]}×{f['size'][1]}: writing every pixel's colour and depth "
            f"once takes **{f['floor_ms']:.2f} ms**; a full-screen quad takes " + ", ".join(
                f"{r['median_ms']:.2f} ms {r['mode']} (×{r['over_floor']:.1f})" for r in f["modes"])
            + ".")
    npy = results.get("peers", {}).get("numpy", {})
    if npy.get("available"):
        parts = ", ".join(f"{c['mode']} {c['numpy']['median_ms']:.0f} ms vs "
                          f"{c['rasterkern']['median_ms']:.2f} ms (×{1 / c['ratio_rk_over_peer']:.0f}, "
                          f"{_fmt_agreement(c['numpy'], text=True)})" for c in npy["cases"])
        add(f"numpy reference rasterizer, {npy['cases'][0]['label']} "
            f"({npy['cases'][0]['faces']:,} triangles) at {npy['size'][0]}×{npy['size'][1]}: {parts}.")
    return "\n".join(lines)


def _require_matplotlib():
    try:
        import matplotlib
        from matplotlib.figure import Figure
    except ImportError:
        from .cli import UserError
        raise UserError("the chart needs matplotlib: pip install 'rasterkern[bench]' "
                        "(or pass --no-chart)") from None
    return matplotlib, Figure


def write_chart(results: dict, path) -> Path:
    """A PNG with four panels: the headline case per mode (rasterkern vs llvmpipe), its stage
    split, ns per covered pixel over all cases, and thread scaling."""
    _, Figure = _require_matplotlib()
    head = results.get("headline") or {}
    cases = results["cases"]
    hc = [c for c in cases if c["mesh"] == head.get("mesh") and c["size"] == head.get("size")]
    fig = Figure(figsize=(13, 9), dpi=100)
    axes = fig.subplots(2, 2)
    title = f"{head.get('mesh', '')} {head.get('size', ['', ''])[0]}x{head.get('size', ['', ''])[1]}"

    ax = axes[0, 0]
    modes = [c["mode"] for c in hc]
    x = np.arange(len(modes))
    ax.bar(x - 0.2, [c["median_ms"] for c in hc], 0.4, label="rasterkern",
           yerr=[[c["median_ms"] - c["q1_ms"] for c in hc], [c["q3_ms"] - c["median_ms"] for c in hc]])
    gl = [c["llvmpipe"]["median_ms"] if "llvmpipe" in c else np.nan for c in hc]
    if not all(np.isnan(gl)):
        ax.bar(x + 0.2, gl, 0.4, label="llvmpipe")
    ax.set_xticks(x, modes)
    ax.set_ylabel("ms per frame (median)")
    ax.set_title(f"Frame time, {title}")
    ax.legend()

    ax = axes[0, 1]
    bottom = np.zeros(len(hc))
    for stage in _stage_keys(hc):
        vals = np.array([max(c["stages_ms"].get(stage, 0.0), 0.0) for c in hc])
        ax.bar(x, vals, 0.6, bottom=bottom, label=stage)
        bottom += vals
    ax.set_xticks(x, modes)
    ax.set_ylabel("ms (median per stage)")
    ax.set_title(f"Where the time goes, {title}")
    ax.legend(fontsize=8, ncol=2)

    ax = axes[1, 0]
    keys = list(dict.fromkeys((c["label"], tuple(c["size"])) for c in cases))
    for mode in dict.fromkeys(c["mode"] for c in cases):
        by = {(c["label"], tuple(c["size"])): c["ns_per_covered_px"] for c in cases if c["mode"] == mode}
        ax.plot(range(len(keys)), [by.get(k) if by.get(k) else np.nan for k in keys], "o-", label=mode)
    ax.set_xticks(range(len(keys)), [f"{k[0]} {k[1][0]}x{k[1][1]}" for k in keys], fontsize=7,
                  rotation=35, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("ns per covered pixel")
    ax.set_title("Cost per covered pixel, all cases")
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    th = results.get("threads", {})
    if "rasterkern" in th:
        rows = th["rasterkern"]
        xt = np.arange(len(rows))
        ax.bar(xt - 0.2, [r["t1_ms"] for r in rows], 0.4, label="1 thread")
        ax.bar(xt + 0.2, [r["t2_ms"] for r in rows], 0.4, label="2 threads")
        for i, r in enumerate(rows):
            ax.annotate(f"x{r['speedup']:.2f}", (i, max(r["t1_ms"], r["t2_ms"])), ha="center",
                        va="bottom", fontsize=8)
        ax.set_xticks(xt, [r["mode"] for r in rows])
        ax.set_ylabel("ms per frame")
        ax.legend()
        ax.set_title(f"Thread scaling, {th['label']} {th['size'][0]}x{th['size'][1]}")
    else:
        ax.text(0.5, 0.5, f"thread scaling skipped\n{th.get('skipped', '')}", ha="center",
                va="center", transform=ax.transAxes)
        ax.set_axis_off()

    m = results["machine"]
    sub = f"{m['cpu_model']}, {m['usable_cpus']} cores, numba {m['numba']}"
    j, e = results.get("jit", {}), results.get("end_to_end", {})
    if "cold" in j:
        sub += f"; JIT cold {j['cold']['total_s']:.1f} s, warm {j['warm']['total_s']:.2f} s"
    if "median_ms" in e:
        sub += f"; `rasterkern render` warm {e['median_ms'] / 1e3:.2f} s"
    r = results["phong_over_gouraud"].get("headline")
    if r:
        sub += f"; Phong/Gouraud {r['per_frame']:.2f}x per frame (lecture: ~3x)"
    fig.suptitle(f"rasterkern bench: {sub}", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    p = Path(path)
    fig.savefig(p)
    return p


# ------------------------------------------------------------------------------------ CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true",
                   help="the small set: 1k mesh and bunny at 256x256 and 1920x1080, 3 frames "
                        "(under a minute on 2 cores)")
    p.add_argument("--out", default="bench-results", metavar="DIR",
                   help="folder for bench.json, bench.md (tables) and bench.png "
                        "(default: bench-results)")
    p.add_argument("--modes", metavar="LIST", help=f"comma-separated, from {','.join(MODES)}")
    p.add_argument("--sizes", metavar="LIST",
                   help="comma-separated WxH (or N for NxN, 1080p, 4k); "
                        "default 256,1024,1920x1080,3840x2160")
    p.add_argument("--meshes", metavar="LIST",
                   help="comma-separated: small (1k), bunny (69k), large (1.3M), icoN, or mesh "
                        "files; default small,bunny,large")
    p.add_argument("--mesh-dir", metavar="DIR",
                   help="folder holding stanford-bunny.obj (default: the shared meshes folder)")
    p.add_argument("--repeats", type=_positive_int, metavar="N",
                   help="timed frames per case (default 7; 3 with --quick)")
    p.add_argument("--warmup", type=_nonnegative_int, metavar="N",
                   help="untimed frames before them (default 2; 1 with --quick)")
    p.add_argument("--interpolation", choices=("perspective", "affine"), default="perspective")
    p.add_argument("--no-peers", action="store_true", help="skip llvmpipe and the numpy reference")
    p.add_argument("--no-jit", action="store_true",
                   help="skip the cold/warm compile-time processes")
    p.add_argument("--no-e2e", action="store_true",
                   help="skip the end-to-end `rasterkern render` processes")
    p.add_argument("--no-scaling", action="store_true", help="skip the 1 -> 2 thread measurement")
    p.add_argument("--no-floor", action="store_true",
                   help="skip the memory floor (every 1080p pixel written once) and full-screen quad")
    p.add_argument("--no-chart", action="store_true", help="write no PNG (no matplotlib needed)")


def _positive_int(text: str) -> int:
    from .cli_render import positive_int
    return positive_int(text)


def _nonnegative_int(text: str) -> int:
    from .cli_render import nonnegative_int
    return nonnegative_int(text)


def config_from_args(args) -> BenchConfig:
    cfg = quick_config() if args.quick else full_config()
    over = {"interpolation": args.interpolation, "peers": not args.no_peers,
            "jit": not args.no_jit, "e2e": not args.no_e2e, "scaling": not args.no_scaling,
            "floor": not args.no_floor}
    if args.modes is not None:
        over["modes"] = parse_modes(args.modes)
    if args.sizes is not None:
        over["sizes"] = parse_sizes(args.sizes)
    if args.meshes is not None:
        over["meshes"] = parse_meshes(args.meshes)
    if args.mesh_dir:
        if not Path(args.mesh_dir).is_dir():
            raise ValueError(f"--mesh-dir: folder {args.mesh_dir!r} does not exist")
        over["mesh_dir"] = args.mesh_dir
    if args.repeats:
        over["repeats"] = args.repeats
    if args.warmup is not None:
        over["warmup"] = args.warmup
    for (w, h) in over.get("sizes", cfg.sizes):
        from .camera import MAX_PIXELS, MAX_SIDE
        if w > MAX_SIDE or h > MAX_SIDE or w * h > MAX_PIXELS:
            raise ValueError(f"--sizes: {w}x{h} is too large")
    return replace(cfg, **over)


def run(args) -> int:
    cfg = config_from_args(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {str(out)!r} exists and is not a folder")
    if not args.no_chart:
        _require_matplotlib()  # fail before measuring, not after
    try:  # (and a folder that cannot be written: before measuring too)
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ValueError(f"--out: cannot write in {str(out)!r}: {exc.strerror or exc}") from None

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    argv = sys.argv
    command = " ".join(["rasterkern", *argv[argv.index("bench"):]]) if "bench" in argv else None
    results = run_benchmark(cfg, log=log, command=command)
    json_path = write_json(results, out / "bench.json")
    md_path = out / "bench.md"
    md_path.write_text(format_markdown(results) + "\n", encoding="utf-8")
    print(format_report(results))
    print(f"\nwrote {json_path}")
    print(f"wrote {md_path}")
    if not args.no_chart:
        print(f"wrote {write_chart(results, out / 'bench.png')}")
    print(f"({results['wall_s']:.1f} s)")
    return 0
