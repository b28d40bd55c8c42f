"""Render one dataset across local processes or a Dask cluster (SPEC §10, issue 9).

The frame range is cut into shards; each shard is one task, rendered by ``vsaa render --frames A:B``
in a fresh Blender process that the task starts. That gives the same atomic-write and resume rules as a
serial run (each frame is written by temp file + rename, a rerun renders only what is missing), bounds
Blender's memory (a process lives for one shard, ``shard_size`` frames), and keeps bpy out of the Dask
worker's threads. A lost worker's shards are rescheduled by Dask; frames the dead worker finished are
kept. The child process dies with its worker (Linux ``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from vsaa.fanout import FanoutOptions, run_tasks
from vsaa.scenario import Scenario, plan_frames

from . import writer

log = logging.getLogger("vsaa.render")

__all__ = ["ShardTask", "plan_shards", "render_distributed", "render_shard"]


@dataclass(frozen=True)
class ShardTask:
    """One unit of work: frames ``[start, stop)`` of the scenario file into ``out``."""

    scenario_toml: str
    out: str
    start: int
    stop: int
    threads: int = 1


def plan_shards(n_frames: int, todo: list[int], shard_size: int) -> list[tuple[int, int]]:
    """Contiguous ``(start, stop)`` ranges covering the missing frames, at most ``shard_size`` long."""
    if shard_size < 1:
        raise ValueError(f"shard_size: {shard_size!r} is not allowed; expected >= 1")
    shards = []
    todo = sorted(set(todo))
    i = 0
    while i < len(todo):
        start = todo[i]
        stop = start + 1
        i += 1
        while i < len(todo) and todo[i] == stop and stop - start < shard_size:
            stop += 1
            i += 1
        shards.append((start, stop))
    return shards


def _die_with_parent():  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def render_shard(task: ShardTask) -> int:
    """Render one shard in a fresh process; returns the number of frames of the shard now on disk."""
    cmd = [sys.executable, "-m", "vsaa.cli", "render", task.scenario_toml, "--out", task.out,
           "--frames", f"{task.start}:{task.stop}", "--threads", str(task.threads), "--no-progress", "-q"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False,
                          preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
    if proc.returncode != 0:
        raise RuntimeError(f"shard {task.start}:{task.stop} failed (exit {proc.returncode}): "
                           f"{proc.stderr.strip()[-2000:]}")
    return sum(writer.frame_done(Path(task.out), i) for i in range(task.start, task.stop))


def render_distributed(sc: Scenario, out, *, frames: str | None = None, fanout: FanoutOptions,
                       shard_size: int | None = None, threads_per_worker: int = 1):
    """Render the missing frames of ``sc`` into ``out`` over ``fanout``; then finalise the dataset.

    Parameters
    ----------
    sc : Scenario
        With overrides applied; it is written (resolved) to ``out/.scenario.resolved.toml`` so that
        every worker renders exactly the same scenario.
    frames : str or None
        ``A:B`` restricts the job to a range.
    fanout : FanoutOptions
    shard_size : int or None
        Frames per task (one Blender process each). Default: enough shards for 4 per worker, at most 25
        frames each.
    threads_per_worker : int
        Cycles threads per shard process.

    Returns
    -------
    RenderResult of the final (finalising) pass.
    """
    import tomli_w

    from vsaa.commands import _drop_none

    from .engine import parse_frame_range, render_dataset, renderer_settings

    out = Path(out)
    plan = plan_frames(sc)
    writer.check_dataset_identity(out, sc.resolved(), renderer_settings(sc), writer.groundtruth_text(plan))
    out.mkdir(parents=True, exist_ok=True)
    rng = parse_frame_range(frames, plan.n_frames)
    todo = [i for i in rng if not writer.frame_done(out, i)]
    workers = max(1, fanout.workers)
    if shard_size is None:
        shard_size = max(1, min(25, math.ceil(len(todo) / (4 * workers)) if todo else 1))
    shards = plan_shards(plan.n_frames, todo, shard_size)
    fd, scen_path = tempfile.mkstemp(prefix=".scenario.", suffix=".toml", dir=out)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(tomli_w.dumps(_drop_none(sc.resolved())))
    try:
        tasks = [ShardTask(scen_path, str(out), a, b, threads_per_worker) for a, b in shards]
        log.info("rendering %d frames in %d shards over %s", len(todo), len(tasks),
                 fanout.scheduler or f"{workers} local workers")
        run_tasks(render_shard, tasks, fanout, desc=f"render {sc.name}", unit="frame",
                  weights=[b - a for a, b in shards])
    finally:
        os.unlink(scen_path)
    # Writes metadata, checksums and COCO once every frame exists (no Blender needed for that).
    return render_dataset(sc, out, frames=frames, progress=False)
