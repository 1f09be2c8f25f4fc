"""Render report sections to Markdown (images linked) and self-contained HTML (images embedded)."""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

from holodex_cli.reporting.tables import Table

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1200px; color: #222; line-height: 1.45; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 4px 9px; text-align: center; }
th { background: #f3f3f3; } td:first-child { text-align: left; font-weight: 600; }
caption { caption-side: top; font-weight: 600; text-align: left; padding-bottom: 4px; }
.note { color: #666; font-size: 0.85em; } img { max-width: 100%; border: 1px solid #eee; }
code { background: #f5f5f5; padding: 1px 4px; } ul.meta { font-size: 0.9em; }
"""


@dataclass
class Section:
    title: str
    text: list[str] = field(default_factory=list)  # paragraphs (plain text)
    tables: list[Table] = field(default_factory=list)
    figures: list[tuple[Path, str]] = field(default_factory=list)  # (png path, caption)
    items: list[str] = field(default_factory=list)  # a bullet list


def to_markdown(title: str, sections: list[Section], root: Path) -> str:
    out = [f"# {title}", ""]
    for s in sections:
        out += [f"## {s.title}", ""]
        for p in s.text:
            out += [p, ""]
        for it in s.items:
            out.append(f"- {it}")
        if s.items:
            out.append("")
        for t in s.tables:
            out += [t.to_markdown(), ""]
        for path, caption in s.figures:
            out += [f"![{caption}]({path.relative_to(root).as_posix()})", "", f"_{caption}_", ""]
    return "\n".join(out).rstrip() + "\n"


def _html_table(t: Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(v)}</td>" for v in r) + "</tr>"
                   for r in t.rows)
    note = f'<div class="note">{html.escape(t.note)}</div>' if t.note else ""
    return (f"<table><caption>{html.escape(t.title)}</caption><thead><tr>{head}</tr></thead>"
            f"<tbody>{body}</tbody></table>{note}")


def _img(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption class=\"note\">{html.escape(caption)}</figcaption></figure>")


def to_html(title: str, sections: list[Section]) -> str:
    """One self-contained page: styles inline, images as base64 data URIs."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>"]
    for s in sections:
        parts.append(f"<h2>{html.escape(s.title)}</h2>")
        parts += [f"<p>{html.escape(p)}</p>" for p in s.text]
        if s.items:
            parts.append('<ul class="meta">' + "".join(f"<li>{html.escape(i)}</li>" for i in s.items)
                         + "</ul>")
        parts += [_html_table(t) for t in s.tables]
        parts += [_img(p, c) for p, c in s.figures]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
