"""Getting a user's shading function into the raster loop.

A Numba kernel that receives a jitted function as an *argument* cannot be cached on disk (the
compiled code holds the function object's address). So the raster and vertex kernels call their
shader as a module-level global (``pixel_shader`` in :mod:`rasterkern.raster`, ``vertex_shader``
in :mod:`rasterkern.vertex`, both the built-in reflection model), and for a user's shader
rasterkern writes copies of those two modules into a cache folder, identical but for the one
line that imports the shader, and imports the copies: the very same kernel code, specialised.
The file names carry a hash of the shader's source and of rasterkern's kernel sources, so a
changed shader or a new rasterkern gets new kernels, and an unchanged one is loaded from Numba's
on-disk cache by every later process (no recompilation).

A shader defined in an importable module is imported from it by the generated file; one defined
in ``__main__`` or a notebook is handed over through a registry (its kernels are still cached,
keyed on its source).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import threading
from pathlib import Path

import numpy as np

_REGISTRY: dict = {}
_KERNELS: dict = {}
_LOCK = threading.Lock()


class ShaderError(ValueError):
    """A shading function that cannot be used; the message names it and says why."""


def shader_name(fn) -> str:
    return getattr(fn, "__qualname__", None) or getattr(fn, "__name__", repr(fn))


def check_shader(shader):
    """Resolve a built-in shader name, or check that ``shader`` is a Numba function; None stays None."""
    if shader is None:
        return None
    from . import shaders
    if isinstance(shader, str):
        if shader not in shaders.BUILTIN:
            raise ShaderError(f"unknown shader {shader!r}; built-in shaders: {', '.join(shaders.BUILTIN)}")
        return shaders.BUILTIN[shader]
    from numba.core.registry import CPUDispatcher
    if not isinstance(shader, CPUDispatcher):
        raise ShaderError(
            f"shader {shader_name(shader)!r} is not a Numba function: decorate it with "
            "@rasterkern.shader (or @numba.njit); signature (n, p, v, lights, material, camera) -> (r, g, b)")
    return shader


def cache_dir() -> Path:
    """Where generated shader kernels live: $RASTERKERN_CACHE_DIR, else the user cache folder."""
    base = os.environ.get("RASTERKERN_CACHE_DIR")
    if base:
        return Path(base) / "shaders"
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "rasterkern" / "shaders"


def _probe(shader) -> None:
    """Compile the shader for the interface's argument types and check its result, so a bad
    shader fails here with a message instead of inside a kernel."""
    from numba import njit
    from numba.core.errors import NumbaError

    f32 = np.float32
    vec = (f32(0.0), f32(0.0), f32(1.0))

    @njit
    def call(sh, n, p, v, lights, material, camera):
        r, g, b = sh(n, p, v, lights, material, camera)
        return np.float32(r), np.float32(g), np.float32(b)

    name = shader_name(shader)
    try:
        out = call(shader, vec, vec, vec, np.zeros((1, 7), f32), np.zeros(22, f32), np.zeros(10, f32))
    except NumbaError as exc:
        raise ShaderError(
            f"shader {name!r} does not compile as a rasterkern shader (it must run in Numba's "
            f"nopython mode, take (n, p, v, lights, material, camera) and return three numbers "
            f"r, g, b): {_numba_reason(exc)}") from None
    if len(out) != 3:
        raise ShaderError(f"shader {name!r} must return three numbers (r, g, b)")


def _numba_reason(exc) -> str:
    """The informative part of a Numba compile error: its first lines that are not pipeline
    banners, 'During:' trails or source excerpts."""
    keep = []
    for line in str(exc).splitlines():
        text = line.strip()
        if (not text or text.startswith(("Failed in ", "During:", "File ", "<source elided>", "^"))
                or line.startswith("    ")):
            continue
        keep.append(" ".join(text.split()))
        if len(keep) == 2:
            break
    reason = " ".join(keep) or " ".join(str(exc).split())
    return reason if len(reason) <= 400 else reason[:400] + " ..."


def _source_key(shader) -> str:
    from ._cache import source_hash
    py = shader.py_func
    try:
        src = inspect.getsource(py)
    except (OSError, TypeError):
        src = repr(py.__code__.co_code) + repr(py.__code__.co_consts)
    h = hashlib.sha1()
    for part in (py.__module__, py.__qualname__, src, source_hash(), sys.version):
        h.update(str(part).encode())
    return h.hexdigest()[:16]


class ShaderKernels:
    """The kernels compiled for one shader: ``fill_triangles`` (Phong, per pixel) and
    ``shade_vertices`` (Gouraud, per vertex), with the built-in kernels' signatures."""

    def __init__(self, raster_module, vertex_module) -> None:
        self.fill_triangles = raster_module.fill_triangles
        self.shade_vertices = vertex_module.shade_vertices


def _specialised_source(stage: str, import_line: str) -> str:
    """rasterkern/<stage>.py with its shader import replaced and its imports made absolute."""
    text = (Path(__file__).parent / f"{stage}.py").read_text()
    lines = text.splitlines(keepends=True)
    out = []
    replaced = False
    for line in lines:
        if line.rstrip().endswith("# SHADER-IMPORT"):
            out.append(import_line + "\n")
            replaced = True
        elif line.startswith("from ."):
            out.append("from rasterkern." + line[len("from ."):])
        else:
            out.append(line)
    if not replaced:  # pragma: no cover - guards the contract with raster.py / vertex.py
        raise RuntimeError(f"rasterkern/{stage}.py has no '# SHADER-IMPORT' line")
    header = (f"# Generated by rasterkern.shader_kernels from rasterkern/{stage}.py for one shader;\n"
              "# safe to delete (it is written again when needed).\n")
    return header + "".join(out)


def _load(path: Path, text: str, modname: str):
    if not path.exists() or path.read_text() != text:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(modname, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    spec.loader.exec_module(mod)
    return mod


def kernels_for(shader) -> ShaderKernels:
    """The kernels specialised for ``shader``, generated and imported on first use."""
    shader = check_shader(shader)
    key = _source_key(shader)
    with _LOCK:
        if key in _KERNELS:
            return _KERNELS[key]
        py = shader.py_func
        module = py.__module__
        importable = (module not in ("__main__", None) and "<" not in py.__qualname__
                      and "." not in py.__qualname__
                      and getattr(sys.modules.get(module), py.__name__, None) is shader)
        safe = "".join(c if c.isalnum() else "_" for c in py.__name__)[:40]
        folder = cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        stem = f"rk_{safe}_{key}"
        if not any(folder.glob(f"__pycache__/{stem}_raster.fill_triangles-*.nbi")):
            _probe(shader)  # a clear error now rather than a failure inside a kernel compile
        if not importable:
            _REGISTRY[key] = shader
        mods = []
        for stage, alias in (("raster", "pixel_shader"), ("vertex", "vertex_shader")):
            if importable:
                line = f"from {module} import {py.__name__} as {alias}"
            else:
                line = f"from rasterkern.shader_kernels import _REGISTRY as _R\n{alias} = _R[{key!r}]"
            text = _specialised_source(stage, line)
            mods.append(_load(folder / f"{stem}_{stage}.py", text, f"_rasterkern_{stem}_{stage}"))
        kernels = ShaderKernels(*mods)
        _KERNELS[key] = kernels
        return kernels
