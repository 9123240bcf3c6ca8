"""Triangle setup: clip, project to the screen, cull, and compute everything the raster kernels
step through — both passes parallel over the faces.

Pass 1 (:func:`count_triangles`) decides, per face, how many screen triangles it becomes: 0 if it
is outside the view volume, back-facing (with culling on), of zero area or too small to cover a
pixel centre; 1 if it needs no clipping; the size of its clipped fan otherwise. A prefix sum of
these counts gives each face its slots, so the output keeps submission order (which the depth
test's tie rule relies on) whatever the number of threads.

Pass 2 (:func:`setup_triangles`) fills the slots. For each screen triangle it stores its corners
sorted top to bottom, the rows it covers, which of its edges are edges of the mesh (for the
wireframe), its face normal, and one *plane* per interpolated quantity: the value at the top
corner and its screen-space gradients d/dx and d/dy. The raster kernels seed each span from the
plane and then step by d/dx pixel by pixel (the incremental form Ps := Ps + Δp).

Interpolated quantities (slot: meaning):
    0: depth key — 1/w for a perspective camera (larger is nearer), −z_ndc for orthographic;
       both are affine in screen space.
    1: q — 1/w for perspective-correct interpolation, 1 for affine (screen-linear).
    2..: attribute·q per shading mode: flat — colour (constant, no gradient);
       gouraud — intensity RGB; phong — normal xyz then world position xyz.
The raster kernels recover an attribute as (attribute·q) / q.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .clip import FAR, GUARD, LEFT, MAX_POLY, NEAR, RIGHT, BOTTOM, TOP, clip_triangle, outcode
from .reflection import shade, view_vector

WIREFRAME = 0
FLAT = 1
GOURAUD = 2
PHONG = 3
MODE_IDS = {"wireframe": WIREFRAME, "flat": FLAT, "gouraud": GOURAUD, "phong": PHONG}
# Interpolated slots per mode: key, q, then the attribute.
PLANE_SLOTS = {WIREFRAME: 5, FLAT: 5, GOURAUD: 5, PHONG: 8}

# Per-triangle flag bits.
EDGE01 = 1   # sorted corners 0-1 lie on a mesh edge
EDGE12 = 2
EDGE20 = 4
BACK = 8     # the triangle is back-facing (its normals were flipped)


@njit(cache=True, error_model="numpy")
def _ceil_int(v):
    """ceil(v) as an int without a libm call."""
    i = int(v)
    if v > i:
        i += 1
    return i


@njit(cache=True, error_model="numpy")
def _to_screen(c, width, height):
    inv = 1.0 / c[3]
    return (c[0] * inv + 1.0) * 0.5 * width, (1.0 - c[1] * inv) * 0.5 * height


@njit(cache=True, error_model="numpy")
def _covers_a_centre(x0, y0, x1, y1, x2, y2, width, height):
    """False when the screen bounding box holds no pixel centre (so no pixel can be covered)."""
    xmin = min(x0, min(x1, x2))
    xmax = max(x0, max(x1, x2))
    ymin = min(y0, min(y1, y2))
    ymax = max(y0, max(y1, y2))
    c0 = max(_ceil_int(xmin - 0.5), 0)
    c1 = min(_ceil_int(xmax - 0.5), width)
    r0 = max(_ceil_int(ymin - 0.5), 0)
    r1 = min(_ceil_int(ymax - 0.5), height)
    return c0 < c1 and r0 < r1


@njit(cache=True, error_model="numpy")
def _facing(area2, cull):
    """Classify a screen triangle by its signed doubled area (y down): front faces, which are
    counter-clockwise in NDC, have area2 < 0. Returns 1 front, -1 back (kept), 0 dropped."""
    if area2 == 0.0 or not math.isfinite(area2):
        return 0
    if area2 < 0.0:
        return 1
    return 0 if cull else -1


@njit(cache=True, parallel=True, error_model="numpy")
def count_triangles(faces, clip, width, height, guard, cull, counts):
    """Pass 1: ``counts[f]`` = number of screen triangles face f becomes (see module doc).

    Args:
        faces: (F, 3) int32.  clip: (V, 4) float64 clip-space vertices.
        width, height: image size.  guard: guard band G.  cull: drop back faces.
    Output:
        counts: (F,) int32.
    """
    for f in prange(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        oa = outcode(clip[a, 0], clip[a, 1], clip[a, 2], clip[a, 3], guard)
        ob = outcode(clip[b, 0], clip[b, 1], clip[b, 2], clip[b, 3], guard)
        oc = outcode(clip[c, 0], clip[c, 1], clip[c, 2], clip[c, 3], guard)
        if (oa & ob & oc & (NEAR | FAR | LEFT | RIGHT | BOTTOM | TOP)) != 0:
            counts[f] = 0
            continue
        if ((oa | ob | oc) & (NEAR | GUARD)) != 0:
            counts[f] = _clipped_count(clip[a], clip[b], clip[c], width, height, guard, cull)
            continue
        x0, y0 = _to_screen(clip[a], width, height)
        x1, y1 = _to_screen(clip[b], width, height)
        x2, y2 = _to_screen(clip[c], width, height)
        area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if _facing(area2, cull) == 0 or not _covers_a_centre(x0, y0, x1, y1, x2, y2, width, height):
            counts[f] = 0
        else:
            counts[f] = 1


@njit(cache=True, error_model="numpy")
def _clipped_count(ca, cb, cc, width, height, guard, cull):
    poly = np.empty((MAX_POLY, 4))
    bary = np.empty((MAX_POLY, 3))
    edge = np.empty(MAX_POLY, dtype=np.bool_)
    tp = np.empty((MAX_POLY, 4))
    tb = np.empty((MAX_POLY, 3))
    te = np.empty(MAX_POLY, dtype=np.bool_)
    n = clip_triangle(ca, cb, cc, guard, poly, bary, edge, tp, tb, te)
    if n < 3:
        return 0
    # the clipped polygon is planar and convex: its facing is that of its vertex fan as a whole
    area2 = 0.0
    x0, y0 = _to_screen(poly[0], width, height)
    for i in range(1, n - 1):
        x1, y1 = _to_screen(poly[i], width, height)
        x2, y2 = _to_screen(poly[i + 1], width, height)
        area2 += (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if _facing(area2, cull) == 0:
        return 0
    return n - 2


@njit(cache=True, parallel=True, error_model="numpy")
def setup_triangles(mode, faces, counts, offsets, clip, world, normals, intensity_front,
                    intensity_back, face_color, width, height, guard, cull, ortho, perspective_interp,
                    lights, material, view,
                    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes):
    """Pass 2: fill the screen-triangle records of every face (see module doc).

    Args:
        mode: WIREFRAME, FLAT, GOURAUD or PHONG.
        faces: (F, 3) int32.  counts, offsets: (F,) int32 from pass 1 and its exclusive prefix sum.
        clip: (V, 4) float64.  world: (V, 3) float32.  normals: (V, 3) float32 world normals.
        intensity_front, intensity_back: (V, 3) float32 Gouraud intensities (front / flipped
            normals); unused rows for other modes.
        face_color: (3,) float32 colour for wireframe lines.
        ortho: the camera is orthographic.  perspective_interp: perspective-correct (else affine).
        lights, material, view: packed reflection-model inputs.
    Outputs (T = offsets[-1] + counts[-1] rows):
        tri_face: (T,) int32 source face.  tri_xy: (T, 6) float64 corners sorted by y.
        tri_rows: (T, 2) int32 first and one-past-last row (empty when equal).
        tri_flags: (T,) int32 EDGE*/BACK bits.  tri_normal: (T, 3) float32 unit face normal,
        flipped for back faces.  tri_planes: (T, S, 3) float32 [value at corner 0, d/dx, d/dy].
    """
    for f in prange(faces.shape[0]):
        n_out = counts[f]
        if n_out == 0:
            continue
        base = offsets[f]
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        # face normal and centroid from the world-space triangle (flat shading, fallbacks)
        ex = np.float64(world[b, 0]) - world[a, 0]
        ey = np.float64(world[b, 1]) - world[a, 1]
        ez = np.float64(world[b, 2]) - world[a, 2]
        gx = np.float64(world[c, 0]) - world[a, 0]
        gy = np.float64(world[c, 1]) - world[a, 1]
        gz = np.float64(world[c, 2]) - world[a, 2]
        fnx = ey * gz - ez * gy
        fny = ez * gx - ex * gz
        fnz = ex * gy - ey * gx
        fl = math.sqrt(fnx * fnx + fny * fny + fnz * fnz)
        if fl > 0.0:
            fnx /= fl
            fny /= fl
            fnz /= fl
        poly = np.empty((MAX_POLY, 4))
        bary = np.zeros((MAX_POLY, 3))
        edge = np.ones(MAX_POLY, dtype=np.bool_)
        if n_out == 1 and ((outcode(clip[a, 0], clip[a, 1], clip[a, 2], clip[a, 3], guard)
                            | outcode(clip[b, 0], clip[b, 1], clip[b, 2], clip[b, 3], guard)
                            | outcode(clip[c, 0], clip[c, 1], clip[c, 2], clip[c, 3], guard))
                           & (NEAR | GUARD)) == 0:
            for j in range(4):
                poly[0, j] = clip[a, j]
                poly[1, j] = clip[b, j]
                poly[2, j] = clip[c, j]
            bary[0, 0] = 1.0
            bary[1, 1] = 1.0
            bary[2, 2] = 1.0
            n = 3
        else:
            tp = np.empty((MAX_POLY, 4))
            tb = np.empty((MAX_POLY, 3))
            te = np.empty(MAX_POLY, dtype=np.bool_)
            n = clip_triangle(clip[a], clip[b], clip[c], guard, poly, bary, edge, tp, tb, te)
        # facing of the whole (planar) polygon, as in pass 1
        sx = np.empty(MAX_POLY)
        sy = np.empty(MAX_POLY)
        for i in range(n):
            sx[i], sy[i] = _to_screen(poly[i], width, height)
        area2 = 0.0
        for i in range(1, n - 1):
            area2 += (sx[i] - sx[0]) * (sy[i + 1] - sy[0]) - (sx[i + 1] - sx[0]) * (sy[i] - sy[0])
        facing = _facing(area2, cull)
        sign = np.float32(-1.0) if facing < 0 else np.float32(1.0)
        # flat colour, once per face
        fr = fg = fb = np.float32(0.0)
        if mode == FLAT:
            cx = (np.float64(world[a, 0]) + world[b, 0] + world[c, 0]) / 3.0
            cy = (np.float64(world[a, 1]) + world[b, 1] + world[c, 1]) / 3.0
            cz = (np.float64(world[a, 2]) + world[b, 2] + world[c, 2]) / 3.0
            px = np.float32(cx)
            py = np.float32(cy)
            pz = np.float32(cz)
            vx, vy, vz = view_vector(px, py, pz, view)
            fr, fg, fb = shade(sign * np.float32(fnx), sign * np.float32(fny), sign * np.float32(fnz),
                               px, py, pz, vx, vy, vz, lights, material)
        elif mode == WIREFRAME:
            fr = face_color[0]
            fg = face_color[1]
            fb = face_color[2]
        for k in range(n - 2):
            t = base + k
            i0 = 0
            i1 = k + 1
            i2 = k + 2
            e01 = edge[0] if k == 0 else False
            e12 = edge[k + 1]
            e20 = edge[n - 1] if k == n - 3 else False
            _write_triangle(mode, t, f, a, b, c, poly, bary, sx, sy, i0, i1, i2, e01, e12, e20,
                            facing, sign, fnx, fny, fnz, fr, fg, fb, width, height, ortho,
                            perspective_interp, world, normals, intensity_front, intensity_back,
                            tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes)


@njit(cache=True, error_model="numpy")
def _write_triangle(mode, t, f, a, b, c, poly, bary, sx, sy, i0, i1, i2, e01, e12, e20,
                    facing, sign, fnx, fny, fnz, fr, fg, fb, width, height, ortho,
                    perspective_interp, world, normals, intensity_front, intensity_back,
                    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes):
    tri_face[t] = f
    tri_normal[t, 0] = sign * np.float32(fnx)
    tri_normal[t, 1] = sign * np.float32(fny)
    tri_normal[t, 2] = sign * np.float32(fnz)
    # sort the three corners top to bottom (stable, so equal y keep their order)
    idx = np.empty(3, dtype=np.int64)
    idx[0] = i0
    idx[1] = i1
    idx[2] = i2
    if sy[idx[1]] < sy[idx[0]]:
        idx[0], idx[1] = idx[1], idx[0]
    if sy[idx[2]] < sy[idx[1]]:
        idx[1], idx[2] = idx[2], idx[1]
        if sy[idx[1]] < sy[idx[0]]:
            idx[0], idx[1] = idx[1], idx[0]
    for j in range(3):
        tri_xy[t, 2 * j] = sx[idx[j]]
        tri_xy[t, 2 * j + 1] = sy[idx[j]]
    x0 = sx[idx[0]]
    y0 = sy[idx[0]]
    x1 = sx[idx[1]]
    y1 = sy[idx[1]]
    x2 = sx[idx[2]]
    y2 = sy[idx[2]]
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
    # mesh-edge bits, re-expressed for the sorted corners
    flags = BACK if facing < 0 else 0
    pos = np.empty(MAX_POLY, dtype=np.int64)
    pos[idx[0]] = 0
    pos[idx[1]] = 1
    pos[idx[2]] = 2
    if e01:
        flags |= _edge_bit(pos[i0], pos[i1])
    if e12:
        flags |= _edge_bit(pos[i1], pos[i2])
    if e20:
        flags |= _edge_bit(pos[i2], pos[i0])
    tri_flags[t] = flags
    # per-corner interpolants, then planes
    nslots = tri_planes.shape[1]
    vals = np.zeros((3, 8))
    for j in range(3):
        p = idx[j]
        w = poly[p, 3]
        if ortho:
            key = -poly[p, 2] / w
        else:
            key = 1.0 / w
        q = 1.0 / w if (perspective_interp and not ortho) else 1.0
        vals[j, 0] = key
        vals[j, 1] = q
        wa = bary[p, 0]
        wb = bary[p, 1]
        wc = bary[p, 2]
        if mode == FLAT or mode == WIREFRAME:
            vals[j, 2] = fr
            vals[j, 3] = fg
            vals[j, 4] = fb
        elif mode == GOURAUD:
            for ch in range(3):
                if facing < 0:
                    v = (wa * intensity_back[a, ch] + wb * intensity_back[b, ch]
                         + wc * intensity_back[c, ch])
                else:
                    v = (wa * intensity_front[a, ch] + wb * intensity_front[b, ch]
                         + wc * intensity_front[c, ch])
                vals[j, 2 + ch] = v * q
        else:
            for ch in range(3):
                nv = wa * normals[a, ch] + wb * normals[b, ch] + wc * normals[c, ch]
                vals[j, 2 + ch] = sign * nv * q
                pv = wa * world[a, ch] + wb * world[b, ch] + wc * world[c, ch]
                vals[j, 5 + ch] = pv * q
    inv_area = 1.0 / area2
    dx1 = x1 - x0
    dy1 = y1 - y0
    dx2 = x2 - x0
    dy2 = y2 - y0
    for s in range(nslots):
        d1 = vals[1, s] - vals[0, s]
        d2 = vals[2, s] - vals[0, s]
        tri_planes[t, s, 0] = vals[0, s]
        if (mode == FLAT or mode == WIREFRAME) and s >= 2:
            tri_planes[t, s, 1] = 0.0
            tri_planes[t, s, 2] = 0.0
        else:
            tri_planes[t, s, 1] = (d1 * dy2 - d2 * dy1) * inv_area
            tri_planes[t, s, 2] = (d2 * dx1 - d1 * dx2) * inv_area


@njit(cache=True, error_model="numpy")
def _edge_bit(p, q):
    lo = min(p, q)
    hi = max(p, q)
    if lo == 0 and hi == 1:
        return EDGE01
    if lo == 1 and hi == 2:
        return EDGE12
    return EDGE20


# ---------------------------------------------------------------------------------------- binning
@njit(cache=True, parallel=True, error_model="numpy")
def bin_count(tri_rows, band_height, n_bands, n_chunks, chunk_counts):
    """Count, per chunk of triangles and per band of rows, the triangles touching the band.

    Args:
        tri_rows: (T, 2) int32 row ranges.  band_height: rows per band.
        n_chunks: the triangles are split into this many contiguous chunks.
    Output:
        chunk_counts: (n_chunks, n_bands) int64, zeroed here.
    """
    total = tri_rows.shape[0]
    for ch in prange(n_chunks):
        lo = total * ch // n_chunks
        hi = total * (ch + 1) // n_chunks
        for bnd in range(n_bands):
            chunk_counts[ch, bnd] = 0
        for t in range(lo, hi):
            r0 = tri_rows[t, 0]
            r1 = tri_rows[t, 1]
            if r1 <= r0:
                continue
            for bnd in range(r0 // band_height, (r1 - 1) // band_height + 1):
                chunk_counts[ch, bnd] += 1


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


@njit(cache=True, parallel=True, error_model="numpy")
def bin_fill(tri_rows, band_height, n_bands, n_chunks, chunk_offsets, bins):
    """Write each triangle index into the bins of the bands it touches. Within a band the
    indices come out in increasing order — submission order — for any thread count."""
    total = tri_rows.shape[0]
    for ch in prange(n_chunks):
        lo = total * ch // n_chunks
        hi = total * (ch + 1) // n_chunks
        for t in range(lo, hi):
            r0 = tri_rows[t, 0]
            r1 = tri_rows[t, 1]
            if r1 <= r0:
                continue
            for bnd in range(r0 // band_height, (r1 - 1) // band_height + 1):
                bins[chunk_offsets[ch, bnd]] = t
                chunk_offsets[ch, bnd] += 1
