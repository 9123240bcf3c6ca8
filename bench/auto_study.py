"""shading="auto" measured: its error against Phong, its place on the accuracy chart's Pareto
front, and its time against Phong's.

    python bench/auto_study.py [--quick] [--size 512] [--rounds 7] [--tau T] [--json OUT]
                               [--skip analytic,meshes]

1. The accuracy chart's analytic surfaces (rasterkern.accuracy: sphere, icosphere levels 1-6;
   torus, 18x6 .. 288x96 segments; the study's lights and material at n = 8, 32, 128, 1024):
   flat, Gouraud, Phong and auto are timed together in interleaved rounds
   (accuracy.run_study, one reused Renderer, render only) and compared with the ray-cast true
   surface (PSNR); auto is on the Pareto front of its (surface, n) group when no other point is
   both faster and more accurate. Separately, auto against Phong on the same mesh: the 99.9th
   percentile and the largest per-pixel error (largest channel), the share of pixels above tau,
   and the share of covered pixels each algorithm shaded.
2. Real meshes from the shared folder (Stanford bunny, Utah teapot, Fandisk), each glossy (the
   study's material, n = 32) and matte (ks = 0), lit by the default lights and framed by the
   default camera; and the built-in scene (Spot glossy on a matte floor): all objects auto,
   all Phong, all Gouraud, all flat, and the scene as shipped (Spot Phong, floor Gouraud — the
   mix chosen by hand). Timed interleaved; errors against all-Phong; the front is over
   (time, 99.9th-percentile error against Phong).

Times are medians of the rounds (wall clock, 2 kernel threads unless NUMBA_NUM_THREADS says
otherwise). The machine's load average is printed before and after: on a shared machine the
numbers are only as quiet as the machine was.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MESH_DIR = REPO.parent / "shared" / "meshes"

ALGORITHMS = ("flat", "gouraud", "phong", "auto")


def _load() -> str:
    try:
        return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        return "n/a"


def pixel_errors(frame, reference, tau):
    """Per-pixel largest-channel |frame − reference| over the pixels both cover: 99.9th
    percentile, maximum, share above tau."""
    both = frame.mask & reference.mask
    d = np.abs(frame.color.astype(np.float64) - reference.color).max(axis=2)[both]
    if d.size == 0:
        return dict(p999=math.nan, max=math.nan, over_tau=math.nan)
    return dict(p999=float(np.percentile(d, 99.9)), max=float(d.max()),
                over_tau=float(np.mean(d > tau)))


def choice_shares(frame, choice):
    """Share of covered pixels shaded flat / Gouraud / Phong."""
    from rasterkern import auto
    ids = frame.face_id[frame.mask]
    c = choice[ids]
    n = max(len(c), 1)
    return {name: float(np.count_nonzero(c == k)) / n
            for name, k in (("flat", auto.CHOSE_FLAT), ("gouraud", auto.CHOSE_GOURAUD),
                            ("phong", auto.CHOSE_PHONG))}


# ------------------------------------------------------------------------ analytic surfaces
def analytic_part(args, out):
    import rasterkern as rk
    from rasterkern import accuracy as acc
    from rasterkern import auto

    levels = {"sphere": list(range(0, 3 if args.quick else 6)),
              "torus": list(range(0, 3 if args.quick else 5))}
    shininess = (8.0, 32.0) if args.quick else (8.0, 32.0, 128.0, 1024.0)
    rows = []
    cache = acc.AnalyticCache()
    for surface, lv in levels.items():
        t0 = time.perf_counter()
        algs = ["flat", "gouraud", "phong",
                acc.Algorithm("auto", "auto", options=(("tau", args.tau),))]
        pts = acc.run_study([surface], algorithms=algs, shininess=shininess,
                            sizes=[args.size], levels=lv, repeats=args.rounds, cache=cache,
                            progress=lambda s: print("  " + s, file=sys.stderr))
        print(f"  {surface}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        by = {(p.level, p.shininess, p.algorithm): p for p in pts}
        case = acc.SURFACES[surface]
        renderer = rk.Renderer(args.size, args.size)
        for level in lv:
            mesh = acc._mesh(case, level)
            for n in shininess:
                scene = acc.ALGORITHMS["auto"].scene(mesh, acc.material(n),
                                                     case.camera(args.size, args.size),
                                                     acc.lights(), acc.AMBIENT)
                fa = renderer.render(scene, tau=args.tau).copy()
                fp = renderer.render(scene, shading="phong").copy()
                choice = auto.classify(scene, tau=args.tau)
                pa, pp = by[level, n, "auto"], by[level, n, "phong"]
                row = dict(case=f"{surface} {case.labels[level]}", triangles=pa.triangles, n=n,
                           auto_ms=pa.time_ms, phong_ms=pp.time_ms,
                           gouraud_ms=by[level, n, "gouraud"].time_ms,
                           ratio=pa.time_ms / pp.time_ms, auto_psnr=pa.psnr, phong_psnr=pp.psnr,
                           on_front=pa.on_front, **pixel_errors(fa, fp, args.tau),
                           counts={k: fa.info["auto"][k] for k in ("flat", "gouraud", "phong")},
                           shares=choice_shares(fa, choice))
                rows.append(row)
        out.setdefault("analytic_points", []).extend(
            {k: getattr(p, k) for k in ("surface", "tessellation", "triangles", "algorithm",
                                        "shininess", "time_ms", "psnr", "on_front")} for p in pts)
    out["analytic"] = rows
    print(f"\nAnalytic surfaces, {args.size}x{args.size}, tau = {args.tau * 255:.2g}/255 "
          f"(errors in 1/255 units; times ms; P%: share of pixels shaded Phong)")
    print(f"{'case':<16} {'tris':>7} {'n':>5} | {'p99.9':>6} {'max':>6} {'>tau':>6} | "
          f"{'auto':>7} {'phong':>7} {'gour.':>7} {'ratio':>5} | {'P%':>4} | "
          f"{'PSNR auto':>9} {'phong':>6} | front")
    for r in rows:
        print(f"{r['case']:<16} {r['triangles']:>7} {r['n']:>5g} | {r['p999'] * 255:6.3f} "
              f"{r['max'] * 255:6.3f} {r['over_tau']:6.1%} | {r['auto_ms']:7.2f} "
              f"{r['phong_ms']:7.2f} {r['gouraud_ms']:7.2f} {r['ratio']:5.2f} | "
              f"{r['shares']['phong']:4.0%} | {r['auto_psnr']:9.2f} {r['phong_psnr']:6.2f} | "
              f"{'yes' if r['on_front'] else 'no'}")


# ---------------------------------------------------------------------------- real meshes
def _mesh_scenes(size):
    import trimesh

    import rasterkern as rk
    from rasterkern import accuracy as acc
    from rasterkern.scene import camera_for, default_lights_for

    out = {}
    glossy = acc.material(32.0)
    matte = rk.Material(ka=glossy.ka, kd=glossy.kd, ks=0.0, color=glossy.color)
    for name in ("stanford-bunny", "teapot", "fandisk"):
        path = MESH_DIR / f"{name}.obj"
        if not path.is_file():
            print(f"  {path.name} not found in {MESH_DIR}: skipped", file=sys.stderr)
            continue
        mesh = rk.as_mesh(trimesh.load(str(path), process=False))
        cam = camera_for(mesh.bounds, size, size)
        lights = default_lights_for(mesh.bounds)
        for label, mat in (("glossy", glossy), ("matte", matte)):
            out[f"{name} {label}"] = {
                alg: rk.Scene(objects=[rk.SceneObject(mesh, mat, alg)], lights=lights,
                              ambient=1.0, camera=cam) for alg in ALGORITHMS}
    base = rk.load_scene(REPO / "rasterkern" / "data" / "default.toml")
    w = size
    h = int(round(size * base.camera.height / base.camera.width))
    cam = base.camera.with_size(w, h)

    def variant(shadings):
        return rk.Scene(objects=[rk.SceneObject(o.mesh, o.material, s, o.transform, o.name)
                                 for o, s in zip(base.objects, shadings)],
                        lights=base.lights, ambient=base.ambient, camera=cam,
                        background=base.background)

    n_obj = len(base.objects)
    scenes = {alg: variant([alg] * n_obj) for alg in ALGORITHMS}
    scenes["as shipped"] = variant([o.shading for o in base.objects])
    out["default scene"] = scenes
    return out


def mesh_part(args, out):
    import rasterkern as rk
    from rasterkern import accuracy as acc
    from rasterkern import auto

    rows = []
    for case, scenes in _mesh_scenes(args.size).items():
        cam = scenes["phong"].camera
        renderer = rk.Renderer(cam.width, cam.height)
        names = list(scenes)
        timings = acc.time_interleaved([lambda s=scenes[k]: renderer.render(s, tau=args.tau)
                                        for k in names], rounds=args.rounds, min_time=0.02)
        ms = {k: float(np.median(t.wall)) * 1e3 for k, t in zip(names, timings)}
        ref = renderer.render(scenes["phong"]).copy()
        errs = {}
        for k in names:
            f = renderer.render(scenes[k], tau=args.tau).copy()
            errs[k] = pixel_errors(f, ref, args.tau)
            if k == "auto":
                fa = f
        choice = auto.classify(scenes["auto"], tau=args.tau)
        # Pareto front over (time, p99.9 error against Phong): nobody both faster and closer
        front = [k for k in names
                 if not any(ms[j] <= ms[k] and errs[j]["p999"] <= errs[k]["p999"]
                            and (ms[j] < ms[k] or errs[j]["p999"] < errs[k]["p999"])
                            for j in names if j != k)]
        row = dict(case=case, faces=sum(len(o.mesh.faces) for o in scenes["auto"].objects),
                   ms=ms, errors=errs, front=front,
                   counts={k: fa.info["auto"][k] for k in ("flat", "gouraud", "phong")},
                   shares=choice_shares(fa, choice), ratio=ms["auto"] / ms["phong"])
        rows.append(row)
        print(f"  {case}: auto {ms['auto']:.2f} ms, phong {ms['phong']:.2f} ms", file=sys.stderr)
    out["meshes"] = rows
    print(f"\nReal meshes, {args.size} px wide, tau = {args.tau * 255:.2g}/255 (errors against "
          f"Phong in 1/255 units; times ms)")
    print(f"{'case':<22} {'faces':>6} | {'auto p99.9':>10} {'max':>6} {'>tau':>6} | "
          f"{'flat':>6} {'gour.':>6} {'phong':>6} {'auto':>6} {'ratio':>5} | "
          f"{'pixels F/G/P':>14} | front")
    for r in rows:
        e, ms, s = r["errors"]["auto"], r["ms"], r["shares"]
        extra = f" (as shipped {ms['as shipped']:.2f} ms, p99.9 " \
                f"{r['errors']['as shipped']['p999'] * 255:.2f})" if "as shipped" in ms else ""
        print(f"{r['case']:<22} {r['faces']:>6} | {e['p999'] * 255:10.3f} {e['max'] * 255:6.3f} "
              f"{e['over_tau']:6.1%} | {ms['flat']:6.2f} {ms['gouraud']:6.2f} {ms['phong']:6.2f} "
              f"{ms['auto']:6.2f} {r['ratio']:5.2f} | {s['flat']:4.0%}/{s['gouraud']:4.0%}/"
              f"{s['phong']:4.0%} | {','.join(r['front'])}{extra}")
        others = {k: round(v["p999"] * 255, 2) for k, v in r["errors"].items() if k != "auto"}
        print(f"{'':<22}   p99.9 of the others: {others}")


def main(argv=None) -> int:
    from rasterkern.cli_render import parts_of, positive_float, positive_int, square_side
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer levels and exponents")
    p.add_argument("--size", type=square_side, default=512, help="image side (default 512)")
    p.add_argument("--rounds", type=positive_int, default=7, help="timing rounds (default 7)")
    p.add_argument("--tau", type=positive_float, default=0.5 / 255.0)
    p.add_argument("--skip", type=parts_of("analytic", "meshes"), default=set(),
                   help="comma-separated: analytic, meshes")
    p.add_argument("--json", type=Path, help="write every number here")
    args = p.parse_args(argv)
    skip = args.skip
    import numba

    import rasterkern as rk  # noqa: F401  (compiles or loads the kernels before timing)
    out = {"size": args.size, "rounds": args.rounds, "tau": args.tau,
           "threads": numba.get_num_threads(), "load_before": _load()}
    print(f"load average before: {out['load_before']}; {out['threads']} kernel threads",
          file=sys.stderr)
    if "analytic" not in skip:
        analytic_part(args, out)
    if "meshes" not in skip:
        mesh_part(args, out)
    out["load_after"] = _load()
    print(f"\nload average before {out['load_before']}, after {out['load_after']} "
          f"({os.cpu_count()} cores); {out['threads']} kernel threads")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
