"""Cube maps and sphere maps on disk: layouts, six-file patterns, validation.

In memory a cube map is an array ``faces`` of shape ``(6, N, N, C)``, float32, linear,
faces in OpenGL's order ``+x, -x, +y, -y, +z, -z`` (index 0..5), each face in OpenGL's
orientation: ``faces[f, i, j]`` is the texel at ``t = (i + 0.5)/N`` (row ``i``) and
``s = (j + 0.5)/N`` (column ``j``) of the face's ``(s, t)`` from OpenGL's table
(GL 4.5 core profile, table 8.19; Green 1986):

=====  =====  =====  ====
face   sc     tc     ma
=====  =====  =====  ====
+x     -rz    -ry    rx
-x     +rz    -ry    rx
+y     +rx    +rz    ry
-y     +rx    -rz    ry
+z     +rx    -ry    rz
-z     -rx    -ry    rz
=====  =====  =====  ====

with ``s = (sc/|ma| + 1)/2``, ``t = (tc/|ma| + 1)/2``. Seen from inside the cube with
``+y`` up and looking at ``+z``, every side face stored this way is upright (row 0 at the
top, towards ``+y``) and ``+x`` is to the right; this module only moves faces around and
never resamples.

Layouts of one image (``N`` = face size; ``.`` = empty cell, written as 0, ignored when
read; the cross layouts follow py360convert's "dice" and skylibs):

``cross_h`` (4:3, faces unrotated; the four side faces form a continuous panorama and
the top and bottom faces meet ``+z`` along its top and bottom edges)::

    .   +y  .   .
    -x  +z  +x  -z
    .   -y  .   .

``cross_v`` (3:4; ``-z`` is rotated by 180° so that it meets ``-y`` above it and, round
the back, ``+y`` at the top of the image)::

    .   +y  .
    -x  +z  +x
    .   -y  .
    .   -z' .          (-z' = -z rotated 180°)

``strip_h`` (6:1): ``+x -x +y -y +z -z`` left to right, unrotated.
``strip_v`` (1:6): ``+x -x +y -y +z -z`` top to bottom, unrotated.
``horizon`` (6:1): py360convert's strip F R B L U D = ``+z +x -z -x +y -y``, unrotated.

A 6:1 image is never guessed (``strip_h`` or ``horizon``?): ``auto`` refuses it with a
one-line error listing both. Peers' names (:data:`LAYOUT_ALIASES`): ``dice``
(py360convert) is ``cross_h``, ``skylibs`` (skylibs' ``cube``) is ``cross_v``.
py360convert's ``list`` is the layout ``list``: a ``.npy`` of ``(6, N, N, C)`` faces in
its order F R B L U D; its ``dict`` is six files whose names carry the keys
``R L U D F B`` (face-name set ``R``); :func:`faces_from_py360` takes its in-memory
``list``/``dict``/``dice``/``horizon`` output. py360convert's faces are in OpenGL
orientation once its panorama is read as ``envmap`` reads it (F = the image centre =
+Z); skylibs' frame is Mitsuba's turned 180 deg about +Y, so its lat-long is the same
image and its front face (its -Z) is ``+z``.

``faces``: six files named by a pattern, a path in which ``{face}`` or ``*`` stands for
the face name. Accepted names (any one set, the same for all six files):

=====  ========  ===========
face   short     long        position
=====  ========  ===========
+x     ``px``    ``posx``    ``right``
-x     ``nx``    ``negx``    ``left``
+y     ``py``    ``posy``    ``top``
-y     ``ny``    ``negy``    ``bottom``
+z     ``pz``    ``posz``    ``front``
-z     ``nz``    ``negz``    ``back``
=====  ========  ===========

(``right``/``left``/... are the faces seen from inside looking at ``front`` = ``+z``
with ``top`` = ``+y`` up, the cross layouts' centre.) :func:`write_cube` writes the
short names unless told otherwise.

Sphere and angular maps (square images) are read by :mod:`mirrorenv.forms.rim`; the
form of an image is told from its shape by :func:`mirrorenv.forms.detect.detect_form`.

Every problem with the input raises :class:`~mirrorenv.runtime.errors.MirrorenvError` naming the
parameter, the file and the problem, on one line.
"""

from __future__ import annotations

import os
from math import gcd
from pathlib import Path

import numpy as np

from ..runtime.errors import MirrorenvError, one_line, shown, where
from .images import as_hwc, atomic_output, check_writable, read_image, temp_beside, write_file
from .texels import check_texels

#: Face order of the ``(6, N, N, C)`` array (OpenGL's).
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")

#: Face-name sets accepted in six-file patterns, keyed by the name of ``+x``.
FACE_NAMES = {
    "px": ("px", "nx", "py", "ny", "pz", "nz"),
    "posx": ("posx", "negx", "posy", "negy", "posz", "negz"),
    "right": ("right", "left", "top", "bottom", "front", "back"),
    # py360convert's ``dict`` keys (F R B L U D)
    "R": ("R", "L", "U", "D", "F", "B"),
}

#: Cell of each face in the one-image layouts: ``(columns, rows)`` of the grid in units
#: of the face size, then per face (in :data:`FACES` order) ``(row, column, quarter
#: turns)`` (``np.rot90`` counter-clockwise turns applied to the face when placed).
_GRIDS = {
    "cross_h": ((4, 3), ((1, 2, 0), (1, 0, 0), (0, 1, 0), (2, 1, 0), (1, 1, 0), (1, 3, 0))),
    "cross_v": ((3, 4), ((1, 2, 0), (1, 0, 0), (0, 1, 0), (2, 1, 0), (1, 1, 0), (3, 1, 2))),
    "strip_h": ((6, 1), tuple((0, k, 0) for k in range(6))),
    "strip_v": ((1, 6), tuple((k, 0, 0) for k in range(6))),
    # py360convert's "horizon": F R B L U D = +z +x -z -x +y -y, unrotated
    "horizon": ((6, 1), ((0, 1, 0), (0, 3, 0), (0, 4, 0), (0, 5, 0), (0, 0, 0), (0, 2, 0))),
}

#: Peers' names for layouts (py360convert's ``cube_format``, skylibs' ``cube``).
LAYOUT_ALIASES = {"dice": "cross_h", "skylibs": "cross_v"}

#: Aspect ratios shared by layouts that differ in face order: never guessed.
_AMBIGUOUS = {(6, 1): ("strip_h", "horizon")}

#: py360convert's face order of its ``list``/``dict``/``horizon`` formats, as indices
#: into :data:`FACES`: F R B L U D = +z +x -z -x +y -y.
PY360_ORDER = (4, 0, 5, 1, 2, 3)

#: Layouts of one image, then the six-file layout, then py360convert's ``list`` (a
#: ``.npy`` of ``(6, N, N, C)`` faces in its order F R B L U D) and the peers' aliases.
LAYOUTS = tuple(_GRIDS) + ("faces", "list") + tuple(LAYOUT_ALIASES)

_MARKERS = ("{face}", "*")


# ------------------------------------------------------------------------------------
# Layout helpers (pure NumPy)
# ------------------------------------------------------------------------------------

def aspect_ratio(w: int, h: int) -> str:
    """``"W:H"`` reduced by the greatest common divisor, e.g. ``aspect_ratio(640, 480)``
    is ``"4:3"``."""
    g = gcd(w, h) or 1
    return f"{w // g}:{h // g}"


def check_layout(layout: str, allowed=LAYOUTS, param: str = "layout") -> str:
    """``layout`` if it is in ``allowed``, a peer's alias resolved
    (:data:`LAYOUT_ALIASES`); otherwise a one-line error naming ``param``."""
    if layout not in allowed and LAYOUT_ALIASES.get(layout) not in allowed:
        raise MirrorenvError(f"{param}: unknown layout '{layout}' (expected one of "
                             f"{', '.join(allowed)})")
    return LAYOUT_ALIASES.get(layout, layout)


def layout_of_shape(height: int, width: int, param: str | None = None, path=None) -> str | None:
    """The one-image layout whose aspect ratio ``width:height`` matches, or ``None``.

    A ratio that several layouts share with different face orders (6:1: ``strip_h``
    +x -x +y -y +z -z, py360convert's ``horizon`` F R B L U D) is never guessed: with
    ``param`` it raises a one-line :class:`MirrorenvError` listing the choices, without
    it returns ``None``."""
    for (cols, rows), names in _AMBIGUOUS.items():
        if width * rows == height * cols:
            if param is None:
                return None
            raise MirrorenvError(
                f"{where(param, path)}: a {cols}:{rows} strip ({width}x{height}) in unknown "
                f"face order; say which: layout strip_h (+x -x +y -y +z -z) or horizon "
                f"(py360convert: F R B L U D = +z +x -z -x +y -y)")
    for name, ((cols, rows), _) in _GRIDS.items():
        if width * rows == height * cols:
            return name
    return None


def is_cube_ratio(height: int, width: int) -> bool:
    """Whether a ``height`` x ``width`` image has the aspect ratio of a one-image cube
    layout (4:3, 3:4, 6:1, 1:6)."""
    return any(width * r == height * c for (c, r), _ in _GRIDS.values())


def expected_ratios() -> str:
    """The one-image cube layouts' ratios, for messages: ``"4:3 cross_h, ..."``."""
    return ", ".join(f"{c}:{r} {name}" for name, ((c, r), _) in _GRIDS.items())


def faces_from_py360(cube, cube_format: str | None = None, param: str = "cube") -> np.ndarray:
    """py360convert's cube (``e2c`` output) -> ``(6, N, N, C)`` faces in OpenGL order.

    ``cube``: a ``dict`` with keys F R B L U D, a ``list`` of six faces in that order,
    or an image in ``cube_format`` ``"dice"`` (4:3 cross) or ``"horizon"`` (6:1 strip).
    py360convert's faces are already in OpenGL orientation (measured), only their
    order differs: F R B L U D = +z +x -z -x +y -y."""
    if isinstance(cube, dict):
        missing = [k for k in "FRBLUD" if k not in cube]
        if missing:
            raise MirrorenvError(f"{param}: py360convert dict without face(s) {', '.join(missing)}")
        cube = [cube[k] for k in "FRBLUD"]
    if isinstance(cube, (list, tuple)):
        if len(cube) != 6:
            raise MirrorenvError(f"{param}: py360convert list of {len(cube)} faces (expected 6)")
        faces = [None] * 6
        for k, f in zip(PY360_ORDER, cube):
            faces[k] = np.asarray(f)
        return validate_faces(np.stack(faces), param, channels=None, check_values=False)
    layout = {"dice": "cross_h", "horizon": "horizon"}.get(cube_format)
    if layout is None:
        raise MirrorenvError(f"{param}: cube_format must be dice, horizon, list or dict, "
                             f"got {shown(cube_format)}")
    return split_layout(cube, layout, param)


def split_layout(image: np.ndarray, layout: str, param: str = "image", path=None) -> np.ndarray:
    """Cut a one-image cube layout into faces.

    ``image``: ``(H, W, C)`` (or ``(H, W)``); ``layout``: ``cross_h``, ``cross_v``,
    ``strip_h`` or ``strip_v`` (see the module docstring). Returns ``(6, N, N, C)``
    faces in OpenGL order and orientation (a copy). Raises :class:`MirrorenvError` for a
    wrong aspect ratio or an unknown layout, naming ``param`` and ``path``.
    """
    layout = check_layout(layout, tuple(_GRIDS))
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[..., None]
    subject = where(param, path)
    if a.ndim != 3:
        raise MirrorenvError(f"{subject}: expected an (H, W, C) image, got shape {a.shape}")
    h, w = a.shape[:2]
    if h == 0 or w == 0:
        raise MirrorenvError(f"{subject}: zero-sized image (shape {a.shape})")
    (cols, rows), cells = _GRIDS[layout]
    if w * rows != h * cols:
        raise MirrorenvError(f"{subject}: wrong aspect ratio {aspect_ratio(w, h)} ({w}x{h}) for "
                             f"layout {layout} (expected {cols}:{rows})")
    n = w // cols
    faces = np.empty((6, n, n, a.shape[2]), dtype=a.dtype)
    for f, (r, c, k) in enumerate(cells):
        cell = a[r * n:(r + 1) * n, c * n:(c + 1) * n]
        faces[f] = np.rot90(cell, -k, axes=(0, 1))   # undo the placement turn
    return faces


def join_layout(faces: np.ndarray, layout: str, fill: float = 0.0) -> np.ndarray:
    """Assemble ``(6, N, N, C)`` faces (OpenGL order and orientation) into one image in
    ``layout`` (``cross_h``, ``cross_v``, ``strip_h``, ``strip_v``); empty cells get
    ``fill``. Returns ``(rows N, columns N, C)`` float32."""
    layout = check_layout(layout, tuple(_GRIDS))
    faces = validate_faces(faces, "faces", channels=None, check_values=False)
    n, c = faces.shape[1], faces.shape[3]
    (cols, rows), cells = _GRIDS[layout]
    out = np.full((rows * n, cols * n, c), fill, dtype=faces.dtype)
    for f, (r, col, k) in enumerate(cells):
        out[r * n:(r + 1) * n, col * n:(col + 1) * n] = np.rot90(faces[f], k, axes=(0, 1))
    return out


def validate_faces(faces, param: str = "data", path=None, channels=(1, 3, 4),
                   check_values: bool = True) -> np.ndarray:
    """Check a cube-map array and return it as C-contiguous float32 ``(6, N, N, C)``.

    Raises :class:`MirrorenvError` (naming ``param`` and ``path``) unless ``faces`` has
    shape ``(6, N, N, C)`` (``(6, N, N)`` gets a channel axis) with ``N > 0``, square
    faces and ``C`` in ``channels`` (``None``: any); with ``check_values`` also for
    NaN/Inf and negative texels (:func:`mirrorenv.io.texels.check_texels`, the one policy).
    """
    subject = where(param, path)
    try:
        a = np.asarray(faces, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise MirrorenvError(f"{subject}: not a numeric array ({one_line(e)})") from None
    if a.ndim == 3:
        a = a[..., None]
    if a.ndim != 4 or a.shape[0] != 6:
        raise MirrorenvError(f"{subject}: expected cube faces of shape (6, N, N, C), got {a.shape}")
    if a.size == 0:
        raise MirrorenvError(f"{subject}: zero-sized image (shape {a.shape})")
    if a.shape[1] != a.shape[2]:
        raise MirrorenvError(f"{subject}: non-square faces {a.shape[2]}x{a.shape[1]} "
                             f"(cube faces must be N x N)")
    if check_values:
        return check_texels(a, param, path, channels)
    if channels is not None and a.shape[3] not in tuple(channels):
        check_texels(a[:, :1, :1], param, path, channels)   # raises the channel message
    return np.ascontiguousarray(a)


# ------------------------------------------------------------------------------------
# Six-file patterns
# ------------------------------------------------------------------------------------

def is_pattern(path) -> bool:
    """Whether ``path`` names six files (contains ``{face}`` or ``*``)."""
    s = str(path)
    return any(m in s for m in _MARKERS)


def face_paths(pattern, names: str = "px") -> list[Path]:
    """The six paths of ``pattern`` (``{face}`` and ``*`` replaced by the names of set
    ``names``: ``px``, ``posx`` or ``right``), in face order."""
    if names not in FACE_NAMES:
        raise MirrorenvError(f"names: unknown face-name set '{names}' (expected one of "
                             f"{', '.join(FACE_NAMES)})")
    s = str(pattern)
    out = []
    for name in FACE_NAMES[names]:
        p = s
        for m in _MARKERS:
            p = p.replace(m, name)
        out.append(Path(p))
    return out


def _find_face_files(pattern: str, param: str) -> tuple[str, list[Path]]:
    found = {k: [p.is_file() for p in face_paths(pattern, k)] for k in FACE_NAMES}
    complete = [k for k, ok in found.items() if all(ok)]
    if len(complete) > 1:
        raise MirrorenvError(f"{param} '{pattern}': ambiguous, complete face sets for "
                             f"names {' and '.join(complete)} both exist")
    if complete:
        return complete[0], face_paths(pattern, complete[0])
    best = max(found, key=lambda k: sum(found[k]))
    if not any(found[best]):
        tried = "; ".join(" ".join(v) for v in FACE_NAMES.values())
        raise MirrorenvError(f"{param} '{pattern}': no face files found (tried face names "
                             f"{tried})")
    paths = face_paths(pattern, best)
    missing = [f"{FACES[i]} ('{paths[i]}')" for i, ok in enumerate(found[best]) if not ok]
    raise MirrorenvError(f"{param} '{pattern}': missing face file(s) {', '.join(missing)}")


def _read_six(pattern: str, param: str, channels) -> np.ndarray:
    _, paths = _find_face_files(pattern, param)
    faces = []
    for i, p in enumerate(paths):
        a = check_texels(read_image(p, param), param, p, channels)
        h, w = a.shape[:2]
        if h != w:
            raise MirrorenvError(f"{param} '{p}': non-square face {FACES[i]} of {w}x{h} "
                                 f"(cube faces must be N x N)")
        if faces:
            n0, c0 = faces[0].shape[0], faces[0].shape[2]
            if h != n0:
                raise MirrorenvError(f"{param} '{p}': faces of different sizes: face {FACES[i]} "
                                     f"is {w}x{h}, face {FACES[0]} ('{paths[0]}') is {n0}x{n0}")
            if a.shape[2] != c0:
                raise MirrorenvError(f"{param} '{p}': faces with different channel counts: "
                                     f"face {FACES[i]} has {a.shape[2]}, face {FACES[0]} "
                                     f"('{paths[0]}') has {c0}")
        faces.append(a)
    return np.stack(faces)


# ------------------------------------------------------------------------------------
# Reading and writing
# ------------------------------------------------------------------------------------

def read_cube(path_or_pattern: str, layout: str = "auto", param: str = "filename",
              channels=(1, 3, 4)) -> np.ndarray:
    """Read a cube map from disk as ``(6, N, N, C)`` float32 linear faces (OpenGL order
    and orientation).

    ``path_or_pattern``: one image in a layout, a ``.npy`` holding the ``(6, N, N, C)``
    array itself, or a pattern with ``{face}`` or ``*`` naming six files (see the module
    docstring for the accepted face names). ``layout``: ``auto`` (a pattern means
    ``faces``; one image's layout follows from its aspect ratio: 4:3 ``cross_h``,
    3:4 ``cross_v``, 6:1 ``strip_h``, 1:6 ``strip_v``) or one of :data:`LAYOUTS`.
    Raises :class:`MirrorenvError` naming ``param``, the file and the problem: missing
    or unreadable file, missing face file (named), wrong aspect ratio, non-square faces,
    faces of different sizes, channel count not in ``channels``, NaN/Inf or negative
    texels, zero-sized image, unknown layout.
    """
    layout = check_layout(layout, ("auto",) + LAYOUTS)
    src = str(path_or_pattern)
    if is_pattern(src):
        if layout not in ("auto", "faces"):
            raise MirrorenvError(f"{param} '{src}': a pattern names six face files, but "
                                 f"layout {layout} is one image")
        return _read_six(src, param, channels)
    if layout == "faces":
        raise MirrorenvError(f"{param} '{src}': layout faces needs a pattern with "
                             f"{{face}} or * for the six file names")
    if layout == "list" or (Path(src).suffix.lower() == ".npy" and Path(src).is_file()):
        a = read_npy_any(src, param) if Path(src).suffix.lower() == ".npy" else None
        if a is None or a.ndim != 4:
            if layout == "list":
                raise MirrorenvError(f"{param} '{src}': layout list needs a .npy of six faces "
                                     f"(6, N, N, C) in py360convert's order F R B L U D")
        else:
            a = validate_faces(a, param, src, channels)
            if layout == "list":      # py360convert's F R B L U D -> OpenGL's order
                a = np.ascontiguousarray(a[np.argsort(PY360_ORDER)])
            return a
    a = check_texels(read_image(src, param), param, src, channels)
    h, w = a.shape[:2]
    if layout == "auto":
        layout = layout_of_shape(h, w, param, src)
        if layout is None:
            raise MirrorenvError(f"{param} '{src}': wrong aspect ratio {aspect_ratio(w, h)} "
                                 f"({w}x{h}) for a cube map (expected {expected_ratios()}, "
                                 f"or six files)")
    return np.ascontiguousarray(split_layout(a, layout, param, src))


def read_npy_any(path, param: str) -> np.ndarray:
    """``np.load`` a numeric ``.npy`` of any rank, errors as :func:`read_image`'s."""
    try:
        a = np.load(path, allow_pickle=False)
    except Exception as e:
        raise MirrorenvError(f"{param} '{path}': unreadable image "
                             f"({one_line(e)})") from None
    if a.dtype.kind not in "biuf":
        raise MirrorenvError(f"{param} '{path}': holds a {a.dtype} array, not numbers")
    return a


def write_cube(path_or_pattern: str, faces: np.ndarray, layout: str = "cross_h",
               names: str = "px") -> list[Path]:
    """Write ``(6, N, N, C)`` faces (OpenGL order and orientation) to disk; returns the
    paths written.

    A ``path_or_pattern`` with ``{face}`` or ``*`` writes six files (face names from set
    ``names``: ``px``, ``posx`` or ``right``); then ``layout`` must be ``faces`` or the
    default. Otherwise one image in ``layout`` (``cross_h``, ``cross_v``, ``strip_h``,
    ``strip_v``; a ``.npy`` stores that image too). The format follows the extension
    (:func:`~mirrorenv.io.images.write_image`). All-or-nothing: every file is written to
    a temporary name first and renamed into place only when all succeeded; if a rename
    fails, the files already replaced are restored.
    """
    layout = check_layout(layout)
    faces = validate_faces(faces, "faces", channels=None, check_values=False)
    dst = str(path_or_pattern)
    if layout == "list":              # py360convert's order, as one .npy
        if Path(dst).suffix.lower() != ".npy":
            raise MirrorenvError(f"output '{dst}': layout list writes a .npy of six faces")
        path = check_writable(dst, "output")
        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            np.save(f, np.ascontiguousarray(faces[list(PY360_ORDER)]))
        return [Path(path)]
    if is_pattern(dst):
        if layout not in ("faces", "cross_h"):
            raise MirrorenvError(f"output '{dst}': a pattern writes six face files, but "
                                 f"layout {layout} is one image")
        paths = face_paths(dst, names)
        images = list(faces)
    else:
        if layout == "faces":
            raise MirrorenvError(f"output '{dst}': layout faces needs a pattern with "
                                 f"{{face}} or * for the six file names")
        paths = [Path(dst)]
        images = [join_layout(faces, layout)]
    for p in paths:
        check_writable(p, "output")
    write_all_atomic(paths, images)
    return paths


def write_all_atomic(paths: list[Path], images: list[np.ndarray]) -> None:
    """Write ``images[k]`` to ``paths[k]`` for all ``k``, all or nothing."""
    temps: list[str] = []
    try:
        for p, img in zip(paths, images):
            temps.append(temp_beside(p))
            write_file(temps[-1], as_hwc(img), p)
    except BaseException:
        for t in temps:
            if os.path.exists(t):
                os.unlink(t)
        raise
    # Commit: move existing files aside, move the new ones in; undo on any failure.
    backups: list[tuple[Path, str]] = []
    placed: list[Path] = []
    try:
        for p in paths:
            if p.exists():
                b = temp_beside(p)
                os.replace(p, b)
                backups.append((p, b))
        for p, t in zip(paths, temps):
            os.replace(t, p)
            placed.append(p)
    except BaseException:
        for p in placed:
            if p.exists():
                os.unlink(p)
        for p, b in backups:
            os.replace(b, p)
        for t in temps:
            if os.path.exists(t):
                os.unlink(t)
        raise
    for _, b in backups:
        os.unlink(b)
