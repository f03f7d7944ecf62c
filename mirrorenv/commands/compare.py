"""``mirrorenv compare SCENE.xml --a mirror --b envmapping [-o DIR]``: render one scene
with two integrators and compare.

Each integrator (any plugin type: mirrorenv's or stock, default-constructed) renders
the scene twice with different seeds; its image is the average of the two, and the
seed-to-seed difference gives its per-pixel noise (:mod:`mirrorenv.tools.compare`). Written
to DIR: ``a.exr``, ``b.exr`` (linear), ``diff.exr`` (``a - b``, signed), and
``side_by_side.png`` (a | b | heat map of ``|a - b|`` with a colour bar), plus
``compare.json`` (the printed numbers). Everything is validated before rendering, and
nothing is written unless both renders succeed.
"""

from __future__ import annotations

from pathlib import Path
import json
import os

from ..data import find_scene
from ..io.images import atomic_output, write_image
from ..rendering import renderer
from ..rendering.registry import set_variant
from ..runtime.errors import MirrorenvError
from ..tools import compare as cmp

from .options import (INTEGRATOR_SYNTAX, add_display_options, add_output, add_quiet,
                      check_display_flags,
                      add_scene_options, add_seed, add_spp, make_integrator,
                      apply_threads, parse_defines, quiet_mitsuba)

NAME = "compare"
ORDER = 20
HELP = "render a scene with two integrators; write both, their difference and a side-by-side PNG"


def add_arguments(p) -> None:
    p.add_argument("scene", help="Mitsuba XML scene file")
    p.add_argument("--a", dest="a", required=True, metavar="TYPE[:K=V,...]",
                   help=f"first integrator (e.g. mirror, path): {INTEGRATOR_SYNTAX}")
    p.add_argument("--b", dest="b", required=True, metavar="TYPE[:K=V,...]",
                   help="second integrator (e.g. envmapping, direct), the same syntax")
    add_output(p, "output folder (created; default: compare_<scene>_<a>_vs_<b>)",
               required=False, metavar="DIR")
    add_spp(p, "samples per pixel of each of the two renders per integrator "
               "(default: the scene's); the saved images average both")
    add_seed(p, "base random seed (default 0)")
    p.add_argument("-k", type=float, default=None,
                   help="noise threshold in standard deviations (default 4)")
    add_scene_options(p)
    add_quiet(p, "no progress bars")
    add_display_options(p, "side_by_side.png")


def _slug(integrator: str) -> str:
    """``mirror:max_depth=4`` -> ``mirror-max_depth=4``: a folder-name part."""
    return integrator.replace(":", "-").replace(",", "-").replace("/", "-")


def _check_output_dir(out):
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise MirrorenvError(f"-o '{out}': exists and is not a folder")
        if not os.access(out, os.W_OK | os.X_OK):
            raise MirrorenvError(f"-o '{out}': folder is not writable")
        return out
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise MirrorenvError(f"-o '{out}': parent folder '{parent}' does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise MirrorenvError(f"-o '{out}': parent folder '{parent}' is not writable")
    return out


def run(args) -> int:

    # Validation first: nothing is rendered or written for bad input.
    scene_path = find_scene(args.scene)        # a file, else a bundled scene by name
    if not scene_path.is_file():
        raise MirrorenvError(f"scene '{scene_path}': file not found")
    out = _check_output_dir(args.output or f"compare_{scene_path.stem}_{_slug(args.a)}_vs_{_slug(args.b)}")
    if args.spp is not None and args.spp < 1:
        raise MirrorenvError(f"--spp: must be a positive integer, got {args.spp}")
    check_display_flags(out / "side_by_side.png", args.exposure, args.tonemap)
    k = cmp.DEFAULT_K if args.k is None else args.k
    if not k > 0:
        raise MirrorenvError(f"-k: must be positive, got {k}")
    defines = parse_defines(args.defines)
    set_variant(args.variant)
    apply_threads(args.threads)
    if args.quiet:
        quiet_mitsuba()
    integrators = {"a": make_integrator(args.a, "--a"), "b": make_integrator(args.b, "--b")}
    scene = renderer.load_scene(str(scene_path), defines)

    images, noise, seconds = {}, {}, {}
    for i, key in enumerate(("a", "b")):
        pair = []
        for j in range(2):
            stats = []
            # Distinct seeds for all four renders: the noise of a and b is independent.
            pair.append(renderer.render(scene, spp=args.spp, seed=4 * args.seed + 2 * i + j,
                                   integrator=integrators[key], numpy=True,
                                   progress=not args.quiet, stats=stats))
            seconds[key] = seconds.get(key, 0.0) + stats[0].seconds
            spp = stats[0].spp
        images[key], noise[key] = cmp.noise_from_pair(*pair)
    stats = cmp.compare_images(images["a"], images["b"], noise["a"], noise["b"], k=k)

    out.mkdir(exist_ok=True)
    write_image(out / "a.exr", images["a"].astype("float32"))
    write_image(out / "b.exr", images["b"].astype("float32"))
    write_image(out / "diff.exr", (images["a"] - images["b"]).astype("float32"))
    cmp.side_by_side(out / "side_by_side.png", images["a"], images["b"], stats,
                     f"a: {args.a}", f"b: {args.b}", exposure=args.exposure,
                     tonemap=args.tonemap)
    record = {k_: v for k_, v in stats.items() if k_ not in ("beyond_noise", "abs_diff")}
    record.update(scene=str(scene_path), a=args.a, b=args.b, spp_per_render=spp,
                  renders_per_integrator=2, seconds={"a": seconds["a"], "b": seconds["b"]})
    with atomic_output(out / "compare.json") as tmp, open(tmp, "w") as f:
        json.dump(record, f, indent=2)

    h, w = stats["shape"][:2]
    print(f"{scene_path}: {w}x{h}, 2 x {spp} spp per integrator; "
          f"a = {args.a} ({seconds['a']:.2f} s), b = {args.b} ({seconds['b']:.2f} s)")
    print(cmp.summary(stats, "a", "b"))
    print(f"-> {out}/a.exr, b.exr, diff.exr, side_by_side.png, compare.json")
    return 0
