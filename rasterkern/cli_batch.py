"""``rasterkern batch JOB.toml -o OUTDIR``: render the frames of a job file (see rasterkern.batch)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from .cli_render import parse_size, positive_int


def add_arguments(p) -> None:
    p.add_argument("job", help="TOML job file: inputs x cameras x overrides")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR",
                   help="output folder for the frames and manifest.jsonl (created if missing)")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="worker processes on this machine (default 1: render in this process); "
                        "with --dask local, the number of LocalCluster workers (default: one per core)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="render on a dask.distributed cluster: a scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--threads", type=positive_int, metavar="N",
                   help="kernel threads per worker (default: cores / workers)")
    p.add_argument("--size", type=parse_size, metavar="WxH", help="render every frame at this size")
    p.add_argument("--force", action="store_true", help="render every frame again, complete or not")
    p.add_argument("--dry-run", action="store_true",
                   help="list the frames and whether each is complete; render nothing")
    p.add_argument("--gif", action="store_true", help="assemble each animation into a GIF")
    p.add_argument("--mp4", action="store_true", help="assemble each animation into an MP4 (needs imageio-ffmpeg)")
    p.add_argument("--fps", type=float, metavar="FPS", help="frames per second of GIF/MP4 (default: the job's, or 24)")
    p.add_argument("--contact-sheet", action="store_true",
                   help="write a labelled grid of the frames (one per input and camera by default)")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress output: only failures and the summary")


def run(args) -> int:
    from . import batch
    if args.fps is not None and not (math.isfinite(args.fps) and args.fps > 0):
        raise batch.BatchError(f"--fps must be > 0, got {args.fps}")
    job = batch.load_job(args.job)
    if args.size:
        job = job.with_size(*args.size)
    if args.dry_run:
        outdir = Path(args.output)
        batch.check_outputs(job, outdir, gif=args.gif, mp4=args.mp4, contact_sheet=args.contact_sheet)
        manifest = batch.Manifest(outdir / batch.MANIFEST)
        complete = 0
        for spec in job.specs:
            done = not args.force and manifest.complete(spec, outdir)
            complete += done
            print(f"{'complete' if done else 'todo    '}  {spec.id}")
        print(f"{len(job.specs)} frames: {complete} complete, {len(job.specs) - complete} to render")
        return 0
    summary = batch.run(job, args.output, workers=args.workers, dask=args.dask, threads=args.threads,
                        force=args.force, progress="quiet" if args.quiet else "auto", gif=args.gif,
                        mp4=args.mp4, fps=args.fps, contact_sheet=args.contact_sheet)
    if args.quiet and summary.ok:  # (-q: the failures and the summary; run prints a failed one)
        print(summary.text(), file=sys.stderr)
    if summary.interrupted is not None:
        return 128 + int(summary.interrupted)
    return 1 if summary.failed else 0
