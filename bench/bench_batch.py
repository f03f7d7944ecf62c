"""``mirrorenv batch`` throughput: a 24-view job on a LocalCluster of 1 worker vs 2
workers, and the batch path against the same renders in one process.

Job: ``scenes/jobs/shiny_ball.xml`` (mirror ball, box filter, ``mirror`` integrator),
24 views on a Fibonacci sphere, 96 x 96 px at 32 spp (``--quick``: 6 views, 32 px, 4 spp).

- *2 workers vs 1 worker*: wall time of :func:`mirrorenv.batch.run` with 2 worker
  processes x 1 Dr.Jit thread against 1 worker x all cores (ratio < 1: two processes are
  faster; on a 2-core machine they overlap one task's Python, scene loading and kernel
  launches with the other's rendering).
- *batch vs one process*: :func:`mirrorenv.batch.run` (1 worker, all cores; cluster
  start-up, worker imports, scheduling and manifest included) against the same tasks
  rendered and written one after the other in this process by the same function
  (:func:`mirrorenv.batch.tasks.render_task`) with all cores.

Every timed run writes to a fresh folder (nothing is skipped as already done); the
kernel cache is warmed once first, so that no run pays for compilation.

    .venv/bin/python bench/bench_batch.py [--quick]
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from common import REPO, SMOKE, report


def main() -> None:
    quick = "--quick" in sys.argv
    n, res, spp = (2, 16, 1) if SMOKE else (6, 32, 4) if quick else (24, 96, 32)
    reps = 1 if SMOKE else 2
    import mirrorenv.batch as batch
    from mirrorenv.batch.tasks import render_task
    job = {"scenes": [str(REPO / "scenes" / "jobs" / "shiny_ball.xml")],
           "views": [{"sphere": n, "hemisphere": True, "seed": 1}],
           "defines": {"res": str(res)}, "spp": spp}
    cores = os.cpu_count() or 1
    print(f"{n} views, {res}x{res} px, {spp} spp, {cores} cores")
    tmp = Path(tempfile.mkdtemp(prefix="mirrorenv-bench-batch-"))
    try:
        plan = batch.plan(job, output=tmp / "inproc")
        render_task(plan.tasks[0].spec)           # warm the kernel cache

        task_seconds = {}

        def in_process() -> float:
            out = tmp / f"inproc{time.perf_counter_ns()}"
            p = batch.plan(job, output=out)
            t0 = time.perf_counter()
            per = 0.0
            for t in p.tasks:
                r = render_task(t.spec)
                assert r["status"] == "done", r
                per += r["seconds"]
            task_seconds["inproc"] = min(per, task_seconds.get("inproc", per))
            return time.perf_counter() - t0

        def batched(workers: int, threads: int) -> float:
            out = tmp / f"batch{time.perf_counter_ns()}"
            t0 = time.perf_counter()
            r = batch.run(job, output=out, workers=workers, threads=threads, progress=False)
            dt = time.perf_counter() - t0
            assert r.ok and r.rendered == n, r.failed
            if workers == 1:
                per = sum(e["seconds"] for e in json.loads(r.manifest.read_text())["tasks"])
                task_seconds["w1"] = min(per, task_seconds.get("w1", per))
            return dt

        t_one = min(in_process() for _ in range(reps))
        t_w1 = min(batched(1, cores) for _ in range(reps))
        t_w2 = min(batched(2, max(1, cores // 2)) for _ in range(reps))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report(f"batch {n} views: 2 workers x {max(1, cores // 2)} thread(s) vs 1 worker x {cores}",
           t_w2, t_w1)
    print(f"  throughput: 1 worker {n / t_w1:.2f} images/s, 2 workers {n / t_w2:.2f} images/s")
    report(f"batch {n} views on 1 worker (cluster start included) vs the same renders in one process",
           t_w1, t_one)
    report(f"sum of the {n} task times on 1 worker vs in one process (no start-up, no scheduling)",
           task_seconds["w1"], task_seconds["inproc"])


if __name__ == "__main__":
    main()
