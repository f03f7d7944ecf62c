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
# # Environment mapping in the real graphics pipeline
#
# Ray tracing does not fit the graphics pipeline; environment mapping does, "in
# OpenGL 2.x and beyond using shaders". This notebook draws the quiz scene
# (`scenes/quiz.xml`: the framed square mirror of slide 40, notebook 4) with **real
# vertex and fragment shaders** on OpenGL (`mirrorenv.raster`, through moderngl on a
# headless EGL context: Mesa's llvmpipe on a machine without a GPU), beside the ray
# tracer:
#
# 1. the pipeline's stages and the shaders that run in them (their source, below);
# 2. per-vertex and per-fragment images of the square mirror, and the ray-traced one;
# 3. difference maps: per-fragment OpenGL against the `envmapping` integrator at the
#    same pixel centres (equal up to float rounding), per vertex against per fragment
#    (the lecture's artifact), and environment mapping against ray tracing (what the
#    map cannot hold);
# 4. frames per second of each approach on this machine.
#
# `QUALITY` sets the image size (0 for CI).

# %%
QUALITY = 0            # 0: CI (160 px); 1: 512 px
RES = [160, 512][QUALITY]
SCENE = "../scenes/quiz.xml"
EXPOSURE = 0.6         # display only

# %%
import time
import numpy as np
import matplotlib.pyplot as plt
import drjit as dr
import mitsuba as mi
import mirrorenv
from mirrorenv import raster
from mirrorenv.io.images import linear_to_srgb
from mirrorenv.rendering.tracing import trace

mirrorenv.set_variant("llvm_ad_rgb")
scene = mirrorenv.load_scene(SCENE, defines={"res": str(RES), "spp": "1"})
ctx = raster.create_context()
print("OpenGL:", raster.gl_info(ctx))

def show(a):
    return linear_to_srgb(EXPOSURE * np.clip(a, 0, None))

# %% [markdown]
# ## 1. The pipeline and its shaders
#
# OpenGL turns triangles into pixels in fixed stages; two of them run our programs:
#
# | stage | what happens | here |
# |---|---|---|
# | vertex fetch | vertex positions and normals read from buffers | the Mitsuba meshes' world-space vertices; spheres tessellated |
# | **vertex shader** | one invocation per vertex: transform to clip space, compute per-vertex outputs | `pervertex.vert` shades (computes `r`, looks `E(r)` up); `perfragment.vert` only passes position and normal on |
# | primitive assembly, clipping | vertices grouped into triangles, clipped to the view volume | |
# | **rasterization** | each triangle covers pixel centres; the vertex outputs are *interpolated* (perspective-correct) | colours (per vertex) or positions and normals (per fragment) |
# | **fragment shader** | one invocation per covered pixel | `pervertex.frag` writes the interpolated colour; `perfragment.frag` normalizes `n`, computes `r = reflect(d, n)` and looks the environment up |
# | depth test, blending | the nearest fragment wins | the background (`background.frag`) is drawn at the far plane where nothing else was |
#
# The environment is a `GL_TEXTURE_CUBE_MAP` (seamless, bilinear): the quiz's
# lat-long HDRI is converted to a cube by `mirrorenv.tools.convert` when the scene is
# uploaded. Every shader begins with `common.glsl`: the lookup in the cube frame of the
# `cubemap` emitter, `d_cube = (-x, y, z)`, and `shade()`, the material model.

# %%
print(raster.shader_source("pervertex.vert"))

# %%
print(raster.shader_source("perfragment.vert"))
print(raster.shader_source("perfragment.frag"))

# %%
src = raster.shader_source("common.glsl")
print(src[:src.index("// Fresnel")])     # the environment lookup
print(src[src.index("vec3 shade("):])    # the material model

# %% [markdown]
# ## 2. Per vertex, per fragment, ray traced
#
# The same scene, camera and environment: OpenGL's per-vertex and per-fragment
# shaders, and the `mirror` integrator (Whitted ray tracing: reflected rays are traced
# into the scene, so the red sphere A, the green cube B behind the camera and the
# floor appear in the mirror). The OpenGL images use 4x MSAA; the ray-traced one
# 16 samples per pixel.

# %%
gl = raster.Renderer(scene, msaa=4, ctx=ctx)
img_vertex = gl.render("vertex")
img_fragment = gl.render("fragment")
img_rt = mirrorenv.render(scene, spp=16, integrator=mi.load_dict({"type": "mirror"}),
                          numpy=True, progress=False)

fig, ax = plt.subplots(1, 3, figsize=(13, 4.6))
for a, img, title in zip(ax, (img_vertex, img_fragment, img_rt),
                         ("OpenGL, per vertex", "OpenGL, per fragment", "ray traced (mirror)")):
    a.imshow(show(img)); a.set_title(title); a.axis("off")
plt.tight_layout(); plt.show()

# %% [markdown]
# The per-vertex mirror is four colours blended: the environment was looked up at the
# square's four corners only, and the rasterizer interpolated colours. Per fragment
# the rasterizer interpolates the normal (and position), so every pixel gets its own
# `r`: a flat mirror shows a flat image of the courtyard, but no objects: the map
# holds only the distant surroundings.

# %% [markdown]
# ## 3. Difference maps
#
# **OpenGL against the ray tracer's environment mapping.** Camera rays through the
# pixel centres, shaded by the `envmapping` integrator (`lookup="fragment"` and
# `"vertex"`, one ray per pixel), against the OpenGL shaders without anti-aliasing,
# which also sample at pixel centres. To compare the two pipelines and not a
# resampling, both read the same cube map here: the quiz with its lat-long HDRI
# replaced by the courtyard's 96-pixel cube (`scenes/envmaps/courtyard_cross.exr`,
# the `cubemap` emitter). On the mirror the per-fragment images agree to float
# rounding; the per-vertex ones to ~0.3 %, because Mitsuba starts camera rays on the
# near plane (`near_clip`, 0.01 here) and the integrator takes each vertex's viewing
# direction from the ray's origin, a point that moves a little from pixel to pixel,
# while the vertex shader uses the eye (with `near_clip` ~ 0 they agree to 1e-6,
# `tests/test_raster.py`);
# the diffuse surfaces differ because the pipeline lights them with the
# environment's irradiance (9 spherical harmonics, no shadows) where the integrator
# samples the HDRI (Monte Carlo, shadowed); silhouettes differ by the tessellation of
# the spheres.

# %%
from pathlib import Path
xml = Path(SCENE).read_text()
start, end = xml.index('<emitter type="envmap"'), xml.index("</emitter>") + len("</emitter>")
cube_file = Path("../scenes/envmaps/courtyard_cross.exr").resolve()
xml = xml[:start] + f'<emitter type="cubemap"><string name="filename" value="{cube_file}"/></emitter>' + xml[end:]
scene_cube = mirrorenv.load_scene(xml, defines={"res": str(RES), "spp": "1"})
gl_centres = raster.Renderer(scene_cube, msaa=0, ctx=ctx)
sensor = scene_cube.sensors()[0]
jj, ii = np.mgrid[0:RES, 0:RES]
ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(((ii + 0.5) / RES).ravel(), ((jj + 0.5) / RES).ravel()),
                           mi.Point2f(0.5))
o = np.stack([np.array(ray.o[k]) for k in range(3)], 1)
d = np.stack([np.array(ray.d[k]) for k in range(3)], 1)
si = scene_cube.ray_intersect(ray)
names = [s.id() for s in scene_cube.shapes()]
mirror_shape = mi.ShapePtr(scene_cube.shapes()[names.index("mirror")])
hit_mirror = (np.array(si.is_valid()) & np.array(si.shape == mirror_shape)).reshape(RES, RES)

def rel_diff(a, b):
    return np.abs(a - b).sum(-1) / np.maximum(np.abs(b).sum(-1), 1e-3)

rows = []
for lookup in ("fragment", "vertex"):
    L, _ = trace(scene_cube, o, d, integrator="envmapping", lookup=lookup, shadows=False)
    L = L.reshape(RES, RES, 3)
    G = gl_centres.render(lookup)
    rows.append((lookup, G, L, rel_diff(G, L)))

fig, ax = plt.subplots(2, 3, figsize=(13, 8.4))
for r, (lookup, G, L, rd) in enumerate(rows):
    ax[r, 0].imshow(show(G)); ax[r, 0].set_title(f"OpenGL, per {lookup}")
    ax[r, 1].imshow(show(L)); ax[r, 1].set_title(f'envmapping, lookup="{lookup}"')
    im = ax[r, 2].imshow(np.log10(rd + 1e-7), cmap="magma", vmin=-7, vmax=0)
    ax[r, 2].set_title("log10 relative difference")
    plt.colorbar(im, ax=ax[r, 2], fraction=0.046)
    inner = hit_mirror & np.roll(hit_mirror, 1, 0) & np.roll(hit_mirror, -1, 0) \
        & np.roll(hit_mirror, 1, 1) & np.roll(hit_mirror, -1, 1)
    print(f"per {lookup}: mean relative difference on the mirror (interior, "
          f"{inner.sum()} pixels) {rd[inner].mean():.2e}, largest {rd[inner].max():.2e}")
for a in ax.ravel(): a.axis("off")
plt.tight_layout(); plt.show()

# %% [markdown]
# **Per vertex against per fragment, and environment mapping against ray tracing.**
# Left: what interpolating colours loses on the square mirror. Right: what the
# environment-at-infinity assumption loses: the objects in the mirror, shadows and
# inter-reflections.

# %%
fig, ax = plt.subplots(1, 2, figsize=(11, 4.6))
lum = lambda a: a @ np.array([0.2126, 0.7152, 0.0722])
for a, diff, title in ((ax[0], lum(img_vertex) - lum(img_fragment), "per vertex - per fragment"),
                       (ax[1], lum(img_fragment) - lum(img_rt), "OpenGL per fragment - ray traced")):
    v = np.percentile(np.abs(diff), 99.5)
    im = a.imshow(diff, cmap="RdBu_r", vmin=-v, vmax=v)
    a.set_title(f"{title} (luminance)"); a.axis("off")
    plt.colorbar(im, ax=a, fraction=0.046, label="radiance difference")
plt.tight_layout(); plt.show()

# %% [markdown]
# ## 4. Frames per second
#
# One OpenGL frame: the scene drawn and the float image read back into NumPy (the
# scene is uploaded once). One ray-traced frame: `mi.render` at one sample per pixel,
# kernels already compiled. Both run on this machine's CPU cores when there is no GPU
# (llvmpipe here; Dr.Jit's LLVM backend). `bench/bench_raster.py` measures the same
# at 512 x 512.

# %%
def rt_fps(integrator, frames=3):
    integ = mi.load_dict({"type": integrator})
    dr.eval(mi.render(scene, integrator=integ, spp=1)); dr.sync_thread()   # compile
    t0 = time.perf_counter()
    for _ in range(frames):
        dr.eval(mi.render(scene, integrator=integ, spp=1)); dr.sync_thread()
    return frames / (time.perf_counter() - t0)

fps = {"OpenGL per vertex": gl_centres.frames_per_second("vertex", frames=5),
       "OpenGL per fragment": gl_centres.frames_per_second("fragment", frames=5),
       "OpenGL per fragment, 4x MSAA": gl.frames_per_second("fragment", frames=5),
       "envmapping (1 spp)": rt_fps("envmapping"),
       "mirror, ray traced (1 spp)": rt_fps("mirror")}
for k, v in fps.items():
    print(f"{k:<30} {v:8.1f} frames/s   {1e3 / v:7.1f} ms/frame")

fig, ax = plt.subplots(figsize=(7, 3))
ax.barh(list(fps), list(fps.values()), color=["C0", "C0", "C0", "C1", "C2"])
ax.set_xlabel(f"frames per second at {RES} x {RES} (this machine)"); ax.invert_yaxis()
plt.tight_layout(); plt.show()

# %% [markdown]
# On llvmpipe the pipeline runs its shaders on the same CPU cores as the ray tracer,
# so the figures are close; per-vertex shading is cheap where there are fewer vertices
# than pixels. On a GPU the pipeline's fixed stages (rasterization, interpolation,
# depth test, texture filtering) are hardware, which is why environment mapping was
# real-time decades before ray tracing.

# %%
gl.release(); gl_centres.release(); ctx.release()
