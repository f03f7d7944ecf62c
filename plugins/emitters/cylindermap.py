"""
.. _emitter-cylindermap:

Cylindrical environment emitter (:monosp:`cylindermap`)
-------------------------------------------------------

.. pluginparameters::

 * - filename
   - |string|
   - A 3:1 image ``(H, 3H)`` holding the panorama painted on the cylinder (EXR,
     Radiance HDR, PNG/JPEG decoded from sRGB); relative names are looked up like
     stock plugins' files. Exclusive with ``data``.
 * - data
   - |tensor|
   - From Python: an ``mi.TensorXf`` of shape ``(H, 3H, C)``, C in {1, 3, 4} (alpha
     ignored), row 0 at the top, linear radiance. Exclusive with ``filename``.
   - |exposed|, |differentiable|
 * - mipmap
   - |bool|
   - Build the mip pyramid for ``eval_footprint`` (default true).
 * - anisotropy
   - |int|
   - At most this many trilinear taps along a footprint's major axis, as many as its
     eccentricity needs, times up to 2 across a minified minor axis (default 2, 1 to 64; :mod:`mirrorenv.forms.pyramid`).
 * - scale, to_world
   - |float|, |transform|
   - The environment-emitter base's, as for ``cubemap``: a positive radiance factor
     (default 1) and an emitter-to-world rotation (default identity).
   - |exposed|

Blinn's cylindrical environment [Blinn and Newell 1976; the lecture's first
environment map, drawn by hand on a cylinder around the viewer]: a direction is looked
up by its azimuth around the cylinder's axis (local +Y; the azimuth of stock
``envmap``: the image centre is +Z, ``u =
atan2(d.x, -d.z) / (2 pi)``) and by the height ``tan(elevation)`` at which the ray from
the centre meets the unit cylinder (central projection). The image holds heights
``-sqrt(3) .. +sqrt(3)``: elevations -60° to +60°, 86.6 % of the sphere
(:data:`mirrorenv.forms.mapping.CYLINDER_HEIGHT`).

**Beyond the top and bottom.** A direction steeper than +60° reads the top row, one
below -60° the bottom row (the height is clamped), so the top row's texels stand for
their band and the cap above it (``mirrorenv convert --to cylinder`` averages the cap
into them; their solid angles reach the poles and the emitter samples the caps).

**Filtering, sampling, variants, bounds.** Bilinear, periodic in azimuth, clamped in
height; a mip pyramid (2 x 2 box weighted by solid angle) for ``eval_footprint``.
Sampling: a texel by luminance times solid angle, then uniform in solid angle inside
its band (``pdf_omega = P_texel / omega_texel``). RGB, monochrome and spectral
variants; bounds as ``cubemap`` (:mod:`mirrorenv.rendering.envemitter`).

.. code-block:: python

    emitter = {'type': 'cylindermap', 'data': mi.TensorXf(pano)}   # pano: (H, 3H, 3)
"""

from __future__ import annotations

import mitsuba as mi

from mirrorenv.rendering import envemitter


class CylinderMapEmitter(envemitter.environment_emitter()):
    """Infinite emitter from an ``(H, 3H, 3)`` cylindrical panorama; see the module
    docstring."""
    FORM = "cylinder"


def register():
    mi.register_emitter("cylindermap", lambda props: CylinderMapEmitter(props))
