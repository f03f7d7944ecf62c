"""Reading a plugin's properties once, with one-line errors that name the property.

Every mirrorenv plugin reads its ``mi.Properties`` through these getters instead of
checking types by hand: each returns the value (or ``default`` when the property is
absent) and raises :class:`~mirrorenv.runtime.errors.MirrorenvError` with a message of the form
``"<name>: must be <what>, got <value>"``. ``consume=True`` removes the property after
reading it, for properties that a Mitsuba base class would otherwise read again
(``max_depth`` of ``ADIntegrator``).

>>> max_depth = props_int(props, "max_depth", 16, minimum=0, maximum=MAX_DEPTH)
>>> lookup = props_choice(props, "lookup", "fragment", ("fragment", "vertex"))
"""

from __future__ import annotations

import math

from ..runtime.errors import MirrorenvError, shown

_MISSING = object()


def _get(props, name, default, consume):
    if name not in props:
        return _MISSING if default is _MISSING else default, False
    value = props.get(name)
    if consume:
        del props[name]
    return value, True


def _bounds_text(minimum, maximum) -> str:
    if minimum is not None and maximum is not None:
        return f"in [{minimum:g}, {maximum:g}]"
    if minimum is not None:
        return f">= {minimum:g}"
    if maximum is not None:
        return f"<= {maximum:g}"
    return ""


def props_int(props, name: str, default, *, minimum=None, maximum=None,
              consume: bool = False, note: str = "") -> int:
    """An integer property (an integral float is accepted), within ``[minimum,
    maximum]`` where given. ``note`` is appended to a range error (why the bound)."""
    value, given = _get(props, name, default, consume)
    if not given:
        return value
    what = " ".join(("an integer", _bounds_text(minimum, maximum))).strip()
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value != int(value):
        raise MirrorenvError(f"{name}: must be {what}, got {shown(value)}")
    value = int(value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise MirrorenvError(f"{name}: must be {what}, got {value}" + (f" ({note})" if note else ""))
    return value


def props_float(props, name: str, default, *, minimum=None, maximum=None,
                positive: bool = False, consume: bool = False) -> float:
    """A finite float property; ``positive=True`` requires ``> 0``."""
    value, given = _get(props, name, default, consume)
    if not given:
        return value
    what = "a positive number" if positive else " ".join(
        ("a number", _bounds_text(minimum, maximum))).strip()
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MirrorenvError(f"{name}: must be {what}, got {shown(value)}")
    value = float(value)
    if (positive and not value > 0) or (minimum is not None and value < minimum) \
            or (maximum is not None and value > maximum):
        raise MirrorenvError(f"{name}: must be {what}, got {value:g}")
    return value


def props_bool(props, name: str, default, *, consume: bool = False) -> bool:
    """A boolean property."""
    value, given = _get(props, name, default, consume)
    if given and not isinstance(value, bool):
        raise MirrorenvError(f"{name}: must be a boolean, got {shown(value)}")
    return value


def props_string(props, name: str, default, *, consume: bool = False) -> str:
    """A string property."""
    value, given = _get(props, name, default, consume)
    if given and not isinstance(value, str):
        raise MirrorenvError(f"{name}: must be a string, got {shown(value)}")
    return value


def props_choice(props, name: str, default, choices, *, consume: bool = False):
    """A string property that must be one of ``choices`` (a tuple of names, or a dict
    mapping each name to the value returned: option strings mapped once)."""
    value = props_string(props, name, default, consume=consume)
    if value not in choices:
        raise MirrorenvError(f"{name}: must be one of {', '.join(map(repr, choices))}, "
                             f"got {shown(value)}")
    return choices[value] if isinstance(choices, dict) else value
