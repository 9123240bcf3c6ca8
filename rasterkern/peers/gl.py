"""OpenGL peer renderer: Mesa llvmpipe (software OpenGL) through moderngl, headless EGL.

Renders the same scene as the rasterkern reference with GLSL shaders implementing the same
local reflection model and shading algorithms (see the project conventions):

    I = ka*Ia*C + sum_i Ii * (kd*C*max(N.L, 0) + ks*S*max(R.V, 0)^n),   R = 2(N.L)N - L,

specular 0 where N.L <= 0, R.V clamped to [0, 1], 0^0 = 1.  All lighting is evaluated in world
space.  Used by the tests to compare images and by the benchmark to time llvmpipe.

Set-up (Debian/Ubuntu): ``apt-get install libegl1 libgl1-mesa-dri libegl-mesa0`` and
``pip install moderngl``.  The module forces Mesa's llvmpipe by setting
``LIBGL_ALWAYS_SOFTWARE=1`` and ``GALLIUM_DRIVER=llvmpipe`` (and ``EGL_PLATFORM=surfaceless``
unless already set) before the first context is created; ``threads`` sets ``LP_NUM_THREADS``
for the context being created.  llvmpipe reads it once per EGL display, so every live
GLRenderer in a process shares one thread count: a different count is honoured (by
re-initializing the display) only once all earlier renderers are released, else RuntimeError.

Render targets: colour RGBA32F (linear, unclamped; alpha = coverage), view depth R32F
(second colour attachment, written from an interpolated varying, exact up to float32), and a
32-bit float depth attachment (GL_DEPTH_COMPONENT32F) with GL_LESS, so ties keep the earlier
triangle.  Near/far clipping is GL's own.  Images are returned with row 0 at the TOP.
"""

from __future__ import annotations

import ctypes
import os
import time
from contextlib import contextmanager

import numpy as np

__all__ = ["available", "GLRenderer", "MAX_LIGHTS"]

MAX_LIGHTS = 8

_FORCED_ENV = {"LIBGL_ALWAYS_SOFTWARE": "1", "GALLIUM_DRIVER": "llvmpipe"}
_DEFAULT_ENV = {"EGL_PLATFORM": "surfaceless"}

# GL enums used through ctypes (moderngl's depth renderbuffer is 24-bit fixed point).
_GL_RENDERBUFFER = 0x8D41
_GL_DEPTH_COMPONENT32F = 0x8CAC
_GL_FRAMEBUFFER = 0x8D40
_GL_DEPTH_ATTACHMENT = 0x8D00
_GL_FRAMEBUFFER_ATTACHMENT_COMPONENT_TYPE = 0x8211
_GL_FRAMEBUFFER_ATTACHMENT_DEPTH_SIZE = 0x8216
_GL_FLOAT = 0x1406

_available_cache: tuple[bool, str] | None = None


@contextmanager
def _gl_env(threads: int | None):
    """Set the Mesa environment (llvmpipe forced; LP_NUM_THREADS only while inside)."""
    for k, v in _FORCED_ENV.items():
        os.environ[k] = v
    for k, v in _DEFAULT_ENV.items():
        os.environ.setdefault(k, v)
    saved = os.environ.get("LP_NUM_THREADS")
    if threads is not None:
        os.environ["LP_NUM_THREADS"] = str(int(threads))
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("LP_NUM_THREADS", None)
        else:
            os.environ["LP_NUM_THREADS"] = saved


class _EGL:
    """The few libEGL entry points needed to manage the display llvmpipe's screen lives on."""

    _lib = None

    @classmethod
    def lib(cls):
        if cls._lib is None:
            egl = ctypes.CDLL("libEGL.so.1")
            vp = ctypes.c_void_p
            egl.eglGetCurrentDisplay.restype = vp
            egl.eglGetCurrentDisplay.argtypes = []
            egl.eglMakeCurrent.restype = ctypes.c_uint
            egl.eglMakeCurrent.argtypes = [vp, vp, vp, vp]
            egl.eglTerminate.restype = ctypes.c_uint
            egl.eglTerminate.argtypes = [vp]
            egl.eglGetProcAddress.restype = vp
            egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
            cls._lib = egl
        return cls._lib


# llvmpipe reads LP_NUM_THREADS once, when its screen is created at eglInitialize; the screen
# is shared by every context on the EGL display and survives until eglTerminate.  To honour a
# different thread count the display is terminated (only possible when no renderer of this
# module is alive) so that the next context re-initializes it.
_display = {"handle": None, "threads": None, "live": 0}


def _threads_key(threads: int | None) -> str | None:
    return str(int(threads)) if threads is not None else os.environ.get("LP_NUM_THREADS")


def _terminate_display():
    egl = _EGL.lib()
    handle = _display["handle"]
    if handle:
        egl.eglMakeCurrent(handle, None, None, None)
        egl.eglTerminate(handle)
    _display["handle"] = None
    _display["threads"] = None


def _create_context(threads: int | None = None):
    """A new standalone llvmpipe context (made current) with the requested thread count."""
    import moderngl

    key = _threads_key(threads)
    if _display["handle"] is not None and key != _display["threads"]:
        if _display["live"] > 0:
            raise RuntimeError(
                f"llvmpipe thread count is per process display: it is {_display['threads']!r} "
                f"for the live GLRenderer(s); release them before asking for threads={threads!r}")
        _terminate_display()
    with _gl_env(threads):
        ctx = moderngl.create_standalone_context(backend="egl", require=330)
    if _display["handle"] is None:
        _display["handle"] = _EGL.lib().eglGetCurrentDisplay()
        _display["threads"] = key
    _display["live"] += 1
    return ctx


def _release_context(ctx):
    """Destroy a context from :func:`_create_context` and unbind it from this thread."""
    ctx.release()
    _display["live"] = max(0, _display["live"] - 1)
    if _display["handle"]:
        _EGL.lib().eglMakeCurrent(_display["handle"], None, None, None)


def available() -> tuple[bool, str]:
    """Whether the llvmpipe peer can run here.

    Returns (True, GL_RENDERER string) when moderngl imports, a headless EGL context can be
    created and its renderer is Mesa llvmpipe; otherwise (False, reason).  Never raises; the
    result is cached for the process.
    """
    global _available_cache
    if _available_cache is not None:
        return _available_cache
    try:
        try:
            import moderngl  # noqa: F401
        except Exception as exc:  # pragma: no cover - depends on the environment
            _available_cache = (False, f"moderngl not importable: {exc!r}")
            return _available_cache
        try:
            ctx = _create_context()
        except Exception as exc:
            _available_cache = (False, f"cannot create a headless EGL OpenGL 3.3 context "
                                       f"(need libegl1, libgl1-mesa-dri, libegl-mesa0): {exc!r}")
            return _available_cache
        try:
            renderer = str(ctx.info.get("GL_RENDERER", ""))
        finally:
            _release_context(ctx)
        if "llvmpipe" not in renderer.lower():
            _available_cache = (False, f"GL renderer is {renderer!r}, not Mesa llvmpipe")
        else:
            _available_cache = (True, renderer)
    except Exception as exc:  # pragma: no cover - defensive
        _available_cache = (False, f"OpenGL peer unavailable: {exc!r}")
    return _available_cache


# --------------------------------------------------------------------------- GLSL

_COMMON = """
#version 330
#define MODE_FLAT {flat}
#define MODE_GOURAUD {gouraud}
#define MODE_PHONG {phong}
#define TWO_SIDED {two_sided}
#define INTERP {interp}
#define MAX_LIGHTS {max_lights}
"""

_SHADE = """
uniform vec3 u_eye;          // camera position (world)
uniform vec3 u_to_camera;    // orthographic: constant unit direction towards the camera
uniform bool u_ortho;
uniform vec3 u_ambient;      // ka * Ia * C
uniform vec3 u_kdc;          // kd * C
uniform vec3 u_kss;          // ks * S
uniform float u_shininess;
uniform int u_nlights;
uniform vec4 u_light_vec[MAX_LIGHTS];  // xyz: position (w = 1) or unit L = -normalize(d) (w = 0)
uniform vec3 u_light_col[MAX_LIGHTS];

vec3 shade(vec3 P, vec3 N) {
    vec3 V = u_ortho ? u_to_camera : normalize(u_eye - P);
    vec3 I = u_ambient;
    for (int i = 0; i < u_nlights; ++i) {
        vec4 lv = u_light_vec[i];
        vec3 L = lv.w > 0.5 ? normalize(lv.xyz - P) : lv.xyz;
        float nl = dot(N, L);
        vec3 term = u_kdc * max(nl, 0.0);
        if (nl > 0.0) {
            vec3 R = 2.0 * nl * N - L;
            float rv = clamp(dot(R, V), 0.0, 1.0);
            float s = (u_shininess == 0.0) ? 1.0 : (rv > 0.0 ? pow(rv, u_shininess) : 0.0);
            term += u_kss * s;
        }
        I += u_light_col[i] * term;
    }
    return I;
}
"""

_VERT = """
uniform mat4 u_mvp;        // proj @ view
uniform vec4 u_view_z;     // row 2 of the view matrix: z_view = dot(u_view_z, (p, 1))
in vec3 in_pos;
smooth out float v_depth;
#if MODE_FLAT
in vec3 in_fnormal;
in vec3 in_centroid;
flat out vec3 v_front;
#if TWO_SIDED
flat out vec3 v_back;
#endif
#elif MODE_GOURAUD
in vec3 in_normal;
INTERP out vec3 v_front;
#if TWO_SIDED
INTERP out vec3 v_back;
#endif
#else
in vec3 in_normal;
INTERP out vec3 v_normal;
INTERP out vec3 v_world;
#endif

void main() {
    vec4 p = vec4(in_pos, 1.0);
    gl_Position = u_mvp * p;
    v_depth = -dot(u_view_z, p);
#if MODE_FLAT
    v_front = shade(in_centroid, in_fnormal);
#if TWO_SIDED
    v_back = shade(in_centroid, -in_fnormal);
#endif
#elif MODE_GOURAUD
    v_front = shade(in_pos, in_normal);
#if TWO_SIDED
    v_back = shade(in_pos, -in_normal);
#endif
#else
    v_normal = in_normal;
    v_world = in_pos;
#endif
}
"""

_FRAG = """
smooth in float v_depth;
#if MODE_FLAT
flat in vec3 v_front;
#if TWO_SIDED
flat in vec3 v_back;
#endif
#elif MODE_GOURAUD
INTERP in vec3 v_front;
#if TWO_SIDED
INTERP in vec3 v_back;
#endif
#else
INTERP in vec3 v_normal;
INTERP in vec3 v_world;
#endif
layout(location = 0) out vec4 f_color;
layout(location = 1) out float f_depth;

void main() {
#if MODE_PHONG
    vec3 N = v_normal;
    float len = length(N);
    if (len > 0.0) N /= len;
#if TWO_SIDED
    if (!gl_FrontFacing) N = -N;
#endif
    vec3 c = shade(v_world, N);
#else
#if TWO_SIDED
    vec3 c = gl_FrontFacing ? v_front : v_back;
#else
    vec3 c = v_front;
#endif
#endif
    f_color = vec4(c, 1.0);
    f_depth = v_depth;
}
"""


# Hidden-line wireframe: the faces fill depth only (pushed back by a polygon offset), then their
# edges are drawn as lines in one colour, depth-tested but not writing depth.
_WIRE_VERT = """
#version 330
uniform mat4 u_mvp;
uniform vec4 u_view_z;
in vec3 in_pos;
smooth out float v_depth;
void main() {
    vec4 p = vec4(in_pos, 1.0);
    gl_Position = u_mvp * p;
    v_depth = -dot(u_view_z, p);
}
"""

_WIRE_FRAG = """
#version 330
uniform vec4 u_line_color;   // rgb and coverage: (0, 0, 0, 0) for the depth-only fill
smooth in float v_depth;
layout(location = 0) out vec4 f_color;
layout(location = 1) out float f_depth;
void main() {
    f_color = u_line_color;
    f_depth = v_depth;
}
"""


def _sources(mode: str, affine: bool, two_sided: bool) -> tuple[str, str]:
    if mode == "wireframe":
        return _WIRE_VERT, _WIRE_FRAG
    head = _COMMON.format(
        flat=int(mode == "flat"), gouraud=int(mode == "gouraud"), phong=int(mode == "phong"),
        two_sided=int(two_sided), interp="noperspective" if affine else "smooth",
        max_lights=MAX_LIGHTS,
    )
    vs = head + (_SHADE if mode != "phong" else "") + _VERT
    fs = head + (_SHADE if mode == "phong" else "") + _FRAG
    return vs, fs


# --------------------------------------------------------------------------- helpers

def _rgb(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3:
        raise ValueError(f"{name} must be a scalar or an RGB triple, got shape {np.shape(x)}")
    return a


def _mat_get(material, key: str):
    if isinstance(material, dict):
        if key not in material:
            raise KeyError(f"material is missing {key!r}")
        return material[key]
    return getattr(material, key)


def _unit_rows(a: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return np.divide(a, n, out=np.zeros_like(a), where=n > 0)


def _f4(x) -> bytes:
    return np.ascontiguousarray(x, dtype=np.float32).tobytes()


class _GLFuncs:
    """The few raw GL entry points moderngl does not expose (via eglGetProcAddress)."""

    def __init__(self):
        egl = _EGL.lib()

        def fn(name, *args):
            p = egl.eglGetProcAddress(name.encode())
            if not p:
                raise RuntimeError(f"eglGetProcAddress({name}) failed")
            return ctypes.CFUNCTYPE(None, *args)(p)

        u, i = ctypes.c_uint, ctypes.c_int
        self.bind_renderbuffer = fn("glBindRenderbuffer", u, u)
        self.renderbuffer_storage = fn("glRenderbufferStorage", u, u, i, i)
        self.get_fb_attachment_iv = fn("glGetFramebufferAttachmentParameteriv",
                                       u, u, u, ctypes.POINTER(i))


class GLRenderer:
    """llvmpipe renderer of a triangle mesh with the rasterkern reflection model.

    Parameters
    ----------
    width, height : image size in pixels.
    threads : llvmpipe rasterizer threads (``LP_NUM_THREADS``, set while this renderer's
        context is created); None keeps the environment's / Mesa's default (one per CPU);
        0 rasterizes on the calling thread.  Shared by all live renderers of the process.

    Raises RuntimeError if :func:`available` is False, or if ``threads`` differs from the
    thread count of renderers that are still alive.  Each renderer owns its own context and
    makes it current around every call, so several renderers can be used interleaved.
    Use as a context manager or call :meth:`release`.
    """

    def __init__(self, width: int, height: int, threads: int | None = None):
        ok, why = available()
        if not ok:
            raise RuntimeError(f"OpenGL peer unavailable: {why}")
        self.width, self.height = int(width), int(height)
        if self.width <= 0 or self.height <= 0:
            raise ValueError("width and height must be positive")
        if threads is not None and int(threads) < 0:
            raise ValueError("threads must be >= 0 or None")
        self.threads = threads
        self.ctx = None
        self.ctx = _create_context(threads)
        try:
            self._setup()
        except Exception:
            _release_context(self.ctx)
            self.ctx = None
            raise

    def _setup(self):
        self.renderer = str(self.ctx.info.get("GL_RENDERER", ""))
        largest = int(self.ctx.info.get("GL_MAX_RENDERBUFFER_SIZE", 0) or 0)
        if largest and max(self.width, self.height) > largest:
            raise ValueError(f"{self.width}x{self.height} is beyond this OpenGL's largest "
                             f"framebuffer side, {largest} pixels ({self.renderer})")
        self._gl = _GLFuncs()
        size = (self.width, self.height)
        self._color = self.ctx.renderbuffer(size, components=4, dtype="f4")
        self._vdepth = self.ctx.renderbuffer(size, components=1, dtype="f4")
        self._depth = self.ctx.depth_renderbuffer(size)
        # Re-specify the depth renderbuffer's storage as 32-bit float.
        self._gl.bind_renderbuffer(_GL_RENDERBUFFER, self._depth.glo)
        self._gl.renderbuffer_storage(_GL_RENDERBUFFER, _GL_DEPTH_COMPONENT32F,
                                      self.width, self.height)
        self._gl.bind_renderbuffer(_GL_RENDERBUFFER, 0)
        self.fbo = self.ctx.framebuffer(color_attachments=[self._color, self._vdepth],
                                        depth_attachment=self._depth)
        self.fbo.use()
        self.depth_format = self._query_depth_format()
        self._programs: dict = {}
        self.ctx.finish()

    # ----------------------------------------------------------------- internals
    def _query_depth_format(self) -> str:
        v = ctypes.c_int()
        self._gl.get_fb_attachment_iv(_GL_FRAMEBUFFER, _GL_DEPTH_ATTACHMENT,
                                      _GL_FRAMEBUFFER_ATTACHMENT_COMPONENT_TYPE, ctypes.byref(v))
        kind = "float" if v.value == _GL_FLOAT else "unorm"
        self._gl.get_fb_attachment_iv(_GL_FRAMEBUFFER, _GL_DEPTH_ATTACHMENT,
                                      _GL_FRAMEBUFFER_ATTACHMENT_DEPTH_SIZE, ctypes.byref(v))
        return f"{kind}{v.value}"

    def _program(self, mode: str, affine: bool, two_sided: bool):
        key = (mode, affine, two_sided)
        prog = self._programs.get(key)
        if prog is None:
            vs, fs = _sources(mode, affine, two_sided)
            prog = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            self._programs[key] = prog
        return prog

    def _prepare(self, vertices, faces, normals, view, proj, lights, ambient, material, mode,
                 interpolation, cull_backfaces, ortho):
        """Validate inputs, upload geometry, set uniforms; returns (vao, buffers, wire) or None
        (no faces), ``wire`` being (program, line colour) for the wireframe's two passes, else
        None."""
        if mode not in ("wireframe", "flat", "gouraud", "phong"):
            raise ValueError(f"mode must be 'wireframe', 'flat', 'gouraud' or 'phong', got {mode!r}")
        if interpolation not in ("perspective", "affine"):
            raise ValueError(f"interpolation must be 'perspective' or 'affine', got {interpolation!r}")
        V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        view = np.asarray(view, dtype=np.float64).reshape(4, 4)
        proj = np.asarray(proj, dtype=np.float64).reshape(4, 4)
        if len(F) and (F.min() < 0 or F.max() >= len(V)):
            raise ValueError("face index out of range")
        if lights is None:
            lights = []
        if len(lights) > MAX_LIGHTS:
            raise ValueError(f"at most {MAX_LIGHTS} lights are supported, got {len(lights)}")

        prog = self._program(mode, interpolation == "affine", not cull_backfaces)

        # Uniforms.  numpy matrices are row-major math; GLSL wants column-major -> transpose.
        mvp = proj @ view
        inv_view = np.linalg.inv(view)
        eye = inv_view[:3, 3] / inv_view[3, 3]
        to_cam = inv_view[:3, 2]
        to_cam = to_cam / np.linalg.norm(to_cam)
        C = _rgb(_mat_get(material, "color"), "color")
        S = _rgb(_mat_get(material, "specular_color"), "specular_color")
        ka = _rgb(_mat_get(material, "ka"), "ka")
        kd = _rgb(_mat_get(material, "kd"), "kd")
        ks = _rgb(_mat_get(material, "ks"), "ks")
        shin = float(_mat_get(material, "shininess"))
        light_vec = np.zeros((MAX_LIGHTS, 4))
        light_col = np.zeros((MAX_LIGHTS, 3))
        for i, light in enumerate(lights):
            kind, vec, rgb = light
            vec = np.asarray(vec, dtype=np.float64).reshape(3)
            if kind == "point":
                light_vec[i] = (*vec, 1.0)
            elif kind == "directional":
                n = np.linalg.norm(vec)
                if n == 0:
                    raise ValueError("directional light with zero direction")
                light_vec[i] = (*(-vec / n), 0.0)
            else:
                raise ValueError(f"light kind must be 'point' or 'directional', got {kind!r}")
            light_col[i] = _rgb(rgb, "light intensity")
        values = {
            "u_mvp": _f4(mvp.T), "u_view_z": _f4(view[2]),
            "u_eye": _f4(eye), "u_to_camera": _f4(to_cam),
            "u_ambient": _f4(ka * _rgb(ambient, "ambient") * C),
            "u_kdc": _f4(kd * C), "u_kss": _f4(ks * S),
            "u_shininess": _f4([shin]),
            "u_light_vec": _f4(light_vec), "u_light_col": _f4(light_col),
        }
        for name, data in values.items():
            if name in prog:
                prog[name].write(data)
        if "u_ortho" in prog:
            prog["u_ortho"].value = bool(ortho)
        if "u_nlights" in prog:
            prog["u_nlights"].value = len(lights)

        if len(F) == 0:
            return None
        if mode == "wireframe":
            vbo = self.ctx.buffer(V.astype(np.float32).tobytes())
            ibo = self.ctx.buffer(F.astype(np.uint32).tobytes())
            vao = self.ctx.vertex_array(prog, [(vbo, "3f", "in_pos")], index_buffer=ibo,
                                        index_element_size=4)
            return vao, [vbo, ibo], (prog, C)
        if mode == "flat":
            tri = V[F]                                            # (F, 3, 3)
            fn = _unit_rows(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
            cen = tri.mean(axis=1)
            data = np.empty((len(F), 3, 9), dtype=np.float32)
            data[:, :, 0:3] = tri
            data[:, :, 3:6] = fn[:, None, :]
            data[:, :, 6:9] = cen[:, None, :]
            vbo = self.ctx.buffer(data.tobytes())
            vao = self.ctx.vertex_array(prog, [(vbo, "3f 3f 3f", "in_pos", "in_fnormal",
                                                "in_centroid")])
            return vao, [vbo], None
        N = _unit_rows(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
        if len(N) != len(V):
            raise ValueError("normals must have the same shape as vertices")
        data = np.hstack([V, N]).astype(np.float32)
        vbo = self.ctx.buffer(data.tobytes())
        ibo = self.ctx.buffer(F.astype(np.uint32).tobytes())
        vao = self.ctx.vertex_array(prog, [(vbo, "3f 3f", "in_pos", "in_normal")],
                                    index_buffer=ibo, index_element_size=4)
        return vao, [vbo, ibo], None

    def _set_state(self, cull_backfaces: bool):
        import moderngl

        ctx = self.ctx
        self.fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        if cull_backfaces:
            ctx.enable(moderngl.CULL_FACE)
            ctx.cull_face = "back"
        else:
            ctx.disable(moderngl.CULL_FACE)

    def _draw(self, prepared):
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        if prepared is None:
            return
        vao, _, wire = prepared
        if wire is None:
            vao.render()
            return
        prog, color = wire
        ctx = self.ctx
        # the faces, depth only, pushed back so their own edges pass the depth test
        prog["u_line_color"].value = (0.0, 0.0, 0.0, 0.0)
        ctx.polygon_offset = (1.0, 1.0)
        vao.render()
        # their edges (GL_LINE polygon mode: the culled faces' edges are culled with them)
        prog["u_line_color"].value = (float(color[0]), float(color[1]), float(color[2]), 1.0)
        ctx.polygon_offset = (0.0, 0.0)
        ctx.wireframe = True
        ctx.depth_func = "<="
        self.fbo.depth_mask = False
        try:
            vao.render()
        finally:
            ctx.wireframe = False
            ctx.depth_func = "<"
            self.fbo.depth_mask = True

    @staticmethod
    def _release(prepared):
        if prepared is not None:
            vao, bufs, _ = prepared
            vao.release()
            for b in bufs:
                b.release()

    # ----------------------------------------------------------------- public API
    def render(self, vertices, faces, normals, view, proj, *, lights, ambient, material, mode,
               interpolation="perspective", cull_backfaces=True, ortho=False) -> dict:
        """Render one frame.

        Parameters
        ----------
        vertices : (V, 3) float world-space positions.
        faces : (F, 3) int vertex indices, counter-clockwise = front.
        normals : (V, 3) float world-space vertex normals (normalized here; unused for flat).
        view, proj : (4, 4) float view and projection matrices (row-major math convention,
            clip = proj @ view @ [x, y, z, 1]).
        lights : list of up to 8 ``(kind, vec3, rgb3)``; kind "point" (vec3 = position) or
            "directional" (vec3 = travel direction, L = -normalize(d)).
        ambient : rgb3 ambient intensity Ia.
        material : dict with ka, kd, ks (scalar or rgb3), shininess n, color C (rgb3),
            specular_color S (rgb3).
        mode : "wireframe" | "flat" | "gouraud" | "phong". Wireframe is hidden-line: the faces
            fill depth only (with a polygon offset), their edges are drawn as lines of the
            material colour C, unlit, depth-tested, not writing depth.
        interpolation : "perspective" (GLSL smooth) | "affine" (GLSL noperspective); flat
            mode is constant per triangle either way.  Depth is always the true view depth.
        cull_backfaces : cull clockwise faces; when False back faces are lit with flipped normals.
        ortho : True for an orthographic camera (V = constant direction towards the camera).

        Returns
        -------
        dict with ``color`` (H, W, 3) float32 linear unclamped (0 where empty), ``depth``
        (H, W) float32 view depth (-z_view, world units; inf where empty), ``mask`` (H, W) bool
        coverage.  Row 0 is the top of the image.
        """
        self._check_open()
        h, w = self.height, self.width
        with self.ctx:
            prepared = self._prepare(vertices, faces, normals, view, proj, lights, ambient,
                                     material, mode, interpolation, cull_backfaces, ortho)
            try:
                self._set_state(cull_backfaces)
                self._draw(prepared)
                rgba = np.frombuffer(self.fbo.read(components=4, attachment=0, dtype="f4"),
                                     dtype=np.float32).reshape(h, w, 4)[::-1]
                vd = np.frombuffer(self.fbo.read(components=1, attachment=1, dtype="f4"),
                                   dtype=np.float32).reshape(h, w)[::-1]
            finally:
                self._release(prepared)
        mask = rgba[..., 3] > 0.5
        color = np.where(mask[..., None], rgba[..., :3], np.float32(0)).astype(np.float32)
        depth = np.where(mask, vd, np.float32(np.inf)).astype(np.float32)
        return {"color": np.ascontiguousarray(color), "depth": np.ascontiguousarray(depth),
                "mask": np.ascontiguousarray(mask)}

    def time_render(self, vertices, faces, normals, view, proj, *, lights, ambient, material,
                    mode, interpolation="perspective", cull_backfaces=True, ortho=False,
                    repeats=10, warmup=2) -> list[float]:
        """Time rendering only: seconds per frame for ``repeats`` frames.

        Geometry and uniforms are uploaded once; then ``warmup`` untimed frames (shader JIT)
        and ``repeats`` timed frames of clear + draw + ``ctx.finish()``.  Readback excluded.
        Arguments as for :meth:`render`.
        """
        self._check_open()
        times = []
        with self.ctx:
            prepared = self._prepare(vertices, faces, normals, view, proj, lights, ambient,
                                     material, mode, interpolation, cull_backfaces, ortho)
            try:
                self._set_state(cull_backfaces)
                for _ in range(int(warmup)):
                    self._draw(prepared)
                    self.ctx.finish()
                for _ in range(int(repeats)):
                    t0 = time.perf_counter()
                    self._draw(prepared)
                    self.ctx.finish()
                    times.append(time.perf_counter() - t0)
            finally:
                self._release(prepared)
        return times

    def release(self):
        """Free all GL objects and the context (idempotent)."""
        ctx = getattr(self, "ctx", None)
        if ctx is None:
            return
        self.ctx = None
        with ctx:
            for prog in self._programs.values():
                prog.release()
            self._programs.clear()
            for obj in (self.fbo, self._color, self._vdepth, self._depth):
                obj.release()
        _release_context(ctx)

    def _check_open(self):
        if self.ctx is None:
            raise RuntimeError("GLRenderer has been released")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()

    def __del__(self):
        try:
            self.release()
        except Exception:
            pass
