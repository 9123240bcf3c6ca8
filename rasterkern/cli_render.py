"""``rasterkern render [SCENE] -o OUT``: one frame of a scene file, a mesh file, or the built-in scene."""

from __future__ import annotations

import argparse
import math
import gc
import os
import re
import sys
import time
from pathlib import Path

SHADING_CHOICES = ("wireframe", "flat", "gouraud", "phong", "auto")


def parse_size(text: str) -> tuple:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"size must be at least 1x1, got {text!r}")
    from .camera import MAX_PIXELS, MAX_SIDE
    if w > MAX_SIDE or h > MAX_SIDE or w * h > MAX_PIXELS:
        raise argparse.ArgumentTypeError(f"size {text!r} is too large (at most {MAX_SIDE} a side "
                                         f"and {MAX_PIXELS} pixels)")
    return w, h


def _int_at_least(text: str, lowest: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < lowest:
        raise argparse.ArgumentTypeError(f"expected a number >= {lowest}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: a whole number >= 0."""
    return _int_at_least(text, 0)


def square_side(text: str) -> int:
    """argparse type: the side of a square image, 1 up to what a frame buffer may hold."""
    from .camera import MAX_PIXELS, MAX_SIDE
    v = _int_at_least(text, 1)
    if v > MAX_SIDE or v * v > MAX_PIXELS:
        raise argparse.ArgumentTypeError(f"expected a side of at most {math.isqrt(MAX_PIXELS)} "
                                         f"(an image of at most {MAX_PIXELS} pixels), got {text!r}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def parts_of(*names: str):
    """argparse type: a comma-separated subset of ``names`` (a set; unknown names refused)."""
    def parse(text: str) -> set:
        given = {x.strip() for x in text.split(",") if x.strip()}
        unknown = sorted(given - set(names))
        if unknown:
            raise argparse.ArgumentTypeError(f"unknown part {unknown[0]!r} (parts: {', '.join(names)})")
        return given
    return parse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?",
                   help="TOML scene file, or a mesh file (.obj .ply .stl .off .glb .gltf, and "
                        ".dae .3mf with pycollada / networkx and lxml installed: that mesh, "
                        "default material, lights and camera); default: the built-in scene")
    p.add_argument("-o", "--output", default="out.png",
                   help="output image; format from the extension: .png .jpg .bmp .tif .webp "
                        ".gif (8-bit; .gif 256 colours), .npy .exr (float32) (default: out.png)")
    p.add_argument("--shading", choices=SHADING_CHOICES, help="shade every object with this algorithm")
    p.add_argument("--size", type=parse_size, metavar="WxH", help="image size, e.g. 1920x1080")
    p.add_argument("--interpolation", choices=("perspective", "affine"), default="perspective",
                   help="perspective-correct (default) or screen-space affine interpolation")
    p.add_argument("--threads", type=positive_int, metavar="N", help="kernel threads (default: all cores)")
    p.add_argument("--no-cull", action="store_true", help="draw back faces (lit with flipped normals)")
    p.add_argument("--wireframe", choices=("hidden", "all"), default="hidden",
                   help="wireframe edges hidden by the surface (default) or all edges")
    p.add_argument("--shader", metavar="MODULE:FUNCTION",
                   help="shade with this function (MODULE may be a path/to/file.py; imports "
                        "and runs that module: an explicit opt-in), or a built-in shader: phong, "
                        "blinn_phong, toon, normals, depth")
    p.add_argument("--tau", type=float, default=None, metavar="T",
                   help="with --shading auto: the largest error allowed against Phong, in "
                        "intensity units (default 0.5/255)")
    p.add_argument("--show-choice", action="store_true",
                   help="colour each triangle by the algorithm that shaded it (flat blue, "
                        "Gouraud green, Phong red)")
    p.add_argument("--stats", action="store_true", help="print triangle counts and stage timings")


def load_shader(spec: str):
    """A built-in shader name, or ``module:function`` imported from the current directory or
    the module path, or ``path/to/file.py:function`` (this runs the module's code: the user
    asked for it by name)."""
    from .shaders import BUILTIN
    if spec in BUILTIN:
        return spec
    module, sep, func = spec.partition(":")
    if not sep or not module or not func:
        raise ValueError(f"--shader must be a built-in name ({', '.join(BUILTIN)}) or MODULE:FUNCTION, got {spec!r}")
    import importlib
    path = None  # the file named, if one is
    if module.endswith(".py") or "/" in module or os.sep in module:
        # a file: imported by its name from its folder (the kernels made for the shader
        # import it by that name too)
        path = Path(module)
        if path.suffix != ".py":
            raise ValueError(f"--shader {spec}: {module!r} is not a Python file (name.py) or a "
                             "module name")
        if not path.is_file():
            raise ValueError(f"--shader {spec}: no such file {module!r}")
        if not path.stem.isidentifier():
            raise ValueError(f"--shader {spec}: {path.stem!r} cannot be imported as a module "
                             "(its name is not a Python identifier: letters, digits and _); "
                             "rename the file")
        folder = str(path.resolve().parent)
        if folder not in sys.path:
            sys.path.insert(0, folder)
        module = path.stem
    elif "" not in sys.path:
        sys.path.insert(0, "")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"--shader {spec}: cannot import module {module!r}: {exc}") from None
    except Exception as exc:  # the module's own code failed (a syntax error, a raise)
        where = ""
        if isinstance(exc, SyntaxError) and exc.lineno:
            where = f" (line {exc.lineno})"
        raise ValueError(f"--shader {spec}: importing module {module!r} failed{where}: "
                         f"{type(exc).__name__}: {exc}") from None
    if path is not None and Path(getattr(mod, "__file__", None) or "").resolve() != path.resolve():
        raise ValueError(f"--shader {spec}: the module name {module!r} is another module's "
                         f"({getattr(mod, '__file__', None) or 'built in'}); rename the file")
    fn = getattr(mod, func, None)
    if fn is None:
        raise ValueError(f"--shader {spec}: module {module!r} has no function {func!r}")
    return fn


def run(args) -> int:
    # One frame leaves little garbage, while the cycle collector's passes over all that Numba
    # sets up at its first kernel took ~0.1 s of a one-frame render (bench/NOTES.md): it is
    # paused until the frame is written.
    paused = gc.isenabled()
    gc.disable()
    try:
        return _render_and_save(args)
    finally:
        if paused:
            gc.enable()


def _note_options_without_effect(args, scene) -> None:
    """A note on stderr for each option given that nothing in the scene uses."""
    def uses(mode):
        return args.shading == mode or (args.shading is None and any(
            obj.shading == mode for obj in scene.objects))
    if not uses("auto"):
        if args.tau is not None:
            print("rasterkern: note: --tau is for automatic shading (--shading auto, or objects "
                  "with shading = \"auto\"); this scene has none", file=sys.stderr)
        if args.show_choice:
            print("rasterkern: note: this scene has no automatic shading (--shading auto, or "
                  "objects with shading = \"auto\"): --show-choice colours each object by its "
                  "one algorithm", file=sys.stderr)
    if args.wireframe == "all" and not uses("wireframe"):
        print("rasterkern: note: --wireframe all is for wireframe shading (--shading wireframe, "
              "or objects with shading = \"wireframe\"); this scene has none", file=sys.stderr)


def _render_and_save(args) -> int:
    from .output import check_output_path
    check_output_path(args.output)
    t0 = time.perf_counter()
    import rasterkern as rk
    from .scenefile import default_scene_path, load_scene
    # (at --size, a camera the file leaves to be framed is framed for that size)
    scene = load_scene(args.scene if args.scene else default_scene_path(),
                       size=tuple(args.size) if args.size else None)
    _note_options_without_effect(args, scene)
    shader = load_shader(args.shader) if args.shader else None
    if shader is None:
        # with an empty kernel cache, the raster kernels compile in a second process meanwhile
        from .warmup import start_background_compile
        start_background_compile(scene, shading=args.shading, wireframe=args.wireframe)
    t1 = time.perf_counter()
    extra = {} if args.tau is None else {"tau": args.tau}
    frame = rk.render(scene, shading=args.shading, interpolation=args.interpolation,
                      cull_backfaces=not args.no_cull, wireframe=args.wireframe, shader=shader,
                      show_choice=args.show_choice, threads=args.threads, **extra)
    t2 = time.perf_counter()
    frame.save(args.output)
    t3 = time.perf_counter()
    if args.stats:
        timings = ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in frame.info["timings"].items())
        print(f"{frame.info['faces']} faces -> {frame.info['triangles']} triangles, "
              f"{int(frame.mask.sum())} pixels covered, {frame.info['threads']} threads", file=sys.stderr)
        if "auto" in frame.info:
            a = frame.info["auto"]
            print(f"auto: {a['flat']} flat, {a['gouraud']} Gouraud, {a['phong']} Phong faces "
                  f"(tau {a['tau']:.3g})", file=sys.stderr)
        print(f"load {1e3 * (t1 - t0):.1f} ms, render {1e3 * (t2 - t1):.1f} ms ({timings}), "
              f"save {1e3 * (t3 - t2):.1f} ms", file=sys.stderr)
    print(f"wrote {args.output} ({frame.width}x{frame.height})")
    return 0
