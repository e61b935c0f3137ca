"""The report as a PDF laid out with reportlab's platypus.

A4 portrait throughout, tables that wrap and repeat their header across pages, figures scaled to the text
width with their captions, headings kept with what follows, failing rows highlighted as in the HTML.

Figures are drawn by matplotlib's Agg renderer (:func:`pipeline.report.render.render_raster`) and placed as
images, their compressed pixels written as they are (the HTML keeps them as vector SVG).
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.pdfbase import pdfdoc
from reportlab.platypus import (
    CondPageBreak,
    Flowable,
    KeepTogether,
    LongTable,
    SimpleDocTemplate,
    Spacer,
    TableStyle,
)
from reportlab.platypus import Paragraph as RLParagraph

from pipeline.formatting import format_value
from pipeline.report.document import Document, FigureBlock, Findings, Paragraph, Table
from pipeline.report.render import Raster, render_raster

_MARGIN = 16 * mm
_WIDTH = A4[0] - 2 * _MARGIN
_STYLES = getSampleStyleSheet()
_BODY = ParagraphStyle("body", parent=_STYLES["BodyText"], fontSize=9, leading=11.5, spaceAfter=4)
_H1 = ParagraphStyle("h1", parent=_STYLES["Title"], fontSize=17, leading=21, alignment=0, spaceAfter=2)
_SUB = ParagraphStyle("sub", parent=_BODY, textColor=colors.HexColor("#586069"), spaceAfter=10)
_H2 = ParagraphStyle("h2", parent=_STYLES["Heading2"], fontSize=13, leading=16, spaceBefore=10, spaceAfter=5,
                     keepWithNext=1)
_CAPTION = ParagraphStyle("caption", parent=_BODY, fontSize=8.5, leading=10.5, fontName="Helvetica-Bold",
                          spaceBefore=4, spaceAfter=3, keepWithNext=1)
_FIGCAPTION = ParagraphStyle("figcaption", parent=_BODY, fontSize=8, leading=10,
                             textColor=colors.HexColor("#586069"), spaceAfter=8)
_SEVERITY = {"warning": "#9a6700", "failed": "#cf222e", "error": "#cf222e"}
_FAIL = colors.HexColor("#ffebe9")
_HEAD = colors.HexColor("#f6f8fa")
_GRID = colors.HexColor("#d0d7de")


def _text(s: str) -> str:
    """Plain text as platypus markup (escaped)."""
    return html.escape(s, quote=False)


def _cell_style(size: float, *, bold: bool = False, right: bool = False) -> ParagraphStyle:
    return ParagraphStyle(f"cell{size}{bold}{right}", parent=_BODY, fontSize=size, leading=size * 1.22,
                          spaceAfter=0, fontName="Helvetica-Bold" if bold else "Helvetica",
                          alignment=2 if right else 0, splitLongWords=1)


def _table(t: Table) -> list[Flowable]:
    """A table whose cells wrap, whose header repeats on every page, and whose failing rows are highlighted."""
    ncol = max(1, len(t.columns))
    size = 7.5 if ncol <= 8 else (6.5 if ncol <= 12 else 5.5)
    head = _cell_style(size, bold=True)
    body, num = _cell_style(size), _cell_style(size, right=True)
    data: list[list[Any]] = [[RLParagraph(_text(h), head) for h in t.heads()]]
    style: list[tuple[Any, ...]] = [("GRID", (0, 0), (-1, -1), 0.4, _GRID), ("BACKGROUND", (0, 0), (-1, 0), _HEAD),
                                    ("VALIGN", (0, 0), (-1, -1), "TOP"),
                                    ("LEFTPADDING", (0, 0), (-1, -1), 2.5), ("RIGHTPADDING", (0, 0), (-1, -1), 2.5),
                                    ("TOPPADDING", (0, 0), (-1, -1), 1.5), ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5)]
    for i, r in enumerate(t.rows, start=1):
        row = []
        for c in t.columns:
            v = r.get(c)
            is_num = isinstance(v, int | float) and not isinstance(v, bool)
            row.append(RLParagraph(_text(format_value(v, t.digits)), num if is_num else body))
        data.append(row)
        if r.get("passed") is False:
            style.append(("BACKGROUND", (0, i), (-1, i), _FAIL))
    # column widths: each column's longest value and the longest word of its heading (so that numbers and
    # words do not break), two characters of padding, within bounds; scaled to the text width
    longest = [max([len(w) for w in str(h).split()] + [len(format_value(r.get(c), t.digits)) for r in t.rows])
               for c, h in zip(t.columns, t.heads(), strict=True)]
    weights = [min(max(n, 3), 40) + 2 for n in longest]
    widths = [_WIDTH * w / sum(weights) for w in weights]
    out: list[Flowable] = []
    if t.caption:
        out.append(RLParagraph(_text(t.caption), _CAPTION))
    table = LongTable(data, colWidths=widths, repeatRows=1, hAlign="LEFT")
    table.setStyle(TableStyle(style))
    out.append(table)
    out.append(Spacer(1, 6))
    return out


class _RasterImage(Flowable):
    """A :class:`Raster` placed at ``width`` x ``height`` [pt], its Flate stream written without re-encoding.

    reportlab's own image flowable decodes an image, hashes its pixels and compresses them again in this
    process; this registers the stream as an image XObject the way ``Canvas.drawImage`` does.
    """

    def __init__(self, raster: Raster, width: float, height: float) -> None:
        super().__init__()
        self.raster, self.width, self.height, self.hAlign = raster, width, height, "CENTER"

    def wrap(self, avail_width: float, avail_height: float) -> tuple[float, float]:
        return self.width, self.height

    def draw(self) -> None:
        canv = self.canv
        name = f"benchcal_raster_{id(self.raster):x}"    # one per raster (the same raster drawn twice: once)
        reg = canv._doc.getXObjectName(name)
        if canv._doc.idToObject.get(reg) is None:
            obj = pdfdoc.PDFImageXObject(name)
            obj.width, obj.height = self.raster.pixels
            obj.bitsPerComponent, obj.colorSpace, obj.mask = 8, "DeviceRGB", None
            obj._filters, obj.streamContent = ("FlateDecode",), self.raster.flate
            canv._setXObjects(obj)
            canv._doc.Reference(obj, reg)
            canv._doc.addForm(name, obj)
        canv.saveState()
        canv.scale(self.width, self.height)
        canv._code.append(f"/{reg} Do")
        canv.restoreState()
        canv._formsinuse.append(name)              # the page's resources list the image


def _figure(b: FigureBlock, number: int) -> Flowable:
    raster = b.rendered["raster"] if "raster" in b.rendered else render_raster(b.figure)
    w_in, h_in = b.size_inches()
    width = min(_WIDTH, w_in * 72.0)
    height = width * h_in / w_in
    limit = A4[1] - 2 * _MARGIN - 60           # leave room for the caption on the page
    if height > limit:
        width, height = width * limit / height, limit
    img = _RasterImage(raster, width, height)
    return KeepTogether([img, RLParagraph(_text(f"Figure {number}: {b.caption}"), _FIGCAPTION)])


def _footer(canvas: Any, doc: Any) -> None:
    canvas.saveState()
    canvas.setFont("Helvetica", 7.5)
    canvas.setFillColor(colors.HexColor("#586069"))
    canvas.drawString(_MARGIN, 9 * mm, doc.title)
    canvas.drawRightString(A4[0] - _MARGIN, 9 * mm, f"page {doc.page}")
    canvas.restoreState()


def render_pdf(doc: Document, path: Path) -> int:
    """Write the document as an A4 PDF at ``path``; returns the number of pages."""
    story: list[Flowable] = [RLParagraph(_text(doc.title), _H1), RLParagraph(_text(doc.subtitle), _SUB)]
    fig_no = 0
    for s in doc.sections:
        story.append(CondPageBreak(60 * mm))     # a section starts on a new page unless 60 mm are left
        story.append(RLParagraph(_text(s.title), _H2))
        for b in s.blocks:
            if isinstance(b, Paragraph):
                story.append(RLParagraph(_text(b.text), _BODY))
            elif isinstance(b, Table):
                story += _table(b)
            elif isinstance(b, Findings):
                for sev, tid, msg in b.items:
                    color = _SEVERITY.get(sev, "#57606a")
                    story.append(RLParagraph(f'<font color="{color}"><b>{_text(sev)}</b></font> <b>{_text(tid)}</b>: '
                                             f"{_text(msg)}", _BODY))
            elif isinstance(b, FigureBlock):
                fig_no += 1
                story.append(_figure(b, fig_no))
    pdf = SimpleDocTemplate(str(path), pagesize=A4, leftMargin=_MARGIN, rightMargin=_MARGIN, topMargin=_MARGIN,
                            bottomMargin=_MARGIN + 4 * mm, title=doc.title, author="benchcal", creator="benchcal")
    # streams as binary Flate: reportlab's default ASCII85 text encoding of them, in pure Python, is slow and
    # makes the file a quarter larger
    a85, rl_config.useA85 = rl_config.useA85, 0
    try:
        pdf.build(story, onFirstPage=_footer, onLaterPages=_footer)
    finally:
        rl_config.useA85 = a85
    return int(pdf.page)
