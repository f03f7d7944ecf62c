"""``mirrorenv batch JOB.toml``: render the product scenes x views x environments x
parameters of a job file on Dask (a local cluster, or ``--scheduler tcp://host:port``).
See :mod:`mirrorenv.batch` and :mod:`mirrorenv.batch.job` for the job's keys."""

from __future__ import annotations

import sys

from ..batch.job import IMAGE_FORMATS
from ..batch import run as run_job
from ..batch.run import check_timeout
from ..runtime.errors import MirrorenvError
from .options import (add_display_options, add_output, add_quiet, add_threads,
                      check_display_flags)

NAME = "batch"
ORDER = 60
HELP = "render a job (scenes x views x environments x parameters) on Dask"


def add_arguments(p) -> None:
    p.add_argument("job", help="job file (TOML), e.g. scenes/jobs/example.toml")
    add_output(p, "output folder (default: the job's 'output', else ./<job name>)",
               required=False)
    p.add_argument("--format", choices=("images", "nerf"), default=None,
                   help="images (default) or a NeRF/Blender dataset (transforms_*.json)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: start a local cluster)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for --scheduler to answer (default 10)")
    p.add_argument("--workers", type=int, default=None,
                   help="local cluster: worker processes (default: 2 on 2+ cores)")
    p.add_argument("--image-format", choices=IMAGE_FORMATS, default=None,
                   help="format of the images (default: the job's image_format, else exr; "
                        "png for --format nerf)")
    add_display_options(p, "png/jpg images")
    p.set_defaults(exposure=None, tonemap=None)     # unset: the job's keys, else 0 and clip
    add_threads(p, "Dr.Jit threads per worker (default: cores / workers locally)")
    add_quiet(p)


def run(args) -> int:
    # The flags in the command's words first; the library checks its parameters again.
    check_timeout(args.timeout, "--timeout")
    for flag, value in (("--workers", args.workers), ("--threads", args.threads)):
        if value is not None and value < 1:
            raise MirrorenvError(f"{flag}: must be at least 1, got {value}")
    if args.exposure is not None or args.tonemap is not None:      # the flags' range
        check_display_flags("image.png", 0.0 if args.exposure is None else args.exposure,
                            args.tonemap or "clip")
    if args.scheduler is not None and args.workers is not None:
        raise MirrorenvError("--workers: applies to the local cluster only, not with --scheduler")
    res = run_job(args.job, output=args.output, scheduler=args.scheduler, workers=args.workers,
                  threads=args.threads, format=args.format, progress=not args.quiet,
                  connect_timeout=args.timeout, image_format=args.image_format,
                  exposure=args.exposure, tonemap=args.tonemap)
    if not args.quiet:
        print(f"{res.rendered} rendered, {res.skipped} already done, {len(res.failed)} failed "
              f"of {res.total} in {res.seconds:.1f} s -> {res.output} (manifest {res.manifest.name})")
    for task_id, reason in res.failed:
        print(f"mirrorenv batch: failed: {task_id}: {reason}", file=sys.stderr)
    return 1 if res.failed else 0
