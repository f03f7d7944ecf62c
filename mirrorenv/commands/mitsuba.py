"""Mitsuba's own command line, with mirrorenv's plugins: ``mirrorenv mitsuba`` or
``python -m mirrorenv.commands.mitsuba``.

Mitsuba's ``mitsuba`` command (the ``mitsuba`` script in the environment) starts the
C++ executable ``mitsuba/mitsuba`` in a new process, which knows only the C++ plugins:
a scene using ``mirror``, ``envmapping``, ``cubemap``, ``spheremap``, ``glass`` or
``blinnphong`` fails there with ``Plugin "mirror" not found!``, since Python plugins
exist only inside a Python process that registered them. The executable cannot be
called in-process, so this module is its ``main`` rewritten in Python on the same
library calls: it registers mirrorenv's plugins, then parses the same options and does
what the executable does:

==========================  =============================================================
``-m, --mode VARIANT``      variant (default as ``mitsuba``: ``cuda_ad_rgb`` where a CUDA
                            device exists, else ``llvm_ad_rgb``)
``-v, --verbose``           log level Debug; twice: Trace (default Info, as ``mitsuba``)
``-t, --threads N``         worker threads
``-D, --define KEY=VALUE``  the scene's ``$KEY`` (repeatable; an unused one is an error)
``-s, --sensor I``          sensor index (default 0)
``-a PATH1;PATH2``          append folders to the file resolver's search path
``-o, --output FILE``       output file; default: the scene file's name. As in
                            ``mitsuba``, the extension is replaced by the film's format
                            (``hdrfilm``: ``.exr``; ``-o out.png`` writes ``out.exr``)
``-O LEVEL``                JIT optimizations 0-5 (0 none, 1 merge functions, 2 constant
                            propagation, 3 value numbering, 4 call optimizations, 5 loop
                            optimizations; default 5)
``-S``                      print the generated IR
``-W``                      wavefront mode (evaluated loops; twice: calls too)
==========================  =============================================================

Several scene files render one after the other, each with the same options. Besides a
file, a scene may be the name of a bundled scene (``mirrorenv mitsuba teapot``); its
default output is then ``NAME.exr`` in the working directory. The package data folder
is on the resolver's path, so ``hdri/NAME.exr`` finds the bundled HDRIs. Unlike
``mitsuba``, an error is one line on stderr (``mirrorenv mitsuba: error: ...``) with exit
status 1, an output folder that is missing or not writable is reported before rendering,
and the film is written atomically (no partial file). Not supported:
``-V`` (the LLVM vector width; Dr.Jit picks this CPU's).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
import os
import tempfile

from ..data import find_scene, scenes_dir
from ..io.images import check_writable
from ..rendering import renderer
from ..rendering.envemitter import attach_scene_bounds
from ..rendering.registry import set_variant
from ..runtime.errors import MirrorenvError, one_line
from ..runtime.llvm import LLVMError
from .options import apply_threads, parse_defines

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

NAME = "mitsuba"
ORDER = 15
HELP = "Mitsuba's own command line and flags (-D, -s, -a, -v, -o ...), with the plugins"


def add_arguments(p) -> None:
    p.add_argument("args", nargs=argparse.REMAINDER, help="the arguments of `mitsuba`")


def run(args) -> int:
    return main(args.args)


PROG = "mirrorenv mitsuba"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, add_help=False, allow_abbrev=False,
        usage=f"{PROG} [options] <One or more scene XML files>",
        description="Mitsuba's own command line (the options of `mitsuba`), with "
                    "mirrorenv's Python plugins registered.")
    p.add_argument("-h", "--help", action="store_true", help="display this help text")
    p.add_argument("-m", "--mode", default=None, metavar="VARIANT",
                   help="variant (default: cuda_ad_rgb with a CUDA device, else llvm_ad_rgb)")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="be more verbose (can be given twice)")
    p.add_argument("-t", "--threads", type=int, default=None, metavar="COUNT",
                   help="render with COUNT threads")
    p.add_argument("-D", "--define", action="append", default=[], metavar="KEY=VALUE",
                   help='define a constant referenced as "$KEY" in the scene')
    p.add_argument("-s", "--sensor", type=int, default=0, metavar="INDEX",
                   help="index of the sensor to render with (default 0)")
    p.add_argument("-a", dest="paths", action="append", default=[], metavar="PATH1;PATH2",
                   help="add entries to the resource search path")
    p.add_argument("-o", "--output", default=None, metavar="FILENAME",
                   help="write the output image to FILENAME (extension: the film's format)")
    p.add_argument("-O", dest="optimize", type=int, default=None, metavar="[0-5]",
                   help="JIT optimization level (default 5)")
    p.add_argument("-S", dest="print_ir", action="store_true", help="print the IR")
    p.add_argument("-W", dest="wavefront", action="count", default=0,
                   help="wavefront mode (twice: calls too)")
    p.add_argument("-V", dest="vector_width", default=None, help=argparse.SUPPRESS)
    p.add_argument("scenes", nargs="*", metavar="SCENE", help="scene XML files")
    return p


def default_variant() -> str:
    """Mitsuba's default: the most capable RGB variant whose backend is available."""
    import drjit as dr
    try:
        if dr.has_backend(dr.JitBackend.CUDA):
            return "cuda_ad_rgb"
    except Exception:
        pass
    return "llvm_ad_rgb"


def output_path(scene_file: Path, output: str | None, bundled: bool) -> Path:
    """Where ``mitsuba`` writes: ``-o`` or the scene file's name, extension ``.exr``
    (the film then swaps in its own format's extension, e.g. ``.hdr`` for ``rgbe``)."""
    if output is not None:
        if not Path(output).name or Path(output).is_dir():
            raise MirrorenvError(f"-o '{output}': is a folder, not a file name")
        return Path(output).with_suffix(".exr")
    base = Path(scene_file.name) if bundled else scene_file
    return base.with_suffix(".exr")


def _apply_jit_options(args) -> None:
    import drjit as dr
    F = dr.JitFlag
    if args.optimize is not None:
        if not 0 <= args.optimize <= 5:
            raise MirrorenvError(f"-O: must be 0 to 5, got {args.optimize}")
        lev = args.optimize
        for flag, on in ((F.MergeFunctions, lev > 0), (F.ConstantPropagation, lev > 1),
                         (F.ValueNumbering, lev > 2), (F.OptimizeCalls, lev > 3),
                         (F.OptimizeLoops, lev > 4)):
            dr.set_flag(flag, on)
    if args.print_ir:
        dr.set_flag(F.PrintIR, True)
    if args.wavefront >= 1:
        dr.set_flag(F.SymbolicLoops, False)
    if args.wavefront >= 2:
        dr.set_flag(F.SymbolicCalls, False)


def _set_log_level(verbose: int) -> None:
    import drjit as dr
    import mitsuba as mi
    level = {0: mi.LogLevel.Info, 1: mi.LogLevel.Debug}.get(verbose, mi.LogLevel.Trace)
    mi.logger().set_log_level(level)
    jit = {0: dr.LogLevel.Warn, 1: dr.LogLevel.Info}.get(verbose, dr.LogLevel.Trace)
    dr.set_log_level(jit)


def render_file(path: Path, out: Path, sensor: int, defines: dict) -> Path:
    """Load ``path`` with ``defines``, render sensor ``sensor`` with the scene's own
    integrator, sampler and seed 0 (as ``mitsuba`` does), write the film to ``out``;
    returns the written file."""
    import mitsuba as mi
    what = f"scene '{path}'"
    scene = renderer.load_guarded(lambda: mi.load_file(str(path), **defines), what)
    if not isinstance(scene, mi.Scene):
        raise MirrorenvError(f"{what}: root element must be a <scene> tag")
    attach_scene_bounds(scene)
    sensors = scene.sensors()
    if not 0 <= sensor < len(sensors):
        raise MirrorenvError(f"-s: sensor index {sensor} is out of bounds "
                             f"({what} has {len(sensors)})")
    if scene.integrator() is None:
        raise MirrorenvError(f"{what}: no integrator specified")
    try:
        mi.render(scene, sensor=sensor)
    except MirrorenvError:
        raise
    except Exception as e:
        renderer.reraise_input_error(e)
        raise
    return _write_film(sensors[sensor].film(), out)


def _write_film(film, out: Path) -> Path:
    """Write the developed film as ``film.write`` does (its format decides the
    extension), atomically: into a temporary folder beside ``out``, then renamed."""
    import mitsuba as mi
    folder = out.parent if str(out.parent) else Path(".")
    with tempfile.TemporaryDirectory(prefix=f".{out.stem}.", dir=folder) as tmp:
        try:
            film.write(str(Path(tmp) / out.name))
        except Exception as e:
            raise MirrorenvError(f"-o '{out}': could not write ({one_line(e)})") from None
        written = sorted(Path(tmp).iterdir())
        if len(written) != 1:
            raise MirrorenvError(f"-o '{out}': the film wrote {len(written)} files")
        final = out.with_suffix(written[0].suffix)
        os.replace(written[0], final)
    mi.Log(mi.LogLevel.Info, f"Wrote \"{final}\".")
    return final


def main(argv: list[str] | None = None) -> int:
    """Run Mitsuba's command line on ``argv`` (default ``sys.argv[1:]``); returns the
    exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser()
    try:
        args = parser.parse_intermixed_args(argv)
    except SystemExit as e:          # argparse's usage errors (status 2)
        return int(e.code or 0)
    try:
        return _run(args, parser)
    except (MirrorenvError, LLVMError, OSError) as e:
        msg = one_line(e)
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


def _run(args, parser) -> int:
    if args.help or not args.scenes:
        parser.print_help()
        return 0
    if args.vector_width is not None:
        raise MirrorenvError("-V: not supported by mirrorenv mitsuba (Dr.Jit picks the "
                             "LLVM vector width of this CPU)")
    set_variant(args.mode or default_variant())
    import drjit as dr
    import mitsuba as mi
    _set_log_level(args.verbose)
    apply_threads(args.threads, "-t")
    defines = parse_defines(args.define)
    fr = mi.file_resolver()
    have = {str(fr[i]) for i in range(len(fr))}
    for entry in args.paths:
        for p in filter(None, entry.split(";")):
            if not Path(p).is_dir():
                raise MirrorenvError(f"-a '{p}': folder not found")
            if p not in have:
                fr.append(p)
                have.add(p)
    _apply_jit_options(args)
    mi.Log(mi.LogLevel.Info, f"Rendering using the \"{mi.variant()}\" variant.")
    for arg in args.scenes:
        path = find_scene(arg)
        bundled = not Path(arg).exists() and path.parent == scenes_dir()
        out = output_path(path, args.output, bundled)
        check_writable(out, "-o")      # before rendering: folder exists and is writable
        render_file(path, out, args.sensor, defines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
