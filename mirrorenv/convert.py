"""Antialiased resampling between the three environment-map forms.

>>> from mirrorenv.convert import convert
>>> cube = convert(latlong, "latlong", "cube")              # (6, N, N, C), N = H/2
>>> sphere = convert(latlong, "latlong", "sphere", size=256)  # (256, 256, C)

Forms and array shapes (NumPy, float32, linear radiance, channels last):

* ``"latlong"``: ``(H, 2H, C)``, Mitsuba ``envmap``'s convention (centre +Z, +Y up).
* ``"cube"``: ``(6, N, N, C)``, OpenGL's faces +x, -x, +y, -y, +z, -z in OpenGL
  orientation; the cube frame is the local frame mirrored in x (see
  :mod:`mirrorenv.mapping`).
* ``"sphere"``: ``(N, N, C)``, GL_SPHERE_MAP, row 0 at the top, zeros outside the disk;
  ``sphere_orientation`` ``"opengl"`` (centre +Z, top +Y) or ``"blender"`` (Blender's
  Mirror Ball: centre -Y, top +Z).

Every destination texel is the average of ``samples x samples`` stratified
sub-texel points (a box filter over the texel, so never nearest-texel), each read
from the source with the *same* bilinear lookup the emitters use
(``mapping.*_bilinear_taps``). Sphere-map texels average only their sub-points inside
the disk (rim texels partly outside get the mean of the part inside); texels that do
not overlap the disk are 0. Negative source texels (the ringing of HDR compression,
present in real HDRIs) are clamped to 0 first. The solid angle of every texel is in
``mapping.latlong_texel_solid_angle``, ``cube_texel_solid_angle`` and
``sphere_texel_solid_angle``.

Default sizes keep a comparable angular resolution at the map's best-sampled point:
lat-long ``H`` -> cube ``N = H/2`` (90 degrees over N texels vs 180 over H rows) and
sphere ``N = H``; the inverses for the way back.
"""

from __future__ import annotations

import numpy as np

from . import mapping
from .errors import MirrorenvError

FORMS = ("latlong", "cube", "sphere")

#: Texels converted per Dr.Jit launch (bounds memory: ~100 bytes per sub-sample).
_CHUNK_SUBSAMPLES = 1 << 22


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------

def check_env(env, form: str, param: str = "env", channels=(1, 3, 4),
              allow_negative: bool = False) -> np.ndarray:
    """Validate an environment map array of ``form`` and return it as C-contiguous
    float32 with a channel axis.

    Raises :class:`MirrorenvError` naming ``param`` for a wrong rank or shape (lat-long
    must be ``(H, 2H, C)``, cube ``(6, N, N, C)``, sphere ``(N, N, C)``), an empty
    array, a channel count not in ``channels``, NaN/Inf or (unless
    ``allow_negative``) negative texels."""
    if form not in FORMS:
        raise MirrorenvError(f"{param}: unknown environment-map form {form!r}; "
                             f"use one of {', '.join(FORMS)}")
    try:
        a = np.asarray(env, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise MirrorenvError(f"{param}: not a numeric array ({e})") from None
    rank = 4 if form == "cube" else 3
    if a.ndim == rank - 1:
        a = a[..., None]
    if a.ndim != rank:
        raise MirrorenvError(f"{param}: a {form} map must have shape "
                             f"{_shape_phrase(form)}, got {a.shape}")
    if a.size == 0:
        raise MirrorenvError(f"{param}: empty {form} map (shape {a.shape})")
    if form == "cube" and (a.shape[0] != 6 or a.shape[1] != a.shape[2]):
        raise MirrorenvError(f"{param}: a cube map must have shape (6, N, N, C) "
                             f"(six square faces), got {a.shape}")
    if form == "sphere" and a.shape[0] != a.shape[1]:
        raise MirrorenvError(f"{param}: a sphere map must be square (N, N, C), got {a.shape}")
    if form == "latlong" and (a.shape[1] != 2 * a.shape[0] or a.shape[0] < 2):
        raise MirrorenvError(f"{param}: a lat-long map must have shape (H, 2H, C) with "
                             f"H >= 2, got {a.shape}")
    if a.shape[-1] not in channels:
        raise MirrorenvError(f"{param}: {a.shape[-1]} channels; expected "
                             f"{' or '.join(map(str, channels))}")
    if not np.all(np.isfinite(a)):
        raise MirrorenvError(f"{param}: contains NaN or Inf texels")
    if not allow_negative and np.any(a < 0):
        raise MirrorenvError(f"{param}: contains negative texels (min {float(a.min()):g}); "
                             f"radiance cannot be negative (clamp with np.maximum(x, 0))")
    return np.ascontiguousarray(a)


def _shape_phrase(form: str) -> str:
    return {"latlong": "(H, 2H, C)", "cube": "(6, N, N, C)", "sphere": "(N, N, C)"}[form]


# ---------------------------------------------------------------------------
# Lookups shared with the emitters
# ---------------------------------------------------------------------------

def lookup_taps(form: str, d_local, shape, sphere_orientation: str = "opengl"):
    """Bilinear taps of an environment map of ``form`` and array ``shape`` (without
    channels) for local directions ``d_local`` (``mi.Vector3f``). The emitters and
    the conversions use exactly these lookups."""
    if form == "latlong":
        h, w = shape[0], shape[1]
        return mapping.latlong_bilinear_taps(mapping.latlong_uv(d_local), w, h)
    if form == "cube":
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(d_local))
        return mapping.cube_bilinear_taps(face, uv, shape[1])
    st = mapping.sphere_map_st(mapping.local_to_sphere(d_local, sphere_orientation))
    return mapping.sphere_bilinear_taps(st, shape[0])


def _texel_directions(form: str, size: int, texel0: int, count: int, samples: int,
                      sphere_orientation: str):
    """Local directions of the ``samples^2`` sub-points of texels
    ``texel0 .. texel0 + count - 1`` (flat texel order of ``form``), texel-major.
    Returns ``(d_local, valid)``; ``valid`` is false for sphere sub-points outside
    the disk."""
    import drjit as dr
    import mitsuba as mi
    k = samples * samples
    idx = dr.arange(mi.UInt32, count * k)
    texel = texel0 + idx // k
    sub = idx % k
    ox = (mi.Float(sub % samples) + 0.5) / samples
    oy = (mi.Float(sub // samples) + 0.5) / samples
    if form == "latlong":
        h, w = size, 2 * size
        x, y = texel % w, texel // w
        u = (mi.Float(x) + ox) / w
        # row y owns v in [(y - 1/2)/(H-1), (y + 1/2)/(H-1)] clipped to [0, 1]
        v0 = dr.maximum((mi.Float(y) - 0.5) / (h - 1), 0.0)
        v1 = dr.minimum((mi.Float(y) + 0.5) / (h - 1), 1.0)
        # stratify in cos(theta) so the sub-points carry equal solid angle
        c0, c1 = dr.cos(dr.pi * v0), dr.cos(dr.pi * v1)
        v = dr.acos(dr.clip(c0 + (c1 - c0) * oy, -1.0, 1.0)) * dr.inv_pi
        return mapping.latlong_direction(mi.Point2f(u, v)), mi.Bool(True)
    if form == "cube":
        n = size
        face = texel // (n * n)
        rem = texel % (n * n)
        uv = mi.Point2f((mi.Float(rem % n) + ox) / n, (mi.Float(rem // n) + oy) / n)
        return mapping.cube_to_local(mapping.cube_direction(face, uv)), mi.Bool(True)
    n = size
    col, row = texel % n, texel // n
    st = mi.Point2f((mi.Float(col) + ox) / n, 1.0 - (mi.Float(row) + oy) / n)
    r, valid = mapping.sphere_map_direction(st)
    return mapping.sphere_to_local(r, sphere_orientation), valid


def _texel_count(form: str, size: int) -> int:
    return {"latlong": 2 * size * size, "cube": 6 * size * size, "sphere": size * size}[form]


def _out_shape(form: str, size: int, c: int) -> tuple:
    return {"latlong": (size, 2 * size, c), "cube": (6, size, size, c),
            "sphere": (size, size, c)}[form]


def _default_size(src: str, dst: str, shape) -> int:
    if src == "latlong":
        h = shape[0]
    elif src == "cube":
        h = 2 * shape[1]
    else:
        h = shape[0]
    size = {"latlong": h, "cube": h // 2, "sphere": h}[dst]
    return max(size, 2)


# ---------------------------------------------------------------------------
# Conversion
# ---------------------------------------------------------------------------

def convert(env: np.ndarray, src: str, dst: str, size: int | None = None, samples: int = 4,
            sphere_orientation: str = "opengl", progress: bool = True) -> np.ndarray:
    """Resample environment map ``env`` of form ``src`` into form ``dst``.

    ``src``, ``dst``: ``"latlong"``, ``"cube"`` or ``"sphere"`` (shapes in the module
    docstring; ``src == dst`` resamples to ``size``). ``size``: ``H`` for lat-long,
    ``N`` for cube and sphere (default: comparable resolution, see the module
    docstring). ``samples``: sub-points per texel *per axis* (``samples^2`` in all),
    a box filter over each destination texel. ``sphere_orientation``: world
    orientation of sphere maps, source or destination. Returns float32.
    """
    import drjit as dr
    import mitsuba as mi
    from .registry import set_variant
    if src not in FORMS:
        raise MirrorenvError(f"src: unknown form {src!r}; use one of {', '.join(FORMS)}")
    if dst not in FORMS:
        raise MirrorenvError(f"dst: unknown form {dst!r}; use one of {', '.join(FORMS)}")
    mapping.check_sphere_orientation(sphere_orientation, "sphere_orientation")
    # Real HDRIs carry tiny negative texels (compression ringing, e.g. -2e-3 in
    # Poly Haven's forest): they are clamped to 0, so that the result is a valid
    # emitter input.
    env = np.maximum(check_env(env, src, "env", channels=range(1, 1 << 16),
                               allow_negative=True), 0.0)
    if size is None:
        size = _default_size(src, dst, env.shape)
    if int(size) != size or size < (2 if dst == "latlong" else 1):
        raise MirrorenvError(f"size: must be a positive integer (>= 2 for lat-long), got {size}")
    if int(samples) != samples or samples < 1:
        raise MirrorenvError(f"samples: must be a positive integer, got {samples}")
    size, samples = int(size), int(samples)
    if mi.variant() is None:
        set_variant()

    c = env.shape[-1]
    src_shape = env.shape[:-1]
    planes = [mi.Float(np.ascontiguousarray(env[..., k]).ravel()) for k in range(c)]
    total = _texel_count(dst, size)
    k = samples * samples
    chunk = max(1, _CHUNK_SUBSAMPLES // k)
    out = np.zeros((total, c), np.float32)
    starts = range(0, total, chunk)
    from tqdm.auto import tqdm
    with dr.suspend_grad():
        for t0 in tqdm(starts, desc=f"{src}->{dst}", unit="chunk", delay=1.0,
                       disable=not progress or len(starts) < 2, leave=False):
            count = min(chunk, total - t0)
            d, valid = _texel_directions(dst, size, t0, count, samples, sphere_orientation)
            taps = lookup_taps(src, d, src_shape, sphere_orientation)
            w_valid = mi.Float(dr.select(valid, 1.0, 0.0))
            texel = dr.arange(mi.UInt32, count * k) // k
            nvalid = dr.zeros(mi.Float, count)
            dr.scatter_reduce(dr.ReduceOp.Add, nvalid, w_valid, texel)
            cols = []
            for plane in planes:
                v = mapping.gather_taps(mi.Float, plane, taps) * w_valid
                acc = dr.zeros(mi.Float, count)
                dr.scatter_reduce(dr.ReduceOp.Add, acc, v, texel)
                cols.append(acc)
            if dst == "sphere":
                # rim texels whose sub-points all miss the disk but which overlap it:
                # take the value at the rim (r -> -z) rather than leave a hole
                n = size
                tx = t0 + dr.arange(mi.UInt32, count)
                overlap = mapping.sphere_texel_in_disk(mi.Int32(tx % n), mi.Int32(tx // n), n)
                d_rim = mapping.sphere_to_local(mi.Vector3f(0, 0, -1), sphere_orientation)
                rim_taps = lookup_taps(src, dr.zeros(mi.Vector3f, count) + d_rim, src_shape,
                                       sphere_orientation)
                for j, plane in enumerate(planes):
                    rim = mapping.gather_taps(mi.Float, plane, rim_taps)
                    mean = cols[j] / dr.maximum(nvalid, 1.0)
                    cols[j] = dr.select(overlap, dr.select(nvalid > 0, mean, rim), 0.0)
            else:
                cols = [col / k for col in cols]
            out[t0:t0 + count] = np.stack([np.array(col) for col in cols], axis=-1)
    return out.reshape(_out_shape(dst, size, c))


def latlong_to_cube(env, size=None, samples=4):
    """:func:`convert` from lat-long ``(H, 2H, C)`` to cube ``(6, N, N, C)``."""
    return convert(env, "latlong", "cube", size, samples)


def cube_to_latlong(env, size=None, samples=4):
    """:func:`convert` from cube ``(6, N, N, C)`` to lat-long ``(H, 2H, C)``."""
    return convert(env, "cube", "latlong", size, samples)


def latlong_to_sphere(env, size=None, samples=4, sphere_orientation="opengl"):
    """:func:`convert` from lat-long ``(H, 2H, C)`` to sphere ``(N, N, C)``."""
    return convert(env, "latlong", "sphere", size, samples, sphere_orientation)


def sphere_to_latlong(env, size=None, samples=4, sphere_orientation="opengl"):
    """:func:`convert` from sphere ``(N, N, C)`` to lat-long ``(H, 2H, C)``."""
    return convert(env, "sphere", "latlong", size, samples, sphere_orientation)


def cube_to_sphere(env, size=None, samples=4, sphere_orientation="opengl"):
    """:func:`convert` from cube ``(6, N, N, C)`` to sphere ``(N, N, C)``."""
    return convert(env, "cube", "sphere", size, samples, sphere_orientation)


def sphere_to_cube(env, size=None, samples=4, sphere_orientation="opengl"):
    """:func:`convert` from sphere ``(N, N, C)`` to cube ``(6, N, N, C)``."""
    return convert(env, "sphere", "cube", size, samples, sphere_orientation)
