"""PDF renderer of the report model: A4 pages drawn with matplotlib (PdfPages), deterministic.

A small flow layout: blocks are placed from the top of the page down; text is wrapped with widths
measured by matplotlib's own text engine; tables break between rows (repeating their header).
The same model gives the same bytes (no dates; fixed Producer and Creator).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.image import imread
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.textpath import TextToPath

from fcr_clinic import __version__
from fcr_clinic.files import write_bytes

from .model import BulletList, ImageRow, Paragraph, ReportModel, Section, Table

PAGE_IN = (8.27, 11.69)  # A4 portrait
MARGIN_IN = 0.6
FOOTER_IN = 0.45
BODY_PT = 8.5
SMALL_PT = 7.5
LINE = 1.32  # line height / font size
PT = 1 / 72  # inches per point

INK = "#1A1A1A"
MUTED = "#5A5A5A"
RULE = "#C8C8C8"
HEADER_FILL = "#EDEFF2"
NOTE_FILL = "#FFF4D6"
WARNING_FILL = "#FBE3D6"
DISCLAIMER_FILL = "#FDEBD3"
STATUS_INK = {"ok": INK, "unreliable": "#8A5A00", "failed": "#B03A00"}

_MEASURE = TextToPath()  # unhinted outlines: widths in points, as the PDF draws them


def _width_pt(text: str, size: float, bold: bool = False) -> float:
    prop = FontProperties(size=size, weight="bold" if bold else "normal")
    width, _, _ = _MEASURE.get_text_width_height_descent(text, prop, ismath=False)
    return float(width)


def wrap(text: str, width_in: float, size: float, bold: bool = False) -> list[str]:
    """Greedy word wrap of ``text`` to ``width_in`` inches at ``size`` points (explicit newlines kept)."""
    limit = width_in * 72
    lines: list[str] = []
    for paragraph in text.split("\n"):
        current = ""
        for word in paragraph.split(" "):
            candidate = f"{current} {word}" if current else word
            if current and _width_pt(candidate, size, bold) > limit:
                lines.append(current)
                current = word
            else:
                current = candidate
        lines.append(current)
    return lines


@dataclass
class _Cursor:
    fig: Figure | None = None
    y_in: float = 0.0  # distance from the top of the page
    page: int = 0


class _PdfLayout:
    """Places blocks on A4 pages of a PdfPages, top to bottom."""

    def __init__(self, pdf: PdfPages, model: ReportModel) -> None:
        self.pdf, self.model = pdf, model
        self.cursor = _Cursor()
        self.width_in = PAGE_IN[0] - 2 * MARGIN_IN
        self.bottom_in = PAGE_IN[1] - MARGIN_IN - FOOTER_IN

    # -- pages
    def _finish_page(self) -> None:
        c = self.cursor
        if c.fig is None:
            return
        footer = f"{self.model.patient_id}  ·  {self.model.software}  ·  research tool, not a diagnostic device"
        self._text_at(MARGIN_IN, PAGE_IN[1] - MARGIN_IN - 0.1, footer, SMALL_PT, color=MUTED, va="bottom")
        self._text_at(PAGE_IN[0] - MARGIN_IN, PAGE_IN[1] - MARGIN_IN - 0.1, f"page {c.page}", SMALL_PT,
                      color=MUTED, va="bottom", ha="right")
        self.pdf.savefig(c.fig)
        c.fig = None

    def new_page(self) -> None:
        self._finish_page()
        self.cursor = _Cursor(Figure(figsize=PAGE_IN, facecolor="white"), MARGIN_IN, self.cursor.page + 1)

    def ensure(self, height_in: float) -> None:
        """Start a new page unless ``height_in`` fits below the cursor."""
        if self.cursor.fig is None or (self.cursor.y_in + height_in > self.bottom_in
                                       and self.cursor.y_in > MARGIN_IN + 1e-6):
            self.new_page()

    def close(self) -> None:
        self._finish_page()

    # -- primitives (inches from the top-left corner of the page)
    def _text_at(self, x_in: float, y_in: float, text: str, size: float, color: str = INK, bold: bool = False,
                 va: str = "top", ha: str = "left") -> None:
        self.cursor.fig.text(x_in / PAGE_IN[0], 1 - y_in / PAGE_IN[1], text, fontsize=size, color=color,
                             fontweight="bold" if bold else "normal", va=va, ha=ha, parse_math=False,
                             linespacing=LINE)

    def _box(self, x_in: float, y_in: float, w_in: float, h_in: float, fill: str, edge: str = "none") -> None:
        self.cursor.fig.add_artist(Rectangle((x_in / PAGE_IN[0], 1 - (y_in + h_in) / PAGE_IN[1]),
                                             w_in / PAGE_IN[0], h_in / PAGE_IN[1], facecolor=fill, edgecolor=edge,
                                             lw=0.6, transform=self.cursor.fig.transFigure, zorder=-1))

    def _hline(self, y_in: float, color: str = RULE, lw: float = 0.5) -> None:
        y = 1 - y_in / PAGE_IN[1]
        self.cursor.fig.add_artist(Line2D([MARGIN_IN / PAGE_IN[0], 1 - MARGIN_IN / PAGE_IN[0]], [y, y], color=color,
                                          lw=lw))

    # -- blocks
    def lines(self, lines: list[str], size: float, color: str = INK, bold: bool = False, indent_in: float = 0.0,
              fill: str | None = None, pad_in: float = 0.0) -> None:
        height = len(lines) * size * LINE * PT + 2 * pad_in
        self.ensure(height)
        y = self.cursor.y_in
        if fill:
            self._box(MARGIN_IN + indent_in, y, self.width_in - indent_in, height, fill)
        self._text_at(MARGIN_IN + indent_in + pad_in, y + pad_in, "\n".join(lines), size, color, bold)
        self.cursor.y_in = y + height

    def space(self, inches: float) -> None:
        self.cursor.y_in += inches

    def title_block(self) -> None:
        self.new_page()
        self.lines(wrap(self.model.title, self.width_in, 15, bold=True), 15, bold=True)
        self.space(0.04)
        self.lines([self.model.subtitle], 11, color=MUTED)
        self.space(0.12)
        self.lines(wrap(self.model.disclaimer, self.width_in - 0.3, BODY_PT + 0.5, bold=True), BODY_PT + 0.5,
                   bold=True, fill=DISCLAIMER_FILL, pad_in=0.12)
        self.space(0.12)

    def section(self, section: Section) -> None:
        first = section.blocks[0] if section.blocks else None
        self.ensure(0.45 + self._min_height(first))  # keep the heading with the start of what follows
        self.space(0.1)
        self.lines([section.title], 12, bold=True)
        self._hline(self.cursor.y_in + 0.02)
        self.space(0.1)
        for block in section.blocks:
            _RENDERERS[type(block)](self, block)
            self.space(0.1)

    def _min_height(self, block) -> float:
        """Height of the part of a block that must stay with the heading above it (inches)."""
        if isinstance(block, ImageRow):
            return self._image_row_size(block)[2]
        return 0.5

    def paragraph(self, block: Paragraph) -> None:
        size = SMALL_PT if block.style == "small" else BODY_PT
        fill = {"note": NOTE_FILL, "warning": WARNING_FILL}.get(block.style)
        pad = 0.08 if fill else 0.0
        self.lines(wrap(block.text, self.width_in - 2 * pad, size), size,
                   color=MUTED if block.style == "small" else INK, fill=fill, pad_in=pad)

    def bullets(self, block: BulletList) -> None:
        for item in block.items:
            lines = wrap(item, self.width_in - 0.2, BODY_PT)
            self.ensure(len(lines) * BODY_PT * LINE * PT)  # never a bullet alone at the foot of a page
            self.lines(["•"], BODY_PT)
            self.cursor.y_in -= BODY_PT * LINE * PT
            self.lines(lines, BODY_PT, indent_in=0.18)
            self.space(0.02)

    def table(self, block: Table) -> None:
        widths = np.asarray(block.widths, float)
        widths = widths / widths.sum() * self.width_in
        key_value = all(c == "" for c in block.columns)
        header = None if key_value else self._row_lines(block.columns, widths, SMALL_PT, bold=True)
        if header is not None:
            first = self._row_lines(block.rows[0], widths, SMALL_PT + 0.3, bold=False) if block.rows else header
            self.ensure(self._row_height(header, SMALL_PT) + self._row_height(first, SMALL_PT + 0.3))
            self._table_row(header, widths, SMALL_PT, bold=True, fill=HEADER_FILL, numeric=block.numeric)
        for i, row in enumerate(block.rows):
            size = BODY_PT if key_value else SMALL_PT + 0.3
            cells = self._row_lines(row, widths, size, bold=False)
            status = block.row_status[i] if i < len(block.row_status) else ""
            if header is not None and self._row_height(cells, size) + self.cursor.y_in > self.bottom_in:
                self.new_page()
                self._table_row(header, widths, SMALL_PT, bold=True, fill=HEADER_FILL, numeric=block.numeric)
            self._table_row(cells, widths, size, color=STATUS_INK.get(status, INK), numeric=block.numeric,
                            first_bold=key_value)

    @staticmethod
    def _row_lines(row: tuple[str, ...], widths: np.ndarray, size: float, bold: bool) -> list[list[str]]:
        return [wrap(cell, w - 0.1, size, bold) for cell, w in zip(row, widths)]

    @staticmethod
    def _row_height(cells: list[list[str]], size: float) -> float:
        return max(len(c) for c in cells) * size * LINE * PT + 0.08

    def _table_row(self, cells: list[list[str]], widths: np.ndarray, size: float, color: str = INK,
                   bold: bool = False, fill: str | None = None, numeric: tuple[bool, ...] = (),
                   first_bold: bool = False) -> None:
        height = self._row_height(cells, size)
        self.ensure(height)
        y = self.cursor.y_in
        if fill:
            self._box(MARGIN_IN, y, self.width_in, height, fill)
        x = MARGIN_IN
        for j, (lines, w) in enumerate(zip(cells, widths)):
            right = j < len(numeric) and numeric[j]
            self._text_at(x + (w - 0.05 if right else 0.05), y + 0.04, "\n".join(lines), size,
                          color=color, bold=bold or (first_bold and j == 0), ha="right" if right else "left")
            x += w
        self._hline(y + height)
        self.cursor.y_in = y + height

    def _image_row_size(self, block: ImageRow) -> tuple[float, list[float], float, list[list[str]]]:
        """(image width, image heights, total height with captions, wrapped captions), inches."""
        n, gap = len(block.images), 0.2
        width = (self.width_in - gap * (n - 1)) / n
        heights = [width * rows / cols for rows, cols in (_png_shape(image.png) for image in block.images)]
        scale = min(1.0, (self.bottom_in - MARGIN_IN - 0.6) / max(heights))
        width, heights = width * scale, [h * scale for h in heights]
        captions = [wrap(image.caption, width, SMALL_PT) for image in block.images]
        caption_h = max(len(c) for c in captions) * SMALL_PT * LINE * PT
        return width, heights, max(heights) + 0.05 + caption_h, captions

    def image_row(self, block: ImageRow) -> None:
        width, heights, total, captions = self._image_row_size(block)
        gap, n = 0.2, len(block.images)
        self.ensure(total)
        y = self.cursor.y_in
        x = MARGIN_IN + (self.width_in - (width * n + gap * (n - 1))) / 2
        for image, h, caption in zip(block.images, heights, captions):
            ax = self.cursor.fig.add_axes((x / PAGE_IN[0], 1 - (y + h) / PAGE_IN[1], width / PAGE_IN[0],
                                           h / PAGE_IN[1]))
            ax.imshow(imread(io.BytesIO(image.png), format="png"), interpolation="none", aspect="auto")
            ax.set_axis_off()
            self._text_at(x, y + max(heights) + 0.05, "\n".join(caption), SMALL_PT, color=MUTED)
            x += width + gap
        self.cursor.y_in = y + total


def _png_shape(png: bytes) -> tuple[int, int]:
    """(rows, cols) from a PNG's IHDR chunk."""
    return int.from_bytes(png[20:24], "big"), int.from_bytes(png[16:20], "big")


_RENDERERS = {Paragraph: _PdfLayout.paragraph, BulletList: _PdfLayout.bullets, Table: _PdfLayout.table,
              ImageRow: _PdfLayout.image_row}


def pdf_bytes(model: ReportModel) -> bytes:
    """The report as PDF bytes; the same model gives the same bytes."""
    buffer = io.BytesIO()
    metadata = {"Title": f"{model.title}: {model.patient_id}", "Creator": f"fcr_clinic {__version__}",
                "Producer": f"fcr_clinic {__version__}", "CreationDate": None, "ModDate": None}
    with PdfPages(buffer, metadata=metadata) as pdf:
        layout = _PdfLayout(pdf, model)
        layout.title_block()
        for section in model.sections:
            layout.section(section)
        layout.close()
    return buffer.getvalue()


def write_pdf(model: ReportModel, path: str | Path) -> Path:
    """Write the report as PDF (A4), atomically and deterministically.

    Parameters
    ----------
    model : the report model
    path : destination file

    Returns
    -------
    Path of the written file.
    """
    return write_bytes(path, pdf_bytes(model))
