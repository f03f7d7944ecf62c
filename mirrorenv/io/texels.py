"""The one texel check (:func:`check_texels`) and the phrases its messages are made of.

Every reader, converter and emitter applies :func:`check_texels` to the texels it takes
(channel count, NaN/Inf, the negative-texel policy :data:`NEGATIVE_TOLERANCE`); a form
checks the shape first (:meth:`mirrorenv.forms.Form.validate`). Arrays are NumPy,
``(H, W, C)`` or ``(..., H, W, C)`` (cube faces ``(6, N, N, C)``).
"""

from __future__ import annotations

import numpy as np

from ..runtime.errors import MirrorenvError, one_line, where

#: THE negative-texel policy of mirrorenv (every reader, converter and emitter applies
#: it through :func:`check_texels`): negative texels down to this fraction of the
#: array's mean absolute value are the ringing that lossy HDR compression leaves (Poly
#: Haven's HDRIs carry texels down to -1.4 % of their mean) and are clamped to 0;
#: anything more negative is an error (radiance cannot be negative).
NEGATIVE_TOLERANCE = 0.05


def count_phrase(channels) -> str:
    """``(1, 3, 4)`` -> ``"1, 3 or 4"``."""
    channels = tuple(channels)
    if len(channels) == 1:
        return str(channels[0])
    return ", ".join(map(str, channels[:-1])) + f" or {channels[-1]}"


def texel_count_phrase(mask: np.ndarray) -> str:
    """``"3 texels"``: how many texels (pixels; any channel) ``mask`` marks."""
    n = int(mask.any(axis=-1).sum()) if mask.ndim >= 3 else int(mask.sum())
    return f"{n} texel{'s' if n != 1 else ''}"


def index_phrase(idx, ndim: int) -> str:
    """Where texel ``idx`` of an ``ndim``-D array is: ``"face 2, row 3, column 4"``."""
    idx = [int(i) for i in idx]
    if ndim == 4:
        return f"face {idx[0]}, row {idx[1]}, column {idx[2]}"
    if ndim >= 2:
        return f"row {idx[0]}, column {idx[1]}"
    return f"index {idx[0]}"


def check_finite(a: np.ndarray, param: str = "image", path=None) -> None:
    """Raise :class:`MirrorenvError` if ``a`` (``(..., H, W, C)``) holds NaN or Inf,
    naming how many texels and where the first one is."""
    bad = ~np.isfinite(a)
    if bad.any():
        kinds = [k for k, m in (("NaN", np.isnan(a)), ("Inf", np.isinf(a))) if m.any()]
        raise MirrorenvError(f"{where(param, path)}: {texel_count_phrase(bad)} with "
                             f"{'/'.join(kinds)} values, first at "
                             f"{index_phrase(np.argwhere(bad)[0], a.ndim)}")


def check_texels(a, param: str = "data", path=None, channels=(1, 3, 4),
                 negative_tolerance: float = NEGATIVE_TOLERANCE) -> np.ndarray:
    """Check texel values and return them as C-contiguous float32 (a copy if clamped).

    ``a``: ``(H, W)``, ``(H, W, C)`` or ``(..., H, W, C)`` (cube faces ``(6, N, N, C)``).
    A 2-D array gets a channel axis. Raises :class:`MirrorenvError`, naming ``param``
    and ``path`` (when given), for a non-numeric or zero-sized array, a channel count
    not in ``channels`` (``None``: any), NaN/Inf, and negative texels beyond the
    policy of :data:`NEGATIVE_TOLERANCE` (those within it are clamped to 0;
    ``negative_tolerance=0`` rejects every negative value). Shapes are the form's to
    check (:meth:`mirrorenv.forms.Form.validate`)."""
    subject = where(param, path)
    try:
        a = np.asarray(a, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise MirrorenvError(f"{subject}: not a numeric image ({one_line(e)})") from None
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim < 3:
        raise MirrorenvError(f"{subject}: expected an (H, W, C) image, got shape {a.shape}")
    if a.size == 0:
        raise MirrorenvError(f"{subject}: zero-sized image (shape {a.shape})")
    c = a.shape[-1]
    if channels is not None and c not in tuple(channels):
        raise MirrorenvError(f"{subject}: wrong channel count {c} "
                             f"(expected {count_phrase(channels)})")
    check_finite(a, param, path)
    neg = a < 0
    if neg.any():
        lo = float(a.min())
        if -lo > negative_tolerance * float(np.abs(a).mean()):
            raise MirrorenvError(f"{subject}: {texel_count_phrase(neg)} with negative values "
                                 f"(min {lo:.4g}), first at "
                                 f"{index_phrase(np.argwhere(neg)[0], a.ndim)}; "
                                 f"radiance must be >= 0")
        a = np.maximum(a, 0.0)
    return np.ascontiguousarray(a)
