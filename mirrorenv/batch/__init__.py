"""Batch rendering on Dask: ``mirrorenv batch JOB.toml`` and :func:`run`.

A job (:mod:`mirrorenv.batch.job`) is the product scenes x views x environments x
parameters; each task renders one image with the normal render path on a Dask worker
(:func:`mirrorenv.batch.tasks.render_task`). By default the job starts a
``dask.distributed.LocalCluster`` of worker *processes* (each with its own Dr.Jit), one
task at a time per worker and ``cores / workers`` Dr.Jit threads per worker; with
``scheduler="tcp://host:port"`` it uses an existing cluster, started elsewhere with::

    dask scheduler                                   # prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nworkers 1 --nthreads 1

(mirrorenv installed on every worker machine, the job's files and the output folder at
the same paths on all of them, e.g. a shared file system).

Safety: every image is written atomically (a killed task leaves no partial file at its
name; stray temporary files of killed tasks are removed at the start and end of the
job); each finished task gets a manifest entry ``OUTPUT/manifest/<task>.json`` (written
atomically by the job, after the image) holding the sizes and SHA-256 of its files and
a digest of everything that decides its pixels. A re-run skips the tasks whose entry and
files are complete and match; a worker lost mid-job has its tasks rescheduled by Dask's
scheduler on the others. At the end ``OUTPUT/manifest.json`` lists every task.

Seeds: every task renders with the job's ``seed``, so a task's pixels do not depend on
which worker renders it or in what order. Bit-identical results across processes need a
deterministic render: the box pixel filter (``scenes/jobs/shiny_ball.xml``) or one Dr.Jit
thread per worker (``threads=1``), until the Gaussian filter's threaded accumulation is.
Scripts that call :func:`run` with a local cluster must do so under
``if __name__ == "__main__":`` (Dask starts its workers with multiprocessing's spawn).
"""

from __future__ import annotations

from .job import plan
from .run import BatchResult, CONNECT_TIMEOUT, complete_entry, connect, default_workers, run

__all__ = ['run', 'plan', 'BatchResult', 'connect']
