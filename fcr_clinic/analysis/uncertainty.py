"""Uncertainty of each level's numbers from a landmark error model, by Monte Carlo propagation.

Model: every digitised corner coordinate has an independent Gaussian error of SD ``sigma``, the
same in every direction (``landmark_sd_mm``, or ``landmark_sd_px`` converted).  The whole
measurement (frames of the vertebrae below, normalisation, motion, translation) is recomputed
for ``draws`` perturbed copies of the corners in one batched call, and the SD of rotation and the
1-SD ellipse of the FCR are taken over the draws.

The noise of each level is drawn in its lower vertebra's frame (x anterior, y cranial), from a
seeded generator: since the error model is isotropic this is the same model, and it makes the
numbers exactly reproducible and independent of how the patient lies in the image (facing left
or right, rotated, shifted), as the measured values are.

Monte Carlo rather than first-order propagation because the FCR is a ratio (translation over
sin(theta/2)): at small rotations its distribution is skewed and long-tailed.  For the same
reason its ellipse comes from a trimmed (robust) covariance, consistent for Gaussian draws.  The
tests check the Monte Carlo spread against a first-order (numerical Jacobian) propagation where
that is valid and against repeated noisy digitisations of phantoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcr_clinic.kinematics.uncertainty import nan_std, robust_covariance_ellipse
from fcr_clinic.landmarks.model import VIEWS


@dataclass(frozen=True)
class LevelUncertainty:
    """Per level (shape (L,)): 1-SD of rotation (deg), FCR ellipse (units of h; degrees CCW from x anterior)."""

    rotation_sd_deg: np.ndarray
    fcr_sd_major: np.ndarray
    fcr_sd_minor: np.ndarray
    fcr_ellipse_deg: np.ndarray


def level_uncertainty(upper: dict[str, np.ndarray], lower: dict[str, np.ndarray], frames: dict,
                      sigma: dict[str, float], draws: int = 2000, seed: int = 0) -> LevelUncertainty:
    """Monte Carlo uncertainty of every level.

    Parameters
    ----------
    upper, lower : per view, corners (L, 4, 2) in the working units (mm, or px when uncalibrated)
    frames : per view, the observed :class:`~fcr_clinic.analysis.frames.VertebraFrame` of the lower
        vertebrae (batch L); the noise is drawn along their axes
    sigma : per view, SD of each corner coordinate in the working units
    draws : number of perturbed copies
    seed : seed of the random generator
    """
    from fcr_clinic.analysis.levels import segment_kinematics

    rng = np.random.default_rng(seed)
    perturbed_upper, perturbed_lower = {}, {}
    for view in VIEWS:
        x_axis = frames[view].x_axis[:, None, :]  # (L, 1, 2)
        y_axis = frames[view].y_axis[:, None, :]
        for corners, out in ((upper[view], perturbed_upper), (lower[view], perturbed_lower)):
            noise = sigma[view] * rng.standard_normal((draws,) + corners.shape)  # frame coordinates
            out[view] = corners + noise[..., :1] * x_axis + noise[..., 1:] * y_axis
    kin = segment_kinematics(perturbed_upper, perturbed_lower)  # batch (draws, L)
    fcr = np.moveaxis(kin.motion.fcr, 0, -2)  # (L, draws, 2)
    major, minor, angle, _ = robust_covariance_ellipse(fcr)
    return LevelUncertainty(
        rotation_sd_deg=nan_std(kin.rotation_deg, axis=0),
        fcr_sd_major=major,
        fcr_sd_minor=minor,
        fcr_ellipse_deg=np.degrees(angle),
    )
