"""The guide: README.md and docs/*.md link only to what exists (files and #anchors, by GitHub's and
MkDocs' heading rules), name only commands and options the CLI has, and build as a site with
warnings as errors (``make docs``)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import click
import pytest

from qpbench_husky.cli.main import COMMANDS, cli

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

_FENCE = re.compile(r"^\s*(```|~~~)")
_INLINE_CODE = re.compile(r"`[^`\n]+`")
_LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_HTML_ID = re.compile(r"<a\s+(?:id|name)=\"([^\"]+)\"")
_OPTION = re.compile(r"(?<![\w-])--[a-z0-9][a-z0-9-]*")


def _split(text: str) -> tuple[list[str], list[str]]:
    """The page's prose lines and its fenced-code lines."""
    prose, code, fenced = [], [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        (code if fenced else prose).append(line)
    return prose, code


def _heading_text(raw: str) -> str:
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", raw)  # a link's text
    return text.replace("`", "").replace("**", "")


def github_slug(text: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, each space a hyphen."""
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def mkdocs_slug(text: str) -> str:
    """Python-Markdown's toc slug (MkDocs' default): ASCII, punctuation dropped, runs of spaces and
    hyphens one hyphen."""
    value = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    value = re.sub(r"[^\w\s-]", "", value).strip().lower()
    return re.sub(r"[-\s]+", "-", value)


def anchors(path: Path) -> tuple[set[str], set[str]]:
    """The anchors of a Markdown page under GitHub's rules and under MkDocs'."""
    prose, _ = _split(path.read_text())
    gh: dict[str, int] = {}
    md: dict[str, int] = {}
    gh_out, md_out = set(), set()
    for line in prose:
        gh_out.update(_HTML_ID.findall(line))
        md_out.update(_HTML_ID.findall(line))
        match = _HEADING.match(line)
        if not match:
            continue
        text = _heading_text(match.group(2))
        for slug, seen, out, sep in ((github_slug(text), gh, gh_out, "-"), (mkdocs_slug(text), md, md_out, "_")):
            n = seen.get(slug, 0)
            out.add(slug if n == 0 else f"{slug}{sep}{n}")
            seen[slug] = n + 1
    return gh_out, md_out


def test_slug_rules() -> None:
    assert github_slug("The default campaign (make demo)") == "the-default-campaign-make-demo"
    assert mkdocs_slug("The default campaign (make demo)") == "the-default-campaign-make-demo"
    assert github_slug("Instance log and problems/") == "instance-log-and-problems"
    assert github_slug("a - b") == "a---b" and mkdocs_slug("a - b") == "a-b"


def _links(path: Path) -> list[tuple[int, str]]:
    """(line number, target) of every relative link outside code."""
    out, fenced = [], False
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
        if fenced or _FENCE.match(line):
            continue
        for target in _LINK.findall(_INLINE_CODE.sub("", line)):
            if "://" not in target and not target.startswith("mailto:"):
                out.append((number, target))
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_and_anchor_resolves(page: Path) -> None:
    """Each link's file exists; an #anchor into a Markdown page is one of its headings (or an
    explicit id) under both GitHub's and MkDocs' slug rules, so it works on either."""
    bad = []
    for number, target in _links(page):
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"line {number}: {target}: no such file")
            continue
        if anchor and dest.suffix == ".md":
            gh, md = anchors(dest)
            if anchor not in gh or anchor not in md:
                bad.append(f"line {number}: {target}: no heading with that anchor (GitHub: {anchor in gh}, MkDocs: {anchor in md})")
    assert not bad, f"{page.relative_to(REPO)}: " + "; ".join(bad)


def test_the_link_check_finds_a_broken_link_and_anchor(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("# Title\n\n## The `x` part\n\n[ok](#the-x-part) [self](p.md#title) [no](#nope) "
                    "[gone](q.md) `[code](q.md)`\n```\n[fenced](q.md)\n```\n")
    assert [t for _, t in _links(page)] == ["#the-x-part", "p.md#title", "#nope", "q.md"]
    gh, md = anchors(page)
    assert {"title", "the-x-part"} <= gh & md and "nope" not in gh


def _command_texts(text: str) -> list[str]:
    """Every command line the page names: fenced lines starting with ``qpbench-husky`` (with their
    continuation lines) and inline code starting with ``qpbench-husky`` or a command's name."""
    prose, code = _split(text)
    out = []
    i = 0
    while i < len(code):
        line = code[i].split(" #", 1)[0]
        if line.strip().startswith("qpbench-husky "):
            parts = [line.strip()]
            while i + 1 < len(code) and (parts[-1].endswith("\\") or code[i + 1].startswith((" ", "\t"))) \
                    and code[i + 1].strip().startswith(("[", "--")):
                i += 1
                parts.append(code[i].split(" #", 1)[0].strip())
            out.append(" ".join(p.rstrip("\\") for p in parts))
        i += 1
    for line in prose:
        for span in _INLINE_CODE.findall(line):
            span = span.strip("`").strip()
            first = span.split(" ", 1)[0]
            if first == "qpbench-husky" or (first in COMMANDS and "--" in span):
                out.append(span if first == "qpbench-husky" else f"qpbench-husky {span}")
    return out


def _options(command: click.Command) -> set[str]:
    names = {"--help", "-h"}
    for param in command.params:
        if isinstance(param, click.Option):
            names.update(param.opts + param.secondary_opts)
    return names


def _check_command_text(text: str) -> list[str]:
    tokens = text.split()[1:]
    if not tokens:
        return []
    name = tokens[0].split("|", 1)[0]
    ctx = click.Context(cli)
    command = cli.get_command(ctx, name)
    if command is None:
        return [f"{text!r}: no command {name!r}"]
    rest = tokens[1:]
    if isinstance(command, click.Group):
        if not rest:
            return []
        subs = rest[0].split("|")
        missing = [s for s in subs if command.get_command(ctx, s) is None and not s.endswith("...")]
        if missing:
            return [f"{text!r}: {name} has no sub-command {', '.join(missing)}"]
        if len(subs) > 1:
            return []
        command = command.get_command(ctx, subs[0])
        rest = rest[1:]
    assert command is not None
    known = _options(command)
    unknown = sorted({o for o in _OPTION.findall(" ".join(rest)) if o not in known})
    return [f"{text!r}: {command.name} has no option {', '.join(unknown)}"] if unknown else []


def test_every_command_and_option_the_guide_names_exists() -> None:
    """``qpbench-husky CMD [SUB] --option`` in README.md and docs/*.md: the command, sub-command and
    each option are the CLI's (click's own parsers, what ``--help`` prints)."""
    texts, bad = 0, []
    for page in PAGES:
        for text in _command_texts(page.read_text()):
            texts += 1
            bad.extend(f"{page.relative_to(REPO)}: {msg}" for msg in _check_command_text(text))
    assert texts > 50  # the guide does name the commands
    assert not bad, "\n".join(bad)


def test_the_command_check_finds_an_unknown_option_and_command() -> None:
    assert _check_command_text("qpbench-husky replay D --solvers all --out R.parquet [--json]") == []
    assert _check_command_text("qpbench-husky target summary R.parquet") == []
    assert "no option --nosuch" in _check_command_text("qpbench-husky replay D --nosuch")[0]
    assert "no command 'frobnicate'" in _check_command_text("qpbench-husky frobnicate --x")[0]
    assert "no sub-command nosuch" in _check_command_text("qpbench-husky target nosuch")[0]
    texts = _command_texts("```\nqpbench-husky pick R --period-ms 10  # c --x\n        [--json]\n```\n"
                           "Run `closed-loop --min-clock` or `report` here.\n")
    assert texts == ["qpbench-husky pick R --period-ms 10 [--json]", "qpbench-husky closed-loop --min-clock"]


_DOCS_EXTRA = all(importlib.util.find_spec(m) is not None for m in ("mkdocs", "mkdocstrings", "mkdocstrings_handlers"))


@pytest.mark.skipif(not _DOCS_EXTRA, reason="the docs extra is not installed (pip install -e '.[docs]')")
def test_the_site_builds_with_warnings_as_errors(tmp_path: Path) -> None:
    """``mkdocs build --strict`` (what ``make docs`` runs): every page, the API reference of every
    public module, and the repository files the pages link to copied into the site."""
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    api = (site / "api.html").read_text()
    for module in ("qpbench_husky.report.pick", "qpbench_husky.controller.mpc_qp", "qpbench_husky.errors"):
        assert f'id="{module}"' in api, module
    assert (site / "repository" / "problems" / "FORMAT.md").read_bytes() == (REPO / "problems" / "FORMAT.md").read_bytes()
    assert 'href="repository/problems/FORMAT.md"' in (site / "instance-log.html").read_text()
    assert "run-it-on-your-board" in (site / "embedded.html").read_text()
