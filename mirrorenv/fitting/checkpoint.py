"""Resumable checkpoints (``.npz``, written atomically): the options, the iteration,
the coarse-to-fine level, every fitted parameter and Adam's moments and step counts
(the fitting's own :class:`~mirrorenv.fitting.optimize.Adam`, so nothing depends on a
Dr.Jit optimizer's private fields), the sums of the averaged iterates, the histories, the footprints and the implied
map (the sun component's source)."""

from __future__ import annotations

import json
from pathlib import Path
import math

import numpy as np

from ..io.images import atomic_output
from ..runtime.errors import MirrorenvError, one_line
from .optimize import FitState, report_validation

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.

#: Checkpoint format version (bumped when the contents change; 6: the sun scales were
#: fitted with the sun read at its texel, transport.nearest_tap).
CHECKPOINT_VERSION = 6
#: Options that define the problem: a checkpoint resumes only the same problem.
IDENTITY = ("form", "resolution", "fit_ior", "fit_exposure", "white_balance",
            "coarse_to_fine", "loss", "tonemap", "init_iterations", "average")


def _identity(problem) -> str:
    d = problem.config.to_dict()
    ident = {k: d[k] for k in IDENTITY}
    ident["fit_ior"] = d["fit_ior"] is not None
    ident["views"] = len(problem.views)
    return json.dumps(ident, sort_keys=True)


def save_checkpoint(path, problem, state) -> Path:
    path = Path(path)
    arrays = {
        "version": np.int64(CHECKPOINT_VERSION),
        "identity": np.array(_identity(problem)),
        "config": np.array(json.dumps(problem.config.to_dict(), sort_keys=True, default=str)),
        "iteration": np.int64(state.iteration),
        "level": np.int64(state.level),
        "losses": np.asarray(state.losses, np.float64),
        "total_losses": np.asarray(state.totals, np.float64),
        "eta_history": np.asarray(state.eta_history, np.float64),
        "footprint": np.asarray(problem.footprint_views, np.float32),
        "implied": np.asarray(problem.implied, np.float32),
        "eta_step": np.float64(np.nan if state.eta_step is None else state.eta_step),
        "validation": np.array(json.dumps(state.validation)),
    }
    for k, v in state.params.items():
        arrays[f"param_{k}"] = np.array(v, np.float32)
    arrays["average_count"] = np.int64(state.average_count)
    for k, v in state.average.items():
        arrays[f"average_{k}"] = np.array(v, np.float32)
    arrays.update(state.adam.state_arrays())
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return path


def load_checkpoint(path, problem):
    """``(FitState, footprints, implied map)`` from a checkpoint written for the same problem
    (:data:`IDENTITY` options and view count); mismatches are errors."""
    import mitsuba as mi
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            ck = {k: f[k] for k in f.files}
    except Exception as e:
        raise MirrorenvError(f"checkpoint '{path}': unreadable ({one_line(e)})") from None
    if int(ck.get("version", -1)) != CHECKPOINT_VERSION:
        raise MirrorenvError(f"checkpoint '{path}': not a mirrorenv fit checkpoint of version "
                             f"{CHECKPOINT_VERSION} (version {ck.get('version')})")
    want, have = _identity(problem), str(ck["identity"])
    if have != want:
        raise MirrorenvError(f"checkpoint '{path}': written for {have}, not {want}")
    params = {k[len("param_"):]: mi.Float(np.asarray(v, np.float32))
              for k, v in ck.items() if k.startswith("param_")}
    level = int(ck["level"])
    n = int(np.prod(problem.level_forms[level].grid)) * 3
    if "latent" not in params or len(params["latent"]) != n:
        raise MirrorenvError(f"checkpoint '{path}': latent of {len(params.get('latent', []))} "
                             f"values, expected {n}")
    st = FitState(params, level=level, iteration=int(ck["iteration"]))
    st.adam.load_arrays(ck)
    st.average_count = int(ck["average_count"])
    st.average = {k[len("average_"):]: mi.Float(np.asarray(v, np.float32))
                  for k, v in ck.items() if k.startswith("average_") and k != "average_count"}
    st.losses, st.totals = list(ck["losses"]), list(ck["total_losses"])
    st.eta_history = list(ck["eta_history"])
    st.validation = json.loads(str(ck["validation"]))
    st.eta_step = None if np.isnan(ck["eta_step"]) else float(ck["eta_step"])
    if "eta" in params:
        st.eta = 1.0 + math.exp(float(params["eta"][0]))
    return st, ck["footprint"], ck["implied"]


class Checkpointer:
    """Writes the checkpoint every ``every`` iterations, at the end, and when the fit is
    interrupted (the last completed iteration)."""

    def __init__(self, problem, path, every, verbose=False):
        self.problem, self.path, self.every, self.verbose = problem, path, every, verbose

    def after(self, it, state):
        if (it + 1) % self.every == 0 or it + 1 == self.problem.config.iterations:
            report_validation(self.problem.validate(state), self.verbose)
            self.save(state)

    def interrupted(self, state):
        self.save(state)

    def save(self, state):
        save_checkpoint(self.path, self.problem, state)
