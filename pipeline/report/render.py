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

from pipeline.parallel import EarlyPool, fork_results
from pipeline.report.document import Document, FigureBlock


def render_svg(fig: Any) -> str:
    """The figure as an inline SVG element (no XML declaration, no DOCTYPE, no date).

    Text stays text (``<text>`` elements, not glyph outlines): selectable and searchable in the page, a
    third smaller, and faster to write.
    """
    import matplotlib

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
    return _rendered(block.figure)


def _rendered(fig: Any) -> dict[str, Any]:
    _freeze_layout(fig)
    return {"svg": render_svg(fig), "size": tuple(map(float, fig.get_size_inches()))}


def render_source(source: Any) -> dict[str, Any]:
    """A figure's source (a :class:`~pipeline.report.document.Drawing` or a figure) drawn and rendered."""
    return _rendered(source() if callable(source) else source)


def warm_up() -> None:
    """What a figure worker does before its first figure: import matplotlib and the figures, and draw one.

    A forked worker that does this while the parent loads the results (:class:`pipeline.parallel.EarlyPool`)
    starts its first figure with matplotlib's fonts loaded and its caches filled.
    """
    from pipeline.report import figures

    fig, ax = figures._subplots(figsize=(3.0, 2.0))
    ax.semilogx([1.0, 10.0], [0.0, 1.0], label="warm-up")
    ax.set(title="t", xlabel="f [Hz]", ylabel="y [-]")
    ax.grid(True, which="both")
    ax.legend(fontsize=8)
    render_svg(figures._finish(fig))


def prerender(doc: Document, workers: int | None = None, pool: EarlyPool | None = None) -> None:
    """Draw and render every figure of ``doc`` not yet rendered, into its ``rendered`` (in parallel).

    With ``pool`` (workers started before the document was built, :func:`warm_up` done), each figure's
    source is sent to them pickled; otherwise workers are forked now and inherit the figures' sources.
    """
    blocks = [b for b in doc.figures() if not b.rendered]
    if pool is not None:
        for i, ok, rendered in pool.imap(render_source, [b.source for b in blocks]):
            if not ok:
                raise rendered
            blocks[i].rendered.update(rendered)
        return
    for block, rendered in zip(blocks, fork_results(lambda i: _render(blocks[i]), len(blocks), workers), strict=True):
        block.rendered.update(rendered)
