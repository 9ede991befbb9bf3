"""A report as sections of paragraphs, tables and figures, rendered to Markdown or to one
self-contained HTML file (layer: report).

Markdown (for a code-hosting site) references the figures as PNG files beside it; HTML embeds them
as ``data:`` URIs and carries its own style sheet, so the single file opens anywhere offline: no
external URL, script or font. Tables are pandas DataFrames rendered by ``to_markdown`` / ``to_html``.
Paragraph text uses two inline marks only, ``code`` and **bold**.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field

import pandas as pd

from .figures import Figure

__all__ = ["Paragraph", "Table", "Section", "Document", "render_markdown", "render_html",
           "heading_slug"]


@dataclass(frozen=True)
class Paragraph:
    """Text with optional ``code`` and **bold** marks."""

    text: str


@dataclass(frozen=True)
class Table:
    """A DataFrame shown with a one-line caption."""

    frame: pd.DataFrame
    caption: str = ""


Block = Paragraph | Table | Figure


@dataclass
class Section:
    """A titled part of the report; ``anchor`` is its id in the HTML and its TOC link."""

    anchor: str
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block | None) -> Section:
        """Append the blocks that are not None; returns self."""
        self.blocks += [b for b in blocks if b is not None]
        return self


@dataclass
class Document:
    """Title, a lead paragraph and the sections, in order."""

    title: str
    lead: str
    sections: list[Section] = field(default_factory=list)

    def figures(self) -> list[Figure]:
        """Every figure, in order of appearance."""
        return [b for s in self.sections for b in s.blocks if isinstance(b, Figure)]


_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")


def _inline_html(text: str) -> str:
    out = html.escape(text, quote=False)
    out = _CODE.sub(lambda m: f"<code>{m.group(1)}</code>", out)
    return _BOLD.sub(lambda m: f"<strong>{m.group(1)}</strong>", out)


def _md_table(frame: pd.DataFrame) -> str:
    # Pipes inside cells would split columns on a code-hosting site's renderer.
    clean = frame.astype(object).where(frame.notna(), "-").map(lambda v: str(v).replace("|", "/"))
    return clean.to_markdown(index=False, disable_numparse=True)


def heading_slug(title: str) -> str:
    """The anchor a code-hosting site gives a Markdown heading: lower case, punctuation dropped,
    spaces to hyphens (so the table of contents links work there too)."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def render_markdown(doc: Document, figure_dir: str = "figures") -> str:
    """Markdown text; figures are referenced as ``{figure_dir}/{name}.png``."""
    lines = [f"# {doc.title}", "", doc.lead, "", "## Contents", ""]
    lines += [f"{i}. [{s.title}](#{heading_slug(s.title)})" for i, s in enumerate(doc.sections, 1)] + [""]
    for s in doc.sections:
        lines += [f'<a id="{s.anchor}"></a>', "", f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, Paragraph):
                lines += [b.text, ""]
            elif isinstance(b, Table):
                if b.caption:
                    lines += [f"*{b.caption}*", ""]
                lines += [_md_table(b.frame), ""]
            else:
                lines += [f"### {b.title}", "", f"![{b.title}]({figure_dir}/{b.name}.png)", "", f"*{b.caption}*", ""]
    return "\n".join(lines).rstrip() + "\n"


_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;line-height:1.45;
margin:0 auto;padding:0 12px 40px;max-width:1100px;color:#1b1b1b;background:#fff}
h1{font-size:1.6em;margin:.8em 0 .3em}h2{font-size:1.3em;margin-top:1.8em;border-bottom:1px solid #ddd}
h3{font-size:1.05em}
nav ol{padding-left:1.4em}nav a{text-decoration:none}
.scroll{overflow-x:auto;-webkit-overflow-scrolling:touch;margin:.6em 0}
table{border-collapse:collapse;font-size:.82em;white-space:nowrap}
th,td{border:1px solid #d0d0d0;padding:3px 6px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.caption{font-style:italic;color:#444;margin:.2em 0}
figure{margin:1em 0}figure img{max-width:100%;height:auto;display:block;border:1px solid #eee}
figcaption{font-style:italic;color:#444;margin-top:.3em}
code{background:#f4f4f4;padding:0 3px;border-radius:3px;font-size:.92em}
@media (max-width:600px){body{padding:0 6px 30px}table{font-size:.74em}h1{font-size:1.3em}}
"""


def _html_table(frame: pd.DataFrame) -> str:
    return frame.to_html(index=False, border=0, na_rep="-", escape=True)


def render_html(doc: Document) -> str:
    """One self-contained HTML page: inline CSS, figures as PNG data URIs, a table of contents."""
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{html.escape(doc.title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
             f"<h1>{html.escape(doc.title)}</h1>", f"<p>{_inline_html(doc.lead)}</p>",
             '<nav id="contents"><h2>Contents</h2><ol>']
    parts += [f'<li><a href="#{s.anchor}">{html.escape(s.title)}</a></li>' for s in doc.sections]
    parts.append("</ol></nav>")
    for s in doc.sections:
        parts.append(f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>')
        for b in s.blocks:
            if isinstance(b, Paragraph):
                parts.append(f"<p>{_inline_html(b.text)}</p>")
            elif isinstance(b, Table):
                if b.caption:
                    parts.append(f'<p class="caption">{_inline_html(b.caption)}</p>')
                parts.append(f'<div class="scroll">{_html_table(b.frame)}</div>')
            else:
                data = base64.b64encode(b.png).decode("ascii")
                parts.append(f'<figure id="fig-{b.name}"><h3>{html.escape(b.title)}</h3>'
                             f'<img src="data:image/png;base64,{data}" alt="{html.escape(b.title)}">'
                             f"<figcaption>{_inline_html(b.caption)}</figcaption></figure>")
        parts.append("</section>")
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"
