"""Words and number formats shared by the figures and the report (one place, so they agree)."""

from __future__ import annotations

from fcr_clinic.analysis.levels import FLAG_DESCRIPTIONS, LevelResult

#: Words shown for each status.
STATUS_WORDS = {"ok": "ok", "unreliable": "unreliable", "failed": "failed"}

#: What each status means, for a legend or the method section.
STATUS_MEANINGS = {
    "ok": "numbers can be used",
    "unreliable": "numbers are given but are not to be trusted",
    "failed": "no numbers could be computed",
}


def fmt(value: float | None, digits: int, unit: str = "") -> str:
    """A number with fixed decimals, a true minus sign and its unit; an en dash when undefined.

    Parameters
    ----------
    value : the number or None
    digits : decimals shown
    unit : appended as is (e.g. ``'°'``, ``' mm'``, ``' h'``)
    """
    if value is None:
        return "–"
    text = f"{value:.{digits}f}"
    if float(text) == 0.0:
        text = text.lstrip("-")
    return text.replace("-", "−") + unit


def flag_words(flag: str) -> str:
    """A flag in plain words (the flag itself when it is not in the vocabulary)."""
    return FLAG_DESCRIPTIONS.get(flag, flag.replace("_", " "))


def status_sentence(level: LevelResult) -> str:
    """One plain sentence: the level, its status and why (the analysis' own message, else its flags)."""
    if level.status == "ok":
        return f"{level.level}: ok, rotation {fmt(level.rotation_deg, 1, '°')}."
    verdict = "unreliable (numbers given, not to be trusted)" if level.status == "unreliable" else "failed (no numbers)"
    reason = level.message or "; ".join(flag_words(f) for f in level.flags)
    return f"{level.level}: {verdict}: {reason}." if reason else f"{level.level}: {verdict}."


def with_mm(dimensionless: str, mm: float | None) -> str:
    """'0.12 h (3.4 mm)', or the dimensionless text alone when uncalibrated."""
    return dimensionless if mm is None else f"{dimensionless} ({fmt(mm, 1, ' mm')})"


def key_numbers(level: LevelResult) -> list[tuple[str, str]]:
    """(name, value) pairs of a level's key numbers, formatted for display.

    Rotation in degrees (positive in flexion), FCR in units of the lower vertebra's height h (and mm
    when calibrated), scale, residual (h), translation in units of depth d (and mm).
    """
    rotation = fmt(level.rotation_deg, 1, "°")
    if level.rotation_sd_deg is not None:
        rotation += f" ± {fmt(level.rotation_sd_deg, 1, '°')} (1 SD)"
    pairs = [
        ("rotation", rotation),
        ("FCR x (anterior)", with_mm(fmt(level.fcr_x, 2, " h"), level.fcr_x_mm)),
        ("FCR y (cranial)", with_mm(fmt(level.fcr_y, 2, " h"), level.fcr_y_mm)),
        ("scale", fmt(level.scale, 3)),
        ("residual", fmt(level.residual, 3, " h")),
        ("translation", with_mm(fmt(level.translation, 3, " d"), level.translation_mm)),
        ("status", STATUS_WORDS.get(level.status, level.status)),
    ]
    if level.fcr_sd_major is not None and level.fcr_sd_minor is not None:
        pairs.insert(3, ("FCR 1-SD ellipse", f"{fmt(level.fcr_sd_major, 2)} × {fmt(level.fcr_sd_minor, 2, ' h')}"))
    return pairs
