"""Scene files: TOML describing camera, lights, ambient light and objects.

A scene file never imports or runs code. Every key is checked: an unknown key, a wrong type, a
missing file or a value out of range raises :class:`SceneError` naming the file, the key and the
value. See the README's "Scene files" section for the format.
"""

from __future__ import annotations

import functools
import io
import math
import numbers
import os
import sys
from pathlib import Path

import numpy as np

from .camera import Camera, OrthographicCamera
from .scene import (SHADING_MODES, DirectionalLight, Material, Mesh, PointLight, Scene,
                    SceneObject, camera_for, check_crease_angle, check_matrix, check_shader_mode,
                    default_lights_for, fitted_depth_range, framing_radius, framing_view_height,
                    drawn_nodes, held_vertex_normals, transform_matrix)
from .validate import coordinate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class SceneError(ValueError):
    """A scene file is unreadable or holds a bad value; the message names file, key and value."""


_TOP_KEYS = {"camera", "lights", "objects", "ambient", "background"}
_CAMERA_KEYS = {"type", "eye", "target", "up", "fov_y", "view_height", "width", "height", "near", "far"}
_POINT_KEYS = {"type", "position", "intensity"}
_DIRECTIONAL_KEYS = {"type", "direction", "intensity"}
_OBJECT_KEYS = {"name", "mesh", "primitive", "params", "material", "shading", "transform", "crease_angle"}
_MATERIAL_KEYS = {"ka", "kd", "ks", "shininess", "color", "specular_color", "normalize", "shader",
                  "shader_params"}
_TRANSFORM_KEYS = {"translate", "rotate", "scale", "matrix"}


# Files taken as a mesh rather than a TOML scene (what trimesh reads): the scene is that mesh,
# shaded Phong with the default material, lights and camera.
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".dae", ".3mf")


# (Python's TOML reader recurses into nested arrays and tables; a few hundred levels exhaust it)
NESTED_TOO_DEEPLY = "arrays or tables nested too deeply"


def load_scene(path, size: tuple | None = None) -> Scene:
    """Read a TOML scene file into an :class:`rk.Scene`. Mesh paths are relative to the file.
    A mesh file (see MESH_SUFFIXES) gives a scene of that one mesh, default everything else.
    ``size``: (width, height) for the camera instead of the file's; a camera the file leaves
    to be framed is framed at that size."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"load_scene takes a file path, got {type(path).__name__}")
    p = Path(path)
    if p.is_dir():
        raise SceneError(f"scene file {str(p)!r} is a folder, not a file")
    if not p.is_file():
        raise SceneError(f"scene file {str(p)!r} not found")
    if p.suffix.lower() in MESH_SUFFIXES:
        return scene_from_dict({"objects": [{"mesh": p.name}]}, base_dir=p.parent, source=str(p),
                               size=size)
    try:
        data = toml_of(p.read_bytes())
    except tomllib.TOMLDecodeError as exc:
        hint = "" if p.suffix.lower() == ".toml" else (
            f" (a scene file is TOML; a mesh file must end in {', '.join(MESH_SUFFIXES)})")
        raise SceneError(f"{p}: not valid TOML: {exc}{hint}") from None
    except UnicodeDecodeError:
        raise SceneError(f"{p}: not valid TOML: not UTF-8 text") from None
    except RecursionError:
        raise SceneError(f"{p}: not valid TOML: {NESTED_TOO_DEEPLY}") from None
    except OSError as exc:
        raise SceneError(f"{p}: cannot read: {exc.strerror}") from None
    return scene_from_dict(data, base_dir=p.parent, source=str(p), size=size)


def toml_of(raw: bytes) -> dict:
    """The tables of a TOML file's bytes, UTF-8 with or without the byte-order mark some
    editors write first (which TOML's reader refuses as an invalid statement). Raises what
    ``tomllib.loads`` raises, and UnicodeDecodeError."""
    from .objfile import without_bom
    return tomllib.loads(without_bom(raw).decode("utf-8"))


def scene_from_dict(data: dict, base_dir=".", source: str = "scene",
                    size: tuple | None = None, check_only: bool = False) -> Scene:
    """Build a Scene from the parsed TOML tables (see :func:`load_scene`). ``check_only``:
    validate everything but what a mesh file holds, reading none and building no primitive
    (each object's mesh is then a stand-in, a tetrahedron in the unit cube): the check of a
    scene a batch job renders later."""
    ctx = _Context(source, Path(base_dir))
    ctx.check_only = check_only
    ctx.check_keys(data, _TOP_KEYS, "")
    objects_data = data.get("objects")
    if objects_data is None or (isinstance(objects_data, list) and not objects_data):
        raise SceneError(f"{source}: no [[objects]]: a scene needs at least one object")
    objects, keys = [], []
    for i, od in enumerate(ctx.table_list(objects_data, "objects")):
        made = _object(ctx, od, f"objects[{i}]")
        objects.extend(made)
        keys.extend([f"objects[{i}].material"] * len(made))
    lights = [_light(ctx, ld, f"lights[{i}]")
              for i, ld in enumerate(ctx.table_list(data.get("lights", []), "lights"))]
    ambient = _colour(ctx, data, "ambient", 0.2)
    background = _colour(ctx, data, "background", (0.0, 0.0, 0.0))
    scene = ctx.call(lambda: Scene(objects=objects, lights=lights, ambient=ambient, background=background),
                     "ambient/background")
    if "lights" not in data:
        scene.lights = ctx.call(lambda: default_lights_for(scene.bounds), "")
    from .render import check_light_ranges
    for obj, key in zip(objects, keys):   # (as rendering would refuse them, with any camera)
        ctx.call(lambda: check_light_ranges(obj, obj.name, scene.lights, scene.ambient), key)
    if "camera" in data:
        scene.camera = _camera(ctx, data["camera"], "camera", scene, size)
    else:
        scene.camera = ctx.call(lambda: camera_for(scene.bounds, *(size or (640, 480))), "")
    return scene


class _Context:
    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir
        self.check_only = False   # (see scene_from_dict)

    def fail(self, key: str, message: str):
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        raise SceneError(where + message)

    def check_keys(self, table, allowed: set, key: str) -> None:
        if not isinstance(table, dict):
            self.fail(key, f"must be a table, got {table!r}")
        for k in table:
            if k not in allowed:
                name = f"{key}.{k}" if key else k
                self.fail(name, f"unknown key (allowed: {', '.join(sorted(allowed))})")

    def table_list(self, value, key: str) -> list:
        if isinstance(value, dict):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            self.fail(key, f"must be an array of tables ([[{key}]]), got {value!r}")
        return value

    def number(self, table: dict, k: str, key: str, default=None):
        if k not in table:
            return default
        v = table[k]
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            self.fail(f"{key}.{k}", f"must be a number, got {v!r}")
        if not math.isfinite(float(v)):
            self.fail(f"{key}.{k}", f"must be finite, got {v!r}")
        return v

    def vector(self, table: dict, k: str, key: str, default=None, allow_scalar: bool = False):
        if k not in table:
            return default
        v = table[k]
        if allow_scalar and isinstance(v, numbers.Real) and not isinstance(v, bool):
            return self.number(table, k, key)
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in v)):
            what = "a number or 3 numbers" if allow_scalar else "3 numbers"
            self.fail(f"{key}.{k}", f"must be {what}, got {v!r}")
        return tuple(float(x) for x in v)

    def string(self, table: dict, k: str, key: str, default=None, choices=None):
        if k not in table:
            return default
        v = table[k]
        if not isinstance(v, str):
            self.fail(f"{key}.{k}", f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            self.fail(f"{key}.{k}", f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def call(self, fn, key: str):
        """Run a constructor, turning its ValueError/TypeError into a SceneError at ``key``."""
        try:
            return fn()
        except SceneError:
            raise
        except (ValueError, TypeError) as exc:
            self.fail(key, str(exc))


def _camera(ctx: _Context, cd, key: str, scene: Scene, size: tuple | None = None):
    ctx.check_keys(cd, _CAMERA_KEYS, key)
    kind = ctx.string(cd, "type", key, "perspective", ("perspective", "orthographic"))
    fov_y = ctx.number(cd, "fov_y", key, 40.0) if kind == "perspective" else 40.0
    kwargs = {}
    for k in ("width", "height"):
        if k in cd:
            v = cd[k]
            if isinstance(v, bool) or not isinstance(v, int):
                ctx.fail(f"{key}.{k}", f"must be an integer, got {v!r}")
            kwargs[k] = v
    if size is not None:
        kwargs["width"], kwargs["height"] = size
    # the eye a camera without one gets frames the scene at the field of view and size given
    # (bad ones are refused by the Camera below)
    width, height = kwargs.get("width", 640), kwargs.get("height", 480)
    width, height = (width if width > 0 else 640), (height if height > 0 else 480)
    framing = ctx.call(lambda: camera_for(scene.bounds, width, height,
                                          fov_y=fov_y if 0.0 < fov_y < 180.0 else 40.0), key)
    eye = ctx.vector(cd, "eye", key, framing.eye)
    for k in ("eye", "target"):   # (before the planes are fitted from them)
        if k in cd:
            ctx.call(lambda: coordinate(cd[k], f"camera {k}"), f"{key}.{k}")
    # (an eye given without near or far: planes fitted around the scene from there)
    near, far = (framing.near, framing.far) if "eye" not in cd else _fitted(eye, scene)
    kwargs.update(eye=eye, target=ctx.vector(cd, "target", key, framing.target),
                  up=ctx.vector(cd, "up", key, (0.0, 1.0, 0.0)),
                  near=ctx.number(cd, "near", key, near), far=ctx.number(cd, "far", key, far))
    if kind == "perspective":
        if "view_height" in cd:
            ctx.fail(f"{key}.view_height", "is for orthographic cameras (type = \"orthographic\")")
        kwargs["fov_y"] = fov_y
        ctx.call(lambda: Camera(fov_y=fov_y), f"{key}.fov_y")  # (named by its own key)
        return ctx.call(lambda: Camera(**kwargs), key)
    if "fov_y" in cd:
        ctx.fail(f"{key}.fov_y", "is for perspective cameras")
    # (the default frames the scene's sphere, as the eye does)
    kwargs["view_height"] = ctx.number(cd, "view_height", key, framing_view_height(
        framing_radius(scene.bounds), width, height))
    ctx.call(lambda: OrthographicCamera(view_height=kwargs["view_height"]), f"{key}.view_height")
    return ctx.call(lambda: OrthographicCamera(**kwargs), key)


def _colour(ctx: _Context, data: dict, k: str, default):
    """A top-level RGB value (a number or 3 numbers; not booleans or strings)."""
    if k not in data:
        return default
    v = data[k]
    if isinstance(v, numbers.Real) and not isinstance(v, bool):
        return v
    if (not isinstance(v, list) or len(v) != 3
            or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in v)):
        ctx.fail(k, f"must be a number or 3 numbers, got {v!r}")
    return tuple(v)


def _fitted(eye, scene: Scene) -> tuple:
    """(near, far) around the scene from ``eye`` (the defaults (0.1, 100) where the eye is not
    a finite 3-vector: the Camera refuses it, naming the eye)."""
    try:
        e = np.asarray(eye, dtype=np.float64)
        if e.shape == (3,) and np.all(np.isfinite(e)):
            return fitted_depth_range(e, scene.bounds)
    except (TypeError, ValueError):
        pass
    return 0.1, 100.0


def _light(ctx: _Context, ld: dict, key: str):
    kind = ctx.string(ld, "type", key, None, ("point", "directional"))
    if kind is None:
        ctx.fail(f"{key}.type", "missing: \"point\" or \"directional\"")
    if kind == "point":
        ctx.check_keys(ld, _POINT_KEYS, key)
        if "position" not in ld:
            ctx.fail(f"{key}.position", "missing")
        pos = ctx.vector(ld, "position", key)
        intensity = ctx.vector(ld, "intensity", key, 1.0, allow_scalar=True)
        return ctx.call(lambda: PointLight(pos, intensity), key)
    ctx.check_keys(ld, _DIRECTIONAL_KEYS, key)
    if "direction" not in ld:
        ctx.fail(f"{key}.direction", "missing")
    direction = ctx.vector(ld, "direction", key)
    intensity = ctx.vector(ld, "intensity", key, 1.0, allow_scalar=True)
    return ctx.call(lambda: DirectionalLight(direction, intensity), key)


def _material(ctx: _Context, md, key: str) -> Material:
    ctx.check_keys(md, _MATERIAL_KEYS, key)
    kwargs = {}
    for k in ("ka", "kd", "ks", "shininess"):
        if k in md:
            kwargs[k] = ctx.number(md, k, key)
    for k in ("color", "specular_color"):
        if k in md:
            kwargs[k] = ctx.vector(md, k, key, allow_scalar=True)
    if "normalize" in md:
        if not isinstance(md["normalize"], bool):
            ctx.fail(f"{key}.normalize", f"must be true or false, got {md['normalize']!r}")
        kwargs["normalize"] = md["normalize"]
    if "shader" in md:
        # built-in shaders only: a scene file never imports or runs code
        from .shaders import BUILTIN
        v = md["shader"]
        if not isinstance(v, str) or v not in BUILTIN:
            ctx.fail(f"{key}.shader", f"must be a built-in shader ({', '.join(BUILTIN)}), got {v!r}; "
                     "a shader from a Python module is an explicit opt-in: rasterkern render "
                     "--shader MODULE:FUNCTION, or rk.Material(shader=...)")
        kwargs["shader"] = v
    if "shader_params" in md:
        v = md["shader_params"]
        if (not isinstance(v, list)
                or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in v)):
            ctx.fail(f"{key}.shader_params", f"must be a list of up to 8 numbers, got {v!r}")
        kwargs["shader_params"] = tuple(float(x) for x in v)
    # each value alone first, so that a value out of range is named by its own key
    # (objects[0].material.ks: material ks must be >= 0, ...)
    for k, v in kwargs.items():
        if k != "normalize":
            ctx.call(lambda: Material(**{k: v}), f"{key}.{k}")
    return ctx.call(lambda: Material(**kwargs), key)


def _transform(ctx: _Context, td, key: str) -> np.ndarray:
    ctx.check_keys(td, _TRANSFORM_KEYS, key)
    if "matrix" in td:
        if len(td) > 1:
            ctx.fail(f"{key}.matrix", "cannot be combined with translate/rotate/scale")
        m = td["matrix"]
        if (not isinstance(m, list) or len(m) != 4
                or not all(isinstance(r, list) and len(r) == 4 for r in m)
                or not all(isinstance(x, numbers.Real) and not isinstance(x, bool)
                           for r in m for x in r)):
            ctx.fail(f"{key}.matrix", f"must be 4 rows of 4 numbers, got {m!r}")
        return ctx.call(lambda: check_matrix(m, "the matrix"), f"{key}.matrix")
    translate = ctx.vector(td, "translate", key, (0.0, 0.0, 0.0))
    rotate = ctx.vector(td, "rotate", key, (0.0, 0.0, 0.0))
    scale = ctx.vector(td, "scale", key, 1.0, allow_scalar=True)
    return ctx.call(lambda: transform_matrix(translate, rotate, scale), key)


def _object(ctx: _Context, od: dict, key: str) -> list:
    ctx.check_keys(od, _OBJECT_KEYS, key)
    name = ctx.string(od, "name", key, key)
    shading = ctx.string(od, "shading", key, "phong", SHADING_MODES)
    material = _material(ctx, od.get("material", {}), f"{key}.material")
    transform = _transform(ctx, od.get("transform", {}), f"{key}.transform")
    crease = ctx.number(od, "crease_angle", key)
    if crease is not None:
        ctx.call(lambda: check_crease_angle(crease), f"{key}.crease_angle")
    if ("mesh" in od) == ("primitive" in od):
        ctx.fail(key, "needs exactly one of 'mesh' (a file) or 'primitive'")
    if "primitive" in od:
        if crease is not None:
            ctx.fail(f"{key}.crease_angle", "applies to mesh files only (primitives have exact normals)")
        from . import primitives
        prim = ctx.string(od, "primitive", key)
        params = od.get("params", {})
        if not isinstance(params, dict):
            ctx.fail(f"{key}.params", f"must be a table, got {params!r}")
        if ctx.check_only:
            ctx.call(lambda: primitives.check(prim, **params), f"{key}.primitive")
            # (the box that holds every vertex: placed as the primitive would be, unbuilt)
            mesh = _stand_in_box(tuple(map(tuple, primitives.box(prim, **params).tolist())))
        else:
            tess = ctx.call(lambda: primitives.make(prim, **params), f"{key}.primitive")
            mesh = Mesh(tess.vertices, tess.faces, normals=tess.normals)
        return [_checked(ctx, ctx.call(lambda: SceneObject(mesh, material, shading, transform, name), key),
                         key, placed=True)]
    if "params" in od:
        ctx.fail(f"{key}.params", "applies to primitives only")
    rel = ctx.string(od, "mesh", key)
    path = (ctx.base_dir / rel) if not Path(rel).is_absolute() else Path(rel)
    if ctx.check_only:
        _check_mesh_file(ctx, path, f"{key}.mesh")
        return [_checked(ctx, ctx.call(lambda: SceneObject(_stand_in_mesh(), material, shading,
                                                           transform, name), key), key)]
    return [_checked(ctx, ctx.call(lambda: SceneObject(m, material, shading, transform @ t,
                                                       f"{name}/{n}" if n else name), key), key)
            for m, t, n in _load_meshes(ctx, path, f"{key}.mesh", crease)]


def _checked(ctx: _Context, obj: SceneObject, key: str, placed: bool = False) -> SceneObject:
    """``obj``, refused at ``key`` where rendering it would refuse it with any camera: a shader
    its shading cannot call, vertices placed beyond the float32 range the kernels compute in
    (with check_only, only where ``placed``: a primitive's stand-in is the box that holds its
    vertices, while a mesh file is not read)."""
    from .render import _world_box
    ctx.call(lambda: check_shader_mode(obj, obj.name), f"{key}.shading")
    if placed or not ctx.check_only:
        ctx.call(lambda: _world_box(obj, obj.name), f"{key}.transform")
    return obj


@functools.lru_cache(maxsize=1)
def _stand_in_mesh() -> Mesh:
    """The mesh of an object whose mesh is not read (scene_from_dict's check_only)."""
    return Mesh([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


@functools.lru_cache(maxsize=64)
def _stand_in_box(box: tuple) -> Mesh:
    """A mesh of the corners of ``box`` ((min corner, max corner)): scene_from_dict's
    check_only stand-in for a primitive whose vertices it holds."""
    (x0, y0, z0), (x1, y1, z1) = box
    corners = [[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    return Mesh(corners, [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def load_with_trimesh(path: Path, **kwargs):
    """``trimesh.load(path, process=False, **kwargs)``; a file it cannot read is a ValueError
    saying why (the file is empty, a reader's module is missing, or it is damaged), without
    the file's name, which the caller's message gives."""
    if path.stat().st_size == 0:
        raise ValueError("the file is empty")
    import trimesh
    rewritten = None
    if path.suffix.lower() == ".ply":
        from .plyfile import DamagedPly, read_mixed_binary_ply
        try:  # (faces of different lengths, which trimesh's binary reader misreads)
            mixed = read_mixed_binary_ply(path)
        except DamagedPly as exc:
            raise ValueError(f"damaged, or not a valid PLY file ({exc})") from None
        if mixed is not None:
            return mixed
    if path.suffix.lower() == ".obj":
        # (trimesh drops a first line that starts with a byte-order mark, indented lines and
        # "v<tab>" ones, refuses a comment after a face, counts relative indices from the
        # file's end, and copies vertices at UV seams and splits faces by material)
        from .objfile import absolute_indices, plain_lines, without_bom, without_texture
        data = path.read_bytes()
        text = plain_lines(without_bom(data))
        text = without_texture(absolute_indices(text) or text)
        rewritten = text if text is not data else None
    try:
        if rewritten is not None:
            return trimesh.load(io.BytesIO(rewritten), file_type="obj", process=False,
                                resolver=trimesh.resolvers.FilePathResolver(str(path)), **kwargs)
        return trimesh.load(str(path), process=False, **kwargs)
    except ModuleNotFoundError as exc:  # a reader trimesh has but whose module is not installed
        module = repr(exc.name) if exc.name else f"({exc})"
        if path.suffix.lower() == ".stl":
            # trimesh reads an STL that is not a whole binary one as text
            raise ValueError(f"it is not a complete binary STL (truncated or damaged?), and "
                             f"reading it as a text STL needs the module {module}, which is not "
                             "installed") from None
        raise ValueError(f"trimesh's reader for it needs the module {module}, which is not "
                         "installed (a damaged file can also send it to such a reader)") from None
    except FileNotFoundError as exc:  # a file this one refers to (a glTF's buffer, ...)
        missing = str(exc.filename or (exc.args[0] if exc.args else ""))
        # (a name the file does not hold is one its reader made up: trimesh's glTF reader asks
        # for "model.gltf" when it cannot parse the file)
        if missing and Path(missing).name.encode() in path.read_bytes():
            raise ValueError(f"a file it refers to is missing: {missing!r} (looked for beside "
                             "it)") from None
        raise ValueError(f"damaged, or not a valid {path.suffix.lstrip('.').upper()} file (its "
                         "reader could not parse it)") from None
    except Exception as exc:  # trimesh raises many kinds, some from deep in numpy
        if "pip install" in str(exc):  # a reader whose module is missing, as trimesh words it
            raise ValueError(f"trimesh's reader for it needs a module that is not installed "
                             f"(trimesh says: {exc})") from None
        kind = path.suffix.lstrip(".").upper() or "mesh"
        if "file_type" in str(exc) and "not supported" in str(exc):
            raise ValueError(f"not a mesh format trimesh reads ({', '.join(MESH_SUFFIXES)} "
                             "are)") from None
        raise ValueError(f"damaged, or not a valid {kind} file (the reader said: {exc})") from None


def _check_mesh_file(ctx: _Context, path: Path, key: str) -> None:
    if path.is_dir():
        ctx.fail(key, f"{str(path)!r} is a folder, not a mesh file")
    if not path.is_file():
        ctx.fail(key, f"mesh file {str(path)!r} not found")


def _load_meshes(ctx: _Context, path: Path, key: str, crease):
    """(Mesh, node transform, node name) for each triangle mesh a file holds."""
    _check_mesh_file(ctx, path, key)
    if path.suffix.lower() == ".obj":
        from .objfile import read_simple_obj
        simple = ctx.call(lambda: read_simple_obj(path), key)
        if simple is not None:  # positions and triangles only: no need for trimesh
            v, f = simple
            return [(ctx.call(lambda: Mesh(v, f, crease_angle=crease), key), np.eye(4), "")]
    import trimesh
    is_stl = path.suffix.lower() == ".stl"
    try:
        loaded = load_with_trimesh(path)
    except ValueError as exc:
        ctx.fail(key, f"cannot load mesh file {str(path)!r}: {exc}")
    parts = []
    if isinstance(loaded, trimesh.Scene):
        named = len(loaded.graph.nodes_geometry) > 1
        parts = [(geom, transform, node if named else "")
                 for node, geom, transform in drawn_nodes(loaded)]
    elif isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
        parts.append((loaded, np.eye(4), ""))
    if is_stl:
        # STL stores each triangle's corners apart: joined at equal positions, so that the
        # vertex normals are smooth across the faces as in every other format (trimesh's own
        # default on loading)
        with np.errstate(invalid="ignore"):  # (a NaN corner: named when the mesh is made)
            for geom, _, _ in parts:
                geom.merge_vertices()
    if not parts:
        ctx.fail(key, f"mesh file {str(path)!r} holds no triangles (faces of three or more "
                      "corners; points, lines and two-corner faces are not drawn)")
    # glTF: "when normals are not specified, client implementations MUST calculate flat
    # normals" (glTF 2.0, 3.7.2.1), unless the scene file gives a crease angle
    flat_unless_given = path.suffix.lower() in (".gltf", ".glb") and crease is None
    meshes = {}  # (instances: nodes that share a geometry share one Mesh)
    for g, _, _ in parts:
        if id(g) not in meshes:
            angle = 0.0 if flat_unless_given and held_vertex_normals(g) is None else crease
            meshes[id(g)] = ctx.call(lambda g=g, a=angle: Mesh.from_trimesh(g, crease_angle=a),
                                     key)
    return [(meshes[id(g)], t, n) for g, t, n in parts]


def default_scene_path() -> Path:
    """The built-in default scene shipped with the package."""
    return Path(__file__).resolve().parent / "data" / "default.toml"
