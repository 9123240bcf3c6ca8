"""Raster kernels: scanline edge walking, the z-buffer and the shading algorithms.

The screen is cut into horizontal bands of rows; a band belongs to one thread for the whole
kernel call and holds the triangles binned to it in submission order (sort-middle). No two
threads ever touch the same pixel, and each pixel sees its triangles in the same order for any
thread count, so the image is the same bit for bit.

Within a band, each triangle is walked scanline by scanline between its left and right edges.
The edge positions are evaluated from the edge equations at every scanline centre (so that two
triangles sharing an edge compute the very same x and leave neither crack nor overlap), and each
span is seeded from the triangle's planes and then stepped pixel by pixel: Ps := Ps + Δp, with
Δp = ∂p/∂x computed once per triangle in setup. Re-seeding every span bounds the drift of the
increments to one span's worth of float32 additions.

Fill rule: a pixel is covered when its centre (j + 0.5, i + 0.5) lies inside the triangle; a
centre exactly on a left or top edge is covered, one on a right or bottom edge is not. Rows are
[ceil(y_top − ½), ceil(y_bottom − ½)), columns [ceil(x_left − ½ − ε), ceil(x_right − ½ − ε)), a
centre within ε = EDGE_TIE (1e-8 px) of a slanted edge counting as on it (triangle_setup.row_span).

Shading algorithms (the reflection model itself is :func:`rasterkern.reflection.shade`):
    flat     one intensity per triangle, from setup.
    gouraud  intensity·q stepped along the span, divided by q per pixel (ΔI); q is the
             depth key itself under perspective-correct interpolation, else 1.
    phong    normal·q stepped (ΔN), the normal renormalised and the model evaluated per pixel
             at the surface point the pixel shows (found from its depth and its ray, see
             :func:`pack_unprojection`; under affine interpolation or an orthographic
             camera position·q is stepped too).
             (Renormalising makes the division by q unnecessary for N.)
A pixel is shaded only after it passes the depth test (early z).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .parallel import KERNEL_OPTIONS, run_claiming, run_parts, take_next
from .prefetch import prefetch
from .reflection import ROW_PAD, padded_end, relative_to_origin, shade_rows, view_vector
from .shaders import phong as pixel_shader  # SHADER-IMPORT
# True for the built-in model: deferred Phong pixels are shaded a row at a time by
# reflection.shade_rows (vectorised); False in the modules compiled for a user's shader
# (rasterkern.shader_kernels), which call pixel_shader once per pixel.
ROW_SHADING = True  # SHADER-ROWS
from .triangle_setup import (AUTO, FLAT, GOURAUD, MODE_SHIFT, NORMALS_AGREE, PHONG, WIREFRAME,
                             _ceil_int, edge_corners, edge_slopes, plane_origin,
                             positions_interpolated, row_span)

_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)
# An interpolated normal shorter than this (squared) has no direction: the face normal is used.
_MIN_NORMAL2 = np.float32(1e-12)
# An auto row's Phong pixels are gathered before the row shading when fewer than this share
# (_NUM / _DEN) of its stored span still shows them; else the whole span is shaded in place.
_GATHER_BELOW_NUM = 3
_GATHER_BELOW_DEN = 4
# What the frame's first raster call clears before drawing a band (see fill_triangles).
NO_CLEAR = 0
CLEAR_WRITTEN = 1  # the columns written since the last clear (Framebuffer.dirty)
CLEAR_ALL = 2      # every pixel (the background or the far plane changed)


# How many bin entries ahead the raster kernels ask for a triangle's records: a record's loads
# wait on memory (a frame's records do not stay in cache), so they are fetched while the
# triangles before it are drawn (bench/NOTES.md).
PREFETCH_AHEAD = 4
# A deferred band of at most SUB_BAND_TRIANGLES triangles is drawn in slices of SUB_BAND_ROWS
# rows (see fill_band).
SUB_BAND_TRIANGLES = 64
SUB_BAND_ROWS = 8

# pack_unprojection's block: how Phong's position is found (the first entry), then the
# camera's frame and the pixel-centre to NDC mapping.
POSITION_INTERPOLATED = 0  # stepped as position·q and stored in the G-buffer
POSITION_FROM_DEPTH = 1    # eye + (F + xn·R + yn·U) / key (perspective camera, 1/w keys)
# (positions relative to the shading origin, as the reflection model takes them: an object's
# bounds' point nearest the eye, the eye itself, 0 here, where the eye lies inside them)
UNPROJECTION_SIZE = 17


def pack_unprojection(camera, perspective_interp: bool, origin=None) -> np.ndarray:
    """(UNPROJECTION_SIZE,) float32: how the deferred Phong shading finds the position a
    pixel shows, relative to the shading origin ``origin`` ((3,) float64, see
    :mod:`rasterkern.reflection`; None: the world's). [0] the method (POSITION_INTERPOLATED
    where :func:`rasterkern.triangle_setup.positions_interpolated`, else POSITION_FROM_DEPTH),
    [1:4] the eye − origin (0 where the origin is the eye), [4:7] the
    forward unit vector F, [7:10] R = right / P[0, 0], [10:13] U = up /
    P[1, 1] (P the projection matrix), [13:15] xn = a + b·column, [15:17] yn = c + d·row (the
    pixel centre in NDC).

    For a perspective camera the view-space point at NDC (xn, yn) and w = 1/key is
    w·(xn / P[0, 0], yn / P[1, 1], −1), so in world space eye + w·(F + xn·R + yn·U): exactly
    where perspective-correct interpolation of the position puts it (the triangle's point on
    the pixel centre's ray), in float32 within a few units in the last place of it."""
    proj = camera.projection_matrix()
    view = camera.view_matrix
    out = np.zeros(UNPROJECTION_SIZE, dtype=np.float64)
    ortho = bool(camera.orthographic)
    out[0] = (POSITION_INTERPOLATED if positions_interpolated(ortho, perspective_interp)
              else POSITION_FROM_DEPTH)
    out[1:4] = relative_to_origin(camera.eye, origin)
    out[4:7] = -view[2, :3]  # (the view matrix's rows: right, up, back)
    out[7:10] = view[0, :3] / proj[0, 0]
    out[10:13] = view[1, :3] / proj[1, 1]
    out[13] = 1.0 / camera.width - 1.0    # xn = 2 (column + 0.5) / W - 1
    out[14] = 2.0 / camera.width
    out[15] = 1.0 - 1.0 / camera.height   # yn = 1 - 2 (row + 0.5) / H
    out[16] = -2.0 / camera.height
    return out.astype(np.float32)


@njit(cache=True, error_model="numpy", inline="always")
def _prefetch_record(t, tri_xy, tri_face, tri_flags, tri_planes):
    """Start fetching triangle t's corners, face, flags and planes (first and last element of
    each, so both cache lines of a record that straddles two)."""
    n = tri_planes.shape[1] * 3
    prefetch(tri_xy, 6 * t)
    prefetch(tri_xy, 6 * t + 5)
    prefetch(tri_face, t)
    prefetch(tri_flags, t)
    prefetch(tri_planes, n * t)
    prefetch(tri_planes, n * t + n - 1)


def fill_triangles(mode, write_color, band_height, n_bands, band_start, bins,
                   tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes, face_offset,
                   lights, material, view, camera, unproject, background, color, zbuf, face_id,
                   dirty, gbuf, gface, gspan, rowwork, clear, far_key, edge_tolerance) -> None:
    """Rasterise and shade every binned triangle of one object into the frame buffer, with
    the built-in reflection model (see :func:`fill_band` for the arguments). ``gbuf``
    (T, band_height, 7, W') float32, ``gface`` (T, band_height, W') int32 (all -1 between
    calls), ``gspan`` (T, band_height, 2) int32 and ``rowwork`` (T, 13, W') float32 (W' >= W)
    are the deferred Phong shading's scratch, one per thread (T at least the number of
    threads), reused from band to band and frame to frame: a band leaves them as it found them,
    so which thread's copy it uses does not change the image, and one thread's copy stays in
    its cache (one per band group, 32 of them, did not: the Phong raster spent a third of its
    time storing into cold G-buffer lines).

    ``clear`` (NO_CLEAR, CLEAR_WRITTEN or CLEAR_ALL) clears each band's rows first, as
    :func:`clear_buffers` would (to ``background`` and ``far_key``), right before drawing
    into them: the frame's first raster call clears the frame.

    WIREFRAME (hidden lines): once a band's faces have written their depth, the band's mesh
    edges are drawn, as :func:`draw_edges` draws them with ``edge_tolerance`` (float32), while
    the band's rows are still in cache (the bunny's 1080p frame took 0.93-0.96x the time of a
    second pass over the frame for the lines). A band's lines depend on that band's depth only,
    so the image is the one the two passes draw. The other modes run a kernel without the
    lines (:func:`_fill_part_solid`), which a scene without a wireframe never compiles."""
    kernel = _fill_part if mode == WIREFRAME else _fill_part_solid
    run_claiming(kernel, mode, write_color, band_height, n_bands, band_start, bins,
                 tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes, face_offset,
                 lights, material, view, camera, unproject, background, color, zbuf, face_id,
                 dirty, gbuf, gface, gspan, rowwork, clear, far_key, edge_tolerance)


@njit(**KERNEL_OPTIONS)
def _fill_part(part, parts, next_band, mode, write_color, band_height, n_bands, band_start,
               bins, tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes, face_offset,
               lights, material, view, camera, unproject, background, color, zbuf, face_id,
               dirty, gbuf, gface, gspan, rowwork, clear, far_key, edge_tolerance):
    """:func:`fill_triangles` for part ``part`` of ``parts``: the bands it claims from
    ``next_band`` ((1,) int64, 0 on entry), with scratch copy ``part``; a wireframe's lines
    drawn after each band's faces."""
    # (ROW_SHADING: the built-in kernels; a module compiled for a user's shader never draws a
    # wireframe, rasterkern.render draws those with the built-in ones, and with the constant
    # False there Numba leaves the lines out of its compile)
    _fill_bands(part, next_band, mode, write_color, band_height, n_bands, band_start, bins,
                (tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes), face_offset,
                (lights, material, view, camera, unproject, background),
                (color, zbuf, face_id, dirty), (gbuf, gface, gspan, rowwork), clear, far_key,
                edge_tolerance, ROW_SHADING)


@njit(**KERNEL_OPTIONS)
def _fill_part_solid(part, parts, next_band, mode, write_color, band_height, n_bands,
                     band_start, bins, tri_face, tri_xy, tri_rows, tri_flags, tri_normal,
                     tri_planes, face_offset, lights, material, view, camera, unproject,
                     background, color, zbuf, face_id, dirty, gbuf, gface, gspan, rowwork,
                     clear, far_key, edge_tolerance):
    """:func:`_fill_part` without a wireframe's lines, for every other mode: ~1.5 s less to
    compile, which a scene without a wireframe (the built-in one, say) never spends."""
    _fill_bands(part, next_band, mode, write_color, band_height, n_bands, band_start, bins,
                (tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes), face_offset,
                (lights, material, view, camera, unproject, background),
                (color, zbuf, face_id, dirty), (gbuf, gface, gspan, rowwork), clear, far_key,
                edge_tolerance, False)


@njit(cache=True, error_model="numpy", inline="always")
def _fill_bands(part, next_band, mode, write_color, band_height, n_bands, band_start, bins,
                tris, face_offset, shading, frame, scratch, clear, far_key, edge_tolerance,
                lines):
    """The body of both fill kernels: ``tris`` the six tri_* arrays, ``shading`` (lights,
    material, view, camera, unproject, background), ``frame`` (color, zbuf, face_id, dirty),
    ``scratch`` (gbuf, gface, gspan, rowwork) (tuples: a call of over 30 arguments is not
    inlined); ``lines`` a constant, whether a wireframe's lines are compiled in."""
    tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes = tris
    lights, material, view, camera, unproject, background = shading
    color, zbuf, face_id, dirty = frame
    gbuf, gface, gspan, rowwork = scratch
    # each part claims the next band as it finishes one: a band's cost varies with what covers
    # it (an object's pixels are rarely evenly spread), and a part that started late or was
    # held up by another process takes fewer; a band's pixels depend on the band alone
    while True:
        bnd = take_next(next_band)
        if bnd >= n_bands:
            break
        if clear != NO_CLEAR:
            row0 = bnd * band_height
            clear_rows(row0, min(row0 + band_height, zbuf.shape[0]), color, zbuf, face_id,
                       background, far_key, dirty, clear == CLEAR_ALL)
        fill_band(mode, write_color, clear != NO_CLEAR, bnd, band_height, band_start, bins,
                  tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes, face_offset,
                  lights, material, view, camera, unproject, background, color, zbuf, face_id,
                  dirty, gbuf[part], gface[part], gspan[part], rowwork[part])
        if lines and mode == WIREFRAME:
            edges_band(bnd, band_height, band_start, bins, tri_face, tri_xy, tri_flags,
                       tri_planes, face_offset, edge_tolerance, color, zbuf, face_id, dirty)


# A band is a call from the raster kernel's loop, not inlined into it: one call per band costs
# nothing measurable, and inlined (into the parallel loop the kernel then was) it took 9.8 s
# instead of 6.0 s to compile (bench/NOTES.md).
@njit(cache=True, error_model="numpy")
def fill_band(mode, write_color, cleared, bnd, band_height, band_start, bins,
              tri_face, tri_xy, tri_rows, tri_flags, tri_normal, tri_planes, face_offset,
              lights, material, view, camera, unproject, background, color, zbuf, face_id,
              dirty, gbuf, gface, gspan, rowwork):
    """Rasterise the triangles binned to band ``bnd`` — the work of one thread. PHONG calls
    ``pixel_shader`` per covered pixel (the built-in reflection model here; a module compiled
    for a user's shader imports that one instead, see :mod:`rasterkern.shader_kernels`).

    Args:
        mode: FLAT, GOURAUD or PHONG (WIREFRAME fills depth only, for hidden-line removal), or
            AUTO: each triangle with the algorithm setup recorded in its flags (so one frame,
            even one object, mixes the three, each triangle running its own span loop).
        write_color: if False the surface is an invisible occluder (hidden-line wireframe): it
            writes depth, the ``background`` colour (3,) and face_id -1, so whatever it hides is
            hidden whichever object came first.
        cleared: this call cleared the frame (the frame's first fill): every pixel still holds
            the background and face id -1, so an occluder writes depth only.
        band_height: rows per band; band_start: (n_bands + 1,) and bins: (E,) int32 from binning.
        tri_*: the setup records (see :mod:`rasterkern.triangle_setup`).
        face_offset: added to face indices written to ``face_id`` (objects share one buffer).
        lights, material, view: packed reflection-model inputs; camera: packed shader camera;
        unproject: (UNPROJECTION_SIZE,) float32 from :func:`pack_unprojection`.
        color: (H, W, 3) float32, zbuf: (H, W) float32 depth keys (larger is nearer),
        face_id: (H, W) int32 — updated in place, rows of this band only.
        dirty: (H, 2) int32 per row, the columns [lo, hi) written since the last clear — widened
            here so the next clear can stop there.
        gbuf: (band_height, 7, W) float32, gface: (band_height, W) int32, gspan: (band_height, 2)
            int32 — the band's G-buffer for Phong (see below); gface is all -1 on entry and exit.
            rowwork: (13, W) float32 scratch for the row shading.

    Phong is deferred: the span loops step N·q and, where the depth test passes, store the
    pixel's N·q in ``gbuf`` (rows 0-2; under POSITION_INTERPOLATED also P·q and q, rows 3-5
    and 6, else q is the depth key) and its face id in ``gface``; once every triangle of the
    band is in, each surviving pixel is shaded once, along whole rows of the band, at the
    position its depth gives (or the one stored). Each pixel is shaded once however many
    triangles covered it, and the shading loop runs over long rows instead of spans of a few
    pixels.
    """
    height = zbuf.shape[0]
    width = zbuf.shape[1]
    store_p = unproject[0] == POSITION_INTERPOLATED
    band_first = bnd * band_height
    band_end = min(band_first + band_height, height)
    # a deferred band of few triangles in slices of SUB_BAND_ROWS rows, each rasterised and
    # shaded before the next: its large triangles would fill the whole band's G-buffer
    # (band_height x 7 x W floats, 1.7 MB at 1920 wide), too large for the cache, and going
    # over a few triangles once per slice costs nothing. A row is drawn and shaded the same
    # way in either case, so the image is the same.
    slice_rows = band_height
    if ((mode == PHONG or mode == AUTO)
            and band_start[bnd + 1] - band_start[bnd] <= SUB_BAND_TRIANGLES):
        slice_rows = min(SUB_BAND_ROWS, band_height)
    for band_lo in range(band_first, band_end, slice_rows):
        band_hi = min(band_lo + slice_rows, band_end)
        deferred = False
        if mode == PHONG or mode == AUTO:
            for r in range(band_hi - band_lo):
                gspan[r, 0] = width
                gspan[r, 1] = 0
        k_end = band_start[bnd + 1]
        for k in range(band_start[bnd], k_end):
            if k + PREFETCH_AHEAD < k_end:
                ahead = np.int64(bins[k + PREFETCH_AHEAD])
                _prefetch_record(ahead, tri_xy, tri_face, tri_flags, tri_planes)
                prefetch(tri_rows, 2 * ahead)
                if mode == PHONG or mode == AUTO:
                    prefetch(tri_normal, 3 * ahead)
            t = bins[k]
            row0 = max(tri_rows[t, 0], band_lo)
            row1 = min(tri_rows[t, 1], band_hi)
            if row0 >= row1:
                continue
            tmode = mode if mode != AUTO else (tri_flags[t] >> MODE_SHIFT) & 7
            x0 = tri_xy[t, 0]
            y0 = tri_xy[t, 1]
            x1 = tri_xy[t, 2]
            y1 = tri_xy[t, 3]
            x2 = tri_xy[t, 4]
            y2 = tri_xy[t, 5]
            ox, oy = plane_origin(x0, y0, width, height)
            s02, s01, s12, long_left = edge_slopes(x0, y0, x1, y1, x2, y2)
            fid = np.int32(tri_face[t] + face_offset) if write_color else np.int32(-1)
            # the face normal stands in for a Phong pixel's normal that has no direction (setup
            # writes it for Phong triangles only)
            fnx = tri_normal[t, 0] if tmode == PHONG else _ZERO
            fny = tri_normal[t, 1] if tmode == PHONG else _ZERO
            fnz = tri_normal[t, 2] if tmode == PHONG else _ZERO
            # no normal interpolated across it can lack a direction (see setup's NORMALS_AGREE)
            agree = (tri_flags[t] & NORMALS_AGREE) != 0
            for row in range(row0, row1):
                xs, xe = row_span(row, x0, y0, x1, y1, s02, s01, s12, long_left, width)
                if xs >= xe:
                    continue
                yc = row + 0.5
                if xs < dirty[row, 0]:
                    dirty[row, 0] = xs
                if xe > dirty[row, 1]:
                    dirty[row, 1] = xe
                # (the pixel loops count with an unsigned x, 0 <= xs < xe here: a signed index is
                # checked for a negative value at every access, see rasterkern.parallel.share)
                ddx = np.float32(xs + 0.5 - ox)
                ddy = np.float32(yc - oy)
                # the buffers are indexed [row, x], not through views of the row: a view made per
                # span (a few pixels) costs reference counting that outweighs the span's pixels
                key = tri_planes[t, 0, 0] + tri_planes[t, 0, 1] * ddx + tri_planes[t, 0, 2] * ddy
                dkey = tri_planes[t, 0, 1]
                if not write_color and cleared:
                    # nothing but the background under it yet: depth is all an occluder changes
                    for x in range(np.uint64(xs), np.uint64(xe)):
                        if key > zbuf[row, x]:
                            zbuf[row, x] = key
                        key += dkey
                elif not write_color:
                    for x in range(np.uint64(xs), np.uint64(xe)):
                        if key > zbuf[row, x]:
                            zbuf[row, x] = key
                            face_id[row, x] = fid
                            color[row, x, 0] = background[0]
                            color[row, x, 1] = background[1]
                            color[row, x, 2] = background[2]
                        key += dkey
                elif tmode == FLAT:
                    r = tri_planes[t, 2, 0]
                    g = tri_planes[t, 3, 0]
                    b = tri_planes[t, 4, 0]
                    for x in range(np.uint64(xs), np.uint64(xe)):
                        if key > zbuf[row, x]:
                            zbuf[row, x] = key
                            face_id[row, x] = fid
                            color[row, x, 0] = r
                            color[row, x, 1] = g
                            color[row, x, 2] = b
                        key += dkey
                elif tmode == GOURAUD:
                    # q is either the depth key itself (perspective-correct with a perspective
                    # camera: setup copies the key's plane, so the two step through the same
                    # values, bit for bit) or 1 (affine, or orthographic: its plane is
                    # (1, 0, 0), 1 at every pixel, and I·1 is I exactly): q is not stepped
                    ir = tri_planes[t, 2, 0] + tri_planes[t, 2, 1] * ddx + tri_planes[t, 2, 2] * ddy
                    ig = tri_planes[t, 3, 0] + tri_planes[t, 3, 1] * ddx + tri_planes[t, 3, 2] * ddy
                    ib = tri_planes[t, 4, 0] + tri_planes[t, 4, 1] * ddx + tri_planes[t, 4, 2] * ddy
                    dir_ = tri_planes[t, 2, 1]
                    dig = tri_planes[t, 3, 1]
                    dib = tri_planes[t, 4, 1]
                    for x in range(np.uint64(xs), np.uint64(xe)):
                        if key > zbuf[row, x]:
                            zbuf[row, x] = key
                            face_id[row, x] = fid
                            iq = _ONE if store_p else _ONE / key
                            color[row, x, 0] = ir * iq
                            color[row, x, 1] = ig * iq
                            color[row, x, 2] = ib * iq
                        key += dkey
                        ir += dir_
                        ig += dig
                        ib += dib
                else:  # PHONG: step N·q (and q, P·q), store them for the pixels that pass
                    deferred = True
                    grow = row - band_lo
                    if xs < gspan[grow, 0]:
                        gspan[grow, 0] = xs
                    if xe > gspan[grow, 1]:
                        gspan[grow, 1] = xe
                    q = tri_planes[t, 1, 0] + tri_planes[t, 1, 1] * ddx + tri_planes[t, 1, 2] * ddy
                    dq = tri_planes[t, 1, 1]
                    nx = tri_planes[t, 2, 0] + tri_planes[t, 2, 1] * ddx + tri_planes[t, 2, 2] * ddy
                    ny = tri_planes[t, 3, 0] + tri_planes[t, 3, 1] * ddx + tri_planes[t, 3, 2] * ddy
                    nz = tri_planes[t, 4, 0] + tri_planes[t, 4, 1] * ddx + tri_planes[t, 4, 2] * ddy
                    dnx = tri_planes[t, 2, 1]
                    dny = tri_planes[t, 3, 1]
                    dnz = tri_planes[t, 4, 1]
                    if agree and not store_p:
                        # no interpolated normal here can lack a direction: store N·q as
                        # stepped, and leave the division by q to the row pass (vectorised;
                        # q is 1/w there, the depth key itself, bit for bit)
                        for x in range(np.uint64(xs), np.uint64(xe)):
                            if key > zbuf[row, x]:
                                zbuf[row, x] = key
                                face_id[row, x] = fid
                                gface[grow, x] = fid
                                gbuf[grow, 0, x] = nx
                                gbuf[grow, 1, x] = ny
                                gbuf[grow, 2, x] = nz
                            key += dkey
                            nx += dnx
                            ny += dny
                            nz += dnz
                    else:
                        # P·q too where it is interpolated (affine interpolation or an
                        # orthographic camera, q = 1; the position's planes exist only then,
                        # slots 5-7)
                        px = py = pz = dpx = dpy = dpz = _ZERO
                        if store_p:
                            px = (tri_planes[t, 5, 0] + tri_planes[t, 5, 1] * ddx
                                  + tri_planes[t, 5, 2] * ddy)
                            py = (tri_planes[t, 6, 0] + tri_planes[t, 6, 1] * ddx
                                  + tri_planes[t, 6, 2] * ddy)
                            pz = (tri_planes[t, 7, 0] + tri_planes[t, 7, 1] * ddx
                                  + tri_planes[t, 7, 2] * ddy)
                            dpx = tri_planes[t, 5, 1]
                            dpy = tri_planes[t, 6, 1]
                            dpz = tri_planes[t, 7, 1]
                        for x in range(np.uint64(xs), np.uint64(xe)):
                            if key > zbuf[row, x]:
                                zbuf[row, x] = key
                                face_id[row, x] = fid
                                gface[grow, x] = fid
                                # divide by q here, so the length test applies to N itself
                                # at any depth (and N·q cannot overflow when squared); stored
                                # times q again for the row pass to divide (q = 1 where P is
                                # stored, and row 6 holds it; else q is the depth key)
                                iq = _ONE / q
                                mx = nx * iq
                                my = ny * iq
                                mz = nz * iq
                                if not mx * mx + my * my + mz * mz > _MIN_NORMAL2:
                                    mx = fnx
                                    my = fny
                                    mz = fnz
                                gbuf[grow, 0, x] = mx * q
                                gbuf[grow, 1, x] = my * q
                                gbuf[grow, 2, x] = mz * q
                                if store_p:
                                    gbuf[grow, 6, x] = q
                                    gbuf[grow, 3, x] = px * iq
                                    gbuf[grow, 4, x] = py * iq
                                    gbuf[grow, 5, x] = pz * iq
                            key += dkey
                            q += dq
                            nx += dnx
                            ny += dny
                            nz += dnz
                            px += dpx
                            py += dpy
                            pz += dpz
        if deferred:
            # under auto a row's Phong pixels lie between Gouraud and flat ones: gather them first
            _shade_deferred(band_lo, band_hi, mode == AUTO, lights, material, view, camera,
                            unproject, color, zbuf, face_id, gbuf, gface, gspan, rowwork)


@njit(cache=True, error_model="numpy", inline="always")
def _renormalised(mx, my, mz):
    """Phong's interpolated normal made unit length again; one shorter than _MIN_NORMAL (the
    face normal stored in its place is unit length already, a zero one has no direction) is
    returned as it is."""
    len2 = mx * mx + my * my + mz * mz
    inv = _ONE / math.sqrt(len2) if len2 > _MIN_NORMAL2 else _ONE
    return mx * inv, my * inv, mz * inv


@njit(cache=True, error_model="numpy", inline="always")
def _surface_point(xn, yx, yy, yz, w, u):
    """The position a pixel shows under POSITION_FROM_DEPTH (:func:`pack_unprojection`
    ``u``): its centre's NDC x ``xn``, its row's yn·U (``yx, yy, yz``) and w, the inverse of
    its depth key: eye + w·(F + xn·R + yn·U), relative to the shading origin (where that is
    the eye, 0 in ``u``, the sum is w·(F + xn·R + yn·U) exactly: its rounding is relative to
    the distance from the eye, not to the scene's distance from the world's origin)."""
    return (u[1] + w * (u[4] + xn * u[7] + yx),
            u[2] + w * (u[5] + xn * u[8] + yy),
            u[3] + w * (u[6] + xn * u[9] + yz))


@njit(cache=True, error_model="numpy", inline="always")
def _shade_deferred(band_lo, band_hi, compact, lights, material, view, camera, unproject, color,
                    zbuf, face_id, gbuf, gface, gspan, rowwork):
    """Shade the band's G-buffer pixels still showing the face that stored them (a nearer
    flat or Gouraud triangle of an auto-shaded object may have covered them since), and mark
    the G-buffer empty again. N is renormalised here (a stored face normal, which stood in for
    an interpolated normal with no direction, is already unit length); P is found from the
    pixel's depth (or divided by q where it was interpolated). ``compact``: gather the
    surviving pixels of a row before shading them (else the row is shaded from its first to its
    last stored column, which is cheaper when nearly all of them survive)."""
    store_p = unproject[0] == POSITION_INTERPOLATED
    for grow in range(band_hi - band_lo):
        lo = gspan[grow, 0]
        hi = gspan[grow, 1]
        if lo >= hi:
            continue
        row = band_lo + grow
        gb = gbuf[grow]
        gf = gface[grow]
        frow = face_id[row]
        crow = color[row]
        zrow = zbuf[row]
        yn = unproject[15] + unproject[16] * np.float32(row)
        yx = yn * unproject[10]
        yy = yn * unproject[11]
        yz = yn * unproject[12]
        if ROW_SHADING:
            gather = False
            if compact:
                # how many of the row's stored columns still show their G-buffer face: where
                # most do (a row of Phong triangles), shading the whole stored span in place
                # is cheaper than gathering them first
                k = 0
                for x in range(np.uint64(lo), np.uint64(hi)):
                    fid = gf[x]
                    k += 1 if (fid >= 0) & (fid == frow[x]) else 0
                gather = k * _GATHER_BELOW_DEN < (hi - lo) * _GATHER_BELOW_NUM
            if gather:
                # move the pixels still showing their G-buffer face to the front of the row,
                # lo .. lo + k - 1 (gface there keeps each one's column: those entries were
                # read already), so that only those are shaded
                k = 0
                for x in range(np.uint64(lo), np.uint64(hi)):
                    fid = gf[x]
                    if fid >= 0:
                        gf[x] = -1
                        if fid == frow[x]:
                            d = lo + k
                            gb[0, d] = gb[0, x]
                            gb[1, d] = gb[1, x]
                            gb[2, d] = gb[2, x]
                            if store_p:
                                gb[3, d] = gb[3, x]
                                gb[4, d] = gb[4, x]
                                gb[5, d] = gb[5, x]
                                gb[6, d] = gb[6, x]
                            else:  # (rows 3, 6 free: the pixel's column and depth key)
                                gb[3, d] = np.float32(x)  # (exact: columns < 2**24)
                                gb[6, d] = zrow[x]
                            gf[d] = x
                            k += 1
                end = lo + k
            else:
                end = hi
            # the columns shaded: lo .. end - 1 and the few after them (within the row) that
            # make their number a multiple of the vector loops' width; nothing takes their
            # results (see reflection.padded_end)
            end_pad = padded_end(lo, end, zrow.shape[0], ROW_PAD)
            gx = gb[0, lo:end_pad]  # views from lo, indexed from 0: vectorisable (see shade_rows)
            gy = gb[1, lo:end_pad]
            gz = gb[2, lo:end_pad]
            wx = gb[3, lo:end_pad]
            wy = gb[4, lo:end_pad]
            wz = gb[5, lo:end_pad]
            # q: row 6 where P is stored (and under a gather), else the depth key; 1/q goes to
            # a scratch row (a loop that wrote it over q, from the same array, would not
            # vectorise: LLVM runs its scalar version when the two overlap)
            qs = gb[6, lo:end_pad] if store_p or gather else zrow[lo:end_pad]
            iqs = rowwork[0, lo:end_pad]
            # (two loops: few enough views in each that LLVM's overlap checks stay cheap and
            # it vectorises them)
            for x in range(end_pad - lo):
                iq = _ONE / qs[x]
                iqs[x] = iq
                gx[x], gy[x], gz[x] = _renormalised(gx[x] * iq, gy[x] * iq, gz[x] * iq)
            if store_p:
                for x in range(end_pad - lo):
                    wx[x] = wx[x] * iqs[x]
                    wy[x] = wy[x] * iqs[x]
                    wz[x] = wz[x] * iqs[x]
            elif gather:  # (the column the gather put in row 3)
                for x in range(end_pad - lo):
                    xn = unproject[13] + unproject[14] * wx[x]
                    wx[x], wy[x], wz[x] = _surface_point(xn, yx, yy, yz, iqs[x], unproject)
            else:
                for x in range(end_pad - lo):
                    xn = unproject[13] + unproject[14] * np.float32(lo + x)
                    wx[x], wy[x], wz[x] = _surface_point(xn, yx, yy, yz, iqs[x], unproject)
            out = rowwork[10:13]
            shade_rows(gb, np.int64(lo), np.int64(end_pad), lights, material, view, rowwork[0:10],
                       out)  # (int64 like the other callers: one compiled version)
            if gather:
                for d in range(lo, end):
                    x = gf[d]
                    gf[d] = -1
                    crow[x, 0] = out[0, d]
                    crow[x, 1] = out[1, d]
                    crow[x, 2] = out[2, d]
            else:
                # every column of the row was shaded; only the pixels still showing their
                # G-buffer face take the result
                for x in range(np.uint64(lo), np.uint64(hi)):
                    fid = gf[x]
                    if fid >= 0:
                        gf[x] = -1
                        if fid == frow[x]:
                            crow[x, 0] = out[0, x]
                            crow[x, 1] = out[1, x]
                            crow[x, 2] = out[2, x]
        else:
            for x in range(np.uint64(lo), np.uint64(hi)):
                fid = gf[x]
                if fid < 0:
                    continue
                gf[x] = -1
                if fid != frow[x]:
                    continue
                iq = _ONE / (gb[6, x] if store_p else zrow[x])
                ux, uy, uz = _renormalised(gb[0, x] * iq, gb[1, x] * iq, gb[2, x] * iq)
                if store_p:
                    wx = gb[3, x] * iq
                    wy = gb[4, x] * iq
                    wz = gb[5, x] * iq
                else:
                    xn = unproject[13] + unproject[14] * np.float32(x)
                    wx, wy, wz = _surface_point(xn, yx, yy, yz, iq, unproject)
                vx, vy, vz = view_vector(wx, wy, wz, view)
                r, g, b = pixel_shader((ux, uy, uz), (wx, wy, wz), (vx, vy, vz),
                                       lights, material, camera)
                crow[x, 0] = r
                crow[x, 1] = g
                crow[x, 2] = b


def draw_edges(band_height, n_bands, band_start, bins, tri_face, tri_xy, tri_rows, tri_flags,
               tri_planes, face_offset, depth_tolerance, color, zbuf, face_id, dirty) -> None:
    """Draw the mesh edges of every binned triangle as one-pixel lines in the triangle's colour
    (plane slots 2..4), depth-tested against what ``zbuf`` holds with a relative tolerance so a
    line on its own surface is visible. A line pixel's depth key is its triangle's plane at
    the pixel centre (the value the surface itself has there), but no nearer than the key of
    the triangle's nearest corner (plane slot 1): the centre may lie off the triangle, and
    there the plane of a triangle seen almost edge-on (gradients of its whole depth range per
    pixel fraction) would put the line far nearer than any point of it. (A key farther than
    the triangle's farthest corner is left as it is: raised to it, it would show lines behind
    nearer surfaces that the plane hides.) Where the key is nearer than ``zbuf``'s, the line
    writes it: later objects are depth-tested against the lines, and the frame's depth there
    is the line's.

    A line steps along its major axis one pixel at a time: for a steep edge, the pixel whose
    column holds the edge's x at each row centre; for a shallow one, the pixel whose row holds
    the edge's y at each column centre. An edge shared by two triangles is drawn twice, with
    the same pixels and nearly the same keys; each band's triangles are drawn in submission
    order by the one thread that owns the band, so which of the two a pixel names is the same
    whatever the number of threads.
    """
    run_parts(_edges_part, band_height, n_bands, band_start, bins, tri_face, tri_xy, tri_rows,
              tri_flags, tri_planes, face_offset, depth_tolerance, color, zbuf, face_id, dirty)


@njit(**KERNEL_OPTIONS)
def _edges_part(part, parts, band_height, n_bands, band_start, bins, tri_face, tri_xy, tri_rows,
                tri_flags, tri_planes, face_offset, depth_tolerance, color, zbuf, face_id, dirty):
    """:func:`draw_edges` for part ``part`` of ``parts``: bands part, part + parts, ..."""
    for bnd in range(part, n_bands, parts):
        edges_band(bnd, band_height, band_start, bins, tri_face, tri_xy, tri_flags, tri_planes,
                   face_offset, depth_tolerance, color, zbuf, face_id, dirty)


@njit(cache=True, error_model="numpy")
def edges_band(bnd, band_height, band_start, bins, tri_face, tri_xy, tri_flags, tri_planes,
               face_offset, depth_tolerance, color, zbuf, face_id, dirty):
    """Draw the mesh edges of the triangles binned to band ``bnd``, within its rows (see
    :func:`draw_edges`)."""
    height = zbuf.shape[0]
    width = zbuf.shape[1]
    band_lo = bnd * band_height
    band_hi = min(band_lo + band_height, height)
    k_end = band_start[bnd + 1]
    for k in range(band_start[bnd], k_end):
        if k + PREFETCH_AHEAD < k_end:
            _prefetch_record(np.int64(bins[k + PREFETCH_AHEAD]), tri_xy, tri_face,
                             tri_flags, tri_planes)
        t = bins[k]
        flags = tri_flags[t]
        planes = tri_planes[t]
        fid = np.int32(tri_face[t] + face_offset)
        ox, oy = plane_origin(tri_xy[t, 0], tri_xy[t, 1], width, height)
        # the nearest a line of the triangle may be (see draw_edges; setup writes it in the
        # slot q has in other modes)
        key_hi = planes[1, 0]
        for e in range(3):
            bit, ia, ib = edge_corners(e)
            if (flags & bit) == 0:
                continue
            xa = tri_xy[t, 2 * ia]
            ya = tri_xy[t, 2 * ia + 1]
            xb = tri_xy[t, 2 * ib]
            yb = tri_xy[t, 2 * ib + 1]
            _draw_line(xa, ya, xb, yb, ox, oy, planes, key_hi, fid,
                       band_lo, band_hi, width, depth_tolerance, color, zbuf, face_id,
                       dirty)


# Two ways to inline a helper. Numba's inline="always" copies the helper's IR into every caller
# before typing: fine for small helpers, but a large one copied into a parallel loop makes
# Numba's parallel-loop passes take seconds longer. forceinline=True compiles the helper once
# and leaves the inlining to LLVM; _nrt=False drops the reference counting Numba adds around
# the arrays a called function uses, which LLVM does not remove after inlining (left in, it
# made the wireframe 40 % slower). Only for helpers that allocate nothing (bench/NOTES.md,
# "Compile time: helpers inlined by LLVM").
@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _draw_line(xa, ya, xb, yb, ox, oy, planes, key_hi, fid, band_lo, band_hi, width, tol,
               color, zbuf, face_id, dirty):
    dx = xb - xa
    dy = yb - ya
    r = planes[2, 0]
    g = planes[3, 0]
    b = planes[4, 0]
    if abs(dy) >= abs(dx):
        if dy == 0.0:
            return
        if ya > yb:
            xa, ya, xb, yb = xb, yb, xa, ya
        row0 = max(_ceil_int(ya - 0.5), band_lo)
        row1 = min(_ceil_int(yb - 0.5), band_hi)
        slope = (xb - xa) / (yb - ya)
        for row in range(row0, row1):
            yc = row + 0.5
            x = xa + (yc - ya) * slope
            col = int(math.floor(x))
            if col < 0 or col >= width:
                continue
            _plot(np.uint64(row), np.uint64(col), ox, oy, planes, key_hi, fid, r, g, b,
                  tol, color, zbuf, face_id, dirty)
    else:
        if xa > xb:
            xa, ya, xb, yb = xb, yb, xa, ya
        col0 = max(_ceil_int(xa - 0.5), 0)
        col1 = min(_ceil_int(xb - 0.5), width)
        slope = (yb - ya) / (xb - xa)
        # only the columns whose row falls in this band
        for col in range(col0, col1):
            xc = col + 0.5
            y = ya + (xc - xa) * slope
            row = int(math.floor(y))
            if row < band_lo or row >= band_hi:
                continue
            _plot(np.uint64(row), np.uint64(col), ox, oy, planes, key_hi, fid, r, g, b,
                  tol, color, zbuf, face_id, dirty)


@njit(cache=True, error_model="numpy", forceinline=True, _nrt=False)
def _plot(row, col, ox, oy, planes, key_hi, fid, r, g, b, tol, color, zbuf, face_id, dirty):
    # the depth of the triangle's plane (origin ox, oy) at the pixel centre: the same value its
    # own surface wrote there, so a visible edge passes however steeply the surface recedes;
    # no nearer than the triangle's nearest corner (see draw_edges)
    key = min(planes[0, 0] + planes[0, 1] * np.float32(col + 0.5 - ox)
              + planes[0, 2] * np.float32(row + 0.5 - oy), key_hi)
    z = zbuf[row, col]
    if key + tol * abs(key) >= z:
        # (a store either way: on its own surface the line's key is as often above the
        # surface's as below, and a branch on that mispredicts)
        zbuf[row, col] = max(key, z)
        color[row, col, 0] = r
        color[row, col, 1] = g
        color[row, col, 2] = b
        face_id[row, col] = fid
        c = np.int64(col)
        if c < dirty[row, 0]:
            dirty[row, 0] = c
        if c + 1 > dirty[row, 1]:
            dirty[row, 1] = c + 1


def clear_buffers(color, zbuf, face_id, background, far_key, dirty, everything) -> None:
    """Reset the frame buffer: colour to ``background`` (3,), depth keys to ``far_key``
    (anything not nearer than the far plane fails the depth test), face ids to -1.

    Only the columns ``dirty[row]`` = [lo, hi) written since the last clear are reset, unless
    ``everything``; afterwards every row is marked clean (lo = W, hi = 0). (A frame's first
    raster call does this itself, band by band, see :func:`fill_triangles`; this is for a frame
    without one.)
    """
    run_parts(_clear_part, color, zbuf, face_id, background, far_key, dirty, everything)


@njit(**KERNEL_OPTIONS)
def _clear_part(part, parts, color, zbuf, face_id, background, far_key, dirty, everything):
    """:func:`clear_buffers` for part ``part`` of ``parts``: rows part, part + parts, ..."""
    height = zbuf.shape[0]
    # rows dealt round-robin: the written rows of a frame are usually one contiguous block
    for row in range(part, height, parts):
        clear_rows(row, row + 1, color, zbuf, face_id, background, far_key, dirty, everything)


@njit(cache=True, error_model="numpy")
def clear_rows(row0, row1, color, zbuf, face_id, background, far_key, dirty, everything):
    """:func:`clear_buffers` for the rows row0 .. row1 - 1."""
    width = zbuf.shape[1]
    # (the background in locals: read from an array, it could be the colour buffer itself as
    # far as LLVM knows, and was loaded again for every pixel, in a loop it did not vectorise)
    r = background[0]
    g = background[1]
    b = background[2]
    for row in range(row0, row1):
        lo = 0 if everything else max(dirty[row, 0], 0)
        hi = width if everything else min(dirty[row, 1], width)
        for x in range(np.uint64(lo), np.uint64(hi)):
            zbuf[row, x] = far_key
            face_id[row, x] = -1
        for x in range(np.uint64(lo), np.uint64(hi)):
            color[row, x, 0] = r
            color[row, x, 1] = g
            color[row, x, 2] = b
        dirty[row, 0] = width
        dirty[row, 1] = 0
