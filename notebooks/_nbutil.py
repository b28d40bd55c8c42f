"""Plotting and display glue shared by the notebooks (no science here: that lives in the packages).

Everything in this module is about *showing* things: finding the dataset folders a notebook was given,
saying which parts need which dataset, drawing overlays and crops, saving figures and tables into the
notebook's output folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

NB_DIR = Path(__file__).resolve().parent
ROOT = NB_DIR.parent

__all__ = [
    "ROOT",
    "by_kind",
    "crop",
    "draw_tips",
    "find_datasets",
    "horizon_uv",
    "needs",
    "note",
    "record",
    "resolve",
    "save_table",
    "savefig",
    "setup",
    "show",
]


def resolve(p) -> Path:
    """A path given to a notebook: absolute, or relative to the repository root."""
    p = Path(p)
    return p if p.is_absolute() else (ROOT / p)


def find_datasets(dataset_dirs) -> tuple[list, list[str]]:
    """Open every dataset under ``dataset_dirs``.

    Each entry is a dataset folder (has ``metadata.json``) or a folder holding dataset folders.

    Returns
    -------
    datasets : list of vsaa.dataset.Dataset
        Sorted by kind then name; a name seen twice (fixture and full dataset) is kept once, first wins.
    problems : list of str
        Folders that do not exist or could not be opened, with the reason.
    """
    from vsaa.dataset import Dataset, DatasetError
    out, problems, seen = [], [], set()
    for d in dataset_dirs or []:
        d = resolve(d)
        if not d.is_dir():
            problems.append(f"{d}: not found")
            continue
        cands = [d] if (d / "metadata.json").is_file() else sorted(
            x for x in d.iterdir() if x.is_dir() and (x / "metadata.json").is_file())
        if not cands:
            problems.append(f"{d}: holds no dataset (no metadata.json)")
        for c in cands:
            if c.name in seen:
                continue
            try:
                ds = Dataset.open(c)
            except (DatasetError, KeyError, ValueError) as exc:
                problems.append(f"{c}: {exc}")
                continue
            seen.add(c.name)
            out.append(ds)
    out.sort(key=lambda ds: (ds.kind, ds.root.name))
    return out, problems


def by_kind(datasets, kind: str) -> list:
    return [d for d in datasets if d.kind == kind]


_OUT = {"dir": None}


def setup(out_dir) -> Path:
    """Create the notebook's output folder and set a compact matplotlib style."""
    import matplotlib as mpl
    out = resolve(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _OUT["dir"] = out
    mpl.rcParams.update({"figure.dpi": 90, "savefig.dpi": 110, "axes.grid": True, "grid.alpha": 0.3,
                         "font.size": 9, "legend.fontsize": 8, "figure.constrained_layout.use": True})
    pd.set_option("display.precision", 4)
    pd.set_option("display.max_colwidth", 120)
    return out


def savefig(fig, name: str):
    """Save ``fig`` as ``<out_dir>/<name>.png`` (and leave it for inline display)."""
    if _OUT["dir"] is not None:
        fig.savefig(_OUT["dir"] / f"{name}.png")
    return fig


def save_table(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """Save ``df`` as ``<out_dir>/<name>.csv`` and return it (for display)."""
    if _OUT["dir"] is not None:
        df.to_csv(_OUT["dir"] / f"{name}.csv", index=False)
    return df


def record(**values) -> None:
    """Merge key figures into ``<out_dir>/summary.json`` (read by the tests and the reports)."""
    if _OUT["dir"] is None:
        return
    path = _OUT["dir"] / "summary.json"
    data = json.loads(path.read_text()) if path.is_file() else {}

    def clean(v):
        if isinstance(v, (np.floating, float)):
            return None if not np.isfinite(v) else float(v)
        if isinstance(v, (np.integer,)):
            return int(v)
        if isinstance(v, (np.bool_,)):
            return bool(v)
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [clean(x) for x in v]
        return v
    data.update({k: clean(v) for k, v in values.items()})
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def note(text: str) -> None:
    """Display markdown."""
    from IPython.display import Markdown, display
    display(Markdown(text))


def show(df: pd.DataFrame, fmt: str = "{:.4g}") -> None:
    from IPython.display import display
    text = df.select_dtypes(exclude="number").columns
    display(df.style.format(fmt, subset=df.select_dtypes("number").columns, na_rep="")
            .set_properties(subset=text, **{"text-align": "left"}).hide(axis="index"))


_EXAMPLE_SCENARIO = {"encounter": "approach-1km", "sweep": "sweep-1km", "flyover": "flyover-sinusoidal",
                     "calibration": "calibration"}


def needs(kind: str, what: str, found: list, dataset_dirs) -> bool:
    """Say (in the output) whether the part ``what`` has a dataset of ``kind``; returns True if it has."""
    if found:
        note(f"**{what}** uses {kind} dataset(s): " + ", ".join(f"`{d.root.name}`" for d in found))
        return True
    base = kind.split()[0]
    example = _EXAMPLE_SCENARIO.get(base)
    how = (f" (e.g. `make dataset SCENARIO=datasets/{example}.toml`)" if example else "")
    note(f"> **{what} needs a rendered `{kind}` dataset**{how}, and none was found in "
         f"{[str(resolve(d)) for d in (dataset_dirs or [])]}. This part is skipped; nothing stands in for it.")
    return False


def crop(image, centre_uv, half_px: int):
    """Square crop of ``image`` around ``centre_uv``, clipped to the image.

    Returns
    -------
    patch : ndarray
    extent : (left, right, bottom, top) for ``imshow(extent=...)`` in image pixel coordinates
        (pixel-centre convention: pixel (i, j) covers [j - 0.5, j + 0.5]).
    """
    H, W = image.shape[:2]
    cu, cv = round(float(centre_uv[0])), round(float(centre_uv[1]))
    u0, u1 = max(0, cu - half_px), min(W, cu + half_px + 1)
    v0, v1 = max(0, cv - half_px), min(H, cv + half_px + 1)
    return image[v0:v1, u0:u1], (u0 - 0.5, u1 - 0.5, v1 - 0.5, v0 - 0.5)


def horizon_uv(camera, R_cam_from_world, n: int = 200) -> np.ndarray:
    """(M, 2) pixels of the true horizon (the vanishing line of the NED horizontal plane) inside the image.

    Points at infinity ``d = (cos t, sin t, 0)`` in the world, rotated into the camera and projected;
    only directions in front of the camera are kept.
    """
    t = np.linspace(-np.pi, np.pi, 4 * n)
    d = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], -1) @ np.asarray(R_cam_from_world).T
    front = d[:, 2] > 1e-6
    K = camera.K
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * d[:, 0] / d[:, 2] + K[0, 2]
        v = K[1, 1] * d[:, 1] / d[:, 2] + K[1, 2]
    W, H = camera.width_px, camera.height_px
    keep = front & (u > -0.5) & (u < W - 0.5) & (v > -0.5) & (v < H - 0.5)
    uv = np.stack([u[keep], v[keep]], -1)
    return uv[np.argsort(uv[:, 0])] if len(uv) else uv


def draw_tips(ax, row, *, label: bool = True, size: float = 60.0, prefix: str = "") -> None:
    """Ground-truth tips (left: +, right: x) and centroid (o) of a groundtruth row on ``ax``."""
    kw = {"s": size, "linewidths": 1.2}
    ax.scatter([row["left_u"]], [row["left_v"]], marker="+", c="lime", label=f"{prefix}left tip" if label else None, **kw)
    ax.scatter([row["right_u"]], [row["right_v"]], marker="x", c="red", label=f"{prefix}right tip" if label else None, **kw)
    ax.scatter([row["centroid_u"]], [row["centroid_v"]], marker="o", facecolors="none", edgecolors="yellow",
               label=f"{prefix}centroid" if label else None, **kw)
