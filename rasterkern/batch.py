"""Batch rendering: a job file expands to frames, rendered resumably, in parallel if asked.

A job (TOML, see the README's "Batch rendering") lists **inputs** (scene files, mesh files or
globs, primitives) × **cameras** (fixed, a turntable of N frames, a path of keyframes) ×
**overrides** (an explicit list and/or a sweep: shading, material values, size, …). Each
combination and frame number is one :class:`FrameSpec` with a predictable file name, e.g.
``spot_turn_base_0007.png``.

:func:`run` renders the frames of a job into a folder and keeps ``manifest.jsonl`` there, one
JSON line per finished frame (id, inputs, parameters, camera, time, status, error, sha256 of the
file). Guarantees:

- a frame file appears only complete (written to a temporary name, then renamed);
- the manifest is appended, flushed and fsync'ed as frames finish; a torn last line (the process
  was killed while writing it) is ignored, and the file is rewritten compactly (one line per
  frame) at the start and the end of every run;
- rerunning a job skips every frame whose manifest entry matches its parameters and whose file
  matches the recorded checksum; missing, corrupt, changed or failed frames are rendered again;
- SIGINT / SIGTERM stop between frames (the frames being rendered are finished and recorded);
  a second SIGINT abandons them;
- a frame that fails (say, a mesh that does not load) is recorded with its error and the others
  go on.

Only the calling process writes files: workers (local processes, or Dask workers) return the
encoded image bytes. :func:`frames` iterates over a job's frames in this process instead.

This module imports nothing heavy: tqdm, imageio, dask and imageio-ffmpeg are imported when
used.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import numbers
import os
import re
import signal
import socket
import string
import sys
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from . import __version__
from .camera import MAX_PIXELS, MAX_SIDE, Camera, OrthographicCamera
from .output import FORMATS, encode_image, to_uint8
from .scene import (SHADING_MODES, Scene, SceneObject, camera_for, check_crease_angle,
                    default_lights_for, framing_distance, framing_view_height)
from .scenefile import (MESH_SUFFIXES, NESTED_TOO_DEEPLY, SceneError, _camera, _Context, _light,
                        _material, _object, _transform, load_scene, scene_from_dict, toml_of,
                        tomllib)
from .validate import MAX_MAGNITUDE, MIN_NEAR, positive_int, rgb, thread_count

MANIFEST = "manifest.jsonl"
LOCK_FILE = ".rasterkern-batch.lock"
DEFAULT_OUTPUT = "{input}_{camera}_{override}_{frame:04d}.png"
DEFAULT_ANIMATION = "{input}_{camera}_{override}"
DEFAULT_SHEET = "{input}_{camera}_sheet"
DEFAULT_FPS = 24.0
MAX_SHEET_CELLS = 400
# A job of more frames is refused before any is listed (each frame's spec is held in memory,
# ~1 KB; a typing slip such as frames = 100000000 would fill the memory before failing)
MAX_JOB_FRAMES = 1_000_000
SCENE_CACHE = 4      # loaded inputs kept per worker (frames are ordered input by input)
RENDERER_CACHE = 8   # renderers (one per image size) kept per worker

_TEMP_RE = re.compile(r"^\..+\.\d+\.tmp(\.[A-Za-z0-9]+)?$")
_FIELDS = ("input", "camera", "override", "frame")


class JobError(SceneError):
    """A job file is unreadable or holds a bad value; the message names the file and the key."""


class BatchError(ValueError):
    """A batch cannot run as asked (output folder busy, an optional package missing, …)."""


class FrameError(RuntimeError):
    """Raised by :func:`frames` when a frame fails; ``.spec`` is the frame."""

    def __init__(self, spec, message: str) -> None:
        super().__init__(f"{spec.id}: {message}")
        self.spec = spec


class _JobContext(_Context):
    def __init__(self, source: str, base_dir: Path, suffix: str = "") -> None:
        super().__init__(source, base_dir)
        self.suffix = suffix  # after every key named (" (with override 'x')")

    def fail(self, key: str, message: str):
        where = f"{self.source}: {key}{self.suffix}: " if key else f"{self.source}: "
        raise JobError(where + message)


# ------------------------------------------------------------------------------------ the model
@dataclass(frozen=True)
class FrameSpec:
    """One frame of a job: everything needed to render it, as plain JSON-able values.

    Attributes:
        id: the file name relative to the output folder (also the manifest key).
        index: position in the job's frame order (input, override, camera, frame).
        input, camera, override: names of the parts that make the frame.
        frame: frame number within the camera (0 … frames-1); frames: the camera's frame count.
        source: how to load the input; view: the camera description; params: the overrides.
        size: (width, height), or None for the scene camera's size.
        key: sha256 of everything that determines the pixels (a changed job renders again).
    """

    id: str
    index: int
    input: str
    camera: str
    override: str
    frame: int
    frames: int
    source: dict
    view: dict
    params: dict
    size: tuple | None
    key: str = ""

    @property
    def animation(self) -> tuple:
        """(input, camera, override): the frames of one animation share it."""
        return (self.input, self.camera, self.override)


@dataclass
class Job:
    """A parsed, validated job file; :attr:`specs` are its frames."""

    source: str
    base_dir: Path
    output: str
    animation: str
    sheet: str
    size: tuple | None
    fps: float
    inputs: list
    cameras: list
    overrides: list          # [(name, params)] after combining the list and the sweep
    sweep_axes: list         # [(path, values)] of the sweep, in order
    defaults: dict
    specs: list = field(default_factory=list)

    def with_size(self, width: int, height: int) -> "Job":
        """The same job with every frame rendered at ``width`` x ``height``."""
        size = _size_value(_JobContext(self.source, self.base_dir), [width, height], "size")
        return _expand(replace(self, specs=[]), forced_size=size)


def load_job(path) -> Job:
    """Read and validate a TOML job file. Paths in it are relative to the file."""
    p = Path(path)
    if not p.is_file():
        raise JobError(f"job file {str(p)!r} not found")
    try:
        data = toml_of(p.read_bytes())
    except tomllib.TOMLDecodeError as exc:
        raise JobError(f"{p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise JobError(f"{p}: not valid TOML: not UTF-8 text") from None
    except RecursionError:
        raise JobError(f"{p}: not valid TOML: {NESTED_TOO_DEEPLY}") from None
    except OSError as exc:
        raise JobError(f"{p}: cannot read: {exc.strerror}") from None
    return job_from_dict(data, base_dir=p.parent, source=str(p))


def job_from_dict(data: dict, base_dir=".", source: str = "job") -> Job:
    """Build a :class:`Job` from parsed TOML tables (see :func:`load_job`)."""
    ctx = _JobContext(source, Path(base_dir))
    ctx.check_keys(data, {"output", "animation", "contact_sheet", "size", "fps", "inputs", "cameras",
                          "defaults", "overrides", "sweep"}, "")
    output = _pattern(ctx, data, "output", DEFAULT_OUTPUT, _FIELDS, need_ext=True)
    animation = _pattern(ctx, data, "animation", DEFAULT_ANIMATION, _FIELDS[:3], need_ext=False)
    sheet = _pattern(ctx, data, "contact_sheet", DEFAULT_SHEET, _FIELDS[:3], need_ext=False)
    size = _size_value(ctx, data["size"], "size") if "size" in data else None
    fps = data.get("fps", DEFAULT_FPS)
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not (math.isfinite(fps) and fps > 0):
        ctx.fail("fps", f"must be > 0, got {fps!r}")
    if "inputs" not in data:
        ctx.fail("inputs", "missing: a job needs at least one [[inputs]] table")
    inputs = []
    for i, table in enumerate(ctx.table_list(data["inputs"], "inputs")):
        inputs.extend(_inputs(ctx, table, f"inputs[{i}]"))
    if not inputs:
        ctx.fail("inputs", "empty")
    if data.get("cameras", None) == []:
        ctx.fail("cameras", "empty: list at least one camera, or leave 'cameras' out for each "
                            "input's own (its scene's camera, or one framing it)")
    cameras = [_camera_desc(ctx, t, f"cameras[{i}]", i)
               for i, t in enumerate(ctx.table_list(data.get("cameras", [{"kind": "scene", "name": "default"}]),
                                                    "cameras"))]
    _unique(ctx, [c["name"] for c in cameras], "cameras", "camera")
    _unique(ctx, [i["name"] for i in inputs], "inputs", "input")
    defaults = _override(ctx, data.get("defaults", {}), "defaults", allow_name=False)
    listed = [(_override_name(ctx, t, f"overrides[{i}]", i), _override(ctx, t, f"overrides[{i}]"))
              for i, t in enumerate(ctx.table_list(data.get("overrides", []), "overrides"))]
    _unique(ctx, [n for n, _ in listed], "overrides", "override")
    axes = _sweep(ctx, data.get("sweep", {}))
    # primitive parameters (tessellation) can be overridden for primitive inputs only
    param_sets = [("defaults.params", defaults.get("params"))]
    param_sets += [(f"overrides[{i}].params", p.get("params")) for i, (_, p) in enumerate(listed)]
    param_sets += [("sweep.params", {path[1]: None for path, _ in axes if path[0] == "params"} or None)]
    for where, params in param_sets:
        if params is None:
            continue
        for inp in inputs:
            if inp["kind"] != "primitive":
                ctx.fail(where, f"applies to primitive inputs only; {inp['key']} ({inp['name']}) is a "
                                f"{inp['kind']} input")
            _check_primitive_params(ctx, inp["table"]["primitive"], params, where)
    # (counted before the overrides are made: a sweep of a few long lists is billions of them)
    _check_job_size(ctx, len(inputs), max(len(listed), 1) * math.prod(len(v) for _, v in axes), cameras)
    overrides = []
    for (lname, lparams), point in itertools.product(listed or [("", {})],
                                                     itertools.product(*[range(len(v)) for _, v in axes])):
        flat = [(axes[a][0], axes[a][1][j], j) for a, j in enumerate(point)]
        sparams = _nest([(path, value) for path, value, _ in flat])
        name = "-".join(n for n in (lname, _auto_name(flat)) if n) or "base"
        overrides.append((name, _merge(lparams, sparams)))
    job = Job(source=source, base_dir=Path(base_dir), output=output, animation=animation, sheet=sheet,
              size=size, fps=float(fps), inputs=inputs, cameras=cameras, overrides=overrides,
              sweep_axes=axes, defaults=defaults)
    return _expand(job)


def _check_job_size(ctx, inputs: int, overrides: int, cameras: list) -> None:
    total = inputs * overrides * sum(cam["frames"] for cam in cameras)
    if total > MAX_JOB_FRAMES:
        ctx.fail("cameras", f"the job makes {total:,} frames (inputs x overrides x camera "
                            f"frames), more than {MAX_JOB_FRAMES:,}")


def _expand(job: Job, forced_size=None) -> Job:
    ctx = _JobContext(job.source, job.base_dir)
    ext = Path(job.output).suffix.lower()
    _check_job_size(ctx, len(job.inputs), len(job.overrides), job.cameras)
    specs, seen = [], {}
    checked_objects: set = set()   # (see _check_object)
    for inp in job.inputs:
        for oname, oparams in job.overrides:
            params = _merge(job.defaults, oparams)
            if inp["kind"] == "primitive":
                _check_primitive_values(ctx, inp, params.get("params"), oname)
            if inp["kind"] != "scene":
                _check_object(job, inp, params, oname, checked_objects)
            for cam in job.cameras:
                size = forced_size or params.get("size") or cam.get("size") or job.size
                for n in range(cam["frames"]):
                    fid = job.output.format(input=inp["name"], camera=cam["name"], override=oname, frame=n)
                    fid = Path(fid).as_posix()
                    if _TEMP_RE.match(Path(fid).name):
                        ctx.fail("output", f"pattern {job.output!r} names a frame {fid!r}, a name "
                                           "of the form the batch gives its temporary files "
                                           "(.NAME.NUMBER.tmp.EXT), which it removes at every "
                                           "start: choose another pattern")
                    if fid in seen:
                        ctx.fail("output", f"pattern {job.output!r} names two frames {fid!r} "
                                           f"({seen[fid]} and {inp['name']}/{cam['name']}/{oname}/{n}); "
                                           "include the fields that differ, or give the parts distinct names")
                    seen[fid] = f"{inp['name']}/{cam['name']}/{oname}/{n}"
                    view = {k: v for k, v in cam.items() if k not in ("size",)}
                    spec = FrameSpec(id=fid, index=len(specs), input=inp["name"], camera=cam["name"],
                                     override=oname, frame=n, frames=cam["frames"], source=inp["source"],
                                     view=view, params=params, size=tuple(size) if size else None)
                    # what decides the pixels; not where the job file is or the order of its tables
                    key_data = {"source": {k: v for k, v in inp["source"].items() if k not in ("job", "key", "label")},
                                "fingerprint": inp["fingerprint"], "view": {k: v for k, v in view.items() if k != "key"},
                                "params": params, "size": spec.size, "frame": n, "ext": ext,
                                "version": __version__}
                    key = hashlib.sha256(json.dumps(key_data, sort_keys=True, default=str).encode()).hexdigest()
                    specs.append(replace(spec, key=key))
    names = {}
    for s in specs:
        if s.frames > 1:
            name = _animation_name(job, s.animation)
            if names.setdefault(name, s.animation) != s.animation:
                ctx.fail("animation", f"pattern {job.animation!r} names two animations {name!r}; "
                                      "include {input}, {camera} and {override}")
    job.specs = specs
    return job


def _as_job(job) -> Job:
    if isinstance(job, Job):
        return job
    if isinstance(job, dict):
        return job_from_dict(job)
    return load_job(job)


# ------------------------------------------------------------------------------ job validation
def _pattern(ctx, data, k, default, fields, need_ext) -> str:
    v = ctx.string(data, k, "", default)
    try:
        names = {f for _, f, _, _ in string.Formatter().parse(v) if f is not None}
    except ValueError as exc:
        ctx.fail(k, f"bad pattern {v!r}: {exc}")
    for name in names:
        if name not in fields:
            ctx.fail(k, f"unknown field {{{name}}} in {v!r} (allowed: {', '.join('{' + f + '}' for f in fields)})")
    try:
        sample = v.format(input="in", camera="cam", override="base", frame=1)
    except (ValueError, KeyError, IndexError) as exc:
        ctx.fail(k, f"bad pattern {v!r}: {exc}")
    p = Path(sample)
    if p.is_absolute() or ".." in p.parts or sample.endswith(("/", "\\")):
        ctx.fail(k, f"must be a relative file name inside the output folder, got {v!r}")
    if need_ext and p.suffix.lower() not in FORMATS:
        ctx.fail(k, f"unknown image format {p.suffix!r} in {v!r} (use one of {', '.join(FORMATS)})")
    return v


def _size_value(ctx, v, key) -> tuple:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
        ctx.fail(key, f"must be [width, height] (2 integers), got {v!r}")
    if not all(1 <= x <= MAX_SIDE for x in v):
        ctx.fail(key, f"width and height must be in 1 … {MAX_SIDE}, got {v!r}")
    if v[0] * v[1] > MAX_PIXELS:
        ctx.fail(key, f"at most {MAX_PIXELS} pixels ({v[0]} x {v[1]} is {v[0] * v[1]})")
    return (int(v[0]), int(v[1]))


def _name(ctx, v, key) -> str:
    if not isinstance(v, str) or not v or v in (".", "..") or any(c in v for c in "/\\") \
            or any(ord(c) < 32 for c in v):
        ctx.fail(key, f"must be a non-empty name without path separators, got {v!r}")
    return v


def _unique(ctx, names, key, what) -> None:
    seen = set()
    for n in names:
        if n in seen:
            ctx.fail(key, f"two {what}s are named {n!r}; give them distinct 'name's")
        seen.add(n)


def _rel(path: Path, base: Path) -> str:
    try:
        return os.path.relpath(path, base)
    except ValueError:  # another drive
        return str(path)


_INPUT_KEYS = {"name", "scene", "mesh", "primitive", "params", "material", "shading", "transform", "crease_angle"}


def _inputs(ctx, t, key) -> list:
    ctx.check_keys(t, _INPUT_KEYS, key)
    kinds = [k for k in ("scene", "mesh", "primitive") if k in t]
    if len(kinds) != 1:
        ctx.fail(key, "needs exactly one of 'scene' (a scene file), 'mesh' (a mesh file or glob) or 'primitive'")
    kind = kinds[0]
    if kind == "scene":
        extra = set(t) - {"name", "scene"}
        if extra:
            ctx.fail(f"{key}.{sorted(extra)[0]}", "applies to mesh and primitive inputs (a scene file sets its own)")
        rel = ctx.string(t, "scene", key)
        path = _resolve(ctx, rel)
        if not path.is_file():
            ctx.fail(f"{key}.scene", f"scene file {rel!r} not found")
        raw = path.read_bytes()
        try:
            scene_data = toml_of(raw)
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            ctx.fail(f"{key}.scene", f"{rel}: not valid TOML: {exc}")
        except RecursionError:
            ctx.fail(f"{key}.scene", f"{rel}: not valid TOML: {NESTED_TOO_DEEPLY}")
        try:  # everything but the meshes' contents, before anything renders
            scene_from_dict(scene_data, base_dir=path.parent, source=rel, check_only=True)
        except SceneError as exc:
            ctx.fail(f"{key}.scene", str(exc))
        name = _name(ctx, t.get("name", path.stem), f"{key}.name")
        fingerprint = {"sha256": hashlib.sha256(raw).hexdigest(),
                       "meshes": _mesh_stats(scene_data, path.parent)}
        return [{"kind": "scene", "name": name, "key": key, "path": str(path), "label": _rel(path, ctx.base_dir),
                 "fingerprint": fingerprint,
                 "source": {"kind": "scene", "path": str(path), "key": key, "label": _rel(path, ctx.base_dir),
                            "job": ctx.source}}]
    # mesh or primitive: the remaining keys are those of a scene file's [[objects]] table; check them
    # now with the scene file's own rules (on a probe object: no mesh is loaded here)
    obj = {k: v for k, v in t.items() if k != "name"}
    _material(ctx, obj.get("material", {}), f"{key}.material")
    _transform(ctx, obj.get("transform", {}), f"{key}.transform")
    ctx.string(obj, "shading", key, None, SHADING_MODES)
    crease = ctx.number(obj, "crease_angle", key)
    if crease is not None:
        ctx.call(lambda: check_crease_angle(crease), f"{key}.crease_angle")
    if kind == "primitive":
        prim = ctx.string(t, "primitive", key)
        if "crease_angle" in t:
            ctx.fail(f"{key}.crease_angle", "applies to mesh files only (primitives have exact normals)")
        params = t.get("params", {})
        if not isinstance(params, dict):
            ctx.fail(f"{key}.params", f"must be a table, got {params!r}")
        _check_primitive_params(ctx, prim, params, f"{key}.params", prim_key=f"{key}.primitive")
        name = _name(ctx, t.get("name", prim), f"{key}.name")
        obj["name"] = name
        return [{"kind": "primitive", "name": name, "key": key, "table": obj, "fingerprint": None,
                 "source": {"kind": "primitive", "key": key, "label": prim, "table": obj, "job": ctx.source}}]
    if "params" in t:
        ctx.fail(f"{key}.params", "applies to primitives only")
    pattern = ctx.string(t, "mesh", key)
    full = _resolve(ctx, pattern)
    # (a file whose name holds [ ] is itself, and the job's folder is never a pattern)
    if any(c in pattern for c in "*?[") and not full.is_file():
        import glob
        rel = Path(pattern).expanduser()
        where = str(rel) if rel.is_absolute() else os.path.join(
            glob.escape(os.path.abspath(ctx.base_dir)), str(rel))
        # (absolute, not normalised: "link/.." goes through the link, as the glob did)
        found = sorted(Path(m).absolute() for m in glob.glob(where, recursive=True)
                       if Path(m).is_file())
        # (a folder of meshes also holds an OBJ's .mtl, a glTF's .bin, notes: not inputs)
        matches = [m for m in found if m.suffix.lower() in MESH_SUFFIXES]
        if not found:
            ctx.fail(f"{key}.mesh", f"no file matches {pattern!r}")
        if not matches:
            ctx.fail(f"{key}.mesh", f"{pattern!r} matches {len(found)} files, none of them a mesh "
                                    f"file ({', '.join(MESH_SUFFIXES)})")
        if "name" in t and len(matches) > 1:
            ctx.fail(f"{key}.name", f"{pattern!r} matches {len(matches)} files; a name applies to one "
                                    "(each file of a glob is named by its stem, or by its folders and stem where "
                                    "stems repeat)")
    else:
        if not full.is_file():
            ctx.fail(f"{key}.mesh", f"mesh file {pattern!r} not found")
        matches = [full]
    out = []
    names = _glob_names(matches) if len(matches) > 1 else [t.get("name", m.stem) for m in matches]
    for m, name in zip(matches, names):
        name = _name(ctx, name, f"{key}.name")
        st = m.stat()
        table = dict(obj, mesh=str(m.resolve()), name=name)
        out.append({"kind": "mesh", "name": name, "key": key, "table": table,
                    "fingerprint": {"size": st.st_size, "mtime_ns": st.st_mtime_ns},
                    "source": {"kind": "mesh", "key": key, "label": _rel(m, ctx.base_dir), "table": table,
                               "job": ctx.source}})
    return out


def _glob_names(matches: list) -> list:
    """The names of a glob's files: each file's stem, or where stems repeat (dataset/chair/
    model.obj, dataset/table/model.obj) the stem after the folders that tell the files apart,
    joined by '-' (chair-model, table-model); files that differ by their suffix alone get it
    too (suzanne-obj, suzanne-ply); names that still repeat are numbered (chair-model-obj-1,
    chair-model-obj-2)."""
    stems = [m.stem for m in matches]
    if len(set(stems)) == len(stems):
        return stems
    parents = [m.parent.parts for m in matches]
    common = 0
    while all(len(p) > common for p in parents) and len({p[common] for p in parents}) == 1:
        common += 1
    names = ["-".join(p[common:] + (m.stem,)) if stems.count(m.stem) > 1 else m.stem
             for m, p in zip(matches, parents)]
    names = [f"{n}-{m.suffix.lstrip('.').lower()}" if names.count(n) > 1 else n
             for n, m in zip(names, matches)]
    # a joined name can still be another file's stem (chair/model.obj beside chair-model.obj):
    # those files are numbered, in the glob's sorted order
    for n in sorted({n for n in names if names.count(n) > 1}):
        at = [i for i, other in enumerate(names) if other == n]
        for k, i in enumerate(at, start=1):
            numbered = f"{n}-{k}"
            while numbered in names:
                numbered += "-"
            names[i] = numbered
    return names


def _resolve(ctx, rel: str) -> Path:
    p = Path(rel).expanduser()
    return p if p.is_absolute() else Path(os.path.abspath(ctx.base_dir / p))


def _mesh_stats(scene_data, base: Path) -> list:
    """(path, size, mtime) of the mesh files a scene file names, so that editing them renders anew."""
    out = []
    objects = scene_data.get("objects", []) if isinstance(scene_data, dict) else []
    for od in objects if isinstance(objects, list) else []:
        if isinstance(od, dict) and isinstance(od.get("mesh"), str):
            p = Path(od["mesh"]) if Path(od["mesh"]).is_absolute() else base / od["mesh"]
            try:
                st = p.stat()
                out.append([od["mesh"], st.st_size, st.st_mtime_ns])
            except OSError:
                out.append([od["mesh"], None, None])
    return out


def _check_primitive_params(ctx, prim, params, key, prim_key=None) -> None:
    import inspect
    from . import primitives
    if prim not in primitives.PRIMITIVES:
        ctx.fail(prim_key or key, f"unknown primitive {prim!r} (one of {', '.join(sorted(primitives.PRIMITIVES))})")
    allowed = list(inspect.signature(primitives.PRIMITIVES[prim]).parameters)
    for k in params:
        if k not in allowed:
            ctx.fail(f"{key}.{k}", f"unknown parameter of primitive {prim!r} (allowed: {', '.join(allowed)})")


def _check_primitive_values(ctx, inp: dict, params, override: str) -> None:
    """Refuse the parameters a primitive input is built with for an override (its own, the
    job's defaults', the override's and the sweep's) where the primitive would refuse them
    (a value out of range, vertices beyond the float32 range), before anything renders."""
    from . import primitives
    table = inp["table"]
    given = {**table.get("params", {}), **(params or {})}
    where = f"{inp['key']}.params" + (f" (with override {override!r})" if params else "")
    ctx.call(lambda: primitives.check(table["primitive"], **given), where)


def _check_object(job, inp: dict, params: dict, override: str, checked: set) -> None:
    """Refuse a mesh or primitive input's object as an override makes it (its material with
    the override's keys, its shading, its primitive's parameters; the job's defaults, the
    override's and the sweep's) where a scene file would refuse that object, checked as a
    scene file's [[objects]] table (its mesh not read): a material normalize cannot scale, a
    shader its shading cannot call, a primitive placed beyond the float32 range.

    What was checked is not checked again (``checked``, the keys of what passed): an object
    whose geometry the override leaves as the input's has that checked once, and then only
    its material and shading (a sweep of materials does not place a primitive 1000 times)."""
    table = dict(inp["table"])
    hit = _targeted(inp["name"], params.get("objects"))
    looks = {}
    if hit and "material" in params:
        looks["material"] = {**table.get("material", {}), **params["material"]}
    if hit and "shading" in params:
        looks["shading"] = params["shading"]
    if "params" in params:
        table["params"] = {**table.get("params", {}), **params["params"]}
    suffix = (f" (with override {override!r})" if (looks or "params" in params) and override != "base"
              else "")

    def once(key, check, suffix: str) -> None:
        if key not in checked:
            ctx = _JobContext(job.source, job.base_dir, suffix)
            ctx.check_only = True
            check(ctx)
            checked.add(key)

    if "params" in params or not looks:
        # (the mesh file is no part of what is checked: the inputs of a glob share it)
        geometry = {k: v for k, v in table.items() if k not in ("mesh", "name")}
        once(json.dumps(["object", inp["kind"], geometry, looks], sort_keys=True, default=str),
             lambda ctx: _object(ctx, {**table, **looks}, inp["key"]), suffix)
        return
    # the input's own object once, then what the override changes of it
    once(("input", inp["key"], inp["name"]), lambda ctx: _object(ctx, table, inp["key"]), "")
    look = {"material": table.get("material", {}), "shading": table.get("shading", "phong"), **looks}
    once(json.dumps(["look", look], sort_keys=True, default=str),
         lambda ctx: _check_look(ctx, look, inp["key"], inp["name"]), suffix)


def _check_look(ctx, look: dict, key: str, name: str) -> None:
    """Refuse object ``name``'s material and shading where a scene file would: the material
    as made (normalize), a shader its shading cannot call."""
    from .scene import check_shader_mode
    from .scenefile import _stand_in_mesh
    material = _material(ctx, look["material"], f"{key}.material")
    obj = SceneObject(_stand_in_mesh(), material, look["shading"], name=name)
    ctx.call(lambda: check_shader_mode(obj, name), f"{key}.shading")


# -- cameras
_COMMON_CAM = {"name", "kind", "type", "width", "height", "near", "far", "fov_y", "view_height"}
_CAM_KEYS = {
    "scene": {"name", "kind", "width", "height"},
    "fixed": _COMMON_CAM | {"eye", "target", "up", "units"},
    "turntable": _COMMON_CAM | {"frames", "axis", "elevation", "start", "degrees", "distance", "target",
                                "rotate_lights"},
    "path": _COMMON_CAM | {"frames", "keyframes", "interpolation", "loop", "units"},
}
_KEYFRAME_KEYS = {"eye", "target", "up", "fov_y", "view_height", "frame"}
_DUMMY_SCENE = SimpleNamespace(bounds=np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]))


def _int(ctx, t, k, key, default=None, lo=None):
    if k not in t:
        return default
    v = t[k]
    if isinstance(v, bool) or not isinstance(v, int):
        ctx.fail(f"{key}.{k}", f"must be an integer, got {v!r}")
    if lo is not None and v < lo:
        ctx.fail(f"{key}.{k}", f"must be >= {lo}, got {v!r}")
    return v


def _bool(ctx, t, k, key, default=None):
    if k not in t:
        return default
    if not isinstance(t[k], bool):
        ctx.fail(f"{key}.{k}", f"must be true or false, got {t[k]!r}")
    return t[k]


def _camera_desc(ctx, t, key, index) -> dict:
    kind = ctx.string(t, "kind", key, "fixed", tuple(_CAM_KEYS))
    ctx.check_keys(t, _CAM_KEYS[kind], key)
    default_name = kind if kind in ("turntable", "path", "scene") else f"cam{index}"
    d = {"kind": kind, "name": _name(ctx, t.get("name", default_name), f"{key}.name"), "key": key}
    if ("width" in t) != ("height" in t):
        ctx.fail(f"{key}.{'height' if 'width' in t else 'width'}", "missing: give both width and height")
    if "width" in t:
        d["size"] = _size_value(ctx, [t["width"], t["height"]], f"{key}.width/height")
    d["frames"] = 1
    if kind == "scene":
        return d
    cam_type = ctx.string(t, "type", key, "perspective", ("perspective", "orthographic"))
    if cam_type == "perspective" and "view_height" in t:
        ctx.fail(f"{key}.view_height", "is for orthographic cameras (type = \"orthographic\")")
    if cam_type == "orthographic" and "fov_y" in t:
        ctx.fail(f"{key}.fov_y", "is for perspective cameras")
    for k in ("near", "far", "fov_y", "view_height"):
        v = ctx.number(t, k, key)
        if v is not None and not v > 0:
            ctx.fail(f"{key}.{k}", f"must be > 0, got {v!r}")
    if "fov_y" in t and not t["fov_y"] < 180:
        ctx.fail(f"{key}.fov_y", f"must be < 180 degrees, got {t['fov_y']!r}")
    units = ctx.string(t, "units", key, "world", ("world", "object"))
    if kind == "fixed" and units == "world":
        table = {k: v for k, v in t.items() if k not in ("name", "kind", "units")}
        # (checked with a stand-in scene; a plane not given is fitted around the real input
        # at render, so here it is one the given plane admits, not the stand-in's)
        probe = dict(table)
        if ("near" in probe) != ("far" in probe):
            if "near" in probe:
                probe["far"] = min(2.0 * probe["near"], MAX_MAGNITUDE)
            else:
                probe["near"] = max(probe["far"] / 2.0, MIN_NEAR)
        ctx.call(lambda: _camera(ctx, probe, key, _DUMMY_SCENE), key)
        d["table"] = table
        return d
    if kind == "fixed":
        # in object units a fixed camera is a path of one keyframe
        if "eye" not in t:
            ctx.fail(f"{key}.eye", "missing (units = \"object\" places the eye in object radii from the centre)")
        for k in ("eye", "target", "up"):
            ctx.vector(t, k, key)
        _check_view(ctx, t["eye"], t.get("target"), t.get("up", (0.0, 1.0, 0.0)), units, key)
        t = {"frames": 1, "interpolation": "linear", "units": "object",
             "keyframes": [{k: t[k] for k in ("eye", "target", "up", "fov_y", "view_height") if k in t}],
             **{k: t[k] for k in ("type", "near", "far")  if k in t}}
    d["frames"] = _int(ctx, t, "frames", key, None, lo=1)
    if d["frames"] is None:
        ctx.fail(f"{key}.frames", "missing: the number of frames")
    common = {"type": cam_type}
    for k in ("near", "far", "fov_y", "view_height"):
        if k in t:
            common[k] = float(t[k])
    if "near" in t and "far" in t and not t["far"] > t["near"]:
        ctx.fail(f"{key}.far", f"must be greater than near ({t['near']}), got {t['far']!r}")
    d.update(common)
    if kind == "turntable":
        axis = ctx.vector(t, "axis", key, (0.0, 1.0, 0.0))
        if not np.linalg.norm(axis) > 0:
            ctx.fail(f"{key}.axis", f"must not be zero, got {list(axis)!r}")
        d["axis"] = list(axis)
        elevation = ctx.number(t, "elevation", key, 20.0)
        if not -90.0 < elevation < 90.0:
            ctx.fail(f"{key}.elevation", f"must be between -90 and 90 degrees (exclusive), got {elevation!r}")
        d["elevation"] = float(elevation)
        d["start"] = float(ctx.number(t, "start", key, 0.0))
        d["degrees"] = float(ctx.number(t, "degrees", key, 360.0))
        distance = ctx.number(t, "distance", key, 1.0)
        if not distance > 0:
            ctx.fail(f"{key}.distance", f"must be > 0, got {distance!r}")
        d["distance"] = float(distance)
        if "target" in t:
            d["target"] = list(ctx.vector(t, "target", key))
        d["rotate_lights"] = _bool(ctx, t, "rotate_lights", key, True)
        return d
    # path
    d["interpolation"] = ctx.string(t, "interpolation", key, "smooth", ("linear", "smooth"))
    d["loop"] = _bool(ctx, t, "loop", key, False)
    d["units"] = units
    kfs = t.get("keyframes")
    if kfs is None:
        ctx.fail(f"{key}.keyframes", "missing: an array of tables like { eye = [x, y, z] }")
    kfs = ctx.table_list(kfs, f"{key}.keyframes")
    if not kfs:
        ctx.fail(f"{key}.keyframes", "must hold at least one keyframe")
    out = []
    for j, kf in enumerate(kfs):
        kk = f"{key}.keyframes[{j}]"
        ctx.check_keys(kf, _KEYFRAME_KEYS, kk)
        if "eye" not in kf:
            ctx.fail(f"{kk}.eye", "missing")
        if cam_type == "perspective" and "view_height" in kf:
            ctx.fail(f"{kk}.view_height", "is for orthographic cameras")
        if cam_type == "orthographic" and "fov_y" in kf:
            ctx.fail(f"{kk}.fov_y", "is for perspective cameras")
        k_out = {"eye": list(ctx.vector(kf, "eye", kk)),
                 "target": list(ctx.vector(kf, "target", kk)) if "target" in kf else None,
                 "up": list(ctx.vector(kf, "up", kk, (0.0, 1.0, 0.0)))}
        if not np.any(np.asarray(k_out["up"]) != 0.0):   # (any length: it is a direction)
            ctx.fail(f"{kk}.up", "must not be zero")
        _check_view(ctx, k_out["eye"], k_out["target"], k_out["up"], units, kk)
        for k in ("fov_y", "view_height"):
            v = ctx.number(kf, k, kk)
            if v is not None:
                if not v > 0 or (k == "fov_y" and not v < 180):
                    ctx.fail(f"{kk}.{k}", f"out of range, got {v!r}")
                k_out[k] = float(v)
        if "frame" in kf:
            k_out["frame"] = ctx.number(kf, "frame", kk)
        out.append(k_out)
    has_frame = ["frame" in k for k in out]
    if any(has_frame) and not all(has_frame):
        ctx.fail(f"{key}.keyframes", "give 'frame' for every keyframe or for none (then they are evenly spaced)")
    if all(has_frame):
        times = [k["frame"] for k in out]
        if any(b <= a for a, b in zip(times, times[1:])):
            ctx.fail(f"{key}.keyframes", f"frame numbers must increase, got {times!r}")
        if times[0] < 0 or times[-1] > d["frames"] - 1:
            # (a keyframe past the last frame is a part of the path that is never rendered)
            ctx.fail(f"{key}.keyframes", f"frame numbers must lie in 0..{d['frames'] - 1} (the "
                                         f"camera's frames), got {times!r}")
    d["keyframes"] = out
    # (a path's up is interpolated linearly: between opposite ups it passes through zero,
    # and a frame may fall on that point; it does not depend on the scene)
    opposite = any(not np.cross(np.asarray(a["up"]) / np.abs(a["up"]).max(),
                                np.asarray(b["up"]) / np.abs(b["up"]).max()).any()
                   and float(np.dot(a["up"], b["up"])) < 0.0
                   for a, b in zip(out, out[1:] + (out[:1] if d["loop"] else [])))
    if opposite:
        for f in range(d["frames"]):
            if not _path_at(d, f, np.zeros(3), 1.0, 1.0)[2].any():
                ctx.fail(f"{key}.keyframes", f"the up of frame {f} is zero: it falls between "
                                             "keyframes of opposite ups, where the up, "
                                             "interpolated, passes through zero; add a keyframe "
                                             "with an up between the two")
    return d


def _check_view(ctx, eye, target, up, units: str, key: str) -> None:
    """Refuse an eye at the target, or an up along the view, where the target is known before
    the scene is: given, or the centre in object units (there the same in every scene)."""
    if target is None and units == "object":
        target = (0.0, 0.0, 0.0)
    if target is not None:
        from .camera import _look_at
        ctx.call(lambda: _look_at(np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64),
                                  np.asarray(up, dtype=np.float64)), key)


# -- overrides
_OVERRIDE_KEYS = ("shading", "interpolation", "cull_backfaces", "wireframe", "size", "ambient", "background",
                  "material", "lights", "params", "objects")
_MATERIAL_LEAVES = ("ka", "kd", "ks", "shininess", "color", "specular_color", "normalize", "shader",
                    "shader_params")


def _override_name(ctx, t, key, index) -> str:
    if "name" in t:
        return _name(ctx, t["name"], f"{key}.name")
    flat = [(path, v, index) for path, v in _flatten(t)]
    return _auto_name(flat) or f"o{index}"


def _override(ctx, t, key, allow_name=True) -> dict:
    allowed = set(_OVERRIDE_KEYS) | ({"name"} if allow_name else set())
    ctx.check_keys(t, allowed, key)
    out = {}
    for k, v in t.items():
        if k == "name":
            continue
        if k in ("material", "params"):
            if not isinstance(v, dict):
                ctx.fail(f"{key}.{k}", f"must be a table, got {v!r}")
            if k == "material":
                ctx.check_keys(v, set(_MATERIAL_LEAVES), f"{key}.{k}")
            for kk, vv in v.items():
                _override_value(ctx, (k, kk), vv, f"{key}.{k}.{kk}")
            out[k] = dict(v)
        else:
            _override_value(ctx, (k,), v, f"{key}.{k}")
            out[k] = v
    return out


def _override_value(ctx, path, v, key) -> None:
    """Check one override value; ``key`` names it in the error."""
    head = path[0]
    choices = {"shading": SHADING_MODES, "interpolation": ("perspective", "affine"),
               "wireframe": ("hidden", "all")}
    if head in choices:
        if not isinstance(v, str) or v not in choices[head]:
            ctx.fail(key, f"must be one of {', '.join(choices[head])}, got {v!r}")
    elif head == "cull_backfaces":
        if not isinstance(v, bool):
            ctx.fail(key, f"must be true or false, got {v!r}")
    elif head == "size":
        _size_value(ctx, v, key)
    elif head in ("ambient", "background"):
        ctx.call(lambda: rgb(_real_or_list(ctx, v, key), head), key)
    elif head == "objects":
        if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
            ctx.fail(key, f"must be a non-empty array of object names, got {v!r}")
    elif head == "lights":
        for i, ld in enumerate(ctx.table_list(v, key)):
            _light(ctx, ld, f"{key}[{i}]")
    elif head == "material":
        leaf = path[1]
        if leaf not in _MATERIAL_LEAVES:
            ctx.fail(key, f"unknown key (allowed: {', '.join(_MATERIAL_LEAVES)})")
        if leaf == "normalize":
            if not isinstance(v, bool):
                ctx.fail(key, f"must be true or false, got {v!r}")
        elif leaf in ("shader", "shader_params"):   # as a scene file takes them
            from .scenefile import _material
            _material(ctx, {leaf: v}, key.rsplit(".", 1)[0])
        else:
            from .scene import Material
            ctx.call(lambda: Material(**{leaf: _real_or_list(ctx, v, key)}), key)
    elif head == "params":
        pass  # names are checked against the primitive at expansion, values when it is built
    else:  # pragma: no cover - callers check keys first
        ctx.fail(key, "unknown key")


def _real_or_list(ctx, v, key):
    if isinstance(v, bool) or not (isinstance(v, numbers.Real) or isinstance(v, list)):
        ctx.fail(key, f"must be a number or 3 numbers, got {v!r}")
    return v


def _flatten(t: dict, prefix=()) -> list:
    out = []
    for k, v in t.items():
        if k == "name" and not prefix:
            continue
        if isinstance(v, dict) and not prefix and k in ("material", "params"):
            out.extend(_flatten(v, (k,)))
        else:
            out.append((prefix + (k,), v))
    return out


def _sweep(ctx, t) -> list:
    if not isinstance(t, dict):
        ctx.fail("sweep", f"must be a table, got {t!r}")
    axes = []
    for k, v in t.items():
        if k not in _OVERRIDE_KEYS:
            ctx.fail(f"sweep.{k}", f"unknown key (allowed: {', '.join(_OVERRIDE_KEYS)})")
        if k in ("material", "params"):
            if not isinstance(v, dict):
                ctx.fail(f"sweep.{k}", f"must be a table of arrays, got {v!r}")
            items = [((k, kk), vv) for kk, vv in v.items()]
        else:
            items = [((k,), v)]
        for path, values in items:
            name = "sweep." + ".".join(path)
            if not isinstance(values, list) or not values:
                ctx.fail(name, f"must be a non-empty array of values to sweep, got {values!r}")
            for j, value in enumerate(values):
                _override_value(ctx, path, value, f"{name}[{j}]")
            axes.append((path, values))
    return axes


def _nest(flat) -> dict:
    out: dict = {}
    for path, v in flat:
        if len(path) == 1:
            out[path[0]] = v
        else:
            out.setdefault(path[0], {})[path[1]] = v
    return out


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        if k in ("material", "params") and isinstance(out.get(k), dict):
            out[k] = {**out[k], **v}
        else:
            out[k] = v
    return out


def _fmt(v) -> str:
    """A number as a name part: %g where that is the number itself (8, 0.25, 1e+06), else the
    shortest text that is (8.0000001; %g gave 8 for it, and two values one name)."""
    if not isinstance(v, float):
        return str(v)
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


def _auto_name(flat) -> str:
    parts = []
    for path, v, index in flat:
        leaf = path[-1]
        if isinstance(v, str):
            parts.append(v)
        elif isinstance(v, bool):
            parts.append(leaf if v else f"no-{leaf}")
        elif isinstance(v, numbers.Real):
            parts.append(f"{leaf}{_fmt(v)}")
        elif isinstance(v, list) and v and all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in v):
            parts.append(leaf + "x".join(_fmt(x) for x in v))
        elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            parts.append("+".join(v))
        else:
            parts.append(f"{leaf}{index}")
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", "-".join(parts))


# ------------------------------------------------------------------------------------ cameras
def resolve_camera(view: dict, frame: int, scene, size, source: str = "job"):
    """The camera of frame ``frame`` for a camera description (``FrameSpec.view``) and a scene.

    ``size`` is (width, height). Turntables and paths frame the scene's bounding box: centre c,
    radius r = half its diagonal. ``source`` names the job file in an error.
    """
    kind = view["kind"]
    width, height = size
    if kind == "scene":
        cam = scene.camera if scene.camera is not None else camera_for(scene.bounds)
        return cam.with_size(width, height)
    if kind == "fixed" and "keyframes" not in view:
        ctx = _JobContext(source, Path("."))
        table = dict(view["table"], width=width, height=height)
        return _camera(ctx, table, view["key"], scene)
    bounds = np.asarray(scene.bounds, dtype=np.float64)
    center = bounds.mean(axis=0)
    radius = max(float(np.linalg.norm(bounds[1] - bounds[0])) / 2.0, 1e-6)
    ortho = view["type"] == "orthographic"
    if kind == "turntable":
        center, axis, ref, theta = _turntable_pose(view, frame, center)
        el = math.radians(view["elevation"])
        side = np.cross(axis, ref)
        direction = math.cos(el) * (math.cos(theta) * ref + math.sin(theta) * side) + math.sin(el) * axis
        fov = view.get("fov_y", 40.0)
        if ortho:
            dist = 3.0 * radius
            extent = view.get("view_height",
                              framing_view_height(radius, width, height) * view["distance"])
        else:
            dist = view["distance"] * framing_distance(radius, fov, width, height)
            extent = fov
        eye, target, up = center + direction * dist, center, axis
    else:
        eye, target, up, extent = _path_at(view, frame, center, radius,
                                           framing_view_height(radius, width, height))
        dist = float(np.linalg.norm(eye - center))
    near = view.get("near", max(dist - 2.0 * radius, dist * 1e-3, 1e-6))
    far = view.get("far", max(dist + 2.0 * radius, near * 2.0))
    common = dict(eye=tuple(eye), target=tuple(target), up=tuple(up), width=width, height=height,
                  near=near, far=far)
    if ortho:
        return OrthographicCamera(view_height=extent, **common)
    return Camera(fov_y=extent, **common)


def _turntable_pose(view, frame, center):
    """(pivot, unit axis, unit reference direction, angle in radians) of a turntable frame: the
    camera at angle 0 looks from ``ref`` (the +Z side, made perpendicular to the axis); the angle
    grows counter-clockwise seen from the tip of the axis."""
    if "target" in view:
        center = np.asarray(view["target"], dtype=np.float64)
    axis = np.asarray(view["axis"], dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    ref = np.array([0.0, 0.0, 1.0]) - axis * axis[2]
    if np.linalg.norm(ref) < 1e-6:
        ref = np.array([1.0, 0.0, 0.0]) - axis * axis[0]
    ref = ref / np.linalg.norm(ref)
    n = view["frames"]
    full_turn = n > 1 and abs(view["degrees"]) % 360.0 == 0.0
    step = view["degrees"] / (n if full_turn or n == 1 else n - 1)
    return center, axis, ref, math.radians(view["start"] + step * frame)


def _rotate(v: np.ndarray, axis: np.ndarray, theta: float) -> np.ndarray:
    """Rodrigues: ``v`` rotated by ``theta`` about the unit ``axis``."""
    c, s = math.cos(theta), math.sin(theta)
    return v * c + np.cross(axis, v) * s + axis * float(axis @ v) * (1.0 - c)


def _turntable_lights(view, frame, scene):
    """The scene's lights turned with a turntable camera, so the object is lit the same way from
    every side (as if the object turned in front of a fixed camera and lights)."""
    from .scene import DirectionalLight, PointLight
    bounds = np.asarray(scene.bounds, dtype=np.float64)
    center, axis, _, theta = _turntable_pose(view, frame, bounds.mean(axis=0))
    lights = scene.lights if scene.lights is not None else default_lights_for(bounds)
    out = []
    for light in lights:
        if isinstance(light, PointLight):
            pos = center + _rotate(np.asarray(light.position, dtype=np.float64) - center, axis, theta)
            out.append(PointLight(tuple(pos), light.intensity))
        else:
            d = _rotate(np.asarray(light.direction, dtype=np.float64), axis, theta)
            out.append(DirectionalLight(tuple(d), light.intensity))
    return out


def _path_at(view, frame, center, radius, framed_height):
    """(eye, target, up, fov_y or view height) of a path's frame; ``framed_height``: the view
    height of an orthographic path without one (framing the scene's sphere)."""
    kfs = view["keyframes"]
    n, k, loop = view["frames"], len(kfs), view["loop"]
    obj = view["units"] == "object"
    ortho = view["type"] == "orthographic"

    def point(kf, name):
        if name == "target" and kf["target"] is None:
            return center
        v = np.asarray(kf[name], dtype=np.float64)
        return center + radius * v if obj else v

    if ortho:
        default_extent = (view["view_height"] * (radius if obj else 1.0) if "view_height" in view
                          else framed_height)
    else:
        default_extent = view.get("fov_y", 40.0)

    def extent(kf):
        v = kf.get("view_height" if ortho else "fov_y")
        if v is None:
            return default_extent
        return v * radius if (obj and ortho) else v

    if "frame" in kfs[0]:
        times = [float(kf["frame"]) for kf in kfs]
    elif loop:
        times = [j * n / k for j in range(k)]
    else:
        times = [j * (n - 1) / (k - 1) if k > 1 else 0.0 for j in range(k)]
    span = float(n) if loop else None
    eyes = [point(kf, "eye") for kf in kfs]
    targets = [point(kf, "target") for kf in kfs]
    ups = [np.asarray(kf["up"], dtype=np.float64) for kf in kfs]
    extents = [extent(kf) for kf in kfs]
    if k == 1:
        return eyes[0], targets[0], ups[0], extents[0]
    t = float(frame)
    if loop:
        t = (t - times[0]) % span + times[0]
        if t >= times[-1]:
            j, u = k - 1, (t - times[-1]) / (times[0] + span - times[-1])
        else:
            j = max(i for i in range(k) if times[i] <= t)
            u = (t - times[j]) / (times[j + 1] - times[j])
    else:
        if t <= times[0]:
            j, u = 0, 0.0
        elif t >= times[-1]:
            j, u = k - 2, 1.0
        else:
            j = max(i for i in range(k - 1) if times[i] <= t)
            u = (t - times[j]) / (times[j + 1] - times[j])

    def idx(i):
        return i % k if loop else min(max(i, 0), k - 1)

    def at(values, smooth):
        p1, p2 = values[idx(j)], values[idx(j + 1)]
        if not smooth:   # (in this form a keyframe's frame is the keyframe's value exactly)
            return p1 * (1.0 - u) + p2 * u
        if loop or 0 <= j - 1:
            p0 = values[idx(j - 1)]
        else:
            p0 = 2.0 * p1 - p2
        if loop or j + 2 <= k - 1:
            p3 = values[idx(j + 2)]
        else:
            p3 = 2.0 * p2 - p1
        return 0.5 * (2.0 * p1 + (p2 - p0) * u + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u * u
                      + (3.0 * p1 - p0 - 3.0 * p2 + p3) * u ** 3)

    smooth = view["interpolation"] == "smooth"
    e1, e2 = extents[idx(j)], extents[idx(j + 1)]
    up = at(ups, False)
    return at(eyes, smooth), at(targets, smooth), up, e1 * (1.0 - u) + e2 * u


def _camera_params(cam) -> dict:
    d = {"type": "orthographic" if cam.orthographic else "perspective",
         "eye": [float(x) for x in cam.eye], "target": [float(x) for x in cam.target],
         "up": [float(x) for x in cam.up], "near": float(cam.near), "far": float(cam.far),
         "width": cam.width, "height": cam.height}
    if cam.orthographic:
        d["view_height"] = float(cam.view_height)
    else:
        d["fov_y"] = float(cam.fov_y)
    return d


# ---------------------------------------------------------------------------- rendering a frame
class _WorkerState:
    """What one worker keeps between frames: loaded inputs and one Renderer per size."""

    def __init__(self, threads=None) -> None:
        self.threads = threads
        self.scenes: OrderedDict = OrderedDict()
        self.renderers: OrderedDict = OrderedDict()

    def scene(self, spec: FrameSpec) -> Scene:
        src = spec.source
        key = json.dumps([src, spec.params.get("params"), spec.size], sort_keys=True, default=str)
        cached = self.scenes.get(key)
        if cached is not None:
            self.scenes.move_to_end(key)
            if isinstance(cached, str):
                raise SceneError(cached)
            return cached
        try:
            scene = _load_input(src, spec.params.get("params"), spec.size)
        except (SceneError, ValueError, TypeError, OSError) as exc:
            scene = _error_text(exc)  # a bad input fails each of its frames without being loaded again
        self.scenes[key] = scene
        while len(self.scenes) > SCENE_CACHE:
            self.scenes.popitem(last=False)
        if isinstance(scene, str):
            raise SceneError(scene)
        return scene

    def renderer(self, width: int, height: int):
        from .render import Renderer
        r = self.renderers.get((width, height))
        if r is None:
            r = self.renderers[(width, height)] = Renderer(width, height)
            while len(self.renderers) > RENDERER_CACHE:
                self.renderers.popitem(last=False)
        else:
            self.renderers.move_to_end((width, height))
        return r

    def start_background_compile(self, spec: FrameSpec) -> None:
        """With an empty kernel cache, start compiling the raster kernels ``spec``'s frame
        needs in a second process, as a command-line render does (:mod:`rasterkern.warmup`);
        nothing if its input does not load (the frame reports that)."""
        from .warmup import start_background_compile
        try:
            scene = _apply_params(self.scene(spec), spec)
        except Exception:  # noqa: BLE001 - the frame's own render says what is wrong
            return
        start_background_compile(scene, wireframe=spec.params.get("wireframe", "hidden"))

    def render(self, spec: FrameSpec):
        """(Frame sharing the renderer's buffers, camera) for ``spec``."""
        scene = _apply_params(self.scene(spec), spec)
        if spec.view["kind"] == "turntable" and spec.view["rotate_lights"]:
            scene.lights = _turntable_lights(spec.view, spec.frame, scene)
        size = spec.size or (scene.camera.width, scene.camera.height)
        cam = resolve_camera(spec.view, spec.frame, scene, size, spec.source.get("job", "job"))
        p = spec.params
        threads = self.threads
        if threads is not None:
            import numba
            threads = max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
        frame = self.renderer(*size).render(
            scene, cam, interpolation=p.get("interpolation", "perspective"),
            cull_backfaces=p.get("cull_backfaces", True), wireframe=p.get("wireframe", "hidden"),
            threads=threads)
        return frame, cam


def _load_input(src: dict, params, size=None) -> Scene:
    """The scene of an input, its camera (when it frames the scene) framed at ``size``
    ((width, height), or None for the scene file's own or 640 x 480)."""
    size = tuple(size) if size else None
    if src["kind"] == "scene":
        return load_scene(src["path"], size=size)
    table = dict(src["table"])
    if params:
        table["params"] = {**table.get("params", {}), **params}
    ctx = _JobContext(src["job"], Path("."))
    objects = _object(ctx, table, src["key"])
    scene = Scene(objects=objects, ambient=0.2)
    scene.lights = default_lights_for(scene.bounds)
    scene.camera = camera_for(scene.bounds, *(size or (640, 480)))
    return scene


def _targeted(name: str, targets) -> bool:
    """Whether an override's ``objects`` (a list of names, or None for every object) takes in
    object ``name``: by its name, or by its input's ("model" for "model/node")."""
    return targets is None or name in targets or name.split("/")[0] in targets


def _apply_params(scene: Scene, spec: FrameSpec) -> Scene:
    p = spec.params
    targets = p.get("objects")
    if targets is not None:
        names = {o.name for o in scene.objects} | {o.name.split("/")[0] for o in scene.objects}
        missing = [t for t in targets if t not in names]
        if missing:
            raise ValueError(f"objects: no object named {missing[0]!r} in input {spec.input!r} "
                             f"(it has {', '.join(sorted(o.name for o in scene.objects))})")
    objects = []
    for o in scene.objects:
        hit = _targeted(o.name, targets)
        material, shading = o.material, o.shading
        if hit and "material" in p:
            material = material.with_changes(**p["material"])  # (Material makes shader_params a tuple)
        if hit and "shading" in p:
            shading = p["shading"]
        objects.append(SceneObject(o.mesh, material, shading, o.transform, o.name))
    lights = scene.lights
    if "lights" in p:
        ctx = _JobContext("overrides", Path("."))
        lights = [_light(ctx, ld, f"lights[{i}]") for i, ld in enumerate(p["lights"])]
    return Scene(objects=objects, lights=lights, ambient=p.get("ambient", scene.ambient), camera=scene.camera,
                 background=p.get("background", scene.background))


_STATE = threading.local()
_DEFAULT_THREADS = None


def _state(threads) -> _WorkerState:
    st = getattr(_STATE, "state", None)
    if st is None or st.threads != threads:
        st = _STATE.state = _WorkerState(threads)
    return st


def _rss_bytes() -> int | None:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        try:
            import psutil
            return int(psutil.Process().memory_info().rss)
        except Exception:  # noqa: BLE001 - optional diagnostics only
            return None


# What a worker returns for a frame it was given after the batch began to stop: not rendered,
# not recorded (a frame queued for a worker cannot be taken back from it)
NOT_STARTED = "not started"
_STOP_EVENT = None   # a local worker's: the multiprocessing Event its parent sets when stopping


def _stopping(stop_name) -> bool:
    """Whether the batch has begun to stop: the local pool's event, or on a Dask worker the
    ``distributed.Event`` named ``stop_name``."""
    if _STOP_EVENT is not None and _STOP_EVENT.is_set():
        return True
    if stop_name is not None:
        from distributed import Event
        return Event(stop_name).is_set()
    return False


def _render_task(spec: FrameSpec, threads=None, stop_name: str | None = None,
                 background: bool = False) -> dict:
    """Render and encode one frame; never raises for a frame's own failure (returns it).
    A frame given after the batch began to stop is not rendered (status NOT_STARTED).
    ``background``: first start the background compile of the frame's raster kernels."""
    if _stopping(stop_name):
        return {"id": spec.id, "status": NOT_STARTED}
    if threads is None:
        threads = _DEFAULT_THREADS
    t0 = time.perf_counter()
    out = {"id": spec.id, "status": "ok", "error": None, "data": None, "camera": None}
    if background:
        _state(threads).start_background_compile(spec)
    try:
        frame, cam = _state(threads).render(spec)
        out["camera"] = _camera_params(cam)
        out["data"] = encode_image(frame.color, Path(spec.id).suffix)
        out["sha256"] = hashlib.sha256(out["data"]).hexdigest()
        out["size"] = [frame.width, frame.height]
    except Exception as exc:  # noqa: BLE001 - recorded in the manifest, the batch goes on
        out["status"] = "failed"
        out["error"] = _error_text(exc)
    out["seconds"] = time.perf_counter() - t0
    out["worker"] = {"pid": os.getpid(), "host": socket.gethostname(), "rss": _rss_bytes()}
    return out


def _error_text(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, (ValueError, TypeError, OSError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# How often a local worker checks that the batch that started it still runs (seconds).
PARENT_CHECK_INTERVAL = 1.0


def _worker_init(threads, stop_event=None) -> None:
    """Initializer of local worker processes: Ctrl-C goes to the parent, which stops cleanly
    (setting ``stop_event``: the frames queued for the workers then start nothing); a worker
    whose parent is gone (killed, by SIGKILL or the OOM killer, with no chance to stop its
    workers) exits within PARENT_CHECK_INTERVAL instead of living on, blocked."""
    global _DEFAULT_THREADS, _STOP_EVENT
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _DEFAULT_THREADS = threads
    _STOP_EVENT = stop_event
    from .warmup import exit_with_parent
    exit_with_parent(PARENT_CHECK_INTERVAL)


def frames(job, *, size=None, threads=None, on_error: str = "raise"):
    """Iterate over the frames of a job in this process: yields ``(FrameSpec, Frame)``.

    ``job`` is a :class:`Job`, a path to a job file or a dict of its tables. Each Frame owns its
    arrays. A frame that cannot be rendered raises :class:`FrameError` (``on_error="raise"``) or
    is left out (``on_error="skip"``). Inputs are loaded once and one Renderer per size is reused.
    """
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
    job = _as_job(job)
    if size is not None:
        job = job.with_size(*size)
    state = _WorkerState(threads)
    for spec in job.specs:
        try:
            frame, _ = state.render(spec)
        except Exception as exc:  # noqa: BLE001
            if on_error == "raise":
                raise FrameError(spec, _error_text(exc)) from exc
            continue
        yield spec, frame.copy()


# ---------------------------------------------------------------------------------- the manifest
class Manifest:
    """``manifest.jsonl``: one JSON object per line, the last entry for an id wins.

    Loading ignores a torn last line (and any line that does not parse). :meth:`compact` rewrites
    the file atomically with one line per id; :meth:`append` writes, flushes and fsyncs.
    """

    def __init__(self, path) -> None:
        self.path = Path(path)
        self.entries: dict = {}
        self.dropped = 0
        self.lines = 0
        self._fh = None
        if self.path.exists():
            raw = self.path.read_bytes()
            for line in raw.split(b"\n"):
                if not line.strip():
                    continue
                self.lines += 1
                try:
                    e = json.loads(line)
                except ValueError:
                    self.dropped += 1
                    continue
                if isinstance(e, dict) and isinstance(e.get("id"), str):
                    self.entries[e["id"]] = e
                else:
                    self.dropped += 1

    def complete(self, spec: FrameSpec, outdir: Path) -> bool:
        """True if the frame's entry is ok, for these parameters, and its file has the checksum."""
        e = self.entries.get(spec.id)
        if not e or e.get("status") != "ok" or e.get("key") != spec.key:
            return False
        p = outdir / spec.id
        try:
            if p.stat().st_size != e.get("bytes"):
                return False
            return _sha256_file(p) == e.get("sha256")
        except OSError:
            return False

    def compact(self, order=()) -> None:
        """Rewrite the file with one line per id: ``order``'s ids first, then the others."""
        self.close()
        ids = [i for i in dict.fromkeys(order) if i in self.entries]
        listed = set(ids)
        ids += [i for i in self.entries if i not in listed]
        data = "".join(json.dumps(self.entries[i], separators=(",", ":")) + "\n" for i in ids).encode()
        _write_atomic(self.path, data, sync=True)
        self.lines, self.dropped = len(ids), 0

    def append(self, entries) -> None:
        if self._fh is None:
            self._fh = open(self.path, "a", encoding="utf-8")
        for e in entries:
            self._fh.write(json.dumps(e, separators=(",", ":")) + "\n")
            self.entries[e["id"]] = e
        self._fh.flush()
        (getattr(os, "fdatasync", None) or os.fsync)(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def read_manifest(path) -> dict:
    """{id: entry} of a manifest file (or of the manifest in an output folder)."""
    p = Path(path)
    return Manifest(p / MANIFEST if p.is_dir() else p).entries


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _temp_name(path: Path) -> Path:
    # the same scheme as rasterkern.output.save_image, so one clean-up finds both
    return path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")


def _write_atomic(path: Path, data: bytes, sync: bool = False) -> None:
    """Write ``data`` to a temporary file beside ``path`` and rename it into place."""
    tmp = _temp_name(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    if sync and hasattr(os, "O_DIRECTORY"):
        fd = os.open(path.parent, os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _clean_temp(folders) -> int:
    removed = 0
    for d in folders:
        try:
            names = os.listdir(d)
        except OSError:
            continue
        for name in names:
            if _TEMP_RE.match(name):
                try:
                    os.unlink(os.path.join(d, name))
                    removed += 1
                except OSError:
                    pass
    return removed


class _FolderLock:
    """An exclusive lock on the output folder, so two batches never write one manifest."""

    def __init__(self, outdir: Path) -> None:
        self.path = outdir / LOCK_FILE
        self.fh = None

    def __enter__(self):
        self.fh = open(self.path, "a+")
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return self
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            raise BatchError(f"output folder {str(self.path.parent)!r} is in use by another batch") from None
        return self

    def __exit__(self, *exc) -> None:
        self.fh.close()


# ---------------------------------------------------------------------------------- executors
class _InProcess:
    """Renders in this process, one frame per submit (so a stop request is seen between frames)."""

    description = "in this process"

    def __init__(self, threads) -> None:
        self.threads = threads
        self.window = 1
        self.first = True

    def submit(self, spec):
        from concurrent.futures import Future
        # (the first frame starts the background compile; worker processes compile each on
        # its own: no second process there)
        first, self.first = self.first, False
        f = Future()
        f.set_result(_render_task(spec, self.threads, background=first))
        return f

    def wait(self, futures, timeout):
        return [f for f in futures if f.done()]

    def cancel(self, futures):
        return []

    def result(self, f):
        return f.result()

    def close(self, abandon=False):
        # (a background compile no frame waited for: its frames failed before the raster)
        from .warmup import cancel_background_compile
        cancel_background_compile()


class _Pool:
    """Local worker processes (spawned: a clean interpreter each, loading the on-disk JIT cache)."""

    def __init__(self, workers: int, threads) -> None:
        self.workers = workers
        self.threads = threads
        self.window = 2 * workers
        self.description = f"{workers} worker processes, {_plural(threads, 'kernel thread')} each"
        self._start()

    def _start(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        context = multiprocessing.get_context("spawn")
        if getattr(self, "stop_event", None) is None:
            self.stop_event = context.Event()
        self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context,
                                        initializer=_worker_init, initargs=(self.threads, self.stop_event))

    def submit(self, spec):
        from concurrent.futures.process import BrokenProcessPool
        try:
            return self.pool.submit(_render_task, spec)
        except BrokenProcessPool:
            self.pool.shutdown(wait=False, cancel_futures=True)
            self._start()
            return self.pool.submit(_render_task, spec)

    def wait(self, futures, timeout):
        import concurrent.futures as cf
        done, _ = cf.wait(list(futures), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return done

    def cancel(self, futures):
        """Stop: the frames not yet handed to a worker are cancelled, and those handed to one
        but not begun (a worker's queue) return NOT_STARTED."""
        self.stop_event.set()
        return [f for f in futures if f.cancel()]

    def result(self, f):
        return f.result()

    def close(self, abandon=False):
        if abandon:
            for p in list(getattr(self.pool, "_processes", {}).values()):
                p.terminate()
        self.pool.shutdown(wait=not abandon, cancel_futures=True)


class _Dask:
    """Frames as tasks on a dask.distributed cluster; ``address="local"`` starts a LocalCluster."""

    def __init__(self, address: str, workers, threads) -> None:
        distributed = _require("distributed", "--dask needs dask.distributed: pip install 'rasterkern[dask]'")
        self.cluster = None
        if address == "local":
            import logging
            n = workers or (os.cpu_count() or 1)
            self.cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                    dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = distributed.Client(self.cluster)
            self.threads = threads or max(1, (os.cpu_count() or 1) // n)
        else:
            self.client = distributed.Client(address, timeout=30)
            self.threads = threads
        total = sum(self.client.nthreads().values()) or 1
        self.window = 2 * total
        self.description = (f"Dask cluster {self.client.scheduler.address} "
                            f"({len(self.client.nthreads())} workers, {total} threads)")
        self._distributed = distributed
        import uuid
        self.stop = distributed.Event(f"rasterkern-stop-{uuid.uuid4().hex}", client=self.client)

    def submit(self, spec):
        return self.client.submit(_render_task, spec, self.threads, self.stop.name, pure=False)

    def wait(self, futures, timeout):
        try:
            self._distributed.wait(list(futures), timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass
        except Exception as exc:  # noqa: BLE001 - distributed's own timeout class on old versions
            if "Timeout" not in type(exc).__name__:
                raise
        return [f for f in futures if f.done()]

    def cancel(self, futures):
        """Stop: every frame the cluster has not begun returns NOT_STARTED, and those it is
        rendering finish (cancelling them would throw their work away unrecorded)."""
        self.stop.set()
        return []

    def result(self, f):
        return f.result()

    def close(self, abandon=False):
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _require(module: str, message: str):
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        raise BatchError(message) from None


# ------------------------------------------------------------------------------------ progress
class _Reporter:
    def __init__(self, mode: str, stream) -> None:
        self.stream = stream if stream is not None else sys.stderr
        if mode == "auto":
            tty = hasattr(self.stream, "isatty") and self.stream.isatty()
            mode = "bar" if tty and _has_tqdm() else "log"
        self.mode = mode
        self.bar = None
        self.done = 0
        self.todo = 0
        self.t0 = time.perf_counter()

    def note(self, message: str, always: bool = False) -> None:
        if self.mode == "quiet" and not always:
            return
        if self.bar is not None:
            self.bar.write(message, file=self.stream)
        else:
            print(message, file=self.stream, flush=True)

    def start(self, todo: int) -> None:
        self.todo = todo
        self.t0 = time.perf_counter()
        if self.mode == "bar" and todo:
            from tqdm import tqdm
            self.bar = tqdm(total=todo, unit="frame", file=self.stream, dynamic_ncols=True, smoothing=0.1)

    def frame(self, spec, entry) -> None:
        self.done += 1
        failed = entry["status"] != "ok"
        if self.mode == "log":
            elapsed = time.perf_counter() - self.t0
            rate = self.done / elapsed if elapsed > 0 else 0.0
            eta = (self.todo - self.done) / rate if rate > 0 else 0.0
            w = len(str(self.todo))
            self.note(f"[{self.done:>{w}}/{self.todo}] {entry['status']:<6} {spec.id} "
                      f"({entry['seconds']:.2f} s; {rate:.1f} frames/s, ETA {_clock(eta)})"
                      + (f": {entry['error']}" if failed else ""))
        elif failed and self.mode == "bar":
            self.note(f"failed: {spec.id}: {entry['error']}")
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _has_tqdm() -> bool:
    import importlib.util
    return importlib.util.find_spec("tqdm") is not None


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class _Stopper:
    """SIGINT/SIGTERM set a flag checked between frames; a second SIGINT abandons the frames."""

    def __init__(self, reporter: _Reporter) -> None:
        self.signum = None
        self.reporter = reporter
        self.previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if self.signum is None:
            self.signum = signum
            name = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
            self.reporter.note(f"{name}: stopping after the frames in progress (Ctrl-C again to "
                               "abandon them)", always=True)

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)

    @property
    def stopped(self) -> bool:
        return self.signum is not None


# ----------------------------------------------------------------------------------------- run
@dataclass
class Summary:
    """What :func:`run` did."""

    total: int
    skipped: int = 0
    rendered: int = 0
    failed: int = 0
    interrupted: int | None = None       # the signal number that stopped the run, if any
    seconds: float = 0.0
    failures: list = field(default_factory=list)   # [(frame id, error)]
    outputs: list = field(default_factory=list)    # GIF / MP4 / contact sheet files written
    executor: str = ""

    @property
    def ok(self) -> bool:
        return self.failed == 0 and self.interrupted is None

    @property
    def remaining(self) -> int:
        return self.total - self.skipped - self.rendered - self.failed

    def text(self) -> str:
        rate = self.rendered / self.seconds if self.seconds > 0 else 0.0
        parts = [f"{self.rendered} rendered", f"{self.skipped} already complete", f"{self.failed} failed"]
        if self.remaining:
            parts.append(f"{self.remaining} not rendered")
        line = f"{', '.join(parts)} of {self.total} frames in {self.seconds:.1f} s ({rate:.1f} frames/s)"
        if self.interrupted is not None:
            line = "interrupted: " + line
        return line


def run(job, outdir, *, workers: int | None = None, dask: str | None = None, threads: int | None = None,
        size=None, force: bool = False, progress: str = "auto", gif: bool = False, mp4: bool = False,
        fps: float | None = None, contact_sheet: bool = False, stream=None) -> Summary:
    """Render the frames of ``job`` into ``outdir``, skipping those already complete.

    Args:
        job: a :class:`Job`, a job file path, or a dict of its tables.
        outdir: the output folder (created if missing); holds the frames and ``manifest.jsonl``.
        workers: local worker processes (1: render in this process). With ``dask="local"``, the
            number of LocalCluster workers (default: one per core).
        dask: a dask.distributed scheduler address, or "local" for a LocalCluster. Workers must
            see the input files at the same paths; the frames come back to this process.
        threads: kernel threads per worker (default: cores / workers locally).
        size: (width, height) for every frame, overriding the job's sizes.
        force: render every frame again.
        progress: "auto" (a tqdm bar on a terminal, log lines otherwise), "bar", "log" or "quiet".
        gif, mp4: assemble each animation (frames of one input, camera and override) into a file.
        fps: frames per second of the animations (default: the job's ``fps``, else 24).
        contact_sheet: write contact sheets (a labelled grid of frames; see the job's
            ``contact_sheet`` pattern).
        stream: where progress goes (default sys.stderr).
    Returns a :class:`Summary`; the per-frame records are in the manifest.
    """
    if progress not in ("auto", "bar", "log", "quiet"):
        raise ValueError(f"progress must be auto, bar, log or quiet, got {progress!r}")
    job = _as_job(job)
    if size is not None:
        job = job.with_size(*size)
    specs = job.specs
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise BatchError(f"workers must be >= 1, got {workers}")
    if threads is not None:
        # (as render takes them; a dask worker's machine may have more cores than this one)
        try:
            if dask is None:
                thread_count(threads)
            else:
                positive_int(threads, "threads")
        except (TypeError, ValueError) as exc:
            raise BatchError(str(exc)) from None
    if mp4:
        _require("imageio_ffmpeg", "--mp4 needs imageio-ffmpeg: pip install 'rasterkern[video]'")
    if dask is not None:
        _require("distributed", "--dask needs dask.distributed: pip install 'rasterkern[dask]'")
    outdir = Path(outdir)
    assembled = check_outputs(job, outdir, gif=gif, mp4=mp4, contact_sheet=contact_sheet)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BatchError(f"cannot make the output folder {str(outdir)!r}: {exc.strerror}") from None
    reporter = _Reporter(progress, stream)
    summary = Summary(total=len(specs))
    t_start = time.perf_counter()
    order = [s.id for s in specs]
    with _FolderLock(outdir):
        folders = {outdir} | {(outdir / s.id).parent for s in specs}
        for d in sorted(folders):
            d.mkdir(parents=True, exist_ok=True)
        # (and where the animations and sheets go, made when they are written)
        removed = _clean_temp(folders | {(outdir / name).parent for name in assembled})
        manifest = Manifest(outdir / MANIFEST)
        if manifest.dropped:
            reporter.note(f"manifest: ignored {manifest.dropped} incomplete line(s)")
        manifest.compact(order)
        todo = [s for s in specs if force or not manifest.complete(s, outdir)]
        summary.skipped = len(specs) - len(todo)
        stopper = _Stopper(reporter)
        executor = None
        abandon = True
        try:
            with stopper:
                if todo:
                    executor = _make_executor(workers, dask, threads, len(todo))
                    summary.executor = executor.description
                reporter.note(f"{job.source}: {len(specs)} frames, {summary.skipped} already complete, "
                              f"{len(todo)} to render" + (f" ({executor.description})" if executor else "")
                              + (f"; removed {removed} temporary file(s)" if removed else ""))
                reporter.start(len(todo))
                try:
                    if todo:
                        _loop(executor, todo, outdir, manifest, reporter, stopper, summary)
                finally:
                    reporter.close()
            abandon = stopper.stopped
        finally:
            if executor is not None:
                executor.close(abandon=abandon)
            manifest.compact(order)
        summary.interrupted = stopper.signum
        summary.seconds = time.perf_counter() - t_start
        if summary.interrupted is None:
            fps = float(fps) if fps is not None else job.fps
            if gif or mp4:
                summary.outputs += _animations(job, outdir, manifest, reporter, gif, mp4, fps)
            if contact_sheet:
                summary.outputs += _contact_sheets(job, outdir, manifest, reporter)
    if summary.failures:
        by_error = _groups(summary.failures, lambda f: f[1])
        lines = [f"{len(summary.failures)} frame(s) failed (details in {outdir / MANIFEST}):"]
        for error, items in list(by_error.items())[:10]:
            ids = items[0][0] if len(items) == 1 else f"{len(items)} frames: {items[0][0]} … {items[-1][0]}"
            lines.append(f"  {error} ({ids})")
        if len(by_error) > 10:
            lines.append(f"  … and {len(by_error) - 10} other errors")
        reporter.note("\n".join(lines), always=True)
    reporter.note(summary.text(), always=not summary.ok)
    return summary


def check_outputs(job, outdir, *, gif: bool = False, mp4: bool = False,
                  contact_sheet: bool = False) -> dict:
    """Refuse (BatchError) a run of ``job`` into ``outdir`` whose files cannot be written as
    named: a frame with the name of an animation or contact sheet the run writes, an output
    folder that is a file. Returns the names of the animations and sheets ({name: what})."""
    assembled = _assembled_names(job, gif, mp4, contact_sheet)
    for spec in job.specs:
        if spec.id in assembled:
            raise BatchError(f"frame {spec.id!r} has the name of the {assembled[spec.id]} the job "
                             "writes: give the frames, animations or contact sheets other "
                             "patterns (output, animation, contact_sheet) or other names")
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise BatchError(f"output folder {str(outdir)!r} is a file")
    return assembled


def _make_executor(workers, dask, threads, n_todo):
    if dask is not None:
        return _Dask(dask, workers, threads)
    workers = workers or 1
    if workers > 1 and n_todo > 1:
        workers = min(workers, n_todo)
        return _Pool(workers, threads or max(1, (os.cpu_count() or 1) // workers))
    ex = _InProcess(threads)
    ex.description = "in this process" + (f", {_plural(threads, 'kernel thread')}" if threads else "")
    return ex


def _loop(executor, todo, outdir, manifest, reporter, stopper, summary) -> None:
    pending = deque(todo)
    inflight: dict = {}
    while pending or inflight:
        while pending and len(inflight) < executor.window and not stopper.stopped:
            spec = pending.popleft()
            inflight[executor.submit(spec)] = spec
        if stopper.stopped:
            for f in executor.cancel([f for f in inflight if not f.done()]):
                inflight.pop(f, None)
            pending.clear()
            if not inflight:
                break
        done = executor.wait(inflight, 0.2)
        finished = []
        for f in done:
            spec = inflight.pop(f)
            try:
                result = executor.result(f)
            except Exception as exc:  # noqa: BLE001 - a worker died; the frame failed, the batch goes on
                if stopper.stopped:
                    continue  # abandoned while stopping: not recorded, rendered on the next run
                result = {"status": "failed", "error": f"worker failed: {_error_text(exc)}", "seconds": 0.0,
                          "camera": None, "worker": None}
            if result["status"] == NOT_STARTED:
                continue  # given to a worker as the batch stopped: rendered on the next run
            finished.append((spec, _finish(spec, result, outdir)))
        if finished:
            manifest.append([e for _, e in finished])
            for spec, e in finished:
                if e["status"] == "ok":
                    summary.rendered += 1
                else:
                    summary.failed += 1
                    summary.failures.append((e["id"], e["error"]))
                reporter.frame(spec, e)


def _utc_now() -> str:
    t = time.time()
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"


def _finish(spec: FrameSpec, result: dict, outdir: Path) -> dict:
    """Write a worker's frame to its file (atomically) and make its manifest entry; a frame
    that failed leaves no file (an earlier run's is removed)."""
    entry = {"id": spec.id, "status": result["status"], "error": result.get("error"),
             "sha256": None, "bytes": None, "input": spec.input, "source": spec.source.get("label"),
             "camera": spec.camera, "override": spec.override, "frame": spec.frame, "frames": spec.frames,
             "params": spec.params, "view": spec.view, "camera_params": result.get("camera"),
             "size": result.get("size"), "seconds": round(float(result.get("seconds") or 0.0), 6),
             "time": _utc_now(), "worker": result.get("worker"),
             "index": spec.index, "key": spec.key}
    if result["status"] == "ok":
        data = result["data"]
        sha = hashlib.sha256(data).hexdigest()
        try:
            if sha != result.get("sha256"):
                raise OSError("the frame's bytes were damaged on their way from the worker")
            _write_atomic(outdir / spec.id, data)
            entry["sha256"], entry["bytes"] = sha, len(data)
        except OSError as exc:
            entry["status"], entry["error"] = "failed", f"cannot write {spec.id}: {exc}"
    if entry["status"] != "ok":
        # an earlier run's image under this name was rendered with other parameters: a folder
        # read as a dataset must not show it as this frame's
        try:
            (outdir / spec.id).unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            entry["error"] += f" (an earlier image {spec.id} is left: {exc})"
    return entry


# ------------------------------------------------------------------- animations, contact sheets
def read_rgb8(path) -> np.ndarray:
    """(H, W, 3) uint8 of an image file written by a batch (float formats are clamped)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".npy":
        return to_uint8(np.load(p))
    if suffix == ".exr":
        from .output import decode_exr
        return to_uint8(decode_exr(p.read_bytes()))
    import imageio.v3 as iio
    # (read by Pillow, which wrote it: imageio's own choice for a TIFF is its vendored tifffile,
    # deprecated; a GIF is read as a stack of frames)
    img = np.asarray(iio.imread(p, plugin="pillow", index=0 if suffix == ".gif" else None))
    if img.dtype != np.uint8:
        img = to_uint8(img.astype(np.float32))
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    return np.ascontiguousarray(img[:, :, :3])


def _groups(specs, key) -> OrderedDict:
    groups: OrderedDict = OrderedDict()
    for s in specs:
        groups.setdefault(key(s), []).append(s)
    return groups


def _animation_name(job, animation: tuple) -> str:
    """The file name, without its extension, of the animation of ``FrameSpec.animation``."""
    inp, camera, override = animation
    return job.animation.format(input=inp, camera=camera, override=override)


def _sheet_name(job, spec) -> str:
    """The file name, without its extension, of the contact sheet showing ``spec``."""
    return job.sheet.format(input=spec.input, camera=spec.camera, override=spec.override)


def _assembled_names(job, gif: bool, mp4: bool, contact_sheet: bool) -> dict:
    """{path in the output folder: "animation NAME" or "contact sheet NAME"} of the files the
    run assembles from the frames: animations (gif, mp4) of every camera of more than one
    frame, and contact sheets."""
    names = {}
    for anim, group in _groups(job.specs, lambda s: s.animation).items():
        name = _animation_name(job, anim)
        for ext, wanted in ((".gif", gif), (".mp4", mp4)):
            if wanted and len(group) > 1:
                names[Path(name + ext).as_posix()] = f"animation {name + ext!r}"
    if contact_sheet:
        for s in job.specs:
            name = _sheet_name(job, s) + ".png"
            names[Path(name).as_posix()] = f"contact sheet {name!r}"
    return names


def _animations(job, outdir, manifest, reporter, gif, mp4, fps) -> list:
    written = []
    for anim, specs in _groups(job.specs, lambda s: s.animation).items():
        if len(specs) < 2:
            continue
        name = _animation_name(job, anim)
        bad = [s.id for s in specs if manifest.entries.get(s.id, {}).get("status") != "ok"]
        if bad:
            reporter.note(f"not assembling {name}: {len(bad)} of its frames failed (first: {bad[0]})", always=True)
            continue
        for ext, wanted in ((".gif", gif), (".mp4", mp4)):
            if not wanted:
                continue
            path = outdir / (name + ext)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = _temp_name(path)
            try:
                if ext == ".gif":
                    import imageio.v3 as iio
                    data = np.stack([read_rgb8(outdir / s.id) for s in specs])
                    iio.imwrite(tmp, data, extension=".gif", duration=1000.0 / fps, loop=0)
                else:
                    _write_mp4(tmp, [outdir / s.id for s in specs], fps)
                os.replace(tmp, path)
            finally:
                if tmp.exists():
                    tmp.unlink()
            written.append(path)
            reporter.note(f"wrote {path} ({len(specs)} frames, {fps:g} fps)")
    return written


def _write_mp4(tmp: Path, paths, fps) -> None:
    import imageio.v2 as iio2
    writer = iio2.get_writer(str(tmp), format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p",
                             macro_block_size=1, quality=8, ffmpeg_log_level="error")
    try:
        for p in paths:
            img = read_rgb8(p)
            h, w = img.shape[:2]
            if h % 2 or w % 2:  # yuv420p needs even sides: pad with the edge row/column
                img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            writer.append_data(img)
    finally:
        writer.close()


def _contact_sheets(job, outdir, manifest, reporter) -> list:
    written = []
    last_axis = len(job.sweep_axes[-1][1]) if len(job.sweep_axes) >= 2 else None
    for name, specs in _groups(job.specs, lambda s: _sheet_name(job, s)).items():
        if len(specs) > MAX_SHEET_CELLS:
            reporter.note(f"contact sheet {name}: showing the first {MAX_SHEET_CELLS} of {len(specs)} frames")
            specs = specs[:MAX_SHEET_CELLS]
        varying = [f for f in _FIELDS if len({getattr(s, f) for s in specs}) > 1]
        order = [f for f in ("frame", "override", "input", "camera") if f in varying]
        labels = [" ".join(f"#{s.frame}" if f == "frame" else str(getattr(s, f)) for f in order) for s in specs]
        images = []
        for s in specs:
            ok = manifest.entries.get(s.id, {}).get("status") == "ok"
            images.append(read_rgb8(outdir / s.id) if ok else None)
        if all(img is None for img in images):
            continue
        labels = [lab if img is not None else (lab + "  failed").strip() for lab, img in zip(labels, images)]
        counts = {len(v) for v in _groups(specs, lambda s: s.animation).values()}
        if varying == ["override"] and last_axis and len(specs) % last_axis == 0:
            cols = last_axis                 # a 2-D sweep: one row per value of the other keys
        elif "frame" in varying and len(counts) == 1 and 1 < next(iter(counts)) <= 12:
            cols = next(iter(counts))        # one row per animation
        else:
            cols = math.ceil(math.sqrt(len(specs)))
        sheet = contact_sheet(images, labels, cols)
        path = outdir / (name + ".png")
        path.parent.mkdir(parents=True, exist_ok=True)
        import imageio.v3 as iio
        _write_atomic(path, iio.imwrite("<bytes>", sheet, extension=".png"))
        written.append(path)
        reporter.note(f"wrote {path} ({len(specs)} frames)")
    return written


def contact_sheet(images, labels=None, columns: int | None = None, gap: int = 2) -> np.ndarray:
    """A grid of (H, W, 3) uint8 images (None: an empty cell), each with its label underneath.

    Cells are as large as the largest image; images sit at their cell's top-left corner. Labels
    are drawn with Pillow's default font when Pillow is available.
    """
    n = len(images)
    if n == 0:
        raise ValueError("contact_sheet: no images")
    cols = max(1, min(columns or math.ceil(math.sqrt(n)), n))
    rows = math.ceil(n / cols)
    present = [img for img in images if img is not None]
    ch = max(img.shape[0] for img in present)
    cw = max(img.shape[1] for img in present)
    font = _font() if labels else None
    lh = 13 if font is not None else 0
    sheet = np.full((rows * (ch + lh + gap) + gap, cols * (cw + gap) + gap, 3), 32, dtype=np.uint8)
    for i, img in enumerate(images):
        r, c = divmod(i, cols)
        y, x = gap + r * (ch + lh + gap), gap + c * (cw + gap)
        if img is not None:
            sheet[y:y + img.shape[0], x:x + img.shape[1]] = img
    if font is not None:
        from PIL import Image, ImageDraw
        pil = Image.fromarray(sheet)
        for i, label in enumerate(labels):
            r, c = divmod(i, cols)
            y, x = gap + r * (ch + lh + gap) + ch, gap + c * (cw + gap)
            cell = Image.new("RGB", (cw, lh), (32, 32, 32))
            ImageDraw.Draw(cell).text((1, 0), label, fill=(230, 230, 230), font=font)
            pil.paste(cell, (x, y))
        sheet = np.asarray(pil)
    return sheet


def _font():
    try:
        from PIL import ImageFont
    except ImportError:
        return None
    try:
        return ImageFont.load_default(size=10)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()
    except OSError:
        return None
