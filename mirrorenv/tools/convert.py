"""Antialiased resampling between the three environment-map forms.

>>> from mirrorenv.tools.convert import convert
>>> cube = convert(latlong, "latlong", "cube")              # (6, N, N, C), N = H/2
>>> sphere = convert(latlong, "latlong", "sphere", size=256)  # (256, 256, C)

Forms and array shapes (NumPy, float32, linear radiance, channels last):

* ``"latlong"``: ``(H, 2H, C)``, Mitsuba ``envmap``'s convention (centre +Z, +Y up).
* ``"cube"``: ``(6, N, N, C)``, OpenGL's faces +x, -x, +y, -y, +z, -z in OpenGL
  orientation; the cube frame is the local frame mirrored in x (see
  :mod:`mirrorenv.forms.mapping`).
* ``"sphere"``: ``(N, N, C)``, GL_SPHERE_MAP, row 0 at the top, zeros outside the disk;
  ``sphere_orientation`` ``"opengl"`` (centre +Z, top +Y, right +X), ``"blender"``
  (Blender's Mirror Ball, centre -Y, top +Z, right +X in Blender's Z-up world, which
  is centre -X, top +Y, right +Z in Mitsuba's: the ball is upright in Blender) or
  ``"skylibs"`` (skylibs' ``sphere``: the OpenGL ball mirrored left-right).
* ``"angular"``: ``(N, N, C)``, Debevec's angular map (light probe), same disk and
  orientations as the sphere (:mod:`mirrorenv.forms.angular`).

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
from tqdm.auto import tqdm

from .. import forms
from ..forms import mapping
from ..runtime.errors import MirrorenvError

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: The forms :func:`convert` converts between (the registry's names).
FORMS = forms.names()

#: Texels converted per Dr.Jit launch (bounds memory: ~100 bytes per sub-sample).
CHUNK_SUBSAMPLES = 1 << 22


# ---------------------------------------------------------------------------

def check_env(env, form: str, param: str = "env", channels=(1, 3, 4),
              allow_negative: bool = False) -> np.ndarray:
    """:func:`mirrorenv.forms.validate` under its old name: ``env`` checked as texels
    of ``form`` (shape, channels, NaN/Inf, the one negative-texel policy); returns
    float32 with a channel axis. ``allow_negative`` passes any negative value through
    (for callers that clamp themselves)."""
    return forms.validate(form, env, param, channels=channels,
                          negative_tolerance=np.inf if allow_negative else forms.NEGATIVE_TOLERANCE)


# ---------------------------------------------------------------------------
# Lookups shared with the emitters
# ---------------------------------------------------------------------------

def lookup_taps(form: str, d_local, shape, sphere_orientation: str = "opengl"):
    """Bilinear taps of an environment map of ``form`` and array ``shape`` (without
    channels) for local directions ``d_local`` (``mi.Vector3f``):
    :meth:`mirrorenv.forms.Form.lookup_taps`, the emitters' own lookup."""
    return _form(form, tuple(shape) + (1,), sphere_orientation).lookup_taps(d_local)


def _form(name: str, shape, sphere_orientation: str = "opengl"):
    """The form ``name`` at the resolution of an array of ``shape`` (with channels)."""
    res = forms.form_class(name).resolution_of(shape)
    return forms.get(name, res, orientation=sphere_orientation)


def _default_size(src, dst: str) -> int:
    """A comparable angular resolution (``Form.rows_per_resolution``: lat-long H rows,
    cube 2N, sphere N across 180 degrees)."""
    h = src.resolution * src.rows_per_resolution
    return max(h // forms.form_class(dst).rows_per_resolution, 2)


# ---------------------------------------------------------------------------
# Conversion
# ---------------------------------------------------------------------------

def convert(env: np.ndarray, src: str, dst: str, size: int | None = None, samples: int = 4,
            sphere_orientation: str = "opengl", progress: bool = True) -> np.ndarray:
    """Resample environment map ``env`` of form ``src`` into form ``dst``.

    ``src``, ``dst``: form names (:func:`mirrorenv.forms.names`: ``"latlong"``,
    ``"cube"``, ``"sphere"``; shapes in the module docstring; ``src == dst`` resamples
    to ``size``). ``size``: the destination's resolution, ``H`` for lat-long, ``N`` for
    cube and sphere (default: comparable resolution, see the module docstring).
    ``samples``: sub-points per texel *per axis* (``samples^2`` in all), a box filter
    over each destination texel. ``sphere_orientation``: world orientation of sphere
    maps, source or destination. Returns float32.
    """
    import drjit as dr
    import mitsuba as mi
    forms.form_class(src, "src")
    dst_cls = forms.form_class(dst, "dst")
    mapping.check_sphere_orientation(sphere_orientation, "sphere_orientation")
    # The one negative-texel policy (io.texels.NEGATIVE_TOLERANCE): compression ringing
    # is clamped to 0, anything more negative is an error.
    env = forms.validate(src, env, "env", channels=range(1, 1 << 16))
    src_form = _form(src, env.shape, sphere_orientation)
    if size is None:
        size = _default_size(src_form, dst)
    if isinstance(size, bool) or int(size) != size or size < max(dst_cls.min_resolution, 1):
        raise MirrorenvError(f"size: must be a positive integer (>= 2 for lat-long), got {size}")
    if int(samples) != samples or samples < 1:
        raise MirrorenvError(f"samples: must be a positive integer, got {samples}")
    size, samples = int(size), int(samples)
    if mi.variant() is None:
        # importing mirrorenv sets one; none means its LLVM check failed
        raise MirrorenvError("variant: no Mitsuba variant is set (call mirrorenv.set_variant(); "
                             "`mirrorenv doctor` says why the default failed)")
    dst_form = forms.get(dst, size, orientation=sphere_orientation)

    c = env.shape[-1]
    planes = [mi.Float(np.ascontiguousarray(env[..., k]).ravel()) for k in range(c)]
    total = dst_form.texel_count
    k = samples * samples
    chunk = max(1, CHUNK_SUBSAMPLES // k)
    out = np.zeros((total, c), np.float32)
    starts = range(0, total, chunk)
    with dr.suspend_grad():
        for t0 in tqdm(starts, desc=f"{src}->{dst}", unit="chunk", delay=1.0,
                       disable=not progress or len(starts) < 2, leave=False):
            count = min(chunk, total - t0)
            d, valid = dst_form.subtexel_directions(t0, count, samples)
            taps = src_form.lookup_taps(d)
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
            if dst_form.partial_texels:
                # texels overlapping the domain only in part average their sub-points
                # inside it; those whose sub-points all miss it take the value at the
                # form's fallback direction (the sphere's rim) rather than leave a hole
                overlap = dst_form.texel_in_domain(t0 + dr.arange(mi.UInt32, count))
                rim_taps = src_form.lookup_taps(dr.zeros(mi.Vector3f, count)
                                                + dst_form.fallback_direction())
                for j, plane in enumerate(planes):
                    rim = mapping.gather_taps(mi.Float, plane, rim_taps)
                    mean = cols[j] / dr.maximum(nvalid, 1.0)
                    cols[j] = dr.select(overlap, dr.select(nvalid > 0, mean, rim), 0.0)
            else:
                cols = [col / k for col in cols]
            out[t0:t0 + count] = np.stack([np.array(col) for col in cols], axis=-1)
    return out.reshape(dst_form.shape(c))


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
