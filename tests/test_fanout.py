import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fanout_tasks  # noqa: E402

from vsaa.fanout import FanoutOptions, run_tasks  # noqa: E402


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
