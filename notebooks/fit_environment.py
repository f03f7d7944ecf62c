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
# # Recovering an environment map from images of a mirror object
#
# Given K images of a **known mirror object** (a sphere, the Utah teapot) and the cameras
# that took them, `mirrorenv.fitting.fit_environment` recovers the environment the object
# reflects: it renders the object with a differentiable integrator (`mirror`), compares with
# the references, and runs Adam on the **logarithm** of the texels (so they stay positive).
# Texels that no view sees are *not* filled in: they are marked unobserved (alpha 0 in
# the saved map).
#
# This notebook shows, on a real HDRI shrunk to a small cube map (the ground truth):
#
# 1. the recovered maps for K = 1, 2, 4 views of a mirror sphere and of the teapot, next
#    to the truth, with the unobserved directions greyed out;
# 2. PSNR over the **observed** directions and the re-render error from **new** viewpoints;
# 3. cube versus sphere versus lat-long forms of about the same texel count,
#    and what the sphere map's rim (the direction straight behind the ball, `-z`) does to
#    the fit;
# 4. fitting the IOR of a glass ball together with the map, and when it is identifiable.
#
# `QUALITY = 0` is the CI size (small maps and images, well under a minute and a half);
# `QUALITY = 1` is the size of the issue (64x64 faces, 256x256 views, 300 iterations;
# minutes on a GPU, long on a CPU). The conclusions at the end are computed from the
# numbers above them and checked with `assert`s.

# %%
QUALITY = 0   # 0: CI size; 1: the issue's size (64x64 faces, 256x256 views, 300 iterations)

N     = [12, 64][QUALITY]      # cube face size of the truth and of the cube fits
RES   = [40, 256][QUALITY]    # reference image size
ITERS = [60, 300][QUALITY]    # Adam iterations
LR    = [0.15, 0.05][QUALITY] # learning rate on log texels ...
LR_FINAL = [0.05, 0.005][QUALITY]  # ... decaying exponentially to this
LEVELS = [1, 3][QUALITY]      # coarse-to-fine levels (3, the default, pays off over 300 iterations)
SPP   = 4                     # samples per pixel per view and iteration
HDRI  = "courtyard"           # Poly Haven, CC0 (mirrorenv/data/hdri)

# %%
import math, time
from pathlib import Path
import numpy as np
import matplotlib.pyplot as plt
import mitsuba as mi
import mirrorenv
from mirrorenv.tools import convert
from mirrorenv.io import cubelayouts
from mirrorenv import read_image
from mirrorenv import fitting as fit

hdri = read_image(mirrorenv.data.hdri(HDRI))[..., :3]             # bundled, by name
truth = convert.convert(hdri, "latlong", "cube", size=N, progress=False)  # (6, N, N, 3)
print("truth cube map", truth.shape, f"max {truth.max():.1f}, mean {truth.mean():.3f}")

def tonemap(x):
    return np.clip(x / (1 + x), 0, 1) ** (1 / 2.2)       # Reinhard, for display only

def show_cube(ax, faces, observed=None, title=""):
    rgb = tonemap(faces)
    if observed is not None:                             # unobserved: grey
        rgb = np.where(observed[..., None], rgb, 0.5)
    ax.imshow(cubelayouts.join_layout(rgb, "cross_h", fill=1.0), interpolation="nearest")
    ax.set_title(title, fontsize=8); ax.axis("off")

fig, ax = plt.subplots(figsize=(4, 3)); show_cube(ax, truth, title=f"truth: {HDRI}, {N}x{N} per face")


# %% [markdown]
# ## Scenes: a mirror sphere and the mirror teapot, K cameras around each
#
# The cameras sit on a circle around the object (20 degrees above its equator); K = 1, 2, 4
# use the first 1, 2, 4 of four cameras spread over 360 degrees, so that each larger set
# contains the smaller. The references are rendered from the truth map with the same
# integrator at 64 spp.

# %%
def sensor(origin, target, fov):
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}}}

OBJECTS = {
    "sphere": dict(shape={"type": "sphere"}, target=[0, 0, 0], dist=4.0, fov=32.0),
    "teapot": dict(shape={"type": "ply", "filename": str(mirrorenv.data.scenes_dir() / "meshes/teapot.ply")},
                   target=[0, 1.2, 0], dist=8.0, fov=34.0),
}

def scene(obj, azimuths, elevation=20.0):
    o = OBJECTS[obj]
    d = {"type": "scene",
         "object": dict(o["shape"], bsdf={"type": "conductor", "material": "none"})}
    el = math.radians(elevation)
    for k, az in enumerate(azimuths):
        a = math.radians(az)
        t = o["target"]
        d[f"view{k}"] = sensor([t[0] + o["dist"] * math.cos(el) * math.sin(a),
                                t[1] + o["dist"] * math.sin(el),
                                t[2] + o["dist"] * math.cos(el) * math.cos(a)], t, o["fov"])
    return d

AZ = [30.0, 210.0, 120.0, 300.0]          # K views = the first K of these
truth_scene = {}
def references(obj, K):
    base = mirrorenv.load_scene(scene(obj, AZ[:K]))
    sc = fit.build_fit_scene(base, fit.forms.get("cube", N).emitter_dict(truth))
    integ = mi.load_dict({"type": "mirror"})
    return [np.array(mi.render(sc, integrator=integ, sensor=k, spp=64, seed=100 + k))
            for k in range(K)]


# %% [markdown]
# ## Fits for K = 1, 2, 4 views
#
# Each fit starts from a constant map (the references' mean colour). The observed mask is
# the gradient footprint: texel `t` is observed when the views put a total pixel weight of
# at least 0.5 pixel on it (`d(sum of pixels)/dE_t`, one reverse-mode pass).
#
# The fits here spell out their settings (relative squared error, no prior, at
# `QUALITY = 0` full resolution throughout, and without the sun component and energy
# term that the last section is about), so that the comparisons below change one thing
# at a time; `FitConfig`'s defaults (log-L1 loss, a prior of 0.01, three coarse-to-fine
# levels, the sun component, measured by `bench/bench_fit.py`) are described in the
# fitting guide.

# %%
init = lambda refs: np.broadcast_to(np.mean([r.reshape(-1, 3).mean(0) for r in refs], 0), truth.shape)
new_views = {obj: [scene(obj, [75.0, 255.0], elevation=35.0)[f"view{i}"] for i in range(2)]
             for obj in OBJECTS}
results, rows = {}, []
t_start = time.perf_counter()
for obj in OBJECTS:
    for K in (1, 2, 4):
        refs = references(obj, K)
        r = fit.fit_environment(scene(obj, AZ[:K]), refs, form="cube", resolution=N,
                                iterations=ITERS, lr=LR, lr_final=LR_FINAL, spp=SPP,
                                coarse_to_fine=LEVELS, loss="l2rel", smoothness=0.0,
                                init_iterations=0, energy_weight=0.0,
                                integrator="mirror", progress=False)
        w, m = r.solid_angle, r.observed
        rr = fit.rerender_error(r, "cube", truth, new_views[obj], scene=scene(obj, AZ[:K]),
                                spp=16, integrator="mirror")
        results[obj, K] = r
        rows.append(dict(obj=obj, K=K, observed=r.observed_fraction,
                         psnr=fit.psnr(r.texels, truth, weights=w, mask=m),
                         psnr_init=fit.psnr(init(refs), truth, weights=w, mask=m),
                         rel_rmse=fit.relative_rmse(r.texels, truth, weights=w, mask=m),
                         loss_drop=r.losses[0] / r.losses[-1],
                         rerender=rr["rel_rmse_observed"], rerender_px=rr["observed_pixel_fraction"],
                         ms=1e3 * r.seconds_per_iteration))
print(f"{len(rows)} fits in {time.perf_counter() - t_start:.1f} s\n")
print(f"{'object':8s} {'K':>2s} {'observed':>9s} {'PSNR obs':>9s} {'(const)':>8s} {'rel RMSE':>9s} "
      f"{'loss drop':>9s} {'re-render':>9s} {'(px seen)':>9s} {'ms/it':>6s}")
for q in rows:
    print(f"{q['obj']:8s} {q['K']:2d} {100 * q['observed']:8.1f}% {q['psnr']:8.2f}  {q['psnr_init']:7.2f} "
          f"{q['rel_rmse']:9.3f} {q['loss_drop']:8.1f}x {q['rerender']:9.3f} {100 * q['rerender_px']:8.0f}% {q['ms']:6.0f}")

# %%
fig, axes = plt.subplots(2, 4, figsize=(12, 4.6))
for i, obj in enumerate(OBJECTS):
    show_cube(axes[i, 0], truth, title=f"truth")
    for j, K in enumerate((1, 2, 4)):
        r = results[obj, K]
        show_cube(axes[i, j + 1], r.texels, r.observed,
                  title=f"{obj}, K={K}: {100 * r.observed_fraction:.0f}% observed (grey: not)")
fig.tight_layout()

fig, ax = plt.subplots(figsize=(5, 3))
for (obj, K), r in results.items():
    # the convergence signal: the loss averaged over each sample period (the samples are
    # re-drawn every `resample_every` iterations, where the raw curve jumps)
    c, m = r.period_losses()
    ax.semilogy(c, m, marker=".", label=f"{obj}, K={K}", ls="-" if obj == "sphere" else "--")
ax.set_xlabel("iteration"); ax.set_ylabel("relative squared error (period mean)")
ax.legend(fontsize=7)
ax.set_title("per sample period: the cached transport re-traces its rays with new samples\n"
             "every 10 iterations (resample_every=10; every 2 in the averaging window)", fontsize=8)

# %% [markdown]
# ## Cube versus sphere versus lat-long
#
# The same references (the sphere, K = 2: cameras at azimuths 30 and 210 degrees, so the
# `+z` and `-z` halves of the world are seen about equally) fitted with the three
# forms at about the same texel count (cube `6 N^2`, sphere map `M^2 pi / 4`,
# lat-long `2 H^2`). All are compared with the truth in one lat-long domain with
# solid-angle weights, over the directions each fit observed, and separately in two
# 60-degree caps: around `+z` (the sphere map's centre) and around `-z` (its rim, where one
# texel spans a long arc of directions).

# %%
M = int(round(N * math.sqrt(24 / math.pi)))       # sphere map side: pi M^2 / 4 ~ 6 N^2
H = int(round(N * math.sqrt(3)))                  # lat-long rows: 2 H^2 ~ 6 N^2
refs2 = references("sphere", 2)
param_fits = {"cube": results["sphere", 2]}
for p, res in (("sphere", M), ("latlong", H)):
    param_fits[p] = fit.fit_environment(scene("sphere", AZ[:2]), refs2, form=p,
                                        resolution=res, iterations=ITERS, lr=LR, lr_final=LR_FINAL, spp=SPP,
                                        coarse_to_fine=LEVELS, loss="l2rel", smoothness=0.0,
                                        init_iterations=0, energy_weight=0.0,
                                        integrator="mirror", progress=False)

dirs, omega = fit.latlong_directions(4 * N)
tru = fit.evaluate_environment("cube", truth, dirs)
cap = {"+z": dirs[..., 2] > 0.5, "-z": dirs[..., 2] < -0.5}
param_rows = {}
for p, r in param_fits.items():
    est = fit.evaluate_environment(p, r.texels, dirs)
    seen = fit.evaluate_environment(p, np.repeat(r.observed[..., None], 3, -1).astype(np.float32),
                                    dirs)[..., 0] > 0.999
    q = {"texels": int(r.valid.sum()), "observed": float((omega * seen).sum() / omega.sum()),
         "psnr": fit.psnr(est, tru, weights=omega, mask=seen),
         "rel_rmse": fit.relative_rmse(est, tru, weights=omega, mask=seen)}
    for c, m in cap.items():
        q[c] = fit.relative_rmse(est, tru, weights=omega, mask=seen & m)
    param_rows[p] = q
print(f"{'param':8s} {'texels':>7s} {'observed':>9s} {'PSNR':>7s} {'rel RMSE':>9s} {'+z cap':>7s} {'-z cap':>7s}")
for p, q in param_rows.items():
    print(f"{p:8s} {q['texels']:7d} {100 * q['observed']:8.1f}% {q['psnr']:7.2f} {q['rel_rmse']:9.3f} "
          f"{q['+z']:7.3f} {q['-z']:7.3f}")

# %%
fig, axes = plt.subplots(1, 4, figsize=(13, 2.6))
axes[0].imshow(tonemap(tru)); axes[0].set_title("truth (lat-long view)", fontsize=8)
for ax, (p, r) in zip(axes[1:], param_fits.items()):
    est = fit.evaluate_environment(p, r.texels, dirs)
    ax.imshow(tonemap(est)); ax.set_title(f"{p} fit", fontsize=8)
for ax in axes: ax.axis("off")
fig.tight_layout()

# %% [markdown]
# ## Fitting the IOR of a glass ball too: what is identifiable
#
# A glass ball (true relative IOR 1.5) replaces the mirror; environment and IOR are fitted
# together (`fit_ior`, starting from 1.3 and from 1.7; a small 4x4-per-face map, rendered
# every iteration since the refracted rays move with the IOR). Two set-ups: one camera
# so close that the ball fills the frame, and one that also sees the background around
# the ball (those pixels see the environment directly).

# %%
ior_truth = fit.forms.get("cube", 4)
ior_env = np.exp(np.random.default_rng(1).normal(0, 0.5, ior_truth.grid + (3,))).astype(np.float32)
def glass_scene(fov, eta):
    d = {"type": "scene", "ball": {"type": "sphere", "bsdf": {"type": "glass", "eta": eta}}}
    s = sensor([0, 0, 4], [0, 0, 0], fov)
    s["film"]["width"] = s["film"]["height"] = 24
    d["view0"] = s
    return d
ior_rows = {}
for setup, fov in (("ball fills the frame", 18.0), ("background visible", 30.0)):
    sc = fit.build_fit_scene(mirrorenv.load_scene(glass_scene(fov, 1.5)), ior_truth.emitter_dict(ior_env))
    refs = [np.array(mi.render(sc, integrator=mi.load_dict({"type": "mirror"}), spp=256, seed=7))]
    etas = []
    for eta0 in (1.3, 1.7):
        r = fit.fit_environment(glass_scene(fov, eta0), refs, form="cube", resolution=4,
                                iterations=80, lr=0.05, lr_final=0.01, ior_lr=0.05, spp=4,
                                ior_spp=4, init_iterations=0, energy_weight=0.0,
                                coarse_to_fine=1, loss="l2rel", smoothness=0.0,
                                integrator="mirror", fit_ior=eta0, progress=False)
        etas.append(r.eta)
    ior_rows[setup] = etas
    print(f"{setup:22s}: IOR from 1.3 -> {etas[0]:.3f}, from 1.7 -> {etas[1]:.3f}")

# %% [markdown]
# ## What users light with: the sun's energy and a relit object
#
# The clipped and per-texel figures above say little about a map used as a light: in
# the bundled `sunrise` more than half of the energy lies in the brightest 0.1% of the
# sphere, a few texels 10^4 times the median. A log-texel step of Adam moves a texel by
# about the learning rate, so from a constant start such a texel never gets there, and
# the log loss favours the dim majority of the pixels. The fit therefore starts a **sun
# component** from the map the references imply (EM back-projection through the
# transport, `FitProblem.implied_map`), scales it beside the log map, and fits it with
# an energy term, the I-divergence of linear values (`energy_weight`; the log loss fits
# the rest); at the end the sun's scale is the I-divergence's minimizer. Every `FitResult` reports the energy of the
# fitted map and of its brightest 0.1% against those implied values, the views'
# re-rendered light against the references', and a relighting check: a white diffuse
# sphere on a grey floor rendered by stock `path` under the map. Here the truth is
# known, so the probe is also compared with the probe under the truth (its Monte Carlo
# floor: two seeds of the truth). The old design (`init_iterations=0, energy_weight=0`)
# is the comparison.

# %%
SUN_N, SUN_RES, SUN_ITERS = [(12, 48, 80), (32, 128, 300)][QUALITY]
sun_hdri = read_image(mirrorenv.data.hdri("sunrise"))[..., :3]
# (the box filter with 4 sub-points per source row the texel spans: convert's default
# 4 x 4 would miss most of the sun's few source texels at this size)
sun_truth = convert.convert(sun_hdri, "latlong", "cube", size=SUN_N, progress=False,
                            samples=math.ceil(4 * sun_hdri.shape[0] / (2 * SUN_N)))
sun_scene = {"type": "scene",
             "a": {"type": "sphere", "center": [-1.1, 0, 0], "radius": 0.8,
                   "bsdf": {"type": "conductor", "material": "none"}},
             "b": {"type": "sphere", "center": [1.1, 0.1, 0.2], "radius": 0.7,
                   "bsdf": {"type": "conductor", "material": "none"}}}
for k, az in enumerate([30.0, 120.0, 210.0, 300.0]):
    a, el = math.radians(az), math.radians(25.0)
    s_ = sensor([6 * math.cos(el) * math.sin(a), 6 * math.sin(el), 6 * math.cos(el) * math.cos(a)],
                [0, 0, 0], 45.0)
    s_["film"]["width"] = s_["film"]["height"] = SUN_RES
    sun_scene[f"view{k}"] = s_
# references: stock path and stock envmap of the full HDRI (conductor: the same paths)
ref_scene = mirrorenv.load_scene(dict(sun_scene, env={"type": "envmap", "filename": str(mirrorenv.data.hdri("sunrise"))}))
sun_refs = [np.array(mi.render(ref_scene, integrator=mi.load_dict({"type": "path"}), sensor=k,
                               spp=128, seed=300 + k)) for k in range(4)]
sun_fits = {}
for label, opts in (("sun component + energy term (default)", {}),
                    ("before issue 23", dict(init_iterations=0, energy_weight=0.0))):
    r = fit.fit_environment(sun_scene, sun_refs, resolution=SUN_N, iterations=SUN_ITERS,
                            progress=False, **opts)
    e = fit.compare_energy(r, sun_truth)
    rel = fit.relight_compare("cube", r.rgba()[..., :3], "cube", sun_truth, spp=64)
    sun_fits[label] = (r, e, rel)
    print(f"{label}:\n  {r.summary()}\n  against the truth: energy {e['total']:.3f}, "
          f"brightest 0.1% {e['top']:.3f}; relit probe mean {rel['mean_ratio']:.3f}, "
          f"rel rmse {rel['rel_rmse']:.3f} (Monte Carlo floor {rel['floor']:.3f})")

# %%
fig, axes = plt.subplots(1, 3, figsize=(10, 3.4))
probes = [fit.probe_image("cube", sun_truth, spp=64, seed=2)]
titles = ["truth"]
for label, (r, e, rel) in sun_fits.items():
    probes.append(fit.probe_image("cube", r.rgba()[..., :3], spp=64, seed=1))
    titles.append(f"{label}\nmean {rel['mean_ratio']:.2f} of the truth's")
vmax = float(np.percentile(probes[0], 99.5))
for ax, im, t in zip(axes, probes, titles):
    h = ax.imshow(im.mean(-1), cmap="inferno", vmin=0, vmax=vmax)
    ax.set_title(t, fontsize=8); ax.axis("off")
fig.colorbar(h, ax=axes, shrink=0.8, label="radiance (mean of RGB)")
fig.suptitle("white diffuse sphere on a grey floor, stock path, lit by each map", fontsize=9)

# %% [markdown]
# ## Conclusions (computed from the results above)

# %%
by = {(q["obj"], q["K"]): q for q in rows}
for obj in OBJECTS:
    fr = [by[obj, K]["observed"] for K in (1, 2, 4)]
    print(f"{obj}: observed fraction for K = 1, 2, 4: " + ", ".join(f"{100 * f:.0f}%" for f in fr))
    # More views see more of the world (K=4 contains the cameras of K=1).
    assert fr[2] >= fr[0] - 0.01, fr
for q in rows:
    # Every fit learnt something on the directions it observed: better than the
    # constant initial map, and the loss fell by an order of magnitude.
    assert q["psnr"] > q["psnr_init"] + 3.0, q
    assert q["loss_drop"] >= 10.0, q
    assert np.isfinite(q["rerender"])
print(f"one view of the mirror ball already observes {100 * by['sphere', 1]['observed']:.0f}% of the "
      f"directions (the light-probe principle), one view of the teapot {100 * by['teapot', 1]['observed']:.0f}%")
best = max(rows, key=lambda q: q["psnr"])
print(f"best fit: {best['obj']} with K={best['K']}: {best['psnr']:.1f} dB over the observed "
      f"directions (constant map: {best['psnr_init']:.1f} dB), re-render rel. RMSE "
      f"{best['rerender']:.3f} from new viewpoints")
# No unobserved texel is written as recovered: alpha 0 and RGB 0 there.
r = results["sphere", 1]
rgba = r.rgba()
assert np.all(rgba[~r.observed] == 0) and np.all(rgba[r.observed][:, 3] == 1)
print(f"sphere, K=1: {int((~r.observed).sum())} of {r.observed.size} texels unobserved, "
      "written with alpha 0")
s = param_rows["sphere"]
rim_ratio = s["-z"] / s["+z"]
others = max(param_rows[p]["-z"] / param_rows[p]["+z"] for p in ("cube", "latlong"))
print(f"sphere map: relative error near its rim (-z cap) {s['-z']:.3f} vs near its centre "
      f"(+z cap) {s['+z']:.3f}: x{rim_ratio:.2f}; cube and lat-long at most x{others:.2f} "
      "between the same caps")
# The rim's distortion costs the sphere map accuracy behind the ball, more than the
# other forms lose between the same two caps.
assert rim_ratio > others, (rim_ratio, others)
fill, bg = ior_rows["ball fills the frame"], ior_rows["background visible"]
print(f"IOR: with background in view both starts end at {bg[0]:.3f} and {bg[1]:.3f} (truth 1.5); "
      f"with the ball filling the frame they end {abs(fill[1] - fill[0]):.3f} apart "
      f"({fill[0]:.3f}, {fill[1]:.3f}): a warped environment explains one view through the "
      "ball for a range of IORs, so the IOR is identifiable only when some pixels see the "
      "environment without the ball (or through other views)")
# (80 Adam steps of decaying size: the start from 1.7 is still closing in)
assert all(abs(e - 1.5) < 0.06 for e in bg), bg
assert abs(fill[1] - fill[0]) > abs(bg[1] - bg[0]), (fill, bg)
(_, e_new, rel_new), (_, e_old, rel_old) = sun_fits.values()
print(f"sunrise: the sun component keeps {e_new['top']:.2f} of the sun's energy (before: "
      f"{e_old['top']:.2f}); the relit probe is {rel_new['mean_ratio']:.2f} of the truth's "
      f"brightness (before: {rel_old['mean_ratio']:.2f})")
# The light is there: far more of the sun than the old design keeps (measured 1.13 of
# it against 0.002). At this notebook's size (cube 12 from four 48-pixel views, 80
# iterations at 4 spp, whose loss does not fall) the map's total energy is too high
# (measured 1.28 of the truth's, the relit probe 1.45: in the texels beyond the brightest
# 0.1%); at cube 32 from 128-pixel views over 300 iterations (bench/bench_fit.py) the
# energy, the sun's and the relit probe's mean were 1.00, 1.00 and 1.02. An open
# limitation of issue 23.
assert e_new["top"] > 3 * e_old["top"]
assert abs(e_new["top"] - 1) < 0.25, e_new
