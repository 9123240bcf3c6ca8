"""Getting a user's shading function into the raster loop.

A Numba kernel that receives a jitted function as an *argument* cannot be cached on disk (the
compiled code holds the function object's address). So the raster and vertex kernels call their
shader as a module-level global (``pixel_shader`` in :mod:`rasterkern.raster`, ``vertex_shader``
in :mod:`rasterkern.vertex`, both the built-in reflection model), and for a user's shader
rasterkern writes copies of those two modules into a cache folder, identical but for the one
line that imports the shader, and imports the copies: the very same kernel code, specialised,
with the shader compiled (and usually inlined) into the loop.

The file names carry a hash of everything the compiled code depends on — the shader's source,
the whole file defining it (helpers, constants), its closure's values, its Numba options, and
rasterkern's kernel sources — so a changed shader or a new rasterkern gets new kernels, and an
unchanged one is loaded from Numba's on-disk cache by every later process (no recompilation).
Helpers the shader imports from *other* files are not part of the hash (as with Numba's own
cache): after editing one, delete the cache folder (:func:`cache_dir`).

A shader defined in an importable module is imported from it by the generated file; one defined
in ``__main__``, a notebook or a function is handed over through a registry (its kernels are
still cached, keyed as above).

Before the first kernel is compiled around a shader, :func:`_probe` checks it against the
interface (six arguments, nopython mode, three real numbers returned) and raises
:class:`ShaderError` naming it; an exception the shader raises while rendering comes out as a
ShaderError too.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

_REGISTRY: dict = {}
_KERNELS: dict = {}
_BY_OBJECT: dict = {}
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


def _writable_cache_dir() -> Path:
    """:func:`cache_dir`, made; where the user's cache folder cannot be written (no writable
    home), a folder of this user's under the temporary directory. A RASTERKERN_CACHE_DIR that
    cannot be written is a ValueError saying so."""
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
        return folder
    except OSError as exc:
        if os.environ.get("RASTERKERN_CACHE_DIR"):
            raise ValueError(f"RASTERKERN_CACHE_DIR: shader kernels cannot be kept in "
                             f"{str(folder)!r} ({exc.strerror or exc}): set it to a folder "
                             "you can write") from None
    from ._cache import user_temp_dir
    fallback = user_temp_dir("cache") / "shaders"
    fallback.mkdir(exist_ok=True)
    return fallback


# The argument types every kernel passes to a shader (see rasterkern.shaders).
def _interface_args():
    f32 = np.float32
    vec = (f32(0.0), f32(0.0), f32(1.0))
    return (vec, vec, vec, np.zeros((1, 7), f32), np.zeros(22, f32), np.zeros(10, f32))


_PARAMS = ("n", "p", "v", "lights", "material", "camera")


def _probe(shader) -> None:
    """Check the shader against the interface before any kernel is compiled around it: it takes
    six positional arguments, compiles in nopython mode for the kernels' argument types,
    returns a tuple of three real numbers and allocates nothing. Raises ShaderError naming the
    shader and the reason."""
    from numba import typeof, types
    from numba.core.errors import NumbaError

    name = shader_name(shader)
    py = shader.py_func
    try:
        sig = inspect.signature(py)
    except (TypeError, ValueError):  # pragma: no cover - every Python function has one
        sig = None
    if sig is not None:
        try:
            sig.bind(*_PARAMS)
        except TypeError:
            raise ShaderError(
                f"shader {name!r} has the signature {py.__name__}{sig}; a shader takes six "
                f"arguments ({', '.join(_PARAMS)}) and returns (r, g, b)") from None
    argtypes = tuple(typeof(a) for a in _interface_args())
    try:
        shader.compile(argtypes)
    except NumbaError as exc:
        raise ShaderError(
            f"shader {name!r} does not compile in Numba's nopython mode for the shader arguments "
            f"(n, p, v, lights, material, camera): {_numba_reason(exc)}") from None
    except Exception as exc:  # e.g. a dispatcher restricted to other explicit signatures
        raise ShaderError(
            f"shader {name!r} cannot be compiled for the shader arguments (n, p, v: float32 "
            f"3-tuples; lights, material, camera: float32 arrays): {type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:300]}") from None
    ret = shader.overloads[argtypes].signature.return_type
    ok = (isinstance(ret, types.BaseTuple) and len(ret) == 3
          and all(isinstance(t, (types.Float, types.Integer, types.Boolean)) for t in ret))
    if not ok:
        raise ShaderError(f"shader {name!r} returns {_describe_type(ret)}; a shader returns three "
                          "real numbers r, g, b (a tuple)")
    # the kernels run without Numba's reference counting (rasterkern.parallel): a shader that
    # allocates (an array, a list, ...) cannot be compiled into them
    from numba import njit

    @njit(_nrt=False)
    def without_reference_counting(n, p, v, lights, material, camera):
        return shader(n, p, v, lights, material, camera)

    try:
        without_reference_counting.compile(argtypes)
    except NumbaError:
        raise ShaderError(
            f"shader {name!r} allocates memory (an array, a list or a string, or an exception "
            "raised with values computed at run time): the kernels run without Numba's "
            "reference counting; keep to scalars and tuples, and to constant exception "
            "arguments") from None


def _describe_type(t) -> str:
    from numba import types
    if isinstance(t, types.BaseTuple):
        return f"a tuple of {len(t)} ({t})"
    if isinstance(t, types.Optional):
        return f"None on some path ({t})"
    if isinstance(t, types.NoneType):
        return "nothing (None: it raises on every path, or returns no value)"
    if isinstance(t, types.Array):
        return f"an array ({t})"
    return str(t)


def _numba_reason(exc) -> str:
    """The informative part of a Numba compile error, on one line: the message lines after the
    pipeline banners (at most two), then where ("file.py", line N) it points."""
    import re
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    keep = []
    where = ""
    done = False
    for line in text.splitlines():
        stripped = line.strip()
        m = re.match(r'File "([^"]+)", line (\d+)', stripped)
        if m and not where:
            where = f" ({Path(m.group(1)).name}, line {m.group(2)})"
        if done:
            continue
        if not stripped and keep and keep[-1].endswith(":"):
            continue  # (Numba puts a blank line before the signature it names)
        if m or not stripped or stripped.startswith("During:"):
            done = bool(keep)
        elif not stripped.startswith("Failed in "):
            keep.append(" ".join(stripped.removeprefix(">>>").split()))
            done = len(keep) == 2
    reason = " ".join(keep) or " ".join(text.split())
    if len(reason) > 400:
        reason = reason[:400] + " ..."
    return reason + where


@functools.lru_cache(maxsize=None)
def _package_hash() -> str:
    """rasterkern's kernel sources, hashed once per process (what this process runs)."""
    from ._cache import source_hash
    return source_hash()


@functools.lru_cache(maxsize=None)
def _stage_source(stage: str) -> str:
    """rasterkern/<stage>.py as it is when first needed in this process."""
    return (Path(__file__).parent / f"{stage}.py").read_text()


def _source_key(shader) -> str:
    """What the compiled kernels depend on, hashed: the shader's module, name, source, the whole
    file that defines it (its helpers and constants), its closure's values, its Numba options,
    rasterkern's kernel sources and the Python version. A closure whose values cannot be
    pickled gets a key of its own in this process (its kernels are not reused by later ones)."""
    import pickle

    py = shader.py_func
    try:
        src = inspect.getsource(py)
    except (OSError, TypeError):   # (python -c, exec: the code itself, names and all)
        src = _code_hash(py.__code__)
    try:
        file_text = Path(inspect.getsourcefile(py)).read_bytes()
    except (OSError, TypeError):
        file_text = b""
    # the values it captures and those of the module globals it reads: Numba compiles both in
    # as constants (G = 0.9 set after G = 0.3, in a notebook cell, is another shader, though
    # its file is the same)
    try:
        captured = pickle.dumps(([c.cell_contents for c in py.__closure__ or ()],
                                 sorted(_global_values(py).items())), protocol=4)
    except Exception:  # unpicklable values: never share these kernels
        captured = f"unshareable {os.getpid()} {id(shader)} {id(py)}".encode()
    h = hashlib.sha1()
    for part in (py.__module__, py.__qualname__, src, hashlib.sha1(file_text).hexdigest(),
                 hashlib.sha1(captured).hexdigest(), sorted(shader.targetoptions.items()),
                 _package_hash(), sys.version):
        h.update(str(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _code_hash(code) -> str:
    """A hash of a code object: its bytecode, constants, the names it reads, and its nested
    code (bytecode and constants alone did not tell math.sin from math.cos)."""
    import marshal
    return hashlib.sha1(marshal.dumps(code)).hexdigest()


def _global_values(py, depth: int = 2) -> dict:
    """{name: value} of the module globals ``py``'s code reads that Numba takes in as
    constants (numbers, strings, arrays, tuples: not modules, functions or classes), and of
    those the Numba helpers it calls read, ``depth`` calls deep ("helper.name" for theirs),
    with each such helper's code and closure values ("helper.<code>", "helper.<closure>":
    a helper made by a factory, or defined where no file holds it, is known by them)."""
    import types as pytypes
    out = {}
    names = set(py.__code__.co_names)
    for const in py.__code__.co_consts:  # (nested code: comprehensions, inner functions)
        if isinstance(const, pytypes.CodeType):
            names.update(const.co_names)
    for name in sorted(names):
        if name not in py.__globals__:
            continue
        value = py.__globals__[name]
        inner = getattr(value, "py_func", None)
        if inner is not None and depth > 0 and isinstance(inner, pytypes.FunctionType):
            out[f"{name}.<code>"] = _code_hash(inner.__code__)
            out[f"{name}.<closure>"] = [c.cell_contents for c in inner.__closure__ or ()
                                        if _cell_filled(c)]
            for k, v in _global_values(inner, depth - 1).items():
                out[f"{name}.{k}"] = v
        elif inner is None and not callable(value) and not isinstance(value, pytypes.ModuleType):
            out[name] = value
    return out


class ShaderKernels:
    """The kernels compiled for one shader, called like the built-in ones: ``fill_triangles``
    (Phong, per pixel) and ``shade_vertices`` (Gouraud, per vertex). An exception the shader
    raises inside a kernel comes out as a :class:`ShaderError` naming the shader.

    ``raster_kernel`` and ``vertex_kernel`` are the Numba dispatchers of their part kernels (their
    ``stats.cache_hits`` / ``stats.cache_misses`` say whether they were loaded from the disk
    cache or compiled in this process). ``inlined`` is False when the shader may raise and is
    therefore called rather than inlined (see :func:`_may_raise`).
    """

    def __init__(self, name: str, raster_module, vertex_module) -> None:
        self.name = name
        self.inlined = True
        self.raster_kernel = raster_module._fill_part
        self.vertex_kernel = vertex_module._shade_part

    def fill_triangles(self, *args):
        return self._call(self.raster_kernel, "fill_triangles", args)

    def shade_vertices(self, *args):
        from .vertex import shade_part_args
        return self._call(self.vertex_kernel, "shade_vertices", shade_part_args(*args))

    def _call(self, kernel, name, args):
        from numba.core.errors import NumbaError
        from .parallel import run_claiming  # (both kernels' parts claim their work as they go)
        try:
            return run_claiming(kernel, *args)
        except NumbaError as exc:
            raise ShaderError(f"shader {self.name!r} does not compile into rasterkern's "
                              f"{name} kernel: {_numba_reason(exc)}") from None
        except Exception as exc:
            # run_parts raises the shader's own exception (it runs the failed part again through
            # Numba's dispatcher); a SystemError whose cause is the shader's exception is what
            # Numba raises from a parallel loop
            cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ else exc
            if cause is exc and _is_call_error(exc):
                raise  # the kernel called with wrong arguments: not the shader's doing
            raise ShaderError(f"shader {self.name!r} raised {type(cause).__name__}: "
                              f"{' '.join(str(cause).split())}") from cause


# How Numba's dispatcher words a call it cannot make (a TypeError, like one a shader raises)
_CALL_ERRORS = ("No matching definition for argument type", "too many arguments: expected",
                "not enough arguments: expected", "missing argument")


def _is_call_error(exc) -> bool:
    """Whether ``exc`` is Numba's refusal of a kernel call's arguments (rather than an
    exception the shader raised while rendering)."""
    return isinstance(exc, TypeError) and str(exc).startswith(_CALL_ERRORS)


def _specialised_source(stage: str, import_line: str) -> str:
    """rasterkern/<stage>.py with its shader import replaced and its imports made absolute."""
    text = _stage_source(stage)
    lines = text.splitlines(keepends=True)
    out = []
    replaced = False
    for line in lines:
        if line.rstrip().endswith("# SHADER-IMPORT"):
            out.append(import_line + "\n")
            replaced = True
        elif line.rstrip().endswith("# SHADER-ROWS"):
            out.append("ROW_SHADING = False  # pixel_shader is called once per pixel\n")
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
    """The kernels specialised for ``shader``, generated and imported on first use (a dict
    look-up on later calls in the same process)."""
    shader = check_shader(shader)
    hit = _BY_OBJECT.get(id(shader))
    if hit is not None and hit[0] is shader:
        return hit[1]
    with _LOCK:
        key = _source_key(shader)
        kernels = _KERNELS.get(key)
        if kernels is None:
            kernels = _generate(shader, key)
            _KERNELS[key] = kernels
        _BY_OBJECT[id(shader)] = (shader, kernels)  # holds the shader: its id stays unique
        return kernels


def _may_raise(fn, _seen=None) -> bool:
    """Whether ``fn`` (a Numba dispatcher) or a function Numba inlines into it holds a ``raise``
    or an ``assert``: scans their bytecode, following the globals and closure values that are
    dispatchers compiled with ``inline="always"``."""
    import dis
    import types as pytypes

    from numba.core.registry import CPUDispatcher
    seen = set() if _seen is None else _seen
    if id(fn) in seen:
        return False
    seen.add(id(fn))
    py = fn.py_func
    codes = [py.__code__]
    names = set()
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if isinstance(c, pytypes.CodeType))
        if any(ins.opname in ("RAISE_VARARGS", "RERAISE") for ins in dis.get_instructions(code)):
            return True
    found = [py.__globals__.get(n) for n in names]
    found += [getattr(m, n, None) for m in found if isinstance(m, pytypes.ModuleType) for n in names]
    found += [c.cell_contents for c in (py.__closure__ or ()) if _cell_filled(c)]
    return any(isinstance(f, CPUDispatcher) and f.targetoptions.get("inline") == "always"
               and _may_raise(f, seen) for f in found)


def _cell_filled(cell) -> bool:
    try:
        cell.cell_contents
    except ValueError:
        return False
    return True


# For a shader that may raise: a raise inlined into a parallel loop made Numba run the loop on
# one thread (when the kernels were parallel loops), so the kernels call such a shader through
# this wrapper, which is not inlined. A shader compiled with options that change its code
# (fastmath, boundscheck: the checks may raise IndexError) is called through it too, the
# wrapper compiled with the same options: Numba inlines a shader's code into the kernel, where
# it takes the kernel's options and loses its own.
_CODE_OPTIONS = ("fastmath", "boundscheck")
_CALL_WRAPPER = """
from numba import njit as _njit


@_njit(cache=True, error_model="numpy"{options})
def {alias}(n, p, v, lights, material, camera):
    return _user_shader(n, p, v, lights, material, camera)
"""


def _generate(shader, key: str) -> ShaderKernels:
    py = shader.py_func
    module = py.__module__
    importable = (module not in ("__main__", None) and "<" not in py.__qualname__
                  and "." not in py.__qualname__
                  and getattr(sys.modules.get(module), py.__name__, None) is shader)
    safe = "".join(c if c.isalnum() else "_" for c in py.__name__)[:40]
    folder = _writable_cache_dir()
    stem = f"rk_{safe}_{key}"
    if not importable:
        _REGISTRY[key] = shader
    own = {k: shader.targetoptions[k] for k in _CODE_OPTIONS if shader.targetoptions.get(k)}
    wrap = shader.targetoptions.get("inline") == "always" and (bool(own) or _may_raise(shader))
    mods = []
    for stage, alias in (("raster", "pixel_shader"), ("vertex", "vertex_shader")):
        name = "_user_shader" if wrap else alias
        if importable:
            line = f"from {module} import {py.__name__} as {name}"
        else:
            line = f"from rasterkern.shader_kernels import _REGISTRY as _R\n{name} = _R[{key!r}]"
        if wrap:
            options = "".join(f", {k}={v!r}" for k, v in own.items())
            line += "\n" + _CALL_WRAPPER.format(alias=alias, options=options)
        text = _specialised_source(stage, line)
        mods.append(_load(folder / f"{stem}_{stage}.py", text, f"_rasterkern_{stem}_{stage}"))
    kernels = ShaderKernels(shader_name(shader), *mods)
    kernels.inlined = not wrap
    # Importing the generated modules compiles nothing. Unless Numba already holds their
    # kernels on disk (then this shader compiled before), check the shader now, so a bad one
    # fails with a message instead of inside a kernel compile.
    cached = Path(kernels.raster_kernel.stats.cache_path)
    if not any(cached.glob(f"{stem}_raster._fill_part-*.nbi")):
        try:
            _probe(shader)
        except ShaderError:
            _REGISTRY.pop(key, None)
            raise
    return kernels
