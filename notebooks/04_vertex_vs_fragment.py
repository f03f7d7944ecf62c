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
# # Per-vertex versus per-fragment environment lookups
#
# Where is the reflection vector computed? The `envmapping` integrator's `lookup`
# parameter chooses:
#
# * `fragment` (per pixel sample, the correct method): `r` is computed from the
#   interpolated normal and the viewing direction at the hit point, and `E(r)` looked up;
# * `vertex` (the lecture's rejected "solution 1"): `r` and `E(r)` are computed at the
#   three vertices of the hit triangle only, and the three *colours* are interpolated
#   with the hit's barycentric coordinates.
#
# On a **square mirror** (two triangles) the vertex lookup shows four environment
# colours blended across the square instead of a reflection; on a **coarse sphere** it
# blurs the reflection at the scale of the facets. This notebook renders both lookups,
# checks the per-vertex images against their definition (every pixel inside a triangle
# is a convex combination of its three vertex colours) and measures how far each lookup
# is from the reflection of an exact sphere.
#
# `QUALITY` sets the image size and samples (0 for CI).

# %%
QUALITY = 0          # 0: CI (96 px, 8 spp); 1: 256 px, 32 spp
RES = [96, 256][QUALITY]
SPP = [8, 32][QUALITY]
SPHERE_SEGMENTS = 8  # the coarse sphere: 8 x 4 quads (16 x 8 after splitting)
HDRI = "hdri/courtyard.exr"   # bundled: found through Mitsuba's file resolver from any folder
EXPOSURE = 0.5       # display only

# %%
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv.geometry import shapes
from mirrorenv.io.images import linear_to_srgb
from mirrorenv.tools.lecture import MIRROR, error_map, interior, sensor as lecture_sensor   # shared by the notebooks

def sensor(origin, target, fov=40):
    return lecture_sensor(origin, target, fov, res=RES, spp=SPP)     # box filter

def scene_with(shape):
    return mirrorenv.load_scene({"type": "scene",
                                 "sensor": sensor([0, 0, 4], [0, 0, 0]),
                                 "env": {"type": "envmap", "filename": HDRI},
                                 "mirror": shape})

def render(scene, lookup):
    return mirrorenv.render(scene, integrator=mi.load_dict({"type": "envmapping", "lookup": lookup}),
                            numpy=True, progress=False)


# %% [markdown]
# ## 1. A square mirror: two triangles
#
# A 2 x 2 square facing the camera, tilted back by 25 degrees and turned by 20 degrees
# about the vertical so that it reflects the courtyard's roof beams (detail to lose).

# %%
quad = shapes.TriangleMesh(vertices=np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float),
                           normals=np.tile([0.0, 0.0, 1.0], (4, 1)),
                           faces=np.array([[0, 1, 2], [0, 2, 3]]))
rot = mi.ScalarTransform4f().rotate([0, 1, 0], 20) @ mi.ScalarTransform4f().rotate([1, 0, 0], -25)
V = np.array([rot @ mi.ScalarPoint3f(*p) for p in quad.vertices])
N = np.array([rot @ mi.ScalarNormal3f(*n) for n in quad.normals])
quad = quad._replace(vertices=V, normals=N / np.linalg.norm(N, axis=1, keepdims=True))
sq = scene_with(quad.to_mitsuba("square", bsdf=MIRROR))
sq_frag, sq_vert = render(sq, "fragment"), render(sq, "vertex")

# Per-pixel ids: which triangle of the square each pixel centre sees.
y, x = np.mgrid[0:RES, 0:RES]
ray, _ = sq.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / RES).ravel(), ((y + 0.5) / RES).ravel()),
                                    mi.Point2f(0.5))
si = sq.ray_intersect(ray)
tri = np.where(np.array(si.is_valid()), np.array(si.prim_index), -1).reshape(RES, RES)

# The colours at the three vertices: E(r) with r reflected at the vertex.
cam = np.array([0.0, 0.0, 4.0])
def env_at(dirs):
    e = dr.zeros(mi.SurfaceInteraction3f, len(dirs))
    e.wi = -mi.Vector3f(dirs.T)
    e.t = dr.inf
    return np.array(sq.environment().eval(e)).T
d = quad.vertices - cam
d /= np.linalg.norm(d, axis=1, keepdims=True)
r_v = d - 2 * (d * quad.normals).sum(1, keepdims=True) * quad.normals
E_v = env_at(r_v)

fig, ax = plt.subplots(1, 2, figsize=(8, 4.2))
ax[0].imshow(linear_to_srgb(EXPOSURE * sq_frag)); ax[0].set_title("per fragment")
ax[1].imshow(linear_to_srgb(EXPOSURE * sq_vert)); ax[1].set_title("per vertex")
for a in ax: a.axis("off")
plt.show()


# %%
# Inside each triangle, the per-vertex image must lie in the box spanned by its three
# vertex colours (a convex combination); the per-fragment image shows the environment
# between them and leaves that box.
outside = {}
for lookup, img in (("vertex", sq_vert), ("fragment", sq_frag)):
    count, total = 0, 0
    for t, f in enumerate(quad.faces):
        m = interior(tri == t)
        lo, hi = E_v[f].min(0), E_v[f].max(0)
        tol = 1e-3 * hi + 1e-5      # float32 interpolation round-off
        bad = ((img[m] < lo - tol) | (img[m] > hi + tol)).any(1)
        count, total = count + bad.sum(), total + m.sum()
    outside[lookup] = count / total
    print(f"{lookup:8s}: {100 * outside[lookup]:.1f} % of the square's pixels outside their "
          f"triangle's vertex-colour range")

# %% [markdown]
# ## 2. A coarse sphere
#
# A unit sphere as a surface of revolution with 8 segments around and 4 along a
# meridian (interpolated vertex normals), against the exact `sphere` shape rendered per
# fragment (the reference reflection).

# %%
a = np.linspace(-np.pi / 2, np.pi / 2, SPHERE_SEGMENTS // 2 + 1)
coarse = shapes.revolve(np.stack([np.cos(a), np.sin(a)], -1), segments=SPHERE_SEGMENTS)
# The exact sphere's normals at the vertices (the profile's averaged normals are close).
coarse = coarse._replace(normals=coarse.vertices / np.linalg.norm(coarse.vertices, axis=1, keepdims=True))
cs = scene_with(coarse.to_mitsuba("coarse_sphere", bsdf=MIRROR))
ex = scene_with({"type": "sphere", "bsdf": MIRROR})
sp_frag, sp_vert = render(cs, "fragment"), render(cs, "vertex")
sp_true = render(ex, "fragment")

# Compare on pixels that both spheres cover (the coarse one is inscribed).
ray, _ = cs.sensors()[0].sample_ray(0.0, 0.5, mi.Point2f(((x + 0.5) / RES).ravel(), ((y + 0.5) / RES).ravel()),
                                    mi.Point2f(0.5))
both = interior(np.array(cs.ray_intersect(ray).is_valid()).reshape(RES, RES)
                & np.array(ex.ray_intersect(ray).is_valid()).reshape(RES, RES))
# Error as displayed (sRGB after EXPOSURE, clipped): the sun's few pixels would
# dominate a linear RMSE.
shown = lambda v: linear_to_srgb(EXPOSURE * v)
err = {k: float(np.abs(shown(v[both]) - shown(sp_true[both])).mean())
       for k, v in (("vertex", sp_vert), ("fragment", sp_frag))}
print({k: round(v, 4) for k, v in err.items()}, "mean |sRGB error| against the exact sphere on",
      both.sum(), "pixels")
fig, ax = plt.subplots(2, 3, figsize=(12, 8.4))
for a_, img, t in zip(ax[0], (sp_true, sp_frag, sp_vert), ("exact sphere", "coarse, per fragment", "coarse, per vertex")):
    a_.imshow(linear_to_srgb(EXPOSURE * img)); a_.set_title(t); a_.axis("off")
err_px = {k: np.where(both, np.abs(shown(v) - shown(sp_true)).mean(-1), np.nan)
          for k, v in (("fragment", sp_frag), ("vertex", sp_vert))}
vmax = max(np.nanpercentile(e, 99.5) for e in err_px.values())     # one scale for both
ax[1, 0].imshow(both, cmap="gray"); ax[1, 0].set_title("compared pixels (white)"); ax[1, 0].axis("off")
for a_, (k, e) in zip(ax[1, 1:], err_px.items()):
    error_map(a_, e, f"|error| vs the exact sphere, per {k}", "|sRGB error|, channel mean",
              vmin=0, vmax=vmax)
plt.show()

# %% [markdown]
# ## Conclusions

# %%
# Square mirror: the per-vertex image is exactly the blend of the corner colours
# (no pixel leaves its triangle's range), the per-fragment image is a reflection
# (a good part of its pixels show colours no corner has).
assert outside["vertex"] == 0.0
assert outside["fragment"] > 0.1
# Coarse sphere: with interpolated normals the per-fragment lookup is much closer to
# the exact sphere's reflection than the per-vertex one.
assert err["fragment"] < 0.5 * err["vertex"]
print(f"square: {100 * outside['fragment']:.0f} % of the per-fragment pixels show colours outside "
      f"their triangle's corner colours, 0 % of the per-vertex pixels")
print(f"coarse sphere: mean sRGB error per fragment {err['fragment']:.3f} vs per vertex {err['vertex']:.3f}")
