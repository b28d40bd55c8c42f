import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fanout_tasks

from vsaa.fanout import FanoutOptions, run_tasks


def test_serial_in_order():
    assert run_tasks(fanout_tasks.square, range(6), FanoutOptions(progress=False)) == [0, 1, 4, 9, 16, 25]


def test_local_cluster_survives_a_lost_worker(tmp_path):
    tasks = [(i, 3, str(tmp_path / "killed")) for i in range(8)]
    out = run_tasks(fanout_tasks.die_once, tasks, FanoutOptions(workers=2, progress=False))
    assert out == [i * 10 for i in range(8)]
    assert (tmp_path / "killed").exists()  # a worker really died and its task was rerun elsewhere


def test_bad_options():
    with pytest.raises(ValueError, match="workers"):
        FanoutOptions(workers=0)
    with pytest.raises(ValueError, match="scheduler"):
        FanoutOptions(scheduler="nonsense")


def test_rotation_grid_on_a_dask_cluster_equals_serial():
    from distributed import LocalCluster

    from evaluation.rotation.study import quick_options, run_grid
    opts = quick_options()
    serial = run_grid(opts)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dist = run_grid(opts, scheduler=cluster.scheduler_address)
    cols = ["path", "condition", "step", "solver", "frame1", "frame2", "roll_err_deg", "pitch_err_deg", "yaw_err_deg"]
    a = serial[cols].sort_values(cols[:6]).reset_index(drop=True)
    b = dist[cols].sort_values(cols[:6]).reset_index(drop=True)
    import pandas as pd
    pd.testing.assert_frame_equal(a, b)


def test_track_study_on_two_local_workers_equals_serial(tmp_path):
    import pandas as pd

    from evaluation.tracking.study import StudyOptions, run_study
    opts = StudyOptions(quick=True, runs=2)
    run_study(opts, tmp_path / "serial")
    run_study(opts, tmp_path / "dask", FanoutOptions(workers=2, progress=False))
    a = pd.read_csv(tmp_path / "serial" / "tracking_summary.csv")
    b = pd.read_csv(tmp_path / "dask" / "tracking_summary.csv")
    pd.testing.assert_frame_equal(a, b)
