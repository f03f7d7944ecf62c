"""The Python API: render paths, XML strings, dicts and loaded scenes; write images atomically."""

import numpy as np
import pytest

from conftest import SCENES

# A constant environment seen by a camera with no shapes: every pixel is exactly the
# emitter's radiance, whatever the samples (an analytic answer, no Monte Carlo error).
CONSTANT_XML = """<scene version="3.0.0">
    <default name="res" value="8"/>
    <integrator type="path"/>
    <sensor type="perspective">
        <film type="hdrfilm"><integer name="width" value="$res"/><integer name="height" value="$res"/></film>
    </sensor>
    <emitter type="constant"><rgb name="radiance" value="0.25, 0.5, 2.0"/></emitter>
</scene>"""
RADIANCE = np.array([0.25, 0.5, 2.0], dtype=np.float32)


def test01_render_xml_string_constant_environment(variant_llvm_ad_rgb):
    import mirrorenv
    img = mirrorenv.render(CONSTANT_XML, spp=4, numpy=True)
    assert img.shape == (8, 8, 3)
    assert np.allclose(img, RADIANCE, rtol=1e-5)


def test02_returns_tensor_by_default_and_respects_defines(variant_llvm_ad_rgb):
    import mitsuba as mi
    import mirrorenv
    img = mirrorenv.render(CONSTANT_XML, spp=1, defines={"res": 5})
    assert isinstance(img, mi.TensorXf) and img.shape == (5, 5, 3)


def test03_loaded_scene_dict_and_path(variant_llvm_ad_rgb, tmp_path):
    import mitsuba as mi
    import mirrorenv
    path = tmp_path / "constant.xml"
    path.write_text(CONSTANT_XML)
    scene = mirrorenv.load_scene(path)
    assert isinstance(scene, mi.Scene)
    for s in (scene, str(path)):
        assert np.allclose(mirrorenv.render(s, spp=1, numpy=True), RADIANCE, rtol=1e-5)
    d = {"type": "scene", "integrator": {"type": "direct"},
         "sensor": {"type": "perspective", "film": {"type": "hdrfilm", "width": 4, "height": 4}},
         "env": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 2.0, 3.0]}}}
    assert np.allclose(mirrorenv.render(d, spp=1, numpy=True), [1, 2, 3], rtol=1e-5)


def test04_passes_average_to_the_same_answer(variant_llvm_ad_rgb):
    # 128 x 128 x 512 spp = 8M samples: rendered in 8 passes, which must still give the
    # exact constant (pass weights sum to one).
    import mirrorenv
    from mirrorenv.rendering.renderer import _passes
    assert _passes(512, 128 * 128, False) == 8
    assert _passes(512, 128 * 128, True) == 1
    img = mirrorenv.render(CONSTANT_XML, spp=512, defines={"res": 128}, numpy=True, progress=False)
    assert np.allclose(img, RADIANCE, rtol=1e-5)


def test05_stats_summary(variant_llvm_ad_rgb):
    import mirrorenv
    stats = []
    mirrorenv.render(SCENES / "demo.xml", spp=1, defines={"res": 8}, stats=stats)
    assert stats[0].resolution == (8, 8) and stats[0].spp == 1
    assert stats[0].summary().startswith("rendered 8x8 at 1 spp in ")


def test06_errors(variant_llvm_ad_rgb, tmp_path):
    import mirrorenv
    with pytest.raises(mirrorenv.MirrorenvError, match=r"scene '.*nope\.xml': file not found"):
        mirrorenv.render(tmp_path / "nope.xml")
    with pytest.raises(mirrorenv.MirrorenvError, match=r"unknown parameter\(s\) width"):
        mirrorenv.render(CONSTANT_XML, defines={"width": 3})
    with pytest.raises(mirrorenv.MirrorenvError, match="has no integrator"):
        mirrorenv.render(CONSTANT_XML.replace('<integrator type="path"/>', ""))


def test07_write_image_round_trip_and_atomicity(variant_llvm_ad_rgb, tmp_path):
    import mirrorenv
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 4, (6, 7, 3)).astype(np.float32)
    mirrorenv.write_image(tmp_path / "a.exr", img)
    assert np.array_equal(mirrorenv.read_image(tmp_path / "a.exr"), img)   # EXR is lossless float32
    # The temporary file's 0600 must not survive the rename: a normal new file's mode.
    import os
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a.exr").stat().st_mode & 0o777 == 0o666 & ~umask
    mirrorenv.write_image(tmp_path / "a.png", img)
    back = mirrorenv.read_image(tmp_path / "a.png")
    # 8-bit sRGB: one code value is at most ~1/255 * d(linear)/d(srgb) <= 0.013 in linear.
    assert np.allclose(back, np.clip(img, 0, 1), atol=0.013)
    # A write that fails half-way leaves neither the target nor a temporary file.
    with pytest.raises(mirrorenv.MirrorenvError, match="cannot store 5 channels"):
        mirrorenv.write_image(tmp_path / "b.png", np.zeros((2, 2, 5)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.exr", "a.png"]


def test08_load_scene_hands_bounds_to_python_environment_emitters(variant_llvm_ad_rgb):
    # Python emitters get no set_scene(): load_scene must give them the scene's bounding
    # sphere, or shadow rays towards the environment end at the 1e5 fallback radius.
    import drjit as dr
    import mitsuba as mi
    import mirrorenv
    faces = mi.TensorXf(np.ones((6, 4, 4, 3), dtype=np.float32))
    d = {"type": "scene",
         "env": {"type": "cubemap", "data": faces},
         "ball": {"type": "sphere", "center": [10, 0, 0], "radius": 1.0}}
    scene = mirrorenv.load_scene(d)
    it = dr.zeros(mi.Interaction3f)
    it.p = mi.Point3f(10, 0, 0)
    ds, _ = scene.environment().sample_direction(it, mi.Point2f(0.3, 0.6), True)
    radius = scene.bbox().bounding_sphere().radius
    # The end point lies beyond the bounding sphere, at about twice its radius (the
    # emitter uses 2 r from the reference point), not 1e5 away.
    assert radius < dr.slice(ds.dist) < 4 * radius
