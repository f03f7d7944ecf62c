"""``mirrorenv raster SCENE.xml -o OUT``: draw a Mitsuba scene with OpenGL shaders.

The scene's triangle meshes, spheres (tessellated) and perspective camera go through
the graphics pipeline (:mod:`mirrorenv.raster`): mirrors and glass by the lecture's
environment-mapping shaders, per fragment (default) or per vertex, everything else by
Blinn-Phong. Takes the render command's ``-D``, ``-m`` and ``-t``.
"""

from __future__ import annotations

import sys
import time
import warnings

from ..io.images import check_writable, write_image
from ..raster import create_context, gl_info, LOOKUPS, Renderer
from ..rendering.registry import set_variant
from .options import (add_display_options, add_output, add_quiet, add_scene_options,
                      apply_threads, check_display_flags, default_output, parse_defines)

NAME = "raster"
ORDER = 15
HELP = "draw a Mitsuba XML scene with OpenGL (environment-mapping shaders) to .exr or .png"


def add_arguments(p) -> None:
    p.add_argument("scene", help="Mitsuba XML scene file")
    add_output(p, "output image: .exr (linear float), .png/.jpg (sRGB), .npy (default: "
                  "SCENE.exr next to a scene file, NAME.exr here for a bundled scene)",
               required=False)
    p.add_argument("--lookup", choices=LOOKUPS, default="fragment",
                   help="where r is computed: fragment (per pixel, default) or vertex "
                        "(per vertex, colours interpolated)")
    p.add_argument("--msaa", type=int, default=4, metavar="N",
                   help="multisample anti-aliasing samples (0 = off; default 4)")
    p.add_argument("--supersample", type=int, default=1, metavar="S",
                   help="render S x S sub-pixels per pixel and average them (default 1)")
    add_scene_options(p)
    p.add_argument("--sensor", type=int, default=0, help="sensor index (default 0)")
    add_quiet(p, "no summary line")
    add_display_options(p)


def run(args) -> int:
    out = check_writable(args.output or default_output(args.scene), "-o")
    check_display_flags(out, args.exposure, args.tonemap)
    defines = parse_defines(args.defines)
    set_variant(args.variant)
    apply_threads(args.threads)
    ctx = create_context(args.threads)       # fails early, with what to install
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with Renderer(args.scene, defines=defines, sensor=args.sensor, msaa=args.msaa,
                      supersample=args.supersample, ctx=ctx) as r:
            t1 = time.perf_counter()
            image = r.render(args.lookup)
            t2 = time.perf_counter()
            info = gl_info(ctx)
    for w in caught:
        print(f"mirrorenv raster: warning: {w.message}", file=sys.stderr)
    write_image(out, image, exposure=args.exposure, tonemap=args.tonemap)
    ctx.release()
    if not args.quiet:
        h, w = image.shape[:2]
        print(f"{w}x{h}, {args.lookup} lookup, msaa {args.msaa}, supersample "
              f"{args.supersample}: scene {t1 - t0:.2f} s, frame {1e3 * (t2 - t1):.1f} ms "
              f"({info}) -> {out}")
    return 0
