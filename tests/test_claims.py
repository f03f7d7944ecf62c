"""What the README says about differentiable renders, checked: gradients to the
environment's texels (mirrorenv's ``cubemap``) flow under `mirror` and stock `prb`; gradients to glass's `eta`
need `mirror` (stock `prb` raises Mitsuba's "not attached to the AD graph" error). If
Mitsuba's `prb` learns to carry them, test02 fails and the README must say so."""

from __future__ import annotations

import numpy as np
import pytest


def _ball(bsdf: dict) -> dict:
    import mitsuba as mi
    return {"type": "scene",
            "sensor": {"type": "perspective", "fov": 30,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0],
                                                                  up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": 16, "height": 16,
                                "rfilter": {"type": "box"}}},
            "ball": {"type": "sphere", "bsdf": bsdf},
            "env": {"type": "envmap", "filename": "hdri/courtyard.exr"}}


def _grad(scene_dict: dict, key: str, integrator: dict, seed: int = 1):
    import drjit as dr
    import mitsuba as mi
    import mirrorenv
    scene = mirrorenv.load_scene(scene_dict)
    params = mi.traverse(scene)
    dr.enable_grad(params[key])
    params.update()
    img = mi.render(scene, params, integrator=mi.load_dict(integrator), spp=4, seed=seed)
    dr.backward(dr.mean(img, axis=None))
    return np.array(dr.grad(params[key])), scene


def _mean(scene_dict: dict, integrator: dict, seed: int = 1) -> float:
    import mirrorenv
    img = mirrorenv.render(scene_dict, integrator=integrator["type"], spp=4, seed=seed,
                           numpy=True, progress=False)
    return float(img.mean())


@pytest.mark.parametrize("integrator", ["mirror", "prb"])
def test01_texel_gradients_under_mirror_and_prb(variant_llvm_ad_rgb, integrator):
    # Every pixel sees the map, directly or in a perfect mirror ball, through bilinear
    # weights that sum to 1: the mean pixel is a convex combination of texels, so its
    # gradient is non-negative and sums to exactly 1 (float32 sums: 1e-4).
    ball = _ball({"type": "conductor", "material": "none"})
    ball["env"] = {"type": "cubemap", "filename": "envmaps/courtyard_cross.exr"}
    g, _ = _grad(ball, "env.data", {"type": integrator})
    assert g.shape[0] == 6 and np.all(np.isfinite(g)) and g.min() >= 0
    assert g.sum() == pytest.approx(1.0, abs=1e-4)


def test02_eta_gradients_raise_under_stock_prb(variant_llvm_ad_rgb):
    with pytest.raises(RuntimeError, match="while_loop"):
        _grad(_ball({"type": "glass", "eta": 1.5}), "ball.bsdf.eta", {"type": "prb"})


def test03_eta_gradients_flow_under_mirror(variant_llvm_ad_rgb):
    # The glass ball's mean pixel as a function of eta: mirror's AD gradient is finite,
    # non-zero and has the sign of the central difference of the same renders (same
    # seed, h = 0.02). The magnitudes need not agree at 4 spp: eta also moves
    # total-internal-reflection boundaries, a discontinuity AD does not see
    # (eta is flagged Discontinuous), so only the sign is a property of the claim.
    g, _ = _grad(_ball({"type": "glass", "eta": 1.5}), "ball.bsdf.eta", {"type": "mirror"})
    assert g.shape == (1,) and np.isfinite(g[0]) and abs(g[0]) > 1e-3
    h = 0.02
    fd = (_mean(_ball({"type": "glass", "eta": 1.5 + h}), {"type": "mirror"})
          - _mean(_ball({"type": "glass", "eta": 1.5 - h}), {"type": "mirror"})) / (2 * h)
    assert np.sign(fd) == np.sign(g[0]), (g, fd)


def test04_a_variant_switch_registers_the_plugins():
    # What docs/guide/xml_scenes.md says: after `import mirrorenv`, Mitsuba's own
    # mi.set_variant registers the plugins for the new variant (a fresh process: no
    # fixture has switched for it).
    import subprocess
    import sys
    code = ("import mirrorenv, mitsuba as mi\n"
            "mi.set_variant('llvm_ad_mono')\n"
            "print(type(mi.load_dict({'type': 'mirror', 'max_depth': 3})).__module__)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "_llvm_ad_mono.integrators.mirror" in r.stdout
