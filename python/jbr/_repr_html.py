"""HTML representations of jbr's results for Jupyter (``_repr_html_``): small tables,
built from plain values. A leaf module: it imports nothing of the results it renders
(as iminuit's ``_repr_html``), the results call it."""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["table", "fmt"]

_STYLE = ("border-collapse:collapse;font-size:90%;margin:0.3em 0;"
          "font-family:system-ui,sans-serif")
_CELL = "border:1px solid #ccc;padding:2px 8px;text-align:{align}"


def fmt(v: Any, digits: int = 4) -> str:
    """A value as text: floats to ``digits`` significant digits, NaN as a dash."""
    if isinstance(v, bool) or v is None:
        return "–" if v is None else ("yes" if v else "no")
    if isinstance(v, float):
        return "–" if math.isnan(v) else f"{v:.{digits}g}"
    return str(v)


def table(title: str, rows: Iterable[Sequence[Any]], header: Sequence[str] | None = None,
          note: str = "") -> str:
    """An HTML table: a caption, optional header, one ``<tr>`` per row (first cell left-
    aligned, the rest right-aligned), and a note under it."""
    out = [f'<table style="{_STYLE}"><caption style="text-align:left;font-weight:bold">'
           f"{html.escape(title)}</caption>"]
    if header:
        out.append("<tr>" + "".join(
            f'<th style="{_CELL.format(align="left" if i == 0 else "right")};'
            f'background:#f3f3f3">{html.escape(str(h))}</th>' for i, h in enumerate(header))
            + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(
            f'<td style="{_CELL.format(align="left" if i == 0 else "right")}">'
            f"{html.escape(fmt(v))}</td>" for i, v in enumerate(row)) + "</tr>")
    out.append("</table>")
    if note:
        out.append(f'<div style="font-size:80%;color:#555">{html.escape(note)}</div>')
    return "".join(out)
