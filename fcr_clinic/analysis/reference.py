"""Normative reference intervals, per region, with their provenance.

Only reference data whose source can be cited and checked are shipped.  Lumbar: Abbott et al. 2006,
BMC Musculoskelet Disord 7:45, Table 5 (30 asymptomatic volunteers, L2-L3 to L5-S1; interval = mean
± 2 SD as printed).  The same paper's second model (each level's share of the total lumbar motion)
is not shipped: its reference numbers could not be verified from the paper's published text.  No
cervical or thoracic reference is shipped, so those levels get no finding.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

from fcr_clinic.landmarks.model import VERTEBRA_INDEX

REFERENCE_CITATION = ("Abbott JH et al. Lumbar segmental mobility disorders. BMC Musculoskeletal Disorders "
                      "2006;7:45, Table 5 (30 asymptomatic volunteers; interval = mean ± 2 SD)")
REFERENCE_TRANSLATION_NOTE = ("The reference translation protocol may differ in detail from fcr_clinic's "
                              "definition; translation comparisons are indicative.")
#: What the first (Gaussian) model cannot do, said wherever its findings are shown.
REFERENCE_RIGIDITY_NOTE = ("Its lower rotation limits at L4-L5 (−2.4°) and L5-S1 (−5.7°) are below zero, so a "
                           "stiff L4-L5 or L5-S1 (rotation near 0°) reads as normal: this model cannot call "
                           "rigidity there.")
#: Why the paper's second model is not offered.
SHARE_MODEL_NOTE = ("The paper's second model (each level's share of the total lumbar motion against a reference "
                    "share) is not offered: its reference numbers could not be verified from the published text. "
                    "Each level's share of the measured total is reported for information.")

def region_of(vertebra: str) -> str:
    """'cervical' (C1-C7), 'thoracic' (T1-T12) or 'lumbar' (L1-L6, S1) for a vertebra name."""
    if vertebra not in VERTEBRA_INDEX:
        raise ValueError(f"unknown vertebra {vertebra!r}")
    return {"C": "cervical", "T": "thoracic"}.get(vertebra[0], "lumbar")


def level_region(upper: str) -> str:
    """The region of a motion segment: that of its upper vertebra (C7-T1 is cervical, L5-S1 lumbar)."""
    return region_of(upper)


@dataclass(frozen=True)
class ReferenceInterval:
    """Reference values of one level: rotation in degrees, translation in units of body depth."""

    level: str
    rotation_mean_deg: float
    rotation_sd_deg: float
    rotation_low_deg: float
    rotation_high_deg: float
    translation_mean: float
    translation_sd: float
    translation_low: float
    translation_high: float
    source: str = "Abbott 2006"

    def limits(self, measure: str) -> tuple[float, float, float] | None:
        """(low, high, mean) of ``'rotation_deg'`` or ``'translation'``; None for other measures."""
        if measure == "rotation_deg":
            return self.rotation_low_deg, self.rotation_high_deg, self.rotation_mean_deg
        if measure == "translation":
            return self.translation_low, self.translation_high, self.translation_mean
        return None

    def z(self, measure: str, value: float) -> float:
        """z-score of a value against the reference mean and SD of a measure."""
        mean, sd = ((self.rotation_mean_deg, self.rotation_sd_deg) if measure == "rotation_deg"
                    else (self.translation_mean, self.translation_sd))
        return (value - mean) / sd


@lru_cache(maxsize=1)
def reference_intervals() -> dict[str, ReferenceInterval]:
    """The shipped lumbar reference table, keyed by level name (e.g. 'L4-L5')."""
    text = resources.files("fcr_clinic.data").joinpath("reference_abbott2006.csv").read_text(encoding="utf-8")
    rows = csv.DictReader(text.splitlines())
    return {row["level"]: ReferenceInterval(level=row["level"], **{k: float(v) for k, v in row.items() if k != "level"})
            for row in rows}


def reference_for(level: str) -> ReferenceInterval | None:
    """The reference interval of a level, or None where no checkable reference exists."""
    return reference_intervals().get(level)
