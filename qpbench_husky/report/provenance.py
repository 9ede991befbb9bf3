"""Where a report's numbers come from: the commits of the results and of the code that renders them
(layer: report).

Two trees matter, and the report records both:

* the tree that **produced the results**: every results session stores ``environment.git_commit``
  (:func:`qpbench_husky.envinfo.git_commit`), suffixed ``-dirty`` when a tracked file outside
  ``reports/`` differed from that commit while it ran;
* the tree that **renders the report** (tables, pick and text are code too): its commit, taken now.

A commit is *dirty* when its tree had changes outside ``reports/`` (committed results and reports
are outputs: a regeneration rewrites them while it runs). No commit reproduces a dirty result.

Decision: only a **published** report, one written under the repository's own ``reports/``
directory (the committed reports), refuses a dirty tree, unless the writer passes ``allow_dirty``
(``--allow-dirty``); it then says so in the report. A report written anywhere else (``make demo``'s
``out/demo/``, a user's directory, a test's temporary one) is never refused: it states the same
provenance, dirty or not, so that working on a checkout with changes never breaks a demo or a test.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..envinfo import git_commit
from ..errors import InputError

__all__ = ["Provenance", "provenance_of", "check_publishable", "published_dir", "REPO_ROOT"]

#: The repository holding this package (a git checkout or not).
REPO_ROOT = Path(__file__).resolve().parents[2]


def _short(commit: str | None) -> str:
    if not commit:
        return "unknown (not a git checkout)"
    return commit[:12] + ("-dirty" if commit.endswith("-dirty") else "")


@dataclass(frozen=True)
class Provenance:
    """Commits of the results' sessions and of the rendering tree (full hashes, '-dirty' kept)."""

    results_commits: tuple[str, ...]
    render_commit: str | None
    allow_dirty: bool = False

    @property
    def dirty(self) -> bool:
        """Some results, or the rendering tree, came from a tree with changes."""
        return any(c.endswith("-dirty") for c in self.results_commits) or bool(
            self.render_commit and self.render_commit.endswith("-dirty"))

    def sentence(self) -> str:
        """One Markdown paragraph stating both commits (and, when dirty, that no commit reproduces it)."""
        results = ", ".join(f"`{_short(c)}`" for c in self.results_commits) or "unknown (no session recorded)"
        text = f"Results produced at commit {results}; report rendered at commit `{_short(self.render_commit)}`."
        if self.dirty:
            text = ("**Provenance: a tree with uncommitted changes** produced these results or rendered this "
                    "report, so no commit reproduces it exactly" + (" (written with `--allow-dirty`)"
                                                                    if self.allow_dirty else "") + ". " + text)
        return text

    def as_dict(self) -> dict[str, Any]:
        return {"results_commits": list(self.results_commits), "render_commit": self.render_commit,
                "dirty": self.dirty, "allow_dirty": self.allow_dirty}


def provenance_of(sessions: list[dict[str, Any]], allow_dirty: bool = False) -> Provenance:
    """The provenance of results written by ``sessions`` rendered by this tree now."""
    commits: list[str] = []
    for s in sessions:
        env = s.get("environment") or s.get("envinfo") or {}
        commit = str(env.get("git_commit") or "unknown")
        if commit not in commits:
            commits.append(commit)
    return Provenance(tuple(commits), git_commit(REPO_ROOT), allow_dirty)


def published_dir(out: Path) -> bool:
    """``out`` lies under this repository's ``reports/`` (a committed report's place)."""
    try:
        Path(out).resolve().relative_to(REPO_ROOT / "reports")
    except ValueError:
        return False
    return (REPO_ROOT / ".git").exists()


def check_publishable(prov: Provenance, out: Path) -> None:
    """:class:`InputError` when a published report (see :func:`published_dir`) would come from a
    dirty tree without ``allow_dirty``; nothing elsewhere."""
    if prov.dirty and not prov.allow_dirty and published_dir(out):
        dirty = [_short(c) for c in prov.results_commits if c.endswith("-dirty")]
        if prov.render_commit and prov.render_commit.endswith("-dirty"):
            dirty.append(f"rendering tree {_short(prov.render_commit)}")
        raise InputError(f"{out}: refusing to write a committed report from a tree with uncommitted changes "
                         f"({', '.join(dirty)}); commit them and rerun, or pass --allow-dirty (the report then "
                         "says so)")
