"""Generate the environment maps the scenes use, into scenes/envmaps/ (committed):

    .venv/bin/python scenes/make_envmaps.py

- ``courtyard_cross.exr``: Poly Haven "courtyard" (CC0, mirrorenv/data/hdri/) converted
  from lat-long to a cube map of six 96 x 96 faces, horizontal cross (4:3), by
  :func:`mirrorenv.convert.convert` (the code behind ``mirrorenv convert``), for
  scenes/cubemap.xml.
- ``city_sphere.exr``: the sphere map *captured* from a rendered photograph of a mirror
  ball: scenes/capture_ball.xml rendered at 320 x 320 (the ball's radius is 0.4 of the
  image, 128 pixels, centred), then :func:`mirrorenv.capture.capture` (the code behind
  ``mirrorenv capture``) with the known centre and radius (the ball's rim reflects what
  lies behind it, the same as the background around it, so its outline cannot be
  detected in this image), resampled to 256 x 256, for scenes/capture_relight.xml.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import mirrorenv  # noqa: E402
from mirrorenv.capture import capture  # noqa: E402
from mirrorenv.convert import convert  # noqa: E402
from mirrorenv.cubeio import write_cube  # noqa: E402

HDRI = HERE.parent / "mirrorenv" / "data" / "hdri"
CUBE_FACE = 96
BALL_RES, BALL_SPP, SPHERE_SIZE = 320, 64, 256


def main() -> None:
    out = HERE / "envmaps"
    out.mkdir(exist_ok=True)
    latlong = mirrorenv.read_image(HDRI / "courtyard.exr")
    cube = convert(latlong, "latlong", "cube", size=CUBE_FACE)
    write_cube(str(out / "courtyard_cross.exr"), cube, layout="cross_h")
    print(f"envmaps/courtyard_cross.exr: cube map, faces {CUBE_FACE} x {CUBE_FACE}")

    photo = mirrorenv.render(HERE / "capture_ball.xml", spp=BALL_SPP,
                             defines={"res": BALL_RES}, numpy=True)
    # capture_ball.xml: orthographic window [-1.25, 1.25]^2, ball radius 1.
    radius = BALL_RES / 2 / 1.25
    sphere, info = capture(photo, center=(BALL_RES / 2, BALL_RES / 2), radius=radius,
                           size=SPHERE_SIZE)
    mirrorenv.write_image(out / "city_sphere.exr", sphere)
    print(f"envmaps/city_sphere.exr: sphere map {SPHERE_SIZE} x {SPHERE_SIZE} from a "
          f"{BALL_RES} x {BALL_RES} photo (ball radius {radius:g} px)")


if __name__ == "__main__":
    main()
