"""Notebooks: wall time of each notebook in quick mode on the fixtures, against an empty notebook.

Run: ``.venv/bin/python bench/bench_notebooks.py``

Target (issue 8): all six notebooks in quick mode on the committed fixtures well under 3 minutes in
total on the 2-core development machine. The baseline, measured in the same run, is an empty notebook
(one parameters cell and one ``pass`` cell): the fixed cost of a kernel start, papermill and the HTML
export; each notebook's time is printed as a multiple of it.
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    spec = importlib.util.spec_from_file_location("vsaa_notebooks_run", ROOT / "notebooks" / "run.py")
    run = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        empty = tmp / "00-empty.py"
        empty.write_text('# %% tags=["parameters"]\nquick = True\nout_dir = "x"\n\n# %%\npass\n')
        base = run.execute_notebook(empty, tmp / "out", {"quick": True})["seconds"]
        results = run.run_all(tmp / "out", quick=True, dataset_dirs=[ROOT / "tests" / "fixtures"], log=lambda m: None)
    total = sum(r["seconds"] for r in results)
    print(f"baseline (empty notebook): {base:.1f} s")
    for r in results:
        print(f"{r['name']:34s} {r['seconds']:6.1f} s  {r['seconds'] / base:5.1f}x baseline  "
              f"{'ok' if r['ok'] else 'FAILED: ' + str(r['error'])}")
    print(f"total {total:.1f} s ({total / base:.1f}x baseline); target: well under 180 s")
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
