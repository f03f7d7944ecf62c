"""Helpers shared by the benchmarks: timing, fresh kernel caches, reporting ratios."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


#: ``bench/run.py --smoke`` (the test suite's run): tiny sizes, and each benchmark ends
#: after its first reported ratio: enough to show that it runs and measures.
SMOKE = os.environ.get("MIRRORENV_BENCH_SMOKE") == "1"


def report(name: str, ours: float, baseline: float, unit: str = "s", target: str = "") -> None:
    """Print one benchmark line: ours, baseline and their ratio (ours / baseline). In a
    smoke run (:data:`SMOKE`) the benchmark stops here."""
    ratio = ours / baseline if baseline else float("inf")
    t = f"  (target {target})" if target else ""
    print(f"{name}: ours {ours:.4g} {unit}, baseline {baseline:.4g} {unit}, ratio {ratio:.3f}{t}", flush=True)
    if SMOKE:
        raise SystemExit(0)      # unwinds: clusters, GL contexts and temporaries are closed


#: ``--cpu``: time = CPU seconds of this process (all its threads), not wall seconds. On
#: a shared machine wall time swings with the others' load; CPU time counts the work
#: (what the ratios are about). Default: wall time.
CPU = "--cpu" in sys.argv
clock = time.process_time if CPU else time.perf_counter


def best_of_interleaved(fns, repeat: int = 7) -> list[float]:
    """Smallest :data:`clock` time of each function, calls interleaved (ours, baseline,
    ours, ...), so that load from other processes on a shared machine hits all alike."""
    times = [[] for _ in fns]
    for _ in range(repeat):
        for t, fn in zip(times, fns):
            t0 = clock()
            fn()
            t.append(clock() - t0)
    return [min(t) for t in times]


def best_of(fn, repeat: int = 3) -> float:
    """Smallest wall time of ``repeat`` calls of ``fn()`` (warm figures)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


@contextmanager
def fresh_kernel_cache():
    """A temporary, empty Dr.Jit kernel cache for processes started inside the block."""
    d = tempfile.mkdtemp(prefix="drjit-cache-")
    try:
        yield {**os.environ, "DRJIT_CACHE_DIR": d}
    finally:
        shutil.rmtree(d, ignore_errors=True)


def run_timed(args: list[str], env=None) -> tuple[float, str]:
    """Wall time of a subprocess (started from the repo root) and its stdout."""
    t0 = time.perf_counter()
    res = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if res.returncode:
        sys.exit(f"benchmark command failed: {' '.join(args)}\n{res.stderr}")
    return dt, res.stdout
