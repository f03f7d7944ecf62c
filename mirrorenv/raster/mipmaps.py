"""Mip-mapped environment textures for :mod:`mirrorenv.raster`: mirrorenv's own
pyramid (:mod:`mirrorenv.forms.pyramid`, solid-angle weighted) uploaded level by
level, or OpenGL's ``glGenerateMipmap`` (implementation-defined; Mesa: a 2 x 2 box
per face).

moderngl writes and reads only level 0 of a cube map, so levels go through the GL
entry points themselves (``glTexImage2D``, ``glGetTexImage``, ``glTexParameteri``),
taken from the current context with ``eglGetProcAddress`` (core functions included,
EGL_KHR_get_all_proc_addresses; Mesa has it).

Conventions: cube faces ``(6, N, N, C)`` in OpenGL order and orientation (row 0 of a
face is its first row in GL, ``t = 0``); a sphere map ``(N, N, C)`` with row 0 at the
top, uploaded flipped (GL's first row is ``t = 0``), as :mod:`mirrorenv.raster.pipeline`
does for level 0.
"""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np

from ..forms.pyramid import Pyramid

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

GL_TEXTURE_2D = 0x0DE1
GL_TEXTURE_CUBE_MAP = 0x8513
GL_TEXTURE_CUBE_MAP_POSITIVE_X = 0x8515
GL_TEXTURE_BASE_LEVEL = 0x813C
GL_TEXTURE_MAX_LEVEL = 0x813D
GL_RGB, GL_RGBA = 0x1907, 0x1908
GL_RGB32F, GL_RGBA32F = 0x8815, 0x8814
GL_FLOAT = 0x1406
GL_UNPACK_ALIGNMENT, GL_PACK_ALIGNMENT = 0x0CF5, 0x0D05

_FUNCS: dict = {}


def _gl(name: str, restype, *argtypes):
    """A GL entry point of the current context (cached)."""
    f = _FUNCS.get(name)
    if f is None:
        egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        ptr = egl.eglGetProcAddress(name.encode())
        if not ptr:
            raise RuntimeError(f"raster: OpenGL entry point {name} not found")
        f = _FUNCS[name] = ctypes.CFUNCTYPE(restype, *argtypes)(ptr)
    return f


def _formats(channels: int):
    if channels == 3:
        return GL_RGB32F, GL_RGB
    if channels == 4:
        return GL_RGBA32F, GL_RGBA
    raise ValueError("mipmaps: 3 or 4 channels")


def _targets(texture):
    import moderngl    # optional: the raster extra
    if isinstance(texture, moderngl.TextureCube):
        return GL_TEXTURE_CUBE_MAP, [GL_TEXTURE_CUBE_MAP_POSITIVE_X + f for f in range(6)]
    return GL_TEXTURE_2D, [GL_TEXTURE_2D]


def upload_levels(texture, levels) -> None:
    """Make ``levels`` (level 0 first; cube ``(6, n, n, C)``, 2D ``(n, n, C)`` with row
    0 = GL's first row) the mip chain of the moderngl ``texture`` (a ``TextureCube``
    or ``Texture``, float32, created at level 0's size), and select trilinear
    minification (``GL_LINEAR_MIPMAP_LINEAR``) over exactly these levels."""
    import moderngl    # optional: the raster extra
    target, faces = _targets(texture)
    glTexImage2D = _gl("glTexImage2D", None, ctypes.c_uint, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                       ctypes.c_int, ctypes.c_int, ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p)
    glTexParameteri = _gl("glTexParameteri", None, ctypes.c_uint, ctypes.c_uint, ctypes.c_int)
    glPixelStorei = _gl("glPixelStorei", None, ctypes.c_uint, ctypes.c_int)
    texture.use(0)
    glPixelStorei(GL_UNPACK_ALIGNMENT, 1)
    for level, a in enumerate(levels):
        a = np.ascontiguousarray(a, np.float32)
        internal, fmt = _formats(a.shape[-1])
        per_face = a if target == GL_TEXTURE_CUBE_MAP else a[None]
        for t, face in zip(faces, per_face):
            face = np.ascontiguousarray(face)
            glTexImage2D(t, level, internal, face.shape[1], face.shape[0], 0, fmt, GL_FLOAT,
                         face.ctypes.data)
    glTexParameteri(target, GL_TEXTURE_BASE_LEVEL, 0)
    glTexParameteri(target, GL_TEXTURE_MAX_LEVEL, len(levels) - 1)
    texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)


def generate_levels(texture, levels: int) -> None:
    """OpenGL's own chain (``glGenerateMipmap``) for ``levels`` levels, trilinear."""
    import moderngl    # optional: the raster extra
    texture.build_mipmaps(0, levels - 1)
    texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)


def read_level(texture, level: int, size: int, channels: int = 4) -> np.ndarray:
    """Level ``level`` of ``texture`` (``size x size`` texels) read back: cube
    ``(6, size, size, channels)``, 2D ``(size, size, channels)``, GL row order."""
    target, faces = _targets(texture)
    glGetTexImage = _gl("glGetTexImage", None, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                        ctypes.c_uint, ctypes.c_void_p)
    glPixelStorei = _gl("glPixelStorei", None, ctypes.c_uint, ctypes.c_int)
    texture.use(0)
    glPixelStorei(GL_PACK_ALIGNMENT, 1)
    _, fmt = _formats(channels)
    out = np.empty((len(faces), size, size, channels), np.float32)
    for k, t in enumerate(faces):
        glGetTexImage(t, level, fmt, GL_FLOAT, out[k].ctypes.data)
    return out if target == GL_TEXTURE_CUBE_MAP else out[0]


def pyramid_levels(form, texels: np.ndarray) -> list:
    """mirrorenv's pyramid of ``texels`` (``form.grid + (C,)``, NumPy) as NumPy levels
    (needs a Mitsuba variant set; :class:`mirrorenv.forms.pyramid.Pyramid`)."""
    import mitsuba as mi
    pyr = Pyramid(form)
    c = texels.shape[-1]
    if c not in (1, 3):
        raise ValueError("pyramid_levels: 1 or 3 channels")
    flat = np.array(pyr.build(mi.Float(np.ascontiguousarray(texels, np.float32).ravel()), c))
    return pyr.host_levels(flat, c)


__all__ = ["upload_levels", "generate_levels", "read_level", "pyramid_levels"]
