"""Guard against LLVM libraries that make Dr.Jit 1.5's LLVM backend abort.

Dr.Jit loads ``libLLVM.so`` at run time. With LLVM 14 and 15, Dr.Jit 1.5 emits IR
those versions cannot lower (``LLVM ERROR: Cannot select ... fminimum``) and the
process dies inside the first kernel compilation, with no Python exception. This
module inspects the loaded library *before* any kernel is compiled and raises a
:class:`LLVMError` that says what to install instead.
"""

from __future__ import annotations

import os
import glob
import sys

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: LLVM major versions observed to abort with Dr.Jit 1.5.
BROKEN_MAJORS = (14, 15)
#: The version the project installs and tests with (Debian's ``libllvm19``).
RECOMMENDED_MAJOR = 19
RECOMMENDED_PATH = "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"

FIX = (f"Install LLVM {RECOMMENDED_MAJOR} (Debian/Ubuntu: `apt-get install -y libllvm{RECOMMENDED_MAJOR}`) "
       f"and point Dr.Jit at it: `export DRJIT_LIBLLVM_PATH={RECOMMENDED_PATH}`.")


def select_llvm() -> str | None:
    """Point Dr.Jit at a usable system LLVM before it is imported.

    Dr.Jit picks the first ``libLLVM.so`` it finds, which on Debian 12 may be LLVM 14.
    When ``DRJIT_LIBLLVM_PATH`` is unset and Dr.Jit is not imported yet, set it to the
    newest installed LLVM 16-20 library. An explicit setting is always respected (and
    checked by :func:`check_llvm`). Returns the path chosen, or ``None``.
    """
    if os.environ.get("DRJIT_LIBLLVM_PATH") or "drjit" in sys.modules:
        return None
    for major in (19, 20, 18, 17, 16):
        for pattern in (f"/usr/lib/*/libLLVM-{major}.so*", f"/usr/lib/llvm-{major}/lib/libLLVM*.so*",
                        f"/usr/lib64/libLLVM-{major}.so*"):
            found = sorted(glob.glob(pattern))
            if found:
                os.environ["DRJIT_LIBLLVM_PATH"] = found[0]
                return found[0]
    return None


class LLVMError(RuntimeError):
    """The LLVM library Dr.Jit would use is missing or known to abort."""


def loaded_llvm_path() -> str | None:
    """Path of the ``libLLVM`` shared object mapped into this process, if any."""
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                if "libLLVM" in line:
                    return line.split(None, 5)[-1].strip()
    except OSError:
        pass
    return os.environ.get("DRJIT_LIBLLVM_PATH")


def llvm_version() -> tuple[int, int, int] | None:
    """Version of the LLVM library Dr.Jit loaded, or ``None`` when none loads."""
    import drjit as dr
    try:
        v = dr.detail.llvm_version()
    except Exception:  # Dr.Jit raises ImportError when libLLVM cannot be found
        return None
    # (-1, -1, -1): a library was found but Dr.Jit shut the backend down (LLVM < 15).
    if not v or v[0] < 0 or not dr.has_backend(dr.JitBackend.LLVM):
        return None
    return tuple(v)


def check_llvm() -> tuple[int, int, int]:
    """Raise :class:`LLVMError` unless Dr.Jit's LLVM is usable; return its version.

    Safe to call before any variant is set: it only queries the library version
    and compiles nothing.
    """
    v = llvm_version()
    requested = os.environ.get("DRJIT_LIBLLVM_PATH")
    if v is None:
        where = f" (DRJIT_LIBLLVM_PATH={requested!r})" if requested else ""
        raise LLVMError(f"mirrorenv: Dr.Jit could not load an LLVM library{where}. {FIX}")
    if v[0] in BROKEN_MAJORS:
        raise LLVMError(
            f"mirrorenv: Dr.Jit loaded LLVM {'.'.join(map(str, v))} from {loaded_llvm_path()}, "
            f"which makes Dr.Jit 1.5 abort when it compiles kernels (\"Cannot select ... fminimum\"). {FIX}")
    return v
