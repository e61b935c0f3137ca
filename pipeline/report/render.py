"""The figures of a document drawn and rendered once each, in parallel: one SVG for the HTML and the PDF.

Drawing and rendering the figures is most of a report's time (a Bode plot took about half a second in each
format with matplotlib's constrained layout; with fixed margins a fifth of a second).  The document is built
first, its figures as functions that draw them; then forked processes (:func:`pipeline.parallel.fork_results`),
which inherit them, draw each figure and render it, and the HTML and PDF renderers take the result from
:attr:`FigureBlock.rendered` (the PDF places the same SVG, as vector graphics).
"""

from __future__ import annotations

import io
from typing import Any

import matplotlib

from pipeline.parallel import fork_results
from pipeline.report.document import Document, FigureBlock


def render_svg(fig: Any) -> str:
    """The figure as an inline SVG element (no XML declaration, no DOCTYPE, no date).

    Text stays text (``<text>`` elements, not glyph outlines): selectable and searchable in the page, a
    third smaller, and faster to write.
    """
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _freeze_layout(fig: Any) -> None:
    """Run the figure's layout engine once and keep its result (each format would run it again)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine("none")


def _render(block: FigureBlock) -> dict[str, Any]:
    """Draw the block's figure (where it is a function) and render it: its SVG and its size [in]."""
    fig = block.figure
    _freeze_layout(fig)
    return {"svg": render_svg(fig), "size": tuple(map(float, fig.get_size_inches()))}


def prerender(doc: Document, workers: int | None = None) -> None:
    """Draw and render every figure of ``doc`` not yet rendered, into its ``rendered`` (in parallel)."""
    blocks = [b for b in doc.figures() if not b.rendered]
    for block, rendered in zip(blocks, fork_results(lambda i: _render(blocks[i]), len(blocks), workers), strict=True):
        block.rendered.update(rendered)
