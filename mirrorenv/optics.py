"""Geometric optics shared by the ``mirror``/``envmapping`` integrators and the ``glass`` BSDF.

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
