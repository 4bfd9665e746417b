"""Pure array processing for radiographs: intensity scaling, colour to grey, display helpers.

Nothing here reads a file or knows about DICOM datasets; every function takes and returns
numpy arrays (like pydicom's ``pixels/processing.py``).  The DICOM-specific LUTs are applied
with pydicom's own helpers in :mod:`fcr_clinic.imaging.dicom`; this module only scales their
output to the common display convention of :class:`~fcr_clinic.imaging.Radiograph`:

* ``pixels`` is a 2-D float64 array in ``[0, 1]``;
* 0 is black, 1 is white, bone is bright (MONOCHROME2 sense).

Display helpers (:func:`downsample_for_display`, :func:`to_display_uint8`) are for figures
only; no measurement is ever made on their output.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "scale_to_unit",
    "unit_from_integer",
    "grey_from_colour",
    "invert_unit",
    "downsample_for_display",
    "to_display_uint8",
]


def scale_to_unit(arr: np.ndarray, low: float, high: float) -> np.ndarray:
    """Map the intensity interval ``[low, high]`` linearly onto ``[0, 1]``, clipping outside.

    Parameters
    ----------
    arr : (rows, cols) array, any real dtype
        Intensities in the units of ``low`` and ``high`` (stored values, modality units such
        as optical density, or VOI output values).
    low, high : float
        The values that become 0 (black) and 1 (white).  ``high <= low`` (a flat range)
        gives an all-zero image rather than a division by zero.

    Returns
    -------
    (rows, cols) float64 array in ``[0, 1]``.
    """
    out = np.asarray(arr, dtype=np.float64)
    span = float(high) - float(low)
    if not np.isfinite(span) or span <= 0:
        return np.zeros(out.shape, dtype=np.float64)
    out = (out - float(low)) / span
    np.clip(out, 0.0, 1.0, out=out)
    return out


def unit_from_integer(arr: np.ndarray) -> np.ndarray:
    """Scale an integer or float raster image to ``[0, 1]``.

    Integer images use the full range of their dtype (an 8-bit image is divided by 255, a
    16-bit one by 65535, so a 12-bit image in a 16-bit PNG stays dark; the display stretch
    of :func:`to_display_uint8` takes care of that).  Float images (32-bit TIFF) have no
    nominal range and are scaled from their finite minimum to their finite maximum.

    Parameters
    ----------
    arr : (rows, cols) array of uint8, uint16, int16, float32 or float64

    Returns
    -------
    (rows, cols) float64 array in ``[0, 1]``.
    """
    if np.issubdtype(arr.dtype, np.integer):
        info = np.iinfo(arr.dtype)
        return scale_to_unit(arr, float(info.min), float(info.max))
    finite = arr[np.isfinite(arr)]
    if finite.size == 0:
        return np.zeros(arr.shape, dtype=np.float64)
    out = scale_to_unit(arr, float(finite.min()), float(finite.max()))
    out[~np.isfinite(arr)] = 0.0
    return out


def grey_from_colour(arr: np.ndarray, order: str = "RGB") -> np.ndarray:
    """Convert a colour image to grey with the ITU-R BT.601 luma weights.

    ``Y = 0.299 R + 0.587 G + 0.114 B`` (what ``cv2.cvtColor(..., COLOR_BGR2GRAY)`` and most
    viewers use).  A grey radiograph saved as RGB (R = G = B) comes back unchanged.  An alpha
    channel, if any, is dropped.

    Parameters
    ----------
    arr : (rows, cols, 3 or 4) array
        Colour samples, in channel order ``order``.
    order : {'RGB', 'BGR'}
        'BGR' for OpenCV's arrays, 'RGB' for pydicom's.

    Returns
    -------
    (rows, cols) float64 array in the units of ``arr``.
    """
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ValueError(f"expected a (rows, cols, 3|4) colour array, got shape {arr.shape}")
    c = arr[..., :3].astype(np.float64)
    if order.upper() == "BGR":
        c = c[..., ::-1]
    elif order.upper() != "RGB":
        raise ValueError(f"order must be 'RGB' or 'BGR', not {order!r}")
    return c @ np.array([0.299, 0.587, 0.114])


def invert_unit(arr: np.ndarray) -> np.ndarray:
    """Invert a ``[0, 1]`` image (1 - x): MONOCHROME1 (bone dark) to bone bright."""
    return 1.0 - np.asarray(arr, dtype=np.float64)


def downsample_for_display(pixels: np.ndarray, max_side: int = 2048) -> tuple[np.ndarray, float]:
    """Shrink a large image for a figure, with area averaging (``cv2.INTER_AREA``).

    Never use the result for measurement: landmarks and calibration stay in the
    full-resolution pixel grid.  To overlay full-resolution coordinates on the small image,
    draw it with ``imshow(small, extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))`` where
    ``rows, cols`` is the *original* shape; the factor is then only informative.

    Parameters
    ----------
    pixels : (rows, cols) array
        The image (any dtype cv2 can resize; float64 in fcr_clinic).
    max_side : int
        Largest allowed number of pixels along either axis (default 2048).

    Returns
    -------
    small : (rows', cols') array
        The image itself (not a copy) when it already fits, else the shrunk image with
        ``max(rows', cols') <= max_side``.
    factor : float
        Nominal scale from original to display pixels, ``<= 1`` (1.0 when not resized):
        ``max_side / max(rows, cols)``.  Per-axis factors differ from it by rounding only.
    """
    if max_side < 1:
        raise ValueError(f"max_side must be >= 1, got {max_side}")
    arr = np.asarray(pixels)
    rows, cols = arr.shape[:2]
    longest = max(rows, cols)
    if longest <= max_side:
        return arr, 1.0
    factor = max_side / longest
    new_cols = max(1, min(max_side, int(round(cols * factor))))
    new_rows = max(1, min(max_side, int(round(rows * factor))))
    small = cv2.resize(arr, (new_cols, new_rows), interpolation=cv2.INTER_AREA)
    return small, factor


def to_display_uint8(
    pixels: np.ndarray, percentiles: tuple[float, float] = (0.5, 99.5)
) -> np.ndarray:
    """Contrast-stretch an image to uint8 between two intensity percentiles.

    Parameters
    ----------
    pixels : (rows, cols) array
        Display-ready intensities (bone bright).  Non-finite values become 0.
    percentiles : (low, high) in percent
        Intensities at or below the ``low`` percentile become 0, at or above the ``high``
        percentile 255, linearly between.  ``(0, 100)`` is a plain min-max stretch.

    Returns
    -------
    (rows, cols) uint8 array.  A flat image (no contrast) gives all zeros.
    """
    lo_p, hi_p = percentiles
    if not 0.0 <= lo_p < hi_p <= 100.0:
        raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100, got {percentiles}")
    arr = np.asarray(pixels, dtype=np.float64)
    finite = np.isfinite(arr)
    if not finite.any():
        return np.zeros(arr.shape, dtype=np.uint8)
    lo, hi = np.percentile(arr[finite], [lo_p, hi_p])
    unit = scale_to_unit(np.where(finite, arr, lo), float(lo), float(hi))
    return np.round(unit * 255.0).astype(np.uint8)
