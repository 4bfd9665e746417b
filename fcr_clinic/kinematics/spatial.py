"""Least-squares rigid motion from 3-D marker coordinates (Spoor & Veldpaus 1980).

The motion maps ``before`` onto ``after``: ``after ≈ R before + v``.

Spoor & Veldpaus minimise ``sum |R b_i + v - a_i|^2`` under ``R^T R = I``; with centred
coordinates this is maximising ``trace(M^T R)``, ``M = sum (a_i - a)(b_i - b)^T``.  Their eigen
decomposition of ``M^T M`` (eqs. 2.13-2.24) is the singular value decomposition
``M = U S V^T`` in other words; the maximiser over proper rotations is

    R = U diag(1, 1, det(U V^T)) V^T,

which stays a proper rotation (det +1) for coplanar markers (smallest singular value 0) and for
mirrored marker sets, where the unconstrained orthogonal maximiser would be a reflection.
Then ``v = mean(after) - R mean(before)`` (eq. 2.10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcr_clinic.kinematics.planar import _as_point_sets

#: Status vocabulary of :class:`SpatialMotion` (per batch item).
SPATIAL_STATUS_MESSAGES = {
    "ok": "motion computed",
    "too_few_points": "fewer than three markers usable in both sets",
    "collinear_markers": "the usable markers are collinear (or coincident) in one of the sets: the rotation about their line is undefined",
}

_EPS = np.finfo(float).eps


class DegenerateMotionError(ValueError):
    """A motion was asked of a marker configuration that does not define one."""


@dataclass(frozen=True)
class SpatialMotion:
    """Least-squares rigid motion ``after ≈ rotation @ before + translation``.

    Attributes
    ----------
    rotation : (B, 3, 3) float
        Proper rotation matrix (det +1).  NaN on failure.
    translation : (B, 3) float
        Translation vector v, in input units.
    residual : (B) float
        Root-mean-square distance between ``R before + v`` and ``after`` over the markers used.
    marker_residuals : (B, n) float
        Distance for each marker (NaN for a marker left out).
    n_points : (B) int
        Number of markers used (markers with a NaN in either set are left out).
    status : (B) str
        One of :data:`SPATIAL_STATUS_MESSAGES`.
    """

    rotation: np.ndarray
    translation: np.ndarray
    residual: np.ndarray
    marker_residuals: np.ndarray
    n_points: np.ndarray
    status: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.status == "ok"

    def message(self, index: tuple[int, ...] | int = ()) -> str:
        return SPATIAL_STATUS_MESSAGES[str(self.status[index])]

    def check(self) -> "SpatialMotion":
        """Return self, or raise :class:`DegenerateMotionError` naming every failed batch item."""
        bad = np.argwhere(~np.atleast_1d(self.ok))
        if bad.size:
            status = np.atleast_1d(self.status)
            details = "; ".join(
                (f"item {tuple(int(i) for i in idx)}: " if self.status.ndim else "")
                + SPATIAL_STATUS_MESSAGES[str(status[tuple(idx)])]
                for idx in bad[:10]
            )
            raise DegenerateMotionError(details)
        return self


def spatial_motion(before, after) -> SpatialMotion:
    """Least-squares rigid motion of 3-D markers mapping ``before`` onto ``after``.

    Parameters
    ----------
    before, after : array_like, shape (..., n, 3)
        Corresponding marker coordinates; leading dimensions are batch dimensions.  A marker with
        NaN or inf in either set is left out (pairwise deletion).  At least three non-collinear
        markers are needed.

    Returns
    -------
    SpatialMotion
        Failures are reported in ``status`` (NaN numbers); call ``.check()`` to raise instead.
    """
    before, after = _as_point_sets(before, after, 3)
    usable = np.all(np.isfinite(before) & np.isfinite(after), axis=-1)
    n_points = usable.sum(axis=-1)
    weight = usable[..., None].astype(float)
    b = np.where(usable[..., None], before, 0.0)
    a = np.where(usable[..., None], after, 0.0)
    count = np.maximum(n_points, 1)[..., None]
    mean_b = b.sum(axis=-2) / count
    mean_a = a.sum(axis=-2) / count
    e = (b - mean_b[..., None, :]) * weight
    f = (a - mean_a[..., None, :]) * weight

    def collinear(centred: np.ndarray, points: np.ndarray) -> np.ndarray:
        # singular values of the centred set, padded with zero rows so there are three for any n
        # (not via the 3x3 scatter matrix: squaring would lose half the digits of the small ones)
        padded = np.concatenate([centred, np.zeros(centred.shape[:-2] + (3, 3))], axis=-2)
        spread = np.linalg.svd(padded, compute_uv=False)  # (B, 3) descending
        magnitude = np.max(np.abs(points), axis=(-2, -1), initial=0.0)
        floor = 1e3 * _EPS * magnitude * np.sqrt(count[..., 0])
        return spread[..., 1] <= np.maximum(1e-10 * spread[..., 0], floor)

    degenerate = collinear(e, b) | collinear(f, a)

    m = np.einsum("...ni,...nj->...ij", f, e)  # sum (a_i - a)(b_i - b)^T
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    correction = np.ones(m.shape[:-2] + (3,))
    correction[..., 2] = d
    rotation = (u * correction[..., None, :]) @ vt
    translation = mean_a - np.einsum("...ij,...j->...i", rotation, mean_b)

    predicted = np.einsum("...ij,...nj->...ni", rotation, before) + translation[..., None, :]
    distances = np.linalg.norm(predicted - after, axis=-1)
    distances = np.where(usable, distances, np.nan)
    with np.errstate(invalid="ignore"):
        residual = np.sqrt(np.nansum(distances**2, axis=-1) / count[..., 0])

    status = np.full(n_points.shape, "ok", dtype="<U17")
    status[degenerate] = "collinear_markers"
    status[n_points < 3] = "too_few_points"
    failed = status != "ok"
    rotation = np.where(failed[..., None, None], np.nan, rotation)
    translation = np.where(failed[..., None], np.nan, translation)
    residual = np.where(failed, np.nan, residual)
    distances = np.where(failed[..., None], np.nan, distances)
    return SpatialMotion(
        rotation=rotation,
        translation=translation,
        residual=residual,
        marker_residuals=distances,
        n_points=n_points,
        status=status,
    )
