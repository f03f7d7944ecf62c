"""How an iteration turns texels into images: the :class:`Transport` interface.

* :class:`RenderTransport`: the integrator renders every view every iteration (any
  scene, any differentiable integrator, and the IOR fit, which moves the rays).
* :class:`CachedTransport`: in a scene of mirrors and smooth dielectrics lit only by
  the environment, a pixel is linear in the map, ``I = sum_s w_s beta_s E(d_s)``, and
  the delta chains (``d_s``, ``beta_s``) do not depend on ``E``. They are walked once
  per sample set by the integrator's own ``escape_chains`` (so its ``max_depth`` and
  its handling of dielectrics hold), the bilinear taps of every ``d_s`` are
  precomputed with the form's own lookup, and an iteration is a gather and a splat.

:func:`choose` picks by *capability*: an integrator object with an ``escape_chains``
method gets the cached transport, whatever it is called or however it was made
(``integrator="mirror"``, ``mi.load_dict({"type": "mirror"})``, the scene's own).
Stock ``path``/``prb`` have no such method and render every iteration: they would
trace the same ``E S* L`` paths in such a scene, but with their own depth convention
and Russian roulette, so no equivalence is assumed.
"""

from __future__ import annotations

from ..forms.mapping import gather_taps
from ..runtime.errors import MirrorenvError

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


class Transport:
    """Interface: ``resample(views, seeds)`` draws a new sample set for ``views``;
    ``images(texels, eta, views, seeds, sun=None)`` returns one differentiable
    ``mi.TensorXf`` image per view from the texel tensor (``grid + (3,)``), the sun
    component ``sun`` (the same shape, or ``None``) and the IOR (or ``None``). The
    texels are read by the form's bilinear lookup; the sun as :attr:`sun_lookup` says."""
    name = ""
    #: iterations between new sample sets (1: every iteration draws fresh samples)
    resample_every = 1
    #: how ``images`` reads the sun component: ``"bilinear"`` (added to the texels)
    #: or ``"nearest"`` (the texel that contains the direction: a box over the texel)
    sun_lookup = "bilinear"

    def resample(self, views, seeds) -> None:
        pass

    def images(self, texels, eta, views, seeds, sun=None) -> list:
        raise NotImplementedError


class RenderTransport(Transport):
    name = "render"

    def __init__(self, scene, params, key, eta_key, form, integrator, spp):
        self.scene, self.params, self.key, self.eta_key = scene, params, key, eta_key
        self.form, self.integrator, self.spp = form, integrator, spp

    def images(self, texels, eta, views, seeds, sun=None):
        import mitsuba as mi
        if sun is not None:     # (the scene's emitter reads one map: bilinear)
            texels = mi.TensorXf(texels.array + sun.array, texels.shape)
        self.params[self.key] = self.form.to_data(texels)
        if eta is not None:
            self.params[self.eta_key] = type(self.params[self.eta_key])(eta)
        self.params.update()
        return [mi.render(self.scene, self.params, integrator=self.integrator, sensor=k,
                          spp=self.spp, seed=s0, seed_grad=s1)
                for k, (s0, s1) in zip(views, seeds)]


class CachedTransport(Transport):
    name = "cached"
    sun_lookup = "nearest"

    def __init__(self, scene, form, integrator, spp, resample_every):
        self.scene, self.form, self.integrator = scene, form, integrator
        self.spp, self.resample_every = spp, resample_every
        self.caches = {}

    def resample(self, views, seeds):
        sensors = self.scene.sensors()
        for k, (s0, _) in zip(views, seeds):
            self.caches[k] = None        # free the old chains first
            self.caches[k] = ChainCache(self.scene, sensors[k], self.integrator, self.form,
                                        self.spp, s0)

    def images(self, texels, eta, views, seeds, sun=None):
        return [self.caches[k].render_texels(texels, sun) for k in views]


class ChainCache:
    """The escaped delta chains of one view, walked once by ``integrator.escape_chains``:
    per leaf its film position, world direction ``d``, throughput ``beta`` (ray weight
    included), the four bilinear taps of ``d`` in ``form`` and the texel that contains
    ``d`` (:func:`nearest_tap`). Memory per leaf: about 17 floats."""

    def __init__(self, scene, sensor, integrator, form, spp, seed):
        import drjit as dr
        import mitsuba as mi
        gen = integrator if hasattr(integrator, "sample_rays") else mi.load_dict({"type": "prb"})
        self.film = sensor.film()
        with dr.suspend_grad():
            sampler, self.spp = gen.prepare(sensor, seed, spp, [])
            # Jittered camera samples (ADIntegrator's own, not the integrator's): the
            # leaves are point lookups, whose mean over jittered samples is the
            # pixel's box. A filtering integrator's strata centres (``mirror``'s
            # filter="footprint") would read the same spp points of every pixel in
            # every sample set: no noise left to average, a fixed aliasing bias
            # (sunrise, cube 32: median texel error 3.6%, energy 1.05).
            ray, weight, self.pos = mi.ad.common.ADIntegrator.sample_rays(
                gen, scene, sensor, sampler)
            index, d, beta = integrator.escape_chains(scene, sampler, mi.Ray3f(ray))
            self.wavelengths = ray.wavelengths
            self.leaf_pos = dr.gather(type(self.pos), self.pos, index)
            if dr.width(self.wavelengths) > 1 or mi.is_spectral:
                self.leaf_wavelengths = dr.gather(type(ray.wavelengths), ray.wavelengths, index)
            else:
                self.leaf_wavelengths = ray.wavelengths
            w = weight if dr.width(weight) == 1 else dr.gather(type(weight), weight, index)
            self.beta = beta * w
            self.d = d
            # the fit's environment has an identity to_world: world = local directions
            self.taps = form.lookup_taps(d)
            self.nearest = nearest_tap(self.taps)
            dr.eval(self.pos, self.leaf_pos, self.beta, self.d, self.taps, self.nearest)
        self.leaves = dr.width(index)

    def render(self, emitter):
        """The view's image with environment ``emitter`` (any emitter: its own ``eval``)."""
        import drjit as dr
        import mitsuba as mi
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(self.d))
        si.wi = -self.d
        return self._splat(emitter.eval(si) * self.beta)

    def render_texels(self, texels, sun=None):
        """The view's image with the map's ``texels`` (``mi.TensorXf``, grid + (3,), or
        ``None``) through the precomputed bilinear taps plus the sun component ``sun``
        (the same, or ``None``) read at the texel that contains each direction;
        differentiable with respect to both."""
        import drjit as dr
        import mitsuba as mi
        value = dr.zeros(mi.Color3f, dr.width(self.d))
        if texels is not None:
            value = gather_taps(mi.Color3f, texels.array, self.taps)
        if sun is not None:
            value = value + dr.gather(mi.Color3f, sun.array, self.nearest)
        return self._splat(value * self.beta)

    def _splat(self, value):
        import mitsuba as mi
        splat = mi.ad.common.ADIntegrator._splat_to_block
        self.film.prepare([])
        block = self.film.create_block()
        # every camera sample counts in the pixel's weight (also those whose chain did
        # not escape); the leaves then add their radiance with weight 0
        splat(block, self.film, self.pos, value=mi.Spectrum(0.0), weight=1.0,
              alpha=mi.Float(1.0), aovs=[], wavelengths=self.wavelengths)
        splat(block, self.film, self.leaf_pos, value=value, weight=0.0, alpha=mi.Float(0.0),
              aovs=[], wavelengths=self.leaf_wavelengths)
        self.film.put_block(block)
        return self.film.develop()


def nearest_tap(taps):
    """The texel that contains each direction, from its bilinear ``taps`` (the form's
    :meth:`lookup_taps`): the tap of the largest weight (both of its axes' weights
    are over 1/2 exactly where the direction lies in that texel). ``mi.UInt32``.
    Why the fit reads its sun component so (:meth:`FitProblem.set_sun`): the box
    truth's sun texel holds a sun smaller than the texel, whose light the references
    show only in the directions of that texel; a bilinear lookup spreads it over the
    ring of neighbouring texels, which the log map then darkens to make up for it."""
    import drjit as dr
    idx, w = taps[0]
    for i2, w2 in taps[1:]:
        better = w2 > w
        idx = dr.select(better, i2, idx)
        w = dr.select(better, w2, w)
    return idx


def choose(requested: str, integrator, *, fit_ior: bool, other_emitters: bool):
    """``("render" | "cached", reason)`` for the ``requested`` transport (``auto``,
    ``render``, ``cached``). ``cached`` needs the integrator's ``escape_chains``, no IOR
    fit (the chains would move) and no emitter but the environment (the chains ignore
    area lights); a non-delta surface is found when the chains are walked."""
    why = None
    if not hasattr(integrator, "escape_chains"):
        why = "the integrator has no escape_chains (a delta-chain walk); use 'mirror'"
    elif fit_ior:
        why = "fit_ior moves the refracted rays"
    elif other_emitters:
        why = "the scene has emitters other than the environment"
    if requested == "cached" and why:
        raise MirrorenvError(f"transport 'cached': not possible here: {why}")
    if requested == "auto":
        return ("render" if why else "cached"), why
    return requested, why
