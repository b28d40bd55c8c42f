#!/usr/bin/env python
"""Execute the jupytext notebooks of ``notebooks/`` and write one HTML report per notebook.

The notebooks are kept as jupytext *percent* scripts (``notebooks/NN-name.py``, ``# %%`` cells): they
are the only form committed, so diffs stay readable and no output is ever committed. This runner

1. converts each script to a notebook with jupytext;
2. injects parameters into its cell tagged ``parameters`` and executes it with papermill (one fresh
   ``python3`` kernel per notebook, working directory ``notebooks/``);
3. writes the executed notebook (``NN-name.ipynb``) and its HTML (``NN-name.html``, figures embedded)
   into the output folder; each notebook also writes its figures and tables under
   ``<out>/NN-name/``.

Usage (from the repository root)::

    .venv/bin/python notebooks/run.py --out reports/notebooks                  # full datasets
    .venv/bin/python notebooks/run.py --quick --fixtures --out /tmp/nb          # tests: fixtures, quick
    .venv/bin/python notebooks/run.py --quick --only 02 04 --out /tmp/nb
    .venv/bin/python notebooks/run.py --datasets datasets/rendered/sweep-1km -p elevation_deg=5 --out x

Exit status: 0 when every selected notebook ran, 1 when one failed (its partial HTML is still written,
with the traceback in the failing cell), 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

NB_DIR = Path(__file__).resolve().parent
ROOT = NB_DIR.parent
FIXTURES = ROOT / "tests" / "fixtures"
FULL_DATASETS = ROOT / "datasets" / "rendered"

__all__ = ["NB_DIR", "ROOT", "execute_notebook", "main", "notebook_paths", "run_all"]


def notebook_paths(only=None) -> list[Path]:
    """The notebook scripts ``notebooks/NN-*.py`` in order, optionally those whose name starts with one
    of ``only`` (e.g. ``["02", "04-rotation"]``)."""
    paths = sorted(p for p in NB_DIR.glob("[0-9][0-9]-*.py"))
    if only:
        sel = [p for p in paths if any(p.stem.startswith(str(o)) for o in only)]
        missing = [o for o in only if not any(p.stem.startswith(str(o)) for p in paths)]
        if missing:
            raise ValueError(f"--only: {missing} match no notebook; available: {[p.stem for p in paths]}")
        return sel
    return paths


def _to_notebook(path: Path):
    import jupytext
    nb = jupytext.read(path)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata.setdefault("language_info", {"name": "python"})
    if not any("parameters" in c.metadata.get("tags", []) for c in nb.cells):
        raise ValueError(f"{path}: no cell tagged 'parameters' (write `# %% tags=[\"parameters\"]`)")
    return nb


def _write_html(nb, path: Path) -> None:
    from nbconvert import HTMLExporter
    exporter = HTMLExporter()
    exporter.exclude_input_prompt = True
    exporter.exclude_output_prompt = True
    body, _ = exporter.from_notebook_node(nb)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(body, encoding="utf-8")
    tmp.replace(path)


def execute_notebook(path, out_dir, parameters: dict | None = None, *, timeout_s: float = 1800.0,
                     html: bool = True) -> dict:
    """Execute one notebook script and write ``<out_dir>/<stem>.ipynb`` and ``.html``.

    Parameters
    ----------
    path : str or Path
        A jupytext percent script with a cell tagged ``parameters``.
    out_dir : str or Path
        Output folder; the notebook gets ``out_dir=<out_dir>/<stem>`` as a parameter.
    parameters : dict or None
        Values injected after the ``parameters`` cell (papermill); keys the notebook does not define
        are rejected.
    timeout_s : float
        Per-cell execution timeout.
    html : bool
        Also write the HTML report.

    Returns
    -------
    dict with ``name``, ``ok``, ``seconds``, ``ipynb``, ``html``, ``error`` (None when ok).
    """
    import papermill as pm
    from papermill.exceptions import PapermillExecutionError

    path = Path(path)
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    nb = _to_notebook(path)
    params = dict(parameters or {})
    params.setdefault("out_dir", str(out / path.stem))
    declared = _declared_parameters(nb)
    unknown = sorted(set(params) - declared)
    if unknown:
        raise ValueError(f"parameters: {unknown} are not declared in {path.name}'s parameters cell "
                         f"(declared: {sorted(declared)})")
    ipynb = out / f"{path.stem}.ipynb"
    html_path = out / f"{path.stem}.html"
    env_backup = {k: os.environ.get(k) for k in ("MPLBACKEND", "PYTHONHASHSEED", "PYDEVD_DISABLE_FILE_VALIDATION")}
    # The kernel inherits this process's environment: inline figures (not Agg), quiet debugger.
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    os.environ["PYTHONHASHSEED"] = "0"
    os.environ["PYDEVD_DISABLE_FILE_VALIDATION"] = "1"
    t0 = time.perf_counter()
    error = None
    try:
        result = pm.execute_notebook(nb, str(ipynb), parameters=params, kernel_name="python3",
                                     cwd=str(NB_DIR), progress_bar=False, log_output=False,
                                     execution_timeout=timeout_s, request_save_on_cell_execute=False)
    except PapermillExecutionError as exc:
        error = f"{exc.ename}: {exc.evalue} (cell {exc.exec_count})"
        import nbformat
        result = nbformat.read(str(ipynb), as_version=4)
    finally:
        for k, v in env_backup.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    seconds = time.perf_counter() - t0
    if html:
        _write_html(result, html_path)
    return {"name": path.stem, "ok": error is None, "seconds": round(seconds, 2), "ipynb": str(ipynb),
            "html": str(html_path) if html else None, "error": error}


def _declared_parameters(nb) -> set:
    import ast
    cell = next(c for c in nb.cells if "parameters" in c.metadata.get("tags", []))
    names = set()
    for node in ast.parse(cell.source).body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, ast.AnnAssign) else []
        for t in targets:
            if isinstance(t, ast.Name):
                names.add(t.id)
    return names


def run_all(out_dir, *, quick: bool = False, dataset_dirs=None, only=None, extra: dict | None = None,
            log=None) -> list[dict]:
    """Execute every selected notebook; returns one result dict per notebook (see
    :func:`execute_notebook`) and writes ``<out_dir>/index.html`` and ``run.json``."""
    out = Path(out_dir)
    log = log or (lambda msg: print(msg, flush=True))
    results = []
    for p in notebook_paths(only):
        params = {"quick": bool(quick)}
        if dataset_dirs is not None:
            params["dataset_dirs"] = [str(Path(d).resolve()) for d in dataset_dirs]
        for k, v in (extra or {}).items():
            if k in _declared_parameters(_to_notebook(p)):
                params[k] = v
        log(f"[notebooks] {p.stem} ...")
        r = execute_notebook(p, out, params)
        results.append(r)
        status = "ok" if r["ok"] else f"FAILED: {r['error']}"
        log(f"[notebooks] {p.stem}: {status} in {r['seconds']:.1f} s -> {r['html']}")
    _write_index(out, results, quick)
    return results


def _write_index(out: Path, results, quick: bool) -> None:
    import html as _h
    rows = "".join(
        f"<tr><td><a href='{_h.escape(Path(r['html']).name)}'>{_h.escape(r['name'])}</a></td>"
        f"<td>{'ok' if r['ok'] else 'FAILED'}</td><td>{r['seconds']:.1f}</td>"
        f"<td>{_h.escape(r['error'] or '')}</td></tr>" for r in results)
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>vsaa notebooks</title></head><body>"
            f"<h1>vsaa notebooks{' (quick mode)' if quick else ''}</h1><table border=1 cellpadding=4>"
            f"<tr><th>notebook</th><th>status</th><th>seconds</th><th>error</th></tr>{rows}</table></body></html>")
    (out / "index.html").write_text(page, encoding="utf-8")
    (out / "run.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="notebooks/run.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder for the .ipynb/.html files")
    ap.add_argument("--quick", action="store_true", help="quick mode (coarse grids, few frames)")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--fixtures", action="store_true", help=f"use the committed fixtures ({FIXTURES})")
    src.add_argument("--datasets", nargs="+", metavar="DIR",
                     help="dataset folders, or folders holding dataset folders (default: the notebook's "
                          f"own default, which looks in {FIXTURES.relative_to(ROOT)} and "
                          f"{FULL_DATASETS.relative_to(ROOT)})")
    ap.add_argument("--only", nargs="+", metavar="NN", help="run only notebooks whose name starts with these")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME=VALUE",
                    help="extra parameter for the notebooks that declare it (VALUE parsed as JSON if it can be)")
    args = ap.parse_args(argv)
    extra = {}
    for item in args.param:
        if "=" not in item:
            ap.error(f"-p/--param: {item!r} is not NAME=VALUE")
        k, v = item.split("=", 1)
        extra[k.strip()] = _parse_value(v)
    dirs = [FIXTURES] if args.fixtures else args.datasets
    try:
        results = run_all(args.out, quick=args.quick, dataset_dirs=dirs, only=args.only, extra=extra)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    total = sum(r["seconds"] for r in results)
    bad = [r["name"] for r in results if not r["ok"]]
    print(f"[notebooks] {len(results) - len(bad)}/{len(results)} ok in {total:.1f} s; index: "
          f"{Path(args.out) / 'index.html'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
