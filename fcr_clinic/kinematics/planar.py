"""Planar motion of corresponding points by complex least squares (McCane, Abbott & King 2004).

Direction is explicit everywhere: the motion maps ``before`` onto ``after``.  (The seed paper's
text maps E onto F but its MATLAB code solves for the map of F onto E; we fix one direction.)

Derivation, with centred complex coordinates ``e_k = b_k - mean(b)`` (before) and
``f_k = a_k - mean(a)`` (after): the complex least-squares coefficient of ``f ≈ c e`` is

    c = (e^H f) / (e^H e),     scale = |c|,     rotation = arg(c)

(the pseudo-inverse of the column vector ``e`` is ``e^H / (e^H e)``).  The residual is the seed's
``rho = ||(I - e e^+) f|| = ||f - c e||``.  The rigid motion ``p -> R p + v`` has
``v = mean(after) - R mean(before)``; its fixed point solves ``(1 - exp(i theta)) z = v``.  Since
``1 - exp(i theta) = -2 i sin(theta/2) exp(i theta/2)``,

    fcr = i v exp(-i theta/2) / (2 sin(theta/2)),

which is the seed's eq. (10) without its cot(theta/2) singular form, well conditioned for every
theta away from 0 (where the fixed point goes to infinity and is reported as undefined).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Status vocabulary of :class:`PlanarMotion` (per batch item).
PLANAR_STATUS_MESSAGES = {
    "ok": "motion computed",
    "pure_translation": "rotation is zero up to rounding: the centre of rotation is undefined",
    "too_few_points": "fewer than two points usable in both sets",
    "coincident_points": "the usable points coincide in one of the sets: the motion is undefined",
}

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class PlanarMotion:
    """Least-squares planar motion mapping ``before`` onto ``after``.

    Every field has the batch shape ``B`` of the input (``()`` for a single pair), with a trailing
    axis of length 2 for vectors.

    Attributes
    ----------
    rotation : (B) float
        Angle theta in radians, counter-clockwise in the input coordinates (from +x towards +y),
        in (-pi, pi].  NaN when ``status`` is a failure.
    scale : (B) float
        Modulus of the complex least-squares coefficient; 1 for a rigid motion.
    residual : (B) float
        Least-squares residual norm ``||f - c e||`` in input units (seed eq. 7).
    translation : (B, 2) float
        ``v = mean(after) - R(theta) mean(before)`` of the rigid motion ``p -> R p + v``.
    fcr : (B, 2) float
        Finite centre of rotation, the fixed point of ``p -> R p + v``; NaN when the rotation is
        zero up to rounding (``status == 'pure_translation'``) or the fit failed.
    n_points : (B) int
        Number of point pairs used (pairs with a NaN in either set are left out).
    status : (B) str
        One of :data:`PLANAR_STATUS_MESSAGES`.
    """

    rotation: np.ndarray
    scale: np.ndarray
    residual: np.ndarray
    translation: np.ndarray
    fcr: np.ndarray
    n_points: np.ndarray
    status: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """True where rotation, scale, residual and translation are defined."""
        return (self.status == "ok") | (self.status == "pure_translation")

    def message(self, index: tuple[int, ...] | int = ()) -> str:
        """Human-readable explanation of the status of one batch item."""
        return PLANAR_STATUS_MESSAGES[str(self.status[index])]

    def __getitem__(self, index) -> "PlanarMotion":
        """Select batch items, e.g. ``motion[3]`` or ``motion[mask]``."""
        return PlanarMotion(
            rotation=self.rotation[index],
            scale=self.scale[index],
            residual=self.residual[index],
            translation=self.translation[index],
            fcr=self.fcr[index],
            n_points=self.n_points[index],
            status=self.status[index],
        )


def _as_point_sets(before, after, dim: int) -> tuple[np.ndarray, np.ndarray]:
    before = np.asarray(before, dtype=float)
    after = np.asarray(after, dtype=float)
    if before.shape != after.shape:
        raise ValueError(f"before and after must have the same shape, got {before.shape} and {after.shape}")
    if before.ndim < 2 or before.shape[-1] != dim:
        raise ValueError(f"point sets must have shape (..., n, {dim}), got {before.shape}")
    return before, after


def planar_motion(before, after, *, zero_rotation_tol: float | None = None) -> PlanarMotion:
    """Least-squares planar motion (rotation, scale, translation, FCR) mapping ``before`` onto ``after``.

    Parameters
    ----------
    before, after : array_like, shape (..., n, 2)
        Corresponding points (x, y) before and after the motion.  Leading dimensions are batch
        dimensions.  A pair with NaN or inf in either set is left out (pairwise deletion).
    zero_rotation_tol : float, optional
        Rotations with ``|theta|`` at or below this (radians) are treated as zero: the FCR is NaN and
        the status is ``'pure_translation'``.  By default the rounding level of the data,
        ``64 eps (1 + max |centroid| / rms radius)``, so only rotations indistinguishable from
        rounding are dropped; clinically small rotations are the caller's business.

    Returns
    -------
    PlanarMotion
        Fields with the batch shape; failures (``too_few_points``, ``coincident_points``) are
        reported in ``status`` with NaN numbers, never raised, so a batch never stops on one item.
    """
    before, after = _as_point_sets(before, after, 2)
    usable = np.all(np.isfinite(before) & np.isfinite(after), axis=-1)  # (B, n)
    n_points = usable.sum(axis=-1)
    weight = usable.astype(float)

    clean_b = np.where(usable[..., None], before, 0.0)  # no NaN/inf arithmetic, no warnings
    clean_a = np.where(usable[..., None], after, 0.0)
    b = clean_b[..., 0] + 1j * clean_b[..., 1]
    a = clean_a[..., 0] + 1j * clean_a[..., 1]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        count = np.maximum(n_points, 1)
        mean_b = b.sum(axis=-1) / count
        mean_a = a.sum(axis=-1) / count
        e = (b - mean_b[..., None]) * weight
        f = (a - mean_a[..., None]) * weight
        e_norm2 = np.sum(e.real**2 + e.imag**2, axis=-1)
        f_norm2 = np.sum(f.real**2 + f.imag**2, axis=-1)
        coefficient = np.sum(np.conj(e) * f, axis=-1) / e_norm2

        # Points "coincide" when their spread is at rounding level relative to their magnitude.
        magnitude_b = np.max(np.abs(b), axis=-1, initial=0.0)
        magnitude_a = np.max(np.abs(a), axis=-1, initial=0.0)
        tiny_b = e_norm2 <= (1e3 * _EPS * np.maximum(magnitude_b, 1e-300)) ** 2 * count
        tiny_a = f_norm2 <= (1e3 * _EPS * np.maximum(magnitude_a, 1e-300)) ** 2 * count

        rotation = np.angle(coefficient)
        rotation = np.where(rotation <= -np.pi, np.pi, rotation)  # (-pi, pi]
        scale = np.abs(coefficient)
        residual = np.sqrt(np.sum(np.abs(f - coefficient[..., None] * e) ** 2, axis=-1))

        unit = np.exp(1j * rotation)
        v = mean_a - unit * mean_b
        half_sin = np.sin(rotation / 2)
        fcr = 1j * v * np.exp(-0.5j * rotation) / (2 * half_sin)

        if zero_rotation_tol is None:
            rms_radius = np.sqrt(e_norm2 / count)
            # centring coordinates of magnitude |centroid| loses eps |centroid| absolute, so the
            # angle is known to about eps |centroid| / spread
            zero_rotation_tol = 64 * _EPS * (1 + np.maximum(np.abs(mean_b), np.abs(mean_a)) / rms_radius)
        pure_translation = np.abs(rotation) <= zero_rotation_tol

    status = np.full(n_points.shape, "ok", dtype="<U17")
    status[pure_translation] = "pure_translation"
    failed_coincident = (tiny_b | tiny_a) & (n_points >= 2)
    status[failed_coincident] = "coincident_points"
    status[n_points < 2] = "too_few_points"
    failed = (status == "too_few_points") | (status == "coincident_points")

    nan = np.nan
    rotation = np.where(failed, nan, rotation)
    scale = np.where(failed, nan, scale)
    residual = np.where(failed, nan, residual)
    v = np.where(failed, complex(nan, nan), v)
    fcr = np.where(failed | pure_translation, complex(nan, nan), fcr)

    return PlanarMotion(
        rotation=rotation,
        scale=scale,
        residual=residual,
        translation=np.stack([v.real, v.imag], axis=-1),
        fcr=np.stack([fcr.real, fcr.imag], axis=-1),
        n_points=n_points,
        status=status,
    )


def rotation_matrix_2d(theta) -> np.ndarray:
    """Counter-clockwise rotation matrices, shape ``(..., 2, 2)``, for angles ``theta`` in radians."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def apply_planar_motion(points, rotation, translation) -> np.ndarray:
    """Apply ``p -> R(rotation) p + translation`` to points of shape ``(..., n, 2)``."""
    matrix = rotation_matrix_2d(rotation)
    points = np.asarray(points, dtype=float)
    return np.einsum("...ij,...nj->...ni", matrix, points) + np.asarray(translation, dtype=float)[..., None, :]
