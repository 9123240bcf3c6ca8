"""The pipeline, top to bottom: scene → vertex stage → clipping and triangle setup → binning →
raster kernels → frame buffer → output. This module only validates and sequences; every loop
over vertices, triangles or pixels is a Numba kernel that takes whole arrays.
"""

from __future__ import annotations

import sys
import threading
import time

import numba
import numpy as np

from . import auto, raster, triangle_setup as ts, vertex, warmup
from .camera import Camera, OrthographicCamera
from .framebuffer import Framebuffer
from .output import save_image
from .reflection import ROW_SCRATCH_ROWS, pack_lights, pack_material, pack_view, shading_origin
from .shaders import pack_camera
from .scene import (Material, Scene, SceneObject, camera_for, camera_from_trimesh,
                    check_interpolation, check_shader_mode, check_shading, default_lights_for,
                    iter_lights)
from .auto import DEFAULT_TAU
from .validate import MAX_MAGNITUDE, flag, positive_int, positive_number, thread_count

# Rows per band owned by one thread. 32, not 8: a bunny triangle at 1080p spans ~3 rows, and
# in bands of 8 it was binned to 1.52 bands on average (1.13 in bands of 32), each bin entry
# costing the raster its own edge set-up and row walk; frames 0.85-0.91x on two threads
# (bench/NOTES.md).
BAND_HEIGHT = 32
GBUFFER_PAD = 16       # extra columns per G-buffer row (see Renderer._deferred_scratch)
BIN_CHUNKS = 64        # triangle chunks for the parallel binning passes (any value is exact)
GUARD_MARGIN = 8192.0  # guard band, in pixels beyond each side of the image
WIRE_DEPTH_TOLERANCE = 1e-4  # relative depth-key slack that lets a line show on its own surface
WIREFRAME_STYLES = ("hidden", "all")
# The largest Gouraud intensity·q a scene may give a vertex: a triangle's intensity gradient is
# its change over the triangle's thickness, and setup drops a triangle whose plane passes
# triangle_setup._MAX_PLANE (1e30), so values near 1e30 left holes at silhouettes, where the
# intensity falls to 0 across thin triangles. 1e-6 of that leaves room for gradients a million
# times the values (triangles down to ~1e-6 pixel thick).
GOURAUD_MAX = MAX_MAGNITUDE * 1e-6
# Below these sizes a stage runs on one thread: waking the other threads for a kernel launch
# costs ~0.1 ms, more than they save on little work (measured per stage; bench/NOTES.md "Small
# stages on one thread"). The images are the same either way.
SERIAL_BELOW = {
    "transform": 8192,      # vertices
    "shade_vertices": 4096,  # vertices (Gouraud, auto)
    "count": 16384,         # faces
    "setup": 4096,          # faces (also the auto classifier)
    "binning": 16384,       # screen triangles
    "clear": 1 << 19,       # pixels
    "raster": 1 << 14,      # pixels
}


class Frame:
    """One rendered image.

    Attributes:
        color: (H, W, 3) float32 linear colour, unclamped; background where empty.
        depth: (H, W) float32 view-space depth (distance along the view direction), inf where
            empty; computed from the depth buffer on first access.
        face_id: (H, W) int32 index of the face seen, −1 where empty; faces are numbered across
            the scene's objects in order (object k's faces follow object k−1's).
        mask: (H, W) bool, True where a surface (or a wireframe line) was drawn.
        info: per-frame facts: triangle counts per object and stage timings in seconds.

    Frames from :func:`render` own their arrays. Frames from :meth:`Renderer.render` are
    read-only views of the renderer's buffers, valid until its next render: reading
    ``color``, ``depth``, ``face_id`` or ``mask`` of a stale frame raises RuntimeError (an
    array read before stays a view of buffers the later frame has written); :meth:`copy`
    keeps one. A frame built directly, ``Frame(color, face_id[, info, depth])``, has the
    arrays it is given (its ``depth`` raises ValueError if it was given none).
    """

    def __init__(self, color: np.ndarray, face_id: np.ndarray, info: dict | None = None,
                 depth: np.ndarray | None = None, *, resolve_depth=None, renderer=None,
                 serial: int = 0) -> None:
        for name, a in (("color", color), ("face_id", face_id), ("depth", depth)):
            if a is not None and not isinstance(a, np.ndarray):
                raise TypeError(f"Frame: {name} must be a numpy array, got {type(a).__name__}")
        shape = color.shape
        if len(shape) != 3 or shape[2] != 3:
            raise ValueError(f"Frame: color must be an (H, W, 3) array, got shape {shape}")
        for name, a in (("face_id", face_id), ("depth", depth)):
            if a is not None and a.shape != shape[:2]:
                raise ValueError(f"Frame: {name} must be an (H, W) = {shape[:2]} array, got "
                                 f"shape {a.shape}")
        self._color = color
        self._face_id = face_id
        self.info = {} if info is None else info
        self._depth = depth
        self._resolve_depth = resolve_depth
        self._renderer = renderer
        self._serial = serial

    @property
    def _stale(self) -> bool:
        return self._renderer is not None and self._renderer._serial != self._serial

    def _check_current(self) -> None:
        if self._stale:
            raise RuntimeError("this frame's buffers were reused by a later render of its "
                               "Renderer; keep frames with frame.copy()")

    @property
    def color(self) -> np.ndarray:
        self._check_current()
        return self._color

    @color.setter
    def color(self, value: np.ndarray) -> None:  # (``frame.color *= 2`` on a frame it owns)
        self._check_current()
        self._color = value

    @property
    def face_id(self) -> np.ndarray:
        self._check_current()
        return self._face_id

    @face_id.setter
    def face_id(self, value: np.ndarray) -> None:
        self._check_current()
        self._face_id = value

    @property
    def depth(self) -> np.ndarray:
        self._check_current()
        if self._depth is None:
            if self._resolve_depth is None:
                raise ValueError("this Frame was built without a depth array")
            self._depth = self._resolve_depth()
        return self._depth

    def _depth_if_any(self) -> np.ndarray | None:
        return None if self._depth is None and self._resolve_depth is None else self.depth

    @property
    def mask(self) -> np.ndarray:
        return self.face_id >= 0

    @property
    def width(self) -> int:
        return self._color.shape[1]

    @property
    def height(self) -> int:
        return self._color.shape[0]

    def copy(self) -> "Frame":
        """A frame that owns (writable) copies of every array."""
        depth = self._depth_if_any()
        return Frame(self.color.copy(), self.face_id.copy(), dict(self.info),
                     None if depth is None else depth.copy())

    def __reduce__(self):
        # pickled (and deep-copied) as a frame that owns its arrays: depth resolved, no tie to
        # a renderer (a stale frame raises, as reading it does)
        depth = self._depth_if_any()
        return (Frame, (np.array(self.color), np.array(self.face_id), dict(self.info),
                        None if depth is None else np.array(depth)))

    def save(self, path) -> None:
        """Write the colour: PNG/JPEG/… 8-bit clamped (no gamma); .npy and .exr keep float32."""
        save_image(path, self.color)

    def __repr__(self) -> str:
        if self._stale:
            return f"Frame({self.width}x{self.height}, stale)"
        return (f"Frame({self.width}x{self.height}, {int(self.mask.sum())} pixels covered, "
                f"{self.info.get('triangles', '?')} triangles)")


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


class _Workspace:
    """Grow-only scratch arrays, so repeated frames allocate nothing once warm."""

    def __init__(self) -> None:
        self._bufs: dict = {}

    def get(self, name: str, shape: tuple, dtype) -> np.ndarray:
        size = 1
        for n in shape:
            size *= int(n)
        buf = self._bufs.get(name)
        if buf is None or buf.dtype != dtype or buf.size < size:
            buf = np.empty(max(size, 1), dtype=dtype)
            self._bufs[name] = buf
        return buf[:size].reshape(shape)


class Renderer:
    """Renders frames of one size, keeping its buffers between frames (for animation loops).

    A Renderer is not meant to be shared by two Python threads at once; give each thread its own
    (they may render concurrently: the kernels share no mutable state).

    Args:
        width, height: image size in pixels.
    """

    def __init__(self, width: int, height: int) -> None:
        self.width = positive_int(width, "width")
        self.height = positive_int(height, "height")
        self.framebuffer = Framebuffer(self.width, self.height)
        self._ws = _Workspace()
        self._lock = threading.Lock()
        self._serial = 0
        self._gbuffer = None
        self._framing: dict = {}  # what frames the last scene bounds asked for (_kept)

    def _deferred_scratch(self, phong: bool) -> tuple:
        """The per-thread G-buffer scratch of :func:`rasterkern.raster.fill_triangles`: full
        size when the object has Phong triangles (made once, then reused; the raster leaves
        ``gface`` all -1), empty otherwise. One copy per thread Numba can run (the most
        ``threads=`` can ask for)."""
        copies = numba.config.NUMBA_NUM_THREADS
        if not phong:
            return (np.empty((copies, 0, 7, 0), np.float32), np.empty((copies, 0, 0), np.int32),
                    np.empty((copies, 0, 2), np.int32), np.empty((copies, 13, 0), np.float32))
        if self._gbuffer is None:
            # rows padded by GBUFFER_PAD columns: with a row length that is a multiple of 4 KB
            # (W = 1024, 2048, ...) the seven rows a pixel's stores go to share cache sets
            padded = self.width + GBUFFER_PAD
            self._gbuffer = (np.zeros((copies, BAND_HEIGHT, 7, padded), np.float32),
                             np.full((copies, BAND_HEIGHT, padded), -1, np.int32),
                             np.zeros((copies, BAND_HEIGHT, 2), np.int32),
                             np.zeros((copies, 13, padded), np.float32))
        return self._gbuffer

    def render(self, scene, camera=None, *, lights=None, material: Material | None = None,
               ambient=None, shading: str | None = None, interpolation: str = "perspective",
               cull_backfaces: bool = True, wireframe: str = "hidden",
               threads: int | None = None, shader=None, tau: float = DEFAULT_TAU,
               show_choice: bool = False) -> Frame:
        """Render ``scene`` (an :class:`rk.Scene`, or a mesh: rk.Mesh, trimesh.Trimesh,
        trimesh.Scene or a (vertices, faces) pair).

        Args:
            camera: overrides the scene's camera; a trimesh.Scene's own camera (if it holds
                one) is used at this renderer's size; otherwise defaults to one framing the
                scene, at this renderer's size.
            lights: a list of lights, or one light (for a bare mesh; overrides a scene's);
                ``[]`` for none. None: the scene's own, and for a bare mesh (or a scene whose
                lights are None) two default lights framing the scene.
            material: the material of a bare mesh (default ``Material()``), or, given with a
                scene, the one that replaces every object's own.
            ambient: Ia, scalar or RGB (default: the scene's, or 1.0).
            shading: "wireframe", "flat", "gouraud", "phong" or "auto" — for a bare mesh, or to
                override every object's own mode.
            interpolation: "perspective" (perspective-correct) or "affine" (screen-linear).
            cull_backfaces: drop faces seen from behind; if False they are lit with flipped normals.
            wireframe: "hidden" (edges depth-tested against the object's own surface) or "all".
            threads: number of threads for the kernels (default: Numba's setting); a stage
                with little work (a small mesh or image, see ``SERIAL_BELOW``) runs on one.
            shader: a shading function (or built-in shader name) for every object, replacing
                their materials' own; see :mod:`rasterkern.shaders`.
            tau: for shading="auto", the largest intensity error allowed against Phong (default
                half an 8-bit level, 0.5/255); see :mod:`rasterkern.auto`.
            show_choice: colour every pixel by the algorithm its triangle was shaded with
                (flat blue, Gouraud green, Phong red, wireframe white; brightness from the
                shaded intensity) — to see what "auto" chose.
        """
        tau = positive_number(tau, "tau")
        cull_backfaces = flag(cull_backfaces, "cull_backfaces")
        show_choice = flag(show_choice, "show_choice")
        scene = _as_scene(scene, camera=camera, lights=lights, material=material, ambient=ambient,
                          shading=shading, shader=shader, size=(self.width, self.height))
        check_interpolation(interpolation)
        if wireframe not in WIREFRAME_STYLES:
            raise ValueError(f"wireframe must be one of {', '.join(WIREFRAME_STYLES)}; got {wireframe!r}")
        names = [obj.name or f"object{index}" for index, obj in enumerate(scene.objects)]
        boxes = [_world_box(obj, name) for obj, name in zip(scene.objects, names)]
        cam = scene.camera
        framed = cam is None or (lights is None and scene.lights is None)
        bounds = scene.bounds if framed else None   # (what frames a scene without them)
        if cam is None:
            cam = self._kept("camera", bounds,
                             lambda: camera_for(bounds, self.width, self.height))
        if not isinstance(cam, (Camera, OrthographicCamera)):
            raise TypeError(f"camera must be an rk.Camera or rk.OrthographicCamera, got {cam!r}")
        if (cam.width, cam.height) != (self.width, self.height):
            raise ValueError(f"camera size {cam.width}x{cam.height} differs from the renderer's "
                             f"{self.width}x{self.height}")
        if threads is not None:
            threads = thread_count(threads)
        if lights is not None:
            scene_lights = iter_lights(lights)
        else:
            scene_lights = (scene.lights if scene.lights is not None else
                            list(self._kept("lights", bounds,
                                            lambda: tuple(default_lights_for(bounds)))))
        q_max = []  # each object's largest 1/w (see _check_ranges)
        for obj, name, box in zip(scene.objects, names, boxes):
            check_shader_mode(obj, name)
            q_max.append(_check_ranges(obj, name, box, cam, scene_lights, scene.ambient,
                                       interpolation == "perspective"))
        with self._lock:
            previous = numba.get_num_threads()
            if threads is not None:
                numba.set_num_threads(threads)
            try:
                return self._render(scene, cam, scene_lights, interpolation, cull_backfaces,
                                    wireframe, tau, show_choice, q_max)
            finally:
                numba.set_num_threads(previous)

    def _kept(self, what: str, bounds: np.ndarray, make):
        """``make()``, the framing ``what`` ("camera" or "lights") of scene ``bounds`` ((2, 3)),
        kept for the last few bounds (cameras and lights are immutable), so that the frames of
        a scene without a camera or lights do not make them again (~0.5 ms a frame)."""
        key = (what, bounds.tobytes())
        found = self._framing.get(key)
        if found is None:
            if len(self._framing) >= 4:
                self._framing.clear()
            found = self._framing[key] = make()
        return found

    def _compile_vertex_shading(self, objects, packed_lights, view, camera_block,
                                threads_for) -> None:
        """Compile (or load) the built-in vertex shading as the Gouraud or auto objects among
        ``objects`` will call it, on the threads it will run on, by calling it for no vertex
        (argument types like the real call's: one compiled version serves both)."""
        for obj in objects:
            mode = ts.MODE_IDS[obj.shading]
            if mode not in (ts.GOURAUD, ts.AUTO) or _kernels_for(obj, mode) is not _BuiltinKernels:
                continue
            threads_for("shade_vertices", len(obj.mesh.vertices))
            none = np.zeros((0, 3), np.float32)
            _BuiltinKernels.shade_vertices(none, none, np.float32(1.0), packed_lights,
                                           pack_material(obj.material, 1.0), view,
                                           camera_block, self._vertex_scratch(),
                                           np.zeros((0, 3), np.float32))

    def _vertex_scratch(self) -> np.ndarray:
        """The vertex shading's work space (:func:`rasterkern.vertex.shade_vertices`)."""
        return self._ws.get("vertex_scratch",
                            (vertex.VERTEX_GROUPS, ROW_SCRATCH_ROWS, vertex.VERTEX_BLOCK),
                            np.float32)

    def _render(self, scene: Scene, cam, lights, interpolation, cull, wireframe, tau,
                show_choice, q_max) -> Frame:
        fb = self.framebuffer
        # the earlier frames share the buffers this frame is about to write: they are stale
        # from here on, also if this frame fails half-way (a shader's error after the raster)
        self._serial += 1
        choices = []
        ws = self._ws
        timings = {"vertex": 0.0, "setup": 0.0, "binning": 0.0, "raster": 0.0}
        frame_threads = numba.get_num_threads()

        def threads_for(stage, size):
            numba.set_num_threads(1 if size < SERIAL_BELOW[stage] else frame_threads)

        pixels = self.width * self.height
        far_key = np.float32(-2.0 if cam.orthographic else 1.0 / cam.far)  # see triangle_setup
        background = np.asarray(scene.background, dtype=np.float32)
        # The frame's first raster call clears each band right before drawing into it (one
        # pass over those rows instead of two, bench/NOTES.md); a frame without a raster call
        # clears on its own (clear_now).
        pending_clear = fb.clear_kind(background, far_key)
        timings["clear"] = 0.0

        def clear_now():
            t = time.perf_counter()
            threads_for("clear", pixels)
            fb.clear(background, far_key)
            timings["clear"] += time.perf_counter() - t

        clip_matrix = cam.clip_matrix()
        perspective_interp = interpolation == "perspective"
        # the built-in kernels shade each object relative to its shading origin (its bounds'
        # point nearest the eye: positions, lights and the eye taken from it in float64, see
        # rasterkern.reflection); a user's shader is given world space, as documented
        # (rasterkern.shaders)
        frames = {}

        def shading_frame(origin):
            """(origin, packed lights, view, unprojection) for the shading origin ``origin``
            ((3,) float64; None: the world's, a user's shader's)."""
            key = None if origin is None else origin.tobytes()
            if key not in frames:
                frames[key] = (origin, pack_lights(lights, origin), pack_view(cam, origin),
                               raster.pack_unprojection(cam, perspective_interp, origin))
            return frames[key]

        camera_block = pack_camera(cam)
        guard = np.array([1.0 + 2.0 * GUARD_MARGIN / self.width,
                          1.0 + 2.0 * GUARD_MARGIN / self.height])
        n_bands = (self.height + BAND_HEIGHT - 1) // BAND_HEIGHT
        objects_info = []
        user_shaded = []  # (first face id, end, shader) of the objects a user's shader shades
        face_offset = 0
        for index, obj in enumerate(scene.objects):
            mesh = obj.mesh
            mode = ts.MODE_IDS[obj.shading]
            nv = len(mesh.vertices)
            nf = len(mesh.faces)
            material = pack_material(obj.material, scene.ambient)
            obj_cull = cull and not (mode == ts.WIREFRAME and wireframe == "all")
            # -- vertex stage
            t = time.perf_counter()
            world = ws.get("world", (nv, 3), np.float32)
            normals = ws.get("normals", (nv, 3), np.float32)
            clip = ws.get("clip", (nv, 4), np.float64)
            screen = ws.get("screen", (nv, 2), np.float64)
            codes = ws.get("codes", (nv,), np.int32)
            model = obj.transform
            normal_matrix = np.linalg.inv(model[:3, :3]).T.copy()
            faces = obj.drawn_faces  # (wound the other way under a mirroring transform)
            kernels = _kernels_for(obj, mode)
            user_shader = _user_shader(obj, mode)
            origin, packed_lights, view, unproject = shading_frame(
                shading_origin(cam.eye, mesh.world_bounds(model)) if kernels is _BuiltinKernels
                else None)
            threads_for("transform", nv)
            # (flat and wireframe triangles read no vertex normal)
            # (inside: every vertex is inside the view volume, so no face needs clipping or is
            # outside it, and the next passes need not read the codes)
            code_union = vertex.transform_vertices(
                mesh.vertices, mesh.normals, model, normal_matrix, clip_matrix, self.width,
                self.height, guard, world, normals, clip, screen, codes,
                mode not in (ts.FLAT, ts.WIREFRAME),
                ws.get("code_union", (numba.config.NUMBA_NUM_THREADS,), np.int32), origin)
            inside = code_union == 0
            clipping = (code_union & ts.NEEDS_CLIPPING) != 0  # (else no kernel that clips)

            def vertex_intensities():
                """Gouraud's (front, back) intensities of every vertex."""
                threads_for("shade_vertices", nv)
                front = ws.get("int_front", (nv, 3), np.float32)
                vscratch = self._vertex_scratch()
                kernels.shade_vertices(world, normals, np.float32(1.0), packed_lights, material,
                                       view, camera_block, vscratch, front)
                if user_shader:
                    _check_vertex_shading(front, obj.material.shader, q_max[index])
                if obj_cull:
                    return front, front
                back = ws.get("int_back", (nv, 3), np.float32)
                kernels.shade_vertices(world, normals, np.float32(-1.0), packed_lights,
                                       material, view, camera_block, vscratch, back)
                if user_shader:
                    _check_vertex_shading(back, obj.material.shader, q_max[index])
                return front, back

            # (auto shades its vertices once it knows some face is Gouraud, after classifying)
            front = back = ws.get("int_none", (1, 3), np.float32)
            if mode == ts.GOURAUD:
                front, back = vertex_intensities()
            timings["vertex"] += time.perf_counter() - t
            # -- clipping and triangle setup
            t = time.perf_counter()
            counts = ws.get("counts", (nf,), np.int32)
            threads_for("count", nf)
            # (a wireframe keeps the faces that cover no pixel: their edges are still lines)
            ts.count_triangles(faces, clip, screen, codes, self.width, self.height, guard,
                               obj_cull, mode != ts.WIREFRAME, counts, inside,
                               ts.affine_fans(mode, cam.orthographic, perspective_interp),
                               clipping)
            block_start = ws.get("block_start", (ts.face_blocks(nf),), np.int64)
            n_tri = ts.block_offsets(counts, block_start)
            choice_info = None
            threads_for("setup", nf)
            if mode == ts.AUTO:
                face_choice = ws.get("face_choice", (nf,), np.int8)
                auto.classify_faces(faces, counts, world, normals, packed_lights, material,
                                    view, np.float64(tau),
                                    ws.get("classify_scratch", auto.CLASSIFY_SCRATCH_SHAPE,
                                           np.float64),
                                    face_choice)
                chosen = ws.get("choice_counts", (4,), np.int64)
                auto.count_choices(face_choice, chosen)
                choice_info = {"flat": int(chosen[auto.CHOSE_FLAT]),
                               "gouraud": int(chosen[auto.CHOSE_GOURAUD]),
                               "phong": int(chosen[auto.CHOSE_PHONG]), "tau": float(tau)}
                if show_choice:
                    choices.append(face_choice.copy())
                # every drawn face given one algorithm: that algorithm's own kernels draw them
                # (setup and the raster treat a face alike either way, so the image is the same;
                # auto's mixed rows cost more than a plain frame's)
                drawn = choice_info["flat"] + choice_info["gouraud"] + choice_info["phong"]
                for single, chose in ((ts.FLAT, auto.CHOSE_FLAT), (ts.GOURAUD, auto.CHOSE_GOURAUD),
                                      (ts.PHONG, auto.CHOSE_PHONG)):
                    if drawn and chosen[chose] == drawn:
                        mode = single
                if choice_info["gouraud"]:
                    t_vertex = time.perf_counter()
                    front, back = vertex_intensities()
                    t_vertex = time.perf_counter() - t_vertex
                    timings["vertex"] += t_vertex
                    t += t_vertex  # (not setup's time)
                    threads_for("setup", nf)
            else:
                face_choice = ws.get("face_choice_none", (1,), np.int8)
                if show_choice:
                    choices.append(np.full(nf, mode, dtype=np.int8))
            slots = ts.plane_slots(mode, cam.orthographic, perspective_interp)
            tri_face = ws.get("tri_face", (n_tri,), np.int32)
            tri_xy = ws.get("tri_xy", (n_tri, 6), np.float64)
            tri_rows = ws.get("tri_rows", (n_tri, 2), np.int32)
            tri_flags = ws.get("tri_flags", (n_tri,), np.int32)
            tri_normal = ws.get("tri_normal", (n_tri, 3), np.float32)
            tri_planes = ws.get(f"tri_planes{slots}", (n_tri, slots, 3), np.float32)
            if n_tri:
                ts.setup_triangles(mode, face_choice, faces, counts, block_start, clip, screen,
                                   codes, world, normals, front, back,
                                   np.asarray(obj.material.color, dtype=np.float32),
                                   self.width, self.height, guard, obj_cull, cam.orthographic,
                                   perspective_interp, packed_lights, material, view,
                                   ws.get("setup_scratch",
                                          (ts.FACE_GROUPS, ts.SETUP_SCRATCH_ROWS, ts.FACE_BLOCK),
                                          np.float32),
                                   tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes,
                                   inside, clipping)
            timings["setup"] += time.perf_counter() - t
            # -- binning
            t = time.perf_counter()
            chunk_counts = ws.get("chunk_counts", (BIN_CHUNKS, n_bands), np.int64)
            chunk_offsets = ws.get("chunk_offsets", (BIN_CHUNKS, n_bands), np.int64)
            band_start = ws.get("band_start", (n_bands + 1,), np.int64)
            threads_for("binning", n_tri)
            margin = ts.WIRE_BIN_MARGIN if mode == ts.WIREFRAME else 0
            ts.bin_count(tri_rows, BAND_HEIGHT, n_bands, margin, BIN_CHUNKS, chunk_counts)
            n_entries = ts.bin_offsets(chunk_counts, band_start, chunk_offsets)
            bins = ws.get("bins", (n_entries,), np.int32)
            ts.bin_fill(tri_rows, BAND_HEIGHT, n_bands, margin, BIN_CHUNKS, chunk_offsets, bins)
            timings["binning"] += time.perf_counter() - t
            # -- raster
            t = time.perf_counter()
            gbuf, gface, gspan, rowwork = self._deferred_scratch(mode in (ts.PHONG, ts.AUTO))
            # what this object's fill clears: the frame, if it is the first fill and there is one
            # (a wireframe fills for its hidden lines only)
            fills = n_tri > 0 and (mode != ts.WIREFRAME or wireframe == "hidden")
            clear = pending_clear if fills else raster.NO_CLEAR
            if pending_clear != raster.NO_CLEAR and not fills:
                clear_now()
            pending_clear = raster.NO_CLEAR
            # (a no-op unless a command-line run started compiling the raster kernels in the
            # background, rasterkern.warmup; while it runs, the vertex shading of a later
            # object compiles here)
            warmup.wait_for_background_compile(
                meanwhile=lambda: self._compile_vertex_shading(scene.objects[index + 1:],
                                                               packed_lights, view,
                                                               camera_block, threads_for))
            threads_for("raster", pixels)
            if fills:
                # a wireframe's faces write depth only (write_color False: invisible occluders)
                # and each band's edges are drawn after them
                kernels.fill_triangles(mode, mode != ts.WIREFRAME, BAND_HEIGHT, n_bands,
                                       band_start, bins, tri_face, tri_xy, tri_rows, tri_flags,
                                       tri_normal, tri_planes, face_offset, packed_lights,
                                       material, view, camera_block, unproject, background,
                                       fb.color, fb.zbuf, fb.face_id, fb.dirty, gbuf, gface,
                                       gspan, rowwork, clear, far_key,
                                       np.float32(WIRE_DEPTH_TOLERANCE))
            if n_tri and mode == ts.WIREFRAME and not fills:  # (else drawn by the fill)
                raster.draw_edges(BAND_HEIGHT, n_bands, band_start, bins, tri_face, tri_xy,
                                  tri_rows, tri_flags, tri_planes, face_offset,
                                  np.float32(WIRE_DEPTH_TOLERANCE), fb.color, fb.zbuf, fb.face_id,
                                  fb.dirty)
            if clear != raster.NO_CLEAR:  # done, by the fill above (not before: it may fail)
                fb.mark_cleared(background, far_key)
            timings["raster"] += time.perf_counter() - t
            objects_info.append({"name": obj.name or f"object{index}", "shading": obj.shading,
                                 "faces": nf, "triangles": n_tri, "bin_entries": n_entries})
            if user_shader:
                user_shaded.append((face_offset, face_offset + nf, obj.material.shader))
            if choice_info is not None:
                objects_info[-1]["auto"] = choice_info
            face_offset += nf
        if pending_clear != raster.NO_CLEAR:  # no object at all
            clear_now()
        if user_shaded:
            _check_shader_output(fb.color, fb.face_id, user_shaded)
        info = {"objects": objects_info, "timings": timings,
                "triangles": sum(o["triangles"] for o in objects_info),
                "faces": face_offset, "threads": frame_threads,
                "interpolation": interpolation}
        autos = [o["auto"] for o in objects_info if "auto" in o]
        if autos:
            info["auto"] = {k: sum(a[k] for a in autos) for k in ("flat", "gouraud", "phong")}
            info["auto"]["tau"] = float(tau)
        if show_choice:
            _paint_choice(fb, np.concatenate(choices) if choices else np.zeros(0, np.int8))

        def resolve_depth():
            fb.resolve(cam)
            return _read_only(fb.depth)

        return Frame(_read_only(fb.color), _read_only(fb.face_id), info,
                     resolve_depth=resolve_depth, renderer=self, serial=self._serial)


# Clipping a triangle at the near plane locates the cut in float64, to about 1e-16 of the
# triangle's coordinates; divided by w = near that error is magnified 1/near times on screen.
NEAR_PRECISION = 1e-12


def _world_box(obj: SceneObject, name: str) -> np.ndarray:
    """(8, 4) world-space corners of the object's bounding box; raises ValueError when they leave
    ±MAX_MAGNITUDE (world positions are float32 in the kernels)."""
    lo, hi = obj.mesh.bounds
    box = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                    for z in (lo[2], hi[2])]) @ obj.transform.T
    reach = float(np.abs(box[:, :3]).max())
    if not reach <= MAX_MAGNITUDE:
        raise ValueError(f"object {name!r}: world coordinates reach {reach:.3g}; they must lie "
                         f"within ±{MAX_MAGNITUDE:g} (float32 range)")
    return box


def _check_ranges(obj: SceneObject, name: str, box, cam, lights, ambient,
                  perspective_interp) -> float:
    """Refuse, before any kernel runs, an object whose numbers would leave the float32 range the
    kernels compute in (see :data:`rasterkern.validate.MAX_MAGNITUDE`), or that crosses the near
    plane of a camera whose near distance is below NEAR_PRECISION of the object's reach.
    ``box`` is from :func:`_world_box`. Returns the largest 1/w the interpolation multiplies the
    object's attributes by (1 unless perspective-correct), for the check of a user's shader's
    Gouraud intensities once they are known (:func:`_check_vertex_shading`)."""
    q_max = 1.0  # the largest 1/w the interpolation multiplies attributes by
    if not cam.orthographic:
        view = box @ cam.view_matrix.T
        depth = -view[:, 2]
        if depth.min() < cam.near < depth.max():
            extent = float(np.abs(view[:, :3]).max())
            if cam.near < NEAR_PRECISION * extent:
                raise ValueError(
                    f"the bounding box of object {name!r} crosses the near plane and reaches "
                    f"{extent:.3g} from the eye: clipping it at near = {cam.near:g} cannot place "
                    "its vertices in float64 "
                    f"(near must be at least {NEAR_PRECISION * extent:.3g}, {NEAR_PRECISION:g} of "
                    "that reach)")
        if perspective_interp:
            q_max = 1.0 / max(cam.near, float(depth.min()))
    # (Phong steps no position/w: a perspective-correct position is found from the depth, see
    # rasterkern.raster.pack_unprojection; an affine one is stepped as it is, q = 1)
    bound = check_light_ranges(obj, name, lights, ambient)
    if bound is not None and obj.shading in ("gouraud", "auto") and bound * q_max > GOURAUD_MAX:
        raise ValueError(f"object {name!r}: Gouraud intensities up to {bound:.3g} seen "
                         f"from as near as {1.0 / q_max:.3g} leave too little of the float32 range "
                         f"for their interpolation (intensity/w at most {GOURAUD_MAX:g}); lower the "
                         "intensities or raise camera near")
    return q_max


def check_light_ranges(obj: SceneObject, name: str, lights, ambient) -> float | None:
    """Refuse an object whose material and ``lights`` (a list) and ``ambient`` (RGB) make
    numbers beyond the float32 range the kernels compute in, whatever the camera. Returns
    the largest intensity the model can reflect (None for a user's shader, whose output is
    checked once it is known)."""
    mat = obj.material
    if mat.shader is not None and not _bounded_by_the_model(mat.shader):
        return None
    c = np.asarray(mat.color)
    spec = np.asarray(mat.specular_color)
    total = np.zeros(3)
    for light in lights:
        total = total + np.asarray(light.intensity)
    ambient_term = mat.ka * np.asarray(ambient) * c
    bound = ambient_term + total * (mat.kd * c + mat.ks * spec)
    for label, value in (("ka·Ia·C", ambient_term), ("kd·C", mat.kd * c), ("ks·S", mat.ks * spec),
                         ("the summed light intensity", total), ("the reflected intensity", bound)):
        if float(value.max()) > MAX_MAGNITUDE:
            raise ValueError(f"object {name!r}: {label} can reach {float(value.max()):.3g}, beyond "
                             f"the float32 range the kernels compute in (at most {MAX_MAGNITUDE:g})")
    return float(bound.max())


# show_choice colours, by algorithm id (wireframe, flat, Gouraud, Phong)
CHOICE_COLORS = np.array([[1.0, 1.0, 1.0], [0.2, 0.45, 1.0], [0.2, 0.9, 0.3], [1.0, 0.25, 0.2]],
                         dtype=np.float32)


def _paint_choice(fb: Framebuffer, choice: np.ndarray) -> None:
    """Replace the colour of every covered pixel by its triangle's algorithm colour, modulated by
    the shaded luminance (so the shape stays readable)."""
    covered = fb.face_id >= 0
    if not covered.any():
        return
    ids = fb.face_id[covered]
    algo = choice[ids].astype(np.int64)
    lum = fb.color[covered] @ np.float32([0.2126, 0.7152, 0.0722])
    shade = np.float32(0.35) + np.float32(0.65) * np.clip(lum, 0.0, 1.0)
    fb.color[covered] = CHOICE_COLORS[np.clip(algo, 0, 3)] * shade[:, None]


class _BuiltinKernels:
    """The built-in reflection model's kernels (what a shader's generated module also offers)."""
    fill_triangles = staticmethod(raster.fill_triangles)
    shade_vertices = staticmethod(vertex.shade_vertices)


def _bounded_by_the_model(shader) -> bool:
    """Whether ``shader`` is a built-in one whose colour the reflection model's bound holds
    (phong, blinn_phong, toon: A + Σ Ii·(kd·C + ks·S) at most), so that an object it shades is
    refused before rendering where the built-in model would be (a kd of 1e25 under lights of
    1e6 drew holes and inf through shader="phong")."""
    from .shaders import BUILTIN
    return any(shader is BUILTIN[name] for name in ("phong", "blinn_phong", "toon"))


def _user_shader(obj: SceneObject, mode: int) -> bool:
    """Whether ``obj`` is shaded by a shader of the user's (not a built-in one)."""
    shader = obj.material.shader
    if shader is None or mode == ts.WIREFRAME:
        return False
    from .shaders import BUILTIN
    return not any(shader is f for f in BUILTIN.values())


def _check_shader_output(color: np.ndarray, face_id: np.ndarray, user_shaded: list) -> None:
    """Raise ShaderError if a user's shader gave a pixel a colour that is not finite (NaN or
    inf), naming the shader (a NaN would otherwise pass silently into the image: saved 8-bit,
    it comes out as some arbitrary level). ``user_shaded``: (first face id, end, shader) of each
    object so shaded. The check reads the whole colour buffer (~3.5 ms at 1920x1080; finding
    the pixels, only when some are not finite, ~40)."""
    if np.isfinite(color).all():
        return
    rows, cols = np.nonzero(~np.isfinite(color).all(axis=2))
    ids = face_id[rows, cols]
    for lo, hi, shader in user_shaded:
        hit = (ids >= lo) & (ids < hi)
        if hit.any():
            from .shader_kernels import ShaderError, shader_name
            k = int(np.argmax(hit))
            raise ShaderError(f"shader {shader_name(shader)!r} returned a colour that is not "
                              f"finite (NaN or inf) at {int(hit.sum())} pixels, e.g. row "
                              f"{int(rows[k])}, column {int(cols[k])}")


def _check_vertex_shading(intensity: np.ndarray, shader, q_max: float) -> None:
    """Raise ShaderError if a user's shader gave a vertex an intensity that is not finite, or
    one so large that intensity/w leaves the range Gouraud's interpolation keeps (the limit the
    built-in model is held to before rendering, in :func:`_check_ranges`): setup would drop
    every triangle of such a vertex, leaving a hole. ``q_max``: the object's largest 1/w."""
    from .shader_kernels import ShaderError, shader_name
    finite = np.isfinite(intensity).all(axis=1)
    if not finite.all():
        bad = np.nonzero(~finite)[0]
        raise ShaderError(f"shader {shader_name(shader)!r} returned an intensity that is not "
                          f"finite (NaN or inf) at {bad.size} vertices, e.g. vertex {int(bad[0])}")
    large = np.abs(intensity).max(axis=1) * q_max > GOURAUD_MAX
    if large.any():
        bad = np.nonzero(large)[0]
        raise ShaderError(f"shader {shader_name(shader)!r} returned intensities up to "
                          f"{float(np.abs(intensity[bad]).max()):.3g} at {bad.size} vertices "
                          f"(e.g. vertex {int(bad[0])}), too large for Gouraud's interpolation "
                          f"seen from as near as {1.0 / q_max:.3g} (intensity/w at most "
                          f"{GOURAUD_MAX:g}); use Phong, or lower them")


def _kernels_for(obj: SceneObject, mode: int):
    """The kernels that shade ``obj``: the built-in ones, or those compiled for its shader
    (checked first by :func:`rasterkern.scene.check_shader_mode`)."""
    shader = obj.material.shader
    if shader is None or mode in (ts.WIREFRAME,):
        return _BuiltinKernels
    from .shader_kernels import kernels_for
    return kernels_for(shader)


def _is_trimesh_scene(obj) -> bool:
    # an object can only be a trimesh.Scene if trimesh is imported already: don't import it
    trimesh = sys.modules.get("trimesh")
    return trimesh is not None and isinstance(obj, trimesh.Scene)


def _as_scene(scene, *, camera, lights, material, ambient, shading, shader=None,
              size=None) -> Scene:
    """Wrap whatever ``render`` was given in a Scene, applying the overrides; ``size``
    (width, height) is the image's, for the camera a trimesh.Scene holds (default its
    resolution)."""
    if shading is not None:
        check_shading(shading)
    if material is not None and not isinstance(material, Material):
        raise TypeError(f"material must be an rk.Material, got {material!r}")
    is_tscene = _is_trimesh_scene(scene)
    if shader is not None:
        from .shader_kernels import check_shader
        shader = check_shader(shader)
        base = _as_scene(scene, camera=camera, lights=lights, material=material, ambient=ambient,
                         shading=shading, size=size)
        base.objects = [SceneObject(o.mesh, o.material.with_changes(shader=shader), o.shading,
                                    o.transform, o.name) for o in base.objects]
        return base
    if isinstance(scene, Scene):
        # (every object made again, so checked again: a SceneObject's fields may have been
        # set since it was made, obj.transform = ... in an animation loop, and what reaches
        # the kernels must have been checked)
        objects = scene.objects
        if isinstance(objects, SceneObject):
            objects = [objects]
        if isinstance(objects, list):  # (anything else is refused by Scene below, by name)
            objects = [SceneObject(o.mesh, material or o.material, shading or o.shading,
                                   o.transform, o.name) if isinstance(o, SceneObject) else o
                       for o in objects]
        return Scene(objects=objects, lights=scene.lights,
                     ambient=scene.ambient if ambient is None else ambient,
                     camera=camera if camera is not None else scene.camera, background=scene.background)
    if is_tscene:
        base = Scene.from_trimesh_scene(scene, material=material, shading=shading or "phong")
        if camera is None:
            camera = camera_from_trimesh(scene, *(size or (None, None)))
        return Scene(objects=base.objects, ambient=1.0 if ambient is None else ambient, camera=camera)
    obj = SceneObject(scene, material or Material(), shading or "phong")
    return Scene(objects=[obj], ambient=1.0 if ambient is None else ambient, camera=camera)


def render(scene, camera=None, *, lights=None, material: Material | None = None, ambient=None,
           shading: str | None = None, interpolation: str = "perspective",
           cull_backfaces: bool = True, wireframe: str = "hidden",
           threads: int | None = None, shader=None, tau: float = DEFAULT_TAU,
           show_choice: bool = False) -> Frame:
    """Render one frame; see :meth:`Renderer.render` for the arguments.

    The image size comes from the camera (``camera``, the scene's, or a trimesh.Scene's at its
    resolution); without any camera a 640x480 perspective camera framing the scene is used.
    The returned frame owns its arrays.
    """
    if camera is not None:
        cam = camera
    elif _is_trimesh_scene(scene):
        cam = camera_from_trimesh(scene)
        camera = cam  # (made once: the renderer then uses it as given)
    else:
        cam = getattr(scene, "camera", None)
    if cam is None:
        width, height = 640, 480
    elif isinstance(cam, (Camera, OrthographicCamera)):
        width, height = cam.width, cam.height
    else:
        raise TypeError(f"camera must be an rk.Camera or rk.OrthographicCamera, got {cam!r}")
    renderer = Renderer(width, height)
    frame = renderer.render(scene, camera, lights=lights, material=material, ambient=ambient,
                            shading=shading, interpolation=interpolation,
                            cull_backfaces=cull_backfaces, wireframe=wireframe, threads=threads,
                            shader=shader, tau=tau, show_choice=show_choice)
    # the renderer is private to this call: the frame takes over its buffers, writable
    fb = renderer.framebuffer
    resolve_into_buffer = frame._resolve_depth

    def resolve_depth():
        resolve_into_buffer()
        return fb.depth

    return Frame(fb.color, fb.face_id, frame.info, resolve_depth=resolve_depth)
