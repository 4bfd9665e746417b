"""The report model: plain data (sections of paragraphs, tables and images) built from a
:class:`~fcr_clinic.analysis.patient.PatientResult`.

Both renderers (:mod:`.pdf` and :mod:`.html`) draw this model and nothing else, so the PDF and the
HTML always say the same thing.  No number is computed here: values are formatted from the result.
"""

from __future__ import annotations

import platform
from dataclasses import dataclass
from typing import Union

import matplotlib

from fcr_clinic import __version__
from fcr_clinic.analysis.levels import AnalysisSettings, LevelResult
from fcr_clinic.analysis.patient import PatientResult, ViewImage, software_versions
from fcr_clinic.analysis.reference import (REFERENCE_CITATION, REFERENCE_TRANSLATION_NOTE, ReferenceInterval,
                                          reference_intervals)
from fcr_clinic.landmarks.model import VIEWS
from fcr_clinic.plotting.level import plot_level
from fcr_clinic.plotting.output import png_bytes
from fcr_clinic.plotting.overlay import plot_view_overlay
from fcr_clinic.plotting.reference import plot_levels_vs_reference
from fcr_clinic.plotting.text import STATUS_MEANINGS, STATUS_WORDS, flag_words, fmt, status_sentence

DISCLAIMER = ("Research tool, not a diagnostic device. The numbers depend on the digitised landmarks; "
              "check the overlays before using them, and do not base a diagnosis or treatment on this report alone.")

#: DICOM identifiers shown with ``show_identifiers`` (attribute keyword, label), in this order.
IDENTIFIER_FIELDS = (
    ("PatientName", "Patient name"), ("PatientID", "DICOM patient ID"), ("PatientBirthDate", "Birth date"),
    ("PatientSex", "Sex"), ("StudyDate", "Study date"), ("AcquisitionDate", "Acquisition date"),
    ("StudyTime", "Study time"), ("StudyDescription", "Study"), ("AccessionNumber", "Accession number"),
    ("InstitutionName", "Institution"),
)


@dataclass(frozen=True)
class Paragraph:
    """Text; ``style`` is 'body', 'note' (highlighted box), 'warning' or 'small'."""

    text: str
    style: str = "body"


@dataclass(frozen=True)
class BulletList:
    """Items shown as a bulleted list."""

    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table of text cells.

    Attributes
    ----------
    columns : header texts
    rows : cell texts, one tuple per row
    widths : relative column widths (the renderers scale them to the page)
    row_status : per row a status ('ok', 'unreliable', 'failed') or '' (for styling only)
    numeric : per column True when it holds numbers (right-aligned)
    """

    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    widths: tuple[float, ...]
    row_status: tuple[str, ...] = ()
    numeric: tuple[bool, ...] = ()


@dataclass(frozen=True)
class Image:
    """A PNG figure: ``name`` is its file name in the output folder."""

    name: str
    png: bytes
    caption: str
    alt: str


@dataclass(frozen=True)
class ImageRow:
    """Images shown side by side (equal widths)."""

    images: tuple[Image, ...]


Block = Union[Paragraph, BulletList, Table, ImageRow]


@dataclass(frozen=True)
class Section:
    """A titled part of the report."""

    title: str
    blocks: tuple[Block, ...]


@dataclass(frozen=True)
class ReportModel:
    """Everything a report shows, as plain data."""

    title: str
    patient_id: str  # identifies the report in its footer and metadata
    subtitle: str
    disclaimer: str
    software: str
    sections: tuple[Section, ...]

    def images(self) -> list[Image]:
        """Every image of the report, in order of appearance."""
        return [image for section in self.sections for block in section.blocks if isinstance(block, ImageRow)
                for image in block.images]


# ----------------------------------------------------------------------------- sections
def _key_value_table(pairs: list[tuple[str, str]]) -> Table:
    return Table(columns=("", ""), rows=tuple(pairs), widths=(1.0, 2.6))


def _dicom_date(text: str) -> str:
    """DICOM DA 'YYYYMMDD' as 'YYYY-MM-DD' (anything else unchanged)."""
    return f"{text[:4]}-{text[4:6]}-{text[6:8]}" if len(text) == 8 and text.isdigit() else text


def _dicom_time(text: str) -> str:
    """DICOM TM 'HHMMSS[.frac]' as 'HH:MM:SS' (anything else unchanged)."""
    head = text.split(".")[0]
    return f"{head[:2]}:{head[2:4]}:{head[4:6]}" if len(head) == 6 and head.isdigit() else text


def _identifier_pairs(result: PatientResult) -> list[tuple[str, str]]:
    """DICOM identifiers of both views (one row when the views agree)."""
    pairs = []
    for key, label in IDENTIFIER_FIELDS:
        values = {}
        for view in VIEWS:
            radiograph = result.images[view].radiograph if view in result.images else None
            if radiograph is not None and radiograph.identifiers.get(key):
                value = str(radiograph.identifiers[key])
                value = value.replace("^", ", ", 1).replace("^", " ") if key == "PatientName" else value
                values[view] = (_dicom_date(value) if key.endswith("Date") else
                                _dicom_time(value) if key.endswith("Time") else value)
        if len(set(values.values())) == 1:
            pairs.append((label, next(iter(values.values()))))
        else:
            pairs.extend((f"{label} ({view})", value) for view, value in values.items())
    return pairs


def _patient_section(result: PatientResult, show_identifiers: bool) -> Section:
    pairs = [("Patient ID", result.patient_id)]
    blocks: list[Block] = []
    if show_identifiers:
        identifiers = _identifier_pairs(result)
        pairs += identifiers or [("DICOM identifiers", "none in the images")]
        pairs += [(f"patient.json: {k}", str(v)) for k, v in sorted(result.metadata.items())]
    pairs += [(f"{view.capitalize()} image", _image_description(result.images.get(view))) for view in VIEWS]
    blocks.append(_key_value_table(pairs))
    if not show_identifiers:
        blocks.append(Paragraph("Only the patient ID is shown; run with --show-identifiers to add the DICOM "
                                "patient name, dates and the patient.json entries.", "small"))
    return Section("Patient and study", tuple(blocks))


def _image_description(image: ViewImage | None) -> str:
    if image is None or image.path is None:
        return "none (landmarks only)"
    if image.radiograph is None:
        return f"{image.path.name}: not used ({image.problem})" if image.problem else f"{image.path.name}: not read"
    r = image.radiograph
    return f"{image.path.name} ({r.format.upper()}, {r.cols} × {r.rows} px, {r.bits} bit)"


def _summary_section(result: PatientResult) -> Section:
    counts = {s: sum(lv.status == s for lv in result.levels) for s in STATUS_WORDS}
    overview = (f"{len(result.levels)} level(s) analysed, from extension to flexion: "
                f"{counts['ok']} ok, {counts['unreliable']} unreliable, {counts['failed']} failed.")
    items = tuple(status_sentence(lv) for lv in result.levels)
    return Section("Summary", (Paragraph(overview), BulletList(items)))


def _overlay_section(result: PatientResult) -> Section:
    images = tuple(Image(f"overlay_{view}.png", png_bytes(plot_view_overlay(result, view)),
                         f"{view.capitalize()}: corners, outlines and each level's FCR (filled: ok; hollow: "
                         "unreliable).", f"{view} radiograph with landmarks and centres of rotation")
                   for view in VIEWS)
    return Section("Radiographs with landmarks", (ImageRow(images),))


def _with_sd(value: float | None, sd: float | None, digits: int) -> str:
    return fmt(value, digits) if value is None or sd is None else f"{fmt(value, digits)} ± {fmt(sd, digits)}"


def _ellipse_text(level: LevelResult) -> str:
    if level.fcr_sd_major is None or level.fcr_sd_minor is None:
        return "–"
    return f"{fmt(level.fcr_sd_major, 2)}×{fmt(level.fcr_sd_minor, 2)}"


def _numbers_table(levels: list[LevelResult]) -> Table:
    columns = ("Level", "Rotation ± SD (°)", "FCR x, y (h)", "FCR 1-SD (h)", "FCR x, y (mm)", "Scale",
               "Residual (h)", "Translation (d)", "Translation (mm)", "Status")
    rows = tuple((
        lv.level, _with_sd(lv.rotation_deg, lv.rotation_sd_deg, 1),
        "–" if lv.fcr_x is None else f"{fmt(lv.fcr_x, 2)}, {fmt(lv.fcr_y, 2)}",
        _ellipse_text(lv),
        "–" if lv.fcr_x_mm is None else f"{fmt(lv.fcr_x_mm, 1)}, {fmt(lv.fcr_y_mm, 1)}",
        fmt(lv.scale, 3), fmt(lv.residual, 3), fmt(lv.translation, 3), fmt(lv.translation_mm, 1),
        STATUS_WORDS.get(lv.status, lv.status),
    ) for lv in levels)
    return Table(columns, rows, widths=(0.6, 1.0, 1.0, 1.05, 1.0, 0.55, 0.7, 0.85, 0.9, 0.85),
                 row_status=tuple(lv.status for lv in levels),
                 numeric=(False, True, True, True, True, True, True, True, True, False))


def _flag_lines(flags: tuple[str, ...]) -> str:
    """Each flag in plain words on its own line (bulleted when there are several)."""
    if len(flags) <= 1:
        return flag_words(flags[0]) if flags else "none"
    return "\n".join(f"• {flag_words(f)}" for f in flags)


def _flags_table(levels: list[LevelResult]) -> Table:
    rows = tuple((lv.level, STATUS_WORDS.get(lv.status, lv.status),
                  _flag_lines(lv.flags),
                  lv.message or "–") for lv in levels)
    return Table(("Level", "Status", "Flags, in plain words", "Reason"), rows, widths=(0.7, 0.9, 3.4, 3.0),
                 row_status=tuple(lv.status for lv in levels))


def _uncertainty_note(result: PatientResult) -> str:
    settings = result.settings
    if not any(lv.rotation_sd_deg is not None for lv in result.levels):
        return ("Uncertainties were not computed (no pixel spacing and no --landmark-sd-px, or "
                "--uncertainty-draws 0).")
    sd = (f"{settings.landmark_sd_px:g} px" if settings.landmark_sd_px is not None
          else f"{settings.landmark_sd_mm:g} mm")
    return (f"± SD and the FCR 1-SD ellipse (semi-axes, h) assume an SD of {sd} for each corner coordinate, "
            f"propagated by {settings.uncertainty_draws} Monte Carlo draws.")


def _levels_section(result: PatientResult) -> Section:
    return Section("Results per level", (
        _numbers_table(result.levels),
        Paragraph("Rotation from extension to flexion, positive in flexion. FCR: finite centre of rotation in the "
                  "frame of the lower vertebra, x anterior, y cranial, in units of its height h. Translation in "
                  "units of its depth d, flexion minus extension. Scale 1 and residual 0 for a rigid motion. "
                  + _uncertainty_note(result), "small"),
        _flags_table(result.levels),
    ))


def _level_figures_section(result: PatientResult) -> Section:
    blocks: list[Block] = []
    for lv in result.levels:
        if lv.status == "failed":
            blocks.append(Paragraph(f"{lv.level}: failed, no figure: {lv.message}.", "warning"))
            continue
        blocks.append(ImageRow((Image(
            f"level_{lv.level}.png", png_bytes(plot_level(lv)),
            f"{lv.level}: {lv.upper} in extension (dashed) and in flexion (solid), drawn in the frame of {lv.lower} "
            "(x anterior, y cranial, units of its height h); grey arrows: motion of each corner.",
            f"motion of {lv.upper} relative to {lv.lower}"),)))
    return Section("Motion of each level", tuple(blocks))


_POSITION_WORDS = {"below": "below (rigidity)", "above": "above (instability)", "within": "within"}


def _verdict(ref: ReferenceInterval, measure: str, value: float | None, status: str) -> str:
    if value is None:
        return "–"
    words = _POSITION_WORDS[ref.position(measure, value)]
    return words if status == "ok" else f"{words}; {status}"


def _reference_section(result: PatientResult) -> Section:
    reference = reference_intervals()
    rows, statuses = [], []
    for lv in result.levels:
        ref = reference.get(lv.level)
        if ref is None:
            rows.append((lv.level, fmt(lv.rotation_deg, 1), "no reference", "–", fmt(lv.translation, 3),
                         "no reference", "–"))
        else:
            rows.append((lv.level, fmt(lv.rotation_deg, 1),
                         f"{fmt(ref.rotation_low_deg, 1)} to {fmt(ref.rotation_high_deg, 1)}",
                         _verdict(ref, "rotation_deg", lv.rotation_deg, lv.status),
                         fmt(lv.translation, 3), f"{fmt(ref.translation_low, 3)} to {fmt(ref.translation_high, 3)}",
                         _verdict(ref, "translation", lv.translation, lv.status)))
        statuses.append(lv.status)
    table = Table(("Level", "Rotation (°)", "Reference (°)", "Rotation vs reference", "Translation (d)",
                   "Reference (d)", "Translation vs reference"), tuple(rows),
                  widths=(0.8, 0.9, 1.1, 1.5, 1.0, 1.3, 1.5), row_status=tuple(statuses),
                  numeric=(False, True, True, False, True, True, False))
    image = Image("levels_vs_reference.png", png_bytes(plot_levels_vs_reference(result)),
                  "Rotation and translation of each level against the reference interval (mean ± 2 SD).",
                  "rotation and translation per level against reference intervals")
    return Section("Comparison with reference intervals", (
        ImageRow((image,)), table,
        Paragraph(f"Reference: {REFERENCE_CITATION}. Below the interval is what that paper calls segmental "
                  "rigidity, above it segmental instability.", "small"),
        Paragraph(REFERENCE_TRANSLATION_NOTE, "note"),
    ))


def _calibration_section(result: PatientResult) -> Section:
    rows = []
    for view in VIEWS:
        image = result.images.get(view)
        spacing = image.spacing if image is not None else None
        mm = spacing.mm_per_pixel if spacing is not None else None
        rows.append((view.capitalize(),
                     "–" if mm is None else f"{mm[0]:.4g} × {mm[1]:.4g}",
                     spacing.source if spacing is not None else "none",
                     "; ".join(f.replace("_", " ") for f in spacing.flags) if spacing is not None and spacing.flags
                     else "none"))
    blocks: list[Block] = [Table(("View", "mm per pixel (row × col)", "Source", "Remarks"), tuple(rows),
                                 widths=(0.8, 1.4, 2.6, 2.2))]
    if result.spacing_message:
        comparison = result.spacing_message
    elif any(row[1] != "–" for row in rows):
        comparison = "Both views have the same pixel spacing from the same source."
    else:
        comparison = ("No pixel spacing: millimetre values are empty; the dimensionless results (units of h and d) "
                      "are unaffected.")
    blocks.append(Paragraph(comparison))
    return Section("Calibration", tuple(blocks))


def _warnings_section(result: PatientResult) -> Section:
    if not result.warnings:
        return Section("Warnings", (Paragraph("None."),))
    return Section("Warnings", (BulletList(tuple(str(w) for w in result.warnings)),))


def method_section(settings: AnalysisSettings) -> Section:
    """The method and conventions, stating the settings used."""
    return Section("Method and conventions", (BulletList((
        "Motion: from the extension radiograph to the flexion radiograph, for each motion segment (upper vertebra "
        "relative to the one below), from the four corners of each vertebral body (Frobin et al.).",
        "Frame: the lower vertebra's, in each view: origin at the mean of its four corners, x anterior (from the "
        "midpoint of its posterior corners to that of its anterior corners), y cranial. Lengths in units of its "
        "height h (mean of anterior and posterior heights); translation in units of its depth d (mean endplate "
        "length). A lower vertebra with only its superior corners uses its endplate (flag: partial reference).",
        "Fit: planar complex least squares (McCane, Abbott & King) of the upper vertebra's corners from extension "
        "to flexion; scale is 1 and the residual 0 for a perfectly rigid motion.",
        "Rotation: degrees, positive in flexion (the upper vertebra's anterior edge moves caudally relative to the "
        "lower); negative rotation is flagged as paradoxical.",
        "FCR: the finite centre of rotation in the lower frame, units of h (and mm when calibrated). It is "
        f"unreliable below a rotation of {settings.min_rotation_deg:g}° (Pearcy & Bogduk): its error grows as the "
        "rotation shrinks.",
        "Translation: x (anterior positive) of the midpoint of the upper vertebra's inferior endplate in the lower "
        "frame, divided by d, flexion minus extension.",
        "Millimetres: h or d in mm from each view's pixel spacing, averaged over the two views; with a known "
        "spacing the geometry is measured in mm, so non-square pixels are handled.",
        "Uncertainty: each corner coordinate is given an independent Gaussian error (SD "
        + (f"{settings.landmark_sd_px:g} px" if settings.landmark_sd_px is not None else f"{settings.landmark_sd_mm:g} mm")
        + f"), and the whole measurement is repeated for {settings.uncertainty_draws} Monte Carlo draws: ± is 1 SD "
        "of the rotation, the ellipse the 1-SD region of the FCR (from a trimmed covariance, robust to the long "
        "tails of small rotations). It covers digitisation error only, not positioning or projection effects.",
        "Status: " + "; ".join(f"{STATUS_WORDS[s]}: {STATUS_MEANINGS[s]}" for s in STATUS_WORDS) + ".",
        f"Reference intervals: {REFERENCE_CITATION}. {REFERENCE_TRANSLATION_NOTE}",
    )),))


def software_section(settings: AnalysisSettings) -> Section:
    """Software versions and the settings used."""
    versions = dict(software_versions(), matplotlib=matplotlib.__version__)
    return Section("Software and settings", (_key_value_table([
        ("Software", ", ".join(f"{name} {version}" for name, version in versions.items())),
        ("Settings", ", ".join(f"{name} = {value}" for name, value in settings.to_dict().items())),
    ]),))


def build_report_model(result: PatientResult, show_identifiers: bool = False) -> ReportModel:
    """The report of one patient, as plain data (figures rendered to PNG bytes).

    Parameters
    ----------
    result : PatientResult
    show_identifiers : add the DICOM patient name, dates and other identifiers and the patient.json
        entries (default: only the patient ID)

    Returns
    -------
    ReportModel
    """
    sections = (
        _patient_section(result, show_identifiers),
        _summary_section(result),
        _levels_section(result),
        _overlay_section(result),
        _reference_section(result),
        _level_figures_section(result),
        _calibration_section(result),
        _warnings_section(result),
        method_section(result.settings),
        software_section(result.settings),
    )
    return ReportModel(title="Segmental motion report: flexion / extension radiographs",
                       patient_id=result.patient_id, subtitle=f"Patient {result.patient_id}", disclaimer=DISCLAIMER,
                       software=f"fcr_clinic {__version__} (Python {platform.python_version()})",
                       sections=sections)
