"""The Utah teapot (Newell 1975) tessellated from its 32 bicubic Bezier patches.

The data, ``mirrorenv/data/teapot/newell_teapot.json``, lists 290 control points and
32 patches of 16 indices (a 4x4 control net ``C[i, j]``, row-major). A patch is

    P(u, v) = sum_i sum_j B_i(u) B_j(v) C[i, j],    B_k(t) = binom(3, k) t^k (1 - t)^(3 - k)

with ``u`` along the rows ``i`` and ``v`` along the columns ``j`` (Farin, *Curves and
Surfaces for CAGD*, ch. 14). Normals are analytic, ``dP/dv x dP/du`` normalized: in
this data set that order points out of the teapot on all 32 patches.

Degenerate patches: the four lid-knob patches collapse their ``u = 0`` edge to the top
point ``(0, 0, 3.15)`` and the four bottom patches theirs to the bottom centre
``(0, 0, 0)``. There ``dP/dv = 0`` and the cross product vanishes. Near such an edge,
at ``u = u0 + h``, ``dP/dv ~ h d2P/(du dv)``, so the normal's limit is
``sign(h) (d2P/(du dv) x dP/du)`` (the analogous rule serves an edge where ``dP/du``
vanishes). Where even that vanishes the normal of a sample nudged into the patch is
used. No NaN is ever produced.

Frames: the data is **Z-up**. By default the teapot is returned in Mitsuba's **Y-up**
world by the rotation ``(x, y, z) -> (x, z, -y)`` (a proper rotation by -90 degrees
about X): the spout points to +X, the handle to -X, the lid to +Y, the bottom rests on
``y = 0``. Blinn's renderings squashed the height (see the data's description); pass
``vertical_scale=0.75`` for that look. Transformations are applied to the control
points (Bezier patches are affine invariant), so normals stay analytic.

Patches are not welded to each other (each has its own ``(n + 1)^2`` grid); shared
patch edges coincide because neighbouring patches share their boundary control points.
Zero-area triangles at collapsed edges are dropped.

>>> from mirrorenv import teapot
>>> mesh = teapot.tessellate(12)
>>> mesh.write_ply("teapot.ply")          # or mesh.to_mitsuba("teapot") -> mi.Mesh
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .shapes import TriangleMesh, _drop_degenerate

#: The Newell teapot data shipped with the package.
DATA_FILE = Path(__file__).resolve().parents[1] / "data" / "teapot" / "newell_teapot.json"

#: Z-up (data) to Y-up (Mitsuba world): (x, y, z) -> (x, z, -y), determinant +1.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0],
                         [0.0, 0.0, 1.0],
                         [0.0, -1.0, 0.0]])


def load_patches(path: str | Path | None = None) -> np.ndarray:
    """Control nets of the teapot's patches, ``(32, 4, 4, 3)`` float64, in the data's
    Z-up frame. ``path``: a JSON file with ``patches`` (lists of 16 indices) and
    ``vertices`` (lists of 3 coordinates); default :data:`DATA_FILE`."""
    path = Path(path) if path is not None else DATA_FILE
    data = json.loads(path.read_text())
    idx = np.asarray(data["patches"], dtype=np.int64)
    pts = np.asarray(data["vertices"], dtype=np.float64)
    if idx.ndim != 2 or idx.shape[1] != 16 or pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"{path}: expected patches (P, 16) and vertices (N, 3), got "
                         f"{idx.shape} and {pts.shape}")
    if idx.min() < 0 or idx.max() >= len(pts):
        raise ValueError(f"{path}: patch index out of range [0, {len(pts)})")
    return pts[idx].reshape(-1, 4, 4, 3)


def bernstein3(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Bernstein basis and its derivative at ``t`` (any shape): two arrays of
    shape ``t.shape + (4,)``."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    s = 1.0 - t
    b = np.concatenate([s ** 3, 3 * t * s ** 2, 3 * t ** 2 * s, t ** 3], axis=-1)
    db = np.concatenate([-3 * s ** 2, 3 * s ** 2 - 6 * t * s, 6 * t * s - 3 * t ** 2,
                         3 * t ** 2], axis=-1)
    return b, db


def eval_patch(ctrl: np.ndarray, u: np.ndarray, v: np.ndarray):
    """Evaluate a bicubic Bezier patch.

    ``ctrl``: (4, 4, 3) control net ``C[i, j]``; ``u``, ``v``: parameter arrays of one
    shape ``S`` in [0, 1]. Returns ``(P, dPdu, dPdv, d2Pdudv)``, each ``S + (3,)``.
    """
    bu, dbu = bernstein3(u)
    bv, dbv = bernstein3(v)
    P = np.einsum("...i,...j,ijk->...k", bu, bv, ctrl)
    Pu = np.einsum("...i,...j,ijk->...k", dbu, bv, ctrl)
    Pv = np.einsum("...i,...j,ijk->...k", bu, dbv, ctrl)
    Puv = np.einsum("...i,...j,ijk->...k", dbu, dbv, ctrl)
    return P, Pu, Pv, Puv


def _normalize(n: np.ndarray) -> np.ndarray:
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def patch_normals(ctrl: np.ndarray, u: np.ndarray, v: np.ndarray,
                  rel_eps: float = 1e-9) -> np.ndarray:
    """Outward unit normals ``dP/dv x dP/du`` of a patch at ``(u, v)`` (shape ``S``),
    ``S + (3,)``, with the degenerate-edge rules of the module docstring.
    ``rel_eps``: a cross product shorter than ``rel_eps * extent^2`` counts as zero."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    _, Pu, Pv, Puv = eval_patch(ctrl, u, v)
    n = np.cross(Pv, Pu)
    extent2 = float(np.ptp(ctrl.reshape(-1, 3), axis=0).max()) ** 2
    tiny = rel_eps * extent2
    length = np.linalg.norm(n, axis=-1)
    bad = length <= tiny
    if np.any(bad):
        # Limit of the normal at a collapsed edge. dP/dv ~ h Puv at u = u0 + h with
        # h > 0 on the u = 0 edge (inside is u > 0) and h < 0 on the u = 1 edge.
        su = np.where(u < 0.5, 1.0, -1.0)[..., None]
        sv = np.where(v < 0.5, 1.0, -1.0)[..., None]
        pv_small = (np.linalg.norm(Pv, axis=-1) <= np.linalg.norm(Pu, axis=-1))[..., None]
        limit = np.where(pv_small, su * np.cross(Puv, Pu), sv * np.cross(Pv, Puv))
        n = np.where(bad[..., None], limit, n)
        length = np.linalg.norm(n, axis=-1)
        still = length <= tiny
        if np.any(still):
            # Last resort: the normal of a sample nudged towards the patch centre.
            du = np.where(u < 0.5, 1e-4, -1e-4)
            dv = np.where(v < 0.5, 1e-4, -1e-4)
            _, Pu2, Pv2, _ = eval_patch(ctrl, u + du, v + dv)
            n = np.where(still[..., None], np.cross(Pv2, Pu2), n)
    return _normalize(n)


def tessellate(n: int = 8, *, y_up: bool = True, vertical_scale: float = 1.0,
               path: str | Path | None = None) -> TriangleMesh:
    """Tessellate the teapot: every patch on an ``(n + 1) x (n + 1)`` grid of
    ``(u, v)``, two triangles per grid cell.

    ``n``: grid cells per patch side (>= 1). ``y_up``: rotate the Z-up data into
    Mitsuba's Y-up world (see the module docstring). ``vertical_scale``: factor on the
    data's height (z) before the rotation; 0.75 gives Blinn's squashed teapot.
    ``path``: teapot JSON (default :data:`DATA_FILE`).

    Returns a :class:`~mirrorenv.geometry.shapes.TriangleMesh` with ``32 (n + 1)^2`` vertices
    (unit analytic normals; ``texcoords`` are each patch's ``(u, v)``; vertex
    ``k (n + 1)^2 + i (n + 1) + j`` is patch ``k`` at ``(u, v) = (i/n, j/n)``) and
    counter-clockwise faces seen from outside. The model is about 6.5 units long (spout to
    handle) and 3.15 units high (times ``vertical_scale``).
    """
    if int(n) != n or n < 1:
        raise ValueError(f"n: must be a positive integer, got {n}")
    if not vertical_scale > 0:
        raise ValueError(f"vertical_scale: must be positive, got {vertical_scale}")
    n = int(n)
    ctrl = load_patches(path)
    ctrl = ctrl * np.array([1.0, 1.0, float(vertical_scale)])
    if y_up:
        ctrl = ctrl @ Z_UP_TO_Y_UP.T
    t = np.linspace(0.0, 1.0, n + 1)
    u, v = np.meshgrid(t, t, indexing="ij")          # u along rows i, v along columns j

    verts, norms, uvs, faces = [], [], [], []
    g = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b = g[:-1, :-1], g[1:, :-1]                    # (i, j), (i + 1, j)
    c, d = g[1:, 1:], g[:-1, 1:]                      # (i + 1, j + 1), (i, j + 1)
    # With outward normal dP/dv x dP/du, the cell (a, d, c, b) is counter-clockwise
    # seen from outside: d - a ~ dP/dv, b - a ~ dP/du.
    cell_tris = np.concatenate([np.stack([a, d, c], -1).reshape(-1, 3),
                                np.stack([a, c, b], -1).reshape(-1, 3)])
    for k, cp in enumerate(ctrl):
        P, _, _, _ = eval_patch(cp, u, v)
        verts.append(P.reshape(-1, 3))
        norms.append(patch_normals(cp, u, v).reshape(-1, 3))
        uvs.append(np.stack([u, v], -1).reshape(-1, 2))
        faces.append(cell_tris + k * (n + 1) ** 2)
    mesh = TriangleMesh(np.concatenate(verts), np.concatenate(norms),
                        np.concatenate(faces), np.concatenate(uvs))
    return _drop_degenerate(mesh)


def surface_area(vertical_scale: float = 1.0, order: int = 24,
                 path: str | Path | None = None) -> float:
    """The teapot's exact surface area (up to quadrature error) by Gauss-Legendre
    quadrature of ``|dP/du x dP/dv|`` over each patch with ``order^2`` nodes; the
    limit the tessellated area converges to (as ``O(1/n^2)``)."""
    ctrl = load_patches(path) * np.array([1.0, 1.0, float(vertical_scale)])
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    u, v = np.meshgrid(x, x, indexing="ij")
    ww = np.outer(w, w)
    total = 0.0
    for cp in ctrl:
        _, Pu, Pv, _ = eval_patch(cp, u, v)
        total += float((np.linalg.norm(np.cross(Pu, Pv), axis=-1) * ww).sum())
    return total
