"""Thesis 1.1 and 1.2 studies on pure geometry (SPEC §8): CSV tables and PNG figures.

Every study returns pandas DataFrames and writes them with a ``summary.csv`` that puts the booklet's
statement next to our figure. The 1.3 study (rendered frames) lives in :mod:`.study13`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.camera import Camera, preset
from vsaa.conventions import fold_line_angle_deg

from .alpha import estimate_alpha
from .geometry import CESSNA_SPAN_M, project_wing

__all__ = [
    "BOOKLET",
    "StudyOptions",
    "rounding_bound",
    "run_geometry_studies",
    "spec_vectors",
    "study_exact",
    "study_rounded",
    "write_csv",
]

log = logging.getLogger(__name__)

BOOKLET = {
    "1.1": "the accuracy of the algorithm in pure simulations when there is no noise or rounding to "
           "coordinates added is comparable with the numerical precision",
    "1.2_elevation": "the closer the intruder is to the horizontal (y) axis the bigger the error of the alpha",
    "1.2_distance": "the bigger the distance along the x axis the smaller the intruder is in the image, "
                    "therefore the spatial discretization gives higher error value",
    "1.2_azimuth": "the azimuth angle has technically no effect on the accuracy",
    "1.2_size": "the size of intruder in the image plane is between 15 and 20 pixels, depending on the "
                "rotation angle and the position (1 km, 1920x1080, 50 deg, 11 m)",
    "1.2_bound": "with these calculations [rounded projections of an 11 m segment] the lower bound of the "
                 "error is approximated",
}


@dataclass(frozen=True, kw_only=True)
class StudyOptions:
    """Grid of the geometry studies.

    Parameters
    ----------
    camera : str
        Camera preset (default the thesis' ``hd1080_50``).
    span_m : float
        Wingspan (Cessna 172: 11 m).
    distance_m : float
        The thesis' distance along the (horizontal) optical axis, 1 km.
    quick : bool
        Coarse grids (runs in seconds).
    phases : int
        Sub-pixel placements averaged per cell in the rounded studies (tiny azimuth/elevation offsets,
        so a cell's figure is not one draw of the rounding lottery).
    seed : int
    """

    camera: str = "hd1080_50"
    span_m: float = CESSNA_SPAN_M
    distance_m: float = 1000.0
    quick: bool = False
    phases: int = 16
    seed: int = 0

    def __post_init__(self):
        preset(self.camera)
        if not self.span_m > 0 or not self.distance_m > 0:
            raise ValueError(f"span_m, distance_m: {self.span_m!r}, {self.distance_m!r}; expected > 0")
        if not (isinstance(self.phases, int) and self.phases >= 1):
            raise ValueError(f"phases: {self.phases!r} is not allowed; expected an integer >= 1")


def _alpha_grid(quick):
    return np.arange(-85.0, 86.0, 17.0 if quick else 5.0)


def write_csv(df: pd.DataFrame, path: Path) -> Path:
    """Write atomically (temporary file, then rename)."""
    from vsaa.dataset import atomic_write_text

    path = Path(path)
    # A unique temporary name beside the target, removed on failure (a fixed OUT.tmp leaked and collided).
    atomic_write_text(path, df.to_csv(index=False, float_format="%.10g"))
    return path


def study_exact(opts: StudyOptions) -> pd.DataFrame:
    """Thesis 1.1: exact projections over alpha x distance x elevation x azimuth.

    Returns
    -------
    DataFrame with one row per case: alpha_true_deg, distance_m, elevation_deg, azimuth_deg,
    alpha_deg, error_deg, estimable.
    """
    cam = preset(opts.camera)
    q = opts.quick
    al = _alpha_grid(q)
    dist = np.array([100.0, 1000.0, 5000.0]) if q else np.array([50.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0])
    el = np.array([-10.0, 1.0, 10.0]) if q else np.array([-20.0, -10.0, -5.0, -1.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0])
    az = np.array([-20.0, 0.0, 20.0]) if q else np.array([-24.0, -15.0, -5.0, 0.0, 5.0, 15.0, 24.0])
    A, D, E, Z = (x.ravel() for x in np.meshgrid(al, dist, el, az, indexing="ij"))
    r, l, c, _ = project_wing(cam, A, D, E, Z, span_m=opts.span_m)
    res = estimate_alpha(r, l, c, cam.K)
    err = fold_line_angle_deg(res.alpha_deg - A)
    return pd.DataFrame({"alpha_true_deg": A, "distance_m": D, "elevation_deg": E, "azimuth_deg": Z,
                         "alpha_deg": res.alpha_deg, "error_deg": err, "estimable": res.estimable})


def _rounded_cells(cam, opts, alpha, dist, el, az, rng):
    """Mean/p90 |error| over alpha and sub-pixel phases for each (dist, el, az) cell; (M,) arrays in."""
    P = opts.phases
    # tiny offsets (< 1 px) of the midpoint direction randomise the rounding phase
    pix_deg = np.degrees(np.arctan(1.0 / cam.fx_px))
    d_el = rng.uniform(-0.5, 0.5, P) * pix_deg
    d_az = rng.uniform(-0.5, 0.5, P) * pix_deg
    M, NA = len(dist), len(alpha)
    A = np.broadcast_to(alpha[None, :, None], (M, NA, P)).ravel()
    D = np.broadcast_to(dist[:, None, None], (M, NA, P)).ravel()
    E = (el[:, None, None] + d_el[None, None, :] * (P > 1)).repeat(NA, 1).ravel()
    Z = (az[:, None, None] + d_az[None, None, :] * (P > 1)).repeat(NA, 1).ravel()
    r, l, c, inim = project_wing(cam, A, D, E, Z, span_m=opts.span_m)
    res = estimate_alpha(np.round(r), np.round(l), np.round(c), cam.K)
    err = np.abs(fold_line_angle_deg(res.alpha_deg - A)).reshape(M, NA * P)
    est = res.estimable.reshape(M, NA * P)
    span = np.hypot(*(r - l).T).reshape(M, NA * P)
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(np.where(est, err, np.nan), 1)
        p90 = np.nanpercentile(np.where(est, err, np.nan), 90, axis=1)
    return {"mean_abs_error_deg": mean, "p90_abs_error_deg": p90,
            "max_abs_error_deg": np.nanmax(np.where(est, err, np.nan), 1),
            "estimable_fraction": est.mean(1), "span_px_min": span.min(1), "span_px_max": span.max(1),
            "in_image_fraction": inim.reshape(M, NA * P).mean(1)}


def study_rounded(opts: StudyOptions):
    """Thesis 1.2: rounded pixels; error maps distance x elevation and azimuth x elevation.

    Returns
    -------
    dist_el, az_el : DataFrame
        One row per cell with mean/p90/max |alpha error| over alpha in [-85, 85] and the sub-pixel
        phases, the estimable fraction and the intruder's span in pixels (min, max).
    """
    cam = preset(opts.camera)
    rng = np.random.default_rng(opts.seed)
    q = opts.quick
    al = _alpha_grid(q)
    el = np.array([0.5, 1.0, 2.0, 5.0, 10.0]) if q else np.array([0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0])
    dist = np.array([500.0, 1000.0, 2000.0]) if q else np.array([250.0, 500.0, 750.0, 1000.0, 1250.0, 1500.0, 2000.0, 2500.0, 3000.0])
    az = np.array([-20.0, 0.0, 20.0]) if q else np.array([-24.0, -20.0, -15.0, -10.0, -5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 24.0])
    Dg, Eg = (x.ravel() for x in np.meshgrid(dist, el, indexing="ij"))
    cells = _rounded_cells(cam, opts, al, Dg, Eg, np.full(Dg.shape, 10.0), rng)
    dist_el = pd.DataFrame({"distance_m": Dg, "elevation_deg": Eg, "azimuth_deg": 10.0, **cells})
    Zg, Eg2 = (x.ravel() for x in np.meshgrid(az, el, indexing="ij"))
    cells = _rounded_cells(cam, opts, al, np.full(Zg.shape, opts.distance_m), Eg2, Zg, rng)
    az_el = pd.DataFrame({"azimuth_deg": Zg, "elevation_deg": Eg2, "distance_m": opts.distance_m, **cells})
    return dist_el, az_el


def rounding_bound(cam: Camera, alpha_deg, distance_m, elevation_deg, azimuth_deg, *, span_m=CESSNA_SPAN_M,
                   phases: int = 64, seed: int = 0) -> pd.DataFrame:
    """The "lower bound" of thesis 1.2: |alpha error| from rounding only, per alpha, over sub-pixel phases.

    Parameters
    ----------
    alpha_deg : (NA,) array_like
    distance_m, elevation_deg, azimuth_deg : float
    phases : int
        Random sub-pixel placements of the midpoint.

    Returns
    -------
    DataFrame: alpha_true_deg, mean_abs_error_deg, median_abs_error_deg, p90_abs_error_deg, span_px.
    """
    al = np.atleast_1d(np.asarray(alpha_deg, dtype=np.float64))
    rng = np.random.default_rng(seed)
    pix_deg = np.degrees(np.arctan(1.0 / cam.fx_px))
    d_el = rng.uniform(-0.5, 0.5, phases) * pix_deg
    d_az = rng.uniform(-0.5, 0.5, phases) * pix_deg
    A = np.repeat(al, phases)
    E = elevation_deg + np.tile(d_el, len(al))
    Z = azimuth_deg + np.tile(d_az, len(al))
    r, l, c, _ = project_wing(cam, A, distance_m, E, Z, span_m=span_m)
    res = estimate_alpha(np.round(r), np.round(l), np.round(c), cam.K)
    err = np.abs(fold_line_angle_deg(res.alpha_deg - A)).reshape(len(al), phases)
    span = np.hypot(*(r - l).T).reshape(len(al), phases)
    return pd.DataFrame({"alpha_true_deg": al, "distance_m": distance_m, "elevation_deg": elevation_deg,
                         "mean_abs_error_deg": np.nanmean(err, 1), "median_abs_error_deg": np.nanmedian(err, 1),
                         "p90_abs_error_deg": np.nanpercentile(err, 90, axis=1),
                         "estimable_fraction": np.isfinite(err).mean(1), "span_px": span.mean(1)})


def spec_vectors() -> pd.DataFrame:
    """SPEC §7.1 test vectors on the preset's pixel grid and on the half-pixel-shifted grid."""
    rows = []
    cams = {"hd1080_50 (cx=(W-1)/2)": preset("hd1080_50"),
            "hd1080_50 with cx=W/2, cy=H/2": Camera(width_px=1920, height_px=1080, hfov_deg=50.0,
                                                    cx_px=960.0, cy_px=540.0)}
    for name, cam in cams.items():
        for al, d, el, spec in [(30.0, 1000.0, 5.0, "~29.4"), (30.0, 1000.0, 2.0, "0 (one row)"),
                                (60.0, 1000.0, 5.0, "~62.0")]:
            r, l, c, _ = project_wing(cam, al, d, el, 10.0)
            ex = estimate_alpha(r, l, c, cam.K)
            ro = estimate_alpha(np.round(r), np.round(l), np.round(c), cam.K)
            rows.append({"grid": name, "alpha_true_deg": al, "distance_m": d, "elevation_deg": el,
                         "azimuth_deg": 10.0, "spec_rounded_deg": spec, "rounded_alpha_deg": ro.alpha_deg[0],
                         "exact_error_deg": ex.alpha_deg[0] - al,
                         "tip_rows": f"{np.round(r)[0, 1]:.0f}/{np.round(l)[0, 1]:.0f}"})
    return pd.DataFrame(rows)


def _plots(out: Path, exact: pd.DataFrame, dist_el: pd.DataFrame, az_el: pd.DataFrame, bound: pd.DataFrame):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for d, g in exact.groupby("distance_m"):
        gg = g.groupby("alpha_true_deg")["error_deg"].apply(lambda e: np.max(np.abs(e)))
        ax.semilogy(gg.index, np.maximum(gg.values, 1e-17), marker=".", label=f"{d:g} m")
    ax.set(xlabel="alpha_true (deg)", ylabel="max |alpha error| (deg)",
           title="1.1 exact projections (max over elevation, azimuth)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(out / "fig_1_1_exact.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    for name, df, xcol in [("dist_el", dist_el, "distance_m"), ("az_el", az_el, "azimuth_deg")]:
        piv = df.pivot(index="elevation_deg", columns=xcol, values="mean_abs_error_deg")
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        im = ax.imshow(np.log10(piv.values), origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(piv.columns)), [f"{x:g}" for x in piv.columns], fontsize=7)
        ax.set_yticks(range(len(piv.index)), [f"{y:g}" for y in piv.index], fontsize=7)
        for (i, j), v in np.ndenumerate(piv.values):
            ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=6, color="w")
        ax.set(xlabel=xcol, ylabel="elevation (deg)",
               title=f"1.2 rounded pixels: mean |alpha error| (deg), {name.replace('_', ' x ')}")
        fig.colorbar(im, ax=ax, label="log10 deg")
        fig.tight_layout()
        files.append(out / f"fig_1_2_{name}.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for d, g in bound.groupby("distance_m"):
        ax.plot(g["alpha_true_deg"], g["mean_abs_error_deg"], marker=".", label=f"{d:g} m")
    ax.set(xlabel="alpha_true (deg)", ylabel="mean |alpha error| (deg)", yscale="log",
           title=f"1.2 lower bound (rounding), elevation {bound['elevation_deg'].iloc[0]:g} deg")
    ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(out / "fig_1_2_bound.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


def run_geometry_studies(out_dir, opts: StudyOptions | None = None, *, plots: bool = True) -> dict:
    """Run 1.1 and 1.2 and write ``table_*.csv``, ``fig_*.png`` and ``summary.csv`` under ``out_dir``.

    Returns
    -------
    dict name -> DataFrame (``summary`` included).
    """
    opts = opts or StudyOptions()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cam = preset(opts.camera)
    exact = study_exact(opts)
    dist_el, az_el = study_rounded(opts)
    al = _alpha_grid(opts.quick)
    dists = [500.0, 1000.0, 2000.0] if opts.quick else [500.0, 1000.0, 1500.0, 2000.0, 3000.0]
    bound = pd.concat([rounding_bound(cam, al, d, 5.0, 10.0, span_m=opts.span_m,
                                      phases=16 if opts.quick else 128, seed=opts.seed) for d in dists])
    vec = spec_vectors()
    tables = {"table_1_1_exact": exact, "table_1_2_dist_el": dist_el, "table_1_2_az_el": az_el,
              "table_1_2_bound": bound, "table_spec_vectors": vec}

    # --- summary: booklet statement next to our figure -------------------------------------------
    e = np.abs(exact["error_deg"])
    rows = [{"claim": "1.1", "booklet": BOOKLET["1.1"],
             "ours": f"max |alpha error| {e.max():.2e} deg, median {e.median():.1e} deg over {len(exact)} "
                     f"exact cases (alpha x distance x elevation x azimuth); "
                     f"{(~exact['estimable']).sum()} not estimable",
             "value": float(e.max()), "unit": "deg", "agrees": bool(e.max() < 1e-9)}]
    de = dist_el.pivot(index="elevation_deg", columns="distance_m", values="mean_abs_error_deg")
    lo_el, hi_el = de.index.min(), de.index.max()
    at1k = dist_el[dist_el.distance_m == 1000.0] if (dist_el.distance_m == 1000.0).any() else dist_el
    m_lo = at1k[at1k.elevation_deg == lo_el]["mean_abs_error_deg"].iloc[0]
    m_hi = at1k[at1k.elevation_deg == hi_el]["mean_abs_error_deg"].iloc[0]
    rows.append({"claim": "1.2 elevation", "booklet": BOOKLET["1.2_elevation"],
                 "ours": f"at 1 km mean |error| {m_lo:.2f} deg at elevation {lo_el:g} deg vs {m_hi:.3f} deg at "
                         f"{hi_el:g} deg (x{m_lo / m_hi:.0f})", "value": float(m_lo / m_hi), "unit": "ratio",
                 "agrees": bool(m_lo > m_hi)})
    mono = np.mean(np.diff(de.values, axis=1) >= -1e-12)
    d_lo, d_hi = de.columns.min(), de.columns.max()
    el5 = 5.0 if 5.0 in de.index else de.index[len(de.index) // 2]
    rows.append({"claim": "1.2 distance", "booklet": BOOKLET["1.2_distance"],
                 "ours": f"at elevation {el5:g} deg mean |error| {de.loc[el5, d_lo]:.3f} deg at {d_lo:g} m vs "
                         f"{de.loc[el5, d_hi]:.3f} deg at {d_hi:g} m; error grows with distance in "
                         f"{100 * mono:.0f}% of adjacent cells", "value": float(de.loc[el5, d_hi] / de.loc[el5, d_lo]),
                 "unit": "ratio", "agrees": bool(de.loc[el5, d_hi] > de.loc[el5, d_lo])})
    # "proximity to the horizontal plane matters more at larger distance"
    g_near = de.iloc[0] / de.iloc[-1]
    rows.append({"claim": "1.2 elevation x distance", "booklet": "the proximity to y has a greater effect on the "
                 "error than in the smaller distance case",
                 "ours": f"error ratio low/high elevation {g_near[d_lo]:.0f} at {d_lo:g} m vs {g_near[d_hi]:.0f} "
                         f"at {d_hi:g} m", "value": float(g_near[d_hi] / g_near[d_lo]), "unit": "ratio",
                 "agrees": None})
    ae = az_el.pivot(index="elevation_deg", columns="azimuth_deg", values="mean_abs_error_deg")
    spread_az = float(np.median((ae.max(axis=1) - ae.min(axis=1)) / ae.mean(axis=1)))
    spread_el = float((ae.mean(axis=1).max() - ae.mean(axis=1).min()) / ae.mean(axis=1).mean())
    rows.append({"claim": "1.2 azimuth", "booklet": BOOKLET["1.2_azimuth"],
                 "ours": f"at 1 km the relative spread of the error across azimuth is {100 * spread_az:.0f}% "
                         f"(median over elevations) vs {100 * spread_el:.0f}% across elevation",
                 "value": spread_az, "unit": "relative spread", "agrees": bool(spread_az < spread_el)})
    s1k = az_el
    rows.append({"claim": "1.2 size", "booklet": BOOKLET["1.2_size"],
                 "ours": f"span {s1k.span_px_min.min():.1f}-{s1k.span_px_max.max():.1f} px at 1 km over "
                         f"alpha in [-85, 85] and the azimuth/elevation grid (fx = {cam.fx_px:.1f} px: "
                         f"11 m at 1 km broadside is {cam.fx_px * opts.span_m / opts.distance_m:.1f} px)",
                 "value": float(s1k.span_px_max.max()), "unit": "px", "agrees": None})
    b1k = bound[bound.distance_m == 1000.0] if (bound.distance_m == 1000.0).any() else bound
    mid = b1k[np.abs(b1k.alpha_true_deg) <= 60]
    rows.append({"claim": "1.2 lower bound", "booklet": BOOKLET["1.2_bound"],
                 "ours": f"at 1 km, elevation 5 deg: mean |error| from rounding {mid.mean_abs_error_deg.mean():.2f} "
                         f"deg for |alpha| <= 60, up to {b1k.mean_abs_error_deg.max():.2f} deg near +-85",
                 "value": float(mid.mean_abs_error_deg.mean()), "unit": "deg", "agrees": None})
    v = vec
    rows.append({"claim": "SPEC 7.1 vectors", "booklet": "(30, 1000 m, 5) -> ~29.4; (30, 1000 m, 2) -> 0; "
                 "(60, 1000 m, 5) -> ~62.0 (rounded)",
                 "ours": "; ".join(f"{g}: " + ", ".join(f"{a:.2f}" for a in gg.rounded_alpha_deg)
                                   for g, gg in v.groupby("grid", sort=False)),
                 "value": np.nan, "unit": "deg", "agrees": None})
    summary = pd.DataFrame(rows)
    tables["summary_1_1_1_2"] = summary
    # the small tables carry the booklet's statement beside our numbers
    dist_el["booklet"] = BOOKLET["1.2_elevation"] + "; " + BOOKLET["1.2_distance"]
    az_el["booklet"] = BOOKLET["1.2_azimuth"]
    bound["booklet"] = BOOKLET["1.2_bound"]
    vec["booklet"] = "SPEC 7.1 test vectors"
    for name, df in tables.items():
        write_csv(df, out / f"{name}.csv")
    if plots:
        _plots(out, exact, dist_el, az_el, bound)
    return tables
