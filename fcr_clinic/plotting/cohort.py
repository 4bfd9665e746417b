"""Cohort figures: per-level distributions by group, FCR scatter, status overview.

They draw the per-level rows of ``levels.csv`` (``CohortResult.rows``) and the statistics already
computed by :mod:`fcr_clinic.cohort.summary`; nothing here computes a motion or a statistic (the
boxes are the summary's quartiles and median, the crosses its means and 95 % CIs).

Status is never shown by colour alone: ``ok`` values are filled, ``unreliable`` values hollow
(or left out with their count stated), ``failed`` levels have no value and are counted.
Point positions are jittered deterministically, so the same rows give the same PNG bytes.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.transforms import blended_transform_factory

from fcr_clinic.analysis.reference import ReferenceInterval, reference_intervals
from fcr_clinic.landmarks.model import VERTEBRA_INDEX

from ._style import (BLACK, BLUE, FONT_SIZE, GREEN, GREY, LIGHT_GREY, ORANGE, PURPLE, REFERENCE_BAND, SKY_BLUE,
                     TITLE_SIZE, VERMILLION, new_figure, tidy_axes)

#: Name of the category of patients without a group, when other patients have one.
NO_GROUP = "no group"
#: Name of the single category when the cohort has no groups (as in summary.csv).
ALL = "all"

#: Group colours (Okabe-Ito; blue is left to the reference mean line).
GROUP_COLOURS = (VERMILLION, GREEN, PURPLE, ORANGE, SKY_BLUE, BLUE)
ALL_COLOUR = "#333333"
NO_GROUP_COLOUR = GREY

#: Schematic lower vertebral body drawn for orientation in the FCR plot (units of h).
BODY_DEPTH_H = 1.5

#: The FCR plot's view extends to at most this far from the body centre (units of h).
FCR_VIEW_LIMIT_H = 2.5

#: Status styles of the overview (colour and hatch, so it reads in grey too).
STATUS_STYLE = {"ok": ("#4D4D4D", ""), "unreliable": (ORANGE, "////"), "failed": (VERMILLION, "xxxx")}

_GOLDEN = 0.6180339887498949


def level_key(level: str) -> tuple[int, str]:
    """Sort key of a level name: cranial first (unknown names last, alphabetically)."""
    upper = level.split("-")[0]
    return VERTEBRA_INDEX.get(upper, len(VERTEBRA_INDEX)), level


def ordered_levels(rows: list[dict]) -> list[str]:
    """The levels present in ``rows`` (dicts with a ``level`` key), cranial first."""
    return sorted({row["level"] for row in rows}, key=level_key)


def categories(rows: list[dict], groups: dict[str, str]) -> list[str]:
    """What the plots split by: the groups (sorted, then ``'no group'`` if some patients lack one),
    or ``['all']`` when no patient has a group."""
    names = sorted(set(groups.values()))
    if not names:
        return [ALL]
    if any(row["patient_id"] not in groups for row in rows):
        names.append(NO_GROUP)
    return names


def category_of(row: dict, groups: dict[str, str]) -> str:
    """The category of a level row (see :func:`categories`)."""
    if not groups:
        return ALL
    return groups.get(row["patient_id"], NO_GROUP)


def category_colours(names: list[str]) -> dict[str, str]:
    """A colour per category, stable for a given list of names."""
    colours, i = {}, 0
    for name in names:
        if name == ALL:
            colours[name] = ALL_COLOUR
        elif name == NO_GROUP:
            colours[name] = NO_GROUP_COLOUR
        else:
            colours[name] = GROUP_COLOURS[i % len(GROUP_COLOURS)]
            i += 1
    return colours


def _jitter(n: int) -> np.ndarray:
    """Deterministic offsets in [-0.5, 0.5), spread evenly (golden-ratio sequence)."""
    return (np.arange(n) * _GOLDEN) % 1.0 - 0.5


def _point_alpha(n: int) -> float:
    """Opaque for a handful of points, light for thousands (overlaps then read as density)."""
    return float(np.clip(6.0 / np.sqrt(max(n, 1)), 0.18, 0.85))


def _value(row: dict, measure: str) -> float | None:
    value = row.get(measure)
    if value is None:
        return None
    value = float(value)
    return value if np.isfinite(value) else None


def _summary_index(summary_rows: list[dict]) -> dict[tuple[str, str, str], dict]:
    return {(r["group"], r["level"], r["measure"]): r for r in summary_rows}


def _empty(fig: Figure, text: str) -> Figure:
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, ha="center", va="center", fontsize=TITLE_SIZE, color=GREY, parse_math=False,
            transform=ax.transAxes)
    return fig


# ----------------------------------------------------------------------------- distributions
_MEASURE_LABELS = {
    "rotation_deg": ("Rotation", "rotation, extension → flexion (°, positive in flexion)"),
    "translation": ("Translation", "translation, flexion − extension (units of vertebral depth d)"),
}


def plot_cohort_measure(rows: list[dict], groups: dict[str, str], summary_rows: list[dict], measure: str,
                        reference: dict[str, ReferenceInterval] | None = None, width_in: float = 7.0) -> Figure:
    """Per level, the distribution of one measure by group: jittered points and the summary's box.

    Parameters
    ----------
    rows : level rows (``levels.csv`` columns); ``ok`` values drawn filled, ``unreliable`` hollow,
        ``failed`` counted
    groups : patient_id -> group (empty: one category, 'all')
    summary_rows : ``summary.csv`` rows; the box of each (group, level) spans its q1 to q3 with a
        line at its median (over ``ok`` rows, as in the summary table)
    measure : a numeric column, e.g. ``'rotation_deg'`` or ``'translation'``; for these two the
        reference interval (mean ± 2 SD) of each level with one is drawn as a band
    reference : reference intervals by level (default: Abbott et al. 2006, Table 5)
    width_in : figure width in inches

    Returns
    -------
    Figure
    """
    reference = reference_intervals() if reference is None else reference
    levels = ordered_levels(rows)
    names = categories(rows, groups)
    colours = category_colours(names)
    k = len(names)
    title, xlabel = _MEASURE_LABELS.get(measure, (measure, measure))
    fig = new_figure(width_in, 1.35 + 0.34 * max(len(levels), 1) * max(1.0, 0.75 * k))
    if not levels:
        return _empty(fig, "no level was analysed")
    ax = fig.add_subplot()
    tidy_axes(ax)
    index = _summary_index(summary_rows)
    band, slot = 0.84, 0.84 / k
    right = left = blended_transform_factory(ax.transAxes, ax.transData)
    any_unreliable, any_reference = False, False
    for i, level in enumerate(levels):
        ref = reference.get(level)
        limits = ref.limits(measure) if ref is not None else None
        if limits is not None:
            low, high, mean = limits
            ax.add_patch(Rectangle((low, i - band / 2), high - low, band, facecolor=REFERENCE_BAND, lw=0, zorder=0))
            ax.plot([mean, mean], [i - band / 2, i + band / 2], color=BLUE, lw=1.2, zorder=1)
            any_reference = True
        else:
            ax.text(0.005, i - band / 2, "no reference", transform=left, ha="left", va="top",
                    fontsize=FONT_SIZE - 2, color=GREY, style="italic")
        if i:
            ax.axhline(i - 0.5, color=LIGHT_GREY, lw=0.6, zorder=0)
        level_rows = [row for row in rows if row["level"] == level]
        for j, name in enumerate(names):
            y = i - band / 2 + (j + 0.5) * slot
            mine = [row for row in level_rows if category_of(row, groups) == name]
            ok = np.array([v for v in (_value(r, measure) for r in mine if r["status"] == "ok") if v is not None])
            bad = np.array([v for v in (_value(r, measure) for r in mine if r["status"] == "unreliable")
                            if v is not None])
            n_failed = sum(r["status"] == "failed" for r in mine)
            alpha = _point_alpha(ok.size + bad.size)
            spread = 0.62 * slot
            if bad.size:
                any_unreliable = True
                ax.scatter(bad, y + spread * _jitter(bad.size)[::-1], s=11, facecolors="none",
                           edgecolors=colours[name], linewidths=0.7, alpha=min(1.0, alpha + 0.1), zorder=2)
            if ok.size:
                ax.scatter(ok, y + spread * _jitter(ok.size), s=11, color=colours[name], lw=0, alpha=alpha, zorder=3)
            stats = index.get((name, level, measure))
            if stats is not None and stats.get("median") is not None:
                q1, q3 = float(stats["q1"]), float(stats["q3"])
                ax.add_patch(Rectangle((q1, y - 0.42 * slot), q3 - q1, 0.84 * slot, facecolor="none",
                                       edgecolor=BLACK, lw=1.0, zorder=4))
                ax.plot([stats["median"]] * 2, [y - 0.42 * slot, y + 0.42 * slot], color=BLACK, lw=2.0, zorder=4,
                        solid_capstyle="butt")
            label = f"{ok.size}" + (f" +{bad.size} unrel." if bad.size else "") + \
                    (f" +{n_failed} failed" if n_failed else "")
            if k > 1:
                label = f"{name}: {label}"
            ax.text(1.01, y, label, transform=right, va="center", ha="left", fontsize=FONT_SIZE - 1.5,
                    color=colours[name] if name != ALL else GREY, parse_math=False, clip_on=False)
    ax.set_yticks(range(len(levels)), levels, fontsize=FONT_SIZE)
    ax.tick_params(axis="y", length=0)
    ax.set_ylim(len(levels) - 0.5, -0.5)  # cranial level at the top, as in the spine
    ax.axvline(0, color=GREY, lw=0.6, ls=":", zorder=0)
    ax.set_xlabel(xlabel, fontsize=FONT_SIZE)
    ax.set_title(title, fontsize=TITLE_SIZE, fontweight="bold", loc="left")
    ax.text(1.01, 1.0, "n ok", transform=ax.transAxes, va="bottom", ha="left", fontsize=FONT_SIZE - 1.5,
            color=GREY)
    _measure_legend(fig, names, colours, any_unreliable, any_reference)
    return fig


def _measure_legend(fig: Figure, names: list[str], colours: dict[str, str], unreliable: bool,
                    reference: bool) -> None:
    handles = [Line2D([], [], ls="none", marker="o", ms=5, mfc=colours[n], mec="none", label=n)
               for n in names if n != ALL]
    handles.append(Line2D([], [], ls="none", marker="o", ms=5, mfc=colours[names[0]] if len(names) == 1 else GREY,
                          mec="none", label="ok"))
    if unreliable:
        handles.append(Line2D([], [], ls="none", marker="o", ms=5, mfc="none",
                              mec=colours[names[0]] if len(names) == 1 else GREY, label="unreliable (not in box)"))
    handles.append(Patch(facecolor="none", edgecolor=BLACK, label="box: q1–q3, line: median (ok)"))
    if reference:
        handles.append(Patch(color=REFERENCE_BAND, label="reference (mean ± 2 SD)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), fontsize=FONT_SIZE - 1,
               frameon=False)


# ----------------------------------------------------------------------------- FCR
def _body_outline(ax: Axes) -> None:
    ax.add_patch(Rectangle((-BODY_DEPTH_H / 2, -0.5), BODY_DEPTH_H, 1.0, facecolor="#F2F2F2", edgecolor=GREY,
                           lw=0.9, zorder=0))
    ax.text(BODY_DEPTH_H / 2 - 0.04, -0.46, "ant.", ha="right", va="bottom", fontsize=FONT_SIZE - 2.5, color=GREY)
    ax.text(-BODY_DEPTH_H / 2 + 0.04, -0.46, "post.", ha="left", va="bottom", fontsize=FONT_SIZE - 2.5, color=GREY)


def _fcr_limits(points: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]]:
    """View limits: the schematic body and the points, but no further than FCR_VIEW_LIMIT_H."""
    lo = np.array([-BODY_DEPTH_H / 2 - 0.25, -0.75])
    hi = np.array([BODY_DEPTH_H / 2 + 0.25, 1.0])
    if len(points):
        lo = np.maximum(np.minimum(lo, points.min(axis=0) - 0.1), -FCR_VIEW_LIMIT_H)
        hi = np.minimum(np.maximum(hi, points.max(axis=0) + 0.1), FCR_VIEW_LIMIT_H)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def plot_cohort_fcr(rows: list[dict], groups: dict[str, str], summary_rows: list[dict] = (),
                    width_in: float = 7.0) -> Figure:
    """Per level, the FCR of every ``ok`` row in the lower vertebra's frame, coloured by group.

    Units of h, x anterior to the right, y cranial up, over a schematic unit-height vertebral body
    (depth BODY_DEPTH_H h) centred on the frame's origin.  ``unreliable`` rows are not drawn (their
    FCR is not to be trusted); each panel states how many were left out.  Where ``summary_rows``
    hold a group's mean and 95 % CI of ``fcr_x`` and ``fcr_y`` they are drawn as a cross.

    Parameters
    ----------
    rows : level rows (``levels.csv`` columns)
    groups : patient_id -> group (empty: one category, 'all')
    summary_rows : ``summary.csv`` rows (optional)
    width_in : figure width in inches

    Returns
    -------
    Figure
    """
    levels = ordered_levels(rows)
    names = categories(rows, groups)
    colours = category_colours(names)
    if not levels:
        return _empty(new_figure(width_in, 2.0), "no level was analysed")
    ok_rows = [r for r in rows if r["status"] == "ok" and _value(r, "fcr_x") is not None
               and _value(r, "fcr_y") is not None]
    points = np.array([(float(r["fcr_x"]), float(r["fcr_y"])) for r in ok_rows]).reshape(-1, 2)
    (x0, x1), (y0, y1) = _fcr_limits(points)
    ncols = min(len(levels), 3)
    nrows = -(-len(levels) // ncols)
    panel_w = (width_in - 0.6) / ncols
    fig = new_figure(width_in, 0.75 + nrows * (0.5 + (panel_w - 0.25) * (y1 - y0) / (x1 - x0)))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False)).ravel()
    index = _summary_index(list(summary_rows))
    for ax, level in zip(axes, levels):
        tidy_axes(ax)
        _body_outline(ax)
        ax.axhline(0, color=LIGHT_GREY, lw=0.5, zorder=0)
        ax.axvline(0, color=LIGHT_GREY, lw=0.5, zorder=0)
        level_rows = [r for r in rows if r["level"] == level]
        mine = [r for r in ok_rows if r["level"] == level]
        outside = 0
        for name in names:
            xy = np.array([(float(r["fcr_x"]), float(r["fcr_y"])) for r in mine
                           if category_of(r, groups) == name]).reshape(-1, 2)
            inside = (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
            outside += int((~inside).sum())
            ax.scatter(xy[inside, 0], xy[inside, 1], s=9, color=colours[name], lw=0,
                       alpha=_point_alpha(len(mine)), zorder=2)
        for name in names:
            sx, sy = index.get((name, level, "fcr_x")), index.get((name, level, "fcr_y"))
            if sx is None or sy is None or sx.get("ci95_low") is None or sy.get("ci95_low") is None:
                continue
            mx, my = float(sx["mean"]), float(sy["mean"])
            ax.errorbar(mx, my, xerr=[[mx - float(sx["ci95_low"])], [float(sx["ci95_high"]) - mx]],
                        yerr=[[my - float(sy["ci95_low"])], [float(sy["ci95_high"]) - my]], fmt="D", ms=4.5,
                        mfc=colours[name], mec=BLACK, mew=0.8, ecolor=BLACK, elinewidth=0.9, capsize=0, zorder=5)
        n_unreliable = sum(r["status"] == "unreliable" for r in level_rows)
        n_failed = sum(r["status"] == "failed" for r in level_rows)
        left_out = [f"{n_unreliable} unreliable"] if n_unreliable else []
        left_out += [f"{n_failed} failed"] if n_failed else []
        left_out += [f"{outside} outside view"] if outside else []
        ax.set_title(f"{level}: {len(mine)} ok", fontsize=FONT_SIZE, fontweight="bold", loc="left", pad=9)
        if left_out:
            ax.text(0.0, 1.01, "not shown: " + ", ".join(left_out), transform=ax.transAxes, ha="left",
                    va="bottom", fontsize=FONT_SIZE - 2, color=GREY, parse_math=False)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
    for ax in axes[len(levels):]:
        ax.set_axis_off()
    for column in range(ncols):  # the lowest panel of each column carries the x axis
        ax = axes[column::ncols][:len(levels[column::ncols])][-1]
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("x, anterior → (h)", fontsize=FONT_SIZE - 0.5)
    for ax in axes[::ncols]:
        ax.set_ylabel("y, cranial → (h)", fontsize=FONT_SIZE - 0.5)
    handles = [Line2D([], [], ls="none", marker="o", ms=5, mfc=colours[n], mec="none", label=n)
               for n in names if n != ALL]
    handles.append(Line2D([], [], ls="none", marker="D", ms=5, mfc="white", mec=BLACK,
                          label="mean ± 95% CI (summary)"))
    handles.append(Patch(facecolor="#F2F2F2", edgecolor=GREY, label=f"lower body, schematic (1 × {BODY_DEPTH_H:g} h)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), fontsize=FONT_SIZE - 1,
               frameon=False)
    return fig


# ----------------------------------------------------------------------------- status
def plot_cohort_status(summary_rows: list[dict], width_in: float = 7.0) -> Figure:
    """Per level, how many rows are ok, unreliable and failed (the summary's whole-cohort counts).

    Parameters
    ----------
    summary_rows : ``summary.csv`` rows; the ``group == 'all'``, ``measure == 'rotation_deg'`` row of
        each level gives its counts
    width_in : figure width in inches

    Returns
    -------
    Figure
    """
    counts = {r["level"]: r for r in summary_rows if r["group"] == ALL and r["measure"] == "rotation_deg"}
    levels = sorted(counts, key=level_key)
    fig = new_figure(width_in, 1.15 + 0.3 * max(len(levels), 1))
    if not levels:
        return _empty(fig, "no level was analysed")
    ax = fig.add_subplot()
    tidy_axes(ax)
    total = max(int(counts[lv]["n_levels"]) for lv in levels)
    for i, level in enumerate(levels):
        left = 0
        for status in ("ok", "unreliable", "failed"):
            n = int(counts[level][f"n_{status}"])
            if not n:
                continue
            colour, hatch = STATUS_STYLE[status]
            ax.barh(i, n, left=left, height=0.66, color=colour if status == "ok" else "white", edgecolor=colour,
                    hatch=hatch, lw=0.8)
            if n >= 0.06 * total:
                ax.text(left + n / 2, i, str(n), ha="center", va="center", fontsize=FONT_SIZE - 1,
                        color="white" if status == "ok" else BLACK,
                        bbox=None if status == "ok" else dict(boxstyle="square,pad=0.1", fc="white", ec="none"))
            left += n
    ax.set_yticks(range(len(levels)), levels, fontsize=FONT_SIZE)
    ax.tick_params(axis="y", length=0)
    ax.set_ylim(len(levels) - 0.5, -0.5)
    ax.set_xlim(0, total * 1.01)
    ax.set_xlabel("levels (one per patient with that level)", fontsize=FONT_SIZE)
    handles = [Patch(facecolor=STATUS_STYLE[s][0] if s == "ok" else "white", edgecolor=STATUS_STYLE[s][0],
                     hatch=STATUS_STYLE[s][1], label=s) for s in ("ok", "unreliable", "failed")]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=FONT_SIZE - 1, frameon=False)
    return fig
