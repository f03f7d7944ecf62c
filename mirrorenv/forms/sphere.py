"""The sphere form: a mirror ball as OpenGL's GL_SPHERE_MAP stores it, ``(N, N, C)``,
rendered by mirrorenv's ``spheremap`` emitter.

Row 0 is the top (``t = 1``); texels that do not overlap the inscribed disk stand for
no direction. ``orientation`` (:func:`mirrorenv.forms.mapping.local_to_sphere`): ``"opengl"``
(centre +Z, top +Y, right +X), ``"blender"`` (Blender's Mirror Ball, centre -Y, top +Z,
right +X of Blender's Z-up world = centre -X, top +Y, right +Z of Mitsuba's: upright in
Blender) or ``"skylibs"`` (skylibs' ``sphere``: ``opengl`` mirrored left-right).
Formulas in :mod:`mirrorenv.forms.mapping`. :class:`mirrorenv.forms.Angular` (Debevec's
light probe) subclasses it: same disk, another radial law.
"""

from __future__ import annotations

import math

import numpy as np

from . import mapping
from .base import Form, np3, total
from .latlong import subpoints
from .rim import read_sphere_map

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


class Sphere(Form):
    """``N x N`` texels; ``resolution`` = N.

    Sampling: the sphere map is Lambert's azimuthal equal-area projection, so the
    square ``[0, 1]^2`` mapped onto the disk by Shirley and Chiu's concentric map gives
    ``N x N`` cells of equal solid angle ``4 pi / N^2`` that tile the disk exactly. A
    cell is chosen with probability proportional to its luminance (mean lookup at 4
    points) plus a floor of 1e-4 of the mean (cells do not align with texels, so a
    small light could fall between the probes), then a point uniformly in it:
    ``pdf_omega = P_cell N^2 / (4 pi)``.
    """
    name = "sphere"
    plugin = "spheremap"
    rank = 3
    label = "sphere"
    shape_error = "a sphere map must be square (N, N, C)"
    partial_texels = True
    option_names = ("orientation",)
    image_ratio = "1:1"
    rim_checked = True

    @classmethod
    def matches_image(cls, height, width):
        return width == height

    def __init__(self, resolution, orientation: str = "opengl"):
        self.orientation = mapping.check_sphere_orientation(orientation)
        super().__init__(resolution)

    def _grid(self):
        return (self.resolution, self.resolution)

    @classmethod
    def resolution_of(cls, shape):
        shape = tuple(shape)
        if len(shape) == 3 and shape[0] == shape[1] and shape[0] > 0:
            return shape[0]
        return None

    def valid(self):
        # mapping.sphere_texel_in_disk itself (float32 on the device), so that texels
        # touching the rim at one point are classified exactly as the lookup does
        import mitsuba as mi
        n = self.resolution
        j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        ok = mapping.sphere_texel_in_disk(mi.Int32(i.ravel().astype(np.int32)),
                                          mi.Int32(j.ravel().astype(np.int32)), n)
        return np.array(ok).reshape(self.grid)

    def directions(self):
        import mitsuba as mi
        n = self.resolution
        j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        st = mi.Point2f(((i + 0.5) / n).ravel().astype(np.float32),
                        mapping.sphere_texel_row_t(j, n).ravel().astype(np.float32))
        r, _ = mapping.sphere_map_direction(st)
        return np3(mapping.sphere_to_local(r, self.orientation)).reshape(self.grid + (3,))

    def solid_angles(self):
        return mapping.sphere_texel_solid_angle(self.resolution)

    def neighbours(self):
        n = self.resolution
        flat = np.arange(n * n).reshape(n, n)
        v = self.valid().ravel()
        right = np.stack([flat[:, :-1].ravel(), flat[:, 1:].ravel()], 1)
        down = np.stack([flat[:-1].ravel(), flat[1:].ravel()], 1)
        p = np.concatenate([right, down])
        return p[v[p[:, 0]] & v[p[:, 1]]]

    def _st(self, d_local):
        import drjit as dr
        d = mapping.local_to_sphere(d_local, self.orientation)
        # safe normalization: ptracer hands sample_wavelengths a zeroed interaction
        return mapping.sphere_map_st(d / dr.maximum(dr.norm(d), 1e-30))

    def lookup_taps(self, d_local):
        return mapping.sphere_bilinear_taps(self._st(d_local), self.resolution)

    def level_taps(self, d_local, resolution):
        return mapping.sphere_bilinear_taps(self._st(d_local), resolution)

    def texel_xy(self, d_local):
        import mitsuba as mi
        st, n = self._st(d_local), self.resolution
        return mi.Point2f(st.x * n, (1.0 - st.y) * n)

    def subtexel_directions(self, texel0, count, samples):
        import mitsuba as mi
        n = self.resolution
        texel, ox, oy = subpoints(texel0, count, samples)
        col, row = texel % n, texel // n
        st = mi.Point2f((mi.Float(col) + ox) / n, 1.0 - (mi.Float(row) + oy) / n)
        r, valid = mapping.sphere_map_direction(st)
        return mapping.sphere_to_local(r, self.orientation), valid

    def texel_in_domain(self, texel):
        import mitsuba as mi
        n = self.resolution
        return mapping.sphere_texel_in_disk(mi.Int32(texel % n), mi.Int32(texel // n), n)

    def fallback_direction(self):
        import mitsuba as mi
        # the rim (r -> -z in the sphere frame)
        return mapping.sphere_to_local(mi.Vector3f(0, 0, -1), self.orientation)

    def texel_store(self, values, channels):
        """The ``(N + 2, N + 2, 4)`` image with a one-texel border, values
        premultiplied by the texel's validity (1 inside the disk, 0 outside and in the
        border) in the last component: :meth:`store_lookup` reads a 2 x 2 block and
        renormalizes by the interpolated validity, which is exactly the disk-masked
        renormalized taps of :func:`mirrorenv.forms.mapping.sphere_bilinear_taps`."""
        import drjit as dr
        import mitsuba as mi
        n, m = self.resolution, self.resolution + 2
        pj, pi = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        j, i = pj.ravel() - 1, pi.ravel() - 1
        # the lookup's own mask (grid bounds included), evaluated on the device
        ok = mapping.sphere_texel_in_disk(mi.Int32(i.astype(np.int32)), mi.Int32(j.astype(np.int32)), n)
        src = mi.UInt32((np.clip(j, 0, n - 1) * n + np.clip(i, 0, n - 1)).astype(np.uint32))
        w = dr.select(ok, mi.Float(1.0), mi.Float(0.0))
        cols = [w * dr.gather(mi.Float, values, src * channels + c, w > 0) for c in range(channels)]
        cols += [dr.zeros(mi.Float, m * m)] * (3 - channels) + [w]
        return dr.ravel(mi.Vector4f(*cols))

    def store_lookup(self, store, d_local, active=True):
        import drjit as dr
        import mitsuba as mi
        n, m = self.resolution, self.resolution + 2
        st = self._st(d_local)
        x, y = st.x * n - 0.5, (1.0 - st.y) * n - 0.5
        x0f, y0f = dr.floor(x), dr.floor(y)
        fx, fy = x - x0f, y - y0f
        x0 = dr.clip(mi.Int32(x0f) + 1, 0, n)
        y0 = dr.clip(mi.Int32(y0f) + 1, 0, n)
        base = mi.UInt32(y0 * m + x0)
        v = (1.0 - fx) * (1.0 - fy) * dr.gather(mi.Vector4f, store, base, active)
        v += fx * (1.0 - fy) * dr.gather(mi.Vector4f, store, base + 1, active)
        v += (1.0 - fx) * fy * dr.gather(mi.Vector4f, store, base + m, active)
        v += fx * fy * dr.gather(mi.Vector4f, store, base + m + 1, active)
        # renormalize by the interpolated validity (the disk-masked taps)
        inv = dr.select(v.w > 0, dr.rcp(dr.maximum(v.w, 1e-30)), 0.0)
        return mi.Vector4f(v.x * inv, v.y * inv, v.z * inv, v.w)

    #: the store masks texels outside the disk: fetches divide by the validity
    store_renormalize = True

    def store_coords(self, d_local):
        st = self._st(d_local)
        return None, st.x, 1.0 - st.y

    def _cell_direction(self, u):
        r, _ = mapping.sphere_map_direction(mapping.sphere_square_st(u))
        return mapping.sphere_to_local(r, self.orientation)

    def sampling_pmf(self, lookup_luminance):
        import drjit as dr
        import mitsuba as mi
        n = self.resolution
        with dr.suspend_grad():
            cell = dr.arange(mi.UInt32, n * n)
            cx, cy = mi.Float(cell % n), mi.Float(cell // n)
            lum = dr.zeros(mi.Float, n * n)
            for ox, oy in ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)):
                d = self._cell_direction(mi.Point2f((cx + ox) / n, (cy + oy) / n))
                lum += 0.25 * dr.maximum(lookup_luminance(d), 0.0)
            mean = total(lum) / (n * n)
            if not mean > 0:             # an all-black map: sample uniformly
                return dr.full(mi.Float, 1.0, n * n)
            return lum + 1e-4 * mean

    def sample(self, distr, sample, active):
        import mitsuba as mi
        n = self.resolution
        cell, rx = distr.sample_reuse(sample.x, active)
        u = mi.Point2f((mi.Float(cell % n) + rx) / n, (mi.Float(cell // n) + sample.y) / n)
        st = mapping.sphere_square_st(u)
        r, _ = mapping.sphere_map_direction(st)
        return mapping.sphere_to_local(r, self.orientation), st

    def pdf(self, distr, d_local, active):
        import drjit as dr
        import mitsuba as mi
        n = self.resolution
        # the sampling cells live in the sphere-map law whatever the texel layout (the
        # angular form inherits them: equal solid angle, no singular Jacobian)
        u = mapping.sphere_st_square(Sphere._st(self, d_local))
        i = dr.clip(mi.Int32(dr.floor(u.x * n)), 0, n - 1)
        j = dr.clip(mi.Int32(dr.floor(u.y * n)), 0, n - 1)
        pmf = distr.eval_pmf_normalized(mi.UInt32(j * n + i), active)
        return dr.select(active, pmf * (n * n) / (4.0 * math.pi), 0.0)

    @classmethod
    def read(cls, path, param="filename"):
        return read_sphere_map(path, cls, param=param)

    def describe(self):
        return super().describe() + ("" if self.orientation == "opengl" else f" ({self.orientation})")
