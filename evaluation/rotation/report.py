"""``table1.md``: our Table 1 beside the booklet's, the thesis 2.1-2.4 claims, the sensitivity run."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .cost import multiplications

__all__ = ["BOOKLET_TABLE1", "claims", "sensitivity_markdown", "table1_markdown"]

# Booklet Table 1: roll error, CPAR = 0.093 deg/px camera (units not stated; degrees fit).
BOOKLET_TABLE1 = {
    "exact": {"five_point": 3.2e-11, "eight_point": 2.1e-3, "homography": 5.1e-2, "mlesac": 1.3e-3},
    "subpixel": {"five_point": 1.2e-1, "eight_point": 1.1e-2, "homography": 7.2e-2, "mlesac": 2.0e-3},
    "rounded": {"five_point": 9.4e-2, "eight_point": 5.5e-1, "homography": 1.2e-1, "mlesac": 3.2e-1},
}
_LABEL = {"exact": "absolute precision", "subpixel": "subpixel", "rounded": "pixelized"}
THESIS_SOLVERS = ("five_point", "eight_point", "homography", "mlesac")


def _cell_means(summary, *, condition, step=1, cpar=None, axis="roll", stat="mean_deg"):
    s = summary[(summary["condition"] == condition) & (summary["step"] == step) & (summary["axis"] == axis)]
    if cpar is not None:
        s = s[np.isclose(s["cpar_deg_px"], cpar)]
    return s.groupby("solver")[stat].mean()  # pooled over paths (equal pair counts)


def table1_cpar(summary, target=0.093):
    c = np.sort(summary["cpar_deg_px"].unique())
    return float(c[np.argmin(np.abs(c - target))])


def table1_markdown(summary: pd.DataFrame, *, axis="roll", title="") -> str:
    cpar = table1_cpar(summary)
    lines = [title or f"Mean |{axis}| error (deg), step 1, CPAR {cpar:.4f} deg/px, both paths pooled: "
             "**ours** / booklet", "",
             "| condition | " + " | ".join(THESIS_SOLVERS) + " | homography_decomp (variant) |",
             "| --- |" + " --- |" * (len(THESIS_SOLVERS) + 1)]
    for cond, ref in BOOKLET_TABLE1.items():
        m = _cell_means(summary, condition=cond, cpar=cpar, axis=axis)
        if m.empty:
            continue
        cells = [f"**{m.get(s, np.nan):.2g}** / {ref[s]:.2g}" for s in THESIS_SOLVERS]
        cells.append(f"**{m.get('homography_decomp', np.nan):.2g}** / -")
        lines.append(f"| {_LABEL[cond]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _px(summary, condition, cpar, step=1):
    """Mean error over the three axes in units of CPAR (pixels), per solver."""
    s = summary[(summary["condition"] == condition) & (summary["step"] == step)
                & np.isclose(summary["cpar_deg_px"], cpar)]
    return s.groupby("solver")["mean_deg"].mean() / cpar


def claims(summary: pd.DataFrame, n_points_typical: int) -> list[tuple[str, bool | None, str]]:
    """(claim, reproduced, deciding figure) for thesis 2.1-2.4, split into the booklet's separate
    statements; 'px' is the mean error over roll/pitch/yaw divided by the CPAR (step 1, Table 1 camera).
    """
    cpar = table1_cpar(summary)
    out = []
    conds = set(summary["condition"])
    sol = [s for s in THESIS_SOLVERS if s in set(summary["solver"])]

    def figs(x):
        return ", ".join(f"{s} {x[s]:.2g} px" for s in sol)

    if "exact" in conds:
        e = _px(summary, "exact", cpar)
        f = f"exact, step 1, CPAR {cpar:.4f}: {figs(e)}"
        out.append(("2.1a exact points: five point error close to numerical precision (< 1e-6 px)",
                    bool(e["five_point"] < 1e-6), f))
        out.append(("2.1b exact points: five point the best of the four", bool(e[sol].idxmin() == "five_point"), f))
        out.append(("2.1c exact points: 8-point and MLESAC at least an order of magnitude below a pixel",
                    bool(e["eight_point"] < 0.1 and e["mlesac"] < 0.1), f))
        out.append(("2.1d exact points: homography below a pixel", bool(e["homography"] < 1), f))
        steps = sorted(summary["step"].unique())
        if len(steps) > 1:
            sub = summary[(summary["condition"] == "exact") & (summary["axis"] == "pitch")
                          & np.isclose(summary["cpar_deg_px"], cpar)]
            piv = sub.groupby(["solver", "step"])["mean_deg"].mean().unstack()
            grow = {k: bool(np.all(np.diff(piv.loc[k].values) > 0)) for k in sol if k in piv.index}
            ok = all(grow[k] for k in ("eight_point", "homography", "mlesac") if k in grow)
            fig = "; ".join(f"{k}: " + " -> ".join(f"{v:.2g}" for v in piv.loc[k].values) for k in sol)
            out.append(((f"2.2 exact points: pitch error grows with the frame step (steps {steps}) for all but the "
                        "five point"), ok, f"mean abs pitch error, deg, per step: {fig}"))
    if {"subpixel", "rounded"} <= conds:
        sp, rd = _px(summary, "subpixel", cpar), _px(summary, "rounded", cpar)
        benefit = {s: bool(sp[s] < rd[s]) for s in sol}
        fig = ", ".join(f"{s} {sp[s]:.2g} vs {rd[s]:.2g} px" for s in sol)
        out.append(("2.3a 8-point, MLESAC and homography benefit from subpixel (0.5 px Gaussian) over rounded points",
                    all(benefit[s] for s in ("eight_point", "mlesac", "homography")), f"subpixel vs rounded: {fig}"))
        out.append(("2.3b the five point does not benefit", not benefit["five_point"], f"subpixel vs rounded: {fig}"))
    if {"rounded", "rounded_noisy"} <= conds:
        rd, rn = _px(summary, "rounded", cpar), _px(summary, "rounded_noisy", cpar)
        both = (rd + rn) / 2
        fig = ", ".join(f"{s} {rd[s]:.2g}/{rn[s]:.2g} px" for s in sol)
        f = f"rounded/rounded_noisy: {fig}"
        out.append(("2.4a rounded and rounded+noisy: five point the best", bool(both[sol].idxmin() == "five_point"), f))
        out.append(("2.4b five point mean error around 1 px (0.5-2 px)", bool(0.5 <= both["five_point"] <= 2.0), f))
        out.append(("2.4c homography almost as good, around 1.5 px (<= 2.5 px and <= 2x the five point)",
                    bool(both["homography"] <= 2.5 and both["homography"] <= 2 * both["five_point"]), f))
        if "exact" in conds:
            ex = _px(summary, "exact", cpar)
            growth = {s: rd[s] - ex[s] for s in sol}
            out.append(("2.4d pixelization affects the homography less than the others",
                        bool(min(growth, key=growth.get) == "homography"),
                        "rounded minus exact: " + ", ".join(f"{s} {growth[s]:+.2g} px" for s in sol)))
        ratio = multiplications("five_point", n_points_typical) / multiplications("homography", n_points_typical)
        out.append(("2.4e homography needs ~2 orders of magnitude fewer multiplications than the five point",
                    bool(50 <= ratio), f"analytic count at N={n_points_typical}: {ratio:.0f}x"))
    return out


def sensitivity_markdown(sens: pd.DataFrame) -> str:
    """Roll error (mean, deg) per unknown set-up value, for exact and rounded points at step 1."""
    if sens is None or sens.empty:
        return "(no sensitivity run)"
    lines = ["| parameter | value | condition | " + " | ".join(THESIS_SOLVERS) + " |",
             "| --- | --- | --- |" + " --- |" * len(THESIS_SOLVERS)]
    for (p, v, c), g in sens.groupby(["parameter", "value", "condition"], sort=False):
        m = g[g["axis"] == "roll"].groupby("solver")["mean_deg"].mean()
        lines.append(f"| {p} | {v} | {c} | " + " | ".join(f"{m.get(s, np.nan):.2g}" for s in THESIS_SOLVERS) + " |")
    return "\n".join(lines)


def write_table1(path, summary, sens, *, options_text, runtime_s, n_points_typical):
    parts = ["# Thesis 2: camera rotation error study (our Table 1 beside the booklet's)", "",
             options_text, f"Run time: {runtime_s:.0f} s.", "",
             "## Table 1 (roll = rotation about the nose, body x)", "", table1_markdown(summary, axis="roll"), "",
             "## Table 1, other reading (roll = rotation about the camera x axis, i.e. our pitch)", "",
             table1_markdown(summary, axis="pitch",
                             title=f"Mean |pitch| error (deg), step 1, CPAR {table1_cpar(summary):.4f}: **ours** / "
                                   "booklet's roll"), "",
             "## Claims", "", "| claim | reproduced | deciding figure |", "| --- | --- | --- |"]
    for text, ok, fig in claims(summary, n_points_typical):
        parts.append(f"| {text} | {'yes' if ok else ('n/a' if ok is None else 'no')} | {fig} |")
    parts += ["", "## Sensitivity to the unknown set-up values (mean |roll| deg, step 1, sinusoidal path)", "",
              ("Each row changes one value from the defaults; `euler_frame=camera` takes Euler angles of the "
              "camera-frame rotation (the booklet's \"roll\" then is the rotation about camera x)."), "",
              sensitivity_markdown(sens), ""]
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(parts))
