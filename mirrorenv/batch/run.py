"""The implementation behind :mod:`mirrorenv.batch` (the package re-exports its public names)."""

from __future__ import annotations

import json
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
import logging
import warnings

from tqdm.auto import tqdm

from ..io.images import write_json
from ..runtime.errors import MirrorenvError, is_whole, number, one_line, shown
from .job import Job, Task, plan  # noqa: F401
from .nerf import write_transforms
from .tasks import file_digest, render_task


#: Seconds to wait for a ``--scheduler`` to answer.
CONNECT_TIMEOUT = 10.0


@dataclass
class BatchResult:
    """What :func:`run` did: task counts, failures ``[(task id, reason)]``, the manifest."""
    output: Path
    manifest: Path
    total: int
    rendered: int = 0
    skipped: int = 0
    failed: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failed


def _entry_path(out: Path, task_id: str) -> Path:
    return out / "manifest" / (task_id.replace("/", "__") + ".json")


def complete_entry(out: Path, task: Task) -> dict | None:
    """The task's manifest entry if it is complete: it parses, is for this very task
    (same digest), and every file it lists exists with the recorded size and SHA-256."""
    p = _entry_path(out, task.id)
    try:
        entry = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(entry, dict) or entry.get("digest") != task.digest or entry.get("status") != "done":
        return None
    try:
        for rec in entry["outputs"].values():
            f = out / rec["path"]
            if f.stat().st_size != rec["bytes"] or file_digest(f) != rec["sha256"]:
                return None
    except (OSError, KeyError, TypeError, AttributeError):
        return None
    return entry


def _remove_stray_temporaries(job: Job) -> None:
    """Temporary files (``.<stem>.XXXX<ext>``, see ``imageio.atomic_output``) that a
    killed task left in the job's folders."""
    folders = {Path(t.spec["output"]).parent for t in job.tasks} | {job.output / "manifest"}
    for d in folders:
        if not d.is_dir():
            continue
        for p in d.iterdir():
            if p.name.startswith(".") and re.match(r"^\..+\.[A-Za-z0-9_]{6,}\.[A-Za-z0-9]+$", p.name):
                try:
                    p.unlink()
                except OSError:
                    pass


def connect(scheduler: str | None, workers: int, threads: int, timeout: float = CONNECT_TIMEOUT):
    """A ``dask.distributed.Client``: to ``scheduler`` (waiting at most ``timeout``
    seconds for it to answer) or to a new LocalCluster of ``workers`` processes."""
    timeout = check_timeout(timeout)
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise MirrorenvError("batch: needs Dask (pip install 'mirrorenv[batch]')") from None
    if scheduler is not None:
        if not re.match(r"^(tcp|tls|inproc|ucx)://[^\s/]+$", scheduler):
            raise MirrorenvError(f"scheduler '{scheduler}': expected an address like "
                                 f"tcp://host:8786")
        try:
            return Client(scheduler, timeout=f"{timeout}s")
        except (OSError, TimeoutError) as e:
            raise MirrorenvError(f"scheduler '{scheduler}': no Dask scheduler answered "
                                 f"within {timeout:g} s ({type(e).__name__})") from None
        except ValueError as e:
            raise MirrorenvError(f"scheduler '{scheduler}': {one_line(e)}") from None
    with warnings.catch_warnings():
        # Dask's scheduler serves its HTTP routes on 8787 even without a dashboard, and
        # warns when another cluster holds that port; it then takes a free one.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        # Dask's own log stays off stderr up to ERROR: a worker whose heartbeat races the
        # scheduler's shutdown logs a traceback at ERROR (seen once, under load) after a
        # job ended. Task failures and dead workers reach the job through its futures.
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.CRITICAL)
    client = Client(cluster)
    client._mirrorenv_cluster = cluster
    return client


def _wait_for_workers(client, scheduler: str, timeout: float) -> None:
    """A scheduler without workers would hold the job forever: wait ``timeout`` s for one."""
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise MirrorenvError(f"scheduler '{scheduler}': no Dask worker joined within "
                             f"{timeout:g} s (start one with: dask worker {scheduler})") from None


#: The longest wait for a scheduler or a worker: one day.
MAX_TIMEOUT = 86400.0


def check_timeout(seconds, param: str = "timeout") -> float:
    """``seconds`` as a float: a positive, finite number of seconds up to
    :data:`MAX_TIMEOUT` (Dask reads the timeout from its text: ``nan`` or ``-1`` would
    reach it as nonsense)."""
    try:
        t = float(seconds)
    except (TypeError, ValueError):
        raise MirrorenvError(f"{param}: must be a number of seconds, got {shown(seconds)}") from None
    if isinstance(seconds, bool) or not (0 < t <= MAX_TIMEOUT):
        raise MirrorenvError(f"{param}: must be a number of seconds in (0, {MAX_TIMEOUT:g}], "
                             f"got {number(seconds)}")
    return t


def default_workers(cores: int | None = None) -> tuple[int, int]:
    """``(workers, Dr.Jit threads per worker)`` with workers x threads = cores: two
    processes where there are two cores or more (one compiles or loads while the other
    renders), more on large machines (one per 8 cores)."""
    cores = cores or os.cpu_count() or 1
    workers = 1 if cores < 2 else max(2, cores // 8)
    return workers, max(1, cores // workers)


def run(job, *, output=None, scheduler: str | None = None, workers: int | None = None,
        threads: int | None = None, format: str | None = None, progress: bool = True,
        connect_timeout: float = CONNECT_TIMEOUT, base=None, image_format: str | None = None,
        exposure: float | None = None, tonemap: str | None = None) -> BatchResult:
    """Run a batch job (a TOML file or a dict): every task not already complete, on a
    LocalCluster (``workers`` processes x ``threads`` Dr.Jit threads, default
    :func:`default_workers`) or on the Dask scheduler at ``scheduler``. Bad input raises
    :class:`MirrorenvError` before any file is written. Returns a :class:`BatchResult`;
    failed tasks are listed in it (and get no manifest entry, so a re-run retries them).
    """
    t0 = time.perf_counter()
    if workers is not None and (not is_whole(workers) or workers < 1):
        raise MirrorenvError(f"workers: must be a positive integer, got {number(workers)}")
    if threads is not None and (not is_whole(threads) or threads < 1):
        raise MirrorenvError(f"threads: must be a positive integer, got {number(threads)}")
    if scheduler is not None and workers is not None:
        raise MirrorenvError("workers: applies to the local cluster only, not with a scheduler")
    check_timeout(connect_timeout, "connect_timeout")
    j = plan(job, output=output, format=format, base=base, image_format=image_format,
             exposure=exposure, tonemap=tonemap)
    if scheduler is None:
        w, t = default_workers()
        workers = workers or w
        threads = threads or max(1, (os.cpu_count() or 1) // workers)
    for task in j.tasks:
        task.spec["threads"] = threads
    result = BatchResult(output=j.output, manifest=j.output / "manifest.json", total=len(j.tasks))
    todo, entries = [], {}
    for task in j.tasks:
        entry = complete_entry(j.output, task)
        if entry is None:
            todo.append(task)
        else:
            entries[task.id] = entry
    result.skipped = len(entries)
    # A given scheduler is always checked; a local cluster starts only when there is work.
    client = connect(scheduler, workers or 1, threads or 1, connect_timeout) \
        if (todo or scheduler is not None) else None
    try:
        if todo and scheduler is not None:
            _wait_for_workers(client, scheduler, connect_timeout)
        j.output.mkdir(parents=True, exist_ok=True)
        _remove_stray_temporaries(j)
        if todo:
            _execute(client, j, todo, entries, result, progress)
    finally:
        if client is not None:
            cluster = getattr(client, "_mirrorenv_cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()
    _remove_stray_temporaries(j)
    result.seconds = time.perf_counter() - t0
    manifest = {"job": str(j.path) if j.path else None, "format": j.format,
                "tasks": [entries[t.id] for t in j.tasks if t.id in entries],
                "failed": [{"id": i, "reason": r} for i, r in result.failed]}
    write_json(result.manifest, manifest)
    if j.format == "nerf":
        write_transforms(j, entries)
    return result


def _execute(client, j: Job, todo: list, entries: dict, result: BatchResult, progress: bool) -> None:
    from dask.distributed import as_completed    # optional: the batch extra
    futures = {}
    for task in todo:
        fut = client.submit(render_task, task.spec, key=f"mirrorenv-{task.digest}-{task.id}",
                            pure=False)
        futures[fut] = task
    bar = tqdm(total=len(j.tasks), initial=result.skipped, unit="image", desc="batch",
               disable=not progress, file=sys.stderr)
    try:
        for fut in as_completed(futures):
            task = futures.pop(fut)
            try:
                res = fut.result()
            except Exception as e:  # a task that killed its workers (KilledWorker), cancelled
                res = {"status": "failed", "reason": f"{type(e).__name__}: {one_line(e)}"}
            if res.get("status") == "done":
                entry = _entry(j, task, res)
                write_json(_entry_path(j.output, task.id), entry)
                entries[task.id] = entry
                result.rendered += 1
            else:
                result.failed.append((task.id, res.get("reason", "unknown failure")))
            bar.update(1)
    finally:
        bar.close()
        for fut in futures:
            fut.cancel()


def _entry(j: Job, task: Task, res: dict) -> dict:
    outputs = {}
    for k, rec in res["outputs"].items():
        rel = os.path.relpath(rec["path"], j.output)
        outputs[k] = {"path": rel, "bytes": rec["bytes"], "sha256": rec["sha256"]}
    spec = task.spec
    return {"id": task.id, "status": "done", "digest": task.digest, "group": task.group,
            "view": task.view, "split": task.split, "outputs": outputs,
            "scene": spec["scene"], "sensor": spec["sensor"], "defines": spec["defines"],
            "integrator": spec["integrator"], "spp": spec["spp"], "seed": spec["seed"],
            "environment": spec["env"], **task.meta,
            "seconds": round(res["seconds"], 4), "worker": res["worker"]}
