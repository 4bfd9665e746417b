"""The frame of the vertebra below (CONVENTIONS.md section 3), vectorised over leading dimensions.

Full vertebra (corners AS, PS, PI, AI): origin the mean of the four corners; x (anterior) from the
midpoint of the posterior corners to the midpoint of the anterior corners; y (cranial)
perpendicular to x, on the side of the superior corners.  ``h`` is the mean of the anterior
(AS-AI) and posterior (PS-PI) heights, ``d`` the mean of the superior (AS-PS) and inferior (AI-PI)
endplate lengths.

Superior-only vertebra (usually S1): origin the superior endplate's midpoint, x along it (PS to
AS), y perpendicular towards the vertebra above, ``h = d`` = the endplate length.

Both axes come from the labels, so the image-to-frame map may be a reflection: a patient facing
left or right gives the same frame coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcr_clinic.landmarks.model import AI, AS, PI, PS


@dataclass(frozen=True)
class VertebraFrame:
    """Frame of a vertebra in image pixels (batch shape B).

    Attributes
    ----------
    origin : (B, 2) image position of the frame origin, px
    x_axis, y_axis : (B, 2) unit vectors (anterior, cranial) in image coordinates
    height : (B) ``h`` in px
    depth : (B) ``d`` in px
    partial : (B) bool, True for a superior-only reference
    """

    origin: np.ndarray
    x_axis: np.ndarray
    y_axis: np.ndarray
    height: np.ndarray
    depth: np.ndarray
    partial: np.ndarray

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """Image points ``(B, n, 2)`` (px) to frame coordinates ``(B, n, 2)`` (px, x anterior, y cranial)."""
        offset = np.asarray(points, dtype=float) - self.origin[..., None, :]
        return np.stack([np.sum(offset * self.x_axis[..., None, :], axis=-1),
                         np.sum(offset * self.y_axis[..., None, :], axis=-1)], axis=-1)

    def to_image(self, points: np.ndarray) -> np.ndarray:
        """Frame coordinates ``(B, n, 2)`` (px) back to image pixels."""
        points = np.asarray(points, dtype=float)
        return (self.origin[..., None, :] + points[..., 0:1] * self.x_axis[..., None, :]
                + points[..., 1:2] * self.y_axis[..., None, :])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perpendicular_towards(x_axis: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The unit vector perpendicular to x_axis on the side of ``target`` (a direction)."""
    perp = np.stack([-x_axis[..., 1], x_axis[..., 0]], axis=-1)
    side = np.sign(np.sum(perp * target, axis=-1))
    return perp * np.where(side == 0, 1.0, side)[..., None]


def vertebra_frame(corners: np.ndarray, above_centroid: np.ndarray | None = None) -> VertebraFrame:
    """Frame of vertebrae from their corners.

    Parameters
    ----------
    corners : (B, 4, 2) corners in AS, PS, PI, AI order, image px.  A row with both inferior
        corners NaN is a superior-only reference.
    above_centroid : (B, 2), optional
        Centroid of the vertebra above, px; needed to orient y for superior-only references.
    """
    corners = np.asarray(corners, dtype=float)
    superior_only = np.all(np.isnan(corners[..., [PI, AI], :]), axis=(-2, -1))
    anterior_mid = (corners[..., AS, :] + corners[..., AI, :]) / 2
    posterior_mid = (corners[..., PS, :] + corners[..., PI, :]) / 2
    superior_mid = (corners[..., AS, :] + corners[..., PS, :]) / 2
    inferior_mid = (corners[..., AI, :] + corners[..., PI, :]) / 2

    full_x = _unit(anterior_mid - posterior_mid)
    full_y = _perpendicular_towards(full_x, superior_mid - inferior_mid)
    full_origin = corners.mean(axis=-2)

    def length(a: int, b: int) -> np.ndarray:
        return np.linalg.norm(corners[..., a, :] - corners[..., b, :], axis=-1)

    full_h = (length(AS, AI) + length(PS, PI)) / 2
    full_d = (length(AS, PS) + length(AI, PI)) / 2

    endplate = corners[..., AS, :] - corners[..., PS, :]
    part_x = _unit(endplate)
    towards_above = (np.asarray(above_centroid, dtype=float) - superior_mid if above_centroid is not None
                     else np.stack([-part_x[..., 1], part_x[..., 0]], axis=-1))
    part_y = _perpendicular_towards(part_x, towards_above)
    part_len = np.linalg.norm(endplate, axis=-1)

    def pick(partial_value: np.ndarray, full_value: np.ndarray) -> np.ndarray:
        mask = superior_only[..., None] if partial_value.ndim > superior_only.ndim else superior_only
        return np.where(mask, partial_value, full_value)

    return VertebraFrame(
        origin=pick(superior_mid, full_origin),
        x_axis=pick(part_x, full_x),
        y_axis=pick(part_y, full_y),
        height=pick(part_len, full_h),
        depth=pick(part_len, full_d),
        partial=superior_only,
    )
