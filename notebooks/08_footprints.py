# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Ray footprints: filtered environment lookups from one sample
#
# A small mirror ball reflects the whole environment into a few pixels: each pixel
# sees a cone of directions many texels wide (*minification*). A point lookup at one
# jittered ray per sample picks one texel of that cone at random: noise that only many
# samples per pixel average away.
#
# With `filter="footprint"` (the default of `mirror` and `envmapping`), every camera
# ray carries its *ray differentials* (Igehy 1999, "Tracing Ray Differentials"): the
# change of its origin and direction per pixel step, from Mitsuba's
# `Sensor.sample_ray_differential`, scaled to the sample's share of the pixel. The
# `spp` samples of a pixel sit at the centres of a grid of `spp` sub-pixel strata
# (at 1 spp the pixel centre, as a rasterizer samples), and each one's differentials
# span its stratum (`1/sqrt(spp)` of a pixel for square `spp`): the filter does the
# integral over the stratum, so jittering the sample inside it would only add noise
# (and blur twice). At a mirror they transfer as
#
# * `dp' = dp + t dd + (dt) d`, `dt = -((dp + t dd) . n) / (d . n)` (to the hit),
# * `dr = dd - 2 [(d . n) dn + (dd . n + d . dn) n]` (reflection), with
#   `dn = (I - n n^T) dp' / R` on a sphere of radius `R`,
#
# and similarly through refraction (`mirrorenv.rendering.footprint`). Where the ray
# escapes, the direction differentials `dd_dx`, `dd_dy` span the footprint; the
# emitter's `eval_footprint` filters its mip pyramid over it.
#
# This notebook shows a minified mirror ball with point lookups, filtered lookups and a
# 1024-spp reference; the mip level each pixel reads; and the error against spp on
# log-log axes for both, with their slopes. `QUALITY` sets the sizes (0 for CI).

# %%
QUALITY = 0          # 0: CI; 1: larger image and reference
RES = [64, 128][QUALITY]            # image width = height
REF_SPP = [256, 1024][QUALITY]      # reference samples per pixel (filter="none")
SPPS = [1, 2, 4, 8, 16, 32, 64]     # the error-vs-spp sweep
FACE = 128                           # cube-map face size (the HDRI converted)
HDRI = "courtyard"                   # a bundled HDRI, by name (mirrorenv.data.hdri)

# %%
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import data
from mirrorenv.io.images import read_image, linear_to_srgb
from mirrorenv.tools.convert import convert

faces = convert(read_image(str(data.hdri(HDRI))), "latlong", "cube", size=FACE, samples=2, progress=False)
print(mi.variant(), faces.shape)

# %% [markdown]
# ## The scene: a mirror ball seen small
#
# The ball (radius 1, 20 degree field of view from distance 12) fills about half the
# image width; the whole sphere of directions lands in its disk, so each pixel on it
# covers tens of texels of the 128^2 faces.


# %%
def scene(res=RES):
    return mirrorenv.load_scene({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 20,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 12], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "env": {"type": "cubemap", "data": mi.TensorXf(faces)},
        "ball": {"type": "sphere", "radius": 1.0,
                 "bsdf": {"type": "conductor", "material": "none"}}})


sc = scene()


def render(filter_, spp, seed=0):
    integ = mi.load_dict({"type": "envmapping", "filter": filter_})
    return mirrorenv.render(sc, integrator=integ, spp=spp, seed=seed, numpy=True,
                            progress=False)[..., :3].astype(np.float64)


reference = np.mean([render("none", REF_SPP // 4, seed=100 + i) for i in range(4)], axis=0)
point1, filtered1 = render("none", 1), render("footprint", 1)

# Pixels on the ball (the background is the environment seen directly: no minification).
ys, xs = np.mgrid[0:RES, 0:RES]
c = (RES - 1) / 2
r_ball = RES / 2 / np.sqrt(12 ** 2 - 1) / np.tan(np.radians(10))   # apparent radius, px
on_ball = np.hypot(xs - c, ys - c) < r_ball - 1.5                    # away from the rim

def rmse(a, mask=on_ball):
    return float(np.sqrt(np.mean((a - reference)[mask] ** 2)))

fig, ax = plt.subplots(1, 3, figsize=(12, 4.2))
for a, (img, title) in zip(ax, ((point1, f"point lookups, 1 spp\nRMSE {rmse(point1):.3f}"),
                                (filtered1, f"footprint, 1 spp\nRMSE {rmse(filtered1):.3f}"),
                                (reference, f"reference, {REF_SPP} spp, point"))):
    a.imshow(np.clip(linear_to_srgb(img), 0, 1))
    a.set_title(title)
    a.axis("off")
fig.suptitle("A minified mirror ball in a cube-mapped HDRI (envmapping); RMSE on the ball")
plt.tight_layout()

# %% [markdown]
# ## The mip level each pixel reads
#
# The emitter's level of detail for each escaped ray, from its footprint (the
# mirrorenv emitters' rule, `mirrorenv.forms.pyramid.footprint_count`: the taps are a
# grid, up to `anisotropy` along the footprint's major axis and 2 across a minified
# minor axis, each read at the level of the grid's spacing in texels, `log2` of
# `max(minor / 2, major / anisotropy)`). A probe emitter returns that level instead of the
# radiance: on the ball it grows towards the rim, where the sphere's curvature spreads
# a pixel's rays widest; the background is read near level 0.

# %%
from mirrorenv.forms import pyramid
from mirrorenv.rendering import envemitter


class LevelProbe(envemitter.environment_emitter()):
    """A cube-map emitter whose filtered lookup returns the mip level it would read."""
    FORM = "cube"

    def eval_footprint(self, d_world, dd_dx, dd_dy, active=True, wavelengths=None):
        lam = pyramid.footprint_count(self.form, self._local(d_world), self._local(dd_dx),
                                      self._local(dd_dy))[0]
        return dr.select(active, mi.Spectrum(dr.maximum(lam, 0.0)), 0.0)


mi.register_emitter("level_probe", lambda props: LevelProbe(props))
probe_scene = mirrorenv.load_scene({"type": "scene", "sensor": sc.sensors()[0],
                                    "ball": sc.shapes()[0],
                                    "env": {"type": "level_probe", "data": mi.TensorXf(faces)}})
levels = mirrorenv.render(probe_scene, integrator=mi.load_dict({"type": "envmapping"}), spp=1,
                          numpy=True, progress=False)[..., 0]
n_levels = int(np.log2(FACE)) + 1
fig, ax = plt.subplots(figsize=(5.5, 4.5))
im = ax.imshow(levels, cmap=plt.get_cmap("viridis", n_levels), vmin=-0.5, vmax=n_levels - 0.5)
fig.colorbar(im, ax=ax, label="mip level read (0 = the 128^2 faces)", ticks=range(n_levels))
ax.set_title("Level of detail of each pixel's lookup (1 spp)")
ax.axis("off")
print(f"levels on the ball: median {np.median(levels[on_ball]):.1f}, "
      f"max {levels[on_ball].max():.1f}; background median {np.median(levels[~on_ball]):.1f}")

# %% [markdown]
# ## Error against samples per pixel
#
# Point lookups are plain Monte Carlo: the RMSE falls as `spp^-1/2` (slope -0.5 on
# log-log axes). Filtered lookups start far lower, since a sample already averages its
# stratum; what is left is the filter's bias (its kernel is not the stratum's box),
# which shrinks with the strata as `spp` grows, so the estimate tends to the
# unfiltered one; at high spp the reference's own noise (`REF_SPP`) is the floor.

# %%
err = {f: [np.mean([rmse(render(f, s, seed=10 + k)) for k in range(2)]) for s in SPPS]
       for f in ("none", "footprint")}
slopes = {f: np.polyfit(np.log(SPPS), np.log(e), 1)[0] for f, e in err.items()}
fig, ax = plt.subplots(figsize=(6, 4.5))
for f, label in (("none", "point lookups"), ("footprint", "footprint (filtered)")):
    ax.loglog(SPPS, err[f], "o-", label=f"{label}: slope {slopes[f]:.2f}")
ax.loglog(SPPS, err["none"][0] / np.sqrt(SPPS), "k:", label="spp^-1/2")
ax.set_xlabel("samples per pixel")
ax.set_ylabel(f"RMSE on the ball vs {REF_SPP} spp")
ax.set_title("Error against spp (envmapping, minified mirror ball)")
ax.legend()
ax.grid(True, which="both", alpha=0.3)
print("RMSE, point:    " + ", ".join(f"{e:.4f}" for e in err["none"]))
print("RMSE, filtered: " + ", ".join(f"{e:.4f}" for e in err["footprint"]))

# %% [markdown]
# What the figures must show: filtered lookups lower the single-sample error on the
# ball below that of 16 point samples, and point lookups fall at Monte Carlo's rate.
# (The bias of the filter is a blur of about a pixel at 1 spp; `bench/bench_footprint.py`
# measures it against the targets of issue 24 on mirrors and glass.)

# %%
assert err["footprint"][0] < err["none"][SPPS.index(16)]
assert -0.65 < slopes["none"] < -0.35
assert levels[on_ball].max() > 2 and np.median(levels[~on_ball]) < 1.0
print(f"1 spp on the ball: filtered RMSE {err['footprint'][0]:.4f} = "
      f"{err['footprint'][0] / err['none'][0]:.2f} x the point lookups'; slopes: point "
      f"{slopes['none']:.2f}, filtered {slopes['footprint']:.2f}")
