"""Per-level results: the motion of each upper vertebra relative to the one below, from extension
to flexion, with status and flags (CONVENTIONS.md sections 3-4).

All levels of a patient are computed in one batched call of the kinematics.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from fcr_clinic.analysis.frames import VertebraFrame, vertebra_frame
from fcr_clinic.analysis.uncertainty import level_uncertainty
from fcr_clinic.analysis.reference import ReferenceInterval, reference_intervals
from fcr_clinic.kinematics import PlanarMotion, planar_motion
from fcr_clinic.landmarks.model import AI, PI, VERTEBRA_INDEX, VIEWS, Landmarks, level_name
from fcr_clinic.landmarks.validation import ValidationReport

#: Column order of levels.csv (CONVENTIONS.md section 4, plus the rotation z-score of issue 4).
LEVEL_COLUMNS = (
    "patient_id", "level", "upper", "lower", "rotation_deg", "scale", "residual", "fcr_x", "fcr_y",
    "fcr_x_mm", "fcr_y_mm", "translation", "translation_mm", "fcr_sd_major", "fcr_sd_minor",
    "fcr_ellipse_deg", "rotation_sd_deg", "rotation_z", "status", "flags", "message",
)

#: The flag vocabulary, with what each flag means.
FLAG_DESCRIPTIONS = {
    "small_rotation": "rotation below the minimum: the centre of rotation is not reliable",
    "scale_out_of_range": "the fitted scale differs from 1 by more than allowed: the motion was not rigid "
                          "(digitisation error or a change of projection)",
    "high_residual": "the least-squares residual is high: the corners do not move as one rigid body",
    "paradoxical_motion": "negative rotation: the upper vertebra extended relative to the lower going into "
                          "flexion (seen at lower lumbar levels; if at every level, the views may be swapped)",
    "views_swapped": "every level rotates negatively beyond the minimum: the flexion and extension views look "
                     "swapped",
    "missing_landmarks": "computed from fewer than four corners of the upper vertebra",
    "partial_reference": "the lower vertebra has only its superior corners: its endplate defines the frame",
    "uncalibrated": "no pixel spacing: millimetre values are empty",
    "outside_reference_range": "rotation or translation outside the reference interval (mean ± 2 SD)",
    "detector_plane_spacing": "pixel spacing is at the detector plane: millimetres are not corrected for "
                              "radiographic magnification",
    "unusable_landmarks": "the corners of a vertebra of this level failed validation",
}


#: Flags that make a level ``unreliable`` (the others only inform).
UNRELIABLE_FLAGS = frozenset({"small_rotation", "views_swapped", "scale_out_of_range", "high_residual",
                              "missing_landmarks"})

#: Below this |rotation| the FCR is left empty (undefined): it would lie hundreds of vertebral
#: heights away (|v| / (2 sin(theta/2))) and carries no information; such levels are
#: ``small_rotation`` anyway.
MIN_FCR_ROTATION_DEG = 0.1


@dataclass(frozen=True)
class AnalysisSettings:
    """Thresholds of the per-level flags.

    Attributes
    ----------
    min_rotation_deg : below this |rotation| a level is ``unreliable`` (``small_rotation``);
        5° after Pearcy & Bogduk and clinical practice.
    max_scale_deviation : ``|scale - 1|`` above this flags ``scale_out_of_range``.
    max_residual : residual (units of h) above this flags ``high_residual``.  Default 0.15 h: McCane
        et al. report a mean residual of 0.0775 for 32 clinical L2 segments with the same corner
        protocol, which corresponds to a corner noise of about 0.028 h per coordinate; at that noise
        0.15 h is the 99th percentile of the residual (simulated), while a single corner misplaced
        by delta raises the residual by delta / sqrt(2), so one corner off by more than ~0.21 h
        (about 6 mm on a lumbar body) is flagged on its own.
    lenient : recoverable landmark problems become warnings and flags instead of errors.
    landmark_sd_mm : SD of each digitised corner coordinate, mm (the landmark error model of the
        uncertainty columns).  Default 0.5 mm, the order of the inter-observer corner
        reproducibility reported for the Frobin four-corner protocol; set it from your own
        repeatability study.
    landmark_sd_px : the same in pixels; overrides ``landmark_sd_mm`` and serves uncalibrated films.
    uncertainty_draws : Monte Carlo draws (0: no uncertainty, columns left empty).
    uncertainty_seed : seed of the draws (the same input gives the same numbers).
    """

    min_rotation_deg: float = 5.0
    max_scale_deviation: float = 0.05
    max_residual: float = 0.15
    lenient: bool = False
    landmark_sd_mm: float = 0.5
    landmark_sd_px: float | None = None
    uncertainty_draws: int = 2000
    uncertainty_seed: int = 0

    def landmark_sd(self, mm_per_pixel: dict[str, tuple[float, float] | None]) -> dict[str, float] | None:
        """Per-view SD of a corner coordinate in the units the geometry is measured in (mm when both
        views are calibrated, else px), or None when it cannot be known or is switched off."""
        if self.uncertainty_draws <= 0:
            return None
        calibrated = all(mm_per_pixel.get(view) for view in VIEWS)
        if self.landmark_sd_px is not None:
            # px -> mm with the mean of row and column spacing (exact for square pixels)
            return {view: float(self.landmark_sd_px) * (sum(mm_per_pixel[view]) / 2 if calibrated else 1.0)
                    for view in VIEWS}
        return {view: float(self.landmark_sd_mm) for view in VIEWS} if calibrated else None

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ViewGeometry:
    """Where a level sits in one radiograph (for overlays), image px.

    ``fcr_px`` is the FCR drawn at its place in this view; ``upper_in_frame``/``lower_in_frame``
    are the corners (4, 2) in the lower frame, in units of this view's h.
    """

    origin_px: tuple[float, float]
    x_axis: tuple[float, float]
    y_axis: tuple[float, float]
    height_px: float
    depth_px: float
    fcr_px: tuple[float, float] | None
    upper_in_frame: list[list[float]]
    lower_in_frame: list[list[float]]


@dataclass(frozen=True)
class LevelResult:
    """One motion segment's result; numbers are None where undefined (written as empty cells)."""

    level: str
    upper: str
    lower: str
    status: str
    flags: tuple[str, ...]
    message: str
    rotation_deg: float | None = None
    scale: float | None = None
    residual: float | None = None
    fcr_x: float | None = None
    fcr_y: float | None = None
    fcr_x_mm: float | None = None
    fcr_y_mm: float | None = None
    translation: float | None = None
    translation_mm: float | None = None
    fcr_sd_major: float | None = None
    fcr_sd_minor: float | None = None
    fcr_ellipse_deg: float | None = None
    rotation_sd_deg: float | None = None
    rotation_z: float | None = None
    n_points: int = 0
    geometry: dict[str, ViewGeometry] = field(default_factory=dict)

    def row(self, patient_id: str) -> dict:
        """A levels.csv row."""
        values = asdict(self)
        values["patient_id"] = patient_id
        values["flags"] = ";".join(self.flags)
        return {c: values.get(c) for c in LEVEL_COLUMNS}

    def to_dict(self) -> dict:
        return asdict(self)


def find_levels(landmarks: Landmarks) -> list[tuple[str, str]]:
    """(upper, lower) pairs of adjacent vertebrae digitised in both views (L5-S1 when there is no L6)."""
    common = sorted(set(landmarks.corners.get("extension", {})) & set(landmarks.corners.get("flexion", {})),
                    key=VERTEBRA_INDEX.__getitem__)
    return [(u, l) for u, l in zip(common, common[1:])
            if VERTEBRA_INDEX[l] == VERTEBRA_INDEX[u] + 1 or (u == "L5" and l == "S1")]


def _none_if_nan(value) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


@dataclass(frozen=True)
class SegmentKinematics:
    """The numbers of a batch of levels, leading dimensions ``B`` (e.g. levels, or draws x levels).

    ``motion`` is the planar motion of the upper vertebra's normalised corners from extension to
    flexion (radians, counter-clockwise in the lower frame); ``rotation_deg`` follows the contract's
    sign (positive in flexion); ``translation`` is in units of d; ``frames``/``upper_norm``/
    ``lower_norm`` are per view (corners in the lower frame, units of that view's h).
    """

    motion: PlanarMotion
    rotation_deg: np.ndarray
    translation: np.ndarray
    frames: dict[str, VertebraFrame]
    upper_norm: dict[str, np.ndarray]
    lower_norm: dict[str, np.ndarray]


def segment_kinematics(upper: dict[str, np.ndarray], lower: dict[str, np.ndarray]) -> SegmentKinematics:
    """Frames of the vertebrae below, normalisation per view and the motion from extension to flexion.

    Parameters
    ----------
    upper, lower : per view, corners ``(B, 4, 2)`` in image px (AS, PS, PI, AI; NaN where missing;
        a lower vertebra with NaN inferior corners is a superior-only reference)
    """
    frames, upper_norm, lower_norm, endplate_x = {}, {}, {}, {}
    for view in VIEWS:
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows are failed levels, reported as such
            frame = vertebra_frame(lower[view], above_centroid=np.nanmean(upper[view], axis=-2))
            upper_frame = frame.to_frame(upper[view])
            lower_frame = frame.to_frame(lower[view])
        frames[view] = frame
        upper_norm[view] = upper_frame / frame.height[..., None, None]
        lower_norm[view] = lower_frame / frame.height[..., None, None]
        endplate_x[view] = ((upper_frame[..., PI, 0] + upper_frame[..., AI, 0]) / 2) / frame.depth
    motion = planar_motion(upper_norm["extension"], upper_norm["flexion"])  # from extension to flexion
    return SegmentKinematics(
        motion=motion,
        rotation_deg=-np.degrees(motion.rotation),  # positive in flexion: minus the CCW angle (x anterior, y cranial)
        translation=endplate_x["flexion"] - endplate_x["extension"],
        frames=frames, upper_norm=upper_norm, lower_norm=lower_norm,
    )


def _uncertainty_fields(uncertainty, i: int, fcr_defined: bool) -> dict:
    if uncertainty is None:
        return {}
    fields = {"rotation_sd_deg": _none_if_nan(uncertainty.rotation_sd_deg[i])}
    if fcr_defined:
        fields.update(fcr_sd_major=_none_if_nan(uncertainty.fcr_sd_major[i]),
                      fcr_sd_minor=_none_if_nan(uncertainty.fcr_sd_minor[i]),
                      fcr_ellipse_deg=_none_if_nan(uncertainty.fcr_ellipse_deg[i]))
    return fields


def compute_levels(
    landmarks: Landmarks,
    validation: ValidationReport,
    mm_per_pixel: dict[str, tuple[float, float] | None],
    settings: AnalysisSettings = AnalysisSettings(),
    spacing_flags: tuple[str, ...] = (),
    reference: dict[str, ReferenceInterval] | None = None,
) -> list[LevelResult]:
    """Compute every level of a patient.

    Parameters
    ----------
    landmarks : the patient's corners (image px)
    validation : its validation report; unusable vertebrae fail their levels, missing corners of an
        upper vertebra are left out of the fit (flag ``missing_landmarks``)
    mm_per_pixel : per view (row, col) spacing in mm, or None when uncalibrated
    settings : flag thresholds
    spacing_flags : calibration remarks that apply to every level (e.g. ``detector_plane_spacing``)
    reference : reference intervals by level (default: the shipped Abbott 2006 table)
    """
    reference = reference_intervals() if reference is None else reference
    pairs = find_levels(landmarks)
    if not pairs:
        return []
    corners = {view: (np.stack([landmarks.corners[view][u] for u, _ in pairs]),
                      np.stack([landmarks.corners[view][l] for _, l in pairs])) for view in VIEWS}
    calibrated = all(mm_per_pixel.get(v) for v in VIEWS)
    # Geometry is measured in physical units when the spacing is known (so non-square pixels are
    # handled), else in pixels; normalisation by h makes the two the same for square pixels.
    to_work = {v: np.array([mm_per_pixel[v][1], mm_per_pixel[v][0]]) if calibrated else np.ones(2) for v in VIEWS}
    upper_work = {v: corners[v][0] * to_work[v] for v in VIEWS}
    lower_work = {v: corners[v][1] * to_work[v] for v in VIEWS}
    kin = segment_kinematics(upper_work, lower_work)
    frames, upper_norm, lower_norm, motion = kin.frames, kin.upper_norm, kin.lower_norm, kin.motion
    rotation_deg, translation = kin.rotation_deg, kin.translation
    fcr = np.where((np.abs(rotation_deg) < MIN_FCR_ROTATION_DEG)[:, None], np.nan, motion.fcr)

    sigma = settings.landmark_sd(mm_per_pixel)
    uncertainty = None
    if sigma is not None:
        uncertainty = level_uncertainty(upper_work, lower_work, frames, sigma, settings.uncertainty_draws,
                                        settings.uncertainty_seed)

    # Where each level sits in the images, for overlays: frames in pixels, the FCR mapped back to pixels.
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        display = {v: vertebra_frame(corners[v][1], above_centroid=np.nanmean(corners[v][0], axis=-2)) for v in VIEWS}
    fcr_image = {v: frames[v].to_image((fcr * frames[v].height[:, None])[:, None, :])[:, 0] / to_work[v]
                 for v in VIEWS}
    if calibrated:
        h_mm = (frames["extension"].height + frames["flexion"].height) / 2
        d_mm = (frames["extension"].depth + frames["flexion"].depth) / 2
    else:
        h_mm = d_mm = np.full(len(pairs), np.nan)
    defined = np.isfinite(rotation_deg) & (motion.n_points >= 3)
    all_negative = bool(np.any(defined)) and bool(np.all(rotation_deg[defined] <= -settings.min_rotation_deg))

    results = []
    for i, (upper, lower) in enumerate(pairs):
        name = level_name(upper, lower)
        flags: list[str] = []
        reasons: list[str] = []
        failed_reasons = [validation.unusable[(v, vert)] for v in VIEWS for vert in (upper, lower)
                          if (v, vert) in validation.unusable]
        if failed_reasons:
            flags.append("unusable_landmarks")
        for view in VIEWS:
            if (view, lower) in validation.missing_corners:
                flags.append("missing_landmarks")
                failed_reasons.append(f"{lower} lacks corner(s) {', '.join(validation.missing_corners[(view, lower)])} "
                                      f"in {view}: its frame is undefined")
        if bool(frames["extension"].partial[i] or frames["flexion"].partial[i]):
            flags.append("partial_reference")
        if motion.n_points[i] < 3 and not failed_reasons:
            failed_reasons.append(f"only {int(motion.n_points[i])} corner(s) of {upper} are present in both views; "
                                  "at least three are needed")
        if not failed_reasons and not motion.ok[i]:
            failed_reasons.append(motion.message(i))
        if failed_reasons:
            results.append(LevelResult(level=name, upper=upper, lower=lower, status="failed",
                                       flags=tuple(dict.fromkeys(flags)),
                                       message="; ".join(dict.fromkeys(failed_reasons))))
            continue

        if motion.n_points[i] < 4:
            flags.append("missing_landmarks")
            reasons.append(f"computed from {int(motion.n_points[i])} of 4 corners of {upper}")
        if not calibrated:
            flags.append("uncalibrated")
        flags.extend(spacing_flags)  # duplicates go with dict.fromkeys below
        rot = float(rotation_deg[i])
        if abs(rot) < settings.min_rotation_deg:
            flags.append("small_rotation")
            reasons.append(f"rotation {rot:.1f}° is below {settings.min_rotation_deg:g}°: "
                           + ("the centre of rotation is undefined" if abs(rot) < MIN_FCR_ROTATION_DEG
                              else "the centre of rotation is not reliable"))
        if rot < 0:
            flags.append("paradoxical_motion")
            if all_negative:
                flags.append("views_swapped")
                reasons.append(f"rotation {rot:.1f}° is negative, as at every level of this patient: the "
                               "flexion and extension views look swapped")
        scale = float(motion.scale[i])
        if abs(scale - 1) > settings.max_scale_deviation:
            flags.append("scale_out_of_range")
            reasons.append(f"scale {scale:.3f} differs from 1 by more than {settings.max_scale_deviation:g}: "
                           "the motion is not rigid (check the corners)")
        residual = float(motion.residual[i])
        if residual > settings.max_residual:
            flags.append("high_residual")
            reasons.append(f"residual {residual:.3f} h exceeds {settings.max_residual:g} h: the corners do not "
                           "move as one rigid body (check the corners)")
        trans = _none_if_nan(translation[i])
        if trans is None:
            reasons.append(f"translation undefined: {upper} lacks an inferior corner")
        ref = reference.get(name)
        rotation_z = None
        if ref is not None:
            rotation_z = (rot - ref.rotation_mean_deg) / ref.rotation_sd_deg
            outside = ref.position("rotation_deg", rot) != "within"
            if trans is not None:
                outside |= ref.position("translation", trans) != "within"
            if outside:
                flags.append("outside_reference_range")
        unreliable = bool(set(flags) & UNRELIABLE_FLAGS)
        fcr_i = fcr[i]
        geometry = {}
        for view in VIEWS:
            frame = display[view]
            fcr_px = tuple(float(c) for c in fcr_image[view][i]) if np.all(np.isfinite(fcr_i)) else None
            geometry[view] = ViewGeometry(
                origin_px=tuple(float(c) for c in frame.origin[i]),
                x_axis=tuple(float(c) for c in frame.x_axis[i]),
                y_axis=tuple(float(c) for c in frame.y_axis[i]),
                height_px=float(frame.height[i]),
                depth_px=float(frame.depth[i]),
                fcr_px=fcr_px,
                upper_in_frame=upper_norm[view][i].tolist(),
                lower_in_frame=lower_norm[view][i].tolist(),
            )
        results.append(LevelResult(
            level=name, upper=upper, lower=lower,
            status="unreliable" if unreliable else "ok",
            flags=tuple(dict.fromkeys(flags)),
            message="; ".join(reasons),
            rotation_deg=rot,
            scale=scale,
            residual=residual,
            fcr_x=_none_if_nan(fcr_i[0]),
            fcr_y=_none_if_nan(fcr_i[1]),
            fcr_x_mm=_none_if_nan(fcr_i[0] * h_mm[i]),
            fcr_y_mm=_none_if_nan(fcr_i[1] * h_mm[i]),
            translation=trans,
            translation_mm=None if trans is None else _none_if_nan(trans * d_mm[i]),
            rotation_z=rotation_z,
            **_uncertainty_fields(uncertainty, i, fcr_defined=bool(np.all(np.isfinite(fcr_i)))),
            n_points=int(motion.n_points[i]),
            geometry=geometry,
        ))
    return results
