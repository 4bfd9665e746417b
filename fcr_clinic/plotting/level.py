"""Per-level figure: the motion of the upper vertebra drawn in the lower vertebra's frame.

The frame (CONVENTIONS.md section 3) has x anterior to the right and y cranial up, in units of the
lower vertebra's height h, so it is drawn as is, whichever way the patient faced.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon

from fcr_clinic.analysis.levels import LevelResult
from fcr_clinic.landmarks.model import AI, AS, PI, PS

from ._style import (BLACK, ELLIPSE_MAX_DRAWN_SD, ELLIPSE_SD, EXTENSION_COLOUR, FCR_COLOUR, FLEXION_COLOUR,
                     FONT_SIZE, GREY, LIGHT_GREY, TITLE_SIZE, new_figure, status_marker, tidy_axes,
                     uncertainty_ellipse)
from .text import key_numbers

_RING = [AS, PS, PI, AI]


def _ring(corners: list[list[float]]) -> np.ndarray:
    """Corners (4, 2) as a polygon in AS, PS, PI, AI order without missing points."""
    c = np.asarray(corners, dtype=float)[_RING]
    return c[np.all(np.isfinite(c), axis=1)]


def _draw_vertebra(ax: Axes, corners: list[list[float]], **style) -> np.ndarray:
    ring = _ring(corners)
    if len(ring) >= 3:
        ax.add_patch(Polygon(ring, closed=True, **style))
    elif len(ring) == 2:
        # superior endplate only (partial reference): a thick line in the fill colour
        ax.plot(ring[:, 0], ring[:, 1], color=style.get("edgecolor", BLACK), lw=4, solid_capstyle="butt",
                zorder=style.get("zorder", 1))
    return ring


def _draw_motion(ax: Axes, level: LevelResult) -> list[np.ndarray]:
    ext, flex = level.geometry["extension"], level.geometry["flexion"]
    drawn = [_draw_vertebra(ax, ext.lower_in_frame, facecolor=LIGHT_GREY, edgecolor=GREY, lw=1.0, zorder=1)]
    drawn.append(_draw_vertebra(ax, ext.upper_in_frame, facecolor="none", edgecolor=EXTENSION_COLOUR, lw=1.6,
                                ls="--", zorder=3))
    drawn.append(_draw_vertebra(ax, flex.upper_in_frame, facecolor="none", edgecolor=FLEXION_COLOUR, lw=1.6,
                                zorder=3))
    a, b = np.asarray(ext.upper_in_frame, float), np.asarray(flex.upper_in_frame, float)
    for p, q in zip(a, b):
        if np.all(np.isfinite(p)) and np.all(np.isfinite(q)):
            ax.annotate("", xy=q, xytext=p, arrowprops=dict(arrowstyle="->", color=GREY, lw=0.8,
                                                           shrinkA=0, shrinkB=0), zorder=2)
    return drawn


def _draw_fcr(ax: Axes, level: LevelResult) -> np.ndarray | None:
    if level.fcr_x is None or level.fcr_y is None:
        return None
    centre = (level.fcr_x, level.fcr_y)
    ellipse = uncertainty_ellipse(centre, level.fcr_sd_major, level.fcr_sd_minor, level.fcr_ellipse_deg,
                                  facecolor=FCR_COLOUR, alpha=0.25, edgecolor=FCR_COLOUR, lw=1.0, zorder=4)
    if ellipse is not None:
        ax.add_patch(ellipse)
    style = status_marker(level.status)
    ax.plot(*centre, ls="none", marker=style.marker, ms=style.size + 1, mfc=style.facecolor,
            mec=style.edgecolor, mew=1.8 if level.status != "ok" else 0.8, zorder=5)
    return np.array([centre])


def _limits(ax: Axes, drawn: list[np.ndarray], fcr: np.ndarray | None) -> None:
    """Frame the vertebrae; an FCR far away (small rotations) may widen the view only up to a limit."""
    points = np.concatenate([d for d in drawn if len(d)])
    lo, hi = points.min(axis=0) - 0.25, points.max(axis=0) + 0.25
    if fcr is not None:
        lo = np.maximum(np.minimum(lo, fcr[0] - 0.25), lo - 1.5)
        hi = np.minimum(np.maximum(hi, fcr[0] + 0.25), hi + 1.5)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")


def _legend(ax: Axes, panel: Axes, level: LevelResult) -> None:
    style = status_marker(level.status)
    handles = [
        Line2D([], [], color=GREY, lw=6, alpha=0.5,
               label=f"{level.lower} superior endplate" if "partial_reference" in level.flags else f"{level.lower} (lower)"),
        Line2D([], [], color=EXTENSION_COLOUR, lw=1.6, ls="--", label=f"{level.upper} in extension"),
        Line2D([], [], color=FLEXION_COLOUR, lw=1.6, label=f"{level.upper} in flexion"),
        Line2D([], [], ls="none", marker="o", ms=style.size, mfc=style.facecolor, mec=style.edgecolor,
               label=f"FCR ({style.label})"),
    ]
    if level.fcr_sd_major is not None and level.fcr_sd_major <= ELLIPSE_MAX_DRAWN_SD:
        handles.append(Line2D([], [], color=FCR_COLOUR, lw=5, alpha=0.35, label=f"FCR {ELLIPSE_SD:g}-SD ellipse"))
    panel.legend(handles=handles, loc="upper left", fontsize=FONT_SIZE - 0.5, frameon=False, borderaxespad=0)


def _numbers_panel(panel: Axes, level: LevelResult) -> None:
    lines = [f"{name}: {value}" for name, value in key_numbers(level)]
    panel.text(0.02, 0.02, "\n".join(lines), transform=panel.transAxes, va="bottom", ha="left", fontsize=FONT_SIZE,
            linespacing=1.5, parse_math=False,
            bbox=dict(boxstyle="round,pad=0.5", facecolor="white", edgecolor=LIGHT_GREY))


def _failed(fig: Figure, level: LevelResult) -> Figure:
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.text(0.5, 0.55, f"{level.level}: failed", ha="center", va="center", fontsize=TITLE_SIZE,
            fontweight="bold", parse_math=False, transform=ax.transAxes)
    ax.text(0.5, 0.42, level.message or "no numbers could be computed", ha="center", va="top",
            fontsize=FONT_SIZE, wrap=True, parse_math=False, transform=ax.transAxes)
    return fig


def plot_level(level: LevelResult, width_in: float = 7.0, height_in: float = 3.1) -> Figure:
    """One level in the lower vertebra's frame: the lower vertebra, the upper one in extension and
    in flexion, the FCR (and its ellipse when known) and the key numbers.

    Parameters
    ----------
    level : LevelResult
        ``geometry[view].upper_in_frame`` / ``lower_in_frame`` (units of h), ``fcr_x``/``fcr_y`` (h),
        the uncertainty fields (drawn only when present) and the numbers shown in the side panel.
    width_in, height_in : figure size in inches

    Returns
    -------
    Figure
        A failed level (no geometry) gives a figure that says so and why.
    """
    fig = new_figure(width_in, height_in)
    if level.status == "failed" or not {"extension", "flexion"} <= set(level.geometry):
        return _failed(fig, level)
    ax, panel = fig.subplots(1, 2, width_ratios=(1.45, 1.0))
    panel.set_axis_off()
    tidy_axes(ax)
    drawn = _draw_motion(ax, level)
    fcr = _draw_fcr(ax, level)
    _limits(ax, drawn, fcr)
    ax.axhline(0, color=LIGHT_GREY, lw=0.6, zorder=0)
    ax.axvline(0, color=LIGHT_GREY, lw=0.6, zorder=0)
    ax.set_xlabel("x, anterior → (units of h)", fontsize=FONT_SIZE)
    ax.set_ylabel("y, cranial → (units of h)", fontsize=FONT_SIZE)
    status = "" if level.status == "ok" else f" ({level.status})"
    ax.set_title(f"{level.level}{status}: {level.upper} relative to {level.lower}",
                 fontsize=TITLE_SIZE, fontweight="bold", loc="left", parse_math=False)
    _legend(ax, panel, level)
    _numbers_panel(panel, level)
    return fig
