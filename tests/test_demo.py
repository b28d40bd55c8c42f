"""`vsaa demo` without Blender: the report is built from real runs and carries the booklet beside ours."""

import subprocess
import sys

import pytest


@pytest.mark.notebook
def test_demo_report_without_render(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "demo", "--skip-render", "--no-notebooks", "--out",
                        str(out)], capture_output=True, text=True, check=False, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    page = (out / "index.html").read_text()
    assert "FAILED" not in page
    # Thesis 1 claims with the booklet's statement and ours side by side.
    assert "class='booklet'" in page and "class='ours'" in page
    assert "comparable with the numerical precision" in page
    # Thesis 2: our Table 1 beside the booklet's numbers (3.2e-11 is the booklet's five-point value).
    assert "Table 1" in page and "3.2e-11" in page
    for f in ("world/paths.png", "thesis1/study/summary.csv", "thesis2/table1.md", "tracking/tracking_summary.csv"):
        assert (out / f).is_file(), f
