"""Triangle setup: clip, project to the screen, cull, and compute everything the raster kernels
step through — both passes parallel over the faces.

Pass 1 (:func:`count_triangles`) decides, per face, how many screen triangles it becomes: 0 if it
is outside the view volume, back-facing (with culling on), of zero area or too small to cover a
pixel centre (for a triangle whose bounding box holds at most 2 × 2 pixel centres: none of them
inside it, :func:`may_cover`; a wireframe keeps a face whose box holds a row or a column of
pixel centres, whose edges may still draw); 1 if it needs no clipping; the size of its clipped
fan otherwise. A prefix sum of these counts gives each face its slots, so the output keeps
submission order (which the depth test's tie rule relies on) whatever the number of threads.
Setup needs only each block of FACE_BLOCK faces' first slot (:func:`block_offsets`): it numbers
a block's triangles from there as it walks the block's faces in order.

Pass 2 (:func:`setup_triangles`) fills the slots. For each screen triangle it stores its corners
sorted top to bottom, the rows it covers, which of its edges are edges of the mesh (for the
wireframe), its face normal, and one *plane* per interpolated quantity: the value at the
plane's origin and its screen-space gradients d/dx and d/dy. The raster kernels seed each span
from the plane and then step by d/dx pixel by pixel (the incremental form Ps := Ps + Δp). The
origin is the top corner, moved into the image rectangle [0, W] × [0, H] if it lies outside
(a clipped or guard-band corner can be thousands of pixels away: seeded from there, a span's
value would be the difference of terms that large, with their float32 rounding).

Interpolated quantities (slot: meaning):
    0: depth key — 1/w for a perspective camera (larger is nearer), −(z_ndc + 1) =
       −2(d − near)/(far − near) for orthographic (0 at the near plane, −2 at the far): both
       affine in screen space. The orthographic key is summed in float64 before it is stored,
       so it keeps float32's relative precision in d − near; −z_ndc itself, within 2⁻²⁴ of −1
       near the camera, resolved depth only to ~6e-8·(far − near) (far = 1e9: nothing).
    1: q — 1/w for perspective-correct interpolation, 1 for affine (screen-linear); for a
       wireframe triangle instead the largest depth key of its corners (no gradient), the
       nearest its lines may be drawn.
    2..: attribute·q per shading mode: flat — colour (constant, no gradient);
       gouraud — intensity RGB; phong — normal xyz, then position xyz (relative to the
       shading origin, see rasterkern.reflection) where it is interpolated (see
       :func:`positions_interpolated`).
The raster kernels recover an attribute as (attribute·q) / q.

Phong's world position is where the model is evaluated. Perspective-correct interpolation gives
the point of the triangle seen through the pixel centre, which is also the point at the
pixel's depth along its ray: the raster's row shading finds it from the depth buffer instead
(:func:`rasterkern.raster.pack_unprojection`), so a Phong triangle has no position planes to
set up or step. Affine interpolation, whose screen-linear positions lie off that ray, and an
orthographic camera (see :func:`positions_interpolated`) interpolate them.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit
from numba.extending import register_jitable

from .clip import FAR, GUARD, LEFT, NEAR, RIGHT, BOTTOM, TOP, clip_scratch, clip_triangle
from .parallel import KERNEL_OPTIONS, run_claiming, share, take_block, take_next
from .prefetch import prefetch
from .reflection import (ROW_PAD, ROW_SCRATCH_ROWS, padded_end, row_scratch, shade,
                         shade_rows, view_vector)

WIREFRAME = 0
FLAT = 1
GOURAUD = 2
PHONG = 3
AUTO = 4  # per triangle: flat, Gouraud or Phong, chosen by rasterkern.auto.classify_faces
MODE_IDS = {"wireframe": WIREFRAME, "flat": FLAT, "gouraud": GOURAUD, "phong": PHONG, "auto": AUTO}
# Interpolated slots per mode: key, q, then the attribute (Phong's and auto's last three, the
# world position, only where positions_interpolated).
PLANE_SLOTS = {WIREFRAME: 5, FLAT: 5, GOURAUD: 5, PHONG: 8, AUTO: 8}


def positions_interpolated(ortho: bool, perspective_interp: bool) -> bool:
    """Whether Phong's world positions are interpolated (planes 5..7, stored in the raster's
    G-buffer) rather than found from the depth of each pixel: for affine interpolation, and
    for an orthographic camera, whose depth key −(z_ndc + 1) has the relative precision of a
    float32 in the distance from the near plane, not in the distance from the eye (a position
    found from −z_ndc was off by 1e-5 of the depth range; a perspective camera's 1/w has the
    same relative precision at every distance).
    That is exactly where q is not 1/w (see the module doc)."""
    return ortho or not perspective_interp


def plane_slots(mode: int, ortho: bool, perspective_interp: bool) -> int:
    """The plane slots a triangle of ``mode`` needs (PLANE_SLOTS, less the three position
    planes where Phong's positions are not interpolated)."""
    slots = PLANE_SLOTS[mode]
    if mode in (PHONG, AUTO) and not positions_interpolated(ortho, perspective_interp):
        slots -= 3
    return slots

# Per-triangle flag bits.
EDGE01 = 1   # sorted corners 0-1 lie on a mesh edge
EDGE12 = 2
EDGE20 = 4
BACK = 8     # the triangle is back-facing (its normals were flipped)
MODE_SHIFT = 4  # bits 4..6: the triangle's own shading algorithm (FLAT, GOURAUD or PHONG)
# Phong: the three vertex normals are none of them near zero (|n|² >= _MIN_AGREE_NORMAL2) and no
# two more than 90° apart (n_i·n_j >= 0). Every normal interpolated between them — a convex
# combination Σ b_i n_i, perspective-correct or not, clipped or not — then has
# |N|² = Σ b_i b_j (n_i·n_j) >= Σ b_i² |n_i|² >= _MIN_AGREE_NORMAL2 / 3, far above the raster's
# no-direction threshold (1e-12), so the raster skips its per-pixel length test there.
NORMALS_AGREE = 128
_MIN_AGREE_NORMAL2 = 1e-4

# A sliver is a triangle whose longest edge L and doubled area 2A have L² > _SLIVER_ASPECT·2A,
# i.e. thinner than L/2**18. Its plane gradients are ~(value change across it)/thickness, and
# their float32 rounding times offsets along its length swamps the interpolated values (depth
# keys off by orders of magnitude were seen). A sliver's interpolants therefore vary along its
# longest edge only: they stay between that edge's end values, off by at most the variation
# across the (sub-pixel) thickness.
_SLIVER_ASPECT = 2.0**18
# A triangle with a plane value or gradient beyond this is dropped rather than rasterised: the
# raster's float32 arithmetic could overflow (the validated scene ranges never come close).
_MAX_PLANE = 1e30
# Setup hands faces to threads in blocks of FACE_BLOCK, each part claiming the next block as it
# finishes one (at most FACE_GROUPS parts, one scratch copy each), so the threads share the
# work however it is spread over the mesh: a plain contiguous split of the faces left one of
# two threads ~84% of the bunny's work (its front faces cluster in face order); blocks dealt
# round-robin balanced that, but not a thread that started late. 256 faces a block, not 64:
# flat's setup 0.81-0.83x on the bunny (its model evaluated for a block's faces at once) and
# every mode's faster on the 1.3M sphere (bench/NOTES.md). (The auto classifier has its own
# blocks, CLASSIFY_BLOCK.)
FACE_BLOCK = 256
FACE_GROUPS = 64
# Setup's scratch rows per copy: the row shading's (rasterkern.reflection.row_scratch) and one
# for the slots of the block's flat faces.
SETUP_SCRATCH_ROWS = ROW_SCRATCH_ROWS + 1
# Pass 1 hands out faces in blocks of this many (claimed by the parts as they go).
COUNT_BLOCK = 2048
# How many faces ahead the per-face passes ask for the vertices' data (see rasterkern.prefetch).
VERTEX_PREFETCH = 8
_AHEAD = np.uint64(VERTEX_PREFETCH)  # (for the unsigned face counters)
# A face with a vertex of these codes (and not wholly outside one plane) is clipped.
NEEDS_CLIPPING = NEAR | GUARD
# Pass 1 and setup each have two kernels: one that clips the faces whose vertex codes have a
# NEEDS_CLIPPING bit, and one for a mesh where no vertex has (the transform returns the codes'
# union), which holds no clipping at all. A scene that needs no clipping (a framed mesh, the
# built-in scene) then never compiles it: ~40 % of these passes' compile time.


@njit(cache=True, error_model="numpy", inline="always")
def _ceil_int(v):
    """ceil(v) as an int without a libm call."""
    i = int(v)
    if v > i:
        i += 1
    return i


@njit(cache=True, error_model="numpy", inline="always")
def _to_screen(c, width, height):
    inv = 1.0 / c[3]
    return (c[0] * inv + 1.0) * 0.5 * width, (1.0 - c[1] * inv) * 0.5 * height


# How far outside a screen triangle (pixels) a pixel centre may lie and still be drawn: the
# raster's float64 edge walk (row_span) finds each row's x_left, x_right with a few roundings
# of values below 2**20 (every unclipped corner lies within the guard band), so off by under
# 1e-9 pixels. Pass 1 tests pixel centres against triangles with this much slack (may_cover).
COVER_SLACK = 1e-6
# A pixel centre within EDGE_TIE pixels of an edge (at its row's centre) counts as lying on it,
# so the fill rule's ties hold where the edge's x rounds: on a slanted edge through a centre
# (corners on a pixel lattice), x0 + (y - y0)·(dx/dy) with the slope rounded lands a few float64
# ulps either side of the centre, and a plain ceil(x - 1/2) then gave it to the triangle on the
# wrong side. Far above those roundings (under 1e-9, see COVER_SLACK), far below COVER_SLACK.
EDGE_TIE = 1e-8


@njit(cache=True, error_model="numpy", inline="always")
def _centre_box(x0, y0, x1, y1, x2, y2, width, height):
    """The pixel centres, within the image, that the screen bounding box holds: rows
    [r0, r1) exactly as the raster walks them, columns [c0, c1) with COVER_SLACK to spare on
    either side. Empty (c0 >= c1 or r0 >= r1): no pixel of the surface can be drawn (a
    wireframe's lines still may be, see count_triangles)."""
    xmin = min(x0, min(x1, x2))
    xmax = max(x0, max(x1, x2))
    ymin = min(y0, min(y1, y2))
    ymax = max(y0, max(y1, y2))
    c0 = max(_ceil_int(xmin - 0.5 - COVER_SLACK), 0)
    c1 = min(_ceil_int(xmax - 0.5 + COVER_SLACK), width)
    r0 = max(_ceil_int(ymin - 0.5), 0)
    r1 = min(_ceil_int(ymax - 0.5), height)
    return c0, c1, r0, r1


@njit(cache=True, error_model="numpy", inline="always")
def plane_origin(x0, y0, width, height):
    """Where a triangle's planes are given their value: its top corner (x0, y0), or the
    nearest point of the image rectangle [0, W] × [0, H] to it (see the module doc); found
    again from the corner by the raster kernels, the same float64 arithmetic."""
    return min(max(x0, 0.0), np.float64(width)), min(max(y0, 0.0), np.float64(height))


@njit(cache=True, error_model="numpy", inline="always")
def inverse_slope(xa, ya, xb, yb):
    """dx/dy of the edge from its upper end (xa, ya) to (xb, yb); 0 for a horizontal edge
    (which no scanline centre ever uses). Computed from the endpoints alone, so the two
    triangles sharing an edge get the very same value."""
    if yb > ya:
        return (xb - xa) / (yb - ya)
    return 0.0


@njit(cache=True, error_model="numpy", inline="always")
def edge_slopes(x0, y0, x1, y1, x2, y2):
    """The scanline walk's edges of a triangle whose corners are sorted top to bottom
    (y0 <= y1 <= y2, pixels): inverse slopes of the long edge 0-2 and the short edges 0-1
    and 1-2, and whether the long edge is the left one."""
    s02 = inverse_slope(x0, y0, x2, y2)
    s01 = inverse_slope(x0, y0, x1, y1)
    s12 = inverse_slope(x1, y1, x2, y2)
    return s02, s01, s12, x0 + (y1 - y0) * s02 < x1


@njit(cache=True, error_model="numpy", inline="always")
def row_span(row, x0, y0, x1, y1, s02, s01, s12, long_left, width):
    """The pixels [xs, xe) of scanline ``row`` (its centre at y = row + 0.5) inside the
    triangle of :func:`edge_slopes`: those whose centre x + 0.5 lies in [x_left, x_right)
    (the top-left rule along x; a centre within EDGE_TIE of an edge counts as on it), clipped
    to [0, width); empty when xs >= xe. The raster's
    fill calls it for every row of every triangle."""
    yc = row + 0.5
    xlong = x0 + (yc - y0) * s02
    if yc < y1:
        xshort = x0 + (yc - y0) * s01
    else:
        xshort = x1 + (yc - y1) * s12
    # (ceil(x - 1/2 - EDGE_TIE): a centre on a left edge is in, on a right edge out)
    if long_left:
        xs = _ceil_int(xlong - (0.5 + EDGE_TIE))
        xe = _ceil_int(xshort - (0.5 + EDGE_TIE))
    else:
        xs = _ceil_int(xshort - (0.5 + EDGE_TIE))
        xe = _ceil_int(xlong - (0.5 + EDGE_TIE))
    return max(xs, 0), min(xe, width)


@njit(cache=True, error_model="numpy", inline="always")
def _edge_near(xi, yi, xj, yj, sign, px, py, w, h):
    """For the edge (xi, yi) → (xj, yj) of a triangle of area sign ``sign``: which of the
    four points (px, py), (px + w, py), (px, py + h), (px + w, py + h) lie on its inner side
    or less than COVER_SLACK outside its line. The edge function
    sign·((xj − xi)(y − yi) − (x − xi)(yj − yi)) is the distance from the line times the
    edge's length, which |dx| + |dy| bounds from above. Selects only (no branch)."""
    dx = sign * (xj - xi)
    dy = sign * (yj - yi)
    e = dx * (py - yi) - (px - xi) * dy
    limit = -COVER_SLACK * (abs(dx) + abs(dy))
    return (e >= limit, e - w * dy >= limit, e + h * dx >= limit,
            e + h * dx - w * dy >= limit)


@njit(cache=True, error_model="numpy", inline="always")
def may_cover(x0, y0, x1, y1, x2, y2, area2, c0, c1, r0, r1):
    """False when the raster draws no pixel of the screen triangle whose box of pixel centres
    (:func:`_centre_box`, non-empty) is at most 2 × 2: none of those centres lies inside it or
    within COVER_SLACK of it.

    Why that is safe: the raster draws pixel (c, r) exactly when r is one of the box's rows
    and c + 0.5 lies in [x_left, x_right) of that row as its edge walk computes them, which
    are the true intersections to within 1e-9 pixels (COVER_SLACK); so a drawn pixel's centre
    is within 1e-9 of the triangle, and its column within the box. The edge functions here
    are off by under 1e-14 pixels times the edge's length (a box under 3 pixels across). A
    triangle this rejects is one the raster would have walked without drawing — the same
    image, the same face ids; one it keeps may still draw nothing, as before."""
    sign = 1.0 if area2 > 0.0 else -1.0
    px = c0 + 0.5
    py = r0 + 0.5
    w = np.float64(c1 - c0 - 1)  # 0 or 1: the box's other column, row
    h = np.float64(r1 - r0 - 1)
    a0, a1, a2, a3 = _edge_near(x0, y0, x1, y1, sign, px, py, w, h)
    b0, b1, b2, b3 = _edge_near(x1, y1, x2, y2, sign, px, py, w, h)
    d0, d1, d2, d3 = _edge_near(x2, y2, x0, y0, sign, px, py, w, h)
    return (a0 & b0 & d0) | (a1 & b1 & d1) | (a2 & b2 & d2) | (a3 & b3 & d3)


@njit(cache=True, error_model="numpy", inline="always")
def _facing(area2, cull):
    """Classify a screen triangle by its signed doubled area (y down): front faces, which are
    counter-clockwise in NDC, have area2 < 0. Returns 1 front, -1 back (kept), 0 dropped."""
    if area2 == 0.0 or not math.isfinite(area2):
        return 0
    if area2 < 0.0:
        return 1
    return 0 if cull else -1


def face_blocks(n_faces: int) -> int:
    """How many of setup's blocks of FACE_BLOCK faces ``n_faces`` faces make."""
    return (n_faces + FACE_BLOCK - 1) // FACE_BLOCK


def count_triangles(faces, clip, screen, codes, width, height, guard, cull, drop_uncovering,
                    counts, inside: bool = False, affine_fans: bool = False,
                    clipping: bool = True) -> None:
    """Pass 1: ``counts[f]`` = number of screen triangles face f becomes (see module doc).

    Args:
        faces: (F, 3) int32.  clip: (V, 4) float64 clip-space vertices.
        screen: (V, 2) float64 and codes: (V,) int32 from :func:`rasterkern.vertex.transform_vertices`.
        width, height: image size.  guard: guard band (Gx, Gy).  cull: drop back faces.
        drop_uncovering: drop unclipped faces that hold no pixel centre (small ones by
            :func:`may_cover`); False for a wireframe, whose lines such faces still draw: then
            a face is kept when its box holds a row or a column of pixel centres.
        inside: every vertex's code is 0 (the union :func:`rasterkern.vertex.transform_vertices`
            returns): no face is outside the view volume or needs clipping, and the codes
            are not read.
        affine_fans: affine interpolation of attributes with a perspective camera (see
            :func:`affine_fans`): a face the near plane cuts is cut in two steps.
        clipping: some vertex's code has a NEEDS_CLIPPING bit (False: none has). Without,
            the pass runs a kernel that holds no clipping, which a scene that needs none does
            not compile (see the note at NEEDS_CLIPPING); a face that would need clipping counts
            0 there.
    Output:
        counts: (F,) int32.
    """
    kernel = _count_part if clipping else _count_part_unclipped
    run_claiming(kernel, faces, clip, screen, codes, width, height, guard, cull,
                 drop_uncovering, bool(inside), bool(affine_fans),
                 clip_scratch(numba.get_num_threads()), counts)


@register_jitable
def affine_fans(mode: int, ortho: bool, perspective_interp: bool) -> bool:
    """Whether faces the near plane cuts are cut in two steps (:func:`near_polygon`): for
    affine interpolation with a perspective camera of every mode but the wireframe, which
    interpolates nothing (orthographic: w = 1, clip-space weights are the screen's). Plain
    Python where render calls it, compiled into setup."""
    return (not perspective_interp) and (not ortho) and mode != WIREFRAME


@njit(**KERNEL_OPTIONS)
def _count_part(part, parts, next_block, faces, clip, screen, codes, width, height, guard, cull,
                drop_uncovering, inside, affine, clip_work, counts):
    """:func:`count_triangles` for part ``part`` of ``parts``: the blocks of COUNT_BLOCK faces
    it claims from ``next_block`` (:func:`rasterkern.parallel.take_next`); clip_work:
    :func:`rasterkern.clip.clip_scratch`, copy ``part`` used."""
    _count_blocks(next_block, faces, clip, screen, codes, width, height, guard, cull,
                  drop_uncovering, inside, affine, clip_work[part], counts, True)


@njit(**KERNEL_OPTIONS)
def _count_part_unclipped(part, parts, next_block, faces, clip, screen, codes, width, height,
                          guard, cull, drop_uncovering, inside, affine, clip_work, counts):
    """:func:`_count_part` without clipping (see the note at NEEDS_CLIPPING)."""
    _count_blocks(next_block, faces, clip, screen, codes, width, height, guard, cull,
                  drop_uncovering, inside, affine, clip_work[part], counts, False)


@njit(cache=True, error_model="numpy", inline="always")
def _count_blocks(next_block, faces, clip, screen, codes, width, height, guard, cull,
                  drop_uncovering, inside, affine, clip_copy, counts, clipping):
    """Pass 1 for the blocks of faces claimed from ``next_block`` (see :func:`count_triangles`);
    ``clipping``: a literal, False in the kernel that holds no clipping (a face that needs it
    counts 0 there)."""
    while True:
        lo, hi = take_block(next_block, COUNT_BLOCK, faces.shape[0])
        if lo >= hi:
            break
        _count_block(lo, hi, faces, clip, screen, codes, width, height, guard, cull,
                     drop_uncovering, inside, affine, clip_copy, counts, clipping)


@njit(cache=True, error_model="numpy", inline="always")
def _count_block(lo, hi, faces, clip, screen, codes, width, height, guard, cull,
                 drop_uncovering, inside, affine, clip_copy, counts, clipping):
    """Pass 1 for faces lo .. hi − 1 (see :func:`_count_blocks`)."""
    nf = np.uint64(faces.shape[0])
    for f in range(np.uint64(lo), np.uint64(hi)):  # (unsigned: see share)
        ahead = f + np.uint64(VERTEX_PREFETCH)
        if ahead < nf:
            for v in range(3):
                p = np.int64(faces[ahead, v])
                if not inside:
                    prefetch(codes, p)
                prefetch(screen, 2 * p)
        a, b, c = _vertices(faces, f)
        if not inside:
            oa = codes[a]
            ob = codes[b]
            oc = codes[c]
            if (oa & ob & oc & (NEAR | FAR | LEFT | RIGHT | BOTTOM | TOP)) != 0:
                counts[f] = 0
                continue
            if ((oa | ob | oc) & NEEDS_CLIPPING) != 0:
                if clipping:
                    counts[f] = _clipped_count(clip[a], clip[b], clip[c], width, height,
                                               guard, cull, affine, clip_copy)
                else:
                    counts[f] = 0
                continue
        x0 = screen[a, 0]
        y0 = screen[a, 1]
        x1 = screen[b, 0]
        y1 = screen[b, 1]
        x2 = screen[c, 0]
        y2 = screen[c, 1]
        area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if _facing(area2, cull) == 0:
            counts[f] = 0
            continue
        c0, c1, r0, r1 = _centre_box(x0, y0, x1, y1, x2, y2, width, height)
        if drop_uncovering:
            small = (c1 - c0 <= 2) and (r1 - r0 <= 2)
            keep = c0 < c1 and r0 < r1 and (
                not small or may_cover(x0, y0, x1, y1, x2, y2, area2, c0, c1, r0, r1))
        else:
            # a wireframe's steep edges plot pixels at the row centres they span, its shallow
            # ones at the column centres: a sliver between two rows of pixel centres (or two
            # columns) covers no pixel, but its edges may still plot some
            keep = c0 < c1 or r0 < r1
        counts[f] = np.int32(1) if keep else np.int32(0)


@njit(cache=True, error_model="numpy")
def block_offsets(counts, block_start):
    """Each block of FACE_BLOCK faces' first slot: the triangles of block b's faces are the
    slots from ``block_start[b]`` on, face by face in order (an exclusive prefix sum of pass
    1's counts, kept once a block). Returns the total (the number of slots).

    Args:
        counts: (F,) int32 from :func:`count_triangles`.
    Output:
        block_start: (face_blocks(F),) int64.
    """
    run = np.int64(0)
    nf = counts.shape[0]
    for b in range(block_start.shape[0]):
        block_start[b] = run
        total = np.int32(0)  # (FACE_BLOCK faces of at most MAX_POLY - 2 triangles each)
        # (unsigned: see share)
        for f in range(np.uint64(b * FACE_BLOCK), np.uint64(min(nf, b * FACE_BLOCK + FACE_BLOCK))):
            total += counts[f]
        run += total
    return run


@njit(cache=True, error_model="numpy", inline="always")
def _polygon_area2(poly, n, width, height):
    """The signed doubled screen area of the fan of the n clip-space vertices ``poly``: a
    clipped polygon is planar and convex, so its facing is that of its fan as a whole."""
    area2 = 0.0
    x0, y0 = _to_screen(poly[0], width, height)
    for i in range(1, n - 1):
        x1, y1 = _to_screen(poly[i], width, height)
        x2, y2 = _to_screen(poly[i + 1], width, height)
        area2 += (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    return area2


@njit(cache=True, error_model="numpy", inline="always")
def _screen_weights(sx, sy, xa, ya, xb, yb, xc, yc, d):
    """The screen-space weights (wa, wb, wc) of the point (sx, sy) over the screen triangle
    (xa, ya), (xb, yb), (xc, yc) of signed doubled area d (not 0)."""
    wb = ((sx - xa) * (yc - ya) - (xc - xa) * (sy - ya)) / d
    wc = ((xb - xa) * (sy - ya) - (sx - xa) * (yb - ya)) / d
    return 1.0 - wb - wc, wb, wc


@njit(cache=True, error_model="numpy", inline="always")
def _crosses_near(ca, cb, cc):
    return ca[2] < -ca[3] or cb[2] < -cb[3] or cc[2] < -cc[3]


@njit(cache=True, error_model="numpy")
def near_polygon(ca, cb, cc, width, height, work):
    """Affine interpolation of a face the near plane cuts: the face cut by the near plane
    alone, kept in work[5] (clip-space vertices) and work[6] (their clip-space weights w.r.t.
    the face's corners). Screen-linear interpolation is over this polygon's fan (P0, Pk,
    Pk+1), as a GPU interpolates a face it clips at the near plane; the guard band, which no
    GPU has, must not change it, so each fan triangle is cut by the guard band on its own
    (:func:`affine_piece`). Returns (vertex count, the polygon's signed doubled screen area)."""
    no_guard = work[7, 0]
    no_guard[0] = np.inf   # inf * w - x > 0 for every w > 0: nothing is cut but by the near plane
    no_guard[1] = np.inf
    n = clip_triangle(ca, cb, cc, no_guard, work[0], work[1], work[4, :, 2], work[2], work[3],
                      work[4, :, 3])
    for i in range(n):
        for j in range(4):
            work[5, i, j] = work[0, i, j]
            work[6, i, j] = work[1, i, j]
    return n, _polygon_area2(work[5], n, width, height)


@njit(cache=True, error_model="numpy")
def affine_piece(k, guard, width, height, work):
    """Fan triangle (P0, Pk, Pk+1) of :func:`near_polygon`'s polygon cut by the guard band,
    into work[0] (clip-space vertices) and work[1] (weights w.r.t. the face's corners): each
    new corner takes its screen-space weights over the fan triangle, composed with the fan
    triangle's corners' weights. Returns the vertex count (0, or 3..MAX_POLY)."""
    poly = work[0]
    bary = work[1]
    n = clip_triangle(work[5, 0], work[5, k], work[5, k + 1], guard, poly, bary, work[4, :, 2],
                      work[2], work[3], work[4, :, 3])
    if n < 3:
        return 0
    xa, ya = _to_screen(work[5, 0], width, height)
    xb, yb = _to_screen(work[5, k], width, height)
    xc, yc = _to_screen(work[5, k + 1], width, height)
    d = (xb - xa) * (yc - ya) - (xc - xa) * (yb - ya)
    for i in range(n):
        wa, wb, wc = bary[i, 0], bary[i, 1], bary[i, 2]
        if d != 0.0:
            sx, sy = _to_screen(poly[i], width, height)
            wa, wb, wc = _screen_weights(sx, sy, xa, ya, xb, yb, xc, yc, d)
        for j in range(3):
            bary[i, j] = wa * work[6, 0, j] + wb * work[6, k, j] + wc * work[6, k + 1, j]
    return n


@njit(cache=True, error_model="numpy", inline="always")
def _shape(tri_xy, t):
    """(doubled area, longest edge squared) of screen triangle t."""
    x0, y0, x1, y1, x2, y2 = (tri_xy[t, 0], tri_xy[t, 1], tri_xy[t, 2], tri_xy[t, 3],
                              tri_xy[t, 4], tri_xy[t, 5])
    area2 = abs((x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0))
    lmax = max((x1 - x0) ** 2 + (y1 - y0) ** 2,
               max((x2 - x0) ** 2 + (y2 - y0) ** 2, (x2 - x1) ** 2 + (y2 - y1) ** 2))
    return area2, lmax


@njit(cache=True, error_model="numpy")
def planes_from_widest(t_lo, t_hi, width, height, tri_xy, tri_flags, tri_planes):
    """The pieces t_lo .. t_hi − 1 of one clipped face, whose every plane is one function of
    the screen position (perspective-correct: attribute·q and q are linear over the face's
    projection; affine: screen-linear over one triangle): a piece that is a sliver (see
    _SLIVER_ASPECT), whose own planes only follow its longest edge, takes the planes of the
    widest piece instead, moved to its own origin (in float64). A face cut by the near plane
    can leave a sliver in its fan though it is none itself (one 1000 long, 0.23 px thick
    was 0.05 off in colour and 9e-5 in depth)."""
    best = -1
    best_area = 0.0
    for t in range(t_lo, t_hi):
        area2, lmax = _shape(tri_xy, t)
        if tri_flags[t] != 0 and not lmax > _SLIVER_ASPECT * area2 and area2 > best_area:
            best = t
            best_area = area2
    if best < 0:
        return
    bx, by = plane_origin(tri_xy[best, 0], tri_xy[best, 1], width, height)
    for t in range(t_lo, t_hi):
        area2, lmax = _shape(tri_xy, t)
        if t == best or tri_flags[t] == 0 or not lmax > _SLIVER_ASPECT * area2:
            continue
        ox, oy = plane_origin(tri_xy[t, 0], tri_xy[t, 1], width, height)
        for s in range(tri_planes.shape[1]):
            gx = np.float64(tri_planes[best, s, 1])
            gy = np.float64(tri_planes[best, s, 2])
            tri_planes[t, s, 0] = tri_planes[best, s, 0] + gx * (ox - bx) + gy * (oy - by)
            tri_planes[t, s, 1] = gx
            tri_planes[t, s, 2] = gy


@njit(cache=True, error_model="numpy")
def _clipped_count(ca, cb, cc, width, height, guard, cull, affine_fans, work):
    """The triangles of the clipped fan of (ca, cb, cc) that are drawn; work: one copy of
    :func:`rasterkern.clip.clip_scratch`. ``affine_fans``: a face the near plane cuts is cut
    in two steps (:func:`near_polygon`)."""
    if affine_fans and _crosses_near(ca, cb, cc):
        n_near, area2 = near_polygon(ca, cb, cc, width, height, work)
        if n_near < 3 or _facing(area2, cull) == 0:
            return 0
        total = 0
        for k in range(1, n_near - 1):
            total += max(affine_piece(k, guard, width, height, work) - 2, 0)
        return total
    poly = work[0]
    n = clip_triangle(ca, cb, cc, guard, poly, work[1], work[4, :, 2], work[2], work[3],
                      work[4, :, 3])
    if n < 3 or _facing(_polygon_area2(poly, n, width, height), cull) == 0:
        return 0
    return n - 2


def setup_triangles(mode, face_choice, faces, counts, block_start, clip, screen, codes, world,
                    normals, intensity_front, intensity_back, face_color, width, height, guard,
                    cull, ortho, perspective_interp, lights, material, view, scratch,
                    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes,
                    inside: bool = False, clipping: bool = True) -> None:
    """Pass 2: fill the screen-triangle records of every face (see module doc).

    Args:
        mode: WIREFRAME, FLAT, GOURAUD, PHONG, or AUTO: then face f is set up for the algorithm
            ``face_choice[f]`` ((F,) int8, FLAT/GOURAUD/PHONG), recorded in its flags.
        faces: (F, 3) int32.  counts: (F,) int32 from pass 1.
        block_start: (face_blocks(F),) int64, each block's first slot (:func:`block_offsets`).
        clip: (V, 4) float64.  screen, codes: per-vertex projection (see count_triangles).
        world: (V, 3) float32 positions, relative to the shading origin ``lights`` and
            ``view`` were packed for (see :mod:`rasterkern.reflection`).  normals: (V, 3) float32 world normals.
        intensity_front, intensity_back: (V, 3) float32 Gouraud intensities (front / flipped
            normals); unused for other modes.
        face_color: (3,) float32 colour for wireframe lines.
        ortho: the camera is orthographic.  perspective_interp: perspective-correct (else affine).
        lights, material, view: packed reflection-model inputs.
        scratch: (FACE_GROUPS, SETUP_SCRATCH_ROWS, FACE_BLOCK) float32 work space: flat
            shading evaluates the model for a block's unclipped faces at once
            (:func:`rasterkern.reflection.shade_rows`, on the first ROW_SCRATCH_ROWS rows,
            :func:`rasterkern.reflection.row_scratch`), the last row holding their slots.
    Outputs (T = the sum of ``counts`` rows):
        tri_face: (T,) int32 source face.  tri_xy: (T, 6) float64 corners sorted by y.
        tri_rows: (T, 2) int32 first and one-past-last row (empty when equal).
        tri_flags: (T,) int32 EDGE*/BACK bits.  tri_normal: (T, 3) float32 unit face normal,
        flipped for back faces (written for Phong triangles only).
        tri_planes: (T, S, 3) float32 [value at the plane origin, d/dx, d/dy] (see
            :func:`plane_origin`).
    inside, clipping: as for :func:`count_triangles` (inside: no face is clipped and the codes
    are not read; not clipping: no face is clipped, and the kernel holds no clipping).

    An unclipped face (the common case) is set up in registers, without touching the heap.
    Faces are handed to the threads in blocks they claim as they go (see :data:`FACE_BLOCK`).
    """
    kernel = _setup_part if clipping else _setup_part_unclipped
    run_claiming(kernel, mode, face_choice, faces, counts, block_start, clip, screen, codes,
                 bool(inside), world, normals, intensity_front, intensity_back, face_color,
                 width, height, guard, cull, ortho, perspective_interp, lights, material, view,
                 scratch, clip_scratch(numba.get_num_threads()), tri_face, tri_xy, tri_rows,
                 tri_flags, tri_normal, tri_planes)


@njit(**KERNEL_OPTIONS)
def _setup_part(part, parts, next_block, mode, face_choice, faces, counts, block_start, clip,
                screen, codes, inside, world, normals, intensity_front, intensity_back, face_color,
                width, height, guard, cull, ortho, perspective_interp, lights, material, view,
                scratch, clip_work, tri_face, tri_xy, tri_rows, tri_flags, tri_normal,
                tri_planes):
    """:func:`setup_triangles` for part ``part`` of ``parts``: the face blocks it claims from
    ``next_block`` ((1,) int64, 0 on entry; :func:`rasterkern.parallel.take_next`), with
    scratch copy ``part`` (at most FACE_GROUPS parts take blocks, one scratch copy each). Each
    face writes its own slots, so which part sets it up changes nothing."""
    _setup_blocks(part, parts, next_block, mode, face_choice, faces, counts, block_start, clip,
                  screen, codes, inside, world, normals, intensity_front, intensity_back,
                  face_color, width, height, guard, cull, ortho, perspective_interp,
                  (lights, material, view), scratch, clip_work,
                  (tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes), True)


@njit(**KERNEL_OPTIONS)
def _setup_part_unclipped(part, parts, next_block, mode, face_choice, faces, counts,
                          block_start, clip, screen, codes, inside, world, normals,
                          intensity_front, intensity_back, face_color, width, height, guard,
                          cull, ortho, perspective_interp, lights, material, view, scratch,
                          clip_work, tri_face, tri_xy, tri_rows, tri_flags, tri_normal,
                          tri_planes):
    """:func:`_setup_part` without clipping (see the note at NEEDS_CLIPPING)."""
    _setup_blocks(part, parts, next_block, mode, face_choice, faces, counts, block_start, clip,
                  screen, codes, inside, world, normals, intensity_front, intensity_back,
                  face_color, width, height, guard, cull, ortho, perspective_interp,
                  (lights, material, view), scratch, clip_work,
                  (tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes), False)


@njit(cache=True, error_model="numpy", inline="always")
def _setup_blocks(part, parts, next_block, mode, face_choice, faces, counts, block_start, clip,
                  screen, codes, inside, world, normals, intensity_front, intensity_back,
                  face_color, width, height, guard, cull, ortho, perspective_interp, model,
                  scratch, clip_work, out, clipping):
    """The body of both setup kernels: ``model`` (lights, material, view), ``out`` the six
    tri_* outputs (tuples: a call of over 30 arguments is not inlined), ``clipping`` a literal
    (False: no face is clipped, and no clipping is compiled)."""
    lights, material, view = model
    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes = out
    nf = faces.shape[0]
    n_blocks = (nf + FACE_BLOCK - 1) // FACE_BLOCK
    dealt = min(parts, FACE_GROUPS)
    if part >= dealt:  # (more parts than scratch copies: this one takes no blocks)
        return
    clip_copy = clip_work[part]
    points, work, colors = row_scratch(scratch[part])
    flat_slot = scratch[part, ROW_SCRATCH_ROWS]
    while True:
        blk = take_next(next_block)
        if blk >= n_blocks:
            break
        f0 = np.uint64(blk * FACE_BLOCK)
        f1 = np.uint64(min(nf, blk * FACE_BLOCK + FACE_BLOCK))
        # the block's unclipped flat faces are set up without their colour; their normals and
        # centroids gather in ``points`` (their slots in ``flat_slot``), and once the block is
        # done the model is evaluated for them all at once and the colours written
        k = 0
        slot = block_start[blk]
        for f in range(f0, f1):
            _prefetch_face(f + _AHEAD, f1, mode, faces, counts, clip, screen,
                           world, normals, intensity_front)
            n = counts[f]
            if n != 0:
                a, b, c = _vertices(faces, f)
                clipped = (clipping and not inside
                           and ((codes[a] | codes[b] | codes[c]) & NEEDS_CLIPPING) != 0)
                facing = _setup_face(
                    f, slot, mode, face_choice, faces, clip, screen, clipped, world, normals,
                    intensity_front, intensity_back, face_color, width, height, guard, cull,
                    ortho, perspective_interp, lights, material, view, clip_copy,
                    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes)
                if facing != 0:
                    fnx, fny, fnz = _face_normal(world, a, b, c)
                    nx, ny, nz, px, py, pz = _flat_point(world, a, b, c, fnx, fny, fnz,
                                                         facing)
                    points[0, k] = nx
                    points[1, k] = ny
                    points[2, k] = nz
                    points[3, k] = px
                    points[4, k] = py
                    points[5, k] = pz
                    # (the offset from the block's first slot: exact in float32, a block's
                    # faces make far fewer than 2**24 triangles)
                    flat_slot[k] = np.float32(slot - block_start[blk])
                    k += 1
                slot += n
        if k > 0:
            # int64 arguments, not the literal 0 or a k typed from one: Numba compiles a
            # separate shade_rows for each literal (bench/NOTES.md)
            # (the few columns after k, up to a multiple of the vector loops' width, are
            # shaded too, their results unused: see reflection.padded_end)
            end = padded_end(0, k, points.shape[1], ROW_PAD)
            shade_rows(points, np.int64(0), np.int64(end), lights, material, view, work, colors)
            for i in range(k):
                t = block_start[blk] + np.int64(flat_slot[i])
                tri_planes[t, 2, 0] = colors[0, i]
                tri_planes[t, 3, 0] = colors[1, i]
                tri_planes[t, 4, 0] = colors[2, i]


@njit(cache=True, error_model="numpy", inline="always")
def _vertices(faces, f):
    """Face f's vertex indices, unsigned (validated non-negative): a signed index is tested for
    a negative value at every access (see rasterkern.parallel.share)."""
    return np.uint64(faces[f, 0]), np.uint64(faces[f, 1]), np.uint64(faces[f, 2])


@njit(cache=True, error_model="numpy", inline="always")
def _prefetch_face(f, f_end, mode, faces, counts, clip, screen, world, normals, intensity):
    """Ask for what setting up face f (if f < f_end and it is drawn) will read of its
    vertices: clip-space z and w, screen position, world position, and the normal (Phong,
    auto) or the Gouraud intensity (Gouraud, auto)."""
    if f < f_end and counts[f] != 0:
        for v in range(3):
            p = np.int64(faces[f, v])
            prefetch(clip, 4 * p)
            prefetch(screen, 2 * p)
            prefetch(world, 3 * p)
            if mode == PHONG or mode == AUTO:
                prefetch(normals, 3 * p)
            if mode == GOURAUD or mode == AUTO:
                prefetch(intensity, 3 * p)


@njit(cache=True, error_model="numpy", inline="always")
def _setup_face(f, base, mode, face_choice, faces, clip, screen, clipped, world, normals,
                intensity_front, intensity_back, face_color, width, height, guard, cull, ortho,
                perspective_interp, lights, material, view, clip_work,
                tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes):
    """Set up the screen triangles of face f (which pass 1 counted as drawn), in the slots
    from ``base`` on; ``clipped``: it needs clipping (a vertex code NEAR or GUARD). An
    unclipped flat face that faces one way or the other is written without
    its colour (zero in slots 2..4), which the caller evaluates with the block's others and
    writes; for it the face's facing is returned (1 front, -1 back), else 0. ``clip_work``:
    one copy of :func:`rasterkern.clip.clip_scratch`, for a face that needs clipping. (Calls
    with over 30 arguments compile to a form Numba cannot inline: keep below.)"""
    a, b, c = _vertices(faces, f)
    m = mode if mode != AUTO else np.int64(face_choice[f])
    if not clipped:
        xa = screen[a, 0]
        ya = screen[a, 1]
        xb = screen[b, 0]
        yb = screen[b, 1]
        xc = screen[c, 0]
        yc = screen[c, 1]
        area2 = (xb - xa) * (yc - ya) - (xc - xa) * (yb - ya)
        facing = _facing(area2, cull)
        row_shaded = m == FLAT and facing != 0
        if row_shaded:
            # (a flat triangle keeps nothing of its face normal but the colour)
            fnx, fny, fnz = 0.0, 0.0, 0.0
            fr, fg, fb = np.float32(0.0), np.float32(0.0), np.float32(0.0)
        else:
            if m == FLAT or m == PHONG:
                fnx, fny, fnz = _face_normal(world, a, b, c)
            else:  # (only flat's colour and Phong's stand-in normal use it: its square root
                fnx, fny, fnz = 0.0, 0.0, 0.0  # and divisions were ~18 % of setup)
            if m == FLAT:
                fr, fg, fb = _face_color(m, facing, world, a, b, c, fnx, fny, fnz, face_color,
                                         lights, material, view)
            else:  # (calling _face_color for every face, to return this, cost 12-20% of setup)
                fr, fg, fb = face_color[0], face_color[1], face_color[2]
        _write_triangle(m, base, f, a, b, c,
                        (xa, ya, clip[a, 2], clip[a, 3], 1.0, 0.0, 0.0),
                        (xb, yb, clip[b, 2], clip[b, 3], 0.0, 1.0, 0.0),
                        (xc, yc, clip[c, 2], clip[c, 3], 0.0, 0.0, 1.0),
                        EDGE01 | EDGE12 | EDGE20, facing, fnx, fny, fnz, fr, fg, fb,
                        (width, height), ortho, perspective_interp, world, normals, intensity_front,
                        intensity_back, tri_face, tri_xy, tri_rows, tri_flags, tri_normal,
                        tri_planes)
        return facing if row_shaded else 0
    fnx, fny, fnz = _face_normal(world, a, b, c)
    _setup_clipped(m, base, f, a, b, c, fnx, fny, fnz, clip, world, normals,
                   intensity_front, intensity_back, face_color, width, height, guard,
                   cull, ortho, perspective_interp, lights, material, view, clip_work,
                   tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes)
    return 0


@njit(cache=True, error_model="numpy", inline="always")
def _face_normal(world, a, b, c):
    """Unit normal of the world-space triangle (a, b, c), counter-clockwise; zero if degenerate."""
    ex = np.float64(world[b, 0]) - world[a, 0]
    ey = np.float64(world[b, 1]) - world[a, 1]
    ez = np.float64(world[b, 2]) - world[a, 2]
    gx = np.float64(world[c, 0]) - world[a, 0]
    gy = np.float64(world[c, 1]) - world[a, 1]
    gz = np.float64(world[c, 2]) - world[a, 2]
    nx = ey * gz - ez * gy
    ny = ez * gx - ex * gz
    nz = ex * gy - ey * gx
    length = math.sqrt(nx * nx + ny * ny + nz * nz)
    if length > 0.0:
        inv = 1.0 / length
        return nx * inv, ny * inv, nz * inv
    return 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def _face_color(mode, facing, world, a, b, c, fnx, fny, fnz, face_color, lights, material, view):
    """Flat shading's one intensity: the model with the face normal at the world centroid."""
    if mode == FLAT:
        nx, ny, nz, px, py, pz = _flat_point(world, a, b, c, fnx, fny, fnz, facing)
        vx, vy, vz = view_vector(px, py, pz, view)
        return shade(nx, ny, nz, px, py, pz, vx, vy, vz, lights, material)
    return face_color[0], face_color[1], face_color[2]


@njit(cache=True, error_model="numpy", inline="always")
def _flat_point(world, a, b, c, fnx, fny, fnz, facing):
    """Where flat shading evaluates the model: the face normal (flipped for a back face) and
    the world centroid, float32."""
    sign = np.float32(-1.0) if facing < 0 else np.float32(1.0)
    px = np.float32((np.float64(world[a, 0]) + world[b, 0] + world[c, 0]) / 3.0)
    py = np.float32((np.float64(world[a, 1]) + world[b, 1] + world[c, 1]) / 3.0)
    pz = np.float32((np.float64(world[a, 2]) + world[b, 2] + world[c, 2]) / 3.0)
    return (sign * np.float32(fnx), sign * np.float32(fny), sign * np.float32(fnz),
            px, py, pz)


@njit(cache=True, error_model="numpy")
def _setup_clipped(mode, base, f, a, b, c, fnx, fny, fnz, clip, world, normals, intensity_front,
                   intensity_back, face_color, width, height, guard, cull, ortho,
                   perspective_interp, lights, material, view, work,
                   tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes):
    """Clip one face and write the triangles of its fan (rare: faces crossing the near plane
    or the guard band). work: one copy of :func:`rasterkern.clip.clip_scratch`."""
    poly = work[0]
    bary = work[1]
    edge = work[4, :, 2]
    sx = work[4, :, 0]
    sy = work[4, :, 1]
    if affine_fans(mode, ortho, perspective_interp) and _crosses_near(clip[a], clip[b], clip[c]):
        # affine interpolation over the near-cut polygon's fan, each fan triangle cut by the
        # guard band on its own (near_polygon); its edges are drawn by no wireframe
        n_near, area2 = near_polygon(clip[a], clip[b], clip[c], width, height, work)
        facing = _facing(area2, cull)
        if n_near < 3 or facing == 0:
            return
        fr, fg, fb = _face_color(mode, facing, world, a, b, c, fnx, fny, fnz, face_color,
                                 lights, material, view)
        t = base
        for piece in range(1, n_near - 1):
            n = affine_piece(piece, guard, width, height, work)
            for i in range(n):
                sx[i], sy[i] = _to_screen(poly[i], width, height)
                edge[i] = 0.0  # (a fan piece's edges are none of the face's)
            _write_fan(mode, t, n, f, a, b, c, facing, fnx, fny, fnz, fr, fg, fb, width,
                       height, ortho, perspective_interp, world, normals, intensity_front,
                       intensity_back, work, tri_face, tri_xy, tri_rows, tri_flags, tri_normal,
                       tri_planes)
            t += max(n - 2, 0)
        return
    n = clip_triangle(clip[a], clip[b], clip[c], guard, poly, bary, edge, work[2], work[3],
                      work[4, :, 3])
    for i in range(n):
        sx[i], sy[i] = _to_screen(poly[i], width, height)
    if not perspective_interp and clip[a, 3] > 0.0 and clip[b, 3] > 0.0 and clip[c, 3] > 0.0 \
            and (clip[a, 2] >= -clip[a, 3] and clip[b, 2] >= -clip[b, 3] and clip[c, 2] >= -clip[c, 3]):
        # cut by the guard band only: affine interpolation is over the whole screen-space
        # triangle, so the new corners take screen-space weights, not clip-space ones
        xa, ya = _to_screen(clip[a], width, height)
        xb, yb = _to_screen(clip[b], width, height)
        xc, yc = _to_screen(clip[c], width, height)
        d = (xb - xa) * (yc - ya) - (xc - xa) * (yb - ya)
        if d != 0.0:
            for i in range(n):
                bary[i, 0], bary[i, 1], bary[i, 2] = _screen_weights(sx[i], sy[i], xa, ya, xb,
                                                                     yb, xc, yc, d)
    facing = _facing(_polygon_area2(poly, n, width, height), cull)
    fr, fg, fb = _face_color(mode, facing, world, a, b, c, fnx, fny, fnz, face_color,
                             lights, material, view)
    _write_fan(mode, base, n, f, a, b, c, facing, fnx, fny, fnz, fr, fg, fb, width, height,
               ortho, perspective_interp, world, normals, intensity_front, intensity_back, work,
               tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes)


@njit(cache=True, error_model="numpy")
def _write_fan(mode, t, n, f, a, b, c, facing, fnx, fny, fnz, fr, fg, fb, width,
               height, ortho, perspective_interp, world, normals, intensity_front,
               intensity_back, work, tri_face, tri_xy, tri_rows, tri_flags, tri_normal,
               tri_planes):
    """Write the n − 2 triangles of the fan (0, k, k+1) of the clipped polygon in ``work``
    (clip-space vertices work[0], weights work[1], screen positions and edge flags work[4])
    into the slots from ``t`` on, each flagged with the polygon's edges that work[4] marks as
    the face's. Then a sliver among them takes the planes of the widest
    (:func:`planes_from_widest`).

    One compiled version serves the clipped face and the affine fan's pieces (whose edge flags
    the caller clears): a literal True or False argument would compile it twice, ~2 s of a cold
    start."""
    poly = work[0]
    bary = work[1]
    sx = work[4, :, 0]
    sy = work[4, :, 1]
    edge = work[4, :, 2]
    for k in range(n - 2):
        i1 = k + 1
        i2 = k + 2
        edges = 0
        if k == 0 and edge[0]:
            edges |= EDGE01
        if edge[i1]:
            edges |= EDGE12
        if k == n - 3 and edge[n - 1]:
            edges |= EDGE20
        _write_triangle(mode, t + k, f, a, b, c,
                        (sx[0], sy[0], poly[0, 2], poly[0, 3], bary[0, 0], bary[0, 1], bary[0, 2]),
                        (sx[i1], sy[i1], poly[i1, 2], poly[i1, 3], bary[i1, 0], bary[i1, 1], bary[i1, 2]),
                        (sx[i2], sy[i2], poly[i2, 2], poly[i2, 3], bary[i2, 0], bary[i2, 1], bary[i2, 2]),
                        edges, facing, fnx, fny, fnz, fr, fg, fb, (width, height), ortho,
                        perspective_interp, world, normals, intensity_front, intensity_back,
                        tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes)
    if mode != WIREFRAME and n > 3:  # (a wireframe's slot 1 is each piece's own nearest key)
        planes_from_widest(t, t + n - 2, width, height, tri_xy, tri_flags, tri_planes)


@njit(cache=True, error_model="numpy", inline="always")
def edge_corners(e):
    """Edge e of a triangle (0, 1, 2): its flag bit (EDGE01, EDGE12, EDGE20) and the corners
    it joins (e and e + 1 mod 3)."""
    return (EDGE01 if e == 0 else (EDGE12 if e == 1 else EDGE20)), e, (e + 1 if e < 2 else 0)


@njit(cache=True, error_model="numpy", inline="always")
def _sorted_edge_bits(edges, o0, o1, o2):
    """Re-express EDGE01/12/20 bits of corners in input order for the corners sorted by y;
    o0, o1, o2 are the input positions of the sorted corners."""
    if edges == EDGE01 | EDGE12 | EDGE20:  # (every unclipped face: the same bits in any order)
        return edges
    out = 0
    for e in range(3):
        bit, p, q = edge_corners(e)
        if (edges & bit) == 0:
            continue
        sp = 0 if o0 == p else (1 if o1 == p else 2)
        sq = 0 if o0 == q else (1 if o1 == q else 2)
        out |= _edge_bit(sp, sq)
    return out


# Inlined by LLVM, not by Numba (see the note above rasterkern.raster._draw_line): its IR
# copied into setup's parallel loop took setup ~7 s more to compile.
@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _write_triangle(mode, t, f, a, b, c, c0, c1, c2, edges, facing, fnx, fny, fnz, fr, fg, fb,
                    size, ortho, perspective_interp, world, normals, intensity_front,
                    intensity_back, tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes):
    """Write screen triangle ``t``; corners c0..c2 are (sx, sy, z_clip, w, wa, wb, wc), size
    the image's (width, height)."""
    width, height = size
    sign = -1.0 if facing < 0 else 1.0
    tri_face[t] = f
    if mode == PHONG:  # (the raster reads it for Phong pixels only)
        tri_normal[t, 0] = sign * fnx
        tri_normal[t, 1] = sign * fny
        tri_normal[t, 2] = sign * fnz
    # sort the corners top to bottom (stable: equal y keep their order)
    o0 = 0
    o1 = 1
    o2 = 2
    if c1[1] < c0[1]:
        c0, c1 = c1, c0
        o0, o1 = o1, o0
    if c2[1] < c1[1]:
        c1, c2 = c2, c1
        o1, o2 = o2, o1
        if c1[1] < c0[1]:
            c0, c1 = c1, c0
            o0, o1 = o1, o0
    x0 = c0[0]
    y0 = c0[1]
    x1 = c1[0]
    y1 = c1[1]
    x2 = c2[0]
    y2 = c2[1]
    tri_xy[t, 0] = x0
    tri_xy[t, 1] = y0
    tri_xy[t, 2] = x1
    tri_xy[t, 3] = y1
    tri_xy[t, 4] = x2
    tri_xy[t, 5] = y2
    ox, oy = plane_origin(x0, y0, width, height)
    area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if facing == 0 or area2 == 0.0 or not math.isfinite(area2):
        tri_rows[t, 0] = 0
        tri_rows[t, 1] = 0
        tri_flags[t] = 0
        return
    r0 = max(_ceil_int(y0 - 0.5), 0)
    r1 = min(_ceil_int(y2 - 0.5), height)
    tri_rows[t, 0] = r0
    tri_rows[t, 1] = max(r1, r0)
    flags = _sorted_edge_bits(edges, o0, o1, o2)
    if facing < 0:
        flags |= BACK
    tri_flags[t] = flags | (mode << MODE_SHIFT)
    inv_area = 1.0 / area2
    dx1 = x1 - x0
    dy1 = y1 - y0
    dx2 = x2 - x0
    dy2 = y2 - y0
    pl = tri_planes[t]
    ex12 = x2 - x1
    ey12 = y2 - y1
    l01 = dx1 * dx1 + dy1 * dy1
    l02 = dx2 * dx2 + dy2 * dy2
    l12 = ex12 * ex12 + ey12 * ey12
    lmax = max(l01, max(l02, l12))
    sliver = lmax > _SLIVER_ASPECT * abs(area2)
    geom = (sliver, lmax, l01, l02, dx1, dy1, dx2, dy2, ex12, ey12, inv_area, ox - x0, oy - y0)
    perspective_q = perspective_interp and not ortho
    q0 = 1.0 / c0[3] if perspective_q else 1.0
    q1 = 1.0 / c1[3] if perspective_q else 1.0
    q2 = 1.0 / c2[3] if perspective_q else 1.0
    # The slots in straight-line code: faster than one loop with a branch per slot, and cheap
    # to compile now that this function is compiled once, not copied into setup's parallel
    # loop (bench/NOTES.md). Slot 0, the depth key; slot 1, q (see the module doc).
    if ortho:  # -(z_ndc + 1), summed in float64 before the float32 plane (see the module doc)
        k0 = -(c0[2] + c0[3]) / c0[3]
        k1 = -(c1[2] + c1[3]) / c1[3]
        k2 = -(c2[2] + c2[3]) / c2[3]
    else:
        k0, k1, k2 = 1.0 / c0[3], 1.0 / c1[3], 1.0 / c2[3]
    ok = _plane(pl, _SLOT_KEY, k0, k1, k2, geom)
    if mode == WIREFRAME:
        # no q (nothing is interpolated along a line): its slot holds the corners' largest key,
        # the nearest a line pixel of the triangle may be (see rasterkern.raster.draw_edges)
        pl[_SLOT_Q, 0] = max(k0, max(k1, k2))
        pl[_SLOT_Q, 1] = 0.0
        pl[_SLOT_Q, 2] = 0.0
    elif perspective_q:  # q is 1/w, the key's very values: its plane is the key's, bit for bit
        pl[_SLOT_Q, 0] = pl[_SLOT_KEY, 0]
        pl[_SLOT_Q, 1] = pl[_SLOT_KEY, 1]
        pl[_SLOT_Q, 2] = pl[_SLOT_KEY, 2]
    else:
        ok = _plane(pl, _SLOT_Q, q0, q1, q2, geom) and ok
    # slots 2..: the attribute times q
    if mode == FLAT or mode == WIREFRAME:
        pl[2, 0] = fr
        pl[3, 0] = fg
        pl[4, 0] = fb
        for s in range(2, 5):
            pl[s, 1] = 0.0
            pl[s, 2] = 0.0
    elif mode == GOURAUD:
        inten = intensity_back if facing < 0 else intensity_front
        for ch in range(3):
            ok = _attribute_plane(pl, 2 + ch, c0, c1, c2, inten[a, ch], inten[b, ch],
                                  inten[c, ch], q0, q1, q2, geom) and ok
    else:
        # the normal flipped for a back face (the sign on q: exact, the same bits)
        sq = -1.0 if facing < 0 else 1.0
        for ch in range(3):
            ok = _attribute_plane(pl, 2 + ch, c0, c1, c2, normals[a, ch], normals[b, ch],
                                  normals[c, ch], q0 * sq, q1 * sq, q2 * sq, geom) and ok
        if _normals_agree(normals, a, b, c):
            tri_flags[t] |= NORMALS_AGREE
        if not perspective_q:  # (positions_interpolated: exactly where q is not 1/w)
            for ch in range(3):
                ok = _attribute_plane(pl, 5 + ch, c0, c1, c2, world[a, ch], world[b, ch],
                                      world[c, ch], q0, q1, q2, geom) and ok
    if not ok:  # dropped: no rows and no edges (a wireframe's binning widens the rows)
        tri_rows[t, 0] = 0
        tri_rows[t, 1] = 0
        tri_flags[t] = 0


@njit(cache=True, error_model="numpy", inline="always")
def _normals_agree(normals, a, b, c):
    """True when vertex normals a, b, c qualify for :data:`NORMALS_AGREE` (False for any NaN)."""
    ax = np.float64(normals[a, 0])
    ay = np.float64(normals[a, 1])
    az = np.float64(normals[a, 2])
    bx = np.float64(normals[b, 0])
    by = np.float64(normals[b, 1])
    bz = np.float64(normals[b, 2])
    cx = np.float64(normals[c, 0])
    cy = np.float64(normals[c, 1])
    cz = np.float64(normals[c, 2])
    return (ax * ax + ay * ay + az * az >= _MIN_AGREE_NORMAL2
            and bx * bx + by * by + bz * bz >= _MIN_AGREE_NORMAL2
            and cx * cx + cy * cy + cz * cz >= _MIN_AGREE_NORMAL2
            and ax * bx + ay * by + az * bz >= 0.0
            and bx * cx + by * cy + bz * cz >= 0.0
            and ax * cx + ay * cy + az * cz >= 0.0)


# The depth-key and q slots, as int64 (a literal 0 or 1 would compile _plane once per literal).
_SLOT_KEY = np.int64(0)
_SLOT_Q = np.int64(1)


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _attribute_plane(pl, s, c0, c1, c2, ea, eb, ec, q0, q1, q2, geom):
    """Plane slot ``s`` of an attribute whose values at the face's vertices a, b, c are ea, eb,
    ec: at each (possibly clipped) corner, its weights (corner[4:7]) applied to them, times the
    corner's q. Returns :func:`_plane`'s range check."""
    return _plane(pl, s, (c0[4] * ea + c0[5] * eb + c0[6] * ec) * q0,
                  (c1[4] * ea + c1[5] * eb + c1[6] * ec) * q1,
                  (c2[4] * ea + c2[5] * eb + c2[6] * ec) * q2, geom)


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _plane(pl, s, v0, v1, v2, geom):
    """Write plane slot ``s`` of the values v0, v1, v2 at the sorted corners: [value at the
    origin (corner 0 moved by geom's last two entries), d/dx, d/dy] (a sliver's along its
    longest edge only, see _SLIVER_ASPECT), all float64 until stored. Returns
    whether |value| + |d/dx| + |d/dy| is at most _MAX_PLANE (False for NaN too): a triangle
    with any plane out of range is dropped."""
    sliver, lmax, l01, l02, dx1, dy1, dx2, dy2, ex12, ey12, inv_area, mx, my = geom
    if sliver:
        if lmax == l02:
            dv = (v2 - v0) / lmax
            gx = dv * dx2
            gy = dv * dy2
            p0 = v0
        elif lmax == l01:
            dv = (v1 - v0) / lmax
            gx = dv * dx1
            gy = dv * dy1
            p0 = v0
        else:
            dv = (v2 - v1) / lmax
            gx = dv * ex12
            gy = dv * ey12
            p0 = v1 - gx * dx1 - gy * dy1
    else:
        d1 = v1 - v0
        d2 = v2 - v0
        p0 = v0
        gx = (d1 * dy2 - d2 * dy1) * inv_area
        gy = (d2 * dx1 - d1 * dx2) * inv_area
    if mx != 0.0 or my != 0.0:
        p0 = p0 + gx * mx + gy * my
    pl[s, 0] = p0
    pl[s, 1] = gx
    pl[s, 2] = gy
    return abs(p0) + abs(gx) + abs(gy) <= _MAX_PLANE


@njit(cache=True, error_model="numpy", inline="always")
def _edge_bit(p, q):
    lo = min(p, q)
    hi = max(p, q)
    if lo == 0 and hi == 1:
        return EDGE01
    if lo == 1 and hi == 2:
        return EDGE12
    return EDGE20


# ---------------------------------------------------------------------------------------- binning
# A wireframe triangle is binned to the bands of one more row above and below its rows: a
# shallow edge plots, at each column centre, the pixel whose row holds the edge's y, which can
# be the row above the first row centre the triangle spans or the row below its last
# (floor(y_min) >= first row - 1, floor(y_max) <= last row + 1). Binned by its rows only, such
# pixels were lost wherever that row began another band, so the lines depended on the band height.
WIRE_BIN_MARGIN = 1


@njit(cache=True, error_model="numpy", inline="always")
def _band_shift(band_height):
    """log2(band_height) when it is a power of two, else -1: a band is then found with a
    shift (two integer divisions a triangle were most of the binning passes' time)."""
    shift = 0
    while shift < 62 and (1 << shift) < band_height:
        shift += 1
    return shift if (1 << shift) == band_height else -1


@njit(cache=True, error_model="numpy", inline="always")
def _binned_bands(t, tri_rows, band_height, band_shift, n_bands, margin):
    """The bands [lo, hi) triangle t is binned to: those its rows, widened by ``margin`` rows
    each way, touch (empty when lo >= hi). ``band_shift`` from :func:`_band_shift`."""
    r0 = max(np.int64(tri_rows[t, 0]) - margin, 0)
    r1 = min(np.int64(tri_rows[t, 1]) + margin, n_bands * band_height)
    if r1 <= r0:
        return np.uint64(0), np.uint64(0)
    # (r0 >= 0 and r1 > 0: the shift is the floor division)
    if band_shift >= 0:
        return np.uint64(r0) >> np.uint64(band_shift), ((np.uint64(r1) - np.uint64(1))
                                                          >> np.uint64(band_shift)) + np.uint64(1)
    return np.uint64(r0 // band_height), np.uint64((r1 - 1) // band_height + 1)


def bin_count(tri_rows, band_height, n_bands, margin, n_chunks, chunk_counts) -> None:
    """Count, per chunk of triangles and per band of rows, the triangles touching the band.

    Args:
        tri_rows: (T, 2) int32 row ranges.  band_height: rows per band.
        margin: rows added above and below each range (WIRE_BIN_MARGIN for a wireframe, else 0).
        n_chunks: the triangles are split into this many contiguous chunks.
    Output:
        chunk_counts: (n_chunks, n_bands) int64, zeroed here.
    """
    run_claiming(_bin_count_part, tri_rows, band_height, n_bands, margin, n_chunks,
                 chunk_counts)


@njit(**KERNEL_OPTIONS)
def _bin_count_part(part, parts, next_chunk, tri_rows, band_height, n_bands, margin, n_chunks,
                    chunk_counts):
    """:func:`bin_count` for the chunks part ``part`` of ``parts`` claims from ``next_chunk``
    (:func:`rasterkern.parallel.take_next`)."""
    total = tri_rows.shape[0]
    band_shift = _band_shift(band_height)
    while True:
        ch = take_next(next_chunk)
        if ch >= n_chunks:
            break
        lo, hi = share(ch, n_chunks, total)
        counts = chunk_counts[ch]
        for bnd in range(n_bands):
            counts[bnd] = 0
        # (unsigned indices: setup writes rows in [0, H], see rasterkern.parallel.share)
        for t in range(np.uint64(lo), np.uint64(hi)):
            b0, b1 = _binned_bands(t, tri_rows, band_height, band_shift, n_bands, margin)
            for bnd in range(b0, b1):
                counts[bnd] += 1


@njit(cache=True, error_model="numpy")
def bin_offsets(chunk_counts, band_start, chunk_offsets):
    """Exclusive prefix sums: band b's triangles are ``bins[band_start[b]:band_start[b+1]]``,
    chunk c writes its share of band b from ``chunk_offsets[c, b]``. Returns the total."""
    n_chunks, n_bands = chunk_counts.shape
    run = 0
    for bnd in range(n_bands):
        band_start[bnd] = run
        for ch in range(n_chunks):
            chunk_offsets[ch, bnd] = run
            run += chunk_counts[ch, bnd]
    band_start[n_bands] = run
    return run


def bin_fill(tri_rows, band_height, n_bands, margin, n_chunks, chunk_offsets, bins) -> None:
    """Write each triangle index into the bins of the bands it touches (as :func:`bin_count`
    counts them). Within a band the indices come out in increasing order — submission order —
    for any thread count."""
    run_claiming(_bin_fill_part, tri_rows, band_height, n_bands, margin, n_chunks,
                 chunk_offsets, bins)


@njit(**KERNEL_OPTIONS)
def _bin_fill_part(part, parts, next_chunk, tri_rows, band_height, n_bands, margin, n_chunks,
                   chunk_offsets, bins):
    """:func:`bin_fill` for the chunks part ``part`` of ``parts`` claims from ``next_chunk``
    (:func:`rasterkern.parallel.take_next`)."""
    total = tri_rows.shape[0]
    band_shift = _band_shift(band_height)
    while True:
        ch = take_next(next_chunk)
        if ch >= n_chunks:
            break
        lo, hi = share(ch, n_chunks, total)
        offsets = chunk_offsets[ch]
        for t in range(np.uint64(lo), np.uint64(hi)):  # (unsigned, as in bin_count)
            b0, b1 = _binned_bands(t, tri_rows, band_height, band_shift, n_bands, margin)
            for bnd in range(b0, b1):
                bins[np.uint64(offsets[bnd])] = t
                offsets[bnd] += 1
