"""A validated fitting problem (:class:`FitProblem`): the scene with the map to fit,
references and weights, the transport, the coarse-to-fine levels; and one iteration
(:meth:`FitProblem.step`). Everything is checked in the constructor, before the first
render; nothing is written."""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

import numpy as np

from .. import forms
from ..forms.mapping import gather_taps
from ..rendering.renderer import load_scene
from ..runtime.errors import MirrorenvError
from . import losses
from .config import FitConfig
from .metrics import psnr, relative_rmse
from .optimize import FitState
from .references import load_references
from .scene import ENV_ID, build_fit_scene, find_eta, resolve_integrator
from .transport import CachedTransport, RenderTransport, choose

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Share of the iterations spent at each coarser level (level l of L starts at
#: ``LEVEL_SHARE * l / (L - 1)`` of the iterations); the finest level gets the rest.
LEVEL_SHARE = 0.35
#: A texel of the implied map brighter than this times the median belongs to the sun
#: component (:meth:`FitProblem.set_sun`).
SUN_CONTRAST = 100.0
#: A connected part of those texels whose ring (the adjacent texels outside it) has a
#: median below this times the median is not sun (:meth:`FitProblem.set_sun`).
SUN_RING = 0.1
#: ... unless its peak is over this times the median: beyond the log map's reach
#: (~e^6 = 400 times its start, the references' mean, a few times the median).
SUN_REACH = 1000.0
#: A part of the sun component whose peak is at least this times its ring's median is
#: read at its texel (:meth:`FitProblem.lookup_parts`): a bilinear tent puts 1/8 of a
#: texel's value into the mean of each adjacent texel (1-D: the integral of
#: ``1 - |x|`` over ``[1/2, 1]``), from here on more than the ring's own light, which
#: the log map would darken to make up for it. Implied maps (cube 32): ``sunrise``'s
#: sun hundreds of times its ring, ``sunset``'s (held-out problem) 8.1x;
#: ``courtyard``'s bright sky (teapot) at most 4.6x.
SUN_POINT = 8.0
#: Smallest step of the IOR line search on log(IOR - 1) (about 2e-5 in the IOR at 1.5).
ETA_STEP_MIN = 4e-5
#: Sample sets (``mask_spp`` each) of :meth:`FitProblem.energy_scale`'s renders,
#: averaged before the per-pixel ratios (whose mean a noisy denominator would bias up).
#: The sun's light is in a few pixels: at 4 sets the map's energy over the fit's
#: seeds 0-2 (sunrise, cube 32) was 0.978 / 1.037 / 1.055 of the truth's (its
#: brightest 0.1% 0.973 / 1.066 / 1.097), at 16 sets 0.999 / 1.013 / 1.015 (1.011 /
#: 1.024 / 1.027). Both maps of a set share its chains (one walk).
ENERGY_SCALE_SEEDS = 16
#: EM iterations of :meth:`FitProblem.energy_scale` (a scalar per channel: converged to
#: float precision within a few tens).
ENERGY_SCALE_EM = 50
#: Samples per pixel of the held-out validation renders (at least the fit's).
VALIDATION_SPP = 16


@contextlib.contextmanager
def ordered():
    """Run the enclosed kernels on one thread. Where the fit's gradients are summed
    with float atomics (the adjoint of the texel gathers is a scatter-add, the IOR's is
    a reduction over every lane, the film splat adds samples into pixels), the order of
    the additions depends on thread scheduling, and float addition is not associative:
    the last bits differ from run to run, and a fitted IOR, where the path depends
    chaotically on the parameters, then drifts to different values. One thread adds in
    lane order (pixel-major samples), which makes the sums reproducible bit for bit.

    Re-entrant: inside an ordered block (:func:`mirrorenv.fitting.fit.run` wraps the
    whole fit in one) it changes nothing. Shrinking Dr.Jit's pool joins its threads,
    and nanothread's ``pool_set_size`` was seen to hang in that join (a notebook's fit
    under load, after some hundred shrinks): a fit shrinks it once."""
    import drjit as dr
    n = dr.thread_count()
    dr.sync_thread()
    if n != 1:
        dr.set_thread_count(1)
    try:
        yield
        dr.sync_thread()
    finally:
        if n != 1:
            dr.set_thread_count(n)


def _check_checkpoint_path(path) -> "os.PathLike":
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise MirrorenvError(f"checkpoint '{path}': must be a .npz file")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise MirrorenvError(f"checkpoint '{path}': folder '{folder}' does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise MirrorenvError(f"checkpoint '{path}': folder '{folder}' is not writable")
    if path.is_dir():
        raise MirrorenvError(f"checkpoint '{path}': is a folder")
    return path


def blob_labels(mask, pairs) -> np.ndarray:
    """Connected parts of ``mask`` (``grid``, bool) through the adjacent pairs
    ``pairs`` (``(E, 2)`` flat indices, :meth:`Form.neighbours`): per texel the
    smallest flat index of its part, -1 outside ``mask``. Flat ``int64``."""
    m = np.asarray(mask, bool).ravel()
    lab = np.where(m, np.arange(m.size), -1).astype(np.int64)
    pairs = np.asarray(pairs, np.int64)
    pairs = pairs[m[pairs[:, 0]] & m[pairs[:, 1]]]
    while len(pairs):
        low = np.minimum(lab[pairs[:, 0]], lab[pairs[:, 1]])
        old = lab.copy()
        np.minimum.at(lab, pairs[:, 0], low)
        np.minimum.at(lab, pairs[:, 1], low)
        if np.array_equal(old, lab):
            break
    return lab


def ring_medians(values, labels, pairs) -> dict:
    """Per part of :func:`blob_labels`, the median of ``values`` (``grid``) over its
    ring: the texels adjacent to the part and outside it. ``{label: median}``."""
    v = np.asarray(values, np.float64).ravel()
    pairs = np.asarray(pairs, np.int64)
    out = {}
    for p2 in (pairs, pairs[:, ::-1]):
        a, b = p2[:, 0], p2[:, 1]
        sel = (labels[a] >= 0) & (labels[b] != labels[a])
        for lab, u in zip(labels[a][sel], b[sel]):
            out.setdefault(int(lab), set()).add(int(u))
    return {k: float(np.median(v[list(u)])) for k, u in out.items()}


def _joined(E, S):
    """The map ``E`` plus the sun component ``S`` (``mi.TensorXf`` each, ``S`` ``None``
    without one): :meth:`FitProblem.texels` from :meth:`FitProblem.texel_parts`."""
    import mitsuba as mi
    return E if S is None else mi.TensorXf(E.array + S.array, E.shape)


class FitProblem:
    """Arguments: ``scene`` (XML path or string, dict, ``mi.Scene``), ``references``
    (K images or paths, one per sensor), ``config`` (:class:`FitConfig`), optional
    ``masks`` (K weight images), ``val_references`` (V images of held-out views: the
    scene then has K + V sensors, the held-out ones last; they are rendered without
    exposure or white-balance gains, so give them at the scale of view 0), ``init``
    (initial texels), ``defines``, ``variant``."""

    def __init__(self, scene, references, config: FitConfig, *, masks=None,
                 val_references=None, init=None, defines=None, variant=None):
        import mitsuba as mi
        cfg = self.config = config
        self.form = forms.get(cfg.form, cfg.resolution)
        self.checkpoint = _check_checkpoint_path(cfg.checkpoint) if cfg.checkpoint else None
        if cfg.resume and not self.checkpoint.is_file():
            raise MirrorenvError(f"checkpoint '{self.checkpoint}': file not found (cannot resume)")

        base = load_scene(scene, defines, variant)
        if not mi.is_rgb:
            # (mono films develop one channel and spectral envmaps want 4-channel data:
            # the RGB references and texels would need converting first)
            raise MirrorenvError(f"variant: fitting needs an RGB variant (llvm_ad_rgb, "
                                 f"cuda_ad_rgb), not {mi.variant()}")
        sensors = base.sensors()
        if not sensors:
            raise MirrorenvError("scene: has no sensor (one sensor per reference view)")
        refs = [references] if isinstance(references, (str, os.PathLike, np.ndarray)) \
            else list(references)
        vals = [] if val_references is None else (
            [val_references] if isinstance(val_references, (str, os.PathLike, np.ndarray))
            else list(val_references))
        if vals and len(refs) + len(vals) != len(sensors):
            raise MirrorenvError(f"val_refs: got {len(vals)} held-out image(s) and "
                                 f"{len(refs)} reference(s) but the scene has {len(sensors)} "
                                 "sensor(s); the held-out views are the sensors after the "
                                 "references'")
        K = len(refs) if vals else len(sensors)
        self.views = list(range(K))
        self.val_views = list(range(K, K + len(vals)))
        self.references, self.weights = load_references(
            refs, sensors[:K], masks=masks, response=cfg.response, gamma=cfg.gamma)
        self.val_refs, self.val_weights = (load_references(
            vals, sensors[K:], response=cfg.response, gamma=cfg.gamma, param="val_refs")
            if vals else ([], []))
        if cfg.exposure is not None and len(cfg.exposure) != K:
            raise MirrorenvError(f"exposure: got {len(cfg.exposure)} value(s) for {K} "
                                 "reference view(s)")
        self.exposure = np.ones(K) if cfg.exposure is None else np.asarray(cfg.exposure)
        self.norm = losses.normalizer(cfg.loss, cfg.tonemap, self.references, self.weights)
        if self.norm <= 0:
            raise MirrorenvError("references: all images are black; nothing to fit")

        # Initial texels: a constant, the references' mean per channel over the
        # weighted pixels, divided by the given exposures.
        grid = self.form.grid
        self.init_given = init is not None
        if init is None:
            mean = np.mean([(r * w[..., None]).reshape(-1, 3).sum(0) / max(w.sum(), 1e-9) / e
                            for r, w, e in zip(self.references, self.weights, self.exposure)], 0)
            init = np.broadcast_to(np.maximum(mean, 1e-3 * max(mean.max(), 1e-6)), grid + (3,))
        init = np.asarray(init, np.float32)
        if init.ndim == 0:
            init = np.full(grid + (3,), float(init), np.float32)
        if init.shape != grid + (3,) or not np.all(np.isfinite(init)) or np.any(init <= 0):
            raise MirrorenvError(f"init: expected positive finite texels of shape {grid + (3,)}, "
                                 f"got {init.shape}")
        self.init = np.ascontiguousarray(init)
        self.footprint_views = None
        self.set_sun(np.zeros_like(self.init))

        self.scene = build_fit_scene(base, self.form.emitter_dict(self.init))
        self.integrator, self.integrator_name = resolve_integrator(cfg.integrator, base)
        self.params = mi.traverse(self.scene)
        self.key = ENV_ID + ".data"
        if self.key not in self.params:
            raise MirrorenvError(f"form '{cfg.form}': the scene has no parameter '{self.key}'")
        self.eta_key = find_eta(self.params, cfg.ior_key) if cfg.fit_ior is not None else None
        self.params.keep([k for k in (self.key, self.eta_key) if k is not None])
        self.transport_name, _ = choose(
            cfg.transport, self.integrator, fit_ior=self.eta_key is not None,
            other_emitters=any(not e.is_environment() for e in base.emitters()))
        self.transport = self._make_transport(self.transport_name, cfg.spp)
        self._levels()
        self.ref_arrays = [mi.Float(losses.tonemap_np(r, cfg.tonemap).astype(np.float32).ravel())
                           for r in self.references]
        self.weight_arrays = [mi.Float(np.repeat(w[..., None], 3, -1).ravel()) for w in self.weights]
        self.linear_arrays = (self.ref_arrays if cfg.tonemap == "none" else
                              [mi.Float(r.astype(np.float32).ravel()) for r in self.references])
        self.energy_norm = losses.normalizer("idiv", "none", self.references, self.weights)
        # idiv's floor: 1e-3 of the references' mean (a black pixel costs I, not log 0)
        self.idiv_eps = 1e-3 * max(self.energy_norm / max(
            3 * sum(float(w.sum()) for w in self.weights), 1e-30), 1e-12)
        self.channel = [mi.UInt32((np.arange(r.size) % 3).astype(np.uint32)) for r in self.references]

    # ----------------------------------------------------------------------------------
    def _make_transport(self, name, spp):
        if name == "cached":
            return CachedTransport(self.scene, self.form, self.integrator, spp,
                                   self.config.resample_every)
        return RenderTransport(self.scene, self.params, self.key, self.eta_key, self.form,
                               self.integrator, spp)

    def _resample(self, transport, views, seeds):
        # auto: a non-delta surface found while walking the chains -> render instead
        # (returns the transport to use for these views)
        try:
            transport.resample(views, seeds)
            return transport
        except MirrorenvError:
            if self.config.transport == "cached":
                raise
            self.transport_name = "render"
            self.transport = self._make_transport("render", self.config.spp)
            return self._make_transport("render", transport.spp)

    def _levels(self):
        """Coarse-to-fine: level ``l`` fits the latent at resolution
        ``resolution / 2^(L-1-l)`` (at least the form's minimum); the texels are the
        exponential of its bilinear upsampling to the full grid (the form's own lookup
        at the full grid's texel centres), so gradients reach the coarse latent."""
        import mitsuba as mi
        cfg = self.config
        L = cfg.coarse_to_fine
        self.level_forms = []
        for l in range(L):
            r = max(1, int(math.ceil(cfg.resolution / 2 ** (L - 1 - l))))
            while True:      # the form's own minimum resolution
                try:
                    f = forms.get(cfg.form, r)
                    break
                except MirrorenvError:
                    r += 1
            if not self.level_forms or f.resolution > self.level_forms[-1].resolution:
                self.level_forms.append(f)
        res = [f.resolution for f in self.level_forms]
        n = len(res)
        self.level_start = [0] + [int(round(cfg.iterations * LEVEL_SHARE * l / (n - 1)))
                                  for l in range(1, n)] if n > 1 else [0]
        self.upsample = []
        d = self.form.directions().reshape(-1, 3).astype(np.float32)
        dv = mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
        for f in self.level_forms:
            self.upsample.append(None if f.grid == self.form.grid else f.lookup_taps(dv))

    def level_of(self, it: int) -> int:
        return max(l for l, s in enumerate(self.level_start) if it >= s)

    def texels(self, latent, level, sun=None):
        """``mi.TensorXf`` texels (``grid + (3,)``): the exponential of the level's flat
        latent, bilinearly upsampled to the full grid, plus the sun component
        ``S exp(s)`` (:meth:`set_sun`; ``sun`` the flat log scales ``s``, one RGB triple
        per sun texel and a last, unused one)."""
        return _joined(*self.texel_parts(latent, level, sun))

    def texel_parts(self, latent, level, sun=None):
        """``(map, sun)``: the two terms of :meth:`texels` as ``mi.TensorXf`` (``sun``
        ``None`` without a sun component)."""
        import drjit as dr
        import mitsuba as mi
        if self.upsample[level] is None:
            E = dr.exp(latent)
        else:
            E = dr.ravel(dr.exp(gather_taps(mi.Color3f, latent, self.upsample[level])))
        S = None
        if sun is not None and self.sun_count:
            S = mi.TensorXf(self.sun_array * dr.exp(dr.gather(mi.Float, sun, self.sun_index)),
                            self.form.grid + (3,))
        return mi.TensorXf(E, self.form.grid + (3,)), S

    def lookup_parts(self, E, S):
        """``(map, sun)`` as the transport reads them from :meth:`texel_parts`' two
        (``mi.TensorXf``, or numpy ``grid + (3,)``; either ``None``): the sun's texels
        in :attr:`sun_point` (suns smaller than a texel, :meth:`set_sun`) in ``sun``,
        read at their texel (``Transport.sun_lookup``), the others added to the map,
        read bilinearly (``None`` where a part is empty)."""
        import mitsuba as mi
        if S is None or self.sun_point_count == self.sun_count:
            return E, S
        if isinstance(S, np.ndarray):
            m = self.sun_point[..., None]
            bil = np.where(m, 0.0, S).astype(np.float32)
            E = bil if E is None else E + bil
            return E, (np.where(m, S, 0.0).astype(np.float32) if self.sun_point_count else None)
        m = self._point_weights
        bil = S.array * (1.0 - m)
        E = mi.TensorXf(bil if E is None else E.array + bil, S.shape)
        return E, (mi.TensorXf(S.array * m, S.shape) if self.sun_point_count else None)

    def sun_lookup(self) -> str:
        """How the fit read its sun component: ``"nearest"``, ``"bilinear"``, or
        ``"nearest for N of M texels"`` (:meth:`lookup_parts`); ``""`` without one."""
        if not self.sun_count:
            return ""
        how = self.transport.sun_lookup
        if how == "bilinear" or self.sun_point_count == 0:
            return "bilinear"
        if self.sun_point_count == self.sun_count:
            return how
        return f"{how} for {self.sun_point_count} of {self.sun_count} texels, bilinear the rest"

    def set_sun(self, implied) -> None:
        """The sun component from the map the references imply (:meth:`implied_map`,
        ``grid + (3,)``): its texels brighter than :data:`SUN_CONTRAST` times the median
        of the observed ones (a log-texel step moves by about the learning rate, and
        from the mean over 300 decaying steps a texel climbs at most ~e^6 = 400x: such
        texels would stay far too dim), but for the connected parts of them whose ring
        (the texels adjacent to a part, outside it) has a median below
        :data:`SUN_RING` times that median and whose peak is within the log map's
        reach (below :data:`SUN_REACH` times it). Why: where a flat mirror magnifies detail
        finer than a texel (a bright spot of a few source pixels), EM explains its
        pixels with one texel and takes the light of the neighbours; such a texel in
        the component (no prior, its own scale) stays bright while the log map's
        neighbours compensate (sunrise, cube 32: a texel at 600x the median, truth
        9x, neighbours implied at 0.02x; it ended at 6.5x the truth and carried a
        fifth of the clipped squared error; in the log map it ends at the truth's
        1.39). A sun's ring is its halo or sky (8-16x the median in the bench's
        problems, 45-80x in courtyard's sky), but for a sun smaller than a texel
        (test_fit test21: one texel of 2e4 at cube 8), whose bilinear lookup spreads it
        over pixels that the references hold at the sky's level, so that EM empties
        its ring too: beyond the log map's reach it stays. ``S`` holds their implied values (0
        elsewhere); the fit scales each by ``exp(s_t)`` (``s`` starts at 0) beside the
        log map, which keeps its constant start, levels and prior. The cached transport
        reads ``S`` at the texel containing each direction (``Transport.sun_lookup``,
        :func:`.transport.nearest_tap`): the truth's sun texel is a box over a sun
        smaller than it, and bilinear taps spread its light over the ring, which the
        log map then darkened (sunrise, cube 32, seeds 1 and 2: half of the clipped
        squared error; clipped PSNR 34.2 / 34.2 -> 37.6 / 36.9 dB)."""
        import mitsuba as mi
        implied = np.asarray(implied, np.float32).reshape(self.form.grid + (3,))
        self.implied = np.ascontiguousarray(implied)
        lum = implied.mean(-1)
        seen = self.footprint_views.sum(0) >= self.config.observed_min if \
            getattr(self, "footprint_views", None) is not None else np.ones(lum.shape, bool)
        seen &= self.form.valid()
        med = float(np.median(lum[seen])) if seen.any() else 0.0
        sun = seen & (lum > SUN_CONTRAST * med) if self.config.init_iterations > 0 \
            else np.zeros(lum.shape, bool)
        point = np.zeros(lum.shape, bool)
        if sun.any():
            # (a part whose ring EM emptied, within the log map's reach, is detail
            # finer than a texel, not a sun)
            pairs = self.form.neighbours()
            lab = blob_labels(sun, pairs)
            flat = lum.ravel()
            rings = ring_medians(lum, lab, pairs)
            peaks = {int(k): flat[lab == k].max() for k in np.unique(lab[lab >= 0])}
            drop = [k for k, r in rings.items()
                    if r < SUN_RING * med and peaks[k] < SUN_REACH * med]
            sun &= ~np.isin(lab, drop).reshape(sun.shape)
            far = [k for k, peak in peaks.items() if peak >= SUN_POINT * rings.get(k, 0.0)]
            point = sun & np.isin(lab, far).reshape(sun.shape)
        self.sun_mask = sun
        # A part at least SUN_POINT times its ring is light concentrated within its
        # texels (a sun's disk, 0.53 degrees, against a texel's 2.8 at cube 32): read at
        # its texel by a transport that can (Transport.sun_lookup); the others (bright
        # sky, as bright as its surroundings) bilinearly, as the map.
        self.sun_point = point
        self.sun_point_count = int(point.sum())
        self._point_weights = mi.Float(np.repeat(point.astype(np.float32).ravel(), 3))
        self.sun_count = int(sun.sum())
        S = np.where(sun[..., None], implied, 0.0).astype(np.float32)
        self.sun = S
        # The log map's constant start: the references' mean (the default init) holds
        # the sun's light too, which the component now carries: the implied map's mean
        # over the other observed texels instead (solid-angle weights).
        self.log_init = self.init
        rest = seen & ~sun
        if self.sun_count and not self.init_given and rest.any():
            om = self.form.solid_angles() * rest
            mean = (implied * om[..., None]).reshape(-1, 3).sum(0) / om.sum()
            mean = np.maximum(mean, 1e-3 * max(float(mean.max()), 1e-6))
            self.log_init = np.ascontiguousarray(np.broadcast_to(mean, implied.shape),
                                                 dtype=np.float32)
        idx = np.full(sun.shape, self.sun_count, np.int64)
        idx[sun] = np.arange(self.sun_count)
        self.sun_array = mi.Float(S.ravel())
        self.sun_index = mi.UInt32((idx[..., None] * 3 + np.arange(3)).ravel().astype(np.uint32))

    def implied_map(self, iterations: int | None = None) -> np.ndarray:
        """The map the references imply, ``grid + (3,)`` float32: ``iterations``
        (default ``config.init_iterations``) of the EM algorithm for a linear model with
        positive unknowns (Richardson 1972, Lucy 1974; Shepp & Vardi 1982's MLEM) from
        the initial texels. The renders are linear in the texels, ``I_k = g_k J_k E``
        (``J_k`` the view's transport, ``g_k`` its given exposure), so with weights
        ``w`` and references ``R``

            E_t <- E_t sum_k (J_k^T (w R_k / I_k))_t / sum_k g_k (J_k^T w)_t,

        each ``J^T`` one backward pass. The update is multiplicative and has no step
        size: a texel seen by a sun pixel 10^4 times too dim is multiplied by about
        that in one iteration (a log-texel gradient step moves by about the learning
        rate), and it keeps the image energy (sum_t (J^T w)_t E_t = sum w R after each
        update). Unobserved texels (``J^T w = 0``) keep their initial value. Fixed
        samples (``mask_spp`` per pixel, one seed) throughout; stopping after a few
        iterations regularizes (EM sharpens noise last)."""
        import drjit as dr
        import mitsuba as mi
        n = self.config.init_iterations if iterations is None else iterations
        E = self.init.astype(np.float64).copy()
        if n == 0:
            return self.init.copy()
        tr = self._make_transport(self.transport_name, self.config.mask_samples)
        seeds = self.seeds(10**6 + 2, self.views)
        if self.transport_name == "cached":
            tr = self._resample(tr, self.views, seeds)
        eta = dr.opaque(mi.Float, self.config.fit_ior) if self.eta_key is not None else None
        w3 = [np.repeat(w[..., None], 3, -1).astype(np.float64) for w in self.weights]

        def adjoint(texels, weight_of):
            """sum_k J_k^T c_k with c_k = weight_of(k, I_k) (and the images)."""
            total = np.zeros(self.form.grid + (3,))
            for k, s in zip(self.views, seeds):
                t = mi.TensorXf(np.asarray(texels, np.float32))
                dr.enable_grad(t)
                with ordered():
                    img = tr.images(t, eta, [k], [s])[0]
                    c = weight_of(k, np.array(dr.detach(img), np.float64)[..., :3])
                    dr.backward(dr.sum(img.array * mi.Float(c.astype(np.float32).ravel())),
                                flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
                    total += np.array(dr.grad(t), np.float64).reshape(total.shape)
                dr.disable_grad(t)
            return total

        den = adjoint(E, lambda k, I: self.exposure[k] * w3[k])
        seen = den > 1e-12 * max(den.max(), 1e-30)
        for _ in range(n):
            def ratio(k, I):
                model = self.exposure[k] * I
                return np.where(model > 0, w3[k] * self.references[k] / np.maximum(model, 1e-30),
                                0.0) * self.exposure[k]
            num = adjoint(E, ratio)
            E = np.where(seen, E * num / np.where(seen, den, 1.0), E)
            # (a texel whose pixels are all black would reach 0: keep it positive)
            E = np.maximum(E, 1e-6 * max(float(E.max()), 1e-30))
        return E.astype(np.float32)

    def upsample_latent(self, latent, level):
        """The latent of ``level + 1`` that renders as ``latent`` of ``level`` does (up to
        the interpolation): the coarse map looked up at the finer texel centres."""
        import mitsuba as mi
        fine = self.level_forms[level + 1]
        d = fine.directions().reshape(-1, 3).astype(np.float32)
        taps = self.level_forms[level].lookup_taps(mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))
        return _ravel(gather_taps(mi.Color3f, latent, taps))

    # ----------------------------------------------------------------------------------
    def seeds(self, it: int, views) -> list:
        # Distinct primal and gradient seeds, deterministic in (seed, iteration, view),
        # so that a resumed run renders what an uninterrupted one would.
        K = len(self.views) + len(self.val_views)
        out = []
        for v in views:
            base = ((self.config.seed * 1_000_003 + it) * K + v) * 2
            out.append((base & 0x7FFFFFFF, (base + 1) & 0x7FFFFFFF))
        return out

    def lr(self, it: int) -> float:
        """Exponential decay from ``lr`` to ``lr_final`` over the iterations."""
        c = self.config
        if c.lr_final == c.lr or c.iterations <= 1:
            return c.lr
        return c.lr * (c.lr_final / c.lr) ** (it / (c.iterations - 1))

    def initial_state(self) -> FitState:
        """The parameters at iteration 0 (the sun component must be installed first,
        :meth:`set_sun`)."""
        import mitsuba as mi
        K = len(self.views)
        init = self.log_init
        z0 = np.log(init) if len(self.level_forms) == 1 else np.log(
            np.broadcast_to(init.reshape(-1, 3).mean(0), self.level_forms[0].grid + (3,)))
        params = {"latent": mi.Float(np.asarray(z0, np.float32).ravel())}
        if self.sun_count:
            params["sun"] = mi.Float(np.zeros(3 * (self.sun_count + 1), np.float32))
        if self.eta_key is not None:
            params["eta"] = mi.Float(math.log(self.config.fit_ior - 1.0))
        if self.config.fit_exposure and K > 1:
            params["exposure"] = mi.Float(np.zeros(K - 1, np.float32))
        if self.config.white_balance and K > 1:
            params["white_balance"] = mi.Float(np.zeros(3 * (K - 1), np.float32))
        st = FitState(params)
        if self.eta_key is not None:
            st.eta = self.config.fit_ior
        return st

    def step(self, it: int, state: FitState):
        """One iteration: returns ``(data term, total loss)`` as floats."""
        import drjit as dr
        import mitsuba as mi
        cfg = self.config
        level = self.level_of(it)
        if level != state.level:
            for l in range(state.level, level):
                state.params["latent"] = self.upsample_latent(state.params["latent"], l)
            state.adam.reset("latent")             # fresh moments at a new level
            state.level = level
        period = self.sample_period(it)
        if self.transport_name == "cached" and (
                it % period == 0 or not self.transport.caches):
            t0 = it - it % period
            self._resample(self.transport, self.views, self.seeds(t0, self.views))
        p = {k: mi.Float(v) for k, v in state.params.items()}
        for k, v in p.items():
            if k != "eta":                 # (the IOR has its own rule: eta_search)
                dr.enable_grad(v)
        E, S = self.texel_parts(p["latent"], level, p.get("sun"))
        texels = _joined(E, S)
        eta = 1.0 + dr.exp(p["eta"]) if "eta" in p else None       # IOR > 1
        seeds = self.seeds(it, self.views)
        with ordered():
            # (rendering included: the film splat adds samples into pixels atomically)
            # (the sun component as the transport reads it: Transport.sun_lookup)
            bil, pt = self.lookup_parts(E, S)
            imgs = self.transport.images(bil, eta, self.views, seeds, sun=pt)
            if S is None or cfg.energy_weight == 0 or self.transport_name != "cached":
                image, energy = self.data_terms(imgs, p)
            else:
                # The energy term fits the sun alone (the renders are linear in the
                # texels; the same samples for both): on every texel it is ruled by the
                # sun's few pixels and lifts the sky around the sun (clipped PSNR 27.3 dB
                # at cube 32, sunrise, 34.3 on the sun alone). Cached transport only:
                # mi.render's backward pass renders the scene as it is then, so two
                # renders of the rendered transport would share the second one's texels.
                image, _ = self.data_terms(imgs, p, energy=False)
                bil, pt = self.lookup_parts(None, S)
                i_sun = self.transport.images(bil, eta, self.views, seeds, sun=pt)
                _, energy = self.data_terms([mi.TensorXf(dr.detach(a.array - b.array) + b.array,
                                                         a.shape) for a, b in zip(imgs, i_sun)],
                                            p, image=False)
            data = self._weighted(image, energy)
            total = data + cfg.smoothness * self.prior(p["latent"], level) \
                if cfg.smoothness > 0 else data
            dr.backward(total)
            grads = {k: dr.grad(v) for k, v in p.items()}
            dr.eval(grads)
        l_data, l_total = float(data[0]), float(total[0])
        if not math.isfinite(l_total):
            raise MirrorenvError(f"fit: the loss became {l_total} at iteration {it} (lower lr?)")
        if "eta" in p:
            # (opaque: a literal IOR would be baked into the kernels, one compile per value)
            state.params["eta"] = dr.opaque(mi.Float, self.eta_search(
                state, dr.detach(texels), p, seeds))
        lrs = {"latent": self.lr(it), "sun": self.lr(it), "exposure": self.lr(it),
               "white_balance": self.lr(it)}
        new = {k: state.adam.step(k, dr.detach(p[k]), grads[k], lrs[k]) for k in p
               if k != "eta"}
        state.params.update(new)
        if "eta" in state.params:
            state.eta = 1.0 + math.exp(float(state.params["eta"][0]))
        self.accumulate(it, state)
        return l_data, l_total

    def sample_period(self, it: int) -> int:
        """Iterations between new sample sets at iteration ``it``: ``resample_every``,
        ``average_resample_every`` from :meth:`average_start` on. Why: the result is
        the mean of the window's iterates, and iterates that share a sample set share
        its error (Adam fits each set for the iterations it lasts), so the mean
        averages the window's sample sets, not its iterates. At 4 spp, cube 32,
        sunrise (``bench/bench_fit.py``): median texel error 3.22% with 15 sets in
        the window, 3.02% / 2.95% / 2.96% with 50 / 75 / 150; twice the spp per set
        gives no gain, half of it with twice the sets 3.38%. A new set (the chains'
        walk) costs about four iterations of the cached transport."""
        cfg = self.config
        if it >= self.average_start():
            return cfg.average_resample_every
        return cfg.resample_every

    def average_start(self) -> int:
        """First iteration whose iterate enters the result's average
        (``config.average`` of the iterations at the end, within the finest level)."""
        cfg = self.config
        k = int(round(cfg.average * cfg.iterations))
        return max(cfg.iterations - k, self.level_start[-1]) if k > 0 else cfg.iterations

    def accumulate(self, it: int, state: FitState) -> None:
        """Add iteration ``it``'s updated parameters (all but the IOR, whose line search
        converges on its own) to ``state.average`` from :meth:`average_start` on.
        Why (Polyak & Juditsky 1992; Ruppert 1988): at 4 spp and new samples every
        ``resample_every`` iterations, each iterate carries the noise of its last few
        sample sets (log texels: a spread of 0.02 between 10-iteration blocks at the
        end of the schedule, cube 32, sunrise); the mean of the last half of the
        iterates averages over 15 sample sets (median texel error 4.1% -> 3.2%,
        ``bench/bench_fit.py``), over 75 with new samples every
        ``average_resample_every`` iterations in the window (:meth:`sample_period`:
        2.95%). Uniform weights, in the parameters' own (log) space."""
        start = self.average_start()
        if it < start:
            return
        import drjit as dr
        if it == start:         # (a run resumed with more iterations: its window moved)
            state.average, state.average_count = {}, 0
        for k, v in state.params.items():
            if k != "eta":
                state.average[k] = v if k not in state.average else state.average[k] + v
        dr.eval(state.average)
        state.average_count += 1

    def data_term(self, imgs, p):
        """The data term (``mi.Float`` of width 1) of the views' images ``imgs`` with the
        gains of parameters ``p``: ``--loss`` plus ``energy_weight`` times the
        I-divergence (``idiv``, :mod:`.losses`) on linear values, each over its
        reference-only normalizer (:meth:`data_terms`)."""
        return self._weighted(*self.data_terms(imgs, p))

    def _weighted(self, image, energy):
        """The data term from :meth:`data_terms`' two: ``image + energy_weight energy``."""
        w = self.config.energy_weight
        return image + w * energy if w > 0 else image

    def data_terms(self, imgs, p, image=True, energy=True):
        """``(image, energy)``: the ``--loss`` term and the I-divergence term of the data
        term (each ``mi.Float`` of width 1 over its normalizer; 0 where not asked for,
        energy also where ``energy_weight`` is 0)."""
        import mitsuba as mi
        cfg = self.config
        want_image, want_energy = image, energy and cfg.energy_weight > 0
        data, energy = mi.Float(0.0), mi.Float(0.0)
        for k, img in zip(self.views, imgs):
            if img.shape[-1] != 3:
                raise MirrorenvError(f"sensor {k}: its film develops {img.shape[-1]} "
                                     "channels; the fit needs RGB")
            img = img.array * self._gain(p, k)
            if want_image:
                data = data + losses.numerator(cfg.loss, cfg.tonemap, img, self.ref_arrays[k],
                                               self.weight_arrays[k])
            if want_energy:
                energy = energy + losses.numerator("idiv", "none", img, self.linear_arrays[k],
                                                   self.weight_arrays[k], self.idiv_eps)
        return data / self.norm, energy / self.energy_norm

    def eta_search(self, state, texels, p, seeds) -> float:
        """One step of the IOR's own rule, on ``x = log(IOR - 1)``: a three-point line
        search with common random numbers. The image term (``--loss``, without the
        energy term: :meth:`data_terms`) is evaluated at ``x - s``, ``x`` and ``x + s``
        (``s`` the current step, ``state.eta_step``) with the iteration's map and the
        same samples, ``ior_spp`` per pixel (the iteration's seeds); the step goes
        to the minimum of the parabola through the three values (clipped to
        ``[-2 s, 2 s]``; to the lower end where the parabola opens downwards), and ``s``
        becomes twice the step taken, at least ``s / 2`` and at most ``4 s``.

        Why not the AD gradient: on a detailed HDRI the loss is a kinky function of the
        IOR (bilinear lookups of a high-contrast map through the glass), and the
        per-iteration gradient at a few samples per pixel changes sign from seed to
        seed, so Adam's steps (about the learning rate each, in either direction)
        crawl. Differences of the loss at the same samples cancel most of the Monte
        Carlo noise, and over a step ``s`` they average the kinks: the secant of the
        loss, not its local slope (``bench/bench_fit.py`` measures both spreads).
        Why the image term alone: the IOR moves where pixels look, which every pixel's
        log ratio tells; the energy term weighs pixels by their light, so the few that
        see the sun through the glass, each a few noisy samples at ``spp``, decide its
        derivative (measured at cube 16, 4 spp, over 8 seeds: relative spread 0.155 of
        the data term's secant, 0.043 of the image term's). The energy term is there
        for the map's sun (:meth:`set_sun`). Why twice the fit's samples: the secant's
        spread at cube 32, 16 seeds, was 0.078 at 4 spp and 0.044 at 8. Costs three
        primal renders per iteration. Returns the new ``x``."""
        import drjit as dr
        import mitsuba as mi
        x = float(p["eta"][0])
        s = state.eta_step if state.eta_step is not None else self.config.ior_lr
        if getattr(self, "_ior_transport", None) is None:
            self._ior_transport = self._make_transport(self.transport_name,
                                                       self.config.ior_samples)
        with dr.suspend_grad(), ordered():
            pd = {k: dr.detach(v) for k, v in p.items()}
            lo, l0, hi = (float(self.data_terms(self._ior_transport.images(
                texels, dr.opaque(mi.Float, 1.0 + math.exp(x + d)), self.views, seeds), pd,
                energy=False)[0][0]) for d in (-s, 0.0, s))
        curv = lo - 2.0 * l0 + hi
        if curv > 0:
            step = float(np.clip(0.5 * s * (lo - hi) / curv, -2 * s, 2 * s))
        else:
            step = s if hi < lo else -s
        if not math.isfinite(step):
            step = 0.0
        state.eta_step = float(np.clip(2.0 * abs(step), 0.5 * s, 4.0 * s))
        state.eta_step = max(state.eta_step, ETA_STEP_MIN)
        return x + step

    def _gain(self, p, k):
        """Exposure (given x fitted) and white balance of view ``k`` (view 0 fixed: the
        map carries the scale and colour)."""
        import drjit as dr
        import mitsuba as mi
        g = mi.Float(float(self.exposure[k]))
        if k > 0 and "exposure" in p:
            g = g * dr.exp(dr.gather(mi.Float, p["exposure"], mi.UInt32(k - 1)))
        if k > 0 and "white_balance" in p:
            g = g * dr.exp(dr.gather(mi.Float, p["white_balance"], 3 * (k - 1) + self.channel[k]))
        return g

    def prior(self, latent, level):
        """Mean ``(z_a - z_b)^2`` over adjacent texel pairs of the level's form (the
        first-order Tikhonov / graph-Laplacian prior on log texels)."""
        import drjit as dr
        import mitsuba as mi
        if not hasattr(self, "_pairs"):
            self._pairs = {}
        if level not in self._pairs:
            pr = self.level_forms[level].neighbours().astype(np.int64)
            a = (pr[:, 0:1] * 3 + np.arange(3)).ravel()
            b = (pr[:, 1:2] * 3 + np.arange(3)).ravel()
            self._pairs[level] = (mi.UInt32(a.astype(np.uint32)),
                                  mi.UInt32(b.astype(np.uint32)), max(len(a), 1))
        ia, ib, n = self._pairs[level]
        diff = dr.gather(mi.Float, latent, ia) - dr.gather(mi.Float, latent, ib)
        return dr.sum(dr.square(diff)) / n

    # ----------------------------------------------------------------------------------
    def footprints(self) -> np.ndarray:
        """Per-view texel footprints ``(K,) + grid`` in pixels: ``d(sum I_k)/dE``
        averaged over the channels (the renders are linear in ``E``), through the
        transport the fit uses, at ``mask_spp`` samples per pixel."""
        import drjit as dr
        import mitsuba as mi
        spp = self.config.mask_samples
        tr = self._make_transport(self.transport_name, spp)
        seeds = self.seeds(10**6, self.views)
        if self.transport_name == "cached":
            tr = self._resample(tr, self.views, seeds)
        out = []
        for k, s in zip(self.views, seeds):
            t = mi.TensorXf(np.ones(self.form.grid + (3,), np.float32))
            dr.enable_grad(t)
            with ordered():
                img = tr.images(t, None, [k], [s])[0]
                dr.backward(dr.sum(img.array), flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
                g = np.array(dr.grad(t)).reshape(self.form.grid + (3,)).mean(-1)
            out.append(np.maximum(g, 0))
            dr.disable_grad(t)
        return np.stack(out)

    def energy_scale(self, texels, sun=None, eta=None, gains=None) -> np.ndarray:
        """The RGB scale ``c`` of the sun component ``sun`` (of the map ``texels`` where
        there is none) that minimizes the I-divergence of the views, the map fixed:
        ``sum_p w_p I_sun,p (1 - R_p / (I_map,p + c I_sun,p)) = 0`` per channel, solved by
        EM (``c <- c sum w I_sun R / I / sum w I_sun``, a fixed point; without a sun the
        closed form ``sum w R / sum w I``). Pixels count by the sun's share of them, so
        the light the sun's own pixels lack goes to the sun and the rest of the views
        does not move it. Why: the log loss's minimizer is a median, which under the
        references' skewed Monte Carlo noise where a few samples see the sun lies below
        the mean (measured at cube 32, sunrise: the views gave back 0.958 of the light).
        The images: :meth:`view_images` averaged over :data:`ENERGY_SCALE_SEEDS` sample
        sets (seeds of their own, not those of the result's check). ``(3,)``; the maps
        ``grid + (3,)``."""
        maps = [texels] if sun is None else [texels, self.lookup_parts(None, sun)]
        sums = [0.0] * len(maps)
        for j in range(ENERGY_SCALE_SEEDS):
            # (both maps through the same chains: one walk per sample set)
            for i, imgs in enumerate(self.view_images(maps, eta, gains, seed=10**6 + 4 + j)):
                sums[i] = sums[i] + np.concatenate([x.reshape(-1, 3) for x in imgs])
        views = [x / ENERGY_SCALE_SEEDS for x in sums]
        R = np.concatenate([r[..., :3].reshape(-1, 3) for r in self.references]).astype(np.float64)
        w = np.concatenate([x.ravel() for x in self.weights]).astype(np.float64)[:, None]
        if sun is None:
            den = (w * views[0]).sum(0)
            return np.where(den > 0, (w * R).sum(0) / np.maximum(den, 1e-30), 1.0)
        I_map, I_sun = views
        c = np.ones(3)
        ws = (w * I_sun).sum(0)
        for _ in range(ENERGY_SCALE_EM):
            I = I_map + c * I_sun
            ratio = np.where(I > 0, R / np.maximum(I, 1e-30), 0.0)
            c = np.where(ws > 0, c * (w * I_sun * ratio).sum(0) / np.maximum(ws, 1e-30), c)
        return c

    def view_images(self, texels, eta=None, gains=None, seed=10**6 + 3) -> list:
        """The reference views rendered with ``texels`` (``grid + (3,)``; or a pair
        ``(map, sun)``, either ``None``: the map and a sun component read as the
        transport reads it, ``Transport.sun_lookup``) and IOR ``eta`` through the fit's
        transport at ``mask_spp`` (fixed ``seed``), times the per-view RGB ``gains``
        (default the given exposures). Returns K ``(H, W, 3)`` arrays; for a list of
        maps, one such list per map (the same samples for all)."""
        import drjit as dr
        import mitsuba as mi
        tr = self._make_transport(self.transport_name, self.config.mask_samples)
        seeds = self.seeds(seed, self.views)
        if self.transport_name == "cached":
            tr = self._resample(tr, self.views, seeds)
        gains = [np.full(3, e) for e in self.exposure] if gains is None else gains
        many = isinstance(texels, (list, tuple))
        outs = []
        with dr.suspend_grad(), ordered():
            for m in (texels if many else [texels]):
                t, sun = m if isinstance(m, tuple) else (m, None)
                t, sun = (None if x is None else mi.TensorXf(np.asarray(x, np.float32))
                          for x in (t, sun))
                if t is None and tr.name != "cached":
                    t = mi.TensorXf(np.zeros(sun.shape, np.float32))
                out = []
                for k, s in zip(self.views, seeds):
                    img = tr.images(t, None if eta is None else dr.opaque(mi.Float, eta),
                                    [k], [s], sun=sun)[0]
                    out.append(np.array(img, np.float64)[..., :3] * np.asarray(gains[k]))
                outs.append(out)
        return outs if many else outs[0]

    def validate(self, state) -> dict | None:
        """Re-render error of the held-out views with the current map (same samples
        every time: a fixed seed): ``{"iteration", "rel_rmse", "psnr"}`` appended to
        ``state.validation``; ``None`` without held-out views."""
        import drjit as dr
        if not self.val_views:
            return None
        if not hasattr(self, "_val_transport"):
            spp = max(self.config.spp, VALIDATION_SPP)
            self._val_transport = self._make_transport(self.transport_name, spp)
            self._val_seeds = self.seeds(10**6 + 1, self.val_views)
            if self.transport_name == "cached":
                self._val_transport.resample(self.val_views, self._val_seeds)
        with dr.suspend_grad():
            E, S = self.texel_parts(state.params["latent"], state.level, state.params.get("sun"))
            eta = 1.0 + dr.exp(state.params["eta"]) if "eta" in state.params else None
            E, S = self.lookup_parts(E, S)
            imgs = self._val_transport.images(E, eta, self.val_views, self._val_seeds, sun=S)
            est = np.stack([np.array(i)[..., :3] for i in imgs])
        tru = np.stack(self.val_refs)
        w = np.stack(self.val_weights)
        row = {"iteration": state.iteration,
               "rel_rmse": relative_rmse(est, tru, weights=w),
               "psnr": psnr(est, tru, weights=w)}
        state.validation.append(row)
        return row


def _ravel(c):
    """``mi.Color3f`` -> flat ``mi.Float`` ``[r0, g0, b0, r1, ...]``."""
    import drjit as dr
    return dr.ravel(c)
