"""Scaling of ``rasterkern batch`` from one worker to several: frames per second of a turntable.

    python bench/batch_scaling.py [--mesh PATH] [--frames 120] [--size 320x240] [--repeat 3]

Each configuration renders the whole turntable (``--force``) in a fresh process, ``--repeat``
times, the configurations taking turns; the table gives the median wall time of the command (start-up, kernel cache loading and
worker start included) and the median steady rate (frames after the first one, over the time
between the first and the last frame's manifest entry). The load average before and after is
printed with the table: on a shared machine the numbers are only as quiet as the machine was.

The default mesh is the Stanford bunny from the shared test meshes when present, else Spot.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BUNNY = REPO.parent / "shared" / "meshes" / "stanford-bunny.obj"
SPOT = REPO / "rasterkern" / "data" / "spot.obj"

CONFIGS = [
    ("1 worker, 1 kernel thread", ["--workers", "1", "--threads", "1"]),
    ("1 worker, all kernel threads", ["--workers", "1"]),
    ("2 workers, 1 kernel thread each", ["--workers", "2", "--threads", "1"]),
]


def _steady_rate(outdir: Path) -> float:
    entries = [json.loads(line) for line in (outdir / "manifest.jsonl").read_text().splitlines() if line]
    times = sorted(datetime.strptime(e["time"], "%Y-%m-%dT%H:%M:%S.%fZ").timestamp() for e in entries)
    return (len(times) - 1) / (times[-1] - times[0]) if times[-1] > times[0] else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", type=Path, default=BUNNY if BUNNY.is_file() else SPOT)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    w, h = (int(x) for x in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        job = Path(tmp) / "turntable.toml"
        job.write_text(f'size = [{w}, {h}]\n[[inputs]]\nmesh = "{args.mesh.resolve().as_posix()}"\n'
                       f'[[cameras]]\nkind = "turntable"\nframes = {args.frames}\n')
        # compile or load the kernels once, so no configuration pays the first compilation
        subprocess.run([sys.executable, "-m", "rasterkern", "warmup"], check=True, capture_output=True)
        load_before = os.getloadavg()
        walls = {name: [] for name, _ in CONFIGS}
        rates = {name: [] for name, _ in CONFIGS}
        for i in range(args.repeat):          # interleaved, so a change of load hits every configuration
            for c, (name, extra) in enumerate(CONFIGS):
                out = Path(tmp) / f"out{c}_{i}"
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "rasterkern", "batch", str(job), "-o", str(out), "-q",
                                "--force", *extra], check=True)
                walls[name].append(time.perf_counter() - t0)
                rates[name].append(_steady_rate(out))
        rows = [(name, statistics.median(walls[name]), statistics.median(rates[name])) for name, _ in CONFIGS]
        load_after = os.getloadavg()
    print(f"{args.frames}-frame turntable of {args.mesh.name} at {w}x{h}, {os.cpu_count()} cores, "
          f"median of {args.repeat}; load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    print()
    print("| configuration | wall time (s) | frames/s (whole run) | steady frames/s | vs 1 worker, 1 thread |")
    print("|---|---:|---:|---:|---:|")
    base = rows[0][2]
    for name, wall, rate in rows:
        print(f"| {name} | {wall:.2f} | {args.frames / wall:.1f} | {rate:.1f} | {rate / base:.2f}x |")


if __name__ == "__main__":
    main()
