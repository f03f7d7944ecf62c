"""The data and scenes bundled with mirrorenv, by name, from any folder.

>>> import mirrorenv.data
>>> mirrorenv.data.hdri("courtyard")          # Path of mirrorenv/data/hdri/courtyard.exr
>>> mirrorenv.data.scene("teapot")            # Path of the bundled scenes/teapot.xml
>>> mirrorenv.data.hdris(), mirrorenv.data.scenes()

Bundled files are installed with the package (wheel too): the HDRIs under
``mirrorenv/data/hdri/``, the scenes (with their meshes and environment maps) from the
repository's top-level ``scenes/`` as the subpackage ``mirrorenv.scenes``.

**How scene files find the bundled HDRIs.** :func:`add_search_paths` (called whenever
mirrorenv registers its plugins, e.g. on ``import mirrorenv``) appends the folders
``mirrorenv/data`` and the bundled scenes' folder to Mitsuba's file resolver
(``mi.file_resolver()``), the list of folders that stock plugins (``envmap``, ``ply``,
...) and mirrorenv's emitters search for a relative file name. So
``<string name="filename" value="hdri/courtyard.exr"/>`` loads the bundled HDRI (and
``meshes/teapot.ply``, ``envmaps/courtyard_cross.exr`` the bundled scenes' files) from a
scene in any folder, with stock ``envmap`` or mirrorenv's
emitters, through :func:`mirrorenv.load_scene` and through ``mi.load_file`` after
``import mirrorenv``. The resolver searches the scene file's own folder and the
working directory first, so a user's ``hdri/courtyard.exr`` beside the scene wins.
Mitsuba's own ``mitsuba`` executable does not import mirrorenv: give it the folder with
``-a "$(mirrorenv data --folder)"`` (or use ``mirrorenv mitsuba``).
"""

from __future__ import annotations

from .bundled import (DATA_DIR, HDRI_DIR, LICENCES, add_search_paths, find_image, find_scene,
                      hdri, hdris, listing, scene, scenes, scenes_dir, search_paths)

__all__ = ["DATA_DIR", "HDRI_DIR", "LICENCES", "add_search_paths", "find_image", "find_scene",
           "hdri", "hdris", "listing", "scene", "scenes", "scenes_dir", "search_paths"]
