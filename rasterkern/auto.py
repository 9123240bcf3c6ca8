"""Automatic shading: for each triangle the cheapest algorithm whose error stays within τ.

``shading="auto"`` (tolerance ``tau``, default half an 8-bit level, 0.5/255 of full intensity)
classifies every triangle in the setup stage, in parallel over the faces, as flat, Gouraud or
Phong, and the raster kernels then run the three algorithms side by side in one frame. The
reference is Phong: a flat or Gouraud triangle differs from what Phong would draw there by less
than τ in every channel, at every pixel. Every decision rests on a bound (no estimate); the
bound is evaluated per triangle in float64 from the float32 world-space data the kernels use.
:func:`classify` gives the per-face choice of a scene without rendering it.

What varies over a triangle (corners p_i, centroid c, r = the largest |p_i − c|, so the
triangle lies in the ball B(c, r)):

* the normal: Phong's N = M/|M|, M = Σ μ_i n_i (μ the interpolation weights, the same for Phong
  and Gouraud, perspective-correct or affine), and Gouraud's vertex normals lie in the cone of
  the vertex normals, axis m = normalise(n_a + n_b + n_c), half-angle θ_N (a cap narrower than
  90° is convex; wider triangles go to Phong); |M| >= m·M >= cos θ_N.
* the light direction: L(p) of a point light at distance d from c is within θ_L = asin(r/d) of
  L(c) (the angle the ball subtends), i.e. |L(p) − L(c)| <= e_L = 2 sin(θ_L/2); directional
  lights have θ_L = 0. The view direction likewise within θ_V = asin(r/d_eye) (0 orthographic).

Brackets. Over the triangle, Phong's and Gouraud's N·L lie in the intersection of (A)
cos(α0 ± (θ_N + θ_L)), α0 the angle from m to L(c), and (B) [min(a_min, a_min/cos θ_N) − e_L,
max(a_max, a_max/cos θ_N) + e_L] with a_i = n_i·L(c) (Phong's M·L(c) lies between the a_i,
divided by |M| in [cos θ_N, 1]). R·V lies in cos(β0 ± (2θ_N + θ_L + θ_V)), β0 the angle from
R(m, L(c)) to V(c): the reflection turns by twice the normal's angle (two half-turns make a
rotation by twice the angle between their axes). So each light's kd·C·Ii·max(N·L, 0) and
ks·S·Ii·max(R·V, 0)^n lie in brackets, and every value Phong (or Gouraud's vertices) can take
on the triangle lies in [I_lo, I_hi] per channel.

Choice, per triangle and channel:

* **flat** when max(I_f − I_lo, I_hi − I_f) < τ, I_f flat's own value (face normal, centroid).
* **Gouraud** when Σ_lights Ii·(kd·C·E_diff + ks·S·(s_hi − s_lo)) < τ. Specular: Gouraud
  interpolates vertex values that lie in the bracket, as Phong's do. Diffuse, unclamped
  (x_i = n_i·L(p_i), the value Gouraud interpolates G = Σ μ_i x_i, Phong's X = N·L(P) with
  P = Σ μ_i p_i):

      G − X = (N·L(P))·(|M| − 1) + M·(Σ μ_i L(p_i) − L(P)) + Σ μ_i (n_i − M)·(L(p_i) − L(c))

  The first term is at most max|N·L|·(1 − cos θ_N). The second is the linear interpolation
  error of ψ(p) = M·L(p) over weights with Σ μ_i |p_i − P|² <= r²: at most ½·K·r², K the
  largest second derivative of ψ along the triangle's plane, which for u = L(p), h a unit
  vector in the plane and t = u·h is (−2t·M·h + M·u·(3t² − 1))/|x|²; with |x| >= d − r,
  |M·u| <= max|N·L|, |M·h| <= sin(θ_N + angle(m, f)) and t² <= 1 − (f·u)²,
  K <= (max|N·L|·max(1, 2 − 3F²) + 2 sin(θ_N + angle(m, f)))/(d − r)², F the least |f·L|
  (a point light straight above a plane gives r²/(2(d − r)²)). The third is at most
  max_i|n_i − n̄|·e_L (weighted Cauchy–Schwarz; n̄ the mean vertex normal, and
  Σ μ_i |n_i − M|² <= Σ μ_i |n_i − n̄|²). Where a vertex may be unlit the clamp max(x, 0) adds
  at most max(0, −min x_i) (Gouraud's interpolated clamped values exceed the clamped
  interpolation by at most that); with the diffuse bracket's width as an alternative bound,
  E_diff is the smaller.
* **Phong** otherwise, and for faces the bound does not cover: vertex normals 90° or more apart
  from their mean, a light or the eye within r of the centroid, a face seen edge-on.

Why it is conservative: every step above is an inequality that holds at every point of the
triangle (no sampling), and the terms are combined by adding ranges, the worst case; the
lights' terms are added with their worst cases at different points. Where a surface may be
either side of the model's unlit threshold (N·L <= 1e-5) both sides are allowed for.
Rounding: the kernels compute in float32, so a cheaper algorithm is chosen only when the bound
plus twice FLOAT32_ALLOWANCE·max(1, I_hi) (plus n·POW_ALLOWANCE of the specular peak, the
rounding x^n inherits) is below τ; those allowances are measured, not proven (the float32
kernels agree with a float64 reference within 1.2e-5 on the test scenes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .triangle_setup import FACE_BLOCK, FACE_GROUPS

DEFAULT_TAU = 0.5 / 255.0

CHOSE_FLAT = 1
CHOSE_GOURAUD = 2
CHOSE_PHONG = 3


# Float32 rounding: the kernels' flat, Gouraud and Phong values each lie within this (relative
# to max(1, |I|)) of the exact model (measured against the float64 reference: <= 1.2e-5; the
# tests' tolerance is 4e-5), so a triangle is given the cheaper algorithm only when its bound
# plus twice this is below tau. The specular power adds n times the rounding of R·V.
FLOAT32_ALLOWANCE = 4e-5
POW_ALLOWANCE = 1e-6
# The model counts N·L <= MIN_NL (rasterkern.reflection, 1e-5) as unlit. A bracket is "lit for
# sure" above _LIT (float32 N·L is within ~1e-6 of the exact value), "unlit for sure" at or
# below 0; in between a point may be either, and the unlit jump is at most _MIN_NL.
_MIN_NL = 1e-5
_LIT = 1e-4
# |face normal · direction to the eye| below this: the face is edge-on and the side the raster
# sees it from cannot be told from here; such a face goes to Phong.
_EDGE_ON = 1e-4
_THIRD = 1.0 / 3.0


@njit(cache=True, error_model="numpy", inline="always")
def _unit(x, y, z):
    """(x, y, z) / length, the length and its inverse (zeros for the zero vector)."""
    length = math.sqrt(x * x + y * y + z * z)
    if length > 0.0:
        inv = 1.0 / length
        return x * inv, y * inv, z * inv, length, inv
    return 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _add_angles(ca, sa, cb, sb):
    """(cos, sin) of a + b for angles a, b in [0, pi] given by (cos, sin), sin >= 0; and False
    when a + b exceeds pi (then the caller treats the spread as the whole circle)."""
    if cb < -ca:
        return -1.0, 0.0, False
    return ca * cb - sa * sb, max(sa * cb + ca * sb, 0.0), True


@njit(cache=True, error_model="numpy", inline="always")
def _cos_bracket(c0, s0, cs, ss, ok):
    """[min, max] of cos(a) for a in [a0 - s, a0 + s] clipped to [0, pi]; a0 and s given by
    (cos, sin); ``ok`` False means s >= pi (any angle)."""
    if not ok:
        return -1.0, 1.0
    # a0 - s <= 0  <=>  s >= a0  <=>  cos s <= cos a0
    hi = 1.0 if cs <= c0 else c0 * cs + s0 * ss
    # a0 + s >= pi  <=>  s >= pi - a0  <=>  cos s <= -cos a0
    lo = -1.0 if cs <= -c0 else c0 * cs - s0 * ss
    return max(lo, -1.0), min(hi, 1.0)


@njit(cache=True, error_model="numpy", inline="always")
def _power(x, n, whole):
    """max(x, 0)^n with 0^0 = 1, as the model has it; by repeated squaring when ``whole`` >= 0
    is n as a whole number (float64: relative rounding ~2·n·1e-16, far below the float32
    kernels')."""
    if n == 0.0:
        return 1.0
    if x <= 0.0:
        return 0.0
    x = min(x, 1.0)
    if whole < 0.0:
        return x ** n
    k = np.int64(whole)
    result = 1.0
    while k > 0:
        if k & 1:
            result *= x
        x *= x
        k >>= 1
    return result


@njit(cache=True, parallel=True, error_model="numpy")
def classify_faces(faces, counts, world, normals, lights, material, view, tau, choice):
    """Pick flat, Gouraud or Phong for every face that reaches the raster (counts[f] > 0).

    The arithmetic is float64 on purpose (a bound, not a pixel value; see the module doc).

    Args:
        faces: (F, 3) int32.  counts: (F,) from the setup's first pass (0: not drawn).
        world: (V, 3) float32 world positions.  normals: (V, 3) float32 unit world normals.
        lights, material, view: packed reflection-model inputs (see reflection.py).
        tau: the tolerance, in intensity units (full intensity = 1).
    Outputs:
        choice: (F,) int8 CHOSE_FLAT / CHOSE_GOURAUD / CHOSE_PHONG (0 for faces not drawn).
    """
    kd = np.float64(material[1])
    ks = np.float64(material[2])
    n_exp = np.float64(material[3])
    n_whole = np.float64(material[13])
    kdc_r = kd * np.float64(material[4])
    kdc_g = kd * np.float64(material[5])
    kdc_b = kd * np.float64(material[6])
    kss_r = ks * np.float64(material[7])
    kss_g = ks * np.float64(material[8])
    kss_b = ks * np.float64(material[9])
    ambient = max(abs(np.float64(material[10])), max(abs(np.float64(material[11])),
                                                     abs(np.float64(material[12]))))
    glossy = kss_r != 0.0 or kss_g != 0.0 or kss_b != 0.0
    ortho = view[3] != 0.0
    nf = faces.shape[0]
    n_blocks = (nf + FACE_BLOCK - 1) // FACE_BLOCK
    for grp in prange(FACE_GROUPS):  # faces dealt round-robin in blocks, as in setup
        for blk in range(grp, n_blocks, FACE_GROUPS):
            for f in range(blk * FACE_BLOCK, min(nf, (blk + 1) * FACE_BLOCK)):
                _classify_face(f, faces, counts, world, normals, lights, view, tau, kd, ks,
                               n_exp, n_whole, kdc_r, kdc_g, kdc_b, kss_r, kss_g, kss_b, ambient,
                               glossy, ortho, choice)


@njit(cache=True, error_model="numpy", inline="always")
def _classify_face(f, faces, counts, world, normals, lights, view, tau, kd, ks, n_exp, n_whole,
                   kdc_r, kdc_g, kdc_b, kss_r, kss_g, kss_b, ambient, glossy, ortho, choice):
    """The choice for face f (see :func:`classify_faces`); returns early to leave Phong."""
    choice[f] = 0
    if counts[f] == 0:
        return
    choice[f] = CHOSE_PHONG
    a = faces[f, 0]
    b = faces[f, 1]
    c = faces[f, 2]
    ax = np.float64(world[a, 0])
    ay = np.float64(world[a, 1])
    az = np.float64(world[a, 2])
    bx = np.float64(world[b, 0])
    by = np.float64(world[b, 1])
    bz = np.float64(world[b, 2])
    qx = np.float64(world[c, 0])
    qy = np.float64(world[c, 1])
    qz = np.float64(world[c, 2])
    cx = (ax + bx + qx) * _THIRD
    cy = (ay + by + qy) * _THIRD
    cz = (az + bz + qz) * _THIRD
    r = math.sqrt(max((ax - cx) ** 2 + (ay - cy) ** 2 + (az - cz) ** 2,
                      max((bx - cx) ** 2 + (by - cy) ** 2 + (bz - cz) ** 2,
                          (qx - cx) ** 2 + (qy - cy) ** 2 + (qz - cz) ** 2)))
    fx, fy, fz, flen, _ = _unit((by - ay) * (qz - az) - (bz - az) * (qy - ay),
                                (bz - az) * (qx - ax) - (bx - ax) * (qz - az),
                                (bx - ax) * (qy - ay) - (by - ay) * (qx - ax))
    if flen == 0.0:
        return
    # the view direction at the centroid, its spread over the triangle, the side seen
    if ortho:
        vx, vy, vz, _, _ = _unit(np.float64(view[0]), np.float64(view[1]), np.float64(view[2]))
        cos_e = 1.0
        sin_e = 0.0
    else:
        vx, vy, vz, dist_eye, inv_eye = _unit(view[0] - cx, view[1] - cy, view[2] - cz)
        if dist_eye <= r:
            return
        sin_e = r * inv_eye
        cos_e = math.sqrt(1.0 - sin_e * sin_e)
    fv = fx * vx + fy * vy + fz * vz
    if abs(fv) < _EDGE_ON:
        return
    sign = 1.0
    if fv < 0.0:
        fx = -fx
        fy = -fy
        fz = -fz
        sign = -1.0
    nax = sign * np.float64(normals[a, 0])
    nay = sign * np.float64(normals[a, 1])
    naz = sign * np.float64(normals[a, 2])
    nbx = sign * np.float64(normals[b, 0])
    nby = sign * np.float64(normals[b, 1])
    nbz = sign * np.float64(normals[b, 2])
    ncx = sign * np.float64(normals[c, 0])
    ncy = sign * np.float64(normals[c, 1])
    ncz = sign * np.float64(normals[c, 2])
    # the cone of the vertex normals (Phong's and Gouraud's normals): axis m, cos of the
    # half-angle cos_n; |M| >= cos_n for every interpolated M
    gx = (nax + nbx + ncx) * _THIRD
    gy = (nay + nby + ncy) * _THIRD
    gz = (naz + nbz + ncz) * _THIRD
    mx, my, mz, mlen, _ = _unit(gx, gy, gz)
    if mlen == 0.0:
        return
    cos_n = min(mx * nax + my * nay + mz * naz,
                min(mx * nbx + my * nby + mz * nbz, mx * ncx + my * ncy + mz * ncz))
    if cos_n <= 0.0:
        return
    sin_n = math.sqrt(max(1.0 - cos_n * cos_n, 0.0))
    inv_cos_n = 1.0 / cos_n
    renorm = 1.0 - cos_n
    # the vertex normals' largest distance from their mean: sum_i mu_i |n_i - M|² is at
    # most its square for any weights
    spread_n = math.sqrt(max((nax - gx) ** 2 + (nay - gy) ** 2 + (naz - gz) ** 2,
                             max((nbx - gx) ** 2 + (nby - gy) ** 2 + (nbz - gz) ** 2,
                                 (ncx - gx) ** 2 + (ncy - gy) ** 2 + (ncz - gz) ** 2)))
    # |N·h| for h in the triangle's plane: N is within theta_n + angle(m, f) of f
    c_mf = min(max(mx * fx + my * fy + mz * fz, -1.0), 1.0)
    c_t, s_t, ok_t = _add_angles(cos_n, sin_n, c_mf, math.sqrt(max(1.0 - c_mf * c_mf, 0.0)))
    tilt = s_t if (ok_t and c_t >= 0.0) else 1.0
    # R turns by twice the normal's angle: 2 theta_n + theta_eye, the light-free part of the
    # R·V spread
    c2n, s2n, ok2n = _add_angles(cos_n, sin_n, cos_n, sin_n)
    c_ne, s_ne, ok_ne = _add_angles(c2n, s2n, cos_e, sin_e)
    ok_ne = ok_ne and ok2n
    # per channel: Phong's bracket [lo, hi], flat's value(s) [flo, fhi], Gouraud's bound
    lo_r = 0.0
    lo_g = 0.0
    lo_b = 0.0
    hi_r = 0.0
    hi_g = 0.0
    hi_b = 0.0
    flo_r = 0.0
    flo_g = 0.0
    flo_b = 0.0
    fhi_r = 0.0
    fhi_g = 0.0
    fhi_b = 0.0
    gour_r = 0.0
    gour_g = 0.0
    gour_b = 0.0
    spec_peak = 0.0
    near_light = False
    for i in range(lights.shape[0]):
        if lights[i, 0] == 0.0:
            lx, ly, lz, dist, inv_dist = _unit(lights[i, 1] - cx, lights[i, 2] - cy,
                                               lights[i, 3] - cz)
            if dist <= r * (1.0 + 1e-9):
                near_light = True
                break
            sin_l = r * inv_dist
            cos_l = math.sqrt(1.0 - sin_l * sin_l)
            chord_l = math.sqrt(2.0 * (1.0 - cos_l))  # |L(p) - L(c)| <= 2 sin(theta_l / 2)
        else:
            lx, ly, lz, _, _ = _unit(np.float64(lights[i, 1]), np.float64(lights[i, 2]),
                                     np.float64(lights[i, 3]))
            dist = 0.0
            sin_l = 0.0
            cos_l = 1.0
            chord_l = 0.0
        # N·L over the triangle: (A) the cone, angle(m, L(c)) +- (theta_n + theta_l) ...
        c_ml = mx * lx + my * ly + mz * lz
        s_ml = math.sqrt(max(1.0 - c_ml * c_ml, 0.0))
        c_sp, s_sp, ok_sp = _add_angles(cos_n, sin_n, cos_l, sin_l)
        nl_lo, nl_hi = _cos_bracket(c_ml, s_ml, c_sp, s_sp, ok_sp)
        # ... (B) Phong's M·L(c) lies between the vertex values n_i·L(c), |M| in
        # [cos_n, 1], and L(p) within chord_l of L(c); Gouraud's n_i·L(p_i) lie in it too
        d_a = nax * lx + nay * ly + naz * lz
        d_b = nbx * lx + nby * ly + nbz * lz
        d_c = ncx * lx + ncy * ly + ncz * lz
        lo_v = min(d_a, min(d_b, d_c))
        hi_v = max(d_a, max(d_b, d_c))
        nl_lo = max(nl_lo, min(lo_v, lo_v * inv_cos_n) - chord_l)
        nl_hi = min(nl_hi, max(hi_v, hi_v * inv_cos_n) + chord_l)
        lit_everywhere = nl_lo > _LIT
        d_lo = nl_lo if lit_everywhere else 0.0
        d_hi = max(nl_hi, 0.0)
        # specular: R·V within angle(R(m, L(c)), V(c)) +- (2 theta_n + theta_l + theta_eye)
        s_lo = 0.0
        s_hi = 0.0
        if glossy and nl_hi > 0.0:
            rx = 2.0 * c_ml * mx - lx
            ry = 2.0 * c_ml * my - ly
            rz = 2.0 * c_ml * mz - lz
            c_rv = min(max(rx * vx + ry * vy + rz * vz, -1.0), 1.0)
            s_rv = math.sqrt(max(1.0 - c_rv * c_rv, 0.0))
            c_sp, s_sp, ok_sp = _add_angles(c_ne, s_ne, cos_l, sin_l)
            rv_lo, rv_hi = _cos_bracket(c_rv, s_rv, c_sp, s_sp, ok_sp and ok_ne)
            s_hi = _power(rv_hi, n_exp, n_whole)
            if lit_everywhere:
                s_lo = _power(rv_lo, n_exp, n_whole)
        # flat's own value: face normal, centroid (unlit, lit, or either near MIN_NL)
        d_f = fx * lx + fy * ly + fz * lz
        fd_lo = d_f if d_f > _LIT else 0.0
        fd_hi = max(d_f, 0.0)
        fs_lo = 0.0
        fs_hi = 0.0
        if glossy and d_f > 0.0:
            rfv = 2.0 * d_f * (fx * vx + fy * vy + fz * vz) - (lx * vx + ly * vy + lz * vz)
            fs_hi = _power(rfv, n_exp, n_whole)
            if d_f > _LIT:
                fs_lo = fs_hi
        # Gouraud against Phong, diffuse (see the module doc): the interpolated vertex
        # values against N·L at the pixel -- the renormalisation |N·L|(1 - |M|), for a
        # point light the interpolation of L along the triangle and the product of the two
        # spreads -- plus, where a vertex may be unlit, how far below 0 its N·L can be (the
        # clamp); or the bracket, if smaller
        nl_abs = max(abs(nl_lo), abs(nl_hi))
        lin = nl_abs * renorm
        if dist > 0.0:
            # M·D²(x/|x|)[h, h] = (-2 t M·h + M·u (3t² - 1)) / |x|² for unit h in the
            # triangle's plane, u = L at a point of it, t = u·h, t² <= 1 - (f·u)²
            fu = max(abs(d_f) - chord_l, 0.0)
            t_max = math.sqrt(max(1.0 - fu * fu, 0.0))
            curv = nl_abs * max(1.0, 2.0 - 3.0 * fu * fu) + 2.0 * t_max * tilt
            lin += 0.5 * curv * r * r / ((dist - r) * (dist - r)) + spread_n * chord_l
        if not lit_everywhere:
            lin += max(chord_l - lo_v, 0.0) + 2.0 * _MIN_NL
        diff_err = min(lin, d_hi - d_lo)
        spec_range = s_hi - s_lo
        ir = np.float64(lights[i, 4])
        ig = np.float64(lights[i, 5])
        ib = np.float64(lights[i, 6])
        lo_r += ir * (kdc_r * d_lo + kss_r * s_lo)
        lo_g += ig * (kdc_g * d_lo + kss_g * s_lo)
        lo_b += ib * (kdc_b * d_lo + kss_b * s_lo)
        hi_r += ir * (kdc_r * d_hi + kss_r * s_hi)
        hi_g += ig * (kdc_g * d_hi + kss_g * s_hi)
        hi_b += ib * (kdc_b * d_hi + kss_b * s_hi)
        flo_r += ir * (kdc_r * fd_lo + kss_r * fs_lo)
        flo_g += ig * (kdc_g * fd_lo + kss_g * fs_lo)
        flo_b += ib * (kdc_b * fd_lo + kss_b * fs_lo)
        fhi_r += ir * (kdc_r * fd_hi + kss_r * fs_hi)
        fhi_g += ig * (kdc_g * fd_hi + kss_g * fs_hi)
        fhi_b += ib * (kdc_b * fd_hi + kss_b * fs_hi)
        gour_r += ir * (kdc_r * diff_err + kss_r * spec_range)
        gour_g += ig * (kdc_g * diff_err + kss_g * spec_range)
        gour_b += ib * (kdc_b * diff_err + kss_b * spec_range)
        spec_peak += max(ir * kss_r, max(ig * kss_g, ib * kss_b)) * max(s_hi, fs_hi)
    if near_light:
        return
    # flat: its value against every value Phong can take
    flat_r = max(fhi_r - lo_r, hi_r - flo_r)
    flat_g = max(fhi_g - lo_g, hi_g - flo_g)
    flat_b = max(fhi_b - lo_b, hi_b - flo_b)
    top = ambient + max(max(hi_r, fhi_r), max(max(hi_g, fhi_g), max(hi_b, fhi_b)))
    limit = tau - (2.0 * FLOAT32_ALLOWANCE * max(1.0, top) + POW_ALLOWANCE * n_exp * spec_peak)
    if max(flat_r, max(flat_g, flat_b)) < limit:
        choice[f] = CHOSE_FLAT
    elif max(gour_r, max(gour_g, gour_b)) < limit:
        choice[f] = CHOSE_GOURAUD


def classify(scene, camera=None, *, lights=None, material=None, ambient=None, shading=None,
             tau: float = DEFAULT_TAU) -> np.ndarray:
    """The per-face choice ``render(..., shading="auto")`` makes, without rendering.

    Takes what :func:`rasterkern.render` takes (a Scene, or a mesh with ``camera``, ``lights``,
    ``material``, ``ambient`` and ``shading`` overrides), runs the same vertex stage and
    :func:`classify_faces` on every face, drawn or not: for the faces a frame shows
    (``Frame.face_id``) the choice is the one that shaded them.

    Returns:
        (F,) int8 over the scene's faces, numbered as ``Frame.face_id`` numbers them (object
        k's faces after object k−1's): CHOSE_FLAT / CHOSE_GOURAUD / CHOSE_PHONG for a face of
        an "auto" object, the object's own algorithm (the same ids) for a face of a flat,
        Gouraud or Phong object, and 0 for a wireframe object.
    """
    from . import triangle_setup as ts
    from . import vertex
    from .reflection import pack_lights, pack_material, pack_view
    from .render import _as_scene
    from .scene import camera_for, default_lights_for, iter_lights
    from .validate import positive_number

    tau = positive_number(tau, "tau")
    sc = _as_scene(scene, camera=camera, lights=lights, material=material, ambient=ambient,
                   shading=shading)
    cam = sc.camera if sc.camera is not None else camera_for(sc.bounds, 640, 480)
    scene_lights = sc.lights if sc.lights else default_lights_for(sc.bounds)
    if lights is not None:
        scene_lights = iter_lights(lights)
    packed_lights = pack_lights(scene_lights)
    view = pack_view(cam)
    clip_matrix = cam.clip_matrix()
    choices = []
    for obj in sc.objects:
        mesh = obj.mesh
        mode = ts.MODE_IDS[obj.shading]
        nv, nf = len(mesh.vertices), len(mesh.faces)
        choice = np.zeros(nf, np.int8)
        if mode == ts.AUTO:
            if obj.material.shader is not None:
                raise ValueError(f"object {obj.name or ''!r}: a shader runs per pixel "
                                 "(shading='phong') or per vertex (shading='gouraud'), not with "
                                 "shading='auto'")
            world = np.empty((nv, 3), np.float32)
            normals = np.empty((nv, 3), np.float32)
            clip = np.empty((nv, 4), np.float64)
            model = obj.transform
            normal_matrix = np.linalg.inv(model[:3, :3]).T.copy()
            vertex.transform_vertices(mesh.vertices, mesh.normals, model, normal_matrix,
                                      clip_matrix, world, normals, clip)
            classify_faces(mesh.faces, np.ones(nf, np.int32), world, normals, packed_lights,
                           pack_material(obj.material, sc.ambient), view, np.float64(tau), choice)
        elif mode != ts.WIREFRAME:
            choice[:] = mode
        choices.append(choice)
    return np.concatenate(choices) if choices else np.zeros(0, np.int8)
