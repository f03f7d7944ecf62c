"""The ``mirrorenv`` command line.

Sub-commands live one per module in :mod:`mirrorenv.commands`; each module defines
``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``. Errors in the
input are reported on one line (``mirrorenv render: error: ...``) with exit status 1;
usage errors exit with 2, as argparse does.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import os

import mirrorenv.commands as pkg
from . import __version__
from .commands.mitsuba import main as mitsuba_main
from .commands.options import plain_mitsuba_log
from .runtime import startup
from .runtime.errors import MirrorenvError, one_line
from .runtime.llvm import LLVMError


def _commands():
    mods = [importlib.import_module(f"{pkg.__name__}.{m.name}")
            for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_")]
    return sorted((m for m in mods if hasattr(m, "NAME")), key=lambda m: getattr(m, "ORDER", 50))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mirrorenv",
        description="Mirrors, refraction and environment maps in Mitsuba 3.")
    parser.add_argument("--version", action="version", version=f"mirrorenv {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in _commands():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _interrupted(e: BaseException) -> bool:
    """Whether ``e`` is, or wraps, a Ctrl-C. A ``KeyboardInterrupt`` raised inside a
    Dr.Jit loop body or a ``drjit.custom`` operation (a Python plugin's code, run while
    a kernel is traced) reaches us as a ``RuntimeError`` whose cause, context or text
    names it."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt) or "KeyboardInterrupt" in str(e):
            return True
        e = e.__cause__ or e.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if startup.finish():
        words = [a for a in argv if not a.startswith("-")]
        print(f"mirrorenv{' ' + words[0] if words else ''}: interrupted", file=sys.stderr)
        return 130
    if argv[:1] == ["mitsuba"]:     # Mitsuba's own options, parsed as `mitsuba` does
        return mitsuba_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    plain_mitsuba_log()              # no ANSI colour codes in a pipe or a file
    what = f"mirrorenv {args.command}"
    try:
        try:
            return int(args._run(args) or 0)
        except BaseException as e:
            if isinstance(e, (SystemExit,)):
                raise
            if _interrupted(e):
                print(f"{what}: interrupted", file=sys.stderr)
                return 130
            if isinstance(e, (MirrorenvError, LLVMError)):
                print(f"{what}: error: {one_line(e)}", file=sys.stderr)
                return 1
            if isinstance(e, OSError):
                where = f"'{e.filename}': " if getattr(e, "filename", None) else ""
                print(f"{what}: error: {where}{e.strerror or one_line(e)}", file=sys.stderr)
                return 1
            if isinstance(e, MemoryError):
                print(f"{what}: error: out of memory (use a smaller size or fewer "
                      f"samples)", file=sys.stderr)
                return 1
            # Anything else is a bug, still reported on one line (no traceback);
            # MIRRORENV_DEBUG=1 shows it.
            if os.environ.get("MIRRORENV_DEBUG"):
                raise
            seen = {id(e)}
            while (e.__cause__ or e.__context__) is not None:     # the innermost cause
                e = e.__cause__ or e.__context__
                if id(e) in seen:
                    break
                seen.add(id(e))
            print(f"{what}: internal error: {type(e).__name__}: {one_line(e)} "
                  f"(MIRRORENV_DEBUG=1 shows the traceback)", file=sys.stderr)
            return 1
    except KeyboardInterrupt:      # a second Ctrl-C while reporting the first
        print(f"{what}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
