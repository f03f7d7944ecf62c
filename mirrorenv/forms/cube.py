"""The cube form: Green's cube map as OpenGL stores it, ``(6, N, N, C)``, rendered by
mirrorenv's ``cubemap`` emitter.

Faces +x, -x, +y, -y, +z, -z (OpenGL's table 8.19), ``texels[f, row, column]``,
seamless bilinear lookup across edges and corners, the cube frame mirrored in x
against the emitter's local frame (formulas in :mod:`mirrorenv.forms.mapping`). On disk the
faces may be arranged in a *layout* (cross, strip, six files; :mod:`mirrorenv.io.cubelayouts`).
"""

from __future__ import annotations

import numpy as np

from ..io import cubelayouts
from . import mapping
from .base import Form, np3, total
from .latlong import subpoints

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


class Cube(Form):
    """Six ``N x N`` faces; ``resolution`` = N.

    Sampling: a texel with probability proportional to its luminance (the mean of the
    bilinear lookup at 4 points of the texel, exact for a bilinear patch) times its
    exact solid angle (:func:`mirrorenv.forms.mapping.cube_texel_solid_angle`), then a point
    uniform in its ``(s, t)`` square: ``pdf_omega = P_texel N^2 / J(s, t)`` with the
    cube Jacobian ``J = 4 / (1 + a^2 + b^2)^(3/2)``.
    """
    name = "cube"
    plugin = "cubemap"
    rank = 4
    label = "cube"
    shape_error = "a cube map must have shape (6, N, N, C) (six square faces)"
    rows_per_resolution = 2
    has_layouts = True

    @classmethod
    def matches_image(cls, height, width):
        # one image in a cube layout (which one, e.g. of a 6:1 strip, is the reader's question)
        return cubelayouts.is_cube_ratio(height, width)

    @classmethod
    def image_ratios(cls):
        return cubelayouts.expected_ratios()

    def _grid(self):
        return (6, self.resolution, self.resolution)

    @classmethod
    def resolution_of(cls, shape):
        shape = tuple(shape)
        if len(shape) == 4 and shape[0] == 6 and shape[1] == shape[2] and shape[1] > 0:
            return shape[1]
        return None

    def _face_uv(self, ds=0.5, dt=0.5):
        import mitsuba as mi
        n = self.resolution
        f, j, i = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
        return (mi.UInt32(f.ravel().astype(np.uint32)),
                mi.Point2f(((i + ds) / n).ravel().astype(np.float32),
                           ((j + dt) / n).ravel().astype(np.float32)))

    def directions(self):
        face, uv = self._face_uv()
        d = mapping.cube_to_local(mapping.cube_direction(face, uv))
        return np3(d).reshape(self.grid + (3,))

    def solid_angles(self):
        return mapping.cube_texel_solid_angle(self.resolution)

    def neighbours(self):
        # The seamless bilinear lookup half-way between two texel centres has exactly
        # those two texels as taps (weights 1/2), across a face edge too: the mapping
        # module's folding rule gives the texel on the neighbouring face.
        pairs = []
        # (steps to both sides: two faces may meet along their left or top edges)
        for ds, dt, other in ((1.0, 0.5, 1), (0.5, 1.0, 2), (0.0, 0.5, 1), (0.5, 0.0, 2)):
            face, uv = self._face_uv(ds, dt)
            taps = mapping.cube_bilinear_taps(face, uv, self.resolution)
            pairs.append(np.stack([np.array(taps[0][0]), np.array(taps[other][0])], 1))
        p = np.concatenate(pairs).astype(np.int64)
        p = p[p[:, 0] != p[:, 1]]
        return np.unique(np.sort(p, 1), axis=0)

    def lookup_taps(self, d_local):
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(d_local))
        return mapping.cube_bilinear_taps(face, uv, self.resolution)

    def level_taps(self, d_local, resolution):
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(d_local))
        return mapping.cube_bilinear_taps(face, uv, resolution)

    def texel_jacobian(self, d_local, dd_x, dd_y):
        """Analytic, on the face of ``d_local`` (as OpenGL takes cube derivatives,
        §8.13.1): with ``q = d . n``, ``2s - 1 = (d . ds)/q``, so
        ``d s = ((dd . ds) q - (d . ds)(dd . n)) / (2 q^2)`` (``t`` alike), times N."""
        import drjit as dr
        import mitsuba as mi
        d = mapping.local_to_cube(d_local)
        face, _ = mapping.cube_face_uv(d)
        nrm, es, et = mapping.cube_face_frame(face)
        q = dr.dot(d, nrm)
        k = 0.5 * self.resolution / dr.maximum(dr.square(q), 1e-30)
        out = []
        for dd in (dd_x, dd_y):
            e = mapping.local_to_cube(dd)
            dq = dr.dot(e, nrm)
            out.append(mi.Vector2f((dr.dot(e, es) * q - dr.dot(d, es) * dq) * k,
                                   (dr.dot(e, et) * q - dr.dot(d, et) * dq) * k))
        return out[0], out[1]

    def footprint_bound_sq(self, d_local, dd_x, dd_y):
        """From :meth:`texel_jacobian`: the face's map ``dd -> (ds, dt)`` has rows
        ``(e q - n (d . e)) N / (2 q^2)`` (``e`` = ``es``, ``et``), whose Frobenius norm
        squared is ``(2 q^2 + (d . es)^2 + (d . et)^2) N^2 / (4 q^4) = (1 + q^2) N^2 /
        (4 q^4)`` for unit ``d`` (``q`` its largest component's magnitude); ``s1^2``
        is at most that times ``|dd_x|^2 + |dd_y|^2``."""
        import drjit as dr
        q = dr.maximum(dr.maximum(dr.abs(d_local.x), dr.abs(d_local.y)), dr.abs(d_local.z))
        q2 = dr.square(q)
        n2 = 0.25 * float(self.resolution) ** 2
        m = dr.squared_norm(dd_x) + dr.squared_norm(dd_y)
        return (1.0 + q2) * n2 * m / dr.maximum(dr.square(q2), 1e-30)

    def subtexel_directions(self, texel0, count, samples):
        import mitsuba as mi
        n = self.resolution
        texel, ox, oy = subpoints(texel0, count, samples)
        face, rem = texel // (n * n), texel % (n * n)
        uv = mi.Point2f((mi.Float(rem % n) + ox) / n, (mi.Float(rem // n) + oy) / n)
        return mapping.cube_to_local(mapping.cube_direction(face, uv)), mi.Bool(True)

    def _border_sources(self):
        """Sources of every texel of the padded faces ``(6, N + 2, N + 2)``: three
        ``(flat source index, weight)`` arrays. Inside: the texel itself. One texel
        beyond an edge: the texel of the neighbouring face the edge folds it onto
        (:func:`mirrorenv.forms.mapping.cube_edge_table`). Beyond a corner: the mean of the
        three texels meeting there (ARB_seamless_cube_map), exactly the taps and
        weights of :func:`mirrorenv.forms.mapping.cube_bilinear_taps`. Cached per N."""
        cached = getattr(self, "_borders", None)
        if cached is not None:
            return cached
        n, m = self.resolution, self.resolution + 2
        table = mapping.cube_edge_table(n)
        f, pj, pi = np.meshgrid(np.arange(6), np.arange(m), np.arange(m), indexing="ij")
        f, j, i = f.ravel(), pj.ravel() - 1, pi.ravel() - 1
        ic, jc = np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)
        own = (f * n + jc) * n + ic

        def fold(side, k):
            t = table[f, side]
            return (t[:, 0] * n + t[:, 3] + t[:, 4] * k) * n + t[:, 1] + t[:, 2] * k
        outx, outy = (i < 0) | (i >= n), (j < 0) | (j >= n)
        via_x = fold(np.where(i < 0, 0, 1), jc)           # across the left/right edge
        via_y = fold(np.where(j < 0, 2, 3), ic)           # across the top/bottom edge
        corner = outx & outy
        src = [np.where(outx & ~outy, via_x, np.where(outy & ~outx, via_y, own)),
               np.where(corner, via_x, own), np.where(corner, via_y, own)]
        w1 = np.where(corner, 1.0 / 3.0, 1.0)
        w = [w1, np.where(corner, 1.0 / 3.0, 0.0), np.where(corner, 1.0 / 3.0, 0.0)]
        self._borders = [(s_.astype(np.uint32), w_.astype(np.float32)) for s_, w_ in zip(src, w)]
        return self._borders

    def texel_store(self, values, channels):
        """Padded faces ``(6, N + 2, N + 2, 4)``: each face with a one-texel border
        holding what the seamless lookup reads there (:meth:`_border_sources`), so
        that :meth:`store_lookup`'s four taps are always a 2 x 2 block of one face."""
        import drjit as dr
        import mitsuba as mi
        sources = [(mi.UInt32(s_), mi.Float(w_)) for s_, w_ in self._border_sources()]
        cols = []
        for c in range(channels):
            col = dr.zeros(mi.Float, len(self._borders[0][0]))
            for idx, w in sources:
                col += w * dr.gather(mi.Float, values, idx * channels + c, w > 0)
            cols.append(col)
        zero = dr.zeros(mi.Float, len(self._borders[0][0]))
        cols += [zero] * (3 - channels) + [zero + 1.0]
        return dr.ravel(mi.Vector4f(*cols))

    def store_lookup(self, store, d_local, active=True):
        import drjit as dr
        import mitsuba as mi
        n, m = self.resolution, self.resolution + 2
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(d_local))
        # texel centres at (i + 1/2)/N; padded column = column + 1, in [0, N]
        x, y = uv.x * n - 0.5, uv.y * n - 0.5
        x0f, y0f = dr.floor(x), dr.floor(y)
        fx, fy = x - x0f, y - y0f
        x0 = dr.clip(mi.Int32(x0f) + 1, 0, n)
        y0 = dr.clip(mi.Int32(y0f) + 1, 0, n)
        base = mi.UInt32((mi.Int32(face) * m + y0) * m + x0)
        v = (1.0 - fx) * (1.0 - fy) * dr.gather(mi.Vector4f, store, base, active)
        v += fx * (1.0 - fy) * dr.gather(mi.Vector4f, store, base + 1, active)
        v += (1.0 - fx) * fy * dr.gather(mi.Vector4f, store, base + m, active)
        v += fx * fy * dr.gather(mi.Vector4f, store, base + m + 1, active)
        return v

    def store_coords(self, d_local):
        import mitsuba as mi
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(d_local))
        return mi.Int32(face), uv.x, uv.y

    def sampling_pmf(self, lookup_luminance):
        import drjit as dr
        import mitsuba as mi
        n = self.resolution
        with dr.suspend_grad():
            lum = dr.zeros(mi.Float, 6 * n * n)
            texel = dr.arange(mi.UInt32, 6 * n * n)
            face, rem = texel // (n * n), texel % (n * n)
            for ox, oy in ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)):
                uv = mi.Point2f((mi.Float(rem % n) + ox) / n, (mi.Float(rem // n) + oy) / n)
                d = mapping.cube_to_local(mapping.cube_direction(face, uv))
                lum += 0.25 * dr.maximum(lookup_luminance(d), 0.0)
            omega = getattr(self, "_omega", None)        # uploaded once per form
            if omega is None:
                omega = self._omega = mi.Float(self.solid_angles().ravel().astype(np.float32))
            pmf = lum * omega
            # an all-black map: sample by solid angle
            return pmf if total(pmf) > 0 else omega

    def sample(self, distr, sample, active):
        import mitsuba as mi
        n = self.resolution
        texel, rx = distr.sample_reuse(sample.x, active)
        face, rem = texel // (n * n), texel % (n * n)
        uv = mi.Point2f((mi.Float(rem % n) + rx) / n, (mi.Float(rem // n) + sample.y) / n)
        return mapping.cube_to_local(mapping.cube_direction(face, uv)), uv

    def pdf(self, distr, d_local, active):
        import drjit as dr
        n = self.resolution
        face, uv = mapping.cube_face_uv(mapping.local_to_cube(d_local))
        texel, _, _ = mapping.cube_texel_index(face, uv, n)
        pmf = distr.eval_pmf_normalized(texel, active)
        return dr.select(active, pmf * (n * n) / mapping.cube_jacobian(uv), 0.0)

    @classmethod
    def read(cls, path, param="filename", layout="auto"):
        return cubelayouts.read_cube(str(path), layout=layout, param=param)

    def write(self, path, rgba):
        return cubelayouts.write_cube(str(path), rgba)[0]
