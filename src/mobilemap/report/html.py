"""HTML pieces of the report: escaping, tables, figures inlined as base64, a small Markdown subset,
and the page around the sections. Nothing here reads a file or fetches anything: the page is
self-contained (styles inline, figures as ``data:`` URIs, no script from elsewhere).
"""

from __future__ import annotations

import base64
import html
import io
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "Section",
    "esc",
    "fig_html",
    "fmt",
    "kv_table",
    "markdown",
    "page",
    "png_html",
    "table",
]


def esc(s: object) -> str:
    return html.escape(str(s), quote=True)


def fmt(v: Any, digits: int = 4) -> str:
    """A number as a person reads it: integers with thin grouping spaces, floats to ``digits``
    significant digits; None and NaN as a dash."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}".replace(",", "\u202f")
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        if v != 0 and (abs(v) >= 1e7 or abs(v) < 1e-4):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}" if abs(v) < 10**digits else f"{v:.1f}"
    return str(v)


@dataclass
class Section:
    """One section of the report: an id (anchor), a title and its HTML body."""

    id: str
    title: str
    body: list[str] = field(default_factory=list)

    def add(self, *parts: str) -> Section:
        self.body.extend(parts)
        return self

    def h3(self, text: str) -> Section:
        return self.add(f"<h3>{esc(text)}</h3>")

    def p(self, text: str, cls: str = "") -> Section:
        c = f' class="{cls}"' if cls else ""
        return self.add(f"<p{c}>{esc(text)}</p>")

    def html(self) -> str:
        return (
            f'<section id="{esc(self.id)}"><h2>{esc(self.title)}</h2>\n' + "\n".join(self.body)
        ) + "\n</section>"


def table(
    header: Sequence[str],
    rows: Iterable[Sequence[Any]],
    *,
    caption: str = "",
    cls: str = "",
) -> str:
    """An HTML table; cells are formatted with :func:`fmt` unless already strings."""
    out = [f'<table class="{esc(cls)}">' if cls else "<table>"]
    if caption:
        out.append(f"<caption>{esc(caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr></thead>")
    out.append("<tbody>")
    for r in rows:
        cells = "".join(f"<td>{esc(c if isinstance(c, str) else fmt(c))}</td>" for c in r)
        out.append(f"<tr>{cells}</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def kv_table(pairs: Iterable[tuple[str, Any]], *, caption: str = "") -> str:
    return table(("quantity", "value"), [(k, v) for k, v in pairs], caption=caption, cls="kv")


def png_html(data: bytes, caption: str, alt: str = "") -> str:
    b64 = base64.b64encode(data).decode("ascii")
    return (
        f'<figure><img alt="{esc(alt or caption)}" src="data:image/png;base64,{b64}">'
        f"<figcaption>{esc(caption)}</figcaption></figure>"
    )


def fig_html(fig: Any, caption: str, *, dpi: int = 90) -> str:
    """A matplotlib figure as an inline PNG with its caption (the figure is closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    try:
        import matplotlib.pyplot as plt

        plt.close(fig)
    except Exception:  # noqa: BLE001 - a Figure made without pyplot has nothing to close
        pass
    return png_html(buf.getvalue(), caption)


_MD_TABLE_SEP = re.compile(r"^\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")


def _md_inline(s: str) -> str:
    s = esc(s)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
    return s


def markdown(text: str, *, demote: int = 2) -> str:
    """The Markdown the project writes (headings, tables, lists, paragraphs, code) as HTML.

    Headings are demoted by ``demote`` levels so that a file's ``#`` sits under the section.
    """
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    para: list[str] = []

    def flush() -> None:
        if para:
            out.append("<p>" + _md_inline(" ".join(para)) + "</p>")
            para.clear()

    while i < len(lines):
        ln = lines[i]
        if ln.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            out.append("<pre>" + esc("\n".join(lines[i + 1 : j])) + "</pre>")
            i = j + 1
            continue
        m = re.match(r"^(#{1,6})\s+(.*)$", ln)
        if m:
            flush()
            lvl = min(6, len(m.group(1)) + demote)
            out.append(f"<h{lvl}>{_md_inline(m.group(2))}</h{lvl}>")
            i += 1
            continue
        if ln.strip().startswith("|") and i + 1 < len(lines) and _MD_TABLE_SEP.match(lines[i + 1]):
            flush()
            head = [c.strip() for c in ln.strip().strip("|").split("|")]
            rows = []
            j = i + 2
            while j < len(lines) and lines[j].strip().startswith("|"):
                rows.append([c.strip() for c in lines[j].strip().strip("|").split("|")])
                j += 1
            out.append(
                "<table><thead><tr>"
                + "".join(f"<th>{_md_inline(h)}</th>" for h in head)
                + "</tr></thead><tbody>"
                + "".join(
                    "<tr>" + "".join(f"<td>{_md_inline(c)}</td>" for c in r) + "</tr>" for r in rows
                )
                + "</tbody></table>"
            )
            i = j
            continue
        if re.match(r"^\s*[-*]\s+", ln):
            flush()
            items = []
            while i < len(lines) and re.match(r"^\s*[-*]\s+", lines[i]):
                items.append(re.sub(r"^\s*[-*]\s+", "", lines[i]))
                i += 1
            out.append("<ul>" + "".join(f"<li>{_md_inline(x)}</li>" for x in items) + "</ul>")
            continue
        if not ln.strip():
            flush()
        else:
            para.append(ln.strip())
        i += 1
    flush()
    return "\n".join(out)


_CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#1d1f23}
body{background:#fafafa}
header{background:#1d2733;color:#fff;padding:14px 24px}header h1{margin:0;font-size:22px}
header p{margin:4px 0 0;color:#c9d3de}
nav{position:sticky;top:0;background:#eef1f5;border-bottom:1px solid #d5dae1;padding:6px 24px}
nav{z-index:2}
nav a{margin-right:14px;color:#24507a;text-decoration:none}
main{padding:0 24px 40px;max-width:1280px}
section{margin:22px 0;padding-bottom:10px;border-bottom:1px solid #ddd}
h2{font-size:19px;margin:18px 0 8px;color:#1d2733}h3{font-size:15px;margin:14px 0 6px}
h4,h5,h6{font-size:14px;margin:10px 0 4px}
table{border-collapse:collapse;margin:6px 0 12px;font-size:13px;background:#fff}
caption{caption-side:top;text-align:left;font-weight:600;padding:2px 0}
th,td{border:1px solid #d5dae1;padding:3px 7px;text-align:right;vertical-align:top}
th{background:#eef1f5}td:first-child,th:first-child{text-align:left}
table.kv td:last-child{text-align:left}
figure{margin:8px 0 16px}
figure img{max-width:100%;height:auto;border:1px solid #ddd;background:#fff}
figcaption{font-size:12px;color:#555;max-width:1000px}
.warn{color:#8a4b00}.bad{color:#a00}.ok{color:#176b2c}.note{color:#555;font-size:12.5px}
pre{background:#f0f2f5;padding:8px;overflow-x:auto;font-size:12px;max-height:420px}
details summary{cursor:pointer;font-weight:600}
"""


def page(title: str, subtitle: str, sections: Sequence[Section]) -> str:
    """The whole page: header, a table of contents and the sections."""
    nav = "".join(f'<a href="#{esc(s.id)}">{esc(s.title)}</a>' for s in sections)
    body = "\n".join(s.html() for s in sections)
    return (
        '<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f'<link rel="icon" href="data:,"><title>{esc(title)}</title><style>{_CSS}</style></head>'
        f"<body><header><h1>{esc(title)}</h1><p>{esc(subtitle)}</p></header>"
        f"<nav>{nav}</nav><main>\n{body}\n</main></body></html>\n"
    )
