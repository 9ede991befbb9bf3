#!/usr/bin/env python3
"""Regenerate (or, with --check, verify) every published figure of the repository's Markdown pages
from the committed results files: the snippets between ``<!-- figures:NAME -->`` markers
(qpbench_husky/report/published.py; the snippets themselves: qpbench_husky/report/page_figures*.py).

    python scripts/published_figures.py            # rewrite the pages whose figures differ
    python scripts/published_figures.py --check    # exit 1 and name them, writing nothing
    python scripts/published_figures.py README.md  # only these pages

Exit status: 0 every figure matches (or was rewritten), 1 some differ (--check), 2 bad input (an
unknown snippet, an open marker, a missing results file), named in one line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pages", nargs="*", type=Path, help="pages to process (default: every page with markers)")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a figure differs")
    args = parser.parse_args()
    from qpbench_husky.errors import InputError
    from qpbench_husky.report.pages import check_pages, update_pages

    pages = [p.resolve() for p in args.pages] or None
    try:
        diffs = (check_pages if args.check else update_pages)(ROOT, pages)
    except InputError as exc:
        print(f"published_figures: error: {exc}", file=sys.stderr)
        return 2
    for diff in diffs:
        verb = "differs" if args.check else "rewritten"
        shown = diff.path.relative_to(ROOT) if diff.path.is_relative_to(ROOT) else diff.path
        print(f"{shown}: {verb}: {', '.join(diff.changed_snippets())}")
    return 1 if args.check and diffs else 0


if __name__ == "__main__":
    raise SystemExit(main())
