"""Write the lecture notebooks (stored without outputs; CI executes them with
``pytest --nbmake notebooks/``):

    .venv/bin/python notebooks/make_lecture_notebooks.py

- ``01_raytracing_vs_envmapping.ipynb``: ray tracing versus environment mapping on the
  quiz scene: side by side, difference heat map, the quiz answered from per-pixel shape
  ids, timings.
- ``02_cube_vs_sphere_maps.ipynb``: the cube-map and sphere-map indexings drawn on a
  direction-coded test function and checked against OpenGL's table, solid angle per
  texel, the sphere map's resolution against the angle from its centre (measured and
  analytic), lat-long -> cube / sphere -> lat-long round trips of a real HDRI.
- ``03_refraction.ipynb``: Snell's law, total internal reflection and the Fresnel curves
  (critical angle, the ``glass`` BSDF's sampling), a glass sphere against its closed-form
  light paths, ray-traced versus environment-mapped refraction on the sphere and on
  ``scenes/refraction.xml``.
- ``04_vertex_vs_fragment.ipynb``: per-vertex versus per-fragment environment lookups on
  a square mirror and on a coarse sphere.
- ``05_cross_check.ipynb``: ``mirror`` against stock ``path`` on a mirrors-and-glass
  scene (error against spp, slope -1/2, a truncated ``path`` as negative control, mean
  difference within Monte Carlo error) and ``envmapping`` against ``path`` on a single
  mirror sphere.

Each notebook has a ``QUALITY`` parameter in its first code cell (0, the default, is
what CI runs: well under a minute on 2 cores).
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent


def notebook(cells) -> nbformat.NotebookNode:
    nb = new_notebook()
    nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python", "name": "python3"}
    nb.metadata["language_info"] = {"name": "python"}
    for kind, src in cells:
        src = src.strip("\n")
        nb.cells.append(new_markdown_cell(src) if kind == "md" else new_code_cell(src))
    for i, c in enumerate(nb.cells):
        c["id"] = f"c{i:02d}"
    return nb


NB01 = [
("md", r"""
# Ray tracing versus environment mapping

This notebook renders the **environment-at-infinity quiz** (`scenes/quiz.xml`) with
the two algorithms of the lecture and answers the quiz from the renders:

* **ray tracing** (`mirror` integrator, Whitted 1980): the reflected ray
  `r = d - 2 (n . d) n` is traced into the scene;
* **environment mapping** (`envmapping` integrator, Blinn and Newell 1976): only the
  camera ray is traced; a mirror shows the environment map at `r`, as if everything
  were infinitely far away and nothing occluded it.

The scene: a framed square mirror; **A** a red sphere between camera and mirror,
**B** a green cube behind the camera, **C** a blue sphere behind the mirror, **D** a
yellow cube beside the mirror; a grey floor. *Which objects does each algorithm show
directly, and which in the mirror?* We render both, look at their difference, compute
per-pixel shape ids (which object a camera ray sees directly, and which one its
reflected ray reaches), check that the renders agree with those ids, and time both.

`QUALITY` sets the image size and samples (0 for CI: under a minute on 2 cores).
"""),
("code", r"""
QUALITY = 0          # 0: CI (96 px, 16 spp); 1: 192 px, 64 spp; 2: 320 px, 256 spp
RES = [96, 192, 320][QUALITY]
SPP = [16, 64, 256][QUALITY]
SCENE = "../scenes/quiz.xml"
"""),
("code", r"""
import time
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import compare as cmp
from mirrorenv.imageio import linear_to_srgb

scene = mirrorenv.load_scene(SCENE, {"res": RES, "spp": SPP})
names = {s.id(): s for s in scene.shapes()}
print(mi.variant(), sorted(names))
"""),
("md", r"""
## 1. Render with both algorithms

Each algorithm renders twice with different seeds: the average is the image, and the
seed-to-seed difference estimates its per-pixel noise (`mirrorenv.compare`). The time
of the second render of each (the first one also compiles kernels) is reported.
"""),
("code", r"""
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
"""),
("code", r"""
stats = cmp.compare_images(rt, em, rt_sigma, em_sigma)
print(cmp.summary(stats, "ray tracing", "env. mapping"))
fig, ax = plt.subplots(1, 3, figsize=(12, 4.2))
ax[0].imshow(linear_to_srgb(rt)); ax[0].set_title("ray tracing (mirror)")
ax[1].imshow(linear_to_srgb(em)); ax[1].set_title("environment mapping (envmapping)")
h = ax[2].imshow(stats["abs_diff"], cmap="inferno",
                 vmax=np.percentile(stats["abs_diff"], 99.5))
ax[2].contour(stats["beyond_noise"], levels=[0.5], colors="cyan", linewidths=0.6)
ax[2].set_title("|difference| (cyan: beyond noise)")
fig.colorbar(h, ax=ax[2], fraction=0.046)
for a in ax: a.axis("off")
plt.show()
"""),
("md", r"""
## 2. Per-pixel shape ids

For every pixel centre we trace the camera ray and compare the hit's shape pointer
(`si.shape == mi.ShapePtr(shape)`) with each shape of the scene: that is the object
seen **directly**, the same for both algorithms (both trace the camera ray). On the
mirror the algorithms part:

* ray tracing traces `r` on: the object it reaches is the one **in the mirror**
  (`"environment"` if the ray escapes);
* environment mapping never intersects `r` with the scene: what the mirror shows is
  the environment map at `r`, whatever lies along it.

The ids are only worth something if the renders agree with them; section 3 checks that.
"""),
("code", r"""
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
"""),
("code", r"""
palette = {ENV: (0.6, 0.8, 1.0), "": (0, 0, 0), "mirror": (0.8, 0.8, 0.8),
           "mirror_frame": (0.3, 0.2, 0.1), "floor": (0.5, 0.5, 0.5),
           "A_red_sphere": (0.9, 0.1, 0.1), "B_green_cube": (0.1, 0.8, 0.1),
           "C_blue_sphere": (0.1, 0.2, 0.9), "D_yellow_cube": (0.9, 0.8, 0.1)}
def id_image(ids):
    return np.array([[palette[v] for v in row] for row in ids])
seen_rt = np.where(on_mirror, in_mirror_rt, direct)
seen_em = np.where(on_mirror, in_mirror_em, direct)
fig, ax = plt.subplots(1, 2, figsize=(8, 4.2))
ax[0].imshow(id_image(seen_rt)); ax[0].set_title("ids, ray tracing")
ax[1].imshow(id_image(seen_em)); ax[1].set_title("ids, environment mapping")
for a in ax: a.axis("off")
plt.show()
"""),
("md", r"""
## 3. Do the renders agree with the ids?

* On mirror pixels whose reflected ray escapes, both renders equal `E(r)`.
* Where the ray-traced reflection reaches B, the ray-traced render is green and the
  environment-mapped render is still `E(r)`: the cube is missing from its mirror.
* Off the mirror the two renders are the same computation (direct lighting of the
  camera ray's hit): they differ by noise only.
"""),
("code", r"""
def interior(mask):
    m = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return m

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
"""),
("md", r"""
## Conclusions

Computed from the ids and the renders above; the assertions fail if the scene or the
integrators change what the images mean.
"""),
("code", r"""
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
"""),
]


NB04 = [
("md", r"""
# Per-vertex versus per-fragment environment lookups

Where is the reflection vector computed? The `envmapping` integrator's `lookup`
parameter chooses:

* `fragment` (per pixel sample, the correct method): `r` is computed from the
  interpolated normal and the viewing direction at the hit point, and `E(r)` looked up;
* `vertex` (the lecture's rejected "solution 1"): `r` and `E(r)` are computed at the
  three vertices of the hit triangle only, and the three *colours* are interpolated
  with the hit's barycentric coordinates.

On a **square mirror** (two triangles) the vertex lookup shows four environment
colours blended across the square instead of a reflection; on a **coarse sphere** it
blurs the reflection at the scale of the facets. This notebook renders both lookups,
checks the per-vertex images against their definition (every pixel inside a triangle
is a convex combination of its three vertex colours) and measures how far each lookup
is from the reflection of an exact sphere.

`QUALITY` sets the image size and samples (0 for CI).
"""),
("code", r"""
QUALITY = 0          # 0: CI (96 px, 8 spp); 1: 256 px, 32 spp
RES = [96, 256][QUALITY]
SPP = [8, 32][QUALITY]
SPHERE_SEGMENTS = 8  # the coarse sphere: 8 x 4 quads (16 x 8 after splitting)
HDRI = "../mirrorenv/data/hdri/courtyard.exr"
EXPOSURE = 0.5       # display only
"""),
("code", r"""
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import shapes
from mirrorenv.imageio import linear_to_srgb

def sensor(origin, target, fov=40):
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=target, up=[0, 1, 0]),
            "sampler": {"type": "independent", "sample_count": SPP},
            "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}}}

MIRROR = {"type": "conductor", "material": "none"}
def scene_with(shape):
    return mirrorenv.load_scene({"type": "scene",
                                 "sensor": sensor([0, 0, 4], [0, 0, 0]),
                                 "env": {"type": "envmap", "filename": HDRI},
                                 "mirror": shape})

def render(scene, lookup):
    return mirrorenv.render(scene, integrator=mi.load_dict({"type": "envmapping", "lookup": lookup}),
                            numpy=True, progress=False)
"""),
("md", r"""
## 1. A square mirror: two triangles

A 2 x 2 square facing the camera, tilted back by 25 degrees and turned by 20 degrees
about the vertical so that it reflects the courtyard's roof beams (detail to lose).
"""),
("code", r"""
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
"""),
("code", r"""
def interior(mask):
    m = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return m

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
"""),
("md", r"""
## 2. A coarse sphere

A unit sphere as a surface of revolution with 8 segments around and 4 along a
meridian (interpolated vertex normals), against the exact `sphere` shape rendered per
fragment (the reference reflection).
"""),
("code", r"""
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
fig, ax = plt.subplots(1, 3, figsize=(12, 4.2))
for a_, img, t in zip(ax, (sp_true, sp_frag, sp_vert), ("exact sphere", "coarse, per fragment", "coarse, per vertex")):
    a_.imshow(linear_to_srgb(EXPOSURE * img)); a_.set_title(t); a_.axis("off")
plt.show()
"""),
("md", r"""
## Conclusions
"""),
("code", r"""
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
"""),
]


NB02 = [
("md", r"""
# Cube maps versus sphere maps

Two ways to store the environment `E(r)` as images, and what each does to the sphere
of directions:

* **cube map** (Greene 1986; OpenGL's `GL_TEXTURE_CUBE_MAP`): project `r` onto the
  unit cube; the component of largest magnitude picks one of six faces, the other two
  index into it (`mirrorenv.mapping.cube_face_uv`);
* **sphere map** (OpenGL's `GL_SPHERE_MAP`, a photograph of a mirror ball):
  `m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)`, `s = rx/m + 1/2`, `t = ry/m + 1/2`
  (`mirrorenv.mapping.sphere_map_st`): all directions in one disk, `+z` at the centre,
  `-z` smeared over the whole rim.

This notebook draws both indexings on a direction-coded test function and checks them
against OpenGL's table, measures the solid angle per texel of each, quantifies the
sphere map's resolution against the angle from its centre direction (and compares it
with the analytic curves), and converts a real HDRI lat-long -> cube -> lat-long and
lat-long -> sphere -> lat-long to see where each round trip loses detail.

`QUALITY` sets the diagram resolution and the conversion filter (0 for CI).
"""),
("code", r"""
QUALITY = 0          # 0: CI (64-texel diagrams); 1: 128; 2: 256 and 8x8 conversion sub-samples
N = [64, 128, 256][QUALITY]       # cube-face and sphere-map size of the diagrams
SAMPLES = [4, 4, 8][QUALITY]      # sub-samples per texel axis in the HDRI conversions
HDRI = "../mirrorenv/data/hdri/courtyard.exr"
"""),
("code", r"""
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import mapping, convert
from mirrorenv.imageio import linear_to_srgb

def to_np(v):
    # Dr.Jit 3-vector of width n -> (n, 3) NumPy
    return np.array(v).T

def angle_deg(a, b):
    # angle between unit vectors, rows of a and b (..., 3)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))
print(mi.variant())
"""),
("md", r"""
## 1. The indexing, drawn

The test function colours a local direction `d` (Mitsuba's frame, +Y up) by
`(1 + d)/2` (+X red, +Y green, +Z blue) and draws the 30-degree lines of latitude and
longitude in dark. Every texel of a cube face and of a sphere map gets the colour of
the direction at its centre, found with the *inverse* mappings
(`mapping.cube_direction`, `mapping.sphere_map_direction`); the pictures therefore show
what the forward lookups will read back.

OpenGL's cube frame is left-handed seen from inside, so it is the local frame mirrored
in x (`mapping.local_to_cube`: `d_cube = (-x, y, z)`); the faces below are named in the
cube frame, as in OpenGL's table.
"""),
("code", r"""
LINE = max(0.6, 180.0 / N)    # line half-width in degrees: about half a texel of the sphere map

def test_function(d):
    # (n, 3) unit local directions -> (n, 3) colours
    c = 0.5 * (1.0 + d)
    theta = np.degrees(np.arccos(np.clip(d[:, 1], -1, 1)))          # from +Y
    phi = np.degrees(np.arctan2(d[:, 0], -d[:, 2])) % 360.0         # envmap's longitude
    near = lambda a: np.abs((a + 15.0) % 30.0 - 15.0) < LINE
    line = near(theta) | (near(phi) & (np.minimum(theta, 180 - theta) > 12))
    return np.where(line[:, None], 0.15 * c, c)

jj, ii = np.mgrid[0:N, 0:N]                   # row j, column i of a face / sphere map
uv = mi.Point2f(((ii + 0.5) / N).ravel(), ((jj + 0.5) / N).ravel())
face_dir = np.zeros((6, N, N, 3))             # cube-frame directions of the texel centres
face_rgb = np.zeros((6, N, N, 3))
for f in range(6):
    d_cube = mapping.cube_direction(mi.UInt32(f), uv)
    face_dir[f] = to_np(d_cube).reshape(N, N, 3)
    face_rgb[f] = test_function(to_np(mapping.cube_to_local(d_cube))).reshape(N, N, 3)

# OpenGL's table 8.19, written out as in the specification: (sc, tc, ma) per major axis.
GL_TABLE = [("+x", lambda r: (-r[2], -r[1], r[0])), ("-x", lambda r: (r[2], -r[1], r[0])),
            ("+y", lambda r: (r[0], r[2], r[1])), ("-y", lambda r: (r[0], -r[2], r[1])),
            ("+z", lambda r: (r[0], -r[1], r[2])), ("-z", lambda r: (-r[0], -r[1], r[2]))]
GL_TEXT = ["sc=-rz tc=-ry", "sc=+rz tc=-ry", "sc=+rx tc=+rz",
           "sc=+rx tc=-rz", "sc=+rx tc=-ry", "sc=-rx tc=-ry"]

rng = np.random.default_rng(1)
r = rng.normal(size=(20000, 3)); r /= np.linalg.norm(r, axis=1, keepdims=True)
a = np.abs(r)
gl_face = np.where((a[:, 0] >= a[:, 1]) & (a[:, 0] >= a[:, 2]), np.where(r[:, 0] >= 0, 0, 1),
                   np.where(a[:, 1] >= a[:, 2], np.where(r[:, 1] >= 0, 2, 3), np.where(r[:, 2] >= 0, 4, 5)))
gl_st = np.zeros((len(r), 2))
for f, (_, row) in enumerate(GL_TABLE):
    sc, tc, ma = row(r.T)
    m = gl_face == f
    gl_st[m] = np.stack([(sc / np.abs(ma) + 1) / 2, (tc / np.abs(ma) + 1) / 2], -1)[m]
f_ours, uv_ours = mapping.cube_face_uv(mi.Vector3f(r.T))
table_face_ok = np.array_equal(np.array(f_ours), gl_face)
table_uv_err = np.abs(to_np(uv_ours)[:, :2] - gl_st).max()
# Round trip of every texel centre: cube_face_uv(cube_direction(f, uv)) = (f, uv).
rt_face, rt_uv = mapping.cube_face_uv(mi.Vector3f(face_dir.reshape(-1, 3).T))
texel_face_ok = np.array_equal(np.array(rt_face), np.repeat(np.arange(6), N * N))
texel_uv_err = np.abs(to_np(rt_uv)[:, :2] - np.tile(to_np(uv)[:, :2], (6, 1))).max()
print(f"cube_face_uv vs OpenGL's table on {len(r)} random directions: faces equal: "
      f"{table_face_ok}, max |uv| difference {table_uv_err:.1e}")
print(f"texel centres round trip: faces equal: {texel_face_ok}, max |uv| error {texel_uv_err:.1e}")
"""),
("md", r"""
The faces laid out as a horizontal cross, each in its stored orientation (`s` along
the columns, `t` down the rows, row 0 at the top). If the layout is right, the cross
is seamless: the angle between the directions of two texels facing each other across
a seam is the same as between two neighbours inside a face.
"""),
("code", r"""
CROSS = {(0, 1): 2, (1, 0): 1, (1, 1): 4, (1, 2): 0, (1, 3): 5, (2, 1): 3}   # (row, col) -> face
canvas = np.ones((3 * N, 4 * N, 3))
for (rw, cl), f in CROSS.items():
    canvas[rw * N:(rw + 1) * N, cl * N:(cl + 1) * N] = face_rgb[f]
fig, ax = plt.subplots(1, 1, figsize=(10, 7.8))
ax.imshow(canvas, interpolation="nearest")
for (rw, cl), f in CROSS.items():
    x0, y0 = cl * N, rw * N
    ax.text(x0 + N / 2, y0 + N / 2, f"{mapping.CUBE_FACES[f]} (face {f})\n{GL_TEXT[f]}",
            ha="center", va="center", fontsize=9, color="black",
            bbox=dict(facecolor="white", alpha=0.75, lw=0))
    ax.annotate("", xy=(x0 + 0.4 * N, y0 + 0.07 * N), xytext=(x0 + 0.05 * N, y0 + 0.07 * N),
                arrowprops=dict(arrowstyle="->", color="white", lw=1.5))
    ax.annotate("", xy=(x0 + 0.05 * N, y0 + 0.42 * N), xytext=(x0 + 0.05 * N, y0 + 0.07 * N),
                arrowprops=dict(arrowstyle="->", color="white", lw=1.5))
    ax.text(x0 + 0.42 * N, y0 + 0.07 * N, "s", color="white", va="center", fontsize=10)
    ax.text(x0 + 0.05 * N, y0 + 0.5 * N, "t", color="white", ha="center", fontsize=10)
ax.set_title("cube map of the test function (OpenGL faces, horizontal cross)")
ax.axis("off")
plt.show()

# Seams of the cross: (face on the left/top, face on the right/bottom, horizontal?)
seams = [(1, 4, True), (4, 0, True), (0, 5, True), (5, 1, True), (2, 4, False), (4, 3, False)]
seam_step = []
for fa, fb, horizontal in seams:
    if horizontal:
        seam_step.append(angle_deg(face_dir[fa][:, -1], face_dir[fb][:, 0]).max())
    else:
        seam_step.append(angle_deg(face_dir[fa][-1, :], face_dir[fb][0, :]).max())
# The step between the last two texels of a face, next to the edge (the smallest steps
# of a face: a texel there subtends less, by (1 + a^2 + b^2)^(3/2)).
edge_step = angle_deg(face_dir[:, :, -1], face_dir[:, :, -2]).max()
print(f"largest angle between neighbouring texel centres: across the cross's seams "
      f"{max(seam_step):.3f} deg, between a face's last two columns {edge_step:.3f} deg, "
      f"at a face's centre {np.degrees(2.0 / N):.3f} deg")
"""),
("md", r"""
The sphere map of the same function: row 0 at the top is `t = 1`. The circles are the
directions at angle `alpha` from the centre direction +Z, at disk radius
`sin(alpha / 2)` (the ball's normal is half-way between the viewer and `r`).
"""),
("code", r"""
st = mi.Point2f(((ii + 0.5) / N).ravel(), (1.0 - (jj + 0.5) / N).ravel())
r_sph, valid = mapping.sphere_map_direction(st)
in_disk = np.array(valid).reshape(N, N)
sph_dir = to_np(mapping.sphere_to_local(r_sph)).reshape(N, N, 3)
sph_rgb = np.where(in_disk[..., None], test_function(sph_dir.reshape(-1, 3)).reshape(N, N, 3), 1.0)

# Where the axes land: (column, row) in texels, from sphere_map_st.
axes_local = {"+X": (1, 0, 0), "+Y": (0, 1, 0), "+Z": (0, 0, 1), "-X": (-1, 0, 0), "-Y": (0, -1, 0)}
st_axes = to_np(mapping.sphere_map_st(mapping.local_to_sphere(mi.Vector3f(np.array(list(axes_local.values()), float).T))))
fig, ax = plt.subplots(1, 1, figsize=(6.5, 6.5))
ax.imshow(sph_rgb, interpolation="nearest", extent=(0, N, N, 0))
c = N / 2
for alpha in (45, 90, 135, 170):
    rho = np.sin(np.radians(alpha) / 2) * N / 2
    ax.add_patch(plt.Circle((c, c), rho, fill=False, color="white", lw=1, ls="--"))
    ax.text(c + rho * np.cos(np.radians(-60)), c - rho * np.sin(np.radians(-60)), f"{alpha}°",
            color="white", fontsize=9)
for (name, _), (s, t) in zip(axes_local.items(), st_axes[:, :2]):
    ax.plot(s * N, (1 - t) * N, "w+", ms=12, mew=2)
    ax.text(s * N + 1.5, (1 - t) * N - 1.5, name, fontsize=10,
            bbox=dict(facecolor="white", alpha=0.8, lw=0, pad=1))
ax.text(c, N + 2.5, "rim: -Z (behind the ball), every rim point", ha="center", va="top", fontsize=9)
ax.set_title("sphere map of the test function")
ax.axis("off")
plt.show()
expected_st = {"+X": (0.5 + 0.5 * np.sin(np.pi / 4), 0.5), "+Y": (0.5, 0.5 + 0.5 * np.sin(np.pi / 4)),
               "+Z": (0.5, 0.5), "-X": (0.5 - 0.5 * np.sin(np.pi / 4), 0.5),
               "-Y": (0.5, 0.5 - 0.5 * np.sin(np.pi / 4))}
sphere_axes_err = max(np.abs(np.array(expected_st[k]) - st_axes[n, :2]).max()
                      for n, k in enumerate(axes_local))
print(f"axes in the sphere map: max |st - expected| {sphere_axes_err:.1e}")
"""),
("md", r"""
## 2. Solid angle per texel

`mapping.cube_texel_solid_angle` integrates `(1 + a^2 + b^2)^(-3/2)` exactly over each
texel of a face (`a, b` in [-1, 1] on the face plane at distance 1);
`mapping.sphere_texel_solid_angle` is 16 times the texel's area inside the disk in
`(s, t)` units, because `d omega = 16 ds dt` for the sphere map (Lambert's equal-area
azimuthal projection: `rho = sin(alpha/2)` gives `d omega = 4 rho drho dphi`).
"""),
("code", r"""
om_cube = mapping.cube_texel_solid_angle(N)          # (6, N, N) sr
om_sph = mapping.sphere_texel_solid_angle(N)         # (N, N) sr, 0 outside the disk
a_c = (2 * (ii + 0.5) / N - 1); b_c = (2 * (jj + 0.5) / N - 1)
om_first_order = (2.0 / N) ** 2 / (1 + a_c ** 2 + b_c ** 2) ** 1.5
full = om_sph > 0
inside = np.isclose(om_sph, 16.0 / N ** 2, rtol=1e-9)   # texels entirely inside the disk
print(f"cube: total {om_cube.sum():.9f} sr (4 pi = {4 * np.pi:.9f}); centre/corner texel "
      f"ratio {om_cube[4].max() / om_cube[4].min():.3f} (3^1.5 = {3 ** 1.5:.3f} as N grows); "
      f"first-order formula max rel. error {np.abs(om_first_order / om_cube[4] - 1).max():.1e}")
print(f"sphere: total {om_sph.sum():.9f} sr; {inside.sum()} of {full.sum()} texels are "
      f"entirely inside the disk, all with 16/N^2 = {16 / N**2:.3e} sr; the {full.sum() - inside.sum()} "
      f"rim texels cut by the circle have less")
fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
h = ax[0].imshow(om_cube[4] * N ** 2 / 4, cmap="viridis"); ax[0].set_title("cube face: solid angle x N²/4")
fig.colorbar(h, ax=ax[0], fraction=0.046)
h = ax[1].imshow(np.where(full, om_sph * N ** 2 / 16, np.nan), cmap="viridis", vmin=0, vmax=1.05)
ax[1].set_title("sphere map: solid angle x N²/16")
fig.colorbar(h, ax=ax[1], fraction=0.046)
for a_ in ax: a_.axis("off")
plt.show()
"""),
("md", r"""
## 3. Resolution against the angle from the centre direction

**Texels per steradian.** On a cube face the density at angle `theta` from the face
centre is `N^2 / (4 cos^3 theta)`: the corners (`theta = 54.7` degrees) hold
`3^1.5 = 5.2` times more texels per steradian than the centre. The sphere map holds
`N^2 / 16` texels per steradian *at every angle*: it is equal-area, and counting the
texel centres in bands of `alpha` (the angle from its centre direction +Z) measures
exactly that.

**Texels per radian.** What degrades at the rim is the shape of the texels. A circle
of radius `rho = sin(alpha/2)` has `dρ/dα = cos(alpha/2)/2`; one texel is `2/N` disk
units wide, so it spans `4 / (N cos(alpha/2))` radians *radially* (towards -Z) and
`4 cos(alpha/2) / N` *tangentially*. At the rim the radial extent diverges: a texel
near the rim is a thin sliver that smears a wide band of directions into one colour.
We measure both from the directions of neighbouring texel centres on the row through
the centre (stepping along `s` is radial there, along `t` tangential).
"""),
("code", r"""
# Cube: density of every texel of one face (1 / exact solid angle) against theta.
theta_cube = np.degrees(np.arccos(1.0 / np.sqrt(1 + a_c ** 2 + b_c ** 2))).ravel()
dens_cube = (1.0 / om_cube[4]).ravel()
th = np.linspace(0, np.degrees(np.arccos(1 / np.sqrt(3))), 100)
dens_cube_analytic = lambda t: N ** 2 / (4 * np.cos(np.radians(t)) ** 3)

# Sphere: texel centres counted in rings of the disk (4 texels wide), over the ring's
# solid angle (4 times its disk area). Rings rather than bands of alpha: near the rim a
# 10-degree band is thinner than a texel and counting lattice points in it is noise.
rho_c = np.hypot(2 * (ii + 0.5) / N - 1, 2 * (jj + 0.5) / N - 1)    # disk radius of texel centres
ring_edges = np.linspace(0, 1, N // 8 + 1)
counts = np.array([((rho_c >= r0) & (rho_c < r1)).sum() for r0, r1 in zip(ring_edges[:-1], ring_edges[1:])])
ring_sr = 4 * np.pi * (ring_edges[1:] ** 2 - ring_edges[:-1] ** 2)
dens_sph = counts / ring_sr
mid = np.degrees(2 * np.arcsin(np.sqrt(0.5 * (ring_edges[1:] ** 2 + ring_edges[:-1] ** 2))))
alpha_sph = angle_deg(sph_dir, np.array([0.0, 0.0, 1.0]))

# Sphere: the angle between neighbouring texel centres along the horizontal diameter
# t = 1/2 (right half): a step along s is radial there, a step along t tangential.
x_k = (np.arange(N // 2, N - 1) + 0.5) / N
dirs = lambda s, t: to_np(mapping.sphere_map_direction(mi.Point2f(s, t))[0])
radial = angle_deg(dirs(x_k, 0.5), dirs(x_k + 1.0 / N, 0.5))
alpha_r = np.degrees(2 * np.arcsin(2 * (x_k + 0.5 / N) - 1))       # at the step's midpoint
tangential = angle_deg(dirs(x_k, 0.5 - 0.5 / N), dirs(x_k, 0.5 + 0.5 / N))
alpha_t = np.degrees(2 * np.arcsin(np.hypot(2 * x_k - 1, 1.0 / N)))
al = np.linspace(0, 179, 300)
radial_analytic = lambda a: np.degrees(4 / (N * np.cos(np.radians(a) / 2)))
tangential_analytic = lambda a: np.degrees(4 * np.cos(np.radians(a) / 2) / N)
# The outermost ring one texel wide (disk radius 1 - 2/N .. 1) spans alpha from:
ring_alpha0 = np.degrees(2 * np.arcsin(1 - 2.0 / N))

fig, ax = plt.subplots(1, 2, figsize=(12, 4.4))
ax[0].semilogy(theta_cube, dens_cube, ".", ms=2, color="tab:orange", label="cube face: texels (1 / solid angle)")
ax[0].semilogy(th, dens_cube_analytic(th), "-", color="tab:red", lw=1, label="cube: N²/(4 cos³θ)")
ax[0].semilogy(mid, dens_sph, "o", color="tab:blue", label="sphere: texel centres per ring / ring sr")
ax[0].axhline(N ** 2 / 16, color="tab:cyan", lw=1, label="sphere: N²/16")
ax[0].set_xlabel("angle from the face centre (cube) or from +Z (sphere), degrees")
ax[0].set_ylabel("texels per steradian"); ax[0].legend(fontsize=8)
ax[1].semilogy(alpha_r, radial, "o", ms=3, color="tab:blue", label="sphere, radial (measured)")
ax[1].semilogy(al, radial_analytic(al), color="tab:cyan", lw=1, label="4 / (N cos(α/2))")
ax[1].semilogy(alpha_t, tangential, "s", ms=3, color="tab:green", label="sphere, tangential (measured)")
ax[1].semilogy(al, tangential_analytic(al), color="lime", lw=1, label="4 cos(α/2) / N")
ax[1].axhline(np.degrees(2.0 / N), color="tab:red", lw=1, ls="--", label="cube face centre, 2/N")
ax[1].axvspan(ring_alpha0, 180, color="grey", alpha=0.2, label="outermost texel ring")
ax[1].set_xlabel("α, angle from +Z (degrees)"); ax[1].set_ylabel("texel size (degrees)")
ax[1].legend(fontsize=8)
plt.show()

band_err = np.abs(dens_sph / (N ** 2 / 16) - 1)
radial_err = np.abs(radial / radial_analytic(alpha_r) - 1).max()
tangential_err = np.abs(tangential / tangential_analytic(alpha_t) - 1).max()
# The outermost texel of the row (s from 1 - 1/N to the rim s = 1) against the centre
# texel (s from 1/2 to 1/2 + 1/N), both radial, measured through sphere_map_direction.
dir_at = lambda s: to_np(mapping.sphere_map_direction(mi.Point2f(s, 0.5))[0])[0]
rim_span = angle_deg(dir_at(1.0 - 1.0 / N), dir_at(1.0))
centre_span = angle_deg(dir_at(0.5), dir_at(0.5 + 1.0 / N))
rim_over_centre = rim_span / centre_span
rim_over_centre_analytic = (180.0 - ring_alpha0) / np.degrees(4.0 / N)
print("sphere map texels per sr / (N^2/16) per ring of the disk:", np.round(dens_sph / (N ** 2 / 16), 3),
      "at alpha", np.round(mid).astype(int))
print(f"measured vs analytic texel size: radial max rel. error {radial_err:.3f}, "
      f"tangential {tangential_err:.3f}")
print(f"radial texel size: {centre_span:.2f} deg at the centre, {rim_span:.2f} deg for the "
      f"outermost texel (alpha {ring_alpha0:.1f}..180 deg): {rim_over_centre:.2f} x "
      f"(analytic {rim_over_centre_analytic:.2f}, about sqrt(N) = {np.sqrt(N):.1f})")
"""),
("md", r"""
## 4. Round trips through a real HDRI

The HDRI (Poly Haven "courtyard", 1024 x 512, `mirrorenv/data/hdri/`) is converted
with `mirrorenv.convert` (every destination texel a box-filtered average of
`SAMPLES^2` bilinear lookups) to a cube map of `N = H/2` and a sphere map of `N = H`
(the module's defaults: the same angular resolution at each map's best-sampled point)
and back to a lat-long map of the original size. A third round trip, lat-long ->
lat-long, is the baseline: the blur of resampling twice, with no change of form.

The error is measured as displayed (sRGB of the radiance clipped to [0, 1]): the sun's
few texels would dominate a linear error. It is averaged, weighted by solid angle, in
bands of the angle `alpha` from the sphere map's centre direction +Z.
"""),
("code", r"""
env = np.maximum(mirrorenv.read_image(HDRI), 0.0)       # (H, 2H, 3), tiny negatives clamped
H = env.shape[0]
conv = lambda x, a, b, **kw: convert.convert(x, a, b, samples=SAMPLES, progress=False, **kw)
cube = conv(env, "latlong", "cube")
sphere = conv(env, "latlong", "sphere")
back = {"lat-long (baseline)": conv(conv(env, "latlong", "latlong"), "latlong", "latlong", size=H),
        "cube": conv(cube, "cube", "latlong", size=H),
        "sphere": conv(sphere, "sphere", "latlong", size=H)}
print(f"lat-long {env.shape} -> cube {cube.shape}, sphere {sphere.shape} -> lat-long {back['cube'].shape}")

# Direction and solid angle of every lat-long texel (envmap's convention).
u = (np.arange(2 * H) + 0.5) / (2 * H)
v = np.arange(H) / (H - 1)
U, V = np.meshgrid(u, v)
dz = -np.cos(2 * np.pi * U) * np.sin(np.pi * V)
alpha_ll = np.degrees(np.arccos(np.clip(dz, -1, 1)))
sa_ll = mapping.latlong_texel_solid_angle(H, 2 * H)
shown = lambda x: linear_to_srgb(x)
err = {k: np.abs(shown(b) - shown(env)).mean(-1) for k, b in back.items()}
edges_ll = np.arange(0, 181, 10)
def banded(e):
    return np.array([(e * sa_ll)[m].sum() / sa_ll[m].sum()
                     for m in ((alpha_ll >= a0) & (alpha_ll < a1)
                               for a0, a1 in zip(edges_ll[:-1], edges_ll[1:]))])
err_band = {k: banded(e) for k, e in err.items()}
mid_ll = 0.5 * (edges_ll[:-1] + edges_ll[1:])

fig, ax = plt.subplots(2, 2, figsize=(12, 7.2))
ax[0, 0].imshow(shown(env)); ax[0, 0].set_title("original (lat-long, centre +Z)")
for a_, k in zip((ax[0, 1], ax[1, 0]), ("cube", "sphere")):
    h = a_.imshow(err[k], cmap="inferno", vmin=0, vmax=0.25)
    a_.contour(alpha_ll, levels=[150], colors="cyan", linewidths=0.7)
    a_.set_title(f"|error| after lat-long -> {k} -> lat-long (cyan: alpha = 150°)")
for a_ in (ax[0, 0], ax[0, 1], ax[1, 0]): a_.axis("off")
for k, e in err_band.items():
    ax[1, 1].plot(mid_ll, e, "o-", label=k)
ax[1, 1].set_xlabel("α, angle from the sphere map's centre +Z (degrees)")
ax[1, 1].set_ylabel("mean |sRGB error|"); ax[1, 1].legend(fontsize=8)
plt.tight_layout(); plt.show()

def ratio(k, lo, hi):
    m = (alpha_ll >= lo) & (alpha_ll < hi)
    return (err[k] * sa_ll)[m].sum() / (err["cube"] * sa_ll)[m].sum()
ratio_centre = ratio("sphere", 0, 90)      # the front hemisphere
ratio_rim = ratio("sphere", 150, 180)      # the last 30 degrees before -Z
cube_over_baseline = (err["cube"] * sa_ll).sum() / (err["lat-long (baseline)"] * sa_ll).sum()
print("mean |sRGB error| per 10-degree band of alpha:")
for k, e in err_band.items():
    print(f"  {k:20s}", np.round(e, 4))
print(f"sphere / cube error: {ratio_centre:.2f} for alpha < 90, {ratio_rim:.2f} for alpha > 150; "
      f"cube / baseline over the sphere: {cube_over_baseline:.2f}")
"""),
("md", r"""
## Conclusions

Computed above; the assertions fail if the mappings or the conversions change what
these numbers mean.
"""),
("code", r"""
# The cube indexing is OpenGL's table, and the cross layout is seamless: across a seam
# the step is that between a face's last two texels (the two half-texels either side
# of the edge; 10 % for the first-order difference), where a wrong orientation of
# any face would jump by tens of degrees.
assert table_face_ok and table_uv_err < 1e-5 and texel_face_ok and texel_uv_err < 1e-5
assert max(seam_step) < 1.1 * edge_step
# The sphere map puts +Z at the centre and the axes at radius sin(45 deg).
assert sphere_axes_err < 1e-5
# Solid angles: both maps cover 4 pi; a cube face's corner texels are about 3^1.5
# times smaller than its centre texels (the exact ratio approaches it as N grows);
# every sphere texel entirely inside the disk has the same solid angle 16/N^2.
assert abs(om_cube.sum() - 4 * np.pi) < 1e-9 and abs(om_sph.sum() - 4 * np.pi) < 1e-9
assert abs(om_cube[4].max() / om_cube[4].min() / 3 ** 1.5 - 1) < 0.1
assert np.allclose(om_sph[inside], 16.0 / N ** 2, rtol=1e-9) and inside.sum() > 0.9 * full.sum()
# Texels per steradian: constant N^2/16 for the sphere map at every angle (counting
# texel centres per ring 4 texels wide: the count of lattice points in a ring is off
# by up to about its perimeter / area in texels: under 10 % here), while the cube's density
# follows N^2 / (4 cos^3 theta) (the formula is first order in the texel size: 1/N).
assert band_err.max() < 0.1
assert np.allclose(dens_cube, dens_cube_analytic(theta_cube), rtol=1.0 / N)
# Texels per radian: the measured sizes follow 4/(N cos(alpha/2)) and 4 cos(alpha/2)/N
# (within a few %: a neighbour step is a finite difference of a curved mapping), and
# the outermost texel spans about sqrt(N) times the radial extent of a centre texel
# (the analytic ratio within 1 %).
assert radial_err < 0.05 and tangential_err < 0.05
assert abs(rim_over_centre / rim_over_centre_analytic - 1) < 0.01 and rim_over_centre > 5
# Round trips: at the front the sphere map loses no more than the cube map (within
# 50 %); in the last 30 degrees before -Z it loses more than twice as much: the
# sphere map's resolution collapses at its rim, the cube map's does not.
assert ratio_centre < 1.5
assert ratio_rim > 2.0
# The cube round trip loses little more than resampling twice without a change of
# form (within 50 %, over the whole sphere): its resolution holds everywhere.
assert cube_over_baseline < 1.5
print(f"1. Cube indexing = OpenGL's table; the cross's seams step {max(seam_step):.2f} deg, "
      f"as a face's edge texels ({edge_step:.2f} deg).")
print(f"2. Cube texel solid angle varies {om_cube[4].max() / om_cube[4].min():.2f} x over a face; "
      f"the sphere map is equal-area ({16 / N**2:.2e} sr per texel).")
print(f"3. Sphere map: {N**2 / 16:.0f} texels/sr at every angle, but its radial texel size "
      f"grows from {centre_span:.2f} deg at the centre to {rim_span:.1f} deg for the outermost "
      f"ring ({rim_over_centre:.1f} x).")
print(f"4. HDRI round trip error, sphere / cube: {ratio_centre:.2f} at the front, {ratio_rim:.2f} "
      f"near -Z; the cube's is {cube_over_baseline:.2f} x that of resampling twice.")
"""),
]


NB03 = [
("md", r"""
# Refraction: Snell's law, total internal reflection and Fresnel

A smooth dielectric interface splits a ray in two:

* the **refracted** ray obeys Snell's law `eta_i sin(theta_i) = eta_t sin(theta_t)`
  (`mirrorenv.optics.refract`); leaving a denser medium beyond the critical angle
  `theta_c = asin(1 / eta)` there is no refracted ray: **total internal reflection**;
* the **reflected** ray carries the Fresnel reflectance `F(theta_i, eta)`
  (`mirrorenv.optics.fresnel`, Mitsuba's unpolarized `mi.fresnel`), the refracted one
  `1 - F`.

This notebook draws Snell's law and the Fresnel curves for water (`eta = 1.33`) and
glass (`eta = 1.5`) and checks the critical angle and the project's `glass` BSDF
against them. Then it renders a **glass sphere** and the **glasses** of
`scenes/refraction.xml` with the two algorithms of the lecture:

* **ray-traced refraction** (`mirror` integrator): every interface is crossed, with
  Fresnel, Snell and total internal reflection at each;
* **environment-mapped refraction** (`envmapping` integrator): the camera ray is
  refracted *once*, at the first surface, and `F E(r) + (1 - F) E(t)` is looked up in
  the environment map, as a real-time shader does;

and shows where, and why, they differ.

`QUALITY` sets the image size and samples (0 for CI).
"""),
("code", r"""
QUALITY = 0          # 0: CI (96 px, 32 / 64 spp); 1: 192 px, 64 / 128 spp; 2: 320 px, 256 spp
RES = [96, 192, 320][QUALITY]
SPP = [32, 64, 256][QUALITY]          # glass sphere
SPP_GLASSES = [64, 128, 256][QUALITY] # scenes/refraction.xml (the studio's lamps are bright: noisy)
ETAS = {"water": 1.33, "glass": 1.5}
MAX_DEPTH = 16                        # the mirror integrator's default
HDRI = "../mirrorenv/data/hdri/courtyard.exr"
SCENE = "../scenes/refraction.xml"
EXPOSURE = 0.5                        # display only
"""),
("code", r"""
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import optics
from mirrorenv import compare as cmp
from mirrorenv.imageio import linear_to_srgb

LUM = np.array([0.2126, 0.7152, 0.0722])
to_np = lambda v: np.array(v).T       # Dr.Jit 3-vector of width n -> (n, 3)

def interior(mask):
    # pixels whose 3x3 neighbourhood is all in mask (drops partly covered edge pixels)
    m = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return m
print(mi.variant())
"""),
("md", r"""
## 1. Snell's law and the Fresnel curves

Angles of incidence from 0 to 90 degrees in steps of 0.01 degree, for light arriving
from outside (air -> water/glass) and from inside (water/glass -> air). In the
project's convention (`mirrorenv.optics`), `cos_theta_i` is positive on the side the
normal points to (outside) and negative on the other.
"""),
("code", r"""
theta = np.linspace(0.0, 90.0, 9001)
cos_i = np.cos(np.radians(theta))
d_in = mi.Vector3f(np.sin(np.radians(theta)), 0.0, -cos_i)     # towards the surface, n = +z
n_z = mi.Vector3f(0.0, 0.0, 1.0)
curve = {}
for name, eta in ETAS.items():
    F_out_in = np.array(optics.fresnel(mi.Float(cos_i), eta)[0])      # arriving from outside
    F_in_out = np.array(optics.fresnel(mi.Float(-cos_i), eta)[0])     # arriving from inside
    t, _, ok = optics.refract(d_in, n_z, eta)
    sin_t = np.hypot(*to_np(t)[:, :2].T)
    t2, _, ok2 = optics.refract(mi.Vector3f(np.sin(np.radians(theta)), 0.0, cos_i), n_z, eta)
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
"""),
("md", r"""
The `glass` BSDF (`plugins/bsdfs/glass.py`) chooses between its two lobes at random,
reflection with probability `F`. Sampling it many times at a few angles, from both
sides, the fraction of reflected samples must be `F` to within binomial noise (and 1
beyond the critical angle).
"""),
("code", r"""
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
            F = float(np.array(optics.fresnel(mi.Float(float(side * np.cos(np.radians(a)))), eta)[0])[0])
            sigma = np.sqrt(max(F * (1 - F), 1e-12) / M)
            bsdf_check.append((name, side, a, frac, F, abs(frac - F) / max(sigma, 1e-12)))
print(f"{'medium':6s} {'from':8s} {'theta':>6s} {'reflected':>10s} {'F':>8s} {'|diff|/sigma':>12s}")
for name, side, a, frac, F, z in bsdf_check:
    print(f"{name:6s} {'outside' if side > 0 else 'inside':8s} {a:6.1f} {frac:10.4f} {F:8.4f} {z:12.2f}")
"""),
("md", r"""
## 2. A glass sphere

A unit glass sphere (`eta = 1.5`) in the courtyard HDRI. For every pixel centre we
trace the light paths of the sphere in closed form with `mirrorenv.optics`: the
reflection `F1 E(r1)` at the first hit, and the refracted ray, which inside the sphere
meets the surface again and again, each time leaving with `1 - F` and reflecting with
`F`. Summing the paths the `mirror` integrator follows (at most `MAX_DEPTH` bounces)
gives the ray-traced pixel's expected value; `F1 E(r1) + (1 - F1) E(t1)` is the
environment-mapped one.

Inside a sphere every chord meets the surface at the angle it was refracted to, so
the angle of incidence inside is always below the critical angle: a glass sphere never
shows total internal reflection, and we check that on every traced path.
"""),
("code", r"""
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
    # two seeds: the average is the image, the difference its noise (mirrorenv.compare)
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
t1, F1, _ = optics.refract(ray.d, n1, ETA)
r1 = optics.reflect(ray.d, n1)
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
    t2, F2, ok = optics.refract(d, n2, ETA)
    tir_inside |= np.array(~ok & s2.is_valid() & si.is_valid())
    max_cos_gap = max(max_cos_gap, float(np.abs(np.array(dr.dot(d, n2) - cos_t1))[hit.ravel()].max()))
    if k == 0:
        t_exit = t2                  # the straight-through ray's exit direction
    L_rt += beta * (1.0 - F2) * env_radiance(ball, t2)
    beta = beta * F2
    d = optics.reflect(d, n2)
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
"""),
("code", r"""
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
"""),
("md", r"""
## 3. Glasses of glass and water (`scenes/refraction.xml`)

A tumbler of water and a wine glass on a chess board (glass `eta = 1.5`, water
`1.33`). Per pixel centre we trace the *transmitted chain*: the camera ray refracted
at every interface it meets (or reflected where it cannot refract), until it leaves
the glasses. It tells where total internal reflection happens and where the ray
traced image must show the board through the glass, which the environment-mapped
image cannot: it never traces beyond the first surface.

(Mitsuba merges meshes that share identical materials, so the tumbler and the wine
glass are one shape here; the water is its own.)
"""),
("code", r"""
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
    t, _, ok = optics.refract(cur.d, s.sh_frame.n, eta)      # t = reflect(d, n) where TIR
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
"""),
("code", r"""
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
for a_ in ax: a_.axis("off")
plt.show()
region = {k: interior(cls == k) for k in ("glass", "board", "environment")}
beyond = {k: float(gl_stats["beyond_noise"][m].mean()) for k, m in region.items()}
gl_ratio = {k: noise_ratio(grt, grt_sigma, gem, gem_sigma, m) for k, m in region.items()}
print("pixels beyond noise:", {k: f"{100 * v:.1f} %" for k, v in beyond.items()},
      "(interiors of each region)")
print("mean squared difference / noise variance:", {k: round(v, 3) for k, v in gl_ratio.items()})
print(cmp.summary(gl_stats, "ray traced", "env. mapped"))
"""),
("md", r"""
## Conclusions

Computed from the curves, the traced paths and the renders above.
"""),
("code", r"""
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
"""),
]


NB05 = [
("md", r"""
# Cross-check: our integrators against stock `path`

In a scene made only of mirrors and glass lit by an environment, the light paths the
project's `mirror` integrator follows (`E S* L`: camera, a chain of specular
reflections and refractions, the environment) are *all* the paths there are, and
Mitsuba's stock `path` integrator follows exactly the same ones: a delta BSDF gets no
emitter sampling, so there is nothing to weight by MIS. With the same depth limit
(`mirror`'s `max_depth` bounces = `path`'s `max_depth + 1` vertices) and no Russian
roulette, both are unbiased estimators of the same image. This notebook checks that:

1. the error of `mirror` against a high-sample `path` reference falls as
   `spp^(-1/2)` (slope -1/2 on a log-log plot) down to the smallest error measured,
   as it must if it converges to the same image: a bias would flatten the curve (a
   truncated `path` is shown as the negative control);
2. at high spp the mean difference of the two images is within its Monte Carlo error;
3. `envmapping`, exact for a single convex mirror in an environment (its reflected ray
   can hit nothing else), agrees with `path` there too.

`QUALITY` sets the image size and samples (0 for CI).
"""),
("code", r"""
QUALITY = 0          # 0: CI (64 px, up to 128 spp, reference 2 x 1024); 1: 128 px, 2 x 4096
RES = [64, 128][QUALITY]
SPPS = [1, 2, 4, 8, 16, 32, 64, 128]   # the convergence sweep
SEEDS = [4, 8][QUALITY]                # independent renders per spp
SPP_REF = [1024, 4096][QUALITY]        # per half of the reference (two halves)
MAX_DEPTH = 16
HDRI = "../mirrorenv/data/hdri/courtyard.exr"   # the HDRI with the lowest peak (sun ~50)
EXPOSURE = 0.5                                  # display only
"""),
("code", r"""
import time
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import compare as cmp
from mirrorenv.imageio import linear_to_srgb

MIRROR = {"type": "conductor", "material": "none"}
T = mi.ScalarTransform4f
def sensor(origin, target, fov):
    return {"type": "perspective", "fov": fov,
            "to_world": T().look_at(origin=origin, target=target, up=[0, 1, 0]),
            "sampler": {"type": "independent", "sample_count": 1},
            # box filter: every sample lands in one pixel, so pixels are independent
            "film": {"type": "hdrfilm", "width": RES, "height": RES, "rfilter": {"type": "box"}}}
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
ours = mi.load_dict({"type": "mirror", "max_depth": MAX_DEPTH})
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
"""),
("md", r"""
## 1. The two images at high spp

Each is rendered twice with different seeds (`SPP_REF` spp each): the average is the
image and the difference its per-pixel noise (the rule of `mirrorenv.compare`, per
channel: `noise_pair` above).
"""),
("code", r"""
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
"""),
("md", r"""
## 2. Error against samples per pixel

For each `spp` in `SPPS`, `SEEDS` independent `mirror` renders are compared with the
`path` reference `R`. If `mirror` converges to the same image `mu`, the expected mean
squared error over pixels is

    E[(m_spp - R)^2] = V / spp + E[(R - mu)^2],

the first term `mirror`'s variance, the second the reference's own noise, which is
estimated from its two halves (the mean of `ref_sigma^2`) and subtracted. What is
left falls as `1/spp`, its square root (the RMSE) as `spp^(-1/2)`. A bias `b` would add
`b^2` and flatten the curve at high spp. We fit the slope of `log RMSE` against
`log spp` by weighted least squares, with each point's standard error from the scatter
of its squared errors over the `RES^2 x SEEDS` pixels, and propagate those to the
slope's standard error.

The same sweep is run for the stock `path` itself (new seeds; the reference is
independent of it) and, as a negative control, for `path` truncated at 2 bounces
(`max_depth = 3`), which misses the longer chains and so converges to another image.
"""),
("code", r"""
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
"""),
("md", r"""
## 3. `envmapping` on a single mirror sphere

One mirror sphere in the environment: its reflected rays escape, so looking `E(r)` up
(environment mapping) is exact and `envmapping` must agree with `path` up to noise.
"""),
("code", r"""
single = mirrorenv.load_scene({"type": "scene", "sensor": sensor([0, 0, 4], [0, 0, 0], 36),
                               "env": {"type": "envmap", "filename": HDRI},
                               "ball": {"type": "sphere", "bsdf": MIRROR}})
em_integrator = mi.load_dict({"type": "envmapping"})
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
"""),
("md", r"""
## Conclusions

The tolerances:

* the slope: the fitted slope of `mirror` must be within 4 standard errors of -1/2
  (its standard error comes from the scatter of the squared errors, above), and that
  standard error must be small (< 0.02) for the test to mean something. The reference
  noise left after the subtraction is ~`sqrt(2 / (RES^2 SEEDS))` of `ref_var`, itself
  `max(SPPS) / (2 SPP_REF)` = 6 % of the last point's MSE: far below its error bar;
* the mean difference: within 4 standard errors per channel (a false alarm
  probability of ~2e-4 for each of three channels);
* the per-pixel rule (`mirrorenv.compare`, k = 4, here with 25 pooled samples per
  channel) would flag ~0.15 % of the pixels of two renders of the same image if the
  noise were the same over each 5 x 5 window; where it is not (glints of the sun) it
  flags more. So the fraction is compared with the null case measured above (a second
  `path` render against the reference): at most twice it, plus 0.5 % (about 20 pixels
  at 64 x 64, the scatter of such a count).
"""),
("code", r"""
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
"""),
]


def main() -> None:
    for name, cells in (("01_raytracing_vs_envmapping.ipynb", NB01),
                        ("02_cube_vs_sphere_maps.ipynb", NB02),
                        ("03_refraction.ipynb", NB03),
                        ("04_vertex_vs_fragment.ipynb", NB04),
                        ("05_cross_check.ipynb", NB05)):
        path = HERE / name
        nbformat.write(notebook(cells), str(path))
        print(f"notebooks/{name}: {len(cells)} cells")


if __name__ == "__main__":
    main()
