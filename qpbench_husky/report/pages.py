"""The repository's pages with the project's published-figure snippets (layer: report).

:func:`check_pages` and :func:`update_pages` of :mod:`.published` with every snippet of
:mod:`.page_figures`, :mod:`.page_figures_loop`, :mod:`.page_figures_target` and :mod:`.page_figures_horizon` registered (``scripts/published_figures.py``,
``tests/test_published_figures.py``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from . import (  # noqa: F401  (register the project's snippets)
    page_figures,
    page_figures_horizon,
    page_figures_loop,
    page_figures_target,
)
from .published import PageDiff
from .published import check_pages as _check
from .published import update_pages as _update

__all__ = ["check_pages", "update_pages"]


def check_pages(root: str | Path, pages: Iterable[Path] | None = None) -> list[PageDiff]:
    """The repository's pages whose figures differ from their committed files (nothing written)."""
    return _check(root, pages)


def update_pages(root: str | Path, pages: Iterable[Path] | None = None) -> list[PageDiff]:
    """Rewrite the repository's pages whose figures differ from their committed files."""
    return _update(root, pages)
