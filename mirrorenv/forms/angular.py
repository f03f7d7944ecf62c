"""The angular form: Debevec's angular map ("light probe"), ``(N, N, C)``, rendered by
mirrorenv's ``angularmap`` emitter.

Debevec's convention [Debevec 1998, "Light Probe Image Gallery": the angular map],
in the map's frame ``a`` with ``(u, v)`` in [0, 1]^2, ``v`` up the image (row 0, the
top, is ``v = 1``)::

    r = acos(a.z) / (2 pi sqrt(a.x^2 + a.y^2)),   u = 1/2 + a.x r,   v = 1/2 + a.y r

The disk radius ``rho = |(2u - 1, 2v - 1)| = alpha / pi`` is *linear* in the angle
``alpha`` from the centre direction ``+z`` (a sphere map has ``sin(alpha/2)``), the
rim is ``-z``. Jacobian: ``d omega = sin(alpha) d alpha d phi = pi sin(pi rho)/rho dA``
on the unit disk (``dA = 4 du dv``); it sums to ``2 pi^2 int_0^1 sin(pi rho) d rho =
4 pi``.

Frame. The map's frame is the sphere map's (:func:`mirrorenv.forms.mapping.local_to_sphere`,
``orientation``): ``"opengl"`` (default) is Mitsuba's local frame itself: image centre
+Z (the centre of stock ``envmap``), top +Y (up), right +X, rim -Z, the orientation of
the mirror ball it is made from (HDRShop's mirror-ball -> light-probe transform keeps
the picture: centre, up and right stay, only the radial law changes). ``"skylibs"``:
skylibs' ``angular`` (``world2angular``: ``acos(-z)``, ``v_row = 1/2 - r y`` in its
frame, which is Mitsuba's turned 180 deg about +Y) read in Mitsuba's frame: centre +Z,
top +Y, right -X, i.e. the ``opengl`` map mirrored left-right. ``"blender"``: the
frame of Blender's Mirror Ball (centre local -X, top +Y, right +Z).
"""

from __future__ import annotations

import numpy as np

from . import mapping
from .base import np3
from .latlong import subpoints
from .sphere import Sphere

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


class Angular(Sphere):
    """``N x N`` texels, the map being the inscribed disk; ``resolution`` = N. Texel
    grid, disk mask, neighbours and the emitter's texel store are the sphere's (the
    same disk); the radial law, Jacobian and sampling are Debevec's.

    Sampling: the sphere's (:class:`Sphere`): ``N x N`` cells of equal solid angle
    ``4 pi / N^2`` (the concentric square mapped onto the disk of the sphere-map law,
    which is equal-area), chosen by the luminance of *this* map's lookup at 4 probes
    per cell plus a floor of 1e-4 of the mean: ``pdf_omega = P_cell N^2 / (4 pi)``.
    Cells in the angular law itself would have a solid angle ``pi^2 sin(pi rho)/rho``
    per unit area that vanishes at the rim, a pdf singular like ``1/beta`` around
    ``-z``; the sphere's cells have none."""
    name = "angular"
    plugin = "angularmap"
    label = "angular"
    rim_checked = False          # it is the angular map the check looks for
    shape_error = "an angular map (light probe) must be square (N, N, C)"

    def directions(self):
        import mitsuba as mi
        n = self.resolution
        j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        st = mi.Point2f(((i + 0.5) / n).ravel().astype(np.float32),
                        mapping.sphere_texel_row_t(j, n).ravel().astype(np.float32))
        a, _ = mapping.angular_direction(st)
        return np3(mapping.sphere_to_local(a, self.orientation)).reshape(self.grid + (3,))

    def solid_angles(self, samples: int = 8):
        """Per texel, the Jacobian integrated by ``samples^2`` midpoints inside the disk
        (error O(1/(N samples)) in rim texels only, where the Jacobian tends to 0)."""
        n = self.resolution
        o = (np.arange(samples) + 0.5) / samples
        x = (np.arange(n)[:, None] + o[None, :]).ravel() * 2.0 / n - 1.0      # (n S,)
        out = np.empty((n, n))
        for j in range(n):
            py = (j + o) * 2.0 / n - 1.0                                       # (S,)
            rho = np.hypot(x.reshape(n, samples)[:, :, None], py[None, None, :])  # (n, S, S)
            jac = np.where(rho <= 1.0, np.pi * np.sinc(np.minimum(rho, 1.0)) * np.pi, 0.0)
            out[j] = jac.mean(axis=(1, 2)) * (2.0 / n) ** 2
        return out

    def _st(self, d_local):
        import drjit as dr
        a = mapping.local_to_sphere(d_local, self.orientation)
        return mapping.angular_st(a / dr.maximum(dr.norm(a), 1e-30))

    def subtexel_directions(self, texel0, count, samples):
        """As the sphere's, stratified in the image (a box filter over the texel's own
        footprint, as a peer's resampler does); the solid angle varies by O(1/N) across
        a texel (``sin(pi rho)/rho``), so the sub-points are equal-solid-angle to that
        order."""
        import mitsuba as mi
        n = self.resolution
        texel, ox, oy = subpoints(texel0, count, samples)
        col, row = texel % n, texel // n
        st = mi.Point2f((mi.Float(col) + ox) / n, 1.0 - (mi.Float(row) + oy) / n)
        a, valid = mapping.angular_direction(st)
        return mapping.sphere_to_local(a, self.orientation), valid


__all__ = ["Angular"]
