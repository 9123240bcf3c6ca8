"""Automatic shading: for each triangle the cheapest algorithm whose error stays within τ.

``shading="auto"`` (tolerance ``tau``, default half an 8-bit level, 0.5/255 of full intensity)
classifies every triangle in the setup stage, in parallel over the faces, as flat, Gouraud or
Phong, and the raster kernels then run the three algorithms side by side in one frame.

The bound. Everything below is evaluated per triangle in float64 from world-space data.

* A cone of normals: axis m = normalise(n_a + n_b + n_c + n_f) over the three vertex normals and
  the face normal, half-angle θ_N the largest angle from m to any of them. Every normal Phong
  interpolates (a normalised convex combination of the vertex normals) and flat's face normal lie
  inside it (the cone is convex while θ_N < 90°; wider triangles go to Phong).
* Light and view directions: with centroid c and radius r (largest distance from c to a corner),
  the direction to a point light at distance d varies by at most θ_L = asin(r/d) over the
  triangle, the direction to the eye by θ_V = asin(r/d_eye); directional lights and
  orthographic cameras have θ = 0.
* So over the triangle the angle between N and L lies within α0 ± (θ_N + θ_L), and the angle
  between R and V within β0 ± (2θ_N + θ_L + θ_V) (R turns twice as fast as N), α0 and β0 being
  the angles at the cone axis and centroid. This brackets N·L and R·V, hence each light's diffuse
  term kd·C·Ii·max(N·L, 0) and specular term ks·S·Ii·max(R·V, 0)^n, hence the intensity: every
  value flat, Gouraud or Phong produce on the triangle lies in [I_lo, I_hi].

Choice, per triangle:
* **flat** when I_hi − I_lo < τ (per channel). Proven: flat and Phong both lie in the bracket.
* **Gouraud** when  Σ_lights Ii·(kd·C·E_diff + ks·S·(S_hi − S_lo)) < τ,  where the specular
  bracket is again proven, and E_diff bounds how far the interpolated diffuse term is from
  Phong's. For a directional light with N·L > 0 on the whole triangle, Gouraud interpolates
  n_i·L linearly, which is exactly M·L for the unnormalised interpolated normal M, while Phong
  takes M·L/|M|; since |M| >= cos θ_N, the difference is at most (N·L)_max·(1/cos θ_N − 1):
  proven. For a point light L also varies across the triangle; Gouraud's interpolation of
  n_i·L_i then misses the product of the two variations and the curvature of normalising L, and
  E_diff is the second-order estimate (N·L)_max·(1/cos θ_N − 1) + θ_N·θ_L + θ_L²/2, unless the
  diffuse bracket itself is smaller (which is proven). Triangles that needed an estimate are counted as
  *estimated* rather than *proven* in the frame info.
* **Phong** otherwise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

DEFAULT_TAU = 0.5 / 255.0

CHOSE_FLAT = 1
CHOSE_GOURAUD = 2
CHOSE_PHONG = 3


@njit(cache=True, error_model="numpy")
def _angle(ax, ay, az, bx, by, bz):
    """Angle between two unit vectors, robust near 0 and pi."""
    c = ax * bx + ay * by + az * bz
    if c >= 1.0:
        return 0.0
    if c <= -1.0:
        return math.pi
    return math.acos(c)


@njit(cache=True, error_model="numpy")
def _unit(x, y, z):
    length = math.sqrt(x * x + y * y + z * z)
    if length > 0.0:
        return x / length, y / length, z / length, length
    return 0.0, 0.0, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def _cos_range(a0, spread):
    """[min, max] of cos(a) for a in [a0 - spread, a0 + spread] (a clipped to [0, pi])."""
    lo_angle = a0 - spread
    hi_angle = a0 + spread
    if lo_angle < 0.0:
        lo_angle = 0.0
    if hi_angle > math.pi:
        hi_angle = math.pi
    return math.cos(hi_angle), math.cos(lo_angle)


@njit(cache=True, parallel=True, error_model="numpy")
def classify_faces(faces, counts, world, normals, lights, material, view, tau, choice, proven):
    """Pick flat, Gouraud or Phong for every face that reaches the raster (counts[f] > 0).

    Args:
        faces: (F, 3) int32.  counts: (F,) from the setup's first pass (0: not drawn).
        world: (V, 3) float32 world positions.  normals: (V, 3) float32 unit world normals.
        lights, material, view: packed reflection-model inputs (see reflection.py).
        tau: the tolerance, in intensity units (full intensity = 1).
    Outputs:
        choice: (F,) int8 CHOSE_FLAT / CHOSE_GOURAUD / CHOSE_PHONG (0 for faces not drawn).
        proven: (F,) bool, False where the Gouraud decision rests on the point-light estimate.
    """
    kd = np.float64(material[1])
    ks = np.float64(material[2])
    n_exp = np.float64(material[3])
    for f in prange(faces.shape[0]):
        choice[f] = 0
        proven[f] = True
        if counts[f] == 0:
            continue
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
        cx = (ax + bx + qx) / 3.0
        cy = (ay + by + qy) / 3.0
        cz = (az + bz + qz) / 3.0
        r = max(math.sqrt((ax - cx) ** 2 + (ay - cy) ** 2 + (az - cz) ** 2),
                max(math.sqrt((bx - cx) ** 2 + (by - cy) ** 2 + (bz - cz) ** 2),
                    math.sqrt((qx - cx) ** 2 + (qy - cy) ** 2 + (qz - cz) ** 2)))
        fx, fy, fz, flen = _unit((by - ay) * (qz - az) - (bz - az) * (qy - ay),
                                 (bz - az) * (qx - ax) - (bx - ax) * (qz - az),
                                 (bx - ax) * (qy - ay) - (by - ay) * (qx - ax))
        # view direction at the centroid, and the side the camera sees
        if view[3] != 0.0:
            vx = np.float64(view[0])
            vy = np.float64(view[1])
            vz = np.float64(view[2])
            theta_v = 0.0
        else:
            vx, vy, vz, dist_eye = _unit(view[0] - cx, view[1] - cy, view[2] - cz)
            theta_v = math.pi if dist_eye <= r else math.asin(r / dist_eye)
        sign = -1.0 if (fx * vx + fy * vy + fz * vz) < 0.0 else 1.0
        # the cone of normals
        mx = sign * (fx + normals[a, 0] + normals[b, 0] + normals[c, 0])
        my = sign * (fy + normals[a, 1] + normals[b, 1] + normals[c, 1])
        mz = sign * (fz + normals[a, 2] + normals[b, 2] + normals[c, 2])
        mx, my, mz, mlen = _unit(mx, my, mz)
        if mlen == 0.0 or flen == 0.0:
            choice[f] = CHOSE_PHONG
            continue
        theta_n = _angle(mx, my, mz, sign * fx, sign * fy, sign * fz)
        theta_vertex = 0.0
        for v in (a, b, c):
            nx, ny, nz, nlen = _unit(np.float64(normals[v, 0]), np.float64(normals[v, 1]),
                                     np.float64(normals[v, 2]))
            if nlen == 0.0:
                theta_vertex = math.pi
            else:
                theta_vertex = max(theta_vertex, _angle(mx, my, mz, sign * nx, sign * ny, sign * nz))
        theta_n = max(theta_n, theta_vertex)
        if theta_n >= 0.5 * math.pi:
            choice[f] = CHOSE_PHONG
            continue
        inv_cos_vertex = 1.0 / math.cos(theta_vertex)
        # per channel: bracket width (flat) and Gouraud error bound
        flat_r = 0.0
        flat_g = 0.0
        flat_b = 0.0
        gour_r = 0.0
        gour_g = 0.0
        gour_b = 0.0
        estimated = False
        for i in range(lights.shape[0]):
            if lights[i, 0] == 0.0:
                lx, ly, lz, dist = _unit(lights[i, 1] - cx, lights[i, 2] - cy, lights[i, 3] - cz)
                theta_l = math.pi if dist <= r else math.asin(r / dist)
            else:
                lx = np.float64(lights[i, 1])
                ly = np.float64(lights[i, 2])
                lz = np.float64(lights[i, 3])
                theta_l = 0.0
            if theta_l >= math.pi:
                lx, ly, lz = mx, my, mz  # the light touches the triangle: any direction
            alpha0 = _angle(mx, my, mz, lx, ly, lz)
            nl_lo, nl_hi = _cos_range(alpha0, theta_n + theta_l)
            d_lo = max(nl_lo, 0.0)
            d_hi = max(nl_hi, 0.0)
            # R at the axis, then the bracket of R·V
            ml = mx * lx + my * ly + mz * lz
            rx = 2.0 * ml * mx - lx
            ry = 2.0 * ml * my - ly
            rz = 2.0 * ml * mz - lz
            rx, ry, rz, rlen = _unit(rx, ry, rz)
            beta0 = _angle(rx, ry, rz, vx, vy, vz)
            rv_lo, rv_hi = _cos_range(beta0, 2.0 * theta_n + theta_l + theta_v)
            if d_hi <= 0.0:
                s_lo = 0.0
                s_hi = 0.0
            else:
                s_hi = max(rv_hi, 0.0) ** n_exp if rv_hi > 0.0 or n_exp == 0.0 else 0.0
                s_lo = max(rv_lo, 0.0) ** n_exp if (rv_lo > 0.0 or n_exp == 0.0) and nl_lo > 0.0 else 0.0
            diff_range = d_hi - d_lo
            spec_range = s_hi - s_lo
            if nl_lo > 0.0:
                lin = d_hi * (inv_cos_vertex - 1.0)
                if theta_l > 0.0:
                    estimate = lin + theta_vertex * theta_l + 0.5 * theta_l * theta_l
                    if estimate < diff_range:
                        lin = estimate
                        estimated = True
                    else:
                        lin = diff_range
                diff_err = min(lin, diff_range)
            else:
                diff_err = diff_range
            ir = np.float64(lights[i, 4])
            ig = np.float64(lights[i, 5])
            ib = np.float64(lights[i, 6])
            flat_r += ir * (kd * material[4] * diff_range + ks * material[7] * spec_range)
            flat_g += ig * (kd * material[5] * diff_range + ks * material[8] * spec_range)
            flat_b += ib * (kd * material[6] * diff_range + ks * material[9] * spec_range)
            gour_r += ir * (kd * material[4] * diff_err + ks * material[7] * spec_range)
            gour_g += ig * (kd * material[5] * diff_err + ks * material[8] * spec_range)
            gour_b += ib * (kd * material[6] * diff_err + ks * material[9] * spec_range)
        if max(flat_r, max(flat_g, flat_b)) < tau:
            choice[f] = CHOSE_FLAT
        elif max(gour_r, max(gour_g, gour_b)) < tau:
            choice[f] = CHOSE_GOURAUD
            proven[f] = not estimated
        else:
            choice[f] = CHOSE_PHONG
