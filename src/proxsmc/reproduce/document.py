"""A minimal document (headings, paragraphs, tables, figures) written as Markdown and HTML.

Inline code is written between backticks in paragraph and table text; the HTML
writer escapes everything and embeds the figures as base64 PNG so that the page
is readable offline.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field

__all__ = ["Document"]

_CODE = re.compile(r"`([^`]*)`")


def _inline_html(text: str) -> str:
    parts = _CODE.split(text)
    return "".join(f"<code>{html.escape(p)}</code>" if i % 2 else html.escape(p)
                   for i, p in enumerate(parts))


def _cell_md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


@dataclass
class Document:
    title: str
    blocks: list[tuple] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def items(self, lines: list[str]) -> None:
        self.blocks.append(("ul", list(lines)))

    def table(self, headers: list[str], rows: list[list[str]]) -> None:
        self.blocks.append(("table", list(headers), [list(map(str, r)) for r in rows]))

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
        css = ("body{font-family:system-ui,sans-serif;max-width:60em;margin:2em auto;"
               "padding:0 1em;line-height:1.45;color:#222}table{border-collapse:collapse;"
               "margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;padding:0.25em "
               "0.6em;text-align:right}th{background:#eee}td:first-child,th:first-child,"
               "td:nth-child(2){text-align:left}img{max-width:100%}figure{margin:1.5em 0}"
               "figcaption{font-style:italic;font-size:0.9em}code{background:#f3f3f3;"
               "padding:0 0.2em}pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}")
        out = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
               f"<title>{html.escape(self.title)}</title><style>{css}</style></head><body>",
               f"<h1>{html.escape(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                lv = min(b[1] + 1, 6)
                out.append(f"<h{lv}>{_inline_html(b[2])}</h{lv}>")
            elif kind == "p":
                out.append(f"<p>{_inline_html(b[1])}</p>")
            elif kind == "ul":
                out.append("<ul>" + "".join(f"<li>{_inline_html(x)}</li>" for x in b[1])
                           + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{_inline_html(h)}</th>" for h in b[1])
                body = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in r)
                               + "</tr>" for r in b[2])
                out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody>"
                           "</table>")
            elif kind == "fig":
                data = base64.b64encode(b[2]).decode("ascii")
                out.append(f"<figure><img alt=\"{html.escape(b[3])}\" "
                           f"src=\"data:image/png;base64,{data}\"><figcaption>"
                           f"{_inline_html(b[3])}</figcaption></figure>")
            elif kind == "pre":
                out.append(f"<pre>{html.escape(b[1])}</pre>")
        out.append("</body></html>")
        return "\n".join(out)
