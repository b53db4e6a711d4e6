"""Typesetting: ``Table`` and ``ReportWriter``, which write every block to the HTML buffer and to
the PDF at once (text pages, figure pages, tables that wrap and split)."""
from __future__ import annotations

import base64
import html
import io
import re
import textwrap
from dataclasses import dataclass
from pathlib import Path
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from .common import (HTML_DPI, MARGIN, PAGE, _fit_widths, _suptitle, _text_width, _wrap_cell, fmt, longest_word_width,
                     new_figure)


def _header_words_fit(widths: list, minimum: list) -> list:
    """``widths`` with every column at least ``minimum`` wide (the header's longest word), the
    points it takes removed from the columns with the most to spare (the total unchanged)."""
    widths = list(widths)
    need = sum(max(m - w, 0.0) for w, m in zip(widths, minimum))
    if need <= 0:
        return widths
    for j, m in enumerate(minimum):
        widths[j] = max(widths[j], m)
    for _ in range(len(widths)):
        spare = [(widths[j] - minimum[j], j) for j in range(len(widths)) if widths[j] > minimum[j]]
        if need <= 1e-9 or not spare:
            break
        total = sum(s for s, _ in spare)
        take = min(need, total)
        for s, j in spare:
            widths[j] -= take * s / total
        need -= take
    return widths


_PATH_PREFIXES: list = []  # (absolute prefix, what the report shows instead), longest first


def set_path_display(reports_dir) -> None:
    """Show paths relative: the reports folder's files relative to it, the shipped reference
    data as ``reference_data/``, the checkout and the working folder's files relative, the home
    folder as ``~`` (``display_text``)."""
    import os

    from sphverify.references import reference_data_dir

    reports = Path(reports_dir).resolve()
    # the reports folder by its name, the folder it is in (the project) as the relative root
    pairs = [(reports, reports.name or "reports"), (reports.parent, ".")]
    ref = reference_data_dir()
    if ref is not None:
        pairs.append((Path(ref).resolve(), "reference_data"))
    pairs.append((Path(__file__).resolve().parents[2], "."))
    pairs.append((Path.cwd().resolve(), "."))
    home = os.path.expanduser("~")
    if home and home != "/":
        pairs.append((Path(home).resolve(), "~"))
    _PATH_PREFIXES.clear()
    seen = set()
    for prefix, shown in sorted(pairs, key=lambda p: -len(str(p[0]))):
        if str(prefix) not in seen and str(prefix) != "/":
            seen.add(str(prefix))
            _PATH_PREFIXES.append((str(prefix), shown))


def display_text(text: str) -> str:
    """``text`` with every absolute path under a known folder shown relative (``set_path_display``)."""
    text = str(text)
    for prefix, shown in _PATH_PREFIXES:
        if prefix in text:
            text = re.sub(re.escape(prefix) + r"(?=/|$)/?", "" if shown == "." else shown + "/", text)
    return text


def display_path(path) -> str:
    """A path as the report shows it (relative, ``display_text``)."""
    shown = display_text(str(Path(path).resolve())).rstrip("/")
    return shown or str(path)


@dataclass
class Table:
    columns: list
    rows: list  # lists of cells (any value; formatted by fmt)
    title: str = ""
    note: str = ""
    row_status: list | None = None  # per row: "pass", "fail", "warn" or ""
    max_chars_pdf: int = 48  # unused: PDF cells are wrapped in full, as in the HTML (kept for callers)


class ReportWriter:
    """Sections of headings, paragraphs, tables and figures, written at once to the HTML
    buffer and to the PDF (text and tables flow onto text pages; each figure is one page)."""

    def __init__(self, pdf: PdfPages, title: str):
        self.pdf = pdf
        self.title = title
        self.html: list[str] = []
        self.toc: list[tuple[int, str, str]] = []
        self.outline: list[tuple[int, str, int]] = []  # (level, title, 0-based PDF page): the bookmarks
        self.page_number = 0
        self.section = ""
        self._page = None
        self._y = 0.0
        self._ids = set()

    # --- PDF pages
    def _footer(self, fig):
        self.page_number += 1
        fig.text(0.5, 0.008, f"{self.title}  -  {self.section}  -  page {self.page_number}",
                 ha="center", va="bottom", fontsize=7, color="#666666")

    def _new_text_page(self):
        self._finish_text_page()
        fig = Figure(figsize=PAGE)
        FigureCanvasAgg(fig)
        self._page = fig
        self._y = MARGIN

    def _finish_text_page(self):
        if self._page is not None:
            self._footer(self._page)
            self.pdf.savefig(self._page)
            self._page = None

    def _room(self, height):
        """Start a new text page unless ``height`` inches fit below the cursor."""
        if self._page is None or self._y + height > PAGE[1] - MARGIN - 0.15:
            self._new_text_page()

    def _text_line(self, text, size, **kw):
        h = size * 1.4 / 72
        self._room(h)
        self._page.text(MARGIN / PAGE[0], 1 - (self._y + size / 72) / PAGE[1], text, fontsize=size,
                        va="baseline", ha="left", parse_math=False, **kw)
        self._y += h

    def _unique_id(self, text):
        base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
        name, k = base, 2
        while name in self._ids:
            name, k = f"{base}-{k}", k + 1
        self._ids.add(name)
        return name

    def _page_dpi(self) -> float:
        import matplotlib

        return float(self._page.dpi) if self._page is not None else float(matplotlib.rcParams["figure.dpi"])

    # --- blocks
    def heading(self, text: str, level: int = 1):
        text = display_text(text)
        anchor = self._unique_id(text)
        self.toc.append((level, text, anchor))
        tag = f"h{level + 1}"
        self.html.append(f'<{tag} id="{anchor}">{html.escape(text)}</{tag}>')
        if level == 1:
            self._finish_text_page()  # the previous page's footer names the previous section
            self.section = text
            self._new_text_page()  # every top-level section starts on a new page
            self.outline.append((level, text, self.page_number))
            self._text_line(text, 16, weight="bold")
            self._y += 0.05
        else:
            self._room(0.7)  # no heading alone at the bottom of a page
            self.outline.append((level, text, self.page_number))
            self._y += 0.08
            self._text_line(text, 12, weight="bold")

    def paragraph(self, text: str, mono=False, size=8.5):
        if not text:
            return
        text = display_text(text)
        if mono:
            self.html.append(f"<pre>{html.escape(text)}</pre>")
        else:
            self.html.append(f"<p>{html.escape(text)}</p>")
        char_w = (0.6 if mono else 0.52) * size / 72
        width = int((PAGE[0] - 2 * MARGIN) / char_w)
        lines = []
        for raw in text.splitlines() or [""]:
            lines.extend(textwrap.wrap(raw, width, replace_whitespace=False, drop_whitespace=not mono) or [""])
        for line in lines:
            self._text_line(line, size, family="monospace" if mono else "sans-serif")
        self._y += 0.06

    def note(self, text: str):
        text = display_text(text)
        self.html.append(f'<p class="note">{html.escape(text)}</p>')
        self._text_line_wrapped(text, 8, style="italic", color="#555555")

    def _text_line_wrapped(self, text, size, **kw):
        width = int((PAGE[0] - 2 * MARGIN) / (0.52 * size / 72))
        for line in textwrap.wrap(text, width) or [""]:
            self._text_line(line, size, **kw)
        self._y += 0.04

    def table(self, t: Table):
        self._html_table(t)
        self._pdf_table(t)

    def figure(self, fig: Figure, caption: str = ""):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=HTML_DPI)
        data = base64.b64encode(buf.getvalue()).decode("ascii")
        alt = html.escape((_suptitle(fig) or caption or "figure").replace("\n", " "))
        self.html.append(f'<figure><img alt="{alt}" src="data:image/png;base64,{data}">'
                         + (f"<figcaption>{html.escape(caption)}</figcaption>" if caption else "") + "</figure>")
        self._finish_text_page()
        self._footer(fig)
        self.pdf.savefig(fig)

    def image(self, path: Path, caption: str):
        """An existing PNG: embedded as is in the HTML, drawn on a page of the PDF."""
        from matplotlib.image import imread

        data = base64.b64encode(path.read_bytes()).decode("ascii")
        self.html.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
                         f"<figcaption>{html.escape(caption)}</figcaption></figure>")
        fig = new_figure(caption)
        ax = fig.add_subplot()
        ax.imshow(imread(str(path)))
        ax.set_axis_off()
        self._finish_text_page()
        self._footer(fig)
        self.pdf.savefig(fig)

    def finish(self):
        self._finish_text_page()

    # --- tables
    def _html_table(self, t: Table):
        out = []
        if t.title:
            out.append(f'<p class="table-title">{html.escape(t.title)}</p>')
        out.append('<div class="table-wrap"><table><thead><tr>'
                   + "".join(f"<th>{html.escape(str(c))}</th>" for c in t.columns) + "</tr></thead><tbody>")
        for i, row in enumerate(t.rows):
            cls = (t.row_status[i] if t.row_status else "") or ""
            out.append(f'<tr class="{cls}">' if cls else "<tr>")
            out.append("".join(f"<td>{html.escape(display_text(fmt(c)))}</td>" for c in row) + "</tr>")
        out.append("</tbody></table></div>")
        if t.note:
            out.append(f'<p class="note">{html.escape(display_text(t.note))}</p>')
        self.html.append("".join(out))

    def _pdf_table(self, t: Table):
        """A table drawn with figure text: measured column widths (a header's longest word fits
        its column), long cells wrapped in full (nothing elided), rows split across pages with
        the header repeated."""
        from matplotlib.patches import Rectangle

        size = 7.5 if len(t.columns) <= 8 else 7.0
        usable = (PAGE[0] - 2 * MARGIN) * 72  # points
        pad = 4.0
        header = [str(c) for c in t.columns]
        cells = [[display_text(fmt(c)) for c in row] for row in t.rows]
        def natural_widths(size):
            return [max([_text_width(header[j], size, True)] + [_text_width(r[j], size) for r in cells]) + 2 * pad + 1
                    for j in range(len(header))]

        natural = natural_widths(size)
        if sum(min(x, usable / 4) for x in natural) > usable:  # many columns, not one long cell
            size = 6.5
            natural = natural_widths(size)
        widths = _fit_widths(natural, usable, minimum=min(40.0, usable / max(len(header), 1)))
        # every column at least as wide as its widest unbreakable piece (header or cell), when
        # the page has room for that; else the header's alone (a cell piece then breaks)
        words = [max([longest_word_width(header[j], size, True)] + [longest_word_width(r[j], size) for r in cells])
                 + 2 * pad + 1 for j in range(len(header))]
        if sum(words) > usable:
            words = [longest_word_width(h, size, True) + 2 * pad + 1 for h in header]
        widths = _header_words_fit(widths, words)
        wrap = lambda text, j, bold=False: _wrap_cell(text, widths[j] - 2 * pad, size, bold)  # noqa: E731
        head_lines = [wrap(h, j, True) for j, h in enumerate(header)]
        body = [[wrap(c, j) for j, c in enumerate(r)] for r in cells]
        line_h = size * 1.22 / 72  # inches
        row_height = lambda lines: max(len(x) for x in lines) * line_h + 2.2 / 72  # noqa: E731
        head_h = row_height(head_lines)
        colors = {"pass": "#e3f4e1", "fail": "#fbe0de", "warn": "#fdf3d7"}
        status = t.row_status or [""] * len(body)
        x0 = [MARGIN + sum(widths[:j]) / 72 for j in range(len(widths))]
        total_w = sum(widths) / 72
        dpi = self._page_dpi()  # columns in the page's display pixels (what a test measures text in)
        self.last_table_columns = [(x0[j] * dpi, (x0[j] + widths[j] / 72) * dpi) for j in range(len(widths))]

        def rect(y, h, color):
            fig = self._page
            fig.add_artist(Rectangle((MARGIN / PAGE[0], 1 - (y + h) / PAGE[1]), total_w / PAGE[0], h / PAGE[1],
                                     transform=fig.transFigure, facecolor=color, edgecolor="#bbbbbb", lw=0.4))

        def draw_row(lines, h, bold=False, color="white"):
            rect(self._y, h, color)
            for j, cell in enumerate(lines):
                if cell and any(cell):
                    self._page.text((x0[j] + pad / 72) / PAGE[0], 1 - (self._y + 1.1 / 72) / PAGE[1], "\n".join(cell),
                                    fontsize=size, va="top", ha="left", weight="bold" if bold else "normal",
                                    linespacing=1.1, parse_math=False, gid=f"table-cell-{j}")
            self._y += h

        if t.title:
            self._room(0.25 + head_h + 2 * line_h)
            self._text_line(t.title, 9, weight="bold")
        self._room(head_h + row_height(body[0]) if body else head_h)
        draw_row(head_lines, head_h, bold=True, color="#e8e8e8")
        bottom = PAGE[1] - MARGIN - 0.15
        for lines, st in zip(body, status):
            h = row_height(lines)
            if self._y + h > bottom:
                self._new_text_page()
                draw_row(head_lines, head_h, bold=True, color="#e8e8e8")
            while self._y + row_height(lines) > bottom:  # a row taller than a page continues on the next
                fit = max(1, int((bottom - self._y - 2.2 / 72) / line_h))
                draw_row([cell[:fit] for cell in lines], row_height([cell[:fit] for cell in lines]),
                         color=colors.get(st, "white"))
                lines = [cell[fit:] for cell in lines]
                self._new_text_page()
                draw_row(head_lines, head_h, bold=True, color="#e8e8e8")
            draw_row(lines, row_height(lines), color=colors.get(st, "white"))
        self._y += 0.06
        if t.note:
            self._text_line_wrapped(display_text(t.note), 7.5, style="italic", color="#555555")
        self._y += 0.08

    # --- HTML document
    def html_document(self, header_html: str) -> str:
        toc = ["<nav><p class=\"table-title\">Contents</p><ul>"]
        for level, text, anchor in self.toc:
            toc.append(f'<li class="toc{level}"><a href="#{anchor}">{html.escape(text)}</a></li>')
        toc.append("</ul></nav>")
        import sphverify

        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<meta name=\"generator\" content=\"sphverify {html.escape(sphverify.__version__)}\">"
                f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{html.escape(self.title)}</title>"
                f"<style>{CSS}</style></head><body>\n{header_html}\n{''.join(toc)}\n<main>\n"
                + "\n".join(self.html) + "\n</main></body></html>\n")


CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;margin:0 auto;
max-width:1180px;padding:0 18px 40px;color:#222;line-height:1.4;font-size:15px}
h1{font-size:1.7em;margin:0.6em 0 0.2em}h2{border-bottom:2px solid #ccc;margin-top:2em;padding-bottom:0.2em}
h3{margin-top:1.4em}pre{background:#f6f6f6;padding:8px;overflow-x:auto;font-size:12px}
.note{color:#555;font-style:italic;font-size:0.9em}.table-title{font-weight:bold;margin:1em 0 0.3em}
.table-wrap{overflow-x:auto}table{border-collapse:collapse;font-size:12.5px;margin-bottom:0.4em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top}th{background:#eee}
tbody tr:nth-child(even){background:#fafafa}tr.pass td{background:#e3f4e1}tr.fail td{background:#fbe0de}
tr.warn td{background:#fdf3d7}figure{margin:1em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:0.9em;color:#555}nav ul{list-style:none;padding-left:0;columns:2}
nav li.toc2{padding-left:1.2em;font-size:0.92em}.meta{color:#555;font-size:0.92em}
.summary{font-size:1.05em;padding:6px 10px;border-left:4px solid #888;background:#f6f6f6}
"""
