"""Image losses for HDR references (the choices of nvdiffrec, Hasselgren et al. 2022),
optionally after a tone map, with per-pixel weights.

With ``T`` the tone map (``none``; ``log``: ``log(1 + x)``; ``srgb``: the sRGB curve of
``log(1 + x)``), ``w`` the pixel weights, ``I`` the render and ``R`` the reference,
summed over all views, pixels and channels:

* ``l2rel``: ``sum w (T I - T R)^2 / sum w (T R)^2`` (relative squared error);
* ``l1``: ``sum w |T I - T R| / sum w T R``;
* ``logl1``: ``sum w |log(1 + T I) - log(1 + T R)| / sum w``;
* ``smape``: ``sum w |T I - T R| / (T I + T R + 0.01) / sum w`` (symmetric MAPE).

and, for the energy term beside them (``FitConfig.energy_weight``), the generalized
Kullback-Leibler or I-divergence (Csiszar 1991; the Poisson deviance):

* ``idiv``: ``sum w (R log((R + e) / (I + e)) - R + I) / sum w R`` (``e`` a small
  floor). Its minimizers over a positive linear model keep the energy: at a stationary
  point ``sum_t E_t dD/dE_t = sum w (I - R) = 0`` (the EM algorithm's fixed point). A
  squared error does not: fitting a one-pixel sun with a texel whose lookup spreads
  it over n pixels, L2 overshoots its energy (by ``k_0 / sum k^2`` for a kernel ``k``).

The normalizers depend only on the references, so every loss is 1 or less for a
black render and 0 for a perfect one, whatever the references' brightness.
"""

from __future__ import annotations

import numpy as np

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

SMAPE_EPS = 0.01


def tonemap_np(x, kind):
    x = np.maximum(np.asarray(x, np.float64), 0.0)
    if kind == "none":
        return x
    y = np.log1p(x)
    if kind == "log":
        return y
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1 / 2.4) - 0.055)


def tonemap(x, kind):
    """Dr.Jit version of :func:`tonemap_np` (differentiable)."""
    import drjit as dr
    if kind == "none":
        return x
    y = dr.log(1.0 + dr.maximum(x, 0.0))
    if kind == "log":
        return y
    return dr.select(y <= 0.0031308, 12.92 * y,
                     1.055 * dr.power(dr.maximum(y, 1e-8), 1 / 2.4) - 0.055)


def normalizer(kind, tone, references, weights) -> float:
    """The reference-only denominator of loss ``kind`` (see the module docstring)."""
    total = 0.0
    for r, w in zip(references, weights):
        t = tonemap_np(r, tone)
        w3 = np.asarray(w, np.float64)[..., None]
        if kind == "l2rel":
            total += float((w3 * t * t).sum())
        elif kind in ("l1", "idiv"):
            total += float((w3 * t).sum())
        else:
            total += float(w3.sum() * 3)
    return total


def numerator(kind, tone, image, reference, weight3, eps=1e-3):
    """``sum`` of the per-pixel loss of one view (``mi.Float`` of width 1). ``image``,
    ``reference``, ``weight3``: flat ``mi.Float`` arrays of the same layout; the
    reference is already tone-mapped (:func:`tonemap_np`); ``eps``: the floor of
    ``idiv``."""
    import drjit as dr
    t = tonemap(image, tone)
    if kind == "l2rel":
        e = dr.square(t - reference)
    elif kind == "l1":
        e = dr.abs(t - reference)
    elif kind == "logl1":
        e = dr.abs(dr.log(1.0 + dr.maximum(t, 0.0)) - dr.log(1.0 + reference))
    elif kind == "idiv":
        t = dr.maximum(t, 0.0)
        e = reference * dr.log((reference + eps) / (t + eps)) - reference + t
    else:
        e = dr.abs(t - reference) / (t + reference + SMAPE_EPS)
    return dr.sum(weight3 * e)
