"""The report's output directory, checked before anything is written (layer: report).

Kept apart from :mod:`~qpbench_husky.report.build` (which imports pandas and matplotlib) so that a
command writing a report at its end (``replay --report DIR``) checks DIR before its long work,
for the cost of a pathlib call.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError

__all__ = ["check_report_dir"]


def check_report_dir(out_dir: str | Path, option: str = "--out") -> Path:
    """``out_dir`` as a Path if a report can be written into it (absent, or a directory); else an
    :class:`~qpbench_husky.errors.InputError` naming ``option``. A name ending in .md or .html is
    refused: the report is two files (report.md, report.html) plus figures/, written into it."""
    out_dir = Path(out_dir)
    if out_dir.suffix in (".md", ".html"):
        raise InputError(f"{option} {out_dir}: give a directory; report.md and report.html are written into it")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{option} {out_dir}: exists and is not a directory")
    return out_dir
