"""Published figures: snippets of Markdown pages regenerated from committed results files (layer: report).

A page (any ``.md`` file of the repository: README, ``docs/``, ``reports/*/README.md``, wherever a
page moves) holds every measured figure between a pair of markers that names the snippet producing
it::

    the pick is <!-- figures:demo.pick -->DAQP (native, dense, cold): p99 132 us<!-- /figures:demo.pick -->

    <!-- figures:closed_loop.findings -->
    ...a whole paragraph or table, regenerated...
    <!-- /figures:closed_loop.findings -->

A marker may pass arguments, ``<!-- figures:NAME key=value ... -->`` (values without spaces), to the
snippet's function. An opening marker at the end of its line makes a block snippet (the text starts
and ends on lines of its own); otherwise the snippet is inline. Snippet functions are registered
with :func:`snippet` (the project's own are in :mod:`.page_figures` and :mod:`.page_figures_loop`,
loaded by :mod:`.pages`, which checks and updates the repository's pages); each reads committed files
only, through :class:`Sources`, which records what was read. Text outside markers is hand-written
and left alone: a number typed outside a marker is not checked, so every measured figure belongs
inside one.

``update_pages(root)`` rewrites every page whose snippets differ from what the files give;
``check_pages(root)`` returns the differences without writing (``scripts/published_figures.py
--check``; ``tests/test_published_figures.py`` fails on any). An unknown snippet name, a marker
left open, a missing source file or bad arguments is a :class:`~qpbench_husky.errors.InputError`
naming the page and the line.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..atomic import atomic_write_text
from ..errors import InputError

__all__ = ["Sources", "SnippetFn", "snippet", "SNIPPETS", "render_page", "update_pages", "check_pages",
           "pages_of", "PageDiff"]

#: Directories never searched for pages: tools' and runs' output, not the repository's pages.
_SKIP_DIRS = frozenset({".git", ".venv", "out", "build", "mutants", "node_modules", "__pycache__",
                        ".pytest_cache", ".mypy_cache", ".ruff_cache"})
_OPEN = re.compile(r"<!-- figures:(?P<name>[A-Za-z0-9_.\-]+)(?P<args>(?: +[A-Za-z0-9_]+=[^\s>]+)*) -->")

SnippetFn = Callable[..., str]
#: Snippet name -> function(sources, **arguments) -> Markdown text.
SNIPPETS: dict[str, SnippetFn] = {}


def snippet(name: str) -> Callable[[SnippetFn], SnippetFn]:
    """Register ``fn(sources, **arguments) -> str`` as the snippet ``name``."""
    def register(fn: SnippetFn) -> SnippetFn:
        if name in SNIPPETS and SNIPPETS[name] is not fn:
            raise ValueError(f"snippet {name!r} registered twice")
        SNIPPETS[name] = fn
        return fn

    return register


@dataclass
class Sources:
    """Committed files under ``root``, read once each; ``read`` lists every file a snippet used
    (relative paths), in the order first read."""

    root: Path
    read: list[str] = field(default_factory=list)
    #: The page being rendered (links are written relative to it, so a page can move).
    page: Path | None = None
    _cache: dict[tuple[str, str], Any] = field(default_factory=dict, repr=False)

    def link(self, rel: str) -> str:
        """A link target for the repository path ``rel`` from the page being rendered."""
        if self.page is None:
            return rel
        here = self.page.resolve().parent
        return os.path.relpath(self.root.resolve() / rel, here)

    def path(self, rel: str) -> Path:
        """``root / rel``, which must exist (a published figure needs its file)."""
        path = self.root / rel
        if not path.exists():
            raise InputError(f"{rel}: no such file (a published figure needs its committed results file)")
        if rel not in self.read:
            self.read.append(rel)
        return path

    def _cached(self, kind: str, rel: str, load: Callable[[Path], Any]) -> Any:
        key = (kind, rel)
        if key not in self._cache:
            self._cache[key] = load(self.path(rel))
        else:
            self.path(rel)
        return self._cache[key]

    def json(self, rel: str) -> Any:
        """A JSON file."""
        return self._cached("json", rel, lambda p: json.loads(p.read_text()))

    def replay(self, rel: str) -> Any:
        """Replay results (:func:`~qpbench_husky.bench.results.read_results`): (DataFrame, sessions)."""
        from ..bench.results import read_results

        return self._cached("replay", rel, read_results)

    def closed_loop(self, rel: str) -> Any:
        """Closed-loop results: (DataFrame, sessions)."""
        from ..closedloop.results import read_closed_loop_results

        return self._cached("closed-loop", rel, read_closed_loop_results)

    def derived(self, key: tuple[str, str], compute: Callable[[], Any]) -> Any:
        """``compute()``, once per ``key`` for these sources: a value several snippets share (its
        files are read through this object, so :attr:`read` lists them)."""
        cache_key = ("derived", "|".join(key))
        if cache_key not in self._cache:
            self._cache[cache_key] = compute()
        return self._cache[cache_key]

    def results(self, *rels: str) -> Any:
        """A :class:`~.inputs.ResultsSet` of results files of any kind (what a report reads)."""
        from .inputs import load_results

        paths = [self.path(rel) for rel in rels]
        key = ("results", "|".join(rels))
        if key not in self._cache:
            self._cache[key] = load_results(paths)
        return self._cache[key]


@dataclass(frozen=True)
class PageDiff:
    """A page whose snippets differ from what the files give: its path and new text."""

    path: Path
    old: str
    new: str

    def changed_snippets(self) -> list[str]:
        """Names of the snippets whose text differs (rendering changes bodies only, so the markers
        of the old and new text pair up in order)."""
        pairs = zip(_markers(self.old, self.path), _markers(self.new, self.path))
        return [m.group("name") for (m, old), (_, new) in pairs if old != new]


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


_CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)


def _masked(text: str) -> str:
    """``text`` with code (fenced blocks, inline spans) blanked to spaces of the same length: a
    marker written as an example inside code is not a marker."""
    return _CODE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)


def _markers(text: str, page: Path) -> list[tuple[re.Match[str], str]]:
    """Every (opening marker, body) of ``text`` outside code, in order; InputError for a marker left
    open or a closing marker without its opening one."""
    masked = _masked(text)
    out = []
    pos = 0
    while (m := _OPEN.search(masked, pos)) is not None:
        close = f"<!-- /figures:{m.group('name')} -->"
        end = masked.find(close, m.end())
        nested = _OPEN.search(masked, m.end(), end if end >= 0 else len(masked))
        if end < 0 or nested is not None:
            raise InputError(f"{page}:{_line(text, m.start())}: marker figures:{m.group('name')} is not closed "
                             f"by {close} before the next marker")
        stray = re.search(r"<!-- /figures:[^ ]+ -->", masked[pos:m.start()])
        if stray is not None:
            raise InputError(f"{page}:{_line(text, pos + stray.start())}: closing marker {stray.group(0)} without "
                             "its opening marker")
        out.append((m, text[m.end():end]))
        pos = end + len(close)
    stray = re.search(r"<!-- /figures:[^ ]+ -->", masked[pos:])
    if stray is not None:
        raise InputError(f"{page}:{_line(text, pos + stray.start())}: closing marker {stray.group(0)} without its "
                         "opening marker")
    return out


def _arguments(m: re.Match[str]) -> dict[str, str]:
    return dict(part.split("=", 1) for part in m.group("args").split())


def render_page(text: str, page: Path, sources: Sources) -> str:
    """``text`` with every snippet regenerated from ``sources``."""
    sources.page = page
    pieces, pos = [], 0
    for m, body in _markers(text, page):
        name = m.group("name")
        fn = SNIPPETS.get(name)
        if fn is None:
            raise InputError(f"{page}:{_line(text, m.start())}: unknown snippet {name!r} (known: "
                             f"{', '.join(sorted(SNIPPETS))})")
        try:
            value = fn(sources, **_arguments(m)).strip("\n")
        except TypeError as exc:
            raise InputError(f"{page}:{_line(text, m.start())}: snippet {name!r}: {exc}") from None
        except InputError as exc:
            raise InputError(f"{page}:{_line(text, m.start())}: snippet {name!r}: {exc}") from None
        block = body.startswith("\n")
        pieces += [text[pos:m.end()], f"\n{value}\n" if block else value]
        pos = m.end() + len(body)
    pieces.append(text[pos:])
    return "".join(pieces)


def pages_of(root: Path) -> list[Path]:
    """Every Markdown page under ``root`` that holds a snippet marker (tools' directories skipped)."""
    pages = []
    for path in sorted(root.rglob("*.md")):
        if _SKIP_DIRS.intersection(path.relative_to(root).parts[:-1]):
            continue
        try:
            if "<!-- figures:" in path.read_text():
                pages.append(path)
        except (OSError, UnicodeDecodeError):
            continue
    return pages


def _diffs(root: Path, pages: Iterable[Path] | None) -> list[PageDiff]:
    sources = Sources(Path(root))
    out = []
    for page in (pages_of(Path(root)) if pages is None else [Path(p) for p in pages]):
        old = page.read_text()
        new = render_page(old, page, sources)
        if new != old:
            out.append(PageDiff(page, old, new))
    return out


def check_pages(root: str | Path, pages: Iterable[Path] | None = None) -> list[PageDiff]:
    """The pages (all under ``root`` by default) whose snippets differ from their files; nothing written.
    Uses the snippets registered so far (:mod:`.pages` registers the project's)."""
    return _diffs(Path(root), pages)


def update_pages(root: str | Path, pages: Iterable[Path] | None = None) -> list[PageDiff]:
    """Rewrite (atomically) every page whose snippets differ; returns what changed."""
    diffs = _diffs(Path(root), pages)
    for diff in diffs:
        atomic_write_text(diff.path, diff.new)
    return diffs
