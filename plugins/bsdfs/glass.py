"""
Smooth glass with a differentiable index of refraction (:monosp:`glass`)
------------------------------------------------------------------------

.. pluginparameters::

 * - eta
   - |float|
   - Relative index of refraction ``eta_interior / eta_exterior`` of the interface
     (the normal points to the exterior). Must be > 0. (Default: 1.5, glass in air)
   - |exposed|, |differentiable|, |discontinuous|
 * - specular_reflectance
   - |spectrum| or |texture|
   - Scale factor of the reflected lobe. (Default: 1.0)
   - |exposed|, |differentiable|
 * - specular_transmittance
   - |spectrum| or |texture|
   - Scale factor of the transmitted lobe. (Default: 1.0)
   - |exposed|, |differentiable|

An ideal smooth interface between two dielectrics, the same model as Mitsuba's stock
``dielectric`` (delta reflection + delta transmission, chosen stochastically with the
Fresnel reflectance as probability) but with ``eta`` stored as a differentiable
``mi.Float``: the stock plugin keeps its IOR as a plain float that cannot be fitted.

Theory (Whitted 1980; pbrt 4th ed. sec. 9.3): with ``cos_i`` the cosine of the incident
direction, ``F = fresnel(cos_i, eta)`` (unpolarized, ``mi.fresnel``) is the reflected
fraction; the transmitted direction follows Snell's law ``sin_t = sin_i / eta``
(:func:`mirrorenv.optics.refract`), and in radiance transport the transmitted radiance
is scaled by ``(eta_i / eta_t)^2`` (radiance compression, pbrt eq. 9.15). Total internal
reflection gives ``F = 1``.

Sampling: both lobes enabled: reflection with probability ``F``. The sample weight is
``F / detach(F)`` (value 1) times the lobe's scale factor, so that the derivative of
``F`` with respect to ``eta`` is kept (a detached-sampling estimator of ``dF/deta``).
A context that enables only one lobe (``BSDFContext.type_mask``) gets that lobe
deterministically with weight ``F`` (or ``1 - F``): the ``envmapping`` integrator
relies on this. ``eval``/``pdf`` are zero (Dirac lobes), as for every delta BSDF.

Flags are those of the stock ``dielectric``, so stock ``path`` treats it identically.

.. tabs::

    .. code-tab:: xml

        <bsdf type="glass">
            <float name="eta" value="1.5"/>
        </bsdf>

    .. code-tab:: python

        {'type': 'glass', 'eta': 1.5}
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from mirrorenv.errors import MirrorenvError
from mirrorenv.optics import fresnel, reflect, refract


def _texture(props, name: str):
    """Texture property ``name`` (a float/rgb becomes a uniform/srgb texture), default 1."""
    if name in props:
        return props.get_texture(name)
    return mi.load_dict({"type": "uniform", "value": 1.0})


class GlassBSDF(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        eta = props.get("eta", 1.5)
        if not isinstance(eta, (int, float)):
            raise MirrorenvError(f"glass: eta must be a number, got {eta!r}")
        self.eta = mi.Float(float(eta))
        self.specular_reflectance = _texture(props, "specular_reflectance")
        self.specular_transmittance = _texture(props, "specular_transmittance")
        self._rebuild()

        # Same flags as the stock `dielectric` (checked by the tests).
        common = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide | mi.BSDFFlags.NonSymmetric
        self.m_components = [mi.BSDFFlags.DeltaReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide,
                             mi.BSDFFlags.DeltaTransmission | common]
        self.m_flags = self.m_components[0] | self.m_components[1]

    def _rebuild(self):
        # Validation is done on the host value; eta stays a (differentiable) mi.Float.
        eta = dr.slice(dr.detach(self.eta)) if dr.width(self.eta) == 1 else None
        if eta is None or not (eta > 0.0 and math.isfinite(eta)):
            raise MirrorenvError(f"glass: eta must be a finite number > 0, got {eta}")

    def parameters_changed(self, keys=[]):
        self._rebuild()

    def traverse(self, callback):
        callback.put("eta", self.eta, mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous)
        callback.put("specular_reflectance", self.specular_reflectance, mi.ParamFlags.Differentiable)
        callback.put("specular_transmittance", self.specular_transmittance, mi.ParamFlags.Differentiable)

    # ------------------------------------------------------------------ sampling
    def sample(self, ctx, si, sample1, sample2, active=True):
        has_r = ctx.is_enabled(mi.BSDFFlags.DeltaReflection, 0)
        has_t = ctx.is_enabled(mi.BSDFFlags.DeltaTransmission, 1)
        bs = dr.zeros(mi.BSDFSample3f)
        if not (has_r or has_t):
            return bs, mi.Color3f(0.0)

        # Local frame: the normal is +z and si.wi points away from the surface.
        n_local = mi.Vector3f(0.0, 0.0, 1.0)
        d_local = -si.wi
        t_local, F, valid_t = refract(d_local, n_local, self.eta)
        _, _, eta_it, eta_ti = fresnel(mi.Frame3f.cos_theta(si.wi), self.eta)

        if has_r and has_t:
            selected_r = (sample1 <= dr.detach(F)) | ~valid_t
            # weight = F / detach(F) (value 1): keeps dF/deta, see docstring.
            lobe = dr.select(selected_r, F, 1.0 - F)
            bs.pdf = dr.detach(lobe)
            weight = lobe / dr.maximum(dr.detach(lobe), 1e-12)
        elif has_r:
            selected_r = mi.Bool(True)
            bs.pdf = mi.Float(1.0)
            weight = F
        else:
            selected_r = mi.Bool(False)
            bs.pdf = mi.Float(1.0)
            weight = 1.0 - F

        bs.wo = dr.select(selected_r, reflect(d_local, n_local), t_local)
        bs.eta = dr.select(selected_r, 1.0, eta_it)
        bs.sampled_component = dr.select(selected_r, mi.UInt32(0), mi.UInt32(1))
        bs.sampled_type = dr.select(selected_r, mi.UInt32(+mi.BSDFFlags.DeltaReflection),
                                    mi.UInt32(+mi.BSDFFlags.DeltaTransmission))

        scale = dr.select(selected_r, self.specular_reflectance.eval(si, active),
                          self.specular_transmittance.eval(si, active))
        if ctx.mode == mi.TransportMode.Radiance:
            # Radiance compression across the interface (pbrt eq. 9.15).
            scale = dr.select(selected_r, scale, scale * dr.square(eta_ti))
        # (Under total internal reflection a transmission-only context gets weight
        # 1 - F = 0 with pdf 1, as the stock plugin returns.)
        active = mi.Bool(active)
        bs.pdf = dr.select(active, bs.pdf, 0.0)
        return bs, dr.select(active, weight * scale, 0.0)

    # Dirac lobes: nothing to evaluate for a given pair of directions.
    def eval(self, ctx, si, wo, active=True):
        return mi.Color3f(0.0)

    def pdf(self, ctx, si, wo, active=True):
        return mi.Float(0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        return mi.Color3f(0.0), mi.Float(0.0)

    def to_string(self):
        return f"GlassBSDF[eta={self.eta}]"


def register():
    mi.register_bsdf("glass", lambda props: GlassBSDF(props))
