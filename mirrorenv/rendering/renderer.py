"""The Python API: load and render Mitsuba scenes with mirrorenv's plugins registered.

>>> import mirrorenv
>>> img = mirrorenv.render("scenes/demo.xml", spp=16, defines={"res": 128})
>>> mirrorenv.write_image("demo.exr", img)
"""

from __future__ import annotations

import os
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..runtime.errors import MirrorenvError, is_whole, number, one_line
from ..runtime.resources import check_render
from ..io.images import read_image, write_image  # noqa: F401  (re-exported)
from .envemitter import attach_scene_bounds
from ..data import find_scene
from .determinism import render as ordered_render
from .registry import constructor_errors, set_variant, take_plugin_error

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


def _scalar(value: str):
    """Parse a ``-D name=value`` string the way Mitsuba's XML would read it: Mitsuba
    substitutes ``$name`` textually, so the value is passed on as a string."""
    return str(value)


def load_scene(scene, defines: dict | None = None, variant: str | None = None):
    """Load ``scene`` with mirrorenv's plugins registered.

    ``scene``: a path to a Mitsuba XML file, an XML string (starting with ``<``), a
    scene dictionary for ``mi.load_dict``, or an already loaded ``mi.Scene``
    (returned as is). ``defines``: values for the XML's ``$name`` parameters
    (Mitsuba's ``-D name=value``); a name the XML does not declare is an error. In a
    scene that declares both ``res`` (the width) and ``height``, a ``res`` given without
    ``height`` keeps the scene's aspect ratio (:func:`follow_aspect`).
    """
    set_variant(variant)
    import mitsuba as mi
    if isinstance(scene, mi.Scene):
        if defines:
            raise MirrorenvError("defines: cannot apply to an already loaded scene")
        return attach_scene_bounds(scene)
    defines = {k: _scalar(v) for k, v in (defines or {}).items()}
    if isinstance(scene, dict):
        scene = _tensors_in(scene)
        return attach_scene_bounds(load_guarded(lambda: mi.load_dict(scene, parallel=False), "scene dictionary"))
    text = str(scene)
    if text.lstrip().startswith("<"):
        _check_defines(text, defines, "scene XML string")
        defines = follow_aspect(text, defines)
        return attach_scene_bounds(load_guarded(lambda: mi.load_string(text, parallel=False, **defines), "scene XML string"))
    path = find_scene(text)          # a file, else a bundled scene by name ("teapot")
    if not path.is_file():
        raise MirrorenvError(f"scene '{path}': file not found")
    try:
        xml = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise MirrorenvError(f"scene '{path}': unreadable ({e})") from None
    _check_defines(xml, defines, f"scene '{path}'")
    defines = follow_aspect(xml, defines)
    return attach_scene_bounds(load_guarded(lambda: mi.load_file(str(path), parallel=False, **defines), f"scene '{path}'"))


def _tensors_in(d):
    """A copy of the scene dictionary ``d`` with NumPy arrays as ``mi.TensorXf``
    (Mitsuba's dictionaries take Dr.Jit arrays only)."""
    import mitsuba as mi
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            v = _tensors_in(v)
        elif isinstance(v, np.ndarray) and v.dtype.kind in "biuf" and v.ndim >= 2:
            v = mi.TensorXf(np.ascontiguousarray(v, dtype=np.float32))
        out[k] = v
    return out


def follow_aspect(xml: str, defines: dict) -> dict:
    """``defines`` with ``height`` added when ``res`` is given without it and the scene
    declares numeric defaults for both (``res`` the film's width, ``height`` its
    height): the height follows the width at the scene's aspect ratio, rounded, at
    least 1. ``{"res": "400"}`` on a 200 x 150 scene gives height 300. Otherwise
    ``defines`` unchanged (a scene whose ``res`` sets width and height alike declares
    no ``height``)."""
    if "res" not in defines or "height" in defines:
        return defines
    found = dict(re.findall(r'<default\s+name\s*=\s*"(res|height)"\s+value\s*=\s*"\s*(\d+)\s*"', xml))
    try:
        width = int(str(defines["res"]).strip())
    except ValueError:
        return defines               # Mitsuba names the bad value
    if len(found) < 2 or int(found["res"]) < 1 or width < 1:
        return defines
    height = max(1, round(width * int(found["height"]) / int(found["res"])))
    return {**defines, "height": str(height)}


def _check_defines(xml: str, defines: dict, what: str) -> None:
    # Mitsuba ignores a -D name the XML never declares (a typo would go unnoticed):
    # every name must be a <default name="..."> or appear as $name.
    declared = set(re.findall(r'<default\s+name\s*=\s*"([^"]+)"', xml))
    declared |= set(re.findall(r"\$([A-Za-z_][A-Za-z0-9_]*)", xml))
    unknown = sorted(set(defines) - declared)
    if unknown:
        raise MirrorenvError(f"{what}: unknown parameter(s) {', '.join(unknown)} "
                             f"(the scene declares: {', '.join(sorted(declared)) or 'none'})")


def load_guarded(fn, what: str):
    """``fn()`` (a Mitsuba scene or plugin load), its failures turned into one-line
    :class:`MirrorenvError` naming ``what`` (:func:`input_error`)."""
    # parallel=False: Mitsuba's parallel loader constructs plugins on worker threads,
    # where a C++ exception (e.g. a truncated EXR read by the stock envmap) terminates
    # the process (std::terminate, exit 134) instead of reaching Python.
    del constructor_errors[:]
    try:
        with _exr_safe_threads():
            return fn()
    except MirrorenvError:
        raise
    except Exception as e:
        reraise_input_error(e)
        raise input_error(e, what) from None


_AT_XML = re.compile(r'At (?P<file>.+?) \(line (?P<line>\d+), col (?P<col>\d+)\): failed to '
                     r'instantiate (?P<kind>\w+) plugin of type "(?P<type>[^"]*)"')
_AT_DICT = re.compile(r'At dictionary node "(?P<node>[^"]*)": failed to instantiate '
                      r'(?P<kind>\w+) plugin of type "(?P<type>[^"]*)"')


def input_error(e: BaseException, what: str) -> MirrorenvError:
    """The one-line :class:`MirrorenvError` for an exception Mitsuba's scene loader
    raised while reading ``what`` (e.g. ``"scene 'a.xml'"``).

    A plugin's own :class:`MirrorenvError` reaches us as a ``RuntimeError`` whose text
    embeds a Python traceback after ``[parser.cpp:NNNN] At FILE (line L, col C): failed
    to instantiate emitter plugin of type "T":``. The original exception is taken from
    :data:`mirrorenv.rendering.registry.constructor_errors` (the registry remembers what plugin
    constructors raise), else the last line of the embedded traceback; the XML file,
    line and column (or the dictionary node) and the plugin type are kept, C++ source
    positions and tracebacks dropped.
    """
    text = str(e)
    flat = one_line(text, keep_traceback=True)
    message = None
    for err in reversed(list(constructor_errors)):
        m = one_line(err)
        if m and m in flat:
            message = m
            break
    if message is None and "Traceback (most recent call last)" in text:
        tail = text.split("Traceback (most recent call last)", 1)[1]
        lines = [ln.strip() for ln in tail.splitlines() if ln.strip()]
        last = lines[-1] if lines else ""
        name, sep, rest = last.partition(": ")
        if name.rsplit(".", 1)[-1] in ("MirrorenvError",):
            message = rest
        elif sep and re.fullmatch(r"[\w.]+", name):
            message = f"{name.rsplit('.', 1)[-1]}: {rest}"
        else:
            message = last
    if message is None:
        message = flat
    message = one_line(message, keep_traceback=True)
    message = re.sub(r'"([^"]+)": read (\d+) out of (\d+) bytes',
                     r"file '\1': truncated (read \2 of \3 bytes)", message)
    message = re.sub(r'"([^"]+)": I/O error while attempting to open file: (.*)',
                     r"file '\1': \2", message)
    where = what
    m = _AT_XML.search(flat)
    if m:
        f = m["file"]
        if what.startswith("scene '") and Path(f) == Path(what[len("scene '"):-1]):
            where = f"{what}, line {m['line']}, col {m['col']}"
        elif f == "string":
            where = f"{what}, line {m['line']}, col {m['col']}"
        else:
            where = f"{what}: '{f}', line {m['line']}, col {m['col']}"
        where += f" ({m['kind']} '{m['type']}')"
        message = message.split(f'plugin of type "{m["type"]}":', 1)[-1].strip()
    else:
        m = _AT_DICT.search(flat)
        if m:
            where = what if m["node"] == "root" else f"{what}, node '{m['node']}' ({m['type']})"
            message = message.split(f'plugin of type "{m["type"]}":', 1)[-1].strip()
    return MirrorenvError(f"{where}: {message}")


@contextmanager
def _exr_safe_threads():
    """Mitsuba's EXR reader deadlocks (OpenEXR's ``IlmThread`` task group waits
    forever) when Dr.Jit's thread pool has a single thread, e.g. after ``-t 1`` or
    ``dr.set_thread_count(1)``: scene loading, which reads stock ``envmap`` EXR files,
    runs with at least two threads and the count is restored afterwards (rendering
    then uses the count asked for)."""
    import drjit as dr
    n = dr.thread_count()
    if n >= 2:
        yield
        return
    dr.set_thread_count(2)
    try:
        yield
    finally:
        dr.set_thread_count(n)


def reraise_input_error(e: BaseException) -> None:
    """Mitsuba and Dr.Jit wrap exceptions raised inside plugins (``drjit.custom(...):
    error ...``); re-raise the plugin's own :class:`MirrorenvError`, if that is the
    cause, so that the user sees its message naming the parameter."""
    refused = take_plugin_error(e)     # a plugin that does not serve this variant
    if refused is not None:
        raise refused from None
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, MirrorenvError):
            raise e from None
        e = e.__cause__ or e.__context__


def make_integrator(type_name: str, **props):
    """An integrator of plugin type ``type_name`` (stock or mirrorenv's)."""
    import mitsuba as mi
    del constructor_errors[:]
    try:
        return mi.load_dict({"type": type_name, **props})
    except MirrorenvError:
        raise
    except Exception as e:
        raise input_error(e, f"integrator '{type_name}'") from None


@dataclass
class RenderStats:
    """What :func:`render` measured: resolution ``(W, H)``, samples per pixel, seconds."""
    resolution: tuple[int, int]
    spp: int
    seconds: float

    def summary(self) -> str:
        w, h = self.resolution
        return f"rendered {w}x{h} at {self.spp} spp in {self.seconds:.2f} s"


def render(scene, *, spp: int | None = None, seed: int = 0, integrator=None,
           defines: dict | None = None, variant: str | None = None, sensor: int = 0,
           params=None, numpy: bool = False, progress: bool = True, stats: list | None = None,
           deterministic: bool = True):
    """Render ``scene`` and return the image, ``(H, W, C)`` linear radiance.

    ``scene``: anything :func:`load_scene` takes. ``spp``: samples per pixel (default:
    the sensor's sampler). ``integrator``: an ``mi.Integrator`` or a plugin type name
    replacing the scene's. ``params``: passed to ``mi.render`` (differentiable renders).
    ``numpy=True`` returns a NumPy array instead of an ``mi.TensorXf``. Renders of many
    samples are split into passes of ~1M samples with consecutive seeds, with a tqdm
    progress bar (shown once a render has taken a second). ``stats``: a list that receives a :class:`RenderStats`.
    ``deterministic`` (default): the same seed gives the same bits in every process and
    with any thread count (:func:`mirrorenv.rendering.determinism.render`; ~10% slower on the
    teapot, see bench/bench_determinism.py); ``False`` uses ``mi.render``'s atomic
    splats. A render whose image or largest pass cannot fit in memory is refused before
    it starts (:mod:`mirrorenv.runtime.resources`).
    """
    import drjit as dr
    import mitsuba as mi
    scene_arg = scene
    scene = load_scene(scene, defines, variant)
    if isinstance(integrator, str):
        integrator = make_integrator(integrator)
    if integrator is None:
        integrator = scene.integrator()
        if integrator is None:
            raise MirrorenvError("scene: has no integrator; add one or pass integrator=")
    subject = f"scene '{scene_arg}'" if isinstance(scene_arg, (str, os.PathLike)) \
        and not str(scene_arg).lstrip().startswith("<") else "scene"
    if not is_whole(seed) or not 0 <= seed < 2 ** 32:
        raise MirrorenvError(f"seed: must be an integer in [0, 2^32), got {number(seed)}")
    w, h, spp = check_film(scene, sensor, spp, subject, differentiable=params is not None)

    t0 = time.perf_counter()
    try:
        image = _render_passes(scene, integrator, sensor, spp, seed, params, w * h, progress,
                               deterministic)
    except MirrorenvError:
        raise
    except Exception as e:
        reraise_input_error(e)
        raise
    dr.sync_thread()
    if stats is not None:
        stats.append(RenderStats((w, h), spp, time.perf_counter() - t0))
    return np.array(image) if numpy else image


def check_film(scene, sensor: int = 0, spp: int | None = None, subject: str = "scene",
               differentiable: bool = False) -> tuple[int, int, int]:
    """Check a render of sensor ``sensor`` of ``scene`` (an ``mi.Scene``) before it
    starts: the index, ``spp`` (default: the sensor's sampler), a film of at least
    1 x 1 and the memory and kernel width it needs (:mod:`mirrorenv.runtime.resources`).
    Returns ``(width, height, spp)``; raises :class:`MirrorenvError`."""
    sensors = scene.sensors()
    if not is_whole(sensor) or not 0 <= sensor < len(sensors):
        raise MirrorenvError(f"sensor: index {sensor} out of range (the scene has {len(sensors)})")
    w, h = (int(x) for x in sensors[sensor].film().crop_size())
    if spp is None:
        spp = int(sensors[sensor].sampler().sample_count())
    if not is_whole(spp) or spp < 1:
        raise MirrorenvError(f"spp: must be a positive integer, got {number(spp)}")
    spp = int(spp)
    if w < 1 or h < 1:
        raise MirrorenvError(f"{subject}: film size {w}x{h}: width and height must be at "
                             f"least 1")
    check_render(w, h, spp, _passes(spp, w * h, differentiable), channels=5)
    return w, h, spp


def _render_passes(scene, integrator, sensor, spp, seed, params, pixels, progress,
                   deterministic=True):
    import drjit as dr
    import mitsuba as mi
    render_pass = ordered_render if deterministic else mi.render
    passes = _passes(spp, pixels, params is not None)
    if passes == 1:
        image = render_pass(scene, params, integrator=integrator, sensor=sensor,
                            spp=spp, seed=seed)
    else:
        per = [spp // passes + (i < spp % passes) for i in range(passes)]
        image = None
        # Ray footprints and their strata follow the render's spp, not a pass's
        # (footprint.stratum_size, footprint.sample_rays).
        integ = integrator if integrator is not None else scene.integrator()
        if hasattr(integ, "footprint_spp"):
            integ.footprint_spp = spp
        with tqdm(total=spp, unit="spp", desc="render", delay=1.0, disable=not progress,
                  leave=False) as bar:
            for i, n in enumerate(per):
                if hasattr(integ, "footprint_first"):
                    integ.footprint_first = sum(per[:i])
                img = render_pass(scene, integrator=integrator, sensor=sensor, spp=n,
                                  seed=seed * passes + i)
                image = img * (n / spp) if image is None else image + img * (n / spp)
                dr.eval(image)
                dr.sync_thread()      # kernels run asynchronously: wait, so the bar is true
                bar.update(n)
        if hasattr(integ, "footprint_spp"):
            integ.footprint_spp, integ.footprint_first = None, 0
    return image


def _passes(spp: int, pixels: int, differentiable: bool) -> int:
    # One pass when the whole wavefront is small (~1M samples). Larger renders go in
    # passes of ~1M samples, which bounds memory and drives the progress bar; a pass
    # costs one re-trace of the integrator (measured: ~0.05 s on the 400x300 x 64 spp
    # teapot, 1.42 s in one pass, 1.59 s in eight). Differentiable renders stay one
    # pass (one AD graph).
    if differentiable:
        return 1
    return max(1, min(spp, (spp * pixels) // (1 << 20)))
