"""Issue 16, defects 2 and 6: Ctrl-C and kills on real renders, with real processes and real signals.

Ctrl-C is sent as a terminal sends it: SIGINT to the render's whole process group (the render is
started in its own session, as a shell job is).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("bpy")

pytestmark = pytest.mark.render

ROOT = Path(__file__).parent.parent
TINY_ENC = ROOT / "datasets/tiny-encounter.toml"
TINY_CAL = ROOT / "datasets/tiny-calibration.toml"


def _start(scen, out, tmpdir, *extra):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "TMPDIR": str(tmpdir)}
    return subprocess.Popen([sys.executable, "-m", "vsaa.cli", "render", str(scen), "--out", str(out),
                             "--no-progress", *extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, cwd=ROOT)


def _children(pid):
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def _blender_child(pid):
    """The ``render.child`` process among ``pid``'s children, or None."""
    for k in _children(pid):
        try:
            if b"render.child" in Path(f"/proc/{k}/cmdline").read_bytes():
                return k
        except OSError:
            pass
    return None


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    st = Path(f"/proc/{pid}/stat")
    return st.exists() and st.read_text().split()[2] != "Z"


def _wait_for(cond, timeout_s, proc, what):
    t0 = time.time()
    while not cond():
        assert proc.poll() is None, f"render exited before {what}: {proc.stderr.read()[-2000:]}"
        assert time.time() - t0 < timeout_s, f"no {what} after {timeout_s} s"
        time.sleep(0.02)


def _assert_nothing_half_written(out: Path, tmpdir: Path):
    leftovers = [p for p in out.rglob(".*") if p.is_file()]
    assert leftovers == [], leftovers
    assert not (out / "metadata.json").exists()
    import cv2
    for f in sorted((out / "frames").glob("*.png")) if (out / "frames").is_dir() else []:
        assert (out / "masks" / f.name).is_file(), f"frame {f.name} without its mask"
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.ndim == 3, f"{f} does not decode"
    assert [p.name for p in tmpdir.iterdir()] == [], "scratch left in the temporary directory"


def test_ctrl_c_mid_frame_stops_the_render(tmp_path):
    out, tmpdir = tmp_path / "enc", tmp_path / "tmp"
    tmpdir.mkdir()
    p = _start(TINY_ENC, out, tmpdir)
    try:
        _wait_for(lambda: (out / "frames" / "000000.png").exists(), 300, p, "first frame")
        kids = [_blender_child(p.pid)]
        assert kids[0], "the render has no Blender child"
        time.sleep(0.3)  # frame 1 is in Cycles now
        t0 = time.time()
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
        stop_s = time.time() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "Segmentation" not in err, err
    assert "interrupted" in err and len([ln for ln in err.splitlines() if "interrupted" in ln]) == 1
    assert stop_s < 20, f"took {stop_s:.1f} s to stop (a frame takes longer; the render ran on)"
    assert not any(_alive(k) for k in kids), "the Blender child survived"
    done = sorted(f.name for f in (out / "frames").glob("*.png"))
    assert "000000.png" in done and len(done) < 4, done
    _assert_nothing_half_written(out, tmpdir)
    # A rerun resumes: only the missing frames are rendered, and the dataset is then complete.
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(TINY_ENC), "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, timeout=600, cwd=ROOT, check=False,
                       env={**os.environ, "TMPDIR": str(tmpdir)})
    assert r.returncode == 0, r.stderr
    assert f"{len(done)} already there, dataset complete" in r.stderr
    assert (out / "metadata.json").is_file()


def test_ctrl_c_during_blender_start_up(tmp_path):
    out, tmpdir = tmp_path / "cal", tmp_path / "tmp"
    tmpdir.mkdir()
    p = _start(TINY_CAL, out, tmpdir)
    try:
        _wait_for(lambda: _blender_child(p.pid), 120, p, "Blender child")
        kids = [_blender_child(p.pid)]
        time.sleep(0.4)  # the child is importing bpy
        assert _alive(kids[0])
        assert not (out / "frames").is_dir() or not any((out / "frames").iterdir())
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "Segmentation" not in err, err
    assert not any(_alive(k) for k in kids)
    _assert_nothing_half_written(out, tmpdir)


def test_sigkilled_render_leaves_nothing_after_a_rerun(tmp_path):
    """kill -9 of the whole render job: the rerun removes its scratch folder and temporary files."""
    out, tmpdir = tmp_path / "cal", tmp_path / "tmp"
    tmpdir.mkdir()
    p = _start(TINY_CAL, out, tmpdir)
    try:
        _wait_for(lambda: any(tmpdir.iterdir()) and _blender_child(p.pid), 120, p, "scratch folder")
        time.sleep(1.0)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    time.sleep(0.5)  # the child dies with its parent (PR_SET_PDEATHSIG)
    assert any(tmpdir.iterdir()), "the kill left no scratch (test did not exercise the leak)"
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(TINY_CAL), "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, timeout=600, cwd=ROOT, check=False,
                       env={**os.environ, "TMPDIR": str(tmpdir)})
    assert r.returncode == 0, r.stderr
    assert [q.name for q in tmpdir.iterdir()] == []
    assert [q for q in out.rglob(".*") if q.is_file()] == []


def test_temp_file_of_a_writer_killed_mid_write_is_removed_by_the_rerun(tmp_path):
    """A process killed (SIGKILL) between writing metadata.json's temporary file and its rename."""
    import shutil

    out = tmp_path / "cal"
    shutil.copytree(ROOT / "tests/fixtures/calibration", out)
    code = ("import os, signal, sys\n"
            "from vsaa import dataset\n"
            "os.replace = lambda a, b: os.kill(os.getpid(), signal.SIGKILL)\n"
            "dataset.write_metadata(sys.argv[1], {'x': 1})\n")
    k = subprocess.run([sys.executable, "-c", code, str(out)], cwd=ROOT, check=False)
    assert k.returncode == -signal.SIGKILL
    stale = [q.name for q in out.glob(".metadata.json.*.tmp")]
    assert len(stale) == 1
    import json

    import tomli_w

    from vsaa.commands import _drop_none
    scen = tmp_path / "fixture.toml"  # the scenario the fixture records: the rerun is a resume
    scen.write_text(tomli_w.dumps(_drop_none(json.loads((out / "metadata.json").read_text())["scenario"])))
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(scen), "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, timeout=300, cwd=ROOT, check=False)
    assert r.returncode == 0, r.stderr
    assert "0 frames rendered" in r.stderr
    assert list(out.glob(".metadata.json.*.tmp")) == []
    assert (out / "frames" / "000000.png").is_file()


def test_ctrl_c_while_the_command_starts(tmp_path):
    """SIGINT before the parent has even parsed its arguments: one line, exit 130, nothing written."""
    out, tmpdir = tmp_path / "cal", tmp_path / "tmp"
    tmpdir.mkdir()
    p = _start(TINY_CAL, out, tmpdir)
    # the parent installs its start-up handler within ~0.05 s and has built its parser at ~0.9 s (measured
    # 2026-12-23 on a warm 2-core machine; 1.0 s, used before, once landed after the parse in CI): 0.3 s is
    # inside that window with a margin either way, and load only widens it
    time.sleep(0.3)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    assert [q.name for q in tmpdir.iterdir()] == []
