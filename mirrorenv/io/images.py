"""Reading and writing images: EXR (OpenEXR), Radiance HDR, PFM, PNG/JPEG, NumPy ``.npy``.

Conventions: arrays are ``(H, W, C)`` float32 in *linear* radiance, row 0 at the top.

=========  =========================================  ==========================================
format     reading                                    writing
=========  =========================================  ==========================================
``.exr``   OpenEXR; half or float channels R,G,B[,A]  float32, ZIP; R,G,B[,A], Y for one channel,
           or Y[,A] (one layer, e.g. ``diffuse.R``,   ``C0, C1, ...`` otherwise
           if the file has no unnamed layer)
``.hdr``   Radiance RGBE through ``mitsuba.Bitmap``   RGBE (8-bit mantissa, ~1% relative
                                                      precision), 3 channels; one channel is
                                                      stored grey; negative values clip to 0
``.pfm``   Portable Float Map (``PF`` RGB, ``Pf``     little-endian float32 (scale -1), rows
           grey), either byte order (scale < 0:       bottom to top, as Mitsuba and pbrt write
           little-endian), rows bottom to top,        it; 1 or 3 channels
           values times abs(scale) (as Mitsuba and
           pbrt read it)
``.png``   8- or 16-bit, grey/grey+alpha/RGB/RGBA/    8-bit sRGB after :func:`tonemap` (default:
``.jpg``   palette, sRGB-decoded to linear (alpha     exposure 0, ``clip`` to [0, 1]); alpha
           kept linear)                               stored linear (PNG)
``.npy``   the stored array (2-D or 3-D, numeric)     the array as float32
=========  =========================================  ==========================================

Every write is atomic: the image goes to a temporary file in the destination folder that
is renamed into place, so a failed write never leaves a partial file.

Every reading error is a :class:`~mirrorenv.runtime.errors.MirrorenvError` with a one-line message
that names the parameter and the file, e.g.
``filename 'sky.png': unreadable image (libpng: bad header)``.
:func:`mirrorenv.io.texels.check_texels` is the check every environment-map reader applies
on top: channel count, NaN/Inf and negative texels, zero size.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
import ctypes
import sys

import numpy as np
import OpenEXR

from ..runtime.errors import MirrorenvError, number, one_line, shown, where
from .texels import check_finite

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Extensions :func:`write_image` writes.
WRITE_EXTENSIONS = (".exr", ".hdr", ".pfm", ".png", ".jpg", ".jpeg", ".npy")
#: Extensions :func:`read_image` reads.
READ_EXTENSIONS = (".exr", ".hdr", ".pfm", ".png", ".jpg", ".jpeg", ".npy")
#: Extensions whose writes are display-referred (8-bit sRGB): :func:`tonemap` applies.
DISPLAY_EXTENSIONS = (".png", ".jpg", ".jpeg")


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding of values in [0, 1]."""
    x = np.asarray(x, dtype=np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding; input is clipped to [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055).astype(np.float32)


# ------------------------------------------------------------------------------------
# Tone mapping: linear radiance -> display values in [0, 1] (before the sRGB encoding)
# ------------------------------------------------------------------------------------

#: The operators of :func:`tonemap` (``--tonemap``).
TONEMAPS = ("clip", "reinhard", "aces")
#: The largest exposure in stops: 2^100 ~ 1.3e30 still scales float32 radiance (max
#: ~3.4e38) without overflow; beyond it every texel would be white or black anyway.
MAX_EXPOSURE = 100.0

#: Rec. 709 / sRGB luminance weights (ITU-R BT.709), for Reinhard's luminance.
LUMINANCE_709 = (0.2126, 0.7152, 0.0722)


def tonemap(image, exposure: float = 0.0, operator: str = "clip") -> np.ndarray:
    """Map linear radiance ``(H, W, C)`` to display-linear values in [0, 1].

    First the exposure: ``x * 2**exposure`` (``exposure`` in stops, EV). Then ``operator``:

    * ``"clip"``: ``min(x, 1)`` (what a plain sRGB write does);
    * ``"reinhard"``: Reinhard, Stark, Shirley and Ferwerda (2002), "Photographic Tone
      Reproduction for Digital Images", the global operator ``L_d = L / (1 + L)`` (their
      eq. 3) on the luminance ``L`` (Rec. 709 weights), colours scaled by ``L_d / L``
      (so hue and saturation stay); without the paper's automatic key scaling (eq. 2):
      ``exposure`` plays its role;
    * ``"aces"``: Narkowicz (2015), "ACES Filmic Tone Mapping Curve", the fit
      ``x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)`` of ACES's RRT+ODT per channel,
      pre-exposed as he published it (input 1 maps to ~0.8).

    Negative values are clipped to 0 and the result to [0, 1]. Single-channel images use
    the value as luminance; the channels beyond the first three (alpha) are the caller's.
    """
    if operator not in TONEMAPS:
        raise MirrorenvError(f"tonemap: must be one of {', '.join(TONEMAPS)}, got {shown(operator)}")
    exposure = float(exposure)
    if not (isinstance(exposure, (int, float, np.number)) and abs(exposure) <= MAX_EXPOSURE):
        raise MirrorenvError(f"exposure: must be a number of stops in [-{MAX_EXPOSURE:g}, "
                             f"{MAX_EXPOSURE:g}], got {number(exposure)}")
    x = np.maximum(np.asarray(image, dtype=np.float32), 0.0) * np.float32(2.0 ** exposure)
    if operator == "reinhard":
        lum = x @ np.float32(LUMINANCE_709) if x.shape[-1] == 3 else x[..., 0]
        x = x / (1.0 + lum)[..., None]
    elif operator == "aces":
        a, b, c, d, e = 2.51, 0.03, 2.43, 0.59, 0.14
        x = x * (a * x + b) / (x * (c * x + d) + e)
    return np.clip(x, 0.0, 1.0).astype(np.float32)


def check_display_options(path, exposure: float = 0.0, operator: str = "clip",
                          param: str = "output") -> None:
    """Refuse ``exposure``/``operator`` for an output that is not display-referred
    (``.exr``, ``.hdr``, ``.pfm``, ``.npy`` store linear radiance, which they would
    silently leave unchanged), an unknown operator and a non-finite exposure."""
    tonemap(np.zeros((1, 1, 1), np.float32), exposure, operator)   # validates both
    ext = Path(path).suffix.lower()
    if (exposure != 0 or operator != "clip") and ext not in DISPLAY_EXTENSIONS:
        raise MirrorenvError(f"{param} '{path}': exposure and tone mapping apply to "
                             f"{', '.join(DISPLAY_EXTENSIONS)} outputs; '{ext}' stores "
                             f"linear radiance")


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
        raise MirrorenvError(f"{param} '{path}': folder '{folder}' is not writable "
                             f"({e.strerror})") from None
    return path


# ------------------------------------------------------------------------------------
# Writing
# ------------------------------------------------------------------------------------

def as_hwc(image) -> np.ndarray:
    """``image`` as an ``(H, W, C)`` float32 array (a 2-D one gets a channel axis)."""
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[0] == 0 or a.shape[1] == 0 or a.shape[2] == 0:
        raise MirrorenvError(f"image: expected shape (H, W, C) with H, W, C > 0, got {a.shape}")
    return a


def _channel_names(c: int) -> list[str]:
    return {1: ["Y"], 3: ["R", "G", "B"], 4: ["R", "G", "B", "A"]}.get(
        c, [f"C{i}" for i in range(c)])


def _write_exr(path: str, a: np.ndarray) -> None:
    names = _channel_names(a.shape[2])
    channels = {n: np.ascontiguousarray(a[..., i]) for i, n in enumerate(names)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(path)


def _write_hdr(path: str, a: np.ndarray, final: Path) -> None:
    import mitsuba as mi
    c = a.shape[2]
    if c == 1:
        a = np.repeat(a, 3, axis=2)
    elif c != 3:
        raise MirrorenvError(f"image: cannot store {c} channels in '{final}' (Radiance HDR "
                             f"holds RGB only); use .exr or .npy")
    # RGBE has no sign bit: negative radiance cannot be represented.
    rgb = np.ascontiguousarray(np.maximum(a, 0.0), dtype=np.float32)
    mi.Bitmap(rgb, pixel_format=mi.Bitmap.PixelFormat.RGB).write(path)


def _write_pfm(path: str, a: np.ndarray, final: Path) -> None:
    # Portable Float Map: "PF" (RGB) or "Pf" (grey), "W H", then the scale whose sign
    # is the byte order (negative: little-endian) and whose magnitude multiplies the
    # data; rows from the bottom of the image to the top. Written as Mitsuba does.
    c = a.shape[2]
    if c not in (1, 3):
        raise MirrorenvError(f"image: cannot store {c} channels in '{final}' (PFM holds "
                             f"grey or RGB); use .exr or .npy")
    h, w = a.shape[:2]
    header = f"{'PF' if c == 3 else 'Pf'}\n{w} {h}\n-1\n".encode("ascii")
    with open(path, "wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(a[::-1], dtype="<f4").tobytes())


def _write_ldr(path: str, a: np.ndarray, final: Path, exposure: float = 0.0,
               operator: str = "clip") -> None:
    import mitsuba as mi
    c = a.shape[2]
    if c not in (1, 3, 4):
        raise MirrorenvError(f"image: cannot store {c} channels in '{final}'; use .exr or .npy")
    if c == 4 and final.suffix.lower() in (".jpg", ".jpeg"):
        raise MirrorenvError(f"image: cannot store an alpha channel in '{final}'; "
                             f"use .png, .exr or .npy")
    enc = np.array(a, dtype=np.float32)
    colour = slice(0, 3 if c >= 3 else 1)
    enc[..., colour] = linear_to_srgb(tonemap(a[..., colour], exposure, operator))
    if c == 4:  # alpha is linear coverage, not sRGB-encoded
        enc[..., 3] = np.clip(a[..., 3], 0, 1)
    u8 = np.round(enc * 255.0).astype(np.uint8)
    fmt = {1: mi.Bitmap.PixelFormat.Y, 3: mi.Bitmap.PixelFormat.RGB,
           4: mi.Bitmap.PixelFormat.RGBA}[c]
    mi.Bitmap(u8, pixel_format=fmt).write(path)


def write_file(tmp: str, a: np.ndarray, final: Path, exposure: float = 0.0,
               operator: str = "clip") -> None:
    """Write ``a`` to ``tmp`` in the format of ``final``'s extension (no renaming)."""
    ext = final.suffix.lower()
    if ext == ".exr":
        _write_exr(tmp, a)
    elif ext == ".hdr":
        _write_hdr(tmp, a, final)
    elif ext == ".pfm":
        _write_pfm(tmp, a, final)
    elif ext == ".npy":
        with open(tmp, "wb") as f:
            np.save(f, a)
    else:
        _write_ldr(tmp, a, final, exposure, operator)


def temp_beside(path: Path) -> str:
    """A fresh temporary file in ``path``'s folder with ``path``'s extension (so that
    writers that pick the format from the name write the right one), with the
    permissions of a newly created file (mkstemp's are 0600)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix,
                               dir=str(path.parent) if str(path.parent) else ".")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return tmp


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[str]:
    """Write a file atomically: yields a temporary name beside ``path`` (same
    extension) to write to; renamed onto ``path`` when the block succeeds, removed
    when it raises, so a failed write never leaves a partial file."""
    path = Path(path)
    tmp = temp_beside(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically (its folder created),
    flushed to disk before it is renamed into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=1)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
    return path


def write_image(path: str | os.PathLike, image, *, exposure: float = 0.0,
                tonemap: str = "clip") -> Path:
    """Write ``image`` (``(H, W, C)`` or ``(H, W)``, linear, NumPy or Mitsuba tensor)
    to ``path``, the format chosen by the extension (:data:`WRITE_EXTENSIONS`).

    ``.exr`` stores linear float32 (channels R,G,B[,A], Y for one channel); ``.hdr``
    stores RGBE (one channel as grey, negatives clipped to 0); ``.pfm`` stores float32
    (1 or 3 channels); ``.png`` and ``.jpg`` store the sRGB encoding of
    :func:`tonemap` (``exposure`` in stops, ``tonemap`` one of :data:`TONEMAPS`;
    default: clipped to [0, 1]); ``.npy`` stores the array. ``exposure`` and
    ``tonemap`` apply to PNG/JPEG only (an error for the linear formats). The write is
    atomic. Returns the path.
    """
    path = check_writable(path)
    check_display_options(path, exposure, tonemap)
    a = as_hwc(image)
    with atomic_output(path) as tmp:
        write_file(tmp, a, path, exposure, tonemap)
    return path


# ------------------------------------------------------------------------------------
# Reading
# ------------------------------------------------------------------------------------

def read_image(path: str | os.PathLike, param: str = "image") -> np.ndarray:
    """Read ``path`` as a linear float32 ``(H, W, C)`` array.

    EXR through OpenEXR (R,G,B[,A] or Y[,A] channels), Radiance ``.hdr`` through Mitsuba,
    ``.pfm`` (either byte order, times the header's ``abs(scale)``), PNG/JPEG (8 or 16 bit) decoded from sRGB to linear, ``.npy`` as stored. Raises
    :class:`MirrorenvError` naming ``param`` and the file when it is missing, not an
    image format listed in :data:`READ_EXTENSIONS`, unreadable or corrupt, zero-sized,
    or holds NaN/Inf. Channel counts and signs are not checked here: see
    :func:`mirrorenv.io.texels.check_texels`.
    """
    path = Path(path)
    ext = path.suffix.lower()
    subject = where(param, path)
    if path.is_dir():
        raise MirrorenvError(f"{subject}: is a folder, not an image file")
    if not path.is_file():
        raise MirrorenvError(f"{subject}: file not found")
    if ext not in READ_EXTENSIONS:
        raise MirrorenvError(f"{subject}: cannot read '{ext or 'no extension'}' files; "
                             f"use one of {', '.join(READ_EXTENSIONS)}")
    if not os.access(path, os.R_OK):
        raise MirrorenvError(f"{subject}: file is not readable (permission denied)")
    if path.stat().st_size == 0:
        raise MirrorenvError(f"{subject}: unreadable image (the file is empty)")
    try:
        if ext == ".exr":
            a = _read_exr(path)
        elif ext == ".npy":
            a = _read_npy(path)
        elif ext == ".pfm":
            a = _read_pfm(path)
        else:
            a = _read_bitmap(path, ext)
    except MirrorenvError as e:
        raise MirrorenvError(f"{subject}: {e}") from None
    except Exception as e:
        raise MirrorenvError(f"{subject}: unreadable image ({_reader_reason(e)})") from None
    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3:
        raise MirrorenvError(f"{subject}: expected an (H, W) or (H, W, C) image, got shape {a.shape}")
    if a.size == 0:
        raise MirrorenvError(f"{subject}: zero-sized image (shape {a.shape})")
    check_finite(a, param, path)
    return np.ascontiguousarray(a)


def _reader_reason(e: BaseException) -> str:
    """A short reason from a reader's exception: drop Mitsuba's ``[file.cpp:123]``
    prefixes and the repeated file name."""
    msg = one_line(e)
    msg = re.sub(r'"[^"]*"\s*:\s*', "", msg)
    return msg or type(e).__name__


def _read_npy(path: Path) -> np.ndarray:
    a = np.load(path, allow_pickle=False)
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "biuf":
        raise MirrorenvError(f"holds a {getattr(a, 'dtype', type(a))} array, not numbers")
    return a


def _read_pfm(path: Path) -> np.ndarray:
    """Portable Float Map, read as Mitsuba's and pbrt's readers do: ``PF``/``Pf``, width,
    height and scale separated by white space, one white-space byte, then float32 rows
    from the bottom up, little-endian when the scale is negative, times ``abs(scale)``."""
    raw = path.read_bytes()
    tokens, pos = [], 0
    while len(tokens) < 4:
        while pos < len(raw) and raw[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while pos < len(raw) and not raw[pos:pos + 1].isspace():
            pos += 1
        if start == pos or pos - start > 32:
            raise MirrorenvError("not a PFM file (truncated or malformed header)")
        tokens.append(raw[start:pos])
    pos += 1                                   # the single white-space byte
    magic = tokens[0]
    if magic not in (b"PF", b"Pf"):
        raise MirrorenvError(f"not a PFM file (starts with {magic[:8]!r}, expected PF or Pf)")
    try:
        w, h, scale = int(tokens[1]), int(tokens[2]), float(tokens[3])
    except ValueError:
        raise MirrorenvError("malformed PFM header (width, height, scale)") from None
    if w <= 0 or h <= 0:
        raise MirrorenvError(f"PFM size {w}x{h} is not positive")
    if scale == 0 or not np.isfinite(scale):
        raise MirrorenvError(f"PFM scale {tokens[3].decode(errors='replace')} is not a "
                             f"non-zero number")
    c = 3 if magic == b"PF" else 1
    need = w * h * c * 4
    if raw[pos - 1:pos + 1] == b"\r\n" and len(raw) - pos - 1 == need:
        pos += 1                               # a Windows line end after the scale
    if len(raw) - pos < need:
        raise MirrorenvError(f"truncated PFM data ({len(raw) - pos} of {need} bytes for "
                             f"{w}x{h}x{c})")
    dtype = "<f4" if scale < 0 else ">f4"
    a = np.frombuffer(raw, dtype=dtype, count=w * h * c, offset=pos).reshape(h, w, c)
    return (a[::-1] * np.float32(abs(scale))).astype(np.float32)


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


@contextmanager
def native_output_captured() -> Iterator[list]:
    """Capture what native libraries write to the process's stdout and stderr (file
    descriptors 1 and 2) inside the block: OpenEXR prints its own messages (and the
    Python binding a ``Warning:`` on stdout) for a corrupt file, before the exception
    that mirrorenv turns into one line. Yields a list that receives the text on exit."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    box: list[str] = []
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:            # no such descriptors (embedded): nothing to capture
        yield box
        return
    libc = ctypes.CDLL(None)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield box
        finally:
            libc.fflush(None)
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            box.append(tmp.read().decode("utf-8", "replace"))


def _native_reason(text: str) -> str:
    """The first message a native reader printed, without the file name it repeats."""
    for line in text.splitlines():
        line = line.strip()
        if line:
            line = re.sub(r"^\S+\.exr:\s*", "", line)
            line = re.sub(r"^\((EXR_ERR_\w+)\)\s*", "", line)
            return line.removeprefix("Warning: ")
    return ""


def _read_exr(path: Path) -> np.ndarray:
    with native_output_captured() as out:
        try:
            with OpenEXR.File(str(path), separate_channels=True) as f:
                ch = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
            failed = None
        except Exception as e:      # reported below, with what OpenEXR printed
            failed = e
    printed = out[0] if out else ""
    if failed is not None or "Exception raised" in printed or "EXR_ERR" in printed:
        reason = _native_reason(printed) or (_reader_reason(failed) if failed else "damaged file")
        raise MirrorenvError(f"unreadable image (truncated or corrupt EXR: {reason})")
    if not ch:
        raise MirrorenvError("the EXR file has no channels")
    if all(name.rpartition(".")[2] == "A" for name in ch):
        raise MirrorenvError(f"the EXR file holds only alpha ({', '.join(sorted(ch))}): no "
                             f"colour (R, G, B) or luminance (Y) channel")
    # Layers: 'diffuse.R' is channel 'R' of layer 'diffuse'; '' is the unnamed layer.
    layers: dict[str, dict[str, np.ndarray]] = {}
    for name, px in ch.items():
        layer, _, base = name.rpartition(".")
        layers.setdefault(layer, {})[base] = px
    sets = (["R", "G", "B", "A"], ["R", "G", "B"], ["Y", "A"], ["Y"])

    def pick(chans):
        for names in sets:
            if all(n in chans for n in names):
                return [chans[n] for n in names]
        return None

    planes = pick(layers.get("", {}))
    if planes is None:
        usable = {k: v for k, v in layers.items() if pick(v) is not None}
        if len(usable) == 1:
            planes = pick(next(iter(usable.values())))
        elif len(usable) > 1:
            raise MirrorenvError(f"ambiguous EXR layers {', '.join(sorted(usable))}; "
                                 f"expected one image")
        else:  # e.g. channels C0, C1, ... as write_image stores them
            planes = [ch[k] for k in sorted(ch, key=_natural_key)]
    shapes = {p.shape for p in planes}
    if len(shapes) != 1:
        raise MirrorenvError(f"EXR channels of different sizes {sorted(shapes)} "
                             f"(subsampled channels are not supported)")
    return np.stack(planes, axis=-1).astype(np.float32)


def _read_bitmap(path: Path, ext: str) -> np.ndarray:
    import mitsuba as mi
    bmp = mi.Bitmap(str(path))
    if ext == ".hdr":
        return np.array(bmp.convert(component_format=mi.Struct.Type.Float32, srgb_gamma=False))
    a = np.array(bmp)
    fmt = bmp.component_format()
    if fmt == mi.Struct.Type.UInt8:
        a = a.astype(np.float32) / 255.0
    elif fmt == mi.Struct.Type.UInt16:
        a = a.astype(np.float32) / 65535.0
    else:
        a = a.astype(np.float32)
    if not bmp.srgb_gamma():   # the file says it is linear already
        return a
    if a.ndim == 3 and a.shape[2] in (2, 4):   # keep alpha linear
        out = srgb_to_linear(a)
        out[..., -1] = a[..., -1]
        return out
    return srgb_to_linear(a)
