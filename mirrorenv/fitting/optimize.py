"""The optimisation loop, Adam with explicit state, and the loop's callbacks
(progress bar, checkpoints, held-out validation, memory probe).

The loop is Mitsuba's tutorial loop (render, loss, backward, step) with the work in
:meth:`FitProblem.step <mirrorenv.fitting.problem.FitProblem.step>` and everything
else in callbacks, each with ``begin(state)``, ``before(it, state)``,
``after(it, state)``, ``interrupted(state)`` and ``end(state)`` (all optional).
"""

from __future__ import annotations

import math
import time

import numpy as np
from tqdm.auto import tqdm

# mitsuba and drjit are imported inside the functions that use them: they resolve
# to the variant set at call time.


def optimize(problem, state, callbacks=()):
    """Run ``problem`` from ``state`` (a :class:`FitState`) to its last iteration."""
    def call(name, *args):
        for cb in callbacks:
            getattr(cb, name, lambda *a: None)(*args)

    call("begin", state)
    try:
        for it in range(state.iteration, problem.config.iterations):
            call("before", it, state)
            t0 = time.perf_counter()
            data, total = problem.step(it, state)       # render, loss, backward, Adam
            state.record(data, total, time.perf_counter() - t0)
            call("after", it, state)
    except KeyboardInterrupt:
        call("interrupted", state)
        raise
    finally:
        call("end", state)
    return state


class Adam:
    """Adam (Kingma & Ba 2015; ``beta1 = 0.9``, ``beta2 = 0.999``, ``eps = 1e-8``, the
    update of ``mi.ad.Adam``) on named flat ``mi.Float`` parameters, its moments and
    step counts held here explicitly so that checkpoints save and restore exactly this
    state (no private fields of Dr.Jit's optimizer)."""

    def __init__(self, beta1=0.9, beta2=0.999, eps=1e-8):
        self.beta1, self.beta2, self.eps = beta1, beta2, eps
        self.t, self.m, self.v = {}, {}, {}

    def step(self, name, x, g, lr):
        """The updated ``x`` given its gradient ``g`` and learning rate ``lr``."""
        import drjit as dr
        t = self.t.get(name, 0) + 1
        m = self.beta1 * self.m.get(name, 0.0) + (1 - self.beta1) * g
        v = self.beta2 * self.v.get(name, 0.0) + (1 - self.beta2) * dr.square(g)
        lr_t = lr * math.sqrt(1 - self.beta2 ** t) / (1 - self.beta1 ** t)
        x = dr.detach(x) - lr_t * m / (dr.sqrt(v) + self.eps)
        dr.eval(x, m, v)
        self.t[name], self.m[name], self.v[name] = t, m, v
        return x

    def reset(self, name):
        for d in (self.t, self.m, self.v):
            d.pop(name, None)

    def state_arrays(self) -> dict:
        out = {}
        for name in self.t:
            out[f"adam_{name}_t"] = np.int64(self.t[name])
            out[f"adam_{name}_m"] = np.array(self.m[name], np.float32)
            out[f"adam_{name}_v"] = np.array(self.v[name], np.float32)
        return out

    def load_arrays(self, arrays: dict) -> None:
        import mitsuba as mi
        for k in arrays:
            if k.startswith("adam_") and k.endswith("_t"):
                name = k[len("adam_"):-2]
                self.t[name] = int(arrays[k])
                self.m[name] = mi.Float(np.asarray(arrays[f"adam_{name}_m"], np.float32))
                self.v[name] = mi.Float(np.asarray(arrays[f"adam_{name}_v"], np.float32))


class FitState:
    """Everything that changes during the fit: the parameters (flat ``mi.Float``:
    ``latent`` log texels at the current level, ``eta`` log(IOR - 1), ``exposure`` and
    ``white_balance`` log gains), the optimizer, the level, the histories."""

    def __init__(self, params: dict, level: int = 0, iteration: int = 0):
        self.params = params
        self.adam = Adam()
        self.level = level
        self.iteration = iteration
        self.losses, self.totals, self.eta_history, self.seconds = [], [], [], []
        self.validation = []          # (iteration, {"rel_rmse", "psnr"}) per checkpoint
        self.peak_bytes = None
        self.eta = None
        self.eta_step = None          # the IOR line search's step (problem.eta_search)
        self.average = {}             # sums of the averaged iterates (problem.accumulate)
        self.average_count = 0

    def result_params(self) -> dict:
        """The parameters the result is made of: the mean of the averaged iterates
        where there are any (the IOR always its last value), else the last iterate."""
        if not self.average_count:
            return self.params
        out = dict(self.params)
        out.update({k: v / self.average_count for k, v in self.average.items()})
        return out

    def record(self, data, total, seconds):
        self.losses.append(data)
        self.totals.append(total)
        self.seconds.append(seconds)
        if self.eta is not None:
            self.eta_history.append(self.eta)
        self.iteration += 1


# ------------------------------------------------------------------------------------
# Callbacks
# ------------------------------------------------------------------------------------

class ProgressBar:
    """A tqdm bar with the current loss."""

    def __init__(self, total, enabled=True):
        self.total, self.enabled = total, enabled

    def begin(self, state):
        self.bar = tqdm(total=self.total, initial=min(state.iteration, self.total), desc="fit",
                        unit="it", disable=not self.enabled, dynamic_ncols=True, leave=False)

    def after(self, it, state):
        self.bar.update(1)
        self.bar.set_postfix(loss=f"{state.losses[-1]:.3e}", refresh=False)

    def end(self, state):
        self.bar.close()


class Validation:
    """Held-out views' re-render error every ``every`` iterations (without a
    checkpoint; with one, :class:`~mirrorenv.fitting.checkpoint.Checkpointer` validates before it saves)."""

    def __init__(self, problem, every, verbose=False):
        self.problem, self.every, self.verbose = problem, every, verbose

    def after(self, it, state):
        if (it + 1) % self.every == 0:
            report_validation(self.problem.validate(state), self.verbose)


def report_validation(row, verbose):
    """Print a held-out validation row (``problem.validate``'s) above the progress bar."""
    if row is not None and verbose:
        tqdm.write(f"iteration {row['iteration']}: held-out views rel rmse "
                   f"{row['rel_rmse']:.4f}, psnr {row['psnr']:.2f} dB")


class MemoryProbe:
    """Dr.Jit's peak memory during one iteration (the second of the run: the first
    compiles), the allocation cache flushed before it; ``malloc_watermark`` of the
    backend (host memory on LLVM, device memory on CUDA)."""

    def __init__(self, at):
        self.at = at

    def before(self, it, state):
        import drjit as dr
        if it == self.at:
            dr.sync_thread()
            dr.flush_malloc_cache()
            dr.detail.malloc_clear_statistics()

    def after(self, it, state):
        import drjit as dr
        import mitsuba as mi
        if it == self.at:
            dr.sync_thread()
            state.peak_bytes = int(dr.detail.malloc_watermark(dr.backend_v(mi.Float)))
