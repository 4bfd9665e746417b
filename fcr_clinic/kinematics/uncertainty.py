"""Uncertainty summaries of sampled estimates (numpy only).

The landmark error model itself lives with the analysis (it needs the frames); these are the
generic pieces: the 1-SD ellipse of 2-D samples and robust spreads, vectorised over leading
dimensions.
"""

from __future__ import annotations

import numpy as np


def covariance_ellipse(samples) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """1-SD ellipse of 2-D samples.

    Parameters
    ----------
    samples : array_like, shape (..., D, 2)
        D draws of a 2-D quantity; a draw with NaN in either component is left out.

    Returns
    -------
    sd_major, sd_minor : (...) float
        Square roots of the eigenvalues of the sample covariance (ddof 1), major >= minor.
    angle : (...) float
        Direction of the major axis in radians, counter-clockwise from +x, in (-pi/2, pi/2].
    n_valid : (...) int
        Draws used.  Fewer than 3 gives NaN results.
    """
    x = np.asarray(samples, dtype=float)
    valid = np.all(np.isfinite(x), axis=-1)
    n = valid.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(valid[..., None], x, 0.0).sum(axis=-2) / n[..., None]
        centred = np.where(valid[..., None], x - mean[..., None, :], 0.0)
        cov = np.einsum("...di,...dj->...ij", centred, centred) / (n - 1)[..., None, None]
    cov = np.where((n >= 3)[..., None, None], cov, np.nan)
    a, b, c = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    # closed-form eigen decomposition of a symmetric 2x2 matrix (batched, no Python loop)
    half_trace = (a + c) / 2
    radius = np.hypot((a - c) / 2, b)
    major = np.sqrt(np.maximum(half_trace + radius, 0.0))
    minor = np.sqrt(np.maximum(half_trace - radius, 0.0))
    angle = 0.5 * np.arctan2(2 * b, a - c)
    angle = np.where(angle <= -np.pi / 2, angle + np.pi, angle)
    return major, minor, angle, n


def nan_std(samples, axis: int = -1) -> np.ndarray:
    """Sample standard deviation (ddof 1) ignoring NaN; NaN where fewer than 3 values."""
    x = np.asarray(samples, dtype=float)
    n = np.sum(np.isfinite(x), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(x, axis=axis, keepdims=True) / np.expand_dims(n, axis)
        var = np.nansum((x - mean) ** 2, axis=axis) / (n - 1)
    return np.where(n >= 3, np.sqrt(var), np.nan)
