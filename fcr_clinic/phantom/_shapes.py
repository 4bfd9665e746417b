"""Outlines of each bone in its own body frame, for drawing and for sizing the film.

A vertebra's body frame: origin at the midpoint of its inferior endplate, x anterior, y cranial,
millimetres.  Its four corners (AS, PS, PI, AI) are vertices of the body outline, so the landmarks
sit exactly on the drawn corners.  Everything here is pure geometry (numpy only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class BoneShape:
    """One filled polygon of a radiographic bone model, in the body frame (mm).

    Attributes
    ----------
    name : what it represents, e.g. 'body', 'pedicle', 'spinous_process'
    polygon_mm : (m, 2) closed outline, x anterior, y cranial
    fill : attenuation of the interior (arbitrary bone-equivalent units)
    rim : extra attenuation of the cortical rim drawn along the outline
    rim_mm : cortical rim thickness
    textured : whether the interior gets trabecular texture
    bilateral_mm : (dx, dy) offset between the left and right copies of a paired structure seen in a
        lateral projection (drawn twice at half density); (0, 0) for midline structures
    closed : False for an open polyline (only the rim is drawn)
    """

    name: str
    polygon_mm: np.ndarray
    fill: float
    rim: float
    rim_mm: float
    textured: bool = False
    bilateral_mm: tuple[float, float] = (0.0, 0.0)
    closed: bool = True


def _rot90(v: np.ndarray) -> np.ndarray:
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _bowed_side(p0: np.ndarray, p1: np.ndarray, inward_mm: float, n: int) -> np.ndarray:
    """Points from p0 towards p1 (p1 excluded), bowed inward (left of p0->p1) by inward_mm at mid-length."""
    t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
    e = p1 - p0
    inward = _rot90(e / np.linalg.norm(e))
    return p0 + t * e + inward * (inward_mm * np.sin(np.pi * t))


def body_outline_mm(corners_mm: np.ndarray, endplate_concavity_mm: float, n_per_side: int = 24) -> np.ndarray:
    """Outline of a vertebral body through its four corners, endplates and walls slightly concave.

    Parameters
    ----------
    corners_mm : (4, 2) AS, PS, PI, AI in the body frame (mm); this order runs counter-clockwise
    endplate_concavity_mm : depth of the endplate concavity at mid-endplate

    Returns
    -------
    (4 * n_per_side, 2) polygon whose vertices 0, n, 2n, 3n are exactly AS, PS, PI, AI.
    """
    a_s, p_s, p_i, a_i = (np.asarray(c, dtype=float) for c in corners_mm)
    depth = 0.5 * (np.linalg.norm(a_s - p_s) + np.linalg.norm(a_i - p_i))
    waist_anterior = 0.025 * depth
    waist_posterior = 0.012 * depth
    return np.concatenate(
        [
            _bowed_side(a_s, p_s, endplate_concavity_mm, n_per_side),
            _bowed_side(p_s, p_i, waist_posterior, n_per_side),
            _bowed_side(p_i, a_i, endplate_concavity_mm, n_per_side),
            _bowed_side(a_i, a_s, waist_anterior, n_per_side),
        ]
    )


def _ellipse(cx: float, cy: float, rx: float, ry: float, n: int = 32, angle_deg: float = 0.0) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    x, y = rx * np.cos(t), ry * np.sin(t)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def _smooth_closed(points: list[tuple[float, float]], n: int = 6) -> np.ndarray:
    """Chaikin-smooth a closed polygon (keeps it inside the control polygon's hull)."""
    p = np.asarray(points, dtype=float)
    for _ in range(n // 2):
        q = 0.75 * p + 0.25 * np.roll(p, -1, axis=0)
        r = 0.25 * p + 0.75 * np.roll(p, -1, axis=0)
        p = np.stack([q, r], axis=1).reshape(-1, 2)
    return p


def _frame_numbers(corners_mm: np.ndarray) -> tuple[float, float, float]:
    """(x of the posterior wall, mean height, mean depth) of a body in its own frame, mm."""
    a_s, p_s, p_i, a_i = corners_mm
    x_post = 0.5 * (p_s[0] + p_i[0])
    height = 0.5 * (np.linalg.norm(a_s - a_i) + np.linalg.norm(p_s - p_i))
    depth = 0.5 * (np.linalg.norm(a_s - p_s) + np.linalg.norm(a_i - p_i))
    return float(x_post), float(height), float(depth)


def _body_shapes(corners_mm: np.ndarray, concavity_mm: float, rim_mm: float) -> list[BoneShape]:
    outline = body_outline_mm(corners_mm, concavity_mm)
    n = len(outline) // 4
    superior = np.vstack([outline[:n], corners_mm[1]])
    inferior = np.vstack([outline[2 * n : 3 * n], corners_mm[3]])
    return [
        BoneShape("body", outline, fill=0.6, rim=0.5, rim_mm=rim_mm, textured=True),
        # endplates are seen tangentially on a lateral film: the brightest lines of the body
        BoneShape("superior_endplate", superior, 0.0, 0.5, 1.4 * rim_mm, closed=False),
        BoneShape("inferior_endplate", inferior, 0.0, 0.5, 1.4 * rim_mm, closed=False),
    ]


def lumbar_shapes(corners_mm: np.ndarray) -> list[BoneShape]:
    """Body, pedicle, articular column (superior/inferior articular processes, pars) and spinous process."""
    xp, h, d = _frame_numbers(corners_mm)
    s = d / 40.0
    shapes = _body_shapes(corners_mm, 0.035 * d, 0.9)
    pedicle = [(xp + 2, 0.97 * h), (xp - 8 * s, 0.95 * h), (xp - 15 * s, 0.92 * h), (xp - 16 * s, 0.50 * h),
               (xp - 8 * s, 0.52 * h), (xp + 2, 0.45 * h)]
    column = [
        (xp - 11 * s, 0.86 * h), (xp - 12 * s, h + 7 * s), (xp - 15 * s, h + 10 * s), (xp - 19 * s, h + 6 * s),
        (xp - 21 * s, 0.78 * h), (xp - 27 * s, 0.72 * h), (xp - 29 * s, 0.30 * h), (xp - 28 * s, 0.0),
        (xp - 27 * s, -7 * s), (xp - 24 * s, -10 * s), (xp - 20 * s, -7 * s), (xp - 19 * s, 0.12 * h),
        (xp - 16 * s, 0.42 * h),
    ]
    spinous = [
        (xp - 24 * s, 0.74 * h), (xp - 36 * s, 0.70 * h), (xp - 50 * s, 0.74 * h), (xp - 56 * s, 0.78 * h),
        (xp - 59 * s, 0.70 * h), (xp - 59 * s, 0.16 * h), (xp - 55 * s, 0.08 * h), (xp - 45 * s, 0.14 * h),
        (xp - 34 * s, 0.22 * h), (xp - 25 * s, 0.24 * h),
    ]
    shapes += [
        BoneShape("pedicle", _smooth_closed(pedicle, 2), 0.6, 0.35, 0.9, True, (1.2 * s, 0.8 * s)),
        BoneShape("articular_column", _smooth_closed(column, 4), 0.65, 0.45, 0.9, True, (1.6 * s, 1.2 * s)),
        BoneShape("spinous_process", _smooth_closed(spinous, 2), 0.45, 0.5, 1.2, True),
    ]
    return shapes


def _chaikin_open(points: list[tuple[float, float]], n: int = 4) -> np.ndarray:
    """Chaikin-smooth an open chain, keeping its end points."""
    p = np.asarray(points, dtype=float)
    for _ in range(n // 2):
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        p = np.vstack([p[:1], np.stack([q, r], axis=1).reshape(-1, 2), p[-1:]])
    return p


def sacrum_shapes(corners_mm: np.ndarray) -> list[BoneShape]:
    """S1 fused with the sacral column below it, the dorsal sacrum, the S1 facets and the superimposed ilia."""
    xp, h, d = _frame_numbers(corners_mm)
    a_s, p_s, p_i, a_i = (np.asarray(c, dtype=float) for c in corners_mm)
    s = d / 45.0
    xa, xq = a_i[0], p_i[0]
    n = 24
    posterior_surface = _chaikin_open(
        [(xq, 0.0), (xq + 4 * s, -18 * s), (xq + 10 * s, -38 * s), (xq + 17 * s, -56 * s), (xq + 22 * s, -72 * s)])
    anterior_surface = _chaikin_open(
        [(xa - 2 * s, -80 * s), (xa + 9 * s, -66 * s), (xa + 7 * s, -50 * s), (xa + 3 * s, -34 * s),
         (xa + 1 * s, -16 * s), (xa, 0.0)])
    outline = np.vstack([
        _bowed_side(a_s, p_s, 0.02 * d, n),
        _bowed_side(p_s, p_i, 0.01 * d, n),
        posterior_surface,
        anterior_surface[:-1],
        _bowed_side(a_i, a_s, 0.015 * d, n),
    ])
    superior = np.vstack([outline[:n], p_s])
    s1_s2 = np.array([[xa - 1 * s, 0.0], [xq + 1 * s, 0.0]])
    segment_lines = [np.array([[xa - 1 * s, y], [xq + 3 * s + (-y / 60.0) * 12 * s, y]])
                     for y in (-20 * s, -39 * s, -57 * s)]
    plate = [
        (xp - 8 * s, 0.75 * h), (xp - 8 * s, 0.2 * h), (xq - 6 * s, -20 * s), (xq + 1 * s, -40 * s),
        (xq + 8 * s, -58 * s), (xq + 13 * s, -74 * s), (xq + 5 * s, -77 * s), (xq - 5 * s, -60 * s),
        (xq - 15 * s, -40 * s), (xq - 21 * s, -18 * s), (xp - 25 * s, 0.2 * h), (xp - 22 * s, 0.65 * h),
    ]
    facet = [(xp - 7 * s, 0.7 * h), (xp - 9 * s, h + 8 * s), (xp - 13 * s, h + 10 * s), (xp - 17 * s, h + 4 * s),
             (xp - 18 * s, 0.6 * h)]
    crest = _chaikin_open([
        (xa + 60 * s, -2 * s), (xa + 52 * s, h + 16 * s), (xa + 28 * s, h + 34 * s), (xp + 5 * s, h + 42 * s),
        (xp - 22 * s, h + 34 * s), (xp - 36 * s, 10 * s), (xp - 32 * s, -22 * s),
    ], 6)
    wing = np.vstack([crest, [(xp - 10 * s, -160 * s), (xa + 40 * s, -160 * s)]])
    shapes = [
        BoneShape("sacrum", outline, 0.8, 0.8, 1.0, True),
        BoneShape("superior_endplate", superior, 0.0, 0.5, 1.4, closed=False),
        BoneShape("s1_s2_junction", s1_s2, 0.0, 0.15, 1.2, closed=False),
        BoneShape("sacral_plate", _smooth_closed(plate), 0.5, 0.4, 1.0, True, (2.0 * s, 0.0)),
        BoneShape("s1_facet", _smooth_closed(facet), 0.5, 0.45, 0.9, True, (1.6 * s, 1.2 * s)),
        BoneShape("ilium", wing, 0.2, 0.0, 0.0, True, (6.0 * s, 4.0 * s)),
        BoneShape("iliac_crest", crest, 0.0, 0.28, 1.6, closed=False, bilateral_mm=(6.0 * s, 4.0 * s)),
    ]
    shapes += [BoneShape("sacral_segment_line", line, 0.0, 0.2, 1.0, closed=False) for line in segment_lines[1:]]
    return shapes


_CERVICAL_SPINOUS_MM = {"C2": 22.0, "C3": 14.0, "C4": 14.0, "C5": 15.0, "C6": 19.0, "C7": 26.0, "T1": 28.0}


def cervical_shapes(corners_mm: np.ndarray, name: str) -> list[BoneShape]:
    """Body, articular pillar, lamina and spinous process of a cervical (or T1) vertebra; dens and C1 on C2."""
    xp, h, d = _frame_numbers(corners_mm)
    s = d / 16.0
    shapes = _body_shapes(corners_mm, 0.04 * d, 0.7)
    pillar = [(xp - 3 * s, h + 1 * s), (xp - 15 * s, h - 10 * s), (xp - 16 * s, -14 * s), (xp - 4 * s, -3 * s)]
    length = _CERVICAL_SPINOUS_MM.get(name, 16.0) * s
    drop = 0.3 * length
    spinous = [
        (xp - 12 * s, 0.80 * h), (xp - 12 * s - length, 0.55 * h - drop), (xp - 14 * s - length, 0.3 * h - drop),
        (xp - 12 * s - 0.9 * length, 0.05 * h - drop), (xp - 13 * s, 0.05 * h),
    ]
    shapes += [
        BoneShape("pedicle", _smooth_closed([(xp + 1, 0.85 * h), (xp - 5 * s, 0.8 * h), (xp - 5 * s, 0.45 * h),
                                             (xp + 1, 0.5 * h)]), 0.6, 0.4, 0.7, True, (0.8 * s, 0.5 * s)),
        BoneShape("articular_pillar", _smooth_closed(pillar, 4), 0.75, 0.5, 0.8, True, (1.0 * s, 1.0 * s)),
        BoneShape("spinous_process", _smooth_closed(spinous), 0.55, 0.5, 0.8, True),
    ]
    if name == "C2":
        a_s, p_s = corners_mm[0], corners_mm[1]
        xm = 0.5 * (a_s[0] + p_s[0])
        top = max(a_s[1], p_s[1])
        dens = [(xm + 4.5 * s, top - 1), (xm + 4 * s, top + 11 * s), (xm + 1 * s, top + 16 * s),
                (xm - 3 * s, top + 15 * s), (xm - 5 * s, top + 10 * s), (xm - 5 * s, top - 1)]
        shapes += [
            BoneShape("dens", _smooth_closed(dens), 0.8, 0.5, 0.8, True),
            BoneShape("c1_anterior_arch", _ellipse(a_s[0] + 4.5 * s, top + 11 * s, 3.2 * s, 5.5 * s), 0.6, 0.6, 0.9),
            BoneShape("c1_posterior_arch", _ellipse(xp - 30 * s, top + 9 * s, 13 * s, 3.5 * s, angle_deg=8.0),
                      0.55, 0.5, 0.8),
        ]
    return shapes


def shapes_for(name: str, region: str, corners_mm: np.ndarray) -> list[BoneShape]:
    """All bone shapes of vertebra `name` in its body frame, given its four corners (mm)."""
    if name == "S1":
        return sacrum_shapes(corners_mm)
    if region == "lumbar":
        return lumbar_shapes(corners_mm)
    return cervical_shapes(corners_mm, name)
