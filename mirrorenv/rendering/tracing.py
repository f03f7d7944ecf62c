"""Trace an arbitrary batch of rays through a scene with ``mirror`` or ``envmapping``
(through their shared entry point ``integrator.trace(scene, sampler, ray)``).

>>> import numpy as np, mirrorenv
>>> from mirrorenv.rendering.tracing import trace
>>> o = np.array([[0.0, 0.6, 5.0]]); d = np.array([[0.0, 0.0, -1.0]])
>>> radiance, bounces = trace("scenes/demo.xml", o, d, max_depth=8)

For experiments outside the camera model (a single ray, a fan of rays grazing an edge,
rays started inside a glass object): the same estimators as the integrators, without a
film.
"""

from __future__ import annotations

import numpy as np

from ..runtime.errors import MirrorenvError, one_line, shown
from .renderer import load_scene

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

INTEGRATORS = ("mirror", "envmapping")


def _rays(origins, directions):
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    for name, a in (("origins", o), ("directions", d)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise MirrorenvError(f"{name}: expected an (N, 3) array, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise MirrorenvError(f"{name}: contains NaN or Inf")
    if o.shape[0] != d.shape[0]:
        raise MirrorenvError(f"origins, directions: different numbers of rays "
                             f"({o.shape[0]} and {d.shape[0]})")
    if o.shape[0] == 0:
        raise MirrorenvError("origins: no rays (N = 0)")
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm < 1e-12):
        raise MirrorenvError(f"directions: row {int(np.argmin(norm))} is the zero vector")
    return o.astype(np.float32), (d / norm[:, None]).astype(np.float32)


def _to_rgb(L):
    """Radiance as linear RGB: RGB as is, monochrome broadcast to grey. (Spectral
    variants need sampled wavelengths: :func:`trace` refuses them.)"""
    import mitsuba as mi
    if mi.is_monochromatic:
        return mi.Color3f(L[0], L[0], L[0])
    return mi.Color3f(L)


def trace(scene, origins, directions, max_depth: int | None = None,
          integrator: str = "mirror", spp: int = 1, seed: int = 0, **props):
    """Radiance arriving along each ray, and the number of mirror bounces it took.

    ``scene``: anything :func:`mirrorenv.load_scene` takes (path, XML string, dict,
    ``mi.Scene``). ``origins``, ``directions``: ``(N, 3)`` arrays in world space (units
    of the scene; directions need not be normalized). ``max_depth``: the ``mirror``
    integrator's largest number of delta bounces (default: its default, 16); not
    accepted by ``envmapping``. ``integrator``: ``"mirror"`` or ``"envmapping"``; extra
    keyword arguments are its plugin properties (``hide_emitters=True``, ``lookup=...``).
    ``spp``: samples averaged per ray (the estimators are stochastic at glass and at
    diffuse surfaces). ``seed``: sampler seed.

    Returns ``(radiance, bounces)``: ``(N, 3)`` float32 linear RGB radiance (the value a
    pixel would integrate), and ``(N,)`` int64, the number of delta bounces (mirror
    reflections / refractions; for ``envmapping`` 1 where the hit read the environment)
    of the ray's path, the largest over its ``spp`` samples.
    """
    import drjit as dr
    import mitsuba as mi

    if integrator not in INTEGRATORS:
        raise MirrorenvError(f"integrator: unknown {integrator!r} (expected one of: "
                             f"{', '.join(INTEGRATORS)})")
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or spp < 1:
        raise MirrorenvError(f"spp: must be a positive integer, got {shown(spp)}")
    o, d = _rays(origins, directions)
    if mi.is_spectral:
        raise MirrorenvError(f"variant: trace() returns RGB radiance of fixed rays; "
                             f"{mi.variant()} would need sampled wavelengths (use an "
                             f"_rgb or _mono variant)")
    scene = load_scene(scene)
    if max_depth is not None:
        if integrator != "mirror":
            raise MirrorenvError("max_depth: only the mirror integrator follows bounces")
        if isinstance(max_depth, bool) or not isinstance(max_depth, (int, np.integer)) \
                or max_depth < 0:
            raise MirrorenvError(f"max_depth: must be an integer >= 0, got {shown(max_depth)}")
        props["max_depth"] = int(max_depth)
    try:
        integ = mi.load_dict({"type": integrator, **props})
    except MirrorenvError:
        raise
    except Exception as e:
        raise MirrorenvError(f"integrator '{integrator}': {one_line(e)}") from None

    n = o.shape[0]
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n * spp)
    idx = dr.arange(mi.UInt32, n * spp) // spp
    ray = mi.Ray3f(dr.gather(mi.Point3f, mi.Point3f(o[:, 0], o[:, 1], o[:, 2]), idx),
                   dr.gather(mi.Vector3f, mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]), idx))
    with dr.suspend_grad():
        # Every mirrorenv integrator's ray-batch entry point (the trace contract);
        # primal=True: no derivatives are wanted here (integrators may ignore it).
        L, _, bounces = integ.trace(scene, sampler, ray, primal=True)
        L = _to_rgb(L)
        L_sum = dr.zeros(mi.Color3f, n)
        dr.scatter_add(L_sum, L, idx)
        b_max = dr.zeros(mi.UInt32, n)
        dr.scatter_reduce(dr.ReduceOp.Max, b_max, bounces, idx)
        dr.eval(L_sum, b_max)
    radiance = np.stack([np.array(c, dtype=np.float32) for c in (L_sum.x, L_sum.y, L_sum.z)],
                        axis=1) / np.float32(spp)
    return radiance, np.array(b_max, dtype=np.int64).reshape(n)
