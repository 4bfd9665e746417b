"""Clinical findings: a measurement against a reference interval, taking its own uncertainty into account.

The finding of a measure is read from its 95 % measurement interval ``value ± 1.96 SD`` (the landmark
error model's SD) against the reference limits ``[low, high]``:

* ``reduced``    the whole interval lies below ``low``;
* ``increased``  the whole interval lies above ``high``;
* ``normal``     the whole interval lies within ``[low, high]``;
* ``borderline`` the interval straddles a limit: the measurement cannot tell.

Without an uncertainty (no error model) the interval is the value itself.  Without a reference, or
without a number, there is no finding (None).
"""

from __future__ import annotations

from dataclasses import dataclass

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054

FINDINGS = ("reduced", "normal", "increased", "borderline")

#: What each finding means, per measure, in words for the report and the message column.
FINDING_WORDS = {
    ("rotation_deg", "reduced"): "less rotation than the reference (segmental rigidity in the reference's terms)",
    ("rotation_deg", "increased"): "more rotation than the reference (segmental instability in the reference's terms)",
    ("rotation_deg", "normal"): "rotation within the reference interval",
    ("rotation_deg", "borderline"): "rotation at a reference limit: the measurement's 95% interval straddles it",
    ("translation", "reduced"): "less translation than the reference",
    ("translation", "increased"): "more translation than the reference (translational instability in the "
                                  "reference's terms)",
    ("translation", "normal"): "translation within the reference interval",
    ("translation", "borderline"): "translation at a reference limit: the measurement's 95% interval straddles it",
}


@dataclass(frozen=True)
class Finding:
    """One measure of one level against its reference.

    Attributes
    ----------
    measure : 'rotation_deg' or 'translation'
    finding : one of :data:`FINDINGS`
    z : z-score against the reference mean and SD
    low, high : the measurement's 95 % interval (the value itself without an uncertainty)
    reference_low, reference_high : the reference interval
    """

    measure: str
    finding: str
    z: float
    low: float
    high: float
    reference_low: float
    reference_high: float


def measurement_interval(value: float, sd: float | None) -> tuple[float, float]:
    """The 95 % interval ``value ± 1.96 sd`` (the value itself when sd is None)."""
    half = 0.0 if sd is None else Z95 * sd
    return value - half, value + half


def classify(low: float, high: float, reference_low: float, reference_high: float) -> str:
    """The finding of a measurement interval ``[low, high]`` against a reference interval."""
    if high < reference_low:
        return "reduced"
    if low > reference_high:
        return "increased"
    if low >= reference_low and high <= reference_high:
        return "normal"
    return "borderline"


def assess(measure: str, value: float | None, sd: float | None, reference) -> Finding | None:
    """The finding of a measure (``'rotation_deg'`` or ``'translation'``) against a
    :class:`~fcr_clinic.analysis.reference.ReferenceInterval`, or None without value or reference."""
    if value is None or reference is None:
        return None
    ref_low, ref_high, _ = reference.limits(measure)
    low, high = measurement_interval(value, sd)
    return Finding(measure, classify(low, high, ref_low, ref_high), reference.z(measure, value), low, high,
                   ref_low, ref_high)
