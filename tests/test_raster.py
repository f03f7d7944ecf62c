"""Tests of the OpenGL pipeline (mirrorenv/raster/, ``mirrorenv raster``) on a real
OpenGL (Mesa's llvmpipe through EGL here; a GPU's driver where one exists).

The truth is the ray tracer: at pixel centres, with one camera ray per pixel, the
per-fragment shaders must give what the ``envmapping`` integrator gives with
``lookup="fragment"``, and the per-vertex shaders what it gives with
``lookup="vertex"``; the shaders' cube-map lookup must equal the ``cubemap``
emitter's ``eval``. The camera rays are generated here (``sensor.sample_ray`` at
``((i + 0.5)/W, (j + 0.5)/H)``) and shaded by :func:`mirrorenv.rendering.tracing.trace`.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO, SCENES

moderngl = pytest.importorskip("moderngl", reason="the raster extra is not installed")

CUBE = str(SCENES / "envmaps" / "courtyard_cross.exr")
TEAPOT = str(SCENES / "meshes" / "teapot.ply")


def _gl_or_skip():
    from mirrorenv.runtime.errors import MirrorenvError
    from mirrorenv.raster import create_context
    try:
        create_context().release()
    except MirrorenvError as e:  # pragma: no cover - a machine without libEGL/Mesa
        pytest.skip(str(e))


def _scene(shapes, res=(96, 72)):
    """A cube-mapped environment and ``shapes``, seen by a perspective camera."""
    import mitsuba as mi
    from mirrorenv.rendering.renderer import load_scene
    d = {"type": "scene", "integrator": {"type": "envmapping"},
         # near_clip ~ 0: Mitsuba starts camera rays on the near plane, and
         # envmapping's lookup="vertex" takes each vertex's viewing direction from the
         # ray's origin; at the default 0.01 that shifts vertex colours by ~0.3 %.
         "sensor": {"type": "perspective", "fov": 45, "near_clip": 1e-6,
                    "to_world": mi.ScalarTransform4f().look_at([1.0, 1.6, 5.5], [0, 0.8, 0],
                                                               [0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": res[0], "height": res[1],
                             "rfilter": {"type": "box"}}},
         "env": {"type": "cubemap", "filename": CUBE,
                 "to_world": mi.ScalarTransform4f().rotate([0, 1, 0], 25)}}
    d.update(shapes)
    return load_scene(d)


def _mirror_square():
    import mitsuba as mi
    # Slide 40's square mirror: two triangles, facing the camera, tilted.
    return {"type": "rectangle", "bsdf": {"type": "conductor", "material": "none"},
            "to_world": mi.ScalarTransform4f().translate([-0.9, 1.0, 0]).rotate([0, 1, 0], 20)
            .rotate([1, 0, 0], -10).scale(0.8)}


def _glass_teapot(bsdf="dielectric"):
    import mitsuba as mi
    b = {"type": "dielectric", "int_ior": 1.5} if bsdf == "dielectric" else \
        {"type": "glass", "eta": 1.5}
    return {"type": "ply", "filename": TEAPOT, "bsdf": b,
            "to_world": mi.ScalarTransform4f().translate([0.9, 0.2, 0.3]).scale(0.35)}


def _mirror_teapot():
    import mitsuba as mi
    return {"type": "ply", "filename": TEAPOT, "bsdf": {"type": "conductor", "material": "none"},
            "to_world": mi.ScalarTransform4f().translate([0.9, 0.2, 0.3]).scale(0.35)}


def _pixel_centre_rays(scene):
    """Origins, directions ``(H*W, 3)`` of the camera rays through the pixel centres
    (row-major, row 0 at the top), and each pixel's shape index (-1: background)."""
    import drjit as dr
    import mitsuba as mi
    sensor = scene.sensors()[0]
    w, h = sensor.film().size()
    j, i = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    pos = mi.Point2f(mi.Float(((i.ravel() + 0.5) / w).astype(np.float32)),
                     mi.Float(((j.ravel() + 0.5) / h).astype(np.float32)))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    ids = np.full(w * h, -1, np.int64)
    for k, shape in enumerate(scene.shapes()):
        ids[np.array(si.is_valid() & (si.shape == mi.ShapePtr(shape)), dtype=bool)] = k
    o = np.stack([np.array(ray.o[k]) for k in range(3)], 1)
    d = np.stack([np.array(ray.d[k]) for k in range(3)], 1)
    dr.eval()
    return o, d, ids.reshape(h, w)


def _silhouette(ids):
    """Pixels whose 3 x 3 neighbourhood meets more than one shape (or the background):
    there a pixel-centre ray and a tessellation may disagree on what is hit."""
    p = np.pad(ids, 1, mode="edge")
    h, w = ids.shape
    out = np.zeros_like(ids, dtype=bool)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            out |= p[dy:dy + h, dx:dx + w] != ids
    return out


def _cross_check(scene, lookup):
    """The raster image against ``envmapping`` at pixel centres: ``(mean relative
    difference over interior pixels, silhouette pixel count, object pixel count,
    per-pixel relative difference (H, W), shape ids (H, W))``."""
    from mirrorenv import raster
    from mirrorenv.rendering.tracing import trace
    o, d, ids = _pixel_centre_rays(scene)
    h, w = ids.shape
    L, _ = trace(scene, o, d, integrator="envmapping", lookup=lookup, spp=1)
    L = L.reshape(h, w, 3)
    img = raster.render(scene, lookup=lookup)
    assert img.shape == (h, w, 3) and np.all(np.isfinite(img))
    edge = _silhouette(ids)
    interior = ~edge
    # Relative difference per pixel, |a - b|_1 / |b|_1, with a floor of 1 % of the
    # image's mean so that a black pixel does not divide by zero.
    num = np.abs(img - L).sum(-1)
    den = np.maximum(np.abs(L).sum(-1), 0.01 * np.abs(L).sum(-1).mean())
    rel = num / den
    return float(rel[interior].mean()), int(edge.sum()), int((ids >= 0).sum()), rel, ids


# ----------------------------------------------------------------------------------------

def test01_context_and_shaders(variant_llvm_ad_rgb):
    """A real OpenGL context, and every shader file is package data that compiles."""
    _gl_or_skip()
    from mirrorenv import raster
    info = raster.gl_info()
    assert "OpenGL" in info
    for name in raster.SHADER_FILES:
        src = raster.shader_source(name)
        assert len(src) > 100 and "main" in src or name == "common.glsl"
    scene = _scene({"mirror": _mirror_square()}, res=(16, 12))
    with raster.Renderer(scene) as r:
        assert {lookup for lookup, _ in r.programs} == {"fragment", "vertex"}


def test02_cube_lookup_equals_cubemap_emitter(variant_llvm_ad_rgb):
    """The shader's GL_TEXTURE_CUBE_MAP lookup (seamless, bilinear, with to_world and
    the d_cube = (-x, y, z) frame) equals the cubemap emitter's eval for random
    directions: OpenGL's own table is the reference for the emitter's. Besides
    uniform directions, directions within a texel of a face edge and of a cube corner
    (in the emitter's frame), where the seamless filter takes taps from neighbouring
    faces. Tolerance 1e-5 relative to the map's largest value: float32 rounding of
    the bilinear weights (texel coordinates ~ N = 96, ~1e-7 * 96 per weight), far
    below the 1/256 of a texel step that 8-bit filtering weights would leave."""
    _gl_or_skip()
    import drjit as dr
    import mitsuba as mi
    from mirrorenv import raster
    scene = _scene({"mirror": _mirror_square()}, res=(16, 12))
    env = scene.environment()
    n = mi.traverse(env)["data"].shape[1]
    to_world = np.array(mi.traverse(env)["to_world"].matrix, np.float64).reshape(4, 4)[:3, :3]
    rng = np.random.default_rng(5)
    uniform = rng.normal(size=(20000, 3))
    # Edges and corners in the cube frame: one or two minor coordinates within a
    # texel (2/n in the face's [-1, 1] coordinates) of +-1.
    signs = rng.choice([-1.0, 1.0], size=(8000, 3))
    near = 1.0 - rng.uniform(0.0, 2.0 / n, size=(8000, 3))
    edge = signs * np.concatenate([np.stack([np.ones(4000), near[:4000, 1],
                                             rng.uniform(-1, 1, 4000)], 1),
                                   np.stack([np.ones(4000), near[4000:, 1], near[4000:, 2]], 1)])
    edge = np.take_along_axis(edge, np.argsort(rng.random((8000, 3)), axis=1), axis=1)
    d_cube = np.concatenate([uniform, edge])
    d_local = d_cube * np.array([-1.0, 1.0, 1.0])
    d = d_local @ to_world.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    with raster.Renderer(scene) as r:
        got = r.lookup(d)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = -mi.Vector3f(*[mi.Float(d[:, k].astype(np.float32)) for k in range(3)])
    value = env.eval(si)
    want = np.stack([np.array(value[k]) for k in range(3)], 1)
    err = np.abs(got - want).max(axis=1) / want.max()
    assert err[:20000].max() < 1e-5, err[:20000].max()
    assert err[20000:24000].max() < 1e-5, err[20000:24000].max()          # edges
    assert err[24000:].max() < 1e-5, err[24000:].max()                    # corners


@pytest.mark.parametrize("glass", ["dielectric", "glass"])
def test03_perfragment_matches_envmapping_fragment(variant_llvm_ad_rgb, glass):
    """Per-fragment shaders vs the envmapping integrator (lookup="fragment") at pixel
    centres: a square mirror, a glass teapot (Mitsuba's dielectric or mirrorenv's
    glass) and a mirror sphere (tessellated by the rasterizer, analytic in Mitsuba).
    The two compute the same r, t, F and lookup from positions and normals that are
    interpolated alike; the differences left are float32 rounding, the sphere's
    tessellation (normals off by ~1e-4 rad with 64 x 128 cells) and cube-corner texels:
    well under 1 % on average (the issue's tolerance)."""
    _gl_or_skip()
    shapes = {"mirror": _mirror_square(), "teapot": _glass_teapot(glass),
              "ball": {"type": "sphere", "center": [0.2, 0.45, 1.3], "radius": 0.45,
                       "bsdf": {"type": "conductor", "material": "none"}}}
    scene = _scene(shapes)
    rel, n_edge, n_obj, rel_map, ids = _cross_check(scene, "fragment")
    assert n_obj > 0.2 * ids.size                  # the objects fill a good part of the image
    assert n_edge < 0.25 * ids.size, n_edge        # silhouettes excluded, and counted
    assert rel < 0.01, rel
    # Per shape: the meshes (interpolated exactly alike) to float rounding (1e-4 leaves
    # room for a few cube-texel boundaries crossed by a rounded r; ~1e-6 is measured),
    # the tessellated sphere within the issue's 1 % (~0.5 % measured).
    names = [s.id() for s in scene.shapes()]
    interior = ~_silhouette(ids)
    for name, tol in (("mirror", 1e-4), ("teapot", 1e-4), ("ball", 0.01)):
        on = interior & (ids == names.index(name))
        assert on.sum() > 100 and rel_map[on].mean() < tol, (name, rel_map[on].mean())


def test04_pervertex_matches_envmapping_vertex(variant_llvm_ad_rgb):
    """Per-vertex shaders vs lookup="vertex": the colour computed at each vertex (its
    position, normal and direction from the eye) and interpolated across the triangle
    with perspective-correct barycentrics = the integrator's barycentric blend of the
    three vertex colours. Meshes only (the integrator's analytic sphere has no
    vertices). The square mirror's four corner colours must also differ clearly from
    the per-fragment image (the slide-40 artifact)."""
    _gl_or_skip()
    from mirrorenv import raster
    scene = _scene({"mirror": _mirror_square(), "teapot": _glass_teapot()})
    rel, n_edge, _, _, ids = _cross_check(scene, "vertex")
    assert n_edge < 0.25 * ids.size
    assert rel < 0.01, rel
    assert rel < 1e-4, rel          # in fact float rounding (~1e-6 measured)
    frag = raster.render(scene, lookup="fragment")
    vert = raster.render(scene, lookup="vertex")
    on_mirror = ~_silhouette(ids) & (ids == 0)
    assert on_mirror.sum() > 200
    diff = np.abs(frag - vert).sum(-1)[on_mirror].mean() / np.abs(frag).sum(-1)[on_mirror].mean()
    assert diff > 0.05, diff


def test05_mirror_teapot_and_lights(variant_llvm_ad_rgb):
    """A mirror mesh with vertex normals (interpolated), and Blinn-Phong: a diffuse
    floor lit by a point light brightens towards the light's foot by the inverse-square
    law (analytic, no environment: a black constant emitter)."""
    _gl_or_skip()
    import mitsuba as mi
    from mirrorenv import raster
    scene = _scene({"teapot": _mirror_teapot()})
    rel, _, _, _, _ = _cross_check(scene, "fragment")
    assert rel < 0.01, rel
    # A floor y = 0 of albedo 0.5 under a point light 1 unit above the origin, seen from
    # straight above: L = kd/pi * I cos / r^2 with cos = 1/r, r^2 = 1 + x^2.
    d = {"type": "scene",
         "sensor": {"type": "perspective", "fov": 60,
                    "to_world": mi.ScalarTransform4f().look_at([0, 3, 0], [0, 0, 0], [0, 0, -1]),
                    "film": {"type": "hdrfilm", "width": 65, "height": 65}},
         "env": {"type": "constant", "radiance": {"type": "rgb", "value": 0.0}},
         "light": {"type": "point", "position": [0, 1, 0],
                   "intensity": {"type": "rgb", "value": 10.0}},
         "floor": {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": 0.5},
                   "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(5)}}
    img = raster.render(d)
    centre = img[32, 32].mean()
    assert centre == pytest.approx(0.5 / np.pi * 10.0, rel=1e-3)
    # one pixel is 2 tan(30 deg) * 3 / 65 units wide at the floor
    x = 10 * 2 * np.tan(np.radians(30)) * 3 / 65
    r2 = 1 + x * x
    assert img[32, 42].mean() == pytest.approx(0.5 / np.pi * 10.0 / r2 / np.sqrt(r2), rel=1e-2)


def test06_spheremap_and_envmap_environments(variant_llvm_ad_rgb):
    """The background at pixel centres equals the environment the ray tracer sees:
    a sphere map (2D texture, GL_SPHERE_MAP formula), exactly up to filtering near the
    rim; a lat-long envmap converted to a cube (texel-level resampling error, a few
    per cent on a real HDRI)."""
    _gl_or_skip()
    import mitsuba as mi
    from mirrorenv import raster
    from mirrorenv.rendering.renderer import load_scene
    for env, tol in ((dict(type="spheremap", filename=str(SCENES / "envmaps" / "city_sphere.exr")), 0.01),
                     (dict(type="envmap", filename=str(REPO / "mirrorenv/data/hdri/courtyard.exr")), 0.05)):
        scene = load_scene({"type": "scene",
                            "sensor": {"type": "perspective", "fov": 70,
                                       "to_world": mi.ScalarTransform4f().look_at([0, 0, 0], [1, 0.2, -1], [0, 1, 0]),
                                       "film": {"type": "hdrfilm", "width": 48, "height": 32}},
                            "env": env})
        from mirrorenv.rendering.tracing import trace
        o, d, _ = _pixel_centre_rays(scene)
        L, _ = trace(scene, o, d, integrator="envmapping", spp=1)
        img = raster.render(scene, cube_size=512).reshape(-1, 3)
        rel = np.abs(img - L).sum() / np.abs(L).sum()
        assert rel < tol, (env["type"], rel)


def test07_cli_writes_exr_and_png(variant_llvm_ad_rgb, tmp_path):
    """``mirrorenv raster SCENE -o OUT`` with the render command's -D option: linear
    float EXR and sRGB PNG; MSAA and supersampling; one-line errors, no file."""
    _gl_or_skip()
    from mirrorenv.cli import main
    from mirrorenv.io.images import read_image
    exr = tmp_path / "quiz.exr"
    assert main(["raster", str(SCENES / "quiz.xml"), "-o", str(exr), "-D", "res=48",
                 "--msaa", "4", "-q"]) == 0
    a = read_image(str(exr))
    assert a.shape[:2] == (48, 48) and a.dtype == np.float32 and a.max() > 1.0   # HDR
    png = tmp_path / "quiz.png"
    assert main(["raster", str(SCENES / "quiz.xml"), "-o", str(png), "-D", "res=48",
                 "--supersample", "2", "--lookup", "vertex", "-q"]) == 0
    assert png.stat().st_size > 1000


def test08_cli_errors(cli, tmp_path):
    """Bad input: one line naming it, exit 1, no output file."""
    out = tmp_path / "x.png"
    r = cli("raster", str(SCENES / "quiz.xml"), "-o", str(out), "--lookup", "pixel")
    assert r.returncode != 0 and not out.exists()
    r = cli("raster", str(SCENES / "quiz.xml"), "-o", str(out), "--msaa", "3", "-D", "res=8")
    assert r.returncode == 1 and not out.exists()
    assert r.stderr.strip().count("\n") == 0 and "msaa" in r.stderr
    r = cli("raster", str(SCENES / "nope.xml"), "-o", str(out))
    assert r.returncode == 1 and "nope.xml" in r.stderr and "Traceback" not in r.stderr


def test09_no_opengl_is_one_line_with_what_to_install(cli, tmp_path):
    """Without an EGL driver (here: libglvnd pointed at no vendor file, as on a machine
    without Mesa) raster fails on one line naming what to install, leaves no file, and
    doctor still succeeds and says OpenGL is not available. Without the moderngl
    package the line names the extra."""
    import subprocess
    import sys
    out = tmp_path / "x.png"
    env = {"__EGL_VENDOR_LIBRARY_FILENAMES": str(tmp_path / "no-vendor.json")}
    r = cli("raster", str(SCENES / "quiz.xml"), "-o", str(out), env=env)
    assert r.returncode == 1 and not out.exists()
    line = r.stderr.strip()
    assert "\n" not in line and "libegl1" in line and "libgl1-mesa-dri" in line, line
    r = cli("doctor", env=env)
    assert r.returncode == 0
    assert any(l.startswith("opengl") and "not available" in l for l in r.stdout.splitlines())
    code = ("import sys; sys.modules['moderngl'] = None; from mirrorenv.cli import main; "
            f"sys.exit(main(['raster', {str(SCENES / 'quiz.xml')!r}, '-o', {str(out)!r}]))")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 1 and "mirrorenv[raster]" in r.stderr and not out.exists()


def test10_doctor_reports_the_gl_renderer(cli):
    _gl_or_skip()
    r = cli("doctor")
    assert r.returncode == 0
    gl = [l for l in r.stdout.splitlines() if l.startswith("opengl")]
    assert len(gl) == 1 and "OpenGL" in gl[0] and "not available" not in gl[0], gl


def test11_diffuse_in_constant_environment_is_albedo_times_radiance(variant_llvm_ad_rgb):
    """Lambert's law through the irradiance harmonics: a diffuse sphere in a constant
    environment L reflects exactly albedo * L (irradiance pi L, no occlusion for a
    convex object), and so does the envmapping integrator (in expectation).
    Tolerance 1e-4: float32 only (a constant has no second-order harmonics)."""
    _gl_or_skip()
    import mitsuba as mi
    from mirrorenv import raster
    d = {"type": "scene",
         "sensor": {"type": "perspective", "fov": 30,
                    "to_world": mi.ScalarTransform4f().look_at([0, 0, 5], [0, 0, 0], [0, 1, 0]),
                    "film": {"type": "hdrfilm", "width": 48, "height": 48}},
         "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.5, 1.0, 2.0]}},
         "ball": {"type": "sphere", "radius": 1.0,
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.3, 0.2]}}}}
    img = raster.render(d)
    centre = img[20:28, 20:28].reshape(-1, 3)
    assert np.allclose(centre, [0.3, 0.3, 0.4], rtol=1e-4), centre.mean(0)
    assert np.allclose(img[0, 0], [0.5, 1.0, 2.0], rtol=1e-5)      # the background


def test12_textured_albedo_is_baked_over_uv(variant_llvm_ad_rgb):
    """A checkerboard floor (a textured BSDF) is drawn with its texture: the raster
    image at pixel centres matches the envmapping integrator's albedo pattern. The
    envmapping integrator shades diffuse surfaces by Monte Carlo, so the comparison is
    of the *pattern*: the rank correlation of the two images over the floor."""
    _gl_or_skip()
    import mitsuba as mi
    from scipy.stats import spearmanr
    from mirrorenv import raster
    from mirrorenv.rendering.tracing import trace
    from mirrorenv.rendering.renderer import load_scene
    scene = load_scene({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 50,
                   "to_world": mi.ScalarTransform4f().look_at([0, 3, 3], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 48, "height": 48}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
        "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(3),
                  "bsdf": {"type": "diffuse", "reflectance": {
                      "type": "checkerboard", "color0": {"type": "rgb", "value": 0.1},
                      "color1": {"type": "rgb", "value": 0.8},
                      "to_uv": mi.ScalarTransform4f().scale([4, 4, 1])}}}})
    o, d, ids = _pixel_centre_rays(scene)
    L, _ = trace(scene, o, d, integrator="envmapping", spp=64)
    img = raster.render(scene).reshape(-1, 3)
    floor = (~_silhouette(ids)).ravel() & (ids.ravel() == 0)
    assert floor.sum() > 1000
    # unoccluded constant environment: L = albedo exactly in both (MC noise aside)
    rho = spearmanr(img[floor, 0], L[floor, 0]).correlation
    assert rho > 0.8, rho
    # and the values are the checkerboard's two albedos, except where a checker edge
    # falls within a baked texel (bilinear filtering of the 256 x 256 bake)
    v = img[floor, 0]
    exact = (np.abs(v - 0.1) < 1e-3) | (np.abs(v - 0.8) < 1e-3)
    assert exact.mean() > 0.8, exact.mean()
    assert abs(v.mean() - L[floor, 0].mean()) < 0.02 * L[floor, 0].mean()


def test13_same_scene_same_bits(variant_llvm_ad_rgb):
    """Rasterization has no randomness: two renders (two contexts) are bitwise equal."""
    _gl_or_skip()
    from mirrorenv import raster
    scene = _scene({"mirror": _mirror_square(), "teapot": _glass_teapot()}, res=(40, 30))
    a = raster.render(scene, lookup="fragment", msaa=4)
    b = raster.render(scene, lookup="fragment", msaa=4)
    assert np.array_equal(a, b)


# ----------------------------------------------------------------------------------------
# Mip-mapped environments (issue 24)
# ----------------------------------------------------------------------------------------

def _minified_ball():
    """A mirror ball minifying the cube map (a 6 x 256^2 map over ~1000 pixels), its
    interior pixels (silhouettes excluded), and the raster images without mipmaps,
    with mirrorenv's pyramid, with ``glGenerateMipmap``'s, and supersampled 8 x 8
    without (the reference: a box filter of 64 point lookups per pixel)."""
    from mirrorenv import raster
    sc = _scene({"ball": {"type": "sphere", "center": [0, 0.8, 0], "radius": 0.9,
                          "bsdf": {"type": "conductor", "material": "none"}}})
    _, _, ids = _pixel_centre_rays(sc)
    interior = (ids >= 0) & ~_silhouette(ids)
    imgs = {m: raster.render(sc, mipmaps=m) for m in ("none", "pyramid", "gl")}
    imgs["reference"] = raster.render(sc, supersample=8)
    return sc, interior, imgs


def _lum(x):
    return np.asarray(x) @ np.array([0.2126, 0.7152, 0.0722])


def test14_mipmapped_raster_pyramid_vs_gl(variant_llvm_ad_rgb):
    """``raster`` with mirrorenv's pyramid uploaded and with GL's generated one, both
    trilinear by GL's own level rule: on the minified ball their means agree with
    each other and with the 8 x 8 supersampled reference to 1 % (a box filter
    preserves the mean; without mipmaps the sparse point lookups miss it by ~4 %),
    and both have a lower RMSE against the reference than no mipmaps. The two chains
    differ only in the solid-angle weights (a few per cent per texel), so their
    RMSEs are within 10 % of each other (measured: 0.692 vs 0.689, none 0.839)."""
    _gl_or_skip()
    _, inner, imgs = _minified_ball()
    ref = _lum(imgs["reference"])[inner]
    err = {}
    for m in ("none", "pyramid", "gl"):
        x = _lum(imgs[m])[inner]
        err[m] = np.sqrt(np.mean((x - ref) ** 2)) / ref.mean()
        if m != "none":
            assert x.mean() == pytest.approx(ref.mean(), rel=0.01), m
    assert _lum(imgs["pyramid"])[inner].mean() == pytest.approx(_lum(imgs["gl"])[inner].mean(), rel=0.01)
    assert err["pyramid"] < err["none"] and err["gl"] < err["none"], err
    assert err["pyramid"] == pytest.approx(err["gl"], rel=0.1), err


def test15_perfragment_raster_vs_footprint_lookups(variant_llvm_ad_rgb):
    """Per-fragment ``raster`` with the pyramid against the ``cubemap`` emitter's
    ``eval_footprint`` at the same pixels: the reflected pixel-centre direction with
    the differentials a ray differential carries (here central differences of the
    neighbouring pixels' reflected directions, what ``envmapping`` with footprints
    will compute). Means within 1 % (both are box-filter estimates); the emitter's
    anisotropic footprint has less than half the RMSE of GL's isotropic trilinear
    against the supersampled reference (measured 0.13 vs 0.69)."""
    _gl_or_skip()
    import mitsuba as mi
    sc, inner, imgs = _minified_ball()
    o, d, ids = _pixel_centre_rays(sc)
    h, w = ids.shape
    si = sc.ray_intersect(mi.Ray3f(mi.Point3f(*o.T.astype(np.float32)),
                                   mi.Vector3f(*d.T.astype(np.float32))))
    n = np.stack([np.array(si.sh_frame.n[k]) for k in range(3)], 1)
    r = (d - 2 * (d * n).sum(1, keepdims=True) * n).reshape(h, w, 3)
    drx, dry = np.zeros_like(r), np.zeros_like(r)
    drx[:, 1:-1] = (r[:, 2:] - r[:, :-2]) / 2
    dry[1:-1] = (r[2:] - r[:-2]) / 2

    def v3(a):
        a = a.reshape(-1, 3).astype(np.float32)
        return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])
    env = sc.environment()
    f = _lum(np.array(env.eval_footprint(v3(r), v3(drx), v3(dry))).T.reshape(h, w, 3))[inner]
    gl = _lum(imgs["pyramid"])[inner]
    ref = _lum(imgs["reference"])[inner]
    assert f.mean() == pytest.approx(gl.mean(), rel=0.01)
    err_f = np.sqrt(np.mean((f - ref) ** 2))
    err_gl = np.sqrt(np.mean((gl - ref) ** 2))
    assert err_f < 0.5 * err_gl, (err_f / ref.mean(), err_gl / ref.mean())
@pytest.mark.parametrize("lookup", ["fragment", "vertex"])
def test20_dispersion_shader_matches_envmapping(variant_llvm_ad_rgb, lookup):
    """The chromatic-dispersion shader (Fernando and Kilgard 2003, ch. 7) in GLSL: a
    dense-flint (SF11) teapot, each colour channel refracted by its own index with its
    own Fresnel term, per fragment and per vertex, against envmapping's per-channel
    lookups at pixel centres. Both take each channel's index from the glass (the
    rasterizer by Snell's law on that channel's refracted sample: float32, ~1e-7);
    inside the teapot's faces the mean relative difference is float rounding (< 1e-5;
    ~3e-6 measured; the largest pixels, ~1e-4, sit on cube-texel boundaries crossed by
    a rounded direction, as for one index). The dispersive image differs from the
    d-line one (dispersion="off") by far more than that."""
    _gl_or_skip()
    import mitsuba as mi
    from mirrorenv.raster.scene import extract
    images = {}
    for disp in ("on", "off"):
        teapot = _glass_teapot("glass")
        teapot["bsdf"] = {"type": "glass", "eta": "sf11", "dispersion": disp}
        scene = _scene({"teapot": teapot})
        rel, _, _, rel_map, ids = _cross_check(scene, lookup)
        interior = ~_silhouette(ids) & (ids == 0)
        assert interior.sum() > 300
        assert rel_map[interior].mean() < 1e-5, (disp, rel_map[interior].mean())
        eta = extract(scene).meshes[0].material.eta
        want = [float(np.array(n).ravel()[0]) for n in scene.shapes()[0].bsdf().lane_indices(None)]
        assert np.allclose(eta, want, rtol=1e-6), (eta, want)
        from mirrorenv import raster
        images[disp] = raster.render(scene, lookup=lookup)
    assert np.ptp(extract(scene).meshes[0].material.eta) == 0.0           # "off": the d line
    diff = np.abs(images["on"] - images["off"]).sum(-1) / np.abs(images["off"]).sum(-1).mean()
    assert diff[interior].mean() > 1e-3, diff[interior].mean()
