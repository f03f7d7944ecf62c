"""Ctrl-C during the command line's start-up.

Importing :mod:`mirrorenv` takes about a second (Mitsuba, Dr.Jit's LLVM backend, the
plugins' registration), before :func:`mirrorenv.cli.main` can catch anything: a Ctrl-C
then would print a Python traceback. When the process is the ``mirrorenv`` command
(the console script or ``python -m mirrorenv``), this module, imported first by the
package, records SIGINT instead of raising; :func:`finish`, the first thing ``main``
does, restores Python's handler and reports an interrupt that arrived meanwhile.
Imported as a library, nothing changes.
"""

from __future__ import annotations

import os
import signal
import sys

_interrupted = False
_installed = False


def _is_cli() -> bool:
    if os.path.basename(sys.argv[0] if sys.argv else "") == "mirrorenv":
        return True
    argv = list(getattr(sys, "orig_argv", []))
    return any(a == "-m" and b == "mirrorenv" for a, b in zip(argv, argv[1:]))


def _remember(signum, frame):
    global _interrupted
    _interrupted = True


def install() -> None:
    global _installed
    if _is_cli() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        try:
            signal.signal(signal.SIGINT, _remember)
            _installed = True
        except ValueError:          # not the main thread
            pass


def finish() -> bool:
    """Restore Python's SIGINT handler; True if a Ctrl-C came during start-up."""
    global _installed
    if _installed:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _installed = False
    return _interrupted


install()
