"""Vertex stage: object space to world, clip and screen space, one parallel pass over the vertices.

For Gouraud shading the reflection model is also evaluated here, once per vertex (not once per
triangle corner): the intensities the raster kernels interpolate.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit

from .clip import outcode
from .parallel import KERNEL_OPTIONS, run_claiming, take_block
from .reflection import row_scratch, shade_rows, view_vector
from .shaders import phong as vertex_shader  # SHADER-IMPORT
# True for the built-in model: vertices are shaded in blocks by reflection.shade_rows
# (vectorised); False in the modules compiled for a user's shader, which call vertex_shader
# once per vertex (see rasterkern.shader_kernels).
ROW_SHADING = True  # SHADER-ROWS
# Vertices per block of the row-shaded path (claimed by the parts as they go), and the scratch
# copies, one per part (at most VERTEX_GROUPS parts take blocks: ``scratch`` is
# (VERTEX_GROUPS, ROW_SCRATCH_ROWS, VERTEX_BLOCK) float32).
VERTEX_BLOCK = 256
VERTEX_GROUPS = 16
# The vertex transform hands out vertices in blocks of this many (claimed by the parts as they
# go, see rasterkern.parallel.take_next).
TRANSFORM_BLOCK = 2048

_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)


@njit(cache=True, error_model="numpy", inline="always")
def _row(m, r):
    """Row r of the 4x4 matrix m, as a tuple (held in registers by the vertex loop: read from
    the array, the stores to the outputs, which might alias it, would make each vertex load it
    again)."""
    return m[r, 0], m[r, 1], m[r, 2], m[r, 3]


@njit(cache=True, error_model="numpy", inline="always")
def _affine_row(row, x, y, z):
    """A matrix row (:func:`_row`) applied to the point (x, y, z, 1)."""
    return row[0] * x + row[1] * y + row[2] * z + row[3]


@njit(cache=True, error_model="numpy", inline="always")
def _vertex_of(flat, j):
    """Vertex j's three values in a flat (V·3,) view."""
    return flat[3 * j], flat[3 * j + 1], flat[3 * j + 2]


def transform_vertices(positions, normals, model, normal_matrix, clip_matrix, width, height, guard,
                       world_out, normal_out, clip_out, screen_out, code_out,
                       with_normals: bool = True, code_union=None, origin=None) -> int:
    """Transform every vertex, and project it to the screen once for all the faces that share
    it (one kernel launch for both: a launch costs ~0.1 ms of waking the threads).

    Args:
        positions: (V, 3) float64 object-space positions.
        normals: (V, 3) float64 object-space unit normals (zero rows allowed).
        model: (4, 4) float64 object-to-world matrix (affine).
        normal_matrix: (3, 3) float64 inverse-transpose of the model's linear part.
        clip_matrix: (4, 4) float64 world-to-clip matrix (projection @ view).
        width, height: image size in pixels.
        guard: the guard band (Gx, Gy) of :mod:`rasterkern.clip`.
        with_normals: transform the normals too; False leaves ``normal_out`` as it was (flat
            and wireframe triangles read no vertex normal: a third of the bytes this pass moves).
        origin: (3,) float64 shading origin the positions in ``world_out`` are taken from (see
            :mod:`rasterkern.reflection`: the renderer's built-in kernels shade an object relative
            to its bounds' point nearest the eye), subtracted in float64 before the rounding to
            float32; None: the world's.
    Outputs (preallocated):
        world_out: (V, 3) float32 world positions − ``origin``.
        normal_out: (V, 3) float32 world unit normals (zero where the input was zero).
        clip_out: (V, 4) float64 clip-space positions.
        screen_out: (V, 2) float64 screen position (pixels, row 0 at the top); meaningless for
            vertices outside the near plane or the guard band (their faces are clipped first).
        code_out: (V,) int32 clip-plane outcode (see :func:`rasterkern.clip.outcode`).
        code_union: (T,) int32 scratch, T at least the number of threads (allocated here if
            None): each part's union of the codes.
    Returns the union of every vertex's code (0: the whole mesh lies inside the view volume).
    """
    if code_union is None:
        code_union = np.zeros(numba.get_num_threads(), np.int32)
    code_union[:] = 0
    origin = np.zeros(3) if origin is None else np.ascontiguousarray(origin, dtype=np.float64)
    # (the kernel reads and writes flat views: see _transform_part)
    run_claiming(_transform_part, _flat_in(positions), _flat_in(normals), model, normal_matrix,
                 clip_matrix, width, height, guard, bool(with_normals), origin,
                 _flat(world_out, 3), _flat(normal_out, 3), _flat(clip_out, 4),
                 _flat(screen_out, 2), code_out, code_union)
    return int(np.bitwise_or.reduce(code_union))


def _flat(a: np.ndarray, columns: int) -> np.ndarray:
    """The (V, columns) C-contiguous array ``a`` (an output) as a flat (V·columns,) view."""
    if a.ndim != 2 or a.shape[1] != columns or not a.flags.c_contiguous:
        raise ValueError(f"expected a C-contiguous (V, {columns}) output array, got shape "
                         f"{a.shape}" + ("" if a.flags.c_contiguous else " (not contiguous)"))
    return a.reshape(-1)


def _flat_in(a: np.ndarray) -> np.ndarray:
    """The (V, 3) input ``a`` as a flat (V·3,) view (of a C-contiguous copy if it is not)."""
    return _flat(np.ascontiguousarray(a), 3)


@njit(**KERNEL_OPTIONS)
def _transform_part(part, parts, next_block, positions, normals, model, normal_matrix,
                    clip_matrix, width, height, guard, with_normals, origin, world_out,
                    normal_out, clip_out, screen_out, code_out, code_union):
    """:func:`transform_vertices` for part ``part`` of ``parts``: the blocks of
    TRANSFORM_BLOCK vertices it claims from ``next_block``
    (:func:`rasterkern.parallel.take_next`). The (V, k) arrays come flat, (V·k,): indexed as
    k·i + c with k a constant, their rows are groups LLVM can load and store whole, and the
    loops vectorise. Three loops, each with few enough arrays that LLVM's checks for overlap
    between them stay within its limit (one loop writing all five did not vectorise), and
    every branch a select: the vertex transform took 0.5x the time (bench/NOTES.md), the same
    arithmetic, bit for bit."""
    m0, m1, m2 = _row(model, 0), _row(model, 1), _row(model, 2)
    p0, p1, p2, p3 = _row(clip_matrix, 0), _row(clip_matrix, 1), _row(clip_matrix, 2), \
        _row(clip_matrix, 3)
    n0 = (normal_matrix[0, 0], normal_matrix[0, 1], normal_matrix[0, 2])
    n1 = (normal_matrix[1, 0], normal_matrix[1, 1], normal_matrix[1, 2])
    n2 = (normal_matrix[2, 0], normal_matrix[2, 1], normal_matrix[2, 2])
    band = (guard[0], guard[1])
    ox, oy, oz = origin[0], origin[1], origin[2]
    fw = np.float64(width)
    fh = np.float64(height)
    nv = positions.shape[0] // 3
    union = np.int32(0)
    while True:
        lo, hi = take_block(next_block, TRANSFORM_BLOCK, nv)
        if lo >= hi:
            break
        n = hi - lo
        # (views from the block's first vertex, indexed from 0: an index Numba sees is never
        # negative needs no wrap-around test, see rasterkern.parallel.share)
        pos = positions[3 * lo:3 * hi]
        wo = world_out[3 * lo:3 * hi]
        co = clip_out[4 * lo:4 * hi]
        so = screen_out[2 * lo:2 * hi]
        for j in range(n):
            x, y, z = _vertex_of(pos, j)
            wx = _affine_row(m0, x, y, z)
            wy = _affine_row(m1, x, y, z)
            wz = _affine_row(m2, x, y, z)
            # (relative to the shading origin in float64: rounded to float32 only after it)
            wo[3 * j] = wx - ox
            wo[3 * j + 1] = wy - oy
            wo[3 * j + 2] = wz - oz
            cx = _affine_row(p0, wx, wy, wz)
            cy = _affine_row(p1, wx, wy, wz)
            cw = _affine_row(p3, wx, wy, wz)
            co[4 * j] = cx
            co[4 * j + 1] = cy
            co[4 * j + 2] = _affine_row(p2, wx, wy, wz)
            co[4 * j + 3] = cw
            # (a vertex at or behind the eye has no screen position: its faces are clipped)
            ahead = cw > 0.0
            inv = 1.0 / cw
            sx = (cx * inv + 1.0) * 0.5 * fw
            sy = (1.0 - cy * inv) * 0.5 * fh
            so[2 * j] = sx if ahead else 0.0
            so[2 * j + 1] = sy if ahead else 0.0
        codes = code_out[lo:hi]
        for j in range(n):
            code = outcode(co[4 * j], co[4 * j + 1], co[4 * j + 2], co[4 * j + 3], band)
            codes[j] = code
            union |= code
        if not with_normals:
            continue
        nin = normals[3 * lo:3 * hi]
        nout = normal_out[3 * lo:3 * hi]
        for j in range(n):
            nx, ny, nz = _vertex_of(nin, j)
            mx = n0[0] * nx + n0[1] * ny + n0[2] * nz
            my = n1[0] * nx + n1[1] * ny + n1[2] * nz
            mz = n2[0] * nx + n2[1] * ny + n2[2] * nz
            length = np.sqrt(mx * mx + my * my + mz * mz)
            has_length = length > 0.0
            d = length if has_length else 1.0
            nout[3 * j] = mx / d if has_length else mx
            nout[3 * j + 1] = my / d if has_length else my
            nout[3 * j + 2] = mz / d if has_length else mz
    code_union[part] = union


def shade_vertices(world, normals, sign, lights, material, view, camera, scratch,
                   intensity_out) -> None:
    """Gouraud's per-vertex intensities: ``vertex_shader`` at every vertex (the built-in
    reflection model here, evaluated a block of vertices at a time; a module compiled for a
    user's shader imports that one instead and calls it per vertex).

    Args:
        world: (V, 3) float32 positions (relative to the shading origin ``lights`` and ``view``
            were packed for: see :mod:`rasterkern.reflection`).  normals: (V, 3) float32 unit
            normals.
        sign: float32, +1 for the front side, -1 to light the back side (normals flipped).
        lights, material, view: packed as in :mod:`rasterkern.reflection`; camera: packed
            shader camera (:func:`rasterkern.shaders.pack_camera`).
        scratch: (VERTEX_GROUPS, ROW_SCRATCH_ROWS, VERTEX_BLOCK) float32 work space
            (:func:`rasterkern.reflection.row_scratch`).
    Output:
        intensity_out: (V, 3) float32 reflected intensity at each vertex.
    """
    run_claiming(_shade_part, *shade_part_args(world, normals, sign, lights, material, view,
                                                camera, scratch, intensity_out))


def shade_part_args(world, normals, sign, lights, material, view, camera, scratch,
                    intensity_out) -> tuple:
    """:func:`shade_vertices`' arguments as its part kernel (this module's, or one compiled for
    a shader) takes them: the (V, 3) arrays as flat views (as the transform's: the copies to
    and from the scratch rows vectorise)."""
    return (_flat_in(world), _flat_in(normals), sign, lights, material, view, camera, scratch,
            _flat(intensity_out, 3))


@njit(**KERNEL_OPTIONS)
def _shade_part(part, parts, next_block, world, normals, sign, lights, material, view, camera,
                scratch, intensity_out):
    """:func:`shade_vertices` for part ``part`` of ``parts``: the blocks of VERTEX_BLOCK
    vertices it claims from ``next_block`` (:func:`rasterkern.parallel.take_next`), row-shaded
    in scratch copy ``part`` (at most VERTEX_GROUPS parts take blocks), or shaded one vertex
    at a time (a per-vertex shader). The (V, 3) arrays come flat (see _transform_part)."""
    nv = world.shape[0] // 3
    if ROW_SHADING:
        if part >= VERTEX_GROUPS:  # (more parts than scratch copies: this one takes none)
            return
        g, work, out = row_scratch(scratch[part])
        g0, g1, g2, g3, g4, g5 = g[0], g[1], g[2], g[3], g[4], g[5]
        r_out, g_out, b_out = out[0], out[1], out[2]
        while True:
            lo, hi = take_block(next_block, VERTEX_BLOCK, nv)
            if lo >= hi:
                break
            count = hi - lo
            nb = normals[3 * lo:3 * hi]
            wb = world[3 * lo:3 * hi]
            for k in range(count):
                nx, ny, nz = _vertex_of(nb, k)
                g0[k] = sign * nx
                g1[k] = sign * ny
                g2[k] = sign * nz
            for k in range(count):
                g3[k], g4[k], g5[k] = _vertex_of(wb, k)
            shade_rows(g, np.int64(0), np.int64(count), lights, material, view, work, out)
            ob = intensity_out[3 * lo:3 * hi]
            for k in range(count):
                ob[3 * k] = r_out[k]
                ob[3 * k + 1] = g_out[k]
                ob[3 * k + 2] = b_out[k]
        return
    while True:
        lo, hi = take_block(next_block, VERTEX_BLOCK, nv)
        if lo >= hi:
            break
        nb = normals[3 * lo:3 * hi]
        wb = world[3 * lo:3 * hi]
        ob = intensity_out[3 * lo:3 * hi]
        for k in range(hi - lo):
            px, py, pz = _vertex_of(wb, k)
            nx, ny, nz = _vertex_of(nb, k)
            vx, vy, vz = view_vector(px, py, pz, view)
            r, g, b = vertex_shader((sign * nx, sign * ny, sign * nz), (px, py, pz),
                                    (vx, vy, vz), lights, material, camera)
            ob[3 * k] = r
            ob[3 * k + 1] = g
            ob[3 * k + 2] = b
