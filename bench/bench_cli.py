"""End-to-end `mirrorenv render` of the demo scene against `mi.render` alone.

Baseline: the time of the `mi.render` call on the same scene, same spp, measured inside
a process (scene already loaded). Ours: the whole CLI process (interpreter start,
imports, plugin registration, scene load, render, EXR write). Both cold (an empty Dr.Jit
kernel cache, so kernels are compiled) and warm (cache filled).

    .venv/bin/python bench/bench_cli.py [--quick]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from common import REPO, SMOKE, fresh_kernel_cache, report, run_timed

# Prints the seconds spent in mi.render alone (load excluded).
BASELINE = """
import sys, time, drjit as dr, mitsuba as mi
import mirrorenv  # only to select a usable LLVM; the render below is stock Mitsuba
scene = mi.load_file(sys.argv[1], res=sys.argv[2])
t0 = time.perf_counter(); img = mi.render(scene, spp=int(sys.argv[3])); dr.eval(img); dr.sync_thread()
print(time.perf_counter() - t0)
"""


def main() -> None:
    quick = "--quick" in sys.argv
    res, spp = ("64", 4) if quick else ("320", 32)
    scene = str(REPO / "scenes" / "demo.xml")
    out = str(Path(tempfile.gettempdir()) / "mirrorenv-bench-demo.exr")
    cli = [sys.executable, "-m", "mirrorenv", "render", scene, "-o", out, "-D", f"res={res}",
           "--spp", str(spp), "-q"]
    base = [sys.executable, "-c", BASELINE, scene, res, str(spp)]
    print(f"demo scene {res}x{res}, {spp} spp")
    with fresh_kernel_cache() as env:
        t_cli_cold, _ = run_timed(cli, env)
    with fresh_kernel_cache() as env:
        _, s = run_timed(base, env)
        t_base_cold = float(s.split()[-1])
        if SMOKE:                                 # the first ratio is the smoke run's end
            report("cli end-to-end vs mi.render, cold cache", t_cli_cold, t_base_cold)
        run_timed(cli, env)                       # fill the cache for the warm runs
        t_cli_warm = min(run_timed(cli, env)[0] for _ in range(3))
        t_base_warm = min(float(run_timed(base, env)[1].split()[-1]) for _ in range(3))
    report("cli end-to-end vs mi.render, cold cache", t_cli_cold, t_base_cold)
    report("cli end-to-end vs mi.render, warm cache", t_cli_warm, t_base_warm)


if __name__ == "__main__":
    main()
