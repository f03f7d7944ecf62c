"""Geometric optics shared by the ``mirror``/``envmapping`` integrators and the ``glass``
BSDF (:func:`reflect`, :func:`refract`, :func:`fresnel`), and the local shading both
integrators apply to non-mirror surfaces (:func:`direct_lighting` and its helpers).

Conventions (the same in every function):

* ``d`` is an *incident ray direction*, a unit ``mi.Vector3f`` pointing **towards** the
  surface (so ``dot(d, n) < 0`` on the side the normal points to);
* ``n`` is a unit normal (any frame: world space in the integrators, ``(0, 0, 1)`` in a
  BSDF's local frame);
* ``eta`` is the *relative* index of refraction ``eta_t / eta_i`` of the interface for
  light arriving from the side ``n`` points to (glass in air: 1.5). Light arriving from
  the other side sees ``1 / eta``; the functions handle both sides.

Every function works on Dr.Jit arrays of any width (one lane per ray) and is
differentiable in all its inputs. They are resolved against ``mi.*`` at call time, so
they serve every Mitsuba variant.

References: Whitted, "An improved illumination model for shaded display", CACM 1980;
Pharr, Jakob, Humphreys, *Physically Based Rendering* (4th ed.), sec. 9.3 (specular
reflection and transmission); Mitsuba 3's ``mi.fresnel``.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi


def reflect(d, n):
    """Mirror reflection of the incident direction ``d`` about ``n``.

    ``r = d - 2 (n . d) n`` (with ``v = -d`` towards the eye this is the lecture's
    ``r = 2 (n . v) n - v``). ``d``, ``n``: ``mi.Vector3f``, unit. Returns a unit
    ``mi.Vector3f``; the side of ``n`` does not matter.
    """
    return d - 2.0 * dr.dot(n, d) * n


def fresnel(cos_theta_i, eta):
    """Unpolarized Fresnel reflectance of a smooth dielectric interface.

    ``cos_theta_i``: ``mi.Float``, cosine between the normal and the direction *towards
    the incident side* (``-dot(d, n)``); positive on the side ``n`` points to, negative
    on the other. ``eta``: relative IOR as above. Returns ``(F, cos_theta_t, eta_it,
    eta_ti)`` of Mitsuba's ``mi.fresnel``: reflectance ``F`` in [0, 1] (1 under total
    internal reflection), the signed cosine of the transmitted direction (opposite sign to
    ``cos_theta_i``, 0 under TIR), and the relative IOR along the direction of travel and
    its reciprocal.
    """
    return mi.fresnel(mi.Float(cos_theta_i), mi.Float(eta))


def refract(d, n, eta):
    """Refraction of the incident direction ``d`` at an interface with normal ``n``.

    Snell's law ``eta_i sin(theta_i) = eta_t sin(theta_t)``, written as in pbrt/Mitsuba:
    with ``cos_i = -d . n`` and ``(F, cos_t, eta_it, eta_ti) = fresnel(cos_i, eta)``,
    ``t = eta_ti d + (eta_ti cos_i + cos_t) n`` (the tangential part scales by
    ``eta_ti``, the normal part is ``cos_t``).

    Returns ``(t, F, valid)``: the unit transmitted direction ``mi.Vector3f`` (on the far
    side of the interface), the Fresnel reflectance ``mi.Float``, and ``valid``, a
    ``mi.Bool`` that is false under total internal reflection
    (``eta_ti^2 (1 - cos_i^2) >= 1``), where ``t`` is meaningless (set to ``reflect``).
    """
    cos_i = -dr.dot(d, n)
    F, cos_t, eta_it, eta_ti = fresnel(cos_i, eta)
    valid = dr.square(eta_ti) * (1.0 - dr.square(cos_i)) < 1.0
    t = eta_ti * d + (eta_ti * cos_i + cos_t) * n
    t = dr.select(valid, dr.normalize(t), reflect(d, n))
    return t, F, valid


# ---------------------------------------------------------------------------------------
# Local shading shared by the integrators
# ---------------------------------------------------------------------------------------

def mis_weight(pdf_a, pdf_b):
    """Veach's power heuristic (beta = 2) for the strategy of density ``pdf_a`` against
    ``pdf_b`` (``mi.Float``, solid-angle densities). Finite everywhere: 0 where both are 0."""
    a2, b2 = dr.square(pdf_a), dr.square(pdf_b)
    return dr.select(a2 > 0.0, a2 / (a2 + b2), 0.0)


def smooth_context():
    """A ``mi.BSDFContext`` (radiance transport) that enables only the smooth (diffuse
    and glossy) lobes of a BSDF: the part shaded locally."""
    return mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.Smooth)


def delta_context():
    """A ``mi.BSDFContext`` (radiance transport) that enables only the Dirac lobes (delta
    reflection, delta transmission, null): the part that mirror rays continue."""
    return mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.Delta)


def one_lobe_samples(bsdf, ctxs, si, us, active, one_call=True):
    """``[bsdf.sample(ctx, si, u1, u2, active) for ctx, (u1, u2) in zip(ctxs, us)]``:
    one sample per one-lobe context (``us``: a ``(mi.Float, mi.Point2f)`` pair per
    context). With ``one_call``, as *one* virtual call (``dr.dispatch``): an instance's
    lobes are traced together, so what they share (a dielectric's Fresnel term, the
    call's inputs and outputs) is computed and passed once (``mirror``'s tree and
    ``envmapping``: 48-50 operations fewer). Same values as the separate calls; primal
    renders only (Dr.Jit 1.5 refused forward-mode AD through it in ``mirror``'s
    evaluated loop: "jit_var_schedule(): not permitted")."""
    if not one_call:
        return [bsdf.sample(ctx, si, u1, u2, active) for ctx, (u1, u2) in zip(ctxs, us)]

    def lobes(inst, si, us, active):
        return [inst.sample(ctx, si, u1, u2, active) for ctx, (u1, u2) in zip(ctxs, us)]
    return dr.dispatch(bsdf, lobes, si, us, active)


def scene_bsdf_flags(scene) -> int:
    """Union of the flags of every shape's BSDF (host side, ``int``): lets an
    integrator leave out, at trace time, code no lane can need (masked-off code in a
    Dr.Jit kernel still costs its arithmetic). Shapes without a BSDF of their own
    (instances of shape groups) count as having every flag."""
    flags = 0
    for shape in scene.shapes():
        bsdf = shape.bsdf()
        flags |= int(bsdf.flags()) if bsdf is not None else int(mi.BSDFFlags.All)
    return flags


def direct_lighting(scene, sampler, si, bsdf, active, occlusion=True):
    """Direct illumination reflected by the smooth lobes of ``bsdf`` at ``si`` towards
    ``si.wi``, the estimator of Mitsuba's stock ``direct`` integrator (one emitter sample
    and one BSDF sample, combined by the power heuristic; Veach 1997, ch. 9).

    ``scene``: ``mi.Scene``; ``sampler``: ``mi.Sampler`` (consumes 2 + 1 + 2 dimensions);
    ``si``: ``mi.SurfaceInteraction3f`` of a valid hit; ``bsdf``: ``mi.BSDFPtr``;
    ``active``: ``mi.Bool``, lanes to shade. Returns radiance, ``mi.Spectrum``.

    ``occlusion=True`` (exact): the emitter sample casts a shadow ray, the BSDF sample is
    traced to find the emitter it hits (area light or the environment). ``occlusion=False``
    (the real-time pipeline's unshadowed lighting, no ray at all): every emitter is taken
    as visible, and the BSDF sample reads the environment directly. Area and point
    emitters are then reached by emitter sampling only (MIS weight 1).
    """
    ctx = smooth_context()
    active = mi.Bool(active)
    env = scene.environment()
    # The environment is called directly rather than through a virtual call on the
    # emitter pointer when it is the only emitter (cheaper, and Dr.Jit 1.5 could then
    # forward-differentiate its texels inside a symbolic loop); area lights, if any,
    # through the shape's emitter.
    only_env = env is not None and len(scene.emitters()) == 1
    area_emitters = any(shape.is_emitter() for shape in scene.shapes())

    # ---------------- Emitter sampling ----------------
    # Sampled detached (an emitter's sampling distribution is derived state whose AD
    # edges live outside the render), then re-evaluated with derivatives, as in ``prb``.
    with dr.suspend_grad():
        ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(), occlusion, active)
    active_em = active & (ds.pdf != 0.0) & dr.any(em_weight != 0.0)
    if only_env:
        em_value = env.eval_direction(si, ds, active_em)
    else:
        em_value = scene.eval_emitter_direction(si, ds, active_em & ~ds.delta)
    em_weight = dr.select(ds.delta, em_weight,
                          dr.replace_grad(em_weight, em_value / dr.select(active_em, ds.pdf, 1.0)))
    f_em, pdf_bsdf_em = bsdf.eval_pdf(ctx, si, si.to_local(ds.d), active_em)
    if occlusion or env is None:
        counted_by_bsdf = ~ds.delta
    else:
        counted_by_bsdf = ~ds.delta & (ds.emitter == mi.EmitterPtr(env))
    mis_em = dr.select(counted_by_bsdf, mis_weight(ds.pdf, pdf_bsdf_em), 1.0)
    L = dr.select(active_em, f_em * em_weight * mis_em, 0.0)

    # ---------------- BSDF sampling ----------------
    bs, w_bsdf = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active)
    active_b = active & (bs.pdf > 0.0) & ~mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
    d_world = si.to_world(bs.wo)
    # The density of the strategy that produced d_world is bsdf.pdf(), not bs.pdf: a
    # blendbsdf reports the density of the child it picked (the two differ by the
    # selection probability), and MIS needs the mixture density used on the emitter side.
    with dr.suspend_grad():
        pdf_bsdf = bsdf.pdf(ctx, si, bs.wo, active_b)
    if occlusion:
        si_b = scene.ray_intersect(si.spawn_ray(d_world), active_b)
    elif env is not None:
        si_b = dr.zeros(mi.SurfaceInteraction3f)
        si_b.wi = -d_world
        si_b.t = dr.inf
        si_b.wavelengths = si.wavelengths
    else:
        return L
    escaped = active_b & ~si_b.is_valid()
    Le_b = env.eval(si_b, escaped) if env is not None else mi.Spectrum(0.0)
    if area_emitters:
        hit = active_b & si_b.is_valid()
        Le_b = dr.select(hit, si_b.emitter(scene, hit).eval(si_b, hit), Le_b)
        active_b &= escaped | (si_b.emitter(scene, hit) != None)  # noqa: E711
    else:
        active_b = escaped
    ds_b = mi.DirectionSample3f(scene, si_b, si)
    with dr.suspend_grad():
        pdf_em_b = scene.pdf_emitter_direction(si, ds_b, active_b)
    L += dr.select(active_b, w_bsdf * Le_b * mis_weight(pdf_bsdf, pdf_em_b), 0.0)
    return L

