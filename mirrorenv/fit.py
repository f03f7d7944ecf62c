"""Inverse environment-map fitting: recover the environment a known mirror (or glass)
object reflects, from K photographs or renderings of it.

The problem (an inverse-rendering problem in the sense of Mitsuba 3's "gradient-based
optimization" tutorials): a scene holds the known object and K sensors, one per
reference image ``R_k``. An environment emitter of the chosen parameterization
(``cube``: the ``cubemap`` plugin, ``(6, N, N, 3)`` texels; ``sphere``: ``spheremap``,
``(N, N, 3)``; ``latlong``: Mitsuba's stock ``envmap``, ``(N, 2N, 3)``) replaces the
scene's environment, and its texels ``E`` minimize

    L(E) = sum_k ||I_k(E) - R_k||^2 / sum_k ||R_k||^2  +  w * mean_(a,b) (z_a - z_b)^2

where ``I_k`` is the differentiable rendering of view ``k``. ``E`` is never optimized
directly: the unconstrained latent is ``z = log E`` (``E = exp z``), so texels are
positive by construction and Adam's steps are *relative* (``lr = 0.05`` changes a texel
by about 5 % per step, whatever its brightness: HDR maps span many decades). The optional
prior (``smoothness = w``) is a first-order Tikhonov / graph-Laplacian term on ``z`` over
the pairs ``(a, b)`` of adjacent texels, across cube edges and the lat-long seam.

What the views constrain. Every integrator used here is linear in the texels, so
``d(sum_pixels I_k)/dE_t`` (one reverse-mode pass, independent of ``E``) is the
*footprint* of texel ``t`` in view ``k``: the total pixel weight (bilinear weight x
path throughput, in pixels) with which the view sees it. A texel is *observed* when
its summed footprint over the views is at least ``observed_min`` pixels. Unobserved
texels receive no data gradient; the result marks them (alpha 0 in the saved map,
``FitResult.observed``) and the saved RGB there is 0: they are never presented as
recovered, whatever the prior filled in.

Two ways to evaluate ``I_k(E)`` (``transport``). ``render``: the integrator renders
every iteration (fresh samples; any scene, any differentiable integrator, and the IOR
fit). ``cached``: in a scene of mirrors and smooth dielectrics lit only by the
environment, every sample's delta chain (camera ray, reflections and refractions, the
direction ``d`` where it escapes, its throughput ``beta``) does not depend on ``E``;
the chains are traced once per ``resample_every`` iterations, the bilinear taps of
each ``d`` precomputed (the emitters' own lookup, :func:`mirrorenv.convert.lookup_taps`),
and an iteration is a gather, a splat into the film and its adjoint
(:class:`TransportCache`). Same estimator as ``mirror``'s ``E S* L`` paths, several
times cheaper per iteration.

Mitsuba 2's envmap-optimization tutorial optimized the texels themselves: it ended with
negative texels and left unobserved texels at their initial white. Here neither happens.

Example (``mirrorenv fit`` is the command-line front end)::

    res = fit_environment("scene.xml", ["v0.exr", "v1.exr"], parameterization="cube",
                          resolution=16, iterations=200)
    res.save("env.exr")              # RGBA cross, A = observed
    res.save_loss_plot("loss.png")
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MirrorenvError

#: The parameterizations :func:`fit_environment` fits, and their emitter plugins.
PARAMETERIZATIONS = {"cube": "cubemap", "sphere": "spheremap", "latlong": "envmap"}
#: Id of the environment emitter installed in the fitting scene; its texels are
#: the scene parameter ``ENV_ID + ".data"``.
ENV_ID = "fit_env"
#: How each iteration renders: ``render`` calls the integrator; ``cached`` evaluates
#: the emitter on delta chains traced once (:class:`TransportCache`); ``auto`` picks
#: ``cached`` where it is exact (see :func:`fit_environment`).
TRANSPORTS = ("auto", "render", "cached")
#: Checkpoint format version (bumped when the contents change).
CHECKPOINT_VERSION = 1


# ------------------------------------------------------------------------------------
# Parameterizations: texel grids, their directions, solid angles and neighbours
# ------------------------------------------------------------------------------------

class _Layout:
    """One parameterization at one resolution.

    ``grid``: the texel grid shape without channels; texels are ``grid + (3,)``
    float32, linear radiance. Directions are emitter-local (``to_world`` identity).
    """
    name = ""
    plugin = ""

    def __init__(self, res: int):
        self.res = int(res)

    # -- emitter --------------------------------------------------------------
    def emitter_dict(self, texels: np.ndarray) -> dict:
        raise NotImplementedError

    def to_data(self, texels):
        """The emitter's ``data`` tensor from the texel tensor (``mi.TensorXf``, grid + (3,));
        differentiable. Identity unless the emitter stores padding."""
        return texels

    # -- geometry --------------------------------------------------------------
    def directions(self) -> np.ndarray:
        """Unit direction of every texel centre, ``grid + (3,)``."""
        raise NotImplementedError

    def solid_angles(self) -> np.ndarray:
        """Solid angle of every texel in steradians, ``grid``; sums to ``4 pi`` over
        the valid texels."""
        raise NotImplementedError

    def valid(self) -> np.ndarray:
        """Texels that stand for a direction at all (``grid``, bool)."""
        return np.ones(self.grid, bool)

    def neighbours(self) -> np.ndarray:
        """Pairs of adjacent valid texels, ``(P, 2)`` flat indices into ``grid``."""
        raise NotImplementedError

    # -- storage ----------------------------------------------------------------
    def write(self, path, rgba: np.ndarray) -> Path:
        from .imageio import write_image
        return write_image(path, rgba)

    def describe(self) -> str:
        return f"{self.name} {'x'.join(map(str, self.grid))}"


class _LatLong(_Layout):
    """Mitsuba's stock ``envmap``: ``(N, 2N)`` texels, row 0 the +Y pole.

    Mitsuba 3.9.1 conventions (measured; :mod:`mirrorenv.mapping`): ``u = atan2(d.x, -d.z) /
    (2 pi)``, ``v = acos(d.y) / pi``; columns are texel-centred and periodic, row ``i``
    sits at ``theta = pi i / (N - 1)``. Its ``data`` tensor carries one wrap-around
    column on each side: ``(N, 2N + 2, 3)`` = ``[col 2N-1, cols 0..2N-1, col 0]``.
    """
    name = "latlong"
    plugin = "envmap"

    def __init__(self, res):
        super().__init__(res)
        if self.res < 2:
            raise MirrorenvError(f"resolution: latlong needs at least 2 rows, got {res}")
        self.grid = (self.res, 2 * self.res)
        self._pad_index = None

    def emitter_dict(self, texels):
        import mitsuba as mi
        return {"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(texels, np.float32))}

    def to_data(self, texels):
        import drjit as dr
        import mitsuba as mi
        h, w = self.grid
        if self._pad_index is None:
            cols = (np.arange(w + 2) - 1) % w
            idx = ((np.arange(h)[:, None, None] * w + cols[None, :, None]) * 3
                   + np.arange(3)[None, None, :])
            self._pad_index = mi.UInt32(idx.ravel().astype(np.uint32))
        return mi.TensorXf(dr.gather(mi.Float, texels.array, self._pad_index), (h, w + 2, 3))

    def directions(self):
        import mitsuba as mi
        from . import mapping
        h, w = self.grid
        v, u = np.meshgrid(np.arange(h) / (h - 1), (np.arange(w) + 0.5) / w, indexing="ij")
        d = mapping.latlong_direction(mi.Point2f(u.ravel().astype(np.float32),
                                                 v.ravel().astype(np.float32)))
        return _np3(d).reshape(self.grid + (3,))

    def solid_angles(self):
        from . import mapping
        return mapping.latlong_texel_solid_angle(*self.grid)

    def neighbours(self):
        h, w = self.grid
        flat = np.arange(h * w).reshape(h, w)
        right = np.stack([flat.ravel(), np.roll(flat, -1, 1).ravel()], 1)   # periodic seam
        down = np.stack([flat[:-1].ravel(), flat[1:].ravel()], 1)
        return np.concatenate([right, down])


class _Cube(_Layout):
    """The ``cubemap`` plugin: faces +x, -x, +y, -y, +z, -z of ``N x N`` texels,
    ``texels[f, row, column]`` (OpenGL's table and orientation, :mod:`mirrorenv.mapping`)."""
    name = "cube"
    plugin = "cubemap"

    def __init__(self, res):
        super().__init__(res)
        if self.res < 1:
            raise MirrorenvError(f"resolution: must be at least 1, got {res}")
        self.grid = (6, self.res, self.res)

    def emitter_dict(self, texels):
        return _plugin_emitter_dict(self.plugin, texels)

    def _face_uv(self, ds=0.5, dt=0.5):
        import mitsuba as mi
        n = self.res
        f, j, i = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
        return (mi.UInt32(f.ravel().astype(np.uint32)),
                mi.Point2f(((i + ds) / n).ravel().astype(np.float32),
                           ((j + dt) / n).ravel().astype(np.float32)))

    def directions(self):
        from . import mapping
        face, uv = self._face_uv()
        d = mapping.cube_to_local(mapping.cube_direction(face, uv))
        return _np3(d).reshape(self.grid + (3,))

    def solid_angles(self):
        from . import mapping
        return mapping.cube_texel_solid_angle(self.res)

    def neighbours(self):
        # The seamless bilinear lookup half-way between two texel centres has exactly
        # those two texels as taps (weights 1/2), across a face edge too: the mapping
        # module's folding rule gives the texel on the neighbouring face.
        from . import mapping
        pairs = []
        # (steps to both sides: two faces may meet along their left or top edges)
        for ds, dt, other in ((1.0, 0.5, 1), (0.5, 1.0, 2), (0.0, 0.5, 1), (0.5, 0.0, 2)):
            face, uv = self._face_uv(ds, dt)
            taps = mapping.cube_bilinear_taps(face, uv, self.res)
            pairs.append(np.stack([np.array(taps[0][0]), np.array(taps[other][0])], 1))
        p = np.concatenate(pairs).astype(np.int64)
        p = p[p[:, 0] != p[:, 1]]
        return np.unique(np.sort(p, 1), axis=0)

    def write(self, path, rgba):
        from . import cubeio
        return cubeio.write_cube(str(path), rgba)[0]


class _Sphere(_Layout):
    """The ``spheremap`` plugin: an ``N x N`` mirror-ball image (OpenGL GL_SPHERE_MAP,
    row 0 = top = ``t = 1``, :mod:`mirrorenv.mapping`); texels that do not overlap the
    unit disk stand for no direction."""
    name = "sphere"
    plugin = "spheremap"

    def __init__(self, res):
        super().__init__(res)
        if self.res < 2:
            raise MirrorenvError(f"resolution: sphere needs at least 2 texels, got {res}")
        self.grid = (self.res, self.res)

    def emitter_dict(self, texels):
        return _plugin_emitter_dict(self.plugin, texels)

    def valid(self):
        import mitsuba as mi
        from . import mapping
        n = self.res
        j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        ok = mapping.sphere_texel_in_disk(mi.Int32(i.ravel().astype(np.int32)),
                                          mi.Int32(j.ravel().astype(np.int32)), n)
        return np.array(ok).reshape(self.grid)

    def directions(self):
        import mitsuba as mi
        from . import mapping
        n = self.res
        j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        st = mi.Point2f(((i + 0.5) / n).ravel().astype(np.float32),
                        mapping.sphere_texel_row_t(j, n).ravel().astype(np.float32))
        r, _ = mapping.sphere_map_direction(st)
        return _np3(mapping.sphere_to_local(r)).reshape(self.grid + (3,))

    def solid_angles(self):
        from . import mapping
        return mapping.sphere_texel_solid_angle(self.res)

    def neighbours(self):
        n = self.res
        flat = np.arange(n * n).reshape(n, n)
        v = self.valid().ravel()
        right = np.stack([flat[:, :-1].ravel(), flat[:, 1:].ravel()], 1)
        down = np.stack([flat[:-1].ravel(), flat[1:].ravel()], 1)
        p = np.concatenate([right, down])
        return p[v[p[:, 0]] & v[p[:, 1]]]


_LAYOUTS = {"latlong": _LatLong, "cube": _Cube, "sphere": _Sphere}


def layout(parameterization: str, resolution: int) -> _Layout:
    """The texel layout of ``parameterization`` at ``resolution`` (validated)."""
    if parameterization not in _LAYOUTS:
        raise MirrorenvError(f"parameterization: unknown '{parameterization}' "
                             f"(expected one of {', '.join(PARAMETERIZATIONS)})")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise MirrorenvError(f"resolution: must be an integer, got {resolution!r}")
    return _LAYOUTS[parameterization](int(resolution))


def _np3(v) -> np.ndarray:
    """``mi.Vector3f`` -> ``(M, 3)`` float64."""
    return np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], -1).astype(np.float64)


def _to_vec(d: np.ndarray):
    import mitsuba as mi
    d = np.asarray(d, np.float32).reshape(-1, 3)
    return mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])


def _plugin_emitter_dict(plugin: str, texels: np.ndarray) -> dict:
    """Plugin dictionary of mirrorenv's ``cubemap``/``spheremap`` holding ``texels``."""
    import mitsuba as mi
    return {"type": plugin, "data": mi.TensorXf(np.ascontiguousarray(texels, np.float32))}


# ------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------

def solid_angles(parameterization: str, resolution: int) -> np.ndarray:
    """Solid angle (sr) of every texel of ``parameterization`` at ``resolution``."""
    return layout(parameterization, resolution).solid_angles()


def psnr(estimate, truth, *, weights=None, mask=None, peak=None) -> float:
    """Peak signal-to-noise ratio in dB, ``10 log10(peak^2 / MSE)``.

    ``estimate``, ``truth``: arrays of the same shape ``(..., C)``. ``weights`` (``...``,
    e.g. texel solid angles) weight the squared error; ``mask`` (``...``, bool) keeps
    only some entries (e.g. observed directions). ``peak``: default the maximum of
    ``truth`` over the kept entries (HDR data has no fixed white). Returns ``inf`` for
    an exact match.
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


def evaluate_environment(parameterization: str, texels, directions) -> np.ndarray:
    """Radiance of an environment map of ``parameterization`` with ``texels`` in the
    world ``directions`` ``(..., 3)`` (unit, pointing away from the scene), through the
    emitter plugin's own ``eval`` (its filtering). Returns ``(..., 3)``."""
    import drjit as dr
    import mitsuba as mi
    texels = np.asarray(texels, np.float32)
    lay = layout(parameterization, _resolution_of(parameterization, texels.shape))
    em = mi.load_dict(lay.emitter_dict(texels))
    d = np.asarray(directions, np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, int(np.prod(d.shape[:-1])))
    si.wi = -_to_vec(d)
    v = em.eval(si)
    out = np.stack([np.array(v[0]), np.array(v[1]), np.array(v[2])], -1)
    return out.reshape(d.shape[:-1] + (3,))


def _resolution_of(parameterization: str, shape) -> int:
    if parameterization == "latlong":
        return int(shape[0])
    if parameterization == "cube":
        return int(shape[1])
    return int(shape[0])


def latlong_directions(height: int):
    """Directions and solid angles of a ``(height, 2 height)`` lat-long grid (Mitsuba's
    ``envmap`` convention): the common domain in which maps of different
    parameterizations are compared. Returns ``(dirs (H, W, 3), omega (H, W))``."""
    lay = _LatLong(height)
    return lay.directions(), lay.solid_angles()


def compare_maps(result: "FitResult", truth_param: str, truth_texels, *, height: int = 64,
                 peak=None) -> dict:
    """Compare a fit with a ground-truth map of any parameterization in a common
    lat-long domain of ``height`` rows, with solid-angle weights.

    A direction counts as observed when the fit's observed mask, looked up through the
    fitted emitter's own filter, is 1 there (all texels its lookup touches are
    observed). Returns ``{"psnr": dB, "rel_rmse": ..., "observed_fraction": ...}``
    (fraction of the sphere's solid angle).
    """
    dirs, omega = latlong_directions(height)
    est = evaluate_environment(result.parameterization, result.texels, dirs)
    tru = evaluate_environment(truth_param, truth_texels, dirs)
    m = np.repeat(result.observed[..., None].astype(np.float32), 3, -1)
    seen = evaluate_environment(result.parameterization, m, dirs)[..., 0] > 0.999
    return {"psnr": psnr(est, tru, weights=omega, mask=seen, peak=peak),
            "rel_rmse": relative_rmse(est, tru, weights=omega, mask=seen),
            "observed_fraction": float((omega * seen).sum() / omega.sum())}


# ------------------------------------------------------------------------------------
# The fitting problem
# ------------------------------------------------------------------------------------

@dataclass
class FitResult:
    """What :func:`fit_environment` recovered.

    ``texels``: ``grid + (3,)`` float32, the fitted map (all texels, including the
    unobserved ones, which hold whatever the initial value and the prior left there);
    ``observed``: ``grid`` bool, the texels the views constrain; ``footprint``: ``grid``,
    their summed footprint in pixels; ``solid_angle``: ``grid``, sr per texel;
    ``losses``: the data term per iteration (relative squared error, see
    :mod:`mirrorenv.fit`); ``iteration_seconds``: wall time of each iteration;
    ``peak_bytes``: Dr.Jit's peak memory during one iteration (the second;
    ``malloc_watermark`` of the backend: host memory on LLVM, device memory on CUDA);
    ``eta``: the fitted IOR (``None`` unless ``fit_ior``).
    """
    parameterization: str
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
    peak_bytes: int | None = None
    eta: float | None = None
    eta_history: list = field(default_factory=list)
    scene: object = None
    key: str = ENV_ID + ".data"

    @property
    def observed_fraction(self) -> float:
        """Fraction of the sphere's solid angle that the views observe."""
        w = self.solid_angle
        return float((w * self.observed).sum() / w.sum())

    @property
    def seconds_per_iteration(self) -> float:
        """Mean wall time of one iteration (render + backward + step, and the amortized
        re-tracing of the cached transport), excluding the first (kernel compilation)."""
        t = self.iteration_seconds[1:] or self.iteration_seconds
        return float(np.mean(t)) if t else float("nan")

    def rgba(self) -> np.ndarray:
        """``grid + (4,)``: RGB where observed, 0 elsewhere; A = 1 where observed."""
        a = self.observed[..., None].astype(np.float32)
        return np.concatenate([self.texels * a, a], -1).astype(np.float32)

    def save(self, path) -> Path:
        """Write the map (RGBA, A = observed) as EXR in the parameterization's on-disk
        layout: lat-long ``(N, 2N)`` (``envmap``'s); sphere ``(N, N)``; cube a
        horizontal cross (:func:`mirrorenv.cubeio.write_cube`, ``cross_h``), which
        ``cubemap``'s ``filename`` reads back."""
        return layout(self.parameterization, self.resolution).write(path, self.rgba())

    def save_loss_plot(self, path) -> Path:
        """Write the loss curve (log scale) as a PNG, atomically."""
        return plot_losses(path, self.losses, self.total_losses,
                           title=f"{self.parameterization} {self.resolution}, {self.integrator} "
                                 f"({self.transport} transport)")

    def summary(self) -> str:
        l0, l1 = (self.losses[0], self.losses[-1]) if self.losses else (float("nan"),) * 2
        s = (f"fitted {layout(self.parameterization, self.resolution).describe()} "
             f"({self.integrator}, {self.transport} transport) in "
             f"{self.iterations} iterations ({self.seconds:.1f} s, "
             f"{self.seconds_per_iteration * 1e3:.0f} ms/iteration); loss {l0:.3g} -> {l1:.3g}; "
             f"observed {100 * self.observed_fraction:.1f}% of the sphere "
             f"({int(self.observed.sum())}/{int(self.valid.sum())} texels)")
        if self.eta is not None:
            s += f"; eta = {self.eta:.4f}"
        return s


def plot_losses(path, losses, total_losses=None, title="") -> Path:
    """Loss-curve PNG (matplotlib, Agg backend), written atomically."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    path = Path(path)
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    it = np.arange(len(losses))
    ax.semilogy(it, np.maximum(losses, 1e-30), label="data term")
    if total_losses is not None and len(total_losses) and \
            not np.allclose(total_losses, losses):
        ax.semilogy(it, np.maximum(total_losses, 1e-30), label="with prior", alpha=0.7)
        ax.legend()
    ax.set_xlabel("iteration")
    ax.set_ylabel("relative squared error")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    from .imageio import atomic_output
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return path


def check_checkpoint_path(path, param: str = "checkpoint") -> Path:
    """Validate a checkpoint path (``.npz`` in an existing writable folder)."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise MirrorenvError(f"{param} '{path}': must be a .npz file")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise MirrorenvError(f"{param} '{path}': folder '{folder}' does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise MirrorenvError(f"{param} '{path}': folder '{folder}' is not writable")
    if path.is_dir():
        raise MirrorenvError(f"{param} '{path}': is a folder")
    return path


def _positive_int(value, name, minimum=1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise MirrorenvError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive_float(value, name, allow_zero=False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise MirrorenvError(f"{name}: must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return v


def load_references(references, sensors) -> list[np.ndarray]:
    """Read and check the reference images against the scene's sensors.

    ``references``: K images, each an ``(H, W, 3|4)`` array (alpha dropped) or an image
    path (:func:`mirrorenv.read_image`). Their count must equal the sensor count and
    each size that sensor's film crop size; NaN/Inf and negative values are errors.
    Returns float32 ``(H, W, 3)`` arrays.
    """
    from .imageio import check_finite, read_image
    if isinstance(references, (str, os.PathLike, np.ndarray)):
        references = [references]
    references = list(references)
    k = len(sensors)
    if len(references) != k:
        raise MirrorenvError(f"references: got {len(references)} image(s) but the scene has "
                             f"{k} sensor(s); give one reference per sensor, in sensor order")
    out = []
    for i, (ref, sensor) in enumerate(zip(references, sensors)):
        name = f"references[{i}]"
        path = None
        if isinstance(ref, (str, os.PathLike)):
            path = ref
            a = read_image(ref, name)
        else:
            a = np.asarray(ref, np.float32)
        where = f"{name} '{path}'" if path is not None else name
        if a.ndim == 2:
            a = a[..., None]
        if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
            raise MirrorenvError(f"{where}: expected an (H, W, 3) RGB image, got shape {a.shape}")
        check_finite(a, name, path)
        if a.shape[2] == 1:
            a = np.repeat(a, 3, 2)
        a = a[..., :3]
        if (a < 0).any():
            raise MirrorenvError(f"{where}: {int((a < 0).sum())} negative value(s); "
                                 "radiance must be >= 0")
        w, h = (int(x) for x in sensor.film().crop_size())
        if a.shape[:2] != (h, w):
            raise MirrorenvError(f"{where}: size {a.shape[1]}x{a.shape[0]} but sensor {i} "
                                 f"renders {w}x{h}")
        out.append(np.ascontiguousarray(a, np.float32))
    return out


def build_fit_scene(scene, emitter: dict):
    """A copy of ``scene`` (an ``mi.Scene``) whose environment is ``emitter`` (a plugin
    dictionary, given the id :data:`ENV_ID`): same sensors in the same order, shapes
    and non-environment emitters (shared, not copied). Returns ``mi.Scene``."""
    import mitsuba as mi
    d = {"type": "scene"}
    used = set()

    def key(obj, fallback):
        k = obj.id() or fallback
        while k in used or k == ENV_ID:
            k = f"{k}_"
        used.add(k)
        return k

    for i, s in enumerate(scene.sensors()):
        d[key(s, f"sensor{i}")] = s
    for i, s in enumerate(scene.shapes()):
        d[key(s, f"shape{i}")] = s
    for i, e in enumerate(scene.emitters()):
        if e.is_environment() or e.get_shape() is not None:
            continue      # the environment is replaced; area lights come with their shape
        d[key(e, f"emitter{i}")] = e
    d[ENV_ID] = dict(emitter, id=ENV_ID)
    try:
        out = mi.load_dict(d)
    except Exception as e:
        raise MirrorenvError(f"parameterization: cannot install the '{emitter.get('type')}' "
                             f"environment ({' '.join(str(e).split())})") from None
    _tell_bounds(out)
    return out


def _tell_bounds(scene) -> None:
    # Python emitters never get Mitsuba's set_scene; mirrorenv's take the bounds here
    # (shadow-ray end points for non-delta surfaces).
    for e in scene.emitters():
        if e.is_environment() and hasattr(e, "set_scene_bounds"):
            e.set_scene_bounds(scene)


# ------------------------------------------------------------------------------------
# Cached transport: the delta chains of a mirror/glass object, traced once
# ------------------------------------------------------------------------------------

#: Integrators whose light transport, in a scene of delta BSDFs lit only by the
#: environment, is exactly "follow the delta chain, take the environment where it
#: escapes" (``E S* L``): the cached transport reproduces them.
CACHEABLE_INTEGRATORS = ("mirror", "prb", "prb_basic", "path")
#: Longest delta chain the cache follows (as ``mirror``'s default ``max_depth``).
CACHE_MAX_DEPTH = 16


class TransportCache:
    """The escaped delta chains of one view, traced once: per sample its film position,
    world direction ``d`` where the chain leaves the scene and throughput ``beta``.

    For a scene of delta BSDFs (mirrors, smooth dielectrics) lit by the environment
    only, a pixel is a linear function of the environment,
    ``I = sum_s w(pos_s) beta_s E(d_s) / sum_s w(pos_s)`` (``w`` the film's filter), and
    the chains do not depend on ``E``. So an iteration of the fit needs only a lookup
    of ``E`` at the cached directions (:meth:`render` through the emitter's ``eval``,
    or :meth:`render_texels` through precomputed taps) and a splat, instead of tracing
    rays; the same samples are reused until the fit draws a new set
    (``resample_every``). Memory: per sample 3 + 3 floats (``d``, ``beta``), its film
    position and four (index, weight) taps.
    ``beta`` includes the stochastic choice between reflection and refraction of a
    dielectric (weight ``F / F``), exactly as ``mirror`` and ``path`` sample it.

    Raises :class:`MirrorenvError` when a chain meets a non-delta surface (whose
    direct lighting the cache does not model).
    """

    def __init__(self, scene, sensor, spp: int, seed: int, max_depth: int = CACHE_MAX_DEPTH):
        import drjit as dr
        import mitsuba as mi
        helper = mi.load_dict({"type": "prb"})   # an ADIntegrator: its ray generation
        self.film = sensor.film()
        with dr.suspend_grad():
            sampler, self.spp = helper.prepare(sensor, seed, spp, [])
            ray, weight, self.pos = helper.sample_rays(scene, sensor, sampler)
            d, beta, escaped = self._trace(scene, sampler, mi.Ray3f(ray), max_depth)
            self.d, self.escaped = d, escaped
            self.beta = dr.select(escaped, beta * weight, 0.0)
            self.wavelengths = ray.wavelengths
            dr.eval(self.d, self.beta, self.escaped, self.pos)

    @staticmethod
    def _trace(scene, sampler, ray, max_depth):
        # Wavefront loop in Python (no gradients are needed here): at most
        # max_depth delta bounces, as the mirror integrator's ``max_depth``.
        import drjit as dr
        import mitsuba as mi
        beta = mi.Spectrum(1.0)
        active = mi.Bool(True)
        escaped = mi.Bool(False)
        d = mi.Vector3f(ray.d)
        ctx = mi.BSDFContext()
        for depth in range(max_depth + 1):
            si = scene.ray_intersect(ray, active)
            miss = active & ~si.is_valid()
            d = dr.select(miss, ray.d, d)
            escaped |= miss
            active &= si.is_valid()
            if depth == max_depth or not dr.any(active):
                break
            bsdf = si.bsdf(ray)
            smooth = active & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            if dr.any(smooth):
                raise MirrorenvError("transport 'cached': the camera rays meet a surface "
                                     "that is not a perfect mirror or smooth dielectric; "
                                     "use transport='render'")
            bs, w = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active),
                                active)
            active &= dr.any(w != 0.0)
            beta = dr.select(active, beta * w, beta)
            ray = si.spawn_ray(si.to_world(bs.wo))
            dr.eval(ray, beta, active, escaped, d)
        return d, beta, escaped

    def render(self, emitter):
        """The view's image ``(H, W, C)`` (``mi.TensorXf``) with environment ``emitter``
        (any emitter: its own ``eval``), differentiable with respect to its texels."""
        import drjit as dr
        import mitsuba as mi
        si = dr.zeros(mi.SurfaceInteraction3f, dr.width(self.d))
        si.wi = -self.d
        return self._splat(emitter.eval(si, self.escaped) * self.beta)

    def prepare_lookup(self, parameterization: str, grid) -> None:
        """Precompute the bilinear taps of every cached direction in a map of
        ``parameterization`` and texel ``grid`` (:func:`mirrorenv.convert.lookup_taps`:
        the lookup the emitters themselves use, with an identity ``to_world``), for
        :meth:`render_texels`."""
        import drjit as dr
        from .convert import lookup_taps
        with dr.suspend_grad():
            taps = lookup_taps(parameterization, self.d, grid)
            self.taps = [(i, dr.select(self.escaped, w, 0.0)) for i, w in taps]
            dr.eval(self.taps)

    def render_texels(self, texels):
        """The view's image with the map's ``texels`` (``mi.TensorXf``, grid + (3,))
        looked up through the precomputed taps (:meth:`prepare_lookup`): what
        :meth:`render` gives with that map's emitter, without tracing or rebuilding it;
        differentiable with respect to ``texels``."""
        import mitsuba as mi
        from .mapping import gather_taps
        return self._splat(gather_taps(mi.Color3f, texels.array, self.taps) * self.beta)

    def _splat(self, value):
        import mitsuba as mi
        self.film.prepare([])
        block = self.film.create_block()
        mi.ad.common.ADIntegrator._splat_to_block(
            block, self.film, self.pos, value=value, weight=1.0, alpha=mi.Float(1.0),
            aovs=[], wavelengths=self.wavelengths)
        self.film.put_block(block)
        return self.film.develop()


class FitProblem:
    """A validated fitting problem: everything :func:`fit_environment` checks before
    it renders anything (no file is written by the constructor).

    Arguments are those of :func:`fit_environment`."""

    def __init__(self, scene, references, *, parameterization="cube", resolution=32,
                 iterations=200, lr=0.05, spp=4, integrator="mirror", smoothness=0.0,
                 fit_ior=None, ior_key=None, init=None, checkpoint=None, resume=False,
                 checkpoint_every=25, observed_min=0.5, mask_spp=None, seed=0,
                 transport="auto", resample_every=10, lr_final=None, defines=None,
                 variant=None):
        import mitsuba as mi
        from .api import load_scene, make_integrator
        self.layout = layout(parameterization, resolution)
        self.parameterization = parameterization
        self.resolution = int(resolution)
        self.iterations = _positive_int(iterations, "iterations", 0)
        self.lr = _positive_float(lr, "lr")
        self.lr_final = self.lr if lr_final is None else _positive_float(lr_final, "lr_final")
        self.spp = _positive_int(spp, "spp")
        self.mask_spp = _positive_int(mask_spp if mask_spp is not None else max(self.spp, 16),
                                      "mask_spp")
        self.smoothness = _positive_float(smoothness, "smoothness", allow_zero=True)
        self.observed_min = _positive_float(observed_min, "observed_min", allow_zero=True)
        self.checkpoint_every = _positive_int(checkpoint_every, "checkpoint_every")
        self.seed = _positive_int(seed, "seed", 0)
        if transport not in TRANSPORTS:
            raise MirrorenvError(f"transport: unknown '{transport}' (expected one of "
                                 f"{', '.join(TRANSPORTS)})")
        self.resample_every = _positive_int(resample_every, "resample_every")
        self.checkpoint = check_checkpoint_path(checkpoint) if checkpoint is not None else None
        self.resume = bool(resume)
        if self.resume and self.checkpoint is None:
            raise MirrorenvError("resume: needs a checkpoint file")
        if self.resume and not self.checkpoint.is_file():
            raise MirrorenvError(f"checkpoint '{self.checkpoint}': file not found (cannot resume)")

        base = load_scene(scene, defines, variant)
        sensors = base.sensors()
        if not sensors:
            raise MirrorenvError("scene: has no sensor (one sensor per reference view)")
        self.references = load_references(references, sensors)
        self.ref_tensors = [mi.TensorXf(r) for r in self.references]
        self.ref_norm = float(sum(float(np.square(r, dtype=np.float64).sum())
                                  for r in self.references))
        if self.ref_norm <= 0:
            raise MirrorenvError("references: all images are black; nothing to fit")

        if isinstance(integrator, mi.Integrator):
            self.integrator = integrator
            self.integrator_name = type(integrator).__name__
        elif integrator is None:
            self.integrator = base.integrator()
            if self.integrator is None:
                raise MirrorenvError("integrator: the scene has none; name one")
            self.integrator_name = type(self.integrator).__name__
        else:
            self.integrator = make_integrator(str(integrator))
            self.integrator_name = str(integrator)

        # Initial texels: a constant, the references' mean per channel (a mirror of
        # reflectance ~1 shows the environment at its own brightness).
        grid = self.layout.grid
        if init is None:
            mean = np.mean([r.reshape(-1, 3).mean(0) for r in self.references], 0)
            init = np.broadcast_to(np.maximum(mean, 1e-3 * max(mean.max(), 1e-6)), grid + (3,))
        init = np.asarray(init, np.float32)
        if init.ndim == 0:
            init = np.full(grid + (3,), float(init), np.float32)
        if init.shape != grid + (3,) or not np.all(np.isfinite(init)) or np.any(init <= 0):
            raise MirrorenvError(f"init: expected positive finite texels of shape {grid + (3,)}, "
                                 f"got {init.shape}")
        self.init = np.ascontiguousarray(init)

        self.scene = build_fit_scene(base, self.layout.emitter_dict(self.init))
        self.params = mi.traverse(self.scene)
        self.key = ENV_ID + ".data"
        if self.key not in self.params:
            raise MirrorenvError(f"parameterization '{parameterization}': the scene has no "
                                 f"parameter '{self.key}' to fit")
        self.eta_key = None
        self.eta0 = None
        if fit_ior is not None:
            self.eta0 = _positive_float(fit_ior, "fit_ior")
            if self.eta0 <= 1.0:
                raise MirrorenvError(f"fit_ior: initial IOR must be > 1, got {fit_ior!r}")
            self.eta_key = self._find_eta(ior_key)
        elif ior_key is not None:
            raise MirrorenvError("ior_key: given without fit_ior")
        self.base = base
        self.transport_requested = transport
        self.transport = self._choose_transport(transport, base)
        self.params.keep([k for k in (self.key, self.eta_key) if k is not None])

    def _choose_transport(self, transport, base):
        """``cached`` needs: an integrator with delta-chain semantics, no IOR fit (the
        chains would move), no emitter but the environment (the chains ignore area
        lights). Non-delta surfaces are found when the chains are traced."""
        why = None
        if self.integrator_name not in CACHEABLE_INTEGRATORS:
            why = f"integrator '{self.integrator_name}' is not one of {', '.join(CACHEABLE_INTEGRATORS)}"
        elif self.eta_key is not None:
            why = "fit_ior moves the refracted rays"
        elif any(not e.is_environment() for e in base.emitters()):
            why = "the scene has emitters other than the environment"
        if transport == "cached" and why:
            raise MirrorenvError(f"transport 'cached': not possible here: {why}")
        if transport == "auto":
            return "render" if why else "cached"
        return transport

    def _find_eta(self, ior_key):
        import mitsuba as mi
        # Differentiable parameters named '...eta' (a 'glass' bsdf's IOR)
        keys = [k for k in self.params.keys() if k.split(".")[-1] == "eta"
                and not (self.params.flags(k) & mi.ParamFlags.NonDifferentiable.value)]
        if ior_key is not None:
            if ior_key not in self.params:
                raise MirrorenvError(f"ior_key: the scene has no parameter '{ior_key}' "
                                     f"(differentiable IORs: {', '.join(keys) or 'none'})")
            return ior_key
        if not keys:
            raise MirrorenvError("fit_ior: the scene has no differentiable 'eta' parameter "
                                 "(a 'glass' bsdf)")
        if len(keys) > 1:
            raise MirrorenvError(f"fit_ior: several IOR parameters ({', '.join(keys)}); "
                                 "choose one with ior_key")
        return keys[0]

    # ----------------------------------------------------------------------------------
    def _seed(self, it: int, view: int) -> tuple[int, int]:
        # Distinct primal and gradient seeds (an unbiased gradient of the squared
        # error needs independent samples), deterministic in (seed, iteration, view) so
        # that a resumed run renders what an uninterrupted one would.
        base = ((self.seed * 1_000_003 + it) * len(self.references) + view) * 2
        return base & 0x7FFFFFFF, (base + 1) & 0x7FFFFFFF

    def footprints(self) -> np.ndarray:
        """Per-view texel footprints ``(K,) + grid`` in pixels: ``d(sum I_k)/dE`` averaged
        over the colour channels (independent of ``E``: the renders are linear in it),
        through the transport the fit uses, at ``mask_spp`` samples per pixel."""
        import drjit as dr
        import mitsuba as mi
        caches = None
        if self.transport == "cached":
            caches = self._trace_caches(10**6, self.mask_spp)   # may fall back to render
        out = []
        for k in range(len(self.references)):
            t = mi.TensorXf(np.ones(self.layout.grid + (3,), np.float32))
            dr.enable_grad(t)
            self.params[self.key] = self.layout.to_data(t)
            self.params.update()
            if caches is not None:
                img = caches[k].render_texels(t)
            else:
                s0, s1 = self._seed(10**6, k)
                img = mi.render(self.scene, self.params, integrator=self.integrator, sensor=k,
                                spp=self.mask_spp, seed=s0, seed_grad=s1)
            dr.backward(dr.sum(img.array), flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
            g = np.array(dr.grad(t)).reshape(self.layout.grid + (3,)).mean(-1)
            out.append(np.maximum(g, 0))
            dr.disable_grad(t)
        return np.stack(out)

    def _lr(self, it: int) -> float:
        # Exponential decay from lr to lr_final over the iterations: late steps average
        # over many Monte Carlo sample sets instead of chasing the last one.
        if self.lr_final == self.lr or self.iterations <= 1:
            return self.lr
        return self.lr * (self.lr_final / self.lr) ** (it / (self.iterations - 1))

    def _trace_caches(self, it: int, spp: int | None = None) -> list:
        # A fresh sample set: the seed of the iteration that draws it (resumes agree).
        sensors = self.scene.sensors()
        try:
            caches = [TransportCache(self.scene, sensors[k], spp or self.spp, self._seed(it, k)[0])
                      for k in range(len(sensors))]
            for c in caches:
                c.prepare_lookup(self.parameterization, self.layout.grid)
            return caches
        except MirrorenvError:
            if self.transport_requested == "cached":
                raise
            self.transport = "render"     # auto: a non-delta surface was found
            return None

    def _apply(self, z, eta_latent=None):
        import drjit as dr
        self.params[self.key] = self.layout.to_data(dr.exp(z))
        if eta_latent is not None:
            # eta = 1 + exp(w): an IOR above 1 by construction
            self.params[self.eta_key] = type(self.params[self.eta_key])(1.0 + dr.exp(eta_latent))
        self.params.update()

    def _prior(self, z):
        import drjit as dr
        import mitsuba as mi
        if not hasattr(self, "_pairs"):
            p = self.layout.neighbours().astype(np.int64)
            a = (p[:, 0:1] * 3 + np.arange(3)).ravel()
            b = (p[:, 1:2] * 3 + np.arange(3)).ravel()
            self._pairs = (mi.UInt32(a.astype(np.uint32)), mi.UInt32(b.astype(np.uint32)),
                           max(len(a), 1))
        ia, ib, n = self._pairs
        diff = dr.gather(mi.Float, z.array, ia) - dr.gather(mi.Float, z.array, ib)
        return dr.sum(dr.square(diff)) / n

    def run(self, progress=True) -> FitResult:
        """Optimize; returns a :class:`FitResult`. Writes only the checkpoint file."""
        import drjit as dr
        import mitsuba as mi
        from tqdm.auto import tqdm

        opt = mi.ad.Adam(lr=self.lr)
        start, losses, totals, eta_hist, footprint = 0, [], [], [], None
        z0 = np.log(self.init)
        if self.resume:
            ck = load_checkpoint(self.checkpoint, self)
            z0, start = ck["latent"], int(ck["iteration"])
            losses, totals = list(ck["losses"]), list(ck["total_losses"])
            eta_hist = list(ck["eta_history"])
            footprint = ck["footprint"]
        opt["latent"] = mi.TensorXf(np.asarray(z0, np.float32))
        if self.eta_key is not None:
            w0 = math.log(self.eta0 - 1.0) if not self.resume else float(ck["eta_latent"])
            opt["eta"] = mi.Float(w0)
        if self.resume:
            _restore_adam(opt, ck)

        if footprint is None:
            foot_views = self.footprints()
        else:
            foot_views = footprint
        foot = foot_views.sum(0)
        valid = self.layout.valid()
        observed = (foot >= self.observed_min) & (foot > 0) & valid
        omega = self.layout.solid_angles()
        view_frac = [float((omega * ((f >= self.observed_min) & (f > 0) & valid)).sum()
                           / omega.sum()) for f in foot_views]

        K = len(self.references)
        it_times, peak = [], None
        backend = dr.backend_v(mi.Float)
        caches = None
        t_start = time.perf_counter()
        bar = tqdm(total=self.iterations, initial=min(start, self.iterations), desc="fit",
                   unit="it", disable=not progress, dynamic_ncols=True, leave=False)
        try:
            for it in range(start, self.iterations):
                # Peak memory of one iteration (the second: the first compiles): the
                # allocation cache is flushed so that the watermark starts from what
                # is live.
                probe = it == min(start + 1, self.iterations - 1)
                dr.sync_thread()
                if probe:
                    dr.flush_malloc_cache()
                    dr.detail.malloc_clear_statistics()
                t0 = time.perf_counter()
                opt.set_learning_rate(self._lr(it))
                z = opt["latent"]
                w = opt["eta"] if self.eta_key is not None else None
                if self.transport == "cached" and (caches is None
                                                   or it % self.resample_every == 0):
                    caches = self._trace_caches(it - it % self.resample_every)
                if self.transport == "cached":
                    texels = dr.exp(z)         # no emitter update: the taps are cached
                else:
                    self._apply(z, w)
                data = mi.Float(0.0)
                for k in range(K):
                    s0, s1 = self._seed(it, k)
                    if self.transport == "cached":
                        img = caches[k].render_texels(texels)
                    else:
                        img = mi.render(self.scene, self.params, integrator=self.integrator,
                                        sensor=k, spp=self.spp, seed=s0, seed_grad=s1)
                    data = data + dr.sum(dr.square(img.array - self.ref_tensors[k].array))
                data = data / self.ref_norm
                total = data + self.smoothness * self._prior(z) if self.smoothness > 0 else data
                dr.backward(total)
                opt.step()
                l_data, l_total = float(data[0]), float(total[0])
                if not math.isfinite(l_total):
                    raise MirrorenvError(f"fit: the loss became {l_total} at iteration {it} "
                                         "(lower lr?)")
                losses.append(l_data)
                totals.append(l_total)
                if w is not None:
                    eta_hist.append(1.0 + math.exp(float(opt["eta"][0])))
                it_times.append(time.perf_counter() - t0)
                if probe:
                    dr.sync_thread()
                    peak = int(dr.detail.malloc_watermark(backend))
                bar.update(1)
                bar.set_postfix(loss=f"{l_data:.3e}", refresh=False)
                if self.checkpoint is not None and ((it + 1) % self.checkpoint_every == 0
                                                   or it + 1 == self.iterations):
                    save_checkpoint(self.checkpoint, self, opt, it + 1, losses, totals,
                                    eta_hist, foot_views)
        finally:
            bar.close()

        z = np.array(opt["latent"]).reshape(self.layout.grid + (3,))
        texels = np.exp(z).astype(np.float32)
        eta = None
        if self.eta_key is not None:
            eta = 1.0 + math.exp(float(opt["eta"][0]))
        # Leave the fitting scene holding the result (detached), for re-rendering.
        self.params[self.key] = self.layout.to_data(mi.TensorXf(texels))
        if self.eta_key is not None:
            self.params[self.eta_key] = type(self.params[self.eta_key])(eta)
        self.params.update()
        if self.checkpoint is not None and self.iterations == start and not self.resume:
            save_checkpoint(self.checkpoint, self, opt, start, losses, totals, eta_hist,
                            foot_views)
        return FitResult(parameterization=self.parameterization, resolution=self.resolution,
                         texels=texels, observed=observed, footprint=foot,
                         solid_angle=omega, valid=valid, losses=losses, total_losses=totals,
                         iterations=max(self.iterations, start),
                         seconds=time.perf_counter() - t_start, iteration_seconds=it_times,
                         peak_bytes=peak,
                         integrator=self.integrator_name, view_observed_fraction=view_frac,
                         transport=self.transport,
                         eta=eta, eta_history=eta_hist, scene=self.scene, key=self.key)


# ------------------------------------------------------------------------------------
# Checkpoints
# ------------------------------------------------------------------------------------

def _config(problem: FitProblem) -> dict:
    return {"parameterization": problem.parameterization, "resolution": problem.resolution,
            "views": len(problem.references), "fit_ior": problem.eta_key is not None}


def save_checkpoint(path, problem: FitProblem, opt, iteration, losses, totals, eta_hist,
                    footprints) -> Path:
    """Write a resumable checkpoint (``.npz``, atomically): the latent ``log E``, Adam's
    moments and step count, the iteration, the loss history and the footprints."""
    path = Path(path)
    st = _adam_state(opt, "latent")
    arrays = {
        "version": np.int64(CHECKPOINT_VERSION),
        "config": np.array(repr(sorted(_config(problem).items()))),
        "iteration": np.int64(iteration),
        "latent": np.array(opt["latent"]).reshape(problem.layout.grid + (3,)),
        "losses": np.asarray(losses, np.float64),
        "total_losses": np.asarray(totals, np.float64),
        "eta_history": np.asarray(eta_hist, np.float64),
        "footprint": np.asarray(footprints, np.float32),
    }
    if st is not None:
        arrays.update(adam_t=np.int64(st[0]), adam_m=st[1], adam_v=st[2])
    if problem.eta_key is not None:
        arrays["eta_latent"] = np.float64(float(opt["eta"][0]))
        se = _adam_state(opt, "eta")
        if se is not None:
            arrays.update(eta_adam_t=np.int64(se[0]), eta_adam_m=se[1], eta_adam_v=se[2])
    from .imageio import atomic_output
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return path


def load_checkpoint(path, problem: FitProblem) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` for the same problem
    (parameterization, resolution, view count, IOR fit); mismatches are errors."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            ck = {k: f[k] for k in f.files}
    except Exception as e:
        raise MirrorenvError(f"checkpoint '{path}': unreadable ({' '.join(str(e).split())})") from None
    if int(ck.get("version", -1)) != CHECKPOINT_VERSION:
        raise MirrorenvError(f"checkpoint '{path}': not a mirrorenv fit checkpoint "
                             f"(version {ck.get('version')})")
    want = repr(sorted(_config(problem).items()))
    have = str(ck["config"])
    if have != want:
        raise MirrorenvError(f"checkpoint '{path}': written for {have}, not {want}")
    if ck["latent"].shape != problem.layout.grid + (3,):
        raise MirrorenvError(f"checkpoint '{path}': latent of shape {ck['latent'].shape}, "
                             f"expected {problem.layout.grid + (3,)}")
    return ck


def _adam_state(opt, key):
    """``(t, m, v)`` of Dr.Jit's Adam for ``key`` as NumPy, or ``None`` if its internal
    layout (``state[key] = (value, promoted, lr, (t, m, v, v_max))``) differs."""
    try:
        extra = opt.state[key][3]
        t, m, v = extra[0], extra[1], extra[2]
        t = int(np.array(t).ravel()[0]) if not isinstance(t, int) else t
        return t, np.array(m), np.array(v)
    except Exception:
        return None


def _restore_adam(opt, ck) -> bool:
    ok = True
    for key, prefix in (("latent", "adam"), ("eta", "eta_adam")):
        if key not in opt.state or f"{prefix}_m" not in ck:
            continue
        try:
            value, promoted, lr, extra = opt.state[key]
            t, m, v, vmax = extra
            T = type(t)
            t_new = T(int(ck[f"{prefix}_t"])) if not isinstance(t, int) else int(ck[f"{prefix}_t"])
            m_new = type(m)(np.asarray(ck[f"{prefix}_m"], np.float32).ravel())
            v_new = type(v)(np.asarray(ck[f"{prefix}_v"], np.float32).ravel())
            opt.state[key] = (value, promoted, lr, (t_new, m_new, v_new, vmax))
        except Exception:
            ok = False     # unknown optimizer layout: resume with fresh moments
    return ok


# ------------------------------------------------------------------------------------
# The entry point
# ------------------------------------------------------------------------------------

def fit_environment(scene, references, parameterization: str = "cube", resolution: int = 32,
                    iterations: int = 200, lr: float = 0.05, spp: int = 4,
                    integrator="mirror", smoothness: float = 0.0, fit_ior=None,
                    checkpoint=None, resume: bool = False, progress: bool = True,
                    seed: int = 0, **options) -> FitResult:
    """Recover an environment map from K images of a known mirror or glass object.

    ``scene``: a scene (XML path or string, dict or ``mi.Scene``, see
    :func:`mirrorenv.load_scene`) with the known object and K sensors, one per view; its
    own environment, if any, is replaced. ``references``: K ``(H, W, 3)`` arrays or
    image paths, in sensor order, each of its sensor's film size (linear radiance).
    ``parameterization``: ``cube`` | ``sphere`` | ``latlong``, with ``resolution`` (cube:
    texels per face edge; sphere: image side; latlong: rows, ``2 x`` columns).
    ``iterations`` Adam steps of learning rate ``lr`` on ``log E`` (decaying
    exponentially to ``lr_final`` at the last step when given); ``spp`` samples per
    pixel per view and iteration; ``integrator``: a plugin name (``mirror``,
    ``envmapping``, stock ``prb`` ...), an ``mi.Integrator``, or ``None`` for the
    scene's. ``smoothness``: weight of the log-texel Laplacian prior. ``fit_ior``: an
    initial IOR (> 1) to fit the scene's single differentiable ``eta`` too (``ior_key=``
    picks one). ``checkpoint``: an ``.npz`` written every ``checkpoint_every`` iterations
    and at the end; ``resume=True`` continues from it up to ``iterations`` in total.

    ``transport``: ``render`` runs the integrator every iteration; ``cached`` traces
    the delta chains once per ``resample_every`` iterations (default 10) and then only
    evaluates the environment emitter on them (:class:`TransportCache`; exact for
    mirrors and smooth dielectrics lit by the environment alone, with the semantics
    of ``mirror``/``path``/``prb``); ``auto`` (default) uses ``cached`` where it
    applies (not with ``fit_ior``, area lights, other integrators, or non-delta
    surfaces) and ``render`` otherwise. ``FitResult.transport`` says which ran.

    Further options: ``init`` (initial texels, default the references' mean colour),
    ``observed_min`` (footprint in pixels for a texel to count as observed, default
    0.5), ``mask_spp`` (samples per pixel of the footprint pass, default
    ``max(spp, 16)``), ``checkpoint_every``, ``defines``, ``variant``.

    Every input is validated before any rendering (:class:`FitProblem`). Returns a
    :class:`FitResult`; nothing is written except the checkpoint.
    """
    problem = FitProblem(scene, references, parameterization=parameterization,
                         resolution=resolution, iterations=iterations, lr=lr, spp=spp,
                         integrator=integrator, smoothness=smoothness, fit_ior=fit_ior,
                         checkpoint=checkpoint, resume=resume, seed=seed, **options)
    return problem.run(progress=progress)


# ------------------------------------------------------------------------------------
# Re-rendering from new viewpoints
# ------------------------------------------------------------------------------------

def rerender_error(result: FitResult, truth_param: str, truth_texels, sensors, *,
                   spp: int = 16, integrator=None, seed: int = 1) -> dict:
    """Render the fitted scene from new ``sensors`` (``mi.Sensor`` objects or sensor
    dictionaries) with the fitted map and with the true one (``truth_param``,
    ``truth_texels``) and compare them, with the same seed (so only the maps differ).

    Pixels are weighted by how much of what they see is observed: the fitted scene is
    also rendered with the observed mask as its environment and with a white one; a
    pixel counts as observed where the two agree to 1 %. Returns ``{"rel_rmse_all",
    "rel_rmse_observed", "psnr_observed", "observed_pixel_fraction"}`` over all views.
    """
    import mitsuba as mi
    if result.scene is None:
        raise MirrorenvError("rerender_error: the result carries no scene")
    integ = integrator if integrator is not None else result.integrator
    if isinstance(integ, str):
        from .api import make_integrator
        integ = make_integrator(integ)
    lay = layout(result.parameterization, result.resolution)
    truth_lay = layout(truth_param, _resolution_of(truth_param, np.shape(truth_texels)))
    sensor_objs = [s if isinstance(s, mi.Sensor) else mi.load_dict(s) for s in sensors]

    def scene_with(env_dict):
        d = {"type": "scene"}
        for i, s in enumerate(sensor_objs):
            d[f"view{i}"] = s
        for i, s in enumerate(result.scene.shapes()):
            d[f"shape{i}"] = s
        d[ENV_ID] = dict(env_dict, id=ENV_ID)
        out = mi.load_dict(d)
        _tell_bounds(out)
        return out

    ones = np.ones(lay.grid + (3,), np.float32)
    mask = np.repeat(result.observed[..., None], 3, -1).astype(np.float32)
    # a zero texel would break emitter importance sampling of some plugins: floor it
    mask = np.maximum(mask, 1e-6)
    scenes = {"fit": scene_with(lay.emitter_dict(result.texels)),
              "truth": scene_with(truth_lay.emitter_dict(np.asarray(truth_texels, np.float32))),
              "mask": scene_with(lay.emitter_dict(mask)),
              "ones": scene_with(lay.emitter_dict(ones))}
    imgs = {k: [np.array(mi.render(s, integrator=integ, sensor=i, spp=spp, seed=seed))[..., :3]
                for i in range(len(sensor_objs))] for k, s in scenes.items()}
    est = np.stack(imgs["fit"])
    tru = np.stack(imgs["truth"])
    cover = np.stack(imgs["mask"]).mean(-1) / np.maximum(np.stack(imgs["ones"]).mean(-1), 1e-12)
    seen = cover > 0.99
    out = {"rel_rmse_all": relative_rmse(est, tru),
           "observed_pixel_fraction": float(seen.mean())}
    if seen.any():
        out["rel_rmse_observed"] = relative_rmse(est, tru, mask=seen)
        out["psnr_observed"] = psnr(est, tru, mask=seen)
    else:
        out["rel_rmse_observed"] = float("nan")
        out["psnr_observed"] = float("nan")
    return out
