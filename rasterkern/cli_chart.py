"""``rasterkern chart``: the speed-against-accuracy study (see :mod:`rasterkern.accuracy`).

Renders every algorithm on every tessellation level of analytic surfaces at several shininess
exponents and image sizes, times each frame and compares it with the ray-cast ideal, then
writes into ``--out``: ``pareto.png`` (n = 32, largest size, one panel per surface),
``pareto_n<n>.png`` per shininess (every size), ``points.csv`` (every point), ``fronts.txt``
(every Pareto front), ``precision.csv`` (float32 against float64), ``interpolation.csv``
(perspective-correct against affine) and ``summary.txt`` (what is printed). ``--from-csv``
redraws the charts of an earlier run's ``points.csv`` without measuring.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time

from .cli_render import nonnegative_int, positive_int

# --quick: a small set for CI and tests (seconds, not minutes)
QUICK = {"surfaces": ("sphere", "torus"), "levels": 4, "shininess": (8.0, 32.0, 128.0),
         "sizes": ((128, 128),), "repeats": 3, "min_time": 0.0, "precision_levels": 3}
FULL = {"repeats": 11, "min_time": 0.01, "precision_levels": 5}


def _float_list(text: str) -> tuple:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None
    if not values or any(not (v >= 0.0 and v < float("inf")) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers >= 0 separated by commas, got {text!r}")
    return values


def _size_list(text: str) -> tuple:
    out = []
    for item in (v.strip() for v in text.split(",")):
        if not item:
            continue
        m = re.fullmatch(r"(\d+)(?:[xX](\d+))?", item)
        if not m:
            raise argparse.ArgumentTypeError(f"sizes look like 256,512 or 640x480; got {item!r}")
        w = int(m.group(1))
        h = int(m.group(2)) if m.group(2) else w
        if not (1 <= w <= 8192 and 1 <= h <= 8192):
            raise argparse.ArgumentTypeError(f"sizes must be 1..8192 pixels a side, got {item!r}")
        out.append((w, h))
    if not out:
        raise argparse.ArgumentTypeError("give at least one size")
    return tuple(out)


def _name_list(text: str) -> tuple:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    if not names:
        raise argparse.ArgumentTypeError("give at least one name")
    return names




def _load() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - not on every platform
        return "unknown"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="accuracy-chart", metavar="DIR",
                   help="output directory (created; default: accuracy-chart)")
    p.add_argument("--quick", action="store_true",
                   help="small set for CI: sphere and torus, 4 levels, n = 8,32,128, 128x128")
    p.add_argument("--surfaces", type=_name_list, metavar="LIST",
                   help="comma-separated: sphere, torus, ellipsoid (default: all)")
    p.add_argument("--shininess", type=_float_list, metavar="LIST",
                   help="comma-separated exponents (default: 1,8,32,128,1024)")
    p.add_argument("--sizes", type=_size_list, metavar="LIST",
                   help="comma-separated image sizes, 256 or 640x480 (default: 256,512,1024)")
    p.add_argument("--algorithms", type=_name_list, metavar="LIST",
                   help="comma-separated (default: flat,gouraud,phong; also auto, gouraud-affine, "
                        "phong-affine)")
    p.add_argument("--levels", type=positive_int, metavar="N",
                   help="only the N coarsest tessellation levels of each surface")
    p.add_argument("--repeats", type=positive_int, metavar="N",
                   help="timing rounds: every point is timed N times or more, interleaved with the "
                        "others (default: 11; the median is charted)")
    p.add_argument("--threads", type=positive_int, metavar="N", help="kernel threads (default: all cores)")
    p.add_argument("--precision-levels", type=nonnegative_int, metavar="N",
                   help="levels for the float32-vs-float64 study (slow float64 reference; default 5, "
                        "0 skips it)")
    p.add_argument("--no-interpolation-study", action="store_true",
                   help="skip the perspective-correct vs affine comparison")
    p.add_argument("--from-csv", metavar="FILE",
                   help="measure nothing: chart, and print the fronts of, the points.csv of an "
                        "earlier run")


def _check_names(names, known, what) -> None:
    bad = [n for n in names if n not in known]
    if bad:
        from .cli import UserError
        raise UserError(f"unknown {what} {', '.join(map(repr, bad))}; expected some of {', '.join(known)}")


def run(args) -> int:
    from .cli import UserError
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UserError("rasterkern chart needs matplotlib: pip install matplotlib") from None
    from . import accuracy as acc

    cfg = dict(FULL)
    cfg.update({"surfaces": tuple(acc.SURFACES), "levels": None, "shininess": acc.SHININESS,
                "sizes": acc.SIZES})
    if args.quick:
        cfg.update(QUICK)
    for key in ("surfaces", "shininess", "sizes", "levels", "repeats", "precision_levels"):
        value = getattr(args, key)
        if value is not None:
            cfg[key] = value
    # (each once, in the order given: "auto,auto" would measure and chart auto twice, and
    # "--sizes 64,64" every point twice)
    for key in ("surfaces", "shininess", "sizes"):
        cfg[key] = tuple(dict.fromkeys(cfg[key]))
    if args.levels is not None and args.precision_levels is None:
        # (--levels narrows the float32 study too, unless its own levels are given)
        cfg["precision_levels"] = min(cfg["precision_levels"], args.levels)
    algorithms = list(dict.fromkeys(args.algorithms or acc.DEFAULT_ALGORITHMS))
    _check_names(cfg["surfaces"], list(acc.SURFACES), "surface")
    _check_names(algorithms, list(acc.ALGORITHMS), "algorithm")
    if args.threads is not None:   # (before anything is measured)
        from .validate import thread_count
        try:
            thread_count(args.threads, "--threads")
        except ValueError as exc:
            raise UserError(str(exc)) from None
    out = args.out
    if os.path.exists(out) and not os.path.isdir(out):
        raise UserError(f"--out {out!r} exists and is not a directory")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out!r}: cannot make the folder: {exc.strerror or exc}") from None
    if args.from_csv and not os.path.isfile(args.from_csv):
        raise UserError(f"--from-csv {args.from_csv!r}: no such file")

    log = []

    def say(text: str = "") -> None:
        print(text)
        log.append(text)

    def progress(text: str) -> None:
        print(f"  {text}", file=sys.stderr, flush=True)

    cache = acc.AnalyticCache()
    if args.from_csv:
        points = acc.read_points(args.from_csv)
        if not points:
            raise UserError(f"{args.from_csv}: no points")
        cfg["surfaces"] = tuple(dict.fromkeys(p.surface for p in points))
        cfg["sizes"] = tuple(dict.fromkeys(p.size for p in points))
        cfg["precision_levels"] = 0
        args.no_interpolation_study = True
        say(f"speed against accuracy: {len(points)} points read from {args.from_csv}")
    else:
        import numba
        threads = args.threads or numba.config.NUMBA_NUM_THREADS
        sizes_txt = ", ".join(f"{w}x{h}" for w, h in cfg["sizes"])
        say(f"speed against accuracy: surfaces {', '.join(cfg['surfaces'])}; algorithms "
            f"{', '.join(algorithms)}; n = {', '.join(f'{n:g}' for n in cfg['shininess'])}; "
            f"sizes {sizes_txt}; {threads} threads, median of >= {cfg['repeats']} interleaved "
            f"renders per point")
        say(f"load average before: {_load()}")
        t0 = time.perf_counter()
        points = acc.run_study(cfg["surfaces"], algorithms=algorithms, shininess=cfg["shininess"],
                               sizes=cfg["sizes"], levels=cfg["levels"], repeats=cfg["repeats"],
                               min_time=cfg["min_time"], threads=args.threads, cache=cache,
                               progress=progress)
        say(f"{len(points)} points in {time.perf_counter() - t0:.0f} s; load average after: {_load()}")
        acc.write_csv(os.path.join(out, "points.csv"), points)  # kept if a side study fails

    ns = sorted({p.shininess for p in points})
    main_n = 32.0 if 32.0 in ns else ns[len(ns) // 2]
    largest = acc.largest_size(cfg["sizes"])
    fronts = acc.pareto_fronts(points)
    front_lines = []
    for (surface, w, h, n), front in fronts.items():
        text = acc.format_front(front, f"Pareto front: {surface}, n = {n:g}, {w}x{h}")
        front_lines.append(text)
        if n == main_n:
            say(text)
    with open(os.path.join(out, "fronts.txt"), "w") as fh:
        fh.write("\n\n".join(front_lines) + "\n")
    say()
    for surface in cfg["surfaces"]:
        say(acc.format_conclusions(acc.conclusions(points, surface, main_n, largest)))

    precision = []
    if cfg["precision_levels"] and any(acc.has_float64_reference(a) for a in algorithms):
        # the float64 reference is slow: its smallest study size, at most 256x256
        psize = min(min(cfg["sizes"], key=lambda s: s[0] * s[1]), (256, 256), key=lambda s: s[0] * s[1])
        t1 = time.perf_counter()
        for surface in cfg["surfaces"]:
            precision += acc.precision_study(surface, levels=cfg["precision_levels"], algorithms=algorithms,
                                             shininess=main_n, size=psize, cache=cache,
                                             threads=args.threads)
        say()
        say(f"float32 (rasterkern) against float64 (numpy reference), same mesh, n = {main_n:g}, "
            f"{psize[0]}x{psize[1]} [{time.perf_counter() - t1:.0f} s]:")
        say(f"  {'surface':<10} {'level':<8} {'algorithm':<15} {'f32 vs f64':>11} {'tess. error':>12} {'margin':>8}")
        for r in precision:
            say(f"  {r.surface:<10} {r.tessellation:<8} {r.algorithm:<15} {r.f32_psnr:8.1f} dB "
                f"{r.tess_psnr:9.1f} dB {r.margin_db:6.1f} dB")
        worst = min(precision, key=lambda r: r.margin_db)
        say(f"  smallest margin: {worst.margin_db:.1f} dB ({worst.surface} {worst.tessellation} "
            f"{worst.algorithm}: float32 error RMSE {worst.f32_rmse:.2g}, tessellation RMSE "
            f"{worst.tess_rmse:.2g})")

    interpolation = []
    if not args.no_interpolation_study:
        for surface in cfg["surfaces"]:
            interpolation += acc.interpolation_study(surface, levels=cfg["levels"], shininess=main_n,
                                                     size=largest, cache=cache, threads=args.threads)
        say()
        say(f"perspective-correct against affine interpolation, n = {main_n:g}, {largest[0]}x{largest[1]}:")
        say(f"  {'surface':<10} {'level':<8} {'shading':<8} {'persp.':>8} {'affine':>8} {'cost':>7} "
            f"{'affine vs persp.':>17}")
        for r in interpolation:
            say(f"  {r.surface:<10} {r.tessellation:<8} {r.shading:<8} {r.perspective_psnr:5.1f} dB "
                f"{r.affine_psnr:5.1f} dB {r.cost_db:4.2f} dB {r.difference_psnr:11.1f} dB")

    written = acc.write_outputs(points, out, main_shininess=main_n, precision=precision,
                                interpolation=interpolation, size=largest)
    with open(os.path.join(out, "summary.txt"), "w") as fh:
        fh.write("\n".join(log) + "\n")
    print(f"wrote {len(written) + 2} files to {out}")
    return 0
