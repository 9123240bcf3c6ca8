"""What programmable shading costs: per-pixel and per-vertex time of shaders against the built-in
modes, the compile time of a new shader, its load time in a later process, and whether the
built-in modes got slower because shaders exist.

    python bench/shader_costs.py [--size 1024] [--rounds 15] [--compile-repeats 3]
                                 [--tree-rounds 6] [--baseline DIR ...]
                                 [--skip per-pixel,compile] [--json OUT]

1. Per pixel (one kernel thread): a sphere of 81920 triangles covering ~64 % of a SIZE² frame,
   shaded with Phong by the built-in mode, by ``shader="phong"`` (the same model through the
   shader path), by a user's rim-light shader (the model plus a term) decorated with
   ``@rk.shader`` and the same function under plain ``numba.njit`` (called, not inlined), by
   ``toon`` and by ``normals`` (nearly free: what the raster loop costs without lighting). The
   variants take turns in every round. The table gives medians (and quartiles) of the CPU time
   of the raster kernel over the covered pixels — CPU time, because on a busy machine wall
   time also counts the time other processes hold the core — plus wall-clock figures. Gouraud
   the same way, per vertex (the kernel that evaluates the model or shader at the vertices).
2. Compile: a shader that was never compiled, in a fresh process with an empty
   RASTERKERN_CACHE_DIR: time of its first Phong frame (the raster kernel compiles) and its
   first Gouraud frame (the vertex kernel compiles), after the built-in kernels are loaded.
   Then a second process with the same cache folder: the same frames load the kernels from
   disk; the dispatchers' cache hits and misses say whether anything compiled.
3. With ``--baseline DIR`` (repeatable): built-in Phong and Gouraud in a copy of this tree
   against any other tree (e.g. ``git archive e265bf1 rasterkern | tar -x -C DIR``), one
   process per tree and round, taking turns. (The built-in modes no longer run through the
   shader call: they evaluate the model a row at a time, ``reflection.shade_rows``.)

The machine's load average is printed with the results: on a shared machine the numbers are
only as quiet as the machine was.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# A user's shader, as a module of its own (the compile measurement writes a fresh copy of it).
RIM_SOURCE = textwrap.dedent('''
    import numba
    import numpy as np
    import rasterkern as rk
    from rasterkern.shaders import phong

    @rk.shader
    def rim(n, p, v, lights, material, camera):
        """The reflection model plus a rim light: (1 - N·V)^3 in the material's p0..p2 colour."""
        r, g, b = phong(n, p, v, lights, material, camera)
        t = np.float32(1.0) - max(n[0] * v[0] + n[1] * v[1] + n[2] * v[2], np.float32(0.0))
        t = t * t * t
        return r + t * material[14], g + t * material[15], b + t * material[16]


    # the same function under plain numba.njit: called from the kernels, not inlined
    rim_called = numba.njit(cache=True, error_model="numpy")(rim.py_func)
''')


# CPU time of the shading kernels themselves. With one kernel thread the kernels run on the
# calling thread (checked: its CPU time equals the process's), so process_time() counts only the
# work, not the time other processes on a busy machine take the core away.
KERNEL_TIMER = textwrap.dedent('''
    import sys, time
    import rasterkern.raster, rasterkern.render, rasterkern.vertex
    # (the package's ``render`` attribute is the function; the modules are in sys.modules)
    _render = sys.modules["rasterkern.render"]
    _raster = sys.modules["rasterkern.raster"]
    _vertex = sys.modules["rasterkern.vertex"]

    KERNEL_CPU = {"raster": 0.0, "vertex": 0.0}

    def _timed(fn, key):
        def call(*args):
            c = time.process_time()
            out = fn(*args)
            KERNEL_CPU[key] += time.process_time() - c
            return out
        return call

    class _TimedKernels:
        def __init__(self, kernels):
            self.fill_triangles = _timed(kernels.fill_triangles, "raster")
            self.shade_vertices = _timed(kernels.shade_vertices, "vertex")

    if hasattr(_render, "_kernels_for"):      # the kernels come from _kernels_for (shaders exist)
        _original = _render._kernels_for
        _render._kernels_for = lambda obj, mode: _TimedKernels(_original(obj, mode))
    else:                                     # a tree before shaders: module-level kernels
        _raster.fill_triangles = _timed(_raster.fill_triangles, "raster")
        _vertex.shade_vertices = _timed(_vertex.shade_vertices, "vertex")
''')


def _install_kernel_timer() -> dict:
    namespace: dict = {}
    exec(KERNEL_TIMER, namespace)
    return namespace["KERNEL_CPU"]


def _quartiles(values):
    values = sorted(values)
    if len(values) < 4:
        return values[0], statistics.median(values), values[-1]
    q = statistics.quantiles(values, n=4)
    return q[0], q[1], q[2]


def _sphere_scene(size):
    import rasterkern as rk
    from rasterkern import primitives
    t = primitives.icosphere(subdivisions=6)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    cam = rk.Camera(eye=(0.0, 0.0, 3.2), target=(0.0, 0.0, 0.0), fov_y=40.0, width=size,
                    height=size, near=1.0, far=10.0)
    lights = [rk.PointLight((2.0, 3.0, 4.0), (1.0, 0.9, 0.8)),
              rk.DirectionalLight((-0.5, -1.0, -0.3), (0.2, 0.3, 0.4))]
    return mesh, cam, lights


def _material(**kw):
    import rasterkern as rk
    return rk.Material(ka=0.15, kd=0.55, ks=0.3, shininess=40.0, color=(0.9, 0.6, 0.4), **kw)


# ------------------------------------------------------------------------------ 1. per pixel
def per_pixel(size: int, rounds: int, module_dir: Path) -> dict:
    import rasterkern as rk
    sys.path.insert(0, str(module_dir))
    import shader_costs_rim
    kernel_cpu = _install_kernel_timer()
    mesh, cam, lights = _sphere_scene(size)
    variants = {
        "built-in mode": dict(),
        'shader="phong"': dict(shader="phong"),
        "user rim shader": dict(shader=shader_costs_rim.rim),
        "same, plain numba.njit": dict(shader=shader_costs_rim.rim_called),
        'shader="toon"': dict(shader="toon"),
        'shader="normals"': dict(shader="normals"),
    }
    material = _material(shader_params=(0.3, 0.5, 1.0))
    renderer = rk.Renderer(size, size)
    out = {}
    for shading, stage, unit in (("phong", "raster", "pixel"), ("gouraud", "vertex", "vertex")):
        cpu = {name: [] for name in variants}
        wall = {name: [] for name in variants}
        frame_wall = {name: [] for name in variants}
        frame_cpu = {name: [] for name in variants}
        for kw in variants.values():   # compile or load every variant before timing
            renderer.render(mesh, cam, lights=lights, material=material, shading=shading, threads=1, **kw)
        count = None
        for r in range(rounds):
            names = list(variants)
            names = names[r % len(names):] + names[:r % len(names)]   # rotate the order
            for name in names:
                kernel_cpu[stage] = 0.0
                c0 = time.process_time()
                t0 = time.perf_counter()
                frame = renderer.render(mesh, cam, lights=lights, material=material,
                                        shading=shading, threads=1, **variants[name])
                frame_wall[name].append(time.perf_counter() - t0)
                frame_cpu[name].append(time.process_time() - c0)
                cpu[name].append(kernel_cpu[stage])
                wall[name].append(frame.info["timings"][stage])
                if count is None:
                    count = int(frame.mask.sum()) if unit == "pixel" else len(mesh.vertices)
        base = statistics.median(cpu["built-in mode"])
        rows = []
        for name in variants:
            q1, med, q3 = _quartiles(cpu[name])
            rows.append({"variant": name, "cpu_ns": med / count * 1e9, "q1": q1 / count * 1e9,
                         "q3": q3 / count * 1e9, "ratio": med / base,
                         "wall_ns": statistics.median(wall[name]) / count * 1e9,
                         "frame_ms": statistics.median(frame_wall[name]) * 1e3,
                         "frame_cpu_ms": statistics.median(frame_cpu[name]) * 1e3})
        out[shading] = {"stage": stage, "unit": unit, "count": count, "rows": rows}
    return out


# ------------------------------------------------------------------------- 2. compile / load
CHILD_COMPILE = textwrap.dedent('''
    import json, sys, time
    t0 = time.perf_counter()
    import rasterkern as rk
    from rasterkern import primitives
    from rasterkern.shader_kernels import kernels_for
    t1 = time.perf_counter()
    t = primitives.icosphere(subdivisions=2)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    cam = rk.Camera(eye=(0.0, 0.0, 3.0), width=64, height=64)
    rk.render(mesh, cam, shading="phong")
    rk.render(mesh, cam, shading="gouraud")
    t2 = time.perf_counter()
    sys.path.insert(0, sys.argv[1])
    import shader_costs_rim
    t3 = time.perf_counter()
    rk.render(mesh, cam, shading="phong", shader=shader_costs_rim.rim)
    t4 = time.perf_counter()
    rk.render(mesh, cam, shading="gouraud", shader=shader_costs_rim.rim)
    t5 = time.perf_counter()
    k = kernels_for(shader_costs_rim.rim)
    stats = {kind: {"hits": sum(d.stats.cache_hits.values()), "misses": sum(d.stats.cache_misses.values())}
             for kind, d in (("raster", k.raster_kernel), ("vertex", k.vertex_kernel))}
    print(json.dumps({"import": t1 - t0, "builtin_first_frames": t2 - t1, "shader_import": t3 - t2,
                      "phong_first": t4 - t3, "gouraud_first": t5 - t4, "stats": stats}))
''')


def compile_and_load(repeats: int) -> dict:
    runs = []
    for i in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            # a new source every time (the kernels' key covers the whole file): a never-seen shader
            (tmp / "shader_costs_rim.py").write_text(f"# run {i} {time.time_ns()}\n" + RIM_SOURCE)
            (tmp / "child.py").write_text(CHILD_COMPILE)
            env = dict(os.environ, RASTERKERN_CACHE_DIR=str(tmp / "cache"))
            pair = []
            for _ in range(2):   # cold, then a second process with the same cache folder
                proc = subprocess.run([sys.executable, str(tmp / "child.py"), str(tmp)], env=env,
                                      capture_output=True, text=True, check=True)
                pair.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            files = list((tmp / "cache" / "shaders" / "__pycache__").glob("*.nb[ic]"))
            size = sum(f.stat().st_size for f in files)
            runs.append({"cold": pair[0], "warm": pair[1], "cache_files": len(files), "cache_bytes": size})
    return {"runs": runs}


# ----------------------------------------------------------------------------- 3. baseline
CHILD_BUILTIN = KERNEL_TIMER + textwrap.dedent('''
    import json, statistics, sys
    import rasterkern as rk
    from rasterkern import primitives
    size, reps = int(sys.argv[1]), int(sys.argv[2])
    t = primitives.icosphere(subdivisions=6)
    mesh = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    cam = rk.Camera(eye=(0.0, 0.0, 3.2), target=(0.0, 0.0, 0.0), fov_y=40.0, width=size, height=size,
                    near=1.0, far=10.0)
    lights = [rk.PointLight((2.0, 3.0, 4.0), (1.0, 0.9, 0.8)),
              rk.DirectionalLight((-0.5, -1.0, -0.3), (0.2, 0.3, 0.4))]
    mat = rk.Material(ka=0.15, kd=0.55, ks=0.3, shininess=40.0, color=(0.9, 0.6, 0.4))
    r = rk.Renderer(size, size)
    out = {"file": rk.__file__}
    for shading, stage in (("phong", "raster"), ("gouraud", "vertex")):
        r.render(mesh, cam, lights=lights, material=mat, shading=shading, threads=1)
        kernel, frame = [], []
        for _ in range(reps):
            KERNEL_CPU[stage] = 0.0
            c = time.process_time()
            f = r.render(mesh, cam, lights=lights, material=mat, shading=shading, threads=1)
            frame.append(time.process_time() - c)
            kernel.append(KERNEL_CPU[stage])
        out[shading] = statistics.median(kernel)
        out[shading + "_frame"] = statistics.median(frame)
        out[shading + "_count"] = int(f.mask.sum()) if stage == "raster" else len(mesh.vertices)
    print(json.dumps(out))
''')


def copy_tree(src: Path, dest: Path) -> Path:
    """A copy of ``src``/rasterkern in ``dest`` (without caches)."""
    import shutil
    shutil.copytree(src / "rasterkern", dest / "rasterkern",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    return dest


def compare_trees(trees: dict, size: int, rounds: int) -> dict:
    """Built-in Phong and Gouraud in each tree (name -> a folder holding rasterkern/), one process
    per tree and round, the trees taking turns; ratios against the first tree."""
    results = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        child = Path(tmp) / "child.py"
        child.write_text(CHILD_BUILTIN)
        for r in range(rounds + 1):          # round 0 compiles/loads each tree's kernels
            order = list(trees)
            order = order[r % len(order):] + order[:r % len(order)]
            for name in order:
                env = dict(os.environ, PYTHONPATH=str(trees[name]), NUMBA_NUM_THREADS="1")
                proc = subprocess.run([sys.executable, str(child), str(size), "5"], env=env, cwd=tmp,
                                      capture_output=True, text=True, check=True)
                res = json.loads(proc.stdout.strip().splitlines()[-1])
                if not res["file"].startswith(str(Path(trees[name]).resolve())):
                    raise RuntimeError(f"{name}: imported {res['file']}, not the tree in {trees[name]}")
                if r:
                    results[name].append(res)
    first = next(iter(trees))
    out = {}
    for shading, unit in (("phong", "pixel"), ("gouraud", "vertex")):
        rows = {}
        for name, runs in results.items():
            count = runs[0][shading + "_count"]
            rows[name] = {"kernel_ns": statistics.median(x[shading] for x in runs) / count * 1e9,
                          "frame_ms": statistics.median(x[shading + "_frame"] for x in runs) * 1e3,
                          "all_ns": [x[shading] / count * 1e9 for x in runs]}
        for name in rows:
            rows[name]["ratio"] = rows[name]["kernel_ns"] / rows[first]["kernel_ns"]
            rows[name]["frame_ratio"] = rows[name]["frame_ms"] / rows[first]["frame_ms"]
        out[shading] = {"unit": unit, "rows": rows}
    return out


# --------------------------------------------------------------------------------- report
def report(res: dict) -> str:
    lines = [f"rasterkern shader costs, {res['size']}x{res['size']}, 1 kernel thread, "
             f"{res['rounds']} interleaved rounds; load average {res['load_start']} at start, "
             f"{res['load_end']} at end, {os.cpu_count()} CPUs", ""]
    for shading, block in res.get("per_pixel", {}).items():
        unit = block["unit"]
        kernel = "fill_triangles" if unit == "pixel" else "shade_vertices"
        lines += [f"{shading.capitalize()} — CPU time of the {kernel} kernel per {unit} "
                  f"({block['count']} {'pixels covered' if unit == 'pixel' else 'vertices'}), medians [quartiles]; wall-clock {block['stage']} "
                  "stage and whole frame for reference:", "",
                  f"| variant | CPU ns per {unit} | vs built-in | wall ns per {unit} | frame ms wall (CPU) |",
                  "|---|---|---|---|---|"]
        for row in block["rows"]:
            lines.append(f"| {row['variant']} | {row['cpu_ns']:.2f} [{row['q1']:.2f}–{row['q3']:.2f}] | "
                         f"{row['ratio']:.3f} | {row['wall_ns']:.2f} | {row['frame_ms']:.1f} "
                         f"({row['frame_cpu_ms']:.1f}) |")
        lines.append("")
    runs = res["compile"]["runs"] if "compile" in res else []
    if runs:
        med = lambda key, which: statistics.median(r[which][key] for r in runs)  # noqa: E731
        lines += [f"New shader (user rim shader, fresh cache folder, {len(runs)} runs, medians):", "",
                  "| | first process (compiles) | second process (loads) |", "|---|---|---|",
                  f"| import rasterkern | {med('import', 'cold'):.2f} s | {med('import', 'warm'):.2f} s |",
                  f"| first Phong frame with the shader (raster kernel) | {med('phong_first', 'cold'):.2f} s | "
                  f"{med('phong_first', 'warm'):.2f} s |",
                  f"| first Gouraud frame with the shader (vertex kernel) | {med('gouraud_first', 'cold'):.2f} s | "
                  f"{med('gouraud_first', 'warm'):.2f} s |"]
        cold = runs[0]["cold"]["stats"]
        warm = runs[0]["warm"]["stats"]
        lines += ["", f"Numba dispatcher stats, first process: {cold}; second process: {warm}. "
                  f"Disk cache per shader: {runs[0]['cache_files']} files, "
                  f"{runs[0]['cache_bytes'] / 1e6:.2f} MB.", ""]
    if res.get("trees"):
        lines += [f"Built-in modes in other trees ({res['tree_rounds']} rounds of one process per tree, "
                  "taking turns; medians of CPU time; ratios against the first):", ""]
        for name, path in res["tree_paths"].items():
            lines.append(f"- {name}: {path}")
        lines += ["", "| mode | tree | kernel ns | ratio | frame ms | ratio |", "|---|---|---|---|---|---|"]
        for shading, block in res["trees"].items():
            for name, row in block["rows"].items():
                lines.append(f"| {shading} (per {block['unit']}) | {name} | {row['kernel_ns']:.2f} | "
                             f"{row['ratio']:.3f} | {row['frame_ms']:.1f} | {row['frame_ratio']:.3f} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    from rasterkern.cli_render import parts_of, positive_int, square_side
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=square_side, default=1024)
    ap.add_argument("--rounds", type=positive_int, default=15)
    ap.add_argument("--compile-repeats", type=positive_int, default=3)
    ap.add_argument("--baseline", type=Path, action="append", default=[],
                    help="also compare with this rasterkern tree (a folder holding rasterkern/); repeatable")
    ap.add_argument("--tree-rounds", type=positive_int, default=6)
    ap.add_argument("--skip", type=parts_of("per-pixel", "compile"), default=set(),
                    help="comma-separated parts to skip: per-pixel, compile")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    res = {"size": args.size, "rounds": args.rounds, "load_start": [round(x, 2) for x in os.getloadavg()]}
    skip = args.skip
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if "per-pixel" not in skip:
            (tmp / "shader_costs_rim.py").write_text(RIM_SOURCE)
            res["per_pixel"] = per_pixel(args.size, args.rounds, tmp)
        if "compile" not in skip:
            res["compile"] = compile_and_load(args.compile_repeats)
        if args.baseline:
            trees = {"this tree": copy_tree(REPO, tmp / "this")}
            for i, path in enumerate(args.baseline):
                trees[f"baseline {i + 1}"] = path.resolve()
            res["tree_rounds"] = args.tree_rounds
            res["tree_paths"] = {name: ("a copy of this repository's rasterkern/"
                                        if name == "this tree" else str(path))
                                 for name, path in trees.items()}
            res["trees"] = compare_trees(trees, args.size, args.tree_rounds)
    res["load_end"] = [round(x, 2) for x in os.getloadavg()]
    text = report(res)
    print(text)
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
