"""Module-level task functions for the fan-out tests (must be importable by Dask workers)."""

import os
import time
from pathlib import Path


def square(x):
    return x * x


def die_once(task):
    """Kill the worker process the first time task ``victim`` runs (a lost worker), then succeed."""
    value, victim, marker = task
    if value == victim and not Path(marker).exists():
        Path(marker).write_text(str(os.getpid()))
        os._exit(1)
    time.sleep(0.05)
    return value * 10
