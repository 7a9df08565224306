"""Reports as a list of blocks, rendered to Markdown and to a standalone HTML page.

Writing the content once as blocks (headings, paragraphs, tables, figures, code) keeps
``report.md`` and ``report.html`` identical in content, without a Markdown dependency.
Inline text may use ``code`` spans (backticks) and **bold**.
"""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from riskmarl.io import atomic_write_text


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Bullets:
    items: Sequence[str]


@dataclass(frozen=True)
class Table:
    columns: Sequence[str]
    rows: Sequence[Sequence[str]]
    caption: str = ""


@dataclass(frozen=True)
class Image:
    """A figure: its PNG (shown) and any other files (linked), paths relative to the report."""

    png: str
    caption: str
    links: Sequence[str] = field(default_factory=tuple)


@dataclass(frozen=True)
class Code:
    text: str


Block = Heading | Para | Bullets | Table | Image | Code


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(cell(c) for c in columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def to_markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + b.text)
        elif isinstance(b, Para):
            out.append(b.text)
        elif isinstance(b, Bullets):
            out.append("\n".join(f"- {item}" for item in b.items))
        elif isinstance(b, Table):
            text = markdown_table(b.columns, b.rows)
            out.append(f"{text}\n\n*{b.caption}*" if b.caption else text)
        elif isinstance(b, Image):
            links = " ".join(f"[{Path(p).suffix.lstrip('.').upper()}]({p})" for p in b.links)
            out.append(f"![{b.caption}]({b.png})\n\n*{b.caption}* {links}".rstrip())
        elif isinstance(b, Code):
            out.append(f"```\n{b.text.rstrip()}\n```")
    return "\n\n".join(out) + "\n"


def _inline(text: str) -> str:
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) >= 2:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
        else:
            esc = html.escape(part)
            out.append(re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", esc))
    return "".join(out)


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;line-height:1.45;color:#222}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}th{background:#f2f2f2}
img{max-width:100%;border:1px solid #eee}figure{margin:1em 0}figcaption{font-style:italic;font-size:0.9em}
pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}code{background:#f6f6f6;padding:0 2px}
"""


def to_html(blocks: Sequence[Block], title: str) -> str:
    body: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f"<h{b.level}>{_inline(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            body.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, Bullets):
            body.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{_inline(str(c))}</th>" for c in b.columns)
            rows = "".join("<tr>" + "".join(f"<td>{_inline(str(v))}</td>" for v in r) + "</tr>" for r in b.rows)
            cap = f"<caption>{_inline(b.caption)}</caption>" if b.caption else ""
            body.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif isinstance(b, Image):
            links = " ".join(
                f'<a href="{html.escape(p)}">{html.escape(Path(p).suffix.lstrip(".").upper())}</a>' for p in b.links
            )
            body.append(
                f'<figure><img src="{html.escape(b.png)}" alt="{html.escape(b.caption)}">'
                f"<figcaption>{_inline(b.caption)} {links}</figcaption></figure>"
            )
        elif isinstance(b, Code):
            body.append(f"<pre><code>{html.escape(b.text.rstrip())}</code></pre>")
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )


def write_report(blocks: Sequence[Block], out_dir: Path, title: str, stem: str = "report") -> tuple[Path, Path]:
    """Write ``out_dir/<stem>.md`` and ``out_dir/<stem>.html`` (atomically); returns both paths."""
    paths = (out_dir / f"{stem}.md", out_dir / f"{stem}.html")
    for path, text in zip(paths, (to_markdown(blocks), to_html(blocks, title)), strict=True):
        atomic_write_text(path, text)
    return paths


def referenced_files(blocks: Sequence[Block]) -> list[str]:
    """Every file a report's figures show or link (relative paths)."""
    files: list[str] = []
    for b in blocks:
        if isinstance(b, Image):
            files += [b.png, *b.links]
    return files


__all__ = [
    "Block",
    "Bullets",
    "Code",
    "Heading",
    "Image",
    "Para",
    "Table",
    "markdown_table",
    "referenced_files",
    "to_html",
    "to_markdown",
    "write_report",
]
