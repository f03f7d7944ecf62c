"""What users light with: the energy of a map (total, and its brightest 0.1%: a sun) and
a relighting check, a white diffuse sphere on a grey floor rendered by stock ``path``
under the map (the light-probe use of Debevec 1998).

The clipped metrics of :mod:`.metrics` ignore a sun on purpose; these figures are its
counterpart: a map can score 42 dB clipped and still light a scene at half the truth's
brightness, without shadows, when its sun holds 5% of the energy.
"""

from __future__ import annotations

import numpy as np

from .. import forms
from ..runtime.errors import MirrorenvError
from .metrics import evaluate_environment, latlong_directions, relative_rmse

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Share of the sphere's solid angle that counts as the "sun": the brightest texels.
SUN_FRACTION = 0.001
#: Lat-long rows of the map handed to stock ``envmap`` for the probe (its importance
#: sampling finds the sun; 64 rows: texels of 2.8 degrees).
PROBE_ROWS = 64


def map_energy(texels, solid_angle, mask=None, fraction: float = SUN_FRACTION) -> dict:
    """Energy of a map: ``{"total", "top"}``, the sum of ``mean_RGB(E_t) omega_t`` over the
    kept texels (``mask``, default all) and over the brightest of them that cover
    ``fraction`` of the kept solid angle (at least one texel). ``texels``: ``grid + (3,)``
    radiance; ``solid_angle``: ``grid``, sr. Units: radiance x sr."""
    lum = np.asarray(texels, np.float64).mean(-1)
    om = np.asarray(solid_angle, np.float64)
    keep = np.ones(lum.shape, bool) if mask is None else np.asarray(mask, bool)
    om = om * keep
    e = (lum * om).ravel()
    order = np.argsort(-np.where(keep, lum, -np.inf).ravel(), kind="stable")
    cover = np.cumsum(om.ravel()[order]) / max(om.sum(), 1e-30)
    n = max(1, int(np.searchsorted(cover, fraction)))
    return {"total": float(e.sum()), "top": float(e[order[:n]].sum())}


def image_energy(images, references, weights, fraction: float = SUN_FRACTION) -> dict:
    """The same in the views: ``{"total", "top"}``, the ratios ``sum w I / sum w R`` over
    all pixels of all views and over the brightest ``fraction`` of the reference pixels
    (by mean RGB, weighted pixels only): how much of the references' light, and of
    their sun's, a render with the map gives back. Lists of ``(H, W, 3)`` and ``(H, W)``."""
    I = np.concatenate([np.asarray(i, np.float64)[..., :3].reshape(-1, 3) for i in images])
    R = np.concatenate([np.asarray(r, np.float64)[..., :3].reshape(-1, 3) for r in references])
    w = np.concatenate([np.asarray(x, np.float64).ravel() for x in weights])
    i, r = (I.mean(-1) * w), (R.mean(-1) * w)
    order = np.argsort(-np.where(w > 0, R.mean(-1), -np.inf), kind="stable")
    n = max(1, int(round(fraction * int((w > 0).sum()))))
    top = order[:n]
    return {"total": float(i.sum() / max(r.sum(), 1e-30)),
            "top": float(i[top].sum() / max(r[top].sum(), 1e-30))}


def probe_scene(env: dict, res: int = 48):
    """The relighting probe: a white (0.8) diffuse sphere of radius 1 on a grey (0.5)
    diffuse floor, seen from above at ``res`` x ``res``, lit by the environment plugin
    dictionary ``env`` alone; stock ``path`` (``max_depth`` 3: the floor-sphere
    interreflection). Returns ``mi.Scene``."""
    import mitsuba as mi
    T = mi.ScalarTransform4f
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": T().look_at(origin=[0, 2.5, 5], target=[0, 0.6, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "env": env,
        "ball": {"type": "sphere", "center": [0, 1, 0], "radius": 1,
                 "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.8}}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(4),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}}}})


def probe_image(form: str, texels, *, spp: int = 64, seed: int = 0, res: int = 48) -> np.ndarray:
    """The probe (:func:`probe_scene`) under a map of ``form`` with ``texels`` (looked up
    by the form's emitter at the texel centres of a :data:`PROBE_ROWS`-row lat-long,
    which stock ``envmap`` then importance-samples). Returns ``(res, res, 3)`` float64."""
    import mitsuba as mi
    dirs, _ = latlong_directions(PROBE_ROWS)
    ll = np.maximum(evaluate_environment(form, np.asarray(texels, np.float32), dirs), 0)
    scene = probe_scene({"type": "envmap", "bitmap": mi.Bitmap(ll.astype(np.float32))}, res)
    return np.array(mi.render(scene, spp=spp, seed=seed), np.float64)[..., :3]


def relight_compare(form: str, texels, truth_form: str, truth_texels, *, spp: int = 64,
                    seeds=(1, 2), res: int = 48) -> dict:
    """The probe under the map against the probe under a reference map (the truth, or
    what the references imply): ``{"mean", "ref_mean", "mean_ratio", "rel_rmse",
    "floor"}``. The map's render uses ``seeds[0]``, the reference's ``seeds[1]``;
    ``floor`` is the relative RMSE between the reference's renders with the two seeds
    (the Monte Carlo floor of ``rel_rmse``: a perfect map reaches it)."""
    est = probe_image(form, texels, spp=spp, seed=seeds[0], res=res)
    ref_a = probe_image(truth_form, truth_texels, spp=spp, seed=seeds[0], res=res)
    ref_b = probe_image(truth_form, truth_texels, spp=spp, seed=seeds[1], res=res)
    return {"mean": float(est.mean()), "ref_mean": float(ref_b.mean()),
            "mean_ratio": float(est.mean() / max(ref_b.mean(), 1e-30)),
            "rel_rmse": relative_rmse(est, ref_b), "floor": relative_rmse(ref_a, ref_b)}


def compare_energy(result, truth_texels, fraction: float = SUN_FRACTION) -> dict:
    """A fit's energy against a ground truth of the same form and resolution, over the
    observed texels, each map's brightest ``fraction`` of them its own:
    ``{"total", "top"}`` as ratios fit / truth."""
    f = forms.get(result.form, forms.form_class(result.form).resolution_of(np.shape(truth_texels)))
    if f.grid != result.observed.shape:
        raise MirrorenvError(f"truth_texels: shape {np.shape(truth_texels)} is not the fit's "
                             f"{result.texels.shape}")
    a = map_energy(result.texels, result.solid_angle, result.observed, fraction)
    b = map_energy(truth_texels, result.solid_angle, result.observed, fraction)
    return {k: a[k] / max(b[k], 1e-30) for k in a}
