"""Quality checks of a level, judged against the measurement's own predicted spread.

A sound film digitised with corner noise of SD sigma (the landmark error model) gives a scale that
differs from 1, a residual above 0 and, for a stiff level, a slightly negative rotation, by amounts
that grow with sigma and shrink with the vertebra's size.  Fixed thresholds therefore fire on noise
in small (cervical) vertebrae and miss real problems in large ones.  Each check here compares the
measured number with its predicted distribution under "nothing is wrong" and fires with probability
``quality_alpha`` (default 0.005) on noise alone:

* ``scale_out_of_range``: ``|scale - 1| > z * SD(scale)``, SD from the Monte Carlo draws, z the
  two-sided normal quantile (2.81).
* ``high_residual``: the residual of the upper vertebra's fit.  For a rigid motion with independent
  corner noise, the frame errors of the lower vertebra are a similarity transform of all the upper
  corners, which the fit absorbs, so ``residual^2 / (s_f^2 + scale^2 s_e^2)`` follows a chi-square
  distribution with ``2 (n - 2)`` degrees of freedom (n corners; s_e, s_f the corner SD of each view
  in units of that view's h).  The check fires above its upper quantile at the same tail probability.
* ``lower_shape_mismatch``: the same test on the lower vertebra's own four corners between the films
  (in the working units): a misplaced corner of the vertebra below distorts its frame, and so every
  number of the level, while hiding from the upper vertebra's fit.
* ``paradoxical_motion``: ``rotation < -z * SD(rotation)``, z the one-sided quantile (2.58).

The default 0.005 balances the two errors for one corner misplaced by delta on a lumbar body at 0.5 mm
noise: the residual grows by about delta / sqrt(2) (the fit absorbs the rest), so the check sees a
non-central chi-square; at a 0.5 % false-alarm rate it catches about 96 % of 5 mm errors and 40 % of
3 mm errors, which is the limit of what four corners can tell (README, "Quality flags: judged against
the measurement's own noise", measured over 2000 levels).

A user threshold (``--max-scale-deviation``, ``--max-residual``) adds to these when set, and the
level's message names the limit that was crossed.  What each check needs:

* the residual and lower-shape checks need only the corner SD (the error model), so they use the
  chi-square limits whenever it is known, even with ``--uncertainty-draws 0``;
* the scale and paradoxical-motion checks need the Monte Carlo SDs.

Without the corner SD (uncalibrated films without ``--landmark-sd-px``) or without the draws
(``--uncertainty-draws 0``), a check that lacks its input falls back to the fixed limit of
:data:`FALLBACK_LIMITS`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

#: Limits used when no error model is available: |scale - 1|, residual (h), rotation (deg).
FALLBACK_LIMITS = {"scale_deviation": 0.05, "residual": 0.15, "paradoxical_rotation_deg": -3.0}


def _stats():
    from scipy import stats  # imported when first needed: it costs half a second at every command's start

    return stats


@lru_cache(maxsize=64)
def one_sided_z(alpha: float) -> float:
    """The normal quantile exceeded with probability ``alpha`` (2.58 for 0.005)."""
    return float(_stats().norm.isf(alpha))


@lru_cache(maxsize=64)
def two_sided_z(alpha: float) -> float:
    """The normal quantile exceeded in absolute value with probability ``alpha`` (2.81 for 0.005)."""
    return float(_stats().norm.isf(alpha / 2))


@lru_cache(maxsize=256)
def _chi2_isf(alpha: float, dof: int) -> float:
    """The chi-square quantile exceeded with probability ``alpha`` (scipy's, computed once per pair)."""
    return float(_stats().chi2.isf(alpha, dof))


def residual_limit(n_points: np.ndarray, sigma_extension: np.ndarray, sigma_flexion: np.ndarray,
                   scale: np.ndarray, alpha: float) -> np.ndarray:
    """Upper limit of a similarity fit's residual under corner noise alone.

    Parameters
    ----------
    n_points : (B) corners in the fit (NaN limit below 3)
    sigma_extension, sigma_flexion : (B) SD of a corner coordinate in each view, in the fit's units
    scale : (B) the fitted scale (the extension noise enters scaled by it)
    alpha : probability that noise alone exceeds the limit

    Returns
    -------
    (B) residual above which the check fires, in the fit's units.
    """
    n_points = np.asarray(n_points)
    dof = 2 * (n_points - 2)
    distinct, where = np.unique(np.maximum(dof, 1), return_inverse=True)  # a few corner counts at most
    quantile = np.array([_chi2_isf(alpha, int(k)) for k in distinct])[where].reshape(dof.shape)
    variance = np.asarray(sigma_flexion) ** 2 + np.asarray(scale) ** 2 * np.asarray(sigma_extension) ** 2
    return np.where(dof >= 2, np.sqrt(variance * quantile), np.nan)
