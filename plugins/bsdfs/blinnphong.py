"""
Normalized Blinn-Phong (:monosp:`blinnphong`)
---------------------------------------------

.. pluginparameters::

 * - kd
   - |spectrum| or |texture|
   - Diffuse reflectance. (Default: 0.5)
   - |exposed|, |differentiable|
 * - ks
   - |spectrum| or |texture|
   - Specular reflectance: the fraction of the incident energy the specular lobe
     reflects at normal incidence. (Default: 0.2)
   - |exposed|, |differentiable|
 * - shininess
   - |float|
   - Blinn's exponent ``s >= 0``: 0 is a cosine-flat lobe, large values approach a
     mirror. (Default: 32)
   - |exposed|, |differentiable|

The lecture's local illumination model (Phong 1975 with Blinn's half vector, 1977) as a
physically plausible BSDF:

.. math::

    f(\\omega_i, \\omega_o) = \\frac{k_d}{\\pi}
        + k_s\\, c(s)\\, (n \\cdot h)^s, \\qquad
    h = \\frac{\\omega_i + \\omega_o}{\\lVert \\omega_i + \\omega_o \\rVert},

with the normalization :math:`c(s) = \\frac{(s+2)(s+4)}{8\\pi\\,(2^{-s/2} + s)}`, which
makes :math:`\\int f_{spec} \\cos\\theta_o\\, d\\omega_o = k_s` exactly at normal
incidence (Gotanda 2010; Akenine-Moeller et al., *Real-Time Rendering*, 4th ed.,
sec. 9.8), where the lobe's albedo is largest (it falls off roughly as
:math:`\\cos^2\\theta_i` towards grazing). The popular approximation
:math:`(s + 8) / (8\\pi)` overshoots this by up to 7.5% (near ``s = 10``) and is therefore
not used. Energy rule: the albedo is at most ``kd + ks`` per channel, so **kd + ks <= 1
guarantees that the BSDF never reflects more energy than it receives**; the constructor
enforces it for constant ``kd``/``ks`` (an error names both); for textures it is the
user's responsibility (documented, not checked texel by texel). The rule is checked on
what the BSDF reflects in the active variant: per channel in RGB, the luminance in
monochrome variants and, in spectral variants, per wavelength over 360-830 nm of the
spectra Mitsuba upsamples from RGB values (Jakob & Hanika 2019), which can exceed the
RGB values (a saturated red ``(0.4, 0.1, 0.1)`` reflects ~0.91 at 700 nm).

Variants: ``mi.Spectrum`` throughout, so the same code serves ``*_rgb``, ``*_mono``,
``*_spectral`` (the lobe selection uses the luminance of the weights at the path's
wavelengths), ``scalar_rgb``/``scalar_spectral`` and the polarized variants, where the
weight is a depolarizing Mueller matrix (the model has no Fresnel term), as stock
``diffuse`` returns.

Both lobes are importance sampled; the lobe is chosen with probability proportional to
the luminance of its weight, ``P_spec = lum(ks) / (lum(kd) + lum(ks))``. The diffuse lobe
is sampled with a cosine-weighted hemisphere, the specular lobe through its half vector,
``p(h) = (s+1)/(2 pi) (n.h)^s``, ``p(omega_o) = p(h) / (4 |omega_o . h|)`` (Walter et al.
2007, eq. 14). The returned pdf is the mixture density of both strategies, so the sample
weight is exactly ``eval / pdf``. One-sided (front side only), like ``diffuse``.

.. tabs::

    .. code-tab:: xml

        <bsdf type="blinnphong">
            <rgb name="kd" value="0.4, 0.1, 0.1"/>
            <rgb name="ks" value="0.05"/>
            <float name="shininess" value="64"/>
        </bsdf>

    .. code-tab:: python

        {'type': 'blinnphong', 'kd': {'type': 'rgb', 'value': [0.4, 0.1, 0.1]},
         'ks': 0.05, 'shininess': 64.0}
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from mirrorenv.runtime.errors import MirrorenvError, shown


def normalization(shininess):
    """``c(s) = (s+2)(s+4) / (8 pi (2^(-s/2) + s))``: the factor for which the lobe
    ``c(s) (n.h)^s`` reflects exactly all energy at normal incidence (``mi.Float`` or
    float in, same out)."""
    s = shininess
    return (s + 2.0) * (s + 4.0) / (8.0 * dr.pi * (dr.exp2(-0.5 * s) + s))


def _luminance(value, si, active):
    """Luminance of a ``mi.Spectrum`` in any variant (spectral: at ``si.wavelengths``)."""
    if mi.is_spectral:
        return mi.luminance(value, si.wavelengths, active)
    if mi.is_monochromatic:
        return value[0]
    return mi.luminance(value)


#: Wavelengths (nm) at which the energy rule is checked in spectral variants.
_WAVELENGTHS = [360.0 + 470.0 * i / 95 for i in range(96)]


def _constant(texture):
    """A constant texture's values as floats: per channel (RGB), the one channel (mono)
    or at ``_WAVELENGTHS`` (spectral); ``None`` for a spatially varying texture."""
    if texture.is_spatially_varying():
        return None
    if not mi.is_spectral:
        c = texture.eval(dr.zeros(mi.SurfaceInteraction3f))
        return [float(dr.slice(dr.detach(c[k]))) if dr.is_jit_v(mi.Float) else float(c[k])
                for k in range(dr.size_v(mi.UnpolarizedSpectrum))]
    lanes = dr.size_v(mi.UnpolarizedSpectrum)
    out = []
    batches = [_WAVELENGTHS[i:i + lanes] for i in range(0, len(_WAVELENGTHS), lanes)]
    if dr.is_jit_v(mi.Float):
        si = dr.zeros(mi.SurfaceInteraction3f, len(batches))
        si.wavelengths = mi.UnpolarizedSpectrum(*[mi.Float([b[k] for b in batches]) for k in range(lanes)])
        c = dr.detach(texture.eval(si))
        values = np.array([np.broadcast_to(np.array(c[k]), (len(batches),)) for k in range(lanes)])
        return [float(values[k, i]) for i in range(len(batches)) for k in range(lanes)]
    for b in batches:                                             # scalar_spectral
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wavelengths = mi.UnpolarizedSpectrum(*b)
        c = texture.eval(si)
        out += [float(c[k]) for k in range(lanes)]
    return out


def _texture(props, name, default):
    if name in props:
        return props.get_texture(name)
    return mi.load_dict({"type": "uniform", "value": default})


class BlinnPhongBSDF(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        self.kd = _texture(props, "kd", 0.5)
        self.ks = _texture(props, "ks", 0.2)
        shininess = props.get("shininess", 32.0)
        if isinstance(shininess, bool) or not isinstance(shininess, (int, float)):
            raise MirrorenvError(f"blinnphong: shininess must be a number >= 0, got {shown(shininess)}")
        self.shininess = mi.Float(float(shininess))
        self._rebuild()

        self.m_components = [mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide,
                             mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide]
        self.m_flags = self.m_components[0] | self.m_components[1]

    def _rebuild(self):
        s = dr.slice(dr.detach(self.shininess)) if dr.width(self.shininess) == 1 else None
        if s is None or not (s >= 0.0 and math.isfinite(s)):
            raise MirrorenvError(f"blinnphong: shininess must be a finite number >= 0, got {s}")
        kd, ks = _constant(self.kd), _constant(self.ks)
        if kd is not None and ks is not None:
            total = [a + b for a, b in zip(kd, ks)]
            if min(kd) < 0 or min(ks) < 0 or max(total) > 1.0 + 1e-6:
                if mi.is_spectral:
                    i = max(range(len(total)), key=total.__getitem__)
                    got = (f"{total[i]:.3g} at {_WAVELENGTHS[i]:.0f} nm (the spectra Mitsuba "
                           f"upsamples from RGB can exceed the RGB values)")
                else:
                    got = f"kd={[round(v, 6) for v in kd]}, ks={[round(v, 6) for v in ks]}"
                raise MirrorenvError(f"blinnphong: kd + ks must lie in [0, 1] per channel "
                                     f"(energy conservation), got {got}")

    def parameters_changed(self, keys=[]):
        self._rebuild()

    def traverse(self, callback):
        callback.put("kd", self.kd, mi.ParamFlags.Differentiable)
        callback.put("ks", self.ks, mi.ParamFlags.Differentiable)
        callback.put("shininess", self.shininess, mi.ParamFlags.Differentiable)

    # ----------------------------------------------------------------- helpers
    def _lobes(self, ctx, si, active):
        """Per-lane lobe weights, the specular selection probability and the enabled
        lobes: ``(kd, ks, p_spec, has_d, has_s)``."""
        has_d = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0)
        has_s = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1)
        kd = self.kd.eval(si, active) if has_d else mi.UnpolarizedSpectrum(0.0)
        ks = self.ks.eval(si, active) if has_s else mi.UnpolarizedSpectrum(0.0)
        lum_d = dr.detach(_luminance(kd, si, active)) if has_d else mi.Float(0.0)
        lum_s = dr.detach(_luminance(ks, si, active)) if has_s else mi.Float(0.0)
        total = lum_d + lum_s
        p_spec = dr.select(total > 0.0, lum_s / dr.select(total > 0.0, total, 1.0),
                           0.0 if has_d or not has_s else 1.0)
        return kd, ks, p_spec, has_d, has_s

    def _eval_pdf(self, ctx, si, wo, active):
        kd, ks, p_spec, has_d, has_s = self._lobes(ctx, si, active)
        cos_i = mi.Frame3f.cos_theta(si.wi)
        cos_o = mi.Frame3f.cos_theta(wo)
        active = mi.Bool(active) & (cos_i > 0.0) & (cos_o > 0.0)
        s = self.shininess
        h = dr.normalize(si.wi + wo)
        cos_h = dr.maximum(mi.Frame3f.cos_theta(h), 0.0)
        lobe = dr.power(dr.maximum(cos_h, 1e-30), s)     # (n.h)^s, finite at s = 0
        f = kd * dr.inv_pi + ks * (normalization(s) * lobe)
        pdf_d = cos_o * dr.inv_pi
        # p(omega_o) = p(h) / (4 |omega_o . h|), p(h) = (s+1)/(2 pi) (n.h)^s
        pdf_s = (dr.detach(s) + 1.0) * 0.5 * dr.inv_pi * dr.detach(lobe) \
            / (4.0 * dr.maximum(dr.abs(dr.dot(wo, h)), 1e-8))
        pdf = (1.0 - p_spec) * pdf_d + p_spec * pdf_s
        value = dr.select(active, f * cos_o, 0.0)
        if mi.is_polarized:
            # No Fresnel term, hence no polarization: a depolarizer (as stock diffuse).
            value = mi.depolarizer(value)
        return value, dr.select(active, dr.detach(pdf), 0.0)

    # ------------------------------------------------------------------ interface
    def sample(self, ctx, si, sample1, sample2, active=True):
        kd, ks, p_spec, has_d, has_s = self._lobes(ctx, si, active)
        bs = dr.zeros(mi.BSDFSample3f)
        cos_i = mi.Frame3f.cos_theta(si.wi)
        active = mi.Bool(active) & (cos_i > 0.0)
        if not (has_d or has_s):
            return bs, mi.Spectrum(0.0)

        pick_s = sample1 < p_spec
        # Diffuse: cosine-weighted hemisphere.
        wo_d = mi.warp.square_to_cosine_hemisphere(sample2)
        # Specular: half vector with cos(theta_h) = u^(1/(s+1)), then mirror wi about h.
        s = dr.detach(self.shininess)
        cos_h = dr.power(dr.maximum(sample2.x, 1e-30), 1.0 / (s + 1.0))
        sin_h = dr.safe_sqrt(1.0 - dr.square(cos_h))
        sin_phi, cos_phi = dr.sincos(2.0 * dr.pi * sample2.y)
        h = mi.Vector3f(sin_h * cos_phi, sin_h * sin_phi, cos_h)
        wo_s = 2.0 * dr.dot(si.wi, h) * h - si.wi
        bs.wo = dr.select(pick_s, wo_s, wo_d)
        bs.eta = 1.0
        bs.sampled_component = dr.select(pick_s, mi.UInt32(1), mi.UInt32(0))
        bs.sampled_type = dr.select(pick_s, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                    mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
        value, pdf = self._eval_pdf(ctx, si, bs.wo, active)
        active &= pdf > 0.0
        bs.pdf = dr.select(active, pdf, 0.0)
        return bs, dr.select(active, value / dr.select(active, pdf, 1.0), 0.0)

    def eval(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)[0]

    def pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)[1]

    def eval_pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)

    def to_string(self):
        return f"BlinnPhongBSDF[kd={self.kd}, ks={self.ks}, shininess={self.shininess}]"


def register():
    mi.register_bsdf("blinnphong", lambda props: BlinnPhongBSDF(props))
