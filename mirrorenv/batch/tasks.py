"""What a Dask worker runs for one task: load the scene (with the job's environment and
view), render through :func:`mirrorenv.rendering.renderer.render`, write the image (and AOVs) with
:func:`mirrorenv.io.images.write_image` (atomic), return a small result dict.

Failures are returned, not raised: ``{"status": "failed", "reason": "<one line>"}``, so
that the job lists them at the end instead of a traceback per worker.
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
import time
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..io.images import atomic_output, write_image
from ..rendering import renderer, views
from ..rendering.registry import set_variant
from ..runtime.errors import MirrorenvError, one_line
from .job import ENV_TYPES

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


def render_task(spec: dict) -> dict:
    """Render one task (``spec`` from :mod:`mirrorenv.batch.job`); never raises."""
    t0 = time.perf_counter()
    try:
        outputs = _render(spec)
    except BaseException as e:             # noqa: BLE001 (a worker must answer)
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        return {"status": "failed", "reason": _reason(e), "worker": _worker()}
    return {"status": "done", "outputs": outputs, "seconds": time.perf_counter() - t0,
            "worker": _worker()}


def _reason(e: BaseException) -> str:
    """A failed task's reason: the message of bad input, the type and message of a bug."""
    return one_line(e) if isinstance(e, MirrorenvError) else f"{type(e).__name__}: {one_line(e)}"


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def file_digest(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _render(spec: dict) -> dict:
    import drjit as dr
    set_variant(spec["variant"])
    if spec.get("threads"):
        dr.set_thread_count(int(spec["threads"]))
    scene_path = Path(spec["scene"])
    xml = scene_path.read_text()
    if spec["env"] is not None:
        xml = replace_environment(xml, spec["env"])
    scene = _load(xml, scene_path, spec["defines"], spec["env"])
    sensor = scene.sensors()[spec["sensor"]]
    if spec["to_world"] is not None:
        views.set_sensor_to_world(sensor, spec["to_world"])
    image = renderer.render(scene, spp=spec["spp"], seed=spec["seed"], integrator=spec["integrator"],
                       sensor=spec["sensor"], numpy=True, progress=False)
    out = Path(spec["output"])
    out.parent.mkdir(parents=True, exist_ok=True)
    write_image(out, image, exposure=spec.get("exposure", 0.0), tonemap=spec.get("tonemap", "clip"))
    outputs = {"image": _record(out)}
    if spec["aovs"]:
        outputs.update(_write_aovs(xml, scene_path, spec, out))
    return outputs


def _record(path: Path) -> dict:
    return {"path": str(path), "bytes": path.stat().st_size, "sha256": file_digest(path)}


@contextmanager
def _resolver(folder: Path):
    """Resolve the scene's relative paths against its own folder, as ``mi.load_file``
    does, while loading it from a string."""
    import mitsuba as mi
    fr = mi.file_resolver()
    saved = [fr[i] for i in range(len(fr))]
    fr.prepend(str(folder))
    try:
        yield
    finally:
        fr.clear()
        for p in saved:
            fr.append(p)


def _load(xml: str, scene_path: Path, defines: dict, env: dict | None = None):
    """Load the task's scene; an error names the scene file and the environment."""
    try:
        return _load_quietly(xml, scene_path, defines)
    except MirrorenvError as e:
        msg = str(e)
        if msg.startswith("scene XML string: "):
            msg = msg[len("scene XML string: "):]
        what = f"scene '{scene_path.name}'" + (f" with environment '{env['file']}'" if env else "")
        raise MirrorenvError(f"{what}: {msg}") from None


def _load_quietly(xml: str, scene_path: Path, defines: dict):
    import drjit as dr
    # Reading EXR files hangs when Dr.Jit's pool has a single thread (a worker of a
    # local cluster on two cores): load with two, render with the worker's count.
    n = dr.thread_count()
    if n < 2:
        dr.set_thread_count(2)
    try:
        with _resolver(scene_path.parent):
            return renderer.load_scene(xml, defines)
    finally:
        if n < 2:
            dr.set_thread_count(n)


def _matrix_text(m) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.asarray(m, dtype=np.float64).reshape(16))


def replace_environment(xml: str, env: dict) -> str:
    """The scene XML with its top-level environment emitters (``ENV_TYPES``) replaced by
    an ``envmap`` of ``env["file"]`` with ``env["to_world"]`` and ``env["scale"]``."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise MirrorenvError(f"scene: not valid XML ({e})") from None
    for el in list(root):
        if el.tag == "emitter" and el.get("type") in ENV_TYPES:
            root.remove(el)
    em = ET.SubElement(root, "emitter", {"type": "envmap"})
    ET.SubElement(em, "string", {"name": "filename", "value": env["file"]})
    ET.SubElement(em, "float", {"name": "scale", "value": repr(float(env["scale"]))})
    tr = ET.SubElement(em, "transform", {"name": "to_world"})
    ET.SubElement(tr, "matrix", {"value": _matrix_text(env["to_world"])})
    return ET.tostring(root, encoding="unicode")


def _rgba_films(xml: str) -> str:
    """The scene XML with every film storing alpha (coverage), for the AOV pass."""
    root = ET.fromstring(xml)
    for film in root.iter("film"):
        for el in list(film):
            if el.get("name") == "pixel_format":
                film.remove(el)
        ET.SubElement(film, "string", {"name": "pixel_format", "value": "rgba"})
    return ET.tostring(root, encoding="unicode")


# ------------------------------------------------------------------------------------
# Ground-truth AOVs: depth, normals, mask (Mitsuba's aov integrator)
# ------------------------------------------------------------------------------------

def _write_aovs(xml: str, scene_path: Path, spec: dict, out: Path) -> dict:
    """Render depth, world-space shading normals and coverage with Mitsuba's ``aov``
    integrator (its inner ``direct`` integrator gives the alpha = the fraction of the
    pixel's filter-weighted samples that hit a surface) and write them beside ``out``:
    ``<name>_depth.exr`` (z-depth along the camera's optical axis, scene units, 0 where
    nothing is hit), ``<name>_normal.exr`` (unit world-space normals, 0 where nothing is
    hit), ``<name>_mask.png`` (8-bit *linear* coverage)."""
    import mitsuba as mi
    scene = _load(_rgba_films(xml), scene_path, spec["defines"], spec["env"])
    sensor = scene.sensors()[spec["sensor"]]
    if spec["to_world"] is not None:
        views.set_sensor_to_world(sensor, spec["to_world"])
    integrator = mi.load_dict({"type": "aov", "aovs": "dd:depth,nn:sh_normal",
                               "inner": {"type": "direct", "emitter_samples": 0, "bsdf_samples": 1}})
    a = renderer.render(scene, spp=spec["spp"], seed=spec["seed"], integrator=integrator,
                   sensor=spec["sensor"], numpy=True, progress=False)
    alpha, dist, normal = a[..., 3], a[..., 4], a[..., 5:8]
    hit = alpha > 1e-6
    inv = np.where(hit, 1.0 / np.maximum(alpha, 1e-6), 0.0)
    h, w = alpha.shape
    fov_x = views.camera_angle_x(sensor)
    f = 0.5 * w / math.tan(0.5 * fov_x)
    x = (np.arange(w) + 0.5 - 0.5 * w) / f
    y = (np.arange(h) + 0.5 - 0.5 * h) / f
    cos = 1.0 / np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2)
    depth = (dist * inv * cos).astype(np.float32)
    n = normal * inv[..., None]
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(norm > 1e-6, n / np.maximum(norm, 1e-6), 0.0).astype(np.float32)
    want, res = spec["aovs"], {}
    stem = out.with_suffix("")
    if "depth" in want:
        p = Path(f"{stem}_depth.exr")
        write_image(p, depth[..., None])
        res["depth"] = _record(p)
    if "normal" in want:
        p = Path(f"{stem}_normal.exr")
        write_image(p, n)
        res["normal"] = _record(p)
    if "mask" in want:
        p = Path(f"{stem}_mask.png")
        u8 = np.round(np.clip(alpha, 0, 1) * 255).astype(np.uint8)
        with atomic_output(p) as tmp:
            mi.Bitmap(u8[..., None], pixel_format=mi.Bitmap.PixelFormat.Y).write(tmp)
        res["mask"] = _record(p)
    return res
