"""The lat-long form: Mitsuba's stock ``envmap`` (equirectangular), ``(H, 2H, C)``.

Conventions (Mitsuba 3.9.1, measured; formulas in :mod:`mirrorenv.forms.mapping`):
``u = atan2(d.x, -d.z) / (2 pi)``, ``v = acos(d.y) / pi``; row 0 is +Y, the image
centre +Z; columns texel-centred and periodic, row ``y`` at ``v = y / (H - 1)``.
"""

from __future__ import annotations

import numpy as np

from . import mapping
from .base import Form, np3, total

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

    def level_taps(self, d_local, resolution):
        return mapping.latlong_bilinear_taps(mapping.latlong_uv(d_local), 2 * resolution, resolution)

    def texel_xy(self, d_local):
        import mitsuba as mi
        h, w = self.grid
        uv = mapping.latlong_uv(d_local)
        return mi.Point2f(uv.x * w, uv.y * (h - 1))

    def texel_period(self):
        return self.grid[1]

    def downsample_sources(self, fine):
        """Rows sit at ``v = y/(H - 1)`` (vertex-centred), so a coarse row's band
        (half-way to its neighbours, as :meth:`solid_angles`) overlaps up to four fine
        rows in part: each fine texel weighs the solid angle it shares with the coarse
        texel (``cos`` differences of the overlapping band), columns ``2x``, ``2x+1``."""
        hf, wf = fine.grid
        hc, wc = self.grid

        def bands(h):
            y = np.arange(h, dtype=np.float64)
            return (np.clip((y - 0.5) / (h - 1), 0, 1) * np.pi, np.clip((y + 0.5) / (h - 1), 0, 1) * np.pi)
        c0, c1 = bands(hc)
        f0, f1 = bands(hf)
        lo = np.maximum(c0[:, None], f0[None, :])
        hi = np.minimum(c1[:, None], f1[None, :])
        share = np.where(hi > lo, np.cos(lo) - np.cos(hi), 0.0)          # (hc, hf)
        r = int((share > 0).sum(axis=1).max())
        rows = np.argsort(-(share > 0).astype(np.int8), axis=1, kind="stable")[:, :r]   # overlapping rows first
        rw = np.take_along_axis(share, rows, 1)
        rw = rw / rw.sum(axis=1, keepdims=True)
        idx, wt = [], []
        for k in range(r):
            for dx in (0, 1):
                idx.append((rows[:, k][:, None] * wf + 2 * np.arange(wc)[None, :] + dx).ravel())
                wt.append(np.repeat(0.5 * rw[:, k], wc))
        return np.stack(idx), np.stack(wt)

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


    # -- sampling (mirrorenv's lat-long emitter ``latlongmap``; stock envmap has its own)
    def _band_cos(self):
        """``cos`` of every row band's edges (``(H,)`` each), float64."""
        h = self.grid[0]
        y = np.arange(h, dtype=np.float64)
        return (np.cos(np.clip((y - 0.5) / (h - 1), 0, 1) * np.pi),
                np.cos(np.clip((y + 0.5) / (h - 1), 0, 1) * np.pi))

    def sampling_pmf(self, lookup_luminance):
        """Texels by luminance (mean lookup at 4 points of the texel, equal solid
        angle apart) times solid angle; an all-black map by solid angle."""
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        with dr.suspend_grad():
            lum = dr.zeros(mi.Float, h * w)
            for ox, oy in ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)):
                d = self._texel_point(dr.arange(mi.UInt32, h * w), ox, oy)
                lum += 0.25 * dr.maximum(lookup_luminance(d), 0.0)
            omega = getattr(self, "_omega", None)
            if omega is None:
                omega = self._omega = mi.Float(self.solid_angles().ravel().astype(np.float32))
            pmf = lum * omega
            return pmf if total(pmf) > 0 else omega

    def _texel_point(self, texel, ox, oy):
        """The direction at offsets ``(ox, oy)`` in (0, 1) of flat texel ``texel``:
        ``u`` linear, ``cos theta`` linear across the row's band (equal solid angle)."""
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        c0, c1 = self._band_cos()
        if getattr(self, "_cos_tables", None) is None:
            self._cos_tables = (mi.Float(c0.astype(np.float32)), mi.Float(c1.astype(np.float32)))
        y = texel // w
        a = dr.gather(mi.Float, self._cos_tables[0], y)
        b = dr.gather(mi.Float, self._cos_tables[1], y)
        u = (mi.Float(texel % w) + ox) / w
        v = dr.acos(dr.clip(a + (b - a) * oy, -1.0, 1.0)) * dr.inv_pi
        return mapping.latlong_direction(mi.Point2f(u, v))

    def sample(self, distr, sample, active):
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        texel, rx = distr.sample_reuse(sample.x, active)
        d = self._texel_point(texel, rx, sample.y)
        return d, mapping.latlong_uv(d)

    def pdf(self, distr, d_local, active):
        """``P_texel / omega_texel``: uniform in solid angle inside the texel (its
        row's band, one column)."""
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        uv = mapping.latlong_uv(d_local)
        x = dr.clip(mi.Int32(dr.floor(uv.x * w)), 0, w - 1)
        y = dr.clip(mi.Int32(dr.floor(uv.y * (h - 1) + 0.5)), 0, h - 1)
        texel = mi.UInt32(y * w + x)
        pmf = distr.eval_pmf_normalized(texel, active)
        omega = dr.gather(mi.Float, self._omega, texel, active)
        return dr.select(active & (omega > 0), pmf / dr.maximum(omega, 1e-30), 0.0)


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
