"""Intruder tracking EKF and collision risk from monocular measurements (SPEC §7.3) [reconstructed].

Modules
-------
ekf
    :class:`IntruderEKF` (filterpy vocabulary: x, P, F, Q, H, R, predict/update), measurement model and
    analytic Jacobians, initialisation from one measurement, alpha as prior / measurement, optional
    wingspan state, optional iterated update.
track
    :func:`run_tracker`: the filter + risk loop over a sequence.
rounding
    Frame-to-frame correlation of the two wingtips' pixel-rounding errors (exact sawtooth correlation with the
    intruder's attitude jitter) and the measurement-variance factor it implies (issue 14).
risk
    Time to CPA, miss distance, p(NMAC) within a horizon (seeded Monte Carlo), alert flag.
monocular
    Size-free time to collision / CPA in wingspans (Bauer et al. 2019).
simulate, study
    Simulated encounters and the Monte Carlo study (``vsaa track-study``).
io, cli
    Measurement files, dataset inputs and the ``vsaa track`` command.
"""

from .ekf import IntruderEKF, TrackerOptions
from .monocular import monocular_ttc_cpa
from .risk import RiskAssessor, RiskOptions
from .track import run_tracker

__all__ = ["IntruderEKF", "RiskAssessor", "RiskOptions", "TrackerOptions", "monocular_ttc_cpa", "run_tracker"]
