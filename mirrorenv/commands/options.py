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

from ..io.images import MAX_EXPOSURE, TONEMAPS, check_display_options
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


def add_display_options(p) -> None:
    """``--exposure EV`` and ``--tonemap OP`` for PNG/JPEG outputs (see
    :func:`mirrorenv.io.images.tonemap`)."""
    p.add_argument("--exposure", type=float, default=0.0, metavar="EV",
                   help="PNG/JPEG: scale by 2^EV before tone mapping (default 0)")
    p.add_argument("--tonemap", choices=TONEMAPS, default="clip",
                   help="PNG/JPEG: clip (default), reinhard (Reinhard et al. 2002, global) "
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

