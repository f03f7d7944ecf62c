"""Direction <-> image mappings of the environment-map forms, with their Jacobians.

Every mapping between a unit direction and a position in an environment image lives
here, once, next to its Jacobian (the solid angle per unit image area), so that the
emitters (``plugins/emitters/cubemap.py``, ``spheremap.py``), the conversions
(:mod:`mirrorenv.tools.convert`) and the tests share one implementation. The functions take
and return Dr.Jit arrays of the active Mitsuba variant (``mi.Vector3f``,
``mi.Point2f``, ...; resolved at call time, so any variant works) and contain no NumPy,
so they can be traced inside Mitsuba kernels. The ``*_texel_solid_angle`` functions
are the exception: they return NumPy arrays for analysis and conversion code.

Frames
------
*Local* directions are in the emitter's local frame, which is Mitsuba's world when
``to_world`` is the identity: right-handed, **+Y up**, exactly the frame of Mitsuba's
lat-long ``envmap`` (whose image centre is +Z).

* **Lat-long** (``latlong_uv``): Mitsuba 3 ``envmap``'s convention,
  ``u = atan2(d.x, -d.z) / (2 pi)`` wrapped to [0, 1), ``v = acos(d.y) / pi``. Row 0 is
  +Y, u = 0.5 (the image centre) is +Z, u = 0.25 is +X. Columns are texel-centred and
  periodic (column ``x`` at ``u = (x + 0.5)/W``); rows are vertex-centred, row ``y``
  at ``v = y/(H - 1)`` (row 0 exactly the pole), as ``envmap`` interpolates them.
* **Cube** (``cube_face_uv``): OpenGL's table (GL 4.5 core, table 8.19; Green 1986),
  faces +x, -x, +y, -y, +z, -z (indices 0..5); ``s`` runs along a face's columns,
  ``t`` along its rows (row 0 first), texel ``(i, j)`` centred at
  ``((i + 0.5)/N, (j + 0.5)/N)``. OpenGL's cube frame is left-handed as seen from
  inside the cube, so it is related to the right-handed local frame by a mirror:
  ``d_cube = (-x, y, z)`` (:func:`local_to_cube`; three.js makes the same flip). With
  it, the +Z face shows what ``envmap`` shows at its image centre, +Y is up on the four
  side faces, and a horizontal cross ``. +Y . . / -X +Z +X -Z / . -Y . .`` of faces in
  OpenGL orientation is the seamless panorama (left to right) that a common tool
  (py360convert, cmft, three.js) produces from a lat-long map whose centre is "front".
* **Sphere** (``sphere_map_st``): OpenGL's GL_SPHERE_MAP. An orthographic viewer on
  the +z axis looks down -z at a mirror ball; ``m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)``,
  ``s = rx/m + 1/2``, ``t = ry/m + 1/2``. ``s`` runs along the columns and ``t`` upwards:
  image row 0 (the top) is ``t = 1``, as in a photograph of the ball with +y up. The
  image centre is ``r = +z`` and the rim is ``r = -z``. The sphere frame is chosen by
  ``orientation`` (:func:`local_to_sphere`): ``"opengl"`` (default) is the local frame
  itself (centre +Z, top +Y, right +X: the ball photographed from +Z, which matches the
  centre of ``envmap``); ``"blender"`` is Blender's "Mirror Ball" (centre -Y, top +Z, right +X
  in Blender's Z-up world) after Mitsuba's frame is turned into Blender's
  (axes x, y, z -> Blender's y, z, x): centre local -X, top +Y, right +Z; ``"skylibs"`` is
  skylibs' ``sphere``, the OpenGL ball mirrored left-right.
* **Angular** (``angular_st``): Debevec's angular map (light probe), in the sphere
  frame: the disk radius is linear in the angle from +z (:mod:`mirrorenv.forms.angular`).

Bilinear lookups
----------------
``*_bilinear_taps`` return the four ``(texel index, weight)`` taps of a bilinear
lookup; :func:`gather_taps` sums them from a flat texel array. The cube taps are
seamless: a tap beyond a face edge is taken from the neighbouring face (the texel the
edge folds onto) and the missing corner tap of a cube corner is replaced by the
average of the three texels meeting there (ARB_seamless_cube_map behaviour). The
sphere taps drop texels that do not overlap the disk and renormalize the others, so
the dark outside never bleeds into the rim.
"""

from __future__ import annotations

import math

import numpy as np

from ..runtime.errors import MirrorenvError

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Orientations accepted by :func:`local_to_sphere`.
SPHERE_ORIENTATIONS = ("opengl", "blender", "skylibs")


def _mi():
    import mitsuba as mi
    return mi


# ---------------------------------------------------------------------------
# Frame changes
# ---------------------------------------------------------------------------

def _as_float(n):
    """A texel count (Python int, or ``mi.Int32`` per lane at varying mip levels) as a
    factor of float coordinates."""
    return n if isinstance(n, int) else _mi().Float(n)


def local_to_cube(d_local):
    """Emitter-local (right-handed, +Y up) direction -> OpenGL cube frame: ``(-x, y, z)``.

    The mirror makes the left-handed cube frame of OpenGL show an upright,
    non-mirrored image; it is its own inverse (see :func:`cube_to_local`)."""
    mi = _mi()
    return mi.Vector3f(-d_local.x, d_local.y, d_local.z)


def cube_to_local(d_cube):
    """OpenGL cube frame -> emitter-local direction (the inverse of :func:`local_to_cube`)."""
    mi = _mi()
    return mi.Vector3f(-d_cube.x, d_cube.y, d_cube.z)


def check_sphere_orientation(orientation: str, param: str = "orientation") -> str:
    """Validate a sphere-map orientation name; raises :class:`MirrorenvError`."""
    if orientation not in SPHERE_ORIENTATIONS:
        raise MirrorenvError(f"{param}: unknown sphere-map orientation {orientation!r}; "
                             f"use one of {', '.join(SPHERE_ORIENTATIONS)}")
    return orientation


def local_to_sphere(d_local, orientation: str = "opengl"):
    """Emitter-local direction -> sphere-map frame (viewer on +z, image up +y, right +x);
    also the frame of the angular map (:mod:`mirrorenv.forms.angular`).

    ``"opengl"``: the identity (centre +Z, top +Y, right +X). ``"blender"``: Blender's
    Mirror Ball (centre -Y, top +Z, right +X of Blender's Z-up world) after Mitsuba's
    frame is turned into Blender's (Mitsuba's axes x, y, z become Blender's y, z, x:
    ``b = to_world d = (z, x, y)``, ``to_world = [[0,0,1],[1,0,0],[0,1,0]]``, Mitsuba's
    +Y up to Blender's +Z up):
    ``d_sphere = (b.x, b.z, -b.y) = (z, y, -x)``, so the ball's centre is local -X, its
    top local +Y (up), its right local +Z. ``"skylibs"``: skylibs' ``sphere`` and
    ``angular`` formats read in Mitsuba's frame (skylibs' frame is Mitsuba's turned
    180 deg about +Y, ``d_skylibs = (-x, y, -z)``, and its maps are centred on its -Z):
    the OpenGL ball mirrored left-right, ``d_sphere = (-x, y, z)``."""
    mi = _mi()
    o = check_sphere_orientation(orientation)
    if o == "opengl":
        return mi.Vector3f(d_local)
    if o == "skylibs":
        return mi.Vector3f(-d_local.x, d_local.y, d_local.z)
    return mi.Vector3f(d_local.z, d_local.y, -d_local.x)


def sphere_to_local(d_sphere, orientation: str = "opengl"):
    """Sphere-map frame -> emitter-local direction (inverse of :func:`local_to_sphere`)."""
    mi = _mi()
    o = check_sphere_orientation(orientation)
    if o == "opengl":
        return mi.Vector3f(d_sphere)
    if o == "skylibs":
        return mi.Vector3f(-d_sphere.x, d_sphere.y, d_sphere.z)
    return mi.Vector3f(-d_sphere.z, d_sphere.y, d_sphere.x)


# ---------------------------------------------------------------------------
# Lat-long (Mitsuba envmap)
# ---------------------------------------------------------------------------

def latlong_uv(d_local):
    """Unit direction (local frame) -> ``envmap`` coordinates ``(u, v)`` in [0,1)x[0,1].

    ``u = atan2(d.x, -d.z)/(2 pi)`` wrapped, ``v = acos(d.y)/pi``."""
    import drjit as dr
    mi = _mi()
    u = dr.atan2(d_local.x, -d_local.z) * dr.inv_two_pi
    v = dr.safe_acos(d_local.y) * dr.inv_pi
    return mi.Point2f(u - dr.floor(u), v)


def latlong_direction(uv):
    """``envmap`` coordinates -> unit direction: ``phi = 2 pi u``, ``theta = pi v``,
    ``d = (sin phi sin theta, cos theta, -cos phi sin theta)``."""
    import drjit as dr
    mi = _mi()
    sp, cp = dr.sincos(dr.two_pi * uv.x)
    st, ct = dr.sincos(dr.pi * uv.y)
    return mi.Vector3f(sp * st, ct, -cp * st)


def latlong_jacobian(uv):
    """Solid angle per unit (u, v) area: ``d omega / (du dv) = 2 pi^2 sin(pi v)``."""
    import drjit as dr
    return 2.0 * dr.pi * dr.pi * dr.sin(dr.pi * uv.y)


def latlong_bilinear_taps(uv, width: int, height: int):
    """Four bilinear taps ``[(index, weight)]`` of ``envmap``'s lookup at ``uv`` in a
    ``(height, width)`` image: columns texel-centred and periodic, rows at
    ``y/(height - 1)`` and clamped. ``index`` = row * width + column. ``width`` and
    ``height`` are ints or, for lookups at lane-varying mip levels, ``mi.Int32``."""
    import drjit as dr
    mi = _mi()
    if isinstance(height, int):
        hm1, hm2 = max(height - 1, 1), max(height - 2, 0)
    else:                                 # lane-varying sizes (mip levels): mi.Int32
        hm1, hm2 = dr.maximum(height - 1, 1), dr.maximum(height - 2, 0)
    x = uv.x * _as_float(width) - 0.5
    y = uv.y * _as_float(hm1)
    x0f, y0f = dr.floor(x), dr.floor(y)
    fx, fy = x - x0f, y - y0f
    x0 = mi.Int32(x0f)
    y0 = dr.clip(mi.Int32(y0f), 0, hm2)
    fy = dr.select(y0f > y0, 1.0, dr.select(y0f < y0, 0.0, fy))
    y1 = dr.minimum(y0 + 1, height - 1)
    # (a lane-varying width is 0 on the lanes a masked gather skipped: a remainder by 0
    # is SIGFPE on the LLVM backend, so those lanes divide by 1; live lanes unchanged)
    wr = width if isinstance(width, int) else dr.maximum(width, 1)
    xs = [(x0 % wr + wr) % wr, ((x0 + 1) % wr + wr) % wr]
    ys = [y0, y1]
    taps = []
    for a, wy in ((0, 1.0 - fy), (1, fy)):
        for b, wx in ((0, 1.0 - fx), (1, fx)):
            taps.append((mi.UInt32(ys[a] * width + xs[b]), wx * wy))
    return taps


def latlong_texel_solid_angle(height: int, width: int) -> np.ndarray:
    """Solid angle (sr) of every texel of an ``envmap`` image, ``(height, width)``.

    Row ``y`` sits at ``theta = pi y/(H - 1)`` and owns the band half-way to its
    neighbours (clamped at the poles): ``(2 pi / W)(cos theta0 - cos theta1)``. The
    array sums to 4 pi."""
    if height < 2 or width < 1:
        raise ValueError("latlong_texel_solid_angle: need height >= 2 and width >= 1")
    y = np.arange(height, dtype=np.float64)
    th0 = np.clip((y - 0.5) * np.pi / (height - 1), 0, np.pi)
    th1 = np.clip((y + 0.5) * np.pi / (height - 1), 0, np.pi)
    band = (2 * np.pi / width) * (np.cos(th0) - np.cos(th1))
    return np.repeat(band[:, None], width, axis=1)


# ---------------------------------------------------------------------------
# Cube map (OpenGL table 8.19)
# ---------------------------------------------------------------------------

def cube_face_uv(d_cube):
    """Direction in the OpenGL cube frame -> ``(face, uv)``.

    ``face``: ``mi.UInt32`` in 0..5 (+x, -x, +y, -y, +z, -z), the axis of largest
    magnitude (ties go to x, then y). ``uv``: ``mi.Point2f`` in [0, 1]^2,
    ``s = (sc/|ma| + 1)/2``, ``t = (tc/|ma| + 1)/2`` with ``(sc, tc, ma)`` from OpenGL's
    table: +x (-z, -y, x), -x (+z, -y, x), +y (+x, +z, y), -y (+x, -z, y),
    +z (+x, -y, z), -z (-x, -y, z). ``d_cube`` need not be normalized."""
    import drjit as dr
    mi = _mi()
    x, y, z = d_cube.x, d_cube.y, d_cube.z
    ax, ay, az = dr.abs(x), dr.abs(y), dr.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)             # otherwise z
    ma = dr.select(is_x, x, dr.select(is_y, y, z))
    pos = ma >= 0
    face = dr.select(is_x, 0, dr.select(is_y, 2, 4)) + dr.select(pos, 0, 1)
    sc = dr.select(is_x, dr.select(pos, -z, z), dr.select(is_y, x, dr.select(pos, x, -x)))
    tc = dr.select(is_y, dr.select(pos, z, -z), -y)
    inv = 1.0 / dr.maximum(dr.abs(ma), 1e-30)      # d = 0 (degenerate) -> the centre
    return mi.UInt32(face), mi.Point2f(0.5 * (sc * inv + 1.0), 0.5 * (tc * inv + 1.0))


def cube_face_frame(face):
    """Per face: ``(n, ds, dt)`` with ``d_cube = n + (2s - 1) ds + (2t - 1) dt`` on the
    unit cube (the inverse of OpenGL's table)."""
    import drjit as dr
    mi = _mi()
    f = mi.UInt32(face)
    # n: +-x, +-y, +-z; sign from the face parity.
    sgn = dr.select((f & 1) == 0, 1.0, -1.0)
    axis = f >> 1
    zero = mi.Float(0.0)
    n = mi.Vector3f(dr.select(axis == 0, sgn, zero), dr.select(axis == 1, sgn, zero),
                    dr.select(axis == 2, sgn, zero))
    # ds: +x face -> -z, -x -> +z, +-y -> +x, +z -> +x, -z -> -x
    ds = mi.Vector3f(dr.select(axis == 0, zero, dr.select(axis == 1, 1.0, sgn)), zero,
                     dr.select(axis == 0, -sgn, zero))
    # dt: +-x -> -y, +y -> +z, -y -> -z, +-z -> -y
    dt = mi.Vector3f(zero, dr.select(axis == 1, zero, -1.0), dr.select(axis == 1, sgn, zero))
    return n, ds, dt


def cube_direction(face, uv):
    """``(face, uv)`` -> unit direction in the OpenGL cube frame (inverse of
    :func:`cube_face_uv`)."""
    import drjit as dr
    n, ds, dt = cube_face_frame(face)
    return dr.normalize(n + (2.0 * uv.x - 1.0) * ds + (2.0 * uv.y - 1.0) * dt)


def cube_jacobian(uv):
    """Solid angle per unit face area in ``(s, t)``: with ``a = 2s - 1``, ``b = 2t - 1``
    on the face plane at distance 1, ``d omega = da db / (1 + a^2 + b^2)^(3/2)``, so
    ``d omega / (ds dt) = 4 / (1 + a^2 + b^2)^(3/2)``."""
    import drjit as dr
    a = 2.0 * uv.x - 1.0
    b = 2.0 * uv.y - 1.0
    q = 1.0 + a * a + b * b
    return 4.0 / (q * dr.sqrt(q))


def cube_texel_solid_angle(n: int) -> np.ndarray:
    """Exact solid angle (sr) of every cube-map texel, ``(6, n, n)`` float64.

    The rectangle ``[a0, a1] x [b0, b1]`` on a face plane at distance 1 subtends
    ``F(a1, b1) - F(a0, b1) - F(a1, b0) + F(a0, b0)`` with
    ``F(a, b) = atan2(a b, sqrt(1 + a^2 + b^2))`` (the integral of
    ``(1 + a^2 + b^2)^(-3/2)``). Faces are identical; the total is exactly 4 pi."""
    if n < 1:
        raise ValueError("cube_texel_solid_angle: n must be positive")
    e = np.linspace(-1.0, 1.0, n + 1)
    a, b = np.meshgrid(e, e, indexing="xy")      # b along rows, a along columns
    F = np.arctan2(a * b, np.sqrt(1.0 + a * a + b * b))
    face = F[1:, 1:] - F[1:, :-1] - F[:-1, 1:] + F[:-1, :-1]
    return np.broadcast_to(face, (6, n, n)).copy()


def cube_texel_index(face, uv, n: int):
    """Texel ``(face, row j, column i)`` containing ``uv`` -> linear index
    ``(face * n + j) * n + i`` (``mi.UInt32``), and the ``(i, j)`` pair."""
    import drjit as dr
    mi = _mi()
    i = dr.clip(mi.Int32(dr.floor(uv.x * n)), 0, n - 1)
    j = dr.clip(mi.Int32(dr.floor(uv.y * n)), 0, n - 1)
    return mi.UInt32((mi.Int32(face) * n + j) * n + i), mi.UInt32(i), mi.UInt32(j)


#: Inverse of OpenGL's table as numbers: per face ``(n, ds, dt)`` with
#: ``d_cube = n + (2s - 1) ds + (2t - 1) dt`` (the same as :func:`cube_face_frame`).
CUBE_FACE_FRAMES = np.array([
    [[1, 0, 0], [0, 0, -1], [0, -1, 0]],     # +x: sc = -rz, tc = -ry
    [[-1, 0, 0], [0, 0, 1], [0, -1, 0]],     # -x: sc = +rz, tc = -ry
    [[0, 1, 0], [1, 0, 0], [0, 0, 1]],       # +y: sc = +rx, tc = +rz
    [[0, -1, 0], [1, 0, 0], [0, 0, -1]],     # -y: sc = +rx, tc = -rz
    [[0, 0, 1], [1, 0, 0], [0, -1, 0]],      # +z: sc = +rx, tc = -ry
    [[0, 0, -1], [-1, 0, 0], [0, -1, 0]],    # -z: sc = -rx, tc = -ry
], dtype=np.float64)


def cube_edge_table(n: int) -> np.ndarray:
    """Where a tap one texel beyond a face edge lands, per face and side.

    Returns ``(6, 4, 5)`` int64: for face ``f`` and side 0..3 (beyond column 0,
    beyond column n-1, beyond row 0, beyond row n-1) the neighbour face ``f2`` and
    ``(i0, di, j0, dj)`` such that the tap at along-edge index ``k`` (the row for sides
    0/1, the column for 2/3) is texel ``(f2, row j0 + dj k, column i0 + di k)``.

    Derivation (folding): the virtual texel centre half a texel beyond the edge, on
    the face plane, is moved to half a texel inside the adjacent face,
    ``p = (1 - 1/n) n_f +- ds_f (or dt_f) + c dt_f (or ds_f)``; the adjacent face is
    the one whose normal is ``+- ds_f`` (``dt_f``), and ``p`` is on it
    (``p . n2 = 1``), so its coordinates are ``p . ds2``, ``p . dt2``: a texel centre."""
    F = CUBE_FACE_FRAMES
    out = np.zeros((6, 4, 5), np.int64)
    centres = (2.0 * np.arange(n) + 1.0) / n - 1.0
    for f in range(6):
        nf, dsf, dtf = F[f]
        for side, (axis, sign) in enumerate([(dsf, -1), (dsf, 1), (dtf, -1), (dtf, 1)]):
            other = dtf if side < 2 else dsf
            normal = sign * axis
            f2 = int(np.flatnonzero(np.all(F[:, 0] == normal, axis=1))[0])
            p = (1.0 - 1.0 / n) * nf + normal + centres[:, None] * other      # (n, 3)
            col = np.rint(((p @ F[f2, 1]) + 1.0) * 0.5 * n - 0.5).astype(np.int64)
            row = np.rint(((p @ F[f2, 2]) + 1.0) * 0.5 * n - 0.5).astype(np.int64)
            di = int(col[-1] - col[0]) // max(n - 1, 1)
            dj = int(row[-1] - row[0]) // max(n - 1, 1)
            out[f, side] = (f2, col[0], di, row[0], dj)
    return out


_EDGE_TABLES: dict = {}


def _edge_table_array(n: int):
    """:func:`cube_edge_table` packed for Dr.Jit, cached per variant and ``n``:
    ``f2 | i0 flag << 3 | (di + 1) << 4 | j0 flag << 6 | (dj + 1) << 7`` (``i0``, ``j0``
    are 0 or n - 1)."""
    mi = _mi()
    key = (mi.variant(), n)
    arr = _EDGE_TABLES.get(key)
    if arr is None:
        t = cube_edge_table(n).reshape(24, 5)
        assert np.all((t[:, 1] == 0) | (t[:, 1] == n - 1)) and np.all((t[:, 3] == 0) | (t[:, 3] == n - 1))
        code = (t[:, 0] | ((t[:, 1] > 0).astype(np.int64) << 3) | ((t[:, 2] + 1) << 4)
                | ((t[:, 3] > 0).astype(np.int64) << 6) | ((t[:, 4] + 1) << 7))
        arr = _EDGE_TABLES[key] = mi.UInt32(code.astype(np.uint32))
    return arr


def cube_bilinear_taps(face, uv, n: int):
    """Four seamless bilinear taps ``[(index, weight)]`` at ``(face, uv)`` in a cube map
    of ``n x n`` faces, ``index = (face * n + row) * n + column``.

    Taps in the face are direct. A tap one texel beyond an edge is the texel of the
    neighbouring face that the edge folds it onto (:func:`cube_edge_table`). Beyond a
    corner no texel exists: its weight is shared equally by the three texels that
    meet at the cube corner, which makes the lookup continuous there too. (The folded
    taps sit up to half a texel along the edge from where the extended face grid
    would put them, as in ARB_seamless_cube_map: continuous, first-order accurate.)
    ``n``: an int, or ``mi.Int32`` per lane (lookups at lane-varying mip levels)."""
    import drjit as dr
    mi = _mi()
    # the packed table is the same for every n >= 2 (and right for n = 1, where the
    # along-edge index is 0): lane-varying n (mip levels) reads the n = 2 one
    table = _edge_table_array(n if isinstance(n, int) else 2)
    x = uv.x * _as_float(n) - 0.5
    y = uv.y * _as_float(n) - 0.5
    x0f, y0f = dr.floor(x), dr.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = mi.Int32(x0f), mi.Int32(y0f)
    face = mi.Int32(face)

    def tap(ix, iy):
        outx = (ix < 0) | (ix >= n)
        outy = (iy < 0) | (iy >= n)
        fold = outx ^ outy
        side = dr.select(outx, dr.select(ix < 0, 0, 1), dr.select(iy < 0, 2, 3))
        k = dr.select(outx, iy, ix)
        code = mi.Int32(dr.gather(mi.UInt32, table, mi.UInt32(face * 4 + side), fold))
        f2 = code & 7
        col = ((code >> 3) & 1) * (n - 1) + (((code >> 4) & 3) - 1) * k
        row = ((code >> 6) & 1) * (n - 1) + (((code >> 7) & 3) - 1) * k
        folded = (f2 * n + row) * n + col
        direct = (face * n + dr.clip(iy, 0, n - 1)) * n + dr.clip(ix, 0, n - 1)
        return mi.UInt32(dr.select(fold, folded, direct)), outx & outy

    corners = [(0, 0), (1, 0), (0, 1), (1, 1)]
    w = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy]
    taps = [tap(x0 + cx, y0 + cy) for cx, cy in corners]
    # At most one of the four taps is beyond a corner; hand its weight to the others.
    out_w = mi.Float(0.0)
    for k in range(4):
        out_w += dr.select(taps[k][1], w[k], 0.0)
    result = []
    for k in range(4):
        idx, corner = taps[k]
        wk = dr.select(corner, 0.0, w[k] + out_w / 3.0)
        result.append((idx, wk))
    return result


# ---------------------------------------------------------------------------
# Sphere map (OpenGL GL_SPHERE_MAP)
# ---------------------------------------------------------------------------

def sphere_map_st(r):
    """Unit reflected direction in the sphere frame -> ``(s, t)`` in [0, 1]^2:
    ``m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)``, ``s = rx/m + 1/2``, ``t = ry/m + 1/2``.
    ``r = -z`` (the rim, singular) maps to the centre's opposite: it is clamped to
    the rim point ``(1, 1/2)``."""
    import drjit as dr
    mi = _mi()
    m = 2.0 * dr.sqrt(r.x * r.x + r.y * r.y + dr.square(r.z + 1.0))
    # On the singular direction r = -z every rim point is right; pick one.
    sing = m < 1e-12
    inv = dr.select(sing, 0.0, 1.0 / dr.maximum(m, 1e-30))
    s = dr.select(sing, 1.0, r.x * inv + 0.5)
    t = dr.select(sing, 0.5, r.y * inv + 0.5)
    return mi.Point2f(s, t)


def sphere_map_direction(st):
    """``(s, t)`` -> ``(r, valid)``: the inverse of :func:`sphere_map_st`.

    The ball normal is ``n = (2s - 1, 2t - 1, sqrt(1 - nx^2 - ny^2))`` and
    ``r = 2 (n . v) n - v`` with ``v = (0, 0, 1)``:
    ``r = (2 nz nx, 2 nz ny, 2 nz^2 - 1)``. ``valid`` is false outside the disk
    (``nx^2 + ny^2 > 1``), where ``r`` is clamped to the rim direction ``-z``."""
    import drjit as dr
    mi = _mi()
    nx = 2.0 * st.x - 1.0
    ny = 2.0 * st.y - 1.0
    rho2 = nx * nx + ny * ny
    valid = rho2 <= 1.0
    nz = dr.safe_sqrt(1.0 - rho2)
    return mi.Vector3f(2.0 * nz * nx, 2.0 * nz * ny, 2.0 * nz * nz - 1.0), valid


def sphere_map_jacobian(st=None):
    """Solid angle per unit ``(s, t)`` area inside the disk: the constant 16.

    A direction at angle ``alpha`` from +z has its normal at ``alpha/2``, so the disk
    radius is ``rho = sin(alpha/2)`` (``rho = |(2s - 1, 2t - 1)|``) and
    ``d omega = sin(alpha) d alpha d phi = 4 rho d rho d phi = 4 dA_disk``; with
    ``dA_disk = 4 ds dt`` this is 16 (the sphere map is Lambert's azimuthal
    equal-area projection). Its distortion, not its area, explodes at the rim: a rim
    texel is squeezed around a circle of directions close to -z."""
    return 16.0


def sphere_square_st(u):
    """Sampling square ``u`` in [0, 1]^2 -> sphere-map ``(s, t)`` inside the disk, by
    Shirley and Chiu's concentric map (area-preserving up to the constant pi/4 from
    [-1, 1]^2 to the unit disk). Every point of the square lands in the disk."""
    mi = _mi()
    p = mi.warp.square_to_uniform_disk_concentric(u)
    return mi.Point2f(0.5 * (p.x + 1.0), 0.5 * (p.y + 1.0))


def sphere_st_square(st):
    """Inverse of :func:`sphere_square_st` (for ``st`` inside the disk)."""
    mi = _mi()
    return mi.warp.uniform_disk_to_square_concentric(mi.Point2f(2.0 * st.x - 1.0, 2.0 * st.y - 1.0))


def sphere_square_jacobian():
    """Solid angle per unit area of the sampling square of :func:`sphere_square_st`:
    ``du -> d(disk) = pi du`` (concentric map: the disk's area pi over the square's
    area 1) and ``d omega = 4 d(disk)`` (:func:`sphere_map_jacobian`), so
    ``d omega / du = 4 pi``: cells of the square have equal solid angle."""
    return 4.0 * math.pi


def sphere_texel_row_t(j, n: int):
    """Image row ``j`` (0 = top) of an ``n``-row sphere map -> ``t`` of its centre."""
    return 1.0 - (j + 0.5) / n


def _disk_rect_area(x0, x1, y0, y1):
    """Exact area of ``[x0, x1] x [y0, y1]`` intersected with the unit disk (NumPy)."""
    def F(t):        # integral_0^t sqrt(1 - u^2) du, t in [0, 1]
        return 0.5 * (t * np.sqrt(np.maximum(1.0 - t * t, 0.0)) + np.arcsin(t))

    def G(x, y):     # signed area of disk  [0, x] x [0, y]
        sx, sy = np.sign(x), np.sign(y)
        x, y = np.minimum(np.abs(x), 1.0), np.minimum(np.abs(y), 1.0)
        xc = np.sqrt(np.maximum(1.0 - y * y, 0.0))   # where the circle crosses height y
        xm = np.minimum(x, xc)
        return sx * sy * (y * xm + (F(x) - F(xm)))
    return G(x1, y1) - G(x0, y1) - G(x1, y0) + G(x0, y0)


def sphere_texel_solid_angle(n: int) -> np.ndarray:
    """Exact solid angle (sr) of every sphere-map texel, ``(n, n)`` float64, 0 outside
    the disk: 16 times the texel's area inside the disk in ``(s, t)`` units (see
    :func:`sphere_map_jacobian`). Sums to 4 pi."""
    if n < 1:
        raise ValueError("sphere_texel_solid_angle: n must be positive")
    e = np.linspace(-1.0, 1.0, n + 1)          # disk coordinate 2s - 1 at texel edges
    # columns along x, rows along y; rows run downwards in the image, but the disk is
    # symmetric, so the row order does not matter
    x0, y0 = np.meshgrid(e[:-1], e[:-1], indexing="xy")
    x1, y1 = np.meshgrid(e[1:], e[1:], indexing="xy")
    area = _disk_rect_area(x0, x1, y0, y1)      # disk units: 4 per unit (s, t) area
    return np.maximum(area, 0.0) * 4.0


def sphere_texel_in_disk(i, j, n: int):
    """Whether texel column ``i``, row ``j`` overlaps the open unit disk (Dr.Jit)."""
    import drjit as dr
    mi = _mi()
    h = 1.0 / _as_float(n)
    xc = (2.0 * mi.Float(i) + 1.0) * h - 1.0
    yc = (2.0 * mi.Float(j) + 1.0) * h - 1.0
    dx = dr.maximum(dr.abs(xc) - h, 0.0)
    dy = dr.maximum(dr.abs(yc) - h, 0.0)
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    return inside & (dx * dx + dy * dy < 1.0)


def sphere_bilinear_taps(st, n: int):
    """Four bilinear taps ``[(index, weight)]`` at ``st`` in an ``n x n`` sphere map
    (``index = row * n + column``, row 0 = top = ``t = 1``). Texels that do not overlap
    the disk get weight 0 and the others are renormalized (inside the disk the texel
    containing ``st`` always overlaps it, so the normalizer is at least 1/4)."""
    import drjit as dr
    mi = _mi()
    x = st.x * _as_float(n) - 0.5
    y = (1.0 - st.y) * _as_float(n) - 0.5
    x0f, y0f = dr.floor(x), dr.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = mi.Int32(x0f), mi.Int32(y0f)
    raw = []
    for cy, wy in ((0, 1.0 - fy), (1, fy)):
        for cx, wx in ((0, 1.0 - fx), (1, fx)):
            ix, iy = x0 + cx, y0 + cy
            ok = sphere_texel_in_disk(ix, iy, n)
            idx = mi.UInt32(dr.clip(iy, 0, n - 1) * n + dr.clip(ix, 0, n - 1))
            raw.append((idx, dr.select(ok, wx * wy, 0.0)))
    total = raw[0][1] + raw[1][1] + raw[2][1] + raw[3][1]
    inv = dr.select(total > 0, 1.0 / dr.maximum(total, 1e-30), 0.0)
    return [(idx, w * inv) for idx, w in raw]


# ---------------------------------------------------------------------------
# Angular map (Debevec's light probe; see mirrorenv.forms.angular for the law)
# ---------------------------------------------------------------------------

def angular_st(a):
    """Unit direction in the map frame -> ``(u, v)`` (Debevec's formula above). The
    singular rim direction ``-z`` goes to the rim point ``(1, 1/2)``."""
    import drjit as dr
    mi = _mi()
    q = dr.sqrt(a.x * a.x + a.y * a.y)
    rho = dr.atan2(q, a.z) * dr.inv_pi              # = acos(a.z)/pi, robust near the axis
    inv = dr.select(q > 1e-12, 0.5 * rho / dr.maximum(q, 1e-30), 0.0)
    rim = (q <= 1e-12) & (a.z < 0)
    return mi.Point2f(dr.select(rim, 1.0, 0.5 + a.x * inv), dr.select(rim, 0.5, 0.5 + a.y * inv))


def angular_direction(st):
    """``(u, v)`` -> ``(a, valid)``: ``rho = |p|``, ``p = (2u - 1, 2v - 1)``,
    ``alpha = pi rho``, ``a = (sin(alpha) p/rho, cos(alpha))``; ``valid``: ``rho <= 1``."""
    import drjit as dr
    mi = _mi()
    px, py = 2.0 * st.x - 1.0, 2.0 * st.y - 1.0
    rho = dr.sqrt(px * px + py * py)
    s, c = dr.sincos(dr.pi * dr.minimum(rho, 1.0))
    k = dr.select(rho > 1e-12, s / dr.maximum(rho, 1e-30), dr.pi)
    return mi.Vector3f(k * px, k * py, c), rho <= 1.0


def angular_disk_jacobian(rho):
    """Solid angle per unit disk area, ``pi sin(pi rho) / rho`` (``pi^2`` at the centre)."""
    import drjit as dr
    return dr.select(rho > 1e-6, dr.pi * dr.sin(dr.pi * rho) / dr.maximum(rho, 1e-30), dr.pi * dr.pi)


# ---------------------------------------------------------------------------
# Cylinder (Blinn's cylindrical environment; central projection)
# ---------------------------------------------------------------------------

#: Half-height of the unit-radius cylinder the ``cylinder`` form stores: ``tan 60°``,
#: so the stored band spans elevations -60° .. +60° (86.6 % of the sphere's solid
#: angle); beyond it the top and bottom rows continue to the poles (the clamp rule).
CYLINDER_HEIGHT = math.sqrt(3.0)


def cylinder_uh(d_local):
    """Unit direction (local frame) -> ``(u, height)``: ``u`` the azimuth around the
    +Y axis as ``envmap``'s (``atan2(d.x, -d.z)/(2 pi)`` wrapped, 0.5 = +Z), ``height``
    where the ray from the centre meets the unit cylinder, ``tan(elevation)``, clamped
    to ``[-CYLINDER_HEIGHT, CYLINDER_HEIGHT]`` (directions above the top read the top
    row, below the bottom the bottom row)."""
    import drjit as dr
    mi = _mi()
    u = dr.atan2(d_local.x, -d_local.z) * dr.inv_two_pi
    rho = dr.sqrt(dr.square(d_local.x) + dr.square(d_local.z))
    e = dr.clip(dr.atan2(d_local.y, rho), -math.pi / 3, math.pi / 3)
    return mi.Point2f(u - dr.floor(u), dr.tan(e))


def cylinder_direction(uh):
    """``(u, height)`` -> unit direction (inverse of :func:`cylinder_uh` on the
    stored band): ``(sin phi, height, -cos phi) / sqrt(1 + height^2)``."""
    import drjit as dr
    mi = _mi()
    s, c = dr.sincos(2.0 * dr.pi * uh.x)
    k = dr.rsqrt(1.0 + dr.square(uh.y))
    return mi.Vector3f(s * k, uh.y * k, -c * k)


def cylinder_jacobian(uh):
    """Solid angle per unit ``(u, height)`` area on the band: ``sin(e) = h /
    sqrt(1 + h^2)`` and ``d omega = d phi d(sin e)``, so
    ``d omega / (du dh) = 2 pi (1 + h^2)^(-3/2)``."""
    import drjit as dr
    q = 1.0 + dr.square(uh.y)
    return 2.0 * dr.pi / (q * dr.sqrt(q))


def cylinder_row_sin(height: int) -> tuple:
    """``sin(elevation)`` at the lower and upper edge of every row's band, ``(H,)``
    each, float64 (row 0 at the top): rows are texel-centred on the cylinder, the top
    row's band reaching the north pole and the bottom row's the south pole."""
    edges = CYLINDER_HEIGHT * (1.0 - 2.0 * np.arange(height + 1) / height)     # top .. bottom
    sin_e = edges / np.sqrt(1.0 + edges * edges)
    sin_e[0], sin_e[-1] = 1.0, -1.0
    return sin_e[1:], sin_e[:-1]


def cylinder_texel_solid_angle(height: int, width: int) -> np.ndarray:
    """Solid angle (sr) of every ``cylinder`` texel, ``(height, width)``:
    ``(2 pi / W)(sin e_top - sin e_bottom)`` of its row's band (caps included). Sums to
    4 pi."""
    lo, hi = cylinder_row_sin(height)
    return np.repeat(((2 * np.pi / width) * (hi - lo))[:, None], width, axis=1)


def cylinder_bilinear_taps(uh, width, height):
    """Four bilinear taps ``[(index, weight)]`` at ``(u, height)``: columns
    texel-centred and periodic (``u = (x + 1/2)/W``), rows texel-centred on the
    cylinder (row ``y`` at ``height = CYLINDER_HEIGHT (1 - 2 (y + 1/2)/H)``), clamped
    at the first and last row. ``width``/``height``: ints or ``mi.Int32`` per lane."""
    import drjit as dr
    mi = _mi()
    x = uh.x * _as_float(width) - 0.5
    y = (CYLINDER_HEIGHT - uh.y) / (2.0 * CYLINDER_HEIGHT) * _as_float(height) - 0.5
    x0f, y0f = dr.floor(x), dr.floor(y)
    fx, fy = x - x0f, y - y0f
    x0, y0 = mi.Int32(x0f), mi.Int32(y0f)
    # (a lane-varying width is 0 on the lanes a masked gather skipped: a remainder by 0
    # is SIGFPE on the LLVM backend, so those lanes divide by 1; live lanes unchanged)
    wr = width if isinstance(width, int) else dr.maximum(width, 1)
    xs = [(x0 % wr + wr) % wr, ((x0 + 1) % wr + wr) % wr]
    ys = [dr.clip(y0, 0, height - 1), dr.clip(y0 + 1, 0, height - 1)]
    taps = []
    for a, wy in ((0, 1.0 - fy), (1, fy)):
        for b, wx in ((0, 1.0 - fx), (1, fx)):
            taps.append((mi.UInt32(ys[a] * width + xs[b]), wx * wy))
    return taps


# ---------------------------------------------------------------------------
# Gathering
# ---------------------------------------------------------------------------

def gather_taps(dtype, source, taps, active=True):
    """``sum_k w_k * dr.gather(dtype, source, index_k)`` over bilinear ``taps``.

    ``source``: a flat Dr.Jit array of texels (e.g. ``tensor.array``) holding
    ``dtype`` elements (``mi.Color3f``: 3 floats per texel, ``mi.Float``: 1).
    Differentiable with respect to ``source``."""
    import drjit as dr
    out = dr.zeros(dtype)
    for idx, w in taps:
        out += w * dr.gather(dtype, source, idx, active & (w > 0))
    return out
