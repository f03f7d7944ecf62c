"""
.. _emitter-spheremap:

Sphere-map environment emitter (:monosp:`spheremap`)
----------------------------------------------------

.. pluginparameters::

 * - filename
   - |string|
   - A square image holding the mirror ball as its inscribed disk (EXR, Radiance HDR,
     PNG/JPEG decoded from sRGB). Relative names are looked up like stock plugins'
     files (the XML file's folder first). Exclusive with ``data``.
 * - data
   - |tensor|
   - From Python: an ``mi.TensorXf`` (or ``mi.Bitmap``) of shape ``(N, N, C)``, C in
     {1, 3, 4} (alpha ignored), row 0 at the top, linear radiance. Exclusive with
     ``filename``.
   - |exposed|, |differentiable|
 * - orientation
   - |string|
   - The ball's frame: ``opengl`` (default), ``blender`` or ``skylibs`` (below).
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
     (default 1) and an emitter-to-world rotation (default identity; a scale, shear
     or mirror is an error, it would break the pdf).
   - |exposed|

The environment as the reflection of the scene in a small mirror sphere seen by an
orthographic viewer (the sphere map of OpenGL's GL_SPHERE_MAP; "any image of a mirror
sphere is an environment map"). For a unit direction ``r`` in the map's frame,
``m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)``, ``s = rx/m + 1/2``, ``t = ry/m + 1/2``: ``s``
runs along the columns and ``t`` up the image (row 0, the top, is ``t = 1``), ``r = +z``
is the image centre and ``r = -z`` the rim (formulas and their Jacobian in
:mod:`mirrorenv.forms.mapping`).

**Orientation** (what appears upright where; the emitter's local frame is Mitsuba's,
+Y up, that of stock ``envmap`` whose image centre is +Z):

* ``opengl``: the map's frame is the local frame, the ball photographed from +Z: image
  centre +Z, top +Y, right +X. A ball made by ``mirrorenv convert --to sphere`` (or
  ``mirrorenv capture``) from a lat-long is upright in a Mitsuba (Y-up) scene, showing
  what ``envmap`` shows with the same lat-long.
* ``blender``: Blender Cycles' "Mirror Ball" (centre Blender -Y, top Blender +Z, right
  Blender +X) after Mitsuba's frame is turned into Blender's (Mitsuba's axes x, y, z are
  Blender's y, z, x: Mitsuba's +Y up is Blender's +Z up). In Mitsuba's frame: centre -X,
  top +Y, right +Z, ``r = (z, y, -x)``. A ball made with ``mirrorenv convert ...
  --to sphere --sphere-orientation blender`` from a lat-long is upright in Blender as a
  Mirror Ball and shows there what Blender shows with that lat-long as Equirectangular;
  this emitter with ``orientation=blender`` renders it upright in Mitsuba's Y-up scenes,
  the same as ``envmap`` with that lat-long.
* ``skylibs``: skylibs' ``sphere`` format (its frame is Mitsuba's turned 180 deg about
  +Y, its maps centred on its -Z): centre +Z, top +Y, right -X, the ``opengl`` ball
  mirrored left-right.

``to_world`` rotates any of them. A Blender scene's lat-long rendered by Mitsuba's
``envmap`` inside a scene in Blender's Z-up coordinates needs
``to_world = [[0,0,1],[1,0,0],[0,1,0]]`` (a 120 deg turn about (1,1,1)):
``<transform name="to_world"><matrix value="0 0 1 0  1 0 0 0  0 1 0 0  0 0 0 1"/></transform>``
or ``'to_world': mi.ScalarTransform4f([[0,0,1,0],[1,0,0,0],[0,1,0,0],[0,0,0,1]])``.

**Not a light probe.** Debevec's angular map has the radius linear in angle (the
``angularmap`` emitter). A file named like one of his probes (``*_probe.*``) is refused
here with a one-line error (:func:`mirrorenv.forms.rim.check_sphere_rim`).

**Filtering.** Bilinear; texels that do not overlap the disk carry no light and are
dropped from the four taps (the others renormalized), so the black outside never
darkens the rim.

**Sampling.** The sphere map is Lambert's azimuthal equal-area projection
(``d omega = 16 ds dt``), so the square ``[0, 1]^2`` mapped onto the disk by Shirley and
Chiu's concentric map (itself area-preserving) gives ``N x N`` cells of equal solid
angle ``4 pi / N^2`` that tile exactly the disk. A cell is chosen with probability
proportional to its luminance (the mean lookup over 4 points of the cell) times its
solid angle (plus a floor of 1e-4 of the mean, so that no light between the probes
is missed), then a point uniformly in it: ``pdf_omega = P_cell N^2 / (4 pi)``. No
sample ever falls outside the disk, and the rim, where texels are squeezed around the
circle of directions close to -z, is sampled by the cells along the square's border
(no cut-off; :class:`mirrorenv.forms.Sphere`). ``parameters_changed(keys)`` rebuilds
only what the keys changed (new ``data``: validated on the device, distribution rebuilt
detached).

**Variants.** RGB, monochrome and spectral, as stock ``envmap`` (RGB upsampled to
spectra with Mitsuba's sRGB model times D65; :mod:`mirrorenv.rendering.envemitter`).

**Scene bounds.** As for ``cubemap``: :func:`mirrorenv.rendering.envemitter.attach_scene_bounds`
(``mirrorenv.load_scene`` calls it); until then a sphere of radius 1e5 around the origin is
assumed.

**Filtered lookups.** ``eval_footprint(d_world, dd_dx, dd_dy)`` (the emitter base's;
ray differentials in, per pixel step) reads the mip pyramid over the pixel's
footprint; zero differentials give exactly ``eval``'s value.

.. code-block:: xml

    <emitter type="spheremap">
        <string name="filename" value="mirror_ball.exr"/>
        <string name="orientation" value="blender"/>
    </emitter>

.. code-block:: python

    emitter = {'type': 'spheremap', 'data': mi.TensorXf(ball)}   # ball: (N, N, 3)
"""

from __future__ import annotations

import mitsuba as mi

from mirrorenv.rendering import envemitter
from mirrorenv.rendering.props import props_string


class SphereMapEmitter(envemitter.environment_emitter()):
    """Infinite emitter from an ``(N, N, 3)`` sphere map; see the module docstring.
    Everything but the ball's orientation is the environment-emitter base's."""
    FORM = "sphere"

    def _form_options(self, props):
        return {"orientation": props_string(props, "orientation", "opengl")}


def register():
    mi.register_emitter("spheremap", lambda props: SphereMapEmitter(props))
