"""The fitting scene: the user's scene with its environment replaced by the map being
fitted (id :data:`ENV_ID`), the integrator, and the IOR parameter to fit."""

from __future__ import annotations

from ..rendering.envemitter import attach_scene_bounds
from ..rendering.renderer import make_integrator
from ..runtime.errors import MirrorenvError, one_line

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Id of the environment emitter installed in the fitting scene; its texels are the
#: scene parameter ``ENV_ID + ".data"``.
ENV_ID = "fit_env"


def build_fit_scene(scene, emitter: dict):
    """A copy of ``scene`` (an ``mi.Scene``) whose environment is ``emitter`` (a plugin
    dictionary, given the id :data:`ENV_ID`): same sensors in the same order, shapes
    and non-environment emitters (shared, not copied), and the scene's own integrator.
    Returns ``mi.Scene``."""
    import mitsuba as mi
    d = {"type": "scene"}
    used = set()

    def key(obj, fallback):
        k = obj.id() or fallback
        while k in used or k == ENV_ID:
            k = f"{k}_"
        used.add(k)
        return k

    for i, s in enumerate(scene.sensors()):
        d[key(s, f"sensor{i}")] = s
    for i, s in enumerate(scene.shapes()):
        d[key(s, f"shape{i}")] = s
    for i, e in enumerate(scene.emitters()):
        if e.is_environment() or e.get_shape() is not None:
            continue      # the environment is replaced; area lights come with their shape
        d[key(e, f"emitter{i}")] = e
    if scene.integrator() is not None:
        d["integrator"] = scene.integrator()
    d[ENV_ID] = dict(emitter, id=ENV_ID)
    try:
        out = mi.load_dict(d)
    except Exception as e:
        raise MirrorenvError(f"form: cannot install the '{emitter.get('type')}' "
                             f"environment ({one_line(e)})") from None
    return attach_scene_bounds(out)


def resolve_integrator(integrator, scene):
    """``(mi.Integrator, name)`` for ``integrator``: a plugin name, an ``mi.Integrator``,
    or ``None`` for the scene's own."""
    import mitsuba as mi
    if isinstance(integrator, mi.Integrator):
        return integrator, _name(integrator)
    if integrator is None:
        obj = scene.integrator()
        if obj is None:
            raise MirrorenvError("integrator: the scene has none; name one")
        return obj, _name(obj)
    return make_integrator(str(integrator)), str(integrator)


def _name(obj) -> str:
    # (for summaries only: the fitting never branches on it)
    s = str(obj).split("[")[0].strip() or type(obj).__name__
    return s[:-len("Integrator")].lower() if s.endswith("Integrator") else s


def find_eta(params, ior_key):
    """The differentiable IOR parameter to fit: ``ior_key``, or the scene's only
    ``*.eta`` (a ``glass`` BSDF's)."""
    import mitsuba as mi
    keys = [k for k in params.keys() if k.split(".")[-1] == "eta"
            and not (params.flags(k) & mi.ParamFlags.NonDifferentiable.value)]
    if ior_key is not None:
        if ior_key not in params:
            raise MirrorenvError(f"ior_key: the scene has no parameter '{ior_key}' "
                                 f"(differentiable IORs: {', '.join(keys) or 'none'})")
        return ior_key
    if not keys:
        raise MirrorenvError("fit_ior: the scene has no differentiable 'eta' parameter "
                             "(a 'glass' bsdf)")
    if len(keys) > 1:
        raise MirrorenvError(f"fit_ior: several IOR parameters ({', '.join(keys)}); "
                             "choose one with ior_key")
    return keys[0]
