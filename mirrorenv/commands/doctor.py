"""``mirrorenv doctor``: report what mirrorenv runs on, and whether it would work.

Prints Python, mitsuba, drjit, the LLVM library Dr.Jit loads (version and path), the
variant, the thread count and the kernel cache folder; then compiles one tiny kernel
and registers the plugins. Exits non-zero when anything would fail, without letting
an unusable LLVM abort the process (it is checked before any kernel is compiled).
"""

from __future__ import annotations

import os
import platform
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from .. import __version__, data
from ..raster import gl_info
from ..rendering.registry import DEFAULT_VARIANT, failed, register, set_variant
from ..runtime.errors import MirrorenvError, one_line
from ..runtime.llvm import check_llvm, llvm_version, LLVMError, loaded_llvm_path
from .options import add_variant

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

NAME = "doctor"
ORDER = 90
HELP = "print versions, LLVM, variant, threads and kernel cache; non-zero if something would fail"


def add_arguments(p) -> None:
    add_variant(p)


def run(args) -> int:
    problems: list[str] = []

    def row(k, v):
        print(f"{k:<14}{v}")

    row("python", f"{platform.python_version()} ({sys.executable})")
    try:
        import drjit as dr
        import mitsuba as mi
        row("mitsuba", mi.__version__)
        row("drjit", dr.__version__)
    except Exception as e:  # pragma: no cover - broken installation
        row("mitsuba", f"not importable: {e}")
        return 1
    row("mirrorenv", __version__)
    v = llvm_version()
    row("llvm", f"{'.'.join(map(str, v)) if v else 'not found'} ({loaded_llvm_path() or 'no library'})")
    variant = args.variant or mi.variant() or DEFAULT_VARIANT
    row("variant", variant)
    row("threads", dr.thread_count())
    cache = os.environ.get("DRJIT_CACHE_DIR") or str(Path.home() / ".drjit")
    row("kernel cache", cache)
    try:  # the optional extra `batch` (mirrorenv batch); metadata only, no import
        row("dask", f"{version('distributed')} (mirrorenv batch)")
    except PackageNotFoundError:
        row("dask", "not installed (mirrorenv batch needs: pip install 'mirrorenv[batch]')")
    try:
        row("data", f"{len(data.hdris())} HDRIs, {len(data.scenes())} scenes ({data.DATA_DIR}, {data.scenes_dir()})")
        if not data.hdris() or not data.scenes():
            problems.append("mirrorenv: the bundled HDRIs or scenes are missing (a broken install)")
    except Exception as e:  # pragma: no cover - broken installation
        problems.append(f"mirrorenv: bundled data unreadable: {e}")
    if variant.startswith("llvm"):
        try:
            check_llvm()
        except LLVMError as e:
            problems.append(str(e))
    if variant.startswith("cuda") and not dr.has_backend(dr.JitBackend.CUDA):
        problems.append(f"mirrorenv: variant {variant} needs a CUDA device; none was found")
    if not problems:
        try:
            set_variant(variant)
            names = [k.split("/", 1)[1] for k in register()]
            x = dr.arange(mi.Float, 8) * 2.0   # compile and run one kernel
            dr.eval(x)
            row("plugins", ", ".join(names) or "none")
            row("kernel", "compiled and ran a test kernel")
            for key, err in failed.get(variant, {}).items():
                problems.append(f"mirrorenv: plugin {key} failed to register: {err}")
        except Exception as e:
            problems.append(f"mirrorenv: {type(e).__name__}: {e}")
    row("opengl", _opengl())
    for p in problems:
        print(f"mirrorenv doctor: error: {one_line(p)}", file=sys.stderr)
    print("status        " + ("FAIL" if problems else "ok"))
    return 1 if problems else 0


def _opengl() -> str:
    """The GL renderer mirrorenv.raster would use, or why there is none (never fails:
    OpenGL is the optional ``raster`` extra)."""
    try:
        return gl_info()
    except MirrorenvError as e:
        return f"not available ({one_line(e)})"
