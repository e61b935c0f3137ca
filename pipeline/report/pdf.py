"""The report as a PDF drawn with matplotlib.

The report as a PDF drawn with matplotlib: text pages (A4) for paragraphs, tables and findings, and a page per figure,
in the order of the document.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from pipeline.report.document import (
    Document,
    FigureBlock,
    Findings,
    Paragraph,
    Table,
    format_value,
)

_PAGE = (8.27, 11.69)           # A4 portrait [in]
_MARGIN = 0.6                   # [in]
_WIDTH_IN = _PAGE[0] - 2 * _MARGIN


class _TextPages:
    """Lays out lines of text top to bottom on A4 pages."""

    def __init__(self, pdf: PdfPages) -> None:
        self.pdf = pdf
        self.fig: Any = None
        self.y = 0.0
        self.pages = 0

    def _new(self) -> None:
        self.flush()
        self.fig = Figure(figsize=_PAGE)
        self.y = _PAGE[1] - _MARGIN

    def flush(self) -> None:
        if self.fig is not None:
            self.pdf.savefig(self.fig)
            self.fig = None
            self.pages += 1

    def line(self, text: str, *, size: float = 9.0, weight: str = "normal", family: str = "sans-serif",
             color: str = "black", gap: float = 1.35) -> None:
        h = size * gap / 72.0
        if self.fig is None or self.y - h < _MARGIN:
            self._new()
        self.y -= h
        self.fig.text(_MARGIN / _PAGE[0], self.y / _PAGE[1], text, fontsize=size, fontweight=weight,
                      family=family, color=color, va="baseline", parse_math=False)   # a "$" is text

    def space(self, inches: float) -> None:
        self.y -= inches


def _wrap(text: str, size: float) -> list[str]:
    chars = int(_WIDTH_IN * 72.0 / (0.58 * size))
    return textwrap.wrap(text, chars) or [""]


_CELL = 40                      # longest cell text in a PDF table [characters]; longer is cut with an ellipsis


def _cut(text: str) -> str:
    return text if len(text) <= _CELL else text[: _CELL - 1] + "…"


def _table_lines(t: Table) -> list[str]:
    cells = [[_cut(format_value(r.get(c), t.digits)) for c in t.columns] for r in t.rows]
    heads = t.heads()
    widths = [max([len(h)] + [len(row[i]) for row in cells]) for i, h in enumerate(heads)]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return [fmt.format(*heads), "  ".join("-" * w for w in widths), *(fmt.format(*row) for row in cells)]


def render_pdf(doc: Document, path: Path) -> int:
    """Write the document as a PDF at ``path``; returns the number of pages.

    Render the HTML first: each figure gets its caption drawn under its axes here.  Table cells longer than 40
    characters are cut (the HTML has them whole).
    """
    fig_no = 0
    with PdfPages(path, metadata={"Title": doc.title, "Creator": "benchcal"}) as pdf:
        tp = _TextPages(pdf)
        tp.line(doc.title, size=18, weight="bold")
        for ln in _wrap(doc.subtitle, 10):
            tp.line(ln, size=10, color="0.35")
        for s in doc.sections:
            if tp.fig is not None and tp.y < _MARGIN + 1.5:
                tp.flush()                   # no section title alone at the foot of a page
            tp.space(0.15)
            tp.line(s.title, size=14, weight="bold", gap=1.6)
            for b in s.blocks:
                if isinstance(b, Paragraph):
                    for ln in _wrap(b.text, 9):
                        tp.line(ln)
                    tp.space(0.06)
                elif isinstance(b, Table):
                    lines = _table_lines(b)
                    size = min(7.5, _WIDTH_IN * 72.0 / (0.61 * max(len(x) for x in lines)))
                    for ln in _wrap(b.caption, 9) if b.caption else []:
                        tp.line(ln, size=9, weight="bold")
                    for ln in lines:
                        tp.line(ln, size=size, family="monospace", gap=1.3)
                    tp.space(0.1)
                elif isinstance(b, Findings):
                    for sev, tid, msg in b.items:
                        for k, ln in enumerate(_wrap(f"{sev}  {tid}: {msg}", 8.5)):
                            tp.line(("   " if k else "") + ln, size=8.5,
                                    color={"warning": "#9a6700", "failed": "#cf222e"}.get(sev, "black"))
                    tp.space(0.06)
                elif isinstance(b, FigureBlock):
                    fig_no += 1
                    tp.flush()
                    # the caption under the axes (constrained layout makes room for a supxlabel)
                    b.figure.supxlabel("\n".join(textwrap.wrap(f"Figure {fig_no}: {b.caption}", 120)),
                                       fontsize=8, color="0.3", parse_math=False)
                    pdf.savefig(b.figure)
                    tp.pages += 1
        tp.flush()
        return tp.pages
