"""Camera relative-rotation solvers and the thesis 2 error study (SPEC §7.4, §8).

Public entry points: :func:`solve` with :data:`SOLVER_NAMES`, :class:`RotationResult`,
:func:`body_from_cam_relative`, :func:`euler_errors_deg`; the study lives in :mod:`.study` and the
``vsaa rotation-study`` subcommand in :mod:`.cli`. Layout (imports run one way): :mod:`.geometry` and
:mod:`.result` <- :mod:`.linear` (DLT, 8-point, closed-form E -> R) <- :mod:`.refine` (Sampson
Levenberg-Marquardt) <- :mod:`.robust` (MLESAC/MSAC) <- :mod:`.solvers` (registry); :mod:`.photos` builds
real-photograph pairs with a known rotation for the bench and the tests. The compiled (numba) inner loops
live in :mod:`._kernels`, imported by the kernels' users only.
"""

from .geometry import body_from_cam_relative, euler_errors_deg, rotation_angle_rad
from .result import RotationResult
from .solvers import SOLVER_NAMES, SOLVERS, options_for, solve

__all__ = [
           "SOLVERS",
           "SOLVER_NAMES",
           "RotationResult",
           "body_from_cam_relative",
           "euler_errors_deg",
           "options_for",
           "rotation_angle_rad",
           "solve",
]
