"""The NeRF / Blender-synthetic dataset layout (``format = "nerf"``).

One dataset per scene x environment x parameters (a folder ``OUTPUT/<group>/``)::

    transforms_train.json  transforms_test.json  transforms_val.json (= test)
    train/r_0.png ... test/r_0.png        (+ r_0_depth.exr, r_0_normal.exr, r_0_mask.png)
    environment.exr                       (a copy of the environment map the views used)

As in the Blender synthetic set (Mildenhall et al. 2020): ``camera_angle_x`` is the
horizontal field of view in radians; each frame has ``file_path`` *without* extension
(``"./train/r_0"``; the loaders append ``.png``) and ``transform_matrix``, the 4x4
camera-to-world in OpenGL's camera convention (camera looks down -Z, +Y up, +X right),
in the scene's own world frame (the project's scenes are Y-up; Blender's are Z-up).
Added, as nerfstudio names them: ``w``, ``h``, ``fl_x``, ``fl_y``, ``cx``, ``cy`` and, per
frame, ``depth_file_path`` (z-depth along the optical axis, EXR, scene units),
``normal_file_path`` (world-space unit normals, EXR) and ``mask_path`` (8-bit linear
coverage, PNG), with extensions; ``environment`` names the map with its ``to_world``
(Mitsuba's emitter frame) and ``scale``. With no view set marked ``split = "test"``,
every 8th view is held out as a test view (LLFF's convention); ``transforms_val.json``
repeats the test views for loaders that evaluate on a validation split.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

from ..io.images import atomic_output, write_json


def write_transforms(job, entries: dict) -> list[Path]:
    """Write ``transforms_{train,test}.json`` for every group whose tasks are all done
    (atomically; rewritten on a re-run). Returns the files written."""
    written = []
    by_group: dict = {}
    for t in job.tasks:
        by_group.setdefault(t.group, []).append(t)
    for group, tasks in by_group.items():
        if any(t.id not in entries for t in tasks):
            continue
        info = job.groups[group]
        folder = job.output / group
        env = info["env"]
        env_rec = None
        if env is not None:
            src = Path(env["file"])
            dst = folder / f"environment{src.suffix.lower()}"
            with atomic_output(dst) as tmp:
                shutil.copyfile(src, tmp)
            env_rec = {"file_path": dst.name, "source": src.name, "to_world": env["to_world"],
                       "scale": env["scale"]}
        for split in ("train", "test"):
            frames = []
            first = None
            for t in tasks:
                if t.split != split:
                    continue
                e = entries[t.id]
                angle = info["sensors"][t.spec["sensor"]]
                first = first or (angle, e["width"], e["height"])
                frame = {"file_path": "./" + t.id.split("/", 1)[1], "rotation": 0.0,
                         "transform_matrix": e["transform_matrix"]}
                if angle != first[0]:
                    frame["camera_angle_x"] = angle
                for key, name in (("depth", "depth_file_path"), ("normal", "normal_file_path"),
                                  ("mask", "mask_path")):
                    if key in e["outputs"]:
                        frame[name] = "./" + str(Path(e["outputs"][key]["path"]).relative_to(group))
                frames.append(frame)
            if first is None:
                t0 = tasks[0]
                first = (info["sensors"][t0.spec["sensor"]], entries[t0.id]["width"],
                         entries[t0.id]["height"])
            angle, w, h = first
            fl = 0.5 * w / math.tan(0.5 * angle)
            data = {"camera_angle_x": angle, "w": w, "h": h, "fl_x": fl, "fl_y": fl,
                    "cx": 0.5 * w, "cy": 0.5 * h, "environment": env_rec, "frames": frames}
            # The Blender set also has a validation split, which loaders such as
            # nerfstudio's read for evaluation: it holds the test views.
            for name in (("test", "val") if split == "test" else (split,)):
                path = folder / f"transforms_{name}.json"
                write_json(path, data)
                written.append(path)
    return written
