"""The viewer's renderer core: one object that holds a scene, a camera, a renderer
choice, an environment, live parameters and display settings, and turns them into
frames. The web page (:mod:`mirrorenv.viewer.server`) and the Jupyter widget
(:mod:`mirrorenv.viewer.widget`) both drive it, through :class:`mirrorenv.viewer.session.Session`.

The scene the core renders is *always* an XML document it writes itself
(:meth:`ViewerCore.scene_xml`): the user's scene with its sensor, environment emitter
and integrator replaced by the viewer's and its ``<default>`` values set to the live
defines. "Save this view" writes exactly that document, so ``mirrorenv render`` of the
export renders what the viewer shows (same sensor, same seed, same bits for the
deterministic passes; ``tests/test_viewer_browser.py`` checks it).

Camera: an orbit around the scene's target (:func:`mirrorenv.rendering.views.orbit_target`
of the scene's first sensor), starting at that sensor's pose: ``yaw``/``pitch`` in
degrees about the world up axis (:func:`mirrorenv.rendering.views.world_up`),
``distance`` from the target in scene units, the target moved by panning; the pose is
:func:`mirrorenv.rendering.views.look_at` (Mitsuba's ``<lookat>``).

Frames. :meth:`ViewerCore.step` renders what the state asks for next:

- after any change (camera or setting), one *preview* frame (``mi.render``'s fast
  atomic splats; raster draws);
- then, while nothing changes, *refining* passes: ``mirror`` and ``envmapping`` (whose
  local shading of diffuse surfaces is Monte Carlo too) add one deterministic pass of
  1 spp per step (seed = pass index, :func:`mirrorenv.rendering.renderer.render`) and
  show their mean, up to ``max_spp``; ``raster`` has nothing to refine. Where the
  footprint filter acts (a mirrorenv emitter, ``filter`` not ``"none"``), pass ``k``
  renders one sub-pixel stratum of the ``max_spp`` grid (:func:`stratum_order`), so
  that the refinement converges as an ``max_spp``-spp render does (a 1-spp render
  would sample every pass at the pixel centre). With ``max_spp=1``, or without the
  filter, the first refined frame is exactly ``mirrorenv render --spp 1 --seed 0`` of
  the export, and pass ``k`` the same with ``--seed k``.

A caller that renders from a loop and takes the newest state before each step drops
stale camera states instead of queueing them (the latest state wins).
"""

from __future__ import annotations

import copy
import math
import tempfile
import time
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
import shutil

import numpy as np

from ..data import find_scene, hdri, hdris
from ..io.cubelayouts import write_cube
from ..io.images import (atomic_output, check_writable, linear_to_srgb, read_image, tonemap,
                         TONEMAPS, write_image)
from ..raster import create_context, Renderer
from .. import forms
from ..rendering.footprint import FILTERS
from ..rendering.registry import set_variant
from ..rendering.renderer import (check_film, load_scene, make_integrator, render,
                                  reraise_input_error)
from ..rendering.views import (_basis, camera_angle_x, frame, look_at, orbit_target, rotation,
                               safe_name, sensor_to_world, set_sensor_to_world, vec3, world_up)
from ..runtime.errors import MirrorenvError
from ..runtime.resources import check_render
from ..tools.convert import convert

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Renderer names: Mitsuba integrators and the OpenGL pipeline, each lookup.
RENDERERS = ("mirror", "envmapping-fragment", "envmapping-vertex", "raster-fragment",
             "raster-vertex")
#: Environment forms (:mod:`mirrorenv.forms`), each drawn by its emitter plugin.
FORMS = forms.names()
#: Emitter plugin of each form, the one the footprint filter reaches
#: (:func:`mirrorenv.forms.filtered_emitter`: ``latlongmap`` for the lat-long form).
FORM_EMITTER = {name: forms.filtered_emitter(name) for name in FORMS}
#: Emitter types the viewer's environment replaces (:func:`mirrorenv.forms.emitter_types`).
ENV_TYPES = forms.emitter_types()
#: The environment named "scene": the scene's own emitter.
SCENE_ENV = "scene"
COMPARE_MODES = ("split", "difference")
#: Largest image side and accumulated sample count the viewer accepts.
MAX_SIDE = 4096
MAX_SPP = 1 << 16
#: Defines the viewer sets itself (the sensor, the sampler and the integrator are its own).
CONTROLLED_DEFINES = ("res", "height", "width", "spp", "integrator")
#: Pitch is kept off the poles, where the look-at frame flips.
MAX_PITCH = 89.0


def _number(value, name: str, lo: float, hi: float) -> float:
    if isinstance(value, bool):
        raise MirrorenvError(f"{name}: must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(x) or not lo <= x <= hi:
        raise MirrorenvError(f"{name}: must be a number in [{lo:g}, {hi:g}], got {value!r}")
    return x


def _integer(value, name: str, lo: int, hi: int) -> int:
    x = _number(value, name, lo, hi)
    if x != int(x):
        raise MirrorenvError(f"{name}: must be an integer in [{lo}, {hi}], got {value!r}")
    return int(x)


def _choice(value, name: str, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise MirrorenvError(f"{name}: must be one of {', '.join(choices)}, got {value!r}")
    return value


def _float_text(x: float) -> str:
    """``x`` as the shortest text that parses back to the same float32 (XML values)."""
    return repr(float(np.float32(x)))


@dataclass
class Camera:
    """An orbit camera: ``target`` (3,), ``distance`` > 0, ``yaw``/``pitch`` in degrees
    about ``up`` (the world axis), ``x_fov`` horizontal field of view in degrees."""
    target: np.ndarray
    distance: float
    yaw: float
    pitch: float
    up: np.ndarray
    x_fov: float

    @classmethod
    def from_sensor(cls, to_world, bbox_min, bbox_max, x_fov: float) -> "Camera":
        origin, _, _ = frame(to_world)
        target = orbit_target(to_world, bbox_min, bbox_max)
        up = world_up(to_world)
        offset = origin - target
        distance = float(np.linalg.norm(offset))
        t1, t2 = _tangents(up)
        h = float(np.dot(offset, up))
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, h / distance))))
        yaw = math.degrees(math.atan2(float(np.dot(offset, t2)), float(np.dot(offset, t1))))
        return cls(np.asarray(target, np.float64), distance, yaw, pitch, up, float(x_fov))

    def origin(self) -> np.ndarray:
        t1, t2 = _tangents(self.up)
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        d = math.cos(p) * (math.cos(y) * t1 + math.sin(y) * t2) + math.sin(p) * self.up
        return self.target + self.distance * d

    def to_world(self) -> np.ndarray:
        """Camera-to-world ``(4, 4)`` (Mitsuba's frame), float32-representable values."""
        m = look_at(self.origin(), self.target, self.up)
        return m.astype(np.float32).astype(np.float64)

    def orbit(self, d_yaw: float, d_pitch: float) -> None:
        self.yaw = (self.yaw + d_yaw + 180.0) % 360.0 - 180.0
        self.pitch = max(-MAX_PITCH, min(MAX_PITCH, self.pitch + d_pitch))

    def pan(self, dx: float, dy: float) -> None:
        """Move the target by ``dx``, ``dy`` image widths (right, up)."""
        m = self.to_world()
        width = 2.0 * self.distance * math.tan(math.radians(self.x_fov) / 2.0)
        # Mitsuba's camera +X points to the image's left.
        self.target = self.target - dx * width * m[:3, 0] + dy * width * m[:3, 1]

    def zoom(self, factor: float) -> None:
        self.distance = max(1e-3, self.distance * factor)


def _tangents(up):
    """Two unit vectors ``(t1, t2)`` with ``(t1, t2, up)`` right-handed orthonormal:
    yaw 0 is along ``t1``, yaw 90 along ``t2``."""
    b = _basis(up)
    return b[0], b[1]


@contextmanager
def _resolver_with(folder):
    """Mitsuba's file resolver with ``folder`` searched first, restored afterwards."""
    import mitsuba as mi
    fr = mi.file_resolver()
    saved = [str(fr[i]) for i in range(len(fr))]
    fr.prepend(str(folder))
    try:
        yield
    finally:
        fr.clear()
        for p in saved:
            fr.append(p)


_SRGB8 = None
#: Float32 bit patterns per bucket of the display table (4096 ulps each).
_SRGB8_SHIFT = 12


def _srgb8_tables():
    """The code at the start of every bucket of float32 bit patterns in [0, 1], and the
    threshold of the next code (+inf after 255): each bucket holds at most one step."""

    def code(bits):
        return np.round(linear_to_srgb(bits.view(np.float32)) * 255.0)
    # For each code k = 1..255, the smallest float32 whose code is >= k (bisection over
    # the bit patterns, which order non-negative floats).
    lo = np.zeros(255, np.uint32)
    hi = np.full(255, np.float32(1.0).view(np.uint32), np.uint32)
    k = np.arange(1, 256, dtype=np.float64)
    while np.any(hi - lo > 1):
        mid = lo + (hi - lo) // 2
        up = code(mid) >= k
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
    starts = (np.arange((int(np.float32(1.0).view(np.uint32)) >> _SRGB8_SHIFT) + 1, dtype=np.uint32)
              << _SRGB8_SHIFT)
    base = code(starts).astype(np.uint8)
    nxt = np.append(hi.view(np.float32), np.float32(np.inf))[base]
    last = (starts + ((1 << _SRGB8_SHIFT) - 1)).view(np.float32)
    assert np.all(code(last.view(np.uint32)) <= base.astype(np.float64) + 1)
    return base, nxt


def stratum_order(spp: int) -> np.ndarray:
    """The order in which the refining passes visit the ``spp`` sub-pixel strata of the
    footprint filter (:func:`mirrorenv.rendering.footprint.strata`): a fixed
    pseudo-random permutation (seed 0), so that the first N passes are N strata drawn
    without replacement from the whole pixel (row-major order would fill its top rows
    first) and ``spp`` passes visit every stratum once."""
    return np.random.default_rng(0).permutation(int(spp))


def srgb8(x: np.ndarray) -> np.ndarray:
    """``round(linear_to_srgb(x) * 255)`` as uint8 for display-linear ``x`` in [0, 1]
    (:func:`mirrorenv.io.images.linear_to_srgb`, what PNG outputs store), bit for bit,
    from a table over float32 bit patterns (the display step of every frame: two
    lookups instead of a power law per pixel)."""
    global _SRGB8
    if _SRGB8 is None:
        _SRGB8 = _srgb8_tables()
    base, nxt = _SRGB8
    x = np.clip(np.asarray(x, np.float32), 0.0, 1.0)
    i = x.view(np.uint32) >> _SRGB8_SHIFT
    return base[i] + (x >= nxt[i]).astype(np.uint8)


@dataclass
class Frame:
    """One frame: ``image`` linear radiance ``(H, W, 3)`` float32 (the comparison view
    already composed), ``pixels`` the displayed sRGB ``(H, W, 3)`` uint8, ``spp`` samples
    accumulated (0 for raster), ``final``: no further refinement will follow until the
    state changes, ``seconds`` spent rendering it, ``kind`` "preview" or "refine"."""
    image: np.ndarray
    pixels: np.ndarray
    spp: int
    final: bool
    seconds: float
    kind: str
    version: int


class _Channel:
    """One renderer's accumulation (the primary, or the comparison's second)."""

    def __init__(self, name: str):
        self.name = name
        self.sum = None
        self.passes = 0
        self.image = None

    def reset(self):
        self.sum, self.passes, self.image = None, 0, None


class ViewerCore:
    """The renderer core (module docstring). ``scene``: a bundled name or an XML file;
    ``defines``: its ``$name`` values; ``width``/``height``: the image in pixels;
    the other keywords are :meth:`update`'s parameters."""

    def __init__(self, scene, *, defines: dict | None = None, width: int = 320,
                 height: int = 240, variant: str | None = None, **settings):
        set_variant(variant)
        import mitsuba as mi
        if not mi.is_rgb:
            raise MirrorenvError(f"variant {mi.variant()}: the viewer works in RGB variants")
        self.path = find_scene(str(scene)).resolve()
        if not self.path.is_file():
            raise MirrorenvError(f"scene '{scene}': file not found")
        try:
            self._xml = ET.fromstring(self.path.read_text())
        except (OSError, UnicodeDecodeError, ET.ParseError) as e:
            raise MirrorenvError(f"scene '{self.path}': unreadable XML ({e})") from None
        self.scene_defaults = {d.get("name"): d.get("value") for d in self._xml.iter("default")
                               if d.get("name")}
        self.width = _integer(width, "width", 8, MAX_SIDE)
        self.height = _integer(height, "height", 8, MAX_SIDE)
        check_render(self.width, self.height, 1, 1, what="viewer")
        self._cache = Path(tempfile.mkdtemp(prefix="mirrorenv-view-"))
        self.settings = {"renderer": "envmapping-fragment", "environment": SCENE_ENV,
                         "form": "latlong", "rotation": 0.0, "eta": None, "max_depth": None,
                         "split_depth": None, "filter": None, "exposure": 0.0,
                         "tonemap": "clip", "compare": None, "compare_mode": "split",
                         "split": 0.5, "max_spp": 256}
        self.defines = {}
        self._set_defines(defines or {})
        self.version = 0            # bumped by every change: a frame shows one version
        self._scene = None          # the loaded mi.Scene (None: reload before the next frame)
        self._raster = None
        self._gl = None
        self._integrators = {}
        self._previews = {}         # renderer name -> its frozen preview render (this scene)
        self._pipelines = None      # (renderer, compare) the integrators were built for
        self._channels = []
        self._rendered = -1         # the version of the last preview frame
        self._final = False
        self._good = None           # (settings, defines) of the last frame rendered
        self._recompose = False     # only the display changed: compose the frame again
        self._load_original()
        self.update(**settings)

    # ------------------------------------------------------------------ state

    def _load_original(self):
        """Read the scene once as written: its sensor's pose and field of view, its
        bounds (for the orbit target) and its environment's rotation."""
        scene = load_scene(str(self.path), self._user_defines())
        sensors = scene.sensors()
        if not sensors:
            raise MirrorenvError(f"scene '{self.path}': has no sensor")
        try:
            x_fov = math.degrees(camera_angle_x(sensors[0]))
        except MirrorenvError:
            raise MirrorenvError(f"scene '{self.path}': the viewer needs a perspective "
                                 f"sensor") from None
        bbox = scene.bbox()
        self.home = Camera.from_sensor(sensor_to_world(sensors[0]), list(bbox.min),
                                       list(bbox.max), x_fov)
        self.camera = copy.deepcopy(self.home)
        env = scene.environment()
        self._env_to_world = np.eye(4)
        if env is not None:
            import mitsuba as mi
            params = mi.traverse(env)
            if "to_world" in params:
                m = np.array(params["to_world"].matrix, np.float64).reshape(4, 4)
                self._env_to_world = m
        self._scene_env_file = self._scene_envmap_file()

    def _scene_envmap_file(self):
        """The file of the scene's ``envmap`` (lat-long), resolved, or ``None``."""
        import mitsuba as mi
        for el in self._xml.findall("emitter"):
            if el.get("type") in (forms.form_class("latlong").plugin, FORM_EMITTER["latlong"]):
                for s in el.findall("string"):
                    if s.get("name") == "filename":
                        name = self._substitute(s.get("value", ""))
                        with _resolver_with(self.path.parent):
                            p = Path(str(mi.file_resolver().resolve(name)))
                        return p if p.is_file() else None
        return None

    def _substitute(self, text: str) -> str:
        values = {**self.scene_defaults, **self._user_defines()}
        for k in sorted(values, key=len, reverse=True):
            text = text.replace(f"${k}", str(values[k]))
        return text

    def _user_defines(self) -> dict:
        return dict(self.defines)

    def _set_defines(self, defines: dict):
        if not isinstance(defines, dict):
            raise MirrorenvError(f"defines: must be a mapping NAME -> value, got {defines!r}")
        out = dict(self.defines)
        for k, v in defines.items():
            if k not in self.scene_defaults:
                raise MirrorenvError(f"define '{k}': the scene declares no such parameter "
                                     f"(it has: {', '.join(sorted(self.live_defines())) or 'none'})")
            if k in CONTROLLED_DEFINES:
                raise MirrorenvError(f"define '{k}': set by the viewer itself")
            text = str(v)
            if len(text) > 256 or any(c in text for c in "<>&\"\n"):
                raise MirrorenvError(f"define '{k}': value {text[:40]!r} is not a plain value")
            out[k] = text
        self.defines = out

    def live_defines(self) -> dict:
        """The scene's ``<default>`` parameters the viewer lets the user change, with
        their current values."""
        return {k: self.defines.get(k, v) for k, v in self.scene_defaults.items()
                if k not in CONTROLLED_DEFINES}

    def update(self, **changes) -> None:
        """Change settings (each validated; a bad value raises :class:`MirrorenvError`
        naming it and changes nothing):

        ``renderer`` (:data:`RENDERERS`); ``environment`` (``"scene"`` or a bundled HDRI
        name); ``form`` (:data:`FORMS`); ``rotation`` (degrees about the world up axis);
        ``eta`` (the index of refraction: the scene's ``ior``/``eta`` define);
        ``max_depth``, ``split_depth`` (``mirror``'s, ``None``: the integrator's
        defaults); ``filter`` (:data:`mirrorenv.rendering.footprint.FILTERS`: the
        integrators' footprint filter, ``None``: their default ``"footprint"``; for
        ``raster``, ``"none"`` draws without mipmaps and otherwise with mirrorenv's
        pyramid; it filters mirrorenv's emitters, which draw every environment the
        viewer writes, while a scene's own stock ``envmap`` stays point-sampled); ``exposure`` (EV), ``tonemap`` (:data:`mirrorenv.io.images.TONEMAPS`);
        ``compare`` (a second renderer or ``None``), ``compare_mode`` (``split`` or
        ``difference``), ``split`` (the split line's position, 0-1); ``max_spp``
        (progressive limit); ``defines`` (scene parameters, a mapping)."""
        new = dict(self.settings)
        defines = None
        for key, value in changes.items():
            if key == "renderer":
                new[key] = _choice(value, key, RENDERERS)
            elif key == "compare":
                new[key] = None if value in (None, "", "none") else _choice(value, key, RENDERERS)
            elif key == "compare_mode":
                new[key] = _choice(value, key, COMPARE_MODES)
            elif key == "environment":
                new[key] = _choice(value, key, (SCENE_ENV,) + tuple(hdris()))
            elif key == "form":
                new[key] = _choice(value, key, FORMS)
            elif key == "rotation":
                new[key] = _number(value, key, -360.0, 360.0)
            elif key == "eta":
                new[key] = None if value in (None, "") else _number(value, key, 1.0, 4.0)
            elif key == "max_depth":
                new[key] = None if value in (None, "") else _integer(value, key, 0, 64)
            elif key == "split_depth":
                new[key] = None if value in (None, "") else _integer(value, key, 0, 8)
            elif key == "filter":
                new[key] = None if value in (None, "") else _choice(value, key, FILTERS)
            elif key == "exposure":
                new[key] = _number(value, key, -20.0, 20.0)
            elif key == "tonemap":
                new[key] = _choice(value, key, TONEMAPS)
            elif key == "split":
                new[key] = _number(value, key, 0.0, 1.0)
            elif key == "max_spp":
                new[key] = _integer(value, key, 1, MAX_SPP)
            elif key == "defines":
                defines = value
            else:
                raise MirrorenvError(f"{key}: not a viewer setting (settings: "
                                     f"{', '.join(sorted(self.settings))}, defines)")
        if new["eta"] is not None and self._eta_define() is None:
            raise MirrorenvError("eta: the scene has no 'ior' or 'eta' parameter")
        if new["form"] != "latlong" and new["environment"] == SCENE_ENV and self._scene_env_file is None:
            raise MirrorenvError("form: the scene's environment is not a lat-long envmap file; "
                                 "pick a bundled HDRI to change its form")
        old_defines = dict(self.defines)
        if defines is not None:
            self._set_defines(defines)
        display_only = {"exposure", "tonemap", "split", "compare_mode"}
        scene_keys = {"environment", "form", "rotation", "eta", "max_depth", "split_depth", "filter"}
        changed = {k for k in new if new[k] != self.settings.get(k)}
        self.settings = new
        if changed & scene_keys or self.defines != old_defines:
            self._scene = None
            self._pipelines = None
        if changed - display_only - {"max_spp"} or self.defines != old_defines:
            self.version += 1
        elif changed:
            self._recompose = bool(changed & display_only)
            if "max_spp" in changed:
                if any(ch.passes > new["max_spp"] for ch in self._channels):
                    self.version += 1        # fewer than accumulated: start again
                else:
                    self._final = False      # go on accumulating at the new limit

    def _eta_define(self):
        for k in ("ior", "eta", "int_ior"):
            if k in self.scene_defaults:
                return k
        return None

    def orbit(self, d_yaw: float, d_pitch: float) -> None:
        """Turn the camera ``d_yaw``, ``d_pitch`` degrees about the target."""
        self.camera.orbit(_number(d_yaw, "dx", -1e4, 1e4), _number(d_pitch, "dy", -1e4, 1e4))
        self.version += 1

    def pan(self, dx: float, dy: float) -> None:
        """Move the target ``dx``, ``dy`` image widths right and up."""
        self.camera.pan(_number(dx, "dx", -100, 100), _number(dy, "dy", -100, 100))
        self.version += 1

    def zoom(self, factor: float) -> None:
        """Scale the distance to the target by ``factor`` (< 1: closer)."""
        self.camera.zoom(_number(factor, "factor", 1e-3, 1e3))
        self.version += 1

    def set_camera(self, yaw=None, pitch=None, distance=None, target=None) -> None:
        """Set the orbit's parameters directly (degrees, scene units)."""
        if yaw is not None:
            self.camera.yaw = _number(yaw, "yaw", -360, 360)
        if pitch is not None:
            self.camera.pitch = _number(pitch, "pitch", -MAX_PITCH, MAX_PITCH)
        if distance is not None:
            self.camera.distance = _number(distance, "distance", 1e-3, 1e6)
        if target is not None:
            self.camera.target = vec3(target, "target")
        self.version += 1

    def reset_camera(self) -> None:
        self.camera = copy.deepcopy(self.home)
        self.version += 1

    # ------------------------------------------------------------------ the scene XML

    def _environment_element(self):
        """The viewer's environment emitter element, or ``None`` to keep the scene's."""
        s = self.settings
        if s["environment"] == SCENE_ENV and s["form"] == "latlong" and s["rotation"] == 0.0:
            return None
        source = self._scene_env_file if s["environment"] == SCENE_ENV else hdri(s["environment"])
        r = np.eye(4)
        r[:3, :3] = rotation(self.home.up, s["rotation"])
        to_world = r @ self._env_to_world
        el = ET.Element("emitter", type=FORM_EMITTER[s["form"]])
        ET.SubElement(el, "string", name="filename", value=str(self._env_file(source, s["form"])))
        t = ET.SubElement(el, "transform", name="to_world")
        ET.SubElement(t, "matrix", value=" ".join(_float_text(x) for x in to_world.ravel()))
        return el

    def _env_file(self, source: Path, form: str) -> Path:
        """``source`` (a lat-long EXR) in ``form``: the file itself, or its conversion
        (:func:`mirrorenv.tools.convert.convert`, cached per viewer)."""
        if form == "latlong":
            return source
        out = self._cache / f"{source.stem}_{form}.exr"
        if out.is_file():
            return out
        latlong = read_image(source)[..., :3]
        # Resolutions for the bundled 1024 x 512 HDRIs, each with the lat-long's density
        # at the equator: cube faces of 256, cylinder rows of 341 (3:1, 1023 columns),
        # sphere/angular maps of 512.
        size = {"cube": max(16, latlong.shape[0] // 2),
                "cylinder": max(1, latlong.shape[1] // 3)}.get(form, latlong.shape[0])
        env = convert(latlong, "latlong", form, size=size, samples=2, progress=False)
        if form == "cube":
            write_cube(str(out), env, layout="cross_h")
        else:
            write_image(out, env)
        return out

    def _integrator_element(self, name: str):
        s = self.settings
        if name.startswith("envmapping") or name.startswith("raster"):
            el = ET.Element("integrator", type="envmapping")
            ET.SubElement(el, "string", name="lookup", value=name.split("-", 1)[1])
        else:
            el = ET.Element("integrator", type="mirror")
            for key in ("max_depth", "split_depth"):
                if s[key] is not None:
                    ET.SubElement(el, "integer", name=key, value=str(s[key]))
        if s["filter"] is not None:
            ET.SubElement(el, "string", name="filter", value=s["filter"])
        return el

    def sensor_element(self):
        """The viewer's camera as a Mitsuba ``<sensor>`` element: the scene's first
        sensor with its pose, field of view, film size, sampler and reconstruction
        filter (``box``) replaced (its clip planes and film format are kept)."""
        original = self._xml.find("sensor")
        el = copy.deepcopy(original) if original is not None else ET.Element("sensor", type="perspective")
        el.set("type", "perspective")
        for child in list(el):
            name = child.get("name")
            if (child.tag == "transform" and name == "to_world") or child.tag == "sampler" or \
                    (child.tag in ("float", "string") and name in ("fov", "fov_axis")):
                el.remove(child)
        ET.SubElement(el, "float", name="fov", value=_float_text(self.camera.x_fov))
        ET.SubElement(el, "string", name="fov_axis", value="x")
        t = ET.SubElement(el, "transform", name="to_world")
        ET.SubElement(t, "matrix", value=" ".join(_float_text(x) for x in self.camera.to_world().ravel()))
        sampler = ET.SubElement(el, "sampler", type="independent")
        ET.SubElement(sampler, "integer", name="sample_count", value="1")
        film = el.find("film")
        if film is None:
            film = ET.SubElement(el, "film", type="hdrfilm")
        for child in list(film):
            if (child.tag == "integer" and child.get("name") in ("width", "height")) or \
                    child.tag == "rfilter":
                film.remove(child)
        # A box filter: each sample counts in its own pixel only, so the mean of N
        # progressive 1-spp passes is the N-spp render. With a splatting filter (the
        # teapot's Gaussian) each 1-spp pass is a ratio estimator over a few splats, which
        # amplifies outliers: measured 1.8x the RMS error of one 16-spp render.
        ET.SubElement(film, "rfilter", type="box")
        ET.SubElement(film, "integer", name="width", value=str(self.width))
        ET.SubElement(film, "integer", name="height", value=str(self.height))
        return el

    def sensor_xml(self) -> str:
        """:meth:`sensor_element` as text: a snippet to paste into a scene."""
        el = self.sensor_element()
        ET.indent(el)
        return ET.tostring(el, encoding="unicode") + "\n"

    def scene_xml(self, renderer: str | None = None) -> str:
        """The complete scene the viewer renders with ``renderer`` (default: the
        primary): the user's XML with the viewer's sensor, environment and integrator,
        its defaults set to the live defines, relative file names made absolute where
        they name a file beside the scene."""
        root = copy.deepcopy(self._xml)
        values = self._user_defines()
        eta = self.settings["eta"]
        if eta is not None:
            values[self._eta_define()] = _float_text(eta)
        for d in root.iter("default"):
            if d.get("name") in values:
                d.set("value", values[d.get("name")])
            elif d.get("name") == "spp":
                d.set("value", "1")
        for child in list(root):
            if child.tag in ("sensor", "integrator"):
                root.remove(child)
        env = self._environment_element()
        if env is not None:
            for child in list(root):
                if child.tag == "emitter" and child.get("type") in ENV_TYPES:
                    root.remove(child)
            root.append(env)
        for s in root.iter("string"):
            if s.get("name") == "filename":
                v = s.get("value", "")
                if "$" not in v and not Path(v).is_absolute() and (self.path.parent / v).is_file():
                    s.set("value", str((self.path.parent / v).resolve()))
        root.insert(0, self._integrator_element(renderer or self.settings["renderer"]))
        root.insert(1, self.sensor_element())
        ET.indent(root)
        return ET.tostring(root, encoding="unicode") + "\n"

    # ------------------------------------------------------------------ rendering

    def _load(self):
        xml = self.scene_xml()
        try:
            with _resolver_with(self.path.parent):   # the scene's own relative files ($envmap ...)
                self._scene = load_scene(xml)
        except MirrorenvError as e:
            if self.settings["filter"] is not None and 'string "filter"' in str(e):
                raise MirrorenvError(f"filter: the {self._integrator_element(self.settings['renderer']).get('type')} "
                                     f"integrator has no footprint filter in this version") from None
            raise
        self._raster = None
        self._integrators = {}
        self._previews = {}

    def _load_pipelines(self):
        """The integrators and the OpenGL renderer the renderer choices need (the
        OpenGL scene is uploaded once per loaded scene)."""
        self._integrators = {}
        self._previews = {}
        for name in {self.settings["renderer"], self.settings["compare"]} - {None}:
            if not name.startswith("raster"):
                root = ET.fromstring(self.scene_xml(name))
                el = root.find("integrator")
                props = {c.get("name"): (int(c.get("value")) if c.tag == "integer" else c.get("value"))
                         for c in el}
                self._integrators[name] = make_integrator(el.get("type"), **props)
        if self._raster is None and any(n and n.startswith("raster") for n in
                                        (self.settings["renderer"], self.settings["compare"])):
            if self._gl is None:
                self._gl = create_context()
            # The footprint filter's OpenGL form: mirrorenv's pyramid, levels chosen by
            # GL's trilinear rule (filter="none": the base level only, as a point lookup).
            self._raster = Renderer(self._scene, ctx=self._gl,
                                    mipmaps="none" if self.settings["filter"] == "none" else "pyramid")

    def _move_camera(self):
        m = self.camera.to_world()
        set_sensor_to_world(self._scene.sensors()[0], m)
        if self._raster is not None:
            self._raster.scene.camera.to_world = m

    def _render(self, channel: _Channel, preview: bool) -> np.ndarray:
        """One pass of ``channel``'s renderer: ``(H, W, 3)`` float32."""
        name = channel.name
        if name.startswith("raster"):
            return self._raster.render(name.split("-", 1)[1])
        if preview:
            img = self._preview(name)
        else:
            # With the footprint filter a 1-spp render samples the pixel centre, so the
            # refining passes each take one stratum of the max_spp grid instead
            # (footprint.sample_rays), in stratum_order: the mean of all passes is the
            # max_spp render's strata, and of the first N a sample of N of them.
            integ = self._integrators[name]
            limit = self.settings["max_spp"]
            integ.footprint_spp, integ.footprint_first = limit, int(stratum_order(limit)[channel.passes])
            try:
                img = render(self._scene, spp=1, seed=channel.passes, integrator=integ,
                             numpy=True, progress=False)
            finally:       # the previews' recordings were made with the defaults
                integ.footprint_spp, integ.footprint_first = None, 0
        return np.ascontiguousarray(img[..., :3], dtype=np.float32)

    def _preview(self, name: str) -> np.ndarray:
        """A preview frame of integrator ``name``: ``mi.render`` at 1 spp, seed 0, atomic
        splats (the box filter puts each sample in its own pixel), as a *frozen* function
        (``dr.freeze``). Its first call per loaded scene records the kernels; each later
        call (a moved camera: the sensor's new ``to_world`` is an input found in the
        scene) replays them, without tracing the integrator in Python again: 7 of the
        45 ms of CPU time of an ``envmapping`` teapot frame at 320 x 240. The same
        floats as the unfrozen render (``tests/test_viewer.py`` test16).

        The first preview of a loaded scene is traced: the plugins make their lazy
        state then (a pyramid's level tables, solid angles), which a recording would
        otherwise create inside itself and keep. A scene whose plugins hold Dr.Jit state
        that Dr.Jit cannot traverse (arrays in plain Python objects; mirrorenv's forms
        and pyramids declare theirs) cannot be recorded: Dr.Jit refuses, and that
        scene's previews stay traced."""
        import drjit as dr
        import mitsuba as mi

        def traced(scene, integrator):
            return mi.render(scene, integrator=integrator, spp=1, seed=0)
        run = self._previews.get(name)
        if run is None:
            check_film(self._scene, 0, 1)             # the resource guard, once per scene
            run, self._previews[name] = traced, dr.freeze(traced)
        try:
            try:
                return np.array(run(self._scene, self._integrators[name]))
            except RuntimeError as e:
                if run is traced or "error encountered while recording" not in str(e):
                    raise
                self._previews[name] = traced
                return np.array(traced(self._scene, self._integrators[name]))
        except MirrorenvError:
            raise
        except Exception as e:
            reraise_input_error(e)
            raise

    def reset_after_error(self) -> None:
        """After :meth:`step` raised (a setting the scene or an integrator refused):
        go back to the settings of the last frame rendered (or stop trying, when no
        frame was ever rendered)."""
        if self._good is None:
            self._rendered, self._final, self._recompose = self.version, True, False
            return
        self.settings, self.defines = dict(self._good[0]), dict(self._good[1])
        self._scene = None
        self._pipelines = None
        self.version += 1

    def needs_work(self) -> bool:
        """Whether :meth:`step` would render something (otherwise the view is final)."""
        return self._rendered != self.version or not self._final or self._recompose

    def step(self) -> Frame | None:
        """Render the next frame the state asks for (module docstring), or ``None``
        when the view is final and nothing changed."""
        t0 = time.perf_counter()
        if self._rendered != self.version:
            if self._scene is None:
                self._load()
            if self._pipelines != (self.settings["renderer"], self.settings["compare"]):
                self._load_pipelines()
                self._pipelines = (self.settings["renderer"], self.settings["compare"])
            self._move_camera()
            self._channels = [_Channel(n) for n in (self.settings["renderer"], self.settings["compare"]) if n]
            for ch in self._channels:
                ch.image = self._render(ch, preview=True)
            self._rendered = self.version
            self._good = (dict(self.settings), dict(self.defines))
            self._final = all(ch.name.startswith("raster") for ch in self._channels)
            self._recompose = False
            return self._frame("preview", t0)
        if not self._final:
            done = True
            for ch in self._channels:
                if ch.name.startswith("raster"):
                    continue
                limit = self.settings["max_spp"]
                if ch.passes >= limit:
                    continue
                img = self._render(ch, preview=False)
                ch.sum = img.astype(np.float64) if ch.sum is None else ch.sum + img
                ch.passes += 1
                ch.image = (ch.sum / ch.passes).astype(np.float32)
                done = done and ch.passes >= limit
            self._final = done
            self._recompose = False
            return self._frame("refine", t0)
        if self._recompose:
            self._recompose = False
            return self._frame("refine", t0)
        return None

    def _frame(self, kind: str, t0: float) -> Frame:
        s = self.settings
        a = self._channels[0].image
        if len(self._channels) > 1:
            b = self._channels[1].image
            if s["compare_mode"] == "difference":
                a = np.abs(a - b)
            else:
                a = a.copy()
                k = int(round(s["split"] * self.width))
                a[:, k:] = b[:, k:]
        pixels = srgb8(tonemap(a, s["exposure"], s["tonemap"]))
        if len(self._channels) > 1 and s["compare_mode"] == "split":
            k = int(round(s["split"] * self.width))
            if 0 < k < self.width:
                pixels[:, k - 1:k] = 255         # the split line
        spp = min((ch.passes for ch in self._channels if not ch.name.startswith("raster")), default=0)
        return Frame(a, pixels, spp, self._final, time.perf_counter() - t0, kind, self.version)

    # ------------------------------------------------------------------ state out

    def status(self) -> dict:
        """Everything the page shows and can set (JSON-serializable)."""
        c = self.camera
        return {"scene": str(self.path), "width": self.width, "height": self.height,
                "settings": dict(self.settings), "defines": self.live_defines(),
                "camera": {"yaw": c.yaw, "pitch": c.pitch, "distance": c.distance,
                           "target": [float(x) for x in c.target]},
                "choices": {"renderer": list(RENDERERS), "environment": [SCENE_ENV] + hdris(),
                            "form": list(FORMS), "tonemap": list(TONEMAPS), "filter": list(FILTERS),
                            "compare_mode": list(COMPARE_MODES)},
                "eta_define": self._eta_define()}

    def export(self, folder, name: str = "view", frame: Frame | None = None) -> dict:
        """"Save this view" into ``folder``: ``NAME_sensor.xml`` (the camera as a sensor
        snippet), ``NAME.xml`` (the whole scene as the viewer renders it; environment
        files converted to another form are copied beside it), and, with ``frame``,
        ``NAME.exr`` (linear radiance) and ``NAME.png`` (as displayed). Returns the paths."""
        name = safe_name(name) or "view"
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        out = {}
        xml = self.scene_xml()
        for p in self._cache.glob("*.exr"):
            if str(p) in xml:
                dst = folder / p.name
                shutil.copyfile(p, dst)
                xml = xml.replace(str(p), p.name)
        for key, text in (("sensor", self.sensor_xml()), ("scene", xml)):
            path = folder / (f"{name}_sensor.xml" if key == "sensor" else f"{name}.xml")
            with atomic_output(path) as tmp:
                Path(tmp).write_text(text)
            out[key] = str(path)
        if frame is not None:
            out["exr"] = str(write_image(folder / f"{name}.exr", frame.image))
            from PIL import Image    # optional: Pillow
            png = check_writable(folder / f"{name}.png")
            with atomic_output(png) as tmp:
                Image.fromarray(frame.pixels).save(tmp, format="PNG")
            out["png"] = str(png)
        return out

    def close(self):
        if self._raster is not None:
            self._raster.release()
            self._raster = None
        if self._gl is not None:
            self._gl.release()
            self._gl = None
        shutil.rmtree(self._cache, ignore_errors=True)
