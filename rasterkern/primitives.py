"""Analytic primitives tessellated into triangle meshes with exact vertex normals.

Every generator returns a :class:`Tessellation` ``(vertices, faces, normals)``:

* ``vertices`` -- float64 array, shape (V, 3), world units.
* ``faces``    -- int64 array, shape (F, 3), indices into ``vertices``; every triangle is
  counter-clockwise when seen from outside the surface, so
  ``cross(v1 - v0, v2 - v0)`` points outwards (the front face is the outside).
* ``normals``  -- float64 array, shape (V, 3), unit length: the exact outward normal of the
  true surface at each vertex (not an average of face normals).

All vertices lie on the true surface (to rounding), so a tessellation and the matching
surface of :mod:`rasterkern.analytic` describe the same object.

Orientation conventions (documented here once):

* ``uv_sphere``: poles on the Z axis (north pole ``center + (0, 0, radius)`` is vertex 0,
  south pole is the last vertex); longitude measured from +X towards +Y.
* ``torus``: the axis of revolution is +Z; the ring lies in the plane ``z = center.z``.
  A camera on the +Z axis looking at the centre sees the ring face-on (the hole in the
  middle); a camera on the X or Y axis sees it edge-on.
* ``icosphere`` / ``ellipsoid``: same vertex order and faces as
  ``trimesh.creation.icosphere(subdivisions)``; ``ellipsoid`` is that icosphere scaled by
  ``radii`` along X, Y, Z.

Scene files should go through :func:`make`, which checks the primitive name and every
parameter and raises :class:`ValueError` naming the offending parameter and value.
"""

from __future__ import annotations

import functools
import inspect
import math
import numbers
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from .validate import MAX_MAGNITUDE

__all__ = [
    "Tessellation",
    "icosphere",
    "uv_sphere",
    "torus",
    "ellipsoid",
    "PRIMITIVES",
    "MAX_FACES",
    "MAX_SUBDIVISIONS",
    "make",
    "reach",
    "box",
    "check",
    "defaults",
]

#: Highest accepted ``subdivisions`` (level 9 = 5,242,880 faces).
MAX_SUBDIVISIONS: int = 9
#: Upper bound on the triangle count of any generated primitive (= icosphere level 9).
MAX_FACES: int = 20 * 4**MAX_SUBDIVISIONS
#: Upper bound on any single segment / row / column count.
MAX_SEGMENTS: int = 1 << 16


class Tessellation(NamedTuple):
    """Triangle mesh of an analytic surface.

    Attributes:
        vertices: float64 (V, 3) positions in world units, on the true surface.
        faces: int64 (F, 3) vertex indices, counter-clockwise seen from outside.
        normals: float64 (V, 3) exact unit outward surface normals at the vertices.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


# --------------------------------------------------------------------------- validation


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"parameter {name!r} must be an integer, got {value!r}")
    iv = int(value)
    if not lo <= iv <= hi:
        raise ValueError(f"parameter {name!r} must be in [{lo}, {hi}], got {value!r}")
    return iv


def _check_positive(name: str, value: Any) -> float:
    if not _is_real(value):
        raise ValueError(f"parameter {name!r} must be a real number, got {value!r}")
    fv = float(value)
    if not (math.isfinite(fv) and fv > 0.0):
        raise ValueError(f"parameter {name!r} must be finite and > 0, got {value!r}")
    return fv


def _check_vec3(name: str, value: Any, positive: bool = False) -> np.ndarray:
    msg = f"parameter {name!r} must be a sequence of 3 numbers, got {value!r}"
    if isinstance(value, (str, bytes, dict)):
        raise ValueError(msg)
    try:
        items = list(value)
    except TypeError:
        raise ValueError(msg) from None
    if len(items) != 3 or not all(_is_real(x) for x in items):
        raise ValueError(msg)
    out = np.array([float(x) for x in items], dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"parameter {name!r} must have finite components, got {value!r}")
    if positive and not np.all(out > 0.0):
        raise ValueError(f"parameter {name!r} must have components > 0, got {value!r}")
    return out


def _check_faces(name: str, n_faces: int, **counts: int) -> None:
    if n_faces > MAX_FACES:
        given = ", ".join(f"{k}={v!r}" for k, v in counts.items())
        raise ValueError(
            f"{name}: parameters {given} give {n_faces} faces, more than MAX_FACES={MAX_FACES}"
        )


def _reach(center: np.ndarray) -> float:
    with np.errstate(over="ignore"):   # (a centre beyond the float64 range of squares: inf)
        return float(np.linalg.norm(center))


def _normalize_rows(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _unit_icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere (vertices exactly normalized) with trimesh's vertex order."""
    import trimesh  # local import: only needed here

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    unit = _normalize_rows(np.asarray(mesh.vertices, dtype=np.float64))
    faces = np.ascontiguousarray(np.asarray(mesh.faces, dtype=np.int64))
    return unit, faces


def _finish(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> Tessellation:
    return Tessellation(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(normals, dtype=np.float64),
    )


# --------------------------------------------------------------------------- generators


def icosphere(
    subdivisions: int = 3,
    radius: float = 1.0,
    center: Sequence[float] = (0.0, 0.0, 0.0),
) -> Tessellation:
    """Geodesic sphere from a subdivided icosahedron.

    Args:
        subdivisions: subdivision level, 0..9; level k has 20 * 4**k faces and
            10 * 4**k + 2 vertices.
        radius: sphere radius in world units (> 0, finite).
        center: sphere centre (3,) in world units.

    Returns:
        Tessellation with vertices (V, 3) exactly on the sphere (to rounding), faces (F, 3)
        CCW outward, normals (V, 3) = (vertex - center) / radius (exact, unit).
    """
    subdivisions, radius, c, _ = _icosphere_params(subdivisions, radius, center)
    unit, faces = _unit_icosphere(subdivisions)
    return _finish(c + radius * unit, faces, unit)


def _icosphere_params(subdivisions, radius, center) -> tuple:
    """The parameters checked, and last how far the vertices reach from the origin (at most)."""
    subdivisions = _check_int("subdivisions", subdivisions, 0, MAX_SUBDIVISIONS)
    radius = _check_positive("radius", radius)
    c = _check_vec3("center", center)
    return subdivisions, radius, c, radius + _reach(c)


def uv_sphere(
    rows: int = 32,
    cols: int = 64,
    radius: float = 1.0,
    center: Sequence[float] = (0.0, 0.0, 0.0),
) -> Tessellation:
    """Latitude/longitude sphere with single-vertex poles on the Z axis.

    Vertex layout: index 0 is the north pole ``center + (0, 0, radius)``; then ``rows - 1``
    rings from north to south, ring k (k = 1..rows-1) at polar angle ``pi * k / rows``,
    each with ``cols`` vertices at azimuth ``2 pi j / cols`` (from +X towards +Y); the last
    vertex is the south pole. No seam duplicates, no degenerate triangles.

    Args:
        rows: number of latitude bands, 2..65536.
        cols: number of longitude segments, 3..65536.
        radius: sphere radius in world units (> 0, finite).
        center: sphere centre (3,).

    Returns:
        Tessellation with V = cols * (rows - 1) + 2 vertices and F = 2 * cols * (rows - 1)
        faces (CCW outward); normals are exact unit radial directions.
    """
    rows, cols, radius, c, _ = _uv_sphere_params(rows, cols, radius, center)

    theta = np.pi * np.arange(1, rows, dtype=np.float64) / rows  # (rows-1,)
    phi = 2.0 * np.pi * np.arange(cols, dtype=np.float64) / cols  # (cols,)
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack(
        [st * np.cos(phi)[None, :], st * np.sin(phi)[None, :], np.broadcast_to(ct, (rows - 1, cols))],
        axis=-1,
    ).reshape(-1, 3)
    unit = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]], axis=0)
    unit = _normalize_rows(unit)

    n_ring = rows - 1
    south = 1 + n_ring * cols
    j = np.arange(cols, dtype=np.int64)
    jn = (j + 1) % cols

    def vid(k: np.ndarray | int, jj: np.ndarray) -> np.ndarray:  # ring k (0-based), column jj
        return 1 + np.asarray(k, dtype=np.int64) * cols + jj

    # North cap: (pole, ring0[j], ring0[j+1]) -- theta-direction then phi-direction -> outward.
    north_cap = np.stack([np.zeros(cols, dtype=np.int64), vid(0, j), vid(0, jn)], axis=1)
    # South cap: (ring_last[j], pole_s, ring_last[j+1]).
    south_cap = np.stack(
        [vid(n_ring - 1, j), np.full(cols, south, dtype=np.int64), vid(n_ring - 1, jn)], axis=1
    )
    # Bands between ring k and k+1, quad (a=k,j) (b=k+1,j) (c=k+1,j+1) (d=k,j+1).
    k = np.arange(n_ring - 1, dtype=np.int64)[:, None]
    a = vid(k, j[None, :])
    b = vid(k + 1, j[None, :])
    cc = vid(k + 1, jn[None, :])
    d = vid(k, jn[None, :])
    band = np.concatenate(
        [np.stack([a, b, cc], axis=-1).reshape(-1, 3), np.stack([a, cc, d], axis=-1).reshape(-1, 3)],
        axis=0,
    )
    faces = np.concatenate([north_cap, band, south_cap], axis=0)
    return _finish(c + radius * unit, faces, unit)


def _uv_sphere_params(rows, cols, radius, center) -> tuple:
    rows = _check_int("rows", rows, 2, MAX_SEGMENTS)
    cols = _check_int("cols", cols, 3, MAX_SEGMENTS)
    radius = _check_positive("radius", radius)
    c = _check_vec3("center", center)
    _check_faces("uv_sphere", 2 * cols * (rows - 1), rows=rows, cols=cols)
    return rows, cols, radius, c, radius + _reach(c)


def torus(
    major_radius: float = 1.0,
    minor_radius: float = 0.35,
    major_segments: int = 48,
    minor_segments: int = 24,
    center: Sequence[float] = (0.0, 0.0, 0.0),
) -> Tessellation:
    """Ring torus with its axis of revolution along +Z.

    Surface: ``p(u, v) = center + ((R + r cos v) cos u, (R + r cos v) sin u, r sin v)``,
    exact normal ``(cos v cos u, cos v sin u, sin v)``. Vertex ``i * minor_segments + k``
    has ``u = 2 pi i / major_segments`` and ``v = 2 pi k / minor_segments`` (v = 0 on the
    outer equator). Periodic in both directions (no seam duplicates).

    Args:
        major_radius: R, distance from the axis to the centre of the tube (> 0, finite).
        minor_radius: r, tube radius, 0 < r < R (a ring torus).
        major_segments: segments around the axis, 3..65536.
        minor_segments: segments around the tube, 3..65536.
        center: torus centre (3,).

    Returns:
        Tessellation with V = major * minor vertices and F = 2 * major * minor faces
        (CCW outward).
    """
    R, r, M, Nm, c, _ = _torus_params(major_radius, minor_radius, major_segments, minor_segments, center)

    u = 2.0 * np.pi * np.arange(M, dtype=np.float64) / M
    v = 2.0 * np.pi * np.arange(Nm, dtype=np.float64) / Nm
    cu, su = np.cos(u)[:, None], np.sin(u)[:, None]
    cv, sv = np.cos(v)[None, :], np.sin(v)[None, :]
    ring = R + r * cv
    verts = np.stack(
        [ring * cu, ring * su, np.broadcast_to(r * sv, (M, Nm))], axis=-1
    ).reshape(-1, 3)
    normals = np.stack(
        [cv * cu, cv * su, np.broadcast_to(sv, (M, Nm))], axis=-1
    ).reshape(-1, 3)
    normals = _normalize_rows(normals)

    i = np.arange(M, dtype=np.int64)[:, None]
    k = np.arange(Nm, dtype=np.int64)[None, :]
    i1 = (i + 1) % M
    k1 = (k + 1) % Nm
    a = i * Nm + k
    b = i1 * Nm + k
    cc = i1 * Nm + k1
    d = i * Nm + k1
    # (u, v) -> (u+du, v) -> (u+du, v+dv): d/du x d/dv is outward, so CCW from outside.
    faces = np.concatenate(
        [np.stack([a, b, cc], axis=-1).reshape(-1, 3), np.stack([a, cc, d], axis=-1).reshape(-1, 3)],
        axis=0,
    )
    return _finish(c + verts, faces, normals)


def _torus_params(major_radius, minor_radius, major_segments, minor_segments, center) -> tuple:
    R = _check_positive("major_radius", major_radius)
    r = _check_positive("minor_radius", minor_radius)
    if not r < R:
        raise ValueError(
            f"parameter 'minor_radius' must be < major_radius ({major_radius!r}), got {minor_radius!r}"
        )
    M = _check_int("major_segments", major_segments, 3, MAX_SEGMENTS)
    Nm = _check_int("minor_segments", minor_segments, 3, MAX_SEGMENTS)
    c = _check_vec3("center", center)
    _check_faces("torus", 2 * M * Nm, major_segments=M, minor_segments=Nm)
    return R, r, M, Nm, c, R + r + _reach(c)


def ellipsoid(
    radii: Sequence[float] = (1.0, 0.7, 0.5),
    subdivisions: int = 3,
    center: Sequence[float] = (0.0, 0.0, 0.0),
) -> Tessellation:
    """Axis-aligned ellipsoid: a unit icosphere scaled by ``radii`` along X, Y, Z.

    Args:
        radii: semi-axes (a, b, c) in world units, each > 0 and finite.
        subdivisions: icosphere level 0..9 (20 * 4**k faces).
        center: ellipsoid centre (3,).

    Returns:
        Tessellation with vertices ``center + radii * u`` (u on the unit sphere), faces CCW
        outward, and exact unit normals ``normalize((x/a^2, y/b^2, z/c^2))`` with
        (x, y, z) = vertex - center.
    """
    ab, subdivisions, c, _ = _ellipsoid_params(radii, subdivisions, center)
    unit, faces = _unit_icosphere(subdivisions)
    normals = _normalize_rows(unit / ab)  # (a u / a^2, ...) = u / a
    return _finish(c + unit * ab, faces, normals)


def _ellipsoid_params(radii, subdivisions, center) -> tuple:
    ab = _check_vec3("radii", radii, positive=True)
    subdivisions = _check_int("subdivisions", subdivisions, 0, MAX_SUBDIVISIONS)
    c = _check_vec3("center", center)
    return ab, subdivisions, c, float(ab.max()) + _reach(c)


def plane(
    size: float = 2.0,
    segments: int = 1,
    center: Sequence[float] = (0.0, 0.0, 0.0),
) -> Tessellation:
    """A square in the XZ plane facing +Y (a floor), split into segments x segments quads.

    Args:
        size: side length in world units (> 0).
        segments: quads per side, 1..4096.
        center: centre (3,) of the square.

    Returns:
        Tessellation with 2 * segments**2 faces, CCW seen from +Y, normals all +Y.
    """
    size, segments, c, _ = _plane_params(size, segments, center)
    ticks = np.linspace(-size / 2.0, size / 2.0, segments + 1)
    xs, zs = np.meshgrid(ticks, ticks, indexing="ij")
    vertices = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], axis=1) + c
    k = segments + 1
    i, j = np.meshgrid(np.arange(segments), np.arange(segments), indexing="ij")
    v00 = (i * k + j).ravel()
    v10 = ((i + 1) * k + j).ravel()
    v01 = (i * k + j + 1).ravel()
    v11 = ((i + 1) * k + j + 1).ravel()
    # seen from +Y, (x, z) -> (x, z + dz) -> (x + dx, z) is counter-clockwise
    faces = np.concatenate([np.stack([v00, v01, v10], axis=1), np.stack([v10, v01, v11], axis=1)])
    normals = np.tile([0.0, 1.0, 0.0], (len(vertices), 1))
    return _finish(vertices, faces, normals)


def _plane_params(size, segments, center) -> tuple:
    size = _check_positive("size", size)
    segments = _check_int("segments", segments, 1, 4096)
    c = _check_vec3("center", center)
    return size, segments, c, size / math.sqrt(2.0) + _reach(c)


# --------------------------------------------------------------------------- registry

#: name -> generator; every generator returns a Tessellation.
PRIMITIVES: dict[str, Callable[..., Tessellation]] = {
    "icosphere": icosphere,
    "uv_sphere": uv_sphere,
    "torus": torus,
    "ellipsoid": ellipsoid,
    "plane": plane,
}


# name -> the check of its parameters (the generator's own), whose last value is how far the
# vertices reach from the origin at most
_PARAMS: dict[str, Callable[..., tuple]] = {
    "icosphere": _icosphere_params,
    "uv_sphere": _uv_sphere_params,
    "torus": _torus_params,
    "ellipsoid": _ellipsoid_params,
    "plane": _plane_params,
}


@functools.lru_cache(maxsize=None)
def _signature(name: str) -> inspect.Signature:
    """The signature of primitive ``name``'s generator (made once: a job checks its
    primitives' parameters once per override, and inspect takes ~60 us to make one)."""
    return inspect.signature(_lookup(name))


def _arguments(name: str, params: dict) -> dict:
    """Every parameter of primitive ``name``, the given ones and the defaults; raises
    ValueError for one it does not take."""
    _lookup(name)  # (an unknown name refused by name)
    signature = _signature(name)
    allowed = list(signature.parameters)
    for key in params:
        if key not in allowed:
            raise ValueError(
                f"unknown parameter {key!r} for primitive {name!r} (value {params[key]!r}); "
                f"expected some of {allowed}"
            )
    bound = signature.bind(**params)
    bound.apply_defaults()
    return bound.arguments


def reach(name: str, **params: Any) -> float:
    """How far from the origin the vertices of primitive ``name`` with these parameters lie
    at most (its centre's distance plus its extent about it), without building anything;
    raises what :func:`make` would for a bad parameter, but not for the reach itself."""
    args = _arguments(name, params)   # (first: an unknown name is refused by name)
    return _PARAMS[name](**args)[-1]


def box(name: str, **params: Any) -> np.ndarray:
    """(2, 3) corners of an axis-aligned box holding every vertex of primitive ``name`` with
    these parameters (its centre ± its extent along each axis), without building anything;
    raises what :func:`make` would for a bad parameter, but not for the box's reach."""
    args = _arguments(name, params)
    checked = _PARAMS[name](**args)   # (..., centre, reach)
    c = np.asarray(checked[-2], dtype=np.float64)
    if name == "icosphere":
        half = np.full(3, checked[1])
    elif name == "uv_sphere":
        half = np.full(3, checked[2])
    elif name == "ellipsoid":
        half = checked[0]
    elif name == "torus":
        R, r = checked[0], checked[1]
        half = np.array([R + r, R + r, r])         # (its axis along +Z)
    else:  # plane, in XZ
        half = np.array([checked[0] / 2.0, 0.0, checked[0] / 2.0])
    return np.stack([c - half, c + half])


def check(name: str, **params: Any) -> None:
    """Raise what :func:`make` would for these parameters, without building anything (cheap
    for any tessellation level): the same ValueError, naming the parameter."""
    reach_ = reach(name, **params)
    if not reach_ <= MAX_MAGNITUDE:
        given = ", ".join(f"{k}={v!r}" for k, v in params.items()) or "its defaults"
        raise ValueError(f"{name} with {given} reaches {reach_:.3g} from the origin; vertices "
                         f"must lie within ±{MAX_MAGNITUDE:g} (float32 range)")


def defaults(name: str) -> dict[str, Any]:
    """Default parameters of primitive ``name`` (raises ValueError for an unknown name)."""
    _lookup(name)
    return {p.name: p.default for p in _signature(name).parameters.values()}


def _lookup(name: Any) -> Callable[..., Tessellation]:
    if not isinstance(name, str) or name not in PRIMITIVES:
        raise ValueError(
            f"unknown primitive {name!r}; expected one of {sorted(PRIMITIVES)}"
        )
    return PRIMITIVES[name]


def make(name: str, **params: Any) -> Tessellation:
    """Build primitive ``name`` from user-supplied parameters, validating everything.

    Args:
        name: a key of :data:`PRIMITIVES`.
        **params: keyword parameters of that generator; omitted ones take the defaults.

    Raises:
        ValueError: unknown primitive name, unknown parameter name, or a parameter of the
            wrong type / out of range. The message names the primitive or parameter and
            the offending value.
    """
    check(name, **params)
    return _lookup(name)(**params)
