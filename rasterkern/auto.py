"""Automatic shading: for each triangle the cheapest algorithm whose error stays within τ.

``shading="auto"`` (tolerance ``tau``, default half an 8-bit level, 0.5/255 of full intensity)
classifies every triangle in the setup stage, in parallel over the faces, as flat, Gouraud or
Phong, and the raster kernels then run the three algorithms side by side in one frame. The
reference is Phong: a flat or Gouraud triangle differs from what Phong would draw there by less
than τ in every channel, at every pixel. Every decision rests on a bound (no estimate); the
bound is evaluated per triangle in float64 from the float32 data the kernels use (positions
relative to the object's shading origin, see :mod:`rasterkern.reflection`).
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
kernels agree with a float64 reference within 1.2e-5 on the test scenes; Phong's point found
from the depth of a small object seen from ~1e3 its size away is off by more, and auto's
cheaper pixels there differ from Phong by more than τ: see the README).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .parallel import KERNEL_OPTIONS, run_claiming, take_next
from .reflection import _SQUARING_BITS, padded_end
from .triangle_setup import FACE_GROUPS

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


# classify_faces works on a block of faces at a time, one column of its scratch per drawn face
# and one row per quantity, so that each step is a loop over the block that LLVM vectorises
# (straight-line code, selects instead of branches, the lights in the outer loop).
_S_POS = 0        # 9 rows: corners a, b, c (x, y, z), float64
_S_NRM = 9        # 9 rows: vertex normals a, b, c as stored, then turned to the side seen
_S_C = 18         # 3 rows: centroid
_S_R = 21         # radius of the ball about the centroid holding the triangle
_S_F = 22         # 3 rows: unit face normal, turned to the eye
_S_V = 25         # 3 rows: unit direction to the eye at the centroid
_S_M = 28         # 3 rows: the axis of the normals' cone
_S_COS_N = 31     # cos and sin of the cone's half-angle, 1/cos
_S_SIN_N = 32
_S_INV_COS_N = 33
_S_SPREAD_N = 34  # the vertex normals' largest distance from their mean
_S_TILT = 35      # bound on |N·h| for h in the triangle's plane
_S_C_NE = 36      # cos, sin of 2·theta_n + theta_eye and whether it is below pi
_S_S_NE = 37
_S_OK_NE = 38
_S_BAD = 39       # 1 where the bound does not cover the face (it stays Phong)
_S_ACC = 40       # 16 rows: Phong's bracket lo rgb, hi rgb; flat's lo rgb, hi rgb; Gouraud's
#                   bound rgb; the specular peak
_S_FACE = 56      # the face index
CLASSIFY_ROWS = 57


# The classifier's faces per block (claimed by the parts as they go, as setup's are): a
# block's float64 scratch, CLASSIFY_ROWS x 64 values (29 KiB), stays in L1; at setup's 256 faces
# (117 KiB) the classifier ran 1.2-1.3x slower.
CLASSIFY_BLOCK = 64
# Row r of a group's scratch is s[r * _B : (r + 1) * _B]: a constant row length lets LLVM see
# that the rows a loop writes never overlap those it reads (with a row stride known only at
# run time it would not vectorise the loops).
_B = CLASSIFY_BLOCK
# The bound's loops run over a multiple of this many faces (see _classify_block): 4, the
# float64 vector width, measured against 8 and 16 (bench/NOTES.md).
_PAD = 4
# The shape of the classifier's float64 work space: one block's scratch per part.
CLASSIFY_SCRATCH_SHAPE = (FACE_GROUPS, CLASSIFY_ROWS * CLASSIFY_BLOCK)


def classify_scratch() -> np.ndarray:
    """The work space :func:`classify_faces` takes: CLASSIFY_SCRATCH_SHAPE float64 (its
    contents on entry do not matter)."""
    return np.empty(CLASSIFY_SCRATCH_SHAPE, np.float64)


# The classifier's helpers are inlined by LLVM, not by Numba (see the note above
# rasterkern.raster._draw_line): inlined by Numba, its compile took 28 s instead of 8.
@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _unit(x, y, z):
    """(x, y, z) / length, the length and its inverse (zeros for the zero vector); selects,
    no branch."""
    length = math.sqrt(x * x + y * y + z * z)
    inv = 1.0 / length if length > 0.0 else 0.0
    return x * inv, y * inv, z * inv, length, inv


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _sq(x):
    return x * x


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _add_angles(ca, sa, cb, sb):
    """(cos, sin) of a + b for angles a, b in [0, pi] given by (cos, sin), sin >= 0; and False
    when a + b exceeds pi (then the caller treats the spread as the whole circle; cos, sin are
    then -1, 0)."""
    ok = cb >= -ca
    c = ca * cb - sa * sb
    s = max(sa * cb + ca * sb, 0.0)
    return (c if ok else -1.0), (s if ok else 0.0), ok


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _cos_bracket(c0, s0, cs, ss, ok):
    """[min, max] of cos(a) for a in [a0 - s, a0 + s] clipped to [0, pi]; a0 and s given by
    (cos, sin); ``ok`` False means s >= pi (any angle)."""
    # a0 - s <= 0  <=>  s >= a0  <=>  cos s <= cos a0
    hi = 1.0 if cs <= c0 else c0 * cs + s0 * ss
    # a0 + s >= pi  <=>  s >= pi - a0  <=>  cos s <= -cos a0
    lo = -1.0 if cs <= -c0 else c0 * cs - s0 * ss
    lo = max(lo, -1.0)
    hi = min(hi, 1.0)
    return (lo if ok else -1.0), (hi if ok else 1.0)


@njit(cache=True, error_model="numpy")
def _small_base(k, use_pow):
    """The x below which :func:`_power` takes x as 0 (0 for pow): there x^(2^t), t the top bit
    of k and a factor of x^k, is below 1e-150, far below anything a float32 kernel shows (they
    flush x^k below 1e-18 to 0), and at or above it no partial product of the squarings is
    below 1e-300: none is subnormal (a float64 below 2.2e-308), which would cost a slow path
    on every vector instruction that made one (x^1024 of x = 0.49 is 1e-317)."""
    if use_pow or k <= 0:
        return 0.0
    top = 0
    while (k >> (top + 1)) != 0:
        top += 1
    return 1e-150 ** (0.5 ** top)


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _power(x, n, k, use_pow, small):
    """max(x, 0)^n with 0^0 = 1, as the model has it (x clamped to 1): ``x ** n`` when
    ``use_pow``, else by repeated squaring with k = n as a whole number up to
    MAX_SQUARING_EXPONENT (float64: relative rounding ~2·n·1e-16, far below the float32
    kernels'), an x below ``small`` (:func:`_small_base`) taken as 0. Straight-line, so a loop
    of it vectorises."""
    xc = min(x, 1.0) if x >= small else 0.0
    if use_pow:
        p = xc ** n
    else:
        p = 1.0
        base = xc
        for bit in range(_SQUARING_BITS):
            if (k >> bit) & 1:
                p = p * base
            base = base * base if (k >> (bit + 1)) != 0 else base
    p = p if x > 0.0 else 0.0
    return p if n != 0.0 else 1.0


def classify_faces(faces, counts, world, normals, lights, material, view, tau, scratch,
                   choice) -> None:
    """Pick flat, Gouraud or Phong for every face that reaches the raster (counts[f] > 0).

    The arithmetic is float64 on purpose (a bound, not a pixel value; see the module doc).

    Args:
        faces: (F, 3) int32.  counts: (F,) from the setup's first pass (0: not drawn).
        world: (V, 3) float32 positions (relative to the shading origin the lights and view
            were packed for).  normals: (V, 3) float32 unit world normals.
        lights, material, view: packed reflection-model inputs (see reflection.py).
        tau: the tolerance, in intensity units (full intensity = 1).
        scratch: CLASSIFY_SCRATCH_SHAPE, (FACE_GROUPS, CLASSIFY_ROWS * CLASSIFY_BLOCK),
            float64 work space (:func:`classify_scratch`).
    Outputs:
        choice: (F,) int8 CHOSE_FLAT / CHOSE_GOURAUD / CHOSE_PHONG (0 for faces not drawn).

    Faces go to the threads in blocks they claim as they go, as in setup. A block's drawn faces
    are gathered into the columns of its group's scratch, and each quantity of the bound is
    then computed for all of them in one loop (per light for the light's terms).
    """
    ks = np.float64(material[2])  # a specular term: ks times a specular colour
    glossy = bool(np.any(ks * np.asarray(material[7:10], np.float64) != 0.0))
    run_claiming(_classify_part_glossy if glossy else _classify_part_matte, faces, counts,
                 world, normals, lights, material, view, tau, scratch, choice)


@njit(cache=True, error_model="numpy")
def count_choices(choice, out) -> None:
    """How many faces got each choice: ``out[k]`` = the number of faces with choice[f] == k,
    for k = 0 (not drawn), CHOSE_FLAT, CHOSE_GOURAUD, CHOSE_PHONG. (np.bincount widens the
    int8 choices to int64 first: 0.2 ms a frame for the bunny's 69,451 faces.)

    Args:
        choice: (F,) int8 from :func:`classify_faces`.
    Output:
        out: (4,) int64.
    """
    flat = np.int64(0)
    gouraud = np.int64(0)
    phong = np.int64(0)
    for f in range(np.uint64(choice.shape[0])):  # (unsigned: see parallel.share)
        c = choice[f]
        flat += c == CHOSE_FLAT
        gouraud += c == CHOSE_GOURAUD
        phong += c == CHOSE_PHONG
    out[0] = choice.shape[0] - flat - gouraud - phong
    out[CHOSE_FLAT] = flat
    out[CHOSE_GOURAUD] = gouraud
    out[CHOSE_PHONG] = phong


# Two kernels, one for materials with a specular term and one without, chosen in Python so
# that a render compiles only the one it needs: with ``glossy`` a value known only at run time
# the vectorised light loop computed the specular terms for a matte material too, as selects
# (the matte bunny's classifier 0.87x without them, bench/NOTES.md).
@njit(**KERNEL_OPTIONS)
def _classify_part_glossy(part, parts, next_block, faces, counts, world, normals, lights,
                          material, view, tau, scratch, choice):
    """:func:`classify_faces` for part ``part`` of ``parts``, a material with a specular term:
    the face blocks it claims from ``next_block`` ((1,) int64, 0 on entry;
    :func:`rasterkern.parallel.take_next`), with scratch copy ``part`` (at most FACE_GROUPS
    parts take blocks)."""
    nf = faces.shape[0]
    use_pow = np.float64(material[13]) < 0.0
    dealt = min(parts, FACE_GROUPS)
    if part >= dealt:  # (more parts than scratch copies: this one takes no blocks)
        return
    s = scratch[part]
    n_blocks = (nf + CLASSIFY_BLOCK - 1) // CLASSIFY_BLOCK
    while True:
        blk = take_next(next_block)
        if blk >= n_blocks:
            break
        k = _gather_block(blk, faces, counts, world, normals, s, choice)
        if k == 0:
            continue
        if use_pow:
            _classify_block_pow(s, k, lights, material, view, tau, choice)
        else:
            _classify_block_whole(s, k, lights, material, view, tau, choice)


@njit(**KERNEL_OPTIONS)
def _classify_part_matte(part, parts, next_block, faces, counts, world, normals, lights,
                         material, view, tau, scratch, choice):
    """:func:`classify_faces` for part ``part`` of ``parts``, a material without a specular
    term (see :func:`_classify_part_glossy`)."""
    nf = faces.shape[0]
    dealt = min(parts, FACE_GROUPS)
    if part >= dealt:
        return
    s = scratch[part]
    n_blocks = (nf + CLASSIFY_BLOCK - 1) // CLASSIFY_BLOCK
    while True:
        blk = take_next(next_block)
        if blk >= n_blocks:
            break
        k = _gather_block(blk, faces, counts, world, normals, s, choice)
        if k != 0:
            _classify_block_matte(s, k, lights, material, view, tau, choice)


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _gather_block(blk, faces, counts, world, normals, s, choice):
    """Gather the drawn faces of face block ``blk`` into the columns of the scratch ``s``
    (corners, vertex normals, face index), set the choice of the others to 0, and return how
    many were gathered (int64)."""
    f0 = blk * CLASSIFY_BLOCK
    f1 = min(faces.shape[0], f0 + CLASSIFY_BLOCK)
    # the gather counts with unsigned indices (vertex indices are validated non-negative): a
    # signed index is tested for a negative value at every access, which made the gather 40 %
    # slower (bench/NOTES.md)
    k = np.uint64(0)
    for f in range(np.uint64(f0), np.uint64(f1)):
        choice[f] = 0
        if counts[f] == 0:
            continue
        for v in range(3):
            p = np.uint64(faces[f, v])
            for ax in range(3):
                s[np.uint64((_S_POS + 3 * v + ax) * _B) + k] = world[p, ax]
                s[np.uint64((_S_NRM + 3 * v + ax) * _B) + k] = normals[p, ax]
        s[np.uint64(_S_FACE * _B) + k] = f
        k += np.uint64(1)
    # (np.int64: a k typed from its literal start would compile the block twice)
    return np.int64(k)


# The block's work is a call, not inlined into the kernel's loop: a call per 64 faces costs
# nothing, and inlined (into the parallel loop the kernel then was) Numba's parallel-loop passes
# over the whole bound took most of the kernel's compile time (bench/NOTES.md). One compiled
# copy per way of raising to the power n, and one without the specular terms.
@njit(cache=True, error_model="numpy")
def _classify_block_pow(s, k, lights, material, view, tau, choice):
    _classify_block(s, k, lights, material, view, tau, True, True, choice)


@njit(cache=True, error_model="numpy")
def _classify_block_whole(s, k, lights, material, view, tau, choice):
    _classify_block(s, k, lights, material, view, tau, True, False, choice)


@njit(cache=True, error_model="numpy")
def _classify_block_matte(s, k, lights, material, view, tau, choice):
    _classify_block(s, k, lights, material, view, tau, False, False, choice)


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _classify_block(s, k, lights, material, view, tau, glossy, use_pow, choice):
    """The choice for the k faces gathered in the columns of ``s`` (see classify_faces);
    ``glossy``: the material has a specular term, ``use_pow``: n is not a whole number up to
    MAX_SQUARING_EXPONENT (constants in each caller)."""
    kd = np.float64(material[1])
    ks = np.float64(material[2])
    n_exp = np.float64(material[3])
    n_whole = np.int64(max(np.float64(material[13]), 0.0))
    small = _small_base(n_whole, use_pow)
    kdc_r = kd * np.float64(material[4])
    kdc_g = kd * np.float64(material[5])
    kdc_b = kd * np.float64(material[6])
    kss_r = ks * np.float64(material[7])
    kss_g = ks * np.float64(material[8])
    kss_b = ks * np.float64(material[9])
    ambient = max(abs(np.float64(material[10])), max(abs(np.float64(material[11])),
                                                     abs(np.float64(material[12]))))
    ortho = view[3] != 0.0
    ovx, ovy, ovz, _, _ = _unit(np.float64(view[0]), np.float64(view[1]), np.float64(view[2]))
    ex = np.float64(view[0])
    ey = np.float64(view[1])
    ez = np.float64(view[2])
    # the bound's loops run over kp >= k columns, a multiple of _PAD (columns k.. hold copies
    # of face 0, whose results nothing reads): their vector bodies then cover every face, and
    # the scalar remainders, slower a face, do not run
    kp = padded_end(0, k, _B, _PAD)
    for j in range(k, kp):
        for row in range(_S_POS, _S_NRM + 9):
            s[row * _B + j] = s[row * _B]
    _block_geometry(s, kp, ortho, ovx, ovy, ovz, ex, ey, ez)
    for i in range(lights.shape[0]):
        point = lights[i, 0] == 0.0
        dlx, dly, dlz, _, _ = _unit(np.float64(lights[i, 1]), np.float64(lights[i, 2]),
                                    np.float64(lights[i, 3]))
        _block_light(s, kp, i == 0, point, np.float64(lights[i, 1]), np.float64(lights[i, 2]),
                     np.float64(lights[i, 3]), dlx, dly, dlz, np.float64(lights[i, 4]),
                     np.float64(lights[i, 5]), np.float64(lights[i, 6]), glossy, n_exp,
                     n_whole, use_pow, small, kdc_r, kdc_g, kdc_b, kss_r, kss_g, kss_b)
    if lights.shape[0] == 0:
        for j in range(k):
            for c in range(16):
                s[(_S_ACC + c) * _B + j] = 0.0
    for j in range(k):
        f = np.int64(s[_S_FACE * _B + j])
        lo_r = s[(_S_ACC + 0) * _B + j]
        lo_g = s[(_S_ACC + 1) * _B + j]
        lo_b = s[(_S_ACC + 2) * _B + j]
        hi_r = s[(_S_ACC + 3) * _B + j]
        hi_g = s[(_S_ACC + 4) * _B + j]
        hi_b = s[(_S_ACC + 5) * _B + j]
        flo_r = s[(_S_ACC + 6) * _B + j]
        flo_g = s[(_S_ACC + 7) * _B + j]
        flo_b = s[(_S_ACC + 8) * _B + j]
        fhi_r = s[(_S_ACC + 9) * _B + j]
        fhi_g = s[(_S_ACC + 10) * _B + j]
        fhi_b = s[(_S_ACC + 11) * _B + j]
        # flat: its value against every value Phong can take
        flat_r = max(fhi_r - lo_r, hi_r - flo_r)
        flat_g = max(fhi_g - lo_g, hi_g - flo_g)
        flat_b = max(fhi_b - lo_b, hi_b - flo_b)
        top = ambient + max(max(hi_r, fhi_r), max(max(hi_g, fhi_g), max(hi_b, fhi_b)))
        limit = tau - (2.0 * FLOAT32_ALLOWANCE * max(1.0, top)
                       + POW_ALLOWANCE * n_exp * s[(_S_ACC + 15) * _B + j])
        gour = max(s[(_S_ACC + 12) * _B + j], max(s[(_S_ACC + 13) * _B + j], s[(_S_ACC + 14) * _B + j]))
        # selects, not branches: the choice changes from face to face unpredictably
        c = np.int8(CHOSE_GOURAUD) if gour < limit else np.int8(CHOSE_PHONG)
        c = np.int8(CHOSE_FLAT) if max(flat_r, max(flat_g, flat_b)) < limit else c
        choice[f] = np.int8(CHOSE_PHONG) if s[_S_BAD * _B + j] != 0.0 else c


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _block_geometry(s, k, ortho, ovx, ovy, ovz, ex, ey, ez):
    """The light-free part of the bound for the block's k faces: centroid, radius, face normal
    and view direction (and the side seen), the normals' cone and the spreads it gives."""
    for j in range(k):
        ax = s[(_S_POS + 0) * _B + j]
        ay = s[(_S_POS + 1) * _B + j]
        az = s[(_S_POS + 2) * _B + j]
        bx = s[(_S_POS + 3) * _B + j]
        by = s[(_S_POS + 4) * _B + j]
        bz = s[(_S_POS + 5) * _B + j]
        qx = s[(_S_POS + 6) * _B + j]
        qy = s[(_S_POS + 7) * _B + j]
        qz = s[(_S_POS + 8) * _B + j]
        cx = (ax + bx + qx) * _THIRD
        cy = (ay + by + qy) * _THIRD
        cz = (az + bz + qz) * _THIRD
        r = math.sqrt(max(_sq(ax - cx) + _sq(ay - cy) + _sq(az - cz),
                          max(_sq(bx - cx) + _sq(by - cy) + _sq(bz - cz),
                              _sq(qx - cx) + _sq(qy - cy) + _sq(qz - cz))))
        fx, fy, fz, flen, _ = _unit((by - ay) * (qz - az) - (bz - az) * (qy - ay),
                                    (bz - az) * (qx - ax) - (bx - ax) * (qz - az),
                                    (bx - ax) * (qy - ay) - (by - ay) * (qx - ax))
        # the view direction at the centroid, its spread over the triangle, the side seen
        if ortho:
            vx = ovx
            vy = ovy
            vz = ovz
            cos_e = 1.0
            sin_e = 0.0
            eye_clear = True
        else:
            vx, vy, vz, dist_eye, inv_eye = _unit(ex - cx, ey - cy, ez - cz)
            eye_clear = dist_eye > r
            sin_e = r * inv_eye
            cos_e = math.sqrt(max(1.0 - sin_e * sin_e, 0.0))
        fv = fx * vx + fy * vy + fz * vz
        sign = -1.0 if fv < 0.0 else 1.0
        fx = sign * fx
        fy = sign * fy
        fz = sign * fz
        nax = sign * s[(_S_NRM + 0) * _B + j]
        nay = sign * s[(_S_NRM + 1) * _B + j]
        naz = sign * s[(_S_NRM + 2) * _B + j]
        nbx = sign * s[(_S_NRM + 3) * _B + j]
        nby = sign * s[(_S_NRM + 4) * _B + j]
        nbz = sign * s[(_S_NRM + 5) * _B + j]
        ncx = sign * s[(_S_NRM + 6) * _B + j]
        ncy = sign * s[(_S_NRM + 7) * _B + j]
        ncz = sign * s[(_S_NRM + 8) * _B + j]
        # the cone of the vertex normals (Phong's and Gouraud's normals): axis m, cos of the
        # half-angle cos_n; |M| >= cos_n for every interpolated M
        gx = (nax + nbx + ncx) * _THIRD
        gy = (nay + nby + ncy) * _THIRD
        gz = (naz + nbz + ncz) * _THIRD
        mx, my, mz, mlen, _ = _unit(gx, gy, gz)
        cos_n = min(mx * nax + my * nay + mz * naz,
                    min(mx * nbx + my * nby + mz * nbz, mx * ncx + my * ncy + mz * ncz))
        sin_n = math.sqrt(max(1.0 - cos_n * cos_n, 0.0))
        # the vertex normals' largest distance from their mean: sum_i mu_i |n_i - M|² is at
        # most its square for any weights
        spread_n = math.sqrt(max(_sq(nax - gx) + _sq(nay - gy) + _sq(naz - gz),
                                 max(_sq(nbx - gx) + _sq(nby - gy) + _sq(nbz - gz),
                                     _sq(ncx - gx) + _sq(ncy - gy) + _sq(ncz - gz))))
        # |N·h| for h in the triangle's plane: N is within theta_n + angle(m, f) of f
        c_mf = min(max(mx * fx + my * fy + mz * fz, -1.0), 1.0)
        c_t, s_t, ok_t = _add_angles(cos_n, sin_n, c_mf, math.sqrt(max(1.0 - c_mf * c_mf, 0.0)))
        # R turns by twice the normal's angle: 2 theta_n + theta_eye, the light-free part of
        # the R·V spread
        c2n, s2n, ok2n = _add_angles(cos_n, sin_n, cos_n, sin_n)
        c_ne, s_ne, ok_ne = _add_angles(c2n, s2n, cos_e, sin_e)
        # not covered: a degenerate face, the eye within its ball, a face seen edge-on, normals
        # with no mean direction or 90 degrees or more from it
        bad = ((flen == 0.0) | (not eye_clear) | (abs(fv) < _EDGE_ON) | (mlen == 0.0)
               | (cos_n <= 0.0))
        s[(_S_C + 0) * _B + j] = cx
        s[(_S_C + 1) * _B + j] = cy
        s[(_S_C + 2) * _B + j] = cz
        s[_S_R * _B + j] = r
        s[(_S_F + 0) * _B + j] = fx
        s[(_S_F + 1) * _B + j] = fy
        s[(_S_F + 2) * _B + j] = fz
        s[(_S_V + 0) * _B + j] = vx
        s[(_S_V + 1) * _B + j] = vy
        s[(_S_V + 2) * _B + j] = vz
        s[(_S_NRM + 0) * _B + j] = nax
        s[(_S_NRM + 1) * _B + j] = nay
        s[(_S_NRM + 2) * _B + j] = naz
        s[(_S_NRM + 3) * _B + j] = nbx
        s[(_S_NRM + 4) * _B + j] = nby
        s[(_S_NRM + 5) * _B + j] = nbz
        s[(_S_NRM + 6) * _B + j] = ncx
        s[(_S_NRM + 7) * _B + j] = ncy
        s[(_S_NRM + 8) * _B + j] = ncz
        s[(_S_M + 0) * _B + j] = mx
        s[(_S_M + 1) * _B + j] = my
        s[(_S_M + 2) * _B + j] = mz
        s[_S_COS_N * _B + j] = cos_n
        s[_S_SIN_N * _B + j] = sin_n
        s[_S_INV_COS_N * _B + j] = 1.0 / cos_n if cos_n > 0.0 else 0.0
        s[_S_SPREAD_N * _B + j] = spread_n
        s[_S_TILT * _B + j] = s_t if (ok_t and c_t >= 0.0) else 1.0
        s[_S_C_NE * _B + j] = c_ne
        s[_S_S_NE * _B + j] = s_ne
        s[_S_OK_NE * _B + j] = 1.0 if (ok_ne and ok2n) else 0.0
        s[_S_BAD * _B + j] = 1.0 if bad else 0.0


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _add_to(s, row, j, first, value):
    """Row ``row`` of the scratch, column j: set to ``value`` (``first``) or add it."""
    i = row * _B + j
    s[i] = value if first else s[i] + value


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _block_light(s, k, first, point, px, py, pz, dlx, dly, dlz, ir, ig, ib, glossy, n_exp,
                 n_whole, use_pow, small, kdc_r, kdc_g, kdc_b, kss_r, kss_g, kss_b):
    """One light's terms of the bound for the block's k faces, added to the sums in
    s[_S_ACC:] (set, for the ``first`` light). ``point``: a point light at (px, py, pz); else
    directional, towards the unit (dlx, dly, dlz). ir, ig, ib: its intensity."""
    for j in range(k):
        cx = s[(_S_C + 0) * _B + j]
        cy = s[(_S_C + 1) * _B + j]
        cz = s[(_S_C + 2) * _B + j]
        r = s[_S_R * _B + j]
        if point:
            lx, ly, lz, dist, inv_dist = _unit(px - cx, py - cy, pz - cz)
            near_light = dist <= r * (1.0 + 1e-9)
            sin_l = r * inv_dist
            cos_l = math.sqrt(max(1.0 - sin_l * sin_l, 0.0))
            chord_l = math.sqrt(max(2.0 * (1.0 - cos_l), 0.0))  # |L(p) - L(c)| <= 2 sin(theta_l/2)
        else:
            lx = dlx
            ly = dly
            lz = dlz
            dist = 0.0
            near_light = False
            sin_l = 0.0
            cos_l = 1.0
            chord_l = 0.0
        mx = s[(_S_M + 0) * _B + j]
        my = s[(_S_M + 1) * _B + j]
        mz = s[(_S_M + 2) * _B + j]
        cos_n = s[_S_COS_N * _B + j]
        sin_n = s[_S_SIN_N * _B + j]
        inv_cos_n = s[_S_INV_COS_N * _B + j]
        fx = s[(_S_F + 0) * _B + j]
        fy = s[(_S_F + 1) * _B + j]
        fz = s[(_S_F + 2) * _B + j]
        vx = s[(_S_V + 0) * _B + j]
        vy = s[(_S_V + 1) * _B + j]
        vz = s[(_S_V + 2) * _B + j]
        # N·L over the triangle: (A) the cone, angle(m, L(c)) +- (theta_n + theta_l) ...
        c_ml = mx * lx + my * ly + mz * lz
        s_ml = math.sqrt(max(1.0 - c_ml * c_ml, 0.0))
        c_sp, s_sp, ok_sp = _add_angles(cos_n, sin_n, cos_l, sin_l)
        nl_lo, nl_hi = _cos_bracket(c_ml, s_ml, c_sp, s_sp, ok_sp)
        # ... (B) Phong's M·L(c) lies between the vertex values n_i·L(c), |M| in
        # [cos_n, 1], and L(p) within chord_l of L(c); Gouraud's n_i·L(p_i) lie in it too
        d_a = s[(_S_NRM + 0) * _B + j] * lx + s[(_S_NRM + 1) * _B + j] * ly + s[(_S_NRM + 2) * _B + j] * lz
        d_b = s[(_S_NRM + 3) * _B + j] * lx + s[(_S_NRM + 4) * _B + j] * ly + s[(_S_NRM + 5) * _B + j] * lz
        d_c = s[(_S_NRM + 6) * _B + j] * lx + s[(_S_NRM + 7) * _B + j] * ly + s[(_S_NRM + 8) * _B + j] * lz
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
        fs_lo = 0.0
        fs_hi = 0.0
        # flat's own value: face normal, centroid (unlit, lit, or either near MIN_NL)
        d_f = fx * lx + fy * ly + fz * lz
        if glossy:
            rx = 2.0 * c_ml * mx - lx
            ry = 2.0 * c_ml * my - ly
            rz = 2.0 * c_ml * mz - lz
            c_rv = min(max(rx * vx + ry * vy + rz * vz, -1.0), 1.0)
            s_rv = math.sqrt(max(1.0 - c_rv * c_rv, 0.0))
            c_sp, s_sp, ok_sp = _add_angles(s[_S_C_NE * _B + j], s[_S_S_NE * _B + j], cos_l, sin_l)
            rv_lo, rv_hi = _cos_bracket(c_rv, s_rv, c_sp, s_sp,
                                        ok_sp and s[_S_OK_NE * _B + j] != 0.0)
            p_hi = _power(rv_hi, n_exp, n_whole, use_pow, small)
            p_lo = _power(rv_lo, n_exp, n_whole, use_pow, small)
            s_hi = p_hi if nl_hi > 0.0 else 0.0
            s_lo = p_lo if (nl_hi > 0.0 and lit_everywhere) else 0.0
            rfv = 2.0 * d_f * (fx * vx + fy * vy + fz * vz) - (lx * vx + ly * vy + lz * vz)
            p_f = _power(rfv, n_exp, n_whole, use_pow, small)
            fs_hi = p_f if d_f > 0.0 else 0.0
            fs_lo = fs_hi if d_f > _LIT else 0.0
        fd_lo = d_f if d_f > _LIT else 0.0
        fd_hi = max(d_f, 0.0)
        # Gouraud against Phong, diffuse (see the module doc): the interpolated vertex
        # values against N·L at the pixel -- the renormalisation |N·L|(1 - |M|), for a
        # point light the interpolation of L along the triangle and the product of the two
        # spreads -- plus, where a vertex may be unlit, how far below 0 its N·L can be (the
        # clamp); or the bracket, if smaller
        nl_abs = max(abs(nl_lo), abs(nl_hi))
        lin = nl_abs * (1.0 - cos_n)
        if point:
            # M·D²(x/|x|)[h, h] = (-2 t M·h + M·u (3t² - 1)) / |x|² for unit h in the
            # triangle's plane, u = L at a point of it, t = u·h, t² <= 1 - (f·u)²
            fu = max(abs(d_f) - chord_l, 0.0)
            t_max = math.sqrt(max(1.0 - fu * fu, 0.0))
            curv = nl_abs * max(1.0, 2.0 - 3.0 * fu * fu) + 2.0 * t_max * s[_S_TILT * _B + j]
            lin += (0.5 * curv * r * r / ((dist - r) * (dist - r))
                    + s[_S_SPREAD_N * _B + j] * chord_l)
        lin += 0.0 if lit_everywhere else max(chord_l - lo_v, 0.0) + 2.0 * _MIN_NL
        diff_err = min(lin, d_hi - d_lo)
        spec_range = s_hi - s_lo
        _add_to(s, _S_ACC + 0, j, first, ir * (kdc_r * d_lo + kss_r * s_lo))
        _add_to(s, _S_ACC + 1, j, first, ig * (kdc_g * d_lo + kss_g * s_lo))
        _add_to(s, _S_ACC + 2, j, first, ib * (kdc_b * d_lo + kss_b * s_lo))
        _add_to(s, _S_ACC + 3, j, first, ir * (kdc_r * d_hi + kss_r * s_hi))
        _add_to(s, _S_ACC + 4, j, first, ig * (kdc_g * d_hi + kss_g * s_hi))
        _add_to(s, _S_ACC + 5, j, first, ib * (kdc_b * d_hi + kss_b * s_hi))
        _add_to(s, _S_ACC + 6, j, first, ir * (kdc_r * fd_lo + kss_r * fs_lo))
        _add_to(s, _S_ACC + 7, j, first, ig * (kdc_g * fd_lo + kss_g * fs_lo))
        _add_to(s, _S_ACC + 8, j, first, ib * (kdc_b * fd_lo + kss_b * fs_lo))
        _add_to(s, _S_ACC + 9, j, first, ir * (kdc_r * fd_hi + kss_r * fs_hi))
        _add_to(s, _S_ACC + 10, j, first, ig * (kdc_g * fd_hi + kss_g * fs_hi))
        _add_to(s, _S_ACC + 11, j, first, ib * (kdc_b * fd_hi + kss_b * fs_hi))
        _add_to(s, _S_ACC + 12, j, first, ir * (kdc_r * diff_err + kss_r * spec_range))
        _add_to(s, _S_ACC + 13, j, first, ig * (kdc_g * diff_err + kss_g * spec_range))
        _add_to(s, _S_ACC + 14, j, first, ib * (kdc_b * diff_err + kss_b * spec_range))
        _add_to(s, _S_ACC + 15, j, first,
                max(ir * kss_r, max(ig * kss_g, ib * kss_b)) * max(s_hi, fs_hi))
        if near_light:
            s[_S_BAD * _B + j] = 1.0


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
    from .reflection import pack_lights, pack_material, pack_view, shading_origin
    from .render import _as_scene
    from .scene import camera_for, check_shader_mode, default_lights_for, iter_lights
    from .validate import positive_number

    tau = positive_number(tau, "tau")
    sc = _as_scene(scene, camera=camera, lights=lights, material=material, ambient=ambient,
                   shading=shading)
    cam = sc.camera if sc.camera is not None else camera_for(sc.bounds, 640, 480)
    scene_lights = sc.lights if sc.lights is not None else default_lights_for(sc.bounds)
    if lights is not None:
        scene_lights = iter_lights(lights)
    clip_matrix = cam.clip_matrix()
    choices = []
    for index, obj in enumerate(sc.objects):
        mesh = obj.mesh
        mode = ts.MODE_IDS[obj.shading]
        nv, nf = len(mesh.vertices), len(mesh.faces)
        choice = np.zeros(nf, np.int8)
        if mode == ts.AUTO:
            check_shader_mode(obj, obj.name or f"object{index}")
            world = np.empty((nv, 3), np.float32)
            normals = np.empty((nv, 3), np.float32)
            clip = np.empty((nv, 4), np.float64)
            model = obj.transform
            normal_matrix = np.linalg.inv(model[:3, :3]).T.copy()
            # (relative to the object's shading origin, as the renderer's built-in kernels
            # shade: see rasterkern.reflection)
            origin = shading_origin(cam.eye, mesh.world_bounds(model))
            packed_lights = pack_lights(scene_lights, origin)
            view = pack_view(cam, origin)
            # (the kernel also projects to the screen; the classifier needs only the positions,
            # so the screen positions and outcodes go to scratch, with any guard band)
            vertex.transform_vertices(mesh.vertices, mesh.normals, model, normal_matrix,
                                      clip_matrix, cam.width, cam.height, np.ones(2), world,
                                      normals, clip, np.empty((nv, 2)),
                                      np.empty(nv, np.int32), origin=origin)
            # the faces as the renderer draws them (wound the other way under a mirroring
            # transform, which turns their normals the other way)
            classify_faces(obj.drawn_faces, np.ones(nf, np.int32), world, normals, packed_lights,
                           pack_material(obj.material, sc.ambient), view, np.float64(tau),
                           classify_scratch(), choice)
        elif mode != ts.WIREFRAME:
            choice[:] = mode
        choices.append(choice)
    return np.concatenate(choices) if choices else np.zeros(0, np.int8)
