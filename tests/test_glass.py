"""Tests of the ``glass`` BSDF (plugins/bsdfs/glass.py): a smooth dielectric like stock
``dielectric`` whose relative IOR ``eta`` is differentiable and may be dispersive
(Cauchy, Sellmeier, named materials), in the rgb, mono and spectral variants."""

from __future__ import annotations

import numpy as np
import pytest


def _si(wi):
    import drjit as dr
    import mitsuba as mi
    wi = np.asarray(wi, dtype=np.float64)
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    si = dr.zeros(mi.SurfaceInteraction3f, len(wi))
    si.wi = mi.Vector3f(*[mi.Float(wi[:, i].astype(np.float32)) for i in range(3)])
    if mi.is_spectral:
        si.wavelengths = mi.UnpolarizedSpectrum(450.0, 520.0, 590.0, 660.0)
    return si


def _np(x, n):
    """A Dr.Jit value as numpy, broadcast to n lanes: (n,) or (3, n)."""
    a = np.array(x, dtype=np.float64)
    return np.broadcast_to(a, (a.shape[0], n) if a.ndim == 2 else (n,))


WI = [[0.3, 0.1, 1.0], [0.0, 0.2, 0.1], [-0.5, 0.1, -0.8], [0.9, 0.1, 0.01], [0.0, 0.0, 1.0],
      [0.6, 0.0, -0.3]]   # front, grazing, inside, almost tangent, normal, inside past TIR


def test01_create(variants_all):
    import mitsuba as mi
    g = mi.load_dict({"type": "glass"})
    assert "GlassBSDF" in str(g) and float(g.eta.array[0]) == 1.5
    g = mi.load_string('<bsdf version="3.0.0" type="glass"><float name="eta" value="1.33"/></bsdf>')
    assert float(g.eta.array[0]) == pytest.approx(1.33)


def test02_flags_like_stock_dielectric(variants_all):
    # Stock path decides what to do from these flags: they must be the stock ones.
    import mitsuba as mi
    g, d = mi.load_dict({"type": "glass"}), mi.load_dict({"type": "dielectric"})
    assert g.flags() == d.flags() and g.component_count() == d.component_count() == 2
    assert [g.flags(i) for i in range(2)] == [d.flags(i) for i in range(2)]


@pytest.mark.parametrize("eta", [1.5, 1.33, 0.8])
def test03_sample_equals_stock_dielectric(variants_all, eta):
    # The same model: for equal random numbers, the same direction, weight, pdf and
    # relative IOR, in both transport modes and with one lobe disabled.
    import drjit as dr
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "eta": eta})
    d = mi.load_dict({"type": "dielectric", "int_ior": eta, "ext_ior": 1.0})
    si = _si(WI)
    for mode in (mi.TransportMode.Radiance, mi.TransportMode.Importance):
        for mask in (+mi.BSDFFlags.All, +mi.BSDFFlags.DeltaReflection,
                     +mi.BSDFFlags.DeltaTransmission):
            ctx = mi.BSDFContext(mode, mask)
            for u in (0.01, 0.5, 0.97):
                bs_g, w_g = g.sample(ctx, si, u, mi.Point2f(0.5))
                bs_d, w_d = d.sample(ctx, si, u, mi.Point2f(0.5))
                n = len(WI)
                ok = _np(bs_d.pdf, n) > 0
                assert np.array_equal(_np(bs_g.pdf, n) > 0, ok)
                assert np.allclose(_np(w_g, n), _np(w_d, n), atol=2e-6)   # (3, N)
                # Directions where the weight is positive (the stock plugin returns an
                # unnormalized direction for the zero-weight refraction under TIR).
                lit = ok & (_np(w_d, n).max(axis=0) > 0)
                assert np.allclose(_np(bs_g.wo, n)[:, lit], _np(bs_d.wo, n)[:, lit], atol=2e-6)
                assert np.allclose(_np(bs_g.pdf, n), _np(bs_d.pdf, n), atol=2e-6)
                assert np.allclose(_np(bs_g.eta, n)[ok], _np(bs_d.eta, n)[ok])
                assert np.array_equal(_np(bs_g.sampled_type, n)[ok], _np(bs_d.sampled_type, n)[ok])
    assert np.all(np.array(g.eval(mi.BSDFContext(), si, si.wi)) == 0)
    assert np.all(np.array(g.pdf(mi.BSDFContext(), si, si.wi)) == 0)


def _ball_on_floor(bsdf: dict, floor_bsdf: dict, res: int, max_depth: int):
    """A ball of ``bsdf`` over a floor of ``floor_bsdf`` in a blue constant sky, seen by a
    ``res`` x ``res`` camera; stock ``path`` with ``max_depth``."""
    import mitsuba as mi
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": max_depth},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res}},
        "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.5, 1.0]}},
        "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, -1, 0])
                  .rotate([1, 0, 0], -90).scale(3), "bsdf": floor_bsdf},
        "ball": {"type": "sphere", "radius": 0.8, "bsdf": bsdf}})


def test04_path_renders_like_dielectric(variants_all):
    # Stock path with glass and with dielectric: same sampling decisions for the same
    # seed, hence the same image up to float rounding.
    import mitsuba as mi
    def render(bsdf):
        return np.array(mi.render(_ball_on_floor(bsdf, {"type": "diffuse"}, 24, 12), spp=8, seed=1))
    a = render({"type": "glass", "eta": 1.5})
    b = render({"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0})
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("eta", [0.0, -1.5, float("nan"), float("inf")])
def test05_bad_eta(variants_all, eta):
    import mitsuba as mi
    with pytest.raises(Exception, match="glass: eta must be a finite number > 0"):
        mi.load_dict({"type": "glass", "eta": eta})


def test06_bad_eta_update(variants_all):
    import mitsuba as mi
    g = mi.load_dict({"type": "glass"})
    params = mi.traverse(g)
    with pytest.raises(Exception, match="glass: eta must be a finite number > 0, got -2"):
        params["eta"] = -2.0
        params.update()


def test07_traverse(variants_all):
    import mitsuba as mi
    params = mi.traverse(mi.load_dict({"type": "glass"}))
    assert set(params.keys()) == {"eta", "specular_reflectance.value", "specular_transmittance.value"}
    # Differentiable (stock dielectric's eta is NonDifferentiable), and flagged
    # Discontinuous: eta moves refracted rays across visibility boundaries.
    assert not params.flags("eta") & int(mi.ParamFlags.NonDifferentiable)
    assert params.flags("eta") & int(mi.ParamFlags.Discontinuous)


def test08_fresnel_weight_derivative(variants_all):
    # With only the reflection lobe enabled the weight is F(cos_i, eta): its derivative
    # w.r.t. eta must match central differences of mi.fresnel (smooth away from TIR;
    # float32 with h = 1e-3: 1e-3 relative).
    import drjit as dr
    import mitsuba as mi
    si = _si(WI[:2] + [WI[4]])
    ctx = mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DeltaReflection)
    g = mi.load_dict({"type": "glass"})
    eta = mi.Float(1.5)
    dr.enable_grad(eta)
    g.eta = eta
    _, w = g.sample(ctx, si, 0.5, mi.Point2f(0.5))
    dr.forward(eta)
    ad = np.array(dr.grad(w[0]))
    cos_i = mi.Frame3f.cos_theta(si.wi)
    h = 1e-3
    fd = (np.array(mi.fresnel(cos_i, 1.5 + h)[0]) - np.array(mi.fresnel(cos_i, 1.5 - h)[0])) / (2 * h)
    assert np.allclose(ad, fd, rtol=1e-3, atol=1e-4) and np.all(ad > 0)


def test09_stochastic_choice_keeps_fresnel_derivative(variants_all):
    # Both lobes on: value F/detach(F) = 1, derivative dF/F on reflection and
    # -dF/(1-F) on transmission, so that E[d weight] = dF - dF = 0 and
    # E[d(weight * L)] = dF (L_r - L_t): the derivative of the lobe selection.
    import drjit as dr
    import mitsuba as mi
    si = _si([[0.3, 0.1, 1.0]])
    g = mi.load_dict({"type": "glass"})
    eta = mi.Float(1.5)
    dr.enable_grad(eta)
    g.eta = eta
    F, = np.array(mi.fresnel(mi.Frame3f.cos_theta(si.wi), 1.5)[0])
    out = {}
    for u in (0.0, 0.999):          # reflection, transmission
        bs, w = g.sample(mi.BSDFContext(mi.TransportMode.Importance), si, u, mi.Point2f(0.5))
        dr.forward(eta)
        out[int(np.array(bs.sampled_type)[0])] = (np.array(w[0])[0], np.array(dr.grad(w[0]))[0])
    (wr, gr), (wt, gt) = out[+mi.BSDFFlags.DeltaReflection], out[+mi.BSDFFlags.DeltaTransmission]
    assert wr == pytest.approx(1.0) and wt == pytest.approx(1.0)
    assert F * gr + (1 - F) * gt == pytest.approx(0.0, abs=1e-5) and gr > 0


def test10_optics_reflect_refract(variant_llvm_ad_rgb):
    # mirrorenv.rendering.lighting, which glass and both integrators use: Snell's law
    # sin_t = sin_i / eta on both sides of the interface, the transmitted direction on
    # the far side and coplanar with d and n, total internal reflection exactly where
    # sin_i > 1 / eta from inside, and reflect(d, n) = d - 2 (n.d) n.
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.lighting import reflect, refract
    rng = np.random.default_rng(0)
    n_np = rng.normal(size=(200, 3))
    n_np /= np.linalg.norm(n_np, axis=1, keepdims=True)
    d_np = rng.normal(size=(200, 3))
    d_np /= np.linalg.norm(d_np, axis=1, keepdims=True)
    V = lambda a: mi.Vector3f(*[mi.Float(a[:, i].astype(np.float32)) for i in range(3)])
    d, n = V(d_np), V(n_np)
    eta = 1.5
    t, F, ok = refract(d, n, eta)
    t, F, ok = np.array(t).T, np.array(F), np.array(ok)
    cos_i = -(d_np * n_np).sum(1)
    sin_i = np.sqrt(np.maximum(0, 1 - cos_i ** 2))
    rel = np.where(cos_i > 0, 1 / eta, eta)               # eta_i / eta_t along travel
    assert np.array_equal(ok, rel * sin_i < 1)
    cos_t = (t * n_np).sum(1)
    sin_t = np.sqrt(np.maximum(0, 1 - cos_t ** 2))
    assert np.allclose(sin_t[ok], (rel * sin_i)[ok], atol=1e-5)
    assert np.all(np.sign(cos_t[ok]) == -np.sign(cos_i[ok]))      # far side
    assert np.allclose(np.einsum("ij,ij->i", np.cross(d_np, n_np), t)[ok], 0, atol=1e-5)
    assert np.all(F[~ok] == 1) and np.all((F >= 0) & (F <= 1))
    r = np.array(reflect(d, n)).T
    assert np.allclose(r, d_np - 2 * (d_np * n_np).sum(1, keepdims=True) * n_np, atol=1e-6)


# ---------------------------------------------------------------------------------------
# Dispersion
# ---------------------------------------------------------------------------------------

#: Fraunhofer lines (nm): F (hydrogen), d (helium), C (hydrogen).
F_LINE, D_LINE, C_LINE = 486.1327, 587.5618, 656.2725
#: Schott N-BK7 data sheet: n_F, n_d, n_C (5 decimals).
BK7_PUBLISHED = {F_LINE: 1.52238, D_LINE: 1.51680, C_LINE: 1.51432}


def _index(g, nm):
    import mitsuba as mi
    return float(np.array(g.index(mi.Float(nm)))[0])


@pytest.mark.parametrize("name, nm, n, tol", [
    # Published indices; tolerances: the data's last decimal (BK7, silica), the
    # two-term fit of Peter 1923 to 4 decimals (diamond: n_D = 2.4175 in handbooks), and
    # water: Daimon & Masumura's 20 C fit gives 1.3334 where handbooks give 1.3330.
    ("bk7", F_LINE, 1.52238, 1e-5), ("bk7", D_LINE, 1.51680, 1e-5), ("bk7", C_LINE, 1.51432, 1e-5),
    ("fused silica", D_LINE, 1.45846, 1e-5), ("fused silica", F_LINE, 1.46313, 1e-5),
    ("diamond", 589.29, 2.4175, 3e-4), ("water", 589.29, 1.3330, 5e-4),
    ("sf11", D_LINE, 1.78472, 1e-5), ("sf11", C_LINE, 1.77596, 1e-5)])
def test11_named_materials(variants_all, name, nm, n, tol):
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "eta": name})
    assert _index(g, nm) == pytest.approx(n, abs=tol)
    assert "dispersive" in str(g)
    # Normal dispersion: the index falls with the wavelength over the visible range.
    ns = [_index(g, x) for x in np.linspace(380, 780, 9)]
    assert np.all(np.diff(ns) < 0)


def test12_cauchy_sellmeier_and_traverse(variants_all):
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "cauchy_a": 1.5046, "cauchy_b": 0.0042})
    assert _index(g, 500.0) == pytest.approx(1.5046 + 0.0042 / 0.25, abs=1e-6)
    params = mi.traverse(g)
    assert {"cauchy_a", "cauchy_b"} <= set(params.keys()) and "eta" not in params
    assert params.flags("cauchy_b") & int(mi.ParamFlags.Discontinuous)
    s = mi.load_dict({"type": "glass", "B1": 1.03961212, "B2": 0.231792344, "B3": 1.01046945,
                      "C1": 0.00600069867, "C2": 0.0200179144, "C3": 103.560653})
    assert _index(s, D_LINE) == pytest.approx(1.51680, abs=1e-5)
    params = mi.traverse(mi.load_dict({"type": "glass", "eta": "water"}))
    assert {f"{x}{i}" for i in range(1, 5) for x in "BC"} <= set(params.keys())
    # Updating a coefficient changes the index (parameters_changed validates it).
    params = mi.traverse(s)
    params["B1"] = 1.2
    params.update()
    assert _index(s, D_LINE) > 1.55


@pytest.mark.parametrize("props, message", [
    ({"eta": 1.5, "B1": 1.0, "C1": 0.01}, "give one of eta, cauchy_a/cauchy_b or B1"),
    ({"cauchy_a": 1.5}, "cauchy_a and cauchy_b must be given together"),
    ({"B1": 1.0}, "Sellmeier terms need both B1 and C1"),
    ({"B2": 1.0, "C2": 0.01}, "needs B1 and C1"),
    ({"B1": 1.0, "C1": 0.25}, r"Sellmeier term 1 has a pole at 500 nm, inside 360-830 nm"),
    ({"B1": -1.0, "C1": 0.01}, r"must give a finite index > 0 over 360-830 nm, got n = nan"),
    ({"cauchy_a": 1.5, "cauchy_b": -0.2}, "finite index > 0"),
    ({"eta": "unobtainium"}, "eta must be a number > 0, a <spectrum> or one of bk7, fused silica, diamond, water, sf11"),
    ({"cauchy_a": "x", "cauchy_b": 0.0}, "cauchy_a: must be a positive number"),
])
def test13_bad_dispersion(variant_llvm_ad_rgb, props, message):
    import mitsuba as mi
    with pytest.raises(Exception, match=message):
        mi.load_dict({"type": "glass", **props})


def test14_rgb_one_index_per_channel(cli, tmp_path):
    # RGB and mono variants: a dispersive glass refracts each channel by the index
    # averaged over that channel's response (D65 x the positive part of the sRGB
    # matching function; mirrorenv.rendering.dispersion). Truth: the same average summed
    # in float64 at every 5 nm node of the CIE tables with the published formula
    # (the kernel's 16-node quadrature in 1/lambda^2 agrees to < 3e-5 for SF11, the
    # most curved). Red bends least; dispersion="off" is the d line for every channel;
    # a bad value names the property; an RGB render says nothing about the d line.
    import mitsuba as mi
    import mirrorenv
    from mirrorenv.rendering.dispersion import channel_response
    from mirrorenv.plugins.bsdfs.glass import MATERIALS
    for variant, C in (("llvm_ad_rgb", 3), ("llvm_ad_mono", 1)):
        mirrorenv.set_variant(variant)
        nm, w = channel_response()
        assert w.shape == (C, len(nm)) and np.allclose(w.sum(axis=1), 1.0)
        for name in ("bk7", "sf11", "diamond"):
            g = mi.load_dict({"type": "glass", "eta": name})
            got = np.array([float(np.array(n).ravel()[0]) for n in g.lane_indices(None)])
            l2 = (nm * 1e-3) ** 2
            n = np.sqrt(1 + sum(b * l2 / (l2 - c) for b, c in MATERIALS[name]))
            assert np.allclose(got, w @ n, atol=3e-5), (variant, name, got, w @ n)
            if C == 3:
                assert got[0] < got[1] < got[2]
            off = mi.load_dict({"type": "glass", "eta": name, "dispersion": "off"})
            n_d = float(np.array(off.index(587.5618)).ravel()[0])
            assert all(float(np.array(x).ravel()[0]) == n_d for x in off.lane_indices(None))
        with pytest.raises(Exception, match="dispersion: must be one of .on., .off., got .maybe."):
            mi.load_dict({"type": "glass", "eta": "bk7", "dispersion": "maybe"})
    scene = """<scene version="3.0.0">
        <integrator type="path"/>
        <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
            <integer name="height" value="8"/></film>
            <transform name="to_world"><lookat origin="0,0,4" target="0,0,0" up="0,1,0"/></transform></sensor>
        <emitter type="constant"/>
        <shape type="sphere"><bsdf type="glass"><string name="eta" value="diamond"/></bsdf></shape>
    </scene>"""
    path = tmp_path / "s.xml"
    path.write_text(scene)
    out = cli("render", path, "-o", tmp_path / "a.npy", "--spp", "4")
    assert out.returncode == 0, out.stderr
    assert "d line" not in out.stdout + out.stderr


def _prism_trace(g, wavelength_nm, theta1, apex=np.radians(60.0)):
    """Trace rays through a prism of apex angle ``apex`` with the BSDF itself (spectral
    variant, every lane at ``wavelength_nm``, transmission only): apex up, the faces'
    outward normals are ``n1 = (-cos(A/2), sin(A/2), 0)`` and ``n2 = (cos(A/2),
    sin(A/2), 0)``; the ray arrives at face 1 with incidence angles ``theta1`` (radians,
    array) and leaves through face 2. Returns the deviation angles (radians) between the incident
    and the exit directions, as float64 from float32 directions."""
    import mitsuba as mi
    ctx = mi.BSDFContext(mi.TransportMode.Importance, +mi.BSDFFlags.DeltaTransmission)
    half = apex / 2
    n1 = np.array([-np.cos(half), np.sin(half), 0.0])
    n2 = np.array([np.cos(half), np.sin(half), 0.0])
    # Incident directions: at angle theta1 to -n1, turned counter-clockwise (rising
    # towards the apex side, so that the prism bends them down towards its base).
    c, s = np.cos(theta1), np.sin(theta1)
    m = -n1
    t = np.array([-m[1], m[0], 0.0])          # in-plane tangent of face 1
    d0 = c[:, None] * m + s[:, None] * t[None, :]
    dirs = [d0]
    for n in (n1, n2):
        d = dirs[-1]
        si = dr_zeros_si(len(d), wavelength_nm)
        si.sh_frame = mi.Frame3f(mi.Vector3f(*[float(x) for x in n]))
        si.wi = si.to_local(-mi.Vector3f(*[mi.Float(d[:, i].astype(np.float32)) for i in range(3)]))
        bs, w = g.sample(ctx, si, mi.Float(0.5), mi.Point2f(0.5))
        assert np.all(np.array(bs.pdf) > 0) and np.all(np.array(w).sum(axis=0) > 0)
        dirs.append(np.array(si.to_world(bs.wo), dtype=np.float64).T)
    d_in, d_out = dirs[0], dirs[-1]
    d_out = d_out / np.linalg.norm(d_out, axis=1, keepdims=True)
    return np.arccos(np.clip((d_in * d_out).sum(axis=1), -1.0, 1.0))


def dr_zeros_si(n, wavelength_nm):
    import drjit as dr
    import mitsuba as mi
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wavelengths = mi.UnpolarizedSpectrum(*[wavelength_nm] * dr.size_v(mi.UnpolarizedSpectrum))
    return si


def _spectral():
    import mirrorenv
    mirrorenv.set_variant("llvm_ad_spectral")


@pytest.fixture
def variant_llvm_ad_spectral():
    from conftest import _use_variant
    yield from _use_variant("llvm_ad_spectral")


@pytest.mark.parametrize("material", ["bk7", "diamond", "water"])
def test15_prism_deviation_is_snell_by_hand(variant_llvm_ad_spectral, material):
    # Deviation through a 60 degree prism per wavelength, from the BSDF's sampled
    # directions, against Snell's law by hand in float64:
    #   sin t2 = sin t1 / n, t3 = A - t2, sin t4 = n sin t3, delta = t1 + t4 - A,
    # with n from the same published formula evaluated in float64. Float32 directions
    # carry ~1e-7 rad; 1e-4 rad is the issue's bound (the largest error seen is 1e-6).
    import mitsuba as mi
    import mirrorenv.rendering.registry as reg
    g = mi.load_dict({"type": "glass", "eta": material})
    mod = reg.plugin_module("bsdfs", "glass")
    A = np.radians(60.0)
    for nm in (400.0, F_LINE, D_LINE, C_LINE, 700.0):
        lam2 = (nm * 1e-3) ** 2
        n = np.sqrt(1 + sum(b * lam2 / (lam2 - c) for b, c in mod.MATERIALS[material]))
        # Incidence angles that leave the prism (no total internal reflection at face 2).
        t1_min = np.arcsin(min(1.0, n * np.sin(A - np.arcsin(1 / n)))) + 1e-3 if n * np.sin(A - np.arcsin(1 / n)) < 1 else None
        if t1_min is None:                  # diamond: n > 2 refracts only for A < 2 asin(1/n)
            with pytest.raises(AssertionError):
                _prism_trace(g, nm, np.radians(np.array([80.0])))
            continue
        t1 = np.linspace(t1_min, np.radians(89.0), 64)
        t2 = np.arcsin(np.sin(t1) / n)
        t4 = np.arcsin(np.clip(n * np.sin(A - t2), -1, 1))
        expected = t1 + t4 - A
        got = _prism_trace(g, nm, t1)
        assert np.abs(got - expected).max() < 1e-4, (nm, np.abs(got - expected).max())


def test16_bk7_minimum_deviation(variant_llvm_ad_spectral):
    # Minimum deviation of a 60 degree N-BK7 prism at the F, d and C lines: found by
    # scanning the incidence angle through the BSDF, against
    # D_min = 2 asin(n sin(A/2)) - A with Schott's published n_F, n_d, n_C
    # (39.138, 38.647 and 38.429 degrees; that the glass's own formula reproduces n is
    # test11). Tolerance: the published indices' 5th decimal moves D_min by
    # 5e-6 dD/dn = 5e-6 * 2 sin(A/2) / cos(t1) ~ 8e-6 rad; the scan (step 2e-4 rad, a
    # parabola through the three lowest points) and float32 add < 1e-5 rad: 3e-5 rad.
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "eta": "bk7"})
    A = np.radians(60.0)
    minima = {}
    for nm, n in BK7_PUBLISHED.items():
        expected = 2 * np.arcsin(n * np.sin(A / 2)) - A
        t_sym = np.arcsin(n * np.sin(A / 2))          # symmetric passage
        t1 = t_sym + np.linspace(-0.02, 0.02, 201)
        dev = _prism_trace(g, nm, t1)
        i = int(np.argmin(dev))
        a, b, c = np.polyfit(t1[i - 3:i + 4] - t1[i], dev[i - 3:i + 4], 2)
        d_min = c - b * b / (4 * a)
        assert d_min == pytest.approx(expected, abs=3e-5), (nm, np.degrees(d_min), np.degrees(expected))
        minima[nm] = d_min
    assert minima[F_LINE] > minima[D_LINE] > minima[C_LINE]      # blue bends most
    assert np.degrees(minima[D_LINE]) == pytest.approx(38.65, abs=0.01)


def test17_hero_wavelength_weights(variant_llvm_ad_spectral):
    # One dispersive interface, four distinct wavelengths, sample1 on a fine stratified
    # grid (so the averages below are quadratures, exact to ~1/M): reflection keeps
    # every lane with weight F_k / mean(F); transmission keeps exactly one lane j with
    # weight N (= 4) and the direction refracted by n(lambda_j). Each lane's average
    # weight is then its own F_k (reflection) and 1 - F_k (transmission).
    import drjit as dr
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "eta": "diamond"})
    M = 1 << 16
    lam = [420.0, 500.0, 580.0, 680.0]
    wi = np.array([0.6, 0.0, 0.8])
    si = dr.zeros(mi.SurfaceInteraction3f, M)
    si.wavelengths = mi.UnpolarizedSpectrum(*lam)
    si.wi = mi.Vector3f(*[float(x) for x in wi])
    u = mi.Float((np.arange(M) + 0.5) / M)
    # (Importance transport: no radiance compression 1/n^2 in the weights.)
    bs, w = g.sample(mi.BSDFContext(mi.TransportMode.Importance), si, u, mi.Point2f(0.5))
    w = np.array(w)                                      # (4, M)
    refl = np.array(bs.sampled_type) == +mi.BSDFFlags.DeltaReflection
    wo = np.array(bs.wo).T
    n = np.array([_index(g, x) for x in lam])
    F = np.array([float(np.array(mi.fresnel(mi.Float(0.8), mi.Float(float(x)))[0])[0]) for x in n])
    assert np.allclose(w[:, refl], (F / F.mean())[:, None], rtol=1e-5)
    assert np.allclose(w[:, refl].sum(axis=1) / M, F, atol=1e-4)
    trans = ~refl
    assert np.all((w[:, trans] > 0).sum(axis=0) == 1)               # one lane survives
    assert np.allclose(w[:, trans].max(axis=0), 4.0, rtol=1e-5)
    assert np.allclose(w[:, trans].sum(axis=1) / M, 1 - F, atol=1e-4)
    lane = np.argmax(w[:, trans], axis=0)
    sin_t = np.hypot(wo[trans, 0], wo[trans, 1])
    assert np.allclose(sin_t, 0.6 / n[lane], atol=1e-6)              # Snell per lane
    assert np.allclose(np.array(bs.eta)[trans], n[lane], rtol=1e-6)
    # A transmission-only context: lane j with probability T_j / sum T, weight sum T.
    ctx = mi.BSDFContext(mi.TransportMode.Importance, +mi.BSDFFlags.DeltaTransmission)
    bs, w = g.sample(ctx, si, u, mi.Point2f(0.5))
    w = np.array(w)
    assert np.allclose(w.sum(axis=1) / M, 1 - F, atol=1e-4)
    assert np.all(np.array(bs.sampled_type) == +mi.BSDFFlags.DeltaTransmission)


def test18_white_furnace_spectral(variant_llvm_ad_spectral):
    # A closed dispersive object in a uniform white environment looks exactly like
    # the environment, at every wavelength (radiance is conserved along delta paths,
    # compression included): the image of a diamond sphere under stock path is 1. The
    # lane termination adds variance (weight 16 on a quarter of the two-crossing
    # paths); the tolerance is 5 standard errors of the mean over the sphere's pixels,
    # estimated from the pixels themselves, plus the RGB -> spectrum -> RGB round trip
    # of the white constant (measured 3e-4 with eta = 1.5).
    import mitsuba as mi
    def render(eta):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 64, "rr_depth": 1000},
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 24, "height": 24,
                                "rfilter": {"type": "box"}}},
            "env": {"type": "constant"},
            "ball": {"type": "sphere", "radius": 0.8, "bsdf": {"type": "glass", "eta": eta}}})
        return np.array(mi.render(scene, spp=1024, seed=3))[6:18, 6:18].reshape(-1, 3)
    for eta in ("diamond", "bk7"):
        px = render(eta)
        err = px.std(axis=0) / np.sqrt(len(px))
        assert np.all(np.abs(px.mean(axis=0) - 1.0) < 5 * err + 1e-3), (eta, px.mean(axis=0), err)
        assert px.std(axis=0).min() > 0.01          # the lanes really are terminated


def test19_gradients_of_the_coefficients(variants_all):
    # d(refracted direction)/d(coefficient) and d(Fresnel weight)/d(coefficient): AD
    # (forward) against central differences in float32 (h = 1e-3 relative: rounding
    # ~1e-7 / 1e-3 = 1e-4 of the derivative, curvature h^2 ~ 1e-6: 1e-3 relative).
    # Spectral variants differentiate each lane's own index, rgb/mono the d line's.
    import drjit as dr
    import mitsuba as mi
    wi = [[0.5, 0.1, 0.86]]
    tctx = mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DeltaTransmission)
    rctx = mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DeltaReflection)
    for props, key in (({"eta": "bk7"}, "B1"), ({"eta": "bk7"}, "C2"),
                       ({"cauchy_a": 1.5, "cauchy_b": 0.01}, "cauchy_b"),
                       ({"cauchy_a": 1.5, "cauchy_b": 0.01}, "cauchy_a")):
        g = mi.load_dict({"type": "glass", **props})
        params = mi.traverse(g)
        x0 = float(np.array(params[key])[0])
        def outputs(x, grad=False):
            v = mi.Float(x)
            if grad:
                dr.enable_grad(v)
            params[key] = v
            params.update()
            si = _si(wi)
            bs, _ = g.sample(tctx, si, mi.Float(0.1), mi.Point2f(0.5))
            _, wr = g.sample(rctx, si, mi.Float(0.1), mi.Point2f(0.5))
            return v, [bs.wo.x, wr[0]]
        v, outs = outputs(x0, grad=True)
        dr.forward(v)
        ad = [float(np.array(dr.grad(o))[0]) for o in outs]
        h = 1e-3 * abs(x0)
        plus = [float(np.array(o)[0]) for o in outputs(x0 + h)[1]]
        minus = [float(np.array(o)[0]) for o in outputs(x0 - h)[1]]
        fd = [(p - m) / (2 * h) for p, m in zip(plus, minus)]
        for a, f in zip(ad, fd):
            assert a == pytest.approx(f, rel=2e-2, abs=1e-6), (props, key, ad, fd)
        assert abs(ad[0]) > 0


def test20_spectral_matches_rgb_without_dispersion(tmp_path):
    # A non-dispersive glass sphere in a real HDRI under stock path and stock envmap:
    # llvm_ad_spectral and llvm_ad_rgb estimate the same image. Compared on 4x4-pixel
    # blocks: the difference must be within 5 standard errors of the two estimates
    # (from 8 independent renders each) plus the RGB -> spectrum -> RGB round trip of
    # the environment's texels (Jakob & Hanika 2019 upsampling; measured <= 0.3% on the
    # image mean here): 1% of the block value.
    import subprocess, sys
    code = r'''
import sys, numpy as np, mirrorenv, mitsuba as mi
mirrorenv.set_variant(sys.argv[1])
scene = mi.load_dict({
    "type": "scene", "integrator": {"type": "path", "max_depth": 12},
    "sensor": {"type": "perspective", "fov": 30,
               "to_world": mi.ScalarTransform4f().look_at([0, 1, 4], [0, 0, 0], [0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 32, "height": 32, "rfilter": {"type": "box"}}},
    "env": {"type": "envmap", "filename": sys.argv[2]},
    "ball": {"type": "sphere", "radius": 1.2, "bsdf": {"type": "glass", "eta": 1.5}}})
imgs = np.stack([np.array(mi.render(scene, spp=64, seed=s)) for s in range(8)])
np.save(sys.argv[3], imgs)
'''
    from conftest import DATA, REPO
    blocks = {}
    for v in ("llvm_ad_rgb", "llvm_ad_spectral"):
        out = tmp_path / f"{v}.npy"
        r = subprocess.run([sys.executable, "-c", code, v, str(DATA / "hdri" / "sunset.exr"), str(out)],
                           cwd=REPO, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        imgs = np.load(out).reshape(8, 8, 4, 8, 4, 3).mean(axis=(2, 4))      # (seeds, 8, 8, 3)
        blocks[v] = (imgs.mean(axis=0), imgs.std(axis=0, ddof=1) / np.sqrt(8))
    (a, ea), (b, eb) = blocks["llvm_ad_rgb"], blocks["llvm_ad_spectral"]
    tol = 5 * np.hypot(ea, eb) + 0.01 * a
    assert np.all(np.abs(a - b) <= tol), np.abs(a - b).max()
    assert abs(b.mean() / a.mean() - 1) < 0.01


def test21_prism_scene_shows_a_spectrum(cli, tmp_path):
    # The issue's command (at a smaller size): `mirrorenv render scenes/prism.xml -o
    # prism.png -m llvm_ad_spectral` writes a picture whose beam on the screen is a
    # spectrum: along the dispersion direction the hue runs from red (least bent) to
    # violet; the RGB render refracts each channel by its own index, so its red and
    # blue bands are apart too (red above), and with dispersion=off it is a white slit.
    # Measured on the linear .exr: the beam's pixels are those far above the lamp-lit
    # screen; their red and blue centroids must be separated along the band by more
    # than a pixel (the spectrum is ~20 pixels long at this size, the slit ~3 wide).
    import colorsys
    from mirrorenv.io.images import read_image
    from conftest import SCENES
    centroids = {}
    for variant, disp in (("llvm_ad_spectral", "on"), ("llvm_ad_rgb", "on"), ("llvm_ad_rgb", "off")):
        out = tmp_path / f"{variant}_{disp}.exr"
        r = cli("render", SCENES / "prism.xml", "-o", out, "-m", variant, "-D", "res=96",
                "-D", "spp=64", "-D", f"dispersion={disp}", "-q")
        assert r.returncode == 0, r.stderr
        img = np.asarray(read_image(out))[..., :3].astype(np.float64)
        lum = img.mean(axis=2)
        beam = lum > 20 * np.median(lum[lum > 0])
        assert beam.sum() > 10, variant
        ys, xs = np.nonzero(beam)
        px = np.maximum(img[beam], 0.0)       # (spectral colours lie outside sRGB: < 0)
        red = px[:, 0] / px.sum(axis=1)
        blue = px[:, 2] / px.sum(axis=1)
        pos = np.stack([ys, xs], 1).astype(float)
        centroids[variant, disp] = (np.average(pos, axis=0, weights=red ** 4),
                              np.average(pos, axis=0, weights=blue ** 4),
                              np.percentile([colorsys.rgb_to_hsv(*(p / p.max()))[1] for p in px], 90))
    r_c, b_c, sat = centroids["llvm_ad_spectral", "on"]
    assert np.linalg.norm(r_c - b_c) > 5 and sat > 0.8         # saturated colours, apart
    assert r_c[0] < b_c[0]                                     # red above violet
    r_c, b_c, sat = centroids["llvm_ad_rgb", "on"]
    assert np.linalg.norm(r_c - b_c) > 5 and r_c[0] < b_c[0]   # the channels apart
    r_c, b_c, sat = centroids["llvm_ad_rgb", "off"]
    assert sat < 0.1                                           # a white slit


@pytest.fixture(params=["scalar_rgb", "scalar_spectral"])
def variant_scalar(request):
    from conftest import _use_variant
    yield from _use_variant(request.param)


def test22_scalar_variants_render_like_dielectric(variant_scalar):
    # The BSDFs also serve the scalar variants (Mitsuba calls the Python plugin per
    # ray): glass under stock path equals stock dielectric for the same seed, and a
    # dispersive glass renders (one wavelength per refraction in scalar_spectral).
    import mitsuba as mi
    def render(bsdf):
        return np.array(mi.render(_ball_on_floor(bsdf, {"type": "blinnphong"}, 8, 8), spp=4, seed=1))
    a = render({"type": "glass", "eta": 1.5})
    b = render({"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0})
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5)
    c = render({"type": "glass", "eta": "bk7"})
    assert np.all(np.isfinite(c)) and c.mean() > 0.05


def test23_tabulated_spectrum(variants_all):
    # <spectrum name="eta" value="nm:n, ..."/>: linear between the nodes, constant
    # beyond; its values are the traverse key eta (differentiable: d n / d node value
    # is the interpolation weight); a uniform <spectrum> is a constant eta; in spectral
    # variants each lane refracts by its own index.
    import drjit as dr
    import mitsuba as mi
    xml = ('<bsdf version="3.0.0" type="glass"><spectrum name="eta" '
           'value="400:1.53, 500:1.52, 700:1.51"/></bsdf>')
    g = mi.load_string(xml)
    got = [_index(g, x) for x in (350.0, 400.0, 450.0, 600.0, 700.0, 800.0)]
    assert np.allclose(got, [1.53, 1.53, 1.525, 1.515, 1.51, 1.51], atol=1e-6)
    params = mi.traverse(g)
    assert params.flags("eta") & int(mi.ParamFlags.Discontinuous)
    v = mi.Float([1.53, 1.52, 1.51])
    dr.enable_grad(v)
    params["eta"] = v
    params.update()
    n = g.index(mi.Float(450.0))
    dr.backward(n)
    assert np.allclose(np.array(dr.grad(v)), [0.5, 0.5, 0.0], atol=1e-6)
    u = mi.load_string('<bsdf version="3.0.0" type="glass"><spectrum name="eta" value="1.33"/></bsdf>')
    assert "dispersive" not in str(u) and _index(u, 500.0) == pytest.approx(1.33)
    with pytest.raises(Exception, match="the eta spectrum must be finite and > 0, got -1 at 500 nm"):
        mi.load_string(xml.replace("500:1.52", "500:-1"))
    if mi.is_spectral:
        si = _si([[0.6, 0.0, 0.8]] * 4096)
        ctx = mi.BSDFContext(mi.TransportMode.Importance, +mi.BSDFFlags.DeltaTransmission)
        bs, w = g.sample(ctx, si, mi.Float(np.linspace(0, 1, 4096, endpoint=False)), mi.Point2f(0.5))
        eta = np.unique(np.round(np.array(bs.eta), 6))
        assert len(eta) == 4         # the four lanes' indices at 450, 520, 590, 660 nm


@pytest.fixture(params=["llvm_ad_spectral_polarized", "llvm_ad_mono_polarized"])
def variant_polarized(request):
    from conftest import _use_variant
    yield from _use_variant(request.param)


def test24_polarized_mueller_weights_equal_stock_dielectric(variant_polarized):
    # Polarized variants: the sample weight is a Mueller matrix. For the same random
    # numbers every one of its 16 entries equals stock dielectric's (both transport
    # modes, one and two lobes), and stock path renders glass + blinnphong(ks = 0)
    # exactly like dielectric + diffuse; a dispersive glass renders.
    import drjit as dr
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "eta": 1.5})
    d = mi.load_dict({"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0})
    si = _si(WI)
    for mode in (mi.TransportMode.Radiance, mi.TransportMode.Importance):
        for mask in (+mi.BSDFFlags.All, +mi.BSDFFlags.DeltaReflection,
                     +mi.BSDFFlags.DeltaTransmission):
            ctx = mi.BSDFContext(mode, mask)
            for u in (0.01, 0.5, 0.97):
                (bs_g, w_g), (bs_d, w_d) = (b.sample(ctx, si, u, mi.Point2f(0.5)) for b in (g, d))
                for r in range(4):
                    for c in range(4):
                        assert np.allclose(np.array(w_g[r][c]), np.array(w_d[r][c]), atol=1e-6)
    def render(floor, ball):
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 8},
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": mi.ScalarTransform4f().look_at([0, 1, 4], [0, 0, 0], [0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 16, "height": 16}},
            "env": {"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.5, 1.0]}},
            "lamp": {"type": "point", "position": [1.5, 2.5, 1.0]},
            "floor": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, -1, 0])
                      .rotate([1, 0, 0], -90).scale(3), "bsdf": floor},
            "ball": {"type": "sphere", "radius": 0.8, "bsdf": ball}})
        return np.array(mi.render(scene, spp=8, seed=1))
    kd = {"type": "rgb", "value": [0.6, 0.3, 0.15]}
    a = render({"type": "blinnphong", "kd": kd, "ks": 0.0}, {"type": "glass", "eta": 1.5})
    b = render({"type": "diffuse", "reflectance": kd},
               {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0})
    assert a.mean() > 0.05 and np.allclose(a, b, rtol=1e-4, atol=1e-5)
    c = render({"type": "blinnphong", "kd": 0.3, "ks": 0.5}, {"type": "glass", "eta": "bk7"})
    assert np.all(np.isfinite(c)) and c.mean() > 0.05


# ---------------------------------------------------------------------------------------
# Derivatives with respect to eta (issue 23): every factor that depends on the IOR, each
# against an implementation written here in numpy (float64), not mirrorenv's own
# refract/fresnel, so that a bug shared by the plugin and its helpers still shows.
# ---------------------------------------------------------------------------------------

def _fresnel_np(cos_i, eta):
    """Unpolarized Fresnel reflectance of a dielectric (Hecht, Optics, eq. 4.42-4.43) and
    the transmitted cosine; ``cos_i < 0``: from inside (relative index 1 / eta)."""
    cos_i = np.asarray(cos_i, np.float64)
    e = np.where(cos_i >= 0, eta, 1.0 / eta)
    c = np.abs(cos_i)
    sin2_t = (1.0 - c * c) / (e * e)
    tir = sin2_t >= 1.0
    cos_t = np.sqrt(np.maximum(1.0 - sin2_t, 0.0))
    rs = (c - e * cos_t) / (c + e * cos_t)
    rp = (e * c - cos_t) / (e * c + cos_t)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp)), cos_t, e


def _refract_np(wi, eta):
    """Snell's law in the local frame (normal +z): the transmitted direction of the
    incident ``-wi`` (``(n, 3)``), ``t = -wi / e + (cos_i / e - cos_t) n sign(cos_i)``."""
    F, cos_t, e = _fresnel_np(wi[:, 2], eta)
    s = np.sign(wi[:, 2])
    t = -wi / e[:, None]
    t[:, 2] = -s * cos_t
    return t, F, e


WI_T = np.array([[0.3, 0.1, 1.0], [0.8, -0.2, 0.5], [-0.4, 0.3, 0.6], [0.2, 0.1, -0.9],
                 [0.05, 0.0, 1.0]])                 # outside (4 angles) and inside, no TIR
WI_T = WI_T / np.linalg.norm(WI_T, axis=1, keepdims=True)


def _eta_forward(g, wi, ctx, u, eta):
    """Forward-mode derivatives d/deta of the sample weight (first channel) and of the
    sampled direction of ``g.sample`` at ``eta``: ``(bs, weight, d weight, d wo)``."""
    import drjit as dr
    import mitsuba as mi
    e = mi.Float(eta)
    dr.enable_grad(e)
    g.eta = e
    g.parameters_changed(["eta"])
    bs, w = g.sample(ctx, _si(wi), mi.Float(u), mi.Point2f(0.5))
    dr.forward(e, flags=dr.ADFlag.ClearEdges)
    dw = np.array(dr.grad(w)[0], np.float64)
    dwo = np.array(dr.grad(bs.wo), np.float64).T
    return bs, np.array(w[0], np.float64), dw, dwo


@pytest.mark.parametrize("eta", [1.33, 1.5, 2.4])
def test25_transmission_weight_and_direction_derivatives(variant_llvm_ad_rgb, eta):
    # The transmitted sample of a radiance-transport context: weight (1 - F) / e^2 with a
    # transmission-only context, (1 - F) / detach(1 - F) / e^2 with both lobes (e the
    # relative index along the ray, eta outside, 1 / eta inside), and the direction of
    # Snell's law. Each derivative against central differences of the numpy formulas at
    # h = 1e-4 (truncation ~h^2 ~ 1e-8; float32 rounding of the plugin ~1e-6 relative).
    # Detaching the 1 / e^2 factor changes d weight by 2 / e (> 40%), a refracted
    # direction whose derivative is 5% off changes d wo by 5%: both far beyond 1e-3.
    import mitsuba as mi
    g = mi.load_dict({"type": "glass", "eta": eta})
    h = 1e-4
    t_p, F_p, e_p = _refract_np(WI_T, eta + h)
    t_m, F_m, e_m = _refract_np(WI_T, eta - h)
    t0, F0, e0 = _refract_np(WI_T, eta)
    d_wo = (t_p - t_m) / (2 * h)
    only_t = mi.BSDFContext(mi.TransportMode.Radiance, +mi.BSDFFlags.DeltaTransmission)
    bs, w, dw, dwo = _eta_forward(g, WI_T, only_t, 0.5, eta)
    assert np.allclose(np.array(bs.wo, np.float64).T, t0, atol=1e-5)
    assert np.allclose(w, (1 - F0) / e0 ** 2, rtol=1e-5)
    fd = ((1 - F_p) / e_p ** 2 - (1 - F_m) / e_m ** 2) / (2 * h)
    assert np.allclose(dw, fd, rtol=1e-3, atol=1e-5), (dw, fd)
    assert np.allclose(dwo, d_wo, rtol=1e-3, atol=1e-5), (dwo, d_wo)
    # Both lobes, u above F: the transmitted lane; its value is 1 / e^2, its derivative
    # that of (1 - F) / (1 - F0) / e^2 (the detached-sampling estimator of d(1 - F)).
    both = mi.BSDFContext(mi.TransportMode.Radiance)
    bs, w, dw, dwo = _eta_forward(g, WI_T, both, 0.999, eta)
    assert np.all(np.array(bs.sampled_type) == +mi.BSDFFlags.DeltaTransmission)
    assert np.allclose(w, 1 / e0 ** 2, rtol=1e-5)
    fd = ((1 - F_p) / (1 - F0) / e_p ** 2 - (1 - F_m) / (1 - F0) / e_m ** 2) / (2 * h)
    assert np.allclose(dw, fd, rtol=1e-3, atol=1e-5), (dw, fd)
    assert np.allclose(dwo, d_wo, rtol=1e-3, atol=1e-5)
    # Importance transport: no compression, the weight is (1 - F) / (1 - F0).
    imp = mi.BSDFContext(mi.TransportMode.Importance)
    _, w, dw, _ = _eta_forward(g, WI_T, imp, 0.999, eta)
    fd = ((1 - F_p) - (1 - F_m)) / (1 - F0) / (2 * h)
    assert np.allclose(w, 1.0, rtol=1e-5) and np.allclose(dw, fd, rtol=1e-3, atol=1e-5)


def _pane_env():
    """A lat-long map (64 x 128) of a smooth function that varies fast with the
    azimuth (so the refracted direction's derivative carries a good share of d/deta)."""
    import mitsuba as mi
    v, u = np.meshgrid((np.arange(64) + 0.5) / 64, (np.arange(128) + 0.5) / 128, indexing="ij")
    img = np.stack([1.0 + 0.7 * np.sin(4 * np.pi * u + 1.0) * np.sin(np.pi * v),
                    1.0 + 0.5 * np.cos(6 * np.pi * u),
                    0.8 + 0.4 * np.cos(2 * np.pi * v + 4 * np.pi * u)], -1).astype(np.float32)
    return {"type": "envmap", "bitmap": mi.Bitmap(img)}


def _pane_rays(n=40):
    """Rays from z = 2 onto the open pane z = 0 (normal +z), incidence 45..80 degrees
    (towards grazing, where F and its derivative grow)."""
    a = np.radians(np.linspace(45, 80, n))
    d = np.stack([np.sin(a), np.full(n, 0.15), -np.cos(a)], 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.stack([-2 * d[:, 0] / -d[:, 2], np.linspace(-0.5, 0.5, n), np.full(n, 2.0)], 1)
    return o, d


def _pane_expectation(env, d, eta):
    """Radiance of the rays ``d`` after the pane, by hand: F E(r) + (1 - F) E(t) / eta^2
    (the ray ends inside the glass: the compression does not cancel), plus the three
    parts of its derivative for a step ``h`` (Fresnel, 1/eta^2 factor, direction)."""
    import drjit as dr
    import mitsuba as mi

    def E(w):
        si = dr.zeros(mi.SurfaceInteraction3f, len(w))
        si.wi = -mi.Vector3f(*[mi.Float(w[:, i].astype(np.float32)) for i in range(3)])
        return np.array(env.eval(si), np.float64).T.sum(1)       # summed over RGB

    wi = -d                                                       # local = world here
    r = d * np.array([1, 1, -1])
    t, F, e = _refract_np(wi, eta)
    return F * E(r) + (1 - F) * E(t) / eta ** 2, E, r


@pytest.mark.parametrize("eta", [1.3, 1.5, 1.9])
@pytest.mark.parametrize("split_depth", [0, 1, 3])
def test26_grad_eta_open_pane(variant_llvm_ad_rgb, eta, split_depth):
    # An open glass pane: a camera ray that enters it stays in the glass, so F, the
    # refracted direction and the 1/eta^2 radiance factor all enter d/deta (in a closed
    # sphere the factor cancels and F carries ~94%). Reference: central differences
    # (h = 1e-3) of the expectation written by hand above (float64 but for the envmap's
    # float32 lookups: rounding ~1e-7 / 2h = 5e-5; the refracted rays move by ~5e-4 rad,
    # 1/100 of a texel, so few straddle a bilinear cell edge). The test first checks
    # that each part carries at least 10% of the derivative on average over the rays.
    # mirror's forward-mode derivative per ray: with split_depth >= 1 both lobes are
    # followed (deterministic), compared ray by ray to 0.2% + 1e-3 (but the <= 3 rays at
    # a cell edge, found by FD at h/4); with split_depth 0
    # the Fresnel choice is sampled (weights F / detach(F)), 4096 samples per ray and
    # two seeds: every ray within 5 standard errors (estimated from the samples) and
    # the normalized squared error sum(z^2) / n below 2 (1 expected; a direction
    # derivative 5% off gives ~5, a detached 1/eta^2 > 100).
    import drjit as dr
    import mitsuba as mi
    scene = mi.load_dict({"type": "scene", "env": _pane_env(),
                          "pane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(20),
                                   "bsdf": {"type": "glass", "eta": eta}}})
    o, d = _pane_rays()
    n = len(o)
    h = 1e-3
    L_p, E, r = _pane_expectation(scene.environment(), d, eta + h)
    L_m, _, _ = _pane_expectation(scene.environment(), d, eta - h)
    fd = (L_p - L_m) / (2 * h)
    # a ray whose refracted direction crosses a bilinear cell edge within +-h has a
    # kink there (AD: the one-sided slope); it shows as FD at h/4 differing from FD at h
    q = h / 4
    fd_q = (_pane_expectation(scene.environment(), d, eta + q)[0]
            - _pane_expectation(scene.environment(), d, eta - q)[0]) / (2 * q)
    smooth = np.abs(fd_q - fd) < 2e-3
    assert smooth.sum() >= n - 3
    # the three parts, each by central differences with the others held at eta
    t0, F0, _ = _refract_np(-d, eta)
    (t_p, F_p, _), (t_m, F_m, _) = _refract_np(-d, eta + h), _refract_np(-d, eta - h)
    Er, Et = E(r), E(t0)
    part_F = (F_p - F_m) / (2 * h) * (Er - Et / eta ** 2)
    part_k = (1 - F0) * Et * -2 / eta ** 3
    part_d = (1 - F0) / eta ** 2 * (E(t_p) - E(t_m)) / (2 * h)
    assert np.allclose(part_F + part_k + part_d, fd, rtol=1e-3, atol=1e-3)
    for part in (part_F, part_k, part_d):
        assert np.mean(np.abs(part)) > 0.1 * np.mean(np.abs(fd))

    integ = mi.load_dict({"type": "mirror", "max_depth": 4, "split_depth": split_depth})
    spp = 1 if split_depth > 0 else 4096
    params = mi.traverse(scene)
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.repeat(o[:, i], spp)) for i in range(3)]),
                   mi.Vector3f(*[mi.Float(np.repeat(d[:, i], spp)) for i in range(3)]))
    for seed in (0, 1):
        e = mi.Float(eta)
        dr.enable_grad(e)
        params["pane.bsdf.eta"] = e
        params.update()
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed, n * spp)
        L, _, _ = integ.trace(scene, sampler, ray, loop_mode="evaluated")
        per_sample = L.x + L.y + L.z
        dr.forward(e)
        g = np.array(dr.grad(per_sample), np.float64).reshape(n, spp)
        if split_depth > 0:
            bad = ~np.isclose(g[:, 0], fd, rtol=2e-3, atol=1e-3) & smooth
            assert not bad.any(), (np.flatnonzero(bad), g[bad, 0], fd[bad])
        else:
            se = g.std(axis=1, ddof=1) / np.sqrt(spp)
            z = ((g.mean(axis=1) - fd) / np.maximum(se, 1e-6))[smooth]
            assert np.all(np.abs(z) < 5) and np.mean(z ** 2) < 2, (z, se)
def _sphere_fan_derivatives(scene, o, d, eta, split_depth, spp, seed, max_depth):
    """Forward-mode d/deta of each sample's radiance (summed over RGB) of the rays
    ``o, d`` through ``scene``'s glass ball by ``mirror``: ``(n, spp)`` float64."""
    import drjit as dr
    import mitsuba as mi
    integ = mi.load_dict({"type": "mirror", "max_depth": max_depth, "split_depth": split_depth})
    params = mi.traverse(scene)
    e = dr.opaque(mi.Float, eta)         # (a literal would compile new kernels per value)
    dr.enable_grad(e)
    params["ball.bsdf.eta"] = e
    params.update()
    ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.repeat(o[:, i], spp)) for i in range(3)]),
                   mi.Vector3f(*[mi.Float(np.repeat(d[:, i], spp)) for i in range(3)]))
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, len(o) * spp)
    L, _, _ = integ.trace(scene, sampler, ray, loop_mode="evaluated")
    s = L.x + L.y + L.z
    dr.forward(e)
    return np.array(s, np.float64).reshape(len(o), spp), \
        np.array(dr.grad(s), np.float64).reshape(len(o), spp)


def test28_grad_eta_closed_sphere_split_depth_0_and_max_depth(variant_llvm_ad_rgb):
    # A fan of rays through a closed glass ball in a smooth environment, max_depth 4.
    # Reference: central differences (h = 1e-3) of the full ray tree (split_depth =
    # max_depth follows every Fresnel branch: a deterministic function of eta, so FD of
    # the same render is exact up to truncation, ~h^2 on a smooth map, and float32
    # rounding, ~1e-6 / 2h). Every split depth estimates the same expectation, so its
    # AD derivative must match: at max_depth ray by ray (0.3% + 1e-3, the <= 2 rays
    # whose tree crosses a bilinear cell edge within +-h, found by FD at h/4, aside); at
    # split_depth 0 (one chain, a Fresnel coin at every vertex, weight F / detach(F)) in
    # the fan's mean within 4 standard errors (from the per-sample derivatives) + 0.5%.
    # (split_depth 2, the default, against the split recursion: test_mirror test12.)
    import mitsuba as mi
    max_depth = 4
    scene = mi.load_dict({"type": "scene", "env": _pane_env(),
                          "ball": {"type": "sphere", "radius": 0.6,
                                   "bsdf": {"type": "glass", "eta": 1.5}}})
    x = np.linspace(-0.5, 0.5, 48)                 # inside the silhouette (radius 0.6)
    o = np.stack([x, np.full_like(x, 0.13), np.full_like(x, 3.0)], 1)
    d = np.tile([0.0, 0.0, -1.0], (len(x), 1))

    def tree(eta):
        return _sphere_fan_derivatives(scene, o, d, eta, max_depth, 1, 0, max_depth)

    h = 1e-3
    fd = (tree(1.5 + h)[0] - tree(1.5 - h)[0])[:, 0] / (2 * h)
    fd_q = (tree(1.5 + h / 4)[0] - tree(1.5 - h / 4)[0])[:, 0] / (h / 2)
    smooth = np.isclose(fd_q, fd, rtol=2e-3, atol=1e-3)
    assert smooth.sum() >= len(x) - 2 and np.mean(np.abs(fd)) > 0.05
    g = tree(1.5)[1][:, 0]
    bad = ~np.isclose(g, fd, rtol=3e-3, atol=1e-3) & smooth
    assert not bad.any(), (np.flatnonzero(bad), g[bad], fd[bad])
    spp = 4096
    _, g = _sphere_fan_derivatives(scene, o, d, 1.5, 0, spp, 1, max_depth)
    per_sample = g[smooth].mean(axis=0)              # spp estimates of the fan's mean
    ad, se = per_sample.mean(), per_sample.std(ddof=1) / np.sqrt(spp)
    ref = fd[smooth].mean()
    assert abs(ad - ref) < 4 * se + 5e-3 * abs(ref), (ad, se, ref)


def test27_lane_state_keeps_the_paths_lane(variants_rgb_spectral):
    # The integrator's path state (mirrorenv.rendering.dispersion: the LANE_STATE
    # context bit, sample1 = (h + u) / (N + 1)). For a path that carries only lane h,
    # the glass chooses reflection with probability F_h and transmission with 1 - F_h,
    # weight 1 on lane h and 0 on the others, the direction refracted by n_h: no lane
    # is drawn, none is lost. h = N (all lanes) is the hero sampling of test17. On a
    # stratified grid of u (M = 2^14: the averages are quadratures, exact to ~1/M).
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.rendering.dispersion import encode_lane, lane_context, lane_count
    g = mi.load_dict({"type": "glass", "eta": "diamond"})
    N, M = lane_count(), 1 << 14
    si = dr.zeros(mi.SurfaceInteraction3f, M)
    if mi.is_spectral:
        si.wavelengths = mi.UnpolarizedSpectrum(420.0, 500.0, 580.0, 680.0)
    si.wi = mi.Vector3f(0.6, 0.0, 0.8)
    n = np.array([float(np.array(x).ravel()[0]) for x in g.lane_indices(si)])
    F = np.array([float(np.array(mi.fresnel(mi.Float(0.8), mi.Float(float(x)))[0])[0]) for x in n])
    u = mi.Float((np.arange(M) + 0.5) / M)
    ctx = lane_context(mi.TransportMode.Importance, mi.BSDFFlags.All)
    for h in range(N + 1):
        bs, w = g.sample(ctx, si, encode_lane(mi.UInt32(h), u, N), mi.Point2f(0.5))
        w = np.array(w).reshape(N, -1)
        refl = np.array(bs.sampled_type) == +mi.BSDFFlags.DeltaReflection
        if h < N:
            others = np.arange(N) != h
            assert np.all(w[others] == 0.0)
            assert refl.mean() == pytest.approx(F[h], abs=2e-4)
            assert np.allclose(w[h], 1.0, rtol=1e-5)
            sin_t = np.hypot(*np.array(bs.wo)[:2, ~refl])
            assert np.allclose(sin_t, 0.6 / n[h], atol=1e-6)
        else:
            assert np.allclose(w[:, refl].sum(axis=1) / M, F, atol=2e-4)
            assert np.allclose(w[:, ~refl].sum(axis=1) / M, 1 - F, atol=2e-4)
            assert np.all((w[:, ~refl] > 0).sum(axis=0) == 1)
