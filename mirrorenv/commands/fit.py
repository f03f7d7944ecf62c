"""``mirrorenv fit SCENE.xml --refs a.exr b.exr ... -o OUT.exr``: recover an environment
map from images of a known mirror or glass object (:mod:`mirrorenv.fitting`).

The scene holds the object and one sensor per reference image, in the same order, then
one per held-out view (``--val-refs``). Outputs: the map as an RGBA EXR in the form's
on-disk layout whose alpha marks the observed texels (RGB is 0 where A is 0), the
footprint map ``OUT_footprint.exr`` (pixels per texel) and a loss plot
``OUT_loss.png``. Every input is validated before the first iteration; on an error
or an interruption nothing is written but the checkpoint. The options are those of
:class:`mirrorenv.fitting.FitConfig`.
"""

from __future__ import annotations

from pathlib import Path

from .. import fitting
from ..fitting.config import add_arguments as add_config
from ..io.images import check_writable
from ..rendering.registry import set_variant
from ..runtime.errors import MirrorenvError
from ..runtime.resources import check_render
from .options import add_output, add_quiet, add_scene_options, apply_threads, parse_defines

NAME = "fit"
ORDER = 30
HELP = "fit an environment map to reference images of a mirror/glass object"


def add_arguments(p) -> None:
    p.add_argument("scene", help="Mitsuba XML scene: the known object and one sensor per view")
    p.add_argument("--refs", nargs="+", required=True, metavar="IMAGE",
                   help="reference images, one per sensor, in sensor order (EXR linear; "
                        "PNG/JPEG see --response; an alpha channel weights the pixels)")
    p.add_argument("--mask", nargs="+", default=None, metavar="IMAGE",
                   help="per-view weight images (first channel; 0 drops a pixel), one per "
                        "reference")
    p.add_argument("--val-refs", nargs="+", default=None, metavar="IMAGE",
                   help="held-out views for the last sensors: their re-render error is "
                        "reported per checkpoint and at the end")
    add_output(p, "recovered map, .exr (RGBA; A = observed)")
    p.add_argument("--plot", default=None, metavar="FILE.png",
                   help="loss-curve plot (default: OUT_loss.png next to the output)")
    add_config(p)
    add_scene_options(p)
    add_quiet(p)


def run(args) -> int:

    # Outputs first (cheap), then everything the fit needs, before the first render.
    out = check_writable(args.output, "-o")
    if out.suffix.lower() != ".exr":
        raise MirrorenvError(f"-o '{out}': the recovered map is written as .exr (RGBA, "
                             "A = observed)")
    plot = Path(args.plot) if args.plot else out.with_name(out.stem + "_loss.png")
    check_writable(plot, "--plot")
    if plot.suffix.lower() != ".png":
        raise MirrorenvError(f"--plot '{plot}': must be a .png file")
    if plot.resolve() == out.resolve():
        raise MirrorenvError(f"--plot '{plot}': same file as -o")
    foot = out.with_name(out.stem + "_footprint.exr")
    check_writable(foot, "footprint map")
    config = fitting.config.from_args(args)
    defines = parse_defines(args.defines)
    set_variant(args.variant)
    apply_threads(args.threads)
    problem = fitting.FitProblem(args.scene, args.refs, config, masks=args.mask,
                                 val_references=args.val_refs, defines=defines)
    for sensor in problem.scene.sensors():
        w, h = (int(x) for x in sensor.film().crop_size())
        check_render(w, h, config.spp, 1, what="fit view")
    result = fitting.run(problem, progress=not args.quiet)
    result.save(out)
    result.save_footprint(foot)
    result.save_loss_plot(plot)
    if not args.quiet:
        print(result.summary())
        print(f"-> {out} (A = observed), {foot}, {plot}"
              + (f", checkpoint {config.checkpoint}" if config.checkpoint else ""))
    return 0
