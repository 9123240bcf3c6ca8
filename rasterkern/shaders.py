"""Shading functions: what a fragment shader computes, written in Python and compiled by Numba
into the raster loop.

A shader is a Numba function (decorate it with :func:`rasterkern.shader`, which is
``numba.njit(cache=True, error_model="numpy", inline="always")``, or with ``numba.njit``
yourself) of exactly this signature::

    @rk.shader
    def my_shader(n, p, v, lights, material, camera):
        # n: (nx, ny, nz) unit surface normal (float32 tuple)
        # p: (px, py, pz) world position (float32 tuple)
        # v: (vx, vy, vz) unit vector from the point to the eye (float32 tuple)
        # lights: (L, 7) float32 rows [kind, x, y, z, r, g, b]: kind 0 a point light at (x, y, z),
        #         kind 1 a directional light with (x, y, z) the unit vector towards the light
        # material: (22,) float32 [ka, kd, ks, n, Cr, Cg, Cb, Sr, Sg, Sb, Ar, Ag, Ab, m,
        #           p0 .. p7] — A = ka·Ia·C the ambient term, m = n when the model forms
        #           x^n by repeated squaring (a whole n up to MAX_SQUARING_EXPONENT, see
        #           reflection.py), else -1; p0..p7 the material's shader_params (zeros when
        #           not given)
        # camera: (10,) float32 [eye x, y, z, orthographic (0/1), forward x, y, z, near, far, 0]
        return r, g, b   # a tuple of three real numbers: the colour of the point

Where it runs: with ``shading="phong"`` once per covered pixel (after the depth test), with the
interpolated, renormalised normal and the interpolated position; with ``shading="gouraud"`` once
per vertex, its result interpolated across each triangle. Flat shading with a shader is an
error; wireframe ignores shaders. Back faces drawn with culling off get N flipped, as the
built-in model does.

Attach it with ``rk.Material(shader=my_shader, shader_params=(...))`` per object, or
``rk.render(..., shader=my_shader)`` for every object; a built-in shader may be named by string.
The first render with a new shader compiles kernels for it (seconds); they are cached on disk
and loaded by later processes. A shader that does not fit the interface raises
:class:`rasterkern.ShaderError` at that first render, naming it and saying why.

Inside a shader: keep to float32 (``np.float32(0.5)`` constants: a bare ``2`` or ``0.5`` makes
Numba compute in float64) and scalars — no arrays allocated per call, no Python objects.
:func:`light_direction` gives the unit L towards light i as the built-in model computes it. Indexing ``lights`` beyond its ``lights.shape[0]`` rows
or ``material``/``camera`` beyond their lengths is not checked.

The built-in shaders below use exactly this interface; :func:`phong` *is* the built-in
reflection model, and the built-in "phong" and "gouraud" modes call it through the same path.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .reflection import MIN_NL, shade, unit_vector

# Extra material slots available to shaders (Material.shader_params).
SHADER_PARAMS = 8
_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_HALF = np.float32(0.5)


def shader(fn=None, **options):
    """Decorator for shading functions: ``numba.njit(cache=True, error_model="numpy",
    inline="always")``, so the shader compiles in nopython mode, is cached on disk, divides like
    numpy (x/0 gives inf or nan instead of raising) and is inlined into the kernels' loops (no
    call per pixel). ``@rk.shader(fastmath=True)`` passes further options to njit. Options
    that change the shader's code, ``fastmath`` and ``boundscheck``, would be lost inlined (the
    code would take the kernel's options): a shader with either is not inlined but called, once
    per pixel or vertex, through a function compiled with them (~25 ns a call)."""
    opts = {"cache": True, "error_model": "numpy", "inline": "always", **options}

    def decorate(f):
        try:
            return njit(**opts)(f)
        except RuntimeError as exc:  # no file to cache beside (python -c, exec): do without
            if opts["cache"] and "cannot cache" in str(exc):
                return njit(**{**opts, "cache": False})(f)
            raise

    return decorate if fn is None else decorate(fn)


@njit(cache=True, error_model="numpy", inline="always")
def phong(n, p, v, lights, material, camera):
    """The local reflection model I = ka·Ia·C + Σ Ii·(kd·C·(N·L) + ks·S·(R·V)^n)."""
    return shade(n[0], n[1], n[2], p[0], p[1], p[2], v[0], v[1], v[2], lights, material)


@njit(cache=True, error_model="numpy", inline="always")
def light_direction(lights, i, p):
    """(lx, ly, lz, ok): the unit vector L from point p towards light i of the packed lights, as
    the reflection model defines it (point light: normalize(position - p); directional: the
    stored unit vector); ok is False when a point light sits exactly at p (no direction)."""
    if lights[i, 0] == _ZERO:
        lx, ly, lz, ok = unit_vector(lights[i, 1] - p[0], lights[i, 2] - p[1], lights[i, 3] - p[2])
        return lx, ly, lz, ok
    return lights[i, 1], lights[i, 2], lights[i, 3], True


@njit(cache=True, error_model="numpy", inline="always")
def blinn_phong(n, p, v, lights, material, camera):
    """Blinn's variant: the specular term uses the half vector H = (L + V)/|L + V|,
    ks·S·(N·H)^n, instead of (R·V)^n."""
    kd = material[1]
    ks = material[2]
    r = material[10]
    g = material[11]
    b = material[12]
    for i in range(lights.shape[0]):
        lx, ly, lz, ok = light_direction(lights, i, p)
        if not ok:
            continue
        nl = n[0] * lx + n[1] * ly + n[2] * lz
        if nl <= MIN_NL:  # unlit, as in the built-in model (rounding noise at the terminator)
            continue
        hx, hy, hz, hok = unit_vector(lx + v[0], ly + v[1], lz + v[2])
        spec = _ZERO
        if hok:
            nh = n[0] * hx + n[1] * hy + n[2] * hz
            if nh > _ZERO:
                spec = math.pow(min(nh, _ONE), material[3])
        r += lights[i, 4] * (kd * material[4] * nl + ks * material[7] * spec)
        g += lights[i, 5] * (kd * material[5] * nl + ks * material[8] * spec)
        b += lights[i, 6] * (kd * material[6] * nl + ks * material[9] * spec)
    return r, g, b


@njit(cache=True, error_model="numpy", inline="always")
def toon(n, p, v, lights, material, camera):
    """The lecture's toon shader: the diffuse term quantised into k flat bands, a hard-edged
    highlight, and a dark outline where the surface turns away from the eye.

    shader_params: p0 = k, the number of diffuse bands (a whole number; default 4); p1 = outline
    width as the N·V threshold (default 0.3; negative: no outline); p2 = highlight threshold on
    (R·V)^n (default 0.5; negative: no highlight). Band j of k (j = 0 .. k-1) has diffuse level
    j/(k-1) (1 when k = 1): colour A + Σ Ii·kd·C·level, plus ks·S·Ii in the highlight.
    """
    k = np.float32(math.floor(material[14])) if material[14] >= _ONE else np.float32(4.0)
    edge = material[15] if material[15] != _ZERO else np.float32(0.3)
    hard = material[16] if material[16] != _ZERO else _HALF
    nv = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
    if edge > _ZERO and nv < edge:
        return _ZERO, _ZERO, _ZERO
    kd = material[1]
    ks = material[2]
    r = material[10]
    g = material[11]
    b = material[12]
    for i in range(lights.shape[0]):
        lx, ly, lz, ok = light_direction(lights, i, p)
        if not ok:
            continue
        nl = n[0] * lx + n[1] * ly + n[2] * lz
        if nl <= MIN_NL:  # unlit, as in the built-in model (rounding noise at the terminator)
            nl = _ZERO
        band = np.float32(math.floor(nl * k))
        if band > k - _ONE:
            band = k - _ONE
        level = band / (k - _ONE) if k > _ONE else _ONE
        r += lights[i, 4] * kd * material[4] * level
        g += lights[i, 5] * kd * material[5] * level
        b += lights[i, 6] * kd * material[6] * level
        if nl > _ZERO:
            rv = np.float32(2.0) * nl * nv - (lx * v[0] + ly * v[1] + lz * v[2])
            if hard > _ZERO and rv > _ZERO and math.pow(min(rv, _ONE), material[3]) > hard:
                r += lights[i, 4] * ks * material[7]
                g += lights[i, 5] * ks * material[8]
                b += lights[i, 6] * ks * material[9]
    return r, g, b


@njit(cache=True, error_model="numpy", inline="always")
def normals(n, p, v, lights, material, camera):
    """The unit normal as a colour: (N + 1) / 2."""
    return _HALF * (n[0] + _ONE), _HALF * (n[1] + _ONE), _HALF * (n[2] + _ONE)


@njit(cache=True, error_model="numpy", inline="always")
def depth(n, p, v, lights, material, camera):
    """View depth as grey: 1 at the near plane, 0 at the far plane (linear in depth)."""
    d = ((p[0] - camera[0]) * camera[4] + (p[1] - camera[1]) * camera[5]
         + (p[2] - camera[2]) * camera[6])
    g = (camera[8] - d) / (camera[8] - camera[7])
    return g, g, g


BUILTIN = {"phong": phong, "blinn_phong": blinn_phong, "toon": toon, "normals": normals,
           "depth": depth}


def pack_camera(camera) -> np.ndarray:
    """(10,) float32 camera block passed to shaders (see the module docstring)."""
    out = np.zeros(10, dtype=np.float32)
    out[0:3] = camera.eye
    out[3] = 1.0 if camera.orthographic else 0.0
    out[4:7] = camera.forward
    out[7] = camera.near
    out[8] = camera.far
    return out
