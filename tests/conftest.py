"""Variant fixtures, as in Mitsuba's own test suite.

``variant_llvm_ad_rgb`` always runs; ``variant_cuda_ad_rgb`` only where a CUDA device
exists (skipped otherwise). ``variants_all_ad_rgb`` is parametrized over the RGB variants
available here, ``variants_all`` over the RGB, monochrome and spectral JIT variants
(``llvm_ad_{rgb,mono,spectral}`` and, with a CUDA device, their ``cuda_ad_*`` twins).
``MIRRORENV_TEST_VARIANTS=cuda_ad_rgb`` (comma-separated) restricts the parametrized
fixtures, e.g. to run the whole suite on a GPU. Each fixture sets the
variant, registers mirrorenv's plugins for it and, after the test, restores Dr.Jit's
flags and releases cached memory so that tests do not leak state into each other.
"""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mirrorenv  # noqa: F401  (selects a usable LLVM before drjit is imported)

# pytest-xdist's workers run with SIGINT ignored, and a child inherits an ignored
# signal across exec: the commands that tests interrupt (Ctrl-C: exit 130, one line)
# must get it as a terminal gives it.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"
DATA = REPO / "mirrorenv" / "data"


def _available_variants(colours=("rgb",)) -> list[str]:
    import drjit as dr
    out = [f"llvm_ad_{c}" for c in colours]
    try:
        if dr.has_backend(dr.JitBackend.CUDA):
            out += [f"cuda_ad_{c}" for c in colours]
    except Exception:
        pass
    wanted = os.environ.get("MIRRORENV_TEST_VARIANTS")
    if wanted:
        out = [v for v in out if v in wanted.split(",")]
    return out


def _use_variant(variant: str):
    import drjit as dr
    import mitsuba as mi
    import mirrorenv
    if variant.startswith("cuda") and not dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("no CUDA device")
    mirrorenv.set_variant(variant)
    flags = {f: dr.flag(f) for f in dr.JitFlag.__members__.values()}
    yield variant
    for f, v in flags.items():
        if dr.flag(f) != v:
            dr.set_flag(f, v)
    gc.collect()
    gc.collect()
    dr.sync_thread()
    dr.flush_malloc_cache()


@pytest.fixture(autouse=True)
def _restore_variant():
    """Put back the variant active before each test: a test without a variant fixture
    renders in the active one, which must not depend on the tests that ran before it
    (a test that switches variants itself, test_glass's per-variant loops, left
    ``llvm_ad_mono`` active for test_mitsuba_cli)."""
    import mitsuba as mi
    import mirrorenv
    before = mi.variant()
    yield
    if before and mi.variant() != before:
        mirrorenv.set_variant(before)


@pytest.fixture
def variant_llvm_ad_rgb():
    yield from _use_variant("llvm_ad_rgb")


@pytest.fixture
def variant_llvm_ad_spectral():
    yield from _use_variant("llvm_ad_spectral")


@pytest.fixture(params=["llvm_ad_rgb", "llvm_ad_spectral"])
def variants_rgb_spectral(request):
    """The two variants in which a dispersive glass splits its lanes (channels, hero
    wavelengths)."""
    yield from _use_variant(request.param)


@pytest.fixture
def variant_cuda_ad_rgb():
    yield from _use_variant("cuda_ad_rgb")


@pytest.fixture(params=_available_variants())
def variants_all_ad_rgb(request):
    yield from _use_variant(request.param)


@pytest.fixture(params=_available_variants(("rgb", "mono", "spectral")))
def variants_all(request):
    """Every JIT variant a plugin serves: RGB, monochrome and spectral."""
    yield from _use_variant(request.param)


def run_cli(*args, cwd=None, env=None, timeout=600) -> subprocess.CompletedProcess:
    """Run ``python -m mirrorenv ARGS`` as a subprocess; returns the completed process."""
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "mirrorenv", *map(str, args)], cwd=cwd or REPO,
                          env=e, capture_output=True, text=True, timeout=timeout)


_CLI_WORKER = r"""
import ctypes, json, os, sys, tempfile
cases = json.load(open(sys.argv[1]))
import mirrorenv.cli
libc = ctypes.CDLL(None)
results = []
for case in cases:
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    saved = [os.dup(1), os.dup(2)]
    sys.stdout.flush(); sys.stderr.flush()
    os.dup2(files[0].fileno(), 1); os.dup2(files[1].fileno(), 2)
    try:
        rc = mirrorenv.cli.main(case["argv"])
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 1
    except BaseException as e:       # a failure of the CLI's own handling
        import traceback
        traceback.print_exc()
        rc = -1
    sys.stdout.flush(); sys.stderr.flush(); libc.fflush(None)
    os.dup2(saved[0], 1); os.dup2(saved[1], 2)
    for fd in saved:
        os.close(fd)
    out = []
    for f in files:
        f.seek(0)
        out.append(f.read().decode("utf-8", "replace"))
        f.close()
    results.append({"rc": rc, "stdout": out[0], "stderr": out[1]})
json.dump(results, open(sys.argv[2], "w"))
"""


def run_cli_cases(argvs, cwd=None, timeout=900) -> list[subprocess.CompletedProcess]:
    """Run ``mirrorenv ARGV`` for each of ``argvs`` (lists of str or paths) in one fresh
    process, one after the other through ``mirrorenv.cli.main`` with file descriptors
    1 and 2 captured per case (C++ output included): a real process and the real
    streams, with Python's start-up and the plugin registration paid once (a command
    in its own process is ~1 s of start-up). Returns one ``CompletedProcess`` per case
    (``returncode``, ``stdout``, ``stderr``). For cases that fail before any render (bad
    input): state a render leaves (a variant, ``-t``) carries over to the next case."""
    import json
    import tempfile
    argvs = [[str(a) for a in argv] for argv in argvs]
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        (d / "cases.json").write_text(json.dumps([{"argv": argv} for argv in argvs]))
        (d / "worker.py").write_text(_CLI_WORKER)
        res = subprocess.run([sys.executable, str(d / "worker.py"), str(d / "cases.json"),
                              str(d / "results.json")], cwd=cwd or REPO, capture_output=True,
                             text=True, timeout=timeout)
        assert res.returncode == 0, res.stdout + res.stderr
        results = json.loads((d / "results.json").read_text())
    return [subprocess.CompletedProcess(["mirrorenv", *argv], r["rc"], r["stdout"], r["stderr"])
            for argv, r in zip(argvs, results)]


@pytest.fixture
def cli():
    """The :func:`run_cli` helper as a fixture."""
    return run_cli


def assert_renders_like_envmap(latlong, emitter: dict, scene, spp: int = 64, res: int = 48):
    """``emitter`` (a dict holding the environment of the lat-long ``latlong``, another
    form) renders under stock ``path`` like stock ``envmap`` on ``latlong``:
    ``scene(emitter, "path", res=, max_depth=)`` builds the test scene. Compared in 4x4
    pixel blocks (averaging the noise down by 4): the mean difference stays within 1.5x
    the noise measured between two ``envmap`` renders plus 3 % of the mean (the
    resampling into the other form blurs a mirror's reflection by about a texel), and
    the means agree to 2 %."""
    import mitsuba as mi
    import numpy as np

    def render(em, seed):
        img = np.array(mi.render(scene(em, "path", res=res, max_depth=4), spp=spp, seed=seed))
        return img.reshape(res // 4, 4, res // 4, 4, 3).mean(axis=(1, 3))

    env = {"type": "envmap", "bitmap": mi.Bitmap(latlong)}
    a, b = render(env, 1), render(env, 2)
    c = render(emitter, 3)
    noise = np.abs(a - b).mean()
    err = np.abs(c - a).mean()
    assert err < 1.5 * noise + 0.03 * a.mean(), (err, noise, a.mean())
    assert abs(c.mean() / a.mean() - 1) < 0.02


def check_direction_sampling(em, n: int = 100000, seed: int = 1):
    """The checks every environment emitter's sampler passes: ``sample_direction``'s pdf
    equals ``pdf_direction``'s, its weight is ``eval / pdf`` (float32: 1e-4), and the
    pdf integrates to 1 over the sphere (mean over uniform directions x 4 pi, within 3
    sigma measured from the same samples). Returns ``(it, ds, e, p, rng)``: the
    interaction, the ``n`` samples, their radiance and pdf, and the random stream (left
    where the checks left it), for a plugin's own further checks."""
    import drjit as dr
    import mitsuba as mi
    rng = np.random.default_rng(seed)
    it = dr.zeros(mi.Interaction3f)
    ds, w = em.sample_direction(it, mi.Point2f(rng.random(n), rng.random(n)))
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = -ds.d
    e, p = np.array(em.eval(si)), np.array(em.pdf_direction(it, ds))
    np.testing.assert_allclose(np.array(ds.pdf), p, rtol=1e-6)
    np.testing.assert_allclose(np.array(w), e / p, rtol=1e-4, atol=1e-6)
    d = rng.normal(size=(400000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ds2 = dr.zeros(mi.DirectionSample3f, len(d))
    ds2.d = mi.Vector3f(d[:, 0], d[:, 1], d[:, 2])
    q = np.array(em.pdf_direction(it, ds2)) * 4 * np.pi
    assert abs(q.mean() - 1) < 3 * q.std() / np.sqrt(len(q))
    return it, ds, e, p, rng
