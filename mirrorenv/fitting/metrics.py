"""Figures of merit for fitted maps: PSNR, relative RMSE (optionally after clipping both
maps at a percentile of the truth, so that a sun's few texels do not decide), and
comparisons of maps of different forms in a common lat-long domain."""

from __future__ import annotations

import math

import numpy as np

from .. import forms
from ..runtime.errors import MirrorenvError

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


def psnr(estimate, truth, *, weights=None, mask=None, peak=None) -> float:
    """Peak signal-to-noise ratio in dB, ``10 log10(peak^2 / MSE)``.

    ``estimate``, ``truth``: arrays of the same shape ``(..., C)``. ``weights`` (``...``,
    e.g. texel solid angles) weight the squared error; ``mask`` (``...``, bool) keeps
    only some entries. ``peak``: default the maximum of ``truth`` over the kept entries
    (HDR data has no fixed white). Returns ``inf`` for an exact match.
    """
    e = np.asarray(estimate, np.float64)
    t = np.asarray(truth, np.float64)
    if e.shape != t.shape:
        raise MirrorenvError(f"psnr: shapes differ {e.shape} vs {t.shape}")
    w = np.ones(t.shape[:-1]) if weights is None else np.asarray(weights, np.float64)
    if mask is not None:
        w = w * np.asarray(mask, bool)
    if not np.any(w > 0):
        raise MirrorenvError("psnr: no entries to compare (empty mask)")
    se = ((e - t) ** 2).mean(-1)
    mse = float((se * w).sum() / w.sum())
    if peak is None:
        peak = float(t[w > 0].max())
    return float("inf") if mse == 0 else 10 * math.log10(peak * peak / mse)


def relative_rmse(estimate, truth, *, weights=None, mask=None) -> float:
    """``sqrt(sum w |e - t|^2 / sum w |t|^2)``, over the kept entries."""
    e = np.asarray(estimate, np.float64)
    t = np.asarray(truth, np.float64)
    w = np.ones(t.shape[:-1]) if weights is None else np.asarray(weights, np.float64)
    if mask is not None:
        w = w * np.asarray(mask, bool)
    num = (((e - t) ** 2).sum(-1) * w).sum()
    den = ((t ** 2).sum(-1) * w).sum()
    return float(np.sqrt(num / max(den, 1e-30)))


def clipped_metrics(estimate, truth, *, weights=None, mask=None, percentile=99.0) -> dict:
    """PSNR and relative RMSE after clipping both maps at the ``percentile`` of the
    truth's values over the kept entries (issue 14's figure of merit: a sun's few
    texels otherwise set the peak and carry nearly all the squared error). Returns
    ``{"psnr", "rel_rmse", "clip"}``."""
    t = np.asarray(truth, np.float64)
    keep = np.ones(t.shape[:-1], bool) if mask is None else np.asarray(mask, bool)
    if not keep.any():
        raise MirrorenvError("clipped_metrics: no entries to compare (empty mask)")
    clip = float(np.percentile(t[keep], percentile))
    e = np.minimum(np.asarray(estimate, np.float64), clip)
    t = np.minimum(t, clip)
    return {"psnr": psnr(e, t, weights=weights, mask=keep),
            "rel_rmse": relative_rmse(e, t, weights=weights, mask=keep), "clip": clip}


def evaluate_environment(form: str, texels, directions) -> np.ndarray:
    """Radiance of a map of ``form`` with ``texels`` in the world ``directions``
    ``(..., 3)`` (unit, pointing away from the scene), through the emitter plugin's own
    ``eval`` (its filtering). Returns ``(..., 3)``."""
    import drjit as dr
    import mitsuba as mi
    texels = np.asarray(texels, np.float32)
    f = forms.get(form, forms.form_class(form).resolution_of(texels.shape))
    em = mi.load_dict(f.emitter_dict(texels))
    d = np.asarray(directions, np.float32).reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, d.shape[0])
    si.wi = -mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    v = em.eval(si)
    out = np.stack([np.array(v[0]), np.array(v[1]), np.array(v[2])], -1)
    return out.reshape(np.shape(directions)[:-1] + (3,))


def latlong_directions(height: int):
    """Directions and solid angles of a ``(height, 2 height)`` lat-long grid: the
    common domain in which maps of different forms are compared.
    Returns ``(dirs (H, W, 3), omega (H, W))``."""
    f = forms.get("latlong", height)
    return f.directions(), f.solid_angles()


def compare_maps(result, truth_form: str, truth_texels, *, height: int = 64,
                 peak=None) -> dict:
    """Compare a fit with a ground-truth map of any form in a common lat-long domain of
    ``height`` rows, with solid-angle weights. A direction counts as observed when the
    fit's observed mask, looked up through the fitted emitter's filter, is 1 there.
    Returns ``{"psnr", "rel_rmse", "observed_fraction"}`` (of the sphere's solid angle)."""
    dirs, omega = latlong_directions(height)
    est = evaluate_environment(result.form, result.texels, dirs)
    tru = evaluate_environment(truth_form, truth_texels, dirs)
    m = np.repeat(result.observed[..., None].astype(np.float32), 3, -1)
    seen = evaluate_environment(result.form, m, dirs)[..., 0] > 0.999
    return {"psnr": psnr(est, tru, weights=omega, mask=seen, peak=peak),
            "rel_rmse": relative_rmse(est, tru, weights=omega, mask=seen),
            "observed_fraction": float((omega * seen).sum() / omega.sum())}
