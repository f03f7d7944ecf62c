"""The lat-long form: Mitsuba's stock ``envmap`` (equirectangular), ``(H, 2H, C)``.

Conventions (Mitsuba 3.9.1, measured; formulas in :mod:`mirrorenv.forms.mapping`):
``u = atan2(d.x, -d.z) / (2 pi)``, ``v = acos(d.y) / pi``; row 0 is +Y, the image
centre +Z; columns texel-centred and periodic, row ``y`` at ``v = y / (H - 1)``.
"""

from __future__ import annotations

import numpy as np

from . import mapping
from .base import Form, np3

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


class LatLong(Form):
    """``(H, 2H)`` texels rendered by stock ``envmap``; ``resolution`` = H. The
    emitter's ``data`` tensor carries one wrap-around column on each side:
    ``(H, 2H + 2, 3)`` = ``[col 2H-1, cols 0..2H-1, col 0]`` (:meth:`to_data`)."""
    name = "latlong"
    plugin = "envmap"
    rank = 3
    label = "lat-long"
    shape_error = "a lat-long map must have shape (H, 2H, C) with H >= 2"
    min_resolution = 2
    image_ratio = "2:1"

    @classmethod
    def matches_image(cls, height, width):
        return width == 2 * height

    def _grid(self):
        self._pad_index = None
        return (self.resolution, 2 * self.resolution)

    @classmethod
    def resolution_of(cls, shape):
        shape = tuple(shape)
        if len(shape) == 3 and shape[0] >= 2 and shape[1] == 2 * shape[0]:
            return shape[0]
        return None

    def emitter_dict(self, texels):
        import mitsuba as mi
        return {"type": self.plugin, "bitmap": mi.Bitmap(np.ascontiguousarray(texels, np.float32))}

    def to_data(self, texels):
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        if self._pad_index is None:
            cols = (np.arange(w + 2) - 1) % w
            idx = ((np.arange(h)[:, None, None] * w + cols[None, :, None]) * 3
                   + np.arange(3)[None, None, :])
            self._pad_index = mi.UInt32(idx.ravel().astype(np.uint32))
        return mi.TensorXf(dr.gather(mi.Float, texels.array, self._pad_index), (h, w + 2, 3))

    def directions(self):
        import mitsuba as mi
        h, w = self.grid
        v, u = np.meshgrid(np.arange(h) / (h - 1), (np.arange(w) + 0.5) / w, indexing="ij")
        d = mapping.latlong_direction(mi.Point2f(u.ravel().astype(np.float32),
                                                 v.ravel().astype(np.float32)))
        return np3(d).reshape(self.grid + (3,))

    def solid_angles(self):
        return mapping.latlong_texel_solid_angle(*self.grid)

    def neighbours(self):
        h, w = self.grid
        flat = np.arange(h * w).reshape(h, w)
        right = np.stack([flat.ravel(), np.roll(flat, -1, 1).ravel()], 1)   # periodic seam
        down = np.stack([flat[:-1].ravel(), flat[1:].ravel()], 1)
        return np.concatenate([right, down])

    def lookup_taps(self, d_local):
        h, w = self.grid
        return mapping.latlong_bilinear_taps(mapping.latlong_uv(d_local), w, h)

    def subtexel_directions(self, texel0, count, samples):
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        texel, ox, oy = subpoints(texel0, count, samples)
        x, y = texel % w, texel // w
        u = (mi.Float(x) + ox) / w
        # row y owns v in [(y - 1/2)/(H-1), (y + 1/2)/(H-1)] clipped to [0, 1];
        # stratified in cos(theta) so that the sub-points carry equal solid angle
        v0 = dr.maximum((mi.Float(y) - 0.5) / (h - 1), 0.0)
        v1 = dr.minimum((mi.Float(y) + 0.5) / (h - 1), 1.0)
        c0, c1 = dr.cos(dr.pi * v0), dr.cos(dr.pi * v1)
        v = dr.acos(dr.clip(c0 + (c1 - c0) * oy, -1.0, 1.0)) * dr.inv_pi
        return mapping.latlong_direction(mi.Point2f(u, v)), mi.Bool(True)


def subpoints(texel0, count, samples):
    """Flat texel index and in-texel offsets ``(ox, oy)`` in (0, 1) of ``samples^2``
    stratified sub-points per texel, texel-major (shared by every form)."""
    import mitsuba as mi
    import drjit as dr
    k = samples * samples
    idx = dr.arange(mi.UInt32, count * k)
    sub = idx % k
    ox = (mi.Float(sub % samples) + 0.5) / samples
    oy = (mi.Float(sub // samples) + 0.5) / samples
    return texel0 + idx // k, ox, oy
