"""A minimal document (headings, paragraphs, tables, figures) written as Markdown and HTML.

Inline code is written between backticks in paragraph and table text, and a link to a
heading as ``[text](#anchor)`` with the anchor :func:`slug` gives the heading (the slug
GitHub gives a Markdown heading, so the links work in ``report.md`` too).  The HTML writer
escapes everything, embeds the figures as base64 PNG and sorts tables marked sortable with
a few lines of inline script, so that the page is readable offline.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field

__all__ = ["Document", "slug"]

_CODE = re.compile(r"`([^`]*)`")
_LINK = re.compile(r"\[([^\]`]+)\]\((#[a-z0-9_-]+)\)")


def slug(text: str) -> str:
    """The anchor of a heading: lower case, punctuation dropped, spaces as hyphens
    (GitHub's rule for Markdown headings)."""
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def _text_html(text: str) -> str:
    out, at = [], 0
    for m in _LINK.finditer(text):
        out += [html.escape(text[at:m.start()]),
                f'<a href="{m.group(2)}">{html.escape(m.group(1))}</a>']
        at = m.end()
    return "".join(out) + html.escape(text[at:])


def _inline_html(text: str) -> str:
    parts = _CODE.split(text)
    return "".join(f"<code>{html.escape(p)}</code>" if i % 2 else _text_html(p)
                   for i, p in enumerate(parts))


# click a header of a sortable table to sort by it (numbers as numbers, 'n/a' last);
# again to reverse.  Tables without the class are left alone.
_SORT_JS = """
document.querySelectorAll("table.sortable").forEach(function (t) {
  t.querySelectorAll("th").forEach(function (th, col) {
    th.title = "sort by this column";
    th.addEventListener("click", function () {
      var body = t.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      var dir = th.dataset.dir === "up" ? -1 : 1;
      t.querySelectorAll("th").forEach(function (h) { delete h.dataset.dir; });
      th.dataset.dir = dir === 1 ? "up" : "down";
      function key(r) {
        var s = r.cells[col].textContent.trim(), x = parseFloat(s);
        return isNaN(x) || !/^[-+0-9.]/.test(s) ? [1, s] : [0, x];
      }
      rows.sort(function (a, b) {
        var ka = key(a), kb = key(b);
        if (ka[0] !== kb[0]) return ka[0] - kb[0];
        return (ka[1] < kb[1] ? -1 : ka[1] > kb[1] ? 1 : 0) * dir;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _cell_md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


@dataclass
class Document:
    title: str
    blocks: list[tuple] = field(default_factory=list)

    def h(self, level: int, text: str) -> str:
        """A heading; returns its anchor (:func:`slug`) for links ``[text](#anchor)``."""
        self.blocks.append(("h", level, text))
        return slug(text)

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def items(self, lines: list[str]) -> None:
        self.blocks.append(("ul", list(lines)))

    def findings(self, lines: list[tuple[str, str]]) -> None:
        """A numbered list of ``(text, kind)``; ``kind`` (a CSS class: 'agrees',
        'contradicts', 'beyond') colours the item's margin in HTML."""
        self.blocks.append(("ol", [(str(t), str(k)) for t, k in lines]))

    def table(self, headers: list[str], rows: list[list[str]], sortable: bool = False) -> None:
        """A table; ``sortable``: in HTML a click on a header sorts the rows by it."""
        self.blocks.append(("table", list(headers), [list(map(str, r)) for r in rows],
                            sortable))

    def details(self, summary: str) -> None:
        """Fold what follows, up to :meth:`end_details`, under ``summary`` (HTML); in
        Markdown the summary is a paragraph in bold and nothing is folded."""
        self.blocks.append(("details", summary))

    def end_details(self) -> None:
        self.blocks.append(("/details",))

    def figure(self, name: str, png: bytes, caption: str) -> None:
        self.blocks.append(("fig", name, png, caption))

    def pre(self, text: str) -> None:
        self.blocks.append(("pre", text))

    # -- writers --------------------------------------------------------------------------
    def to_markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out += ["#" * (b[1] + 1) + " " + b[2], ""]
            elif kind == "p":
                out += [b[1], ""]
            elif kind == "ul":
                out += [f"- {line}" for line in b[1]] + [""]
            elif kind == "ol":
                out += [f"{i}. {line}" for i, (line, _) in enumerate(b[1], start=1)] + [""]
            elif kind == "details":
                out += [f"**{b[1]}**", ""]
            elif kind == "table":
                out.append("| " + " | ".join(_cell_md(h) for h in b[1]) + " |")
                out.append("|" + "|".join("---" for _ in b[1]) + "|")
                out += ["| " + " | ".join(_cell_md(c) for c in r) + " |" for r in b[2]]
                out.append("")
            elif kind == "fig":
                out += [f"![{b[3]}]({b[1]})", "", f"*{b[3]}*", ""]
            elif kind == "pre":
                out += ["```", b[1], "```", ""]
        return "\n".join(out)

    def to_html(self) -> str:
        css = ("body{font-family:system-ui,sans-serif;max-width:68em;margin:2em auto;"
               "padding:0 1em;line-height:1.45;color:#222}table{border-collapse:collapse;"
               "margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;padding:0.25em "
               "0.6em;text-align:right}th{background:#eee}td:first-child,th:first-child,"
               "td:nth-child(2){text-align:left}img{max-width:100%}figure{margin:1.5em 0}"
               "figcaption{font-style:italic;font-size:0.9em}code{background:#f3f3f3;"
               "padding:0 0.2em}pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}"
               "ol.findings{padding-left:1.6em;margin:0.4em 0}ol.findings li{margin:0.25em 0;"
               "padding:0.1em 0.5em;border-left:4px solid #999}"
               "ol.findings li.agrees{border-color:#2a8a3e}"
               "ol.findings li.contradicts{border-color:#c0392b;background:#fbeeee}"
               "h1{font-size:1.5em;margin:0.3em 0}"
               "details>summary{cursor:pointer;font-weight:bold;margin:1em 0}"
               "table.sortable th{cursor:pointer}table.sortable th:hover{background:#ddd}")
        out = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
               f"<title>{html.escape(self.title)}</title><style>{css}</style></head><body>",
               f"<h1>{html.escape(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                lv = min(b[1] + 1, 6)
                out.append(f"<h{lv} id=\"{slug(b[2])}\">{_inline_html(b[2])}</h{lv}>")
            elif kind == "p":
                out.append(f"<p>{_inline_html(b[1])}</p>")
            elif kind == "ul":
                out.append("<ul>" + "".join(f"<li>{_inline_html(x)}</li>" for x in b[1])
                           + "</ul>")
            elif kind == "ol":
                out.append("<ol class=\"findings\">" + "".join(
                    f"<li class=\"{html.escape(k)}\">{_inline_html(x)}</li>" for x, k in b[1])
                    + "</ol>")
            elif kind == "details":
                out.append(f"<details><summary>{_inline_html(b[1])}</summary>")
            elif kind == "/details":
                out.append("</details>")
            elif kind == "table":
                head = "".join(f"<th>{_inline_html(h)}</th>" for h in b[1])
                body = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in r)
                               + "</tr>" for r in b[2])
                cls = " class=\"sortable\"" if b[3] else ""
                out.append(f"<table{cls}><thead><tr>{head}</tr></thead><tbody>{body}</tbody>"
                           "</table>")
            elif kind == "fig":
                data = base64.b64encode(b[2]).decode("ascii")
                out.append(f"<figure><img alt=\"{html.escape(b[3])}\" "
                           f"src=\"data:image/png;base64,{data}\"><figcaption>"
                           f"{_inline_html(b[3])}</figcaption></figure>")
            elif kind == "pre":
                out.append(f"<pre>{html.escape(b[1])}</pre>")
        if any(b[0] == "table" and b[3] for b in self.blocks):
            out.append(f"<script>{_SORT_JS}</script>")
        out.append("</body></html>")
        return "\n".join(out)
