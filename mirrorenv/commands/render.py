"""``mirrorenv render SCENE.xml -o OUT``: render a Mitsuba scene with mirrorenv's plugins.

Follows the conventions of Mitsuba's own ``mitsuba`` command: ``-o`` output file,
``-D name=value`` scene parameters, ``-t`` threads, ``-m`` variant.
"""

from __future__ import annotations

from pathlib import Path
import argparse

import numpy as np

from ..io.images import atomic_output, check_writable, linear_to_srgb, write_image
from ..rendering import renderer
from ..rendering.registry import set_variant
from ..rendering.views import (MAX_VIEWS, sensor_names, sensor_to_world, set_sensor_to_world,
                               turntable_from)
from ..runtime.errors import MirrorenvError
from .options import (add_display_options, add_integrator, add_output, add_quiet,
                      add_scene_options, add_seed, add_spp, apply_threads, check_display_flags,
                      default_output, make_integrator, parse_defines, quiet_mitsuba)

NAME = "render"
ORDER = 10
HELP = "render a Mitsuba XML scene to .exr, .png or .npy"


def add_arguments(p) -> None:
    p.add_argument("scene", help="Mitsuba XML scene file, or a bundled scene by name "
                                 "(`mirrorenv data`: teapot, quiz, ...)")
    add_output(p, "output image: .exr/.pfm (linear float), .png/.jpg (sRGB), .npy (default, "
                  "as Mitsuba's: SCENE.exr next to a scene file, NAME.exr here for a "
                  "bundled scene)", required=False)
    add_spp(p)
    add_seed(p)
    add_scene_options(p)
    add_integrator(p)
    p.add_argument("--sensor", type=_sensor_arg, default=0,
                   help="sensor index (default 0), or 'all': one file per sensor, OUT_<id>")
    p.add_argument("--turntable", type=int, default=None, metavar="N",
                   help="N frames orbiting the target (OUT_000 ...; a .gif output is animated)")
    add_quiet(p)
    add_display_options(p)


def _sensor_arg(text: str):
    if text == "all":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an index or 'all', got '{text}'") from None


def run(args) -> int:
    if args.sensor == "all" or args.turntable is not None:
        return render_views(args)
    # Everything that can be checked before rendering is, so that bad input costs no
    # render time and leaves no output file.
    out = check_writable(args.output or default_output(args.scene), "-o")
    check_display_flags(out, args.exposure, args.tonemap)
    defines = parse_defines(args.defines)
    set_variant(args.variant)
    apply_threads(args.threads)
    if args.quiet:
        quiet_mitsuba()
    integrator = make_integrator(args.integrator)
    stats = []
    image = renderer.render(args.scene, spp=args.spp, seed=args.seed, integrator=integrator,
                       defines=defines, sensor=args.sensor, numpy=True,
                       progress=not args.quiet, stats=stats)
    write_image(out, image, exposure=args.exposure, tonemap=args.tonemap)
    if not args.quiet:
        print(f"{stats[0].summary()} -> {out}")
    return 0


def numbered(path: Path, tag: str) -> Path:
    """``out.png`` -> ``out_<tag>.png``."""
    return path.with_name(f"{path.stem}_{tag}{path.suffix}")


def render_views(args) -> int:
    """``mirrorenv render`` with ``--sensor all`` (one file per sensor, ``OUT_<name>``)
    or ``--turntable N`` (frames ``OUT_000`` ... orbiting the target; an ``.gif`` output
    writes an animated GIF through Pillow instead)."""
    out = Path(args.output or default_output(args.scene))
    gif = out.suffix.lower() == ".gif"
    if gif and not args.turntable:
        raise MirrorenvError(f"-o '{out}': .gif output is for --turntable only")
    if args.turntable is not None and not 1 <= args.turntable <= MAX_VIEWS:
        raise MirrorenvError(f"--turntable: must be a number of frames from 1 to {MAX_VIEWS}, "
                             f"got {args.turntable}")
    if args.turntable and args.sensor == "all":
        raise MirrorenvError("--turntable: orbits one sensor; give --sensor INDEX, not all")
    check_writable(out.with_suffix(".png") if gif else out, "-o")
    defines = parse_defines(args.defines)
    set_variant(args.variant)
    apply_threads(args.threads)
    integrator = make_integrator(args.integrator)
    scene = renderer.load_scene(args.scene, defines)
    sensors = scene.sensors()
    jobs = []                                   # (sensor index, to_world or None, output)
    if args.turntable:
        index = int(args.sensor)
        if not 0 <= index < len(sensors):
            raise MirrorenvError(f"--sensor: index {index} out of range (the scene has {len(sensors)})")
        bbox = scene.bbox()
        poses = turntable_from(sensor_to_world(sensors[index]), list(bbox.min), list(bbox.max),
                               args.turntable)
        digits = max(3, len(str(args.turntable - 1)))
        jobs = [(index, m, numbered(out, f"{i:0{digits}d}")) for i, m in enumerate(poses)]
    else:
        jobs = [(i, None, numbered(out, name)) for i, name in enumerate(sensor_names(scene))]
    frames = []
    for index, pose, path in jobs:
        if pose is not None:
            set_sensor_to_world(sensors[index], pose)
        stats = []
        image = renderer.render(scene, spp=args.spp, seed=args.seed, integrator=integrator,
                           sensor=index, numpy=True, progress=not args.quiet, stats=stats)
        if gif:
            rgb = image[..., :3] if image.shape[-1] >= 3 else np.repeat(image[..., :1], 3, -1)
            frames.append(np.round(linear_to_srgb(rgb) * 255).astype(np.uint8))
            if not args.quiet:
                print(f"{stats[0].summary()} (frame {len(frames)}/{len(jobs)})")
        else:
            write_image(path, image)
            if not args.quiet:
                print(f"{stats[0].summary()} -> {path}")
    if gif:
        write_gif(out, frames)
        if not args.quiet:
            print(f"{len(frames)} frames -> {out}")
    return 0


def write_gif(path, frames, fps: float = 12.0) -> Path:
    """Write ``frames`` (``(H, W, 3)`` uint8 sRGB) as a looping animated GIF with Pillow
    (installed with matplotlib), atomically."""
    try:
        from PIL import Image
    except ImportError:
        raise MirrorenvError(f"-o '{path}': writing GIFs needs Pillow (pip install pillow)") from None
    path = Path(path)
    images = [Image.fromarray(f) for f in frames]
    with atomic_output(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(round(1000 / fps)), loop=0)
    return path
