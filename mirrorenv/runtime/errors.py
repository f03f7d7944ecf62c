"""The one error module: the exception the library raises for bad input, and the
helpers that build every message (its subject, one line, native source positions
stripped).

Library functions name the Python parameter in their messages (``spp: must be ...``);
only :mod:`mirrorenv.commands` speaks in flags (``--spp: ...``). The command line
prints a :class:`MirrorenvError` on one line; any other exception is a bug and is
reported as an "internal error".
"""

from __future__ import annotations

import re


class MirrorenvError(ValueError):
    """Invalid user input: a file, a parameter or a value. The message names it."""


#: ``[parser.cpp:1718]``-style C++ (or Python) source positions and ``[Scene]``-style
#: class tags in Mitsuba's and Dr.Jit's messages: noise to a user.
SOURCE_POSITION = re.compile(r"\[[\w./\\-]+\.(?:cpp|cc|cxx|h|hpp|inl|py):\d+\]\s*"
                             r"|\[[A-Z]\w*\]\s*")


_TRACEBACK = "Traceback (most recent call last):"


def one_line(e: BaseException | str, keep_traceback: bool = False) -> str:
    """The text of ``e`` on one line (runs of white space, newlines included, become
    one space), with native source positions (:data:`SOURCE_POSITION`) removed and a
    Python traceback that Mitsuba embeds in its message (a plugin's error) cut off
    (unless ``keep_traceback``: to search it)."""
    text = str(e)
    msg = " ".join(SOURCE_POSITION.sub("", text).split())
    if _TRACEBACK in text and not keep_traceback:
        # What the traceback ends with is the plugin's own error: keep it, drop the rest.
        head = msg.split(_TRACEBACK, 1)[0].rstrip(": ")
        lines = [ln.strip() for ln in text.split(_TRACEBACK, 1)[1].splitlines() if ln.strip()]
        last = " ".join(SOURCE_POSITION.sub("", lines[-1]).split()) if lines else ""
        name, sep, rest = last.partition(": ")
        if sep and re.fullmatch(r"[\w.]+", name):
            last = rest if name.endswith("MirrorenvError") else f"{name.rsplit('.', 1)[-1]}: {rest}"
        msg = f"{head}: {last}" if head and last else head or last or msg
    return msg


def reason(e: BaseException) -> str:
    """``e`` as the reason part of a message: its one line, or its type's name when it
    has no text."""
    return one_line(e) or type(e).__name__


def where(param: str, path=None) -> str:
    """The subject of a message: ``param 'path'``, or just ``param``."""
    return f"{param} '{path}'" if path is not None else param


def number(x) -> str:
    """A number as a user wrote it (``nan``, ``1e+09``, ``3``), never a NumPy repr
    (``np.float64(nan)``)."""
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    return str(int(f)) if f.is_integer() and abs(f) < 1e15 else f"{f:g}"


def is_whole(x) -> bool:
    """Whether ``x`` is a whole number: an integer, or a finite float without a fraction
    (never a bool, NaN or a string), so that ``int(x)`` is safe and exact."""
    if isinstance(x, bool):
        return False
    try:
        return bool(float(x).is_integer() and int(x) == x)
    except (TypeError, ValueError, OverflowError):
        return False


def shown(value) -> str:
    """``value`` as a message shows it: numbers as written (:func:`number`), NumPy
    scalars and arrays as the Python values they hold (never ``np.float64(nan)``),
    sequences element by element, anything else as its ``repr``."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        try:
            value = value.tolist()       # NumPy scalars and arrays
        except Exception:
            pass
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, (int, float)):
        return number(value)
    if isinstance(value, (list, tuple)):
        inner = ", ".join(shown(v) for v in value)
        return f"[{inner}]" if isinstance(value, list) else f"({inner}{',' if len(value) == 1 else ''})"
    return repr(value)
