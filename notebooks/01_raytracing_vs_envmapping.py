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
# # Ray tracing versus environment mapping
#
# This notebook renders the **environment-at-infinity quiz** (the bundled scene `quiz`,
# `scenes/quiz.xml`) with
# the two algorithms of the lecture and answers the quiz from the renders:
#
# * **ray tracing** (`mirror` integrator, Whitted 1980): the reflected ray
#   `r = d - 2 (n . d) n` is traced into the scene;
# * **environment mapping** (`envmapping` integrator, Blinn and Newell 1976): only the
#   camera ray is traced; a mirror shows the environment map at `r`, as if everything
#   were infinitely far away and nothing occluded it.
#
# The scene: a framed square mirror; **A** a red sphere between camera and mirror,
# **B** a green cube behind the camera, **C** a blue sphere behind the mirror, **D** a
# yellow cube beside the mirror; a grey floor. *Which objects does each algorithm show
# directly, and which in the mirror?* We render both, look at their difference, compute
# per-pixel shape ids (which object a camera ray sees directly, and which one its
# reflected ray reaches), check that the renders agree with those ids, and time both.
#
# `QUALITY` sets the image size and samples (0 for CI: under a minute on 2 cores).

# %%
QUALITY = 0          # 0: CI (96 px, 16 spp); 1: 192 px, 64 spp; 2: 320 px, 256 spp
RES = [96, 192, 320][QUALITY]
SPP = [16, 64, 256][QUALITY]
SCENE = "quiz"       # a bundled scene, by name: works from any folder (mirrorenv.data.scene)

# %%
import time
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv.tools import compare as cmp
from mirrorenv.io.images import linear_to_srgb
from mirrorenv.tools.lecture import error_map, id_legend, interior

scene = mirrorenv.load_scene(SCENE, {"res": RES, "spp": SPP})
names = {s.id(): s for s in scene.shapes()}
print(mi.variant(), sorted(names))


# %% [markdown]
# ## 1. Render with both algorithms
#
# Each algorithm renders twice with different seeds: the average is the image, and the
# seed-to-seed difference estimates its per-pixel noise (`mirrorenv.tools.compare`). The time
# of the second render of each (the first one also compiles kernels) is reported.

# %%
def render_twice(integrator):
    imgs, secs = [], []
    for seed in (0, 1):
        t0 = time.perf_counter()
        imgs.append(mirrorenv.render(scene, integrator=integrator, seed=seed, numpy=True,
                                     progress=False))
        secs.append(time.perf_counter() - t0)
    mean, sigma = cmp.noise_from_pair(*imgs)
    return mean, sigma, secs[1]

rt, rt_sigma, rt_time = render_twice("mirror")
em, em_sigma, em_time = render_twice("envmapping")
print(f"ray tracing: {rt_time:.3f} s, environment mapping: {em_time:.3f} s "
      f"({RES}x{RES}, {SPP} spp)")

# %%
stats = cmp.compare_images(rt, em, rt_sigma, em_sigma)
print(cmp.summary(stats, "ray tracing", "env. mapping"))
fig, ax = plt.subplots(1, 3, figsize=(12, 4.2))
ax[0].imshow(linear_to_srgb(rt)); ax[0].set_title("ray tracing (mirror)")
ax[1].imshow(linear_to_srgb(em)); ax[1].set_title("environment mapping (envmapping)")
error_map(ax[2], stats["abs_diff"], "|difference| (cyan: beyond noise)", "radiance, channel mean")
ax[2].contour(stats["beyond_noise"], levels=[0.5], colors="cyan", linewidths=0.6)
for a in ax: a.axis("off")
plt.show()

# %% [markdown]
# ## 2. Per-pixel shape ids
#
# For every pixel centre we trace the camera ray and compare the hit's shape pointer
# (`si.shape == mi.ShapePtr(shape)`) with each shape of the scene: that is the object
# seen **directly**, the same for both algorithms (both trace the camera ray). On the
# mirror the algorithms part:
#
# * ray tracing traces `r` on: the object it reaches is the one **in the mirror**
#   (`"environment"` if the ray escapes);
# * environment mapping never intersects `r` with the scene: what the mirror shows is
#   the environment map at `r`, whatever lies along it.
#
# The ids are only worth something if the renders agree with them; section 3 checks that.

# %%
ENV = "environment"

def shape_ids(si, active):
    out = np.full(dr.width(si.t), ENV, dtype=object)
    hit = np.array(si.is_valid() & active)
    for name, s in names.items():
        out[hit & np.array(si.shape == mi.ShapePtr(s))] = name
    return out

sensor = scene.sensors()[0]
y, x = np.mgrid[0:RES, 0:RES]
ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / RES).ravel(), ((y + 0.5) / RES).ravel()),
                           mi.Point2f(0.5))
si = scene.ray_intersect(ray)
direct = shape_ids(si, True).reshape(RES, RES)
on_mirror = direct == "mirror"
n = si.sh_frame.n
r = ray.d - 2.0 * dr.dot(n, ray.d) * n
si2 = scene.ray_intersect(si.spawn_ray(r), mi.Bool(on_mirror.ravel()))
in_mirror_rt = np.where(on_mirror, shape_ids(si2, mi.Bool(on_mirror.ravel())).reshape(RES, RES), "")
in_mirror_em = np.where(on_mirror, ENV, "")            # the lookup E(r), never a ray

# The environment at r, as the environment-mapping lookup reads it.
env_si = dr.zeros(mi.SurfaceInteraction3f)
env_si.wi = -r
env_si.t = dr.inf
E_r = np.array(scene.environment().eval(env_si, mi.Bool(on_mirror.ravel()))).T.reshape(RES, RES, 3)

objects = ["A_red_sphere", "B_green_cube", "C_blue_sphere", "D_yellow_cube", "floor"]
def visible(ids):
    return {o for o in objects if (ids == o).any()}
answer = {
    "ray tracing": {"directly": visible(direct), "in the mirror": visible(in_mirror_rt)},
    "environment mapping": {"directly": visible(direct), "in the mirror": visible(in_mirror_em)},
}
print(f"{'object':16s} {'RT direct':>10s} {'RT mirror':>10s} {'EM direct':>10s} {'EM mirror':>10s}")
for o in objects:
    row = [o in answer[a][w] for a in answer for w in ("directly", "in the mirror")]
    print(f"{o:16s} " + " ".join(f"{'yes' if v else '-':>10s}" for v in row))

# %%
palette = {ENV: (0.6, 0.8, 1.0), "": (0, 0, 0), "mirror": (0.8, 0.8, 0.8),
           "mirror_frame": (0.3, 0.2, 0.1), "floor": (0.5, 0.5, 0.5),
           "A_red_sphere": (0.9, 0.1, 0.1), "B_green_cube": (0.1, 0.8, 0.1),
           "C_blue_sphere": (0.1, 0.2, 0.9), "D_yellow_cube": (0.9, 0.8, 0.1)}
def id_image(ids):
    return np.array([[palette[v] for v in row] for row in ids])
seen_rt = np.where(on_mirror, in_mirror_rt, direct)
seen_em = np.where(on_mirror, in_mirror_em, direct)
fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
ax[0].imshow(id_image(seen_rt)); ax[0].set_title("ids, ray tracing")
ax[1].imshow(id_image(seen_em)); ax[1].set_title("ids, environment mapping")
for a in ax: a.axis("off")
id_legend(ax[1], palette, shown=set(seen_rt.ravel()) | set(seen_em.ravel()),
          loc="center left", bbox_to_anchor=(1.02, 0.5))
plt.show()


# %% [markdown]
# ## 3. Do the renders agree with the ids?
#
# * On mirror pixels whose reflected ray escapes, both renders equal `E(r)`.
# * Where the ray-traced reflection reaches B, the ray-traced render is green and the
#   environment-mapped render is still `E(r)`: the cube is missing from its mirror.
# * Off the mirror the two renders are the same computation (direct lighting of the
#   camera ray's hit): they differ by noise only.

# %%
lum = np.array([0.2126, 0.7152, 0.0722])
escaped = interior(on_mirror & (in_mirror_rt == ENV))
b_pix = interior(in_mirror_rt == "B_green_cube")
ratio_rt = np.median((rt[escaped] @ lum) / (E_r[escaped] @ lum))
ratio_em_all = np.median((em[interior(on_mirror)] @ lum) / (E_r[interior(on_mirror)] @ lum))
rt_b, em_b, env_b = rt[b_pix].mean(0), em[b_pix].mean(0), E_r[b_pix].mean(0)
off = ~interior(on_mirror) & interior(~on_mirror)
off_stats = cmp.compare_images(rt * off[..., None], em * off[..., None],
                               rt_sigma * off[..., None], em_sigma * off[..., None])
print(f"escaped mirror pixels: ray tracing / E(r) median {ratio_rt:.3f}")
print(f"all mirror pixels: environment mapping / E(r) median {ratio_em_all:.3f}")
print(f"where RT reaches B ({b_pix.sum()} px): RT {rt_b.round(3)}, EM {em_b.round(3)}, E(r) {env_b.round(3)}")
print(f"off the mirror: {100 * off_stats['frac_beyond_noise']:.2f} % of pixels differ beyond noise")
print(f"on the mirror: {100 * stats['beyond_noise'][on_mirror].mean():.1f} % of pixels differ beyond noise")

# %% [markdown]
# ## Conclusions
#
# Computed from the ids and the renders above; the assertions fail if the scene or the
# integrators change what the images mean.

# %%
RT, EM = answer["ray tracing"], answer["environment mapping"]
# Directly: the same objects for both algorithms (the camera ray is traced by both).
assert RT["directly"] == EM["directly"] == {"A_red_sphere", "D_yellow_cube", "floor"}
# B is behind the camera: only ray tracing shows it, and only in the mirror.
assert "B_green_cube" in RT["in the mirror"] and "B_green_cube" not in RT["directly"]
# C is behind the mirror: no algorithm shows it.
assert all("C_blue_sphere" not in s for a in answer.values() for s in a.values())
# D is beside the mirror: seen directly, never in it.
assert "D_yellow_cube" not in RT["in the mirror"]
# In the mirror ray tracing shows A, B and the floor; environment mapping no object.
assert RT["in the mirror"] == {"A_red_sphere", "B_green_cube", "floor"}
assert EM["in the mirror"] == set()
# The renders agree: escaped reflections show E(r) (median within 5 %: pixel footprints
# average the environment around r) in both, the environment-mapped mirror shows E(r)
# everywhere, the ray-traced B pixels are green and the environment-mapped ones are not.
assert abs(ratio_rt - 1) < 0.05 and abs(ratio_em_all - 1) < 0.05
assert rt_b[1] > 1.5 * rt_b[0] and rt_b[1] > 1.5 * rt_b[2]
assert np.allclose(em_b, env_b, rtol=0.1)
# Off the mirror both are the same estimator: within noise (k = 4: ~0.2 % expected).
assert off_stats["frac_beyond_noise"] < 0.02
print("Quiz answer")
for a, d in answer.items():
    print(f"  {a}: directly {sorted(d['directly'])}, in the mirror {sorted(d['in the mirror']) or 'only the environment'}")
print(f"Environment mapping took {em_time / rt_time:.2f} x the time of ray tracing here.")
