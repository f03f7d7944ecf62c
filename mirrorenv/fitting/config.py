"""The fit's options, defined once: one frozen dataclass (:class:`FitConfig`) that the
Python API takes, the command line is generated from (:func:`add_arguments`) and the
checkpoint records (:meth:`FitConfig.to_dict`). Every option is validated when the
config is built, before anything is loaded or rendered."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from .. import forms
from ..runtime.errors import MirrorenvError, shown

TRANSPORTS = ("auto", "render", "cached")
LOSSES = ("l2rel", "l1", "logl1", "smape")
TONEMAPS = ("none", "log", "srgb")
RESPONSES = ("auto", "linear", "srgb", "gamma")


def _opt(default, flag, help, **cli):
    return field(default=default, metadata=dict(flag=flag, help=help, **cli))


#: Coarse-to-fine levels by default (fewer where the resolution has fewer).
DEFAULT_LEVELS = 3


@dataclass(frozen=True)
class FitConfig:
    """Options of an environment fit (defaults measured by ``bench/bench_fit.py``,
    see the README's fitting section)."""
    form: str = _opt("cube", "--form", "environment-map form to fit: cube, sphere or "
                     "latlong (default cube)", alias="--param")
    resolution: int = _opt(32, "--res", "resolution: cube face edge, sphere image side, "
                           "lat-long rows (default 32)")
    iterations: int = _opt(300, "--iters", "optimisation steps (default 300)")
    lr: float = _opt(0.05, "--lr", "initial learning rate on log texels (default 0.05)")
    lr_final: float = _opt(0.005, "--lr-final", "learning rate at the last iteration, "
                           "reached by exponential decay (default 0.005; = --lr: constant)")
    average: float = _opt(0.5, "--average", "share of the last iterations whose iterates "
                          "are averaged into the result (log texels, sun scales, gains; "
                          "within the finest level): Polyak-Ruppert averaging, which removes "
                          "most of the steps' Monte Carlo noise (default 0.5; 0: the last "
                          "iterate)")
    ior_lr: float = _opt(0.05, "--ior-lr", "initial step of the IOR's line search on "
                         "log(IOR - 1) (default 0.05; it then adapts)")
    ior_spp: int | None = _opt(None, "--ior-spp", "samples per pixel of the IOR line "
                               "search's three renders per iteration, the same samples for "
                               "all three (default 2 x --spp)")
    init_iterations: int = _opt(20, "--init-iters", "EM (Richardson-Lucy) iterations of the "
                                "implied map, the references back-projected through the "
                                "transport; its texels over 100x the median start the fit's "
                                "sun component (default 20; 0: no sun component)")
    coarse_to_fine: int | None = _opt(None, "--levels", "coarse-to-fine levels: start at "
                                      "resolution / 2^(L-1) and upsample the latent map L-1 "
                                      "times (default 3, or as many distinct resolutions as "
                                      "the resolution has; 1: full resolution throughout)")
    spp: int = _opt(4, "--spp", "samples per pixel per view and iteration (default 4)")
    integrator: object = _opt("mirror", "--integrator", "differentiable integrator: mirror, "
                              "envmapping, or a stock one such as prb (default mirror)")
    transport: str = _opt("auto", "--transport", "render: the integrator renders every "
                          "iteration; cached: the integrator's delta chains are traced once "
                          "per --resample-every iterations and only the map is looked up; "
                          "auto (default): cached where the integrator offers escape_chains")
    resample_every: int = _opt(10, "--resample-every", "new Monte Carlo samples every N "
                               "iterations (default 10)")
    average_resample_every: int = _opt(2, "--average-resample-every", "new Monte Carlo "
                                       "samples every N iterations within the averaging "
                                       "window (--average), whose mean then averages more "
                                       "independent sample sets (default 2)")
    loss: str = _opt("logl1", "--loss", "image loss: l2rel, l1, logl1 or smape "
                     "(default logl1)")
    energy_weight: float = _opt(1.0, "--energy-weight", "weight of an energy term added to "
                                "--loss: the I-divergence of linear values (Poisson deviance), "
                                "whose minimum keeps the references' light; the log loss fits "
                                "the dim majority of the pixels, this term a sun's few "
                                "(with the cached transport it fits the sun component "
                                "alone, whose final scale is then its minimizer) "
                                "(default 1; 0: off)")
    tonemap: str = _opt("none", "--tonemap", "tone map applied to render and reference "
                        "before the loss: none, log (log(1+x)) or srgb (sRGB of log(1+x)) "
                        "(default none)")
    smoothness: float = _opt(0.01, "--smoothness", "weight of the log-texel smoothness prior "
                             "(default 0.01)")
    fit_ior: float | None = _opt(None, "--fit-ior", "also fit the glass IOR, starting from "
                                 "this value (> 1)")
    ior_key: str | None = _opt(None, "--ior-key", "scene parameter of the IOR to fit "
                               "(default: the only '*.eta')")
    observed_min: float = _opt(0.5, "--observed-min", "footprint (pixels) for a texel to "
                               "count as observed (default 0.5)")
    mask_spp: int | None = _opt(None, "--mask-spp", "samples per pixel of the footprint pass "
                                "(default max(spp, 16))")
    exposure: tuple | None = _opt(None, "--exposure", "given per-view exposure factors "
                                  "(one per reference view)", nargs="+")
    fit_exposure: bool = _opt(False, "--fit-exposure", "fit a scalar exposure per view "
                              "(view 0 fixed: the map carries its scale)")
    white_balance: bool = _opt(False, "--white-balance", "fit per-view RGB gains "
                               "(view 0 fixed)")
    response: str = _opt("auto", "--response", "camera response of the references: auto "
                         "(8/16-bit files sRGB, float files linear), linear, srgb "
                         "(IEC 61966-2-1) or gamma (x^--gamma) (default auto)")
    gamma: float = _opt(2.2, "--gamma", "exponent of --response gamma (default 2.2)")
    relight_spp: int = _opt(64, "--relight-spp", "samples per pixel of the relighting check "
                            "in the result (a diffuse probe under the fitted map and under "
                            "the references' implied map, stock path; default 64; 0: off)")
    seed: int = _opt(0, "--seed", "random seed (default 0)")
    checkpoint: str | None = _opt(None, "--checkpoint", "resumable checkpoint (.npz), "
                                  "written every --checkpoint-every iterations")
    checkpoint_every: int = _opt(25, "--checkpoint-every", "(default 25)")
    resume: bool = _opt(False, "--resume", "continue from --checkpoint up to --iters "
                        "iterations in total")

    def __post_init__(self):
        _int(self.resolution, "resolution", 1)
        forms.get(self.form, self.resolution)     # unknown form, too small a resolution
        _int(self.iterations, "iterations", 0)
        _float(self.lr, "lr")
        _float(self.lr_final, "lr_final")
        if _float(self.average, "average", zero=True) > 1.0:
            raise MirrorenvError(f"average: must be <= 1, got {shown(self.average)}")
        _float(self.ior_lr, "ior_lr")
        if self.ior_spp is not None:
            _int(self.ior_spp, "ior_spp", 1)
        _int(self.init_iterations, "init_iterations", 0)
        # Each level halves the resolution (rounding up, at least the form's minimum):
        # levels beyond that would repeat one (FitProblem drops repeats) unannounced, so
        # the default takes as many as there are and an explicit count is checked.
        lowest = forms.form_class(self.form).min_resolution
        sizes = [max(math.ceil(self.resolution / 2 ** k), lowest) for k in range(64)]
        if self.coarse_to_fine is None:
            object.__setattr__(self, "coarse_to_fine",
                               min(DEFAULT_LEVELS, len(set(sizes))))
        _int(self.coarse_to_fine, "coarse_to_fine", 1)
        if len(set(sizes[:self.coarse_to_fine])) < self.coarse_to_fine:
            raise MirrorenvError(f"coarse_to_fine: {self.coarse_to_fine} levels from resolution "
                                 f"{self.resolution}: at most {len(set(sizes))} distinct "
                                 f"resolutions (each level halves it)")
        _int(self.spp, "spp", 1)
        _choice(self.transport, "transport", TRANSPORTS)
        _int(self.resample_every, "resample_every", 1)
        _int(self.average_resample_every, "average_resample_every", 1)
        _choice(self.loss, "loss", LOSSES)
        _float(self.energy_weight, "energy_weight", zero=True)
        _choice(self.tonemap, "tonemap", TONEMAPS)
        _float(self.smoothness, "smoothness", zero=True)
        if self.fit_ior is not None and _float(self.fit_ior, "fit_ior") <= 1.0:
            raise MirrorenvError(f"fit_ior: initial IOR must be > 1, got {shown(self.fit_ior)}")
        if self.ior_key is not None and self.fit_ior is None:
            raise MirrorenvError("ior_key: given without fit_ior")
        _float(self.observed_min, "observed_min", zero=True)
        if self.mask_spp is not None:
            _int(self.mask_spp, "mask_spp", 1)
        if self.exposure is not None:
            ex = tuple(_float(e, "exposure") for e in np.atleast_1d(self.exposure))
            object.__setattr__(self, "exposure", ex)
        _choice(self.response, "response", RESPONSES)
        _float(self.gamma, "gamma")
        _int(self.relight_spp, "relight_spp", 0)
        _int(self.seed, "seed", 0)
        if self.seed >= 2**31:
            raise MirrorenvError(f"seed: must be < 2^31, got {self.seed}")
        _int(self.checkpoint_every, "checkpoint_every", 1)
        if self.resume and self.checkpoint is None:
            raise MirrorenvError("resume: needs a checkpoint file")

    @property
    def mask_samples(self) -> int:
        return self.mask_spp if self.mask_spp is not None else max(self.spp, 16)

    @property
    def ior_samples(self) -> int:
        return self.ior_spp if self.ior_spp is not None else 2 * self.spp

    def to_dict(self) -> dict:
        """The options as plain values (the integrator as its name), for checkpoints."""
        d = asdict(self)
        if not isinstance(d["integrator"], (str, type(None))):
            d["integrator"] = type(d["integrator"]).__name__
        return d


def _choice(value, name, choices):
    if value not in choices:
        raise MirrorenvError(f"{name}: unknown '{value}' (expected one of {', '.join(choices)})")
    return value


def _int(value, name, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise MirrorenvError(f"{name}: must be an integer >= {minimum}, got {shown(value)}")
    return int(value)


def _float(value, name, zero=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{name}: must be a number, got {shown(value)}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero):
        raise MirrorenvError(f"{name}: must be {'>= 0' if zero else '> 0'}, got {shown(value)}")
    return v


# ------------------------------------------------------------------------------------
# The command line, generated from the dataclass
# ------------------------------------------------------------------------------------

def add_arguments(parser) -> None:
    """One command-line option per :class:`FitConfig` field (its ``flag`` and ``help``).
    Choices are checked by the config (one-line errors), not by argparse."""
    for f in fields(FitConfig):
        meta = f.metadata
        names = [meta["flag"]] + ([meta["alias"]] if "alias" in meta else [])
        kw = dict(dest=f.name, help=meta["help"], default=f.default)
        if f.type in ("bool",) or isinstance(f.default, bool):
            kw["action"] = "store_true"
        elif "nargs" in meta:
            kw.update(nargs=meta["nargs"], type=float, metavar="X")
        elif f.name in ("fit_ior",):
            kw.update(type=float, metavar="ETA0")
        elif isinstance(f.default, int) or f.name in ("mask_spp", "ior_spp", "coarse_to_fine"):
            kw.update(type=int, metavar="N")
        elif isinstance(f.default, float):
            kw.update(type=float, metavar="X")
        else:
            kw.update(metavar=f.name.upper())
        parser.add_argument(*names, **kw)


def from_args(args) -> FitConfig:
    """The :class:`FitConfig` of parsed command-line ``args``."""
    return FitConfig(**{f.name: getattr(args, f.name) for f in fields(FitConfig)})
