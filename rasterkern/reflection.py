"""The local reflection model — how much light leaves a surface point — shared by every kernel.

    I = ka·Ia·C + Σ_lights Ii·( kd·C·max(N·L, 0) + ks·S·max(R·V, 0)^n ),   R = 2(N·L)N − L

N is the unit surface normal, L the unit vector from the point to the light, V the unit vector
from the point to the eye, C the material colour and S the specular colour. The specular term is
zero where N·L <= 0 (the light is behind the surface), R·V is clamped to [0, 1] (rounding can put
it slightly above 1), and n = 0 gives max(R·V, 0)^0 = 1 wherever the point is lit.

N·L within float32 rounding of 0 (below MIN_NL = 1e-5) counts as unlit: at the terminator the
model jumps from no specular to (R·V)^n, and a light lying in a surface's plane (N·L = 0 exactly)
would otherwise light it in random speckles wherever rounding makes N·L a little positive.

This module only *evaluates* the model; where it is evaluated (per triangle, per vertex, per
pixel) is the business of the shading algorithms in :mod:`rasterkern.raster`.

Packed inputs, built once per frame by :func:`pack_lights` and :func:`pack_material`:

* ``lights``: (L, 7) float32 rows ``[kind, x, y, z, r, g, b]``; kind 0 is a point light with
  (x, y, z) its position, kind 1 a directional light with (x, y, z) the unit vector *towards*
  the light (L = −direction of travel); r, g, b its intensity Ii.
* ``material``: (22,) float32 ``[ka, kd, ks, n, Cr, Cg, Cb, Sr, Sg, Sb, Ar, Ag, Ab, m, p0..p7]`` where
  A = ka·Ia·C is the ambient term, folded in once, and m = n when n is a whole number up to
  16 (then x^n is computed by repeated squaring, a handful of multiplies instead of a pow
  call; its float32 rounding is of the same order as pow's, see :func:`specular_power`) and
  −1 otherwise; p0..p7 are the material's ``shader_params`` for user shading functions.
* ``view``: (4,) float32 ``[x, y, z, kind]``: kind 0 is a perspective eye at (x, y, z), kind 1
  an orthographic camera whose unit view vector V is (x, y, z) everywhere.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .scene import DirectionalLight, Material, PointLight

POINT = 0
DIRECTIONAL = 1
# Whole shininess values up to this use repeated squaring (see specular_power). Measured in a
# float32 loop: squaring is faster than pow for n = 8 (6 vs 9 ns), even at n = 32 and slower
# beyond (n = 128: 40 vs 31 ns; n = 1024: 55 vs 14 ns), so larger exponents use pow.
MAX_SQUARING_EXPONENT = 16

_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_TWO = np.float32(2.0)
# A squared length in [_SAFE_MIN2, _SAFE_MAX2] normalises accurately in float32 as it is.
# Outside it (vectors near the float32 limits: squares that overflow or become subnormal) the
# vector is first divided by its largest component, so directions stay exact at any scale.
_SAFE_MIN2 = np.float32(1e-30)
_SAFE_MAX2 = np.float32(1e38)
# N·L at or below this is the unlit side (see the module docstring): float32 rounding of the
# interpolated N, P and of L reaches a few 1e-6 near the terminator.
MIN_NL = np.float32(1e-5)


@njit(cache=True, error_model="numpy", inline="always")
def unit_vector(x, y, z):
    """(x, y, z) normalised, and True; or zeros and False when the vector is exactly zero (it
    has no direction: a light at the very point, or a point at the eye). Float32, any scale."""
    d2 = x * x + y * y + z * z
    if d2 >= _SAFE_MIN2 and d2 <= _SAFE_MAX2:
        inv = _ONE / math.sqrt(d2)
        return x * inv, y * inv, z * inv, True
    m = max(abs(x), max(abs(y), abs(z)))
    if not m > _ZERO:
        return _ZERO, _ZERO, _ZERO, False
    x = x / m
    y = y / m
    z = z / m
    inv = _ONE / math.sqrt(x * x + y * y + z * z)
    return x * inv, y * inv, z * inv, True


@njit(cache=True, error_model="numpy")
def view_vector(px, py, pz, view):
    """Unit vector V from the point (px, py, pz) to the eye (float32 scalars); zero at the eye."""
    if view[3] != _ZERO:
        return view[0], view[1], view[2]
    vx, vy, vz, _ = unit_vector(view[0] - px, view[1] - py, view[2] - pz)
    return vx, vy, vz


@njit(cache=True, error_model="numpy", inline="always")
def specular_power(x, n, m):
    """x^n for 0 <= x <= 1 (float32). ``m`` >= 0 is n as a whole number: then x^n is formed by
    repeated squaring (at most 2·log2(n) multiplies, relative rounding error below 2·n·eps, the
    same order as the n·eps that pow inherits from the rounding of x itself); otherwise pow."""
    if m < _ZERO:
        return math.pow(x, n)
    k = np.int64(m)
    result = _ONE
    base = x
    while k > 0:
        if k & 1:
            result *= base
        base *= base
        k >>= 1
    return result


@njit(cache=True, error_model="numpy")
def shade(nx, ny, nz, px, py, pz, vx, vy, vz, lights, material):
    """Evaluate the reflection model at one point; all inputs and outputs float32.

    Args:
        nx, ny, nz: unit surface normal N.
        px, py, pz: world position P (used for point lights).
        vx, vy, vz: unit view vector V (see :func:`view_vector`).
        lights: (L, 7) packed lights.  material: (13,) packed material.
    Returns:
        (r, g, b) the reflected intensity, linear and unclamped.
    """
    kd = material[1]
    ks = material[2]
    n = material[3]
    r = material[10]
    g = material[11]
    b = material[12]
    dr = _ZERO
    dg = _ZERO
    db = _ZERO
    sr = _ZERO
    sg = _ZERO
    sb = _ZERO
    nv = nx * vx + ny * vy + nz * vz
    for i in range(lights.shape[0]):
        lx = lights[i, 1]
        ly = lights[i, 2]
        lz = lights[i, 3]
        if lights[i, 0] == _ZERO:
            lx, ly, lz, has_direction = unit_vector(lx - px, ly - py, lz - pz)
            if not has_direction:
                continue  # the light is at the point itself
        nl = nx * lx + ny * ly + nz * lz
        if nl <= MIN_NL:
            continue
        dr += lights[i, 4] * nl
        dg += lights[i, 5] * nl
        db += lights[i, 6] * nl
        # R·V with R = 2(N·L)N − L, without forming R
        rv = _TWO * nl * nv - (lx * vx + ly * vy + lz * vz)
        if rv > _ZERO:
            if rv > _ONE:
                rv = _ONE
            spec = specular_power(rv, n, material[13])
            sr += lights[i, 4] * spec
            sg += lights[i, 5] * spec
            sb += lights[i, 6] * spec
        elif n == _ZERO:
            sr += lights[i, 4]
            sg += lights[i, 5]
            sb += lights[i, 6]
    r += kd * material[4] * dr + ks * material[7] * sr
    g += kd * material[5] * dg + ks * material[8] * sg
    b += kd * material[6] * db + ks * material[9] * sb
    return r, g, b


def pack_lights(lights) -> np.ndarray:
    """(L, 7) float32 packed lights (see the module docstring)."""
    out = np.zeros((len(lights), 7), dtype=np.float32)
    for i, light in enumerate(lights):
        if isinstance(light, PointLight):
            out[i, 0] = POINT
            out[i, 1:4] = light.position
        elif isinstance(light, DirectionalLight):
            out[i, 0] = DIRECTIONAL
            out[i, 1:4] = -np.asarray(light.direction)
        else:
            raise TypeError(f"light {i} must be a PointLight or DirectionalLight, got {light!r}")
        out[i, 4:7] = light.intensity
    return out


def pack_material(material: Material, ambient) -> np.ndarray:
    """(22,) float32 packed material, with the ambient term ka·Ia·C folded in."""
    ia = np.asarray(ambient, dtype=np.float64)
    c = np.asarray(material.color, dtype=np.float64)
    out = np.zeros(22, dtype=np.float32)
    out[0:4] = (material.ka, material.kd, material.ks, material.shininess)
    if material.shininess > 0.0 and out[3] == 0.0:
        out[3] = np.nextafter(np.float32(0.0), np.float32(1.0))  # not 0, which means 0^0 = 1
    out[4:7] = c
    out[7:10] = material.specular_color
    out[10:13] = material.ka * ia * c
    n = material.shininess
    out[13] = n if (n == int(n) and n <= MAX_SQUARING_EXPONENT) else -1.0
    params = getattr(material, "shader_params", ())
    out[14:14 + len(params)] = params
    return out


def pack_view(camera) -> np.ndarray:
    """(4,) float32 packed view: the eye (perspective) or the constant V (orthographic)."""
    if camera.orthographic:
        return np.array([*(-camera.forward), 1.0], dtype=np.float32)
    return np.array([*camera.eye, 0.0], dtype=np.float32)
