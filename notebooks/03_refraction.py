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
# # Refraction: Snell's law, total internal reflection and Fresnel
#
# A smooth dielectric interface splits a ray in two:
#
# * the **refracted** ray obeys Snell's law `eta_i sin(theta_i) = eta_t sin(theta_t)`
#   (`mirrorenv.rendering.lighting.refract`); leaving a denser medium beyond the critical angle
#   `theta_c = asin(1 / eta)` there is no refracted ray: **total internal reflection**;
# * the **reflected** ray carries the Fresnel reflectance `F(theta_i, eta)`
#   (`mirrorenv.rendering.lighting.fresnel`, Mitsuba's unpolarized `mi.fresnel`), the refracted one
#   `1 - F`.
#
# This notebook draws Snell's law and the Fresnel curves for water (`eta = 1.33`) and
# glass (`eta = 1.5`) and checks the critical angle and the project's `glass` BSDF
# against them. Then it renders a **glass sphere** and the **glasses** of
# `scenes/refraction.xml` with the two algorithms of the lecture:
#
# * **ray-traced refraction** (`mirror` integrator): every interface is crossed, with
#   Fresnel, Snell and total internal reflection at each;
# * **environment-mapped refraction** (`envmapping` integrator): the camera ray is
#   refracted *once*, at the first surface, and `F E(r) + (1 - F) E(t)` is looked up in
#   the environment map, as a real-time shader does;
#
# and shows where, and why, they differ.
#
# `QUALITY` sets the image size and samples (0 for CI).

# %%
QUALITY = 0          # 0: CI (96 px, 32 / 64 spp); 1: 192 px, 64 / 128 spp; 2: 320 px, 256 spp
RES = [96, 192, 320][QUALITY]
SPP = [32, 64, 256][QUALITY]          # glass sphere
SPP_GLASSES = [64, 128, 256][QUALITY] # scenes/refraction.xml (the studio's lamps are bright: noisy)
ETAS = {"water": 1.33, "glass": 1.5}
MAX_DEPTH = 16                        # the mirror integrator's default
HDRI = "hdri/courtyard.exr"           # bundled: found through Mitsuba's file resolver from any folder
SCENE = "refraction"                  # a bundled scene, by name (mirrorenv.data.scene)
EXPOSURE = 0.5                        # display only

# %%
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv.rendering import lighting
from mirrorenv.tools import compare as cmp
from mirrorenv.io.images import linear_to_srgb
from mirrorenv.tools.lecture import LUM, id_legend, interior, to_np   # shared by the notebooks
print(mi.variant())

# %% [markdown]
# ## 1. Snell's law and the Fresnel curves
#
# Angles of incidence from 0 to 90 degrees in steps of 0.01 degree, for light arriving
# from outside (air -> water/glass) and from inside (water/glass -> air). In the
# project's convention (`mirrorenv.rendering.lighting`), `cos_theta_i` is positive on the side the
# normal points to (outside) and negative on the other.

# %%
theta = np.linspace(0.0, 90.0, 9001)
cos_i = np.cos(np.radians(theta))
d_in = mi.Vector3f(np.sin(np.radians(theta)), 0.0, -cos_i)     # towards the surface, n = +z
n_z = mi.Vector3f(0.0, 0.0, 1.0)
curve = {}
for name, eta in ETAS.items():
    F_out_in = np.array(lighting.fresnel(mi.Float(cos_i), eta)[0])      # arriving from outside
    F_in_out = np.array(lighting.fresnel(mi.Float(-cos_i), eta)[0])     # arriving from inside
    t, _, ok = lighting.refract(d_in, n_z, eta)
    sin_t = np.hypot(*to_np(t)[:, :2].T)
    t2, _, ok2 = lighting.refract(mi.Vector3f(np.sin(np.radians(theta)), 0.0, cos_i), n_z, eta)
    curve[name] = dict(F_enter=F_out_in, F_exit=F_in_out, theta_t=np.degrees(np.arcsin(sin_t)),
                       snell_err=np.abs(np.sin(np.radians(theta)) - eta * sin_t).max(),
                       tir=~np.array(ok2))

# The critical angle: the first angle whose refraction from inside fails, against
# asin(1/eta); the grid gives it to 0.01 degree.
crit = {}
for name, eta in ETAS.items():
    c = curve[name]
    measured = theta[np.argmax(c["tir"])]
    crit[name] = (measured, np.degrees(np.arcsin(1.0 / eta)),
                  theta[np.argmax(c["F_exit"] >= 1.0 - 1e-6)])
    print(f"{name:5s} eta {eta}: F(0) = {c['F_enter'][0]:.5f} (((eta-1)/(eta+1))^2 = "
          f"{((eta - 1) / (eta + 1)) ** 2:.5f}); critical angle: refraction fails from "
          f"{measured:.2f} deg, F = 1 from {crit[name][2]:.2f} deg, asin(1/eta) = "
          f"{crit[name][1]:.3f} deg; Snell max |sin_i - eta sin_t| {c['snell_err']:.1e}")

fig, ax = plt.subplots(1, 2, figsize=(12, 4.2))
for (name, eta), col in zip(ETAS.items(), ("tab:blue", "tab:green")):
    c = curve[name]
    ax[0].plot(theta, c["F_enter"], color=col, label=f"{name}: air -> {name}")
    ax[0].plot(theta, c["F_exit"], color=col, ls="--", label=f"{name}: {name} -> air")
    ax[0].axvline(crit[name][1], color=col, lw=0.6, ls=":")
    ax[1].plot(theta, c["theta_t"], color=col, label=f"air -> {name}: refract()")
    ax[1].plot(theta, np.degrees(np.arcsin(np.sin(np.radians(theta)) / eta)), color="k", lw=0.8,
               ls=":", label=f"asin(sin θ / {eta})")
ax[0].set_xlabel("angle of incidence θ (degrees)"); ax[0].set_ylabel("Fresnel reflectance F")
ax[0].set_title("F; dotted: critical angles asin(1/η)"); ax[0].legend(fontsize=8)
ax[1].plot(theta, theta, color="grey", lw=0.6, label="no refraction")
ax[1].set_xlabel("angle of incidence (degrees)"); ax[1].set_ylabel("angle of refraction (degrees)")
ax[1].set_title("Snell's law"); ax[1].legend(fontsize=8)
plt.show()

# %% [markdown]
# The `glass` BSDF (`plugins/bsdfs/glass.py`) chooses between its two lobes at random,
# reflection with probability `F`. Sampling it many times at a few angles, from both
# sides, the fraction of reflected samples must be `F` to within binomial noise (and 1
# beyond the critical angle).

# %%
M = 100_000                            # samples per angle
rng = np.random.default_rng(3)
angles = np.array([0.0, 30.0, 45.0, 60.0, 75.0, 85.0])
bsdf_check = []
for name, eta in ETAS.items():
    bsdf = mi.load_dict({"type": "glass", "eta": eta})
    for side in (+1, -1):                  # +1: arriving from outside, -1: from inside
        for a in angles:
            si = dr.zeros(mi.SurfaceInteraction3f, M)
            # wi points away from the surface, towards where the light goes back to
            si.wi = mi.Vector3f(float(np.sin(np.radians(a))), 0.0, float(side * np.cos(np.radians(a))))
            bs, w = bsdf.sample(mi.BSDFContext(), si, mi.Float(rng.random(M)), mi.Point2f(0.5))
            frac = float(np.mean(np.array(bs.sampled_type) == int(mi.BSDFFlags.DeltaReflection)))
            F = float(np.array(lighting.fresnel(mi.Float(float(side * np.cos(np.radians(a)))), eta)[0])[0])
            sigma = np.sqrt(max(F * (1 - F), 1e-12) / M)
            bsdf_check.append((name, side, a, frac, F, abs(frac - F) / max(sigma, 1e-12)))
print(f"{'medium':6s} {'from':8s} {'theta':>6s} {'reflected':>10s} {'F':>8s} {'|diff|/sigma':>12s}")
for name, side, a, frac, F, z in bsdf_check:
    print(f"{name:6s} {'outside' if side > 0 else 'inside':8s} {a:6.1f} {frac:10.4f} {F:8.4f} {z:12.2f}")

# %% [markdown]
# ## 2. A glass sphere
#
# A unit glass sphere (`eta = 1.5`) in the courtyard HDRI. For every pixel centre we
# trace the light paths of the sphere in closed form with `mirrorenv.rendering.lighting`: the
# reflection `F1 E(r1)` at the first hit, and the refracted ray, which inside the sphere
# meets the surface again and again, each time leaving with `1 - F` and reflecting with
# `F`. Summing the paths the `mirror` integrator follows (at most `MAX_DEPTH` bounces)
# gives the ray-traced pixel's expected value; `F1 E(r1) + (1 - F1) E(t1)` is the
# environment-mapped one.
#
# Inside a sphere every chord meets the surface at the angle it was refracted to, so
# the angle of incidence inside is always below the critical angle: a glass sphere never
# shows total internal reflection, and we check that on every traced path.

# %%
ETA = ETAS["glass"]
def sensor(origin, target, fov, spp):
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 1, 0]),
            "sampler": {"type": "independent", "sample_count": spp},
            "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}}}
ball = mirrorenv.load_scene({"type": "scene", "sensor": sensor([0, 0, 4], [0, 0, 0], 36, SPP),
                             "env": {"type": "envmap", "filename": HDRI},
                             "ball": {"type": "sphere", "bsdf": {"type": "glass", "eta": ETA}}})
integrators = {"ray traced": mi.load_dict({"type": "mirror", "max_depth": MAX_DEPTH}),
               "env. mapped": mi.load_dict({"type": "envmapping"})}

def render_twice(scene, integrator):
    # two seeds: the average is the image, the difference its noise (mirrorenv.tools.compare)
    imgs = [mirrorenv.render(scene, integrator=integrator, seed=s, numpy=True, progress=False)
            for s in (0, 1)]
    return cmp.noise_from_pair(*imgs)

ball_img = {k: render_twice(ball, v) for k, v in integrators.items()}

def pixel_rays(scene):
    y, x = np.mgrid[0:RES, 0:RES]
    ray, _ = scene.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / RES).ravel(),
                                           ((y + 0.5) / RES).ravel()), mi.Point2f(0.5))
    return ray

def env_radiance(scene, d, active=True):
    # E(d): the environment seen by a ray travelling along world direction d
    e = dr.zeros(mi.SurfaceInteraction3f, dr.width(d))
    e.wi = -d
    e.t = dr.inf
    return scene.environment().eval(e, active)

def noise_ratio(a, sigma_a, b, sigma_b, mask):
    # Region test: mean squared difference over the mean noise variance of the
    # difference. Two renders of the same expectation give 1 (up to the scatter of the
    # estimates); a real difference gives more. Less sensitive than the per-pixel rule
    # to a few noisy pixels.
    return float(((a - b) ** 2).mean(-1)[mask].mean()
                 / (sigma_a ** 2 + sigma_b ** 2).mean(-1)[mask].mean())

ray = pixel_rays(ball)
si = ball.ray_intersect(ray)
hit = np.array(si.is_valid()).reshape(RES, RES)
n1 = si.sh_frame.n
t1, F1, _ = lighting.refract(ray.d, n1, ETA)
r1 = lighting.reflect(ray.d, n1)
L_em = F1 * env_radiance(ball, r1) + (1.0 - F1) * env_radiance(ball, t1)
L_rt = F1 * env_radiance(ball, r1)
beta = 1.0 - F1                     # throughput of the ray inside the sphere
d, o = mi.Vector3f(t1), si.spawn_ray(t1)
cos_t1 = -dr.dot(t1, n1)            # cosine of the refracted ray with the inward normal
tir_inside = np.zeros(RES * RES, bool)
max_cos_gap = 0.0
for k in range(MAX_DEPTH - 1):      # k internal reflections: k + 2 bounces in all
    s2 = ball.ray_intersect(o)
    n2 = s2.sh_frame.n               # outward normal: the ray arrives from inside
    t2, F2, ok = lighting.refract(d, n2, ETA)
    tir_inside |= np.array(~ok & s2.is_valid() & si.is_valid())
    max_cos_gap = max(max_cos_gap, float(np.abs(np.array(dr.dot(d, n2) - cos_t1))[hit.ravel()].max()))
    if k == 0:
        t_exit = t2                  # the straight-through ray's exit direction
    L_rt += beta * (1.0 - F2) * env_radiance(ball, t2)
    beta = beta * F2
    d = lighting.reflect(d, n2)
    o = s2.spawn_ray(d)
miss = ~si.is_valid()
L_rt = np.array(dr.select(miss, env_radiance(ball, ray.d), L_rt)).T.reshape(RES, RES, 3)
L_em = np.array(dr.select(miss, env_radiance(ball, ray.d), L_em)).T.reshape(RES, RES, 3)
F_map = np.where(hit, np.array(F1).reshape(RES, RES), np.nan)
dev = np.where(hit, np.degrees(np.arccos(np.clip(np.array(dr.dot(t1, t_exit)), -1, 1))).reshape(RES, RES), np.nan)

inside = interior(hit)
bg = interior(~hit)
ratio = {k: np.median((img[0][inside] @ LUM) / (ref[inside] @ LUM))
         for (k, img), ref in zip(ball_img.items(), (L_rt, L_em))}
print(f"total internal reflection inside the sphere: {tir_inside.sum()} paths; max |cos inside - "
      f"cos of the refracted ray| {max_cos_gap:.1e}")
print("render / closed-form expectation, median over the sphere's pixels:",
      {k: round(float(v), 4) for k, v in ratio.items()})

# %%
rt, rt_sigma = ball_img["ray traced"]
em, em_sigma = ball_img["env. mapped"]
ball_stats = cmp.compare_images(rt, em, rt_sigma, em_sigma)
fig, ax = plt.subplots(1, 5, figsize=(20, 4.3))
ax[0].imshow(linear_to_srgb(EXPOSURE * rt)); ax[0].set_title("ray traced (mirror)")
ax[1].imshow(linear_to_srgb(EXPOSURE * em)); ax[1].set_title("environment mapped (envmapping)")
h = ax[2].imshow(ball_stats["abs_diff"], cmap="inferno", vmax=np.percentile(ball_stats["abs_diff"], 99.5))
ax[2].contour(ball_stats["beyond_noise"], levels=[0.5], colors="cyan", linewidths=0.6)
ax[2].set_title("|difference| (cyan: beyond noise)"); fig.colorbar(h, ax=ax[2], fraction=0.046)
h = ax[3].imshow(F_map, cmap="viridis", vmin=0, vmax=0.5); ax[3].set_title("Fresnel F at the first hit")
fig.colorbar(h, ax=ax[3], fraction=0.046)
h = ax[4].imshow(dev, cmap="magma"); ax[4].set_title("angle between t1 (looked up)\nand the exit direction (deg)")
fig.colorbar(h, ax=ax[4], fraction=0.046)
for a_ in ax: a_.axis("off")
plt.show()

# Where they differ: grouped by how far the once-refracted direction t1 is from the
# direction the straight-through ray really leaves in.
rel = ball_stats["abs_diff"] / np.maximum(0.5 * (rt + em).mean(-1), 1e-6)
near_axis = inside & (dev < 3.0)
off_axis = inside & (dev > 20.0)
rim = inside & (F_map > 0.2)
centre = inside & (F_map < 0.05)
ball_ratio = {k: noise_ratio(rt, rt_sigma, em, em_sigma, m) for k, m in (("sphere", inside), ("background", bg))}
print(f"pixels beyond noise: inside the silhouette {100 * ball_stats['beyond_noise'][inside].mean():.1f} %, "
      f"background {100 * ball_stats['beyond_noise'][bg].mean():.2f} %")
print("mean squared difference / noise variance:", {k: round(v, 3) for k, v in ball_ratio.items()})
print(f"median relative |difference|: deviation < 3 deg {np.median(rel[near_axis]):.3f} "
      f"({near_axis.sum()} px), > 20 deg {np.median(rel[off_axis]):.3f} ({off_axis.sum()} px)")
print(f"Fresnel F: {np.nanmean(F_map[centre]):.3f} at the centre, {np.nanmean(F_map[rim]):.3f} on the "
      f"rim ({rim.sum()} px with F > 0.2)")

# %% [markdown]
# ## 3. Glasses of glass and water (`scenes/refraction.xml`)
#
# A tumbler of water and a wine glass on a chess board (glass `eta = 1.5`, water
# `1.33`). Per pixel centre we trace the *transmitted chain*: the camera ray refracted
# at every interface it meets (or reflected where it cannot refract), until it leaves
# the glasses. It tells where total internal reflection happens and where the ray
# traced image must show the board through the glass, which the environment-mapped
# image cannot: it never traces beyond the first surface.
#
# (Mitsuba merges meshes that share identical materials, so the tumbler and the wine
# glass are one shape here; the water is its own.)

# %%
glasses = mirrorenv.load_scene(SCENE, {"res": RES, "spp": SPP_GLASSES,
                                       "eta_glass": ETAS["glass"], "eta_water": ETAS["water"]})
shape_of = {s.id(): s for s in glasses.shapes()}
board, water = shape_of["chess_board"], shape_of["water"]
gl_img = {k: render_twice(glasses, v) for k, v in integrators.items()}

ray = pixel_rays(glasses)
si0 = glasses.ray_intersect(ray)
first_glass = si0.is_valid() & (si0.shape != mi.ShapePtr(board))
cls = np.where(np.array(first_glass), "glass",
               np.where(np.array(si0.is_valid()), "board", "environment")).reshape(RES, RES)
cur, alive = mi.Ray3f(ray), mi.Bool(first_glass)
tir = dr.zeros(mi.Bool, RES * RES)
crossings = dr.zeros(mi.UInt32, RES * RES)
for k in range(4 * MAX_DEPTH):
    s = glasses.ray_intersect(cur, alive)
    on_glass = alive & s.is_valid() & (s.shape != mi.ShapePtr(board))
    eta = dr.select(s.shape == mi.ShapePtr(water), ETAS["water"], ETAS["glass"])
    t, _, ok = lighting.refract(cur.d, s.sh_frame.n, eta)      # t = reflect(d, n) where TIR
    tir |= on_glass & ~ok
    crossings = dr.select(on_glass, crossings + 1, crossings)
    ends_on_board = alive & s.is_valid() & (s.shape == mi.ShapePtr(board))
    cur = dr.select(on_glass, s.spawn_ray(t), cur)
    if k == 0:
        seen_board = dr.zeros(mi.Bool, RES * RES)
    seen_board |= ends_on_board
    alive = on_glass
tir = np.array(tir).reshape(RES, RES)
seen_board = np.array(seen_board).reshape(RES, RES)
crossings = np.array(crossings).reshape(RES, RES)
is_glass = cls == "glass"
print(f"glass pixels {is_glass.sum()}: total internal reflection on the transmitted chain in "
      f"{100 * tir[is_glass].mean():.1f} %, the chain reaches the board in "
      f"{100 * seen_board[is_glass].mean():.1f} %, median {np.median(crossings[is_glass]):.0f} interfaces")

# %%
grt, grt_sigma = gl_img["ray traced"]
gem, gem_sigma = gl_img["env. mapped"]
gl_stats = cmp.compare_images(grt, gem, grt_sigma, gem_sigma)
fig, ax = plt.subplots(1, 4, figsize=(17, 4.5))
ax[0].imshow(linear_to_srgb(grt)); ax[0].set_title("ray traced (mirror)")
ax[1].imshow(linear_to_srgb(gem)); ax[1].set_title("environment mapped (envmapping)")
h = ax[2].imshow(gl_stats["abs_diff"], cmap="inferno", vmax=np.percentile(gl_stats["abs_diff"], 99.5))
ax[2].contour(gl_stats["beyond_noise"], levels=[0.5], colors="cyan", linewidths=0.6)
ax[2].set_title("|difference| (cyan: beyond noise)"); fig.colorbar(h, ax=ax[2], fraction=0.046)
chain = np.zeros((RES, RES, 3))
chain[is_glass] = (0.35, 0.35, 0.45)
chain[is_glass & seen_board] = (0.8, 0.6, 0.3)
chain[tir] = (1.0, 0.1, 0.1)
ax[3].imshow(chain); ax[3].set_title("transmitted chain: reaches the board (ochre),\n"
                                     "total internal reflection (red)")
id_legend(ax[3], {"glass": (0.35, 0.35, 0.45), "glass, reaches the board": (0.8, 0.6, 0.3),
                  "total internal reflection": (1.0, 0.1, 0.1), "not glass": (0, 0, 0)},
          loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=2)
for a_ in ax: a_.axis("off")
plt.show()
region = {k: interior(cls == k) for k in ("glass", "board", "environment")}
beyond = {k: float(gl_stats["beyond_noise"][m].mean()) for k, m in region.items()}
gl_ratio = {k: noise_ratio(grt, grt_sigma, gem, gem_sigma, m) for k, m in region.items()}
print("pixels beyond noise:", {k: f"{100 * v:.1f} %" for k, v in beyond.items()},
      "(interiors of each region)")
print("mean squared difference / noise variance:", {k: round(v, 3) for k, v in gl_ratio.items()})
print(cmp.summary(gl_stats, "ray traced", "env. mapped"))

# %% [markdown]
# ## 4. Whitted's ray tree: both children at every glass interface
#
# `mirror` above picks the reflected *or* the refracted ray at each interface, with
# probability `F` (as stock `path` does): unbiased, but every glass pixel is a coin
# flip over four or more interfaces. Whitted's ray tree follows *both* and adds them
# with the weights `F` and `1 - F`: the property `split_depth` does so at the first
# `split_depth` interfaces of a path that have both children (default 2; below them
# the heavier child of each later interface splits on, the lighter one continues with
# the coin). Same spp, same scene: `split_depth=0`
# against the default, each against a reference (the default at 8x the spp; both
# estimate the same image, `tests/test_mirror.py` checks it), with the time per image.
# The glass's RMSE is decided by a few fireflies, the studio's lamps seen through it,
# which splitting does not touch; the coin's noise is everywhere on the glass, and its
# median error shows it.

# %%
import time
SPLIT_SPP = SPP_GLASSES // 4
split_integrators = {f"split_depth={k}": mi.load_dict({"type": "mirror", "split_depth": k})
                     for k in (0, 2)}
split_img, split_time = {}, {}
for name, integ in split_integrators.items():
    mirrorenv.render(glasses, integrator=integ, spp=4, numpy=True, progress=False)   # compile
    t0 = time.perf_counter()
    split_img[name] = mirrorenv.render(glasses, integrator=integ, spp=SPLIT_SPP, seed=11,
                                       numpy=True, progress=False)
    split_time[name] = time.perf_counter() - t0
split_ref = mirrorenv.render(glasses, integrator=split_integrators["split_depth=2"],
                             spp=8 * SPLIT_SPP, seed=99, numpy=True, progress=False)
split_err = {k: np.abs((v - split_ref)[..., :3] @ LUM) for k, v in split_img.items()}
split_rmse = {k: float(np.sqrt(np.mean(e[is_glass] ** 2))) for k, e in split_err.items()}
split_median = {k: float(np.median(e[is_glass])) for k, e in split_err.items()}
vmax = np.percentile(split_err["split_depth=0"], 99)
fig, ax = plt.subplots(2, 2, figsize=(11, 10))
for col, (name, img) in enumerate(split_img.items()):
    ax[0, col].imshow(linear_to_srgb(img[..., :3]))
    ax[0, col].set_title(f"mirror {name}, {SPLIT_SPP} spp, {split_time[name]:.2f} s")
    h = ax[1, col].imshow(split_err[name], cmap="inferno", vmin=0, vmax=vmax)
    ax[1, col].set_title(f"|luminance error| vs reference ({8 * SPLIT_SPP} spp)\n"
                         f"on the glass: median {split_median[name]:.4f}, RMSE {split_rmse[name]:.3f}")
    fig.colorbar(h, ax=ax[1, col], fraction=0.046, label="|error| (linear luminance)")
for a_ in ax.ravel(): a_.axis("off")
plt.show()
split_gain = (split_median["split_depth=0"] / split_median["split_depth=2"]) ** 2
split_cost = split_time["split_depth=2"] / split_time["split_depth=0"]
print(f"glass pixels: squared median error {split_gain:.1f} x lower with the tree, at "
      f"{split_cost:.1f} x the time: {split_gain / split_cost:.1f} x faster to equal error on the glass")

# %% [markdown]
# ## Conclusions
#
# Computed from the curves, the traced paths and the renders above.

# %%
for name, eta in ETAS.items():
    c = curve[name]
    # Snell's law holds to float round-off; normal incidence reflects ((eta-1)/(eta+1))^2.
    assert c["snell_err"] < 1e-5
    assert abs(c["F_enter"][0] - ((eta - 1) / (eta + 1)) ** 2) < 1e-6
    # Total internal reflection starts at asin(1/eta): the first grid angle past it (the
    # grid step is 0.01 degree), and F = 1 from there on; air -> medium never reflects
    # totally before grazing.
    measured, expected, f_one = crit[name]
    assert 0.0 <= measured - expected <= 0.01 + 1e-9 and 0.0 <= f_one - expected <= 0.01 + 1e-9
    assert c["F_enter"][:-1].max() < 1.0
# The glass BSDF picks reflection with probability F (4 sigma, binomial).
assert all(z < 4.0 for *_, z in bsdf_check)
# The glass sphere: no total internal reflection ever; the renders are the closed-form
# light paths (median ratio within 3 %: a pixel averages its footprint, the closed
# form takes its centre).
# (The cosine of every internal chord equals that of the refracted ray up to float32
# round-off of hit points accumulated over up to 15 chords: 5e-3, i.e. 0.4 degree.)
assert tir_inside.sum() == 0 and max_cos_gap < 5e-3
assert all(abs(v - 1) < 0.03 for v in ratio.values())
# Fresnel: about F(0) = 0.04 at the centre, several times more at the rim.
assert abs(np.nanmean(F_map[centre]) - ((ETA - 1) / (ETA + 1)) ** 2) < 0.01 and rim.sum() > 0
# Ray-traced and environment-mapped refraction differ inside the silhouette (most
# pixels beyond noise; the squared difference many times the noise variance), agree
# on the background (the same camera ray; k = 4 noise rule: ~0.2 % false positives; a
# noise ratio of about 1 or less), and differ more where t1 is farther from the true
# exit direction.
assert ball_stats["beyond_noise"][inside].mean() > 0.5 and ball_ratio["sphere"] > 10
assert ball_stats["beyond_noise"][bg].mean() < 0.01 and ball_ratio["background"] < 1.5
assert np.median(rel[off_axis]) > 3 * np.median(rel[near_axis])
# The glasses: total internal reflection happens, rays through the glass reach the
# board, the two algorithms differ on the glass (the per-pixel rule flags fewer pixels
# than on the sphere: four interfaces of stochastic Fresnel choices make the
# ray-traced glass noisy, and a dark board square seen through it is about as dark as
# the environment-mapped lookup; the region test is clear) and agree on the board
# and the background.
assert tir[is_glass].mean() > 0.01 and seen_board[is_glass].mean() > 0.2
assert beyond["glass"] > 0.25 and gl_ratio["glass"] > 4
assert beyond["board"] < 0.02 and beyond["environment"] < 0.02
assert gl_ratio["board"] < 1.5 and gl_ratio["environment"] < 1.5
# The ray tree removes the Fresnel coin's noise on the glass: lower median error at the same spp.
assert split_median["split_depth=2"] < split_median["split_depth=0"]
for name in ETAS:
    print(f"{name}: critical angle {crit[name][0]:.2f} deg = asin(1/{ETAS[name]}) "
          f"({crit[name][1]:.2f}); F(0) = {curve[name]['F_enter'][0]:.3f}")
print(f"glass sphere: no TIR; renders = closed form to {max(abs(v - 1) for v in ratio.values()):.1%} "
      f"(median); they differ on {100 * ball_stats['beyond_noise'][inside].mean():.0f} % of the "
      f"sphere, {np.median(rel[off_axis]) / np.median(rel[near_axis]):.1f} x more where t1 is "
      f"off by > 20 deg than where it is within 3 deg")
print(f"glasses: TIR on {100 * tir[is_glass].mean():.0f} % of the glass pixels, the board seen "
      f"through {100 * seen_board[is_glass].mean():.0f} %; differ on {100 * beyond['glass']:.0f} % "
      f"of the glass (squared difference {gl_ratio['glass']:.0f} x the noise), "
      f"{100 * beyond['board']:.1f} % of the board, {100 * beyond['environment']:.1f} % of the background")
print(f"ray tree (split_depth 2 vs 0, {SPLIT_SPP} spp): glass median error squared {split_gain:.1f} x lower, "
      f"{split_cost:.1f} x the time")

# %% [markdown]
# ## 5. Dispersion: an index for every wavelength (spectral variants)
#
# Real glass refracts short wavelengths more: its index falls with the wavelength
# (*normal dispersion*). The `glass` BSDF takes a dispersive index as Cauchy's
# `n = A + B / lambda^2`, as Sellmeier's `n^2 = 1 + sum B_i lambda^2 / (lambda^2 - C_i)`,
# or by name with published coefficients (`bk7`, `fused silica`, `diamond`, `water`,
# `sf11`; sources in the plugin's docstring). In a **spectral** variant
# (`llvm_ad_spectral`) each path carries four wavelengths and each refracts by its own
# index; since a path can follow only one direction, the BSDF continues with one of
# them and terminates the others with the weight of hero-wavelength sampling (Wilkie et
# al. 2014). In RGB variants a dispersive glass refracts each colour channel by its own
# index (the index averaged over the channel's response); `dispersion="off"` gives
# every channel the d-line index (587.6 nm). Section 6 shows how `mirror` follows the
# wavelengths apart without the noise.
#
# First the curves `n(lambda)`, then Snell's law through a 60 degree prism per
# wavelength (the minimum deviation `D = 2 asin(n sin(A/2)) - A`) checked against rays
# sampled from the BSDF, then Newton's prism (`scenes/prism.xml`) rendered in
# `llvm_ad_spectral` and in `llvm_ad_rgb`.

# %%
mirrorenv.set_variant("llvm_ad_spectral")
MATERIALS = ["bk7", "fused silica", "sf11", "diamond", "water"]
lam = np.linspace(380.0, 780.0, 401)
glass = {m: mi.load_dict({"type": "glass", "eta": m}) for m in MATERIALS}
n_of = {m: np.array(g.index(mi.Float(lam))) for m, g in glass.items()}
F_LINE, D_LINE, C_LINE = 486.1327, 587.5618, 656.2725
n_at = lambda m, nm: float(np.array(glass[m].index(mi.Float(nm)))[0])
for m in MATERIALS:
    nF, nd, nC = (n_at(m, x) for x in (F_LINE, D_LINE, C_LINE))
    print(f"{m:12s} n_d = {nd:.5f}, n_F - n_C = {nF - nC:.5f}, Abbe number V_d = {(nd - 1) / (nF - nC):.1f}")

# Minimum deviation through a 60 degree prism, by hand from n(lambda) ...
A = np.radians(60.0)
d_min = {m: np.degrees(2 * np.arcsin(np.clip(n_of[m] * np.sin(A / 2), -1, 1)) - A)
         for m in ("bk7", "fused silica", "sf11", "water")}       # diamond: total internal reflection

# ... and from the BSDF: rays at the symmetric incidence, refracted at both faces.
def bsdf_deviation(g, nm, theta1):
    ctx = mi.BSDFContext(mi.TransportMode.Importance, +mi.BSDFFlags.DeltaTransmission)
    n1 = np.array([-np.cos(A / 2), np.sin(A / 2), 0.0])
    n2 = np.array([np.cos(A / 2), np.sin(A / 2), 0.0])
    # incident direction: theta1 from -n1, turned counter-clockwise (towards the apex)
    d = np.cos(theta1) * -n1 + np.sin(theta1) * np.array([n1[1], -n1[0], 0.0])
    d0 = d.copy()
    for n in (n1, n2):
        si = dr.zeros(mi.SurfaceInteraction3f, 1)
        si.wavelengths = mi.Spectrum(nm, nm, nm, nm)
        si.sh_frame = mi.Frame3f(mi.Vector3f(*map(float, n)))
        si.wi = si.to_local(-mi.Vector3f(*map(float, d)))
        bs, _ = glass_bsdf.sample(ctx, si, mi.Float(0.5), mi.Point2f(0.5))
        d = np.array(si.to_world(bs.wo))[:, 0].astype(np.float64)
    return np.degrees(np.arccos(np.clip(d0 @ d / np.linalg.norm(d), -1, 1)))

check_nm = [400.0, F_LINE, D_LINE, C_LINE, 700.0]
prism_err = 0.0
for m in ("bk7", "sf11"):
    glass_bsdf = glass[m]
    for nm in check_nm:
        n = n_at(m, nm)
        got = bsdf_deviation(glass_bsdf, nm, np.arcsin(n * np.sin(A / 2)))
        prism_err = max(prism_err, abs(got - np.degrees(2 * np.arcsin(n * np.sin(A / 2)) - A)))
print(f"BSDF-traced minimum deviation = Snell by hand to {prism_err:.1e} deg")
print("BK7 minimum deviation at F, d, C:",
      ", ".join(f"{np.degrees(2 * np.arcsin(n_at('bk7', x) * np.sin(A / 2)) - A):.3f} deg"
                for x in (F_LINE, D_LINE, C_LINE)))

fig, ax = plt.subplots(1, 2, figsize=(12, 4.2))
for m in MATERIALS:
    ax[0].plot(lam, n_of[m], label=m)
for x, name in ((F_LINE, "F"), (D_LINE, "d"), (C_LINE, "C")):
    ax[0].axvline(x, color="k", lw=0.5, ls=":")
    ax[0].text(x, 2.45, name, ha="center")
ax[0].set(xlabel="wavelength (nm)", ylabel="index of refraction n", title="Dispersion of the named materials")
ax[0].legend()
for m, dm in d_min.items():
    ax[1].plot(lam, dm, label=m)
ax[1].set(xlabel="wavelength (nm)", ylabel="minimum deviation (deg)",
          title="60 degree prism: D = 2 asin(n sin(A/2)) - A")
ax[1].legend()
plt.tight_layout()
plt.show()

# %% [markdown]
# Newton's prism: a collimated slit of white light through SF11 onto a screen. The
# spectrum on the screen is a *caustic* (light reaching a diffuse surface through Dirac
# refractions from a delta emitter), which camera-side tracing cannot find: the scene
# uses stock `ptracer` (light tracing; the scene's header explains). In
# `llvm_ad_spectral` the beam fans out into a spectrum; in `llvm_ad_rgb` into three
# bands, one per channel (each refracted by its channel's index); with
# `dispersion=off` the RGB beam stays a white slit.

# %%
PRISM = "prism"                       # bundled: scenes/prism.xml
prism_res, prism_spp = [(128, 64), (192, 128), (320, 256)][QUALITY]
prism_img = {}
for variant, disp in (("llvm_ad_spectral", "on"), ("llvm_ad_rgb", "on"), ("llvm_ad_rgb", "off")):
    prism_img[f"{variant}, dispersion={disp}"] = mirrorenv.render(
        PRISM, variant=variant, numpy=True, progress=False,
        defines={"res": prism_res, "spp": prism_spp, "dispersion": disp})[..., :3]

def beam_hues(img):
    # hue and saturation of the beam's pixels (far brighter than the lamp-lit screen)
    lum = img.mean(axis=2)
    beam = lum > 20 * np.median(lum[lum > 0])
    px = np.maximum(img[beam], 0.0)
    px = px / px.max(axis=1, keepdims=True)
    sat = 1 - px.min(axis=1)
    return beam, sat

fig, ax = plt.subplots(1, 3, figsize=(15, 5))
for a, (variant, img) in zip(ax, prism_img.items()):
    beam, sat = beam_hues(img)
    a.imshow(linear_to_srgb(np.clip(img, 0, None)))
    a.set_title(f"{variant}: beam saturation {np.percentile(sat, 90):.2f} (90th pct.)")
    a.axis("off")
plt.tight_layout()
plt.show()
mirrorenv.set_variant("llvm_ad_rgb")

# %%
# Dispersion: normal (n falls with lambda) for every named material; BSDF = Snell by
# hand through the prism; BK7's minimum deviations 39.138 / 38.647 / 38.429 deg at F/d/C
# (from Schott's n_F, n_d, n_C); the spectral prism's beam is saturated colour, the
# RGB one with dispersion off white.
assert all(np.all(np.diff(n_of[m]) < 0) for m in MATERIALS)
assert prism_err < 1e-3
bk7_dmin = [np.degrees(2 * np.arcsin(n_at("bk7", x) * np.sin(A / 2)) - A) for x in (F_LINE, D_LINE, C_LINE)]
assert np.allclose(bk7_dmin, [39.138, 38.647, 38.429], atol=2e-3)
assert np.percentile(beam_hues(prism_img["llvm_ad_spectral, dispersion=on"])[1], 90) > 0.8
assert np.percentile(beam_hues(prism_img["llvm_ad_rgb, dispersion=on"])[1], 90) > 0.5
assert np.percentile(beam_hues(prism_img["llvm_ad_rgb, dispersion=off"])[1], 90) < 0.1
print("dispersion: BK7 minimum deviation", [round(float(x), 3) for x in bk7_dmin], "deg;",
      "spectral prism beam saturated, RGB beam in three bands, white with dispersion off")

# %% [markdown]
# ## 6. Dispersion without the noise: the spectral ray tree, RGB channels, and the chromatic-dispersion shader
#
# Hero-wavelength sampling with no path state kills lanes at *every* dispersive
# refraction: a path through `k` crossings survives with probability `4^(1-k)` (weight
# `4^k`): a diamond becomes a field of coloured fireflies. `mirror` now carries the
# **lane** of the path (`mirrorenv.rendering.dispersion`): the lane kept at the first
# dispersive refraction is the path's from then on, and the glass is told so instead
# of drawing again. Within the ray tree's levels (`split_depth`) a dispersive interface
# spawns one refracted child *per lane* (each with its own index and Fresnel split):
# Whitted's tree, followed wavelength by wavelength. Its levels count forks, not
# depth (a gem's total internal reflections have one child and no longer spend them),
# and below them the Fresnel coin no longer decides the escapes: a child that leaves
# the gem adds its environment radiance exactly, the coin only picks which hitting
# child to follow (so a lamp seen through an exit facet is not a coin flip). In RGB
# variants the lanes are the three colour channels, each with its channel's index, so
# a prism shows a spectrum in RGB too.
#
# The real-time counterpart is the **chromatic-dispersion shader** (Fernando and
# Kilgard, *The Cg Tutorial*, 2003, ch. 7): at the first surface, `F E(r) + (1 - F)
# E(t_c)` with one refracted lookup per colour channel `c`. `envmapping` computes it
# with the same per-channel indices, and `mirrorenv.raster`'s GLSL shaders draw it on
# OpenGL (equal to `envmapping` to float rounding, see `tests/test_raster.py`).
#
# Below: a diamond (`meshes/diamond.ply`, the `diamond` Sellmeier coefficients) in the
# bright studio HDRI, rendered by `mirror` (spectral and RGB), `envmapping` and
# `raster`, then the noise of `mirror` against time, old (a lane redraw at every
# crossing, `lane_state = False`) against new, at equal samples and at equal time.

# %%
from mirrorenv import raster
GEM_RES = [96, 160, 320][QUALITY]
GEM_SPP = [32, 64, 256][QUALITY]

def gem_scene(integrator, res=GEM_RES):
    T = mi.ScalarTransform4f
    return {"type": "scene", "integrator": integrator,
            "sensor": {"type": "perspective", "fov": 30, "near_clip": 1e-3,
                       "to_world": T().look_at([0.0, 2.2, 3.6], [0.0, 0.05, 0.0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}}},
            "env": {"type": "envmap", "filename": "hdri/studio.exr",
                    "to_world": T().rotate([0, 1, 0], 120)},
            "gem": {"type": "ply", "filename": "meshes/diamond.ply", "face_normals": True,
                    "to_world": T().rotate([1, 0, 0], 25).scale(1.1),
                    "bsdf": {"type": "glass", "eta": "diamond"}}}

MIRROR = {"type": "mirror", "max_depth": 24, "split_depth": 2}
gem = {}
for variant in ("llvm_ad_spectral", "llvm_ad_rgb"):
    mirrorenv.set_variant(variant)
    gem[f"mirror, {variant}"] = mirrorenv.render(gem_scene(MIRROR), spp=GEM_SPP, seed=1,
                                                 numpy=True, progress=False)[..., :3]
gem["envmapping, llvm_ad_rgb"] = mirrorenv.render(gem_scene({"type": "envmapping"}), spp=GEM_SPP,
                                                  seed=1, numpy=True, progress=False)[..., :3]
gem["raster (GLSL, per fragment)"] = raster.render(mirrorenv.load_scene(gem_scene({"type": "envmapping"})),
                                                   lookup="fragment", supersample=2)

fig, ax = plt.subplots(1, 4, figsize=(18, 5))
for a, (name, img) in zip(ax, gem.items()):
    a.imshow(linear_to_srgb(np.clip(EXPOSURE * img, 0, None)))
    a.set_title(name)
    a.axis("off")
plt.tight_layout()
plt.show()

# %% [markdown]
# The two `mirror` images follow every internal reflection of the brilliant (up to 24
# delta bounces), the spectral one with four wavelengths per sample, the RGB one with
# three channel indices; the shader refracts once, at the facet the camera sees, and
# looks up the environment per channel: the classic real-time approximation, fire
# without the internal reflections. Next, noise against time on `scenes/diamond.xml`.

# %%
mirrorenv.set_variant("llvm_ad_spectral")
NOISE_RES = [32, 48, 64][QUALITY]
SPPS = [2, 4, 8, 16, 32] if QUALITY == 0 else [2, 4, 8, 16, 32, 64, 128]
SEEDS = 4
diamond = mirrorenv.load_scene("diamond", {"res": NOISE_RES, "integrator": "mirror"})
integ = {}
for name, state in (("old (lane redrawn at every crossing)", False), ("new (lane state + spectral tree)", True)):
    integ[name] = mi.load_dict({"type": "mirror", "max_depth": 24})
    integ[name].lane_state = state
# Both estimators are unbiased, so the error of a render is its noise: the RMS over
# pixels of the standard deviation across SEEDS independent renders (no reference
# whose own noise would set a floor). The studio's lamps are ~10^3 times the rest: at
# these sample counts a few firefly pixels decide each estimate, so the points scatter
# (clipping the averaged image does not help: a clipped firefly is as likely at 32 spp
# as at 2); the gap between the curves is the point (bench/bench_dispersion.py
# measures the RMSE against a 4096-spp reference, at the scene's own resolution, where
# a pixel sees a facet or two rather than dozens).
curves = {}
for name, it in integ.items():
    mi.render(diamond, integrator=it, spp=1, seed=0)           # compile
    pts = []
    for spp in SPPS:
        t0 = time.perf_counter()
        imgs = np.stack([np.array(mi.render(diamond, integrator=it, spp=spp, seed=s))
                         for s in range(SEEDS)])
        t = (time.perf_counter() - t0) / SEEDS
        pts.append((t, np.sqrt(np.mean(imgs.var(axis=0, ddof=1))), spp))
    curves[name] = np.array(pts)

fig, ax = plt.subplots(1, 2, figsize=(13, 4.5))
for name, c in curves.items():
    ax[0].loglog(c[:, 2], c[:, 1], "o-", label=name)
    ax[1].loglog(c[:, 0], c[:, 1], "o-", label=name)
ax[0].set(xlabel="samples per pixel", ylabel=f"RMS noise (std over {SEEDS} renders)",
          title=f"diamond.xml ({NOISE_RES} px, spectral): noise at equal samples")
ax[1].set(xlabel="render time per image (s)", ylabel=f"RMS noise (std over {SEEDS} renders)",
          title="noise at equal time")
for a in ax:
    a.legend()
    a.grid(True, which="both", alpha=0.3)
plt.tight_layout()
plt.show()
mirrorenv.set_variant("llvm_ad_rgb")

# %%
# New beats old at equal samples (the squared noise summed over the curve's samples
# counts; single points are dominated by a few fireflies), and the
# GLSL shader and envmapping agree (the raster tests check it to float rounding at
# pixel centres; here a 2x2 supersampled image against one jittered sample: the means
# within 5 %).
old_c, new_c = (curves[n] for n in integ)
print("RMS noise old:", np.round(old_c[:, 1], 3), "new:", np.round(new_c[:, 1], 3))
assert np.sum(new_c[:, 1] ** 2) < np.sum(old_c[:, 1] ** 2)
m_env, m_gl = gem["envmapping, llvm_ad_rgb"].mean(), gem["raster (GLSL, per fragment)"].mean()
assert abs(m_gl / m_env - 1) < 0.05, (m_gl, m_env)
gain = np.interp(np.log(old_c[-1, 0]), np.log(new_c[:, 0]), np.log(new_c[:, 1]))
print(f"diamond.xml at {NOISE_RES} px: RMS noise at {SPPS[-1]} spp old {old_c[-1, 1]:.3f}, new "
      f"{new_c[-1, 1]:.3f}; at old's time for {SPPS[-1]} spp new reaches "
      f"{np.exp(gain):.3f} ({np.exp(gain) / old_c[-1, 1]:.2f} x old's noise)")
