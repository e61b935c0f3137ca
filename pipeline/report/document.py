"""The report as a document model: sections of paragraphs, tables, findings and figures.

One model, two renderers (:mod:`pipeline.report.html`, :mod:`pipeline.report.pdf`), so that the HTML and
the PDF have the same content.  Every string is plain text; the renderers escape it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of plain text."""

    text: str


@dataclass(frozen=True)
class Link:
    """A table cell that links to another page (``href`` relative to the page; None: plain text)."""

    text: str
    href: str | None = None

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Table:
    """A table: column keys, their headings, and rows of values.

    A table: column keys, their headings, and rows of values (numbers are formatted by the renderer, which keeps the
    full value for machines).
    """

    columns: list[str]
    rows: list[dict[str, Any]]
    headings: list[str] | None = None
    caption: str = ""
    digits: int = 4
    #: sortable by a click on a heading and filtered by a text box (the HTML page's own script)
    interactive: bool = False
    #: per row, the columns whose value fails (marked cell by cell instead of the row being highlighted)
    failing: list[frozenset[str]] | None = None
    #: in the PDF, placed in the appendix, its section referring to it (the HTML keeps it in place)
    appendix: bool = False

    def heads(self) -> list[str]:
        """The column headings."""
        return self.headings or self.columns


@dataclass(frozen=True)
class Findings:
    """A list of findings: (severity, test id, message)."""

    items: list[tuple[str, str, str]]


@dataclass(frozen=True)
class Drawing:
    """A figure not drawn yet: the name of its function in :mod:`pipeline.report.figures` and its arguments.

    Called, it draws the figure.  It names the function instead of holding it, so that the document can be
    built without importing matplotlib, and it pickles (its data by value), so that it can be drawn in a
    worker process started before the document was built (:func:`pipeline.report.render.prerender`).
    """

    function: str
    args: tuple[Any, ...] = ()
    kwargs: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, function: str, *args: Any, **kwargs: Any) -> Drawing:
        """``function(*args, **kwargs)`` of :mod:`pipeline.report.figures`, to be drawn when called."""
        return cls(function, args, kwargs)

    def __call__(self) -> Figure:
        """The figure, drawn now."""
        figures = importlib.import_module("pipeline.report.figures")
        return getattr(figures, self.function)(*self.args, **self.kwargs)


@dataclass(frozen=True, eq=False)
class FigureBlock:
    """A matplotlib figure with its caption.

    ``source`` is the figure, or a function of no arguments that draws it: then the figure is made where it is
    first needed, which with :func:`pipeline.report.render.prerender` is in the worker process that renders it,
    so that the figures are drawn in parallel as well as rendered.  ``rendered`` holds its SVG and its size [in]
    once rendered.
    """

    source: Figure | Callable[[], Figure]
    caption: str
    rendered: dict[str, Any] = field(default_factory=dict)
    #: in the PDF, placed in the appendix, its section referring to it (the HTML keeps it in place)
    appendix: bool = False
    _made: list[Figure] = field(default_factory=list, repr=False)

    @property
    def figure(self) -> Figure:
        """The figure (drawn on first use when ``source`` is a function)."""
        if not self._made:
            self._made.append(self.source() if callable(self.source) else self.source)
        return self._made[0]

    def size_inches(self) -> tuple[float, float]:
        """The figure's width and height [in], from its rendering when it has one (without drawing it here)."""
        if "size" in self.rendered:
            w, h = self.rendered["size"]
        else:
            w, h = self.figure.get_size_inches()
        return float(w), float(h)


Block = Paragraph | Table | Findings | FigureBlock


@dataclass
class Section:
    """A titled section; ``key`` is its HTML id."""

    key: str
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, block: Block) -> Section:
        """Append a block; returns the section."""
        self.blocks.append(block)
        return self


@dataclass
class Document:
    """The whole report."""

    title: str
    subtitle: str
    sections: list[Section] = field(default_factory=list)
    #: the identification block of the PDF's first page: (what, value), such as ("customer", "ACME")
    identification: list[tuple[str, str]] = field(default_factory=list)

    def figures(self) -> list[FigureBlock]:
        """Every figure, in order."""
        return [b for s in self.sections for b in s.blocks if isinstance(b, FigureBlock)]
