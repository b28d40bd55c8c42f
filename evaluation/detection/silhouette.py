"""How much wing a camera sees: the wing's cross-section in a frame, nose-on against tail-on.

The chain reads 0.55-0.6 of the span on the suite's two overtakings and 0.93-1.15 elsewhere (detection README,
"Seen from behind"). The reason is in the aircraft, not the window: in level flight the wing meets the air at a
positive angle, so from ahead and a little below the camera sees its shaded underside, and from behind and below
only its thin trailing edge. :func:`wing_cross_section` measures that in a rendered frame: at points along the true
wing line (from the ground truth's tips), the profile across the wing, its thickness above the frame's noise and
its contrast. ``python -m evaluation.detection.silhouette NOSE_DIR TAIL_DIR`` (``make detect-silhouette``)
renders nothing; it compares two rendered datasets of one frame each, e.g. ``datasets/wing-silhouette-nose.toml``
and ``datasets/wing-silhouette-tail.toml``: the c172p at 400 m, 3.6 deg above, through a 4-deg camera.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["compare", "wing_cross_section"]

#: Points along the wing, as fractions of the half-span from the tips' midpoint (both wings), clear of the
#: fuselage and the struts' roots.
DEFAULT_FRACTIONS = (-0.8, -0.6, -0.4, 0.4, 0.6, 0.8)


def wing_cross_section(image, left_uv, right_uv, *, fractions=DEFAULT_FRACTIONS, half_width_px: int = 12,
                       k: float = 3.0) -> pd.DataFrame:
    """The wing's profile across its line at points along it.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        A frame (grey levels; colour is averaged).
    left_uv, right_uv : (2,) array_like
        The true wingtips (pixels).
    fractions : sequence of float
        Where along the wing, in fractions of the half-span from the tips' midpoint (in (-1, 1)).
    half_width_px : int
        The profile runs this many pixels either side of the wing line (> 2).
    k : float
        A pixel is wing where it differs from the profile's median by more than ``k`` times its noise (the
        scaled MAD of the profile's outer thirds).

    Returns
    -------
    DataFrame
        Per fraction: ``fraction, u_px, v_px, thickness_px`` (pixels above the noise across the wing:
        (the run of pixels above the noise around the largest difference; 0 when that is within it),
        ``contrast_grey`` (the largest difference from the median, signed), ``noise_grey``.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    if img.ndim != 2:
        raise ValueError(f"image: shape {np.shape(image)} is not allowed; expected (H, W) or (H, W, 3)")
    a, b = np.asarray(left_uv, dtype=np.float64).reshape(2), np.asarray(right_uv, dtype=np.float64).reshape(2)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))) or np.hypot(*(b - a)) < 2.0:
        raise ValueError(f"left_uv, right_uv: {tuple(a)}, {tuple(b)}; expected two finite tips >= 2 px apart")
    if not (isinstance(half_width_px, int) and half_width_px > 2):
        raise ValueError(f"half_width_px: {half_width_px!r} is not allowed; expected an integer > 2")
    fr = np.asarray(fractions, dtype=np.float64)
    if fr.ndim != 1 or not len(fr) or np.any(np.abs(fr) >= 1):
        raise ValueError(f"fractions: {fractions!r} is not allowed; expected fractions of the half-span in (-1, 1)")
    mid, half = (a + b) / 2, (b - a) / 2
    along = half / np.linalg.norm(half)
    across = np.array([-along[1], along[0]])
    t = np.arange(-half_width_px, half_width_px + 1, dtype=np.float64)
    H, W = img.shape
    rows = []
    for f in fr:
        p0 = mid + f * half
        uu, vv = np.rint(p0[0] + t * across[0]).astype(int), np.rint(p0[1] + t * across[1]).astype(int)
        ok = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
        prof = np.where(ok, img[np.clip(vv, 0, H - 1), np.clip(uu, 0, W - 1)], np.nan)
        outer = np.concatenate([prof[: len(t) // 3], prof[-(len(t) // 3):]])
        outer = outer[np.isfinite(outer)]
        med = float(np.median(outer)) if len(outer) else np.nan
        noise = float(1.4826 * np.median(np.abs(outer - med))) if len(outer) else np.nan
        d = prof - med
        i = int(np.nanargmax(np.abs(d))) if np.isfinite(d).any() else 0
        above = np.abs(np.nan_to_num(d)) > k * max(noise, 0.5)
        # the wing: the run of pixels above the noise around the profile's extreme (a noise pixel apart is not)
        lo, hi = i, i
        while above[i] and lo > 0 and above[lo - 1]:
            lo -= 1
        while above[i] and hi < len(d) - 1 and above[hi + 1]:
            hi += 1
        thick = int(hi - lo + 1) if above[i] else 0
        rows.append({"fraction": float(f), "u_px": float(p0[0]), "v_px": float(p0[1]), "thickness_px": thick,
                     "contrast_grey": float(d[i]), "noise_grey": noise})
    return pd.DataFrame(rows)


def compare(dirs: dict) -> pd.DataFrame:
    """:func:`wing_cross_section` on the first frame of each dataset (``{label: dataset folder}``), with the
    thickness in metres at the intruder's range (pixels x range / fx)."""
    from vsaa.dataset import Dataset

    out = []
    for label, d in dirs.items():
        ds = Dataset.open(d)
        g = ds.groundtruth.sort_values("frame").iloc[0]
        img = ds.read_frame(int(g["frame"]))
        t = wing_cross_section(img, (g["left_u"], g["left_v"]), (g["right_u"], g["right_v"]))
        m_per_px = float(g["range_m"]) / ds.camera.fx_px
        out.append(t.assign(view=label, range_m=float(g["range_m"]), span_px=float(g["span_px"]),
                            thickness_m=t["thickness_px"] * m_per_px))
    return pd.concat(out, ignore_index=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evaluation.detection.silhouette",
                                 description="the wing's cross-section, nose-on against tail-on (one frame each)")
    ap.add_argument("nose", type=Path, help="a rendered dataset seen from ahead")
    ap.add_argument("tail", type=Path, help="a rendered dataset seen from behind")
    ap.add_argument("--out", type=Path, default=None, help="also write the table (CSV) here")
    a = ap.parse_args(argv)
    try:
        tab = compare({"nose": a.nose, "tail": a.tail})
    except (ValueError, OSError) as exc:
        print(f"python -m evaluation.detection.silhouette: error: {exc}", file=sys.stderr)
        return 2
    cols = ["view", "fraction", "thickness_px", "thickness_m", "contrast_grey", "noise_grey", "span_px", "range_m"]
    print(tab[cols].round(3).to_string(index=False))
    summ = tab.groupby("view").agg(thickness_m=("thickness_m", "median"), contrast_grey=("contrast_grey", "median"))
    print(summ.round(3).to_string())
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        tab.to_csv(a.out, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
