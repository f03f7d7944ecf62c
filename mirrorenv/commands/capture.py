"""``mirrorenv capture PHOTO -o OUT``: a photograph of a mirror ball -> a sphere map.

The ball's centre and radius (pixels; ``x`` right and ``y`` down from the photo's
top-left corner) are detected unless given; the photo is cropped to the ball's bounding
square, resampled (supersampled bilinear) to N x N, and masked to 0 outside the disk.
The result assumes an orthographic view: see :mod:`mirrorenv.tools.capture` for the error a
camera at a finite distance makes. Everything is checked before any work; on an error
nothing is written.
"""

from __future__ import annotations

import math

from ..forms import Sphere, form_class, names as form_names
from ..io.cubelayouts import is_pattern
from ..io.images import check_writable, read_image, write_image
from ..io.texels import check_texels
from ..runtime.errors import MirrorenvError
from ..runtime.resources import check_capture
from ..tools.capture import capture
from ..tools.convert import convert
from .options import add_output, add_quiet

NAME = "capture"
ORDER = 30
HELP = "turn a photo of a mirror ball into a sphere map"
HINT = "lower --size or --samples"     # what to change when the work cannot fit
#: The forms a photographed ball converts to without loss of its disk: the sphere map
#: and its kin (the forms registry's Sphere subclasses: sphere, angular).
DISK_FORMS = tuple(n for n in form_names() if issubclass(form_class(n), Sphere))


def add_arguments(p) -> None:
    p.add_argument("photo", metavar="PHOTO",
                   help="photo of the mirror ball (.exr/.hdr linear; .png/.jpg are "
                        "sRGB-decoded)")
    add_output(p, "sphere map to write (.exr, .hdr, .png, .jpg, .npy)", metavar="OUT")
    p.add_argument("--center", default=None, metavar="X,Y",
                   help="ball centre in pixels, x right and y down from the photo's "
                        "top-left corner (default: detected)")
    p.add_argument("--radius", type=float, default=None, metavar="R",
                   help="ball radius in pixels (default: detected)")
    p.add_argument("--size", type=int, default=None, metavar="N",
                   help="sphere-map size N (default: the ball's diameter in pixels)")
    p.add_argument("--samples", type=int, default=None, metavar="S",
                   help="S x S bilinear samples per texel (default: enough to cover "
                        "a texel's footprint, at least 2)")
    p.add_argument("--to", choices=DISK_FORMS, default="sphere",
                   help="output form: sphere map (default) or Debevec's angular map (light "
                        "probe, HDRShop's mirror ball -> light probe: same centre, up and "
                        "right, radius linear in angle)")
    add_quiet(p, "print nothing")


def parse_center(text: str | None):
    """``"X,Y"`` -> ``(x, y)`` floats (``None`` passes through)."""
    if text is None:
        return None
    parts = text.replace(" ", "").split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise MirrorenvError(f"--center: expected X,Y in pixels, got '{text}'") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise MirrorenvError(f"--center: expected finite numbers, got '{text}'")
    return x, y


def run(args) -> int:
    # Validate everything before work: no output on any error.
    if is_pattern(args.output):
        raise MirrorenvError(f"-o '{args.output}': a sphere map is one image; {{face}} and * "
                             f"name the files of a cube map")
    out = check_writable(args.output, "-o")
    center = parse_center(args.center)
    if args.radius is not None and not (math.isfinite(args.radius) and args.radius > 0):
        raise MirrorenvError(f"--radius: must be a positive number of pixels, got {args.radius:g}")
    if args.size is not None and args.size < 1:
        raise MirrorenvError(f"--size: must be at least 1, got {args.size}")
    if args.samples is not None and args.samples < 1:
        raise MirrorenvError(f"--samples: must be at least 1, got {args.samples}")
    if args.size is not None:       # refuse work that cannot fit before reading the photo
        check_capture(args.size, args.samples or 2, 4, hint=HINT)
    param = f"photo '{args.photo}'"
    photo = check_texels(read_image(args.photo, "photo"), "photo", args.photo)
    # The default size is the ball's diameter, at most the photo's larger side.
    check_capture(args.size or max(photo.shape[:2]), args.samples or 2, photo.shape[-1],
                  hint=HINT)
    smap, info = capture(photo, center=center, radius=args.radius, size=args.size,
                         samples=args.samples, param=param, progress=not args.quiet)
    if args.to != "sphere":          # the photographed ball is a sphere map: convert it
        smap = convert(smap, "sphere", args.to, size=smap.shape[0],
                       samples=args.samples or 4, progress=not args.quiet)
    write_image(out, smap)
    if not args.quiet:
        (cx, cy), r = info["center"], info["radius"]
        how = [k for k, v in info["detected"].items() if v]
        note = (f"detected {' and '.join(how)}, rim score {info['score']:.2f}" if how
                else "as given")
        print(f"ball: centre {cx:.2f},{cy:.2f} px, radius {r:.2f} px ({note}) -> {out} "
              f"({info['size']}x{info['size']} {args.to} map)")
    return 0
