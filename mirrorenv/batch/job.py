"""Reading a batch job (TOML) and expanding it into tasks, with every check done before
any work starts.

A job is the product scenes x views x environments x parameters; each task renders one
image. Paths in the job file are relative to the job file's folder. Keys::

    scenes       = ["../mirror_sphere.xml"]           # Mitsuba XML files (required)
    views        = [{ sensors = "all" }]              # list of view sets, see VIEW_KEYS
    environments = ["courtyard", { hdri = "studio.exr", rotate = [0, 1, 0, 90] }]
    defines      = { res = "32", ior = ["1.5", "2.2"] }   # -D values; a list is swept
    integrators  = ["mirror", "path"]                  # default: the scene's own
    spp          = [4, 16]                             # default: the scene's own
    seed         = 0
    format       = "images"                            # or "nerf"
    image_format = "exr"                               # images: exr, png, hdr, npy, jpg
    exposure     = 0.0                                 # png/jpg: stops before tone mapping
    tonemap      = "clip"                              # png/jpg: clip, reinhard, aces
    aovs         = ["depth", "normal", "mask"]         # ground truth per view (optional)
    variant      = "llvm_ad_rgb"
    output       = "out"                               # default: ./<job name>

View sets (one table each): ``{ sensors = "all" | [0, 2] }`` (the scene's own sensors),
``{ turntable = N }`` (N frames orbiting the target, :func:`mirrorenv.rendering.views.turntable_from`),
``{ sphere = N, hemisphere = true, distribution = "fibonacci", seed = 0 }`` (N views on a
sphere around the target, :func:`mirrorenv.rendering.views.sphere_views`), ``{ look_at = [{ origin =
[..], target = [..], up = [..] }, ...] }``. Each may name ``sensor`` (the index of the
sensor whose film, field of view and sampler the views use, default 0), ``target``,
``radius``, ``up`` (defaults from that sensor and the scene's bounds), ``name`` (file-name
prefix) and ``split`` (``"train"`` or ``"test"``, for ``format = "nerf"``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import data, forms
from ..io.images import check_display_options
from ..rendering import renderer, views as V
from ..rendering.registry import set_variant
from ..runtime.errors import MirrorenvError, one_line, shown

JOB_KEYS = ("scenes", "views", "environments", "defines", "integrators", "spp", "seed",
            "format", "image_format", "exposure", "tonemap", "aovs", "variant", "output")
VIEW_KEYS = ("sensors", "turntable", "sphere", "look_at", "sensor", "target", "radius", "up",
             "hemisphere", "distribution", "seed", "name", "split")
ENV_KEYS = ("hdri", "rotate", "to_world", "scale", "name")
LOOK_AT_KEYS = ("origin", "target", "up", "name")
FORMATS = ("images", "nerf")
IMAGE_FORMATS = ("exr", "png", "hdr", "npy", "jpg")
AOVS = ("depth", "normal", "mask")
HDRI_EXTENSIONS = (".exr", ".hdr", ".png", ".jpg", ".jpeg", ".npy", ".pfm")
#: Environment-emitter plugin types a job's environment replaces in a scene
#: (:func:`mirrorenv.forms.emitter_types`).
ENV_TYPES = forms.emitter_types()


@dataclass
class Task:
    """One image: a scene, a view, an environment, parameters, an output."""
    id: str                      # "<group>/<view>": unique, also the manifest entry's name
    group: str                   # one folder (one NeRF dataset) per scene x env x params
    view: str
    split: str
    spec: dict                   # what the worker needs (plain data, picklable)
    meta: dict = field(default_factory=dict)   # what the manifest records besides

    @property
    def digest(self) -> str:
        """Hash of everything that decides the task's pixels: an entry made by another
        job (other parameters, other view) is not taken as done."""
        keep = {k: v for k, v in self.spec.items() if k not in ("threads", "output_dir")}
        return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Job:
    path: Path | None
    name: str
    base: Path
    output: Path
    format: str
    tasks: list[Task]
    groups: dict                 # group -> {"camera_angle_x", "env", "w", "h"} (NeRF writer)


# ------------------------------------------------------------------------------------
# Reading
# ------------------------------------------------------------------------------------

def read_toml(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise MirrorenvError(f"job '{path}': file not found")
    if sys.version_info >= (3, 11):
        import tomllib    # Python 3.11+; tomli before
    else:
        import tomli as tomllib    # Python < 3.11
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (OSError, UnicodeDecodeError) as e:
        raise MirrorenvError(f"job '{path}': unreadable ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise MirrorenvError(f"job '{path}': not valid TOML ({one_line(e)})") from None


def _check_keys(table: dict, known, where: str) -> None:
    if not isinstance(table, dict):
        raise MirrorenvError(f"{where}: must be a table, got {shown(table)}")
    unknown = [k for k in table if k not in known]
    if unknown:
        raise MirrorenvError(f"{where}: unknown key '{unknown[0]}' (known: {', '.join(known)})")


def _as_list(value, where: str) -> list:
    if isinstance(value, list):
        if not value:
            raise MirrorenvError(f"{where}: must not be empty")
        return value
    return [value]


def resolve_hdri(value: str, base: Path, where: str) -> Path:
    """A job's environment: a file (relative to the job file) or a bundled name."""
    if not isinstance(value, str) or not value:
        raise MirrorenvError(f"{where}: must be a bundled HDRI name or a file, got {shown(value)}")
    p = Path(value)
    if not p.is_absolute():
        p = base / p
    if p.suffix.lower() in HDRI_EXTENSIONS or os.sep in value or "/" in value:
        if not p.is_file():
            raise MirrorenvError(f"{where} '{value}': file not found")
        return p.resolve()
    try:
        return data.hdri(value)
    except MirrorenvError:
        raise MirrorenvError(f"{where} '{value}': no such file and no bundled HDRI of that "
                             f"name (bundled: {', '.join(data.hdris())})") from None


# ------------------------------------------------------------------------------------
# Planning
# ------------------------------------------------------------------------------------

def _int(value, where: str, low: int = 0, high: int = 2 ** 32) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value < high:
        raise MirrorenvError(f"{where}: must be an integer in [{low}, {high}), got {shown(value)}")
    return value


def _choice(value, choices, where: str) -> str:
    if value not in choices:
        raise MirrorenvError(f"{where}: must be one of {', '.join(choices)}, got {shown(value)}")
    return value


def _environments(raw, base: Path) -> list[dict | None]:
    if raw is None:
        return [None]
    out, names = [], set()
    for i, item in enumerate(_as_list(raw, "environments")):
        where = f"environments[{i}]"
        if isinstance(item, str):
            item = {"hdri": item}
        _check_keys(item, ENV_KEYS, where)
        if "hdri" not in item:
            raise MirrorenvError(f"{where}: missing key 'hdri' (a bundled name or a file)")
        path = resolve_hdri(item["hdri"], base, f"{where}.hdri")
        m = np.eye(4)
        if "rotate" in item:
            r = item["rotate"]
            if not (isinstance(r, list) and len(r) == 4 and all(isinstance(x, (int, float)) for x in r)):
                raise MirrorenvError(f"{where}.rotate: must be [x, y, z, degrees], got {shown(r)}")
            m[:3, :3] = V.rotation(r[:3], float(r[3]))
        if "to_world" in item:
            try:
                t = np.asarray(item["to_world"], dtype=np.float64).reshape(4, 4)
            except (TypeError, ValueError):
                raise MirrorenvError(f"{where}.to_world: must be 16 numbers (a 4x4 matrix, "
                                     f"row-major)") from None
            m = t @ m
        scale = item.get("scale", 1.0)
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0 \
                or not math.isfinite(scale):
            raise MirrorenvError(f"{where}.scale: must be a positive number, got {shown(scale)}")
        name = V.safe_name(item.get("name") or path.stem +
                           (f"_r{item['rotate'][3]:g}" if "rotate" in item else ""))
        if name in names:
            raise MirrorenvError(f"{where}: a second environment named '{name}'; give each a 'name'")
        names.add(name)
        out.append({"file": str(path), "to_world": m.tolist(), "scale": float(scale), "name": name})
    return out


def _parameters(job: dict) -> list[dict]:
    """The product of the -D lists, integrators and spp: one dict per combination, with
    ``label`` naming the swept values."""
    defines = job.get("defines", {})
    _check_keys(defines, list(defines), "defines")
    axes = []
    for k, v in defines.items():
        vals = _as_list(v, f"defines.{k}")
        for x in vals:
            if isinstance(x, (dict, list)) or isinstance(x, bool):
                raise MirrorenvError(f"defines.{k}: must be a string or a number, got {shown(x)}")
        axes.append([("D", k, str(x)) for x in vals])
    integrators = _as_list(job.get("integrators", [None]), "integrators")
    for x in integrators:
        if x is not None and not isinstance(x, str):
            raise MirrorenvError(f"integrators: must be plugin type names, got {shown(x)}")
    axes.append([("integrator", None, x) for x in integrators])
    spps = _as_list(job.get("spp", [None]), "spp")
    for x in spps:
        if x is not None:
            _int(x, "spp", 1, 2 ** 31)
    axes.append([("spp", None, x) for x in spps])
    out = []
    for combo in itertools.product(*axes):
        p = {"defines": {}, "integrator": None, "spp": None, "label": []}
        for (kind, k, v), axis in zip(combo, axes):
            if kind == "D":
                p["defines"][k] = v
            else:
                p[kind] = v
            if len(axis) > 1:
                p["label"].append(f"{k or kind}-{v}")
        p["label"] = V.safe_name("_".join(p["label"]))
        out.append(p)
    return out


def _views(raw, scene, where_scene: str) -> list[tuple[str, str, int, list | None]]:
    """(name, split, sensor index, to_world or None) for every view of ``scene``."""
    sensors = scene.sensors()
    out = []
    for i, spec in enumerate(_as_list(raw if raw is not None else [{"sensors": [0]}], "views")):
        where = f"views[{i}]"
        _check_keys(spec, VIEW_KEYS, where)
        kinds = [k for k in ("sensors", "turntable", "sphere", "look_at") if k in spec]
        if len(kinds) != 1:
            raise MirrorenvError(f"{where}: needs exactly one of sensors, turntable, sphere, "
                                 f"look_at, got {', '.join(kinds) or 'none'}")
        kind = kinds[0]
        split = _choice(spec.get("split", "train"), ("train", "test"), f"{where}.split")
        prefix = V.safe_name(spec.get("name", "")) or None
        if kind == "sensors":
            idx = spec["sensors"]
            idx = list(range(len(sensors))) if idx == "all" else _as_list(idx, f"{where}.sensors")
            names = V.sensor_names(scene)
            for j in idx:
                _int(j, f"{where}.sensors", 0, len(sensors))
                out.append((f"{prefix}_{names[j]}" if prefix else names[j], split, j, None))
            continue
        s = _int(spec.get("sensor", 0), f"{where}.sensor", 0, len(sensors))
        base = V.sensor_to_world(sensors[s])
        bbox = scene.bbox()
        target = V.vec3(spec["target"], f"{where}.target") if "target" in spec else \
            V.orbit_target(base, list(bbox.min), list(bbox.max))
        up = V.vec3(spec["up"], f"{where}.up") if "up" in spec else V.world_up(base)
        if kind == "turntable":
            n = _int(spec["turntable"], f"{where}.turntable", 1, 100000)
            origin = base[:3, 3]
            if "radius" in spec:
                r = spec["radius"]
                if isinstance(r, bool) or not isinstance(r, (int, float)) or not r > 0:
                    raise MirrorenvError(f"{where}.radius: must be a positive number, got {shown(r)}")
                origin = target + float(r) * (origin - target) / np.linalg.norm(origin - target)
            poses = V.turntable(n, origin, target, up)
            stem = prefix or "turntable"
        elif kind == "sphere":
            if not isinstance(spec.get("hemisphere", False), bool):
                raise MirrorenvError(f"{where}.hemisphere: must be true or false, "
                                     f"got {shown(spec['hemisphere'])}")
            n = _int(spec["sphere"], f"{where}.sphere", 1, 100000)
            radius = spec.get("radius", float(np.linalg.norm(base[:3, 3] - target)))
            poses = V.sphere_views(n, target, radius, up=up, hemisphere=bool(spec.get("hemisphere", False)),
                                   seed=spec.get("seed", 0),
                                   distribution=spec.get("distribution", "fibonacci"))
            stem = prefix or ("hemisphere" if spec.get("hemisphere") else "sphere")
        else:
            poses = []
            for j, la in enumerate(_as_list(spec["look_at"], f"{where}.look_at")):
                _check_keys(la, LOOK_AT_KEYS, f"{where}.look_at[{j}]")
                if "origin" not in la or "target" not in la:
                    raise MirrorenvError(f"{where}.look_at[{j}]: needs origin and target")
                poses.append(V.look_at(V.vec3(la["origin"], f"{where}.look_at[{j}].origin"),
                                       V.vec3(la["target"], f"{where}.look_at[{j}].target"),
                                       V.vec3(la.get("up", up), f"{where}.look_at[{j}].up")))
            stem = prefix or "view"
        digits = max(3, len(str(len(poses) - 1)))
        out += [(f"{stem}_{k:0{digits}d}", split, s, m.tolist()) for k, m in enumerate(poses)]
    names = [v[0] for v in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise MirrorenvError(f"views: two views named '{dup[0]}' in {where_scene}; give the view "
                             f"sets distinct 'name's")
    return out


def plan(job, *, output=None, format=None, base=None, image_format=None, exposure=None,
         tonemap=None) -> Job:
    """Read and check ``job`` (a TOML path or a dict, paths relative to ``base``) and
    expand it into tasks. ``format``, ``image_format``, ``exposure`` and ``tonemap``,
    when given, override the job's keys. Loads every scene once (a scene that does not load is an error
    here, before any work) and checks environments, integrators and the output folder."""
    path = None
    if isinstance(job, (str, os.PathLike)):
        path = Path(job)
        raw = read_toml(path)
        base = path.resolve().parent
        name = path.stem
    elif isinstance(job, dict):
        raw, base, name = job, Path(base or ".").resolve(), "job"
    else:
        raise MirrorenvError(f"job: must be a TOML file or a dict, got {type(job).__name__}")
    _check_keys(raw, JOB_KEYS, f"job '{path}'" if path else "job")
    fmt = _choice(format or raw.get("format", "images"), FORMATS, "format")
    image_format = _choice(image_format or raw.get("image_format", "png" if fmt == "nerf" else "exr"),
                           IMAGE_FORMATS, "image_format")
    exposure = raw.get("exposure", 0.0) if exposure is None else exposure
    tonemap = raw.get("tonemap", "clip") if tonemap is None else tonemap
    if isinstance(exposure, bool) or not isinstance(exposure, (int, float)):
        raise MirrorenvError(f"exposure: must be a number of stops, got {exposure!r}")
    check_display_options(f"image.{image_format}", float(exposure), tonemap, "image_format")
    if fmt == "nerf" and image_format != "png":
        raise MirrorenvError("image_format: format 'nerf' writes png images (NeRF loaders "
                             "append .png to the file paths)")
    aovs = _as_list(raw.get("aovs", []), "aovs") if raw.get("aovs", []) != [] else []
    for a in aovs:
        _choice(a, AOVS, "aovs")
    seed = _int(raw.get("seed", 0), "seed")
    variant = raw.get("variant")
    if variant is not None and not isinstance(variant, str):
        raise MirrorenvError(f"variant: must be a string, got {shown(variant)}")
    if "scenes" not in raw:
        raise MirrorenvError(f"job '{path}': missing key 'scenes'" if path else "job: missing key 'scenes'")
    scenes = []
    for i, s in enumerate(_as_list(raw["scenes"], "scenes")):
        if not isinstance(s, str):
            raise MirrorenvError(f"scenes[{i}]: must be a file name, got {shown(s)}")
        p = Path(s) if Path(s).is_absolute() else base / s
        if not p.is_file():
            raise MirrorenvError(f"scenes[{i}] '{s}': file not found")
        scenes.append(p.resolve())
    envs = _environments(raw.get("environments"), base)
    params = _parameters(raw)
    if output is not None:
        out_dir = Path(output)
    elif "output" in raw:
        out_dir = base / raw["output"] if not Path(raw["output"]).is_absolute() else Path(raw["output"])
    else:
        out_dir = Path(name)
    out_dir = out_dir.resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise MirrorenvError(f"output '{out_dir}': exists and is not a folder")

    set_variant(variant)
    for p in params:
        if p["integrator"]:
            renderer.make_integrator(p["integrator"])   # an unknown plugin type fails here
    stems = [p.stem for p in scenes]
    tasks, groups = [], {}
    for sp in scenes:
        scene_label = V.safe_name(sp.stem if stems.count(sp.stem) == 1 else
                                  f"{sp.parent.name}_{sp.stem}")
        for p in params:
            scene = renderer.load_scene(str(sp), p["defines"])
            views = _views(raw.get("views"), scene, f"scene '{sp.name}'")
            for env in envs:
                group = "_".join(x for x in (scene_label, env and env["name"], p["label"]) if x)
                if group in groups:
                    raise MirrorenvError(f"scenes: two scenes give the output folder '{group}'")
                groups[group] = {"env": env, "sensors": {}, "scene": str(sp)}
                counters = {"train": 0, "test": 0}
                if fmt == "nerf" and len(views) > 1 and all(v[1] == "train" for v in views):
                    # No test views given: hold out every 8th view (LLFF's convention).
                    views = [(n, "test" if k % 8 == 0 else "train", s_, m)
                             for k, (n, _, s_, m) in enumerate(views)]
                for vname, split, s, pose in views:
                    # The render's own checks (film size, spp, memory, Dr.Jit's lanes),
                    # here: before the output folder exists.
                    renderer.check_film(scene, s, p["spp"], f"scene '{sp.name}'"
                                        + (f" ({p['label']})" if p["label"] else ""))
                    sensor = scene.sensors()[s]
                    size = [int(x) for x in sensor.film().crop_size()]
                    if pose is None:
                        pose_mi = V.sensor_to_world(sensor)
                    else:
                        pose_mi = np.asarray(pose)
                    if fmt == "nerf":
                        rel = f"{split}/r_{counters[split]}"
                        counters[split] += 1
                        groups[group]["sensors"].setdefault(s, V.camera_angle_x(sensor))
                    else:
                        rel = vname
                    spec = {"scene": str(sp), "defines": p["defines"], "integrator": p["integrator"],
                            "spp": p["spp"], "seed": seed, "sensor": s, "to_world": pose,
                            "env": env, "variant": variant, "aovs": aovs,
                            "exposure": float(exposure), "tonemap": tonemap,
                            "output": str(out_dir / group / f"{rel}.{image_format}"),
                            "threads": None}
                    tasks.append(Task(id=f"{group}/{rel}", group=group, view=vname, split=split,
                                      spec=spec, meta={"to_world": np.asarray(pose_mi).tolist(),
                                                        "transform_matrix": V.to_opengl(pose_mi).tolist(),
                                                        "width": size[0], "height": size[1]}))
            del scene
    return Job(path=path, name=name, base=base, output=out_dir, format=fmt, tasks=tasks, groups=groups)
