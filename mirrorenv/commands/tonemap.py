"""``mirrorenv tonemap IN.exr -o OUT.png``: tone-map an existing render for display.

Reads any image mirrorenv reads (``.exr``, ``.pfm``, ``.hdr``, ``.npy``, PNG/JPEG) as
linear radiance and writes it as sRGB PNG/JPEG after ``--exposure`` and ``--tonemap``,
as ``mirrorenv render`` writes a PNG. The image is taken as it is (a render: a 4:3
image is not read as a cube map, unlike ``mirrorenv convert``). Without ``-o``,
``IN.png`` next to the input.
"""

from __future__ import annotations

from pathlib import Path

from ..io.images import check_writable, DISPLAY_EXTENSIONS, read_image, write_image
from ..runtime.errors import MirrorenvError
from .options import add_display_options, add_output, add_quiet, check_display_flags

NAME = "tonemap"
ORDER = 45
HELP = "tone-map an existing render (.exr, .pfm, .hdr, .npy) to .png/.jpg"


def add_arguments(p) -> None:
    p.add_argument("input", help="the linear image: .exr, .pfm, .hdr, .npy (or PNG/JPEG)")
    add_output(p, "display image, .png or .jpg (default: INPUT.png next to the input)",
               required=False)
    add_display_options(p)
    add_quiet(p, "no summary line")


def run(args) -> int:
    src = Path(args.input)
    out = Path(args.output) if args.output else src.with_suffix(".png")
    if out.suffix.lower() not in DISPLAY_EXTENSIONS:
        raise MirrorenvError(f"-o '{out}': tonemap writes {', '.join(DISPLAY_EXTENSIONS)}; "
                             f"'{out.suffix}' stores linear radiance (use mirrorenv convert)")
    if out.resolve() == src.resolve():
        raise MirrorenvError(f"-o '{out}': same file as the input")
    check_writable(out, "-o")
    check_display_flags(out, args.exposure, args.tonemap)
    if not src.is_file():
        raise MirrorenvError(f"input '{src}': file not found")
    image = read_image(src, "input")
    write_image(out, image, exposure=args.exposure, tonemap=args.tonemap)
    if not args.quiet:
        h, w = image.shape[:2]
        print(f"{w}x{h}, exposure {args.exposure:+g} EV, {args.tonemap} -> {out}")
    return 0
