"""Random homographies near the identity for the coverage tests (one generator, two tests)."""

import numpy as np


def near_identity_homography(rng, shift_px: float, diag_sd: float, off_diag_sd: float, perspective_sd: float):
    """``I`` plus Gaussian terms: ``diag_sd`` on the scale entries, ``off_diag_sd`` on the shears, ``shift_px``
    on the translation and ``perspective_sd`` on the projective row, (3, 3) ndarray. Draws in row order, so a
    seeded ``rng`` gives the same matrices as the inline expressions it replaced."""
    return np.eye(3) + np.array([[rng.normal(0, diag_sd), rng.normal(0, off_diag_sd), rng.normal(0, shift_px)],
                                 [rng.normal(0, off_diag_sd), rng.normal(0, diag_sd), rng.normal(0, shift_px)],
                                 [rng.normal(0, perspective_sd), rng.normal(0, perspective_sd), 0.0]])
