"""Inverse environment-map fitting: recover the environment a known mirror (or glass)
object reflects, from K photographs or renderings of it.

A scene holds the known object and K sensors, one per reference ``R_k``. An emitter of
the chosen form (``cube``: ``cubemap``; ``sphere``: ``spheremap``; ``latlong``: stock
``envmap``) replaces the scene's environment, and its texels ``E`` minimize

    L(E) = loss(g_k I_k(E), R_k; w_k)  +  s * mean_(a,b) (z_a - z_b)^2

(:mod:`.losses`: ``logl1`` by default; ``w_k`` per-pixel weights from the references'
alpha or masks; ``g_k`` per-view exposure and white balance, given or fitted, view 0
fixed), plus ``energy_weight`` times the I-divergence of linear values (the log loss
fits the dim majority of the pixels; this term keeps their energy, see :mod:`.losses`). The map is
``E = exp(z) + S exp(s)``: a log map ``z`` (positive texels, relative Adam steps),
fitted coarse to fine (the latent starts at a quarter of the resolution and is
upsampled twice), with a learning rate decaying from ``lr`` to ``lr_final``, and a
sun component ``S`` on the texels that the references imply to be over 100 times the
median (:meth:`FitProblem.implied_map`: EM back-projection, Richardson-Lucy/MLEM),
each scaled by a fitted ``exp(s_t)``. Adam's steps on ``z`` are about the learning
rate each, so from a constant start a texel climbs at most ~e^6 over 300 decaying
steps, a sun needs 10^4: the component gives it its implied value from the start.
With the cached transport the energy term fits the sun alone (on every texel, the
sun's few pixels that rule it lift the sky around the sun), and the sun is read at the
texel that contains each direction, a box like the truth's, not through bilinear taps
(whose spread over the sun's ring the log map darkened: :func:`.transport.nearest_tap`). At the end the sun
(without one, the map) is scaled to the I-divergence's minimizer over that one factor
(:meth:`FitProblem.energy_scale`): the log loss's minimizer is a median, which the
skewed noise of the sun's pixels puts below the mean. The
optional prior is a graph Laplacian on ``z`` over adjacent texels, across cube edges
and the seam (not on the sun). A fitted IOR has its own step rule, a line search with
common random numbers on the log loss alone, at twice the samples
(:meth:`FitProblem.eta_search`).

A texel is *observed* when its footprint ``d(sum_pixels I_k)/dE_t`` summed over the
views is at least ``observed_min`` pixels; unobserved texels get alpha 0 and RGB 0 in
the saved map: they are never presented as recovered.

Layers of the package (each module imports only those above it):

* :mod:`.config`: :class:`FitConfig`, the options, defined once (API, CLI, checkpoint);
* :mod:`mirrorenv.forms` (below this package): the forms as objects;
* :mod:`.metrics`: PSNR, relative RMSE, clipped metrics, common-domain comparison;
* :mod:`.references`: reading references, weights, camera response;
* :mod:`.scene`: the fitting scene, the integrator, the IOR parameter;
* :mod:`.transport`: :class:`Transport` (render / cached delta chains, chosen by the
  integrator's ``escape_chains`` capability);
* :mod:`.losses`: image losses and tone maps;
* :mod:`.optimize`: the loop, Adam with explicit state, callbacks;
* :mod:`.problem`: :class:`FitProblem` (validation, one iteration, footprints);
* :mod:`.checkpoint`, :mod:`.result`: checkpoints, :class:`FitResult` and outputs;
* :mod:`.relight`: what users light with: a map's energy (total, brightest 0.1%) and
  a diffuse probe under it.

Reproducible: the same inputs and seed give the same bits (gradient sums in lane
order, :func:`.problem.ordered`), the fitted IOR included.

Example::

    from mirrorenv.fitting import FitConfig, fit_environment
    res = fit_environment("scene.xml", ["v0.exr", "v1.exr"], form="cube", resolution=16)
    res.save("env.exr")              # RGBA cross, A = observed
    res.save_loss_plot("loss.png")
"""

from __future__ import annotations

from .. import forms
from ..runtime.errors import MirrorenvError
from . import relight
from .checkpoint import Checkpointer, load_checkpoint, save_checkpoint
from .config import FitConfig
from .fit import fit_environment, run
from .metrics import (clipped_metrics, compare_maps, evaluate_environment,
                      latlong_directions, psnr, relative_rmse)
from .optimize import (Adam, FitState, MemoryProbe, ProgressBar, Validation,
                       optimize)
from .problem import FitProblem
from .relight import compare_energy, map_energy, probe_image, relight_compare
from .result import FitResult, plot_losses, rerender_error
from .scene import ENV_ID, build_fit_scene
from .transport import CachedTransport, ChainCache, RenderTransport, Transport

__all__ = ["FitConfig", "FitProblem", "FitResult", "fit_environment", "run", "forms",
           "psnr", "relative_rmse", "clipped_metrics", "compare_maps",
           "evaluate_environment", "latlong_directions", "rerender_error",
           "build_fit_scene", "Transport", "RenderTransport", "CachedTransport",
           "ChainCache", "ENV_ID", "MirrorenvError", "relight", "map_energy",
           "compare_energy", "probe_image", "relight_compare"]
