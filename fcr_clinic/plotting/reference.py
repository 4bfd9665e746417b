"""Per-patient figure: rotation and translation of each level against the reference intervals."""

from __future__ import annotations

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from fcr_clinic.analysis.levels import LevelResult
from fcr_clinic.analysis.patient import PatientResult
from fcr_clinic.analysis.reference import ReferenceInterval, reference_intervals

from .style import (BLACK, BLUE, FONT_SIZE, GREY, REFERENCE_BAND, TITLE_SIZE, VERMILLION, status_marker,
                     tidy_axes)

_BAND_HALF_HEIGHT = 0.32


def _panel(ax: Axes, levels: list[LevelResult], reference: dict[str, ReferenceInterval], measure: str) -> None:
    """One measure ('rotation' or 'translation'): a band and mean line per level, the patient's value."""
    for row, level in enumerate(levels):
        ref = reference.get(level.level)
        if ref is not None:
            low, high, mean = ref.limits("rotation_deg" if measure == "rotation" else "translation")
            ax.fill_betweenx([row - _BAND_HALF_HEIGHT, row + _BAND_HALF_HEIGHT], low, high, color=REFERENCE_BAND,
                             lw=0, zorder=1)
            ax.plot([mean, mean], [row - _BAND_HALF_HEIGHT, row + _BAND_HALF_HEIGHT], color=BLUE, lw=1.4, zorder=2)
        value = level.rotation_deg if measure == "rotation" else level.translation
        if level.status == "failed" or value is None:
            ax.text(0.02, row, "failed" if level.status == "failed" else "undefined", transform=ax.get_yaxis_transform(),
                    va="center", fontsize=FONT_SIZE - 1, color=GREY, style="italic")
            continue
        finding = level.rotation_finding if measure == "rotation" else level.translation_finding
        colour = VERMILLION if finding in ("reduced", "increased") else BLACK
        interval = level.interval("rotation_deg" if measure == "rotation" else "translation")
        if interval is not None:
            ax.plot(interval, [row, row], color=colour, lw=1.3, solid_capstyle="butt", zorder=3)
        style = status_marker(level.status, colour=colour)
        ax.plot(value, row, ls="none", marker="D", ms=6.5, mfc=style.facecolor,
                mec=style.edgecolor, mew=0.8 if level.status == "ok" else 1.6, zorder=4)
        if ref is None:
            ax.text(value, row + 0.38, "no reference", ha="center", va="bottom", fontsize=FONT_SIZE - 1.5, color=GREY)


def _legend(fig: Figure, statuses: set[str], intervals: bool, abnormal: bool) -> None:
    handles = [Patch(color=REFERENCE_BAND, label="reference interval (mean ± 2 SD)"),
               Line2D([], [], color=BLUE, lw=1.4, label="reference mean")]
    if intervals:
        handles.append(Line2D([], [], color=BLACK, lw=1.3, label="95% interval"))
    if abnormal:
        handles.append(Line2D([], [], ls="none", marker="D", ms=6.5, mfc=VERMILLION, mec=VERMILLION,
                              label="outside the reference"))
    for status in ("ok", "unreliable"):
        if status in statuses:
            s = status_marker(status, colour=BLACK)
            handles.append(Line2D([], [], ls="none", marker="D", ms=6.5, mfc=s.facecolor, mec=s.edgecolor,
                                  mew=0.8 if status == "ok" else 1.6, label=f"this patient ({status})"))
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=min(len(handles), 3),
               fontsize=FONT_SIZE - 0.5, frameon=False)


def plot_levels_vs_reference(result: PatientResult, reference: dict[str, ReferenceInterval] | None = None,
                             width_in: float = 7.0) -> Figure:
    """Rotation (°) and translation (units of d) of each level against the reference intervals.

    Parameters
    ----------
    result : PatientResult
        Its levels, drawn cranial at the top; ``ok`` values as filled markers, ``unreliable`` hollow,
        ``failed`` as a word.
    reference : reference intervals by level (default: Abbott et al. 2006, Table 5)
    width_in : figure width in inches

    Returns
    -------
    Figure
    """
    reference = reference_intervals() if reference is None else reference
    levels = list(result.levels)
    height_in = 1.75 + 0.42 * max(len(levels), 1)
    fig = Figure(figsize=(width_in, height_in), dpi=150, facecolor="white")
    # a fixed layout (cheaper than constrained): room for level names left, axis labels and legend below
    axes = fig.subplots(1, 2, sharey=True, gridspec_kw=dict(left=0.7 / width_in, right=1 - 0.15 / width_in,
                                                            top=1 - 0.3 / height_in, bottom=1.15 / height_in,
                                                            wspace=0.08))
    for ax, measure, label in ((axes[0], "rotation", "rotation, extension → flexion (°)"),
                               (axes[1], "translation", "translation (units of vertebral depth d)")):
        tidy_axes(ax)
        _panel(ax, levels, reference, measure)
        ax.set_xlabel(label, fontsize=FONT_SIZE)
        ax.axvline(0, color=GREY, lw=0.6, ls=":", zorder=0)
        ax.grid(axis="x", color="#EEEEEE", lw=0.6, zorder=0)
        ax.set_axisbelow(True)
    axes[0].set_yticks(range(len(levels)), [lv.level for lv in levels], fontsize=FONT_SIZE)
    axes[0].set_ylim(len(levels) - 0.5, -0.5)  # cranial level at the top, as in the spine
    axes[0].set_title("Rotation", fontsize=TITLE_SIZE, fontweight="bold", loc="left")
    axes[1].set_title("Translation", fontsize=TITLE_SIZE, fontweight="bold", loc="left")
    _legend(fig, {lv.status for lv in levels if lv.status != "failed"},
            any(lv.rotation_sd_deg is not None for lv in levels),
            any({lv.rotation_finding, lv.translation_finding} & {"reduced", "increased"} for lv in levels))
    return fig
