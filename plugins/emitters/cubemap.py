"""
.. _emitter-cubemap:

Cube-map environment emitter (:monosp:`cubemap`)
------------------------------------------------

.. pluginparameters::

 * - filename
   - |string|
   - One image holding the six faces in ``layout``, or a pattern naming six files
     (``{face}`` or ``*`` replaced by ``px nx py ny pz nz``, ``posx negx ...`` or
     ``right left top bottom front back``; see :mod:`mirrorenv.io.cubelayouts`). EXR,
     Radiance HDR, PNG/JPEG (sRGB decoded to linear). Relative names are looked up
     like stock plugins' files (the XML file's folder first). Exclusive with ``data``.
 * - layout
   - |string|
   - With ``filename``: ``auto`` (default: from the aspect ratio, or ``faces`` for a
     pattern), ``cross_h`` (4:3), ``cross_v`` (3:4), ``strip_h`` (6:1),
     ``strip_v`` (1:6) or ``faces``. Face placement and orientation of each layout:
     :mod:`mirrorenv.io.cubelayouts`.
 * - data
   - |tensor|
   - From Python: an ``mi.TensorXf`` of shape ``(6, N, N, C)``, C in {1, 3, 4} (alpha
     ignored), faces +x, -x, +y, -y, +z, -z in OpenGL orientation, linear radiance
     (Mitsuba's ``Properties`` take Dr.Jit tensors, not NumPy arrays: wrap them).
     Exclusive with ``filename``.
   - |exposed|, |differentiable|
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
 * - scale
   - |float|
   - Positive factor on the emitted radiance (default 1).
   - |exposed|
 * - to_world
   - |transform|
   - Emitter-to-world rotation (default: identity). Translation is ignored; a
     scale, shear or mirror is an error (it would break the pdf).
   - |exposed|

The environment as Green's cube map [Green 1986]: the direction ``r`` is projected
onto the unit cube, the axis of largest magnitude ``ma`` selects one of six 90-degree
faces and the two others index into it, exactly OpenGL's table (GL 4.5 core, table
8.19; faces +x, -x, +y, -y, +z, -z, texel centres at ``(i + 0.5)/N``; formulas in
:mod:`mirrorenv.forms.mapping`).

**Orientation.** OpenGL's cube frame is left-handed as seen from inside the cube;
Mitsuba's world is right-handed with +Y up. A direction ``d`` in the emitter's local
frame (``to_world^-1`` applied to the world direction) is looked up at
``d_cube = (-d.x, d.y, d.z)`` (the same mirror three.js uses). So +Y is up on the side
faces, the +Z face shows what stock ``envmap`` shows at its image centre, and a cube
map made by a common tool from a panorama whose centre is "front" (stored as the
horizontal cross ``. +Y . . / -X +Z +X -Z / . -Y . .``, OpenGL orientation) appears
upright and unmirrored, exactly like ``envmap`` on that panorama. ``to_world``
rotates it.

**Filtering.** Bilinear, seamless across edges and corners (ARB_seamless_cube_map):
taps beyond a face edge come from the neighbouring face, and the missing tap beyond a
cube corner is the average of the three texels meeting there. A smooth function
sampled into the map comes back continuous across every edge.

**Sampling.** A texel is chosen with probability proportional to its luminance times
its solid angle (``mapping.cube_texel_solid_angle``, exact); "luminance" is the mean of
the bilinear lookup over the texel, so that every direction where ``eval`` is positive
has a positive pdf. The direction is then uniform in the texel's ``(s, t)`` square:
``pdf_omega = P_texel N^2 (1 + a^2 + b^2)^(3/2) / 4`` (the cube Jacobian;
:class:`mirrorenv.forms.Cube`). ``parameters_changed(keys)`` rebuilds only what the
keys changed: new ``data`` is re-validated on the device and the distribution rebuilt
(detached, like ``envmap``'s); ``scale`` and ``to_world`` rebuild nothing else.

**Variants.** RGB, monochrome and spectral, as stock ``envmap`` (RGB upsampled to
spectra with Mitsuba's sRGB model times D65; :mod:`mirrorenv.rendering.envemitter`).

**Scene bounds.** Shadow-ray end points (``ds.p``) and ``sample_ray`` (``ptracer``)
need the scene's bounding sphere, which C++ emitters get from ``set_scene``; Python
emitters are never told. ``set_scene_bounds`` takes it, called by
:func:`mirrorenv.rendering.envemitter.attach_scene_bounds` (``mirrorenv.load_scene`` does). Until then,
the emitter assumes a sphere of radius 1e5 around the origin: shadow rays then reach
far enough for any reasonable scene, but ``ptracer`` wastes most of its light paths.

**Filtered lookups.** ``eval_footprint(d_world, dd_dx, dd_dy)`` (the emitter base's;
ray differentials in, per pixel step) reads the mip pyramid over the pixel's
footprint; zero differentials give exactly ``eval``'s value.

.. code-block:: xml

    <emitter type="cubemap">
        <string name="filename" value="sky_cross.exr"/>
        <string name="layout" value="cross_h"/>
        <float name="scale" value="1.5"/>
    </emitter>

.. code-block:: python

    emitter = {'type': 'cubemap', 'data': mi.TensorXf(faces)}   # faces: (6, N, N, 3)
"""

from __future__ import annotations

import mitsuba as mi

from mirrorenv.rendering import envemitter
from mirrorenv.rendering.props import props_string
from mirrorenv.runtime.errors import MirrorenvError


class CubeMapEmitter(envemitter.environment_emitter()):
    """Infinite emitter from a ``(6, N, N, 3)`` cube map; see the module docstring.
    Everything but the file layout is the environment-emitter base's."""
    FORM = "cube"

    def _read_options(self, props, has_file):
        if not has_file:
            if "layout" in props:
                raise MirrorenvError("layout: only meaningful with 'filename'")
            return {}
        return {"layout": props_string(props, "layout", "auto")}


def register():
    mi.register_emitter("cubemap", lambda props: CubeMapEmitter(props))
