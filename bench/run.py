"""Run every benchmark under bench/ (``bench_*.py``), each in its own process.

    .venv/bin/python bench/run.py [--quick | --smoke] [NAME ...]

Each benchmark prints ``name: ours X, baseline Y, ratio Z`` lines, the baseline measured
in the same run (stock Mitsuba, raw ray casting), so that figures are comparable across
machines. ``--quick`` runs tiny sizes; ``--smoke`` (what ``tests/test_bench.py`` runs)
tiny sizes up to each benchmark's first ratio (``bench/common.py``'s ``SMOKE``): a
smoke test of the benchmarks themselves, not a measurement.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    smoke = "--smoke" in argv
    quick = "--quick" in argv or smoke
    env = {**os.environ, "MIRRORENV_BENCH_SMOKE": "1"} if smoke else None
    names = [a for a in argv if not a.startswith("-")]
    scripts = sorted(HERE.glob("bench_*.py"))
    if names:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in names or s.stem in names]
    failed = []
    for script in scripts:
        print(f"== {script.stem}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, str(script)] + (["--quick"] if quick else []),
                             env=env)
        print(f"== {script.stem}: {'ok' if rc == 0 else f'FAILED ({rc})'} in {time.perf_counter() - t0:.1f} s\n",
              flush=True)
        if rc:
            failed.append(script.stem)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
