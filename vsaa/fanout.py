"""Fan independent tasks out over local processes or a Dask distributed cluster (SPEC §10).

One function serves rendering (tasks are frame ranges) and evaluation sweeps (tasks are grid cells):

* ``workers <= 1`` and no scheduler: run in this process, in order;
* ``workers > 1`` and no scheduler: a Dask ``LocalCluster`` of ``workers`` single-threaded processes;
* ``scheduler="tcp://host:8786"``: submit to an existing Dask cluster.

Tasks must be idempotent (render tasks skip frames already written, and write each frame atomically), so
the Dask scheduler's rescheduling of a lost worker's tasks is safe: a rerun task finishes what the dead
worker left. Results come back in task order. Progress: one tqdm bar for the whole job.
"""

from __future__ import annotations

import contextlib
import logging
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

log = logging.getLogger("vsaa.fanout")

__all__ = ["FanoutOptions", "run_tasks"]


@dataclass(frozen=True, kw_only=True)
class FanoutOptions:
    """Where tasks run.

    Parameters
    ----------
    workers : int
        Local worker processes (1 = serial in this process).
    scheduler : str or None
        Address of a running Dask scheduler; overrides ``workers``.
    retries : int
        Extra attempts of a task that raised (a lost worker's tasks are rescheduled by Dask regardless).
    progress : bool
        Show a progress bar (rate and ETA) on stderr.
    """

    workers: int = 1
    scheduler: str | None = None
    retries: int = 1
    progress: bool = True

    def __post_init__(self):
        if self.workers < 1:
            raise ValueError(f"workers: {self.workers!r} is not allowed; expected >= 1")
        if self.retries < 0:
            raise ValueError(f"retries: {self.retries!r} is not allowed; expected >= 0")
        if self.scheduler is not None and "://" not in self.scheduler and ":" not in self.scheduler:
            raise ValueError(f"scheduler: {self.scheduler!r} is not a scheduler address (e.g. tcp://host:8786)")


def _bar(total: int, desc: str, enabled: bool, unit: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, dynamic_ncols=True, smoothing=0.1)


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], opts: FanoutOptions | None = None, *,
              desc: str = "tasks", unit: str = "task", weights: Sequence[int] | None = None) -> list:
    """Run ``fn(task)`` for every task; return the results in task order.

    Parameters
    ----------
    fn : callable
        A picklable (module-level) function.
    tasks : sequence
        Picklable task descriptions.
    opts : FanoutOptions
    desc, unit : str
        Progress-bar label and unit.
    weights : sequence of int, optional
        Progress units per task (e.g. frames per shard); default 1 each.
    """
    opts = opts or FanoutOptions()
    tasks = list(tasks)
    weights = [1] * len(tasks) if weights is None else list(weights)
    if len(weights) != len(tasks):
        raise ValueError("weights: must have one entry per task")
    bar = _bar(sum(weights), desc, opts.progress, unit)
    try:
        if opts.scheduler is None and opts.workers <= 1:
            out = []
            for task, w in zip(tasks, weights):
                out.append(_with_retries(fn, task, opts.retries))
                bar.update(w)
            return out
        return _run_dask(fn, tasks, weights, opts, bar)
    finally:
        bar.close()


def _with_retries(fn, task, retries):
    for attempt in range(retries + 1):
        try:
            return fn(task)
        except Exception:
            if attempt == retries:
                raise
            log.warning("task %r failed (attempt %d of %d); retrying", task, attempt + 1, retries + 1)


@contextlib.contextmanager
def _dask_logs_at_warning():
    """Dask's own INFO records (worker start and stop, and a traceback it logs at INFO when a closing worker's
    comm drops) off for the run, unless vsaa logs at DEBUG (-vv). ``LocalCluster(silence_logs=)`` quiets only
    Dask's own handlers; the records still reach the root logger's, which vsaa sets to INFO."""
    import distributed  # noqa: F401  (its import sets its loggers' levels from its config: set ours after)

    if logging.getLogger().isEnabledFor(logging.DEBUG):
        yield
        return
    loggers = [logging.getLogger(n) for n in ("distributed", "bokeh", "tornado")]
    old = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(logging.WARNING, lg.getEffectiveLevel()))
    try:
        yield
    finally:
        for lg, lvl in zip(loggers, old):
            lg.setLevel(lvl)


def _run_dask(fn, tasks, weights, opts: FanoutOptions, bar) -> list:
    with _dask_logs_at_warning():
        return _run_dask_quiet(fn, tasks, weights, opts, bar)


def _run_dask_quiet(fn, tasks, weights, opts: FanoutOptions, bar) -> list:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if opts.scheduler is None:
        cluster = LocalCluster(n_workers=opts.workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.WARNING)
        client = Client(cluster)
    else:
        client = Client(opts.scheduler)
    try:
        job = uuid.uuid4().hex[:8]  # unique keys: a shared scheduler must not reuse another job's results
        futures = [client.submit(fn, t, retries=opts.retries, pure=False, key=f"vsaa-{job}-{i}")
                   for i, t in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list = [None] * len(tasks)
        for fut in as_completed(futures):
            i = index[fut.key]
            results[i] = fut.result()
            bar.update(weights[i])
        return results
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
