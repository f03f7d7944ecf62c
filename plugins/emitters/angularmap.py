"""
.. _emitter-angularmap:

Angular-map (light probe) environment emitter (:monosp:`angularmap`)
--------------------------------------------------------------------

.. pluginparameters::

 * - filename
   - |string|
   - A square image holding Debevec's angular map as its inscribed disk (EXR, Radiance
     HDR, PNG/JPEG decoded from sRGB), e.g. one of Debevec's light probes. Relative
     names are looked up like stock plugins' files. Exclusive with ``data``.
 * - data
   - |tensor|
   - From Python: an ``mi.TensorXf`` of shape ``(N, N, C)``, C in {1, 3, 4} (alpha
     ignored), row 0 at the top, linear radiance. Exclusive with ``filename``.
   - |exposed|, |differentiable|
 * - orientation
   - |string|
   - The map's frame: ``opengl`` (default), ``skylibs`` or ``blender`` (as ``spheremap``).
 * - mipmap
   - |bool|
   - Build the mip pyramid of ``eval_footprint`` (default true): 2 x 2 boxes weighted
     by solid angle, halving while the resolution is even (at most 1/3 more texels).
 * - anisotropy
   - |int|
   - At most this many trilinear taps of ``eval_footprint`` along a footprint's major
     axis (as many as its eccentricity needs, GL's rule), times up to 2 across a
     minified minor axis, each at the level of the grid's spacing
     ``max(minor / 2, major / anisotropy)``; a magnified footprint costs one tap
     (default 2, 1 to 64; :mod:`mirrorenv.forms.pyramid`).
 * - scale, to_world
   - |float|, |transform|
   - The environment-emitter base's, as for ``cubemap``: a positive radiance factor
     (default 1) and an emitter-to-world rotation (default identity).
   - |exposed|

Debevec's angular map [Debevec 1998; "Light Probe Image Gallery"]: for a unit direction
``a`` in the map's frame, ``r = acos(a.z) / (2 pi sqrt(a.x^2 + a.y^2))``,
``u = 1/2 + a.x r``, ``v = 1/2 + a.y r`` (``v`` up the image, row 0 is ``v = 1``): the
disk radius is linear in the angle from the centre (``+z``), the rim is ``-z``. It is
not a sphere map (whose radius is ``sin(alpha/2)``): a light probe given to
``spheremap`` shows a distorted environment, so ``spheremap`` refuses files whose rim
looks like an angular map's (:func:`mirrorenv.forms.rim.check_sphere_rim`).

Why its own plugin rather than a ``projection`` property of ``spheremap``: Mitsuba names
an emitter after the data it reads (``envmap``, ``constant``), the form registry maps
one form to one plugin (:mod:`mirrorenv.forms`), and a scene file then says what its
image is.

**Orientation.** ``opengl``: centre +Z (the centre of stock ``envmap``), top +Y, right
+X; a probe made in HDRShop from a mirror ball photographed from +Z shows the same
picture as that ball. ``skylibs``: skylibs' ``angular`` maps (centre +Z, top +Y, right
-X in Mitsuba's frame). ``blender``: centre -X, top +Y, right +Z (Blender's Mirror Ball
frame). ``to_world`` rotates the result.

**Filtering, sampling, variants, bounds.** As ``spheremap``: bilinear with texels off
the disk dropped; sampling by ``spheremap``'s ``N x N`` cells of equal solid angle,
chosen by this map's luminance (``pdf_omega = P_cell N^2 / (4 pi)``, no singular pdf
at the rim; :class:`mirrorenv.forms.Angular`); RGB, monochrome and spectral variants.

**Filtered lookups.** ``eval_footprint(d_world, dd_dx, dd_dy)`` (the emitter base's;
ray differentials in, per pixel step) reads the mip pyramid over the pixel's
footprint; zero differentials give exactly ``eval``'s value.

.. code-block:: xml

    <emitter type="angularmap">
        <string name="filename" value="grace_probe.hdr"/>
    </emitter>

.. code-block:: python

    emitter = {'type': 'angularmap', 'data': mi.TensorXf(probe)}   # probe: (N, N, 3)
"""

from __future__ import annotations

import mitsuba as mi

from mirrorenv.rendering import envemitter
from mirrorenv.rendering.props import props_string


class AngularMapEmitter(envemitter.environment_emitter()):
    """Infinite emitter from an ``(N, N, 3)`` angular map; see the module docstring."""
    FORM = "angular"

    def _form_options(self, props):
        return {"orientation": props_string(props, "orientation", "opengl")}


def register():
    mi.register_emitter("angularmap", lambda props: AngularMapEmitter(props))
