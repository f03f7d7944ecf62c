"""
.. _emitter-cubemap:

Cube-map environment emitter (:monosp:`cubemap`)
------------------------------------------------

.. pluginparameters::

 * - filename
   - |string|
   - One image holding the six faces in ``layout``, or a pattern naming six files
     (``{face}`` or ``*`` replaced by ``px nx py ny pz nz``, ``posx negx ...`` or
     ``right left top bottom front back``; see :mod:`mirrorenv.cubeio`). EXR,
     Radiance HDR, PNG/JPEG (sRGB decoded to linear). Relative names are looked up
     like stock plugins' files (the XML file's folder first). Exclusive with ``data``.
 * - layout
   - |string|
   - With ``filename``: ``auto`` (default: from the aspect ratio, or ``faces`` for a
     pattern), ``cross_h`` (4:3), ``cross_v`` (3:4), ``strip_h`` (6:1),
     ``strip_v`` (1:6) or ``faces``. Face placement and orientation of each layout:
     :mod:`mirrorenv.cubeio`.
 * - data
   - |tensor|
   - From Python: an ``mi.TensorXf`` of shape ``(6, N, N, C)``, C in {1, 3, 4} (alpha
     ignored), faces +x, -x, +y, -y, +z, -z in OpenGL orientation, linear radiance
     (Mitsuba's ``Properties`` take Dr.Jit tensors, not NumPy arrays: wrap them).
     Exclusive with ``filename``.
   - |exposed|, |differentiable|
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
:mod:`mirrorenv.mapping`).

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
``pdf_omega = P_texel N^2 (1 + a^2 + b^2)^(3/2) / 4`` (the cube Jacobian).
``parameters_changed`` re-validates ``data`` and rebuilds this distribution (detached,
like ``envmap``'s).

**Scene bounds.** Shadow-ray end points (``ds.p``) and ``sample_ray`` (``ptracer``)
need the scene's bounding sphere, which C++ emitters get from ``set_scene``; Python
emitters are never told. :meth:`CubeMapEmitter.set_scene_bounds` takes it
(``mirrorenv.load_scene`` calls it for every emitter that has it). Until it is called,
the emitter assumes a sphere of radius 1e5 around the origin: shadow rays then reach
far enough for any reasonable scene, but ``ptracer`` wastes most of its light paths.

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

import drjit as dr
import mitsuba as mi
import numpy as np

from mirrorenv import envemitter, mapping
from mirrorenv.convert import check_env
from mirrorenv.errors import MirrorenvError

class CubeMapEmitter(mi.Emitter):
    """Infinite emitter from a ``(6, N, N, 3)`` cube map; see the module docstring."""

    def __init__(self, props):
        super().__init__(props)
        if not mi.is_rgb:
            raise MirrorenvError("cubemap: only RGB variants are supported")
        self.m_flags = mi.EmitterFlags.Infinite | mi.EmitterFlags.SpatiallyVarying
        has_file, has_data = "filename" in props, "data" in props
        if has_file == has_data:
            raise MirrorenvError("cubemap: give exactly one of 'filename' or 'data'")
        if has_file:
            from mirrorenv import cubeio
            layout = props.get("layout", "auto")
            faces = cubeio.read_cube(envemitter.resolve_filename(props.get("filename")), layout=layout,
                                     param="filename")
            param = f"filename '{props.get('filename')}'"
        else:
            if "layout" in props:
                raise MirrorenvError("layout: only meaningful with 'filename'")
            faces = envemitter.tensor_array(props.get("data"), "data")
            param = "data"
        faces = envemitter.as_rgb(check_env(faces, "cube", param))
        self.data = mi.TensorXf(faces)
        self.scale = mi.Float(envemitter.read_scale(props.get("scale", 1.0)))
        self.to_world = self.world_transform()
        self._center = mi.ScalarPoint3f(0.0)
        self._radius = envemitter.FALLBACK_RADIUS
        self._bounds_set = False
        self._rebuild()

    # ---------------------------------------------------------------- set-up

    def _rebuild(self):
        """Validate ``data``/``scale``/``to_world`` and rebuild the derived state: resolution,
        frames and the texel sampling distribution (no gradients)."""
        shape = tuple(self.data.shape)
        if len(shape) != 4 or shape[0] != 6 or shape[1] != shape[2] or shape[3] != 3 \
                or shape[1] == 0:
            raise MirrorenvError(f"data: a cube map must have shape (6, N, N, 3), got {shape}")
        check_env(np.array(dr.detach(self.data)), "cube", "data", channels=(3,))
        envemitter.read_scale(dr.slice(self.scale) if dr.width(self.scale) == 1 else float("nan"))
        n = self.n = shape[1]
        envemitter.check_rotation(self.to_world)
        self._to_local = self.to_world.inverse()
        # Texel weight: mean of the bilinear lookup over the texel (4 points at
        # +-1/4 texel, exact for a bilinear patch) times its exact solid angle.
        with dr.suspend_grad():
            texel = dr.arange(mi.UInt32, 6 * n * n)
            face, rem = texel // (n * n), texel % (n * n)
            i, j = mi.Float(rem % n), mi.Float(rem // n)
            lum = dr.zeros(mi.Float, 6 * n * n)
            src = dr.detach(self.data.array)
            for ox, oy in ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)):
                uv = mi.Point2f((i + ox) / n, (j + oy) / n)
                c = mapping.gather_taps(mi.Color3f, src, mapping.cube_bilinear_taps(face, uv, n))
                lum += 0.25 * dr.maximum(mi.luminance(c), 0.0)
            weights = np.array(lum, dtype=np.float64).reshape(6 * n, n)
        weights *= mapping.cube_texel_solid_angle(n).reshape(6 * n, n)
        if not weights.sum() > 0:          # an all-black map: sample by solid angle
            weights = mapping.cube_texel_solid_angle(n).reshape(6 * n, n)
        self._distr = mi.DiscreteDistribution2D(weights.astype(np.float32))

    def set_scene_bounds(self, bounds):
        """Tell the emitter the scene's extent (``mi.Scene``, ``ScalarBoundingBox3f``
        or ``ScalarBoundingSphere3f``), as Mitsuba's ``set_scene`` does for C++
        emitters: shadow rays end and ``sample_ray`` starts outside this sphere."""
        self._center, self._radius = envemitter.bounding_sphere(bounds)
        self._bounds_set = True

    def traverse(self, callback):
        callback.put("data", self.data, mi.ParamFlags.Differentiable)
        callback.put("scale", self.scale, mi.ParamFlags.NonDifferentiable)
        callback.put("to_world", self.to_world, mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys):
        self._rebuild()

    # ---------------------------------------------------------------- lookups

    def _lookup(self, face, uv, active):
        """Bilinear radiance at cube coordinates (scaled)."""
        taps = mapping.cube_bilinear_taps(face, uv, self.n)
        return mapping.gather_taps(mi.Color3f, self.data.array, taps, active) * self.scale

    def _eval_world(self, d_world, active):
        d_cube = mapping.local_to_cube(self._to_local @ d_world)
        face, uv = mapping.cube_face_uv(d_cube)
        return dr.select(active, self._lookup(face, uv, active), 0.0)

    def eval(self, si, active=True):
        return self._eval_world(-si.wi, active)

    def eval_direction(self, it, ds, active=True):
        return self._eval_world(ds.d, active)

    def _pdf_world(self, d_world, active):
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(self._to_local @ d_world))
        _, i, j = mapping.cube_texel_index(face, uv, self.n)
        pmf = self._distr.pdf(mi.Point2u(i, face * self.n + j), active)
        return dr.select(active, pmf * (self.n * self.n) / mapping.cube_jacobian(uv), 0.0)

    def _sample_world(self, sample, active):
        """Sample ``(d_world, value, pdf_omega, active, uv)`` from the texel distribution."""
        idx, _, rs = self._distr.sample(sample, active)
        n = self.n
        face = idx.y // n
        j = idx.y - face * n
        uv = mi.Point2f((mi.Float(idx.x) + rs.x) / n, (mi.Float(j) + rs.y) / n)
        d_world = dr.normalize(self.to_world @ mapping.cube_to_local(mapping.cube_direction(face, uv)))
        # Value and pdf from d_world by the very code of eval/pdf_direction: a sample
        # that rounding puts on the far side of a texel edge stays consistent.
        pdf = self._pdf_world(d_world, active)
        active = active & (pdf > 0)
        return d_world, self._eval_world(d_world, active), pdf, active, uv

    def sample_direction(self, it, sample, active=True):
        d, value, pdf, active, uv = self._sample_world(sample, active)
        return envemitter.direction_sample(self, it, d, value, pdf, uv, active)

    def pdf_direction(self, it, ds, active=True):
        return self._pdf_world(ds.d, active)

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        return envemitter.sample_ray(self, time, sample2, sample3, active)

    def sample_wavelengths(self, si, sample, active=True):
        # RGB: no wavelengths; the weight is the radiance arriving along -si.wi.
        return dr.zeros(mi.Color0f), self._eval_world(-si.wi, active)

    def sample_position(self, time, sample, active=True):
        # An environment has no position to sample (ptracer traces this masked off).
        return dr.zeros(mi.PositionSample3f), mi.Float(0.0)

    def pdf_position(self, ps, active=True):
        return mi.Float(0.0)

    def bbox(self):
        return mi.ScalarBoundingBox3f()

    def to_string(self):
        return (f"CubeMapEmitter[\n  resolution = 6 x {self.n} x {self.n},\n"
                f"  scale = {dr.slice(self.scale)},\n"
                f"  bounding sphere = {'set' if self._bounds_set else 'fallback'}"
                f" (center {list(self._center)}, radius {self._radius:g})\n]")


def register():
    mi.register_emitter("cubemap", lambda props: CubeMapEmitter(props))
