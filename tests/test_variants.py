"""Every Mitsuba variant a user can pick with ``-m`` or ``mirrorenv.set_variant``: each
plugin either serves it or refuses it with one line naming the plugin and the variant
(mirrorenv/rendering/registry.py ``unserved_reason``); never a traceback. The BSDFs serve every
variant (stock path renders the scene everywhere); mirror and envmapping need an
unpolarized JIT variant."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from conftest import DATA, REPO

INTEGRATORS = ("mirror", "envmapping", "path")

#: A tiny scene that uses mirrorenv's plugins with a stock environment: glass (eta and
#: a dispersive material), blinnphong, a stock envmap; the integrator is a parameter.
SCENE = f"""<scene version="3.0.0">
    <default name="integrator" value="path"/>
    <integrator type="$integrator"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="2"/></sampler>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film>
    </sensor>
    <emitter type="envmap"><string name="filename" value="{DATA / 'hdri' / 'sunset.exr'}"/></emitter>
    <shape type="sphere"><point name="center" x="-1" y="0" z="0"/><float name="radius" value="0.8"/>
        <bsdf type="glass"><float name="eta" value="1.5"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1" y="0" z="0"/><float name="radius" value="0.8"/>
        <bsdf type="glass"><string name="eta" value="diamond"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><translate y="-0.8"/><scale value="4"/></transform>
        <bsdf type="blinnphong"><float name="kd" value="0.4"/><float name="ks" value="0.1"/></bsdf>
    </shape>
</scene>
"""

ONE_LINE = re.compile(r"^mirrorenv render: error: (?P<msg>[^\n]+)\n?$")


def _variants():
    import mitsuba as mi
    return list(mi.variants())


def _not_ported(integrator: str, variant: str) -> bool:
    """True while the integrator's file still builds radiance as ``mi.Color3f`` (the
    ``mi.Spectrum`` port of mirror and envmapping is done on other branches of issue
    12; this marker disappears with it and the test is then strict)."""
    if integrator == "path" or variant.endswith(("_rgb", "_polarized")) or variant.startswith(
            ("scalar", "cuda")):
        return False
    source = (REPO / "plugins" / "integrators" / f"{integrator}.py").read_text()
    return "mi.Color3f(" in source


def _expected(variant: str, integrator: str, cuda: bool) -> str:
    """What ``-m variant`` with ``integrator`` must give: "rendered" or the message."""
    if variant.startswith("cuda") and not cuda:
        return "no CUDA device"
    if integrator == "path":         # the BSDFs serve every variant, stock path too
        return "rendered"
    if variant.endswith("_polarized"):
        return (f"{integrator}: needs an unpolarized variant (llvm_ad_rgb, llvm_ad_mono, "
                f"llvm_ad_spectral or their cuda_ad_* twins), got {variant}")
    if variant.startswith("scalar"):
        return f"{integrator}: needs a JIT variant (llvm_ad_* or cuda_ad_*), got {variant}"
    return "rendered"


@pytest.mark.parametrize("variant", _variants())
def test01_every_variant_renders_or_refuses_in_one_line(cli, tmp_path, variant):
    # One process per call: the scene's integrator set with -D (each integrator) and
    # replaced with --integrator (mirror). Each call renders an image (exit 0, a file)
    # or prints one line on stderr and exits 1 without writing the output; a CUDA
    # variant without a device is refused before any plugin (one call).
    import drjit as dr
    scene = tmp_path / "scene.xml"
    scene.write_text(SCENE)
    cuda = dr.has_backend(dr.JitBackend.CUDA)
    calls = [["-D", f"integrator={i}"] for i in INTEGRATORS] + [["--integrator", "mirror"]]
    if variant.startswith("cuda") and not cuda:
        calls = calls[:1]
    problems, pending = [], []
    for how in calls:
        integrator = how[1].split("=")[-1]
        out = tmp_path / f"{integrator}.png"
        out.unlink(missing_ok=True)
        r = cli("render", scene, "-o", out, "-m", variant, "--spp", "1", "-q", *how, timeout=300)
        what = f"{variant} {' '.join(how)}: rc={r.returncode} stderr={r.stderr[-600:]!r}"
        if r.returncode == 0 and out.is_file() and out.stat().st_size > 0 \
                and "Traceback" not in r.stderr:
            got = "rendered"
        elif r.returncode == 1 and ONE_LINE.match(r.stderr) and not out.exists():
            got = ONE_LINE.match(r.stderr)["msg"]
        else:
            got = None
        expected = _expected(variant, integrator, cuda)
        if got is None or expected not in got or (expected == "rendered") != (got == "rendered"):
            (pending if _not_ported(integrator, variant) else problems).append(
                f"expected {expected!r}, got {got!r}: {what}")
    assert not problems, "\n".join(problems)
    if pending:
        pytest.xfail("not yet on mi.Spectrum in this branch: " + "; ".join(p[:120] for p in pending))


def test02_api_raises_mirrorenv_error():
    # The same refusals through the Python API, as MirrorenvError (one line).
    import subprocess
    import sys
    code = ("import mirrorenv\n"
            "from mirrorenv import MirrorenvError\n"
            "for v, integ in (('scalar_rgb', 'mirror'), ('llvm_ad_spectral_polarized', 'path')):\n"
            "    try:\n"
            "        mirrorenv.render('scenes/refraction.xml', variant=v, integrator=integ,\n"
            "                         spp=1, defines={'res': 8})\n"
            "    except MirrorenvError as e:\n"
            "        print(type(e).__name__, '|', e)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stdout.splitlines() if l.startswith("MirrorenvError |")]
    assert len(lines) == 2, r.stdout
    assert lines[0] == ("MirrorenvError | mirror: needs a JIT variant (llvm_ad_* or cuda_ad_*), "
                        "got scalar_rgb")
    # (The scene's own integrator, mirror, is refused even when --integrator replaces
    # it: the scene is loaded first. Its glass serves polarized variants.)
    assert lines[1] == ("MirrorenvError | mirror: needs an unpolarized variant (llvm_ad_rgb, "
                        "llvm_ad_mono, llvm_ad_spectral or their cuda_ad_* twins), got "
                        "llvm_ad_spectral_polarized")


def test03_mi_ad_follows_the_variant():
    # The cause of "scene: has no integrator" and the isinstance assertion in mono and
    # spectral variants: `import mitsuba.ad` kept the first variant's ADIntegrator. After
    # set_variant, mirrorenv's integrators derive from the active variant's classes and
    # the scene keeps them.
    import subprocess
    import sys
    code = ("import mirrorenv, mitsuba as mi\n"
            "for v in ('llvm_ad_rgb', 'llvm_ad_mono', 'llvm_ad_spectral', 'llvm_ad_rgb'):\n"
            "    mirrorenv.set_variant(v)\n"
            "    i = mi.load_dict({'type': 'mirror'})\n"
            "    s = mi.load_string('<scene version=\"3.0.0\"><integrator type=\"envmapping\"/></scene>')\n"
            "    print(v, isinstance(i, mi.Integrator), s.integrator() is not None,\n"
            "          mi.ad.common.ADIntegrator.__mro__[1] is mi.CppADIntegrator)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert [l.split() for l in r.stdout.splitlines()] == [
        [v, "True", "True", "True"] for v in ("llvm_ad_rgb", "llvm_ad_mono", "llvm_ad_spectral",
                                             "llvm_ad_rgb")]
