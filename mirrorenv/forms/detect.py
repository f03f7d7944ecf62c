"""The form of an environment map told from its array's shape (:func:`detect_form`),
asked of every registered form."""

from __future__ import annotations

from ..io.cubelayouts import aspect_ratio, expected_ratios
from ..runtime.errors import MirrorenvError, where
from . import form_class, names


def detect_form(shape, param: str = "image", path=None) -> str:
    """The environment-map form of an array of ``shape`` (asked of every registered
    form, :mod:`mirrorenv.forms`): ``"cube"`` for ``(6, N, N, C)`` or an image of
    aspect ratio 4:3, 3:4, 6:1 or 1:6; ``"latlong"`` for 2:1; ``"sphere"`` for 1:1.
    ``shape`` is ``(H, W)``, ``(H, W, C)`` or ``(6, N, N, C)``. Raises
    :class:`MirrorenvError` for any other shape."""
    shape = tuple(int(s) for s in shape)
    subject = where(param, path)
    if len(shape) == 4:
        for name in names():
            if form_class(name).resolution_of(shape) is not None:
                return name
        raise MirrorenvError(f"{subject}: shape {shape} is not cube faces (6, N, N, C)")
    if len(shape) not in (2, 3):
        raise MirrorenvError(f"{subject}: expected an (H, W, C) image, got shape {shape}")
    h, w = shape[:2]
    if h == 0 or w == 0:
        raise MirrorenvError(f"{subject}: zero-sized image (shape {shape})")
    for name in names():
        if form_class(name).matches_image(h, w):
            return name
    raise MirrorenvError(f"{subject}: aspect ratio {aspect_ratio(w, h)} ({w}x{h}) is not an "
                         f"environment map (expected 2:1 latlong, 1:1 sphere, or a cube "
                         f"layout {expected_ratios()})")
