"""The scenes in scenes/: every one loads and renders at a tiny size with finite,
non-negative pixels; mirrors show the environment in the reflected direction (checked
against rays traced here, independently of the integrators); the quiz's layout does
what its header says; the committed meshes match what scenes/make_meshes.py makes."""

import sys

import numpy as np
import pytest

from conftest import SCENES

import mirrorenv

ALL_SCENES = sorted(p.name for p in SCENES.glob("*.xml"))
# Tiny renders: the point is that the scene and its plugins run, not the image.
TINY = {"res": "20", "spp": "2"}
# Perfect mirrors (conductor, reflectance 1) by shape id, per scene.
MIRRORS = {
    "mirror_sphere.xml": ["mirror_sphere"],
    "quiz.xml": ["mirror"],
    "cubemap.xml": ["big_sphere", "small_sphere", "teapot"],
    "capture_ball.xml": ["mirror_ball"],
    "capture_relight.xml": ["mirror_sphere"],
}


def defines_for(name):
    xml = (SCENES / name).read_text()
    d = dict(TINY)
    if '<default name="height"' in xml:
        d["height"] = "15"
    return d


def test01_scene_list():
    # The six scenes of the lecture (capture in two steps) and the demo.
    for name in ("mirror_sphere.xml", "teapot.xml", "cubemap.xml", "quiz.xml",
                 "refraction.xml", "capture_ball.xml", "capture_relight.xml"):
        assert name in ALL_SCENES
        xml = (SCENES / name).read_text()
        assert xml.lstrip().startswith("<!--")                 # header comment
        assert '<default name="spp"' in xml and '<default name="res"' in xml


@pytest.mark.parametrize("name", ALL_SCENES)
def test02_renders(variants_all_ad_rgb, name):
    d = defines_for(name)
    img = mirrorenv.render(SCENES / name, defines=d, numpy=True, progress=False)
    assert img.shape[:2] == (int(d.get("height", d["res"])), int(d["res"]))
    assert np.all(np.isfinite(img)) and np.all(img >= 0)
    assert img.mean() > 0.01                                 # something is lit


@pytest.mark.parametrize("name", ["mirror_sphere.xml", "teapot.xml", "cubemap.xml",
                                  "quiz.xml", "refraction.xml"])
def test03_renders_with_envmapping(variant_llvm_ad_rgb, name):
    img = mirrorenv.render(SCENES / name, defines=defines_for(name), integrator="envmapping",
                           numpy=True, progress=False)
    assert np.all(np.isfinite(img)) and np.all(img >= 0)


def shape_ids(scene, si, active):
    """(N,) array of the ids of the shapes ``si`` hit ("" where none or inactive),
    from shape-pointer comparisons."""
    import drjit as dr
    import mitsuba as mi
    out = np.full(dr.width(si.t), "", dtype=object)
    hit = si.is_valid() & active
    for s in scene.shapes():
        out[np.array(hit & (si.shape == mi.ShapePtr(s)))] = s.id()
    return out


def trace_mirror_pixels(scene, mirror_ids, ss=1):
    """Trace the camera ray through every pixel centre (with ``ss`` > 1: through the
    centres of an ``ss`` times finer grid, ``(H ss, W ss)``); where it hits one of the
    mirrors, reflect it (r = d - 2 (n . d) n) and trace again. Returns a dict of
    (H, W) arrays: ``direct`` (id of the shape seen, "" for none), ``on_mirror``,
    ``escaped`` (the reflected ray leaves the scene), ``reflected`` (id of the shape
    the reflected ray hits) and (H, W, 3) ``E``, the environment's radiance from r."""
    import drjit as dr
    import mitsuba as mi
    sensor = scene.sensors()[0]
    W, H = (int(x) * ss for x in sensor.film().crop_size())
    y, x = np.mgrid[0:H, 0:W]
    pos = mi.Point2f(((x + 0.5) / W).ravel(), ((y + 0.5) / H).ravel())
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    direct = shape_ids(scene, si, True)
    on = np.isin(direct, mirror_ids)
    on_dr = mi.Bool(on)
    n = si.sh_frame.n
    r = ray.d - 2.0 * dr.dot(n, ray.d) * n
    si2 = scene.ray_intersect(si.spawn_ray(r), on_dr)
    reflected = shape_ids(scene, si2, on_dr)
    env_si = dr.zeros(mi.SurfaceInteraction3f)
    env_si.wi = -r
    env_si.t = dr.inf
    E = np.array(scene.environment().eval(env_si, on_dr)).T       # (N, 3)
    return {"direct": direct.reshape(H, W), "on_mirror": on.reshape(H, W),
            "escaped": (on & (reflected == "")).reshape(H, W),
            "reflected": reflected.reshape(H, W), "E": E.reshape(H, W, 3)}


def filtered_reference(t, ss):
    """The film's view of ``E`` on the mirror pixels where every reflected ray in the
    pixel filter's support escapes: ``(mask (H, W), E (H, W, 3))`` from a
    :func:`trace_mirror_pixels` grid ``ss`` (odd) times finer. Mitsuba's pixel is the
    filter-weighted mean of its samples; the scenes' ``gaussian`` filter has standard
    deviation 0.5 pixel and radius 2 pixels, so E is blurred with that Gaussian on the
    fine grid and read at the pixel centres (fine samples ss // 2, ss // 2 + ss, ...)."""
    from scipy.ndimage import gaussian_filter, minimum_filter
    sigma, radius = 0.5 * ss, 2 * ss
    E = np.stack([gaussian_filter(t["E"][..., c], sigma, mode="nearest",
                                  truncate=radius / sigma) for c in range(3)], -1)
    mask = minimum_filter(t["escaped"].astype(np.uint8), size=2 * radius + 1,
                          mode="constant", cval=0).astype(bool)
    c = ss // 2
    return mask[c::ss, c::ss], E[c::ss, c::ss]


def interior(mask):
    """Pixels whose 3 x 3 neighbourhood is all in ``mask`` (the pixel filter then sees
    only such pixels)."""
    m = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            m &= np.roll(np.roll(mask, dy, 0), dx, 1)
    m[[0, -1]] = False
    m[:, [0, -1]] = False
    return m


@pytest.mark.parametrize("name", sorted(MIRRORS))
@pytest.mark.parametrize("integrator", ["mirror", "envmapping"])
def test04_mirrors_show_the_environment(variants_all_ad_rgb, name, integrator):
    # Where the reflected ray escapes, both algorithms show E(r), the environment in
    # the reflected direction: a perfect mirror has reflectance 1 and nothing else
    # contributes. The reference is traced here (pixel filter included, see
    # filtered_reference), independently of the integrators.
    scene = mirrorenv.load_scene(SCENES / name, {"res": "64", "spp": "32"})
    m, E = filtered_reference(trace_mirror_pixels(scene, MIRRORS[name], ss=5), 5)
    assert m.sum() >= 15, "too few mirror pixels to compare"
    img = mirrorenv.render(scene, integrator=integrator, numpy=True, progress=False)
    lum = np.array([0.2126, 0.7152, 0.0722])
    ratio = (img[m] @ lum) / np.maximum(E[m] @ lum, 1e-6)
    # Each pixel averages 32 jittered samples of an environment that varies inside its
    # footprint (up to a few percent noise on smooth parts, more on edges and on the
    # sun): the median ratio is 1 within 5 %, and most pixels within 20 %. A mirror
    # showing the wrong direction fails the second (a reference shifted by 5 mirror
    # pixels puts only 10-30 % of them within 20 %).
    assert np.median(ratio) == pytest.approx(1.0, abs=0.05)
    assert (np.abs(ratio - 1) < 0.2).mean() > 0.75


def test05_quiz_layout(variant_llvm_ad_rgb):
    """What the quiz scene's header claims, from traced rays: directly visible A, D;
    in the mirror (ray tracing) A, B and the floor; C nowhere. Environment mapping
    shows E(r) where ray tracing shows B."""
    scene = mirrorenv.load_scene(SCENES / "quiz.xml", {"res": "96", "spp": "4"})
    t = trace_mirror_pixels(scene, ["mirror"])
    direct, in_mirror = set(t["direct"].ravel()), set(t["reflected"][t["on_mirror"]])
    assert {"A_red_sphere", "D_yellow_cube", "mirror", "mirror_frame", "floor"} <= direct
    assert "B_green_cube" not in direct and "C_blue_sphere" not in direct
    assert {"A_red_sphere", "B_green_cube", "floor"} <= in_mirror
    assert "D_yellow_cube" not in in_mirror and "C_blue_sphere" not in in_mirror
    b_pixels = interior(t["reflected"] == "B_green_cube")
    assert b_pixels.sum() >= 4
    rt = mirrorenv.render(scene, integrator="mirror", numpy=True, progress=False)
    em = mirrorenv.render(scene, integrator="envmapping", numpy=True, progress=False)
    g_rt = rt[b_pixels].mean(axis=0)
    assert g_rt[1] > 1.5 * g_rt[0] and g_rt[1] > 1.5 * g_rt[2]     # the green cube
    # Environment mapping: no cube, the environment in the reflected direction.
    assert np.allclose(em[b_pixels].mean(axis=0), t["E"][b_pixels].mean(axis=0), rtol=0.1)


def _ply_parts(path):
    """``(header, vertex floats, the rest)`` of a binary little-endian PLY whose vertex
    properties are all ``float`` (as :meth:`TriangleMesh.write_ply` writes them)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    lines = header.splitlines()
    count = int(next(l for l in lines if l.startswith("element vertex")).split()[-1])
    i = next(k for k, l in enumerate(lines) if l.startswith("element vertex"))
    props = 0
    for l in lines[i + 1:]:
        if not l.startswith("property float"):
            break
        props += 1
    vertices = np.frombuffer(data, "<f4", count * props, end).reshape(count, props)
    return header, vertices, data[end + 4 * count * props:]


def _assert_same_ply(committed, fresh, name):
    """Same header and faces, and the same vertices up to float32 rounding of the
    tessellation (NumPy versions differ in the last bit of a few products): 1e-5 of the
    model's unit size, far below a visible change."""
    h0, v0, rest0 = _ply_parts(committed)
    h1, v1, rest1 = _ply_parts(fresh)
    assert h0 == h1 and rest0 == rest1, f"{name}: rerun scenes/make_meshes.py"
    assert np.allclose(v0, v1, rtol=0, atol=1e-5), f"{name}: rerun scenes/make_meshes.py"


def test06_meshes_are_current(tmp_path):
    """scenes/meshes/ holds what scenes/make_meshes.py writes now (regenerate and
    compare the geometry), and stays small."""
    sys.path.insert(0, str(SCENES))
    try:
        import make_meshes
    finally:
        sys.path.remove(str(SCENES))
    total = 0
    for name, mesh in make_meshes.build().items():
        path = SCENES / "meshes" / name
        fresh = mesh.write_ply(tmp_path / name)
        _assert_same_ply(path, fresh, name)
        total += path.stat().st_size
    assert total < 2 * 1024 * 1024


def test07_flagship_from_the_cli(cli, tmp_path):
    """The README's first command (at a tiny size): the teapot renders from the CLI."""
    out = tmp_path / "teapot.png"
    r = cli("render", SCENES / "teapot.xml", "-o", out, "-D", "res=16", "-D", "height=12",
            "-D", "spp=2", "-q")
    assert r.returncode == 0, r.stderr
    img = mirrorenv.read_image(out)
    assert img.shape == (12, 16, 3) and img.mean() > 0.01


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.xml")) + sorted(SCENES.glob("jobs/*.xml")),
                         ids=lambda p: p.name)
def test08_scenes_are_well_formed_xml(path):
    """Every bundled scene parses with a strict XML parser, not only with Mitsuba's
    lenient one: the viewer and other tools read them with ElementTree (a ``--`` inside
    a comment, say, is not XML)."""
    import xml.etree.ElementTree as ET
    ET.parse(path)
