"""The viewer's page in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``, installed by setup.sh) driven through Selenium, against a real
``mirrorenv view`` server on 127.0.0.1.

Truths: a drag orbits the camera (the image changes, and only after the drag); the
frame the page shows when the camera is still is ``mirrorenv render`` of the view it
exports: the same 8-bit pixels for ``envmapping``'s first deterministic pass, and,
for ``mirror``'s accumulated passes, a difference to an independent render no larger
than between two independent renders (Monte Carlo error only); switching renderer and
environment from the controls renders them; a bad setting is an error line in the page
and the page goes on.

``MIRRORENV_WRITE_PREVIEW=1`` also writes the screenshot to scenes/previews/viewer.png
(the gallery's picture).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, run_cli

webdriver = pytest.importorskip("selenium.webdriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER),
                                reason="needs Debian's chromium and chromium-driver (setup.sh)")

import mirrorenv

#: Tiny frames for the tests; the gallery's screenshot (MIRRORENV_WRITE_PREVIEW=1) at 320 x 240.
PREVIEW = bool(os.environ.get("MIRRORENV_WRITE_PREVIEW"))
W, H = (320, 240) if PREVIEW else (64, 48)


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("viewer-export")


@pytest.fixture(scope="module")
def server(export_dir):
    p = subprocess.Popen([sys.executable, "-m", "mirrorenv", "view", "teapot", "--port", "0",
                          "--host", "127.0.0.1", "--width", str(W), "--height", str(H),
                          "--export-dir", str(export_dir), "--max-spp", "1"],
                         cwd=REPO, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    line = p.stdout.readline()
    m = re.search(r"http://127\.0\.0\.1:\d+/", line)
    if not m:
        p.kill()
        raise AssertionError(f"no address: {line!r} {p.stderr.read()}")
    yield m.group(0)
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=30)


@pytest.fixture(scope="module")
def browser():
    from selenium.webdriver.chrome.service import Service
    o = webdriver.ChromeOptions()
    o.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=900,1000", "--force-color-profile=srgb", "--proxy-server=direct://",
              "--proxy-bypass-list=*"):
        o.add_argument(a)
    d = webdriver.Chrome(options=o, service=Service(CHROMEDRIVER))
    yield d
    d.quit()


def _state(d):
    return d.execute_script("""const s = window.mirrorenvViewer; return s && {frames: s.frames,
        last: s.last, errors: s.errors, files: s.files, status: s.status && s.status.settings};""")


def _wait(d, cond, timeout=60.0, what="condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        st = _state(d)
        if st and cond(st):
            return st
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}: {_state(d)}")


def _final(st, spp=None):
    last = st["last"]
    return bool(last and last["final"] and (spp is None or last["spp"] == spp))


def _pixels(d) -> np.ndarray:
    """The canvas's pixels ``(H, W, 3)`` uint8, as drawn."""
    data = d.execute_script("""const c = document.getElementById('view');
        const a = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let t = ""; for (let i = 0; i < a.length; i += 8192) t += String.fromCharCode.apply(null, a.subarray(i, i + 8192));
        return [c.width, c.height, btoa(t)];""")
    import base64
    w, h, b64 = data
    return np.frombuffer(base64.b64decode(b64), np.uint8).reshape(h, w, 4)[..., :3]


def _set(d, **settings):
    import json
    d.execute_script(f"window.mirrorenvViewer.send({{type: 'set', settings: {json.dumps(settings)}}});")


@pytest.fixture(scope="module")
def page(server, browser):
    # A setting in the page's address is sent like any other (validated by the server).
    browser.get(server + "?exposure=0.5")
    _wait(browser, lambda s: _final(s, 1) and s["status"] and s["status"]["exposure"] == 0.5,
          what="the first final frame")
    _set(browser, exposure=0.0)
    _wait(browser, lambda s: s["status"]["exposure"] == 0.0 and s["last"]["exposure"] == 0.0)
    return browser


def test01_page_loads_and_shows_its_status(page):
    text = page.find_element("id", "status").text
    for word in ("frames/s", "spp", "EV", "clip", "latency"):
        assert word in text, text
    names = {e.get_attribute("name") for e in page.find_elements("css selector", "select")}
    assert {"renderer", "compare", "environment", "form", "tonemap", "filter"} <= names
    assert _pixels(page).shape == (H, W, 3)


def test02_drag_orbits_the_camera(page):
    from selenium.webdriver.common.action_chains import ActionChains
    before = _pixels(page)
    version = _state(page)["last"]["version"]
    time.sleep(0.3)
    assert np.array_equal(_pixels(page), before)            # still camera: still image
    canvas = page.find_element("id", "view")
    ActionChains(page).click_and_hold(canvas).move_by_offset(40, 0).release().perform()
    st = _wait(page, lambda s: s["last"]["version"] > version and _final(s), what="a new view")
    after = _pixels(page)
    # 40 px at 0.4 degree per px: a 16-degree turn moves the teapot's silhouette and
    # its reflections over many pixels (the sRGB mean difference is well above 1/255).
    assert np.abs(after.astype(int) - before.astype(int)).mean() > 2.0
    assert st["last"]["input"] > 0                          # the frame says which input it shows


def _export(page):
    page.find_element("name", "save").click()
    st = _wait(page, lambda s: s["files"] and "scene" in s["files"],
               what="the exported files")
    return st["files"]


def test03_still_envmapping_frame_is_mirrorenv_render_of_the_export(page, tmp_path):
    _set(page, renderer="envmapping-fragment", max_spp=1)
    _wait(page, lambda s: s["status"]["renderer"] == "envmapping-fragment" and _final(s, 1))
    page.execute_script("window.mirrorenvViewer.files = null;")
    files = _export(page)
    shown = _pixels(page)
    out = tmp_path / "ref.png"
    r = run_cli("render", files["scene"], "-o", out, "--spp", "1", "--seed", "0", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ref = np.asarray(mirrorenv.read_image(out))            # PNG: sRGB decoded to linear
    from PIL import Image
    ref8 = np.asarray(Image.open(out).convert("RGB"))
    # The same deterministic pass, tone mapped and quantized the same way: equal pixels.
    assert ref.shape[:2] == (H, W)
    assert np.array_equal(shown, ref8)
    assert np.array_equal(np.asarray(Image.open(files["png"]).convert("RGB")), ref8)


def test04_still_mirror_frame_is_within_monte_carlo_error(page, tmp_path):
    spp = 16
    _set(page, renderer="mirror", max_spp=spp)
    _wait(page, lambda s: s["status"]["renderer"] == "mirror" and _final(s, spp), timeout=90)
    page.execute_script("window.mirrorenvViewer.files = null;")
    files = _export(page)
    shown = mirrorenv.read_image(files["exr"])[..., :3]       # the frame shown, linear
    from PIL import Image
    assert np.array_equal(_pixels(page), np.asarray(Image.open(files["png"]).convert("RGB")))
    # Exactly: the frame is the mean of the passes `mirrorenv render --spp 1 --seed k`
    # of the export, k = 0 .. 15 (float32 sums in another order: ~1e-7 relative).
    passes = [mirrorenv.render(files["scene"], spp=1, seed=k, numpy=True, progress=False)[..., :3]
              for k in range(spp)]
    assert np.allclose(shown, np.mean(passes, axis=0), rtol=1e-5, atol=1e-6)
    # (test03 renders the export with the command; here in-process, the same function.)
    refs = [mirrorenv.render(files["scene"], spp=spp, seed=seed, numpy=True, progress=False)[..., :3]
            for seed in (1000, 2000)]        # independent of the viewer's seeds 0..15
    # Two independent 16-spp renders differ by Monte Carlo noise alone; the viewer's
    # frame against one of them must differ no more. The noise is heavy-tailed (rare
    # bright samples of the environment through the plastic's diffuse lobe: the RMS of
    # the same comparison varies 0.13-0.9 between seed sets), so the test compares
    # quantiles of |difference|: with 64 x 48 x 3 values each is known to a few per cent,
    # and a wrong camera, environment or accumulation moves them many times more.
    d_viewer = np.abs(shown - refs[0]).ravel()
    d_noise = np.abs(refs[1] - refs[0]).ravel()
    for q in (0.5, 0.9):
        a, b = np.quantile(d_viewer, q), np.quantile(d_noise, q)
        assert b > 0 and 0.75 * b < a < 1.25 * b, (q, a, b)


def _changed(page, act, timeout=90):
    """Do ``act()`` and wait for the final frame of the view it asks for."""
    v = _state(page)["last"]["version"]
    act()
    return _wait(page, lambda s: s["last"]["version"] > v and _final(s), timeout=timeout,
                 what="the new view")


def test05_switch_renderer_and_environment_from_the_controls(page, tmp_path):
    from selenium.webdriver.support.ui import Select
    before = _pixels(page)
    pick = lambda name, value: lambda: Select(page.find_element("name", name)).select_by_value(value)
    st = _changed(page, pick("renderer", "raster-fragment"))
    assert st["status"]["renderer"] == "raster-fragment" and st["last"]["spp"] == 0
    raster = _pixels(page)
    # OpenGL against 16 spp of ray tracing: the same teapot, shaded alike, not the same
    # pixels (the rasterizer's reflections miss the teapot itself).
    assert 0.0 < np.abs(raster.astype(int) - before.astype(int)).mean() < 40.0
    _changed(page, pick("environment", "courtyard"))
    _changed(page, pick("form", "cube"))
    courtyard = _pixels(page)
    # Another environment (the courtyard instead of the room) changes every reflection
    # and the background.
    assert np.abs(courtyard.astype(int) - raster.astype(int)).mean() > 5.0
    assert not _state(page)["errors"]
    page.save_screenshot(str(tmp_path / "page.png"))
    assert (tmp_path / "page.png").stat().st_size > 1000


def test06_bad_setting_is_an_error_line_and_the_page_goes_on(page):
    n = _state(page)["frames"]
    _set(page, renderer="pathtracer")
    st = _wait(page, lambda s: s["errors"], what="an error")
    assert st["errors"][-1].startswith("renderer: must be one of")
    assert page.find_element("id", "error").text == st["errors"][-1]
    _set(page, exposure=1.5)
    _wait(page, lambda s: s["frames"] > n and s["status"]["exposure"] == 1.5)
    assert "1.5 EV" in page.find_element("id", "status").text


def test07_split_view_screenshot(page, tmp_path):
    """The lecture's comparison: ray tracing left, environment mapping right. The left
    part of the split frame is the ``mirror`` image, the right part ``envmapping``'s."""
    _changed(page, lambda: _set(page, renderer="mirror", compare="envmapping-fragment",
                                compare_mode="split", split=0.5, environment="scene",
                                form="latlong", exposure=0.0, max_spp=32 if PREVIEW else 2))
    split = _pixels(page)
    k = W // 2
    assert np.all(split[:, k - 1] == 255)                   # the split line
    _changed(page, lambda: _set(page, compare=None))
    mirror = _pixels(page)
    # The same deterministic passes: the left half is the mirror frame's, exactly.
    assert np.array_equal(split[:, :k - 1], mirror[:, :k - 1])
    _changed(page, lambda: _set(page, compare="envmapping-fragment"))
    shot = tmp_path / "viewer.png"
    page.find_element("css selector", ".mev").screenshot(str(shot))
    assert shot.stat().st_size > 1000
    if PREVIEW:
        shutil.copyfile(shot, REPO / "scenes" / "previews" / "viewer.png")
