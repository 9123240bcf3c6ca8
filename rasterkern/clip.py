"""Clipping in homogeneous clip space.

A triangle is cut against the near plane (z >= -w) so that nothing behind the eye reaches the
raster, and against a guard band (|x| <= Gx·w, |y| <= Gy·w, a fixed number of pixels outside
the screen on every side) so that screen
coordinates stay small enough for float arithmetic to be exact where it matters. The far plane
and the screen edges are handled later and more cheaply: a triangle wholly outside one of them
is rejected here, the rest is cut per pixel (depth test against the far value, span clamping).

Clipped vertices carry barycentric weights relative to the original triangle, so every
attribute (position, normal, Gouraud intensity) is interpolated linearly in clip space — which is
exactly what perspective-correct interpolation of the unclipped triangle would give.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# A clipped triangle has at most 3 + 5 vertices (one more per plane that cuts it).
MAX_POLY = 8

# Outcode bits of a clip-space vertex.
NEAR = 1
FAR = 2
LEFT = 4
RIGHT = 8
BOTTOM = 16
TOP = 32
GUARD = 64  # outside the guard band on some side


def clip_scratch(copies: int) -> np.ndarray:
    """Work space for clipping, one copy per thread: (copies, 8, MAX_POLY, 4) float64. In a
    copy w, w[0] and w[2] are :func:`clip_triangle`'s ``poly`` and ``tmp_poly``, w[1] and w[3]
    its ``bary`` and ``tmp_bary`` (three columns used), and w[4] holds per polygon vertex its
    screen x and y and (as 0/1) its ``edge`` and ``tmp_edge`` flags; w[5] and w[6] keep a
    face cut by the near plane alone while its fan's triangles are cut by the guard band, and
    w[7, 0] is a guard band that cuts nothing (affine interpolation, see
    :func:`rasterkern.triangle_setup.near_polygon`)."""
    return np.empty((copies, 8, MAX_POLY, 4), np.float64)


@njit(cache=True, error_model="numpy", inline="always")
def outcode(x, y, z, w, guard):
    """Bit set of the clip planes a clip-space vertex (x, y, z, w) lies outside of; ``guard``
    the guard band (Gx, Gy). Written with selects only, so that a loop over many vertices
    vectorises."""
    gx = guard[0] * w
    gy = guard[1] * w
    return ((NEAR if z < -w else 0) | (FAR if z > w else 0)
            | (LEFT if x < -w else 0) | (RIGHT if x > w else 0)
            | (BOTTOM if y < -w else 0) | (TOP if y > w else 0)
            | (GUARD if (x < -gx) | (x > gx) | (y < -gy) | (y > gy) else 0))


@njit(cache=True, error_model="numpy")
def _plane_distance(p, k, guard, v):
    # k: 0 near (z + w), 1 x <= Gx w, 2 x >= -Gx w, 3 y <= Gy w, 4 y >= -Gy w
    if k == 0:
        return v[p, 2] + v[p, 3]
    if k == 1:
        return guard[0] * v[p, 3] - v[p, 0]
    if k == 2:
        return guard[0] * v[p, 3] + v[p, 0]
    if k == 3:
        return guard[1] * v[p, 3] - v[p, 1]
    return guard[1] * v[p, 3] + v[p, 1]


@njit(cache=True, error_model="numpy")
def _onto_plane(poly, m, k, guard):
    """Put vertex ``m`` exactly on clip plane ``k`` (see :func:`_plane_distance`): the crossing
    is interpolated between corners that can be 1e12 times farther out than the plane, whose
    rounding would leave it off the plane by more than the guard band is wide; on the plane, a
    later plane's cut between two such vertices keeps their coordinate exactly."""
    if k == 0:
        poly[m, 2] = -poly[m, 3]
    elif k == 1:
        poly[m, 0] = guard[0] * poly[m, 3]
    elif k == 2:
        poly[m, 0] = -guard[0] * poly[m, 3]
    elif k == 3:
        poly[m, 1] = guard[1] * poly[m, 3]
    else:
        poly[m, 1] = -guard[1] * poly[m, 3]


@njit(cache=True, error_model="numpy")
def clip_triangle(c0, c1, c2, guard, poly, bary, edge, tmp_poly, tmp_bary, tmp_edge):
    """Sutherland–Hodgman clip of one triangle against the near plane and the guard band.

    Args:
        c0, c1, c2: (4,) float64 clip-space corners.
        guard: the guard band (Gx, Gy), in units of w.
        poly, tmp_poly: (MAX_POLY, 4) float64 scratch/output clip-space vertices.
        bary, tmp_bary: (MAX_POLY, 3) float64 barycentric weights w.r.t. (c0, c1, c2).
        edge, tmp_edge: (MAX_POLY,) bool, or float 0/1 (views of :func:`clip_scratch`): edge
            k -> k+1 lies on an edge of the original triangle.
    Returns:
        n, the number of polygon vertices left in ``poly``/``bary``/``edge`` (0 if nothing
        remains; otherwise 3..MAX_POLY).
    """
    for j in range(4):
        poly[0, j] = c0[j]
        poly[1, j] = c1[j]
        poly[2, j] = c2[j]
    for i in range(3):
        for j in range(3):
            bary[i, j] = 1.0 if i == j else 0.0
        edge[i] = True
    n = 3
    for k in range(5):
        # does any vertex lie outside this plane?
        outside = False
        for p in range(n):
            if _plane_distance(p, k, guard, poly) < 0.0:
                outside = True
                break
        if not outside:
            continue
        m = 0
        for p in range(n):
            q = p + 1 if p + 1 < n else 0
            dp = _plane_distance(p, k, guard, poly)
            dq = _plane_distance(q, k, guard, poly)
            if dp >= 0.0:
                for j in range(4):
                    tmp_poly[m, j] = poly[p, j]
                for j in range(3):
                    tmp_bary[m, j] = bary[p, j]
                tmp_edge[m] = edge[p]
                m += 1
                if dq < 0.0:
                    # leaving: the crossing point, computed from the inside vertex so the edge
                    # shared with a neighbour triangle is cut at exactly the same point
                    t = dp / (dp - dq)
                    for j in range(4):
                        tmp_poly[m, j] = poly[p, j] + t * (poly[q, j] - poly[p, j])
                    _onto_plane(tmp_poly, m, k, guard)
                    for j in range(3):
                        tmp_bary[m, j] = bary[p, j] + t * (bary[q, j] - bary[p, j])
                    tmp_edge[m] = False  # runs along the clip plane
                    m += 1
            elif dq >= 0.0:
                # entering: again measured from the inside vertex q
                t = dq / (dq - dp)
                for j in range(4):
                    tmp_poly[m, j] = poly[q, j] + t * (poly[p, j] - poly[q, j])
                _onto_plane(tmp_poly, m, k, guard)
                for j in range(3):
                    tmp_bary[m, j] = bary[q, j] + t * (bary[p, j] - bary[q, j])
                tmp_edge[m] = edge[p]
                m += 1
        n = m
        for p in range(n):
            for j in range(4):
                poly[p, j] = tmp_poly[p, j]
            for j in range(3):
                bary[p, j] = tmp_bary[p, j]
            edge[p] = tmp_edge[p]
        if n < 3:
            return 0
    return n
