"""Thesis 1: wingtip extraction and the relative direction angle alpha (SPEC §7.1, §7.2, §8).

Modules
-------
alpha
    The direction-angle estimator [reconstructed] (vectorised over frames).
geometry
    Synthetic wing geometry for the pure-geometry studies (thesis 1.1, 1.2).
wingtips
    Wingtip extraction from rendered frames (thesis 1.3).
io
    Reading datasets, wingtip CSVs and label CSVs.
studies
    The thesis 1.1-1.3 studies (CSV tables + PNG figures).
cli
    ``vsaa wingtips``, ``vsaa direction``, ``vsaa direction-study``.
"""

from .alpha import DirectionOptions, DirectionResult, estimate_alpha, level_from_cam_rotation

__all__ = ["DirectionOptions", "DirectionResult", "estimate_alpha", "level_from_cam_rotation"]
