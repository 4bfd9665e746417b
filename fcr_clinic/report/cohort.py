"""The cohort report: the patient report's model and renderers, filled from a cohort's results.

:func:`build_cohort_report_model` turns a :class:`~fcr_clinic.cohort.runner.CohortResult` and its
:class:`~fcr_clinic.cohort.summary.CohortSummary` into a :class:`~.model.ReportModel`;
:func:`write_cohort_report` writes it with :func:`~.pdf.write_pdf` and :func:`~.html.write_html`
and saves the figures.  Nothing here computes a motion or a statistic: the tables format the
summary's numbers, the status counts are the summary's, and the figures draw the level rows.
"""

from __future__ import annotations

import os
import platform
from collections import Counter
from pathlib import Path

from fcr_clinic import __version__
from fcr_clinic.analysis.levels import AnalysisSettings
from fcr_clinic.analysis.reference import REFERENCE_CITATION, REFERENCE_TRANSLATION_NOTE
from fcr_clinic.files import write_bytes
from fcr_clinic.plotting.cohort import (ALL, NO_GROUP, categories, level_key, plot_cohort_fcr, plot_cohort_measure,
                                        plot_cohort_status)
from fcr_clinic.plotting.output import png_bytes
from fcr_clinic.plotting.text import flag_words, fmt

from .html import write_html
from .model import DISCLAIMER, Block, BulletList, Image, ImageRow, Paragraph, ReportModel, Section, Table
from .model import method_section, software_section
from .pdf import write_pdf

TITLE = "Segmental motion report: cohort, flexion / extension radiographs"

#: The measures of the summary and comparison tables: (column, name, unit, decimals).
REPORT_MEASURES = (
    ("rotation_deg", "Rotation", "°", 1),
    ("fcr_x", "FCR x (anterior)", "h", 2),
    ("fcr_y", "FCR y (cranial)", "h", 2),
    ("translation", "Translation", "d", 3),
)

#: Rows of the error list the PDF shows at most (the HTML and errors.csv hold them all).
PDF_MAX_ERROR_ROWS = 200


# ----------------------------------------------------------------------------- helpers
def _p(value) -> str:
    if value is None:
        return "–"
    value = float(value)
    return "< 0.001" if value < 0.001 else f"{value:.3f}"


def _interval(low, high, digits: int) -> str:
    if low is None or high is None:
        return "–"
    return f"{fmt(float(low), digits)} to {fmt(float(high), digits)}"


def _num(value, digits: int) -> str:
    return fmt(None if value is None else float(value), digits)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _group_names(summary) -> list[str]:
    return sorted(set(summary.groups.values()))


def _levels(summary) -> list[str]:
    return sorted({r["level"] for r in summary.summary}, key=level_key)


def _common_root(files: list[str]) -> str | None:
    """The folder shared by every absolute file path of the error list (None if there is none)."""
    paths = [f for f in files if f and os.path.isabs(f)]
    if len(paths) < 2 or len(paths) != len([f for f in files if f]):
        return None
    root = os.path.commonpath(paths)
    return root if root not in ("", os.sep) and root not in paths else None


def _short(file: str, root: str | None) -> str:
    return os.path.relpath(file, root) if root and file and os.path.isabs(file) else (file or "–")


# ----------------------------------------------------------------------------- sections
def _cohort_section(result, summary) -> Section:
    n_found, n_processed = len(result.outcomes), result.n_processed
    n_errors = sum(not o.processed for o in result.outcomes)
    rows = result.rows
    names = _group_names(summary)
    pairs = [("Patients found", str(n_found)), ("Processed", str(n_processed)),
             ("With errors (not processed)", str(n_errors)),
             ("Levels analysed", f"{len(rows)} ({', '.join(_levels(summary)) or 'none'})")]
    if names:
        processed = [o.patient_id for o in result.outcomes if o.processed]
        per_group = Counter(summary.groups[p] for p in processed if p in summary.groups)
        text = ", ".join(f"{g}: {per_group[g]}" for g in names)
        ungrouped = sum(p not in summary.groups for p in processed)
        if ungrouped:
            text += f"; {ungrouped} without a group (in 'all' only)"
        pairs.append(("Groups (processed)", text))
    else:
        pairs.append(("Groups", "none (no 'group' in participants.csv, the manifest or patient.json)"))
    blocks: list[Block] = [Table(("", ""), tuple(pairs), widths=(1.0, 2.6))]
    if n_found == 0:
        blocks.append(Paragraph("The cohort holds no patient: there is nothing to summarise.", "warning"))
    elif rows and not any(r["status"] != "failed" for r in rows):
        blocks.append(Paragraph("Every level failed: there are no numbers to summarise; the status table says "
                                "why.", "warning"))
    elif n_processed == 0:
        blocks.append(Paragraph(f"No patient could be processed: all {n_found} are listed with their errors "
                                "below, and there are no statistics or plots.", "warning"))
    return Section("Cohort", tuple(blocks))


def _status_section(result, summary, images: dict[str, Image]) -> Section:
    counts = {r["level"]: r for r in summary.summary if r["group"] == ALL and r["measure"] == "rotation_deg"}
    if not counts:
        return Section("Status per level", (Paragraph("No level was analysed."),))
    not_ok: dict[str, Counter] = {}
    on_ok: dict[str, Counter] = {}
    for row in result.rows:
        flags = [f for f in (row.get("flags") or "").split(";") if f]
        (on_ok if row["status"] == "ok" else not_ok).setdefault(row["level"], Counter()).update(flags)
    table_rows, statuses, seen = [], [], set()
    for level in sorted(counts, key=level_key):
        c = counts[level]
        why, also = not_ok.get(level, Counter()), on_ok.get(level, Counter())
        seen.update(why)
        lines = [f"{n} × {f.replace('_', ' ')}" + (f" (also on {also[f]} ok)" if also[f] else "")
                 for f, n in sorted(why.items(), key=lambda kv: (-kv[1], kv[0]))]
        table_rows.append((level, str(c["n_levels"]), str(c["n_ok"]), str(c["n_unreliable"]), str(c["n_failed"]),
                           "\n".join(lines) or "–"))
        statuses.append("failed" if c["n_ok"] == 0 and c["n_unreliable"] == 0 else "")
    blocks: list[Block] = [
        Table(("Level", "Levels", "ok", "Unreliable", "Failed", "Flags of the unreliable and failed levels"),
              tuple(table_rows), widths=(0.7, 0.6, 0.5, 0.75, 0.6, 4.4), row_status=tuple(statuses),
              numeric=(False, True, True, True, True, False)),
        Paragraph("Statistics use the ok levels only. A level may carry several flags; a flag that ok levels carry "
                  "too does not by itself make a level unreliable. Each level's flags and reason are in levels.csv.",
                  "small"),
    ]
    if seen:
        blocks.append(BulletList(tuple(f"{f.replace('_', ' ')}: {flag_words(f)}" for f in sorted(seen))))
    if "cohort_status.png" in images:
        blocks.insert(0, ImageRow((images["cohort_status.png"],)))
    return Section("Status per level", tuple(blocks))


def _summary_cell(r: dict | None, digits: int, n_ok: int) -> str:
    """Mean ± SD, median [Q1, Q3] and the 95 % CI of one summary row, one per line."""
    if r is None or r["mean"] is None:
        return "–"
    lines = [f"{_num(r['mean'], digits)} ± {_num(r['sd'], digits)}",
             f"{_num(r['median'], digits)} [{_num(r['q1'], digits)}, {_num(r['q3'], digits)}]",
             _interval(r["ci95_low"], r["ci95_high"], digits)]
    if int(r["n"]) != n_ok:  # a measure undefined for some ok levels
        lines.append(f"(n = {r['n']})")
    return "\n".join(lines)


def _summary_table(summary) -> Table:
    order = [ALL] + _group_names(summary)
    index = {(r["group"], r["level"], r["measure"]): r for r in summary.summary}
    rows, statuses = [], []
    for level in _levels(summary):
        for g, group in enumerate(order):
            first = index.get((group, level, REPORT_MEASURES[0][0]))
            if first is None:
                continue
            n_ok = int(first["n_ok"])
            rows.append((level if g == 0 else "", group, f"{n_ok} of {first['n_levels']}",
                         *(_summary_cell(index.get((group, level, m)), digits, n_ok)
                           for m, _, _, digits in REPORT_MEASURES)))
            statuses.append("" if n_ok else "failed")
    return Table(("Level", "Group", "n ok",
                  *(f"{name} ({unit})" for _, name, unit, _ in REPORT_MEASURES)),
                 tuple(rows), widths=(0.5, 0.65, 0.72, 1.3, 1.3, 1.3, 1.3),
                 row_status=tuple(statuses), numeric=(False, False, True, True, True, True, True))


def _summary_section(summary) -> Section:
    if not summary.summary:
        return Section("Summary per level", (Paragraph("No level was analysed: no statistics."),))
    return Section("Summary per level", (
        Paragraph("Each cell: mean ± SD, then median [Q1, Q3], then the 95% CI of the mean, over the ok levels of "
                  "the group ('all': the whole cohort). n ok: levels with numbers out of the levels analysed.",
                  "body"),
        _summary_table(summary),
        Paragraph("SD with n − 1; 95% CI from Student's t (none for n < 2). Rotation in degrees, positive in "
                  "flexion; FCR in the lower vertebra's frame in units of its height h (x anterior, y cranial); "
                  "translation in units of its depth d, flexion minus extension. Millimetre values, scale and "
                  "residual are in summary.csv.", "small"),
    ))


def _comparison_section(summary) -> Section:
    names = _group_names(summary)
    if not names:
        return Section("Group comparison", (Paragraph(
            "No groups: no comparison. Give each patient a 'group' (a column of participants.csv or the manifest, "
            "or a key of patient.json) to compare groups."),))
    if len(names) == 1:
        return Section("Group comparison", (Paragraph(
            f"One group only ('{names[0]}'): no comparison."),))
    shown = {m for m, *_ in REPORT_MEASURES}
    info = {m: (name, unit, digits) for m, name, unit, digits in REPORT_MEASURES}
    comparisons = [c for c in summary.comparisons if c["measure"] in shown]
    comparisons.sort(key=lambda c: (level_key(c["level"]), [m for m, *_ in REPORT_MEASURES].index(c["measure"]),
                                    c["group_a"], c["group_b"]))
    n_tests = sum((c.get("welch_p") is not None) + (c.get("mannwhitney_p") is not None) for c in comparisons)
    note = Paragraph(
        "No correction for multiple comparisons is applied. "
        f"This table holds {_plural(len(comparisons), 'comparison')} "
        f"with {_plural(n_tests, 'p-value')} (Welch's t-test and the Mann-Whitney U test, two-sided, over ok levels); "
        f"group_comparison.csv holds {_plural(len(summary.comparisons), 'comparison')} over all measures. "
        "At a 0.05 threshold about 1 in 20 tests is expected to come out 'significant' by chance alone.", "note")
    if not comparisons:
        return Section("Group comparison", (Paragraph(
            "No comparison could be made: a comparison needs at least 2 ok levels in each group."), note))
    rows, previous = [], None
    for c in comparisons:
        name, unit, digits = info[c["measure"]]
        first = c["level"] != previous
        previous = c["level"]
        rows.append((c["level"] if first else "", f"{name} ({unit})", f"{c['group_a']} − {c['group_b']}",
                     f"{c['n_a']}, {c['n_b']}", _num(c["difference"], digits),
                     _interval(c.get("difference_ci95_low"), c.get("difference_ci95_high"), digits),
                     _p(c.get("welch_p")), _p(c.get("mannwhitney_p"))))
    table = Table(("Level", "Measure", "Groups (a − b)", "n a, b", "Difference", "95% CI (Welch)", "Welch p",
                   "Mann-Whitney p"), tuple(rows), widths=(0.55, 1.25, 1.15, 0.75, 0.75, 1.2, 0.65, 0.95),
                  numeric=(False, False, False, True, True, True, True, True))
    blocks: list[Block] = [note, table, Paragraph(
        "Difference: mean of group a minus mean of group b, with Welch's 95% confidence interval. A missing p-value "
        "means the two groups' values are identical. A level and measure with fewer than 2 ok values in a group is "
        "not compared.", "small")]
    compared = {c["level"] for c in comparisons}
    missing = [level for level in _levels(summary) if level not in compared]
    if missing:
        blocks.append(Paragraph(f"Not compared (fewer than 2 ok levels in a group): {', '.join(missing)}."))
    return Section("Group comparison", tuple(blocks))


def _figures_section(images: dict[str, Image]) -> Section:
    blocks: list[Block] = []
    for name in ("cohort_rotation.png", "cohort_translation.png", "cohort_fcr.png"):
        if name in images:
            blocks.append(ImageRow((images[name],)))
    if "cohort_translation.png" in images:
        blocks.insert(2, Paragraph(REFERENCE_TRANSLATION_NOTE, "note"))
    if not blocks:
        why = "every level failed" if "cohort_status.png" in images else "no level was analysed"
        return Section("Plots", (Paragraph(f"No plots of the measures: {why}."),))
    blocks.append(Paragraph(f"Reference intervals: {REFERENCE_CITATION}. Below the interval is what that paper "
                            "calls segmental rigidity, above it segmental instability.", "small"))
    return Section("Plots", tuple(blocks))


def _errors_section(result, max_rows: int | None) -> Section:
    errors = result.errors
    if not errors:
        return Section("Patients with errors", (Paragraph("None: every patient was processed."),))
    n_patients = len({e["patient_id"] for e in errors})
    root = _common_root([e["file"] for e in errors])
    shown = errors if max_rows is None else errors[:max_rows]
    blocks: list[Block] = [Paragraph(
        f"{_plural(n_patients, 'patient')} could not be processed ({_plural(len(errors), 'problem')}); they are "
        "left out of every table and plot above. All are in errors.csv.")]
    if root:
        blocks.append(Paragraph(f"Files relative to {root}.", "small"))
    blocks.append(Table(("Patient", "File", "Problem"),
                        tuple((e["patient_id"], _short(e["file"], root), e["message"]) for e in shown),
                        widths=(1.0, 2.0, 4.0), row_status=("failed",) * len(shown)))
    if len(shown) < len(errors):
        blocks.append(Paragraph(f"{len(errors) - len(shown)} more in errors.csv.", "warning"))
    return Section("Patients with errors", tuple(blocks))


def _warnings_section(result, max_rows: int | None) -> Section | None:
    warnings = [(o.patient_id, w) for o in result.outcomes for w in o.warnings]
    if not warnings:
        return None
    shown = warnings if max_rows is None else warnings[:max_rows]
    blocks: list[Block] = [
        Paragraph(f"{_plural(len({p for p, _ in warnings}), 'patient')} processed with "
                  f"{_plural(len(warnings), 'warning')}; their numbers are in the tables above."),
        Table(("Patient", "Warning"), tuple(shown), widths=(1.0, 6.0))]
    if len(shown) < len(warnings):
        blocks.append(Paragraph(f"{len(warnings) - len(shown)} more: see each patient's result.json "
                                "(patients.csv counts them).", "small"))
    return Section("Warnings", tuple(blocks))


def _method_section_cohort(settings: AnalysisSettings | None) -> Section:
    # The patient report's method text only reads ``settings`` from its result.
    stated = settings if settings is not None else AnalysisSettings()
    patient = method_section(stated)
    cohort = (
        "Cohort: every patient is analysed on its own as above; the tables and plots pool their levels. A patient "
        "that cannot be processed is listed under 'Patients with errors' and in errors.csv.",
        "Summary: per level and group, over the ok levels: mean, SD (n − 1), median, quartiles and the Student-t "
        "95% CI of the mean (summary.csv).",
        "Group comparison: for each pair of groups, level and measure, over ok levels: difference of means with its "
        "Welch 95% CI, Welch's t-test and the Mann-Whitney U test, two-sided, without correction for multiple "
        "comparisons (group_comparison.csv).",
        "Plots: one point per patient and level (jittered vertically), filled for ok, hollow for unreliable; the "
        "boxes are the summary's quartiles and median.",
    )
    blocks: list[Block] = [BulletList(patient.blocks[0].items + cohort)]
    if settings is None:
        blocks.append(Paragraph(f"The thresholds stated are the defaults (minimum rotation "
                                f"{stated.min_rotation_deg:g}°); the settings each patient was analysed with are in "
                                "its result.json.", "small"))
    return Section(patient.title, tuple(blocks))


def _software_section_cohort(settings: AnalysisSettings | None) -> Section:
    stated = settings if settings is not None else AnalysisSettings()
    section = software_section(stated)
    if settings is not None:
        return section
    table = section.blocks[0]
    rows = tuple(row for row in table.rows if row[0] != "Settings")
    return Section(section.title, (Table(table.columns, rows, table.widths),))


# ----------------------------------------------------------------------------- figures
def cohort_figures(result, summary) -> list[Image]:
    """The cohort figures as report images, named by their file name.

    None when no level was analysed; only the status overview when every level failed.
    """
    rows, groups, table = result.rows, summary.groups, summary.summary
    if not rows:
        return []
    split = "by group" if _group_names(summary) else "for the whole cohort"
    ungrouped = " ('no group': patients without one)" if NO_GROUP in categories(rows, groups) else ""
    status = Image("cohort_status.png", png_bytes(plot_cohort_status(table)),
                   "Status of each level: ok (solid), unreliable (hatched), failed (cross-hatched).",
                   "number of ok, unreliable and failed levels per level")
    if all(row["status"] == "failed" for row in rows):
        return [status]  # no value to draw
    return [
        status,
        Image("cohort_rotation.png", png_bytes(plot_cohort_measure(rows, groups, table, "rotation_deg")),
              f"Rotation from extension to flexion per level {split}{ungrouped}: one point per patient (filled: ok, "
              "hollow: unreliable; failed levels counted at the right); box from the first to the third quartile "
              "with a line at the median of the ok levels; blue band and line: reference interval (mean ± 2 SD) "
              "and mean.",
              "rotation per level and group with reference intervals"),
        Image("cohort_translation.png", png_bytes(plot_cohort_measure(rows, groups, table, "translation")),
              f"Translation (units of the lower vertebra's depth d, flexion minus extension) per level {split}"
              f"{ungrouped}, drawn as the rotation plot. The reference band is indicative: the reference protocol "
              "may differ from fcr_clinic's definition.",
              "translation per level and group with reference intervals"),
        Image("cohort_fcr.png", png_bytes(plot_cohort_fcr(rows, groups, table)),
              f"Finite centre of rotation of each ok level {split}, in the frame of the lower vertebra: x anterior "
              "(right), y cranial (up), units of its height h; the grey box is a schematic lower vertebral body "
              "(height 1 h) centred on the frame's origin. Unreliable levels are not drawn (their FCR is not to be "
              "trusted); each panel says how many were left out. Diamonds: mean with 95% CI of x and y.",
              "finite centres of rotation per level in the lower vertebra's frame"),
    ]


# ----------------------------------------------------------------------------- model and files
def build_cohort_report_model(result, summary, settings: AnalysisSettings | None = None,
                              max_error_rows: int | None = None, images: list[Image] | None = None) -> ReportModel:
    """The cohort report as plain data, for the patient report's renderers.

    Parameters
    ----------
    result : CohortResult
    summary : CohortSummary of ``result`` (computed upstream)
    settings : the analysis settings of the run, when known (the method text then states them;
        otherwise it states the defaults and says so)
    max_error_rows : show at most this many rows of the error list (None: all)
    images : the figures (default: :func:`cohort_figures`)

    Returns
    -------
    ReportModel
        ``patient_id`` names the cohort ("cohort (N patients)").
    """
    images = cohort_figures(result, summary) if images is None else images
    by_name = {image.name: image for image in images}
    sections = [
        _cohort_section(result, summary),
        _status_section(result, summary, by_name),
        _summary_section(summary),
        _comparison_section(summary),
        _figures_section(by_name),
        _errors_section(result, max_error_rows),
        _warnings_section(result, max_error_rows),
        _method_section_cohort(settings),
        _software_section_cohort(settings),
    ]
    return ReportModel(title=TITLE, patient_id="cohort",
                       subtitle=f"Cohort of {_plural(len(result.outcomes), 'patient')}",
                       disclaimer=DISCLAIMER,
                       software=f"fcr_clinic {__version__} (Python {platform.python_version()})",
                       sections=tuple(s for s in sections if s is not None))


def write_cohort_report(result, summary, out_dir: str | Path, settings: AnalysisSettings | None = None) -> list[Path]:
    """Write ``cohort_report.pdf``, ``cohort_report.html`` and the cohort figures into ``out_dir``.

    The figures (``cohort_status.png``, ``cohort_rotation.png``, ``cohort_translation.png``,
    ``cohort_fcr.png``; none when no level was analysed) are the very images both reports embed.
    The HTML lists every error; the PDF at most PDF_MAX_ERROR_ROWS of them, then says how many more
    errors.csv holds.

    Parameters
    ----------
    result : CohortResult
    summary : CohortSummary of ``result``
    out_dir : the cohort's output folder
    settings : the run's analysis settings, when known (stated in the method section)

    Returns
    -------
    list of Path
        cohort_report.pdf, cohort_report.html, then the PNGs.
    """
    out = Path(out_dir)
    images = cohort_figures(result, summary)
    pdf_model = build_cohort_report_model(result, summary, settings, PDF_MAX_ERROR_ROWS, images)
    html_model = build_cohort_report_model(result, summary, settings, None, images)
    paths = [write_pdf(pdf_model, out / "cohort_report.pdf"), write_html(html_model, out / "cohort_report.html")]
    paths += [write_bytes(out / image.name, image.png) for image in images]
    return paths
