"""The implementation behind :mod:`mirrorenv.raster` (the package re-exports its public names)."""

from __future__ import annotations

import os
import time
from importlib import resources
import warnings

import numpy as np

from .. import forms
from ..forms.pyramid import max_levels
from ..rendering.renderer import load_scene
from ..runtime.errors import MirrorenvError, reason, shown
from . import mipmaps as mm
from .scene import Environment, extract

#: ``lookup`` values: where the reflection vector is computed.
LOOKUPS = ("fragment", "vertex")
#: Mip chains of the environment texture (:class:`Renderer`'s ``mipmaps``).
MIPMAPS = ("none", "pyramid", "gl")
#: The shader files of this package, in the order a reader meets them.
SHADER_FILES = ("common.glsl", "pervertex.vert", "pervertex.frag", "perfragment.vert",
                "perfragment.frag", "background.vert", "background.frag", "lookup.frag")
GLSL_VERSION = "#version 330 core\n"

#: Lights the shaders take (``MAX_LIGHTS`` in ``common.glsl``).
MAX_LIGHTS = 8
#: Largest framebuffer (all samples) a Renderer allocates.
MAX_FRAMEBUFFER_BYTES = 4 << 30

INSTALL_HINT = ("install Debian's libegl1 and libgl1-mesa-dri (apt-get install libegl1 "
                "libgl1-mesa-dri) or a GPU driver with EGL")


def shader_source(name: str) -> str:
    """The text of shader file ``name`` (one of :data:`SHADER_FILES`)."""
    if name not in SHADER_FILES:
        raise MirrorenvError(f"shader: unknown file {name!r} (one of: {', '.join(SHADER_FILES)})")
    return resources.files(__package__).joinpath(name).read_text()


def _stage(name: str, defines: dict | None = None) -> str:
    """A compilable stage: the version line, the ``#define`` s (see ``common.glsl``),
    ``common.glsl`` (except for ``background.vert``), then the file."""
    body = shader_source(name)
    prelude = "".join(f"#define {k} {int(v)}\n" for k, v in (defines or {}).items())
    common = shader_source("common.glsl") if name != "background.vert" else ""
    return GLSL_VERSION + prelude + common + "\n#line 1\n" + body


def create_context(threads: int | None = None):
    """A standalone, headless OpenGL 3.3+ core context (``moderngl.Context``) through
    EGL. ``threads``: llvmpipe's rasterizer threads (``LP_NUM_THREADS``; only before
    the first context). Raises :class:`MirrorenvError` with what to install when
    moderngl or an OpenGL driver is missing."""
    try:
        import moderngl
    except ImportError:
        raise MirrorenvError("OpenGL: moderngl is not installed: pip install "
                             "'mirrorenv[raster]'") from None
    if threads is not None:
        os.environ["LP_NUM_THREADS"] = str(int(threads))
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as e:
        raise MirrorenvError(f"OpenGL: no context could be created ({reason(e)}); "
                             f"{INSTALL_HINT}") from None


def gl_info(ctx=None) -> str:
    """``"RENDERER, OpenGL VERSION"`` of ``ctx`` (default: a fresh context)."""
    own = ctx is None
    ctx = ctx or create_context()
    try:
        return f"{ctx.info['GL_RENDERER']}, OpenGL {ctx.info['GL_VERSION']}"
    finally:
        if own:
            ctx.release()


class Renderer:
    """A scene uploaded to OpenGL once, drawn as often as asked.

    ``scene``: anything :func:`mirrorenv.load_scene` takes (path, XML string, dict,
    ``mi.Scene``); ``defines``: its ``$name`` parameters. ``sensor``: sensor index.
    ``msaa``: samples per pixel of multisample anti-aliasing (0: off; the shaders
    still run once per pixel, only edges get smoother). ``supersample``: ``S``
    renders ``S x S`` sub-pixels per pixel and averages them (a box filter: edges
    and shading both). ``cube_size``: face size of the cube a lat-long envmap is
    converted to (default: the lat-long's height). ``ctx``: an existing ``moderngl.Context`` (default: a new one).

    :meth:`render` returns ``(H, W, 3)`` float32 linear radiance, row 0 at the top.
    """

    def __init__(self, scene, defines: dict | None = None, sensor: int = 0, msaa: int = 0,
                 supersample: int = 1, cube_size: int | None = None, ctx=None,
                 threads: int | None = None, mipmaps: str = "none"):
        for name, v, lo in (("msaa", msaa, 0), ("supersample", supersample, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise MirrorenvError(f"{name}: must be an integer >= {lo}, got {shown(v)}")
        self.scene = extract(load_scene(scene, defines), sensor=sensor, cube_size=cube_size)
        if self.scene.environment is None:
            # No environment: black (mirrors reflect nothing, lights still shade).
            self.scene.environment = Environment("cube", np.zeros((6, 1, 1, 3), np.float32),
                                                 np.eye(3), 1.0, source="none (black)")
        if mipmaps not in MIPMAPS:
            raise MirrorenvError(f"mipmaps: unknown value {mipmaps!r} (expected one of: "
                                 f"{', '.join(MIPMAPS)})")
        self.mipmaps = mipmaps
        self.msaa, self.supersample = int(msaa), int(supersample)
        w, h = self.scene.camera.size
        if w < 1 or h < 1:           # OpenGL would refuse the framebuffer, unexplained
            subject = f"scene '{scene}'" if isinstance(scene, (str, os.PathLike)) \
                and not str(scene).lstrip().startswith("<") else "scene"
            raise MirrorenvError(f"{subject}: film size {w}x{h}: width and height must be "
                                 f"at least 1")
        self.ctx = ctx or create_context(threads)
        self._own_ctx = ctx is None
        w, h = self.scene.camera.size
        max_samples = self.ctx.info.get("GL_MAX_SAMPLES", 0) or 0
        if self.msaa and (self.msaa > max_samples or self.msaa & (self.msaa - 1) or self.msaa == 1):
            raise MirrorenvError(f"msaa: must be 0 or a power of two from 2 to {max_samples} "
                                 f"(this OpenGL: {self.ctx.info['GL_RENDERER']}), got {self.msaa}")
        limit = self.ctx.info.get("GL_MAX_RENDERBUFFER_SIZE", 16384)
        if max(w, h) * self.supersample > limit:
            raise MirrorenvError(f"supersample: {w}x{h} x {self.supersample} exceeds "
                                 f"OpenGL's largest framebuffer ({limit})")
        # Refused before anything is allocated: RGBA32F colour + 32-bit depth per sample.
        samples = 1 + self.msaa
        need = w * h * self.supersample ** 2 * 20 * samples
        if need > MAX_FRAMEBUFFER_BYTES:
            raise MirrorenvError(f"supersample/msaa: a {w * self.supersample}x{h * self.supersample} "
                                 f"framebuffer with {samples} sample(s) needs {need / 2**30:.1f} GiB "
                                 f"(limit {MAX_FRAMEBUFFER_BYTES / 2**30:.0f} GiB); lower them or the resolution")
        self._build()

    # ------------------------------------------------------------------ set-up

    def _program(self, vert, frag, material: int = 0):
        import moderngl    # optional: the raster extra
        sc = self.scene
        defines = {"ENV_FORM": 0 if sc.environment.form == "cube" else 1,
                   "MATERIAL": material, "LIGHT_COUNT": min(len(sc.lights), MAX_LIGHTS)}
        try:
            return self.ctx.program(vertex_shader=_stage(vert, defines),
                                    fragment_shader=_stage(frag, defines))
        except moderngl.Error as e:          # a shader that does not compile is a bug
            raise RuntimeError(f"raster: {vert}/{frag}: {e}") from None

    def _build(self):
        import moderngl    # optional: the raster extra
        ctx, sc = self.ctx, self.scene
        # One program per lookup and material kind (0 local, 1 glass), built when used.
        kinds = sorted({1 if m.material.kind == "glass" else 0 for m in sc.meshes}) or [0]
        self.programs = {(lookup, kind): self._program(f"per{lookup}.vert", f"per{lookup}.frag", kind)
                         for lookup in LOOKUPS for kind in kinds}
        self.background = self._program("background.vert", "background.frag")
        # Environment textures: cube on unit 0, sphere map on unit 1, tables on unit 2.
        env = sc.environment
        ctx.enable_direct(0x884F)                     # GL_TEXTURE_CUBE_MAP_SEAMLESS
        if env.form == "cube":
            n = env.data.shape[1]
            self.env_texture = ctx.texture_cube((n, n), 3, np.ascontiguousarray(
                env.data[..., :3], dtype=np.float32).tobytes(), dtype="f4")
        else:
            n = env.data.shape[0]
            # Row 0 of the image is the top (t = 1); OpenGL's first row is t = 0.
            self.env_texture = ctx.texture((n, n), 3, np.ascontiguousarray(
                env.data[::-1, :, :3], dtype=np.float32).tobytes(), dtype="f4")
            self.env_texture.repeat_x = self.env_texture.repeat_y = False
        self.env_texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        if self.mipmaps != "none":
            self._mipmap_environment(env, n)
        self._dummy_cube = ctx.texture_cube((1, 1), 3, np.zeros(18, np.float32).tobytes(), dtype="f4")
        self._dummy_2d = ctx.texture((1, 1), 3, np.zeros(3, np.float32).tobytes(), dtype="f4")
        self.draws = []
        for mesh in sc.meshes:
            table = ctx.texture((len(mesh.material.table), 1), 3,
                                np.ascontiguousarray(mesh.material.table, np.float32).tobytes(),
                                dtype="f4")
            table.filter = (moderngl.LINEAR, moderngl.LINEAR)
            table.repeat_x = table.repeat_y = False
            albedo = None
            if mesh.material.albedo_map is not None:
                k = mesh.material.albedo_map.shape[0]
                albedo = ctx.texture((k, k), 3, np.ascontiguousarray(
                    mesh.material.albedo_map, np.float32).tobytes(), dtype="f4")
                albedo.filter = (moderngl.LINEAR, moderngl.LINEAR)
            uv = mesh.texcoords if mesh.texcoords is not None else \
                np.zeros((len(mesh.positions), 2), np.float32)
            vbo = ctx.buffer(np.hstack([mesh.positions, mesh.normals, uv]).astype(np.float32).tobytes())
            ibo = ctx.buffer(np.ascontiguousarray(mesh.indices, np.uint32).tobytes())
            kind = 1 if mesh.material.kind == "glass" else 0
            vaos = {lookup: ctx.vertex_array(self.programs[lookup, kind],
                                             [(vbo, "3f 3f 2f", "position", "normal", "texcoord")],
                                             ibo, index_element_size=4, skip_errors=True)
                    for lookup in LOOKUPS}
            self.draws.append((mesh, table, albedo, vaos))
        tri = np.array([-1, -1, 3, -1, -1, 3], np.float32)
        self._bg_vao = ctx.vertex_array(self.background, [(ctx.buffer(tri.tobytes()), "2f", "corner")])
        w, h = sc.camera.size
        s = self.supersample
        self.size = (w * s, h * s)
        self.fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer(self.size, 4, dtype="f4")],
                                   depth_attachment=ctx.depth_renderbuffer(self.size))
        self.fbo_msaa = None
        if self.msaa:
            self.fbo_msaa = ctx.framebuffer(
                color_attachments=[ctx.renderbuffer(self.size, 4, samples=self.msaa, dtype="f4")],
                depth_attachment=ctx.depth_renderbuffer(self.size, samples=self.msaa))

    def _mipmap_environment(self, env, n: int) -> None:
        """The environment texture's mip chain (:mod:`mirrorenv.raster.mipmaps`):
        ``"pyramid"`` uploads mirrorenv's (the emitters' ``eval_footprint`` pyramid,
        solid-angle weighted, the sphere map's rim excluded), ``"gl"`` lets
        ``glGenerateMipmap`` make one (a plain 2 x 2 box). Fragment shaders then pick
        levels from screen-space derivatives (GL's trilinear rule)."""
        if self.mipmaps == "gl":
            mm.generate_levels(self.env_texture, max_levels(n))
            return
        form = forms.get(env.form, n)
        levels = mm.pyramid_levels(form, np.ascontiguousarray(env.data[..., :3], np.float32))
        if env.form != "cube":            # GL's first row is t = 0 (level 0 alike)
            levels = [np.ascontiguousarray(a[::-1]) for a in levels]
        mm.upload_levels(self.env_texture, levels)

    def _set_common(self, prog):
        sc, env = self.scene, self.scene.environment
        cam = sc.camera

        def put(name, value):
            if name in prog:
                u = prog[name]
                if isinstance(value, np.ndarray):
                    if value.ndim == 2 and u.dimension == value.shape[1]:    # an array of vectors
                        value = value[:u.array_length]   # the compiler trims unused elements
                    u.write(np.ascontiguousarray(value, dtype=np.float32).tobytes())
                else:
                    u.value = value
        put("view_projection", cam.view_projection().T)        # column-major
        view = cam.view()
        put("camera_to_world", view[:3, :3])       # rows of view = columns of its inverse
        tx = np.tan(np.radians(cam.x_fov) / 2.0)
        put("tan_half_fov", (float(tx), float(tx * cam.size[1] / cam.size[0])))
        put("eye", cam.eye)
        put("env_cube", 0)
        put("env_sphere", 1)
        put("reflectance_table", 2)
        put("sphere_blender", 1 if env.sphere_orientation == "blender" else 0)
        # GLSL reads matrices column-major: the row-major bytes of to_world are
        # to_world^T = to_world^-1 (a rotation), the world -> local map.
        put("env_to_local", np.asarray(env.to_world, np.float64))
        put("env_scale", float(env.scale))
        lights = sc.lights[:MAX_LIGHTS]
        if len(sc.lights) > MAX_LIGHTS:
            warnings.warn(f"only the first {MAX_LIGHTS} of {len(sc.lights)} lights are drawn", stacklevel=3)
        pos = np.zeros((MAX_LIGHTS, 4), np.float32)
        power = np.zeros((MAX_LIGHTS, 3), np.float32)
        for k, light in enumerate(lights):
            pos[k, :3] = light.position
            pos[k, 3] = 1.0 if light.kind == "point" else 0.0
            power[k] = light.power
        put("light_position", pos)
        put("light_power", power)
        put("irradiance_sh", sc.irradiance_sh)

    def _bind_environment(self):
        env = self.scene.environment
        if env.form == "cube":
            self.env_texture.use(0)
            self._dummy_2d.use(1)
        else:
            self._dummy_cube.use(0)
            self.env_texture.use(1)

    # ------------------------------------------------------------------ drawing

    def draw(self, lookup: str = "fragment") -> None:
        """Draw one frame into the framebuffer (no read-back)."""
        import moderngl    # optional: the raster extra
        if lookup not in LOOKUPS:
            raise MirrorenvError(f"lookup: unknown value {lookup!r} (expected one of: "
                                 f"{', '.join(LOOKUPS)})")
        ctx = self.ctx
        target = self.fbo_msaa or self.fbo
        target.use()
        ctx.viewport = (0, 0) + self.size
        ctx.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        self._bind_environment()
        # The objects, depth-tested, both faces (Mitsuba's shapes have no culling).
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        for (lk, _), prog in self.programs.items():
            if lk == lookup:
                self._set_common(prog)
        for mesh, table, albedo, vaos in self.draws:
            m = mesh.material
            prog = self.programs[lookup, 1 if m.kind == "glass" else 0]
            table.use(2)
            (albedo or self._dummy_2d).use(4)
            for name, value in (("has_albedo_map", 0 if albedo is None else 1), ("albedo_map", 4),
                                ("kd_front", m.kd_front), ("kd_back", m.kd_back), ("ks", m.ks),
                                ("shininess", float(m.shininess)), ("emission", m.emission),
                                ("eta", np.asarray(m.eta, np.float32)), ("ks_glass", m.ks_glass),
                                ("kt_glass", m.kt_glass)):
                if name in prog:
                    if isinstance(value, np.ndarray):
                        prog[name].value = tuple(float(x) for x in value)
                    else:
                        prog[name].value = value
            vaos[lookup].render(moderngl.TRIANGLES)
        # The background last, at the far plane, where nothing was drawn.
        ctx.depth_func = "<="
        self._set_common(self.background)
        self._bg_vao.render(moderngl.TRIANGLES)
        ctx.depth_func = "<"
        if self.fbo_msaa is not None:
            ctx.copy_framebuffer(self.fbo, self.fbo_msaa)    # resolve the samples

    def read(self) -> np.ndarray:
        """The last frame, ``(H, W, 3)`` float32, row 0 at the top, supersampling
        averaged."""
        w, h = self.size
        a = np.frombuffer(self.fbo.read(components=3, dtype="f4"), np.float32).reshape(h, w, 3)
        a = a[::-1]
        s = self.supersample
        if s > 1:
            a = a.reshape(h // s, s, w // s, s, 3).mean(axis=(1, 3))
        return np.ascontiguousarray(a, dtype=np.float32)

    def render(self, lookup: str = "fragment") -> np.ndarray:
        """Draw and read one frame (see :meth:`draw`, :meth:`read`)."""
        self.draw(lookup)
        return self.read()

    def frames_per_second(self, lookup: str = "fragment", frames: int = 10,
                          read: bool = True) -> float:
        """Frames per second of :meth:`render` (``read=False``: :meth:`draw` and
        ``glFinish`` only), after one warm-up frame."""
        self.render(lookup)
        t0 = time.perf_counter()
        for _ in range(frames):
            self.draw(lookup)
            if read:
                self.read()
            else:
                self.ctx.finish()
        return frames / (time.perf_counter() - t0)

    def lookup(self, directions) -> np.ndarray:
        """The shaders' environment lookup ``E(d)`` for world directions ``(N, 3)``:
        each direction is one pixel of a float framebuffer drawn by ``lookup.frag``.
        Returns ``(N, 3)`` float32."""
        import moderngl    # optional: the raster extra
        d = np.asarray(directions, np.float32).reshape(-1, 3)
        n = len(d)
        width = min(n, 1024)
        height = -(-n // width)
        pad = np.zeros((width * height, 3), np.float32)
        pad[:n] = d
        pad[n:] = (0.0, 0.0, 1.0)
        ctx = self.ctx
        prog = getattr(self, "_lookup_prog", None) or self._program("background.vert", "lookup.frag")
        self._lookup_prog = prog
        tex = ctx.texture((width, height), 3, pad.tobytes(), dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((width, height), 4, dtype="f4")])
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        ctx.disable(moderngl.DEPTH_TEST)
        self._bind_environment()
        tex.use(3)
        self._set_common(prog)
        prog["directions"].value = 3
        tri = np.array([-1, -1, 3, -1, -1, 3], np.float32)
        vbo = ctx.buffer(tri.tobytes())
        vao = ctx.vertex_array(prog, [(vbo, "2f", "corner")])
        vao.render(moderngl.TRIANGLES)
        out = np.frombuffer(fbo.read(components=3, dtype="f4"), np.float32).reshape(-1, 3)[:n].copy()
        for obj in (vao, vbo, fbo, tex):
            obj.release()
        return out

    def release(self) -> None:
        if self._own_ctx and self.ctx is not None:
            self.ctx.release()
            self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def render(scene, lookup: str = "fragment", defines: dict | None = None, sensor: int = 0,
           msaa: int = 0, supersample: int = 1, **kwargs) -> np.ndarray:
    """Render ``scene`` with OpenGL: ``(H, W, 3)`` float32 linear radiance. Arguments
    as :class:`Renderer`; ``lookup``: ``"fragment"`` or ``"vertex"``."""
    with Renderer(scene, defines=defines, sensor=sensor, msaa=msaa,
                  supersample=supersample, **kwargs) as r:
        return r.render(lookup)
