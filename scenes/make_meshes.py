"""Generate the meshes the scenes use, into scenes/meshes/ (committed; rerun after a
change to mirrorenv.geometry.teapot or mirrorenv.geometry.shapes):

    .venv/bin/python scenes/make_meshes.py

- ``teapot.ply``: the Newell teapot, 32 Bezier patches at 12 x 12 cells each, Y-up,
  bottom on y = 0, about 6.5 x 3.15 x 4 units (mirrorenv.geometry.teapot).
- ``tumbler.ply``: a thick-walled drinking glass (closed solid: outer wall, rounded
  rim, inner wall, thick base), radius 1, height 2.2.
- ``water.ply``: the water in the tumbler, a closed cylinder that fills the cavity to
  65 % of its height, inset by a hair so that its surface and the glass's do not
  coincide (two separate air interfaces instead of one glass-water interface).
- ``wineglass.ply``: a wine glass (bowl, stem, foot) as one closed solid, height 3.
- ``prism.ply``: an equilateral triangular prism (edge 1, length 1.6, apex up, axis z),
  flat faces (face normals, vertices not shared between faces).
- ``diamond.ply``: a round brilliant cut, girdle radius 1 (table 56 % of the diameter,
  crown angle 34.5 deg, pavilion angle 40.75 deg, Tolkowsky's proportions), 57 flat
  facets (kites kept planar), table up.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mirrorenv.geometry import shapes, teapot  # noqa: E402


def arc(center, radius, a0, a1, k):
    """``k`` points on a circular arc in the (r, y) plane from angle ``a0`` to ``a1``
    (radians, measured from +r towards +y), end points included."""
    a = np.linspace(a0, a1, k)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], -1)


def crease(p):
    """Repeat a point: the profile gets a sharp edge there (see shapes.revolve)."""
    return np.array([p, p], dtype=float)


def tumbler_profile(R=1.0, H=2.2, wall=0.08, base=0.25, fillet=0.12):
    """Closed profile of a tumbler, walked with the glass material on the left: the
    bottom outwards, up the outer wall, over the rim, down the inner wall, across the
    inner floor to the axis."""
    ri = R - wall
    pts = [np.array([[0.0, 0.0]]),
           arc((R - fillet, fillet), fillet, -np.pi / 2, 0.0, 6),          # bottom edge
           np.array([[R, H - wall / 2]]),
           arc((R - wall / 2, H - wall / 2), wall / 2, 0.0, np.pi, 9),      # rounded rim
           arc((ri - fillet, base + fillet), fillet, 0.0, -np.pi / 2, 6),   # inner floor edge
           np.array([[0.0, base]])]
    return np.concatenate(pts)


def water_profile(R=1.0, H=2.2, wall=0.08, base=0.25, fillet=0.12, level=0.65, gap=2e-3):
    ri = R - wall - gap
    top = base + level * (H - base)
    return np.concatenate([np.array([[0.0, base + gap]]),
                           arc((ri - fillet + gap, base + fillet), fillet - gap, -np.pi / 2, 0.0, 6),
                           crease((ri, top)),
                           np.array([[0.0, top]])])


def wineglass_profile():
    """A wine glass, height 3: foot (radius 0.9), stem, bowl (radius 0.85) with an
    inner surface 0.04 thick; the cavity is open at the top."""
    foot = [np.array([[0.0, 0.0]]), arc((0.87, 0.03), 0.03, -np.pi / 2, np.pi / 2, 5),
            np.array([[0.12, 0.09]])]
    stem = [np.array([[0.06, 0.3], [0.05, 1.0]])]
    # Outer bowl: from the stem up to the rim, a curve r(y) = 0.85 sin(pi * s / ...).
    s = np.linspace(0.0, 1.0, 16)
    y_out = 1.1 + 1.9 * s
    r_out = 0.05 + 0.8 * np.sin(np.minimum(s / 0.55, 1.0) * np.pi / 2) ** 0.8 * (1 - 0.12 * s ** 2)
    outer = np.stack([r_out, y_out], -1)
    rim_r = outer[-1, 0]
    rim = arc((rim_r - 0.02, 3.0), 0.02, 0.0, np.pi, 5)
    inner = np.stack([np.maximum(r_out[::-1] - 0.04, 0.0), np.maximum(y_out[::-1], 1.3)], -1)
    inner = inner[inner[:, 0] > 0.02]
    tail = np.array([[0.0, 1.28]])
    return np.concatenate(foot + stem + [outer[1:], rim[1:], inner, tail])


def faceted(triangles) -> shapes.TriangleMesh:
    """A mesh of flat facets: ``triangles`` (F, 3, 3) corner positions, each oriented
    away from the solid's centre (the mean corner), vertices not shared, face normals."""
    tri = np.asarray(triangles, dtype=float)
    centre = tri.reshape(-1, 3).mean(axis=0)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = (n * (tri.mean(axis=1) - centre)).sum(axis=1) < 0
    tri[flip] = tri[flip][:, ::-1]
    n[flip] *= -1
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return shapes.TriangleMesh(vertices=tri.reshape(-1, 3), normals=np.repeat(n, 3, axis=0),
                               faces=np.arange(3 * len(tri)).reshape(-1, 3))


def prism(edge=1.0, length=1.6):
    """Equilateral prism, apex up (+y), axis along z, centred on the origin."""
    h = edge * np.sqrt(3) / 2
    a, b, c = [(-edge / 2, -h / 3), (edge / 2, -h / 3), (0.0, 2 * h / 3)]
    z0, z1 = -length / 2, length / 2
    P = lambda xy, z: (xy[0], xy[1], z)
    tris = [[P(a, z0), P(b, z0), P(c, z0)], [P(a, z1), P(b, z1), P(c, z1)]]
    for u, v in ((a, b), (b, c), (c, a)):
        tris += [[P(u, z0), P(v, z0), P(v, z1)], [P(u, z0), P(v, z1), P(u, z1)]]
    return faceted(tris)


def brilliant(table=0.56, crown_deg=34.5, pavilion_deg=40.75, girdle=0.015,
              star=0.5, lower_girdle=0.77):
    """Round brilliant, girdle radius 1, table up. ``table``: table radius over girdle
    radius; ``star``, ``lower_girdle``: how far (0 table/culet .. 1 girdle) the star and
    lower-girdle facets reach. Bezel and pavilion mains are kites, kept planar by placing
    the star (lower girdle) tips on the plane through the kite's two axis points."""
    k8 = 2 * np.pi / 8
    cyl = lambda r, ang, y: (r * np.cos(ang), y, r * np.sin(ang))
    y_t = girdle + (1 - table) * np.tan(np.radians(crown_deg))
    y_c = -girdle - np.tan(np.radians(pavilion_deg))
    T = [cyl(table, i * k8, y_t) for i in range(8)]
    G_up = [cyl(1.0, i * k8 / 2, girdle) for i in range(16)]
    G_lo = [cyl(1.0, i * k8 / 2, -girdle) for i in range(16)]
    C = (0.0, y_c, 0.0)
    # Star tips S_i at angle (i + 1/2) k8: their midpoint (radius r cos(k8/2)) lies on the
    # line from table corner to girdle in the kite's symmetry plane.
    r_s = table + star * (1 - table)
    y_s = y_t + (girdle - y_t) * (r_s * np.cos(k8 / 2) - table) / (1 - table)
    S = [cyl(r_s, (i + 0.5) * k8, y_s) for i in range(8)]
    r_l = lower_girdle
    y_l = y_c + (-girdle - y_c) * (r_l * np.cos(k8 / 2)) / 1.0
    L = [cyl(r_l, (i + 0.5) * k8, y_l) for i in range(8)]
    tris = [[T[0], T[i], T[i + 1]] for i in range(1, 7)]                       # table
    for i in range(8):
        j = (i + 1) % 8
        tris.append([T[i], T[j], S[i]])                                       # star
        tris += [[T[i], S[i - 1], G_up[2 * i]], [T[i], G_up[2 * i], S[i]]]     # bezel kite
        tris += [[S[i], G_up[2 * i], G_up[2 * i + 1]],                        # upper girdle
                 [S[i], G_up[2 * i + 1], G_up[(2 * i + 2) % 16]]]
        tris += [[C, L[i - 1], G_lo[2 * i]], [C, G_lo[2 * i], L[i]]]           # pavilion kite
        tris += [[L[i], G_lo[2 * i], G_lo[2 * i + 1]],                        # lower girdle
                 [L[i], G_lo[2 * i + 1], G_lo[(2 * i + 2) % 16]]]
    for i in range(16):                                                       # girdle band
        j = (i + 1) % 16
        tris += [[G_up[i], G_lo[i], G_lo[j]], [G_up[i], G_lo[j], G_up[j]]]
    return faceted(tris)


def build() -> dict:
    """The meshes by file name (tests/test_scenes.py checks the committed files)."""
    return {
        "teapot.ply": teapot.tessellate(12),
        "tumbler.ply": shapes.revolve(tumbler_profile(), segments=64),
        "water.ply": shapes.revolve(water_profile(), segments=64),
        "wineglass.ply": shapes.revolve(wineglass_profile(), segments=64),
        "prism.ply": prism(),
        "diamond.ply": brilliant(),
    }


def main() -> None:
    out = HERE / "meshes"
    out.mkdir(exist_ok=True)
    for name, mesh in build().items():
        path = mesh.write_ply(out / name)
        print(f"{path.relative_to(HERE.parent)}: {len(mesh.vertices)} vertices, "
              f"{len(mesh.faces)} faces, {path.stat().st_size / 1024:.0f} KiB")


if __name__ == "__main__":
    main()
