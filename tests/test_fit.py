"""Inverse environment-map fitting (:mod:`mirrorenv.fitting`, ``mirrorenv fit``).

Small truth tests: a known map renders the references, the fit starts from a constant
and must recover it where the views see it, and mark the rest. Views are 32x32 of a
mirror sphere (radius 1) seen from distance 4 with a 20 degree field of view, so the
sphere fills the frame and about half of the directions (those behind the sphere) are
seen only through its rim or not at all.
"""

import math

import numpy as np
import pytest

from conftest import REPO, run_cli_cases

RES = 32


def _sensor(origin, res=RES, fov=20.0):
    import mitsuba as mi
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=origin, target=[0, 0, 0],
                                                       up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res,
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": 4}}


def _scene(origins, bsdf=None):
    d = {"type": "scene"}
    for i, o in enumerate(origins):
        d[f"view{i}"] = _sensor(o)
    d["ball"] = {"type": "sphere", "bsdf": bsdf or {"type": "conductor", "material": "none"}}
    return d


def _truth(parameterization, res, seed=1):
    """A smooth-ish random positive map: log-normal texels, sigma 0.5 (a factor 1.6)."""
    from mirrorenv.fitting import forms
    lay = forms.get(parameterization, res)
    rng = np.random.default_rng(seed)
    t = np.exp(rng.normal(0.0, 0.5, lay.grid + (3,))).astype(np.float32)
    return t * lay.valid()[..., None] + (~lay.valid())[..., None] * 1.0


def _references(scene_dict, parameterization, truth, spp=64, integrator="path"):
    import mitsuba as mi
    import mirrorenv
    from mirrorenv import fitting
    base = mirrorenv.load_scene(scene_dict)
    lay = fitting.forms.get(parameterization, truth.shape[1] if truth.ndim == 4 else truth.shape[0])
    sc = fitting.build_fit_scene(base, lay.emitter_dict(truth))
    integ = mi.load_dict({"type": integrator})
    return [np.array(mi.render(sc, integrator=integ, sensor=k, spp=spp, seed=7))
            for k in range(len(sc.sensors()))]


def _fit(scene, refs, **kw):
    """A fit in the regime these tests were written for: full resolution throughout and
    a constant learning rate, the relative squared error, no prior, the last iterate
    (the defaults: coarse-to-fine, a decaying rate, logl1, a prior and the mean of the
    last half of the iterates, are tuned for 300 iterations by bench/bench_fit.py; at a
    constant rate a short fit is still converging, and a mean of its iterates lags)."""
    from mirrorenv import fitting
    kw.setdefault("average", 0.0)
    kw.setdefault("coarse_to_fine", 1)
    kw.setdefault("loss", "l2rel")
    kw.setdefault("smoothness", 0.0)
    kw.setdefault("lr_final", kw.get("lr", 0.05))
    return fitting.fit_environment(scene, refs, **kw)


XML = """<scene version="3.0.0">
    {sensors}
    <shape type="sphere">
        <bsdf type="conductor"><string name="material" value="none"/></bsdf>
    </shape>
</scene>"""

SENSOR_XML = """<sensor type="perspective">
        <float name="fov" value="20"/>
        <transform name="to_world"><lookat origin="{o}" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{w}"/>
            <rfilter type="box"/></film>
    </sensor>"""


def _xml(origins, w=RES):
    return XML.format(sensors="\n    ".join(
        SENSOR_XML.format(o=", ".join(map(str, o)), w=w) for o in origins))


# ------------------------------------------------------------------------------------

def test01_layouts(variant_llvm_ad_rgb):
    """Texel solid angles tile the sphere; neighbours are adjacent on the sphere."""
    from mirrorenv import fitting
    for param, res in (("latlong", 6), ("cube", 4), ("sphere", 8)):
        lay = fitting.forms.get(param, res)
        omega = lay.solid_angles()
        assert omega.shape == lay.grid
        assert abs(omega.sum() - 4 * math.pi) < 1e-9
        p = lay.neighbours()
        d = lay.directions().reshape(-1, 3)
        assert np.allclose(np.linalg.norm(d[lay.valid().ravel()], axis=1), 1, atol=1e-5)
        ang = np.arccos(np.clip((d[p[:, 0]] * d[p[:, 1]]).sum(1), -1, 1))
        # Neighbouring texel centres are about one texel apart: at most twice the
        # largest texel's angular size (lat-long pole rows are half-height bands whose
        # texels all touch the pole, so their neighbours are closer, never farther).
        step = {"latlong": math.pi / (res - 1), "cube": (math.pi / 2) / res * 1.5,
                "sphere": 2 * math.pi / res * 2}[param]
        assert ang.max() < 2 * step, (param, ang.max(), step)
    # Lat-long: 2N x N texels, each row periodic (2N pairs) and N-1 row pairs per column.
    assert fitting.forms.get("latlong", 6).neighbours().shape == (6 * 12 + 5 * 12, 2)
    # Cube: every texel has exactly 4 neighbours, across the 12 edges too.
    p = fitting.forms.get("cube", 3).neighbours()
    assert np.bincount(p.ravel(), minlength=54).tolist() == [4] * 54


def test02_metrics_known_answers(variant_llvm_ad_rgb):
    from mirrorenv import fitting
    t = np.ones((4, 8, 3))
    e = t * 1.1                       # error 0.1 everywhere, peak 1: PSNR = 20 dB
    assert fitting.psnr(e, t) == pytest.approx(20.0)
    m = np.zeros((4, 8), bool)
    m[0, 0] = True
    e2 = t.copy()
    e2[1:] = 5.0                      # wrong only where masked out
    assert fitting.psnr(e2, t, mask=m) == math.inf
    assert fitting.relative_rmse(e, t) == pytest.approx(0.1)
    with pytest.raises(fitting.MirrorenvError, match="empty mask"):
        fitting.psnr(e, t, mask=np.zeros((4, 8), bool))
    # A map evaluated through its emitter at its own texel centres returns the texels
    # (envmap: bilinear lookup exactly at texel centres).
    truth = _truth("latlong", 6)
    lay = fitting.forms.get("latlong", 6)
    v = fitting.evaluate_environment("latlong", truth, lay.directions()[1:-1])
    assert np.allclose(v, truth[1:-1], rtol=1e-4)


def test03_fit_latlong_converges_and_marks_unobserved(variant_llvm_ad_rgb, tmp_path):
    """One view, stock `prb` and `envmap`: the loss falls >= 10x, well-observed texels
    approach the truth, directions behind the ball are marked unobserved."""
    from mirrorenv import fitting, read_image
    scene = _scene([[0, 0, 4]])
    truth = _truth("latlong", 8)
    refs = _references(scene, "latlong", truth)
    r = _fit(scene, refs, form="latlong", resolution=8,
                            iterations=60, lr=0.08, spp=4, integrator="prb", progress=False)
    assert r.texels.shape == (8, 16, 3) and np.all(r.texels > 0)
    assert r.losses[0] / r.losses[-1] >= 10.0, r.losses[::10]
    # Well-observed texels (footprint >= 8 pixels): the references carry 64 spp of
    # sub-pixel noise and the fit 4 spp per step with Adam steps of 8 % (lr 0.08 in log
    # space), so texels settle within a few percent; 10 % mean and 35 % worst case
    # leave room for the bilinear coupling with weakly seen neighbours.
    well = r.footprint >= 8.0
    assert well.sum() >= 30
    rel = np.abs(r.texels - truth)[well] / truth[well]
    assert rel.mean() < 0.10 and rel.max() < 0.35, (rel.mean(), rel.max())
    # The view never sees directions around -Z (u = 0: the first and last columns at
    # mid latitudes are behind the ball, reflected by no part of it).
    assert not r.observed.all() and r.observed.any()
    assert not r.observed[3:5, 0].any() and not r.observed[3:5, -1].any()
    assert np.array_equal(r.observed, (r.footprint >= 0.5))
    assert 0.3 < r.observed_fraction < 0.95
    # Output: RGBA, A = observed, RGB 0 where unobserved (never presented as recovered).
    out = r.save(tmp_path / "env.exr")
    img = read_image(out)
    assert img.shape == (8, 16, 4)
    assert np.array_equal(img[..., 3] > 0.5, r.observed)
    assert np.all(img[~r.observed][:, :3] == 0)
    assert np.allclose(img[r.observed][:, :3], r.texels[r.observed], rtol=1e-6)
    png = r.save_loss_plot(tmp_path / "loss.png")
    assert png.stat().st_size > 1000


class _Interrupt:
    """A fit callback that presses Ctrl-C after iteration ``at``."""

    def __init__(self, at):
        self.at = at

    def after(self, it, state):
        if it + 1 == self.at:
            raise KeyboardInterrupt


def test04_checkpoint_resume_is_exact(variant_llvm_ad_rgb, tmp_path):
    """A 6-iteration fit interrupted after 3 leaves its checkpoint (of iteration 3) and
    resuming it gives the uninterrupted run bit for bit (seeds are per iteration,
    Adam's moments are the fitting's own and are restored, gradient sums are ordered),
    also across a coarse-to-fine level change (2 levels: the switch at iteration 2)."""
    from mirrorenv import fitting
    scene = _scene([[0, 0, 4]])
    truth = _truth("latlong", 4)
    refs = _references(scene, "latlong", truth, spp=16)
    for levels in (1, 2):
        # average 0.7: the iterates from iteration 2 on are averaged, so the checkpoint
        # holds a partial sum (of one iterate) that the resumed run must continue
        kw = dict(form="latlong", resolution=4, spp=2, integrator="prb",
                  progress=False, lr=0.1, lr_final=0.02, coarse_to_fine=levels, average=0.7)
        full = _fit(scene, refs, iterations=6, **kw)
        ck = tmp_path / f"ck{levels}.npz"
        with pytest.raises(KeyboardInterrupt):
            _fit(scene, refs, iterations=6, checkpoint=ck, callbacks=[_Interrupt(3)], **kw)
        with np.load(ck) as f:
            assert int(f["iteration"]) == 3 and len(f["losses"]) == 3
            # Adam's step count restarts at a new level (the switch after iteration 2)
            assert int(f["adam_latent_t"]) == (3 if levels == 1 else 1)
            assert f["param_latent"].size == 4 * 8 * 3 and int(f["level"]) == levels - 1
            assert int(f["average_count"]) == 1 and f["average_latent"].size == 4 * 8 * 3
        resumed = _fit(scene, refs, iterations=6, checkpoint=ck, resume=True, **kw)
        assert len(resumed.losses) == 6
        assert resumed.losses == full.losses
        assert np.array_equal(resumed.texels, full.texels)
    # A checkpoint of another problem is refused.
    with pytest.raises(fitting.MirrorenvError, match="checkpoint .*written for"):
        _fit(scene, refs, iterations=6, checkpoint=tmp_path / "ck1.npz", resume=True,
             **dict(kw, resolution=5))


def test05_bad_input_library(variant_llvm_ad_rgb, tmp_path):
    from mirrorenv import fitting, write_image
    scene = _scene([[0, 0, 4], [4, 0, 0]])
    good = np.ones((RES, RES, 3), np.float32)
    kw = dict(form="latlong", resolution=4, iterations=1, integrator="prb",
              progress=False)
    E = fitting.MirrorenvError
    with pytest.raises(E, match=r"references: got 1 image\(s\) but the scene has 2 sensor"):
        _fit(scene, [good], **kw)
    with pytest.raises(E, match=r"references\[1\]: size 16x32 but sensor 1 renders 32x32"):
        _fit(scene, [good, good[:, :16]], **kw)
    nan = good.copy()
    nan[3, 5, 1] = np.nan
    with pytest.raises(E, match=r"references\[0\]: .*NaN.*row 3, column 5"):
        _fit(scene, [nan, good], **kw)
    path = tmp_path / "nan.exr"
    write_image(path, nan)
    with pytest.raises(E, match=r"references\[0\] '.*nan.exr': .*NaN"):
        _fit(scene, [str(path), good], **kw)
    with pytest.raises(E, match="fit_ior: the scene has no differentiable 'eta' parameter"):
        _fit(scene, [good, good], fit_ior=1.4, **kw)
    with pytest.raises(E, match="ior_key: the scene has no parameter 'ball.bsdf.eta'"):
        _fit(scene, [good, good], fit_ior=1.4, ior_key="ball.bsdf.eta", **kw)
    with pytest.raises(E, match="form: unknown form 'octahedral'"):
        _fit(scene, [good, good], **dict(kw, form="octahedral"))
    with pytest.raises(E, match="lr: must be > 0"):
        _fit(scene, [good, good], **dict(kw, lr=-1))
    with pytest.raises(E, match="checkpoint '.*x.npz': file not found"):
        _fit(scene, [good, good], checkpoint=tmp_path / "x.npz", resume=True, **kw)
    with pytest.raises(E, match="integrator 'nosuch'"):
        _fit(scene, [good, good], **dict(kw, integrator="nosuch"))
    with pytest.raises(E, match="loss: unknown 'l3' .expected one of l2rel, l1, logl1, smape"):
        _fit(scene, [good, good], **dict(kw, loss="l3"))
    with pytest.raises(E, match=r"masks\[1\]: size 16x32 but references\[1\] is 32x32"):
        _fit(scene, [good, good], masks=[good[..., 0], good[:, :16, 0]], **kw)
    with pytest.raises(E, match=r"val_refs: got 2 held-out image\(s\) and 1 reference\(s\) "
                                r"but the scene has 2 sensor"):
        _fit(scene, [good], val_references=[good, good], **kw)
    inf = good.copy()
    inf[0, 0, 0] = np.inf
    with pytest.raises(E, match=r"val_refs\[0\]: .*Inf"):
        _fit(scene, [good], val_references=[inf], **kw)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nan.exr"]
    # (the fit's references and texels are RGB; mono and spectral are refused up front)
    import mitsuba as mi
    try:
        with pytest.raises(E, match="variant: fitting needs an RGB variant .* not llvm_ad_mono"):
            _fit(scene, [good, good], variant="llvm_ad_mono", **kw)
    finally:
        mi.set_variant("llvm_ad_rgb")


def test06_cli_fit(variant_llvm_ad_rgb, cli, tmp_path):
    from mirrorenv import read_image, write_image
    origins = [[0, 0, 4], [0, 4, 0.01]]
    (tmp_path / "scene.xml").write_text(_xml(origins))
    refs = _references(_scene(origins), "latlong", _truth("latlong", 4), spp=16)
    names = []
    for i, r in enumerate(refs):
        names.append(str(write_image(tmp_path / f"ref{i}.exr", r)))
    out = tmp_path / "env.exr"
    res = cli("fit", tmp_path / "scene.xml", "--refs", *names, "-o", out, "--param", "latlong",
              "--res", "4", "--iters", "8", "--spp", "2", "--integrator", "mirror",
              "--checkpoint", tmp_path / "ck.npz", "--smoothness", "0.01", "-t", "2",
              "--observed-min", "1.0", "--mask-spp", "8")
    assert res.returncode == 0, res.stderr
    assert "fitted latlong 4x8 (mirror, cached transport) in 8 iterations" in res.stdout
    assert "of them seen by >= 5 px" in res.stdout
    # what users light with (issue 23): energies against the references', the probe
    assert "brightest 0.1%" in res.stdout and "relit diffuse probe: mean" in res.stdout
    img = read_image(out)
    assert img.shape == (4, 8, 4) and set(np.unique(img[..., 3])) <= {0.0, 1.0}
    assert (tmp_path / "env_loss.png").is_file() and (tmp_path / "ck.npz").is_file()
    # the footprint map beside the map: pixels per texel, observed where >= observed_min
    foot = read_image(tmp_path / "env_footprint.exr")
    assert foot.shape == (4, 8, 4)
    assert np.array_equal(foot[..., 0] >= 1.0, img[..., 3] > 0.5)
    # resume to 10 iterations
    res = cli("fit", tmp_path / "scene.xml", "--refs", *names, "-o", out, "--param", "latlong",
              "--res", "4", "--iters", "10", "--spp", "2", "--integrator", "mirror",
              "--checkpoint", tmp_path / "ck.npz", "--resume", "--smoothness", "0.01", "-q",
              "--observed-min", "1.0", "--mask-spp", "8")
    assert res.returncode == 0, res.stderr
    with np.load(tmp_path / "ck.npz") as f:
        assert int(f["iteration"]) == 10 and len(f["losses"]) == 10


BAD = [
    (["--refs", "{r0}"], "references: got 1 image(s) but the scene has 2 sensor(s)"),
    (["--refs", "{r0}", "{small}"], "references[1] '{small}': size 16x16 but sensor 1 renders 32x32"),
    # (the NaN message's wording is imageio.check_finite's; its subject and place are ours)
    (["--refs", "{r0}", "{nan}"], "references[1] '{nan}': "),
    (["--refs", "{r0}", "{nan}"], "row 2, column 3"),
    (["--refs", "{r0}", "{r0}", "--fit-ior", "1.5"],
     "fit_ior: the scene has no differentiable 'eta' parameter"),
    (["--refs", "{r0}", "{r0}", "--ior-key", "ball.eta", "--fit-ior", "1.5"],
     "ior_key: the scene has no parameter 'ball.eta'"),
    (["--refs", "{r0}", "{r0}", "--iters", "-1"], "iterations: must be an integer >= 0, got -1"),
    (["--refs", "{r0}", "{r0}", "--average", "2"], "average: must be <= 1, got 2"),
    (["--refs", "{r0}", "{missing}"], "references[1] '{missing}': file not found"),
    (["--refs", "{r0}", "{r0}", "--checkpoint", "{tmp}/ck.txt"], "checkpoint '{tmp}/ck.txt': must be a .npz"),
    (["--refs", "{r0}", "{r0}", "--loss", "l3"], "loss: unknown 'l3' (expected one of l2rel, l1, logl1, smape)"),
    (["--refs", "{r0}", "{r0}", "--tonemap", "aces"], "tonemap: unknown 'aces'"),
    (["--refs", "{r0}", "{r0}", "--mask", "{r0}", "{small}"],
     "masks[1] '{small}': size 16x16 but references[1] is 32x32"),
    (["--refs", "{r0}", "{r0}", "--mask", "{r0}"], "masks: got 1 mask(s) for 2 references"),
    (["--refs", "{r0}", "--val-refs", "{r0}", "{r0}"],
     "val_refs: got 2 held-out image(s) and 1 reference(s) but the scene has 2 sensor(s)"),
    (["--refs", "{r0}", "--val-refs", "{nan}"], "val_refs[0] '{nan}': "),
    (["--refs", "{r0}", "{r0}", "--exposure", "1", "2", "3"], "exposure: got 3 value(s) for 2"),
    (["--refs", "{r0}", "{r0}", "--response", "log"], "response: unknown 'log'"),
]


@pytest.fixture(scope="module")
def bad_fits(tmp_path_factory):
    """Every case of :data:`BAD` in a folder of its own, all run in one process
    (:func:`conftest.run_cli_cases`): ``[(subst, files before, files after, result)]``."""
    from mirrorenv import write_image
    ok = np.ones((RES, RES, 3), np.float32)
    nan = ok.copy()
    nan[2, 3, 0] = np.nan
    folders, argvs = [], []
    for args, _ in BAD:
        d = tmp_path_factory.mktemp("badfit")
        (d / "scene.xml").write_text(_xml([[0, 0, 4], [4, 0, 0]]))
        subst = {"r0": str(write_image(d / "r0.exr", ok)),
                 "small": str(write_image(d / "small.exr", ok[:16, :16])),
                 "nan": str(write_image(d / "nan.exr", nan)),
                 "missing": str(d / "missing.exr"), "tmp": str(d)}
        folders.append((d, subst, sorted(p.name for p in d.iterdir())))
        # (the case's own arguments last: argparse keeps the last of a repeated option)
        argvs.append(["fit", d / "scene.xml", "-o", d / "env.exr", "--param", "latlong", "--res",
                      "4", "--iters", "2", "--integrator", "prb", *[a.format(**subst) for a in args]])
    results = run_cli_cases(argvs)
    return [(subst, before, sorted(p.name for p in d.iterdir()), r)
            for (d, subst, before), r in zip(folders, results)]


@pytest.mark.parametrize("i", range(len(BAD)), ids=[m.split(":")[0][:24] + m.split(":")[-1][:20]
                                                    for _, m in BAD])
def test07_cli_bad_input(bad_fits, i):
    subst, before, after, res = bad_fits[i]
    message = BAD[i][1]
    assert res.returncode == 1, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("mirrorenv fit: error: ")
    assert message.format(**subst) in lines[0]
    assert after == before     # nothing written


def test08_fit_cube_mirror_integrator(variant_llvm_ad_rgb, tmp_path):
    """`cubemap` + `mirror` (rendered every iteration): converges, marks the unseen -Z
    face, saves a cube map whose alpha is the mask, re-renders a new view well."""
    from mirrorenv.io import cubelayouts
    from mirrorenv import fitting
    scene = _scene([[0, 0, 4]])
    truth = _truth("cube", 4)
    refs = _references(scene, "cube", truth, integrator="mirror")
    r = _fit(scene, refs, form="cube", resolution=4, iterations=60,
                            lr=0.08, spp=4, integrator="mirror", transport="render",
                            progress=False)
    assert r.transport == "render"
    assert r.losses[0] / r.losses[-1] >= 10.0
    well = r.footprint >= 8.0
    rel = np.abs(r.texels - truth)[well] / truth[well]
    assert well.sum() >= 30 and rel.mean() < 0.10 and rel.max() < 0.35, (rel.mean(), rel.max())
    # The centre of the -Z face (index 5) is straight behind the ball: no view sees it.
    assert not r.observed[5, 1:3, 1:3].any()
    assert r.observed[4].all()                       # +Z, towards the camera, is seen
    faces = cubelayouts.read_cube(str(r.save(tmp_path / "env.exr")))
    assert faces.shape == (6, 4, 4, 4)
    assert np.array_equal(faces[..., 3] > 0.5, r.observed)
    assert np.all(faces[~r.observed][:, :3] == 0)
    # Common-domain comparison and re-rendering (the seen directions only).
    cmp = fitting.compare_maps(r, "cube", truth, height=16)
    assert cmp["psnr"] > 20 and 0.3 < cmp["observed_fraction"] < 0.9, cmp
    new = _sensor([0.8, 0.5, 3.9])
    rr = fitting.rerender_error(r, "cube", truth, [new], scene=scene, spp=16)
    # re-render noise: both images share samples (same seed), so only the maps differ
    assert rr["observed_pixel_fraction"] > 0.5 and rr["rel_rmse_observed"] < 0.1, rr


def test09_fit_sphere_map(variant_llvm_ad_rgb, tmp_path):
    """`spheremap`, fitted through `envmapping` (a convex mirror reflects nothing of
    itself, so environment mapping is exact here and matches the `mirror` references):
    texels outside the disk are never observed, alpha 0 there."""
    from mirrorenv import fitting, read_image
    scene = _scene([[0, 0, 4]])
    truth = _truth("sphere", 8)
    refs = _references(scene, "sphere", truth, integrator="mirror")
    r = _fit(scene, refs, form="sphere", resolution=8,
                            iterations=40, lr=0.08, spp=4, integrator="envmapping",
                            progress=False)
    assert r.transport == "render"
    assert r.losses[0] / r.losses[-1] >= 10.0
    assert not r.observed[~r.valid].any()
    well = r.footprint >= 8.0
    rel = np.abs(r.texels - truth)[well] / truth[well]
    assert well.sum() >= 12 and rel.mean() < 0.10, rel.mean()
    img = read_image(r.save(tmp_path / "env.exr"))
    assert img.shape == (8, 8, 4) and np.array_equal(img[..., 3] > 0.5, r.observed)


def test10_smoothness_prior_across_cube_edges(variant_llvm_ad_rgb):
    """The prior is mean (z_a - z_b)^2 over adjacent pairs: with z = 1 on face +X and 0
    elsewhere only the 4 N pairs across that face's edges differ (by 1)."""
    import mitsuba as mi
    from mirrorenv import fitting
    n = 3
    lay = fitting.forms.get("cube", n)
    pairs = lay.neighbours()
    z = np.zeros(lay.grid + (3,), np.float32)
    z[0] = 1.0
    problem = type("P", (), {"level_forms": [lay]})()
    value = fitting.FitProblem.prior(problem, mi.Float(z.ravel()), 0)
    assert float(value[0]) == pytest.approx(4 * n / len(pairs), rel=1e-6)


def test11_fit_ior_of_glass(variant_llvm_ad_rgb):
    """Environment and IOR together: two views of a glass ball (and the background
    they see directly) pin the IOR down; it moves from 1.3 to the true 1.5."""
    from mirrorenv import fitting
    glass = {"type": "glass", "eta": 1.5}
    scene = _scene([[0, 0, 4], [4, 0, 0]], bsdf=glass)
    for k in ("view0", "view1"):
        scene[k]["fov"] = 30.0                       # leave background around the ball
    truth = _truth("cube", 3)
    refs = _references(scene, "cube", truth, spp=128, integrator="mirror")
    scene["ball"]["bsdf"] = dict(glass, eta=1.3)
    r = _fit(scene, refs, form="cube", resolution=3, iterations=50,
                            lr=0.05, ior_lr=0.05, spp=4, integrator="mirror", fit_ior=1.3,
             progress=False)
    # IOR noise: the Fresnel choice is stochastic at 4 spp; Adam steps on log(eta - 1)
    # of 5 % move eta by ~0.025 per step near 1.5; 0.03 is about one step.
    assert abs(r.eta - 1.5) < 0.03, r.eta_history[::5]
    assert len(r.eta_history) == 50 and r.eta_history[0] < 1.35


@pytest.mark.parametrize("bsdf", ["conductor", "glass"])
def test12_transport_cache_matches_the_integrator(variant_llvm_ad_rgb, bsdf):
    """The cached delta chains render what `mirror` renders: their difference from a
    `mirror` image is no larger than that of two independent `mirror` images (same
    spp), i.e. Monte Carlo noise only (the glass ball's Fresnel choice included)."""
    import mitsuba as mi
    import mirrorenv
    from mirrorenv import fitting
    b = {"type": "conductor", "material": "none"} if bsdf == "conductor" else {"type": "glass"}
    scene = _scene([[0, 0, 4]], bsdf=b)
    scene["view0"]["fov"] = 30.0
    scene["view0"]["film"]["rfilter"] = {"type": "gaussian"}     # splatting as the film does
    lay = fitting.forms.get("cube", 4)
    sc = fitting.build_fit_scene(mirrorenv.load_scene(scene), lay.emitter_dict(_truth("cube", 4)))
    # (filter="none": the cache's point lookups; filtered camera samples sit at fixed
    # strata centres, so two seeds of a mirror ball would not differ by noise)
    integ = mi.load_dict({"type": "mirror", "filter": "none"})
    a1, a2 = (np.array(mi.render(sc, integrator=integ, spp=64, seed=s)) for s in (1, 2))
    c = np.array(fitting.ChainCache(sc, sc.sensors()[0], integ, lay, 64, 3).render(sc.environment()))
    noise = np.abs(a1 - a2).mean()
    assert c.shape == a1.shape
    # |c - a1| and |a2 - a1| are both differences of two independent 64 spp estimates of
    # the same image: equal in expectation; 1.3x allows their own sampling spread.
    assert np.abs(c - a1).mean() < 1.3 * noise, (np.abs(c - a1).mean(), noise)
    assert abs(c.mean() / a1.mean() - 1) < 0.01
    if bsdf == "conductor":
        # The cache of the default (filtering) `mirror` jitters its camera samples too:
        # two of its sample sets differ by the noise of two jittered renders (ratio ~1;
        # 0.7 allows the spread). At the strata centres of filter="footprint" they were
        # the same bits (ratio 0): the fit averaged one fixed, aliased sample set.
        filt = mi.load_dict({"type": "mirror"})
        c1, c2 = (np.array(fitting.ChainCache(sc, sc.sensors()[0], filt, lay, 64, s).render(
            sc.environment())) for s in (4, 5))
        assert np.abs(c1 - c2).mean() > 0.7 * noise, (np.abs(c1 - c2).mean(), noise)


def test13_transport_choice(variant_llvm_ad_rgb):
    from mirrorenv import fitting
    good = [np.ones((RES, RES, 3), np.float32)]
    kw = dict(form="latlong", resolution=4, iterations=2, integrator="mirror",
              progress=False)
    # A diffuse ball: `auto` falls back to rendering, `cached` refuses.
    diffuse = _scene([[0, 0, 4]], bsdf={"type": "diffuse"})
    assert _fit(diffuse, good, **kw).transport == "render"
    with pytest.raises(fitting.MirrorenvError, match="escape_chains: a delta chain meets a "
                                                 "surface that is not a perfect mirror"):
        _fit(diffuse, good, transport="cached", **kw)
    # Stock integrators have no delta-chain walk: they render every iteration.
    mirror_ball = _scene([[0, 0, 4]])
    assert _fit(mirror_ball, good, **dict(kw, integrator="prb")).transport == "render"
    with pytest.raises(fitting.MirrorenvError, match="transport 'cached': not possible here: the "
                                                 "integrator has no escape_chains"):
        _fit(mirror_ball, good, transport="cached", **dict(kw, integrator="path"))
    glass = _scene([[0, 0, 4]], bsdf={"type": "glass"})
    with pytest.raises(fitting.MirrorenvError, match="transport 'cached': not possible here: "
                                                 "fit_ior moves the refracted rays"):
        _fit(glass, good, transport="cached", fit_ior=1.4, **kw)
    with pytest.raises(fitting.MirrorenvError, match="transport: unknown 'fast'"):
        _fit(glass, good, transport="fast", **kw)


@pytest.mark.parametrize("param,res", [("latlong", 6), ("cube", 4), ("sphere", 10)])
def test14_cached_taps_equal_the_emitter(variant_llvm_ad_rgb, param, res):
    """The fit's cached lookup (mapping taps of each cached direction) returns what the
    emitter plugin's own `eval` returns on the same chains (float rounding only)."""
    import mitsuba as mi
    import mirrorenv
    from mirrorenv import fitting
    scene = _scene([[0, 0, 4]], bsdf={"type": "glass"})
    scene["view0"]["fov"] = 30.0
    lay = fitting.forms.get(param, res)
    truth = _truth(param, res)
    sc = fitting.build_fit_scene(mirrorenv.load_scene(scene), lay.emitter_dict(truth))
    c = fitting.ChainCache(sc, sc.sensors()[0], mi.load_dict({"type": "mirror"}), lay, 4, 3)
    a = np.array(c.render(sc.environment()))
    b = np.array(c.render_texels(mi.TensorXf(truth)))
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5), np.abs(a - b).max()


def test15_cached_transport_by_capability(variant_llvm_ad_rgb):
    """The cached transport is picked for a `mirror` integrator however it is given (a
    name, an object from mi.load_dict, the scene's own), because it has escape_chains;
    and its chains follow that integrator's max_depth: with max_depth 1 a glass ball
    lets only its reflections escape (a refracted ray needs 2 interfaces), exactly as
    `mirror` renders it."""
    import mitsuba as mi
    from mirrorenv import fitting
    from mirrorenv.fitting import FitConfig, FitProblem
    good = [np.ones((RES, RES, 3), np.float32)]
    kw = dict(form="cube", resolution=4, iterations=0)
    ball = _scene([[0, 0, 4]])
    assert fitting.fit_environment(ball, good, integrator="mirror", progress=False,
                                   **kw).transport == "cached"
    obj = mi.load_dict({"type": "mirror"})
    assert fitting.fit_environment(ball, good, integrator=obj, progress=False,
                                   **kw).transport == "cached"
    glass = _scene([[0, 0, 4]], bsdf={"type": "glass"})
    glass["view0"]["fov"] = 30.0
    for depth in (1, 3):
        own = dict(glass, integrator={"type": "mirror", "max_depth": depth})
        p = FitProblem(own, good, FitConfig(integrator=None, **kw))
        assert p.transport_name == "cached" and p.integrator.max_depth == depth
        truth = _truth("cube", 4)
        env_scene = fitting.build_fit_scene(p.scene, p.form.emitter_dict(truth))
        p.transport.resample([0], [(3, 4)])
        cached = np.array(p.transport.caches[0].render(env_scene.environment()))
        ref = np.array(mi.render(env_scene, integrator=mi.load_dict(
            {"type": "mirror", "max_depth": depth}), spp=64, seed=1))
        # p.transport traced at the fit's 4 spp: the means of both agree to MC noise
        # (~2 % at 4 spp over this image); depth 1 loses the refracted light, ~40 %
        assert abs(cached.mean() / ref.mean() - 1) < 0.03, (depth, cached.mean(), ref.mean())
        if depth == 1:
            dark = cached.mean()
    assert dark < 0.8 * cached.mean()


def test16_ior_fit_is_reproducible(variant_llvm_ad_rgb):
    """The IOR fit, run twice with the same inputs and seed on 2 threads, gives identical
    bits (the histories once split after 1-40 iterations: float atomics summed the
    gradients in thread order; the sums are now in lane order). A Gaussian film filter
    makes the film splat's additions overlap between neighbouring pixels too."""
    import drjit as dr
    from mirrorenv import fitting
    glass = {"type": "glass", "eta": 1.5}
    scene = _scene([[0, 0, 4], [4, 0, 0]], bsdf=glass)
    for k in ("view0", "view1"):
        scene[k]["fov"] = 30.0
        scene[k]["film"]["rfilter"] = {"type": "gaussian"}
    refs = _references(scene, "cube", _truth("cube", 3), spp=32, integrator="mirror")
    scene["ball"]["bsdf"] = dict(glass, eta=1.3)
    n = dr.thread_count()
    if n != 2:         # each resize of nanothread's pool is a (rare) chance to hang in it
        dr.set_thread_count(2)
    try:
        # 12 iterations: the IOR's line search (three renders each) and the texels'
        # Adam steps have then summed gradients of every kind dozens of times (a split
        # showed within 1-40 steps); ior_spp=4 rather than its default 2 x spp, as the
        # bits' order does not depend on it. test11 checks where the IOR goes.
        runs = [fitting.fit_environment(scene, refs, form="cube", resolution=3, iterations=12,
                                        spp=4, ior_spp=4, integrator="mirror", fit_ior=1.3,
                                        ior_lr=0.05, progress=False) for _ in range(2)]
    finally:
        if n != 2:
            dr.set_thread_count(n)
    a, b = runs
    assert a.eta_history == b.eta_history and a.losses == b.losses
    assert np.array_equal(a.texels, b.texels)
    assert len(set(a.eta_history)) > 5          # the IOR did move (a frozen one would agree trivially)


def test17_photographs_with_exposure_and_srgb(variant_llvm_ad_rgb, tmp_path):
    """Real-photograph inputs, made synthetically: three 8-bit sRGB PNGs of a mirror
    ball at exposures 1, 1/2 and 2 (clipped where the scaled radiance exceeds 1). With
    the sRGB response inverted and the exposures fitted (view 0 fixed), the map comes
    back at the scale of view 0 and the exposures at 1/2 and 2."""
    from mirrorenv import fitting, write_image
    scene = _scene([[0, 0, 4], [4, 0, 0], [0, 4, 0.01]])
    truth = 0.25 * _truth("cube", 4)
    refs = _references(scene, "cube", truth, spp=64, integrator="mirror")
    exposure = [1.0, 0.5, 2.0]
    balance = np.array([[1, 1, 1], [1, 1, 1], [1.2, 1.0, 0.8]])     # view 2: a warm camera
    paths = [str(write_image(tmp_path / f"photo{k}.png", np.clip(r * e * b, 0, 1)))
             for k, (r, e, b) in enumerate(zip(refs, exposure, balance))]
    r = fitting.fit_environment(scene, paths, form="cube", resolution=4, iterations=150,
                                spp=4, fit_exposure=True, white_balance=True, coarse_to_fine=1,
                                lr=0.05, lr_final=0.01, progress=False)
    # exposures: an 8-bit code step is ~0.4 % of mid-grey; 4 spp noise averages over
    # thousands of pixels: 3 % is several times the spread seen
    assert r.exposure[0] == 1.0
    gains = np.array(r.exposure)[:, None] * np.array(r.white_balance)
    assert np.allclose(gains, np.array(exposure)[:, None] * balance, rtol=0.03), gains
    well = r.footprint >= 8.0
    rel = np.abs(r.texels - truth)[well] / truth[well]
    assert well.sum() >= 30 and rel.mean() < 0.08, rel.mean()
    # the same photographs read as linear data are wrong by the sRGB curve's bend
    lin = fitting.fit_environment(scene, paths, form="cube", resolution=4, iterations=150,
                                  spp=4, fit_exposure=True, coarse_to_fine=1, lr=0.05,
                                  lr_final=0.01, response="linear", progress=False)
    rel_lin = np.abs(lin.texels - truth)[well] / truth[well]
    assert rel_lin.mean() > 2 * rel.mean()


def test18_masks_losses_and_heldout_views(variant_llvm_ad_rgb, cli, tmp_path):
    """A reference spoilt in a square region (a bright object the scene does not hold)
    fits as well as a clean one once a mask removes the square; every loss and tone map
    runs; held-out views are reported per checkpoint and at the end."""
    from mirrorenv import fitting, write_image
    scene = _scene([[0, 0, 4], [4, 0, 0]])
    truth = _truth("cube", 4)
    refs = _references(scene, "cube", truth, spp=32, integrator="mirror")
    spoilt = [r.copy() for r in refs]
    spoilt[0][8:20, 8:20] = 50.0
    mask = np.ones((RES, RES), np.float32)
    mask[8:20, 8:20] = 0.0
    kw = dict(form="cube", resolution=4, iterations=60, spp=4, coarse_to_fine=1, lr=0.08,
              lr_final=0.08, progress=False)

    def err(res):
        well = res.footprint >= 8.0
        return (np.abs(res.texels - truth)[well] / truth[well]).mean()

    clean = err(fitting.fit_environment(scene, refs, **kw))
    masked = err(fitting.fit_environment(scene, spoilt, masks=[mask, None], **kw))
    bad = err(fitting.fit_environment(scene, spoilt, **kw))
    assert masked < 1.5 * clean and bad > 3 * clean, (clean, masked, bad)
    # alpha as weights: the same as the mask
    rgba = np.concatenate([spoilt[0], mask[..., None]], -1)
    alpha = err(fitting.fit_environment(scene, [rgba, spoilt[1]], **kw))
    assert alpha == pytest.approx(masked, rel=1e-6)
    for loss, tone in (("l1", "none"), ("logl1", "none"), ("smape", "none"), ("l2rel", "log"),
                       ("l1", "srgb")):
        res = fitting.fit_environment(scene, refs, loss=loss, tonemap=tone, **kw)
        _, m = res.period_losses()
        assert m[-1] < 0.3 * m[0] and err(res) < 0.15, (loss, tone, m[0], m[-1], err(res))
    # held-out views through the CLI: a third sensor, its reference via --val-refs
    origins = [[0, 0, 4], [4, 0, 0], [0, 4, 0.01]]
    (tmp_path / "scene.xml").write_text(_xml(origins))
    all_refs = _references(_scene(origins), "cube", truth, spp=32, integrator="mirror")
    names = [str(write_image(tmp_path / f"ref{i}.exr", r)) for i, r in enumerate(all_refs)]
    res = cli("fit", tmp_path / "scene.xml", "--refs", *names[:2], "--val-refs", names[2],
              "-o", tmp_path / "env.exr", "--form", "cube", "--res", "4", "--iters", "40",
              "--checkpoint", tmp_path / "ck.npz", "--checkpoint-every", "20", "-t", "2")
    assert res.returncode == 0, res.stderr
    assert "held-out views: rel rmse" in res.stdout
    import json
    with np.load(tmp_path / "ck.npz") as f:
        val = json.loads(str(f["validation"]))
    assert [v["iteration"] for v in val] == [20, 40]
    # the held-out error falls as the map is learnt (the top view also sees directions
    # the two fit views do not observe: their texels keep the initial constant)
    assert val[-1]["rel_rmse"] < val[0]["rel_rmse"] < 0.5, val


def test19_adam_is_mitsubas_update(variant_llvm_ad_rgb):
    """The fitting's Adam (state held explicitly, so checkpoints need no private fields
    of Dr.Jit's optimizer) takes the steps of mi.ad.Adam: same parameters after 5 steps
    on a quadratic with a changing learning rate (float32 rounding only). Fails if
    Mitsuba's update changes."""
    import drjit as dr
    import mitsuba as mi
    from mirrorenv.fitting import Adam
    target = mi.Float([0.3, -2.0, 5.0])
    ref = mi.ad.Adam(lr=0.1)
    ref["x"] = mi.Float([1.0, 1.0, 1.0])
    ours, x = Adam(), mi.Float([1.0, 1.0, 1.0])
    for step in range(5):
        lr = 0.1 * 0.8 ** step
        ref.set_learning_rate(lr)
        y = ref["x"]
        dr.backward(dr.sum(dr.square(y - target) * mi.Float([1.0, 10.0, 0.1])))
        ref.step()
        xg = mi.Float(x)
        dr.enable_grad(xg)
        dr.backward(dr.sum(dr.square(xg - target) * mi.Float([1.0, 10.0, 0.1])))
        x = ours.step("x", xg, dr.grad(xg), lr)
    assert np.allclose(np.array(x), np.array(ref["x"]), rtol=1e-5, atol=1e-6), (x, ref["x"])
    assert ours.t["x"] == 5


def test20_given_exposures(variant_llvm_ad_rgb):
    """References taken at known exposures (x1 and x1/4): given them, the fit matches the
    truth as from equal exposures; ignoring them, the two views disagree by 4x and the
    map lands in between."""
    from mirrorenv import fitting
    scene = _scene([[0, 0, 4], [4, 0, 0]])
    truth = _truth("cube", 4)
    refs = _references(scene, "cube", truth, spp=32, integrator="mirror")
    shot = [refs[0], 0.25 * refs[1]]
    kw = dict(form="cube", resolution=4, iterations=60, spp=4, coarse_to_fine=1, lr=0.08,
              lr_final=0.02, progress=False)

    def err(res):
        well = res.footprint >= 8.0
        return (np.abs(res.texels - truth)[well] / truth[well]).mean()

    equal = err(fitting.fit_environment(scene, refs, **kw))
    given = err(fitting.fit_environment(scene, shot, exposure=[1.0, 0.25], **kw))
    ignored = err(fitting.fit_environment(scene, shot, **kw))
    # (the default loss, log-L1, is not scale invariant: the darker view weighs its
    # pixels differently, so the two fits differ by more than rounding; 1.5x)
    assert given < 1.5 * equal and ignored > 3 * equal, (equal, given, ignored)


def _sun_latlong(rows=64, sun=(0.375, 0.375, 1.0), ratio=8e4):
    """A lat-long sky (smooth, ~1) with one texel ``ratio`` times brighter in direction
    ``sun``: that texel holds most of the energy, as the bundled ``sunrise``'s 0.1% does.
    The default direction is the centre of a texel of an 8x8-per-face cube map, and the
    lat-long texel (2.8 degrees) lies inside it (the truth's sun is then one texel)."""
    from mirrorenv import forms
    f = forms.get("latlong", rows)
    d = f.directions()
    img = (0.6 + 0.4 * d[..., 1:2] + 0.1 * d[..., 0:1] * np.array([1.0, 0.5, 0.2])) \
        .astype(np.float32) * np.ones(3, np.float32)
    s = np.asarray(sun) / np.linalg.norm(sun)
    t = np.unravel_index(np.argmax(d @ s), d.shape[:2])
    img[t] = ratio * np.array([1.0, 0.9, 0.7], np.float32)
    return img


def test21_sun_energy_and_relighting(variant_llvm_ad_rgb):
    """A sun-dominated sky (one lat-long texel of 2e4, 85% of the energy) seen in a mirror
    sphere, references by stock `path` and stock `envmap` (the same paths as the fit's
    `mirror` with its own cube map: no modelling shared by both sides). The design
    before issue 23 (no sun component, log loss only) keeps almost none of the sun's
    energy (measured 0.001); the default must keep it within 25% (measured 1.10: the
    box-filtered truth itself renders the references 10% too dim, its sun texel's
    bilinear lookup spread over ~40 pixels where the references hold it in 2; the fit
    gives the references' light back, 0.997) and the relit diffuse probe within 15% of
    the truth's (measured 1.08). The truth is box-filtered with 16 x 16 sub-points per
    texel, 4 per source row (convert's default 4 x 4 samples the sun's one source
    texel unevenly).
    The result reports what users light with: energies and the probe."""
    import mitsuba as mi
    import mirrorenv
    from mirrorenv import fitting
    from mirrorenv.tools import convert
    sky = _sun_latlong()
    scene = _scene([[0, 0, 4]])
    ref = mirrorenv.load_scene(dict(scene, env={"type": "envmap", "bitmap": mi.Bitmap(sky)}))
    refs = [np.array(mi.render(ref, integrator=mi.load_dict({"type": "path"}), spp=256, seed=3))]
    truth = convert.latlong_to_cube(sky, size=8, samples=16).astype(np.float32)
    kw = dict(form="cube", resolution=8, iterations=60, spp=8, relight_spp=16, progress=False)
    new = fitting.fit_environment(scene, refs, **kw)
    old = fitting.fit_environment(scene, refs, init_iterations=0, energy_weight=0.0, **kw)
    e_new, e_old = fitting.compare_energy(new, truth), fitting.compare_energy(old, truth)
    assert e_old["top"] < 0.5, e_old                    # the lost sun of issue 23
    assert abs(e_new["top"] - 1) < 0.25 and abs(e_new["total"] - 1) < 0.25, e_new
    assert new.sun_texels >= 1 and old.sun_texels == 0
    rel = fitting.relight_compare("cube", new.rgba()[..., :3], "cube", truth, spp=32)
    assert abs(rel["mean_ratio"] - 1) < 0.15, rel
    # the result's own figures: energies, the views' light, the probe, in the summary
    e = new.energy
    assert abs(e["image_total"] - 1) < 0.1 and e["top"] > 0.5 * e["total"], e
    assert set(new.relit) >= {"mean_ratio", "rel_rmse", "floor"} and not old.relit == {}
    assert "brightest 0.1%" in new.summary() and "relit diffuse probe" in new.summary()


def test22_result_is_the_mean_of_the_last_iterates(variant_llvm_ad_rgb):
    """Polyak-Ruppert averaging (FitConfig.average): the result's texels are the
    exponential of the mean of the log texels of the last ``round(average x iterations)``
    iterates (here 5 of 10; the energy term's scale and the sun component off, so the
    texels are the map itself), and ``average=0`` gives the last iterate. Recorded by a
    callback after each step; float32 rounding of the sums only. Fails if the window is
    off by one, if the pre-step parameters are summed, or if the result ignores it."""
    scene = _scene([[0, 0, 4]])
    truth = _truth("latlong", 4)
    refs = _references(scene, "latlong", truth, spp=16)

    class Record:
        latents = []

        def after(self, it, state):
            self.latents.append(np.array(state.params["latent"], np.float64))

    kw = dict(form="latlong", resolution=4, spp=1, integrator="prb", iterations=10, lr=0.1,
              progress=False, energy_weight=0.0, init_iterations=0, relight_spp=0)
    for average, window in ((0.5, slice(5, 10)), (0.0, slice(9, 10))):
        rec = Record()
        rec.latents = []
        r = _fit(scene, refs, average=average, callbacks=[rec], **kw)
        want = np.exp(np.mean(rec.latents[window], 0)).reshape(r.texels.shape)
        assert np.allclose(r.texels, want, rtol=2e-6), np.abs(r.texels / want - 1).max()
        if average > 0:       # 1 spp: the iterates differ, so the window matters
            other = np.exp(np.mean(rec.latents[4:9], 0)).reshape(r.texels.shape)
            assert not np.allclose(r.texels, other, rtol=1e-4)


def test23_sun_component_leaves_out_emptied_rings(variant_llvm_ad_rgb):
    """FitProblem.set_sun: texels over SUN_CONTRAST x the median join the sun component
    part by part (parts connected across cube faces), except a part whose ring
    (adjacent texels outside it) has a median below SUN_RING x the median and whose
    peak the log map can reach (below SUN_REACH x the median): EM's answer to detail
    finer than a texel seen magnified (one bright texel, its neighbours emptied),
    which the log map fits under its prior. Suns in sky (two texels, one texel, one
    straddling a face edge) and a sun beyond reach with an emptied ring stay in."""
    from mirrorenv import fitting
    from mirrorenv.fitting.problem import SUN_REACH, SUN_RING
    prob = fitting.FitProblem(_scene([[0, 0, 4]]), [np.ones((RES, RES, 3), np.float32)],
                              fitting.FitConfig(form="cube", resolution=8))
    imp = np.ones((6, 8, 8, 3), np.float32)          # median 1
    sun, spike, low = 2 * SUN_REACH, 0.6 * SUN_REACH, 0.2 * SUN_RING

    def empty_ring(f, y, x):
        for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            imp[f, y + dy, x + dx] = low
    imp[4, 3:5, 3] = sun                             # a two-texel sun in sky
    imp[2, 4, 4] = spike                             # a one-texel sun in sky
    imp[0, 4, 4] = spike                             # EM's spike: its ring emptied
    empty_ring(0, 4, 4)
    imp[3, 4, 4] = sun                               # a compact sun beyond reach, ring emptied
    empty_ring(3, 4, 4)
    imp[1, 0, 0] = imp[1, 0, 1] = spike              # a part whose ring is half emptied ...
    imp[1, 1, 0] = imp[1, 1, 1] = imp[1, 0, 2] = low  # ... its other half across face edges
    prob.set_sun(imp)
    got = {tuple(int(v) for v in i) for i in np.argwhere(prob.sun_mask)}
    assert got == {(4, 3, 3), (4, 4, 3), (2, 4, 4), (3, 4, 4), (1, 0, 0), (1, 0, 1)}, got
    assert prob.sun_count == 6 and prob.sun[0, 4, 4].max() == 0


def test24_sun_component_is_read_at_its_texel(variant_llvm_ad_rgb):
    """The cached transport reads the sun component at the texel that contains each
    direction (a box over the texel, as the truth's texels are box averages): on 4000
    random directions `nearest_tap` of the cube's bilinear taps is the mapping's own
    containing texel (`cube_texel_index`) exactly; and a view rendered with the map
    and a sun is the sum of the two rendered alone (the renders are linear; float
    rounding only), the sun adding light only where its texel is seen."""
    import drjit as dr
    import mitsuba as mi
    import mirrorenv
    from mirrorenv import fitting
    from mirrorenv.forms import mapping
    from mirrorenv.fitting.transport import nearest_tap
    n = 4
    cube = fitting.forms.get("cube", n)
    d = np.random.default_rng(5).normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dv = mi.Vector3f(*(d[:, i].astype(np.float32) for i in range(3)))
    face, uv = mapping.cube_face_uv(mapping.local_to_cube(dv))
    want = np.array(mapping.cube_texel_index(face, uv, n)[0])
    assert np.array_equal(np.array(nearest_tap(cube.lookup_taps(dv))), want)

    scene = _scene([[0, 0, 4]])
    truth = _truth("cube", n)
    sc = fitting.build_fit_scene(mirrorenv.load_scene(scene), cube.emitter_dict(truth))
    c = fitting.ChainCache(sc, sc.sensors()[0], mi.load_dict({"type": "mirror"}), cube, 4, 3)
    sun = np.zeros_like(truth)
    t = int(np.bincount(np.array(c.nearest)).argmax())       # a texel the view sees
    sun.reshape(-1, 3)[t] = 50.0
    E, S = mi.TensorXf(truth), mi.TensorXf(sun)
    both = np.array(c.render_texels(E, S))
    apart = np.array(c.render_texels(E)) + np.array(c.render_texels(None, S))
    assert np.allclose(both, apart, rtol=1e-5, atol=1e-5)
    leaf = np.array(c.render_texels(None, S))
    hit = np.array(c.nearest) == t
    assert hit.any() and leaf.max() > 0
    # a one-texel sun read at its texel: every leaf's value is 50 or 0, never between
    vals = np.array(dr.gather(mi.Color3f, S.array, c.nearest)).T[:, 0]
    assert set(np.unique(vals)) <= {0.0, 50.0} and np.array_equal(vals > 0, hit)


def test25_point_suns_are_read_at_their_texel(variant_llvm_ad_rgb):
    """FitProblem.set_sun / lookup_parts: a part of the sun component at least
    SUN_POINT x its ring (light within its texels: a sun's disk) is read at its texel,
    a part of bright sky (3x its ring) bilinearly with the map; the two reads together
    hold the whole component (nothing lost or counted twice)."""
    from mirrorenv import fitting
    from mirrorenv.fitting.problem import SUN_CONTRAST, SUN_POINT
    prob = fitting.FitProblem(_scene([[0, 0, 4]]), [np.ones((RES, RES, 3), np.float32)],
                              fitting.FitConfig(form="cube", resolution=8))
    imp = np.ones((6, 8, 8, 3), np.float32)          # median 1
    imp[4, 4, 4] = 2 * SUN_POINT * SUN_CONTRAST      # a sun in its halo ...
    imp[4, 3:6, 3:6][[0, 0, 0, 1, 1, 2, 2, 2], [0, 1, 2, 0, 2, 0, 1, 2]] = SUN_CONTRAST
    imp[2, 2:6, 2:6] = 3 * SUN_CONTRAST              # ... bright sky in sky 3x dimmer
    imp[2, 1, 1:7] = imp[2, 6, 1:7] = imp[2, 1:7, 1] = imp[2, 1:7, 6] = SUN_CONTRAST
    prob.set_sun(imp)
    point = {tuple(int(v) for v in i) for i in np.argwhere(prob.sun_point)}
    assert point == {(4, 4, 4)}, point
    assert prob.sun_mask[2, 2:6, 2:6].all() and prob.sun_count == 17
    E = np.ones_like(imp)
    bil, pt = prob.lookup_parts(E, prob.sun)
    assert np.allclose(bil + pt, E + prob.sun) and pt[2].max() == 0 and bil[4, 4, 4].max() == 1
    assert prob.sun_lookup() == "nearest for 1 of 17 texels, bilinear the rest"
