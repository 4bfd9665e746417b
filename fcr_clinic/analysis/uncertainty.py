"""Uncertainty of each level's numbers from a landmark error model, by Monte Carlo propagation.

Model: every digitised corner coordinate has an independent Gaussian error of SD ``sigma``, the
same in every direction (``landmark_sd_mm``, or ``landmark_sd_px`` converted).  Each vertebra's
corners are perturbed once per draw, so two levels that share a vertebra share its error (as they
do in reality), and the measurement of every level (frames of the vertebrae below,
normalisation, motion, translation; the film angles are not needed and are skipped) is recomputed
for ``draws`` perturbed copies in one batched call.  Spreads of rotation, translation and scale,
the FCR ellipse, and the rotation of every draw (for region totals) are taken over the draws.

The noise of each vertebra is drawn in its own frame (x anterior, y cranial), from a seeded
generator: since the error model is isotropic this is the same model, and it makes the numbers
exactly reproducible and independent of how the patient lies in the image (facing left or right,
rotated, shifted), as the measured values are.

Monte Carlo rather than first-order propagation because the FCR is a ratio (translation over
sin(theta/2)): at small rotations its distribution is skewed and long-tailed.  For the same
reason its ellipse comes from a trimmed (robust) covariance, consistent for Gaussian draws.  The
tests check the Monte Carlo spread against a first-order (numerical Jacobian) propagation where
that is valid and against repeated noisy digitisations of phantoms.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fcr_clinic.analysis.frames import vertebra_frame
from fcr_clinic.analysis.segments import segment_kinematics
from fcr_clinic.kinematics.uncertainty import nan_std, robust_covariance_ellipse
from fcr_clinic.landmarks.model import VIEWS


@dataclass(frozen=True)
class LevelUncertainty:
    """Per level (shape (L,)) 1-SD spreads, and the draws needed for sums over levels.

    Attributes
    ----------
    rotation_sd_deg, translation_sd, scale_sd : 1 SD of rotation (deg), translation (d), scale
    fcr_sd_major, fcr_sd_minor, fcr_ellipse_deg : 1-SD ellipse of the FCR (units of h; major axis in
        degrees counter-clockwise from x anterior)
    rotation_draws : (draws, L) rotation of every draw, degrees (correlated between levels that share
        a vertebra)
    """

    rotation_sd_deg: np.ndarray
    translation_sd: np.ndarray
    scale_sd: np.ndarray
    fcr_sd_major: np.ndarray
    fcr_sd_minor: np.ndarray
    fcr_ellipse_deg: np.ndarray
    rotation_draws: np.ndarray


@lru_cache(maxsize=16)
def _standard_normals(seed: int, draws: int, shape: tuple[int, ...]) -> np.ndarray:
    """The seeded standard normals of every view, ``(views, 2, draws, *shape[:-1])``: the two frame
    components apart and contiguous, drawn once per process.

    Every patient with the same number of vertebrae uses the same numbers (as a fresh generator of the
    same seed would give), so caching them changes no result and spares the generator per patient."""
    rng = np.random.default_rng(seed)
    bank = np.stack([np.moveaxis(rng.standard_normal((draws,) + tuple(shape)), -1, 0) for _ in VIEWS])
    bank = np.ascontiguousarray(bank)
    bank.flags.writeable = False
    return bank


def perturbed_vertebrae(vertebrae: dict[str, np.ndarray], sigma: dict[str, float], draws: int,
                        seed: int = 0) -> dict[str, np.ndarray]:
    """``draws`` perturbed copies of every vertebra's corners, per view: ``(draws, V, 4, 2)``.

    Parameters
    ----------
    vertebrae : per view, corners ``(V, 4, 2)`` of the vertebrae cranial to caudal, in the working
        units (mm, or px when uncalibrated); NaN for corners not digitised (they stay NaN)
    sigma : per view, SD of each corner coordinate in the working units
    draws : number of copies
    seed : seed of the random generator
    """
    bank = _standard_normals(seed, draws, vertebrae[VIEWS[0]].shape)
    out = {}
    for view_index, view in enumerate(VIEWS):
        corners = vertebrae[view]
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            centroids = np.nanmean(corners, axis=-2)
            above = np.concatenate([np.full((1, 2), np.nan), centroids[:-1]])  # orients a superior-only frame
            frame = vertebra_frame(corners, above_centroid=above)
        # a vertebra without a frame (a missing corner) gets its noise along the image axes
        defined = np.all(np.isfinite(frame.x_axis) & np.isfinite(frame.y_axis), axis=-1)[:, None]
        x_axis = np.where(defined, frame.x_axis, np.array([1.0, 0.0])) * sigma[view]  # (V, 2)
        y_axis = np.where(defined, frame.y_axis, np.array([0.0, 1.0])) * sigma[view]
        along_x, along_y = bank[view_index]  # (draws, V, 4) standard normals along each vertebra's axes
        moved = np.empty((draws,) + corners.shape)
        moved[..., 0] = corners[..., 0] + along_x * x_axis[:, None, 0] + along_y * y_axis[:, None, 0]
        moved[..., 1] = corners[..., 1] + along_x * x_axis[:, None, 1] + along_y * y_axis[:, None, 1]
        out[view] = moved
    return out


def level_uncertainty(perturbed: dict[str, np.ndarray], upper_index: np.ndarray,
                      lower_index: np.ndarray) -> LevelUncertainty:
    """Monte Carlo uncertainty of every level from perturbed vertebrae.

    Parameters
    ----------
    perturbed : per view, ``(draws, V, 4, 2)`` from :func:`perturbed_vertebrae`
    upper_index, lower_index : ``(L,)`` index into the vertebrae of each level's upper and lower vertebra
    """
    kin = segment_kinematics({v: perturbed[v][:, upper_index] for v in VIEWS},
                             {v: perturbed[v][:, lower_index] for v in VIEWS}, film_angles=False,
                             lower_in_frame=False)  # (draws, L)
    fcr = np.moveaxis(kin.motion.fcr, 0, -2)  # (L, draws, 2)
    major, minor, angle, _ = robust_covariance_ellipse(fcr)
    return LevelUncertainty(
        rotation_sd_deg=nan_std(kin.rotation_deg, axis=0),
        translation_sd=nan_std(kin.translation, axis=0),
        scale_sd=nan_std(kin.motion.scale, axis=0),
        fcr_sd_major=major,
        fcr_sd_minor=minor,
        fcr_ellipse_deg=np.degrees(angle),
        rotation_draws=kin.rotation_deg,
    )
