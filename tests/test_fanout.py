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


def test_local_cluster_keeps_dasks_info_logs_out_of_vsaa_logging(tmp_path):
    """vsaa logs at INFO by default: a two-worker run must not print Dask's own INFO records (worker start and
    stop, and the traceback Dask logs at INFO when a closing worker's comm drops); -vv (DEBUG) shows them."""
    import subprocess

    script = tmp_path / "run.py"
    script.write_text(
        "import logging, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "import fanout_tasks\n"
        "from vsaa.fanout import FanoutOptions, run_tasks\n"
        "if __name__ == '__main__':\n"
        "    logging.basicConfig(level=getattr(logging, sys.argv[1]), format='%(levelname)s %(name)s: %(message)s')\n"
        "    print(run_tasks(fanout_tasks.square, range(4), FanoutOptions(workers=2, progress=False)))\n")
    for level, shown in (("INFO", False), ("DEBUG", True)):
        r = subprocess.run([sys.executable, str(script), level], check=False, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "[0, 1, 4, 9]"
        assert ("distributed." in r.stderr) is shown, r.stderr[-2000:]
    # in this process too: the levels are back as they were after the run
    import logging

    import distributed  # noqa: F401  (sets its loggers' levels on import)

    before = logging.getLogger("distributed").level
    run_tasks(fanout_tasks.square, range(2), FanoutOptions(workers=2, progress=False))
    assert logging.getLogger("distributed").level == before
