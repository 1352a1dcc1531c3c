"""The report as a document: :class:`Section` (a title and its blocks: paragraphs,
preformatted text, figures, tables) and its two renderings, one self-contained HTML page
(every figure embedded as a base64 PNG, no external resource) and Markdown (figures linked
relative to the report's folder).
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Section:
    title: str
    blocks: list[tuple[str, Any]] = field(default_factory=list)  # ("p"|"pre"|"img"|"table", x)

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def pre(self, text: str) -> None:
        self.blocks.append(("pre", text))

    def img(self, path: Path | None, caption: str) -> None:
        if path is not None:
            self.blocks.append(("img", (path, caption)))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        self.blocks.append(("table", (header, rows)))


def to_html(title: str, sections: list[Section]) -> str:
    """The sections as one self-contained HTML page (figures embedded as base64 PNG)."""
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>",
        "body{font-family:sans-serif;max-width:1150px;margin:1em auto;padding:0 1em;color:#222}",
        "img{max-width:100%;display:block;margin:.5em 0}figure{margin:1em 0}",
        "figcaption{font-size:.85em;color:#555}pre{background:#f5f5f5;padding:.6em;",
        "font-size:.8em;overflow:auto;max-height:22em}table{border-collapse:collapse;",
        "font-size:.85em;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;",
        "text-align:right}th{background:#eee}h2{border-bottom:1px solid #ddd}",
        "</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for sec in sections:
        parts.append(f"<h2>{html.escape(sec.title)}</h2>")
        for kind, x in sec.blocks:
            if kind == "p":
                parts.append(f"<p>{html.escape(x)}</p>")
            elif kind == "pre":
                parts.append(f"<pre>{html.escape(x)}</pre>")
            elif kind == "img":
                path, caption = x
                data = base64.b64encode(Path(path).read_bytes()).decode()
                parts.append(
                    f"<figure><img alt='{html.escape(caption)}' "
                    f"src='data:image/png;base64,{data}'>"
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
            elif kind == "table":
                header, rows = x
                parts.append(
                    "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"
                )
                for r in rows:
                    parts.append(
                        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                    )
                parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def to_markdown(title: str, sections: list[Section], base: Path) -> str:
    """The sections as Markdown, figures linked relative to the folder ``base``."""
    lines = [f"# {title}", ""]
    for sec in sections:
        lines += [f"## {sec.title}", ""]
        for kind, x in sec.blocks:
            if kind == "p":
                lines += [x, ""]
            elif kind == "pre":
                lines += ["```yaml", x.rstrip(), "```", ""]
            elif kind == "img":
                path, caption = x
                try:
                    rel = Path(path).resolve().relative_to(base.resolve()).as_posix()
                except ValueError:
                    rel = Path(path).resolve().as_posix()
                lines += [f"![{caption}]({rel})", ""]
            elif kind == "table":
                header, rows = x
                lines.append("| " + " | ".join(header) + " |")
                lines.append("|" + "---|" * len(header))
                lines += ["| " + " | ".join(r) + " |" for r in rows]
                lines.append("")
    return "\n".join(lines)
