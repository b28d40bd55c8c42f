"""The code base stays clean under the project's ruff settings (the ``make lint`` paths).

CI runs ``make test`` only, so without this test a lint error lands unnoticed.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = ["vsaa", "render", "evaluation", "labeltool", "assets", "tests", "notebooks", "bench"]


def _ruff() -> str:
    exe = Path(sys.executable).with_name("ruff")  # the venv's, pinned in pyproject.toml's test extra
    found = str(exe) if exe.is_file() else shutil.which("ruff")
    if found is None:
        pytest.fail("ruff is not installed: it is part of the test extra (pip install -e '.[test]')")
    return found


def test_ruff_check_is_clean():
    proc = subprocess.run([_ruff(), "check", "--output-format", "concise", *PATHS], check=False, cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
