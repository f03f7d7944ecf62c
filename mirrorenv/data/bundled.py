"""The implementation behind :mod:`mirrorenv.data` (the package re-exports its public
names): the bundled HDRIs and scenes by name, and the file resolver's search paths."""

from __future__ import annotations

import re
from pathlib import Path

from ..runtime.errors import MirrorenvError

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: The folder of the bundled data (``hdri/``, ``teapot/``).
DATA_DIR = Path(__file__).resolve().parent
HDRI_DIR = DATA_DIR / "hdri"

#: Licence of each kind of bundled file, as ``mirrorenv data`` lists it.
LICENCES = {
    "hdri": "CC0 (Greg Zaal, Poly Haven; mirrorenv/data/hdri/license.txt)",
    "scene": "BSD-3-Clause (mirrorenv); HDRIs and derived envmaps CC0 (Poly Haven)",
    "teapot": "public data set (Newell 1975), via three.js (MIT); mirrorenv/data/teapot/NOTE.md",
}


def scenes_dir() -> Path:
    """The folder of the bundled scenes (the repository's ``scenes/``, installed as
    the subpackage ``mirrorenv.scenes``)."""
    import mirrorenv.scenes    # package data, found at run time
    return Path(next(iter(mirrorenv.scenes.__path__))).resolve()


def hdris() -> list[str]:
    """Names of the bundled HDRIs (lat-long, 1024 x 512, CC0), e.g. ``"courtyard"``."""
    return sorted(p.stem for p in HDRI_DIR.glob("*.exr"))


def scenes() -> list[str]:
    """Names of the bundled scenes, e.g. ``"teapot"``."""
    return sorted(p.stem for p in scenes_dir().glob("*.xml"))


def _strip(name: str, ext: str) -> str:
    name = str(name)
    return name[: -len(ext)] if name.lower().endswith(ext) else name


def hdri(name: str) -> Path:
    """Path of the bundled HDRI ``name`` (``"courtyard"`` or ``"courtyard.exr"``).
    Raises :class:`MirrorenvError` listing the names when there is none."""
    stem = _strip(name, ".exr")
    path = HDRI_DIR / f"{stem}.exr"
    if "/" in stem or "\\" in stem or not path.is_file():
        raise MirrorenvError(f"hdri '{name}': no bundled HDRI of that name "
                             f"(bundled: {', '.join(hdris())})")
    return path


def scene(name: str) -> Path:
    """Path of the bundled scene ``name`` (``"teapot"`` or ``"teapot.xml"``).
    Raises :class:`MirrorenvError` listing the names when there is none."""
    stem = _strip(name, ".xml")
    path = scenes_dir() / f"{stem}.xml"
    if "/" in stem or "\\" in stem or not path.is_file():
        raise MirrorenvError(f"scene '{name}': no bundled scene of that name "
                             f"(bundled: {', '.join(scenes())})")
    return path


def find_scene(arg) -> Path:
    """What a user's scene argument names: an existing file as given, else a bundled
    scene of that name (``teapot``, ``teapot.xml``). Raises :class:`MirrorenvError`
    ("file not found", with the bundled names) when it is neither."""
    path = Path(arg)
    if path.is_file() or path.is_dir():
        return path
    if path.name == str(arg):            # a bare name: no folder part
        try:
            return scene(str(arg))
        except MirrorenvError:
            pass
    raise MirrorenvError(f"scene '{arg}': file not found (bundled scenes, by name: "
                         f"{', '.join(scenes())})")


def find_image(arg) -> Path:
    """An image argument: an existing file as given, else a bundled HDRI of that name
    (``courtyard``). Returns ``arg`` unchanged when it is neither, so that the reader
    reports the missing file."""
    path = Path(arg)
    if path.exists() or path.name != str(arg):
        return path
    try:
        return hdri(str(arg))
    except MirrorenvError:
        return path


def search_paths() -> list[Path]:
    """The folders :func:`add_search_paths` gives Mitsuba's file resolver: the data
    (``hdri/NAME.exr``) and the bundled scenes' (``meshes/...``, ``envmaps/...``)."""
    return [DATA_DIR, scenes_dir()]


def add_search_paths() -> None:
    """Append :func:`search_paths` to Mitsuba's file resolver (idempotent); needs an
    active variant. See the module docstring."""
    import mitsuba as mi
    fr = mi.file_resolver()
    have = {str(fr[i]) for i in range(len(fr))}
    for p in search_paths():
        if str(p) not in have:
            fr.append(str(p))


def listing() -> list[dict]:
    """Every bundled item as ``{"kind", "name", "path", "licence", "what"}``."""
    out = []
    # license.txt lists the Poly Haven original of each HDRI: "- City: https://...".
    sources = dict(re.findall(r"^- (\w+): .*?(https://\S+)", (HDRI_DIR / "license.txt").read_text(), re.M))
    for name in hdris():
        src = sources.get(name.capitalize(), "")
        out.append(dict(kind="hdri", name=name, path=hdri(name), licence=LICENCES["hdri"],
                        what=f"lat-long HDRI, 1024 x 512 ({src})" if src else "lat-long HDRI"))
    for name in scenes():
        path = scene(name)
        m = re.search(r"<!--(.*?)-->", path.read_text(), re.S)
        first = " ".join(m.group(1).split()) if m else ""
        what = re.split(r"(?<=\.)\s", first, maxsplit=1)[0] if first else ""
        what = what if len(what) <= 90 else what[:87] + "..."
        out.append(dict(kind="scene", name=name, path=path, licence=LICENCES["scene"],
                        what=what))
    out.append(dict(kind="teapot", name="newell_teapot", path=DATA_DIR / "teapot" / "newell_teapot.json",
                    licence=LICENCES["teapot"], what="32 bicubic Bezier patches"))
    return out
