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
   - World orientation of the ball: ``opengl`` (default) or ``blender``.
 * - scale
   - |float|
   - Positive factor on the emitted radiance (default 1).
   - |exposed|
 * - to_world
   - |transform|
   - Emitter-to-world rotation (default: identity). Translation is ignored; a
     scale, shear or mirror is an error (it would break the pdf).
   - |exposed|

The environment as the reflection of the scene in a small mirror sphere seen by an
orthographic viewer (the sphere map of OpenGL's GL_SPHERE_MAP; "any image of a mirror
sphere is an environment map"). For a unit direction ``r`` in the map's frame,
``m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)``, ``s = rx/m + 1/2``, ``t = ry/m + 1/2``: ``s``
runs along the columns and ``t`` up the image (row 0, the top, is ``t = 1``), ``r = +z``
is the image centre and ``r = -z`` the rim (formulas and their Jacobian in
:mod:`mirrorenv.mapping`).

**Orientation.** ``opengl``: the map's frame is the emitter's local frame (+Y up), the
ball photographed from +Z: the image centre is +Z (the centre of stock ``envmap``), the
top +Y, the right +X. ``blender``: Blender Cycles' "Mirror Ball" world, the local frame
read as Blender's Z-up world: centre -Y, top +Z, right +X (``r = (x, z, -y)``). A map
from either world loads upright; ``to_world`` rotates it.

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
(no cut-off). ``parameters_changed`` re-validates ``data`` and rebuilds this
distribution (detached).

**Scene bounds.** As for ``cubemap``: call :meth:`SphereMapEmitter.set_scene_bounds`
(``mirrorenv.load_scene`` does); until then a sphere of radius 1e5 around the origin is
assumed.

.. code-block:: xml

    <emitter type="spheremap">
        <string name="filename" value="mirror_ball.exr"/>
        <string name="orientation" value="blender"/>
    </emitter>

.. code-block:: python

    emitter = {'type': 'spheremap', 'data': mi.TensorXf(ball)}   # ball: (N, N, 3)
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from mirrorenv import envemitter, mapping
from mirrorenv.convert import check_env
from mirrorenv.errors import MirrorenvError


class SphereMapEmitter(mi.Emitter):
    """Infinite emitter from an ``(N, N, 3)`` sphere map; see the module docstring."""

    def __init__(self, props):
        super().__init__(props)
        if not mi.is_rgb:
            raise MirrorenvError("spheremap: only RGB variants are supported")
        self.m_flags = mi.EmitterFlags.Infinite | mi.EmitterFlags.SpatiallyVarying
        has_file, has_data = "filename" in props, "data" in props
        if has_file == has_data:
            raise MirrorenvError("spheremap: give exactly one of 'filename' or 'data'")
        if has_file:
            from mirrorenv import cubeio
            img = cubeio.read_sphere_map(envemitter.resolve_filename(props.get("filename")), param="filename")
            param = f"filename '{props.get('filename')}'"
        else:
            img = envemitter.tensor_array(props.get("data"), "data")
            param = "data"
        img = envemitter.as_rgb(check_env(img, "sphere", param))
        self.orientation = mapping.check_sphere_orientation(props.get("orientation", "opengl"))
        self.data = mi.TensorXf(img)
        self.scale = mi.Float(envemitter.read_scale(props.get("scale", 1.0)))
        self.to_world = self.world_transform()
        self._center = mi.ScalarPoint3f(0.0)
        self._radius = envemitter.FALLBACK_RADIUS
        self._bounds_set = False
        self._rebuild()

    # ---------------------------------------------------------------- set-up

    def _rebuild(self):
        """Validate ``data``/``scale``/``to_world`` and rebuild the derived state: resolution,
        frames and the cell sampling distribution (no gradients)."""
        shape = tuple(self.data.shape)
        if len(shape) != 3 or shape[0] != shape[1] or shape[2] != 3 or shape[0] == 0:
            raise MirrorenvError(f"data: a sphere map must have shape (N, N, 3), got {shape}")
        check_env(np.array(dr.detach(self.data)), "sphere", "data", channels=(3,))
        envemitter.read_scale(dr.slice(self.scale) if dr.width(self.scale) == 1 else float("nan"))
        n = self.n = shape[0]
        envemitter.check_rotation(self.to_world)
        self._to_local = self.to_world.inverse()
        with dr.suspend_grad():
            cell = dr.arange(mi.UInt32, n * n)
            cx, cy = mi.Float(cell % n), mi.Float(cell // n)
            lum = dr.zeros(mi.Float, n * n)
            src = dr.detach(self.data.array)
            for ox, oy in ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)):
                st = mapping.sphere_square_st(mi.Point2f((cx + ox) / n, (cy + oy) / n))
                c = mapping.gather_taps(mi.Color3f, src, mapping.sphere_bilinear_taps(st, n))
                lum += 0.25 * dr.maximum(mi.luminance(c), 0.0)
            weights = np.array(lum, dtype=np.float64).reshape(n, n)
        if not weights.sum() > 0:          # an all-black map: sample uniformly
            weights = np.ones((n, n))
        # Cells do not align with texels and their weight comes from 4 probes, so a
        # tiny light might fall between probes: a floor of 1e-4 of the mean keeps the
        # pdf positive wherever the map can shine (costs 0.01 % of the samples).
        weights += 1e-4 * weights.mean()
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

    def _lookup(self, st, active):
        """Bilinear radiance at sphere-map coordinates (scaled)."""
        taps = mapping.sphere_bilinear_taps(st, self.n)
        return mapping.gather_taps(mi.Color3f, self.data.array, taps, active) * self.scale

    def _st_world(self, d_world):
        d_sphere = mapping.local_to_sphere(self._to_local @ d_world, self.orientation)
        # safe normalization: ptracer hands sample_wavelengths a zeroed interaction
        return mapping.sphere_map_st(d_sphere / dr.maximum(dr.norm(d_sphere), 1e-30))

    def _eval_world(self, d_world, active):
        return dr.select(active, self._lookup(self._st_world(d_world), active), 0.0)

    def eval(self, si, active=True):
        return self._eval_world(-si.wi, active)

    def eval_direction(self, it, ds, active=True):
        return self._eval_world(ds.d, active)

    def _pdf_world(self, d_world, active):
        st = self._st_world(d_world)
        u = mapping.sphere_st_square(st)
        n = self.n
        i = mi.UInt32(dr.clip(mi.Int32(dr.floor(u.x * n)), 0, n - 1))
        j = mi.UInt32(dr.clip(mi.Int32(dr.floor(u.y * n)), 0, n - 1))
        pmf = self._distr.pdf(mi.Point2u(i, j), active)
        return dr.select(active, pmf * (n * n) / mapping.sphere_square_jacobian(), 0.0)

    def _sample_world(self, sample, active):
        """Sample ``(d_world, value, pdf_omega, active, st)`` from the cell distribution."""
        idx, _, rs = self._distr.sample(sample, active)
        n = self.n
        u = mi.Point2f((mi.Float(idx.x) + rs.x) / n, (mi.Float(idx.y) + rs.y) / n)
        st = mapping.sphere_square_st(u)
        r, _ = mapping.sphere_map_direction(st)
        d_world = dr.normalize(self.to_world @ mapping.sphere_to_local(r, self.orientation))
        # Value and pdf from d_world by the very code of eval/pdf_direction, so that
        # rounding at a cell edge cannot make them inconsistent.
        pdf = self._pdf_world(d_world, active)
        active = active & (pdf > 0)
        return d_world, self._eval_world(d_world, active), pdf, active, st

    def sample_direction(self, it, sample, active=True):
        d, value, pdf, active, st = self._sample_world(sample, active)
        return envemitter.direction_sample(self, it, d, value, pdf, st, active)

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
        return (f"SphereMapEmitter[\n  resolution = {self.n} x {self.n},\n"
                f"  orientation = {self.orientation},\n"
                f"  scale = {dr.slice(self.scale)},\n"
                f"  bounding sphere = {'set' if self._bounds_set else 'fallback'}"
                f" (center {list(self._center)}, radius {self._radius:g})\n]")


def register():
    mi.register_emitter("spheremap", lambda props: SphereMapEmitter(props))
