"""Dispersion's path state: how an integrator tells a dispersive ``glass`` which
wavelength lanes a path still carries, and the channel indices of RGB variants.

**Lanes.** A path carries ``N = dr.size_v(mi.UnpolarizedSpectrum)`` lanes: the hero
wavelengths of spectral variants (``N = 4``; Wilkie et al., "Hero Wavelength Spectral
Sampling", EGSR 2014), the three channels of RGB variants, one in mono. At a dispersive
refraction each lane wants its own direction. A BSDF without path state can only keep
one lane at random at *every* crossing (weight ``N``), so a path through ``k`` crossings
survives with probability ``N^(1-k)``. With path state (pbrt-v4's
``SampledWavelengths::TerminateSecondary``), the lane chosen at the first dispersive
refraction is *the* lane of the path from then on, and later crossings only choose
between reflection and refraction for it.

**The contract** (between ``plugins/integrators/mirror.py``, ``envmapping.py`` and
``plugins/bsdfs/glass.py``): a context whose ``type_mask`` has the :data:`LANE_STATE`
bit (a bit no BSDF flag uses: Mitsuba's BSDFs test only their own flags and ignore it)
tells a *dispersive* glass that ``sample1`` carries the path state as
:func:`encode_lane`: ``sample1 = (h + u) / (N + 1)``, ``h`` in ``0 .. N - 1`` the one lane
the path still carries (the others have zero throughput), ``h = N`` all lanes, ``u`` the
uniform the BSDF uses for its own choice (the way ``blendbsdf`` reuses its sample).
Integrators pass the encoded sample only to the dispersive glasses of the scene
(:func:`dispersive_bsdfs`, :func:`is_one_of`); every other BSDF gets the plain ``u``.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from .footprint import strata

#: ``BSDFContext.type_mask`` bit: "sample1 carries the path's lane state" (above every
#: ``mi.BSDFFlags`` bit, the highest of which is 2^16).
LANE_STATE = 1 << 28

#: Wavelengths (nm) of the quadrature of the channel responses (CIE 1931 tables: 360-830).
_RESPONSE_NM = np.arange(362.5, 830.0, 5.0)


def lane_count() -> int:
    """``N``: wavelength lanes (spectral), colour channels (RGB: 3) or 1 (mono)."""
    return dr.size_v(mi.UnpolarizedSpectrum)


def lane_context(mode, type_mask) -> "mi.BSDFContext":
    """A ``mi.BSDFContext`` for transport ``mode`` enabling ``type_mask`` (``mi.BSDFFlags``
    or int) with the :data:`LANE_STATE` bit set."""
    return mi.BSDFContext(mode, int(type_mask) | LANE_STATE)


def encode_lane(lane, u, n_lanes: int):
    """``(lane + u) / (n_lanes + 1)``: the ``sample1`` that carries the path's lane
    ``lane`` (``mi.UInt32``, ``n_lanes`` = all lanes) and the uniform ``u`` (``mi.Float``
    in [0, 1)). Inverse: :func:`decode_lane`."""
    # (u < 1 in float32 keeps (lane + u) below lane + 1 up to rounding; decode clamps.)
    return (mi.Float(lane) + u) * (1.0 / (n_lanes + 1))


def decode_lane(sample1, n_lanes: int):
    """``(lane, u)`` from an :func:`encode_lane` sample: ``mi.UInt32`` in
    ``0 .. n_lanes`` and ``mi.Float`` in [0, 1)."""
    x = sample1 * (n_lanes + 1)
    lane = dr.clip(dr.floor(x), 0.0, float(n_lanes))
    u = dr.clip(x - lane, 0.0, dr.one_minus_epsilon(mi.Float))
    return mi.UInt32(lane), u


def dispersive_bsdfs(scene) -> list:
    """The BSDFs of ``scene`` that disperse in this variant (``glass`` with a
    wavelength-dependent index and ``dispersion="on"``, more than one lane), each once."""
    out = []
    for shape in scene.shapes():
        b = shape.bsdf()
        if b is not None and getattr(b, "disperses", False) and not any(b is o for o in out):
            out.append(b)
    return out


def is_one_of(bsdf, bsdfs):
    """``mi.Bool``: the lanes of ``bsdf`` (``mi.BSDFPtr``) that point to one of ``bsdfs``."""
    mask = mi.Bool(False)
    for b in bsdfs:
        mask |= bsdf == mi.BSDFPtr(b)
    return mask


def lane_of(weight):
    """``mi.UInt32``: the last lane of ``weight`` (``mi.Spectrum``) that is not zero
    (the lane a dispersive refraction kept; ``N`` when all are zero)."""
    n = lane_count()
    w = weight if not mi.is_polarized else mi.unpolarized_spectrum(weight)
    lane = mi.UInt32(n)
    for k in range(n):
        lane = dr.select(w[k] != 0.0, mi.UInt32(k), lane)
    return lane


def keep_lane(value, lane):
    """``value`` (``mi.Spectrum``, unpolarized) with every lane but ``lane``
    (``mi.UInt32``; ``N``: keep all) set to zero."""
    n = lane_count()
    if n == 1 or mi.is_polarized:
        return value
    return type(value)(*[dr.select((lane == n) | (lane == k), value[k], 0.0) for k in range(n)])


def channel_response() -> tuple[np.ndarray, np.ndarray]:
    """The response of each colour channel over wavelength: ``(nm, weights)``, ``nm``
    ``(M,)`` the quadrature nodes (5 nm apart, 360-830 nm), ``weights`` ``(C, M)``
    normalized to sum 1 per channel, ``C = 3`` (linear sRGB) or 1 (mono: luminance).

    Channel ``c`` sees ``D65(lambda) max(rbar_c(lambda), 0)``: ``rbar_c`` the sRGB colour
    matching function (CIE 1931 ``xbar ybar zbar`` through Mitsuba's ``xyz_to_srgb``),
    weighted by D65, the spectrum of an RGB-white emitter in Mitsuba's spectral variants
    (so "white light" means the same thing in both); the negative lobes of ``rbar_c``
    are left out (a response, not a colour match)."""
    nm = _RESPONSE_NM
    # (per wavelength: the same calls in JIT and scalar variants)
    xyz = np.stack([np.ravel(np.array(mi.cie1931_xyz(float(x))), ) for x in nm], axis=1)
    d65 = np.array([float(np.ravel(np.array(mi.cie_d65(float(x))))[0]) for x in nm])
    if lane_count() == 1:
        resp = xyz[1:2]                                          # luminance
    else:
        m = np.array(mi.xyz_to_srgb(mi.ScalarColor3f(1, 0, 0)), np.float64), \
            np.array(mi.xyz_to_srgb(mi.ScalarColor3f(0, 1, 0)), np.float64), \
            np.array(mi.xyz_to_srgb(mi.ScalarColor3f(0, 0, 1)), np.float64)
        M = np.stack([np.ravel(c) for c in m], axis=1)          # columns: images of X, Y, Z
        resp = np.maximum(M @ xyz, 0.0)
    w = resp * d65[None, :]
    return nm, w / w.sum(axis=1, keepdims=True)


#: Nodes (nm) at which :func:`channel_indices` evaluates the index, over the CIE
#: tables' range, evenly spaced in ``1 / lambda^2``, in which the index is taken as
#: linear between them (Cauchy's formula is exactly linear in it; Sellmeier's, far
#: from its poles, nearly).
INDEX_NODES_NM = 1.0 / np.sqrt(np.linspace(1.0 / 360.0 ** 2, 1.0 / 830.0 ** 2, 16))


def channel_quadrature() -> np.ndarray:
    """``(C, K)`` weights over :data:`INDEX_NODES_NM`: ``n_c = sum_j W_cj n(lambda_j)``
    is the response-weighted mean (:func:`channel_response`) of the index interpolated
    linearly between the nodes (the 5 nm response sum with each ``n(lambda_i)``
    replaced by its hat-function interpolant in ``1 / lambda^2``). For the named
    materials it agrees with the index summed at every 5 nm node to < 3e-5 (SF11; < 6e-6
    the others); exactly
    (float rounding) for Cauchy's formula."""
    nm, w = channel_response()
    K = len(INDEX_NODES_NM)
    x, xj = 1.0 / nm ** 2, 1.0 / INDEX_NODES_NM ** 2                  # (decreasing)
    hats = np.stack([np.interp(-x, -xj, np.eye(K)[j]) for j in range(K)])   # (K, M)
    return w @ hats.T


def channel_indices(index) -> list:
    """One index per channel of an RGB (or mono) variant: ``n_c``, the index averaged
    over the channel's response (:func:`channel_quadrature`). ``index``: the glass's
    ``n(lambda)``, a function of a wavelength in nm returning ``mi.Float``. Returns
    ``C`` values, differentiable in the index's coefficients, computed where they are
    called (inside the kernel: Mitsuba's forward-mode renders then see the
    coefficients themselves as the inputs).

    Why averaged rather than at one wavelength per channel: the deviation through a
    prism is to first order linear in ``n``, so the response-averaged index puts each
    channel's image where the spectral render puts that channel's energy (its
    centroid), and the channels' Fresnel weights are those of the same average."""
    W = channel_weights()
    n = [index(float(x)) for x in INDEX_NODES_NM]
    return [sum((float(wj) * nj for wj, nj in zip(row, n) if wj != 0.0), 0.0) for row in W]


_QUADRATURE = {}


def channel_weights() -> np.ndarray:
    """:func:`channel_quadrature` of the active variant, computed once (call it outside
    symbolic loops first: it evaluates Mitsuba's CIE tables)."""
    key = lane_count()
    if key not in _QUADRATURE:
        _QUADRATURE[key] = channel_quadrature()
    return _QUADRATURE[key]


def lane_refractions(si, bsdf, active, bsdfs, mode, lane=None):
    """Each lane's own refraction at ``si`` where ``bsdf`` is one of the dispersive
    ``bsdfs``: ``(lobes, on)``, ``lobes`` ``N`` tuples ``(bs, weight, ok)`` (lane ``k``:
    weight ``(1 - F_k)`` on lane ``k``, times ``eta_k^2`` in radiance ``mode``, 0 on the
    others; ``bs.wo`` refracted by ``n_k``, local frame), ``on`` (``mi.Bool``) the
    lanes of ``si`` at such a BSDF. ``lane`` (``mi.UInt32``): the lane each path
    carries (``N`` or None: all); the others get no lobe."""
    n = lane_count()
    on = active & is_one_of(bsdf, bsdfs)
    ctx = lane_context(mode, mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null)
    out = []
    for k in range(n):
        carried = on if lane is None else on & ((lane == n) | (lane == k))
        # (transmission only, lane k alone: deterministic, u = 0.5 is not used)
        bs, w = bsdf.sample(ctx, si, encode_lane(mi.UInt32(k), mi.Float(0.5), n),
                            mi.Point2f(0.5), carried)
        ok = carried & (bs.pdf > 0.0) & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta) \
            & dr.any(w != 0.0)
        out.append((bs, w, ok))
    return out, on


def lane_children(si, bsdf, active, lane, bsdfs):
    """The refracted children of a spectral ray tree's vertex ``si`` (Whitted's split,
    per lane): at a dispersive glass (one of ``bsdfs``) every lane the path carries
    (``lane``, ``mi.UInt32``; ``N``: all) gets its own transmitted child
    (:func:`lane_refractions`, radiance transport). Returns ``(children, on)``: ``N``
    tuples ``(ray, weight, ok, lane)`` (child ``k`` carries lane ``k`` from then on) and
    ``on`` (``mi.Bool``), the vertices at a dispersive glass (where the caller drops its
    single transmitted child)."""
    lobes, on = lane_refractions(si, bsdf, active, bsdfs, mi.TransportMode.Radiance, lane)
    return [(si.spawn_ray(si.to_world(bs.wo)), w, ok, dr.full(mi.UInt32, k, dr.width(ok)))
            for k, (bs, w, ok) in enumerate(lobes)], on


#: The golden ratio's fractional part: the rank-1 lattice of :class:`PixelStrataSampler`'s
#: wavelength samples (a Kronecker sequence, low discrepancy at every ``spp``).
_GOLDEN = 0.6180339887498949


class PixelStrataSampler:
    """A sampler (``mi.Sampler``, every call forwarded) that stratifies, over the ``spp``
    samples of each pixel, the two camera dimensions whose noise a dispersive render
    is left with once the spectral tree follows every lane: the film position (the
    *first* ``next_2d``: jittered in sub-pixel stratum ``j`` of
    :func:`mirrorenv.rendering.footprint.strata` ``(spp)``, sample ``j = first + i %
    sample_count()`` of the pixel, as in
    :class:`~mirrorenv.rendering.footprint.StratumSampler`) and, in spectral variants,
    the wavelength sample (the ``wavelength``-th ``next_1d``, after the shutter time
    where there is one: ``frac(r + j phi)``, ``phi`` the golden ratio's fractional
    part, ``r`` the uniform of the pixel's first sample, shared by its samples). Both
    are unbiased: each sample's position is uniform in its stratum and its wavelength
    sample uniform in [0, 1) (a random rotation of a lattice; Cranley and Patterson
    1976), and independent of each other. Mitsuba's wavefronts are pixel-major (lane
    ``i`` is sample ``i % sample_count()`` of pixel ``i // sample_count()``). The
    uniforms are still drawn, so every later dimension reads the same stream.

    Why: below the hero lanes' own noise, what is left in a dispersive pixel is its
    integral over the footprint and over wavelength (``bench/bench_dispersion.py``:
    on ``scenes/diamond.xml``'s BK7 ball the per-sample variance falls from 0.067 to
    0.045 with the wavelengths stratified, and to about 0.02 with the positions too,
    what Mitsuba's ``multijitter`` sampler gives)."""

    def __init__(self, sampler, spp: int, first: int = 0, wavelength: int | None = 0):
        self._sampler, self._spp, self._first = sampler, int(spp), int(first)
        self._wavelength, self._n2d, self._n1d = wavelength, 0, 0

    def __getattr__(self, name):
        return getattr(self._sampler, name)

    def _index(self, width):
        """Per lane: ``(j, i0)``, the sample's index in the pixel's ``spp`` and the
        lane of the pixel's first sample in this wavefront."""
        i = dr.arange(mi.UInt32, width)
        k = i % self._sampler.sample_count()
        return (k + self._first) % self._spp, i - k

    def next_2d(self, *args, **kwargs):
        u = self._sampler.next_2d(*args, **kwargs)
        self._n2d += 1
        if self._n2d != 1:
            return u
        nx, ny = strata(self._spp)
        j, _ = self._index(dr.width(u))
        return mi.Point2f((mi.Float(j % nx) + u.x) / nx, (mi.Float(j // nx) + u.y) / ny)

    def next_1d(self, *args, **kwargs):
        u = self._sampler.next_1d(*args, **kwargs)
        self._n1d += 1
        if self._wavelength is None or self._n1d != self._wavelength + 1:
            return u
        j, i0 = self._index(dr.width(u))
        x = dr.gather(mi.Float, u, i0) + mi.Float(j) * _GOLDEN
        return dr.minimum(x - dr.floor(x), dr.one_minus_epsilon(mi.Float))


def pixel_strata(integrator, scene, sensor, sampler):
    """``sampler`` wrapped in a :class:`PixelStrataSampler` where ``scene`` has a
    dispersive glass and ``integrator`` keeps the lane state (its attribute
    ``lane_state``), else ``sampler`` itself (every other scene keeps its bits). The
    pass of a render in passes: ``integrator.footprint_spp`` / ``footprint_first``
    (as for the footprint strata). ``integrator.pixel_strata = False`` (an attribute,
    for benchmarks): i.i.d. samples, as the scene's sampler draws them."""
    if not getattr(integrator, "lane_state", False) or not getattr(integrator, "pixel_strata", True) \
            or not dispersive_bsdfs(scene):
        return sampler
    spp = getattr(integrator, "footprint_spp", None) or sampler.sample_count()
    first = getattr(integrator, "footprint_first", 0) or 0
    wavelength = (1 if sensor.shutter_open_time() > 0 else 0) if mi.is_spectral else None
    return PixelStrataSampler(sampler, spp, first, wavelength)
