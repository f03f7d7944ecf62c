"""
.. _emitter-latlongmap:

Lat-long environment emitter with filtered lookups (:monosp:`latlongmap`)
-------------------------------------------------------------------------

.. pluginparameters::

 * - filename
   - |string|
   - An equirectangular image ``(H, 2H)`` (EXR, Radiance HDR, PNG/JPEG decoded from
     sRGB), the same file stock ``envmap`` reads. Exclusive with ``data``.
 * - data
   - |tensor|
   - From Python: an ``mi.TensorXf`` of shape ``(H, 2H, C)``, C in {1, 3, 4}, row 0 =
     +Y, linear radiance. Exclusive with ``filename``.
   - |exposed|, |differentiable|
 * - mipmap
   - |bool|
   - Build the mip pyramid for :meth:`eval_footprint` (default true; the emitter
     base's, as for every mirrorenv environment emitter).
 * - anisotropy
   - |int|
   - At most this many trilinear taps along a footprint's major axis, as many as its
     eccentricity needs, times up to 2 across a minified minor axis (default 2, 1 to 64; :mod:`mirrorenv.forms.pyramid`).
 * - scale, to_world
   - |float|, |transform|
   - The environment-emitter base's, as for ``cubemap``.
   - |exposed|

Stock ``envmap``'s map and lookup exactly (:class:`mirrorenv.forms.LatLong`:
``u = atan2(d.x, -d.z) / (2 pi)``, ``v = acos(d.y) / pi``, columns texel-centred and
periodic, rows at ``y / (H - 1)``; ``eval`` equals ``envmap``'s to float rounding),
as a mirrorenv environment emitter, so that the lat-long form gets what the other
forms have: a mip pyramid (rows weighted by the solid angle their bands share with
the coarse row's band) and ``eval_footprint(d_world, dd_dx, dd_dy)``, the lookup
filtered over a ray-differential footprint (:mod:`mirrorenv.forms.pyramid`).

Why a new emitter rather than wrapping ``envmap``: a C++ plugin's texels and lookup
are not reachable from Python without copying both, and the emitter base already
owns validation, variants, traversal and sampling for every form.

**Sampling.** A texel (one column of a row's band) with probability proportional to
its luminance (mean of 4 lookups) times its solid angle, then uniform in solid angle
inside it: ``pdf_omega = P_texel / omega_texel``. (``envmap`` samples a bilinear
density instead; both are unbiased.)

.. code-block:: python

    emitter = {'type': 'latlongmap', 'filename': 'sky.exr', 'anisotropy': 4}
"""

from __future__ import annotations

import mitsuba as mi

from mirrorenv.rendering import envemitter


class LatLongMapEmitter(envemitter.environment_emitter()):
    """Infinite emitter from an ``(H, 2H, 3)`` lat-long map; see the module docstring."""
    FORM = "latlong"
    PLUGIN = "latlongmap"


def register():
    mi.register_emitter("latlongmap", lambda props: LatLongMapEmitter(props))
