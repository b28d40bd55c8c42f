"""Issue 9: a real Dask local cluster renders a tiny scenario, loses a worker mid-run, and the dataset
equals a serial render."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from vsaa.fanout import FanoutOptions
from vsaa.scenario import parse_scenario

pytestmark = pytest.mark.render

TINY = {
    "kind": "calibration", "name": "dask-calibration", "seed": 21,
    "camera": {"preset": "hd1080_50", "width_px": 160, "height_px": 96},
    "calibration": {"n_targets": 8, "frames": 6, "margin_px": 4.0},
    "scene": {"terrain": False},
    "render": {"samples": 2},
    "postprocess": {"enabled": True},
}


def _files(root: Path):
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for sub in ("frames", "masks") for p in sorted((root / sub).glob("*.png"))}


def test_dask_cluster_with_a_killed_worker_equals_serial(tmp_path):
    from distributed import Client, LocalCluster

    from render.distributed import render_distributed
    from render.engine import render_dataset

    sc = parse_scenario(TINY)
    serial = tmp_path / "serial"
    render_dataset(sc, serial, progress=False)

    out = tmp_path / "dask"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        pids_before = set(client.run(os.getpid).values())
        result = {}

        def job():
            result["res"] = render_distributed(sc, out, fanout=FanoutOptions(scheduler=cluster.scheduler_address,
                                                                               progress=False), shard_size=1)

        th = threading.Thread(target=job)
        th.start()
        deadline = time.time() + 240
        while not list((out / "frames").glob("0*.png")) and time.time() < deadline:
            time.sleep(0.2)
        victim = min(pids_before)
        os.kill(victim, signal.SIGKILL)  # a lost worker, mid-run
        th.join(timeout=600)
        assert not th.is_alive(), "distributed render did not finish"
        pids_after = set(client.run(os.getpid).values())
    assert victim not in pids_after  # the worker really died (the nanny started a new one)
    assert result["res"].complete
    assert _files(out) == _files(serial)
    assert (out / "groundtruth.csv").read_bytes() == (serial / "groundtruth.csv").read_bytes()
    ms, md = (json.loads((d / "metadata.json").read_text()) for d in (serial, out))
    assert ms["checksums"] == md["checksums"]
