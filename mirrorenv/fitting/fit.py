"""The implementation behind :mod:`mirrorenv.fitting` (the package re-exports its public names)."""

from __future__ import annotations

import time
from dataclasses import fields, replace

import numpy as np

from .. import forms
from ..runtime.errors import MirrorenvError
from . import relight
from .checkpoint import Checkpointer, load_checkpoint, save_checkpoint
from .config import FitConfig
from .metrics import (clipped_metrics, compare_maps, evaluate_environment,
                      latlong_directions, psnr, relative_rmse)
from .optimize import (Adam, FitState, MemoryProbe, ProgressBar, Validation,
                       optimize)
from .problem import FitProblem, ordered
from .result import FitResult, plot_losses, rerender_error
from .scene import ENV_ID, build_fit_scene
from .transport import CachedTransport, ChainCache, RenderTransport, Transport

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


def run(problem: FitProblem, *, progress: bool = True, callbacks=()) -> FitResult:
    """Fit ``problem``; returns a :class:`FitResult`. Writes only the checkpoint (also
    when interrupted: the last completed iteration). ``callbacks``: extra objects with
    any of ``begin/before/after/interrupted/end`` (see :mod:`.optimize`)."""
    with ordered():          # the whole fit on one thread (its sums in lane order)
        return _run(problem, progress, callbacks)


def _run(problem: FitProblem, progress: bool, callbacks) -> FitResult:
    cfg = problem.config
    t_start = time.perf_counter()
    if cfg.resume:
        state, foot_views, implied = load_checkpoint(problem.checkpoint, problem)
        problem.footprint_views = foot_views
        problem.set_sun(implied)
    else:
        foot_views = problem.footprints()
        problem.footprint_views = foot_views
        problem.set_sun(problem.implied_map())
        state = problem.initial_state()
    problem.footprint_views = foot_views
    start = state.iteration
    cbs = [ProgressBar(cfg.iterations, progress),
           MemoryProbe(min(start + 1, max(cfg.iterations - 1, 0)))]
    if problem.checkpoint is not None:
        cbs.append(Checkpointer(problem, problem.checkpoint, cfg.checkpoint_every, progress))
    elif problem.val_views:
        cbs.append(Validation(problem, cfg.checkpoint_every, progress))
    optimize(problem, state, cbs + list(callbacks))
    if problem.val_views and (not state.validation
                              or state.validation[-1]["iteration"] != state.iteration):
        problem.validate(state)
    if problem.checkpoint is not None and state.iteration == start and not cfg.resume:
        save_checkpoint(problem.checkpoint, problem, state)
    return _result(problem, state, foot_views, time.perf_counter() - t_start)


def _result(problem, state, foot_views, seconds) -> FitResult:
    import drjit as dr
    cfg = problem.config
    f = problem.form
    params = state.result_params()          # the averaged iterates (FitConfig.average)
    with dr.suspend_grad():
        E, S = problem.texel_parts(params["latent"], state.level, params.get("sun"))
        E = np.array(E, np.float32).reshape(f.grid + (3,))
        S = None if S is None else np.array(S, np.float32).reshape(f.grid + (3,))
    foot = foot_views.sum(0)
    valid = f.valid()
    observed = (foot >= cfg.observed_min) & (foot > 0) & valid
    omega = f.solid_angles()
    view_frac = [float((omega * ((v >= cfg.observed_min) & (v > 0) & valid)).sum()
                       / omega.sum()) for v in foot_views]
    K = len(problem.views)
    exposure = list(problem.exposure.astype(float))
    if "exposure" in params:
        ex = np.exp(np.array(params["exposure"], np.float64))
        exposure = [exposure[0]] + [exposure[k] * ex[k - 1] for k in range(1, K)]
    wb = []
    if "white_balance" in params:
        g = np.exp(np.array(params["white_balance"], np.float64)).reshape(-1, 3)
        wb = [[1.0, 1.0, 1.0]] + g.tolist()
    gains = [np.asarray(w if w else [1.0] * 3) * e
             for e, w in zip(exposure, wb or [None] * len(exposure))]
    if cfg.energy_weight > 0:
        # the sun's (or the map's) scale from the light (FitProblem.energy_scale)
        c = problem.energy_scale(E, S, state.eta, gains)
        texels = E * c if S is None else E + S * c
    else:
        texels = E if S is None else E + S
    texels = texels.astype(np.float32)
    energy, relit = _light(problem, texels, observed, omega, gains, state.eta)
    return FitResult(form=cfg.form, resolution=cfg.resolution, texels=texels,
                     observed=observed, footprint=foot, solid_angle=omega, valid=valid,
                     losses=list(state.losses), total_losses=list(state.totals),
                     iterations=max(cfg.iterations, state.iteration), seconds=seconds,
                     iteration_seconds=list(state.seconds), integrator=problem.integrator_name,
                     view_observed_fraction=view_frac, transport=problem.transport_name,
                     resample_every=cfg.resample_every if problem.transport_name == "cached"
                     else 1, peak_bytes=state.peak_bytes, eta=state.eta,
                     eta_history=list(state.eta_history), exposure=exposure,
                     white_balance=wb, validation=list(state.validation),
                     energy=energy, relit=relit, implied=problem.implied.copy(),
                     sun_texels=problem.sun_count,
                     sun_lookup=problem.sun_lookup(),
                     loss=cfg.loss + ("" if cfg.tonemap == "none" else f" of {cfg.tonemap} tone map"))


def _light(problem, texels, observed, omega, gains, eta):
    """The fit's energy against the references' (map and views) and the relighting
    probe under the fitted map against the probe under the implied map (what the
    references imply through :meth:`FitProblem.implied_map`), see :mod:`.relight`."""
    cfg = problem.config
    energy = relight.map_energy(texels, omega, observed)
    implied = relight.map_energy(problem.implied, omega, observed)
    energy.update(implied_total=implied["total"], implied_top=implied["top"])
    views = relight.image_energy(problem.view_images(texels, eta, gains), problem.references,
                                 problem.weights)
    energy.update(image_total=views["total"], image_top=views["top"])
    relit = {}
    if cfg.relight_spp > 0:
        m = observed[..., None]
        relit = relight.relight_compare(cfg.form, texels * m, cfg.form, problem.implied * m,
                                        spp=cfg.relight_spp)
    return energy, relit


_DATA = ("masks", "val_references", "init", "defines", "variant")


def fit_environment(scene, references, config: FitConfig | None = None, *,
                    progress: bool = True, callbacks=(), **options) -> FitResult:
    """Recover an environment map from K images of a known mirror or glass object.

    ``scene``: XML path or string, dict or ``mi.Scene`` (see
    :func:`mirrorenv.load_scene`) with the object and one sensor per view (its own
    environment is replaced). ``references``: K ``(H, W, 3|4)`` arrays or image paths,
    in sensor order (alpha: per-pixel weight). ``config``: a :class:`FitConfig`, or its
    fields as keyword ``options`` (``form``, ``resolution``, ``iterations``, ``lr``,
    ...); also ``masks``,
    ``val_references`` (held-out views: the last sensors), ``init``, ``defines``,
    ``variant``. Every input is validated before the first render; returns a
    :class:`FitResult`; nothing is written but the checkpoint.
    """
    data = {k: options.pop(k) for k in _DATA if k in options}
    names = {f.name for f in fields(FitConfig)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise MirrorenvError(f"fit_environment: unknown option(s) {', '.join(unknown)}")
    if config is None:
        config = FitConfig(**options)
    elif options:
        config = replace(config, **options)
    problem = FitProblem(scene, references, config, **data)
    return run(problem, progress=progress, callbacks=callbacks)
