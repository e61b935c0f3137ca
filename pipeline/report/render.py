"""The figures of a document rendered once each, in parallel: SVG for the HTML and PNG for the PDF.

Rendering is most of a report's time (a Bode plot takes about half a second in each format).  The document
is built first; then a pool of forked processes, which inherit the figures, renders each one in both
formats, and the HTML and PDF renderers take the results from :attr:`FigureBlock.rendered`.  Where the
platform cannot fork, or the process may not have children (a daemonic worker), the figures are rendered
in this process, as before.
"""

from __future__ import annotations

import io
import multiprocessing
import os
from typing import Any

from pipeline.report.document import Document, FigureBlock

#: Resolution of the figures' PNG images in the PDF [dots per inch].
PNG_DPI = 110
_FIGURES: list[FigureBlock] = []


def render_svg(fig: Any) -> str:
    """The figure as an inline SVG element (no XML declaration, no DOCTYPE, no date)."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    return text[text.index("<svg"):]


def render_png(fig: Any) -> bytes:
    """The figure as PNG bytes at :data:`PNG_DPI`."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=PNG_DPI)
    return buf.getvalue()


def _freeze_layout(fig: Any) -> None:
    """Run the figure's layout engine once and keep its result (each format would run it again)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine("none")


def _both(i: int) -> tuple[int, str, bytes]:
    fig = _FIGURES[i].figure
    _freeze_layout(fig)
    return i, render_svg(fig), render_png(fig)


def prerender(doc: Document, workers: int | None = None) -> int:
    """Render every figure of ``doc`` in both formats into its ``rendered``; returns the processes used."""
    global _FIGURES
    blocks = [b for b in doc.figures() if not b.rendered]
    n = min(len(blocks), workers if workers is not None else min(4, os.cpu_count() or 1))
    if n > 1 and "fork" in multiprocessing.get_all_start_methods() and not multiprocessing.current_process().daemon:
        _FIGURES = blocks
        try:
            with multiprocessing.get_context("fork").Pool(n) as pool:
                for i, svg, png in pool.imap_unordered(_both, range(len(blocks))):
                    blocks[i].rendered.update(svg=svg, png=png)
            return n
        except (OSError, AssertionError):
            pass                                  # no children here: render in this process
        finally:
            _FIGURES = []
    for b in blocks:
        _freeze_layout(b.figure)
        b.rendered.update(svg=render_svg(b.figure), png=render_png(b.figure))
    return 1
