"""``mirrorenv view SCENE``: an interactive viewer in the browser (a local web server:
:mod:`mirrorenv.viewer.server`). Orbit, pan and zoom with the mouse; ray tracing
(``mirror``, progressive), environment mapping and OpenGL side by side."""

from __future__ import annotations

import sys
import webbrowser

from ..runtime.errors import MirrorenvError
from ..viewer.core import MAX_SIDE, ViewerCore
from ..viewer.server import is_loopback, serve
from .options import quiet_mitsuba
from .render import add_scene_options, apply_threads, parse_defines

NAME = "view"
ORDER = 15
HELP = "interactive viewer in the browser: orbit the scene, switch renderers live"


def add_arguments(p) -> None:
    p.add_argument("scene", help="Mitsuba XML scene file, or a bundled scene by name (teapot, quiz, ...)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0: any free port)")
    p.add_argument("--width", type=int, default=320, help="image width in pixels (default 320)")
    p.add_argument("--height", type=int, default=240, help="image height in pixels (default 240)")
    p.add_argument("--renderer", default="envmapping-fragment",
                   help="first renderer: mirror, envmapping-fragment, envmapping-vertex, "
                        "raster-fragment, raster-vertex (default envmapping-fragment)")
    p.add_argument("--environment", default="scene",
                   help="'scene' (the scene's own) or a bundled HDRI name")
    p.add_argument("--form", default="latlong", help="environment form: latlong, cube, sphere, angular")
    p.add_argument("--max-spp", type=int, default=256, metavar="N",
                   help="progressive renderers stop after N samples per pixel (default 256)")
    p.add_argument("--export-dir", default="mirrorenv-view", metavar="DIR",
                   help="where 'save this view' writes (default ./mirrorenv-view)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    add_scene_options(p)                 # -D, -m, -t as every scene command spells them


def run(args) -> int:
    if not 0 <= args.port <= 65535:
        raise MirrorenvError(f"--port: must be in [0, 65535], got {args.port}")
    if not is_loopback(args.host):
        print(f"mirrorenv view: warning: --host {args.host}: the viewer is reachable from "
              f"other machines and has no authentication", file=sys.stderr)
    for flag, v in (("--width", args.width), ("--height", args.height)):
        if not 8 <= v <= MAX_SIDE:
            raise MirrorenvError(f"{flag}: must be in [8, {MAX_SIDE}] pixels, got {v}")
    defines = parse_defines(args.defines)
    apply_threads(args.threads)

    def make_core():
        quiet_mitsuba()          # a server's terminal: Mitsuba's per-load log is noise
        try:
            return ViewerCore(args.scene, defines=defines, width=args.width, height=args.height,
                              variant=args.variant, renderer=args.renderer,
                              environment=args.environment, form=args.form,
                              max_spp=args.max_spp)
        except MirrorenvError as e:      # name the flag, not the Python parameter
            text = str(e)
            for name in ("renderer", "environment", "form", "max_spp"):
                if text.startswith(f"{name}:"):
                    raise MirrorenvError(f"--{name.replace('_', '-')}{text[len(name):]}") from None
            raise

    def ready(url):
        print(f"mirrorenv view: {url} (Ctrl-C stops)", flush=True)
        if args.open:
            webbrowser.open(url)

    serve(make_core, args.host, args.port, ready=ready, export_dir=args.export_dir)
    return 0
