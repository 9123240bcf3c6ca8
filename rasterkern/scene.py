"""The scene model: meshes, materials, lights, objects and the scene that holds them.

Only what the local reflection model needs: a light is a position or a direction and an
intensity (no attenuation), a material is ka, kd, ks, n and two colours, an object is a mesh, a
material, a shading algorithm and a transform.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from collections.abc import Iterable, Sequence
from typing import Union

import numpy as np

from .camera import Camera, OrthographicCamera
from .validate import (MAX_MAGNITUDE, MIN_NEAR, at_most, coordinate, finite_number,
                       finite_vector, flag, nonnegative_number, positive_int, positive_number,
                       rgb)

SHADING_MODES = ("wireframe", "flat", "gouraud", "phong", "auto")
INTERPOLATIONS = ("perspective", "affine")

# Vertices and faces are indexed with int32 inside the kernels.
MAX_ELEMENTS = 2**31 - 1


def check_shading(mode: str) -> str:
    if mode not in SHADING_MODES:
        raise ValueError(f"shading must be one of {', '.join(SHADING_MODES)}; got {mode!r}")
    return mode


def check_interpolation(mode: str) -> str:
    if mode not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}; got {mode!r}")
    return mode


# ----------------------------------------------------------------------------------------- lights
@dataclass(frozen=True)
class PointLight:
    """A light at a point. ``intensity`` Ii is a scalar or RGB, >= 0; no attenuation."""

    position: tuple
    intensity: object = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position",
                           tuple(float(x) for x in coordinate(self.position, "point light position")))
        object.__setattr__(self, "intensity",
                           tuple(rgb(self.intensity, "point light intensity").tolist()))


@dataclass(frozen=True)
class DirectionalLight:
    """A light at infinity. ``direction`` is where the light travels, so L = -direction."""

    direction: tuple
    intensity: object = 1.0

    def __post_init__(self) -> None:
        d = finite_vector(self.direction, "directional light direction")
        unit = _unit_or_zero(d[None, :])[0]  # (any finite length: 1e200 or 1e-300 alike)
        if not np.any(unit != 0.0):
            raise ValueError(f"directional light direction must not be zero, got {self.direction!r}")
        object.__setattr__(self, "direction", tuple(float(x) for x in unit))
        object.__setattr__(self, "intensity",
                           tuple(rgb(self.intensity, "directional light intensity").tolist()))


Light = Union[PointLight, DirectionalLight]


# --------------------------------------------------------------------------------------- material
@dataclass(frozen=True)
class Material:
    """Coefficients of the local reflection model.

    I = ka·Ia·C + Σ Ii·(kd·C·max(N·L, 0) + ks·S·max(R·V, 0)^n)

    Args:
        ka, kd, ks: ambient, diffuse and specular reflection coefficients, >= 0.
        shininess: the exponent n, >= 0 (n = 0 makes the specular term constant where lit).
        color: C, RGB in [0, inf), scales the ambient and diffuse terms.
        specular_color: S, RGB, scales the specular term.
        normalize: if True, enforce the lecture's ka + kd + ks = 1 by *rescaling* the three
            coefficients proportionally (an all-zero triple is rejected).
        shader: a shading function used instead of the built-in model (Gouraud: per vertex,
            Phong: per pixel) — a Numba function (see :mod:`rasterkern.shaders`) or the name of
            a built-in one: "phong", "blinn_phong", "toon", "normals", "depth".
        shader_params: up to 8 numbers handed to the shader (material slots p0..p7).
    """

    ka: float = 0.1
    kd: float = 0.6
    ks: float = 0.3
    shininess: float = 32.0
    color: object = (1.0, 1.0, 1.0)
    specular_color: object = (1.0, 1.0, 1.0)
    normalize: bool = False
    shader: object = None
    shader_params: tuple = ()

    def __post_init__(self) -> None:
        ka = at_most(nonnegative_number(self.ka, "material ka"), "material ka")
        kd = at_most(nonnegative_number(self.kd, "material kd"), "material kd")
        ks = at_most(nonnegative_number(self.ks, "material ks"), "material ks")
        # (ka, kd, ks) as given, before normalize rescales them (see with_changes); not a
        # field: asdict, astuple and equality see the material's own values only
        object.__setattr__(self, "_given", (ka, kd, ks))
        object.__setattr__(self, "normalize", flag(self.normalize, "material normalize"))
        if self.normalize:
            total = ka + kd + ks
            if not total > 0.0:
                raise ValueError("material: normalize=True needs ka + kd + ks > 0")
            ka, kd, ks = ka / total, kd / total, ks / total
        object.__setattr__(self, "ka", ka)
        object.__setattr__(self, "kd", kd)
        object.__setattr__(self, "ks", ks)
        object.__setattr__(self, "shininess", at_most(
            nonnegative_number(self.shininess, "material shininess"), "material shininess"))
        object.__setattr__(self, "color", tuple(rgb(self.color, "material color").tolist()))
        object.__setattr__(self, "specular_color",
                           tuple(rgb(self.specular_color, "material specular_color").tolist()))
        from .shader_kernels import check_shader
        object.__setattr__(self, "shader", check_shader(self.shader))
        raw = self.shader_params
        if isinstance(raw, (str, bytes)) or not isinstance(raw, Iterable):
            raise TypeError(f"material shader_params must be a sequence of up to 8 numbers, "
                            f"got {raw!r}")
        params = []
        for i, v in enumerate(raw):
            value = finite_number(v, f"material shader_params[{i}]")
            at_most(abs(value), f"material shader_params[{i}] (in magnitude)")
            params.append(value)
        params = tuple(params)
        if len(params) > 8:
            raise ValueError(f"material shader_params holds at most 8 numbers, got {len(params)}")
        object.__setattr__(self, "shader_params", params)

    @property
    def is_specular(self) -> bool:
        return self.ks > 0.0 and any(c > 0.0 for c in self.specular_color)

    def with_changes(self, **changes) -> "Material":
        """A copy with ``changes`` (keyword arguments as Material's own) made, and only those:
        ka, kd and ks not among them keep the values this material was given, before
        ``normalize`` rescaled them (``dataclasses.replace`` would rescale the rescaled
        values: ka=0.5 on ka, kd, ks = 1, 2, 1 normalised gave 0.4, 0.4, 0.2, not the
        0.143, 0.571, 0.286 of ka, kd, ks = 0.5, 2, 1). Two equal materials made from other
        coefficients (1, 2, 1 and 2, 4, 2, normalised) may give other copies."""
        from dataclasses import replace
        ka, kd, ks = getattr(self, "_given", (self.ka, self.kd, self.ks))
        return replace(self, **{"ka": ka, "kd": kd, "ks": ks, **changes})


# ------------------------------------------------------------------------------------------- mesh
def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (which the caller gives up): a view of a read-only array cannot
    be made writable again (``a`` itself could, owning its data)."""
    a.flags.writeable = False
    return a.view()


class Mesh:
    """A triangle mesh with per-vertex normals.

    Args:
        vertices: (V, 3) positions, finite.
        faces: (F, 3) vertex indices, 0 <= index < V; counter-clockwise seen from the front.
        normals: (V, 3) vertex normals, used as given (renormalised; a zero one, which has no
            direction, is replaced by the computed one); if None they are computed by
            angle-weighted averaging of face normals (trimesh's method).
        crease_angle: degrees; if given (and ``normals`` is None), edges whose faces meet at a
            larger angle stay hard: the vertices along them are split so each side has its own
            normal. Faces keep their order.

    Raises ValueError naming the problem for non-finite values, bad shapes, indices out of range
    and empty meshes. ``vertices``, ``faces`` and ``normals`` are the Mesh's own read-only
    copies (float64, int32, float64): what was validated is what the kernels read; to change a
    mesh, make a new one.
    """

    def __init__(self, vertices, faces, normals=None, crease_angle: float | None = None) -> None:
        v = _as_array(vertices, np.float64, "mesh vertices")
        f = _as_array(faces, None, "mesh faces")
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"mesh vertices must have shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            hint = " (only triangles are supported; triangulate the mesh first)" if f.ndim == 2 else ""
            raise ValueError(f"mesh faces must have shape (F, 3), got {f.shape}{hint}")
        if len(v) == 0 or len(f) == 0:
            raise ValueError(f"mesh is empty ({len(v)} vertices, {len(f)} faces)")
        if len(v) > MAX_ELEMENTS or len(f) > MAX_ELEMENTS:
            raise ValueError("mesh has too many vertices or faces (at most 2**31 - 1)")
        if not np.issubdtype(f.dtype, np.integer):
            if np.issubdtype(f.dtype, np.floating) and np.all(np.isfinite(f)) and np.all(f == np.round(f)):
                # (out of range as floats: named before a cast could wrap them)
                wild = (f < 0) | (f >= len(v))
                if wild.any():
                    bad_face = int(np.argwhere(wild.any(axis=1))[0, 0])
                    raise ValueError(f"mesh face {bad_face} has index out of range "
                                     f"{f[bad_face].tolist()} (valid: 0..{len(v) - 1})")
                f = f.astype(np.int64)
            else:
                raise ValueError(f"mesh faces must be integer indices, got dtype {f.dtype}")
        if not np.all(np.isfinite(v)):
            bad = int(np.argwhere(~np.isfinite(v).all(axis=1))[0, 0])
            raise ValueError(f"mesh vertex {bad} is not finite: {v[bad].tolist()}")
        if np.abs(v).max() > MAX_MAGNITUDE:
            # (the kernels work in float32; checked here, it is the vertex that is named, not
            # the lights or camera framed around it)
            bad = int(np.argwhere((np.abs(v) > MAX_MAGNITUDE).any(axis=1))[0, 0])
            raise ValueError(f"mesh vertex {bad} must lie within ±{MAX_MAGNITUDE:g} (the kernels "
                             f"compute in float32), got {v[bad].tolist()}")
        fmin, fmax = int(f.min()), int(f.max())
        if fmin < 0 or fmax >= len(v):
            bad_face = int(np.argwhere(((f < 0) | (f >= len(v))).any(axis=1))[0, 0])
            raise ValueError(
                f"mesh face {bad_face} has index out of range {f[bad_face].tolist()} "
                f"(valid: 0..{len(v) - 1})")
        f = f.astype(np.int32)
        if normals is not None:
            n = _as_array(normals, np.float64, "mesh normals")
            if n.shape != v.shape:
                raise ValueError(f"mesh normals must have shape {v.shape} like the vertices, got {n.shape}")
            if not np.all(np.isfinite(n)):
                bad = int(np.argwhere(~np.isfinite(n).all(axis=1))[0, 0])
                raise ValueError(f"mesh normal {bad} is not finite: {n[bad].tolist()}")
            # a zero normal has no direction to light: it takes the computed one (else Gouraud
            # lit its vertex with ambient light only, while flat and Phong fell back to faces')
            no_direction = ~(np.abs(n).max(axis=1) > 0.0)
            if no_direction.any():
                from .normals import vertex_normals
                n = np.where(no_direction[:, None], vertex_normals(v, f), n)
        elif crease_angle is not None:
            from .normals import crease_split
            v, f, n = crease_split(v, f, check_crease_angle(crease_angle))
        else:
            from .normals import vertex_normals
            n = vertex_normals(v, f)
        # own, read-only copies: the kernels trust what was validated here (an index written
        # in later would reach them unchecked), and the caller's arrays stay writable
        self._vertices = _frozen(np.array(v, dtype=np.float64, order="C"))
        self._faces = _frozen(np.array(f, dtype=np.int32, order="C"))
        self._normals = _frozen(_unit_or_zero(n))

    # (read-only: an array put in their place would reach the kernels unchecked)
    vertices = property(lambda self: self._vertices, doc="(V, 3) float64, read-only.")
    faces = property(lambda self: self._faces, doc="(F, 3) int32, read-only.")
    normals = property(lambda self: self._normals, doc="(V, 3) float64 unit normals, read-only.")

    def __setattr__(self, name, value):
        if name in ("vertices", "faces", "normals"):
            raise AttributeError(f"Mesh.{name} cannot be changed (the kernels read what the Mesh "
                                 "validated): make a new Mesh")
        super().__setattr__(name, value)

    def __setstate__(self, state):
        # (an unpickled array is writable: made read-only again)
        for key, value in state.items():
            object.__setattr__(self, key, _frozen(np.array(value, order="C"))
                               if isinstance(value, np.ndarray) else value)

    @classmethod
    def from_trimesh(cls, mesh, crease_angle: float | None = None) -> "Mesh":
        """A :class:`Mesh` from a ``trimesh.Trimesh``: its vertices, faces and vertex normals —
        the ones the mesh holds (loaded from the file or assigned), else computed here by
        angle-weighted averaging (trimesh's method, :func:`rasterkern.normals.vertex_normals`;
        trimesh's own computation wants scipy, and without it takes a loop over the vertices).
        A mesh with texture coordinates has a vertex copied wherever they differ: the normals
        are then computed over the positions, the copies of one taking its normal (rasterkern
        reads no texture; normals computed apart would crease the surface along a UV seam).

        Colour comes from the object's :class:`Material`: the mesh's visuals (vertex or face
        colours, textures, its file's materials) are not read; vertex or face colours, which a
        user set or a file held, draw a warning saying so."""
        _warn_unused_colours(mesh)
        if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
            raise ValueError(f"mesh is empty ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces)")
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces)
        if not np.all(np.isfinite(vertices)):
            return cls(vertices, faces)  # raises with the offending vertex
        held = held_vertex_normals(mesh) if crease_angle is None else None
        if held is None and _split_for_texture(mesh) and _valid_faces(faces, len(vertices)):
            # a file's vertex is copied wherever its texture coordinates differ (a UV seam):
            # normals computed on the copies apart would crease the surface along the seam,
            # so they are computed over the positions, and each copy takes its position's
            # (with a crease angle, the copies are joined and the split made anew)
            welded, at = np.unique(vertices, axis=0, return_inverse=True)
            at = at.reshape(-1)
            if crease_angle is not None:
                vertices, faces = welded, at[faces]
            else:
                from .normals import vertex_normals
                held = vertex_normals(welded, at[faces])[at]
        if crease_angle is not None:
            return cls(vertices, faces, crease_angle=crease_angle)
        return cls(vertices, faces, normals=held)

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) unit face normals (counter-clockwise winding); zero for degenerate faces."""
        tri = self.vertices[self.faces]
        return _unit_or_zero(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) minimum and maximum corner of the vertices the faces use (computed once;
        vertices no face uses are not drawn, and do not move the framing)."""
        cached = self.__dict__.get("_bounds")
        if cached is None:
            cached = self._bounds = _corners(self._used_vertices())
        return cached.copy()

    def world_bounds(self, transform: np.ndarray) -> np.ndarray:
        """(2, 3) minimum and maximum corner of the vertices the faces use, placed by the
        (4, 4) affine ``transform`` (a SceneObject's). The last few asked for are kept."""
        transform = np.asarray(transform, dtype=np.float64)
        if np.array_equal(transform, np.eye(4)):
            return self.bounds
        key = transform.tobytes()
        kept = self.__dict__.setdefault("_world_bounds", {})
        cached = kept.get(key)
        if cached is None:
            cached = _corners(self._used_vertices() @ transform[:3, :3].T + transform[:3, 3])
            if len(kept) >= 8:
                kept.pop(next(iter(kept)))
            kept[key] = cached
        return cached.copy()

    def _used_vertices(self) -> np.ndarray:
        """(U, 3) the vertices the faces use (kept)."""
        used = self.__dict__.get("_used")
        if used is None:
            mask = np.zeros(len(self.vertices), dtype=bool)
            mask[self.faces.ravel()] = True
            used = self._used = self.vertices if mask.all() else self.vertices[mask]
        return used

    @property
    def faces_reversed(self) -> np.ndarray:
        """(F, 3) int32 read-only: the faces wound the other way round, (a, c, b) for (a, b, c)
        (made once): what is drawn under a mirroring transform (a negative determinant), which
        turns counter-clockwise faces clockwise."""
        cached = self.__dict__.get("_faces_reversed")
        if cached is None:
            cached = _frozen(np.ascontiguousarray(self.faces[:, [0, 2, 1]]))
            self._faces_reversed = cached
        return cached

    def __repr__(self) -> str:
        return f"Mesh({len(self.vertices)} vertices, {len(self.faces)} faces)"


def check_crease_angle(value) -> float:
    """``value`` as a crease angle in degrees, [0, 180] (ValueError otherwise)."""
    angle = finite_number(value, "mesh crease_angle")
    if not 0.0 <= angle <= 180.0:
        raise ValueError(f"mesh crease_angle must be in [0, 180] degrees, got {value!r}")
    return angle


def _corners(points: np.ndarray) -> np.ndarray:
    """(2, 3) minimum and maximum corner of (N, 3) ``points`` (column by column: several times
    faster than min(axis=0) on an (N, 3) array)."""
    return np.array([[points[:, i].min() for i in range(3)], [points[:, i].max() for i in range(3)]])


def _split_for_texture(mesh) -> bool:
    """True if a ``trimesh.Trimesh`` has texture coordinates, one per vertex: its loader then
    copied a position wherever the coordinates differ."""
    visual = getattr(mesh, "visual", None)
    try:
        uv = visual.uv if getattr(visual, "kind", None) == "texture" else None
    except Exception:
        return False
    return uv is not None and len(uv) == len(mesh.vertices)


def _valid_faces(faces: np.ndarray, count: int) -> bool:
    """``faces`` an (F, 3) array of integers indexing ``count`` vertices (else the Mesh
    constructor says what is wrong)."""
    return (faces.ndim == 2 and faces.shape[1] == 3 and faces.dtype.kind in "iu"
            and faces.min() >= 0 and faces.max() < count)


def held_vertex_normals(mesh):
    """The vertex normals a ``trimesh.Trimesh`` holds for its current vertices (from its file or
    assigned), or None if it would have to compute them."""
    cache = getattr(mesh, "_cache", None)
    try:
        held = cache is not None and "vertex_normals" in cache
    except Exception:  # a trimesh whose cache works otherwise: ask it
        held = True
    return np.asarray(mesh.vertex_normals) if held else None


def _as_array(value, dtype, name: str) -> np.ndarray:
    """``value`` as an array of real numbers (``dtype``, or its own; None: faces, whose
    float-valued indices the caller checks); raises ValueError for
    anything else — complex numbers (whose imaginary part a cast would drop), strings,
    objects."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} could not be read as an array: {exc}") from None
    if raw.dtype.kind not in "iuf":  # (not bool, complex, timedelta, datetime, str, object)
        what = "integer indices" if dtype is None else "real numbers"
        raise ValueError(f"{name} must be {what}, got an array of dtype {raw.dtype}")
    return raw if dtype is None else raw.astype(dtype, copy=False)


def _warn_unused_colours(mesh) -> None:
    """Warn that a trimesh mesh's vertex or face colours are not used (as Python shows
    warnings: once for each line of the caller's code that leads here)."""
    visual = getattr(mesh, "visual", None)
    kind = getattr(visual, "kind", None) if visual is not None else None
    if kind in ("vertex", "face"):
        import sys
        import warnings
        level, caller = 2, sys._getframe(1)   # shown at the first line outside rasterkern
        while caller is not None and caller.f_globals.get("__name__", "").startswith("rasterkern"):
            level, caller = level + 1, caller.f_back
        warnings.warn(f"rasterkern shades with the material's colour: this mesh's {kind} "
                      "colours are not used", UserWarning, stacklevel=level)


def _unit_or_zero(vectors: np.ndarray) -> np.ndarray:
    """Each row divided by its length, zero rows left zero. Rows are scaled by their largest
    component first, so that lengths past the float64 range (1e200) or below it (1e-170,
    whose square is 0) still give their direction."""
    vectors = np.asarray(vectors, dtype=np.float64)
    # (column by column: numpy's reductions along a row of 3 took 2.5x as long, the same sums)
    columns = [vectors[:, k] for k in range(vectors.shape[1])]
    if not columns or not len(vectors):
        return np.zeros(vectors.shape)
    scale = np.abs(columns[0])
    for c in columns[1:]:
        np.maximum(scale, np.abs(c), out=scale)
    scale = scale[:, None]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        scaled = np.where(scale > 0.0, vectors / np.where(scale > 0.0, scale, 1.0), 0.0)
        squares = scaled[:, 0] * scaled[:, 0]
        for k in range(1, scaled.shape[1]):
            squares += scaled[:, k] * scaled[:, k]
        length = np.sqrt(squares)[:, None]
        unit = np.where(length > 0.0, scaled / np.where(length > 0.0, length, 1.0), 0.0)
    return np.ascontiguousarray(unit, dtype=np.float64)


def as_mesh(obj) -> Mesh:
    """Accept an ``rk.Mesh``, a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair."""
    if isinstance(obj, Mesh):
        return obj
    # an object can only be a trimesh.Trimesh if trimesh is imported already: don't import it
    trimesh = sys.modules.get("trimesh")
    if trimesh is not None and isinstance(obj, trimesh.Trimesh):
        return Mesh.from_trimesh(obj)
    if isinstance(obj, (tuple, list)) and len(obj) in (2, 3):
        return Mesh(*obj)
    raise TypeError(
        f"cannot render a {type(obj).__name__}: pass an rk.Mesh, a trimesh.Trimesh, "
        "a trimesh.Scene, a (vertices, faces) pair or an rk.Scene")


# ------------------------------------------------------------------------------------- transforms
def transform_matrix(translate=(0.0, 0.0, 0.0), rotate=(0.0, 0.0, 0.0), scale=1.0) -> np.ndarray:
    """(4, 4) matrix T·R·S: scale (scalar or per axis), then rotate by Euler angles in degrees
    about X, then Y, then Z (extrinsic), then translate."""
    t = finite_vector(translate, "transform translate")
    r = np.radians(finite_vector(rotate, "transform rotate"))
    if np.ndim(scale) == 0:
        s = np.full(3, finite_number(scale, "transform scale"))
    else:
        s = finite_vector(scale, "transform scale")
    if np.any(s == 0.0):
        raise ValueError(f"transform scale must not be zero, got {scale!r}")
    cx, cy, cz = np.cos(r)
    sx, sy, sz = np.sin(r)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = rz @ ry @ rx @ np.diag(s)
    m[:3, 3] = t
    return m


def check_matrix(value, name: str) -> np.ndarray:
    m = _as_array(value, np.float64, name)
    if m.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError(f"{name} must be finite")
    # (in plain floats: checked again at every render, where numpy's allclose and det of a
    # 4x4 took ~40 us; the same tolerances as allclose's)
    rows = m.tolist()
    if not all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(rows[3], (0.0, 0.0, 0.0, 1.0))):
        raise ValueError(f"{name} must be affine (last row 0 0 0 1), got {rows[3]}")
    (a, b, c, _), (d, e, f, _), (g, h, i, _) = rows[:3]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    scale = max(abs(a), abs(b), abs(c), abs(d), abs(e), abs(f), abs(g), abs(h), abs(i))
    if not abs(det) > 1e-8 * scale * scale * scale or abs(det) < 1e-280:
        # (near singular, or tiny: numpy's LU determinant decides, as it always did; the
        # cofactors round, and underflow, otherwise than it does)
        with np.errstate(over="ignore", under="ignore"):
            det = float(np.linalg.det(m[:3, :3]))
    if abs(det) < 1e-300:
        raise ValueError(f"{name} is singular")
    return m


# ---------------------------------------------------------------------------------------- objects
@dataclass
class SceneObject:
    """A mesh placed in the scene with its own material and shading algorithm.

    Args:
        mesh: an ``rk.Mesh``, ``trimesh.Trimesh`` or ``(vertices, faces)`` pair.
        material: the reflection coefficients.
        shading: "wireframe", "flat", "gouraud", "phong" or "auto" (see :mod:`rasterkern.auto`).
        transform: (4, 4) object-to-world matrix (affine), or None for the identity;
            see :func:`transform_matrix`.
        name: a string, for error messages and frame info ("" for none).
    """

    mesh: object
    material: Material = field(default_factory=Material)
    shading: str = "phong"
    transform: object = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.name is None:
            self.name = ""
        if not isinstance(self.name, str):
            raise TypeError(f"object name must be a string, got {self.name!r}")
        self.mesh = as_mesh(self.mesh)
        label = f"object {self.name!r}" if self.name else "object (unnamed)"
        if not isinstance(self.material, Material):
            raise TypeError(f"{label}: material must be an rk.Material")
        check_shading(self.shading)
        self.transform = np.eye(4) if self.transform is None else check_matrix(
            self.transform, f"{label} transform")

    @property
    def drawn_faces(self) -> np.ndarray:
        """(F, 3) int32: the mesh's faces as the transform leaves them wound: as given, or
        (a, c, b) under a mirroring transform (a negative determinant), which turns
        counter-clockwise faces clockwise; so front faces stay front faces (trimesh's
        apply_transform and glTF do the same)."""
        if np.linalg.det(self.transform[:3, :3]) > 0.0:
            return self.mesh.faces
        return self.mesh.faces_reversed


@dataclass
class Scene:
    """Everything one frame needs: objects, lights, ambient intensity and a camera.

    Args:
        objects: the :class:`SceneObject` list, rendered in order (ties in depth keep the earlier).
        lights: any number of :class:`PointLight` / :class:`DirectionalLight`; None (the
            default) for two lights framing the scene (:func:`default_lights_for`), ``[]``
            for none (ambient light only).
        ambient: Ia, scalar or RGB, >= 0.
        camera: a :class:`Camera` or :class:`OrthographicCamera` (``render`` may override it).
        background: RGB written where no surface is (default black, 0).
    """

    objects: list = field(default_factory=list)
    lights: list | None = None
    ambient: object = 1.0
    camera: object = None
    background: object = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if isinstance(self.objects, SceneObject):  # (one object: a scene of one)
            self.objects = [self.objects]
        if isinstance(self.objects, (str, bytes)) or not isinstance(self.objects, Iterable):
            raise TypeError(f"scene objects must be a list of rk.SceneObject, got "
                            f"{type(self.objects).__name__}")
        self.objects = list(self.objects)
        for i, obj in enumerate(self.objects):
            if not isinstance(obj, SceneObject):
                raise TypeError(f"scene object {i} must be an rk.SceneObject, got {type(obj).__name__}")
        if self.lights is not None:
            self.lights = _light_list(self.lights, "scene lights", "scene light")
        self.ambient = tuple(rgb(self.ambient, "scene ambient").tolist())
        self.background = tuple(rgb(self.background, "scene background").tolist())
        if self.camera is not None and not isinstance(self.camera, (Camera, OrthographicCamera)):
            raise TypeError(f"scene camera must be an rk.Camera or rk.OrthographicCamera, got {self.camera!r}")

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) world-space bounds of every object: of its vertices that faces use, placed
        by its transform (not its box's corners, which a rotation would take outside them)."""
        if not self.objects:
            return np.zeros((2, 3))
        each = np.array([obj.mesh.world_bounds(obj.transform) for obj in self.objects])
        return np.stack([each[:, 0].min(axis=0), each[:, 1].max(axis=0)])

    @classmethod
    def from_trimesh_scene(cls, tscene, material: Material | None = None, shading: str = "phong",
                           **kwargs) -> "Scene":
        """A scene from a ``trimesh.Scene`` (e.g. a GLB with several nodes): one object per node
        that holds a Trimesh, placed with the node's world transform. Nodes that share a
        geometry (instances) share one :class:`Mesh`; a node scaled to zero (a way of hiding
        it, which draws nothing) is left out."""
        objects = []
        meshes = {}
        for node_name, geom, transform in drawn_nodes(tscene):
            if id(geom) not in meshes:
                meshes[id(geom)] = Mesh.from_trimesh(geom)
            objects.append(SceneObject(meshes[id(geom)], material or Material(), shading,
                                       transform, name=node_name))
        if not objects:
            raise ValueError("trimesh scene holds no triangle meshes")
        return cls(objects=objects, **kwargs)


def drawn_nodes(tscene) -> list:
    """(node name, geometry, (4, 4) float64 world transform) of each node of a
    ``trimesh.Scene`` that draws something: it holds a Trimesh with faces (not a point cloud,
    a path or an empty mesh) and is not scaled to nothing. Nodes that share a geometry
    (instances) give the same geometry object."""
    import trimesh
    out = []
    for node in tscene.graph.nodes_geometry:
        transform, geom_name = tscene.graph[node]
        geom = tscene.geometry[geom_name]
        if (isinstance(geom, trimesh.Trimesh) and len(geom.faces)
                and not scaled_to_nothing(transform)):
            out.append((str(node), geom, np.asarray(transform, dtype=np.float64)))
    return out


def scaled_to_nothing(transform) -> bool:
    """Whether a scene node's (4, 4) transform scales everything to one point (its linear part
    is zero): such a node draws nothing, and glTF files hide nodes so."""
    linear = np.asarray(transform, dtype=np.float64)[:3, :3]
    return bool(np.all(linear == 0.0))


def camera_from_trimesh(tscene, width: int | None = None,
                        height: int | None = None) -> Camera | None:
    """The camera a ``trimesh.Scene`` holds (a glTF file's, or one set with ``set_camera``) as
    an :class:`rk.Camera`, or None if it holds none (its ``camera`` attribute is not read then:
    trimesh would make one up and keep it). Pose from the scene's ``camera_transform`` (the
    camera looks down its −Z axis, +Y up: OpenGL's convention, as here), the vertical field of
    view and the near and far distances from its camera; the size is ``width`` × ``height``,
    default the camera's resolution."""
    if not tscene.has_camera:
        return None
    cam = tscene.camera
    pose = np.asarray(tscene.camera_transform, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError("trimesh scene camera: its transform is not a finite 4x4 matrix")
    eye = pose[:3, 3]
    if width is None or height is None:
        width, height = (int(v) for v in cam.resolution)
    return Camera(eye=tuple(eye), target=tuple(eye - pose[:3, 2]), up=tuple(pose[:3, 1]),
                  fov_y=float(cam.fov[1]), width=width, height=height,
                  near=float(cam.z_near), far=float(cam.z_far))


def default_lights_for(bounds: np.ndarray) -> list:
    """Two lights framing a bounding box: a key light above-right-front and a dimmer fill."""
    center = bounds.mean(axis=0)
    size = float(np.linalg.norm(bounds[1] - bounds[0])) or 1.0
    key = center + size * np.array([1.0, 1.5, 2.0])
    if not np.all(np.abs(key) <= MAX_MAGNITUDE):
        raise ValueError(f"the default lights cannot be placed for a scene this large (its "
                         f"bounds span {size:.3g}; the key light would lie beyond ±{MAX_MAGNITUDE:g}): "
                         "give the lights, or scale the scene down")
    return [PointLight(position=tuple(key), intensity=0.8),
            DirectionalLight(direction=(0.5, -0.3, -1.0), intensity=0.3)]


def framing_radius(bounds: np.ndarray) -> float:
    """The radius of the sphere about the centre of ``bounds`` ((2, 3) corners) that a framing
    camera fits in the image: half the box's diagonal, however small (a floor at 1e-6 framed a
    mesh of 1e-8 as a speck); a single point gets one relative to its distance from the
    origin."""
    radius = float(np.linalg.norm(bounds[1] - bounds[0])) / 2.0
    if not radius > 0.0:
        radius = max(float(np.linalg.norm(bounds.mean(axis=0))), 1.0) * 1e-6
    return radius


# A framing camera leaves this much room around the scene's sphere (its view is 5 % wider).
FRAMING_MARGIN = 1.05


def framing_distance(radius: float, fov_y: float, width: int, height: int) -> float:
    """How far from a sphere of ``radius`` a perspective camera with vertical field of view
    ``fov_y`` (degrees) must stand for the sphere, with FRAMING_MARGIN, to fit a
    ``width`` x ``height`` image: within the narrower of the vertical and horizontal views
    (the horizontal one for a portrait image)."""
    half = math.radians(fov_y) / 2.0
    half = min(half, math.atan(math.tan(half) * width / height))
    return radius / math.sin(half) * FRAMING_MARGIN


def framing_view_height(radius: float, width: int, height: int) -> float:
    """The view height an orthographic camera needs for a sphere of ``radius``, with
    FRAMING_MARGIN, to fit a ``width`` x ``height`` image (taller than the sphere in a
    portrait image, whose width is the narrower side)."""
    return 2.0 * FRAMING_MARGIN * radius * max(1.0, height / width)


def fitted_depth_range(eye, bounds: np.ndarray) -> tuple:
    """(near, far) for a camera at ``eye`` that holds all of ``bounds`` ((2, 3) corners): the
    far plane beyond the scene's sphere, the near one before it, or 1e-4 of the far distance
    for an eye inside it."""
    center = bounds.mean(axis=0)
    radius = framing_radius(bounds)
    dist = float(np.linalg.norm(np.asarray(eye, dtype=np.float64) - center))
    far = dist + radius * 2.0
    return max(dist - radius * 2.0, far * 1e-4), far


def camera_for(bounds, width: int = 640, height: int = 480, fov_y: float = 40.0,
               direction: Sequence[float] = (0.35, 0.35, 1.0),
               up: Sequence[float] | None = None) -> Camera:
    """A perspective camera looking at the centre of ``bounds`` from ``direction``, framing it:
    the bounding sphere fits the narrower of the image's two views (see framing_distance).

    Args:
        bounds: (2, 3) world-space [min corner, max corner], or anything with such a
            ``bounds`` attribute (an ``rk.Mesh``, ``rk.Scene``, ``trimesh.Trimesh``).
        width, height: image size in pixels.  fov_y: vertical field of view, degrees in
            (0, 180).  direction: (3,) from the centre towards the eye, any non-zero length.
        up: (3,) the camera's up; default +Y, or −Z where ``direction`` is (within 1e-6 rad)
            straight up or down (a plan view: +X to the right, −Z at the top from above).
    """
    bounds = _framing_bounds(bounds)
    width = positive_int(width, "camera_for width")
    height = positive_int(height, "camera_for height")
    fov_y = positive_number(fov_y, "camera_for fov_y")
    if not fov_y < 180.0:
        raise ValueError(f"camera_for: fov_y must be below 180 degrees, got {fov_y}")
    d = _unit_or_zero(finite_vector(direction, "camera_for direction")[None, :])[0]
    if not np.any(d != 0.0):
        raise ValueError(f"camera_for direction must not be zero, got {direction!r}")
    if up is None:
        up = (0.0, 0.0, -1.0) if float(np.hypot(d[0], d[2])) < 1e-6 else (0.0, 1.0, 0.0)
    else:
        up = tuple(finite_vector(up, "camera_for up").tolist())
    center = bounds.mean(axis=0)
    radius = framing_radius(bounds)
    dist = framing_distance(radius, fov_y, width, height)
    near = max(dist - radius * 2.0, dist * 1e-3)
    if not near >= MIN_NEAR:
        raise ValueError(f"the scene is too small to frame: its bounding sphere's radius is "
                         f"{radius:.3g}, and a camera framing it would need its near distance "
                         f"below {MIN_NEAR:g} (give a camera, or scale the scene up)")
    eye = center + d * dist
    return Camera(eye=tuple(eye), target=tuple(center), up=up, fov_y=fov_y,
                  width=width, height=height, near=near, far=dist + radius * 2.0)


def _framing_bounds(bounds) -> np.ndarray:
    """camera_for's ``bounds`` as a finite (2, 3) float64 array, min corner first."""
    if not isinstance(bounds, np.ndarray) and hasattr(bounds, "bounds"):
        bounds = bounds.bounds
    try:
        b = np.array(bounds, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"camera_for: bounds must be a (2, 3) array of [min, max] corners or "
                        f"a mesh or scene with bounds, got {type(bounds).__name__}") from None
    if b.shape != (2, 3):
        raise ValueError(f"camera_for: bounds must have shape (2, 3) ([min corner, max corner]), "
                         f"got shape {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(np.abs(b) > MAX_MAGNITUDE):
        raise ValueError(f"camera_for: bounds must be finite, within ±{MAX_MAGNITUDE:g}")
    if np.any(b[0] > b[1]):
        raise ValueError("camera_for: bounds[0] (the min corner) must not exceed bounds[1]")
    return b


def check_shader_mode(obj: SceneObject, name: str) -> None:
    """Refuse an object whose shading function its algorithm cannot call (``name``: how
    errors call the object)."""
    if obj.material.shader is not None and obj.shading in ("flat", "auto"):
        raise ValueError(f"object {name!r}: a shader runs per pixel (shading='phong') or per "
                         f"vertex (shading='gouraud'), not with shading={obj.shading!r}")


def _light_list(lights, what: str, each: str) -> list:
    """``lights`` as a list, each checked; a single light is taken as a list of one."""
    if isinstance(lights, (PointLight, DirectionalLight)):
        return [lights]
    if isinstance(lights, (str, bytes)) or not isinstance(lights, Iterable):
        raise TypeError(f"{what} must be a list of PointLight / DirectionalLight, got {lights!r}")
    out = list(lights)
    for i, light in enumerate(out):
        if not isinstance(light, (PointLight, DirectionalLight)):
            raise TypeError(f"{each} {i} must be a PointLight or DirectionalLight, got {light!r}")
    return out


def iter_lights(lights: Iterable) -> list:
    """The ``lights`` argument as a list of lights (one light alone is a list of one)."""
    return _light_list(lights, "lights", "light")
