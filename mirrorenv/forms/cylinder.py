"""The cylinder form: Blinn's cylindrical environment (the lecture's first environment
map, a panorama drawn on a cylinder around the viewer), ``(H, 3H, C)``, rendered by
mirrorenv's ``cylindermap`` emitter.

A direction is looked up by its azimuth around the cylinder's axis (local +Y, the
azimuth of ``envmap``: the image centre is +Z, ``u = 0.25`` is +X) and the height at
which the ray from the centre meets the unit-radius cylinder, ``tan(elevation)``
(central projection, as a painted cylinder seen from its axis). The image holds
heights ``-sqrt(3) .. sqrt(3)`` (elevations -60° .. +60°, 86.6 % of the sphere) in H
texel-centred rows, 3H columns (3:1; a texel is about twice as tall as wide on the
cylinder). **Beyond the top and bottom** (the rule): a direction above +60° reads the
top row, below -60° the bottom row (the lookup clamps the height); accordingly the top
and bottom rows' texels stand for their band *and* the cap beyond it (their solid
angles reach the poles, conversions average the cap into them), so the form covers
the whole sphere and its solid angles sum to 4 pi. Formulas and the Jacobian in
:mod:`mirrorenv.forms.mapping` (``cylinder_*``).

Everything else comes from :class:`mirrorenv.forms.LatLong` (periodic columns, row
bands, sampling uniform in solid angle inside a texel) and the generic pyramid
(:meth:`mirrorenv.forms.base.Form.downsample_sources`: texel-centred rows halve
exactly).
"""

from __future__ import annotations

import numpy as np

from . import mapping
from .base import Form, np3
from .latlong import LatLong, subpoints

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


class Cylinder(LatLong):
    """``(H, 3H)`` texels; ``resolution`` = H (see the module docstring)."""
    name = "cylinder"
    plugin = "cylindermap"
    label = "cylinder"
    shape_error = "a cylinder map must have shape (H, 3H, C)"
    min_resolution = 1
    image_ratio = "3:1"

    @classmethod
    def matches_image(cls, height, width):
        return width == 3 * height

    def _grid(self):
        self._pad_index = None
        return (self.resolution, 3 * self.resolution)

    @classmethod
    def resolution_of(cls, shape):
        shape = tuple(shape)
        if len(shape) == 3 and shape[0] >= 1 and shape[1] == 3 * shape[0]:
            return shape[0]
        return None

    # the emitter's data is the grid itself (no wrap columns: that was envmap's)
    emitter_dict = Form.emitter_dict
    to_data = Form.to_data
    downsample_sources = Form.downsample_sources

    def _band_cos(self):
        return mapping.cylinder_row_sin(self.grid[0])[::-1]      # (upper, lower) = cos theta

    def directions(self):
        import mitsuba as mi
        h, w = self.grid
        y = mapping.CYLINDER_HEIGHT * (1.0 - 2.0 * (np.arange(h) + 0.5) / h)
        hh, u = np.meshgrid(y, (np.arange(w) + 0.5) / w, indexing="ij")
        d = mapping.cylinder_direction(mi.Point2f(u.ravel().astype(np.float32),
                                                  hh.ravel().astype(np.float32)))
        return np3(d).reshape(self.grid + (3,))

    def solid_angles(self):
        return mapping.cylinder_texel_solid_angle(*self.grid)

    def lookup_taps(self, d_local):
        h, w = self.grid
        return mapping.cylinder_bilinear_taps(mapping.cylinder_uh(d_local), w, h)

    def level_taps(self, d_local, resolution):
        return mapping.cylinder_bilinear_taps(mapping.cylinder_uh(d_local), 3 * resolution, resolution)

    def texel_xy(self, d_local):
        import mitsuba as mi
        h, w = self.grid
        uh = mapping.cylinder_uh(d_local)
        return mi.Point2f(uh.x * w, (mapping.CYLINDER_HEIGHT - uh.y) / (2 * mapping.CYLINDER_HEIGHT) * h)

    def subtexel_directions(self, texel0, count, samples):
        """Stratified in ``u`` and ``sin(elevation)`` over the texel's band (caps
        included for the first and last row): equal solid angle."""
        import mitsuba as mi
        texel, ox, oy = subpoints(texel0, count, samples)
        return self._texel_point(texel, ox, oy), mi.Bool(True)

    def pdf(self, distr, d_local, active):
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        uh = mapping.cylinder_uh(d_local)
        x = dr.clip(mi.Int32(dr.floor(uh.x * w)), 0, w - 1)
        y = dr.clip(mi.Int32(dr.floor((mapping.CYLINDER_HEIGHT - uh.y)
                                      / (2 * mapping.CYLINDER_HEIGHT) * h)), 0, h - 1)
        texel = mi.UInt32(y * w + x)
        pmf = distr.eval_pmf_normalized(texel, active)
        omega = dr.gather(mi.Float, self._omega, texel, active)
        return dr.select(active & (omega > 0), pmf / dr.maximum(omega, 1e-30), 0.0)


__all__ = ["Cylinder"]
