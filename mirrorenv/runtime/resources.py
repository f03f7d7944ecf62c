"""Refusing work that cannot fit, before it starts.

Every command estimates the memory its largest step needs (:func:`render_bytes`,
:func:`convert_bytes`, :func:`capture_bytes`) and calls :func:`check`, which raises a
one-line :class:`~mirrorenv.runtime.errors.MirrorenvError` when the estimate exceeds the memory
this process can still get (:func:`available_bytes`: ``MemAvailable`` of
``/proc/meminfo``, and the room left under an address-space limit ``ulimit -v``), or
when one Dr.Jit kernel would need more than :data:`MAX_LANES` lanes. Work that can be
split is split instead (renders go in passes of ~1M samples, conversions in chunks), so
that only what cannot be split counts: the image itself, one pass, one chunk.

The estimates are deliberately simple and on the generous side (bytes per sample or
texel measured on this project's scenes, rounded up); the point is to refuse a
``-D res=1000000`` in a millisecond with a clear message instead of a segfault, an
``_ArrayMemoryError`` traceback or a machine swapping for minutes.
"""

from __future__ import annotations

import os

from .errors import MirrorenvError

#: Dr.Jit's limit on the width of one kernel (its variable sizes are 32-bit).
MAX_LANES = 2 ** 32 - 1

#: Bytes one Monte Carlo sample of a render pass holds while it is traced and splatted
#: (ray, sampler state, throughput, radiance, the film channels of the ordered splat).
#: Measured: ``-D res=3000 -D spp=1`` of scenes/cubemap.xml (9M samples in one pass)
#: peaks at 1.2 GB resident, ~100 B per sample and pixel above the loaded scene.
BYTES_PER_SAMPLE = 128

#: Bytes per film pixel held across a render: the image block (RGB, alpha, weight,
#: border), the film's storage, the developed tensor, the accumulated passes, the NumPy
#: copy and the file encoder's buffer (~20 floats).
BYTES_PER_PIXEL = 80

#: Bytes per output texel of ``convert`` (float32 channels, the chunk output, the
#: reshaped copy and the file encoder) and per sub-sample of one chunk.
BYTES_PER_TEXEL = 48
BYTES_PER_SUBSAMPLE = 64


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _address_space_left() -> int | None:
    """Room left under ``RLIMIT_AS`` (``ulimit -v``), or None without a limit."""
    try:
        import resource
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return None
    if soft == resource.RLIM_INFINITY or soft <= 0:
        return None
    used = 0
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    return max(0, soft - used)


def available_bytes() -> int | None:
    """Memory this process can still allocate: the smaller of the system's available
    memory and the room under an address-space limit (None if neither is known).
    ``MIRRORENV_MEMORY_LIMIT`` (bytes; suffixes K, M, G) caps it further."""
    values = [v for v in (_meminfo_available(), _address_space_left(), _env_limit())
              if v is not None]
    return min(values) if values else None


def _env_limit() -> int | None:
    text = os.environ.get("MIRRORENV_MEMORY_LIMIT", "").strip().upper()
    if not text:
        return None
    scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(text[-1], 1)
    try:
        return int(float(text.rstrip("KMG")) * scale)
    except ValueError:
        return None


def format_bytes(n: float) -> str:
    for unit, size in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def check(what: str, nbytes: float, lanes: float = 0, hint: str = "") -> None:
    """Raise :class:`MirrorenvError` ``"WHAT: needs ~X GiB of memory, Y GiB available"``
    when ``nbytes`` exceeds :func:`available_bytes`, or when ``lanes`` (the width of
    the largest kernel) exceeds :data:`MAX_LANES`. ``hint``: what to change."""
    tail = f"; {hint}" if hint else ""
    if lanes > MAX_LANES:
        raise MirrorenvError(f"{what}: needs {lanes:.3g} lanes in one kernel, more than "
                             f"Dr.Jit's 2^32{tail}")
    avail = available_bytes()
    if avail is not None and nbytes > avail:
        raise MirrorenvError(f"{what}: needs ~{format_bytes(nbytes)} of memory, "
                             f"{format_bytes(avail)} available{tail}")


def render_bytes(width: int, height: int, channels: int, samples_per_pass: int) -> float:
    """Estimated peak bytes of a render of a ``width x height`` film with
    ``channels`` block channels, ``samples_per_pass`` samples in its largest pass."""
    pixels = float(width) * float(height)
    return pixels * (BYTES_PER_PIXEL + 8 * channels) + float(samples_per_pass) * BYTES_PER_SAMPLE


def check_render(width: int, height: int, spp: int, passes: int, channels: int = 5,
                 what: str = "render") -> None:
    """Refuse a render whose image or largest pass cannot fit (see :func:`check`)."""
    per_pass = -(-int(spp) // int(passes)) * float(width) * float(height)
    check(f"{what} {width}x{height} at {spp} spp",
          render_bytes(width, height, channels, per_pass), lanes=per_pass,
          hint="lower the resolution or the samples per pixel")


def check_convert(texels: int, channels: int, samples: int, chunk_subsamples: int,
                  hint: str = "lower the size or the samples") -> float:
    """Refuse a conversion to ``texels`` output texels at ``samples^2`` sub-samples
    each (chunks of ``chunk_subsamples``, at least one texel). Returns the bytes."""
    k = float(samples) ** 2
    chunk = max(float(chunk_subsamples), k)       # a chunk holds at least one texel
    nbytes = float(texels) * (BYTES_PER_TEXEL + 4 * channels) + chunk * BYTES_PER_SUBSAMPLE
    check(f"conversion to {texels:.3g} texels at {samples}x{samples} samples", nbytes,
          lanes=chunk, hint=hint)
    return nbytes


def check_capture(size: int, samples: int, channels: int, photo_bytes: int = 0,
                  hint: str = "lower the size or the samples") -> float:
    """Refuse a capture to an ``size x size`` map at ``samples^2`` sub-samples per
    texel (the resampler works on rows of ``size * samples^2`` sub-samples at least)."""
    n, s = float(size), float(samples)
    row = n * s * s                                # sub-samples of one texel row
    chunk = max(float(1 << 20), row)
    nbytes = n * n * (16 + 4 * channels) * 2 + chunk * (48 + 8 * channels) + photo_bytes
    check(f"capture to {size}x{size} at {samples}x{samples} samples", nbytes,
          hint=hint)
    return nbytes
