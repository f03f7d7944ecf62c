"""The flags several commands share, defined once: ``-o``, ``-D``, ``-m``, ``-t``,
``--spp``, ``--seed``, ``--exposure``/``--tonemap`` and ``-q``, spelled as Mitsuba's own
``mitsuba`` command spells them where it has them.

Each ``add_*`` adds one flag (or one group) to an :mod:`argparse` parser; a command
passes its own ``help`` where the meaning differs (``-o`` is a file for ``render``, a
folder for ``compare``). The readers (:func:`parse_defines`, :func:`apply_threads`,
:func:`quiet_mitsuba`) turn the parsed values into what the library takes. Only
``commands/`` speaks in flags: errors raised here name the flag.
"""

from __future__ import annotations

from pathlib import Path
import sys

from ..data import find_scene
from ..io.images import MAX_EXPOSURE, TONEMAPS, check_display_options
from ..rendering.renderer import make_integrator as make
from ..runtime.errors import MirrorenvError, number

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


# ------------------------------------------------------------------------------------
# Adding the flags
# ------------------------------------------------------------------------------------

def add_output(p, help: str, required: bool = True, metavar: str | None = None) -> None:
    """``-o/--output``: the file (or folder) a command writes."""
    p.add_argument("-o", "--output", required=required, default=None, metavar=metavar,
                   help=help)


def default_output(scene: str, suffix: str = ".exr"):
    """The output Mitsuba's ``mitsuba`` command would write for ``scene`` without
    ``-o``: ``SCENE.exr`` next to a scene file; for a bundled scene named without a
    file (``teapot``), ``NAME.exr`` in the working folder (the package's folder is not
    the user's)."""
    given = Path(scene)
    if given.is_file():
        return given.with_suffix(suffix)
    return Path(find_scene(scene).stem + suffix)      # raises for neither: file not found


def add_defines(p) -> None:
    """``-D NAME=VALUE`` (repeatable): the scene's ``$NAME``; read by :func:`parse_defines`."""
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set the scene parameter $NAME (repeatable)")


def add_variant(p) -> None:
    """``-m/--variant``: the Mitsuba variant."""
    p.add_argument("-m", "--variant", default=None,
                   help="Mitsuba variant (default: llvm_ad_rgb)")


def add_threads(p, help: str = "worker threads (default: all cores)") -> None:
    """``-t/--threads N``; read by :func:`apply_threads`."""
    p.add_argument("-t", "--threads", type=int, default=None, help=help)


def add_scene_options(p) -> None:
    """``-D``, ``-m`` and ``-t``: what every scene-rendering command takes."""
    add_defines(p)
    add_variant(p)
    add_threads(p)


def add_spp(p, help: str = "samples per pixel (default: the scene's)") -> None:
    """``--spp N``: samples per pixel (checked by the library, which names ``spp``)."""
    p.add_argument("--spp", type=int, default=None, help=help)


def add_seed(p, help: str = "random seed (default 0)") -> None:
    """``--seed N``."""
    p.add_argument("--seed", type=int, default=0, help=help)


def add_display_options(p, what: str = "PNG/JPEG") -> None:
    """``--exposure EV`` and ``--tonemap OP`` for the display-referred outputs ``what``
    names (see :func:`mirrorenv.io.images.tonemap`)."""
    p.add_argument("--exposure", type=float, default=0.0, metavar="EV",
                   help=f"{what}: scale by 2^EV before tone mapping (default 0)")
    p.add_argument("--tonemap", choices=TONEMAPS, default="clip",
                   help=f"{what}: clip (default), reinhard (Reinhard et al. 2002, global) "
                        "or aces (Narkowicz 2015 fit)")


def add_quiet(p, help: str = "no progress bar or summary") -> None:
    """``-q/--quiet``."""
    p.add_argument("-q", "--quiet", action="store_true", help=help)


# ------------------------------------------------------------------------------------
# Reading them
# ------------------------------------------------------------------------------------

def parse_defines(items: list[str], flag: str = "-D") -> dict[str, str]:
    """``["res=8", "spp=1"]`` -> ``{"res": "8", "spp": "1"}``."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise MirrorenvError(f"{flag} '{item}': expected NAME=VALUE")
        out[name.strip()] = value
    return out


def apply_threads(threads: int | None, flag: str = "--threads") -> None:
    """Set Dr.Jit's thread count (``None``: leave it)."""
    if threads is None:
        return
    if threads < 1:
        raise MirrorenvError(f"{flag}: must be at least 1, got {threads}")
    import drjit as dr      # the variant's backend: imported once a variant is set
    dr.set_thread_count(threads)


def check_display_flags(out, exposure: float, tonemap: str) -> None:
    """``--exposure``/``--tonemap`` checked against the output ``-o`` (see
    :func:`mirrorenv.io.images.check_display_options`), in the flags' words."""
    if not abs(exposure) <= MAX_EXPOSURE:          # NaN too
        raise MirrorenvError(f"--exposure: must be a number of stops in [-{MAX_EXPOSURE:g}, "
                             f"{MAX_EXPOSURE:g}], got {number(exposure)}")
    check_display_options(out, exposure, tonemap, "-o")


def quiet_mitsuba() -> None:
    """``-q``: Mitsuba's own warnings (its log goes to stdout) are not shown; errors still
    are, as mirrorenv's one line."""
    import mitsuba as mi    # after set_variant
    logger = mi.Thread.thread().logger()
    if logger is not None:
        logger.set_log_level(mi.LogLevel.Error)



# ------------------------------------------------------------------------------------
# Integrators with parameters: TYPE[:NAME=VALUE,NAME=VALUE...]
# ------------------------------------------------------------------------------------

INTEGRATOR_SYNTAX = ("TYPE[:NAME=VALUE,...], e.g. mirror:max_depth=4,split_depth=3 "
                     "(values: integers, floats, true/false, else strings)")


def add_integrator(p, flag: str = "--integrator", dest: str | None = None,
                   help: str = "replace the scene's integrator") -> None:
    """``--integrator TYPE[:NAME=VALUE,...]``; read by :func:`parse_integrator`."""
    kwargs = {"dest": dest} if dest else {}
    p.add_argument(flag, default=None, metavar="TYPE[:K=V,...]",
                   help=f"{help}: {INTEGRATOR_SYNTAX}", **kwargs)


def _value(text: str):
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_integrator(text: str, flag: str = "--integrator") -> tuple[str, dict]:
    """``"mirror:max_depth=4,split_depth=3"`` -> ``("mirror", {"max_depth": 4,
    "split_depth": 3})``: the plugin type and its properties, as Mitsuba's XML would
    give them (``4`` an integer, ``0.5`` a float, ``true`` a boolean, anything else a
    string). A bad name or value is the plugin's own error, raised when it is built."""
    kind, sep, rest = text.partition(":")
    kind = kind.strip()
    if not kind or any(c in kind for c in "=, "):
        raise MirrorenvError(f"{flag} '{text}': expected {INTEGRATOR_SYNTAX}")
    props = {}
    if sep:
        for item in rest.split(","):
            name, eq, value = item.partition("=")
            name = name.strip()
            if not eq or not name or not value.strip():
                raise MirrorenvError(f"{flag} '{text}': '{item}' is not NAME=VALUE "
                                     f"(expected {INTEGRATOR_SYNTAX})")
            if name in props:
                raise MirrorenvError(f"{flag} '{text}': '{name}' given twice")
            if name == "type":
                raise MirrorenvError(f"{flag} '{text}': the type goes before the colon")
            props[name] = _value(value.strip())
    return kind, props


def make_integrator(text: str | None, flag: str = "--integrator"):
    """The integrator ``--integrator`` names (``None`` when not given); errors name
    the flag."""
    if text is None:
        return None
    kind, props = parse_integrator(text, flag)
    try:
        return make(kind, **props)
    except MirrorenvError as e:
        raise MirrorenvError(f"{flag} '{text}': {e}") from None


# ------------------------------------------------------------------------------------
# Mitsuba's log without colour codes when it is not shown on a terminal
# ------------------------------------------------------------------------------------

def plain_mitsuba_log(stream=None) -> bool:
    """Replace Mitsuba's log appender (which writes ANSI colour codes to stdout
    whether or not it is a terminal) by one that writes the same lines without them,
    when ``stream`` (default ``sys.stdout``) is not a terminal. Returns whether it did.
    Progress bars are dropped there too (mirrorenv draws its own)."""
    stream = sys.stdout if stream is None else stream
    try:
        if stream.isatty():
            return False
    except (AttributeError, ValueError):
        pass
    import mitsuba as mi
    logger = mi.logger() if hasattr(mi, "logger") else mi.Thread.thread().logger()
    if logger is None:
        return False

    class PlainAppender(mi.Appender):
        def append(self, level, text):
            stream.write(text + "\n")
            stream.flush()

        def log_progress(self, progress, name, formatted, eta, ptr=None):
            pass

    logger.clear_appenders()
    logger.add_appender(PlainAppender())
    return True
