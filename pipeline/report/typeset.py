"""The report as a PDF typeset by Typst: the same document the HTML renders, laid out for print.

Why Typst: its compiler comes as one wheel (``typst`` on PyPI) with its PDF writer, its SVG reader and its
fonts inside, so a user's machine needs no system library (WeasyPrint needs Pango and its stack); it sets
the demo's 28 pages, 27 vector figures among them, in about 0.7 s (most of it reading their SVG); and it does
what a customer document needs without hand-written layout: a table of contents with page numbers, "page N
of M", headings kept with what follows, tables that break between rows and repeat their header, landscape
pages for wide tables, fonts embedded (subsets), figures as vectors (the SVG the HTML shows, not a raster).

Every string of the document enters the Typst source as a string literal (``#"..."``), never as markup,
so no character of a log, a manifest or a note can break or inject into the page.  Numbers are set in
boxes that do not break; symbols such as theta6' and G6_RST are typeset (θ̇₆, G₆,RST).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from pipeline.formatting import format_value
from pipeline.report.document import Document, FigureBlock, Findings, Link, Paragraph, Section, Table
from pipeline.report.render import render_svg

#: Body and table text sizes [pt]; nothing in the PDF is set smaller than the table text.
BODY_PT, TABLE_PT, CAPTION_PT = 9.5, 8.0, 8.5
#: The text width of an A4 portrait and landscape page at the margins below [pt] (for a table's fit).
_MARGIN_MM = 16.0
_PORTRAIT_PT = (210.0 - 2 * _MARGIN_MM) / 25.4 * 72.0
_LANDSCAPE_PT = (297.0 - 2 * _MARGIN_MM) / 25.4 * 72.0
#: How a landscape page opens in the source (a section that starts with one puts its heading on it).
_LANDSCAPE = "#page(flipped: true)[\n"
#: The advance of each printable ASCII character (" " to "~") of DejaVu Sans and DejaVu Sans Bold [em], read
#: from the fonts matplotlib ships (``tests/test_report.py`` holds them to the files); a table's columns are
#: sized from them.  Any other character counts as :data:`_OTHER_EM`.
_ADVANCE_EM = {
    False: (
        0.318, 0.401, 0.46, 0.838, 0.636, 0.95, 0.78, 0.275, 0.39, 0.39, 0.5, 0.838, 0.318, 0.361, 0.318, 0.337,
        0.636, 0.636, 0.636, 0.636, 0.636, 0.636, 0.636, 0.636, 0.636, 0.636, 0.337, 0.337, 0.838, 0.838, 0.838,
        0.531, 1, 0.684, 0.686, 0.698, 0.77, 0.632, 0.575, 0.775, 0.752, 0.295, 0.295, 0.656, 0.557, 0.863, 0.748,
        0.787, 0.603, 0.787, 0.695, 0.635, 0.611, 0.732, 0.684, 0.989, 0.685, 0.611, 0.685, 0.39, 0.337, 0.39,
        0.838, 0.5, 0.5, 0.613, 0.635, 0.55, 0.635, 0.615, 0.352, 0.635, 0.634, 0.278, 0.278, 0.579, 0.278, 0.974,
        0.634, 0.612, 0.635, 0.635, 0.411, 0.521, 0.392, 0.634, 0.592, 0.818, 0.592, 0.592, 0.525, 0.636, 0.337,
        0.636, 0.838,
    ),
    True: (
        0.348, 0.456, 0.521, 0.838, 0.696, 1.002, 0.872, 0.306, 0.457, 0.457, 0.523, 0.838, 0.38, 0.415, 0.38,
        0.365, 0.696, 0.696, 0.696, 0.696, 0.696, 0.696, 0.696, 0.696, 0.696, 0.696, 0.4, 0.4, 0.838, 0.838, 0.838,
        0.58, 1, 0.774, 0.762, 0.734, 0.83, 0.683, 0.683, 0.821, 0.837, 0.372, 0.372, 0.775, 0.637, 0.995, 0.837,
        0.85, 0.733, 0.85, 0.77, 0.72, 0.682, 0.812, 0.774, 1.103, 0.771, 0.724, 0.725, 0.457, 0.365, 0.457, 0.838,
        0.5, 0.5, 0.675, 0.716, 0.593, 0.716, 0.678, 0.435, 0.716, 0.712, 0.343, 0.343, 0.665, 0.343, 1.042, 0.712,
        0.687, 0.716, 0.716, 0.493, 0.595, 0.478, 0.712, 0.652, 0.924, 0.645, 0.652, 0.582, 0.712, 0.365, 0.712,
        0.838,
    ),
}
_OTHER_EM = 0.7
_SUB = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def _string(text: str) -> str:
    """A Typst string literal holding ``text`` exactly."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'


def typeset_symbols(text: str) -> str:
    """The model's ASCII names as they are printed: ``theta6'`` -> θ̇₆, ``G6_RST`` -> G₆,RST, ``w6`` kept.

    Parameters
    ----------
    text : str
        Plain text.

    Returns
    -------
    str
    """
    text = re.sub(r"theta(\d)'", lambda m: "θ̇" + m.group(1).translate(_SUB), text)
    text = re.sub(r"\btheta(\d)\b", lambda m: "θ" + m.group(1).translate(_SUB), text)
    text = re.sub(r"\bG(\d)_(RST|DR)(?![A-Za-z])", lambda m: f"G{m.group(1).translate(_SUB)},{m.group(2)}", text)
    return re.sub(r"(G[₀-₉],(?:RST|DR))_(peak|bandwidth_hz|band_width_hz)",
                  lambda m: f"{m.group(1)} {m.group(2).removesuffix('_hz').replace('_', ' ')}", text)


#: theta with a dot (a speed) as Typst math: the accent is set over the letter, and the text a reader copies
#: from the PDF is the letter and its accent once (a combining character in a string is copied twice).
_THETA = re.compile(r"θ(̇?)([₀-₉])")


def _text(text: str, *, breakable: bool = False) -> str:
    """Plain text as Typst content: string literals, its symbols typeset (θ̇₆ as math).

    ``breakable``: with the break points of a table cell (:func:`_breakable`).
    """
    out, at = [], 0
    typeset = typeset_symbols(text)
    if breakable:
        typeset = _breakable(typeset)
    for m in _THETA.finditer(typeset):
        out.append("#" + _string(typeset[at:m.start()]))
        # the subscript as a subscript digit of the text font: a math subscript would be set at 70 % of the size
        out.append(("$dot(theta)$" if m.group(1) else "$theta$") + "#" + _string(m.group(2)))
        at = m.end()
    out.append("#" + _string(typeset[at:]))
    return "".join(out)


def _cell(v: Any, digits: int) -> str:
    """A table cell as Typst code: a number in an unbreakable box, aligned right; text as a string."""
    shown = format_value(v, digits)
    if isinstance(v, int | float) and not isinstance(v, bool):
        return f"table.cell(align: right, box({_string(shown)}))"
    if isinstance(v, Link):
        return f"[{_text(v.text)}]"
    return f"[{_text(shown, breakable=True)}]"


#: The longest run of characters a cell keeps unbroken (a SHA-256 is given break points every so many).
_LONGEST_WORD = 24


def _breakable(text: str) -> str:
    """``text`` with break points for a narrow column.

    After each underscore of an identifier, and every :data:`_LONGEST_WORD` characters of a longer word (a
    hash, a path).
    """
    text = text.replace("_", "_\u200b")
    return re.sub(rf"\S{{{_LONGEST_WORD + 1},}}",
                  lambda m: "\u200b".join(m.group(0)[i:i + _LONGEST_WORD]
                                           for i in range(0, len(m.group(0)), _LONGEST_WORD)), text)


#: A cell's padding, both sides [pt] (the tables' ``inset``), and a margin for what the advances leave out
#: (kerning, the symbols' accents).
_PAD_PT = 6.0 + 1.0


def _width_em(text: str, bold: bool = False) -> float:
    """The width of ``text`` set in DejaVu Sans (``bold``: Bold) [em] (:data:`_ADVANCE_EM`)."""
    table = _ADVANCE_EM[bold]
    return sum(table[o - 32] if 32 <= (o := ord(ch)) < 127 else _OTHER_EM for ch in text)


def _column_pt(t: Table, c: str, h: str) -> tuple[float, float]:
    """A column's narrowest and natural widths [pt]: its longest unbreakable word, and its widest line unwrapped.

    The narrowest: its widest number (kept whole) or longest word (text wraps between words and after an
    underscore), or the longest word of its heading (set in bold), plus the padding.  The natural: its widest
    cell or heading on one line.
    """
    head = typeset_symbols(str(h))
    words = [_width_em(w, bold=True) for w in re.split(r"[\s_]+", head)]
    lines = [_width_em(head, bold=True)]
    for r in t.rows:
        v = r.get(c)
        shown = typeset_symbols(format_value(v, t.digits))
        number = isinstance(v, int | float) and not isinstance(v, bool)
        words += [_width_em(shown)] if number else [_width_em(w[:_LONGEST_WORD]) for w in re.split(r"[\s_]+", shown)]
        lines.append(_width_em(shown))
    return max(words) * TABLE_PT + _PAD_PT, max(lines) * TABLE_PT + _PAD_PT


def _min_width_pt(t: Table) -> float:
    """The narrowest the table can be set with no number and no word broken [pt] (:func:`_column_pt`)."""
    return sum(_column_pt(t, c, h)[0] for c, h in zip(t.columns, t.heads(), strict=True))


def _column_widths(t: Table, columns: list[str], heads: list[str], page_pt: float) -> str:
    """The Typst ``columns`` of a table on a page ``page_pt`` wide, no column narrower than its longest word.

    Each at its natural width where all fit, else each at least its narrowest, the rest of the page shared by
    what each would take beyond it.

    Left to Typst, columns too wide together are shrunk alike, below their longest word: a heading such as
    "recommended" then ran into the next column.
    """
    sizes = [_column_pt(t, c, h) for c, h in zip(columns, heads, strict=True)]
    if sum(nat for _lo, nat in sizes) <= page_pt:
        return str(len(columns))
    spare = max(page_pt - sum(lo for lo, _nat in sizes), 0.0)
    want = [nat - lo for lo, nat in sizes]
    total = sum(want) or 1.0
    return "(" + ", ".join(f"{lo + spare * w / total:.1f}pt" for (lo, _nat), w in zip(sizes, want, strict=True)) + ",)"


def _table_code(t: Table, columns: list[str], heads: list[str], page_pt: float = _PORTRAIT_PT) -> str:
    if t.failing is not None:                     # the failing cells marked, not the rows
        cells = [f"({x}, {y + 1})" for y, marked in enumerate(t.failing) for x, c in enumerate(columns) if c in marked]
        test = f"(x, y) in ({', '.join(cells)},)" if cells else "false"
    else:
        fails = [i + 1 for i, r in enumerate(t.rows) if r.get("passed") is False or r.get("met") is False]
        test = f"y in ({', '.join(map(str, fails))},)" if fails else "false"
    fill = f'fill: (x, y) => if y == 0 {{ rgb("#f6f8fa") }} else if {test} {{ rgb("#ffebe9") }},'
    head = ", ".join(f'text(weight: "bold")[{_text(h, breakable=True)}]' for h in heads)
    body = ",\n  ".join(", ".join(_cell(r.get(c), t.digits) for c in columns) for r in t.rows)
    widths = _column_widths(t, columns, heads, page_pt)
    return (f"#table(columns: {widths}, stroke: 0.4pt + rgb(\"#d0d7de\"), inset: (x: 3pt, y: 2pt), {fill}\n"
            f"  table.header({head}),\n  {body}{',' if body else ''}\n)\n")


def _table(t: Table) -> str:
    """A table with its caption kept with it: portrait where it fits, else on a landscape page.

    Wider than a landscape page, it is split into parts of columns that each fit, the first column (the row's
    key) repeated in each.
    """
    caption = f'#block(sticky: true, text(weight: "bold", size: {CAPTION_PT}pt)[{_text(t.caption)}])\n' \
        if t.caption else ""
    need = _min_width_pt(t)
    if need <= _PORTRAIT_PT:
        return caption + _table_code(t, t.columns, t.heads())
    heads = t.heads()
    parts: list[tuple[list[str], list[str]]] = []
    if need <= _LANDSCAPE_PT or len(t.columns) < 3:
        parts = [(t.columns, heads)]
    else:
        first, widths = t.columns[0], {}
        for c, h in zip(t.columns, heads, strict=True):
            widths[c] = _column_pt(t, c, h)[0]
        cols, hs, used = [first], [heads[0]], widths[first]
        for c, h in zip(t.columns[1:], heads[1:], strict=True):
            if used + widths[c] > _LANDSCAPE_PT and len(cols) > 1:
                parts.append((cols, hs))
                cols, hs, used = [first], [heads[0]], widths[first]
            cols.append(c)
            hs.append(h)
            used += widths[c]
        parts.append((cols, hs))
    body = "".join(_table_code(t, cols, hs, _LANDSCAPE_PT) + "#v(4pt)\n" for cols, hs in parts)
    return f"{_LANDSCAPE}{caption}{body}]\n"


def _figure(b: FigureBlock, label: str | None = None) -> str:
    """A figure as vector graphics (its SVG inline, its text kept as text) with its numbered caption."""
    svg = b.rendered.get("svg") or render_svg(b.figure)
    w_in, h_in = b.size_inches()
    width = min(_PORTRAIT_PT, w_in * 72.0)
    height = width * h_in / w_in
    limit = (297.0 - 2 * _MARGIN_MM) / 25.4 * 72.0 - 70.0            # room for the caption on the page
    if height > limit:
        width = width * limit / height
    return (f'#figure(image(bytes({_string(svg)}), format: "svg", width: {width:.1f}pt), '
            f"caption: text(size: {CAPTION_PT}pt)[{_text(b.caption)}])" + (f" <{label}>" if label else "") + "\n")


#: The PDF's last section: the figures and tables the sections refer to (``appendix`` blocks).
APPENDIX_TITLE = "Appendix: figures and tables of the sections above"


def _block(b: Any, moved: list[tuple[str, FigureBlock | Table]] | None = None) -> str:
    """A block as Typst source; a figure or table marked for the appendix is left in ``moved``, referred to here."""
    if isinstance(b, FigureBlock | Table) and b.appendix and moved is not None:
        kind = "figure" if isinstance(b, FigureBlock) else "table"
        label = f"appendix-{kind}-{len(moved) + 1}"
        moved.append((label, b))
        page = f"#context counter(page).at(<{label}>).first()"
        if isinstance(b, FigureBlock):
            return f"#text(size: {CAPTION_PT}pt)[@{label} (in the appendix, page {page}): " \
                   f"{_text(_first_sentence(b.caption))}]\n\n"
        return (f"#text(size: {CAPTION_PT}pt)[Table in the appendix, page {page}: "
                f"{_text(_first_sentence(b.caption))}]\n\n")
    return _plain_block(b)


def _moved(label: str, b: FigureBlock | Table) -> str:
    """A block moved to the appendix, labelled where its reference points (a landscape table: on its page)."""
    if isinstance(b, FigureBlock):
        return _figure(b, label)
    code, mark = _table(b), f"#metadata(none) <{label}>\n"
    return _LANDSCAPE + mark + code[len(_LANDSCAPE):] if code.startswith(_LANDSCAPE) else mark + code


def _first_sentence(text: str) -> str:
    """A caption's first sentence (its figure's reference in the text)."""
    head = text.split(". ")[0].split("; ")[0]
    return head if head.endswith(".") else head + "."


def _plain_block(b: Any) -> str:
    if isinstance(b, Paragraph):
        return _text(b.text) + "\n\n"
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, Findings):
        colors = {"warning": "#9a6700", "failed": "#cf222e", "error": "#cf222e"}
        return "".join(f'- #text(fill: rgb("{colors.get(sev, "#57606a")}"), weight: "bold", {_string(sev)}) '
                       f'#text(weight: "bold", {_string(tid)}): {_text(msg)}\n' for sev, tid, msg in b.items) + "\n"
    if isinstance(b, FigureBlock):
        return _figure(b)
    msg = f"report: no PDF rendering for a {type(b).__name__}"
    raise TypeError(msg)


def _identification(rows: list[tuple[str, str]]) -> str:
    """The identification block of page 1: a two-column table of what the report is about."""
    cells = ",\n  ".join(f'text(weight: "bold", {_string(k)}), {_string(v)}' for k, v in rows)
    return (f'#table(columns: (auto, 1fr), stroke: none, inset: (x: 0pt, y: 2pt), column-gutter: 10pt,\n'
            f"  {cells},\n)\n#v(6pt)\n")


def _preamble(doc: Document) -> str:
    return f"""#set document(title: {_string(doc.title)}, author: "benchcal", date: none)
#set page(paper: "a4", margin: {_MARGIN_MM}mm, footer: context [
  #set text(size: 7.5pt, fill: rgb("#586069"))
  #{_string(doc.title)} #h(1fr) page #counter(page).display() of #counter(page).final().first()
])
#set text(font: ("DejaVu Sans",), size: {BODY_PT}pt, lang: "en")
#set par(justify: false, leading: 0.55em)
#set heading(numbering: "1.")
#show heading.where(level: 1): it => block(above: 14pt, below: 8pt, text(size: 13pt, it))
#set table(align: left)
#show table: set text(size: {TABLE_PT}pt)
#show figure: set block(breakable: false)
#show figure.caption: set align(left)
"""


def typst_source(doc: Document) -> str:
    """The document as Typst source (its figures inline as SVG).

    Page 1: the title, the identification block (``doc.identification``) and the first section (the answer);
    then the table of contents with page numbers; then every other section, numbered.

    Parameters
    ----------
    doc : Document
        The report.

    Returns
    -------
    str
    """
    parts = [_preamble(doc), f'#text(size: 17pt, weight: "bold", {_string(doc.title)})\n\n']
    if doc.subtitle:
        parts.append(f'#text(fill: rgb("#586069"), {_string(doc.subtitle)})\n\n')
    if doc.identification:
        parts.append(_identification(doc.identification))
    moved: list[tuple[str, FigureBlock | Table]] = []
    for i, s in enumerate(doc.sections):
        parts.append(_section(s, moved))
        if i == 0 and len(doc.sections) > 2:
            parts.append('#pagebreak(weak: true)\n#outline(title: "Contents", depth: 1)\n#pagebreak()\n')
    if moved:
        parts.append(f"#pagebreak(weak: true)\n= {_text(APPENDIX_TITLE)}\n")
        parts += [_moved(label, b) for label, b in moved]
    return "".join(parts)


def _section(s: Section, moved: list[tuple[str, FigureBlock | Table]]) -> str:
    """A section; one that opens with a landscape table has its heading on that page (not left alone)."""
    heading = f"= {_text(s.title)} <{s.key}>\n"
    blocks = [_block(b, moved) for b in s.blocks]
    if blocks and blocks[0].startswith(_LANDSCAPE):
        blocks[0] = _LANDSCAPE + heading + blocks[0][len(_LANDSCAPE):]
        heading = ""
    return "".join([heading, *blocks])


def pdf_bytes(doc: Document) -> bytes:
    """The document typeset by Typst as an A4 PDF.

    Parameters
    ----------
    doc : Document
        The report.

    Returns
    -------
    bytes
    """
    import typst

    from pipeline.io.fonts import dejavu_dirs  # the figures' SVG text is set in them, and so is the body

    # only the fonts the document names (shipped with matplotlib and with Typst): a machine's own fonts
    # neither change the PDF nor cost the time of reading them all
    pdf = typst.compile(typst_source(doc).encode(), font_paths=dejavu_dirs(),  # type: ignore[misc]
                        ignore_system_fonts=True)
    return bytes(pdf)


def page_count(pdf: bytes) -> int:
    """The number of pages of a PDF that Typst wrote (its page objects)."""
    return len(re.findall(rb"/Type\s*/Page(?![s\w])", pdf))


def render_pdf(doc: Document, path: Path) -> int:
    """Write the document as an A4 PDF at ``path`` (typeset by Typst); returns the number of pages."""
    from pipeline.io.atomic import write_bytes

    pdf = pdf_bytes(doc)
    write_bytes(path, pdf)
    return page_count(pdf)
