"""Reference images: reading, checking against the sensors, per-pixel weights (alpha or
a mask image per view) and the camera response of photographs.

Camera response (``response``): a photograph stores ``c = f(k * L)`` in ``[0, 1]``
(``L`` radiance, ``k`` exposure, ``f`` the response). The fit inverts ``f`` on the
references and compares linear values:

* ``linear``: ``f(x) = x``.
* ``srgb``: IEC 61966-2-1, ``f^-1(c) = c / 12.92`` for ``c <= 0.04045``, else
  ``((c + 0.055) / 1.055)^2.4``.
* ``gamma``: ``f^-1(c) = c^gamma``.
* ``auto``: 8- and 16-bit files (PNG, JPEG) are sRGB (how :func:`mirrorenv.read_image`
  decodes them), floating-point files linear.

Pixels of an 8/16-bit file with a channel at the top code value (>= 254.5 / 255) are
clipped, their radiance unknown: their weight is 0.
"""

from __future__ import annotations

import os

import numpy as np

from ..io.images import linear_to_srgb, read_image, srgb_to_linear
from ..io.texels import check_finite
from ..runtime.errors import MirrorenvError

INTEGER_FILES = (".png", ".jpg", ".jpeg")


def _linearize(a, response, gamma, integer_file):
    # read_image already decodes 8/16-bit files with the sRGB curve: recover the codes
    codes = linear_to_srgb(a) if integer_file else a
    if response == "auto":
        response = "srgb" if integer_file else "linear"
    if response == "linear":
        return codes if integer_file else a
    if response == "srgb":
        return a if integer_file else srgb_to_linear(np.clip(a, 0, None))
    return np.power(np.clip(codes, 0, None), gamma)


def _read(ref, name):
    if isinstance(ref, (str, os.PathLike)):
        return (read_image(ref, name), f"{name} '{ref}'",
                os.fspath(ref).lower().endswith(INTEGER_FILES), ref)
    return np.asarray(ref, np.float32), name, False, None


def load_references(references, sensors, *, masks=None, response="auto", gamma=2.2,
                    param="references"):
    """Read and check the references against ``sensors`` (one each, in order).

    ``references``: ``(H, W, 1|3|4)`` arrays or image paths; a 4th channel (alpha) is a
    per-pixel weight. ``masks``: optional per view, a ``(H, W)`` / ``(H, W, C)`` array or
    image path whose first channel is the weight (0 drops the pixel). NaN/Inf, negative
    values and sizes other than the sensor's film are errors naming the input.
    Returns ``(images, weights)``: float32 ``(H, W, 3)`` linear radiance and ``(H, W)``.
    """
    if isinstance(references, (str, os.PathLike, np.ndarray)):
        references = [references]
    references = list(references)
    if len(references) != len(sensors):
        raise MirrorenvError(f"{param}: got {len(references)} image(s) but the scene has "
                             f"{len(sensors)} sensor(s) for them; give one per sensor, in "
                             "sensor order")
    if masks is not None:
        masks = list(masks) if not isinstance(masks, (str, os.PathLike, np.ndarray)) else [masks]
        if len(masks) != len(references):
            raise MirrorenvError(f"masks: got {len(masks)} mask(s) for {len(references)} "
                                 f"{param}; give one per view")
    images, weights = [], []
    for i, (ref, sensor) in enumerate(zip(references, sensors)):
        name = f"{param}[{i}]"
        a, where, integer_file, path = _read(ref, name)
        if a.ndim == 2:
            a = a[..., None]
        if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
            raise MirrorenvError(f"{where}: expected an (H, W, 3) RGB image, got shape {a.shape}")
        check_finite(a, name, path)
        w, h = (int(x) for x in sensor.film().crop_size())
        if a.shape[:2] != (h, w):
            raise MirrorenvError(f"{where}: size {a.shape[1]}x{a.shape[0]} but sensor {i} "
                                 f"renders {w}x{h}")
        weight = np.ones((h, w), np.float32)
        if a.shape[2] == 4:
            weight = np.clip(a[..., 3], 0, 1).astype(np.float32)
        rgb = np.repeat(a, 3, 2) if a.shape[2] == 1 else a[..., :3]
        if (rgb < 0).any():
            raise MirrorenvError(f"{where}: {int((rgb < 0).sum())} negative value(s); "
                                 "radiance must be >= 0")
        if integer_file:
            weight = weight * (linear_to_srgb(rgb).max(-1) < 254.5 / 255)   # clipped
        rgb = _linearize(rgb, response, gamma, integer_file)
        if masks is not None and masks[i] is not None:
            m = masks[i]
            mwhere = f"masks[{i}]"
            if isinstance(m, (str, os.PathLike)):
                mwhere = f"masks[{i}] '{m}'"
                m = read_image(m, f"masks[{i}]")
            m = np.asarray(m, np.float32)
            check_finite(m, f"masks[{i}]")
            if m.ndim == 3:
                m = m[..., 0]
            if m.shape != (h, w):
                raise MirrorenvError(f"{mwhere}: size {m.shape[1] if m.ndim > 1 else '?'}x"
                                     f"{m.shape[0]} but {name} is {w}x{h}")
            if (m < 0).any():
                raise MirrorenvError(f"{mwhere}: negative weights")
            weight = weight * m
        if not (weight > 0).any():
            raise MirrorenvError(f"{where}: every pixel has weight 0 (alpha, mask or "
                                 "clipping); nothing to fit")
        images.append(np.ascontiguousarray(rgb, np.float32))
        weights.append(np.ascontiguousarray(weight, np.float32))
    return images, weights
