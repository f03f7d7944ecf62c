"""Environment mapping in the real graphics pipeline: a Mitsuba scene drawn by OpenGL.

>>> from mirrorenv import raster
>>> image = raster.render("scenes/quiz.xml", lookup="fragment")     # (H, W, 3) linear
>>> raster.write("scenes/teapot.xml", "teapot_gl.png")

The lecture's argument (ray tracing does not fit the graphics pipeline, environment
mapping does, "in OpenGL 2.x and beyond using shaders") made concrete: the triangle
meshes, spheres (tessellated) and perspective camera of a Mitsuba scene are drawn
with vertex and fragment shaders through `moderngl`_ on a headless OpenGL context
(EGL: Mesa's llvmpipe on a machine without a GPU, the GPU's driver where there is
one). The shaders are files beside this module, written to be read:

* ``common.glsl``: the environment lookup (a ``GL_TEXTURE_CUBE_MAP``, seamless and
  bilinear, or a sphere-map 2D texture), the Fresnel formula of ``mi.fresnel``, and
  ``shade()``: mirrors ``R E(r)``, glass ``F E(r) + (1 - F) E(t)`` (GLSL
  ``reflect``/``refract``), other materials Blinn-Phong with the scene's point and
  directional lights plus the environment's irradiance (9 spherical harmonics);
* ``pervertex.vert``/``.frag``: ``lookup="vertex"``, the lecture's "solution 1": the
  vertex shader shades, the rasterizer interpolates colours;
* ``perfragment.vert``/``.frag``: ``lookup="fragment"``, "solution 2": the vertex
  shader passes positions and normals, the fragment shader shades each pixel;
* ``background.vert``/``.frag``: the environment behind everything;
* ``lookup.frag``: the lookup alone (tests compare it with the ``cubemap`` emitter).

Conventions are those of the ``envmapping`` integrator, so that at pixel centres the
per-fragment image equals ``envmapping`` with ``lookup="fragment"`` and the per-vertex
image equals ``lookup="vertex"`` (``tests/test_raster.py``): the cube frame
``d_cube = (-x, y, z)`` of the emitter-local direction, the emitter's ``to_world``
and ``scale``, the transmitted lobe weighted ``(1 - F)`` without radiance
compression. What differs from ``envmapping``: local shading (point and
directional lights evaluated analytically, the environment's irradiance from 9
spherical harmonics, no shadows, against Monte Carlo direct lighting with shadow
rays; area lights are drawn but light nothing), spheres are tessellated
(:data:`mirrorenv.raster.scene.SPHERE_RINGS`), a textured diffuse albedo is baked over
``uv`` into a 256 x 256 texture, other textured parameters take their value at
``uv = (0.5, 0.5)``; shapes other than meshes and spheres are skipped with a warning.
A scene without an environment is drawn with a black one.

.. _moderngl: https://moderngl.readthedocs.io
"""

from __future__ import annotations

from .pipeline import (GLSL_VERSION, INSTALL_HINT, LOOKUPS, MAX_FRAMEBUFFER_BYTES,
                       MAX_LIGHTS, Renderer, SHADER_FILES, create_context, gl_info,
                       render, shader_source)
