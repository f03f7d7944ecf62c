"""
Smooth glass with a differentiable, optionally dispersive index of refraction (:monosp:`glass`)
-----------------------------------------------------------------------------------------------

.. pluginparameters::

 * - eta
   - |float|, |string| or |spectrum|
   - Relative index of refraction ``eta_interior / eta_exterior`` of the interface
     (the normal points to the exterior), a number > 0, *or* the name of a dispersive
     material with published coefficients (see below): ``bk7``, ``fused silica``,
     ``diamond``, ``water``, ``sf11``, *or* a ``<spectrum>``: uniform (``value="1.5"``)
     or tabulated over wavelengths in nm (``value="400:1.53, 700:1.51"``, linear
     between the nodes, constant beyond them; its values are the traverse key ``eta``).
     (Default: 1.5, glass in air)
   - |exposed| (number, spectrum), |differentiable|, |discontinuous|
 * - cauchy_a, cauchy_b
   - |float|
   - Cauchy's dispersion formula ``n(lambda) = A + B / lambda^2`` with ``lambda`` in
     micrometres (``B`` in um^2). Give both, instead of ``eta``.
   - |exposed|, |differentiable|, |discontinuous|
 * - B1, B2, B3, C1, C2, C3
   - |float|
   - Sellmeier's formula ``n^2(lambda) = 1 + sum_i B_i lambda^2 / (lambda^2 - C_i)``,
     ``lambda`` in micrometres, ``C_i`` in um^2 (the form of glass catalogues). Give
     ``B1``/``C1`` at least; absent terms are 0 (a fourth term ``B4``/``C4`` is accepted,
     as water's formula needs it). Instead of ``eta``.
   - |exposed|, |differentiable|, |discontinuous|
 * - dispersion
   - |string|
   - ``"on"``: a dispersive index refracts every wavelength (spectral variants) or colour
     channel (RGB) by its own index; ``"off"``: every lane uses the index at the d line,
     587.5618 nm (the fallback RGB variants had before). (Default: ``"on"``)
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
Fresnel reflectance as probability) but with a differentiable index (``mi.Float``; the
stock plugin's IOR is a plain float that cannot be fitted) that may depend on the
wavelength. Neither stock ``dielectric`` nor Blender Cycles' glass disperses light.

Theory (Whitted 1980; pbrt 4th ed. sec. 9.3): with ``cos_i`` the cosine of the incident
direction, ``F = fresnel(cos_i, eta)`` (unpolarized, ``mi.fresnel``) is the reflected
fraction; the transmitted direction follows Snell's law ``sin_t = sin_i / eta``
(:func:`mirrorenv.rendering.lighting.refract`), and in radiance transport the transmitted radiance
is scaled by ``(eta_i / eta_t)^2`` (radiance compression, pbrt eq. 9.15). Total internal
reflection gives ``F = 1``.

Sampling (non-dispersive): both lobes enabled: reflection with probability ``F``. The
sample weight is ``F / detach(F)`` (value 1) times the lobe's scale factor, so that the
derivative of ``F`` with respect to ``eta`` is kept (a detached-sampling estimator of
``dF/deta``). A context that enables only one lobe (``BSDFContext.type_mask``) gets that
lobe deterministically with weight ``F`` (or ``1 - F``): the ``envmapping`` integrator
relies on this. ``eval``/``pdf`` are zero (Dirac lobes), as for every delta BSDF.

**Dispersion.** Named materials (indices in air; ``lambda`` in um):

* ``bk7``: Schott N-BK7 Sellmeier coefficients (Schott optical glass data sheet):
  ``B = 1.03961212, 0.231792344, 1.01046945``, ``C = 0.00600069867, 0.0200179144,
  103.560653``; ``n_F = 1.52238``, ``n_d = 1.51680``, ``n_C = 1.51432``.
* ``fused silica``: Malitson, "Interspecimen comparison of the refractive index of
  fused silica", JOSA 55 (1965): ``B = 0.6961663, 0.4079426, 0.8974794``, ``sqrt(C) =
  0.0684043, 0.1162414, 9.896161``; ``n_d = 1.45846``.
* ``diamond``: Peter, "Ueber Brechungsindizes und Absorptionskonstanten des Diamanten
  zwischen 644 und 226 mu", Z. Phys. 15 (1923), two-term Sellmeier ``B = 0.3306,
  4.3356``, ``sqrt(C) = 0.1750, 0.1060`` (consistent with Phillip & Taft, Phys. Rev. 136
  (1964)); ``n_d = 2.4175``, a dispersion ``n_F - n_C = 0.026`` (BK7: 0.008): the "fire".
* ``water``: Daimon & Masumura, "Measurement of the refractive index of distilled water
  from the near-infrared region to the ultraviolet region", Appl. Opt. 46 (2007), 20 C,
  four-term Sellmeier ``B = 0.5684027565, 0.1726177391, 0.02086189578, 0.1130748688``,
  ``C = 0.005101829712, 0.01821153936, 0.02620722293, 10.69792721``; ``n_d = 1.3334``.
* ``sf11``: Schott SF11 dense flint (Schott data sheet), ``B = 1.73759695, 0.313747346,
  1.89878101``, ``C = 0.013188707, 0.0623068142, 155.23629``; ``n_d = 1.78472``, five
  times BK7's dispersion: the glass of spectroscope prisms.

*Spectral variants* (``*_spectral``): each path carries ``N`` wavelengths
(``si.wavelengths``, ``N = 4`` in Mitsuba), and each refracts by its own index
``n(lambda_k)``, so the ``N`` lanes want ``N`` different transmitted directions while a
path can follow only one. This is hero-wavelength spectral sampling (Wilkie, Nawaz,
Droske, Weidlich, Hanika, "Hero Wavelength Spectral Sampling", EGSR 2014; pbrt-v4's
``TerminateSecondary``): the path continues with the direction of *one* lane ``j``, the
other lanes are terminated (weight 0). Reflection sends every wavelength the same way
and keeps all lanes. One sample1 chooses among the ``N + 1`` outcomes:

* reflection, with probability ``Fbar = mean_k F_k``; lane ``k``'s weight is
  ``F_k / Fbar`` (each lane keeps its own Fresnel reflectance);
* transmission of lane ``j``, with probability ``(1 - F_j) / N``; weight ``N (1 - F_j)
  / (1 - F_j) = N`` for lane ``j``, 0 for the others (a lane under total internal
  reflection is never transmitted).

Each lane's expected weight is then its own ``F_k`` (reflection) and ``1 - F_k``
(transmission), so every lane stays an unbiased estimator and Mitsuba's film, which
averages the ``N`` lanes, sees the right spectrum. The factor ``N`` is Wilkie et al.'s
balance-heuristic weight becoming 1 for the hero once the other wavelengths' path
densities are zero (Mitsuba's film applies 1/N to every lane). A context that enables
only transmission picks lane ``j`` with probability ``(1 - F_j) / sum_k (1 - F_k)`` and
weight ``sum_k (1 - F_k)``.

*Path state* (:mod:`mirrorenv.rendering.dispersion`). Without it (stock ``path``,
``ptracer``) the lane is drawn afresh at every dispersive interface: a path through
``k`` dispersive refractions keeps one lane with weight ``N^k`` with probability
``N^(1-k)`` (a prism: a quarter of the paths survive, with weight 16), unbiased at the
price of that variance. An integrator that carries the path's lane (``mirror``,
``envmapping``) tells the glass through the context: with the ``LANE_STATE`` bit in
``ctx.type_mask``, ``sample1 = (h + u) / (N + 1)`` says that the path carries only lane
``h`` (``h = N``: all lanes) and ``u`` is the uniform to use. With one lane ``h``
carried the glass is an ordinary dielectric of index ``n_h`` for that lane
(reflection with probability ``F_h``, weight 1 on lane ``h``, 0 on the others): no
lane is drawn and none is lost. With all lanes the sampling above applies, and the
integrator keeps the lane it returned.

*RGB and monochrome variants* have no wavelengths: the lanes are the colour channels,
and a dispersive glass gives channel ``c`` the index averaged over that channel's
response, ``n_c = sum_lambda w_c(lambda) n(lambda)`` with ``w_c`` D65 times the
positive part of the sRGB colour-matching function (a mean over the wavelengths that
make up the channel, rather than its index at one stated wavelength, because the
deviation is to first order linear in ``n``: each channel's image then lies where
the spectral render puts that channel's energy). The sampling of the lanes is the
same as above with ``N = 3`` (one lane in mono: no dispersion to see).
``dispersion="off"`` gives every lane the index at the helium d line, 587.5618 nm
(the ``n_d`` of glass catalogues), in every variant. In every variant the index is
differentiable with respect to ``eta``, ``cauchy_a``/``cauchy_b`` and ``B_i``/``C_i``
(through Fresnel and through the refracted directions).

Flags are those of the stock ``dielectric``, so stock ``path`` treats it identically.
Variants: ``mi.Spectrum`` throughout (rgb, mono, spectral; also ``scalar_rgb`` and
``scalar_spectral``). In polarized variants the weight is a Mueller matrix built as
stock ``dielectric`` builds it: Fresnel's reflection/transmission matrices
(``mi.mueller``) per wavelength lane in place of the unpolarized Fresnel factor, rotated
into the Stokes frames of the incident and outgoing directions (the tests compare it
with stock ``dielectric`` entry by entry).

.. tabs::

    .. code-tab:: xml

        <bsdf type="glass">
            <float name="eta" value="1.5"/>
        </bsdf>
        <bsdf type="glass">
            <string name="eta" value="diamond"/>
        </bsdf>
        <bsdf type="glass">
            <float name="cauchy_a" value="1.5046"/>
            <float name="cauchy_b" value="0.0042"/>
        </bsdf>

    .. code-tab:: python

        {'type': 'glass', 'eta': 1.5}
        {'type': 'glass', 'eta': 'diamond'}
        {'type': 'glass', 'B1': 1.03961212, 'B2': 0.231792344, 'B3': 1.01046945,
         'C1': 0.00600069867, 'C2': 0.0200179144, 'C3': 103.560653}
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from mirrorenv.rendering.dispersion import (LANE_STATE, channel_indices, channel_weights,
                                            decode_lane, lane_count)
from mirrorenv.rendering.lighting import fresnel, reflect, refract
from mirrorenv.rendering.props import props_choice, props_float
from mirrorenv.runtime.errors import MirrorenvError

#: The helium d line (nm): where ``dispersion="off"`` evaluates a dispersive index.
D_LINE_NM = 587.5618
#: Values of the ``dispersion`` property.
DISPERSION = ("on", "off")

#: Named materials: Sellmeier ``(B_i, C_i)`` pairs, ``C_i`` in um^2 (sources in the
#: module docstring).
MATERIALS = {
    "bk7": ((1.03961212, 0.00600069867), (0.231792344, 0.0200179144),
            (1.01046945, 103.560653)),
    "fused silica": ((0.6961663, 0.0684043 ** 2), (0.4079426, 0.1162414 ** 2),
                     (0.8974794, 9.896161 ** 2)),
    "diamond": ((0.3306, 0.1750 ** 2), (4.3356, 0.1060 ** 2)),
    "water": ((0.5684027565, 0.005101829712), (0.1726177391, 0.01821153936),
              (0.02086189578, 0.02620722293), (0.1130748688, 10.69792721)),
    "sf11": ((1.73759695, 0.013188707), (0.313747346, 0.0623068142),
             (1.89878101, 155.23629)),
}
_ALIASES = {"n bk7": "bk7", "fusedsilica": "fused silica", "silica": "fused silica"}
_SELLMEIER_TERMS = 4
#: Wavelengths (nm) at which a dispersive index is checked to be finite and > 0.
_CHECK_NM = [360.0 + 470.0 * i / 47 for i in range(48)]


def sellmeier(lam_um, terms):
    """``n(lambda) = sqrt(1 + sum_i B_i lambda^2 / (lambda^2 - C_i))``: ``lam_um``
    (``mi.Float`` or float, micrometres), ``terms`` ``[(B_i, C_i), ...]`` (C in um^2)."""
    l2 = dr.square(lam_um)
    n2 = 1.0
    for b, c in terms:
        n2 = n2 + b * l2 / (l2 - c)
    return dr.sqrt(n2)


def cauchy(lam_um, a, b):
    """``n(lambda) = A + B / lambda^2`` (``lambda`` in micrometres, ``B`` in um^2)."""
    return a + b / dr.square(lam_um)


def _interpolate(nodes_nm, values, lam):
    """Piecewise-linear ``values`` (``mi.Float``, one per node, differentiable) at
    wavelengths ``lam`` (``mi.Float``, nm), constant beyond the end nodes
    ``nodes_nm`` (host floats, increasing)."""
    if not dr.is_jit_v(mi.Float):                   # scalar variants: host values
        v = [float(x) for x in values] if hasattr(values, "__len__") else [float(values)]
        return float(np.interp(float(lam), nodes_nm, v))
    nodes = mi.Float(nodes_nm)
    m = len(nodes_nm)
    i = mi.UInt32(0)
    for k in range(1, m - 1):                       # segment index: nodes below lam
        i += dr.select(lam >= nodes_nm[k], 1, 0)
    x0, x1 = dr.gather(mi.Float, nodes, i), dr.gather(mi.Float, nodes, i + 1)
    v0, v1 = dr.gather(mi.Float, values, i), dr.gather(mi.Float, values, i + 1)
    t = dr.clip((lam - x0) / (x1 - x0), 0.0, 1.0)
    return v0 + t * (v1 - v0)


def _texture(props, name: str):
    """Texture property ``name`` (a float/rgb becomes a uniform/srgb texture), default 1."""
    if name in props:
        return props.get_texture(name)
    return mi.load_dict({"type": "uniform", "value": 1.0})


def _host(x) -> float:
    """A width-1 ``mi.Float`` (or a float) as a Python float, detached."""
    if isinstance(x, (int, float)):
        return float(x)
    return float(dr.slice(dr.detach(x))) if dr.width(x) == 1 else float("nan")


class GlassBSDF(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        self._read_index(props)
        self.dispersion = props_choice(props, "dispersion", "on", DISPERSION)
        if self.dispersive and not mi.is_spectral:
            channel_weights()           # (the CIE tables, read here: not inside a kernel)
        self.specular_reflectance = _texture(props, "specular_reflectance")
        self.specular_transmittance = _texture(props, "specular_transmittance")
        self._rebuild()

        # Same flags as the stock `dielectric` (checked by the tests).
        common = mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide | mi.BSDFFlags.NonSymmetric
        self.m_components = [mi.BSDFFlags.DeltaReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide,
                             mi.BSDFFlags.DeltaTransmission | common]
        self.m_flags = self.m_components[0] | self.m_components[1]

    # -------------------------------------------------------------- the index
    def _read_index(self, props):
        """Set ``self.model`` ('constant', 'cauchy', 'sellmeier', 'tabulated'),
        ``self.material`` (a name or None) and the parameters: ``self.eta``, or
        ``self.cauchy_a``/``_b``, or ``self.B``/``self.C`` (lists of ``mi.Float``, the
        traverse keys B1.., C1..), or ``self.tab_nm``/``self.tab_n``."""
        cauchy_keys = [k for k in ("cauchy_a", "cauchy_b") if k in props]
        sell_keys = [f"{x}{i}" for i in range(1, _SELLMEIER_TERMS + 1) for x in "BC"
                     if f"{x}{i}" in props]
        given = (["eta"] if "eta" in props else []) + (["cauchy_a/cauchy_b"] if cauchy_keys else []) \
            + (["B1../C1.."] if sell_keys else [])
        if len(given) > 1:
            raise MirrorenvError(f"glass: give one of eta, cauchy_a/cauchy_b or B1../C1.., "
                                 f"got {' and '.join(given)}")
        self.material = None
        if cauchy_keys:
            if len(cauchy_keys) != 2:
                raise MirrorenvError("glass: cauchy_a and cauchy_b must be given together, "
                                     f"got only {cauchy_keys[0]}")
            self.model = "cauchy"
            self.cauchy_a = mi.Float(props_float(props, "cauchy_a", None, positive=True))
            self.cauchy_b = mi.Float(props_float(props, "cauchy_b", None))
            return
        if sell_keys:
            self.model = "sellmeier"
            terms = []
            for i in range(1, _SELLMEIER_TERMS + 1):
                b, c = f"B{i}", f"C{i}"
                if (b in props) != (c in props):
                    raise MirrorenvError(f"glass: Sellmeier terms need both {b} and {c}, "
                                         f"got only {b if b in props else c}")
                if b in props:
                    terms.append((props_float(props, b, None),
                                  props_float(props, c, None, minimum=0.0)))
            if "B1" not in props:
                raise MirrorenvError("glass: a Sellmeier index needs B1 and C1")
            self._set_sellmeier(terms)
            return
        eta = props.get("eta", 1.5) if "eta" in props else 1.5
        if hasattr(eta, "is_uniform") and hasattr(eta, "wavelengths"):   # a <spectrum>
            self._read_spectrum(eta)
            return
        if isinstance(eta, str):
            try:                      # a number given as a string (an XML $parameter)
                eta = float(eta)
            except ValueError:
                pass
        if isinstance(eta, str):
            key = " ".join(eta.lower().replace("_", " ").replace("-", " ").split())
            key = _ALIASES.get(key, key)
            if key not in MATERIALS:
                raise MirrorenvError(f"glass: eta must be a number > 0, a <spectrum> or one of "
                                     f"{', '.join(MATERIALS)}, got {eta!r}")
            self.model, self.material = "sellmeier", key
            self._set_sellmeier(MATERIALS[key])
            return
        if isinstance(eta, bool) or not isinstance(eta, (int, float)):
            got = " ".join(repr(eta).split())
            raise MirrorenvError(f"glass: eta must be a number > 0, a <spectrum> or one of "
                                 f"{', '.join(MATERIALS)}, got {got[:80]}")
        self.model = "constant"
        self.eta = mi.Float(float(eta))

    def _read_spectrum(self, spectrum):
        """``<spectrum name="eta" value="1.5"/>`` (uniform: a constant index) or
        ``value="400:1.53, 700:1.51"``: an index tabulated over wavelengths (nm),
        interpolated linearly and held constant beyond the end points (Mitsuba's own
        irregular spectra fall to 0 outside their range, which would be no index)."""
        values = [float(v) for v in spectrum.values]
        uniform = spectrum.is_uniform() if callable(spectrum.is_uniform) else spectrum.is_uniform
        if uniform:
            self.model, self.eta = "constant", mi.Float(values[0])
            return
        nm = [float(w) for w in spectrum.wavelengths]
        if len(nm) < 2 or any(b <= a for a, b in zip(nm, nm[1:])):
            raise MirrorenvError(f"glass: an eta spectrum needs >= 2 strictly increasing "
                                 f"wavelengths, got {nm}")
        # (scalar variants: a host list; JIT: one differentiable mi.Float array)
        self.model, self.tab_nm = "tabulated", nm
        self.tab_n = mi.Float(values) if dr.is_jit_v(mi.Float) else values

    def _set_sellmeier(self, terms):
        self.B = [mi.Float(float(b)) for b, _ in terms]
        self.C = [mi.Float(float(c)) for _, c in terms]

    def index(self, wavelength_nm):
        """Absolute index ``n(lambda)`` (``mi.Float``, differentiable in the
        coefficients) at ``wavelength_nm`` (``mi.Float`` or float, nm)."""
        if self.model == "constant":
            return self.eta
        if self.model == "tabulated":
            return _interpolate(self.tab_nm, self.tab_n, mi.Float(wavelength_nm))
        lam = mi.Float(wavelength_nm) * 1e-3
        if self.model == "cauchy":
            return cauchy(lam, self.cauchy_a, self.cauchy_b)
        return sellmeier(lam, list(zip(self.B, self.C)))

    @property
    def dispersive(self) -> bool:
        """The index depends on the wavelength (whatever ``dispersion`` says)."""
        return self.model != "constant"

    @property
    def disperses(self) -> bool:
        """This glass sends its lanes (wavelengths, channels) different ways in this
        variant: a dispersive index, ``dispersion="on"``, more than one lane."""
        return self.dispersive and self.dispersion == "on" and lane_count() > 1

    def lane_indices(self, si):
        """The index of each lane, ``N`` entries (``mi.Float``): ``n(lambda_k)`` at the
        path's wavelengths (spectral), the response-averaged index of each channel
        (RGB: :func:`mirrorenv.rendering.dispersion.channel_indices`; mono: one),
        ``N`` times the one index if this glass does not disperse."""
        N = lane_count()
        if not self.dispersive:
            return [self.eta] * N
        if self.dispersion == "off":
            return [self.index(D_LINE_NM)] * N
        if mi.is_spectral:
            return [self.index(si.wavelengths[k]) for k in range(N)]
        return channel_indices(self.index)

    def _rebuild(self):
        # Validation on the host values; the parameters stay differentiable mi.Floats.
        if self.model == "constant":
            eta = _host(self.eta)
            if not (eta > 0.0 and math.isfinite(eta)):
                raise MirrorenvError(f"glass: eta must be a finite number > 0, got {eta}")
            return
        if self.model == "tabulated":
            # Linear between the nodes: the nodes' values bound the index.
            for lam, n in zip(self.tab_nm, np.atleast_1d(np.array(self.tab_n, dtype=float))):
                if not (math.isfinite(n) and n > 0.0):
                    raise MirrorenvError(f"glass: the eta spectrum must be finite and > 0, "
                                         f"got {n:g} at {lam:g} nm")
            return
        elif self.model == "cauchy":
            a, b = _host(self.cauchy_a), _host(self.cauchy_b)
            values = [a + b / (lam * 1e-3) ** 2 for lam in _CHECK_NM]
            what = "cauchy_a + cauchy_b / lambda^2"
        else:
            terms = [(_host(b), _host(c)) for b, c in zip(self.B, self.C)]
            for i, (b, c) in enumerate(terms, start=1):
                if b != 0.0 and 0.36 ** 2 <= c <= 0.83 ** 2:
                    raise MirrorenvError(f"glass: Sellmeier term {i} has a pole at "
                                         f"{1e3 * math.sqrt(c):.0f} nm, inside 360-830 nm "
                                         f"(C{i} = {c:g} um^2)")
            values = []
            for lam in _CHECK_NM:
                l2 = (lam * 1e-3) ** 2
                n2 = 1.0 + sum(b * l2 / (l2 - c) if l2 != c else math.inf for b, c in terms)
                values.append(math.sqrt(n2) if n2 > 0 and math.isfinite(n2) else math.nan)
            what = f"the Sellmeier formula ({self.material or 'B1../C1..'})"
        for lam, n in zip(_CHECK_NM, values):
            if not (math.isfinite(n) and n > 0.0):
                raise MirrorenvError(f"glass: {what} must give a finite index > 0 over "
                                     f"360-830 nm, got n = {n:g} at {lam:.0f} nm")

    def parameters_changed(self, keys=[]):
        self._rebuild()

    def traverse(self, callback):
        flags = mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous
        if self.model == "constant":
            callback.put("eta", self.eta, flags)
        elif self.model == "tabulated":
            if dr.is_jit_v(mi.Float):
                callback.put("eta", self.tab_n, flags)
        elif self.model == "cauchy":
            callback.put("cauchy_a", self.cauchy_a, flags)
            callback.put("cauchy_b", self.cauchy_b, flags)
        else:
            for i, (b, c) in enumerate(zip(self.B, self.C), start=1):
                callback.put(f"B{i}", b, flags)
                callback.put(f"C{i}", c, flags)
        callback.put("specular_reflectance", self.specular_reflectance, mi.ParamFlags.Differentiable)
        callback.put("specular_transmittance", self.specular_transmittance, mi.ParamFlags.Differentiable)

    # ------------------------------------------------------------------ sampling
    def sample(self, ctx, si, sample1, sample2, active=True):
        has_r = ctx.is_enabled(mi.BSDFFlags.DeltaReflection, 0)
        has_t = ctx.is_enabled(mi.BSDFFlags.DeltaTransmission, 1)
        bs = dr.zeros(mi.BSDFSample3f)
        if not (has_r or has_t):
            return bs, mi.Spectrum(0.0)
        if self.disperses:
            lane = None
            if int(ctx.type_mask) & LANE_STATE:         # the integrator's path state
                lane, sample1 = decode_lane(sample1, lane_count())
            bs, weight, selected_r, eta_ti, F, eta = self._sample_dispersive(si, sample1, has_r, has_t, lane)
        else:
            eta = self.lane_indices(si)[0]
            bs, weight, selected_r, eta_ti, F = self._sample_single(si, sample1, eta, has_r, has_t)
        if mi.is_polarized:
            weight = self._mueller_weight(ctx, si, bs, weight, selected_r, F, eta)

        scale = dr.select(selected_r, self.specular_reflectance.eval(si, active),
                          self.specular_transmittance.eval(si, active))
        if mi.is_polarized:
            scale = mi.mueller.absorber(mi.UnpolarizedSpectrum(scale))
        if ctx.mode == mi.TransportMode.Radiance:
            # Radiance compression across the interface (pbrt eq. 9.15).
            scale = dr.select(selected_r, scale, scale * dr.square(eta_ti))
        bs.sampled_component = dr.select(selected_r, mi.UInt32(0), mi.UInt32(1))
        bs.sampled_type = dr.select(selected_r, mi.UInt32(+mi.BSDFFlags.DeltaReflection),
                                    mi.UInt32(+mi.BSDFFlags.DeltaTransmission))
        # (Under total internal reflection a transmission-only context gets weight
        # 1 - F = 0 with pdf 1, as the stock plugin returns.)
        active = mi.Bool(active)
        bs.pdf = dr.select(active, bs.pdf, 0.0)
        return bs, dr.select(active, weight * scale, 0.0)

    def _sample_single(self, si, sample1, eta, has_r, has_t):
        """One index ``eta`` for every lane: ``(bs, weight, selected_r, eta_ti)``."""
        bs = dr.zeros(mi.BSDFSample3f)
        # Local frame: the normal is +z and si.wi points away from the surface.
        n_local = mi.Vector3f(0.0, 0.0, 1.0)
        d_local = -si.wi
        t_local, F, valid_t = refract(d_local, n_local, eta)
        _, _, eta_it, eta_ti = fresnel(mi.Frame3f.cos_theta(si.wi), eta)

        if has_r and has_t:
            selected_r = (sample1 <= dr.detach(F)) | (valid_t == False)   # noqa: E712 (also scalar)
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
        return bs, mi.UnpolarizedSpectrum(weight), selected_r, eta_ti, F

    def _mueller_weight(self, ctx, si, bs, weight, selected_r, F, eta):
        """Polarized variants: the sample weight as a Mueller matrix, as stock
        ``dielectric`` builds it: Fresnel's reflection/transmission matrices
        (``mi.mueller.specular_reflection``/``_transmission``, per wavelength lane) in
        place of the unpolarized Fresnel factor of ``weight``, rotated into the Stokes
        frames of the incident and outgoing directions (light arrives along
        ``-wo_hat`` and leaves along ``wi_hat``)."""
        radiance = ctx.mode == mi.TransportMode.Radiance
        wo_hat = bs.wo if radiance else si.wi
        wi_hat = si.wi if radiance else bs.wo
        N = dr.size_v(mi.UnpolarizedSpectrum)
        cos_o = mi.Frame3f.cos_theta(wo_hat)
        etas = list(eta) if isinstance(eta, (list, tuple)) else [eta] * N
        F = mi.UnpolarizedSpectrum(*F) if isinstance(F, (list, tuple)) else mi.UnpolarizedSpectrum(F)

        def per_lane(fn):
            # Mueller matrix per lane k from the Float form (Complex2f index: the binding
            # of the lane-wise form wants a complex spectrum), assembled into the
            # variant's Spectrum (a Mueller matrix of wavelength lanes).
            mats = [fn(cos_o, mi.Complex2f(mi.Float(e), 0.0)) for e in etas]
            out = dr.zeros(mi.Spectrum, dr.width(cos_o))
            for r in range(4):
                for c in range(4):
                    out[r][c] = mi.UnpolarizedSpectrum(*[m[r][c] for m in mats])
            return out
        R = per_lane(mi.mueller.specular_reflection)
        T = mi.mueller.specular_transmission(mi.UnpolarizedSpectrum(cos_o),
                                             mi.UnpolarizedSpectrum(*etas))
        # weight = (Fresnel factor of each lane) x (the rest): keep the rest.
        f_sel = dr.select(selected_r, F, 1.0 - F)
        rest = dr.select(f_sel > 0.0, weight / dr.select(f_sel > 0.0, f_sel, 1.0), 0.0)
        M = dr.select(selected_r, R, T) * mi.mueller.absorber(dr.detach(rest) + (rest - dr.detach(rest)))
        n = mi.Vector3f(0.0, 0.0, 1.0)
        s_in, s_out = dr.cross(n, -wo_hat), dr.cross(n, wi_hat)
        collinear = dr.all(s_in == 0.0)
        s_in = dr.select(collinear, mi.Vector3f(1.0, 0.0, 0.0), s_in)
        s_out = dr.select(collinear, mi.Vector3f(1.0, 0.0, 0.0), s_out)
        return mi.mueller.rotate_mueller_basis(
            M, -wo_hat, dr.normalize(s_in), mi.mueller.stokes_basis(-wo_hat),
            wi_hat, dr.normalize(s_out), mi.mueller.stokes_basis(wi_hat))

    def _sample_dispersive(self, si, sample1, has_r, has_t, lane=None):
        """Hero-wavelength sampling, one index per lane (see docstring):
        ``(bs, weight, selected_r, eta_ti, F, etas)``. ``lane`` (``mi.UInt32`` or None):
        the path state, the one lane the path still carries (``N``: all)."""
        bs = dr.zeros(mi.BSDFSample3f)
        n_local = mi.Vector3f(0.0, 0.0, 1.0)
        d_local = -si.wi
        cos_i = mi.Frame3f.cos_theta(si.wi)
        N = lane_count()
        etas = self.lane_indices(si)

        # ---- Per lane k: index n_k, Fresnel F_k, transmitted direction t_k ----------
        lanes = []
        for k in range(N):
            t_k, F_k, _ = refract(d_local, n_local, etas[k])
            _, _, eta_it_k, eta_ti_k = fresnel(cos_i, etas[k])
            lanes.append((t_k, F_k, eta_it_k, eta_ti_k))
        F = [lane_k[1] for lane_k in lanes]
        # The lanes the path carries: all, or the one of its path state.
        live = [True] * N if lane is None else [(lane == N) | (lane == k) for k in range(N)]
        n_live = mi.Float(N) if lane is None else dr.select(lane == N, float(N), 1.0)
        T = [dr.select(live[k], 1.0 - F[k], 0.0) for k in range(N)]   # transmitted fraction
        F_mean = sum((dr.select(live[k], F[k], 0.0) for k in range(1, N)),
                     dr.select(live[0], F[0], 0.0)) / n_live
        T_sum = sum(T[1:], T[0])

        # ---- One sample1 picks reflection (P = mean F) or lane j (P = T_j / n_live) --
        if has_r and has_t:
            selected_r = sample1 < dr.detach(F_mean)
            u_t = (sample1 - dr.detach(F_mean)) / dr.maximum(1.0 - dr.detach(F_mean), 1e-12) \
                * dr.detach(T_sum)
        else:
            selected_r = mi.Bool(has_r)
            u_t = sample1 * dr.detach(T_sum)
        # j: the first lane whose cumulative T exceeds u_t (the last transmitting one
        # where rounding puts u_t past the total; N where no lane transmits).
        j, last, cdf = mi.UInt32(N), mi.UInt32(N), mi.Float(0.0)
        for k in range(N):
            cdf = cdf + dr.detach(T[k])
            j = dr.select((j == N) & (dr.detach(T[k]) > 0.0) & (u_t < cdf), mi.UInt32(k), j)
            last = dr.select(dr.detach(T[k]) > 0.0, mi.UInt32(k), last)
        j = dr.select(j == N, last, j)

        def of_lane(values):
            out = values[0]
            for k in range(1, N):
                out = dr.select(j == k, values[k], out)
            return out

        T_j = of_lane(T)
        ok_j = (j < N) & (dr.detach(T_j) > 0.0)
        # Weights: reflection F_k / mean F (the lanes carried); transmission of lane j:
        # n_live T_j / detach(T_j) (value n_live; keeps dT_j), the other lanes 0.
        live_w = [dr.select(live[k], 1.0, 0.0) for k in range(N)]
        if has_r and has_t:
            w_r = mi.UnpolarizedSpectrum(*[F[k] * live_w[k] for k in range(N)]) \
                / dr.maximum(dr.detach(F_mean), 1e-12)
            w_j = n_live * T_j / dr.select(ok_j, dr.detach(T_j), 1.0)
            bs.pdf = dr.select(selected_r, dr.detach(F_mean), dr.detach(T_j) / n_live)
        elif has_r:
            w_r = mi.UnpolarizedSpectrum(*[F[k] * live_w[k] for k in range(N)])
            w_j = mi.Float(0.0)
            bs.pdf = mi.Float(1.0)
        else:
            w_r = mi.UnpolarizedSpectrum(0.0)
            # (f / pdf with f = T_j, pdf = detach(T_j / T_sum): the derivative is T_j's)
            w_j = dr.detach(T_sum) * T_j / dr.select(ok_j, dr.detach(T_j), 1.0)
            bs.pdf = dr.select(ok_j, dr.detach(T_j / dr.maximum(T_sum, 1e-12)), 1.0)
        w_j = dr.select(ok_j, w_j, 0.0)
        w_t = mi.UnpolarizedSpectrum(*[dr.select(j == k, w_j, 0.0) for k in range(N)])
        weight = dr.select(selected_r, w_r, w_t)

        bs.wo = dr.select(selected_r, reflect(d_local, n_local), of_lane([l[0] for l in lanes]))
        bs.eta = dr.select(selected_r, 1.0, of_lane([l[2] for l in lanes]))
        return bs, weight, selected_r, of_lane([l[3] for l in lanes]), F, etas

    # Dirac lobes: nothing to evaluate for a given pair of directions.
    def eval(self, ctx, si, wo, active=True):
        return mi.Spectrum(0.0)

    def pdf(self, ctx, si, wo, active=True):
        return mi.Float(0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        return mi.Spectrum(0.0), mi.Float(0.0)

    def to_string(self):
        if self.model == "constant":
            return f"GlassBSDF[eta={self.eta}]"
        name = self.material or self.model
        return f"GlassBSDF[eta={name} (dispersive), n_d={_host(self.index(D_LINE_NM)):.5f}]"


def register():
    mi.register_bsdf("glass", lambda props: GlassBSDF(props))
