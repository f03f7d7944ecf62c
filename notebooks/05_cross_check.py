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
# # Cross-check: our integrators against stock `path`
#
# In a scene made only of mirrors and glass lit by an environment, the light paths the
# project's `mirror` integrator follows (`E S* L`: camera, a chain of specular
# reflections and refractions, the environment) are *all* the paths there are, and
# Mitsuba's stock `path` integrator follows exactly the same ones: a delta BSDF gets no
# emitter sampling, so there is nothing to weight by MIS. With the same depth limit
# (`mirror`'s `max_depth` bounces = `path`'s `max_depth + 1` vertices) and no Russian
# roulette, both are unbiased estimators of the same image. This notebook checks that:
#
# 1. the error of `mirror` against a high-sample `path` reference falls as
#    `spp^(-1/2)` (slope -1/2 on a log-log plot) down to the smallest error measured,
#    as it must if it converges to the same image: a bias would flatten the curve (a
#    truncated `path` is shown as the negative control);
# 2. at high spp the mean difference of the two images is within its Monte Carlo error;
# 3. `envmapping`, exact for a single convex mirror in an environment (its reflected ray
#    can hit nothing else), agrees with `path` there too.
#
# `QUALITY` sets the image size and samples (0 for CI).

# %%
QUALITY = 0          # 0: CI (64 px, up to 128 spp, reference 2 x 1024); 1: 128 px, 2 x 4096
RES = [64, 128][QUALITY]
SPPS = [1, 2, 4, 8, 16, 32, 64, 128]   # the convergence sweep
SEEDS = [4, 8][QUALITY]                # independent renders per spp
SPP_REF = [1024, 4096][QUALITY]        # per half of the reference (two halves)
MAX_DEPTH = 16
HDRI = "hdri/courtyard.exr"   # bundled (Mitsuba's file resolver, any folder); the HDRI with the lowest peak (sun ~50)
EXPOSURE = 0.5                                  # display only

# %%
import time
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv.tools import compare as cmp
from mirrorenv.io.images import linear_to_srgb
from mirrorenv.tools.lecture import MIRROR, sensor as lecture_sensor   # shared by the notebooks

T = mi.ScalarTransform4f
def sensor(origin, target, fov):
    # box filter: every sample lands in one pixel, so pixels are independent
    return lecture_sensor(origin, target, fov, res=RES, spp=1)
scene = mirrorenv.load_scene({
    "type": "scene", "sensor": sensor([0, 1.5, 5], [0, 0, 0], 40),
    "env": {"type": "envmap", "filename": HDRI},
    "mirror_ball": {"type": "sphere", "center": [-1.1, 0, 0], "radius": 0.9, "bsdf": MIRROR},
    "glass_ball": {"type": "sphere", "center": [1.0, 0, 0.3], "radius": 0.8,
                   "bsdf": {"type": "glass", "eta": 1.5}},
    "mirror_cube": {"type": "cube", "bsdf": MIRROR,
                    "to_world": T().translate([0, -0.2, -1.6]).rotate([0, 1, 0], 30).scale(0.6)},
    "gold_floor": {"type": "rectangle", "bsdf": {"type": "conductor", "material": "Au"},
                   "to_world": T().translate([0, -0.9, 0]).rotate([1, 0, 0], -90).scale(3)},
})
# filter="none": point lookups, as stock path reads the environment
ours = mi.load_dict({"type": "mirror", "max_depth": MAX_DEPTH, "filter": "none"})
stock = mi.load_dict({"type": "path", "max_depth": MAX_DEPTH + 1, "rr_depth": 10 * MAX_DEPTH})
control = mi.load_dict({"type": "path", "max_depth": 3, "rr_depth": 10 * MAX_DEPTH})  # biased

CHUNK = 256
def render(sc, integrator, spp, seed):
    # mi.render in chunks of at most CHUNK spp; chunk c of seed s uses seed 1000 s + c,
    # so distinct seeds never share a random stream (same-seed renders of two
    # integrators would share their camera samples and be correlated)
    img, done, c = 0.0, 0, 0
    while done < spp:
        n = min(CHUNK, spp - done)
        img = img + np.array(mi.render(sc, integrator=integrator, spp=n, seed=1000 * seed + c)) * (n / spp)
        done, c = done + n, c + 1
    return img
def noise_pair(x1, x2):
    # Average of two renders and its per-pixel, per-channel noise sigma (5 x 5 window):
    # the channels of this orange-lit image differ 3x in noise.
    return cmp.noise_from_pair(x1, x2)
print(mi.variant(), [s.id() for s in scene.shapes()])

# %% [markdown]
# ## 1. The two images at high spp
#
# Each is rendered twice with different seeds (`SPP_REF` spp each): the average is the
# image and the difference its per-pixel noise (the rule of `mirrorenv.tools.compare`, per
# channel: `noise_pair` above).

# %%
t0 = time.perf_counter()
ref_pair = [render(scene, stock, SPP_REF, s) for s in (1, 2)]
t_stock = time.perf_counter() - t0
t0 = time.perf_counter()
ours_pair = [render(scene, ours, SPP_REF, s) for s in (3, 4)]
t_ours = time.perf_counter() - t0
ref, ref_sigma = noise_pair(*ref_pair)
hi, hi_sigma = noise_pair(*ours_pair)
stats = cmp.compare_images(hi, ref, hi_sigma, ref_sigma)
# The null case: a second stock render against the reference. The per-pixel rule's
# false-positive rate depends on the image (noise that changes from pixel to pixel,
# e.g. at sun glints, fools the pooled estimate), so we measure it here.
null = noise_pair(*[render(scene, stock, SPP_REF, s) for s in (9, 10)])
null_stats = cmp.compare_images(null[0], ref, null[1], ref_sigma)
print(f"{RES}x{RES}, 2 x {SPP_REF} spp: stock path {t_stock:.2f} s, mirror {t_ours:.2f} s")
print(cmp.summary(stats, "mirror", "path"))
print(f"null case, path vs path: {100 * null_stats['frac_beyond_noise']:.2f} % of pixels beyond noise")
fig, ax = plt.subplots(1, 3, figsize=(12, 4.2))
ax[0].imshow(linear_to_srgb(EXPOSURE * hi)); ax[0].set_title("mirror (ours)")
ax[1].imshow(linear_to_srgb(EXPOSURE * ref)); ax[1].set_title("path (stock)")
h = ax[2].imshow(((hi - ref) / np.sqrt(hi_sigma ** 2 + ref_sigma ** 2)).mean(-1),
                 cmap="coolwarm", vmin=-4, vmax=4)
ax[2].set_title("(mirror - path) / noise σ, channel mean"); fig.colorbar(h, ax=ax[2], fraction=0.046)
for a in ax: a.axis("off")
plt.show()

# Mean difference over the image, per channel, against its Monte Carlo error: pixels
# are independent (box filter, distinct seeds), so the variance of the mean is the
# sum of the per-pixel variances over P^2.
P = RES * RES
mean_diff = (hi - ref).mean((0, 1))
mean_se = np.sqrt((hi_sigma ** 2 + ref_sigma ** 2).sum((0, 1))) / P
level = ref.mean((0, 1))
print("mean difference per channel:", np.round(mean_diff, 5), "± (1 sigma)", np.round(mean_se, 5),
      "; image mean", np.round(level, 4))

# %% [markdown]
# ## 2. Error against samples per pixel
#
# For each `spp` in `SPPS`, `SEEDS` independent `mirror` renders are compared with the
# `path` reference `R`. If `mirror` converges to the same image `mu`, the expected mean
# squared error over pixels is
#
#     E[(m_spp - R)^2] = V / spp + E[(R - mu)^2],
#
# the first term `mirror`'s variance, the second the reference's own noise, which is
# estimated from its two halves (the mean of `ref_sigma^2`) and subtracted. What is
# left falls as `1/spp`, its square root (the RMSE) as `spp^(-1/2)`. A bias `b` would add
# `b^2` and flatten the curve at high spp. We fit the slope of `log RMSE` against
# `log spp` by weighted least squares, with each point's standard error from the scatter
# of its squared errors over the `RES^2 x SEEDS` pixels, and propagate those to the
# slope's standard error.
#
# The same sweep is run for the stock `path` itself (new seeds; the reference is
# independent of it) and, as a negative control, for `path` truncated at 2 bounces
# (`max_depth = 3`), which misses the longer chains and so converges to another image.

# %%
ref_var = float((ref_sigma ** 2).mean())          # E[(R - mu)^2], per channel and pixel

def sweep(integrator, seed0):
    mse, se = [], []
    for i, spp in enumerate(SPPS):
        e2 = np.stack([(render(scene, integrator, spp, seed0 + 100 * i + k) - ref) ** 2
                       for k in range(SEEDS)]).mean(-1)      # (SEEDS, H, W), channel mean
        mse.append(e2.mean() - ref_var)
        se.append(e2.std() / np.sqrt(e2.size))
    return np.array(mse), np.array(se)

def fit_slope(mse, se):
    # weighted least squares of y = log RMSE = log(mse)/2 against x = log spp;
    # sigma_y = se / (2 mse) (first order)
    x = np.log(SPPS)
    y = 0.5 * np.log(np.maximum(mse, 1e-30))
    w = (2 * mse / se) ** 2
    X = np.stack([np.ones_like(x), x], -1)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ X.T @ (w * y)
    return beta[1], np.sqrt(cov[1, 1]), beta[0]

t0 = time.perf_counter()
curves = {"mirror (ours)": sweep(ours, 10_000), "path (stock)": sweep(stock, 20_000),
          "path, max_depth 3 (control)": sweep(control, 30_000)}
print(f"sweep: {time.perf_counter() - t0:.1f} s")
fits = {k: fit_slope(*v) for k, v in curves.items()}
fig, ax = plt.subplots(1, 1, figsize=(6.5, 4.6))
for (k, (mse, se)), col in zip(curves.items(), ("tab:blue", "tab:green", "tab:red")):
    slope, sd, icpt = fits[k]
    rmse = np.sqrt(np.maximum(mse, 1e-30))
    ax.errorbar(SPPS, rmse, yerr=0.5 * se / np.sqrt(np.maximum(mse, 1e-30)), fmt="o", color=col,
                ms=4, label=f"{k}: slope {slope:.3f} ± {sd:.3f}")
    ax.plot(SPPS, np.exp(icpt) * np.array(SPPS, float) ** slope, color=col, lw=0.8)
rm0 = np.sqrt(curves["mirror (ours)"][0][0])
ax.plot(SPPS, rm0 * np.array(SPPS, float) ** -0.5, "k--", lw=0.8, label="slope -1/2")
ax.set_xscale("log"); ax.set_yscale("log")
ax.set_xlabel("samples per pixel"); ax.set_ylabel("RMSE against the path reference")
ax.legend(fontsize=8); plt.show()
for k, (slope, sd, _) in fits.items():
    print(f"{k:28s} slope {slope:+.4f} ± {sd:.4f}")

# %% [markdown]
# ## 3. `envmapping` on a single mirror sphere
#
# One mirror sphere in the environment: its reflected rays escape, so looking `E(r)` up
# (environment mapping) is exact and `envmapping` must agree with `path` up to noise.

# %%
single = mirrorenv.load_scene({"type": "scene", "sensor": sensor([0, 0, 4], [0, 0, 0], 36),
                               "env": {"type": "envmap", "filename": HDRI},
                               "ball": {"type": "sphere", "bsdf": MIRROR}})
em_integrator = mi.load_dict({"type": "envmapping", "filter": "none"})
SPP_EM = SPP_REF // 4
em, em_sigma = noise_pair(*[render(single, em_integrator, SPP_EM, s) for s in (5, 6)])
pt, pt_sigma = noise_pair(*[render(single, stock, SPP_EM, s) for s in (7, 8)])
em_stats = cmp.compare_images(em, pt, em_sigma, pt_sigma)
pt2 = noise_pair(*[render(single, stock, SPP_EM, s) for s in (11, 12)])
em_null = cmp.compare_images(pt2[0], pt, pt2[1], pt_sigma)
em_mean_diff = (em - pt).mean((0, 1))
em_mean_se = np.sqrt((em_sigma ** 2 + pt_sigma ** 2).sum((0, 1))) / P
print(cmp.summary(em_stats, "envmapping", "path"))
print("mean difference per channel:", np.round(em_mean_diff, 5), "± (1 sigma)", np.round(em_mean_se, 5))
print(f"null case, path vs path: {100 * em_null['frac_beyond_noise']:.2f} % of pixels beyond noise")

# %% [markdown]
# ## Conclusions
#
# The tolerances:
#
# * the slope: the fitted slope of `mirror` must be within 4 standard errors of -1/2
#   (its standard error comes from the scatter of the squared errors, above), and that
#   standard error must be small (< 0.02) for the test to mean something. The reference
#   noise left after the subtraction is ~`sqrt(2 / (RES^2 SEEDS))` of `ref_var`, itself
#   `max(SPPS) / (2 SPP_REF)` = 6 % of the last point's MSE: far below its error bar;
# * the mean difference: within 4 standard errors per channel (a false alarm
#   probability of ~2e-4 for each of three channels);
# * the per-pixel rule (`mirrorenv.tools.compare`, k = 4, here with 25 pooled samples per
#   channel) would flag ~0.15 % of the pixels of two renders of the same image if the
#   noise were the same over each 5 x 5 window; where it is not (glints of the sun) it
#   flags more. So the fraction is compared with the null case measured above (a second
#   `path` render against the reference): at most twice it, plus 0.5 % (about 20 pixels
#   at 64 x 64, the scatter of such a count).

# %%
slope, sd, _ = fits["mirror (ours)"]
assert sd < 0.02 and abs(slope + 0.5) < 4 * sd, (slope, sd)
# The stock path converges at the same rate; the truncated path does not (it converges
# to another image: its error stops falling), so the test can tell.
p_slope, p_sd, _ = fits["path (stock)"]
assert abs(p_slope + 0.5) < 4 * p_sd
c_slope, c_sd, _ = fits["path, max_depth 3 (control)"]
assert c_slope > -0.5 + 10 * sd, c_slope
# At high spp the two images agree: mean difference within Monte Carlo error, and
# almost no pixel beyond noise.
assert np.all(np.abs(mean_diff) < 4 * mean_se), (mean_diff, mean_se)
assert stats["frac_beyond_noise"] < 2 * null_stats["frac_beyond_noise"] + 0.005
# envmapping on one mirror sphere is the same image as path.
assert np.all(np.abs(em_mean_diff) < 4 * em_mean_se)
assert em_stats["frac_beyond_noise"] < 2 * em_null["frac_beyond_noise"] + 0.005
print(f"mirror vs path: error slope {slope:.3f} ± {sd:.3f} (expected -0.5; the truncated control "
      f"{c_slope:.3f}); mean difference {np.abs(mean_diff / level).max():.2%} of the image mean, "
      f"{np.abs(mean_diff / mean_se).max():.1f} sigma at most; "
      f"{100 * stats['frac_beyond_noise']:.2f} % of pixels beyond noise (path vs path: "
      f"{100 * null_stats['frac_beyond_noise']:.2f} %)")
print(f"envmapping vs path on a single mirror sphere: {np.abs(em_mean_diff / em_mean_se).max():.1f} sigma "
      f"at most, {100 * em_stats['frac_beyond_noise']:.2f} % of pixels beyond noise (path vs path: "
      f"{100 * em_null['frac_beyond_noise']:.2f} %)")
print(f"time at 2 x {SPP_REF} spp, {RES}x{RES}: mirror {t_ours:.2f} s, path {t_stock:.2f} s")
