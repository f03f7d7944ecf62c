"""Bit-identical renders: the same seed gives the same bits in every process and with
every thread count.

Why renders differ
==================
Mitsuba's JIT variants splat each sample into the film's ``ImageBlock`` with atomic
``scatter_reduce`` additions. With a box pixel filter a pixel receives the samples of its
own pixel only, which are contiguous and (at most two partial sums) end up added in an
order-independent way; with a wider filter (the default ``gaussian``, radius 2 px) each
pixel sums contributions of 25 pixels' samples, computed by different threads in a
scheduling-dependent order. Floating-point addition is not associative, so two runs
differ in the last bits (measured: 4-31% of the values of every shipped Gaussian-filter
scene, up to 1.3e-5).

What this module does instead
=============================
Mitsuba generates samples *pixel-major* (``ADIntegrator.sample_rays``: sample ``i``
belongs to pixel ``i // spp`` of the sampling grid, at ``pixel + U[0, 1)^2``). For each
offset ``(dx, dy)`` of the filter footprint (``|dx|, |dy| <= n = ceil(radius - 1/2)``,
the same footprint as ``ImageBlock::put``'s coalesced path) in a fixed order, the
weighted contributions ``value * w(x_p + dx + 1/2 - x) * w(y_p + dy + 1/2 - y)`` of the
``spp`` samples of each pixel are summed with ``dr.block_sum(..., mode="evaluated")``
(a block reduction of contiguous values, evaluated in a fixed order), and the per-offset
images are shift-added into the block in a fixed order by gathers. No atomics are
involved, so the result does not depend on scheduling. The film's own ``put_block`` and
``develop`` then run unchanged (weight division, pixel formats, AOVs, alpha).

Cost (``bench/bench_determinism.py --cpu``, CPU time, 16 spp, 32x24 to 400x300). The
offset-by-offset reductions above launch ``(2n + 1)^2`` kernels and as many block
reductions per channel, each reading every sample again: 1.15-1.5x ``mi.render``.
Primal renders now use two kernels whatever the footprint (:func:`_ordered_loop`): one
over the sampling pixels, each lane adding its ``spp`` samples, in sample order, into
its ``(2n + 1)^2`` x channels sums (a symbolic loop; ``spp`` and the grid width are
opaque, so a new spp compiles nothing), and one over the texels adding their
neighbours' sums in a fixed order; differentiable renders keep the reductions (their
adjoints are plain gathers and scatters with unique indices).

:func:`render` is the reusable entry point (the same arguments as ``mi.render``). For
Mitsuba's Python integrators (``mi.ad.common.ADIntegrator``: ``mirror``,
``envmapping``, ``prb``, ...) it swaps the ordered splat in for
``ADIntegrator._splat_to_block`` during the call, so that differentiable renders
(``params=``, forward and backward) go through it as well (the reductions and gathers
are differentiable). For C++ sampling integrators (``path``, ``direct``, ...) primal
renders run the same stages from Python: ``prepare``, ``sample_rays``, the integrator's
``sample``, the ordered splat. Other integrators (particle tracers, C++ integrators with
AOVs such as ``aov``, which lay out the film's channels themselves), scalar variants and
films whose blocks normalise their splats fall back to ``mi.render``, which is not
bit-identical.
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

_lock = threading.RLock()
_depth: dict = {}          # ADIntegrator class -> nesting depth of ordered_splatting


def put_ordered(block, film, pos, values, active=True) -> bool:
    """Accumulate a wavefront of samples into ``block`` (a ``mi.ImageBlock``) like
    ``block.put(pos, values, active)``, in a fixed order.

    ``pos``: ``mi.Point2f`` sample positions in film pixels, as
    ``ADIntegrator.sample_rays`` returns them: pixel-major, ``spp`` consecutive samples
    per pixel of the film's sampling grid (the crop window, plus the filter border when
    ``film.sample_border()``). ``values``: a list of ``block.channel_count()``
    ``mi.Float`` (or Python floats). Returns ``False``, and does nothing, when the
    wavefront does not have that layout or the block normalises splats: the caller
    then uses ``block.put``.
    """
    import drjit as dr
    import mitsuba as mi

    rfilter = block.rfilter()
    # A box filter splats each sample into its own pixel only: at most two partial
    # sums meet in a pixel, and adding two numbers commutes, so block.put is already
    # order-independent there.
    if rfilter is None or rfilter.is_box_filter() or block.normalize() \
            or len(values) != block.channel_count():
        return False
    size = film.crop_size()
    origin = mi.ScalarPoint2i(film.crop_offset())
    if film.sample_border():
        b = film.rfilter().border_size()
        size = size + 2 * b
        origin = origin - b
    gw, gh = int(size[0]), int(size[1])
    n_samples = dr.width(pos)
    if gw * gh == 0 or n_samples % (gw * gh):
        return False
    spp = n_samples // (gw * gh)

    # Image buffer of the block, border included.
    border = block.border_size()
    bw, bh = int(block.size()[0]) + 2 * border, int(block.size()[1]) + 2 * border
    b_origin = mi.ScalarPoint2i(block.offset()) - border
    channels = block.channel_count()

    # Sampling pixel of each sample (pixel-major: i // spp) in film coordinates.
    # (Opaque: a new spp or image width compiles no new kernel.)
    idx = dr.arange(mi.UInt32, n_samples) // dr.opaque(mi.UInt32, spp)
    px = mi.Int32(idx % dr.opaque(mi.UInt32, gw)) + origin[0]
    py = mi.Int32(idx // dr.opaque(mi.UInt32, gw)) + origin[1]
    active = mi.Bool(active) & dr.full(mi.Bool, True, n_samples)
    vals = [dr.select(active, mi.Float(v), 0.0) if not isinstance(v, (int, float))
            else dr.select(active, dr.full(mi.Float, float(v), n_samples), 0.0)
            for v in values]
    dr.eval(pos, vals)

    n = int(math.ceil(rfilter.radius() - 0.5))
    # Target texels of the block buffer, in film coordinates.
    t = dr.arange(mi.UInt32, bw * bh)
    tx = mi.Int32(t % bw) + b_origin[0]
    ty = mi.Int32(t // bw) + b_origin[1]
    if any(dr.grad_enabled(v) for v in vals):
        out = _ordered_offsets(rfilter, vals, pos, px, py, spp, n, tx, ty, origin, gw, gh)
    else:
        out = _ordered_loop(rfilter, vals, pos, spp, n, tx, ty, origin, gw, gh)
    flat = dr.zeros(mi.Float, bw * bh * channels)
    for k in range(channels):
        dr.scatter(flat, out[k], t * channels + k)
    tensor = mi.TensorXf(flat, shape=(bh, bw, channels))
    block.put_block(mi.ImageBlock(tensor, offset=block.offset(), rfilter=block.rfilter(),
                                  border=border > 0))
    return True


def _ordered_loop(rfilter, vals, pos, spp, n, tx, ty, origin, gw, gh):
    """Primal renders: the footprint's ``(2n + 1)^2`` per-pixel sums of every channel in
    one kernel over the sampling pixels, each lane adding its ``spp`` samples in
    sample order (a symbolic loop; the sums are loop state), then one kernel over the
    target texels adding their ``(2n + 1)^2`` neighbours' sums in a fixed order. Two
    kernels whatever the footprint (the offset-by-offset reductions of
    :func:`_ordered_offsets` launch ``(2n + 1)^2`` kernels and as many reductions per
    channel and read every sample that many times: up to 2.5x ``mi.render`` on small
    images). ``spp`` and the grid width enter the kernels as opaque values, so a new
    spp compiles nothing."""
    import drjit as dr
    import mitsuba as mi
    m = 2 * n + 1
    channels = len(vals)
    n_pix = gw * gh
    spp_o, gw_o = dr.opaque(mi.UInt32, spp), dr.opaque(mi.UInt32, gw)
    pix = dr.arange(mi.UInt32, n_pix)
    px = mi.Float(mi.Int32(pix % gw_o) + origin[0])
    py = mi.Float(mi.Int32(pix // gw_o) + origin[1])
    acc0 = tuple(mi.Float(0.0) for _ in range(m * m * channels))

    def cond(i, acc):
        return i < spp_o

    def body(i, acc):
        j = pix * spp_o + i
        p = dr.gather(mi.Point2f, pos, j)
        v = [dr.gather(mi.Float, c, j) for c in vals]
        wx = [rfilter.eval(px + (dx - n) + 0.5 - p.x) for dx in range(m)]
        wy = [rfilter.eval(py + (dy - n) + 0.5 - p.y) for dy in range(m)]
        acc = list(acc)
        for dy in range(m):
            for dx in range(m):
                w = wx[dx] * wy[dy]
                for k in range(channels):
                    o = (dy * m + dx) * channels + k
                    acc[o] = dr.fma(v[k], w, acc[o])
        return i + 1, tuple(acc)

    _, parts = dr.while_loop((mi.UInt32(0), acc0), cond, body, labels=("i", "acc"),
                             label="ordered_splat")
    dr.eval(parts)
    out = [mi.Float(0.0) for _ in range(channels)]
    for dy in range(-n, n + 1):
        for dx in range(-n, n + 1):
            # Texel t receives pixel p = t - d's part.
            sx, sy = tx - dx - origin[0], ty - dy - origin[1]
            ok = (sx >= 0) & (sx < gw) & (sy >= 0) & (sy < gh)
            src = mi.UInt32(dr.select(ok, sy * gw + sx, 0))
            o = ((dy + n) * m + dx + n) * channels
            for k in range(channels):
                out[k] = out[k] + dr.gather(mi.Float, parts[o + k], src, ok)
    dr.eval(out)
    return out


def _ordered_offsets(rfilter, vals, pos, px, py, spp, n, tx, ty, origin, gw, gh):
    """Differentiable renders: for each offset of the footprint in a fixed order, the
    per-pixel sums of the weighted samples by ``dr.block_sum`` (evaluated: a fixed
    reduction order), shift-added into the texels by gathers (adjoints: gathers and
    scatters with unique indices)."""
    import drjit as dr
    import mitsuba as mi
    def wx_of(dx):
        return rfilter.eval(mi.Float(px + dx) + 0.5 - pos.x)
    def wy_of(dy):
        return rfilter.eval(mi.Float(py + dy) + 0.5 - pos.y)
    out = [dr.zeros(mi.Float, dr.width(tx)) for _ in vals]
    for dy in range(-n, n + 1):
        wy = wy_of(dy)
        for dx in range(-n, n + 1):
            w = wx_of(dx) * wy
            # Per sampling pixel: the sum of its samples' contributions to pixel p + d.
            part = [dr.block_sum(v * w, spp, mode="evaluated") if spp > 1 else v * w
                    for v in vals]
            # Texel t receives pixel p = t - d's part.
            sx, sy = tx - dx - origin[0], ty - dy - origin[1]
            ok = (sx >= 0) & (sx < gw) & (sy >= 0) & (sy < gh)
            src = mi.UInt32(dr.select(ok, sy * gw + sx, 0))
            for k in range(len(vals)):
                out[k] = out[k] + dr.gather(mi.Float, part[k], src, ok)
            dr.eval(out)
    return out


def _splat_to_block_ordered(block, film, pos, value, weight, alpha, aovs, wavelengths):
    """``ADIntegrator._splat_to_block`` with :func:`put_ordered` in place of
    ``block.put``."""
    import mitsuba as mi
    if mi.has_flag(film.flags(), mi.FilmFlags.Special):
        values = film.prepare_sample(value, wavelengths, block.channel_count(),
                                     weight=weight, alpha=alpha)
    else:
        if mi.is_polarized:
            value = mi.unpolarized_spectrum(value)
        if mi.is_spectral:
            rgb = mi.spectrum_to_srgb(value, wavelengths)
        elif mi.is_monochromatic:
            rgb = mi.Color3f(value.x)
        else:
            rgb = value
        if mi.has_flag(film.flags(), mi.FilmFlags.Alpha):
            values = [rgb.x, rgb.y, rgb.z, alpha, weight] + list(aovs)
        else:
            values = [rgb.x, rgb.y, rgb.z, weight] + list(aovs)
    values = list(values)
    if not put_ordered(block, film, pos, values):
        block.put(pos, values)


def ad_integrator_class(integrator):
    """The ``ADIntegrator`` class ``integrator`` derives from, or ``None``. By the MRO,
    not by ``isinstance(integrator, mi.ad.common.ADIntegrator)``: Mitsuba rebuilds that
    module at every variant switch, so a plugin class made for a variant earlier in the
    process derives from an earlier (equally valid) copy of the class."""
    return next((c for c in type(integrator).__mro__
                 if c.__name__ == "ADIntegrator" and "_splat_to_block" in c.__dict__), None)


@contextmanager
def ordered_splatting(cls=None):
    """Within this block, Mitsuba's Python integrators (``ADIntegrator`` class ``cls``,
    default ``mi.ad.common.ADIntegrator``) splat samples with :func:`put_ordered`
    (re-entrant per class; restored on exit)."""
    import mitsuba as mi
    import mitsuba.ad  # noqa: F401
    cls = cls or mi.ad.common.ADIntegrator
    with _lock:
        if _depth.get(cls, 0) == 0:
            cls._mirrorenv_splat = cls.__dict__["_splat_to_block"]
            cls._splat_to_block = staticmethod(_splat_to_block_ordered)
        _depth[cls] = _depth.get(cls, 0) + 1
    try:
        yield
    finally:
        with _lock:
            _depth[cls] -= 1
            if _depth[cls] == 0:
                cls._splat_to_block = cls._mirrorenv_splat
                del cls._mirrorenv_splat, _depth[cls]


def render(scene, params=None, integrator=None, sensor=0, spp: int = 0, seed: int = 0):
    """``mi.render(scene, params, integrator=..., sensor=..., spp=..., seed=...)`` whose
    result is bit-identical for the same arguments in every process and with every
    thread count (see the module docstring for which integrators qualify; others
    render as ``mi.render`` does). Returns the developed ``mi.TensorXf``."""
    import drjit as dr
    import mitsuba as mi
    import mitsuba.ad  # noqa: F401
    if integrator is None:
        integrator = scene.integrator()
    ad_class = ad_integrator_class(integrator)
    if ad_class is not None or params is not None:
        with ordered_splatting(ad_class):
            return mi.render(scene, params, integrator=integrator, sensor=sensor,
                             spp=spp, seed=seed)
    if not isinstance(integrator, mi.SamplingIntegrator) or not dr.is_jit_v(mi.Float) \
            or integrator.aov_names():
        # Scalar variants render image blocks, each on one thread, in Mitsuba's own loop;
        # C++ integrators with AOVs (``aov``) lay out the film's channels themselves
        # (``aov`` alone writes no RGB): Mitsuba's own render, atomic splats.
        return mi.render(scene, integrator=integrator, sensor=sensor, spp=spp, seed=seed)
    sensor = scene.sensors()[sensor] if isinstance(sensor, int) else sensor
    film = sensor.film()
    ad = mi.ad.common.ADIntegrator
    with dr.suspend_grad():
        sampler, spp = ad.prepare(integrator, sensor, seed, spp, integrator.aov_names())
        ray, weight, pos = ad.sample_rays(integrator, scene, sensor, sampler)
        L, valid, aovs = integrator.sample(scene, sampler, ray, sensor.get_medium(), True)
        block = film.create_block()
        _splat_to_block_ordered(block, film, pos, L * weight, 1.0,
                                dr.select(valid, mi.Float(1), mi.Float(0)), aovs,
                                ray.wavelengths)
        del sampler, ray, weight, pos, L, valid
        film.put_block(block)
        return film.develop()
