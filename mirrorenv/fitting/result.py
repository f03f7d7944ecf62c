"""What a fit returns (:class:`FitResult`: arrays and histories, no live scene), its
outputs (map, footprint map, loss plot, summary) and re-rendering from new views."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import forms
from ..io.images import atomic_output
from ..rendering.renderer import attach_scene_bounds, load_scene, make_integrator
from ..runtime.errors import MirrorenvError
from .metrics import psnr, relative_rmse
from .scene import ENV_ID

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Footprint (pixels) above which the summary calls an observed texel well seen.
CONFIDENT_PIXELS = 5.0


@dataclass
class FitResult:
    """``texels``: ``grid + (3,)`` float32, the fitted map (unobserved texels hold what
    the initial value and the prior left); ``observed``: ``grid`` bool, the texels the
    views constrain; ``footprint``: ``grid``, their summed footprint in pixels;
    ``solid_angle``: sr per texel; ``losses``: the data term per iteration, each on
    that iteration's samples (new samples every ``resample_every`` iterations);
    ``eta``: the fitted IOR (``None`` unless ``fit_ior``); ``exposure``, 
    ``white_balance``: per-view gains (view 0: the given ones); ``validation``: the
    held-out views' error per checkpoint and at the end. What users light with
    (:mod:`.relight`): ``energy``, over the observed texels, ``total`` and ``top`` (the
    brightest 0.1% of the solid angle: the sun) in radiance x sr, ``implied_total`` and
    ``implied_top`` the same for ``implied`` (the references back-projected,
    :meth:`FitProblem.implied_map`; its brightest texels, ``sun_texels`` of them, are the
    fit's sun component, which the fit read as ``sun_lookup`` says: ``"nearest"``, the
    texel containing each direction, a box like the one ``convert`` filters into a
    texel, so ``texels`` holds the sun as ``convert`` makes a map of the environment;
    ``"bilinear"``, added to the map), ``image_total`` and ``image_top`` the views
    re-rendered with the map over the references (all pixels; their brightest 0.1%);
    ``relit``: a diffuse probe under the fitted map against the probe under ``implied``
    (``mean_ratio``, ``rel_rmse`` and its Monte Carlo ``floor``; empty when off)."""
    form: str
    resolution: int
    texels: np.ndarray
    observed: np.ndarray
    footprint: np.ndarray
    solid_angle: np.ndarray
    valid: np.ndarray
    losses: list
    total_losses: list
    iterations: int
    seconds: float
    iteration_seconds: list
    integrator: str
    view_observed_fraction: list
    transport: str = "render"
    resample_every: int = 1
    peak_bytes: int | None = None
    eta: float | None = None
    eta_history: list = field(default_factory=list)
    exposure: list = field(default_factory=list)
    white_balance: list = field(default_factory=list)
    validation: list = field(default_factory=list)
    loss: str = "l2rel"
    key: str = ENV_ID + ".data"
    energy: dict = field(default_factory=dict)
    relit: dict = field(default_factory=dict)
    implied: np.ndarray | None = None
    sun_texels: int = 0
    sun_lookup: str = ""

    @property
    def observed_fraction(self) -> float:
        """Fraction of the sphere's solid angle that the views observe."""
        w = self.solid_angle
        return float((w * self.observed).sum() / w.sum())

    @property
    def confident_fraction(self) -> float:
        """Share of the observed texels (by count) seen by at least
        :data:`CONFIDENT_PIXELS` pixels."""
        n = int(self.observed.sum())
        return float((self.observed & (self.footprint >= CONFIDENT_PIXELS)).sum() / max(n, 1))

    @property
    def seconds_per_iteration(self) -> float:
        """Mean wall time of one iteration (the amortized re-tracing of the cached
        transport included), excluding the first (kernel compilation)."""
        t = self.iteration_seconds[1:] or self.iteration_seconds
        return float(np.mean(t)) if t else float("nan")

    def period_losses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(iteration centres, mean loss)`` per sample period of ``resample_every``
        iterations: the convergence signal (within a period the samples are fixed;
        the per-iteration curve jumps where they are re-drawn)."""
        n = max(int(self.resample_every), 1)
        l = np.asarray(self.losses, np.float64)
        if not len(l):
            return np.zeros(0), np.zeros(0)
        starts = np.arange(0, len(l), n)
        return (np.minimum(starts + (n - 1) / 2, len(l) - 1),
                np.array([l[s:s + n].mean() for s in starts]))

    def rgba(self) -> np.ndarray:
        """``grid + (4,)``: RGB where observed, 0 elsewhere; A = 1 where observed."""
        a = self.observed[..., None].astype(np.float32)
        return np.concatenate([self.texels * a, a], -1).astype(np.float32)

    def save(self, path) -> Path:
        """Write the map (RGBA, A = observed) as EXR in the form's on-disk layout
        (cube: a horizontal cross, which ``cubemap``'s ``filename`` reads back)."""
        return forms.get(self.form, self.resolution).write(path, self.rgba())

    def save_footprint(self, path) -> Path:
        """Write the footprint map (pixels per texel, in all three channels; A = valid)
        in the same layout as :meth:`save`."""
        f = np.repeat(self.footprint[..., None].astype(np.float32), 3, -1)
        rgba = np.concatenate([f, self.valid[..., None].astype(np.float32)], -1)
        return forms.get(self.form, self.resolution).write(path, rgba)

    def save_loss_plot(self, path) -> Path:
        """Write the loss curves (log scale) as a PNG, atomically."""
        return plot_losses(path, self, title=f"{self.form} {self.resolution}, {self.integrator} "
                                             f"({self.transport} transport)")

    def summary(self) -> str:
        c, m = self.period_losses()
        l0, l1 = (m[0], m[-1]) if len(m) else (float("nan"),) * 2
        s = (f"fitted {forms.get(self.form, self.resolution).describe()} "
             f"({self.integrator}, {self.transport} transport) in "
             f"{self.iterations} iterations ({self.seconds:.1f} s, "
             f"{self.seconds_per_iteration * 1e3:.0f} ms/iteration); loss {l0:.3g} -> {l1:.3g} "
             f"(mean per {self.resample_every}-iteration sample period); "
             f"observed {100 * self.observed_fraction:.1f}% of the sphere "
             f"({int(self.observed.sum())}/{int(self.valid.sum())} texels, "
             f"{100 * self.confident_fraction:.0f}% of them seen by >= "
             f"{CONFIDENT_PIXELS:g} px)")
        if self.sun_texels:
            s += f"; sun component of {self.sun_texels} texels (read {self.sun_lookup})"
        if self.eta is not None:
            s += f"; eta = {self.eta:.4f}"
        if any(e != 1.0 for e in self.exposure):
            s += "; exposure " + ", ".join(f"{e:.3g}" for e in self.exposure)
        e = self.energy
        if e:
            s += (f"; energy {e['total']:.4g} (implied by the references {e['implied_total']:.4g}), "
                  f"brightest 0.1% {e['top']:.4g} ({e['implied_top']:.4g}); views re-rendered: "
                  f"{e['image_total']:.3f} of the references' light, {e['image_top']:.3f} of "
                  f"their brightest 0.1% pixels'")
        if self.relit:
            r = self.relit
            s += (f"; relit diffuse probe: mean {r['mean_ratio']:.3f} of the implied map's, "
                  f"rel rmse {r['rel_rmse']:.3f} (Monte Carlo floor {r['floor']:.3f})")
        if self.validation:
            v = self.validation[-1]
            s += f"; held-out views: rel rmse {v['rel_rmse']:.4f}, psnr {v['psnr']:.2f} dB"
        return s


def plot_losses(path, result: FitResult, title="") -> Path:
    """Loss-curve PNG (matplotlib, Agg backend), written atomically: the data term of
    every iteration (thin), its mean per sample period (thick: the convergence
    signal), the total with the prior, and the held-out views' error if any."""
    import matplotlib    # slow import, only figures need it
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt    # slow import, only figures need it
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=100)
    losses = np.maximum(np.asarray(result.losses, np.float64), 1e-30)
    it = np.arange(1, len(losses) + 1)
    ax.semilogy(it, losses, lw=0.6, alpha=0.5, label="data term, each iteration")
    c, m = result.period_losses()
    if len(m):
        ax.semilogy(c + 1, np.maximum(m, 1e-30), lw=2, marker=".",
                    label=f"mean per sample period ({result.resample_every} it.)")
    tl = np.asarray(result.total_losses, np.float64)
    if len(tl) and not np.allclose(tl, result.losses):
        ax.semilogy(it, np.maximum(tl, 1e-30), lw=0.6, alpha=0.6, label="with prior")
    if result.validation:
        vi = [v["iteration"] for v in result.validation]
        vr = [v["rel_rmse"] ** 2 for v in result.validation]
        ax.semilogy(vi, np.maximum(vr, 1e-30), "s--", ms=4, label="held-out views (rel. MSE)")
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"loss ({result.loss})")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.text(0.01, 0.01, f"The samples are re-drawn every {result.resample_every} iteration(s): "
             "the thin curve jumps there; the thick one averages each period.", fontsize=6)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return path


def rerender_error(result: FitResult, truth_form: str, truth_texels, sensors, *, scene,
                   spp: int = 16, integrator="mirror", seed: int = 1) -> dict:
    """Render ``scene`` (the fit's scene, or any scene with its objects) from new
    ``sensors`` (``mi.Sensor`` objects or dictionaries) with the fitted map and with the
    true one, with the same seed (so only the maps differ). A pixel counts as observed
    where a render with the observed mask as environment agrees to 1 % with one with
    a white map. Returns ``{"rel_rmse_all", "rel_rmse_observed", "psnr_observed",
    "observed_pixel_fraction"}`` over all views."""
    import mitsuba as mi
    base = load_scene(scene)
    integ = make_integrator(integrator) if isinstance(integrator, str) else integrator
    f = forms.get(result.form, result.resolution)
    tf = forms.get(truth_form, forms.form_class(truth_form).resolution_of(np.shape(truth_texels)))
    sensor_objs = [s if isinstance(s, mi.Sensor) else mi.load_dict(s) for s in sensors]

    def scene_with(env_dict):
        d = {"type": "scene"}
        for i, s in enumerate(sensor_objs):
            d[f"view{i}"] = s
        for i, s in enumerate(base.shapes()):
            d[f"shape{i}"] = s
        d[ENV_ID] = dict(env_dict, id=ENV_ID)
        return attach_scene_bounds(mi.load_dict(d))

    ones = np.ones(f.grid + (3,), np.float32)
    # a zero texel would break emitter importance sampling of some plugins: floor it
    mask = np.maximum(np.repeat(result.observed[..., None], 3, -1).astype(np.float32), 1e-6)
    scenes = {"fit": scene_with(f.emitter_dict(result.texels)),
              "truth": scene_with(tf.emitter_dict(np.asarray(truth_texels, np.float32))),
              "mask": scene_with(f.emitter_dict(mask)),
              "ones": scene_with(f.emitter_dict(ones))}
    imgs = {k: [np.array(mi.render(s, integrator=integ, sensor=i, spp=spp, seed=seed))[..., :3]
                for i in range(len(sensor_objs))] for k, s in scenes.items()}
    est, tru = np.stack(imgs["fit"]), np.stack(imgs["truth"])
    cover = np.stack(imgs["mask"]).mean(-1) / np.maximum(np.stack(imgs["ones"]).mean(-1), 1e-12)
    seen = cover > 0.99
    out = {"rel_rmse_all": relative_rmse(est, tru), "observed_pixel_fraction": float(seen.mean())}
    if seen.any():
        out["rel_rmse_observed"] = relative_rmse(est, tru, mask=seen)
        out["psnr_observed"] = psnr(est, tru, mask=seen)
    else:
        out["rel_rmse_observed"] = out["psnr_observed"] = float("nan")
    return out
