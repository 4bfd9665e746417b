"""Normative lumbar reference intervals (Abbott et al. 2006, BMC Musculoskelet Disord 7:45, Table 5)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

REFERENCE_CITATION = ("Abbott JH et al. Lumbar segmental mobility disorders. BMC Musculoskeletal Disorders "
                      "2006;7:45, Table 5 (30 asymptomatic volunteers; interval = mean ± 2 SD)")
REFERENCE_TRANSLATION_NOTE = ("The reference translation protocol may differ in detail from fcr_clinic's "
                              "definition; translation comparisons are indicative.")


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

    def limits(self, measure: str) -> tuple[float, float, float] | None:
        """(low, high, mean) of ``'rotation_deg'`` or ``'translation'``; None for other measures."""
        if measure == "rotation_deg":
            return self.rotation_low_deg, self.rotation_high_deg, self.rotation_mean_deg
        if measure == "translation":
            return self.translation_low, self.translation_high, self.translation_mean
        return None

    def position(self, measure: str, value: float) -> str:
        """'below', 'within' or 'above' the interval of a measure (the interval's ends are within)."""
        low, high, _ = self.limits(measure)
        return "below" if value < low else "above" if value > high else "within"


@lru_cache(maxsize=1)
def reference_intervals() -> dict[str, ReferenceInterval]:
    """The shipped reference table, keyed by level name (e.g. 'L4-L5')."""
    text = resources.files("fcr_clinic.data").joinpath("reference_abbott2006.csv").read_text(encoding="utf-8")
    rows = csv.DictReader(text.splitlines())
    return {row["level"]: ReferenceInterval(level=row["level"], **{k: float(v) for k, v in row.items() if k != "level"})
            for row in rows}
