"""``mirrorenv data``: list the bundled HDRIs and scenes, with their licences.

``mirrorenv data`` prints one line per item (kind, name, what it is) and the licences;
``mirrorenv data NAME`` prints the path of the bundled HDRI or scene ``NAME`` (for the
shell: ``mirrorenv convert "$(mirrorenv data courtyard)" ...``); ``mirrorenv data
--folder`` prints every folder that scene files' bundled names (``hdri/NAME.exr``,
``meshes/teapot.ply``, ``envmaps/...``) resolve against, joined by ``;`` as Mitsuba's
own executable takes them: ``mitsuba -a "$(mirrorenv data --folder)" scene.xml``. Scenes render by name:
``mirrorenv render teapot -o teapot.png``.
"""

from __future__ import annotations

from .. import data
from ..runtime.errors import MirrorenvError

NAME = "data"
ORDER = 80
HELP = "list the bundled HDRIs and scenes with their licences; NAME prints its path"


def add_arguments(p) -> None:
    p.add_argument("name", nargs="?", default=None,
                   help="print the path of this bundled HDRI or scene instead of the list")
    p.add_argument("--folder", action="store_true",
                   help="print the folders added to Mitsuba's file resolver, joined by ';' "
                        "as `mitsuba -a` takes them")


def run(args) -> int:
    if args.folder:
        if args.name is not None:
            raise MirrorenvError("--folder: takes no NAME")
        print(";".join(str(p) for p in data.search_paths()))
        return 0
    if args.name is not None:
        found = []
        for kind, fn in (("hdri", data.hdri), ("scene", data.scene)):
            try:
                found.append(fn(args.name))
            except MirrorenvError:
                pass
        if not found:
            raise MirrorenvError(f"'{args.name}': no bundled HDRI or scene of that name "
                                 f"(HDRIs: {', '.join(data.hdris())}; scenes: "
                                 f"{', '.join(data.scenes())})")
        if len(found) > 1:
            raise MirrorenvError(f"'{args.name}': both an HDRI and a scene; add the "
                                 f"extension (.exr or .xml)")
        print(found[0])
        return 0
    items = data.listing()
    width = max(len(i["name"]) for i in items)
    for kind in ("hdri", "scene", "teapot"):
        rows = [i for i in items if i["kind"] == kind]
        title = {"hdri": "HDRIs (mirrorenv.data.hdri(NAME); in scenes: hdri/NAME.exr)",
                 "scene": "scenes (mirrorenv render NAME; mirrorenv.data.scene(NAME))",
                 "teapot": "other data"}[kind]
        print(f"{title}\n  licence: {data.LICENCES[kind]}")
        for i in rows:
            print(f"  {i['name']:<{width}}  {i['what']}")
    print(f"folder: {data.DATA_DIR}\nscenes: {data.scenes_dir()}")
    return 0
