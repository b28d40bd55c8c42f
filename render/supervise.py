"""Run a render in a Blender child process that this (parent) process supervises (issue 16).

Cycles swallows SIGINT during a frame and bpy can crash when interrupted while it starts, so the
process that imports bpy never sees the terminal's Ctrl-C: it runs in its own session, and the
parent, which never imports bpy, owns the signals. On Ctrl-C (SIGINT), SIGTERM or SIGHUP the parent
stops the child (SIGTERM, then SIGKILL after a grace period), removes what the child left half-done
(its tagged temporary files in the dataset, its scratch folder) and exits 130 (143 for SIGTERM, 129
for SIGHUP). Finished frames are complete files (each written by temporary file and rename), so they
stay; a rerun renders only what is missing.

Scratch: the child's ``TMPDIR`` is a folder ``vsaa_render_<parent pid>_*`` in the system temporary
directory that the parent removes in any case; folders of parents that died by SIGKILL are removed by
the next render (their pid is gone).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from vsaa.dataset import pid_alive, remove_stale_temp_files

log = logging.getLogger("vsaa.render")

__all__ = ["Interrupted", "clean_stale_scratch", "render_in_child"]

SCRATCH_PREFIX = "vsaa_render_"
_SCRATCH_RE = re.compile(rf"^{SCRATCH_PREFIX}(\d+)_[A-Za-z0-9_]+$")
LEGACY_SCRATCH_AGE_S = 6 * 3600.0
STOP_GRACE_S = 10.0


class Interrupted(Exception):
    """The user (or a job system) asked the render to stop; ``exit_code`` is 128 + the signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


@dataclass(frozen=True)
class ChildResult:
    returncode: int
    result: dict | None


def clean_stale_scratch(tmp_root: str | None = None) -> list:
    """Remove scratch folders of renders whose parent process is gone (and untagged ones over 6 h old)."""
    root = Path(tmp_root or tempfile.gettempdir())
    removed = []
    try:
        entries = list(root.iterdir())
    except OSError:
        return removed
    uid = os.getuid()
    now = time.time()
    for p in entries:
        if not p.name.startswith(SCRATCH_PREFIX):
            continue
        try:
            st = p.lstat()
            if not p.is_dir() or p.is_symlink() or st.st_uid != uid:
                continue
            m = _SCRATCH_RE.match(p.name)
            stale = (not pid_alive(int(m[1]))) if m else now - st.st_mtime > LEGACY_SCRATCH_AGE_S
        except OSError:
            continue
        if stale:
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _die_with_parent():  # in the child, between fork and exec
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM the child's process group (bpy leaves SIGTERM at its default: immediate exit), then
    SIGKILL if it has not gone within STOP_GRACE_S."""
    for sig, wait_s in ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, 30.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def render_in_child(scenario_resolved: dict, out: Path, *, frames: str | None, progress: bool) -> ChildResult:
    """Render ``scenario_resolved`` into ``out`` in a supervised child process.

    Returns
    -------
    ChildResult
        The child's exit code and its result (``render.child`` writes it as JSON).

    Raises
    ------
    Interrupted
        After a signal stopped the render (the child is gone and its leftovers are removed).
    """
    out = Path(out)
    clean_stale_scratch()
    remove_stale_temp_files(out)
    scratch = Path(tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}_"))
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    proc = None
    try:
        for s in old:
            signal.signal(s, _raise_interrupted)
        spec = scratch / "scenario.json"
        spec.write_text(json.dumps(scenario_resolved), encoding="utf-8")
        result_path = scratch / "result.json"
        child_tmp = scratch / "tmp"
        child_tmp.mkdir()
        env = {**os.environ, "TMPDIR": str(child_tmp), "PYTHONUNBUFFERED": "1"}
        cmd = [sys.executable, "-m", "render.child", str(spec), str(out), frames or "", "1" if progress else "0",
               str(result_path)]
        proc = subprocess.Popen(cmd, env=env, start_new_session=True,
                                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)  # noqa: PLW1509
        rc = proc.wait()
        result = json.loads(result_path.read_text()) if rc == 0 and result_path.is_file() else None
        return ChildResult(rc, result)
    except (Interrupted, KeyboardInterrupt) as exc:
        for s in old:  # a second Ctrl-C must not cut the clean-up short
            signal.signal(s, signal.SIG_IGN)
        if proc is not None:
            _stop(proc)
        raise exc if isinstance(exc, Interrupted) else Interrupted(signal.SIGINT) from None
    finally:
        for s in old:
            signal.signal(s, signal.SIG_IGN)
        if proc is not None and proc.poll() is None:
            _stop(proc)
        remove_stale_temp_files(out, pids=[proc.pid] if proc is not None else None)
        shutil.rmtree(scratch, ignore_errors=True)
        for s, h in old.items():
            signal.signal(s, h)
