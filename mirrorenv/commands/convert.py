"""``mirrorenv convert IN -o OUT --to FORM``: resample an environment map between the
lat-long, cube, sphere and angular (Debevec's light probe) forms, and between cube
layouts (py360convert's ``dice``/``horizon``/``list``/``dict`` and skylibs' ``cube``
included, see :mod:`mirrorenv.io.cubelayouts`).

The input form follows from the shape unless ``--from`` says it: 2:1 lat-long (Mitsuba
``envmap``'s convention), 1:1 sphere map (GL_SPHERE_MAP; an angular map needs
``--from angular``), 4:3 / 3:4 / 1:6 cube layouts (a 6:1 strip needs ``--in-layout
strip_h`` or ``horizon``), a ``.npy`` holding ``(6, N, N, C)`` faces, or six files named by a pattern with
``{face}`` or ``*`` (``px nx py ny pz nz``, ``posx negx ...`` or ``right left top bottom
front back``; see :mod:`mirrorenv.io.cubelayouts`). A cube output is one image in ``--layout``
(default ``cross_h``) or, when OUT contains ``{face}`` or ``*``, six files. Everything is
checked before any work; on an error nothing is written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..data import find_image
from ..forms import form_class, get, names as form_names
from ..forms.detect import detect_form
from ..forms.rim import check_sphere_rim
from ..io.cubelayouts import (aspect_ratio, check_layout, face_paths, is_pattern,
                              layout_of_shape, LAYOUTS, read_cube, read_npy_any, split_layout,
                              write_cube)
from ..io.images import check_writable, read_image, write_image
from ..io.texels import check_texels
from ..runtime.errors import MirrorenvError
from ..runtime.resources import check_convert
from ..tools import convert as conv
from ..tools.convert import convert
from .options import add_output, add_quiet

NAME = "convert"
ORDER = 20
HELP = "convert an environment map between lat-long, cube and sphere maps"

FORMS = form_names()   # the forms registry's names
# LAYOUTS: cross_h cross_v strip_h strip_v horizon faces list dice skylibs


def add_arguments(p) -> None:
    p.add_argument("input", metavar="IN",
                   help="environment map: .exr, .hdr, .png, .jpg or .npy; a cube map may "
                        "also be six files named by a pattern with {face} or * (quote it "
                        "so that the shell does not expand it), or a bundled HDRI by "
                        "name (`mirrorenv data`: courtyard, ...)")
    add_output(p, "output file (.exr, .hdr, .png, .jpg, .npy); for --to cube a "
                  "pattern with {face} or * writes six files", metavar="OUT")
    p.add_argument("--to", required=True, choices=FORMS, help="output form")
    p.add_argument("--from", dest="src", choices=FORMS, default=None,
                   help="input form (default: from the aspect ratio: 2:1 latlong, 1:1 "
                        "sphere, 4:3/3:4/1:6 cube; a 6:1 strip needs --in-layout; an "
                        "angular map (light probe) is 1:1 too: say --from angular)")
    p.add_argument("--size", type=int, default=None, metavar="N",
                   help="output size: H for latlong (H x 2H), N for cube faces and sphere "
                        "maps (default: comparable resolution)")
    # layouts checked in run() (one-line error naming the option, not argparse's usage)
    p.add_argument("--layout", default=None, metavar="LAYOUT",
                   help="cube output layout: " + ", ".join(LAYOUTS) + " (default cross_h; "
                        "faces when OUT has {face})")
    p.add_argument("--in-layout", default="auto", metavar="LAYOUT",
                   help="cube input layout: auto (default: from the aspect ratio or pattern; "
                        "a 6:1 strip is never guessed), " + ", ".join(LAYOUTS))
    p.add_argument("--face-names", choices=("px", "posx", "right", "R"), default="px",
                   help="face names of six output files: px nx ..., posx negx ..., "
                        "right left top bottom front back, or R L U D F B (py360convert's "
                        "dict keys) (default px)")
    p.add_argument("--samples", type=int, default=4, metavar="S",
                   help="supersampling: S x S sub-texel samples per output texel (default 4)")
    p.add_argument("--sphere-orientation", choices=("opengl", "blender", "skylibs"),
                   default="opengl",
                   help="frame of sphere and angular maps: opengl (centre +Z, top +Y, "
                        "right +X; default), blender (upright in Blender as a Mirror Ball: "
                        "centre -Y, top +Z, right +X of Blender's Z-up world) or skylibs "
                        "(skylibs' sphere/angular: opengl mirrored left-right)")
    p.add_argument("--rim-check", action="store_true",
                   help="also refuse a square input read as a sphere map whose rim varies "
                        "like an angular map's (a statistical hint, see mirrorenv.forms.rim.rim_slope)")
    add_quiet(p)


def _output_plan(args):
    """Validate OUT against --to/--layout: returns ``(layout, paths)``."""
    out = args.output
    pattern = is_pattern(out)
    if form_class(args.to).has_layouts:
        layout = args.layout or ("faces" if pattern else "cross_h")
        if layout == "faces" and not pattern:
            raise MirrorenvError(f"-o '{out}': --layout faces writes six files: put {{face}} "
                                 f"or * in the output name")
        if pattern and layout != "faces":
            raise MirrorenvError(f"-o '{out}': a name with {{face}} or * writes six files, "
                                 f"but --layout {layout} is one image")
        if layout == "list" and not str(out).lower().endswith(".npy"):
            raise MirrorenvError(f"-o '{out}': --layout list (py360convert's) writes a .npy of "
                                 f"six faces in the order F R B L U D")
        paths = face_paths(out, args.face_names) if pattern else [out]
    else:
        if pattern:
            raise MirrorenvError(f"-o '{out}': {{face}} and * name the six files of a cube "
                                 f"map, not a {args.to} map")
        if args.layout is not None:
            raise MirrorenvError(f"--layout: applies to --to cube only (got --to {args.to})")
        layout, paths = None, [out]
    return layout, [check_writable(p, "-o") for p in paths]


def read_env(path: str, src: str | None, in_layout: str = "auto", param: str = "input",
             rim_check: bool = False):
    """Read an environment map of any form from disk: ``(form, array)``, validated
    (channels 1, 3 or 4; no NaN/Inf or negative texels; the shape of its form)."""
    if is_pattern(path) or in_layout == "faces":
        if src not in (None, "cube"):
            raise MirrorenvError(f"{param} '{path}': a pattern names six cube faces, not a "
                                 f"{src} map")
        return "cube", read_cube(path, in_layout, param)
    p = Path(path)
    if p.suffix.lower() == ".npy" and p.is_file():
        a = read_npy_any(p, param)
        if a.ndim == 4:
            if src not in (None, "cube"):
                raise MirrorenvError(f"{param} '{path}': holds cube faces {a.shape}, not a "
                                     f"{src} map")
            return "cube", read_cube(path, in_layout, param)
    a = check_texels(read_image(path, param), param, path)
    h, w = a.shape[:2]
    form = src or detect_form(a.shape, param, path)
    kind = form_class(form)
    if kind.has_layouts:
        layout = in_layout if in_layout != "auto" else layout_of_shape(h, w, param, path)
        if layout is None:
            raise MirrorenvError(f"{param} '{path}': wrong aspect ratio {aspect_ratio(w, h)} "
                                 f"({w}x{h}) for a cube map (expected 4:3, 3:4, 6:1 or 1:6)")
        return form, np.ascontiguousarray(split_layout(a, layout, param, path))
    if in_layout != "auto":
        raise MirrorenvError(f"--in-layout: applies to cube input only ('{path}' is a "
                             f"{form} map)")
    if not kind.matches_image(h, w):
        label = f"{kind.label} map"
        if kind.image_ratio == "1:1":
            raise MirrorenvError(f"{param} '{path}': non-square {label} {w}x{h} (aspect ratio "
                                 f"{aspect_ratio(w, h)}; a {label} is N x N)")
        raise MirrorenvError(f"{param} '{path}': wrong aspect ratio {aspect_ratio(w, h)} ({w}x{h}) "
                             f"for a {label} (expected {kind.image_ratio})")
    if kind.rim_checked:
        check_sphere_rim(a, param, path, statistical=rim_check)
    return form, a


def _check_resources(form: str, size: int, channels: int, samples: int) -> None:
    """Refuse (:mod:`mirrorenv.runtime.resources`) a conversion whose output or one chunk of
    sub-samples cannot fit in memory or in one Dr.Jit kernel."""
    texels = get(form, 2).texel_count / 4.0 * float(size) ** 2   # every grid grows as resolution^2
    check_convert(texels, channels, samples, conv.CHUNK_SUBSAMPLES,
                  hint="lower --size or --samples")


def _describe(form: str, a) -> str:
    if form_class(form).has_layouts:
        return f"cube, {a.shape[1]}x{a.shape[1]} faces"
    return f"{form}, {a.shape[1]}x{a.shape[0]}"


def run(args) -> int:
    # Everything that can be checked before resampling is, so that bad input costs
    # nothing and leaves no output file.
    if args.samples < 1:
        raise MirrorenvError(f"--samples: must be at least 1, got {args.samples}")
    if args.layout is not None:
        check_layout(args.layout, LAYOUTS, "--layout")
    check_layout(args.in_layout, ("auto",) + LAYOUTS, "--in-layout")
    to_form = form_class(args.to)
    if args.size is not None and args.size < to_form.min_resolution:
        raise MirrorenvError(f"--size: must be at least {to_form.min_resolution}, "
                             f"got {args.size}")
    layout, paths = _output_plan(args)
    if args.size is not None:      # refuse work that cannot fit before reading the input
        _check_resources(args.to, args.size, 4, args.samples)
    src, env = read_env(str(find_image(args.input)), args.src, args.in_layout,  # or a bundled HDRI by name
                        rim_check=args.rim_check)
    src_res = form_class(src).resolution_of(env.shape)
    if args.size is None:          # the default size is at most ~ the input's
        rows = src_res * form_class(src).rows_per_resolution
        _check_resources(args.to, max(rows // to_form.rows_per_resolution, 2),
                         env.shape[-1], args.samples)
    same_size = args.size is None or args.size == src_res
    if src == args.to and same_size:
        out = env                    # a change of layout or file format only
    else:
        out = convert(env, src, args.to, size=args.size, samples=args.samples,
                      sphere_orientation=args.sphere_orientation, progress=not args.quiet)
    if to_form.has_layouts:
        written = write_cube(args.output, out, layout, names=args.face_names)
    else:
        written = [write_image(paths[0], out)]
    if not args.quiet:
        where = str(written[0]) if len(written) == 1 else f"{len(written)} files {args.output}"
        print(f"{args.input} ({_describe(src, env)}) -> {where} ({_describe(args.to, out)}"
              f"{', ' + layout if layout and layout != 'faces' else ''})")
    return 0
