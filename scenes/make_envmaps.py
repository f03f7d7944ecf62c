"""Generate the environment maps the scenes use, into scenes/envmaps/ (committed), with
the ``mirrorenv`` command line:

    .venv/bin/python scenes/make_envmaps.py

- ``courtyard_cross.exr``: Poly Haven "courtyard" (CC0, mirrorenv/data/hdri/) converted
  from lat-long to a cube map of six 96 x 96 faces, horizontal cross (4:3), for
  scenes/cubemap.xml::

      mirrorenv convert mirrorenv/data/hdri/courtyard.exr --to cube --size 96 \\
          -o scenes/envmaps/courtyard_cross.exr

- ``city_sphere.exr``: the sphere map *captured* from a rendered photograph of a mirror
  ball, for scenes/capture_relight.xml: scenes/capture_ball.xml rendered at 320 x 320
  (the ball's radius is 0.4 of the image, 128 pixels, centred), then cut out to
  256 x 256 with the known centre and radius (the ball's rim reflects what lies behind
  it, the same as the background around it, so its outline cannot be detected in this
  image)::

      mirrorenv render scenes/capture_ball.xml -o ball.exr -D res=320 --spp 64
      mirrorenv capture ball.exr --center 160,160 --radius 128 --size 256 \\
          -o scenes/envmaps/city_sphere.exr
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
BALL_RES, BALL_SPP, SPHERE_SIZE, CUBE_FACE = 320, 64, 256, 96


def mirrorenv(*args) -> None:
    cmd = [sys.executable, "-m", "mirrorenv", *map(str, args)]
    print("$ mirrorenv " + " ".join(map(str, args)))
    subprocess.run(cmd, cwd=REPO, check=True)


def main() -> None:
    out = HERE / "envmaps"
    out.mkdir(exist_ok=True)
    mirrorenv("convert", "mirrorenv/data/hdri/courtyard.exr", "--to", "cube", "--size", CUBE_FACE,
              "-o", out / "courtyard_cross.exr")
    # capture_ball.xml: orthographic window [-1.25, 1.25]^2, ball radius 1.
    radius = BALL_RES / 2 / 1.25
    with tempfile.TemporaryDirectory() as tmp:
        photo = Path(tmp) / "ball.exr"
        mirrorenv("render", "scenes/capture_ball.xml", "-o", photo, "-D", f"res={BALL_RES}",
                  "--spp", BALL_SPP)
        mirrorenv("capture", photo, "--center", f"{BALL_RES / 2:g},{BALL_RES / 2:g}",
                  "--radius", f"{radius:g}", "--size", SPHERE_SIZE, "-o", out / "city_sphere.exr")


if __name__ == "__main__":
    main()
