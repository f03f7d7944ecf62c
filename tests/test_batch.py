"""mirrorenv.rendering.views, ``mirrorenv render --sensor all / --turntable N`` and ``mirrorenv batch``
on a real Dask LocalCluster of 2 worker processes.

Determinism: the scenes here use the box pixel filter and every worker renders with one
Dr.Jit thread (2 workers x 1 thread on the 2-core CI machine), so that the same seed gives
the same bits in any process (the Gaussian filter's threaded accumulation is not yet
deterministic). Images are tiny (32 px, 4 spp) to keep the module within a few minutes.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import signal
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, run_cli, run_cli_cases

JOB = REPO / "scenes" / "jobs" / "example.toml"
BALL = REPO / "scenes" / "jobs" / "shiny_ball.xml"


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _one_line_error(res, command="batch"):
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mirrorenv {command}: error: "), res.stderr
    assert "Traceback" not in res.stderr
    return lines[0]


# ------------------------------------------------------------------------------------
# views
# ------------------------------------------------------------------------------------

def test01_look_at_is_mitsubas(variant_llvm_ad_rgb):
    import mitsuba as mi
    from mirrorenv.rendering import views
    o, t, up = [1.0, 2.0, 3.0], [-0.5, 0.3, 0.1], [0.0, 1.0, 0.0]
    ours = views.look_at(o, t, up)
    ref = np.array(mi.ScalarTransform4f().look_at(origin=o, target=t, up=up).matrix)
    assert np.allclose(ours, ref, atol=1e-6)
    # OpenGL frame: looks down -Z, +X to the image's right (= minus Mitsuba's left).
    gl = views.to_opengl(ours)
    d = np.subtract(t, o) / np.linalg.norm(np.subtract(t, o))
    assert np.allclose(-gl[:3, 2], d) and np.allclose(gl[:3, 0], -ours[:3, 0])
    assert np.allclose(gl[:3, 3], o) and gl[1, 1] > 0


def test02_sphere_views_distributions():
    from mirrorenv.rendering import views
    for dist in views.DISTRIBUTIONS:
        a = views.sphere_directions(200, seed=3, distribution=dist)
        assert np.allclose(a, views.sphere_directions(200, seed=3, distribution=dist))  # same seed
        assert not np.allclose(a, views.sphere_directions(200, seed=4, distribution=dist))
        assert np.allclose(np.linalg.norm(a, axis=1), 1)
        # Uniform on the sphere: the mean direction is 0 up to sampling error
        # (sd 1/sqrt(3n) = 0.04 for uniform; the lattice is far better).
        assert np.linalg.norm(a.mean(0)) < 0.15
        h = views.sphere_directions(200, hemisphere=True, seed=3, distribution=dist, up=(0, 0, 1))
        assert (h[:, 2] >= 0).all()
        # Uniform on the hemisphere: the mean height is 1/2 (sd 0.29/sqrt(n) = 0.02).
        assert abs(h[:, 2].mean() - 0.5) < 0.08
    # Fibonacci: equal-area bands, so each of 4 height bands holds n/4 views (+-1).
    z = views.sphere_directions(400, distribution="fibonacci")[:, 1]
    counts = np.histogram(z, bins=4, range=(-1, 1))[0]
    assert np.all(np.abs(counts - 100) <= 1), counts


def test03_turntable_orbits_the_target():
    from mirrorenv.rendering import views
    base = views.look_at([0, 1.6, 4.5], [0, 0.7, 0], [0, 1, 0])
    poses = views.turntable_from(base, [-1, 0, -1], [1, 1.2, 1], 8)
    target = views.orbit_target(base, [-1, 0, -1], [1, 1.2, 1])
    assert np.allclose(poses[0][:3, 3], base[:3, 3])            # starts at the sensor
    assert np.allclose(np.cross(base[:3, 2], target - base[:3, 3]), 0)  # on the view axis
    r0 = np.linalg.norm((base[:3, 3] - target)[[0, 2]])
    for k, m in enumerate(poses):
        o = m[:3, 3]
        assert math.isclose(o[1], 1.6, abs_tol=1e-9)            # same height (axis +Y)
        assert math.isclose(np.linalg.norm((o - target)[[0, 2]]), r0, rel_tol=1e-9)
        fwd = (target - o) / np.linalg.norm(target - o)
        assert np.allclose(m[:3, 2], fwd)                       # looks at the target
        ang = math.degrees(math.atan2(o[0] - target[0], o[2] - target[2])) % 360
        assert math.isclose(ang, 45 * k, abs_tol=1e-6)         # 360/8 degrees apart


# ------------------------------------------------------------------------------------
# mirrorenv render --sensor all, --turntable N
# ------------------------------------------------------------------------------------

def test04_render_sensor_all(tmp_path):
    res = run_cli("render", BALL, "-o", tmp_path / "b.exr", "--sensor", "all", "-D", "res=24",
                  "--spp", "2", "-q")
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b_front.exr", "b_top.exr"]
    one = run_cli("render", BALL, "-o", tmp_path / "top.exr", "--sensor", "1", "-D", "res=24",
                  "--spp", "2", "-q")
    assert one.returncode == 0, one.stderr
    from mirrorenv.io.images import read_image
    top, front = read_image(tmp_path / "b_top.exr"), read_image(tmp_path / "b_front.exr")
    # The per-sensor file is that sensor's render (box filter: same samples, same pixels
    # up to float summation order), and the two sensors see different images.
    assert np.allclose(top, read_image(tmp_path / "top.exr"), rtol=1e-5, atol=1e-6)
    assert np.abs(top - front).mean() > 0.01


def test05_render_turntable_frames_and_gif(tmp_path):
    res = run_cli("render", BALL, "-o", tmp_path / "t.png", "--turntable", "4", "-D", "res=24",
                  "--spp", "2", "-q")
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"t_{i:03d}.png" for i in range(4)]
    hashes = {_sha(tmp_path / n) for n in names}
    assert len(hashes) == 4                                      # the camera moved
    res = run_cli("render", BALL, "-o", tmp_path / "spin.gif", "--turntable", "3", "-D", "res=16",
                  "--spp", "1", "-q")
    assert res.returncode == 0, res.stderr
    from PIL import Image
    with Image.open(tmp_path / "spin.gif") as im:
        assert im.n_frames == 3 and im.size == (16, 16)
    bad = run_cli("render", BALL, "-o", tmp_path / "x.png", "--turntable", "0")
    _one_line_error(bad, "render")


# ------------------------------------------------------------------------------------
# mirrorenv batch: the example job on a 2-worker LocalCluster, resume
# ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def example(tmp_path_factory):
    out = tmp_path_factory.mktemp("example") / "out"
    res = run_cli("batch", JOB, "-o", out, "--workers", "2", "-q")
    return out, res


def _manifest_ok(out: Path, n: int) -> dict:
    m = json.loads((out / "manifest.json").read_text())
    assert len(m["tasks"]) == n and m["failed"] == []
    for e in m["tasks"]:
        for rec in e["outputs"].values():
            assert _sha(out / rec["path"]) == rec["sha256"]
    return m


def test06_example_job_renders_every_image(example):
    out, res = example
    assert res.returncode == 0, res.stderr
    m = _manifest_ok(out, 24)        # 2 environments x 2 integrators x (2 sensors + 4 turntable)
    groups = {e["group"] for e in m["tasks"]}
    assert len(groups) == 4 and {e["view"] for e in m["tasks"]} == \
        {"front", "top", "turntable_000", "turntable_001", "turntable_002", "turntable_003"}
    assert len({e["worker"] for e in m["tasks"]}) == 2            # both workers rendered
    from mirrorenv.io.images import read_image
    imgs = [read_image(out / e["outputs"]["image"]["path"]) for e in m["tasks"]]
    assert all(i.shape == (32, 32, 3) and np.isfinite(i).all() and i.mean() > 0 for i in imgs)
    # Every image differs, except that a turntable's frame 0 is the sensor it starts from.
    by = {(e["group"], e["view"]): read_image(out / e["outputs"]["image"]["path"]) for e in m["tasks"]}
    for g in groups:
        assert np.allclose(by[g, "front"], by[g, "turntable_000"], atol=1e-5)
        del by[g, "turntable_000"]
    flat = [i.tobytes() for i in by.values()]
    assert len(set(flat)) == len(flat) == 20
    # The sunset environment, turned 90 degrees, changes the picture.
    s = [e for e in m["tasks"] if e["view"] == "front" and e["integrator"] == "mirror"]
    assert {x["environment"]["name"] for x in s} == {"studio", "sunset_r90"}


def test07_resume_skips_complete_tasks_and_redoes_the_rest(example):
    out, res = example
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "manifest.json").read_text())
    a, b, c = m["tasks"][0], m["tasks"][5], m["tasks"][9]
    old = {e["id"]: e["outputs"]["image"]["sha256"] for e in (a, b, c)}
    (out / a["outputs"]["image"]["path"]).unlink()                         # output lost
    (out / "manifest" / (b["id"].replace("/", "__") + ".json")).write_text('{"id": "trunc')  # entry broken
    img_c = out / c["outputs"]["image"]["path"]
    img_c.write_bytes(img_c.read_bytes()[:100])                            # partial file
    stray = img_c.parent / ".front.abc123xy.exr"                           # a killed task's temp
    stray.write_bytes(b"partial")
    res = run_cli("batch", JOB, "-o", out, "--workers", "2")
    assert res.returncode == 0, res.stderr
    assert "3 rendered, 21 already done, 0 failed of 24" in res.stdout
    assert not stray.exists()
    m2 = _manifest_ok(out, 24)
    new = {e["id"]: e["outputs"]["image"]["sha256"] for e in m2["tasks"] if e["id"] in old}
    assert new == old                                                      # same seed, same bits
    res = run_cli("batch", JOB, "-o", out, "-q")
    assert res.returncode == 0 and not res.stderr.strip()


KILL_JOB = """
scenes = ["{scene}"]
spp = 48
defines = {{ res = "40" }}
[[views]]
sphere = 10
seed = 7
"""


def _worker_pids(client) -> dict:
    return client.run(os.getpid)


def test08_killed_worker_loses_no_task(tmp_path):
    from dask.distributed import Client, LocalCluster
    import logging
    import mirrorenv.batch as batch
    from mirrorenv.batch.tasks import render_task
    job = tmp_path / "kill.toml"
    job.write_text(KILL_JOB.format(scene=BALL.as_posix()))
    out = tmp_path / "out"
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        client.wait_for_workers(2)
        pids = _worker_pids(client)
        box = {}
        th = threading.Thread(target=lambda: box.setdefault(
            "res", batch.run(job, output=out, scheduler=cluster.scheduler_address, threads=1,
                             progress=False)))
        th.start()
        # Kill a worker while it renders: once the first task is done, wait until some
        # worker holds an executing task and SIGKILL its process.
        deadline = time.time() + 120
        killed = None
        while time.time() < deadline and killed is None and th.is_alive():
            if (out / "manifest").is_dir() and any((out / "manifest").iterdir()):
                busy = client.run(lambda dask_worker: len(dask_worker.state.executing))
                for addr, n in busy.items():
                    if n and addr in pids:
                        os.kill(pids[addr], signal.SIGKILL)
                        killed = addr
                        break
            time.sleep(0.05)
        th.join(300)
        assert killed is not None, "the job ended before a worker could be killed"
        res = box["res"]
    finally:
        client.close()
        cluster.close()
    assert res.ok and res.rendered == 10, res.failed
    m = _manifest_ok(out, 10)
    assert not [p for p in (out / "shiny_ball").iterdir() if p.name.startswith(".")]   # no partial file
    # Every output is right: bit-identical to the same task rendered in this process.
    import drjit as dr
    j = batch.plan(job, output=tmp_path / "ref")
    n = dr.thread_count()
    try:
        for t in j.tasks[:4]:
            r = render_task(dict(t.spec, threads=1))
            assert r["status"] == "done", r
            e = next(e for e in m["tasks"] if e["id"] == t.id)
            assert r["outputs"]["image"]["sha256"] == e["outputs"]["image"]["sha256"], t.id
    finally:
        dr.set_thread_count(n)


# ------------------------------------------------------------------------------------
# Bad input: one line, before any work, nothing written
# ------------------------------------------------------------------------------------

def _job(tmp_path, text) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


BAD_JOBS = [
    (f'scenes = ["{BALL.as_posix()}"]\nframes = 3\n', "unknown key 'frames'"),
    (f'scenes = ["{BALL.as_posix()}"]\n[[views]]\nturntable = 3\norbit = 1\n', "views[0]: unknown key 'orbit'"),
    ('scenes = ["nowhere.xml"]\n', "scenes[0] 'nowhere.xml': file not found"),
    (f'scenes = ["{BALL.as_posix()}"]\nenvironments = ["atlantis"]\n', "no bundled HDRI of that name"),
    (f'scenes = ["{BALL.as_posix()}"]\nenvironments = ["gone.exr"]\n', "'gone.exr': file not found"),
    (f'scenes = ["{BALL.as_posix()}"]\nintegrators = ["nosuch"]\n', "integrator 'nosuch'"),
    (f'scenes = ["{BALL.as_posix()}"]\nspp = 0\n', "spp: must be"),
    (f'scenes = ["{BALL.as_posix()}"]\nenvironments = [{{ hdri = "studio", turn = 3 }}]\n', "environments[0]: unknown key 'turn'"),
    ('scenes = [', "not valid TOML"),
]


@pytest.fixture(scope="module")
def bad_jobs(tmp_path_factory):
    """Every job of :data:`BAD_JOBS` in a folder of its own, all run in one process
    (:func:`conftest.run_cli_cases`): ``[(folder, result)]``."""
    folders = [tmp_path_factory.mktemp("badjob") for _ in BAD_JOBS]
    argvs = [["batch", _job(d, text), "-o", d / "out", "-q"] for d, (text, _) in zip(folders, BAD_JOBS)]
    return list(zip(folders, run_cli_cases(argvs)))


@pytest.mark.parametrize("i", range(len(BAD_JOBS)), ids=[n for _, n in BAD_JOBS])
def test09_bad_job_is_one_line_and_writes_nothing(bad_jobs, i):
    folder, res = bad_jobs[i]
    assert BAD_JOBS[i][1] in _one_line_error(res)
    assert not (folder / "out").exists()


def test10_silent_scheduler_is_a_bounded_one_line_error(tmp_path):
    with socket.socket() as s:       # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    job = _job(tmp_path, f'scenes = ["{BALL.as_posix()}"]\n')
    t0 = time.perf_counter()
    res = run_cli("batch", job, "-o", tmp_path / "out", "--scheduler", f"tcp://127.0.0.1:{port}",
                  "--timeout", "2", "-q")
    assert time.perf_counter() - t0 < 60       # 2 s wait + interpreter and scene load
    assert "no Dask scheduler answered within 2 s" in _one_line_error(res)
    assert not (tmp_path / "out").exists()
    res = run_cli("batch", job, "-o", tmp_path / "out", "--scheduler", "not an address", "-q")
    assert "expected an address like tcp://host:8786" in _one_line_error(res)


# ------------------------------------------------------------------------------------
# --format nerf: the written matrices project a point where Mitsuba renders it
# ------------------------------------------------------------------------------------

DOT_SCENE = """<scene version="3.0.0">
    <default name="res" value="64"/>
    <integrator type="path"/>
    <sensor type="perspective">
        <float name="fov" value="35"/>
        <transform name="to_world"><lookat origin="0.3, 1.2, 4" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="16"/></sampler>
        <film type="hdrfilm"><integer name="width" value="$res"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="sphere"><point name="center" x="0.35" y="0.62" z="-0.2"/><float name="radius" value="0.04"/>
        <emitter type="area"><rgb name="radiance" value="0.5"/></emitter></shape>
    <shape type="sphere"><point name="center" x="0" y="0" z="0"/><float name="radius" value="0.01"/>
        <bsdf type="diffuse"/></shape>
</scene>
"""
DOT = np.array([0.35, 0.62, -0.2])


def test11_nerf_transforms_project_points_where_mitsuba_renders_them(tmp_path):
    scene = tmp_path / "dot.xml"
    scene.write_text(DOT_SCENE)
    job = _job(tmp_path, f'scenes = ["dot.xml"]\nformat = "nerf"\naovs = ["depth", "mask"]\n'
                         f'[[views]]\nsphere = 6\nhemisphere = true\nseed = 2\nradius = 3.0\n'
                         f'target = [0, 0.4, 0]\n[[views]]\nsensors = [0]\nsplit = "test"\n')
    import mirrorenv.batch as batch
    res = batch.run(job, output=tmp_path / "ds", workers=2, threads=1, progress=False)
    assert res.ok, res.failed
    ds = tmp_path / "ds" / "dot"
    from mirrorenv.io.images import read_image
    n = 0
    for split in ("train", "test"):
        meta = json.loads((ds / f"transforms_{split}.json").read_text())
        angle = meta["camera_angle_x"]
        assert math.isclose(angle, math.radians(35), rel_tol=1e-6)
        for fr in meta["frames"]:
            assert not fr["file_path"].endswith(".png")          # Blender: no extension
            img = read_image(ds / (fr["file_path"] + ".png"))
            h, w = img.shape[:2]
            assert (w, h) == (meta["w"], meta["h"]) == (64, 48)
            # Project the dot's centre with the OpenGL camera-to-world and camera_angle_x.
            c2w = np.array(fr["transform_matrix"])
            p = np.linalg.inv(c2w) @ np.append(DOT, 1.0)
            assert p[2] < 0                                       # in front: camera looks down -Z
            f = 0.5 * w / math.tan(0.5 * angle)
            u, v = 0.5 * w + f * p[0] / -p[2], 0.5 * h - f * p[1] / -p[2]
            # Where Mitsuba rendered it: the centroid of the emitter's radiance. The dot
            # covers ~2 px; with 16 box-filtered samples per pixel the centroid's
            # error is ~0.1 px, and a disc's projection is centred on its centre's up
            # to (r/d)^2 ~ 2e-4 px.
            lum = img[..., :3].sum(-1)
            lum = np.where(lum > 0.01, lum, 0.0)
            ys, xs = np.mgrid[0:h, 0:w] + 0.5
            cu, cv = (lum * xs).sum() / lum.sum(), (lum * ys).sum() / lum.sum()
            assert abs(cu - u) < 0.35 and abs(cv - v) < 0.35, (fr["file_path"], cu, cv, u, v)
            # The depth AOV at that pixel: the z-depth of the dot's front, within its radius.
            depth = read_image(ds / fr["depth_file_path"])[..., 0]
            d = depth[int(v), int(u)]
            assert abs(d - (-p[2])) < 0.05, (d, -p[2])
            mask = read_image(ds / fr["mask_path"])
            assert mask[int(v), int(u), 0] > 0.3 and mask[0, 0, 0] == 0  # covered / empty
            n += 1
    assert n == 7
    assert json.loads((ds / "transforms_val.json").read_text()) == \
        json.loads((ds / "transforms_test.json").read_text())


def test12_failed_tasks_are_listed_with_one_line_reasons(tmp_path):
    (tmp_path / "broken.exr").write_bytes(b"not an OpenEXR file at all")
    job = _job(tmp_path, f'scenes = ["{BALL.as_posix()}"]\ndefines = {{ res = "16" }}\nspp = 1\n'
                         f'environments = ["studio", "broken.exr"]\n')
    res = run_cli("batch", job, "-o", tmp_path / "out", "--workers", "2", "-q")
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("mirrorenv batch: failed: shiny_ball_broken/front: "), res.stderr
    assert "broken.exr" in lines[0] and "Traceback" not in res.stderr
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert [e["group"] for e in m["tasks"]] == ["shiny_ball_studio"]
    assert [f["id"] for f in m["failed"]] == ["shiny_ball_broken/front"]
    assert not (tmp_path / "out" / "shiny_ball_broken").exists() or \
        not list((tmp_path / "out" / "shiny_ball_broken").iterdir())


def test13_plan_expands_the_product_with_stable_names():
    import mirrorenv.batch as batch
    from mirrorenv.rendering import views
    job = {"scenes": [str(BALL)], "defines": {"res": "16", "spp": ["1", "2"]},
           "environments": ["studio", {"hdri": "night", "rotate": [0, 1, 0, 45], "name": "n45"}],
           "views": [{"look_at": [{"origin": [0, 1, 3], "target": [0, 0.5, 0]},
                                  {"origin": [3, 1, 0], "target": [0, 0.5, 0], "up": [0, 1, 0]}]},
                     {"sphere": 3, "hemisphere": True, "name": "dome", "distribution": "uniform"},
                     {"sensors": [1]}]}
    j = batch.plan(job, output="/nonexistent/out")
    assert len(j.tasks) == 2 * 2 * (2 + 3 + 1)
    ids = [t.id for t in j.tasks]
    assert len(set(ids)) == len(ids)
    assert "shiny_ball_n45_spp-2/dome_002" in ids and "shiny_ball_studio_spp-1/view_001" in ids
    assert "shiny_ball_studio_spp-1/top" in ids
    t = next(t for t in j.tasks if t.id == "shiny_ball_studio_spp-1/view_000")
    assert np.allclose(t.spec["to_world"], views.look_at([0, 1, 3], [0, 0.5, 0]))
    n45 = next(t for t in j.tasks if t.group.startswith("shiny_ball_n45")).spec["env"]
    assert np.allclose(np.array(n45["to_world"])[:3, :3], views.rotation([0, 1, 0], 45))
    # The digest follows what decides the pixels: the spp define changes it, threads do not.
    a = next(t for t in j.tasks if t.id == "shiny_ball_studio_spp-1/top")
    b = next(t for t in j.tasks if t.id == "shiny_ball_studio_spp-2/top")
    assert a.digest != b.digest
    d = a.digest
    a.spec["threads"] = 7
    assert a.digest == d
    assert [(t.id, t.digest) for t in j.tasks] == \
        [(t.id, t.digest) for t in batch.plan(job, output="/nonexistent/out").tasks]  # deterministic


def test14_scheduler_without_workers_is_a_bounded_one_line_error(tmp_path):
    from dask.distributed import LocalCluster
    import logging
    cluster = LocalCluster(n_workers=0, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    try:
        job = _job(tmp_path, f'scenes = ["{BALL.as_posix()}"]\n')
        res = run_cli("batch", job, "-o", tmp_path / "out", "--scheduler",
                      cluster.scheduler_address, "--timeout", "2", "-q")
    finally:
        cluster.close()
    assert "no Dask worker joined within 2 s" in _one_line_error(res)
    assert not (tmp_path / "out").exists()


def test15_a_jobs_environment_replaces_every_forms_emitter():
    """Every environment emitter a scene may hold, each form's (the forms registry:
    ``angularmap`` included) and Mitsuba's other infinite emitters, is replaced by the
    job's ``envmap``; other emitters stay."""
    import xml.etree.ElementTree as ET
    from mirrorenv import forms
    from mirrorenv.batch.tasks import replace_environment
    plugins = [forms.form_class(n).plugin for n in forms.names()] + ["constant"]
    assert "angularmap" in plugins
    emitters = "".join(f'<emitter type="{p}"/>' for p in plugins)
    xml = f'<scene version="3.0.0">{emitters}<emitter type="point"/><shape type="sphere"/></scene>'
    out = ET.fromstring(replace_environment(xml, {"file": "sky.exr", "scale": 1.0,
                                                  "to_world": np.eye(4)}))
    assert [e.get("type") for e in out.iter("emitter")] == ["point", "envmap"]
    assert out.find("emitter[@type='envmap']/string").get("value") == "sky.exr"
