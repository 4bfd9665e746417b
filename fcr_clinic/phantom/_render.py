"""Rendering of a phantom film: an attenuation map of bones and soft tissue, projected to a 16-bit radiograph.

Pure numpy + OpenCV, vectorised: polygons are rasterised with ``cv2.fillPoly``/``cv2.polylines``
(anti-aliased, sub-pixel vertices) into small regions of interest and added to the attenuation map;
texture, blur and noise are whole-image array operations.  Radiograph convention: bone bright.
"""

from __future__ import annotations

import cv2
import numpy as np

from fcr_clinic.phantom._model import VIEWS, PhantomPatient, apply_transform
from fcr_clinic.phantom._shapes import shapes_for

_SHIFT_BITS = 4  # sub-pixel precision of OpenCV drawing: 1/16 pixel
_ATTENUATION_PER_UNIT = 0.7
_RENDER_STREAM = 0x5EED_F11  # second word of the seed of the texture/noise stream (geometry uses the seed alone)


def _fixed_point(poly_px: np.ndarray, origin: np.ndarray) -> np.ndarray:
    return np.round((poly_px - origin) * (1 << _SHIFT_BITS)).astype(np.int32).reshape(-1, 1, 2)


def _add_polygon(
    atten: np.ndarray,
    poly_px: np.ndarray,
    *,
    fill: float,
    rim: float,
    rim_px: float,
    closed: bool,
    texture: np.ndarray | None,
) -> None:
    """Add a filled polygon (times texture) and its rim to `atten` in place, within the polygon's bounding box."""
    rows, cols = atten.shape
    pad = int(np.ceil(rim_px)) + 3
    x0, y0 = np.floor(poly_px.min(axis=0)).astype(int) - pad
    x1, y1 = np.ceil(poly_px.max(axis=0)).astype(int) + pad
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cols), min(y1, rows)
    if x1 <= x0 or y1 <= y0:
        return
    pts = _fixed_point(poly_px, np.array([x0, y0], dtype=float))
    roi = atten[y0:y1, x0:x1]
    if closed and fill:
        mask = np.zeros(roi.shape, np.uint8)
        cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=_SHIFT_BITS)
        layer = mask.astype(np.float32) * np.float32(fill / 255.0)
        if texture is not None:
            layer *= texture[y0:y1, x0:x1]
        roi += layer
    if rim:
        mask = np.zeros(roi.shape, np.uint8)
        thickness = max(1, int(round(rim_px)))
        cv2.polylines(mask, [pts], closed, 255, thickness=thickness, lineType=cv2.LINE_AA, shift=_SHIFT_BITS)
        roi += mask.astype(np.float32) * np.float32(rim / 255.0)


def _trabecular_texture(shape: tuple[int, int], rng: np.random.Generator, pixels_per_mm: float) -> np.ndarray:
    """Multiplicative texture ~1 +- 0.16: band-pass noise, streaks longer along the image's vertical axis.

    Computed on a grid of at most 4 pixels per mm (trabeculae are >= 0.3 mm) and interpolated up.
    """
    factor = max(1, int(pixels_per_mm / 4.0))
    k = pixels_per_mm / factor
    small = (-(-shape[0] // factor), -(-shape[1] // factor))
    white = rng.standard_normal(small, dtype=np.float32)
    fine = cv2.GaussianBlur(white, (0, 0), sigmaX=0.3 * k, sigmaY=1.0 * k)
    band = fine - cv2.GaussianBlur(white, (0, 0), sigmaX=1.8 * k)
    band *= np.float32(0.16 / max(float(band.std()), 1e-6))
    band = cv2.resize(band, (small[1] * factor, small[0] * factor), interpolation=cv2.INTER_LINEAR)
    return np.clip(1.0 + band[: shape[0], : shape[1]], 0.4, 1.6).astype(np.float32)


def _smooth_field(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    """Smooth zero-mean unit-SD random field with correlation length ~sigma_px (computed at low resolution)."""
    factor = max(1, int(sigma_px // 4))
    small = (max(2, shape[0] // factor), max(2, shape[1] // factor))
    field = cv2.GaussianBlur(rng.standard_normal(small, dtype=np.float32), (0, 0), sigmaX=sigma_px / factor)
    field = cv2.resize(field, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return (field - field.mean()) / max(float(field.std()), 1e-6)


def _extend_line(points: np.ndarray, length: float) -> np.ndarray:
    """Prolong a polyline at both ends along its overall direction (first to last point)."""
    direction = points[-1] - points[0]
    direction = direction / np.linalg.norm(direction)
    return np.vstack([points[0] - length * direction, points, points[-1] + length * direction])


def _soft_tissue(patient: PhantomPatient, view: str, rng: np.random.Generator) -> np.ndarray:
    """Attenuation of the trunk or neck: skin line(s), subcutaneous fat, smooth thickness variation, air.

    Soft tissue is smooth, so it is computed on a grid of about 0.7 mm and interpolated up.
    """
    film = patient.films[view]
    full_rows, full_cols = film.shape_px
    factor = max(1, int(film.pixels_per_mm / 1.5))
    rows, cols = -(-full_rows // factor), -(-full_cols // factor)
    k = film.pixels_per_mm / factor
    # full-resolution pixel centres -> low-resolution pixel centres
    to_low = np.array([[1.0 / factor, 0.0, 0.5 / factor - 0.5], [0.0, 1.0 / factor, 0.5 / factor - 0.5], [0, 0, 1]])
    maps = to_low @ patient.body_to_image(view)
    skin_back_mm = float(rng.uniform(35.0, 60.0) if patient.region == "lumbar" else rng.uniform(22.0, 35.0))
    back, front, airway, anterior_wall = [], [], [], []
    for v, m in zip(patient.vertebrae, maps):
        anterior = 0.5 * (v.corners_mm[0] + v.corners_mm[3])
        anterior_wall.append(apply_transform(m, anterior))
        if v.name == "S1":
            continue
        spinous = next(s for s in shapes_for(v.name, patient.region, v.corners_mm) if s.name == "spinous_process")
        tip = spinous.polygon_mm[np.argmin(spinous.polygon_mm[:, 0])]
        back.append(apply_transform(m, tip - np.array([skin_back_mm, 0.0])))
        if patient.region == "cervical":
            front.append(apply_transform(m, anterior + np.array([50.0, 0.0])))
            airway.append((apply_transform(m, anterior + np.array([8.0 + 0.6 * len(airway), 0.0])),
                           apply_transform(m, anterior + np.array([22.0 + 0.8 * len(airway), 0.0]))))
    outside = 4.0 * max(rows, cols)
    back_line = _extend_line(np.array(back), outside)
    anterior_dir = film.patient_to_image[:2, 0] / np.linalg.norm(film.patient_to_image[:2, 0])  # image direction
    if front:
        polygon = np.vstack([back_line, _extend_line(np.array(front), outside)[::-1]])
    else:
        polygon = np.vstack([back_line, back_line[-1] + outside * anterior_dir, back_line[0] + outside * anterior_dir])
    tissue = np.zeros((rows, cols), np.uint8)
    cv2.fillPoly(tissue, [_fixed_point(polygon, np.zeros(2))], 255, lineType=cv2.LINE_AA, shift=_SHIFT_BITS)
    body = cv2.GaussianBlur(tissue.astype(np.float32) / 255.0, (0, 0), sigmaX=1.5 * k)
    # subcutaneous fat: a less dense layer about 12 mm deep under the skin
    fat_px = max(1, int(round(12.0 * k)))
    inner = cv2.erode(tissue, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * fat_px + 1, 2 * fat_px + 1)))
    inner = cv2.GaussianBlur(inner.astype(np.float32) / 255.0, (0, 0), sigmaX=3.0 * k)
    atten = 1.1 * body - 0.18 * (body - inner) + 0.07 * body * _smooth_field((rows, cols), rng, 30.0 * k)

    front_wall = np.array(anterior_wall)
    if patient.region == "lumbar":
        # bowel gas: irregular bubbles in front of the spine, clustered
        start = _extend_line(front_wall, outside) + 15.0 * k * anterior_dir
        region = np.vstack([start, start[-1] + outside * anterior_dir, start[0] + outside * anterior_dir])
        zone = np.zeros((rows, cols), np.uint8)
        cv2.fillPoly(zone, [_fixed_point(region, np.zeros(2))], 1, shift=_SHIFT_BITS)
        bubbles = _smooth_field((rows, cols), rng, 4.0 * k) + 0.9 * _smooth_field((rows, cols), rng, 25.0 * k)
        gas = np.clip((bubbles - 1.9) / 0.4, 0.0, 1.0) * zone
    else:
        # pharynx, larynx and trachea: an air column in front of the bodies
        left = [a for a, _ in airway]
        right = [b for _, b in airway]
        column = np.vstack([_extend_line(np.array(left), outside), _extend_line(np.array(right), outside)[::-1]])
        mask = np.zeros((rows, cols), np.uint8)
        cv2.fillPoly(mask, [_fixed_point(column, np.zeros(2))], 255, lineType=cv2.LINE_AA, shift=_SHIFT_BITS)
        gas = mask.astype(np.float32) / 255.0
    atten -= 0.35 * cv2.GaussianBlur(gas.astype(np.float32), (0, 0), sigmaX=1.2 * k)
    atten = cv2.resize(atten.astype(np.float32), (cols * factor, rows * factor), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(atten[:full_rows, :full_cols])


def render_radiograph(patient: PhantomPatient, view: str, *, quantum_noise: float = 1.0) -> np.ndarray:
    """Render one lateral radiograph of the phantom.

    Parameters
    ----------
    patient : the phantom (its `films[view]` gives the image size and the patient-to-image map)
    view : 'extension' or 'flexion'
    quantum_noise : scale of the image noise (1 = default, about 0.5 % of the signal range; 0 = none)

    Returns
    -------
    (rows, cols) uint16 image: 12-bit counts times 16 (so viewers show the full range), bone bright
    (MONOCHROME2). Deterministic: texture and noise come from ``default_rng([seed, view, stream])``.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, not {view!r}")
    film = patient.films[view]
    shape = film.shape_px
    k = film.pixels_per_mm
    rng = np.random.default_rng([patient.seed, VIEWS.index(view), _RENDER_STREAM])
    atten = _soft_tissue(patient, view, rng)
    # trabecular texture: fine streaks, longer along the spine's (roughly vertical) axis
    texture = _trabecular_texture(shape, rng, k)
    for vertebra, body_to_image in zip(patient.vertebrae, patient.body_to_image(view)):
        for bone in shapes_for(vertebra.name, patient.region, vertebra.corners_mm):
            offsets = [(np.zeros(2), 1.0)]
            if bone.bilateral_mm != (0.0, 0.0):
                half = 0.5 * np.asarray(bone.bilateral_mm)
                offsets = [(half, 0.5), (-half, 0.5)]
            for offset, weight in offsets:
                _add_polygon(
                    atten, apply_transform(body_to_image, bone.polygon_mm + offset),
                    fill=weight * bone.fill, rim=weight * bone.rim, rim_px=bone.rim_mm * k,
                    closed=bone.closed, texture=texture if bone.textured else None,
                )
    intensity = 1.0 - np.exp(-_ATTENUATION_PER_UNIT * np.maximum(atten, 0.0))
    # detector unsharpness, slight heel effect, quantum noise (SD grows with the square root of the dose)
    intensity = cv2.GaussianBlur(intensity, (0, 0), sigmaX=max(0.3, 0.2 * k))
    intensity *= np.linspace(1.0, 0.96, shape[0], dtype=np.float32)[:, None]
    noise = rng.standard_normal(shape, dtype=np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), sigmaX=0.6) * 1.6
    intensity += np.float32(0.005 * quantum_noise) * np.sqrt(np.clip(1.0 - intensity, 0.02, 1.0)) * noise
    counts = np.clip(np.round(150.0 + 3800.0 * intensity), 0, 4095).astype(np.uint16)
    return counts * np.uint16(16)
