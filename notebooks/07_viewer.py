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
# # The viewer: ray tracing beside environment mapping and OpenGL, live
#
# `mirrorenv.view(scene)` returns a widget that renders the scene as you orbit it (drag:
# orbit; shift-drag: pan; wheel: zoom). The renderer is `mirror` (Whitted's ray tracer,
# progressive: it adds one sample per pixel per frame while the camera is still),
# `envmapping` (Blinn and Newell's environment mapping, per fragment or per vertex) or
# `raster` (the same shading in real OpenGL shaders); a second renderer gives a split or
# difference view. The same renderer core serves `mirrorenv view SCENE` in the browser.
#
# Where the notebook is read without a live kernel, each widget shows a still image of
# its view instead (the widget's static fallback), and the cells below also show stills.
#
# `QUALITY` sets the image size (0 for CI).

# %%
QUALITY = 0          # 0: CI (160 x 120); 1: 320 x 240
W, H = [(160, 120), (320, 240)][QUALITY]

import mirrorenv

# %% [markdown]
# ## The quiz from another angle
#
# The environment-at-infinity quiz (slides 33-36): in the split view, the left half is
# ray traced (`mirror`), the right half environment mapped. Orbit the camera: the
# objects that the mirror reflects in the ray-traced half are missing from the
# environment-mapped half at every angle.

# %%
quiz = mirrorenv.view("quiz", width=W, height=H, renderer="mirror",
                      compare="envmapping-fragment", compare_mode="split", max_spp=16)
quiz

# %% [markdown]
# The widget can be driven from code too: turn the camera 35 degrees about the target
# and 10 degrees up, then take a still of the view once its samples are accumulated.

# %%
quiz.orbit(35, 10)
quiz.snapshot()

# %% [markdown]
# ## The square mirror, per vertex
#
# Slide 40: looking the reflection up at the vertices of the quiz's square mirror (two
# triangles) and interpolating the colours makes the reflection swim as the camera
# moves. The difference view against the per-fragment lookup shows where it is wrong.

# %%
square = mirrorenv.view("quiz", width=W, height=H, renderer="envmapping-vertex",
                        compare="envmapping-fragment", compare_mode="difference", exposure=1.0)
square.snapshot()

# %% [markdown]
# ## The sphere map's rim
#
# Slide 37: the teapot in the courtyard HDRI stored as a sphere map, drawn by OpenGL.
# Directions behind the sphere map's centre are squeezed into its rim: turn the
# environment (`rotation`) and watch the reflection of what lies behind smear.

# %%
teapot = mirrorenv.view("teapot", width=W, height=H, renderer="raster-fragment",
                        environment="courtyard", form="sphere", rotation=150)
teapot

# %%
for w in (quiz, square, teapot):
    w.close()
