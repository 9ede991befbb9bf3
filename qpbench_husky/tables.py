"""Text tables for humans: one helper for every command and report (layer: base).

Machines read ``--json`` or the Parquet results; these tables are for terminals (``plain``) and
Markdown reports (``markdown``, rendered by pandas).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal

__all__ = ["text_table"]


def text_table(rows: Sequence[Mapping[str, Any]], style: Literal["plain", "markdown"] = "plain",
               header: bool = True, align_right: Sequence[str] = ()) -> str:
    """Rows of already formatted cells as one table.

    Parameters
    ----------
    rows : sequence of mappings
        One mapping per row, column name -> cell; columns in the order of the first row.
    style : {"plain", "markdown"}
        ``plain``: columns aligned by spaces, two between columns; ``markdown``: a pipe table
        (pandas ``DataFrame.to_markdown``).
    header : bool
        Print the column names (plain style only; Markdown tables always have them).
    align_right : sequence of str
        Columns to right-align in the plain style (numbers); the others are left-aligned.

    Returns
    -------
    str
        The table, lines joined by newlines, no trailing newline; "" for no rows.
    """
    import pandas as pd

    if not rows:
        return ""
    frame = pd.DataFrame([dict(r) for r in rows], columns=list(rows[0])).astype(str)
    if style == "markdown":
        return str(frame.to_markdown(index=False))
    right = set(align_right)
    widths = {c: max(int(frame[c].str.len().max()), len(c) if header else 0) for c in frame.columns}

    def line(cells: Mapping[str, str]) -> str:
        return "  ".join(cells[c].rjust(widths[c]) if c in right else cells[c].ljust(widths[c])
                         for c in frame.columns).rstrip()

    lines = [line({c: c for c in frame.columns})] if header else []
    lines += [line(dict(zip(frame.columns, values))) for values in frame.itertuples(index=False)]
    return "\n".join(lines)
