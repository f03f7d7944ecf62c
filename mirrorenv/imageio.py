"""Reading and writing images: EXR (OpenEXR), Radiance HDR, PNG/JPEG, NumPy ``.npy``.

Conventions: arrays are ``(H, W, C)`` float32 in *linear* radiance, row 0 at the top.
PNG and JPEG are sRGB-encoded on disk: they are decoded to linear on reading and
clipped to [0, 1] and sRGB-encoded on writing. Every write is atomic: the image goes to
a temporary file in the destination folder that is renamed into place, so a failed
write never leaves a partial file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import MirrorenvError

#: Extensions :func:`write_image` writes.
WRITE_EXTENSIONS = (".exr", ".png", ".jpg", ".jpeg", ".npy")
#: Extensions :func:`read_image` reads.
READ_EXTENSIONS = (".exr", ".hdr", ".png", ".jpg", ".jpeg", ".npy")


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding of values in [0, 1]."""
    x = np.asarray(x, dtype=np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding; input is clipped to [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055).astype(np.float32)


def check_writable(path: str | os.PathLike, param: str = "output") -> Path:
    """Validate an output path before any work is done: known extension, existing and
    writable folder. Raises :class:`MirrorenvError` naming ``param`` and the path."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITE_EXTENSIONS:
        raise MirrorenvError(f"{param} '{path}': cannot write '{ext or 'no extension'}' files; "
                             f"use one of {', '.join(WRITE_EXTENSIONS)}")
    folder = path.parent if str(path.parent) else Path(".")
    if folder.exists() and not folder.is_dir():
        raise MirrorenvError(f"{param} '{path}': '{folder}' is not a folder")
    if not folder.is_dir():
        raise MirrorenvError(f"{param} '{path}': folder '{folder}' does not exist")
    if path.is_dir():
        raise MirrorenvError(f"{param} '{path}': is a folder")
    # os.access() says yes to root on read-only mounts: try creating a file instead.
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".probe", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise MirrorenvError(f"{param} '{path}': folder '{folder}' is not writable ({e.strerror})") from None
    return path


def _as_hwc(image) -> np.ndarray:
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise MirrorenvError(f"image: expected shape (H, W, C), got {a.shape}")
    return a


def _channel_names(c: int) -> list[str]:
    return {1: ["Y"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}.get(
        c, [f"C{i}" for i in range(c)])


def _write_exr(path: str, a: np.ndarray) -> None:
    import OpenEXR
    names = _channel_names(a.shape[2])
    channels = {n: np.ascontiguousarray(a[..., i]) for i, n in enumerate(names)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(path)


def _write_ldr(path: str, a: np.ndarray) -> None:
    import mitsuba as mi
    c = a.shape[2]
    if c not in (1, 3, 4):
        raise MirrorenvError(f"image: cannot store {c} channels in '{path}'; use .exr or .npy")
    enc = linear_to_srgb(a)
    if c == 4:  # alpha is linear coverage, not sRGB-encoded
        enc[..., 3] = np.clip(a[..., 3], 0, 1)
    u8 = np.round(enc * 255.0).astype(np.uint8)
    fmt = {1: mi.Bitmap.PixelFormat.Y, 3: mi.Bitmap.PixelFormat.RGB,
           4: mi.Bitmap.PixelFormat.RGBA}[c]
    mi.Bitmap(u8, pixel_format=fmt).write(path)


def write_image(path: str | os.PathLike, image) -> Path:
    """Write ``image`` (``(H, W, C)`` or ``(H, W)``, linear, NumPy or Mitsuba tensor)
    to ``path``, the format chosen by the extension (:data:`WRITE_EXTENSIONS`).

    ``.exr`` stores linear float32 (channels R,G,B[,A], Y for one channel); ``.png`` and
    ``.jpg`` store the sRGB encoding clipped to [0, 1]; ``.npy`` stores the array.
    The write is atomic. Returns the path.
    """
    path = check_writable(path)
    a = _as_hwc(image)
    ext = path.suffix.lower()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=ext, dir=path.parent or ".")
    os.close(fd)
    try:
        if ext == ".exr":
            _write_exr(tmp, a)
        elif ext == ".npy":
            with open(tmp, "wb") as f:
                np.save(f, a)
        else:
            _write_ldr(tmp, a)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_image(path: str | os.PathLike, param: str = "image") -> np.ndarray:
    """Read ``path`` as a linear float32 ``(H, W, C)`` array.

    EXR through OpenEXR (R,G,B[,A] or Y channels), Radiance ``.hdr`` through Mitsuba,
    PNG/JPEG decoded from sRGB to linear, ``.npy`` as stored. Raises
    :class:`MirrorenvError` naming ``param`` and the file when it is missing, unreadable,
    empty, or holds NaN/Inf.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if not path.is_file():
        raise MirrorenvError(f"{param} '{path}': file not found")
    if ext not in READ_EXTENSIONS:
        raise MirrorenvError(f"{param} '{path}': cannot read '{ext or 'no extension'}' files; "
                             f"use one of {', '.join(READ_EXTENSIONS)}")
    try:
        if ext == ".exr":
            a = _read_exr(path)
        elif ext == ".npy":
            a = np.load(path, allow_pickle=False)
        else:
            a = _read_bitmap(path, ext)
    except MirrorenvError:
        raise
    except Exception as e:
        raise MirrorenvError(f"{param} '{path}': unreadable image ({type(e).__name__}: {e})") from None
    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.size == 0:
        raise MirrorenvError(f"{param} '{path}': expected a non-empty (H, W, C) image, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MirrorenvError(f"{param} '{path}': contains NaN or Inf values")
    return a


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = {k: v.pixels for k, v in f.channels().items()}
    for names in (["R", "G", "B", "A"], ["R", "G", "B"], ["Y"]):
        if all(n in ch for n in names):
            return np.stack([ch[n] for n in names], axis=-1).astype(np.float32)
    keys = sorted(ch)
    return np.stack([ch[k] for k in keys], axis=-1).astype(np.float32)


def _read_bitmap(path: Path, ext: str) -> np.ndarray:
    import mitsuba as mi
    bmp = mi.Bitmap(str(path))
    if ext == ".hdr":
        return np.array(bmp.convert(component_format=mi.Struct.Type.Float32, srgb_gamma=False))
    a = np.array(bmp).astype(np.float32)
    a = a / (65535.0 if bmp.component_format() == mi.Struct.Type.UInt16 else 255.0)
    if a.ndim == 3 and a.shape[2] in (2, 4):   # keep alpha linear
        out = srgb_to_linear(a)
        out[..., -1] = a[..., -1]
        return out
    return srgb_to_linear(a)
