"""The report as one self-contained HTML file: inline CSS, figures inline as SVG, no link outside the page.

A campaign report has no script.  A page with an interactive table (the cross-campaign index) carries its
own short inline script to sort and filter it, and nothing else.

Every string from the document (and so from a log or a manifest) is escaped; a number in a table keeps
its full value in ``data-value`` so that a test (or a script) can read it back exactly.
"""

from __future__ import annotations

import html
import re
from typing import Any

from pipeline.formatting import format_value
from pipeline.report.document import Document, FigureBlock, Findings, Link, Paragraph, Section, Table
from pipeline.report.render import render_svg

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto; max-width: 70rem;
       padding: 1rem 2rem; color: #1b1f23; line-height: 1.45; }
h1 { margin-bottom: 0.2rem; } .subtitle { color: #586069; margin-top: 0; }
h2 { border-bottom: 1px solid #d0d7de; padding-bottom: 0.2rem; margin-top: 2.2rem; }
nav ol { columns: 2; }
table { border-collapse: collapse; margin: 0.6rem 0 1.2rem; font-size: 0.86rem; }
caption { text-align: left; font-weight: 600; padding-bottom: 0.3rem; position: sticky; left: 0;
          max-width: min(calc(100vw - 3rem), 64rem); }
th, td { border: 1px solid #d0d7de; padding: 0.2rem 0.5rem; }
th { background: #f6f8fa; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.fail td, td.fail { background: #ffebe9; } tr.pass td.verdict { color: #1a7f37; }
figure { margin: 1rem 0 1.6rem; } figure svg { width: min(100%, 46rem); height: auto; }
@media (max-width: 40rem) { body { padding: 0.5rem 0.8rem; } nav ol { columns: 1; } }
figcaption { color: #586069; font-size: 0.9rem; }
ul.findings li { margin: 0.2rem 0; } .sev-warning { color: #9a6700; font-weight: 600; }
.sev-error, .sev-failed { color: #cf222e; font-weight: 600; } .sev-info { color: #57606a; }
input.filter { margin: 0.4rem 0; padding: 0.2rem 0.4rem; width: 18rem; max-width: 100%; }
table.sortable th { cursor: pointer; } table.sortable th:hover { background: #eaeef2; }
table.sortable td { white-space: nowrap; }
div.scroll { overflow-x: auto; max-width: 100%; } td.num, td a { white-space: nowrap; }
@page { size: A4; margin: 14mm; }
@media print {
  body { max-width: none; padding: 0; font-size: 9.5pt; }
  h2 { break-after: avoid; } caption { break-after: avoid; } tr, figure { break-inside: avoid; }
  thead { display: table-header-group; } div.scroll { overflow: visible; } table { font-size: 8pt; }
  input.filter { display: none; } figure svg { width: 100%; }
}
"""

#: Sorting (a click on a heading; numbers by their full value) and filtering (rows holding the text) of the
#: page's interactive tables.
_SCRIPT = """
document.querySelectorAll('input.filter').forEach(function (inp) {
  inp.addEventListener('input', function () {
    var q = inp.value.toLowerCase();
    document.getElementById(inp.dataset.table).querySelectorAll('tbody tr').forEach(function (tr) {
      tr.style.display = tr.textContent.toLowerCase().indexOf(q) >= 0 ? '' : 'none';
    });
  });
});
document.querySelectorAll('table.sortable th').forEach(function (th) {
  th.addEventListener('click', function () {
    var i = th.cellIndex, body = th.closest('table').tBodies[0], asc = th.dataset.dir !== 'asc';
    th.dataset.dir = asc ? 'asc' : 'desc';
    Array.from(body.rows).sort(function (a, b) {
      var x = a.cells[i], y = b.cells[i], p = parseFloat(x.dataset.value), q = parseFloat(y.dataset.value);
      var c = (!isNaN(p) && !isNaN(q)) ? p - q : x.textContent.localeCompare(y.textContent);
      return asc ? c : -c;
    }).forEach(function (r) { body.appendChild(r); });
  });
});
"""


def _svg(b: FigureBlock) -> str:
    return str(b.rendered["svg"]) if "svg" in b.rendered else render_svg(b.figure)


def _cell(v: Any, digits: int, *, fails: bool = False) -> str:
    text = html.escape(format_value(v, digits))
    fail = " fail" if fails else ""
    if isinstance(v, Link) and v.href:
        return f'<td><a href="{html.escape(v.href)}">{text}</a></td>'
    if isinstance(v, int | float) and not isinstance(v, bool):
        return f'<td class="num{fail}" data-value="{html.escape(repr(v))}">{text}</td>'
    return f'<td class="fail">{text}</td>' if fails else f"<td>{text}</td>"


def _table(t: Table, number: int = 0) -> str:
    out = []
    if t.interactive:
        out.append(f'<input class="filter" type="search" data-table="table{number}" '
                   f'placeholder="filter the rows" aria-label="filter the rows">')
        out.append(f'<div class="scroll"><table class="sortable" id="table{number}">')
    else:
        out.append('<div class="scroll"><table>')
    if t.caption or t.interactive:
        hint = " (click a heading to sort, type to filter)" if t.interactive else ""
        out.append(f"<caption>{html.escape(t.caption)}{hint}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in t.heads()) + "</tr></thead><tbody>")
    for i, r in enumerate(t.rows):
        cls = ""
        if t.failing is not None:                 # the failing cells marked, not the row
            marked = t.failing[i]
            out.append("<tr>" + "".join(_cell(r.get(c), t.digits, fails=c in marked) for c in t.columns) + "</tr>")
            continue
        if "passed" in r:
            cls = ' class="pass"' if r["passed"] else ' class="fail"'
        out.append(f"<tr{cls}>" + "".join(_cell(r.get(c), t.digits) for c in t.columns) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _section(s: Section, fig_no: list[int]) -> str:
    out = [f'<section id="{html.escape(s.key)}"><h2>{html.escape(s.title)}</h2>']
    for b in s.blocks:
        if isinstance(b, Paragraph):
            out.append(f"<p>{html.escape(b.text)}</p>")
        elif isinstance(b, Table):
            fig_no[1] += 1
            out.append(_table(b, fig_no[1]))
        elif isinstance(b, Findings):
            items = "".join(f'<li><span class="sev-{html.escape(sev)}">{html.escape(sev)}</span> '
                            f"<b>{html.escape(tid)}</b>: {html.escape(msg)}</li>" for sev, tid, msg in b.items)
            out.append(f'<ul class="findings">{items}</ul>')
        elif isinstance(b, FigureBlock):
            fig_no[0] += 1
            out.append(f'<figure id="fig{fig_no[0]}">{_svg(b)}<figcaption>Figure {fig_no[0]}: '
                       f"{html.escape(b.caption)}</figcaption></figure>")
    out.append("</section>")
    return "\n".join(out)


def render_html(doc: Document) -> str:
    """The document as one HTML page (the figures stay open: the PDF draws them next)."""
    nav = "".join(f'<li><a href="#{html.escape(s.key)}">{html.escape(s.title)}</a></li>' for s in doc.sections)
    fig_no = [0, 0]                  # figures, tables
    body = "\n".join(_section(s, fig_no) for s in doc.sections)
    interactive = any(isinstance(b, Table) and b.interactive for s in doc.sections for b in s.blocks)
    script = f"<script>{_SCRIPT}</script>" if interactive else ""
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{html.escape(doc.title)}</title><style>{_CSS}</style></head><body>"
            f"<h1>{html.escape(doc.title)}</h1><p class=\"subtitle\">{html.escape(doc.subtitle)}</p>"
            f"<nav><ol>{nav}</ol></nav>\n{body}\n{script}</body></html>\n")


def strip_tags(text: str) -> str:
    """Text without tags (for tests and summaries)."""
    return html.unescape(re.sub(r"<[^>]+>", "", text))
