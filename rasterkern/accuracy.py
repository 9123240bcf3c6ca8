"""Speed against accuracy: every shading algorithm, measured against the analytic ideal.

The ideal image of a curved surface is the local reflection model evaluated with the exact
normal of the true surface at every pixel (:func:`rasterkern.analytic.render_analytic`, a
float64 ray caster). A shading algorithm on a tessellation of that surface approximates it;
this module measures how closely (:func:`rasterkern.metrics.compare`) and at what cost (time
per frame), over

* algorithm: :data:`ALGORITHMS` (flat, Gouraud, Phong by default; also affine-interpolation
  variants and "auto", the per-triangle choice of :mod:`rasterkern.auto`);
  an algorithm is an :class:`Algorithm` entry, so further ones (an automatic choice, custom
  shaders) are added with :func:`register_algorithm` and need nothing else here;
* tessellation level: :data:`SURFACES` (sphere: icosphere levels 1..7; torus: 6 segment
  pairs 18x6 .. 576x192; ellipsoid (1, 0.7, 0.5): icosphere levels 1..7), all with exact
  vertex normals (:mod:`rasterkern.primitives`);
* shininess n: :data:`SHININESS` = 1, 8, 32, 128, 1024;
* resolution: :data:`SIZES` = 256², 512², 1024² (any list of sizes).

Setup (fixed, the same for every surface; see :func:`lights`, :func:`material`):
one white point light of intensity 0.8 at (2, 3, 4) and one white directional light of
intensity 0.3 travelling along (0.6, -0.4, -1) (it comes from the upper left, the point light
from the upper right, both in front); ambient Ia = 1; ka = 0.1, kd = 0.6, ks = 0.3, colour
C = (1, 0.7, 0.4), specular colour S = (1, 1, 1). Each surface has its own perspective camera
(fov_y 45 degrees) framing it, with the point light's highlight in view. Backface culling on,
perspective-correct interpolation unless the algorithm says otherwise.

Time per frame is the median of repeated :meth:`rasterkern.Renderer.render` calls on one
Renderer per image size, after one warm-up call: render only (the scene, mesh and analytic
reference are built outside the timed region). Errors are over the pixels both images cover
(see :mod:`rasterkern.metrics`); PSNR uses a peak of 1.

Two side studies separate the error sources:

* :func:`precision_study`: float32 kernel arithmetic against the same algorithm in float64
  (:func:`rasterkern.peers.numpy_raster.render_reference`) on the same tessellation — that
  difference is the error float32 adds — next to the tessellation error (against analytic).
* :func:`interpolation_study`: perspective-correct against affine (screen-linear)
  interpolation, both against the analytic reference and against each other.

Nothing here compiles kernels at import time; matplotlib is imported only by the chart
functions.
"""

from __future__ import annotations

import csv
import gc
import math
import statistics
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

__all__ = [
    "Algorithm", "ALGORITHMS", "DEFAULT_ALGORITHMS", "register_algorithm",
    "SurfaceCase", "SURFACES", "SHININESS", "SIZES",
    "LIGHT_SETUP", "lights", "material", "AMBIENT",
    "AnalyticCache", "StudyPoint", "Timing", "run_study", "measure_point", "time_frames",
    "time_interleaved",
    "pareto_front", "pareto_fronts", "cheapest", "triangles_to_match", "conclusions",
    "format_conclusions", "format_front",
    "PrecisionRow", "precision_study", "InterpolationRow", "interpolation_study",
    "write_csv", "read_points", "plot_pareto", "plot_shininess", "write_outputs",
]

# ----------------------------------------------------------------------------------- setup

#: The study's lights, as plain data: (kind, vector, intensity). Point: position; directional:
#: the direction the light travels.
LIGHT_SETUP: tuple = (("point", (2.0, 3.0, 4.0), 0.8),
                      ("directional", (0.6, -0.4, -1.0), 0.3))
#: Ambient intensity Ia.
AMBIENT: float = 1.0
#: Reflection coefficients and colours; the shininess varies.
MATERIAL_SETUP: dict = dict(ka=0.1, kd=0.6, ks=0.3, color=(1.0, 0.7, 0.4),
                            specular_color=(1.0, 1.0, 1.0))
#: Shininess exponents of the study.
SHININESS: tuple = (1.0, 8.0, 32.0, 128.0, 1024.0)
#: Image sizes (width, height) of the study.
SIZES: tuple = ((256, 256), (512, 512), (1024, 1024))


def lights() -> list:
    """The study's lights as rasterkern lights."""
    import rasterkern as rk
    out = []
    for kind, vec, intensity in LIGHT_SETUP:
        out.append(rk.PointLight(vec, intensity) if kind == "point" else rk.DirectionalLight(vec, intensity))
    return out


def material(shininess: float):
    """The study's material with shininess ``n``."""
    import rasterkern as rk
    return rk.Material(shininess=float(shininess), **MATERIAL_SETUP)


# ------------------------------------------------------------------------------ algorithms

@dataclass(frozen=True)
class Algorithm:
    """One way of shading a mesh, an entry of the study.

    ``render`` makes one frame of ``mesh`` with ``renderer``; the default uses rasterkern's
    ``shading`` mode and ``interpolation``, with the built-in reflection model or, if
    ``shader`` is set, that shading function (see :mod:`rasterkern.shaders`; it replaces the
    model, so its distance from the analytic Phong-model image includes any difference of
    model). Anything else (an automatic choice of mode, say) is a subclass overriding
    :meth:`scene` / :meth:`render`. Register entries with :func:`register_algorithm`.

    Attributes:
        name: label in the chart and the CSV.
        shading: rasterkern shading mode ("flat", "gouraud", "phong", ...).
        interpolation: "perspective" or "affine".
        description: one line for help texts.
        shader: a shading function or a built-in shader name, or None for the built-in model.
        shader_params: up to 8 numbers for the shader.
        options: further keyword arguments of :meth:`rasterkern.Renderer.render` as
            ((name, value), ...), e.g. (("tau", 0.01),) for shading "auto".
    """

    name: str
    shading: str
    interpolation: str = "perspective"
    description: str = ""
    shader: object = None
    shader_params: tuple = ()
    options: tuple = ()

    def scene(self, mesh, material, camera, lights, ambient):
        """The scene to render, built once per measured point (outside the timed region)."""
        import rasterkern as rk
        if self.shader is not None:
            material = material.with_changes(shader=self.shader,
                                             shader_params=tuple(self.shader_params))
        obj = rk.SceneObject(mesh, material, self.shading)
        return rk.Scene(objects=[obj], lights=lights, ambient=ambient, camera=camera)

    def render(self, renderer, scene, threads: int | None = None):
        """One frame of ``scene``; this is the timed call."""
        return renderer.render(scene, interpolation=self.interpolation, threads=threads,
                               **dict(self.options))


#: name -> Algorithm. The study's default set is :data:`DEFAULT_ALGORITHMS`.
ALGORITHMS: dict = {}
#: The algorithms charted by default.
DEFAULT_ALGORITHMS: tuple = ("flat", "gouraud", "phong")


def register_algorithm(algorithm: Algorithm) -> Algorithm:
    """Add (or replace) an entry of :data:`ALGORITHMS`; returns it."""
    if not isinstance(algorithm, Algorithm):
        raise TypeError(f"expected an accuracy.Algorithm, got {algorithm!r}")
    ALGORITHMS[algorithm.name] = algorithm
    return algorithm


for _alg in (Algorithm("flat", "flat", description="one intensity per triangle (face normal, centroid)"),
             Algorithm("gouraud", "gouraud", description="intensity per vertex, interpolated"),
             Algorithm("phong", "phong", description="normal interpolated, model per pixel"),
             Algorithm("gouraud-affine", "gouraud", "affine",
                       description="Gouraud with screen-space (affine) interpolation"),
             Algorithm("phong-affine", "phong", "affine",
                       description="Phong with screen-space (affine) interpolation"),
             Algorithm("auto", "auto", description="flat, Gouraud or Phong per triangle, within "
                       "half an 8-bit level of Phong (rasterkern.auto)")):
    register_algorithm(_alg)
del _alg


def _algorithm(a) -> Algorithm:
    if isinstance(a, Algorithm):
        return a
    if a not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {a!r}; expected one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[a]


def has_float64_reference(a) -> bool:
    """Whether algorithm ``a`` (a name or an Algorithm) takes part in :func:`precision_study`:
    its float64 reference has flat, Gouraud and Phong (not auto) with the built-in reflection
    model (or the built-in "phong" shader, which is that model): a shader of another model
    would be measured against this one, a difference of model and not of float32."""
    alg = _algorithm(a)
    if alg.shader is not None:
        from .shaders import BUILTIN
        if alg.shader not in ("phong", BUILTIN["phong"]):
            return False
    return alg.shading in ("flat", "gouraud", "phong")


# -------------------------------------------------------------------------------- surfaces

@dataclass(frozen=True)
class SurfaceCase:
    """A true surface, its tessellation levels and the camera that frames it.

    Attributes:
        name: label ("sphere", "torus", "ellipsoid").
        primitive: :mod:`rasterkern.primitives` generator name.
        params: surface parameters as ((key, value), ...), shared by the tessellation and
            the analytic surface (:func:`rasterkern.analytic.surface_for`).
        levels: tessellation parameters per level, each ((key, value), ...).
        labels: a short label per level ("ico3", "48x24").
        eye, target, up, fov_y, near, far: the perspective camera.
    """

    name: str
    primitive: str
    params: tuple
    levels: tuple
    labels: tuple
    eye: tuple
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov_y: float = 45.0
    near: float = 0.5
    far: float = 20.0

    def tessellation(self, level: int):
        """:class:`rasterkern.primitives.Tessellation` of level ``level`` (0-based index)."""
        from . import primitives
        return primitives.make(self.primitive, **dict(self.params), **dict(self.levels[level]))

    def surface(self):
        """The analytic surface (Sphere, Torus or Ellipsoid)."""
        from . import analytic
        return analytic.surface_for(self.primitive, **dict(self.params))

    def camera(self, width: int, height: int):
        import rasterkern as rk
        return rk.Camera(eye=self.eye, target=self.target, up=self.up, fov_y=self.fov_y,
                         width=width, height=height, near=self.near, far=self.far)

    def triangles(self, level: int) -> int:
        """Face count of level ``level`` without building it."""
        p = dict(self.levels[level])
        if "subdivisions" in p:
            return 20 * 4 ** int(p["subdivisions"])
        return 2 * int(p["major_segments"]) * int(p["minor_segments"])


def _ico_case(name, primitive, params, eye, levels=range(1, 8)) -> SurfaceCase:
    return SurfaceCase(name, primitive, params,
                       tuple((("subdivisions", k),) for k in levels),
                       tuple(f"ico{k}" for k in levels), eye)


_TORUS_SEGMENTS = ((18, 6), (36, 12), (72, 24), (144, 48), (288, 96), (576, 192))

#: The study's surfaces by name.
SURFACES: dict = {
    "sphere": _ico_case("sphere", "icosphere", (("radius", 1.0),), eye=(0.0, 0.0, 3.2)),
    "torus": SurfaceCase(
        "torus", "torus", (("major_radius", 1.0), ("minor_radius", 0.35)),
        tuple((("major_segments", a), ("minor_segments", b)) for a, b in _TORUS_SEGMENTS),
        tuple(f"{a}x{b}" for a, b in _TORUS_SEGMENTS),
        eye=(0.0, -2.6, 3.0)),
    "ellipsoid": _ico_case("ellipsoid", "ellipsoid", (("radii", (1.0, 0.7, 0.5)),),
                           eye=(0.9, 0.75, 2.25)),
}


def _case(c) -> SurfaceCase:
    if isinstance(c, SurfaceCase):
        return c
    if c not in SURFACES:
        raise ValueError(f"unknown surface {c!r}; expected one of {', '.join(SURFACES)}")
    return SURFACES[c]


# -------------------------------------------------------------------------- analytic cache

class AnalyticCache:
    """Analytic reference images, cached per surface, image size and shininess.

    The ray casting (hit mask, points, exact normals) depends only on the surface and the
    size and is done once; each shininess is a float64 shading pass over those points.
    """

    def __init__(self) -> None:
        self._geometry: dict = {}
        self._images: dict = {}

    def geometry(self, case, width: int, height: int) -> dict:
        """``mask`` (H, W), ``position`` and ``normal`` (H, W, 3) of the true surface."""
        case = _case(case)
        key = (case, int(width), int(height))
        if key not in self._geometry:
            from . import analytic
            from .peers.common import light_tuples, material_dict
            cam = case.camera(width, height)
            out = analytic.render_analytic(case.surface(), cam.view_matrix, cam.projection_matrix(),
                                           width, height, lights=light_tuples(lights()),
                                           ambient=_rgb(AMBIENT), material=material_dict(material(1.0)))
            self._geometry[key] = {k: out[k] for k in ("mask", "position", "normal")}
        return self._geometry[key]

    def image(self, case, width: int, height: int, shininess: float) -> tuple:
        """(color (H, W, 3) float64, mask (H, W) bool) of the true surface at shininess n."""
        case = _case(case)
        key = (case, int(width), int(height), float(shininess))
        if key not in self._images:
            from . import analytic
            from .peers.common import light_tuples, material_dict
            g = self.geometry(case, width, height)
            m = g["mask"]
            cam = case.camera(width, height)
            color = np.zeros(m.shape + (3,))
            color[m] = analytic.shade(g["normal"][m], g["position"][m], cam.eye, None,
                                      light_tuples(lights()), _rgb(AMBIENT),
                                      material_dict(material(shininess)))
            self._images[key] = (color, m)
        return self._images[key]

    def clear(self) -> None:
        self._geometry.clear()
        self._images.clear()


def _rgb(v) -> tuple:
    return (float(v),) * 3 if np.ndim(v) == 0 else tuple(float(x) for x in v)


# ------------------------------------------------------------------------------ the study

@dataclass
class StudyPoint:
    """One measured point: an algorithm on one tessellation at one shininess and size."""

    surface: str
    level: int              # index into the surface's levels (0 = coarsest)
    tessellation: str       # level label, e.g. "ico3" or "48x24"
    triangles: int          # faces of the mesh submitted
    rasterized: int         # triangles after culling and clipping
    algorithm: str
    shininess: float
    width: int
    height: int
    time_ms: float          # wall time per frame, median of the samples
    time_ms_q1: float       # first and third quartile of the samples
    time_ms_q3: float
    time_ms_min: float
    time_ms_max: float
    cpu_ms: float           # process CPU time per frame (all threads), median
    repeats: int            # timed samples
    threads: int
    rmse: float
    psnr: float
    max_abs: float
    mean_abs: float
    iou: float
    highlight_peak_error: float
    highlight_pos_error: float
    n_common: int
    on_front: bool = False  # on the Pareto front of its (surface, size, shininess) group

    @property
    def size(self) -> tuple:
        return (self.width, self.height)


@dataclass
class Timing:
    """Samples of one timed render (seconds): wall clock and process CPU time."""

    wall: list = field(default_factory=list)
    cpu: list = field(default_factory=list)

    def summary_ms(self) -> dict:
        if not self.wall:
            nan = math.nan
            return dict(time_ms=nan, time_ms_q1=nan, time_ms_q3=nan, time_ms_min=nan,
                        time_ms_max=nan, cpu_ms=nan, repeats=0)
        q1, med, q3 = np.percentile(np.asarray(self.wall) * 1e3, [25, 50, 75])
        return dict(time_ms=float(med), time_ms_q1=float(q1), time_ms_q3=float(q3),
                    time_ms_min=min(self.wall) * 1e3, time_ms_max=max(self.wall) * 1e3,
                    cpu_ms=statistics.median(self.cpu) * 1e3, repeats=len(self.wall))


def time_interleaved(renders: Sequence[Callable[[], object]], rounds: int = 5,
                     min_time: float = 0.01, max_burst: int = 10) -> list:
    """Time several render calls fairly on a busy machine.

    Every call is made once untimed (warm-up: the first call in a process or of a new
    ``Renderer`` is slower), then once more, untimed too, to choose its burst ``b`` so that a
    burst lasts at least ``min_time`` seconds (1 <= b <= ``max_burst``); then ``rounds``
    rounds, each making every call in turn, ``b`` times back to back. A burst of more than one
    call starts with one more untimed call, so that every sample timed follows a call of its own
    (a call right after another scene's is slower: its data are out of the cache), whatever
    its burst. Every call is timed on its own, so a point's samples are spread over the whole
    measurement and a burst of load from other processes hits every point alike. Garbage
    collection is off while timing.

    Returns one :class:`Timing` per call.
    """
    for render in renders:
        render()
    bursts = []
    for render in renders:
        t0 = _wall_clock()
        render()
        dt = _wall_clock() - t0
        bursts.append(int(min(max_burst, max(1, math.ceil(min_time / max(dt, 1e-9))))))
    out = [Timing() for _ in renders]
    was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for _ in range(max(0, int(rounds))):
            for render, burst, timing in zip(renders, bursts, out):
                if burst > 1:
                    render()
                for _ in range(burst):
                    c0 = _cpu_clock()
                    t0 = _wall_clock()
                    render()
                    timing.wall.append(_wall_clock() - t0)
                    timing.cpu.append(_cpu_clock() - c0)
    finally:
        if was_enabled:
            gc.enable()
    return out


# (the clocks time_interleaved reads: module names, so that a test can drive them)
_wall_clock = time.perf_counter
_cpu_clock = time.process_time


def time_frames(render: Callable[[], object], repeats: int = 5, min_time: float = 0.0,
                max_repeats: int = 50) -> tuple:
    """Time one render call: once untimed (warm-up), then ``repeats`` times (more, up to
    ``max_repeats``, until ``min_time`` seconds have been spent). Returns (:class:`Timing`,
    last result). ``repeats=0`` renders once, untimed (no samples)."""
    result = render()
    timing = Timing()
    if repeats <= 0:
        return timing, result
    was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        start = time.perf_counter()
        while (len(timing.wall) < repeats
               or (time.perf_counter() - start < min_time and len(timing.wall) < max_repeats)):
            c0 = time.process_time()
            t0 = time.perf_counter()
            result = render()
            timing.wall.append(time.perf_counter() - t0)
            timing.cpu.append(time.process_time() - c0)
    finally:
        if was_enabled:
            gc.enable()
    return timing, result


def _point(case: SurfaceCase, level: int, alg: Algorithm, shininess: float, frame, triangles: int,
           timing: Timing, cache: AnalyticCache) -> StudyPoint:
    from .metrics import compare
    w, h = frame.width, frame.height
    ref, ref_mask = cache.image(case, w, h, shininess)
    m = compare(frame.color, frame.mask, ref, ref_mask)
    return StudyPoint(
        surface=case.name, level=level, tessellation=case.labels[level], triangles=int(triangles),
        rasterized=int(frame.info["triangles"]), algorithm=alg.name, shininess=float(shininess),
        width=w, height=h, **timing.summary_ms(), threads=int(frame.info["threads"]),
        rmse=m.rmse, psnr=m.psnr, max_abs=m.max_abs, mean_abs=m.mean_abs, iou=m.iou,
        highlight_peak_error=m.highlight_peak_error, highlight_pos_error=m.highlight_pos_error,
        n_common=m.n_common)


def measure_point(case, level: int, algorithm, shininess: float, renderer, mesh, *,
                  cache: AnalyticCache, repeats: int = 5, min_time: float = 0.0,
                  threads: int | None = None) -> StudyPoint:
    """Time one algorithm on one mesh (``renderer`` sets the size; see :func:`time_frames`)
    and compare the last frame with the cached analytic image."""
    case = _case(case)
    alg = _algorithm(algorithm)
    scene = alg.scene(mesh, material(shininess), case.camera(renderer.width, renderer.height),
                      lights(), AMBIENT)
    timing, frame = time_frames(lambda: alg.render(renderer, scene, threads), repeats, min_time)
    return _point(case, level, alg, shininess, frame, len(mesh.faces), timing, cache)


def _mesh(case: SurfaceCase, level: int):
    import rasterkern as rk
    t = case.tessellation(level)
    return rk.Mesh(t.vertices, t.faces, normals=t.normals)


def run_study(surfaces: Iterable = tuple(SURFACES), *, algorithms: Iterable = DEFAULT_ALGORITHMS,
              shininess: Iterable[float] = SHININESS, sizes: Iterable = SIZES,
              levels: int | Sequence[int] | None = None, repeats: int = 5, min_time: float = 0.01,
              threads: int | None = None, cache: AnalyticCache | None = None,
              progress: Callable[[str], None] | None = None) -> list:
    """Measure every point of the study.

    For each surface and image size, one :class:`rasterkern.Renderer` renders every
    (level, algorithm, shininess) scene; the scenes are timed together, interleaved (see
    :func:`time_interleaved`), then each is rendered once more and compared with the
    analytic image.

    Args:
        surfaces: names (or :class:`SurfaceCase` objects) of :data:`SURFACES`.
        algorithms: names (or :class:`Algorithm` objects) of :data:`ALGORITHMS`.
        shininess: exponents n.
        sizes: image sizes, each an int (square) or (width, height).
        levels: None for every level, an int k for the first k levels, or level indices.
        repeats: timing rounds (each point gets at least this many samples); 0 skips timing
            (times NaN), for accuracy-only runs.
        min_time: seconds a point's burst of renders lasts at least, per round (at most 10
            renders a burst).
        threads: kernel threads (default: Numba's setting).
        cache: analytic images to reuse (a new cache if None).
        progress: called with a line of text per surface, size and level.

    Returns:
        list of :class:`StudyPoint`, with ``on_front`` set (see :func:`pareto_fronts`).
    """
    import rasterkern as rk
    cache = AnalyticCache() if cache is None else cache
    # (each once, in the order given: a repeated one would be measured and charted again)
    cases = _first_of_each_name(_case(s) for s in surfaces)
    algs = _first_of_each_name(_algorithm(a) for a in algorithms)
    ns = list(dict.fromkeys(float(n) for n in shininess))
    size_list = list(dict.fromkeys(_size(s) for s in sizes))
    if not (cases and algs and ns and size_list):
        raise ValueError("the study needs at least one surface, algorithm, shininess and size")
    points = []
    for case in cases:
        idx = _levels(case, levels)
        meshes = {level: _mesh(case, level) for level in idx}
        for w, h in size_list:
            renderer = rk.Renderer(w, h)
            cam = case.camera(w, h)
            t0 = time.perf_counter()
            for n in ns:
                cache.image(case, w, h, n)
            if progress:
                progress(f"{case.name} {w}x{h}: analytic reference {time.perf_counter() - t0:.1f} s")
            jobs = [(level, alg, n, alg.scene(meshes[level], material(n), cam, lights(), AMBIENT))
                    for level in idx for alg in algs for n in ns]
            renders = [(lambda alg=alg, scene=scene: alg.render(renderer, scene, threads))
                       for _, alg, _, scene in jobs]
            t0 = time.perf_counter()
            if repeats > 0:
                timings = time_interleaved(renders, repeats, min_time)
                if progress:
                    progress(f"{case.name} {w}x{h}: timed {len(jobs)} points in "
                             f"{time.perf_counter() - t0:.1f} s")
            else:
                timings = [Timing() for _ in jobs]
            for (level, alg, n, _), render, timing in zip(jobs, renders, timings):
                frame = render()
                points.append(_point(case, level, alg, n, frame, len(meshes[level].faces), timing, cache))
            if progress:
                for level in idx:
                    pts = [p for p in points[-len(jobs):] if p.level == level]
                    best = ", ".join(f"{a.name} {max(p.psnr for p in pts if p.algorithm == a.name):.1f}"
                                     for a in algs)
                    progress(f"{case.name} {w}x{h} {case.labels[level]} ({case.triangles(level)} tris): "
                             f"best PSNR {best} dB")
    pareto_fronts(points)
    return points


def _first_of_each_name(items) -> list:
    """The items in the order given, each name once (its first)."""
    out = {}
    for item in items:
        out.setdefault(item.name, item)
    return list(out.values())


def _size(s) -> tuple:
    if isinstance(s, (int, np.integer)):
        s = (int(s), int(s))
    w, h = (int(v) for v in s)
    if w < 1 or h < 1:
        raise ValueError(f"image size must be at least 1x1, got {s!r}")
    return w, h


def _levels(case: SurfaceCase, levels) -> list:
    n = len(case.levels)
    if levels is None:
        return list(range(n))
    if isinstance(levels, (int, np.integer)):
        if levels < 1:
            raise ValueError(f"levels must be >= 1, got {levels}")
        return list(range(min(int(levels), n)))
    idx = [int(i) for i in levels]
    bad = [i for i in idx if not 0 <= i < n]
    if bad:
        raise ValueError(f"{case.name} has levels 0..{n - 1}, got {bad}")
    return idx


# ----------------------------------------------------------------------------- analysis

def pareto_front(points: Iterable, time_key: str = "time_ms", error_key: str = "psnr",
                 higher_is_better: bool = True) -> list:
    """The points no other point beats: none is both at least as fast and at least as
    accurate (and strictly better in one). Sorted by time; accuracy strictly improves along
    the front. Points with a NaN error or time (not measured) are ignored."""
    pts = [p for p in points
           if not (math.isnan(getattr(p, error_key)) or math.isnan(getattr(p, time_key)))]
    sign = 1.0 if higher_is_better else -1.0
    pts.sort(key=lambda p: (getattr(p, time_key), -sign * getattr(p, error_key)))
    front, best = [], -math.inf
    for p in pts:
        e = sign * getattr(p, error_key)
        if e > best:
            front.append(p)
            best = e
    return front


def _group_key(p) -> tuple:
    return (p.surface, p.width, p.height, p.shininess)


def pareto_fronts(points: Sequence) -> dict:
    """Pareto front (PSNR against median time) per (surface, width, height, shininess) group;
    sets ``on_front`` on every point. Returns {group: front}."""
    groups: dict = {}
    for p in points:
        groups.setdefault(_group_key(p), []).append(p)
    fronts = {}
    for key, pts in groups.items():
        front = pareto_front(pts)
        ids = {id(p) for p in front}
        for p in pts:
            p.on_front = id(p) in ids
        fronts[key] = front
    return fronts


def _select(points, surface=None, shininess=None, size=None, algorithm=None) -> list:
    out = []
    for p in points:
        if surface is not None and p.surface != surface:
            continue
        if shininess is not None and p.shininess != float(shininess):
            continue
        if size is not None and p.size != _size(size):
            continue
        if algorithm is not None and p.algorithm != algorithm:
            continue
        out.append(p)
    return out


def cheapest(points: Iterable, target_psnr: float):
    """The fastest point (median time) with PSNR >= ``target_psnr``, or None (points not
    timed, time NaN, are left out)."""
    ok = [p for p in points if p.psnr >= target_psnr and not math.isnan(p.time_ms)]
    return min(ok, key=lambda p: p.time_ms) if ok else None


def triangles_to_match(points: Sequence, algorithm: str = "gouraud", reference: str = "phong") -> list:
    """For each level of ``reference``, the triangle count ``algorithm`` needs for the same
    PSNR: log(triangles) interpolated linearly in PSNR between ``algorithm``'s measured
    levels (None beyond its range). ``points`` must be one group (surface, size, shininess).

    Returns [(reference point, triangles needed or None, ratio or None)].
    """
    a = sorted(_select(points, algorithm=algorithm), key=lambda p: p.triangles)
    r = sorted(_select(points, algorithm=reference), key=lambda p: p.triangles)
    out = []
    for p in r:
        need = None
        for lo, hi in zip(a, a[1:]):
            if lo.psnr <= p.psnr <= hi.psnr and hi.psnr > lo.psnr:
                f = (p.psnr - lo.psnr) / (hi.psnr - lo.psnr)
                need = math.exp(math.log(lo.triangles) + f * (math.log(hi.triangles) - math.log(lo.triangles)))
                break
        out.append((p, need, None if need is None else need / p.triangles))
    return out


def conclusions(points: Sequence, surface: str = "sphere", shininess: float = 32.0, size=1024,
                targets: Sequence[float] = (40.0, 50.0)) -> dict:
    """Numbers for the README: the cheapest way to each PSNR target and the triangles Gouraud
    needs to match Phong, for one surface, shininess and size."""
    group = _select(points, surface=surface, shininess=shininess, size=size)
    measured = {p.algorithm for p in group}
    return {"surface": surface, "shininess": float(shininess), "size": _size(size),
            "cheapest": {float(t): cheapest(group, t) for t in targets},
            "match": (triangles_to_match(group, "gouraud", "phong")
                      if {"gouraud", "phong"} <= measured else []),
            "points": group}


def largest_size(sizes: Iterable) -> tuple:
    """The (width, height) of the most pixels; of equal ones, the first given."""
    return max(dict.fromkeys(_size(s) for s in sizes), key=lambda s: s[0] * s[1])


def _fmt_tris(n) -> str:
    n = float(n)
    if n >= 1e6:
        return f"{n / 1e6:.2g}M"
    if n >= 1e4:
        return f"{n / 1e3:.0f}k"
    if n >= 1e3:
        return f"{n / 1e3:.1f}k"
    return f"{n:.0f}"


def format_conclusions(c: dict) -> str:
    w, h = c["size"]
    lines = [f"{c['surface']}, n = {c['shininess']:g}, {w}x{h}:"]
    if not c["points"]:
        return lines[0] + " not measured"
    for t, p in c["cheapest"].items():
        if p is None:
            lines.append(f"  {t:g} dB: not reached by any measured point")
        else:
            lines.append(f"  cheapest to {t:g} dB: {p.algorithm} on {p.tessellation} "
                         f"({p.triangles} triangles), {p.time_ms:.2f} ms, {p.psnr:.1f} dB")
    for p, need, ratio in c["match"]:
        if need is None:
            lines.append(f"  gouraud to match phong {p.tessellation} ({p.psnr:.1f} dB, {p.triangles} "
                         f"triangles): beyond the measured levels")
        else:
            lines.append(f"  gouraud to match phong {p.tessellation} ({p.psnr:.1f} dB, {p.triangles} "
                         f"triangles): ~{need:.0f} triangles ({ratio:.1f}x)")
    return "\n".join(lines)


def format_front(front: Sequence, title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"  {'time ms':>9}  {'PSNR dB':>8}  {'algorithm':<15} {'level':<8} {'triangles':>9}")
    for p in front:
        lines.append(f"  {p.time_ms:9.2f}  {p.psnr:8.2f}  {p.algorithm:<15} {p.tessellation:<8} "
                     f"{p.triangles:9d}")
    return "\n".join(lines)


# --------------------------------------------------------------------- float32 vs float64

@dataclass
class PrecisionRow:
    """float32 (rasterkern) against float64 (numpy reference) on one tessellation.

    ``f32_*``: rasterkern against the float64 reference rasterizer, same algorithm and mesh,
    over the pixels both cover minus those whose coverage depends on a pixel centre lying on
    an edge (``edge_tie``): the error float32 arithmetic adds. ``tess_psnr``: rasterkern
    against the analytic surface (the tessellation error); ``ref64_psnr``: the float64
    reference against the analytic surface. ``margin_db = f32_psnr - tess_psnr``.
    """

    surface: str
    level: int
    tessellation: str
    triangles: int
    algorithm: str
    shininess: float
    width: int
    height: int
    f32_rmse: float
    f32_psnr: float
    f32_max_abs: float
    coverage_iou: float     # rasterkern vs float64 reference masks (edge ties excluded)
    edge_ties: int
    tess_rmse: float
    tess_psnr: float
    ref64_psnr: float
    margin_db: float


def precision_study(surface="sphere", *, levels: int | Sequence[int] | None = 5,
                    algorithms: Iterable = DEFAULT_ALGORITHMS, shininess: float = 32.0,
                    size=256, cache: AnalyticCache | None = None,
                    threads: int | None = None) -> list:
    """float32 kernel error against tessellation error (see :class:`PrecisionRow`).

    The float64 reference loops over triangles in Python: its time grows with the triangle
    count (about 10 s for 80k triangles), hence the default of the first 5 levels. It has
    flat, Gouraud and Phong: other algorithms (auto) are left out of this study.
    """
    import rasterkern as rk
    from .metrics import compare
    from .peers.common import peer_inputs
    from .peers.numpy_raster import render_reference
    cache = AnalyticCache() if cache is None else cache
    case = _case(surface)
    w, h = _size(size)
    renderer = rk.Renderer(w, h)
    ref, ref_mask = cache.image(case, w, h, shininess)
    rows = []
    for level in _levels(case, levels):
        mesh = _mesh(case, level)
        for a in algorithms:
            if not has_float64_reference(a):
                continue
            alg = _algorithm(a)
            cam = case.camera(w, h)
            scene = alg.scene(mesh, material(shininess), cam, lights(), AMBIENT)
            frame = alg.render(renderer, scene, threads)
            kw = peer_inputs(scene.objects[0], cam, scene.lights, scene.ambient)
            kw.pop("ortho")
            r64 = render_reference(kw.pop("vertices"), kw.pop("faces"), kw.pop("normals"),
                                   kw.pop("view"), kw.pop("proj"), w, h, mode=alg.shading,
                                   interpolation=alg.interpolation, **kw)
            keep = ~r64["edge_tie"]
            f32 = compare(frame.color, frame.mask & keep, r64["color"], r64["mask"] & keep)
            tess = compare(frame.color, frame.mask, ref, ref_mask)
            m64 = compare(r64["color"], r64["mask"], ref, ref_mask)
            rows.append(PrecisionRow(
                surface=case.name, level=level, tessellation=case.labels[level],
                triangles=len(mesh.faces), algorithm=alg.name, shininess=float(shininess),
                width=w, height=h, f32_rmse=f32.rmse, f32_psnr=f32.psnr, f32_max_abs=f32.max_abs,
                coverage_iou=f32.iou, edge_ties=int((~keep).sum()), tess_rmse=tess.rmse,
                tess_psnr=tess.psnr, ref64_psnr=m64.psnr, margin_db=f32.psnr - tess.psnr))
    return rows


# ------------------------------------------------------------- perspective vs affine

@dataclass
class InterpolationRow:
    """Perspective-correct against affine interpolation on one tessellation.

    ``perspective_psnr`` / ``affine_psnr``: each against the analytic surface;
    ``difference_psnr`` / ``difference_max_abs``: affine against perspective-correct
    (what affine interpolation changes); ``cost_db = perspective_psnr - affine_psnr``.
    """

    surface: str
    level: int
    tessellation: str
    triangles: int
    shading: str
    shininess: float
    width: int
    height: int
    perspective_psnr: float
    affine_psnr: float
    difference_psnr: float
    difference_max_abs: float
    cost_db: float


def interpolation_study(surface="sphere", *, levels: int | Sequence[int] | None = None,
                        shadings: Iterable[str] = ("gouraud", "phong"), shininess: float = 32.0,
                        size=512, cache: AnalyticCache | None = None,
                        threads: int | None = None) -> list:
    """Error of affine (screen-space) interpolation (see :class:`InterpolationRow`)."""
    import rasterkern as rk
    from .metrics import compare
    cache = AnalyticCache() if cache is None else cache
    case = _case(surface)
    w, h = _size(size)
    renderer = rk.Renderer(w, h)
    ref, ref_mask = cache.image(case, w, h, shininess)
    cam = case.camera(w, h)
    rows = []
    for level in _levels(case, levels):
        mesh = _mesh(case, level)
        for shading in shadings:
            frames = {}
            for interp in ("perspective", "affine"):
                alg = Algorithm(f"{shading}-{interp}", shading, interp)
                scene = alg.scene(mesh, material(shininess), cam, lights(), AMBIENT)
                frames[interp] = alg.render(renderer, scene, threads).copy()
            fp, fa = frames["perspective"], frames["affine"]
            mp = compare(fp.color, fp.mask, ref, ref_mask)
            ma = compare(fa.color, fa.mask, ref, ref_mask)
            d = compare(fa.color, fa.mask, fp.color, fp.mask)
            rows.append(InterpolationRow(
                surface=case.name, level=level, tessellation=case.labels[level],
                triangles=len(mesh.faces), shading=shading, shininess=float(shininess),
                width=w, height=h, perspective_psnr=mp.psnr, affine_psnr=ma.psnr,
                difference_psnr=d.psnr, difference_max_abs=d.max_abs,
                cost_db=mp.psnr - ma.psnr))
    return rows


# --------------------------------------------------------------------------- output

def write_csv(path, rows: Sequence) -> None:
    """Write dataclass rows (StudyPoint, PrecisionRow, InterpolationRow) as CSV."""
    rows = list(rows)
    path = Path(path)
    with path.open("w", newline="") as fh:
        if not rows:
            return
        names = [f.name for f in fields(rows[0])]
        writer = csv.writer(fh)
        writer.writerow(names)
        for r in rows:
            d = asdict(r)
            writer.writerow([_csv_value(d[k]) for k in names])


def read_points(path) -> list:
    """The :class:`StudyPoint` rows of a ``points.csv`` written by :func:`write_csv`."""
    types = {f.name: f.type for f in fields(StudyPoint)}
    conv = {"int": int, "float": float, "str": str, "bool": lambda v: v == "True"}
    out = []
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [k for k in types if k not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: not a points.csv of the accuracy study (missing {missing})")
        for row in reader:
            out.append(StudyPoint(**{k: conv[types[k]](row[k]) for k in types}))
    return out


def _csv_value(v):
    # repr: the shortest text that reads back as the same float, so a chart redrawn with
    # --from-csv ranks and prints exactly the points that were measured
    if isinstance(v, float):
        return repr(v)
    return v


_STYLE = {"flat": ("#1f77b4", "s"), "gouraud": ("#ff7f0e", "^"), "phong": ("#2ca02c", "o"),
          "gouraud-affine": ("#d62728", "v"), "phong-affine": ("#9467bd", "D"),
          "auto": ("#8c564b", "P")}
_EXTRA_COLOURS = ("#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def _style(name: str, order: Sequence[str]) -> tuple:
    if name in _STYLE:
        return _STYLE[name]
    extras = [a for a in order if a not in _STYLE]
    return _EXTRA_COLOURS[extras.index(name) % len(_EXTRA_COLOURS)], "P"


def _plot_group(ax, group: Sequence, targets: Sequence[float] = (40.0, 50.0), labels: bool = True,
                legend: bool = True) -> None:
    algs = list(dict.fromkeys(p.algorithm for p in group))
    for t in targets:
        ax.axhline(t, color="0.75", lw=0.8, ls=":", zorder=0)
    front = pareto_front(group)
    if front:
        xs = [p.time_ms for p in front]
        ys = [p.psnr for p in front]
        ax.step(xs, ys, where="post", color="0.35", lw=1.0, ls="--", zorder=1, label="Pareto front")
    for a in algs:
        pts = sorted(_select(group, algorithm=a), key=lambda p: p.triangles)
        colour, marker = _style(a, algs)
        ax.plot([p.time_ms for p in pts], [p.psnr for p in pts], marker=marker, color=colour,
                ms=4.5, lw=1.4, label=a, zorder=2)
        if labels:
            for p in pts:
                ax.annotate(_fmt_tris(p.triangles), (p.time_ms, p.psnr), xytext=(3, -9),
                            textcoords="offset points", fontsize=6.5, color=colour)
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    ax.set_xscale("log")
    ax.autoscale_view()
    lo, hi = ax.get_xlim()   # (the axis as drawn: one point gets a decade about it)
    ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=_log_ticks(lo, hi)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(True, which="both", color="0.92", lw=0.6)
    if legend:
        ax.legend(fontsize=7.5, loc="best")


# the multiples of each power of ten a time axis is labelled at, the first of these giving it
# at least three labels over the times charted (1, 2, 5 alone left a panel of 0.6-1.9 ms with one)
_LOG_TICK_SETS = ((1.0, 2.0, 5.0), (1.0, 2.0, 3.0, 5.0, 7.0), tuple(float(k) for k in range(1, 10)),
                  (1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0),
                  tuple(round(1.0 + 0.1 * k, 1) for k in range(90)),
                  tuple(round(1.0 + 0.05 * k, 2) for k in range(180)))


def _log_ticks(lo: float, hi: float) -> tuple:
    """The subs of the major ticks of a log axis from ``lo`` to ``hi`` (its limits, > 0)."""
    if not (0.0 < lo < hi and math.isfinite(hi)):
        return _LOG_TICK_SETS[0]
    decades = range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
    for subs in _LOG_TICK_SETS:
        if sum(lo <= k * 10.0 ** d <= hi for d in decades for k in subs) >= 3:
            return subs
    return _LOG_TICK_SETS[-1]


def _xlabel(points) -> str:
    reps = sorted({p.repeats for p in points})
    threads = sorted({p.threads for p in points})
    rep = f"{reps[0]}" if len(reps) == 1 else f"{reps[0]}-{reps[-1]}"
    th = ",".join(str(t) for t in threads)
    return f"time per frame, ms (median of {rep} renders, {th} threads; log scale)"


YLABEL = "PSNR vs analytic surface, dB (higher = more accurate)"


def plot_pareto(points: Sequence, path, *, shininess: float = 32.0, size=None,
                surfaces: Sequence[str] | None = None, title: str | None = None) -> None:
    """One panel per surface at one shininess and size: PSNR against median time, a curve per
    algorithm, points labelled by triangle count, the Pareto front dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    size = _size(size) if size is not None else largest_size(p.size for p in points)
    surfaces = list(surfaces) if surfaces else list(dict.fromkeys(p.surface for p in points))
    groups = [(s, _select(points, surface=s, shininess=shininess, size=size)) for s in surfaces]
    groups = [(s, g) for s, g in groups if g]
    if not groups:
        raise ValueError(f"no points at n = {shininess:g}, {size[0]}x{size[1]}")
    fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.2), squeeze=False)
    for i, (ax, (s, g)) in enumerate(zip(axes[0], groups)):
        _plot_group(ax, g, legend=(i == 0))
        ax.set_title(s, fontsize=10)
        ax.set_xlabel(_xlabel(g), fontsize=7.5)
        if i == 0:
            ax.set_ylabel(YLABEL, fontsize=8.5)
    fig.suptitle(title or f"Speed against accuracy: n = {shininess:g}, {size[0]}x{size[1]}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_shininess(points: Sequence, path, shininess: float, *, surfaces: Sequence[str] | None = None) -> None:
    """The chart for one shininess: rows = image sizes, columns = surfaces."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pts = _select(points, shininess=shininess)
    if not pts:
        raise ValueError(f"no points at n = {shininess:g}")
    sizes = sorted({p.size for p in pts}, key=lambda s: s[0] * s[1])
    surfaces = list(surfaces) if surfaces else list(dict.fromkeys(p.surface for p in pts))
    fig, axes = plt.subplots(len(sizes), len(surfaces), figsize=(4.6 * len(surfaces), 3.9 * len(sizes)),
                             squeeze=False)
    for r, size in enumerate(sizes):
        for c, s in enumerate(surfaces):
            ax = axes[r][c]
            g = _select(pts, surface=s, size=size)
            if not g:
                ax.set_visible(False)
                continue
            _plot_group(ax, g, legend=(r == 0 and c == 0))
            ax.set_title(f"{s}, {size[0]}x{size[1]}", fontsize=10)
            ax.set_xlabel(_xlabel(g), fontsize=7.5)
            if c == 0:
                ax.set_ylabel(YLABEL, fontsize=8.5)
    fig.suptitle(f"Speed against accuracy: shininess n = {shininess:g}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_outputs(points: Sequence, out_dir, *, main_shininess: float | None = None,
                  precision: Sequence = (), interpolation: Sequence = (), size=None) -> list:
    """Write the charts and CSVs into ``out_dir``; returns the written paths.

    ``pareto.png``: one panel per surface at ``main_shininess`` (default: n = 32 if measured,
    else the middle exponent) and ``size`` (default: the largest, :func:`largest_size`);
    ``pareto_n<n>.png``: per shininess, every
    size; ``points.csv``: every point (with ``on_front``); ``precision.csv`` and
    ``interpolation.csv`` when those studies were run.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ns = sorted({p.shininess for p in points})
    if not ns:
        raise ValueError("no points to write")
    if main_shininess is None:
        main_shininess = 32.0 if 32.0 in ns else ns[len(ns) // 2]
    written = []
    path = out / "points.csv"
    write_csv(path, points)
    written.append(path)
    path = out / "pareto.png"
    plot_pareto(points, path, shininess=main_shininess, size=size)
    written.append(path)
    for n in ns:
        path = out / f"pareto_n{n:g}.png"
        plot_shininess(points, path, n)
        written.append(path)
    if precision:
        path = out / "precision.csv"
        write_csv(path, precision)
        written.append(path)
    if interpolation:
        path = out / "interpolation.csv"
        write_csv(path, interpolation)
        written.append(path)
    return written
