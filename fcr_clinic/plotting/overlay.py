"""Per-view overlay: the radiograph with the corners, vertebra outlines and names, and each
level's FCR at its place in the image (with its uncertainty ellipse when known).

Everything is drawn in full-resolution image pixels (x right, y down): the radiograph is shrunk
for display only and stretched back over its original pixel extent, so landmarks need no rescaling.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from fcr_clinic.analysis.levels import LevelResult, ViewGeometry
from fcr_clinic.analysis.patient import PatientResult
from fcr_clinic.imaging import Radiograph, downsample_for_display, to_display_uint8
from fcr_clinic.landmarks.model import AI, AS, PI, PS

from ._style import (BLACK, ELLIPSE_SD, FCR_COLOUR, FONT_SIZE, GREY, NEUTRAL_BACKGROUND, SKY_BLUE, BLUE,
                     TITLE_SIZE, new_figure, status_marker, uncertainty_ellipse)

#: Display pixels along the longest side of the shown radiograph (display only, never measured).
DISPLAY_MAX_SIDE = 1600

#: Margin around the digitised vertebrae, in units of their median height.
MARGIN_IN_H = 1.2

#: An FCR farther than this (units of h) from the vertebrae is not allowed to widen the view.
FCR_VIEW_LIMIT_IN_H = 2.5


def _corner_sets(result: PatientResult, view: str) -> dict[str, np.ndarray]:
    return dict(sorted(result.landmarks.corners.get(view, {}).items(),
                       key=lambda item: np.nanmean(item[1][:, 1]) if np.isfinite(item[1]).any() else 0.0))


def _median_height_px(corners: dict[str, np.ndarray]) -> float:
    sides = [[np.linalg.norm(c[AS] - c[AI]), np.linalg.norm(c[PS] - c[PI])] for c in corners.values()]
    heights = [float(np.mean([s for s in pair if np.isfinite(s)])) for pair in sides
               if any(np.isfinite(s) for s in pair)]
    if heights:
        return float(np.median(heights))
    widths = [np.linalg.norm(c[AS] - c[PS]) for c in corners.values()]
    widths = [w for w in widths if np.isfinite(w)]
    return float(np.median(widths)) if widths else 50.0


def _view_limits(corners: dict[str, np.ndarray], levels: list[LevelResult], view: str,
                 shape: tuple[int, int] | None) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) in image px: the vertebrae with a margin, FCRs near them, clipped to the image."""
    points = np.concatenate([c[np.all(np.isfinite(c), axis=1)] for c in corners.values()]) \
        if corners else np.zeros((1, 2))
    h = _median_height_px(corners)
    lo, hi = points.min(axis=0), points.max(axis=0)
    for level in levels:
        geometry = level.geometry.get(view)
        if geometry is not None and geometry.fcr_px is not None:
            p = np.asarray(geometry.fcr_px)
            if np.all(p >= lo - FCR_VIEW_LIMIT_IN_H * h) and np.all(p <= hi + FCR_VIEW_LIMIT_IN_H * h):
                lo, hi = np.minimum(lo, p), np.maximum(hi, p)
    lo, hi = lo - MARGIN_IN_H * h, hi + MARGIN_IN_H * h
    if shape is not None:
        rows, cols = shape
        lo = np.maximum(lo, [-0.5, -0.5])
        hi = np.minimum(hi, [cols - 0.5, rows - 0.5])
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _draw_radiograph(ax: Axes, radiograph: Radiograph) -> None:
    small, _ = downsample_for_display(radiograph.pixels, DISPLAY_MAX_SIDE)
    rows, cols = radiograph.shape
    ax.imshow(to_display_uint8(small), cmap="gray", vmin=0, vmax=255, interpolation="antialiased",
              extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))


def _anterior_direction(corners: np.ndarray) -> np.ndarray | None:
    anterior = np.nanmean(corners[[AS, AI]], axis=0)
    posterior = np.nanmean(corners[[PS, PI]], axis=0)
    d = anterior - posterior
    n = float(np.hypot(*d))
    return d / n if np.isfinite(n) and n > 0 else None


def _label_style(on_radiograph: bool, colour: str | None = None) -> dict:
    """Text colour and halo: light on a radiograph, dark on the neutral background."""
    ink, halo = ("white", BLACK) if on_radiograph else (BLACK, "white")
    return dict(color=colour if colour and on_radiograph else ink,
                path_effects=[patheffects.withStroke(linewidth=2.2 if on_radiograph else 3.0, foreground=halo)])


def _draw_vertebrae(ax: Axes, corners: dict[str, np.ndarray], outline: str, h_px: float,
                    on_radiograph: bool) -> None:
    for name, c in corners.items():
        present = np.all(np.isfinite(c), axis=1)
        ring = c[[i for i in (AS, PS, PI, AI) if present[i]]]
        if len(ring) >= 2:
            closed = np.vstack([ring, ring[:1]]) if len(ring) > 2 else ring
            ax.plot(closed[:, 0], closed[:, 1], color=outline, lw=1.1, solid_joinstyle="round")
        ax.plot(c[present, 0], c[present, 1], ls="none", marker="o", ms=3.2, mfc="white", mec=BLACK, mew=0.6)
        direction = _anterior_direction(c)
        centre = np.nanmean(c, axis=0)
        if direction is None or not np.all(np.isfinite(centre)):
            continue
        depths = [d for d in (np.linalg.norm(c[AS] - c[PS]), np.linalg.norm(c[AI] - c[PI])) if np.isfinite(d)]
        depth = float(np.mean(depths)) if depths else h_px
        anchor = centre + direction * (0.5 * depth + 0.45 * h_px)
        ax.text(*anchor, name, fontsize=FONT_SIZE + 0.5, fontweight="bold", ha="center", va="center",
                parse_math=False, clip_on=True, **_label_style(on_radiograph))


def _image_angle_deg(geometry: ViewGeometry, frame_angle_deg: float) -> float:
    """Angle (degrees, data coordinates) of a lower-frame direction drawn in the image."""
    a = math.radians(frame_angle_deg)
    vx = math.cos(a) * geometry.x_axis[0] + math.sin(a) * geometry.y_axis[0]
    vy = math.cos(a) * geometry.x_axis[1] + math.sin(a) * geometry.y_axis[1]
    return math.degrees(math.atan2(vy, vx))


def _draw_fcrs(ax: Axes, levels: list[LevelResult], view: str, h_px: float, on_radiograph: bool) -> bool:
    """Draw every level's FCR; returns True when at least one ellipse was drawn."""
    drew_ellipse = False
    for level in levels:
        geometry = level.geometry.get(view)
        if geometry is None or geometry.fcr_px is None:
            continue
        style = status_marker(level.status)
        angle = None if level.fcr_ellipse_deg is None else _image_angle_deg(geometry, level.fcr_ellipse_deg)
        ellipse = uncertainty_ellipse(geometry.fcr_px, level.fcr_sd_major, level.fcr_sd_minor, angle,
                                      scale=geometry.height_px, facecolor="none", edgecolor=FCR_COLOUR,
                                      lw=1.0, ls="-" if level.status == "ok" else "--")
        if ellipse is not None:
            ax.add_patch(ellipse)
            drew_ellipse = True
        ax.plot(*geometry.fcr_px, ls="none", marker=style.marker, ms=style.size, mfc=style.facecolor,
                mec=style.edgecolor, mew=1.6 if level.status != "ok" else 0.8)
        # label on the posterior side of the FCR, away from the vertebra names (drawn anteriorly)
        posterior = -np.asarray(geometry.x_axis)
        anchor = np.asarray(geometry.fcr_px) + posterior * 0.42 * h_px
        ax.text(*anchor, level.level, fontsize=FONT_SIZE - 0.5, fontweight="bold", ha="center", va="center",
                parse_math=False, clip_on=True, **_label_style(on_radiograph, FCR_COLOUR))
    return drew_ellipse


def _legend(ax: Axes, outline: str, statuses: set[str], ellipse: bool) -> None:
    handles = [Line2D([], [], color=outline, marker="o", ms=3.2, mfc="white", mec=BLACK, mew=0.6, lw=1.1,
                      label="corners and outline")]
    for status, words in (("ok", "FCR (ok)"), ("unreliable", "FCR (unreliable)")):
        if status in statuses:
            s = status_marker(status)
            handles.append(Line2D([], [], ls="none", marker=s.marker, ms=s.size, mfc=s.facecolor, mec=s.edgecolor,
                                  mew=1.6 if status != "ok" else 0.8, label=words))
    if ellipse:
        handles.append(Line2D([], [], color=FCR_COLOUR, lw=1.0, label=f"FCR {ELLIPSE_SD:g}-SD ellipse"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=len(handles),
              fontsize=FONT_SIZE - 1, frameon=False, handletextpad=0.4, columnspacing=1.2)


def _outside_note(levels: list[LevelResult], view: str, limits: tuple[float, float, float, float]) -> str:
    x0, x1, y0, y1 = limits
    outside = [lv.level for lv in levels
               if lv.geometry.get(view) is not None and lv.geometry[view].fcr_px is not None
               and not (x0 <= lv.geometry[view].fcr_px[0] <= x1 and y0 <= lv.geometry[view].fcr_px[1] <= y1)]
    return f"FCR outside the shown area: {', '.join(outside)}" if outside else ""


def plot_view_overlay(result: PatientResult, view: str, width_in: float = 4.6) -> Figure:
    """The radiograph of one view with corners, outlines, vertebra names and each level's FCR.

    Parameters
    ----------
    result : PatientResult
        Its ``landmarks`` (image px), ``levels`` (``geometry[view].fcr_px``, status, uncertainty)
        and ``images[view].radiograph`` (None: the landmarks are drawn on a neutral background).
    view : 'extension' or 'flexion'
    width_in : figure width in inches; the height follows the shown area's aspect ratio

    Returns
    -------
    Figure
        Levels that are not ``ok`` have hollow FCR markers (and dashed ellipses).
    """
    image = result.images.get(view)
    radiograph = image.radiograph if image is not None else None
    corners = _corner_sets(result, view)
    h_px = _median_height_px(corners)
    limits = _view_limits(corners, result.levels, view, radiograph.shape if radiograph is not None else None)
    x0, x1, y0, y1 = limits
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig = new_figure(width_in, min(max(width_in * aspect + 0.7, 3.0), 9.0))
    ax = fig.add_subplot()
    if radiograph is not None:
        _draw_radiograph(ax, radiograph)
        outline = SKY_BLUE
    else:
        ax.set_facecolor(NEUTRAL_BACKGROUND)
        outline = BLUE
    _draw_vertebrae(ax, corners, outline, h_px, radiograph is not None)
    ellipse = _draw_fcrs(ax, result.levels, view, h_px, radiograph is not None)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)  # image y down
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    source = "no radiograph: landmarks only" if radiograph is None else f"{radiograph.path.name}, " \
        f"{radiograph.cols}×{radiograph.rows} px"
    ax.set_title(f"{view.capitalize()}", fontsize=TITLE_SIZE, fontweight="bold", loc="left")
    ax.set_title(source, fontsize=FONT_SIZE - 1, loc="right", color=GREY, parse_math=False)
    _legend(ax, outline, {lv.status for lv in result.levels if lv.geometry.get(view) is not None
                          and lv.geometry[view].fcr_px is not None}, ellipse)
    note = _outside_note(result.levels, view, limits)
    if note:
        ax.text(0.01, 0.01, note, transform=ax.transAxes, fontsize=FONT_SIZE - 1, va="bottom", parse_math=False,
                **_label_style(radiograph is not None))
    return fig
