"""The figures of a document drawn and rendered once each, in parallel: SVG for the HTML, a raster for the PDF.

Drawing and rendering the figures is most of a report's time (a Bode plot took about half a second in each
format with matplotlib's constrained layout; with fixed margins a fifth of a second).  The document is built
first, its figures as functions that draw them; then forked processes (:func:`pipeline.parallel.fork_results`),
which inherit them, draw each figure and render it in both formats, and the HTML and PDF renderers take
the results from :attr:`FigureBlock.rendered`.
"""

from __future__ import annotations

import io
import zlib
from dataclasses import dataclass
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pipeline.parallel import fork_results
from pipeline.report.document import Document, FigureBlock

#: Resolution of the figures' images in the PDF [dots per inch].
RASTER_DPI = 110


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


@dataclass(frozen=True)
class Raster:
    """A figure drawn by Agg at :data:`RASTER_DPI`: ``pixels`` (width, height) of 8-bit RGB, zlib-compressed.

    That is a PDF image stream as it is (``/FlateDecode``, ``/DeviceRGB``), so the PDF places it without
    decoding or compressing it again, and the compression runs in the worker that drew the figure.
    """

    pixels: tuple[int, int]
    flate: bytes

    def rgb(self) -> np.ndarray:
        """The pixels as an array (rows, columns, 3) of uint8."""
        w, h = self.pixels
        return np.frombuffer(zlib.decompress(self.flate), dtype=np.uint8).reshape(h, w, 3)


def render_raster(fig: Any) -> Raster:
    """The figure drawn by Agg at :data:`RASTER_DPI` on its own (opaque) background, as a :class:`Raster`."""
    dpi = fig.dpi
    try:
        fig.dpi = RASTER_DPI
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
    finally:
        fig.dpi = dpi
    h, w = rgba.shape[:2]
    return Raster((w, h), zlib.compress(np.ascontiguousarray(rgba[..., :3]).tobytes(), 3))


def _freeze_layout(fig: Any) -> None:
    """Run the figure's layout engine once and keep its result (each format would run it again)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        fig.set_layout_engine("none")


def _render(block: FigureBlock) -> dict[str, Any]:
    """Draw the block's figure (where it is a function) and render it: SVG, raster and its size [in]."""
    fig = block.figure
    _freeze_layout(fig)
    return {"svg": render_svg(fig), "raster": render_raster(fig), "size": tuple(map(float, fig.get_size_inches()))}


def prerender(doc: Document, workers: int | None = None) -> None:
    """Draw and render every figure of ``doc`` not yet rendered, into its ``rendered`` (in parallel)."""
    blocks = [b for b in doc.figures() if not b.rendered]
    for block, rendered in zip(blocks, fork_results(lambda i: _render(blocks[i]), len(blocks), workers), strict=True):
        block.rendered.update(rendered)
