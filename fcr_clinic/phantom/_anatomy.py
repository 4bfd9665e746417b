"""Anatomical tables for the phantom: mean vertebral body sizes, disc heights and segmental motion.

All lengths in millimetres, angles in degrees.  Values are typical adult figures (lumbar body depth
about 35-45 mm, height about 24-30 mm, discs 8-12 mm mean height; cervical bodies about 15-18 mm deep
and 13-16 mm high, discs 4-6 mm), chosen to look right on a film, not to be a normative data set.
Each patient draws multiplicative jitter around them.
"""

from __future__ import annotations

from dataclasses import dataclass

CORNERS: tuple[str, ...] = (
    "anterior_superior",
    "posterior_superior",
    "posterior_inferior",
    "anterior_inferior",
)
"""The four corners (Frobin et al.), in the order used for every (4, 2) corner array."""

SUPERIOR_CORNERS: tuple[str, ...] = CORNERS[:2]


@dataclass(frozen=True)
class BodyTable:
    """Mean size of one vertebral body.

    Attributes
    ----------
    name : vertebra name, e.g. 'L4'
    depth_superior_mm, depth_inferior_mm : antero-posterior length of the superior / inferior endplate
    height_anterior_mm, height_posterior_mm : anterior (AS-AI) and posterior (PS-PI) body heights
    """

    name: str
    depth_superior_mm: float
    depth_inferior_mm: float
    height_anterior_mm: float
    height_posterior_mm: float


@dataclass(frozen=True)
class LevelTable:
    """Mean disc geometry and flexion-extension motion of one motion segment.

    Attributes
    ----------
    level : 'UPPER-LOWER'
    disc_anterior_mm, disc_posterior_mm : disc height at the anterior and posterior margins
    rotation_mean_deg, rotation_sd_deg : extension-to-flexion rotation (positive in flexion) of controls
    patient_rotation_factor : multiplier applied to the rotation of the 'patient' group (1 = no effect)
    """

    level: str
    disc_anterior_mm: float
    disc_posterior_mm: float
    rotation_mean_deg: float
    rotation_sd_deg: float
    patient_rotation_factor: float = 1.0


@dataclass(frozen=True)
class RegionTable:
    """Everything the generator needs for one spinal region, bodies listed cranial to caudal.

    Attributes
    ----------
    region : 'lumbar' or 'cervical'
    bodies : one BodyTable per vertebra, cranial first
    levels : one LevelTable per adjacent pair, cranial first
    base_slope_deg : (min, max) slope of the lowest vertebra's superior endplate (sacral slope / T1 slope),
        anterior edge lower than posterior
    base_flexion_deg : (min, max) extra forward tilt of the lowest vertebra in the flexion film
    default_lowest_corners : 'superior' or 'all', which corners of the lowest vertebra are digitised
    """

    region: str
    bodies: tuple[BodyTable, ...]
    levels: tuple[LevelTable, ...]
    base_slope_deg: tuple[float, float]
    base_flexion_deg: tuple[float, float]
    default_lowest_corners: str


LUMBAR = RegionTable(
    region="lumbar",
    bodies=(
        BodyTable("L1", 35.0, 36.0, 26.0, 26.0),
        BodyTable("L2", 37.0, 38.0, 27.0, 27.0),
        BodyTable("L3", 39.0, 40.0, 27.0, 27.5),
        BodyTable("L4", 40.0, 41.0, 27.5, 26.5),
        BodyTable("L5", 41.0, 41.5, 29.0, 23.5),
        # S1: superior endplate and the S1-S2 junction (the sacrum tapers caudally)
        BodyTable("S1", 45.0, 36.0, 26.0, 23.0),
    ),
    levels=(
        LevelTable("L1-L2", 10.0, 6.5, 7.5, 2.5),
        LevelTable("L2-L3", 11.5, 7.0, 9.5, 2.5),
        LevelTable("L3-L4", 13.0, 7.5, 10.5, 2.5),
        LevelTable("L4-L5", 14.0, 7.0, 11.5, 2.5, patient_rotation_factor=0.45),
        LevelTable("L5-S1", 15.0, 6.0, 9.0, 2.5, patient_rotation_factor=0.40),
    ),
    base_slope_deg=(34.0, 44.0),
    base_flexion_deg=(8.0, 20.0),
    default_lowest_corners="superior",
)

CERVICAL = RegionTable(
    region="cervical",
    bodies=(
        BodyTable("C2", 15.5, 16.5, 15.5, 15.0),
        BodyTable("C3", 15.0, 15.5, 13.0, 13.5),
        BodyTable("C4", 15.0, 15.5, 13.0, 13.5),
        BodyTable("C5", 15.5, 16.0, 13.0, 13.5),
        BodyTable("C6", 16.0, 16.5, 13.5, 14.0),
        BodyTable("C7", 16.5, 17.0, 14.5, 14.5),
        BodyTable("T1", 17.5, 18.0, 16.0, 16.5),
    ),
    levels=(
        LevelTable("C2-C3", 5.0, 3.5, 9.0, 3.0),
        LevelTable("C3-C4", 5.5, 3.5, 13.0, 3.0),
        LevelTable("C4-C5", 5.5, 3.5, 15.0, 3.0, patient_rotation_factor=0.6),
        LevelTable("C5-C6", 5.5, 3.5, 15.0, 3.0, patient_rotation_factor=0.45),
        LevelTable("C6-C7", 5.0, 3.5, 11.0, 3.0, patient_rotation_factor=0.5),
        LevelTable("C7-T1", 4.5, 3.8, 6.0, 2.0),
    ),
    base_slope_deg=(18.0, 30.0),
    base_flexion_deg=(3.0, 10.0),
    default_lowest_corners="all",
)

REGIONS: dict[str, RegionTable] = {"lumbar": LUMBAR, "cervical": CERVICAL}

ROTATION_LIMITS_DEG: dict[str, tuple[float, float]] = {"lumbar": (2.0, 15.0), "cervical": (2.0, 20.0)}
"""Physiological clip range of the per-level rotation, degrees."""
