"""The viewer's renderer core, its server and ``mirrorenv view`` (without a browser;
tests/test_viewer_browser.py drives the page in Chromium).

Truths: the camera starts at the scene's sensor and orbits its target on a sphere (a
rotation about the up axis keeps the distance and the height); the exported scene
renders, through ``mirrorenv render``, bit for bit what the viewer shows (the same
deterministic pass); bad values are refused naming the parameter and change nothing;
the server answers only its own assets and the bundled files, every other path 404,
keeps running after bad messages, and binds loopback only (every server here does).
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from conftest import REPO, run_cli

pytest.importorskip("aiohttp")

import mirrorenv
from mirrorenv.runtime.errors import MirrorenvError

W, H = 48, 36          # tiny: each render is a few milliseconds


@pytest.fixture(scope="module")
def core():
    from mirrorenv.viewer.core import ViewerCore
    c = ViewerCore("teapot", width=W, height=H, max_spp=4)
    yield c
    c.close()


def _settle(core):
    """Step until the view is final; returns the last frame."""
    last = None
    for _ in range(1000):
        f = core.step()
        if f is None:
            return last
        last = f
    raise AssertionError("the view never became final")


def test01_camera_starts_at_the_sensor_and_orbits_its_target(core):
    from mirrorenv.rendering.views import frame, look_at
    # The scene's own <lookat origin=... target=...>, read from the file.
    import xml.etree.ElementTree as ET
    from conftest import SCENES
    lookat = ET.parse(SCENES / "teapot.xml").find(".//sensor//lookat")
    origin = np.array([float(x) for x in lookat.get("origin").split(",")])
    target_xml = [float(x) for x in lookat.get("target").split(",")]
    m = core.home.to_world()
    o, forward, _ = frame(m)
    # float32 matrix entries: |origin| ~ 13, so ~1e-6 relative.
    assert np.allclose(o, origin, atol=1e-5)
    want = look_at(origin, target_xml)
    assert np.allclose(forward, want[:3, 2], atol=1e-6)       # looks where the sensor looks
    c = core.home.__class__(**vars(core.home))
    target = c.target.copy()
    o1 = c.origin()                    # (the file's origin through a float32 matrix)
    c.orbit(90.0, 0.0)
    o2 = c.origin()
    # A quarter turn about +Y through the target: same distance, same height, the
    # horizontal offset turned by 90 degrees.
    r1, r2 = o1 - target, o2 - target
    assert math.isclose(np.linalg.norm(r2), np.linalg.norm(r1), rel_tol=1e-9)
    assert math.isclose(r2[1], r1[1], abs_tol=1e-9)
    assert abs(np.dot(r1[[0, 2]], r2[[0, 2]])) < 1e-9 * np.dot(r1, r1)
    c.orbit(0.0, 500.0)
    assert c.pitch <= 89.0                                    # kept off the pole


def test02_export_renders_exactly_what_the_viewer_shows(core, tmp_path):
    """The first refined envmapping frame is one deterministic pass (seed 0, 1 spp);
    ``mirrorenv render`` of the exported scene at --spp 1 --seed 0 is the same pass:
    identical floats, in another process."""
    core.update(renderer="envmapping-fragment", environment="courtyard", form="cube",
                rotation=30.0, max_spp=1)
    core.orbit(25.0, 10.0)
    f = _settle(core)
    assert f.final and f.spp == 1
    files = core.export(tmp_path, frame=f)
    assert set(files) == {"sensor", "scene", "exr", "png"}
    assert "<sensor" in open(files["sensor"]).read()
    out = tmp_path / "ref.exr"
    r = run_cli("render", files["scene"], "-o", out, "--spp", "1", "--seed", "0", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ref = mirrorenv.read_image(out)[..., :3]
    assert ref.shape == (H, W, 3)
    assert np.array_equal(ref, f.image)
    assert np.array_equal(mirrorenv.read_image(files["exr"])[..., :3], f.image)


def test03_progressive_passes_accumulate_and_a_move_restarts(core):
    core.update(renderer="mirror", environment="scene", form="latlong", rotation=0.0, max_spp=3)
    first = core.step()
    assert first.kind == "preview" and first.spp == 0 and not first.final
    spps = [core.step().spp for _ in range(3)]
    assert spps == [1, 2, 3]
    assert core.step() is None                    # final: nothing more to do
    core.update(max_spp=5)                        # a higher limit goes on, from 3
    assert [core.step().spp for _ in range(2)] == [4, 5]
    core.orbit(5.0, 0.0)
    again = core.step()
    assert again.kind == "preview" and again.spp == 0
    core.update(exposure=1.0)                     # display only: no new render
    f = core.step()
    assert f.kind == "refine" and f.spp == 1


def test04_split_and_difference_views(core):
    core.update(renderer="envmapping-fragment", compare="envmapping-vertex",
                compare_mode="difference", max_spp=1, exposure=0.0)
    d = _settle(core)
    a, b = (ch.image for ch in core._channels)
    assert np.array_equal(d.image, np.abs(a - b))
    # Rays that miss the teapot see the environment the same way in both (same seed,
    # same sample positions): exactly zero there; on the teapot the per-vertex lookup
    # differs (the environment varies inside each triangle).
    zero = np.all(d.image == 0.0, axis=-1)
    assert 0.2 < zero.mean() < 0.95, zero.mean()
    core.update(compare_mode="split", split=0.25)
    s = core.step()
    k = round(0.25 * W)
    assert np.array_equal(s.image[:, :k], a[:, :k]) and np.array_equal(s.image[:, k:], b[:, k:])
    core.update(compare=None)


@pytest.mark.parametrize("bad, name", [
    ({"renderer": "pathtracer"}, "renderer"), ({"rotation": "nan"}, "rotation"),
    ({"rotation": 1e9}, "rotation"), ({"eta": 0.5}, "eta"), ({"exposure": True}, "exposure"),
    ({"max_depth": 2.5}, "max_depth"), ({"tonemap": "filmic"}, "tonemap"),
    ({"environment": "../../etc/passwd"}, "environment"), ({"defines": {"res": "9"}}, "define 'res'"),
    ({"defines": {"ior": "<x/>"}}, "define 'ior'"), ({"defines": {"nope": "1"}}, "define 'nope'"),
    ({"max_spp": 0}, "max_spp"), ({"secret": 1}, "secret"), ({"filter": "trilinear"}, "filter"),
    ({"form": "octahedral"}, "form"),
])
def test05_bad_settings_are_refused_naming_them(core, bad, name):
    before = (dict(core.settings), dict(core.defines), core.version)
    with pytest.raises(MirrorenvError, match=f"^{name}"):
        core.update(**bad)
    assert (core.settings, core.defines, core.version) == before


def test06_sizes_are_guarded(monkeypatch):
    from mirrorenv.viewer.core import ViewerCore
    with pytest.raises(MirrorenvError, match="^width"):
        ViewerCore("teapot", width=100000, height=10)
    # The resource guard (mirrorenv.runtime.resources) refuses what cannot fit: a
    # 1024 x 1024 film needs tens of MiB, more than a 1 MiB limit.
    monkeypatch.setenv("MIRRORENV_MEMORY_LIMIT", "1M")
    with pytest.raises(MirrorenvError, match="memory"):
        ViewerCore("teapot", width=1024, height=1024)


# ------------------------------------------------------------------ the server


@pytest.fixture(scope="module")
def server():
    from mirrorenv.viewer.core import ViewerCore
    from mirrorenv.viewer.server import Server, _serve
    srv = Server(lambda: ViewerCore("teapot", width=W, height=H, max_spp=2))
    srv.session.start()
    srv.session.wait_ready()
    stop = threading.Event()
    ready = threading.Event()
    t = threading.Thread(target=lambda: asyncio.run(_serve(srv, "127.0.0.1", 0, lambda u: ready.set(), stop)),
                         daemon=True)
    t.start()
    assert ready.wait(30)
    yield srv
    stop.set()
    t.join(10)
    srv.session.stop()


def _get(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, b""


def test07_only_assets_and_bundled_files_are_served(server):
    from mirrorenv.data import HDRI_DIR
    from mirrorenv.viewer.server import STATIC_DIR
    base = server.url
    assert server.url.startswith("http://127.0.0.1:")
    status, body = _get(base)
    assert status == 200 and b"viewer.js" in body
    status, body = _get(base + "static/viewer.js")
    assert status == 200 and body == (STATIC_DIR / "viewer.js").read_bytes()
    status, body = _get(base + "data/hdri/courtyard.exr")
    assert status == 200 and body == (HDRI_DIR / "courtyard.exr").read_bytes()
    secret = REPO / "setup.sh"
    assert secret.is_file()
    for path in ["static/../../../../setup.sh", "static/..%2F..%2F..%2F..%2Fsetup.sh",
                 "static/%2e%2e%2f%2e%2e%2fcore.py", "static/core.py", "static/__init__.py",
                 "static/.hidden.js", "data/hdri/..%2F..%2F..%2F..%2Fsetup.sh",
                 "data/hdri/license.txt", "data/..%2Fdata/courtyard.exr", "data/scenes/teapot.xml",
                 "data/previews/..%2F..%2Fsetup.sh", "export/view.xml", "export/..%2F..%2Fsetup.sh",
                 "%2e%2e/%2e%2e/setup.sh", "..%5c..%5csetup.sh", "static/%00viewer.js",
                 "/etc/passwd", "static//etc/passwd", "ws/../setup.sh"]:
        status, body = _get(base + path)
        assert status in (400, 403, 404), (path, status)
        assert b"#!/usr/bin/env bash" not in body


def test07b_other_hosts_and_origins_are_refused(server):
    """DNS rebinding (a foreign Host on the loopback server) and a cross-site WebSocket
    (another page's Origin) get 403; the page's own origin is served."""
    import aiohttp
    port = server.url.rsplit(":", 1)[1].strip("/")
    req = urllib.request.Request(server.url, headers={"Host": f"evil.example:{port}"})
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=10)
    assert e.value.code == 403

    async def ws(origin):
        async with aiohttp.ClientSession() as s:
            try:
                async with s.ws_connect(server.url.replace("http", "ws") + "ws", origin=origin):
                    return 101
            except aiohttp.WSServerHandshakeError as err:
                return err.status
    assert asyncio.run(ws("http://evil.example")) == 403
    assert asyncio.run(ws(server.url.rstrip("/"))) == 101


async def _talk(url, messages, until, timeout=60):
    """Send ``messages`` on the WebSocket; collect what comes back until ``until(got)``."""
    import aiohttp
    got = []
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(url.replace("http", "ws") + "ws") as ws:
            for m in messages:
                await (ws.send_str(m) if isinstance(m, str) else ws.send_bytes(m))
            async def read():
                async for msg in ws:
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        got.append(json.loads(msg.data))
                    elif msg.type == aiohttp.WSMsgType.BINARY:
                        n = struct.unpack(">I", msg.data[:4])[0]
                        got.append({**json.loads(msg.data[4:4 + n]), "_bytes": msg.data[4 + n:]})
                    if until(got):
                        return
            await asyncio.wait_for(read(), timeout)
    return got


def test08_bad_messages_answer_errors_and_the_server_goes_on(server):
    bad = ["{not json", json.dumps([1, 2]), json.dumps({"type": "fly"}),
           json.dumps({"type": "set", "settings": {"renderer": "bogus"}}),
           json.dumps({"type": "orbit", "dx": "left"}), json.dumps({"type": "zoom", "factor": -1}),
           json.dumps({"type": "set", "settings": "mirror"}), json.dumps({"type": "camera", "roll": 3}),
           json.dumps({"type": "orbit", "dx": 1, "seq": -4}), b"\x00\x01"]
    got = asyncio.run(_talk(server.url, bad, lambda g: sum(m["type"] == "error" for m in g) >= len(bad)))
    errors = [m["message"] for m in got if m["type"] == "error"]
    assert len(errors) == len(bad)
    assert all("\n" not in e and "Traceback" not in e for e in errors)
    for word in ("not JSON", "JSON object", "unknown message type", "renderer", "dx", "factor",
                 "settings", "camera", "seq", "binary"):
        assert any(word in e for e in errors), word
    # A message larger than the limit closes that socket only; the server goes on.
    try:
        asyncio.run(_talk(server.url, ["x" * 200_000], lambda g: False, timeout=10))
    except Exception:
        pass
    got = asyncio.run(_talk(server.url, [json.dumps({"type": "orbit", "dx": 30, "seq": 7})],
                            lambda g: any(m["type"] == "frame" and m["input"] >= 7 for m in g)))
    frame = next(m for m in got if m["type"] == "frame" and m["input"] >= 7)
    assert frame["_bytes"][:3] in (b"\xff\xd8\xff", b"\x89PN")     # JPEG or PNG


# ------------------------------------------------------------------ the command


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _view(*args):
    return subprocess.Popen([sys.executable, "-m", "mirrorenv", "view", "teapot", "--width", "32",
                             "--height", "24", *map(str, args)], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test09_ctrl_c_stops_in_one_line():
    p = _view("--port", "0")
    line = p.stdout.readline()
    assert line.startswith("mirrorenv view: http://127.0.0.1:"), line + p.stderr.read()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130
    assert err.strip().splitlines() == ["mirrorenv view: interrupted"]


def test10_port_in_use_is_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = _view("--port", port)
        out, err = p.communicate(timeout=120)
    assert p.returncode == 1
    assert err.strip().splitlines() == [f"mirrorenv view: error: --port {port}: already in use on "
                                        f"127.0.0.1 (choose another port, or --port 0 for any free one)"]


def test11_host_warning_and_bad_flags(cli):
    # 192.0.2.1 (TEST-NET-1, never this machine): the warning is printed before the
    # size is checked, and the bad size stops the command before anything binds.
    r = cli("view", "teapot", "--host", "192.0.2.1", "--width", "2")
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("mirrorenv view: warning: --host 192.0.2.1")
    assert lines[1] == "mirrorenv view: error: --width: must be in [8, 4096] pixels, got 2"
    r = cli("view", "teapot", "--renderer", "pathtracer", "--port", _free_port())
    assert r.returncode == 1 and r.stderr.startswith("mirrorenv view: error: --renderer: must be one of")
    assert len(r.stderr.strip().splitlines()) == 1
    r = cli("view", "no_such_scene", "--port", _free_port())
    assert r.returncode == 1 and "file not found" in r.stderr and "Traceback" not in r.stderr


def test12_widget_drives_the_same_core():
    pytest.importorskip("anywidget")
    w = mirrorenv.view("teapot", width=W, height=H, renderer="raster-fragment", max_spp=1)
    try:
        from mirrorenv.viewer.server import STATIC_DIR
        assert (STATIC_DIR / "viewer.js").read_text() in w._esm          # the page's own UI
        a = w.frame().pixels
        w.orbit(60.0, 0.0)
        b = w.frame().pixels
        assert a.shape == (H, W, 3) and np.abs(a.astype(int) - b.astype(int)).mean() > 1.0
        bundle = w._repr_mimebundle_()
        data = bundle[0] if isinstance(bundle, tuple) else bundle
        assert "application/vnd.jupyter.widget-view+json" in data and "image/png" in data
    finally:
        w.close()


def test13_display_table_is_the_png_encoding_bit_for_bit():
    """The viewer's 8-bit display step (a table over float32 bit patterns) equals
    ``round(linear_to_srgb(x) * 255)``, what ``mirrorenv render -o x.png`` stores: on
    every float32 within 8192 ulps of each of the 255 steps, and on 10^6 random values
    (an exhaustive check over all 2^30 floats in [0, 1] was run once: no difference)."""
    from mirrorenv.io.images import linear_to_srgb
    from mirrorenv.viewer import core as viewer_core
    viewer_core.srgb8(np.zeros(1, np.float32))
    base, nxt = viewer_core._SRGB8
    steps = np.unique(nxt[np.isfinite(nxt)]).view(np.uint32).astype(np.int64)
    near = (steps[:, None] + np.arange(-8192, 8193)[None]).clip(0, int(np.float32(1).view(np.uint32)))
    x = np.concatenate([near.astype(np.uint32).view(np.float32).ravel(),
                        np.random.default_rng(1).random(1_000_000, dtype=np.float32), [0.0, 1.0]])
    x = x.astype(np.float32)
    assert len(steps) == 255
    assert np.array_equal(viewer_core.srgb8(x), np.round(linear_to_srgb(x) * 255).astype(np.uint8))


def test14_a_closed_page_stops_the_refinement():
    """With no page open the session renders nothing: the view refines (one pass after
    another up to ``max_spp``) only while a WebSocket is connected, and resumes when a
    page connects again. Frame counts are read after the last page's socket closed and
    a pass in flight had time to end (each pass at 48 x 36 is milliseconds)."""
    from mirrorenv.viewer.core import MAX_SPP, ViewerCore
    from mirrorenv.viewer.server import Server, _serve
    srv = Server(lambda: ViewerCore("teapot", width=W, height=H, max_spp=MAX_SPP))
    srv.session.start()
    srv.session.wait_ready()
    stop, ready = threading.Event(), threading.Event()
    t = threading.Thread(target=lambda: asyncio.run(_serve(srv, "127.0.0.1", 0, lambda u: ready.set(), stop)),
                         daemon=True)
    t.start()
    try:
        assert ready.wait(30)
        asyncio.run(_talk(srv.url, [], lambda g: sum(m["type"] == "frame" for m in g) >= 3))
        time.sleep(0.5)                          # the socket's close reached the server
        closed = srv.session.frames
        time.sleep(1.5)
        assert srv.session.frames <= closed + 1, (closed, srv.session.frames)
        before = srv.session.frames
        asyncio.run(_talk(srv.url, [], lambda g: sum(m["type"] == "frame" for m in g) >= 3))
        assert srv.session.frames > before + 1   # a page again: it refines again
    finally:
        stop.set()
        t.join(10)
        srv.session.stop()


@pytest.mark.parametrize("form", ["latlong", "cylinder"])
def test15_the_footprint_filter_reaches_every_renderer(core, form):
    """The page's ``filter`` is the integrators' (``footprint``, their default, or
    ``none``) and raster's mipmaps (the pyramid, or none): on the teapot's curved mirror,
    which minifies the map, each renderer's image changes with it, and the environment
    the viewer writes is a mirrorenv emitter in every form (``latlongmap`` for the
    lat-long form, ``cylindermap`` for Blinn's cylinder), so the filter applies."""
    core.update(environment="courtyard", form=form, rotation=0.0, max_spp=1, compare=None)
    plugin = {"latlong": "latlongmap", "cylinder": "cylindermap"}[form]
    assert f'type="{plugin}"' in core.scene_xml()
    for renderer in ("envmapping-fragment", "raster-fragment"):
        images = {}
        for value in ("none", "footprint"):
            core.update(renderer=renderer, filter=value)
            assert core.status()["settings"]["filter"] == value
            images[value] = _settle(core).image
        changed = np.abs(images["none"] - images["footprint"]).max(axis=-1) > 1e-4
        assert changed.any(), renderer
        # A filter only blurs: the mean over the image moves far less than a texel's
        # contrast (a few per cent of the mean, the filtered pixels' share at most).
        assert abs(images["footprint"].mean() / images["none"].mean() - 1) < 0.05, renderer
    core.update(filter=None, environment="scene", form="latlong")
    assert 'name="filter"' not in core.scene_xml()


@pytest.mark.parametrize("renderer, environment, form", [
    ("envmapping-fragment", "scene", "latlong"), ("mirror", "scene", "latlong"),
    ("envmapping-fragment", "courtyard", "cube"), ("mirror", "courtyard", "latlong")])
def test16_frozen_previews_are_the_unfrozen_render(core, renderer, environment, form):
    """Preview frames replay a frozen ``mi.render`` (``dr.freeze``): after camera moves
    the replay must be exactly the traced render of the same camera (were the sensor's
    pose not an input of the recording, the replay would show the recorded camera), with
    stock ``envmap`` and with mirrorenv's emitters (their forms' and pyramids' arrays
    declared to Dr.Jit; were one missing, Dr.Jit would refuse to record and the viewer
    would trace every frame: the recording is checked to exist)."""
    import mitsuba as mi
    core.update(renderer=renderer, environment=environment, form=form, compare=None,
                filter=None, max_spp=1)
    core.step()
    for k in range(3):
        core.orbit(9.0, 4.0)
        frame = core.step()
        assert frame.kind == "preview"
        traced = mi.render(core._scene, integrator=core._integrators[renderer], spp=1, seed=0)
        assert np.array_equal(frame.image, np.array(traced)[..., :3]), k
    assert core._previews[renderer].n_recordings == 1
    _settle(core)


def test17_refining_passes_cover_the_strata_of_the_footprint_filter(core):
    """With the footprint filter a 1-spp render samples each pixel at its centre; the
    refining passes must not repeat it: pass k renders stratum ``stratum_order[k]`` of
    the max_spp grid, so that the still frame after max_spp passes is the mean over
    every stratum. Checked on envmapping's filtered mirror: the 4 passes differ from
    each other where the teapot's mirror is minified, and their mean equals rendering
    each stratum through the integrator's ``footprint_spp``/``footprint_first``."""
    from mirrorenv.viewer.core import stratum_order
    order = stratum_order(4)
    assert sorted(order) == [0, 1, 2, 3]
    core.update(renderer="envmapping-fragment", environment="courtyard", form="cube",
                filter=None, max_spp=4, compare=None)
    frames = []
    f = core.step()
    while f is not None:
        if f.kind == "refine":
            frames.append(f)
        f = core.step()
    assert [fr.spp for fr in frames] == [1, 2, 3, 4]
    integ = core._integrators["envmapping-fragment"]
    assert (integ.footprint_spp, integ.footprint_first) == (None, 0)   # put back
    passes = []
    for k in range(4):
        integ.footprint_spp, integ.footprint_first = 4, int(order[k])
        passes.append(mirrorenv.render(core._scene, spp=1, seed=k, integrator=integ,
                                       numpy=True, progress=False)[..., :3])
    integ.footprint_spp, integ.footprint_first = None, 0
    assert np.allclose(frames[-1].image, np.mean(passes, axis=0), rtol=1e-5, atol=1e-6)
    # Not the pixel centre each time: on the pixels that no random number decides (the
    # teapot's mirror; two seeds at the same sample position agree there), the passes
    # differ, because their positions do.
    same = [mirrorenv.render(core._scene, spp=1, seed=k, integrator=integ, numpy=True,
                             progress=False)[..., :3] for k in (0, 1)]
    fixed = np.all(same[0] == same[1], axis=-1)
    assert fixed.sum() > 0.05 * fixed.size
    assert np.any(passes[0][fixed] != passes[1][fixed])
