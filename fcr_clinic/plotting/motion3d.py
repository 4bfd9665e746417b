"""3-D figure of markers before and after a rigid motion, and its helical axis."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from fcr_clinic.plotting.output import save_png


def plot_marker_motion(result, path: str | Path) -> Path:
    """Draw markers before (open) and after (filled), their displacement and the helical axis."""
    fig = Figure(figsize=(7, 6), dpi=120)
    ax = fig.add_subplot(projection="3d")
    before, after = result.before, result.after
    ax.scatter(*before.T, facecolors="none", edgecolors="tab:blue", s=40, label="before")
    ax.scatter(*after.T, color="tab:orange", s=40, label="after")
    for p, q, name in zip(before, after, result.names):
        ax.plot(*np.stack([p, q]).T, color="0.6", lw=0.8)
        ax.text(*q, f" {name}", fontsize=7)
    points = np.vstack([before, after])
    centre = points.mean(axis=0)
    extent = max(float(np.ptp(points, axis=0).max()), 1e-9)
    axis = result.axis
    if str(axis.status) != "no_motion":
        n, s = axis.direction, axis.point
        foot = s + np.dot(centre - s, n) * n  # axis point nearest the markers
        ends = np.stack([foot - 0.75 * extent * n, foot + 0.75 * extent * n])
        ax.plot(*ends.T, color="tab:red", lw=2.5,
                label=f"helical axis: φ = {np.degrees(float(axis.angle)):.2f}°, t = {float(axis.displacement):.3g}")
        ax.quiver(*foot, *(0.4 * extent * n), color="tab:red", arrow_length_ratio=0.2)
    lo, hi = centre - 0.8 * extent, centre + 0.8 * extent
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]), xlabel="x", ylabel="y", zlabel="z")
    ax.set_title(f"{result.before_path.name} → {result.after_path.name}\nRMS residual {float(result.motion.residual):.3g}",
                 fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    return save_png(fig, path)
