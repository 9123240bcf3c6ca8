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

Packed inputs, built once per frame (the lights and view once per shading origin, see below) by
:func:`pack_lights`, :func:`pack_material` and :func:`pack_view`:

* ``lights``: (L, 7) float32 rows ``[kind, x, y, z, r, g, b]``; kind 0 is a point light with
  (x, y, z) its position (relative to the shading origin, see below), kind 1 a directional
  light with (x, y, z) the unit vector *towards* the light (L = −direction of travel); r, g, b
  its intensity Ii.
* ``material``: (22,) float32 ``[ka, kd, ks, n, Cr, Cg, Cb, Sr, Sg, Sb, Ar, Ag, Ab, m, p0..p7]`` where
  A = ka·Ia·C is the ambient term, folded in once, and m = n when n is a whole number up to
  MAX_SQUARING_EXPONENT = 1024 (then x^n is computed by repeated squaring, a few multiplies
  instead of a pow call; its float32 rounding is of the same order as pow's, see
  :func:`whole_power`) and −1 otherwise; p0..p7 are the material's ``shader_params`` for user shading functions.
* ``view``: (4,) float32 ``[x, y, z, kind]``: kind 0 is a perspective eye at (x, y, z)
  (relative to the shading origin), kind 1 an orthographic camera whose unit view vector V is
  (x, y, z) everywhere.

Positions (P, a point light's, the eye's) are given relative to a *shading origin* O, the same
for all of them: the model depends only on their differences. The built-in kernels shade each
object with O = the point of its world bounding box nearest the eye (:func:`shading_origin`):
the renderer forms each vertex's position − O and each point light's and the eye's in float64
before rounding them to float32, so what float32 rounds is relative to the object's own size
and its distance from the eye, not to how far the scene lies from the world origin (a scene at
1e4 was shaded with positions rounded by ~5e-4, next to a light 0.05 away). O is the eye itself
where the eye is inside the box (a floor around the camera: the raster then finds a pixel's
P − O as w·(F + xn·R + yn·U), nothing added), and on the box where it is outside (a small
object far away, seen through a long lens: its vertices keep their precision, which an origin
at the eye would round away). A user's shader is given world space (O = 0), as documented in
:mod:`rasterkern.shaders`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .scene import DirectionalLight, Material, PointLight

POINT = 0
DIRECTIONAL = 1
# Whole shininess values up to this form x^n by repeated squaring (see whole_power): a few
# multiplies, and in straight-line form code that vectorises across pixels (a pow call does not).
MAX_SQUARING_EXPONENT = 1024
_SQUARING_BITS = 11  # 2**11 > MAX_SQUARING_EXPONENT
# Partial products of the squaring below this are flushed to zero (see whole_power): a
# product of two values above it stays a normal float32 (1e-36 > 1.2e-38).
_FLUSH = np.float32(1e-18)
# x below _FLUSH_BELOW[t] is taken as 0 before squaring when the top bit of k is t: its
# product x^(2^t), a factor of x^k, is then below _FLUSH (by a margin wider than the rounding
# of t squarings), so x^k would be flushed to 0 anyway, and for x at or above it no partial
# product falls below about _FLUSH^2 (1e-36): none is subnormal. The last squarings of a
# small x (x^32 of x = 0.05 is 2e-42) would otherwise be.
_FLUSH_BELOW = np.array([float(_FLUSH) ** (0.5 ** t) * (1.0 - 1e-3) for t in range(_SQUARING_BITS)],
                        dtype=np.float32)

_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
_TWO = np.float32(2.0)
# A squared length in [_SAFE_MIN2, _SAFE_MAX2] normalises accurately in float32 as it is.
# Outside it (vectors near the float32 limits: squares that overflow or become subnormal) the
# vector is first scaled by 1/(its largest component), so directions stay exact at any scale.
_SAFE_MIN2 = np.float32(1e-30)
_SAFE_MAX2 = np.float32(1e38)
# N·L at or below this is the unlit side (see the module docstring): float32 rounding of the
# interpolated N, P and of L reaches a few 1e-6 near the terminator.
MIN_NL = np.float32(1e-5)


@njit(cache=True, error_model="numpy", inline="always")
def unit_vector(x, y, z):
    """(x, y, z) normalised, and True; or zeros and False when the vector is exactly zero (it
    has no direction: a light at the very point, or a point at the eye). Float32, any scale.
    Written with selects only, so loops over many vectors vectorise."""
    d2 = x * x + y * y + z * z
    m = max(abs(x), max(abs(y), abs(z)))
    safe = d2 >= _SAFE_MIN2 and d2 <= _SAFE_MAX2
    s = _ONE if safe else (_ONE / m if m > _ZERO else _ZERO)
    x = x * s
    y = y * s
    z = z * s
    d2 = x * x + y * y + z * z
    inv = _ONE / math.sqrt(d2) if d2 > _ZERO else _ZERO
    return x * inv, y * inv, z * inv, d2 > _ZERO


@njit(cache=True, error_model="numpy")
def view_vector(px, py, pz, view):
    """Unit vector V from the point (px, py, pz) to the eye (float32 scalars); zero at the eye."""
    if view[3] != _ZERO:
        return view[0], view[1], view[2]
    vx, vy, vz, _ = unit_vector(view[0] - px, view[1] - py, view[2] - pz)
    return vx, vy, vz


# How light_terms forms x^n (the same value either way for a whole n; see whole_power):
POW = 0        # math.pow, for n not a whole number up to MAX_SQUARING_EXPONENT
SQUARING = 1   # repeated squaring with a loop over the bits of n (fastest for one point)
SELECTS = 2    # the same products in straight-line code, for loops that vectorise
MATTE = 3      # no specular term at all (ks·S is zero: the term adds exactly nothing)


_FB0, _FB1, _FB2, _FB3, _FB4, _FB5, _FB6, _FB7, _FB8, _FB9, _FB10 = (np.float32(v) for v in _FLUSH_BELOW)


@njit(cache=True, error_model="numpy", inline="always")
def flush_below(k):
    """_FLUSH_BELOW[top bit of k] for 0 <= k <= MAX_SQUARING_EXPONENT (k = 0 as k = 1): an x
    below it may be taken as 0 before x^k is formed by :func:`whole_power` (or its straight-line
    form), which then gives the same value without a subnormal partial product."""
    return (_FB10 if k >= 1024 else _FB9 if k >= 512 else _FB8 if k >= 256 else
            _FB7 if k >= 128 else _FB6 if k >= 64 else _FB5 if k >= 32 else _FB4 if k >= 16
            else _FB3 if k >= 8 else _FB2 if k >= 4 else _FB1 if k >= 2 else _FB0)


@njit(cache=True, error_model="numpy", inline="always")
def whole_power(x, k):
    """x^k for 0 <= x <= 1 and a whole 0 <= k <= MAX_SQUARING_EXPONENT, by repeated squaring:
    at most 2·log2(k) multiplies, relative rounding error below 2·k·eps — the same order as
    the k·eps that pow inherits from the rounding of x itself. Partial products below _FLUSH
    are set to 0: they would soon be subnormal, and subnormal arithmetic runs some hundred
    times slower; the specular term they feed is then off by less than ks·Ii·1e-18, far below
    the float32 resolution of any visible intensity. The squarings of a small x would still
    make subnormals on the way; :func:`light_terms` therefore takes an x below
    :func:`flush_below` as 0 first (the same result, bit for bit)."""
    result = _ONE
    base = x
    while k > 0:
        if k & 1:
            result *= base
            result = result if result > _FLUSH else _ZERO
        k >>= 1
        if k > 0:
            base *= base
    return result


@njit(cache=True, error_model="numpy", inline="always")
def whole_power_selects(x, k):
    """:func:`whole_power` with a fixed number of steps and selects instead of branches — the
    same products in the same order, so the same value — for loops over many points, which
    then vectorise."""
    result = _ONE
    base = x
    for bit in range(_SQUARING_BITS):
        if (k >> bit) & 1:
            result = result * base
            result = result if result > _FLUSH else _ZERO
        base = base * base if (k >> (bit + 1)) != 0 else base
    return result


@njit(cache=True, error_model="numpy", inline="always")
def light_terms(nx, ny, nz, vx, vy, vz, nv, lx, ly, lz, lit, n, m, power, small):
    """One light's two factors at a point: (max(N·L, 0), max(R·V, 0)^n), both 0 where the
    light does not reach (``lit`` False: no direction to it) or N·L <= MIN_NL; R·V is formed as
    2(N·L)(N·V) − L·V, without R, and clamped to [0, 1]. nv = N·V; ``power`` is POW, SQUARING
    or SELECTS (m = n as a whole number for the last two), or MATTE (no specular: 0, and V is
    not read). An R·V below ``small`` (:func:`flush_below` of m, else 0) is taken as 0."""
    nl = nx * lx + ny * ly + nz * lz
    lit = lit and nl > MIN_NL
    if power == MATTE:
        return (nl if lit else _ZERO), _ZERO
    rv = _TWO * nl * nv - (lx * vx + ly * vy + lz * vz)
    # (clamped to [0, 1]; below ``small`` its power would be flushed to 0 anyway)
    rv = min(rv, _ONE) if rv >= small else _ZERO
    if power == SELECTS:
        spec = whole_power_selects(rv, np.int64(m))
    elif power == SQUARING:
        spec = whole_power(rv, np.int64(m))
    else:
        spec = math.pow(rv, n)
    return (nl if lit else _ZERO), (spec if lit else _ZERO)


@njit(cache=True, error_model="numpy", inline="always")
def combine(material, dr, dg, db, sr, sg, sb):
    """The intensity from the light sums: A + kd·C·Σ Ii·(N·L) + ks·S·Σ Ii·(R·V)^n."""
    kd = material[1]
    ks = material[2]
    return (material[10] + (kd * material[4] * dr + ks * material[7] * sr),
            material[11] + (kd * material[5] * dg + ks * material[8] * sg),
            material[12] + (kd * material[6] * db + ks * material[9] * sb))


@njit(cache=True, error_model="numpy")
def shade(nx, ny, nz, px, py, pz, vx, vy, vz, lights, material):
    """Evaluate the reflection model at one point; all inputs and outputs float32.

    Args:
        nx, ny, nz: unit surface normal N.
        px, py, pz: position P (relative to the shading origin; used for point lights).
        vx, vy, vz: unit view vector V (see :func:`view_vector`).
        lights: (L, 7) packed lights.  material: (22,) packed material.
    Returns:
        (r, g, b) the reflected intensity, linear and unclamped.
    """
    n = material[3]
    m = material[13]
    power = SQUARING if m >= _ZERO else POW
    small = flush_below(np.int64(m)) if m >= _ZERO else _ZERO
    dr = _ZERO
    dg = _ZERO
    db = _ZERO
    sr = _ZERO
    sg = _ZERO
    sb = _ZERO
    nv = nx * vx + ny * vy + nz * vz
    for i in range(lights.shape[0]):
        if lights[i, 0] == _ZERO:
            lx, ly, lz, lit = unit_vector(lights[i, 1] - px, lights[i, 2] - py, lights[i, 3] - pz)
        else:
            lx, ly, lz, lit = lights[i, 1], lights[i, 2], lights[i, 3], True
        d, s = light_terms(nx, ny, nz, vx, vy, vz, nv, lx, ly, lz, lit, n, m, power, small)
        dr += lights[i, 4] * d
        dg += lights[i, 5] * d
        db += lights[i, 6] * d
        sr += lights[i, 4] * s
        sg += lights[i, 5] * s
        sb += lights[i, 6] * s
    return combine(material, dr, dg, db, sr, sg, sb)


# A block of scratch for the callers of shade_rows that gather their own points: rows 0..5
# the points (N, P), 6..15 shade_rows' work, 16..18 its output (see row_scratch).
ROW_SCRATCH_ROWS = 19


@njit(cache=True, error_model="numpy", inline="always")
def row_scratch(block):
    """(points (6, n), work (10, n), out (3, n)): the views of a (ROW_SCRATCH_ROWS, n) float32
    scratch block that :func:`shade_rows` takes as ``g``, ``work`` and ``out``."""
    return block[0:6], block[6:16], block[16:19]


# shade_rows' loops run 8 points at a time (float32, 256-bit vectors), and the points left
# over, one at a time, cost ~100 ns each against ~16 ns in the vector loop (bench/NOTES.md):
# a caller whose scratch has the room passes hi from padded_end(lo, hi, limit, ROW_PAD),
# the extra points' results unused.
ROW_PAD = 8


@njit(cache=True, error_model="numpy", inline="always")
def padded_end(lo, hi, limit, multiple):
    """hi moved up to make hi − lo a multiple of ``multiple``, but not past ``limit``: the end
    a vectorised loop over lo .. hi − 1 can run to without a one-at-a-time remainder."""
    return min(lo + (hi - lo + multiple - 1) // multiple * multiple, limit)


@njit(cache=True, error_model="numpy")
def shade_rows(g, lo, hi, lights, material, view, work, out):
    """:func:`shade` for the points ``lo:hi`` of a row at once (the same arithmetic, point by
    point), one light at a time so that each loop runs over the points and vectorises. Called,
    not inlined, by the kernels (once per row or block: the call costs nothing next to the
    row, and the kernels compile much faster).

    Args:
        g: (6, W) float32 rows (or more; the rest not read): unit normal N (x, y, z) then
            position P (x, y, z), relative to the shading origin.
        lights, material, view: packed inputs.  work: (10, W) float32 scratch.
    Output:
        out: (3, W) float32 rows r, g, b, columns lo:hi written (they hold each light's L
        while the sums are formed).
    """
    # the loops index views that start at lo from 0: an index Numba can see is never negative
    # compiles without the wrap-around test, which keeps the loops vectorisable
    count = hi - lo
    n = material[3]
    m = material[13]
    small = flush_below(np.int64(m)) if m >= _ZERO else _ZERO
    nx = g[0, lo:hi]
    ny = g[1, lo:hi]
    nz = g[2, lo:hi]
    px = g[3, lo:hi]
    py = g[4, lo:hi]
    pz = g[5, lo:hi]
    vx = work[0, lo:hi]
    vy = work[1, lo:hi]
    vz = work[2, lo:hi]
    nv = work[3, lo:hi]
    # a matte material (ks·S zero in every channel, as combine forms it) needs neither V nor
    # the specular sums: the term adds exactly zero, so skipping it changes no bit
    ks = material[2]
    matte = ks * material[7] == _ZERO and ks * material[8] == _ZERO and ks * material[9] == _ZERO
    if matte:
        pass  # (V and N·V are not read)
    elif view[3] != _ZERO:
        for x in range(count):
            vx[x] = view[0]
            vy[x] = view[1]
            vz[x] = view[2]
            nv[x] = nx[x] * view[0] + ny[x] * view[1] + nz[x] * view[2]
    else:
        for x in range(count):
            ex, ey, ez, _ = unit_vector(view[0] - px[x], view[1] - py[x], view[2] - pz[x])
            vx[x] = ex
            vy[x] = ey
            vz[x] = ez
            nv[x] = nx[x] * ex + ny[x] * ey + nz[x] * ez
    dr = work[4, lo:hi]
    dg = work[5, lo:hi]
    db = work[6, lo:hi]
    sr = work[7, lo:hi]
    sg = work[8, lo:hi]
    sb = work[9, lo:hi]
    for x in range(count):
        dr[x] = _ZERO
        dg[x] = _ZERO
        db[x] = _ZERO
        sr[x] = _ZERO
        sg[x] = _ZERO
        sb[x] = _ZERO
    # each light's L at every point goes to the output rows first (they are written last):
    # one small loop per kind of light, so that the light loops below read L the same way
    # for both and hold no normalisation of their own
    r_out = out[0, lo:hi]
    g_out = out[1, lo:hi]
    b_out = out[2, lo:hi]
    for i in range(lights.shape[0]):
        if lights[i, 0] == _ZERO:
            for x in range(count):
                # (no direction to the light: L = 0, and light_terms finds N·L = 0 unlit)
                ex, ey, ez, _ = unit_vector(lights[i, 1] - px[x], lights[i, 2] - py[x],
                                            lights[i, 3] - pz[x])
                r_out[x] = ex
                g_out[x] = ey
                b_out[x] = ez
        else:
            for x in range(count):
                r_out[x] = lights[i, 1]
                g_out[x] = lights[i, 2]
                b_out[x] = lights[i, 3]
        if matte:
            _add_light(i, lights, nx, ny, nz, r_out, g_out, b_out, vx, vy, vz, nv, n, m, MATTE,
                       small, dr, dg, db, sr, sg, sb)
        elif m >= _ZERO:
            _add_light(i, lights, nx, ny, nz, r_out, g_out, b_out, vx, vy, vz, nv, n, m,
                       SELECTS, small, dr, dg, db, sr, sg, sb)
        else:
            _add_light(i, lights, nx, ny, nz, r_out, g_out, b_out, vx, vy, vz, nv, n, m, POW,
                       small, dr, dg, db, sr, sg, sb)
    for x in range(count):
        r, gg, b = combine(material, dr[x], dg[x], db[x], sr[x], sg[x], sb[x])
        r_out[x] = r
        g_out[x] = gg
        b_out[x] = b


@njit(cache=True, error_model="numpy", inline="always")
def _add_light(i, lights, nx, ny, nz, lx, ly, lz, vx, vy, vz, nv, n, m, power, small,
               dr, dg, db, sr, sg, sb):
    """Light i's share of :func:`shade_rows`' sums, over whole rows: d += Ii·(N·L),
    s += Ii·(R·V)^n, with L (unit, or zero where the light has no direction) given per point
    in the rows lx, ly, lz."""
    ir = lights[i, 4]
    ig = lights[i, 5]
    ib = lights[i, 6]
    for x in range(nx.shape[0]):
        d, s = light_terms(nx[x], ny[x], nz[x], vx[x], vy[x], vz[x], nv[x],
                           lx[x], ly[x], lz[x], True, n, m, power, small)
        dr[x] += ir * d
        dg[x] += ig * d
        db[x] += ib * d
        if power != MATTE:
            sr[x] += ir * s
            sg[x] += ig * s
            sb[x] += ib * s


def pack_lights(lights, origin=None) -> np.ndarray:
    """(L, 7) float32 packed lights (see the module docstring), a point light's position
    relative to ``origin`` ((3,) float64, the shading origin; None: the world's), taken in
    float64 before the rounding to float32."""
    out = np.zeros((len(lights), 7), dtype=np.float32)
    for i, light in enumerate(lights):
        if isinstance(light, PointLight):
            out[i, 0] = POINT
            out[i, 1:4] = relative_to_origin(light.position, origin)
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


def pack_view(camera, origin=None) -> np.ndarray:
    """(4,) float32 packed view: the eye relative to ``origin`` (as :func:`pack_lights`;
    perspective) or the constant V (orthographic)."""
    if camera.orthographic:
        return np.array([*(-camera.forward), 1.0], dtype=np.float32)
    return np.array([*relative_to_origin(camera.eye, origin), 0.0], dtype=np.float32)


def shading_origin(eye, bounds) -> np.ndarray:
    """(3,) float64: the built-in kernels' shading origin for an object whose world bounding
    box is ``bounds`` ((2, 3): least and greatest corner) seen from ``eye``: the box's point
    nearest the eye (see the module docstring)."""
    box = np.asarray(bounds, dtype=np.float64)
    return np.minimum(np.maximum(np.asarray(eye, dtype=np.float64), box[0]), box[1])


def relative_to_origin(position, origin) -> np.ndarray:
    """``position`` − ``origin`` in float64 (``position`` itself where ``origin`` is None)."""
    p = np.asarray(position, dtype=np.float64)
    return p if origin is None else p - np.asarray(origin, dtype=np.float64)
