"""Cohort statistics: per-level summaries over ``ok`` rows, and group comparisons.

``summary.csv``: one row per (group, level, measure) with counts by status and the mean, SD,
median, quartiles, IQR and the 95 % confidence interval of the mean (Student t) over the level's
``ok`` rows.  ``group`` is ``all`` for the whole cohort, then each value of the ``group`` metadata.

``group_comparison.csv``: for every pair of groups, level and measure: the difference of means
with its Welch 95 % CI, Welch's t-test and the Mann-Whitney U test (two-sided), over ``ok`` rows.
No correction for multiple comparisons is applied; the table says how many tests it holds.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from fcr_clinic.files import write_table

MEASURES = ("rotation_deg", "fcr_x", "fcr_y", "fcr_x_mm", "fcr_y_mm", "translation", "translation_mm",
            "scale", "residual")
SUMMARY_COLUMNS = ("group", "level", "measure", "n_levels", "n_ok", "n_unreliable", "n_failed", "n", "mean", "sd",
                   "median", "q1", "q3", "iqr", "ci95_low", "ci95_high")
COMPARISON_COLUMNS = ("level", "measure", "group_a", "group_b", "n_a", "n_b", "mean_a", "mean_b", "difference",
                      "difference_ci95_low", "difference_ci95_high", "welch_t", "welch_p", "mannwhitney_u",
                      "mannwhitney_p")


def _values(rows: list[dict], measure: str) -> np.ndarray:
    values = [row.get(measure) for row in rows if row.get("status") == "ok"]
    return np.array([v for v in values if v is not None and np.isfinite(v)], dtype=float)


def describe(values: np.ndarray) -> dict:
    """Mean, SD (n-1), median, quartiles, IQR and the t-based 95 % CI of the mean; None where undefined."""
    n = values.size
    out = {"n": n, "mean": None, "sd": None, "median": None, "q1": None, "q3": None, "iqr": None,
           "ci95_low": None, "ci95_high": None}
    if n == 0:
        return out
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    out.update(mean=float(values.mean()), median=float(median), q1=float(q1), q3=float(q3), iqr=float(q3 - q1))
    if n >= 2:
        sd = float(values.std(ddof=1))
        half = float(stats.t.ppf(0.975, n - 1)) * sd / np.sqrt(n)
        out.update(sd=sd, ci95_low=out["mean"] - half, ci95_high=out["mean"] + half)
    return out


def _group_of(row: dict, groups: dict[str, str]) -> str | None:
    return groups.get(row["patient_id"])


def summarise_rows(rows: list[dict], groups: dict[str, str]) -> list[dict]:
    """Summary rows for the whole cohort ('all') and each group."""
    levels = list(dict.fromkeys(row["level"] for row in rows))
    subsets = {"all": rows}
    for name in sorted(set(groups.values())):
        subsets[name] = [row for row in rows if _group_of(row, groups) == name]
    table = []
    for group, subset in subsets.items():
        for level in levels:
            level_rows = [row for row in subset if row["level"] == level]
            if not level_rows:
                continue
            statuses = [row["status"] for row in level_rows]
            counts = {"n_levels": len(level_rows), "n_ok": statuses.count("ok"),
                      "n_unreliable": statuses.count("unreliable"), "n_failed": statuses.count("failed")}
            for measure in MEASURES:
                table.append({"group": group, "level": level, "measure": measure, **counts,
                              **describe(_values(level_rows, measure))})
    return table


def compare_groups(rows: list[dict], groups: dict[str, str]) -> list[dict]:
    """Pairwise group comparisons per level and measure (Welch t, Mann-Whitney U)."""
    names = sorted(set(groups.values()))
    levels = list(dict.fromkeys(row["level"] for row in rows))
    table = []
    for a, b in itertools.combinations(names, 2):
        for level in levels:
            rows_a = [r for r in rows if r["level"] == level and _group_of(r, groups) == a]
            rows_b = [r for r in rows if r["level"] == level and _group_of(r, groups) == b]
            for measure in MEASURES:
                x, y = _values(rows_a, measure), _values(rows_b, measure)
                if x.size < 2 or y.size < 2:
                    continue
                entry = {"level": level, "measure": measure, "group_a": a, "group_b": b, "n_a": x.size,
                         "n_b": y.size, "mean_a": float(x.mean()), "mean_b": float(y.mean()),
                         "difference": float(x.mean() - y.mean())}
                va, vb = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
                se = np.sqrt(va + vb)
                if se > 1e-9 * max(abs(entry["mean_a"]), abs(entry["mean_b"]), 1e-300):  # not identical data
                    dof = (va + vb) ** 2 / (va**2 / (x.size - 1) + vb**2 / (y.size - 1))
                    half = float(stats.t.ppf(0.975, dof)) * se
                    welch = stats.ttest_ind(x, y, equal_var=False)
                    entry.update(difference_ci95_low=entry["difference"] - half,
                                 difference_ci95_high=entry["difference"] + half,
                                 welch_t=float(welch.statistic), welch_p=float(welch.pvalue))
                    mw = stats.mannwhitneyu(x, y, alternative="two-sided")
                    entry.update(mannwhitney_u=float(mw.statistic), mannwhitney_p=float(mw.pvalue))
                table.append(entry)
    return table


@dataclass(frozen=True)
class CohortSummary:
    """The cohort statistics: summary rows (SUMMARY_COLUMNS) and group comparison rows (COMPARISON_COLUMNS)."""

    summary: list[dict]
    comparisons: list[dict]
    groups: dict[str, str]  # patient_id -> group


#: Labels the summary uses itself (the whole cohort; patients without a group in plots).
RESERVED_GROUPS = ("all", "no group")


def _is_group(value) -> bool:
    """A usable group label: a non-empty string, or a finite number (lists, NaN, '' are not groups)."""
    if isinstance(value, bool) or value is None:
        return False
    if isinstance(value, (int, float)):
        return bool(np.isfinite(value))
    return isinstance(value, str) and value.strip() != ""


def _group_label(value) -> str:
    """The group's label; one that would read as the whole cohort is marked as a group."""
    label = str(value).strip()
    return f"group '{label}'" if label.lower() in RESERVED_GROUPS else label


def cohort_summary(result) -> CohortSummary:
    """Statistics of a :class:`fcr_clinic.cohort.runner.CohortResult`."""
    groups = {o.patient_id: _group_label(o.metadata["group"]) for o in result.outcomes if _is_group(o.metadata.get("group"))}
    rows = result.rows
    comparisons = compare_groups(rows, groups) if len(set(groups.values())) >= 2 else []
    return CohortSummary(summarise_rows(rows, groups), comparisons, groups)


def write_cohort_summary(summary: CohortSummary, out_dir: str | Path) -> list[Path]:
    """Write summary.csv and, when there are groups, group_comparison.csv."""
    out = Path(out_dir)
    files = [write_table(out / "summary.csv", summary.summary, SUMMARY_COLUMNS)]
    if len(set(summary.groups.values())) >= 2:
        files.append(write_table(out / "group_comparison.csv", summary.comparisons, COMPARISON_COLUMNS))
    return files
