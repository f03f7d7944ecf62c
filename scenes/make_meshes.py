"""Generate the meshes the scenes use, into scenes/meshes/ (committed; rerun after a
change to mirrorenv.teapot or mirrorenv.shapes):

    .venv/bin/python scenes/make_meshes.py

- ``teapot.ply``: the Newell teapot, 32 Bezier patches at 12 x 12 cells each, Y-up,
  bottom on y = 0, about 6.5 x 3.15 x 4 units (mirrorenv.teapot).
- ``tumbler.ply``: a thick-walled drinking glass (closed solid: outer wall, rounded
  rim, inner wall, thick base), radius 1, height 2.2.
- ``water.ply``: the water in the tumbler, a closed cylinder that fills the cavity to
  65 % of its height, inset by a hair so that its surface and the glass's do not
  coincide (two separate air interfaces instead of one glass-water interface).
- ``wineglass.ply``: a wine glass (bowl, stem, foot) as one closed solid, height 3.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mirrorenv import shapes, teapot  # noqa: E402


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


def build() -> dict:
    """The meshes by file name (tests/test_scenes.py checks the committed files)."""
    return {
        "teapot.ply": teapot.tessellate(12),
        "tumbler.ply": shapes.revolve(tumbler_profile(), segments=64),
        "water.ply": shapes.revolve(water_profile(), segments=64),
        "wineglass.ply": shapes.revolve(wineglass_profile(), segments=64),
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
