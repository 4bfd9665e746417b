"""Uncertainty of each level's numbers from a landmark error model, by Monte Carlo propagation.

Model: every digitised corner coordinate has an independent Gaussian error of SD ``sigma`` (the
same in x and y), ``sigma_px = landmark_sd_mm / mm_per_pixel`` per view (or ``landmark_sd_px``
when given, which also serves uncalibrated films).  The whole measurement (frames of the vertebrae
below, normalisation, motion, translation) is recomputed for ``draws`` perturbed copies of the
corners in one batched call; the SD of rotation and the 1-SD ellipse of the FCR are taken over
the draws.  The random generator is seeded, so the same input gives the same numbers.

Monte Carlo rather than first-order propagation because the FCR is a ratio (translation over
sin(theta/2)): at small rotations its distribution is skewed and long-tailed, which a linearisation
hides.  The tests check the Monte Carlo spread against a first-order (numerical Jacobian)
propagation where that is valid and against repeated noisy digitisations of phantoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcr_clinic.kinematics.uncertainty import covariance_ellipse, nan_std
from fcr_clinic.landmarks.model import VIEWS


@dataclass(frozen=True)
class LevelUncertainty:
    """Per level (shape (L,)): 1-SD of rotation (deg), FCR ellipse (units of h; degrees CCW from x anterior)."""

    rotation_sd_deg: np.ndarray
    fcr_sd_major: np.ndarray
    fcr_sd_minor: np.ndarray
    fcr_ellipse_deg: np.ndarray
    translation_sd: np.ndarray
    draws: int


def level_uncertainty(upper: dict[str, np.ndarray], lower: dict[str, np.ndarray], sigma_px: dict[str, float],
                      draws: int = 2000, seed: int = 0) -> LevelUncertainty:
    """Monte Carlo uncertainty of every level.

    Parameters
    ----------
    upper, lower : per view, corners (L, 4, 2) in image px (NaN where missing)
    sigma_px : per view, SD of each corner coordinate in px
    draws : number of perturbed copies
    seed : seed of the random generator
    """
    from fcr_clinic.analysis.levels import segment_kinematics

    rng = np.random.default_rng(seed)
    perturbed_upper, perturbed_lower = {}, {}
    for view in VIEWS:
        shape_u, shape_l = (draws,) + upper[view].shape, (draws,) + lower[view].shape
        perturbed_upper[view] = upper[view] + sigma_px[view] * rng.standard_normal(shape_u)
        perturbed_lower[view] = lower[view] + sigma_px[view] * rng.standard_normal(shape_l)
    kin = segment_kinematics(perturbed_upper, perturbed_lower)  # (draws, L)
    fcr = np.moveaxis(kin.motion.fcr, 0, -2)  # (L, draws, 2)
    major, minor, angle, _ = covariance_ellipse(fcr)
    return LevelUncertainty(
        rotation_sd_deg=nan_std(kin.rotation_deg, axis=0),
        fcr_sd_major=major,
        fcr_sd_minor=minor,
        fcr_ellipse_deg=np.degrees(angle),
        translation_sd=nan_std(kin.translation, axis=0),
        draws=draws,
    )
