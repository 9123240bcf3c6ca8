"""Analytic reference images: ray-cast true surfaces, shade with exact normals (float64).

One ray per pixel centre. Rays are built by unprojecting the pixel centre's NDC points at
z = -1 (near plane) and z = +1 (far plane) through ``inverse(proj @ view)``, so the
reference follows whatever camera matrices the rasterizer is given (OpenGL conventions of
the project spec: row 0 at the top, pixel (i, j) centre at screen (j + 0.5, i + 0.5)).
A ray is ``P(t) = near_point + t * (far_point - near_point)``; a surface point is visible
for ``0 <= t < 1`` (on or beyond the near plane, in front of the far plane).

Surfaces (:class:`Sphere`, :class:`Torus`, :class:`Ellipsoid`) expose

* ``intersect(origins (N, 3), dirs (N, 3), t_min=0, t_max=inf) -> t (N,)``: the smallest
  ``t`` with ``t_min <= t < t_max`` where ``origins + t * dirs`` is on the surface (the
  first crossing of the surface), ``inf`` for a miss. ``dirs`` need not be unit; ``t`` is
  in units of ``|dirs|``.
* ``normal(points (N, 3)) -> (N, 3)``: exact unit outward normal.
* ``implicit(points (N, 3)) -> (N,)``: a signed function, negative inside, zero on the
  surface, in world units (exact signed distance for the sphere and the torus; for the
  ellipsoid ``(|q / radii| - 1) * min(radii)``, a distance-like scale).

The reflection model (:func:`shade`) is the spec's local model, evaluated exactly:
``I = ka Ia C + sum_i Ii (kd C max(N.L, 0) + ks S max(R.V, 0)^n)``, ``R = 2 (N.L) N - L``,
specular 0 where ``N.L <= 0``, ``R.V`` clamped to ``<= 1``, ``0^0 = 1``; no attenuation.

The torus has its axis along +Z (as :func:`rasterkern.primitives.torus`). Its quartic is
solved per ray without ``numpy.roots``: the ray parameter is shifted to the point of
closest approach to the centre (which removes the cubic term and keeps coefficients
O(1)), restricted to the chord inside the bounding sphere, and the real roots are isolated
by a derivative cascade (inflection points in closed form -> critical points by bracketed
Newton on the cubic -> first sign change of the quartic -> bracketed Newton), followed by
one Newton step on the exact signed distance. Hits are accurate to ~1e-14 * major_radius
away from grazing incidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Protocol, Sequence

import numpy as np

__all__ = [
    "Surface",
    "Sphere",
    "Torus",
    "Ellipsoid",
    "surface_for",
    "look_at",
    "perspective",
    "orthographic",
    "pixel_rays",
    "shade",
    "render_analytic",
    "MATERIAL_KEYS",
]

#: Keys a material mapping must provide (extra keys are ignored).
MATERIAL_KEYS: tuple[str, ...] = ("ka", "kd", "ks", "shininess", "color", "specular_color")

_CHUNK = 1 << 16  # rays per batch in render_analytic (bounds temporary memory)


# --------------------------------------------------------------------------- small helpers


def _vec3(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr


def _positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}") from None
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def _rays(origins: Any, dirs: Any) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    o, d = np.broadcast_arrays(o, d)
    if o.ndim != 2 or o.shape[1] != 3:
        raise ValueError(f"origins/dirs must have shape (N, 3), got {o.shape}")
    return o, d


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.sqrt(_dot(v, v))[..., None]


def _select_root(t0: np.ndarray, t1: np.ndarray, hit: np.ndarray, t_min: Any, t_max: Any) -> np.ndarray:
    """First of the ordered roots t0 <= t1 with t >= t_min, kept if < t_max; else inf."""
    t = np.where(t0 >= t_min, t0, t1)
    ok = hit & (t >= t_min) & (t < t_max)
    return np.where(ok, t, np.inf)


def _quadric_hits(oc: np.ndarray, d: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both roots of |oc + t d| = radius (t0 <= t1), and the hit mask.

    Uses the closest-approach point (foot) for the discriminant, which is accurate at
    grazing incidence and for distant origins.
    """
    a = _dot(d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = -_dot(oc, d) / a
        foot = oc + tc[:, None] * d
        dist = np.sqrt(_dot(foot, foot))
        h2 = (radius - dist) * (radius + dist)
        hit = (h2 >= 0.0) & (a > 0.0)
        dt = np.sqrt(np.where(hit, h2, 0.0) / a)
    return tc - dt, tc + dt, hit


# --------------------------------------------------------------------------- surfaces


class Surface(Protocol):
    """What :func:`render_analytic` needs from a surface."""

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: Any = 0.0, t_max: Any = np.inf) -> np.ndarray: ...

    def normal(self, points: np.ndarray) -> np.ndarray: ...

    def implicit(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Sphere:
    """Sphere of ``radius`` (world units) around ``center`` (3,)."""

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3("center", self.center))
        object.__setattr__(self, "radius", _positive("radius", self.radius))

    def intersect(self, origins: Any, dirs: Any, t_min: Any = 0.0, t_max: Any = np.inf) -> np.ndarray:
        """Nearest ``t`` in ``[t_min, t_max)`` with ``|o + t d - center| = radius``; (N,), inf = miss."""
        o, d = _rays(origins, dirs)
        t0, t1, hit = _quadric_hits(o - self.center, d, self.radius)
        return _select_root(t0, t1, hit, t_min, t_max)

    def normal(self, points: Any) -> np.ndarray:
        """Unit outward normal (N, 3) at ``points`` (N, 3)."""
        return _normalize(np.asarray(points, dtype=np.float64) - self.center)

    def implicit(self, points: Any) -> np.ndarray:
        """Signed distance (N,) in world units (negative inside)."""
        q = np.asarray(points, dtype=np.float64) - self.center
        return np.sqrt(_dot(q, q)) - self.radius


@dataclass(frozen=True)
class Ellipsoid:
    """Axis-aligned ellipsoid with semi-axes ``radii`` (3,) around ``center`` (3,)."""

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radii: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.7, 0.5]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3("center", self.center))
        radii = _vec3("radii", self.radii)
        if not np.all(radii > 0.0):
            raise ValueError(f"radii must be > 0, got {self.radii!r}")
        object.__setattr__(self, "radii", radii)

    def intersect(self, origins: Any, dirs: Any, t_min: Any = 0.0, t_max: Any = np.inf) -> np.ndarray:
        """Nearest ``t`` in ``[t_min, t_max)`` on the ellipsoid; (N,), inf = miss."""
        o, d = _rays(origins, dirs)
        # Affine map to the unit sphere leaves the ray parameter unchanged.
        t0, t1, hit = _quadric_hits((o - self.center) / self.radii, d / self.radii, 1.0)
        return _select_root(t0, t1, hit, t_min, t_max)

    def normal(self, points: Any) -> np.ndarray:
        """Unit outward normal ``normalize((x/a^2, y/b^2, z/c^2))`` (N, 3)."""
        q = np.asarray(points, dtype=np.float64) - self.center
        return _normalize(q / (self.radii * self.radii))

    def implicit(self, points: Any) -> np.ndarray:
        """``(|q / radii| - 1) * min(radii)`` (N,): zero on the surface, negative inside."""
        q = (np.asarray(points, dtype=np.float64) - self.center) / self.radii
        return (np.sqrt(_dot(q, q)) - 1.0) * float(self.radii.min())


@dataclass(frozen=True)
class Torus:
    """Ring torus around the +Z axis through ``center``: tube of radius ``minor_radius``
    whose centre circle has radius ``major_radius`` in the plane ``z = center.z``."""

    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    major_radius: float = 1.0
    minor_radius: float = 0.35

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3("center", self.center))
        R = _positive("major_radius", self.major_radius)
        r = _positive("minor_radius", self.minor_radius)
        if not r < R:
            raise ValueError(f"minor_radius must be < major_radius, got {r!r} >= {R!r}")
        object.__setattr__(self, "major_radius", R)
        object.__setattr__(self, "minor_radius", r)

    # -- geometry
    def implicit(self, points: Any) -> np.ndarray:
        """Exact signed distance ``sqrt((rho - R)^2 + z^2) - r`` (N,), world units."""
        q = np.asarray(points, dtype=np.float64) - self.center
        rho = np.hypot(q[..., 0], q[..., 1])
        return np.hypot(rho - self.major_radius, q[..., 2]) - self.minor_radius

    def quartic(self, points: Any) -> np.ndarray:
        """The implicit quartic ``(|q|^2 + R^2 - r^2)^2 - 4 R^2 (x^2 + y^2)`` (N,)."""
        q = np.asarray(points, dtype=np.float64) - self.center
        R, r = self.major_radius, self.minor_radius
        k = _dot(q, q) + R * R - r * r
        return k * k - 4.0 * R * R * (q[..., 0] ** 2 + q[..., 1] ** 2)

    def normal(self, points: Any) -> np.ndarray:
        """Unit outward normal (N, 3): from the nearest point of the centre circle."""
        q = np.asarray(points, dtype=np.float64) - self.center
        rho = np.hypot(q[..., 0], q[..., 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(rho > 0.0, self.major_radius / rho, 0.0)
        n = q.copy()
        n[..., 0] -= s * q[..., 0]
        n[..., 1] -= s * q[..., 1]
        return _normalize(n)

    def intersect(self, origins: Any, dirs: Any, t_min: Any = 0.0, t_max: Any = np.inf) -> np.ndarray:
        """First ``t`` in ``[t_min, t_max)`` where the ray crosses the torus; (N,), inf = miss."""
        o, d = _rays(origins, dirs)
        n = o.shape[0]
        t_min = np.broadcast_to(np.asarray(t_min, dtype=np.float64), (n,))
        t_max = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (n,))
        out = np.full(n, np.inf)
        R, r = self.major_radius, self.minor_radius

        dn = np.sqrt(_dot(d, d))
        valid = dn > 0.0
        u = np.zeros_like(d)
        u[valid] = d[valid] / dn[valid, None]
        oc = (o - self.center) / R  # work in units of R (torus R = 1)
        rr = r / R
        tc = -_dot(oc, u)  # closest approach to the centre, units of R along u
        foot = oc + tc[:, None] * u  # perpendicular to u
        w = _dot(foot, foot)
        h2 = (1.0 + rr) ** 2 - w
        with np.errstate(invalid="ignore"):
            s_min = t_min * dn / R - tc
            s_max = t_max * dn / R - tc
        S = np.sqrt(np.maximum(h2, 0.0))
        lo = np.maximum(-S, s_min)
        hi = np.minimum(S, s_max)
        act = np.flatnonzero(valid & (h2 > 0.0) & (lo <= hi))
        if act.size == 0:
            return out

        u_a, f_a, lo_a, hi_a = u[act], foot[act], lo[act], hi[act]
        k = w[act] + 1.0 - rr * rr
        qz = u_a[:, 0] ** 2 + u_a[:, 1] ** 2
        m = f_a[:, 0] * u_a[:, 0] + f_a[:, 1] * u_a[:, 1]
        wxy = f_a[:, 0] ** 2 + f_a[:, 1] ** 2
        a2 = 2.0 * k - 4.0 * qz
        a1 = -8.0 * m
        a0 = k * k - 4.0 * wxy
        ones = np.ones_like(a2)
        zeros = np.zeros_like(a2)
        quart = np.stack([ones, zeros, a2, a1, a0], axis=1)  # s^4 + a2 s^2 + a1 s + a0
        cubic = np.stack([4.0 * ones, zeros, 2.0 * a2, a1], axis=1)  # derivative

        # Inflection points +-e (roots of 12 s^2 + 2 a2); cubic is monotone between them.
        e = np.sqrt(np.maximum(-a2 / 6.0, 0.0))
        bps = np.stack([lo_a, np.clip(-e, lo_a, hi_a), np.clip(e, lo_a, hi_a), hi_a], axis=1)
        # Critical points of the quartic inside [lo, hi] (missing ones -> left end of piece:
        # any extra breakpoint is harmless, the pieces stay monotone).
        crit = np.empty((act.size, 3))
        for j in range(3):
            a, b = bps[:, j], bps[:, j + 1]
            fa, fb = _horner(cubic, a), _horner(cubic, b)
            crit[:, j] = a  # also right when f'(a) == 0
            sel = np.flatnonzero((fa != 0.0) & (fb == 0.0))
            crit[sel, j] = b[sel]
            sel = np.flatnonzero(np.sign(fa) * np.sign(fb) < 0.0)
            if sel.size:
                crit[sel, j] = _bracketed_root(cubic[sel], a[sel], b[sel])

        pieces = np.concatenate([lo_a[:, None], crit, hi_a[:, None]], axis=1)
        pieces = np.maximum.accumulate(pieces, axis=1)  # guard ordering against rounding
        s_hit = np.full(act.size, np.nan)
        pending = np.ones(act.size, dtype=bool)
        f_left = _horner(quart, pieces[:, 0])
        zero_start = f_left == 0.0
        s_hit[zero_start] = pieces[zero_start, 0]
        pending &= ~zero_start
        for j in range(4):
            a, b = pieces[:, j], pieces[:, j + 1]
            fb = _horner(quart, b)
            fa = f_left
            cross = pending & (np.sign(fa) * np.sign(fb) < 0.0)
            sel = np.flatnonzero(cross)
            if sel.size:
                s_hit[sel] = _bracketed_root(quart[sel], a[sel], b[sel])
            pending &= ~cross
            exact = pending & (fb == 0.0) & (b > a)
            s_hit[exact] = b[exact]
            pending &= ~exact
            f_left = fb

        found = np.flatnonzero(~np.isnan(s_hit))
        if found.size == 0:
            return out
        s = s_hit[found]
        lo_f, hi_f = lo_a[found], hi_a[found]
        u_f, foot_f = u_a[found], f_a[found]
        # One Newton step on the exact signed distance (kept only if it helps).
        p = foot_f + s[:, None] * u_f
        g = _torus_sdf_unit(p, rr)
        nrm = self.normal(p * R + self.center)
        slope = _dot(nrm, u_f)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_new = s - g / slope
        ok = np.isfinite(s_new) & (np.abs(slope) > 1e-3) & (s_new >= lo_f) & (s_new < hi_f)
        if np.any(ok):
            g_new = _torus_sdf_unit(foot_f[ok] + s_new[ok, None] * u_f[ok], rr)
            better = np.zeros_like(ok)
            better[ok] = np.abs(g_new) < np.abs(g[ok])
            s = np.where(better, s_new, s)

        idx = act[found]
        t = (tc[idx] + s) * R / dn[idx]
        keep = (t >= t_min[idx]) & (t < t_max[idx])
        out[idx[keep]] = t[keep]
        return out


def _torus_sdf_unit(p: np.ndarray, rr: float) -> np.ndarray:
    rho = np.hypot(p[:, 0], p[:, 1])
    return np.hypot(rho - 1.0, p[:, 2]) - rr


def _horner(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Evaluate polynomials with per-row coefficients (M, deg+1), highest first, at x (M,)."""
    p = coeffs[:, 0].copy()
    for j in range(1, coeffs.shape[1]):
        p = p * x + coeffs[:, j]
    return p


def _horner_d(coeffs: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value and derivative of per-row polynomials at x."""
    p = coeffs[:, 0].copy()
    dp = np.zeros_like(p)
    for j in range(1, coeffs.shape[1]):
        dp = dp * x + p
        p = p * x + coeffs[:, j]
    return p, dp


def _bracketed_root(coeffs: np.ndarray, a: np.ndarray, b: np.ndarray, max_iter: int = 200) -> np.ndarray:
    """Root of each row's polynomial in [a, b], given a strict sign change at the ends.

    Safeguarded Newton (Newton step when it stays inside the bracket and shrinks fast
    enough, bisection otherwise), vectorised over rows on a shrinking working set;
    converges to the float64 precision of the polynomial evaluation.
    """
    fa = _horner(coeffs, a)
    neg_at_a = fa < 0.0
    # Orient so that f(lo) < 0 < f(hi).
    lo = np.where(neg_at_a, a, b)
    hi = np.where(neg_at_a, b, a)
    x = 0.5 * (a + b)
    dx_old = np.abs(b - a)
    dx = dx_old.copy()
    root = x.copy()
    idx = np.arange(x.size)
    c = coeffs
    eps = np.finfo(np.float64).eps
    noise_k = 2.0 * coeffs.shape[1] * eps
    for _ in range(max_iter):
        f, df = _horner_d(c, x)
        neg = f < 0.0
        lo = np.where(neg, x, lo)
        hi = np.where(neg, hi, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = x - f / df
        newton_ok = (
            np.isfinite(xn)
            & ((xn - lo) * (xn - hi) < 0.0)
            & (np.abs(2.0 * f) <= np.abs(dx_old * df))
        )
        x_next = np.where(newton_ok, xn, 0.5 * (lo + hi))
        dx_new = np.abs(x_next - x)
        tol = 2.0 * eps * np.maximum(1.0, np.abs(x))
        # |f| below the rounding-error bound of Horner's rule: x is as good as it gets.
        zero = np.abs(f) <= noise_k * _horner(np.abs(c), np.abs(x))
        done = zero | (dx_new <= tol) | (np.abs(hi - lo) <= tol)
        if np.any(done):
            root[idx[done]] = np.where(zero[done], x[done], x_next[done])
            keep = ~done
            idx, c = idx[keep], c[keep]
            x_next, lo, hi = x_next[keep], lo[keep], hi[keep]
            dx_old, dx_new = dx[keep], dx_new[keep]
        else:
            dx_old = dx
        x, dx = x_next, dx_new
        if idx.size == 0:
            break
    if idx.size:
        root[idx] = x
    return root


def surface_for(name: str, **params: Any) -> Sphere | Torus | Ellipsoid:
    """The true surface that :func:`rasterkern.primitives.make` ``(name, **params)``
    tessellates (icosphere / uv_sphere -> Sphere, torus -> Torus, ellipsoid -> Ellipsoid).

    Parameter names are checked like ``make``; tessellation-only parameters
    (subdivisions, rows, cols, segments) are accepted and do not affect the surface.
    """
    from . import primitives

    p = primitives.defaults(name)
    for key in params:
        if key not in p:
            raise ValueError(f"unknown parameter {key!r} for primitive {name!r} (value {params[key]!r})")
    p.update(params)
    if name in ("icosphere", "uv_sphere"):
        return Sphere(center=p["center"], radius=p["radius"])
    if name == "torus":
        return Torus(center=p["center"], major_radius=p["major_radius"], minor_radius=p["minor_radius"])
    if name == "ellipsoid":
        return Ellipsoid(center=p["center"], radii=p["radii"])
    raise ValueError(f"primitive {name!r} has no analytic surface")


# --------------------------------------------------------------------------- camera matrices


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float]) -> np.ndarray:
    """Spec view matrix (4, 4) float64: camera at ``eye`` looking at ``target``, -Z forward."""
    eye = _vec3("eye", eye)
    target = _vec3("target", target)
    up = _vec3("up", up)
    f = target - eye
    if not np.linalg.norm(f) > 0.0:
        raise ValueError("eye and target coincide")
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    if not np.linalg.norm(s) > 1e-12:
        raise ValueError("up is parallel to the viewing direction")
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    return np.array(
        [
            [s[0], s[1], s[2], -np.dot(s, eye)],
            [u[0], u[1], u[2], -np.dot(u, eye)],
            [-f[0], -f[1], -f[2], np.dot(f, eye)],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dtype=np.float64,
    )


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """Spec perspective projection (4, 4): vertical field of view in degrees,
    ``aspect = width / height``, ``0 < near < far`` in world units."""
    if not (0.0 < fov_y_deg < 180.0):
        raise ValueError(f"fov_y_deg must be in (0, 180), got {fov_y_deg!r}")
    aspect = _positive("aspect", aspect)
    if not (0.0 < near < far and math.isfinite(far)):
        raise ValueError(f"need 0 < near < far < inf, got near={near!r}, far={far!r}")
    t = math.tan(math.radians(fov_y_deg) / 2.0)
    return np.array(
        [
            [1.0 / (aspect * t), 0.0, 0.0, 0.0],
            [0.0, 1.0 / t, 0.0, 0.0],
            [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)],
            [0.0, 0.0, -1.0, 0.0],
        ],
        dtype=np.float64,
    )


def orthographic(view_height: float, aspect: float, near: float, far: float) -> np.ndarray:
    """Spec orthographic projection (4, 4): ``view_height`` world units tall,
    ``aspect = width / height``, ``near < far`` (view depths)."""
    view_height = _positive("view_height", view_height)
    aspect = _positive("aspect", aspect)
    if not (near < far and math.isfinite(near) and math.isfinite(far)):
        raise ValueError(f"need finite near < far, got near={near!r}, far={far!r}")
    top = view_height / 2.0
    right = top * aspect
    return np.array(
        [
            [1.0 / right, 0.0, 0.0, 0.0],
            [0.0, 1.0 / top, 0.0, 0.0],
            [0.0, 0.0, -2.0 / (far - near), -(far + near) / (far - near)],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dtype=np.float64,
    )


def pixel_rays(view: Any, proj: Any, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the pixel centres, row-major (row 0 at the top).

    Returns:
        origins (H*W, 3): world points on the near plane (NDC z = -1);
        dirs (H*W, 3): far-plane point (NDC z = +1) minus origin, so ``t`` in [0, 1)
        spans the visible depth range.
    """
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise ValueError(f"width and height must be positive integers, got {width!r}, {height!r}")
    width, height = int(width), int(height)
    M = np.asarray(proj, dtype=np.float64) @ np.asarray(view, dtype=np.float64)
    if M.shape != (4, 4):
        raise ValueError("view and proj must be 4x4 matrices")
    Minv = np.linalg.inv(M)
    jj, ii = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x = 2.0 * (jj.ravel() + 0.5) / width - 1.0
    y = 1.0 - 2.0 * (ii.ravel() + 0.5) / height

    def unproject(z: float) -> np.ndarray:
        # homogeneous = Minv @ (x, y, z, 1), written out per column (N x 4 @ 4 x 4)
        hom = np.outer(x, Minv[:, 0]) + np.outer(y, Minv[:, 1]) + (z * Minv[:, 2] + Minv[:, 3])
        return hom[:, :3] / hom[:, 3:4]

    near_pts = unproject(-1.0)
    far_pts = unproject(1.0)
    return near_pts, far_pts - near_pts


# --------------------------------------------------------------------------- reflection model


def _parse_lights(lights: Iterable[Any]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    parsed = []
    for i, light in enumerate(lights):
        try:
            kind, vec, rgb = light
        except (TypeError, ValueError):
            raise ValueError(f"light {i} must be (kind, vec3, rgb3), got {light!r}") from None
        if kind not in ("point", "directional"):
            raise ValueError(f"light {i}: kind must be 'point' or 'directional', got {kind!r}")
        vec = _vec3(f"light {i} vector", vec)
        if kind == "directional" and not np.linalg.norm(vec) > 0.0:
            raise ValueError(f"light {i}: directional light needs a non-zero direction")
        parsed.append((kind, vec, _vec3(f"light {i} colour", rgb)))
    return parsed


def _parse_material(material: Mapping[str, Any]) -> dict[str, Any]:
    missing = [k for k in MATERIAL_KEYS if k not in material]
    if missing:
        raise ValueError(f"material is missing {missing}; required keys: {list(MATERIAL_KEYS)}")
    out: dict[str, Any] = {}
    for k in ("ka", "kd", "ks", "shininess"):
        try:
            out[k] = float(material[k])
        except (TypeError, ValueError):
            raise ValueError(f"material[{k!r}] must be a number, got {material[k]!r}") from None
        if not math.isfinite(out[k]):
            raise ValueError(f"material[{k!r}] must be finite, got {material[k]!r}")
    if out["shininess"] < 0.0:
        raise ValueError(f"material['shininess'] must be >= 0, got {material['shininess']!r}")
    out["color"] = _vec3("material['color']", material["color"])
    out["specular_color"] = _vec3("material['specular_color']", material["specular_color"])
    return out


def shade(
    N: Any,
    P: Any,
    eye: Sequence[float] | None,
    view_dir: Sequence[float] | None,
    lights: Iterable[Any],
    ambient: Sequence[float],
    material: Mapping[str, Any],
) -> np.ndarray:
    """Evaluate the spec's local reflection model, float64, vectorised.

    Args:
        N: (..., 3) unit surface normals (used as given, not renormalized).
        P: (..., 3) world positions of the shaded points.
        eye: (3,) camera position for a perspective camera (V = normalize(eye - P)), or None.
        view_dir: (3,) for an orthographic camera: the spec's constant V, the unit vector
            from the surface TOWARDS the camera (= -f, the negated look direction); or None.
            Exactly one of ``eye`` / ``view_dir`` must be given.
        lights: iterable of ``(kind, vec3, rgb3)``; kind "point" (vec3 = position) or
            "directional" (vec3 = direction of travel of the light, L = -normalize(vec3)).
        ambient: (3,) ambient intensity Ia.
        material: mapping with ka, kd, ks, shininess (n >= 0), color (C, RGB),
            specular_color (S, RGB); extra keys ignored.

    Returns:
        (..., 3) linear RGB intensity, unclamped.
    """
    N = np.asarray(N, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    if N.shape[-1:] != (3,) or P.shape[-1:] != (3,):
        raise ValueError(f"N and P must have shape (..., 3), got {N.shape} and {P.shape}")
    if (eye is None) == (view_dir is None):
        raise ValueError("give exactly one of eye (perspective) or view_dir (orthographic)")
    mat = _parse_material(material)
    Ia = _vec3("ambient", ambient)
    C, S = mat["color"], mat["specular_color"]
    n_exp = mat["shininess"]

    shape = np.broadcast_shapes(N.shape, P.shape)
    if eye is not None:
        V = _normalize(_vec3("eye", eye) - P)
    else:
        vd = _vec3("view_dir", view_dir)
        V = vd / np.linalg.norm(vd)
    V = np.broadcast_to(V, shape)

    out = np.broadcast_to(mat["ka"] * Ia * C, shape).copy()
    for kind, vec, Ii in _parse_lights(lights):
        if kind == "point":
            L = _normalize(vec - P)
        else:
            L = -vec / np.linalg.norm(vec)
        L = np.broadcast_to(L, shape)
        ndl = _dot(N, L)
        diffuse = mat["kd"] * np.maximum(ndl, 0.0)[..., None] * C
        Rv = 2.0 * ndl[..., None] * N - L
        rdv = np.minimum(_dot(Rv, V), 1.0)
        spec_f = np.where(ndl > 0.0, np.power(np.maximum(rdv, 0.0), n_exp), 0.0)
        specular = mat["ks"] * spec_f[..., None] * S
        out += Ii * (diffuse + specular)
    return out


# --------------------------------------------------------------------------- rendering


def render_analytic(
    surface: Surface,
    view: Any,
    proj: Any,
    width: int,
    height: int,
    *,
    lights: Iterable[Any],
    ambient: Sequence[float],
    material: Mapping[str, Any],
    ortho: bool | None = False,
) -> dict[str, np.ndarray]:
    """Ray-cast ``surface`` through every pixel centre and shade with the exact normal.

    Args:
        surface: a Sphere / Torus / Ellipsoid (anything with intersect and normal).
        view: (4, 4) view matrix; proj: (4, 4) projection matrix (spec conventions).
        width, height: image size in pixels.
        lights, ambient, material: as in :func:`shade`.
        ortho: False -> perspective viewer (V = normalize(eye - P), eye from inverse(view));
            True -> orthographic viewer (V = view-space +Z in world = -f);
            None -> detect from proj (last row (0, 0, 0, 1) means orthographic).

    Returns:
        dict with
            ``color`` (H, W, 3) float64 linear RGB, 0 where empty;
            ``mask`` (H, W) bool, True where the ray hits the surface in [near, far);
            ``depth`` (H, W) float64 view depth (-z_view, world units), inf where empty;
            ``position`` (H, W, 3) hit points, ``normal`` (H, W, 3) unit normals
            (0 where empty).
    """
    view = np.asarray(view, dtype=np.float64)
    proj = np.asarray(proj, dtype=np.float64)
    if ortho is None:
        ortho = bool(np.allclose(proj[3], [0.0, 0.0, 0.0, 1.0]))
    lights = _parse_lights(lights)
    _parse_material(material)
    inv_view = np.linalg.inv(view)
    eye = None if ortho else inv_view[:3, 3].copy()
    to_cam = None
    if ortho:
        to_cam = inv_view[:3, 2] / np.linalg.norm(inv_view[:3, 2])

    origins, dirs = pixel_rays(view, proj, width, height)
    n = origins.shape[0]
    t = np.empty(n)
    for s in range(0, n, _CHUNK):
        t[s : s + _CHUNK] = surface.intersect(origins[s : s + _CHUNK], dirs[s : s + _CHUNK], 0.0, 1.0)
    hit = np.isfinite(t)
    P = origins[hit] + t[hit, None] * dirs[hit]
    Nrm = surface.normal(P)
    col = shade(Nrm, P, eye, to_cam, lights, ambient, material)

    H, W = int(height), int(width)
    color = np.zeros((n, 3))
    color[hit] = col
    depth = np.full(n, np.inf)
    depth[hit] = -(P @ view[2, :3] + view[2, 3])
    position = np.zeros((n, 3))
    position[hit] = P
    normal = np.zeros((n, 3))
    normal[hit] = Nrm
    return {
        "color": color.reshape(H, W, 3),
        "mask": hit.reshape(H, W),
        "depth": depth.reshape(H, W),
        "position": position.reshape(H, W, 3),
        "normal": normal.reshape(H, W, 3),
    }
