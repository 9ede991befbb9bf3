"""MkDocs hooks of the guide (``mkdocs.yml``; ``make docs``): what the site needs beyond ``docs/``.

- Pages link to repository files outside ``docs/`` (``../problems/FORMAT.md``, the committed reports
  and figures), which work on a code-hosting site. The site copies each linked file under
  ``repository/`` as it is (not rendered) and points the link there, so the built site is complete
  and ``mkdocs build --strict`` still fails on a link to a file that does not exist.
- ``docs/api.md`` gets one mkdocstrings block per public module of the package, found on disk (a
  module or package whose dotted name has no part starting with ``_``), so the reference follows
  the package as modules are added, renamed or split.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files

PACKAGE = "qpbench_husky"
API_PAGE = "api.md"
SITE_COPY_DIR = "repository"
#: ``[text](target)`` and ``![alt](target)``: the target up to a space or the closing parenthesis.
_LINK = re.compile(r"(\]\()([^)\s]+)(\))")
_FENCE = re.compile(r"^(```|~~~)")


class RepositoryFile(File):
    """A repository file copied into the site unchanged, a Markdown file included."""

    def is_documentation_page(self) -> bool:
        return False


def _outside_code(markdown: str) -> list[tuple[int, int]]:
    """(start, end) character spans of ``markdown`` outside fenced code blocks."""
    spans, pos, start, fenced = [], 0, 0, False
    for line in markdown.splitlines(keepends=True):
        if _FENCE.match(line.lstrip()):
            if not fenced:
                spans.append((start, pos))
            else:
                start = pos + len(line)
            fenced = not fenced
        pos += len(line)
    if not fenced:
        spans.append((start, pos))
    return spans


def _repository_target(page_uri: str, target: str, docs_dir: Path, root: Path) -> str | None:
    """The repository path a page's link points to when it leaves ``docs/``, else None."""
    if "://" in target or target.startswith(("#", "mailto:")):
        return None
    path = target.split("#", 1)[0]
    if not path:
        return None
    resolved = (docs_dir / posixpath.dirname(page_uri) / path).resolve()
    if resolved.is_relative_to(docs_dir.resolve()) or not resolved.is_relative_to(root):
        return None
    if resolved.is_dir() and (resolved / "README.md").is_file():
        resolved = resolved / "README.md"
    return resolved.relative_to(root).as_posix() if resolved.is_file() else None


def _rewrite_links(markdown: str, page_uri: str, docs_dir: Path, root: Path, seen: set[str]) -> str:
    pieces, last = [], 0
    for start, end in _outside_code(markdown):
        for match in _LINK.finditer(markdown, start, end):
            target = match.group(2)
            rel = _repository_target(page_uri, target, docs_dir, root)
            if rel is None:
                continue
            seen.add(rel)
            fragment = target[len(target.split("#", 1)[0]):]
            new = posixpath.relpath(f"{SITE_COPY_DIR}/{rel}", posixpath.dirname(page_uri) or ".") + fragment
            pieces.append(markdown[last:match.start(2)] + new)
            last = match.end(2)
    return "".join(pieces) + markdown[last:]


def public_modules(root: Path) -> list[str]:
    """Dotted names of the package's public modules and packages, sorted."""
    names = []
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        if any(part.startswith("_") for part in parts):
            continue
        names.append(".".join(parts))
    return names


def on_files(files: Files, config: Any) -> Files:
    """Add every repository file a page links to (outside ``docs/``) to the site, under ``repository/``."""
    docs_dir = Path(config["docs_dir"])
    root = Path(config["config_file_path"]).resolve().parent
    linked: set[str] = set()
    for file in list(files):
        if file.is_documentation_page():
            _rewrite_links(Path(file.abs_src_path).read_text(), file.src_uri, docs_dir, root, linked)
    for rel in sorted(linked):
        files.append(RepositoryFile(f"{SITE_COPY_DIR}/{rel}", str(root), config["site_dir"],
                                    config["use_directory_urls"], dest_uri=f"{SITE_COPY_DIR}/{rel}"))
        files.get_file_from_path(f"{SITE_COPY_DIR}/{rel}").abs_src_path = str(root / rel)
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    """Point links out of ``docs/`` at the site's copies; fill the API reference page."""
    docs_dir = Path(config["docs_dir"])
    root = Path(config["config_file_path"]).resolve().parent
    markdown = _rewrite_links(markdown, page.file.src_uri, docs_dir, root, set())
    if page.file.src_uri == API_PAGE:
        markdown = markdown.rstrip("\n") + "\n\n" + "\n\n".join(f"::: {name}" for name in public_modules(root)) + "\n"
    return markdown
